"""Load a model and its env kwargs from an rl_zoo3 run folder.

rl_zoo3 writes ``<log-folder>/<algo>/<env-name>_<k>/`` with ``<env-name>.zip`` (the final model),
``best_model.zip`` (when ``--eval-freq`` evaluations ran) and ``<env-name>/{config,args}.yml``
(the hyperparameters and the command-line arguments, env kwargs included).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

MODEL_CHOICES = ("best", "last")


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    with open(path) as f:
        data = yaml.load(f, Loader=yaml.UnsafeLoader)  # rl_zoo3 writes OrderedDicts this way
    return dict(data or {})


def run_env_kwargs(folder: str | Path) -> dict[str, Any]:
    """The env kwargs a run was trained with (YAML ``env_kwargs`` updated by ``--env-kwargs``)."""
    folder = Path(folder)
    out: dict[str, Any] = {}
    for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
        config, args = _read_yaml(sub / "config.yml"), _read_yaml(sub / "args.yml")
        out.update(config.get("env_kwargs") or {})
        out.update(args.get("env_kwargs") or {})
    return out


def read_zoo_args(folder: str | Path) -> dict[str, Any]:
    """The command-line arguments rl_zoo3 saved for a run (``<env-name>/args.yml``; empty if none)."""
    for sub in sorted(p for p in Path(folder).iterdir() if p.is_dir()):
        args = _read_yaml(sub / "args.yml")
        if args:
            return args
    return {}


def run_seed(folder: str | Path) -> int | None:
    """The ``--seed`` a run was trained with (from its ``args.yml``), ``None`` if it has none."""
    seed = read_zoo_args(folder).get("seed")
    return None if seed is None else int(seed)


def model_path(folder: str | Path, which: str = "best") -> Path:
    """``best_model.zip`` (falls back to the final model when no evaluation ran) or the final one."""
    if which not in MODEL_CHOICES:
        raise ValueError(f"which={which!r} is not valid; allowed: {list(MODEL_CHOICES)}")
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"run folder {folder} does not exist")
    best = folder / "best_model.zip"
    finals = sorted(p for p in folder.glob("*.zip") if p.name != "best_model.zip")
    if which == "best" and best.is_file():
        return best
    if finals:
        return finals[0]
    if best.is_file():
        return best
    raise FileNotFoundError(f"no model .zip in {folder} (expected rl_zoo3's <env>.zip or best_model.zip)")


def load_zoo_run(folder: str | Path, algo: str, which: str = "best") -> tuple[Any, dict[str, Any]]:
    """``(model, env_kwargs)`` of an rl_zoo3 run of ``algo`` (any algorithm in rl_zoo3's table)."""
    from embodied_algos.zoo import _algo_class

    model = _algo_class(algo).load(model_path(folder, which), device="cpu")
    return model, run_env_kwargs(folder)
