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

What a real cell would stop, this env stops (``docs/insertion_forces.md``): at every 1 ms
substep the filtered external wrench is compared with ``force_limit`` (the arm's Cartesian
reflex), the arm's joint positions and speeds with the Panda's limits, and the state with
finiteness; commanded torques are scaled to fit the Panda's limits, so they never stop it. A stop ends the episode as a failure (``info["reflex"]`` /
``info["stop_reason"]``) and pays ``stop_penalty``, less than any continuation could return.
The part sits in a compliant grasp (``grasp="compliant"``) and the connector resists insertion
with its latch / contact springs (:mod:`connector`).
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

from embodied_envs.insertion.connector import (  # noqa: E402
    CURVES,
    ConnectorResistance,
    default_force_limit,
)
from embodied_envs.insertion.controller import TaskSpaceImpedance  # noqa: E402
from embodied_envs.insertion.geometry import ConnectorGeometry, get_geometry  # noqa: E402
from embodied_envs.insertion.objects import (  # noqa: E402
    GRIPPER_BITS_HELD,
    PART_BITS_FINGERS,
    PART_BITS_HELD,
    RECEPTACLE_BITS,
    PartObject,
    ReceptacleObject,
)
from embodied_envs.insertion.rewards import RewardConfig, insertion_reward, stop_penalty_bound  # noqa: E402

GRASP_MODES = ("compliant", "rigid", "fingers")
#: libfranka's default Cartesian impedance (setDefaultBehavior): N/m x3, N m/rad x3
FRANKA_CARTESIAN_STIFFNESS = (3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0)
#: Panda joint speed and torque limits (Franka FCI documentation, "limits for Panda")
PANDA_QD_MAX = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
PANDA_TAU_MAX = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: compliant grasp: translational (N/m) and rotational (N m/rad) stiffness of the part in the
#: hand, the mass (kg) / inertia (kg m^2) of the fingers that move with it, and the damping ratio
GRASP_STIFFNESS = (20000.0, 20.0)
GRASP_MASS = (0.2, 4e-5)
GRASP_DAMPING_RATIO = 0.5
STOP_REASONS = ("reflex", "joint_position", "joint_velocity", "diverged")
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


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    if not (math.isfinite(float(value)) and float(value) > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _force_limit(task: str, value) -> np.ndarray | None:
    """The reflex thresholds: None, a (1,) norm limit, or (3,)/(6,) per-axis limits."""
    if value is None:
        return None
    if isinstance(value, str):
        if value != "default":
            raise ValueError(f"force_limit={value!r} is not valid: give 'default', None, a positive "
                             "number (N, norm of the force) or 3 / 6 positive per-axis values")
        return np.array(default_force_limit(task), dtype=float)
    vals = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value]
    if len(vals) not in (1, 3, 6):
        raise ValueError(f"force_limit must be a number or 3 / 6 per-axis values, got {value!r}")
    out = [_positive("force_limit", v) for v in vals]
    return np.array(out, dtype=float)


def axial_force_limit(limit: np.ndarray | None) -> float:
    """The force a part may be pushed with along the insertion axis under ``limit`` (N)."""
    if limit is None:
        return math.inf
    return float(limit[0] if len(limit) == 1 else limit[2])


def _latch_force(task: str, value, limit: np.ndarray | None) -> float:
    if value is None:
        return 0.0
    if isinstance(value, str):
        if value != "default":
            raise ValueError(f"latch_force={value!r} is not valid: give 'default', None or a number (N) >= 0")
        value = CURVES[task].default_peak
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"latch_force must be a number (N) >= 0, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"latch_force must be a finite number (N) >= 0, got {value!r}")
    axial = axial_force_limit(limit)
    if value >= axial:
        raise ValueError(
            f"latch_force={value:g} N is not below the axial force limit {axial:g} N (force_limit): "
            "the part could never be mated without a reflex stop (an infeasible task)")
    return value


class InsertionEnv(ManipulationEnv):
    """Connector insertion base environment (use :class:`RJ45Insertion` / :class:`SFPInsertion`).

    Args:
        robots: must be ``"Panda"``.
        task: ``"rj45"`` or ``"sfp"`` (set by the subclasses).
        grasp: ``"compliant"`` (default: the part sits in the hand on a 6-DoF spring-damper, the
            compliance of fingers and pads, see ``grasp_stiffness``), ``"rigid"`` (welded to the
            hand, the previous default: the arm's inertia stands behind every touch) or
            ``"fingers"`` (a free body squeezed by the fingers; it can slip and rotate).
        grasp_stiffness: (N/m, N m/rad) of the compliant grasp, translation and rotation about
            the grasp point.
        grasp_mass: (kg, kg m^2) of the fingers that move with the part in the compliant grasp.
        grasp_damping_ratio: damping ratio of the compliant grasp's spring-dampers.
        physics_dt: physics step (s), default 1 ms.
        control_freq: policy rate (Hz), default 20.
        horizon: episode length in policy steps (time limit).
        stiffness: Cartesian stiffness, scalar or (6,) (N/m x3, N m/rad x3), of the impedance
            law ``F = K e - D v`` (default libfranka's 3000 N/m, 300 N m/rad); used unless ``kp``.
        damping_ratio: of that law (``D = 2 zeta sqrt(K Lambda)``).
        kp: instead, the previous inertia-scaled law's stiffness, scalar or (6,), 1/s^2.
        kv: its damping, scalar or (6,), 1/s; ``None`` = critical, ``2 sqrt(kp)``.
        kp_null: null-space posture stiffness (1/s^2).
        max_force: bound of the force the controller commands (N, norm); ``None`` = the elastic
            force of one full action, ``stiffness[:3].max() * action_scale[0]`` (30 N by default;
            for the ``kp`` law, 30 N too).
        max_torque: bound of the commanded torque (N m, norm), below the Panda wrist joints'
            12 N m; default 10 N m.
        action_scale: (metres, radians) per unit action per step.
        force_limit: the Cartesian force reflex. ``"default"`` (the task's thresholds from
            :func:`~embodied_envs.insertion.connector.default_force_limit`), a number (limit of
            the force's norm, N), 3 values (per tool axis x, y, z, N) or 6 (and torques, N m);
            z is the insertion axis. ``None`` turns the reflex off (the previous behaviour).
        reflex_filter_hz: cut-off of the first-order low-pass filter on the wrench the reflex
            watches (the arm's external-wrench estimate is filtered; 100 Hz by default).
        latch_force: peak quasi-static mating force of the connector (N; latch, contact and EMI
            springs, :mod:`~embodied_envs.insertion.connector`). ``"default"`` = the task's (RJ45
            12 N, SFP 20 N); ``None`` or 0 = no mating resistance (the previous behaviour).
        joint_limits: stop the episode when a Panda joint position or speed limit is exceeded
            (as the real arm's safety does); ``False`` only checks finiteness. Commanded torques
            are always kept within the Panda's limits by the controller (scaled down).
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
        max_qvel: any joint speed (rad/s or m/s) above this counts as numerical divergence.
        seed: seed of the environment's generator (every random draw goes through it).
        **kwargs: passed to robosuite's ``ManipulationEnv`` (renderers, cameras, ...).
    """

    TASK: str | None = None

    def __init__(self, robots="Panda", task: str | None = None, grasp: str = "compliant",
                 grasp_stiffness=GRASP_STIFFNESS, grasp_mass=GRASP_MASS,
                 grasp_damping_ratio: float = GRASP_DAMPING_RATIO,
                 physics_dt: float = 0.001, control_freq: float = 20, horizon: int = 200,
                 stiffness=FRANKA_CARTESIAN_STIFFNESS, damping_ratio: float = 1.0,
                 kp=None, kv=None, kp_null: float = 10.0, max_force: float | None = None,
                 max_torque: float = 10.0, action_scale=(0.01, 0.05),
                 force_limit="default", reflex_filter_hz: float = 100.0, latch_force="default",
                 joint_limits: bool = True, receptacle_pos_range: float = 0.003,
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
        gk = _check_range("grasp_stiffness", grasp_stiffness, 2)
        gm = _check_range("grasp_mass", grasp_mass, 2)
        if np.any(gk <= 0) or np.any(gm <= 0):
            raise ValueError(f"grasp_stiffness and grasp_mass must be > 0, got {grasp_stiffness!r}, {grasp_mass!r}")
        self.grasp_stiffness, self.grasp_mass = gk, gm
        self.grasp_damping_ratio = float(_check_range("grasp_damping_ratio", grasp_damping_ratio, 1)[0])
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
        for kind, k, mass in (("translation", gk[0], gm[0]), ("rotation", gk[1], gm[1])):
            omega_dt = math.sqrt(k / mass) * self.physics_dt
            if grasp == "compliant" and omega_dt > 1.5:
                raise ValueError(
                    f"grasp_stiffness / grasp_mass give a {kind} frequency sqrt(k/m) * physics_dt = "
                    f"{omega_dt:.2f}, too stiff to integrate stably (keep it below 1.5)")
        if kp is not None:
            kp = _vec6("kp", kp)
            if np.any(kp <= 0):
                raise ValueError(f"kp must be > 0, got {kp!r}")
            self.kv = 2.0 * np.sqrt(kp) if kv is None else _vec6("kv", kv)
            self.stiffness = None
        else:
            if kv is not None:
                raise ValueError("kv is the damping of the kp law; give kp too, or use damping_ratio")
            self.stiffness = _vec6("stiffness", stiffness)
            if np.any(self.stiffness <= 0):
                raise ValueError(f"stiffness must be > 0, got {stiffness!r}")
            self.kv = None
        self.kp = kp
        self.damping_ratio = float(_check_range("damping_ratio", damping_ratio, 1)[0])
        self.kp_null = float(_check_range("kp_null", kp_null, 1)[0])
        self.action_scale = _check_range("action_scale", action_scale, 2)
        if max_force is None:
            k_lin = float(self.stiffness[:3].max()) if self.stiffness is not None else FRANKA_CARTESIAN_STIFFNESS[0]
            max_force = k_lin * float(self.action_scale[0])
        self.max_force = _positive("max_force", max_force)
        self.max_torque = _positive("max_torque", max_torque)
        self.force_limit = _force_limit(task, force_limit)
        self.reflex_filter_hz = _positive("reflex_filter_hz", reflex_filter_hz)
        self.latch_force = _latch_force(task, latch_force, self.force_limit)
        self.joint_limits = bool(joint_limits)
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
        worst = stop_penalty_bound(self.reward_config, self.geometry.depth * 1e3, int(horizon))
        if self.reward_config.stop_penalty is None:
            self.stop_penalty = worst
        elif self.reward_config.stop_penalty > worst:
            what = ("horizon x the worst step reward" if self.reward_config.discount is None else
                    f"the worst step reward's sum over the horizon discounted by {self.reward_config.discount}")
            raise ValueError(
                f"reward_config['stop_penalty']={self.reward_config.stop_penalty!r} would make a stopped "
                f"episode worth more than continuing it; it must be <= {what} = {worst:.2f}")
        else:
            self.stop_penalty = float(self.reward_config.stop_penalty)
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
        #: set to a list to log (time, fx, fy, fz, part/receptacle normal force, filtered
        #: tool-frame fx, fy, fz, connector force) every substep
        self.substep_log: list | None = None
        self.sim_diverged = False
        self.stop_reason: str | None = None
        self.last_peak_force = 0.0
        self.episode_peak_force = 0.0
        self.episode_peak_ext = np.zeros(6)
        self._nominal_rec_pos: np.ndarray | None = None
        self._nominal_rec_yaw = 0.0
        self._connector = (ConnectorResistance(CURVES[task], self.latch_force)
                           if self.latch_force else None)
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
        if self.grasp in ("rigid", "compliant"):
            body = self.part.get_obj()
            body.set("pos", f"0 0 {g.grasp_from_tip}")
            body.set("quat", "0 1 0 0")
            if self.grasp == "compliant":
                self._add_grasp_mount(body)
            eef.append(body)
            robot.robot_model.merge_assets(self.part)
        else:
            objects.append(self.part)
        self.model = ManipulationTask(mujoco_arena=arena,
                                      mujoco_robots=[r.robot_model for r in self.robots],
                                      mujoco_objects=objects)
        self.model.root.find("option").set("timestep", str(self.physics_dt))

    def _add_grasp_mount(self, body) -> None:
        """Three slide and three hinge spring-dampers at the grasp point (the compliant grasp).

        Stiffness ``k`` and the finger mass ``m`` that moves with the part (joint armature) come
        from ``grasp_stiffness`` / ``grasp_mass``; the damping is ``2 zeta sqrt(k m)``. The springs
        are integrated explicitly, so ``sqrt(k / m) * physics_dt`` must stay well below 2; the
        defaults give 0.32 (50 Hz, translation) and 0.71 (113 Hz, rotation) at 1 ms.
        """
        g = self.geometry
        zeta = self.grasp_damping_ratio
        grasp_pos = f"0 0 {g.grasp_from_tip:.6g}"  # in the part frame (+z from the tip to the back)
        for kind, (k, mass) in (("slide", (self.grasp_stiffness[0], self.grasp_mass[0])),
                                ("hinge", (self.grasp_stiffness[1], self.grasp_mass[1]))):
            damping = 2.0 * zeta * math.sqrt(k * mass)
            for axis, name in (("1 0 0", "x"), ("0 1 0", "y"), ("0 0 1", "z")):
                body.insert(0, ET.Element("joint", attrib={
                    "name": f"grasp_{kind}_{name}", "type": kind, "axis": axis, "pos": grasp_pos,
                    "stiffness": f"{k:.6g}", "damping": f"{damping:.6g}",
                    "armature": f"{mass:.6g}", "limited": "false"}))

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
        if self.grasp == "fingers":
            part_bits = PART_BITS_FINGERS
        else:
            part_bits = PART_BITS_HELD
            # the hand and finger pads do not touch the part they hold, everything else does
            hand_bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in (
                "gripper0_right_right_gripper", "gripper0_right_leftfinger", "gripper0_right_rightfinger",
                "gripper0_right_finger_joint1_tip", "gripper0_right_finger_joint2_tip")}
            for gid in range(m.ngeom):
                if m.geom_bodyid[gid] in hand_bodies and m.geom_contype[gid] & 1:
                    m.geom_contype[gid], m.geom_conaffinity[gid] = GRIPPER_BITS_HELD
        for gid in self._part_geoms:
            m.geom_contype[gid], m.geom_conaffinity[gid] = part_bits
        for gid in self._rec_geoms:
            m.geom_contype[gid], m.geom_conaffinity[gid] = RECEPTACLE_BITS
        self._grasp_qpos = self._grasp_dof = None
        if self.grasp == "compliant":
            jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"grasp_{k}_{a}")
                    for k in ("slide", "hinge") for a in "xyz"]
            self._grasp_qpos = np.array([m.jnt_qposadr[j] for j in jids])
            self._grasp_dof = np.array([m.jnt_dofadr[j] for j in jids])
        # constant rotation from the F/T sensor frame to the TCP frame (both on the hand)
        mujoco.mj_kinematics(m, self._d)
        R_s = self._d.site_xmat[self._ft_site].reshape(3, 3)
        R_t = self._d.site_xmat[self._tcp_site].reshape(3, 3)
        self._R_tool = R_t.T @ R_s
        self._ft_contiguous = self._t_adr == self._f_adr + 3
        w = self._d.warning  # live views of MuJoCo's bad-value warning counters
        self._warn_refs = (w[mujoco.mjtWarning.mjWARN_BADQACC], w[mujoco.mjtWarning.mjWARN_BADQPOS],
                           w[mujoco.mjtWarning.mjWARN_BADQVEL])
        self._R6_tool = np.zeros((6, 6))
        self._R6_tool[:3, :3] = self._R6_tool[3:, 3:] = self._R_tool
        rng_ = m.jnt_range[[m.dof_jntid[i] for i in self._arm_dof]]
        self._q_mid = rng_.mean(axis=1)
        # |q - mid| <= half range, |qd| <= Panda speed limits (torques: the controller saturates)
        self._joint_lim = np.concatenate([0.5 * (rng_[:, 1] - rng_[:, 0]), PANDA_QD_MAX])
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
        if self.grasp in ("rigid", "compliant"):
            m.body_pos[self._part_body] = self._nominal_part_pos + off_eef
            half = min(0.04, g.handle_width / 2 + 0.0006)
            d.qpos[self._finger_qpos] = [half, -half]
            d.ctrl[self._finger_act] = [half, -half]
            if self._grasp_qpos is not None:
                d.qpos[self._grasp_qpos] = 0.0
                d.qvel[self._grasp_dof] = 0.0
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
        d.xfrc_applied[:] = 0.0
        mujoco.mj_forward(m, d)
        q0 = d.qpos[self._arm_qpos].copy()
        self.controller = TaskSpaceImpedance(
            m, d, self._tcp_site, self._arm_dof, self._arm_qpos, self._arm_act, self.kp, self.kv,
            self.kp_null, q0, stiffness=self.stiffness, damping_ratio=self.damping_ratio,
            max_force=self.max_force, max_torque=self.max_torque, tau_max=PANDA_TAU_MAX,
            dt=self.physics_dt)
        self.sim_diverged = False
        self.stop_reason = None
        self.episode_peak_force = 0.0
        self.last_peak_force = 0.0
        self.episode_peak_ext = np.zeros(6)
        self.episode_peak_ext_norm = 0.0
        self.last_peak_ext = np.zeros(6)
        self.last_peak_ext_norm = 0.0
        self._warn0 = self._warnings()
        # the receptacle is fixed for the episode: its frame, for the connector force
        self._seat_pos = d.site_xpos[self._seat_site].copy()
        self._seat_RT = d.site_xmat[self._seat_site].reshape(3, 3).T.copy()
        self._seat_axis = tuple(float(x) for x in self._seat_RT[2])
        self._conn_lx = None
        self._conn_on = False
        self._conn_force = 0.0
        self._ext = np.zeros(6)
        if self.grasp == "fingers":  # let the fingers close on the part
            self._run_period(None, n=100, monitor=False)
        self._settle()
        self._ft_bias_update()
        # the filtered wrench the reflex watches starts from the reading at rest
        self._ext = self._raw_wrench()

    def _settle(self) -> None:
        """Put the arm at rest under its controller (holding torques in ``ctrl``, forward dynamics
        recomputed), so that the first observation does not see the arm falling freely."""
        m, d = self._m, self._d
        self.controller.reset()
        self.controller.hold(self.n_substeps * self.physics_dt)
        self.controller.apply(0.0)
        mujoco.mj_forward(m, d)

    def _warnings(self) -> int:
        """How many times MuJoCo met NaN / huge values in qpos, qvel or qacc (and reset the state)."""
        a, b, c = self._warn_refs
        return a.number + b.number + c.number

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

    def _raw_wrench(self) -> np.ndarray:
        """Bias-compensated wrist wrench (6,) in the sensor frame, unfiltered."""
        return self.wrist_ft()

    def ext_wrench(self) -> np.ndarray:
        """The filtered external wrench the reflex watches (6,): tool frame (z = insertion axis),
        force in N and torque (about the wrist sensor's origin) in N m."""
        return self._R6_tool @ self._ext

    def _apply_connector(self) -> None:
        """Mating resistance on the part (between ``mj_step1`` and ``mj_step2``)."""
        d = self._d
        rel = self._seat_RT @ (d.site_xpos[self._tip_site] - self._seat_pos)
        lx = float(rel[2])
        g = self.geometry
        conn = self._connector
        prev = self._conn_lx
        self._conn_lx = lx
        if (prev is None or lx > conn.u_max or lx < 0.0 or abs(rel[0]) > g.cavity_width / 2
                or abs(rel[1]) > g.cavity_height / 2):
            if self._conn_on:
                d.xfrc_applied[self._part_body] = 0.0
                self._conn_on = False
                self._conn_force = 0.0
            return
        f = conn.force(lx, (prev - lx) / self.physics_dt)
        self._conn_force = f
        ax, ay, az = self._seat_axis
        fx, fy, fz = ax * f, ay * f, az * f  # along the receptacle axis (+ = out of the mouth)
        tip, com = d.site_xpos[self._tip_site], d.xipos[self._part_body]
        rx, ry, rz = tip[0] - com[0], tip[1] - com[1], tip[2] - com[2]
        # the force acts at the tip: its moment about the part's centre of mass (r x f)
        d.xfrc_applied[self._part_body] = (fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx)
        self._conn_on = True

    def period_goal(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The goal pose (TCP position, quaternion) of a control period whose action is ``action``:
        the increments scaled by ``action_scale`` from the TCP's pose now, the rotation about a
        world axis."""
        pos, quat = self.controller.site_pose()
        pos_goal = pos + action[:3] * self.action_scale[0]
        dq = np.zeros(4)
        mujoco.mju_axisAngle2Quat(dq, _unit(action[3:]), np.linalg.norm(action[3:]) * self.action_scale[1])
        quat_goal = np.zeros(4)
        mujoco.mju_mulQuat(quat_goal, dq, quat)
        return pos_goal, quat_goal

    def _run_period(self, action: np.ndarray | None, n: int | None = None,
                    monitor: bool = True) -> str | None:
        """Simulate one control period; returns the stop reason (and stops there) or ``None``."""
        m, d = self._m, self._d
        ctrl = self.controller
        n = self.n_substeps if n is None else n
        period = n * self.physics_dt
        if action is None:
            ctrl.hold(period)
        else:
            ctrl.begin_period(*self.period_goal(action), period)
        self._ft_bias_update()
        fa, ta = self._f_adr, self._t_adr
        bias = np.concatenate([self._f_bias, self._t_bias])
        contiguous = self._ft_contiguous
        sd = d.sensordata
        peak = 0.0
        ext = self._ext
        alpha = 1.0 - math.exp(-2.0 * math.pi * self.reflex_filter_hz * self.physics_dt)
        R6 = self._R6_tool
        wt = np.zeros(6)
        limit = self.force_limit if monitor else None
        norm_limit = limit is not None and len(limit) == 1
        lim2 = float(limit[0]) ** 2 if norm_limit else 0.0
        nl = 0 if limit is None else len(limit)
        check_joints = monitor and self.joint_limits
        # the connector acts only near the receptacle: skip it for periods that start far above
        conn = self._connector
        if conn is not None:
            lx0 = float(self._seat_RT[2] @ (d.site_xpos[self._tip_site] - self._seat_pos))
            if lx0 > conn.u_max + 0.03:
                conn = None
                if self._conn_on:
                    d.xfrc_applied[self._part_body] = 0.0
                    self._conn_on = False
                    self._conn_force = 0.0
                self._conn_lx = None
        peak_ext = np.zeros(6)
        peak_ext_norm = 0.0
        qsl, dsl = ctrl.qpos, ctrl.dof
        jbuf = np.zeros(14)
        jlim = self._joint_lim
        q_mid = self._q_mid
        max_qvel = self.max_qvel
        wa, wb, wc = self._warn_refs
        warn0 = self._warn0
        step1, step2, apply = mujoco.mj_step1, mujoco.mj_step2, ctrl.apply
        inv = 1.0 / n
        rec = self.substep_log
        reason = None
        for k in range(n):
            step1(m, d)
            apply((k + 1) * inv)
            if conn is not None:
                self._apply_connector()
            step2(m, d)
            w = (sd[fa:fa + 6] if contiguous else np.concatenate([sd[fa:fa + 3], sd[ta:ta + 3]])) - bias
            f2 = float(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            if f2 > peak:
                peak = f2
            ext += alpha * (w - ext)
            if monitor:
                # numerical health first (a NaN would fail every limit below): MuJoCo resets the
                # state (and the clock) when it meets NaN / huge values, silently but for a warning
                if wa.number + wb.number + wc.number > warn0 or not np.abs(d.qvel).max() <= max_qvel:
                    reason = "diverged"
                else:
                    np.matmul(R6, ext, out=wt)
                    fn = float(wt[0] * wt[0] + wt[1] * wt[1] + wt[2] * wt[2])
                    if fn > peak_ext_norm:
                        peak_ext_norm = fn
                    np.abs(wt, out=wt)
                    np.maximum(peak_ext, wt, out=peak_ext)
                    if check_joints:  # the arm's own limits first: they are the cause
                        np.subtract(d.qpos[qsl], q_mid, out=jbuf[:7])
                        jbuf[7:] = d.qvel[dsl]
                        np.abs(jbuf, out=jbuf)
                        if (jbuf > jlim).any():
                            reason = "joint_position" if (jbuf[:7] > jlim[:7]).any() else "joint_velocity"
                    if reason is None:
                        if norm_limit:
                            if fn > lim2:
                                reason = "reflex"
                        elif nl and (wt[:nl] > limit).any():
                            reason = "reflex"
            if rec is not None:
                ftool = R6[:3, :3] @ ext[:3]
                rec.append((d.time, *w[:3], self.contact_force(), *ftool, self._conn_force))
            if reason is not None:
                break
        self.last_peak_force = math.sqrt(peak)
        self.last_peak_ext = peak_ext
        self.last_peak_ext_norm = math.sqrt(peak_ext_norm)
        return reason

    def _check_diverged(self) -> bool:
        d = self._d
        if self._warnings() > self._warn0:
            return True
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return True
        return bool(np.max(np.abs(d.qvel)) > self.max_qvel)

    def step_physics(self, action, success_fn=None) -> tuple[float, bool, dict]:
        """Advance one control period without computing robosuite observables.

        Args:
            action: (6,) in [-1, 1] (clipped).
            success_fn: optional ``f(state) -> bool`` replacing the geometric success test
                (the vision detector); the reward and termination then follow it.

        Returns ``(reward, done, info)``; ``info`` has ``success``, ``geometric_success``,
        ``sim_diverged``, ``reflex``, ``stop_reason`` (``None`` or one of
        :data:`STOP_REASONS`), ``reward_case``, ``peak_force`` (raw wrist force, max over the
        substeps), ``ext_force`` (the filtered tool-frame wrench the reflex watches, now),
        ``peak_ext_force`` (its per-axis maxima over the substeps), ``peak_ext_force_norm``,
        ``force_limit`` and the :class:`InsertionState` fields. A stopped episode is done and
        pays ``stop_penalty``; on a reflex stop ``ext_force`` / ``peak_ext_force`` hold the
        values that tripped it.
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
        reason = self.stop_reason or self._run_period(a)
        self.cur_time += self.control_timestep
        if reason is None and self._check_diverged():
            reason = "diverged"
        info: dict = {"sim_diverged": reason == "diverged", "reflex": reason == "reflex",
                      "stop_reason": reason,
                      "force_limit": None if self.force_limit is None else self.force_limit.tolist()}
        if reason == "diverged":
            self.sim_diverged = True
            self.stop_reason = reason
            info.update(success=False, geometric_success=False, reward_case="diverged",
                        peak_force=float("nan"), peak_ext_force=[float("nan")] * 6,
                        peak_ext_force_norm=float("nan"), ext_force=[float("nan")] * 6)
            self.done = True
            return float(self.stop_penalty), True, info
        st = self.insertion_state()
        self.episode_peak_force = max(self.episode_peak_force, self.last_peak_force)
        np.maximum(self.episode_peak_ext, self.last_peak_ext, out=self.episode_peak_ext)
        self.episode_peak_ext_norm = max(self.episode_peak_ext_norm, self.last_peak_ext_norm)
        info.update(peak_force=self.last_peak_force, peak_ext_force=self.last_peak_ext.tolist(),
                    peak_ext_force_norm=self.last_peak_ext_norm, ext_force=self.ext_wrench().tolist(),
                    **{k: v for k, v in st.__dict__.items() if k != "success"})
        if reason is not None:  # reflex or a joint limit: the arm stopped, the episode failed
            self.stop_reason = reason
            info.update(success=False, geometric_success=st.success, reward_case=reason)
            self.done = True
            return float(self.stop_penalty), True, info
        success = bool(st.success if success_fn is None else success_fn(st))
        reward, case = self.reward_from_state(st, success)
        info.update(success=success, geometric_success=st.success, reward_case=case)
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
