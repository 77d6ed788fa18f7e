"""The ``embodied`` command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
    assert 0.0 <= result["summary"]["success_rate"] <= 1.0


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
