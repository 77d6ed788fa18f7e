"""How well an actor can imitate the privileged expert, with the raw pose or the symlog pose.

    python scripts/insertion/expert_clone_probe.py [--tasks RJ45 SFP] [--beta 0.3] [--warmup 5000]
                                                   [--bc-steps 2000] [--episodes 30]

Per task and pose input (``pose_units`` None, the raw metres and radians, or ``(0.001, 0.01)``,
the symlog in millimetres and centiradians): a ResidualSAC actor (``zoo_configs/residual_sac_limited.yml``,
with ``--beta``, ``--warmup`` and ``--bc-steps`` in place of its own values) collects ``--warmup`` steps
from the env's privileged expert (``warmup="expert"``), clones them for ``--bc-steps`` Adam steps
(``bc_steps``) and is evaluated, before any SAC update, on ``--episodes`` seeded episodes (seeds
100,000 and up, as the learning benchmark's evaluations). Success, reflex stops and the cloning loss
go to ``benchmarks/results/insertion_expert_clone.json``. An actor that cannot imitate the expert
from its own observations cannot learn to act like it either: the gap between the two rows is what
the input representation costs.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

POSE_INPUTS = {"raw": None, "symlog mm/crad": (0.001, 0.01)}
ENV_KWARGS = {"reward_config": {"discount": 0.98}}


def clone_row(task: str, pose_units, beta: float, warmup: int, bc_steps: int, episodes: int, seed: int) -> dict:
    """Warm up from the expert, clone, evaluate; one result row."""
    import gymnasium as gym
    import torch

    import embodied_envs  # noqa: F401  (registers the ids)
    from embodied_algos import ZOO_CONFIGS
    from embodied_algos.residual_sac import ResidualSAC
    from embodied_algos.residual_sac.evaluation import evaluate_insertion
    from embodied_algos.zoo import check_zoo_config, evaluated_yaml_value

    torch.set_num_threads(1)
    env_id = f"embodied_envs/{task}InsertionState-v0"
    conf = ZOO_CONFIGS / "residual_sac_limited.yml"
    section = check_zoo_config(conf, "residual_sac", env_id,
                               {"beta_contact": beta, "learning_starts": warmup, "bc_steps": bc_steps})
    section.pop("n_timesteps", None)  # a training budget, not a constructor argument
    policy_kwargs = evaluated_yaml_value(f"{conf} [{env_id}]", "policy_kwargs", section.pop("policy_kwargs"))
    policy_kwargs["features_extractor_kwargs"]["pose_units"] = pose_units
    model = ResidualSAC(section.pop("policy"), gym.make(env_id, **ENV_KWARGS), seed=seed, policy_kwargs=policy_kwargs,
                        **section)
    model.learn(warmup + 1)  # the first update clones (and is the only SAC update made)
    result = evaluate_insertion(model, env_id, env_kwargs=ENV_KWARGS, n_episodes=episodes, progress=False,
                                algo=f"expert clone, pose {pose_units}")
    m = result["metrics"]
    return {"task": task, "pose_units": pose_units, "beta_contact": beta, "warmup_steps": warmup,
            "bc_steps": bc_steps, "bc_loss": model.logger.name_to_value.get("train/bc_loss"),
            "warmup_success": float(sum(model.ep_success_buffer) / max(1, len(model.ep_success_buffer))),
            "episodes": episodes, "success": m["success"]["mean"],
            "success_wilson95": [m["success"]["wilson95_low"], m["success"]["wilson95_high"]],
            "reflex": m["reflex"]["mean"], "peak_ext_force_median": m["peak_ext_force"]["median"]}


def main() -> None:
    from results_io import write_json

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["RJ45", "SFP"], choices=("RJ45", "SFP"))
    ap.add_argument("--beta", type=float, default=0.3)
    ap.add_argument("--warmup", type=int, default=5000)
    ap.add_argument("--bc-steps", type=int, default=2000)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "insertion_expert_clone.json"))
    args = ap.parse_args()
    rows = []
    for task in args.tasks:
        for name, units in POSE_INPUTS.items():
            row = clone_row(task, units, args.beta, args.warmup, args.bc_steps, args.episodes, args.seed)
            rows.append({"pose_input": name, **row})
            print(f"{task} pose {name:>14}: cloning loss {row['bc_loss']:.5f}, success {row['success']:.2f}, "
                  f"reflex stops {row['reflex']:.2f} (expert warm-up episodes {row['warmup_success']:.2f})", flush=True)
    write_json({"what": "actor cloned from the privileged expert's warm-up, raw vs symlog pose, before any SAC "
                        "update, under the default force limits (state mode)",
                "command": "python scripts/insertion/expert_clone_probe.py " + " ".join(sys.argv[1:]),
                "rows": rows}, args.out)


if __name__ == "__main__":
    main()
