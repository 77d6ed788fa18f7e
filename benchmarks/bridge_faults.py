"""Fault injection on the robot link through a lossy loopback proxy, with the insertion planner.

    python benchmarks/bridge_faults.py [--episodes 8] [--task RJ45]
                                       [--out benchmarks/results/bridge_faults.json]

Passes (the same seeds in each; docs/deployment.md, "Faults"):

* ``in_process``: the planner on the env itself (the reference);
* ``link``: through the link, no proxy;
* ``loss_1pct``: 1 % of the datagrams dropped each way;
* ``mixed``: 1 % dropped, 1 % duplicated, 1 % reordered and 1 % delayed by 1-3 ms, each way;
* ``burst``: 30 consecutive client datagrams dropped 0.5 s into an episode: the server must stop
  the robot (``link_lost``) and the client report it;
* ``kill``: the control process killed (SIGKILL) mid-episode: time until the robot stopped;
* ``flood``: garbage datagrams at tens of thousands a second during an episode, and while the arm
  waits braked: nothing may move, nothing may crash.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

from benchmarks.results_io import write_json  # noqa: E402
from embodied_algos.rtlink.launch import ProxyProcess, ServerProcess  # noqa: E402
from embodied_algos.rtlink.proxy import GarbageFlood  # noqa: E402
from embodied_algos.rtlink.timing import machine_load  # noqa: E402


def _wilson(k: int, n: int) -> list[float]:
    from embodied_algos.residual_sac.evaluation import wilson_interval

    return [round(x, 3) for x in wilson_interval(k, n)]


def _summary(episodes: list[dict]) -> dict:
    k = sum(1 for e in episodes if e["success"])
    return {"n": len(episodes), "successes": k, "success_rate": k / len(episodes), "wilson95": _wilson(k, len(episodes)),
            "stops": sorted({e["stop_reason"] for e in episodes if e["stop_reason"]})}


def _deploy_pass(port: int, episodes: int, seed: int) -> dict:
    from embodied_algos.rtlink.deploy import deploy

    result = deploy("planner", "127.0.0.1", port, episodes=episodes, seed=seed, out=False, progress=False)
    eps = [{"seed": seed + i, "success": bool(e["success"]), "steps": int(e["steps"]), "stop_reason": e["stop_reason"]}
           for i, e in enumerate(result["episodes"])]
    link = result["link"]
    return {**_summary(eps), "episodes": eps,
            "link": {"cycles": link["cycles"], "answered_share": link["answered_share"],
                     "rtt_p99_us": link["rtt_p99_us"], "server_rejected": link["server"].get("rejected"),
                     "client_rejected": link["rejected_by_client"], "states_lost": link["states_lost"],
                     "safety_stops": link["stops"]}}


def _proxied(server: ServerProcess, args: list[str], episodes: int, seed: int) -> dict:
    proxy = ProxyProcess(server.port, *args)
    try:
        out = _deploy_pass(proxy.port, episodes, seed)
    finally:
        out["proxy"] = proxy.stop()
    return out


def _kill(server: ServerProcess, seed: int) -> dict:
    from embodied_algos.rtlink.client import LinkGymEnv
    from embodied_algos.rtlink.protocol import LinkError

    env = LinkGymEnv("127.0.0.1", server.port, "rj45")
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(10):
            obs, *_ = env.step(obs["plan_action"])
        killed = time.time()
        os.kill(env.control.proc.pid, signal.SIGKILL)
        try:
            env.step(obs["plan_action"])
            reported = None
        except LinkError as err:
            reported = str(err)
        time.sleep(0.5)
    finally:
        env.close()
    stop = next(e for e in server.events() if e["event"] == "robot_stopped" and e["wall"] >= killed - 0.05)
    return {"stop_reason": stop["reason"], "stop_after_kill_ms": round((stop["wall"] - killed) * 1e3, 2),
            "since_last_command_ms": stop["since_last_command_ms"], "client_reported": reported}


def _flood(server: ServerProcess, seed: int) -> dict:
    from embodied_algos.rtlink.client import LinkClient, LinkGymEnv
    from embodied_algos.rtlink.protocol import READY

    port = server.port
    env = LinkGymEnv("127.0.0.1", port, "rj45")
    flood = GarbageFlood(port, seed=0, max_len=700)
    try:
        obs, _ = env.reset(seed=seed)
        t0 = time.monotonic()
        flood.start()
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(obs["plan_action"])
            done = terminated or truncated
        flood.stop()
        flood_s = time.monotonic() - t0
        figures = env.control.figures()
    finally:
        flood.stop()
        env.close()
    moving = {"datagrams": flood.sent, "seconds": round(flood_s, 2), "rate_per_s": round(flood.sent / flood_s),
              "episode_success": bool(info["is_success"]), "stop_reason": info["stop_reason"],
              "server_rejected": figures["server"]["rejected"]}
    # braked (READY): the arm must not move at all
    link = LinkClient("127.0.0.1", port)
    try:
        link.hello()
        if int(link.wait_state(2.0)["mode"]) != 0:
            link.acknowledge()
        link.start(seed)
        q0 = np.array(link.wait_state(1.0)["q"])
        flood = GarbageFlood(port, seed=0, max_len=700).start()
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            link.wait_state(0.5)
        flood.stop()
        st = link.wait_state(1.0)
        braked = {"datagrams": flood.sent, "mode_after": int(st["mode"]) == READY,
                  "max_joint_change_rad": float(np.abs(np.array(st["q"]) - q0).max()),
                  "server_rejected": int(np.sum(st["rejected"]))}
    finally:
        link.bye()
        link.close()
    return {"moving": moving, "braked": braked, "server_alive": server.proc.poll() is None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--task", default="RJ45", choices=("RJ45",))
    ap.add_argument("--seed", type=int, default=10_000)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "bridge_faults.json"))
    args = ap.parse_args()
    from embodied_algos.residual_sac.evaluation import evaluate_insertion

    before = machine_load()
    folder = Path(tempfile.mkdtemp(prefix="bridge_faults_"))
    server = ServerProcess(folder, args.task, duration_s=3600)
    result: dict = {"what": "fault injection on the robot link (planner, loopback)",
                    "command": "python benchmarks/bridge_faults.py " + " ".join(sys.argv[1:]),
                    "machine_before": before}
    try:
        ref = evaluate_insertion("planner", "embodied_envs/RJ45InsertionState-v0", {}, n_episodes=args.episodes,
                                 seed=args.seed, out=None, progress=False)
        eps = [{"seed": args.seed + i, "success": bool(e["success"]), "steps": int(e["steps"]),
                "stop_reason": e["stop_reason"]} for i, e in enumerate(ref["episodes"])]
        result["in_process"] = {**_summary(eps), "episodes": eps}
        print("in_process", result["in_process"]["successes"], flush=True)
        result["link"] = _deploy_pass(server.port, args.episodes, args.seed)
        print("link", result["link"]["successes"], flush=True)
        result["loss_1pct"] = _proxied(server, ["--drop", "0.01", "--seed", "1"], args.episodes, args.seed)
        print("loss_1pct", result["loss_1pct"]["successes"], flush=True)
        result["mixed"] = _proxied(server, ["--drop", "0.01", "--duplicate", "0.01", "--reorder", "0.01",
                                            "--delay-rate", "0.01", "--delay-us", "1000", "--jitter-us", "2000",
                                            "--seed", "2"], args.episodes, args.seed)
        print("mixed", result["mixed"]["successes"], flush=True)
        since = time.time()
        burst = _proxied(server, ["--burst-after", "500", "--burst-len", "30"], 1, args.seed + 1)
        stop = [e for e in server.events() if e["event"] == "robot_stopped" and e["wall"] >= since]
        result["burst"] = {"episode": burst["episodes"][0], "client_reported": burst["link"]["safety_stops"],
                           "server_event": stop[0] if stop else None, "proxy": burst["proxy"]}
        print("burst", result["burst"]["episode"], flush=True)
        result["kill"] = _kill(server, args.seed + 1)
        print("kill", result["kill"], flush=True)
        result["flood"] = _flood(server, args.seed + 2)
        print("flood", result["flood"], flush=True)
    finally:
        stats = server.stop()
    result["server"] = {k: stats.get(k) for k in ("moving_cycles", "answered_share", "misses_per_minute",
                                                   "rejected", "stop_events", "tuning")}
    result["events"] = stats.get("events")
    result["machine_after"] = machine_load()
    write_json(result, args.out)


if __name__ == "__main__":
    main()
