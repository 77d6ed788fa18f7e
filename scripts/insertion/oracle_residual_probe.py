"""What a perfect residual can reach at each contact weight: the ceiling a trained ResidualSAC runs into.

    python scripts/insertion/oracle_residual_probe.py [--tasks RJ45 SFP] [--betas 0 0.1 0.2 0.3 0.5 0.7 1]
                                                      [--episodes 20] [--seed 1000]

The executed action is the residual blend ``(1 - beta) a_p + beta a_t`` (phase schedule, ``beta = 0``
in free space) of the env's planner ``a_p``, which works from the noisy receptacle-pose and grasp
estimates, and an *oracle* residual ``a_t``: the action that would turn the blend into what the same
planner does with the exact pose, ``a_t = clip((a_exact - (1 - beta) a_p) / beta, -1, 1)``. A policy
can only move the blend as far as ``beta`` times the action box allows: with ``beta = 0.1`` a full
residual shifts the steady lateral target by ~1.1 mm (the planner pulls back with 0.9 of its gain of
one unit per ``action_scale`` = 10 mm), while the default estimate is off by ~1.9 mm (median). So
this probe gives, per task and beta, the success rate no learned residual can beat. Written to
``benchmarks/results/insertion_oracle_residual.json`` with the reflex-stop rate and peak forces.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

#: the planner phases in which the part may touch the receptacle
CONTACT_PHASES = ("descend", "insert")


def _exact_planner(sim):
    """A second planner on ``sim`` that is reset from the true receptacle pose and grasp offset.

    Its lateral integrator is off: while the env's planner drives in free space the exact one sees a
    lateral error it cannot remove, and an integrator would wind up to its 2 mm bound and push the
    part sideways into the rim at the first contact step.
    """
    from embodied_envs.insertion.planner import InsertionPlanner, PlannerConfig

    class ExactPosePlanner(InsertionPlanner):
        def reset(self) -> None:
            super().reset()
            c, s = np.cos(sim.receptacle_yaw), np.sin(sim.receptacle_yaw)
            self.R_rec = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            self.seat = sim.receptacle_pos.copy()
            self.off = sim.grasp_offset.copy()
            self._push = self.insert_force() / self._k_axial()

        def expert_act(self, light_force: float = 2.0, max_lateral: float = 0.0015,
                       aligned_tol: float = 0.00025) -> np.ndarray:
            """The exact-pose action, except while the tip sits on the rim beside the mouth: then
            slide it sideways onto the mouth (at most ``max_lateral`` m a step) pressing only
            ``light_force`` N, instead of pushing down where friction holds it."""
            a = self.act()[0]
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

    return ExactPosePlanner(sim, PlannerConfig(lateral_ki=0.0))


class OracleResidual:
    """The executed action of the planner blended with the expert residual: a callable policy for
    :func:`evaluate_insertion`, bound to the env's simulator by :meth:`on_reset`."""

    def __init__(self, beta: float) -> None:
        from embodied_algos.residual_sac.blending import BetaSchedule

        self.beta, self.schedule = beta, BetaSchedule.from_args("phase", 0.0, beta)
        self.plan = self.exact = None

    def on_reset(self, env) -> None:
        if self.exact is None:
            self.plan, self.exact = env.unwrapped.planner, _exact_planner(env.unwrapped.sim)
        self.exact.reset()

    def __call__(self, obs) -> np.ndarray:
        from embodied_algos.residual_sac.blending import blend

        if self.plan.phase in CONTACT_PHASES and self.exact.phase not in CONTACT_PHASES:
            # follow the env's planner into contact: an exact planner still aligning would pull
            # the part sideways out of the lead-in and trip the reflex
            self.exact.phase = self.plan.phase
        a_exact = self.exact.expert_act()
        a_p = np.asarray(obs["plan_action"], dtype=np.float64)
        beta = self.beta
        a_t = np.clip((a_exact - (1.0 - beta) * a_p) / beta, -1.0, 1.0) if beta > 0 else a_p
        return blend(obs, a_t, self.schedule)


def probe(task: str, betas: list[float], episodes: int, seed: int) -> list[dict]:
    """One row per beta: success, reflex stops and peak filtered force of the oracle residual."""
    from embodied_algos.residual_sac.evaluation import evaluate_insertion

    rows = []
    for beta in betas:
        policy = OracleResidual(beta)
        result = evaluate_insertion(policy, f"embodied_envs/{task}InsertionState-v0", n_episodes=episodes,
                                    seed=seed, algo=f"planner + expert residual, beta {beta}", progress=False,
                                    on_reset=policy.on_reset)
        m, eps = result["metrics"], result["episodes"]
        rows.append({"task": task, "beta_contact": beta, "episodes": episodes, "success": m["success"]["mean"],
                     "success_wilson95": [m["success"]["wilson95_low"], m["success"]["wilson95_high"]],
                     "reflex": m["reflex"]["mean"], "peak_ext_force_median": m["peak_ext_force"]["median"],
                     "peak_ext_force_p95": m["peak_ext_force"]["p95"],
                     "outcomes": [{"success": bool(e["success"]), "stop_reason": e["stop_reason"],
                                   "peak_ext_force": e["peak_ext_force"]} for e in eps]})
        print(f"{task} beta_contact {beta:4.2f}: success {m['success']['mean']:.2f}, reflex stops "
              f"{m['reflex']['mean']:.2f}, peak force median {m['peak_ext_force']['median']:.1f} N", flush=True)
    return rows


WHAT = ("planner + expert residual (the exact-pose planner's action, sliding the part off the rim at 2 N, as far "
        "as beta allows) under the default force limits (state mode)")


def main() -> None:
    from random_residual_probe import probe_main

    probe_main(probe, WHAT, [0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0], 20, "insertion_oracle_residual.json")


if __name__ == "__main__":
    main()
