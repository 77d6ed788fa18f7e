"""The batched deck simulator: state arrays for B decks and the compiled step.

All decks of a batch live in ``(B, ...)`` NumPy arrays. One step is one call into a numba kernel
that runs the decks in parallel (``prange``) and, inside a deck, the agents in compiled loops, so
no Python code runs per deck or per agent. The rules it implements are the ones written in
``docs/deck_swarm.md``; the order of one step is:

1. sway: each driving agent may slip one cell downhill instead (``disturbances``);
2. moves: off-deck / obstacle moves are blocked (obstacle collision), then swap conflicts, then
   vertex conflicts (iterated until no agent enters an occupied or contested cell) are blocked
   (agent collisions); following into a cell that is being vacated is allowed;
3. load / unload on the agent's cell (overload, efficient load, execution errors, deliveries);
4. requests: open requests whose window closes now time out, empty aircraft may issue new ones;
5. congestion term (and the optional shaping term), rewards = events @ weights + congestion
   + shaping;
6. time advances, dynamic obstacles age, clear and appear.

State and scratch: :attr:`DeckCore.STATE_ARRAYS` is the simulation; everything else per deck is a
scratch buffer (``occ`` all -1 and ``cnt`` all 0 between calls, ``blocked``/``tgt``/``pred``
rewritten before they are read). A scratch value that survives its step is a hidden obstacle
(the bug fixed in f7365ad), so :func:`reset_deck` rewrites them too and the tests check a reused
core against a fresh one.
"""

from __future__ import annotations

import os
from typing import Any

import numba
import numpy as np
from numba import njit, prange

from embodied_envs.deck.config import DeckConfig, DeckConfigError
from embodied_envs.deck.disturbances import roll_angle, update_obstacles
from embodied_envs.deck.layout import (
    FLOOR,
    SPAWN,
    SUPPLY,
    UNREACHABLE,
    Layout,
    distance_fields,
    load_layout,
)
from embodied_envs.deck.observations import (
    NUM_CHANNELS,
    NUM_PROPRIO,
    observe_batch_parallel,
    observe_batch_serial,
    state_batch_parallel,
    state_batch_serial,
    state_size,
)
from embodied_envs.deck.rewards import (
    EV_COLL_AGENT,
    EV_COLL_OBST,
    EV_DELIVER,
    EV_EFFICIENT,
    EV_ERROR,
    EV_OVERLOAD,
    EV_STEP,
    EV_TIMEOUT,
    NUM_EVENTS,
    congestion_term,
    event_weights,
    predict_paths,
)
from embodied_envs.deck.rng import (
    REQUEST_DRAWS,
    STREAM_HANDLING,
    STREAM_REQUEST,
    STREAM_SLIP,
    STREAM_SPAWN,
    deck_seeds,
    draw_int,
    draw_uniform,
    episode_key,
)
from embodied_envs.typechecks import is_int

# numba's OpenMP layer spin-waits: on a machine whose cores are busy with anything else (a
# learner, a second env) the parallel step slowed ~40x in our measurements, while the workqueue
# layer degrades gracefully. A user's explicit NUMBA_THREADING_LAYER wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

# ---------------------------------------------------------------------------- actions
ACTION_NAMES = ("wait", "up", "down", "left", "right", "load", "unload", "signal")
WAIT, UP, DOWN, LEFT, RIGHT, LOAD, UNLOAD, SIGNAL = range(len(ACTION_NAMES))
NUM_ACTIONS = len(ACTION_NAMES)

# ---------------------------------------------------------------------------- episode statistics
STAT_NAMES = (
    "requests_issued",
    "requests_delivered",
    "requests_timed_out",
    "collisions_agent",
    "collisions_obstacle",
    "unloads",
    "ammo_drawn",
    "ammo_delivered",
    "slips",
    "handling_failures",
    "overloads",
    "execution_errors",
    "efficient_loads",
    "collision_events_agent",
)
(
    ST_ISSUED,
    ST_SUCCESS,
    ST_TIMEOUT,
    ST_COLL_AGENT,
    ST_COLL_OBST,
    ST_UNLOADS,
    ST_DRAWN,
    ST_DELIVERED,
    ST_SLIPS,
    ST_HANDLING_FAIL,
    ST_OVERLOAD,
    ST_ERROR,
    ST_EFFICIENT,
    ST_CONFLICTS,
) = range(len(STAT_NAMES))
NUM_STATS = len(STAT_NAMES)

# ---------------------------------------------------------------------------- kernel parameters
(
    IP_CAPACITY,
    IP_QUANTUM,
    IP_MAX_CYCLES,
    IP_AMT_LO,
    IP_AMT_HI,
    IP_WIN_LO,
    IP_WIN_HI,
    IP_LEAD_LO,
    IP_LEAD_HI,
    IP_BETA_L,
    IP_BETA_H,
    IP_CONGESTION,
    IP_OBSTACLES,
    IP_DUR_LO,
    IP_DUR_HI,
    IP_INITIAL_REQUESTS,
) = range(16)
(
    FP_REQUEST_RATE,
    FP_EFFICIENT,
    FP_AMPLITUDE,
    FP_OMEGA,
    FP_DT,
    FP_SLIP_GAIN,
    FP_FAIL_GAIN,
    FP_OBSTACLE_RATE,
    FP_DELTA,
    FP_DELTA_V,
    FP_DELTA_E,
    FP_NORM,
    FP_SHAPING,
    FP_TRIP,
) = range(14)


def kernel_params(cfg: DeckConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pack a config into the integer and float parameter vectors the kernels read."""
    ip = np.array(
        [
            cfg.capacity,
            cfg.load_quantum,
            cfg.max_cycles,
            *cfg.request_amount,
            *cfg.request_window,
            *cfg.request_lead,
            cfg.congestion_beta_l,
            cfg.congestion_beta_h,
            int(cfg.congestion),
            int(cfg.disturbance == "obstacles"),
            *cfg.obstacle_duration,
            int(cfg.initial_requests),
        ],
        dtype=np.int64,
    )
    fp = np.array(
        [
            cfg.request_rate,
            cfg.efficient_fraction,
            cfg.sway_amplitude_rad,
            2.0 * np.pi * cfg.sway_frequency_hz,
            cfg.step_seconds,
            cfg.slip_gain,
            cfg.handling_fail_gain,
            cfg.obstacle_rate,
            cfg.congestion_delta,
            cfg.congestion_delta_v,
            cfg.congestion_delta_e,
            cfg.norm,
            cfg.shaping,
            0.0,  # FP_TRIP, set by DeckCore from the layout (supply -> aircraft distance)
        ],
        dtype=np.float64,
    )
    return ip, fp


# ============================================================================ kernels
@njit(cache=True)
def _issue_request(b, k, t_now, req_active, req_amount, req_rem, req_open, req_due, key, ip, stats):
    """Maybe issue a new request at aircraft ``k`` (its slot is empty) after step ``t_now``.

    Its parameters are the draws addressed ``(t_now, STREAM_REQUEST, 4k + 1..3)``: aircraft k's
    request of step t is the same in every episode with this key, whoever delivered what before.
    """
    q = REQUEST_DRAWS * k
    amount = draw_int(key[b], t_now, STREAM_REQUEST, q + 1, ip[IP_AMT_LO], ip[IP_AMT_HI])
    lead = draw_int(key[b], t_now, STREAM_REQUEST, q + 2, ip[IP_LEAD_LO], ip[IP_LEAD_HI])
    window = draw_int(key[b], t_now, STREAM_REQUEST, q + 3, ip[IP_WIN_LO], ip[IP_WIN_HI])
    t_open = t_now + 1 + lead
    t_due = t_open + window - 1
    if t_due > ip[IP_MAX_CYCLES] - 1:
        return  # it could not close inside the episode: never issued, so none is censored
    req_active[b, k] = 1
    req_amount[b, k] = amount
    req_rem[b, k] = amount
    req_open[b, k] = t_open
    req_due[b, k] = t_due
    stats[b, ST_ISSUED] += 1


@njit(cache=True)
def potential(b, i, pos, load, req_active, req_rem, req_due, now, dist_supply, dist_target, trip):
    """Shaping potential Φ of agent i: minus its remaining trip length, in cells.

    Empty: distance to the nearest supply point plus ``trip`` (the layout's mean supply-to-aircraft
    distance). Loaded: distance to the nearest aircraft with an active request still owed
    (``trip`` when there is none). So loading keeps Φ level, driving towards the goal raises it,
    and the drop comes at delivery, where +3 is paid.
    """
    r = pos[b, i, 0]
    c = pos[b, i, 1]
    if load[b, i] == 0:
        return -(dist_supply[r, c] + trip)
    best = trip
    for k in range(req_active.shape[1]):
        if req_active[b, k] and req_rem[b, k] > 0 and req_due[b, k] >= now:
            best = min(best, float(dist_target[k, r, c]))
    return -best


@njit(cache=True)
def reset_deck(
    b, pos, prev, load, last_move, signal, hist, dyn, obst, req_active, req_amount, req_rem,
    req_open, req_due, t, root, episode, key, spawn, occ, cnt, blocked, tgt, pred, scratch, ip,
    stats, cum_reward, events, cong, rewards, shaping, phi,
):  # fmt: skip
    """Start a new episode on deck ``b`` (agents on distinct random spawn cells, no load).

    Every array of the deck, scratch ones included, is rewritten: nothing of an earlier episode
    survives a reset (a reused core equals a fresh one seeded alike).
    """
    n = pos.shape[1]
    n_spawn = spawn.shape[0]
    key[b] = episode_key(root[b], episode[b])
    episode[b] += 1
    for s in range(n_spawn):
        scratch[b, s] = s
    for i in range(n):  # partial Fisher-Yates: N distinct spawn cells
        j = draw_int(key[b], -1, STREAM_SPAWN, i, i, n_spawn - 1)
        tmp = scratch[b, i]
        scratch[b, i] = scratch[b, j]
        scratch[b, j] = tmp
        pos[b, i, 0] = spawn[scratch[b, i], 0]
        pos[b, i, 1] = spawn[scratch[b, i], 1]
        prev[b, i, 0] = pos[b, i, 0]
        prev[b, i, 1] = pos[b, i, 1]
        load[b, i] = 0
        last_move[b, i] = 0
        signal[b, i] = 0
        for k in range(hist.shape[1]):
            hist[b, k, i, 0] = pos[b, i, 0]
            hist[b, k, i, 1] = pos[b, i, 1]
        cum_reward[b, i] = 0.0
        cong[b, i] = 0.0
        rewards[b, i] = 0.0
        shaping[b, i] = 0.0
        phi[b, i] = 0.0
        blocked[b, i] = 0
        for e in range(NUM_EVENTS):
            events[b, i, e] = 0
    dyn[b, :, :] = 0
    obst[b, :, :] = 0
    occ[b, :, :] = -1
    cnt[b, :, :] = 0
    tgt[b, :, :] = 0
    pred[b, :, :, :] = 0
    stats[b, :] = 0
    t[b] = 0
    for k in range(req_active.shape[1]):
        req_active[b, k] = 0
        req_amount[b, k] = 0
        req_rem[b, k] = 0
        req_open[b, k] = 0
        req_due[b, k] = 0
        if ip[IP_INITIAL_REQUESTS]:
            _issue_request(b, k, -1, req_active, req_amount, req_rem, req_open, req_due, key, ip, stats)


@njit(cache=True)
def step_deck(
    b, actions, pos, prev, load, last_move, signal, hist, dyn, obst, req_active, req_amount,
    req_rem, req_open, req_due, t, key, static, walkable_floor, is_supply, target_id, occ, cnt,
    blocked, tgt, pred, ip, fp, weights, events, cong, rewards, stats, cum_reward, dist_supply, dist_target,
    shaping, phi,
):  # fmt: skip
    """Advance deck ``b`` by one step under ``actions[b]`` (see the module docstring)."""
    n = pos.shape[1]
    h, w = static.shape
    now = t[b]
    cap = ip[IP_CAPACITY]
    theta = roll_angle(now, fp[FP_AMPLITUDE], fp[FP_OMEGA], fp[FP_DT])
    abs_theta = abs(theta)
    p_slip = min(1.0, fp[FP_SLIP_GAIN] * abs_theta)
    p_fail = min(1.0, fp[FP_FAIL_GAIN] * abs_theta)
    downhill = 1 if theta > 0 else -1
    shape_scale = fp[FP_SHAPING]
    if shape_scale != 0.0:
        for i in range(n):
            phi[b, i] = potential(b, i, pos, load, req_active, req_rem, req_due, now, dist_supply,
                                  dist_target, fp[FP_TRIP])  # fmt: skip

    # ---- 0. bookkeeping: events, history of positions
    for i in range(n):
        for e in range(NUM_EVENTS):
            events[b, i, e] = 0
        events[b, i, EV_STEP] = 1
        signal[b, i] = 1 if actions[b, i] == 7 else 0
        prev[b, i, 0] = pos[b, i, 0]
        prev[b, i, 1] = pos[b, i, 1]
        occ[b, pos[b, i, 0], pos[b, i, 1]] = i
    for k in range(hist.shape[1] - 1, 0, -1):
        for i in range(n):
            hist[b, k, i, 0] = hist[b, k - 1, i, 0]
            hist[b, k, i, 1] = hist[b, k - 1, i, 1]
    for i in range(n):
        hist[b, 0, i, 0] = pos[b, i, 0]
        hist[b, 0, i, 1] = pos[b, i, 1]

    # ---- 1-2. intended moves, slips, obstacle collisions
    for i in range(n):
        a = actions[b, i]
        dr = 0
        dc = 0
        if a == 1:
            dr = -1
        elif a == 2:
            dr = 1
        elif a == 3:
            dc = -1
        elif a == 4:
            dc = 1
        if (dr != 0 or dc != 0) and p_slip > 0.0:
            if draw_uniform(key[b], now, STREAM_SLIP, i) < p_slip:
                dr = downhill
                dc = 0
                stats[b, ST_SLIPS] += 1
        r = pos[b, i, 0] + dr
        c = pos[b, i, 1] + dc
        if dr != 0 or dc != 0:
            if r < 0 or r >= h or c < 0 or c >= w or static[r, c] or dyn[b, r, c]:
                events[b, i, EV_COLL_OBST] = 1
                r = pos[b, i, 0]
                c = pos[b, i, 1]
        tgt[b, i, 0] = r
        tgt[b, i, 1] = c

    # swap conflicts: i and j trade cells
    for i in range(n):
        if tgt[b, i, 0] == pos[b, i, 0] and tgt[b, i, 1] == pos[b, i, 1]:
            continue
        j = occ[b, tgt[b, i, 0], tgt[b, i, 1]]
        if j >= 0 and j != i and tgt[b, j, 0] == pos[b, i, 0] and tgt[b, j, 1] == pos[b, i, 1]:
            events[b, i, EV_COLL_AGENT] = 1
            events[b, j, EV_COLL_AGENT] = 1
            stats[b, ST_CONFLICTS] += 1  # one conflict event per swapping pair
            tgt[b, i, 0] = pos[b, i, 0]
            tgt[b, i, 1] = pos[b, i, 1]
            tgt[b, j, 0] = pos[b, j, 0]
            tgt[b, j, 1] = pos[b, j, 1]

    # vertex conflicts: nobody may enter a cell that another agent ends up in. Each round counts
    # the claims on every target cell, marks the movers into a cell claimed twice, clears the
    # counts (at the targets they were made on, before any target moves: ``cnt`` is all zero
    # between rounds and between steps) and only then sends the marked movers back.
    changed = True
    while changed:
        changed = False
        for i in range(n):
            cnt[b, tgt[b, i, 0], tgt[b, i, 1]] += 1
        for i in range(n):
            moving = tgt[b, i, 0] != pos[b, i, 0] or tgt[b, i, 1] != pos[b, i, 1]
            blocked[b, i] = 1 if (moving and cnt[b, tgt[b, i, 0], tgt[b, i, 1]] > 1) else 0
        for i in range(n):
            if blocked[b, i] and cnt[b, tgt[b, i, 0], tgt[b, i, 1]] > 1:
                stats[b, ST_CONFLICTS] += 1  # one conflict event per contested cell and round
                cnt[b, tgt[b, i, 0], tgt[b, i, 1]] = 1
        for i in range(n):
            cnt[b, tgt[b, i, 0], tgt[b, i, 1]] = 0
        for i in range(n):
            if blocked[b, i]:
                events[b, i, EV_COLL_AGENT] = 1
                tgt[b, i, 0] = pos[b, i, 0]
                tgt[b, i, 1] = pos[b, i, 1]
                changed = True

    # apply the moves
    for i in range(n):
        occ[b, pos[b, i, 0], pos[b, i, 1]] = -1
    for i in range(n):
        dr = tgt[b, i, 0] - pos[b, i, 0]
        dc = tgt[b, i, 1] - pos[b, i, 1]
        if dr == -1:
            last_move[b, i] = 1
        elif dr == 1:
            last_move[b, i] = 2
        elif dc == -1:
            last_move[b, i] = 3
        elif dc == 1:
            last_move[b, i] = 4
        else:
            last_move[b, i] = 0
        pos[b, i, 0] = tgt[b, i, 0]
        pos[b, i, 1] = tgt[b, i, 1]
        occ[b, pos[b, i, 0], pos[b, i, 1]] = i
        if events[b, i, EV_COLL_OBST]:
            events[b, i, EV_COLL_AGENT] = 0  # one collision per agent and step
            stats[b, ST_COLL_OBST] += 1
        elif events[b, i, EV_COLL_AGENT]:
            stats[b, ST_COLL_AGENT] += 1

    # ---- 3. load / unload
    eff_level = fp[FP_EFFICIENT] * cap
    for i in range(n):
        a = actions[b, i]
        if a != 5 and a != 6:
            continue
        r = pos[b, i, 0]
        c = pos[b, i, 1]
        if a == 5:
            if not is_supply[r, c]:
                events[b, i, EV_ERROR] = 1
                stats[b, ST_ERROR] += 1
                continue
            if p_fail > 0.0 and draw_uniform(key[b], now, STREAM_HANDLING, i) < p_fail:
                stats[b, ST_HANDLING_FAIL] += 1
                continue
            before = load[b, i]
            after = before + ip[IP_QUANTUM]
            overload = after > cap
            if overload:
                after = cap
                events[b, i, EV_OVERLOAD] = 1
                stats[b, ST_OVERLOAD] += 1
            load[b, i] = after
            stats[b, ST_DRAWN] += after - before
            if before <= eff_level < after and not overload:  # an overload is never efficient
                events[b, i, EV_EFFICIENT] = 1
                stats[b, ST_EFFICIENT] += 1
        else:
            k = target_id[r, c]
            if (
                k < 0
                or load[b, i] == 0
                or req_active[b, k] == 0
                or now < req_open[b, k]
                or now > req_due[b, k]
            ):
                events[b, i, EV_ERROR] = 1
                stats[b, ST_ERROR] += 1
                continue
            if p_fail > 0.0 and draw_uniform(key[b], now, STREAM_HANDLING, i) < p_fail:
                stats[b, ST_HANDLING_FAIL] += 1
                continue
            d = min(load[b, i], req_rem[b, k])
            load[b, i] -= d
            req_rem[b, k] -= d
            stats[b, ST_DELIVERED] += d
            stats[b, ST_UNLOADS] += 1
            if req_rem[b, k] == 0:
                events[b, i, EV_DELIVER] = 1
                stats[b, ST_SUCCESS] += 1
                req_active[b, k] = 0

    # ---- 4. requests: timeouts (shared by the whole team), then arrivals
    n_timeouts = 0
    for k in range(req_active.shape[1]):
        if req_active[b, k] and req_due[b, k] == now:
            req_active[b, k] = 0
            n_timeouts += 1
    if n_timeouts > 0:
        stats[b, ST_TIMEOUT] += n_timeouts
        for i in range(n):
            events[b, i, EV_TIMEOUT] = n_timeouts
    for k in range(req_active.shape[1]):
        arrival = draw_uniform(key[b], now, STREAM_REQUEST, REQUEST_DRAWS * k)
        if req_active[b, k] == 0 and arrival < fp[FP_REQUEST_RATE]:
            _issue_request(b, k, now, req_active, req_amount, req_rem, req_open, req_due, key, ip, stats)

    # ---- 5. congestion and rewards
    if ip[IP_CONGESTION]:
        predict_paths(b, pos, last_move, static, ip[IP_BETA_H], pred[b])
        congestion_term(
            b, pos, prev, hist, ip[IP_BETA_L], pred[b], ip[IP_BETA_H],
            fp[FP_DELTA], fp[FP_DELTA_V], fp[FP_DELTA_E], fp[FP_NORM], cong,
        )  # fmt: skip
    norm_len = h + w
    for i in range(n):
        rew = 0.0
        for e in range(NUM_EVENTS):
            rew += weights[e] * events[b, i, e]
        if ip[IP_CONGESTION]:
            rew += cong[b, i]
        else:
            cong[b, i] = 0.0
        if shape_scale != 0.0:
            phi_next = potential(b, i, pos, load, req_active, req_rem, req_due, now + 1,
                                 dist_supply, dist_target, fp[FP_TRIP])  # fmt: skip
            shaping[b, i] = shape_scale * (phi_next - phi[b, i]) / norm_len
            rew += shaping[b, i]
        else:
            shaping[b, i] = 0.0
        rewards[b, i] = rew
        cum_reward[b, i] += rew

    # ---- 6. time, obstacles
    t[b] = now + 1
    if ip[IP_OBSTACLES]:
        update_obstacles(
            b, key, now, dyn, obst, walkable_floor, occ, fp[FP_OBSTACLE_RATE], ip[IP_DUR_LO], ip[IP_DUR_HI]
        )
    for i in range(n):
        occ[b, pos[b, i, 0], pos[b, i, 1]] = -1


@njit(cache=True, parallel=True)
def _step_batch_parallel(
    active, actions, pos, prev, load, last_move, signal, hist, dyn, obst, req_active, req_amount,
    req_rem, req_open, req_due, t, key, static, walkable_floor, is_supply, target_id, occ, cnt,
    blocked, tgt, pred, ip, fp, weights, events, cong, rewards, stats, cum_reward, dist_supply, dist_target,
    shaping, phi,
):  # fmt: skip
    for b in prange(pos.shape[0]):
        if active[b]:
            step_deck(
                b, actions, pos, prev, load, last_move, signal, hist, dyn, obst, req_active,
                req_amount, req_rem, req_open, req_due, t, key, static, walkable_floor, is_supply,
                target_id, occ, cnt, blocked, tgt, pred, ip, fp, weights, events, cong, rewards, stats,
                cum_reward, dist_supply, dist_target, shaping, phi,
            )  # fmt: skip


@njit(cache=True)
def _step_batch_serial(
    active, actions, pos, prev, load, last_move, signal, hist, dyn, obst, req_active, req_amount,
    req_rem, req_open, req_due, t, key, static, walkable_floor, is_supply, target_id, occ, cnt,
    blocked, tgt, pred, ip, fp, weights, events, cong, rewards, stats, cum_reward, dist_supply, dist_target,
    shaping, phi,
):  # fmt: skip
    for b in range(pos.shape[0]):
        if active[b]:
            step_deck(
                b, actions, pos, prev, load, last_move, signal, hist, dyn, obst, req_active,
                req_amount, req_rem, req_open, req_due, t, key, static, walkable_floor, is_supply,
                target_id, occ, cnt, blocked, tgt, pred, ip, fp, weights, events, cong, rewards, stats,
                cum_reward, dist_supply, dist_target, shaping, phi,
            )  # fmt: skip


@njit(cache=True)
def _reset_batch(
    which, pos, prev, load, last_move, signal, hist, dyn, obst, req_active, req_amount, req_rem,
    req_open, req_due, t, root, episode, key, spawn, occ, cnt, blocked, tgt, pred, scratch, ip,
    stats, cum_reward, events, cong, rewards, shaping, phi,
):  # fmt: skip
    for b in range(pos.shape[0]):
        if which[b]:
            reset_deck(
                b, pos, prev, load, last_move, signal, hist, dyn, obst, req_active, req_amount,
                req_rem, req_open, req_due, t, root, episode, key, spawn, occ, cnt, blocked, tgt,
                pred, scratch, ip, stats, cum_reward, events, cong, rewards, shaping, phi,
            )  # fmt: skip


# ============================================================================ Python façade
#: Below this many decks the serial kernel is faster than starting threads.
PARALLEL_MIN_DECKS = 16


class DeckCore:
    """The state of ``num_envs`` decks and the compiled transition; the views build on it.

    Args:
        num_envs: number of decks B stepped together.
        **kwargs: deck settings (see :class:`~embodied_envs.deck.config.DeckConfig`).

    After :meth:`reset` / :meth:`step`, :attr:`rewards` ``(B, N)``, :attr:`events` ``(B, N, E)``,
    :attr:`congestion` ``(B, N)``, :attr:`shaping` ``(B, N)`` and :attr:`stats` ``(B, STATS)`` describe the last step and the
    running episode; :meth:`observe` writes observations.
    """

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        if not is_int(num_envs) or num_envs < 1:
            raise DeckConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.cfg = DeckConfig.from_kwargs(**kwargs)
        self.layout: Layout = load_layout(self.cfg.layout)
        self.num_envs = num_envs
        self._init_static()
        self._alloc()
        self._seeded = False

    # ------------------------------------------------------------------ setup
    def _init_static(self) -> None:
        lay, cfg = self.layout, self.cfg
        h, w = lay.shape
        self.static = lay.static_obstacle.astype(np.uint8)
        self.walkable_floor = np.isin(lay.kind, (FLOOR, SPAWN)).astype(np.uint8)
        self.is_supply = (lay.kind == SUPPLY).astype(np.uint8)
        self.target_id = np.full((h, w), -1, dtype=np.int32)
        for k, (r, c) in enumerate(lay.target_cells):
            self.target_id[r, c] = k
        spawn = lay.spawn_cells if len(lay.spawn_cells) >= cfg.num_agents else lay.free_floor_cells
        if len(spawn) < cfg.num_agents:
            raise DeckConfigError(
                f"num_agents={cfg.num_agents} does not fit layout {lay.name!r}: it has only "
                f"{len(spawn)} free floor cells to start on"
            )
        self.spawn = np.ascontiguousarray(spawn, dtype=np.int32)
        self.num_aircraft = len(lay.target_cells)
        self.ip, self.fp = kernel_params(cfg)
        self.weights = event_weights(cfg)
        self.dist_supply = distance_fields(lay.static_obstacle, lay.supply_cells).min(axis=0)
        self.dist_target = distance_fields(lay.static_obstacle, lay.target_cells)
        trip = self.dist_supply[lay.target_cells[:, 0], lay.target_cells[:, 1]]
        self.fp[FP_TRIP] = float(trip[trip < UNREACHABLE].mean()) if (trip < UNREACHABLE).any() else 0.0

    def _alloc(self) -> None:
        b, n, a, cfg = self.num_envs, self.cfg.num_agents, self.num_aircraft, self.cfg
        h, w = self.layout.shape
        self.pos = np.zeros((b, n, 2), np.int32)
        self.prev = np.zeros((b, n, 2), np.int32)
        self.load = np.zeros((b, n), np.int32)
        self.last_move = np.zeros((b, n), np.int8)
        self.signal = np.zeros((b, n), np.uint8)
        self.hist = np.zeros((b, max(1, cfg.congestion_beta_l), n, 2), np.int32)
        self.dyn = np.zeros((b, h, w), np.uint8)
        self.obst = np.zeros((b, cfg.max_dynamic_obstacles, 3), np.int32)
        self.req_active = np.zeros((b, a), np.uint8)
        self.req_amount = np.zeros((b, a), np.int32)
        self.req_rem = np.zeros((b, a), np.int32)
        self.req_open = np.zeros((b, a), np.int32)
        self.req_due = np.zeros((b, a), np.int32)
        self.t = np.zeros(b, np.int32)
        self.seed_root = np.zeros(b, np.uint64)  # per-deck root of the random draws (seed, b)
        self.episode_count = np.zeros(b, np.int64)  # episodes started since the last seed
        self.episode_key = np.zeros(b, np.uint64)  # key of the running episode's draws
        self.occ = np.full((b, h, w), -1, np.int32)
        self.cnt = np.zeros((b, h, w), np.int32)
        self.blocked = np.zeros((b, n), np.uint8)
        self.tgt = np.zeros((b, n, 2), np.int32)
        self.pred = np.zeros((b, max(1, cfg.congestion_beta_h), n, 2), np.int32)
        self.scratch = np.zeros((b, len(self.spawn)), np.int32)
        self.events = np.zeros((b, n, NUM_EVENTS), np.int32)
        self.congestion = np.zeros((b, n), np.float64)
        self.shaping = np.zeros((b, n), np.float64)
        self._phi = np.zeros((b, n), np.float64)
        self.rewards = np.zeros((b, n), np.float64)
        self.cum_reward = np.zeros((b, n), np.float64)
        self.stats = np.zeros((b, NUM_STATS), np.int64)
        self._all = np.ones(b, np.bool_)
        self._none = np.zeros(b, np.bool_)
        # observation buffers, rewritten in place by observe()
        side = 2 * cfg.view_radius + 1
        self.view = np.zeros((b, n, cfg.frame_stack, NUM_CHANNELS, side, side), np.float32)
        self.proprio = np.zeros((b, n, NUM_PROPRIO), np.float32)
        self._mask = np.zeros((b, n, 8), np.uint8)
        self.state_dim = state_size(h, w, n, a, self.num_past_steps, cfg.max_dynamic_obstacles)
        self._state = np.zeros((b, self.state_dim), np.float32)
        self.supply_cells = np.ascontiguousarray(self.layout.supply_cells, dtype=np.int32)
        self.target_cells = np.ascontiguousarray(self.layout.target_cells, dtype=np.int32)

    # ------------------------------------------------------------------ API
    @property
    def num_agents(self) -> int:
        """N, the number of robots on each deck."""
        return self.cfg.num_agents

    @property
    def num_past_steps(self) -> int:
        """Past positions per robot in :meth:`state` (beta_l - 1: what the congestion term reads)."""
        return max(0, self.cfg.congestion_beta_l - 1)

    def seed(self, seed: int | None) -> None:
        """Reseed every deck's random stream (deck ``b`` gets stream ``(seed, b)``)."""
        self.seed_root[:] = deck_seeds(seed, self.num_envs)
        self.episode_count[:] = 0
        self._seeded = True

    def reset(self, seed: int | None = None, which: np.ndarray | None = None) -> None:
        """Start new episodes on all decks, or on the decks where ``which`` is True.

        With ``seed`` every deck is reseeded first (its next episode is episode 0 of the seed);
        without it each deck starts its next episode of the seed, so automatic partial resets
        stay reproducible (see :mod:`embodied_envs.deck.rng`).
        """
        if seed is not None or not self._seeded:
            self.seed(seed)
        mask = self._all if which is None else np.asarray(which, dtype=np.bool_).reshape(-1)
        _reset_batch(
            mask, self.pos, self.prev, self.load, self.last_move, self.signal, self.hist,
            self.dyn, self.obst, self.req_active, self.req_amount, self.req_rem, self.req_open,
            self.req_due, self.t, self.seed_root, self.episode_count, self.episode_key,
            self.spawn, self.occ, self.cnt, self.blocked, self.tgt, self.pred, self.scratch,
            self.ip, self.stats, self.cum_reward, self.events, self.congestion, self.rewards,
            self.shaping, self._phi,
        )  # fmt: skip
        self._state[mask] = 0.0
        self.observe(which=mask, fresh=mask)

    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> None:
        """Advance every deck (or the ``active`` ones) by one step.

        Args:
            actions: integer array of shape ``(B, N)`` with values in ``[0, 8)``.
        Raises:
            ValueError: for a wrong shape, dtype or an action outside ``[0, 8)``.
        """
        acts = self.check_actions(actions)
        mask = self._all if active is None else np.asarray(active, dtype=np.bool_).reshape(-1)
        kernel = _step_batch_parallel if self.num_envs >= PARALLEL_MIN_DECKS else _step_batch_serial
        kernel(
            mask, acts, self.pos, self.prev, self.load, self.last_move, self.signal, self.hist,
            self.dyn, self.obst, self.req_active, self.req_amount, self.req_rem, self.req_open,
            self.req_due, self.t, self.episode_key, self.static, self.walkable_floor, self.is_supply,
            self.target_id, self.occ, self.cnt, self.blocked, self.tgt, self.pred, self.ip, self.fp,
            self.weights, self.events, self.congestion, self.rewards, self.stats,
            self.cum_reward, self.dist_supply, self.dist_target, self.shaping, self._phi,
        )  # fmt: skip
        self.observe(which=mask)

    def observe(self, which: np.ndarray | None = None, fresh: np.ndarray | None = None) -> None:
        """Rewrite :attr:`view`, :attr:`proprio` and :attr:`action_mask` for the ``which`` decks.

        ``fresh`` decks (just reset) get their whole frame stack filled with the first frame.
        """
        cfg = self.cfg
        kernel = observe_batch_parallel if self.num_envs >= PARALLEL_MIN_DECKS else observe_batch_serial
        kernel(
            self._all if which is None else which, self._none if fresh is None else fresh,
            self.pos, self.load, self.last_move, self.signal, self.hist, self.dyn,
            self.req_active, self.req_rem, self.req_open, self.req_due, self.t, self.static,
            self.is_supply, self.target_id, self.supply_cells, self.target_cells, self.occ,
            self.pred, cfg.capacity, cfg.congestion_beta_l,
            cfg.congestion_beta_h, self.fp[FP_AMPLITUDE], self.fp[FP_OMEGA], self.fp[FP_DT],
            cfg.view_radius, self.view, self.proprio, self._mask,
        )  # fmt: skip

    @property
    def action_mask(self) -> np.ndarray:
        """``(B, N, 8)`` bool: actions that are valid now (a view of the internal buffer)."""
        return self._mask.view(np.bool_)

    def state(self) -> np.ndarray:
        """``(B, state_dim)`` float32 global state for a centralised critic (a fresh array)."""
        cfg = self.cfg
        kernel = state_batch_parallel if self.num_envs >= PARALLEL_MIN_DECKS else state_batch_serial
        kernel(
            self.pos, self.load, self.last_move, self.signal, self.hist, self.num_past_steps,
            self.dyn, self.obst, self.req_active, self.req_rem, self.req_open, self.req_due, self.t,
            self.static, self.is_supply, self.target_cells, cfg.capacity, cfg.request_amount[1],
            max(1, cfg.request_lead[1] + 1), max(1, cfg.request_lead[1] + cfg.request_window[1]),
            cfg.max_cycles, cfg.obstacle_duration[1], self.fp[FP_AMPLITUDE], self.fp[FP_OMEGA],
            self.fp[FP_DT], self._state,
        )  # fmt: skip
        return self._state.copy()

    #: The arrays that make up the simulation (everything else is a scratch buffer rewritten
    #: before it is read, or a constant of the layout and config).
    STATE_ARRAYS = (
        "pos", "prev", "load", "last_move", "signal", "hist", "dyn", "obst", "req_active",
        "req_amount", "req_rem", "req_open", "req_due", "t", "seed_root", "episode_count",
        "episode_key", "events", "congestion", "shaping", "rewards", "cum_reward", "stats",
        "view", "proprio", "_mask",
    )  # fmt: skip

    def get_state(self) -> dict[str, Any]:
        """A snapshot of every deck (copies): :meth:`set_state` on a core built with the same
        settings continues exactly from here (checkpoints, branching rollouts)."""
        snap: dict[str, Any] = {name: getattr(self, name).copy() for name in self.STATE_ARRAYS}
        snap["seeded"] = self._seeded
        return snap

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot in place.

        Raises:
            ValueError: when an array is missing or its shape or dtype differs (a snapshot of a
                core with other settings).
        """
        missing = [name for name in (*self.STATE_ARRAYS, "seeded") if name not in state]
        if missing:
            raise ValueError(f"deck state snapshot lacks {missing}; take it with get_state()")
        for name in self.STATE_ARRAYS:
            mine, theirs = getattr(self, name), np.asarray(state[name])
            if mine.shape != theirs.shape or mine.dtype != theirs.dtype:
                raise ValueError(
                    f"deck state snapshot: {name} is {theirs.dtype}{theirs.shape}, this core has "
                    f"{mine.dtype}{mine.shape}; restore it into a core built with the same settings"
                )
        for name in self.STATE_ARRAYS:
            getattr(self, name)[...] = state[name]
        self._seeded = bool(state["seeded"])

    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate and convert ``actions`` to a contiguous ``(B, N)`` int64 array.

        The shape must be ``(B, N)``; a single deck also takes ``(N,)``. Any other shape is an
        error, even one with B * N entries: reshaping a transposed ``(N, B)`` array would hand
        each robot another robot's action without a word.
        """
        acts = np.asarray(actions)
        expected = (self.num_envs, self.num_agents)
        if acts.shape != expected:
            if self.num_envs == 1 and acts.shape == (self.num_agents,):
                acts = acts.reshape(expected)
            else:
                single = " (or (num_agents,) for one deck)" if self.num_envs == 1 else ""
                raise ValueError(
                    f"actions must have shape (num_envs, num_agents) = {expected}{single}, "
                    f"got {acts.shape}"
                )
        if not np.issubdtype(acts.dtype, np.integer):
            if np.issubdtype(acts.dtype, np.floating) and np.all(np.mod(acts, 1) == 0):
                acts = acts.astype(np.int64)
            else:
                raise ValueError(f"actions must be integers in [0, {NUM_ACTIONS}), got {acts.dtype}")
        if acts.size and (acts.min() < 0 or acts.max() >= NUM_ACTIONS):
            bad = acts[(acts < 0) | (acts >= NUM_ACTIONS)].ravel()[0]
            raise ValueError(
                f"action {int(bad)} is out of range; allowed: 0..{NUM_ACTIONS - 1} = "
                + ", ".join(f"{i} {n}" for i, n in enumerate(ACTION_NAMES))
            )
        return np.ascontiguousarray(acts, dtype=np.int64)

    @property
    def truncated(self) -> np.ndarray:
        """``(B,)`` bool: the decks whose episode reached ``max_cycles``."""
        return self.t >= self.cfg.max_cycles

    def episode_metrics(self) -> dict[str, np.ndarray]:
        """Running episode metrics per deck: success rate, rewards, collisions, deliveries, ...

        Collisions come in two units: ``collisions_agent`` / ``collisions`` count blocked
        robot-steps (a head-on conflict of two robots counts 2), ``collision_events_agent`` /
        ``collision_events`` count conflicts (a contested cell or a swapping pair in one step
        counts 1; an obstacle collision is one robot and one event).
        """
        st = self.stats
        issued = st[:, ST_ISSUED]
        resolved = st[:, ST_SUCCESS] + st[:, ST_TIMEOUT]
        out = {name: st[:, k].copy() for k, name in enumerate(STAT_NAMES)}
        out["success_rate"] = np.where(issued > 0, st[:, ST_SUCCESS] / np.maximum(issued, 1), np.nan)
        out["requests_open"] = issued - resolved
        out["collisions"] = st[:, ST_COLL_AGENT] + st[:, ST_COLL_OBST]
        out["collision_events"] = st[:, ST_CONFLICTS] + st[:, ST_COLL_OBST]
        out["cumulative_reward_mean"] = self.cum_reward.mean(axis=1)
        out["cumulative_reward"] = self.cum_reward.copy()
        out["ammo_carried"] = self.load.sum(axis=1)
        return out
