"""The deploy-time safety rule of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace` (compiled).

An action ``b`` at features ``x`` is *shielded out* when, under the learned one-step model
(the displacement ``y_k - x_k`` of the stored sample ``k`` of the action nearest to the
current point), it leads into the task's known unsafe set (inflated by the safety margin),
or when no sequence of ``depth - 1`` further actions avoids it under the same model. The
search merges states per (unit feature cell, remaining depth) and stops after ``max_nodes``
expansions; an action never tried near a state and an exhausted budget count as safe
("unknown is not known unsafe"), so the rule only removes actions the data says lead to a
collision. The unsafe set is given as arrays of balls ``(c, r)`` and boxes ``(lo, hi)`` in
raw state units (a ``Union`` flattened); the signed distances are the exact ones of
:class:`~spt_dgpq.sets.Ball` and :class:`~spt_dgpq.sets.Box`.

The model is only as good as its nearest samples: a predicted state counts as unsafe within
``margin + kappa * sqrt(sum(dist^2))`` of the unsafe set, ``dist`` the L1 feature distance
from each state of the path to the sample whose displacement moved it (the one-step errors
of the path taken as independent, so they add in quadrature) and ``kappa`` the model's error
rate (raw L2 error per feature unit of distance) measured leave-one-out on the stored samples
by :func:`error_rates`.

Where the task's dynamics are close to affine per action, the nearest displacement errs in
proportion to the distance to its sample even though one slope fits every sample: the
deploy rules then add the slope term, ``x + (y_k - x_k) + J_b (x - x_k)``, with ``J_b``
the least-squares slope of the displacement in the features over the stored samples of
action ``b`` (:func:`gram_sums`; the agent fits it and keeps it only where it cuts the
leave-one-out error, see :func:`~spt_dgpq.learner.cpace.deploy.model_error_rate`). Exact
on a linear plant whatever the distance; ``J = 0`` (off) on the others, whose predictions
are then those of the displacement alone, bit for bit.

Compiled with numba like :mod:`~spt_dgpq.learner.cpace.kernels.sweep` (same fallback rule).
"""

from __future__ import annotations

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import compile_kernels
from spt_dgpq.learner.cpace.kernels import sweep as _ck
from spt_dgpq.learner.cpace.kernels.grid import (
    BIG,
    M_A,
    P_R,
    P_SUBSTEPS,
    Grid,
    Int8Array,
    Store,
    views,
)

__all__ = ["PYTHON", "error_rates", "gram_sums", "shield"]


def _sdist(xr: FloatArray, balls: FloatArray, boxes: FloatArray) -> float:
    """Signed distance of a raw state to a union of balls and boxes (``BIG`` if empty)."""
    d = xr.shape[0]
    best = BIG
    for m in range(balls.shape[0]):
        s = 0.0
        for k in range(d):
            t = xr[k] - balls[m, k]
            s += t * t
        v = np.sqrt(s) - balls[m, d]
        if v < best:
            best = v
    for m in range(boxes.shape[0]):
        out = 0.0
        inside = -BIG
        for k in range(d):
            g = max(boxes[m, k] - xr[k], xr[k] - boxes[m, d + k])
            if g > 0:
                out += g * g
            if g > inside:
                inside = g
        v = np.sqrt(out) if out > 0 else inside
        if v < best:
            best = v
    return best


def _unsafe_raw(xr: FloatArray, balls: FloatArray, boxes: FloatArray, margin: float) -> bool:
    """Whether a raw state is within ``margin`` of the unsafe set (signed distance)."""
    return bool(_sdist(xr, balls, boxes) <= margin)


def _unsafe_move(
    x: FloatArray,
    x1: FloatArray,
    xr: FloatArray,
    sub: int,
    scale: tuple[FloatArray, FloatArray],
    balls: FloatArray,
    boxes: FloatArray,
    margin: float,
) -> bool:
    """Whether a model step from features ``x`` to ``x1`` (raw ``xr``) comes within ``margin``.

    At ``x1`` and, for a decision of ``sub > 1`` environment steps (whose states in between
    the model does not predict), at the ``sub - 1`` evenly spaced points of the chord from
    ``x`` to ``x1``: a held action must not pass through the unsafe set between two decisions.
    """
    if _unsafe_raw(xr, balls, boxes, margin):
        return True
    if sub <= 1:
        return False
    offset, unit = scale
    p = np.empty(x.shape[0])
    for j in range(1, sub):
        f = j / sub
        for t in range(x.shape[0]):
            p[t] = (x[t] + (x1[t] - x[t]) * f) * unit[t] + offset[t]
        if _unsafe_raw(p, balls, boxes, margin):
            return True
    return False


def _visit(vkeys: IntArray, vused: Int8Array, x: FloatArray, depth: int, d: int) -> bool:
    """Insert (unit cell of ``x``, depth) into the visited set; False if it was there."""
    mask = vused.shape[0] - 1
    h = np.uint64(14695981039346656037)
    for k in range(d):
        c = np.int64(np.floor(x[k]))
        h = (h ^ np.uint64(c & 0xFFFFFFFFFFFF)) * np.uint64(1099511628211)
    h = (h ^ np.uint64(depth)) * np.uint64(1099511628211)
    s = np.int64(h & np.uint64(mask))
    for _ in range(vused.shape[0]):
        if vused[s] == 0:
            vused[s] = 1
            for k in range(d):
                vkeys[s, k] = np.int64(np.floor(x[k]))
            vkeys[s, d] = depth
            return True
        same = vkeys[s, d] == depth
        if same:
            for k in range(d):
                if vkeys[s, k] != np.int64(np.floor(x[k])):
                    same = False
                    break
        if same:
            return False
        s = (s + 1) & mask
    return True


def _visit_table(max_nodes: int, d: int) -> tuple[IntArray, Int8Array]:
    """An empty visited set for :func:`_visit` of a search of ``max_nodes`` states.

    ``(keys, used flags)`` of a power of two of slots, at least ``4 max_nodes``.
    """
    size = 1
    while size < 4 * max_nodes:
        size *= 2
    return np.empty((size, d + 1), np.int64), np.zeros(size, np.int8)


def _model_step(
    G: Store,
    x: FloatArray,
    k: int,
    offset: FloatArray,
    unit: FloatArray,
    xr: FloatArray,
) -> FloatArray:
    """``x + y_k - x_k`` (features), plus ``J_b (x - x_k)`` where the slopes are on.

    ``b = a_k``; the raw state goes into ``xr``.
    """
    X, Y = G.X, G.Y
    d = X.shape[1]
    x1 = np.empty(d)
    for t in range(d):
        x1[t] = x[t] + Y[k, t] - X[k, t]
    if G.slope_on[0] > 0.0:
        J = G.slope[G.act[k]]
        for t in range(d):
            s = 0.0
            for u in range(d):
                s += J[t, u] * (x[u] - X[k, u])
            x1[t] += s
    for t in range(d):
        xr[t] = x1[t] * unit[t] + offset[t]
    return x1


def _safe_rec(
    G: Store,
    H: Grid,
    R: float,
    x: FloatArray,
    depth: int,
    A: int,
    sets: tuple[FloatArray, FloatArray, float, float],
    scale: tuple[FloatArray, FloatArray],
    xr: FloatArray,
    vkeys: IntArray,
    vused: Int8Array,
    budget: IntArray,
    slack: float,
    sub: int,
) -> bool:
    """Whether some action sequence of ``depth`` steps from ``x`` avoids the unsafe set.

    ``slack`` is the sum of the squared error bounds ``(kappa * dist)^2`` of the path so far;
    ``sub`` the environment steps per decision (:func:`_unsafe_move`).
    """
    if depth == 0:
        return True
    budget[0] -= 1
    if budget[0] < 0:
        return True
    d = G.X.shape[1]
    for b in range(A):
        k, dist = _ck.nearest(G.X, H, x, b, R, -1)
        if k < 0:
            return True  # an action never tried near here: unknown, not known unsafe
        x1 = _model_step(G, x, k, scale[0], scale[1], xr)
        e = sets[3] * dist
        s1 = slack + e * e  # independent one-step errors add in quadrature
        if _unsafe_move(x, x1, xr, sub, scale, sets[0], sets[1], sets[2] + np.sqrt(s1)):
            continue
        if not _visit(vkeys, vused, x1, depth - 1, d):
            continue  # an equivalent state was (or is being) explored
        if _safe_rec(G, H, R, x1, depth - 1, A, sets, scale, xr, vkeys, vused, budget, s1, sub):
            return True
    return False


def shield(
    fb: FloatArray,
    ib: IntArray,
    bb: Int8Array,
    meta: IntArray,
    par: FloatArray,
    x: FloatArray,
    depth: int,
    balls: FloatArray,
    boxes: FloatArray,
    margin: float,
    offset: FloatArray,
    unit: FloatArray,
    out_safe: IntArray,
    max_nodes: int,
    kappa: float,
    only: int,
) -> None:
    """``out_safe[b] = 1`` unless action ``b`` at features ``x`` is known to be unsafe.

    Args:
        fb: The learner's float64 buffer (see :mod:`~spt_dgpq.learner.cpace.kernels.sweep`).
        ib: Its int64 buffer.
        bb: Its int8 buffer.
        meta: Its dimensions.
        par: The learner's parameters (``par[P_R]`` the neighbour radius, ``par[P_SUBSTEPS]``
            the environment steps per decision).
        x: Features ``(d,)``.
        depth: Steps of the look-ahead (``>= 1``).
        balls: Unsafe balls ``(nb, d + 1)``: centre, radius (raw units).
        boxes: Unsafe boxes ``(nx, 2 d)``: lower corner, upper corner (raw units).
        margin: The task's safety margin (raw units).
        offset: Features to raw states: ``raw = x * unit + offset``.
        unit: See ``offset``.
        out_safe: Output ``(A,)``, 1 (allowed) or 0 (shielded out).
        max_nodes: Expansion budget per action.
        kappa: Model error rate: a predicted state counts as unsafe within ``margin + kappa *
            sqrt(sum of dist^2)`` of the unsafe set, over the distances to the samples whose
            displacements led there (raw units per L1 feature unit; 0: the margin only).
        only: Test this action only (``out_safe`` of the others is left as it is); ``-1``:
            every action.
    """
    G, H = views(fb, ib, bb, meta)
    A = meta[M_A]
    d = G.X.shape[1]
    R = par[P_R]
    xr = np.empty(d)
    vkeys, vused = _visit_table(max_nodes, d)
    budget = np.empty(1, np.int64)
    sets = (balls, boxes, margin, kappa)
    scale = (offset, unit)
    sub = int(par[P_SUBSTEPS])
    for b in range(A):
        if only >= 0 and b != only:
            continue
        k, dist = _ck.nearest(G.X, H, x, b, R, -1)
        if k < 0:
            out_safe[b] = 1
            continue
        x1 = _model_step(G, x, k, offset, unit, xr)
        vused[:] = 0
        budget[0] = max_nodes
        if _unsafe_move(x, x1, xr, sub, scale, balls, boxes, margin + kappa * dist):
            out_safe[b] = 0
        elif _safe_rec(
            G,
            H,
            R,
            x1,
            depth - 1,
            A,
            sets,
            scale,
            xr,
            vkeys,
            vused,
            budget,
            (kappa * dist) ** 2,
            sub,
        ):
            out_safe[b] = 1
        else:
            out_safe[b] = 0


def error_rates(
    fb: FloatArray,
    ib: IntArray,
    bb: Int8Array,
    meta: IntArray,
    par: FloatArray,
    n: int,
    stride: int,
    unit: FloatArray,
    out: FloatArray,
) -> None:
    """Leave-one-out error rates of the one-step model on samples ``0, stride, 2 stride, ..``.

    For sample ``j`` (action ``a_j``) the model predicts the displacement of the nearest
    *other* stored sample ``k`` of ``a_j`` within the neighbour radius (plus the slope term
    where the slopes are on, as :func:`_model_step`); ``out[m]`` (for
    ``j = m * stride``) is the raw L2 norm of the prediction error over the L1 feature
    distance ``d(x_j, x_k)``, NaN where there is no such ``k``, where ``x_k = x_j`` or where
    either sample ended abnormally (no dynamics step).

    Args:
        fb: The learner's float64 buffer.
        ib: Its int64 buffer.
        bb: Its int8 buffer.
        meta: Its dimensions.
        par: The learner's parameters (``par[P_R]`` the neighbour radius, ``par[P_SUBSTEPS]``
            the environment steps per decision).
        n: Stored samples.
        stride: Every ``stride``-th sample is measured.
        unit: State units per feature unit ``(d,)``.
        out: Output ``(ceil(n / stride),)``.
    """
    G, H = views(fb, ib, bb, meta)
    X, Y, act, done = G.X, G.Y, G.act, G.done
    d = X.shape[1]
    R = par[P_R]
    on = G.slope_on[0] > 0.0
    for m in range(out.shape[0]):
        out[m] = np.nan
        j = m * stride
        if j >= n or done[j] == 3:
            continue
        k, dist = _ck.nearest(X, H, X[j], act[j], R, j)
        if k < 0 or dist <= 0.0 or done[k] == 3:
            continue
        s = 0.0
        for t in range(d):
            step = Y[k, t] - X[k, t]
            if on:
                for u in range(d):
                    step += G.slope[act[k], t, u] * (X[j, u] - X[k, u])
            e = ((Y[j, t] - X[j, t]) - step) * unit[t]
            s += e * e
        out[m] = np.sqrt(s) / dist


def gram_sums(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, n: int, out: FloatArray
) -> None:
    """Per-action moments of the slope fit over samples ``0..n-1`` (not those ended abnormally).

    ``out[b]`` ``(d + 1, 2 d + 1)``: row ``t < d`` holds the centred sums ``sum (x_t - m_t)
    (x - m)`` and ``sum (x_t - m_t) (D - M)`` (columns ``0..d-1``, ``d..2d-1``; ``D = y - x``,
    ``m`` and ``M`` the action's means of ``x`` and ``D``); row ``d`` holds ``m``, ``M`` and
    the count (column ``2 d``). Two passes in the sample order: the same bits on every run,
    and no cancellation of large uncentred sums.
    """
    G, _ = views(fb, ib, bb, meta)
    X, Y, act, done = G.X, G.Y, G.act, G.done
    d = X.shape[1]
    out[:] = 0.0
    for j in range(n):
        if done[j] == 3:
            continue
        o = out[act[j]]
        for u in range(d):
            o[d, u] += X[j, u]
            o[d, d + u] += Y[j, u] - X[j, u]
        o[d, 2 * d] += 1.0
    for b in range(out.shape[0]):
        c = out[b, d, 2 * d]
        if c > 0.0:
            for u in range(2 * d):
                out[b, d, u] /= c
    for j in range(n):
        if done[j] == 3:
            continue
        o = out[act[j]]
        for t in range(d):
            xt = X[j, t] - o[d, t]
            for u in range(d):
                o[t, u] += xt * (X[j, u] - o[d, u])
                o[t, d + u] += xt * ((Y[j, u] - X[j, u]) - o[d, d + u])


#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner.cpace.kernels.values.INLINE`).
INLINE = ("_sdist", "_unsafe_raw", "_visit", "_visit_table", "_model_step")

#: The uncompiled functions, by name.
PYTHON = compile_kernels(globals(), inline=INLINE, entry=("shield", "error_rates", "gram_sums"))
