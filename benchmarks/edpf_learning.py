"""EDPF-BDR learning benchmark: how far does training get within a wall-clock budget?

Default: N = 4 robots, the calibrated ``carrier`` deck (``--layout small`` for the small one), no disturbance, D_target = 2 (the paper reports 95.0 %
success), 60 minutes of training on this machine. Every ``--eval-every`` seconds the current
policy is evaluated on 20 fresh episodes (sampling π_final, the executed policy) through the same
``evaluate_deck`` as ``embodied eval``; the run stops early once the success rate reaches the
target.

Usage::

    python benchmarks/edpf_learning.py [--minutes 60] [--agents 4] [--d-target 2.0]
        [--target 0.95] [--out benchmarks/results/edpf_learning.json]

Writes JSON with the curve (frames, minutes, success, reward, collisions, D_current, λ).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from results_io import write_json

import embodied_algos  # noqa: F401  (sets OMP_WAIT_POLICY before torch is imported)
from embodied_algos.cli import parse_kv_pairs
from embodied_algos.edpf_bdr.config import build_config
from embodied_algos.edpf_bdr.trainer import GROUP, EDPFTrainer
from embodied_algos.evaluation import evaluate_deck
from embodied_envs.registration import DECK_ENV_ID

ZOO = Path(__file__).resolve().parents[1] / "zoo_configs" / "edpf_bdr.yml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--agents", type=int, default=4)
    parser.add_argument("--layout", default="carrier", help="deck map (carrier, small, carrier_large, large)")
    parser.add_argument("--d-target", type=float, default=2.0)
    parser.add_argument("--target", type=float, default=0.95)
    parser.add_argument("--full-budget", action="store_true",
                        help="keep training for the whole budget after the target is reached (for the curve)")
    parser.add_argument("--eval-every", type=float, default=300.0, help="seconds between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--torch-threads", type=int, default=None)
    parser.add_argument("--log-dir", default="logs/benchmarks/edpf_learning")
    parser.add_argument("--out", default="benchmarks/results/edpf_learning.json")
    parser.add_argument("-params", "--hyperparams", nargs="*", default=[], metavar="KEY:VALUE")
    parser.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE",
                        help="extra deck kwargs, e.g. shaping:5.0")
    args = parser.parse_args()

    params = {"D_target": args.d_target, "torch_threads": args.torch_threads,
              **parse_kv_pairs(args.hyperparams, flag="-params")}  # fmt: skip
    cfg = build_config(ZOO, DECK_ENV_ID, params, {"num_agents": args.agents, "layout": args.layout, **parse_kv_pairs(args.env_kwargs, flag="--env-kwargs")}, 10**9)
    trainer = EDPFTrainer(cfg, seed=args.seed, log_dir=args.log_dir, progress=False)
    env_kwargs = {**cfg.env_kwargs, "frame_stack": cfg.frame_stack}
    chunk = cfg.num_envs * cfg.rollout_len
    curve, t0, next_eval = [], time.perf_counter(), args.eval_every
    budget = args.minutes * 60.0
    reached = None
    while True:
        last = trainer.train(trainer.frames + chunk)
        elapsed = time.perf_counter() - t0
        if elapsed < next_eval and elapsed < budget:
            continue
        next_eval += args.eval_every
        agent, lam = trainer.agent, trainer.lam

        def policy(td, agent=agent, lam=lam):
            o = td[GROUP]
            return agent.act(o["observation", "view"], o["observation", "proprio"], o["action_mask"], lam)[0]

        ev = evaluate_deck(policy, env_kwargs, n_episodes=args.eval_episodes, seed=10_000 + len(curve))
        point = {
            "frames": trainer.frames,
            "minutes": elapsed / 60.0,
            "success_rate": ev["metrics"]["success_rate"],
            "cumulative_reward_mean": ev["metrics"]["cumulative_reward_mean"],
            "collisions": ev["metrics"]["collisions"],
            "train_success_rate": last.get("success_rate"),
            "D_current": last.get("D_current"),
            "lambda": last.get("lambda"),
        }
        curve.append(point)
        s = point["success_rate"]
        print(f"{point['minutes']:6.1f} min {trainer.frames:>9,d} frames  success {s['mean']:.3f} "
              f"[{s['ci95_low']:.3f}, {s['ci95_high']:.3f}]  D {point['D_current']:.2f}  λ {point['lambda']:.2f}",
              flush=True)  # fmt: skip
        if reached is None and s["mean"] >= args.target:
            reached = {"frames": trainer.frames, "minutes": point["minutes"]}
        result = {
            "env_id": DECK_ENV_ID, "env_kwargs": env_kwargs, "D_target": args.d_target, "seed": args.seed,
            "hyperparams": params, "command": "python benchmarks/edpf_learning.py " + " ".join(sys.argv[1:]),
            "budget_minutes": args.minutes, "target_success": args.target, "paper_success": 0.95,
            "reached_target": reached, "curve": curve,
        }  # fmt: skip
        write_json(result, args.out)
        if (reached is not None and not args.full_budget) or elapsed >= budget:
            break
    print(f"wrote {args.out}; target reached: {reached}")


if __name__ == "__main__":
    main()
