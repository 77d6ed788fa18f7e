"""The robot server against a hand-driven client: bad packets are counted and never applied, the
miss limit stops the robot, the stop must be acknowledged, garbage does not crash it."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from embodied_algos.rtlink import protocol as P
from embodied_algos.rtlink.client import LinkClient

BAD = 5.0  # N m added on joint 1 by every bad command: no applied torque may carry it


def _moving(link: LinkClient, seed: int = 10001) -> np.ndarray:
    """Start an episode and the motion; returns the hold torque the robot settled with."""
    st = link.wait_state(2.0)
    if int(st["mode"]) == P.STOPPED:
        link.acknowledge()
    link.start(seed)
    st = link.wait_state(1.0)
    while int(st["mode"]) != P.READY:
        st = link.wait_state(1.0)
    hold = np.array(st["tau_J"], dtype=float)
    while int(st["mode"]) == P.READY:
        link.command(int(st["cycle"]), np.zeros(7), P.START_MOTION)
        st = link.wait_state(1.0)
    return hold


def _send(link: LinkClient, rec: np.ndarray, seq: int | None = None, session: int | None = None,
          mangle=None) -> bytes:
    if seq is None:
        link.seq += 1
        seq = link.seq
    data = P.encode(rec, link.session if session is None else session, seq, time.monotonic_ns())
    if mangle is not None:
        data = mangle(data)
    link.sock.send(data)
    return data


def _command(cycle: int, tau: np.ndarray) -> np.ndarray:
    rec = P.new(P.COMMAND)
    rec["cycle"], rec["tau"] = cycle, tau
    return rec


def test_bad_commands_are_counted_and_never_move_the_robot(tolerant_server):
    server = tolerant_server  # counts, not stops: a scheduler stall must not end the motion
    link = LinkClient("127.0.0.1", server.port)
    try:
        link.hello()
        hold = _moving(link)
        bad = hold.copy()
        bad[0] += BAD
        inf = hold.copy()
        inf[2] = np.inf
        huge = hold.copy()
        huge[5] = 50.0
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        injections = [
            ("truncated", lambda c: _send(link, _command(c, bad), mangle=lambda d: d[:-8])),
            ("malformed", lambda c: _send(link, _command(c, bad), mangle=lambda d: d[:50] + bytes([d[50] ^ 4]) + d[51:])),
            ("malformed", lambda c: _send(link, _command(c, inf))),
            ("malformed", lambda c: _send(link, _command(c, huge))),
            ("malformed", lambda c: _send(link, _command(c + 1000, bad))),  # a cycle not sent yet
            ("foreign", lambda c: _send(link, _command(c, bad), session=link.session ^ 1)),
            ("foreign", lambda c: other.sendto(P.encode(_command(c, bad), link.session, link.seq + 100, 0),
                                               ("127.0.0.1", server.port))),
            ("stale", lambda c: _send(link, _command(c - 2, bad))),
            ("out_of_order", None),  # below: after the good command, with a seq it skipped
        ]
        expected = dict.fromkeys(P.REJECT_CATEGORIES, 0)
        applied = []
        st = link.wait_state(1.0)
        for i in range(160):
            cycle = int(st["cycle"])
            late = None
            if i % 15 == 5 and i // 15 < len(injections):  # a bad packet first, then the good command
                category, inject = injections[i // 15]
                if inject is None:
                    link.seq += 1
                    late = link.seq  # a seq the good command skips
                else:
                    inject(cycle)
                expected[category] += 1
            link.command(cycle, hold)
            if late is not None:
                _send(link, _command(cycle, bad), seq=late)
            if i % 15 == 9:  # the good command again, byte for byte: a duplicate
                link.sock.send(link.last_datagram)
                expected["duplicate"] += 1
            st = link.wait_state(1.0)
            applied.append(np.array(st["tau_J"]))
            assert int(st["mode"]) == P.MOVING, P.STOP_CODES[int(st["stop_code"])]
        other.close()
        time.sleep(0.05)
        st = link.wait_state(1.0)
        got = dict(zip(P.REJECT_CATEGORIES, (int(x) for x in st["rejected"])))
        for category, n in expected.items():
            if category == "stale":  # also the good commands that missed their cycle on a busy machine
                assert got[category] >= n, (category, got)
            else:
                assert got[category] == n, (category, got)
        applied = np.array(applied)
        assert not np.any(np.abs(applied[:, 0] - bad[0]) < 1e-9), "a bad command's torque was applied"
        assert not np.any(~np.isfinite(applied))
    finally:
        link.bye()
        link.close()


def test_missed_cycles_stop_the_robot_until_the_stop_is_acknowledged(server):
    link = LinkClient("127.0.0.1", server.port)
    try:
        link.hello()
        hold = _moving(link)
        st = link.wait_state(1.0)
        for _ in range(30):
            link.command(int(st["cycle"]), hold)
            st = link.wait_state(1.0)
        quiet_from = time.time()
        # no more commands: the robot must stop after 20 missed cycles, and stay stopped
        seen = []
        while int(st["mode"]) == P.MOVING and len(seen) < 500:
            seen.append(int(st["missed_consecutive"]))
            st = link.wait_state(1.0)
        assert int(st["mode"]) == P.STOPPED and P.STOP_CODES[int(st["stop_code"])] == "link_lost"
        assert 10 <= max(seen) <= 19  # counted up to the limit (a state or two may be lost under load)
        stop = [e for e in server.events() if e["event"] == "robot_stopped" and e["wall"] >= quiet_from][-1]
        assert stop["reason"] == "link_lost"
        assert 19.0 <= stop["since_last_command_ms"] < 500.0  # 20 cycles; generous on a loaded machine
        with pytest.raises(P.LinkError, match="acknowledge"):
            link.start(10002)  # no motion before the stop is acknowledged
        time.sleep(0.2)
        st = link.wait_state(1.0)
        assert int(st["mode"]) == P.STOPPED
        assert np.abs(st["dq"]).max() < 0.05  # held where it stopped
        reply = link.acknowledge()
        assert int(reply["status"]) == P.OK
        assert int(link.wait_state(1.0)["mode"]) == P.IDLE
        ep = link.start(10002)
        assert int(ep["status"]) == P.OK
    finally:
        link.bye()
        link.close()


def test_a_flood_of_garbage_neither_crashes_the_server_nor_moves_the_arm(server):
    link = LinkClient("127.0.0.1", server.port)
    try:
        link.hello()
        link.wait_state(2.0)
        if int(link.state["mode"]) == P.STOPPED:
            link.acknowledge()
        link.start(10003)  # ready: braked, waiting for the first command
        q0 = np.array(link.wait_state(1.0)["q"])
        flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = np.random.default_rng(0)
        sent = 0
        end = time.monotonic() + 1.0
        while time.monotonic() < end and sent < 30000:
            n = int(rng.integers(0, 700))
            payload = rng.bytes(n)
            if sent % 3 == 0:  # some with the right magic and version, to get past the first checks
                payload = P.MAGIC + (1).to_bytes(2, "little") + payload[6:]
            flood.sendto(payload, ("127.0.0.1", server.port))
            sent += 1
            if sent % 200 == 0:
                link.wait_state(0.5)  # the stream goes on meanwhile
        flood.close()
        time.sleep(0.1)
        st = link.wait_state(1.0)
        assert int(st["mode"]) == P.READY  # nothing started the motion
        assert np.array_equal(np.array(st["q"]), q0)
        rejected = int(np.sum(st["rejected"]))
        assert rejected >= 0.5 * sent, (rejected, sent)  # counted (the kernel may drop some when full)
        assert server.proc.poll() is None
    finally:
        link.bye()
        link.close()


def test_the_server_refuses_a_bad_port_and_task_in_one_line(capsys):
    from embodied_algos.cli import main

    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    taken = busy.getsockname()[1]
    try:
        for argv, message in ((["--task", "RJ46", "--port", "0"], "unknown task 'RJ46'; allowed: RJ45, SFP"),
                              (["--task", "SFP", "--port", "70000"], "--port must be an integer in 0..65535"),
                              (["--task", "SFP", "--port", "abc"], "--port must be an integer"),
                              (["--task", "rj45", "--port", "0", "--deadline-us", "5000"], "--deadline-us 5000"),
                              (["--task", "rj45", "--port", str(taken)], f"cannot listen on 127.0.0.1:{taken}")):
            assert main(["robot-server", *argv]) == 2
            lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("embodied")]
            assert len(lines) == 1 and lines[0].startswith("embodied robot-server: error: ") and message in lines[0]
    finally:
        busy.close()
