"""One hand-built scenario per event of the reward table, plus the conflict rules."""

from __future__ import annotations

import numpy as np
import pytest

from embodied_envs.deck.core import (
    DOWN,
    LEFT,
    LOAD,
    RIGHT,
    SIGNAL,
    ST_DRAWN,
    ST_SUCCESS,
    ST_TIMEOUT,
    UNLOAD,
    UP,
    WAIT,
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
)

from .helpers import scenario, step


def test_step_cost_for_every_agent():
    core = scenario()
    step(core, WAIT, RIGHT)
    assert core.events[0, :, EV_STEP].tolist() == [1, 1]
    assert core.rewards[0].tolist() == pytest.approx([-0.1, -0.1 - 0.2])  # the right move hits the edge


def test_move_into_obstacle_and_off_deck_is_obstacle_collision():
    core = scenario(positions=[(2, 1), (0, 2)])
    step(core, UP, UP)  # (1,1) is '#', row -1 is off the deck
    assert core.pos[0].tolist() == [[2, 1], [0, 2]]
    assert core.events[0, :, EV_COLL_OBST].tolist() == [1, 1]
    assert core.events[0, :, EV_COLL_AGENT].tolist() == [0, 0]
    assert core.rewards[0].tolist() == pytest.approx([-0.3, -0.3])


def test_vertex_conflict_blocks_both_movers():
    core = scenario(positions=[(2, 1), (2, 3)])
    step(core, RIGHT, LEFT)  # both enter (2, 2)
    assert core.pos[0].tolist() == [[2, 1], [2, 3]]
    assert core.events[0, :, EV_COLL_AGENT].tolist() == [1, 1]


def test_swap_conflict_blocks_both():
    core = scenario(positions=[(2, 1), (2, 2)])
    step(core, RIGHT, LEFT)
    assert core.pos[0].tolist() == [[2, 1], [2, 2]]
    assert core.events[0, :, EV_COLL_AGENT].tolist() == [1, 1]


def test_moving_into_a_waiting_agent_is_a_collision_for_the_mover_only():
    core = scenario(positions=[(2, 1), (2, 2)])
    step(core, RIGHT, WAIT)
    assert core.pos[0].tolist() == [[2, 1], [2, 2]]
    assert core.events[0, :, EV_COLL_AGENT].tolist() == [1, 0]


def test_following_into_a_vacated_cell_is_allowed():
    core = scenario(positions=[(2, 1), (2, 2)])
    step(core, RIGHT, RIGHT)
    assert core.pos[0].tolist() == [[2, 2], [2, 3]]
    assert core.events[0, :, EV_COLL_AGENT].sum() == 0


def test_chain_blocking_propagates():
    # 0 follows 1, but 1 is blocked by the edge: 0 bumps into 1
    core = scenario(positions=[(2, 3), (2, 4)])
    step(core, RIGHT, RIGHT)
    assert core.pos[0].tolist() == [[2, 3], [2, 4]]
    assert core.events[0, 1, EV_COLL_OBST] == 1
    assert core.events[0, 0, EV_COLL_AGENT] == 1


def test_load_and_efficient_load_then_overload():
    core = scenario(positions=[(0, 0), (2, 4)], capacity=4, load_quantum=2)
    step(core, LOAD, WAIT)
    assert core.load[0, 0] == 2 and core.events[0, 0, EV_EFFICIENT] == 0
    step(core, LOAD, WAIT)  # 2 -> 4 crosses 80 % of C
    assert core.load[0, 0] == 4 and core.events[0, 0, EV_EFFICIENT] == 1
    assert core.rewards[0, 0] == pytest.approx(-0.1 + 0.5)
    step(core, LOAD, WAIT)  # beyond C
    assert core.load[0, 0] == 4 and core.events[0, 0, EV_OVERLOAD] == 1
    assert core.rewards[0, 0] == pytest.approx(-0.1 - 0.4)
    assert core.stats[0, ST_DRAWN] == 4


def test_partial_overload_clips_to_capacity():
    core = scenario(positions=[(0, 0), (2, 4)], capacity=5, load_quantum=2, loads=[4, 0])
    step(core, LOAD, WAIT)
    assert core.load[0, 0] == 5
    assert core.events[0, 0, EV_OVERLOAD] == 1


@pytest.mark.parametrize(
    "positions, loads, req, action",
    [
        ([(2, 0), (2, 4)], [0, 0], None, LOAD),  # load off a supply point
        ([(0, 4), (2, 0)], [0, 0], (2, 0, 50), UNLOAD),  # unload with nothing
        ([(2, 0), (2, 4)], [2, 0], (2, 0, 50), UNLOAD),  # unload off an aircraft
        ([(0, 4), (2, 0)], [2, 0], None, UNLOAD),  # unload where nothing is requested
        ([(0, 4), (2, 0)], [2, 0], (2, 5, 50), UNLOAD),  # ... or not yet open
    ],
)
def test_execution_errors(positions, loads, req, action):
    core = scenario(positions=positions, loads=loads, request=req)
    step(core, action, WAIT)
    assert core.events[0, 0, EV_ERROR] == 1
    assert core.rewards[0, 0] == pytest.approx(-0.1 - 1.0)
    assert core.load[0].tolist() == loads


def test_delivery_in_window_is_a_success():
    core = scenario(positions=[(0, 4), (2, 0)], loads=[4, 0], request=(3, 0, 10))
    step(core, UNLOAD, WAIT)
    assert core.events[0, 0, EV_DELIVER] == 1
    assert core.load[0, 0] == 1  # only what was requested is handed over
    assert core.stats[0, ST_SUCCESS] == 1
    assert core.req_active[0, 0] == 0
    assert core.rewards[0, 0] == pytest.approx(-0.1 + 3.0)


def test_partial_delivery_then_completion_by_another_agent():
    core = scenario(positions=[(0, 4), (0, 3)], loads=[1, 2], request=(3, 0, 10))
    step(core, UNLOAD, WAIT)
    assert core.req_rem[0, 0] == 2 and core.events[0, 0, EV_DELIVER] == 0
    step(core, DOWN, WAIT)
    step(core, WAIT, RIGHT)
    step(core, WAIT, UNLOAD)
    assert core.events[0, 1, EV_DELIVER] == 1 and core.stats[0, ST_SUCCESS] == 1


def test_timeout_is_shared_by_the_team():
    core = scenario(positions=[(2, 0), (2, 4)], request=(2, 0, 1))
    step(core, WAIT, WAIT)  # t = 0: still open
    assert core.events[0, :, EV_TIMEOUT].tolist() == [0, 0]
    step(core, WAIT, WAIT)  # t = 1 = t_due: closes undelivered
    assert core.events[0, :, EV_TIMEOUT].tolist() == [1, 1]
    assert core.rewards[0].tolist() == pytest.approx([-0.6, -0.6])
    assert core.stats[0, ST_TIMEOUT] == 1 and core.req_active[0, 0] == 0


def test_delivery_on_the_due_step_still_counts():
    core = scenario(positions=[(0, 4), (2, 0)], loads=[2, 0], request=(2, 0, 0))
    step(core, UNLOAD, WAIT)
    assert core.stats[0, ST_SUCCESS] == 1 and core.stats[0, ST_TIMEOUT] == 0


def test_signal_is_seen_by_neighbours():
    core = scenario(positions=[(2, 1), (2, 3)])
    step(core, SIGNAL, WAIT)
    r = core.cfg.view_radius
    view1 = core.view[0, 1, -1]
    assert view1[8, r, r - 2] == 1.0  # agent 0 sits two columns left of agent 1
    assert core.view[0, 0, -1, 8].sum() == 0  # nobody else signalled


def test_action_mask_matches_rules():
    core = scenario(positions=[(0, 0), (0, 4)], loads=[0, 2], request=(2, 0, 10))
    m = core.action_mask[0]
    # agent 0 on supply at the top-left corner: up/left blocked, load valid, unload not
    assert m[0].tolist() == [True, False, True, False, True, True, False, True]
    # agent 1 on the aircraft with load and an open request: unload valid
    assert m[1, UNLOAD] and not m[1, LOAD]


def test_congestion_term_counts_others_near_my_cell():
    # agent 1 drives right towards agent 0's cell; with constant-velocity prediction it will be there
    core = scenario(positions=[(2, 3), (2, 1)], congestion=True, congestion_beta_l=2,
                    congestion_beta_h=2, congestion_delta=-1.0)  # fmt: skip
    step(core, WAIT, RIGHT)  # agent 1 now at (2, 2), predicted at (2, 3) then (2, 4)
    # agent 0 waits at (2, 3): one predicted visit by agent 1 in the window, n = beta_l + beta_h = 4
    assert core.congestion[0, 0] == pytest.approx(-1.0 * (1.0 / 4))
    total = core.events[0].astype(float) @ core.weights + core.congestion[0]
    assert core.rewards[0] == pytest.approx(total)


def test_congestion_off_gives_zero_term():
    core = scenario(positions=[(2, 3), (2, 1)], congestion=False)
    step(core, WAIT, RIGHT)
    assert np.all(core.congestion[0] == 0.0)


def test_shaping_is_potential_based_and_off_by_default():
    core = scenario(positions=[(2, 2), (2, 4)])
    step(core, LEFT, WAIT)
    assert np.all(core.shaping[0] == 0.0)
    core = scenario(positions=[(2, 2), (2, 4)], shaping=2.0)
    norm = sum(core.layout.shape)
    step(core, LEFT, WAIT)  # empty robot one cell closer to the supply point at (0, 0)
    assert core.shaping[0, 0] == pytest.approx(2.0 / norm)
    assert core.shaping[0, 1] == 0.0
    step(core, RIGHT, WAIT)  # and back: the two steps cancel (telescoping potential)
    assert core.shaping[0, 0] == pytest.approx(-2.0 / norm)
    total = core.events[0].astype(float) @ core.weights + core.shaping[0]
    assert core.rewards[0] == pytest.approx(total)
