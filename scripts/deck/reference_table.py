"""The deck reference table: random, greedy heuristic and expert planner over N and disturbances.

Every cell is one policy on one deck with N robots under one disturbance, 20 episodes, episode k
seeded 10000 + k, run by :func:`embodied_envs.deck.rollout.run_deck_rollout` (the function behind
``embodied rollout``):

* policies ``random`` (uniform over the valid actions, ``random_valid_actions``), ``heuristic``
  (``HeuristicPolicy``: every robot greedy, no coordination) and ``planner`` (``PlannerPolicy``:
  centralised EDF assignment with PIBT moves);
* decks ``carrier`` with N = 1..8 and ``carrier_large`` with N = 16, 32, 64 (the calibrated decks),
  and the open decks ``small`` (N = 1, 2, 4, 8) and ``large`` (N = 16, 32, 64) beside them;
* disturbances ``none``, ``sway`` and ``obstacles``;
* the request parameters :data:`REQUEST_KWARGS` (passed explicitly, so a cell does not change when
  the DeckConfig defaults do; docs/deck_calibration.md says how they were chosen).

It writes one JSON per cell, ``<dir>/<policy>_<layout>_N<N>_<disturbance>.json`` (the rollout's
record: env kwargs, every episode's metrics, the summary; plus the cell and its wall time), and
``<dir>/summary.md`` (the success rate of every cell, one row per deck and N) and
``<dir>/table.md``: the same overview, then per cell the mean success rate (%) with its 95 %
Student-t interval over the episodes, agent collisions (blocked robot-steps) and agent collision events (conflicts) per
episode, obstacle collisions, deliveries and requests issued per episode.

Each cell is the same as the command line (here planner, carrier, N = 8, no disturbance)::

    embodied rollout --policy planner --episodes 20 --seed 10000 --video '' --no-progress \
        --env-kwargs layout:carrier num_agents:8 disturbance:none request_rate:0.02 \
        request_lead:[0,20] request_window:[40,80] request_amount:[1,4] max_cycles:300 \
        --json results/deck_reference/planner_carrier_N8_none.json

Usage::

    python scripts/deck/reference_table.py                  # every cell (~3 min on 2 cores), then the table
    python scripts/deck/reference_table.py --resume         # skip cells whose JSON exists
    python scripts/deck/reference_table.py --only policy=planner --only N=16,32,64
    python scripts/deck/reference_table.py --only layout=carrier --only disturbance=none --resume
    python scripts/deck/reference_table.py --table-only     # rebuild table.md from the JSON files
    python scripts/deck/reference_table.py --list           # print the cells it would run
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

POLICIES = ("random", "heuristic", "planner")
#: deck -> swarm sizes
SIZES = {"carrier": (1, 2, 3, 4, 5, 6, 7, 8), "carrier_large": (16, 32, 64),
         "small": (1, 2, 4, 8), "large": (16, 32, 64)}  # the open decks: the contrast
DISTURBANCES = ("none", "sway", "obstacles")
EPISODES = 20
SEED = 10_000
#: The request parameters proposed as DeckConfig defaults (docs/deck_calibration.md).
REQUEST_KWARGS: dict[str, Any] = {
    "request_rate": 0.02,
    "request_lead": (0, 20),
    "request_window": (40, 80),
    "request_amount": (1, 4),
    "max_cycles": 300,
}
DEFAULT_DIR = Path("results/deck_reference")
#: (metric, column header, scale) of the per-episode means in the table
COLUMNS = (
    ("collisions_agent", "agent collisions (robot-steps)", 1.0),
    ("collision_events_agent", "agent collision events", 1.0),
    ("collisions_obstacle", "obstacle collisions", 1.0),
    ("requests_delivered", "deliveries", 1.0),
    ("requests_issued", "requests issued", 1.0),
)
FILTER_KEYS = ("policy", "layout", "N", "disturbance")


# ---------------------------------------------------------------------------------------- cells
def all_cells() -> Iterator[dict[str, Any]]:
    """Every cell of the table, cheap ones first (decks, then N, then policy, then disturbance)."""
    for layout, sizes in SIZES.items():
        for n in sizes:
            for policy in POLICIES:
                for disturbance in DISTURBANCES:
                    yield {"policy": policy, "layout": layout, "N": n, "disturbance": disturbance}


def cell_file(cell: dict[str, Any]) -> str:
    """The cell's JSON file name."""
    return f"{cell['policy']}_{cell['layout']}_N{cell['N']}_{cell['disturbance']}.json"


def env_kwargs(cell: dict[str, Any]) -> dict[str, Any]:
    """The deck kwargs of a cell (the request parameters as lists, as JSON stores them)."""
    kw: dict[str, Any] = {"layout": cell["layout"], "num_agents": cell["N"], "disturbance": cell["disturbance"]}
    kw.update({k: list(v) if isinstance(v, tuple) else v for k, v in REQUEST_KWARGS.items()})
    return kw


def parse_only(specs: list[str]) -> dict[str, set[str]]:
    """``["policy=planner,heuristic", "N=8"]`` -> ``{"policy": {...}, "N": {"8"}}``."""
    out: dict[str, set[str]] = {}
    for spec in specs:
        key, sep, values = spec.partition("=")
        key = key.strip()
        if not sep or key not in FILTER_KEYS or not values:
            raise SystemExit(f"--only {spec!r}: use KEY=VALUE[,VALUE] with KEY one of {', '.join(FILTER_KEYS)}")
        out.setdefault(key, set()).update(v.strip() for v in values.split(",") if v.strip())
    return out


def selected(cell: dict[str, Any], only: dict[str, set[str]]) -> bool:
    return all(str(cell[k]) in values for k, values in only.items())


def run_cell(cell: dict[str, Any], folder: Path, episodes: int = EPISODES) -> dict[str, Any]:
    """Run one cell's episodes and write its JSON; returns the record."""
    from embodied_envs.deck.rollout import run_deck_rollout

    start = time.perf_counter()
    record = run_deck_rollout(env_kwargs(cell), episodes=episodes, policy=cell["policy"], seed=SEED,
                              video=None, progress=False)  # fmt: skip
    record["cell"] = dict(cell)
    record["wall_seconds"] = round(time.perf_counter() - start, 2)
    record["source"] = source_state()
    folder.mkdir(parents=True, exist_ok=True)
    (folder / cell_file(cell)).write_text(json.dumps(record, indent=1) + "\n")
    return record


def source_state() -> dict[str, Any]:
    """The checkout the cell ran from: the commit and the simulator/policy files that differ from it."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "embodied_envs/deck"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.split("\n")  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return {"git_commit": None, "modified": []}
    return {"git_commit": commit, "modified": sorted(line[3:] for line in dirty if line.strip())}


# ---------------------------------------------------------------------------------------- table
def _episode_mean(run: dict[str, Any], key: str) -> str:
    vals = [ep[key] for ep in run["episodes"] if key in ep]
    if len(vals) < len(run["episodes"]):
        return "n/a"  # a metric the simulator did not report when the cell ran
    return f"{float(np.mean(vals)):.1f}"


def _success(run: dict[str, Any]) -> tuple[str, float]:
    from embodied_algos.evaluation import confidence_interval  # the evaluation's own t interval

    ci = confidence_interval(np.array([ep["success_rate"] for ep in run["episodes"]]), low=0.0,
                             high=1.0)  # fmt: skip
    if ci["n"] == 0:
        return "n/a", math.nan
    return f"{100 * ci['mean']:.1f} [{100 * ci['ci95_low']:.1f}, {100 * ci['ci95_high']:.1f}]", ci["mean"]


def load_runs(folder: str | Path) -> dict[tuple, dict[str, Any]]:
    """The cell JSON files of ``folder`` keyed by ``(layout, N, policy, disturbance)``."""
    runs = {}
    for path in sorted(Path(folder).glob("*_N*_*.json")):
        run = json.loads(path.read_text())
        cell = run.get("cell")
        if not cell:
            continue
        runs[(cell["layout"], cell["N"], cell["policy"], cell["disturbance"])] = run
    return runs


def _order(key: tuple) -> tuple:
    layout, n, policy, disturbance = key
    lay = list(SIZES).index(layout) if layout in SIZES else len(SIZES)
    pol = POLICIES.index(policy) if policy in POLICIES else len(POLICIES)
    dist = DISTURBANCES.index(disturbance) if disturbance in DISTURBANCES else len(DISTURBANCES)
    return lay, n, pol, dist, layout, policy, disturbance


def reference_table(folder: str | Path, summary_only: bool = False) -> str:
    """``table.md`` of the cell JSON files in ``folder``: a success overview, then one full table
    per disturbance (means per episode; success with its 95 % interval over the episodes).
    With ``summary_only``, the overview alone (``summary.md``, what the docs embed)."""
    runs = load_runs(folder)
    keys = sorted(runs, key=_order)
    episodes = sorted({len(r["episodes"]) for r in runs.values()})
    seeds = sorted({r["seed"] for r in runs.values()})
    request = {k: runs[keys[0]]["env_kwargs"].get(k) for k in REQUEST_KWARGS} if keys else {}
    lines = [
        "# Deck reference table",
        "",
        f"Episodes per cell: {', '.join(map(str, episodes))}; episode k seeded {', '.join(map(str, seeds))} + k. "
        "Request parameters: " + ", ".join(f"`{k}={_fmt(v)}`" for k, v in request.items()) + ". "
        "Written by `python scripts/deck/reference_table.py`.",
        "",
        "## Success rate (%), mean over the episodes",
        "",
    ]
    disturbances = [d for d in DISTURBANCES if any(k[3] == d for k in keys)]
    policies = [p for p in POLICIES if any(k[2] == p for k in keys)]
    head = ["deck", "N"] + [f"{p} {d}" for d in disturbances for p in policies]
    lines += ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    for layout, n in sorted({(k[0], k[1]) for k in keys}, key=lambda x: _order((x[0], x[1], "", ""))):
        row = [layout, str(n)]
        for d in disturbances:
            for p in policies:
                run = runs.get((layout, n, p, d))
                row.append("" if run is None else _pct(run))
        lines.append("| " + " | ".join(row) + " |")
    if summary_only:
        return "\n".join(lines[6:]) + "\n"  # the overview table without the page header
    for d in disturbances:
        lines += ["", f"## Disturbance `{d}`", ""]
        head = ["deck", "N", "policy", "success (%) [95 % CI]", *(label for _, label, _ in COLUMNS)]
        lines += ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
        for key in (k for k in keys if k[3] == d):
            run = runs[key]
            cells = [key[0], str(key[1]), key[2], _success(run)[0]]
            cells += [_episode_mean(run, metric) for metric, _, _ in COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _pct(run: dict[str, Any]) -> str:
    mean = _success(run)[1]
    return "n/a" if math.isnan(mean) else f"{100 * mean:.1f}"


def _fmt(v: Any) -> str:
    return f"({v[0]}, {v[1]})" if isinstance(v, (list, tuple)) else str(v)


# ---------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=str(DEFAULT_DIR), help=f"output folder (default {DEFAULT_DIR})")
    ap.add_argument("--resume", action="store_true", help="skip cells whose JSON already exists")
    ap.add_argument("--only", action="append", default=[], metavar="KEY=VALUE[,VALUE]",
                    help=f"run only matching cells; KEY one of {', '.join(FILTER_KEYS)}; repeatable")
    ap.add_argument("--episodes", type=int, default=EPISODES,
                    help=f"episodes per cell (default {EPISODES}; the reference uses {EPISODES})")
    ap.add_argument("--table-only", action="store_true", help="only rebuild table.md from the JSON files")
    ap.add_argument("--list", action="store_true", help="print the selected cells and exit")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    folder = Path(args.dir)
    only = parse_only(args.only)
    cells = [c for c in all_cells() if selected(c, only)]
    if args.list:
        for c in cells:
            done = (folder / cell_file(c)).exists()
            print(f"{cell_file(c)}{'  (exists)' if done else ''}")
        return 0
    if not args.table_only:
        todo = [c for c in cells if not (args.resume and (folder / cell_file(c)).exists())]
        from tqdm.auto import tqdm

        # weight a cell by its agent-steps so the bar's rate and ETA mean something
        weight = {cell_file(c): c["N"] * args.episodes for c in todo}
        with tqdm(total=sum(weight.values()), disable=args.no_progress, unit="robot-ep",
                  desc=f"{len(todo)} cells") as bar:  # fmt: skip
            for c in todo:
                bar.set_postfix_str(cell_file(c).removesuffix(".json"))
                record = run_cell(c, folder, args.episodes)
                bar.update(weight[cell_file(c)])
                bar.write(f"{cell_file(c):48s} success {100 * record['summary']['success_rate']:5.1f} %  "
                          f"({record['wall_seconds']:.0f} s)")  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.md").write_text(reference_table(folder, summary_only=True))
    out = folder / "table.md"
    out.write_text(reference_table(folder))
    print(out.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
