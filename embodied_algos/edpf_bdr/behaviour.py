"""Which behaviours differ between the robots of a trained EDPF-BDR swarm.

:func:`record_behaviour` runs evaluation episodes of a run's π_final (sampled, as ``embodied eval``
does) and keeps, per robot, what it did: its actions, where it was, where it loaded and unloaded,
its collisions. :func:`behaviour_summary` turns that into per-robot profiles and into how far apart
the robots' profiles are:

* ``js_*``: the mean pairwise Jensen-Shannon divergence (base 2, 0 = the same distribution,
  1 = disjoint) between the robots' distributions of actions, of occupied deck cells, of the
  supply points they load at and of the aircraft service points they unload at;
* ``work_share_max``: the largest share of the swarm's unloads done by one robot (1/N = an even
  split);
* ``tv_indep`` / ``tv_final``: the mean pairwise total-variation distance between the robots'
  individual policies π_indep and fused policies π_final, evaluated on the *same* observations
  (pooled from the episodes), i.e. how differently they would act in the same situation; and the
  logit W2 that the diversity regulator controls (``w2_logits``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import torch

from embodied_algos.edpf_bdr.diversity import pairwise_logit_w2
from embodied_algos.edpf_bdr.fusion import fuse, masked_probs
from embodied_algos.edpf_bdr.trainer import load_run_agent
from embodied_envs.deck.core import ACTION_NAMES, LOAD, NUM_ACTIONS, UNLOAD
from embodied_envs.deck.rewards import EV_COLL_AGENT, EV_COLL_OBST, EV_ERROR
from embodied_envs.deck.torchrl_env import GROUP, DeckSwarmTorchEnv


@dataclass
class BehaviourRecord:
    """Per-robot counts from evaluation episodes (``N`` robots, an ``H x W`` deck)."""

    actions: np.ndarray  # (N, A) executed actions
    occupancy: np.ndarray  # (N, H, W) steps spent on each cell
    loads_at: np.ndarray  # (N, S) successful loads at each supply point
    unloads_at: np.ndarray  # (N, T) successful unloads at each service point
    collisions: np.ndarray  # (N,)
    errors: np.ndarray  # (N,) execution errors (load/unload where it is not possible)
    carrying_steps: np.ndarray  # (N,) steps with a load on board
    steps: int
    episodes: int
    success_rate: float
    logits_pool: dict[str, torch.Tensor] = field(repr=False, default_factory=dict)


def _cell_ids(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """An ``H x W`` grid holding each listed cell's index (``-1`` elsewhere)."""
    grid = np.full(shape, -1, np.int64)
    grid[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    return grid


@torch.no_grad()
def record_behaviour(run_dir: str | Path, n_episodes: int = 20, seed: int = 10_000,
                     pool_size: int = 512) -> BehaviourRecord:  # fmt: skip
    """Run ``n_episodes`` of the run's sampled π_final and count what every robot did.

    ``pool_size`` observations (robot-steps, drawn uniformly from the episodes) are kept to compare
    the robots' policies on the same inputs (:func:`policy_distances`).
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    agent, _, lam, env_kwargs = load_run_agent(run_dir)
    env = DeckSwarmTorchEnv(num_envs=min(n_episodes, 32), seed=seed, **env_kwargs)
    core = env.core
    n, (h, w) = core.num_agents, core.layout.shape
    supply_id, target_id = _cell_ids(core.supply_cells, (h, w)), _cell_ids(core.target_cells, (h, w))
    rec = BehaviourRecord(
        actions=np.zeros((n, NUM_ACTIONS), np.int64), occupancy=np.zeros((n, h, w), np.int64),
        loads_at=np.zeros((n, len(core.supply_cells)), np.int64),
        unloads_at=np.zeros((n, len(core.target_cells)), np.int64),
        collisions=np.zeros(n, np.int64), errors=np.zeros(n, np.int64), carrying_steps=np.zeros(n, np.int64),
        steps=0, episodes=0, success_rate=0.0,
    )  # fmt: skip
    gen = torch.Generator().manual_seed(seed)
    views, proprios, masks, successes = [], [], [], []
    while rec.episodes < n_episodes:
        td = env.reset()
        b = env.num_envs
        take = min(b, n_episodes - rec.episodes)  # decks beyond n_episodes still run but are not counted
        while not core.truncated.all():
            obs = td[GROUP]
            view, proprio = obs["observation", "view"], obs["observation", "proprio"]
            action, _, _, _ = agent.act(view, proprio, obs["action_mask"], lam, greedy=False, generator=gen)
            pos, load_before = core.pos.copy(), core.load.copy()
            td.set((GROUP, "action"), action)
            td = env.step(td)["next"]
            # every counted deck and robot at once: (take, N) arrays, robot index broadcast
            act, before, after = action.numpy()[:take], load_before[:take], core.load[:take]
            row, col = pos[:take, :, 0], pos[:take, :, 1]
            robot = np.broadcast_to(np.arange(n), act.shape)
            np.add.at(rec.actions, (robot, act), 1)
            np.add.at(rec.occupancy, (robot, row, col), 1)
            rec.carrying_steps += (before > 0).sum(axis=0)
            loaded = (act == LOAD) & (after > before)
            np.add.at(rec.loads_at, (robot[loaded], supply_id[row[loaded], col[loaded]]), 1)
            unloaded = (act == UNLOAD) & (after < before)
            np.add.at(rec.unloads_at, (robot[unloaded], target_id[row[unloaded], col[unloaded]]), 1)
            ev = core.events[:take]
            rec.collisions += (ev[..., EV_COLL_AGENT] + ev[..., EV_COLL_OBST]).sum(axis=0)
            rec.errors += ev[..., EV_ERROR].sum(axis=0)
            rec.steps += take
            views.append(view[:take].reshape(-1, *view.shape[2:]))
            proprios.append(proprio[:take].reshape(-1, proprio.shape[-1]))
            masks.append(obs["action_mask"][:take].reshape(-1, NUM_ACTIONS))
        successes.extend(core.episode_metrics()["success_rate"][:take].tolist())
        rec.episodes += take
    rec.success_rate = float(np.nanmean(successes))
    pool_v = torch.cat(views)
    idx = torch.randperm(len(pool_v), generator=gen)[:pool_size]
    view, proprio, mask = pool_v[idx], torch.cat(proprios)[idx], torch.cat(masks)[idx]
    shared = agent.shared(view, proprio)  # (M, A): the shared actor is the same for every robot
    indep = agent.indep.evaluate_all_on(view, proprio)  # (M, N, A)
    rec.logits_pool = {"shared": shared, "indep": indep, "mask": mask, "lam": torch.tensor(lam)}
    return rec


def js_divergence(p: np.ndarray, q: np.ndarray) -> float:
    """Jensen-Shannon divergence in bits between two count or probability vectors (0 if either is empty)."""
    p, q = np.asarray(p, np.float64).ravel(), np.asarray(q, np.float64).ravel()
    if p.sum() == 0 or q.sum() == 0:
        return float("nan")
    p, q = p / p.sum(), q / q.sum()
    m = 0.5 * (p + q)

    def kl(a: np.ndarray) -> float:
        nz = a > 0
        return float((a[nz] * np.log2(a[nz] / m[nz])).sum())

    return 0.5 * kl(p) + 0.5 * kl(q)


def mean_pairwise_js(counts: np.ndarray) -> float:
    """Mean JS divergence over robot pairs of ``counts (N, ...)`` (NaN pairs skipped)."""
    values = [js_divergence(counts[i], counts[j]) for i, j in combinations(range(len(counts)), 2)]
    values = [v for v in values if not np.isnan(v)]
    return float(np.mean(values)) if values else float("nan")


def policy_distances(pool: dict[str, torch.Tensor]) -> dict[str, float]:
    """Mean pairwise TV distance of π_indep and of π_final on the same observations, and logit W2.

    Both policies are restricted to each observation's valid actions, as when they act.
    """
    indep = pool["indep"]
    n = indep.shape[1]
    mask = pool["mask"].unsqueeze(1).expand_as(indep)
    fused = fuse(pool["shared"].unsqueeze(1).expand_as(indep), indep, float(pool["lam"]), mask)
    p_ind = masked_probs(indep, mask)
    pairs = list(combinations(range(n), 2))

    def tv(p: torch.Tensor) -> float:
        return float(torch.stack([0.5 * (p[:, i] - p[:, j]).abs().sum(-1).mean() for i, j in pairs]).mean())

    return {"tv_indep": tv(p_ind), "tv_final": tv(fused), "w2_logits": float(pairwise_logit_w2(indep))}


def behaviour_summary(rec: BehaviourRecord) -> dict[str, Any]:
    """Per-robot profiles and the between-robot distances of :func:`record_behaviour`'s counts."""
    n = len(rec.actions)
    unloads = rec.unloads_at.sum(axis=1)
    robot_steps = rec.actions.sum(axis=1)
    robots = []
    for i in range(n):
        robots.append({
            "actions": {name: float(rec.actions[i, a] / robot_steps[i]) for a, name in enumerate(ACTION_NAMES)},
            "carrying": float(rec.carrying_steps[i] / robot_steps[i]),
            "loads": int(rec.loads_at[i].sum()),
            "unloads": int(unloads[i]),
            "loads_at": rec.loads_at[i].tolist(),
            "unloads_at": rec.unloads_at[i].tolist(),
            "collisions_per_episode": float(rec.collisions[i] / rec.episodes),
            "errors_per_episode": float(rec.errors[i] / rec.episodes),
            "cells_visited": int((rec.occupancy[i] > 0).sum()),
        })  # fmt: skip
    out = {
        "episodes": rec.episodes,
        "success_rate": rec.success_rate,
        "robots": robots,
        "js_actions": mean_pairwise_js(rec.actions),
        "js_occupancy": mean_pairwise_js(rec.occupancy.reshape(n, -1)),
        "js_supply": mean_pairwise_js(rec.loads_at),
        "js_service": mean_pairwise_js(rec.unloads_at),
        "work_share_max": float(unloads.max() / unloads.sum()) if unloads.sum() else float("nan"),
        "lambda": float(rec.logits_pool["lam"]) if rec.logits_pool else float("nan"),
    }
    if rec.logits_pool:
        out.update(policy_distances(rec.logits_pool))
    return out


#: the between-robot measures the table reports, with their column labels
DISTANCE_COLUMNS = (
    ("success_rate", "success (%)", 100.0),
    ("tv_final", "TV π_final", 1.0),
    ("tv_indep", "TV π_indep", 1.0),
    ("w2_logits", "W2 logits", 1.0),
    ("js_actions", "JS actions", 1.0),
    ("js_occupancy", "JS cells", 1.0),
    ("js_supply", "JS supply point", 1.0),
    ("js_service", "JS service point", 1.0),
    ("work_share_max", "max work share", 1.0),
)


def behaviour_table(data: dict[str, Any]) -> str:
    """Markdown: one row per variant, mean ± 95 % t half-width over its runs, of :data:`DISTANCE_COLUMNS`.

    Cells are formatted as the sweep reports' (:func:`~embodied_algos.sweep.report.format_stat`), to 3 decimals.
    """
    from embodied_algos.evaluation import confidence_interval
    from embodied_algos.sweep.report import format_stat

    head = ["variant", "runs", *(label for _, label, _ in DISTANCE_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    for variant, runs in data["variants"].items():
        cells = [variant, str(len(runs))]
        for key, _, scale in DISTANCE_COLUMNS:
            ci = confidence_interval(np.array([r[key] * scale for r in runs], dtype=np.float64))
            cells.append(format_stat(ci, digits=3))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
