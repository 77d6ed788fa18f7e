"""A greedy scripted policy for the deck: a baseline and a sanity check of the rules.

Each robot: with no load, drive to the nearest supply point (by static shortest-path distance)
and load until the next load would overload; with load, drive to the service point of the nearest
open request and unload. It steps to a neighbouring cell that shortens the path, avoiding cells
that hold a robot or an obstacle now and yielding cells that a lower-numbered robot next to them
could also enter; when none is free it waits, or with probability
``jitter`` takes a random free step to break deadlocks. It ignores congestion and sway, so it is
a floor to beat, not an optimum.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from embodied_envs.deck.core import DeckCore
from embodied_envs.deck.layout import distance_fields
from embodied_envs.deck.rng import deck_seeds, next_uniform


@njit(cache=True, parallel=True)
def _heuristic_actions(
    pos, load, dyn, req_active, req_rem, req_open, req_due, t, static, is_supply, target_id,
    dist_supply, dist_target, capacity, quantum, jitter, rng, out,
):  # fmt: skip
    n_decks, n = pos.shape[0], pos.shape[1]
    h, w = static.shape
    for b in prange(n_decks):
        now = t[b]
        for i in range(n):
            r = pos[b, i, 0]
            c = pos[b, i, 1]
            k_here = target_id[r, c]
            open_here = (
                k_here >= 0 and req_active[b, k_here] and req_open[b, k_here] <= now <= req_due[b, k_here]
            )
            if load[b, i] > 0 and open_here and req_rem[b, k_here] > 0:
                out[b, i] = 6
                continue
            if is_supply[r, c] and load[b, i] + quantum <= capacity:
                out[b, i] = 5
                continue
            # pick the goal's distance field
            best_field = -1
            use_target = load[b, i] > 0
            best_d = 1 << 30
            if use_target:
                for k in range(dist_target.shape[0]):
                    if req_active[b, k] and req_due[b, k] >= now and req_rem[b, k] > 0:
                        d = dist_target[k, r, c]
                        if d < best_d:
                            best_d = d
                            best_field = k
            else:
                for k in range(dist_supply.shape[0]):
                    d = dist_supply[k, r, c]
                    if d < best_d:
                        best_d = d
                        best_field = k
            act = 0
            best_next = best_d
            n_free = 0
            free_moves = np.zeros(4, np.int64)
            for a in range(4):
                nr = r + (-1 if a == 0 else (1 if a == 1 else 0))
                nc = c + (-1 if a == 2 else (1 if a == 3 else 0))
                if nr < 0 or nr >= h or nc < 0 or nc >= w or static[nr, nc] or dyn[b, nr, nc]:
                    continue
                taken = False
                contested = False
                for j in range(n):
                    if j == i:
                        continue
                    dist = abs(pos[b, j, 0] - nr) + abs(pos[b, j, 1] - nc)
                    if dist == 0:
                        taken = True
                    elif dist == 1 and j < i:
                        contested = True  # a robot with priority might enter it too
                if taken:
                    continue
                free_moves[n_free] = a + 1
                n_free += 1
                if best_field >= 0 and not contested:
                    d = (
                        dist_target[best_field, nr, nc]
                        if use_target
                        else dist_supply[best_field, nr, nc]
                    )
                    if d < best_next:
                        best_next = d
                        act = a + 1
            if (act == 0 or best_field < 0) and n_free > 0 and next_uniform(rng, b) < jitter:
                act = free_moves[int(next_uniform(rng, b) * n_free)]
            out[b, i] = act


class HeuristicPolicy:
    """Greedy supply → request shuttle policy over every deck of a :class:`DeckCore`.

    Args:
        core: the simulator whose state it reads.
        jitter: probability of a random free step when no step shortens the path.
        seed: seed of its own random stream (it never touches the env's streams).
    """

    def __init__(self, core: DeckCore, jitter: float = 0.3, seed: int | None = 0) -> None:
        self.core = core
        self.jitter = float(jitter)
        self.dist_supply = distance_fields(core.layout.static_obstacle, core.layout.supply_cells)
        self.dist_target = distance_fields(core.layout.static_obstacle, core.layout.target_cells)
        self.rng = deck_seeds(seed, core.num_envs, offset=10_000)
        self._out = np.zeros((core.num_envs, core.num_agents), np.int64)

    def __call__(self) -> np.ndarray:
        """Actions ``(B, N)`` for the current state of every deck."""
        c = self.core
        _heuristic_actions(
            c.pos, c.load, c.dyn, c.req_active, c.req_rem, c.req_open, c.req_due, c.t, c.static,
            c.is_supply, c.target_id, self.dist_supply, self.dist_target, c.cfg.capacity,
            c.cfg.load_quantum, self.jitter, self.rng, self._out,
        )  # fmt: skip
        return self._out.copy()
