"""Shared fixtures for the insertion tests (headless MuJoCo rendering through EGL)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402
from insertion_helpers import ENV_IDS  # noqa: E402

import embodied_envs  # noqa: E402,F401  (registers the ids)


@pytest.fixture(scope="module")
def rj45_state():
    env = gym.make(ENV_IDS["rj45"], obs_mode="state")
    yield env
    env.close()
