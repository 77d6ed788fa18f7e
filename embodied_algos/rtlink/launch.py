"""Start a robot server or a lossy proxy as a process of its own (tests, benchmarks), on loopback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _wait_line(proc: subprocess.Popen, marker: str, timeout_s: float) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if marker in line:
            return line
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise RuntimeError(f"no {marker!r} line (exit {proc.poll()})")


class ServerProcess:
    """``embodied robot-server`` on an ephemeral loopback port; it ends by itself after
    ``duration_s``. :meth:`stop` returns its timing figures (``--stats-out``)."""

    @classmethod
    def start_many(cls, folder: Path, extras: list[tuple[str, ...]], task: str = "RJ45") -> list[ServerProcess]:
        """Several servers, started side by side (their start-up overlaps)."""
        servers = [cls(folder, task, extra, wait=False) for extra in extras]
        for srv in servers:
            srv.wait()
        return servers

    def __init__(self, folder: Path, task: str = "RJ45", extra: tuple[str, ...] = (), duration_s: float = 300,
                 wait: bool = True) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        tag = f"{os.getpid()}_{time.monotonic_ns()}"
        self.stats_path = folder / f"server_stats_{tag}.json"
        self.events_path = folder / f"server_events_{tag}.jsonl"
        self.stderr = open(folder / f"server_{tag}.err", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "embodied_algos.cli", "robot-server", "--task", task, "--port", "0",
             "--duration-s", str(duration_s), "--stats-out", str(self.stats_path),
             "--event-log", str(self.events_path), *extra],
            stdout=subprocess.PIPE, stderr=self.stderr, text=True, cwd=ROOT)
        self.port = 0
        if wait:
            self.wait()

    def wait(self) -> None:
        line = _wait_line(self.proc, "listening on", 120)
        self.port = int(line.split("listening on ")[1].split()[0].rsplit(":", 1)[1])

    def events(self) -> list[dict]:
        """The safety events logged so far."""
        if not self.events_path.is_file():
            return []
        return [json.loads(x) for x in self.events_path.read_text().splitlines() if x.strip()]

    def stop(self) -> dict:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.stderr.close()
        return json.loads(self.stats_path.read_text()) if self.stats_path.is_file() else {}


class ProxyProcess:
    """The lossy proxy (:mod:`embodied_algos.rtlink.proxy`) in front of a server port."""

    def __init__(self, target_port: int, *args: str, duration_s: float = 300) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "embodied_algos.rtlink.proxy", "--target", f"127.0.0.1:{target_port}",
             "--duration-s", str(duration_s), *args],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
        line = _wait_line(self.proc, "proxy listening on", 60)
        self.port = int(line.strip().rsplit(":", 1)[1])

    def stop(self) -> dict:
        """Its counters (forwarded, dropped, duplicated, reordered, burst_dropped)."""
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=15)
        lines = [x for x in out.splitlines() if x.startswith("{")]
        return json.loads(lines[-1]) if lines else {}
