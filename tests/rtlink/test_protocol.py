"""The wire format and the control PC's packet checks, without a simulator: a fake server socket
sends the client good and bad datagrams."""

from __future__ import annotations

import re
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from embodied_algos.rtlink import protocol as P
from embodied_algos.rtlink.client import LinkClient

DOCS = Path(__file__).resolve().parents[2] / "docs" / "deployment.md"


def _packet(ptype: int, **fields) -> np.ndarray:
    rec = P.new(ptype)
    for k, v in fields.items():
        rec[k] = v
    return rec


def test_every_type_round_trips_at_its_fixed_size():
    for ptype, size in P.SIZES.items():
        rec = P.new(ptype)
        data = P.encode(rec, session=7, seq=3, sent_ns=11)
        assert len(data) == size
        back = P.decode(data)
        assert int(back["type"]) == ptype and int(back["session"]) == 7 and int(back["seq"]) == 3
    state = _packet(P.STATE, cycle=42, q=np.arange(7.0), ft=[1, 2, 3, 4, 5, 6])
    back = P.decode(P.encode(state, 1, 1, 0))
    assert int(back["cycle"]) == 42 and np.array_equal(back["q"], np.arange(7.0)) and back["ft"][5] == 6


@pytest.mark.parametrize("mangle, category, why", [
    (lambda d: d[:-1], "truncated", "expected"),
    (lambda d: d[:20], "truncated", "shorter than a header"),
    (lambda d: b"XXXX" + d[4:], "malformed", "bad magic"),
    (lambda d: d[:4] + (2).to_bytes(2, "little") + d[6:], "malformed", "protocol version 2"),
    (lambda d: d[:6] + (77).to_bytes(2, "little") + d[8:], "malformed", "unknown packet type 77"),
    (lambda d: d + b"\0", "malformed", "expected"),
    (lambda d: d[:40] + bytes([d[40] ^ 1]) + d[41:], "malformed", "CRC mismatch"),
])
def test_a_damaged_datagram_is_rejected_by_category(mangle, category, why):
    data = P.encode(_packet(P.COMMAND, cycle=5, tau=np.ones(7)), 1, 1, 0)
    with pytest.raises(P.Reject) as err:
        P.decode(mangle(data))
    assert err.value.category == category and why in err.value.why


def test_torque_checks():
    limit = np.array([87.0] * 4 + [12.0] * 3)
    P.check_torque(np.array([80.0, -80, 0, 0, 11.9, -11.9, 0]), limit)
    for bad, why in ((np.array([np.nan] + [0.0] * 6), "non-finite"), (np.array([0.0] * 6 + [13.0]), "beyond")):
        with pytest.raises(P.Reject) as err:
            P.check_torque(bad, limit)
        assert err.value.category == "malformed" and why in err.value.why


def test_the_sequence_window_tells_duplicates_from_late_packets():
    w = P.SeqWindow()
    for seq in (1, 2, 5):
        w.check(seq)
    for seq, category in ((5, "duplicate"), (2, "duplicate"), (4, "out_of_order"), (4, "duplicate"),
                          (1, "duplicate")):
        with pytest.raises(P.Reject) as err:
            w.check(seq)
        assert err.value.category == category, seq
    w.check(200)  # far ahead: the window moves on
    with pytest.raises(P.Reject) as err:
        w.check(100)
    assert err.value.category == "out_of_order"


def test_the_spec_in_the_docs_is_the_code():
    text = DOCS.read_text()
    tables = P.spec_markdown()
    assert tables in text, "docs/deployment.md's packet tables differ from protocol.spec_markdown()"
    assert f"version {P.VERSION}" in text
    for code, name in P.STOP_CODES.items():
        if name:
            assert re.search(rf"\| {code} \| `{name}` \|", text), name


class FakeServer:
    """A UDP socket playing the server: it welcomes the client, then sends what the test says."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.session, self.seq, self.client = 99, 0, None

    def welcome_once(self) -> None:
        self.sock.settimeout(5)
        data, self.client = self.sock.recvfrom(2048)
        assert int(P.decode(data)["type"]) == P.HELLO
        self.send(_packet(P.WELCOME, status=P.OK, task=1))

    def send(self, rec: np.ndarray, seq: int | None = None, session: int | None = None) -> bytes:
        if seq is None:
            self.seq += 1
            seq = self.seq
        data = P.encode(rec, self.session if session is None else session, seq, time.monotonic_ns())
        self.sock.sendto(data, self.client)
        return data

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.client)


def test_the_client_rejects_and_counts_bad_states_and_uses_only_good_ones():
    srv = FakeServer()
    link = LinkClient("127.0.0.1", srv.port, connect_timeout_s=3)
    t = threading.Thread(target=srv.welcome_once)
    t.start()
    link.hello()
    t.join()
    assert link.session == srv.session
    moving = dict(mode=P.MOVING)
    good = srv.send(_packet(P.STATE, cycle=10, q=np.full(7, 0.1), **moving))
    assert int(link.wait_state(1.0)["cycle"]) == 10
    bad_q = np.full(7, 9.0)  # no state the client returns may carry it
    srv.raw(good[:-3])  # truncated
    srv.raw(good[:100] + bytes([good[100] ^ 0xFF]) + good[101:])  # CRC
    srv.send(_packet(P.STATE, cycle=11, q=bad_q, **moving), session=5)  # another session (seq 3)
    srv.raw(good)  # the same datagram again
    srv.send(_packet(P.STATE, cycle=9, q=bad_q, **moving))  # in order (seq 4), older than cycle 10: stale
    srv.send(_packet(P.STATE, cycle=11, q=bad_q, **moving), seq=3)  # below seq 4, never seen: out of order
    srv.send(_packet(P.COMMAND, cycle=11))  # a client's packet type
    srv.send(_packet(P.STATE, cycle=12, q=np.full(7, 0.2), **moving))
    srv.send(_packet(P.STATE, cycle=13, q=np.full(7, 0.3), **moving))  # supersedes 12 if both queued
    time.sleep(0.2)
    st = link.wait_state(1.0)
    assert int(st["cycle"]) == 13 and np.allclose(st["q"], 0.3)
    counts = link.rejects.counts
    assert counts["truncated"] == 1 and counts["foreign"] == 1 and counts["duplicate"] == 1
    assert counts["out_of_order"] == 1
    assert counts["malformed"] == 2  # the CRC and the client-type packet
    assert counts["stale"] == 2  # cycle 9, and cycle 12 superseded by 13
    assert link.lost_states == 1  # cycle 11 never came intact
    srv.send(_packet(P.STATE, cycle=20, **moving))  # 14..19 neither
    link.wait_state(1.0)
    assert link.lost_states == 7
    link.close()
    srv.sock.close()
