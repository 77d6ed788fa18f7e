"""Deck maps: the built-in named layouts and a plain-text map format.

A map is a rectangle of characters, one row a line:

=====  ==========================================================
char   meaning
=====  ==========================================================
``.``  free deck floor
``#``  island (static obstacle)
``P``  parked aircraft body (static obstacle)
``E``  elevator (static obstacle)
``S``  ammunition supply point (walkable; ``load`` works here)
``T``  aircraft service point (walkable; ``unload`` works here,
       each ``T`` is one aircraft that issues requests)
``@``  spawn cell (optional; without any, agents spawn on random
       free floor cells)
=====  ==========================================================

Lines that start with ``;`` are comments; leading/trailing blank lines are ignored. A malformed
map raises :class:`MapError` naming the row and column (both 1-based, counted in map rows).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

#: Cell kinds, stored in :attr:`Layout.kind`.
FLOOR, ISLAND, AIRCRAFT_BODY, ELEVATOR, SUPPLY, TARGET, SPAWN = range(7)
_CHAR_TO_KIND = {
    ".": FLOOR,
    "#": ISLAND,
    "P": AIRCRAFT_BODY,
    "E": ELEVATOR,
    "S": SUPPLY,
    "T": TARGET,
    "@": SPAWN,
}
OBSTACLE_KINDS = (ISLAND, AIRCRAFT_BODY, ELEVATOR)
BUILTIN_LAYOUTS = ("small", "large", "carrier", "carrier_large")
#: distance of a cell from which a point cannot be reached
UNREACHABLE = np.iinfo(np.int32).max // 2


class MapError(ValueError):
    """A deck map that cannot be parsed; the message names the row and column."""


@dataclass(frozen=True)
class Layout:
    """A parsed deck map.

    Attributes:
        name: the layout's name (a built-in name, a file name or ``"custom"``).
        kind: ``(H, W)`` uint8 array of cell kinds (see the module constants).
        static_obstacle: ``(H, W)`` bool, True where nothing may drive.
        supply_cells: ``(S, 2)`` int array of ``(row, col)`` of supply points.
        target_cells: ``(A, 2)`` int array of ``(row, col)`` of aircraft service points.
        spawn_cells: ``(K, 2)`` int array of spawn cells; empty means "any free floor cell".
    """

    name: str
    kind: np.ndarray
    static_obstacle: np.ndarray = field(repr=False)
    supply_cells: np.ndarray = field(repr=False)
    target_cells: np.ndarray = field(repr=False)
    spawn_cells: np.ndarray = field(repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the deck."""
        return self.kind.shape  # type: ignore[return-value]

    @property
    def free_floor_cells(self) -> np.ndarray:
        """``(F, 2)`` cells where agents may spawn when the map has no ``@``: floor and spawn."""
        return np.argwhere((self.kind == FLOOR) | (self.kind == SPAWN))

    def to_text(self) -> str:
        """The map in the text format (round-trips through :func:`parse_map`)."""
        inv = {v: k for k, v in _CHAR_TO_KIND.items()}
        return "\n".join("".join(inv[int(k)] for k in row) for row in self.kind) + "\n"


def parse_map(text: str, name: str = "custom") -> Layout:
    """Parse a deck map written in the text format of this module.

    Raises:
        MapError: on an unknown character, ragged rows, or a map without supply points or
            aircraft; the message names the row and column.
    """
    lines = [ln.rstrip("\r\n").rstrip() for ln in text.splitlines()]
    numbered = [(i + 1, ln) for i, ln in enumerate(lines) if not ln.lstrip().startswith(";")]
    while numbered and not numbered[0][1].strip():
        numbered.pop(0)
    while numbered and not numbered[-1][1].strip():
        numbered.pop()
    if not numbered:
        raise MapError(f"map {name!r} is empty")
    width = len(numbered[0][1])
    rows = []
    for r, (line_no, line) in enumerate(numbered, start=1):
        if len(line) != width:
            raise MapError(
                f"map {name!r}: row {r} (line {line_no}) has {len(line)} columns, "
                f"expected {width} like row 1"
            )
        row = []
        for c, ch in enumerate(line, start=1):
            if ch not in _CHAR_TO_KIND:
                raise MapError(
                    f"map {name!r}: unknown character {ch!r} at row {r}, column {c} "
                    f"(line {line_no}); allowed: {' '.join(repr(k) for k in _CHAR_TO_KIND)}"
                )
            row.append(_CHAR_TO_KIND[ch])
        rows.append(row)
    kind = np.asarray(rows, dtype=np.uint8)
    if not (kind == SUPPLY).any():
        raise MapError(f"map {name!r} has no supply point 'S'")
    if not (kind == TARGET).any():
        raise MapError(f"map {name!r} has no aircraft service point 'T'")
    return Layout(
        name=name,
        kind=kind,
        static_obstacle=np.isin(kind, OBSTACLE_KINDS),
        supply_cells=np.argwhere(kind == SUPPLY),
        target_cells=np.argwhere(kind == TARGET),
        spawn_cells=np.argwhere(kind == SPAWN),
    )


def load_layout(layout: str | Path | Layout) -> Layout:
    """Resolve ``layout``: a built-in name (:data:`BUILTIN_LAYOUTS`), a path to a map file,
    a map given inline as text (it contains a newline), or an already parsed :class:`Layout`."""
    if isinstance(layout, Layout):
        return layout
    if isinstance(layout, Path) or (isinstance(layout, str) and "\n" not in layout):
        key = str(layout)
        if key in BUILTIN_LAYOUTS:
            text = resources.files("embodied_envs.deck").joinpath(f"maps/{key}.txt").read_text()
            return parse_map(text, name=key)
        path = Path(key)
        if path.is_file():
            return parse_map(path.read_text(), name=path.name)
        raise MapError(
            f"layout {key!r} is neither a built-in layout {BUILTIN_LAYOUTS} nor an existing map "
            "file; pass a name, a path, or the map text itself"
        )
    if isinstance(layout, str):
        return parse_map(layout)
    raise TypeError(f"layout must be a name, a path, map text or a Layout, got {type(layout)!r}")


def distance_fields(static: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(P, H, W)`` BFS step distances from every cell to each point, avoiding static obstacles
    (:data:`UNREACHABLE` where a point cannot be reached)."""
    h, w = static.shape
    out = np.full((len(points), h, w), UNREACHABLE, dtype=np.int32)
    for p, (r0, c0) in enumerate(points):
        out[p, r0, c0] = 0
        queue = deque([(int(r0), int(c0))])
        while queue:
            r, c = queue.popleft()
            d = out[p, r, c] + 1
            for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if 0 <= nr < h and 0 <= nc < w and not static[nr, nc] and out[p, nr, nc] > d:
                    out[p, nr, nc] = d
                    queue.append((nr, nc))
    return out
