"""The API reference (docs/api/) documents every public name, and the site lists every page.

A name of a package's ``__all__`` is documented when a page has a ``::: package`` directive
that renders all of its members, a ``::: package.name`` directive, or a ``members:`` list
naming it; the top-level ``spt_dgpq.__all__`` is listed on the package page. The studies'
entry points must be documented too. (``mkdocs build --strict`` checks the rest: every
directive resolves, every link and anchor exists, every page is in the navigation.)
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
API = ROOT / "docs" / "api"
#: Packages whose whole ``__all__`` is part of the API reference.
PACKAGES = [
    "spt_dgpq.envs",
    "spt_dgpq.learner",
    "spt_dgpq.oracle",
    "spt_dgpq.sets",
    "spt_dgpq.tasks",
    "spt_dgpq.rewards",
    "spt_dgpq.bounds",
    "spt_dgpq.stl",
    "spt_dgpq.drawing",
    "spt_dgpq.pipeline",
    "spt_dgpq.analysis.evaluation",
    "spt_dgpq.analysis.rollouts",
    "spt_dgpq.analysis.taskplots",
    "spt_dgpq.studies.certify",
]
#: The functions behind the commands.
ENTRY_POINTS = [
    "spt_dgpq.studies.compare.runner.run_compare",
    "spt_dgpq.studies.reproduce.run_reproduction",
    "spt_dgpq.studies.sweep.run_sweep",
    "spt_dgpq.studies.sweep.load_spec",
    "spt_dgpq.studies.certify.certify_run",
    "spt_dgpq.studies.oracle_run.run_oracle",
    "spt_dgpq.studies.casestudy.run_case_study",
    "spt_dgpq.studies.demo.run_demo",
    "spt_dgpq.pipeline.run_experiment",
    "spt_dgpq.pipeline.evaluate.evaluate_run",
]
_DIRECTIVE = re.compile(r"^::: ([\w.]+)\s*$")


def exported(module: str) -> list[str]:
    """The ``__all__`` of ``module``, read from its source (nothing is imported)."""
    base = SRC / module.replace(".", "/")
    path = base / "__init__.py" if base.is_dir() else base.with_suffix(".py")
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return list(ast.literal_eval(node.value))
    raise AssertionError(f"{module} has no __all__")


def directives() -> dict[str, list[str] | None]:
    """Every ``::: identifier`` of docs/api/ and its ``members:`` list (``None``: all)."""
    found: dict[str, list[str] | None] = {}
    for page in sorted(API.glob("*.md")):
        lines = page.read_text().splitlines()
        for i, line in enumerate(lines):
            m = _DIRECTIVE.match(line)
            if not m:
                continue
            members: list[str] | None = None
            for option in lines[i + 1 :]:
                if not option.startswith("    "):
                    break
                key, _, value = option.strip().partition(":")
                if key == "members":
                    value = value.strip()
                    members = [] if value == "false" else re.findall(r"[\w]+", value)
            if found.get(m[1], []) is not None:  # a full rendering wins over a partial one
                found[m[1]] = members
    return found


def documented(name: str, found: dict[str, list[str] | None]) -> bool:
    """Whether the dotted ``name`` is rendered by one of the ``found`` directives."""
    if name in found:
        return True
    parent, _, leaf = name.rpartition(".")
    return parent in found and (found[parent] is None or leaf in (found[parent] or []))


@pytest.mark.parametrize("package", PACKAGES)
def test_every_exported_name_is_documented(package: str) -> None:
    found = directives()
    missing = [n for n in exported(package) if not documented(f"{package}.{n}", found)]
    assert not missing, f"{package}: not in docs/api/: {missing}"


def test_the_top_level_names_are_listed_on_the_package_page() -> None:
    text = (API / "package.md").read_text()
    missing = [n for n in exported("spt_dgpq") if f"`{n}`" not in text]
    assert not missing, f"docs/api/package.md does not list {missing}"


def test_the_entry_points_are_documented() -> None:
    found = directives()
    missing = [n for n in ENTRY_POINTS if not documented(n, found)]
    assert not missing, f"not in docs/api/: {missing}"
