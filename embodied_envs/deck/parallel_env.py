"""PettingZoo ``ParallelEnv`` view of one deck: ``embodied_envs/DeckSwarm-v0``.

>>> import pettingzoo, embodied_envs
>>> env = pettingzoo.make("parallel", "embodied_envs/DeckSwarm-v0", num_agents=8, disturbance="sway")
>>> obs, infos = env.reset(seed=0)
>>> obs["robot_0"]["observation"]["view"].shape, obs["robot_0"]["action_mask"].shape
((1, 9, 7, 7), (8,))

Each agent's observation is ``{"observation": {"view", "proprio"}, "action_mask"}``; ``state()``
is the flat global state for a centralised critic. Per-step ``infos[agent]`` holds that agent's
``events`` (counts in :data:`~embodied_envs.deck.rewards.EVENT_NAMES` order) and ``congestion``;
at the end of the episode every agent's info also holds ``"episode"``, the deck's metrics.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from embodied_envs.deck.core import NUM_ACTIONS, DeckCore
from embodied_envs.deck.observations import NUM_CHANNELS, NUM_PROPRIO
from embodied_envs.deck.render import render_deck

RENDER_MODES = ("rgb_array",)


class DeckSwarmParallelEnv(ParallelEnv):
    """N robots on one carrier deck (see ``docs/deck_swarm.md`` for the rules).

    Args:
        render_mode: ``None`` or ``"rgb_array"``.
        **kwargs: deck settings, e.g. ``num_agents``, ``layout``, ``disturbance``,
            ``congestion``, ``max_cycles``, reward values (``r_step``...). An unknown kwarg is a
            :class:`~embodied_envs.deck.config.DeckConfigError` listing the allowed ones.
    """

    metadata = {
        "name": "embodied_envs/DeckSwarm-v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 5,
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode={render_mode!r} is not supported; use None or 'rgb_array'")
        self.render_mode = render_mode
        self.core = DeckCore(num_envs=1, **kwargs)
        self.cfg = self.core.cfg
        n = self.cfg.num_agents
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        side = 2 * self.cfg.view_radius + 1
        view_high = float(max(1, n - 1))
        self._obs_space = spaces.Dict(
            {
                "observation": spaces.Dict(
                    {
                        "view": spaces.Box(
                            0.0, view_high, (self.cfg.frame_stack, NUM_CHANNELS, side, side), np.float32
                        ),
                        "proprio": spaces.Box(-1.0, 1.0, (NUM_PROPRIO,), np.float32),
                    }
                ),
                "action_mask": spaces.Box(0, 1, (NUM_ACTIONS,), np.int8),
            }
        )
        self._act_space = spaces.Discrete(NUM_ACTIONS)
        self.state_space = spaces.Box(0.0, 1.0, (self.core.state_dim,), np.float32)
        self.state_space.low[:] = -1.0  # the IMU entries are signed

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        """The same Dict space for every agent."""
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(8)``: wait, up, down, left, right, load, unload, signal."""
        return self._act_space

    # ------------------------------------------------------------------ API
    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, dict], dict[str, dict]]:
        """Start an episode; ``seed`` makes it reproducible bit for bit."""
        self.core.reset(seed=seed)
        self.agents = list(self.possible_agents)
        infos = {a: {} for a in self.agents}
        return self._observations(), infos

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply one action per live agent; every agent must be given one."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self._index]
        if missing or extra:
            raise ValueError(
                f"actions must name every live agent exactly: missing {missing}, unknown {extra}; "
                f"agents are {self.agents}"
            )
        try:
            acts = self.core.check_actions(np.array([actions[a] for a in self.possible_agents]))
        except (ValueError, TypeError) as err:
            bad = [a for a in self.possible_agents if not _is_valid_action(actions[a])]
            raise ValueError(f"bad action for {bad or 'some agent'}: {err}") from None
        self.core.step(acts)
        core = self.core
        obs = self._observations()
        rew = dict(zip(self.possible_agents, core.rewards[0].tolist()))
        done = bool(core.truncated[0])
        terminations = dict.fromkeys(self.possible_agents, False)
        truncations = dict.fromkeys(self.possible_agents, done)
        events = core.events[0].copy()
        cong = core.congestion[0].tolist()
        infos = {a: {"events": events[i], "congestion": cong[i]} for i, a in enumerate(self.agents)}
        if done:
            metrics = {k: _scalar(v) for k, v in core.episode_metrics().items()}
            for a in self.agents:
                infos[a]["episode"] = metrics
            self.agents = []
        return obs, rew, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The flat global state (whole deck, all agents, the request table, IMU, time)."""
        return self.core.state()[0]

    def render(self) -> np.ndarray | None:
        """An ``(H, W, 3)`` uint8 frame in ``"rgb_array"`` mode, else ``None``."""
        if self.render_mode == "rgb_array":
            return render_deck(self.core, 0)
        return None

    def close(self) -> None:
        """Nothing to release."""

    # ------------------------------------------------------------------ helpers
    def _observations(self) -> dict[str, dict]:
        core = self.core
        view = core.view[0].copy()
        proprio = core.proprio[0].copy()
        mask = core.action_mask[0].astype(np.int8)
        return {
            a: {"observation": {"view": view[i], "proprio": proprio[i]}, "action_mask": mask[i]}
            for i, a in enumerate(self.possible_agents)
        }


def _is_valid_action(value: Any) -> bool:
    """True for one integer in [0, 8)."""
    arr = np.asarray(value)
    return arr.size == 1 and np.issubdtype(arr.dtype, np.integer) and 0 <= int(arr) < NUM_ACTIONS


def _scalar(value: np.ndarray) -> Any:
    """Deck-0 entry of a per-deck metric as a plain Python value (lists for per-agent ones)."""
    v = value[0]
    return v.tolist() if isinstance(v, np.ndarray) else v.item()
