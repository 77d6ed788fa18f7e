"""scripts/insertion/trace_episode.py on a real (untrained) SAC run folder."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import gymnasium as gym
from stable_baselines3 import SAC

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "insertion" / "trace_episode.py"
ENV_ID = "embodied_envs/RJ45InsertionState-v0"


def test_trace_records_every_step_and_its_return(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("trace_episode", SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    env = gym.make(ENV_ID)
    SAC("MultiInputPolicy", env, learning_starts=0, seed=0, device="cpu").save(tmp_path / "run" / "best_model.zip")
    env.close()
    out = tmp_path / "trace.json"
    script.main(["--env", ENV_ID, "--algo", "sac", "--run", str(tmp_path / "run"), "--every", "50",
                 "--json", str(out)])  # fmt: skip
    trace = json.loads(out.read_text())
    steps = trace["steps"]
    # the horizon, unless it succeeded or the arm stopped (force reflex, a joint limit)
    assert len(steps) == 200 or steps[-1]["success"] or steps[-1]["stop_reason"]
    assert all(s["stop_reason"] is None for s in steps[:-1])
    assert [s["step"] for s in steps] == list(range(len(steps)))
    assert abs(trace["return"] - sum(s["reward"] for s in steps)) < 1e-9
    assert {s["case"] for s in steps[:-1]} <= {"approach", "jam", "insert", "success"}
    assert steps[-1]["case"] in {"approach", "jam", "insert", "success", steps[-1]["stop_reason"]}
    assert all({"l_x_mm", "l_y_mm", "l_z_mm", "inside", "force"} <= set(s) for s in steps)
    assert f"return {trace['return']:.2f}" in capsys.readouterr().out
