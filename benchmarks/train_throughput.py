"""Training throughput: EDPF-BDR against BenchMARL's MAPPO, same env, same batch, one run.

Both train on ``embodied_envs/DeckSwarm-v0`` with the same deck kwargs (N=4, ``carrier`` by default, and
EDPF-BDR's ``frame_stack`` for both, so both see the same env), the same batch per iteration
(``num_envs`` decks x ``rollout_len`` steps = BenchMARL's ``on_policy_collected_frames_per_batch``
from ``on_policy_n_envs_per_worker = num_envs`` decks) and the same PPO schedule (``n_epochs``
passes of ``minibatch_size``-frame minibatches = BenchMARL's ``on_policy_n_minibatch_iters`` and
``on_policy_minibatch_size``). A frame is one step of one deck for both.

Each side runs one warm-up iteration (numba compilation, first reset, allocator warm-up), timed
separately and excluded, then ``--iters`` timed iterations end to end (collection, advantages,
updates, each trainer's own per-iteration logging):

* EDPF-BDR: ``EDPFTrainer.train`` to one iteration's frames, then, timed, to ``1 + iters``
  iterations' frames (TensorBoard off, its CSV on; the trainer's end-of-``train`` checkpoint falls
  inside the timed span);
* MAPPO: :func:`embodied_algos.benchmarl_baselines.train_baseline` (BenchMARL's own
  ``Experiment``, its CSV logger, no evaluation, no checkpoint) for ``1 + iters`` iterations, with
  an :class:`~embodied_algos.benchmarl_baselines.IterationTimer` callback that stamps the end of
  every iteration; the rate runs from the end of the warm-up iteration to the end of the last.

``--rounds R`` repeats the pair with the order alternating (EDPF first, then MAPPO first, ...) to
average out the load of a shared machine; the rates reported are total frames over total time.

Usage::

    python benchmarks/train_throughput.py [--iters 4] [--rounds 3] [--num-envs 64]
        [--rollout-len 32] [--n-epochs 4] [--minibatch-size 512] [--mappo-frame-stack K]
        [--out benchmarks/results/train_throughput.json]

Prints both rates and the ratio ``edpf_bdr / mappo`` (target >= 0.7) and writes them to JSON.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

# Passive OpenMP waiting (what importing embodied_algos sets): it only takes effect before torch
# is first imported, and import sorting puts torch before embodied_algos.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402
from results_io import write_json  # noqa: E402

from embodied_algos.benchmarl_baselines import IterationTimer, train_baseline  # noqa: E402
from embodied_algos.edpf_bdr.config import EDPFConfig  # noqa: E402
from embodied_algos.edpf_bdr.trainer import EDPFTrainer  # noqa: E402

TARGET_RATIO = 0.7
DEFAULT_OUT = Path(__file__).parent / "results" / "train_throughput.json"


def edpf_config(args: argparse.Namespace) -> EDPFConfig:
    """EDPF-BDR's config for the benchmark (defaults otherwise; no periodic checkpoints)."""
    return EDPFConfig(
        num_envs=args.num_envs,
        rollout_len=args.rollout_len,
        n_epochs=args.n_epochs,
        minibatch_size=args.minibatch_size,
        env_kwargs={"num_agents": args.num_agents, "layout": args.layout},
        checkpoint_every=10**9,
    )


def time_edpf(args: argparse.Namespace, seed: int) -> dict[str, Any]:
    """Warm-up iteration, then ``args.iters`` timed iterations of :class:`EDPFTrainer`."""
    cfg = edpf_config(args)
    batch = cfg.num_envs * cfg.rollout_len
    with tempfile.TemporaryDirectory(prefix="edpf_throughput_") as tmp:
        t0 = time.perf_counter()
        trainer = EDPFTrainer(cfg, seed=seed, log_dir=tmp, progress=False, tensorboard=False)
        t1 = time.perf_counter()
        trainer.train(n_timesteps=batch)
        t2 = time.perf_counter()
        start_frames = trainer.frames
        trainer.train(n_timesteps=batch * (1 + args.iters))
        t3 = time.perf_counter()
        frames = trainer.frames - start_frames
    return {
        "setup_s": t1 - t0,
        "warmup_s": t2 - t1,
        "timed_frames": frames,
        "timed_s": t3 - t2,
        "frames_per_s": frames / (t3 - t2),
    }


def mappo_hyperparams(args: argparse.Namespace) -> dict[str, Any]:
    """BenchMARL ExperimentConfig overrides giving MAPPO EDPF-BDR's batch and PPO schedule."""
    return {
        "on_policy_collected_frames_per_batch": args.num_envs * args.rollout_len,
        "on_policy_n_envs_per_worker": args.num_envs,
        "on_policy_n_minibatch_iters": args.n_epochs,
        "on_policy_minibatch_size": args.minibatch_size,
        "evaluation": False,
        "checkpoint_at_end": False,
        "loggers": ["csv"],
    }


def time_mappo(args: argparse.Namespace, seed: int, frame_stack: int) -> dict[str, Any]:
    """Warm-up iteration, then ``args.iters`` timed iterations of BenchMARL's MAPPO."""
    batch = args.num_envs * args.rollout_len
    timer = IterationTimer()
    env_kwargs = {"num_agents": args.num_agents, "layout": args.layout, "frame_stack": frame_stack}
    with tempfile.TemporaryDirectory(prefix="mappo_throughput_") as tmp:
        t0 = time.perf_counter()
        train_baseline(
            "mappo",
            env_kwargs,
            n_timesteps=batch * (1 + args.iters),
            seed=seed,
            log_dir=tmp,
            hyperparams=mappo_hyperparams(args),
            progress=False,
            callbacks=[timer],
        )
        total = time.perf_counter() - t0
    frames = timer.frames[-1] - timer.frames[0]
    timed = timer.times[-1] - timer.times[0]
    return {
        "setup_and_warmup_s": timer.times[0] - t0,
        "total_s": total,
        "timed_frames": frames,
        "timed_s": timed,
        "frames_per_s": timer.frames_per_second(skip=1),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark, print the rates, write the JSON; returns what it wrote."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--iters", type=int, default=4, help="timed iterations per trainer and round")
    p.add_argument("--rounds", type=int, default=3, help="pairs of measurements, order alternating")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--rollout-len", type=int, default=32)
    p.add_argument("--n-epochs", type=int, default=4)
    p.add_argument("--minibatch-size", type=int, default=512)
    p.add_argument("--num-agents", type=int, default=4)
    p.add_argument("--layout", default="carrier", help="deck map (default: the calibrated default deck)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mappo-frame-stack", type=int, default=None,
                   help="MAPPO's frame stack (default: EDPF-BDR's, the same env for both; 1 is what the "
                        "learning benchmark's baselines see, BenchMARL's task default)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = p.parse_args(argv)
    if args.iters < 1 or args.rounds < 1:
        p.error("--iters and --rounds must be >= 1")

    frame_stack = edpf_config(args).frame_stack
    mappo_frame_stack = frame_stack if args.mappo_frame_stack is None else args.mappo_frame_stack
    if mappo_frame_stack < 1:
        p.error(f"--mappo-frame-stack must be >= 1, got {mappo_frame_stack}")
    load_before = os.getloadavg()
    runs: dict[str, list[dict[str, Any]]] = {"edpf_bdr": [], "mappo": []}
    t_start = time.perf_counter()
    for r in range(args.rounds):
        order = ("edpf_bdr", "mappo") if r % 2 == 0 else ("mappo", "edpf_bdr")
        for name in order:
            res = (
                time_edpf(args, args.seed)
                if name == "edpf_bdr"
                else time_mappo(args, args.seed, mappo_frame_stack)
            )
            res["round"] = r
            runs[name].append(res)
            print(f"round {r} {name:>8}: {res['frames_per_s']:8.1f} frames/s "
                  f"({res['timed_frames']} frames in {res['timed_s']:.1f} s)", flush=True)  # fmt: skip

    def rate(name: str) -> float:
        return sum(x["timed_frames"] for x in runs[name]) / sum(x["timed_s"] for x in runs[name])

    edpf, mappo = rate("edpf_bdr"), rate("mappo")
    ratio = edpf / mappo
    result = {
        "edpf_bdr_frames_per_s": edpf,
        "mappo_frames_per_s": mappo,
        "ratio_edpf_over_mappo": ratio,
        "target_ratio": TARGET_RATIO,
        "meets_target": ratio >= TARGET_RATIO,
        "setup": {
            "env_kwargs": {
                "num_agents": args.num_agents,
                "layout": args.layout,
                "frame_stack": frame_stack,
            },
            "mappo_frame_stack": mappo_frame_stack,
            "frames_per_iteration": args.num_envs * args.rollout_len,
            "num_envs": args.num_envs,
            "rollout_len": args.rollout_len,
            "n_epochs": args.n_epochs,
            "minibatch_size": args.minibatch_size,
            "minibatches_per_epoch": -(-args.num_envs * args.rollout_len // args.minibatch_size),
            "timed_iterations_per_round": args.iters,
            "rounds": args.rounds,
            "warmup_iterations_excluded": 1,
            "seed": args.seed,
            "mappo_hyperparams": mappo_hyperparams(args),
        },
        "runs": runs,
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
            "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY"),
            "loadavg_before": load_before,
            "loadavg_after": os.getloadavg(),
        },
        "wall_s": time.perf_counter() - t_start,
        "command": " ".join(
            [
                "python",
                "benchmarks/train_throughput.py",
                *(argv if argv is not None else sys.argv[1:]),
            ]
        ),
    }
    print(f"edpf_bdr {edpf:.1f} frames/s, BenchMARL mappo {mappo:.1f} frames/s, "
          f"ratio {ratio:.3f} (target >= {TARGET_RATIO})")  # fmt: skip
    write_json(result, args.out)
    return result


if __name__ == "__main__":
    main()
