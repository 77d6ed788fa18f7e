"""Robustness table: trained insertion policies under doubled pose noise and ±50 % friction.

    python scripts/insertion/robustness.py --env embodied_envs/RJ45InsertionState-v0 \\
        --run residual_sac=RUN_DIR --run sac=RUN_DIR --planner [--n-episodes 100] \\
        [--out results/insertion_robustness/RJ45InsertionState-v0]

``RUN_DIR`` is an rl_zoo3 run folder (``<log-folder>/<algo>/<env>_<k>``; ``best_model.zip`` if
present, else the final model). Every policy meets the same seeded episodes under every condition
(:mod:`embodied_algos.residual_sac.robustness`). Writes one JSON per policy and condition, and
``summary.json`` + ``table.md`` (success % [Wilson 95 %] per condition and policy) in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import embodied_algos  # noqa: F401  (sets OMP_WAIT_POLICY before torch is imported)
from embodied_algos.residual_sac.robustness import CONDITIONS, evaluate_robustness, summary_table
from embodied_algos.residual_sac.runs import load_zoo_run


def _parse_run(spec: str) -> tuple[str, Path]:
    algo, sep, folder = spec.partition("=")
    if not sep or not algo or not folder:
        raise SystemExit(f"--run {spec!r}: expected ALGO=RUN_DIR (e.g. residual_sac=logs/residual_sac/env_1)")
    return algo, Path(folder)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", required=True)
    p.add_argument("--run", action="append", default=[], metavar="ALGO=RUN_DIR")
    p.add_argument("--planner", action="store_true", help="also evaluate the planner alone")
    p.add_argument("--model", choices=["best", "last"], default="best")
    p.add_argument("--conditions", nargs="*", default=list(CONDITIONS), choices=list(CONDITIONS))
    p.add_argument("--n-episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=100_000)
    p.add_argument("--out", default=None, help="default results/insertion_robustness/<env name>")
    args = p.parse_args(argv)
    runs = [_parse_run(s) for s in args.run]
    if not runs and not args.planner:
        raise SystemExit("nothing to evaluate: give --run ALGO=RUN_DIR and/or --planner")
    out = Path(args.out or Path("results") / "insertion_robustness" / args.env.split("/")[-1])
    summary: dict = {"command": "python " + " ".join([sys.argv[0], *(argv if argv is not None else sys.argv[1:])]),
                     "env_id": args.env, "n_episodes": args.n_episodes, "seed": args.seed,
                     "conditions": args.conditions, "version": embodied_algos.__version__, "policies": {}}
    todo: list[tuple[str, object, dict]] = [("planner", "planner", {})] if args.planner else []
    for algo, folder in runs:
        model, run_kwargs = load_zoo_run(folder, algo, which=args.model)
        todo.append((algo, model, run_kwargs))
    for name, policy, run_kwargs in todo:
        results = evaluate_robustness(policy, args.env, run_kwargs, args.conditions, n_episodes=args.n_episodes,
                                      seed=args.seed, algo=name, out_dir=out)
        summary["policies"][name] = {
            cond: {"success": 100 * r["metrics"]["success"]["mean"],
                   "wilson95": [100 * r["metrics"]["success"]["wilson95_low"],
                                100 * r["metrics"]["success"]["wilson95_high"]],
                   "return": r["metrics"]["return"]["mean"], "env_kwargs": r["env_kwargs"]}
            for cond, r in results.items()}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=list))
    table = summary_table(summary)
    (out / "table.md").write_text(table)
    print(table)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
