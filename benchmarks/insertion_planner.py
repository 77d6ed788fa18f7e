"""Planner-only success rates of the insertion tasks (the physics bar of issue 4).

For each task, runs the model-based planner alone (``action = obs["plan_action"]``) for
``--episodes`` seeded episodes (seeds 0..N-1) with the exact receptacle pose and with the
default pose noise, and records success, episode length, peak wrist force (max over every 1 ms
substep), deepest part/receptacle penetration and divergences. Prints a table and writes JSON.

    python benchmarks/insertion_planner.py --episodes 50
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import embodied_envs  # noqa: E402,F401

IDS = {"rj45": "embodied_envs/RJ45Insertion-v0", "sfp": "embodied_envs/SFPInsertion-v0"}
SETTINGS = {"exact": dict(pose_noise=(0.0, 0.0), grasp_noise=0.0), "default_noise": {}}


def run(task: str, setting: str, episodes: int) -> dict:
    """Planner-only statistics for one task and noise setting."""
    env = gym.make(IDS[task], obs_mode="state", **SETTINGS[setting])
    sim = env.unwrapped.sim
    succ, lengths, peaks, pens, diverged = [], [], [], [], 0
    t0 = time.perf_counter()
    steps = 0
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        pen = 0.0
        while True:
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            steps += 1
            pen = max(pen, sim.max_penetration())
            if term or trunc:
                break
        succ.append(bool(info["success"]))
        diverged += bool(info["sim_diverged"])
        lengths.append(sim.timestep)
        peaks.append(sim.episode_peak_force)
        pens.append(pen)
    wall = time.perf_counter() - t0
    env.close()
    return {
        "task": task, "setting": setting, "episodes": episodes,
        "pose_noise": list(sim.pose_noise), "grasp_noise": sim.grasp_noise,
        "success_rate": float(np.mean(succ)), "successes": int(np.sum(succ)),
        "diverged": diverged,
        "mean_length_success": float(np.mean([n for n, s in zip(lengths, succ) if s])) if any(succ) else None,
        "peak_force_max_N": float(np.max(peaks)), "peak_force_p95_N": float(np.percentile(peaks, 95)),
        "peak_force_median_N": float(np.median(peaks)),
        "penetration_max_mm": float(np.max(pens) * 1e3),
        "steps_per_s": steps / wall,
    }


def main() -> None:
    """Command line entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--tasks", nargs="+", default=sorted(IDS), choices=sorted(IDS))
    p.add_argument("--out", default="benchmarks/results/insertion_planner.json")
    args = p.parse_args()
    rows = [run(t, s, args.episodes) for t in args.tasks for s in SETTINGS]
    print(f"{'task':5} {'setting':14} {'success':>8} {'peak F max':>11} {'p95':>7} {'pen max mm':>11} {'div':>4}")
    for r in rows:
        print(f"{r['task']:5} {r['setting']:14} {r['success_rate']:8.2f} {r['peak_force_max_N']:11.1f} "
              f"{r['peak_force_p95_N']:7.1f} {r['penetration_max_mm']:11.4f} {r['diverged']:4d}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "cpus": os.cpu_count(),
                               "results": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
