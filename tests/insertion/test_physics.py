"""Planner success, bounded forces, divergence handling, F/T bias, controller tracking."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from insertion_helpers import ENV_IDS, EXACT

from embodied_envs.insertion.env import InsertionState
from embodied_envs.insertion.geometry import SFP
from embodied_envs.insertion.rewards import RewardConfig, insertion_reward


def _run_planner(env, seed):
    obs, _ = env.reset(seed=seed)
    ret = 0.0
    while True:
        obs, r, term, trunc, info = env.step(obs["plan_action"])
        ret += r
        if term or trunc:
            return info, ret, env.unwrapped.sim.episode_peak_force


@pytest.mark.parametrize("task", sorted(ENV_IDS))
def test_planner_with_exact_pose_succeeds(task):
    env = gym.make(ENV_IDS[task], obs_mode="state", **EXACT)
    try:
        for seed in range(3):
            info, ret, peak = _run_planner(env, seed)
            assert info["success"] and info["geometric_success"], (seed, info)
            assert not info["sim_diverged"]
            assert info["l_x"] <= 0.001
            assert ret > 150.0  # the +200 bonus minus the approach shaping
            assert peak < 500.0  # bounded contact force, no interpenetration blow-up
    finally:
        env.close()


def test_planner_with_pose_noise_fails_sometimes():
    env = gym.make(ENV_IDS["rj45"], obs_mode="state")
    try:
        results = [_run_planner(env, seed)[0]["success"] for seed in range(4)]
        assert not all(results)
    finally:
        env.close()


def test_contact_phase_switches_during_insertion():
    env = gym.make(ENV_IDS["rj45"], obs_mode="state", **EXACT)
    try:
        obs, _ = env.reset(seed=0)
        phases = [obs["contact_phase"]]
        while True:
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            phases.append(obs["contact_phase"])
            if term or trunc:
                break
        assert phases[0] == 0 and 1 in phases
    finally:
        env.close()


def test_diverged_simulation_ends_episode_without_nans(rj45_state, tmp_path, monkeypatch):
    # MuJoCo logs the warning to MUJOCO_LOG.TXT in the working directory: keep it out of the repo
    monkeypatch.chdir(tmp_path)
    env = rj45_state
    env.reset(seed=0)
    d = env.unwrapped.sim._d
    warned = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
    d.qvel[:7] = 1e6  # a blown-up state
    obs, r, term, trunc, info = env.step(np.zeros(6, np.float32))
    # MuJoCo warned "Nan, Inf or huge value in QACC" and reset the state it could not integrate
    # (so qpos/qvel alone look fine again): the env reads the warning and flags the episode
    assert int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > warned
    assert "QACC" in (tmp_path / "MUJOCO_LOG.TXT").read_text()
    assert np.all(np.isfinite(d.qvel)) and np.max(np.abs(d.qvel)) < env.unwrapped.sim.max_qvel
    assert info["sim_diverged"] is True and info["reward_case"] == "diverged"
    assert term and not trunc
    assert np.isfinite(r)
    for v in obs.values():
        assert np.all(np.isfinite(np.asarray(v, dtype=float)))


def test_wrist_ft_is_bias_compensated_at_rest(rj45_state):
    env = rj45_state
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(6, np.float32))
    ft = obs["ft"][:, -1]
    raw = env.unwrapped.sim._d.sensordata[env.unwrapped.sim._f_adr:env.unwrapped.sim._f_adr + 3]
    assert np.linalg.norm(raw) > 3.0  # the gripper and part do weigh something
    assert np.linalg.norm(ft[:3]) < 0.2 and np.linalg.norm(ft[3:]) < 0.05


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_controller_moves_by_the_commanded_increment(rj45_state, axis):
    env = rj45_state
    env.reset(seed=0)
    sim = env.unwrapped.sim
    p0 = sim._d.site_xpos[sim._tcp_site].copy()
    a = np.zeros(6, np.float32)
    a[axis] = 0.5
    for _ in range(4):
        env.step(a)
    a[:] = 0
    for _ in range(3):
        env.step(a)
    moved = sim._d.site_xpos[sim._tcp_site] - p0
    commanded = 4 * 0.5 * sim.action_scale[0]
    # the goal is the measured pose plus the increment (the paper's P_d = x_t + a), so a
    # tracking lag at each step start shortens the motion (3000 N/m on the arm's own 10-18 kg)
    assert 0.7 * commanded < moved[axis] < 1.05 * commanded
    # the impedance law does not decouple the arm's inertia (as on the real arm): a little
    # cross-talk between the axes
    others = np.delete(moved, axis)
    assert np.all(np.abs(others) < 0.1 * commanded)


def test_reward_cases():
    cfg = RewardConfig()
    r, case = insertion_reward(cfg, l_x_mm=30.0, depth_mm=15.0, force=0.0, success=False)
    assert case == "approach" and r == pytest.approx(0.01 * (15 - 30))
    r, case = insertion_reward(cfg, l_x_mm=5.0, depth_mm=15.0, force=50.0, success=False)
    assert case == "jam" and r == pytest.approx(0.005 * 10)
    r, case = insertion_reward(cfg, l_x_mm=5.0, depth_mm=15.0, force=1.0, success=False)
    assert case == "insert" and r == pytest.approx(0.02 * 10)
    assert insertion_reward(cfg, 0.0, 15.0, 1.0, True) == (200.0, "success")
    # below the mouth plane but beside the receptacle: still approaching, paid by the distance
    r, case = insertion_reward(cfg, l_x_mm=2.0, depth_mm=15.0, force=1.0, success=False, outside_mm=3.0)
    assert case == "approach" and r == pytest.approx(0.01 * (15 - 18))
    r_above, _ = insertion_reward(cfg, l_x_mm=20.0, depth_mm=15.0, force=0.0, success=False, outside_mm=3.0)
    assert r_above == pytest.approx(0.01 * (15 - 23))


def test_a_tip_under_the_receptacle_is_outside_and_paid_as_approaching():
    """Found by plain SAC on SFP: the module slid under the cage to l_x = -48 mm, inside the
    aperture's outline, and collected more than a success would pay (return 318 vs 200)."""
    g = SFP
    assert g.distance_outside_cavity(0.010, 0.001, 0.001) == 0.0  # in the cavity
    assert g.distance_outside_cavity(-0.5 * g.wall, 0.0, 0.0) == 0.0  # pressing into the (soft) floor
    assert g.distance_outside_cavity(-0.048, -0.002, -0.001) == pytest.approx(0.048 - g.wall)
    beside = g.distance_outside_cavity(0.010, g.cavity_width / 2 + 0.003, 0.0)
    assert beside == pytest.approx(0.003)
    assert g.distance_outside_cavity(0.100, 0.0, 0.0) == 0.0  # above the opening
    env = gym.make(ENV_IDS["sfp"], obs_mode="state", **EXACT)
    try:
        env.reset(seed=0)
        sim = env.unwrapped.sim
        under = InsertionState(l_x=-0.048, l_y=-0.0023, l_z=-0.0014, tilt=0.26, yaw=0.0, force=0.0,
                               inside=False, success=False)
        r, case = sim.reward_from_state(under, success=False)
        seated_no_bonus, _ = sim.reward_from_state(InsertionState(0.002, 0.0, 0.0, 0.0, 0.0, 0.0, True, False),
                                                   success=False)
    finally:
        env.close()
    assert case == "approach" and r < 0.0 < seated_no_bonus


def test_fingers_grasp_holds_the_part_and_lets_it_move():
    env = gym.make(ENV_IDS["rj45"], obs_mode="state", grasp="fingers", **EXACT)
    try:
        obs, _ = env.reset(seed=0)
        sim = env.unwrapped.sim
        d = sim._d
        start = d.site_xpos[sim._tip_site] - d.site_xpos[sim._tcp_site]
        for _ in range(15):
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            if term or trunc:
                break
        now = d.site_xpos[sim._tip_site] - d.site_xpos[sim._tcp_site]
        assert np.linalg.norm(now - start) < 0.003  # still in the hand after moving
        assert sim._part_free_qpos is not None  # a free body, not welded
    finally:
        env.close()
