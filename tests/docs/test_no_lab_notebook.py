"""The docs say what is true now: no commit hashes, times of day, tuning-set names or passes.

README.md and every page under docs/ are checked line by line against the project's pattern:
a 7-digit hex word (a commit hash, or a 7-digit number: write 1,000,000 or 1_000_000), a time
of day in UTC, the label ``DEV`` or "previous pass". History belongs in CHANGELOG.md.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
NOTEBOOK = re.compile(r"\b[0-9a-f]{7}\b|[0-9]{2}:[0-9]{2} UTC|\bDEV\b|previous pass")


def notebook_lines(text: str) -> list[tuple[int, str]]:
    """``(line number, line)`` of every line of ``text`` that reads like a lab notebook."""
    return [(n, line) for n, line in enumerate(text.splitlines(), 1) if NOTEBOOK.search(line)]


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_page_reads_as_a_manual(page: Path) -> None:
    found = notebook_lines(page.read_text())
    where = page.relative_to(ROOT).as_posix()
    assert not found, f"{len(found)} lab-notebook line(s):\n" + "\n".join(
        f"{where}:{n}: {line.strip()}" for n, line in found
    )


def test_the_pattern_catches_what_it_should() -> None:
    text = "at 0fa596c\n04:24 UTC\non DEV seeds\nthe previous pass\n1000000 steps\nfine: 1,000,000"
    assert [n for n, _ in notebook_lines(text)] == [1, 2, 3, 4, 5]
