"""Native TorchRL view of the batched deck core: one :class:`~torchrl.envs.EnvBase` for B decks.

:class:`DeckSwarmTorchEnv` wraps :class:`~embodied_envs.deck.core.DeckCore` directly: one env
step is one call into the compiled core for all B decks, then a handful of array copies into
tensors. There is no Python loop over decks or agents.

Keys (``batch_size = (B,)``, N agents, view ``(K, C, h, w)`` with ``K = frame_stack``,
``C = 9`` channels, ``h = w = 2 * view_radius + 1``)::

    ("agents", "observation", "view")     float32 (B, N, K, C, h, w)   local ego-centric view
    ("agents", "observation", "proprio")  float32 (B, N, 16)           load, last move, IMU, ...
    ("agents", "observation_flat")        float32 (B, N, K*C*h*w + 16) only with flat_observation
    ("agents", "action_mask")             bool    (B, N, 8)            valid actions now
    ("agents", "info", "events")          int32   (B, N, 8)            this step's reward events
    ("agents", "info", "congestion")      float32 (B, N)               this step's congestion term
    ("agents", "action")                  int64   (B, N)               Categorical(8), masked
    ("agents", "reward")                  float32 (B, N, 1)
    ("agents", "done" | "terminated" | "truncated")  bool (B, N, 1)
    "done" | "terminated" | "truncated"   bool    (B, 1)
    "state"                               float32 (B, state_dim)       global state (critic)
    ("episode", <metric>)                 float32 (B,)                 running episode metrics

Episodes end only by truncation at ``max_cycles`` (``terminated`` is always False). The
``("episode", ...)`` entries are the running metrics of the current episode; read them where
``("next", "done")`` is True to get the metrics of finished episodes (see
:func:`episode_metrics_at_done`). ``success_rate`` is NaN while an episode has issued no request.

Seeding: ``seed`` (or :meth:`set_seed`) reseeds every deck's stream (deck ``b`` gets stream
``(seed, b)``); later resets, full or partial, continue the streams, so the same seed and the same
actions give the same rollout bit for bit. Without any seed the first reset draws fresh entropy.

Example::

    from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv
    env = DeckSwarmTorchEnv(num_envs=32, num_agents=4, seed=0, disturbance="sway")
    td = env.rollout(200)          # random masked actions
    td["next", "agents", "reward"].shape   # (32, 200, 4, 1)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from embodied_envs.deck.core import NUM_ACTIONS, DeckCore
from embodied_envs.deck.observations import NUM_PROPRIO
from embodied_envs.deck.rewards import NUM_EVENTS
from embodied_envs.typechecks import is_int

GROUP = "agents"

#: Episode metrics exposed under the root ``"episode"`` key (float32, one value per deck).
EPISODE_METRICS = (
    "success_rate",
    "requests_issued",
    "requests_delivered",
    "requests_timed_out",
    "collisions_agent",
    "collisions_obstacle",
    "cumulative_reward_mean",
)


class DeckSwarmTorchEnv(EnvBase):
    """B carrier decks with N robots each, as one batched TorchRL environment.

    Args:
        num_envs: number of decks B (the env's ``batch_size`` is ``(B,)``).
        num_agents: robots per deck N.
        seed: seed of every deck's random stream; ``None`` draws fresh entropy at the first reset.
        device: device of the returned tensors (the simulation runs on the CPU).
        flat_observation: also emit ``("agents", "observation_flat")``, the view flattened and
            concatenated with the proprioceptive vector, for MLP models (BenchMARL's ``Mlp``).
        structured_observation: emit ``("agents", "observation", "view" | "proprio")``; turn it
            off with ``flat_observation=True`` when only the flat vector is needed (this halves
            what a replay buffer stores; the BenchMARL task does so).
        **deck_kwargs: deck settings, see :class:`~embodied_envs.deck.config.DeckConfig`
            (``layout``, ``max_cycles``, ``disturbance``, ``congestion``, reward values, ...).

    Raises:
        DeckConfigError: for an unknown deck kwarg or a bad value (it names the kwarg).
        TypeError: for a non-bool ``flat_observation`` / ``structured_observation``.
        ValueError: when both observation kinds are switched off.
    """

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 1,
        num_agents: int = 4,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        flat_observation: bool = False,
        structured_observation: bool = True,
        **deck_kwargs: Any,
    ) -> None:
        for name, value in (
            ("flat_observation", flat_observation),
            ("structured_observation", structured_observation),
        ):
            if not isinstance(value, bool):
                raise TypeError(f"{name} must be True or False, got {value!r}")
        if not (flat_observation or structured_observation):
            raise ValueError(
                "flat_observation=False and structured_observation=False leave the agents "
                "without an observation; enable at least one"
            )
        if seed is not None and not is_int(seed, allow_numpy=True):
            raise TypeError(f"seed must be an integer or None, got {seed!r}")
        self.core = DeckCore(num_envs, num_agents=num_agents, **deck_kwargs)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.flat_observation = flat_observation
        self.structured_observation = structured_observation
        self.num_envs = num_envs
        self.n_agents = self.core.num_agents
        self._started = False
        self._make_specs()
        if seed is not None:
            self.set_seed(int(seed))

    # ------------------------------------------------------------------ specs
    @property
    def group_map(self) -> dict[str, list[str]]:
        """The single agent group: ``{"agents": ["agent_0", ..., "agent_{N-1}"]}``."""
        return {GROUP: [f"agent_{i}" for i in range(self.n_agents)]}

    @property
    def flat_observation_dim(self) -> int:
        """Length of ``("agents", "observation_flat")``: ``K*C*h*w + 16``."""
        return int(np.prod(self.core.view.shape[2:])) + NUM_PROPRIO

    def _make_specs(self) -> None:
        b, n = self.num_envs, self.n_agents
        dev = self.device
        view_shape = self.core.view.shape  # (B, N, K, C, h, w)
        obs = Composite(
            view=Unbounded(shape=view_shape, dtype=torch.float32, device=dev),
            proprio=Unbounded(shape=(b, n, NUM_PROPRIO), dtype=torch.float32, device=dev),
            shape=(b, n),
            device=dev,
        )
        info = Composite(
            events=Unbounded(shape=(b, n, NUM_EVENTS), dtype=torch.int32, device=dev),
            congestion=Unbounded(shape=(b, n), dtype=torch.float32, device=dev),
            shape=(b, n),
            device=dev,
        )
        group = Composite(
            action_mask=Categorical(2, shape=(b, n, NUM_ACTIONS), dtype=torch.bool, device=dev),
            info=info,
            shape=(b, n),
            device=dev,
        )
        if self.structured_observation:
            group["observation"] = obs
        if self.flat_observation:
            group["observation_flat"] = Unbounded(
                shape=(b, n, self.flat_observation_dim), dtype=torch.float32, device=dev
            )
        episode = Composite(
            {
                name: Unbounded(shape=(b,), dtype=torch.float32, device=dev)
                for name in EPISODE_METRICS
            },
            shape=(b,),
            device=dev,
        )
        self.observation_spec = Composite(
            {
                GROUP: group,
                "state": Unbounded(shape=(b, self.core.state_dim), dtype=torch.float32, device=dev),
                "episode": episode,
            },
            shape=(b,),
            device=dev,
        )
        self.action_spec = Composite(
            {
                GROUP: Composite(
                    action=Categorical(NUM_ACTIONS, shape=(b, n), dtype=torch.int64, device=dev),
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            {
                GROUP: Composite(
                    reward=Unbounded(shape=(b, n, 1), dtype=torch.float32, device=dev),
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )

        def flag(shape: tuple[int, ...]) -> Categorical:
            return Categorical(2, shape=shape, dtype=torch.bool, device=dev)

        self.done_spec = Composite(
            {
                "done": flag((b, 1)),
                "terminated": flag((b, 1)),
                "truncated": flag((b, 1)),
                GROUP: Composite(
                    done=flag((b, n, 1)),
                    terminated=flag((b, n, 1)),
                    truncated=flag((b, n, 1)),
                    shape=(b, n),
                    device=dev,
                ),
            },
            shape=(b,),
            device=dev,
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """Reseed every deck's stream; the next reset starts from it (no reset happens here)."""
        self.core.seed(seed)

    # ------------------------------------------------------------------ reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """Start new episodes on every deck, or only where ``"_reset"`` is True (partial reset).

        Partial resets continue each deck's random stream (no reseeding). The returned tensordict
        describes every deck: the reset ones from their new episode, the others as they are.
        """
        which = None
        if tensordict is not None and self._started:
            which = self._reset_mask(tensordict)
        if which is None:
            self.core.reset()
        else:
            if not which.any():
                return self._output(with_step=False)
            self.core.reset(which=which)
        self._started = True
        return self._output(with_step=False)

    def _reset_mask(self, tensordict: TensorDictBase) -> np.ndarray | None:
        """The ``(B,)`` bool mask of decks to reset from ``"_reset"`` entries, or None for all."""
        root = tensordict.get("_reset", None)
        nested = tensordict.get((GROUP, "_reset"), None)
        if root is None and nested is None:
            return None
        mask = torch.zeros(self.num_envs, dtype=torch.bool)
        if root is not None:
            mask |= root.reshape(self.num_envs, -1).any(-1).cpu()
        if nested is not None:
            mask |= nested.reshape(self.num_envs, -1).any(-1).cpu()
        return mask.numpy()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Advance every deck by one step with ``("agents", "action")`` of shape ``(B, N)``.

        Raises:
            KeyError: when the action is missing.
            ValueError: for a wrong shape or an action outside ``[0, 8)`` (from the core).
        """
        if not self._started:
            raise RuntimeError("DeckSwarmTorchEnv.step() called before reset()")
        action = tensordict.get((GROUP, "action"), None)
        if action is None:
            raise KeyError(f"the input tensordict has no ({GROUP!r}, 'action') entry")
        if action.is_floating_point() or action.dtype == torch.bool:
            raise ValueError(
                f"actions must be integer action indices in [0, {NUM_ACTIONS}) of shape "
                f"({self.num_envs}, {self.n_agents}), got dtype {action.dtype}"
            )
        self.core.step(action.detach().cpu().numpy())
        return self._output(with_step=True)

    def _output(self, with_step: bool) -> TensorDictBase:
        """Tensors of the core's current buffers (copied: the core rewrites them in place)."""
        core, b, n, dev = self.core, self.num_envs, self.n_agents, self.device
        mask = torch.from_numpy(core.action_mask.copy())
        trunc = torch.from_numpy(core.truncated.copy()).reshape(b, 1)
        false = torch.zeros((b, 1), dtype=torch.bool)
        trunc_a = trunc.unsqueeze(1).expand(b, n, 1).clone()
        group = {
            "action_mask": mask,
            "info": TensorDict(
                {
                    "events": torch.from_numpy(core.events.copy()),
                    "congestion": torch.from_numpy(core.congestion.astype(np.float32)),
                },
                batch_size=(b, n),
            ),
            "done": trunc_a,
            "terminated": torch.zeros((b, n, 1), dtype=torch.bool),
            "truncated": trunc_a.clone(),
        }
        if self.structured_observation:
            view = torch.from_numpy(core.view.copy())
            proprio = torch.from_numpy(core.proprio.copy())
            group["observation"] = TensorDict({"view": view, "proprio": proprio}, batch_size=(b, n))
            if self.flat_observation:
                group["observation_flat"] = torch.cat((view.reshape(b, n, -1), proprio), dim=-1)
        else:  # flat only: one concatenation straight from the core's buffers (a new array)
            flat = np.concatenate((core.view.reshape(b, n, -1), core.proprio), axis=-1)
            group["observation_flat"] = torch.from_numpy(flat)
        if with_step:
            group["reward"] = torch.from_numpy(core.rewards.astype(np.float32)).unsqueeze(-1)
        out = TensorDict(
            {
                GROUP: TensorDict(group, batch_size=(b, n)),
                "state": torch.from_numpy(core.state()),
                "episode": TensorDict(self._episode_tensors(), batch_size=(b,)),
                "done": trunc,
                "terminated": false,
                "truncated": trunc.clone(),
            },
            batch_size=(b,),
        )
        # the action spec's mask follows the env, so rand_action() samples valid actions
        self.full_action_spec[GROUP, "action"].update_mask(mask)
        return out.to(dev) if dev is not None and dev != torch.device("cpu") else out

    def _episode_tensors(self) -> dict[str, torch.Tensor]:
        m = self.core.episode_metrics()
        return {
            name: torch.from_numpy(np.asarray(m[name], dtype=np.float32))
            for name in EPISODE_METRICS
        }

    # ------------------------------------------------------------------ extras
    def render(self, mode: str = "rgb_array", deck: int = 0) -> np.ndarray:
        """An ``(H', W', 3)`` uint8 frame of deck ``deck`` (see :mod:`embodied_envs.deck.render`).

        Raises:
            ValueError: for a mode other than ``"rgb_array"`` or a deck outside ``[0, B)``.
        """
        if mode != "rgb_array":
            raise ValueError(f"render mode {mode!r} is not supported; allowed: 'rgb_array'")
        if not is_int(deck) or not 0 <= deck < self.num_envs:
            raise ValueError(f"deck must be an integer in [0, {self.num_envs}), got {deck!r}")
        from embodied_envs.deck.render import render_deck

        return render_deck(self.core, deck)

    def episode_metrics(self) -> dict[str, np.ndarray]:
        """The core's running per-deck metrics of the current episodes (see ``DeckCore``)."""
        return self.core.episode_metrics()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, num_agents={self.n_agents}, "
            f"layout={self.core.layout.name!r}, max_cycles={self.core.cfg.max_cycles}, "
            f"flat_observation={self.flat_observation}, "
            f"structured_observation={self.structured_observation}, device={self.device})"
        )


def episode_metrics_at_done(rollout: TensorDictBase) -> dict[str, float]:
    """Mean of each ``("next", "episode", metric)`` over the steps where an episode ended.

    Args:
        rollout: a rollout / collector batch of :class:`DeckSwarmTorchEnv` (any batch shape).

    Returns:
        ``{metric: mean over finished episodes}`` (NaN-aware); empty when no episode ended.
    """
    nxt = rollout.get("next")
    if "episode" not in nxt.keys():
        return {}
    done = nxt.get("done").reshape(-1)
    if not bool(done.any()):
        return {}
    out = {}
    for name, value in nxt.get("episode").items():
        v = value.reshape(-1)[done].to(torch.float64)
        out[name] = float(torch.nanmean(v)) if bool((~torch.isnan(v)).any()) else float("nan")
    return out
