"""The sweep on a Ray cluster without a shared filesystem: artefacts travel through Ray.

The last test starts a real two-node cluster on 127.0.0.1 (``ray start --head`` with no CPUs, so
every cell runs on the second node, whose working directory and temp dirs differ from the
driver's), runs a two-cell sweep through ``embodied sweep --address``, checks that every file of
each cell reached the driver's results folder, resumes an interrupted cell from the checkpoint
the driver holds, and stops the processes it started by their ids.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from embodied_algos.sweep import remote
from embodied_algos.sweep.config import expand, load_sweep, parse_sweep

#: two EDPF-BDR cells (one D_target, two seeds), as small as a deck run gets
TWO_CELLS = """\
name: two
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 128
env_kwargs: {num_agents: 2, max_cycles: 40}
hyperparams: {num_envs: 4, rollout_len: 16, minibatch_size: 32, n_epochs: 1, D_target: 1.0}
eval: {n_episodes: 2}
seeds: [0, 1]
grid:
  D_target:
    variants:
      "1": {}
"""


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# --- the transfer pieces (no Ray) ---------------------------------------------------------------


def test_a_packed_folder_unpacks_to_the_same_files_and_replaces_the_old_one(tmp_path):
    src = tmp_path / "cell"
    (src / "edpf_bdr" / "run_1").mkdir(parents=True)
    (src / "cell.log").write_text("log\n")
    (src / "edpf_bdr" / "run_1" / "progress.csv").write_text("iteration\n1\n")
    (src / "edpf_bdr" / "run_1" / "checkpoint.pt").write_bytes(os.urandom(2000))
    (src / "edpf_bdr" / "run_1" / "checkpoint.pt.partial").write_bytes(b"half a checkpoint")
    (src / "eval.json.tmp").write_text("{")
    os.utime(src / "cell.log", (1_700_000_000, 1_700_000_000))
    archive = remote.pack_folder(src)
    names = remote.archive_names(archive)
    assert names[0] == "edpf_bdr/run_1/checkpoint.pt"  # read before the progress.csv it must not outrun
    assert sorted(names) == ["cell.log", "edpf_bdr/run_1/checkpoint.pt", "edpf_bdr/run_1/progress.csv"]
    dest = tmp_path / "runs" / "cell"
    (dest / "stale").mkdir(parents=True)
    (dest / "stale" / "old.txt").write_text("from an earlier run")
    remote.replace_folder(archive, dest)
    expected = {k: v for k, v in _files(src).items() if not k.endswith((".partial", ".tmp"))}
    assert _files(dest) == expected  # exactly the archive's files: the stale one is gone
    assert (dest / "cell.log").stat().st_mtime == 1_700_000_000
    assert sorted(p.name for p in dest.parent.iterdir()) == ["cell"]  # no .incoming / .old left


def test_unpacking_refuses_members_outside_the_cell_folder(tmp_path):
    for name in ("../escape.txt", "/abs.txt"):
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            info = tarfile.TarInfo(name)
            info.size = 1
            tar.addfile(info, io.BytesIO(b"x"))
        with pytest.raises(ValueError, match="refusing archive member"):
            remote.unpack_folder(buf.getvalue(), tmp_path / "dest")
    assert not (tmp_path / "escape.txt").exists() and not list((tmp_path / "dest").iterdir())


def test_the_watcher_ships_each_new_checkpoint_at_most_every_sync_seconds(tmp_path):
    ckpt = tmp_path / "edpf_bdr" / "run_1" / "checkpoint.pt"
    ckpt.parent.mkdir(parents=True)
    now = [100.0]
    watcher = remote.CheckpointWatcher(tmp_path, every_s=60, clock=lambda: now[0])
    assert watcher.poll() is None  # no checkpoint yet
    ckpt.write_bytes(b"a")
    assert remote.archive_names(watcher.poll()) == ["edpf_bdr/run_1/checkpoint.pt"]
    assert watcher.poll() is None  # nothing new
    ckpt.write_bytes(b"bb")
    now[0] += 30
    assert watcher.poll() is None  # new, but the last one left 30 s ago
    now[0] += 30
    assert watcher.poll() is not None and watcher.poll() is None
    resumed = remote.CheckpointWatcher(tmp_path, every_s=0)
    assert resumed.poll() is None  # the checkpoint it started from is the driver's already


def test_record_paths_move_to_the_drivers_copy():
    record = {"run_dir": "/s/abc/edpf_bdr/run_1", "log": "/s/abc/cell.log", "argv": ["-f", "/s/abc", "/s/abcd"],
              "traceback": "File /s/abc/x.py", "n": 3, "other": "/s/ab"}  # fmt: skip
    assert remote.rewrite_paths(record, "/s/abc", "/r/runs/abc") == {
        "run_dir": "/r/runs/abc/edpf_bdr/run_1", "log": "/r/runs/abc/cell.log",
        "argv": ["-f", "/r/runs/abc", "/s/abcd"], "traceback": "File /r/runs/abc/x.py", "n": 3, "other": "/s/ab"}


def test_checkpoint_sync_must_be_a_number_of_seconds(tmp_path, capsys):
    from embodied_algos.cli import main

    conf = tmp_path / "two.yml"
    conf.write_text(TWO_CELLS)
    for bad in ("-1", "nan"):
        assert main(["sweep", "--conf-file", str(conf), "--results-dir", str(tmp_path), "--checkpoint-sync", bad]) == 2
        assert "--checkpoint-sync must be a number of seconds >= 0" in capsys.readouterr().err
    assert not (tmp_path / "two").exists()  # refused before anything ran
    with pytest.raises(ValueError, match="checkpoint_sync_s must be >= 0"):
        from embodied_algos.sweep.runner import run_sweep

        run_sweep(conf, results_dir=tmp_path, checkpoint_sync_s=-1.0)


@pytest.mark.slow
def test_an_off_node_cell_streams_its_checkpoints_and_resumes_from_the_drivers_copy(tmp_path, monkeypatch):
    """``cell_task`` as a node other than the driver's runs it (here called directly, no Ray)."""
    from embodied_algos.edpf_bdr.trainer import EDPFTrainer, read_checkpoint
    from embodied_algos.sweep.runner import receive_cell

    text = TWO_CELLS.replace("n_timesteps: 128", "n_timesteps: 192").replace("n_epochs: 1,", "n_epochs: 1, checkpoint_every: 1,")
    cell = expand(parse_sweep(yaml.safe_load(text), text=text))[0]
    save = EDPFTrainer.save

    def slow_save(self, path=None):  # each checkpoint stays the newest for many polls
        out = save(self, path)
        time.sleep(0.25)
        return out

    monkeypatch.setattr(EDPFTrainer, "save", slow_save)
    runs = tmp_path / "driver" / "runs"
    items = list(remote.cell_task(cell.to_dict(), str(runs), sync_s=0, poll_s=0.02))
    kinds = [i[0] for i in items]
    assert kinds[-1] == "done" and set(kinds[:-1]) == {"snapshot"} and len(kinds) >= 3
    frames = []
    for _, archive in items[:-1]:
        snap = remote.unpack_folder(archive, tmp_path / f"snap{len(frames)}")
        frames.append(read_checkpoint(snap / "edpf_bdr" / "DeckSwarm-v0_1" / "checkpoint.pt")["frames"])
    # every checkpoint, from the first iteration's on (the last iteration's is saved twice, at the end)
    assert frames == sorted(frames) and sorted(set(frames)) == [64, 128, 192]
    _, record, final = items[-1]
    assert record["status"] == "ok", record.get("error")
    scratch = Path(record["artefacts"]["scratch"])
    assert not scratch.exists() and not runs.exists()  # the node's scratch is gone; the driver's untouched
    assert record["run_dir"].startswith(str(scratch))
    folder = runs / cell.cell_id
    got = receive_cell(record, final, folder)
    assert got["run_dir"] == str(folder / "edpf_bdr" / "DeckSwarm-v0_1") and Path(got["run_dir"]).is_dir()
    assert got["eval_call"]["out"] == str(folder / "eval.json") and got["log"] == str(folder / "cell.log")
    assert json.loads((folder / "eval.json").read_text())["metrics"] == got["eval"]["metrics"]
    assert len(_files(folder)) == got["artefacts"]["files"]

    # The node died after its first checkpoint: the driver holds that snapshot and sends it back.
    monkeypatch.setattr(EDPFTrainer, "save", save)
    resumed = list(remote.cell_task(cell.to_dict(), str(runs), resume=True, payload=[items[0][1]], sync_s=None))
    assert [i[0] for i in resumed] == ["done"]
    again = resumed[0][1]
    assert again["status"] == "ok", again.get("error")
    assert again["resumed"]["frames"] == 64 and again["artefacts"]["resumed_from_bytes"] == len(items[0][1])
    assert again["eval"]["metrics"] == record["eval"]["metrics"]  # the uninterrupted run's result


# --- a real two-node cluster on 127.0.0.1 -------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_ports() -> list[str]:
    """Every port a node would otherwise take by default (another developer's Ray may hold those)."""
    out: list[str] = []
    for flag in ("--node-manager-port", "--object-manager-port", "--dashboard-agent-listen-port",
                 "--dashboard-agent-grpc-port", "--runtime-env-agent-port", "--metrics-export-port"):  # fmt: skip
        out += [flag, str(_free_port())]
    return out


def _stat(pid: int) -> list[str] | None:
    """``/proc/<pid>/stat`` after the command name: state, ppid, pgrp, session, ... (None: gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _started_by(root: int) -> set[int]:
    """``root`` and every live process in its session or below it (``ray start`` and its daemons)."""
    parents, found = {}, {root}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (fields := _stat(int(entry.name))) is not None:
            parents[int(entry.name)] = int(fields[1])
            if int(fields[3]) == root:
                found.add(int(entry.name))
    grew = True
    while grew:
        below = {pid for pid, ppid in parents.items() if ppid in found} - found
        found |= below
        grew = bool(below)
    return found


def _alive(pid: int) -> bool:
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"


def _stop(proc: subprocess.Popen, grace_s: float = 5.0) -> set[int]:
    """SIGTERM a ``ray start --block`` and each process it started, by pid; SIGKILL what is left.

    Returns the pids it stopped.
    """
    pids = _started_by(proc.pid)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            if _alive(pid):
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and any(_alive(p) for p in pids):
            proc.poll()
            time.sleep(0.2)
    proc.wait(timeout=grace_s)
    return pids


def _start_node(args: list[str], cwd: Path, env: dict[str, str], log: Path, timeout_s: float) -> subprocess.Popen:
    """``ray start ARGS --block`` in its own session; returns once the node says it runs."""
    proc = subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", *args, "--block"], cwd=cwd,
                            env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + timeout_s
    while "Ray runtime started" not in log.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop(proc)
            raise RuntimeError(f"ray start {' '.join(args)} did not come up:\n{log.read_text()[-3000:]}")
        time.sleep(0.25)
    return proc


@pytest.fixture
def cluster() -> Iterator[dict[str, Path | str]]:
    """A head node with no CPUs and a worker node with one, both on 127.0.0.1, in their own dirs."""
    pytest.importorskip("ray")
    base = Path(tempfile.mkdtemp(prefix="er-", dir="/tmp"))  # short: Ray's socket paths must fit
    dirs = {name: base / name for name in ("head_tmp", "worker_tmp", "worker_cwd")}
    for d in dirs.values():
        d.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    common = ["--node-ip-address", "127.0.0.1", "--disable-usage-stats", "--object-store-memory", str(100 * 2**20)]
    port = _free_port()
    procs: list[subprocess.Popen] = []
    try:
        procs.append(_start_node(["--head", "--port", str(port), "--num-cpus", "0", "--temp-dir", str(dirs["head_tmp"]),
                                  "--include-dashboard", "false", "--dashboard-port", str(_free_port()),
                                  "--ray-client-server-port", str(_free_port()), *_node_ports(), *common],
                                 base, {**env, "TMPDIR": str(dirs["head_tmp"])}, base / "head.log", 120))  # fmt: skip
        procs.append(_start_node(["--address", f"127.0.0.1:{port}", "--num-cpus", "1", "--temp-dir",
                                  str(dirs["worker_tmp"]), *_node_ports(), *common],
                                 dirs["worker_cwd"], {**env, "TMPDIR": str(dirs["worker_tmp"])}, base / "worker.log",
                                 120))  # fmt: skip
        yield {"address": f"127.0.0.1:{port}", "env": env, **dirs}
    finally:
        stopped = set().union(*(_stop(proc) for proc in reversed(procs)))
        shutil.rmtree(base, ignore_errors=True)
        assert not [pid for pid in stopped if _alive(pid)]


def _sweep(cluster, conf: Path, cwd: Path, *extra: str) -> subprocess.CompletedProcess:
    """``embodied sweep --address`` as a separate driver process (its own cwd and temp dir)."""
    tmp = cwd / "tmp"
    tmp.mkdir(exist_ok=True)
    argv = [sys.executable, "-m", "embodied_algos.cli", "sweep", "--conf-file", str(conf), "--address",
            cluster["address"], "--results-dir", "results", "--no-progress", *extra]  # fmt: skip
    return subprocess.run(argv, cwd=cwd, env={**cluster["env"], "TMPDIR": str(tmp)}, capture_output=True,
                          text=True, timeout=240)  # fmt: skip


def _cells(sweep_dir: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in (sweep_dir / "cells").glob("*.json")}


@pytest.mark.slow
def test_a_sweep_on_a_separate_cluster_brings_every_artefact_back_and_resumes_from_there(cluster, tmp_path):
    """Two cells through ``embodied sweep --address --resume``: one fresh, one interrupted earlier."""
    from embodied_algos.cli import main
    from embodied_algos.sweep.cell import cell_argv, run_cell

    driver = tmp_path / "driver"
    driver.mkdir()
    conf = driver / "two.yml"
    conf.write_text(TWO_CELLS)
    interrupted, fresh = sorted(expand(load_sweep(conf)), key=lambda c: c.seed)
    # The seed-0 cell was cut off after its first iteration: the driver holds a 64-frame checkpoint
    # (no cell JSON). The same cell run through here uninterrupted gives the result to match.
    sweep_dir = driver / "results" / "two"
    folder = sweep_dir / "runs" / interrupted.cell_id
    train, _ = cell_argv({**interrupted.config, "n_timesteps": 64}, folder, folder / "eval.json")
    assert main(train) == 0
    uninterrupted = run_cell(interrupted.to_dict(), tmp_path / "reference")
    assert uninterrupted["status"] == "ok", uninterrupted.get("error")

    run = _sweep(cluster, conf, driver, "--resume", "--checkpoint-sync", "0")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "2 ok, 0 failed, 0 skipped" in run.stdout
    manifest = json.loads((sweep_dir / "sweep.json").read_text())
    assert manifest["run"]["checkpoint_sync_s"] == 0.0 and manifest["run"]["address"] == cluster["address"]
    cells = _cells(sweep_dir)
    assert set(cells) == {c["cell_id"] for c in manifest["cells"]} == {interrupted.cell_id, fresh.cell_id}
    worker_tmp, worker_cwd = str(cluster["worker_tmp"]), str(cluster["worker_cwd"])
    for cell_id, rec in cells.items():
        assert rec["status"] == "ok", rec.get("error")
        art = rec["artefacts"]
        # it ran on the worker node, in a scratch folder of that node's temp dir, now removed
        assert art["shipped"] and art["node_id"] != manifest["run"]["driver_node"]
        assert art["cwd"] == worker_cwd and art["scratch"].startswith(worker_tmp + os.sep)
        assert not Path(art["scratch"]).exists()
        folder = sweep_dir / "runs" / cell_id
        files = _files(folder)
        run_files = {"checkpoint.pt", "config.json", "progress.csv"}
        assert {"eval.json", "cell.log"} | {f"edpf_bdr/DeckSwarm-v0_1/{f}" for f in run_files} <= set(files)
        assert len(files) == art["files"] and art["driver_folder"] == str(folder)
        # the record names the driver's copy, which holds what the record says
        assert rec["run_dir"] == str(folder / "edpf_bdr" / "DeckSwarm-v0_1") and rec["log"] == str(folder / "cell.log")
        assert rec["eval_call"]["out"] == str(folder / "eval.json")
        assert json.loads(files["eval.json"])["metrics"] == rec["eval"]["metrics"]
        assert rec["curve"]["frames"][-1] == 128
        assert "$ embodied train" in files["cell.log"].decode()
    assert not list(cluster["worker_tmp"].glob("embodied-sweep-*"))  # no scratch left on the node
    assert not list(cluster["worker_cwd"].iterdir())  # nor anything in its working directory

    assert "resumed" not in cells[fresh.cell_id] and cells[fresh.cell_id]["artefacts"]["resumed_from_bytes"] is None
    rec = cells[interrupted.cell_id]
    # the driver's checkpoint went to the worker, which continued it there
    assert rec["resumed"]["frames"] == 64 and rec["artefacts"]["resumed_from_bytes"] > 0
    assert rec["resumed"]["run_dir"] == rec["run_dir"] and "--resume" in rec["train_argv"]
    # the uninterrupted result: the same evaluation means and training curve (the means, not the
    # intervals: the reference ran in this process, with the evaluation code it imported first)
    means = [{k: v["mean"] for k, v in r["eval"]["metrics"].items()} for r in (rec, uninterrupted)]
    assert means[0] == means[1]
    same = [json.dumps({k: v for k, v in r["curve"].items() if k != "time_s"}, sort_keys=True)
            for r in (rec, uninterrupted)]  # fmt: skip
    assert same[0] == same[1]
