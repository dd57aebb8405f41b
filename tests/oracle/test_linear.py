"""Tests for the linear-system parts of the oracle on a 4-D plant (two coupled masses).

The zonotope bound (with Frank-Wolfe separation for box targets) and the MILP refutation of
IDA* rounds are checked against brute-force enumeration on short horizons from many random
starts: the root bound never exceeds the optimum, the MILP never refutes the optimal length,
and proved answers equal brute force.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from spt_dgpq.envs import LinearSystem
from spt_dgpq.oracle import brute_force_min_reach_time, min_reach_time
from spt_dgpq.oracle.linear import ZonotopeBound
from spt_dgpq.oracle.search import make_bound
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

FloatArray = NDArray[np.float64]


def two_mass(k: float = 1.0, b: float = 0.2, b0: float = 0.1, dt: float = 0.1) -> LinearSystem:
    a = [
        [0.0, 1.0, 0.0, 0.0],
        [-k, -(b + b0), k, b],
        [0.0, 0.0, 0.0, 1.0],
        [k, b, -k, -(b + b0)],
    ]
    return LinearSystem(a, [[0.0], [1.0], [0.0], [0.0]], dt)


def short_task(target: object, horizon: int = 8) -> ReachAvoidTask:
    return ReachAvoidTask(
        initial_set=Box([-0.05, -0.3, -0.05, -0.3], [0.05, 0.3, 0.05, 0.3]),
        target=target,  # type: ignore[arg-type]
        unsafe=Ball([0.03, 0.45, 0.0, 0.0], 0.1),
        horizon=horizon,
        safety_margin=0.01,
    )


TARGETS = {
    "box": Box([0.04, 0.2, -0.05, -0.3], [0.12, 0.6, 0.05, 0.3]),
    "ball": Ball([0.08, 0.45, 0.0, 0.0], 0.12),
    "union": Union(
        [Box([0.04, 0.2, -0.05, -0.3], [0.12, 0.6, 0.05, 0.3]), Ball([-0.08, -0.45, 0.0, 0.0], 0.1)]
    ),
}


@pytest.mark.parametrize("kind", list(TARGETS))
def test_bounds_are_admissible_and_answers_exact_on_the_4d_plant(kind: str) -> None:
    task = short_task(TARGETS[kind])
    problem = (task, two_mass(), np.array([[-1.0], [0.0], [1.0]]))
    bound = make_bound(task, problem[1], problem[2], 8)
    assert isinstance(bound, ZonotopeBound)
    starts = task.sample_initial(np.random.default_rng(len(kind)), 40)
    feasible = 0
    for x0 in starts:
        ref = brute_force_min_reach_time(problem, x0, horizon=8)
        res = min_reach_time(problem, x0, horizon=8)
        assert res.proved and res.steps == ref.steps, (x0.tolist(), res, ref)
        h0 = int(bound.lower_bound(x0[None, :], np.ones(1, dtype=np.int64), 8)[0][0])
        if ref.steps is None:
            continue
        feasible += 1
        assert h0 <= ref.steps
        assert not bound.refutes_root(x0, ref.steps)  # the optimal length is never refuted
        for t, x in enumerate(ref.states[1:-1], start=1):  # along the optimal path
            assert not bound.refutes_root(x, ref.steps - t)
    assert feasible >= 15


def test_milp_refutes_what_brute_force_refutes_without_obstacle() -> None:
    # with the obstacle far away, "refuted" must mean "no sequence ends in the target at n"
    task = ReachAvoidTask(
        initial_set=Box([-0.05, -0.3, -0.05, -0.3], [0.05, 0.3, 0.05, 0.3]),
        target=TARGETS["box"],
        unsafe=Ball([5.0, 5.0, 5.0, 5.0], 0.1),
        horizon=7,
    )
    dyn = two_mass()
    problem = (task, dyn, np.array([[-1.0], [0.0], [1.0]]))
    bound = make_bound(task, dyn, problem[2], 7)
    assert isinstance(bound, ZonotopeBound)
    refuted = 0
    for x0 in task.sample_initial(np.random.default_rng(9), 12):
        for n in range(1, 7):
            if not bound.refutes_root(x0, n):
                continue
            refuted += 1
            # every sequence of length n: none ends in the target
            xs = x0[None, :]
            for _ in range(n):
                xs = np.concatenate([xs @ dyn.Ad.T + u * dyn.Bd[:, 0] for u in (-1, 0, 1)])
            assert not np.any(np.asarray(task.target.contains(xs)))
    assert refuted >= 10


# --------------------------------------------------------------------------- exact box test


def _zonotope_meets_box(
    bound: ZonotopeBound, x: FloatArray, j: int, lo: FloatArray, hi: FloatArray
) -> bool:
    """Reference: ``Z_j(x)`` meets ``[lo, hi]`` (an LP solved by HiGHS)."""
    from scipy.optimize import linprog

    apow, off, gens = bound._tables[0], bound._tables[1], bound._tables[4]
    zc = apow[j] @ x + off[j]
    g = gens[:j].T
    res = linprog(
        np.zeros(j),
        A_ub=np.vstack([g, -g]),
        b_ub=np.concatenate([hi - zc, zc - lo]),
        bounds=[(-1.0, 1.0)] * j,
        method="highs",
    )
    assert res.status in (0, 2)
    return bool(res.status == 0)


def test_exact_box_test_agrees_with_the_linear_program() -> None:
    # refuted => the zonotope misses the box (soundness); LP-infeasible with a margin =>
    # refuted (the test is exact up to its rounding margins, unlike templates alone)
    target = TARGETS["box"]
    assert isinstance(target, Box)
    dyn = two_mass()
    bound = ZonotopeBound(dyn.Ad, dyn.Bd, np.array([[-1.0], [0.0], [1.0]]), [target], 12)
    templates = ZonotopeBound(
        dyn.Ad, dyn.Bd, np.array([[-1.0], [0.0], [1.0]]), [target], 12, lp_iters=0
    )
    apow, off = bound._tables[0], bound._tables[1]
    rng = np.random.default_rng(3)
    gained = 0
    mid, half = 0.5 * (target.low + target.high), 0.5 * (target.high - target.low)
    tight = {True: 0, False: 0}
    for j in (2, 5, 9, 12):
        # states whose j-step zonotope centre lies around the target
        spread = half + np.abs(bound._tables[4][:j]).sum(axis=0)
        centres = mid + rng.uniform(-1.2, 1.2, (150, 4)) * spread
        xs = np.linalg.solve(apow[j], (centres - off[j]).T).T
        h, _ = bound.lower_bound(xs, np.full(len(xs), j), j)
        h_templates, _ = templates.lower_bound(xs, np.full(len(xs), j), j)
        assert np.all(h >= h_templates)
        gained += int(np.sum(h > h_templates))
        for x, hj in zip(xs, h, strict=True):
            refuted = bool(hj > j)
            pad = 1e-6
            if _zonotope_meets_box(bound, x, j, target.low + pad, target.high - pad):
                assert not refuted, (x.tolist(), j)
            elif not _zonotope_meets_box(bound, x, j, target.low - pad, target.high + pad):
                assert refuted, (x.tolist(), j)
                tight[True] += 1
            tight[False] += not refuted
    assert tight[True] >= 50 and tight[False] >= 50  # both outcomes are exercised
    assert gained >= 20  # rows that the templates alone do not refute


def test_compiled_zonotope_bound_equals_plain_python() -> None:
    # the numba kernels and the same code run as plain Python (SPT_DGPQ_NUMBA=0) agree bitwise
    import json
    import os
    import subprocess
    import sys

    from spt_dgpq.oracle import _linear_nb

    script = (
        "import json, sys, numpy as np\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "import test_linear as t\n"
        "print(json.dumps(t._bound_outputs()))\n"
    )
    env = dict(os.environ, SPT_DGPQ_NUMBA="0")
    out = subprocess.run(
        [sys.executable, "-c", script, os.path.dirname(__file__)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    plain = json.loads(out.strip().splitlines()[-1])
    assert plain["compiled"] is False
    here = _bound_outputs()
    assert here["compiled"] is _linear_nb.available
    assert here["rows"] == plain["rows"]


def _bound_outputs() -> dict[str, object]:
    """``(h, score)`` of the zonotope bound on fixed rows for box, ball and union targets."""
    from spt_dgpq.oracle import _linear_nb

    dyn = two_mass()
    rng = np.random.default_rng(12)
    rows: list[list[float]] = []
    for kind in TARGETS:
        bound = ZonotopeBound(
            dyn.Ad, dyn.Bd, np.array([[-1.0], [0.0], [1.0]]), target_members_of(kind), 10
        )
        xs = rng.uniform(-0.3, 0.4, (60, 4))
        start = rng.integers(1, 10, 60)
        h, score = bound.lower_bound(xs, start, 10)
        rows.append([float(v) for v in h] + [float(v).hex() for v in score])  # type: ignore[misc]
    return {"compiled": _linear_nb.available, "rows": rows}


def target_members_of(kind: str) -> list[Ball | Box]:
    from spt_dgpq.oracle._common import target_members

    out = target_members(TARGETS[kind])
    assert out is not None
    return out


@pytest.mark.parametrize("kind", ["box", "union"])
def test_answers_exact_at_horizon_10_with_the_milp_consulted_at_once(kind: str) -> None:
    # longer horizon than above; the round's MILP is asked before any depth-first node
    from spt_dgpq.oracle.api import _make_solver

    task = short_task(TARGETS[kind], horizon=10)
    problem = (task, two_mass(), np.array([[-1.0], [0.0], [1.0]]))
    solver = _make_solver(problem, 10, None, 256, 64, 20_000_000)
    solver.milp_after = 0
    lazy = _make_solver(problem, 10, None, 256, 64, 20_000_000)
    starts = task.sample_initial(np.random.default_rng(21), 25)
    feasible = 0
    for x0 in starts:
        ref = brute_force_min_reach_time(problem, x0, horizon=10)
        for s in (solver, lazy):
            res = s.solve(x0, None)
            assert res.proved and res.steps == ref.steps, (x0.tolist(), res, ref)
        feasible += ref.steps is not None
    assert feasible >= 10
