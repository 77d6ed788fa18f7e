"""An expert reference planner for the deck: centralised, full-state, collision-free.

Every step, for every deck, from scratch (carried over are only fairness and tie-breaking
counters: time away from the goal, the last request, the parking cell):

1. **Tasks.** Every (robot, request) pair gets its best way to bring the robot's share: a loaded
   robot drives to the service point, an empty (or topping-up) robot goes through the supply point
   that makes its trip shortest; ``ready`` is the step of the unload, ``slack = t_due - ready``.
   Pairs are matched greedily, best ``ready + slack_weight * slack`` first, so a request close to
   its deadline goes first among those that finish about as soon (a pure deadline order, EDF, is
   ``slack_weight=None``; on our maps it lost requests when robots are few: it sends robots far
   to urgent requests while near ones expire). A request's *need* is its remaining amount minus
   what the robots already given to it carry or will fetch, so several robots may share one
   request. A robot is only given a request it can finish inside ``[t_open, t_due]`` by its
   shortest-path estimate (a lower bound, so nothing feasible is skipped); unloading waits for
   ``t_open`` (before it, unloading is an execution error). A robot that carries it all beats one
   that brings part (``PARTIAL``), and a part is only sent when a second trip can bring the rest
   in time. Loads stop before they would overload.
2. **Idle robots** top up to capacity (``preload``: a loaded robot parked near the aircraft
   answers a new request in a few steps; nearest first, at most ``PRELOAD_CAP`` robots heading
   to a supply point), then park out of the way (:func:`parking_rank`): never on a supply or
   service point, and, while there is room, neither next to one, nor on a one-lane cell, nor
   next to another parked robot.
3. **Moves**: PIBT (priority inheritance with backtracking, Okumura et al., AIJ 2022) over
   per-goal distance fields that are recomputed with the sudden obstacles whenever they change.
   The robot with the highest priority takes its best cell; a robot standing there inherits the
   priority and must make room, recursively; a chain that cannot make room makes its head try its
   next cell. The result has by construction no vertex conflict, no swap and no move into a robot
   that stays, and robots follow each other into vacated cells (the core allows that), so a robot
   with no task is simply pushed out of the way when someone needs its cell. Where two robots
   must pass each other in a dead end or a one-lane corridor, the swap technique of LaCAM*
   (Okumura, IJCAI 2023) makes the pusher back off and pull the other one out. Priorities:
   robots with a request, then robots topping up, then idle ones; inside a class the robot that
   has been away from its goal longest (capped at ``horizon`` steps, beyond which the ties break
   by urgency and a hash), then the least slack.
4. **Safety filter** (:func:`safety_filter`): the chosen moves go through the core's own conflict
   rules (obstacles and the deck edge, swaps, iterated vertex conflicts); every move that would
   be blocked becomes a wait. Step 3 never produces one, so without sway the planner never
   collides; :attr:`PlannerPolicy.filtered` counts the filter's interventions.

Sway cannot be planned away (a slip is random) but is made cheaper. While the deck rolls, a robot
does not drive when the cell it would slip into (one row downhill) holds a robot or is claimed by
a move decided before (``sway_caution`` >= 1), is an obstacle or off the deck (>= 2, while the
slip probability exceeds ``sway_peak``; a robot with at most ``sway_slack`` steps of slack, its
pusher's if it is pushed, takes that risk rather than miss its deadline), or is the final cell of
any other robot (>= 3, checked after PIBT; the robots
that would follow it are held by the safety filter). Level 4 also holds a robot that would follow
one whose slip would be blocked (it would stay, and block its follower too): no agent collision
from sway left on one-lane maps, at some throughput; the default 3 keeps the throughput.

Why PIBT and not a windowed space-time A* with reservations: replanning every step, PIBT gets
the pushing of idle robots and the following into vacated cells right without a separate "get
out of the way" rule, it cannot leave the top-priority robot stuck in maps whose every edge lies
on a cycle, and it costs O(N) per step, so 64 robots on ``large`` plan in well under a
millisecond a step.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from embodied_envs.deck.core import DeckCore
from embodied_envs.deck.rng import mix64  # stateless: ties break the same way in any batch

UNREACH = 1 << 28
#: Planner modes of a robot.
PARK, FETCH, DELIVER, PRELOAD = 0, 1, 2, 3
#: Kept assignments win ties: a robot keeps its request unless another is this many steps faster.
HYSTERESIS = 2
#: Extra steps counted per robot already heading to a supply point (spreads the queue).
QUEUE_PENALTY = 2
#: A robot that covers only part of a request counts as this many steps later: a partial delivery
#: is worth nothing unless someone else brings the rest in time, so one robot carrying it all wins.
PARTIAL = 10
#: Steps to spare on the later request when a robot serves another one on its way first.
INSERT_MARGIN = 2
#: Priority of a robot with a request over one topping up over an idle one (classes 2, 1, 0): so
#: large that the class decides; inside a class, time away from the goal (capped at ``horizon``).
#: An age-first order (class as a tie-break) did worse in one-lane corridors on our test maps.
CLASS_WEIGHT = 1e6
#: Robots sent to one supply point (for a request or to top up) beyond which idle robots wait.
PRELOAD_CAP = 2
#: Below this slip probability the sway precautions are off.
SLIP_THRESHOLD = 0.02


@njit(cache=True, inline="always")
def _tie(seed: np.uint64, now: int, i: int, a: int) -> float:
    """A pseudo-random number in [0, 1) addressed by (seed, step, agent, slot)."""
    x = mix64(seed ^ mix64(np.uint64(now) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(i * 8 + a)))
    return float(x >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _bfs(goal, nb, dyn, field, queue):
    """Step distances to ``goal`` over the walkable cells (``nb``) that hold no sudden obstacle."""
    field[:] = UNREACH
    field[goal] = 0
    queue[0] = goal
    head, tail = 0, 1
    while head < tail:
        u = queue[head]
        head += 1
        du = field[u] + 1
        for a in range(4):
            v = nb[u, a]
            if v >= 0 and dyn[v] == 0 and field[v] > du:
                field[v] = du
                queue[tail] = v
                tail += 1


@njit(cache=True)
def safety_filter(cell, tgt, occ, nb, dyn):
    """Turn every move the core would block into a wait, in place; return how many there were.

    ``cell[i]`` / ``tgt[i]``: agent i's cell and intended next cell (flat ``r * W + c``),
    ``occ``: agent per cell (-1 where empty), ``nb``: walkable neighbours, ``dyn``: sudden
    obstacles (flat). The core's order (docs/deck_swarm.md, "One step"): a move off the deck or into
    an obstacle is blocked; then swaps block both; then every move into a cell that another agent
    also ends up in is blocked, iterated, so the followers of a blocked agent are blocked too.
    """
    n = cell.shape[0]
    hw = nb.shape[0]
    blocked = 0
    for i in range(n):
        v = tgt[i]
        if v != cell[i]:
            ok = False
            for a in range(4):
                if nb[cell[i], a] == v:
                    ok = dyn[v] == 0
            if not ok:
                tgt[i] = cell[i]
                blocked += 1
    for i in range(n):  # swaps
        v = tgt[i]
        if v == cell[i]:
            continue
        j = occ[v]
        if j >= 0 and j != i and tgt[j] == cell[i]:
            tgt[i] = cell[i]
            tgt[j] = cell[j]
            blocked += 2
    claims = np.zeros(hw, np.int64)
    again = True
    while again:  # vertex conflicts, iterated like the core
        again = False
        for i in range(n):
            claims[tgt[i]] += 1
        for i in range(n):
            if tgt[i] != cell[i] and claims[tgt[i]] > 1:
                cell_i = tgt[i]
                tgt[i] = -2 - cell_i  # mark, restore below
        for i in range(n):
            v = tgt[i] if tgt[i] >= 0 else -2 - tgt[i]
            claims[v] = 0
        for i in range(n):
            if tgt[i] < 0:
                tgt[i] = cell[i]
                blocked += 1
                again = True
    return blocked


@njit(cache=True)
def _option(
    fields_b, goal_cells, n_supply, src, li, t0, need_k, k, t_open, t_due, capacity, quantum,
    heading, bonus, opt,
):  # fmt: skip
    """The best way for a robot on cell ``src`` with load ``li``, free from step ``t0``, to bring
    its share of request ``k``: drive there, or fetch at a supply point first.

    Returns the score (lower is better; ``inf`` if it cannot unload by ``t_due``) and writes
    ``(ready, amount, supply, load left)`` to ``opt``: the step of the unload, the amount it
    brings, the supply point (-1 to drive there directly) and the load it keeps afterwards.
    """
    f_t = n_supply + k
    best = np.inf
    if li > 0:  # drive there now
        d = fields_b[f_t, src]
        if d < UNREACH:
            ready = max(t0 + d, t_open)
            if ready <= t_due:
                amt = min(li, need_k)
                best = (ready - bonus + (PARTIAL if amt < need_k else 0)) * 64.0 - amt
                opt[0], opt[1], opt[2], opt[3] = ready, amt, -1, li - amt
    if li + quantum <= capacity or li == 0:  # via a supply point
        # the most it can carry without an overload (one overloading load if q > C)
        fill = capacity
        if li + quantum <= capacity:
            fill = li + quantum * ((capacity - li) // quantum)
        want = min(need_k, fill)
        if want > li:
            n_loads = (want - li + quantum - 1) // quantum
            left = min(capacity, li + n_loads * quantum) - want
            for s in range(n_supply):
                d1 = fields_b[s, src]
                d2 = fields_b[f_t, goal_cells[s]]
                if d1 >= UNREACH or d2 >= UNREACH:
                    continue
                ready = max(t0 + d1 + n_loads + d2, t_open)
                if ready > t_due:
                    continue
                score = ready + QUEUE_PENALTY * heading[s] - bonus
                score = (score + (PARTIAL if want < need_k else 0)) * 64.0 - want
                if score < best:
                    best = score
                    opt[0], opt[1], opt[2], opt[3] = ready, want, s, left
    return best


@njit(cache=True, inline="always")
def _dist(a, v, mode, gsel, fields_b, park_b):
    """Agent ``a``'s distance from cell ``v`` to its goal."""
    if mode[a] == PARK:
        return park_b[a, v]
    return fields_b[gsel[a], v]


@njit(cache=True)
def _degree(u, nb, dyn):
    """Free neighbours of cell ``u``."""
    d = 0
    for a in range(4):
        x = nb[u, a]
        if x >= 0 and dyn[x] == 0:
            d += 1
    return d


@njit(cache=True)
def _swap_required(pusher, puller, vp0, vl0, nb, dyn, occ, goal, mode, gsel, fields_b, park_b):
    """Would ``pusher`` (on ``vp0``) and ``puller`` (on ``vl0``) have to trade places through a
    passage with no room to pass (LaCAM*'s swap test, Okumura 2023)?

    Unlike the original, a cell held by any other robot counts as no room (the original only
    discounts dead ends held by robots at their goal): in a jammed dead end the robots behind
    cannot make room either, and counting their cells made the pair oscillate.
    """
    vp = vp0
    vl = vl0
    for _ in range(nb.shape[0]):
        if _dist(pusher, vl, mode, gsel, fields_b, park_b) >= _dist(
            pusher, vp, mode, gsel, fields_b, park_b
        ):
            break
        n_free = 0
        nxt = -1
        for a in range(4):
            u = nb[vl, a]
            if u < 0 or dyn[u]:
                continue
            if u == vp or occ[u] >= 0:
                continue  # where it came from, or held by another robot
            n_free += 1
            nxt = u
        if n_free >= 2:
            return False  # room to pass here
        if n_free == 0:
            break
        vp = vl
        vl = nxt
    d_l = _dist(puller, vp, mode, gsel, fields_b, park_b) < _dist(
        puller, vl, mode, gsel, fields_b, park_b
    )
    dp_vp = _dist(pusher, vp, mode, gsel, fields_b, park_b)
    return d_l and (dp_vp == 0 or _dist(pusher, vl, mode, gsel, fields_b, park_b) < dp_vp)


@njit(cache=True)
def _swap_possible(vp0, vl0, nb, dyn, occ, goal):
    """Is there room to pass within reach, pulling back from ``vl0`` away from ``vp0``?"""
    vp = vp0
    vl = vl0
    for _ in range(nb.shape[0]):
        if vl == vp0:
            return False
        n_free = 0
        nxt = -1
        for a in range(4):
            u = nb[vl, a]
            if u < 0 or dyn[u]:
                continue
            if u == vp or occ[u] >= 0:
                continue
            n_free += 1
            nxt = u
        if n_free >= 2:
            return True
        if n_free == 0:
            return False
        vp = vl
        vl = nxt
    return False


@njit(cache=True, inline="always")
def _swap_pull(i, swap_ag, cidx, q_to, occ_to, cell):
    """After i took its first (reversed) cell, pull its swap partner into i's old cell."""
    s = swap_ag[i]
    if s >= 0 and cidx[i] == 0 and q_to[s] < 0 and occ_to[cell[i]] < 0 and q_to[i] != cell[s]:
        q_to[s] = cell[i]
        occ_to[cell[i]] = s


@njit(cache=True)
def _assign_global(
    now, cell, load_b, prev_task_b, need, req_open_b, req_due_b, fields_b, goal_cells, n_supply,
    capacity, quantum, heading, lam, mode, task, gsel, slack,
):  # fmt: skip
    """Greedy matching of robots to requests by ``ready + lam * slack`` over all pairs at once
    (``lam = 1`` orders by deadline like EDF, ``lam = 0`` serves whatever finishes first)."""
    n = cell.shape[0]
    n_air = need.shape[0]
    sc = np.full((n_air, n), np.inf)
    op = np.zeros((n_air, n, 4), np.int64)
    opt = np.zeros(4, np.int64)
    ready_of = np.zeros(n, np.int64)
    left_of = np.zeros(n, np.int64)
    dropped = np.zeros(n_air, np.uint8)
    for _rnd in range(2):
        for k in range(n_air):
            for i in range(n):
                sc[k, i] = np.inf
                if need[k] > 0 and task[i] < 0 and not dropped[k]:
                    bonus = HYSTERESIS if prev_task_b[i] == k else 0
                    v = _option(
                        fields_b, goal_cells, n_supply, cell[i], load_b[i], now, need[k], k,
                        req_open_b[k], req_due_b[k], capacity, quantum, heading, bonus, opt,
                    )  # fmt: skip
                    if v < np.inf:
                        sc[k, i] = v / 64.0 + lam * (req_due_b[k] - opt[0])
                        op[k, i, :] = opt
        while True:
            best = np.inf
            bk = -1
            bi = -1
            for k in range(n_air):
                if need[k] <= 0:
                    continue
                for i in range(n):
                    if task[i] < 0 and sc[k, i] < best:
                        best = sc[k, i]
                        bk = k
                        bi = i
            if bk < 0:
                break
            k = bk
            i = bi
            task[i] = k
            slack[i] = req_due_b[k] - op[k, i, 0]
            ready_of[i] = op[k, i, 0]
            left_of[i] = op[k, i, 3]
            need[k] -= op[k, i, 1]
            if op[k, i, 2] >= 0:
                mode[i] = FETCH
                gsel[i] = op[k, i, 2]
                heading[op[k, i, 2]] += 1
            else:
                mode[i] = DELIVER
                gsel[i] = n_supply + k
            for j in range(n):  # k's need changed: the others' offers for it too
                sc[k, j] = np.inf
                if need[k] > 0 and task[j] < 0:
                    bonus = HYSTERESIS if prev_task_b[j] == k else 0
                    v = _option(
                        fields_b, goal_cells, n_supply, cell[j], load_b[j], now, need[k], k,
                        req_open_b[k], req_due_b[k], capacity, quantum, heading, bonus, opt,
                    )  # fmt: skip
                    if v < np.inf:
                        sc[k, j] = v / 64.0 + lam * (req_due_b[k] - opt[0])
                        op[k, j, :] = opt
        # a request only partly covered, with no second trip in time: free its robots
        undone = False
        for k in range(n_air):
            if need[k] <= 0 or dropped[k]:
                continue
            second = False
            any_robot = False
            for i in range(n):
                if task[i] == k:
                    any_robot = True
                    if _option(
                        fields_b, goal_cells, n_supply, goal_cells[n_supply + k], left_of[i],
                        ready_of[i] + 1, need[k], k, req_open_b[k], req_due_b[k], capacity,
                        quantum, heading, 0, opt,
                    ) < np.inf and opt[1] >= need[k]:  # fmt: skip
                        second = True
            if any_robot and not second:
                dropped[k] = 1
                undone = True
                for i in range(n):
                    if task[i] == k:
                        if mode[i] == FETCH:
                            heading[gsel[i]] -= 1
                        task[i] = -1
                        mode[i] = PARK
                        gsel[i] = -1
                        slack[i] = 1 << 20
        if not undone:
            break


@njit(cache=True)
def _plan_deck(
    b, pos, load, dyn, req_active, req_rem, req_open, req_due, t, w, nb, goal_cells, n_supply,
    park_rank, near_target, comp, capacity, quantum, p_slip, downhill, caution, preload, horizon,
    seed, fields, fields_valid, dyn_prev, park_field, park_field_goal, park_goal, age, prev_task,
    last_t, out, n_filtered, n_sway, sway_slack, out_mode, out_task, class_w, assign_lam, obst_slip,
):  # fmt: skip
    """Actions of deck ``b`` (the module docstring describes the four stages)."""
    n = pos.shape[1]
    hw = nb.shape[0]
    n_air = req_active.shape[1]
    now = t[b]
    dynb = dyn[b]
    # ---- 0. a new episode (or a jump in time) forgets the counters
    if now != last_t[b] and now != last_t[b] + 1:
        age[b, :] = 0
        prev_task[b, :] = -1
        park_goal[b, :] = -1
    fresh = now != last_t[b]
    last_t[b] = now

    # ---- 1. distance fields to supply and service points, with the sudden obstacles
    changed = fields_valid[b] == 0
    if not changed:
        for v in range(hw):
            if dynb[v] != dyn_prev[b, v]:
                changed = True
                break
    queue = np.empty(hw, np.int32)
    if changed:
        for g in range(goal_cells.shape[0]):
            _bfs(goal_cells[g], nb, dynb, fields[b, g], queue)
        for v in range(hw):
            dyn_prev[b, v] = dynb[v]
        fields_valid[b] = 1
        park_field_goal[b, :] = -1

    cell = np.empty(n, np.int64)
    occ = np.full(hw, -1, np.int64)
    for i in range(n):
        cell[i] = pos[b, i, 0] * w + pos[b, i, 1]
        occ[cell[i]] = i

    # ---- 2. requests to robots: greedy matching (_assign_global) or earliest deadline first
    mode = np.zeros(n, np.int64)
    task = np.full(n, -1, np.int64)
    gsel = np.full(n, -1, np.int64)  # index into goal_cells / fields for FETCH, DELIVER, PRELOAD
    slack = np.full(n, 1 << 20, np.int64)
    need = np.zeros(n_air, np.int64)
    keys = np.full(n_air, np.inf)
    for k in range(n_air):
        if req_active[b, k] and req_rem[b, k] > 0 and req_due[b, k] >= now:
            need[k] = req_rem[b, k]
            keys[k] = req_due[b, k] + 1e-3 * req_open[b, k]
    order_k = np.argsort(keys)
    heading = np.zeros(n_supply, np.int64)  # robots sent to each supply point
    fields_b = fields[b]
    if assign_lam >= 0.0:
        _assign_global(
            now, cell, load[b], prev_task[b], need, req_open[b], req_due[b], fields_b, goal_cells,
            n_supply, capacity, quantum, heading, assign_lam, mode, task, gsel, slack,
        )  # fmt: skip
        n_air_edf = 0
    else:
        n_air_edf = n_air
    opt = np.zeros(4, np.int64)  # ready, amount, supply (-1: direct), load left
    opt1 = np.zeros(4, np.int64)
    opt2 = np.zeros(4, np.int64)
    best_opt = np.zeros(4, np.int64)
    helpers = np.empty(n, np.int64)
    ready_of = np.zeros(n, np.int64)
    left_of = np.zeros(n, np.int64)
    ins_opt = np.zeros(4, np.int64)
    for kk in range(n_air_edf):
        k = order_k[kk]
        if need[k] <= 0:
            break  # the rest have keys = inf
        t_due = req_due[b, k]
        need0 = need[k]
        n_here = 0  # robots given k itself in this loop (in helpers[:n_here])
        while need[k] > 0:
            best_i = -1
            best_score = np.inf
            for i in range(n):
                if task[i] >= 0:
                    continue
                bonus = HYSTERESIS if prev_task[b, i] == k else 0
                score = _option(
                    fields_b, goal_cells, n_supply, cell[i], load[b, i], now, need[k], k,
                    req_open[b, k], t_due, capacity, quantum, heading, bonus, opt,
                )  # fmt: skip
                if score < best_score:
                    best_score = score
                    best_i = i
                    best_opt[:] = opt
            if best_i < 0:
                break  # nobody can make it in time: leave it rather than waste a robot
            i = best_i
            # insertion: serve another request first if it is on the way and k still makes it
            ins_k = -1
            ins_ready = 1 << 40
            for k2 in range(n_air):
                if k2 == k or need[k2] <= 0:
                    continue
                s1 = _option(
                    fields_b, goal_cells, n_supply, cell[i], load[b, i], now, need[k2], k2,
                    req_open[b, k2], req_due[b, k2], capacity, quantum, heading, 0, opt1,
                )  # fmt: skip
                if s1 == np.inf or opt1[0] >= best_opt[0] or opt1[1] < need[k2]:
                    continue
                s2 = _option(
                    fields_b, goal_cells, n_supply, goal_cells[n_supply + k2], opt1[3],
                    opt1[0] + 1, need[k], k, req_open[b, k], t_due - INSERT_MARGIN, capacity,
                    quantum, heading, 0, opt2,
                )  # fmt: skip
                if s2 == np.inf or opt2[1] < best_opt[1]:
                    continue
                if opt2[0] < ins_ready:
                    ins_ready = opt2[0]
                    ins_k = k2
                    ins_opt[:] = opt1
            if ins_k >= 0:
                need[k] -= best_opt[1]  # this robot brings it after ins_k
                slack[i] = t_due - ins_ready
                best_opt[:] = ins_opt
                k_go = ins_k
            else:
                k_go = k
            task[i] = k_go
            slack[i] = min(slack[i], req_due[b, k_go] - best_opt[0])
            need[k_go] -= best_opt[1]
            if best_opt[2] >= 0:
                mode[i] = FETCH
                gsel[i] = best_opt[2]
                heading[best_opt[2]] += 1
            else:
                mode[i] = DELIVER
                gsel[i] = n_supply + k_go
            if k_go == k:
                helpers[n_here] = i
                ready_of[i] = best_opt[0]
                left_of[i] = best_opt[3]
                n_here += 1
        if need[k] > 0 and n_here > 0:
            # only part of k is covered: worth it only if one of its robots can fetch the rest on a
            # second trip in time, otherwise those robots are better used elsewhere
            second = False
            for h in range(n_here):
                i = helpers[h]
                if _option(
                    fields_b, goal_cells, n_supply, goal_cells[n_supply + k], left_of[i],
                    ready_of[i] + 1, need[k], k, req_open[b, k], t_due, capacity, quantum,
                    heading, 0, opt,
                ) < np.inf and opt[1] >= need[k]:  # fmt: skip
                    second = True
                    break
            if not second:
                for h in range(n_here):
                    i = helpers[h]
                    if mode[i] == FETCH:
                        heading[gsel[i]] -= 1
                    task[i] = -1
                    mode[i] = PARK
                    gsel[i] = -1
                    slack[i] = 1 << 20
                need[k] = need0

    # ---- 3. idle robots: top up (the nearest first, a few per supply point so that they do not
    # jam it), or park out of the way
    near_s = np.full(n, UNREACH, np.int64)
    for i in range(n):
        if task[i] < 0:
            for s in range(n_supply):
                near_s[i] = min(near_s[i], fields[b, s, cell[i]])
    for i in np.argsort(near_s):
        if task[i] >= 0:
            continue
        mode[i] = PARK
        li = load[b, i]
        if preload and li < capacity and (li + quantum <= capacity or li == 0):
            best_s = -1
            best_d = UNREACH
            for s in range(n_supply):
                d = fields[b, s, cell[i]]
                if heading[s] >= PRELOAD_CAP:
                    continue
                if d < UNREACH and d + QUEUE_PENALTY * heading[s] < best_d:
                    best_d = d + QUEUE_PENALTY * heading[s]
                    best_s = s
            if best_s >= 0:
                mode[i] = PRELOAD
                gsel[i] = best_s
                heading[best_s] += 1
    # parking cells: keep the previous one while still good, else the best free one. Tiers: a
    # parking cell clear of the other parked robots; a parking cell next to one; any other cell
    # but a supply or service point (a crowded deck); never a cell another robot parks on.
    h_cells = hw // w
    taken = np.zeros(hw, np.uint8)  # 1: next to a parking goal, 2: a parking goal
    goal = np.empty(n, np.int64)
    kept = np.zeros(n, np.uint8)
    for rep in range(2):
        for i in range(n):
            if mode[i] != PARK:
                continue
            g = park_goal[b, i]
            if rep == 0:
                if g < 0 or park_rank[g] != 0 or dynb[g] or taken[g]:
                    continue  # choose again in rep 1 (the old goal gets a bonus there)
                kept[i] = 1
            else:
                if kept[i]:
                    continue
                best_c = -1
                best_v = np.inf
                ri, ci_ = pos[b, i, 0], pos[b, i, 1]
                loaded = load[b, i] > 0
                for c in range(hw):
                    if park_rank[c] == 3 or dynb[c] or taken[c] == 2 or comp[c] != comp[cell[i]]:
                        continue
                    rr = c // w
                    cc = c - rr * w
                    v = abs(rr - ri) + abs(cc - ci_) + 0.0
                    if loaded:
                        v += near_target[c]
                    if occ[c] >= 0 and occ[c] != i:
                        v += 3
                    if c == g:
                        v -= 2  # keep a fallback goal unless another is clearly better
                    v += 1000.0 * park_rank[c] + (500.0 if taken[c] else 0.0)
                    if v < best_v:
                        best_v = v
                        best_c = c
                if best_c < 0:
                    best_c = cell[i]  # every cell is someone's goal: stay
                g = best_c
                park_goal[b, i] = g
            rr = g // w
            cc = g - rr * w
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    r2 = rr + dr
                    c2 = cc + dc
                    if 0 <= r2 < h_cells and 0 <= c2 < w and taken[r2 * w + c2] == 0:
                        taken[r2 * w + c2] = 1
            taken[g] = 2
    for i in range(n):
        if mode[i] == PARK:
            goal[i] = park_goal[b, i]
            if park_field_goal[b, i] != goal[i]:
                _bfs(goal[i], nb, dynb, park_field[b, i], queue)
                park_field_goal[b, i] = goal[i]
        else:
            goal[i] = goal_cells[gsel[i]]

    # ---- 4. load / unload here, or decide to drive
    act = np.full(n, -1, np.int64)  # -1: drive (PIBT decides), else the fixed action
    for i in range(n):
        ci = cell[i]
        li = load[b, i]
        if ci != goal[i]:
            continue
        if mode[i] == DELIVER:
            if now >= req_open[b, task[i]]:
                act[i] = 6
        elif mode[i] == FETCH or mode[i] == PRELOAD:
            if li + quantum <= capacity or li == 0:
                act[i] = 5
    # a robot with a delivery that stands on a supply point tops up if it still makes it in time
    # (with 2 steps to spare when the extra is only for later requests)
    for i in range(n):
        if act[i] < 0 and mode[i] == DELIVER and load[b, i] + quantum <= capacity:
            k = task[i]
            spare = 0 if load[b, i] < req_rem[b, k] else 2
            for s in range(n_supply):
                if goal_cells[s] == cell[i]:
                    d2 = fields[b, gsel[i], cell[i]]
                    if max(now + 1 + d2, req_open[b, k]) <= req_due[b, k] - spare:
                        act[i] = 5
    # ---- 5. priorities
    prio = np.empty(n)
    seed_u = np.uint64(seed)
    for i in range(n):
        cls = 0.0
        if mode[i] == FETCH or mode[i] == DELIVER:
            cls = 2.0
        elif mode[i] == PRELOAD:
            cls = 1.0
        urg = max(0.0, 60.0 - slack[i]) / 60.0 if task[i] >= 0 else 0.0
        prio[i] = cls * class_w + min(age[b, i], horizon) * 10.0 + urg * 2.0
        prio[i] += _tie(seed_u, now, i, 7)
    order = np.argsort(-prio)

    # ---- 6. PIBT
    q_to = np.full(n, -1, np.int64)
    occ_to = np.full(hw, -1, np.int64)
    for i in range(n):
        if act[i] >= 0:  # loading / unloading robots hold their cell
            q_to[i] = cell[i]
            occ_to[cell[i]] = i
    cand = np.empty((n, 5), np.int64)
    ncand = np.zeros(n, np.int64)
    cidx = np.zeros(n, np.int64)
    parent = np.full(n, -1, np.int64)
    stack = np.empty(n, np.int64)
    inh = np.empty(n, np.int64)  # slack inherited along a push chain
    ckey = np.empty(5)
    swap_ag = np.full(n, -1, np.int64)
    park_b = park_field[b]
    sway = caution > 0 and p_slip > SLIP_THRESHOLD
    # a slip into an obstacle costs the slipping robot one blocked step: hold for it while the
    # roll is above sway_peak
    hold_obst = caution >= 2 and p_slip > obst_slip
    down_a = 1 if downhill > 0 else 0  # nb slot of the downhill cell (1 = down, 0 = up)
    for oi in range(n):
        root = order[oi]
        if q_to[root] >= 0:
            continue
        sp = 0
        stack[0] = root
        parent[root] = -1
        inh[root] = slack[root]
        new_frame = True
        ret = -1
        while sp >= 0:
            i = stack[sp]
            if new_frame:  # candidate cells of i, best first
                new_frame = False
                ci = cell[i]
                m = 0
                for a in range(5):
                    v = ci if a == 4 else nb[ci, a]
                    if v < 0 or dynb[v]:
                        continue
                    if sway and a < 4 and a != down_a:
                        sc = nb[ci, down_a]
                        if sc >= 0 and (occ[sc] >= 0 or occ_to[sc] >= 0):
                            continue
                        if hold_obst and inh[i] > sway_slack and (sc < 0 or dynb[sc]):
                            continue
                    if mode[i] == PARK:
                        d = park_field[b, i, v]
                    else:
                        d = fields[b, gsel[i], v]
                    busy = 1.0 if (occ[v] >= 0 and occ[v] != i) else 0.0
                    key = min(d, UNREACH) * 8.0 + busy * 2.0 + _tie(seed_u, now, i, a)
                    j = m
                    while j > 0 and ckey[j - 1] > key:  # insertion sort, at most 5
                        ckey[j] = ckey[j - 1]
                        cand[i, j] = cand[i, j - 1]
                        j -= 1
                    ckey[j] = key
                    cand[i, j] = v
                    m += 1
                ncand[i] = m
                cidx[i] = 0
                # swap (Okumura 2023): when i's best cell holds a robot that can only get out
                # through i's cell (a dead end, a corridor), i backs off and pulls it out instead
                swap_ag[i] = -1
                if m > 1:
                    best = cand[i, 0]
                    j = occ[best]
                    if (
                        j >= 0 and j != i and q_to[j] < 0
                        and _swap_required(i, j, ci, cell[j], nb, dynb, occ, goal, mode, gsel,
                                           fields_b, park_b)
                        and _swap_possible(cell[j], ci, nb, dynb, occ, goal)
                    ):  # fmt: skip
                        swap_ag[i] = j
                    elif best != ci:  # clearing: a neighbour needs i's best cell to pass
                        for a in range(4):
                            u = nb[ci, a]
                            if u < 0 or dynb[u] or occ[u] < 0 or occ[u] == i:
                                continue
                            k = occ[u]
                            if (
                                _swap_required(k, i, ci, best, nb, dynb, occ, goal, mode, gsel,
                                               fields_b, park_b)
                                and _swap_possible(best, ci, nb, dynb, occ, goal)
                            ):  # fmt: skip
                                swap_ag[i] = k
                                break
                    if swap_ag[i] >= 0:  # worst cell first
                        for a in range(m // 2):
                            tmp = cand[i, a]
                            cand[i, a] = cand[i, m - 1 - a]
                            cand[i, m - 1 - a] = tmp
            if ret == 1:  # a child made room: i's claim stands
                _swap_pull(i, swap_ag, cidx, q_to, occ_to, cell)
                sp -= 1
                continue
            if ret == 0:  # a child could not make room: try i's next cell
                cidx[i] += 1
            ret = -1
            done = False
            while cidx[i] < ncand[i]:
                v = cand[i, cidx[i]]
                j = occ[v]
                if occ_to[v] >= 0 or (j >= 0 and j != i and q_to[j] == cell[i]):  # no swaps
                    cidx[i] += 1
                    continue
                q_to[i] = v
                occ_to[v] = i
                k = occ[v]
                if k >= 0 and k != i and q_to[k] < 0:
                    parent[k] = i
                    inh[k] = min(slack[k], inh[i])  # a pushed robot is as urgent as its pusher
                    sp += 1
                    stack[sp] = k
                    new_frame = True
                else:
                    _swap_pull(i, swap_ag, cidx, q_to, occ_to, cell)
                    ret = 1
                    sp -= 1
                done = True
                break
            if not done:  # nowhere to go: stay, and tell the parent
                q_to[i] = cell[i]
                occ_to[cell[i]] = i
                ret = 0
                sp -= 1

    # ---- 7. actions, then the safety filter (the core's conflict rules, blocked -> wait)
    tgt = np.empty(n, np.int64)
    for i in range(n):
        tgt[i] = q_to[i]
    if sway and caution >= 3:  # do not drive where a slip would run into another robot's cell
        final = np.full(hw, -1, np.int64)
        for i in range(n):
            final[tgt[i]] = i
        for i in range(n):
            if tgt[i] != cell[i] and tgt[i] != nb[cell[i], down_a]:
                sc = nb[cell[i], down_a]
                if sc >= 0 and final[sc] >= 0 and final[sc] != i:
                    tgt[i] = cell[i]
                    n_sway[b] += 1
        if caution >= 4:  # nor follow a robot whose slip would be blocked: it would stay
            risky = np.zeros(n, np.uint8)
            for k in range(n):
                if tgt[k] != cell[k] and tgt[k] != nb[cell[k], down_a]:
                    sc = nb[cell[k], down_a]
                    if sc < 0 or dynb[sc] or (occ[sc] >= 0 and occ[sc] != k):
                        risky[k] = 1
            for i in range(n):
                k = occ[tgt[i]]
                if tgt[i] != cell[i] and k >= 0 and k != i and risky[k]:
                    tgt[i] = cell[i]
                    n_sway[b] += 1
    n_filtered[b] += safety_filter(cell, tgt, occ, nb, dynb)
    for i in range(n):
        v = tgt[i]
        if v == cell[i]:
            out[b, i] = act[i] if act[i] >= 0 else 0
        else:
            for a in range(4):
                if nb[cell[i], a] == v:
                    out[b, i] = a + 1

    # ---- 8. counters for the next step, and what each robot is doing (for inspection)
    for i in range(n):
        out_mode[b, i] = mode[i]
        out_task[b, i] = task[i]
    if fresh:
        for i in range(n):
            if cell[i] == goal[i]:
                age[b, i] = 0
            else:
                age[b, i] += 1
            prev_task[b, i] = task[i]


@njit(cache=True, parallel=True)
def _plan_batch_parallel(
    pos, load, dyn, req_active, req_rem, req_open, req_due, t, w, nb, goal_cells, n_supply,
    park_rank, near_target, comp, capacity, quantum, p_slip, downhill, caution, preload, horizon,
    seed, fields, fields_valid, dyn_prev, park_field, park_field_goal, park_goal, age, prev_task,
    last_t, out, n_filtered, n_sway, sway_slack, out_mode, out_task, class_w, assign_lam, obst_slip,
):  # fmt: skip
    for b in prange(pos.shape[0]):
        _plan_deck(
            b, pos, load, dyn, req_active, req_rem, req_open, req_due, t, w, nb, goal_cells,
            n_supply, park_rank, near_target, comp, capacity, quantum, p_slip[b], downhill[b],
            caution, preload, horizon, seed, fields, fields_valid, dyn_prev, park_field,
            park_field_goal, park_goal, age, prev_task, last_t, out, n_filtered, n_sway, sway_slack,
            out_mode, out_task, class_w, assign_lam, obst_slip,
        )  # fmt: skip


@njit(cache=True)
def _plan_batch_serial(
    pos, load, dyn, req_active, req_rem, req_open, req_due, t, w, nb, goal_cells, n_supply,
    park_rank, near_target, comp, capacity, quantum, p_slip, downhill, caution, preload, horizon,
    seed, fields, fields_valid, dyn_prev, park_field, park_field_goal, park_goal, age, prev_task,
    last_t, out, n_filtered, n_sway, sway_slack, out_mode, out_task, class_w, assign_lam, obst_slip,
):  # fmt: skip
    for b in range(pos.shape[0]):
        _plan_deck(
            b, pos, load, dyn, req_active, req_rem, req_open, req_due, t, w, nb, goal_cells,
            n_supply, park_rank, near_target, comp, capacity, quantum, p_slip[b], downhill[b],
            caution, preload, horizon, seed, fields, fields_valid, dyn_prev, park_field,
            park_field_goal, park_goal, age, prev_task, last_t, out, n_filtered, n_sway, sway_slack,
            out_mode, out_task, class_w, assign_lam, obst_slip,
        )  # fmt: skip


# ============================================================================ static analysis
def _neighbours(static: np.ndarray) -> np.ndarray:
    """``(H*W, 4)``: the walkable neighbour per move (up, down, left, right), -1 if none."""
    h, w = static.shape
    nb = np.full((h * w, 4), -1, np.int32)
    for r in range(h):
        for c in range(w):
            if static[r, c]:
                continue
            for a, (dr, dc) in enumerate(((-1, 0), (1, 0), (0, -1), (0, 1))):
                r2, c2 = r + dr, c + dc
                if 0 <= r2 < h and 0 <= c2 < w and not static[r2, c2]:
                    nb[r * w + c, a] = r2 * w + c2
    return nb


def _components(nb: np.ndarray, walkable: np.ndarray) -> np.ndarray:
    """Connected-component label of every walkable cell (-1 for obstacles)."""
    comp = np.full(len(nb), -1, np.int32)
    label = 0
    for s in range(len(nb)):
        if not walkable[s] or comp[s] >= 0:
            continue
        comp[s] = label
        stack = [s]
        while stack:
            u = stack.pop()
            for v in nb[u]:
                if v >= 0 and comp[v] < 0:
                    comp[v] = label
                    stack.append(v)
        label += 1
    return comp


def _passage(free: np.ndarray, r: int, c: int) -> bool:
    """True if a robot parked on (r, c) would cut its neighbours apart locally (a one-lane cell).

    The walkable 4-neighbours of the cell must all be joined through the walkable ring of its
    8 neighbours; a corridor cell (two opposite neighbours only) or a cell in a gap fails.
    """
    h, w = free.shape
    ring = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))
    ok = [0 <= r + dr < h and 0 <= c + dc < w and bool(free[r + dr, c + dc]) for dr, dc in ring]
    if sum(ok[0::2]) == 0:
        return True  # an isolated cell
    # count runs of walkable ring cells that contain a 4-neighbour (even ring index)
    start = next((k for k in range(8) if not ok[k]), None)
    if start is None:
        return False  # the whole ring is free
    runs = 0
    in_run = False
    has_n4 = False
    for step in range(1, 9):
        k = (start + step) % 8
        if ok[k]:
            if not in_run:
                in_run, has_n4 = True, False
            has_n4 = has_n4 or k % 2 == 0
        elif in_run:
            runs += int(has_n4)
            in_run = False
    if in_run:
        runs += int(has_n4)
    return runs > 1


def parking_rank(core: DeckCore) -> np.ndarray:
    """``(H, W)`` uint8: how well a cell suits an idle robot, lower is better.

    0: a parking cell (not a supply or service point nor next to one, not a one-lane cell);
    1: next to a supply or service point; 2: a one-lane cell (a crowded deck may need those);
    3: never (a supply or service point, an obstacle).
    """
    lay = core.layout
    free = ~lay.static_obstacle
    h, w = free.shape
    special = np.zeros((h, w), bool)
    for r, c in np.concatenate([lay.supply_cells, lay.target_cells]):
        special[r, c] = True
    near = special.copy()  # the points and their 4-neighbours
    near[1:] |= special[:-1]
    near[:-1] |= special[1:]
    near[:, 1:] |= special[:, :-1]
    near[:, :-1] |= special[:, 1:]
    rank = np.where(near, 1, 0).astype(np.uint8)
    for r in range(h):
        for c in range(w):
            if free[r, c] and _passage(free, r, c):
                rank[r, c] = 2
    rank[special | ~free] = 3
    return rank


def parking_cells(core: DeckCore) -> np.ndarray:
    """``(H, W)`` bool: the cells where an idle robot parks when there is room (rank 0)."""
    return parking_rank(core) == 0


# ============================================================================ policy
class PlannerPolicy:
    """Centralised expert planner over every deck of a :class:`DeckCore` (see the module doc).

    Args:
        core: the simulator whose full state it reads (never its random streams).
        horizon: steps after which a robot kept off its goal stops gaining priority (PIBT aging).
        seed: seed of the tie-breaking hash (stateless: the same deck state gives the same
            actions in any batch).
        preload: idle robots top up to capacity and park near the aircraft.
        sway_caution: 0 ignores sway; 1 keeps robots from driving while the cell they would slip
            into holds a robot or is claimed; 2 also while it is an obstacle or off the deck;
            3 also while it is any other robot's next cell; 4 also holds a robot that would
            follow one whose slip would be blocked.
        sway_slack: under ``sway_caution >= 2``, a robot with at most this many steps of slack
            drives even when its slip cell is an obstacle.
        sway_peak: under ``sway_caution >= 2``, hold for an obstacle in the slip cell only while
            the slip probability exceeds this (0: whenever the deck rolls). On decks of one-lane
            passages between parked aircraft (``carrier``) nearly every move has an obstacle
            downhill and holding for all of them costs deliveries; 0.18 (the top half of the
            roll) trades some of them back for more slips into obstacles.
        slack_weight: requests go to robots by a greedy matching over all (robot, request)
            pairs, best ``ready + slack_weight * slack`` first (0: whatever finishes first, 1:
            the least slack first); ``None`` takes the requests in deadline order instead (EDF,
            each to its fastest robot, with insertion of a request on the way).

    Call it for the ``(B, N)`` int64 actions of the current state. :attr:`filtered` counts, per
    deck, the moves the safety filter turned into waits (zero without sway, where only the robots
    behind a move held for sway are filtered), :attr:`sway_held` the moves held for sway;
    :attr:`modes` and :attr:`tasks` ``(B, N)`` say what each robot was given at the last call
    (``PARK``, ``FETCH``, ``DELIVER``, ``PRELOAD``; the aircraft index or -1).
    """

    def __init__(
        self,
        core: DeckCore,
        horizon: int = 32,
        seed: int | None = 0,
        preload: bool = True,
        sway_caution: int = 3,
        sway_slack: int = 15,
        sway_peak: float = 0.0,
        slack_weight: float | None = 0.4,
    ) -> None:
        self.core = core
        self.horizon = int(horizon)
        self.seed = int(np.random.SeedSequence().entropy % (2**63)) if seed is None else int(seed)
        self.preload = bool(preload)
        self.sway_caution = int(sway_caution)
        lay = core.layout
        h, w = lay.shape
        b, n = core.num_envs, core.num_agents
        self._w = w
        self._nb = _neighbours(lay.static_obstacle)
        walkable = ~lay.static_obstacle.reshape(-1)
        self._comp = _components(self._nb, walkable)
        cells = np.concatenate([lay.supply_cells, lay.target_cells])
        self._goal_cells = (cells[:, 0] * w + cells[:, 1]).astype(np.int64)
        self._n_supply = len(lay.supply_cells)
        self._park_rank = parking_rank(core).reshape(-1)
        rr, cc = np.divmod(np.arange(h * w), w)
        near_t = np.full(h * w, UNREACH, np.int64)
        for r, c in lay.target_cells:  # Manhattan is enough for a parking preference
            near_t = np.minimum(near_t, np.abs(rr - r) + np.abs(cc - c))
        self._near_t = near_t
        # per deck: distance fields to every supply and service point, and one per robot to its
        # parking cell (B * N * H * W int32, recomputed when the cell or the obstacles change)
        g = len(self._goal_cells)
        self._fields = np.zeros((b, g, h * w), np.int32)
        self._fields_valid = np.zeros(b, np.uint8)
        self._dyn_prev = np.zeros((b, h * w), np.uint8)
        self._park_field = np.zeros((b, n, h * w), np.int32)
        self._park_field_goal = np.full((b, n), -1, np.int64)
        self._park_goal = np.full((b, n), -1, np.int64)
        self._age = np.zeros((b, n), np.int64)
        self._prev_task = np.full((b, n), -1, np.int64)
        self._last_t = np.full(b, -10, np.int64)
        self._out = np.zeros((b, n), np.int64)
        self.filtered = np.zeros(b, np.int64)
        self.sway_held = np.zeros(b, np.int64)
        self.modes = np.zeros((b, n), np.int64)
        self.tasks = np.full((b, n), -1, np.int64)
        self.sway_slack = int(sway_slack)
        self.slack_weight = slack_weight
        self.sway_peak = float(sway_peak)
        if not 0.0 <= self.sway_peak <= 1.0:
            raise ValueError(f"sway_peak must be a probability in [0, 1], got {sway_peak!r}")
        if slack_weight is not None and not float(slack_weight) >= 0.0:
            raise ValueError(f"slack_weight must be >= 0 or None, got {slack_weight!r}")
        self._lam = -1.0 if slack_weight is None else float(slack_weight)  # < 0: EDF
        cfg = core.cfg
        self._amp = cfg.sway_amplitude_rad  # 0 unless disturbance == "sway", as in the core
        self._omega = 2.0 * np.pi * cfg.sway_frequency_hz
        self._dt = cfg.step_seconds
        self._slip_gain = cfg.slip_gain

    def __call__(self) -> np.ndarray:
        """Actions ``(B, N)`` for the current state of every deck."""
        c = self.core
        theta = self._amp * np.sin(self._omega * c.t.astype(np.float64) * self._dt)
        p_slip = np.minimum(1.0, self._slip_gain * np.abs(theta))
        downhill = np.where(theta > 0, 1, -1).astype(np.int64)
        kernel = _plan_batch_parallel if c.num_envs >= 16 else _plan_batch_serial
        kernel(
            c.pos, c.load, c.dyn.reshape(c.num_envs, -1), c.req_active, c.req_rem, c.req_open,
            c.req_due, c.t, self._w, self._nb, self._goal_cells, self._n_supply, self._park_rank,
            self._near_t, self._comp, c.cfg.capacity, c.cfg.load_quantum, p_slip, downhill,
            self.sway_caution, self.preload, self.horizon, self.seed, self._fields,
            self._fields_valid, self._dyn_prev, self._park_field, self._park_field_goal,
            self._park_goal, self._age, self._prev_task, self._last_t, self._out, self.filtered,
            self.sway_held, self.sway_slack, self.modes, self.tasks, CLASS_WEIGHT, self._lam,
            self.sway_peak,
        )  # fmt: skip
        return self._out.copy()
