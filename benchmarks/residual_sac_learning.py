"""Insertion learning benchmark: success over training time for ResidualSAC / plain SAC.

Trains through the same path as ``embodied train --algo ALGO --env ENV`` (rl_zoo3's own
ExperimentManager with ``zoo_configs/<algo>.yml``), with one addition in the YAML section: a
:class:`~embodied_algos.residual_sac.callbacks.SeededEvalCallback` that every ``--eval-freq``
steps pauses the training clock, evaluates ``--eval-episodes`` seeded episodes, and ends the run
when ``--minutes`` of training time are used up (or, with ``--stop-at-target``, when the success
rate reaches ``--target``). The planner alone is evaluated on the same seeds for reference.

    python benchmarks/residual_sac_learning.py --algo residual_sac --minutes 60
    python benchmarks/residual_sac_learning.py --algo sac --minutes 60
    python benchmarks/residual_sac_learning.py --algo residual_sac -params beta:0.7 --tag constant
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import shutil
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")

from results_io import write_json  # noqa: E402

import embodied_algos  # noqa: E402,F401  (sets OMP_WAIT_POLICY before torch is imported)
from embodied_algos import api  # noqa: E402
from embodied_algos.residual_sac.evaluation import evaluate_insertion  # noqa: E402
from embodied_algos.zoo import ZOO_CONFIGS, _hyperparam_overrides  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algo", default="residual_sac", choices=("residual_sac", "sac"))
    parser.add_argument("--env", default="embodied_envs/RJ45InsertionState-v0")
    parser.add_argument("--minutes", type=float, default=60.0, help="training-time budget")
    parser.add_argument("--eval-freq", type=int, default=5000)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=100_000)
    parser.add_argument("--target", type=float, default=0.985)
    parser.add_argument("--stop-at-target", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-threads", type=int, default=1)
    parser.add_argument("--tag", default="", help="suffix of the output name (e.g. constant)")
    parser.add_argument("--log-folder", default="logs/benchmarks/insertion")
    parser.add_argument("--out", default=None, help="default benchmarks/results/insertion_learning_<algo>[_tag]_<env>.json")
    parser.add_argument("-params", "--hyperparams", nargs="+", default=[], metavar="KEY:VALUE")
    args = parser.parse_args()

    env_name = args.env.split("/")[-1]
    label = args.algo + (f"_{args.tag}" if args.tag else "")
    out = Path(args.out or f"benchmarks/results/insertion_learning_{label}_{env_name}.json")
    conf = yaml.safe_load((ZOO_CONFIGS / f"{args.algo}.yml").read_text())
    section = dict(conf[args.env])
    overrides = _hyperparam_overrides(["-params", *args.hyperparams]) if args.hyperparams else {}
    env_kwargs = {**(section.get("env_kwargs") or {}), **overrides.get("env_kwargs", {})}
    command = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    # the running curve and the best seeded model live under the log folder (the model is moved
    # into the run folder afterwards), never beside the results the tables read
    work = Path(args.log_folder) / args.algo
    curve_path = work / f"curve_{label}_{env_name}.json"
    best_model = work / f"best_seeded_{label}_{env_name}.zip"
    section["callback"] = [{"embodied_algos.residual_sac.callbacks.SeededEvalCallback": dict(
        env_id=args.env, out=str(curve_path), env_kwargs=env_kwargs, eval_freq=args.eval_freq,
        n_eval_episodes=args.eval_episodes, eval_seed=args.eval_seed, budget_minutes=args.minutes,
        target=args.target if args.stop_at_target else None, algo=label,
        best_model_path=str(best_model))}]
    section["n_timesteps"] = max(int(float(section["n_timesteps"])), 10**7)  # the clock ends the run

    planner = evaluate_insertion("planner", args.env, env_kwargs, n_episodes=args.eval_episodes,
                                 seed=args.eval_seed, algo="planner")
    with tempfile.TemporaryDirectory() as tmp:
        conf_path = Path(tmp) / f"{args.algo}.yml"
        conf_path.write_text(yaml.safe_dump({args.env: section}))
        t0 = time.perf_counter()
        run_dir = api.train(args.algo, args.env, seed=args.seed, log_folder=args.log_folder, conf_file=conf_path,
                            hyperparams=overrides, progress=False,
                            zoo_args=["--num-threads", str(args.num_threads), "--eval-freq", "-1"])
        wall = time.perf_counter() - t0
    if best_model.is_file():  # the best seeded model, where `embodied eval --model best` looks
        shutil.move(best_model, run_dir / "best_model.zip")
    curve = json.loads(curve_path.read_text())
    first = next((p for p in curve["curve"] if p["success"] >= args.target), None)
    best = max(curve["curve"], key=lambda p: p["success"]) if curve["curve"] else None
    result = {
        "command": command, "machine": platform.platform(), "cpus": os.cpu_count(),
        "algo": label, "env_id": args.env, "env_kwargs": env_kwargs, "seed": args.seed,
        "hyperparams": {k: v for k, v in section.items() if k != "callback"}, "overrides": args.hyperparams,
        "budget_minutes": args.minutes, "target": args.target, "wall_minutes": wall / 60.0,
        "planner_success": planner["metrics"]["success"]["mean"], "planner_return": planner["metrics"]["return"]["mean"],
        "first_reaching_target": first, "best": best, "final": curve["curve"][-1] if curve["curve"] else None,
        "train_steps_per_s": (curve["curve"][-1]["steps"] / (60 * curve["curve"][-1]["train_minutes"])
                              if curve["curve"] else None),
        "run_dir": str(run_dir), "curve": curve["curve"],
    }
    write_json(result, out)
    curve_path.unlink()
    f = result["first_reaching_target"]
    print(f"{label} on {args.env}: planner {result['planner_success']:.3f}; best {best and best['success']:.3f}; "
          + (f"reached {args.target} at {f['steps']} steps / {f['train_minutes']:.1f} min" if f else
             f"target {args.target} not reached in {args.minutes} min"))


if __name__ == "__main__":
    main()
