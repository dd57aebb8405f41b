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

from spt_dgpq.analysis.oracle import brute_force_min_reach_time, min_reach_time
from spt_dgpq.analysis.oracle.linear import ZonotopeBound
from spt_dgpq.analysis.oracle.search import make_bound
from spt_dgpq.envs import LinearSystem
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
