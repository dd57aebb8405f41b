"""Inner loops of the Lipschitz Q table: numba kernels with a bucket index, numpy fallback.

The learner's hot path is Eq. 7 of DGPQ, ``min_i mu_i + L d(s, s_i)`` over the stored points of
every action, once per environment step, plus one insertion with dominance pruning per
successful update. With one table point per step (DGPQ at ``sigma_tol = 0.5``) a brute-force
scan is ``O(steps)`` per step; the numba path makes both operations sublinear in practice with
a *bucket index*:

* every action owns a contiguous block of columns of one ``(d, C)`` array; points are appended
  in insertion order, a pruned point becomes a *tombstone* (value ``+inf``), and a block is
  compacted (stably) when it is full and at least half tombstones, else doubled;
* columns are grouped in buckets of :data:`BUCKET` consecutive slots (block bases are multiples
  of it). Consecutive insertions come from consecutive states of a trajectory, so a bucket's
  bounding box is small. Per bucket the index keeps the box and the minimum and maximum value
  of its live points (both only ever widen until the next compaction, so they stay valid
  bounds);
* a query first scans the bucket with the smallest lower bound ``min_mu + L dist(x, box)``,
  then every other bucket whose lower bound is below the best value so far. In floating point
  ``|p_k - x_k| >= max(0, lo_k - x_k, x_k - hi_k)`` holds exactly for ``lo_k <= p_k <= hi_k``
  (rounding is monotone), so a skipped bucket cannot hold a smaller value: the result is the
  exact minimum, bit for bit the brute-force one;
* an insertion looks for a dominating point only in buckets whose lower bound is ``<= mu`` and
  for dominated points only in buckets with ``max_mu >= mu + L dist(x, box)``.

Kernels are compiled by :mod:`spt_dgpq._numba` (cached on disk). The numpy fallback (no numba,
or ``SPT_DGPQ_NUMBA=0``; the entry points' numpy twins) does brute-force scans over the same
layout and ignores the index; both paths use the same elementwise formula in the same order
(differences, absolute values or squares summed over the dimensions in index order, then
``* L`` and ``+ mu``), so they give the same values and the same stored points
(``tests/learner/dgpq/test_qtable.py`` checks this).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import compile_kernels

__all__ = [
    "BUCKET",
    "PYTHON",
    "dist_columns",
    "insert_point",
    "kd_order",
    "rebuild_buckets",
    "values_many",
    "values_one",
]


#: Slots per bucket of the index (block bases and capacities are multiples of it).
BUCKET = 32


# ---------------------------------------------------------------------- numpy fallback


def dist_columns(pts: FloatArray, x: FloatArray, code: int) -> FloatArray:
    """Distances ``(k,)`` between the columns of ``pts`` ``(d, k)`` and ``x`` ``(d,)``.

    ``code``: 0 = L1, 1 = L2, 2 = Linf.
    """
    diff = pts - x.reshape(-1, 1)
    out: FloatArray
    if code == 0:
        np.abs(diff, out=diff)
        out = np.add.reduce(diff, axis=0)
    elif code == 1:
        np.multiply(diff, diff, out=diff)
        out = np.add.reduce(diff, axis=0)
        np.sqrt(out, out=out)
    else:
        np.abs(diff, out=diff)
        out = np.asarray(np.maximum.reduce(diff, axis=0), dtype=np.float64)
    return out


def _values_one_py(
    pts: FloatArray,
    mu: FloatArray,
    base: IntArray,
    slots: IntArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    x: FloatArray,
    lip: float,
    v_max: float,
    code: int,
    out: FloatArray,
) -> None:
    for a in range(base.shape[0]):
        lo, n = int(base[a]), int(slots[a])
        if n == 0:
            out[a] = v_max
            continue
        q = dist_columns(pts[:, lo : lo + n], x, code)
        q *= lip
        q += mu[lo : lo + n]
        best = float(q.min())
        out[a] = best if best < v_max else v_max


def _values_many_py(
    pts: FloatArray,
    mu: FloatArray,
    base: IntArray,
    slots: IntArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    xs: FloatArray,
    lip: float,
    v_max: float,
    code: int,
    out: FloatArray,
) -> None:
    for k in range(xs.shape[0]):
        _values_one_py(pts, mu, base, slots, blo, bhi, bmin, xs[k], lip, v_max, code, out[k])


def _insert_py(
    pts: FloatArray,
    raw: FloatArray,
    mu: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    bmax: FloatArray,
    b: int,
    n: int,
    x: FloatArray,
    x_raw: FloatArray,
    mu_new: float,
    lip: float,
    code: int,
    separate_raw: bool,
) -> int:
    """Insert ``(x, mu_new)`` at slot ``b + n`` of a block with ``n`` used slots (room >= 1).

    Returns the number of points pruned (tombstoned), or ``-1`` if a stored cone dominates the
    new point (nothing changed).
    """
    lip_d = dist_columns(pts[:, b : b + n], x, code)
    lip_d *= lip
    mus = mu[b : b + n]
    if n and bool(np.any(mus + lip_d <= mu_new)):
        return -1
    dominated = (mu_new + lip_d <= mus) & np.isfinite(mus)
    mus[dominated] = np.inf
    pts[:, b + n] = x
    if separate_raw:
        raw[:, b + n] = x_raw
    mu[b + n] = mu_new
    return int(dominated.sum())


def _rebuild_py(
    pts: FloatArray,
    mu: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    bmax: FloatArray,
    b: int,
    cap: int,
) -> None:
    """The fallback does not use the index; nothing to maintain."""


def kd_order(pts: FloatArray, leaf: int = BUCKET) -> NDArray[np.intp]:
    """A permutation of the columns of ``pts`` ``(d, n)`` into k-d tree leaf order.

    Recursive median splits along the widest coordinate until groups of at most ``leaf``
    points remain, so that consecutive buckets of the index are spatially compact. Only numpy
    and stable sorts: the same input always gives the same order.
    """
    n = pts.shape[1]
    order = np.arange(n, dtype=np.intp)
    stack = [(0, n)]
    while stack:
        lo, hi = stack.pop()
        if hi - lo <= leaf:
            continue
        idx = order[lo:hi]
        sub = pts[:, idx]
        k = int(np.argmax(sub.max(axis=1) - sub.min(axis=1)))
        # split at a multiple of the leaf size so that leaves align with buckets
        half = ((hi - lo) // 2 + leaf - 1) // leaf * leaf
        order[lo:hi] = idx[np.argsort(sub[k], kind="stable")]
        stack.append((lo + half, hi))
        stack.append((lo, lo + half))
    return order


# ---------------------------------------------------------------------- numba kernels


def _dist_nb(pts: FloatArray, j: int, x: FloatArray, code: int) -> float:
    d = pts.shape[0]
    if code == 0:
        acc = abs(pts[0, j] - x[0])
        for k in range(1, d):
            acc += abs(pts[k, j] - x[k])
        return float(acc)
    if code == 1:
        t = pts[0, j] - x[0]
        acc = t * t
        for k in range(1, d):
            t = pts[k, j] - x[k]
            acc += t * t
        return float(np.sqrt(acc))
    acc = abs(pts[0, j] - x[0])
    for k in range(1, d):
        t = abs(pts[k, j] - x[k])
        if t > acc:
            acc = t
    return float(acc)


def _box_dist_nb(blo: FloatArray, bhi: FloatArray, bk: int, x: FloatArray, code: int) -> float:
    d = blo.shape[0]
    acc = 0.0
    for k in range(d):
        t = blo[k, bk] - x[k]
        u = x[k] - bhi[k, bk]
        if u > t:
            t = u
        if t < 0.0:
            t = 0.0
        if code == 0:
            acc += t
        elif code == 1:
            acc += t * t
        elif t > acc:
            acc = t
    if code == 1:
        return float(np.sqrt(acc))
    return acc


def _block_min_nb(
    pts: FloatArray,
    mu: FloatArray,
    b: int,
    n: int,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    x: FloatArray,
    lip: float,
    code: int,
    stop_at: float,
    ub: float,
) -> float:
    """``min(ub, min_j mu_j + L d_j)`` over the block, exactly.

    Exits early once the running minimum is ``<= stop_at``.
    """
    end = b + n
    b0 = b // BUCKET
    b1 = (end + BUCKET - 1) // BUCKET
    first = -1
    first_lb = np.inf
    for bk in range(b0, b1):
        lb = bmin[bk] + _box_dist_nb(blo, bhi, bk, x, code) * lip
        if lb < first_lb:
            first_lb = lb
            first = bk
    best = ub
    if first < 0 or first_lb >= best:
        return best
    hi = min((first + 1) * BUCKET, end)
    for j in range(first * BUCKET, hi):
        v = _dist_nb(pts, j, x, code) * lip + mu[j]
        if v < best:
            best = v
    if best <= stop_at:
        return best
    for bk in range(b0, b1):
        if bk == first:
            continue
        lb = bmin[bk] + _box_dist_nb(blo, bhi, bk, x, code) * lip
        if lb >= best:
            continue
        hi = min((bk + 1) * BUCKET, end)
        for j in range(bk * BUCKET, hi):
            v = _dist_nb(pts, j, x, code) * lip + mu[j]
            if v < best:
                best = v
        if best <= stop_at:
            return best
    return best


def values_one(
    pts: FloatArray,
    mu: FloatArray,
    base: IntArray,
    slots: IntArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    x: FloatArray,
    lip: float,
    v_max: float,
    code: int,
    out: FloatArray,
) -> None:
    """Eq. 7 for every action at one point into ``out`` ``(A,)`` (bucket index)."""
    for a in range(base.shape[0]):
        out[a] = _block_min_nb(
            pts, mu, base[a], slots[a], blo, bhi, bmin, x, lip, code, -np.inf, v_max
        )


def values_many(
    pts: FloatArray,
    mu: FloatArray,
    base: IntArray,
    slots: IntArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    xs: FloatArray,
    lip: float,
    v_max: float,
    code: int,
    out: FloatArray,
) -> None:
    """Eq. 7 for every action at each row of ``xs`` into ``out`` ``(n, A)``."""
    for k in range(xs.shape[0]):
        values_one(pts, mu, base, slots, blo, bhi, bmin, xs[k], lip, v_max, code, out[k])


def _prune_nb(
    pts: FloatArray,
    mu: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmax: FloatArray,
    b: int,
    n: int,
    x: FloatArray,
    mu_new: float,
    lip: float,
    code: int,
) -> int:
    """Tombstone the block's points whose cone ``(x, mu_new)`` dominates; their count."""
    pruned = 0
    end = b + n
    for bk in range(b // BUCKET, (end + BUCKET - 1) // BUCKET):
        if mu_new + _box_dist_nb(blo, bhi, bk, x, code) * lip > bmax[bk]:
            continue
        hi = min((bk + 1) * BUCKET, end)
        for j in range(bk * BUCKET, hi):
            if mu[j] < np.inf and mu_new + _dist_nb(pts, j, x, code) * lip <= mu[j]:
                mu[j] = np.inf
                pruned += 1
    return pruned


def _append_nb(
    pts: FloatArray,
    raw: FloatArray,
    mu: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    bmax: FloatArray,
    j: int,
    x: FloatArray,
    x_raw: FloatArray,
    mu_new: float,
    separate_raw: bool,
) -> None:
    """Store ``(x, mu_new)`` at slot ``j`` and widen its bucket's box and value range."""
    d = pts.shape[0]
    for i in range(d):
        pts[i, j] = x[i]
    if separate_raw:
        for i in range(d):
            raw[i, j] = x_raw[i]
    mu[j] = mu_new
    bk = j // BUCKET
    if j % BUCKET == 0:
        for i in range(d):
            blo[i, bk] = x[i]
            bhi[i, bk] = x[i]
        bmin[bk] = mu_new
        bmax[bk] = mu_new
    else:
        for i in range(d):
            if x[i] < blo[i, bk]:
                blo[i, bk] = x[i]
            if x[i] > bhi[i, bk]:
                bhi[i, bk] = x[i]
        if mu_new < bmin[bk]:
            bmin[bk] = mu_new
        if mu_new > bmax[bk]:
            bmax[bk] = mu_new


def insert_point(
    pts: FloatArray,
    raw: FloatArray,
    mu: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    bmax: FloatArray,
    b: int,
    n: int,
    x: FloatArray,
    x_raw: FloatArray,
    mu_new: float,
    lip: float,
    code: int,
    separate_raw: bool,
) -> int:
    """Insert ``(x, mu_new)`` into the block at ``b`` (``n`` stored) with dominance pruning.

    Returns ``-1`` when a stored cone dominates it (nothing stored), else the points pruned.
    """
    if n > 0:
        # dominated iff some stored cone is <= mu_new at x
        if _block_min_nb(pts, mu, b, n, blo, bhi, bmin, x, lip, code, mu_new, np.inf) <= mu_new:
            return -1
    pruned = _prune_nb(pts, mu, blo, bhi, bmax, b, n, x, mu_new, lip, code)
    _append_nb(pts, raw, mu, blo, bhi, bmin, bmax, b + n, x, x_raw, mu_new, separate_raw)
    return pruned


def rebuild_buckets(
    pts: FloatArray,
    mu: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    bmin: FloatArray,
    bmax: FloatArray,
    b: int,
    cap: int,
) -> None:
    """Recompute the box and value bounds of every bucket of the block at ``b`` (``cap`` slots)."""
    d = pts.shape[0]
    for bk in range(b // BUCKET, (b + cap) // BUCKET):
        lo_mu = np.inf
        hi_mu = -np.inf
        for i in range(d):
            blo[i, bk] = np.inf
            bhi[i, bk] = -np.inf
        for j in range(bk * BUCKET, (bk + 1) * BUCKET):
            m = mu[j]
            if m < np.inf:
                if m < lo_mu:
                    lo_mu = m
                if m > hi_mu:
                    hi_mu = m
                for i in range(d):
                    if pts[i, j] < blo[i, bk]:
                        blo[i, bk] = pts[i, j]
                    if pts[i, j] > bhi[i, bk]:
                        bhi[i, bk] = pts[i, j]
        bmin[bk] = lo_mu
        bmax[bk] = hi_mu


#: The uncompiled kernels, by name; without numba the entry points are the numpy twins above.
PYTHON = compile_kernels(
    globals(),
    entry=("values_one", "values_many", "insert_point", "rebuild_buckets"),
    twins={
        "values_one": _values_one_py,
        "values_many": _values_many_py,
        "insert_point": _insert_py,
        "rebuild_buckets": _rebuild_py,
    },
    exclude=("dist_columns", "kd_order"),
)
