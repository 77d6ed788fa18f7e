"""Whether the deck's numba kernels are in numba's on-disk cache, and a note when they are not.

The deck kernels are compiled with ``@njit(cache=True)``: the first process that uses them
compiles them (about a minute on 2 cores) and writes the machine code next to the sources
(``__pycache__/*.nbi`` index + ``*.nbc`` data); later processes load it in a second or two. A
fresh install, a new numba, another CPU or an edited source file starts cold again.

:func:`is_cached` asks numba's own cache index, the way numba does before it compiles: an entry
for the current source stamp (mtime and size of the ``.py``), numba version, CPU/codegen
("magic tuple") and bytecode hash, whose data file exists. :func:`note_if_cold` prints one line
on stderr before a cold start so that a long first call does not look like a hang.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from typing import Any, TextIO

#: what :func:`note_if_cold` prints (one line on stderr)
COLD_MESSAGE = "compiling the deck simulator (first use, ~1 min; cached afterwards)"


def is_cached(dispatcher: Any) -> bool | None:
    """Whether ``dispatcher`` (a numba ``@njit(cache=True)`` function) has an overload in the
    on-disk cache that this process can load instead of compiling.

    Returns None when it cannot tell (no caching enabled on the function, or numba's cache
    internals are not the ones this reads).
    """
    cache = getattr(dispatcher, "_cache", None)
    index_key = getattr(cache, "_index_key", None)
    cache_file = getattr(cache, "_cache_file", None)
    if index_key is None or cache_file is None or not hasattr(cache_file, "_load_index"):
        return None  # cache=False (a NullCache) or another numba
    try:
        codegen = dispatcher.targetctx.codegen()
        # {} when there is no index, or it is from another numba version or an older source file
        index = cache_file._load_index()
        cache_path = cache._cache_path
    except Exception:  # noqa: BLE001 - an unreadable index: numba itself would recompile
        return False
    for key, data_name in index.items():
        try:
            valid = index_key(key[0], codegen) == key  # same CPU/codegen and bytecode
        except Exception:  # noqa: BLE001 - a key of another layout
            continue
        if valid and os.path.isfile(os.path.join(cache_path, data_name)):
            return True
    return False


def cold_kernels(kernels: Iterable[Any]) -> list[str]:
    """Names of the ``kernels`` that the next call would compile (not in the disk cache)."""
    return [getattr(k, "__name__", repr(k)) for k in kernels if is_cached(k) is False]


def deck_kernels(num_envs: int, policy: str | None = None, state: bool = False) -> list[Any]:
    """The numba kernels that a :class:`~embodied_envs.deck.core.DeckCore` of ``num_envs`` decks
    calls from Python on reset, step and observation (the ones it calls from inside these are
    compiled into them), with ``state``: its global state too (the TorchRL env's every step),
    plus those of ``policy`` (``"heuristic"``, ``"planner"``; None or ``"random"``: none)."""
    from embodied_envs.deck import core, heuristic, observations, planner

    parallel = num_envs >= core.PARALLEL_MIN_DECKS
    kernels = [
        core._reset_batch,
        core._step_batch_parallel if parallel else core._step_batch_serial,
        observations.observe_batch_parallel if parallel else observations.observe_batch_serial,
    ]
    if state:
        kernels.append(observations.state_batch_parallel if parallel else observations.state_batch_serial)
    if policy == "heuristic":
        kernels.append(heuristic._heuristic_actions)
    elif policy == "planner":
        kernels.append(planner._plan_batch_parallel if num_envs >= 16 else planner._plan_batch_serial)
    elif policy not in (None, "random"):
        raise ValueError(f"policy must be 'random', 'heuristic', 'planner' or None, got {policy!r}")
    return kernels


def note_if_cold(kernels: Iterable[Any], stream: TextIO | None = None) -> bool:
    """Print :data:`COLD_MESSAGE` on ``stream`` (stderr) when any of ``kernels`` is not cached.

    Returns whether it printed.
    """
    if not cold_kernels(kernels):
        return False
    out = sys.stderr if stream is None else stream
    print(COLD_MESSAGE, file=out, flush=True)
    return True
