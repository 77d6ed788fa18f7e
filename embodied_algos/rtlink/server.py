"""The robot server: the insertion simulator standing in for a Franka arm behind a 1 kHz UDP link.

``embodied robot-server --task RJ45 --port P`` runs :class:`RobotServer`. Like the arm's control
interface, it sends the robot state every millisecond (joint positions, velocities and torques,
the TCP pose, the wrist F/T reading, a cycle number and a timestamp) and applies the joint torque
command that answers it; the torque is the whole joint torque (gravity included: the simulated
arm compensates nothing itself).

One physics step of 1 ms a cycle. The server reuses the environment's own episode code
(:meth:`InsertionEnv.step_physics`, so the force reflex, the joint limits, the connector and the
divergence checks apply exactly as in-process): its impedance controller is replaced by
:class:`_RemoteTorque`, whose ``apply`` -- called at every substep between ``mj_step1`` and
``mj_step2`` -- sends the state and waits for the command. A command that does not arrive within
``deadline`` of the state is a missed cycle: the last torque is applied again and the miss is
counted; ``miss_limit`` (20) missed cycles in a row stop the robot (``link_lost``, libfranka's
``communication_constraints_violation``).

Modes (:data:`~embodied_algos.rtlink.protocol.MODE_NAMES`):

* ``idle``: no episode; the arm is braked (physics does not advance);
* ``ready``: an episode was reset (START); braked until the first command, flagged
  ``START_MOTION``, answers a state;
* ``moving``: the episode runs in real time; it ends in ``idle`` (success, time limit) or
  ``stopped`` (force reflex, joint limit, divergence, link lost, the client leaving);
* ``stopped``: the arm holds the pose where it stopped under the robot's own impedance controller;
  START is refused until the client acknowledges the stop (ACK), which returns to ``idle``.

Every safety event (stop, acknowledgement, a client taking over or going silent) is logged on
stderr and kept in :attr:`RobotServer.events`.
"""

from __future__ import annotations

import gc
import json
import logging
import math
import os
import random
import select
import signal
import socket
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from embodied_algos.errors import UsageError
from embodied_algos.rtlink import protocol as P
from embodied_algos.rtlink.config import config_digest, config_text, split_env_kwargs, task_name
from embodied_algos.rtlink.timing import (
    DEFAULT_RT_PRIORITY,
    Series,
    machine_load,
    normal_priority,
    share_over,
    summary,
    tune_process,
)

log = logging.getLogger("embodied.robot_server")

#: a session whose client sent nothing for this long may be taken over by another client
CLIENT_SILENT_S = 1.0


class LinkStop(Exception):  # noqa: N818 - control flow out of the physics loop
    """The robot must stop (raised from inside the physics substep)."""

    def __init__(self, code: int, detail: str) -> None:
        super().__init__(detail)
        self.code = code
        self.detail = detail


class _RemoteTorque:
    """Stands in for the env's impedance controller while moving: the torque comes over the link."""

    def __init__(self, server: RobotServer, ctrl: Any) -> None:
        self._server = server
        self._ctrl = ctrl
        self.qpos, self.dof, self.act = ctrl.qpos, ctrl.dof, ctrl.act
        self.tau = np.array(ctrl.tau, dtype=float)

    def __getattr__(self, name: str) -> Any:  # effective_stiffness, max_force, site_pose, ...
        return getattr(self._ctrl, name)

    def begin_period(self, *args: Any) -> None:
        """The setpoint lives on the control PC."""

    def hold(self, *args: Any) -> None:
        """The setpoint lives on the control PC."""

    def reset(self) -> None:
        """Nothing to forget here."""

    def apply(self, s: float) -> None:
        n = self._server.sim.n_substeps
        tau = self._server._cycle(True, substep=int(round(s * n)) - 1)
        self.tau = tau
        self._server.sim._d.ctrl[self.act] = tau


class _HoldAtStop:
    """The robot's own controller holding the pose where the arm stopped (mode ``stopped``)."""

    def __init__(self, ctrl: Any) -> None:
        self._ctrl = ctrl
        ctrl.reset()
        self.pos, self.quat = ctrl.site_pose()
        self.qpos, self.dof, self.act = ctrl.qpos, ctrl.dof, ctrl.act

    def __getattr__(self, name: str) -> Any:
        return getattr(self._ctrl, name)

    def hold(self, period: float) -> None:
        self._ctrl.begin_period(self.pos, self.quat, period)

    def apply(self, s: float) -> None:
        self._ctrl.apply(s)


class RobotServer:
    """The simulated robot behind the link (see the module docstring).

    Args:
        task: ``rj45`` / ``sfp`` (any case).
        host, port: where to listen (port 0: an ephemeral port, see :attr:`port`).
        env_kwargs: the simulator's kwargs (:func:`~embodied_algos.rtlink.config.split_env_kwargs`).
        cycle_s: the control cycle (1 ms; also the physics step, ``physics_dt``).
        deadline_s: how long after sending a state the answering command may arrive.
        miss_limit: missed cycles in a row that stop the robot.
        record: keep per-cycle timings (:meth:`stats`).
    """

    def __init__(self, task: str, host: str = "127.0.0.1", port: int = 0, env_kwargs: dict | None = None,
                 cycle_s: float = 0.001, deadline_s: float = 0.0005, miss_limit: int = 20,
                 record: bool = True, event_log: str | Path | None = None) -> None:
        self.task = task_name(task)
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise UsageError(f"--port must be an integer in 0..65535 (0: any free port), got {port!r}")
        if not (0.0002 <= deadline_s < cycle_s):
            raise UsageError(f"--deadline-us {deadline_s * 1e6:g} must be at least 200 and below the "
                             f"{cycle_s * 1e6:g} us cycle")
        if not (isinstance(miss_limit, int) and miss_limit >= 1):
            raise UsageError(f"miss limit must be a positive integer, got {miss_limit!r}")
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as err:
            self.sock.close()
            raise UsageError(f"cannot listen on {host}:{port} ({err.strerror or err})") from err
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.host, self.port = self.sock.getsockname()[:2]
        try:
            sim_kwargs, client_kwargs = split_env_kwargs(env_kwargs)
            if client_kwargs:
                raise UsageError(f"{', '.join(client_kwargs)}: the control PC's settings (the observation), "
                                 f"not the robot's; give them to 'embodied deploy' instead")
        except UsageError:
            self.sock.close()
            raise
        self.sim_kwargs = dict(sim_kwargs)
        self.digest = config_digest(self.task, self.sim_kwargs)
        self.cycle_ns = int(round(cycle_s * 1e9))
        self.deadline_ns = int(round(deadline_s * 1e9))
        self.miss_limit = int(miss_limit)
        from embodied_envs.insertion.gym_env import InsertionGymEnv

        try:
            self.gym = InsertionGymEnv(task=self.task, obs_mode="state", physics_dt=cycle_s, **self.sim_kwargs)
        except (TypeError, ValueError) as err:
            self.sock.close()
            raise UsageError(f"--env-kwargs {self.sim_kwargs}: {err}") from err
        self.sim = self.gym.sim
        if self.sim.physics_dt * 1e9 != self.cycle_ns:
            raise UsageError("physics_dt is the link's cycle: leave it out of --env-kwargs")
        from embodied_envs.insertion.env import PANDA_TAU_MAX

        self.tau_limit = np.array(PANDA_TAU_MAX, dtype=float)
        self.event_log = None if event_log is None else Path(event_log)
        self.record = record
        # session
        self.peer: tuple | None = None
        self.session = 0
        self.nonce = None
        self.window = P.SeqWindow()
        self.last_heard = 0
        self.seq = 0
        self.rejects = P.RejectCounts()  # over the server's life (stats)
        self.session_rejects = P.RejectCounts()  # this session's (in every state)
        # robot
        self.mode = P.IDLE
        self.stop_code = 0
        self.stop_events = 0
        self.episode = 0
        self.steps_done = 0
        self._episode_replies: dict[int, np.ndarray] = {}
        self._ack_replies: dict[int, np.ndarray] = {}
        self._start_motion = False
        self._state = P.new(P.STATE)  # the state record; its result block is sticky
        self._sent_ns = 0
        # cycle bookkeeping
        self.tick = 0
        self._anchor_ns = time.monotonic_ns()
        self._anchor_tick = 0
        self._awaiting: int | None = None
        self._cmd: np.ndarray | None = None
        self._last_tau = np.array(self.sim.controller.tau, dtype=float)
        self._last_cmd_ns = 0
        self.missed_consecutive = 0
        self.missed_total = self.session_missed = 0
        self.answered_total = self.session_answered = 0
        self._last_rtt_ns = 0
        self.slips = 0
        self.events: list[dict[str, Any]] = []
        self._shutdown = False
        self.rtt_us = Series()
        self.late_us = Series()
        self.physics_us = Series()
        self.miss_flags = Series()
        self.substeps = Series()
        self.stalls: list[dict[str, Any]] = []  # cycles that left more than 2 ms late
        self._t_cmd_done = 0
        self._hold: _HoldAtStop | None = None
        self._quat = np.zeros(4)
        self.tuning: dict[str, Any] = {}
        self.started = time.time()

    # ------------------------------------------------------------------ events
    def _event(self, kind: str, **detail: Any) -> None:
        now = time.time()
        ev = {"t": round(now - self.started, 6), "wall": now, "cycle": self.tick, "event": kind,
              "mode": P.MODE_NAMES[self.mode], **detail}
        self.events.append(ev)
        log.warning("%s %s", kind, " ".join(f"{k}={v}" for k, v in detail.items()))
        if self.event_log is not None:
            with self.event_log.open("a") as fh:
                fh.write(json.dumps(ev) + "\n")

    # ------------------------------------------------------------------ sending
    def _send(self, rec: np.ndarray, addr: tuple | None = None) -> None:
        addr = addr or self.peer
        if addr is None:
            return
        self.seq += 1
        data = P.encode(rec, self.session if addr == self.peer else 0, self.seq, time.monotonic_ns())
        try:
            self.sock.sendto(data, addr)
        except OSError:  # a full buffer, a peer gone: the stream goes on
            pass

    def _reply(self, request: int, of_type: int, status: int, addr: tuple | None = None) -> np.ndarray:
        rec = P.new(P.REPLY)
        rec["request"], rec["of_type"], rec["status"] = request, of_type, status
        rec["mode"], rec["stop_code"] = self.mode, self.stop_code
        self._send(rec, addr)
        return rec

    def _fill_state(self, substep: int) -> np.ndarray:
        sim = self.sim
        d = sim._d
        rec = self._state
        rec["cycle"] = self.tick
        rec["mode"] = self.mode
        rec["stop_code"] = self.stop_code
        rec["substep"] = max(substep, 0)
        rec["episode"] = self.episode
        rec["steps_done"] = self.steps_done
        rec["sim_time"] = d.time
        rec["q"] = d.qpos[sim._arm_qpos]
        rec["dq"] = d.qvel[sim._arm_dof]
        rec["tau_J"] = self._last_tau
        rec["ee_pos"] = d.site_xpos[sim._tcp_site]
        mujoco.mju_mat2Quat(self._quat, d.site_xmat[sim._tcp_site])
        rec["ee_quat"] = self._quat
        rec["ft"] = sim.wrist_ft()
        rec["rtt_ns"] = min(self._last_rtt_ns, 2**32 - 1)
        rec["missed_consecutive"] = min(self.missed_consecutive, 65535)
        rec["missed_total"] = min(self.session_missed, 2**32 - 1)
        rec["answered_total"] = min(self.session_answered, 2**32 - 1)
        rec["rejected"] = self.session_rejects.as_array()
        return rec

    def _set_result(self, reward: float, done: bool, success: bool, geometric: bool, stop: int,
                    info: dict | None) -> None:
        rec = self._state
        sim = self.sim
        rec["result_step"] = self.steps_done
        rec["reward"] = reward
        rec["success"], rec["geometric_success"], rec["done"], rec["result_stop"] = success, geometric, done, stop
        info = info or {}
        rec["peak_force"] = float(info.get("peak_force", math.nan))
        rec["peak_ext_force_norm"] = float(info.get("peak_ext_force_norm", math.nan))
        rec["obs_ft"] = sim.wrist_ft()
        rec["obs_pose"] = self.gym._pose()
        st = sim.insertion_state()
        rec["truth"] = [getattr(st, f) for f in P.TRUTH_FIELDS]
        rec["inside"] = st.inside

    # ------------------------------------------------------------------ receiving
    def _drain(self, until_ns: int, want_command: bool) -> None:
        """Receive and handle packets until ``until_ns`` or, waiting for a command, until it came.

        The clock is checked after every packet, so a flood of datagrams delays no cycle by more
        than one packet's handling (a few microseconds).
        """
        sock = self.sock
        recv, on_packet, clock = sock.recvfrom, self._on_packet, time.monotonic_ns
        while True:
            remaining = until_ns - clock()
            if remaining <= 0:
                return
            r, _, _ = select.select([sock], [], [], remaining / 1e9)
            if not r:
                return
            while True:
                try:
                    data, addr = recv(2048)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable from a client gone away
                    break
                on_packet(data, addr)
                if want_command and self._cmd is not None:
                    return
                if clock() >= until_ns:
                    return

    def _on_packet(self, data: bytes, addr: tuple) -> None:
        try:
            rec = P.decode(data)
            ptype = int(rec["type"])
            if ptype == P.HELLO:
                self._on_hello(rec, addr)
                return
            if self.peer is None or addr != self.peer or int(rec["session"]) != self.session:
                raise P.Reject("foreign", f"{P.TYPE_NAMES[ptype]} from {addr} / session {int(rec['session'])}")
            self.window.check(int(rec["seq"]))
            self.last_heard = time.monotonic_ns()
            if ptype == P.COMMAND:
                self._on_command(rec)
            elif ptype == P.START:
                self._on_start(rec)
            elif ptype == P.ACK:
                self._on_ack(rec)
            elif ptype == P.BYE:
                self._on_bye()
            else:
                raise P.Reject("malformed", f"{P.TYPE_NAMES[ptype]} is a server's packet")
        except P.Reject as rej:
            self.rejects.add(rej)
            self.session_rejects.add(rej)

    def _on_hello(self, rec: np.ndarray, addr: tuple) -> None:
        now = time.monotonic_ns()
        nonce = int(rec["nonce"])
        if addr == self.peer and nonce == self.nonce:
            self._welcome(addr)  # a retransmitted or duplicated HELLO: the same session
            return
        live = self.peer is not None and now - self.last_heard < CLIENT_SILENT_S * 1e9
        if live and addr != self.peer:
            w = self._welcome_rec(P.BUSY)
            self._send(w, addr)
            self._event("client_refused", peer=f"{addr}", why="another client is connected")
            return
        if self.mode == P.MOVING:
            self._stop(P.STOP_NUMBERS["client_left"], "a new client connected while the robot was in motion")
        elif self.mode == P.READY:
            self.mode = P.IDLE
        old = self.peer
        self.peer, self.nonce = addr, nonce
        self.session = random.randrange(1, 2**32)
        self.window.reset()
        self.last_heard = now
        self.session_rejects = P.RejectCounts()
        self.session_missed = self.session_answered = 0
        self._episode_replies.clear()
        self._ack_replies.clear()
        self._event("client_connected", peer=f"{addr}", replaced=f"{old}" if old else None,
                    digest_match=int(rec["digest"]) == self.digest)
        self._welcome(addr)
        self._reanchor()

    def _welcome_rec(self, status: int) -> np.ndarray:
        w = P.new(P.WELCOME)
        w["status"], w["task"], w["mode"], w["stop_code"] = status, P.TASK_CODES[self.task], self.mode, self.stop_code
        w["digest"], w["n_substeps"], w["miss_limit"] = self.digest, self.sim.n_substeps, self.miss_limit
        w["horizon"], w["cycle_ns"], w["deadline_ns"] = self.sim.horizon, self.cycle_ns, self.deadline_ns
        return w

    def _welcome(self, addr: tuple) -> None:
        self._send(self._welcome_rec(P.OK), addr)

    def _on_command(self, rec: np.ndarray) -> None:
        cycle = int(rec["cycle"])
        if cycle > self.tick:
            raise P.Reject("malformed", f"a command for cycle {cycle}, not sent yet (now {self.tick})")
        # (the state of cycle T is answered while the server already waits for cycle T + 1's tick)
        if self.mode == P.READY and int(rec["flags"]) & P.START_MOTION and cycle >= self.tick - 1:
            self._start_motion = True
            return
        if self.mode != P.MOVING or self._awaiting is None or cycle < self._awaiting:
            raise P.Reject("stale", f"a command for cycle {cycle} (now {self.tick}, {P.MODE_NAMES[self.mode]})")
        if self._cmd is not None:
            raise P.Reject("duplicate", f"a second command for cycle {cycle}")
        tau = rec["tau"]
        P.check_torque(tau, self.tau_limit)
        self._cmd = np.array(tau, dtype=float)
        now = time.monotonic_ns()
        self._last_rtt_ns = now - self._sent_ns
        self._last_cmd_ns = now

    def _on_start(self, rec: np.ndarray) -> None:
        request = int(rec["request"])
        if request in self._episode_replies:
            self._send(self._episode_replies[request])  # the reply was lost: the same reply, a new seq
            return
        if self.mode in (P.MOVING, P.STOPPED):
            status = P.REFUSED_MOVING if self.mode == P.MOVING else P.REFUSED_STOPPED
            ep = P.new(P.EPISODE)
            ep["request"], ep["status"] = request, status
            self._send(ep)
            return
        seed = int(rec["seed"]) if int(rec["has_seed"]) else None
        t0 = time.monotonic_ns()
        self.sim.controller = getattr(self.sim.controller, "_ctrl", self.sim.controller)
        with normal_priority():  # tens of ms of CPU: no real-time thread on this core may wait for it
            self.gym.reset(seed=seed)
            gc.collect()
        sim = self.sim
        self.episode += 1
        self.steps_done = 0
        self.stop_code = 0
        self._last_tau = np.array(sim.controller.tau, dtype=float)
        self.mode = P.READY
        self._start_motion = False
        self._set_result(0.0, False, False, False, 0, None)
        self._state["result_step"] = 0
        ep = P.new(P.EPISODE)
        ep["request"], ep["status"], ep["episode"] = request, P.OK, self.episode
        ep["seed"] = 0 if seed is None else seed
        ep["receptacle_pos_estimate"] = sim.receptacle_pos_estimate
        ep["receptacle_yaw_estimate"] = sim.receptacle_yaw_estimate
        ep["grasp_offset_estimate"] = sim.grasp_offset_estimate
        ep["q"] = sim._d.qpos[sim._arm_qpos]
        ep["obs_ft"] = self._state["obs_ft"]
        ep["obs_pose"] = self._state["obs_pose"]
        self._send(ep)
        self._episode_replies = {request: ep}
        log.info("episode %d reset (seed %s) in %.1f ms", self.episode, seed, (time.monotonic_ns() - t0) / 1e6)
        self._reanchor()

    def _on_ack(self, rec: np.ndarray) -> None:
        request = int(rec["request"])
        if request in self._ack_replies:
            self._send(self._ack_replies[request])
            return
        if self.mode != P.STOPPED:
            self._reply(request, P.ACK, P.NOT_STOPPED)
            return
        self._event("stop_acknowledged", stop=P.STOP_CODES.get(self.stop_code))
        self.mode = P.IDLE
        self.sim.controller = self._hold._ctrl if self._hold else self.sim.controller
        self._hold = None
        self._ack_replies = {request: self._reply(request, P.ACK, P.OK)}

    def _on_bye(self) -> None:
        peer = self.peer
        if self.mode == P.MOVING:
            self._stop(P.STOP_NUMBERS["client_left"], "the client said goodbye in motion")
        elif self.mode == P.READY:
            self.mode = P.IDLE
        self._event("client_left", peer=f"{peer}")
        self.peer = None
        self.session = 0

    # ------------------------------------------------------------------ cycles
    def _reanchor(self) -> None:
        """Restart the cycle schedule from now (after a reset, a new session, a slip)."""
        self._anchor_ns = time.monotonic_ns()
        self._anchor_tick = self.tick

    def _cycle(self, want_command: bool, substep: int = 0) -> np.ndarray:
        """One control cycle: wait for its tick, send the state, (moving) wait for the command.

        Returns the torque to apply (the command, or the last one on a miss); raises
        :class:`LinkStop` on the miss limit or a stop requested meanwhile.
        """
        if self._t_cmd_done and want_command and self.record:  # the physics since the last command
            self.physics_us.add((time.monotonic_ns() - self._t_cmd_done) / 1e3)
        self.tick += 1
        due = self._anchor_ns + (self.tick - self._anchor_tick) * self.cycle_ns
        self._drain(due, want_command=False)
        now = time.monotonic_ns()
        late = now - due
        if late > 50 * self.cycle_ns:  # the process was stopped: no catching up 50 cycles at once
            self.slips += 1
            self._reanchor()
        if self.mode != P.MOVING and want_command:  # stopped while waiting (BYE, a new client)
            raise LinkStop(self.stop_code, "stopped")
        rec = self._fill_state(substep)
        rec["late_ns"] = min(max(late, 0), 2**32 - 1)
        self._sent_ns = time.monotonic_ns()
        self._send(rec)
        if not want_command:
            return self._last_tau
        if self.record:
            self.late_us.add(late / 1e3)
            self.substeps.add(substep)
            if late > 2 * self.cycle_ns and len(self.stalls) < 1000:  # where the long ones happen
                self.stalls.append({"late_us": round(late / 1e3), "episode": self.episode,
                                    "step": self.steps_done, "substep": substep, "t": round(time.time() - self.started, 3)})
        self._awaiting = self.tick
        self._cmd = None
        deadline = self._sent_ns + self.deadline_ns
        self._drain(deadline, want_command=True)
        self._awaiting = None
        if self.mode != P.MOVING:
            raise LinkStop(self.stop_code, "stopped")
        cmd = self._cmd
        if cmd is not None:
            self.missed_consecutive = 0
            self.answered_total += 1
            self.session_answered += 1
            self._last_tau = cmd
            if self.record:
                self.rtt_us.add(self._last_rtt_ns / 1e3)
                self.miss_flags.add(0.0)
        else:
            self.missed_consecutive += 1
            self.missed_total += 1
            self.session_missed += 1
            self._last_rtt_ns = 0
            if self.record:
                self.rtt_us.add(math.nan)
                self.miss_flags.add(1.0)
            if self.missed_consecutive >= self.miss_limit:
                since = (time.monotonic_ns() - self._last_cmd_ns) / 1e6 if self._last_cmd_ns else math.nan
                self._stop(P.STOP_NUMBERS["link_lost"],
                           f"{self.missed_consecutive} cycles in a row without a command",
                           since_last_command_ms=round(since, 3))
                raise LinkStop(self.stop_code, "link lost")
        self._t_cmd_done = time.monotonic_ns()
        return self._last_tau

    def _stop(self, code: int, why: str, **detail: Any) -> None:
        """Enter ``stopped``: the robot's own controller holds the pose where the arm is."""
        was = self.mode
        self.mode = P.STOPPED
        self.stop_code = code
        self.stop_events += 1
        ctrl = getattr(self.sim.controller, "_ctrl", self.sim.controller)
        self._hold = _HoldAtStop(ctrl)
        self.sim.controller = self._hold
        self._event("robot_stopped", reason=P.STOP_CODES.get(code), why=why, was=P.MODE_NAMES[was], **detail)

    def _episode_step(self) -> None:
        """One policy period (n substeps) of the running episode, through the env's own code."""
        sim = self.sim
        try:
            reward, done, info = sim.step_physics(np.zeros(6))
        except LinkStop as stop:
            gc.enable()
            self.steps_done += 1
            self._set_result(float(sim.stop_penalty), True, False, False, stop.code, None)
            return
        self.steps_done += 1
        reason = info.get("stop_reason")
        code = 0 if reason is None else P.STOP_NUMBERS.get(reason, 255)
        self._set_result(float(reward), bool(done), bool(info["success"]), bool(info["geometric_success"]),
                         code, info)
        if done:
            gc.enable()
        if reason is not None:
            self._stop(code, f"the env stopped the episode: {reason}", step=self.steps_done)
        elif done:
            self.mode = P.IDLE
            log.info("episode %d finished after %d steps: %s", self.episode, self.steps_done,
                     "success" if info["success"] else "time limit")

    def _idle_cycle(self) -> None:
        if self.peer is None:
            self._drain(time.monotonic_ns() + 10_000_000, want_command=False)
            self._reanchor()
            return
        self._cycle(False)
        if self.mode == P.READY and self._start_motion:
            self.mode = P.MOVING
            self._start_motion = False
            self.missed_consecutive = 0
            self._last_cmd_ns = time.monotonic_ns()
            self._t_cmd_done = 0
            ctrl = getattr(self.sim.controller, "_ctrl", self.sim.controller)
            self.sim.controller = _RemoteTorque(self, ctrl)
            gc.disable()  # no collection pauses in motion (one runs at each reset)
            log.info("episode %d: motion started", self.episode)
        elif self.mode == P.STOPPED:
            self.sim._run_period(None, n=1, monitor=False)  # the hold, through the env's substep
            self._last_tau = np.array(self._hold._ctrl.tau, dtype=float)

    def serve(self, duration_s: float | None = None) -> None:
        """Run until :meth:`shutdown`, SIGINT/SIGTERM, or ``duration_s``."""
        end = None if duration_s is None else time.monotonic() + duration_s
        try:
            while not self._shutdown and (end is None or time.monotonic() < end):
                if self.mode == P.MOVING:
                    self._episode_step()
                else:
                    self._idle_cycle()
        except Exception as err:  # noqa: BLE001 - the robot stops on any fault of its own
            if self.mode in (P.MOVING, P.READY):
                self._stop(P.STOP_NUMBERS["server_error"], f"{type(err).__name__}: {err}")
            raise
        finally:
            if self.mode == P.MOVING:
                self._stop(P.STOP_NUMBERS["server_error"], "the server is shutting down")

    def shutdown(self, *_: Any) -> None:
        """Ask :meth:`serve` to return (signal-safe)."""
        self._shutdown = True

    def close(self) -> None:
        self.sock.close()
        self.gym.close()

    # ------------------------------------------------------------------ figures
    def stats(self) -> dict[str, Any]:
        """Timing figures of the moving cycles, the counters and the events."""
        rtt = self.rtt_us.values()
        miss = self.miss_flags.values()
        n = len(miss)
        minutes = n * self.cycle_ns / 6e10
        return {
            "task": self.task, "config": json.loads(config_text(self.task, self.sim_kwargs)),
            "cycle_us": self.cycle_ns / 1e3, "deadline_us": self.deadline_ns / 1e3, "miss_limit": self.miss_limit,
            "tuning": self.tuning, "machine": machine_load(),
            "moving_cycles": n, "moving_seconds": n * self.cycle_ns / 1e9,
            "answered_in_time": int(n - miss.sum()) if n else 0,
            "answered_share": float(1 - miss.mean()) if n else math.nan,
            "missed": int(miss.sum()) if n else 0,
            "misses_per_minute": float(miss.sum() / minutes) if n else math.nan,
            "longest_miss_run": _longest_run(miss),
            "misses_by_substep": _by_substep(miss, self.substeps.values()[:n], self.sim.n_substeps),
            "rtt": summary(rtt), "rtt_over_300us_share": share_over(rtt, 300.0),
            "tick_lateness": summary(self.late_us.values()),
            "server_physics": summary(self.physics_us.values()),
            "schedule_slips": self.slips, "stalls_over_2ms": self.stalls, "rejected": dict(self.rejects.counts),
            "rejected_last": dict(self.rejects.last), "stop_events": self.stop_events,
            "episodes": self.episode, "events": self.events,
        }


def _by_substep(miss: np.ndarray, substeps: np.ndarray, n: int) -> list[int]:
    """Missed cycles at each substep of the policy period (0 = the period's first cycle)."""
    k = len(substeps)
    return np.bincount(substeps[:k].astype(int)[miss[:k] > 0], minlength=n).tolist() if k else []


def _longest_run(flags: np.ndarray) -> int:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def serve_main(task: str, port: int, host: str = "127.0.0.1", env_kwargs: dict | None = None,
               deadline_us: float = 500.0, miss_limit: int = 20, rt_priority: int | None = DEFAULT_RT_PRIORITY,
               stats_out: str | None = None, event_log: str | None = None,
               duration_s: float | None = None) -> int:
    """``embodied robot-server``: serve until SIGINT/SIGTERM (or ``duration_s``); write the stats."""
    if rt_priority is not None and not 0 <= int(rt_priority) <= 99:
        raise UsageError(f"--rt-priority must be in 0..99 (0: normal priority), got {rt_priority}")
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("robot-server %(levelname)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False
    server = RobotServer(task, host=host, port=port, env_kwargs=env_kwargs, deadline_s=deadline_us / 1e6,
                         miss_limit=miss_limit, event_log=event_log)
    server.tuning = tune_process(rt_priority)
    if "refused" in server.tuning:
        log.warning("running at normal priority (%s): expect missed cycles on a loaded machine",
                    server.tuning["refused"])
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, server.shutdown)
    gc.collect()
    gc.freeze()
    print(f"robot-server: {server.task} listening on {server.host}:{server.port} (pid {os.getpid()})", flush=True)
    try:
        server.serve(duration_s)
    finally:
        stats = server.stats()
        if stats_out:
            Path(stats_out).parent.mkdir(parents=True, exist_ok=True)
            Path(stats_out).write_text(json.dumps(stats, indent=2, default=float))
        server.close()
        rtt = stats["rtt"]
        print(f"robot-server: {stats['moving_cycles']} moving cycles, {stats['missed']} missed, "
              f"rtt p99 {rtt.get('p99', math.nan):.0f} us, {sum(stats['rejected'].values())} packets rejected",
              flush=True)
    return 0
