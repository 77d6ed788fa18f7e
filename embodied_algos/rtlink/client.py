"""The control PC's side of the robot link: the 1 kHz impedance loop and the 20 Hz policy above it.

:class:`LinkClient` speaks the wire format (:mod:`~embodied_algos.rtlink.protocol`): the
handshake, episode starts, stop acknowledgements, and the state / command stream, rejecting and
counting every packet it cannot use.

:class:`LinkGymEnv` is the insertion Gymnasium env with the link in place of the in-process
physics, so that any policy, and the project's own evaluation loop
(:func:`~embodied_algos.residual_sac.evaluation.evaluate_insertion`), runs through it unchanged:

* a *mirror* of the robot (the env itself, built with the same task and kwargs, never stepped):
  its MuJoCo model is the robot model (kinematics, Jacobian, mass matrix, gravity / Coriolis, as
  libfranka's model library gives them), its planner and observation code build the
  observation from the received state;
* a control process (:class:`ControlProcess`, forked from the policy's process once the mirror is
  built, so that the two share no interpreter lock) which owns the socket and answers every
  state within the cycle: it copies the measured joint positions and velocities into its copy of
  the mirror, runs the project's :class:`~embodied_envs.insertion.controller.TaskSpaceImpedance`
  on it with the setpoint interpolated linearly over the policy period (``s = (k + 1) / n`` at
  substep ``k``, as in-process) and sends the torque;
* the policy (the caller of :meth:`LinkGymEnv.step`, 20 Hz) hands a new goal over at each period
  boundary. The boundary state itself is answered at once with the previous goal held
  (``s = 1``) -- the policy never sits in the 1 ms path -- and the new period starts with the
  next cycle; a policy slower than that makes the arm hold its goal a little longer, never a
  missed cycle.

The simulator's truth (reward, success, the task pose, where the tip is) comes in each state's
result block, as a real cell's success check would report it.
"""

from __future__ import annotations

import gc
import logging
import math
import random
import select
import socket
import time
from typing import Any

import mujoco
import numpy as np

from embodied_algos.rtlink import protocol as P
from embodied_algos.rtlink.protocol import LinkError
from embodied_algos.rtlink.timing import (
    DEFAULT_RT_PRIORITY,
    Series,
    normal_priority,
    summary,
    tune_process,
)

log = logging.getLogger("embodied.deploy")


class LinkClient:
    """One UDP session with a robot server (see the module docstring).

    Args:
        host, port: the server.
        connect_timeout_s: how long the handshake and each request may take.
        state_timeout_s: a stream that stays silent this long means the server is gone.
    """

    def __init__(self, host: str, port: int, connect_timeout_s: float = 2.0, state_timeout_s: float = 0.25) -> None:
        self.host, self.port = host, int(port)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.connect((host, self.port))  # the kernel drops datagrams from any other address
        self.sock.setblocking(False)
        self.connect_timeout_s = float(connect_timeout_s)
        self.state_timeout_s = float(state_timeout_s)
        self.session = 0
        self.seq = 0
        self.request = 0
        self.window = P.SeqWindow()
        self.rejects = P.RejectCounts()
        self.welcome: np.ndarray | None = None
        self.state: np.ndarray | None = None  # the newest state received
        self.state_ns = 0
        self._replies: list[np.ndarray] = []
        # what the controller loop measures
        self.compute_us = Series()
        self.interarrival_us = Series()
        self.server_rtt_us = Series()
        self.server_late_us = Series()
        self.states_received = 0
        self.states_used = 0
        self.commands_sent = 0
        self.lost_states = 0
        self.late_goals = 0
        self.tuning: dict[str, Any] = {}
        self.stops: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ packets
    def _send(self, rec: np.ndarray) -> None:
        self.seq += 1
        self.last_datagram = P.encode(rec, self.session, self.seq, time.monotonic_ns())
        try:
            self.sock.send(self.last_datagram)
        except OSError:  # the server's port is closed (ICMP): the stream will tell
            pass

    def _receive(self, data: bytes) -> np.ndarray | None:
        """A validated packet or None (rejected and counted)."""
        try:
            rec = P.decode(data)
            ptype = int(rec["type"])
            if ptype == P.WELCOME:
                if int(rec["status"]) == P.OK:
                    return rec  # it names the new session
                raise P.Reject("foreign", "a WELCOME for another session")
            if int(rec["session"]) != self.session or self.session == 0:
                raise P.Reject("foreign", f"{P.TYPE_NAMES[ptype]} of session {int(rec['session'])}")
            self.window.check(int(rec["seq"]))
            if ptype in (P.HELLO, P.START, P.COMMAND, P.ACK, P.BYE):
                raise P.Reject("malformed", f"{P.TYPE_NAMES[ptype]} is a client's packet")
            return rec
        except P.Reject as rej:
            self.rejects.add(rej)
            return None

    def _pump(self, timeout_s: float) -> bool:
        """Receive what is queued (waiting up to ``timeout_s`` for the first packet); keep the
        newest state, queue replies. Returns whether a new state came."""
        sock = self.sock
        fresh = False
        newest_cycle = -1 if self.state is None else int(self.state["cycle"])
        superseded = 0
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                data = sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                if fresh:
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                select.select([sock], [], [], remaining)
                continue
            except ConnectionRefusedError:  # ICMP: nothing listens at the server's port
                continue
            now = time.monotonic_ns()
            rec = self._receive(data)
            if rec is None:
                continue
            if int(rec["type"]) == P.STATE:
                cycle = int(rec["cycle"])
                if cycle <= newest_cycle:
                    self.rejects.add(P.Reject("stale", f"state of cycle {cycle} after {newest_cycle}"))
                    continue
                prev = self.state
                if prev is not None and int(rec["mode"]) == P.MOVING and int(prev["mode"]) == P.MOVING:
                    # in motion every state counts: one not used in time, one that never came
                    superseded += fresh
                    self.lost_states += max(cycle - newest_cycle - 1, 0)
                newest_cycle = cycle
                self.state = rec  # a read-only view of its datagram
                self.state_ns = now
                self.states_received += 1
                fresh = True
            else:
                self._replies.append(rec)
        for _ in range(superseded):
            self.rejects.add(P.Reject("stale", "a state superseded by a newer one before it could be used"))
        return fresh

    def _request(self, rec: np.ndarray, reply_type: int, match, what: str) -> np.ndarray:
        """Send ``rec`` until a reply of ``reply_type`` that ``match``es comes back (every 50 ms)."""
        end = time.monotonic() + self.connect_timeout_s
        while time.monotonic() < end:
            self._send(rec)
            until = time.monotonic() + 0.05
            while time.monotonic() < until:
                self._pump(max(0.0, until - time.monotonic()))
                for i, rep in enumerate(self._replies):
                    if int(rep["type"]) == reply_type and match(rep):
                        del self._replies[i]
                        return rep
        raise LinkError(f"no answer to {what} from the robot server at {self.host}:{self.port} "
                        f"within {self.connect_timeout_s:g} s")

    # ------------------------------------------------------------------ requests
    def hello(self, digest: int = 0) -> np.ndarray:
        """The handshake; returns the server's WELCOME (task, timing, config digest, mode)."""
        rec = P.new(P.HELLO)
        rec["nonce"] = random.randrange(1, 2**32)
        rec["digest"] = digest
        self.session = 0
        busy = False
        end = time.monotonic() + self.connect_timeout_s
        while time.monotonic() < end:
            self._send(rec)
            until = time.monotonic() + 0.05
            while time.monotonic() < until:
                try:
                    data = self.sock.recv(2048)
                except (BlockingIOError, InterruptedError):
                    select.select([self.sock], [], [], max(0.0, until - time.monotonic()))
                    continue
                except ConnectionRefusedError:
                    time.sleep(0.01)
                    continue
                try:
                    w = P.decode(data)
                except P.Reject as rej:
                    self.rejects.add(rej)
                    continue
                if int(w["type"]) != P.WELCOME:
                    continue
                if int(w["status"]) == P.BUSY:  # maybe a client that just died: its session lapses in 1 s
                    busy = True
                    continue
                self.session = int(w["session"])
                self.window.reset()
                self.window.check(int(w["seq"]))
                self.welcome = w.copy()
                return self.welcome
        if busy:
            raise LinkError(f"the robot server at {self.host}:{self.port} serves another client")
        raise LinkError(f"no robot server answered at {self.host}:{self.port} within {self.connect_timeout_s:g} s")

    def start(self, seed: int | None) -> np.ndarray:
        """Reset the robot's episode (``seed`` as ``env.reset(seed=...)``); returns the EPISODE."""
        self.request += 1
        rec = P.new(P.START)
        rec["request"] = self.request
        rec["seed"], rec["has_seed"] = (0, 0) if seed is None else (int(seed), 1)
        req = self.request
        ep = self._request(rec, P.EPISODE, lambda r: int(r["request"]) == req, "START")
        if int(ep["status"]) != P.OK:
            raise LinkError(f"the robot refused the episode: {P.STATUS_NAMES[int(ep['status'])]}")
        return ep

    def acknowledge(self) -> np.ndarray:
        """Acknowledge a safety stop (the robot returns to idle)."""
        self.request += 1
        rec = P.new(P.ACK)
        rec["request"] = self.request
        req = self.request
        return self._request(rec, P.REPLY, lambda r: int(r["request"]) == req, "ACK")

    def bye(self) -> None:
        """End the session (a robot in motion stops)."""
        rec = P.new(P.BYE)
        for _ in range(3):
            self._send(rec)

    def command(self, cycle: int, tau: np.ndarray, flags: int = 0) -> None:
        rec = self._cmd_rec if hasattr(self, "_cmd_rec") else P.new(P.COMMAND)
        self._cmd_rec = rec
        rec["cycle"] = cycle
        rec["flags"] = flags
        rec["tau"] = tau
        self._send(rec)
        self.commands_sent += 1

    def wait_state(self, timeout_s: float | None = None) -> np.ndarray:
        """The next state newer than the last one returned (the newest if several are queued)."""
        timeout_s = self.state_timeout_s if timeout_s is None else timeout_s
        end = time.monotonic() + timeout_s
        while True:
            last = getattr(self, "_returned_cycle", -1)
            if self.state is not None and int(self.state["cycle"]) > last:
                self._returned_cycle = int(self.state["cycle"])
                self.states_used += 1
                return self.state
            remaining = end - time.monotonic()
            if remaining <= 0:
                raise LinkError(f"no state from the robot server at {self.host}:{self.port} for "
                                f"{timeout_s * 1e3:.0f} ms: it is gone or the link is down")
            self._pump(remaining)

    def close(self) -> None:
        self.sock.close()

    def figures(self) -> dict[str, Any]:
        """What the control PC measured, and the server's counters from its newest state."""
        st = self.state
        server = {}
        if st is not None:
            server = {"missed_total": int(st["missed_total"]), "answered_total": int(st["answered_total"]),
                      "rejected": dict(zip(P.REJECT_CATEGORIES, (int(x) for x in st["rejected"])))}
        rtt = self.server_rtt_us.values()
        return {
            "rtt_as_measured_by_server": summary(rtt),
            "client_compute": summary(self.compute_us.values()),
            "state_interarrival": summary(self.interarrival_us.values()),
            "server_tick_lateness": summary(self.server_late_us.values()),
            "states_received": self.states_received, "states_used": self.states_used,
            "states_lost": self.lost_states, "commands_sent": self.commands_sent,
            "late_goals": self.late_goals, "control_process": self.tuning,
            "rejected_by_client": dict(self.rejects.counts), "server": server, "stops": self.stops,
        }


def _raise_priority(priority: int | None) -> tuple | None:
    """SCHED_FIFO ``priority`` for the calling thread where permitted; returns what to restore."""
    import os

    if not priority:
        return None
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        return None
    return old


def _restore_priority(old: tuple | None) -> None:
    import os

    if old is not None:
        try:
            os.sched_setscheduler(0, old[0], old[1])
        except OSError:
            pass


def mirror_for_control(m: mujoco.MjModel, d: mujoco.MjData, arm_qpos: np.ndarray, arm_dof: np.ndarray,
                       q: np.ndarray, dq: np.ndarray) -> None:
    """The measured arm joint state into ``d``, with just what the impedance controller reads:
    kinematics (TCP pose, Jacobian), the factored mass matrix and gravity / Coriolis -- a third of
    ``mj_step1``'s time (no collision detection); a test checks the torque equals ``mj_step1``'s."""
    d.qpos[arm_qpos] = q
    d.qvel[arm_dof] = dq
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_crb(m, d)
    mujoco.mj_factorM(m, d)
    mujoco.mj_comVel(m, d)
    mujoco.mj_rne(m, d, 0, d.qfrc_bias)


def _gym_base():
    from embodied_envs.insertion.gym_env import InsertionGymEnv

    return InsertionGymEnv


class LinkGymEnv(_gym_base()):
    """The insertion env through the robot link (see the module docstring).

    Args:
        host, port: the robot server.
        task: the server's task.
        auto_acknowledge: at reset, acknowledge a safety stop the robot is in (after logging it),
            as ``franka::Robot::automaticErrorRecovery`` does; otherwise reset raises.
        rt_priority: SCHED_FIFO priority of the control process where permitted (0 / None: normal);
            the calling (policy) thread gets 20 less while the env is open, so that a loaded
            machine's scheduler does not hold the policy back by a whole period (resets run at
            normal priority).
        figures_out: a dict that :meth:`close` fills with the control process's figures.
        **kwargs: the run's env kwargs (the simulator's and the observation's).
    """

    def __init__(self, host: str, port: int, task: str, auto_acknowledge: bool = True,
                 rt_priority: int | None = DEFAULT_RT_PRIORITY, figures_out: dict | None = None,
                 **kwargs: Any) -> None:
        if kwargs.pop("obs_mode", "state") != "state":
            raise ValueError("the link carries no camera images: obs_mode must be 'state'")
        super().__init__(task=task, obs_mode="state", **kwargs)
        self.auto_acknowledge = auto_acknowledge
        self.figures_out = figures_out
        sim = self.sim
        self._arm_qpos, self._arm_dof = sim._arm_qpos, sim._arm_dof
        # the mirror is never stepped: its sensor and its task truth are what the link reports
        sim.wrist_ft = self._link_ft
        sim.insertion_state = self._link_insertion_state
        self._ft_now = np.zeros(6)
        self._pose_exact = np.zeros(6)
        self._result: np.ndarray | None = None
        self._steps = 0
        self._running = False
        self._active = False
        self.control = ControlProcess(self, host, port, rt_priority)
        self._policy_sched = _raise_priority(None if not rt_priority else max(1, int(rt_priority) - 20))
        try:
            self.welcome = self.control.hello()
        except LinkError:
            self.close()
            raise
        from embodied_algos.rtlink.config import config_digest, split_env_kwargs

        if P.TASK_NAMES.get(int(self.welcome["task"])) != task or int(self.welcome["digest"]) != config_digest(
                task, split_env_kwargs(kwargs)[0]):
            self.close()
            raise LinkError(f"the robot server at {host}:{port} simulates another task or configuration "
                            f"than this env ({task}, {kwargs})")

    # ------------------------------------------------------------------ the mirror
    def _link_ft(self) -> np.ndarray:
        return self._ft_now.copy()

    def _link_insertion_state(self):
        from embodied_envs.insertion.env import InsertionState

        r = self._result
        if r is None:
            return InsertionState(math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, False, False)
        t = r["truth"]
        return InsertionState(*(float(x) for x in t), bool(r["inside"]), bool(r["geometric_success"]))

    def _pose(self) -> np.ndarray:
        if self.state_pose == "exact":
            return np.clip(np.asarray(self._pose_exact, np.float32), -4.0, 4.0)
        return super()._pose()  # the estimate: the mirror's TCP and the episode's estimates

    def _mirror(self, d: mujoco.MjData, st: np.ndarray) -> None:
        """The measured joint state into ``d``, with everything forward dynamics computes from it."""
        sim = self.sim
        d.qpos[sim._arm_qpos] = st["q"]
        d.qvel[sim._arm_dof] = st["dq"]
        mujoco.mj_step1(sim._m, d)

    def _mirror_for_control(self, d: mujoco.MjData, st: np.ndarray) -> None:
        mirror_for_control(self.sim._m, d, self._arm_qpos, self._arm_dof, st["q"], st["dq"])

    def _check_episode(self, ep: np.ndarray) -> None:
        sim = self.sim
        for name in ("receptacle_pos_estimate", "receptacle_yaw_estimate", "grasp_offset_estimate"):
            told = np.asarray(ep[name], dtype=float)
            if not np.allclose(np.asarray(getattr(sim, name), dtype=float), told, atol=1e-12, rtol=0):
                raise LinkError(f"the robot's episode differs from the mirror's ({name}): the server "
                                f"simulates another configuration")
        if not np.allclose(sim._d.qpos[sim._arm_qpos], ep["q"], atol=1e-9):
            raise LinkError("the robot's start posture differs from the mirror's")

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        with normal_priority():  # tens of ms of CPU, the arm braked
            return self._reset(seed, options)

    def _reset(self, seed: int | None, options: dict | None):
        self._end_episode()
        # between episodes (the arm braked) is when the garbage collector may run
        gc.collect()
        st = self.control.state()
        if int(st["mode"]) == P.STOPPED:
            reason = P.STOP_CODES.get(int(st["stop_code"]))
            if not self.auto_acknowledge:
                raise LinkError(f"the robot is stopped ({reason}): acknowledge the stop first")
            log.warning("the robot is stopped (%s): acknowledging the stop", reason)
            self.control.acknowledge()
        ep = self.control.start(seed)  # the robot and the control process reset the episode
        self._ft_now = np.array(ep["obs_ft"], dtype=float)
        self._pose_exact = np.array(ep["obs_pose"], dtype=float)
        self._result = None
        obs, info = super().reset(seed=seed, options=options)  # the mirror draws the same episode
        self._check_episode(ep)
        self._steps = 0
        self._active = True
        return obs, info

    def step(self, action):
        if not self._active:
            raise RuntimeError("step() after the episode ended: call reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a}")
        a = np.clip(a, -1.0, 1.0)
        t = self._steps
        pos_goal, quat_goal = self.sim.period_goal(a)
        self.control.goal(t, pos_goal, quat_goal, start=not self._running)
        self._running = True
        period = self.sim.n_substeps * self.sim.physics_dt
        try:
            st = self.control.boundary(period + 2.0)
        except LinkError:
            self._active = self._running = False
            raise
        # a policy slower than a period falls behind the robot: its step count follows the robot's
        self._steps = max(t + 1, int(st["result_step"]))
        return self._finish_step(st)

    def _finish_step(self, st: np.ndarray):
        self._mirror(self.sim._d, st)
        self._result = st
        self._ft_now = np.array(st["obs_ft"], dtype=float)
        self._pose_exact = np.array(st["obs_pose"], dtype=float)
        stop = P.STOP_CODES.get(int(st["result_stop"]), "other")
        if int(st["result_step"]) < self._steps and int(st["mode"]) == P.STOPPED:
            stop = P.STOP_CODES.get(int(st["stop_code"]), "other")  # stopped before the step finished
        success = bool(st["success"])
        done = bool(st["done"]) or int(st["mode"]) != P.MOVING
        info: dict[str, Any] = {
            "success": success, "is_success": success, "geometric_success": bool(st["geometric_success"]),
            "sim_diverged": stop == "diverged", "reflex": stop == "reflex", "stop_reason": stop,
            "peak_force": float(st["peak_force"]), "peak_ext_force_norm": float(st["peak_ext_force_norm"]),
            "link_missed_total": int(st["missed_total"]),
        }
        if stop is not None:
            log.warning("robot stopped at policy step %d: %s", self._steps, stop)
        if stop == "diverged":
            obs = {k: np.copy(v) if isinstance(v, np.ndarray) else v for k, v in self._last_obs.items()}
        else:
            self._push()
            self._plan = self.planner.act()
            obs = self._obs()
        terminated = success or stop is not None
        truncated = bool(done and not terminated)
        if terminated or truncated:
            self._end_episode()
        self._last_obs = obs
        info["plan_phase"] = self.planner.phase
        return obs, float(st["reward"]), terminated, truncated, info

    def _end_episode(self) -> None:
        running, self._running, self._active = self._running, False, False
        if running:
            self.control.end_episode()

    def close(self) -> None:
        try:
            self._end_episode()
            if self.figures_out is not None:
                self.figures_out.update(self.control.figures())
        except LinkError as err:  # the control process is gone: its figures with it
            log.warning("no figures from the control process: %s", err)
        finally:
            self.control.close()
            _restore_priority(self._policy_sched)
            super().close()


class ControlProcess:
    """The control process: it owns the link's socket and runs the 1 kHz impedance loop.

    Forked from the policy process once the mirror is built, it holds its own copy of the mirror
    (reset with each episode's seed, like the robot) and answers every state at once, whatever
    the policy process is doing: the two share no interpreter lock. The policy process talks to it
    over a pipe: requests (handshake, episode start, stop acknowledgement) and, in an episode, a
    goal per policy step one way and the state at each period boundary the other way.
    """

    def __init__(self, env: LinkGymEnv, host: str, port: int, rt_priority: int | None) -> None:
        import multiprocessing as mp

        self.host, self.port = host, int(port)
        ctx = mp.get_context("fork")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_control_main, args=(env, child, host, int(port), rt_priority),
                                name="rtlink-control", daemon=True)
        self.proc.start()
        child.close()
        self.timeout_s = 10.0

    def _send(self, msg: tuple) -> None:
        try:
            self.conn.send(msg)
        except (OSError, EOFError) as err:
            raise LinkError(f"the control process ended ({err or 'pipe closed'})") from None

    def _call(self, *msg: Any, timeout_s: float | None = None) -> Any:
        self._send(msg)
        return self._answer(timeout_s)

    def _answer(self, timeout_s: float | None = None, boundary: bool = False) -> Any:
        """The next answer (``boundary``: the newest period-boundary state; else a request's
        answer, boundary states left over from an episode skipped)."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        end = time.monotonic() + timeout_s
        value = None
        try:
            while True:
                wait = end - time.monotonic() if value is None else 0.0
                if not self.conn.poll(max(wait, 0.0)):
                    if value is not None:
                        return value  # the newest boundary
                    raise LinkError(f"the control process did not answer within {timeout_s:g} s")
                kind, payload = self.conn.recv()
                if kind == "error":
                    raise LinkError(payload)
                if kind == "boundary":
                    if boundary:
                        value = payload  # a newer one may follow: the policy fell behind
                    continue
                if boundary:
                    continue
                return payload
        except (EOFError, OSError) as err:
            raise LinkError(f"the control process ended ({err or 'pipe closed'})") from None

    @staticmethod
    def _packet(data: bytes) -> np.ndarray:
        return P.decode(data)

    def hello(self) -> np.ndarray:
        return self._packet(self._call("hello"))

    def state(self) -> np.ndarray:
        return self._packet(self._call("state"))

    def start(self, seed: int | None) -> np.ndarray:
        return self._packet(self._call("start", seed))

    def acknowledge(self) -> np.ndarray:
        return self._packet(self._call("ack"))

    def goal(self, step: int, pos: np.ndarray, quat: np.ndarray, start: bool = False) -> None:
        self._send(("run" if start else "goal", step, pos.tolist(), quat.tolist()))

    def boundary(self, timeout_s: float) -> np.ndarray:
        """The state at the end of the current period (or where the robot stopped)."""
        return self._packet(self._answer(timeout_s, boundary=True))

    def end_episode(self) -> None:
        self._call("end")

    def figures(self) -> dict[str, Any]:
        return self._call("figures")

    def close(self) -> None:
        try:
            self.conn.send(("bye",))
            self.proc.join(2.0)
        except (OSError, EOFError):
            pass
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        self.conn.close()


def _control_main(env: LinkGymEnv, conn: Any, host: str, port: int, rt_priority: int | None) -> None:
    """The control process's main loop (``env`` is its forked copy of the policy process's env)."""
    link = None
    try:
        link = LinkClient(host, port)
        link.tuning = tune_process(rt_priority)
        gc.collect()
        gc.freeze()
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return  # the policy process is gone
            kind = msg[0]
            try:
                if kind == "run":
                    try:
                        _episode(env, link, conn, (msg[1], np.array(msg[2]), np.array(msg[3])))
                    except EOFError:
                        return
                    continue
                if kind == "hello":
                    answer = link.hello().tobytes()
                elif kind == "state":
                    answer = link.wait_state(1.0).tobytes()
                elif kind == "start":
                    ep = link.start(msg[1])
                    with normal_priority():  # this process's mirror draws the episode too
                        _gym_base().reset(env, seed=msg[1])
                        gc.collect()
                    answer = ep.tobytes()
                elif kind == "ack":
                    answer = link.acknowledge().tobytes()
                elif kind == "end":
                    answer = None
                elif kind == "figures":
                    answer = link.figures()
                elif kind == "bye":
                    return
                else:
                    raise LinkError(f"unknown request {kind!r}")
            except LinkError as err:
                conn.send(("error", str(err)))
                continue
            conn.send(("ok", answer))
    finally:
        if link is not None:
            link.bye()
            link.close()


def _episode(env: LinkGymEnv, link: LinkClient, conn: Any, goal: tuple) -> None:
    """The 1 kHz loop of one episode: answer every state, publish each period's boundary state.

    Ends when the robot is no longer moving (the episode ended or it stopped) and the policy
    process asked to end (``end``), or when the policy process is gone.
    """
    sim = env.sim
    n = sim.n_substeps
    d, ctrl = sim._d, sim.controller
    period = n * sim.physics_dt
    period_step = -1  # the robot's policy step whose period the setpoint runs
    applied = -1  # the last goal begun
    published = 0  # the last step whose boundary went to the policy process
    last_arrival = 0
    finished = False
    while True:
        while conn.poll():
            msg = conn.recv()
            if msg[0] == "goal":
                goal = (msg[1], np.array(msg[2]), np.array(msg[3]))
            elif msg[0] == "end":
                conn.send(("ok", None))
                return
            elif msg[0] == "figures":
                conn.send(("ok", link.figures()))
            elif msg[0] == "bye":
                raise EOFError  # leave: the session ends (a robot in motion stops)
        if finished:  # wait for the policy process's "end"
            conn.poll(1.0)
            continue
        try:
            st = link.wait_state()
        except LinkError as err:
            conn.send(("error", str(err)))
            finished = True
            continue
        arrival = link.state_ns
        mode = int(st["mode"])
        steps_done = int(st["steps_done"])
        if mode == P.MOVING:
            env._mirror_for_control(d, st)
            if goal is not None and applied < goal[0] <= steps_done:
                if goal[0] < steps_done:  # the policy answered after its period had begun
                    link.late_goals += 1
                ctrl.begin_period(goal[1], goal[2], period)
                period_step, applied = steps_done, goal[0]
            s = (int(st["substep"]) + 1) / n if period_step == steps_done else 1.0
            ctrl.apply(s)
            link.command(int(st["cycle"]), ctrl.tau)
            link.compute_us.add((time.monotonic_ns() - arrival) / 1e3)
            if last_arrival:
                link.interarrival_us.add((arrival - last_arrival) / 1e3)
            rtt = int(st["rtt_ns"])
            link.server_rtt_us.add(rtt / 1e3 if rtt else math.nan)
            link.server_late_us.add(int(st["late_ns"]) / 1e3)
            last_arrival = arrival
            if steps_done > published:
                published = steps_done
                conn.send(("boundary", st.tobytes()))
        elif mode == P.READY:
            link.command(int(st["cycle"]), np.zeros(7), P.START_MOTION)
            last_arrival = 0
        else:  # idle (the episode ended) or stopped: nothing more to command
            stop = int(st["stop_code"]) if mode == P.STOPPED else 0
            if stop:
                link.stops.append({"reason": P.STOP_CODES.get(stop, "other"), "cycle": int(st["cycle"]),
                                   "episode": int(st["episode"]), "step": steps_done})
            conn.send(("boundary", st.tobytes()))
            finished = True
