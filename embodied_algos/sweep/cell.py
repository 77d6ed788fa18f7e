"""One sweep cell through the code path of the ``embodied`` command: ``train`` then ``eval``.

:func:`cell_calls` gives the arguments of :func:`embodied_algos.api.train` and
:func:`embodied_algos.api.evaluate` (the functions the command runs); :func:`run_cell` calls them
in-process with the cell's own log folder (``<runs>/<cell_id>/``, emptied first, so the run folder
is always ``..._1``) and returns the record that becomes ``cells/<cell_id>.json``. It never
raises: a failure is a record with ``status: failed``, the error (the exception itself, not text
read back from stderr) and the traceback. The record also holds :func:`cell_argv`, the two
``embodied`` command lines that do the same by hand.

With ``resume``, an EDPF-BDR cell whose training was interrupted (its folder holds a run with a
readable checkpoint, but the cell has no finished JSON) continues that run with
``embodied train --resume`` instead of starting over; the checkpoint resumes exactly, so the cell's
result is the one an uninterrupted run gives (:func:`resumable_run`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import platform
import shutil
import subprocess
import time
import traceback
from pathlib import Path
from typing import Any

from embodied_algos import api
from embodied_algos.api import find_run_dir
from embodied_algos.sweep.config import DECK_ALGOS, PLANNER

#: rows of a run's progress.csv kept in the cell JSON (evenly thinned beyond this)
MAX_CURVE_POINTS = 200
#: characters of the cell's log kept in a failed cell's JSON
LOG_TAIL = 4000


def _kv(mapping: dict[str, Any]) -> list[str]:
    """``key:repr(value)``: parsed back to the same value by our parser and rl_zoo3's (``eval``)."""
    return [f"{k}:{v!r}" for k, v in mapping.items()]


def cell_calls(config: dict[str, Any], log_folder: str | Path, eval_json: str | Path,
               run_dir: str | Path | None = None,
               resume_from: str | Path | None = None) -> tuple[dict[str, Any] | None, dict[str, Any]]:  # fmt: skip
    """``(train kwargs or None for the planner, evaluate kwargs)`` for :mod:`embodied_algos.api`.

    ``run_dir`` is the folder ``train`` returned (needed to evaluate a trained algorithm).
    ``resume_from`` is an interrupted EDPF-BDR run of this cell: the train call continues it
    (``resume``; the run's own ``config.json`` holds the env kwargs, hyperparameters and seed).
    Both mappings hold only JSON values (they go into the cell's record).
    """
    algo, env = config["algo"], config["env"]
    ev = config["eval"]
    train: dict[str, Any] | None = None
    if resume_from is not None:
        if algo != "edpf_bdr":
            raise ValueError(f"only edpf_bdr runs can be resumed, not {algo!r}")
        train = {"algo": algo, "env": env, "n_timesteps": int(config["n_timesteps"]),
                 "resume": str(resume_from), "progress": False}  # fmt: skip
    elif algo != PLANNER:
        train = {"algo": algo, "env": env, "n_timesteps": int(config["n_timesteps"]),
                 "seed": int(config["seed"]), "log_folder": str(log_folder),
                 "conf_file": str(Path(config["conf_file"]).resolve()) if config.get("conf_file") else None,
                 "env_kwargs": dict(config.get("env_kwargs") or {}),
                 "hyperparams": dict(config.get("hyperparams") or {}),
                 "progress": False,  # the sweep shows progress over cells
                 "zoo_args": [str(a) for a in config.get("train_args", [])]}  # fmt: skip
    seed = ev["seed"]
    if algo == PLANNER:
        seed = seed + 1000 * int(config["seed"])  # the planner is not trained: the seed picks the episodes
    evaluate: dict[str, Any] = {"run_dir": None if run_dir is None else str(run_dir), "algo": algo,
                                "env": env, "n_episodes": int(ev["n_episodes"]), "seed": int(seed),
                                "stochastic": bool(ev.get("stochastic", False)), "out": str(eval_json),
                                "progress": False}  # fmt: skip
    if algo not in DECK_ALGOS:
        if algo != PLANNER:
            evaluate["model"] = ev.get("model", "best")
        env_kwargs = dict(config.get("env_kwargs") or {}) if algo == PLANNER else {}  # a run keeps its own
        env_kwargs.update(ev.get("env_kwargs", {}))
        if env_kwargs:
            evaluate["env_kwargs"] = env_kwargs
    return train, evaluate


def train_command(call: dict[str, Any]) -> list[str]:
    """The ``embodied train`` command line that does what ``api.train(**call)`` does."""
    argv = ["train", "--algo", call["algo"], "--env", call["env"]]
    if call.get("n_timesteps") is not None:
        argv += ["-n", str(call["n_timesteps"])]
    if call.get("resume") is not None:
        return [*argv, "--resume", str(call["resume"]), "--no-progress"]
    if call.get("seed") is not None:
        argv += ["--seed", str(call["seed"])]
    argv += ["-f", str(call.get("log_folder", "logs"))]
    if call.get("conf_file"):
        argv += ["--conf-file", str(call["conf_file"])]
    if call.get("env_kwargs"):
        argv += ["--env-kwargs", *_kv(call["env_kwargs"])]
    if call.get("hyperparams"):
        argv += ["-params", *_kv(call["hyperparams"])]
    deck = call["algo"] in DECK_ALGOS
    if deck and not call.get("progress", True):
        argv.append("--no-progress")
    if not deck and call.get("progress"):
        argv.append("--progress")
    return argv + [str(a) for a in call.get("zoo_args", [])]


def eval_command(call: dict[str, Any]) -> list[str]:
    """The ``embodied eval`` command line that does what ``api.evaluate(**call)`` does."""
    argv = ["eval", "--algo", call["algo"], "--env", call["env"], "--n-episodes", str(call["n_episodes"]),
            "--seed", str(call["seed"]), "--json", str(call["out"])]  # fmt: skip
    if call.get("run_dir") is not None:
        argv += ["--folder", str(call["run_dir"])]
    if "model" in call:
        argv += ["--model", call["model"]]
    if call.get("env_kwargs"):
        argv += ["--env-kwargs", *_kv(call["env_kwargs"])]
    if call.get("stochastic"):
        argv.append("--stochastic")
    return argv


def cell_argv(config: dict[str, Any], log_folder: str | Path, eval_json: str | Path,
              run_dir: str | Path | None = None,
              resume_from: str | Path | None = None) -> tuple[list[str] | None, list[str]]:  # fmt: skip
    """``(train argv or None for the planner, eval argv)``: the ``embodied`` command lines that
    do what the cell's :func:`cell_calls` do (recorded in the cell's JSON, to rerun it by hand)."""
    train, evaluate = cell_calls(config, log_folder, eval_json, run_dir, resume_from)
    return (None if train is None else train_command(train)), eval_command(evaluate)


def resumable_run(cell_folder: str | Path, config: dict[str, Any]) -> tuple[Path, dict[str, Any]] | None:
    """An interrupted EDPF-BDR run in ``cell_folder`` that ``--resume`` can continue, or None.

    Returns ``(run folder, {"iteration", "frames", "train_s"})``: where its checkpoint stands and the
    training seconds ``progress.csv`` had logged by then. Other algorithms (rl_zoo3 and BenchMARL
    runs have no exact resume here), a missing or unreadable checkpoint, or one of another seed give
    None: the cell starts over.
    """
    if config.get("algo") != "edpf_bdr":
        return None
    from embodied_algos.edpf_bdr.trainer import CHECKPOINT, CheckpointError, read_checkpoint

    try:
        run = find_run_dir(cell_folder, "edpf_bdr")
        ckpt = read_checkpoint(run / CHECKPOINT)
    except (FileNotFoundError, CheckpointError):
        return None
    if int(ckpt["seed"]) != int(config["seed"]):
        return None
    iteration = int(ckpt["iteration"])
    curve = read_curve(run, max_points=10**9)
    train_s = next((t for it, t in zip(curve.get("iteration", []), curve.get("time_s", [])) if it == iteration), 0.0)
    return run, {"iteration": iteration, "frames": int(ckpt["frames"]), "train_s": float(train_s)}


def local_run_dir(sweep: str | Path, run_dir: str) -> Path:
    """A cell's run folder under this copy of the sweep folder ``sweep``.

    A cell JSON records the absolute ``run_dir`` of the machine it ran on; once the sweep folder is
    moved or copied, the same ``runs/<cell_id>/...`` path is found under ``sweep`` instead.
    """
    path = Path(run_dir)
    if path.is_dir():
        return path
    parts = path.parts
    if "runs" in parts:
        return Path(sweep) / Path(*parts[parts.index("runs") :])
    raise FileNotFoundError(f"run folder {run_dir} does not exist")


def read_curve(run_dir: str | Path, max_points: int = MAX_CURVE_POINTS) -> dict[str, list[float]]:
    """The run's ``progress.csv`` as columns of floats (at most ``max_points`` rows, ends kept)."""
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        return _read_evaluations(Path(run_dir) / "evaluations.npz", max_points)
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    if len(rows) > max_points:
        step = (len(rows) - 1) / (max_points - 1)
        rows = [rows[round(i * step)] for i in range(max_points)]
    out: dict[str, list[float]] = {}
    for col in rows[0]:
        try:
            out[col] = [float(r[col]) if r[col] not in ("", None) else math.nan for r in rows]
        except ValueError:
            continue  # a text column
    return out


def _read_evaluations(path: Path, max_points: int) -> dict[str, list[float]]:
    """SB3's ``EvalCallback`` file (rl_zoo3 runs): timesteps, mean eval return and success."""
    if not path.is_file():
        return {}
    import numpy as np

    with np.load(path) as data:
        out = {"frames": data["timesteps"].astype(float).tolist(),
               "eval_return": data["results"].mean(axis=1).astype(float).tolist()}  # fmt: skip
        if "successes" in data and len(data["successes"]) == len(data["timesteps"]):
            out["eval_success"] = np.asarray(data["successes"], float).mean(axis=1).tolist()
    n = len(out["frames"])
    if n > max_points:
        idx = [round(i * (n - 1) / (max_points - 1)) for i in range(max_points)]
        out = {k: [v[i] for i in idx] for k, v in out.items()}
    return out


class _Tee(io.TextIOBase):
    """Writes to the cell's log file and keeps a copy (for a failed cell's error text)."""

    def __init__(self, fh: Any) -> None:
        self.fh, self.buf = fh, io.StringIO()

    def write(self, s: str) -> int:
        self.fh.write(s)
        self.buf.write(s)
        return len(s)

    def flush(self) -> None:
        self.fh.flush()


def git_commit() -> str | None:
    """The commit of the checkout this package runs from, or None outside a git checkout."""
    with contextlib.suppress(Exception):
        root = Path(__file__).resolve().parents[2]
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        if out.returncode == 0:
            return out.stdout.strip()
    return None


def _cpuinfo(field: str) -> str | None:
    """The first ``field : value`` of ``/proc/cpuinfo`` (None where there is no such file or field)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(field):
                return line.split(":", 1)[1].strip()
    return None


def cpu_model() -> str:
    """The CPU's model name (floating-point results of long training runs can differ between CPUs)."""
    return _cpuinfo("model name") or platform.processor() or platform.machine()


#: vector-instruction flags that change which oneDNN / MKL kernels run, hence the float results
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_tile")


def cpu_simd() -> list[str]:
    """The CPU's vector-instruction flags among :data:`SIMD_FLAGS` (empty where unknown).

    Two CPUs with the same model name can differ here; oneDNN picks its kernels by them, and a
    long training run with the same seed gives different weights on AVX2 and AVX-512 kernels
    (``scripts/determinism_check.py``).
    """
    present = set((_cpuinfo("flags") or "").split())
    return [flag for flag in SIMD_FLAGS if flag in present]


def _versions() -> dict[str, str]:
    import embodied_envs

    out = {"embodied_envs": embodied_envs.__version__, "python": platform.python_version()}
    for mod in ("torch", "ray"):
        with contextlib.suppress(Exception):
            out[mod] = __import__(mod).__version__
    return out


def run_cell(cell: dict[str, Any], runs_root: str | Path, torch_threads: int = 1,
             resume: bool = False) -> dict[str, Any]:  # fmt: skip
    """Train and evaluate one cell (a :meth:`Cell.to_dict`); the record for ``cells/<id>.json``.

    The cell's folder ``<runs_root>/<cell_id>/`` is emptied first and holds the run folder, the
    eval JSON and ``cell.log`` (everything training and evaluation printed). With ``resume``, an
    interrupted EDPF-BDR run there is continued instead (:func:`resumable_run`); the record then
    says so under ``resumed``, and ``timings.train_s`` adds the training seconds before the resume.
    """
    t0 = time.time()
    record: dict[str, Any] = {**cell, "status": "running", "error": None, "traceback": None,
                              "host": platform.node(), "cpu": cpu_model(), "cpu_simd": cpu_simd(), "pid": os.getpid(),
                              "versions": _versions(), "git_commit": git_commit()}  # fmt: skip
    timings: dict[str, Any] = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(t0))}
    record["timings"] = timings
    folder = Path(runs_root).resolve() / cell["cell_id"]
    config = cell["config"]
    partial = resumable_run(folder, config) if resume else None
    if partial is None:
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
    eval_json = folder / "eval.json"
    with contextlib.suppress(Exception):
        import torch

        torch.set_num_threads(torch_threads)
    with (folder / "cell.log").open("a" if partial else "w") as log:
        out, err = _Tee(log), _Tee(log)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                train, _ = cell_calls(config, folder, eval_json, resume_from=partial[0] if partial else None)
                run_dir = None
                if partial is not None:
                    record["resumed"] = {"run_dir": str(partial[0]), **partial[1]}
                    print(f"resuming the interrupted run at iteration {partial[1]['iteration']} "
                          f"({partial[1]['frames']} frames)", flush=True)  # fmt: skip
                if train is not None:
                    record["train_call"], record["train_argv"] = train, train_command(train)
                    print("$ embodied " + " ".join(record["train_argv"]), flush=True)
                    t = time.time()
                    run_dir = api.train(**train)
                    timings["train_s"] = time.time() - t + (partial[1]["train_s"] if partial else 0.0)
                    record["run_dir"] = str(run_dir)
                _, evaluate = cell_calls(config, folder, eval_json, run_dir)
                record["eval_call"], record["eval_argv"] = evaluate, eval_command(evaluate)
                print("$ embodied " + " ".join(record["eval_argv"]), flush=True)
                t = time.time()
                api.evaluate(**evaluate)
                timings["eval_s"] = time.time() - t
            result = json.loads(eval_json.read_text())  # as written (tuples become lists)
            if len(result.get("episodes", [])) > 200:
                result.pop("episodes")  # keep cell JSONs small; eval.json in the run folder has them
            record["eval"] = result
            record["curve"] = read_curve(run_dir) if run_dir is not None else {}
            record["status"] = "ok"
        except Exception as exc:  # noqa: BLE001 - a failed cell is a result, never a crash of the sweep
            record["status"] = "failed"
            record["error"] = f"{type(exc).__name__}: {exc}"
            record["traceback"] = traceback.format_exc()
    if record["status"] == "failed":
        record["log_tail"] = (folder / "cell.log").read_text(errors="replace")[-LOG_TAIL:]
    timings["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    timings["total_s"] = time.time() - t0
    record["log"] = str(folder / "cell.log")
    return record
