"""robosuite ``ManipulationEnv`` for connector insertion with a Franka Panda.

Two registered robosuite environments, ``RJ45Insertion`` and ``SFPInsertion``
(``robosuite.make("RJ45Insertion", robots="Panda")``). The part is held by the gripper as if
handed over by a part-handling robot, the receptacle sits on the table with its mouth up.

Actions are 6-D end-effector increments in [-1, 1] (``dx, dy, dz`` scaled by ``action_scale[0]``
metres, ``droll, dpitch, dyaw`` in the world frame scaled by ``action_scale[1]`` rad) applied to
the tool-centre point (TCP) at the part tip, at ``control_freq`` Hz. Physics runs at
``physics_dt``; a task-space impedance controller (:mod:`controller`) acts at every substep with
its setpoint interpolated over the whole control period. robosuite's own arm controller is not
used in the loop.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math  # noqa: E402
import xml.etree.ElementTree as ET  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import robosuite.environments.base as _rs_base  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import TableArena  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402
from robosuite.utils.mjcf_utils import find_elements  # noqa: E402
from robosuite.utils.observables import Observable, sensor  # noqa: E402

from embodied_envs.insertion.controller import TaskSpaceImpedance  # noqa: E402
from embodied_envs.insertion.geometry import ConnectorGeometry, get_geometry  # noqa: E402
from embodied_envs.insertion.objects import (  # noqa: E402
    PART_BITS_FINGERS,
    PART_BITS_RIGID,
    PartObject,
    ReceptacleObject,
)
from embodied_envs.insertion.rewards import RewardConfig, insertion_reward  # noqa: E402

GRASP_MODES = ("rigid", "fingers")
TABLE_TOP_Z = 0.8
# receptacle nominal position relative to the TCP's start, in the world x/y plane
RECEPTACLE_XY_FROM_START = (0.04, -0.03)
DEG = math.pi / 180.0


@dataclass
class InsertionState:
    """Geometric truth of the part relative to the receptacle (receptacle frame).

    Attributes:
        l_x: remaining distance of the tip to the seat along the insertion axis (m).
        l_y, l_z: lateral offsets of the tip (m), receptacle x and y.
        tilt: angle between the part axis and the insertion axis (rad).
        yaw: rotation of the part about the insertion axis relative to the receptacle (rad).
        force: magnitude of the bias-compensated wrist force (N).
        inside: the tip is below the mouth, within the aperture and above the floor's underside.
        success: seated within the tolerances.
    """

    l_x: float
    l_y: float
    l_z: float
    tilt: float
    yaw: float
    force: float
    inside: bool
    success: bool


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _check_range(name: str, value, n: int | None = None, nonneg: bool = True) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if n is not None and arr.shape != (n,):
        raise ValueError(f"{name} must have {n} value(s), got {value!r}")
    if not np.all(np.isfinite(arr)) or (nonneg and np.any(arr < 0)):
        raise ValueError(f"{name} must be finite{' and >= 0' if nonneg else ''}, got {value!r}")
    return arr


def _vec6(name: str, value) -> np.ndarray:
    arr = _check_range(name, value)
    if arr.shape not in ((1,), (6,)):
        raise ValueError(f"{name} must be a scalar or 6 values (x, y, z, rx, ry, rz), got {value!r}")
    return np.broadcast_to(arr, (6,)).astype(float)


class InsertionEnv(ManipulationEnv):
    """Connector insertion base environment (use :class:`RJ45Insertion` / :class:`SFPInsertion`).

    Args:
        robots: must be ``"Panda"``.
        task: ``"rj45"`` or ``"sfp"`` (set by the subclasses).
        grasp: ``"rigid"`` (part welded to the hand, default) or ``"fingers"`` (part is a free
            body squeezed by the fingers; it can slip and rotate in the grasp).
        physics_dt: physics step (s), default 1 ms.
        control_freq: policy rate (Hz), default 20.
        horizon: episode length in policy steps (time limit).
        kp: task-space stiffness, scalar or (6,) (position x3, rotation x3), 1/s^2.
        kv: task-space damping, scalar or (6,), 1/s; ``None`` = critical, ``2 sqrt(kp)``.
        kp_null: null-space posture stiffness (1/s^2).
        action_scale: (metres, radians) per unit action per step.
        receptacle_pos_range: half-width (m) of the uniform x/y offset of the receptacle.
        receptacle_yaw_range: half-width (rad) of the uniform receptacle yaw.
        grasp_offset_range: half-widths (m) of the uniform grasp offset (lateral x/y, axial z).
        friction_range: (low, high) multiplier of the nominal part/receptacle friction.
        pose_noise: (pos std m, yaw std rad) of the receptacle pose estimate the planner gets.
        grasp_noise: std (m) of the grasp-offset estimate the planner gets.
        success_depth_tol: seated when ``l_x`` is below this (m).
        success_lateral_tol: and the lateral offset below this (m).
        success_tilt_tol: and the tilt below this (rad).
        reward_config: dict of :class:`~embodied_envs.insertion.rewards.RewardConfig` fields.
        joint_armature: reflected motor inertia (kg m^2) set on every arm joint; robosuite's
            Panda uses 5/(i+1) (a 40 kg apparent mass at the tool), ``None`` keeps that.
        max_qvel: joint speed (rad/s or m/s) above which the simulation counts as diverged.
        seed: seed of the environment's generator (every random draw goes through it).
        **kwargs: passed to robosuite's ``ManipulationEnv`` (renderers, cameras, ...).
    """

    TASK: str | None = None

    def __init__(self, robots="Panda", task: str | None = None, grasp: str = "rigid",
                 physics_dt: float = 0.001, control_freq: float = 20, horizon: int = 200,
                 kp=(300.0, 300.0, 300.0, 300.0, 300.0, 300.0), kv=None, kp_null: float = 10.0,
                 action_scale=(0.01, 0.05), receptacle_pos_range: float = 0.003,
                 receptacle_yaw_range: float = 3.0 * DEG,
                 grasp_offset_range=(0.0005, 0.0005, 0.002), friction_range=(0.8, 1.2),
                 pose_noise=(0.0015, 1.5 * DEG), grasp_noise: float = 0.0005,
                 success_depth_tol: float = 0.001, success_lateral_tol: float = 0.001,
                 success_tilt_tol: float = 3.0 * DEG, reward_config: dict | None = None,
                 joint_armature: float | None = 0.1, max_qvel: float = 50.0,
                 seed: int | None = None, **kwargs) -> None:
        task = task if task is not None else self.TASK
        if task is None:
            raise ValueError("task must be given: allowed values ['rj45', 'sfp']")
        self.geometry: ConnectorGeometry = get_geometry(task)
        self.task = task
        robots_list = list(robots) if isinstance(robots, (list, tuple)) else [robots]
        if robots_list != ["Panda"]:
            raise ValueError(f"robots={robots!r} is not supported; allowed values: ['Panda']")
        if grasp not in GRASP_MODES:
            raise ValueError(f"grasp={grasp!r} is not valid; allowed values: {list(GRASP_MODES)}")
        self.grasp = grasp
        if not (0 < physics_dt <= 0.005):
            raise ValueError(f"physics_dt={physics_dt!r} must be in (0, 0.005] s")
        if control_freq <= 0:
            raise ValueError(f"control_freq={control_freq!r} must be > 0")
        n_sub = (1.0 / control_freq) / physics_dt
        if abs(n_sub - round(n_sub)) > 1e-6 or round(n_sub) < 1:
            raise ValueError(
                f"1/control_freq must be a whole multiple of physics_dt (got control_freq="
                f"{control_freq}, physics_dt={physics_dt})")
        if not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon={horizon!r} must be a positive integer")
        self.physics_dt = float(physics_dt)
        self.n_substeps = int(round(n_sub))
        kp = _vec6("kp", kp)
        if np.any(kp <= 0):
            raise ValueError(f"kp must be > 0, got {kp!r}")
        self.kp = kp
        self.kv = (2.0 * np.sqrt(kp) if kv is None
                   else _vec6("kv", kv))
        self.kp_null = float(_check_range("kp_null", kp_null, 1)[0])
        self.action_scale = _check_range("action_scale", action_scale, 2)
        self.receptacle_pos_range = float(_check_range("receptacle_pos_range", receptacle_pos_range, 1)[0])
        self.receptacle_yaw_range = float(_check_range("receptacle_yaw_range", receptacle_yaw_range, 1)[0])
        self.grasp_offset_range = _check_range("grasp_offset_range", grasp_offset_range, 3)
        fr = _check_range("friction_range", friction_range, 2)
        if fr[0] > fr[1] or fr[0] <= 0:
            raise ValueError(f"friction_range must be (low, high) with 0 < low <= high, got {friction_range!r}")
        self.friction_range = fr
        self.pose_noise = _check_range("pose_noise", pose_noise, 2)
        self.grasp_noise = float(_check_range("grasp_noise", grasp_noise, 1)[0])
        self.success_depth_tol = float(success_depth_tol)
        self.success_lateral_tol = float(success_lateral_tol)
        self.success_tilt_tol = float(success_tilt_tol)
        self.reward_config = RewardConfig.from_kwargs(reward_config)
        self.max_qvel = float(max_qvel)
        if joint_armature is not None:
            joint_armature = float(_check_range("joint_armature", joint_armature, 1)[0])
        self.joint_armature = joint_armature
        kwargs.setdefault("has_renderer", False)
        kwargs.setdefault("has_offscreen_renderer", False)
        kwargs.setdefault("use_camera_obs", False)
        kwargs.setdefault("hard_reset", False)
        kwargs.setdefault("initialization_noise", None)
        kwargs.setdefault("lite_physics", True)
        if kwargs.get("gripper_types", "default") not in ("default", "PandaGripper"):
            raise ValueError("gripper_types must be 'default' (PandaGripper)")
        #: set to a list to log (time, fx, fy, fz, part/receptacle normal force) every substep
        self.substep_log: list | None = None
        self.sim_diverged = False
        self.last_peak_force = 0.0
        self.episode_peak_force = 0.0
        self._nominal_rec_pos: np.ndarray | None = None
        self._nominal_rec_yaw = 0.0
        super().__init__(robots=robots_list, control_freq=control_freq, horizon=horizon,
                         seed=seed, **kwargs)

    # ------------------------------------------------------------------ robosuite model
    def initialize_time(self, control_freq):
        """Use ``physics_dt`` (robosuite's macro would force its global 2 ms)."""
        super().initialize_time(control_freq)
        self.model_timestep = self.physics_dt
        self.sim.model.opt.timestep = self.physics_dt

    def _load_model(self):
        super()._load_model()
        robot = self.robots[0]
        xpos = robot.robot_model.base_xpos_offset["table"](0.8)
        robot.robot_model.set_base_xpos(xpos)
        arena = TableArena(table_full_size=(0.8, 0.8, 0.05), table_friction=(1.0, 5e-3, 1e-4),
                           table_offset=np.array((0, 0, TABLE_TOP_Z)))
        arena.set_origin([0, 0, 0])
        g = self.geometry
        self.part = PartObject(self.task, free=self.grasp == "fingers")
        self.receptacle = ReceptacleObject(self.task)
        # TCP site on the gripper's eef body, at the nominal part tip, oriented like the part
        gripper = robot.gripper["right"]
        eef = find_elements(root=robot.robot_model.worldbody, tags="body",
                            attribs={"name": f"{gripper.naming_prefix}eef"}, return_first=True)
        if eef is None:
            raise RuntimeError("could not find the gripper's eef body")
        tcp = ET.Element("site", attrib={"name": "insertion_tcp", "pos": f"0 0 {g.grasp_from_tip}",
                                         "quat": "0 1 0 0", "size": "0.001", "rgba": "0 0 0 0",
                                         "group": "1"})
        eef.append(tcp)
        self._add_wrist_cameras(robot, eef)
        objects = [self.receptacle]
        if self.grasp == "rigid":
            body = self.part.get_obj()
            body.set("pos", f"0 0 {g.grasp_from_tip}")
            body.set("quat", "0 1 0 0")
            eef.append(body)
            robot.robot_model.merge_assets(self.part)
        else:
            objects.append(self.part)
        self.model = ManipulationTask(mujoco_arena=arena,
                                      mujoco_robots=[r.robot_model for r in self.robots],
                                      mujoco_objects=objects)
        self.model.root.find("option").set("timestep", str(self.physics_dt))

    def _add_wrist_cameras(self, robot, eef) -> None:
        """Two wrist cameras on the eef body, left/right of the part, looking at its tip."""
        g = self.geometry
        baseline = 0.055  # camera offset to each side, across the part's height axis (m)
        back = 0.06  # camera height above the eef point, towards the hand (m)
        target_z = g.grasp_from_tip - 0.002  # look at the tip region
        for side, sgn in (("left", 1.0), ("right", -1.0)):
            pos = np.array([0.0, sgn * baseline, -back])
            fwd = np.array([0.0, 0.0, target_z]) - pos
            fwd /= np.linalg.norm(fwd)
            # MuJoCo cameras look along their -z; image "up" (camera y) points to the hand
            zc = -fwd
            yc = np.array([0.0, 0.0, -1.0])
            yc -= zc * (yc @ zc)
            yc /= np.linalg.norm(yc)
            xc = np.cross(yc, zc)
            R = np.stack([xc, yc, zc], axis=1)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, R.flatten())
            cam = ET.Element("camera", attrib={
                "name": f"wrist_{side}", "mode": "fixed", "pos": " ".join(f"{v:.5f}" for v in pos),
                "quat": " ".join(f"{v:.6f}" for v in quat), "fovy": "34"})
            eef.append(cam)

    # ------------------------------------------------------------------ references
    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model._model
        self._m, self._d = m, self.sim.data._data
        robot = self.robots[0]
        self._tcp_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "insertion_tcp")
        self._tip_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, self.part.tip_site)
        self._seat_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, self.receptacle.seat_site)
        self._rec_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.receptacle.root_body)
        self._part_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.part.root_body)
        self._part_geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
                            for n in self.part.contact_geoms]
        self._rec_geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
                           for n in self.receptacle.contact_geoms]
        self._arm_qpos = np.array(robot._ref_arm_joint_pos_indexes)
        self._arm_dof = np.array(robot._ref_arm_joint_vel_indexes)
        self._arm_act = np.array(robot._ref_arm_joint_actuator_indexes)
        gripper = robot.gripper["right"]
        self._finger_act = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
                                     for a in gripper.actuators])
        self._finger_qpos = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
                                      for j in gripper.joints])
        fsens = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, gripper.important_sensors["force_ee"])
        tsens = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, gripper.important_sensors["torque_ee"])
        self._f_adr = int(m.sensor_adr[fsens])
        self._t_adr = int(m.sensor_adr[tsens])
        self._ft_site = int(m.sensor_objid[fsens])
        self._ft_body = int(m.site_bodyid[self._ft_site])
        self._cams = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, f"wrist_{s}")
                      for s in ("left", "right")]
        if self.joint_armature is not None:
            m.dof_armature[self._arm_dof] = self.joint_armature
        bits = PART_BITS_RIGID if self.grasp == "rigid" else PART_BITS_FINGERS
        for gid in self._part_geoms:
            m.geom_contype[gid] = bits
            m.geom_conaffinity[gid] = bits
        for gid in self._rec_geoms:
            m.geom_contype[gid] = 3
            m.geom_conaffinity[gid] = 3
        self._nominal_friction = self.geometry.friction
        self._part_free_qpos = None
        if self.grasp == "fingers":
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, self.part.joints[0])
            self._part_free_qpos = int(m.jnt_qposadr[jid])
            self._part_free_dof = int(m.jnt_dofadr[jid])
        if not hasattr(self, "_nominal_part_pos"):  # references are set up on every reset
            self._nominal_part_pos = m.body_pos[self._part_body].copy()
        self._badqacc0 = 0

    # ------------------------------------------------------------------ reset
    def _reset_internal(self):
        super()._reset_internal()
        m, d = self._m, self._d
        rng = self.rng
        g = self.geometry
        mujoco.mj_forward(m, d)
        if self._nominal_rec_pos is None:
            tcp = d.site_xpos[self._tcp_site].copy()
            R = d.site_xmat[self._tcp_site].reshape(3, 3)
            self._nominal_rec_yaw = math.atan2(R[1, 0], R[0, 0])
            self._nominal_rec_pos = np.array([tcp[0] + RECEPTACLE_XY_FROM_START[0],
                                              tcp[1] + RECEPTACLE_XY_FROM_START[1],
                                              TABLE_TOP_Z + g.wall])
        # --- randomisation (seeded): receptacle pose, grasp offset, friction
        dxy = rng.uniform(-1, 1, 2) * self.receptacle_pos_range
        dyaw = rng.uniform(-1, 1) * self.receptacle_yaw_range
        off = rng.uniform(-1, 1, 3) * self.grasp_offset_range
        fscale = rng.uniform(self.friction_range[0], self.friction_range[1])
        est_dxy = rng.normal(0, 1, 2) * self.pose_noise[0]
        est_dyaw = rng.normal(0, 1) * self.pose_noise[1]
        est_off = rng.normal(0, 1, 3) * self.grasp_noise
        self.receptacle_pos = self._nominal_rec_pos + np.array([dxy[0], dxy[1], 0.0])
        self.receptacle_yaw = self._nominal_rec_yaw + dyaw
        m.body_pos[self._rec_body] = self.receptacle_pos
        m.body_quat[self._rec_body] = _yaw_quat(self.receptacle_yaw)
        self.grasp_offset = off  # part tip offset in the TCP frame (x, y lateral; z axial)
        self.friction_scale = fscale
        for gid in self._part_geoms + self._rec_geoms:
            m.geom_friction[gid, 0] = self._nominal_friction * fscale
        # what the planner is told (noisy estimates)
        self.receptacle_pos_estimate = self.receptacle_pos + np.array([est_dxy[0], est_dxy[1], 0.0])
        self.receptacle_yaw_estimate = self.receptacle_yaw + est_dyaw
        self.grasp_offset_estimate = off + est_off
        # --- the part in the hand
        off_eef = np.array([off[0], -off[1], -off[2]])  # part frame is eef frame rotated pi about x
        if self.grasp == "rigid":
            m.body_pos[self._part_body] = self._nominal_part_pos + off_eef
            half = min(0.04, g.handle_width / 2 + 0.0006)
            d.qpos[self._finger_qpos] = [half, -half]
            d.ctrl[self._finger_act] = [half, -half]
        else:
            mujoco.mj_forward(m, d)
            half = g.handle_width / 2 + 0.0005
            d.qpos[self._finger_qpos] = [half, -half]
            mujoco.mj_forward(m, d)
            R = d.site_xmat[self._tcp_site].reshape(3, 3)
            pos = d.site_xpos[self._tcp_site] + R @ off
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, d.site_xmat[self._tcp_site])
            a = self._part_free_qpos
            d.qpos[a:a + 3] = pos
            d.qpos[a + 3:a + 7] = quat
            d.qvel[self._part_free_dof:self._part_free_dof + 6] = 0
            d.ctrl[self._finger_act] = [0.0, 0.0]  # squeeze (force-limited position actuators)
        mujoco.mj_forward(m, d)
        q0 = d.qpos[self._arm_qpos].copy()
        self.controller = TaskSpaceImpedance(m, d, self._tcp_site, self._arm_dof, self._arm_qpos,
                                             self._arm_act, self.kp, self.kv, self.kp_null, q0)
        self.sim_diverged = False
        self.episode_peak_force = 0.0
        self.last_peak_force = 0.0
        self._badqacc0 = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        if self.grasp == "fingers":  # let the fingers close on the part
            self._run_period(None, n=100)
        self._ft_bias_update()

    # ------------------------------------------------------------------ stepping
    @property
    def action_spec(self):
        """(low, high) of the 6-D action."""
        return -np.ones(6), np.ones(6)

    @property
    def action_dim(self):
        """Always 6."""
        return 6

    def _ft_bias_update(self) -> None:
        """Gravity load of the sensor's subtree, in the sensor frame (force, torque)."""
        m, d = self._m, self._d
        b = self._ft_body
        mass = m.body_subtreemass[b]
        fg = mass * m.opt.gravity  # weight, world frame
        R = d.site_xmat[self._ft_site].reshape(3, 3)
        r = d.subtree_com[b] - d.site_xpos[self._ft_site]
        # the sensor reports the force/torque the parent exerts on the subtree: -(weight)
        self._f_bias = R.T @ (-fg)
        self._t_bias = R.T @ (-np.cross(r, fg))

    def wrist_ft(self) -> np.ndarray:
        """Bias-compensated wrist force/torque (6,), sensor frame, N and N m."""
        sd = self._d.sensordata
        f = sd[self._f_adr:self._f_adr + 3] - self._f_bias
        t = sd[self._t_adr:self._t_adr + 3] - self._t_bias
        return np.concatenate([f, t])

    def _run_period(self, action: np.ndarray | None, n: int | None = None) -> None:
        m, d = self._m, self._d
        ctrl = self.controller
        n = self.n_substeps if n is None else n
        period = n * self.physics_dt
        if action is None:
            ctrl.hold(period)
        else:
            pos, quat = ctrl.site_pose()
            pos_goal = pos + action[:3] * self.action_scale[0]
            dq = np.zeros(4)
            mujoco.mju_axisAngle2Quat(dq, _unit(action[3:]), np.linalg.norm(action[3:]) * self.action_scale[1])
            quat_goal = np.zeros(4)
            mujoco.mju_mulQuat(quat_goal, dq, quat)
            ctrl.begin_period(pos_goal, quat_goal, period)
        self._ft_bias_update()
        fa = self._f_adr
        fb = self._f_bias
        sd = d.sensordata
        peak = 0.0
        step1, step2, apply = mujoco.mj_step1, mujoco.mj_step2, ctrl.apply
        inv = 1.0 / n
        rec = self.substep_log
        for k in range(n):
            step1(m, d)
            apply((k + 1) * inv)
            step2(m, d)
            f = sd[fa:fa + 3] - fb
            f2 = f @ f
            if f2 > peak:
                peak = f2
            if rec is not None:
                rec.append((d.time, *f, self.contact_force()))
        self.last_peak_force = math.sqrt(peak)

    def _check_diverged(self) -> bool:
        d = self._d
        bad = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > self._badqacc0
        if bad or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return True
        return bool(np.max(np.abs(d.qvel)) > self.max_qvel)

    def step_physics(self, action, success_fn=None) -> tuple[float, bool, dict]:
        """Advance one control period without computing robosuite observables.

        Args:
            action: (6,) in [-1, 1] (clipped).
            success_fn: optional ``f(state) -> bool`` replacing the geometric success test
                (the vision detector); the reward and termination then follow it.

        Returns ``(reward, done, info)``; ``info`` has ``success``, ``geometric_success``,
        ``sim_diverged``, ``reward_case``, ``peak_force`` and the :class:`InsertionState`
        fields.
        """
        if self.done:
            raise ValueError("executing action in terminated episode")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,), got {np.asarray(action).shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a}")
        a = np.clip(a, -1.0, 1.0)
        self.timestep += 1
        if not self.sim_diverged:
            self._run_period(a)
        self.cur_time += self.control_timestep
        diverged = self.sim_diverged or self._check_diverged()
        info: dict = {"sim_diverged": diverged}
        if diverged:
            self.sim_diverged = True
            info.update(success=False, reward_case="diverged", peak_force=float("nan"))
            self.done = True
            return 0.0, True, info
        st = self.insertion_state()
        success = bool(st.success if success_fn is None else success_fn(st))
        self.episode_peak_force = max(self.episode_peak_force, self.last_peak_force)
        reward, case = self.reward_from_state(st, success)
        info.update(success=success, geometric_success=st.success, reward_case=case,
                    peak_force=self.last_peak_force,
                    **{k: v for k, v in st.__dict__.items() if k != "success"})
        self.done = success or (self.timestep >= self.horizon and not self.ignore_done)
        return reward, self.done, info

    def step(self, action):
        """robosuite API: ``(obs, reward, done, info)``."""
        reward, done, info = self.step_physics(action)
        obs = self._get_observations(force_update=True)
        return obs, reward, done, info

    # ------------------------------------------------------------------ task truth
    def insertion_state(self) -> InsertionState:
        """Geometric truth of the part relative to the receptacle."""
        d = self._d
        Rr = d.site_xmat[self._seat_site].reshape(3, 3)
        rel = Rr.T @ (d.site_xpos[self._tip_site] - d.site_xpos[self._seat_site])
        Rp = d.site_xmat[self._tip_site].reshape(3, 3)
        Rrel = Rr.T @ Rp
        tilt = math.acos(max(-1.0, min(1.0, Rrel[2, 2])))
        yaw = math.atan2(Rrel[1, 0], Rrel[0, 0])
        g = self.geometry
        l_x, l_y, l_z = float(rel[2]), float(rel[0]), float(rel[1])
        force = float(np.linalg.norm(self.wrist_ft()[:3]))
        inside = l_x < g.depth and g.distance_outside_cavity(l_x, l_y, l_z) == 0.0
        success = (inside and l_x <= self.success_depth_tol
                   and math.hypot(l_y, l_z) <= self.success_lateral_tol
                   and tilt <= self.success_tilt_tol)
        return InsertionState(l_x, l_y, l_z, tilt, yaw, force, bool(inside), bool(success))

    def reward_from_state(self, st: InsertionState, success: bool) -> tuple[float, str]:
        """The paper's reward for a state and a success flag (geometric or vision)."""
        g = self.geometry
        outside = g.distance_outside_cavity(st.l_x, st.l_y, st.l_z)
        return insertion_reward(self.reward_config, st.l_x * 1e3, g.depth * 1e3, st.force, success,
                                outside_mm=outside * 1e3)

    def reward(self, action=None):
        """robosuite API: reward of the current state (geometric success)."""
        st = self.insertion_state()
        return self.reward_from_state(st, st.success)[0]

    def _check_success(self):
        return self.insertion_state().success

    def contact_force(self) -> float:
        """Total normal force between part and receptacle right now (N), from the contacts."""
        m, d = self._m, self._d
        part, rec = set(self._part_geoms), set(self._rec_geoms)
        total = 0.0
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if (c.geom1 in part and c.geom2 in rec) or (c.geom2 in part and c.geom1 in rec):
                mujoco.mj_contactForce(m, d, i, f6)
                total += abs(f6[0])
        return total

    def max_penetration(self) -> float:
        """Deepest part/receptacle penetration right now (m, >= 0)."""
        d = self._d
        part, rec = set(self._part_geoms), set(self._rec_geoms)
        pen = 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            if (c.geom1 in part and c.geom2 in rec) or (c.geom2 in part and c.geom1 in rec):
                pen = max(pen, -float(c.dist))
        return pen

    # ------------------------------------------------------------------ observables
    def _setup_observables(self):
        observables = super()._setup_observables()

        @sensor(modality="object")
        def tip_in_receptacle(obs_cache):
            st = self.insertion_state()
            return np.array([st.l_y, st.l_z, st.l_x, st.tilt, st.yaw])

        @sensor(modality="object")
        def wrist_ft(obs_cache):
            return self.wrist_ft()

        for s in (tip_in_receptacle, wrist_ft):
            observables[s.__name__] = Observable(name=s.__name__, sensor=s,
                                                 sampling_rate=self.control_freq)
        return observables


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])


class RJ45Insertion(InsertionEnv):
    """Plug an RJ45 (8P8C) plug into a jack (IEC 60603-7 interface dimensions)."""

    TASK = "rj45"


class SFPInsertion(InsertionEnv):
    """Push an SFP optical module into its cage (SFF-8432 interface dimensions)."""

    TASK = "sfp"


# robosuite's metaclass registers every subclass; the base needs a task, keep it out of make().
_rs_base.REGISTERED_ENVS.pop("InsertionEnv", None)
