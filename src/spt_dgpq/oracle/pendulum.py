"""Reach-time lower bound for :class:`~spt_dgpq.envs.PendulumDynamics` (affine arithmetic).

The set reachable in ``(theta, theta_dot)`` is enclosed in a 2-D zonotope propagated step by
step, ``sin`` being replaced by an exact affine enclosure over the zonotope's angle range
(secant slope plus an error generator), ``u`` by its interval, and the speed clip (monotone)
applied to the speed's interval hull when the range reaches it. A ball target in observation
space, ``|[cos, sin, w] - c| <= r``, is contained in ellipses in ``(theta, w)`` that are tested
exactly against the zonotope (polygon distance); box targets use the interval hull. See
:class:`PendulumBound`.
"""

from __future__ import annotations

import math

import numpy as np

from spt_dgpq._checks import BoolArray, FloatArray, IntArray
from spt_dgpq.envs.dynamics import PendulumDynamics
from spt_dgpq.oracle import _pendulum_nb as _nb
from spt_dgpq.oracle._common import EPS, INF_H
from spt_dgpq.sets import Ball, Box

__all__ = ["PendulumBound"]


def _angle_contains(lo: FloatArray, hi: FloatArray, p: float) -> BoolArray:
    """Whether ``[lo, hi]`` contains ``p + 2 k pi`` for some integer ``k``."""
    two_pi = 2.0 * math.pi
    out: BoolArray = np.ceil((lo - p) / two_pi) <= np.floor((hi - p) / two_pi)
    return out


def _sin_range(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    sa, sb = np.sin(lo), np.sin(hi)
    s_lo = np.minimum(sa, sb)
    s_hi = np.maximum(sa, sb)
    s_hi = np.where(_angle_contains(lo, hi, 0.5 * math.pi), 1.0, s_hi)
    s_lo = np.where(_angle_contains(lo, hi, -0.5 * math.pi), -1.0, s_lo)
    wide = hi - lo >= 2.0 * math.pi
    return np.where(wide, -1.0, s_lo), np.where(wide, 1.0, s_hi)


def _sin_enclosure(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Affine enclosure ``sin t in k t + [lo, hi]`` for ``t in [a, b]`` (secant slope).

    For any slope ``k`` the range of ``f(t) = sin t - k t`` over ``[a, b]`` is attained at the
    end points or at the critical points ``cos t = k``; all are evaluated, so the enclosure is
    exact up to round-off (padded). Intervals of width ``>= 2 pi`` get ``k = 0, [-1, 1]``.
    """
    two_pi = 2.0 * math.pi
    width = b - a
    sa, sb = np.sin(a), np.sin(b)
    k = np.where(width > 1e-9, (sb - sa) / np.maximum(width, 1e-9), np.cos(a))
    wide = width >= two_pi
    k = np.where(wide, 0.0, k)
    t0 = np.arccos(np.clip(k, -1.0, 1.0))
    fa, fb = sa - k * a, sb - k * b
    # first critical point >= a of each family t0 + 2 pi m and -t0 + 2 pi m
    base = np.stack([t0, -t0])
    t = base + two_pi * np.ceil((a - base) / two_pi)
    t = np.where(t <= b, t, a)  # outside [a, b]: use the end point instead
    ft = np.sin(t) - k * t
    f_lo = np.minimum(np.minimum(fa, fb), ft.min(axis=0))
    f_hi = np.maximum(np.maximum(fa, fb), ft.max(axis=0))
    pad = 1e-12 * (1.0 + np.abs(k) * (np.abs(a) + np.abs(b)))
    f_lo = np.where(wide, -1.0, f_lo - pad)
    f_hi = np.where(wide, 1.0, f_hi + pad)
    return k, f_lo, f_hi


def _zonotope2d_distance(q: FloatArray, zc: FloatArray, g: FloatArray) -> FloatArray:
    """Exact Euclidean distance from points ``q (n, 2)`` to zonotopes ``zc + g [-1, 1]^p``.

    ``g`` is ``(n, p, 2)``. The boundary is traversed counter-clockwise (generators sorted by
    angle in ``[0, pi)``); inside points get distance 0.
    """
    flip = (g[:, :, 1] < 0) | ((g[:, :, 1] == 0) & (g[:, :, 0] < 0))
    g = np.where(flip[:, :, None], -g, g)
    order = np.argsort(np.arctan2(g[:, :, 1], g[:, :, 0]), axis=1)
    gs = np.take_along_axis(g, order[:, :, None], axis=1)
    edges = 2.0 * np.concatenate([gs, -gs], axis=1)  # (n, 2p, 2)
    v0 = zc - g.sum(axis=1)
    verts = v0[:, None, :] + np.concatenate(
        [np.zeros((g.shape[0], 1, 2)), np.cumsum(edges[:, :-1, :], axis=1)], axis=1
    )
    rel = q[:, None, :] - verts
    cross = edges[:, :, 0] * rel[:, :, 1] - edges[:, :, 1] * rel[:, :, 0]
    inside = np.all(cross >= 0.0, axis=1)
    e2 = np.einsum("npk,npk->np", edges, edges)
    lam = np.clip(np.einsum("npk,npk->np", rel, edges) / np.maximum(e2, 1e-300), 0.0, 1.0)
    diff = rel - lam[:, :, None] * edges
    dist = np.sqrt(np.min(np.einsum("npk,npk->np", diff, diff), axis=1))
    out: FloatArray = np.where(inside, 0.0, dist)
    return out


class PendulumBound:
    """Reach-time lower bound for :class:`PendulumDynamics` from affine-arithmetic zonotopes.

    The reachable set in ``(theta, w)`` is enclosed in a zonotope propagated step by step:
    ``sin`` is replaced by an exact affine enclosure over the zonotope's angle range
    (:func:`_sin_enclosure`, error term as a new generator), the input interval adds a
    generator, and the speed clip (monotone) is applied to the speed's interval hull when
    the range reaches ``+-max_speed`` (correlation with the speed is then dropped). A ball
    target ``|[cos, sin, w] - c| <= r`` is, in ``(theta, w)``, contained in ellipses
    ``kappa (theta - phi - 2 pi m)^2 + (w - c_2)^2 <= r'^2`` (``4 rho sin^2(a/2) >= kappa a^2``
    on ``|a| <= a_max`` since ``sin x / x`` decreases), tested exactly against the 2-D
    zonotope; box targets use the interval hull. All steps are inclusion monotone.
    """

    name = "zonotope (affine arithmetic)"

    def __init__(
        self, dyn: PendulumDynamics, controls: FloatArray, members: list[Ball | Box]
    ) -> None:
        """Store the model constants and the target's ellipses and boxes (args above)."""
        u = np.clip(controls[:, 0], -dyn.max_torque, dyn.max_torque)
        self._u_c = 0.5 * float(u.min() + u.max())
        self._u_r = 0.5 * float(u.max() - u.min())
        self._ka = 3.0 * dyn.g / (2.0 * dyn.length)
        self._kb = 3.0 / (dyn.m * dyn.length**2)
        self._dt = dyn.dt
        self._vmax = dyn.max_speed
        # ball members as (phi, c2, r', a_max, kappa); a_max = None: no angle constraint
        self._ellipses: list[tuple[float, float, float, float | None, float]] = []
        self._boxes = [mem for mem in members if isinstance(mem, Box)]
        for mem in members:
            if not isinstance(mem, Ball):
                continue
            c0, c1, c2 = (float(v) for v in mem.center)
            rho = math.hypot(c0, c1)
            r2 = (mem.radius + EPS) ** 2 - (1.0 - rho) ** 2
            if r2 < 0.0:
                continue  # the ball misses the cylinder cos^2 + sin^2 = 1
            rp = math.sqrt(r2)
            half = rp / (2.0 * math.sqrt(rho)) if rho > 0.0 else math.inf
            if half >= 1.0:
                self._ellipses.append((math.atan2(c1, c0), c2, rp, None, 0.0))
            else:
                a_max = 2.0 * math.asin(half)
                kappa = (rp / a_max) ** 2 * (1.0 - 1e-9)
                self._ellipses.append((math.atan2(c1, c0), c2, rp, a_max, kappa))
        # the same data as arrays, for the compiled path
        self.compiled = True
        self._par = np.array([self._dt, self._ka, self._kb, self._vmax, self._u_c, self._u_r, EPS])
        self._ell = np.array(
            [(p, c, r, -1.0 if a is None else a, k) for p, c, r, a, k in self._ellipses],
            dtype=np.float64,
        ).reshape(-1, 5)
        self._blo = np.array([b.low - EPS for b in self._boxes]).reshape(-1, 3)
        self._bhi = np.array([b.high + EPS for b in self._boxes]).reshape(-1, 3)

    def _may_hit(
        self, ct: FloatArray, cw: FloatArray, g: FloatArray
    ) -> tuple[BoolArray, FloatArray]:
        """Whether the zonotopes (centres ``ct, cw``, generators ``g (n, 2, p)``) may hit."""
        n = ct.shape[0]
        rt = np.abs(g[:, 0, :]).sum(axis=1)
        rw = np.abs(g[:, 1, :]).sum(axis=1)
        a, b, wl, wh = ct - rt, ct + rt, cw - rw, cw + rw
        hit = np.zeros(n, dtype=bool)
        score = np.full(n, np.inf)
        two_pi = 2.0 * math.pi
        for phi, c2, rp, a_max, kappa in self._ellipses:
            w_ok = (wl <= c2 + rp) & (wh >= c2 - rp)
            if a_max is None:
                hit |= w_ok
                score = np.where(w_ok, np.minimum(score, 0.0), score)
                continue
            m_lo = np.ceil((a - phi - a_max) / two_pi)
            m_hi = np.floor((b - phi + a_max) / two_pi)
            multi = w_ok & (m_hi > m_lo)  # several branches: keep (sound)
            hit |= multi
            score = np.where(multi, np.minimum(score, 0.0), score)
            one = np.flatnonzero(w_ok & (m_hi == m_lo))
            if one.size:
                sk = math.sqrt(kappa)
                q = np.stack([sk * (phi + two_pi * m_lo[one]), np.full(one.size, c2)], axis=1)
                zc = np.stack([sk * ct[one], cw[one]], axis=1)
                gg = np.stack([sk * g[one, 0, :], g[one, 1, :]], axis=2)
                dist = _zonotope2d_distance(q, zc, gg) - rp
                ok = dist <= EPS
                hit[one[ok]] = True
                score[one] = np.minimum(score[one], dist)
        for box in self._boxes:
            s_lo, s_hi = _sin_range(a, b)
            c_lo, c_hi = _sin_range(a + 0.5 * math.pi, b + 0.5 * math.pi)
            lo, hi = box.low - EPS, box.high + EPS
            ok = (
                (c_hi >= lo[0])
                & (c_lo <= hi[0])
                & (s_hi >= lo[1])
                & (s_lo <= hi[1])
                & (wh >= lo[2])
                & (wl <= hi[2])
            )
            hit |= ok
            score = np.where(ok, np.minimum(score, 0.0), score)
        return hit, score

    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        """Smallest ``j`` in ``[start, limit]`` whose zonotope may meet the target."""
        if self.compiled and _nb.available and xs.shape[0] > 0:
            return _nb.lower_bound(
                xs, start, limit, self._par, self._ell, self._blo, self._bhi, INF_H
            )
        return self._lower_bound_numpy(xs, start, limit)

    def _lower_bound_numpy(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        n = xs.shape[0]
        h = np.full(n, INF_H, dtype=np.int64)
        score = np.zeros(n)
        start = np.maximum(start, 1)
        active = np.flatnonzero(start <= limit)
        if active.size == 0:
            return h, score
        ct = np.arctan2(xs[active, 1], xs[active, 0])
        cw = xs[active, 2].copy()
        st = start[active]
        g = np.zeros((active.size, 2, 3 * limit))
        dt, ka, kb, vmax = self._dt, self._ka, self._kb, self._vmax
        for j in range(1, limit + 1):
            p = 3 * (j - 1)
            gt, gw = g[:, 0, :p], g[:, 1, :p]
            rt = np.abs(gt).sum(axis=1)
            k, e_lo, e_hi = _sin_enclosure(ct - rt, ct + rt)
            cw = cw + dt * (ka * (k * ct + 0.5 * (e_lo + e_hi)) + kb * self._u_c)
            g[:, 1, :p] = gw + (dt * ka * k)[:, None] * gt
            g[:, 1, p] = dt * kb * self._u_r
            g[:, 1, p + 1] = dt * ka * 0.5 * (e_hi - e_lo)
            rw = np.abs(g[:, 1, : p + 3]).sum(axis=1)
            w_lo, w_hi = cw - rw, cw + rw
            clipped = np.flatnonzero((w_hi > vmax) | (w_lo < -vmax))
            if clipped.size:
                lo_c = np.clip(w_lo[clipped], -vmax, vmax)
                hi_c = np.clip(w_hi[clipped], -vmax, vmax)
                g[clipped, 1, : p + 3] = 0.0
                g[clipped, 1, p + 2] = 0.5 * (hi_c - lo_c) + 1e-12
                cw[clipped] = 0.5 * (lo_c + hi_c)
            g[:, 0, : p + 3] += dt * g[:, 1, : p + 3]
            ct = ct + dt * cw
            test = np.flatnonzero(st <= j)
            if test.size == 0:
                continue
            hit, sc = self._may_hit(ct[test], cw[test], g[test, :, : p + 3])
            if hit.any():
                rows = test[hit]
                h[active[rows]] = j
                score[active[rows]] = sc[hit]
                keep = np.ones(active.size, dtype=bool)
                keep[rows] = False
                active, ct, cw, st, g = active[keep], ct[keep], cw[keep], st[keep], g[keep]
                if active.size == 0:
                    break
        return h, score
