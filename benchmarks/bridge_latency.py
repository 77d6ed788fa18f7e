"""Timing of the robot link on loopback: RTT, cycle-deadline misses and 1 kHz jitter over >= 60 s
of running insertion episodes (the planner through ``embodied_algos.rtlink``).

    python benchmarks/bridge_latency.py [--seconds 60] [--task RJ45] [--rt-priority 80] [--pin 0,1]
                                        [--out benchmarks/results/bridge_latency.json]

A robot server (its own process) and the control PC's side (the mirror, its control process and
the planner above it) run episodes back to back until the robot has been moving for
``--seconds``. Figures (docs/deployment.md, "Timing"):

* RTT: from the server sending a state to it receiving the command that answers it (the robot's
  view: network both ways and the control PC's computation), per answered cycle;
* deadline misses: cycles whose command did not arrive within the server's deadline (500 us
  after the state), per minute, and the share of cycles answered in time;
* 1 kHz jitter: how late each state left the server against its 1 ms schedule, and the spacing
  of the states as the control PC received them;
* the machine's load average before and after, the kernel and the scheduling the processes got.

Targets: RTT p99 <= 300 us, >= 99.9 % of cycles answered in time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

from benchmarks.results_io import write_json  # noqa: E402
from embodied_algos.rtlink.launch import ServerProcess  # noqa: E402
from embodied_algos.rtlink.timing import cpu_shares, machine_load  # noqa: E402

TARGET_RTT_P99_US = 300.0
TARGET_ANSWERED = 0.999


def run(seconds: float, task: str, rt_priority: int, seed: int, deadline_us: float,
        pin: tuple[int, int] | None = None) -> dict:
    from embodied_algos.rtlink.client import LinkGymEnv

    before = machine_load()
    folder = Path(tempfile.mkdtemp(prefix="bridge_latency_"))
    server = ServerProcess(folder, task, ("--rt-priority", str(rt_priority), "--deadline-us", str(deadline_us)),
                           duration_s=seconds * 3 + 300)
    figures: dict = {}
    episodes = []
    env = LinkGymEnv("127.0.0.1", server.port, task.lower(), rt_priority=rt_priority, figures_out=figures)
    pinned = None
    if pin is not None:  # as `taskset -p` would: each side's main (real-time) thread on a core of its own
        os.sched_setaffinity(server.proc.pid, {pin[0]})
        os.sched_setaffinity(env.control.proc.pid, {pin[1]})
        pinned = {"server_cpu": pin[0], "control_process_cpu": pin[1], "policy_process": "unpinned"}
    t0 = time.monotonic()
    try:
        moving_cycles, k = 0, 0
        while moving_cycles < seconds * 1000:
            obs, _ = env.reset(seed=seed + k)
            done, steps = False, 0
            while not done:
                obs, _, terminated, truncated, info = env.step(obs["plan_action"])
                steps += 1
                done = terminated or truncated
            moving_cycles += steps * env.sim.n_substeps
            episodes.append({"seed": seed + k, "steps": steps, "success": bool(info["is_success"]),
                             "stop_reason": info["stop_reason"]})
            print(f"episode {k}: seed {seed + k}, {steps} steps, success {info['is_success']}, "
                  f"stop {info['stop_reason']}, {moving_cycles / 1000:.1f} s moving", flush=True)
            k += 1
    finally:
        env.close()
        stats = server.stop()
    wall = time.monotonic() - t0
    after = machine_load()
    rtt = stats["rtt"]
    answered = stats["answered_share"]
    interarrival = figures.get("state_interarrival", {})
    result = {
        "what": "robot link on loopback: the planner through embodied_algos.rtlink, episodes back to back",
        "command": "python benchmarks/bridge_latency.py " + " ".join(sys.argv[1:]),
        "task": task, "seconds_moving": stats["moving_seconds"], "wall_seconds": round(wall, 1),
        "machine_before": before, "machine_after": after, "cpu_shares_during": cpu_shares(before, after),
        "scheduling": {"server": stats["tuning"], "control_process": figures.get("control_process"),
                       "pinned": pinned},
        "targets": {"rtt_p99_us": TARGET_RTT_P99_US, "answered_share": TARGET_ANSWERED},
        "figures": {
            "rtt_p50_us": rtt.get("p50"), "rtt_p99_us": rtt.get("p99"), "rtt_p99_9_us": rtt.get("p99_9"),
            "rtt_max_us": rtt.get("max"), "rtt_over_300us_share": stats["rtt_over_300us_share"],
            "cycles": stats["moving_cycles"], "answered_share": answered, "missed": stats["missed"],
            "misses_per_minute": stats["misses_per_minute"], "longest_miss_run": stats["longest_miss_run"],
            "tick_lateness_p50_us": stats["tick_lateness"].get("p50"),
            "tick_lateness_p99_us": stats["tick_lateness"].get("p99"),
            "tick_lateness_max_us": stats["tick_lateness"].get("max"),
            "interarrival_std_us": _std(interarrival),
            "interarrival_p99_us": interarrival.get("p99"), "interarrival_max_us": interarrival.get("max"),
            "client_compute_p50_us": figures.get("client_compute", {}).get("p50"),
            "client_compute_p99_us": figures.get("client_compute", {}).get("p99"),
            "server_physics_p50_us": stats["server_physics"].get("p50"),
            "server_physics_p99_us": stats["server_physics"].get("p99"),
            "safety_stops": stats["stop_events"],
            "late_goals": figures.get("late_goals"),
        },
        "meets": {"rtt_p99": bool(rtt.get("p99", np.inf) <= TARGET_RTT_P99_US),
                  "answered_share": bool(answered >= TARGET_ANSWERED)},
        "distributions": {"rtt": rtt, "tick_lateness": stats["tick_lateness"],
                          "server_physics": stats["server_physics"],
                          "client_compute": figures.get("client_compute"), "state_interarrival": interarrival,
                          "misses_by_substep": stats["misses_by_substep"]},
        "rejected": {"server": stats["rejected"], "client": figures.get("rejected_by_client")},
        "episodes": episodes,
        "stalls_over_2ms": stats["stalls_over_2ms"],
        "events": stats["events"],
        "compute_alone": compute_alone(task),
    }
    return result


def compute_alone(task: str, n: int = 3000) -> dict:
    """The two sides' per-cycle work timed in a tight loop in this process, no network, no
    waiting: what the cycle costs when nothing else competes for the core (medians, us)."""
    import copy

    from embodied_algos.rtlink import protocol as P
    from embodied_algos.rtlink.client import mirror_for_control
    from embodied_envs.insertion.gym_env import InsertionGymEnv

    env = InsertionGymEnv(task=task.lower(), obs_mode="state")
    try:
        obs, _ = env.reset(seed=10_001)
        sim = env.sim
        m, d, ctrl = sim._m, sim._d, sim.controller
        d2 = copy.copy(d)
        c2 = copy.deepcopy(ctrl, memo={id(m): m, id(d): d2})
        c2.begin_period(*ctrl.site_pose(), 0.05)
        st = P.new(P.STATE)
        st["q"], st["dq"] = d.qpos[sim._arm_qpos], d.qvel[sim._arm_dof]
        data = P.encode(st, 1, 1, 0)
        cmd = P.new(P.COMMAND)
        times = np.empty(n)
        for i in range(n):
            t = time.perf_counter_ns()
            rec = P.decode(data)
            mirror_for_control(m, d2, sim._arm_qpos, sim._arm_dof, rec["q"], rec["dq"])
            c2.apply(0.5)
            cmd["cycle"], cmd["tau"] = i, c2.tau
            P.encode(cmd, 1, i, 0)
            times[i] = time.perf_counter_ns() - t
        t = time.perf_counter_ns()
        steps = 0
        for _ in range(20):  # the server's physics: the env's own period, per 1 ms substep
            obs, _, term, trunc, _ = env.step(obs["plan_action"])
            steps += 1
            if term or trunc:
                break
        physics = (time.perf_counter_ns() - t) / (steps * sim.n_substeps)
    finally:
        env.close()
    return {"client_cycle_us": float(np.median(times) / 1e3), "client_cycle_p99_us": float(np.percentile(times, 99) / 1e3),
            "server_substep_in_process_us": physics / 1e3,
            "note": "client: decode + mirror + TaskSpaceImpedance.apply + encode; server: one 1 ms substep of "
                    "InsertionEnv.step_physics with its own controller (the in-process env)"}


def _std(s: dict) -> float | None:
    """Standard deviation from a summary's histogram (bin centres), for the inter-arrival spacing."""
    hist = s.get("histogram")
    if not hist:
        return None
    centres = np.array([(a + b) / 2 for a, b, _ in hist])
    counts = np.array([c for *_, c in hist], dtype=float)
    mean = float((centres * counts).sum() / counts.sum())
    return float(np.sqrt(((centres - mean) ** 2 * counts).sum() / counts.sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="moving time to measure (default 60)")
    ap.add_argument("--task", default="RJ45", choices=("RJ45", "SFP"))
    ap.add_argument("--rt-priority", type=int, default=80, help="SCHED_FIFO priority of server and control process (0: normal)")
    ap.add_argument("--deadline-us", type=float, default=500.0)
    ap.add_argument("--seed", type=int, default=10_000)
    ap.add_argument("--pin", metavar="SERVER_CPU,CONTROL_CPU", default=None,
                    help="pin the server's and the control process's real-time threads to these CPUs (default: unpinned)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "bridge_latency.json"))
    args = ap.parse_args()
    pin = None
    if args.pin is not None:
        try:
            pin = tuple(int(x) for x in args.pin.split(","))
        except ValueError:
            pin = ()
        if len(pin) != 2 or not all(c in os.sched_getaffinity(0) for c in pin):
            ap.error(f"--pin takes two CPUs of {sorted(os.sched_getaffinity(0))} as SERVER_CPU,CONTROL_CPU, got {args.pin!r}")
    result = run(args.seconds, args.task, args.rt_priority, args.seed, args.deadline_us, pin)
    f = result["figures"]
    print(f"RTT p50 {f['rtt_p50_us']:.0f} / p99 {f['rtt_p99_us']:.0f} / p99.9 {f['rtt_p99_9_us']:.0f} / "
          f"max {f['rtt_max_us']:.0f} us; {f['answered_share'] * 100:.2f} % answered in time, "
          f"{f['misses_per_minute']:.1f} misses/min; tick lateness p99 {f['tick_lateness_p99_us']:.0f} us; "
          f"load {result['machine_before']['loadavg_1_5_15']} -> {result['machine_after']['loadavg_1_5_15']}")
    write_json(result, args.out)


if __name__ == "__main__":
    main()
