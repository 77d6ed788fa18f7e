"""Every view channel, every proprioceptive field and the global state, against values worked
out by hand on small hand-built decks (see docs/deck_swarm.md, "Observations").

Window coordinates: ``view[y, x]`` is the cell ``(row - r + y, col - r + x)`` of an observer at
``(row, col)`` with view radius ``r``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from embodied_envs.deck import PROPRIO_FIELDS, VIEW_CHANNELS
from embodied_envs.deck.core import DOWN, LEFT, RIGHT, SIGNAL, UP, WAIT
from embodied_envs.deck.observations import (
    AGENT_FIELDS,
    OBSTACLE_FIELDS,
    PAST_FIELDS,
    REQUEST_FIELDS,
    STATE_GRID_CHANNELS,
)

from .helpers import CORRIDOR, scenario, set_request, step

CH = {name: k for k, name in enumerate(VIEW_CHANNELS)}
P = {name: k for k, name in enumerate(PROPRIO_FIELDS)}

# 5 x 7: supply points (0, 0) and (4, 6); aircraft 0 at (0, 6), aircraft 1 at (3, 3); island (1, 2)
DECK = """
S.....T
..#....
.......
...T...
......S
"""
H, W = 5, 7


def test_channel_and_field_names_are_the_documented_ones():
    assert VIEW_CHANNELS == (
        "static_obstacle", "dynamic_obstacle", "agents", "supply", "aircraft", "open_request",
        "predicted_occupancy", "recent_occupancy", "signal",
    )  # fmt: skip
    assert len(PROPRIO_FIELDS) == 16


def two_steps_scene(**kwargs):
    """Five robots after two steps (beta_l = beta_h = 2, view radius 2):

    ========  ============  ============  ===========  =====================================
    robot     start         step 0        step 1       after (t = 2)
    ========  ============  ============  ===========  =====================================
    0 (obs.)  (3, 1)        up (2, 1)     up (1, 1)    last move up, load 2 of 4
    1         (2, 0)        wait          signal       stays, signalled
    2         (1, 3)        up (0, 3)     left (0, 2)  last move left
    3         (1, 6)        left (1, 5)   left (1, 4)  Chebyshev distance 3 from robot 0
    4         (3, 2)        down (4, 2)   right (4, 3) Chebyshev distance 3 from robot 0
    ========  ============  ============  ===========  =====================================

    A sudden obstacle stands on (2, 2); aircraft 1 has a request (3 units, open 2..11).
    """
    core = scenario(
        DECK, positions=[(3, 1), (2, 0), (1, 3), (1, 6), (3, 2)], loads=[2, 0, 1, 0, 4],
        view_radius=2, congestion_beta_l=2, congestion_beta_h=2, **kwargs,
    )  # fmt: skip
    core.dyn[0, 2, 2] = 1
    core.obst[0, 0] = (2, 2, 9)
    set_request(core, 1, 3, 2, 11)
    step(core, UP, WAIT, UP, LEFT, DOWN)
    step(core, UP, SIGNAL, LEFT, LEFT, RIGHT)
    assert core.pos[0].tolist() == [[1, 1], [2, 0], [0, 2], [1, 4], [4, 3]]
    assert core.events[0, :, 3:5].sum() == 0  # no collision on the way
    return core


def grid(cells: dict[tuple[int, int], float], size: int = 5) -> np.ndarray:
    out = np.zeros((size, size), np.float32)
    for (y, x), v in cells.items():
        out[y, x] = v
    return out


def test_every_view_channel_of_one_robot():
    core = two_steps_scene()
    v = core.view[0, 0, -1]  # robot 0 at (1, 1): rows -1..3, columns -1..3
    # off the deck (row -1, column -1) reads as static obstacle; the island (1, 2) too
    static = np.array(
        [[1, 1, 1, 1, 1], [1, 0, 0, 0, 0], [1, 0, 0, 1, 0], [1, 0, 0, 0, 0], [1, 0, 0, 0, 0]],
        np.float32,
    )
    np.testing.assert_array_equal(v[CH["static_obstacle"]], static)
    np.testing.assert_array_equal(v[CH["dynamic_obstacle"]], grid({(3, 3): 1}))
    # robots 2 (0, 2) and 1 (2, 0); not the observer itself, not robots 3 and 4 outside
    np.testing.assert_array_equal(v[CH["agents"]], grid({(1, 3): 1, (3, 1): 1}))
    np.testing.assert_array_equal(v[CH["supply"]], grid({(1, 1): 1}))  # (0, 0)
    np.testing.assert_array_equal(v[CH["aircraft"]], grid({(4, 4): 1}))  # (3, 3); (0, 6) is out
    # t = 2 = t_open of a 10-step window: (t_due - t + 1) / (t_due - t_open + 1) = 1
    np.testing.assert_array_equal(v[CH["open_request"]], grid({(4, 4): 1.0}))
    # predicted (constant velocity, / beta_h): robot 2 drives left to (0, 1) then (0, 0);
    # robot 1 stands at (2, 0) both steps. Robot 0's own path (0, 1), (0, 1) is not in it,
    # robot 3's predicted (1, 3), (1, 3) neither: robot 3 is outside the window
    np.testing.assert_array_equal(
        v[CH["predicted_occupancy"]], grid({(1, 2): 0.5, (1, 1): 0.5, (3, 1): 1.0})
    )
    # recorded (/ beta_l): robot 2 was on (0, 3) and (1, 3), robot 1 on (2, 0) twice; robot 0's
    # own (2, 1), (3, 1) are not in it, robot 4's (3, 2) neither (robot 4 is outside)
    np.testing.assert_array_equal(
        v[CH["recent_occupancy"]], grid({(1, 4): 0.5, (2, 4): 0.5, (3, 1): 1.0})
    )
    np.testing.assert_array_equal(v[CH["signal"]], grid({(3, 1): 1}))  # robot 1 signalled


def test_occupancy_channels_of_a_second_observer_see_a_robot_at_exactly_the_radius():
    core = two_steps_scene()
    v = core.view[0, 2, -1]  # robot 2 at (0, 2): rows -2..2, columns 0..4
    # robot 3 at (1, 4) is at Chebyshev distance 2 = r: its prediction (1, 3) counts; robot 0's
    # (0, 1) twice; robot 1 (2, 0) at distance 2 too. Robot 2's own (0, 1), (0, 0) are left out
    np.testing.assert_array_equal(
        v[CH["predicted_occupancy"]], grid({(3, 3): 1.0, (2, 1): 1.0, (4, 0): 1.0})
    )
    # recorded: robot 0 was on (2, 1) (and (3, 1), outside the window), robot 1 on (2, 0);
    # robot 3's (1, 5), (1, 6) are outside; robot 2's own (0, 3), (1, 3) are left out
    np.testing.assert_array_equal(v[CH["recent_occupancy"]], grid({(4, 1): 0.5, (4, 0): 1.0}))
    np.testing.assert_array_equal(
        v[CH["static_obstacle"]],
        np.array([[1] * 5, [1] * 5, [0] * 5, [0, 0, 1, 0, 0], [0] * 5], np.float32),
    )
    np.testing.assert_array_equal(v[CH["agents"]], grid({(3, 1): 1, (3, 4): 1, (4, 0): 1}))


def test_every_proprio_field():
    core = two_steps_scene()
    p = core.proprio[0]
    # robot 0 at (1, 1), load 2 of 4, last move up; nearest open request: aircraft 1 at (3, 3);
    # nearest supply point (0, 0)
    expected0 = {
        "load_fraction": 0.5, "last_move_none": 0, "last_move_up": 1, "last_move_down": 0,
        "last_move_left": 0, "last_move_right": 0, "imu_roll": 0, "imu_roll_rate": 0,
        "request_drow": 2 / H, "request_dcol": 2 / W, "request_time_left": 1.0,
        "has_request": 1, "supply_drow": -1 / H, "supply_dcol": -1 / W,
        "row": 1 / (H - 1), "col": 1 / (W - 1),
    }  # fmt: skip
    got = dict(zip(PROPRIO_FIELDS, p[0].tolist()))
    assert got == pytest.approx(expected0, abs=1e-7)
    # the request vector points from the robot to the aircraft: signs follow the geometry
    assert p[3, P["request_drow"]] == pytest.approx(2 / H)  # robot 3 at (1, 4): below ...
    assert p[3, P["request_dcol"]] == pytest.approx(-1 / W)  # ... and to the left
    assert p[4, P["request_drow"]] == pytest.approx(-1 / H)  # robot 4 at (4, 3): above
    assert p[4, P["request_dcol"]] == 0.0
    assert p[4, P["supply_drow"]] == 0.0 and p[4, P["supply_dcol"]] == pytest.approx(3 / W)
    assert p[4, P["load_fraction"]] == 1.0 and p[2, P["load_fraction"]] == 0.25
    for i, move in ((1, "none"), (2, "left"), (3, "left"), (4, "right")):
        onehot = p[i, P["last_move_none"] : P["last_move_right"] + 1].tolist()
        names = ("none", "up", "down", "left", "right")
        assert onehot == [float(m == move) for m in names], i
    assert p[4, P["row"]] == 1.0 and p[4, P["col"]] == pytest.approx(3 / (W - 1))


def test_no_open_request_zeroes_the_request_fields():
    core = scenario(DECK, positions=[(2, 2), (4, 4)])
    set_request(core, 1, 2, 5, 30)  # not open before t = 5
    p = core.proprio[0]
    for name in ("request_drow", "request_dcol", "request_time_left", "has_request"):
        assert p[0, P[name]] == 0.0, name
    assert core.view[0, 0, -1, CH["open_request"]].sum() == 0.0
    assert core.view[0, 0, -1, CH["aircraft"]].sum() == 1.0  # (3, 3) is in the window


def test_request_urgency_at_t_open_mid_window_and_t_due():
    """Request (2 units, t_open 1, t_due 4): window 4 steps; view, proprio and state agree."""
    core = scenario(CORRIDOR, positions=[(2, 0), (2, 4)])  # aircraft 0 at (0, 4), 3 x 5 deck
    set_request(core, 0, 2, 1, 4)
    r = core.cfg.view_radius
    hw = 15
    q = 0 * 5 + 4
    expected = [0.0, 1.0, 0.75, 0.5, 0.25, 0.0]  # t = 0 (not yet open) ... 4 (t_due), 5 (gone)
    for t, u in enumerate(expected):
        assert int(core.t[0]) == t
        v1 = core.view[0, 1, -1, CH["open_request"]]
        assert v1[r - 2, r] == pytest.approx(u), t  # robot 1 at (2, 4), aircraft two rows up
        assert v1.sum() == pytest.approx(u)
        p0, p1 = core.proprio[0, 0], core.proprio[0, 1]
        assert p0[P["request_time_left"]] == pytest.approx(u) and p0[P["has_request"]] == (u > 0)
        if u > 0:
            assert p0[P["request_drow"]] == pytest.approx(-2 / 3)
            assert p0[P["request_dcol"]] == pytest.approx(4 / 5)
            assert p1[P["request_drow"]] == pytest.approx(-2 / 3) and p1[P["request_dcol"]] == 0
        state = core.state()[0]
        assert state[4 * hw + q] == pytest.approx(u)  # open_request_time_left plane
        step(core, WAIT, WAIT)
    assert core.stats[0, 2] == 1  # it timed out at the end of step 4


@pytest.mark.parametrize(
    "t, roll, rate",
    [(0, 0.0, 1.0), (5, 1.0, 0.0), (10, 0.0, -1.0), (15, -1.0, 0.0), (20, 0.0, 1.0)],
)
def test_imu_roll_and_roll_rate_under_sway(t, roll, rate):
    """theta = A sin(2 pi f t), f = 0.05 Hz, 1 s steps: a 20-step period. The IMU fields carry
    theta / A and theta_dot / (2 pi f A)."""
    core = scenario(CORRIDOR, disturbance="sway", sway_amplitude_deg=7.0)
    for _ in range(t):
        step(core, WAIT, WAIT)  # waiting robots never slip
    assert core.pos[0].tolist() == [[2, 0], [2, 4]]
    for i in range(2):
        assert core.proprio[0, i, P["imu_roll"]] == pytest.approx(roll, abs=1e-6)
        assert core.proprio[0, i, P["imu_roll_rate"]] == pytest.approx(rate, abs=1e-6)
    state = core.state()[0]
    assert state[-3] == pytest.approx(roll, abs=1e-6) and state[-2] == pytest.approx(rate, abs=1e-6)
    assert state[-1] == pytest.approx(t / core.cfg.max_cycles)
    mid = scenario(CORRIDOR, disturbance="sway")
    for _ in range(3):
        step(mid, WAIT, WAIT)
    assert mid.proprio[0, 0, P["imu_roll"]] == pytest.approx(math.sin(2 * math.pi * 0.05 * 3))
    calm = scenario(CORRIDOR)  # no sway: the IMU reads nothing
    for _ in range(t):
        step(calm, WAIT, WAIT)
    assert calm.proprio[0, :, P["imu_roll"] : P["imu_roll_rate"] + 1].tolist() == [[0, 0]] * 2


def test_global_state_every_block_by_hand():
    """Two robots, beta_l = 3 (two past positions each), two obstacle slots."""
    core = scenario(
        DECK, positions=[(3, 1), (2, 5)], loads=[1, 0], congestion_beta_l=3,
        disturbance="obstacles", obstacle_rate=0.0, max_dynamic_obstacles=2,
        obstacle_duration=(10, 30), request_lead=(0, 5), request_window=(30, 60), max_cycles=200,
    )  # fmt: skip
    core.dyn[0, 3, 5] = 1
    core.obst[0, 0] = (3, 5, 7)  # row != col: the slot's fields cannot be read swapped
    core.dyn[0, 4, 0] = 1
    core.obst[0, 1] = (4, 0, 2)  # clears after two steps
    set_request(core, 1, 3, 4, 20)
    step(core, UP, LEFT)  # (2, 1), (2, 4)
    step(core, UP, DOWN)  # (1, 1), (3, 4)
    assert core.pos[0].tolist() == [[1, 1], [3, 4]]
    s = core.state()[0]
    n, a, hw = 2, 2, H * W
    assert core.num_past_steps == 2
    per_robot = len(AGENT_FIELDS) + 2 * len(PAST_FIELDS)  # its fields and two past positions
    tail = len(REQUEST_FIELDS) * a + len(OBSTACLE_FIELDS) * 2 + 3
    assert len(s) == len(STATE_GRID_CHANNELS) * hw + per_robot * n + tail
    planes = s[: 8 * hw].reshape(8, H, W)
    plane = dict(zip(STATE_GRID_CHANNELS, planes))
    np.testing.assert_array_equal(plane["static_obstacle"], core.layout.static_obstacle)
    assert plane["dynamic_obstacle"].sum() == 1 and plane["dynamic_obstacle"][3, 5] == 1
    assert plane["supply"][0, 0] == 1 and plane["supply"][4, 6] == 1 and plane["supply"].sum() == 2
    assert plane["aircraft"][0, 6] == 1 and plane["aircraft"][3, 3] == 1
    assert plane["open_request_time_left"].sum() == 0  # opens at t = 4, now t = 2
    assert plane["request_remaining"][3, 3] == pytest.approx(3 / 4)  # / request_amount[1]
    assert plane["request_remaining"].sum() == pytest.approx(3 / 4)
    assert plane["agents"][1, 1] == 1 and plane["agents"][3, 4] == 1 and plane["agents"].sum() == 2
    assert plane["agent_load"][1, 1] == pytest.approx(1 / 4) and plane["agent_load"].sum() == 0.25
    o = 8 * hw
    rows, cols = 1 / (H - 1), 1 / (W - 1)
    agents = s[o : o + 5 * n].reshape(n, 5)  # row, col, load, last move / 4, signal
    np.testing.assert_allclose(agents[0], [1 * rows, 1 * cols, 0.25, 1 / 4, 0], atol=1e-7)
    np.testing.assert_allclose(agents[1], [3 * rows, 4 * cols, 0.0, 2 / 4, 0], atol=1e-7)
    o += 5 * n
    past = s[o : o + 2 * 2 * n].reshape(2, n, 2)  # one step ago, then two steps ago
    np.testing.assert_allclose(past[0], [[2 * rows, 1 * cols], [2 * rows, 4 * cols]], atol=1e-7)
    np.testing.assert_allclose(past[1], [[3 * rows, 1 * cols], [2 * rows, 5 * cols]], atol=1e-7)
    o += 2 * 2 * n
    req = s[o : o + 5 * a].reshape(a, 5)  # active, open, remaining, time to open, time to due
    np.testing.assert_array_equal(req[0], np.zeros(5))
    # max lead = request_lead[1] + 1 = 6; max window = request_lead[1] + request_window[1] = 65
    np.testing.assert_allclose(req[1], [1, 0, 3 / 4, (4 - 2) / 6, (20 - 2) / 65], atol=1e-7)
    o += 5 * a
    slots = s[o : o + 4 * 2].reshape(2, 4)  # active, row, col, steps left / obstacle_duration[1]
    np.testing.assert_allclose(slots[0], [1, 3 * rows, 5 * cols, 5 / 30], atol=1e-7)
    np.testing.assert_array_equal(slots[1], np.zeros(4))  # expired: its cell is free again
    o += 4 * 2
    np.testing.assert_allclose(s[o:], [0.0, 0.0, 2 / 200], atol=1e-7)  # no sway; t / max_cycles
    assert core.dyn[0, 4, 0] == 0
