"""Compiled (numba) version of :meth:`PendulumBound.lower_bound`, one row at a time.

The same affine-arithmetic propagation and target tests as the numpy path in
:mod:`~spt_dgpq.oracle.pendulum` (same formulas, same order, same padding), without
numpy's per-call overhead on the small batches the search evaluates. ``available`` is
``False`` without numba (or with ``SPT_DGPQ_NUMBA=0``); the numpy path is used then.
"""

from __future__ import annotations

import math

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import NUMBA_ENABLED, kernel

__all__ = ["available", "lower_bound"]

_TWO_PI = 2.0 * math.pi


available = NUMBA_ENABLED
_njit = kernel


@_njit
def _sin_enclosure(a: float, b: float) -> tuple[float, float, float]:
    width = b - a
    sa = math.sin(a)
    sb = math.sin(b)
    k = (sb - sa) / max(width, 1e-9) if width > 1e-9 else math.cos(a)
    wide = width >= _TWO_PI
    if wide:
        k = 0.0
    t0 = math.acos(min(max(k, -1.0), 1.0))
    fa = sa - k * a
    fb = sb - k * b
    f_lo = min(fa, fb)
    f_hi = max(fa, fb)
    for base in (t0, -t0):
        t = base + _TWO_PI * math.ceil((a - base) / _TWO_PI)
        if t > b:
            t = a
        ft = math.sin(t) - k * t
        f_lo = min(f_lo, ft)
        f_hi = max(f_hi, ft)
    if wide:
        return k, -1.0, 1.0
    pad = 1e-12 * (1.0 + abs(k) * (abs(a) + abs(b)))
    return k, f_lo - pad, f_hi + pad


@_njit
def _contains(lo: float, hi: float, p: float) -> bool:
    return math.ceil((lo - p) / _TWO_PI) <= math.floor((hi - p) / _TWO_PI)


@_njit
def _sin_range(lo: float, hi: float) -> tuple[float, float]:
    if hi - lo >= _TWO_PI:
        return -1.0, 1.0
    sa = math.sin(lo)
    sb = math.sin(hi)
    s_lo = min(sa, sb)
    s_hi = max(sa, sb)
    if _contains(lo, hi, 0.5 * math.pi):
        s_hi = 1.0
    if _contains(lo, hi, -0.5 * math.pi):
        s_lo = -1.0
    return s_lo, s_hi


@_njit
def _zono2d_distance(
    q0: float, q1: float, z0: float, z1: float, g0: FloatArray, g1: FloatArray
) -> float:
    """Distance from ``q`` to the zonotope ``z + [g0, g1] [-1, 1]^p`` (0 inside)."""
    p = g0.shape[0]
    a0 = g0.copy()
    a1 = g1.copy()
    for i in range(p):
        if a1[i] < 0.0 or (a1[i] == 0.0 and a0[i] < 0.0):
            a0[i] = -a0[i]
            a1[i] = -a1[i]
    ang = np.empty(p)
    for i in range(p):
        ang[i] = math.atan2(a1[i], a0[i])
    order = np.argsort(ang)
    v0 = z0 - a0.sum()
    v1 = z1 - a1.sum()
    inside = True
    best = math.inf
    for e in range(2 * p):
        i = order[e % p]
        sign = 2.0 if e < p else -2.0
        e0 = sign * a0[i]
        e1 = sign * a1[i]
        r0 = q0 - v0
        r1 = q1 - v1
        if e0 * r1 - e1 * r0 < 0.0:
            inside = False
        e2 = e0 * e0 + e1 * e1
        lam = min(max((r0 * e0 + r1 * e1) / max(e2, 1e-300), 0.0), 1.0)
        d0 = r0 - lam * e0
        d1 = r1 - lam * e1
        best = min(best, d0 * d0 + d1 * d1)
        v0 += e0
        v1 += e1
    return 0.0 if inside else math.sqrt(best)


@_njit
def _may_hit(
    ct: float,
    cw: float,
    gt: FloatArray,
    gw: FloatArray,
    ell: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    eps: float,
) -> tuple[bool, float]:
    rt = np.abs(gt).sum()
    rw = np.abs(gw).sum()
    a, b, wl, wh = ct - rt, ct + rt, cw - rw, cw + rw
    hit = False
    score = math.inf
    for e in range(ell.shape[0]):
        phi, c2, rp, a_max, kappa = ell[e, 0], ell[e, 1], ell[e, 2], ell[e, 3], ell[e, 4]
        if not (wl <= c2 + rp and wh >= c2 - rp):
            continue
        if a_max < 0.0:  # no angle constraint
            hit = True
            score = min(score, 0.0)
            continue
        m_lo = math.ceil((a - phi - a_max) / _TWO_PI)
        m_hi = math.floor((b - phi + a_max) / _TWO_PI)
        if m_hi > m_lo:
            hit = True
            score = min(score, 0.0)
        elif m_hi == m_lo:
            sk = math.sqrt(kappa)
            dist = _zono2d_distance(sk * (phi + _TWO_PI * m_lo), c2, sk * ct, cw, sk * gt, gw) - rp
            if dist <= eps:
                hit = True
            score = min(score, dist)
    for i in range(blo.shape[0]):
        s_lo, s_hi = _sin_range(a, b)
        c_lo, c_hi = _sin_range(a + 0.5 * math.pi, b + 0.5 * math.pi)
        if (
            c_hi >= blo[i, 0]
            and c_lo <= bhi[i, 0]
            and s_hi >= blo[i, 1]
            and s_lo <= bhi[i, 1]
            and wh >= blo[i, 2]
            and wl <= bhi[i, 2]
        ):
            hit = True
            score = min(score, 0.0)
    return hit, score


@_njit
def _row(
    x: FloatArray,
    st: int,
    limit: int,
    par: FloatArray,
    ell: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    gt: FloatArray,
    gw: FloatArray,
) -> tuple[int, float]:
    dt, ka, kb, vmax, u_c, u_r, eps = par[0], par[1], par[2], par[3], par[4], par[5], par[6]
    ct = math.atan2(x[1], x[0])
    cw = x[2]
    gt[:] = 0.0
    gw[:] = 0.0
    for j in range(1, limit + 1):
        p = 3 * (j - 1)
        rt = np.abs(gt[:p]).sum()
        k, e_lo, e_hi = _sin_enclosure(ct - rt, ct + rt)
        cw = cw + dt * (ka * (k * ct + 0.5 * (e_lo + e_hi)) + kb * u_c)
        for i in range(p):
            gw[i] = gw[i] + (dt * ka * k) * gt[i]
        gw[p] = dt * kb * u_r
        gw[p + 1] = dt * ka * 0.5 * (e_hi - e_lo)
        rw = np.abs(gw[: p + 3]).sum()
        w_lo = cw - rw
        w_hi = cw + rw
        if w_hi > vmax or w_lo < -vmax:
            lo_c = min(max(w_lo, -vmax), vmax)
            hi_c = min(max(w_hi, -vmax), vmax)
            gw[: p + 3] = 0.0
            gw[p + 2] = 0.5 * (hi_c - lo_c) + 1e-12
            cw = 0.5 * (lo_c + hi_c)
        for i in range(p + 3):
            gt[i] += dt * gw[i]
        ct = ct + dt * cw
        if st <= j:
            hit, sc = _may_hit(ct, cw, gt[: p + 3], gw[: p + 3], ell, blo, bhi, eps)
            if hit:
                return j, sc
    return -1, 0.0


@_njit
def _rows(
    xs: FloatArray,
    start: IntArray,
    limit: int,
    par: FloatArray,
    ell: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    inf_h: int,
) -> tuple[IntArray, FloatArray]:
    n = xs.shape[0]
    h = np.full(n, inf_h, dtype=np.int64)
    score = np.zeros(n)
    gt = np.zeros(3 * limit + 3)
    gw = np.zeros(3 * limit + 3)
    for r in range(n):
        st = max(start[r], 1)
        if st > limit:
            continue
        j, sc = _row(xs[r], st, limit, par, ell, blo, bhi, gt, gw)
        if j > 0:
            h[r] = j
            score[r] = sc
    return h, score


def lower_bound(
    xs: FloatArray,
    start: IntArray,
    limit: int,
    par: FloatArray,
    ell: FloatArray,
    blo: FloatArray,
    bhi: FloatArray,
    inf_h: int,
) -> tuple[IntArray, FloatArray]:
    """Compiled :meth:`PendulumBound.lower_bound` (see the module docstring).

    Args:
        xs: States ``(n, 3)``.
        start: First ``j`` per row.
        limit: Largest ``j``.
        par: ``(dt, ka, kb, max_speed, u_c, u_r, eps)``.
        ell: Ball members as ellipses ``(E, 5)``: ``phi, c2, r', a_max (< 0: none), kappa``.
        blo: Box members' lower corners minus ``eps`` ``(B, 3)``.
        bhi: Box members' upper corners plus ``eps`` ``(B, 3)``.
        inf_h: The "infeasible" value.

    Returns:
        ``(h, score)`` as the numpy path.
    """
    out: tuple[IntArray, FloatArray] = _rows(
        np.ascontiguousarray(xs, dtype=np.float64),
        np.ascontiguousarray(start, dtype=np.int64),
        int(limit),
        par,
        ell,
        blo,
        bhi,
        int(inf_h),
    )
    return out
