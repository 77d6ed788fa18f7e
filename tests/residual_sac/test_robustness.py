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
    condition_summary,
    evaluate_robustness,
    summary_table,
)

ENV_ID = "embodied_envs/RJ45InsertionState-v0"


def test_conditions_are_relative_to_the_run_kwargs():
    assert condition_env_kwargs("nominal", {"action_scale": (0.005, 0.03)}) == {"action_scale": (0.005, 0.03)}
    doubled = condition_env_kwargs("pose_noise_x2", {"pose_noise": (0.001, 0.02), "action_scale": (0.005, 0.03)})
    assert doubled == {"pose_noise": (0.002, 0.04), "action_scale": (0.005, 0.03)}
    assert condition_env_kwargs("friction_x0.5")["friction_range"] == (0.5, 0.5)
    assert condition_env_kwargs("friction_x1.5", {"friction_range": (0.8, 1.2)})["friction_range"] == (1.5, 1.5)
    assert condition_env_kwargs("pose_estimate", {"action_scale": (0.005, 0.03)}) == {
        "action_scale": (0.005, 0.03), "state_pose": "estimate"}
    assert condition_env_kwargs("pose_estimate_noise_x2", {"pose_noise": (0.001, 0.02)}) == {
        "pose_noise": (0.002, 0.04), "state_pose": "estimate"}
    with pytest.raises(ValueError, match="unknown robustness condition 'friction'.*allowed"):
        condition_env_kwargs("friction")


def test_perturbations_reach_the_simulator():
    defaults = gym.make(ENV_ID).unwrapped.sim
    for name in ("pose_noise_x2", "friction_x1.5", "pose_estimate_noise_x2"):
        env = gym.make(ENV_ID, **condition_env_kwargs(name))
        env.reset(seed=3)
        sim = env.unwrapped.sim
        if name.endswith("noise_x2"):
            assert tuple(sim.pose_noise) == pytest.approx(tuple(2 * x for x in defaults.pose_noise))
            # only the estimate conditions change what the policy observes
            assert env.unwrapped.state_pose == ("estimate" if name.startswith("pose_estimate") else "exact")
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


def test_a_state_mode_condition_on_a_pixel_env_fails_before_any_evaluation(tmp_path):
    with pytest.raises(ValueError, match="state_pose='estimate' applies to obs_mode='state' only"):
        evaluate_robustness("planner", "embodied_envs/RJ45Insertion-v0", {}, ["nominal", "pose_estimate"],
                            n_episodes=1, algo="planner", out_dir=tmp_path, progress=False)
    assert not list(tmp_path.iterdir())  # nominal did not run first


def test_the_table_under_a_force_limit_shows_reflex_stops_and_peak_force_quantiles():
    results = evaluate_robustness("planner", ENV_ID, {}, ["pose_estimate"], n_episodes=2, algo="planner",
                                  progress=False)
    entry = condition_summary(results["pose_estimate"])
    m = results["pose_estimate"]["metrics"]
    assert entry["reflex"] == pytest.approx(100 * m["reflex"]["mean"])
    assert entry["peak_ext_force_median"] == pytest.approx(m["peak_ext_force"]["median"])
    assert entry["peak_ext_force_p95"] == pytest.approx(m["peak_ext_force"]["p95"])
    summary = {"conditions": ["pose_estimate"], "policies": {"planner": {"pose_estimate": entry}}}
    table = summary_table(summary)
    assert "planner: success [95 %], reflex stops, peak force median / p95" in table
    assert f"{entry['peak_ext_force_median']:.1f} / {entry['peak_ext_force_p95']:.1f} N" in table
    unlimited = {k: v for k, v in entry.items() if not k.startswith(("reflex", "peak_ext"))}
    old = summary_table({"conditions": ["pose_estimate"], "policies": {"planner": {"pose_estimate": unlimited}}})
    assert "mean peak force" in old and f"{entry['peak_force']:.0f} N" in old
