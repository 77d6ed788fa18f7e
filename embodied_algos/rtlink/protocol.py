"""The robot link's wire format: fixed-size, versioned, CRC32-checked UDP datagrams.

Every datagram is one packet: a 28-byte header, a payload whose layout (and so the packet's
size) is fixed by the packet type, and the CRC-32 (IEEE 802.3, ``zlib.crc32``) of all bytes
before it. All numbers are little-endian, nothing is padded. The layouts are numpy structured
dtypes (:data:`LAYOUTS`); ``docs/deployment.md`` prints the same tables, generated from them by
:func:`spec_markdown` (a test keeps the two equal).

A receiver checks, in this order, and rejects the packet at the first failure, counting it by
category (:data:`REJECT_CATEGORIES`), without acting on it:

1. ``truncated``: shorter than the header + CRC, or shorter than its type's size;
2. ``malformed``: wrong magic, another protocol version, an unknown type, longer than its
   type's size, a CRC mismatch, or a value that cannot be (a non-finite or out-of-range torque);
3. ``foreign``: another session's id or another peer's address;
4. ``duplicate`` / ``out_of_order``: a header ``seq`` already seen / older than the newest seen
   (a 64-packet window, :class:`SeqWindow`): a real-time stream never uses a late packet;
5. ``stale``: in order, but too late to use (a command answering a cycle that has passed, a
   state older than one already queued behind it).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np

MAGIC = b"EMBL"
VERSION = 1

# packet types
HELLO, WELCOME, START, EPISODE, COMMAND, STATE, ACK, REPLY, BYE = range(1, 10)
TYPE_NAMES = {HELLO: "HELLO", WELCOME: "WELCOME", START: "START", EPISODE: "EPISODE",
              COMMAND: "COMMAND", STATE: "STATE", ACK: "ACK", REPLY: "REPLY", BYE: "BYE"}

# robot modes (STATE.mode)
IDLE, READY, MOVING, STOPPED = range(4)
MODE_NAMES = ("idle", "ready", "moving", "stopped")

#: stop codes (STATE.stop_code, STATE.result_stop): 0 = none; the env's stop reasons, then the link's
STOP_CODES = {0: None, 1: "reflex", 2: "joint_position", 3: "joint_velocity", 4: "diverged",
              5: "link_lost", 6: "client_left", 7: "server_error", 255: "other"}
STOP_NUMBERS = {name: code for code, name in STOP_CODES.items() if name is not None}

# statuses (WELCOME.status, EPISODE.status, REPLY.status)
OK, BUSY, REFUSED_STOPPED, REFUSED_MOVING, BAD_VERSION, NOT_STOPPED, ERROR = range(7)
STATUS_NAMES = ("ok", "busy", "refused: stopped, acknowledge first", "refused: moving",
                "bad version", "nothing to acknowledge", "error")

# COMMAND.flags
START_MOTION = 1

TASK_CODES = {"rj45": 1, "sfp": 2}
TASK_NAMES = {v: k for k, v in TASK_CODES.items()}

REJECT_CATEGORIES = ("truncated", "malformed", "foreign", "duplicate", "out_of_order", "stale")

N_JOINTS = 7

HEADER = [("magic", "S4"), ("version", "<u2"), ("type", "<u2"), ("session", "<u4"),
          ("seq", "<u8"), ("sent_ns", "<u8")]
TRAILER = [("crc", "<u4")]

_PAYLOADS: dict[int, list] = {
    HELLO: [("nonce", "<u4"), ("digest", "<u4")],
    WELCOME: [("status", "u1"), ("task", "u1"), ("mode", "u1"), ("stop_code", "u1"),
              ("digest", "<u4"), ("n_substeps", "<u2"), ("miss_limit", "<u2"), ("horizon", "<u4"),
              ("cycle_ns", "<u4"), ("deadline_ns", "<u4")],
    START: [("request", "<u4"), ("seed", "<u8"), ("has_seed", "u1")],
    EPISODE: [("request", "<u4"), ("status", "u1"), ("episode", "<u4"), ("seed", "<u8"),
              ("receptacle_pos_estimate", "<f8", (3,)), ("receptacle_yaw_estimate", "<f8"),
              ("grasp_offset_estimate", "<f8", (3,)), ("q", "<f8", (N_JOINTS,)),
              ("obs_ft", "<f8", (6,)), ("obs_pose", "<f8", (6,))],
    COMMAND: [("cycle", "<u8"), ("flags", "<u2"), ("tau", "<f8", (N_JOINTS,))],
    STATE: [
        # the robot, now
        ("cycle", "<u8"), ("mode", "u1"), ("stop_code", "u1"), ("substep", "<u2"),
        ("episode", "<u4"), ("steps_done", "<u4"), ("sim_time", "<f8"),
        ("q", "<f8", (N_JOINTS,)), ("dq", "<f8", (N_JOINTS,)), ("tau_J", "<f8", (N_JOINTS,)),
        ("ee_pos", "<f8", (3,)), ("ee_quat", "<f8", (4,)), ("ft", "<f8", (6,)),
        # the link, as the server sees it
        ("rtt_ns", "<u4"), ("late_ns", "<u4"), ("missed_consecutive", "<u2"), ("missed_total", "<u4"),
        ("answered_total", "<u4"), ("rejected", "<u4", (len(REJECT_CATEGORIES),)),
        # the last finished policy step (sticky until the next one finishes): simulator truth
        ("result_step", "<u4"), ("reward", "<f8"), ("success", "u1"), ("geometric_success", "u1"),
        ("done", "u1"), ("result_stop", "u1"), ("peak_force", "<f8"), ("peak_ext_force_norm", "<f8"),
        ("obs_ft", "<f8", (6,)), ("obs_pose", "<f8", (6,)), ("truth", "<f8", (6,)), ("inside", "u1"),
    ],
    ACK: [("request", "<u4"), ("stop_event", "<u4")],
    REPLY: [("request", "<u4"), ("of_type", "<u2"), ("status", "u1"), ("mode", "u1"), ("stop_code", "u1")],
    BYE: [("reason", "u1")],
}

#: type -> the packet's numpy dtype (header, payload, CRC)
LAYOUTS: dict[int, np.dtype] = {t: np.dtype(HEADER + p + TRAILER) for t, p in _PAYLOADS.items()}
#: type -> the packet's size in bytes
SIZES = {t: dt.itemsize for t, dt in LAYOUTS.items()}
HEADER_SIZE = np.dtype(HEADER).itemsize
MIN_SIZE = HEADER_SIZE + 4
#: STATE.truth order
TRUTH_FIELDS = ("l_x", "l_y", "l_z", "tilt", "yaw", "force")


class LinkError(RuntimeError):
    """The link failed: no server answered, or it went silent."""


class Reject(Exception):  # noqa: N818 - a verdict, not an error of the program
    """A packet that is not acted on; ``category`` is one of :data:`REJECT_CATEGORIES`."""

    def __init__(self, category: str, why: str) -> None:
        super().__init__(f"{category}: {why}")
        self.category = category
        self.why = why


def new(ptype: int) -> np.ndarray:
    """A zeroed packet record of ``ptype`` (fill it, then :func:`encode`)."""
    rec = np.zeros((), dtype=LAYOUTS[ptype])
    rec["magic"] = MAGIC
    rec["version"] = VERSION
    rec["type"] = ptype
    return rec


def encode(rec: np.ndarray, session: int, seq: int, sent_ns: int) -> bytes:
    """The datagram of ``rec`` with its header filled and its CRC computed."""
    rec["session"] = session
    rec["seq"] = seq
    rec["sent_ns"] = sent_ns
    raw = bytearray(rec.tobytes())
    crc = zlib.crc32(memoryview(raw)[:-4])
    raw[-4:] = crc.to_bytes(4, "little")
    return bytes(raw)


def decode(data: bytes) -> np.ndarray:
    """The packet record of a datagram; raises :class:`Reject` (``truncated`` / ``malformed``)."""
    n = len(data)
    if n < MIN_SIZE:
        raise Reject("truncated", f"{n} bytes, shorter than a header")
    if data[:4] != MAGIC:
        raise Reject("malformed", "bad magic")
    version = int.from_bytes(data[4:6], "little")  # the header's layout is the same in every version
    if version != VERSION:
        raise Reject("malformed", f"protocol version {version}, expected {VERSION}")
    ptype = int.from_bytes(data[6:8], "little")
    size = SIZES.get(ptype)
    if size is None:
        raise Reject("malformed", f"unknown packet type {ptype}")
    if n < size:
        raise Reject("truncated", f"{TYPE_NAMES[ptype]} of {n} bytes, expected {size}")
    if n > size:
        raise Reject("malformed", f"{TYPE_NAMES[ptype]} of {n} bytes, expected {size}")
    if zlib.crc32(memoryview(data)[:-4]) != int.from_bytes(data[-4:], "little"):
        raise Reject("malformed", "CRC mismatch")
    return np.frombuffer(data, dtype=LAYOUTS[ptype], count=1)[0]


def check_torque(tau: np.ndarray, limit: np.ndarray) -> None:
    """A command's torque must be finite and within the joints' limits (else ``malformed``)."""
    for i in range(len(tau)):
        v = float(tau[i])
        if not math.isfinite(v):
            raise Reject("malformed", f"non-finite torque on joint {i + 1}")
        if abs(v) > limit[i] * 1.0001:
            raise Reject("malformed", f"torque {v:.1f} N m on joint {i + 1} beyond its limit {limit[i]:g} N m")


class SeqWindow:
    """Which header ``seq`` numbers one peer's packets already used: a packet must be newer than
    every one seen (a 64-packet bitmap tells a duplicate from one that arrives out of order)."""

    WIDTH = 64

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the peer (a new session)."""
        self.top = 0
        self.bits = 0

    def check(self, seq: int) -> None:
        """Raise :class:`Reject` for a duplicate or out-of-order ``seq``; else record it."""
        if seq > self.top:
            shift = seq - self.top
            self.bits = ((self.bits << shift) | 1) & ((1 << self.WIDTH) - 1) if shift < self.WIDTH else 1
            self.top = seq
            return
        back = self.top - seq
        if back < self.WIDTH and (self.bits >> back) & 1:
            raise Reject("duplicate", f"seq {seq} already received")
        if back < self.WIDTH:
            self.bits |= 1 << back
        raise Reject("out_of_order", f"seq {seq} after {self.top}")


@dataclass
class RejectCounts:
    """How many packets were rejected, by category (and the last reason of each)."""

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_CATEGORIES, 0))
    last: dict[str, str] = field(default_factory=dict)

    def add(self, reject: Reject) -> None:
        self.counts[reject.category] += 1
        self.last[reject.category] = reject.why

    def total(self) -> int:
        return sum(self.counts.values())

    def as_array(self) -> list[int]:
        return [min(self.counts[c], 2**32 - 1) for c in REJECT_CATEGORIES]


def spec_markdown() -> str:
    """The packet tables of ``docs/deployment.md``: the header once, then each type's payload
    (absolute offsets; the CRC-32 is the last 4 bytes of every packet)."""
    kinds = {"u": "uint", "i": "int", "f": "float"}

    def rows(dt: np.ndarray, names) -> list[str]:
        out = ["| field | type | offset | bytes |", "|---|---|---|---|"]
        for name in names:
            sub, offset = dt.fields[name][:2]
            base = sub.base if sub.shape else sub
            kind = f"bytes[{base.itemsize}]" if base.kind == "S" else f"{kinds[base.kind]}{base.itemsize * 8}"
            shape = f"[{sub.shape[0]}]" if sub.shape else ""
            out.append(f"| {name} | {kind}{shape} | {offset} | {sub.itemsize} |")
        return out

    header = [name for name, *_ in HEADER]
    any_dt = LAYOUTS[BYE]
    lines = [f"**Header** (every packet, {HEADER_SIZE} bytes; then the payload; then `crc`, uint32, the "
             "last 4 bytes)", "", *rows(any_dt, header), ""]
    for ptype, dt in LAYOUTS.items():
        lines.append(f"**{TYPE_NAMES[ptype]}** (type {ptype}, {dt.itemsize} bytes)")
        lines.append("")
        lines += rows(dt, [n for n in dt.names if n not in header and n != "crc"])
        lines.append("")
    return "\n".join(lines)
