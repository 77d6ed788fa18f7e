"""``embodied report results/<sweep>``: markdown tables and PNG plots from the cells' JSON.

Cells that differ only in the seed form a group; each table entry is the mean ± the half-width of
the 95 % Student-t confidence interval over the group's finished seeds
(:func:`embodied_algos.evaluation.confidence_interval` of the per-seed eval means). The paper's
numbers (the sweep's ``paper:`` block) stand beside ours. Writes::

    results/<sweep>/report.md        tables, plots, failed cells, the commands that made them
    results/<sweep>/summary.json     every number in the tables (what the docs quote)
    results/<sweep>/tables.md        the tables alone, for the docs to embed
    results/<sweep>/cells.md         one row per finished cell: its seed, training time, eval
                                     values and the last value of each training curve
    results/<sweep>/<metric>.png     metric vs the x axis, one line per other-axis combination
    results/<sweep>/curve_<col>.png  training curves (progress.csv columns), mean over seeds; dashed:
                                     each group's config value named by report.targets
"""

from __future__ import annotations

import json
import math
import warnings
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from embodied_algos.evaluation import confidence_interval
from embodied_algos.sweep.config import SweepConfigError
from embodied_algos.sweep.runner import load_cell_result
from embodied_envs.typechecks import is_number

#: metrics shown when the sweep's ``report.metrics`` is not given, by eval JSON family
DEFAULT_METRICS = {
    "deck": [{"name": "success_rate", "label": "success (%)", "scale": 100.0},
             {"name": "cumulative_reward_mean", "label": "reward", "scale": 1.0},
             {"name": "collisions", "label": "collisions", "scale": 1.0}],
    "insertion": [{"name": "success", "label": "success (%)", "scale": 100.0},
                  {"name": "return", "label": "return", "scale": 1.0},
                  {"name": "mean_q", "label": "Q", "scale": 1.0}],
}  # fmt: skip
#: the range a metric's values can take (eval JSON units, before ``scale``; None = open), used to
#: clip the plotted intervals when ``report.metrics[].bounds`` is not given: a success rate's
#: Student-t interval over a few seeds easily runs past 0 or 100 %
DEFAULT_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "success_rate": (0.0, 1.0), "success": (0.0, 1.0), "collisions": (0.0, None),
    "collisions_obstacle": (0.0, None), "peak_force": (0.0, None),
}
DEFAULT_CURVES = {"deck": ["success_rate", "reward", "collisions", "D_current", "lambda"],
                  "insertion": ["eval_return", "eval_success"]}


def load_results(sweep_dir: str | Path) -> tuple[dict[str, Any], list[dict[str, Any] | None]]:
    """``(sweep.json, [cell record or None if the cell has not run])`` in the sweep's cell order."""
    sweep_dir = Path(sweep_dir)
    manifest_path = sweep_dir / "sweep.json"
    if not manifest_path.is_file():
        raise FileNotFoundError(f"{manifest_path} does not exist (run 'embodied sweep' first)")
    manifest = json.loads(manifest_path.read_text())
    records: list[dict[str, Any] | None] = []
    for cell in manifest["cells"]:
        records.append(load_cell_result(sweep_dir, cell["cell_id"]))
    return manifest, records


def _family(records: list[dict[str, Any] | None]) -> str:
    for r in records:
        if r and r.get("status") == "ok":
            return "deck" if "success_rate" in r["eval"]["metrics"] else "insertion"
    return "deck"


def metric_and_statistic(name: str) -> tuple[str, str]:
    """A report metric's eval JSON metric and statistic: ``"peak_ext_force.median"`` ->
    ``("peak_ext_force", "median")``; a bare name reads the ``"mean"``."""
    metric, _, stat = name.partition(".")
    return metric, stat or "mean"


def cell_metric(record: dict[str, Any], name: str) -> float:
    """The eval value of ``name`` (:func:`metric_and_statistic`) in one ok cell, NaN when the eval
    JSON lacks it."""
    metric, stat = metric_and_statistic(name)
    m = record.get("eval", {}).get("metrics", {}).get(metric)
    value = m.get(stat) if isinstance(m, dict) else None
    return float(value) if value is not None else math.nan


def check_metrics_present(metrics: list[dict[str, Any]], records: list[dict[str, Any] | None]) -> None:
    """Raise :class:`SweepConfigError` for a report metric that no finished cell's evaluation has (a misspelt name
    would otherwise fill its column with dashes), naming what the evaluations do have."""
    evals = [r["eval"]["metrics"] for r in records if r and r.get("status") == "ok" and r.get("eval")]
    if not evals:
        return
    for m in metrics:
        metric, stat = metric_and_statistic(m["name"])
        if not any(isinstance(e.get(metric), dict) and stat in e[metric] for e in evals):
            names = sorted({k for e in evals for k, v in e.items() if isinstance(v, dict)})
            stats = sorted({s for e in evals for v in e.values() if isinstance(v, dict) for s in v})
            raise SweepConfigError(f"report.metrics: {m['name']!r} is in no finished cell's evaluation; metrics: "
                                   f"{names}, each with the statistics {stats} (name.statistic, e.g. "
                                   f"{names[0]}.median; the mean by default)")


def _scaled_bounds(metric: dict[str, Any]) -> list[float | None]:
    """The metric's ``[low, high]`` in displayed units (after ``scale``), from the config or the defaults."""
    bounds = metric.get("bounds", DEFAULT_BOUNDS.get(metric["name"], (None, None)))
    scale = float(metric.get("scale", 1.0))
    ends = [None if b is None else float(b) * scale for b in bounds]
    return ends[::-1] if scale < 0 else ends  # a negative scale swaps the ends (open ones too)


def clipped_interval(stat: dict[str, float], bounds: list[float | None]) -> tuple[float, float]:
    """The 95 % interval ``(low, high)`` of ``stat``, cut to the metric's ``bounds``."""
    low, high = stat["ci95_low"], stat["ci95_high"]
    if bounds[0] is not None:
        low = max(low, bounds[0])
    if bounds[1] is not None:
        high = min(high, bounds[1])
    return low, high


def summarize(sweep_dir: str | Path) -> dict[str, Any]:
    """Every group's per-seed values and mean/CI per metric (scaled), with the paper's numbers."""
    manifest, records = load_results(sweep_dir)
    conf = manifest.get("config", {})
    report_conf = conf.get("report") or {}
    family = _family(records)
    metrics = [m if isinstance(m, dict) else {"name": m} for m in report_conf.get("metrics", DEFAULT_METRICS[family])]
    metrics = [{"name": m["name"], "label": str(m.get("label", m["name"])), "scale": float(m.get("scale", 1.0)),
                "bounds": _scaled_bounds(m)} for m in metrics]  # fmt: skip
    check_metrics_present(metrics, records)
    axes: dict[str, list[str]] = manifest.get("axes", {})
    paper = {tuple(str(e[a]) for a in axes): e for e in (conf.get("paper") or {}).get("entries", [])}
    curve_cols = report_conf.get("curves", DEFAULT_CURVES[family])
    groups: dict[str, dict[str, Any]] = {}
    failed = []
    cells = []
    for cell, rec in zip(manifest["cells"], records):
        g = groups.get(cell["group_id"])
        if g is None:
            config = {k: v for k, v in cell["config"].items() if k != "seed"}
            key = tuple(cell["labels"][a] for a in axes)
            g = groups[cell["group_id"]] = {
                "group_id": cell["group_id"], "labels": cell["labels"], "config": config,
                "seeds": [], "n_ok": 0, "n_failed": 0, "n_pending": 0, "per_seed": {m["name"]: [] for m in metrics},
                "paper": {m["name"]: paper[key][m["name"]] for m in metrics if key in paper and m["name"] in paper[key]},
                "cells": [],
            }  # fmt: skip
        g["cells"].append(cell["cell_id"])
        status = rec.get("status") if rec else None
        if status in ("ok", "failed"):
            cells.append(_cell_entry(cell, rec, metrics, curve_cols))
        if status == "ok":
            g["n_ok"] += 1
            g["seeds"].append(cell["config"]["seed"])
            for m in metrics:
                g["per_seed"][m["name"]].append(cell_metric(rec, m["name"]) * m["scale"])
        elif status == "failed":
            g["n_failed"] += 1
            failed.append({"cell_id": cell["cell_id"], "labels": cell["labels"], "seed": cell["config"]["seed"],
                           "error": rec.get("error")})  # fmt: skip
        else:
            g["n_pending"] += 1
    for g in groups.values():
        g["stats"] = {name: confidence_interval(np.array(vals, dtype=float)) for name, vals in g["per_seed"].items()}
    return {"name": manifest["name"], "description": manifest.get("description", ""),
            "conf_file": manifest.get("conf_file", ""), "versions": manifest.get("versions", {}),
            "git_commit": manifest.get("git_commit"), "axes": axes, "metrics": metrics, "family": family,
            "paper_source": (conf.get("paper") or {}).get("source", ""),
            "paper_note": (conf.get("paper") or {}).get("note", ""),
            "groups": list(groups.values()), "failed": failed, "cells": cells, "curves": curve_cols,
            "report": report_conf,
            "n_cells": len(records)}  # fmt: skip


def _last_finite(values: list[Any]) -> float | None:
    """The last finite number of a training curve (episode metrics are NaN where no episode ended)."""
    for v in reversed(values):
        if is_number(v) and math.isfinite(v):
            return float(v)
    return None


def _cell_entry(cell: dict[str, Any], rec: dict[str, Any], metrics: list[dict[str, Any]],
                curve_cols: list[str]) -> dict[str, Any]:
    """One finished (ok or failed) cell's row of ``cells.md``: scaled eval values, last curve values."""
    ok = rec.get("status") == "ok"
    curve = rec.get("curve") or {}
    return {"cell_id": cell["cell_id"], "labels": cell["labels"], "seed": cell["config"]["seed"],
            "status": rec["status"], "train_s": (rec.get("timings") or {}).get("train_s"),
            "metrics": {m["name"]: cell_metric(rec, m["name"]) * m["scale"] if ok else None for m in metrics},
            "curve_last": {c: _last_finite(curve[c]) for c in curve_cols if c in curve}}  # fmt: skip


def format_stat(stat: dict[str, float], digits: int = 2) -> str:
    """``mean ± half-width`` (``digits`` decimals); ``–`` when no seed finished; ``(n=1)`` without a CI."""
    if not stat.get("n"):
        return "–"
    if stat["n"] == 1:
        return f"{stat['mean']:.{digits}f} (n=1)"
    return f"{stat['mean']:.{digits}f} ± {(stat['ci95_high'] - stat['ci95_low']) / 2:.{digits}f}"


def _fmt_paper(v: Any) -> str:
    return "–" if v is None else f"{float(v):.2f}"


def _esc(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _md_row(cells: list[Any]) -> str:
    """One markdown table row, each cell escaped."""
    return "| " + " | ".join(_esc(c) for c in cells) + " |"


def _md_head(head: list[Any]) -> list[str]:
    """A markdown table's header row and its separator."""
    return [_md_row(head), "|" + " --- |" * len(head)]


def _budget_lines(summary: dict[str, Any]) -> list[str]:
    budgets = sorted({str(g["config"]["n_timesteps"]) for g in summary["groups"] if "n_timesteps" in g["config"]})
    untrained = sorted({g["config"]["algo"] for g in summary["groups"] if "n_timesteps" not in g["config"]})
    episodes = sorted({str(g["config"]["eval"]["n_episodes"]) for g in summary["groups"]})
    eval_seeds = sorted({str(g["config"]["eval"]["seed"]) for g in summary["groups"]})
    seeds = sorted({s for g in summary["groups"] for s in g["seeds"]})
    lines = [f"- Training budget per cell: **{', '.join(budgets) or 'none'}** frames/timesteps"
             + (" (the same for every trained cell)" if len(budgets) == 1 else " (differs between cells)")
             + (f"; not trained: {', '.join(untrained)}" if untrained else ""),
             f"- Evaluation: {', '.join(episodes)} episodes per cell, eval seed {', '.join(eval_seeds)}",
             f"- Training seeds finished: {', '.join(map(str, seeds)) or 'none'}"]  # fmt: skip
    return lines


def group_table(summary: dict[str, Any]) -> list[str]:
    """The long table: one row per group, ours and the paper's value per metric."""
    axes = list(summary["axes"])
    has_paper = {m["name"] for g in summary["groups"] for m in summary["metrics"] if m["name"] in g["paper"]}
    head = [*axes] if axes else ["group"]
    algo_column = "algo" not in axes  # an axis named algo already says it
    head += ["algo", "n"] if algo_column else ["n"]
    for m in summary["metrics"]:
        head.append(m["label"])
        if m["name"] in has_paper:
            head.append(f"{m['label']} (paper)")
    rows = _md_head(head)
    for g in summary["groups"]:
        cells = [g["labels"][a] for a in axes] if axes else ["all"]
        cells += [g["config"]["algo"], str(g["n_ok"])] if algo_column else [str(g["n_ok"])]
        for m in summary["metrics"]:
            cells.append(format_stat(g["stats"][m["name"]]))
            if m["name"] in has_paper:
                cells.append(_fmt_paper(g["paper"].get(m["name"])))
        rows.append(_md_row(cells))
    return rows


def pivot_tables(summary: dict[str, Any]) -> list[str]:
    """Per metric: rows × columns axes (``report.pivot``), ``ours (paper p)``; one per other-axis value."""
    pivot = summary["report"].get("pivot")
    if not pivot:
        return []
    r_axis, c_axis = pivot["rows"], pivot["columns"]
    axes = summary["axes"]
    others = [a for a in axes if a not in (r_axis, c_axis)]
    by_labels = {tuple(g["labels"][a] for a in axes): g for g in summary["groups"]}
    out: list[str] = []
    for m in summary["metrics"]:
        for rest in product(*(axes[a] for a in others)):
            title = f"### {m['label']}: {r_axis} × {c_axis}"
            if others:
                title += " (" + ", ".join(f"{a} = {v}" for a, v in zip(others, rest)) + ")"
            out += ["", title, "", *_md_head([f"{r_axis} \\ {c_axis}", *axes[c_axis]])]
            for r in axes[r_axis]:
                row = [r]
                for c in axes[c_axis]:
                    labels = {r_axis: r, c_axis: c, **dict(zip(others, rest))}
                    g = by_labels.get(tuple(labels[a] for a in axes))
                    if g is None:
                        row.append("–")
                        continue
                    text = format_stat(g["stats"][m["name"]])
                    if m["name"] in g["paper"]:
                        text += f" (paper {_fmt_paper(g['paper'][m['name']])})"
                    row.append(text)
                out.append(_md_row(row))
    return out


def _fmt_value(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def cell_table(summary: dict[str, Any]) -> list[str]:
    """One row per finished cell: axes, seed, status, training minutes, eval values, last curve values."""
    axes = list(summary["axes"])
    cols = [c for c in summary["curves"] if any(c in e["curve_last"] for e in summary["cells"])]
    head = ["cell", *axes, "seed", "status", "train (min)", *(m["label"] for m in summary["metrics"]),
            *(f"{c} (training, last)" for c in cols)]  # fmt: skip
    rows = _md_head(head)
    for e in summary["cells"]:
        train_s = e["train_s"]
        row = [f"`{e['cell_id']}`", *(e["labels"][a] for a in axes), str(e["seed"]), e["status"],
               _fmt_value(train_s / 60.0 if is_number(train_s) else None, 1),
               *(_fmt_value(e["metrics"][m["name"]]) for m in summary["metrics"]),
               *(_fmt_value(e["curve_last"].get(c)) for c in cols)]  # fmt: skip
        rows.append(_md_row(row))
    return rows


def cells_markdown(summary: dict[str, Any]) -> str:
    """The per-cell table alone (``cells.md``), in the sweep's cell order."""
    return "\n".join(cell_table(summary)) + "\n"


def _line_groups(summary: dict[str, Any], x_axis: str | None) -> tuple[list[str], dict[tuple, list[dict]]]:
    """x labels and, per combination of the other axes, the groups in x order."""
    axes = summary["axes"]
    xs = axes[x_axis] if x_axis else ["all"]
    lines: dict[tuple, list[dict]] = {}
    for g in summary["groups"]:
        key = tuple((a, g["labels"][a]) for a in axes if a != x_axis)
        lines.setdefault(key, []).append(g)
    return xs, lines


def plot_metrics(summary: dict[str, Any], out_dir: Path) -> list[Path]:
    """``<metric>.png``: mean ± 95 % CI (cut to the metric's bounds) vs the x axis, ours solid, the paper's dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = list(summary["axes"])
    x_axis = summary["report"].get("x") or (summary["report"].get("pivot") or {}).get("columns") or (axes[0] if axes else None)
    xs, lines = _line_groups(summary, x_axis)
    paths = []
    for m in summary["metrics"]:
        fig, ax = plt.subplots(figsize=(max(5.0, 0.8 * len(xs) + 2), 3.6))
        for i, (key, groups) in enumerate(lines.items()):
            color = f"C{i % 10}"
            label = ", ".join(f"{a}={v}" for a, v in key) or m["label"]
            pos = {(g["labels"][x_axis] if x_axis else "all"): g for g in groups}
            idx = [j for j, x in enumerate(xs) if x in pos and pos[x]["stats"][m["name"]]["n"]]
            if idx:
                st = [pos[xs[j]]["stats"][m["name"]] for j in idx]
                mean = np.array([s["mean"] for s in st])
                ends = np.array([clipped_interval(s, m["bounds"]) for s in st])  # (n, 2): low, high
                err = np.vstack([mean - ends[:, 0], ends[:, 1] - mean])
                ax.errorbar(idx, mean, yerr=err, color=color, marker="o", capsize=3, label=label)
            pj = [j for j, x in enumerate(xs) if x in pos and m["name"] in pos[x]["paper"]]
            if pj:
                ax.plot(pj, [float(pos[xs[j]]["paper"][m["name"]]) for j in pj], color=color, ls="--",
                        marker="x", alpha=0.7, label=f"{label} (paper)")  # fmt: skip
        # Tilt the tick labels when two neighbours would overlap (about 0.085 in a character at the
        # default font, against the spacing of the ticks): long method names do, D_target values not.
        spacing = (fig.get_figwidth() - 1.0) / max(len(xs), 1)
        tilted = any((len(str(a)) + len(str(b))) / 2 * 0.085 > spacing for a, b in zip(xs, xs[1:]))
        ax.set_xticks(range(len(xs)), xs, rotation=20 if tilted else 0, ha="right" if tilted else "center")
        ax.set_xlabel(x_axis or "")
        ax.set_ylabel(m["label"])
        cut = ", cut to the metric's range" if any(b is not None for b in m["bounds"]) else ""
        # Two lines: on one, a long sweep name pushed the end of the title past the figure's edge.
        ax.set_title(f"{summary['name']}: {m['label']}\n(mean ± 95% CI over seeds{cut})", fontsize=9)
        ax.grid(alpha=0.3)
        if len(lines) > 1 or any(g["paper"] for g in summary["groups"]):
            ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        path = out_dir / f"{m['name']}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _mean_curve(sweep_dir: Path, group: dict[str, Any], col: str) -> tuple[np.ndarray, np.ndarray] | None:
    runs = []
    for cell_id in group["cells"]:
        rec = load_cell_result(sweep_dir, cell_id)
        if rec is None:
            continue
        curve = rec.get("curve") or {}
        if rec.get("status") == "ok" and col in curve:
            x = curve.get("frames") or list(range(len(curve[col])))
            runs.append((np.asarray(x, float), np.asarray(curve[col], float)))
    if not runs:
        return None
    n = min(len(r[1]) for r in runs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns (no episode ended yet)
        y = np.nanmean(np.stack([r[1][:n] for r in runs]), axis=0)
    # Episode metrics exist only at the iterations where episodes ended (on the deck, every few
    # iterations): a line through the NaNs between them would draw nothing.
    keep = np.isfinite(y)
    return (runs[0][0][:n][keep], y[keep]) if keep.any() else None


def config_value(config: dict[str, Any], dotted: str | None) -> float | None:
    """The number at ``dotted`` (``hyperparams.D_target``) in a cell config, or None where it is not set."""
    if not dotted:
        return None
    value: Any = config
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return float(value) if is_number(value) else None


def plot_curves(summary: dict[str, Any], sweep_dir: Path) -> list[Path]:
    """``curve_<col>.png``: each group's training curve (mean over seeds); one panel per x-axis label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = summary["curves"]
    targets = summary["report"].get("targets", {})
    axes = list(summary["axes"])
    facet = summary["report"].get("x") or (summary["report"].get("pivot") or {}).get("columns") or (axes[0] if axes else None)
    panels = summary["axes"][facet] if facet and len(axes) > 1 else [None]
    paths = []
    for col in cols:
        curves = [(g, _mean_curve(sweep_dir, g, col)) for g in summary["groups"]]
        if not any(c is not None for _, c in curves):
            continue
        fig, axs = plt.subplots(1, len(panels), figsize=(3.4 * len(panels) + 1, 3.2), squeeze=False, sharey=True)
        for ax, panel in zip(axs[0], panels):
            i = 0
            for g, c in curves:
                if c is None or (panel is not None and g["labels"][facet] != panel):
                    continue
                label = ", ".join(f"{a}={v}" for a, v in g["labels"].items() if a != facet or panel is None) or "all"
                ax.plot(c[0], c[1], color=f"C{i % 10}", label=label, lw=1.2)
                target = config_value(g["config"], targets.get(col))
                if target is not None:  # e.g. D_target under D_current: is the curve tracking it?
                    ax.axhline(target, color=f"C{i % 10}", ls="--", lw=0.8, alpha=0.7)
                i += 1
            ax.set_title(f"{facet} = {panel}" if panel is not None else f"{summary['name']}: {col}", fontsize=9)
            ax.set_xlabel("frames")
            ax.grid(alpha=0.3)
            if i:
                ax.legend(fontsize=6)
        axs[0][0].set_ylabel(col)
        fig.tight_layout()
        path = sweep_dir / f"curve_{col}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def render_markdown(summary: dict[str, Any], plots: list[Path]) -> str:
    """``report.md``'s text."""
    name = summary["name"]
    n_ok = sum(g["n_ok"] for g in summary["groups"])
    n_pending = sum(g["n_pending"] for g in summary["groups"])
    v = summary["versions"]
    commit = summary.get("git_commit")
    lines = [f"# Sweep `{name}`", ""]
    if summary["description"]:
        lines += [summary["description"].strip(), ""]
    lines += [f"Produced by `embodied sweep --conf-file {summary['conf_file']}` and `embodied report results/{name}` "
              f"(embodied-rl {v.get('embodied_envs', '?')}" + (f", commit `{commit[:10]}`" if commit else "") + ").", "",
              *_budget_lines(summary),
              f"- Cells: {summary['n_cells']} — {n_ok} ok, {len(summary['failed'])} failed, {n_pending} not run",
              "- Entries: mean ± half-width of the 95 % Student-t confidence interval over seeds; "
              "n = seeds that finished. The plots cut the interval to the metric's range (e.g. success to [0, 100] %)"]  # fmt: skip
    if summary["paper_source"]:
        lines.append(f"- Paper's numbers: {summary['paper_source']}" + (f" — {summary['paper_note']}" if summary["paper_note"] else ""))
    lines += ["", "## Results", "", *group_table(summary)]
    piv = pivot_tables(summary)
    if piv:
        lines += ["", "## Tables", *piv]
    if plots:
        lines += ["", "## Plots", ""]
        lines += [f"![{p.stem}]({p.name})" for p in plots]
    if summary["cells"]:
        lines += ["", "## Cells", "",
                  "Every finished cell. The eval columns are as above, for the one cell; `(training, last)` is the last "
                  "value of that progress.csv column, in the column's own units (a success column there is a fraction, not %).",
                  "", *cell_table(summary)]  # fmt: skip
    if summary["failed"]:
        lines += ["", "## Failed cells", "", "| cell | labels | seed | error |", "| --- | --- | --- | --- |"]
        for f in summary["failed"]:
            labels = ", ".join(f"{a}={b}" for a, b in f["labels"].items())
            err = (str(f["error"]).splitlines() or [""])[0][:300]
            lines.append(f"| `{f['cell_id']}` | {_esc(labels)} | {f['seed']} | {_esc(err)} |")
        lines += ["", f"Details (traceback, log tail) in `results/{name}/cells/<cell>.json`; "
                      f"`embodied sweep --conf-file {summary['conf_file']} --resume` reruns them."]  # fmt: skip
    return "\n".join(lines) + "\n"


def tables_markdown(summary: dict[str, Any]) -> str:
    """The group table and the pivot tables alone (``tables.md``, what ``docs/results_*.md`` embed)."""
    return "\n".join([*group_table(summary), *pivot_tables(summary)]) + "\n"


def write_report(sweep_dir: str | Path) -> Path:
    """Write ``report.md``, ``tables.md``, ``cells.md``, ``summary.json`` and the PNG plots into ``sweep_dir``; returns report.md."""
    sweep_dir = Path(sweep_dir)
    summary = summarize(sweep_dir)
    plots = plot_metrics(summary, sweep_dir) + plot_curves(summary, sweep_dir)
    (sweep_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    (sweep_dir / "tables.md").write_text(tables_markdown(summary))
    (sweep_dir / "cells.md").write_text(cells_markdown(summary))
    out = sweep_dir / "report.md"
    out.write_text(render_markdown(summary, plots))
    return out
