"""Evaluate any deck policy the same way: episodes, metrics, confidence intervals, JSON.

Every algorithm (EDPF-BDR and BenchMARL's baselines) is evaluated through :func:`evaluate_deck`,
so their JSON files have one format::

    {"algo", "env_id", "env_kwargs", "n_episodes", "seed",
     "metrics": {name: {"mean", "std", "ci95_low", "ci95_high", "n"}}, "episodes": [...]}

The interval is the 95 % Student-t interval of the mean over episodes, clipped to the range the
metric can take (:data:`METRIC_RANGES`: counts >= 0, rates in [0, 1]).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy import stats
from tensordict import TensorDictBase

from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv
from embodied_envs.registration import DECK_ENV_ID

#: per-episode metrics reported (names of ``DeckCore.episode_metrics``)
EVAL_METRICS = (
    "success_rate",
    "cumulative_reward_mean",
    "collisions",
    "collisions_agent",
    "collisions_obstacle",
    "requests_delivered",
    "requests_timed_out",
    "requests_issued",
)

DeckPolicy = Callable[[TensorDictBase], torch.Tensor]


#: the range each per-episode metric can take; :func:`evaluate_deck` clips its interval to it
METRIC_RANGES: dict[str, tuple[float | None, float | None]] = {
    "success_rate": (0.0, 1.0),
    "cumulative_reward_mean": (None, None),
    **{name: (0.0, None) for name in EVAL_METRICS if name.startswith(("collisions", "requests_"))},
}


def confidence_interval(values: np.ndarray, level: float = 0.95, low: float | None = None,
                        high: float | None = None) -> dict[str, float]:  # fmt: skip
    """Mean, std and the Student-t confidence interval of the mean (NaNs dropped).

    ``low`` / ``high``: the range the metric can take (a count's ``low`` is 0, a rate's range is
    [0, 1]). The t interval is symmetric about the mean and can reach past it (a count of
    collisions with mean 7.9 over a few spread-out episodes gets a lower bound of -3.2); it is
    clipped there, since the mean cannot lie outside the range either.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    n = len(v)
    if n == 0:
        return {"mean": math.nan, "std": math.nan, "ci95_low": math.nan, "ci95_high": math.nan, "n": 0}
    mean = float(v.mean())
    std = float(v.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * std / math.sqrt(n)) if n > 1 else 0.0
    lo, hi = mean - half, mean + half
    if low is not None:
        lo = max(lo, float(low))
    if high is not None:
        hi = min(hi, float(high))
    return {"mean": mean, "std": std, "ci95_low": lo, "ci95_high": hi, "n": n}


def quantiles(values: np.ndarray, qs: tuple[float, ...] = (50.0, 95.0)) -> dict[str, float]:
    """Median and upper percentiles of per-episode values, NaNs dropped: ``{"median", "p95"}``.

    The names are ``"median"`` for 50 and ``"p<q>"`` otherwise (peak forces are summarised by
    median and p95 over episodes: a mean would let a few hard presses hide among soft ones).
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    return {("median" if q == 50 else f"p{q:g}"): (float(np.percentile(v, q)) if len(v) else math.nan)
            for q in qs}  # fmt: skip


def random_valid_policy(seed: int = 0) -> DeckPolicy:
    """The uniformly random valid policy, the floor a deck policy is compared with (own generator)."""
    gen = torch.Generator().manual_seed(seed)

    def policy(td: TensorDictBase) -> torch.Tensor:
        mask = td["agents", "action_mask"].float()
        return torch.multinomial(mask.reshape(-1, mask.shape[-1]), 1, generator=gen).reshape(mask.shape[:-1])

    return policy


@torch.no_grad()
def evaluate_deck(
    policy: DeckPolicy,
    env_kwargs: dict[str, Any],
    n_episodes: int = 20,
    seed: int = 10_000,
    num_envs: int | None = None,
    algo: str = "",
    out: str | Path | None = None,
    env: DeckSwarmTorchEnv | None = None,
    stochastic: bool | None = None,
) -> dict[str, Any]:
    """Run ``n_episodes`` full episodes of ``policy`` and summarise them.

    Args:
        policy: maps the env's tensordict (``B`` decks) to ``(B, N)`` integer actions.
        env_kwargs: deck kwargs (the training ones, e.g. ``frame_stack`` included).
        seed: evaluation seed (distinct from training seeds by default).
        num_envs: decks run side by side (default ``min(n_episodes, 32)``).
        env: reuse an existing env instead of building one from ``env_kwargs``.
        stochastic: recorded in the result: whether ``policy`` samples its actions (True) or takes
            the most likely one (False); None if unknown.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    b = num_envs or min(n_episodes, 32)
    if env is None:
        env = DeckSwarmTorchEnv(num_envs=b, seed=seed, **env_kwargs)
    else:
        env.set_seed(seed)
    b = env.num_envs
    episodes: list[dict[str, float]] = []
    while len(episodes) < n_episodes:
        td = env.reset()
        while not env.core.truncated.all():
            td.set(("agents", "action"), policy(td))
            td = env.step(td)["next"]
        m = env.core.episode_metrics()
        for k in range(b):
            episodes.append({name: float(m[name][k]) for name in EVAL_METRICS})
    episodes = episodes[:n_episodes]
    result = {
        "algo": algo,
        "env_id": DECK_ENV_ID,
        "env_kwargs": env_kwargs,
        "n_episodes": n_episodes,
        "seed": seed,
        "stochastic": stochastic,
        "metrics": {name: confidence_interval(np.array([e[name] for e in episodes]), 0.95, *METRIC_RANGES[name])
                    for name in EVAL_METRICS},  # fmt: skip
        "episodes": episodes,
    }
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=2))
    return result
