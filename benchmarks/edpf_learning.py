"""Deck learning benchmark: success over training wall-clock and frames, EDPF-BDR or a BenchMARL baseline.

Default: EDPF-BDR, N = 4 robots, the calibrated ``carrier`` deck, no disturbance, D_target = 2
(the paper reports 95.0 % success), at most 60 training minutes or ``--frames`` frames, whichever
comes first, on one core (``torch.set_num_threads(1)``). ``--algo mappo|qmix|ippo`` trains
BenchMARL's algorithm (:mod:`embodied_algos.benchmarl_baselines`, unmodified) on the same task,
frames and machine. Every ``--eval-every`` training seconds the current policy is evaluated on
``--eval-episodes`` fresh episodes, sampled and greedy, through the same ``evaluate_deck`` as
``embodied eval`` (:class:`~embodied_algos.learning_curve.LearningCurve`); evaluation time is not
counted as training time. The JSON holds the curve, time-to-90 % / 95 % and the final success.

Usage::

    python benchmarks/edpf_learning.py [--algo edpf_bdr] [--layout carrier] [--minutes 60]
        [--frames 2000000] [--agents 4] [--seed 0] [--out benchmarks/results/edpf_learning.json]
    python benchmarks/edpf_learning.py --summary benchmarks/results/deck_learning/*.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from results_io import write_json

import embodied_algos  # noqa: F401  (sets OMP_WAIT_POLICY before torch is imported)
from embodied_algos.cli import parse_kv_pairs
from embodied_algos.edpf_bdr.config import build_config
from embodied_algos.edpf_bdr.trainer import EDPFTrainer
from embodied_algos.learning_curve import BenchMARLCurveCallback, LearningCurve, first_reaching
from embodied_envs.registration import DECK_ENV_ID

ZOO = Path(__file__).resolve().parents[1] / "zoo_configs" / "edpf_bdr.yml"
ALGOS = ("edpf_bdr", "mappo", "qmix", "ippo")


def run_edpf(args, env_kwargs: dict, params: dict, meta: dict) -> dict:
    cfg = build_config(ZOO, DECK_ENV_ID, params, env_kwargs, args.frames)
    trainer = EDPFTrainer(cfg, seed=args.seed, log_dir=args.log_dir, progress=False)
    eval_kwargs = {**cfg.env_kwargs, "frame_stack": cfg.frame_stack}
    curve = LearningCurve(eval_kwargs, args.minutes * 60, args.eval_every, args.eval_episodes, label=args.algo,
                          verbose=True, out=args.out, meta=meta)  # fmt: skip
    chunk = cfg.num_envs * cfg.rollout_len
    curve.start()
    while trainer.frames < args.frames:
        last = trainer.train(trainer.frames + chunk)
        def policies(mode, lam=trainer.lam):
            return trainer.agent.policy(lam, greedy=mode == "greedy")

        extra = {k: last.get(k) for k in ("success_rate", "D_current", "lambda", "entropy_shared", "entropy_indep",
                                          "explained_variance_shared", "explained_variance_indep")}  # fmt: skip
        curve.step(trainer.frames, policies, {"train": extra})
        if curve.spent:
            break
    if not curve.points or curve.points[-1]["frames"] != trainer.frames:  # always end on a point
        curve.step(trainer.frames, policies, force=True)
    return {"eval_env_kwargs": eval_kwargs, "config": dataclasses.asdict(cfg), **curve.summary()}


def run_baseline(args, env_kwargs: dict, params: dict, meta: dict) -> dict:
    from embodied_algos.benchmarl_baselines import read_run_config, train_baseline
    from embodied_envs.integrations.benchmarl import DeckSwarmTask

    eval_kwargs = dict(DeckSwarmTask.CARRIER.get_task(config=dict(env_kwargs)).config)
    curve = LearningCurve(eval_kwargs, args.minutes * 60, args.eval_every, args.eval_episodes, label=args.algo,
                          verbose=True, out=args.out, meta=meta)  # fmt: skip
    callback = BenchMARLCurveCallback(curve, args.algo)
    run = train_baseline(args.algo, env_kwargs, args.frames, args.seed, args.log_dir, params, progress=False,
                         callbacks=[callback])  # fmt: skip
    cfg = read_run_config(run)
    return {"eval_env_kwargs": eval_kwargs, "status": cfg["status"], "resolved_hyperparams": cfg["hyperparams"],
            **callback.curve.summary()}  # fmt: skip


def _variant(run: dict) -> str:
    """The algorithm and whatever the run set besides the defaults (e.g. ``shared_reward=agent``)."""
    defaults = {"D_target": 2.0}  # the benchmark's own D_target; other values name the variant
    extra = [f"{k}={v}" for k, v in sorted(run.get("hyperparams", {}).items())
             if k != "torch_threads" and defaults.get(k, object()) != v]  # fmt: skip
    return " ".join([run["algo"], *extra])


def summary(paths: list[str]) -> str:
    """A markdown table over result files: final success and time-to-90/95 % (mean over seeds).

    Times are training wall-clock minutes, with the process's CPU minutes where the run recorded
    them (on a shared machine the CPU time is the one-core budget actually used) and the frames;
    "(k/n)": k of n seeds reached the level. With several seeds the final columns give the mean
    and, in brackets, the seeds' range. Rows are (algorithm and its non-default settings, deck, N).
    """
    rows: dict[tuple, list[dict]] = {}
    for path in paths:
        r = json.loads(Path(path).read_text())
        if "curve" not in r:  # not a learning run (e.g. a lambda_probe.json beside it)
            continue
        key = (_variant(r), r["env_kwargs"].get("layout"), r["env_kwargs"].get("num_agents"))
        rows.setdefault(key, []).append(r)
    lines = ["| run | deck | N | seeds | training min | final success (sampled) | final (greedy) | min to 90 % "
             "| min to 95 % | frames |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for (variant, layout, n), rs in sorted(rows.items()):
        last = [r["curve"][-1] for r in rs]

        def tt(level, rs=rs):
            hits = [p for p in (first_reaching(r["curve"], level) for r in rs) if p is not None]
            if not hits:
                return f"- (0/{len(rs)})"
            cpu = [h["cpu_minutes"] for h in hits if h.get("cpu_minutes") is not None]
            cpu_text = f", {np.mean(cpu):.1f} CPU" if len(cpu) == len(hits) else ""
            frames = f", {np.mean([h['frames'] for h in hits]) / 1e3:.0f}k fr"
            return f"{np.mean([h['minutes'] for h in hits]):.1f}{cpu_text}{frames} ({len(hits)}/{len(rs)})"

        def across(values: list[float], fmt: str = ".3f") -> str:
            """The mean over seeds, with the seeds' range when there are several."""
            text = f"{np.mean(values):{fmt}}"
            return text if len(values) == 1 else f"{text} [{min(values):{fmt}}, {max(values):{fmt}}]"

        lines.append(f"| {variant} | {layout} | {n} | {len(rs)} | {across([p['minutes'] for p in last], '.1f')} "
                     f"| {across([p['sampled']['success_rate']['mean'] for p in last])} "
                     f"| {across([p['greedy']['success_rate']['mean'] for p in last])} | {tt(0.90)} | {tt(0.95)} "
                     f"| {int(np.mean([p['frames'] for p in last])):,} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algo", choices=ALGOS, default="edpf_bdr")
    parser.add_argument("--minutes", type=float, default=60.0, help="training wall-clock budget")
    parser.add_argument("--frames", type=int, default=2_000_000, help="frame budget (deck-steps)")
    parser.add_argument("--agents", type=int, default=4)
    parser.add_argument("--layout", default="carrier", help="deck map (carrier, small, carrier_large, large)")
    parser.add_argument("--d-target", type=float, default=2.0, help="EDPF-BDR's D_target")
    parser.add_argument("--eval-every", type=float, default=180.0, help="training seconds between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: one core)")
    parser.add_argument("--log-dir", default=None, help="run folder (default logs/benchmarks/<algo>_<layout>_s<seed>)")
    parser.add_argument("--out", default=None,
                        help="JSON (default benchmarks/results/deck_learning/<algo>_<layout>_n<N>_s<seed>.json)")
    parser.add_argument("-params", "--hyperparams", nargs="*", default=[], metavar="KEY:VALUE")
    parser.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE",
                        help="extra deck kwargs, e.g. shaping:5.0")
    parser.add_argument("--summary", nargs="+", metavar="JSON", help="print a table over result files and exit")
    parser.add_argument("--summary-out", default=None, help="also write that table to this file")
    args = parser.parse_args()
    if args.summary:
        table = summary(sorted(args.summary))
        print(table, end="")
        if args.summary_out:
            Path(args.summary_out).write_text(table)
        return
    import torch

    torch.set_num_threads(args.threads)
    name = f"{args.algo}_{args.layout}_n{args.agents}_s{args.seed}"
    args.log_dir = args.log_dir or f"logs/benchmarks/{name}"
    args.out = args.out or f"benchmarks/results/deck_learning/{name}.json"
    env_kwargs = {"num_agents": args.agents, "layout": args.layout,
                  **parse_kv_pairs(args.env_kwargs, flag="--env-kwargs")}  # fmt: skip
    params = parse_kv_pairs(args.hyperparams, flag="-params")
    if args.algo == "edpf_bdr":
        params = {"D_target": args.d_target, "torch_threads": args.threads, **params}
    meta = {"algo": args.algo, "env_id": DECK_ENV_ID, "env_kwargs": env_kwargs, "seed": args.seed,
            "hyperparams": params, "frame_budget": args.frames, "threads": args.threads,
            "command": "python benchmarks/edpf_learning.py " + " ".join(sys.argv[1:]),
            "target_success": 0.95, "paper_success": 0.95}  # fmt: skip
    run = run_edpf if args.algo == "edpf_bdr" else run_baseline
    write_json({**meta, **run(args, env_kwargs, params, meta), "finished": True}, args.out)


if __name__ == "__main__":
    main()
