"""Connector insertion environments (RJ45 into a jack, SFP module into a cage).

Importing this package registers the robosuite environments ``RJ45Insertion`` and
``SFPInsertion`` (robosuite registers subclasses of its env base on class definition), so
``robosuite.make("RJ45Insertion", robots="Panda")`` works. The Gymnasium ids
``embodied_envs/RJ45Insertion-v0`` / ``embodied_envs/SFPInsertion-v0`` are registered by
``import embodied_envs`` (see :mod:`embodied_envs.registration`) with entry point
:class:`embodied_envs.insertion.gym_env.InsertionGymEnv`.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from embodied_envs.insertion.env import InsertionEnv, RJ45Insertion, SFPInsertion  # noqa: E402
from embodied_envs.insertion.geometry import TASKS, get_geometry  # noqa: E402

__all__ = ["InsertionEnv", "RJ45Insertion", "SFPInsertion", "TASKS", "get_geometry"]
