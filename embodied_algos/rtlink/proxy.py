"""A lossy UDP proxy on loopback, for fault injection between the control PC and the robot server.

``python -m embodied_algos.rtlink.proxy --target 127.0.0.1:P [--listen 0] [--drop 0.01] ...``
listens for the client and forwards its datagrams to the server (the server sees the proxy as
its client) and the server's back to the client, dropping, delaying, duplicating and reordering
them at set rates (each direction drawn independently from a seeded generator), and can drop a
burst of consecutive client-to-server datagrams. It prints ``proxy listening on HOST:PORT`` and,
on exit (SIGINT / SIGTERM / ``--duration-s``), its counters as JSON on stdout.
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import random
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

UP, DOWN = "client_to_server", "server_to_client"


@dataclass
class Faults:
    """Rates (0..1, per datagram) and sizes of what the proxy does to the traffic."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0  # hold a datagram back until the next one in its direction has passed
    delay_us: float = 0.0  # added to the datagrams delayed
    jitter_us: float = 0.0  # uniform 0..jitter on top
    delay_rate: float = 1.0  # the share of datagrams delayed
    burst_after: int | None = None  # client-to-server datagrams forwarded before the burst
    burst_len: int = 0  # consecutive client-to-server datagrams dropped then
    directions: tuple[str, ...] = (UP, DOWN)

    def check(self) -> None:
        for name in ("drop", "duplicate", "reorder", "delay_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be a rate in [0, 1], got {v}")
        if self.delay_us < 0 or self.jitter_us < 0 or self.burst_len < 0:
            raise ValueError("delays and the burst length must be >= 0")


@dataclass
class Counters:
    forwarded: dict[str, int] = field(default_factory=lambda: {UP: 0, DOWN: 0})
    dropped: dict[str, int] = field(default_factory=lambda: {UP: 0, DOWN: 0})
    duplicated: dict[str, int] = field(default_factory=lambda: {UP: 0, DOWN: 0})
    reordered: dict[str, int] = field(default_factory=lambda: {UP: 0, DOWN: 0})
    burst_dropped: int = 0


class LossyProxy:
    """See the module docstring."""

    def __init__(self, target: tuple[str, int], faults: Faults, listen: tuple[str, int] = ("127.0.0.1", 0),
                 seed: int = 0) -> None:
        faults.check()
        self.faults = faults
        self.rng = random.Random(seed)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(listen)
        self.front.setblocking(False)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.connect(target)
        self.back.setblocking(False)
        for s in (self.front, self.back):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.address = self.front.getsockname()
        self.client: tuple | None = None
        self.counters = Counters()
        self._queue: list[tuple[int, int, str, bytes]] = []
        self._held: dict[str, bytes | None] = {UP: None, DOWN: None}
        self._n = 0
        self._up_seen = 0
        self._stop = False

    def _emit(self, direction: str, data: bytes) -> None:
        try:
            if direction == UP:
                self.back.send(data)
            elif self.client is not None:
                self.front.sendto(data, self.client)
        except OSError:
            pass
        self.counters.forwarded[direction] += 1

    def _schedule(self, direction: str, data: bytes, now: int) -> None:
        f = self.faults
        delay = 0.0
        if (f.delay_us or f.jitter_us) and (f.delay_rate >= 1.0 or self.rng.random() < f.delay_rate):
            delay = f.delay_us + (self.rng.random() * f.jitter_us if f.jitter_us else 0.0)
        if delay <= 0:
            self._emit(direction, data)
            return
        self._n += 1
        heapq.heappush(self._queue, (now + int(delay * 1e3), self._n, direction, data))

    def _incoming(self, direction: str, data: bytes) -> None:
        f, c, rng = self.faults, self.counters, self.rng
        now = time.monotonic_ns()
        if direction == UP:
            self._up_seen += 1
            if f.burst_after is not None and f.burst_after < self._up_seen <= f.burst_after + f.burst_len:
                c.burst_dropped += 1
                return
        if direction not in f.directions:
            self._schedule(direction, data, now)
            return
        if f.drop and rng.random() < f.drop:
            c.dropped[direction] += 1
            return
        copies = 2 if f.duplicate and rng.random() < f.duplicate else 1
        if copies == 2:
            c.duplicated[direction] += 1
        held = self._held[direction]
        if held is None and f.reorder and rng.random() < f.reorder:
            self._held[direction] = data  # goes out after the next one
            c.reordered[direction] += 1
            return
        for _ in range(copies):
            self._schedule(direction, data, now)
        if held is not None:
            self._held[direction] = None
            self._schedule(direction, held, now)

    def run(self, duration_s: float | None = None) -> None:
        end = None if duration_s is None else time.monotonic() + duration_s
        socks = [self.front, self.back]
        while not self._stop and (end is None or time.monotonic() < end):
            now = time.monotonic_ns()
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._queue)
                self._emit(direction, data)
            timeout = 0.05 if not self._queue else max(0.0, (self._queue[0][0] - now) / 1e9)
            r, _, _ = select.select(socks, [], [], timeout)
            for s in r:
                while True:
                    try:
                        data, addr = s.recvfrom(4096)
                    except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                        break
                    if s is self.front:
                        self.client = addr
                        self._incoming(UP, data)
                    else:
                        self._incoming(DOWN, data)

    def stop(self, *_: Any) -> None:
        self._stop = True

    def report(self) -> dict[str, Any]:
        c = self.counters
        return {"faults": {**self.faults.__dict__, "directions": list(self.faults.directions)},
                "forwarded": c.forwarded, "dropped": c.dropped, "duplicated": c.duplicated,
                "reordered": c.reordered, "burst_dropped": c.burst_dropped}


class GarbageFlood:
    """Random datagrams (0 to ``max_len`` bytes, seeded) sent to ``host:port`` from a thread.

    Tens of thousands a second, far more than the link's own traffic: what a robot must shrug off.
    The thread drops itself to normal scheduling, so it never inherits a real-time priority from
    the thread that starts it. :attr:`sent` counts the datagrams; :meth:`stop` is idempotent.
    """

    def __init__(self, port: int, seed: int = 0, max_len: int = 700, host: str = "127.0.0.1") -> None:
        self.target, self.seed, self.max_len = (host, int(port)), int(seed), int(max_len)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # not the policy thread's priority
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = np.random.default_rng(self.seed)
        while not self._stop.is_set():
            sock.sendto(rng.bytes(int(rng.integers(0, self.max_len))), self.target)
            self.sent += 1
            if self.sent % 50 == 0:
                time.sleep(0.001)
        sock.close()

    def start(self) -> GarbageFlood:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m embodied_algos.rtlink.proxy", description=__doc__.split("\n")[0])
    ap.add_argument("--target", required=True, help="the robot server, HOST:PORT")
    ap.add_argument("--listen", type=int, default=0, help="port for the client (0: any free one)")
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--duplicate", type=float, default=0.0)
    ap.add_argument("--reorder", type=float, default=0.0)
    ap.add_argument("--delay-us", type=float, default=0.0)
    ap.add_argument("--jitter-us", type=float, default=0.0)
    ap.add_argument("--delay-rate", type=float, default=1.0, help="share of datagrams delayed (default all)")
    ap.add_argument("--burst-after", type=int, default=None, help="client datagrams forwarded before the burst")
    ap.add_argument("--burst-len", type=int, default=0, help="consecutive client datagrams dropped in the burst")
    ap.add_argument("--only", choices=("up", "down"), default=None,
                    help="apply the rates to one direction (up: client to server)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rt-priority", type=int, default=80,
                    help="SCHED_FIFO priority where permitted (a network does not stall for the scheduler; 0: none)")
    ap.add_argument("--duration-s", type=float, default=None)
    args = ap.parse_args(argv)
    host, _, port = args.target.rpartition(":")
    directions = {None: (UP, DOWN), "up": (UP,), "down": (DOWN,)}[args.only]
    faults = Faults(args.drop, args.duplicate, args.reorder, args.delay_us, args.jitter_us, args.delay_rate,
                    args.burst_after, args.burst_len, directions)
    try:
        proxy = LossyProxy((host, int(port)), faults, seed=args.seed)
    except (ValueError, OSError) as err:
        print(f"proxy: error: {err}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, proxy.stop)
    from embodied_algos.rtlink.timing import tune_process

    tune_process(args.rt_priority)
    print(f"proxy listening on {proxy.address[0]}:{proxy.address[1]}", flush=True)
    proxy.run(args.duration_s)
    print(json.dumps(proxy.report()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
