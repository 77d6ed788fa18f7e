"""The shipped vision success detector: loads, is small, agrees with geometry on clear cases."""

import gymnasium as gym
import numpy as np
import pytest
from insertion_helpers import ENV_IDS, EXACT

from embodied_envs.insertion.gym_env import InsertionGymEnv
from embodied_envs.insertion.success import DEFAULT_WEIGHTS, VisionSuccessDetector


def test_weights_ship_and_are_small():
    assert DEFAULT_WEIGHTS.exists()
    assert DEFAULT_WEIGHTS.stat().st_size < 400 * 1024
    det = VisionSuccessDetector.load_default("rj45")
    assert sum(p.numel() for p in det.model.parameters()) < 100_000


def test_missing_weights_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="train_success_cnn"):
        VisionSuccessDetector.load_default("rj45", path=tmp_path / "none.pt")


@pytest.mark.parametrize("task", sorted(ENV_IDS))
def test_vision_detector_drives_termination(task):
    env = gym.make(ENV_IDS[task], obs_mode="pixels", success_detector="vision", **EXACT)
    try:
        obs, _ = env.reset(seed=0)
        det = env.unwrapped._detector
        assert det.probability(obs["stereo"][:, -1]) < 0.5  # far above the receptacle
        while True:
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            if term or trunc:
                break
        assert term and info["success"] and r == pytest.approx(200.0)
        assert info["l_x"] < 0.002  # it fired at (or within a step of) the seat
        assert det.probability(obs["stereo"][:, -1]) > 0.5
    finally:
        env.close()


def test_vision_detector_in_state_mode_renders_for_itself():
    env = gym.make(ENV_IDS["rj45"], obs_mode="state", success_detector="vision", **EXACT)
    try:
        obs, _ = env.reset(seed=1)
        assert "stereo" not in obs
        obs, r, term, trunc, info = env.step(np.zeros(6, np.float32))
        assert not info["success"]
    finally:
        env.close()


def _vision_errors_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "insertion" / "vision_detector_errors.py"
    spec = importlib.util.spec_from_file_location("vision_detector_errors", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _adversarial_episode(policy):
    script = _vision_errors_script()
    env = InsertionGymEnv(task="rj45", obs_mode="pixels", force_limit=None, **EXACT)
    try:
        det = VisionSuccessDetector.load_default("rj45")
        return script.run_episode(env, det, policy, 0, np.random.default_rng(0), consecutive=2)
    finally:
        env.close()


def test_vision_detector_is_not_fooled_by_a_part_held_just_above_the_seat():
    """Adversarial: the plug held 2.5-5 mm above the seat, inside the jack, before the latch."""
    r = _adversarial_episode("hover")
    assert r["frames"] == 200 and r["geometric_positives"] == 0
    assert r["fp"] == 0 and not r["fired"]


@pytest.mark.xfail(strict=True, reason="known false positive of the shipped CNN (issue 39): it fires on "
                   "a plug 5-15 cm from the jack tilted 25-60 degrees (random-action episodes: 2-3 % of "
                   "frames, benchmarks/results/insertion_vision_detector_errors.json); strict, so a "
                   "retrained detector shows up")
def test_vision_detector_does_not_fire_on_a_tilted_part_far_from_the_jack():
    r = _adversarial_episode("far_tilted")
    assert r["fp"] == 0 and not r["false_success"]
