"""Deck learning curves (success over training minutes and frames) as one PNG per deck and N.

Reads the JSON files that ``benchmarks/edpf_learning.py`` writes (default: every
``benchmarks/results/deck_learning/**/*.json``) and draws, for each (deck, N), the evaluated
success of every run against training minutes and against frames, sampled (solid) and greedy
(dashed), with the 95 % interval of the sampled points shaded and the paper's 95.0 % as a line.
A run family is its file name without the seed (``mappo_carrier_n4_s1`` -> ``mappo_carrier_n4``):
one colour per family, one marker per seed. The runs under ``explore/`` (exploratory variants) go
to a second figure, beside the default EDPF-BDR runs for reference.

    python scripts/deck/plot_learning.py   # -> docs/figures/deck_learning_<deck>_n<N>[_explore].png
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


MARKERS = "osd^v<>"


def load(paths: list[Path]) -> dict[tuple[str, int, bool], list[tuple[str, dict]]]:
    """Runs grouped by (deck, N, exploratory), each with its label (the file's stem)."""
    groups: dict[tuple[str, int, bool], list[tuple[str, dict]]] = defaultdict(list)
    references: dict[tuple[str, int], list[tuple[str, dict]]] = defaultdict(list)
    for path in sorted(paths):
        run = json.loads(path.read_text())
        if not run.get("curve"):
            continue
        kw = run.get("env_kwargs", {})
        deck, n = kw.get("layout", "carrier"), int(kw.get("num_agents", 4))
        explore = path.parent.name == "explore"
        groups[(deck, n, explore)].append((path.stem, run))
        if not explore and run.get("algo") == "edpf_bdr":
            references[(deck, n)].append((path.stem, run))
    for (deck, n, explore), runs in groups.items():
        if explore:  # the default EDPF-BDR runs beside the variants
            runs.extend(references[(deck, n)])
    return groups


def _family(label: str) -> tuple[str, str]:
    """(family, seed) of a file stem: ``mappo_carrier_n4_s1`` -> (``mappo_carrier_n4``, ``1``)."""
    m = re.fullmatch(r"(.*)_s(\d+)", label)
    return (m.group(1), m.group(2)) if m else (label, "")


def plot(deck: str, n: int, runs: list[tuple[str, dict]], out: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    seeds_of: dict[str, list[str]] = defaultdict(list)
    for label, _ in runs:
        family, seed = _family(label)
        seeds_of[family].append(seed)
    families = sorted(seeds_of)
    for seeds in seeds_of.values():
        seeds.sort()
    for label, run in sorted(runs):
        family, seed = _family(label)
        colour = f"C{families.index(family) % 10}"
        marker = MARKERS[seeds_of[family].index(seed) % len(MARKERS)]
        first = seeds_of[family].index(seed) == 0
        n_seeds = len(seeds_of[family])
        legend = f"{family} ({n_seeds} seed{'s' if n_seeds > 1 else ''})" if first else None
        curve = run["curve"]
        for ax, x_key, scale in ((axes[0], "minutes", 1.0), (axes[1], "frames", 1e-3)):
            x = [p[x_key] * scale for p in curve]
            s = [p["sampled"]["success_rate"] for p in curve]
            ax.plot(x, [v["mean"] for v in s], color=colour, marker=marker, ms=3,
                    label=legend if ax is axes[0] else None)
            ax.fill_between(x, [v["ci95_low"] for v in s], [v["ci95_high"] for v in s], color=colour, alpha=0.15)
            if all("greedy" in p for p in curve):
                ax.plot(x, [p["greedy"]["success_rate"]["mean"] for p in curve], color=colour, ls="--", lw=1)
    for ax, xlabel in ((axes[0], "training wall-clock minutes (evaluations not counted)"),
                       (axes[1], "training frames (thousands of deck-steps)")):  # fmt: skip
        ax.axhline(0.95, color="grey", ls=":", lw=1)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (20 episodes; solid sampled, dashed greedy)")
    axes[0].set_ylim(0, 1.02)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Deck learning, {deck}, N = {n} (dotted: the paper's 95.0 %; one marker per seed)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("paths", nargs="*", type=Path, help="JSON files (default: benchmarks/results/deck_learning)")
    parser.add_argument("--out-dir", type=Path, default=ROOT / "docs" / "figures")
    args = parser.parse_args()
    paths = args.paths or list((ROOT / "benchmarks" / "results" / "deck_learning").rglob("*.json"))
    for (deck, n, explore), runs in sorted(load(paths).items()):
        name = f"deck_learning_{deck}_n{n}{'_explore' if explore else ''}.png"
        print(f"wrote {plot(deck, n, runs, args.out_dir / name)}")


if __name__ == "__main__":
    main()
