"""The expert planner: collision-free, successful, batch-consistent, and exact about the rules."""

from __future__ import annotations

import numpy as np
import pytest

from embodied_envs.deck import DeckCore, PlannerPolicy
from embodied_envs.deck.core import ST_ERROR, ST_OVERLOAD, ST_SUCCESS
from embodied_envs.deck.planner import parking_cells, safety_filter

from .helpers import scenario

# narrow lanes, a dead end and a one-cell gap: PIBT has to push robots out of the way
CUSTOM_MAP = """
S...#.....T
.##.#.###..
.#.......#.
.#.####..#T
@@@@....#..
..S........
"""


# the request stream the thresholds below were set for (pinned: the config defaults may change)
REQUESTS = dict(request_rate=0.05, request_window=(30, 60), request_lead=(0, 5))


def _episodes(
    episodes: int, seed: int = 100, policy_kwargs: dict | None = None, **kwargs
) -> tuple[dict, PlannerPolicy]:
    """Run planner episodes on one deck; return the per-episode metrics stacked, and the policy."""
    core = DeckCore(num_envs=1, **{**REQUESTS, **kwargs})
    policy = PlannerPolicy(core, seed=0, **(policy_kwargs or {}))
    rows = []
    for ep in range(episodes):
        core.reset(seed=seed + ep)
        while not core.truncated[0]:
            core.step(policy())
        rows.append({k: v[0] for k, v in core.episode_metrics().items() if v.ndim == 1})
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}, policy


def _assert_clean(m: dict, policy: PlannerPolicy) -> None:
    assert m["collisions_agent"].sum() == 0
    assert m["collisions_obstacle"].sum() == 0
    assert m["overloads"].sum() == 0
    assert m["execution_errors"].sum() == 0
    assert policy.filtered.sum() == 0  # PIBT never hands the filter a conflict


@pytest.mark.parametrize("slack_weight", [0.4, None])  # greedy matching, deadline order
def test_small_n4_collision_free_and_successful(slack_weight):
    options = {"slack_weight": slack_weight}
    m, policy = _episodes(4, num_agents=4, layout="small", max_cycles=120, policy_kwargs=options)
    _assert_clean(m, policy)
    assert m["requests_issued"].sum() >= 20
    assert m["success_rate"].mean() >= 0.97


def test_large_n16_collision_free_and_successful():
    m, policy = _episodes(2, num_agents=16, layout="large", max_cycles=150)
    _assert_clean(m, policy)
    assert m["requests_issued"].sum() >= 30
    assert m["success_rate"].mean() >= 0.97


@pytest.mark.parametrize("num_agents", [3, 10])
def test_custom_map_text(num_agents):
    m, policy = _episodes(3, num_agents=num_agents, layout=CUSTOM_MAP, max_cycles=120)
    _assert_clean(m, policy)
    assert m["requests_delivered"].sum() >= 10
    assert m["success_rate"].mean() >= 0.9


def test_sudden_obstacles_are_replanned_around():
    m, policy = _episodes(3, num_agents=8, layout="small", max_cycles=150, disturbance="obstacles")
    _assert_clean(m, policy)  # they appear at the end of a step, so replanning sees them in time
    assert m["success_rate"].mean() >= 0.95


def test_sway_runs_and_delivers():
    m, policy = _episodes(3, num_agents=8, layout="small", max_cycles=150, disturbance="sway")
    assert m["slips"].sum() > 0  # the disturbance is really on
    assert m["success_rate"].mean() >= 0.9
    # slips make a few collisions unavoidable; the precautions keep them rare
    assert m["collisions"].sum() <= 0.05 * 3 * 150 * 8
    assert m["overloads"].sum() == 0


def test_waits_for_t_open_and_loads_without_overload():
    # one loaded robot next to the aircraft (request opens at t = 6), one empty robot at supply
    core = scenario(positions=[(0, 3), (0, 0)], loads=[2, 0], request=(4, 6, 40))
    policy = PlannerPolicy(core)
    delivered_at = None
    for _ in range(30):
        core.step(policy())
        if delivered_at is None and core.stats[0, ST_SUCCESS]:
            delivered_at = int(core.t[0]) - 1
    assert core.stats[0, ST_ERROR] == 0  # no unload before t_open, no load off a supply point
    assert core.stats[0, ST_OVERLOAD] == 0
    assert delivered_at is not None and delivered_at >= 6
    assert core.stats[0, ST_SUCCESS] == 1


def test_never_writes_the_core_state():
    core = DeckCore(num_envs=2, num_agents=6, layout="small", disturbance="obstacles")
    core.reset(seed=3)
    policy = PlannerPolicy(core)
    for _ in range(20):
        before = {k: v.copy() for k, v in vars(core).items() if isinstance(v, np.ndarray)}
        actions = policy()
        for k, v in before.items():
            assert np.array_equal(getattr(core, k), v), k
        core.step(actions)


# the state the planner reads, copied from a batched deck into a single-deck core
_READ = ("pos", "load", "dyn", "req_active", "req_rem", "req_open", "req_due", "t")


@pytest.mark.parametrize("num_envs", [3, 16])  # the serial and the parallel kernel
def test_batched_decks_act_like_single_decks(num_envs):
    kwargs = dict(num_agents=6, layout="small", disturbance="obstacles", **REQUESTS)
    batch = DeckCore(num_envs=num_envs, **kwargs)
    batch.reset(seed=11)
    singles = [DeckCore(num_envs=1, **kwargs) for _ in range(num_envs)]
    for core in singles:
        core.reset(seed=0)
    batch_policy = PlannerPolicy(batch, seed=5)
    single_policies = [PlannerPolicy(core, seed=5) for core in singles]
    moved = 0
    for _ in range(40):
        actions = batch_policy()
        for b, (core, policy) in enumerate(zip(singles, single_policies)):
            for name in _READ:
                getattr(core, name)[0] = getattr(batch, name)[b]
            np.testing.assert_array_equal(policy()[0], actions[b])
        moved += int(((actions >= 1) & (actions <= 4)).sum())
        batch.step(actions)
    assert moved > 0


def test_safety_filter_blocks_exactly_what_the_core_blocks():
    """Random intended moves: after the filter the core sees no collision, and the filter only
    stops moves that the core itself would have blocked."""
    rng = np.random.default_rng(0)
    core = DeckCore(num_envs=1, num_agents=40, layout="small", congestion=False)
    policy = PlannerPolicy(core)
    w = core.layout.shape[1]
    deltas = np.array([0, -w, w, -1, 1])
    n_blocked = 0
    for trial in range(30):
        core.reset(seed=trial)
        cell = (core.pos[0, :, 0] * w + core.pos[0, :, 1]).astype(np.int64)
        occ = np.full(policy._nb.shape[0], -1, np.int64)
        occ[cell] = np.arange(len(cell))
        raw = rng.integers(0, 5, size=len(cell))
        tgt = cell + deltas[raw]
        # the planner never aims off the deck (its targets come from the neighbour table), and in
        # flat indices such a move would wrap around: keep those agents still
        r, c = core.pos[0, :, 0], core.pos[0, :, 1]
        h = core.layout.shape[0]
        off = (
            ((raw == 1) & (r == 0)) | ((raw == 2) & (r == h - 1))
            | ((raw == 3) & (c == 0)) | ((raw == 4) & (c == w - 1))
        )  # fmt: skip
        raw[off] = 0
        tgt[off] = cell[off]
        filtered = tgt.copy()
        n = safety_filter(cell, filtered, occ, policy._nb, core.dyn.reshape(-1))
        kept = np.where(filtered != cell, raw, 0)
        # the core with the raw moves: which agents really moved?
        probe = DeckCore(num_envs=1, num_agents=40, layout="small", congestion=False)
        probe.reset(seed=trial)
        probe.step(raw[None])
        really_moved = (probe.pos[0] != core.pos[0]).any(axis=1)
        np.testing.assert_array_equal(really_moved, filtered != cell)
        core.step(kept[None])
        assert core.episode_metrics()["collisions"][0] == 0
        n_blocked += n
    assert n_blocked > 0  # the random moves did conflict


def test_random_maps_never_collide():
    """Random small maps (walls, pockets, unreachable corners, crowds): no collision, no filter
    intervention, no error, no overload, whatever the map."""
    rng = np.random.default_rng(7)
    runs = 0
    for trial in range(40):
        h, w = rng.integers(3, 10), rng.integers(3, 14)
        grid = np.where(rng.random((h, w)) < rng.uniform(0, 0.35), "#", ".")
        cells = rng.permutation(h * w)[: rng.integers(2, 6)]
        for k, cell in enumerate(cells):
            grid[cell // w, cell % w] = "S" if k == 0 or rng.random() < 0.3 else "T"
        free = int((grid == ".").sum())
        if free < 2 or not (grid == "T").any():
            continue
        n = int(rng.integers(1, free))
        text = "\n".join("".join(r) for r in grid)
        core = DeckCore(
            num_envs=1, num_agents=n, layout=text, max_cycles=60, request_window=(20, 40),
            request_lead=(0, 5), disturbance="obstacles",
        )  # fmt: skip
        policy = PlannerPolicy(core, seed=trial)
        core.reset(seed=trial)
        while not core.truncated[0]:
            core.step(policy())
        m = core.episode_metrics()
        assert m["collisions"][0] == 0 and policy.filtered[0] == 0, grid
        assert m["execution_errors"][0] == 0 and m["overloads"][0] == 0, grid
        runs += 1
    assert runs >= 20


def test_bad_slack_weight_is_refused():
    with pytest.raises(ValueError, match="slack_weight"):
        PlannerPolicy(DeckCore(num_envs=1, num_agents=2, layout="small"), slack_weight=-1)


def test_parking_cells_avoid_points_and_passages():
    core = DeckCore(num_envs=1, num_agents=2, layout=CUSTOM_MAP)
    ok = parking_cells(core)
    lay = core.layout
    for r, c in np.concatenate([lay.supply_cells, lay.target_cells]):
        assert not ok[max(r - 1, 0) : r + 2, c].any() and not ok[r, max(c - 1, 0) : c + 2].any()
    assert not ok[2, 2]  # the one-lane cell between the two walls
    assert ok.any()


#: A supply point inside the mid-deck crossing (a candidate `carrier` design, not shipped): the
#: planner's two empty robots shuttle left and right above it from about step 7 and never enter.
CROSSING_SUPPLY_MAP = """
PPPP.PPPP.EEE.PPPP.PPP
..T....T.......T...T..
.PPPPPPPPPSPPPPPPPPPP.
..T....T........T...T.
PPPP.PPPP.##S#.PPPP.PP
"""


@pytest.mark.xfail(strict=True, reason="known planner livelock: PIBT does not guarantee progress "
                   "when the only way to a supply point crosses another robot's route")  # fmt: skip
def test_known_livelock_at_a_supply_point_inside_a_crossing():
    from embodied_envs.deck.rollout import run_deck_rollout

    run = run_deck_rollout({"layout": CROSSING_SUPPLY_MAP, "num_agents": 2}, episodes=1,
                           policy="planner", seed=10010, progress=False)  # fmt: skip
    assert run["summary"]["requests_delivered"] > 0
