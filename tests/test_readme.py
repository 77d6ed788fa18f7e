"""Every ```python snippet of the README runs as a script (in a fresh interpreter, in an empty
folder) and prints what it shows.

The training snippets keep their real budgets in the README; the test cuts them to a few steps
with the substitutions below, each of which must match the README text exactly as often as
listed, so a README edit that they no longer fit fails here instead of going untested.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)

#: EDPF-BDR hyperparameters for a few-second run (the trainer's tests use the same)
TINY_EDPF = ("TINY = dict(num_envs=4, rollout_len=8, n_epochs=1, minibatch_size=16, diversity_batch=8, "
             "lstm_hidden=16, feature_dim=16, shared_hidden=32, critic_hidden=32)\n")  # fmt: skip
TINY_SAC = '{"learning_starts": 40, "batch_size": 16, "buffer_size": 500}'

#: snippet marker -> (text prepended, [(old, new, times old occurs)])
TINY_BUDGETS: dict[str, tuple[str, list[tuple[str, str, int]]]] = {
    'api.train("edpf_bdr"': (TINY_EDPF, [
        ("n_timesteps=500_000", "n_timesteps=64", 2),
        ('env_kwargs={"num_agents": 4}', 'env_kwargs={"num_agents": 4, "max_cycles": 40}', 2),
        ('hyperparams={"D_target": 2.0}', 'hyperparams={"D_target": 2.0, **TINY}', 1),
        ("EDPFConfig(", "EDPFConfig(**TINY, ", 1),
        ("n_episodes=50", "n_episodes=2", 1),
    ]),
    "ResidualSAC(": ("", [
        ("learning_starts=1000", "learning_starts=40, batch_size=16, buffer_size=500", 1),
        ("gym.make(env_id)", "gym.make(env_id, horizon=30)", 1),
        ("model.learn(100_000)", "model.learn(100)", 1),
        ("evaluate_insertion(model, env_id, n_episodes=100)",
         'evaluate_insertion(model, env_id, {"horizon": 30}, n_episodes=1)', 1),
        ('api.train("residual_sac", env_id, seed=0)',
         f'api.train("residual_sac", env_id, seed=0, n_timesteps=100, env_kwargs={{"horizon": 30}}, '
         f"hyperparams={TINY_SAC})", 1),
        ("api.evaluate(run, n_episodes=100)", "api.evaluate(run, n_episodes=1)", 1),
    ]),
}  # fmt: skip
#: what makes a snippet a training one (it then needs an entry in TINY_BUDGETS)
TRAINS = re.compile(r"api\.train\(|\.learn\(|\.train\(\)")


def _marker(code: str) -> str | None:
    found = [m for m in TINY_BUDGETS if m in code]
    assert len(found) <= 1, f"a snippet matches several TINY_BUDGETS markers: {found}"
    return found[0] if found else None


def tiny(code: str) -> str:
    """The snippet with its training budgets cut (unchanged when it trains nothing)."""
    marker = _marker(code)
    if marker is None:
        assert not TRAINS.search(code), f"a training snippet without TINY_BUDGETS entry:\n{code}"
        return code
    prelude, subs = TINY_BUDGETS[marker]
    for old, new, times in subs:
        assert code.count(old) == times, f"README snippet {marker!r}: {old!r} occurs {code.count(old)}x, not {times}x"
        code = code.replace(old, new)
    return prelude + code


def _params() -> list:
    out = []
    for k, code in enumerate(BLOCKS):
        first = code.strip().splitlines()[0]
        marks = [pytest.mark.slow] if _marker(code) else []
        out.append(pytest.param(code, id=f"{k}-{first[:40]}", marks=marks))
    return out


def test_readme_has_the_snippets_this_test_knows():
    assert len(BLOCKS) >= 4
    for marker in TINY_BUDGETS:
        assert sum(marker in code for code in BLOCKS) == 1, marker


@pytest.mark.parametrize("code", _params())
def test_readme_snippet_runs_as_a_script(code: str, tmp_path: Path) -> None:
    script = tmp_path / "snippet.py"
    script.write_text(tiny(code))
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600 if _marker(code) else 240)  # fmt: skip
    assert done.returncode == 0, f"{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    n_prints = len(re.findall(r"^\s*print\(", code, flags=re.M))
    assert n_prints >= 1, "a snippet that prints nothing shows nothing when run as a script"
    assert len(done.stdout.strip().splitlines()) >= n_prints, done.stdout
