"""BenchMARL's own MAPPO, QMIX and IPPO on the deck, trained and evaluated like EDPF-BDR.

:func:`train_baseline` runs **unmodified** BenchMARL algorithms through
:class:`benchmarl.experiment.Experiment` on :class:`~embodied_envs.integrations.benchmarl.DeckSwarmTask`
(``CARRIER``, the deck defaults, with the given deck kwargs); :func:`load_baseline_policy` restores the trained policy
from the run folder as a :data:`~embodied_algos.evaluation.DeckPolicy`, so that::

    run = train_baseline("mappo", {"num_agents": 4}, n_timesteps=500_000, seed=0, log_dir="logs/mappo")
    evaluate_deck(load_baseline_policy(run), env_kwargs=make_eval_env_kwargs(run), n_episodes=20)

gives the same JSON as EDPF-BDR's evaluation.

Run folder (``log_dir``)::

    config.json            algo, seed, env kwargs, every resolved hyperparameter, checkpoint path
    <benchmarl name>/      BenchMARL's experiment folder (``save_folder = log_dir``):
        config.pkl         what ``Experiment.reload_from_file`` rebuilds the experiment from
        checkpoints/checkpoint_<frames>.pt   written at the end of training (no replay buffer)
        <benchmarl name>/scalars/*.csv       BenchMARL's CSV logger (collection/deck/... included)

Frames: one frame is one step of one deck (all N agents), BenchMARL's ``max_n_frames`` and
EDPF-BDR's ``n_timesteps`` alike; BenchMARL runs whole iterations, so a run collects
``ceil(n_timesteps / frames_per_batch) * frames_per_batch`` frames.

Networks (matched to EDPF-BDR's as far as BenchMARL's ``Mlp`` allows): actor / Q-network an MLP
with ``num_cells=[128, 128]`` (EDPF's shared actor: 2 x 128 hidden), critic ``[256, 256]``
(EDPF's centralised critic: 2 x 256), ReLU activations as in EDPF's networks. QMIX has no critic;
its mixer keeps BenchMARL's ``mixing_embed_dim``.

Defaults (:data:`EXPERIMENT_DEFAULTS`, :data:`ALGORITHM_DEFAULTS`, over BenchMARL's YAML
defaults) for a small CPU machine and a like-for-like comparison with EDPF-BDR's defaults
(``num_envs=64``, ``rollout_len=32``, ``n_epochs=4``, ``minibatch_size=512``, ``lr=3e-4``,
``max_grad_norm=0.5``, ``gae_lambda=0.95``, ``beta_e=0.01``):

* sampling / training / buffer device ``"cpu"``;
* on-policy (MAPPO, IPPO): 2048 frames per iteration from 64 decks, 4 passes
  (``on_policy_n_minibatch_iters``) of 512-frame minibatches, ``lr=3e-4``, gradient-norm clip 0.5,
  GAE ``lmbda=0.95``, ``entropy_coef=0.01``;
* off-policy (QMIX): 2048 frames per iteration from 64 decks, 128 optimiser steps of 128 frames,
  replay memory 100k frames (BenchMARL's default of 1e6 would allocate ~23 GB), BenchMARL's
  ε-greedy annealing over the first third of the frames;
* BenchMARL's own evaluation off (``evaluation=False``; :func:`~embodied_algos.evaluation.evaluate_deck`
  is the evaluation; if switched on it runs every 51 200 frames, 10 episodes, no videos);
* loggers ``["csv"]``; one checkpoint at the end, without the replay buffer.

``hyperparams`` override any field of the algorithm's config dataclass (e.g. ``clip_epsilon``,
``entropy_coef``, ``mixing_embed_dim``) or of :class:`~benchmarl.experiment.ExperimentConfig`
(e.g. ``lr``, ``on_policy_minibatch_size``, ``off_policy_memory_size``); each key is routed by its
field name, and an unknown key is a :class:`ValueError` naming it and the allowed keys.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import functools
import json
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
import yaml
from benchmarl.algorithms import IppoConfig, MappoConfig, QmixConfig
from benchmarl.algorithms.common import AlgorithmConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import MlpConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from embodied_algos.edpf_bdr.config import EDPFConfig
from embodied_envs.deck.torchrl_env import GROUP
from embodied_envs.integrations.benchmarl import DeckSwarmTask
from embodied_envs.typechecks import is_int, is_number

#: The baselines ``embodied train --algo`` accepts besides ``edpf_bdr``.
BASELINE_ALGOS = ("mappo", "qmix", "ippo")
#: The training budget (frames) when neither ``-n`` nor the YAML sets one: EDPF-BDR's default,
#: for a like-for-like comparison (``zoo_configs/benchmarl.yml`` sets only what differs).
N_TIMESTEPS: int = EDPFConfig.n_timesteps

_ALGO_CONFIGS: dict[str, type[AlgorithmConfig]] = {
    "mappo": MappoConfig,
    "qmix": QmixConfig,
    "ippo": IppoConfig,
}

#: ExperimentConfig values set over BenchMARL's ``base_experiment.yaml`` (see the module docstring).
EXPERIMENT_DEFAULTS: dict[str, Any] = {
    "sampling_device": "cpu",
    "train_device": "cpu",
    "buffer_device": "cpu",
    "gamma": 0.99,
    "lr": 3e-4,
    "clip_grad_norm": True,
    "clip_grad_val": 0.5,
    "on_policy_collected_frames_per_batch": 2048,
    "on_policy_n_envs_per_worker": 64,
    "on_policy_n_minibatch_iters": 4,
    "on_policy_minibatch_size": 512,
    "off_policy_collected_frames_per_batch": 2048,
    "off_policy_n_envs_per_worker": 64,
    "off_policy_n_optimizer_steps": 128,
    "off_policy_train_batch_size": 128,
    "off_policy_memory_size": 100_000,
    "evaluation": False,
    "evaluation_interval": 51_200,
    "evaluation_episodes": 10,
    "render": False,
    "loggers": ["csv"],
    "create_json": True,
    "checkpoint_interval": 0,
    "checkpoint_at_end": True,
    "keep_checkpoints_num": 1,
    "exclude_buffer_from_checkpoint": True,
}

#: Algorithm config values set over BenchMARL's YAML defaults, per algorithm.
ALGORITHM_DEFAULTS: dict[str, dict[str, Any]] = {
    "mappo": {"lmbda": 0.95, "entropy_coef": 0.01},
    "ippo": {"lmbda": 0.95, "entropy_coef": 0.01},
    "qmix": {},
}

#: Hidden layers of the actor (or QMIX's per-agent Q-network) and of the critic.
ACTOR_CELLS = [128, 128]
CRITIC_CELLS = [256, 256]
#: the ``hyperparams`` key that picks the network size (:func:`network_cells`), and its values
NETWORK_KEY = "network"
NETWORKS = ("default", "matched")

#: ExperimentConfig fields that :func:`train_baseline` sets itself (not ``hyperparams`` keys).
_RESERVED = {
    "max_n_frames": "set by n_timesteps",
    "max_n_iters": "the budget is n_timesteps frames",
    "save_folder": "set by log_dir",
    "restore_file": "use load_baseline_policy to restore a run",
    "restore_map_location": "runs are CPU-only",
}

CONFIG_FILE = "config.json"


# ---------------------------------------------------------------------------- configs
def _field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def allowed_hyperparams(algo: str) -> list[str]:
    """Every key ``hyperparams`` accepts for ``algo`` (algorithm fields, then experiment fields)."""
    algo = _check_algo(algo)
    algo_keys = _field_names(_ALGO_CONFIGS[algo])
    exp_keys = [k for k in _field_names(ExperimentConfig) if k not in _RESERVED]
    return [NETWORK_KEY] + algo_keys + [k for k in exp_keys if k not in algo_keys]


def _check_algo(algo: str) -> str:
    if algo not in BASELINE_ALGOS:
        raise ValueError(f"unknown baseline algo {algo!r}; allowed: {', '.join(BASELINE_ALGOS)}")
    return algo


def _coerce(key: str, value: Any, current: Any) -> Any:
    """``value`` with the type of the field's current value (CLI strings parsed as YAML)."""
    if isinstance(value, str) and not isinstance(current, str) and current is not None:
        value = yaml.safe_load(value)
    if current is None:
        return value
    if isinstance(current, bool):
        ok = isinstance(value, bool)
    elif isinstance(current, int):
        ok = is_int(value)
    elif isinstance(current, float):
        ok = is_number(value)
        value = float(value) if ok else value
    elif isinstance(current, list | tuple):
        ok = isinstance(value, list | tuple)
        value = list(value) if ok else value
    else:
        ok = isinstance(value, type(current))
    if not ok:
        raise ValueError(
            f"hyperparameter {key!r} must be a {type(current).__name__} like its default "
            f"{current!r}, got {value!r}"
        )
    return value


def build_configs(
    algo: str, hyperparams: dict[str, Any] | None = None
) -> tuple[AlgorithmConfig, ExperimentConfig]:
    """BenchMARL's YAML defaults, then this module's defaults, then ``hyperparams``.

    Raises:
        ValueError: for an unknown algo, an unknown or reserved key (naming it and the allowed
            keys) or a value of the wrong type.
    """
    algo = _check_algo(algo)
    algo_cfg = _ALGO_CONFIGS[algo].get_from_yaml()
    exp_cfg = ExperimentConfig.get_from_yaml()
    for k, v in ALGORITHM_DEFAULTS[algo].items():
        setattr(algo_cfg, k, v)
    for k, v in EXPERIMENT_DEFAULTS.items():
        setattr(exp_cfg, k, v)
    algo_keys, exp_keys = set(_field_names(type(algo_cfg))), set(_field_names(ExperimentConfig))
    allowed = allowed_hyperparams(algo)
    for key, value in (hyperparams or {}).items():
        if key == NETWORK_KEY:
            continue  # the model size, handled by network_cells
        if key in _RESERVED:
            raise ValueError(f"hyperparameter {key!r} cannot be set ({_RESERVED[key]})")
        if key in algo_keys:
            target = algo_cfg
        elif key in exp_keys:
            target = exp_cfg
        else:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(
                f"unknown hyperparameter {key!r} for {algo}{hint}; allowed: {', '.join(allowed)}"
            )
        setattr(target, key, _coerce(key, value, getattr(target, key)))
    return algo_cfg, exp_cfg


def _model_configs(actor_cells: list[int] = ACTOR_CELLS,
                   critic_cells: list[int] = CRITIC_CELLS) -> tuple[MlpConfig, MlpConfig]:  # fmt: skip
    actor = MlpConfig.get_from_yaml()
    actor.num_cells = list(actor_cells)
    actor.activation_class = torch.nn.ReLU
    critic = MlpConfig.get_from_yaml()
    critic.num_cells = list(critic_cells)
    critic.activation_class = torch.nn.ReLU
    return actor, critic


# ---------------------------------------------------------------------------- network size
def _mlp_parameters(n_in: int, cells: list[int], n_out: int) -> int:
    sizes = [n_in, *cells, n_out]
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


@dataclasses.dataclass(frozen=True)
class DeckDims:
    """The sizes of one deck configuration that the networks' parameter counts depend on."""

    n_agents: int
    view_side: int
    frame_stack: int
    state_dim: int

    @classmethod
    def of(cls, task_config: dict[str, Any]) -> DeckDims:
        from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv

        core = DeckSwarmTorchEnv(num_envs=1, **task_config).core
        return cls(core.num_agents, 2 * core.cfg.view_radius + 1, core.cfg.frame_stack, core.state_dim)

    @property
    def flat_observation(self) -> int:
        """Length of the flat observation BenchMARL's networks see (stacked view, then proprio)."""
        from embodied_envs.deck.observations import NUM_CHANNELS, NUM_PROPRIO

        return self.frame_stack * NUM_CHANNELS * self.view_side**2 + NUM_PROPRIO


def baseline_parameters(algo: str, dims: DeckDims, actor_cells: list[int], critic_cells: list[int]) -> int:
    """Trainable parameters of BenchMARL's ``algo`` on the deck (what its loss module optimises).

    MAPPO: a shared actor MLP on the flat observation and a centralised critic MLP on the global
    state; IPPO: the same actor and a shared critic MLP on the agent's own observation; QMIX: the
    per-agent Q-network MLP and BenchMARL's QMIX mixer (hypernetworks on the global state, width
    ``mixing_embed_dim`` = 32). ``tests/test_benchmarl_baselines.py`` checks these counts against
    the parameters of the real experiments.
    """
    from embodied_envs.deck.core import NUM_ACTIONS

    n, state, obs = dims.n_agents, dims.state_dim, dims.flat_observation
    actor = _mlp_parameters(obs, actor_cells, NUM_ACTIONS)
    if algo == "mappo":
        return actor + _mlp_parameters(state, critic_cells, 1)
    if algo == "ippo":
        return actor + _mlp_parameters(obs, critic_cells, 1)
    embed = 32  # QMIX mixer: hyper_w_1 (state -> N x embed), hyper_w_final, hyper_b_1, V (2 layers)
    return (actor + (state * n * embed + n * embed) + (state * embed + embed) * 2
            + (state * embed + embed) + (embed + 1))  # fmt: skip


def edpf_parameters(dims: DeckDims) -> int:
    """Parameters of EDPF-BDR's default networks (shared actor, critic, N individual nets) on the deck."""
    from embodied_algos.edpf_bdr.trainer import EDPFAgent
    from embodied_envs.deck.observations import NUM_CHANNELS

    cfg = EDPFConfig()  # its own frame stack; the global state does not depend on the stack
    view_shape = (cfg.frame_stack, NUM_CHANNELS, dims.view_side, dims.view_side)
    return sum(p.numel() for p in EDPFAgent(cfg, dims.n_agents, view_shape, dims.state_dim).parameters())


def network_cells(algo: str, task_config: dict[str, Any], network: str = "default") -> dict[str, Any]:
    """The hidden layers of ``algo``'s networks and their parameter count.

    ``"default"``: :data:`ACTOR_CELLS` / :data:`CRITIC_CELLS` (EDPF's shared actor and critic
    widths). ``"matched"``: both widened by one common factor (two hidden layers each, integer
    widths) until the parameter count is the closest to EDPF-BDR's default networks on the same
    deck (which grow with N: one individual ConvLSTM + LSTM per robot), so that the comparison runs
    "under identical network scales"; the count lands within a few per cent of EDPF-BDR's.
    """
    if network not in NETWORKS:
        raise ValueError(f"network={network!r}; allowed: {', '.join(NETWORKS)}")
    dims = DeckDims.of(task_config)
    edpf = edpf_parameters(dims)

    def cells(scale: float) -> tuple[list[int], list[int]]:
        return [round(c * scale) for c in ACTOR_CELLS], [round(c * scale) for c in CRITIC_CELLS]

    def count(scale: float) -> int:
        return baseline_parameters(algo, dims, *cells(scale))

    scale = 1.0
    if network == "matched":  # the count grows monotonically with the scale: bisect
        lo, hi = 0.05, 20.0
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if count(mid) < edpf else (lo, mid)
        scale = min((lo, hi), key=lambda x: abs(count(x) - edpf))
    actor, critic = cells(scale)
    return {"network": network, "actor_cells": actor, "critic_cells": critic if algo != "qmix" else None,
            "parameters": count(scale), "edpf_bdr_parameters": edpf, "ratio_to_edpf_bdr": count(scale) / edpf}  # fmt: skip


def _jsonable(obj: Any) -> Any:
    """A dataclass / dict as JSON-friendly values (classes and other objects by name)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    if isinstance(obj, type):
        return f"{obj.__module__}.{obj.__qualname__}"
    return str(obj)


@contextlib.contextmanager
def _benchmarl_tqdm(enabled: bool) -> Iterator[None]:
    """Turn BenchMARL's own progress bar off for the duration (``progress=False``)."""
    import benchmarl.experiment.experiment as bm_experiment

    original = bm_experiment.tqdm
    if not enabled:
        bm_experiment.tqdm = functools.partial(original, disable=True)
    try:
        yield
    finally:
        bm_experiment.tqdm = original


# ---------------------------------------------------------------------------- training
class BudgetSpent(Exception):
    """Raised by a callback inside BenchMARL's loop to end a run on a wall-clock budget
    (:class:`~embodied_algos.learning_curve.BenchMARLCurveCallback`); :func:`train_baseline`
    catches it, keeps the checkpoint the callback wrote and records ``status: budget_spent``."""


class IterationTimer(Callback):
    """Records the wall-clock time and the frame count at the end of every training iteration.

    ``times[i]`` is :func:`time.perf_counter` when iteration ``i``'s training ended (BenchMARL's
    ``on_train_end``; one group, so once per iteration), ``frames[i]`` the frames collected so
    far. :meth:`frames_per_second` gives the rate over iterations ``skip`` .. end, i.e. without the
    first ``skip`` (warm-up) iterations.
    """

    def __init__(self) -> None:
        super().__init__()
        self.times: list[float] = []
        self.frames: list[int] = []

    def on_train_end(self, training_td: TensorDictBase, group: str) -> None:
        """Stamp the end of an iteration."""
        self.times.append(time.perf_counter())
        self.frames.append(int(self.experiment.total_frames))

    def frames_per_second(self, skip: int = 1) -> float:
        """Frames/s over the iterations after the first ``skip`` ones."""
        if skip < 1:
            raise ValueError(
                f"skip must be >= 1 (the rate is measured from an iteration's end), got {skip}"
            )
        if len(self.times) <= skip:
            raise ValueError(f"{len(self.times)} iterations recorded, need more than skip={skip}")
        return (self.frames[-1] - self.frames[skip - 1]) / (self.times[-1] - self.times[skip - 1])


def train_baseline(
    algo: str,
    env_kwargs: dict[str, Any] | None,
    n_timesteps: int,
    seed: int,
    log_dir: str | Path,
    hyperparams: dict[str, Any] | None = None,
    progress: bool = True,
    callbacks: list[Callback] | None = None,
) -> Path:
    """Train BenchMARL's ``algo`` (``mappo``, ``qmix`` or ``ippo``) on the deck.

    Args:
        algo: one of :data:`BASELINE_ALGOS`.
        env_kwargs: deck kwargs over the deck defaults (the ``CARRIER`` task) (``num_agents``, ``layout``,
            ``max_cycles``, ``disturbance``, ...), checked by the task.
        n_timesteps: frames to collect (BenchMARL's ``max_n_frames``; one frame = one deck step).
        seed: the experiment's seed (BenchMARL seeds torch and the decks with it).
        log_dir: the run folder; BenchMARL's ``save_folder``.
        hyperparams: overrides of the algorithm config or the ExperimentConfig, by field name.
        progress: show BenchMARL's progress bar.
        callbacks: BenchMARL callbacks for the experiment. BenchMARL pickles them into its
            ``config.pkl`` and unpickles them on reload, so use classes importable from a module
            (like :class:`IterationTimer`), not ones defined in ``__main__``.

    Returns:
        ``log_dir`` (pass it to :func:`load_baseline_policy` / :func:`make_eval_env_kwargs`).

    Raises:
        ValueError: for an unknown algo or hyperparameter, or a non-positive ``n_timesteps``.
        DeckConfigError: for a bad deck kwarg.
    """
    algo = _check_algo(algo)
    if not is_int(n_timesteps) or n_timesteps < 1:
        raise ValueError(f"n_timesteps must be a positive integer, got {n_timesteps!r}")
    algo_cfg, exp_cfg = build_configs(algo, hyperparams)
    task = DeckSwarmTask.CARRIER.get_task(config=dict(env_kwargs or {}))
    network = network_cells(algo, dict(task.config), (hyperparams or {}).get(NETWORK_KEY, "default"))
    log_dir = Path(log_dir).resolve()
    log_dir.mkdir(parents=True, exist_ok=True)
    exp_cfg.max_n_frames = int(n_timesteps)
    exp_cfg.max_n_iters = None
    exp_cfg.save_folder = str(log_dir)
    exp_cfg.restore_file = None
    actor, critic = _model_configs(network["actor_cells"], network["critic_cells"] or CRITIC_CELLS)

    torch.manual_seed(seed)
    t0 = time.perf_counter()
    experiment = Experiment(
        task=task,
        algorithm_config=algo_cfg,
        model_config=actor,
        critic_model_config=critic,
        seed=int(seed),
        config=exp_cfg,
        callbacks=list(callbacks or []),
    )
    folder = Path(experiment.folder_name)
    record: dict[str, Any] = {
        "algo": algo,
        "seed": int(seed),
        "n_timesteps": int(n_timesteps),
        "env_kwargs": dict(env_kwargs or {}),
        "task_config": dict(task.config),
        "eval_env_kwargs": _eval_env_kwargs(task.config),
        "hyperparams_overrides": dict(hyperparams or {}),
        "hyperparams": {
            "algorithm": _jsonable(algo_cfg),
            "experiment": _jsonable(exp_cfg),
            "actor_model": _jsonable(actor),
            "critic_model": None if algo == "qmix" else _jsonable(critic),
        },
        "network": network,
        "benchmarl_folder": folder.name,
        "status": "running",
    }
    _write_config(log_dir, record)
    status = "done"
    with _benchmarl_tqdm(progress):
        try:
            experiment.run()
        except BudgetSpent as stop:  # a LearningCurve callback ended the run on its wall-clock budget
            print(f"(BenchMARL's 'failed' above is the wall-clock budget ending the run: {stop})")
            status = "budget_spent"
    checkpoints = sorted((folder / "checkpoints").glob("checkpoint_*.pt"), key=_ckpt_frames)
    record.update(
        status=status,
        frames=int(experiment.total_frames),
        iterations=int(experiment.n_iters_performed),
        train_time_s=time.perf_counter() - t0,
        checkpoint=str(checkpoints[-1].relative_to(log_dir)) if checkpoints else None,
    )
    _write_config(log_dir, record)
    return log_dir


def _write_config(log_dir: Path, record: dict[str, Any]) -> None:
    (log_dir / CONFIG_FILE).write_text(json.dumps(_jsonable(record), indent=2))


def _ckpt_frames(path: Path) -> int:
    return int(path.stem.rsplit("_", 1)[-1])


def _eval_env_kwargs(task_config: dict[str, Any]) -> dict[str, Any]:
    return {**task_config, "flat_observation": True, "structured_observation": False}


# ---------------------------------------------------------------------------- loading
def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """The ``config.json`` that :func:`train_baseline` wrote into ``run_dir``."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: {run_dir} is not a BenchMARL baseline run folder"
        )
    return json.loads(path.read_text())


def make_eval_env_kwargs(run_dir: str | Path) -> dict[str, Any]:
    """The ``env_kwargs`` for :func:`~embodied_algos.evaluation.evaluate_deck` on this run.

    The task's resolved deck kwargs plus ``flat_observation=True, structured_observation=False``,
    i.e. exactly the env BenchMARL trained on (the policy also accepts an env with only the
    structured observation, see :class:`BenchMARLDeckPolicy`).
    """
    return dict(read_run_config(run_dir)["eval_env_kwargs"])


def find_checkpoint(run_dir: str | Path) -> Path:
    """The last BenchMARL checkpoint of the run."""
    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir)
    if cfg.get("checkpoint"):
        path = run_dir / cfg["checkpoint"]
        if path.is_file():
            return path
    found = sorted(
        (run_dir / cfg["benchmarl_folder"]).glob("checkpoints/checkpoint_*.pt"), key=_ckpt_frames
    )
    if not found:
        raise FileNotFoundError(
            f"no BenchMARL checkpoint under {run_dir / cfg['benchmarl_folder'] / 'checkpoints'} "
            f"(status {cfg.get('status')!r}: did training finish?)"
        )
    return found[-1]


class BenchMARLDeckPolicy:
    """A restored BenchMARL policy as a :data:`~embodied_algos.evaluation.DeckPolicy`.

    Calling it with a :class:`~embodied_envs.deck.torchrl_env.DeckSwarmTorchEnv` tensordict
    (``B`` decks) returns the ``(B, N)`` int64 actions. It reads ``("agents", "observation_flat")``
    and ``("agents", "action_mask")``; when the env emits only the structured observation it
    builds the flat vector the same way the env does (view flattened, then proprio). Nothing is
    written into the caller's tensordict.

    Attributes:
        module: BenchMARL's collection policy (for QMIX: Q-network, argmax, ε-greedy).
        algo: ``"mappo"``, ``"qmix"`` or ``"ippo"``.
        exploration_type: ``DETERMINISTIC`` (greedy) or ``RANDOM`` (sampled / ε-greedy).
    """

    def __init__(self, module: TensorDictModuleBase, algo: str, obs_dim: int,
                 deterministic: bool = True) -> None:  # fmt: skip
        self.module = module
        self.algo = algo
        self.obs_dim = int(obs_dim)
        self.exploration_type = (
            ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        )

    def _flat_observation(self, group: TensorDictBase) -> torch.Tensor:
        if "observation_flat" in group.keys():
            flat = group["observation_flat"]
        elif ("observation", "view") in group.keys(True):
            view, proprio = group["observation", "view"], group["observation", "proprio"]
            flat = torch.cat((view.reshape(*view.shape[:2], -1), proprio), dim=-1)
        else:
            raise KeyError(
                "the tensordict has neither ('agents', 'observation_flat') nor "
                "('agents', 'observation', 'view'/'proprio'); build the env with "
                "make_eval_env_kwargs(run_dir)"
            )
        if flat.shape[-1] != self.obs_dim:
            raise ValueError(
                f"observation of length {flat.shape[-1]}, but the {self.algo} policy was trained on "
                f"{self.obs_dim}: evaluate on the training deck kwargs (make_eval_env_kwargs(run_dir))"
            )
        return flat

    @torch.no_grad()
    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        """``(B, N)`` actions for the decks of ``td``."""
        group = td[GROUP]
        flat = self._flat_observation(group)
        inp = TensorDict(
            {
                GROUP: TensorDict(
                    {"observation_flat": flat, "action_mask": group["action_mask"]},
                    batch_size=group.batch_size,
                )
            },  # fmt: skip
            batch_size=td.batch_size,
        )
        with set_exploration_type(self.exploration_type):
            out = self.module(inp)
        return out[GROUP, "action"]

    def __repr__(self) -> str:
        return f"BenchMARLDeckPolicy(algo={self.algo!r}, exploration_type={self.exploration_type})"


def reload_experiment(run_dir: str | Path, scratch_dir: str | Path) -> Experiment:
    """Rebuild the run's BenchMARL experiment from its checkpoint (``Experiment.reload_from_file``).

    The experiment is rebuilt with a one-deck collector, no loggers and its (unused) folder in
    ``scratch_dir``, so the run folder is left untouched.
    """
    patch = {
        "save_folder": str(scratch_dir),
        "loggers": [],
        "create_json": False,
        "evaluation": False,
        "evaluation_episodes": 1,
        "on_policy_n_envs_per_worker": 1,
        "off_policy_n_envs_per_worker": 1,
    }
    return Experiment.reload_from_file(str(find_checkpoint(run_dir)), experiment_patch=patch)


def load_baseline_policy(run_dir: str | Path, deterministic: bool = True) -> BenchMARLDeckPolicy:
    """Restore the trained BenchMARL policy of ``run_dir`` (a :func:`train_baseline` folder).

    Args:
        run_dir: the folder :func:`train_baseline` returned.
        deterministic: greedy actions (``ExplorationType.DETERMINISTIC``: the mode of MAPPO's and
            IPPO's masked categorical, QMIX's masked argmax). ``False`` samples (for QMIX that is
            ε-greedy with the exploration module's ε as rebuilt: BenchMARL doesn't checkpoint it).
    """
    cfg = read_run_config(run_dir)
    with tempfile.TemporaryDirectory(prefix="benchmarl_reload_") as scratch:
        experiment = reload_experiment(run_dir, scratch)
        obs_dim = experiment.observation_spec[GROUP, "observation_flat"].shape[-1]
        policy = experiment.policy
        experiment.close()
    policy.eval()
    return BenchMARLDeckPolicy(policy, cfg["algo"], obs_dim, deterministic=deterministic)
