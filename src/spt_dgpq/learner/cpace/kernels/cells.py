"""The hash grid's searches (compiled): a block's cells and the nearest sample.

Any point within L1 distance ``r`` of ``p`` lies in the ``3^d`` cells of side ``r`` around
``p``'s cell (a *block*), so every search is exact. A nearest-neighbour search
(:func:`nearest`) starts at the finest level whose cell of ``p`` holds an item of the tag,
scans that level's block and stops at the first level whose best point lies within that
level's side (no point outside its block can be closer); of equal distances it keeps the one
a scan of level 0 alone meets first (its coarse cell's ``offs`` index, then the higher
index), so the result is that of a single-level grid of side ``R``, whatever the levels,
the start level and the order of the cells. A reverse search
(:func:`~spt_dgpq.learner.cpace.kernels.reverse._reverse`) scans each band list in its own
level's block around the new sample: a successor can switch to it only if it lies closer
than its current neighbour. Both skip a cell whose distance bound (:func:`_block_cell`)
exceeds what they look for; up to :data:`SCAN_MAX_D` dimensions they scan the block's
``offs`` in a plain loop, above it they walk the cells depth first (:func:`_block_next`),
cutting a branch whose partial bound is already too large.

The table, the tags and the levels are :mod:`~spt_dgpq.learner.cpace.kernels.grid`'s.
Compiled with numba like :mod:`~spt_dgpq.learner.cpace.kernels.sweep` (same fallback rule);
:data:`PYTHON` holds the uncompiled functions.
"""

from __future__ import annotations

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import compile_kernels
from spt_dgpq.learner.cpace.kernels.grid import (
    _SAFE,
    BIG,
    LEVEL_TAG,
    Grid,
    Int8Array,
    _cell,
    _side,
    _slot,
)

__all__ = ["PYTHON", "SCAN_MAX_D", "nearest"]

#: Up to this many dimensions a nearest-neighbour search scans a block's cells in a plain
#: loop over ``offs``; above, depth first with branches cut (:func:`_block_next`).
SCAN_MAX_D = 4


def _block_prep(
    p: FloatArray, d: int, r: float, invl: float, c0: IntArray, glo: FloatArray, ghi: FloatArray
) -> None:
    """``p``'s cell ``c0`` at side ``r`` and its gaps to the cell's lower and upper faces."""
    for k in range(d):
        c = _cell(p, k, invl)
        c0[k] = c
        glo[k] = p[k] - c * r
        ghi[k] = (c + 1) * r - p[k]


def _block_cell(
    offs: IntArray, m: int, d: int, c0: IntArray, glo: FloatArray, ghi: FloatArray, key: IntArray
) -> float:
    """Put cell ``m`` of the ``3^d`` block around ``p`` into ``key``; a bound of its distance.

    ``c0``, ``glo``, ``ghi`` are :func:`_block_prep`'s. The bound is a lower bound of the L1
    distance from ``p`` to the cell (0 for ``p``'s own cell): the sum of ``p``'s gaps to the
    faces the cell lies across (:func:`_margin` covers their rounding). A search skips a
    cell whose bound exceeds what it looks for (cell pruning).
    """
    gap = 0.0
    for k in range(d):
        o = offs[m, k]
        key[k] = c0[k] + o
        if o < 0:
            gap += glo[k]
        elif o > 0:
            gap += ghi[k]
    return gap


def _block_start(o: IntArray, part: FloatArray) -> None:
    """Start the enumeration of :func:`_block_next` (``o`` ``(d + 1,)``, ``part`` ``(d,)``)."""
    o[o.shape[0] - 1] = 0  # the coordinate the enumeration is at
    o[0] = -2
    part[0] = 0.0


def _block_next(
    d: int,
    c0: IntArray,
    glo: FloatArray,
    ghi: FloatArray,
    lim: float,
    o: IntArray,
    part: FloatArray,
    key: IntArray,
) -> bool:
    """Put the next cell of the ``3^d`` block whose bound is ``<= lim`` into ``key``.

    The bound is :func:`_block_cell`'s. The cells come in ``offs`` order (the offsets
    ``{-1, 0, 1}^d``, the last fastest), as a scan of ``offs`` that skips those meets
    them, but depth first over the coordinates, a branch cut where its partial bound
    already exceeds ``lim``: a search comes close to a small part of the ``3^d`` cells
    (about 200 of 6,561 in 8-D, 80 of 729 in 6-D) and the others cost nothing. ``c0``,
    ``glo``, ``ghi``: :func:`_block_prep`'s; ``o`` (the offsets, then the current
    coordinate) and ``part`` (the bound before each coordinate) are the enumeration's
    state (:func:`_block_start`); ``lim`` may shrink between calls (a nearest-neighbour
    search tightens it). False when no cell is left.
    """
    k = o[d]
    while k >= 0:
        o[k] += 1
        if o[k] > 1:
            k -= 1
            continue
        gap = part[k]
        if o[k] < 0:
            gap += glo[k]
        elif o[k] > 0:
            gap += ghi[k]
        if gap > lim:
            continue
        if k < d - 1:
            k += 1
            part[k] = gap
            o[k] = -2
            continue
        for t in range(d):
            key[t] = c0[t] + o[t]
        o[d] = k
        return True
    o[d] = -1
    return False


def _margin(p: FloatArray, d: int, R: float) -> float:
    """Rounding margin of :func:`_block_cell`'s bound at ``p``."""
    s = R
    for k in range(d):
        s += abs(p[k])
    return 1e-9 * s


def nearest(
    X: FloatArray, H: Grid, p: FloatArray, tag: int, R: float, skip: int
) -> tuple[int, float]:
    """Nearest sample (L1) of action ``tag`` to ``p`` within ``R``, not ``skip``.

    ``(index or -1, distance or BIG)``; see :func:`_nearest_ml`.
    """
    return _nearest_ml(X, H.hkeys, H.hused, H.hfirst, H.nextX, H.offs, H.key, p, tag, R, skip)


def _order(p: FloatArray, q: FloatArray, d: int, inv: float) -> int:
    """Index in ``offs`` of ``q``'s coarse cell relative to ``p``'s (``|q - p|_1 <= R``)."""
    m = 0
    for k in range(d):
        m = m * 3 + int(_cell(q, k, inv) - _cell(p, k, inv)) + 1
    return m


def _start_level(
    hkeys: IntArray, hused: Int8Array, p: FloatArray, tag: int, R: float, levels: int, d: int
) -> int:
    """The finest level whose cell of ``p`` holds an item of ``tag`` (0: none does).

    A nearest-neighbour search starts there: a finer level's block is mostly empty cells
    (in 6-D and above most of a search's probes went to them). Any start level gives the
    same answer (see the module docstring).
    """
    key = np.empty(d + 1, np.int64)
    for lev in range(levels - 1, 0, -1):
        invl = 1.0 / _side(R, lev)
        for t in range(d):
            key[t] = _cell(p, t, invl)
        key[d] = lev * LEVEL_TAG + tag
        _, found = _slot(hkeys, hused, key, d + 1)
        if found:
            return lev
    return 0


def _nearest_ml(
    X: FloatArray,
    hkeys: IntArray,
    hused: Int8Array,
    hfirst: IntArray,
    nxt: IntArray,
    offs: IntArray,
    key: IntArray,
    p: FloatArray,
    tag: int,
    R: float,
    skip: int,
) -> tuple[int, float]:
    """Nearest item (L1) of ``tag`` to ``p`` within ``R``: ``(index or -1, distance or BIG)``.

    Item ``skip`` is left out (``-1``: none). The levels are scanned finest first (see the
    module docstring); the result is that of one scan of the coarse grid's ``3^d`` cells in
    ``offs`` order, each list newest first, where of equal distances the first found wins.
    """
    d = X.shape[1]
    inv = 1.0 / R
    best = -1
    bd = BIG
    tol = _margin(p, d, R)
    c0 = np.empty(d, np.int64)
    glo = np.empty(d)
    ghi = np.empty(d)
    o = np.empty(d + 1, np.int64)
    part = np.empty(d)
    start = _start_level(hkeys, hused, p, tag, R, nxt.shape[0], d)
    for lev in range(start, -1, -1):
        r = _side(R, lev)
        invl = 1.0 / r
        nl = nxt[lev]
        _block_prep(p, d, r, invl, c0, glo, ghi)
        if d <= SCAN_MAX_D:
            for m in range(offs.shape[0]):
                # only what could end the search here: within r, and no farther than the best
                if _block_cell(offs, m, d, c0, glo, ghi, key) > (bd if bd < r else r) + tol:
                    continue
                key[d] = lev * LEVEL_TAG + tag
                s, found = _slot(hkeys, hused, key, d + 1)
                if found:
                    best, bd = _walk(X, nl, hfirst[s], p, R, skip, best, bd, inv)
                    if bd == 0.0:
                        return best, bd
        else:
            _block_start(o, part)
            while _block_next(d, c0, glo, ghi, (bd if bd < r else r) + tol, o, part, key):
                key[d] = lev * LEVEL_TAG + tag
                s, found = _slot(hkeys, hused, key, d + 1)
                if found:
                    best, bd = _walk(X, nl, hfirst[s], p, R, skip, best, bd, inv)
                    if bd == 0.0:
                        return best, bd
        if best >= 0 and (lev == 0 or bd <= r * _SAFE):
            return best, bd
    return best, bd


def _walk(
    X: FloatArray,
    nl: IntArray,
    j: int,
    p: FloatArray,
    R: float,
    skip: int,
    best: int,
    bd: float,
    inv: float,
) -> tuple[int, float]:
    """:func:`_nearest_ml`'s ``(best, distance)`` after the cell list from item ``j`` on.

    Of equal distances the one a scan of level 0 alone meets first wins (its coarse cell's
    ``offs`` index, then the higher index); at distance 0 (a duplicate: every other lies
    in this list, older, lower index) the walk stops there.
    """
    d = X.shape[1]
    while j >= 0:
        if j != best:
            dist = 0.0
            for t in range(d):
                dist += abs(X[j, t] - p[t])
            if dist <= R and j != skip:
                if dist == 0.0:
                    return j, dist
                if dist < bd:
                    bd = dist
                    best = j
                elif dist == bd:
                    mj = _order(p, X[j], d, inv)
                    mb = _order(p, X[best], d, inv)
                    if mj < mb or (mj == mb and j > best):
                        best = j
        j = nl[j]
    return best, bd


#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner.cpace.kernels.values.INLINE`).
INLINE = (
    "_block_prep",
    "_block_cell",
    "_block_start",
    "_block_next",
    "_margin",
    "_order",
    "_start_level",
    "_walk",
)

#: The uncompiled functions, by name (the tests run them against the compiled ones).
PYTHON = compile_kernels(globals(), inline=INLINE, entry=("nearest",))
