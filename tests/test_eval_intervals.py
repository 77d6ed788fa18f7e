"""Evaluation intervals stay inside what a metric can be: a count's never goes below 0."""

from __future__ import annotations

import numpy as np
import pytest

from embodied_algos import api
from embodied_algos.evaluation import EVAL_METRICS, METRIC_RANGES, confidence_interval
from embodied_algos.residual_sac import evaluation as insertion_eval

#: per-episode collisions like the ones `embodied eval` once summarised as "7.880 (95% CI -3.203 ..)"
SPREAD_COUNTS = np.array([0, 0, 0, 0, 39.4])


def test_count_interval_is_clipped_at_zero_and_the_upper_bound_kept():
    raw = confidence_interval(SPREAD_COUNTS)
    assert raw["ci95_low"] < 0  # the symmetric t interval reaches below any possible mean
    clipped = confidence_interval(SPREAD_COUNTS, 0.95, *METRIC_RANGES["collisions"])
    assert clipped["ci95_low"] == 0.0
    assert clipped["ci95_high"] == pytest.approx(raw["ci95_high"])
    assert (clipped["mean"], clipped["std"], clipped["n"]) == (raw["mean"], raw["std"], raw["n"])
    rate = confidence_interval(np.array([0.0, 1.0, 1.0]), 0.95, 0.0, 1.0)
    assert (rate["ci95_low"], rate["ci95_high"]) == (0.0, 1.0)


def test_every_reported_metric_has_its_range():
    assert set(METRIC_RANGES) == set(EVAL_METRICS)
    for name in EVAL_METRICS:
        if name.startswith(("collisions", "requests_")):
            assert METRIC_RANGES[name] == (0.0, None), name
    assert set(insertion_eval.METRIC_RANGES) == set(insertion_eval.EPISODE_METRICS)
    assert insertion_eval.METRIC_RANGES["peak_force"][0] == 0.0


def test_summary_line_names_the_interval_and_says_when_it_was_clipped():
    metrics = {
        "success_rate": confidence_interval(np.array([0.0, 1.0, 1.0]), 0.95, 0.0, 1.0),
        "cumulative_reward_mean": confidence_interval(np.array([-3.0, 2.0, 5.0])),
        "collisions": confidence_interval(SPREAD_COUNTS, 0.95, 0.0, None),
    }
    success, reward, collisions = api.summary_lines({"metrics": metrics})
    assert success.endswith("n=3, t, clipped at 0 and 1)")
    assert reward.endswith("n=3, t)") and "-8.706" in reward  # a reward may be negative
    assert "(95% CI 0.000 .. " in collisions and collisions.endswith("t, clipped at 0)")
    wilson = {"mean": 0.5, "std": 0.5, "ci95_low": 0.0, "ci95_high": 1.0, "n": 4,
              "wilson95_low": 0.15, "wilson95_high": 0.85}  # fmt: skip
    plain = {"mean": 1.0, "std": 0.0, "ci95_low": 1.0, "ci95_high": 1.0, "n": 4}
    lines = api.summary_lines({"metrics": {"success": wilson, "return": plain, "mean_q": plain, "peak_force": plain}})
    assert lines[0].endswith("(95% CI 0.150 .. 0.850, n=4, Wilson)") and lines[1].endswith("n=4, t)")


def test_an_evaluation_on_a_reused_env_equals_one_on_a_fresh_env():
    """``evaluate_deck(env=...)`` on an env that has run other episodes (and a trained-looking
    policy's worth of collisions) gives exactly the fresh env's result for the same seed."""
    import torch

    from embodied_algos.evaluation import evaluate_deck
    from embodied_envs.deck.heuristic import HeuristicPolicy
    from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv

    kwargs = {"num_agents": 4, "max_cycles": 120, "disturbance": "obstacles"}

    def heuristic(env):  # a fresh policy stream for every evaluation: only the env is reused
        policy = HeuristicPolicy(env.core, jitter=0.3, seed=5)
        return lambda td: torch.as_tensor(policy())

    env = DeckSwarmTorchEnv(num_envs=3, seed=1, **kwargs)
    evaluate_deck(heuristic(env), kwargs, n_episodes=5, seed=777, env=env)  # other episodes first
    reused = evaluate_deck(heuristic(env), kwargs, n_episodes=3, seed=123, env=env)
    env = DeckSwarmTorchEnv(num_envs=3, seed=123, **kwargs)
    fresh = evaluate_deck(heuristic(env), kwargs, n_episodes=3, seed=123, env=env)
    assert reused["episodes"] == fresh["episodes"]
    totals = {k: sum(e[k] for e in fresh["episodes"]) for k in ("collisions", "requests_delivered")}
    assert totals["collisions"] > 0 and totals["requests_delivered"] > 0, totals  # a contested, busy run
