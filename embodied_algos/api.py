"""The Python layer under the ``embodied`` command: train, evaluate, load a policy.

The command line, the sweep, the benchmarks and the scripts all call these functions; the
command only parses flags into their arguments and prints what they return::

    from embodied_algos import api

    run = api.train("edpf_bdr", n_timesteps=200_000, env_kwargs={"num_agents": 4})
    result = api.evaluate(run, n_episodes=20)          # also written to <run>/eval.json
    policy = api.load_policy(run)                       # tensordict -> (B, N) actions

    run = api.train("residual_sac", "embodied_envs/RJ45InsertionState-v0", n_timesteps=20_000)
    model = api.load_policy(run)                        # the ResidualSAC model (model.predict)

A run folder says what it is: :func:`run_info` reads its algorithm, env id, env kwargs and seed
from the files training wrote (``config.json`` of a deck run, rl_zoo3's ``<env>/args.yml``), so
:func:`evaluate` and :func:`load_policy` need nothing but the folder.

Every bad input raises :class:`~embodied_algos.errors.UsageError` (or a subclass) with a message
that names it and what is allowed. Importing this module is cheap; torch, the trainers and
rl_zoo3 are imported by the calls that need them.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from embodied_algos import DECK_ALGOS, ZOO_CONFIGS
from embodied_algos.errors import UsageError
from embodied_envs.registration import DECK_ENV_ID

#: the baselines among :data:`~embodied_algos.DECK_ALGOS` (BenchMARL's own algorithms)
BASELINES = ("mappo", "qmix", "ippo")
#: ``evaluate(algo="planner", env=...)`` runs the insertion planner alone (nothing is trained)
PLANNER = "planner"
#: episodes :func:`evaluate` runs by default
DEFAULT_EPISODES = {"deck": 20, "insertion": 100}
#: the evaluation seed by default (apart from every training seed)
EVAL_SEED = 10_000


# ---------------------------------------------------------------------------- run folders
def next_run_dir(log_folder: str | Path, algo: str, env_id: str) -> Path:
    """rl_zoo3's layout for a new run: ``<log_folder>/<algo>/<EnvName>_<k>`` with the next free k."""
    base = Path(log_folder) / algo
    name = env_id.split("/")[-1]
    k = 1
    while (base / f"{name}_{k}").exists():
        k += 1
    return base / f"{name}_{k}"


def find_run_dir(log_folder: str | Path, algo: str, env_id: str | None = None,
                 seed: int | None = None) -> Path:  # fmt: skip
    """The newest run folder under ``<log_folder>/<algo>/``: ``<EnvName>_<k>`` with the largest k.

    With ``env_id``, only that env's folders count (rl_zoo3 names them after the id with ``-``
    for ``/``), so runs of several envs under one log folder do not mix. With ``seed``, only
    folders trained with that seed count.
    """
    from embodied_algos.residual_sac.runs import run_seed

    base = Path(log_folder) / algo
    prefix = None if env_id is None else env_id.replace("/", "-")
    runs = [p for p in base.glob("*_*") if p.is_dir() and p.name.rsplit("_", 1)[-1].isdigit()
            and (prefix is None or p.name.rsplit("_", 1)[0] == prefix)
            and (seed is None or run_seed(p) == seed)]  # fmt: skip
    if not runs:
        raise FileNotFoundError(f"no run folder under {base}" + (f" for {env_id}" if env_id else "")
                                + (f" with seed {seed}" if seed is not None else ""))  # fmt: skip
    return max(runs, key=lambda p: int(p.name.rsplit("_", 1)[-1]))


@dataclass
class RunInfo:
    """What a run folder holds, read from the files its training wrote."""

    run_dir: Path
    algo: str
    env_id: str
    #: the env kwargs the run was trained with (what its policy expects)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None

    @property
    def is_deck(self) -> bool:
        """A deck run (EDPF-BDR or a BenchMARL baseline) rather than an rl_zoo3 one."""
        return self.algo in DECK_ALGOS


def run_info(run_dir: str | Path, algo: str | None = None) -> RunInfo:
    """Algorithm, env id, env kwargs and seed of a run folder written by :func:`train`.

    ``algo`` says what the folder should be a run of: an EDPF-BDR folder without its
    ``config.json`` (its checkpoint alone holds everything) is then accepted, with the env kwargs
    left to the checkpoint.

    Raises:
        FileNotFoundError: ``run_dir`` does not exist.
        UsageError: it is not a run folder (no ``config.json`` of a deck run, no rl_zoo3
            ``<env>/args.yml``).
    """
    folder = Path(run_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"run folder {folder} does not exist")
    config = folder / "config.json"
    if algo == "edpf_bdr" and not config.is_file():
        return RunInfo(folder, algo, DECK_ENV_ID)
    if config.is_file():
        try:
            saved = json.loads(config.read_text())
        except ValueError as err:
            raise UsageError(f"{config} is not readable JSON ({err})") from err
        algo = saved.get("algo")
        if algo == "edpf_bdr":
            env_kwargs = {**(saved.get("env_kwargs") or {}), "frame_stack": saved["frame_stack"]}
            return RunInfo(folder, algo, DECK_ENV_ID, env_kwargs, saved.get("seed"))
        if algo in BASELINES:
            return RunInfo(folder, algo, DECK_ENV_ID, dict(saved.get("eval_env_kwargs") or {}),
                           saved.get("seed"))  # fmt: skip
    from embodied_algos.residual_sac.runs import read_zoo_args, run_env_kwargs

    args = read_zoo_args(folder)
    if args.get("algo") and args.get("env"):
        seed = args.get("seed")
        return RunInfo(folder, str(args["algo"]), str(args["env"]), run_env_kwargs(folder),
                       None if seed is None else int(seed))  # fmt: skip
    raise UsageError(f"{folder} is not a run folder: no config.json of 'embodied train --algo "
                     f"{'|'.join(DECK_ALGOS)}' and no rl_zoo3 <env>/args.yml")  # fmt: skip


def last_progress(run_dir: str | Path) -> dict[str, str]:
    """The last row of the run's ``progress.csv`` (empty when there is none)."""
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        return {}
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return rows[-1] if rows else {}


# ---------------------------------------------------------------------------- checks
def _positive_int_or_none(name: str, value: Any) -> int | None:
    from embodied_envs.typechecks import is_int

    if value is None:
        return None
    if not is_int(value, allow_numpy=True) or value < 1:
        raise UsageError(f"{name} must be a positive integer (None: the config's), got {value!r}")
    return int(value)


def check_deck_env(algo: str, env_id: str) -> None:
    """A deck algorithm runs on the deck only."""
    if env_id != DECK_ENV_ID:
        raise UsageError(f"algo {algo!r} is a deck algorithm: it needs env {DECK_ENV_ID!r}, got {env_id!r}")


def check_insertion_env(env_id: str, env_kwargs: dict[str, Any]) -> None:
    """Make the env once so that a bad id, kwarg key or value is a :class:`UsageError` here,
    not a traceback from inside rl_zoo3 or an evaluation loop."""
    import gymnasium as gym

    import embodied_envs  # noqa: F401  (registers the ids)

    if env_id == DECK_ENV_ID:
        raise UsageError(f"{env_id!r} is the deck: its algorithms are {', '.join(DECK_ALGOS)}")
    if env_id not in gym.registry:
        from embodied_envs.registration import INSERTION_ENV_IDS, INSERTION_STATE_ENV_IDS

        ours = [*INSERTION_ENV_IDS, *INSERTION_STATE_ENV_IDS]
        raise UsageError(f"unknown env id {env_id!r}; the insertion ids are {', '.join(ours)}")
    try:
        env = gym.make(env_id, **env_kwargs)
    except (TypeError, ValueError) as err:
        raise UsageError(f"env_kwargs {env_kwargs} for {env_id}: {err}") from err
    env.close()


def _baseline_conf(conf_file: str | Path | None, algo: str, env_id: str) -> dict[str, Any]:
    """The ``<algo>`` entry of the baselines' YAML section for ``env_id`` (may be empty)."""
    from embodied_algos.edpf_bdr.config import ConfigError, load_zoo_yaml

    path = conf_file if conf_file is not None else ZOO_CONFIGS / "benchmarl.yml"
    if conf_file is None and not Path(path).is_file():
        return {}
    section = load_zoo_yaml(path, env_id)
    allowed = (*BASELINES, "env_kwargs", "n_timesteps")
    unknown = [k for k in section if k not in allowed]
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}; allowed: {', '.join(allowed)}")
    values = dict(section.get(algo) or {})
    for k in ("env_kwargs", "n_timesteps"):
        if k in section:
            values.setdefault(k, section[k])
    return values


# ---------------------------------------------------------------------------- train
def train(
    algo: str,
    env: str = DECK_ENV_ID,
    *,
    n_timesteps: int | None = None,
    seed: int | None = None,
    log_folder: str | Path = "logs",
    conf_file: str | Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    hyperparams: dict[str, Any] | None = None,
    resume: str | Path | None = None,
    progress: bool = True,
    zoo_args: Sequence[str] = (),
) -> Path:
    """Train ``algo`` on ``env``; returns the run folder.

    Deck algorithms (``edpf_bdr`` on our trainer, ``mappo`` / ``qmix`` / ``ippo`` on BenchMARL's
    own ``Experiment``) write ``<log_folder>/<algo>/DeckSwarm-v0_<k>``; any other algorithm
    (``residual_sac``, ``sac``, ``tqc``, ...) is trained by rl_zoo3's own ``train``
    (:func:`embodied_algos.zoo.train_zoo`), which writes ``<log_folder>/<algo>/<env>_<k>``.

    Args:
        algo: ``edpf_bdr``, ``mappo``, ``qmix``, ``ippo`` or an rl_zoo3 algorithm.
        env: the env id (the deck for the deck algorithms).
        n_timesteps: training frames (deck: deck-steps summed over the batch; rl_zoo3: env
            steps); None takes the config's. Must be >= 1.
        seed: the training seed; None is 0 for a new deck run and lets rl_zoo3 draw one for an
            rl_zoo3 algorithm. With ``resume`` the run's own seed is used (another is an error).
        log_folder: parent of ``<algo>/``.
        conf_file: the zoo-style YAML (default ``zoo_configs/<algo>.yml``, for the BenchMARL
            baselines ``zoo_configs/benchmarl.yml``); every key is checked.
        env_kwargs: env kwargs over the YAML's (for rl_zoo3: instead of the YAML's, its rule).
        hyperparams: overrides of the YAML section, key by key (``-params`` on the command line).
        resume: an interrupted ``edpf_bdr`` run folder to continue from its checkpoint, with its
            own ``config.json`` (``conf_file``, ``env_kwargs``, ``hyperparams`` are then an error).
        progress: show a progress bar.
        zoo_args: further rl_zoo3 train flags (``["--eval-freq", "5000"]``); rl_zoo3 only.

    Raises:
        UsageError: a bad algo / env pairing, config key or value, ``n_timesteps < 1``, or
            arguments that the chosen path would ignore.
    """
    n_timesteps = _positive_int_or_none("n_timesteps", n_timesteps)
    env_kwargs, hyperparams = dict(env_kwargs or {}), dict(hyperparams or {})
    if algo not in DECK_ALGOS:
        if resume is not None:
            raise UsageError(f"resume is only supported for algo 'edpf_bdr', not {algo!r}")
        from embodied_algos.zoo import check_zoo_config, train_zoo

        conf = conf_file if conf_file is not None else ZOO_CONFIGS / f"{algo}.yml"
        section = check_zoo_config(conf, algo, env, hyperparams)
        check_insertion_env(env, env_kwargs or dict(section.get("env_kwargs") or {}))
        return train_zoo(algo, env, n_timesteps=n_timesteps, seed=-1 if seed is None else seed,
                         log_folder=log_folder, conf_file=conf, env_kwargs=env_kwargs,
                         hyperparams=hyperparams, progress=progress, zoo_args=zoo_args)  # fmt: skip
    check_deck_env(algo, env)
    if zoo_args:
        raise UsageError(f"zoo_args {list(zoo_args)} are rl_zoo3 flags; {algo!r} is trained here, "
                         f"not by rl_zoo3")  # fmt: skip
    if algo == "edpf_bdr":
        return _train_edpf(n_timesteps, seed, log_folder, conf_file, env_kwargs, hyperparams, resume, progress)
    if resume is not None:
        raise UsageError(f"resume is only supported for algo 'edpf_bdr', not {algo!r}")
    from embodied_algos.benchmarl_baselines import (
        N_TIMESTEPS,
        allowed_hyperparams,
        build_configs,
        train_baseline,
    )
    from embodied_algos.edpf_bdr.config import ConfigError

    conf_values = _baseline_conf(conf_file, algo, env)
    env_kwargs = {**conf_values.pop("env_kwargs", {}), **env_kwargs}
    n = n_timesteps or _positive_int_or_none("n_timesteps in the YAML", conf_values.pop("n_timesteps", None))
    conf_values.pop("n_timesteps", None)
    params = {**conf_values, **hyperparams}
    unknown = [k for k in params if k not in allowed_hyperparams(algo)]
    if unknown:
        raise ConfigError(f"unknown {algo} hyperparameter(s) {unknown}; "
                          f"allowed: {', '.join(allowed_hyperparams(algo))}")  # fmt: skip
    try:
        build_configs(algo, params)  # a value of the wrong type, a reserved key
    except ValueError as err:
        raise ConfigError(f"{algo}: {err}") from err
    run_dir = next_run_dir(log_folder, algo, env)
    train_baseline(algo, env_kwargs, n_timesteps=n or N_TIMESTEPS, seed=0 if seed is None else seed,
                   log_dir=run_dir, hyperparams=params, progress=progress)  # fmt: skip
    return run_dir


def _train_edpf(n_timesteps: int | None, seed: int | None, log_folder: str | Path,
                conf_file: str | Path | None, env_kwargs: dict[str, Any], hyperparams: dict[str, Any],
                resume: str | Path | None, progress: bool) -> Path:  # fmt: skip
    from embodied_algos.edpf_bdr.config import build_config
    from embodied_algos.edpf_bdr.trainer import EDPFTrainer

    if resume is not None:
        given = [name for name, value in (("conf_file", conf_file), ("env_kwargs", env_kwargs),
                                          ("hyperparams", hyperparams)) if value]  # fmt: skip
        if given:
            raise UsageError(f"resume continues {resume} with its own config.json; "
                             f"{', '.join(given)} would be ignored: drop them")  # fmt: skip
        trainer = EDPFTrainer.from_run(resume, progress=progress)
        if seed is not None and int(seed) != trainer.seed:
            raise UsageError(f"resume continues {resume}, trained with seed {trainer.seed}; got seed {seed}")
        trainer.train(n_timesteps or trainer.cfg.n_timesteps)
        return Path(resume)
    conf = conf_file if conf_file is not None else ZOO_CONFIGS / "edpf_bdr.yml"
    cfg = build_config(conf, DECK_ENV_ID, hyperparams, env_kwargs, n_timesteps)
    _note_deck_compile(cfg.num_envs)
    run_dir = next_run_dir(log_folder, "edpf_bdr", DECK_ENV_ID)
    trainer = EDPFTrainer(cfg, seed=0 if seed is None else seed, log_dir=run_dir, progress=progress)
    trainer.train(cfg.n_timesteps)
    return run_dir


def _note_deck_compile(num_envs: int) -> None:
    """One line on stderr when the deck kernels a TorchRL deck env of ``num_envs`` decks calls are
    not in numba's disk cache yet (:mod:`embodied_envs.deck.jit_cache`)."""
    from embodied_envs.deck.jit_cache import deck_kernels, note_if_cold

    note_if_cold(deck_kernels(num_envs, state=True))


# ---------------------------------------------------------------------------- load / evaluate
def load_policy(run_dir: str | Path, *, algo: str | None = None, deterministic: bool = True, seed: int = 0,
                model: str = "best") -> Any:  # fmt: skip
    """The trained policy of a run folder (``algo``, if given, is checked against the run's).

    * ``edpf_bdr``: a deck policy, tensordict of the TorchRL deck env -> ``(B, N)`` actions
      (π_final; ``deterministic`` takes the argmax, else samples with a generator seeded by ``seed``);
    * ``mappo`` / ``qmix`` / ``ippo``: BenchMARL's restored policy, the same kind of callable;
    * an rl_zoo3 algorithm: the Stable-Baselines3 model (``model.predict(obs)``; a ResidualSAC
      predicts the executed blend). ``model`` picks ``best_model.zip`` (``"best"``, falling back
      to the final model) or the final one (``"last"``); ``deterministic`` is ``predict``'s to give.

    The env the policy expects: :func:`run_info` (``env_id``, ``env_kwargs``).
    """
    info = run_info(run_dir, algo)
    if algo is not None and algo != info.algo:
        raise UsageError(f"{info.run_dir} is a run of {info.algo!r}, not {algo!r}")
    if info.algo == "edpf_bdr":
        from embodied_algos.edpf_bdr.trainer import load_run_policy

        return load_run_policy(info.run_dir, greedy=deterministic, seed=seed)[0]
    if info.algo in BASELINES:
        from embodied_algos.benchmarl_baselines import load_baseline_policy

        return load_baseline_policy(info.run_dir, deterministic=deterministic)
    from embodied_algos.residual_sac.runs import MODEL_CHOICES, load_zoo_run

    if model not in MODEL_CHOICES:
        raise UsageError(f"model={model!r}; allowed: {', '.join(MODEL_CHOICES)}")
    return load_zoo_run(info.run_dir, info.algo, which=model)[0]


def evaluate(
    run_dir: str | Path | None = None,
    *,
    algo: str | None = None,
    env: str | None = None,
    n_episodes: int | None = None,
    seed: int = EVAL_SEED,
    stochastic: bool = False,
    model: str = "best",
    env_kwargs: dict[str, Any] | None = None,
    out: str | Path | bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate a run folder (or the insertion planner) with confidence intervals.

    Deck runs report success rate, reward and collisions (:func:`~embodied_algos.evaluation.evaluate_deck`);
    insertion runs success (Wilson interval), return, mean Q and peak force
    (:func:`~embodied_algos.residual_sac.evaluation.evaluate_insertion`).

    Args:
        run_dir: a folder written by :func:`train`; None only with ``algo="planner"``.
        algo: checked against the run's (None: the run's); ``"planner"`` evaluates the planner.
        env: checked against the run's (None: the run's); the insertion id for the planner.
        n_episodes: episodes (default 20 on the deck, 100 for insertion).
        seed: the evaluation seed (episode ``k`` of insertion is reset with ``seed + k``).
        stochastic: sample actions instead of taking the most likely one.
        model: rl_zoo3 runs: ``"best"`` (``best_model.zip``) or ``"last"``.
        env_kwargs: insertion only: override the run's env kwargs (e.g. ``pose_noise``); a deck
            run is evaluated on the deck it trained on.
        out: where the JSON goes: True for ``<run>/eval.json`` (planner:
            ``logs/planner/<Env>_eval.json``), a path, or False for nowhere.
        progress: a progress bar over insertion episodes.

    Returns:
        ``{"algo", "env_id", "env_kwargs", "n_episodes", "seed", "metrics": {name: {"mean", ...}},
        "episodes": [...]}``.
    """
    n_episodes = _positive_int_or_none("n_episodes", n_episodes)
    if algo == PLANNER:
        if run_dir is not None:
            raise UsageError("the planner is not trained: evaluate(algo='planner', env=...) takes no run folder")
        if env is None:
            raise UsageError("evaluate(algo='planner') needs env (an insertion id)")
        kwargs = dict(env_kwargs or {})
        check_insertion_env(env, kwargs)
        path = _out_path(out, default_eval_json(None, env))
        return _evaluate_insertion("planner", env, kwargs, n_episodes, seed, PLANNER, stochastic, path, progress)
    if run_dir is None:
        raise UsageError(f"evaluate needs a run folder (algo {algo!r} is trained; only the planner is not)")
    info = run_info(run_dir, algo)
    if algo is not None and algo != info.algo:
        raise UsageError(f"{info.run_dir} is a run of {info.algo!r}, not {algo!r}")
    if env is not None and env != info.env_id:
        if info.is_deck:
            check_deck_env(info.algo, env)
        raise UsageError(f"{info.run_dir} was trained on {info.env_id!r}, not {env!r}")
    path = _out_path(out, default_eval_json(info.run_dir))
    if info.is_deck:
        if env_kwargs:
            raise UsageError(f"env_kwargs {env_kwargs} are for insertion runs; the deck run {info.run_dir} "
                             f"is evaluated on the deck it trained on ({info.env_kwargs})")  # fmt: skip
        from embodied_algos.evaluation import evaluate_deck

        episodes = n_episodes or DEFAULT_EPISODES["deck"]
        _note_deck_compile(min(episodes, 32))  # evaluate_deck's batch of decks
        if info.algo == "edpf_bdr":  # the checkpoint holds the env kwargs the networks were built for
            from embodied_algos.edpf_bdr.trainer import load_run_policy

            policy, deck_kwargs = load_run_policy(info.run_dir, greedy=not stochastic, seed=seed)
        else:
            policy, deck_kwargs = load_policy(info.run_dir, deterministic=not stochastic), info.env_kwargs
        return evaluate_deck(policy, deck_kwargs, n_episodes=episodes, seed=seed, algo=info.algo, out=path,
                             stochastic=stochastic)  # fmt: skip
    kwargs = {**info.env_kwargs, **(env_kwargs or {})}
    check_insertion_env(info.env_id, kwargs)
    policy = load_policy(info.run_dir, model=model)
    return _evaluate_insertion(policy, info.env_id, kwargs, n_episodes, seed, info.algo, stochastic, path, progress)


def default_eval_json(run_dir: str | Path | None, env: str | None = None) -> Path:
    """Where :func:`evaluate` writes by default: ``<run>/eval.json``; for the planner (no run
    folder) ``logs/planner/<EnvName>_eval.json``."""
    if run_dir is not None:
        return Path(run_dir) / "eval.json"
    if env is None:
        raise UsageError("the planner's evaluation JSON is named after its env: give env")
    return Path("logs") / "planner" / f"{env.split('/')[-1]}_eval.json"


def _out_path(out: str | Path | bool, default: Path) -> Path | None:
    if out is True:
        return default
    if out is False:
        return None
    return Path(out)


def _evaluate_insertion(policy: Any, env_id: str, env_kwargs: dict[str, Any], n_episodes: int | None,
                        seed: int, algo: str, stochastic: bool, out: Path | None,
                        progress: bool) -> dict[str, Any]:  # fmt: skip
    from embodied_algos.residual_sac.evaluation import evaluate_insertion

    return evaluate_insertion(policy, env_id, env_kwargs, n_episodes=n_episodes or DEFAULT_EPISODES["insertion"],
                              seed=seed, algo=algo, deterministic=not stochastic, out=out,
                              progress=progress)  # fmt: skip


#: what :func:`evaluate` prints per metric on the command line: (metric, low key, high key)
DECK_SUMMARY = ("success_rate", "cumulative_reward_mean", "collisions")
INSERTION_SUMMARY = ("success", "return", "mean_q", "peak_force")


def summary_lines(result: dict[str, Any]) -> list[str]:
    """One line per headline metric of an :func:`evaluate` result: mean and 95 % interval.

    The interval is the Wilson score interval for insertion's success, else the Student-t
    interval of the mean over episodes, clipped to the metric's range (a count's at 0); a line
    whose interval was clipped says so.
    """
    metrics = result["metrics"]
    lines = []
    names, width = (DECK_SUMMARY, 24) if "success_rate" in metrics else (INSERTION_SUMMARY, 12)
    for name in names:
        m = metrics[name]
        if "wilson95_low" in m:
            lo, hi, how = m["wilson95_low"], m["wilson95_high"], "Wilson"
        else:
            lo, hi, how = m["ci95_low"], m["ci95_high"], _t_how(m)
        lines.append(f"{name:>{width}}: {m['mean']:.3f}  (95% CI {lo:.3f} .. {hi:.3f}, n={m['n']}, {how})")
    return lines


def _t_how(m: dict[str, Any]) -> str:
    """``"t"``, or ``"t, clipped at ..."`` naming the bounds where the symmetric Student-t
    interval (recomputed from ``std`` and ``n``) reached past the metric's range and
    :func:`~embodied_algos.evaluation.confidence_interval` clipped it."""
    import math

    from scipy import stats

    n, std, mean = m["n"], m["std"], m["mean"]
    if n < 2 or not math.isfinite(std) or not math.isfinite(mean):
        return "t"
    half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n))
    tol = 1e-9 * (1.0 + abs(mean) + half)
    clipped = [f"{m['ci95_low']:g}"] if mean - half < m["ci95_low"] - tol else []
    clipped += [f"{m['ci95_high']:g}"] if mean + half > m["ci95_high"] + tol else []
    return f"t, clipped at {' and '.join(clipped)}" if clipped else "t"


__all__ = [
    "BASELINES", "PLANNER", "RunInfo", "default_eval_json", "evaluate", "find_run_dir", "last_progress",
    "load_policy", "next_run_dir", "run_info", "summary_lines", "train",
]  # fmt: skip

