"""ResidualSAC training speed on the vision features, against the state mode in the same run.

Builds the shipped zoo configurations (``zoo_configs/residual_sac.yml``) of
``RJ45InsertionVision-v0`` (the frozen stereo encoder's features, F/T, joints: what a camera cell
observes) and ``RJ45InsertionState-v0`` (the privileged pose instead: the anchor, timed in this
run), collects ``--warmup`` steps, then times ``--steps`` training steps (one env step, rendering
and encoding included, and one gradient update each), by the wall clock and per CPU-second of its
own process, and the encoder's time per frame. With ``--pixel-steps N`` it also times N steps of
the paper's end-to-end pixel configuration (``RJ45Insertion-v0``, DrQ encoder through the critic)
in the same run; it always quotes the recorded pixel figure of
``benchmarks/results/residual_sac_pixel_throughput.json`` (0.14 steps/s) beside it.

    python benchmarks/residual_sac_vision_throughput.py --steps 300 --threads 1
    python benchmarks/residual_sac_vision_throughput.py --steps 300 --threads 1 --pixel-steps 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from residual_sac_pixel_throughput import PAPER_STEPS, build  # noqa: E402
from results_io import write_json  # noqa: E402

RECORDED_PIXELS = Path(__file__).resolve().parent / "results" / "residual_sac_pixel_throughput.json"
TARGET_STEPS_PER_S = 20.0
ENCODE_REPS = 200
MODES = {"vision": "embodied_envs/RJ45InsertionVision-v0", "state": "embodied_envs/RJ45InsertionState-v0",
         "pixels": "embodied_envs/RJ45Insertion-v0"}


def time_training(model, warmup: int, steps: int) -> dict:
    """Training steps/s by the wall clock and per CPU-second of this process (the rate a core of
    its own would give: on a shared machine the wall clock also counts the time others ran)."""
    model.learning_starts = warmup
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(warmup)
    collect_wall, collect_cpu = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n_updates = max(5, steps // 10)
    t0, c0 = time.perf_counter(), time.process_time()
    model.train(gradient_steps=n_updates, batch_size=model.batch_size)
    update_wall, update_cpu = (time.perf_counter() - t0) / n_updates, (time.process_time() - c0) / n_updates
    return {"warmup_steps": warmup, "warmup_env_steps_per_s": warmup / collect_wall,
            "warmup_env_steps_per_cpu_s": warmup / collect_cpu, "timed_steps": steps,
            "train_steps_per_s": steps / wall, "train_steps_per_cpu_s": steps / cpu,
            "cpu_share": cpu / wall, "update_s": update_wall, "update_cpu_s": update_cpu,
            "batch_size": model.batch_size, "paper_budget_hours": PAPER_STEPS / (steps / wall) / 3600.0,
            "paper_budget_cpu_hours": PAPER_STEPS / (steps / cpu) / 3600.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300, help="timed training steps of the vision and state modes")
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--pixel-steps", type=int, default=0, help="also time the pixel mode (0: skip)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="benchmarks/results/residual_sac_vision_throughput.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result = {"machine": platform.platform(), "cpus": os.cpu_count(), "torch_threads": args.threads,
              "load_average_start": os.getloadavg(), "paper_steps": PAPER_STEPS, "target_steps_per_s": TARGET_STEPS_PER_S,
              "command": "python " + " ".join(sys.argv)}
    plan = [("vision", args.steps), ("state", args.steps)] + ([("pixels", args.pixel_steps)] if args.pixel_steps else [])
    for name, steps in plan:
        model = build(MODES[name], buffer_size=args.warmup + steps + 10)
        result[name] = {"env_id": MODES[name], **time_training(model, args.warmup, steps)}
        r = result[name]
        if name == "vision":  # the encoder's share of an env step: one frame, as the env runs it
            env = model.env.envs[0].unwrapped
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(ENCODE_REPS):
                env.encode_newest()
            r["encode_ms_per_frame"] = (time.perf_counter() - t0) / ENCODE_REPS * 1e3
            r["encode_cpu_ms_per_frame"] = (time.process_time() - c0) / ENCODE_REPS * 1e3
            print(f"encoder: {r['encode_cpu_ms_per_frame']:.2f} ms CPU ({r['encode_ms_per_frame']:.2f} ms wall) "
                  "per stereo frame")
        print(f"{name:>6}: {r['train_steps_per_s']:.2f} training steps/s wall, {r['train_steps_per_cpu_s']:.2f} per "
              f"CPU-second (CPU share {r['cpu_share']:.2f}; {r['update_cpu_s'] * 1e3:.0f} ms CPU per update, batch "
              f"{r['batch_size']}); 1.25 M steps: {r['paper_budget_hours']:.1f} h wall, "
              f"{r['paper_budget_cpu_hours']:.1f} h of one core")
        model.env.close()
    for unit, key in (("wall", "train_steps_per_s"), ("cpu", "train_steps_per_cpu_s")):
        vision = result["vision"][key]
        result[f"vision_vs_state_ratio_{unit}"] = vision / result["state"][key]
        if "pixels" in result:
            result[f"vision_vs_pixels_same_run_ratio_{unit}"] = vision / result["pixels"][key]
    recorded = json.loads(RECORDED_PIXELS.read_text())["pixels"]["train_steps_per_s"]
    result["recorded_pixels"] = {"file": str(RECORDED_PIXELS.relative_to(Path(__file__).resolve().parents[1])),
                                 "train_steps_per_s": recorded}
    result["vision_vs_recorded_pixels_ratio_wall"] = result["vision"]["train_steps_per_s"] / recorded
    result["meets_target_wall"] = result["vision"]["train_steps_per_s"] >= TARGET_STEPS_PER_S
    result["meets_target_cpu"] = result["vision"]["train_steps_per_cpu_s"] >= TARGET_STEPS_PER_S
    result["load_average_end"] = os.getloadavg()
    for unit in ("wall", "cpu"):
        line = (f"[{unit}] vision / state (same run): {result[f'vision_vs_state_ratio_{unit}']:.2f}x"
                + (f"; vision / pixels (same run): {result[f'vision_vs_pixels_same_run_ratio_{unit}']:.0f}x"
                   if "pixels" in result else "")
                + f"; target >= {TARGET_STEPS_PER_S:g} steps/s: {'met' if result[f'meets_target_{unit}'] else 'NOT met'}")
        print(line)
    print(f"vision (wall) / recorded pixels ({recorded:.2f} steps/s): {result['vision_vs_recorded_pixels_ratio_wall']:.0f}x")
    write_json(result, args.out)


if __name__ == "__main__":
    main()
