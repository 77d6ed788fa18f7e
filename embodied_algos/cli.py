"""The ``embodied`` command.

Subcommands (flags follow rl_zoo3's spelling)::

    embodied rollout --env embodied_envs/DeckSwarm-v0 [--env-kwargs k:v ...] [--episodes K]
                     [--policy random|heuristic|planner] [--seed S] [--video PATH] [--json PATH]
    embodied train --algo edpf_bdr|mappo|qmix|ippo --env embodied_envs/DeckSwarm-v0
                   [--conf-file zoo_configs/edpf_bdr.yml] [-n FRAMES] [--seed S]
                   [--log-folder logs] [--env-kwargs k:v ...] [-params k:v ...] [--resume RUN_DIR]
    embodied eval --algo ALGO --env ID --folder RUN_DIR [--n-episodes K] [--seed S] [--json PATH]
    embodied export --folder RUN_DIR [--out PATH]
    embodied train --algo residual_sac|sac|... --env embodied_envs/RJ45InsertionState-v0 [rl_zoo3 flags]
    embodied enjoy --algo residual_sac --env ID -f LOG_FOLDER [rl_zoo3 enjoy flags]
    embodied record-video --algo residual_sac --env ID -f LOG_FOLDER [rl_zoo3 record_video flags]
    embodied eval --algo residual_sac|sac|planner --env INSERTION_ID [--folder RUN_DIR] [--n-episodes K]
    embodied pretrain-encoders --env INSERTION_ID [--episodes K] [--epochs E] [--out PATH]
    embodied sweep --conf-file experiments/NAME.yml [--address ADDR] [--max-concurrent K] [--resume]
                   [--only AXIS=LABEL[,LABEL]] [--dry-run]
    embodied report results/NAME

``rollout`` runs a scripted (heuristic, planner) or random policy, prints the episode metrics and
writes a GIF/MP4.
``train`` writes a run folder ``<log-folder>/<algo>/<EnvName>_<k>``; ``eval`` reports success rate,
reward and collisions with 95 % confidence intervals and writes them to ``<run>/eval.json``.
Any ``--algo`` that is not a deck algorithm (``residual_sac``, ``sac``, ``tqc``, ...) is trained by
rl_zoo3's own ``train`` (:mod:`embodied_algos.zoo`), so all of rl_zoo3's flags work; ``enjoy`` and
``record-video`` hand over to rl_zoo3 the same way.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from embodied_algos import DECK_ALGOS
from embodied_envs.registration import DECK_ENV_ID

POLICIES = ("random", "heuristic", "planner")
INSERTION_EVAL_ALGOS = ("residual_sac", "sac", "planner")
#: subcommands handed over to rl_zoo3 with their flags untouched
ZOO_SCRIPTS = {"enjoy": "enjoy", "record-video": "record_video"}
#: the zoo configs next to the package (an editable install or a source checkout)
ZOO_CONFIGS = Path(__file__).resolve().parents[1] / "zoo_configs"


def parse_kv_pairs(pairs: Sequence[str] | None, flag: str = "--env-kwargs") -> dict[str, Any]:
    """Parse rl_zoo3-style ``key:value`` pairs; values are Python literals or plain strings."""
    out: dict[str, Any] = {}
    for pair in pairs or ():
        if ":" not in pair:
            raise SystemExit(f"{flag}: expected key:value, got {pair!r}")
        key, raw = pair.split(":", 1)
        try:
            value = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            value = raw
        out[key] = value
    return out


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="embodied",
        description="embodied-rl: roll out, train, evaluate and export agents for embodied robots",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    ro = sub.add_parser(
        "rollout", help="run a random, heuristic or planner policy and report metrics"
    )
    ro.add_argument("--env", default=DECK_ENV_ID, help=f"env id (default {DECK_ENV_ID})")
    ro.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    ro.add_argument("--episodes", "-n", type=int, default=3, help="episodes to run (default 3)")
    ro.add_argument("--policy", choices=POLICIES, default="heuristic")
    ro.add_argument("--seed", type=int, default=0)
    ro.add_argument(
        "--video",
        default="outputs/rollout.gif",
        help="GIF/MP4 of the first episode ('' to skip; default outputs/rollout.gif)",
    )
    ro.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    ro.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    ro.set_defaults(func=cmd_rollout)

    tr = sub.add_parser("train", help="train an agent (EDPF-BDR, a BenchMARL baseline, or any rl_zoo3 algorithm)",
                        epilog="Any other --algo (residual_sac, sac, tqc, ...) runs rl_zoo3's own train with the "
                               "flags as given (see 'embodied train --algo residual_sac --help'); the conf file "
                               "defaults to zoo_configs/<algo>.yml.")
    tr.add_argument("--algo", required=True, choices=DECK_ALGOS,
                    help="deck algorithms here; any other --algo goes to rl_zoo3")
    tr.add_argument("--env", default=DECK_ENV_ID)
    tr.add_argument("--conf-file", default=None, help="zoo-style YAML (default zoo_configs/<algo>.yml)")
    tr.add_argument("-n", "--n-timesteps", type=int, default=None, help="training frames")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("-f", "--log-folder", default="logs")
    tr.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    tr.add_argument("-params", "--hyperparams", nargs="*", default=[], metavar="KEY:VALUE")
    tr.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue this run folder")
    tr.add_argument("--no-progress", action="store_true")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="evaluate a trained run folder")
    ev.add_argument("--algo", required=True, choices=DECK_ALGOS + INSERTION_EVAL_ALGOS)
    ev.add_argument("--env", default=DECK_ENV_ID)
    ev.add_argument("--folder", default=None, help="the run folder written by 'embodied train' (not for planner)")
    ev.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE",
                    help="insertion only: override the run's env kwargs (e.g. pose_noise:[0.003,0.052])")
    ev.add_argument("--model", default="best", choices=("best", "last"),
                    help="insertion runs: best_model.zip (default) or the final model")
    ev.add_argument("--n-episodes", type=int, default=None, help="episodes (default 20 deck, 100 insertion)")
    ev.add_argument("--seed", type=int, default=10_000)
    ev.add_argument("--stochastic", action="store_true", help="sample actions instead of argmax")
    ev.add_argument("--json", default=None, help="output JSON (default <folder>/eval.json)")
    ev.set_defaults(func=cmd_eval)

    ex = sub.add_parser("export", help="export an EDPF-BDR run for decentralised execution")
    ex.add_argument("--folder", required=True)
    ex.add_argument("--out", default=None, help="default <folder>/decentralised_policies.pt")
    ex.set_defaults(func=cmd_export)

    pe = sub.add_parser("pretrain-encoders",
                        help="collect planner rollouts and pretrain the force/torque and proprioception autoencoders")
    pe.add_argument("--env", required=True, help="an insertion env id")
    pe.add_argument("--episodes", type=int, default=30)
    pe.add_argument("--epochs", type=int, default=60)
    pe.add_argument("--batch-size", type=int, default=128)
    pe.add_argument("--lr", type=float, default=3e-3)
    pe.add_argument("--action-noise", type=float, default=0.5,
                    help="largest std of the exploration noise added to the planner (cycles 0 / half / full)")
    pe.add_argument("--seed", type=int, default=0)
    pe.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    pe.add_argument("--out", default=None, help="weights file (default logs/encoders/<EnvName>.pt)")
    pe.add_argument("--no-progress", action="store_true")
    pe.set_defaults(func=cmd_pretrain_encoders)
    sw = sub.add_parser("sweep", help="run a grid of train+eval cells on Ray (docs/sweeps.md)")
    sw.add_argument("--conf-file", required=True, help="sweep YAML, e.g. experiments/deck_main.yml")
    sw.add_argument("--address", default=None, help="an existing Ray cluster (default: local Ray in-process)")
    sw.add_argument("--max-concurrent", type=int, default=None, metavar="K", help="cells at once (default: CPUs)")
    sw.add_argument("--resume", action="store_true", help="skip cells whose JSON says ok; continue interrupted edpf_bdr cells from their checkpoint")
    sw.add_argument("--results-dir", default="results", help="results/<sweep name>/ goes here")
    sw.add_argument("--only", action="append", default=[], metavar="AXIS=LABEL[,LABEL]",
                    help="run only the cells with these labels (repeatable, 'seed' filters seeds), "
                         "e.g. --only task=RJ45 --only seed=0,1")  # fmt: skip
    sw.add_argument("--dry-run", action="store_true",
                    help="list the selected cells and whether each would run, rerun or be skipped; train nothing")
    sw.add_argument("--no-progress", action="store_true")
    sw.set_defaults(func=cmd_sweep)
    rp = sub.add_parser("report", help="markdown tables and PNG plots of a sweep's results")
    rp.add_argument("folder", help="results/<sweep name>")
    rp.set_defaults(func=cmd_report)
    for name in ZOO_SCRIPTS:
        sub.add_parser(name, add_help=False, help=f"rl_zoo3's {ZOO_SCRIPTS[name]} (all of its flags)")
    return parser


def _check_deck_env(env_id: str) -> None:
    if env_id != DECK_ENV_ID:
        raise SystemExit(f"--algo for the deck needs --env {DECK_ENV_ID}, got {env_id!r}")


def next_run_dir(log_folder: str | Path, algo: str, env_id: str) -> Path:
    """rl_zoo3's layout: ``<log_folder>/<algo>/<EnvName>_<k>`` with the next free k."""
    base = Path(log_folder) / algo
    name = env_id.split("/")[-1]
    k = 1
    while (base / f"{name}_{k}").exists():
        k += 1
    return base / f"{name}_{k}"


def cmd_train(args: argparse.Namespace) -> int:
    """``embodied train``: EDPF-BDR on our trainer, baselines on BenchMARL's own Experiment."""
    from embodied_algos.edpf_bdr.config import ConfigError

    _check_deck_env(args.env)
    env_kwargs = parse_kv_pairs(args.env_kwargs)
    params = parse_kv_pairs(args.hyperparams, flag="-params")
    if args.algo == "edpf_bdr":
        from embodied_algos.edpf_bdr.config import build_config
        from embodied_algos.edpf_bdr.trainer import EDPFTrainer

        if args.resume:
            given = [flag for flag, value in (("--env-kwargs", env_kwargs), ("-params", params),
                                              ("--conf-file", args.conf_file)) if value]  # fmt: skip
            if given:
                raise SystemExit(f"--resume continues {args.resume} with its own config.json; "
                                 f"{', '.join(given)} would be ignored: drop them")  # fmt: skip
            trainer = EDPFTrainer.from_run(args.resume, progress=not args.no_progress)
            run_dir = Path(args.resume)
            total = args.n_timesteps or trainer.cfg.n_timesteps
        else:
            conf = args.conf_file or _default_conf("edpf_bdr")
            cfg = build_config(conf, args.env, params, env_kwargs, args.n_timesteps)
            run_dir = next_run_dir(args.log_folder, args.algo, args.env)
            trainer = EDPFTrainer(cfg, seed=args.seed, log_dir=run_dir, progress=not args.no_progress)
            total = cfg.n_timesteps
        last = trainer.train(total)
        print(f"run: {run_dir}  frames: {trainer.frames}  last: " +
              ", ".join(f"{k}={last.get(k)}" for k in ("success_rate", "reward", "collisions", "D_current", "lambda")))  # fmt: skip
        return 0
    from embodied_algos.benchmarl_baselines import train_baseline

    if args.resume:
        raise SystemExit("--resume is only supported for --algo edpf_bdr")
    conf_values = _baseline_conf(args.conf_file, args.algo, args.env)
    env_kwargs = {**conf_values.pop("env_kwargs", {}), **env_kwargs}
    n = args.n_timesteps or conf_values.pop("n_timesteps", 500_000)
    conf_values.pop("n_timesteps", None)
    from embodied_algos.benchmarl_baselines import allowed_hyperparams

    unknown = [k for k in {**conf_values, **params} if k not in allowed_hyperparams(args.algo)]
    if unknown:
        raise ConfigError(
            f"unknown {args.algo} hyperparameter(s) {unknown}; allowed: {', '.join(allowed_hyperparams(args.algo))}"
        )
    run_dir = next_run_dir(args.log_folder, args.algo, args.env)
    train_baseline(args.algo, env_kwargs, n_timesteps=n, seed=args.seed, log_dir=run_dir,
                   hyperparams={**conf_values, **params}, progress=not args.no_progress)  # fmt: skip
    print(f"run: {run_dir}")
    return 0


def _default_conf(algo: str) -> Path | None:
    path = ZOO_CONFIGS / f"{algo}.yml"
    return path if path.is_file() else None


def _baseline_conf(conf_file: str | None, algo: str, env_id: str) -> dict[str, Any]:
    """The ``<algo>`` entry of the baselines' YAML section for ``env_id`` (may be empty)."""
    from embodied_algos.edpf_bdr.config import ConfigError, load_zoo_yaml

    path = conf_file or _default_conf("benchmarl")
    if path is None:
        return {}
    section = load_zoo_yaml(path, env_id)
    values = dict(section.get(algo) or {})
    unknown = [k for k in section if k not in ("mappo", "qmix", "ippo", "env_kwargs", "n_timesteps")]
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}; allowed: mappo, qmix, ippo, env_kwargs, n_timesteps")
    for k in ("env_kwargs", "n_timesteps"):
        if k in section:
            values.setdefault(k, section[k])
    return values


def cmd_eval(args: argparse.Namespace) -> int:
    """``embodied eval``: episodes with confidence intervals, printed and written to JSON."""
    from embodied_algos.evaluation import evaluate_deck

    if args.algo in INSERTION_EVAL_ALGOS:
        return _eval_insertion(args)
    _check_deck_env(args.env)
    if args.folder is None:
        raise SystemExit(f"--folder is required for --algo {args.algo}")
    args.n_episodes = args.n_episodes or 20
    folder = Path(args.folder)
    if not folder.is_dir():
        raise SystemExit(f"--folder {folder} does not exist")
    if args.algo == "edpf_bdr":
        from embodied_algos.edpf_bdr.trainer import load_run_policy

        policy, env_kwargs = load_run_policy(folder, greedy=not args.stochastic, seed=args.seed)
    else:
        from embodied_algos.benchmarl_baselines import load_baseline_policy, make_eval_env_kwargs

        policy = load_baseline_policy(folder, deterministic=not args.stochastic)
        env_kwargs = make_eval_env_kwargs(folder)
    out = Path(args.json) if args.json else folder / "eval.json"
    result = evaluate_deck(policy, env_kwargs, n_episodes=args.n_episodes, seed=args.seed,
                           algo=args.algo, out=out, stochastic=args.stochastic)  # fmt: skip
    for name in ("success_rate", "cumulative_reward_mean", "collisions"):
        m = result["metrics"][name]
        print(f"{name:>24}: {m['mean']:.3f}  (95% CI {m['ci95_low']:.3f} .. {m['ci95_high']:.3f}, n={m['n']})")
    print(f"wrote {out}")
    return 0


def _eval_insertion(args: argparse.Namespace) -> int:
    from embodied_algos.residual_sac.evaluation import evaluate_insertion
    from embodied_algos.residual_sac.runs import load_zoo_run

    env_kwargs = parse_kv_pairs(args.env_kwargs)
    if args.algo == "planner":
        policy: Any = "planner"
        out = Path(args.json) if args.json else Path("logs") / "planner" / f"{args.env.split('/')[-1]}_eval.json"
    else:
        if args.folder is None:
            raise SystemExit(f"--folder is required for --algo {args.algo}")
        policy, run_kwargs = load_zoo_run(args.folder, args.algo, which=args.model)
        env_kwargs = {**run_kwargs, **env_kwargs}
        out = Path(args.json) if args.json else Path(args.folder) / "eval.json"
    result = evaluate_insertion(policy, args.env, env_kwargs, n_episodes=args.n_episodes or 100,
                                seed=args.seed, algo=args.algo, deterministic=not args.stochastic, out=out)
    for name in ("success", "return", "mean_q", "peak_force"):
        m = result["metrics"][name]
        lo, hi = (m["wilson95_low"], m["wilson95_high"]) if name == "success" else (m["ci95_low"], m["ci95_high"])
        print(f"{name:>12}: {m['mean']:.3f}  (95% CI {lo:.3f} .. {hi:.3f}, n={m['n']})")
    print(f"wrote {out}")
    return 0


def cmd_pretrain_encoders(args: argparse.Namespace) -> int:
    """``embodied pretrain-encoders``: planner rollouts -> causal-conv autoencoders -> weights."""
    from embodied_algos.residual_sac.pretrain import pretrain_encoders

    out = Path(args.out) if args.out else Path("logs") / "encoders" / f"{args.env.split('/')[-1]}.pt"
    metrics = pretrain_encoders(args.env, out, n_episodes=args.episodes, epochs=args.epochs,
                                batch_size=args.batch_size, lr=args.lr, seed=args.seed, action_noise=args.action_noise,
                                env_kwargs=parse_kv_pairs(args.env_kwargs), progress=not args.no_progress)
    print(json.dumps(metrics, indent=2, default=str))
    print(f"wrote {out}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``embodied export``: one decentralised policy per robot from an EDPF-BDR run."""
    from embodied_algos.edpf_bdr.export import export_run

    out = export_run(args.folder, args.out)
    print(f"wrote {out}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """``embodied sweep``: every cell of a sweep YAML through train + eval on Ray; 1 if any failed."""
    from embodied_algos.sweep.runner import describe_plan, plan_sweep, run_sweep

    if args.dry_run:
        print(describe_plan(plan_sweep(args.conf_file, args.results_dir, resume=args.resume, only=args.only)))
        return 0
    summary = run_sweep(args.conf_file, results_dir=args.results_dir, address=args.address,
                        max_concurrent=args.max_concurrent, resume=args.resume, progress=not args.no_progress,
                        only=args.only)  # fmt: skip
    return 1 if summary["failed"] else 0


def cmd_report(args: argparse.Namespace) -> int:
    """``embodied report``: ``report.md`` and PNG plots from ``results/<sweep>``."""
    from embodied_algos.sweep.report import write_report

    print(f"wrote {write_report(args.folder)}")
    return 0


def cmd_rollout(args: argparse.Namespace) -> int:
    """``embodied rollout``: episodes of a random, heuristic or planner policy on the deck."""
    from embodied_envs.deck.rollout import run_deck_rollout

    if args.env != DECK_ENV_ID:
        raise SystemExit(f"rollout supports --env {DECK_ENV_ID} for now, got {args.env!r}")
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    kwargs = parse_kv_pairs(args.env_kwargs)
    result = run_deck_rollout(
        kwargs,
        episodes=args.episodes,
        policy=args.policy,
        seed=args.seed,
        video=args.video or None,
        progress=not args.no_progress,
    )
    _print_table(result["episodes"], result["summary"])
    if args.video:
        print(f"video: {args.video}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
        print(f"metrics: {args.json}")
    return 0


def _print_table(episodes: list[dict], summary: dict) -> None:
    cols = ("success_rate", "cumulative_reward_mean", "collisions_agent", "collisions_obstacle",
            "requests_delivered", "requests_timed_out", "requests_issued")  # fmt: skip
    print("episode  " + "  ".join(f"{c:>22}" for c in cols))
    for k, ep in enumerate(episodes):
        print(f"{k:7d}  " + "  ".join(f"{_fmt(ep[c]):>22}" for c in cols))
    print("mean     " + "  ".join(f"{_fmt(summary[c]):>22}" for c in cols))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if np.isnan(v) else f"{v:.3f}"
    return str(v)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``embodied`` console script."""
    from embodied_algos.edpf_bdr.config import ConfigError
    from embodied_algos.zoo import ZooConfigError
    from embodied_envs.deck import DeckConfigError, MapError

    argv = list(sys.argv[1:] if argv is None else argv)
    zoo_script = _zoo_script(argv)
    if zoo_script is not None:
        try:
            return _run_zoo(zoo_script, argv[1:])
        except ZooConfigError as err:
            print(f"embodied {argv[0]}: error: {err}", file=sys.stderr)
            return 2
    args = _build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (DeckConfigError, MapError, ConfigError, FileNotFoundError) as err:
        # configuration mistakes (unknown kwarg, bad value) end with their message, not a trace
        print(f"embodied {args.command}: error: {err}", file=sys.stderr)
        return 2


def _zoo_script(argv: list[str]) -> str | None:
    """The rl_zoo3 script that handles ``argv``, or None when it is ours."""
    if not argv:
        return None
    if argv[0] in ZOO_SCRIPTS:
        return ZOO_SCRIPTS[argv[0]]
    if argv[0] == "train":
        from embodied_algos.zoo import _flag_value

        algo = _flag_value(argv[1:], "--algo")
        if algo is not None and algo not in DECK_ALGOS:
            return "train"
    return None


def _run_zoo(script: str, argv: list[str]) -> int:
    from embodied_algos.zoo import run_zoo

    return run_zoo(script, argv)


if __name__ == "__main__":
    raise SystemExit(main())
