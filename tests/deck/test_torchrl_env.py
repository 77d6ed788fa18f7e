"""The native TorchRL view of the deck: specs, rollouts, determinism, partial resets, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs

from embodied_envs.deck import HeuristicPolicy
from embodied_envs.deck.config import DeckConfigError
from embodied_envs.deck.core import NUM_ACTIONS
from embodied_envs.deck.torchrl_env import (
    _LCM_COUNTS,
    EPISODE_METRICS,
    GROUP,
    DeckSwarmTorchEnv,
    _nth_allowed_table,
    _nth_allowed_torch,
    episode_metrics_at_done,
    sample_masked_uniform,
)

B, N, T = 4, 3, 50  # decks, agents, max_cycles: full episodes, and rollouts cross their ends
#: Requests short enough that a 50-step episode issues and resolves several of them.
REQUESTS = {"request_window": (5, 15), "request_lead": (0, 3)}


def make_env(**kwargs) -> DeckSwarmTorchEnv:
    """A small batched env; kwargs override the defaults."""
    base = {"num_envs": B, "num_agents": N, "seed": 7, "max_cycles": T, **REQUESTS}
    base.update(kwargs)
    return DeckSwarmTorchEnv(**base)


def heuristic_policy(env: DeckSwarmTorchEnv):
    """A TorchRL policy (td -> td) of the greedy scripted robots, which do deliver."""
    scripted = HeuristicPolicy(env.core, seed=0)

    def policy(td: TensorDict) -> TensorDict:
        return td.set((GROUP, "action"), torch.from_numpy(scripted()))

    return policy


def ended_episodes(td: TensorDict) -> TensorDict:
    """``("next", "episode")`` at the steps where an episode ended, flattened: ``(episodes,)``."""
    return td["next", "episode"][td["next", "done"].squeeze(-1)]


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
    td = env.rollout(2 * T, break_when_any_done=False)  # two full episodes per deck
    assert td.batch_size == (B, 2 * T)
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
    # a full episode issues requests and resolves every one by its last step; random robots
    # rarely deliver, so theirs time out, and the success rate is finite
    ep = ended_episodes(td)
    assert ep.batch_size == (B,)
    assert bool((ep["requests_issued"] > 0).all())
    assert bool((ep["requests_timed_out"] > 0).all())
    torch.testing.assert_close(
        ep["requests_delivered"] + ep["requests_timed_out"], ep["requests_issued"]
    )
    assert bool(torch.isfinite(ep["success_rate"]).all())
    assert bool(((ep["success_rate"] >= 0) & (ep["success_rate"] <= 1)).all())
    assert np.isfinite(metrics["success_rate"])


def test_full_episodes_deliver_and_time_out_under_a_scripted_policy():
    env = make_env()
    td = env.rollout(2 * T, heuristic_policy(env), break_when_any_done=False)
    ep = ended_episodes(td)
    assert ep.batch_size == (2 * B,)  # two full episodes per deck, across an automatic reset
    issued, delivered = ep["requests_issued"], ep["requests_delivered"]
    timed_out = ep["requests_timed_out"]
    assert bool((issued > 0).all())
    assert float(delivered.sum()) > 0 and float(timed_out.sum()) > 0
    torch.testing.assert_close(delivered + timed_out, issued)
    torch.testing.assert_close(ep["success_rate"], delivered / issued)
    metrics = episode_metrics_at_done(td)
    assert 0 < metrics["success_rate"] < 1
    assert metrics["requests_delivered"] > 0 and metrics["requests_timed_out"] > 0


def test_fast_random_rollout_is_torchrl_rollout_bit_for_bit():
    """``rollout(T, break_when_any_done=False)`` without a policy takes the env's own loop; it
    returns what TorchRL's ``EnvBase.rollout`` returns: keys, dtypes, shapes, names, values."""
    for kwargs in ({}, {"flat_observation": True, "structured_observation": False}):
        outs, cores = [], []
        for rollout in (DeckSwarmTorchEnv.rollout, EnvBase.rollout):
            env = make_env(disturbance="obstacles", **kwargs)
            torch.manual_seed(5)
            outs.append(rollout(env, 2 * T + 7, break_when_any_done=False))
            cores.append(env.core)
        fast, ref = outs
        assert type(fast) is type(ref) and fast.batch_size == ref.batch_size == (B, 2 * T + 7)
        assert fast.device == ref.device
        for key in ref.keys(True):
            if isinstance(ref.get(key), TensorDict):
                assert fast.get(key).batch_size == ref.get(key).batch_size, key
                assert fast.get(key).names == ref.get(key).names, key
        assert fast.names == ref.names
        assert_td_identical(fast, ref)
        assert int(ref["next", "done"].sum()) == 2 * B  # it crossed two episode ends
        assert bool(
            fast["agents", "observation" if not kwargs else "observation_flat"].is_contiguous()
        )
        np.testing.assert_array_equal(cores[0].t, cores[1].t)  # and left the env where it was


def test_fast_rollouts_recycle_memory_only_once_nothing_uses_it():
    def ptr(td: TensorDict) -> int:
        return td["next", "agents", "observation", "view"].untyped_storage().data_ptr()

    env = make_env()
    first = env.rollout(6, break_when_any_done=False)
    kept = first.clone()
    second = env.rollout(6, break_when_any_done=False)  # `first` is alive: other memory
    assert ptr(second) != ptr(first)
    assert_td_identical(first, kept)
    p2 = ptr(second)
    del second
    third = env.rollout(6, break_when_any_done=False)  # second's block is free again
    assert ptr(third) == p2
    # a view, or a numpy array, of an output keeps its memory from being reused
    for hold in (
        lambda td: td["next", "state"][:, 2],
        lambda td: td["agents", "observation", "view"].numpy(),
    ):
        p3, held = ptr(third), hold(third)
        copy = held.copy() if isinstance(held, np.ndarray) else held.clone()
        del third
        fourth = env.rollout(6, break_when_any_done=False)  # both blocks are busy
        assert ptr(fourth) not in (p3, ptr(first))
        if isinstance(held, np.ndarray):
            np.testing.assert_array_equal(held, copy)
        else:
            assert torch.equal(held, copy)
        del held
        third = env.rollout(6, break_when_any_done=False)
        assert ptr(third) == p3  # free once the view died
        del fourth
    assert_td_identical(first, kept)
    # a rollout of another length gets memory of its own shape; every leaf has its own storage
    del first, third
    long = env.rollout(9, break_when_any_done=False)
    assert long.batch_size == (B, 9)
    for key, x in long.items(True, True):
        assert x.is_contiguous(), key
        assert x.untyped_storage().nbytes() == x.numel() * x.element_size(), key
    env.release_rollout_memory()
    assert long["next", "agents", "reward"].shape == (B, 9, N, 1)  # outputs outlive the release
    # rollout_buffers=0 turns recycling off: the env keeps no block
    env = make_env(rollout_buffers=0)
    for _ in range(2):
        assert env.rollout(6, break_when_any_done=False).batch_size == (B, 6)
    assert env._rollout_memory._sets == []
    with pytest.raises(ValueError, match="rollout_buffers"):
        make_env(rollout_buffers=-1)
    env.close()


def test_rollout_with_other_arguments_is_torchrl_rollout():
    env = make_env()
    td = env.rollout(T + 10)  # TorchRL's default break_when_any_done=True: stops at the end
    assert td.batch_size == (B, T) and bool(td["next", "done"][:, -1].all())
    td = env.rollout(5, auto_reset=False, tensordict=env.reset(), break_when_any_done=False)
    assert td.batch_size == (B, 5)
    calls = []
    td = env.rollout(4, callback=lambda e, t: calls.append(1), break_when_any_done=False)
    assert td.batch_size == (B, 4) and len(calls) == 3
    with pytest.raises(TypeError):
        env.rollout(3, break_when_any_done=False, not_an_argument=1)


def test_rand_action_is_uniform_over_the_allowed_actions():
    env = make_env()
    td = env.reset()
    for _ in range(3):
        td = env.rand_step(td)["next"]
    mask = td["agents", "action_mask"]
    assert not bool(mask.all())
    torch.manual_seed(0)
    draws = 3000
    actions = torch.stack([env.rand_action(td.clone())["agents", "action"] for _ in range(draws)])
    assert actions.dtype == torch.int64 and actions.shape == (draws, B, N)
    counts = torch.nn.functional.one_hot(actions, NUM_ACTIONS).sum(0)  # (B, N, 8)
    assert bool((counts[~mask] == 0).all())  # never a masked action
    k = mask.sum(-1, keepdim=True)
    expected = draws / k
    sigma = torch.sqrt(expected * (1 - 1 / k))
    z = ((counts - expected) / sigma)[mask]
    assert float(z.abs().max()) < 5, z  # uniform over the allowed ones
    # the same torch seed draws the same actions; no td gives a new one
    torch.manual_seed(1)
    a = env.rand_action(td.clone())["agents", "action"]
    torch.manual_seed(1)
    b = env.rand_action()["agents", "action"]
    assert torch.equal(a, b)


def test_masked_sampling_is_exactly_uniform_for_every_mask():
    """Each of the 840 draws r maps to the (r mod k)-th allowed action: every allowed action of
    every one of the 255 non-empty masks gets exactly 840 / k of them, on both code paths."""
    codes = torch.arange(1, 256)
    mask = ((codes.unsqueeze(-1) >> torch.arange(NUM_ACTIONS)) & 1).bool()  # (255, 8)
    rows = mask.repeat_interleave(_LCM_COUNTS, 0)
    r = torch.arange(_LCM_COUNTS).repeat(len(codes))
    table, generic = _nth_allowed_table(rows, r), _nth_allowed_torch(rows, r)
    assert torch.equal(table, generic)
    counts = torch.nn.functional.one_hot(table, NUM_ACTIONS).reshape(255, _LCM_COUNTS, -1).sum(1)
    k = mask.sum(-1, keepdim=True)
    assert torch.equal(counts, torch.where(mask, _LCM_COUNTS // k, 0))
    with pytest.raises(ValueError, match="allows no action"):
        sample_masked_uniform(torch.zeros(2, NUM_ACTIONS, dtype=torch.bool))
    with pytest.raises(ValueError, match="allows no action"):
        _nth_allowed_torch(torch.zeros(2, NUM_ACTIONS, dtype=torch.bool), torch.zeros(2).long())
    with pytest.raises(ValueError, match="bool"):
        sample_masked_uniform(torch.ones(2, NUM_ACTIONS))


def test_same_seed_same_rollout_bit_for_bit():
    rollouts = []
    for _ in range(2):
        env = make_env(disturbance="sway")
        torch.manual_seed(123)
        rollouts.append(env.rollout(T + 10, break_when_any_done=False))  # across a reset
    assert_td_identical(rollouts[0], rollouts[1])
    # set_seed on an unseeded env gives the same rollout as the constructor seed
    env = make_env(disturbance="sway", seed=None)
    env.set_seed(7)
    torch.manual_seed(123)
    assert_td_identical(rollouts[0], env.rollout(T + 10, break_when_any_done=False))
    # another seed gives another episode
    env = make_env(disturbance="sway", seed=8)
    torch.manual_seed(123)
    other = env.rollout(T + 10, break_when_any_done=False)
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
