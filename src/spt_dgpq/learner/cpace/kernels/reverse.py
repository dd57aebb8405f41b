"""The reverse neighbour search of SPT-CPACE's sweep (compiled).

When sample ``i`` is stored, the bootstrapping successors ``y_j`` whose nearest sample of
action ``a_i`` is now ``i`` must be re-pointed at it (:func:`_reverse`): the band list of
every level (:mod:`~spt_dgpq.learner.cpace.kernels.grid`) is scanned in that level's block
around ``x_i`` (:mod:`~spt_dgpq.learner.cpace.kernels.cells`), since a successor switches only
if ``x_i`` is closer than its current neighbour, which its band bounds. The switches are
applied in the order of a single-level scan (:func:`_switch`), which fixes the order of the
reverse edges and of the sweep's queue (:mod:`~spt_dgpq.learner.cpace.kernels.sweep`).
Compiled with numba like the sweep (same fallback rule); :data:`PYTHON` holds the
uncompiled functions.
"""

from __future__ import annotations

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import compile_kernels
from spt_dgpq.learner.cpace.kernels.cells import (
    SCAN_MAX_D,
    _block_cell,
    _block_next,
    _block_prep,
    _block_start,
    _margin,
    _order,
)
from spt_dgpq.learner.cpace.kernels.grid import (
    BAND,
    LEVEL_TAG,
    MOVES_PER_STEP,
    P_R,
    Grid,
    Store,
    _band_add,
    _slot,
    band_of,
    level_sides,
)
from spt_dgpq.learner.cpace.kernels.values import _link, _model_cap, _push, _unlink

__all__ = ["PYTHON"]


def _reverse(G: Store, H: Grid, par: FloatArray, i: int, A: int) -> None:
    """Successors within ``R`` of ``x_i`` whose nearest action-``a_i`` sample is now ``i``.

    The band list of every level is scanned in that level's block around ``x_i`` (a
    successor switches only if ``x_i`` is closer than its current neighbour, which its band
    bounds); edges met in a coarser list than their band are moved (up to
    ``MOVES_PER_STEP``; a moved edge is examined in its new list, scanned later). The
    switches are applied in the order of a single-level scan (coarse cells in ``offs``
    order, higher index first), which fixes the order of the reverse edges and the queue.
    """
    X, act = G.X, G.act
    hkeys, hused, key = H.hkeys, H.hused, H.key
    x = X[i]
    a = act[i]
    R = par[P_R]
    d = X.shape[1]
    nh = 0
    H.moves[0] = 0
    nlev = H.nextX.shape[0]
    tol = _margin(x, d, R)
    sides = level_sides(R, nlev)
    c0 = np.empty(d, np.int64)
    glo = np.empty(d)
    ghi = np.empty(d)
    o = np.empty(d + 1, np.int64)
    part = np.empty(d)
    for lev in range(nlev):
        r = sides[lev]
        invl = 1.0 / r
        _block_prep(x, d, r, invl, c0, glo, ghi)
        # a successor listed at this level is within r of its neighbour: a cell farther
        # than r from x holds none that switches (_band_add reuses key: each cell's key
        # is written whole)
        if d <= SCAN_MAX_D:
            for m in range(H.offs.shape[0]):
                if _block_cell(H.offs, m, d, c0, glo, ghi, key) > r + tol:
                    continue
                key[d] = BAND + lev * LEVEL_TAG + a
                s, found = _slot(hkeys, hused, key, d + 1)
                if found:
                    nh = _reverse_list(G, H, s, i, lev, sides, nh, A, R)
        else:
            _block_start(o, part)
            while _block_next(d, c0, glo, ghi, r + tol, o, part, key):
                key[d] = BAND + lev * LEVEL_TAG + a
                s, found = _slot(hkeys, hused, key, d + 1)
                if found:
                    nh = _reverse_list(G, H, s, i, lev, sides, nh, A, R)
    if nh > 0:
        _switch(G, par, i, H.hits, nh, A)


def _reverse_list(
    G: Store,
    H: Grid,
    s: np.int64,
    i: int,
    lev: int,
    sides: FloatArray,
    nh: int,
    A: int,
    R: float,
) -> int:
    """:func:`_reverse` at the band list in hash slot ``s`` (level ``lev``); the new hit count.

    Successors that switch to sample ``i`` go to ``H.hits`` (from ``nh`` on); edges at
    distance 0 leave the list, those of a finer band move to it (``MOVES_PER_STEP``).
    """
    X, Y, a, dd = G.X, G.Y, G.act[i], G.dd
    hfirst, nextB, hits, moves = H.hfirst, H.nextB, H.hits, H.moves
    x = X[i]
    d = X.shape[1]
    prev = -1
    e = hfirst[s]
    while e >= 0:
        j = e // A
        nxt = nextB[e]
        dj = dd[j, a]
        if dj == 0.0:  # can never switch again: leave the lists (no key added)
            if prev < 0:
                hfirst[s] = nxt
            else:
                nextB[prev] = nxt
            e = nxt
            continue
        bj = band_of(dj, sides)
        if bj > lev and moves[0] < MOVES_PER_STEP:
            moves[0] += 1
            if prev < 0:
                hfirst[s] = nxt
            else:
                nextB[prev] = nxt
            _band_add(H, e, Y[j], a, bj, d, R)  # adds keys; moves none (slot s stays)
        else:
            prev = e
            if j != i:
                dist = 0.0
                for k in range(d):
                    dist += abs(Y[j, k] - x[k])
                if dist <= R and dist < dj:
                    hits[nh] = j
                    nh += 1
        e = nxt
    return nh


def _switch(G: Store, par: FloatArray, i: int, hits: IntArray, nh: int, A: int) -> None:
    """Point the successors ``hits[:nh]`` at sample ``i``, in single-level scan order."""
    X, Y, act, nn, dd = G.X, G.Y, G.act, G.nn, G.dd
    x = X[i]
    a = act[i]
    d = X.shape[1]
    inv = 1.0 / par[P_R]
    C = X.shape[0]
    keys = np.empty(nh, np.int64)
    for t in range(nh):
        j = hits[t]
        keys[t] = _order(x, Y[j], d, inv) * C + (C - 1 - j)
    order = np.argsort(keys)
    for t in range(nh):
        j = hits[order[t]]
        dist = 0.0
        for k in range(d):
            dist += abs(Y[j, k] - x[k])
        e = j * A + a
        _unlink(nn, G.head, G.enext, G.eprev, e, A)
        nn[j, a] = i
        dd[j, a] = dist
        _link(G.head, G.enext, G.eprev, e, i)
        _model_cap(G, par, j, a)
        _push(G.queue, G.inq, G.qstate, j)


#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner.cpace.kernels.values.INLINE`).
INLINE = ("_reverse", "_reverse_list", "_switch")

#: The uncompiled functions, by name (the tests run them against the compiled ones).
PYTHON = compile_kernels(globals(), inline=INLINE)
