"""SPT-CPACE's kernels compiled ahead of their first call, in two halves that can run at once.

numba compiles a kernel at its first call, and SPT-CPACE's take about a minute in the first
run after an install: roughly half for the training kernels (:data:`TRAIN`: insertion,
queries, the grid rebuild) and half for the deployed policy's (:data:`DEPLOY`: the shield,
the reach and hold look-aheads, the model's error rates). Both halves are cached by numba on
disk, so compiling them in two processes at once (:func:`precompile` of each group, e.g. the
first two tasks of a study's process pool) halves the wait, and every later run loads them.

Each entry is a kernel's one signature: the types a default run calls it with (contiguous
float64 / int64 / int8 arrays, int64 and float64 scalars). ``tests/learner/cpace`` checks that
a default run compiles no other signature, so a precompiled kernel is the one that runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from spt_dgpq._numba import NUMBA_ENABLED

__all__ = ["DEPLOY", "GROUPS", "TRAIN", "precompile", "signatures"]

#: The kernels the training loop calls (module name under ``kernels``, kernel name).
TRAIN: tuple[tuple[str, str], ...] = (
    ("sweep", "layout"),
    ("sweep", "step_rebuild_grid"),
    ("sweep", "step_query"),
    ("sweep", "argmax_tie"),
    ("sweep", "step_add_raw"),
    ("sweep", "step_add"),
)
#: The kernels the deployed policy calls.
DEPLOY: tuple[tuple[str, str], ...] = (
    ("shield", "gram_sums"),
    ("shield", "error_rates"),
    ("shield", "shield"),
    ("reach", "next_lower"),
    ("reach", "reach_depths"),
    ("reach", "hold_values"),
)
#: The groups by name.
GROUPS: dict[str, tuple[tuple[str, str], ...]] = {"train": TRAIN, "deploy": DEPLOY}


def signatures() -> dict[tuple[str, str], tuple[Any, ...]]:
    """Each kernel's argument types (numba types; needs numba)."""
    from numba import types as nt

    f1, i1, b1 = nt.float64[::1], nt.int64[::1], nt.int8[::1]
    i, f = nt.int64, nt.float64
    buffers = (f1, i1, b1, i1)  # fb, ib, bb, meta (grid.views)
    sets = nt.UniTuple(nt.float64[:, ::1], 2)  # (balls, boxes)  # type: ignore[no-untyped-call]
    return {
        ("sweep", "layout"): (i, i, i, i, i, i, i),
        ("sweep", "step_rebuild_grid"): (*buffers, f1, i),
        ("sweep", "step_query"): (*buffers, f1, f1, f1, f1, f1, f1),
        ("sweep", "argmax_tie"): (f1, f),
        ("sweep", "step_add_raw"): (*buffers, f1, i, f1, i, f, f1, i, i, *[f1] * 6, i1),
        ("sweep", "step_add"): (*buffers, f1, i, f1, i, f, f1, i, i, f1, i1),
        ("shield", "gram_sums"): (*buffers, i, nt.float64[:, :, ::1]),
        ("shield", "error_rates"): (*buffers, f1, i, i, f1, f1),
        ("shield", "shield"): (*buffers, f1, f1, i, *sets.types, f, f1, f1, i1, i, f, i),
        ("reach", "next_lower"): (*buffers, f1, f1, f, sets, f1, f1, f1),
        ("reach", "reach_depths"): (*buffers, f1, f1, i, sets, sets, f, f, f, f1, f1, i, i1, f1),
        ("reach", "hold_values"): (*buffers, f1, f1, i, i, sets, sets, *[f] * 4, f1, f1, f, f, f1),
    }


def _kernel(module: str, name: str) -> Callable[..., Any]:
    from spt_dgpq.learner.cpace.kernels import reach, shield, sweep

    mod = {"sweep": sweep, "shield": shield, "reach": reach}[module]
    fn: Callable[..., Any] = getattr(mod, name)
    return fn


def precompile(group: str) -> int:
    """Compile (or load from numba's cache) the kernels of ``group`` (``"train"``, ``"deploy"``).

    Returns:
        How many kernels were compiled or loaded (0 without numba: nothing to compile).

    Raises:
        KeyError: An unknown group.
    """
    names = GROUPS[group]
    if not NUMBA_ENABLED:
        return 0
    sigs = signatures()
    for key in names:
        _kernel(*key).compile(sigs[key])  # type: ignore[attr-defined]
    return len(names)
