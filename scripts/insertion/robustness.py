"""Robustness table: trained insertion policies under doubled pose noise and ±50 % friction.

    python scripts/insertion/robustness.py --env embodied_envs/RJ45InsertionState-v0 \\
        --run residual_sac=RUN_DIR --run sac=RUN_DIR --planner [--n-episodes 100] \\
        [--out results/insertion_robustness/RJ45InsertionState-v0]
    python scripts/insertion/robustness.py --env ... --run residual_sac@other_label=RUN_DIR  # adds a column

``RUN_DIR`` is an rl_zoo3 run folder (``<log-folder>/<algo>/<env>_<k>``; ``best_model.zip`` if
present, else the final model). Every policy meets the same seeded episodes under every condition
(:mod:`embodied_algos.residual_sac.robustness`). Writes one JSON per policy and condition, and
``summary.json`` + ``table.md`` (success % [Wilson 95 %] and mean peak force per condition and
policy) in ``--out``; a later call with the same env, episodes, seed and conditions adds its
policies to the existing summary.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import embodied_algos  # noqa: F401  (sets OMP_WAIT_POLICY before torch is imported)
from embodied_algos.residual_sac.robustness import (
    CONDITIONS,
    condition_summary,
    evaluate_robustness,
    summary_table,
)
from embodied_algos.residual_sac.runs import load_zoo_run


def _parse_run(spec: str) -> tuple[str, str, Path]:
    """``ALGO[@LABEL]=RUN_DIR`` -> (label, algo, folder); the label defaults to the algorithm."""
    name, sep, folder = spec.partition("=")
    algo, _, label = name.partition("@")
    if not sep or not algo or not folder:
        raise SystemExit(f"--run {spec!r}: expected ALGO[@LABEL]=RUN_DIR (e.g. residual_sac=logs/residual_sac/env_1)")
    return label or algo, algo, Path(folder)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", required=True)
    p.add_argument("--run", action="append", default=[], metavar="ALGO[@LABEL]=RUN_DIR",
                   help="a trained run; LABEL names its column (default: the algorithm)")
    p.add_argument("--planner", action="store_true", help="also evaluate the planner alone")
    p.add_argument("--model", choices=["best", "last"], default="best")
    p.add_argument("--conditions", nargs="*", default=list(CONDITIONS), choices=list(CONDITIONS))
    p.add_argument("--n-episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=100_000)
    p.add_argument("--out", default=None, help="default results/insertion_robustness/<env name>")
    p.add_argument("--resummarize", action="store_true",
                   help="only rebuild summary.json and table.md in --out from its JSON (no evaluation)")
    args = p.parse_args(argv)
    out = Path(args.out or Path("results") / "insertion_robustness" / args.env.split("/")[-1])
    if args.resummarize:
        return resummarize(out)
    runs = [_parse_run(s) for s in args.run]
    if not runs and not args.planner:
        raise SystemExit("nothing to evaluate: give --run ALGO=RUN_DIR and/or --planner")
    command = "python " + " ".join([sys.argv[0], *(argv if argv is not None else sys.argv[1:])])
    summary: dict = {"commands": [], "env_id": args.env, "n_episodes": args.n_episodes, "seed": args.seed,
                     "conditions": args.conditions, "version": embodied_algos.__version__, "policies": {}}
    previous = out / "summary.json"
    if previous.is_file():  # add to (or replace policies of) an earlier summary with the same settings
        old = json.loads(previous.read_text())
        same = all(old.get(k) == summary[k] for k in ("env_id", "n_episodes", "seed", "conditions"))
        if same:
            summary["commands"] = old.get("commands", [old["command"]] if "command" in old else [])
            summary["policies"] = old["policies"]
    summary["commands"].append(command)
    todo: list[tuple[str, object, dict]] = [("planner", "planner", {})] if args.planner else []
    for label, algo, folder in runs:
        model, run_kwargs = load_zoo_run(folder, algo, which=args.model)
        todo.append((label, model, run_kwargs))
    for name, policy, run_kwargs in todo:
        results = evaluate_robustness(policy, args.env, run_kwargs, args.conditions, n_episodes=args.n_episodes,
                                      seed=args.seed, algo=name, out_dir=out)
        summary["policies"][name] = {cond: condition_summary(r) for cond, r in results.items()}
    _write(summary, out)
    return 0


def _write(summary: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=list))
    table = summary_table(summary)
    (out / "table.md").write_text(table)
    print(table)
    print(f"wrote {out}")


def resummarize(out: Path) -> int:
    """Rebuild ``summary.json`` / ``table.md`` in ``out`` from its per-condition JSONs."""
    summary = json.loads((out / "summary.json").read_text())
    for name, by_condition in summary["policies"].items():
        for cond in by_condition:
            by_condition[cond] = condition_summary(json.loads((out / f"{name}__{cond}.json").read_text()))
    _write(summary, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
