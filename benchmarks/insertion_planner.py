"""Planner-only success rates of the insertion tasks (the physics bar of issues 4 and 39).

For each task, runs the model-based planner alone (``action = obs["plan_action"]``) for
``--episodes`` seeded episodes (seeds 0..N-1) with the exact receptacle pose and with the
default pose noise, and records success (full insertion without a stop), the stops (force
reflex, joint limits, divergence), episode length, the peak of the filtered external force the
reflex watches (norm and insertion axis; median / p95 / max over episodes), the peak raw wrist
force (max over every 1 ms substep), deepest part/receptacle penetration. Prints a table and
writes JSON.

    python benchmarks/insertion_planner.py --episodes 50
    python benchmarks/insertion_planner.py --episodes 50 --unlimited   # the env before issue 39
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import embodied_envs  # noqa: E402,F401

IDS = {"rj45": "embodied_envs/RJ45Insertion-v0", "sfp": "embodied_envs/SFPInsertion-v0"}
SETTINGS = {"exact": dict(pose_noise=(0.0, 0.0), grasp_noise=0.0), "default_noise": {}}
#: the env as it was before issue 39: no reflex, rigid weld, no mating resistance, the kp law
UNLIMITED = dict(force_limit=None, latch_force=None, grasp="rigid", kp=300.0)


def _q(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def run(task: str, setting: str, episodes: int, env_kwargs: dict | None = None) -> dict:
    """Planner-only statistics for one task and noise setting."""
    env = gym.make(IDS[task], obs_mode="state", **SETTINGS[setting], **(env_kwargs or {}))
    sim = env.unwrapped.sim
    succ, lengths, peaks, pens, diverged = [], [], [], [], 0
    ext_norm, ext_axial, stops = [], [], {}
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
        succ.append(bool(info["is_success"]))
        diverged += bool(info["sim_diverged"])
        reason = info.get("stop_reason")
        if reason:
            stops[reason] = stops.get(reason, 0) + 1
        lengths.append(sim.timestep)
        peaks.append(sim.episode_peak_force)
        ext_norm.append(float(sim.episode_peak_ext_norm))
        ext_axial.append(float(sim.episode_peak_ext[2]))
        pens.append(pen)
    wall = time.perf_counter() - t0
    env.close()
    return {
        "task": task, "setting": setting, "episodes": episodes, "env_kwargs": env_kwargs or {},
        "pose_noise": list(sim.pose_noise), "grasp_noise": sim.grasp_noise,
        "force_limit": None if sim.force_limit is None else sim.force_limit.tolist(),
        "latch_force": sim.latch_force, "grasp": sim.grasp,
        "success_rate": float(np.mean(succ)), "successes": int(np.sum(succ)),
        "reflex_stop_rate": stops.get("reflex", 0) / episodes, "stops": stops,
        "diverged": diverged,
        "peak_ext_force_median_N": _q(ext_norm, 50), "peak_ext_force_p95_N": _q(ext_norm, 95),
        "peak_ext_force_max_N": float(np.max(ext_norm)),
        "peak_axial_force_median_N": _q(ext_axial, 50), "peak_axial_force_p95_N": _q(ext_axial, 95),
        "peak_axial_force_max_N": float(np.max(ext_axial)),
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
    p.add_argument("--out", default=None,
                   help="JSON path (default benchmarks/results/insertion_planner_limited.json, or "
                        "insertion_planner_unlimited.json with --unlimited)")
    p.add_argument("--unlimited", action="store_true",
                   help="the env before issue 39: no reflex, rigid weld, no mating force, kp law")
    args = p.parse_args()
    kwargs = UNLIMITED if args.unlimited else {}
    out = args.out or ("benchmarks/results/insertion_planner_"
                       + ("unlimited" if args.unlimited else "limited") + ".json")
    rows = [run(t, s, args.episodes, kwargs) for t in args.tasks for s in SETTINGS]
    print(f"{'task':5} {'setting':14} {'success':>8} {'reflex':>7} {'ext F med':>9} {'p95':>6} "
          f"{'max':>6} {'axial p95':>9} {'raw F max':>9} {'pen max mm':>10} {'div':>4}")
    for r in rows:
        print(f"{r['task']:5} {r['setting']:14} {r['success_rate']:8.2f} {r['reflex_stop_rate']:7.2f} "
              f"{r['peak_ext_force_median_N']:9.1f} {r['peak_ext_force_p95_N']:6.1f} "
              f"{r['peak_ext_force_max_N']:6.1f} {r['peak_axial_force_p95_N']:9.1f} "
              f"{r['peak_force_max_N']:9.1f} {r['penetration_max_mm']:10.4f} {r['diverged']:4d}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "cpus": os.cpu_count(),
                               "command": "python " + " ".join(sys.argv),
                               "results": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
