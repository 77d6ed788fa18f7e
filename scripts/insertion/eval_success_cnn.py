"""Episode-level check of the vision success detector on held-out seeds.

Runs the planner with ``success_detector="vision"`` (episodes end when the CNN says inserted)
and, at every step, also evaluates the geometric truth. Counts, per task and pose setting:
correct terminations (vision fired while geometrically seated), false terminations (fired while
not seated), misses (seated but the CNN never fired before the time limit) and the delay in
steps between geometric success and the CNN firing. Writes JSON.

    python scripts/insertion/eval_success_cnn.py --episodes 20
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import embodied_envs  # noqa: E402,F401

IDS = {"rj45": "embodied_envs/RJ45Insertion-v0", "sfp": "embodied_envs/SFPInsertion-v0"}
SETTINGS = {"exact": dict(pose_noise=(0.0, 0.0), grasp_noise=0.0), "default_noise": {}}


def evaluate(task: str, setting: str, episodes: int, first_seed: int, consecutive: int) -> dict:
    """Episode-level outcome counts for one task/setting."""
    env = gym.make(IDS[task], obs_mode="pixels", success_detector="vision",
                   vision_consecutive=consecutive, **SETTINGS[setting])
    counts = {"correct": 0, "false_termination": 0, "miss": 0, "true_negative": 0}
    delays, lx_false = [], []
    for seed in range(first_seed, first_seed + episodes):
        obs, _ = env.reset(seed=seed)
        first_geo = None
        t = 0
        while True:
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            t += 1
            if info["geometric_success"] and first_geo is None:
                first_geo = t
            if term or trunc:
                break
        if info["success"]:
            if info["geometric_success"]:
                counts["correct"] += 1
                delays.append(t - first_geo)
            else:
                counts["false_termination"] += 1
                lx_false.append(info["l_x"] * 1e3)
        else:
            counts["miss" if first_geo is not None else "true_negative"] += 1
    env.close()
    return {"task": task, "setting": setting, "episodes": episodes, "first_seed": first_seed,
            "vision_consecutive": consecutive, **counts,
            "mean_delay_steps": float(np.mean(delays)) if delays else None,
            "l_x_mm_at_false_terminations": [round(v, 2) for v in lx_false]}


def main() -> None:
    """Command line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=200_000)
    ap.add_argument("--consecutive", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--out", default="benchmarks/results/insertion_success_cnn_episodes.json")
    args = ap.parse_args()
    rows = [evaluate(t, s, args.episodes, args.first_seed, k)
            for k in args.consecutive for t in IDS for s in SETTINGS]
    for r in rows:
        print(r)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
