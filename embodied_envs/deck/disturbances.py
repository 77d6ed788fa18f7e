"""Deck sway and sudden obstacles.

Sway: the deck rolls as ``theta(t) = A sin(2 pi f t)`` with ``t = step * step_seconds``. The roll
axis runs along the deck's columns (bow to stern), so gravity pulls across it, along the rows:
``theta > 0`` pulls towards increasing row index. A robot that drives this step slips with
probability ``min(1, slip_gain * |theta|)``: its move is replaced by one cell downhill (which may
itself collide). A load or unload fails (nothing is transferred, no reward event) with probability
``min(1, handling_fail_gain * |theta|)``. Robots sense ``theta / A`` and ``theta_dot / (2 pi f A)``
through their IMU channel.

Sudden obstacles: while fewer than ``max_dynamic_obstacles`` are on a deck, a new one appears
with probability ``obstacle_rate`` per step on a random free floor cell (never on an agent, a
supply point or an aircraft service point) and stays for a uniform number of steps in
``obstacle_duration``, then clears.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from embodied_envs.deck.rng import STREAM_OBSTACLE, draw_int, draw_uniform


@njit(cache=True, inline="always")
def roll_angle(t: int, amplitude: float, omega: float, dt: float) -> float:
    """theta(t) in radians for step ``t``."""
    return amplitude * math.sin(omega * t * dt)


@njit(cache=True, inline="always")
def roll_rate(t: int, amplitude: float, omega: float, dt: float) -> float:
    """theta_dot(t) in radians per second for step ``t``."""
    return amplitude * omega * math.cos(omega * t * dt)


#: Cells tried per spawn (rejection sampling); a crowded deck may skip a spawn.
SPAWN_ATTEMPTS = 32


@njit(cache=True)
def update_obstacles(
    b: int,
    key: np.ndarray,
    t: int,
    dyn: np.ndarray,
    obst: np.ndarray,
    walkable_floor: np.ndarray,
    occ: np.ndarray,
    rate: float,
    dur_lo: int,
    dur_hi: int,
) -> None:
    """Age deck ``b``'s dynamic obstacles by one step, clear the expired, maybe spawn one.

    ``obst[b, m] = (row, col, ttl)`` with ``ttl == 0`` for an empty slot; ``dyn[b]`` is the
    matching boolean grid; ``occ[b]`` holds the agent index per cell (-1 where empty). The draws
    are addressed by step ``t`` (see :mod:`embodied_envs.deck.rng`), so the candidate cells of a
    step are the same whatever the robots did; only a robot standing on one can veto it.
    """
    n_slots = obst.shape[1]
    free_slot = -1
    for m in range(n_slots):
        if obst[b, m, 2] > 0:
            obst[b, m, 2] -= 1
            if obst[b, m, 2] == 0:
                dyn[b, obst[b, m, 0], obst[b, m, 1]] = 0
                obst[b, m, 0] = 0
                obst[b, m, 1] = 0
        if obst[b, m, 2] == 0 and free_slot < 0:
            free_slot = m
    if free_slot < 0 or n_slots == 0:
        return
    k = key[b]
    if draw_uniform(k, t, STREAM_OBSTACLE, 0) >= rate:
        return
    h, w = walkable_floor.shape
    for m in range(SPAWN_ATTEMPTS):
        r = draw_int(k, t, STREAM_OBSTACLE, 2 + 2 * m, 0, h - 1)
        c = draw_int(k, t, STREAM_OBSTACLE, 3 + 2 * m, 0, w - 1)
        if walkable_floor[r, c] and occ[b, r, c] < 0 and dyn[b, r, c] == 0:
            obst[b, free_slot, 0] = r
            obst[b, free_slot, 1] = c
            obst[b, free_slot, 2] = draw_int(k, t, STREAM_OBSTACLE, 1, dur_lo, dur_hi)
            dyn[b, r, c] = 1
            return
