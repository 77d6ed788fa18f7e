"""Helpers to build hand-made deck scenarios."""

from __future__ import annotations

import numpy as np

from embodied_envs.deck import DeckCore

# A 3 x 5 corridor: supply at the left end, one aircraft service point at the right end.
CORRIDOR = """
S...T
.#...
.....
"""


def scenario(
    map_text: str = CORRIDOR,
    positions: list[tuple[int, int]] = ((2, 0), (2, 4)),
    loads: list[int] | None = None,
    request: tuple[int, int, int] | None = None,
    **kwargs,
) -> DeckCore:
    """A one-deck core with agents placed by hand and at most one request on aircraft 0.

    ``request = (amount, t_open, t_due)``. Random arrivals are off unless kwargs turn them on.
    """
    kwargs.setdefault("request_rate", 0.0)
    kwargs.setdefault("initial_requests", False)
    kwargs.setdefault("congestion", False)
    core = DeckCore(num_envs=1, layout=map_text, num_agents=len(positions), **kwargs)
    core.reset(seed=0)
    core.pos[0] = np.asarray(positions, dtype=np.int32)
    core.hist[0, :] = core.pos[0]
    if loads is not None:
        core.load[0] = np.asarray(loads, dtype=np.int32)
    if request is not None:
        amount, t_open, t_due = request
        core.req_active[0, 0] = 1
        core.req_amount[0, 0] = amount
        core.req_rem[0, 0] = amount
        core.req_open[0, 0] = t_open
        core.req_due[0, 0] = t_due
        core.stats[0, 0] = 1  # requests_issued
    core.observe()
    return core


def step(core: DeckCore, *actions: int) -> None:
    """Step the single deck with one action per agent."""
    core.step(np.asarray([actions], dtype=np.int64))


# ---------------------------------------------------------------------------- layouts
def builtin_map_names() -> list[str]:
    """Every map shipped in ``embodied_envs/deck/maps/``: the named built-ins and any new file."""
    from importlib import resources

    from embodied_envs.deck import BUILTIN_LAYOUTS

    folder = resources.files("embodied_envs.deck").joinpath("maps")
    files = sorted(p.name[:-4] for p in folder.iterdir() if p.name.endswith(".txt"))
    return list(BUILTIN_LAYOUTS) + [name for name in files if name not in BUILTIN_LAYOUTS]


def layout_arg(name: str) -> str:
    """The ``layout=`` value of a map of :func:`builtin_map_names` (a name or the file path)."""
    from importlib import resources

    from embodied_envs.deck import BUILTIN_LAYOUTS

    if name in BUILTIN_LAYOUTS:
        return name
    return str(resources.files("embodied_envs.deck").joinpath(f"maps/{name}.txt"))


# ---------------------------------------------------------------------------- requests
def set_request(core: DeckCore, k: int, amount: int, t_open: int, t_due: int, b: int = 0) -> None:
    """Put a request (amount, t_open, t_due) on aircraft ``k`` of deck ``b`` and re-observe."""
    core.req_active[b, k] = 1
    core.req_amount[b, k] = amount
    core.req_rem[b, k] = amount
    core.req_open[b, k] = t_open
    core.req_due[b, k] = t_due
    core.observe()


# ---------------------------------------------------------------------------- policies
def masked_random_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One action per robot, uniform over the True entries of its ``(..., 8)`` action mask."""
    scores = rng.random(mask.shape) * np.asarray(mask, dtype=bool)
    return scores.argmax(axis=-1).astype(np.int64)
