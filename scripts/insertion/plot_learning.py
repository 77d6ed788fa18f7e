"""Learning curves of the insertion comparison (planner, plain SAC, ResidualSAC) as PNG.

Reads every ``benchmarks/results/insertion_learning_*.json`` written by
``benchmarks/residual_sac_learning.py`` and draws, per env, success rate / return / mean Q of
the seeded evaluations against training minutes, with the planner alone and the paper's figures
as horizontal references. Runs of one method with different seeds share a colour.

    python scripts/insertion/plot_learning.py  # -> docs/figures/insertion_learning_<env>.png
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_table import method_of  # noqa: E402

PAPER = {"success": 0.985, "return": 180.0, "mean_q": 75.0}
PANELS = (("success", "success rate (100 seeded episodes)"), ("return", "episode return"),
          ("mean_q", "mean Q(s, a_t) over the episode"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", default="benchmarks/results")
    parser.add_argument("--out-dir", default="docs/figures")
    args = parser.parse_args()
    runs = defaultdict(list)
    for path in sorted(Path(args.results).glob("insertion_learning_*.json")):
        data = json.loads(path.read_text())
        runs[data["env_id"]].append(data)
    for env_id, group in runs.items():
        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        methods = sorted({method_of(run["algo"]) for run in group})
        for ax, (key, title) in zip(axes, PANELS):
            labelled = set()
            for run in sorted(group, key=lambda r: (method_of(r["algo"]), r["seed"])):
                method = method_of(run["algo"])
                n_seeds = sum(method_of(r["algo"]) == method for r in group)
                xs = [p["train_minutes"] for p in run["curve"]]
                ys = [p[key] for p in run["curve"]]
                label = None if method in labelled else (method + (f" ({n_seeds} seeds)" if n_seeds > 1 else ""))
                labelled.add(method)
                ax.plot(xs, ys, marker="o", ms=3, lw=1.2, color=f"C{methods.index(method) % 10}", label=label)
            if key == "success":
                ax.axhline(group[0]["planner_success"], color="grey", ls=":", label="planner alone")
            if key == "return":
                ax.axhline(group[0]["planner_return"], color="grey", ls=":", label="planner alone")
            ax.axhline(PAPER[key], color="k", ls="--", lw=0.8, label=f"paper ({PAPER[key]:g})")
            ax.set_xlabel("training minutes (2-core CPU, 1 torch thread)")
            ax.set_title(title)
            ax.grid(alpha=0.3)
        axes[0].set_ylim(-0.02, 1.02)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"{env_id}: seeded evaluations during training")
        fig.tight_layout()
        out = Path(args.out_dir) / f"insertion_learning_{env_id.split('/')[-1]}.png"
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
        plt.close(fig)
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
