"""The sweep YAML (``experiments/<name>.yml``): checked key by key, expanded into cells.

A sweep is a base cell, a grid of named axes, and a list of seeds::

    name: deck_main
    algo: edpf_bdr
    env: embodied_envs/DeckSwarm-v0
    n_timesteps: 500000              # the training budget of every cell (frames / timesteps)
    env_kwargs: {layout: small}
    hyperparams: {torch_threads: 1}
    eval: {n_episodes: 20, seed: 10000}
    seeds: [0, 1, 2]
    grid:
      N:                             # an axis over one parameter: labels are the values
        param: env_kwargs.num_agents
        values: [2, 4, 6, 8]
      D_target:                      # an axis of named variants: each sets one or more parameters
        variants:
          unconstrained: {hyperparams.diversity_control: unconstrained}
          "0": {hyperparams.D_target: 0.0}
    paper:                           # optional: the paper's numbers, shown beside ours
      source: "Table 1"
      entries:
        - {N: 2, D_target: unconstrained, success_rate: 28.73}
    report:                          # optional: what the report shows
      metrics: [{name: success_rate, label: "success (%)", scale: 100}, cumulative_reward_mean]
      curves: [success_rate, D_current, lambda]
      pivot: {rows: N, columns: D_target}

A sweep can extend another one (``extends: deck_main.yml``, a path relative to its own file): it
starts from that file's top-level keys and each key it sets replaces the parent's whole value (no
deep merge, so what a cell runs stays readable from the two files). It must set its own ``name``.
A reduced-budget copy of a grid is then just ``name``, ``extends`` and ``n_timesteps``; its cells
are the same configurations the parent's would be at that budget.

The cells are the product of the axes (in YAML order) times the seeds (innermost). A cell's id is a
hash of its resolved configuration (algo, env, conf file, env kwargs, hyperparameters, budget, extra
train flags, eval settings, seed), so it is stable across runs and machines and changes exactly
when the cell's configuration does; cells that differ only in the seed share a ``group_id``.

Every key is checked: an unknown one is a :class:`SweepConfigError` naming the allowed keys. The
algorithm's own hyperparameters are checked by ``embodied train`` itself when the cell runs (a bad
one fails that cell, not the sweep).
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import re
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import yaml

from embodied_algos import DECK_ALGOS
from embodied_algos.edpf_bdr.config import ConfigError
from embodied_envs.registration import DECK_ENV_ID
from embodied_envs.typechecks import is_int, is_number

#: the algorithm that needs no training: ``embodied eval --algo planner``
PLANNER = "planner"
#: top-level keys of a sweep file
TOP_KEYS = ("name", "extends", "description", "algo", "env", "conf_file", "n_timesteps", "env_kwargs", "hyperparams",
            "train_args", "eval", "seeds", "grid", "paper", "report", "fresh_worker", "cpus_per_cell")  # fmt: skip
#: the per-cell fields (top level = the base cell; an axis overrides them)
CELL_KEYS = ("algo", "env", "conf_file", "n_timesteps", "env_kwargs", "hyperparams", "train_args", "eval")
#: keys of ``eval``
EVAL_KEYS = ("n_episodes", "seed", "model", "stochastic", "env_kwargs")
#: keys of a grid axis (``param`` + ``values``, or ``variants``)
AXIS_KEYS = ("param", "values", "variants")
PAPER_KEYS = ("source", "note", "entries")
REPORT_KEYS = ("metrics", "curves", "targets", "pivot", "x")
METRIC_KEYS = ("name", "label", "scale", "bounds")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class SweepConfigError(ConfigError):
    """A sweep YAML key or value that is unknown or invalid."""


@dataclass(frozen=True)
class Cell:
    """One train + eval run of a sweep: its configuration, its axis labels and its seed."""

    cell_id: str
    group_id: str
    labels: dict[str, str]
    config: dict[str, Any]

    @property
    def seed(self) -> int:
        return int(self.config["seed"])

    @property
    def algo(self) -> str:
        return str(self.config["algo"])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (what ``sweep.json`` and the cell JSON store)."""
        return {"cell_id": self.cell_id, "group_id": self.group_id, "labels": dict(self.labels),
                "config": copy.deepcopy(self.config)}  # fmt: skip


@dataclass
class SweepConfig:
    """A parsed, checked sweep file."""

    name: str
    base: dict[str, Any]
    seeds: list[int]
    axes: dict[str, dict[str, dict[str, Any]]]  # axis -> label -> {dotted key: value}
    description: str = ""
    paper: dict[str, Any] = field(default_factory=dict)
    report: dict[str, Any] = field(default_factory=dict)
    fresh_worker: bool = False
    cpus_per_cell: float = 1.0
    raw: dict[str, Any] = field(default_factory=dict)
    text: str = ""
    path: str = ""
    #: the files this one extends, nearest first (``extends:``, resolved); ``raw`` is the merged mapping
    parents: list[str] = field(default_factory=list)


def _unknown(where: str, keys: Any, allowed: tuple[str, ...]) -> None:
    for k in keys:
        if k not in allowed:
            close = difflib.get_close_matches(str(k), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SweepConfigError(f"{where}: unknown key {k!r}{hint}; allowed: {', '.join(allowed)}")


def _mapping(where: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SweepConfigError(f"{where} must be a mapping, got {value!r}")
    return dict(value)


def _positive_int(where: str, value: Any) -> int:
    if isinstance(value, float) and value.is_integer():
        value = int(value)  # 5.0e5 in YAML
    if not is_int(value) or value < 1:
        raise SweepConfigError(f"{where} must be a positive integer, got {value!r}")
    return value


def _set_dotted(cell: dict[str, Any], key: str, value: Any, where: str) -> None:
    """Apply one override (``algo``, ``env_kwargs.num_agents``, ``eval.env_kwargs.friction``, ...)."""
    parts = key.split(".")
    head = parts[0]
    _unknown(where, [head], CELL_KEYS)
    if len(parts) == 1:
        if head in ("env_kwargs", "hyperparams", "eval") and isinstance(value, dict):
            cell[head] = {**cell.get(head, {}), **value}  # a mapping merges into the base one
        else:
            cell[head] = copy.deepcopy(value)
        return
    if head not in ("env_kwargs", "hyperparams", "eval"):
        raise SweepConfigError(f"{where}: {key!r}: only env_kwargs, hyperparams and eval have sub-keys")
    target = cell.setdefault(head, {})
    if head == "eval":
        _unknown(f"{where}: {key!r}", [parts[1]], EVAL_KEYS)
        if len(parts) > 2:
            if parts[1] != "env_kwargs" or len(parts) != 3:
                raise SweepConfigError(f"{where}: {key!r}: only eval.env_kwargs.<key> goes deeper")
            target.setdefault("env_kwargs", {})[parts[2]] = copy.deepcopy(value)
            return
    elif len(parts) != 2:
        raise SweepConfigError(f"{where}: {key!r}: expected {head}.<key>")
    target[parts[1]] = copy.deepcopy(value)


def _parse_axis(name: str, spec: Any) -> dict[str, dict[str, Any]]:
    where = f"grid.{name}"
    if not isinstance(spec, dict):
        raise SweepConfigError(f"{where} must be a mapping with 'param' + 'values' or 'variants'")
    _unknown(where, spec, AXIS_KEYS)
    if "variants" in spec:
        if "param" in spec or "values" in spec:
            raise SweepConfigError(f"{where}: give either 'variants' or 'param' + 'values', not both")
        variants = spec["variants"]
        if not isinstance(variants, dict) or not variants:
            raise SweepConfigError(f"{where}.variants must be a non-empty mapping of label -> overrides")
        out: dict[str, dict[str, Any]] = {}
        for label, overrides in variants.items():
            out[str(label)] = _mapping(f"{where}.variants.{label}", overrides)
        return out
    if "param" not in spec or "values" not in spec:
        raise SweepConfigError(f"{where} needs 'param' and 'values' (or 'variants')")
    values = spec["values"]
    if not isinstance(values, list) or not values:
        raise SweepConfigError(f"{where}.values must be a non-empty list, got {values!r}")
    labels = [str(v) for v in values]
    if len(set(labels)) != len(labels):
        raise SweepConfigError(f"{where}.values has duplicates: {values!r}")
    return {str(v): {str(spec["param"]): v} for v in values}


def _check_cell(cell: dict[str, Any], where: str) -> None:
    """Checks that need the resolved cell: algo/env pairing, budget, eval keys, flag lists."""
    for k in ("algo", "env"):
        if not isinstance(cell.get(k), str) or not cell[k]:
            raise SweepConfigError(f"{where}: '{k}' must be set (a string), got {cell.get(k)!r}")
    algo, env = cell["algo"], cell["env"]
    if algo in DECK_ALGOS and env != DECK_ENV_ID:
        raise SweepConfigError(f"{where}: algo {algo!r} needs env {DECK_ENV_ID!r}, got {env!r}")
    if algo not in DECK_ALGOS and env == DECK_ENV_ID:
        raise SweepConfigError(f"{where}: algo {algo!r} is not a deck algorithm; allowed: {', '.join(DECK_ALGOS)}")
    if algo == PLANNER:
        if cell.get("hyperparams") or cell.get("train_args"):
            raise SweepConfigError(f"{where}: the planner is not trained: no hyperparams or train_args")
        cell.pop("n_timesteps", None)  # a base budget does not apply to it
    else:
        if "n_timesteps" not in cell:
            raise SweepConfigError(f"{where}: 'n_timesteps' (the training budget) must be set")
        cell["n_timesteps"] = _positive_int(f"{where}: n_timesteps", cell["n_timesteps"])
    for k in ("env_kwargs", "hyperparams", "eval"):
        cell[k] = _mapping(f"{where}: {k}", cell.get(k))
    _unknown(f"{where}: eval", cell["eval"], EVAL_KEYS)
    ev = cell["eval"]
    ev["n_episodes"] = _positive_int(f"{where}: eval.n_episodes", ev.get("n_episodes", 20))
    if not is_int(ev.get("seed", 10_000)):
        raise SweepConfigError(f"{where}: eval.seed must be an integer, got {ev['seed']!r}")
    ev.setdefault("seed", 10_000)
    if ev.get("model", "best") not in ("best", "last"):
        raise SweepConfigError(f"{where}: eval.model={ev['model']!r}; allowed: best, last")
    if not isinstance(ev.get("stochastic", False), bool):
        raise SweepConfigError(f"{where}: eval.stochastic must be true or false, got {ev['stochastic']!r}")
    if ev.get("env_kwargs"):
        if algo in DECK_ALGOS:
            raise SweepConfigError(f"{where}: eval.env_kwargs is for insertion runs only (a deck eval uses the run's)")
        ev["env_kwargs"] = _mapping(f"{where}: eval.env_kwargs", ev["env_kwargs"])
    else:
        ev.pop("env_kwargs", None)
    args = cell.get("train_args", [])
    if not isinstance(args, list) or not all(isinstance(a, str | int | float) for a in args):
        raise SweepConfigError(f"{where}: train_args must be a list of command-line tokens, got {args!r}")
    cell["train_args"] = [str(a) for a in args]
    if cell["train_args"] and algo in DECK_ALGOS:
        raise SweepConfigError(f"{where}: train_args are rl_zoo3 train flags; {algo!r} is trained here "
                               f"(set its settings with hyperparams and env_kwargs)")  # fmt: skip
    if cell.get("conf_file") is not None and not isinstance(cell["conf_file"], str):
        raise SweepConfigError(f"{where}: conf_file must be a path string, got {cell['conf_file']!r}")
    cell.setdefault("conf_file", None)


def _check_bounds(where: str, bounds: Any) -> list[float | None]:
    """``[low, high]`` in the eval JSON's units (before ``scale``); either end may be null (open)."""
    ok = isinstance(bounds, list) and len(bounds) == 2 and all(b is None or is_number(b) for b in bounds)
    if not ok or (None not in bounds and bounds[0] >= bounds[1]):
        raise SweepConfigError(f"{where}: bounds must be [low, high] with low < high (null for an open end), "
                               f"got {bounds!r}")
    return [None if b is None else float(b) for b in bounds]


def _check_report(report: dict[str, Any], axes: list[str]) -> dict[str, Any]:
    _unknown("report", report, REPORT_KEYS)
    out: dict[str, Any] = {}
    if "metrics" in report:
        metrics = report["metrics"]
        if not isinstance(metrics, list) or not metrics:
            raise SweepConfigError("report.metrics must be a non-empty list of names or {name, label, scale, bounds}")
        out["metrics"] = []
        for m in metrics:
            m = {"name": m} if isinstance(m, str) else _mapping("report.metrics[]", m)
            _unknown("report.metrics[]", m, METRIC_KEYS)
            if not isinstance(m.get("name"), str):
                raise SweepConfigError(f"report.metrics[]: 'name' must be a string, got {m.get('name')!r}")
            scale = m.get("scale", 1.0)
            if not is_number(scale):
                raise SweepConfigError(f"report.metrics[{m['name']}]: scale must be a number, got {scale!r}")
            entry = {"name": m["name"], "label": str(m.get("label", m["name"])), "scale": float(scale)}
            if "bounds" in m:
                entry["bounds"] = _check_bounds(f"report.metrics[{m['name']}]", m["bounds"])
            out["metrics"].append(entry)
    if "curves" in report:
        curves = report["curves"]
        if not isinstance(curves, list) or not all(isinstance(c, str) for c in curves):
            raise SweepConfigError(f"report.curves must be a list of progress.csv column names, got {curves!r}")
        out["curves"] = list(curves)
    if "targets" in report:
        targets = _mapping("report.targets", report["targets"])
        for col, key in targets.items():
            if col not in out.get("curves", []):
                raise SweepConfigError(f"report.targets: {col!r} is not one of report.curves {out.get('curves', [])}")
            if not isinstance(key, str) or key.split(".")[0] not in CELL_KEYS:
                raise SweepConfigError(
                    f"report.targets.{col}: expected a dotted cell key such as hyperparams.D_target, got {key!r}"
                )
        out["targets"] = targets
    if "pivot" in report:
        pivot = _mapping("report.pivot", report["pivot"])
        _unknown("report.pivot", pivot, ("rows", "columns"))
        for k in ("rows", "columns"):
            if pivot.get(k) not in axes:
                raise SweepConfigError(f"report.pivot.{k}={pivot.get(k)!r}; allowed: the grid axes {axes}")
        if pivot["rows"] == pivot["columns"]:
            raise SweepConfigError("report.pivot: rows and columns must be different axes")
        out["pivot"] = pivot
    if "x" in report:
        if report["x"] not in axes:
            raise SweepConfigError(f"report.x={report['x']!r}; allowed: the grid axes {axes}")
        out["x"] = report["x"]
    return out


def _check_paper(paper: dict[str, Any], axes: dict[str, dict[str, Any]], report: dict[str, Any]) -> dict[str, Any]:
    _unknown("paper", paper, PAPER_KEYS)
    entries = paper.get("entries", [])
    if not isinstance(entries, list):
        raise SweepConfigError("paper.entries must be a list of {<axis>: <label>, ..., <metric>: <value>}")
    metric_names = [m["name"] for m in report.get("metrics", [])]
    seen: set[tuple[str, ...]] = set()
    for i, entry in enumerate(entries):
        entry = _mapping(f"paper.entries[{i}]", entry)
        for axis, labels in axes.items():
            if axis not in entry:
                raise SweepConfigError(f"paper.entries[{i}] must name every grid axis; missing {axis!r}")
            if str(entry[axis]) not in labels:
                raise SweepConfigError(
                    f"paper.entries[{i}]: {axis}={entry[axis]!r} is not a label of that axis; allowed: {list(labels)}"
                )
        key = tuple(str(entry[a]) for a in axes)
        if key in seen:
            raise SweepConfigError(f"paper.entries[{i}] repeats the group {dict(zip(axes, key))}")
        seen.add(key)
        for k, v in entry.items():
            if k in axes:
                continue
            if metric_names and k not in metric_names:
                raise SweepConfigError(f"paper.entries[{i}]: unknown metric {k!r}; allowed: {metric_names}")
            if not is_number(v):
                raise SweepConfigError(f"paper.entries[{i}]: {k} must be a number, got {v!r}")
    return {"source": str(paper.get("source", "")), "note": str(paper.get("note", "")), "entries": entries}


def parse_sweep(data: Any, text: str = "", path: str = "") -> SweepConfig:
    """Check a loaded sweep mapping and return its :class:`SweepConfig`."""
    if not isinstance(data, dict):
        raise SweepConfigError(f"{path or 'sweep'}: the top level must be a mapping")
    _unknown(path or "sweep", data, TOP_KEYS)
    if "extends" in data:
        raise SweepConfigError(f"{path or 'sweep'}: 'extends' names a file; load the sweep with load_sweep(path)")
    name = data.get("name")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise SweepConfigError(f"name must be a folder-safe string ([A-Za-z0-9_.-]), got {name!r}")
    seeds = data.get("seeds")
    if (not isinstance(seeds, list) or not seeds
            or not all(is_int(s) for s in seeds)):  # fmt: skip
        raise SweepConfigError(f"seeds must be a non-empty list of integers, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise SweepConfigError(f"seeds has duplicates: {seeds}")
    base = {k: copy.deepcopy(data[k]) for k in CELL_KEYS if k in data}
    grid = _mapping("grid", data.get("grid"))
    axes = {str(a): _parse_axis(str(a), spec) for a, spec in grid.items()}
    report = _check_report(_mapping("report", data.get("report")), list(axes))
    paper = _check_paper(_mapping("paper", data.get("paper")), axes, report) if data.get("paper") else {}
    fresh = data.get("fresh_worker", False)
    if not isinstance(fresh, bool):
        raise SweepConfigError(f"fresh_worker must be true or false, got {fresh!r}")
    cpus = data.get("cpus_per_cell", 1)
    if not is_number(cpus) or cpus <= 0:
        raise SweepConfigError(f"cpus_per_cell must be a positive number, got {cpus!r}")
    desc = data.get("description", "")
    cfg = SweepConfig(name=name, base=base, seeds=list(seeds), axes=axes, description=str(desc or ""),
                      paper=paper, report=report, fresh_worker=fresh, cpus_per_cell=float(cpus),
                      raw=copy.deepcopy(data), text=text, path=path)  # fmt: skip
    expand(cfg)  # every cell is checked now, before anything runs
    return cfg


def _read_yaml(path: Path) -> tuple[Any, str]:
    if not path.is_file():
        raise SweepConfigError(f"sweep file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        return yaml.safe_load(text), text
    except yaml.YAMLError as err:
        raise SweepConfigError(f"{path}: not valid YAML: {err}") from err


def _resolve_extends(data: Any, path: Path) -> tuple[Any, list[str]]:
    """``data`` with its ``extends`` chain merged in (child keys win), and the parent files, nearest first."""
    parents: list[str] = []
    seen = {path.resolve()}
    while isinstance(data, dict) and "extends" in data:
        ref = data["extends"]
        if not isinstance(ref, str) or not ref:
            raise SweepConfigError(f"{path}: extends must be the path of another sweep file, got {ref!r}")
        shown = path.parent / ref  # as the user wrote it, for sweep.json and the errors
        parent_path = shown.resolve()
        if parent_path in seen:
            raise SweepConfigError(f"{path}: extends {ref!r} makes a cycle")
        seen.add(parent_path)
        parent, _ = _read_yaml(parent_path)
        if not isinstance(parent, dict):
            raise SweepConfigError(f"{parent_path}: the top level must be a mapping")
        if "name" not in data or data.get("name") == parent.get("name"):
            raise SweepConfigError(
                f"{path}: a sweep that extends {ref!r} must set its own name (its results folder)"
            )
        child = {k: v for k, v in data.items() if k != "extends"}
        data = {**parent, **child}
        parents.append(str(shown))
        path = shown
    return data, parents


def load_sweep(path: str | Path) -> SweepConfig:
    """Read and check ``experiments/<name>.yml``, following ``extends``."""
    path = Path(path)
    data, text = _read_yaml(path)
    data, parents = _resolve_extends(data, path)
    cfg = parse_sweep(data, text=text, path=str(path))
    cfg.parents = parents
    return cfg


def _digest(obj: Any) -> str:
    blob = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def expand(cfg: SweepConfig) -> list[Cell]:
    """The cells of ``cfg``: the axes' product in YAML order, seeds innermost; ids are config hashes."""
    names = list(cfg.axes)
    cells: list[Cell] = []
    seen: dict[str, dict[str, str]] = {}
    for combo in product(*(list(cfg.axes[a].items()) for a in names)) if names else [()]:
        resolved = copy.deepcopy(cfg.base)
        labels = {}
        for axis, (label, overrides) in zip(names, combo):
            labels[axis] = label
            for key, value in overrides.items():
                _set_dotted(resolved, str(key), value, f"grid.{axis}.{label}")
        where = "cell " + (", ".join(f"{a}={v}" for a, v in labels.items()) or "(no axes)")
        _check_cell(resolved, where)
        group_id = _digest(resolved)
        if group_id in seen:
            raise SweepConfigError(f"{where} has the same configuration as {seen[group_id]}: the grid repeats a cell")
        seen[group_id] = labels
        for seed in cfg.seeds:
            config = {**copy.deepcopy(resolved), "seed": seed}
            cells.append(Cell(cell_id=_digest(config), group_id=group_id, labels=dict(labels), config=config))
    return cells


def select_cells(cfg: SweepConfig, cells: list[Cell], only: list[str]) -> list[Cell]:
    """The cells matching every ``AXIS=LABEL[,LABEL...]`` filter (``seed`` filters seeds).

    Lets a grid too large for one sitting run in parts: ``--only task=RJ45 --only seed=0,1`` now,
    the rest later with ``--resume``. A filter naming an unknown axis or label is an error.
    """
    wanted: dict[str, set[str]] = {}
    for item in only:
        axis, sep, labels = str(item).partition("=")
        axis = axis.strip()
        if not sep or not labels.strip():
            raise SweepConfigError(f"--only {item!r}: expected AXIS=LABEL[,LABEL...]")
        if axis != "seed" and axis not in cfg.axes:
            raise SweepConfigError(f"--only {item!r}: unknown axis {axis!r}; allowed: {sorted([*cfg.axes, 'seed'])}")
        allowed = [str(s) for s in cfg.seeds] if axis == "seed" else list(cfg.axes[axis])
        if axis in wanted:
            raise SweepConfigError(f"--only names axis {axis!r} twice; list its labels with commas instead")
        chosen = {s.strip() for s in labels.split(",")}
        unknown = sorted(chosen - set(allowed))
        if unknown:
            raise SweepConfigError(f"--only {item!r}: unknown {axis} {unknown}; allowed: {allowed}")
        wanted[axis] = chosen
    return [
        c for c in cells
        if all((str(c.seed) if a == "seed" else c.labels[a]) in labels for a, labels in wanted.items())
    ]  # fmt: skip

