"""Type predicates shared by every config and kwarg check in the package.

Python counts ``True`` as an ``int`` (``isinstance(True, int)`` holds), so a plain ``isinstance``
check would let ``num_agents: true`` in a YAML file through as 1. These predicates reject bools;
the validators that use them name the setting and what is allowed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["is_finite_number", "is_int", "is_number"]


def is_int(value: Any, *, allow_numpy: bool = False) -> bool:
    """An ``int``, not a bool; with ``allow_numpy``, a NumPy integer too (``np.bool_`` is not one)."""
    types = (int, np.integer) if allow_numpy else int
    return isinstance(value, types) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """An ``int`` or ``float``, not a bool."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def is_finite_number(value: Any) -> bool:
    """An ``int`` or ``float``, not a bool, and neither NaN nor infinite."""
    return is_number(value) and math.isfinite(value)
