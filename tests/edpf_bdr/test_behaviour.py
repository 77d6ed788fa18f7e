"""Behaviour analysis of a trained swarm: counts that add up, divergences against hand cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodied_algos.edpf_bdr.behaviour import (
    behaviour_summary,
    behaviour_table,
    js_divergence,
    mean_pairwise_js,
    policy_distances,
    record_behaviour,
)
from embodied_algos.edpf_bdr.config import EDPFConfig
from embodied_algos.edpf_bdr.trainer import EDPFTrainer

TINY = dict(num_envs=4, rollout_len=8, n_epochs=1, minibatch_size=16, diversity_batch=8, lstm_hidden=16,
            feature_dim=16, shared_hidden=32, critic_hidden=32, env_kwargs={"num_agents": 3, "max_cycles": 15, "request_window": (5, 10), "request_lead": (0, 2)})  # fmt: skip


def test_js_divergence_hand_cases():
    assert js_divergence([1, 0], [1, 0]) == 0.0
    assert js_divergence([1, 0], [0, 1]) == pytest.approx(1.0)
    # p = (1/2, 1/2), q = (1, 0): m = (3/4, 1/4); JS = 1/2 [1/2 log2(2/3) + 1/2 log2 2] + 1/2 log2(4/3)
    expected = 0.5 * (0.5 * np.log2(0.5 / 0.75) + 0.5 * np.log2(0.5 / 0.25)) + 0.5 * np.log2(1 / 0.75)
    assert js_divergence([2, 2], [3, 0]) == pytest.approx(expected)
    assert np.isnan(js_divergence([0, 0], [1, 0]))  # a robot that never did it: no distribution
    assert mean_pairwise_js(np.array([[1, 0], [1, 0], [0, 1]])) == pytest.approx(2 / 3)


def test_policy_distances_are_zero_for_identical_robots_and_lambda_zero_fuses_them():
    torch.manual_seed(0)
    same = torch.randn(50, 1, 8).expand(50, 3, 8)
    mask = torch.rand(50, 8) > 0.3
    mask[:, 0] = True
    pool = {"shared": torch.randn(50, 8), "indep": same, "mask": mask, "lam": torch.tensor(1.0)}
    d = policy_distances(pool)
    assert d["tv_indep"] == pytest.approx(0.0, abs=1e-6) and d["tv_final"] == pytest.approx(0.0, abs=1e-6)
    pool = {**pool, "indep": torch.randn(50, 3, 8), "lam": torch.tensor(0.0)}
    d = policy_distances(pool)
    assert d["tv_indep"] > 0.05 and d["tv_final"] == pytest.approx(0.0, abs=1e-6)  # λ = 0: π_final = π_shared


def test_record_behaviour_counts_add_up(tmp_path):
    trainer = EDPFTrainer(EDPFConfig(**TINY), seed=0, log_dir=tmp_path / "run", progress=False, tensorboard=False)
    trainer.train(n_timesteps=64)
    trainer.save()
    rec = record_behaviour(tmp_path / "run", n_episodes=5, seed=7)
    n, steps = 3, 5 * 15
    assert rec.episodes == 5 and rec.steps == steps
    assert (rec.actions.sum(axis=1) == steps).all() and (rec.occupancy.sum(axis=(1, 2)) == steps).all()
    assert (rec.carrying_steps <= steps).all()
    assert rec.logits_pool["indep"].shape[1:] == (n, 8)
    again = record_behaviour(tmp_path / "run", n_episodes=5, seed=7)  # seeded: the same episodes
    assert (again.actions == rec.actions).all() and (again.occupancy == rec.occupancy).all()
    s = behaviour_summary(rec)
    assert len(s["robots"]) == n
    for r in s["robots"]:
        assert sum(r["actions"].values()) == pytest.approx(1.0)
        assert r["loads"] == sum(r["loads_at"]) and r["unloads"] == sum(r["unloads_at"])
    table = behaviour_table({"variants": {"x": [s, s]}})
    assert table.splitlines()[2].startswith("| x | 2 | ") and f"| {s['tv_final']:.3f} ± 0.000 |" in table
