"""ResidualSAC: the executed blend, what the buffer stores, save/load of every beta mode, DrQ gradients."""

from __future__ import annotations

import os
import re

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch as th  # noqa: E402

import embodied_envs  # noqa: E402,F401
from embodied_algos.residual_sac.blending import BetaSchedule, blend  # noqa: E402
from embodied_algos.residual_sac.policies import ENCODER_PREFIX  # noqa: E402
from embodied_algos.residual_sac.residual_sac import ResidualSAC  # noqa: E402

STATE_ID = "embodied_envs/RJ45InsertionState-v0"
SMALL = dict(policy_kwargs=dict(net_arch=[32, 32]), batch_size=16, buffer_size=500, learning_starts=20,
             seed=0, device="cpu")


class ExecutedActions(gym.Wrapper):
    """Records the observation each action was chosen for and the action the env received."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.log: list[tuple[dict, np.ndarray]] = []
        self._obs = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        self.log.append((self._obs, np.array(action, dtype=np.float64)))
        obs, r, term, trunc, info = self.env.step(action)
        self._obs = obs
        return obs, r, term, trunc, info


@pytest.fixture(scope="module")
def state_env():
    env = gym.make(STATE_ID, horizon=40)
    yield env
    env.close()


def _obs(state_env, phase: int, seed: int = 0) -> dict:
    obs, _ = state_env.reset(seed=seed)
    return {**obs, "contact_phase": phase}


@pytest.mark.parametrize("beta", ["phase", 0.3, {"mode": "phase", "free": 0.1, "contact": 0.9}])
def test_predict_is_the_blend(state_env, beta):
    model = ResidualSAC("DrQPolicy", state_env, beta=beta, **SMALL)
    sched = model.beta_schedule
    for phase in (0, 1):
        obs = _obs(state_env, phase)
        a_u, _ = model.predict(obs, deterministic=True)
        a_t = model.predict_rl(obs, deterministic=True)
        b = float(sched(phase))
        np.testing.assert_allclose(a_u, (1 - b) * obs["plan_action"] + b * a_t, rtol=1e-6, atol=1e-7)
        if b == 0.0:
            np.testing.assert_allclose(a_u, obs["plan_action"], atol=1e-7)
    # batched observations blend row by row
    obs = {k: np.stack([_obs(state_env, p)[k] for p in (0, 1)]) for k in _obs(state_env, 0)}
    a_u, _ = model.predict(obs, deterministic=True)
    a_t = model.predict_rl(obs, deterministic=True)
    np.testing.assert_allclose(a_u, blend(obs, a_t, sched), rtol=1e-6)


def test_beta_schedule_values_and_errors():
    s = BetaSchedule()
    assert s(0) == 0.0 and np.isclose(s(1), 0.7)  # the paper's defaults
    np.testing.assert_allclose(s(np.array([0, 1, 1])), [0.0, 0.7, 0.7])
    assert BetaSchedule.from_spec(0.25)(np.array([0, 1])).tolist() == [0.25, 0.25]
    with pytest.raises(ValueError, match="allowed"):
        BetaSchedule.from_spec("sometimes")
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        BetaSchedule.from_spec(1.5)
    with pytest.raises(ValueError, match="unknown beta key"):
        BetaSchedule.from_spec({"mode": "phase", "contactt": 0.5})


@pytest.mark.parametrize(("beta", "free", "contact", "message"), [
    (0.7, None, 0.9, "beta_contact=0.9 only applies to beta 'phase' (beta in contact) or 'constant' (beta everywhere); "
                     "with a numeric beta (0.7) it would be ignored: drop beta_contact"),
    (0.7, 0.1, None, "beta_free=0.1 only applies to beta 'phase'"),
    (0.3, 0.1, 0.9, "beta_free=0.1 and beta_contact=0.9 only apply to beta 'phase'"),
    ("constant", 0.1, 0.5, "beta_free=0.1 only applies to beta 'phase' (beta in free space); beta 'constant' uses "
                           "beta_contact everywhere: drop beta_free"),
    ({"mode": "phase", "contact": 0.6}, None, 0.9, "beta_contact=0.9 beside a beta dict would be ignored"),
])  # fmt: skip
def test_a_beta_setting_the_schedule_would_ignore_is_an_error(beta, free, contact, message):
    # a numeric beta is constant everywhere: a beta_contact beside it used to be range-checked and dropped
    with pytest.raises(ValueError, match=re.escape(message)):
        BetaSchedule.from_args(beta, free, contact)


def test_the_beta_settings_a_schedule_reads():
    assert BetaSchedule.from_args(None, 0.1, 0.8) == BetaSchedule(mode="phase", free=0.1, contact=0.8)
    assert BetaSchedule.from_args("constant", None, 0.5)(np.array([0, 1])).tolist() == [0.5, 0.5]
    assert BetaSchedule.from_args(0.4).value == 0.4


def test_buffer_stores_rl_action_and_env_gets_the_blend():
    env = ExecutedActions(gym.make(STATE_ID, horizon=40))
    model = ResidualSAC("DrQPolicy", env, **{**SMALL, "learning_starts": 30})
    model.learn(60)
    rb = model.replay_buffer
    n = rb.size()
    assert n == 60 == len(env.log)
    stored = rb.actions[:n, 0]
    phases = rb.observations["contact_phase"][:n, 0].reshape(-1)
    for k, (obs, executed) in enumerate(env.log):
        np.testing.assert_allclose(rb.observations["plan_action"][k, 0], obs["plan_action"])
        np.testing.assert_allclose(executed, blend(obs, stored[k], model.beta_schedule), rtol=1e-5, atol=1e-6)
    free = phases == 0
    assert free.any()
    # in free space the env received a_p exactly, while the buffer kept the (random / sampled) a_t
    plans = rb.observations["plan_action"][:n, 0]
    assert np.abs(stored[free] - plans[free]).max() > 0.1
    env.close()


@pytest.mark.parametrize("beta", ["phase", "constant", 0.45, {"mode": "phase", "free": 0.2, "contact": 0.6}])
def test_save_load_round_trip(tmp_path, state_env, beta):
    beta_contact = 0.55 if isinstance(beta, str) else None  # a number or a dict gives the whole schedule
    model = ResidualSAC("DrQPolicy", state_env, beta=beta, beta_contact=beta_contact, **SMALL)
    model.learn(30)
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = ResidualSAC.load(path, device="cpu")
    assert loaded.beta_schedule == model.beta_schedule
    for phase in (0, 1):
        obs = _obs(state_env, phase, seed=3)
        np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0],
                                      loaded.predict(obs, deterministic=True)[0])
    if beta == "constant":
        assert loaded.beta_schedule.mode == "constant" and loaded.beta_schedule.value == 0.55


def test_drq_critic_trains_the_encoder_actor_does_not(state_env):
    model = ResidualSAC("DrQPolicy", state_env, **SMALL)
    policy = model.policy
    encoder = policy.actor.features_extractor
    assert policy.critic.features_extractor is encoder  # one encoder, shared
    enc_params = {id(p) for p in encoder.parameters()}
    assert not enc_params & {id(p) for g in policy.actor.optimizer.param_groups for p in g["params"]}
    assert enc_params <= {id(p) for g in policy.critic.optimizer.param_groups for p in g["params"]}
    obs = {k: np.stack([_obs(state_env, p, seed=s)[k] for p, s in ((0, 1), (1, 2), (1, 3))])
           for k in state_env.observation_space.spaces}
    obs_t, _ = policy.obs_to_tensor(obs)
    snapshot = [p.detach().clone() for p in encoder.parameters()]

    # actor loss (SB3's: alpha log pi - min Q(s, pi(s))) -> actor step: the encoder must not move
    actions, log_prob = policy.actor.action_log_prob(obs_t)
    q = th.cat(policy.critic(obs_t, actions), dim=1).min(dim=1, keepdim=True).values
    actor_loss = (0.1 * log_prob.reshape(-1, 1) - q).mean()
    policy.actor.optimizer.zero_grad()
    actor_loss.backward()
    policy.actor.optimizer.step()
    assert all(th.equal(a, b) for a, b in zip(snapshot, encoder.parameters()))
    assert not policy.actor.extract_features(obs_t, encoder).requires_grad
    head_grads = [p.grad for n, p in policy.actor.named_parameters() if not n.startswith(ENCODER_PREFIX)]
    assert any(g is not None and g.abs().sum() > 0 for g in head_grads)

    # critic loss -> critic step: the encoder moves
    policy.critic.optimizer.zero_grad()
    target = th.ones(3, 1)
    critic_loss = sum(((qk - target) ** 2).mean() for qk in policy.critic(obs_t, actions.detach()))
    critic_loss.backward()
    trainable = [p for p in encoder.parameters() if p.requires_grad]
    assert trainable and any(p.grad is not None and p.grad.abs().sum() > 0 for p in trainable)
    policy.critic.optimizer.step()
    assert any(not th.equal(a, b) for a, b in zip(snapshot, encoder.parameters()))


def test_clear_errors_for_envs_without_a_plan():
    with pytest.raises(ValueError, match="Dict observation"):
        ResidualSAC("MlpPolicy", gym.make("Pendulum-v1"), device="cpu")


def _trained_parameters(seed: int) -> dict[str, th.Tensor]:
    env = gym.make(STATE_ID, horizon=40)
    model = ResidualSAC("DrQPolicy", env, **{**SMALL, "seed": seed})
    model.learn(60)  # 20 random steps, then 40 updates
    env.close()
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def test_same_seed_trains_the_same_weights():
    """Training is reproducible: same seed, same code -> bit-identical networks; another seed differs."""
    first, again, other = _trained_parameters(0), _trained_parameters(0), _trained_parameters(1)
    assert first.keys() == again.keys()
    for name in first:
        assert th.equal(first[name], again[name]), f"{name} differs between two runs with seed 0"
    assert any(not th.equal(first[k], other[k]) for k in first if first[k].is_floating_point())
