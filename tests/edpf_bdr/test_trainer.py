"""EDPF-BDR training loop: modes, exact resume, bounded policy change, CLI round trip."""

from __future__ import annotations

import csv
import json
import math

import pytest
import torch

from embodied_algos.cli import main
from embodied_algos.edpf_bdr.config import EDPFConfig
from embodied_algos.edpf_bdr.export import load_policies
from embodied_algos.edpf_bdr.trainer import EDPFTrainer

TINY = dict(num_envs=4, rollout_len=8, n_epochs=2, minibatch_size=16, diversity_batch=8,
            lstm_hidden=16, feature_dim=16, shared_hidden=32, critic_hidden=32, checkpoint_every=1,
            env_kwargs={"num_agents": 2, "max_cycles": 12, "request_window": (4, 8), "request_lead": (0, 2)})  # fmt: skip


def _rows(run_dir):
    with open(run_dir / "progress.csv") as f:
        return list(csv.DictReader(f))


def _tiny(tmp_path, name, **over):
    cfg = EDPFConfig(**{**TINY, **over})
    return EDPFTrainer(cfg, seed=3, log_dir=tmp_path / name, progress=False, tensorboard=False)


def test_resume_gives_the_same_curve_as_an_uninterrupted_run(tmp_path):
    full = _tiny(tmp_path, "full")
    full.train(4 * 32)
    part = _tiny(tmp_path, "part")
    part.train(2 * 32)
    resumed = EDPFTrainer.from_run(tmp_path / "part", progress=False)
    assert resumed.frames == 64
    resumed.train(4 * 32)
    skip = {"time_s"}
    a, b = _rows(tmp_path / "full"), _rows(tmp_path / "part")
    assert len(a) == len(b) == 4
    for ra, rb in zip(a, b):
        assert {k: v for k, v in ra.items() if k not in skip} == {k: v for k, v in rb.items() if k not in skip}
    for pa, pb in zip(full.agent.parameters(), resumed.agent.parameters()):
        assert torch.equal(pa, pb)
    times = [float(r["time_s"]) for r in b]
    assert times == sorted(times) and times[2] > times[1]  # the resumed run's clock goes on from the checkpoint
    assert not list((tmp_path / "part").glob("*.partial"))  # checkpoints are written whole, then renamed


@pytest.mark.parametrize(
    "over, expected_lambda",
    [({"diversity_control": "unconstrained"}, 1.0), ({"D_target": 0.0}, 0.0)],
)
def test_modes_fix_lambda(tmp_path, over, expected_lambda):
    tr = _tiny(tmp_path, "mode", **over)
    last = tr.train(2 * 32)
    rows = _rows(tmp_path / "mode")
    assert all(float(r["lambda"]) == expected_lambda for r in rows)
    if over.get("diversity_control") == "unconstrained":
        assert float(last["loss_diversity"]) == 0.0


def test_target_mode_tracks_diversity_and_kl_stays_bounded(tmp_path):
    tr = _tiny(tmp_path, "target", D_target=0.5, beta_d=1.0)
    tr.train(6 * 32)
    rows = _rows(tmp_path / "target")
    assert all(0.0 <= float(r["kl_final"]) < 0.5 for r in rows)
    lam = [float(r["lambda"]) for r in rows]
    assert lam[0] == 10.0  # capped at lambda_max while D_current ~ 0
    d = [float(r["D_current"]) for r in rows]
    assert d[-1] > d[0]  # the diversity loss pushes the individual policies apart


def test_per_network_diagnostics_are_logged_every_iteration(tmp_path):
    tr = _tiny(tmp_path, "diag")
    tr.train(3 * 32)
    rows = _rows(tmp_path / "diag")
    assert len(rows) == 3
    for r in rows:
        for net in ("shared", "indep", "final"):
            assert 0.0 < float(r[f"entropy_{net}"]) <= math.log(8) + 1e-6, net  # 8 actions
            assert 0.0 <= float(r[f"idle_share_{net}"]) <= 1.0, net
        for critic in ("shared", "indep"):
            assert float(r[f"explained_variance_{critic}"]) <= 1.0, critic
    # the columns stay aligned: d_exact_w2 is computed on iteration 0 only, NaN on the others
    assert float(rows[0]["d_exact_w2"]) >= 0.0 and math.isnan(float(rows[1]["d_exact_w2"]))


def test_cli_train_eval_export(tmp_path, capsys):
    params = [f"{k}:{v}" for k, v in TINY.items() if k != "env_kwargs"]
    rc = main(["train", "--algo", "edpf_bdr", "-n", "64", "--seed", "1", "--log-folder", str(tmp_path),
               "--env-kwargs", "num_agents:2", "max_cycles:12", "request_window:(4,8)", "request_lead:(0,2)", "-params", *params, "--no-progress"])  # fmt: skip
    assert rc == 0
    run = tmp_path / "edpf_bdr" / "DeckSwarm-v0_1"
    assert (run / "checkpoint.pt").is_file() and (run / "progress.csv").is_file()
    assert any((run / "tb").iterdir())
    capsys.readouterr()
    assert main(["train", "--algo", "edpf_bdr", "--resume", str(run), "-params", "D_target:3.0"]) == 2
    err = capsys.readouterr().err  # not silently ignored: one line naming the flag
    assert err.startswith("embodied train: error: --resume continues") and err.count("\n") == 1
    assert "own config.json; -params would be ignored" in err
    assert main(["eval", "--algo", "edpf_bdr", "--folder", str(run), "--n-episodes", "3"]) == 0
    result = json.loads((run / "eval.json").read_text())
    assert result["metrics"]["success_rate"]["n"] <= 3 and result["n_episodes"] == 3
    assert main(["export", "--folder", str(run)]) == 0
    policies = load_policies(run / "decentralised_policies.pt")
    assert len(policies) == 2
    view, proprio = torch.rand(1, 4, 9, 7, 7), torch.rand(1, 16)
    mask = torch.ones(1, 8, dtype=torch.bool)
    assert policies[1](view, proprio, mask).shape == (1,)
