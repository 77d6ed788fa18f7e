"""The PettingZoo view: API conformance, seeding, determinism, errors."""

from __future__ import annotations

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import embodied_envs
from embodied_envs.deck import DeckConfigError, DeckCore, DeckSwarmParallelEnv

ENV_ID = embodied_envs.DECK_ENV_ID


def test_registered_in_pettingzoo():
    env = pettingzoo.make("parallel", ENV_ID, num_agents=8, disturbance="sway")
    assert isinstance(env, DeckSwarmParallelEnv)
    assert env.cfg.num_agents == 8 and env.cfg.disturbance == "sway"
    embodied_envs.register_all()  # idempotent: no duplicate, no error
    assert ENV_ID in pettingzoo.parallel_registry


@pytest.mark.parametrize("disturbance", ["none", "sway", "obstacles"])
def test_parallel_api(disturbance):
    env = pettingzoo.make("parallel", ENV_ID, num_agents=4, disturbance=disturbance, max_cycles=60)
    parallel_api_test(env, num_cycles=200)


def test_parallel_seed():
    parallel_seed_test(lambda: pettingzoo.make("parallel", ENV_ID, num_agents=4, disturbance="sway"))


def _rollout(seed: int, **kwargs) -> list:
    env = pettingzoo.make("parallel", ENV_ID, **kwargs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    trace = []
    while env.agents:
        actions = {a: int(rng.integers(0, 8)) for a in env.agents}
        obs, rew, _, _, _ = env.step(actions)
        trace.append((obs["robot_0"]["observation"]["view"].copy(), list(rew.values()), env.state()))
    return trace


@pytest.mark.parametrize("disturbance", ["none", "sway", "obstacles"])
def test_same_seed_same_rollout_bit_for_bit(disturbance):
    a = _rollout(7, num_agents=4, disturbance=disturbance, max_cycles=80)
    b = _rollout(7, num_agents=4, disturbance=disturbance, max_cycles=80)
    c = _rollout(8, num_agents=4, disturbance=disturbance, max_cycles=80)
    for (va, ra, sa), (vb, rb, sb) in zip(a, b):
        assert np.array_equal(va, vb) and ra == rb and np.array_equal(sa, sb)
    assert any(not np.array_equal(sa, sc) for (_, _, sa), (_, _, sc) in zip(a, c))


def test_batched_deck_equals_single_deck_with_same_stream():
    """Deck b of a batch seeded s replays like deck 0 of a single env seeded s (same stream)."""
    batch = DeckCore(num_envs=32, num_agents=4, disturbance="obstacles")  # parallel kernel
    single = DeckCore(num_envs=1, num_agents=4, disturbance="obstacles")  # serial kernel
    batch.reset(seed=5)
    single.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(100):
        acts = rng.integers(0, 8, (32, 4))
        batch.step(acts)
        single.step(acts[:1])
        assert np.array_equal(batch.view[0], single.view[0])
        assert np.array_equal(batch.rewards[0], single.rewards[0])
    assert np.array_equal(batch.state()[0], single.state()[0])


def test_observation_shapes_and_state():
    env = DeckSwarmParallelEnv(num_agents=3, frame_stack=4, view_radius=2)
    obs, infos = env.reset(seed=0)
    o = obs["robot_2"]
    assert o["observation"]["view"].shape == (4, 9, 5, 5)
    assert o["observation"]["proprio"].shape == (16,)
    assert o["action_mask"].dtype == np.int8
    assert env.observation_space("robot_2").contains(o)
    assert env.state_space.contains(env.state())
    # a fresh episode repeats its first frame through the whole stack
    view = o["observation"]["view"]
    assert all(np.array_equal(view[k], view[-1]) for k in range(4))


def test_episode_metrics_at_the_end():
    env = DeckSwarmParallelEnv(num_agents=2, max_cycles=30)
    env.reset(seed=0)
    while env.agents:
        _, _, _, truncs, infos = env.step({a: 0 for a in env.agents})
    assert all(truncs.values())
    ep = infos["robot_0"]["episode"]
    for key in ("success_rate", "cumulative_reward", "collisions_agent", "collisions_obstacle",
                "requests_delivered", "requests_timed_out"):  # fmt: skip
        assert key in ep
    assert ep["cumulative_reward"] == pytest.approx([-0.1 * 30] * 2, abs=1e-9)


def test_render_rgb_array():
    env = DeckSwarmParallelEnv(num_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3


def test_bad_kwargs_are_clear_errors():
    with pytest.raises(DeckConfigError, match="num_agent.*did you mean 'num_agents'"):
        pettingzoo.make("parallel", ENV_ID, num_agent=4)
    with pytest.raises(DeckConfigError, match="disturbance='storm'.*'none', 'sway', 'obstacles'"):
        DeckSwarmParallelEnv(disturbance="storm")
    with pytest.raises(DeckConfigError, match="request_window"):
        DeckSwarmParallelEnv(request_window=(10, 5))
    with pytest.raises(DeckConfigError, match="num_agents=200 does not fit"):
        DeckSwarmParallelEnv(num_agents=200)
    with pytest.raises(ValueError, match="render_mode"):
        DeckSwarmParallelEnv(render_mode="human")


def test_bad_actions_are_clear_errors():
    env = DeckSwarmParallelEnv(num_agents=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing \\['robot_1'\\]"):
        env.step({"robot_0": 0})
    with pytest.raises(ValueError, match="robot_1.*out of range"):
        env.step({"robot_0": 0, "robot_1": 9})
    core = DeckCore(num_envs=2, num_agents=3)
    core.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        core.step(np.zeros((3, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="integers"):
        core.step(np.full((2, 3), 0.5))
