"""Replay memory of 8-frame stereo stacks: SB3's DictReplayBuffer against FrameStackReplayBuffer.

Runs the model-based planner alone (``action = obs["plan_action"]``) on
``embodied_envs/RJ45Insertion-v0`` in pixel mode (exact receptacle pose, so episodes end in
success after ~50 steps) for ``--steps`` steps, feeding both buffers every transition the way
SB3's ``_store_transition`` does (terminal observation as ``next_obs``). Both buffers hold
exactly ``--steps`` transitions. Reports allocated bytes per transition (and the marginal bytes
per extra transition of capacity, the large-buffer figure), frames actually written, ``add``
time, and ``sample(batch)`` time for both; checks that both return identical batches.

    python benchmarks/replay_memory.py [--steps 400] [--batch 128] [--reps 30]
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch as th  # noqa: E402
from results_io import write_json  # noqa: E402
from stable_baselines3.common.buffers import DictReplayBuffer  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import embodied_envs  # noqa: E402,F401  (registers the ids)
from embodied_algos.residual_sac.replay import FrameStackReplayBuffer, buffer_nbytes  # noqa: E402

ENV_ID = "embodied_envs/RJ45Insertion-v0"


def make_buffers(space, action_space, size: int) -> dict:
    """A naive DictReplayBuffer and a FrameStackReplayBuffer of the same capacity."""
    return {
        "naive": DictReplayBuffer(size, space, action_space, device="cpu"),
        "frame_stack": FrameStackReplayBuffer(size, space, action_space, device="cpu"),
    }


def fill(vec: DummyVecEnv, buffers: dict, steps: int) -> tuple[int, dict]:
    """Planner rollout; add every transition to each buffer. Return episodes ended, add times."""
    add_s = dict.fromkeys(buffers, 0.0)
    episodes = 0
    obs = vec.reset()
    for _ in range(steps):
        action = obs["plan_action"].copy()
        new_obs, reward, dones, infos = vec.step(action)
        next_obs = copy.deepcopy(new_obs)
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                for key in next_obs:
                    next_obs[key][i] = infos[i]["terminal_observation"][key]
        for name, buf in buffers.items():
            args = (copy.deepcopy(obs), copy.deepcopy(next_obs), action, reward.copy(),
                    dones.copy(), copy.deepcopy(infos))
            t0 = time.perf_counter()
            buf.add(*args)
            add_s[name] += time.perf_counter() - t0
        episodes += int(dones.sum())
        obs = new_obs
    return episodes, add_s


def time_sample(buf, batch: int, reps: int, seed: int) -> list[float]:
    """Wall time (ms) of ``buf.sample(batch)`` over ``reps`` calls after 3 warm-up calls."""
    np.random.seed(seed)
    for _ in range(3):
        buf.sample(batch)
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        buf.sample(batch)
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def identical_batches(buffers: dict, batch: int, seeds: range) -> bool:
    """Whether both buffers return bitwise equal batches under the same NumPy seeds."""
    for seed in seeds:
        got = []
        for buf in buffers.values():
            np.random.seed(seed)
            got.append(buf.sample(batch))
        a, b = got
        for field in ("observations", "next_observations"):
            da, db = getattr(a, field), getattr(b, field)
            if list(da) != list(db) or not all(th.equal(da[k], db[k]) for k in da):
                return False
        if not all(th.equal(getattr(a, f), getattr(b, f)) for f in ("actions", "dones", "rewards")):
            return False
    return True


def marginal_bytes(space, action_space, size: int) -> dict:
    """Allocated bytes per extra transition of capacity (from capacities ``size`` and ``2 size``)."""
    out = {}
    for name in ("naive", "frame_stack"):
        small = buffer_nbytes(make_buffers(space, action_space, size)[name])
        large = buffer_nbytes(make_buffers(space, action_space, 2 * size)[name])
        out[name] = (large - small) / size
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="planner steps = buffer size")
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--reps", type=int, default=30, help="timed sample() calls per buffer")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/replay_memory.json")
    parser.add_argument("--note", default="", help="free text stored in the JSON (e.g. load)")
    args = parser.parse_args()
    th.set_num_threads(1)

    vec = DummyVecEnv([lambda: gym.make(ENV_ID, pose_noise=(0.0, 0.0), grasp_noise=0.0)])
    vec.seed(args.seed)
    buffers = make_buffers(vec.observation_space, vec.action_space, args.steps)
    t0 = time.perf_counter()
    episodes, add_s = fill(vec, buffers, args.steps)
    rollout_s = time.perf_counter() - t0
    vec.close()
    ours: FrameStackReplayBuffer = buffers["frame_stack"]
    assert ours.full and buffers["naive"].full

    rows = {}
    for name, buf in buffers.items():
        times = time_sample(buf, args.batch, args.reps, args.seed)
        rows[name] = {
            "bytes_total": buffer_nbytes(buf),
            "bytes_per_transition": buffer_nbytes(buf) / args.steps,
            "add_ms_per_transition": add_s[name] / args.steps * 1e3,
            "sample_ms_median": statistics.median(times),
            "sample_ms_mean": statistics.fmean(times),
            "sample_ms_min": min(times),
        }
    marginal = marginal_bytes(vec.observation_space, vec.action_space, args.steps)
    for name in rows:
        rows[name]["marginal_bytes_per_transition"] = marginal[name]
    frame_bytes = ours.frames.itemsize * int(np.prod(ours.frame_shape))
    rows["frame_stack"].update({
        "frame_capacity": ours.frame_capacity,
        "frames_written": ours.frames_written,
        "frames_written_per_transition": ours.frames_written / args.steps,
        "frame_bytes": frame_bytes,
    })
    same = identical_batches(buffers, args.batch, range(3))
    ratio = rows["naive"]["bytes_per_transition"] / rows["frame_stack"]["bytes_per_transition"]
    ratio_marginal = marginal["naive"] / marginal["frame_stack"]

    print(f"{ENV_ID} pixels, planner, {args.steps} steps, {episodes} episodes ended, "
          f"rollout {rollout_s:.1f} s")
    print(f"{'buffer':<13}{'bytes/transition':>18}{'marginal B/tr':>15}{'add ms':>9}"
          f"{'sample ms (median)':>20}")
    for name, r in rows.items():
        print(f"{name:<13}{r['bytes_per_transition']:>18,.0f}"
              f"{r['marginal_bytes_per_transition']:>15,.0f}{r['add_ms_per_transition']:>9.3f}"
              f"{r['sample_ms_median']:>20.2f}")
    print(f"ratio naive/ours: {ratio:.1f}x at capacity {args.steps}, {ratio_marginal:.1f}x marginal;"
          f" frames written {ours.frames_written} for {args.steps} transitions;"
          f" identical batches: {same}")
    result = {
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpus": os.cpu_count(), "torch_threads": th.get_num_threads()},
        "env_id": ENV_ID, "env_kwargs": {"pose_noise": [0.0, 0.0], "grasp_noise": 0.0},
        "policy": "planner (obs['plan_action'])",
        "steps": args.steps, "buffer_size": args.steps, "episodes_ended": episodes,
        "batch_size": args.batch, "sample_reps": args.reps, "seed": args.seed,
        "rollout_s": rollout_s,
        "buffers": rows,
        "ratio_bytes_per_transition": ratio,
        "ratio_marginal_bytes_per_transition": ratio_marginal,
        "identical_batches": same,
        "note": args.note,
    }
    write_json(result, args.out)


if __name__ == "__main__":
    main()
