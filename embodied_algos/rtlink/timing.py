"""Per-cycle timing records and their summaries (percentiles, histograms) for the robot link."""

from __future__ import annotations

import contextlib
import math
import os
import struct
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

#: histogram bin edges (microseconds): 10 us bins up to 1 ms, then log-spaced to 1 s
HIST_EDGES_US = np.concatenate([np.arange(0, 1000, 10), np.geomspace(1000, 1e6, 31)])


class Series:
    """A preallocated float64 record (microseconds by convention); ``add`` is O(1), drops past capacity."""

    def __init__(self, capacity: int = 1_200_000) -> None:
        self.data = np.empty(capacity)
        self.n = 0
        self.dropped = 0

    def add(self, value: float) -> None:
        if self.n < len(self.data):
            self.data[self.n] = value
            self.n += 1
        else:
            self.dropped += 1

    def values(self) -> np.ndarray:
        return self.data[:self.n]

    def clear(self) -> None:
        self.n = 0
        self.dropped = 0


def summary(values: np.ndarray, unit: str = "us") -> dict[str, Any]:
    """count, mean, p50, p90, p99, p99.9, max (NaNs dropped) and a histogram of non-empty bins."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    out: dict[str, Any] = {"unit": unit, "count": int(len(v))}
    if len(v) == 0:
        return out
    p = np.percentile(v, [50, 90, 99, 99.9])
    out.update(mean=float(v.mean()), p50=float(p[0]), p90=float(p[1]), p99=float(p[2]), p99_9=float(p[3]),
               max=float(v.max()), min=float(v.min()))
    counts, edges = np.histogram(np.clip(v, HIST_EDGES_US[0], HIST_EDGES_US[-1]), bins=HIST_EDGES_US)
    out["histogram"] = [[float(edges[i]), float(edges[i + 1]), int(c)] for i, c in enumerate(counts) if c]
    return out


def share_over(values: np.ndarray, bound: float) -> float:
    """Share of finite values above ``bound``."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float((v > bound).mean()) if len(v) else math.nan


def machine_load() -> dict[str, Any]:
    """Load averages, CPU count and the scheduler facts that bear on the figures."""
    la = os.getloadavg()
    rt = None
    try:
        rt = open("/sys/kernel/realtime").read().strip() == "1"
    except OSError:
        rt = False
    cpu = None
    try:  # user nice system idle iowait irq softirq steal (jiffies, all CPUs)
        cpu = [int(x) for x in open("/proc/stat").readline().split()[1:9]]
    except (OSError, ValueError):
        pass
    return {"loadavg_1_5_15": [round(x, 2) for x in la], "cpus": os.cpu_count(),
            "kernel": " ".join(os.uname()[2:4]), "preempt_rt": rt, "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "proc_stat_cpu": cpu}


def cpu_shares(before: dict, after: dict) -> dict[str, float] | None:
    """Shares of the CPU time between two :func:`machine_load` calls: busy, idle and steal (time
    the hypervisor ran something else on this VM's virtual CPUs)."""
    a, b = before.get("proc_stat_cpu"), after.get("proc_stat_cpu")
    if not a or not b:
        return None
    d = [y - x for x, y in zip(a, b)]
    total = sum(d) or 1
    return {"busy": round((d[0] + d[1] + d[2] + d[5] + d[6]) / total, 4), "idle": round((d[3] + d[4]) / total, 4),
            "steal": round(d[7] / total, 4)}


#: the SCHED_FIFO priority the robot server and the 1 kHz controller thread ask for by default
#: (libfranka, too, runs its control thread real-time by default)
DEFAULT_RT_PRIORITY = 80


#: the PM QoS device: while a process holds it open with a value written, no CPU enters an idle
#: state whose wake-up takes longer than that many microseconds
_CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
_latency_request: int | None = None  # the open request's file descriptor (held for the process's life)


def hold_cpu_wakeup_latency() -> str:
    """Keep idle CPUs able to wake at once (a 0 µs PM QoS request, as cyclictest makes by default).

    A halted virtual CPU is rescheduled by the hypervisor when its timer fires, which on this VM
    takes milliseconds; a CPU held in its polling idle state wakes in microseconds. The request
    lasts while this process lives. Returns what was applied: ``"0 us"`` or why it was refused
    (the device is root's).
    """
    global _latency_request
    if _latency_request is not None:
        return "0 us"
    try:
        fd = os.open(_CPU_DMA_LATENCY, os.O_WRONLY)
        try:
            os.write(fd, struct.pack("i", 0))
        except OSError:
            os.close(fd)
            raise
    except OSError as err:
        return f"refused: {_CPU_DMA_LATENCY}: {err.strerror or err}"
    _latency_request = fd
    return "0 us"


def tune_process(rt_priority: int | None = None, required: bool = False) -> dict[str, Any]:
    """Timer slack 1 ns (sub-millisecond sleeps wake on time) and, if ``rt_priority``, SCHED_FIFO
    for the calling thread and a 0 µs CPU wake-up latency request (:func:`hold_cpu_wakeup_latency`).

    A refused priority raises OSError when ``required``, else it is noted in the returned dict
    (``sched``: what the thread runs with) and the thread goes on at normal priority.
    """
    applied: dict[str, Any] = {"timer_slack_ns": None, "sched": "SCHED_OTHER", "rt_priority": None,
                               "cpu_wakeup_latency": None}
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(29, 1, 0, 0, 0) == 0:  # PR_SET_TIMERSLACK
            applied["timer_slack_ns"] = 1
    except (OSError, AttributeError):
        pass
    if rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(rt_priority)))
        except OSError as err:
            if required:
                raise
            applied["refused"] = f"SCHED_FIFO {rt_priority}: {err.strerror or err}"
        else:
            applied.update(sched="SCHED_FIFO", rt_priority=int(rt_priority))
        applied["cpu_wakeup_latency"] = hold_cpu_wakeup_latency()
    return applied


@contextlib.contextmanager
def normal_priority() -> Iterator[None]:
    """Run the block at normal priority (SCHED_OTHER), then return to the thread's policy.

    For the long, non-real-time work of a real-time thread (an episode's reset: tens of ms of
    CPU), which would otherwise starve every other real-time thread on its core.
    """
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except OSError:
        yield
        return
    if policy == os.SCHED_OTHER:
        yield
        return
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)
