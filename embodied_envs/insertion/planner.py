"""Model-based insertion plan ``a_p`` from a (noisy) estimate of the receptacle pose.

Phases: ``approach`` (move the tip above the estimated mouth and square up) -> ``align`` (settle
a few millimetres above the mouth, aligned) -> ``descend`` (move down into the lead-in) ->
``insert`` (push to the estimated seat). The planner sees what a real cell would: the robot's own
TCP pose (proprioception), the wrist force, and estimates of the receptacle pose and of the grasp
offset (from the handing-over robot). With exact estimates it succeeds; with the default pose
noise it often lands on the rim, which is what residual RL is for.

While inserting, the planner pushes the way a force-limited cell program does: its axial
reference moves down at ``insert_speed`` but never leads the tip by more than ``insert_force /
K`` (``K`` the controller's axial stiffness), so the part follows at that speed where nothing
resists and is pressed with at most ``insert_force`` where the connector's latch / contact
springs do (``insert_force=None``: between the connector's peak mating force and the axial
force limit, see :meth:`InsertionPlanner.insert_force`).

The planner also reports the contact phase: ``0`` free space, ``1`` contact (descend/insert once
the tip is at the estimated mouth or the wrist force exceeds ``contact_force``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

PHASES = ("approach", "align", "descend", "insert")
FREE_SPACE, CONTACT = 0, 1


@dataclass
class PlannerConfig:
    """Planner gains and thresholds (metres, radians, newtons)."""

    approach_height: float = 0.02
    align_height: float = 0.003
    approach_speed: float = 0.01  # m per policy step
    approach_gain: float = 0.3  # approach: at most this share of the remaining distance per step
    align_speed: float = 0.002
    descend_speed: float = 0.001
    insert_speed: float = 0.001
    seat_speed: float = 0.001  # within seat_slow_zone of the estimated seat
    seat_slow_zone: float = 0.003
    press_depth: float = 0.002  # command the tip this far below the estimated seat
    align_pos_tol: float = 0.0003
    align_rot_tol: float = math.radians(0.5)
    approach_pos_tol: float = 0.002
    contact_force: float = 1.0
    lateral_ki: float = 0.3  # per step, on the lateral tip error after the approach
    lateral_i_max: float = 0.002
    insert_force: float | None = None  # N; None: see InsertionPlanner.insert_force
    insert_force_share: float = 0.35  # of the way from the mating force to the axial limit


def _rotvec(R_to: np.ndarray, R_from: np.ndarray) -> np.ndarray:
    """World-frame rotation vector w with exp(w) R_from = R_to."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (R_to @ R_from.T).flatten())
    w = np.zeros(3)
    mujoco.mju_quat2Vel(w, q, 1.0)
    return w


class InsertionPlanner:
    """Planner for one :class:`~embodied_envs.insertion.env.InsertionEnv`.

    Call :meth:`reset` after every env reset and :meth:`act` once per policy step.
    """

    def __init__(self, env, config: PlannerConfig | None = None) -> None:
        self.env = env
        self.cfg = config or PlannerConfig()
        self.phase = "approach"
        self._i_lat = np.zeros(3)

    def insert_force(self) -> float:
        """The axial force (N) the planner presses with at most while inserting.

        ``cfg.insert_force`` if set; otherwise ``F_m + share (F_lim - F_m)`` with ``F_m`` the
        connector's peak mating force and ``F_lim`` the axial force limit (``2 F_m + 5 N`` when
        there is no limit), capped at 95 % of the controller's force bound; without a mating
        resistance, the force of ``press_depth`` on the controller's stiffness.
        """
        env, cfg = self.env, self.cfg
        if cfg.insert_force is not None:
            return float(cfg.insert_force)
        k = self._k_axial()
        fm = float(getattr(env, "latch_force", 0.0) or 0.0)
        if fm <= 0.0:
            return k * cfg.press_depth
        from embodied_envs.insertion.env import axial_force_limit

        lim = axial_force_limit(env.force_limit)
        if not np.isfinite(lim):
            lim = 2.0 * fm + 5.0
        f = fm + cfg.insert_force_share * (lim - fm)
        return float(min(f, 0.95 * env.controller.max_force))

    def _k_axial(self) -> float:
        z = self.R_rec[:, 2] if hasattr(self, "R_rec") else np.array([0.0, 0.0, 1.0])
        k = self.env.controller.effective_stiffness()[:3]
        return float(np.abs(z) @ k)

    def reset(self) -> None:
        """Start a new episode from the env's current estimates."""
        self.phase = "approach"
        self._i_lat = np.zeros(3)
        self._ref = None
        env = self.env
        c, s = math.cos(env.receptacle_yaw_estimate), math.sin(env.receptacle_yaw_estimate)
        self.R_rec = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.seat = env.receptacle_pos_estimate.copy()
        self.off = env.grasp_offset_estimate.copy()
        self.depth = env.geometry.depth
        self._push = self.insert_force() / self._k_axial()

    def _tip_target(self, height_above_mouth: float) -> np.ndarray:
        return self.seat + self.R_rec[:, 2] * (self.depth + height_above_mouth)

    def act(self) -> tuple[np.ndarray, int]:
        """The plan action ``a_p`` (6,) in [-1, 1] and the contact phase for this step."""
        env, cfg = self.env, self.cfg
        d = env._d
        tcp = d.site_xpos[env._tcp_site].copy()
        R = d.site_xmat[env._tcp_site].reshape(3, 3).copy()
        tip_est = tcp + R @ self.off
        force = float(np.linalg.norm(env.wrist_ft()[:3]))
        rot_err = _rotvec(self.R_rec, R)
        # height of the estimated tip above the estimated mouth
        h = float(self.R_rec[:, 2] @ (tip_est - self.seat)) - self.depth

        if self.phase == "approach":
            target, speed = self._tip_target(cfg.approach_height), cfg.approach_speed
            if np.linalg.norm(target - tip_est) < cfg.approach_pos_tol:
                self.phase = "align"
        if self.phase == "align":
            target, speed = self._tip_target(cfg.align_height), cfg.align_speed
            if (np.linalg.norm(target - tip_est) < cfg.align_pos_tol
                    and np.linalg.norm(rot_err) < cfg.align_rot_tol):
                self.phase = "descend"
        if self.phase == "descend":
            target, speed = self._tip_target(-0.001), cfg.descend_speed
            if h < 0.0 or force > cfg.contact_force:
                self.phase = "insert"
        if self.phase == "insert":
            target = self.seat - self.R_rec[:, 2] * cfg.press_depth
            speed = cfg.insert_speed if h + self.depth > cfg.seat_slow_zone else cfg.seat_speed

        tcp_target = target - self.R_rec @ self.off
        dp = tcp_target - tcp
        if self.phase == "insert":
            # lateral: as before; axial: a reference moving down at `speed`, at most `push` ahead
            z = self.R_rec[:, 2]
            hs = h + self.depth  # estimated tip height above the estimated seat
            if self._ref is None:
                self._ref = hs
            self._ref = max(self._ref - speed, -self._push, hs - self._push)
            lat = dp - z * (z @ dp)
            n = float(np.linalg.norm(lat))
            if n > speed:
                lat *= speed / n
            dp = lat + z * (self._ref - hs)
        else:
            n = float(np.linalg.norm(dp))
            if self.phase == "approach":
                # slow down on the way in: the arm (10-18 kg on a bounded 30 N impedance force)
                # cannot stop a 0.2 m/s approach within the last 20 mm
                speed = min(speed, cfg.approach_gain * n)
            if n > speed:
                dp *= speed / n
        # integral action on the lateral error while aligning in free space: joint friction
        # otherwise leaves a steady offset of ~0.1-0.2 mm, as large as the clearance. Frozen
        # (kept, not grown) in contact, so that the lead-in can still centre the part.
        in_contact = self.phase in ("descend", "insert") and (h < 0.0 or force > cfg.contact_force)
        if self.phase != "approach":
            if not in_contact:
                z = self.R_rec[:, 2]
                lat = (tcp_target - tcp) - z * (z @ (tcp_target - tcp))
                self._i_lat = np.clip(self._i_lat + cfg.lateral_ki * lat, -cfg.lateral_i_max,
                                      cfg.lateral_i_max)
            dp = dp + self._i_lat
        a = np.zeros(6)
        a[:3] = dp / env.action_scale[0]
        a[3:] = rot_err / env.action_scale[1]
        a = np.clip(a, -1.0, 1.0)
        contact = CONTACT if in_contact else FREE_SPACE
        return a, contact

    @property
    def phase_index(self) -> int:
        """Index of the current phase in :data:`PHASES`."""
        return PHASES.index(self.phase)
