"""Holes in the settings and the action interface that once let wrong runs through silently."""

from __future__ import annotations

import numpy as np
import pytest

from embodied_envs.deck import (
    DeckConfig,
    DeckConfigError,
    DeckCore,
    DeckSwarmParallelEnv,
    HeuristicPolicy,
)
from embodied_envs.deck.core import LOAD, ST_DRAWN, ST_EFFICIENT, ST_OVERLOAD, WAIT
from embodied_envs.deck.observations import STATE_GRID_CHANNELS
from embodied_envs.deck.rewards import EV_EFFICIENT, EV_OVERLOAD

from .helpers import scenario, step


@pytest.mark.parametrize("shape", [(3, 2), (6,), (1, 6), (2, 3, 1), (3,), (2,), (2, 2), (1, 3, 2)])
def test_check_actions_rejects_every_shape_but_b_by_n(shape):
    core = DeckCore(num_envs=2, num_agents=3)
    core.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(num_envs, num_agents\) = \(2, 3\)"):
        core.check_actions(np.zeros(shape, np.int64))
    with pytest.raises(ValueError, match="shape"):
        core.step(np.zeros(shape, np.int64))
    assert core.t.tolist() == [0, 0]  # nothing was stepped


def test_a_transposed_action_array_is_not_reshaped_into_the_wrong_robots():
    core = DeckCore(num_envs=2, num_agents=3)
    core.reset(seed=0)
    acts = np.array([[1, 2, 3], [4, 5, 6]])
    assert core.check_actions(acts).tolist() == acts.tolist()
    with pytest.raises(ValueError, match=r"got \(3, 2\)"):
        core.check_actions(acts.T)


def test_a_single_deck_takes_n_or_one_by_n_only():
    core = DeckCore(num_envs=1, num_agents=3)
    core.reset(seed=0)
    assert core.check_actions([1, 2, 3]).tolist() == [[1, 2, 3]]
    assert core.check_actions([[1, 2, 3]]).tolist() == [[1, 2, 3]]
    for bad in (np.zeros((3, 1), np.int64), np.zeros((1, 1, 3), np.int64), [1, 2]):
        with pytest.raises(ValueError, match=r"or \(num_agents,\) for one deck"):
            core.check_actions(bad)


def test_an_overloading_load_is_never_an_efficient_load():
    """Load 3 of 4, quantum 2: 3 <= 80 % of 4 < 4 would cross the efficient level, but the load
    overflows; it is an overload (-0.4), not an efficient load (+0.5)."""
    core = scenario(positions=[(0, 0), (2, 4)], loads=[3, 0], capacity=4, load_quantum=2)
    step(core, LOAD, WAIT)
    assert core.load[0, 0] == 4
    assert core.events[0, 0, EV_OVERLOAD] == 1 and core.events[0, 0, EV_EFFICIENT] == 0
    assert core.rewards[0, 0] == pytest.approx(-0.1 - 0.4)
    assert core.stats[0, ST_OVERLOAD] == 1 and core.stats[0, ST_EFFICIENT] == 0
    assert core.stats[0, ST_DRAWN] == 1
    # the same crossing without an overflow is efficient: 2 -> 4
    core = scenario(positions=[(0, 0), (2, 4)], loads=[2, 0], capacity=4, load_quantum=2)
    step(core, LOAD, WAIT)
    assert core.events[0, 0, EV_EFFICIENT] == 1 and core.events[0, 0, EV_OVERLOAD] == 0


def test_request_amounts_above_capacity_keep_the_state_inside_its_space():
    kw = {"num_agents": 4, "request_amount": (6, 10), "capacity": 4, "max_cycles": 60,
          "request_rate": 0.3, "request_window": (10, 20)}  # fmt: skip
    core = DeckCore(num_envs=4, **kw)
    core.reset(seed=1)
    policy = HeuristicPolicy(core, seed=0)
    hw = core.layout.shape[0] * core.layout.shape[1]
    rem = STATE_GRID_CHANNELS.index("request_remaining")
    biggest = 0.0
    while not core.truncated.all():
        s = core.state()
        assert s.min() >= -1.0 and s.max() <= 1.0
        biggest = max(biggest, float(s[:, rem * hw : (rem + 1) * hw].max()))
        core.step(policy())
    assert biggest >= 0.6  # amounts of 6..10 units, normalised by request_amount[1] = 10
    assert core.episode_metrics()["unloads"].sum() > 0  # split deliveries of big requests
    env = DeckSwarmParallelEnv(**kw)
    env.reset(seed=2)
    assert env.state_space.contains(env.state())


DEFAULT_SHORTEST = DeckConfig.request_lead[0] + DeckConfig.request_window[0]


@pytest.mark.parametrize(
    "kwargs, shortest",
    [
        ({"max_cycles": DEFAULT_SHORTEST - 1}, DEFAULT_SHORTEST),  # the default request ranges
        ({"max_cycles": 29, "request_lead": (0, 5), "request_window": (30, 60)}, 30),
        ({"max_cycles": 12, "request_lead": (3, 5), "request_window": (10, 20)}, 13),
        ({"max_cycles": 1, "request_window": (2, 2)}, 2),
    ],
)
def test_a_max_cycles_that_holds_no_request_is_an_error_naming_max_cycles(kwargs, shortest):
    with pytest.raises(DeckConfigError, match=rf"max_cycles={kwargs['max_cycles']} .*{shortest}"):
        DeckCore(**kwargs)
    DeckCore(**{**kwargs, "max_cycles": shortest})  # the shortest request just fits
