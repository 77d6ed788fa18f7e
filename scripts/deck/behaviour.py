"""Which behaviours differ between the robots of trained EDPF-BDR swarms, per D_target variant.

For every finished cell of a deck sweep whose ``--axis`` label is one of ``--variants``, runs
``--episodes`` evaluation episodes of the cell's π_final and measures how differently its robots
act (:mod:`embodied_algos.edpf_bdr.behaviour`). Writes ``behaviour.json`` (every run's per-robot
profile and distances), ``table.md`` (mean ± 95 % CI over the runs of a variant) and
``occupancy.png`` (where each robot spends its time, for the best run of the first two variants).

Usage::

    python scripts/deck/behaviour.py --sweep results/deck_main_quick \
        --variants unconstrained,0,2 [--only N=2] --out results/deck_behaviour_n2
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from embodied_algos.edpf_bdr.behaviour import behaviour_summary, behaviour_table, record_behaviour  # noqa: E402
from embodied_algos.sweep.cell import local_run_dir  # noqa: E402
from embodied_algos.sweep.config import SweepConfigError, expand, parse_sweep, select_cells  # noqa: E402
from embodied_algos.sweep.report import load_results  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", required=True, help="results/<sweep> of a deck sweep")
    ap.add_argument("--axis", default="D_target", help="the grid axis whose labels --variants names")
    ap.add_argument("--variants", required=True, help="comma-separated labels of --axis, e.g. unconstrained,0,2")
    ap.add_argument("--only", action="append", default=[], metavar="AXIS=LABEL[,LABEL]",
                    help="keep only these cells, as embodied sweep --only (e.g. --only N=2)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=10_000, help="evaluation seed (the sweep's eval seed by default)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    manifest, records = load_results(args.sweep)
    axes = list(manifest["config"].get("grid", {}))
    if args.axis not in axes:
        sys.exit(f"--axis {args.axis!r} is not an axis of {args.sweep}; allowed: {axes}")
    variants = [v.strip() for v in args.variants.split(",")]
    labels = sorted({r["labels"][args.axis] for r in records if r})
    unknown = [v for v in variants if v not in labels]
    if unknown:
        sys.exit(f"--variants {unknown} are not {args.axis} labels of {args.sweep}; allowed: {labels}")
    cfg = parse_sweep(manifest["config"], manifest["config_text"])  # the merged config: no extends left
    try:
        keep = {c.cell_id for c in select_cells(cfg, expand(cfg), args.only)} if args.only else None
    except SweepConfigError as exc:
        sys.exit(str(exc))
    chosen = [r for r in records if r and r.get("status") == "ok" and r["labels"][args.axis] in variants
              and (keep is None or r["cell_id"] in keep)]  # fmt: skip
    data = {"sweep": args.sweep, "axis": args.axis, "only": args.only, "episodes": args.episodes, "seed": args.seed,
            "command": "python scripts/deck/behaviour.py " + " ".join(argv or sys.argv[1:]),
            "variants": {v: [] for v in variants}}  # fmt: skip
    occupancy = {}
    for rec in tqdm(chosen, desc="runs", unit="run"):
        counts = record_behaviour(local_run_dir(args.sweep, rec["run_dir"]), n_episodes=args.episodes, seed=args.seed)
        summary = behaviour_summary(counts)
        summary.update(cell_id=rec["cell_id"], seed=rec["config"]["seed"], run_dir=rec["run_dir"])
        data["variants"][rec["labels"][args.axis]].append(summary)
        occupancy[rec["cell_id"]] = counts.occupancy
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "behaviour.json").write_text(json.dumps(data, indent=2))
    (out / "table.md").write_text(behaviour_table(data))
    plot_occupancy(data, occupancy, variants[:2], out / "occupancy.png")
    print((out / "table.md").read_text())
    print(f"wrote {out}/behaviour.json, table.md, occupancy.png")
    return 0


def plot_occupancy(data: dict, occupancy: dict[str, np.ndarray], variants: list[str], path: Path) -> None:
    """Per-robot occupancy heatmaps of each variant's most successful run (rows: variants)."""
    best = {v: max(data["variants"][v], key=lambda r: r["success_rate"]) for v in variants if data["variants"][v]}
    n = max(len(occupancy[r["cell_id"]]) for r in best.values())
    fig, axes = plt.subplots(len(best), n, figsize=(3.2 * n, 2.6 * len(best)), squeeze=False)
    for row, (variant, run) in enumerate(best.items()):
        occ = occupancy[run["cell_id"]]
        share = occ / occ.sum(axis=(1, 2), keepdims=True)
        for i in range(n):
            ax = axes[row, i]
            ax.imshow(share[i], cmap="magma", vmin=0, vmax=share.max())
            ax.set_xticks([]), ax.set_yticks([])
            r = run["robots"][i]
            ax.set_title(f"{data['axis']}={variant} seed {run['seed']}, robot {i}\n"
                         f"unloads {r['unloads']}, carrying {100 * r['carrying']:.0f} %", fontsize=8)  # fmt: skip
    fig.suptitle("Share of each robot's steps spent on each deck cell (most successful run per variant)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
