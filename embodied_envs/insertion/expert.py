"""The privileged insertion expert: the planner as it would act with the exact pose.

The env's :class:`~embodied_envs.insertion.planner.InsertionPlanner` works from noisy estimates of
the receptacle pose and the grasp offset (~1.9 mm off, median), so it often lands the part on the
rim beside the mouth and then presses it down there. The expert is a second planner on the same
simulator, reset from the true receptacle pose and grasp offset, with one change in contact: while
the tip sits on the rim it slides the part sideways onto the mouth at a light push (2 N) instead
of pressing down where friction holds it. It reads the simulator's truth, so no real cell has it;
it serves as the ceiling a learned residual runs into
(``scripts/insertion/oracle_residual_probe.py``) and as the source of warm-up transitions for
:class:`~embodied_algos.residual_sac.ResidualSAC` (``warmup="expert"``).
"""

from __future__ import annotations

import numpy as np

from embodied_envs.insertion.planner import InsertionPlanner, PlannerConfig

#: the planner phases in which the part may touch the receptacle
CONTACT_PHASES = ("descend", "insert")


class ExactPosePlanner(InsertionPlanner):
    """An :class:`InsertionPlanner` reset from the true receptacle pose and grasp offset.

    Its lateral integrator is off: while the env's planner drives in free space the exact one sees a
    lateral error it cannot remove, and an integrator would wind up to its bound and push the part
    sideways into the rim at the first contact step.
    """

    def __init__(self, sim) -> None:
        super().__init__(sim, PlannerConfig(lateral_ki=0.0))

    def reset(self) -> None:
        """Start from the simulator's true receptacle pose and grasp offset."""
        super().reset()
        sim = self.env
        c, s = np.cos(sim.receptacle_yaw), np.sin(sim.receptacle_yaw)
        self.R_rec = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.seat = sim.receptacle_pos.copy()
        self.off = sim.grasp_offset.copy()
        self._push = self.insert_force() / self._k_axial()

    def expert_act(self, light_force: float = 2.0, max_lateral: float = 0.0015,
                   aligned_tol: float = 0.00025) -> np.ndarray:
        """The exact-pose action ``(6,)``, except while the tip sits on the rim beside the mouth:
        then slide it onto the mouth (at most ``max_lateral`` m a step) pressing only
        ``light_force`` N. Advances the planner by one step."""
        a = self.act()[0]
        sim = self.env
        d = sim._d
        tip = d.site_xpos[sim._tcp_site] + d.site_xmat[sim._tcp_site].reshape(3, 3) @ self.off
        rel = self.R_rec.T @ (tip - self.seat)
        above_mouth = rel[2] - self.depth > -0.0005
        lateral = np.array([rel[0], rel[1], 0.0])
        n = float(np.linalg.norm(lateral))
        if self.phase in CONTACT_PHASES and above_mouth and n > aligned_tol:
            step = -lateral * min(1.0, max_lateral / n)
            step[2] = -light_force / self._k_axial()
            a[:3] = np.clip(self.R_rec @ step / sim.action_scale[0], -1.0, 1.0)
        return a


class InsertionExpert:
    """The expert's executed action for an :class:`~embodied_envs.insertion.gym_env.InsertionGymEnv`.

    Call :meth:`reset` after every env reset and :meth:`action` once per step, before the step.
    """

    def __init__(self, env) -> None:
        self.env = env
        self.exact = ExactPosePlanner(env.sim)

    def reset(self) -> None:
        """Start a new episode from the simulator's truth."""
        self.exact.reset()

    def action(self) -> np.ndarray:
        """The action ``(6,)`` in [-1, 1] the expert would execute now."""
        if self.env.planner.phase in CONTACT_PHASES and self.exact.phase not in CONTACT_PHASES:
            # follow the env's planner into contact: an exact planner still aligning would pull
            # the part sideways out of the lead-in and trip the reflex
            self.exact.phase = self.env.planner.phase
        return self.exact.expert_act()
