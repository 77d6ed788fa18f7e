"""Task-space impedance controller evaluated at every physics substep.

For a tool-centre-point (TCP) site with Jacobian ``J`` (6 x 7, arm joints only), arm inertia
``M`` and task-space inertia ``Lambda = (J M^-1 J^T)^-1``, the joint torque is

    tau = J^T F + tau_bias + N^T tau_null

with ``tau_bias`` MuJoCo's gravity/Coriolis term (``qfrc_bias``), ``N`` the dynamically
consistent null-space projector that keeps the elbow near its initial posture, and the
task-space force ``F`` given by one of two laws:

* **stiffness** (default; the law of Franka's Cartesian impedance controller):
  ``F = K (X_d - X) - D (V - V_d)`` with ``K`` in N/m and N m/rad (libfranka's default
  Cartesian impedance is ``K = diag(3000, 3000, 3000, 300, 300, 300)``) and
  ``D = 2 zeta sqrt(K diag(Lambda_0))`` (critical damping for ``zeta = 1`` with the task-space
  inertia ``Lambda_0`` at the episode's start pose). The arm keeps its own inertia (no inertia
  shaping), as on the real robot.
* **kp** (the previous law, kept for comparison): ``F = Lambda [K_p (X_d - X) - K_v (V - V_d)]``
  with ``K_p`` in 1/s^2 and ``K_v`` in 1/s; its stiffness ``Lambda K_p`` depends on the pose
  (about 3000-5500 N/m and 150-2250 N m/rad at the start pose for ``K_p = 300``).

The commanded wrench is bounded: ``|F[:3]| <= max_force`` (N) and ``|F[3:]| <= max_torque``
(N m), whatever the setpoint and its rate do. Orientation errors are rotation vectors.

The arm torque then goes the way libfranka sends a torque command by default
(``Robot::control(..., limit_rate=true, cutoff_frequency=kDefaultCutoffFrequency)``): the part
above gravity/Coriolis compensation is low-pass filtered (first order, 100 Hz) and its rate is
limited to 1000 N m/s (1 N m per 1 ms substep); a torque beyond the joints' limits (the Panda's
87 / 12 N m) is scaled down to fit, keeping the direction of the commanded wrench.
:attr:`TaskSpaceImpedance.tau` is the torque sent.

The setpoint moves linearly (position) and by slerp (orientation) from the end of the previous
period's setpoint to the goal over the whole period, so ``V_d`` is constant within a period and
the setpoint is continuous across periods. It is never restarted at the measured pose (a real
impedance controller follows its motion generator's continuous desired pose; restarting it when
the lag grew gave a 20 Hz sawtooth in commanded force while pushing in contact): the wrench
bound is what limits the force.

Everything is computed from ``mujoco`` data directly (``mj_jacSite``, ``mj_solveM`` with the
full inertia including the fingers and the grasp, a 6x6 Cholesky for ``Lambda``) to keep the
1 kHz loop cheap; the caller runs ``mj_step1`` / :meth:`apply` / ``mj_step2``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np


class TaskSpaceImpedance:
    """Impedance controller for one arm.

    Args:
        model, data: MuJoCo model and data.
        site_id: id of the controlled TCP site.
        dof_ids: velocity indices of the arm joints (contiguous).
        qpos_ids: position indices of the arm joints.
        actuator_ids: indices of the arm's torque actuators (same order).
        kp: (6,) stiffness, position then rotation, 1/s^2 (the ``kp`` law), or ``None``.
        kv: (6,) damping, 1/s (the ``kp`` law).
        kp_null: null-space posture stiffness (1/s^2, joint space).
        q_null: posture the null-space term pulls towards.
        stiffness: (6,) N/m and N m/rad (the ``stiffness`` law); used when ``kp`` is ``None``.
        damping_ratio: ``zeta`` of the ``stiffness`` law.
        max_force: bound of the commanded force's norm (N); ``inf`` = none.
        max_torque: bound of the commanded torque's norm (N m).
        torque_cutoff_hz: cut-off of the first-order filter on the commanded torque (``None``:
            no filter).
        torque_rate_max: bound of the commanded torque's rate (N m/s; ``None``: none).
        tau_max: the joints' torque limits (N m); a command beyond them is scaled down (the
            part above gravity compensation, keeping its direction) to fit, as the motors
            cannot give more; ``None``: no limit.
        dt: the physics step (s), for the filter and the rate limit.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, site_id: int,
                 dof_ids: np.ndarray, qpos_ids: np.ndarray, actuator_ids: np.ndarray,
                 kp: np.ndarray | None, kv: np.ndarray | None, kp_null: float, q_null: np.ndarray,
                 stiffness: np.ndarray | None = None, damping_ratio: float = 1.0,
                 max_force: float = np.inf, max_torque: float = np.inf,
                 torque_cutoff_hz: float | None = 100.0, torque_rate_max: float | None = 1000.0,
                 tau_max: np.ndarray | None = None, dt: float | None = None) -> None:
        self.m, self.d = model, data
        self.site_id = int(site_id)
        dof_ids = np.asarray(dof_ids)
        if not np.all(np.diff(dof_ids) == 1):
            raise ValueError("arm dof ids must be contiguous")
        self.dof = slice(int(dof_ids[0]), int(dof_ids[-1]) + 1)
        self.qpos_ids = np.asarray(qpos_ids)
        qp = self.qpos_ids
        self.qpos = slice(int(qp[0]), int(qp[-1]) + 1) if np.all(np.diff(qp) == 1) else qp
        act = np.asarray(actuator_ids)
        self.act = slice(int(act[0]), int(act[-1]) + 1) if np.all(np.diff(act) == 1) else act
        self.n = len(dof_ids)
        if kp is None and stiffness is None:
            raise ValueError("give kp (1/s^2) or stiffness (N/m, N m/rad)")
        self.law = "kp" if kp is not None else "stiffness"
        self.kp = None if kp is None else np.asarray(kp, dtype=float).reshape(6)
        self.kv = None if kv is None else np.asarray(kv, dtype=float).reshape(6)
        self.stiffness = None if stiffness is None else np.asarray(stiffness, dtype=float).reshape(6)
        self.damping_ratio = float(damping_ratio)
        self.max_force = float(max_force)
        self.max_torque = float(max_torque)
        dt = float(model.opt.timestep if dt is None else dt)
        self._alpha = 1.0 if torque_cutoff_hz is None else 1.0 - math.exp(-2.0 * math.pi * torque_cutoff_hz * dt)
        self._dtau_max = math.inf if torque_rate_max is None else float(torque_rate_max) * dt
        self._tau_user = None  # the last user torque sent (above gravity/Coriolis)
        self.tau_max = None if tau_max is None else np.asarray(tau_max, dtype=float).reshape(-1)
        #: substeps whose torque had to be scaled down to the motors' limits
        self.saturated = 0
        self.kp_null = float(kp_null)
        self.kv_null = 2.0 * np.sqrt(self.kp_null)
        self.q_null = np.asarray(q_null, dtype=float).copy()
        nv = model.nv
        self._jac = np.zeros((6, nv))
        self._M = np.zeros((nv, nv))
        self._quat = np.zeros(4)
        self._qerr = np.zeros(4)
        self._qneg = np.zeros(4)
        self._qd = np.zeros(4)
        self._dq = np.zeros(4)
        self._rv = np.zeros(3)
        self._X = np.zeros((6, nv))
        self._A = np.zeros((6, 6))
        self._F = np.zeros(6)
        self._err = np.zeros(6)
        self._tn = np.zeros((1, nv))
        self._y = np.zeros((1, nv))
        self._lw = np.zeros(6)
        #: the last task-space force F (N, N m; world frame) and joint torque written to ctrl
        self.wrench = np.zeros(6)
        self.tau = np.zeros(self.n)
        # period state
        self._p0 = np.zeros(3)
        self._dp = np.zeros(3)
        self._q0 = np.array([1.0, 0, 0, 0])
        self._w = np.zeros(3)
        self._w_local = np.zeros(3)
        self._period = 1.0
        self._vd = np.zeros(6)
        self._continuous = False
        self.damping = None if self.stiffness is None else self._critical_damping()

    def task_inertia(self) -> np.ndarray:
        """The task-space inertia ``Lambda`` (6, 6) at the current state (needs ``mj_forward``)."""
        m, d = self.m, self.d
        jac = np.zeros((6, m.nv))
        mujoco.mj_jacSite(m, d, jac[:3], jac[3:], self.site_id)
        X = np.zeros((6, m.nv))
        mujoco.mj_solveM(m, d, X, jac)
        return np.linalg.inv(jac[:, self.dof] @ X[:, self.dof].T)

    def _critical_damping(self) -> np.ndarray:
        lam = np.clip(np.diag(self.task_inertia()), 0.0, None)
        return 2.0 * self.damping_ratio * np.sqrt(self.stiffness * lam)

    def effective_stiffness(self) -> np.ndarray:
        """Diagonal of the Cartesian stiffness (N/m, N m/rad) at the current state."""
        if self.law == "stiffness":
            return self.stiffness.copy()
        return np.diag(self.task_inertia()) * self.kp

    # ------------------------------------------------------------------ poses
    def site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current TCP position (3,) and quaternion (w, x, y, z)."""
        pos = self.d.site_xpos[self.site_id].copy()
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.d.site_xmat[self.site_id])
        return pos, quat

    def setpoint(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """The setpoint (position, quaternion) at the fraction ``s`` in [0, 1] of the period."""
        q = self._q0.copy()
        mujoco.mju_quatIntegrate(q, self._w_local, float(s))
        return self._p0 + float(s) * self._dp, q

    def begin_period(self, pos_goal: np.ndarray, quat_goal: np.ndarray, period: float) -> None:
        """Start a control period that moves the setpoint to the goal.

        The setpoint starts where the previous period's setpoint ended, so it is continuous
        across periods (restarting it at the measured pose would step the tracking error at
        every period boundary); after :meth:`reset` it starts at the measured pose.
        """
        if self._continuous:
            p0, q0 = self.setpoint(1.0)
        else:
            p0, q0 = self.site_pose()
        self._continuous = True
        self._p0 = p0
        self._dp = np.asarray(pos_goal, dtype=float) - p0
        self._q0 = q0
        # rotation vector w_local such that quat_goal = q0 * exp(w_local) (local frame), and
        # its world-frame counterpart w (the angular rate of the setpoint times the period)
        mujoco.mju_negQuat(self._qneg, q0)
        mujoco.mju_mulQuat(self._dq, self._qneg, np.asarray(quat_goal, dtype=float))
        mujoco.mju_quat2Vel(self._w_local, self._dq, 1.0)
        mujoco.mju_rotVecQuat(self._w, self._w_local, q0)
        self._period = float(period)
        self._vd = np.concatenate([self._dp, self._w]) / self._period

    def reset(self) -> None:
        """Forget the previous setpoint (the next period starts at the measured pose) and the
        torque filter's state (the next torque is sent unfiltered)."""
        self._continuous = False
        self._tau_user = None

    def hold(self, period: float) -> None:
        """Start a period whose goal is the current pose (hold still)."""
        p, q = self.site_pose()
        self.begin_period(p, q, period)

    # ------------------------------------------------------------------ torque
    def apply(self, s: float) -> None:
        """Write arm torques into ``data.ctrl`` for the fraction ``s`` in (0, 1] of the period.

        Must be called after ``mj_step1`` (positions, velocities, ``qM`` and ``qfrc_bias``
        current) and before ``mj_step2``.
        """
        m, d = self.m, self.d
        dof = self.dof
        jac = self._jac
        mujoco.mj_jacSite(m, d, jac[:3], jac[3:], self.site_id)
        J = jac[:, dof]
        # A = J M^-1 J^T with the full (arm + gripper + grasp) inertia, Lambda = A^-1 via Cholesky
        X = self._X
        mujoco.mj_solveM(m, d, X, jac)
        A = self._A
        np.matmul(J, X[:, dof].T, out=A)
        mujoco.mju_cholFactor(A, 0.0)
        qvel = d.qvel[dof]
        vel = J @ qvel
        # setpoint
        pos_d = self._p0 + s * self._dp
        self._qd[:] = self._q0
        mujoco.mju_quatIntegrate(self._qd, self._w_local, s)
        mujoco.mju_mat2Quat(self._quat, d.site_xmat[self.site_id])
        mujoco.mju_negQuat(self._qneg, self._quat)
        mujoco.mju_mulQuat(self._qerr, self._qd, self._qneg)
        mujoco.mju_quat2Vel(self._rv, self._qerr, 1.0)
        #: the setpoint this substep used (position, quaternion buffer), for inspection
        self.last_setpoint = (pos_d, self._qd)
        err = self._err
        err[:3] = pos_d - d.site_xpos[self.site_id]
        err[3:] = self._rv
        F = self._F
        if self.law == "stiffness":
            np.subtract(self.stiffness * err, self.damping * (vel - self._vd), out=F)
        else:
            acc = self.kp * err - self.kv * (vel - self._vd)
            mujoco.mju_cholSolve(F, A, acc)
        # bounded commanded wrench: whatever the setpoint does, no more than max_force / max_torque
        fn = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        if fn > self.max_force:
            F[:3] *= self.max_force / fn
        tn_ = math.sqrt(F[3] * F[3] + F[4] * F[4] + F[5] * F[5])
        if tn_ > self.max_torque:
            F[3:] *= self.max_torque / tn_
        tau = J.T @ F
        # null space posture, dynamically consistent: tau_n - J^T Lambda J M^-1 tau_n
        tn = self._tn
        tn[0, dof] = self.kp_null * (self.q_null - d.qpos[self.qpos]) - self.kv_null * qvel
        y = self._y
        mujoco.mj_solveM(m, d, y, tn)
        lw = self._lw
        mujoco.mju_cholSolve(lw, A, J @ y[0, dof])
        tau += tn[0, dof] - J.T @ lw
        # libfranka's default command path: low-pass, then rate limit, on the user torque
        prev = self._tau_user
        if prev is not None:
            dtau = self._alpha * (tau - prev)
            dmax = self._dtau_max
            if dtau.max() > dmax or dtau.min() < -dmax:
                np.minimum(dtau, dmax, out=dtau)
                np.maximum(dtau, -dmax, out=dtau)
            tau = prev + dtau
        bias = d.qfrc_bias[dof]
        total = tau + bias
        tmax = self.tau_max
        if tmax is not None and ((total > tmax).any() or (total < -tmax).any()):
            # the motors' torque limits: scale the user torque (keeping the wrench's direction)
            # down to the largest share that fits beside gravity/Coriolis compensation
            with np.errstate(divide="ignore", invalid="ignore"):
                room = np.where(tau > 0, (tmax - bias) / tau, (-tmax - bias) / tau)
            share = float(np.clip(np.nanmin(np.where(np.isfinite(room), room, np.inf)), 0.0, 1.0))
            tau = tau * share
            total = tau + bias
            self.saturated += 1
        self._tau_user = tau
        self.wrench = F
        self.tau = total
        d.ctrl[self.act] = total
