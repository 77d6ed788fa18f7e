"""The scripted heuristic's deck figures as a markdown table, from ``embodied rollout --json`` files.

The JSON files come from (one per swarm size N)::

    embodied rollout --policy heuristic --env-kwargs num_agents:N layout:small --episodes 20 \
        --seed 10000 --video '' --json results/deck_reference/heuristic_NN.json

and, for the large deck, ``layout:large`` with ``--json results/deck_reference/heuristic_NN_large.json``.

Usage::

    python scripts/deck/reference_table.py [--dir results/deck_reference]   # -> <dir>/table.md
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

COLUMNS = (("success_rate", "success (%)", 100.0), ("cumulative_reward_mean", "mean cumulative reward", 1.0),
           ("collisions", "collisions", 1.0), ("requests_issued", "requests issued", 1.0),
           ("requests_delivered", "requests delivered", 1.0))  # fmt: skip


def reference_table(folder: str | Path) -> str:
    """One row per ``heuristic_N*.json`` in ``folder``, by deck layout then N: means over the episodes."""
    runs = [json.loads(p.read_text()) for p in Path(folder).glob("heuristic_N*.json")]
    def layout(run: dict) -> str:
        return run["env_kwargs"].get("layout", "small")  # the env's default deck

    runs.sort(key=lambda r: (layout(r) != "small", r["env_kwargs"]["num_agents"]))
    head = ["deck", "N", "policy", "episodes", *(label for _, label, _ in COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    for r in runs:
        cells = [layout(r), str(r["env_kwargs"]["num_agents"]), r["policy"], str(len(r["episodes"]))]
        cells += [f"{r['summary'][key] * scale:.2f}" for key, _, scale in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default="results/deck_reference")
    args = ap.parse_args()
    out = Path(args.dir) / "table.md"
    out.write_text(reference_table(args.dir))
    print(out.read_text())


if __name__ == "__main__":
    main()
