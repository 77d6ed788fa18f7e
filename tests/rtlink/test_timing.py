"""The real-time tuning both sides of the link apply: SCHED_FIFO where permitted and the 0 µs CPU
wake-up latency request that keeps idle CPUs out of the halted state while the process lives."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys

import pytest

DEVICE = "/dev/cpu_dma_latency"

_CHILD = """
import json, struct, sys
from embodied_algos.rtlink.timing import tune_process
read = lambda: struct.unpack("i", open(sys.argv[1], "rb").read(4))[0]  # the system's effective request (us)
applied = tune_process(rt_priority=None)
without = read()
applied_rt = tune_process(rt_priority=1)
print(json.dumps({"applied": applied, "applied_rt": applied_rt, "without": without, "held": read()}))
"""


def _effective_us() -> int:
    with open(DEVICE, "rb") as f:
        return struct.unpack("i", f.read(4))[0]


@pytest.mark.skipif(not (os.access(DEVICE, os.W_OK) and os.access(DEVICE, os.R_OK)), reason=f"needs root: {DEVICE}")
def test_the_real_time_setup_holds_a_zero_wake_up_latency_request_for_the_process_life():
    out = subprocess.run([sys.executable, "-c", _CHILD, DEVICE], capture_output=True, text=True, timeout=60,
                         check=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    assert r["applied"]["cpu_wakeup_latency"] is None  # normal priority asks for nothing
    assert r["applied_rt"]["cpu_wakeup_latency"] == "0 us"
    assert r["held"] == 0
    if r["without"] == 0:
        pytest.skip("another process on this machine holds a 0 us request: the release is not observable")
    assert _effective_us() > 0  # the request ended with its process


def test_a_refused_request_is_reported_not_raised(monkeypatch):
    from embodied_algos.rtlink import timing

    monkeypatch.setattr(timing, "_CPU_DMA_LATENCY", "/nonexistent/cpu_dma_latency")
    monkeypatch.setattr(timing, "_latency_request", None)
    assert timing.hold_cpu_wakeup_latency().startswith("refused: /nonexistent/cpu_dma_latency")
