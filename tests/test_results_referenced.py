"""Every file under ``results/`` is named by a doc page or by a script under ``scripts/`` or
``benchmarks/``, so that ``results/`` holds only what a table, figure or number of the docs comes
from.

"Named" means that one of those texts (``README.md``, ``docs/*.md``, ``scripts/**/*.py``,
``benchmarks/**/*.py``) holds a reference that matches the file's repository path. A reference is
a path that starts with ``results/`` (not as part of a longer path such as
``benchmarks/results/``) and is one of:

* the file's path (``results/insertion_learning/table.md``);
* a folder that contains the file (``results/deck_reference``: every file below it);
* a pattern in which ``*`` or a ``<placeholder>`` / ``{placeholder}`` stands for part of one path
  component (``results/insertion_last/<cell_id>.json``), provided the folder right under
  ``results/`` is written out: ``results/<sweep>/report.md`` in a description of the sweep
  layout names no sweep in particular.
"""

from __future__ import annotations

import fnmatch
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: a ``results/...`` path: path characters, ``*`` and placeholders (``<cell id>``, ``{name}``)
REFERENCE = re.compile(r"(?<![\w./-])results/(?:[\w.*/-]|<[^<>\n]*>|\{[^{}\n]*\})*")
PLACEHOLDER = re.compile(r"<[^<>\n]*>|\{[^{}\n]*\}")


def referring_texts(root: Path = ROOT) -> list[Path]:
    """The pages and scripts whose references count."""
    texts = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    for folder in ("scripts", "benchmarks"):
        texts += sorted((root / folder).rglob("*.py"))
    return [p for p in texts if p.is_file()]


def references(text: str) -> set[str]:
    """The ``results/`` references in ``text`` as glob patterns (placeholders become ``*``); a
    trailing ``/`` or ``.`` (the end of a sentence) is dropped."""
    out = set()
    for match in REFERENCE.finditer(text):
        pattern = PLACEHOLDER.sub("*", match.group(0)).rstrip("/.")
        parts = pattern.split("/")
        if len(parts) >= 2 and parts[1] and "*" not in parts[1]:
            out.add(pattern)
    return out


def is_referenced(path: str, patterns: set[str]) -> bool:
    """Whether the repository path ``path`` (``results/...``) is named by one of ``patterns``: as
    itself, as a file below a named folder, or matched component by component by a pattern."""
    parts = path.split("/")
    for pattern in patterns:
        pat = pattern.split("/")
        if len(pat) <= len(parts) and all(fnmatch.fnmatchcase(p, q) for p, q in zip(parts, pat)):
            return True  # the file itself, or a folder (pattern) that holds it
    return False


def unreferenced(root: Path = ROOT) -> list[str]:
    """Every file under ``root/results`` that no page or script names."""
    patterns: set[str] = set()
    for text in referring_texts(root):
        patterns |= references(text.read_text(errors="replace"))
    files = sorted(
        p.relative_to(root).as_posix() for p in (root / "results").rglob("*") if p.is_file()
    )
    return [f for f in files if not is_referenced(f, patterns)]


def test_references_are_paths_folders_and_patterns():
    text = (
        "`results/a/table.md`, see results/b/; benchmarks/results/c.json and results/<sweep>/report.md "
        "do not count; results/d/<cell id>.json and results/e/{name}_x.json do."
    )
    assert references(text) == {
        "results/a/table.md",
        "results/b",
        "results/d/*.json",
        "results/e/*_x.json",
    }
    patterns = references(text)
    assert is_referenced("results/a/table.md", patterns)
    assert is_referenced("results/b/sub/deep.json", patterns)  # below a named folder
    assert is_referenced("results/d/0123abcd.json", patterns)
    assert not is_referenced("results/a/other.md", patterns)
    # a placeholder is one component; only benchmarks/results/c.json was named; the generic sweep
    # layout names no sweep
    assert not is_referenced("results/d/sub/0123abcd.json", patterns)
    assert not is_referenced("results/c.json", patterns)
    assert not is_referenced("results/x/report.md", patterns)


def test_a_stray_file_is_reported(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "page.md").write_text("The table is `results/kept/table.md`.\n")
    for rel in ("results/kept/table.md", "results/kept/stray.json"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("{}")
    assert unreferenced(tmp_path) == ["results/kept/stray.json"]


def test_every_file_under_results_is_referenced():
    missing = unreferenced()
    if missing:
        pytest.fail(
            f"{len(missing)} file(s) under results/ are named by no doc page (README.md, docs/*.md) "
            f"and no script under scripts/ or benchmarks/; name each where its table, figure or "
            f"number is, or delete it:\n  " + "\n  ".join(missing)
        )
