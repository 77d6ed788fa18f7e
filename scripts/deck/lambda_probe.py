"""What each branch of a trained EDPF-BDR swarm contributes: one checkpoint evaluated at several λ.

π_final = Normalize(π_shared + λ·π_indep): λ = 0 is the shared policy alone, a large λ the
individual policies alone, the run's own λ what it executes. Every λ plays the same episodes
(evaluation seed ``--seed``), sampled and greedy, through ``evaluate_deck``; the uniformly random
valid policy is the floor. If π_final scores below π_shared alone, the individual branch costs
success.

    python scripts/deck/lambda_probe.py RUN [--lambdas 0 0.5 trained 3 100] [--episodes 20]
        [--out RUN/lambda_probe.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from embodied_algos.edpf_bdr.trainer import load_run_agent
from embodied_algos.evaluation import evaluate_deck, random_valid_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="an 'embodied train --algo edpf_bdr' run folder")
    parser.add_argument("--lambdas", nargs="+", default=["0", "0.5", "trained", "3", "100"],
                        help="λ values; 'trained' is the run's own λ")  # fmt: skip
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=20_000)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    agent, cfg, trained_lam, env_kwargs = load_run_agent(args.run)
    rows = []
    floor = evaluate_deck(random_valid_policy(0), env_kwargs, n_episodes=args.episodes, seed=args.seed)["metrics"]
    print(f"random valid policy: success {floor['success_rate']['mean']:.3f}, collisions {floor['collisions']['mean']:.1f}")
    for text in args.lambdas:
        lam = trained_lam if text == "trained" else float(text)
        for greedy in (False, True):
            policy = agent.policy(lam, greedy=greedy, generator=torch.Generator().manual_seed(0))
            m = evaluate_deck(policy, env_kwargs, n_episodes=args.episodes, seed=args.seed)["metrics"]
            row = {"lambda": lam, "label": text, "mode": "greedy" if greedy else "sampled",
                   "success_rate": m["success_rate"], "collisions": m["collisions"]}  # fmt: skip
            rows.append(row)
            print(f"λ {lam:7.3f} ({text:>7}) {row['mode']:>7}: success {m['success_rate']['mean']:.3f} "
                  f"[{m['success_rate']['ci95_low']:.3f}, {m['success_rate']['ci95_high']:.3f}], "
                  f"collisions {m['collisions']['mean']:.1f}", flush=True)  # fmt: skip
    out = args.out or args.run / "lambda_probe.json"
    out.write_text(json.dumps({"run": str(args.run), "trained_lambda": trained_lam, "episodes": args.episodes,
                               "seed": args.seed, "random": {k: floor[k] for k in ("success_rate", "collisions")},
                               "rows": rows}, indent=2))  # fmt: skip
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
