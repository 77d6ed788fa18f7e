"""Pretraining of the force/torque and proprioception encoders as causal-conv autoencoders.

The planner drives the env (``obs_mode="state"``: nothing is rendered, and the ``ft`` /
``proprio`` windows are the same as in pixel mode); every observation's ``(6, 8)`` force/torque
and ``(7, 8)`` joint-angle windows are collected; two :class:`CausalConvAutoencoder` s are trained
to reconstruct them (normalised per channel); the encoders, normalisation included, are saved::

    from embodied_algos.residual_sac.pretrain import pretrain_encoders
    pretrain_encoders("embodied_envs/RJ45Insertion-v0", "rj45_encoders.pt")

or ``embodied pretrain-encoders --env embodied_envs/RJ45Insertion-v0 --out rj45_encoders.pt``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from embodied_algos.residual_sac.extractors import (
    FT_LAYERS,
    MODALITIES,
    PROPRIO_LAYERS,
    CausalConvAutoencoder,
    load_encoder_weights,
)

__all__ = ["collect_planner_rollouts", "load_encoder_weights", "pretrain_encoders", "train_autoencoders"]
N_LAYERS = {"ft": FT_LAYERS, "proprio": PROPRIO_LAYERS}
#: lower bound of the per-channel std used for normalisation: planner rollouts barely move some
#: channels (joint 3 varies by ~1 mrad), and RL must not see a tiny deviation as 50 sigma
MIN_STD = {"ft": (0.5, 0.5, 0.5, 0.05, 0.05, 0.05), "proprio": (0.02,) * 7}
VAL_FRACTION = 0.1
#: per-episode multipliers of ``action_noise`` while collecting
NOISE_CYCLE = (0.0, 0.5, 1.0)


def collect_planner_rollouts(env_id: str, n_episodes: int, seed: int,
                             env_kwargs: Mapping[str, Any] | None = None, progress: bool = True,
                             action_noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Run the planner for ``n_episodes`` and return every observation's sensor windows.

    Episode ``i`` is reset with ``seed + i``; the action is ``obs["plan_action"]``, plus, if
    ``action_noise > 0``, i.i.d. Gaussian noise (a generator seeded with ``seed``; clipped to
    [-1, 1]) whose std cycles over ``(0, 0.5, 1) * action_noise`` from episode to episode, so the
    data mixes pure-planner episodes with perturbed ones like those a residual policy explores.
    The env runs in ``obs_mode="state"``.

    Args:
        env_id: a registered insertion env id, e.g. ``"embodied_envs/RJ45Insertion-v0"``.
        n_episodes: episodes to run (>= 1).
        seed: base seed.
        env_kwargs: extra keyword arguments for ``gym.make`` (``obs_mode`` is forced to state).
        progress: show a tqdm bar.
        action_noise: largest std of the noise added to the plan action.

    Returns:
        ``(ft, proprio)`` float32 arrays ``(M, 6, 8)`` and ``(M, 7, 8)``, in time order (episode
        by episode, the reset observation included).
    """
    import embodied_envs  # noqa: F401  (registers the env ids)

    if n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} must be >= 1")
    kwargs = dict(env_kwargs or {})
    kwargs["obs_mode"] = "state"
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(seed)
    ft, proprio = [], []
    try:
        bar = tqdm(range(n_episodes), desc=f"planner rollouts {env_id}", disable=not progress,
                   unit="ep")
        for ep in bar:
            obs, _ = env.reset(seed=seed + ep)
            noise = action_noise * NOISE_CYCLE[ep % len(NOISE_CYCLE)]
            done = False
            while True:
                ft.append(obs["ft"])
                proprio.append(obs["proprio"])
                if done:
                    break
                action = obs["plan_action"]
                if noise > 0:
                    action = np.clip(action + rng.normal(0.0, noise, action.shape), -1.0, 1.0)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
            bar.set_postfix(windows=len(ft))
    finally:
        env.close()
    return np.stack(ft).astype(np.float32), np.stack(proprio).astype(np.float32)


def channel_stats(x: np.ndarray, min_std: tuple[float, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and std of windows ``(M, C, T)`` over windows and time, std floored."""
    mean = x.mean(axis=(0, 2))
    std = x.std(axis=(0, 2))
    if min_std is not None:
        std = np.maximum(std, np.asarray(min_std, dtype=np.float64))
    return mean.astype(np.float32), np.maximum(std, 1e-6).astype(np.float32)


def _split(n: int) -> int:
    """Index where the held-out tail starts: the last 10 % of windows, at least 1 if n >= 2."""
    n_val = max(1, math.ceil(VAL_FRACTION * n)) if n >= 2 else 0
    return n - n_val


@torch.no_grad()
def _eval_mse(model: CausalConvAutoencoder, x: torch.Tensor, batch: int = 4096) -> float:
    if len(x) == 0:
        return float("nan")
    model.eval()
    total = sum(float(model.loss(x[i:i + batch])) * len(x[i:i + batch])
                for i in range(0, len(x), batch))
    return total / len(x)


def _train_one(name: str, x: np.ndarray, epochs: int, batch_size: int, lr: float,
               gen: torch.Generator, progress: bool) -> tuple[CausalConvAutoencoder, dict]:
    _, channels, window = x.shape
    model = CausalConvAutoencoder(channels, window, N_LAYERS[name])
    floor = MIN_STD.get(name)
    mean, std = channel_stats(x, floor if floor is not None and len(floor) == channels else None)
    model.encoder.mean.copy_(torch.from_numpy(mean))
    model.encoder.std.copy_(torch.from_numpy(std))
    data = torch.from_numpy(x)
    cut = _split(len(data))
    train, val = data[:cut], data[cut:]
    metrics = {"n_train": int(len(train)), "n_val": int(len(val)),
               "initial_train_mse": _eval_mse(model, train), "initial_val_mse": _eval_mse(model, val),
               # MSE of predicting the per-channel mean: 1 - R^2 reference
               "mean_predictor_val_mse": float(model.encoder.normalize(val).pow(2).mean())
               if len(val) else float("nan")}
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    bar = tqdm(range(epochs), desc=f"autoencoder {name}", disable=not progress, unit="epoch")
    for _ in bar:
        model.train()
        perm = torch.randperm(len(train), generator=gen)
        for i in range(0, len(train), batch_size):
            loss = model.loss(train[perm[i:i + batch_size]])
            opt.zero_grad()
            loss.backward()
            opt.step()
        bar.set_postfix(val_mse=f"{_eval_mse(model, val):.4f}")
    metrics["train_mse"] = _eval_mse(model, train)
    metrics["val_mse"] = _eval_mse(model, val)
    return model, metrics


def train_autoencoders(ft: np.ndarray, proprio: np.ndarray, epochs: int = 30,
                       batch_size: int = 256, lr: float = 1e-3, seed: int = 0,
                       progress: bool = True) -> tuple[dict[str, CausalConvAutoencoder], dict]:
    """Train the force/torque (4-layer) and proprioception (5-layer) causal autoencoders.

    The normalisation buffers get the per-channel mean / std of all windows (std floored at
    :data:`MIN_STD`); the last 10 % of windows (in time order, i.e. the final episode(s), so that
    overlapping windows do not leak) are held out; Adam, MSE in normalised units.

    Args:
        ft: force/torque windows ``(M, 6, T)``.
        proprio: joint-angle windows ``(M, 7, T)``.
        epochs: passes over the training windows.
        batch_size: minibatch size.
        lr: Adam learning rate.
        seed: seeds the initialisation and the shuffling (global torch RNG is left untouched).
        progress: show tqdm bars.

    Returns:
        ``(models, metrics)``: ``models["ft"]`` / ``models["proprio"]`` are the trained
        :class:`CausalConvAutoencoder` s (``.encoder`` is what the extractor uses); ``metrics``
        maps modality -> ``{train_mse, val_mse, initial_train_mse, initial_val_mse,
        mean_predictor_val_mse, n_train, n_val}``.
    """
    if epochs < 0 or batch_size < 1 or lr <= 0:
        raise ValueError(f"need epochs >= 0, batch_size >= 1, lr > 0; got {epochs}, "
                         f"{batch_size}, {lr}")
    models, metrics = {}, {}
    gen = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for name, x in (("ft", ft), ("proprio", proprio)):
            x = np.ascontiguousarray(x, dtype=np.float32)
            if x.ndim != 3 or len(x) == 0:
                raise ValueError(f"{name} windows must be a non-empty (M, C, T) array, got {x.shape}")
            models[name], metrics[name] = _train_one(name, x, epochs, batch_size, lr, gen, progress)
    return models, metrics


def pretrain_encoders(env_id: str, out: str | Path, n_episodes: int = 30, epochs: int = 60,
                      batch_size: int = 128, lr: float = 3e-3, seed: int = 0,
                      env_kwargs: Mapping[str, Any] | None = None, progress: bool = True,
                      action_noise: float = 0.5) -> dict:
    """Collect planner rollouts, train both autoencoders and save the encoders.

    The defaults (30 episodes, 60 epochs, batch 128, Adam 3e-3, noise 0.5) produced the shipped
    ``weights/rj45_encoders.pt`` / ``sfp_encoders.pt`` in about 75 s each on 2 CPU cores.

    Writes ``out`` (``torch.save`` of ``{"ft": state_dict, "proprio": state_dict, "meta": {...}}``,
    loadable with ``MultimodalExtractor(encoder_weights=out)``) and ``out`` with suffix ``.json``
    (the metrics and the run's settings).

    Args:
        env_id: insertion env id.
        out: output path of the weights (parent folders are created).
        n_episodes: planner episodes to collect.
        epochs, batch_size, lr, seed: training settings (``seed`` also seeds the episodes).
        env_kwargs: extra ``gym.make`` keyword arguments.
        progress: show progress bars.
        action_noise: largest std of the Gaussian noise added to the planner's action while
            collecting (see :func:`collect_planner_rollouts`); 0 = the pure planner.

    Returns:
        The metrics dict (also in the JSON): per modality the reconstruction MSEs, plus
        ``n_windows`` and timing.
    """
    from embodied_algos import __version__

    out = Path(out)
    t0 = time.perf_counter()
    ft, proprio = collect_planner_rollouts(env_id, n_episodes, seed, env_kwargs, progress,
                                           action_noise)
    t1 = time.perf_counter()
    models, metrics = train_autoencoders(ft, proprio, epochs, batch_size, lr, seed, progress)
    t2 = time.perf_counter()
    metrics.update(n_windows=int(len(ft)), collect_s=round(t1 - t0, 2), train_s=round(t2 - t1, 2))
    enc = {k: models[k].encoder for k in MODALITIES}
    meta = {
        "env_id": env_id,
        "n_windows": int(len(ft)),
        "dims": {k: [e.in_channels, int(x.shape[2])] for (k, e), x in zip(enc.items(), (ft, proprio))},
        "features_dim": {k: e.features_dim for k, e in enc.items()},
        "hidden": {k: e.hidden for k, e in enc.items()},
        "n_layers": {k: e.n_layers for k, e in enc.items()},
        "metrics": metrics,
        "settings": {"n_episodes": n_episodes, "epochs": epochs, "batch_size": batch_size,
                     "lr": lr, "seed": seed, "action_noise": action_noise,
                     "env_kwargs": dict(env_kwargs or {})},
        "version": __version__,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({**{k: e.state_dict() for k, e in enc.items()}, "meta": meta}, out)
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return metrics


def _main(argv: list[str] | None = None) -> None:
    import argparse

    p = argparse.ArgumentParser(description="Pretrain the ft/proprio causal-conv encoders.")
    p.add_argument("--env", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--action-noise", type=float, default=0.5)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    metrics = pretrain_encoders(a.env, a.out, a.episodes, a.epochs, a.batch_size, a.lr, a.seed,
                                action_noise=a.action_noise)
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    _main()
