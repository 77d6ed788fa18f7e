"""Random numbers for the deck, usable inside numba kernels.

The simulator draws every random number from a *counter-based* generator: a draw is the
SplitMix64 hash of the episode's key and the draw's address ``(step, stream, index)``, with no
state that advances. So the draw that decides, say, whether aircraft 2 issues a request at step
37 is the same whatever the robots did before: for one seed, every policy faces the same request
schedule, the same sudden-obstacle cells and the same sway slips as far as the rules allow
(a busy aircraft issues nothing, an obstacle cannot appear under a robot). Comparisons between
policies on the same seeds are then paired.

Each deck ``b`` of a core seeded ``s`` has a root from ``(s, b)``; its ``e``-th episode since the
seed has the key ``episode_key(root, e)``. A deck's episodes therefore depend only on the seed,
the deck index, the episode's rank and the actions, whatever the batch size, the thread count or
which other decks were reset.

The sequential ``next_uniform`` stream remains for policies (the heuristic's jitter).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_S16, _S24 = np.uint64(16), np.uint64(24)
_INV_2_53 = 1.0 / 9007199254740992.0

#: Streams of the simulator's draws (the ``stream`` part of a draw's address).
STREAM_SPAWN, STREAM_REQUEST, STREAM_OBSTACLE, STREAM_SLIP, STREAM_HANDLING = range(5)
#: Draws per aircraft and step on :data:`STREAM_REQUEST`: arrival, amount, lead, window.
REQUEST_DRAWS = 4


@njit(cache=True, inline="always")
def mix64(z: np.uint64) -> np.uint64:
    """The SplitMix64 output function (a bijective 64-bit mixer; a stateless hash)."""
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def episode_key(root: np.uint64, episode: int) -> np.uint64:
    """The key of the ``episode``-th episode (0-based) of a deck with stream root ``root``."""
    return mix64(root + _GOLDEN * np.uint64(episode + 1))


@njit(cache=True, inline="always")
def draw_uniform(key: np.uint64, t: int, stream: int, index: int) -> float:
    """The float in [0, 1) at address ``(t, stream, index)`` of an episode with ``key``.

    ``t >= -1`` is the step (-1 for draws made at reset), ``stream < 256`` one of the
    ``STREAM_*`` constants, ``index < 65536`` the draw within it (an agent, an aircraft field...).
    """
    address = (np.uint64(t + 2) << _S24) | (np.uint64(stream) << _S16) | np.uint64(index)
    return (mix64(key ^ mix64(address * _GOLDEN)) >> _S11) * _INV_2_53


@njit(cache=True, inline="always")
def draw_int(key: np.uint64, t: int, stream: int, index: int, lo: int, hi: int) -> int:
    """A uniform integer in the inclusive range [lo, hi] at address ``(t, stream, index)``."""
    return lo + int(draw_uniform(key, t, stream, index) * (hi - lo + 1))


@njit(cache=True, inline="always")
def next_uniform(states: np.ndarray, b: int) -> float:
    """Advance the sequential stream ``states[b]`` and return a float in [0, 1)."""
    s = states[b] + _GOLDEN
    states[b] = s
    return (mix64(s) >> _S11) * _INV_2_53


@njit(cache=True, inline="always")
def next_int(states: np.ndarray, b: int, lo: int, hi: int) -> int:
    """A uniform integer in the inclusive range [lo, hi] from the sequential stream ``states[b]``."""
    return lo + int(next_uniform(states, b) * (hi - lo + 1))


def deck_seeds(seed: int | None, num_decks: int, offset: int = 0) -> np.ndarray:
    """Stream roots for decks ``offset .. offset + num_decks - 1`` of a run seeded ``seed``.

    ``seed=None`` draws fresh entropy (not reproducible, like Gymnasium's ``reset(seed=None)``).
    """
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % (2**63))
    states = np.empty(num_decks, dtype=np.uint64)
    for k in range(num_decks):
        states[k] = np.random.SeedSequence([int(seed), offset + k]).generate_state(1, np.uint64)[0]
    return states
