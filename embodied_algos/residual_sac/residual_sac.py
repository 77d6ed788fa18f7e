"""``ResidualSAC``: SAC that executes ``a_u = (1 - beta) a_p + beta a_t``.

What goes where:

* **executed** (sent to the env, returned by :meth:`ResidualSAC.predict`): the blend ``a_u``, so
  ``rl_zoo3 enjoy``, SB3's ``evaluate_policy`` and ``EvalCallback`` run the real controller;
* **stored** in the replay buffer and used in every loss: the SAC action ``a_t``.

Why ``a_t``: SAC's critic ``Q(s, a)`` and its entropy-regularised actor loss are about the
distribution the actor samples from (a tanh-squashed Gaussian over ``a_t``); the planner's ``a_p``
and ``beta`` are functions of the observation, so from the agent's point of view the blend is part
of the environment's (deterministic) dynamics and ``(s, a_t, r, s')`` is an ordinary, consistent
transition. Storing ``a_u`` would put actions in the buffer that the actor never produced (their
log-probabilities under ``pi(.|s)`` are meaningless, e.g. in free space where ``beta = 0`` every
``a_u`` equals ``a_p``) and ``Q(s, a_u)`` would then be trained on a different action than the one
the actor loss differentiates through.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy

from embodied_algos.residual_sac.blending import (
    PHASE_KEY,
    PLAN_KEY,
    BetaSchedule,
    blend,
    residual_for,
)
from embodied_algos.residual_sac.extractors import POSE_DIMS, VISION_FEATURES_KEY
from embodied_algos.residual_sac.policies import DrQSACPolicy

#: where the first ``learning_starts`` transitions come from
WARMUPS = ("random", "expert")


class ResidualSAC(SAC):
    """Soft Actor-Critic around a model-based plan (the residual-SAC insertion paper).

    Args:
        policy: ``"DrQPolicy"`` (:class:`DrQSACPolicy`, the multimodal encoder trained by the
            critic), or any SB3 SAC policy alias / class.
        env: a Gymnasium env or VecEnv id/instance with a Dict observation holding
            ``plan_action`` (Box, same shape as the action) and ``contact_phase`` (Discrete(2)).
        beta: the blend weight: a number in [0, 1] (constant), ``"phase"`` (``beta_free`` in
            free space, ``beta_contact`` in contact), ``"constant"`` (``beta_contact``
            everywhere) or a dict ``{mode, value, free, contact}``.
        beta_free: beta in free space for the phase schedule (paper: 0).
        beta_contact: beta in contact for the phase schedule, and the constant's value for
            ``beta="constant"`` (paper: ~0.7).

        ``None`` for any of the three is :class:`BetaSchedule`'s default (the paper's: phase,
        0 in free space, 0.7 in contact), which is where the defaults live. A ``beta_free`` /
        ``beta_contact`` that ``beta`` would not read (beside a number or a dict; ``beta_free``
        beside ``"constant"``) raises ``ValueError``.
        warmup: what acts for the first ``learning_starts`` steps: ``"random"`` (SB3's uniform
            actions, the paper's) or ``"expert"``: the residual that makes the blend the env's
            privileged expert (``env.expert_action()``, e.g. the insertion envs' exact-pose
            planner), so that the replay buffer starts with successful, in-limit episodes. Not the
            paper's method: a learning-from-demonstration variant, labelled as such in results.
        bc_steps: gradient steps of behaviour cloning of the actor's mean action on the warm-up
            transitions (mean squared error to the stored SAC actions), run once, before the first
            SAC update. 0 (the default): none. Needs ``warmup="expert"``.
        **kwargs: every :class:`stable_baselines3.SAC` argument.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {**SAC.policy_aliases, "DrQPolicy": DrQSACPolicy}

    def __init__(self, policy: str | type[BasePolicy], env: Any, beta: float | str | dict | None = None,
                 beta_free: float | None = None, beta_contact: float | None = None,
                 warmup: str = "random", bc_steps: int = 0,
                 _init_setup_model: bool = True, **kwargs: Any) -> None:
        self.beta_schedule = BetaSchedule.from_args(beta, beta_free, beta_contact)
        if warmup not in WARMUPS:
            raise ValueError(f"warmup={warmup!r} is not valid; allowed: {list(WARMUPS)}")
        if isinstance(bc_steps, bool) or not isinstance(bc_steps, (int, np.integer)) or bc_steps < 0:
            raise ValueError(f"bc_steps={bc_steps!r} must be a non-negative integer")
        if bc_steps and warmup != "expert":
            raise ValueError(f"bc_steps={bc_steps} clones the expert's warm-up actions and needs warmup='expert' "
                             f"(got warmup={warmup!r})")
        self.warmup, self.bc_steps, self.bc_done = warmup, int(bc_steps), False
        super().__init__(policy, env, _init_setup_model=_init_setup_model, **kwargs)
        if _init_setup_model:
            check_residual_spaces(self.observation_space, self.action_space)
            self._check_vision_pose_units()

    def _check_vision_pose_units(self) -> None:
        # pose_units over vision_features scales their first 6 values as a pose: only the "pose"
        # encoder design puts its pose estimate there (an autoencoder's are latent values)
        extractor = getattr(self.actor, "features_extractor", None)
        if self.env is None or getattr(extractor, "pose_key", None) != VISION_FEATURES_KEY:
            return
        designs = {getattr(enc, "design", None) for enc in self.env.get_attr("vision_encoder")}
        if designs != {"pose"}:
            raise ValueError(f"pose_units scales the first {POSE_DIMS} vision features as a pose estimate, which only "
                             f"the 'pose' encoder design provides; the env's encoder is {sorted(map(str, designs))}: "
                             f"drop pose_units or use weights of the 'pose' design")

    # ------------------------------------------------------------------ acting
    def blend(self, observation: dict[str, np.ndarray], rl_action: np.ndarray) -> np.ndarray:
        """The executed action ``a_u`` for ``observation`` given the SAC action ``a_t``."""
        return blend(observation, rl_action, self.beta_schedule)

    def predict(self, observation: dict[str, np.ndarray], state: tuple[np.ndarray, ...] | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = False,
                ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The executed action ``a_u`` (planner blended with the SAC action) for ``observation``."""
        rl_action, state = self.policy.predict(observation, state, episode_start, deterministic)
        return self.blend(observation, rl_action), state

    def predict_rl(self, observation: dict[str, np.ndarray], deterministic: bool = False) -> np.ndarray:
        """The SAC action ``a_t`` alone (what the replay buffer and the critic see)."""
        return self.policy.predict(observation, deterministic=deterministic)[0]

    def _sample_action(self, learning_starts: int, action_noise: ActionNoise | None = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        # SB3's version calls self.predict, which here returns the blend; the buffer must get a_t
        plan_obs = self._last_original_obs if self._vec_normalize_env is not None else self._last_obs
        if self.num_timesteps < learning_starts and self.warmup == "expert":
            expert = np.asarray(self.env.env_method("expert_action"), dtype=np.float32)
            rl_action = residual_for(plan_obs, expert, self.beta_schedule)
            return self.blend(plan_obs, rl_action), self.policy.scale_action(rl_action)
        if self.num_timesteps < learning_starts and not (self.use_sde and self.use_sde_at_warmup):
            rl_action = np.array([self.action_space.sample() for _ in range(n_envs)])
        else:
            rl_action = self.predict_rl(self._last_obs, deterministic=False)
        buffer_action = self.policy.scale_action(rl_action)
        if action_noise is not None:
            buffer_action = np.clip(buffer_action + action_noise(), -1, 1)
        rl_action = self.policy.unscale_action(buffer_action)
        return self.blend(plan_obs, rl_action), buffer_action

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's update, after the one-off behaviour cloning of ``bc_steps`` (when set)."""
        if self.bc_steps and not self.bc_done:
            self.behaviour_clone(self.bc_steps, batch_size)
        super().train(gradient_steps, batch_size)

    def behaviour_clone(self, steps: int, batch_size: int) -> float:
        """Fit the actor's mean action to the replay buffer's actions by ``steps`` Adam steps of
        mean squared error (the actor's own optimizer); returns the last loss. Marks it done."""
        self.policy.set_training_mode(True)
        loss = th.zeros(())
        for _ in range(steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            loss = F.mse_loss(self.actor(data.observations, deterministic=True), data.actions)
            self.actor.optimizer.zero_grad()
            loss.backward()
            self.actor.optimizer.step()
        self.bc_done = True
        self.logger.record("train/bc_loss", float(loss.detach()))
        return float(loss.detach())

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        out = super()._setup_learn(*args, **kwargs)
        norm = self._vec_normalize_env
        if norm is not None and norm.norm_obs:
            keys = norm.norm_obs_keys or list(self.observation_space.spaces)
            bad = sorted(set(keys) & {PLAN_KEY, PHASE_KEY})
            if bad:
                raise ValueError(f"VecNormalize must not normalise {bad}: the blend reads them raw; "
                                 f"pass norm_obs_keys without them")
        return out


def check_residual_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Clear errors when the env cannot drive a residual policy."""
    if not isinstance(action_space, spaces.Box):
        raise ValueError(f"ResidualSAC needs a Box action space, got {action_space}")
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(f"ResidualSAC needs a Dict observation space with {PLAN_KEY!r} and {PHASE_KEY!r}, "
                         f"got {type(observation_space).__name__}")
    missing = [k for k in (PLAN_KEY, PHASE_KEY) if k not in observation_space.spaces]
    if missing:
        raise ValueError(f"ResidualSAC: the observation has no {missing}; it has {sorted(observation_space.spaces)}")
    plan = observation_space.spaces[PLAN_KEY]
    if not isinstance(plan, spaces.Box) or plan.shape != action_space.shape:
        raise ValueError(f"{PLAN_KEY!r} must be a Box of the action's shape {action_space.shape}, got {plan}")
    if not np.allclose(action_space.low, -1) or not np.allclose(action_space.high, 1):
        raise ValueError("ResidualSAC blends in the env's action units and needs actions in [-1, 1]")
    phase = observation_space.spaces[PHASE_KEY]
    if not isinstance(phase, spaces.Discrete) or phase.n != 2:
        raise ValueError(f"{PHASE_KEY!r} must be Discrete(2) (0 free space, 1 contact), got {phase}")
