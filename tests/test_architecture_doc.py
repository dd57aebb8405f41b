"""``docs/architecture.md`` is generated from the code and must be current."""

from __future__ import annotations

import runpy
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_architecture_page_is_current() -> None:
    tool = runpy.run_path(str(ROOT / "tools" / "architecture.py"))
    assert (ROOT / "docs" / "architecture.md").read_text() == tool["render"](), (
        "docs/architecture.md is stale: run python tools/architecture.py"
    )


def test_every_module_has_a_one_line_summary() -> None:
    tool = runpy.run_path(str(ROOT / "tools" / "architecture.py"))
    missing = [p for p in sorted((ROOT / "src").rglob("*.py")) if not tool["_summary"](p)]
    assert not missing, f"modules without a docstring: {missing}"
