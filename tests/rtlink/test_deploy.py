"""Policies through the link: the same scores as in-process, and the faults a lossy proxy injects
(1 % loss, a burst of lost cycles, the control PC killed, a flood of garbage)."""

from __future__ import annotations

import os
import signal
import socket
import time

import pytest

from embodied_algos.rtlink.deploy import deploy
from embodied_algos.rtlink.proxy import GarbageFlood
from tests.rtlink.conftest import REFLEX_KWARGS, SEEDS, SHORT_KWARGS
from tests.rtlink.helpers import Proxy


def test_the_planner_scores_through_the_link_as_in_process(tolerant_server, in_process, tmp_path):
    out = tmp_path / "deploy.json"
    result = deploy("planner", "127.0.0.1", tolerant_server.port, episodes=len(SEEDS), seed=SEEDS[0], out=out,
                    progress=False)
    assert out.is_file()
    assert set(in_process) - {"path"} <= set(result)  # embodied eval's JSON, and the link's block
    for here, there in zip(in_process["episodes"], result["episodes"]):
        pair = {k: (here[k], there[k]) for k in ("success", "steps", "return", "stop_reason")}
        assert there["success"] == here["success"] == 1.0, pair
        assert abs(there["steps"] - here["steps"]) <= 5, pair
        assert abs(there["return"] - here["return"]) < 0.05 * abs(here["return"]), pair
        assert there["final"]["inside"] == 1.0 and there["final"]["l_x_mm"] < 1.0, there["final"]  # seated
    link = result["link"]
    assert link["cycles"] > 100 * 50 * 0.9, link["cycles"]
    assert link["answered_share"] > 0.5, link["answered_share"]  # generous: a loaded machine
    assert link["rtt_as_measured_by_server"]["count"] > 0 and link["stops"] == []
    assert result["env_id"] == "embodied_envs/RJ45InsertionState-v0"


def test_a_trained_residual_sac_scores_through_the_link_as_in_process(short_server, tmp_path):
    """A ResidualSAC run trained through rl_zoo3 (a few hundred steps: what is compared is the
    policy's evaluation, not its skill) gives the same episodes through the link as `embodied eval`."""
    from embodied_algos import api
    from embodied_algos.cli import parse_kv_pairs

    env_kwargs = parse_kv_pairs(list(SHORT_KWARGS))
    run = api.train("residual_sac", "embodied_envs/RJ45InsertionState-v0", n_timesteps=300, seed=3,
                    log_folder=tmp_path / "logs", env_kwargs=env_kwargs,
                    hyperparams={"learning_starts": 100, "train_freq": 1, "batch_size": 32}, progress=False)
    here = api.evaluate(run, n_episodes=len(SEEDS), seed=SEEDS[0], model="last", out=False, progress=False)
    there = deploy("residual_sac", "127.0.0.1", short_server.port, folder=run, model="last", episodes=len(SEEDS),
                   seed=SEEDS[0], out=False, progress=False)
    assert there["link"]["stops"] == []
    for a, b in zip(here["episodes"], there["episodes"]):
        pair = {k: (a[k], b[k]) for k in ("success", "steps", "return", "mean_q", "stop_reason")}
        assert b["success"] == a["success"] and b["stop_reason"] == a["stop_reason"], pair
        assert abs(b["steps"] - a["steps"]) <= 3, pair
        assert abs(b["return"] - a["return"]) <= 0.05 * abs(a["return"]) + 0.5, pair
        assert abs(b["mean_q"] - a["mean_q"]) <= 0.05 * abs(a["mean_q"]) + 0.05, pair


def test_the_simulators_force_reflex_stops_the_robot_through_the_link(reflex_server):
    from embodied_algos.cli import parse_kv_pairs

    since = time.time()
    result = deploy("planner", "127.0.0.1", reflex_server.port, episodes=1, seed=SEEDS[0], out=False,
                    progress=False, env_kwargs=parse_kv_pairs(REFLEX_KWARGS))
    episode = result["episodes"][0]
    assert episode["stop_reason"] == "reflex" and episode["reflex"] == 1.0 and episode["success"] == 0.0
    assert result["stops"] == {"reflex": 1} and [s["reason"] for s in result["link"]["stops"]] == ["reflex"]
    assert episode["peak_ext_force"] > 3.0  # what tripped it
    events = [e for e in reflex_server.events() if e["event"] == "robot_stopped" and e["wall"] >= since]
    assert events and events[0]["reason"] == "reflex"


def test_at_one_percent_loss_the_episode_still_succeeds(tolerant_server):
    proxy = Proxy(tolerant_server.port, "--drop", "0.01", "--duplicate", "0.005", "--reorder", "0.005", "--seed", "1")
    try:
        result = deploy("planner", "127.0.0.1", proxy.port, episodes=1, seed=SEEDS[0], out=False, progress=False)
    finally:
        report = proxy.stop()
    episode = result["episodes"][0]
    assert episode["success"] == 1.0, (episode, result["link"]["stops"], result["link"]["answered_share"])
    assert sum(report["dropped"].values()) > 10 and sum(report["duplicated"].values()) > 0
    link = result["link"]
    assert link["server"]["missed_total"] > 0  # the losses were felt ...
    assert link["stops"] == []  # ... and survived
    rejected = {k: link["server"]["rejected"][k] + link["rejected_by_client"][k] for k in ("duplicate", "out_of_order")}
    assert rejected["duplicate"] > 0 and rejected["out_of_order"] > 0


def _until_done(env, obs, steps=None):
    info, n, done = {}, 0, False
    while not done and (steps is None or n < steps):
        obs, _, terminated, truncated, info = env.step(obs["plan_action"])
        done, n = terminated or truncated, n + 1
    return obs, info, done


def test_a_burst_of_lost_cycles_stops_the_robot_and_the_client_reports_it(server):
    from embodied_algos.rtlink.client import LinkGymEnv

    for _attempt in range(3):  # a stall of the loaded machine may stop the robot before the burst
        proxy = Proxy(server.port, "--burst-after", "400", "--burst-len", "30")
        since = time.time()
        env = LinkGymEnv("127.0.0.1", proxy.port, "rj45")
        try:
            obs, _ = env.reset(seed=SEEDS[0])
            _, info, _ = _until_done(env, obs)
            stops = env.control.figures()["stops"]
        finally:
            env.close()
            report = proxy.stop()
        if report["burst_dropped"] > 0:
            break
    assert report["burst_dropped"] > 0, report  # (the robot stops after 20 of them, or sooner)
    assert info["stop_reason"] == "link_lost" and not info["is_success"]  # the client reports it
    assert [s["reason"] for s in stops] == ["link_lost"]
    events = [e for e in server.events() if e["event"] == "robot_stopped" and e["wall"] >= since]
    assert events and events[0]["reason"] == "link_lost"


def test_killing_the_control_pc_mid_episode_stops_the_robot(server):
    from embodied_algos.rtlink.client import LinkGymEnv
    from embodied_algos.rtlink.protocol import LinkError

    env = LinkGymEnv("127.0.0.1", server.port, "rj45")
    try:
        for _attempt in range(3):  # a running episode to kill (a stall may have stopped the first)
            obs, _ = env.reset(seed=SEEDS[0])
            obs, info, done = _until_done(env, obs, steps=5)
            if not done:
                break
        assert not done, info
        killed = time.time()
        os.kill(env.control.proc.pid, signal.SIGKILL)  # the process that talks to the robot
        with pytest.raises(LinkError):
            env.step(obs["plan_action"])
        time.sleep(0.3)
    finally:
        env.close()
    stops = [e for e in server.events() if e["event"] == "robot_stopped" and e["wall"] >= killed - 0.1]
    assert stops and stops[0]["reason"] == "link_lost", stops
    assert stops[0]["wall"] - killed < 0.25  # 20 cycles (20 ms) on an idle machine; generous here
    assert stops[0]["since_last_command_ms"] < 250


def test_garbage_during_an_episode_changes_nothing(tolerant_server):
    from embodied_algos.rtlink.client import LinkGymEnv

    port = tolerant_server.port
    env = LinkGymEnv("127.0.0.1", port, "rj45")
    flood = GarbageFlood(port, seed=1, max_len=600)
    try:
        obs, _ = env.reset(seed=SEEDS[1])
        flood.start()
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(obs["plan_action"])
            done = terminated or truncated
        flood.stop()
        figures = env.control.figures()
    finally:
        flood.stop()
        env.close()
    assert flood.sent > 1000
    assert info["is_success"] and info["stop_reason"] is None
    rejected = figures["server"]["rejected"]
    assert rejected["truncated"] + rejected["malformed"] > 0.3 * flood.sent, (rejected, flood.sent)
    assert tolerant_server.proc.poll() is None


@pytest.mark.parametrize("argv, message", [
    (["--algo", "planner", "--port", "0"], "--port must be an integer in 1..65535"),
    (["--algo", "sac", "--port", "5000"], "--folder is required for --algo sac"),
    (["--algo", "sac", "--port", "5000", "--folder", "/no/such/run"], "--folder /no/such/run does not exist"),
    (["--algo", "planner", "--port", "5000", "--folder", "."], "--algo planner is not trained"),
    (["--algo", "dqn", "--port", "5000"], "invalid choice: 'dqn'"),
])
def test_bad_deploy_input_is_one_line_and_exit_2(argv, message, capsys):
    from embodied_algos.cli import main

    assert main(["deploy", *argv]) == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("embodied")]
    assert len(lines) == 1 and lines[0].startswith("embodied deploy: error: ") and message in lines[0], lines


def _fake_run(tmp_path, env_id: str, env_kwargs=None):
    import yaml

    run = tmp_path / "run"
    sub = run / env_id.replace("/", "-")
    sub.mkdir(parents=True)
    (sub / "args.yml").write_text(yaml.safe_dump({"algo": "sac", "env": env_id, "seed": 0}))
    (sub / "config.yml").write_text(yaml.safe_dump({"env_kwargs": env_kwargs or {}}))
    return run


@pytest.mark.parametrize("env_id, env_kwargs, message", [
    ("embodied_envs/RJ45Insertion-v0", None, "observes the wrist cameras"),
    ("embodied_envs/SFPInsertionState-v0", None, "trained on SFP, the robot server at"),
    ("embodied_envs/RJ45InsertionState-v0", {"success_detector": "vision"}, "the vision success detector"),
    ("embodied_envs/RJ45InsertionState-v0", {"horizon": 30}, "start it as 'embodied robot-server --task RJ45"),
])
def test_an_incompatible_policy_is_one_line_and_exit_2(server, tmp_path, capsys, env_id, env_kwargs, message):
    from embodied_algos.cli import main

    run = _fake_run(tmp_path, env_id, env_kwargs)
    assert main(["deploy", "--algo", "sac", "--folder", str(run), "--port", str(server.port)]) == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("embodied")]
    assert len(lines) == 1 and message in lines[0], lines


def test_no_server_is_one_line_and_exit_2(capsys):
    from embodied_algos.cli import main

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]  # bound, silent
    try:
        assert main(["deploy", "--algo", "planner", "--port", str(port)]) == 2
    finally:
        sock.close()
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("embodied")]
    assert len(lines) == 1 and f"no robot server answered at 127.0.0.1:{port}" in lines[0]
