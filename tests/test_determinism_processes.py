"""scripts/determinism_check.py: two processes with the same seed train the same EDPF-BDR / ResidualSAC run."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "determinism_check.py"


def _script():
    spec = importlib.util.spec_from_file_location("determinism_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("algo", "steps", "logged"), [("edpf_bdr", 2048, 1), ("residual_sac", 1200, 6)])
def test_two_processes_with_one_seed_train_identical_runs(tmp_path, algo, steps, logged):
    # residual_sac: learning starts at 1,000 steps, so 1,200 steps are 200 updates of SAC (at least 6
    # episodes of at most 200 steps; more when the arm's force reflex or joint limits stop some)
    out = tmp_path / f"{algo}.json"
    assert _script().main(["--algo", algo, "--steps", str(steps), "--variants", "default,default_again",
                           "--out", str(out)]) == 0  # fmt: skip
    result = json.loads(out.read_text())
    again = result["runs"]["default_again"]
    assert (again["episodes"] == logged if algo == "edpf_bdr" else again["episodes"] >= logged)
    assert again["max_abs_param_diff_vs_default"] == 0.0
    assert again["same_log_as_default"] and again["first_different_row"] is None
    assert result["algo"] == algo and isinstance(result["cpu_simd"], list)


def test_an_unknown_variant_is_named_with_the_allowed_ones(capsys):
    with pytest.raises(SystemExit):
        _script().main(["--algo", "edpf_bdr", "--variants", "default,avx9"])
    err = capsys.readouterr().err
    assert "avx9" in err and "onednn_avx2" in err
