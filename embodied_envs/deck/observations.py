"""Local ego-centric views, proprioception, action masks and the global state.

Local view: a ``(2r+1) x (2r+1)`` window centred on the agent, one image channel per
:data:`VIEW_CHANNELS` entry (cells off the deck read as static obstacle). With
``frame_stack = K > 1`` the env keeps the last K views itself (oldest first), shape
``(K, C, 2r+1, 2r+1)``; with K = 1 the view is ``(1, C, 2r+1, 2r+1)`` too, so models never need to
special-case it. Proprioception: :data:`PROPRIO_FIELDS`. The action mask marks the actions that
cannot fail by construction of the static situation (see ``docs/deck_swarm.md``).
"""

from __future__ import annotations

from numba import njit, prange

from embodied_envs.deck.disturbances import roll_angle, roll_rate
from embodied_envs.deck.rewards import predict_paths

VIEW_CHANNELS = (
    "static_obstacle",  # island, parked aircraft, elevators, off-deck
    "dynamic_obstacle",  # sudden blockages
    "agents",  # other robots
    "supply",  # ammunition supply points
    "aircraft",  # aircraft service points
    "open_request",  # service points with an open request: fraction of its window left
    "predicted_occupancy",  # visible robots' predicted cells over the next beta_h steps / beta_h
    "recent_occupancy",  # visible robots' recorded cells over the last beta_l steps / beta_l
    "signal",  # robots that signalled last step
)
NUM_CHANNELS = len(VIEW_CHANNELS)
PROPRIO_FIELDS = (
    "load_fraction",
    "last_move_none",
    "last_move_up",
    "last_move_down",
    "last_move_left",
    "last_move_right",
    "imu_roll",  # theta / A
    "imu_roll_rate",  # theta_dot / (2 pi f A)
    "request_drow",  # to the nearest open request's service point, / H
    "request_dcol",  # / W
    "request_time_left",  # fraction of its window left
    "has_request",
    "supply_drow",  # to the nearest supply point, / H
    "supply_dcol",  # / W
    "row",  # own position, / (H - 1)
    "col",  # / (W - 1)
)
NUM_PROPRIO = len(PROPRIO_FIELDS)
STATE_GRID_CHANNELS = (
    "static_obstacle",
    "dynamic_obstacle",
    "supply",
    "aircraft",
    "open_request_time_left",
    "request_remaining",
    "agents",
    "agent_load",
)
AGENT_FIELDS = ("row", "col", "load_fraction", "last_move", "signal")
#: Per robot and past step (t-1 ... t-(beta_l-1)): what the congestion term's past part reads.
PAST_FIELDS = ("row", "col")
REQUEST_FIELDS = ("active", "open", "remaining", "time_to_open", "time_to_due")
#: Per sudden-obstacle slot: the obstacle and the steps it has left.
OBSTACLE_FIELDS = ("active", "row", "col", "steps_left")


def state_size(h: int, w: int, n: int, a: int, n_past: int = 0, n_obstacles: int = 0) -> int:
    """Length of the flat global state vector (``n_past`` = beta_l - 1 recorded past steps)."""
    return (
        len(STATE_GRID_CHANNELS) * h * w
        + len(AGENT_FIELDS) * n
        + len(PAST_FIELDS) * n_past * n
        + len(REQUEST_FIELDS) * a
        + len(OBSTACLE_FIELDS) * n_obstacles
        + 3
    )


@njit(cache=True)
def _observe_deck(
    b, pos, load, last_move, signal, hist, dyn, req_active, req_rem, req_open, req_due, t,
    static, is_supply, target_id, supply_cells, target_cells, occ, pred,
    ip_cap, beta_l, beta_h, amplitude, omega, dt, radius, view, proprio, mask,
):  # fmt: skip
    n = pos.shape[1]
    h, w = static.shape
    k_new = view.shape[2] - 1
    now = t[b]
    size = 2 * radius + 1
    # shift the frame stack (oldest first)
    for i in range(n):
        for k in range(k_new):
            view[b, i, k] = view[b, i, k + 1]
    # per-deck helpers: who stands where, everyone's predicted path
    for i in range(n):
        occ[b, pos[b, i, 0], pos[b, i, 1]] = i
    if beta_h > 0:
        predict_paths(b, pos, last_move, static, beta_h, pred[b])
    inv_h = 1.0 / beta_h if beta_h > 0 else 0.0
    inv_l = 1.0 / beta_l if beta_l > 0 else 0.0
    theta = roll_angle(now, amplitude, omega, dt)
    theta_dot = roll_rate(now, amplitude, omega, dt)
    for i in range(n):
        pr = pos[b, i, 0]
        pc = pos[b, i, 1]
        v = view[b, i, k_new]
        for y in range(size):
            r = pr - radius + y
            for x in range(size):
                c = pc - radius + x
                if r < 0 or r >= h or c < 0 or c >= w:
                    v[0, y, x] = 1.0
                    for ch in range(1, 9):
                        v[ch, y, x] = 0.0
                    continue
                v[0, y, x] = static[r, c]
                v[1, y, x] = dyn[b, r, c]
                j = occ[b, r, c]
                v[2, y, x] = 1.0 if (j >= 0 and j != i) else 0.0
                v[3, y, x] = is_supply[r, c]
                k = target_id[r, c]
                v[4, y, x] = 1.0 if k >= 0 else 0.0
                urgency = 0.0
                if k >= 0 and req_active[b, k] and req_open[b, k] <= now <= req_due[b, k]:
                    urgency = (req_due[b, k] - now + 1) / (req_due[b, k] - req_open[b, k] + 1)
                v[5, y, x] = urgency
                v[6, y, x] = 0.0
                v[7, y, x] = 0.0
                v[8, y, x] = 1.0 if (j >= 0 and j != i and signal[b, j]) else 0.0
        # occupancy channels: only the robots the agent sees (inside its window) contribute,
        # their predicted and recorded cells clipped to the window
        for j in range(n):
            if j == i or abs(pos[b, j, 0] - pr) > radius or abs(pos[b, j, 1] - pc) > radius:
                continue
            for k in range(beta_h):
                y = pred[b, k, j, 0] - pr + radius
                x = pred[b, k, j, 1] - pc + radius
                if 0 <= y < size and 0 <= x < size:
                    v[6, y, x] += inv_h
            for k in range(beta_l):
                y = hist[b, k, j, 0] - pr + radius
                x = hist[b, k, j, 1] - pc + radius
                if 0 <= y < size and 0 <= x < size:
                    v[7, y, x] += inv_l
        # proprioception
        p = proprio[b, i]
        p[0] = load[b, i] / ip_cap
        for m in range(5):
            p[1 + m] = 0.0
        p[1 + last_move[b, i]] = 1.0
        p[6] = theta / amplitude if amplitude > 0 else 0.0
        p[7] = theta_dot / (amplitude * omega) if amplitude > 0 and omega > 0 else 0.0
        best = -1
        best_d = 1 << 30
        for k in range(target_cells.shape[0]):
            if req_active[b, k] and req_open[b, k] <= now <= req_due[b, k] and req_rem[b, k] > 0:
                d = abs(target_cells[k, 0] - pr) + abs(target_cells[k, 1] - pc)
                if d < best_d:
                    best_d = d
                    best = k
        if best >= 0:
            p[8] = (target_cells[best, 0] - pr) / h
            p[9] = (target_cells[best, 1] - pc) / w
            p[10] = (req_due[b, best] - now + 1) / (req_due[b, best] - req_open[b, best] + 1)
            p[11] = 1.0
        else:
            p[8] = 0.0
            p[9] = 0.0
            p[10] = 0.0
            p[11] = 0.0
        best_d = 1 << 30
        sr = 0
        sc = 0
        for k in range(supply_cells.shape[0]):
            d = abs(supply_cells[k, 0] - pr) + abs(supply_cells[k, 1] - pc)
            if d < best_d:
                best_d = d
                sr = supply_cells[k, 0] - pr
                sc = supply_cells[k, 1] - pc
        p[12] = sr / h
        p[13] = sc / w
        p[14] = pr / max(1, h - 1)
        p[15] = pc / max(1, w - 1)
        # action mask: wait, 4 moves, load, unload, signal
        m = mask[b, i]
        m[0] = 1
        m[7] = 1
        for a in range(4):
            r = pr + (-1 if a == 0 else (1 if a == 1 else 0))
            c = pc + (-1 if a == 2 else (1 if a == 3 else 0))
            ok = 0 <= r < h and 0 <= c < w and static[r, c] == 0 and dyn[b, r, c] == 0
            m[1 + a] = 1 if ok else 0
        m[5] = 1 if (is_supply[pr, pc] and load[b, i] < ip_cap) else 0
        k = target_id[pr, pc]
        m[6] = (
            1
            if (
                k >= 0
                and load[b, i] > 0
                and req_active[b, k]
                and req_open[b, k] <= now <= req_due[b, k]
            )
            else 0
        )
    for i in range(n):  # occ is all -1 between calls
        occ[b, pos[b, i, 0], pos[b, i, 1]] = -1


@njit(cache=True)
def _fill_stack(b, view):
    """After a reset, repeat the newest frame into every older slot of the stack."""
    k_new = view.shape[2] - 1
    for i in range(view.shape[1]):
        for k in range(k_new):
            view[b, i, k] = view[b, i, k_new]


@njit(cache=True)
def _state_deck(
    b, pos, load, last_move, signal, hist, n_past, dyn, obst, req_active, req_rem, req_open,
    req_due, t, static, is_supply, target_cells, ip_cap, amount_norm, max_lead, max_window,
    max_cycles, max_ttl, amplitude, omega, dt, out,
):  # fmt: skip
    n = pos.shape[1]
    h, w = static.shape
    hw = h * w
    now = t[b]
    s = out[b]
    s[: 8 * hw] = 0.0
    for r in range(h):
        for c in range(w):
            q = r * w + c
            s[q] = static[r, c]
            s[hw + q] = dyn[b, r, c]
            s[2 * hw + q] = is_supply[r, c]
    for k in range(target_cells.shape[0]):
        q = target_cells[k, 0] * w + target_cells[k, 1]
        s[3 * hw + q] = 1.0
        if req_active[b, k]:
            if req_open[b, k] <= now <= req_due[b, k]:
                s[4 * hw + q] = (req_due[b, k] - now + 1) / (req_due[b, k] - req_open[b, k] + 1)
            s[5 * hw + q] = req_rem[b, k] / amount_norm
    for i in range(n):
        q = pos[b, i, 0] * w + pos[b, i, 1]
        s[6 * hw + q] = 1.0
        s[7 * hw + q] = load[b, i] / ip_cap
    o = 8 * hw
    row_norm = 1.0 / max(1, h - 1)
    col_norm = 1.0 / max(1, w - 1)
    for i in range(n):
        s[o] = pos[b, i, 0] * row_norm
        s[o + 1] = pos[b, i, 1] * col_norm
        s[o + 2] = load[b, i] / ip_cap
        s[o + 3] = last_move[b, i] / 4.0
        s[o + 4] = signal[b, i]
        o += 5
    for k in range(n_past):  # hist[b, k] is the position k + 1 steps ago
        for i in range(n):
            s[o] = hist[b, k, i, 0] * row_norm
            s[o + 1] = hist[b, k, i, 1] * col_norm
            o += 2
    for k in range(target_cells.shape[0]):
        act = req_active[b, k]
        s[o] = act
        s[o + 1] = 1.0 if (act and req_open[b, k] <= now <= req_due[b, k]) else 0.0
        s[o + 2] = req_rem[b, k] / amount_norm if act else 0.0
        s[o + 3] = max(0, req_open[b, k] - now) / max_lead if act else 0.0
        s[o + 4] = max(0, req_due[b, k] - now) / max_window if act else 0.0
        o += 5
    for m in range(obst.shape[1]):
        live = obst[b, m, 2] > 0
        s[o] = 1.0 if live else 0.0
        s[o + 1] = obst[b, m, 0] * row_norm if live else 0.0
        s[o + 2] = obst[b, m, 1] * col_norm if live else 0.0
        s[o + 3] = obst[b, m, 2] / max_ttl if live else 0.0
        o += 4
    s[o] = roll_angle(now, amplitude, omega, dt) / amplitude if amplitude > 0 else 0.0
    s[o + 1] = (
        roll_rate(now, amplitude, omega, dt) / (amplitude * omega)
        if amplitude > 0 and omega > 0
        else 0.0
    )
    s[o + 2] = now / max_cycles


@njit(cache=True, parallel=True)
def observe_batch_parallel(
    which, fresh, pos, load, last_move, signal, hist, dyn, req_active, req_rem, req_open, req_due,
    t, static, is_supply, target_id, supply_cells, target_cells, occ, pred,
    ip_cap, beta_l, beta_h, amplitude, omega, dt, radius, view, proprio, mask,
):  # fmt: skip
    """Observations of the decks where ``which``; ``fresh`` decks get a repeated frame stack."""
    for b in prange(pos.shape[0]):
        if which[b]:
            _observe_deck(
                b, pos, load, last_move, signal, hist, dyn, req_active, req_rem, req_open,
                req_due, t, static, is_supply, target_id, supply_cells, target_cells, occ,
                pred, ip_cap, beta_l, beta_h, amplitude, omega, dt, radius,
                view, proprio, mask,
            )  # fmt: skip
            if fresh[b]:
                _fill_stack(b, view)


@njit(cache=True)
def observe_batch_serial(
    which, fresh, pos, load, last_move, signal, hist, dyn, req_active, req_rem, req_open, req_due,
    t, static, is_supply, target_id, supply_cells, target_cells, occ, pred,
    ip_cap, beta_l, beta_h, amplitude, omega, dt, radius, view, proprio, mask,
):  # fmt: skip
    """Serial twin of :func:`observe_batch_parallel` for a handful of decks."""
    for b in range(pos.shape[0]):
        if which[b]:
            _observe_deck(
                b, pos, load, last_move, signal, hist, dyn, req_active, req_rem, req_open,
                req_due, t, static, is_supply, target_id, supply_cells, target_cells, occ,
                pred, ip_cap, beta_l, beta_h, amplitude, omega, dt, radius,
                view, proprio, mask,
            )  # fmt: skip
            if fresh[b]:
                _fill_stack(b, view)


@njit(cache=True, parallel=True)
def state_batch_parallel(
    pos, load, last_move, signal, hist, n_past, dyn, obst, req_active, req_rem, req_open, req_due,
    t, static, is_supply, target_cells, ip_cap, amount_norm, max_lead, max_window, max_cycles,
    max_ttl, amplitude, omega, dt, out,
):  # fmt: skip
    """Global state vectors of every deck."""
    for b in prange(pos.shape[0]):
        _state_deck(
            b, pos, load, last_move, signal, hist, n_past, dyn, obst, req_active, req_rem,
            req_open, req_due, t, static, is_supply, target_cells, ip_cap, amount_norm, max_lead,
            max_window, max_cycles, max_ttl, amplitude, omega, dt, out,
        )  # fmt: skip


@njit(cache=True)
def state_batch_serial(
    pos, load, last_move, signal, hist, n_past, dyn, obst, req_active, req_rem, req_open, req_due,
    t, static, is_supply, target_cells, ip_cap, amount_norm, max_lead, max_window, max_cycles,
    max_ttl, amplitude, omega, dt, out,
):  # fmt: skip
    """Serial twin of :func:`state_batch_parallel`."""
    for b in range(pos.shape[0]):
        _state_deck(
            b, pos, load, last_move, signal, hist, n_past, dyn, obst, req_active, req_rem,
            req_open, req_due, t, static, is_supply, target_cells, ip_cap, amount_norm, max_lead,
            max_window, max_cycles, max_ttl, amplitude, omega, dt, out,
        )  # fmt: skip
