"""Storage of SPT-CPACE's kernels: flat buffers, their array views and the hash grid.

Storage: three flat buffers (float64 ``fb``, int64 ``ib``, int8 ``bb``) and ``meta = [C, d,
A, M, S, NO]`` (capacity, feature dimension, actions, target boxes, hash slots, ``3^d``);
:func:`views` cuts them into the arrays below (calling a compiled function with ~30 arrays
would cost ~30 us per call; three buffers cost nothing). ``G`` (index, name, shape):

== ======= ==========================================================================
0  X       ``(C, d)`` sample features ``x_j``
1  Y       ``(C, d)`` successor features ``y_j``
2  act     ``(C,)`` action ``a_j``
3  rew     ``(C,)`` normalised reward
4  done    ``(C,)`` 0 bootstraps (also truncation), 1 target, 2 collision, 3 other end
5  cap     ``(C,)`` ``cap(y_j)``
6  q       ``(C,)`` optimistic value of sample j
7  ql      ``(C,)`` pessimistic value
8  nn      ``(C, A)`` nearest sample of action b to ``y_j`` (-1: none within R)
9  dd      ``(C, A)`` its L1 distance (feature units)
10 head    ``(C,)`` first reverse edge into j (edge ``e = i * A + b`` means ``nn[i, b] = j``)
11 enext   ``(C A,)`` next reverse edge
12 eprev   ``(C A,)`` previous reverse edge
13 queue   ``(C,)`` FIFO ring of samples to back up
14 inq     ``(C,)`` queued flag
15 qstate  ``(3,)`` queue head, tail, count
16 tlo     ``(M, d)`` target boxes (features), lower corners (a Union's members separately)
17 thi     ``(M, d)`` upper corners
18 umax    ``(d,)`` per-step change bound of the caps
19 buf     ``(d,)`` scratch
20 ncd     ``(C, A)`` L1 distance from ``y_j`` to the nearest stored collision of action b
21 coll    ``(C,)`` indices of the collision samples
22 ncoll   ``(1,)`` their count
23 mcq     ``(C, A)`` model cap of ``Q(y_j, b)`` through ``nn[j, b]`` (cached ``_cap_q``)
24 slope   ``(A, d, d)`` deploy only: per-action slope ``J_b`` of the one-step model
25 slopeon ``(1,)`` deploy only: > 0 where the model uses ``slope`` (see ``_cpace_shield``)
== ======= ==========================================================================

``H``: the hash grid, ``levels`` grids in one open-addressing table. Key = cell
coordinates + tag; items of a cell form a linked list, newest first. Level ``k`` has cells of
side ``r_k = R / 3^k``. Tags: ``k * LEVEL_TAG + b`` the samples ``x_j`` of action ``b`` at
level ``k`` (level 0: tag ``b``, cells of side ``R``); ``BAND + k * LEVEL_TAG + b`` the
band list of action ``b`` at level ``k``: bootstrapping successors ``y_j`` (items are edges
``e = j A + b``) whose distance ``dd[j, b]`` to their nearest action-``b`` sample was in band
``k`` (at most ``r_k``, more than ``r_{k+1}``; band 0: more than ``r_1`` or none) when they
were listed. Every edge with ``dd > 0`` is in exactly one band list; as ``dd`` only
shrinks, its band only grows, and an edge found in a coarser list than its band is moved (at
most ``MOVES_PER_STEP`` per reverse search; one left behind stays valid, only slower to
find). An edge at ``dd = 0`` can never switch (a switch needs a closer sample): it is not
listed, and one that reached 0 leaves its list when a reverse search meets it (a third of
the edges: ``y_j`` is the next step's sample ``x_{j+1}``).
Arrays: 0 hkeys ``(S, d + 1)``, 1 hused ``(S,)``, 2 hfirst ``(S,)``, 3 nextX ``(levels, C)``,
4 nextB ``(C A,)``, 5 offs ``(3^d, d)`` (the cell offsets), 6 key ``(d + 1,)`` scratch,
7 hcount ``(1,)`` used slots, 8 hits ``(C,)`` scratch, 9 moves ``(1,)`` scratch.

Any point within L1 distance ``r`` of ``p`` lies in the ``3^d`` cells of side ``r`` around
``p``'s cell, so every search is exact. A nearest-neighbour search scans the finest level
first and stops at the first level whose best point lies within that level's side (no point
outside its block can be closer); of equal distances it keeps the one a scan of level 0
alone meets first (its coarse cell's ``offs`` index, then the higher index), so the result
is that of a single-level grid of side ``R``. A reverse search
(:func:`~._cpace_kernels._reverse`) scans each band list in its own level's block around the
new sample: a successor can switch to it only if it lies closer than its current neighbour.

Compiled with numba like :mod:`~spt_dgpq.learner._cpace_kernels` (same fallback rule);
:data:`PYTHON` holds the uncompiled functions.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.learner._kernels import NUMBA_ENABLED, njit_kernel

__all__ = [
    "BAND",
    "BIG",
    "LEVEL_TAG",
    "MOVES_PER_STEP",
    "NEG",
    "PYTHON",
    "Int8Array",
    "layout",
    "nearest",
    "views",
    "views_py",
]

#: "Minus infinity" of the value arrays (finite, so sums stay finite).
NEG = -1.0e18
#: "Infinity" of the distance arrays.
BIG = 1.0e18

#: int8 array of any shape.
Int8Array = NDArray[np.int8]

#: Tag offset of level ``k`` (``k * LEVEL_TAG``).
LEVEL_TAG = 1_000_000
#: Tag offset of the band lists.
BAND = 500_000
#: Band-list moves per reverse search (bounds the hash keys one step can add).
MOVES_PER_STEP = 64
#: Relative safety margin of the level bounds (rounding of the cell coordinates).
_SAFE = 1.0 - 1e-9


# ---------------------------------------------------------------------------- hash grid
def _cell(x: FloatArray, k: int, inv_cell: float) -> np.int64:
    """Integer cell coordinate of ``x[k]`` (cell side ``1 / inv_cell``)."""
    return np.int64(np.floor(x[k] * inv_cell))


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


def level_sides(R: float, levels: int) -> FloatArray:
    """``[_side(R, 0), ..., _side(R, levels - 1)]``."""
    out = np.empty(levels)
    for lev in range(levels):
        out[lev] = _side(R, lev)
    return out


def band_of(dist: float, sides: FloatArray) -> int:
    """:func:`band` with the level sides precomputed (``sides[k] = _side(R, k)``)."""
    k = 0
    while k < sides.shape[0] - 1 and dist <= sides[k + 1] * _SAFE:
        k += 1
    return k


def _margin(p: FloatArray, d: int, R: float) -> float:
    """Rounding margin of :func:`_block_cell`'s bound at ``p``."""
    s = R
    for k in range(d):
        s += abs(p[k])
    return 1e-9 * s


def _slot(hkeys: IntArray, hused: Int8Array, key: IntArray, d1: int) -> tuple[np.int64, bool]:
    """``(slot, found)`` of ``key`` in the open-addressing table (FNV-1a, linear probing)."""
    mask = hused.shape[0] - 1
    h = np.uint64(14695981039346656037)
    for k in range(d1):
        h = (h ^ np.uint64(key[k] & 0xFFFFFFFFFFFF)) * np.uint64(1099511628211)
    s = np.int64(h & np.uint64(mask))
    while True:
        if hused[s] == 0:
            return s, False
        same = True
        for k in range(d1):
            if hkeys[s, k] != key[k]:
                same = False
                break
        if same:
            return s, True
        s = (s + 1) & mask


def _grid_add(
    H: tuple[Any, ...], nxt: IntArray, item: int, p: FloatArray, tag: int, d: int, inv: float
) -> None:
    """Prepend ``item`` (point ``p``, tag) to its cell's list ``nxt``."""
    hkeys, hused, hfirst, key, hcount = H[0], H[1], H[2], H[6], H[7]
    for k in range(d):
        key[k] = _cell(p, k, inv)
    key[d] = tag
    s, found = _slot(hkeys, hused, key, d + 1)
    if not found:
        hcount[0] += 1
        hused[s] = 1
        for k in range(d + 1):
            hkeys[s, k] = key[k]
        hfirst[s] = -1
    nxt[item] = hfirst[s]
    hfirst[s] = item


def nearest(
    X: FloatArray, H: tuple[Any, ...], p: FloatArray, tag: int, R: float, skip: int
) -> tuple[int, float]:
    """Nearest sample (L1) of action ``tag`` to ``p`` within ``R``, not ``skip``.

    ``(index or -1, distance or BIG)``; see :func:`_nearest_ml`.
    """
    return _nearest_ml(X, H[0], H[1], H[2], H[3], H[5], H[6], p, tag, R, skip)


def _order(p: FloatArray, q: FloatArray, d: int, inv: float) -> int:
    """Index in ``offs`` of ``q``'s coarse cell relative to ``p``'s (``|q - p|_1 <= R``)."""
    m = 0
    for k in range(d):
        m = m * 3 + int(_cell(q, k, inv) - _cell(p, k, inv)) + 1
    return m


def _side(R: float, lev: int) -> float:
    """Cell side of level ``lev``: ``R / 3^lev``, computed the same way everywhere."""
    r = R
    for _ in range(lev):
        r = r / 3.0
    return r


def band(dist: float, R: float, levels: int) -> int:
    """The band of a neighbour distance: the finest level ``k < levels`` with ``dist <= r_k``."""
    k = 0
    while k < levels - 1 and dist <= _side(R, k + 1) * _SAFE:
        k += 1
    return k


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
    for lev in range(nxt.shape[0] - 1, -1, -1):
        r = _side(R, lev)
        invl = 1.0 / r
        nl = nxt[lev]
        _block_prep(p, d, r, invl, c0, glo, ghi)
        for m in range(offs.shape[0]):
            # only what could end the search here: within r, and no farther than the best
            if _block_cell(offs, m, d, c0, glo, ghi, key) > (bd if bd < r else r) + tol:
                continue
            key[d] = lev * LEVEL_TAG + tag
            s, found = _slot(hkeys, hused, key, d + 1)
            if not found:
                continue
            j = hfirst[s]
            while j >= 0:
                if j != best:
                    dist = 0.0
                    for k in range(d):
                        dist += abs(X[j, k] - p[k])
                    if dist <= R and j != skip:
                        if dist == 0.0:
                            # a duplicate: every other lies in this list, older (lower index)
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
        if best >= 0 and (lev == 0 or bd <= r * _SAFE):
            return best, bd
    return best, bd


def _grid_add_x(H: tuple[Any, ...], i: int, x: FloatArray, a: int, d: int, R: float) -> None:
    """Put sample ``i`` (features ``x``, action ``a``) into the grid of every level."""
    for lev in range(H[3].shape[0]):
        _grid_add(H, H[3][lev], i, x, lev * LEVEL_TAG + a, d, 1.0 / _side(R, lev))


def _band_add(
    H: tuple[Any, ...], e: int, y: FloatArray, b: int, lev: int, d: int, R: float
) -> None:
    """Put edge ``e`` (successor ``y``, action ``b``) into the band list of level ``lev``."""
    _grid_add(H, H[4], e, y, BAND + lev * LEVEL_TAG + b, d, 1.0 / _side(R, lev))


def _grid_rebuild(G: tuple[Any, ...], H: tuple[Any, ...], par: FloatArray, n: int, A: int) -> None:
    """Insert samples ``0..n-1`` into fresh hash arrays ``H`` (every level, the band lists)."""
    X, Y, act, done, dd = G[0], G[1], G[2], G[4], G[9]
    R = par[7]
    d = X.shape[1]
    H[7][0] = 0
    for i in range(n):
        _grid_add_x(H, i, X[i], act[i], d, R)
        if done[i] == 0:
            for b in range(A):
                if dd[i, b] > 0.0:  # never switches (see _cpace_kernels._forward)
                    _band_add(H, i * A + b, Y[i], b, band(dd[i, b], R, H[3].shape[0]), d, R)


# ---------------------------------------------------------------------------- flat buffers
def layout(C: int, d: int, A: int, M: int, S: int, NO: int, levels: int) -> tuple[int, int, int]:
    """Sizes of the float64, int64 and int8 buffers for the given dimensions."""
    nf = 2 * C * d + 4 * C + 3 * C * A + 2 * M * d + 2 * d + A * d * d + 1
    ni = (5 + levels) * C + 4 * C * A + 4 + S + S * (d + 1) + NO * d + (d + 1) + 2
    nb = 2 * C + S
    return nf, ni, nb


def views(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray
) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """``(G, H)``: the arrays of the module docstring, as views of the three buffers."""
    C, d, A, M, S, NO, levels = meta[0], meta[1], meta[2], meta[3], meta[4], meta[5], meta[6]
    o = 0
    X = fb[o : o + C * d].reshape((C, d))
    o += C * d
    Y = fb[o : o + C * d].reshape((C, d))
    o += C * d
    rew = fb[o : o + C]
    cap = fb[o + C : o + 2 * C]
    q = fb[o + 2 * C : o + 3 * C]
    ql = fb[o + 3 * C : o + 4 * C]
    o += 4 * C
    dd = fb[o : o + C * A].reshape((C, A))
    o += C * A
    ncd = fb[o : o + C * A].reshape((C, A))
    o += C * A
    tlo = fb[o : o + M * d].reshape((M, d))
    o += M * d
    thi = fb[o : o + M * d].reshape((M, d))
    o += M * d
    umax = fb[o : o + d]
    buf = fb[o + d : o + 2 * d]
    o += 2 * d
    mcq = fb[o : o + C * A].reshape((C, A))
    o += C * A
    slope = fb[o : o + A * d * d].reshape((A, d, d))
    slope_on = fb[o + A * d * d : o + A * d * d + 1]
    o = 0
    act = ib[o : o + C]
    o += C
    nn = ib[o : o + C * A].reshape((C, A))
    o += C * A
    head = ib[o : o + C]
    o += C
    enext = ib[o : o + C * A]
    o += C * A
    eprev = ib[o : o + C * A]
    o += C * A
    queue = ib[o : o + C]
    o += C
    qstate = ib[o : o + 3]
    o += 3
    coll = ib[o : o + C]
    o += C
    ncoll = ib[o : o + 1]
    o += 1
    nextX = ib[o : o + levels * C].reshape((levels, C))
    o += levels * C
    nextB = ib[o : o + C * A]
    o += C * A
    hfirst = ib[o : o + S]
    o += S
    hkeys = ib[o : o + S * (d + 1)].reshape((S, d + 1))
    o += S * (d + 1)
    offs = ib[o : o + NO * d].reshape((NO, d))
    o += NO * d
    key = ib[o : o + d + 1]
    o += d + 1
    hcount = ib[o : o + 1]
    o += 1
    hits = ib[o : o + C]
    o += C
    moves = ib[o : o + 1]
    done = bb[0:C]
    inq = bb[C : 2 * C]
    hused = bb[2 * C : 2 * C + S]
    G = (X, Y, act, rew, done, cap, q, ql, nn, dd, head, enext, eprev, queue, inq, qstate,
         tlo, thi, umax, buf, ncd, coll, ncoll, mcq, slope, slope_on)  # fmt: skip
    H = (hkeys, hused, hfirst, nextX, nextB, offs, key, hcount, hits, moves)
    return G, H


#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner._cpace_values.INLINE`).
INLINE = (
    "_cell",
    "_block_prep",
    "_block_cell",
    "band_of",
    "_margin",
    "_slot",
    "_order",
    "_side",
    "_grid_add",
    "_band_add",
    "_grid_add_x",
)

#: The uncompiled functions, by name (the tests run them against the compiled ones).
PYTHON: dict[str, Callable[..., Any]] = {
    name: fn
    for name, fn in list(globals().items())
    if callable(fn) and getattr(fn, "__module__", None) == __name__
}
#: :func:`views` uncompiled: Python callers get plain numpy views of the buffers.
views_py = views

if NUMBA_ENABLED:  # compile: globals are looked up when a kernel is first compiled
    for _name, _fn in PYTHON.items():
        globals()[_name] = njit_kernel(_fn, _name in INLINE)
