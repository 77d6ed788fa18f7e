"""Bridge to rl-baselines3-zoo: our algorithms in rl_zoo3's table, its own train/enjoy/record.

rl_zoo3 is not forked: :func:`register_with_rl_zoo` adds ``residual_sac`` to
``rl_zoo3.utils.ALGOS`` (the dict its ``train``/``enjoy`` scripts and ``ExperimentManager``
read) and an Optuna sampler to ``HYPERPARAMS_SAMPLER``; :func:`run_zoo` then runs rl_zoo3's own
entry point with the given flags, so every rl_zoo3 flag (``-n``, ``--seed``, ``--eval-freq``,
``-optimize``, ``--progress``, ``--log-folder``, ``-tb``, ...) works unchanged.

Before handing over, :func:`check_zoo_config` validates the YAML section (and ``-params``) so that
a typo is a clear error naming the key and the allowed ones instead of a ``TypeError`` from deep
inside a constructor.
"""

from __future__ import annotations

import contextlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

import embodied_envs  # noqa: F401  (registers the env ids with gymnasium)
from embodied_algos import DECK_ALGOS, ZOO_CONFIGS
from embodied_algos.errors import UsageError
from embodied_envs.typechecks import is_int

#: keys that rl_zoo3's ExperimentManager consumes itself (not passed to the algorithm)
ZOO_KEYS = frozenset({
    "n_timesteps", "policy", "n_envs", "normalize", "frame_stack", "env_wrapper", "vec_env_wrapper",
    "callback", "monitor_kwargs", "env_kwargs", "normalize_kwargs",
})  # fmt: skip


class ZooConfigError(UsageError):
    """A zoo YAML section or ``-params`` override that rl_zoo3 / the algorithm would reject."""


def our_algos() -> dict[str, type]:
    """The algorithms this package adds to rl_zoo3's table."""
    from embodied_algos.residual_sac.residual_sac import ResidualSAC

    return {"residual_sac": ResidualSAC}


def yaml_names() -> dict[str, Any]:
    """Classes that zoo YAML string values (``policy_kwargs``, ``replay_buffer_class``) may name."""
    from embodied_algos.residual_sac.extractors import MultimodalExtractor
    from embodied_algos.residual_sac.replay import FrameStackReplayBuffer

    return {"MultimodalExtractor": MultimodalExtractor, "FrameStackReplayBuffer": FrameStackReplayBuffer}


def sample_residual_sac_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Optuna sampler for ResidualSAC: SAC's usual knobs plus the contact-phase beta.

    Unlike rl_zoo3's SAC sampler it does not sample ``net_arch``: that would replace the
    YAML's whole ``policy_kwargs`` (and with it the multimodal extractor's settings).
    """
    gamma = 1.0 - trial.suggest_float("one_minus_gamma", 1e-4, 0.03, log=True)
    return {
        "gamma": gamma,
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True),
        "batch_size": 2 ** trial.suggest_int("batch_size_pow", 6, 9),
        "tau": trial.suggest_float("tau", 1e-3, 0.08, log=True),
        "beta_contact": trial.suggest_float("beta_contact", 0.3, 1.0),
    }


def register_with_rl_zoo() -> None:
    """Add our algorithms to rl_zoo3's ALGOS and HYPERPARAMS_SAMPLER (idempotent)."""
    import rl_zoo3.exp_manager as exp_manager
    import rl_zoo3.hyperparams_opt as hyperparams_opt
    import rl_zoo3.utils as zoo_utils

    zoo_utils.ALGOS.update(our_algos())
    # rl_zoo3 eval()s string values of policy_kwargs / replay_buffer_class in its own module;
    # these are the names our YAML may use there
    exp_manager.__dict__.update(yaml_names())
    for table in (hyperparams_opt.HYPERPARAMS_SAMPLER, exp_manager.HYPERPARAMS_SAMPLER):
        table["residual_sac"] = sample_residual_sac_params
    for table in (hyperparams_opt.HYPERPARAMS_CONVERTER, exp_manager.HYPERPARAMS_CONVERTER):
        table["residual_sac"] = _convert_residual_sac_params


def _convert_residual_sac_params(params: dict[str, Any]) -> dict[str, Any]:
    out = dict(params)
    if "one_minus_gamma" in out:
        out["gamma"] = 1.0 - out.pop("one_minus_gamma")
    if "batch_size_pow" in out:
        out["batch_size"] = 2 ** out.pop("batch_size_pow")
    return out


# ---------------------------------------------------------------------------- validation
def _init_params(cls: type) -> set[str]:
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters.values()
        names |= {p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            break
    return names - {"self", "env", "policy", "_init_setup_model"}


def _algo_class(algo: str) -> type:
    import rl_zoo3.utils as zoo_utils

    register_with_rl_zoo()
    if algo not in zoo_utils.ALGOS:
        raise ZooConfigError(
            f"unknown --algo {algo!r}; allowed: {sorted(zoo_utils.ALGOS)}; the deck algorithms are {', '.join(DECK_ALGOS)}"
        )
    return zoo_utils.ALGOS[algo]


def _check_keys(where: str, given: dict[str, Any], allowed: set[str]) -> None:
    unknown = sorted(set(given) - allowed)
    if unknown:
        raise ZooConfigError(f"{where}: unknown key(s) {unknown}; allowed: {', '.join(sorted(allowed))}")


def _policy_class(algo_cls: type, policy: Any) -> type | None:
    if isinstance(policy, str) and "." in policy:
        from rl_zoo3.utils import get_class_by_name

        try:
            return get_class_by_name(policy)
        except (ImportError, AttributeError) as err:
            raise ZooConfigError(f"policy {policy!r} cannot be imported: {err}") from err
    aliases = getattr(algo_cls, "policy_aliases", {})
    if isinstance(policy, str):
        if policy not in aliases:
            raise ZooConfigError(f"policy {policy!r} is not known to {algo_cls.__name__}; allowed: "
                                 f"{sorted(aliases)} or a dotted class path")
        return aliases[policy]
    return None


def check_zoo_config(conf_file: str | Path, algo: str, env_id: str,
                     overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Validate the ``env_id`` section of a zoo YAML (plus ``-params``) for ``algo``.

    Returns the merged section. Raises :class:`ZooConfigError` naming the bad key and the allowed
    ones: unknown algorithm / policy / extractor arguments, a missing env section, a bad beta.
    """
    algo_cls = _algo_class(algo)  # first: a typo in --algo must not read as a missing zoo_configs/<algo>.yml
    path = Path(conf_file)
    if not path.is_file():
        raise ZooConfigError(f"--conf-file {str(path)!r} does not exist")
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict) or env_id not in data:
        sections = sorted(data) if isinstance(data, dict) else []
        raise ZooConfigError(f"{path}: no section for {env_id!r}; sections: {sections}")
    section = {**(data[env_id] or {}), **(overrides or {})}
    where = f"{path} [{env_id}]"
    _check_keys(where, section, set(ZOO_KEYS) | _init_params(algo_cls))
    policy_cls = _policy_class(algo_cls, section.get("policy", "MlpPolicy"))
    policy_kwargs = evaluated_yaml_value(where, "policy_kwargs", section.get("policy_kwargs"))
    evaluated_yaml_value(where, "replay_buffer_class", section.get("replay_buffer_class"))
    if isinstance(policy_kwargs, dict) and policy_cls is not None:
        _check_keys(f"{where} policy_kwargs", policy_kwargs, _init_params(policy_cls) - {"observation_space", "action_space", "lr_schedule"})
        fe_kwargs = policy_kwargs.get("features_extractor_kwargs")
        fe_cls = policy_kwargs.get("features_extractor_class") or _default_extractor(policy_cls)
        if isinstance(fe_kwargs, dict) and isinstance(fe_cls, type):
            _check_keys(f"{where} features_extractor_kwargs", fe_kwargs, _init_params(fe_cls) - {"observation_space"})
    if algo == "residual_sac":
        from embodied_algos.residual_sac.blending import BetaSchedule

        try:
            BetaSchedule.from_args(section.get("beta"), section.get("beta_free"), section.get("beta_contact"))
        except ValueError as err:
            raise ZooConfigError(f"{where}: {err}") from err
    return section


def evaluated_yaml_value(where: str, key: str, value: Any) -> Any:
    """A YAML string value evaluated exactly as rl_zoo3 will (in its exp_manager namespace)."""
    if not isinstance(value, str):
        return value
    import rl_zoo3.exp_manager as exp_manager

    try:
        return eval(value, dict(vars(exp_manager)))  # noqa: S307  (rl_zoo3 does the same)
    except Exception as err:  # a NameError/SyntaxError in the YAML string
        raise ZooConfigError(f"{where}: {key} {value!r} does not evaluate: {err}; "
                             f"names available besides Python's: {sorted(yaml_names())}") from err


def _default_extractor(policy_cls: type) -> type | None:
    param = inspect.signature(policy_cls.__init__).parameters.get("features_extractor_class")
    return param.default if param is not None and isinstance(param.default, type) else None


# ---------------------------------------------------------------------------- running
def _flag_value(argv: Sequence[str], *names: str) -> str | None:
    for i, tok in enumerate(argv):
        for name in names:
            if tok == name and i + 1 < len(argv):
                return argv[i + 1]
            if tok.startswith(name + "="):
                return tok.split("=", 1)[1]
    return None


def _hyperparam_overrides(argv: Sequence[str]) -> dict[str, Any]:
    import argparse

    from rl_zoo3.utils import StoreDict  # rl_zoo3's own key:value parser, for identical results

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("-params", "--hyperparams", type=str, nargs="+", action=StoreDict, default={})
    known, _ = parser.parse_known_args(list(argv))
    return known.hyperparams or {}


def zoo_train_argv(argv: Sequence[str]) -> list[str]:
    """rl_zoo3 train flags for ``embodied train ARGV``; the conf file defaults to ours.

    Validates the YAML section for ``--algo``/``--env`` first (:func:`check_zoo_config`).
    """
    argv = list(argv)
    algo = _flag_value(argv, "--algo")
    env_id = _flag_value(argv, "--env")
    if algo is None or env_id is None:
        raise ZooConfigError("embodied train needs --algo and --env")
    conf = _flag_value(argv, "--conf-file", "-conf", "--conf")
    if conf is None:
        conf = str(ZOO_CONFIGS / f"{algo}.yml")
        argv += ["--conf-file", conf]
    optimizing = "-optimize" in argv or "--optimize-hyperparameters" in argv
    check_train_config(conf, algo, env_id, _hyperparam_overrides(argv), optimizing)
    return argv


def check_train_config(conf_file: str | Path, algo: str, env_id: str, hyperparams: dict[str, Any] | None,
                       optimizing: bool) -> dict[str, Any]:  # fmt: skip
    """:func:`check_zoo_config` for a training run (``-params`` are checked unless ``optimizing``:
    the sampler then sets the tuned keys); with ``-optimize``, a ResidualSAC whose beta would
    ignore the sampled ``beta_contact`` is an error too. Returns the YAML section."""
    section = check_zoo_config(conf_file, algo, env_id, None if optimizing else hyperparams)
    if optimizing and algo == "residual_sac":
        from embodied_algos.residual_sac.blending import ignored_beta_settings

        beta = {**section, **(hyperparams or {})}.get("beta")
        if ignored_beta_settings(beta, beta_contact=0.5) is not None:
            raise ZooConfigError(f"{conf_file} [{env_id}]: -optimize tunes beta_contact, which beta {beta!r} would "
                                 f"ignore; to tune the blend use beta 'phase' (the default) or 'constant'")  # fmt: skip
    return section


class _Parser(Exception):
    """Carries the parser out of an rl_zoo3 entry point at its ``parse_args`` (:func:`zoo_parser`)."""

    def __init__(self, parser: Any) -> None:
        super().__init__("rl_zoo3 parser captured")
        self.parser = parser


def _zoo_entry(script: str) -> Any:
    """rl_zoo3's entry point of ``script`` (``train``, ``enjoy``, ``record_video``), a callable."""
    if script == "train":
        from rl_zoo3.train import train

        return train
    if script == "enjoy":
        from rl_zoo3.enjoy import enjoy

        return enjoy
    if script == "record_video":
        import runpy

        def entry() -> None:  # rl_zoo3's record_video is a __main__ script, not a function
            runpy.run_module("rl_zoo3.record_video", run_name="__main__")

        return entry
    raise ValueError(f"unknown rl_zoo3 script {script!r}; allowed: train, enjoy, record_video")


def zoo_parser(script: str) -> Any:
    """rl_zoo3's own ``argparse`` parser of ``script``, built by its entry point, which stops at
    its ``parse_args`` call: nothing of the script runs."""
    import argparse
    from unittest import mock

    register_with_rl_zoo()  # our algorithms are among --algo's choices

    def capture(self: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        raise _Parser(self)

    with mock.patch.object(argparse.ArgumentParser, "parse_args", capture):
        try:
            _zoo_entry(script)()
        except _Parser as found:
            return found.parser
    raise RuntimeError(f"rl_zoo3's {script} did not parse its flags")


def check_zoo_flags(script: str, argv: Sequence[str]) -> None:
    """Raise :class:`ZooConfigError` for a flag rl_zoo3's ``script`` does not take (naming it and
    the closest flag it does take) or a value its parser rejects: one line, where rl_zoo3 itself
    would print its whole usage block and exit."""
    import difflib

    parser = zoo_parser(script)
    command = f"embodied {script.replace('_', '-')}"
    algo = _flag_value(argv, "--algo") or "ALGO"
    listing = f"'{command} --algo {algo} --help' lists rl_zoo3's flags"

    def error(message: str) -> None:
        raise ZooConfigError(f"{message}; {listing}")

    parser.error = error  # this parser only: rl_zoo3 builds a new one when it runs
    try:
        _, extra = parser.parse_known_args([str(tok) for tok in argv])
    except ZooConfigError:
        raise
    except Exception as err:  # a value rl_zoo3's own action evaluates (StoreDict: Python text)
        raise ZooConfigError(f"rl_zoo3 {script}: {type(err).__name__}: {err}") from err
    flags = [tok for tok in extra if tok.startswith("-")]
    if flags:
        options = sorted(parser._option_string_actions)
        named = []
        for flag in flags:
            close = difflib.get_close_matches(flag.split("=", 1)[0], options, n=1, cutoff=0.6)
            named.append(repr(flag) + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise ZooConfigError(f"unknown flag{'s' if len(named) > 1 else ''} {', '.join(named)}; {listing}")
    if extra:
        raise ZooConfigError(f"unexpected argument(s) {extra}; {listing}")


def run_zoo(script: str, argv: Sequence[str]) -> int:
    """Run rl_zoo3's ``train``, ``enjoy`` or ``record_video`` entry point with ``argv``.

    With ``-h`` / ``--help`` in ``argv`` the script prints its own help (all of its flags) and
    nothing is checked. Python code trains through :func:`train_zoo` (or
    :func:`embodied_algos.api.train`), which also returns the run folder.
    """
    register_with_rl_zoo()
    wants_help = any(tok in ("-h", "--help") for tok in argv)
    entry = _zoo_entry(script)
    if not wants_help:
        check_zoo_flags(script, argv)
        if script == "train":
            argv = zoo_train_argv(argv)
        elif script == "enjoy":
            argv = headless_enjoy_argv(argv)
    with _argv(f"embodied {script.replace('_', '-')}", argv):
        entry()
    return 0


def window_unavailable() -> str | None:
    """Why rl_zoo3's ``enjoy`` could not open a window here (None: it can).

    Its window is Gymnasium's ``HumanRendering`` over our ``rgb_array`` frames, which needs
    pygame and, on Linux, a display.
    """
    if importlib.util.find_spec("pygame") is None:
        return "pygame is not installed (pip install pygame to watch in a window)"
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def headless_enjoy_argv(argv: Sequence[str], stream: Any = None) -> list[str]:
    """``enjoy``'s flags, with ``--no-render`` added (and one line on ``stream``, stderr, saying
    why) when no window can open: the episodes still run and print their returns; ``embodied
    record-video`` writes them to an MP4 instead."""
    argv = list(argv)
    reason = None if "--no-render" in argv else window_unavailable()
    if reason is not None:
        print(f"embodied enjoy: {reason}: running without a window (--no-render); "
              f"'embodied record-video' writes an MP4 instead", file=stream or sys.stderr)  # fmt: skip
        argv.append("--no-render")
    return argv


@contextlib.contextmanager
def _argv(prog: str, argv: Sequence[str]) -> Iterator[None]:
    """``sys.argv`` as rl_zoo3's scripts read it (``prog`` names the command in their help)."""
    saved = sys.argv
    sys.argv = [prog, *argv]
    try:
        yield
    finally:
        sys.argv = saved


@contextlib.contextmanager
def _recording_experiment_managers(made: list[Any]) -> Iterator[None]:
    """While inside, every ``ExperimentManager`` that rl_zoo3's ``train`` makes is appended to
    ``made`` (its ``save_path`` is the run folder: rl_zoo3 numbers it itself)."""
    import rl_zoo3.train as zoo_train

    base = zoo_train.ExperimentManager

    class Recording(base):  # type: ignore[misc, valid-type]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    zoo_train.ExperimentManager = Recording
    try:
        yield
    finally:
        zoo_train.ExperimentManager = base


#: rl_zoo3 train flags that :func:`train_zoo` sets from its own arguments, never from ``zoo_args``
OWN_TRAIN_FLAGS = {
    "--algo": "algo", "--env": "env_id", "-n": "n_timesteps", "--n-timesteps": "n_timesteps",
    "--seed": "seed", "-f": "log_folder", "--log-folder": "log_folder", "--conf-file": "conf_file",
    "-conf": "conf_file", "--conf": "conf_file", "--env-kwargs": "env_kwargs", "-params": "hyperparams",
    "--hyperparams": "hyperparams", "-P": "progress", "--progress": "progress",
}  # fmt: skip


def zoo_kv(flag: str, mapping: dict[str, Any]) -> list[str]:
    """``key:repr(value)`` tokens that rl_zoo3's ``StoreDict`` evaluates back to ``mapping``.

    Raises :class:`ZooConfigError` for a value whose ``repr`` does not evaluate back to it (an
    object rather than a literal): give rl_zoo3 a string it evaluates instead, e.g.
    ``policy_kwargs="dict(net_arch=[64, 64])"``.
    """
    import rl_zoo3.utils as zoo_utils

    out = []
    for key, value in mapping.items():
        text = repr(value)
        try:
            back = eval(text, dict(vars(zoo_utils)))  # noqa: S307  (what StoreDict does with it)
        except Exception:  # noqa: BLE001 - any failure means the value cannot travel as text
            back = _UNEQUAL
        if back != value:
            raise ZooConfigError(f"{flag} {key}={text}: rl_zoo3 reads values as Python text and this "
                                 f"one does not read back; give a literal or a string rl_zoo3 evaluates")
        out.append(f"{key}:{text}")
    return out


_UNEQUAL = object()


def train_zoo(algo: str, env_id: str, *, n_timesteps: int | None = None, seed: int = -1,
              log_folder: str | Path = "logs", conf_file: str | Path | None = None,
              env_kwargs: dict[str, Any] | None = None, hyperparams: dict[str, Any] | None = None,
              progress: bool = False, zoo_args: Sequence[str] = ()) -> Path:
    """Train ``algo`` on ``env_id`` with rl_zoo3's own ``train``; returns the run folder.

    Args:
        algo: any algorithm of rl_zoo3's table, ``residual_sac`` included.
        env_id: a Gymnasium id (e.g. ``embodied_envs/RJ45InsertionState-v0``).
        n_timesteps: the budget; None keeps the YAML's ``n_timesteps``.
        seed: rl_zoo3's ``--seed`` (a negative one lets rl_zoo3 draw it).
        log_folder: rl_zoo3 writes ``<log_folder>/<algo>/<env>_<k>`` with the next free ``k``.
        conf_file: the zoo YAML (default ``zoo_configs/<algo>.yml``), checked key by key first.
        env_kwargs: rl_zoo3's ``--env-kwargs``: they replace the YAML's ``env_kwargs`` (rl_zoo3's rule).
        hyperparams: rl_zoo3's ``-params``: override the YAML section key by key.
        progress: rl_zoo3's progress bar.
        zoo_args: any other rl_zoo3 train flags (``--eval-freq``, ``-optimize``, ...); the ones
            the arguments above set (:data:`OWN_TRAIN_FLAGS`) are an error here.

    Raises:
        ZooConfigError: a bad algo, config key or value, or a flag of :data:`OWN_TRAIN_FLAGS`
            in ``zoo_args``.
    """
    if n_timesteps is not None and (not is_int(n_timesteps, allow_numpy=True) or n_timesteps < 1):
        raise ZooConfigError(f"n_timesteps must be a positive integer (None: the YAML's), got {n_timesteps!r}")
    own = [tok for tok in zoo_args if str(tok).split("=", 1)[0] in OWN_TRAIN_FLAGS]
    if own:
        names = sorted({OWN_TRAIN_FLAGS[tok.split("=", 1)[0]] for tok in own})
        raise ZooConfigError(f"zoo_args {own}: these are set by the arguments {', '.join(names)}")
    register_with_rl_zoo()
    conf = str(conf_file) if conf_file is not None else str(ZOO_CONFIGS / f"{algo}.yml")
    argv = ["--algo", algo, "--env", env_id, "--conf-file", conf, "-f", str(log_folder), "--seed", str(int(seed))]
    if n_timesteps is not None:
        argv += ["-n", str(int(n_timesteps))]
    if env_kwargs:
        argv += ["--env-kwargs", *zoo_kv("env_kwargs", env_kwargs)]
    if hyperparams:
        argv += ["-params", *zoo_kv("hyperparams", hyperparams)]
    if progress:
        argv.append("--progress")
    argv += [str(tok) for tok in zoo_args]
    check_zoo_flags("train", argv)  # a typo in zoo_args: one line now, not rl_zoo3's usage block later
    optimizing = "-optimize" in zoo_args or "--optimize-hyperparameters" in zoo_args
    check_train_config(conf, algo, env_id, hyperparams, optimizing)
    entry = _zoo_entry("train")

    made: list[Any] = []
    with _recording_experiment_managers(made), _argv("embodied train", argv):
        entry()
    if not made:
        raise RuntimeError("rl_zoo3's train made no ExperimentManager: no run folder to return")
    return Path(made[-1].save_path)
