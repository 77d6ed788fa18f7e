"""LearningCurve: a training clock that excludes evaluations, paired evaluation seeds, and the
BenchMARL callback that ends a baseline on its wall-clock budget."""

from __future__ import annotations

import json
import time

import pytest

from embodied_algos.benchmarl_baselines import find_checkpoint, read_run_config, train_baseline
from embodied_algos.evaluation import random_valid_policy
from embodied_algos.learning_curve import BenchMARLCurveCallback, LearningCurve
from embodied_envs.integrations.benchmarl import DeckSwarmTask

ENV_KWARGS = {"num_agents": 2, "max_cycles": 50, "request_window": [10, 20], "request_lead": [0, 5]}


def test_the_clock_excludes_evaluations_and_points_follow_the_schedule(tmp_path):
    out = tmp_path / "curve.json"
    curve = LearningCurve(ENV_KWARGS, budget_s=0.6, eval_every_s=0.2, eval_episodes=3, out=str(out),
                          meta={"algo": "random"})  # fmt: skip
    curve.start()
    added = []
    while not curve.spent:
        time.sleep(0.05)  # "training"
        added.append(curve.step(100 * len(added), lambda mode: random_valid_policy()))
    assert 3 <= len(curve.points) <= 4 and added.count(True) == len(curve.points)
    minutes = [p["minutes"] for p in curve.points]
    assert minutes == sorted(minutes)
    # evaluations take far longer than the 0.05 s of training between steps; the clock does not
    # count them, so the points sit on the 0.2 s schedule
    for k, m in enumerate(minutes[:3]):
        assert 0.2 * (k + 1) <= m * 60 < 0.2 * (k + 1) + 0.1, (k, m * 60)
    for p in curve.points:  # sleeping costs no CPU: the CPU clock stays far behind the wall clock
        assert 0.0 <= p["cpu_minutes"] < 0.5 * p["minutes"]
        assert set(p["sampled"]) == set(p["greedy"]) == {"success_rate", "cumulative_reward_mean", "collisions"}
    summary = curve.summary()
    assert summary["sampled"]["final_success"] == curve.points[-1]["sampled"]["success_rate"]
    written = json.loads(out.read_text())  # rewritten after every point: a stopped run keeps its curve
    assert written["algo"] == "random" and written["finished"] is False
    assert len(written["curve"]) == len(curve.points)


def test_points_of_two_runs_face_the_same_episodes():
    """Evaluation k uses seed eval_seed + k in every run: the same policy scores the same."""
    a = LearningCurve(ENV_KWARGS, budget_s=10, eval_every_s=1, eval_episodes=3, modes=("sampled",))
    b = LearningCurve(ENV_KWARGS, budget_s=10, eval_every_s=1, eval_episodes=3, modes=("sampled",))
    for curve in (a, b):
        for k in range(2):
            curve.step(k, lambda mode: random_valid_policy(7), force=True)
    assert [p["sampled"] for p in a.points] == [p["sampled"] for p in b.points]
    assert a.points[0]["sampled"] != a.points[1]["sampled"]  # different seeds, different episodes


def test_time_to_finds_the_first_point_reaching_the_level():
    curve = LearningCurve(ENV_KWARGS, budget_s=10, eval_every_s=1, modes=("sampled",))
    for frames, minutes, s in ((10, 1.0, 0.5), (20, 2.0, 0.92), (30, 3.0, 0.96), (40, 4.0, 0.91)):
        curve.points.append({"frames": frames, "minutes": minutes, "sampled": {"success_rate": {"mean": s}}})
    assert curve.time_to(0.90) == {"minutes": 2.0, "cpu_minutes": None, "frames": 20}
    assert curve.time_to(0.95) == {"minutes": 3.0, "cpu_minutes": None, "frames": 30}
    assert curve.time_to(0.99) is None


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="allowed: sampled, greedy"):
        LearningCurve(ENV_KWARGS, 1, 1, modes=("mean",))
    with pytest.raises(ValueError, match="budget_s"):
        LearningCurve(ENV_KWARGS, 0, 1)


def test_a_baseline_stops_on_its_budget_with_a_checkpoint(tmp_path):
    tiny = {"on_policy_collected_frames_per_batch": 500, "on_policy_n_envs_per_worker": 10,
            "on_policy_n_minibatch_iters": 1, "on_policy_minibatch_size": 250}  # fmt: skip
    task_kwargs = dict(DeckSwarmTask.CARRIER.get_task(config=dict(ENV_KWARGS)).config)  # what MAPPO sees
    curve = LearningCurve(task_kwargs, budget_s=1e-3, eval_every_s=1e-3,
                          eval_episodes=2, modes=("greedy",))  # fmt: skip
    run = train_baseline("mappo", ENV_KWARGS, n_timesteps=10**6, seed=0, log_dir=tmp_path / "mappo",
                         hyperparams=tiny, progress=False, callbacks=[BenchMARLCurveCallback(curve, "mappo")])  # fmt: skip
    cfg = read_run_config(run)
    assert cfg["status"] == "budget_spent" and cfg["frames"] == 500  # stopped after the first iteration
    assert find_checkpoint(run).name == "checkpoint_500.pt"
    assert len(curve.points) == 1 and curve.points[0]["frames"] == 500
