"""Pixel-mode ResidualSAC training speed, and the state-mode speed in the same run.

Builds the paper's pixel configuration (``zoo_configs/residual_sac.yml``, RJ45Insertion-v0:
stereo 2 x 8 x 84 x 84, DrQ policy, FrameStackReplayBuffer, batch 128, 1 update per step) and
the state configuration, collects ``--warmup`` steps, then times ``--steps`` training steps
(env step + one gradient update each). Prints and writes training steps/s, the time one update
takes, and the wall time that the paper's 1.25 M steps would need at that speed.

    python benchmarks/residual_sac_pixel_throughput.py --steps 60
    python benchmarks/residual_sac_pixel_throughput.py --modes state --steps 30 --threads 1 \
        --out benchmarks/results/residual_sac_state_throughput.json    # the state mode alone
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from results_io import write_json  # noqa: E402

import embodied_algos  # noqa: E402,F401
from embodied_algos.residual_sac.residual_sac import ResidualSAC  # noqa: E402
from embodied_algos.zoo import ZOO_CONFIGS, evaluated_yaml_value, register_with_rl_zoo  # noqa: E402

PAPER_STEPS = 500 * 2500


def build(env_id: str, buffer_size: int) -> ResidualSAC:
    """The shipped zoo configuration for ``env_id`` (policy_kwargs evaluated like rl_zoo3 does)."""
    register_with_rl_zoo()
    section = dict(yaml.safe_load((ZOO_CONFIGS / "residual_sac.yml").read_text())[env_id])
    for key in ("policy_kwargs", "replay_buffer_class"):
        section[key] = evaluated_yaml_value(env_id, key, section.get(key))
    for key in ("n_timesteps", "env_kwargs"):
        section.pop(key, None)
    section["buffer_size"] = buffer_size
    policy = section.pop("policy")
    return ResidualSAC(policy, gym.make(env_id), device="cpu", seed=0, **section)


def time_training(model: ResidualSAC, warmup: int, steps: int) -> dict:
    model.learning_starts = warmup
    t0 = time.perf_counter()
    model.learn(warmup)
    collect = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    train = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.train(gradient_steps=max(5, steps // 10), batch_size=model.batch_size)
    update = (time.perf_counter() - t0) / max(5, steps // 10)
    sps = steps / train
    return {"warmup_steps": warmup, "warmup_env_steps_per_s": warmup / collect, "timed_steps": steps,
            "train_steps_per_s": sps, "update_s": update, "batch_size": model.batch_size,
            "paper_budget_hours": PAPER_STEPS / sps / 3600.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--modes", nargs="+", choices=("pixels", "state"), default=["pixels", "state"],
                        help="which configurations to time (the state mode runs 10x --steps)")
    parser.add_argument("--out", default="benchmarks/results/residual_sac_pixel_throughput.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result = {"machine": platform.platform(), "cpus": os.cpu_count(), "torch_threads": args.threads,
              "paper_steps": PAPER_STEPS, "command": "python " + " ".join(sys.argv)}
    for name, env_id, steps in (("pixels", "embodied_envs/RJ45Insertion-v0", args.steps),
                                ("state", "embodied_envs/RJ45InsertionState-v0", args.steps * 10)):
        if name not in args.modes:
            continue
        model = build(env_id, buffer_size=args.warmup + steps + 10)
        result[name] = {"env_id": env_id, **time_training(model, args.warmup, steps)}
        r = result[name]
        print(f"{name:>6}: {r['train_steps_per_s']:.2f} training steps/s ({r['update_s'] * 1e3:.0f} ms per update, "
              f"batch {r['batch_size']}); 1.25 M steps would take {r['paper_budget_hours']:.0f} h here")
        model.env.close()
    if "pixels" in result and "state" in result:
        result["pixels_vs_state_ratio"] = result["pixels"]["train_steps_per_s"] / result["state"]["train_steps_per_s"]
    write_json(result, args.out)


if __name__ == "__main__":
    main()
