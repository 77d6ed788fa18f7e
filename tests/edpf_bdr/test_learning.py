"""A short real training: EDPF-BDR must learn well beyond the random policy (2 robots, carrier)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodied_algos.cli import ZOO_CONFIGS
from embodied_algos.edpf_bdr.config import build_config
from embodied_algos.edpf_bdr.trainer import GROUP, EDPFTrainer
from embodied_algos.evaluation import evaluate_deck
from embodied_envs.registration import DECK_ENV_ID

FRAMES = 40 * 64 * 32  # 40 iterations, ~82k frames: a couple of minutes on 2 cores


@pytest.mark.slow
def test_edpf_bdr_learns_beyond_random(tmp_path):
    cfg = build_config(ZOO_CONFIGS / "edpf_bdr.yml", DECK_ENV_ID, {"D_target": 2.0},
                       {"num_agents": 2}, FRAMES)  # fmt: skip
    trainer = EDPFTrainer(cfg, seed=0, log_dir=tmp_path, progress=False, tensorboard=False)
    trainer.train()
    env_kwargs = {**cfg.env_kwargs, "frame_stack": cfg.frame_stack}
    agent, lam = trainer.agent, trainer.lam
    gen = torch.Generator().manual_seed(0)

    def trained(td):
        o = td[GROUP]
        return agent.act(o["observation", "view"], o["observation", "proprio"], o["action_mask"], lam,
                         generator=gen)[0]  # fmt: skip

    def random_valid(td):
        mask = td[GROUP, "action_mask"].float()
        return torch.multinomial(mask.reshape(-1, mask.shape[-1]), 1, generator=gen).reshape(mask.shape[:-1])

    ours = evaluate_deck(trained, env_kwargs, n_episodes=16, seed=123)["metrics"]["success_rate"]["mean"]
    rand = evaluate_deck(random_valid, env_kwargs, n_episodes=16, seed=123)["metrics"]["success_rate"]["mean"]
    print(f"success after {FRAMES} frames: trained {ours:.3f}, random {rand:.3f}")
    assert np.isfinite(ours) and np.isfinite(rand)
    # measured on the corrected deck (carrier, value normalisation): trained 0.254, random 0.039;
    # before the fixes a leaking deck let a policy that learned nothing pass a 0.1 margin
    assert ours > rand + 0.15, f"trained {ours:.3f} vs random {rand:.3f}"
