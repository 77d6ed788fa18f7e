"""The result pages quote ``results/`` exactly: every embedded table equals its generated file,
and every generated file equals what its JSON regenerates."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

from embodied_algos.residual_sac.robustness import summary_table

ROOT = Path(__file__).resolve().parents[1]
RESULT_PAGES = sorted((ROOT / "docs").glob("results_*.md"))
#: every page that embeds generated tables (docs/results_deck.md embeds none until the deck reruns)
PAGES = sorted(p for p in (ROOT / "docs").glob("*.md") if re.search(r"^<!-- BEGIN ", p.read_text(), re.M))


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


def test_the_results_pages_exist():
    assert {"results_insertion.md", "results_deck.md"} <= {p.name for p in RESULT_PAGES}
    assert ROOT / "docs" / "results_insertion.md" in PAGES  # the insertion tables are embedded


LINK = re.compile(r"\]\((?!https?://|#)(?P<target>[^)#\s]+)(?:#[^)]*)?\)")


@pytest.mark.parametrize("page", [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))],
                         ids=lambda p: p.name)
def test_relative_links_resolve(page):
    """No page links to a file that is not there (e.g. a withdrawn result tree)."""
    missing = [m["target"] for m in LINK.finditer(page.read_text()) if not (page.parent / m["target"]).exists()]
    assert not missing, f"{page.name} links to missing files: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_embedded_tables_equal_their_files(page):
    found = embed_results.blocks(page.read_text())
    assert found, f"{page.name} embeds no generated table"
    for rel, body in found:
        path = ROOT / rel
        assert path.is_file(), f"{page.name} embeds {rel}, which does not exist"
        assert body == path.read_text(), f"{page.name}: the block of {rel} is stale (python scripts/embed_results.py)"


# the unlimited models' tables and, beside them, the tables under the force limit
ROBUSTNESS = sorted([*(ROOT / "results" / "insertion_robustness").glob("*/summary.json"),
                     *(ROOT / "results" / "insertion_robustness_limited").glob("*/summary.json")])


@pytest.mark.parametrize("summary", ROBUSTNESS, ids=[f"{p.parent.parent.name}/{p.parent.name}" for p in ROBUSTNESS])
def test_robustness_tables_equal_their_json(summary):
    data = json.loads(summary.read_text())
    assert (summary.parent / "table.md").read_text() == summary_table(data)
    for policy, by_condition in data["policies"].items():  # the summary equals the per-episode JSONs
        for condition, s in by_condition.items():
            full = json.loads((summary.parent / f"{policy}__{condition}.json").read_text())
            assert s["success"] == pytest.approx(100 * full["metrics"]["success"]["mean"])
            assert s["success"] == pytest.approx(100 * sum(e["success"] for e in full["episodes"]) / full["n_episodes"])
            assert s["peak_force"] == pytest.approx(full["metrics"]["peak_force"]["mean"])
            if "reflex" in s:
                assert s["reflex"] == pytest.approx(100 * sum(e["reflex"] for e in full["episodes"]) / full["n_episodes"])
            assert full["n_episodes"] == data["n_episodes"] and full["seed"] == data["seed"]


def test_learning_table_equals_the_benchmark_json():
    table = ROOT / "results" / "insertion_learning" / "table.md"
    assert table.read_text() == results_table.learning_table(ROOT / "benchmarks" / "results", at_minutes=20)


def test_fresh_seed_eval_table_equals_the_eval_json():
    table = ROOT / "results" / "insertion_eval" / "table.md"
    assert table.read_text() == results_table.eval_table(ROOT / "results" / "insertion_eval")
    assert table.read_text().count("\n") >= 3  # a header, a rule and at least one policy


def test_seed_table_equals_the_benchmark_json():
    table = ROOT / "results" / "insertion_learning" / "seeds.md"
    assert table.read_text() == results_table.seed_table(ROOT / "benchmarks" / "results", at_minutes=20)


def test_seed_table_groups_runs_that_differ_only_by_seed(tmp_path):
    def run(algo: str, seed: int, final: float) -> dict:
        point = {"success": final, "return": 100.0 * final, "mean_q": 50.0, "train_minutes": 60.0}
        return {"env_id": "embodied_envs/E-v0", "algo": algo, "seed": seed, "budget_minutes": 60,
                "first_reaching_target": None, "best": point, "final": point, "curve": [point]}

    for algo, seed, final in (("rs", 0, 0.90), ("rs_seed1", 1, 0.94), ("rs_seed2", 2, 0.98), ("sac", 0, 0.5)):
        (tmp_path / f"insertion_learning_{algo}_E-v0.json").write_text(json.dumps(run(algo, seed, final)))
    rows = {line.split(" | ")[1]: line for line in results_table.seed_table(tmp_path).splitlines()[2:]}
    assert set(rows) == {"rs", "sac"}
    # mean 94 %, t(2) 95 % half-width = 4.303 * 4 / sqrt(3) = 9.94, the upper end clipped to 100 %
    assert "| 0, 1, 2 |" in rows["rs"] and "| 94.0 % [84.1, 100.0] |" in rows["rs"]
    assert "| 94.0 [84.1, 103.9] |" in rows["rs"]  # the return is not clipped
    assert "| 50.0 % |" in rows["sac"] and "0/1" in rows["sac"]


SWEEPS = sorted((ROOT / "results").glob("*/sweep.json"))


@pytest.mark.parametrize("manifest", SWEEPS, ids=[p.parent.name for p in SWEEPS])
def test_sweep_tables_equal_their_cells(manifest):
    from embodied_algos.sweep.report import cells_markdown, summarize, tables_markdown

    summary = summarize(manifest.parent)
    assert (manifest.parent / "tables.md").read_text() == tables_markdown(summary)
    assert (manifest.parent / "cells.md").read_text() == cells_markdown(summary)


def test_deck_reference_table_equals_the_rollout_json():
    reference = _load_script("scripts/deck/reference_table.py")
    folder = ROOT / "results" / "deck_reference"
    assert (folder / "table.md").read_text() == reference.reference_table(folder)
    assert (folder / "table.md").read_text().count("\n") >= 3


def test_best_vs_last_table_equals_the_cell_and_eval_json():
    table = ROOT / "results" / "insertion_last" / "table.md"
    expected = results_table.best_vs_last_table(ROOT / "results" / "insertion", ROOT / "results" / "insertion_last")
    assert table.read_text() == expected
    assert expected.count("\n") == 2 + len(list((ROOT / "results" / "insertion_last").glob("*.json")))


def test_whole_numbers_in_tables_never_read_minus_zero():
    assert [results_table._whole(x) for x in (-0.15, -0.5, 0.4, -0.6, 129.5, -14.4)] == ["0", "0", "0", "-1", "130", "-14"]
