"""The shape of the code: module and function sizes, no positional buffer indices, no shims.

* no module of ``src/`` is over :data:`MAX_MODULE_LINES` lines (``gp.py`` excepted: see
  :data:`LONG_MODULES`);
* no function is over :data:`MAX_FUNCTION_LINES` code lines (docstring, blank and comment
  lines not counted); ruff's C901 caps the complexity at 15;
* SPT-CPACE's kernels address their buffers by name (``G.X``, ``P_GAMMA``), never by position
  (``G[0]``, ``par[7]``);
* no deprecated re-export module is left at the package top.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "spt_dgpq"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 60
#: Modules allowed past the limit, with the reason.
LONG_MODULES = {
    # one class whose methods share the basis, its Cholesky factor and the update rule of
    # Csato & Opper; split, each half would need the other's private state
    "learner/dgpq/gp.py": "the sparse online GP: one algorithm, one state",
}


def _modules() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def _code_lines(node: ast.AST, lines: list[str]) -> int:
    """Lines of ``node`` that hold code (not its docstring, blank lines or comments)."""
    assert isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
    skip: set[int] = set()
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        if isinstance(body[0].value.value, str):
            skip.update(range(body[0].lineno, (body[0].end_lineno or body[0].lineno) + 1))
    count = 0
    for n in range(node.lineno, (node.end_lineno or node.lineno) + 1):
        text = lines[n - 1].strip()
        if n in skip or not text or text.startswith("#"):
            continue
        count += 1
    return count


def test_no_module_is_too_long() -> None:
    long = {}
    for path in _modules():
        rel = path.relative_to(SRC).as_posix()
        n = len(path.read_text().splitlines())
        if n > MAX_MODULE_LINES and rel not in LONG_MODULES:
            long[rel] = n
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them): {long}"


def test_no_function_is_too_long() -> None:
    long = {}
    for path in _modules():
        text = path.read_text()
        lines = text.splitlines()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = _code_lines(node, lines)
                if n > MAX_FUNCTION_LINES:
                    long[f"{path.relative_to(SRC).as_posix()}:{node.name}"] = n
    assert not long, f"functions over {MAX_FUNCTION_LINES} code lines: {long}"


def test_the_kernels_never_index_their_buffers_by_position() -> None:
    pattern = re.compile(r"\b(G|H|par|meta)\[\s*\d+\s*\]")
    hits = []
    for path in sorted((SRC / "learner" / "cpace").rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if pattern.search(line.split("#")[0]):
                hits.append(f"{path.relative_to(SRC)}:{n}: {line.strip()}")
    assert not hits, "positional buffer indices (use the named views):\n" + "\n".join(hits)


def test_no_shim_modules_are_left() -> None:
    top = sorted(p.stem for p in SRC.glob("*.py"))
    assert top == [
        "__init__",
        "_checks",
        "_errors",
        "_io",
        "_numba",
        "_pool",
        "_version",
        "bounds",
        "rewards",
        "sets",
        "stl",
        "tasks",
    ]
