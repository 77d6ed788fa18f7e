"""The move and conflict rules hold at every step of long runs, across episodes and resets.

Every test here steps batched cores through many random steps with conflicts (thousands of
random action sequences over every built-in map, N up to 64), resets decks at random without a
seed (their next episode of the seed) and keeps going. A rule that only breaks after a conflict
(a scratch array that outlives its step: the vertex-conflict counter leak fixed in f7365ad) or
only after a reset cannot hide behind a fresh core here.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from embodied_envs.deck import DeckCore, load_layout
from embodied_envs.deck.core import (
    FP_AMPLITUDE,
    FP_DT,
    FP_OMEGA,
    FP_SLIP_GAIN,
    ST_COLL_AGENT,
    ST_COLL_OBST,
    ST_CONFLICTS,
    ST_SLIPS,
)
from embodied_envs.deck.disturbances import roll_angle
from embodied_envs.deck.rewards import EV_COLL_AGENT, EV_COLL_OBST
from embodied_envs.deck.rng import STREAM_SLIP, draw_uniform

from .helpers import builtin_map_names, layout_arg

#: Displacement (drow, dcol) of each action; load, unload, signal and wait do not move.
DELTAS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1], [0, 0], [0, 0], [0, 0]], np.int64)
#: last_move code of a displacement, indexed by 3 * (drow + 1) + (dcol + 1).
MOVE_CODE = np.array([-1, 1, -1, 3, 0, 4, -1, 2, -1])

MAPS = builtin_map_names()
_FREE = {name: len(load_layout(layout_arg(name)).free_floor_cells) for name in MAPS}


@st.composite
def runs(draw):
    """A batch of random runs: map, robots, decks, disturbance, action statistics, length."""
    name = draw(st.sampled_from(MAPS))
    n = draw(st.integers(2, min(64, _FREE[name] - 1)))
    return {
        "layout": name,
        "n": n,
        "b": draw(st.integers(16, min(64, max(16, 1536 // n)))),
        "disturbance": draw(st.sampled_from(["none", "sway", "obstacles"])),
        "move_prob": draw(st.floats(0.3, 1.0)),
        "herd_prob": draw(st.floats(0.0, 0.9)),  # decks whose robots mostly share one direction
        "reset_prob": draw(st.floats(0.0, 0.2)),  # partial resets at random steps
        "steps": draw(st.integers(30, 110)),
        "seed": draw(st.integers(0, 2**31 - 1)),
    }


def _random_actions(rng: np.random.Generator, b: int, n: int, p: dict) -> np.ndarray:
    """Mostly moves, on some decks mostly in one shared direction (queues, head-on conflicts)."""
    moves = rng.integers(1, 5, (b, n))
    herd = rng.random(b) < p["herd_prob"]
    shared = rng.integers(1, 5, (b, 1))
    follow = herd[:, None] & (rng.random((b, n)) < 0.7)
    moves = np.where(follow, shared, moves)
    other = rng.choice([0, 5, 6, 7], (b, n))
    return np.where(rng.random((b, n)) < p["move_prob"], moves, other).astype(np.int64)


def effective_moves(core: DeckCore, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The displacement each robot drives this step after sway slips, and which robots slip.

    Reproduces the documented slip rule from the step's own draws: a driving robot slips with
    probability min(1, slip_gain * |theta(t)|), its move becoming one cell downhill.
    """
    d = DELTAS[actions].copy()
    slips = np.zeros(actions.shape, bool)
    amp, omega, dt = core.fp[FP_AMPLITUDE], core.fp[FP_OMEGA], core.fp[FP_DT]
    if amp == 0.0:
        return d, slips
    for b in range(core.num_envs):
        theta = roll_angle(int(core.t[b]), amp, omega, dt)
        p_slip = min(1.0, core.fp[FP_SLIP_GAIN] * abs(theta))
        if p_slip <= 0.0:
            continue
        key = core.episode_key[b]
        for i in np.flatnonzero(d[b].any(-1)):
            if draw_uniform(key, int(core.t[b]), STREAM_SLIP, int(i)) < p_slip:
                d[b, i] = (1 if theta > 0 else -1, 0)
                slips[b, i] = True
    return d, slips


def intended_targets(core: DeckCore, pos0, dyn0, d):
    """Target cell of every robot and its obstacle collisions (off deck, static, sudden)."""
    h, w = core.layout.shape
    tgt = pos0 + d
    moving = d.any(-1)
    inside = (tgt[..., 0] >= 0) & (tgt[..., 0] < h) & (tgt[..., 1] >= 0) & (tgt[..., 1] < w)
    r, c = np.clip(tgt[..., 0], 0, h - 1), np.clip(tgt[..., 1], 0, w - 1)
    bidx = np.arange(core.num_envs)[:, None]
    obstacle = moving & (~inside | core.static[r, c].astype(bool) | dyn0[bidx, r, c].astype(bool))
    tgt[obstacle] = pos0[obstacle]
    return tgt, moving & ~obstacle, obstacle


def _codes(core: DeckCore, cells: np.ndarray) -> np.ndarray:
    return cells[..., 0] * core.layout.shape[1] + cells[..., 1]


def reference_resolution(core: DeckCore, pos0, tgt):
    """The documented conflict rules, written independently of the kernel (vectorised over
    decks): swaps block both robots, then rounds of vertex blocking (every mover into a cell
    claimed twice goes back) until no cell is claimed twice.

    Returns the final cells, the agent-collision mask and the conflict events per deck (one per
    swapping pair, one per contested cell and round).
    """
    b, n = pos0.shape[:2]
    hw = core.layout.shape[0] * core.layout.shape[1]
    bidx = np.repeat(np.arange(b), n).reshape(b, n)
    home, code = _codes(core, pos0), _codes(core, tgt)
    occ = np.full((b, hw), -1, np.int64)
    occ[bidx, home] = np.arange(n)[None, :]
    moving = code != home
    j = occ[bidx, code]
    jj = np.where(j >= 0, j, 0)
    swap = moving & (j >= 0) & (code[bidx, jj] == home)
    events = swap.sum(1) // 2
    code = np.where(swap, home, code)
    agent = swap.copy()
    while True:
        cnt = np.zeros((b, hw), np.int64)
        np.add.at(cnt, (bidx, code), 1)
        events += (cnt > 1).sum(1)
        blocked = (code != home) & (cnt[bidx, code] > 1)
        if not blocked.any():
            break
        agent |= blocked
        code = np.where(blocked, home, code)
    w = core.layout.shape[1]
    return np.stack([code // w, code % w], -1), agent, events


def drive(p: dict, check) -> int:
    """Run ``p`` and call ``check(core, before, actions, d, slips, tgt, obstacle)`` after every
    step; returns the number of robot-steps checked."""
    rng = np.random.default_rng(p["seed"])
    core = DeckCore(
        num_envs=p["b"], num_agents=p["n"], layout=layout_arg(p["layout"]),
        disturbance=p["disturbance"], max_cycles=int(rng.integers(30, 61)),
        sway_amplitude_deg=float(rng.uniform(2.0, 20.0)), slip_gain=float(rng.uniform(1.0, 8.0)),
        obstacle_rate=0.4, max_dynamic_obstacles=int(rng.integers(1, 9)), request_rate=0.2,
        request_lead=(0, 5), request_window=(10, 30),
    )  # fmt: skip
    core.reset(seed=p["seed"])
    done = 0
    for _ in range(p["steps"]):
        redo = core.truncated | (rng.random(core.num_envs) < p["reset_prob"])
        if redo.all() and rng.random() < 0.5:
            core.reset()  # every deck: its next episode of the seed
        elif redo.any():
            core.reset(which=redo)
        actions = _random_actions(rng, core.num_envs, core.num_agents, p)
        before = {
            "pos": core.pos.astype(np.int64), "dyn": core.dyn.copy(), "stats": core.stats.copy(),
        }  # fmt: skip
        d, slips = effective_moves(core, actions)
        tgt, _, obstacle = intended_targets(core, before["pos"], before["dyn"], d)
        core.step(actions)
        check(core, before, actions, d, slips, tgt, obstacle)
        done += actions.size
    return done


#: 40 examples of 16-64 decks each: over a thousand random sequences per test (~10 s idle).
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(runs())
def test_a_lone_move_into_a_free_cell_always_arrives_and_every_block_has_a_cause(p):
    """Liveness: a robot that drives alone into a free cell (in bounds, no static or sudden
    obstacle, nobody standing there, nobody else entering it, hence no swap) gets there, in
    every step of every episode. And a robot that drove, was not stopped by an obstacle and did
    not move was blocked by a robot of the same step: another one entering its target cell, one
    standing in it that did not leave, or a swap partner."""

    def check(core, before, actions, d, slips, tgt, obstacle):
        pos0, pos1 = before["pos"], core.pos.astype(np.int64)
        b, n = pos0.shape[:2]
        hw = core.layout.shape[0] * core.layout.shape[1]
        bidx = np.repeat(np.arange(b), n).reshape(b, n)
        home, code = _codes(core, pos0), _codes(core, tgt)
        claims = np.zeros((b, hw), np.int64)
        np.add.at(claims, (bidx, code), 1)  # stayers claim their own cell
        occ0 = np.full((b, hw), -1, np.int64)
        occ0[bidx, home] = np.arange(n)[None, :]
        moving = code != home
        alone = moving & (claims[bidx, code] == 1) & (occ0[bidx, code] < 0)
        arrived = (pos1 == tgt).all(-1)
        assert arrived[alone].all(), (
            f"robots {np.argwhere(alone & ~arrived).tolist()} moved alone into a free cell and "
            "were blocked"
        )
        stayed = (pos1 == pos0).all(-1)
        assert (arrived | stayed).all(), "a robot ended neither on its target nor at home"
        assert stayed[obstacle].all()
        blocked = moving & stayed
        j = occ0[bidx, code]
        jj = np.where(j >= 0, j, 0)
        contender = claims[bidx, code] >= 2
        occupant_stays = (j >= 0) & (_codes(core, pos1)[bidx, jj] == code)
        swap = (j >= 0) & (code[bidx, jj] == home)
        unexplained = blocked & ~(contender | occupant_stays | swap)
        assert not unexplained.any(), (
            f"robots {np.argwhere(unexplained).tolist()} were blocked by nobody"
        )
        # the events say the same
        assert np.array_equal(core.events[..., EV_COLL_OBST].astype(bool), obstacle)
        assert np.array_equal(core.events[..., EV_COLL_AGENT].astype(bool), blocked)

    checked = drive(p, check)
    assert checked >= 30 * 2 * 4


@SETTINGS
@given(runs())
def test_moves_and_conflict_counts_match_the_documented_rules(p):
    """Every step's positions, collision events, last moves and the collision / conflict / slip
    counters equal an independent implementation of the rules in docs/deck_swarm.md."""
    seen = {"conflicts": 0}

    def check(core, before, actions, d, slips, tgt, obstacle):
        pos0 = before["pos"]
        final, agent, events = reference_resolution(core, pos0, tgt)
        np.testing.assert_array_equal(core.pos, final)
        np.testing.assert_array_equal(core.events[..., EV_COLL_AGENT].astype(bool), agent)
        np.testing.assert_array_equal(core.events[..., EV_COLL_OBST].astype(bool), obstacle)
        moved = final - pos0
        np.testing.assert_array_equal(
            core.last_move, MOVE_CODE[3 * (moved[..., 0] + 1) + moved[..., 1] + 1]
        )
        delta = core.stats - before["stats"]
        np.testing.assert_array_equal(delta[:, ST_COLL_AGENT], agent.sum(1))
        np.testing.assert_array_equal(delta[:, ST_COLL_OBST], obstacle.sum(1))
        np.testing.assert_array_equal(delta[:, ST_CONFLICTS], events)
        np.testing.assert_array_equal(delta[:, ST_SLIPS], slips.sum(1))
        seen["conflicts"] += int(events.sum())

    drive(p, check)
    if p["n"] >= 8 and p["layout"] == "small" and p["move_prob"] > 0.5:
        assert seen["conflicts"] > 0  # the run did exercise the conflict rules
