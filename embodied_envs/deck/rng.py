"""Per-deck random streams (SplitMix64) usable inside numba kernels.

Each deck owns one 64-bit state, so a deck's episode depends only on its own seed and the
actions it receives: deck ``b`` of a batch seeded ``s`` replays exactly like a single deck seeded
``(s, b)``, whatever the batch size or the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def next_uniform(states: np.ndarray, b: int) -> float:
    """Advance deck ``b``'s stream and return a float in [0, 1)."""
    s = states[b] + _GOLDEN
    states[b] = s
    z = (s ^ (s >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return (z >> _S11) * _INV_2_53


@njit(cache=True, inline="always")
def next_int(states: np.ndarray, b: int, lo: int, hi: int) -> int:
    """A uniform integer in the inclusive range [lo, hi] from deck ``b``'s stream."""
    return lo + int(next_uniform(states, b) * (hi - lo + 1))


def deck_seeds(seed: int | None, num_decks: int, offset: int = 0) -> np.ndarray:
    """Initial stream states for decks ``offset .. offset + num_decks - 1`` of a run seeded ``seed``.

    ``seed=None`` draws fresh entropy (not reproducible, like Gymnasium's ``reset(seed=None)``).
    """
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % (2**63))
    states = np.empty(num_decks, dtype=np.uint64)
    for k in range(num_decks):
        states[k] = np.random.SeedSequence([int(seed), offset + k]).generate_state(1, np.uint64)[0]
    return states
