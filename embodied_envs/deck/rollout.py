"""Run scripted or random episodes on the deck and collect their metrics (``embodied rollout``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from embodied_envs.deck.core import DeckCore
from embodied_envs.deck.heuristic import HeuristicPolicy
from embodied_envs.deck.jit_cache import deck_kernels, note_if_cold
from embodied_envs.deck.planner import PlannerPolicy
from embodied_envs.deck.render import render_deck

SUMMARY_KEYS = (
    "success_rate",
    "cumulative_reward_mean",
    "collisions_agent",
    "collisions_obstacle",
    "collisions",
    "requests_delivered",
    "requests_timed_out",
    "requests_issued",
    "unloads",
)


def random_valid_actions(core: DeckCore, rng: np.random.Generator) -> np.ndarray:
    """Uniform over each agent's *valid* actions (the action mask), ``(B, N)``."""
    mask = core.action_mask
    scores = rng.random(mask.shape) * mask
    return scores.argmax(axis=-1)


def run_deck_rollout(
    env_kwargs: dict[str, Any],
    episodes: int = 3,
    policy: str = "heuristic",
    seed: int = 0,
    video: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run ``episodes`` episodes on one deck; episode ``k`` is seeded ``seed + k``.

    Returns ``{"env_kwargs", "policy", "seed", "episodes": [metrics...], "summary": {...}}``.
    The first episode is written to ``video`` (GIF, or MP4 by extension) when given. When the
    simulator's numba kernels are not in the disk cache yet (first use), one line on stderr says
    that they are being compiled (:mod:`embodied_envs.deck.jit_cache`).
    """
    core = DeckCore(num_envs=1, **env_kwargs)
    if policy == "heuristic":
        act = HeuristicPolicy(core, seed=seed)
    elif policy == "planner":
        act = PlannerPolicy(core, seed=seed)
    elif policy == "random":
        rng = np.random.default_rng(seed)

        def act() -> np.ndarray:
            return random_valid_actions(core, rng)
    else:
        raise ValueError(f"policy must be 'random', 'heuristic' or 'planner', got {policy!r}")
    # the first run after an install (or an edit of the simulator) compiles its kernels: say so,
    # or the progress bar sits at 1/N for a minute
    note_if_cold(deck_kernels(core.num_envs, policy))
    results, frames = [], []
    total = episodes * core.cfg.max_cycles
    with tqdm(total=total, disable=not progress, desc=f"{policy} rollout", unit="step") as bar:
        for ep in range(episodes):
            core.reset(seed=seed + ep)
            if video and ep == 0:
                frames.append(render_deck(core))
            while not core.truncated[0]:
                core.step(act())
                if video and ep == 0:
                    frames.append(render_deck(core))
                bar.update(1)
            m = core.episode_metrics()
            results.append({k: _plain(m[k][0]) for k in m})
            bar.set_postfix(success=f"{np.nanmean([r['success_rate'] for r in results]):.2f}")
    if video:
        _write_video(frames, Path(video), fps=8)
    summary = {
        k: float(np.nanmean([r[k] for r in results])) if results else float("nan")
        for k in SUMMARY_KEYS
    }
    return {
        "env_kwargs": env_kwargs,
        "policy": policy,
        "seed": seed,
        "episodes": results,
        "summary": summary,
    }


def _write_video(frames: list[np.ndarray], path: Path, fps: int) -> None:
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps)


def _plain(v: Any) -> Any:
    return v.tolist() if isinstance(v, np.ndarray) else v.item() if hasattr(v, "item") else v
