"""The ``embodied`` command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from embodied_algos.cli import main, parse_kv_pairs


def test_parse_kv_pairs():
    assert parse_kv_pairs(["num_agents:8", "disturbance:sway", "request_window:(5, 9)"]) == {
        "num_agents": 8,
        "disturbance": "sway",
        "request_window": (5, 9),
    }


def test_rollout_writes_metrics_and_video(tmp_path):
    video, out = tmp_path / "r.gif", tmp_path / "r.json"
    rc = main(["rollout", "--episodes", "2", "--env-kwargs", "num_agents:2", "max_cycles:60",
               "--video", str(video), "--json", str(out), "--no-progress"])  # fmt: skip
    assert rc == 0 and video.stat().st_size > 1000
    result = json.loads(out.read_text())
    assert len(result["episodes"]) == 2
    # the metrics are those of the heuristic on the episodes seeded 0 and 1, recomputed here
    from PIL import Image

    from embodied_envs.deck import DeckCore, HeuristicPolicy

    core = DeckCore(num_envs=1, num_agents=2, max_cycles=60)
    policy = HeuristicPolicy(core, seed=0)
    for ep, logged in enumerate(result["episodes"]):
        core.reset(seed=ep)
        while not core.truncated[0]:
            core.step(policy())
        m = core.episode_metrics()
        for key, value in logged.items():
            expected = np.asarray(m[key][0]).tolist()
            assert np.allclose(value, expected, equal_nan=True, rtol=0, atol=1e-9), key
    delivered = [e["requests_delivered"] for e in result["episodes"]]
    assert sum(delivered) > 0  # the heuristic does deliver
    for key, value in result["summary"].items():
        assert value == pytest.approx(np.nanmean([e[key] for e in result["episodes"]]), nan_ok=True)
    assert result["summary"]["success_rate"] == pytest.approx(
        np.mean([e["requests_delivered"] / e["requests_issued"] for e in result["episodes"]])
    )
    with Image.open(video) as gif:  # the first episode: its reset frame and one per step
        h, w = core.layout.shape
        assert gif.n_frames == 61 and gif.size == (w * 24, h * 24 + 18)


def test_heuristic_beats_random():
    args = ["rollout", "--episodes", "4", "--video", "", "--no-progress", "--env-kwargs", "num_agents:2"]
    from embodied_envs.deck.rollout import run_deck_rollout

    heur = run_deck_rollout({"num_agents": 2}, episodes=4, policy="heuristic", progress=False)
    rand = run_deck_rollout({"num_agents": 2}, episodes=4, policy="random", progress=False)
    assert heur["summary"]["success_rate"] > rand["summary"]["success_rate"] + 0.3
    assert main(args) == 0


def test_bad_env_kwarg_exits_with_message():
    proc = subprocess.run(
        [sys.executable, "-m", "embodied_algos.cli", "rollout", "--env-kwargs", "num_agent:3"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "did you mean 'num_agents'" in proc.stderr


def test_baseline_unknown_hyperparam_is_a_clear_error(capsys):
    assert main(["train", "--algo", "mappo", "-n", "10", "-params", "lrr:0.1"]) == 2
    assert "unknown mappo hyperparameter(s) ['lrr']" in capsys.readouterr().err


def test_edpf_unknown_yaml_key_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.yml"
    bad.write_text("default:\n  D_targt: 1.0\n")
    assert main(["train", "--algo", "edpf_bdr", "--conf-file", str(bad), "-n", "10"]) == 2
    assert "unknown key 'D_targt' (did you mean 'D_target'?)" in capsys.readouterr().err


def test_sweep_only_with_an_unknown_label_is_a_clear_error(capsys):
    conf = str(Path(__file__).resolve().parents[1] / "experiments" / "deck_main_quick.yml")
    assert main(["sweep", "--conf-file", conf, "--only", "N=5"]) == 2  # before Ray or any cell starts
    assert "--only 'N=5': unknown N ['5']; allowed: ['2', '4', '6', '8']" in capsys.readouterr().err


def test_unknown_algo_is_named_with_the_allowed_ones(capsys):
    # not "zoo_configs/foo.yml does not exist": the typo is in --algo
    assert main(["train", "--algo", "edpf_bdrr", "--env", "embodied_envs/DeckSwarm-v0"]) == 2
    err = capsys.readouterr().err
    assert "unknown --algo 'edpf_bdrr'" in err and "'residual_sac'" in err
    assert "the deck algorithms are edpf_bdr, mappo, qmix, ippo" in err


def test_a_corrupt_or_foreign_checkpoint_is_a_clear_error(tmp_path, capsys):
    import torch

    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_text("garbage")
    args = ["eval", "--algo", "edpf_bdr", "--env", "embodied_envs/DeckSwarm-v0", "--folder", str(tmp_path)]
    assert main(args) == 2
    assert "is not a readable checkpoint" in capsys.readouterr().err
    torch.save({"agent": {}}, ckpt)
    assert main(args) == 2
    assert "is not an EDPF-BDR checkpoint (missing 'optim'" in capsys.readouterr().err


def _one_error_line(capsys, command: str) -> str:
    # (robosuite logs its own warnings to stderr when it is first imported)
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("[robosuite")]
    assert len(err) == 1 and err[0].startswith(f"embodied {command}: error: "), err
    return err[0]


@pytest.mark.parametrize(("argv", "expected"), [
    (["rollout", "--env", "foo"], "--env 'foo': rollout runs the deck only; allowed: embodied_envs/DeckSwarm-v0"),
    (["rollout", "--episodes", "-1"], "argument --episodes/-n: must be an integer >= 1, got -1"),
    (["eval", "--algo", "edpf_bdr"], "--folder is required for --algo edpf_bdr"),
    (["eval", "--algo", "mappo", "--folder", "no/such/run"], "--folder no/such/run does not exist"),
    (["eval", "--algo", "planner"], "--algo planner needs --env"),
    (["train", "--algo", "mappo", "-n", "0"], "argument -n/--n-timesteps: must be an integer >= 1, got 0"),
    # rl_zoo3 reads n <= 0 as "the YAML's budget": refused before any training starts
    (["train", "--algo", "residual_sac", "--env", "embodied_envs/RJ45InsertionState-v0", "-n", "-5"],
     "argument -n/--n-timesteps: must be an integer >= 1, got -5"),
    (["train", "--algo", "residual_sac"], "--algo residual_sac needs --env (a Gymnasium id; the insertion ids: "),
    (["train", "--algo", "edpf_bdr", "--env", "embodied_envs/RJ45InsertionState-v0"],
     "algo 'edpf_bdr' is a deck algorithm: it needs env 'embodied_envs/DeckSwarm-v0'"),
    # the trainer builds the deck with the hyperparameter: a different env kwarg is a conflict
    (["train", "--algo", "edpf_bdr", "-n", "10", "--env-kwargs", "frame_stack:2"],
     "env_kwargs frame_stack=2 conflicts with the hyperparameter frame_stack=4"),
    (["train", "--algo", "edpf_bdr", "--env-kwargs", "num_agents"], "--env-kwargs: expected key:value, got 'num_agents'"),
])  # fmt: skip
def test_bad_input_is_one_line_and_exit_status_2(capsys, argv, expected):
    assert main(argv) == 2
    assert expected in _one_error_line(capsys, argv[0])


@pytest.mark.parametrize(("argv", "expected"), [
    (["train", "--n-timestepz", "10"], "unknown flag '--n-timestepz' (did you mean '--n-timesteps'?); "
                                       "'embodied train --algo residual_sac --help' lists rl_zoo3's flags"),
    (["train", "--eval-freq", "often"], "argument --eval-freq: invalid int value: 'often'"),
    (["train", "--no-such-flag"], "unknown flag '--no-such-flag'; "),
    (["enjoy", "--exp-idd", "1"], "unknown flag '--exp-idd' (did you mean '--exp-id'?)"),
])  # fmt: skip
def test_an_rl_zoo_flag_typo_is_one_line_naming_it(capsys, tmp_path, argv, expected):
    # rl_zoo3's own parser printed its whole usage block; nothing may run or be written first
    command, *flags = argv
    with capsys.disabled():  # robosuite's logger keeps the stderr it first sees: not this test's capture
        import robosuite  # noqa: F401
    full = [command, "--algo", "residual_sac", "--env", "embodied_envs/RJ45InsertionState-v0", "-f", str(tmp_path / "logs"),
            *flags]  # fmt: skip
    assert main(full) == 2
    assert expected in _one_error_line(capsys, command)
    assert not (tmp_path / "logs").exists()


def test_an_insertion_env_kwarg_is_checked_before_the_episodes_run(capsys, tmp_path):
    # a bad key or value was a 33-52-line traceback from inside the evaluation (or rl_zoo3)
    base = ["eval", "--algo", "planner", "--env", "embodied_envs/RJ45InsertionState-v0", "--n-episodes", "1",
            "--json", str(tmp_path / "e.json")]  # fmt: skip
    assert main([*base, "--env-kwargs", "horizn:30"]) == 2
    line = _one_error_line(capsys, "eval")
    assert "unknown keyword argument(s) ['horizn']" in line and "allowed: task, obs_mode" in line
    assert main([*base, "--env-kwargs", "horizon:-3"]) == 2
    assert "horizon=-3 must be a positive integer" in _one_error_line(capsys, "eval")
    assert not (tmp_path / "e.json").exists()


def test_train_help_of_an_rl_zoo_algorithm_lists_rl_zoos_flags(capsys):
    with pytest.raises(SystemExit) as exc:  # it used to fail with "needs --algo and --env"
        main(["train", "--algo", "residual_sac", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: embodied train") and "--eval-freq" in out and "residual_sac" in out


def test_embodied_help_is_fast_and_points_to_the_zoo_help():
    proc = subprocess.run([sys.executable, "-m", "embodied_algos.cli", "train", "--help"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0
    assert "'embodied train --algo residual_sac --help' lists them" in " ".join(proc.stdout.split())
