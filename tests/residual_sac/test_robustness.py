"""Robustness conditions: the perturbations reach the simulator, relative to the run's kwargs."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import pytest

from embodied_algos.residual_sac.robustness import (
    CONDITIONS,
    condition_env_kwargs,
    evaluate_robustness,
)

ENV_ID = "embodied_envs/RJ45InsertionState-v0"


def test_conditions_are_relative_to_the_run_kwargs():
    assert condition_env_kwargs("nominal", {"action_scale": (0.005, 0.03)}) == {"action_scale": (0.005, 0.03)}
    doubled = condition_env_kwargs("pose_noise_x2", {"pose_noise": (0.001, 0.02), "action_scale": (0.005, 0.03)})
    assert doubled == {"pose_noise": (0.002, 0.04), "action_scale": (0.005, 0.03)}
    assert condition_env_kwargs("friction_x0.5")["friction_range"] == (0.5, 0.5)
    assert condition_env_kwargs("friction_x1.5", {"friction_range": (0.8, 1.2)})["friction_range"] == (1.5, 1.5)
    with pytest.raises(ValueError, match="unknown robustness condition 'friction'.*allowed"):
        condition_env_kwargs("friction")


def test_perturbations_reach_the_simulator():
    defaults = gym.make(ENV_ID).unwrapped.sim
    for name in ("pose_noise_x2", "friction_x1.5"):
        env = gym.make(ENV_ID, **condition_env_kwargs(name))
        env.reset(seed=3)
        sim = env.unwrapped.sim
        if name == "pose_noise_x2":
            assert tuple(sim.pose_noise) == pytest.approx(tuple(2 * x for x in defaults.pose_noise))
        else:
            assert sim.friction_scale == pytest.approx(1.5)
        env.close()
    defaults.close()


def test_evaluate_robustness_writes_one_json_per_condition(tmp_path):
    results = evaluate_robustness("planner", ENV_ID, {}, ["nominal", "friction_x0.5"], n_episodes=1,
                                  algo="planner", out_dir=tmp_path, progress=False)
    assert set(results) == {"nominal", "friction_x0.5"}
    saved = json.loads((tmp_path / "planner__friction_x0.5.json").read_text())
    assert saved["condition"] == "friction_x0.5"
    assert saved["env_kwargs"]["friction_range"] == [0.5, 0.5]
    assert saved["n_episodes"] == 1
    with pytest.raises(ValueError, match="unknown robustness condition"):
        evaluate_robustness("planner", ENV_ID, {}, ["nominal", "nope"], n_episodes=1, progress=False)
    assert set(CONDITIONS) >= set(results)
