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
    assert np.array_equal(view, env.core.view[0, 2])
    assert np.array_equal(o["observation"]["proprio"], env.core.proprio[0, 2])
    # a step shifts the stack: oldest first, the newest frame last
    frames = [view]
    for t in range(3):
        obs, *_ = env.step({a: 1 + (t % 4) for a in env.agents})
        frames.append(obs["robot_2"]["observation"]["view"])
        assert np.array_equal(frames[-1][:-1], frames[-2][1:])
    assert not np.array_equal(frames[-1][-1], frames[0][-1])  # the robots did move
    assert np.array_equal(frames[-1][0], frames[0][-1])  # the reset frame is the oldest now


def test_episode_metrics_at_the_end():
    # requests that cannot close inside 30 steps unless drawn short: no timeouts, no deliveries
    env = DeckSwarmParallelEnv(num_agents=2, max_cycles=30, request_lead=(0, 5),
                               request_window=(30, 60))  # fmt: skip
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
    """Cells are 24 px squares in their documented colours, robots discs, an 18 px status strip."""
    from embodied_envs.deck.render import _agent_colour

    env = DeckSwarmParallelEnv(num_agents=2, layout="small", render_mode="rgb_array")
    env.reset(seed=0)
    core = env.core
    core.dyn[0, 0, 8] = 1  # a sudden obstacle on the top row (no robot there: see below)
    assert not (core.pos[0] == (0, 8)).all(-1).any()
    frame = env.render()
    cell = 24
    assert frame.dtype == np.uint8 and frame.shape == (8 * cell + 18, 16 * cell, 3)

    def centre(r: int, c: int) -> tuple:
        return tuple(frame[r * cell + cell // 2, c * cell + cell // 2].tolist())

    assert centre(3, 1) == (235, 150, 40)  # supply point 'S'
    assert centre(3, 6) == (60, 60, 70)  # island '#'
    assert centre(1, 5) == (110, 130, 160)  # parked aircraft 'P'
    assert centre(0, 8) == (200, 50, 50)  # sudden obstacle
    for i, (r, c) in enumerate(core.pos[0].tolist()):
        assert centre(r, c) == _agent_colour(i, 2)  # robot disc
    free = [(r, c) for r in range(8) for c in range(16) if core.layout.kind[r, c] == 0
            and not (core.pos[0] == (r, c)).all(-1).any() and not core.dyn[0, r, c]]  # fmt: skip
    r, c = free[0]
    assert centre(r, c) == (185, 188, 192)  # floor
    assert tuple(frame[r * cell, c * cell].tolist()) == (165, 168, 172)  # grid line
    now = int(core.t[0])
    for k, (r, c) in enumerate(core.layout.target_cells.tolist()):  # service points
        is_open = core.req_active[0, k] and core.req_open[0, k] <= now <= core.req_due[0, k]
        corner = tuple(frame[r * cell + cell - 4, c * cell + 3].tolist())
        assert corner == ((60, 220, 90) if is_open else (80, 150, 90)), k
    assert tuple(frame[-1, -1].tolist()) == (30, 30, 35)  # status strip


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
