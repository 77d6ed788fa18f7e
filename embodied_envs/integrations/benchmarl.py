"""BenchMARL task for the carrier-deck swarm, over the batched :class:`DeckSwarmTorchEnv`.

BenchMARL's own algorithms and models run on it unmodified. The task hands BenchMARL:

* one agent group ``"agents"`` with N agents;
* the observation ``("agents", "observation_flat")``: the ego-centric view flattened and
  concatenated with the proprioceptive vector, shape ``(N, K*C*h*w + 16)``, so BenchMARL's ``Mlp``
  reads it directly;
* the discrete action ``("agents", "action")`` (``Categorical(8)``) with its action mask
  ``("agents", "action_mask")``, which MAPPO/IPPO (masked categorical policy) and QMIX/VDN/IQL
  (masked Q-values and ε-greedy) use;
* the global ``"state"`` for centralised critics (MAPPO) and mixers (QMIX);
* ``("agents", "info")`` with the per-agent reward events and congestion term, which BenchMARL
  logs as ``collection/agents/info/...``; the episode metrics (success rate, collisions,
  deliveries, timeouts, mean cumulative reward) are logged at episode ends as
  ``collection/deck/<metric>`` by :meth:`DeckSwarmClass.log_info`.

Usage::

    from benchmarl.algorithms import MappoConfig  # or QmixConfig, IppoConfig, ...
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    from embodied_envs.integrations.benchmarl import DeckSwarmTask

    task = DeckSwarmTask.CARRIER.get_from_yaml()        # the deck defaults
    # or: DeckSwarmTask.CARRIER.get_task(config={"num_agents": 8, "disturbance": "sway"})
    # or: DeckSwarmTask.CARRIER.get_from_yaml("my_deck.yaml")  # any deck kwargs, checked
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=ExperimentConfig.get_from_yaml(),
    )
    experiment.run()

A task config holds deck kwargs (:class:`~embodied_envs.deck.config.DeckConfig`); every key is
checked when the task is built, an unknown key or a bad value raises
:class:`~embodied_envs.deck.config.DeckConfigError` naming it.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import torch
from benchmarl.environments.common import Task, TaskClass
from benchmarl.utils import DEVICE_TYPING, _read_yaml_config
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs import EnvBase

from embodied_envs.deck.config import DeckConfig, DeckConfigError
from embodied_envs.deck.core import NUM_ACTIONS
from embodied_envs.deck.torchrl_env import GROUP, DeckSwarmTorchEnv, episode_metrics_at_done

#: Keys of a task config that are not deck kwargs (the env builds them itself).
_RESERVED = ("num_envs", "seed", "device", "flat_observation", "structured_observation")


#: What each task of :class:`DeckSwarmTask` sets over the deck defaults of
#: :class:`~embodied_envs.deck.config.DeckConfig` (the one home of every deck default).
TASK_OVERRIDES: dict[str, dict[str, Any]] = {
    "CARRIER": {},
    "CARRIER_LARGE": {"layout": "carrier_large", "num_agents": 64, "max_cycles": 400},
    "SMALL": {"layout": "small"},
    "LARGE": {"layout": "large", "num_agents": 64, "max_cycles": 400},
}


def check_task_config(config: dict[str, Any]) -> dict[str, Any]:
    """Validate a task config (deck kwargs) and return a copy of it.

    Raises:
        DeckConfigError: for a key that is not a deck kwarg, a reserved key, or a bad value.
    """
    if not isinstance(config, dict):
        raise DeckConfigError(f"a deck task config must be a dict of deck kwargs, got {config!r}")
    reserved = [k for k in config if k in _RESERVED]
    if reserved:
        raise DeckConfigError(
            f"task config key(s) {reserved} are set by BenchMARL / the task itself and are not "
            f"allowed in a deck task config; allowed: {', '.join(sorted(DeckConfig.allowed_kwargs()))}"
        )
    DeckConfig.from_kwargs(**copy.deepcopy(config))  # raises naming the bad key
    return copy.deepcopy(config)


def _base_env(env: EnvBase) -> DeckSwarmTorchEnv:
    """The :class:`DeckSwarmTorchEnv` under any number of ``TransformedEnv`` layers."""
    while not isinstance(env, DeckSwarmTorchEnv) and hasattr(env, "base_env"):
        env = env.base_env
    if not isinstance(env, DeckSwarmTorchEnv):
        raise TypeError(f"expected a DeckSwarmTorchEnv (possibly transformed), got {type(env)!r}")
    return env


class DeckSwarmClass(TaskClass):
    """BenchMARL :class:`~benchmarl.environments.common.TaskClass` of the deck swarm."""

    def __init__(self, name: str, config: dict[str, Any] | None) -> None:
        super().__init__(name=name, config=check_task_config(config or {}))

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: DEVICE_TYPING,
    ) -> Callable[[], EnvBase]:
        """A factory of one batched :class:`DeckSwarmTorchEnv` with ``num_envs`` decks."""
        if continuous_actions:
            raise ValueError("the deck swarm has discrete actions only (continuous_actions=True)")
        config = copy.deepcopy(self.config)

        def make() -> EnvBase:
            return DeckSwarmTorchEnv(
                num_envs=num_envs,
                seed=seed,
                device=device,
                flat_observation=True,
                structured_observation=False,  # the MLP reads the flat one; don't store both
                **config,
            )

        return make

    def supports_continuous_actions(self) -> bool:
        """No: the robots have 8 discrete actions."""
        return False

    def supports_discrete_actions(self) -> bool:
        """Yes: wait, 4 moves, load, unload, signal."""
        return True

    def has_render(self, env: EnvBase) -> bool:
        """No evaluation videos: with BenchMARL's default ``render=True`` and its CSV logger,
        torchrl writes them through ``torchvision.io.write_video``, which torchvision 0.29 no
        longer has, so the run would crash. ``env.render()`` still draws a deck."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """The episode length ``max_cycles``."""
        return int(_base_env(env).core.cfg.max_cycles)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """One group ``"agents"`` with ``agent_0 .. agent_{N-1}``."""
        return _base_env(env).group_map

    def _group_spec(self, env: EnvBase, *keys: str) -> Composite:
        base = _base_env(env)
        spec = base.full_observation_spec_unbatched[GROUP]
        n = base.n_agents
        return Composite({GROUP: Composite({k: spec[k].clone() for k in keys}, shape=(n,))})

    def observation_spec(self, env: EnvBase) -> Composite:
        """``("agents", "observation_flat")``: shape ``(N, K*C*h*w + 16)``, for ``Mlp`` models."""
        return self._group_spec(env, "observation_flat")

    def action_mask_spec(self, env: EnvBase) -> Composite:
        """``("agents", "action_mask")``: bool ``(N, 8)``."""
        return self._group_spec(env, "action_mask")

    def info_spec(self, env: EnvBase) -> Composite:
        """``("agents", "info")``: per-agent reward events ``(N, 8)`` and congestion ``(N,)``."""
        return self._group_spec(env, "info")

    def state_spec(self, env: EnvBase) -> Composite:
        """``"state"``: the flat global state ``(state_dim,)``."""
        return Composite({"state": _base_env(env).full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        """``("agents", "action")``: ``Categorical(8)`` of shape ``(N,)`` (no mask attached)."""
        base = _base_env(env)
        n = base.n_agents
        action = Categorical(NUM_ACTIONS, shape=(n,), dtype=torch.int64, device=base.device)
        return Composite({GROUP: Composite({"action": action}, shape=(n,))})

    @staticmethod
    def env_name() -> str:
        """The environment's name in BenchMARL's logs and experiment names."""
        return "deck_swarm"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """Episode metrics of the episodes that ended in ``batch`` (``collection/deck/...``)."""
        return {f"collection/deck/{k}": v for k, v in episode_metrics_at_done(batch).items()}


class DeckSwarmTask(Task):
    """The deck-swarm tasks: ``CARRIER`` (the calibrated paper-scale deck, the env's default,
    4 agents), ``CARRIER_LARGE`` (64 agents), and the open decks ``SMALL`` and ``LARGE``.

    ``DeckSwarmTask.CARRIER.get_from_yaml()`` gives the task with its defaults (the deck defaults
    with :data:`TASK_OVERRIDES`); ``get_from_yaml(path)`` reads a YAML file of deck kwargs over
    them; ``get_task(config={...})`` takes the dict directly.
    """

    CARRIER = None
    CARRIER_LARGE = None
    SMALL = None
    LARGE = None

    @staticmethod
    def associated_class() -> type[DeckSwarmClass]:
        """The :class:`DeckSwarmClass` that builds the envs."""
        return DeckSwarmClass

    def default_config(self) -> dict[str, Any]:
        """This task's default config as a dict of every deck kwarg."""
        return DeckConfig.from_kwargs(**TASK_OVERRIDES[self.name]).to_kwargs()

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        """The task with ``config`` (deck kwargs) over this task's defaults."""
        merged = self.default_config()
        merged.update(config or {})
        return self.associated_class()(name=self.name, config=merged)

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with its defaults, or with the deck kwargs of the YAML file at ``path``.

        A YAML file may set any deck kwarg; keys it leaves out keep this task's defaults.
        """
        config = self.default_config()
        if path is not None:
            config.update(_read_yaml_config(str(path)))
        return self.get_task(config=config)
