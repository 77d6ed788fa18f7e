"""Run a sweep's cells on Ray: local and in-process by default, or on an existing cluster.

``results/<sweep>/`` receives:

* ``sweep.json`` — the exact sweep config (the file's YAML text, the files it extends, the merged
  mapping), the package version, the cell list;
* ``cells/<cell_id>.json`` — one record per cell (config, status, eval metrics, curve, timings,
  error and traceback of a failed cell), written by the driver as each cell finishes;
* ``runs/<cell_id>/`` — the cell's run folder, ``eval.json`` and ``cell.log``. A cell that runs on
  another node of a cluster runs in a scratch folder there and its folder comes back through Ray
  (:mod:`~embodied_algos.sweep.remote`): the driver writes it here, also the checkpoints of an
  EDPF-BDR cell while it trains, so no shared filesystem is needed.

A failed cell is recorded and the others go on; ``resume=True`` skips cells whose JSON says ``ok``
(failed and missing cells run again; an EDPF-BDR cell interrupted mid-training continues from the
last checkpoint in this folder, see :func:`~embodied_algos.sweep.cell.resumable_run`, which the
driver sends to the node that runs it). :func:`plan_sweep` says which cells a run would train,
without starting anything (``embodied sweep --dry-run``).
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from embodied_algos.sweep.cell import _versions, git_commit, resumable_run
from embodied_algos.sweep.config import Cell, SweepConfig, expand, load_sweep, select_cells
from embodied_algos.sweep.remote import (
    CHECKPOINT,
    cell_task,
    pack_folder,
    replace_folder,
    rewrite_paths,
)

#: least seconds between two checkpoints of a training EDPF-BDR cell sent from its node to the driver
CHECKPOINT_SYNC_S = 300.0


def _write_json(path: Path, data: Any) -> None:
    """Atomic write: a reader (or an interrupted sweep) never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    os.replace(tmp, path)


def cell_json_path(sweep_dir: str | Path, cell_id: str) -> Path:
    """Where a cell's record lives: ``<sweep_dir>/cells/<cell_id>.json``."""
    return Path(sweep_dir) / "cells" / f"{cell_id}.json"


def load_cell_result(sweep_dir: str | Path, cell_id: str) -> dict[str, Any] | None:
    """The cell's JSON, or None when it is missing or unreadable (then the cell runs again)."""
    path = cell_json_path(sweep_dir, cell_id)
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def sweep_manifest(cfg: SweepConfig, cells: list[Cell], extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """What ``sweep.json`` holds: the exact config, versions, and every cell's id and config."""
    return {
        "name": cfg.name,
        "description": cfg.description,
        "conf_file": cfg.path,
        "extends": cfg.parents,
        "config_text": cfg.text,
        "config": cfg.raw,  # merged with the files it extends: this alone rebuilds the cells
        "axes": {a: list(labels) for a, labels in cfg.axes.items()},
        "seeds": cfg.seeds,
        "versions": _versions(),
        "git_commit": git_commit(),
        "cells": [c.to_dict() for c in cells],
        **(extra or {}),
    }


def _driver_node() -> str | None:
    """The driver's Ray node id; None through Ray Client (then the driver is on no node)."""
    import ray

    with contextlib.suppress(Exception):
        from ray.util.client import ray as client

        if client.is_connected():
            return None
    return ray.get_runtime_context().get_node_id()


def interrupted_folder(runs_dir: Path, cell: Cell) -> Path | None:
    """``runs/<cell_id>/`` when it may hold an EDPF-BDR run to resume (it has a checkpoint file).

    That folder is what ``resume`` sends to the node that runs the cell; the node checks the
    checkpoint there (:func:`~embodied_algos.sweep.cell.resumable_run`: readable, same seed) and
    starts the cell over otherwise, so the driver reads no checkpoint itself.
    """
    folder = runs_dir / cell.cell_id
    return folder if cell.algo == "edpf_bdr" and any(folder.rglob(CHECKPOINT)) else None


def receive_cell(record: dict[str, Any], archive: bytes | None, cell_folder: Path) -> dict[str, Any]:
    """Put a cell's shipped folder at ``cell_folder`` and point its record's paths there.

    ``archive`` None: the cell ran in ``cell_folder`` itself (on the driver's node); the record is
    returned as it is.
    """
    if archive is None:
        return record
    replace_folder(archive, cell_folder)
    shipped = record.pop("artefacts", {})
    record = rewrite_paths(record, shipped["scratch"], str(cell_folder))
    record["artefacts"] = {**shipped, "driver_folder": str(cell_folder)}
    return record


@dataclass
class _Running:
    """A cell in flight: its task's stream, when it started, what the driver has received."""

    cell: Cell
    started: float
    payload: list[Any]
    snapshots: int = 0


def _failed_record(cell: Cell, exc: BaseException, started: float) -> dict[str, Any]:
    """A cell whose Ray task itself died (worker crash, out of memory, cancelled)."""
    return {**cell.to_dict(), "status": "failed", "error": f"{type(exc).__name__}: {exc}",
            "traceback": "".join(traceback.format_exception(exc)), "versions": _versions(),
            "timings": {"total_s": time.time() - started}}  # fmt: skip


@dataclass
class SweepPlan:
    """What a sweep run would do: the grid, the selected cells, and which of them it would train."""

    cfg: SweepConfig
    sweep_dir: Path
    cells: list[Cell]
    selected: list[Cell]
    todo: list[Cell]
    skipped: list[Cell]
    previous: dict[str, str]  # cell_id -> status of the cell JSON already there ("ok" / "failed" / "unreadable")
    #: cell_id -> where an interrupted run that ``resume`` continues stands (``resumable_run``'s dict)
    partial: dict[str, dict[str, Any]] = field(default_factory=dict)


def plan_sweep(
    conf_file: str | Path, results_dir: str | Path = "results", resume: bool = False, only: list[str] | None = None,
    find_partial: bool = True,
) -> SweepPlan:
    """Expand ``conf_file``, apply ``only`` and ``resume`` against ``results_dir``; nothing runs or is written.

    With ``resume`` and ``find_partial``, the plan also says which cells would continue an
    interrupted run (``partial``; it reads their checkpoints). :func:`run_sweep` skips that: it
    sends each interrupted cell's folder to the node that runs the cell, which checks it there.
    """
    cfg = load_sweep(conf_file)
    cells = expand(cfg)
    selected = select_cells(cfg, cells, only) if only else cells
    sweep_dir = Path(results_dir).resolve() / cfg.name
    previous: dict[str, str] = {}
    todo: list[Cell] = []
    skipped: list[Cell] = []
    for cell in selected:
        old = load_cell_result(sweep_dir, cell.cell_id)
        if old is not None:
            previous[cell.cell_id] = str(old.get("status"))
        elif cell_json_path(sweep_dir, cell.cell_id).exists():
            previous[cell.cell_id] = "unreadable"
        (skipped if resume and previous.get(cell.cell_id) == "ok" else todo).append(cell)
    partial: dict[str, dict[str, Any]] = {}
    for cell in todo if resume and find_partial else []:
        found = resumable_run(sweep_dir / "runs" / cell.cell_id, cell.config)
        if found is not None:
            partial[cell.cell_id] = found[1]
    return SweepPlan(cfg, sweep_dir, cells, selected, todo, skipped, previous, partial)


def describe_plan(plan: SweepPlan) -> str:
    """One line per selected cell (``run`` / ``rerun`` / ``skip`` and why), then the counts."""
    lines = []
    skipped = {c.cell_id for c in plan.skipped}
    for cell in plan.selected:
        status = plan.previous.get(cell.cell_id)
        if cell.cell_id in skipped:
            action, why = "skip  ", "finished"
        elif cell.cell_id in plan.partial:
            at = plan.partial[cell.cell_id]
            action, why = "resume", f"interrupted; continues from its checkpoint at {at['frames']} frames"
        elif status is None:
            action, why = "run   ", "no result yet"
        elif status == "ok":
            action, why = "rerun ", "finished; its result would be replaced: add --resume to keep it"
        else:
            action, why = "rerun ", f"last status {status}"
        labels = " ".join(f"{k}={v}" for k, v in cell.labels.items())
        lines.append(f"{action} {cell.cell_id}  {labels} seed={cell.seed}  ({why})")
    replaced = sum(plan.previous.get(c.cell_id) == "ok" for c in plan.todo)
    resumed = f" ({len(plan.partial)} resumed)" if plan.partial else ""
    lines.append(f"sweep {plan.cfg.name}: {len(plan.todo)} to train{resumed}, {len(plan.skipped)} skipped, "
                 f"{len(plan.selected)} selected of {len(plan.cells)}"
                 + (f"; {replaced} finished results would be replaced" if replaced else "")
                 + f" -> {plan.sweep_dir}")  # fmt: skip
    return "\n".join(lines)


def run_sweep(
    conf_file: str | Path,
    results_dir: str | Path = "results",
    address: str | None = None,
    max_concurrent: int | None = None,
    resume: bool = False,
    progress: bool = True,
    only: list[str] | None = None,
    checkpoint_sync_s: float | None = CHECKPOINT_SYNC_S,
) -> dict[str, Any]:
    """Run every cell of ``conf_file`` on Ray and write ``results/<sweep>/``.

    A cell placed on the driver's node writes ``runs/<cell_id>/`` in place; one placed on another
    node runs in a scratch folder there, and its folder comes back through Ray into
    ``runs/<cell_id>/`` (:mod:`~embodied_algos.sweep.remote`).

    Args:
        conf_file: the sweep YAML (:mod:`embodied_algos.sweep.config`).
        results_dir: parent of the sweep's folder ``<results_dir>/<name>/``.
        address: an existing Ray cluster (``ray.init(address=...)``, the cluster as it is); None
            starts a local Ray in-process with ``os.cpu_count()`` CPUs (or uses the Ray session this
            process already has).
        max_concurrent: cells in flight at once (default: the cluster's CPUs / ``cpus_per_cell``).
        resume: skip cells whose JSON says ``ok``, and continue interrupted EDPF-BDR cells from
            their last checkpoint in ``runs/<cell_id>/`` (sent to the node that runs the cell).
        progress: a tqdm bar over cells with done / failed / running counts.
        only: ``AXIS=LABEL[,LABEL...]`` filters (:func:`~embodied_algos.sweep.config.select_cells`):
            run only the matching cells; ``sweep.json`` still lists the whole grid.
        checkpoint_sync_s: a training EDPF-BDR cell on another node sends its folder to the driver
            when it wrote a new checkpoint, at most every this many seconds (0: every checkpoint;
            None: only the finished folder comes back, and a cell cut off there starts over).

    Returns:
        ``{"sweep_dir", "total", "ok", "failed", "skipped", "failed_ids"}``.
    """
    import ray
    from tqdm.auto import tqdm

    if max_concurrent is not None and max_concurrent < 1:
        raise ValueError(f"max_concurrent must be >= 1, got {max_concurrent}")
    if checkpoint_sync_s is not None and not checkpoint_sync_s >= 0:  # also NaN
        raise ValueError(f"checkpoint_sync_s must be >= 0 or None, got {checkpoint_sync_s}")
    plan = plan_sweep(conf_file, results_dir, resume=resume, only=only, find_partial=False)
    cfg, cells, selected, todo, sweep_dir = plan.cfg, plan.cells, plan.selected, plan.todo, plan.sweep_dir
    skipped = len(plan.skipped)
    cells_dir, runs_dir = sweep_dir / "cells", sweep_dir / "runs"
    cells_dir.mkdir(parents=True, exist_ok=True)

    started_ray = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
        started_ray = True
    try:
        cluster_cpus = float(ray.cluster_resources().get("CPU", 1))
        k = max_concurrent or max(1, int(cluster_cpus // cfg.cpus_per_cell))
        driver_node = _driver_node()
        _write_json(sweep_dir / "sweep.json", sweep_manifest(cfg, cells, {
            "run": {"address": address or "local", "max_concurrent": k, "cluster_cpus": cluster_cpus,
                    "resume": resume, "only": list(only or []), "driver_host": platform.node(),
                    "driver_node": driver_node, "checkpoint_sync_s": checkpoint_sync_s,
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}}))  # fmt: skip
        # max_retries=0: a cell whose worker or node dies is recorded failed (``--resume`` continues
        # it from the last checkpoint received); a replay of a stream of timed snapshots would not
        # yield what the first attempt did
        remote = ray.remote(max_calls=1 if cfg.fresh_worker else 0)(cell_task).options(
            num_cpus=cfg.cpus_per_cell, name=f"sweep:{cfg.name}", max_retries=0)  # fmt: skip
        counts = {"ok": 0, "failed": 0}
        failed_ids: list[str] = []
        pending = list(reversed(todo))  # pop() from the end keeps the grid's order
        running: dict[Any, _Running] = {}  # the task's ObjectRefGenerator -> the cell
        bar = tqdm(total=len(todo), desc=f"sweep {cfg.name}", unit="cell", disable=not progress)
        try:
            while pending or running:
                while pending and len(running) < k:
                    cell = pending.pop()
                    # an interrupted run on the driver goes to whichever node runs the cell
                    partial = interrupted_folder(runs_dir, cell) if resume else None
                    payload = [] if partial is None else [ray.put(pack_folder(partial))]
                    gen = remote.remote(cell.to_dict(), str(runs_dir), resume=resume, payload=payload,
                                        driver_node=driver_node, sync_s=checkpoint_sync_s)  # fmt: skip
                    running[gen] = _Running(cell, time.time(), payload)
                bar.set_postfix(done=counts["ok"], failed=counts["failed"], running=len(running), skipped=skipped)
                ready, _ = ray.wait(list(running), num_returns=1)
                for gen in ready:
                    entry = running[gen]
                    cell, t0 = entry.cell, entry.started
                    try:
                        item = ray.get(next(gen))
                    except StopIteration:  # cell_task always ends with "done": its worker went away
                        item = ("died", RuntimeError("the cell's task ended without a result"))
                    except Exception as exc:  # noqa: BLE001 - the task died; record it and go on
                        item = ("died", exc)
                    folder = runs_dir / cell.cell_id
                    if item[0] == "snapshot":  # a training cell's newest checkpoint, from its node
                        try:
                            replace_folder(item[1], folder)
                            entry.snapshots += 1
                        except OSError as exc:  # the cell trains on; its final folder may still land
                            bar.write(f"cell {cell.cell_id}: its checkpoint could not be written to {folder}: {exc}")
                        continue
                    del running[gen]
                    if item[0] == "done":
                        try:
                            record = receive_cell(item[1], item[2], folder)
                        except Exception as exc:  # noqa: BLE001 - e.g. the driver's disk is full
                            record = {**item[1], "status": "failed",
                                      "error": f"its folder could not be written to {folder}: {type(exc).__name__}: {exc}",
                                      "traceback": "".join(traceback.format_exception(exc))}  # fmt: skip
                    else:
                        with contextlib.suppress(Exception):  # a lost snapshot: the task may still run
                            ray.cancel(gen, force=True)
                        record = _failed_record(cell, item[1], t0)
                        if entry.snapshots:  # resume continues from the last checkpoint received
                            record["artefacts"] = {"snapshots": entry.snapshots, "driver_folder": str(folder)}
                    del item
                    _write_json(cell_json_path(sweep_dir, cell.cell_id), record)
                    ok = record.get("status") == "ok"
                    counts["ok" if ok else "failed"] += 1
                    if not ok:
                        failed_ids.append(cell.cell_id)
                        bar.write(f"cell {cell.cell_id} {cell.labels} seed={cell.seed} failed: "
                                  f"{str(record.get('error')).splitlines()[0][:300]}")  # fmt: skip
                    bar.update(1)
                    bar.set_postfix(done=counts["ok"], failed=counts["failed"], running=len(running), skipped=skipped)
            bar.set_postfix(done=counts["ok"], failed=counts["failed"], running=0, skipped=skipped)
        finally:
            for gen in running:  # interrupted: stop what is still running; resume picks it up
                with contextlib.suppress(Exception):
                    ray.cancel(gen, force=True)
            bar.close()
    finally:
        if started_ray:
            ray.shutdown()
    summary = {"sweep_dir": str(sweep_dir), "total": len(cells), "selected": len(selected), "ok": counts["ok"],
               "failed": counts["failed"], "skipped": skipped, "failed_ids": failed_ids}  # fmt: skip
    of = f"{len(selected)} selected of {len(cells)}" if only else f"of {len(cells)}"
    print(f"sweep {cfg.name}: {counts['ok']} ok, {counts['failed']} failed, {skipped} skipped "
          f"({of}) -> {sweep_dir}")  # fmt: skip
    return summary
