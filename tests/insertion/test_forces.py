"""Force reflex, compliant grasp, connector resistance, stops and their reward (issue 39)."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from insertion_helpers import ENV_IDS, EXACT

from embodied_envs.insertion.connector import CURVES, ConnectorResistance, default_force_limit
from embodied_envs.insertion.env import STOP_REASONS
from embodied_envs.insertion.gym_env import InsertionGymEnv
from embodied_envs.insertion.planner import PlannerConfig


def _planner_episode(env, seed=0):
    obs, info = env.reset(seed=seed)
    infos = []
    while True:
        obs, r, term, trunc, info = env.step(obs["plan_action"])
        infos.append(info)
        if term or trunc:
            return infos, term, trunc


def _press_down(env, steps, action_z=-1.0, offset=(0.0, 0.0)):
    """Move the tip beside the receptacle (``offset`` from above its mouth, m) and press down."""
    sim = env.unwrapped.sim
    obs, _ = env.reset(seed=0)
    infos = []
    for _ in range(60):  # servo above the target point, 5 cm up
        tip = sim._d.site_xpos[sim._tip_site]
        goal = sim.receptacle_pos + np.array([offset[0], offset[1], sim.geometry.depth + 0.05])
        a = np.zeros(6, np.float32)
        a[:3] = np.clip((goal - tip) / sim.action_scale[0], -1, 1)
        obs, r, term, trunc, info = env.step(a)
    for _ in range(steps):
        a = np.zeros(6, np.float32)
        a[2] = action_z
        obs, r, term, trunc, info = env.step(a)
        infos.append((r, term, trunc, info))
        if term or trunc:
            break
    return infos


# ---------------------------------------------------------------- force reflex


@pytest.mark.parametrize("task, axial", [("rj45", 30.0), ("sfp", 60.0)])
def test_default_force_limit_is_franka_example_and_connector_spec(task, axial):
    # libfranka's example thresholds (20 N, 25 N m) with the axis raised to 1.5x the mating spec
    assert default_force_limit(task) == (20.0, 20.0, axial, 25.0, 25.0, 25.0)
    assert axial == pytest.approx(1.5 * CURVES[task].spec_max_force)
    env = InsertionGymEnv(task=task, obs_mode="state")
    try:
        np.testing.assert_allclose(env.sim.force_limit, default_force_limit(task))
        assert env.sim.latch_force == CURVES[task].default_peak < axial
    finally:
        env.close()


def test_reflex_stops_the_episode_as_a_failure_with_the_peak_values():
    env = gym.make(
        ENV_IDS["sfp"], obs_mode="state", force_limit=(20.0, 20.0, 12.0), latch_force=None
    )
    try:
        infos = _press_down(env, 40, offset=(0.03, 0.0))  # onto the table beside the cage
        r, term, trunc, info = infos[-1]
        assert info["reflex"] is True and info["stop_reason"] == "reflex"
        assert term and not trunc
        assert not info["success"] and not info["is_success"]
        assert r == env.unwrapped.sim.stop_penalty < 0
        assert info["reward_case"] == "reflex"
        # the values that tripped it: the filtered axial force is above the limit
        assert abs(info["ext_force"][2]) > 12.0
        assert info["peak_ext_force"][2] > 12.0
        assert info["force_limit"] == [20.0, 20.0, 12.0]
        assert all(not i["reflex"] for _, _, _, i in infos[:-1])
    finally:
        env.close()


def test_force_limit_none_restores_the_unlimited_behaviour():
    env = gym.make(ENV_IDS["sfp"], obs_mode="state", force_limit=None)
    try:
        infos = _press_down(env, 30, offset=(0.03, 0.0))
        assert len(infos) == 30 and not any(i["reflex"] for _, _, _, i in infos)
        peak = max(i["peak_ext_force"][2] for _, _, _, i in infos)
        assert peak > 20.0  # pressed well above where the default reflex would have stopped it
    finally:
        env.close()


def test_norm_force_limit():
    env = gym.make(ENV_IDS["sfp"], obs_mode="state", force_limit=10.0, latch_force=None)
    try:
        infos = _press_down(env, 40, offset=(0.03, 0.0))
        info = infos[-1][-1]
        assert info["reflex"]
        assert np.linalg.norm(info["ext_force"][:3]) > 10.0
    finally:
        env.close()


def test_reflex_watches_the_low_pass_filtered_wrench():
    """A step of external force reaches the filtered signal with the filter's time constant."""
    env = InsertionGymEnv(
        task="rj45",
        obs_mode="state",
        grasp="rigid",
        latch_force=None,
        force_limit=None,
        reflex_filter_hz=100.0,
        **EXACT,
    )
    try:
        env.reset(seed=0)
        sim = env.sim
        for _ in range(3):
            env.step(np.zeros(6, np.float32))
        sim.substep_log = []
        sim._d.xfrc_applied[sim._part_body, 2] = 8.0  # a push up on the part (8 N)
        env.step(np.zeros(6, np.float32))
        log = np.array(sim.substep_log)
        raw = np.linalg.norm(log[:, 1:4], axis=1)
        filt = np.linalg.norm(log[:, 5:8], axis=1)
        assert raw[0] > 6.0  # the wrist sensor sees the step at once
        alpha = 1.0 - np.exp(-2 * np.pi * 100.0 * sim.physics_dt)
        assert filt[0] == pytest.approx(alpha * raw[0], rel=0.1)
        assert filt[0] < 0.6 * raw[0] and filt[10] > 0.95 * raw[10]
    finally:
        env.close()


def test_a_reflex_stop_is_never_a_success():
    """The last step of a successful insertion, with the reflex tripping in it, is a failure."""
    env = gym.make(ENV_IDS["rj45"], obs_mode="state", **EXACT)
    try:
        infos, _, _ = _planner_episode(env)
        n = len(infos)
        assert infos[-1]["is_success"]
        obs, _ = env.reset(seed=0)
        sim = env.unwrapped.sim
        for _ in range(n - 1):
            obs, *_ = env.step(obs["plan_action"])
        sim.force_limit = np.array([0.5])  # the last, seating step now exceeds the limit
        obs, r, term, trunc, info = env.step(obs["plan_action"])
        assert info["reflex"] and not info["success"] and not info["is_success"]
        assert term and r == sim.stop_penalty
    finally:
        env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(force_limit=0.0), "force_limit"),
        (dict(force_limit=-5.0), "force_limit"),
        (dict(force_limit="strong"), "force_limit"),
        (dict(force_limit=(10.0, 10.0)), "force_limit"),
        (dict(force_limit=(10.0, "x", 30.0)), "force_limit"),
        (dict(force_limit=float("nan")), "force_limit"),
        (dict(force_limit=True), "force_limit"),
        (dict(latch_force=40.0), "latch_force.*force_limit.*infeasible"),
        (dict(latch_force=15.0, force_limit=12.0), "latch_force.*force_limit"),
        (dict(latch_force=-1.0), "latch_force"),
        (dict(latch_force="hard"), "latch_force"),
        (dict(reflex_filter_hz=0.0), "reflex_filter_hz"),
        (dict(grasp_stiffness=(1e7, 20.0)), "grasp_stiffness.*stabl"),
        (dict(reward_config={"stop_penalty": 0.0}), "stop_penalty.*more than continuing"),
        (dict(state_pose="noisy"), "state_pose=.*allowed values"),
    ],
)
def test_bad_force_settings_are_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        InsertionGymEnv(task="rj45", obs_mode="state", **kwargs)


# ---------------------------------------------------------------- connector resistance


@pytest.mark.parametrize("task", sorted(CURVES))
def test_mating_curve_peaks_at_the_latch_force_below_the_spec(task):
    curve = CURVES[task]
    conn = ConnectorResistance(curve, curve.default_peak)
    u = np.linspace(0.0, conn.u_max, 4001)
    going_in = np.array([conn.force(x, 0.01) for x in u])
    pulling_out = np.array([conn.force(x, -0.01) for x in u])
    assert going_in.max() == pytest.approx(curve.default_peak, rel=0.01)
    assert curve.default_peak < curve.spec_max_force
    assert (pulling_out <= going_in + 1e-9).all()  # friction opposes the motion
    assert pulling_out.min() < 0.0  # the snap: past the crest the latch pulls the part in
    assert conn.force(-0.001, 0.01) == 0.0 and conn.force(conn.u_max + 0.001, 0.01) == 0.0
    doubled = ConnectorResistance(curve, 2 * curve.default_peak)
    assert doubled.force(0.002, 0.01) == pytest.approx(2 * conn.force(0.002, 0.01))


@pytest.mark.parametrize("task", sorted(ENV_IDS))
def test_the_connector_needs_its_mating_force(task):
    """Pushing with less than the latch force stalls; the planner's push seats it, under the limit."""
    curve = CURVES[task]
    env = InsertionGymEnv(task=task, obs_mode="state", horizon=120, **EXACT)
    try:
        infos, term, trunc = _planner_episode(env)
        assert infos[-1]["is_success"] and not infos[-1]["reflex"]
        axial = max(i["peak_ext_force"][2] for i in infos)
        assert 0.9 * curve.default_peak < axial < env.sim.force_limit[2]
        env.planner.cfg = PlannerConfig(insert_force=0.6 * curve.default_peak)
        infos, term, trunc = _planner_episode(env)
        assert trunc and not infos[-1]["success"]
        assert 1e-3 < infos[-1]["l_x"] < 0.006  # held up by the latch / contacts
    finally:
        env.close()


def test_without_latch_force_a_light_push_seats_the_part():
    env = InsertionGymEnv(task="rj45", obs_mode="state", latch_force=None, horizon=120, **EXACT)
    try:
        env.planner.cfg = PlannerConfig(insert_force=0.6 * CURVES["rj45"].default_peak)
        infos, term, _ = _planner_episode(env)
        assert term and infos[-1]["is_success"]
    finally:
        env.close()


# ---------------------------------------------------------------- compliant grasp


def test_compliant_grasp_deflects_by_force_over_stiffness():
    env = InsertionGymEnv(
        task="rj45", obs_mode="state", latch_force=None, force_limit=None, **EXACT
    )
    try:
        env.reset(seed=0)
        sim = env.sim
        assert sim.grasp == "compliant"
        k_lin = sim.grasp_stiffness[0]
        d = sim._d
        for _ in range(2):
            env.step(np.zeros(6, np.float32))
        d.xfrc_applied[sim._part_body, 0] = 6.0  # a lateral push on the part, 6 N along world x
        for _ in range(6):
            sim._run_period(None)
        # the slide joints are along the part frame's axes; the deflection's norm is F / k
        defl = np.linalg.norm(d.qpos[sim._grasp_qpos[:3]])
        assert defl == pytest.approx(6.0 / k_lin, rel=0.15)
    finally:
        env.close()


@pytest.mark.parametrize("task", sorted(ENV_IDS))
def test_compliant_grasp_keeps_the_planner_near_the_quasi_static_force(task):
    """Exact-pose planner: the raw 1 kHz wrist force peaks at the mating force, no impact spike."""
    env = InsertionGymEnv(task=task, obs_mode="state", **EXACT)
    try:
        infos, _, _ = _planner_episode(env)
        assert infos[-1]["is_success"]
        assert env.sim.episode_peak_force < 1.1 * CURVES[task].default_peak
    finally:
        env.close()


def test_compliant_grasp_softens_an_impact_the_rigid_weld_does_not():
    """Hitting the table at full speed: the rigid weld puts the arm's inertia behind the touch."""
    peaks = {}
    for grasp in ("compliant", "rigid"):
        env = gym.make(ENV_IDS["rj45"], obs_mode="state", grasp=grasp, force_limit=None)
        try:
            infos = _press_down(env, 12, offset=(0.03, 0.0))
            peaks[grasp] = max(i["peak_force"] for *_, i in infos)
        finally:
            env.close()
    assert peaks["rigid"] > 200.0
    assert peaks["compliant"] < 0.4 * peaks["rigid"]


# ---------------------------------------------------------------- solid contact


@pytest.mark.parametrize("grasp", ["compliant", "rigid"])
def test_the_held_part_does_not_pass_through_the_table(grasp):
    env = gym.make(ENV_IDS["rj45"], obs_mode="state", grasp=grasp, force_limit=None)
    try:
        sim = env.unwrapped.sim
        _press_down(env, 40, offset=(0.035, 0.0))
        tip_z = sim._d.site_xpos[sim._tip_site][2]
        # the tip's centre is half the part's width... at least above the table top less 1 mm
        assert tip_z > 0.8 - 0.001
        part = set(sim._part_geoms)
        d = sim._d
        touching = [i for i in range(d.ncon) if {d.contact[i].geom1, d.contact[i].geom2} & part]
        assert touching  # it rests on the table
        assert max(-d.contact[i].dist for i in touching) < 0.001
    finally:
        env.close()


# ---------------------------------------------------------------- stops and divergence


@pytest.mark.parametrize(
    "fault, reason",
    [
        (lambda d: d.qpos.__setitem__(0, np.nan), "diverged"),
        (lambda d: d.qvel.__setitem__(slice(0, 7), 1e6), "diverged"),
        (lambda d: d.qvel.__setitem__(0, 3.0), "joint_velocity"),  # Panda joint 1: 2.175 rad/s
        (lambda d: d.qpos.__setitem__(3, -3.2), "joint_position"),  # Panda joint 4: >= -3.0718
    ],
)
def test_faults_stop_the_episode_and_never_pay_more_than_going_on(
    fault, reason, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT
    env = gym.make(ENV_IDS["rj45"], obs_mode="state", horizon=50)
    try:
        sim = env.unwrapped.sim
        obs, _ = env.reset(seed=0)
        # the return of doing nothing for the whole episode (it never stops)
        ret_on = 0.0
        for _ in range(50):
            obs, r, term, trunc, info = env.step(np.zeros(6, np.float32))
            ret_on += r
        assert trunc and not term and info["stop_reason"] is None
        obs, _ = env.reset(seed=0)
        fault(sim._d)
        obs, r, term, trunc, info = env.step(np.zeros(6, np.float32))
        assert info["stop_reason"] == reason and reason in STOP_REASONS
        assert info["sim_diverged"] is (reason == "diverged")
        assert term and not trunc and not info["is_success"]
        assert np.isfinite(r) and r == sim.stop_penalty
        assert r < ret_on  # stopping at the first step is worth less than going on
        assert r <= 50 * sim.reward_from_state(sim.insertion_state(), False)[0]
        for v in obs.values():
            assert np.all(np.isfinite(np.asarray(v, dtype=float)))
    finally:
        env.close()


def test_stop_penalty_is_the_worst_return_of_an_episode():
    env = InsertionGymEnv(task="sfp", obs_mode="state", horizon=200)
    try:
        cfg = env.sim.reward_config
        worst_step = cfg.lambda1 * (env.sim.geometry.depth * 1e3 - cfg.max_approach_mm)
        assert env.sim.stop_penalty == pytest.approx(200 * worst_step)
        far = env.sim.reward_from_state(
            type(env.sim.insertion_state())(5.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, False), False
        )[0]
        assert far == pytest.approx(worst_step)  # the approach reward is floored there
    finally:
        env.close()


# ---------------------------------------------------------------- reset and controller


@pytest.mark.parametrize("task", sorted(ENV_IDS))
def test_first_observation_is_the_arm_at_rest(task):
    env = gym.make(ENV_IDS[task], obs_mode="state")
    try:
        obs, _ = env.reset(seed=3)
        assert np.abs(obs["ft"][:3]).max() < 0.1  # no fake contact from a free-falling arm
        assert np.abs(obs["ft"][3:]).max() < 0.02
        sim = env.unwrapped.sim
        assert np.abs(sim._d.qacc[sim._arm_dof]).max() < 0.05
    finally:
        env.close()


def test_pushing_against_a_stop_gives_a_steady_bounded_force():
    """Full downward action on the table: the commanded force is bounded and steady (no
    setpoint restart, which gave a 20 Hz sawtooth between 0 and the full push)."""
    env = gym.make(ENV_IDS["sfp"], obs_mode="state", force_limit=None)
    try:
        sim = env.unwrapped.sim
        _press_down(env, 25, offset=(0.03, 0.0))
        sim.substep_log = []
        wrench = []
        orig = sim.controller.apply

        def apply(s):
            orig(s)
            wrench.append(sim.controller.wrench[:3].copy())

        sim.controller.apply = apply
        for _ in range(4):
            env.step(np.array([0, 0, -1, 0, 0, 0], np.float32))
        f = np.linalg.norm(np.array(wrench), axis=1)
        assert f.max() <= sim.max_force + 1e-6
        fz = np.abs(np.array(sim.substep_log)[:, 7])  # filtered axial force, every substep
        assert fz.min() > 0.8 * fz.max()  # steady, not a sawtooth
        assert fz.mean() == pytest.approx(sim.max_force, rel=0.25)
        # a partial push: the setpoint stays 6 mm ahead, K x 6 mm = 18 N, steadily (restarting
        # the setpoint at the measured pose would ramp it, with the damping's feed-forward on top)
        sim.substep_log = []
        for _ in range(10):
            env.step(np.array([0, 0, -0.6, 0, 0, 0], np.float32))
        fz = np.abs(np.array(sim.substep_log)[350:, 7])  # the last three periods
        assert fz.min() > 0.8 * fz.max()
        # (a few N above K x 6 mm: in contact the posture term's torque is not force-free)
        assert fz.mean() == pytest.approx(0.6 * sim.action_scale[0] * sim.stiffness[2], rel=0.35)
    finally:
        env.close()


def _rotvec_from(q0, q):
    dq = np.zeros(4)
    mujoco.mju_negQuat(dq, q0)
    mujoco.mju_mulQuat(dq, q, dq)
    w = np.zeros(3)
    mujoco.mju_quat2Vel(w, dq, 1.0)  # world-frame rotation vector taking q0 to q
    return w


def _setpoints_over_one_period(env, action):
    """``(p0, q0)`` and ``[(s, position, quaternion)]`` of the setpoints one step used."""
    ctrl = env.unwrapped.sim.controller
    seen = []
    orig = ctrl.apply

    def apply(s):
        if not seen:
            seen.append(ctrl.setpoint(0.0))
        orig(s)
        p, q = ctrl.last_setpoint
        seen.append((s, p.copy(), q.copy()))

    ctrl.apply = apply
    try:
        env.step(action)
    finally:
        ctrl.apply = orig
    return seen[0], seen[1:]


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("rot", [False, True])
def test_controller_setpoint_is_interpolated_over_the_period(rj45_state, axis, rot):
    """Position and orientation setpoints move by s * increment at the fraction s of a period
    (a setpoint that jumps to the goal at once fails this)."""
    env = rj45_state
    env.reset(seed=0)
    sim = env.unwrapped.sim
    env.step(np.zeros(6, np.float32))
    a = np.zeros(6, np.float32)
    a[3 * rot + axis] = 0.8
    (p0, q0), steps = _setpoints_over_one_period(env, a)
    inc = a[3 * rot + axis] * sim.action_scale[int(rot)]
    moved = [_rotvec_from(q0, q)[axis] if rot else p[axis] - p0[axis] for _, p, q in steps]
    assert steps[-1][0] == 1.0 and moved[-1] == pytest.approx(inc, rel=0.1)
    for (s, _, _), m in zip(steps, moved):
        assert m == pytest.approx(s * moved[-1], abs=0.01 * abs(inc)), s


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_controller_rotates_by_the_commanded_increment(rj45_state, axis):
    env = rj45_state
    env.reset(seed=0)
    sim = env.unwrapped.sim
    R0 = sim._d.site_xmat[sim._tcp_site].reshape(3, 3).copy()
    a = np.zeros(6, np.float32)
    a[3 + axis] = 0.5
    for _ in range(6):
        env.step(a)
    a[:] = 0
    for _ in range(4):
        env.step(a)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (sim._d.site_xmat[sim._tcp_site].reshape(3, 3) @ R0.T).flatten())
    w = np.zeros(3)
    mujoco.mju_quat2Vel(w, q, 1.0)
    commanded = 6 * 0.5 * sim.action_scale[1]
    # about world x the arm's rotational inertia is ~8 kg m^2 behind a 10 N m torque bound, so
    # it turns slowly; about y and z it follows
    low = 0.15 if axis == 0 else 0.6
    assert low * commanded < w[axis] < 1.05 * commanded
    assert np.all(np.abs(np.delete(w, axis)) < 0.5 * w[axis])


def test_a_discounted_stop_penalty_is_the_worst_discounted_return():
    """With the learner's gamma the default penalty is the worst step reward summed over the horizon
    with discount: no discounted continuation is worth less, and a penalty above it is refused."""
    gamma = 0.98
    env = InsertionGymEnv(task="rj45", obs_mode="state", horizon=200, reward_config={"discount": gamma})
    try:
        cfg = env.sim.reward_config
        worst_step = cfg.lambda1 * (env.sim.geometry.depth * 1e3 - cfg.max_approach_mm)
        discounted = sum(worst_step * gamma ** k for k in range(200))
        assert env.sim.stop_penalty == pytest.approx(discounted)
        assert 0.3 * 200 * worst_step < env.sim.stop_penalty < 0  # ~4x milder than undiscounted
    finally:
        env.close()
    with pytest.raises(ValueError, match="discounted by 0.98"):
        InsertionGymEnv(task="rj45", obs_mode="state", reward_config={"discount": gamma, "stop_penalty": -100.0})
    with pytest.raises(ValueError, match="discount.*must be in \\(0, 1\\)"):
        InsertionGymEnv(task="rj45", obs_mode="state", reward_config={"discount": 1.0})
