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
    embodied pretrain-encoders --vision --env INSERTION_ID [--design pose|autoencoder] [--out PATH]
    embodied sweep --conf-file experiments/NAME.yml [--address ADDR] [--max-concurrent K] [--resume]
                   [--only AXIS=LABEL[,LABEL]] [--dry-run]
    embodied report results/NAME
    embodied robot-server --task RJ45|SFP --port P [--env-kwargs k:v ...] [--deadline-us 500] [--rt-priority N]
    embodied deploy --algo residual_sac|sac|planner [--folder RUN_DIR] --host H --port P [--episodes K]

``rollout`` runs a scripted (heuristic, planner) or random policy, prints the episode metrics and
writes a GIF/MP4.
``train`` writes a run folder ``<log-folder>/<algo>/<EnvName>_<k>``; ``eval`` reports success rate,
reward and collisions with 95 % confidence intervals and writes them to ``<run>/eval.json``.
Any ``--algo`` that is not a deck algorithm (``residual_sac``, ``sac``, ``tqc``, ...) is trained by
rl_zoo3's own ``train`` (:mod:`embodied_algos.zoo`), so all of rl_zoo3's flags work
(``embodied train --algo residual_sac --help`` lists them); ``enjoy`` and ``record-video`` hand
over to rl_zoo3 the same way.

The commands are a thin layer over :mod:`embodied_algos.api` (``train``, ``evaluate``): they parse
flags into its arguments and print what it returns. A bad input ends with one line,
``embodied <command>: error: <what is wrong and what is allowed>``, and exit status 2.
Nothing heavy is imported until a command runs (``embodied --help`` imports neither torch nor
any trainer).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from embodied_algos import DECK_ALGOS, api
from embodied_algos.errors import USAGE_EXIT, UsageError, error_line, is_usage_error
from embodied_envs.registration import DECK_ENV_ID

POLICIES = ("random", "heuristic", "planner")
INSERTION_EVAL_ALGOS = ("residual_sac", "sac", "planner")
#: subcommands handed over to rl_zoo3 with their flags untouched
ZOO_SCRIPTS = {"enjoy": "enjoy", "record-video": "record_video"}
#: the zoo configs shipped as package data (see :data:`embodied_algos.ZOO_CONFIGS`)
ZOO_CONFIGS = api.ZOO_CONFIGS


def parse_kv_pairs(pairs: Sequence[str] | None, flag: str = "--env-kwargs",
                   evaluate: Any = None) -> dict[str, Any]:  # fmt: skip
    """Parse rl_zoo3-style ``key:value`` pairs; values are Python literals or plain strings.

    ``evaluate`` (a ``str -> value`` function, e.g. rl_zoo3's own ``eval``) replaces
    :func:`ast.literal_eval`; a value it cannot read stays a plain string either way.

    Raises:
        UsageError: a pair without ``:``.
    """
    out: dict[str, Any] = {}
    for pair in pairs or ():
        if ":" not in pair:
            raise UsageError(f"{flag}: expected key:value, got {pair!r}")
        key, raw = pair.split(":", 1)
        try:
            value = (evaluate or ast.literal_eval)(raw)
        except Exception:  # noqa: BLE001 - not a Python expression: the text itself
            value = raw
        out[key] = value
    return out


def positive_int(text: str) -> int:
    """argparse ``type`` for counts and budgets: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


class Parser(argparse.ArgumentParser):
    """argparse whose errors are a :class:`UsageError` (so :func:`main` shows them like every
    other bad input: one line ``embodied X: error: ...``, exit status 2) instead of a usage
    block and ``SystemExit``."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="embodied",
        description="embodied-rl: roll out, train, evaluate and export agents for embodied robots",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    ro = sub.add_parser(
        "rollout", help="run a random, heuristic or planner policy and report metrics"
    )
    ro.add_argument("--env", default=DECK_ENV_ID, help=f"env id (default {DECK_ENV_ID})")
    ro.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    ro.add_argument("--episodes", "-n", type=positive_int, default=3, help="episodes to run (default 3)")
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
                               "flags as given ('embodied train --algo residual_sac --help' lists them); the conf "
                               "file defaults to zoo_configs/<algo>.yml.")
    tr.add_argument("--algo", required=True, choices=DECK_ALGOS,
                    help="deck algorithms here; any other --algo goes to rl_zoo3")
    tr.add_argument("--env", default=DECK_ENV_ID)
    tr.add_argument("--conf-file", default=None, help="zoo-style YAML (default zoo_configs/<algo>.yml)")
    tr.add_argument("-n", "--n-timesteps", type=positive_int, default=None,
                    help="training frames (default: the conf file's)")
    tr.add_argument("--seed", type=int, default=None, help="default 0 (with --resume: the run's)")
    tr.add_argument("-f", "--log-folder", default="logs")
    tr.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    tr.add_argument("-params", "--hyperparams", nargs="*", default=[], metavar="KEY:VALUE")
    tr.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue this run folder")
    tr.add_argument("--no-progress", action="store_true")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="evaluate a trained run folder")
    ev.add_argument("--algo", required=True, choices=DECK_ALGOS + INSERTION_EVAL_ALGOS)
    ev.add_argument("--env", default=None, help="default: the run's (the planner needs it)")
    ev.add_argument("--folder", default=None, help="the run folder written by 'embodied train' (not for planner)")
    ev.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE",
                    help="insertion only: override the run's env kwargs (e.g. pose_noise:[0.003,0.052])")
    ev.add_argument("--model", default="best", choices=("best", "last"),
                    help="insertion runs: best_model.zip (default) or the final model")
    ev.add_argument("--n-episodes", type=positive_int, default=None, help="episodes (default 20 deck, 100 insertion)")
    ev.add_argument("--seed", type=int, default=10_000)
    ev.add_argument("--stochastic", action="store_true", help="sample actions instead of argmax")
    ev.add_argument("--json", default=None, help="output JSON (default <folder>/eval.json)")
    ev.set_defaults(func=cmd_eval)

    ex = sub.add_parser("export", help="export an EDPF-BDR run for decentralised execution")
    ex.add_argument("--folder", required=True)
    ex.add_argument("--out", default=None, help="default <folder>/decentralised_policies.pt")
    ex.set_defaults(func=cmd_export)

    pe = sub.add_parser("pretrain-encoders",
                        help="pretrain the force/torque and proprioception autoencoders (planner rollouts), "
                             "or with --vision the stereo vision encoder of the *InsertionVision-v0 envs")
    pe.add_argument("--env", required=True, help="an insertion env id")
    pe.add_argument("--vision", action="store_true",
                    help="pretrain the stereo vision encoder instead (docs/residual_sac.md, 'The vision route')")
    pe.add_argument("--design", choices=("pose", "autoencoder"), default=None,
                    help="with --vision: pose regression (default, shipped) or autoencoder")
    pe.add_argument("--episodes", type=positive_int, default=None, help="training episodes (default 30; --vision 120)")
    pe.add_argument("--heldout-episodes", type=positive_int, default=None,
                    help="with --vision: held-out episodes the pose errors are measured on (default 24)")
    pe.add_argument("--epochs", type=positive_int, default=None, help="default 60; --vision 16")
    pe.add_argument("--batch-size", type=positive_int, default=None, help="default 128; --vision 64")
    pe.add_argument("--lr", type=float, default=None, help="default 3e-3; --vision 1e-3")
    pe.add_argument("--action-noise", type=float, default=None,
                    help="largest std of the exploration noise added to the planner (cycles 0 / half / full; "
                         "default 0.5; not with --vision, whose drivers are fixed)")
    pe.add_argument("--cache-dir", default=None, help="with --vision: keep / reuse the collected frames here")
    pe.add_argument("--seed", type=int, default=0)
    pe.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    pe.add_argument("--out", default=None, help="weights file (default logs/encoders/<EnvName>.pt, "
                                                "--vision: logs/encoders/<EnvName>_vision.pt)")
    pe.add_argument("--no-progress", action="store_true")
    pe.set_defaults(func=cmd_pretrain_encoders)
    sw = sub.add_parser("sweep", help="run a grid of train+eval cells on Ray (docs/sweeps.md)")
    sw.add_argument("--conf-file", required=True, help="sweep YAML, e.g. experiments/deck_main.yml")
    sw.add_argument("--address", default=None, help="an existing Ray cluster (default: local Ray in-process)")
    sw.add_argument("--max-concurrent", type=positive_int, default=None, metavar="K",
                    help="cells at once (default: CPUs)")
    sw.add_argument("--resume", action="store_true", help="skip cells whose JSON says ok; continue interrupted edpf_bdr cells from their checkpoint")
    sw.add_argument("--results-dir", default="results", help="results/<sweep name>/ goes here")
    sw.add_argument("--checkpoint-sync", type=float, default=300.0, metavar="SECONDS",
                    help="an edpf_bdr cell on another node sends its newest checkpoint to the driver at most "
                         "every SECONDS (0: each one; default 300)")  # fmt: skip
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
    rs = sub.add_parser("robot-server", help="the simulator as a robot behind a 1 kHz UDP link (docs/deployment.md)")
    rs.add_argument("--task", required=True, help="RJ45 or SFP")
    rs.add_argument("--port", required=True, help="UDP port (0: any free one, printed)")
    rs.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    rs.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE",
                    help="the simulator's kwargs (those of the policy's training env)")
    rs.add_argument("--deadline-us", type=float, default=500.0, help="a command must arrive within this of its state")
    rs.add_argument("--miss-limit", type=positive_int, default=20, help="missed cycles in a row that stop the robot")
    rs.add_argument("--rt-priority", type=int, default=80, metavar="N",
                    help="run SCHED_FIFO at priority N where permitted (default 80; 0: normal priority)")
    rs.add_argument("--stats-out", default=None, help="write the timing figures (JSON) here on exit")
    rs.add_argument("--event-log", default=None, help="append every safety event here (JSON lines)")
    rs.add_argument("--duration-s", type=float, default=None, help="exit after this many seconds")
    rs.set_defaults(func=cmd_robot_server)
    dp = sub.add_parser("deploy", help="evaluate a policy through the robot link (docs/deployment.md)")
    dp.add_argument("--algo", required=True, choices=("residual_sac", "sac", "planner"))
    dp.add_argument("--folder", default=None, help="the run folder (not for the planner)")
    dp.add_argument("--host", default="127.0.0.1")
    dp.add_argument("--port", required=True)
    dp.add_argument("--episodes", type=positive_int, default=10)
    dp.add_argument("--seed", type=int, default=10_000)
    dp.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    dp.add_argument("--model", default="best", choices=("best", "last"))
    dp.add_argument("--stochastic", action="store_true")
    dp.add_argument("--rt-priority", type=int, default=80, metavar="N",
                    help="run the 1 kHz controller thread SCHED_FIFO at priority N where permitted (0: normal)")
    dp.add_argument("--json", default=None, help="output JSON (default <folder>/deploy.json)")
    dp.add_argument("--no-progress", action="store_true")
    dp.set_defaults(func=cmd_deploy)
    for name in ZOO_SCRIPTS:
        sub.add_parser(name, add_help=False, help=f"rl_zoo3's {ZOO_SCRIPTS[name]} (all of its flags)")
    return parser


#: kept for code that imported it from here (the rule lives in :mod:`embodied_algos.api`)
next_run_dir = api.next_run_dir

LAST_KEYS = ("success_rate", "reward", "collisions", "D_current", "lambda")


def cmd_train(args: argparse.Namespace) -> int:
    """``embodied train``: EDPF-BDR on our trainer, baselines on BenchMARL's own Experiment."""
    env_kwargs = parse_kv_pairs(args.env_kwargs)
    params = parse_kv_pairs(args.hyperparams, flag="-params")
    if args.resume:
        given = [flag for flag, value in (("--env-kwargs", env_kwargs), ("-params", params),
                                          ("--conf-file", args.conf_file)) if value]  # fmt: skip
        if given:
            raise UsageError(f"--resume continues {args.resume} with its own config.json; "
                             f"{', '.join(given)} would be ignored: drop them")  # fmt: skip
        if args.algo != "edpf_bdr":
            raise UsageError(f"--resume is only supported for --algo edpf_bdr, not {args.algo}")
    run_dir = api.train(args.algo, args.env, n_timesteps=args.n_timesteps, seed=args.seed,
                        log_folder=args.log_folder, conf_file=args.conf_file, env_kwargs=env_kwargs,
                        hyperparams=params, resume=args.resume, progress=not args.no_progress)  # fmt: skip
    if args.algo == "edpf_bdr":
        last = api.last_progress(run_dir)
        print(f"run: {run_dir}  frames: {last.get('frames')}  last: "
              + ", ".join(f"{k}={last.get(k)}" for k in LAST_KEYS))  # fmt: skip
    else:
        print(f"run: {run_dir}")
    return 0


def _zoo_train_parser() -> Parser:
    """The flags of ``embodied train --algo <rl_zoo3 algorithm>`` that :func:`api.train` takes;
    every other one goes to rl_zoo3 untouched (``zoo_args``)."""
    zp = Parser(prog="embodied train", add_help=False)
    zp.add_argument("--algo", required=True)
    zp.add_argument("--env", default=None)
    zp.add_argument("-n", "--n-timesteps", type=positive_int, default=None)
    zp.add_argument("--seed", type=int, default=-1)  # rl_zoo3's default: it draws one
    zp.add_argument("-f", "--log-folder", default="logs")  # rl_zoo3's default
    zp.add_argument("--conf-file", "-conf", "--conf", dest="conf_file", default=None)
    zp.add_argument("--env-kwargs", nargs="+", default=[])
    zp.add_argument("-params", "--hyperparams", nargs="+", default=[])
    zp.add_argument("-P", "--progress", action="store_true")
    return zp


def _zoo_eval(text: str) -> Any:
    """A ``key:value`` value as rl_zoo3's ``StoreDict`` reads it (Python, in its namespace)."""
    import rl_zoo3.utils as zoo_utils

    return eval(text, dict(vars(zoo_utils)))  # noqa: S307  (rl_zoo3 does the same)


def train_zoo_command(argv: list[str]) -> int:
    """``embodied train --algo <rl_zoo3 algorithm> ...``: rl_zoo3's train through :func:`api.train`."""
    if any(tok in ("-h", "--help") for tok in argv):
        from embodied_algos.zoo import run_zoo

        return run_zoo("train", argv)  # rl_zoo3's own help: every flag it takes
    args, zoo_args = _zoo_train_parser().parse_known_args(argv)
    if args.env is None:
        from embodied_envs.registration import INSERTION_ENV_IDS, INSERTION_STATE_ENV_IDS

        ids = ", ".join([*INSERTION_ENV_IDS, *INSERTION_STATE_ENV_IDS])
        raise UsageError(f"--algo {args.algo} needs --env (a Gymnasium id; the insertion ids: {ids})")
    env_kwargs = parse_kv_pairs(args.env_kwargs, "--env-kwargs", evaluate=_zoo_eval)
    params = parse_kv_pairs(args.hyperparams, "-params", evaluate=_zoo_eval)
    run_dir = api.train(args.algo, args.env, n_timesteps=args.n_timesteps, seed=args.seed,
                        log_folder=args.log_folder, conf_file=args.conf_file, env_kwargs=env_kwargs,
                        hyperparams=params, progress=args.progress, zoo_args=zoo_args)  # fmt: skip
    print(f"run: {run_dir}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    """``embodied eval``: episodes with confidence intervals, printed and written to JSON."""
    if args.algo == api.PLANNER:
        if args.folder is not None:
            raise UsageError("--algo planner is not trained: give --env (an insertion id), not --folder")
        if args.env is None:
            raise UsageError("--algo planner needs --env (an insertion id, e.g. embodied_envs/RJ45InsertionState-v0)")
    else:
        if args.folder is None:
            raise UsageError(f"--folder is required for --algo {args.algo} (the run folder 'embodied train' wrote)")
        if not Path(args.folder).is_dir():
            raise UsageError(f"--folder {args.folder} does not exist")
        if args.algo in DECK_ALGOS and args.env not in (None, DECK_ENV_ID):
            raise UsageError(f"--algo {args.algo} runs on the deck: --env {DECK_ENV_ID} (or leave it out), "
                             f"got {args.env!r}")  # fmt: skip
    env_kwargs = parse_kv_pairs(args.env_kwargs)
    if env_kwargs and args.algo in DECK_ALGOS:
        raise UsageError("--env-kwargs is for insertion runs; a deck run is evaluated on the deck it was "
                         "trained on (its config.json)")  # fmt: skip
    out = Path(args.json) if args.json else api.default_eval_json(args.folder, args.env)
    result = api.evaluate(args.folder, algo=args.algo, env=args.env, n_episodes=args.n_episodes,
                          seed=args.seed, stochastic=args.stochastic, model=args.model,
                          env_kwargs=env_kwargs, out=out)  # fmt: skip
    for line in api.summary_lines(result):
        print(line)
    print(f"wrote {out}")
    return 0


#: per-mode defaults of ``embodied pretrain-encoders`` (ft/proprio autoencoders, --vision)
PRETRAIN_DEFAULTS = {
    False: {"episodes": 30, "epochs": 60, "batch_size": 128, "lr": 3e-3, "action_noise": 0.5},
    True: {"episodes": 120, "heldout_episodes": 24, "epochs": 16, "batch_size": 64, "lr": 1e-3, "design": "pose"},
}


def cmd_pretrain_encoders(args: argparse.Namespace) -> int:
    """``embodied pretrain-encoders``: planner rollouts -> causal-conv autoencoders -> weights; with
    ``--vision``: seeded rendered rollouts -> the stereo vision encoder -> weights + held-out pose errors."""
    defaults = PRETRAIN_DEFAULTS[bool(args.vision)]
    other = PRETRAIN_DEFAULTS[not args.vision]
    wrong = [f"--{k.replace('_', '-')}" for k in other if k not in defaults and getattr(args, k) is not None]
    if not args.vision and args.cache_dir is not None:
        wrong.append("--cache-dir")
    if wrong:
        raise UsageError(f"{', '.join(wrong)} {'is' if len(wrong) == 1 else 'are'} only for "
                         f"{'the ft/proprio autoencoders (without --vision)' if args.vision else '--vision'}")
    opts = {k: (v if (v := getattr(args, k)) is not None else d) for k, d in defaults.items()}
    if not opts["lr"] > 0:
        raise UsageError(f"--lr must be > 0, got {opts['lr']}")
    env_kwargs = parse_kv_pairs(args.env_kwargs)
    name = args.env.split("/")[-1]
    if args.vision:
        from embodied_algos.residual_sac.pretrain_vision import (
            pretrain_vision_encoder,
            summary_lines,
        )
        from embodied_envs.registration import INSERTION_ENV_IDS, insertion_task

        try:
            task = insertion_task(args.env)
        except ValueError as e:
            raise UsageError(f"--env {e}") from None
        # the frames come from the task's pixel env (the weights the vision env would load need not
        # exist yet): check the kwargs there
        pixel_id = next(k for k, v in INSERTION_ENV_IDS.items() if v == task)
        api.check_insertion_env(pixel_id, {k: v for k, v in env_kwargs.items() if k != "vision_weights"})
        out = Path(args.out) if args.out else Path("logs") / "encoders" / f"{name}_vision.pt"
        command = "embodied " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["pretrain-encoders"] else None
        meta = pretrain_vision_encoder(args.env, out, design=opts["design"], n_episodes=opts["episodes"],
                                       heldout_episodes=opts["heldout_episodes"], epochs=opts["epochs"],
                                       batch_size=opts["batch_size"], lr=opts["lr"], seed=args.seed,
                                       env_kwargs=env_kwargs, cache_dir=args.cache_dir,
                                       progress=not args.no_progress, command=command)
        print("\n".join(summary_lines(meta)))
        print(f"wrote {out} and {out.with_suffix('.json')}")
        return 0
    from embodied_algos.residual_sac.pretrain import pretrain_encoders

    api.check_insertion_env(args.env, {**env_kwargs, "obs_mode": "state"})  # the rollouts' mode
    out = Path(args.out) if args.out else Path("logs") / "encoders" / f"{name}.pt"
    metrics = pretrain_encoders(args.env, out, n_episodes=opts["episodes"], epochs=opts["epochs"],
                                batch_size=opts["batch_size"], lr=opts["lr"], seed=args.seed,
                                action_noise=opts["action_noise"], env_kwargs=env_kwargs,
                                progress=not args.no_progress)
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
    if not args.checkpoint_sync >= 0:  # also NaN
        raise UsageError(f"--checkpoint-sync must be a number of seconds >= 0, got {args.checkpoint_sync}")
    summary = run_sweep(args.conf_file, results_dir=args.results_dir, address=args.address,
                        max_concurrent=args.max_concurrent, resume=args.resume, progress=not args.no_progress,
                        only=args.only, checkpoint_sync_s=args.checkpoint_sync)  # fmt: skip
    return 1 if summary["failed"] else 0


def cmd_report(args: argparse.Namespace) -> int:
    """``embodied report``: ``report.md`` and PNG plots from ``results/<sweep>``."""
    from embodied_algos.sweep.report import write_report

    print(f"wrote {write_report(args.folder)}")
    return 0


def cmd_robot_server(args: argparse.Namespace) -> int:
    """``embodied robot-server``: serve the simulated robot until SIGINT / SIGTERM."""
    from embodied_algos.rtlink.config import task_name
    from embodied_algos.rtlink.server import serve_main

    task = task_name(args.task)
    try:
        port = int(args.port)
    except ValueError:
        raise UsageError(f"--port must be an integer in 0..65535, got {args.port!r}") from None
    return serve_main(task, port, host=args.host, env_kwargs=parse_kv_pairs(args.env_kwargs),
                      deadline_us=args.deadline_us, miss_limit=args.miss_limit, rt_priority=args.rt_priority,
                      stats_out=args.stats_out, event_log=args.event_log, duration_s=args.duration_s)


def cmd_deploy(args: argparse.Namespace) -> int:
    """``embodied deploy``: ``embodied eval`` through the robot link, plus its timing figures."""
    from embodied_algos.rtlink.deploy import deploy
    from embodied_algos.rtlink.protocol import LinkError

    try:
        result = deploy(args.algo, args.host, args.port, folder=args.folder, episodes=args.episodes,
                        seed=args.seed, stochastic=args.stochastic, model=args.model,
                        env_kwargs=parse_kv_pairs(args.env_kwargs), out=Path(args.json) if args.json else True,
                        rt_priority=args.rt_priority, progress=not args.no_progress)
    except LinkError as err:
        print(f"embodied deploy: link failed: {err}", file=sys.stderr)
        return 1
    for line in api.summary_lines(result):
        print(line)
    link = result["link"]
    rtt = link["rtt_as_measured_by_server"]
    print(f"{'link':>12}: {link['answered_share'] * 100:.2f} % of {link['cycles']} cycles answered in time, "
          f"RTT p50 {rtt.get('p50', float('nan')):.0f} us / p99 {rtt.get('p99', float('nan')):.0f} us, "
          f"{len(link['stops'])} safety stop(s)")
    print(f"wrote {result['path']}")
    return 0


def cmd_rollout(args: argparse.Namespace) -> int:
    """``embodied rollout``: episodes of a random, heuristic or planner policy on the deck."""
    from embodied_envs.deck.rollout import run_deck_rollout

    if args.env != DECK_ENV_ID:
        raise UsageError(f"--env {args.env!r}: rollout runs the deck only; allowed: {DECK_ENV_ID}")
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
        return "nan" if v != v else f"{v:.3f}"  # NaN is the one float unequal to itself
    return str(v)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``embodied`` console script.

    Returns the exit status: 0, 2 for a bad input (after one line ``embodied <command>: error:
    ...`` on stderr: :func:`embodied_algos.errors.is_usage_error`), 1 for a sweep with failed cells.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[0] if argv and not argv[0].startswith("-") else ""
    try:
        zoo_script = _zoo_script(argv)
        if zoo_script == "train":
            return train_zoo_command(argv[1:])
        if zoo_script is not None:
            return _run_zoo(zoo_script, argv[1:])
        args = _build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except Exception as err:
        if not is_usage_error(err):
            raise
        # a bad input (unknown kwarg, bad value, missing folder) ends with its message, not a trace
        print(error_line(command, err), file=sys.stderr)
        return USAGE_EXIT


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
