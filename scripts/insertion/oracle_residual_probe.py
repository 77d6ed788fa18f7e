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


class OracleResidual:
    """The executed action of the planner blended with the expert residual: a callable policy for
    :func:`evaluate_insertion`, bound to the env by :meth:`on_reset`."""

    def __init__(self, beta: float) -> None:
        from embodied_algos.residual_sac.blending import BetaSchedule

        self.schedule = BetaSchedule.from_args("phase", 0.0, beta)
        self.env = None

    def on_reset(self, env) -> None:
        self.env = env.unwrapped

    def __call__(self, obs) -> np.ndarray:
        from embodied_algos.residual_sac.blending import blend, residual_for

        a_expert = self.env.expert_action()  # the env's privileged expert (embodied_envs.insertion.expert)
        # with beta 0 the residual is 0 and the blend is the planner's action
        return blend(obs, residual_for(obs, a_expert, self.schedule), self.schedule)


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
