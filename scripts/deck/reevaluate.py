"""Re-evaluate every finished cell of a deck sweep with sampled actions, as a sweep of its own.

``embodied sweep`` evaluates a cell with its YAML's ``eval`` settings; for the deck sweeps that is
the most likely action (``stochastic`` off). PPO-family policies are trained to act by sampling, so
this script evaluates each finished cell again the way the sweep did, with
:func:`embodied_algos.api.evaluate` and the cell's own evaluation settings
(:func:`embodied_algos.sweep.cell.cell_calls`: same episodes, same seed), but sampling the actions,
and writes the results as a new sweep folder: ``sweep.json`` (renamed, with the re-evaluation
recorded), ``cells/<id>.json`` (the original record with its ``eval`` replaced, ``eval_call`` /
``eval_argv`` the new call and the ``embodied eval`` command that does the same, and
``reevaluated_from`` added) and, through ``embodied report``, ``report.md`` and ``tables.md``.
Cells that failed or have not run are left out (the report lists them as missing).

Usage::

    python scripts/deck/reevaluate.py --sweep results/deck_main_quick \
        --out results/deck_main_quick_sampled
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm.auto import tqdm

from embodied_algos import api
from embodied_algos.errors import USAGE_EXIT, is_usage_error
from embodied_algos.sweep.cell import cell_calls, eval_command, local_run_dir
from embodied_algos.sweep.report import load_results, write_report
from embodied_algos.sweep.runner import cell_json_path


def sampled_eval_call(record: dict, run_dir: Path, out_json: Path) -> dict:
    """The :func:`embodied_algos.api.evaluate` arguments of the cell's own evaluation (from its
    ``config``), with sampled actions, its run folder here and a new JSON path."""
    _, call = cell_calls(record["config"], run_dir.parent, out_json, run_dir)
    return {**call, "stochastic": True}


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
        call = sampled_eval_call(rec, run_dir, eval_json)
        api.evaluate(**call)
        new = {**rec, "eval": json.loads(eval_json.read_text()), "eval_call": call, "eval_argv": eval_command(call),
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
    try:
        raise SystemExit(main())
    except Exception as err:
        if not is_usage_error(err):
            raise
        print(f"reevaluate.py: error: {' '.join(str(err).split())}", file=sys.stderr)  # one line, no traceback
        raise SystemExit(USAGE_EXIT) from None
