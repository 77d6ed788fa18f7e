"""Sway at probability 1: every driving robot slips exactly one cell downhill, handling fails.

theta(t) = A sin(2 pi f t) with f = 0.05 Hz and 1 s steps: theta > 0 for t = 1..9 (downhill is
towards higher rows), theta < 0 for t = 11..19 (towards lower rows), theta = 0 at t = 0 (and,
up to rounding, at t = 10). With slip_gain = 1000 the slip probability min(1, 1000 |theta|) is 1
whenever |theta| > 1e-3 rad.
"""

from __future__ import annotations

import pytest

from embodied_envs.deck.core import (
    DOWN,
    LEFT,
    LOAD,
    RIGHT,
    ST_DRAWN,
    ST_ERROR,
    ST_HANDLING_FAIL,
    ST_SLIPS,
    UNLOAD,
    UP,
    WAIT,
)
from embodied_envs.deck.rewards import EV_COLL_AGENT, EV_COLL_OBST, EV_STEP

from .helpers import CORRIDOR, scenario, step

# 12 x 5 open floor; supply (0, 0), one aircraft (0, 4)
OPEN = "S...T\n" + ".....\n" * 11


def test_every_move_slips_one_cell_downhill_with_the_roll():
    core = scenario(OPEN, positions=[(2, 2), (11, 0)], disturbance="sway", slip_gain=1000.0)
    step(core, WAIT, WAIT)  # t = 0: theta = 0
    moves = (UP, LEFT, RIGHT, DOWN, UP, LEFT, RIGHT, DOWN, UP)
    for t, move in enumerate(moves, start=1):  # theta > 0: one row down, whatever the move
        slips = int(core.stats[0, ST_SLIPS])
        step(core, move, LEFT if t == 1 else WAIT)
        assert core.pos[0, 0].tolist() == [2 + t, 2], t
        assert core.last_move[0, 0] == DOWN
        assert core.stats[0, ST_SLIPS] == slips + 1 + (t == 1)
    # robot 1 on the last row slipped off the deck at t = 1: an obstacle collision, no move
    assert core.pos[0, 1].tolist() == [11, 0]
    step(core, WAIT, WAIT)  # t = 10
    for t, move in enumerate(moves, start=11):  # theta < 0: one row up
        step(core, move, WAIT)
        assert core.pos[0, 0].tolist() == [11 - (t - 10), 2], t
        assert core.last_move[0, 0] == UP
    assert core.stats[0, ST_SLIPS] == 19
    assert core.pos[0, 1].tolist() == [11, 0]  # a waiting robot never slips


def test_a_slip_off_the_deck_is_an_obstacle_collision():
    core = scenario(OPEN, positions=[(11, 0), (5, 2)], disturbance="sway", slip_gain=1000.0)
    step(core, WAIT, WAIT)
    step(core, RIGHT, WAIT)  # t = 1: slips down, off the last row
    assert core.pos[0, 0].tolist() == [11, 0]
    assert core.events[0, 0, EV_COLL_OBST] == 1 and core.events[0, 0, EV_COLL_AGENT] == 0
    assert core.rewards[0, 0] == pytest.approx(-0.1 - 0.2)
    assert core.stats[0, ST_SLIPS] == 1


def test_a_slip_into_a_robot_below_is_an_agent_collision():
    core = scenario(OPEN, positions=[(4, 2), (5, 2)], disturbance="sway", slip_gain=1000.0)
    step(core, WAIT, WAIT)
    step(core, LEFT, WAIT)  # slips down into robot 1, which waits
    assert core.pos[0].tolist() == [[4, 2], [5, 2]]
    assert core.events[0, :, EV_COLL_AGENT].tolist() == [1, 0]


def test_without_roll_nothing_slips_and_gain_zero_never_slips():
    calm = scenario(OPEN, positions=[(2, 2), (8, 2)], disturbance="sway", slip_gain=1000.0)
    step(calm, LEFT, RIGHT)  # t = 0: theta = 0, the moves happen as chosen
    assert calm.pos[0].tolist() == [[2, 1], [8, 3]]
    grip = scenario(OPEN, positions=[(2, 2), (8, 2)], disturbance="sway", slip_gain=0.0)
    for _ in range(5):
        step(grip, WAIT, WAIT)
    step(grip, LEFT, UP)
    assert grip.pos[0].tolist() == [[2, 1], [7, 2]] and grip.stats[0, ST_SLIPS] == 0


def test_handling_fails_under_roll_with_a_large_gain():
    core = scenario(CORRIDOR, positions=[(0, 0), (0, 4)], loads=[0, 2], request=(2, 0, 50),
                    disturbance="sway", handling_fail_gain=1000.0, slip_gain=0.0)  # fmt: skip
    step(core, WAIT, WAIT)  # t = 0
    step(core, LOAD, UNLOAD)  # t = 1: both fail, nothing moves, no event but the step
    assert core.load[0].tolist() == [0, 2] and core.req_rem[0, 0] == 2
    assert core.events[0, :, EV_STEP].tolist() == [1, 1] and core.events[0, :, 1:].sum() == 0
    assert core.rewards[0].tolist() == pytest.approx([-0.1, -0.1])
    assert core.stats[0, ST_HANDLING_FAIL] == 2 and core.stats[0, ST_ERROR] == 0
    assert core.stats[0, ST_DRAWN] == 0
    # an invalid action is still an execution error, not a handling failure
    step(core, UNLOAD, WAIT)
    assert core.stats[0, ST_ERROR] == 1 and core.stats[0, ST_HANDLING_FAIL] == 2
    # at theta = 0 handling works
    level = scenario(CORRIDOR, positions=[(0, 0), (0, 4)], loads=[0, 2], request=(2, 0, 50),
                     disturbance="sway", handling_fail_gain=1000.0)  # fmt: skip
    step(level, LOAD, UNLOAD)
    assert level.load[0].tolist() == [2, 0] and level.stats[0, ST_HANDLING_FAIL] == 0


def test_downhill_moves_also_slip_but_stay_downhill():
    core = scenario(OPEN, positions=[(2, 2), (8, 2)], disturbance="sway", slip_gain=1000.0)
    step(core, WAIT, WAIT)
    step(core, DOWN, UP)  # t = 1: the down move lands where it would have; the up move slips
    assert core.pos[0].tolist() == [[3, 2], [9, 2]]
    assert core.stats[0, ST_SLIPS] == 2
