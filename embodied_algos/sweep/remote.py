"""A sweep cell on any node of a Ray cluster: the artefacts travel through Ray, not a shared disk.

:func:`cell_task` is the Ray task of a sweep cell (a generator: Ray streams what it yields). On
the driver's own node it runs :func:`~embodied_algos.sweep.cell.run_cell` in the driver's
``runs/`` folder, as a local sweep always did. On any other node it runs the cell in a scratch
folder of that node (:func:`tempfile.mkdtemp`: ``$TMPDIR`` of the node's Ray processes), and
yields

* ``("snapshot", archive)`` while an EDPF-BDR cell trains: the whole cell folder each time a new
  checkpoint was written, at most every ``sync_s`` seconds, so that a cell cut off with its node
  (or the sweep) resumes from the driver's copy;
* ``("done", record, archive)`` at the end: the cell's record and its whole folder (run folder,
  ``eval.json``, ``cell.log``), also for a failed cell.

``archive`` is :func:`pack_folder`'s gzipped tar of the cell folder: exactly the files the
driver's ``runs/<cell_id>/`` keeps (the partially written ``*.partial`` / ``*.tmp`` files
excepted), so no more crosses the wire than the results folder holds. The driver puts it in place
with :func:`replace_folder` and points the record's paths at its copy (:func:`rewrite_paths`).
For ``--resume`` the driver sends an interrupted cell's folder the other way (``payload``), and
the node unpacks it into its scratch folder before the cell continues from the checkpoint.
"""

from __future__ import annotations

import io
import os
import shutil
import tarfile
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path, PurePosixPath
from typing import Any

from embodied_algos.sweep.cell import run_cell

#: the file an EDPF-BDR run saves its state to (``embodied_algos.edpf_bdr.trainer.CHECKPOINT``)
CHECKPOINT = "checkpoint.pt"
#: files being written (a checkpoint before its rename, an atomic JSON write): never shipped
SKIPPED_SUFFIXES = (".partial", ".tmp")
#: seconds between two looks at a training cell's checkpoint
POLL_S = 1.0


def _files(folder: Path) -> list[Path]:
    """The regular files under ``folder`` to ship: checkpoints first, then the rest by name.

    Checkpoints go first so that the ``progress.csv`` read after them holds at least the rows up
    to the checkpoint's iteration (a resume drops the rows beyond it).
    """
    files = [p for p in folder.rglob("*") if p.is_file() and not p.is_symlink()
             and not p.name.endswith(SKIPPED_SUFFIXES)]  # fmt: skip
    return sorted(files, key=lambda p: (p.name != CHECKPOINT, p.relative_to(folder).as_posix()))


def pack_folder(folder: str | Path) -> bytes:
    """The files under ``folder`` as a gzipped tar (paths relative to ``folder``, mtimes kept).

    Each file is read whole before it is added, so a file that grows or is rewritten meanwhile
    (``progress.csv``, ``cell.log``) goes in as it was at that read; one that vanished in between
    (a renamed ``*.partial``) is left out.
    """
    folder = Path(folder)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        for path in _files(folder):
            try:
                data, st = path.read_bytes(), path.stat()
            except FileNotFoundError:
                continue
            info = tarfile.TarInfo(path.relative_to(folder).as_posix())
            info.size, info.mtime, info.mode = len(data), int(st.st_mtime), st.st_mode & 0o777
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def archive_names(archive: bytes) -> list[str]:
    """The file paths in a :func:`pack_folder` archive, in its order."""
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        return tar.getnames()


def unpack_folder(archive: bytes, dest: str | Path) -> Path:
    """Extract a :func:`pack_folder` archive into ``dest`` (created); returns ``dest``.

    Raises:
        ValueError: a member that is not a regular file or that would land outside ``dest``.
    """
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        members = tar.getmembers()
        for m in members:
            parts = PurePosixPath(m.name).parts
            if not m.isfile() or m.name.startswith("/") or ".." in parts:
                raise ValueError(f"refusing archive member {m.name!r}: not a file inside the cell folder")
        if hasattr(tarfile, "data_filter"):
            tar.extractall(dest, members=members, filter="data")
        else:  # Python < 3.10.12: the members were checked above
            tar.extractall(dest, members=members)
    return dest


def replace_folder(archive: bytes, dest: str | Path) -> Path:
    """Make ``dest`` hold exactly the archive's files (the old folder is replaced, not merged).

    The archive is extracted next to ``dest`` first and swapped in by two renames, so ``dest``
    is never a half-extracted folder.
    """
    dest = Path(dest)
    incoming = dest.with_name(f".{dest.name}.incoming")
    old = dest.with_name(f".{dest.name}.old")
    for stale in (incoming, old):
        shutil.rmtree(stale, ignore_errors=True)
    unpack_folder(archive, incoming)
    if dest.exists():
        os.replace(dest, old)
    os.replace(incoming, dest)
    shutil.rmtree(old, ignore_errors=True)
    return dest


def rewrite_paths(obj: Any, old: str, new: str) -> Any:
    """``obj`` (a record: dicts, lists, strings) with every path under ``old`` moved under ``new``."""
    if isinstance(obj, str):
        return new if obj == old else obj.replace(old + os.sep, new + os.sep)
    if isinstance(obj, dict):
        return {k: rewrite_paths(v, old, new) for k, v in obj.items()}
    if isinstance(obj, list):
        return [rewrite_paths(v, old, new) for v in obj]
    return obj


class CheckpointWatcher:
    """Says when a training cell's folder holds a checkpoint newer than the one last shipped.

    A checkpoint counts as new when any ``checkpoint.pt`` under the folder changed (mtime or
    size) since the last :meth:`poll` that shipped; the one already there when the watcher is
    made (a resumed cell's) does not count. At most one snapshot every ``every_s`` seconds.
    """

    def __init__(self, folder: str | Path, every_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.folder, self.every_s, self.clock = Path(folder), float(every_s), clock
        self.last_sent = -float("inf")
        self.shipped = self._signature()

    def _signature(self) -> tuple[tuple[str, int, int], ...]:
        out = []
        try:
            for path in self.folder.rglob(CHECKPOINT):
                st = path.stat()
                out.append((path.relative_to(self.folder).as_posix(), st.st_mtime_ns, st.st_size))
        except OSError:  # the folder is being emptied (a cell that starts over): nothing to ship
            return ()
        return tuple(sorted(out))

    def poll(self) -> bytes | None:
        """The folder's archive when a new checkpoint is due to ship, else None."""
        sig = self._signature()
        if not sig or sig == self.shipped or self.clock() - self.last_sent < self.every_s:
            return None
        try:
            archive = pack_folder(self.folder)
        except OSError:
            return None  # try again at the next poll
        self.shipped, self.last_sent = sig, self.clock()
        return archive


def _node_id() -> str | None:
    """This process's Ray node id (None outside a Ray worker or driver)."""
    import ray

    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else None


def _payload_bytes(payload: list[Any]) -> bytes | None:
    """The archive in ``payload`` (``[]``, ``[bytes]`` or ``[ObjectRef]``: fetched only here)."""
    if not payload:
        return None
    data = payload[0]
    if isinstance(data, bytes):
        return data
    import ray

    return ray.get(data)


def cell_task(cell: dict[str, Any], runs_root: str, resume: bool = False, payload: list[Any] | None = None,
              driver_node: str | None = None, sync_s: float | None = 300.0,
              poll_s: float = POLL_S) -> Iterator[tuple[Any, ...]]:  # fmt: skip
    """Run one sweep cell where Ray placed it; yields snapshots, then ``("done", record, archive)``.

    Args:
        cell: a :meth:`~embodied_algos.sweep.config.Cell.to_dict`.
        runs_root: the driver's ``runs/`` folder. Used as a path only on the driver's own node
            (``driver_node``); elsewhere it is never touched.
        resume: continue an interrupted EDPF-BDR run of the cell (``run_cell(resume=True)``).
        payload: ``[archive]`` (or ``[ObjectRef]`` of one) of the cell folder an interrupted run
            left on the driver; unpacked into the scratch folder when the cell runs off the
            driver's node (on the driver's node the folder is already in ``runs_root``).
        driver_node: the driver's Ray node id; None (Ray Client, or a call outside Ray) always
            ships the artefacts.
        sync_s: least seconds between two checkpoint snapshots of a training EDPF-BDR cell
            (``0``: every new checkpoint; None: none, only the final folder comes back).
        poll_s: seconds between two looks at the checkpoint.

    Yields:
        ``("snapshot", archive)`` zero or more times, then ``("done", record, archive)``, with
        ``archive`` None when the cell ran in ``runs_root`` itself. The record's paths are those
        of the node that ran it; ``record["artefacts"]`` says where and what was shipped.
    """
    node = _node_id()
    if driver_node is not None and node == driver_node:
        record = run_cell(cell, runs_root, resume=resume)
        record["artefacts"] = {"node_id": node, "shipped": False}
        yield ("done", record, None)
        return
    scratch = Path(tempfile.mkdtemp(prefix=f"embodied-sweep-{cell['cell_id']}-"))
    try:
        folder = scratch / cell["cell_id"]
        archive = _payload_bytes(payload or [])
        if archive is not None:
            unpack_folder(archive, folder)
        watch = sync_s is not None and cell["config"].get("algo") == "edpf_bdr"
        watcher = CheckpointWatcher(folder, sync_s) if watch else None
        outcome: dict[str, Any] = {}

        def target() -> None:
            try:
                outcome["record"] = run_cell(cell, scratch, resume=resume)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the task's own thread
                outcome["error"] = exc

        thread = threading.Thread(target=target, name=f"cell-{cell['cell_id']}", daemon=True)
        thread.start()
        snapshots = 0
        while thread.is_alive():
            thread.join(poll_s)
            snap = watcher.poll() if watcher is not None and thread.is_alive() else None
            if snap is not None:
                snapshots += 1
                yield ("snapshot", snap)
        if "error" in outcome:
            raise outcome["error"]
        record = outcome["record"]
        final = pack_folder(folder)
        record["artefacts"] = {"node_id": node, "shipped": True, "cwd": os.getcwd(), "scratch": str(folder),
                               "files": len(archive_names(final)), "bytes": len(final),
                               "resumed_from_bytes": None if archive is None else len(archive),
                               "snapshots": snapshots}  # fmt: skip
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    # after the cleanup: once the driver has the result it may exit, before this task resumes
    yield ("done", record, final)
