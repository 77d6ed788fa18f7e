"""Bad kwargs and bad actions give clear errors naming the argument."""

import gymnasium as gym
import numpy as np
import pytest
import robosuite
from insertion_helpers import ENV_IDS

from embodied_envs.insertion.gym_env import InsertionGymEnv


@pytest.mark.parametrize("kwargs, match", [
    (dict(task="usb"), "task=.*allowed values"),
    (dict(obs_mode="rgb"), "obs_mode=.*allowed values.*pixels.*state"),
    (dict(render_mode="human"), "render_mode=.*allowed values"),
    (dict(success_detector="yolo"), "success_detector=.*allowed values"),
    (dict(frame_stack=0), "frame_stack"),
    (dict(stifness=3), "unknown keyword argument.*stifness.*allowed"),
    (dict(grasp="magnet"), "grasp=.*allowed values.*rigid.*fingers"),
    (dict(kp=-1.0), "kp"),
    (dict(kp=(1.0, 2.0)), "kp"),
    (dict(friction_range=(1.2, 0.8)), "friction_range"),
    (dict(physics_dt=0.003), "whole multiple of physics_dt"),
    (dict(pose_noise=(-0.001, 0.0)), "pose_noise"),
    (dict(reward_config={"lambda9": 1.0}), "reward_config.*lambda9.*allowed keys"),
    (dict(horizon=0), "horizon"),
])
def test_bad_kwargs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        InsertionGymEnv(**{"obs_mode": "state", **kwargs})


def test_bad_robot_in_robosuite_make():
    with pytest.raises(ValueError, match="robots=.*allowed values.*Panda"):
        robosuite.make("RJ45Insertion", robots="Sawyer")


def test_bad_actions(rj45_state):
    env = rj45_state
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(6, np.nan, np.float32))


def test_gym_make_passes_kwargs_through():
    env = gym.make(ENV_IDS["sfp"], obs_mode="state", kp=200.0, horizon=7)
    try:
        assert np.allclose(env.unwrapped.sim.kp, 200.0)
        assert env.unwrapped.sim.horizon == 7
    finally:
        env.close()
