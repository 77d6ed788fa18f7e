"""BenchMARL's MAPPO, QMIX and IPPO on the deck: train, restore, evaluate through evaluate_deck."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from embodied_algos.benchmarl_baselines import (
    ACTOR_CELLS,
    BASELINE_ALGOS,
    CRITIC_CELLS,
    BenchMARLDeckPolicy,
    IterationTimer,
    allowed_hyperparams,
    build_configs,
    find_checkpoint,
    load_baseline_policy,
    make_eval_env_kwargs,
    train_baseline,
)
from embodied_algos.evaluation import EVAL_METRICS, evaluate_deck
from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv

#: short episodes whose requests fit in them (the default windows need >= 40 steps)
ENV_KWARGS = {"num_agents": 2, "max_cycles": 50, "request_window": [10, 20], "request_lead": [0, 5]}
FRAMES = 2_000
#: 4 iterations of 500 frames (10 decks x 50 steps); small replay memory for QMIX
TINY = {
    "on_policy_collected_frames_per_batch": 500,
    "on_policy_n_envs_per_worker": 10,
    "on_policy_n_minibatch_iters": 2,
    "on_policy_minibatch_size": 250,
    "off_policy_collected_frames_per_batch": 500,
    "off_policy_n_envs_per_worker": 10,
    "off_policy_n_optimizer_steps": 16,
    "off_policy_train_batch_size": 64,
    "off_policy_memory_size": 5_000,
}


@pytest.fixture(scope="module", params=BASELINE_ALGOS)
def trained(request, tmp_path_factory) -> tuple[str, Path, IterationTimer]:
    algo = request.param
    timer = IterationTimer()  # also proves a callback survives BenchMARL's pickled config
    run = train_baseline(
        algo, ENV_KWARGS, n_timesteps=FRAMES, seed=0,
        log_dir=tmp_path_factory.mktemp(algo), hyperparams={**TINY, "lr": 1e-3}, progress=False,
        callbacks=[timer],
    )  # fmt: skip
    return algo, run, timer


def test_training_writes_the_run_folder(trained):
    algo, run, timer = trained
    assert timer.frames == [500, 1000, 1500, 2000]  # one stamp per iteration
    assert timer.times == sorted(timer.times) and timer.frames_per_second(skip=1) > 0
    with pytest.raises(ValueError, match="skip"):
        timer.frames_per_second(skip=4)
    cfg = json.loads((run / "config.json").read_text())
    assert (cfg["algo"], cfg["seed"], cfg["status"]) == (algo, 0, "done")
    assert cfg["frames"] == FRAMES and cfg["iterations"] == FRAMES // 500
    assert cfg["env_kwargs"] == ENV_KWARGS
    assert cfg["task_config"]["num_agents"] == 2 and cfg["task_config"]["layout"] == "carrier"
    exp = cfg["hyperparams"]["experiment"]
    assert exp["lr"] == 1e-3 and exp["max_n_frames"] == FRAMES  # override and budget resolved
    assert exp["off_policy_memory_size"] == 5_000 and exp["sampling_device"] == "cpu"
    assert exp["loggers"] == ["csv"] and exp["save_folder"] == str(run)
    assert cfg["hyperparams"]["actor_model"]["num_cells"] == ACTOR_CELLS
    if algo == "qmix":
        assert cfg["hyperparams"]["algorithm"]["mixing_embed_dim"] == 32
        assert cfg["hyperparams"]["critic_model"] is None
    else:
        assert cfg["hyperparams"]["algorithm"]["entropy_coef"] == 0.01
        assert cfg["hyperparams"]["critic_model"]["num_cells"] == CRITIC_CELLS
    assert find_checkpoint(run).is_file()
    # BenchMARL's CSV logger ran and logged the task's episode metrics
    scalars = next((run / cfg["benchmarl_folder"]).glob("*/scalars"))
    assert (scalars / "collection_deck_success_rate.csv").is_file()
    assert make_eval_env_kwargs(run) == {
        **cfg["task_config"], "flat_observation": True, "structured_observation": False,
    }  # fmt: skip


def test_loaded_policy_is_the_trained_one(trained):
    algo, run, _ = trained
    policy = load_baseline_policy(run)
    assert isinstance(policy, BenchMARLDeckPolicy) and policy.algo == algo
    ckpt = torch.load(find_checkpoint(run), weights_only=False)["loss_agents"]
    saved = [v for v in ckpt.values() if isinstance(v, torch.Tensor) and v.ndim >= 1]
    params = list(policy.module.parameters())
    assert params
    for p in params:  # every policy weight is a trained weight of the checkpoint
        assert any(p.shape == v.shape and torch.equal(p.detach(), v) for v in saved)


def test_policy_acts_greedily_within_the_masks(trained):
    algo, run, _ = trained
    policy = load_baseline_policy(run)
    env = DeckSwarmTorchEnv(num_envs=5, seed=3, **make_eval_env_kwargs(run))
    td = env.reset()
    for _ in range(10):
        before = set(td.keys(True))
        action = policy(td)
        assert action.shape == (5, 2) and action.dtype == torch.int64
        assert bool(td["agents", "action_mask"].gather(-1, action.unsqueeze(-1)).all())
        assert torch.equal(policy(td), action)  # deterministic
        assert set(td.keys(True)) == before  # the caller's tensordict is left alone
        td.set(("agents", "action"), action)
        td = env.step(td)["next"]
    # an env with only the structured observation gives the same actions
    flat_env = DeckSwarmTorchEnv(num_envs=3, seed=4, **make_eval_env_kwargs(run))
    kwargs = {k: v for k, v in make_eval_env_kwargs(run).items() if not k.endswith("_observation")}
    struct_env = DeckSwarmTorchEnv(num_envs=3, seed=4, **kwargs)
    assert torch.equal(policy(flat_env.reset()), policy(struct_env.reset()))
    wrong = DeckSwarmTorchEnv(num_envs=1, seed=0, **{**make_eval_env_kwargs(run), "frame_stack": 2})
    with pytest.raises(ValueError, match="trained on"):
        policy(wrong.reset())


def test_evaluate_deck_gives_the_common_json(trained, tmp_path):
    algo, run, _ = trained
    out = tmp_path / "eval.json"
    env_kwargs = make_eval_env_kwargs(run)
    result = evaluate_deck(load_baseline_policy(run), env_kwargs=env_kwargs, n_episodes=4, seed=7,
                           algo=algo, out=out)  # fmt: skip
    assert set(result) == {
        "algo",
        "env_id",
        "env_kwargs",
        "n_episodes",
        "seed",
        "stochastic",
        "metrics",
        "episodes",
    }
    assert json.dumps(json.loads(out.read_text())) == json.dumps(result)  # (NaN != NaN)
    assert (result["algo"], result["n_episodes"], result["seed"]) == (algo, 4, 7)
    assert result["env_kwargs"] == env_kwargs and len(result["episodes"]) == 4
    assert set(result["metrics"]) == set(EVAL_METRICS)
    for name, m in result["metrics"].items():
        assert set(m) == {"mean", "std", "ci95_low", "ci95_high", "n"}, name
        # success_rate is NaN (dropped) for an episode that issued no request
        assert (1 <= m["n"] <= 4) if name == "success_rate" else m["n"] == 4, name
        assert all(math.isfinite(m[k]) for k in ("mean", "std", "ci95_low", "ci95_high")), name
        assert m["ci95_low"] <= m["mean"] <= m["ci95_high"], name
    assert 0.0 <= result["metrics"]["success_rate"]["mean"] <= 1.0
    assert (
        result["metrics"]["requests_issued"]["mean"] > 0
    )  # episodes long enough to mean something
    again = evaluate_deck(
        load_baseline_policy(run), env_kwargs=env_kwargs, n_episodes=4, seed=7, algo=algo
    )
    assert json.dumps(again["episodes"]) == json.dumps(
        result["episodes"]
    )  # greedy policy + seeded env: reproducible


def test_hyperparams_are_routed_by_field_name():
    algo_cfg, exp_cfg = build_configs(
        "qmix", {"mixing_embed_dim": 16, "lr": "0.001", "evaluation": True}
    )
    assert algo_cfg.mixing_embed_dim == 16 and exp_cfg.lr == 0.001 and exp_cfg.evaluation is True
    algo_cfg, exp_cfg = build_configs(
        "mappo", {"clip_epsilon": 0.1, "on_policy_minibatch_size": 256}
    )
    assert algo_cfg.clip_epsilon == 0.1 and exp_cfg.on_policy_minibatch_size == 256
    assert exp_cfg.off_policy_memory_size == 100_000 and exp_cfg.loggers == ["csv"]
    keys = allowed_hyperparams("ippo")
    assert "entropy_coef" in keys and "lr" in keys and "max_n_frames" not in keys


def test_bad_hyperparams_and_arguments_are_clear_errors(tmp_path):
    with pytest.raises(
        ValueError, match=r"unknown hyperparameter 'lerning_rate'.*allowed: .*\blr\b"
    ):
        train_baseline("mappo", ENV_KWARGS, 1_000, 0, tmp_path, hyperparams={"lerning_rate": 1e-3})
    with pytest.raises(ValueError, match="unknown hyperparameter 'mixing_embed_dim' for mappo"):
        build_configs("mappo", {"mixing_embed_dim": 8})
    with pytest.raises(ValueError, match="'clip_epsilon' must be a float"):
        build_configs("ippo", {"clip_epsilon": "wide"})
    with pytest.raises(ValueError, match="'max_n_frames' cannot be set"):
        build_configs("qmix", {"max_n_frames": 10})
    with pytest.raises(ValueError, match="unknown baseline algo 'vdn'.*mappo, qmix, ippo"):
        train_baseline("vdn", ENV_KWARGS, 1_000, 0, tmp_path)
    with pytest.raises(ValueError, match="n_timesteps"):
        train_baseline("mappo", ENV_KWARGS, 0, 0, tmp_path)
    with pytest.raises(FileNotFoundError, match="not a BenchMARL baseline run folder"):
        load_baseline_policy(tmp_path)
    assert not (tmp_path / "config.json").exists()  # nothing was started


@pytest.mark.parametrize("algo", BASELINE_ALGOS)
@pytest.mark.parametrize("network", ["default", "matched"])
def test_network_sizes_count_the_real_experiments_parameters(algo, network, tmp_path):
    """``network_cells`` counts what BenchMARL's loss module trains; ``matched`` lands within
    ±20 % of EDPF-BDR's default networks (the issue's bound; by construction within ~1 %)."""
    from benchmarl.experiment import Experiment

    from embodied_algos.benchmarl_baselines import _model_configs, build_configs, network_cells
    from embodied_envs.integrations.benchmarl import DeckSwarmTask

    task = DeckSwarmTask.CARRIER.get_task(config={"num_agents": 3})
    sizes = network_cells(algo, dict(task.config), network)
    algo_cfg, exp_cfg = build_configs(algo, {**TINY, "loggers": [], "create_json": False})
    exp_cfg.save_folder, exp_cfg.max_n_frames = str(tmp_path), 1000
    actor, critic = _model_configs(sizes["actor_cells"], sizes["critic_cells"] or [8])
    exp = Experiment(task=task, algorithm_config=algo_cfg, model_config=actor, critic_model_config=critic,
                     seed=0, config=exp_cfg)  # fmt: skip
    try:
        real = sum(p.numel() for p in exp.losses["agents"].parameters())
    finally:
        exp.close()
    assert real == sizes["parameters"]
    if network == "matched":
        assert 0.8 <= sizes["ratio_to_edpf_bdr"] <= 1.2, sizes
    else:
        assert sizes["actor_cells"] == [128, 128]


def test_an_unknown_network_size_is_refused():
    from embodied_algos.benchmarl_baselines import network_cells

    with pytest.raises(ValueError, match="network='big'; allowed: default, matched"):
        network_cells("mappo", {"num_agents": 2}, "big")
