"""Kernels of the grid solver (:mod:`~spt_dgpq.oracle.grid`), compiled with numba.

The value ``v`` lives on the nodes of a regular grid (flat C order). A *query row* is a state
``y`` (a node's successor under one action, or any other state) described by its ``kind``:

* ``HIT`` (1): ``y`` is in the target (and safe): value 0;
* ``DEAD`` (2): unsafe, out of bounds, non-finite or outside the grid: value ``big``;
* ``INTERP`` (0): inside the grid: ``base`` is the flat index of the lower corner of its cell
  and ``frac`` ``(d,)`` its position in the cell (in ``[0, 1]`` per axis). The value is the
  multilinear interpolation of ``v`` over the cell's ``2^d`` corners, renormalised over the
  *live* corners (a dead corner, i.e. an unsafe or out-of-bounds node, carries no value and
  its weight is dropped); ``big`` when the live weight is below ``1e-12``.

:func:`value_iteration` runs the Jacobi sweeps ``v'(i) = min(big, 1 + min_a q(i, a))`` on the
free nodes (target nodes keep 0, dead nodes ``big``) until nothing changes or ``max_iter``
sweeps are done. :func:`interpolate` evaluates query rows.

Without numba (or with ``SPT_DGPQ_NUMBA=0``) both entry points run as numpy twins with the
same arithmetic in the same order (the corner weights as left-to-right products
``((1 * w_0) * w_1) ...``, the sums corner by corner), so both paths give the same numbers bit
for bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import BoolArray, FloatArray, IntArray
from spt_dgpq._numba import compile_kernels

__all__ = ["DEAD", "HIT", "INTERP", "MIN_WEIGHT", "interpolate", "value_iteration"]

#: Query kinds (``int8``).
INTERP, HIT, DEAD = 0, 1, 2
#: Live interpolation weight below which a query counts as dead.
MIN_WEIGHT = 1e-12

KindArray = NDArray[np.int8]


def _interp_row(
    v: FloatArray,
    live: BoolArray,
    base: int,
    frac: FloatArray,
    offsets: IntArray,
    wts: FloatArray,
    big: float,
) -> float:
    """The renormalised multilinear interpolation of ``v`` at one ``INTERP`` row.

    ``wts`` ``(2^d,)`` is scratch space: corner ``c`` (axis ``dd`` on its upper side iff bit
    ``dd`` of ``c`` is set) gets the weight ``((1 * w_0) * w_1) ...``, ``w_dd = frac[dd]`` on the
    upper side and ``1 - frac[dd]`` on the lower.
    """
    d = frac.shape[0]
    wts[0] = 1.0
    size = 1
    for dd in range(d):
        f = frac[dd]
        g = 1.0 - f
        for j in range(size):
            wts[j + size] = wts[j] * f
            wts[j] = wts[j] * g
        size *= 2
    acc = 0.0
    wsum = 0.0
    for c in range(size):
        idx = base + offsets[c]
        if live[idx]:
            acc += wts[c] * v[idx]
            wsum += wts[c]
    if wsum < MIN_WEIGHT:
        return big
    return acc / wsum


def interpolate(
    v: FloatArray,
    live: BoolArray,
    kind: KindArray,
    base: IntArray,
    frac: FloatArray,
    offsets: IntArray,
    big: float,
) -> FloatArray:
    """Values of the query rows ``(n,)`` (see the module docstring).

    Args:
        v: Node values ``(N,)``.
        live: Node is not dead ``(N,)``.
        kind: ``(n,)`` int8 query kinds.
        base: ``(n,)`` flat lower-corner index (used for ``INTERP`` rows).
        frac: ``(n, d)`` position in the cell.
        offsets: ``(2^d,)`` flat offsets of the cell's corners from its lower corner; corner
            ``c`` is on the upper side of axis ``dd`` iff bit ``dd`` of ``c`` is set.
        big: The value of a dead query.
    """
    n = kind.shape[0]
    out = np.empty(n)
    wts = np.empty(offsets.shape[0])
    for r in range(n):
        if kind[r] == HIT:
            out[r] = 0.0
        elif kind[r] == DEAD:
            out[r] = big
        else:
            out[r] = _interp_row(v, live, base[r], frac[r], offsets, wts, big)
    return out


def value_iteration(
    v: FloatArray,
    node_kind: KindArray,
    kind: KindArray,
    base: IntArray,
    frac: FloatArray,
    offsets: IntArray,
    big: float,
    k: int,
    max_iter: int,
) -> tuple[FloatArray, int]:
    """Jacobi sweeps from ``v`` until unchanged or ``max_iter`` sweeps.

    Args:
        v: Initial node values ``(N,)`` (0 on target nodes, ``big`` elsewhere).
        node_kind: ``(N,)`` int8: ``INTERP`` for a free node, ``HIT`` target, ``DEAD`` dead.
        kind: ``(N * k,)`` query kinds of the successors (node-major: row ``i * k + a``).
        base: ``(N * k,)`` their lower corners.
        frac: ``(N * k, d)`` their positions in the cell.
        offsets: As in :func:`interpolate`.
        big: The failure value (``T + 1``).
        k: Actions.
        max_iter: Largest number of sweeps.

    Returns:
        ``(values, sweeps)``: the values after the last sweep and the number of sweeps that
        changed something.
    """
    n_nodes = v.shape[0]
    live = node_kind != DEAD
    cur = v.copy()
    nxt = v.copy()
    wts = np.empty(offsets.shape[0])
    done = 0
    for _ in range(max_iter):
        changed = False
        for i in range(n_nodes):
            if node_kind[i] != INTERP:
                continue
            best = big
            for a in range(k):
                r = i * k + a
                if kind[r] == HIT:
                    q = 0.0
                elif kind[r] == DEAD:
                    q = big
                else:
                    q = _interp_row(cur, live, base[r], frac[r], offsets, wts, big)
                if q < best:
                    best = q
            val = 1.0 + best
            if val > big:
                val = big
            if val != cur[i]:
                changed = True
            nxt[i] = val
        cur, nxt = nxt, cur
        if not changed:
            break
        done += 1
    return cur, done


# ---------------------------------------------------------------------- numpy twins
def _interpolate_np(
    v: FloatArray,
    live: BoolArray,
    kind: KindArray,
    base: IntArray,
    frac: FloatArray,
    offsets: IntArray,
    big: float,
) -> FloatArray:
    """:func:`interpolate` by array operations (the same arithmetic, corner by corner)."""
    n = kind.shape[0]
    out = np.full(n, big)
    out[kind == HIT] = 0.0
    rows = np.flatnonzero(kind == INTERP)
    if rows.size == 0:
        return out
    b = base[rows]
    f = frac[rows]
    wts = [np.ones(rows.size)]
    for dd in range(f.shape[1]):
        g = 1.0 - f[:, dd]
        wts = [w * g for w in wts] + [w * f[:, dd] for w in wts]
    acc = np.zeros(rows.size)
    wsum = np.zeros(rows.size)
    for c in range(offsets.shape[0]):
        idx = b + offsets[c]
        ok = live[idx]
        acc = acc + np.where(ok, wts[c] * v[idx], 0.0)
        wsum = wsum + np.where(ok, wts[c], 0.0)
    good = wsum >= MIN_WEIGHT
    out[rows] = np.where(good, acc / np.where(good, wsum, 1.0), big)
    return out


def _value_iteration_np(
    v: FloatArray,
    node_kind: KindArray,
    kind: KindArray,
    base: IntArray,
    frac: FloatArray,
    offsets: IntArray,
    big: float,
    k: int,
    max_iter: int,
) -> tuple[FloatArray, int]:
    """:func:`value_iteration` by array operations."""
    live = node_kind != DEAD
    free = node_kind == INTERP
    cur = v.copy()
    done = 0
    for _ in range(max_iter):
        q = _interpolate_np(cur, live, kind, base, frac, offsets, big)
        val = np.minimum(1.0 + q.reshape(-1, k).min(axis=1), big)
        nxt = np.where(free, val, cur)
        if np.array_equal(nxt, cur):
            break
        cur = nxt
        done += 1
    return cur, done


PYTHON = compile_kernels(
    globals(),
    inline=("_interp_row",),
    entry=("interpolate", "value_iteration"),
    twins={"interpolate": _interpolate_np, "value_iteration": _value_iteration_np},
)
