"""`embodied train --algo residual_sac` through rl_zoo3's own ExperimentManager, and YAML checks."""

from __future__ import annotations

import importlib.util
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

import embodied_envs  # noqa: E402,F401
from embodied_algos.cli import main  # noqa: E402
from embodied_algos.zoo import ZOO_CONFIGS, ZooConfigError, check_train_config, check_zoo_config  # noqa: E402

STATE_ID = "embodied_envs/RJ45InsertionState-v0"


def _conf(tmp_path: Path, section: dict, env_id: str = STATE_ID) -> Path:
    path = tmp_path / "conf.yml"
    path.write_text(yaml.safe_dump({env_id: section}))
    return path


SMOKE = {"n_timesteps": 120, "policy": "DrQPolicy", "beta": "phase", "batch_size": 16, "learning_starts": 40,
         "buffer_size": 500, "env_kwargs": {"horizon": 30},
         "policy_kwargs": "dict(net_arch=[32, 32], features_extractor_kwargs=dict(encoder_hidden=8))"}


def test_train_through_rl_zoo_saves_a_model_that_loads_and_predicts(tmp_path, monkeypatch, capsys):
    conf = _conf(tmp_path, SMOKE)
    rc = main(["train", "--algo", "residual_sac", "--env", STATE_ID, "--conf-file", str(conf),
               "-f", str(tmp_path / "logs"), "--seed", "3", "--eval-freq", "100", "--eval-episodes", "1",
               "-params", "beta_contact:0.6"])
    assert rc == 0
    run = tmp_path / "logs" / "residual_sac" / "embodied_envs-RJ45InsertionState-v0_1"
    assert (run / "embodied_envs-RJ45InsertionState-v0.zip").is_file()
    assert (run / "best_model.zip").is_file()  # rl_zoo3's EvalCallback ran

    from embodied_algos.residual_sac.runs import load_zoo_run

    model, env_kwargs = load_zoo_run(run, "residual_sac", which="last")
    assert env_kwargs == {"horizon": 30}
    assert model.beta_schedule.contact == 0.6  # the -params override reached the model
    env = gym.make(STATE_ID, **env_kwargs)
    obs, _ = env.reset(seed=0)
    a_u, _ = model.predict(obs, deterministic=True)
    assert a_u.shape == (6,) and np.all(np.abs(a_u) <= 1)
    env.close()

    # rl_zoo3's own enjoy runs the saved model (the executed blend) through `embodied enjoy`, as the
    # README writes it (no --no-render): headless, it runs without a window and says so
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    capsys.readouterr()
    rc = main(["enjoy", "--algo", "residual_sac", "--env", STATE_ID, "-f", str(tmp_path / "logs"), "--exp-id", "1",
               "-n", "20", "--deterministic", "--env-kwargs", "horizon:30"])
    assert rc == 0
    assert "running without a window (--no-render)" in capsys.readouterr().err

    out = tmp_path / "eval.json"
    rc = main(["eval", "--algo", "residual_sac", "--env", STATE_ID, "--folder", str(run), "--n-episodes", "2",
               "--json", str(out)])
    assert rc == 0 and out.is_file()
    episodes = json.loads(out.read_text())["episodes"]
    for ep in episodes:  # where each episode ended, for failure analysis
        final = ep["final"]
        assert set(final) == {"l_x_mm", "lateral_mm", "tilt_deg", "inside", "force", "depth_mm"}
        assert final["inside"] in (0.0, 1.0) and final["lateral_mm"] >= 0.0
        assert ep["success"] == 0.0 or (final["inside"] == 1.0 and final["l_x_mm"] < final["depth_mm"])


def test_enjoy_renders_only_where_a_window_can_open(monkeypatch):
    import io

    from embodied_algos import zoo

    monkeypatch.setattr(zoo, "window_unavailable", lambda: None)
    assert zoo.headless_enjoy_argv(["--algo", "sac"]) == ["--algo", "sac"]  # a window: rl_zoo3 renders
    monkeypatch.setattr(zoo, "window_unavailable", lambda: "no display")
    out = io.StringIO()
    assert zoo.headless_enjoy_argv(["--algo", "sac"], stream=out) == ["--algo", "sac", "--no-render"]
    assert out.getvalue().startswith("embodied enjoy: no display: running without a window")
    out = io.StringIO()
    assert zoo.headless_enjoy_argv(["--no-render"], stream=out) == ["--no-render"] and out.getvalue() == ""
    monkeypatch.undo()
    monkeypatch.setenv("DISPLAY", ":0")
    if importlib.util.find_spec("pygame") is None:
        assert "pygame is not installed" in zoo.window_unavailable()
    elif sys.platform.startswith("linux"):
        assert zoo.window_unavailable() is None
        monkeypatch.delenv("DISPLAY")
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        assert "no display" in zoo.window_unavailable()


@pytest.mark.parametrize(("patch", "message"), [
    ({"learning_ratee": 1e-3}, "unknown key.*learning_ratee"),
    ({"policy": "NoSuchPolicy"}, "policy 'NoSuchPolicy' is not known"),
    ({"policy_kwargs": "dict(net_arch=[8], not_a_policy_arg=1)"}, "policy_kwargs: unknown key.*not_a_policy_arg"),
    ({"policy_kwargs": "dict(features_extractor_kwargs=dict(vison_dim=3))"}, "features_extractor_kwargs: unknown.*vison_dim"),
    ({"policy_kwargs": "dict(net_arch=UNDEFINED)"}, "does not evaluate"),
    ({"beta": 1.7}, r"\[0, 1\]"),
    ({"beta": "sometimes"}, "allowed"),
    ({"beta": 0.7, "beta_contact": 0.9}, "beta_contact=0.9 only applies to beta 'phase'"),
])
def test_bad_yaml_is_a_clear_error(tmp_path, patch, message):
    conf = _conf(tmp_path, {**SMOKE, **patch})
    with pytest.raises(ZooConfigError, match=message):
        check_zoo_config(conf, "residual_sac", STATE_ID)


def test_optimizing_a_numeric_beta_is_an_error(tmp_path):
    # the sampler tunes beta_contact, which a numeric beta ignores: refused before any trial runs
    conf = _conf(tmp_path, SMOKE)
    with pytest.raises(ZooConfigError, match=r"-optimize tunes beta_contact, which beta 0\.7 would ignore"):
        check_train_config(conf, "residual_sac", STATE_ID, {"beta": 0.7}, optimizing=True)
    check_train_config(conf, "residual_sac", STATE_ID, {"beta": "constant"}, optimizing=True)


def test_bad_yaml_through_the_cli_exits_with_the_message(tmp_path, capsys):
    conf = _conf(tmp_path, {**SMOKE, "batch_sise": 3})
    rc = main(["train", "--algo", "residual_sac", "--env", STATE_ID, "--conf-file", str(conf), "-f", str(tmp_path)])
    assert rc == 2
    assert "batch_sise" in capsys.readouterr().err
    rc = main(["train", "--algo", "residual_sac", "--env", "embodied_envs/SFPInsertionState-v0",
               "--conf-file", str(conf), "-f", str(tmp_path)])
    assert rc == 2
    assert "no section" in capsys.readouterr().err


@pytest.mark.parametrize("algo", ["residual_sac", "sac"])
def test_shipped_zoo_configs_are_valid(algo):
    conf = ZOO_CONFIGS / f"{algo}.yml"
    sections = yaml.safe_load(conf.read_text())
    assert set(sections) == {f"embodied_envs/{task}Insertion{mode}-v0" for task in ("RJ45", "SFP")
                             for mode in ("", "State", "Vision")}
    for env_id in sections:
        check_zoo_config(conf, algo, env_id)
    paper = sections["embodied_envs/RJ45Insertion-v0"]
    assert paper["batch_size"] == 128 and paper["n_timesteps"] == 500 * 2500


def test_api_train_returns_the_folder_rl_zoo_wrote_and_evaluate_reads_it_back(tmp_path):
    from embodied_algos import api

    conf = _conf(tmp_path, {**SMOKE, "n_timesteps": 60})
    taken = tmp_path / "logs" / "residual_sac" / "embodied_envs-RJ45InsertionState-v0_1"
    taken.mkdir(parents=True)  # rl_zoo3 numbers the next run _2: the folder is its, not a guess
    run = api.train("residual_sac", STATE_ID, conf_file=conf, log_folder=tmp_path / "logs", seed=4,
                    hyperparams={"beta_contact": 0.5}, progress=False)  # fmt: skip
    assert run == taken.with_name("embodied_envs-RJ45InsertionState-v0_2") and run.is_dir()
    info = api.run_info(run)
    assert (info.algo, info.env_id, info.seed, info.env_kwargs) == ("residual_sac", STATE_ID, 4, {"horizon": 30})
    model = api.load_policy(run, model="last")
    assert model.beta_schedule.contact == 0.5
    result = api.evaluate(run, n_episodes=1, model="last", out=False, progress=False)
    assert result["algo"] == "residual_sac" and result["n_episodes"] == 1
    from embodied_algos.errors import UsageError

    with pytest.raises(UsageError, match="env_kwargs .*unknown keyword argument.*horizn"):
        api.evaluate(run, n_episodes=1, env_kwargs={"horizn": 3})


@pytest.mark.slow
def test_hyperparameter_search_runs_to_its_report(tmp_path, monkeypatch):
    """``-optimize`` (a README-promised rl_zoo3 flag) runs its trials *and* writes its report:
    optuna's ``trials_dataframe()`` needs pandas, a declared dependency."""
    monkeypatch.chdir(tmp_path)  # rl_zoo3 may write beside the log folder
    rc = main(["train", "--algo", "residual_sac", "--env", STATE_ID, "-optimize", "--n-trials", "2",
               "--n-timesteps", "100", "--n-jobs", "1", "--sampler", "random", "--pruner", "none",
               "--eval-episodes", "1", "-f", str(tmp_path / "logs"), "--seed", "0", "--env-kwargs", "horizon:20",
               "-params", "learning_starts:40", "batch_size:16", "buffer_size:500"])  # fmt: skip
    assert rc == 0
    reports = list((tmp_path / "logs" / "residual_sac").glob("report_*2-trials-100-random-none_*.csv"))
    assert len(reports) == 1
    import pandas as pd

    table = pd.read_csv(reports[0])
    assert len(table) == 2 and set(table["state"]) == {"COMPLETE"}
    assert {"params_learning_rate", "params_beta_contact"} <= set(table.columns)  # our sampler's knobs
