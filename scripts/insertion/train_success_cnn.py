"""Train the vision success detector on rendered wrist frames labelled by geometric truth.

Data: planner-driven episodes of both tasks (half with exact pose, half with the default pose
noise, so that the plug often sits on the rim; a third of them stop pushing at a random height
within 8 mm of the seat to give near-boundary negatives, and episodes go on after seating so
that there are positives). Episodes never terminate on success here. Every frame within 30 mm of
the mouth is kept (15 % of the far ones). Label: ``InsertionEnv.insertion_state().success``.

Training, validation (model selection) and held-out seeds are disjoint; precision/recall are
reported on the held-out episodes only and written to JSON.

    python scripts/insertion/train_success_cnn.py --train-episodes 70 --val-episodes 10 --test-episodes 25
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from embodied_envs.insertion.gym_env import InsertionGymEnv  # noqa: E402
from embodied_envs.insertion.success import DEFAULT_WEIGHTS, TASK_INDEX, SuccessCNN  # noqa: E402


def collect(task: str, seeds, horizon: int = 130, desc: str = "") -> dict:
    """Rendered stereo pairs, labels, depths for planner episodes with the given seeds."""
    env = InsertionGymEnv(task=task, obs_mode="state", horizon=horizon)
    sim, planner = env.sim, env.planner
    default_noise = sim.pose_noise.copy()
    frames, labels, depths = [], [], []
    for seed in tqdm(list(seeds), desc=desc or task, leave=False):
        rng = np.random.default_rng(10_000 + seed)
        sim.pose_noise = default_noise if rng.random() < 0.5 else np.zeros(2)
        env.reset(seed=seed)
        stop = rng.uniform(0.0, 0.008) if rng.random() < 1 / 3 else None
        while True:
            a, _ = planner.act()
            st = sim.insertion_state()
            if stop is not None and st.l_x < stop:
                a[:3] = 0.0
            a = np.clip(a + rng.normal(0.0, 0.05, 6), -1, 1)
            _, done, _ = sim.step_physics(a, success_fn=lambda s: False)
            st = sim.insertion_state()
            if st.l_x < sim.geometry.depth + 0.03 or rng.random() < 0.15:
                frames.append(env.renderer.render().copy())
                labels.append(st.success)
                depths.append(st.l_x)
            if done:
                break
    env.close()
    return {"frames": np.stack(frames), "labels": np.array(labels, np.float32),
            "depths": np.array(depths, np.float32),
            "task": np.full(len(labels), TASK_INDEX[task], np.int64)}


def _cat(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def random_shift(x: torch.Tensor, pad: int = 4, groups: int = 4) -> torch.Tensor:
    """DrQ-style random shift of (B, 2, H, W, 3) uint8 images, edge-replicated.

    One shift per group of samples (and the same for both cameras), which keeps it cheap.
    """
    b, c, h, w, ch = x.shape
    xp = torch.cat([x[:, :, :1].expand(b, c, pad, w, ch), x, x[:, :, -1:].expand(b, c, pad, w, ch)], 2)
    xp = torch.cat([xp[:, :, :, :1].expand(b, c, h + 2 * pad, pad, ch), xp,
                    xp[:, :, :, -1:].expand(b, c, h + 2 * pad, pad, ch)], 3)
    out = torch.empty_like(x)
    for idx in torch.arange(b).chunk(groups):
        dy, dx = (int(v) for v in torch.randint(0, 2 * pad + 1, (2,)))
        out[idx] = xp[idx, :, dy:dy + h, dx:dx + w]
    return out


def metrics(model: SuccessCNN, data: dict, threshold: float = 0.5) -> dict:
    """Precision, recall, accuracy per task and overall."""
    model.eval()
    probs = []
    with torch.no_grad():
        for i in range(0, len(data["labels"]), 256):
            x = torch.from_numpy(data["frames"][i:i + 256])
            t = torch.from_numpy(data["task"][i:i + 256])
            probs.append(torch.sigmoid(model(x, t)).numpy())
    p = np.concatenate(probs) > threshold
    y = data["labels"] > 0.5
    out = {}
    for name, mask in [("all", np.ones_like(y))] + [(k, data["task"] == v) for k, v in TASK_INDEX.items()]:
        tp = int(np.sum(p & y & mask))
        fp = int(np.sum(p & ~y & mask))
        fn = int(np.sum(~p & y & mask))
        tn = int(np.sum(~p & ~y & mask))
        out[name] = {"precision": tp / max(tp + fp, 1), "recall": tp / max(tp + fn, 1),
                     "accuracy": (tp + tn) / max(int(mask.sum()), 1),
                     "tp": tp, "fp": fp, "fn": fn, "tn": tn, "positives": int((y & mask).sum()),
                     "frames": int(mask.sum())}
    return out


def main() -> None:
    """Command line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train-episodes", type=int, default=80)
    ap.add_argument("--test-episodes", type=int, default=30)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--val-episodes", type=int, default=10,
                    help="episodes per task (from the training seeds' range end) held for model selection")
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(DEFAULT_WEIGHTS))
    ap.add_argument("--metrics", default="benchmarks/results/insertion_success_cnn.json")
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    t0 = time.time()
    n_fit = args.train_episodes - args.val_episodes
    train = _cat([collect(t, range(n_fit), desc=f"{t} train") for t in TASK_INDEX])
    val = _cat([collect(t, range(n_fit, args.train_episodes), desc=f"{t} val") for t in TASK_INDEX])
    test_seeds = range(100_000, 100_000 + args.test_episodes)
    test = _cat([collect(t, test_seeds, desc=f"{t} held-out") for t in TASK_INDEX])
    print(f"data: {len(val['labels'])} validation frames ({val['labels'].mean():.2f} positive), "
          f"{len(train['labels'])} train frames ({train['labels'].mean():.2f} positive), "
          f"{len(test['labels'])} held-out frames ({test['labels'].mean():.2f} positive), "
          f"{time.time() - t0:.0f} s")
    model = SuccessCNN(width=args.width)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    pos_w = torch.tensor((1 - train["labels"].mean()) / max(train["labels"].mean(), 1e-3))
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=pos_w)
    n = len(train["labels"])
    frames = torch.from_numpy(train["frames"])
    labels = torch.from_numpy(train["labels"])
    tasks = torch.from_numpy(train["task"])
    g = torch.Generator().manual_seed(args.seed)
    best_f1, best_state = -1.0, None
    for epoch in range(args.epochs):
        model.train()
        perm = torch.randperm(n, generator=g)
        total = 0.0
        for i in range(0, n, 64):
            idx = perm[i:i + 64]
            logits = model(random_shift(frames[idx]), tasks[idx])
            loss = loss_fn(logits, labels[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        m = metrics(model, val)["all"]
        f1 = 2 * m["precision"] * m["recall"] / max(m["precision"] + m["recall"], 1e-9)
        print(f"epoch {epoch + 1}: loss {total / n:.4f}  validation P {m['precision']:.3f} "
              f"R {m['recall']:.3f} F1 {f1:.3f}")
        if f1 >= best_f1:  # model selection on the validation episodes, never the held-out
            best_f1, best_state = f1, {k: v.detach().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(best_state)
    final = metrics(model, test)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": best_state, "width": args.width, "threshold": 0.5}, out)
    Path(args.metrics).parent.mkdir(parents=True, exist_ok=True)
    Path(args.metrics).write_text(json.dumps({
        "train_episodes_per_task": args.train_episodes, "test_episodes_per_task": args.test_episodes,
        "val_episodes_per_task": args.val_episodes, "horizon": 130,
        "train_frames": int(n), "val_frames": int(len(val["labels"])),
        "test_frames": int(len(test["labels"])), "test_seeds": [100_000, 100_000 + args.test_episodes],
        "epochs": args.epochs, "parameters": sum(p.numel() for p in model.parameters()),
        "weights_bytes": out.stat().st_size, "held_out": final}, indent=2))
    print(json.dumps(final, indent=2))
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB) and {args.metrics}")


if __name__ == "__main__":
    main()
