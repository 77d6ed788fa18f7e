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


def probe(task: str, betas: list[float], episodes: int, seed: int) -> list[dict]:
    """One row per beta: success, reflex stops and peak filtered force of the oracle residual."""
    import gymnasium as gym

    import embodied_envs  # noqa: F401  (registers the env ids)
    from embodied_algos.evaluation import quantiles
    from embodied_algos.residual_sac.blending import BetaSchedule, blend
    from embodied_algos.residual_sac.evaluation import wilson_interval

    env = gym.make(f"embodied_envs/{task}InsertionState-v0")
    plan, exact = env.unwrapped.planner, _exact_planner(env.unwrapped.sim)
    rows = []
    try:
        for beta in betas:
            schedule = BetaSchedule.from_args("phase", 0.0, beta)
            outcomes = []
            for k in range(episodes):
                obs, _ = env.reset(seed=seed + k)
                exact.reset()
                done, peak, info = False, 0.0, {}
                while not done:
                    if plan.phase in CONTACT_PHASES and exact.phase not in CONTACT_PHASES:
                        # follow the env's planner into contact: an exact planner still aligning
                        # would pull the part sideways out of the lead-in and trip the reflex
                        exact.phase = plan.phase
                    a_exact = exact.expert_act()
                    a_p = np.asarray(obs["plan_action"], dtype=np.float64)
                    a_t = np.clip((a_exact - (1.0 - beta) * a_p) / beta, -1.0, 1.0) if beta > 0 else a_p
                    obs, _, term, trunc, info = env.step(blend(obs, a_t, schedule))
                    pe = float(info.get("peak_ext_force_norm", np.nan))
                    peak = max(peak, pe) if np.isfinite(pe) else peak
                    done = term or trunc
                outcomes.append({"success": bool(info.get("is_success", False)),
                                 "stop_reason": info.get("stop_reason"), "peak_ext_force": peak})
            n_ok = sum(o["success"] for o in outcomes)
            n_reflex = sum(o["stop_reason"] == "reflex" for o in outcomes)
            peaks = [o["peak_ext_force"] for o in outcomes]
            q = quantiles(np.array(peaks))
            rows.append({"task": task, "beta_contact": beta, "episodes": episodes,
                         "success": n_ok / episodes, "success_wilson95": wilson_interval(n_ok, episodes),
                         "reflex": n_reflex / episodes, "peak_ext_force_median": q["median"],
                         "peak_ext_force_p95": q["p95"], "outcomes": outcomes})
            print(f"{task} beta_contact {beta:4.2f}: success {n_ok / episodes:.2f}, reflex stops "
                  f"{n_reflex / episodes:.2f}, peak force median {q['median']:.1f} N", flush=True)
    finally:
        env.close()
    return rows


WHAT = ("planner + expert residual (the exact-pose planner's action, sliding the part off the rim at 2 N, as far "
        "as beta allows) under the default force limits (state mode)")


def main() -> None:
    from random_residual_probe import probe_main

    probe_main(probe, WHAT, [0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0], 20, "insertion_oracle_residual.json")


if __name__ == "__main__":
    main()
