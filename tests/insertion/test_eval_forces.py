"""Evaluation JSON and results table: reflex-stop rate and peak force median / p95 (issue 39)."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from embodied_algos.evaluation import quantiles
from embodied_algos.residual_sac.evaluation import evaluate_insertion

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location(
    "results_table", ROOT / "scripts" / "insertion" / "results_table.py"
)
results_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(results_table)


def test_quantiles_drop_nans():
    q = quantiles(np.array([1.0, 2.0, 3.0, np.nan, 100.0]))
    assert q["median"] == pytest.approx(2.5) and q["p95"] == pytest.approx(
        np.percentile([1, 2, 3, 100], 95)
    )
    assert np.isnan(quantiles(np.array([np.nan]))["median"])


@pytest.mark.parametrize("limit, reflexes", [((1.0, 1.0, 30.0), True), ("default", False)])
def test_eval_json_has_reflex_rate_and_peak_force_quantiles(tmp_path, limit, reflexes):
    env_id = "embodied_envs/RJ45InsertionState-v0"
    out = tmp_path / "evals" / "RJ45InsertionState-v0__planner__2eps.json"
    # a 1 N lateral limit: the approach already trips it; the default: clean insertions
    res = evaluate_insertion("planner", env_id, {"pose_noise": [0.0, 0.0], "grasp_noise": 0.0, "force_limit": limit},
                             n_episodes=2, seed=0, algo="planner", out=out, progress=False)  # fmt: skip
    m = res["metrics"]
    expected = [1.0, 1.0, 30.0] if reflexes else [20.0, 20.0, 30.0, 25.0, 25.0, 25.0]
    assert res["force_limit"] == expected
    for e in res["episodes"]:
        assert e["reflex"] == float(reflexes) == float(e["stop_reason"] == "reflex")
        assert e["success"] == float(not reflexes)  # a reflex stop is never a success
        assert 0.0 < e["peak_ext_force"] <= e["peak_force"] + 1e-9  # filtered <= raw peak
    assert m["reflex"]["mean"] == float(reflexes)
    assert res["stops"] == ({"reflex": 2} if reflexes else {})
    peaks = [e["peak_ext_force"] for e in res["episodes"]]
    assert m["peak_ext_force"]["median"] == pytest.approx(np.median(peaks))
    assert m["peak_ext_force"]["p95"] == pytest.approx(np.percentile(peaks, 95))
    table = results_table.eval_table(out.parent)
    head, rule, row = table.splitlines()
    assert "reflex stops" in head and "peak force median / p95" in head
    assert row.count("|") == head.count("|") == rule.count("|")
    assert f"{100 * m['reflex']['mean']:.1f} %" in row
    assert f"{m['peak_ext_force']['median']:.0f} / {m['peak_ext_force']['p95']:.0f} N |" in row
    # an evaluation from before the limit gets "no limit" and its raw peaks, only on request
    old = json.loads(out.read_text())
    old.pop("force_limit")
    for k in ("reflex", "peak_ext_force"):
        old["metrics"].pop(k)
    for k in ("median", "p95"):
        old["metrics"]["peak_force"].pop(k)
    unl = tmp_path / "old" / "RJ45InsertionState-v0__sac__3eps.json"
    unl.parent.mkdir()
    unl.write_text(json.dumps(old))
    assert "reflex" not in results_table.eval_table(unl.parent)
    row = results_table.eval_table(unl.parent, force_columns=True).splitlines()[2]
    assert "— (no limit)" in row and "N (raw) |" in row
