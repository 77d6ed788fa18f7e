"""Copy generated result tables into the docs, between their markers.

A results page (``docs/results_*.md``) embeds a generated file with::

    <!-- BEGIN results/insertion_robustness/RJ45InsertionState-v0/table.md -->
    ...replaced by the file's content...
    <!-- END results/insertion_robustness/RJ45InsertionState-v0/table.md -->

    python scripts/embed_results.py [docs/results_insertion.md ...]   # default: every docs/*.md

``tests/test_docs_results.py`` checks that every block equals its file and that every file equals
what its JSON regenerates, so a number in the docs is always the number in ``results/``.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- BEGIN (?P<path>\S+) -->\n)(?P<body>.*?)(<!-- END (?P=path) -->)", re.S)


def blocks(text: str) -> list[tuple[str, str]]:
    """``[(path, body)]`` of every marked block in a page."""
    return [(m["path"], m["body"]) for m in BLOCK.finditer(text)]


def embed(text: str, root: Path = ROOT) -> str:
    """The page with every block's body replaced by its file's content."""
    def fill(m: re.Match) -> str:
        path = root / m["path"]
        if not path.is_file():
            raise FileNotFoundError(f"{m['path']} (embedded in the docs) does not exist")
        body = path.read_text()
        return m.group(1) + body + ("" if body.endswith("\n") else "\n") + m.group(4)

    return BLOCK.sub(fill, text)


def main(argv: list[str]) -> int:
    pages = [Path(p) for p in argv] or sorted((ROOT / "docs").glob("*.md"))
    for page in pages:
        text = page.read_text()
        new = embed(text)
        if new != text:
            page.write_text(new)
            print(f"updated {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
