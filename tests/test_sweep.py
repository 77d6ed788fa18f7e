"""The sweep runner and report: config checks, a tiny sweep on local Ray end to end, resume."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import embodied_envs
from embodied_algos.evaluation import confidence_interval
from embodied_algos.residual_sac.runs import run_seed
from embodied_algos.sweep.cell import SIMD_FLAGS, cell_argv, find_run_dir
from embodied_algos.sweep.config import (
    SweepConfigError,
    expand,
    load_sweep,
    parse_sweep,
    select_cells,
)

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"

TINY = """\
name: tiny
description: 2 D_target values x 2 seeds, plus a variant with an invalid hyperparameter.
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 128
env_kwargs: {num_agents: 2, max_cycles: 80}
hyperparams: {num_envs: 4, rollout_len: 16, minibatch_size: 32, n_epochs: 1}
eval: {n_episodes: 2}
seeds: [0, 1]
grid:
  D_target:
    variants:
      "0.5": {hyperparams.D_target: 0.5}
      "1": {hyperparams.D_target: 1.0}
      bad: {hyperparams.D_target: -1.0}
paper:
  source: made-up numbers for the test
  entries:
    - {D_target: "1", success_rate: 50.0}
report:
  metrics: [{name: success_rate, label: success (%), scale: 100}, {name: cumulative_reward_mean, label: reward}]
  curves: [D_current]
  targets: {D_current: hyperparams.D_target}
"""


def _parse(text: str):
    return parse_sweep(yaml.safe_load(text), text=text)


# --- config (no Ray) ---------------------------------------------------------------------------


def test_cells_are_deterministic_with_stable_ids():
    cells = expand(_parse(TINY))
    assert len(cells) == 6
    assert [c.labels["D_target"] for c in cells] == ["0.5", "0.5", "1", "1", "bad", "bad"]
    assert [c.seed for c in cells] == [0, 1] * 3
    assert [c.cell_id for c in cells] == [c.cell_id for c in expand(_parse(TINY))]
    assert len({c.cell_id for c in cells}) == 6 and len({c.group_id for c in cells}) == 3
    changed = expand(_parse(TINY.replace("n_epochs: 1", "n_epochs: 2")))
    assert not {c.cell_id for c in cells} & {c.cell_id for c in changed}


def test_unknown_keys_are_clear_errors():
    with pytest.raises(SweepConfigError, match=r"unknown key 'sedes' \(did you mean 'seeds'\?\); allowed: name,"):
        _parse(TINY + "sedes: [1]\n")
    with pytest.raises(SweepConfigError, match="unknown key 'n_episode'.*allowed: n_episodes, seed"):
        _parse(TINY.replace("eval: {n_episodes: 2}", "eval: {n_episode: 2}"))
    with pytest.raises(SweepConfigError, match="unknown key 'hyperparam'"):
        _parse(TINY.replace("hyperparams.D_target: 0.5", "hyperparam.D_target: 0.5"))
    with pytest.raises(SweepConfigError, match="same configuration"):
        _parse(TINY.replace("hyperparams.D_target: -1.0", "hyperparams.D_target: 1.0"))
    with pytest.raises(SweepConfigError, match="D_target='2' is not a label"):
        _parse(TINY.replace('{D_target: "1", success', '{D_target: "2", success'))


def test_report_targets_name_a_curve_and_a_cell_key():
    from embodied_algos.sweep.report import config_value

    assert _parse(TINY).report["targets"] == {"D_current": "hyperparams.D_target"}
    with pytest.raises(SweepConfigError, match=r"'lambda' is not one of report.curves \['D_current'\]"):
        _parse(TINY.replace("targets: {D_current:", "targets: {lambda:"))
    with pytest.raises(SweepConfigError, match="expected a dotted cell key"):
        _parse(TINY.replace("{D_current: hyperparams.D_target}", "{D_current: D_target}"))
    config = expand(_parse(TINY))[0].config
    assert config_value(config, "hyperparams.D_target") == 0.5
    assert config_value(config, "hyperparams.diversity_control") is None  # not set in this cell
    assert config_value(config, "env") is None and config_value(config, None) is None  # not a number


def test_metric_bounds_are_checked_and_cut_the_plotted_interval():
    from embodied_algos.sweep.report import _scaled_bounds, clipped_interval

    metric = "{name: cumulative_reward_mean, label: reward}"
    bounded = _parse(TINY.replace(metric, "{name: cumulative_reward_mean, label: reward, bounds: [null, 0]}"))
    assert bounded.report["metrics"][1]["bounds"] == [None, 0.0]
    for bad in ("[1, 0]", "[0]", "[a, 1]", "[true, 1]"):
        with pytest.raises(SweepConfigError, match=r"report.metrics\[cumulative_reward_mean\]: bounds must be"):
            _parse(TINY.replace(metric, f"{{name: cumulative_reward_mean, bounds: {bad}}}"))
    # success rates default to [0, 1], shown in % after the scale
    success = _scaled_bounds({"name": "success_rate", "scale": 100.0})
    assert success == [0.0, 100.0]
    wide = {"mean": 59.2, "ci95_low": -7.9, "ci95_high": 126.3}
    assert clipped_interval(wide, success) == (0.0, 100.0)
    assert clipped_interval(wide, _scaled_bounds({"name": "return"})) == (-7.9, 126.3)  # no default range
    assert _scaled_bounds({"name": "x", "bounds": [0, 1], "scale": -1.0}) == [-1.0, 0.0]
    assert _scaled_bounds({"name": "collisions", "scale": -1.0}) == [None, 0.0]  # an open end swaps too


def test_report_metrics_read_a_named_statistic_and_a_missing_one_is_an_error():
    from embodied_algos.sweep.config import SweepConfigError
    from embodied_algos.sweep.report import cell_metric, check_metrics_present

    rec = {"status": "ok", "eval": {"metrics": {"peak_ext_force": {"mean": 22.0, "median": 24.6, "p95": 25.2},
                                                "success": {"mean": 0.31}}}}  # fmt: skip
    assert cell_metric(rec, "peak_ext_force") == 22.0 and cell_metric(rec, "peak_ext_force.median") == 24.6
    assert cell_metric(rec, "peak_ext_force.p95") == 25.2 and math.isnan(cell_metric(rec, "success.p95"))
    check_metrics_present([{"name": "success"}, {"name": "peak_ext_force.p95"}], [rec, None])
    check_metrics_present([{"name": "anything"}], [None, {"status": "failed"}])  # nothing finished yet
    for bad in ("peak_ext_force_median", "success.p95"):
        with pytest.raises(SweepConfigError, match=rf"report.metrics: '{bad}' is in no finished cell's evaluation; "
                                                   r"metrics: \['peak_ext_force', 'success'\]"):
            check_metrics_present([{"name": "success"}, {"name": bad}], [rec])


def test_only_selects_cells_by_label_and_seed_and_names_bad_filters():
    cfg = _parse(TINY)
    cells = expand(cfg)
    picked = select_cells(cfg, cells, ["D_target=0.5,1", "seed=1"])
    assert [(c.labels["D_target"], c.seed) for c in picked] == [("0.5", 1), ("1", 1)]
    assert select_cells(cfg, cells, ["D_target=bad"]) == cells[4:]
    with pytest.raises(SweepConfigError, match=r"unknown axis 'D'; allowed: \['D_target', 'seed'\]"):
        select_cells(cfg, cells, ["D=1"])
    with pytest.raises(SweepConfigError, match=r"unknown D_target \['2'\]; allowed: \['0.5', '1', 'bad'\]"):
        select_cells(cfg, cells, ["D_target=2"])
    with pytest.raises(SweepConfigError, match="unknown seed"):
        select_cells(cfg, cells, ["seed=7"])
    with pytest.raises(SweepConfigError, match="expected AXIS=LABEL"):
        select_cells(cfg, cells, ["D_target"])
    with pytest.raises(SweepConfigError, match="twice"):
        select_cells(cfg, cells, ["seed=0", "seed=1"])


def test_extends_takes_the_parents_keys_and_replaces_the_ones_it_sets(tmp_path):
    (tmp_path / "full.yml").write_text(TINY)
    (tmp_path / "quick.yml").write_text("name: tiny_quick\nextends: full.yml\nn_timesteps: 64\n")
    parent, child = load_sweep(tmp_path / "full.yml"), load_sweep(tmp_path / "quick.yml")
    assert child.name == "tiny_quick" and child.parents == [str(tmp_path / "full.yml")]
    assert "extends" not in child.raw and child.raw["grid"] == parent.raw["grid"]
    assert child.paper == parent.paper and child.report == parent.report
    # the same cells as the parent's grid at the child's budget: the ids are those of that config
    at_64 = expand(_parse(TINY.replace("n_timesteps: 128", "n_timesteps: 64")))
    assert [c.cell_id for c in expand(child)] == [c.cell_id for c in at_64]
    assert not {c.cell_id for c in expand(child)} & {c.cell_id for c in expand(parent)}
    # the merged mapping alone rebuilds the cells (what sweep.json stores and the scripts reparse)
    assert [c.cell_id for c in expand(parse_sweep(child.raw))] == [c.cell_id for c in at_64]


def test_extends_errors_name_the_problem(tmp_path):
    (tmp_path / "full.yml").write_text(TINY)
    (tmp_path / "noname.yml").write_text("extends: full.yml\nn_timesteps: 64\n")
    with pytest.raises(SweepConfigError, match="must set its own name"):
        load_sweep(tmp_path / "noname.yml")
    (tmp_path / "missing.yml").write_text("name: m\nextends: nowhere.yml\n")
    with pytest.raises(SweepConfigError, match="nowhere.yml' does not exist"):
        load_sweep(tmp_path / "missing.yml")
    (tmp_path / "a.yml").write_text("name: a\nextends: b.yml\n")
    (tmp_path / "b.yml").write_text("name: b\nextends: a.yml\n")
    with pytest.raises(SweepConfigError, match="makes a cycle"):
        load_sweep(tmp_path / "a.yml")
    with pytest.raises(SweepConfigError, match="load the sweep with load_sweep"):
        _parse("name: x\nextends: full.yml\n")


def test_cell_argv_is_the_cli_command_line():
    cell = expand(_parse(TINY))[0]
    train, ev = cell_argv(cell.config, "LOG", "E.json", run_dir="RUN")
    assert train[:9] == ["train", "--algo", "edpf_bdr", "--env", "embodied_envs/DeckSwarm-v0", "-n", "128", "--seed", "0"]
    assert "D_target:0.5" in train and "num_agents:2" in train and train[-1] == "--no-progress"
    assert ev[-2:] == ["--folder", "RUN"] and "--json" in ev
    sac = {"algo": "residual_sac", "env": "embodied_envs/RJ45InsertionState-v0", "n_timesteps": 100, "seed": 3,
           "env_kwargs": {}, "hyperparams": {"beta": 0.7}, "train_args": [], "eval": {"n_episodes": 5, "seed": 7}}
    train, ev = cell_argv(sac, "LOG", "E.json", run_dir="RUN")
    assert "beta:0.7" in train and "--no-progress" not in train and "--model" in ev
    planner = {**sac, "algo": "planner", "hyperparams": {}}
    train, ev = cell_argv(planner, "LOG", "E.json")
    assert train is None and ev[ev.index("--seed") + 1] == "3007"


def test_a_cells_command_lines_parse_back_to_the_api_calls_it_makes():
    """The recorded train_argv / eval_argv do by hand exactly what the cell's api calls did."""
    from embodied_algos.cli import _build_parser, _zoo_eval, _zoo_train_parser, parse_kv_pairs
    from embodied_algos.sweep.cell import cell_calls, eval_command, train_command

    cell = expand(_parse(TINY))[0]
    train, ev = cell_calls(cell.config, "LOG", "E.json", run_dir="RUN")
    args = _build_parser().parse_args(train_command(train))
    assert (args.algo, args.env, args.n_timesteps, args.seed, args.log_folder, args.conf_file) == (
        train["algo"], train["env"], train["n_timesteps"], train["seed"], train["log_folder"], train["conf_file"])
    assert parse_kv_pairs(args.env_kwargs) == train["env_kwargs"] == {"num_agents": 2, "max_cycles": 80}
    assert parse_kv_pairs(args.hyperparams) == train["hyperparams"] and args.no_progress == (not train["progress"])
    e = _build_parser().parse_args(eval_command(ev))
    assert (e.folder, e.algo, e.env, e.n_episodes, e.seed, e.json, e.stochastic) == (
        ev["run_dir"], ev["algo"], ev["env"], ev["n_episodes"], ev["seed"], ev["out"], ev["stochastic"])
    resumed, _ = cell_calls(cell.config, "LOG", "E.json", resume_from="RUN")
    r = _build_parser().parse_args(train_command(resumed))
    assert (r.resume, r.n_timesteps, r.seed) == ("RUN", 128, None)  # the run's own seed and config

    sac = {"algo": "sac", "env": "embodied_envs/RJ45InsertionState-v0", "n_timesteps": 100, "seed": 3,
           "env_kwargs": {"horizon": 30}, "hyperparams": {"policy_kwargs": "dict(net_arch=[8])", "tau": 0.02},
           "train_args": ["--eval-freq", "50"], "eval": {"n_episodes": 5, "seed": 7, "env_kwargs": {"horizon": 40}}}
    train, ev = cell_calls(sac, "LOG", "E.json", run_dir="RUN")
    z, rest = _zoo_train_parser().parse_known_args(train_command(train)[1:])
    assert rest == train["zoo_args"] == ["--eval-freq", "50"] and (z.seed, z.n_timesteps) == (3, 100)
    assert parse_kv_pairs(z.hyperparams, evaluate=_zoo_eval) == train["hyperparams"]
    assert parse_kv_pairs(z.env_kwargs, evaluate=_zoo_eval) == train["env_kwargs"] and not z.progress
    e = _build_parser().parse_args(eval_command(ev))
    assert (e.model, parse_kv_pairs(e.env_kwargs)) == (ev["model"], ev["env_kwargs"]) == ("best", {"horizon": 40})


def test_train_args_are_rl_zoo_flags_only():
    with pytest.raises(SweepConfigError, match="train_args are rl_zoo3 train flags; 'edpf_bdr' is trained here"):
        expand(_parse(TINY + "train_args: ['--no-progress']\n"))


def test_find_run_dir_tells_concurrent_runs_apart_by_seed(tmp_path):
    from collections import OrderedDict

    env = "embodied_envs/RJ45InsertionState-v0"
    for k, seed in ((1, 7), (2, 8)):  # two runs in one log folder, as rl_zoo3 writes them
        inner = tmp_path / "sac" / f"embodied_envs-RJ45InsertionState-v0_{k}" / "embodied_envs-RJ45InsertionState-v0"
        inner.mkdir(parents=True)
        (inner / "args.yml").write_text(yaml.dump(OrderedDict([("algo", "sac"), ("seed", seed)])))
    assert run_seed(inner.parent) == 8
    assert find_run_dir(tmp_path, "sac", env).name.endswith("_2")  # the newest
    assert find_run_dir(tmp_path, "sac", env, seed=7).name.endswith("_1")
    with pytest.raises(FileNotFoundError, match="with seed 9"):
        find_run_dir(tmp_path, "sac", env, seed=9)


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.glob("*.yml")), ids=lambda p: p.stem)
def test_shipped_experiments_parse(path):
    cfg = load_sweep(path)
    cells = expand(cfg)
    assert cfg.name == path.stem and len(cfg.seeds) >= 3 and cells


# --- a tiny sweep on local Ray ------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def swept(ray_session, tmp_path_factory):
    from embodied_algos.sweep.runner import run_sweep

    root = tmp_path_factory.mktemp("sweep")
    conf = root / "tiny.yml"
    conf.write_text(TINY)
    summary = run_sweep(conf, results_dir=root / "results", progress=False)
    return conf, Path(summary["sweep_dir"]), summary


def _cells(sweep_dir: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in (sweep_dir / "cells").glob("*.json")}


def test_sweep_records_every_cell_and_a_failure_does_not_stop_the_others(swept):
    conf, sweep_dir, summary = swept
    assert (summary["ok"], summary["failed"], summary["skipped"]) == (4, 2, 0)
    manifest = json.loads((sweep_dir / "sweep.json").read_text())
    assert manifest["config_text"] == conf.read_text()
    assert manifest["versions"]["embodied_envs"] == embodied_envs.__version__
    cells = _cells(sweep_dir)
    assert set(cells) == {c["cell_id"] for c in manifest["cells"]}
    for rec in cells.values():
        if rec["labels"]["D_target"] == "bad":
            assert rec["status"] == "failed"
            assert "D_target must be a number >= 0" in rec["error"] and "Traceback" in rec["traceback"]
        else:
            assert rec["status"] == "ok", rec.get("error")
            assert rec["eval"]["n_episodes"] == 2 and "success_rate" in rec["eval"]["metrics"]
            assert rec["timings"]["train_s"] > 0 and rec["curve"]["frames"][-1] == 128
            assert Path(rec["run_dir"]).name == "DeckSwarm-v0_1"
            # what the cell ran on: the checkout's commit (None only outside a git checkout) and the CPU
            assert rec["git_commit"] == manifest["git_commit"]
            in_checkout = (Path(embodied_envs.__file__).resolve().parents[1] / ".git").exists()
            assert len(rec["git_commit"]) == 40 if in_checkout else rec["git_commit"] is None
            assert rec["cpu"]
            assert isinstance(rec["cpu_simd"], list) and set(rec["cpu_simd"]) <= set(SIMD_FLAGS)


def test_dry_run_lists_what_would_train_and_writes_nothing(swept, tmp_path, capsys):
    from embodied_algos.cli import main
    from embodied_algos.sweep.runner import plan_sweep

    conf, sweep_dir, _ = swept
    before = sorted((p.name, p.stat().st_mtime_ns) for p in sweep_dir.rglob("*"))
    plan = plan_sweep(conf, sweep_dir.parent, resume=True)
    assert (len(plan.cells), len(plan.skipped), len(plan.todo)) == (6, 4, 2)
    assert {c.labels["D_target"] for c in plan.todo} == {"bad"}  # failed cells run again
    assert main(["sweep", "--conf-file", str(conf), "--results-dir", str(sweep_dir.parent),
                 "--only", "D_target=1", "--dry-run"]) == 0  # fmt: skip
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out[:-1]] == ["rerun", "rerun"]  # no --resume: ok results replaced
    assert "add --resume" in out[0] and "2 to train, 0 skipped, 2 selected of 6" in out[-1]
    assert "2 finished results would be replaced" in out[-1]
    fresh = plan_sweep(conf, tmp_path, resume=True, only=["seed=1"])
    assert (len(fresh.selected), len(fresh.todo), fresh.previous) == (3, 3, {})
    assert not any(tmp_path.iterdir())  # planning creates no folder
    broken = tmp_path / "results" / "tiny" / "cells"
    broken.mkdir(parents=True)
    (broken / f"{fresh.selected[0].cell_id}.json").write_text("{not json")
    again = plan_sweep(conf, tmp_path / "results", resume=True, only=["seed=1"])
    assert again.previous == {fresh.selected[0].cell_id: "unreadable"} and len(again.todo) == 3
    (broken / f"{fresh.selected[0].cell_id}.json").unlink()
    assert sorted((p.name, p.stat().st_mtime_ns) for p in sweep_dir.rglob("*")) == before


def test_report_tables_match_the_json(swept):
    from embodied_algos.sweep.report import write_report

    _, sweep_dir, _ = swept
    text = write_report(sweep_dir).read_text()
    for png in ("success_rate.png", "cumulative_reward_mean.png", "curve_D_current.png"):
        assert (sweep_dir / png).stat().st_size > 1000 and f"]({png})" in text
    rows = {}
    for line in text.splitlines():
        parts = [p.strip() for p in line.strip("|").split("|")]
        if line.startswith("| ") and parts[0] in ("0.5", "1", "bad"):
            rows[parts[0]] = parts
    cells = _cells(sweep_dir)
    for label in ("0.5", "1"):
        for col, (name, scale) in ((3, ("success_rate", 100)), (5, ("cumulative_reward_mean", 1))):
            values = [r["eval"]["metrics"][name]["mean"] * scale for r in cells.values()
                      if r["labels"]["D_target"] == label]  # fmt: skip
            ci = confidence_interval(np.array(values))
            assert rows[label][col] == f"{ci['mean']:.2f} ± {(ci['ci95_high'] - ci['ci95_low']) / 2:.2f}"
        assert rows[label][2] == "2"
    assert rows["1"][4] == "50.00" and rows["0.5"][4] == "–"  # the paper's column
    assert rows["bad"][2] == "0" and "D_target must be a number >= 0" in text  # failed cells listed
    tables = (sweep_dir / "tables.md").read_text()  # what the docs embed: the same tables, nothing else
    assert tables.splitlines()[0] in text and all(line in text for line in tables.splitlines())
    assert "# Sweep" not in tables and "![" not in tables


def test_cells_table_lists_every_finished_cell_with_its_json_values(swept):
    from embodied_algos.sweep.report import cells_markdown, summarize, write_report

    _, sweep_dir, _ = swept
    text = write_report(sweep_dir).read_text()
    table = (sweep_dir / "cells.md").read_text()
    assert table == cells_markdown(summarize(sweep_dir)) and all(line in text for line in table.splitlines())
    head, _, *lines = table.splitlines()
    names = [h.strip() for h in head.strip("|").split("|")]
    assert names[:5] == ["cell", "D_target", "seed", "status", "train (min)"] and "D_current (training, last)" in names
    rows = {r[0].strip("`"): dict(zip(names, r)) for r in ([p.strip() for p in line.strip("|").split("|")] for line in lines)}
    cells = _cells(sweep_dir)
    assert set(rows) == set(cells)  # 4 ok + 2 failed; a cell not run would have no row
    for cell_id, rec in cells.items():
        row = rows[cell_id]
        assert row["seed"] == str(rec["config"]["seed"]) and row["status"] == rec["status"]
        if rec["status"] == "failed":
            assert row["success (%)"] == "–" and row["train (min)"] == "–"
            continue
        assert row["success (%)"] == f"{rec['eval']['metrics']['success_rate']['mean'] * 100:.2f}"
        assert row["train (min)"] == f"{rec['timings']['train_s'] / 60:.1f}"
        d_current = [v for v in rec["curve"]["D_current"] if v == v][-1]  # the last non-NaN value
        assert row["D_current (training, last)"] == f"{d_current:.2f}"


def test_resume_skips_finished_cells_and_reruns_a_deleted_one(swept):
    from embodied_algos.sweep.runner import run_sweep

    conf, sweep_dir, _ = swept
    before = _cells(sweep_dir)
    again = run_sweep(conf, results_dir=sweep_dir.parent, resume=True, progress=False)
    assert (again["skipped"], again["ok"], again["failed"]) == (4, 0, 2)  # only the failed cells reran
    ok_ids = sorted(k for k, r in before.items() if r["status"] == "ok")
    (sweep_dir / "cells" / f"{ok_ids[0]}.json").unlink()
    again = run_sweep(conf, results_dir=sweep_dir.parent, resume=True, progress=False)
    assert (again["skipped"], again["ok"], again["failed"]) == (3, 1, 2)
    after = _cells(sweep_dir)
    assert after[ok_ids[0]]["status"] == "ok"
    assert after[ok_ids[0]]["timings"] != before[ok_ids[0]]["timings"]  # it ran again
    for k in ok_ids[1:]:
        assert after[k] == before[k]  # untouched
    # --only runs just the matching cells: here the two failing ones, without --resume
    part = run_sweep(conf, results_dir=sweep_dir.parent, only=["D_target=bad"], progress=False)
    assert (part["selected"], part["ok"], part["failed"], part["skipped"]) == (2, 0, 2, 0)
    assert {k: r for k, r in _cells(sweep_dir).items() if r["status"] == "ok"} == {
        k: r for k, r in after.items() if r["status"] == "ok"
    }
    assert json.loads((sweep_dir / "sweep.json").read_text())["run"]["only"] == ["D_target=bad"]


def test_reevaluation_with_sampled_actions_is_a_sweep_of_its_own(swept, tmp_path):
    import importlib.util

    from embodied_algos.sweep.report import summarize, tables_markdown

    path = Path(__file__).resolve().parents[1] / "scripts" / "deck" / "reevaluate.py"
    spec = importlib.util.spec_from_file_location("reevaluate", path)
    reevaluate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reevaluate)
    _, sweep_dir, _ = swept
    out = tmp_path / "tiny_sampled"
    assert reevaluate.main(["--sweep", str(sweep_dir), "--out", str(out)]) == 0
    original = _cells(sweep_dir)
    cells = _cells(out)
    assert set(cells) == {k for k, r in original.items() if r["status"] == "ok"}
    for k, r in cells.items():
        assert r["eval"]["stochastic"] is True and r["eval_argv"][-1] == "--stochastic"
        # the call it made (api.evaluate, not the command line) is the cell's own, sampling
        assert r["eval_call"] == {**original[k]["eval_call"], "stochastic": True, "out": r["eval_call"]["out"]}
        assert r["eval"]["seed"] == original[k]["eval"]["seed"] and r["reevaluated_from"].endswith(f"{k}.json")
    assert json.loads((out / "sweep.json").read_text())["name"] == "tiny_sampled"
    assert (out / "tables.md").read_text() == tables_markdown(summarize(out))
    # --resume re-evaluates only the cells OUT lacks, or holds from an earlier run of the cell
    gone, retrained = sorted(cells)[:2]
    (out / "cells" / f"{gone}.json").unlink()
    stale = {**cells[retrained], "timings": {**cells[retrained]["timings"], "finished": "earlier"}}
    (out / "cells" / f"{retrained}.json").write_text(json.dumps(stale))
    stamps = {k: (out / "cells" / f"{k}.json").stat().st_mtime_ns for k in cells if k not in (gone, retrained)}
    assert len(stamps) == 2  # the other ok cells, which --resume must leave alone
    assert reevaluate.main(["--sweep", str(sweep_dir), "--out", str(out), "--resume"]) == 0
    assert _cells(out) == cells
    assert {k: (out / "cells" / f"{k}.json").stat().st_mtime_ns for k in stamps} == stamps


def test_local_run_dir_finds_a_moved_sweeps_run(tmp_path):
    from embodied_algos.sweep.cell import local_run_dir

    moved = tmp_path / "copy" / "runs" / "abc" / "edpf_bdr" / "DeckSwarm-v0_1"
    moved.mkdir(parents=True)
    assert local_run_dir(tmp_path / "copy", "/elsewhere/results/s/runs/abc/edpf_bdr/DeckSwarm-v0_1") == moved
    assert local_run_dir(tmp_path / "other", str(moved)) == moved  # still where it ran
    with pytest.raises(FileNotFoundError, match="does not exist"):
        local_run_dir(tmp_path, "/nowhere/run")


def test_training_curves_join_the_iterations_where_episodes_ended(tmp_path):
    from embodied_algos.sweep.report import _mean_curve

    nan = float("nan")
    (tmp_path / "cells").mkdir()
    curves = {"a": [nan, 0.2, nan, nan, 0.4], "b": [nan, 0.4, nan, nan, nan]}
    for cell_id, success in curves.items():
        record = {"status": "ok", "curve": {"frames": [10, 20, 30, 40, 50], "success_rate": success}}
        (tmp_path / "cells" / f"{cell_id}.json").write_text(json.dumps(record))
    x, y = _mean_curve(tmp_path, {"cells": ["a", "b"]}, "success_rate")
    assert x.tolist() == [20, 50] and np.allclose(y, [0.3, 0.4])  # a line, not isolated points between NaNs
    record = {"status": "ok", "curve": {"frames": [10], "success_rate": [nan]}}
    (tmp_path / "cells" / "c.json").write_text(json.dumps(record))
    assert _mean_curve(tmp_path, {"cells": ["c"]}, "success_rate") is None  # no episode ended: no line


def test_an_interrupted_deck_cell_resumes_from_its_checkpoint_to_the_uninterrupted_result(tmp_path, capsys):
    from embodied_algos.cli import main
    from embodied_algos.sweep.cell import resumable_run, run_cell
    from embodied_algos.sweep.runner import describe_plan, plan_sweep

    conf = tmp_path / "tiny.yml"
    conf.write_text(TINY)
    cell = next(c for c in expand(load_sweep(conf)) if c.labels["D_target"] == "1" and c.seed == 0)
    full = run_cell(cell.to_dict(), tmp_path / "full")
    assert full["status"] == "ok", full.get("error")

    # A cell killed after its first iteration leaves its run folder with a checkpoint at 64 frames.
    runs = tmp_path / "results" / "tiny" / "runs"
    folder = runs / cell.cell_id
    train, _ = cell_argv({**cell.config, "n_timesteps": 64}, folder, folder / "eval.json")
    assert main(train) == 0
    assert resumable_run(folder, {**cell.config, "seed": 1}) is None  # another seed's run is not this cell's
    plan = plan_sweep(conf, tmp_path / "results", resume=True, only=["D_target=1", "seed=0"])
    assert plan.partial[cell.cell_id]["frames"] == 64
    line = describe_plan(plan).splitlines()[0]
    assert line.startswith(f"resume {cell.cell_id}") and "64 frames" in line
    assert not plan_sweep(conf, tmp_path / "results", only=["D_target=1", "seed=0"]).partial  # only with resume

    resumed = run_cell(cell.to_dict(), runs, resume=True)
    assert resumed["status"] == "ok", resumed.get("error")
    assert resumed["resumed"]["frames"] == 64 and "--resume" in resumed["train_argv"]
    assert resumed["eval"]["metrics"] == full["eval"]["metrics"]
    same = [json.dumps({k: v for k, v in r["curve"].items() if k != "time_s"}, sort_keys=True) for r in (resumed, full)]
    assert same[0] == same[1]  # as text: NaN (no episode ended yet) equals NaN there
    assert resumed["timings"]["train_s"] > resumed["resumed"]["train_s"] > 0
    capsys.readouterr()

    # Without resume the same folder starts over; an unreadable checkpoint is no run to resume.
    (find_run_dir(folder, "edpf_bdr") / "checkpoint.pt").write_bytes(b"not a checkpoint")
    assert resumable_run(folder, cell.config) is None
