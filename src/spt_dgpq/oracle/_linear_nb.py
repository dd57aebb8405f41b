"""The zonotope bound's per-row test (:class:`~.linear.ZonotopeBound`), compiled with numba.

For each row ``x`` and each ``j`` from its start, the zonotope
``Z_j(x) = zc + {sum_{i < j m} g_i l_i : |l_i| <= 1}`` (``zc = A^j x + o_j``) is tested
against every target member; the first ``j`` at which some member is not provably missed is
the row's bound. Three tests, all certified by one separating direction ``w``:

* templates: ``w.zc - thr[j, k, t] > REL |zc|_1`` for a precomputed direction ``t`` (``thr``
  holds the support of the generators and of the member plus the margins);
* a **box** member ``K = [lo, hi]``: the exact test. ``Z_j`` meets ``K`` iff ``kc - zc`` (``kc``,
  ``kh`` the box's centre and half-widths) lies in the zonotope with generators ``g_i`` and
  ``kh_k e_k``, i.e. iff the linear program ``M l = kc - zc``, ``|l|_inf <= 1`` is feasible. A
  phase-1 bounded-variable simplex (artificials on the ``d`` rows, minimising their sum)
  decides it; when its optimum is positive, its simplex multipliers ``y`` satisfy
  ``y.(kc - zc) > sum_i |y.M_i|`` (LP duality), i.e. ``w = -y / |y|`` separates:
  ``w.zc - sum_i |w.g_i| > h_K(w) = sum_k max(w_k lo_k, w_k hi_k)``. That inequality is
  re-checked with the margins of the template test, so the simplex's own rounding can only
  lose a refutation, never make a wrong one;
* a **ball** member: Frank-Wolfe on ``min_{p in Z_j} |p - c|`` (as before: every iterate gives
  a direction, ``|p - c| <= r`` proves an intersection).

``available`` is ``False`` without numba (or with ``SPT_DGPQ_NUMBA=0``); the same functions
then run as plain Python (identical arithmetic, identical answers, much slower).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import NUMBA_ENABLED, kernel

__all__ = ["available", "lower_bound"]

_PIV = 1e-12  # pivot tolerance of the ratio test
_PRICE = 1e-12  # smallest reduced cost that lets a column enter
_FEAS = 1e-13  # sum of the artificials below which the program counts as feasible


available = NUMBA_ENABLED
_njit = kernel


# rows of the float scratch array ``fs`` (each of length d)
_KH, _RES, _COL, _XB, _CB, _Y, _ALPHA, _W, _P, _V = range(10)
_N_SCRATCH = 10
_CACHE = 2  # certificates kept per member (tried first on the next rows)


@_njit
def _column(i: int, nj: int, gens: FloatArray, kh: FloatArray, out: FloatArray) -> None:
    """Column ``i`` of ``M = [g_0 .. g_{nj-1}, kh_0 e_0 .. kh_{d-1} e_{d-1}]`` into ``out``."""
    d = out.shape[0]
    if i < nj:
        for c in range(d):
            out[c] = gens[i, c]
    else:
        for c in range(d):
            out[c] = 0.0
        out[i - nj] = kh[i - nj]


@_njit
def _separates(
    w: FloatArray,
    zc: FloatArray,
    nj: int,
    gens: FloatArray,
    kind: int,
    lo: FloatArray,
    hi: FloatArray,
    radius: float,
    zabs: float,
    eps: float,
    rel: float,
) -> bool:
    """Whether the unit direction ``w`` certifies that ``Z_j`` misses the member.

    Box ``[lo, hi]``: ``w.zc - sum_i |w.g_i| - h_K(w) - margin > REL |zc|_1`` with the
    template test's margin ``EPS + REL (sum_i |w.g_i| + |h_K(w)|)``. Ball (centre ``lo``):
    ``w.(zc - c) - sum_i |w.g_i| > radius + REL (|zc|_1 + sum_i |w.g_i|)``.
    """
    d = zc.shape[0]
    supp = 0.0
    for i in range(nj):
        s = 0.0
        for c in range(d):
            s += w[c] * gens[i, c]
        supp += abs(s)
    val = 0.0
    if kind == 0:
        hk = 0.0
        for c in range(d):
            val += w[c] * zc[c]
            hk += max(w[c] * lo[c], w[c] * hi[c])
        margin = eps + rel * (supp + abs(hk))
        return bool(val - supp - hk - margin > rel * zabs)
    for c in range(d):
        val += w[c] * (zc[c] - lo[c])
    return bool(val - supp > radius + rel * (zabs + supp))


@_njit
def _price(
    n: int, nj: int, gens: FloatArray, fs: FloatArray, lval: FloatArray, pos: IntArray
) -> int:
    """The entering column (largest objective decrease per unit move), or -1 if optimal."""
    d = fs.shape[1]
    y = fs[_Y]
    enter = -1
    gain_best = _PRICE
    for i in range(n):
        if pos[i] >= 0:
            continue
        if i < nj:
            s = 0.0
            for c in range(d):
                s += y[c] * gens[i, c]
        else:
            s = y[i - nj] * fs[_KH, i - nj]
        gain = s if lval[i] < 0.0 else -s
        if gain > gain_best:
            gain_best = gain
            enter = i
    return enter


@_njit
def _ratio(
    n: int, basis: IntArray, xb: FloatArray, alpha: FloatArray, delta: float
) -> tuple[float, int]:
    """Step length and leaving position (-1: the entering variable flips its bound)."""
    theta = 2.0
    leave = -1
    for p in range(xb.shape[0]):
        a = delta * alpha[p]  # the basic variable p changes by -theta * a
        if basis[p] >= n:
            if a > _PIV:
                t = max(xb[p], 0.0) / a
                if t <= theta:
                    theta = t
                    leave = p
            continue
        if a > _PIV:
            t = max(xb[p] + 1.0, 0.0) / a
        elif a < -_PIV:
            t = max(1.0 - xb[p], 0.0) / (-a)
        else:
            continue
        if t < theta:
            theta = t
            leave = p
    return theta, leave


@_njit
def _pivot(leave: int, binv: FloatArray, alpha: FloatArray) -> None:
    """Update ``binv`` for the column ``alpha = binv @ M_enter`` replacing position ``leave``."""
    d = alpha.shape[0]
    piv = alpha[leave]
    for c in range(d):
        binv[leave, c] /= piv
    for p in range(d):
        if p != leave:
            f = alpha[p]
            if f != 0.0:
                for c in range(d):
                    binv[p, c] -= f * binv[leave, c]


@_njit
def _start(
    zc: FloatArray,
    nj: int,
    gens: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    w0: FloatArray,
    fs: FloatArray,
    binv: FloatArray,
    basis: IntArray,
    lval: FloatArray,
    pos: IntArray,
) -> None:
    """Phase-1 start: the vertex of ``M [-1, 1]^n`` furthest along ``-w0``, artificial basis."""
    d = zc.shape[0]
    kh, res, col = fs[_KH], fs[_RES], fs[_COL]
    for c in range(d):
        kh[c] = 0.5 * (hi[c] - lo[c])
        res[c] = 0.5 * (lo[c] + hi[c]) - zc[c]
    for i in range(nj + d):
        _column(i, nj, gens, kh, col)
        s = 0.0
        for c in range(d):
            s -= w0[c] * col[c]
        lv = 1.0 if s >= 0.0 else -1.0
        lval[i] = lv
        pos[i] = -1
        for c in range(d):
            res[c] -= lv * col[c]
    for c in range(d):
        basis[c] = nj + d + c  # the artificial of row c
        for e in range(d):
            binv[c, e] = 0.0
        binv[c, c] = 1.0 if res[c] >= 0.0 else -1.0
        fs[_XB, c] = abs(res[c])
        fs[_CB, c] = 1.0


@_njit
def _duals(fs: FloatArray, binv: FloatArray) -> float:
    """``y = c_B B^-1`` into ``fs[_Y]``; returns the phase-1 objective ``c_B . x_B``."""
    d = binv.shape[0]
    obj = 0.0
    for p in range(d):
        obj += fs[_CB, p] * fs[_XB, p]
    for c in range(d):
        s = 0.0
        for p in range(d):
            s += fs[_CB, p] * binv[p, c]
        fs[_Y, c] = s
    return obj


@_njit
def _box_lp(
    zc: FloatArray,
    nj: int,
    gens: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    w0: FloatArray,
    iters: int,
    fs: FloatArray,
    binv: FloatArray,
    basis: IntArray,
    lval: FloatArray,
    pos: IntArray,
) -> bool:
    """Phase-1 simplex for ``M l = kc - zc``, ``|l| <= 1``; ``True``: a positive optimum.

    On ``True``, ``fs[_W]`` holds the unit direction ``-y / |y|`` to be certified.
    """
    d = zc.shape[0]
    n = nj + d
    _start(zc, nj, gens, lo, hi, w0, fs, binv, basis, lval, pos)
    xb, alpha, col = fs[_XB], fs[_ALPHA], fs[_COL]
    for _ in range(iters):
        if _duals(fs, binv) <= _FEAS:
            return False  # feasible: the zonotope meets the box
        enter = _price(n, nj, gens, fs, lval, pos)
        if enter < 0:
            break
        delta = 1.0 if lval[enter] < 0.0 else -1.0
        _column(enter, nj, gens, fs[_KH], col)
        for p in range(d):
            s = 0.0
            for c in range(d):
                s += binv[p, c] * col[c]
            alpha[p] = s
        theta, leave = _ratio(n, basis, xb, alpha, delta)
        for p in range(d):
            xb[p] -= theta * delta * alpha[p]
        if leave < 0:
            lval[enter] = -lval[enter]  # bound flip
            continue
        out = basis[leave]
        if out < n:
            lval[out] = -1.0 if delta * alpha[leave] > 0.0 else 1.0
            pos[out] = -1
        basis[leave] = enter
        pos[enter] = leave
        xb[leave] = lval[enter] + delta * theta
        fs[_CB, leave] = 0.0
        _pivot(leave, binv, alpha)
    if _duals(fs, binv) <= _FEAS:
        return False
    nrm = 0.0
    for c in range(d):
        nrm += fs[_Y, c] ** 2
    nrm = math.sqrt(nrm)
    if not nrm > 0.0:
        return False
    for c in range(d):
        fs[_W, c] = -fs[_Y, c] / nrm
    return True


@_njit
def _vertex(zc: FloatArray, nj: int, gens: FloatArray, w: FloatArray, out: FloatArray) -> float:
    """``out = zc - sum_i sign(w.g_i) g_i`` (the vertex minimising ``w.p``); ``sum |w.g_i|``."""
    d = zc.shape[0]
    for c in range(d):
        out[c] = zc[c]
    supp = 0.0
    for i in range(nj):
        s = 0.0
        for c in range(d):
            s += w[c] * gens[i, c]
        supp += abs(s)
        sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        for c in range(d):
            out[c] -= sg * gens[i, c]
    return supp


@_njit
def _ball_fw(
    zc: FloatArray,
    nj: int,
    gens: FloatArray,
    centre: FloatArray,
    radius: float,
    w0: FloatArray,
    iters: int,
    zabs: float,
    rel: float,
    fs: FloatArray,
) -> bool:
    """Frank-Wolfe on ``min_{p in Z_j} |p - centre|``; ``True`` where a miss is certified.

    Iterates ``p`` stay in ``Z_j`` (``|p - c| <= radius`` proves an intersection), and each
    ``w = (p - c) / |p - c|`` certifies ``dist(c, Z_j) >= w.(zc - c) - sum_i |w.g_i|``; the
    certifying direction is left in ``fs[_W]``.
    """
    d = zc.shape[0]
    p, w, v = fs[_P], fs[_W], fs[_V]
    _vertex(zc, nj, gens, w0, p)
    for _ in range(iters):
        nq = 0.0
        for c in range(d):
            nq += (p[c] - centre[c]) ** 2
        nq = math.sqrt(nq)
        if nq <= radius:
            return False
        for c in range(d):
            w[c] = (p[c] - centre[c]) / nq
        supp = _vertex(zc, nj, gens, w, v)
        lb = 0.0
        for c in range(d):
            lb += w[c] * (zc[c] - centre[c])
        if lb - supp > radius + rel * (zabs + supp):
            return True
        denom = 0.0
        num = 0.0
        for c in range(d):
            dv = v[c] - p[c]
            denom += dv * dv
            num -= (p[c] - centre[c]) * dv
        gamma = min(max(num / max(denom, 1e-300), 0.0), 1.0)
        for c in range(d):
            p[c] += gamma * (v[c] - p[c])
    return False


@_njit
def _template(zc: FloatArray, dirs_j: FloatArray, thr_jk: FloatArray) -> tuple[float, int]:
    """The best template ``(value, index)``: ``max_t dirs_j[t] . zc - thr_jk[t]``."""
    d = zc.shape[0]
    best = -math.inf
    arg = 0
    for t in range(dirs_j.shape[0]):
        s = 0.0
        for c in range(d):
            s += zc[c] * dirs_j[t, c]
        s -= thr_jk[t]
        if s > best:
            best = s
            arg = t
    return best, arg


@_njit
def _member_miss(
    k: int,
    j: int,
    zc: FloatArray,
    zabs: float,
    tab: tuple[Any, ...],
    cache: FloatArray,
    fs: FloatArray,
    binv: FloatArray,
    basis: IntArray,
    lval: FloatArray,
    pos: IntArray,
) -> bool:
    """Whether ``Z_j`` provably misses member ``k`` (cache, templates, then LP / FW)."""
    dirs, thr, gens, m, kinds, mlo, mhi, radii, iters, eps, rel = tab
    nj = j * m
    kind = kinds[k]
    for e in range(cache.shape[1]):
        if cache[k, e, 0] == cache[k, e, 0] and _separates(
            cache[k, e], zc, nj, gens, kind, mlo[k], mhi[k], radii[k], zabs, eps, rel
        ):
            return True
    best, arg = _template(zc, dirs[j], thr[j, k])
    if best > rel * zabs:
        return True
    if kind == 0 and iters[0] > 0:
        found = _box_lp(zc, nj, gens, mlo[k], mhi[k], dirs[j, arg], iters[0], fs, binv, basis,
                        lval, pos)  # fmt: skip
        ok = found and _separates(
            fs[_W], zc, nj, gens, kind, mlo[k], mhi[k], radii[k], zabs, eps, rel
        )
    elif kind == 1 and iters[1] > 0:
        ok = _ball_fw(zc, nj, gens, mlo[k], radii[k], dirs[j, arg], iters[1], zabs, rel, fs)
    else:
        ok = False
    if ok:  # remember the certificate (most recent first)
        for e in range(cache.shape[1] - 1, 0, -1):
            cache[k, e] = cache[k, e - 1]
        cache[k, 0] = fs[_W]
    return bool(ok)


@_njit
def _rows(
    xs: FloatArray,
    start: IntArray,
    limit: int,
    apow: FloatArray,
    off: FloatArray,
    dirs: FloatArray,
    thr: FloatArray,
    gens: FloatArray,
    m: int,
    kinds: IntArray,
    mlo: FloatArray,
    mhi: FloatArray,
    radii: FloatArray,
    iters: IntArray,
    inf_h: int,
    eps: float,
    rel: float,
) -> tuple[IntArray, FloatArray]:
    n, d = xs.shape
    n_mem = kinds.shape[0]
    tab = (dirs, thr, gens, m, kinds, mlo, mhi, radii, iters, eps, rel)
    h = np.full(n, inf_h, dtype=np.int64)
    score = np.zeros(n)
    zc = np.empty(d)
    fs = np.zeros((_N_SCRATCH, d))
    binv = np.zeros((d, d))
    basis = np.zeros(d, dtype=np.int64)
    lval = np.zeros(gens.shape[0] + d)
    pos = np.zeros(gens.shape[0] + d, dtype=np.int64)
    cache = np.full((n_mem, _CACHE, d), np.nan)
    for r in range(n):
        j = max(start[r], 1)
        while j <= limit:
            zabs = 0.0
            for a in range(d):
                s = 0.0
                for b in range(d):
                    s += apow[j, a, b] * xs[r, b]
                zc[a] = s + off[j, a]
                zabs += abs(zc[a])
            missed = True
            for k in range(n_mem):
                if not _member_miss(k, j, zc, zabs, tab, cache, fs, binv, basis, lval, pos):
                    missed = False
                    break
            if not missed:
                h[r] = j
                lowest = math.inf
                for k in range(n_mem):
                    lowest = min(lowest, _template(zc, dirs[j], thr[j, k])[0])
                score[r] = lowest
                break
            j += 1
    return h, score


def _run(fn: Callable[..., Any], xs: FloatArray, start: IntArray, *args: Any) -> Any:
    return fn(
        np.ascontiguousarray(xs, dtype=np.float64),
        np.ascontiguousarray(start, dtype=np.int64),
        *args,
    )


def lower_bound(
    xs: FloatArray,
    start: IntArray,
    limit: int,
    tables: tuple[Any, ...],
) -> tuple[IntArray, FloatArray]:
    """The bound ``(h, score)`` of the rows ``xs`` (compiled when ``available``).

    Args:
        xs: States ``(n, d)``.
        start: First ``j`` per row.
        limit: Largest ``j``.
        tables: ``(apow, off, dirs, thr, gens, m, kinds, mlo, mhi, radii, iters, inf_h, eps,
            rel)`` from :class:`~.linear.ZonotopeBound` (``kinds``: 0 box, 1 ball; ``mlo``,
            ``mhi``: a box's corners, a ball's centre twice; ``iters``: simplex and
            Frank-Wolfe iteration limits).

    Returns:
        ``h`` (the first ``j`` not refuted, else ``inf_h``) and the lowest template value
        over the members at the last ``j`` tested (0 for rows with nothing to test).
    """
    out: tuple[IntArray, FloatArray] = _run(_rows, xs, start, int(limit), *tables)
    return out
