"""The hash grid's searches (``kernels/cells.py``) in 5 and more dimensions.

Above :data:`~spt_dgpq.learner.cpace.kernels.cells.SCAN_MAX_D` dimensions the searches walk a
block's cells depth first with branches cut (``_block_next``) instead of scanning all ``3^d``
of them: the same cells in the same order, so the same answers. Pinned against the plain
scan, against brute force (the single-level rule of ``test_agent.py``) and against the
compiled-free Python functions.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.kernels import cells as G
from spt_dgpq.learner.cpace.kernels import sweep as K
from spt_dgpq.learner.cpace.kernels.grid import P_R
from spt_dgpq.learner.cpace.state import compact_state
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask
from tests.learner.cpace.test_agent import single_level_nearest


def chain_env(d: int) -> ReachAvoidEnv:
    """A ``d``-D damped linear plant (``d / 2`` coupled integrators), force on the first."""
    n = d // 2
    A = np.zeros((d, d))
    for i in range(n):
        A[2 * i, 2 * i + 1] = 1.0
        A[2 * i + 1, 2 * i + 1] = -0.3
        if i > 0:
            A[2 * i + 1, 2 * i - 2] = 0.8
            A[2 * i + 1, 2 * i] = -0.8
    B = np.zeros((d, 1))
    B[1, 0] = 1.0
    task = ReachAvoidTask(
        initial_set=Box([-0.2] * d, [0.2] * d),
        target=Box([0.7] * d, [1.3] * d),
        unsafe=Ball([0.5] + [0.9] * (d - 1), 0.2),
        horizon=40,
    )
    return ReachAvoidEnv(LinearSystem(A, B, 0.2), task, [[-1.0], [0.0], [1.0]])


@pytest.mark.parametrize("d", [1, 2, 3, 5, 6, 8])
def test_block_enumeration_meets_the_scan_cells_in_scan_order(d: int) -> None:
    """``_block_next`` yields exactly the ``offs`` cells of bound <= lim, in ``offs`` order."""
    rng = np.random.default_rng(d)
    offs = np.array(list(itertools.product((-1, 0, 1), repeat=d)), np.int64)
    key = np.zeros(d + 1, np.int64)
    o, part = np.empty(d + 1, np.int64), np.empty(d)
    c0, glo, ghi = np.empty(d, np.int64), np.empty(d), np.empty(d)
    for _ in range(30):
        r = float(rng.choice([1e-3, 0.37, 5.0]))
        p = rng.uniform(-50.0, 50.0, d) * r
        G._block_prep(p, d, r, 1.0 / r, c0, glo, ghi)
        lims = [float(rng.uniform(0.0, 1.2 * r)) for _ in range(3)] + [0.0, r]
        for lim in lims:
            want = []
            for m in range(offs.shape[0]):
                if G._block_cell(offs, m, d, c0, glo, ghi, key) <= lim:
                    want.append(key[:d].copy())
            got = []
            G._block_start(o, part)
            while G._block_next(d, c0, glo, ghi, lim, o, part, key):
                got.append(key[:d].copy())
            assert len(got) == len(want)
            for a, b in zip(got, want, strict=True):
                np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("d", [6, 8])
def test_nearest_and_stored_neighbours_in_high_dimensions(d: int) -> None:
    """Every search of a 6-D / 8-D run equals brute force: queries and the neighbour graph."""
    agent = SPTCPace(chain_env(d), seed=2).learn(1500)
    Gs, H = K.views_py(*agent._fb)
    X, act, R, n = Gs.X, Gs.act, float(agent.par[P_R]), agent.n
    rng = np.random.default_rng(0)
    queries = [X[j] + rng.normal(0.0, 0.05, d) for j in rng.integers(0, n, 60)]
    queries += [X[j].copy() for j in rng.integers(0, n, 20)]  # distance 0 to a sample
    for p in queries:
        for b in range(agent.n_actions):
            for skip in (-1, int(rng.integers(n))):
                got = K.nearest(X, H, p, b, R, skip)
                assert (int(got[0]), float(got[1])) == single_level_nearest(
                    X, act, n, p, b, R, skip
                )
    s = compact_state(agent.buffers, n)
    boot = np.flatnonzero(s["done"] == 0)
    dist = np.zeros((boot.shape[0], n))
    for k in range(d):  # summed in coordinate order, as the kernels do
        dist += np.abs(s["Y"][boot, None, k] - s["X"][None, :, k])
    for b in range(agent.n_actions):
        db = np.where((s["act"] == b)[None, :] & (dist <= R), dist, np.inf)
        best = np.where(np.isinf(db.min(1)), K.BIG, db.min(1))
        np.testing.assert_array_equal(s["dd"][boot, b], best)


def test_high_dimensional_python_search_equals_compiled() -> None:
    """The uncompiled ``nearest`` (a numba-free install) answers as the compiled one in 6-D."""
    agent = SPTCPace(chain_env(6), seed=3).learn(800)
    Gs, H = K.views_py(*agent._fb)
    R = float(agent.par[P_R])
    rng = np.random.default_rng(1)
    py = G.PYTHON["nearest"]
    for j in rng.integers(0, agent.n, 40):
        p = Gs.X[j] + rng.normal(0.0, 0.05, 6)
        for b in range(agent.n_actions):
            assert py(Gs.X, H, p, b, R, -1) == K.nearest(Gs.X, H, p, b, R, -1)
