"""Invariants of the deck simulator under arbitrary (unmasked) action sequences."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from embodied_envs.deck import DeckCore
from embodied_envs.deck.core import NUM_ACTIONS, ST_DELIVERED, ST_DRAWN

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def episodes(draw):
    n = draw(st.integers(2, 8))
    steps = draw(st.integers(1, 60))
    disturbance = draw(st.sampled_from(["none", "sway", "obstacles"]))
    actions = draw(
        st.lists(
            st.lists(st.integers(0, NUM_ACTIONS - 1), min_size=n, max_size=n),
            min_size=steps,
            max_size=steps,
        )
    )
    seed = draw(st.integers(0, 2**31 - 1))
    return n, disturbance, np.asarray(actions, dtype=np.int64), seed


@SETTINGS
@given(episodes())
def test_invariants_hold_every_step(ep):
    n, disturbance, actions, seed = ep
    core = DeckCore(
        num_envs=2, num_agents=n, disturbance=disturbance, max_cycles=50, request_rate=0.3,
        sway_amplitude_deg=15.0, obstacle_rate=0.5, shaping=float(seed % 3),
    )  # fmt: skip
    core.reset(seed=seed)
    cap = core.cfg.capacity
    for t, acts in enumerate(actions):
        if core.truncated[0]:
            core.reset()
        core.step(np.stack([acts, acts[::-1]]))
        for b in range(2):
            cells = {tuple(p) for p in core.pos[b].tolist()}
            assert len(cells) == n, f"two agents share a cell at step {t}"
            for r, c in cells:
                assert not core.static[r, c], "an agent stands on a static obstacle"
        assert np.all((core.load >= 0) & (core.load <= cap))
        drawn = core.stats[:, ST_DRAWN]
        assert np.array_equal(drawn, core.load.sum(axis=1) + core.stats[:, ST_DELIVERED])
        expected = core.events.astype(np.float64) @ core.weights + core.congestion + core.shaping
        np.testing.assert_allclose(core.rewards, expected, rtol=0, atol=1e-12)
        assert np.all(np.isfinite(core.view)) and np.all(np.isfinite(core.proprio))


@SETTINGS
@given(st.integers(0, 2**31 - 1), st.integers(2, 6))
def test_every_issued_request_is_resolved_by_the_end(seed, n):
    core = DeckCore(num_envs=4, num_agents=n, max_cycles=80, request_rate=0.2)
    core.reset(seed=seed)
    rng = np.random.default_rng(seed)
    while not core.truncated[0]:
        core.step(rng.integers(0, NUM_ACTIONS, (4, n)))
    m = core.episode_metrics()
    assert np.array_equal(m["requests_issued"], m["requests_delivered"] + m["requests_timed_out"])
    assert np.all(m["requests_open"] == 0)


def test_masked_actions_never_hit_static_obstacles():
    core = DeckCore(num_envs=8, num_agents=8, disturbance="obstacles", obstacle_rate=0.5)
    core.reset(seed=3)
    rng = np.random.default_rng(0)
    while not core.truncated[0]:
        mask = core.action_mask
        acts = (rng.random(mask.shape) * mask).argmax(-1)
        core.step(acts)
    m = core.episode_metrics()
    assert m["collisions_obstacle"].sum() == 0  # no sway: obstacle hits only come from unmasked moves
    assert m["execution_errors"].sum() == 0  # masked load/unload never fail
