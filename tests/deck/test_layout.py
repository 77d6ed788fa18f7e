"""Built-in layouts and the text map format."""

from __future__ import annotations

import numpy as np
import pytest

from embodied_envs.deck import BUILTIN_LAYOUTS, DeckCore, MapError, load_layout, parse_map


@pytest.mark.parametrize("name", BUILTIN_LAYOUTS)
def test_builtin_layouts_parse_and_round_trip(name):
    lay = load_layout(name)
    assert len(lay.supply_cells) >= 2 and len(lay.target_cells) >= 2
    assert lay.static_obstacle.any()
    assert parse_map(lay.to_text()).kind.tolist() == lay.kind.tolist()


def test_small_fits_eight_and_large_fits_sixty_four():
    for layout, n in (("small", 8), ("large", 64)):
        core = DeckCore(num_envs=3, num_agents=n, layout=layout)
        core.reset(seed=0)
        lay = core.layout
        # no '@' cells in the built-ins: robots start on free floor, never on S, T or obstacles
        allowed = {tuple(c) for c in (lay.spawn_cells if len(lay.spawn_cells) >= n
                                      else lay.free_floor_cells).tolist()}  # fmt: skip
        for b in range(3):
            cells = [tuple(p) for p in core.pos[b].tolist()]
            assert len(set(cells)) == n, f"{layout}: robots share a start cell"
            assert set(cells) <= allowed, f"{layout}: a robot starts off the spawn cells"
        assert (core.load == 0).all() and (core.last_move == 0).all()
        assert not np.array_equal(core.pos[0], core.pos[1])  # each deck draws its own cells


def test_spawn_cells_are_used_when_there_are_enough():
    text = "S.@.T\n.@#..\n.....\n"
    core = DeckCore(num_envs=4, num_agents=2, layout=text)
    core.reset(seed=0)
    for b in range(4):
        assert sorted(map(tuple, core.pos[b].tolist())) == [(0, 2), (1, 1)]
    core = DeckCore(num_envs=4, num_agents=3, layout=text)  # 3 robots, 2 '@': any free floor
    core.reset(seed=0)
    floor = {tuple(c) for c in core.layout.free_floor_cells.tolist()}
    assert len(floor) == 12
    for b in range(4):
        cells = set(map(tuple, core.pos[b].tolist()))
        assert len(cells) == 3 and cells <= floor


def test_map_from_file_and_inline(tmp_path):
    text = "; my deck\nS..T\n.#..\n"
    path = tmp_path / "deck.txt"
    path.write_text(text)
    for lay in (load_layout(str(path)), load_layout(text)):
        assert lay.shape == (2, 4)
        assert lay.supply_cells.tolist() == [[0, 0]] and lay.target_cells.tolist() == [[0, 3]]
        assert lay.static_obstacle.tolist() == [[False] * 4, [False, True, False, False]]
    assert load_layout(str(path)).name == "deck.txt"


def test_unknown_character_names_row_and_column():
    with pytest.raises(MapError, match="'x' at row 2, column 3"):
        parse_map("S..T\n..x.\n")


def test_ragged_rows_name_the_row():
    with pytest.raises(MapError, match="row 2 .* has 3 columns, expected 4"):
        parse_map("S..T\n...\n")


def test_map_needs_supply_and_aircraft():
    with pytest.raises(MapError, match="no supply point"):
        parse_map("...T\n")
    with pytest.raises(MapError, match="no aircraft"):
        parse_map("S...\n")


def test_unknown_layout_name():
    with pytest.raises(MapError, match="neither a built-in layout"):
        load_layout("medium")
