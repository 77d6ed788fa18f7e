"""The carrier-deck ammunition-transport swarm (EDPF-BDR's environment).

* :class:`DeckCore` — the batched simulator (B decks, numba-compiled step);
* :class:`DeckSwarmParallelEnv` — PettingZoo ``ParallelEnv`` of one deck
  (``embodied_envs/DeckSwarm-v0``);
* :class:`DeckSwarmTorchEnv` — native TorchRL ``EnvBase`` over B decks;
* :class:`HeuristicPolicy` — a greedy scripted baseline;
* :class:`PlannerPolicy` — the centralised expert reference planner (collision-free);
* :func:`load_layout` / :func:`parse_map` — built-in layouts and the text map format.

The rules are written down in ``docs/deck_swarm.md``.
"""

from embodied_envs.deck.config import DeckConfig, DeckConfigError
from embodied_envs.deck.core import ACTION_NAMES, STAT_NAMES, DeckCore
from embodied_envs.deck.heuristic import HeuristicPolicy
from embodied_envs.deck.layout import BUILTIN_LAYOUTS, Layout, MapError, load_layout, parse_map
from embodied_envs.deck.observations import PROPRIO_FIELDS, VIEW_CHANNELS
from embodied_envs.deck.parallel_env import DeckSwarmParallelEnv
from embodied_envs.deck.planner import PlannerPolicy
from embodied_envs.deck.rewards import EVENT_NAMES
from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv

__all__ = [
    "ACTION_NAMES",
    "BUILTIN_LAYOUTS",
    "EVENT_NAMES",
    "PROPRIO_FIELDS",
    "STAT_NAMES",
    "VIEW_CHANNELS",
    "DeckConfig",
    "DeckConfigError",
    "DeckCore",
    "DeckSwarmParallelEnv",
    "DeckSwarmTorchEnv",
    "HeuristicPolicy",
    "Layout",
    "MapError",
    "PlannerPolicy",
    "load_layout",
    "parse_map",
]
