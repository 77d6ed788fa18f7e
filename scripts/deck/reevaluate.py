"""Re-evaluate every finished cell of a deck sweep with sampled actions, as a sweep of its own.

``embodied sweep`` evaluates a cell with its YAML's ``eval`` settings; for the deck sweeps that is
the most likely action (``stochastic`` off). PPO-family policies are trained to act by sampling, so
this script runs each finished cell's own ``embodied eval`` command again with ``--stochastic``
(same episodes, same seed) and writes the results as a new sweep folder: ``sweep.json`` (renamed,
with the re-evaluation recorded), ``cells/<id>.json`` (the original record with its ``eval``
replaced and ``reevaluated_from`` added) and, through ``embodied report``, ``report.md`` and
``tables.md``. Cells that failed or have not run are left out (the report lists them as missing).

Usage::

    python scripts/deck/reevaluate.py --sweep results/deck_main_quick \
        --out results/deck_main_quick_sampled
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

from tqdm.auto import tqdm

from embodied_algos.cli import main as embodied
from embodied_algos.sweep.cell import local_run_dir
from embodied_algos.sweep.report import load_results, write_report
from embodied_algos.sweep.runner import cell_json_path


def sampled_eval_argv(record: dict, run_dir: Path, out_json: Path) -> list[str]:
    """The cell's ``embodied eval`` command with ``--stochastic``, its run folder and a new JSON path."""
    argv = list(record["eval_argv"])
    for flag, value in (("--folder", str(run_dir)), ("--json", str(out_json))):
        argv[argv.index(flag) + 1] = value
    if "--stochastic" not in argv:
        argv.append("--stochastic")
    return argv


def _reevaluated(path: Path, record: dict) -> bool:
    """Whether ``path`` holds a re-evaluation of this very run (a cell trained again has new timings)."""
    return path.exists() and json.loads(path.read_text()).get("timings") == record.get("timings")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", required=True, help="results/<sweep> of a deck sweep")
    ap.add_argument("--out", required=True, help="the new sweep folder, e.g. results/<sweep>_sampled")
    ap.add_argument("--resume", action="store_true",
                    help="skip the cells that OUT already holds a re-evaluation of, from the same run "
                    "(the evaluation is seeded, so it would not change)")
    args = ap.parse_args(argv)

    manifest, records = load_results(args.sweep)
    out = Path(args.out)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    done = [r for r in records if r and r.get("status") == "ok"]
    if args.resume:
        done = [r for r in done if not _reevaluated(cell_json_path(out, r["cell_id"]), r)]
    for rec in tqdm(done, desc="re-evaluate", unit="cell"):
        run_dir = local_run_dir(args.sweep, rec["run_dir"])
        eval_json = out / "evals" / f"{rec['cell_id']}.json"
        cmd = sampled_eval_argv(rec, run_dir, eval_json)
        with contextlib.redirect_stdout(io.StringIO()):
            rc = embodied(cmd)
        if rc:
            sys.exit(f"embodied {' '.join(cmd)} exited with {rc}")
        new = {**rec, "eval": json.loads(eval_json.read_text()), "eval_argv": cmd,
               "reevaluated_from": str(cell_json_path(args.sweep, rec["cell_id"]))}  # fmt: skip
        cell_json_path(out, rec["cell_id"]).write_text(json.dumps(new, indent=2))
    name = out.name
    manifest = {**manifest, "name": name,
                "description": manifest.get("description", "") + " Re-evaluated with sampled actions "
                "(embodied eval --stochastic, same episodes and seed) by scripts/deck/reevaluate.py.",
                "reevaluation": {"source": str(args.sweep), "stochastic": True,
                                 "command": "python scripts/deck/reevaluate.py " + " ".join(argv or sys.argv[1:])}}  # fmt: skip
    (out / "sweep.json").write_text(json.dumps(manifest, indent=2))
    print(f"wrote {write_report(out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
