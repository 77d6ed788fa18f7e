"""The BenchMARL task: its specs, its config checks, and BenchMARL's own MAPPO and QMIX on it."""

from __future__ import annotations

import csv
import json
import math
import pickle

import pytest
import torch
from benchmarl.algorithms import MappoConfig, QmixConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import MlpConfig
from tensordict import TensorDictBase
from torchrl.data import Categorical

from embodied_envs.deck.config import DeckConfig, DeckConfigError
from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv, episode_metrics_at_done
from embodied_envs.integrations.benchmarl import DeckSwarmClass, DeckSwarmTask

N_AGENTS, MAX_CYCLES = 3, 50
#: Requests short enough that each 50-step episode issues and resolves several of them.
REQUESTS = {"request_window": (5, 15), "request_lead": (0, 3)}


def tiny_task() -> DeckSwarmClass:
    """The SMALL task cut down to a few agents and short, full episodes (requests resolve)."""
    return DeckSwarmTask.SMALL.get_task(
        config={"num_agents": N_AGENTS, "max_cycles": MAX_CYCLES, **REQUESTS}
    )


def test_task_specs_are_what_benchmarl_models_consume():
    task = tiny_task()
    env = task.get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")()
    assert isinstance(env, DeckSwarmTorchEnv) and env.batch_size == (2,)
    assert task.group_map(env) == {"agents": [f"agent_{i}" for i in range(N_AGENTS)]}
    assert task.max_steps(env) == MAX_CYCLES
    obs = task.observation_spec(env)
    assert list(obs.keys(True, True)) == [("agents", "observation_flat")]
    assert obs["agents", "observation_flat"].shape == (N_AGENTS, env.flat_observation_dim)
    mask = task.action_mask_spec(env)
    assert list(mask.keys(True, True)) == [("agents", "action_mask")]
    assert mask["agents", "action_mask"].shape == (N_AGENTS, 8)
    action = task.action_spec(env)["agents", "action"]
    assert isinstance(action, Categorical) and action.space.n == 8 and action.shape == (N_AGENTS,)
    assert task.state_spec(env)["state"].shape == (env.core.state_dim,)
    assert set(task.info_spec(env)["agents", "info"].keys()) == {"events", "congestion"}
    assert task.supports_discrete_actions() and not task.supports_continuous_actions()
    with pytest.raises(ValueError, match="discrete actions only"):
        task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")
    assert pickle.loads(pickle.dumps(task)) == task  # BenchMARL pickles the task


def test_task_configs_are_checked(tmp_path):
    carrier = DeckSwarmTask.CARRIER.get_from_yaml().config
    assert carrier == DeckConfig().to_kwargs()  # the task's defaults are the deck's, not a copy
    assert carrier["layout"] == "carrier" and carrier["num_agents"] == 4
    assert DeckSwarmTask.SMALL.get_from_yaml().config["layout"] == "small"
    for name, layout in (("LARGE", "large"), ("CARRIER_LARGE", "carrier_large")):
        large = DeckSwarmTask[name].get_from_yaml().config
        assert large["layout"] == layout and large["num_agents"] == 64
    path = tmp_path / "deck.yaml"
    path.write_text("num_agents: 6\ndisturbance: sway\nr_deliver: 5.0\n")
    cfg = DeckSwarmTask.SMALL.get_from_yaml(str(path)).config
    assert (cfg["num_agents"], cfg["disturbance"], cfg["r_deliver"]) == (6, "sway", 5.0)
    assert cfg["max_cycles"] == DeckConfig().max_cycles  # keys the file leaves out keep defaults
    with pytest.raises(DeckConfigError, match="max_cylces.*did you mean 'max_cycles'"):
        DeckSwarmTask.SMALL.get_task(config={"max_cylces": 10})
    with pytest.raises(DeckConfigError, match="disturbance"):
        DeckSwarmTask.SMALL.get_task(config={"disturbance": "storm"})
    with pytest.raises(DeckConfigError, match="num_envs"):
        DeckSwarmTask.SMALL.get_task(config={"num_envs": 4})


class MaskAudit(Callback):
    """Records, for every collected batch, whether each action was allowed by its mask, and the
    request counts of the episodes that ended in it."""

    def __init__(self) -> None:
        super().__init__()
        self.valid: list[bool] = []
        self.frames = 0
        self.ended: list[dict[str, torch.Tensor]] = []
        self.metrics: list[dict[str, float]] = []

    def on_batch_collected(self, batch: TensorDictBase) -> None:
        action, mask = batch["agents", "action"], batch["agents", "action_mask"]
        assert not bool(mask.all())  # the masks do forbid something, so the audit means something
        # the task's env only emits the flat observation the MLP reads (no duplicate in buffers)
        assert ("agents", "observation") not in batch.keys(True)
        assert ("agents", "observation_flat") in batch.keys(True)
        self.valid.append(bool(mask.gather(-1, action.unsqueeze(-1)).all()))
        self.frames += batch.numel()
        done = batch["next", "done"].reshape(-1)
        episode = batch["next", "episode"].reshape(-1)[done]
        self.ended.append({k: episode[k].clone() for k in episode.keys()})
        self.metrics.append(episode_metrics_at_done(batch))


def tiny_experiment_config(tmp_path) -> ExperimentConfig:
    """Five collection iterations of 400 frames (4 decks x 100 steps: two full episodes each),
    three evaluations (iterations 1, 2 and 4)."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_frames = 2_000
    cfg.on_policy_collected_frames_per_batch = 400
    cfg.on_policy_n_envs_per_worker = 4
    cfg.on_policy_n_minibatch_iters = 2
    cfg.on_policy_minibatch_size = 100
    cfg.off_policy_collected_frames_per_batch = 400
    cfg.off_policy_n_envs_per_worker = 4
    cfg.off_policy_n_optimizer_steps = 4
    cfg.off_policy_train_batch_size = 32
    cfg.off_policy_memory_size = 1_000
    cfg.evaluation = True
    cfg.evaluation_interval = 800
    cfg.evaluation_episodes = 2
    cfg.render = True  # BenchMARL's default; the task has no render, so no video is written
    cfg.loggers = ["csv"]
    cfg.create_json = True
    cfg.save_folder = str(tmp_path)
    cfg.checkpoint_interval = 0
    cfg.checkpoint_at_end = False
    return cfg


@pytest.mark.parametrize("algorithm", [MappoConfig, QmixConfig], ids=["mappo", "qmix"])
def test_benchmarl_algorithm_runs_on_the_deck(algorithm, tmp_path):
    torch.manual_seed(0)
    model = MlpConfig.get_from_yaml()
    model.num_cells = [32]
    audit = MaskAudit()
    experiment = Experiment(
        task=tiny_task(),
        algorithm_config=algorithm.get_from_yaml(),
        model_config=model,
        critic_model_config=model,
        seed=0,
        config=tiny_experiment_config(tmp_path),
        callbacks=[audit],
    )
    experiment.run()
    assert experiment.total_frames == 2_000 and audit.frames == 2_000
    assert audit.valid == [True] * 5  # the policies only chose allowed actions
    # every batch holds two full episodes per deck, which issued requests and resolved them all
    # (delivered or timed out); their success rate is finite
    for ended, metrics in zip(audit.ended, audit.metrics):
        issued = ended["requests_issued"]
        resolved = ended["requests_delivered"] + ended["requests_timed_out"]
        assert issued.numel() == 2 * 4 and bool((issued > 0).all())
        torch.testing.assert_close(resolved, issued)
        assert bool(torch.isfinite(ended["success_rate"]).all())
        assert math.isfinite(metrics["success_rate"])
    # barely trained policies rarely deliver: their requests time out (the scripted policy's
    # deliveries are checked in test_torchrl_env.py)
    assert sum(float(e["requests_timed_out"].sum()) for e in audit.ended) > 0
    # BenchMARL logged the task's episode metrics and an evaluation with finite returns
    scalars = next(experiment.folder_name.glob("*/scalars"))
    for name in (
        "success_rate",
        "collisions_agent",
        "requests_timed_out",
        "cumulative_reward_mean",
    ):
        assert (scalars / f"collection_deck_{name}.csv").is_file(), name
    for name in ("success_rate", "requests_issued", "requests_timed_out"):  # logged, finite
        with (scalars / f"collection_deck_{name}.csv").open() as f:
            values = [float(row[-1]) for row in csv.reader(f) if row]
        assert len(values) == 5 and all(math.isfinite(v) for v in values), (name, values)
        if name != "success_rate":
            assert all(v > 0 for v in values), (name, values)
    (json_file,) = experiment.folder_name.glob("*.json")
    run = json.loads(json_file.read_text())["deck_swarm"]["small"][experiment.algorithm_name][
        "seed_0"
    ]
    evaluations = [v for k, v in run.items() if k.startswith("step_")]
    assert len(evaluations) == 3  # at the first iteration, at 800 and at 1600 frames
    returns = torch.tensor([r for ev in evaluations for r in ev["return"]])
    assert returns.numel() == 2 * len(evaluations)  # evaluation_episodes = 2 decks each time
    assert bool(torch.isfinite(returns).all())
