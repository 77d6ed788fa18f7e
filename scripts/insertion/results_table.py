"""Markdown table of the insertion learning benchmark JSONs (for docs/insertion.md).

    python scripts/insertion/results_table.py [--at-minutes 20] [--out results/insertion_learning/table.md]

One row per ``benchmarks/results/insertion_learning_*.json``: the seeded evaluation closest to
(not after) ``--at-minutes`` of training and the best one, beside the paper's figures.
``--over-seeds`` instead groups the runs that differ only by seed (a ``_seed<k>`` tag) and gives
the mean and Student-t 95 % interval over seeds. ``--best-vs-last DIR`` instead sets the grid's
best-model evaluations (``results/insertion/cells``) beside the last models' evaluations in DIR
(``<cell_id>.json``, written by ``embodied eval --model last``) on the same episodes.
``--evals DIR`` tables the ``embodied eval`` JSONs in DIR; evaluations run under a force limit
(issue 39) get the reflex-stop rate and the peak force's median / p95 beside success
(``--force-columns`` adds them for older evaluations too, from their raw wrist-force peaks).
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from embodied_algos.evaluation import confidence_interval, quantiles

_SEED_TAG = re.compile(r"_seed\d+$")


def _whole(x: float) -> str:
    """``x`` rounded to a whole number, without the "-0" that ``f"{-0.15:.0f}"`` prints ("—" for NaN:
    a policy without a critic has no mean Q)."""
    if x != x:
        return "—"
    return "0" if round(x) == 0 else f"{x:.0f}"


def _fmt_point(p: dict | None) -> str:
    if p is None:
        return "—"
    lo, hi = p["success_wilson95"]
    return (f"{100 * p['success']:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}] / {_whole(p['return'])} / {_whole(p['mean_q'])} "
            f"({p['steps'] // 1000}k steps, {p['train_minutes']:.0f} min)")


def _point_at(run: dict, minutes: float) -> dict | None:
    """The run's last seeded evaluation at or before ``minutes`` of training (half a minute slack)."""
    pts = [p for p in run["curve"] if p["train_minutes"] <= minutes + 0.5]
    return pts[-1] if pts else None


def learning_table(results: str | Path = "benchmarks/results", at_minutes: float | None = None) -> str:
    """The markdown table of every ``insertion_learning_*.json`` in ``results``."""
    head = "| env | method | planner alone (same seeds) | best: success [95 % Wilson] / return / mean Q | last | reached 98.5 % |"
    if at_minutes:
        head = head + f" at {at_minutes:g} min |"
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for path in sorted(Path(results).glob("insertion_learning_*.json")):
        d = json.loads(path.read_text())
        f = d["first_reaching_target"]
        reached = f"{f['steps']:,} steps, {f['train_minutes']:.1f} min" if f else f"no ({d['budget_minutes']:g} min)"
        row = (f"| {d['env_id'].split('/')[-1]} | {d['algo']} | {100 * d['planner_success']:.0f} % | "
               f"{_fmt_point(d['best'])} | {_fmt_point(d['final'])} | {reached} |")
        if at_minutes:
            row = row + f" {_fmt_point(_point_at(d, at_minutes))} |"
        lines.append(row)
    return "\n".join(lines) + "\n"


def method_of(algo_label: str) -> str:
    """The method a benchmark run belongs to: its label without a ``_seed<k>`` tag."""
    return _SEED_TAG.sub("", algo_label)


def _over_seeds(values: list[float], rate: bool = True) -> str:
    """Mean and t-interval over seeds; a rate is shown in % with its interval clipped to [0, 100] %."""
    ci = confidence_interval(np.asarray(values, dtype=float) * (100.0 if rate else 1.0))
    unit = " %" if rate else ""
    if ci["n"] < 2:
        return f"{ci['mean']:.1f}{unit}"
    lo, hi = ci["ci95_low"], ci["ci95_high"]
    if rate:
        lo, hi = max(lo, 0.0), min(hi, 100.0)
    return f"{ci['mean']:.1f}{unit} [{lo:.1f}, {hi:.1f}]"


def seed_table(results: str | Path = "benchmarks/results", at_minutes: float = 20.0) -> str:
    """Markdown table over seeds: runs whose method differs only by a ``_seed<k>`` tag are one row.

    Each cell is the mean over seeds with its Student-t 95 % interval (the spread between runs, not
    between episodes; clipped to [0, 100] for success rates); "reached 98.5 %" counts the seeds
    whose seeded evaluation got there.
    """
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for path in sorted(Path(results).glob("insertion_learning_*.json")):
        d = json.loads(path.read_text())
        groups[(d["env_id"].split("/")[-1], method_of(d["algo"]))].append(d)
    lines = [f"| env | method | seeds | budget | final success | final return | final mean Q | best success "
             f"| success at {at_minutes:g} min | reached 98.5 % |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for (env, method), runs in sorted(groups.items()):
        runs.sort(key=lambda d: d["seed"])
        at = [p["success"] if (p := _point_at(d, at_minutes)) else float("nan") for d in runs]
        reached = [d["first_reaching_target"] for d in runs]
        hits = [f"seed {d['seed']}: {r['train_minutes']:.0f} min" for d, r in zip(runs, reached) if r]
        budgets = sorted({f"{d['budget_minutes']:g} min" for d in runs})
        lines.append(
            f"| {env} | {method} | {', '.join(str(d['seed']) for d in runs)} | {', '.join(budgets)} | "
            f"{_over_seeds([d['final']['success'] for d in runs])} | "
            f"{_over_seeds([d['final']['return'] for d in runs], rate=False)} | "
            f"{_over_seeds([d['final']['mean_q'] for d in runs], rate=False)} | "
            f"{_over_seeds([d['best']['success'] for d in runs])} | {_over_seeds(at)} | "
            f"{len(hits)}/{len(runs)}{' (' + '; '.join(hits) + ')' if hits else ''} |")
    return "\n".join(lines) + "\n"


def _force_cells(d: dict) -> str:
    """Reflex-stop rate and peak force median / p95 of one eval JSON (issue 39's columns)."""
    m = d["metrics"]
    limited = d.get("force_limit") is not None and "reflex" in m
    reflex = f"{100 * m['reflex']['mean']:.1f} %" if limited else "— (no limit)"
    name = "peak_ext_force" if "peak_ext_force" in m and np.isfinite(m["peak_ext_force"]["mean"]) else "peak_force"
    peaks = m[name] if "median" in m[name] else quantiles(np.array([e[name] for e in d["episodes"]]))
    unit = "N" if name == "peak_ext_force" else "N (raw)"
    return f" {reflex} | {peaks['median']:.0f} / {peaks['p95']:.0f} {unit} |"


def eval_table(results: str | Path = "results/insertion_eval", force_columns: bool | None = None) -> str:
    """Markdown table of the ``embodied eval`` JSONs in ``results`` (``<env>__<label>__<n>eps.json``).

    ``force_columns``: add the reflex-stop rate and the peak force's median / p95 over episodes
    (the filtered external force the reflex watches; for evaluations from before the force limit,
    the raw wrist force, marked "raw", and "no limit" for the reflex). ``None`` (default) adds them
    when any JSON in ``results`` was evaluated with a force limit.
    """
    paths = sorted(Path(results).glob("*__*__*.json"))
    data = [json.loads(p.read_text()) for p in paths]
    if force_columns is None:
        force_columns = any(d.get("force_limit") is not None for d in data)
    head = "| env | policy | episodes (seeds) | success [95 % Wilson] | return | mean Q | mean peak force |"
    if force_columns:
        head += " reflex stops | peak force median / p95 |"
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for path, d in zip(paths, data):
        env, label, _ = path.stem.split("__")
        m = d["metrics"]
        s = m["success"]
        row = (f"| {env} | {label} | {d['n_episodes']} ({d['seed']}-{d['seed'] + d['n_episodes'] - 1}) | "
               f"{100 * s['mean']:.1f} % [{100 * s['wilson95_low']:.1f}, {100 * s['wilson95_high']:.1f}] | "
               f"{_whole(m['return']['mean'])} | {_whole(m['mean_q']['mean'])} | {m['peak_force']['mean']:.0f} N |")
        if force_columns:
            row += _force_cells(d)
        lines.append(row)
    return "\n".join(lines) + "\n"


def _fmt_eval(m: dict) -> str:
    return f"{100 * m['success']['mean']:.0f} % / {_whole(m['return']['mean'])} / {_whole(m['mean_q']['mean'])}"


def best_vs_last_table(sweep: str | Path = "results/insertion", last: str | Path = "results/insertion_last") -> str:
    """Markdown table: each grid cell's best model (the best of rl_zoo3's in-training evaluations) beside
    its last model, both evaluated on the cell's own episodes (one row per ``<last>/<cell_id>.json``)."""
    lines = ["| task | method | seed | best model from (steps) | best model: success / return / Q "
             "| last model (end of the budget): success / return / Q |",
             "| --- | --- | --- | --- | --- | --- |"]
    rows = []
    for path in sorted(Path(last).glob("*.json")):
        cell = json.loads((Path(sweep) / "cells" / path.name).read_text())
        curve, lab = cell["curve"], cell["labels"]
        # EvalCallback keeps the first model with the highest return, as argmax picks the first maximum
        best_at = int(curve["frames"][int(np.argmax(curve["eval_return"]))])
        rows.append((lab["task"], lab["method"], cell["config"]["seed"],
                     f"| {lab['task']} | {lab['method']} | {cell['config']['seed']} | {best_at // 1000}k | "
                     f"{_fmt_eval(cell['eval']['metrics'])} | {_fmt_eval(json.loads(path.read_text())['metrics'])} |"))
    return "\n".join(lines + [r[-1] for r in sorted(rows)]) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", default="benchmarks/results")
    parser.add_argument("--at-minutes", type=float, default=None, help="also report the point at this budget")
    parser.add_argument("--out", default=None, help="also write the table to this file")
    parser.add_argument("--evals", default=None, metavar="DIR",
                        help="instead: the table of the `embodied eval` JSONs in DIR (results/insertion_eval)")
    parser.add_argument("--force-columns", action="store_true", default=None,
                        help="with --evals: add the reflex-stop rate and peak force median / p95 columns "
                             "(added anyway when an evaluation ran with a force limit)")
    parser.add_argument("--over-seeds", action="store_true",
                        help="instead: one row per method, mean and 95 %% interval over its seeds")
    parser.add_argument("--best-vs-last", default=None, metavar="DIR",
                        help="instead: the grid's best models beside the last-model evaluations in DIR")
    args = parser.parse_args()
    if args.best_vs_last:
        table = best_vs_last_table(last=args.best_vs_last)
    elif args.evals:
        table = eval_table(args.evals, force_columns=args.force_columns)
    elif args.over_seeds:
        table = seed_table(args.results, args.at_minutes or 20.0)
    else:
        table = learning_table(args.results, args.at_minutes)
    print(table, end="")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(table)


if __name__ == "__main__":
    main()
