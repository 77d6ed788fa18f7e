"""The deck's numba kernels come from the disk cache after the first use, and a cold start says so."""

from __future__ import annotations

import importlib
import io
import subprocess
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import numpy as np

from embodied_envs.deck.jit_cache import (
    COLD_MESSAGE,
    cold_kernels,
    deck_kernels,
    is_cached,
    note_if_cold,
)
from embodied_envs.deck.rollout import run_deck_rollout

KERNELS = textwrap.dedent("""
    from numba import njit

    @njit(cache=True)
    def twice(x):
        return 2 * x

    @njit(cache=False)
    def thrice(x):
        return 3 * x
""")


def _load(path: Path) -> ModuleType:
    """Import ``path`` under its own name (numba's cached code refers to its module by name)."""
    sys.modules.pop(path.stem, None)
    importlib.invalidate_caches()
    return importlib.import_module(path.stem)


def test_is_cached_reads_numba_s_index_and_a_second_process_loads_it(tmp_path, monkeypatch):
    path = tmp_path / "tiny_kernels.py"
    path.write_text(KERNELS)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "tiny_kernels", raising=False)  # gone again after the test
    mod = _load(path)
    assert is_cached(mod.twice) is False  # nothing compiled yet
    assert is_cached(mod.thrice) is None  # no caching asked for: cannot be cached
    out = io.StringIO()
    assert note_if_cold([mod.twice], stream=out) and out.getvalue() == COLD_MESSAGE + "\n"
    assert mod.twice(21) == 42  # compiles and writes __pycache__/tiny_kernels.twice-*.nbi/.nbc
    assert is_cached(mod.twice) is True
    assert cold_kernels([mod.twice]) == []
    out = io.StringIO()
    assert not note_if_cold([mod.twice], stream=out) and out.getvalue() == ""
    # another process loads that machine code instead of compiling (what is_cached promised)
    probe = ("import sys; sys.path.insert(0, sys.argv[1]); import tiny_kernels as m; m.twice(1); "
             "print(sum(m.twice.stats.cache_hits.values()), sum(m.twice.stats.cache_misses.values()))")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", probe, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "0"]
    # an edited source file (another stamp) is cold again, as numba would recompile it
    path.write_text(KERNELS + "\n# edited\n")
    assert is_cached(_load(path).twice) is False


def test_the_rollout_kernels_are_cached_once_a_rollout_ran(capsys):
    kernels = deck_kernels(1, "heuristic")
    assert all(is_cached(k) is not None for k in kernels)  # real caching dispatchers
    run_deck_rollout({"num_agents": 2, "max_cycles": 40}, episodes=1, policy="heuristic", video=None, progress=False)
    capsys.readouterr()
    assert cold_kernels(kernels) == []  # every kernel listed is one the rollout compiled (or loaded)
    run_deck_rollout({"num_agents": 2, "max_cycles": 40}, episodes=1, policy="heuristic", video=None, progress=False)
    assert COLD_MESSAGE not in capsys.readouterr().err  # warm: no note
    assert len(deck_kernels(64, "planner")) == 4


def test_the_state_kernel_is_listed_for_the_torchrl_env_s_use():
    from embodied_envs.deck.core import DeckCore

    core = DeckCore(num_envs=2, num_agents=2, max_cycles=40)
    core.reset(seed=0)
    core.step(np.zeros((2, 2), np.int64))
    core.state()
    kernels = deck_kernels(2, state=True)
    assert len(kernels) == len(deck_kernels(2)) + 1 and cold_kernels(kernels) == []
