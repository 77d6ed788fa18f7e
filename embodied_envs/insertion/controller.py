"""Task-space impedance controller evaluated at every physics substep.

For a tool-centre-point (TCP) site with Jacobian ``J`` (6 x 7, arm joints only), arm inertia
``M`` and task-space inertia ``Lambda = (J M^-1 J^T)^-1``, the joint torque is

    tau = J^T Lambda [ K_p (X_d - X) - K_v (V - V_d) ] + tau_bias + N^T tau_null

with ``X_d`` the setpoint, ``V_d`` its rate, ``tau_bias`` MuJoCo's gravity/Coriolis term
(``qfrc_bias``) and ``N`` the dynamically consistent null-space projector that keeps the elbow
near its initial posture. Orientation errors are rotation vectors. ``K_p`` is in 1/s^2 and
``K_v`` in 1/s (the task-space inertia turns them into N/m and N s/m), as in the paper.

The setpoint moves linearly (position) and by slerp (orientation) from the pose at the start of
the control period to the goal over the whole period, so ``V_d`` is constant within a period.

Everything is computed from ``mujoco`` data directly (``mj_jacSite``, ``mj_solveM`` with the
full inertia including the fingers, a 6x6 Cholesky for ``Lambda``) to keep the
1 kHz loop cheap; the caller runs ``mj_step1`` / :meth:`apply` / ``mj_step2``.
"""

from __future__ import annotations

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
        kp: (6,) stiffness, position then rotation, 1/s^2.
        kv: (6,) damping, 1/s.
        kp_null: null-space posture stiffness (1/s^2, joint space).
        q_null: posture the null-space term pulls towards.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, site_id: int,
                 dof_ids: np.ndarray, qpos_ids: np.ndarray, actuator_ids: np.ndarray,
                 kp: np.ndarray, kv: np.ndarray, kp_null: float, q_null: np.ndarray) -> None:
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
        self.kp = np.asarray(kp, dtype=float).reshape(6)
        self.kv = np.asarray(kv, dtype=float).reshape(6)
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
        # period state
        self._p0 = np.zeros(3)
        self._dp = np.zeros(3)
        self._q0 = np.array([1.0, 0, 0, 0])
        self._w = np.zeros(3)
        self._w_local = np.zeros(3)
        self._period = 1.0
        self._vd = np.zeros(6)
        self._continuous = False
        self.restart_tol = 0.005

    # ------------------------------------------------------------------ poses
    def site_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current TCP position (3,) and quaternion (w, x, y, z)."""
        pos = self.d.site_xpos[self.site_id].copy()
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.d.site_xmat[self.site_id])
        return pos, quat

    def begin_period(self, pos_goal: np.ndarray, quat_goal: np.ndarray, period: float) -> None:
        """Start a control period that moves the setpoint to the goal.

        The setpoint starts where the previous period's setpoint ended, so it is continuous
        across periods (restarting it at the measured pose would step the tracking error at
        every period boundary, a force spike every 50 ms in contact); after :meth:`reset` or
        if the TCP is more than ``restart_tol`` away from it, it restarts at the measured pose.
        """
        p_meas, q_meas = self.site_pose()
        p0, q0 = p_meas, q_meas
        if self._continuous:
            p_end = self._p0 + self._dp
            q_end = self._q0.copy()
            mujoco.mju_quatIntegrate(q_end, self._w_local, 1.0)
            if np.linalg.norm(p_end - p_meas) < self.restart_tol:
                p0, q0 = p_end, q_end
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
        """Forget the previous setpoint (the next period starts at the measured pose)."""
        self._continuous = False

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
        # A = J M^-1 J^T with the full (arm + gripper) inertia, Lambda = A^-1 via Cholesky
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
        err = self._err
        err[:3] = pos_d - d.site_xpos[self.site_id]
        err[3:] = self._rv
        acc = self.kp * err - self.kv * (vel - self._vd)
        F = self._F
        mujoco.mju_cholSolve(F, A, acc)
        tau = J.T @ F + d.qfrc_bias[dof]
        # null space posture, dynamically consistent: tau_n - J^T Lambda J M^-1 tau_n
        tn = self._tn
        tn[0, dof] = self.kp_null * (self.q_null - d.qpos[self.qpos]) - self.kv_null * qvel
        y = self._y
        mujoco.mj_solveM(m, d, y, tn)
        lw = self._lw
        mujoco.mju_cholSolve(lw, A, J @ y[0, dof])
        tau += tn[0, dof] - J.T @ lw
        d.ctrl[self.act] = tau
