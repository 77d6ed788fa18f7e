"""How much exploration the force limit leaves a residual policy: the planner plus a uniformly random
residual ``a_t`` at several contact weights ``beta_contact`` (phase schedule, 0 in free space).

    python scripts/insertion/random_residual_probe.py [--tasks RJ45 SFP] [--betas 0 0.1 0.2 0.35 0.5 0.7]
                                                      [--episodes 12] [--seed 1000]

Per task and beta: success and reflex-stop rate over the same seeded episodes (episode ``k`` is reset
with ``seed + k``; the residual's own generator is seeded per beta, so every beta sees the same draws),
written to ``benchmarks/results/insertion_random_residual.json``. An untrained SAC actor explores
roughly like this residual (its initial actions are spread over the whole box), so a beta at which
every episode ends in a reflex stop is one at which early training sees nothing but stops.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_io import write_json  # noqa: E402


def probe(task: str, betas: list[float], episodes: int, seed: int) -> list[dict]:
    """One row per beta: :func:`evaluate_insertion` of the planner blended with a random residual."""
    from embodied_algos.residual_sac.blending import BetaSchedule, blend
    from embodied_algos.residual_sac.evaluation import evaluate_insertion, wilson_interval

    rows = []
    for beta in betas:
        schedule = BetaSchedule.from_args("phase", 0.0, beta)
        rng = np.random.default_rng(seed)

        def policy(obs, schedule=schedule, rng=rng):
            return blend(obs, rng.uniform(-1.0, 1.0, 6), schedule)

        result = evaluate_insertion(policy, f"embodied_envs/{task}InsertionState-v0", n_episodes=episodes,
                                    seed=seed, algo=f"planner + random residual, beta {beta}", progress=False)
        m, eps = result["metrics"], result["episodes"]
        n_reflex = int(sum(e["reflex"] for e in eps))
        rows.append({"task": task, "beta_contact": beta, "episodes": episodes,
                     "success": m["success"]["mean"],
                     "success_wilson95": [m["success"]["wilson95_low"], m["success"]["wilson95_high"]],
                     "reflex": m["reflex"]["mean"], "reflex_wilson95": wilson_interval(n_reflex, episodes),
                     "outcomes": [{"success": bool(e["success"]), "stop_reason": e["stop_reason"],
                                   "steps": int(e["steps"])} for e in eps]})
        print(f"{task} beta_contact {beta:4.2f}: success {m['success']['mean']:.2f}, "
              f"reflex stops {m['reflex']['mean']:.2f}", flush=True)
    return rows


def probe_main(probe_fn, what: str, default_betas: list[float], default_episodes: int, out_name: str) -> None:
    """The command line shared by the residual probes: tasks, betas, episodes, seed -> one JSON.

    ``probe_fn(task, betas, episodes, seed)`` returns the rows of one task."""
    ap = argparse.ArgumentParser(description=sys.modules["__main__"].__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["RJ45", "SFP"], choices=("RJ45", "SFP"))
    ap.add_argument("--betas", nargs="+", type=float, default=default_betas)
    ap.add_argument("--episodes", type=int, default=default_episodes)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / out_name))
    args = ap.parse_args()
    if args.episodes < 1 or not all(0.0 <= b <= 1.0 for b in args.betas):
        ap.error("--episodes must be >= 1 and every --betas value in [0, 1]")
    rows = [r for task in args.tasks for r in probe_fn(task, args.betas, args.episodes, args.seed)]
    script = Path(sys.argv[0]).name
    write_json({"what": what, "command": f"python scripts/insertion/{script} " + " ".join(sys.argv[1:]),
                "rows": rows}, args.out)


def main() -> None:
    probe_main(probe, "planner + uniformly random residual under the default force limits (state mode)",
               [0.0, 0.1, 0.2, 0.35, 0.5, 0.7], 12, "insertion_random_residual.json")


if __name__ == "__main__":
    main()
