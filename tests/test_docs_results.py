"""The result pages quote ``results/`` exactly: every embedded table equals its generated file,
and every generated file equals what its JSON regenerates."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from embodied_algos.residual_sac.robustness import summary_table

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("results_*.md"))


def _load_script(rel: str):
    """A module from ``scripts/`` (they are not a package)."""
    spec = importlib.util.spec_from_file_location(Path(rel).stem, ROOT / rel)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


embed_results = _load_script("scripts/embed_results.py")
results_table = _load_script("scripts/insertion/results_table.py")


def test_block_parser_and_embedding(tmp_path):
    (tmp_path / "t.md").write_text("| a |\n| 1 |\n")
    page = "x\n<!-- BEGIN t.md -->\nstale\n<!-- END t.md -->\ny\n"
    assert embed_results.blocks(page) == [("t.md", "stale\n")]
    assert embed_results.embed(page, tmp_path) == "x\n<!-- BEGIN t.md -->\n| a |\n| 1 |\n<!-- END t.md -->\ny\n"
    with pytest.raises(FileNotFoundError, match="missing.md"):
        embed_results.embed("<!-- BEGIN missing.md -->\n<!-- END missing.md -->", tmp_path)


def test_the_insertion_results_page_exists():
    assert ROOT / "docs" / "results_insertion.md" in PAGES


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_embedded_tables_equal_their_files(page):
    found = embed_results.blocks(page.read_text())
    assert found, f"{page.name} embeds no generated table"
    for rel, body in found:
        path = ROOT / rel
        assert path.is_file(), f"{page.name} embeds {rel}, which does not exist"
        assert body == path.read_text(), f"{page.name}: the block of {rel} is stale (python scripts/embed_results.py)"


ROBUSTNESS = sorted((ROOT / "results" / "insertion_robustness").glob("*/summary.json"))


@pytest.mark.parametrize("summary", ROBUSTNESS, ids=[p.parent.name for p in ROBUSTNESS])
def test_robustness_tables_equal_their_json(summary):
    data = json.loads(summary.read_text())
    assert (summary.parent / "table.md").read_text() == summary_table(data)
    for policy, by_condition in data["policies"].items():  # the summary equals the per-episode JSONs
        for condition, s in by_condition.items():
            full = json.loads((summary.parent / f"{policy}__{condition}.json").read_text())
            assert s["success"] == pytest.approx(100 * full["metrics"]["success"]["mean"])
            assert s["success"] == pytest.approx(100 * sum(e["success"] for e in full["episodes"]) / full["n_episodes"])
            assert s["peak_force"] == pytest.approx(full["metrics"]["peak_force"]["mean"])
            assert full["n_episodes"] == data["n_episodes"] and full["seed"] == data["seed"]


def test_learning_table_equals_the_benchmark_json():
    table = ROOT / "results" / "insertion_learning" / "table.md"
    assert table.read_text() == results_table.learning_table(ROOT / "benchmarks" / "results", at_minutes=20)


def test_fresh_seed_eval_table_equals_the_eval_json():
    table = ROOT / "results" / "insertion_eval" / "table.md"
    assert table.read_text() == results_table.eval_table(ROOT / "results" / "insertion_eval")
    assert table.read_text().count("\n") >= 3  # a header, a rule and at least one policy
