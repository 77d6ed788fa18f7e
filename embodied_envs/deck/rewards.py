"""The reward table as logged events, and the congestion term.

Each agent's reward at a step is ``events @ weights + congestion``: ``events`` counts, per
agent, how often each event of :data:`EVENT_NAMES` happened this step (``info["events"]``), and
``weights`` are the reward-table values in the same order. That identity is what makes every
reward traceable to its events.

Congestion (EDPF-BDR, §1.4)::

    r^s = delta * (delta_v * U(v, t - beta_l, t + beta_h) / n + delta_e * U((v1, v2), ...) / n)

``v`` is the agent's cell after its move; ``(v1, v2)`` the edge it just drove (no edge, ``U = 0``,
when it did not move). ``U`` counts *other* agents over the window: the past part from the
recorded positions of the last ``beta_l`` steps, the future part from the neighbours' predicted
trajectories over the next ``beta_h`` steps (constant-velocity: each agent repeats its last
executed move until a static obstacle or the deck edge stops it). ``delta < 0`` makes it a
penalty.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from embodied_envs.deck.config import DeckConfig

EVENT_NAMES = (
    "step",
    "deliver",
    "timeout",
    "collision_agent",
    "collision_obstacle",
    "overload",
    "efficient_load",
    "execution_error",
)
(
    EV_STEP,
    EV_DELIVER,
    EV_TIMEOUT,
    EV_COLL_AGENT,
    EV_COLL_OBST,
    EV_OVERLOAD,
    EV_EFFICIENT,
    EV_ERROR,
) = range(len(EVENT_NAMES))
NUM_EVENTS = len(EVENT_NAMES)


def event_weights(cfg: DeckConfig) -> np.ndarray:
    """The reward-table values in :data:`EVENT_NAMES` order (float64)."""
    r = cfg.rewards
    return np.array(
        [
            r.r_step,
            r.r_deliver,
            r.r_timeout,
            r.r_collision,
            r.r_collision,
            r.r_overload,
            r.r_efficient,
            r.r_error,
        ],
        dtype=np.float64,
    )


@njit(cache=True)
def predict_paths(
    b: int, pos: np.ndarray, last_move: np.ndarray, blocked: np.ndarray, horizon: int, out: np.ndarray
) -> None:
    """Constant-velocity predictions ``out[k, i] = (row, col)`` at ``t + 1 + k`` for deck ``b``."""
    n = pos.shape[1]
    h, w = blocked.shape
    for i in range(n):
        r = pos[b, i, 0]
        c = pos[b, i, 1]
        dr, dc = _move_delta(last_move[b, i])
        for k in range(horizon):
            nr = r + dr
            nc = c + dc
            if 0 <= nr < h and 0 <= nc < w and not blocked[nr, nc]:
                r = nr
                c = nc
            out[k, i, 0] = r
            out[k, i, 1] = c


@njit(cache=True, inline="always")
def _move_delta(code: int) -> tuple[int, int]:
    """Displacement of an executed-move code (0 none, 1 up, 2 down, 3 left, 4 right)."""
    if code == 1:
        return -1, 0
    if code == 2:
        return 1, 0
    if code == 3:
        return 0, -1
    if code == 4:
        return 0, 1
    return 0, 0


@njit(cache=True)
def congestion_term(
    b: int,
    pos: np.ndarray,
    prev: np.ndarray,
    hist: np.ndarray,
    beta_l: int,
    pred: np.ndarray,
    beta_h: int,
    delta: float,
    delta_v: float,
    delta_e: float,
    norm: float,
    out: np.ndarray,
) -> None:
    """Write r^s for every agent of deck ``b`` into ``out[b]``.

    ``pos`` are positions after this step's moves, ``prev`` before them; ``hist[b, k]`` the
    positions ``k`` steps before ``prev`` (``hist[b, 0]`` is ``prev`` itself).
    """
    n = pos.shape[1]
    for i in range(n):
        vr = pos[b, i, 0]
        vc = pos[b, i, 1]
        ur = prev[b, i, 0]
        uc = prev[b, i, 1]
        moved = vr != ur or vc != uc
        u_node = 0.0
        u_edge = 0.0
        for j in range(n):
            if j == i:
                continue
            # past: occupancy of v, traversals of {u, v}
            for k in range(beta_l):
                if hist[b, k, j, 0] == vr and hist[b, k, j, 1] == vc:
                    u_node += 1.0
                if moved and k + 1 < beta_l:
                    ar = hist[b, k + 1, j, 0]
                    ac = hist[b, k + 1, j, 1]
                    br = hist[b, k, j, 0]
                    bc = hist[b, k, j, 1]
                    if _same_edge(ar, ac, br, bc, ur, uc, vr, vc):
                        u_edge += 1.0
            # future: predicted occupancy of v and traversals of {u, v}
            pr = pos[b, j, 0]
            pc = pos[b, j, 1]
            for k in range(beta_h):
                qr = pred[k, j, 0]
                qc = pred[k, j, 1]
                if qr == vr and qc == vc:
                    u_node += 1.0
                if moved and _same_edge(pr, pc, qr, qc, ur, uc, vr, vc):
                    u_edge += 1.0
                pr = qr
                pc = qc
        out[b, i] = delta * (delta_v * u_node / norm + delta_e * u_edge / norm)


@njit(cache=True, inline="always")
def _same_edge(ar: int, ac: int, br: int, bc: int, ur: int, uc: int, vr: int, vc: int) -> bool:
    """True when the move a->b runs along the undirected edge {u, v} (a != b)."""
    if ar == br and ac == bc:
        return False
    fwd = ar == ur and ac == uc and br == vr and bc == vc
    bwd = ar == vr and ac == vc and br == ur and bc == uc
    return fwd or bwd
