"""Env steps/s of the insertion envs against robosuite's stock Lift, in the same run.

Measures, on this machine:

* ``lift``: robosuite ``Lift`` with a Panda, its default OSC_POSE controller, 1 ms physics
  (``robosuite.macros.SIMULATION_TIMESTEP = 0.001``), 20 Hz control, no cameras;
* ``<task>_state``: ``InsertionGymEnv(obs_mode="state")`` (1 ms physics, 20 Hz, impedance
  controller at every substep), planner actions, resets included;
* ``<task>_pixels``: the same with both 84x84 wrist cameras rendered every step;
* the frame cost: milliseconds to render the stereo pair.

Prints a table with the ratio to Lift and writes JSON, in wall-clock steps/s and in steps per
CPU-second of this process (the latter is robust to other processes sharing the cores; on an idle
machine the two agree). ``--profile`` adds a cProfile summary of the state-mode loop.

    python benchmarks/insertion_throughput.py
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from results_io import write_json  # noqa: E402

import embodied_envs  # noqa: E402,F401

IDS = {"rj45": "embodied_envs/RJ45Insertion-v0", "sfp": "embodied_envs/SFPInsertion-v0"}


def bench_lift(steps: int, warmup: int, seed: int = 0) -> dict:
    """Stock robosuite Lift at 1 ms physics, 20 Hz, no cameras."""
    import robosuite
    import robosuite.macros as macros

    # robosuite re-reads the macro on every hard reset (Lift's default), so it stays set
    # for the whole measurement and is restored afterwards
    old = macros.SIMULATION_TIMESTEP
    macros.SIMULATION_TIMESTEP = 0.001
    try:
        env = robosuite.make("Lift", robots="Panda", has_renderer=False,
                             has_offscreen_renderer=False, use_camera_obs=False,
                             control_freq=20, horizon=steps + warmup + 10, seed=seed)
        ctrl = env.robots[0].part_controllers["right"]
        rng = np.random.default_rng(seed)
        env.reset()
        low, high = env.action_spec
        acts = rng.uniform(-0.3, 0.3, (steps + warmup, len(low)))
        for a in acts[:warmup]:
            env.step(a)
        t0, c0 = time.perf_counter(), time.process_time()
        for a in acts[warmup:]:
            env.step(a)
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        res = {"steps_per_s": steps / dt, "cpu_steps_per_s": steps / cpu, "physics_dt": env.model_timestep,
               "model_opt_timestep": float(env.sim.model.opt.timestep),
               "substeps": int(round(env.control_timestep / env.model_timestep)),
               "controller": type(ctrl).__name__, "controller_name": getattr(ctrl, "name", "")}
        env.close()
    finally:
        macros.SIMULATION_TIMESTEP = old
    return res


def bench_insertion(task: str, obs_mode: str, steps: int, warmup: int, seed: int = 0) -> dict:
    """Gymnasium insertion env driven by its planner, resets included."""
    env = gym.make(IDS[task], obs_mode=obs_mode)
    obs, _ = env.reset(seed=seed)
    resets = 0

    def loop(n: int) -> None:
        nonlocal obs, resets
        for _ in range(n):
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            if term or trunc:
                obs, _ = env.reset()
                resets += 1

    loop(warmup)
    resets = 0
    t0, c0 = time.perf_counter(), time.process_time()
    loop(steps)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim = env.unwrapped.sim
    res = {"steps_per_s": steps / dt, "cpu_steps_per_s": steps / cpu, "resets": resets,
           "physics_dt": sim.physics_dt,
           "substeps": sim.n_substeps}
    env.close()
    return res


def bench_frames(task: str, n: int) -> dict:
    """Milliseconds to render both 84x84 wrist cameras."""
    env = gym.make(IDS[task], obs_mode="pixels")
    env.reset(seed=0)
    r = env.unwrapped.renderer
    out = np.empty(r.shape, np.uint8)
    for _ in range(10):
        r.render(out=out)
    t0 = time.perf_counter()
    for _ in range(n):
        r.render(out=out)
    ms = (time.perf_counter() - t0) / n * 1e3
    env.close()
    return {"stereo_pair_ms": ms, "per_camera_ms": ms / 2}


def profile_state(task: str, steps: int) -> str:
    """cProfile summary (top 15 by cumulative time) of the state-mode loop."""
    env = gym.make(IDS[task], obs_mode="state")
    obs, _ = env.reset(seed=0)
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(obs["plan_action"])
        if term or trunc:
            obs, _ = env.reset()
    pr.disable()
    env.close()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(15)
    return s.getvalue()


def main() -> None:
    """Command line entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--warmup", type=int, default=40)
    p.add_argument("--tasks", nargs="+", default=sorted(IDS), choices=sorted(IDS))
    p.add_argument("--out", default="benchmarks/results/insertion_throughput.json")
    p.add_argument("--profile", action="store_true")
    args = p.parse_args()

    lift = bench_lift(args.steps, args.warmup)
    rows = {"lift": lift}
    for task in args.tasks:
        for mode in ("state", "pixels"):
            rows[f"{task}_{mode}"] = bench_insertion(task, mode, args.steps, args.warmup)
    frames = {task: bench_frames(task, 200) for task in args.tasks}
    lift2 = bench_lift(args.steps, args.warmup)  # Lift again: bracket the run against drift
    rows["lift_repeat"] = lift2
    base = 0.5 * (lift["steps_per_s"] + lift2["steps_per_s"])
    cpu_base = 0.5 * (lift["cpu_steps_per_s"] + lift2["cpu_steps_per_s"])
    for v in rows.values():
        v["ratio_to_lift"] = v["steps_per_s"] / base
        v["cpu_ratio_to_lift"] = v["cpu_steps_per_s"] / cpu_base

    # wall-clock rates, and rates per CPU-second of this process (robust to other processes
    # sharing the cores; on an idle machine the two agree)
    print(f"{'env':14} {'steps/s':>9} {'x Lift':>7} {'cpu steps/s':>12} {'x Lift':>7}")
    for k, v in rows.items():
        print(f"{k:14} {v['steps_per_s']:9.1f} {v['ratio_to_lift']:7.2f} {v['cpu_steps_per_s']:12.1f} "
              f"{v['cpu_ratio_to_lift']:7.2f}")
    for task, f in frames.items():
        print(f"{task} frame cost: {f['stereo_pair_ms']:.2f} ms per stereo pair "
              f"({f['per_camera_ms']:.2f} ms per 84x84 camera)")
    targets = {f"{t}_state_ge_1.5x_lift": rows[f"{t}_state"]["ratio_to_lift"] >= 1.5
               for t in args.tasks}
    targets.update({f"{t}_state_ge_1.5x_lift_cpu": rows[f"{t}_state"]["cpu_ratio_to_lift"] >= 1.5
                    for t in args.tasks})
    targets.update({f"{t}_pixels_ge_40_steps_per_s": rows[f"{t}_pixels"]["steps_per_s"] >= 40
                    for t in args.tasks})
    print("targets:", targets)
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    result = {"machine": platform.platform(), "cpus": os.cpu_count(), "steps": args.steps,
              "load_average_at_end": load, "lift_baseline_steps_per_s": base,
              "lift_baseline_cpu_steps_per_s": cpu_base, "envs": rows, "frames": frames,
              "targets_met": targets}
    if args.profile:
        prof = profile_state(args.tasks[0], 200)
        print(prof)
        result["profile_top"] = prof
    write_json(result, args.out)


if __name__ == "__main__":
    main()
