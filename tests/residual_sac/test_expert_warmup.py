"""The expert warm-up of ResidualSAC: the inverse blend, the env's privileged expert, behaviour cloning."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402

import embodied_envs  # noqa: E402,F401
from embodied_algos.residual_sac.blending import BetaSchedule, blend, residual_for  # noqa: E402
from embodied_algos.residual_sac.residual_sac import ResidualSAC  # noqa: E402

STATE_ID = "embodied_envs/RJ45InsertionState-v0"
SMALL = dict(policy_kwargs=dict(net_arch=[32, 32]), batch_size=16, buffer_size=500, seed=0, device="cpu")
unit = arrays(np.float64, 6, elements=st.floats(-1, 1))


@settings(max_examples=200, deadline=None)
@given(a_u=unit, a_p=unit, beta=st.floats(0.05, 1.0), phase=st.integers(0, 1))
def test_residual_for_inverts_the_blend_where_the_box_allows(a_u, a_p, beta, phase):
    schedule = BetaSchedule(contact=beta)
    obs = {"plan_action": a_p, "contact_phase": phase}
    a_t = residual_for(obs, a_u, schedule)
    assert np.all(np.abs(a_t) <= 1.0)
    if phase == 0:  # beta 0 in free space: the SAC action has no effect and is stored as 0
        assert np.all(a_t == 0.0)
        return
    wanted = (a_u - (1 - beta) * a_p) / beta
    inside = np.abs(wanted) <= 1.0
    np.testing.assert_allclose(blend(obs, a_t, schedule)[inside], a_u[inside], atol=1e-9)
    # clipped components come as close as the box allows: the residual sits on the box's edge
    assert np.all(np.abs(a_t[~inside]) == 1.0)
    assert np.all(np.sign(a_t[~inside]) == np.sign(wanted[~inside]))


def test_expert_action_is_fixed_within_a_step_and_solves_the_episode():
    env = gym.make(STATE_ID)
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.expert_action()
    obs, _ = env.reset(seed=0)
    done, info = False, {}
    while not done:
        a = env.unwrapped.expert_action()
        np.testing.assert_array_equal(a, env.unwrapped.expert_action())  # a second call: same step
        obs, _, term, trunc, info = env.step(a)
        done = term or trunc
    assert info["is_success"] and not info["reflex"]
    env.close()


def test_expert_warmup_fills_the_buffer_with_the_experts_residual():
    env = gym.make(STATE_ID, horizon=70)  # the expert reaches contact after ~45 steps
    model = ResidualSAC("DrQPolicy", env, beta_contact=0.3, warmup="expert", learning_starts=70, **SMALL)
    twin = gym.make(STATE_ID, horizon=70)  # the same seeded episode, driven by the expert directly
    model.learn(70)
    rb = model.replay_buffer
    obs, _ = twin.reset(seed=int(model.env.envs[0].unwrapped.np_random_seed))
    for k in range(rb.size()):
        a_u = twin.unwrapped.expert_action()
        np.testing.assert_allclose(rb.actions[k, 0], residual_for(obs, a_u.astype(np.float32), model.beta_schedule),
                                   atol=1e-6)
        obs, _, term, trunc, _ = twin.step(blend(obs, rb.actions[k, 0], model.beta_schedule))
        if term or trunc:
            break
    assert np.abs(rb.actions[: rb.size(), 0]).max() > 0.1  # in contact the residual acts
    env.close()
    twin.close()


def test_behaviour_cloning_fits_the_actor_to_the_warmup_actions():
    env = gym.make(STATE_ID, horizon=40)
    model = ResidualSAC("DrQPolicy", env, beta_contact=0.3, warmup="expert", bc_steps=300, learning_starts=80,
                        **{**SMALL, "learning_rate": 3e-3})
    model.learn(80)
    rb = model.replay_buffer
    data = rb.sample(64)

    def mse() -> float:
        import torch as th

        with th.no_grad():
            return float(((model.actor(data.observations, deterministic=True) - data.actions) ** 2).mean())

    before = mse()
    assert not model.bc_done
    model.train(gradient_steps=1, batch_size=16)  # the first update clones first
    assert model.bc_done
    assert mse() < 0.5 * before
    env.close()


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"warmup": "demo"}, "warmup='demo' is not valid; allowed: \\['random', 'expert'\\]"),
    ({"bc_steps": 10}, "needs warmup='expert'"),
    ({"bc_steps": -1, "warmup": "expert"}, "bc_steps=-1 must be a non-negative integer"),
])
def test_bad_warmup_settings_are_one_clear_error(kwargs, message):
    env = gym.make(STATE_ID, horizon=40)
    with pytest.raises(ValueError, match=message):
        ResidualSAC("DrQPolicy", env, **kwargs, **SMALL)
    env.close()
