"""EDPF-BDR hyperparameters and the zoo-style YAML that sets them.

``zoo_configs/edpf_bdr.yml`` is keyed by env id, with a ``default`` section that every env section
extends::

    default:
      n_timesteps: 500000
      D_target: 2.0
    embodied_envs/DeckSwarm-v0:
      env_kwargs: {num_agents: 4}

Every key is checked: an unknown key or a bad value raises :class:`ConfigError` naming it and the
allowed keys/values.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import yaml

from embodied_algos.errors import UsageError
from embodied_envs.typechecks import is_finite_number, is_int

DIVERSITY_MODES = ("target", "unconstrained")


class ConfigError(UsageError):
    """A YAML key or hyperparameter that is unknown or out of range."""


@dataclass
class EDPFConfig:
    """Everything an EDPF-BDR run needs besides the env id and the seed."""

    n_timesteps: int = 500_000  # env frames (deck-steps summed over the batch)
    num_envs: int = 64
    rollout_len: int = 32
    frame_stack: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    n_epochs: int = 4
    minibatch_size: int = 512  # deck-steps per minibatch (each holds all N agents)
    learning_rate: float = 3e-4
    max_grad_norm: float = 0.5
    normalize_advantage: bool = True  # per-minibatch advantage normalisation
    value_norm: bool = True  # critics learn normalised returns (MAPPO's value normalisation; trainer.ValueNorm)
    beta_p: float = 1.0
    beta_v: float = 0.5
    beta_i: float = 0.0  # L_valid weight; >0 suppresses rarely-valid actions (load/unload), see docs
    beta_e: float = 0.01
    beta_e_indep: float | None = None  # the individual networks' entropy weight; None: beta_e (the paper's one β_e)
    beta_d: float = 0.1
    shared_reward: str = "team"  # "team": the paper's team reward; "agent": per-agent, BenchMARL-style
    diversity_control: str = "target"
    D_target: float = 2.0
    tau: float = 0.05
    eps: float = 1e-3
    lambda_max: float = 10.0
    w2: str = "logits"
    diversity_batch: int = 64  # observations per D_batch estimate
    conv_hidden: int = 8
    feature_dim: int = 64
    lstm_hidden: int = 64
    shared_hidden: int = 128
    critic_hidden: int = 256
    checkpoint_every: int = 10  # iterations
    torch_threads: int | None = None  # None: PyTorch's default (all cores); 1 is best on a busy machine
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        """Raise :class:`ConfigError` on the first bad value."""
        ints = ("n_timesteps", "num_envs", "rollout_len", "frame_stack", "n_epochs", "minibatch_size",
                "diversity_batch", "conv_hidden", "feature_dim", "lstm_hidden", "shared_hidden",
                "critic_hidden", "checkpoint_every")  # fmt: skip
        for k in ints:
            v = getattr(self, k)
            if not is_int(v) or v < 1:
                raise ConfigError(f"{k} must be a positive integer, got {v!r}")
        for k in ("gamma", "gae_lambda"):
            if not is_finite_number(getattr(self, k)) or not 0.0 <= getattr(self, k) <= 1.0:
                raise ConfigError(f"{k} must be a number in [0, 1], got {getattr(self, k)!r}")
        positive = ("clip_epsilon", "learning_rate", "max_grad_norm", "eps", "lambda_max")
        for k in positive:
            if not is_finite_number(getattr(self, k)) or getattr(self, k) <= 0:
                raise ConfigError(f"{k} must be a positive number, got {getattr(self, k)!r}")
        for k in ("beta_p", "beta_v", "beta_i", "beta_e", "beta_d", "D_target"):
            if not is_finite_number(getattr(self, k)) or getattr(self, k) < 0:
                raise ConfigError(f"{k} must be a number >= 0, got {getattr(self, k)!r}")
        if self.beta_e_indep is not None and (not is_finite_number(self.beta_e_indep) or self.beta_e_indep < 0):
            raise ConfigError(f"beta_e_indep must be a number >= 0 or null (= beta_e), got {self.beta_e_indep!r}")
        if not is_finite_number(self.tau) or not 0.0 < self.tau <= 1.0:
            raise ConfigError(f"tau must be a number in (0, 1], got {self.tau!r}")
        if self.diversity_control not in DIVERSITY_MODES:
            raise ConfigError(
                f"diversity_control={self.diversity_control!r}; allowed: {', '.join(DIVERSITY_MODES)}"
            )
        if self.torch_threads is not None and (
            not is_int(self.torch_threads) or self.torch_threads < 1
        ):
            raise ConfigError(f"torch_threads must be a positive integer or null, got {self.torch_threads!r}")
        for k in ("normalize_advantage", "value_norm"):
            if not isinstance(getattr(self, k), bool):
                raise ConfigError(f"{k} must be true or false, got {getattr(self, k)!r}")
        if self.shared_reward not in ("team", "agent"):
            raise ConfigError(f"shared_reward={self.shared_reward!r}; allowed: team, agent")
        if self.w2 not in ("logits", "exact"):
            raise ConfigError(f"w2={self.w2!r}; allowed: logits, exact")
        if not isinstance(self.env_kwargs, dict):
            raise ConfigError(f"env_kwargs must be a mapping, got {self.env_kwargs!r}")
        self._check_env_kwargs()

    #: env kwargs that this config or the run sets itself, and who: a frame stack equal to the
    #: config's is allowed (it is the same setting), the others are never env kwargs
    OWNED_ENV_KWARGS: ClassVar[dict[str, str]] = {
        "frame_stack": "the hyperparameter frame_stack",
        "num_envs": "the hyperparameter num_envs (decks stepped side by side)",
        "seed": "the run's seed (--seed)",
    }

    def _check_env_kwargs(self) -> None:
        """An env kwarg that the config owns is an error unless it agrees: the trainer builds the
        deck with the config's value, so a different one would be overridden without a word."""
        for key, owner in self.OWNED_ENV_KWARGS.items():
            if key not in self.env_kwargs or (key == "frame_stack" and self.env_kwargs[key] == self.frame_stack):
                continue
            given = self.env_kwargs[key]
            ours = f"={self.frame_stack!r}" if key == "frame_stack" else ""
            fix = f"; set it once, as the hyperparameter: -params frame_stack:{given!r}" if key == "frame_stack" else ""
            raise ConfigError(f"env_kwargs {key}={given!r} conflicts with {owner}{ours}, which sets it "
                              f"for EDPF-BDR{fix}")  # fmt: skip

    @classmethod
    def keys(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_dict(cls, values: dict[str, Any], where: str = "config") -> EDPFConfig:
        """Build from a mapping, rejecting unknown keys with a suggestion."""
        allowed = cls.keys()
        for k in values:
            if k not in allowed:
                close = difflib.get_close_matches(k, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ConfigError(f"{where}: unknown key {k!r}{hint}; allowed: {', '.join(allowed)}")
        cfg = cls(**values)
        cfg.validate()
        return cfg


def load_zoo_yaml(path: str | Path, env_id: str) -> dict[str, Any]:
    """The merged ``default`` + ``env_id`` section of a zoo-style YAML file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must map env ids (and 'default') to sections")
    if env_id not in data and "default" not in data:
        raise ConfigError(f"{path}: no section for {env_id!r} and no 'default'; sections: {list(data)}")
    merged: dict[str, Any] = {}
    for key in ("default", env_id):
        section = data.get(key) or {}
        if not isinstance(section, dict):
            raise ConfigError(f"{path}: section {key!r} must be a mapping")
        for k, v in section.items():
            if k == "env_kwargs" and isinstance(v, dict):
                merged.setdefault("env_kwargs", {}).update(v)
            else:
                merged[k] = v
    return merged


def build_config(
    conf_file: str | Path | None,
    env_id: str,
    hyperparams: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_timesteps: int | None = None,
) -> EDPFConfig:
    """YAML section, then ``-params`` overrides, then ``--env-kwargs``, then ``-n``."""
    values = load_zoo_yaml(conf_file, env_id) if conf_file else {}
    allowed = EDPFConfig.keys()
    for k, v in (hyperparams or {}).items():
        if k not in allowed:
            close = difflib.get_close_matches(k, allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"-params: unknown key {k!r}{hint}; allowed: {', '.join(allowed)}")
        values[k] = v
    where = str(conf_file) if conf_file else "-params"
    if env_kwargs:
        values.setdefault("env_kwargs", {})
        values["env_kwargs"] = {**values["env_kwargs"], **env_kwargs}
    if n_timesteps is not None:
        values["n_timesteps"] = int(n_timesteps)
    return EDPFConfig.from_dict(values, where=where)
