"""Render one frame of each built-in deck layout for the docs.

Usage: ``python scripts/render_deck_layouts.py`` -> ``docs/figures/deck_<layout>.png``.
Each frame is the state after 20 heuristic steps (seed 0), so robots, loads and open requests
are visible.
"""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from embodied_envs.deck import BUILTIN_LAYOUTS, DeckCore, HeuristicPolicy
from embodied_envs.deck.render import render_deck

AGENTS = {"small": 8, "large": 64, "carrier": 8, "carrier_large": 64}
#: pixels per cell
CELL = {"small": 24, "large": 16, "carrier": 24, "carrier_large": 16}


def main(out_dir: str = "docs/figures") -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name in BUILTIN_LAYOUTS:
        core = DeckCore(num_envs=1, num_agents=AGENTS[name], layout=name, disturbance="obstacles",
                        obstacle_rate=0.3)  # fmt: skip
        core.reset(seed=0)
        policy = HeuristicPolicy(core)
        for _ in range(20):
            core.step(policy())
        path = out / f"deck_{name}.png"
        Image.fromarray(render_deck(core, cell=CELL[name])).save(path)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
