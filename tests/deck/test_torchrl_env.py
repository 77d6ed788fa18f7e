"""The native TorchRL view of the deck: specs, rollouts, determinism, partial resets, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from embodied_envs.deck.config import DeckConfigError
from embodied_envs.deck.torchrl_env import (
    EPISODE_METRICS,
    DeckSwarmTorchEnv,
    episode_metrics_at_done,
)

B, N, T = 4, 3, 25  # decks, agents, max_cycles (short, so rollouts cross episode ends)


def make_env(**kwargs) -> DeckSwarmTorchEnv:
    """A small batched env; kwargs override the defaults."""
    base = {"num_envs": B, "num_agents": N, "seed": 7, "max_cycles": T}
    base.update(kwargs)
    return DeckSwarmTorchEnv(**base)


def assert_td_identical(a: TensorDict, b: TensorDict) -> None:
    """Every leaf equal bit for bit (NaN == NaN), and the same keys."""
    keys_a = set(a.keys(True, True))
    assert keys_a == set(b.keys(True, True))
    for key in keys_a:
        x, y = a.get(key), b.get(key)
        assert x.dtype == y.dtype and x.shape == y.shape, key
        if x.is_floating_point():
            assert torch.equal(torch.isnan(x), torch.isnan(y)), key
            x, y = torch.nan_to_num(x, nan=0.0), torch.nan_to_num(y, nan=0.0)
        assert torch.equal(x, y), key


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"flat_observation": True, "frame_stack": 2},
        {"num_envs": 1, "num_agents": 2, "disturbance": "sway"},
        {"num_envs": 20, "disturbance": "obstacles", "congestion": False},  # parallel kernels
        {"flat_observation": True, "structured_observation": False},
    ],
)
def test_check_env_specs(kwargs):
    env = make_env(**kwargs)
    check_env_specs(env, seed=0)
    assert env.batch_size == torch.Size([env.num_envs])


def test_spec_shapes_match_the_core():
    env = make_env(flat_observation=True, frame_stack=2, view_radius=2)
    core = env.core
    td = env.reset()
    assert td["agents", "observation", "view"].shape == (B, N, 2, 9, 5, 5)
    assert td["agents", "observation", "view"].shape == core.view.shape
    assert td["agents", "observation", "proprio"].shape == (B, N, 16)
    assert td["agents", "action_mask"].dtype == torch.bool
    assert td["agents", "action_mask"].shape == (B, N, 8)
    assert td["state"].shape == (B, core.state_dim)
    assert td["agents", "observation_flat"].shape == (B, N, env.flat_observation_dim)
    flat = torch.cat(
        (
            td["agents", "observation", "view"].reshape(B, N, -1),
            td["agents", "observation", "proprio"],
        ),
        dim=-1,
    )
    assert torch.equal(td["agents", "observation_flat"], flat)
    # flat-only mode gives the same vector without the structured entries
    flat_only = make_env(
        flat_observation=True, structured_observation=False, frame_stack=2, view_radius=2
    )
    td_flat = flat_only.reset()
    assert ("agents", "observation") not in td_flat.keys(True)
    assert torch.equal(td_flat["agents", "observation_flat"], flat)
    assert env.group_map == {"agents": [f"agent_{i}" for i in range(N)]}
    assert env.full_action_spec["agents", "action"].space.n == 8


def test_rollout_random_policy_respects_masks_and_rewards_match_events():
    env = make_env()
    td = env.rollout(50, break_when_any_done=False)  # crosses two episode ends (T = 25)
    assert td.batch_size == (B, 50)
    action, mask = td["agents", "action"], td["agents", "action_mask"]
    # masks are not trivially all True, and rand_action only draws allowed actions
    assert not bool(mask.all())
    assert bool(mask.gather(-1, action.unsqueeze(-1)).all())
    # the reward is the reward-table dot product of the logged events plus congestion
    weights = torch.from_numpy(env.core.weights).to(torch.float64)
    nxt = td["next", "agents"]
    expected = (
        nxt["info", "events"].to(torch.float64) @ weights + nxt["info", "congestion"].double()
    )
    torch.testing.assert_close(nxt["reward"].squeeze(-1).double(), expected, rtol=0, atol=1e-5)
    # episodes end by truncation only, at max_cycles, for every agent at once
    done = td["next", "done"].squeeze(-1)
    assert bool(done[:, T - 1].all()) and bool(done[:, 2 * T - 1].all())
    assert int(done.sum()) == 2 * B
    assert not bool(td["next", "terminated"].any())
    assert torch.equal(td["next", "truncated"], td["next", "done"])
    assert torch.equal(td["next", "agents", "done"].any(-2), td["next", "done"])


def test_episode_metrics_at_episode_end():
    env = make_env()
    td = env.rollout(T, break_when_any_done=False)
    rewards = td["next", "agents", "reward"].squeeze(-1)  # (B, T, N)
    cum_mean = rewards.double().sum(1).mean(-1)
    final = td["next", "episode"][:, T - 1]
    torch.testing.assert_close(
        final["cumulative_reward_mean"].double(), cum_mean, rtol=0, atol=1e-4
    )
    collisions = td["next", "agents", "info", "events"][..., 3].sum((1, 2))  # collision_agent
    assert torch.equal(final["collisions_agent"], collisions.float())
    metrics = episode_metrics_at_done(td)
    assert set(metrics) == set(EPISODE_METRICS)
    assert metrics["collisions_obstacle"] == pytest.approx(
        float(final["collisions_obstacle"].mean())
    )
    assert episode_metrics_at_done(td[:, : T - 1]) == {}  # no episode ended yet


def test_same_seed_same_rollout_bit_for_bit():
    rollouts = []
    for _ in range(2):
        env = make_env(disturbance="sway")
        torch.manual_seed(123)
        rollouts.append(env.rollout(40, break_when_any_done=False))
    assert_td_identical(rollouts[0], rollouts[1])
    # set_seed on an unseeded env gives the same rollout as the constructor seed
    env = make_env(disturbance="sway", seed=None)
    env.set_seed(7)
    torch.manual_seed(123)
    assert_td_identical(rollouts[0], env.rollout(40, break_when_any_done=False))
    # another seed gives another episode
    env = make_env(disturbance="sway", seed=8)
    torch.manual_seed(123)
    other = env.rollout(40, break_when_any_done=False)
    assert not torch.equal(other["state"], rollouts[0]["state"])


def test_partial_reset_only_resets_the_marked_decks():
    env = make_env()
    td = env.reset()
    for _ in range(5):
        td = env.rand_step(td)
        td = td["next"]
    before = td.clone()
    key_before = env.core.episode_key.copy()
    which = torch.tensor([True, False, True, False])
    # as in TorchRL's auto-reset, the input carries the current data plus the "_reset" mask;
    # TorchRL takes the entries of the decks that are not reset from it
    out = env.reset(before.clone().set("_reset", which.unsqueeze(-1)))
    assert env.core.t.tolist() == [0, 5, 0, 5]
    for b in (1, 3):  # untouched decks keep their observations and their stream
        assert torch.equal(
            out["agents", "observation", "view"][b], before["agents", "observation", "view"][b]
        )
        assert torch.equal(out["state"][b], before["state"][b])
        assert env.core.episode_key[b] == key_before[b]
    # the reset decks started their next episode of the seed instead of being reseeded
    assert env.core.episode_count.tolist() == [2, 1, 2, 1]
    assert env.core.episode_key[0] != key_before[0]
    assert not bool(out["done"].any())
    for b in (0, 2):  # the reset decks start a new episode: the env output is the core's state
        assert torch.equal(out["state"][b], torch.from_numpy(env.core.state()[b]))
        assert float(out["episode", "collisions_agent"][b]) == 0.0
    # a nested ("agents", "_reset") works too
    nested = TensorDict(
        {
            "agents": TensorDict(
                {"_reset": torch.tensor([False, True, False, False]).view(B, 1, 1).expand(B, N, 1)},
                batch_size=(B, N),
            )
        },
        batch_size=(B,),
    )
    env.reset(nested)
    assert env.core.t.tolist() == [0, 0, 0, 5]


def test_partial_resets_are_reproducible():
    outs = []
    for _ in range(2):
        env = make_env()
        td = env.reset()
        torch.manual_seed(0)
        for k in range(12):
            td = env.rand_step(td)["next"]
            if k % 4 == 3:
                td = env.reset(
                    td.set("_reset", torch.tensor([[k % 8 == 3], [True], [False], [False]]))
                )
        outs.append(td)
    assert_td_identical(outs[0], outs[1])


def test_render_draws_a_deck():
    env = make_env()
    env.reset()
    frame = env.render(deck=B - 1)
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0
    with pytest.raises(ValueError, match="deck"):
        env.render(deck=B)
    with pytest.raises(ValueError, match="rgb_array"):
        env.render(mode="human")


def test_bad_kwargs_raise_clear_errors():
    with pytest.raises(DeckConfigError, match="num_agnets.*did you mean 'num_agents'"):
        DeckSwarmTorchEnv(num_envs=2, num_agnets=3)
    with pytest.raises(DeckConfigError, match="num_envs"):
        DeckSwarmTorchEnv(num_envs=0)
    with pytest.raises(DeckConfigError, match="disturbance"):
        DeckSwarmTorchEnv(num_envs=2, disturbance="storm")
    with pytest.raises(TypeError, match="flat_observation"):
        DeckSwarmTorchEnv(num_envs=2, flat_observation="yes")
    with pytest.raises(TypeError, match="structured_observation"):
        DeckSwarmTorchEnv(num_envs=2, structured_observation=None)
    with pytest.raises(ValueError, match="without an observation"):
        DeckSwarmTorchEnv(num_envs=2, structured_observation=False)
    with pytest.raises(TypeError, match="seed"):
        DeckSwarmTorchEnv(num_envs=2, seed=1.5)


def test_bad_actions_raise_clear_errors():
    env = make_env()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(env.full_action_spec.zero().update(env.full_observation_spec.zero()))
    td = env.reset()
    with pytest.raises(ValueError, match="out of range"):
        env.step(td.clone().set(("agents", "action"), torch.full((B, N), 8)))
    with pytest.raises(ValueError, match="out of range"):
        env.step(td.clone().set(("agents", "action"), torch.full((B, N), -1)))
    with pytest.raises(ValueError, match="integer action indices"):
        env.step(td.clone().set(("agents", "action"), torch.zeros(B, N)))
    with pytest.raises(KeyError, match="action"):
        env.step(td.clone())
    # the env is still usable after a rejected action
    good = env.step(td.clone().set(("agents", "action"), torch.zeros(B, N, dtype=torch.int64)))
    assert good["next", "agents", "reward"].shape == (B, N, 1)
