"""Pretraining of the stereo vision encoder that the vision-feature envs run once per frame.

1. :func:`collect_vision_frames` renders seeded rollouts of the pixel env and keeps, for every
   observation, the newest stereo pair and its labels: the simulator's exact relative
   plug-to-receptacle pose (``InsertionGymEnv.relative_pose("exact")``) and, as a reference, the
   planner's own estimate of it. Episodes cycle over four drivers (:data:`MODES`): the planner
   with the exact pose, the planner with the default pose-estimate noise, the residual start of
   training (planner in free space, ``0.3 a_p + 0.7 u`` with uniform ``u`` in contact: ResidualSAC's
   blend of a random actor) and random rollouts (the planner for a random 0-40 steps, then uniform
   random actions).
2. :func:`train_vision_encoder` trains one design (:data:`~embodied_algos.residual_sac.vision.DESIGNS`):
   ``"pose"`` by MSE on the per-dimension standardised pose, ``"autoencoder"`` by reconstruction.
3. :func:`pose_errors` scores pose estimates on held-out episodes (other seeds) in mm and degrees;
   the autoencoder is scored through a ridge-regression probe fitted on the training frames.
4. :func:`pretrain_vision_encoder` does all three and writes the weights and a JSON of how they were
   made (``embodied pretrain-encoders --vision``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from embodied_algos.residual_sac.vision import (
    DESIGNS,
    StereoPoseEncoder,
    save_vision_encoder,
)
from embodied_envs.registration import insertion_task

__all__ = ["MODES", "collect_vision_frames", "encode_frames", "evaluate_design",
           "heldout_subsets", "load_or_collect", "pose_errors", "predict_poses", "pretrain_vision_encoder",
           "reference_errors", "ridge_probe", "summary_lines", "train_vision_encoder"]

#: the drivers of the collected episodes, cycled episode by episode
MODES = ("planner_exact", "planner", "residual_random", "random")
#: in ResidualSAC's blend the RL action has weight beta_contact = 0.7 in contact
RESIDUAL_BETA = 0.7
#: random rollouts follow the planner for up to this many steps before acting at random
RANDOM_AFTER_MAX = 40
#: the "near" subset of the errors: tip within this of the receptacle mouth (m), where beta > 0
NEAR_MOUTH = 0.02
HELDOUT_SEED_OFFSET = 100_000
#: the pose loss is a Huber loss on the normalised pose: quadratic within this, linear beyond (frames
#: where the receptacle is out of view cannot be fitted and should not dominate the gradient)
HUBER_BETA = 1.0


def collect_vision_frames(env_id: str, n_episodes: int, seed: int, env_kwargs: Mapping[str, Any] | None = None,
                          horizon: int = 120, progress: bool = True) -> dict[str, np.ndarray]:
    """Render ``n_episodes`` seeded episodes and return every observation's stereo pair and labels.

    Episode ``i`` is reset with ``seed + i`` and driven by ``MODES[i % 4]`` (see the module
    docstring); the drivers' random draws come from a generator seeded with ``seed``.

    Args:
        env_id: an insertion env id (pixel, state or vision variant: only its task is used).
        n_episodes: episodes (>= 1).
        seed: base seed.
        env_kwargs: extra :class:`~embodied_envs.insertion.gym_env.InsertionGymEnv` arguments (the
            force limits etc. keep the env's defaults unless given here).
        horizon: episode time limit while collecting (shorter than training's 200: stuck episodes
            repeat near-identical frames); a ``horizon`` in ``env_kwargs`` replaces it.
        progress: show a tqdm bar.

    Returns:
        ``frames`` uint8 ``(M, 2, 84, 84, 3)`` (newest pair), ``pose`` float32 ``(M, 6)`` (exact),
        ``pose_estimate`` float32 ``(M, 6)`` (the planner's), ``episode``, ``step``, ``mode`` int
        arrays ``(M,)``; ``meta`` is not included.
    """
    from embodied_envs.insertion.gym_env import InsertionGymEnv

    if n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} must be >= 1")
    kwargs = {k: v for k, v in dict(env_kwargs or {}).items() if k not in ("vision_weights", "obs_mode")}
    kwargs.setdefault("frame_stack", 1)  # only the newest pair is kept
    horizon = kwargs.pop("horizon", horizon)  # an env_kwargs horizon wins
    env = InsertionGymEnv(task=insertion_task(env_id), obs_mode="pixels", horizon=horizon, **kwargs)
    rng = np.random.default_rng(seed)
    noise0 = (env.sim.pose_noise.copy(), env.sim.grasp_noise)
    out: dict[str, list] = {k: [] for k in ("frames", "pose", "pose_estimate", "episode", "step", "mode")}
    try:
        bar = tqdm(range(n_episodes), desc=f"vision frames {env_id}", disable=not progress, unit="ep")
        for ep in bar:
            mode = ep % len(MODES)
            if MODES[mode] == "planner_exact":
                env.sim.pose_noise, env.sim.grasp_noise = np.zeros(2), 0.0  # same draws, scaled by 0
            else:
                env.sim.pose_noise, env.sim.grasp_noise = noise0[0].copy(), noise0[1]
            obs, _ = env.reset(seed=seed + ep)
            switch = int(rng.integers(0, RANDOM_AFTER_MAX + 1))
            t, done = 0, False
            while True:
                out["frames"].append(obs["stereo"][:, -1].copy())
                out["pose"].append(env.relative_pose("exact"))
                out["pose_estimate"].append(env.relative_pose("estimate"))
                out["episode"].append(ep)
                out["step"].append(t)
                out["mode"].append(mode)
                if done:
                    break
                action = obs["plan_action"]
                if MODES[mode] == "residual_random" and obs["contact_phase"] == 1:
                    u = rng.uniform(-1.0, 1.0, 6)
                    action = (1.0 - RESIDUAL_BETA) * action + RESIDUAL_BETA * u
                elif MODES[mode] == "random" and t >= switch:
                    action = rng.uniform(-1.0, 1.0, 6)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
                t += 1
            bar.set_postfix(frames=len(out["frames"]))
    finally:
        env.close()
    arrays = {k: np.stack(v) if k == "frames" else np.asarray(v) for k, v in out.items()}
    for k in ("pose", "pose_estimate"):
        arrays[k] = arrays[k].astype(np.float32)
    return arrays


def _batches(n: int, batch_size: int, gen: torch.Generator):
    perm = torch.randperm(n, generator=gen)
    for i in range(0, n, batch_size):
        yield perm[i:i + batch_size]


def _stack(frames: np.ndarray, idx: torch.Tensor | slice) -> torch.Tensor:
    """Frames ``(M, 2, H, W, 3)`` -> encoder input ``(B, 2, 1, H, W, 3)`` uint8."""
    return torch.from_numpy(np.ascontiguousarray(frames[idx.numpy() if isinstance(idx, torch.Tensor) else idx]))[:, :, None]


@torch.no_grad()
def encode_frames(encoder: torch.nn.Module, frames: np.ndarray, batch: int = 256) -> np.ndarray:
    """Features of every frame ``(M, 2, H, W, 3)`` -> ``(M, D)`` (eval mode)."""
    encoder.eval()
    return np.concatenate([encoder(_stack(frames, slice(i, i + batch))).numpy()
                           for i in range(0, len(frames), batch)]) if len(frames) else np.zeros((0, encoder.features_dim))


@torch.no_grad()
def predict_poses(encoder: StereoPoseEncoder, frames: np.ndarray, batch: int = 256) -> np.ndarray:
    """The pose design's pose estimates ``(M, 6)`` (m, rad)."""
    encoder.eval()
    return np.concatenate([encoder.predict_pose(_stack(frames, slice(i, i + batch))).numpy()
                           for i in range(0, len(frames), batch)])


def train_vision_encoder(design: str, frames: np.ndarray, pose: np.ndarray, epochs: int = 16,
                         batch_size: int = 64, lr: float = 1e-3, seed: int = 0, latent_dim: int | None = None,
                         progress: bool = True) -> tuple[torch.nn.Module, dict]:
    """Train one encoder design on training frames; returns ``(encoder, training metrics)``.

    ``"pose"``: Huber loss (:data:`HUBER_BETA`) between the head and the normalised pose
    (:meth:`StereoPoseEncoder.normalise`: asinh-scaled position, standardised rotation; the
    statistics of the training labels are kept in the encoder's buffers). ``"autoencoder"``:
    reconstruction MSE of the half-resolution views. Adam with a cosine learning-rate decay to
    zero; seeded (initialisation and shuffling), the global torch RNG is left untouched.

    Args:
        design: ``"pose"`` or ``"autoencoder"``.
        frames: uint8 ``(M, 2, H, W, 3)``.
        pose: float32 ``(M, 6)`` exact poses (the labels; unused by the autoencoder).
        epochs, batch_size, lr, seed: training settings.
        latent_dim: bottleneck size (default: the design's).
        progress: show a tqdm bar.
    """
    if design not in DESIGNS:
        raise ValueError(f"design={design!r} is not valid; allowed: {sorted(DESIGNS)}")
    if epochs < 1 or batch_size < 1 or not lr > 0:
        raise ValueError(f"need epochs >= 1, batch_size >= 1, lr > 0; got {epochs}, {batch_size}, {lr}")
    if frames.ndim != 5 or frames.dtype != np.uint8 or len(frames) != len(pose) or len(frames) < 2:
        raise ValueError(f"frames must be uint8 (M >= 2, 2, H, W, 3) with one pose each; got {frames.shape} "
                         f"{frames.dtype} and {pose.shape}")
    in_shape = (frames.shape[1], 1, *frames.shape[2:])
    kwargs = {} if latent_dim is None else {"latent_dim": int(latent_dim)}
    gen = torch.Generator().manual_seed(seed)
    n_steps = epochs * math.ceil(len(frames) / batch_size)
    losses = []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = DESIGNS[design](in_shape, **kwargs)
        if design == "pose":
            model.set_normalisation(pose)
            target = model.normalise(torch.from_numpy(pose).float())
        opt = torch.optim.Adam(model.parameters(), lr=lr)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 0.5 * (1.0 + math.cos(math.pi * i / n_steps)))
        bar = tqdm(range(epochs), desc=f"vision encoder ({design})", disable=not progress, unit="epoch")
        for _ in bar:
            model.train()
            total, count = 0.0, 0
            for idx in _batches(len(frames), batch_size, gen):
                x = _stack(frames, idx)
                if design == "pose":
                    loss = torch.nn.functional.smooth_l1_loss(model.normalised_pose(x), target[idx], beta=HUBER_BETA)
                else:
                    loss = model.loss(x)
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(idx)
                count += len(idx)
            losses.append(total / count)
            bar.set_postfix(loss=f"{losses[-1]:.4f}")
    model.eval()
    return model, {"epoch_train_loss": [round(v, 6) for v in losses], "n_train": int(len(frames)),
                   "n_parameters": int(sum(p.numel() for p in model.parameters()))}


def ridge_probe(train_x: np.ndarray, train_y: np.ndarray, alpha: float = 1e-3):
    """Least-squares map features -> pose with a ridge penalty (features standardised, bias free).

    Returns a function ``x -> y``. How much of the pose a frozen feature vector holds linearly.
    """
    mu, sd = train_x.mean(0), np.maximum(train_x.std(0), 1e-8)
    z = np.concatenate([(train_x - mu) / sd, np.ones((len(train_x), 1))], axis=1).astype(np.float64)
    reg = alpha * len(z) * np.eye(z.shape[1])
    reg[-1, -1] = 0.0
    w = np.linalg.solve(z.T @ z + reg, z.T @ train_y.astype(np.float64))

    def predict(x: np.ndarray) -> np.ndarray:
        zx = np.concatenate([(x - mu) / sd, np.ones((len(x), 1))], axis=1)
        return (zx @ w).astype(np.float32)

    return predict


def _angle_deg(rv_a: np.ndarray, rv_b: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rel = Rotation.from_rotvec(rv_a.astype(np.float64)).inv() * Rotation.from_rotvec(rv_b.astype(np.float64))
    return np.degrees(rel.magnitude())


def pose_errors(pred: np.ndarray, true: np.ndarray, subsets: Mapping[str, np.ndarray] | None = None) -> dict:
    """Position (mm) and rotation (degrees) errors of pose estimates, overall and per subset.

    Position: the Euclidean distance of the tip estimates (mean, median, p90) and the mean absolute
    error per axis ``l_y, l_z, l_x``; rotation: the geodesic angle between the estimated and the true
    relative rotation (mean, median, p90).

    Args:
        pred, true: ``(M, 6)`` poses (m, rotation vector rad).
        subsets: name -> boolean mask ``(M,)``; ``"all"`` is always included.
    """
    pos = np.linalg.norm(pred[:, :3] - true[:, :3], axis=1) * 1e3
    axis = np.abs(pred[:, :3] - true[:, :3]) * 1e3
    ang = _angle_deg(pred[:, 3:], true[:, 3:])
    out = {}
    for name, mask in {"all": np.ones(len(pred), bool), **dict(subsets or {})}.items():
        if not mask.any():
            out[name] = {"n": 0}
            continue
        p, a, ax = pos[mask], ang[mask], axis[mask]
        out[name] = {"n": int(mask.sum()),
                     "pos_mm_mean": float(p.mean()), "pos_mm_median": float(np.median(p)),
                     "pos_mm_p90": float(np.percentile(p, 90)),
                     "abs_mm_l_y": float(ax[:, 0].mean()), "abs_mm_l_z": float(ax[:, 1].mean()),
                     "abs_mm_l_x": float(ax[:, 2].mean()),
                     "rot_deg_mean": float(a.mean()), "rot_deg_median": float(np.median(a)),
                     "rot_deg_p90": float(np.percentile(a, 90))}
    return out


def heldout_subsets(data: Mapping[str, np.ndarray], depth: float) -> dict[str, np.ndarray]:
    """Masks of the held-out frames: near the mouth (``l_x < depth + 2 cm``: where beta > 0 and the
    residual acts), farther away, and per driver mode."""
    lx = data["pose"][:, 2]
    subsets = {"near_mouth": lx < depth + NEAR_MOUTH, "far": lx >= depth + NEAR_MOUTH}
    subsets.update({f"mode_{name}": data["mode"] == i for i, name in enumerate(MODES)})
    return subsets


def evaluate_design(encoder: torch.nn.Module, train: Mapping[str, np.ndarray], heldout: Mapping[str, np.ndarray],
                    depth: float) -> dict:
    """Held-out pose errors of an encoder: the pose head (pose design) or a ridge probe on the
    frozen features fitted on the training frames (either design)."""
    subsets = heldout_subsets(heldout, depth)
    out = {}
    if isinstance(encoder, StereoPoseEncoder):
        out["pose_head"] = pose_errors(predict_poses(encoder, heldout["frames"]), heldout["pose"], subsets)
    probe = ridge_probe(encode_frames(encoder, train["frames"]), train["pose"])
    out["ridge_probe"] = pose_errors(probe(encode_frames(encoder, heldout["frames"])), heldout["pose"], subsets)
    return out


def reference_errors(train: Mapping[str, np.ndarray], heldout: Mapping[str, np.ndarray], depth: float) -> dict:
    """Anchors on the same held-out frames: the training mean pose (no vision at all) and the
    planner's own pose estimate (default noise; exact in the planner_exact episodes)."""
    subsets = heldout_subsets(heldout, depth)
    const = np.broadcast_to(train["pose"].mean(0), heldout["pose"].shape)
    return {"mean_pose": pose_errors(const, heldout["pose"], subsets),
            "planner_estimate": pose_errors(heldout["pose_estimate"], heldout["pose"], subsets)}


def load_or_collect(env_id: str, n_episodes: int, seed: int, env_kwargs: Mapping[str, Any] | None, horizon: int,
                    cache: str | Path | None, progress: bool) -> dict[str, np.ndarray]:
    """:func:`collect_vision_frames`, kept in ``cache`` (an ``.npz``) when given and reused if its
    settings match."""
    settings = json.dumps({"env_id": env_id, "n_episodes": n_episodes, "seed": seed, "horizon": horizon,
                           "env_kwargs": dict(env_kwargs or {})}, sort_keys=True, default=str)
    if cache is not None and Path(cache).is_file():
        with np.load(cache) as z:
            if str(z["settings"]) == settings:
                return {k: z[k] for k in z.files if k != "settings"}
    data = collect_vision_frames(env_id, n_episodes, seed, env_kwargs, horizon, progress)
    if cache is not None:
        Path(cache).parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache, settings=np.array(settings), **data)
    return data


def pretrain_vision_encoder(env_id: str, out: str | Path, design: str = "pose", n_episodes: int = 120,
                            heldout_episodes: int = 24, epochs: int = 16, batch_size: int = 64, lr: float = 1e-3,
                            seed: int = 0, latent_dim: int | None = None, horizon: int = 120,
                            env_kwargs: Mapping[str, Any] | None = None, cache_dir: str | Path | None = None,
                            progress: bool = True, command: str | None = None) -> dict:
    """Collect frames, train one design, score it on held-out episodes, write the weights and JSON.

    Training episodes use seeds ``seed .. seed + n_episodes - 1``, held-out episodes
    ``seed + 100000 ..`` (never trained on). Writes ``out`` (loadable with
    :func:`~embodied_algos.residual_sac.vision.load_vision_encoder`, float16 tensors) and ``out``
    with suffix ``.json``: the data, settings, training losses, held-out pose errors of the design
    (pose head and/or ridge probe, from the float16 weights as shipped) beside the anchors (mean
    pose, the planner's estimate), timings and the package version.

    Args:
        env_id: insertion env id (its task picks the scene).
        out: weights path.
        design: ``"pose"`` (shipped) or ``"autoencoder"``.
        n_episodes, heldout_episodes: episodes collected for training / for the held-out scores.
        epochs, batch_size, lr, seed, latent_dim: training settings.
        horizon: collection episode limit.
        env_kwargs: extra env arguments for the collection.
        cache_dir: keep the collected frames there (``.npz``) and reuse them on a rerun.
        progress: progress bars.
        command: the command line to record in the JSON.

    Returns:
        The meta dict written to the JSON.
    """
    from embodied_algos import __version__
    from embodied_envs.insertion.geometry import get_geometry

    if design not in DESIGNS:
        raise ValueError(f"design={design!r} is not valid; allowed: {sorted(DESIGNS)}")
    if heldout_episodes < 1:
        raise ValueError(f"heldout_episodes={heldout_episodes!r} must be >= 1")
    task = insertion_task(env_id)
    depth = get_geometry(task).depth
    out = Path(out)
    cache = None if cache_dir is None else Path(cache_dir)
    t0 = time.perf_counter()
    train = load_or_collect(env_id, n_episodes, seed, env_kwargs, horizon,
                            cache and cache / f"{task}_train_s{seed}_n{n_episodes}.npz", progress)
    heldout = load_or_collect(env_id, heldout_episodes, seed + HELDOUT_SEED_OFFSET, env_kwargs, horizon,
                              cache and cache / f"{task}_heldout_s{seed}_n{heldout_episodes}.npz", progress)
    t1 = time.perf_counter()
    model, train_metrics = train_vision_encoder(design, train["frames"], train["pose"], epochs, batch_size, lr,
                                                seed, latent_dim, progress)
    t2 = time.perf_counter()
    save_vision_encoder(model, out)  # float16, then score exactly what ships
    from embodied_algos.residual_sac.vision import load_vision_encoder

    shipped = load_vision_encoder(out)
    errors = evaluate_design(shipped, train, heldout, depth)
    t3 = time.perf_counter()
    meta = {
        "env_id": env_id, "task": task, "design": design, "config": shipped.config(),
        "features_dim": int(shipped.features_dim),
        "feature_layout": (["pose_l_y_m", "pose_l_z_m", "pose_l_x_m", "pose_rx_rad", "pose_ry_rad", "pose_rz_rad"]
                           + [f"latent_{i}" for i in range(shipped.features_dim - 6)]
                           if design == "pose" else [f"latent_{i}" for i in range(shipped.features_dim)]),
        "data": {"n_train_frames": int(len(train["frames"])), "n_heldout_frames": int(len(heldout["frames"])),
                 "train_seeds": [seed, seed + n_episodes - 1],
                 "heldout_seeds": [seed + HELDOUT_SEED_OFFSET, seed + HELDOUT_SEED_OFFSET + heldout_episodes - 1],
                 "modes": list(MODES), "horizon": horizon, "env_kwargs": dict(env_kwargs or {})},
        "settings": {"epochs": epochs, "batch_size": batch_size, "lr": lr, "seed": seed,
                     "latent_dim": latent_dim, "storage": "float16"},
        "training": train_metrics,
        "heldout_errors": errors,
        "reference_errors": reference_errors(train, heldout, depth),
        "timing_s": {"collect": round(t1 - t0, 1), "train": round(t2 - t1, 1), "evaluate": round(t3 - t2, 1)},
        "torch_threads": torch.get_num_threads(),
        "command": command,
        "version": __version__,
    }
    save_vision_encoder(model, out, meta)
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return meta


def summary_lines(meta: Mapping[str, Any]) -> list[str]:
    """Human-readable held-out pose errors of a :func:`pretrain_vision_encoder` result."""
    lines = [f"{meta['env_id']} design={meta['design']}: {meta['data']['n_train_frames']} training frames, "
             f"{meta['data']['n_heldout_frames']} held-out; features_dim {meta['features_dim']}"]
    rows = [(f"{meta['design']} {k}", v) for k, v in meta["heldout_errors"].items()]
    rows += [(f"reference {k}", v) for k, v in meta["reference_errors"].items()]
    for name, err in rows:
        for subset in ("all", "near_mouth"):
            e = err[subset]
            if e.get("n"):
                lines.append(f"  {name:<28} {subset:<10} pos {e['pos_mm_mean']:6.2f} mm mean / {e['pos_mm_median']:6.2f} "
                             f"median (l_y {e['abs_mm_l_y']:.2f}, l_z {e['abs_mm_l_z']:.2f}, l_x {e['abs_mm_l_x']:.2f}); "
                             f"rot {e['rot_deg_mean']:5.2f} deg mean / {e['rot_deg_median']:5.2f} median  (n={e['n']})")
    return lines

