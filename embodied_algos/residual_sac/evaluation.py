"""Seeded evaluation of insertion policies: success rate, return, mean Q, forces, with intervals.

The JSON has the same layout as the deck's (:func:`embodied_algos.evaluation.evaluate_deck`):
``algo, env_id, env_kwargs, n_episodes, seed, metrics{name: {mean, std, ci95_low, ci95_high, n}},
episodes[...]``. Episode ``k`` is reset with seed ``seed + k``, so two policies evaluated with the
same seed meet the same receptacle poses, grasp offsets, frictions and estimate errors.

Forces: ``reflex`` is the share of episodes the force reflex stopped (``stops`` counts every stop
reason), ``peak_ext_force`` the episode's peak of the filtered external force the reflex watches
and ``peak_force`` that of the raw 1 kHz wrist force; both also get ``median`` and ``p95`` over
episodes. ``force_limit`` records the reflex thresholds the env ran with (``None``: unlimited).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from tqdm.auto import tqdm

import embodied_envs  # noqa: F401  (registers the ids)
from embodied_algos.evaluation import confidence_interval, quantiles

InsertionPolicy = Callable[[dict[str, np.ndarray]], np.ndarray]
EPISODE_METRICS = ("success", "return", "steps", "peak_force", "sim_diverged", "mean_q", "reflex",
                   "peak_ext_force")
#: the range of each metric: its t interval is clipped to it (success also gets a Wilson interval)
METRIC_RANGES: dict[str, tuple[float | None, float | None]] = {
    "success": (0.0, 1.0), "return": (None, None), "steps": (0.0, None), "peak_force": (0.0, None),
    "sim_diverged": (0.0, 1.0), "mean_q": (None, None), "reflex": (0.0, 1.0), "peak_ext_force": (0.0, None),
}  # fmt: skip
#: metrics also summarised by median and p95 over episodes
FORCE_METRICS = ("peak_force", "peak_ext_force")


def planner_policy(obs: dict[str, np.ndarray]) -> np.ndarray:
    """The planner alone: execute ``a_p``."""
    return np.asarray(obs["plan_action"], dtype=np.float32)


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a success proportion (sane near 0 and 1, unlike the t interval)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return centre - half, centre + half


@th.no_grad()
def mean_q(model: Any, obs: dict[str, np.ndarray], rl_action: np.ndarray) -> float:
    """``min(Q1, Q2)(s, a_t)`` of an SB3 SAC-family model for one observation."""
    policy = model.policy
    obs_t, _ = policy.obs_to_tensor(obs)
    act = th.as_tensor(policy.scale_action(np.asarray(rl_action))[None], device=policy.device, dtype=th.float32)
    qs = policy.critic(obs_t, act)
    return float(th.min(th.cat(qs, dim=1)).item())


def final_state(env: gym.Env) -> dict[str, float]:
    """Where an episode ended, for failure analysis: the part tip relative to the receptacle.

    ``l_x_mm`` is the remaining insertion distance (``depth`` at the mouth, ``0`` seated),
    ``lateral_mm`` the tip's distance from the insertion axis, ``tilt_deg`` the part's tilt,
    ``inside`` whether the tip is within the aperture below the mouth, ``force`` the wrist force.
    """
    sim = env.unwrapped.sim
    st = sim.insertion_state()
    return {"l_x_mm": 1e3 * st.l_x, "lateral_mm": 1e3 * math.hypot(st.l_y, st.l_z),
            "tilt_deg": math.degrees(st.tilt), "inside": float(st.inside), "force": st.force,
            "depth_mm": 1e3 * sim.geometry.depth}


def evaluate_insertion(policy: InsertionPolicy | Any, env_id: str, env_kwargs: dict[str, Any] | None = None,
                       n_episodes: int = 100, seed: int = 100_000, algo: str = "", deterministic: bool = True,
                       out: str | Path | None = None, progress: bool = True,
                       on_reset: Callable[[gym.Env], None] | None = None) -> dict[str, Any]:
    """Run ``n_episodes`` seeded episodes of ``policy`` and summarise them.

    Args:
        policy: ``"planner"``, a callable ``obs -> action``, or an SB3 model (its ``predict``
            is the executed action; for a SAC-family model the mean Q of the critic on the
            SAC action is recorded too).
        env_id: a registered insertion env id.
        env_kwargs: env kwargs (the training ones).
        seed: episode ``k`` uses ``reset(seed=seed + k)``.
        on_reset: called with the env after every reset, before the first action (a callable
            policy that needs the simulator, e.g. a privileged expert, binds to it there).
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    model = None
    if isinstance(policy, str):
        if policy != "planner":
            raise ValueError(f"policy {policy!r} is not valid; give 'planner', a callable or an SB3 model")
        act = planner_policy
    elif hasattr(policy, "predict") and hasattr(policy, "policy"):
        model = policy

        def act(obs):
            return model.predict(obs, deterministic=deterministic)[0]
    elif callable(policy):
        act = policy
    else:
        raise ValueError(f"policy must be 'planner', a callable or an SB3 model, got {type(policy).__name__}")
    env = gym.make(env_id, **(env_kwargs or {}))
    limit = getattr(env.unwrapped.sim, "force_limit", None)
    force_limit = None if limit is None else [float(x) for x in limit]
    has_critic = model is not None and hasattr(model.policy, "critic")
    episodes = []
    try:
        for k in tqdm(range(n_episodes), desc=f"eval {algo or 'policy'}", disable=not progress):
            obs, _ = env.reset(seed=seed + k)
            if on_reset is not None:
                on_reset(env)
            ret, steps, peak, peak_ext, qs, done = 0.0, 0, 0.0, 0.0, [], False
            info: dict[str, Any] = {}
            while not done:
                if has_critic and hasattr(model, "predict_rl"):  # ResidualSAC: a_t once, then the blend
                    a_t = model.predict_rl(obs, deterministic)
                    qs.append(mean_q(model, obs, a_t))
                    action = model.blend(obs, a_t)
                else:
                    action = act(obs)
                    if has_critic:  # plain SAC: the executed action is a_t
                        qs.append(mean_q(model, obs, action))
                obs, r, term, trunc, info = env.step(action)
                ret += r
                steps += 1
                peak = max(peak, float(info.get("peak_force", 0.0)))
                # the filtered external force the reflex watches (NaN on a diverged step)
                pe = float(info.get("peak_ext_force_norm", math.nan))
                if np.isfinite(pe):
                    peak_ext = max(peak_ext, pe)
                done = term or trunc
            episodes.append({"success": float(bool(info.get("is_success", False))), "return": ret,
                             "steps": float(steps), "peak_force": peak,
                             "sim_diverged": float(bool(info.get("sim_diverged", False))),
                             "mean_q": float(np.mean(qs)) if qs else math.nan,
                             "reflex": float(bool(info.get("reflex", False))),
                             "peak_ext_force": peak_ext if "peak_ext_force_norm" in info else math.nan,
                             "stop_reason": info.get("stop_reason"),
                             "final": final_state(env)})
    finally:
        env.close()
    successes = int(sum(e["success"] for e in episodes))
    metrics = {name: confidence_interval(np.array([e[name] for e in episodes]), 0.95, *METRIC_RANGES[name])
               for name in EPISODE_METRICS}  # fmt: skip
    metrics["success"]["wilson95_low"], metrics["success"]["wilson95_high"] = wilson_interval(successes, n_episodes)
    for name in FORCE_METRICS:
        metrics[name].update(quantiles(np.array([e[name] for e in episodes])))
    stops = [e["stop_reason"] for e in episodes if e["stop_reason"]]
    result = {"algo": algo, "env_id": env_id, "env_kwargs": env_kwargs or {}, "n_episodes": n_episodes,
              "seed": seed, "force_limit": force_limit, "metrics": metrics,
              "stops": {r: stops.count(r) for r in sorted(set(stops))}, "episodes": episodes}
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=2))
    return result
