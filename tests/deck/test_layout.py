"""Built-in layouts and the text map format."""

from __future__ import annotations

import pytest

from embodied_envs.deck import BUILTIN_LAYOUTS, DeckCore, MapError, load_layout, parse_map


@pytest.mark.parametrize("name", BUILTIN_LAYOUTS)
def test_builtin_layouts_parse_and_round_trip(name):
    lay = load_layout(name)
    assert len(lay.supply_cells) >= 2 and len(lay.target_cells) >= 2
    assert lay.static_obstacle.any()
    assert parse_map(lay.to_text()).kind.tolist() == lay.kind.tolist()


def test_small_fits_eight_and_large_fits_sixty_four():
    DeckCore(num_agents=8, layout="small").reset(seed=0)
    DeckCore(num_agents=64, layout="large").reset(seed=0)


def test_map_from_file_and_inline(tmp_path):
    text = "; my deck\nS..T\n.#..\n"
    path = tmp_path / "deck.txt"
    path.write_text(text)
    assert load_layout(str(path)).shape == (2, 4)
    assert load_layout(text).shape == (2, 4)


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
