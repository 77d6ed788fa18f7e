"""Gymnasium / SB3 API conformance, spaces, shapes, dtypes, registration."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import robosuite
from gymnasium.utils.env_checker import check_env
from insertion_helpers import ENV_IDS
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from embodied_envs.insertion.gym_env import InsertionGymEnv


@pytest.mark.parametrize("task", sorted(ENV_IDS))
@pytest.mark.parametrize("obs_mode", ["state", "pixels"])
def test_check_env_gymnasium_and_sb3(task, obs_mode):
    env = gym.make(ENV_IDS[task], obs_mode=obs_mode)
    try:
        assert isinstance(env.unwrapped, InsertionGymEnv)
        assert env.unwrapped.task == task
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)  # gymnasium's checker warns, not raises
            check_env(env.unwrapped, skip_render_check=True)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*unconventional shape.*")
            sb3_check_env(env.unwrapped, warn=True)
    finally:
        env.close()


@pytest.mark.parametrize("obs_mode", ["state", "pixels"])
def test_observation_shapes_and_dtypes(obs_mode):
    env = gym.make(ENV_IDS["sfp"], obs_mode=obs_mode, render_mode="rgb_array")
    try:
        obs, info = env.reset(seed=3)
        keys = {"ft", "proprio", "plan_action", "contact_phase"}
        keys |= {"stereo"} if obs_mode == "pixels" else {"pose"}
        assert set(obs) == keys
        assert obs["ft"].shape == (6, 8) and obs["ft"].dtype == np.float32
        assert obs["proprio"].shape == (7, 8) and obs["proprio"].dtype == np.float32
        assert obs["plan_action"].shape == (6,) and obs["plan_action"].dtype == np.float32
        assert obs["contact_phase"] in (0, 1)
        if obs_mode == "pixels":
            assert obs["stereo"].shape == (2, 8, 84, 84, 3) and obs["stereo"].dtype == np.uint8
        else:
            assert obs["pose"].shape == (6,) and obs["pose"].dtype == np.float32
        for _ in range(3):
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            assert env.observation_space.contains(obs)
            assert np.isfinite(r)
        # the newest proprio column is the current joint angles, older ones are the history
        q = env.unwrapped.sim._d.qpos[:7]
        np.testing.assert_allclose(obs["proprio"][:, -1], q, atol=1e-6)
        assert not np.allclose(obs["proprio"][:, 0], obs["proprio"][:, -1])
        frame = env.render()
        assert frame.shape == (84, 168, 3) and frame.dtype == np.uint8
    finally:
        env.close()


def test_stereo_frames_show_the_scene_and_differ_between_cameras():
    env = gym.make(ENV_IDS["rj45"], obs_mode="pixels")
    try:
        obs, _ = env.reset(seed=0)
        left, right = obs["stereo"][0, -1].astype(int), obs["stereo"][1, -1].astype(int)
        assert left.std() > 10 and right.std() > 10
        assert np.abs(left - right).mean() > 1.0
        for _ in range(5):
            obs, *_ = env.step(obs["plan_action"])
        assert np.abs(obs["stereo"][0, -1].astype(int) - obs["stereo"][0, 0].astype(int)).mean() > 0.5
    finally:
        env.close()


def test_time_limit_truncates():
    env = gym.make(ENV_IDS["rj45"], obs_mode="state", horizon=5)
    try:
        env.reset(seed=0)
        for _ in range(5):
            _, _, term, trunc, _ = env.step(np.zeros(6, np.float32))
        assert trunc and not term
    finally:
        env.close()


@pytest.mark.parametrize("name", ["RJ45Insertion", "SFPInsertion"])
def test_robosuite_make(name):
    env = robosuite.make(name, robots="Panda", has_renderer=False, has_offscreen_renderer=False,
                         use_camera_obs=False)
    try:
        obs = env.reset()
        assert "tip_in_receptacle" in obs and "wrist_ft" in obs
        low, high = env.action_spec
        assert low.shape == (6,)
        obs, reward, done, info = env.step(np.zeros(6))
        assert np.isfinite(reward) and "success" in info
    finally:
        env.close()


def test_torch_optimizer_after_rendering_does_not_crash(tmp_path):
    """Mesa's LLVM vs triton's: the renderer preloads triton (see cameras.preload_triton)."""
    import subprocess
    import sys

    script = tmp_path / "render_then_adam.py"
    script.write_text(
        "import os\n"
        "os.environ.setdefault('MUJOCO_GL', 'egl')\n"
        "import gymnasium as gym, torch, embodied_envs\n"
        "env = gym.make('embodied_envs/RJ45Insertion-v0', obs_mode='pixels')\n"
        "env.reset(seed=0)\n"
        "net = torch.nn.Linear(3, 1)\n"
        "opt = torch.optim.Adam(net.parameters())\n"
        "net(torch.zeros(2, 3)).sum().backward()\n"
        "opt.step()\n"
        "env.close()\n"
        "print('ok')\n")
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "ok" in res.stdout


def test_newest_stereo_frame_is_the_current_render_and_the_stack_is_oldest_first():
    env = gym.make(ENV_IDS["rj45"], obs_mode="pixels")
    try:
        obs, _ = env.reset(seed=0)
        frames = []
        for _ in range(3):
            obs, *_ = env.step(obs["plan_action"])
            frames.append(obs["stereo"][:, -1].copy())
        now = env.unwrapped.renderer.render()
        np.testing.assert_array_equal(obs["stereo"][:, -1], now)
        # the previous steps' newest frames are the next-to-last ones, in time order
        np.testing.assert_array_equal(obs["stereo"][:, -2], frames[-2])
        np.testing.assert_array_equal(obs["stereo"][:, -3], frames[-3])
        assert not np.array_equal(obs["stereo"][:, -1], obs["stereo"][:, -3])
    finally:
        env.close()


@pytest.mark.parametrize("noise", [False, True])
def test_state_pose_estimate_is_what_the_planner_knows(noise):
    kw = {} if noise else dict(pose_noise=(0.0, 0.0), grasp_noise=0.0)
    exact = gym.make(ENV_IDS["sfp"], obs_mode="state", **kw)
    est = gym.make(ENV_IDS["sfp"], obs_mode="state", state_pose="estimate", **kw)
    try:
        o1, _ = exact.reset(seed=5)
        o2, _ = est.reset(seed=5)
        for _ in range(3):
            o1, *_ = exact.step(o1["plan_action"])
            o2, *_ = est.step(o2["plan_action"])
        planner = est.unwrapped.planner
        sim = est.unwrapped.sim
        d = sim._d
        tip_est = d.site_xpos[sim._tcp_site] + d.site_xmat[sim._tcp_site].reshape(3, 3) @ planner.off
        rel = planner.R_rec.T @ (tip_est - planner.seat)
        np.testing.assert_allclose(o2["pose"][:3], rel, atol=1e-6)  # the planner's estimate
        gap = np.abs(o2["pose"][:3] - o1["pose"][:3])
        if noise:  # the estimate errs by the drawn pose / grasp noise (~1.5 mm / 0.5 mm std)
            assert gap.max() > 1e-4
            assert gap.max() < 0.01
        else:
            assert gap.max() < 1e-4 and np.abs(o2["pose"][3:] - o1["pose"][3:]).max() < 2e-3
    finally:
        exact.close()
        est.close()


def test_state_pose_estimate_outside_state_mode_is_refused():
    """A pixel observation has no pose: ``state_pose="estimate"`` there would be silently ignored."""
    with pytest.raises(ValueError, match="state_pose='estimate' applies to obs_mode='state' only"):
        gym.make(ENV_IDS["sfp"], obs_mode="pixels", state_pose="estimate")


def test_insertion_task_of_every_registered_id_and_a_clear_error_otherwise():
    import embodied_envs  # noqa: F401  (registers the ids)
    from embodied_envs.registration import (
        INSERTION_ENV_IDS,
        INSERTION_STATE_ENV_IDS,
        INSERTION_VISION_ENV_IDS,
        insertion_task,
    )

    for ids in (INSERTION_ENV_IDS, INSERTION_STATE_ENV_IDS, INSERTION_VISION_ENV_IDS):
        for env_id in ids:
            assert insertion_task(env_id) == gym.spec(env_id).kwargs["task"]
    with pytest.raises(ValueError, match="'embodied_envs/DeckSwarm-v0' is not an insertion id; the vision ids"):
        insertion_task("embodied_envs/DeckSwarm-v0")
