"""Compiled inner loops of :class:`~spt_dgpq.learner.cpace.SPTCPace` (numba, Python fallback).

The learner keeps every stored transition ``j = (x_j, a_j, r_j, y_j, done_j)`` (features
``x_j``, successor features ``y_j``, normalised reward ``r_j = r / r_max``) and maintains the
optimistic Lipschitz fixed point of C-PACE (Pazis & Parr 2013) with ``k = 1`` neighbour::

    q_j = r_j + gamma * max_b min(cap(y_j), mcap_b(y_j), q_{nn(j, b)} + L d(y_j, x_{nn(j, b)}))

(``q_j = r_j`` when the transition terminated), where ``nn(j, b)`` is the stored sample of
action ``b`` nearest (L1) to ``y_j`` within the neighbour radius ``R`` (none: only the caps
apply), ``cap(y) = gamma^(h(y) - 1)`` with ``h(y)`` the fewest steps to the target's boxes at
the largest per-step change seen, and ``mcap_b(y) = gamma^h(y + y_k - x_k)`` (``k =
nn(j, b)``: the one-step model of the nearest sample, "directed optimism"). A pessimistic
value ``ql_j`` uses ``max_b ql_{nn(j, b)} - L_lo d(.)`` floored at 0 (a collision is
``collision_value``). Every backup is a contraction (factor ``gamma``), so the fixed point is
unique; prioritised sweeping keeps it up to date: when a value moves by more than ``tol`` the
samples whose successors point at it (reverse edges) are queued (FIFO), at most
``max_work`` backups per call.

Storage (the flat buffers, the arrays ``G`` and the hash grid ``H``):
:mod:`~spt_dgpq.learner._cpace_grid`.

``par = [gamma, L, L_lo, collision_value, tol, model_cap (0/1), L_c (0: no collision
cones), R, sample_deploy (0/1)]``.

Without numba (or with ``SPT_DGPQ_NUMBA=0``, the convention of
:mod:`~spt_dgpq.learner._kernels`) the same functions run as plain Python (slow; the hash
arithmetic wraps around in ``uint64`` as in compiled code, its overflow warnings silenced);
:data:`PYTHON` holds the uncompiled functions, which the tests compare with the compiled ones
bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import wraps
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.learner._cpace_grid import (
    BIG,
    NEG,
    Int8Array,
    _cell,
    _grid_add,
    _grid_rebuild,
    _nearest,
    _slot,
    layout,
    nearest,
    views,
    views_py,
)
from spt_dgpq.learner._kernels import NUMBA_ENABLED, njit_kernel

__all__ = [
    "BIG",
    "NEG",
    "NUMBA_ENABLED",
    "PYTHON",
    "Int8Array",
    "argmax_tie",
    "cap_value",
    "layout",
    "nearest",
    "step_add",
    "step_add_raw",
    "step_drain",
    "step_query",
    "step_rebuild_grid",
    "step_refresh",
    "step_requeue_all",
    "views",
    "views_py",
]


# ---------------------------------------------------------------------------- caps
def _h_steps(y: FloatArray, d: int, tlo: FloatArray, thi: FloatArray, umax: FloatArray) -> float:
    """Fewest steps from ``y`` to a target box: ``min_m max_k gap_k / umax_k``."""
    best = BIG
    for m in range(tlo.shape[0]):
        h = 0.0
        for k in range(d):
            g = 0.0
            if y[k] < tlo[m, k]:
                g = tlo[m, k] - y[k]
            elif y[k] > thi[m, k]:
                g = y[k] - thi[m, k]
            if g > 0.0:
                t = g / umax[k]
                if t > h:
                    h = t
        if h < best:
            best = h
    return best


def cap_value(
    y: FloatArray, d: int, tlo: FloatArray, thi: FloatArray, umax: FloatArray, gamma: float
) -> float:
    """Optimistic cap of ``V(y)``: ``gamma^(h(y) - 1)``, 1 within one step of the target.

    Reaching takes at least ``h`` steps and the reward 1 comes with the step that enters.
    """
    h = _h_steps(y, d, tlo, thi, umax)
    if h <= 1.0:
        return 1.0
    out: float = gamma ** (h - 1.0)
    return out


def _cap_q(
    ya: FloatArray,
    k: int,
    X: FloatArray,
    Y: FloatArray,
    d: int,
    tlo: FloatArray,
    thi: FloatArray,
    umax: FloatArray,
    gamma: float,
    buf: FloatArray,
) -> float:
    """Cap of ``Q(y, b)`` from the model ``y' = y + (y_k - x_k)``: ``gamma^h(y')``."""
    for t in range(d):
        buf[t] = ya[t] + Y[k, t] - X[k, t]
    h = _h_steps(buf, d, tlo, thi, umax)
    if h <= 0.0:
        return 1.0
    if h <= 1.0:
        return gamma
    out: float = gamma**h
    return out


# ---------------------------------------------------------------------------- values
# The hot functions take explicit arrays: passing the tuple G through a non-inlined call
# costs a reference-count update per array per call.
def _qopt(
    X: FloatArray,
    Y: FloatArray,
    q: FloatArray,
    cap: FloatArray,
    nn: IntArray,
    dd: FloatArray,
    ncd: FloatArray,
    tlo: FloatArray,
    thi: FloatArray,
    umax: FloatArray,
    buf: FloatArray,
    par: FloatArray,
    j: int,
    b: int,
) -> float:
    """Optimistic ``Q(y_j, b)``: the smallest of the caps and the Lipschitz bound."""
    c = cap[j]
    if par[6] > 0.0:
        cc = par[6] * ncd[j, b]
        if cc < c:
            c = cc
    k = nn[j, b]
    if k < 0:
        out: float = c
        return out
    v = q[k] + par[1] * dd[j, b]
    if par[5] > 0.0:
        cm = _cap_q(Y[j], k, X, Y, X.shape[1], tlo, thi, umax, par[0], buf)
        if cm < c:
            c = cm
    return v if v < c else c  # type: ignore[no-any-return]


def _backup(
    X: FloatArray,
    Y: FloatArray,
    rew: FloatArray,
    done: Int8Array,
    cap: FloatArray,
    q: FloatArray,
    ql: FloatArray,
    nn: IntArray,
    dd: FloatArray,
    ncd: FloatArray,
    tlo: FloatArray,
    thi: FloatArray,
    umax: FloatArray,
    buf: FloatArray,
    par: FloatArray,
    j: int,
    A: int,
) -> tuple[float, float]:
    """New ``(q_j, ql_j)`` from the current values of ``y_j``'s neighbours."""
    dj = done[j]
    if dj != 0:
        if dj == 2:
            return rew[j], par[3]
        return rew[j], rew[j]
    V = NEG
    VL = 0.0  # nothing known: no better than a timeout (value ~ 0)
    for b in range(A):
        v = _qopt(X, Y, q, cap, nn, dd, ncd, tlo, thi, umax, buf, par, j, b)
        if v > V:
            V = v
        k = nn[j, b]
        if k >= 0:
            vl = ql[k] - par[2] * dd[j, b]
            if vl > VL:
                VL = vl
    return rew[j] + par[0] * V, rew[j] + par[0] * VL


def _backup_g(G: tuple[Any, ...], par: FloatArray, j: int, A: int) -> tuple[float, float]:
    """:func:`_backup` of sample ``j`` on the arrays ``G``."""
    return _backup(G[0], G[1], G[3], G[4], G[5], G[6], G[7], G[8], G[9], G[20], G[16], G[17],
                   G[18], G[19], par, j, A)  # fmt: skip


def _qopt_g(G: tuple[Any, ...], par: FloatArray, j: int, b: int) -> float:
    """:func:`_qopt` of sample ``j`` and action ``b`` on the arrays ``G``."""
    return _qopt(G[0], G[1], G[6], G[5], G[8], G[9], G[20], G[16], G[17], G[18], G[19], par,
                 j, b)  # fmt: skip


def _unlink(nn: IntArray, head: IntArray, enext: IntArray, eprev: IntArray, e: int, A: int) -> None:
    """Remove reverse edge ``e`` from its target's list."""
    j = e // A
    t = nn[j, e - j * A]
    if t < 0:
        return
    p = eprev[e]
    n = enext[e]
    if p >= 0:
        enext[p] = n
    else:
        head[t] = n
    if n >= 0:
        eprev[n] = p
    enext[e] = -1
    eprev[e] = -1


def _link(head: IntArray, enext: IntArray, eprev: IntArray, e: int, t: int) -> None:
    """Prepend reverse edge ``e`` to the list of sample ``t``."""
    n = head[t]
    enext[e] = n
    eprev[e] = -1
    if n >= 0:
        eprev[n] = e
    head[t] = e


def _push(queue: IntArray, inq: Int8Array, qs: IntArray, j: int) -> None:
    """Queue sample ``j`` (FIFO) unless it is queued already."""
    if inq[j]:
        return
    inq[j] = 1
    t = qs[1]
    queue[t] = j
    t += 1
    if t == queue.shape[0]:
        t = 0
    qs[1] = t
    qs[2] += 1


def _propagate(
    X: FloatArray,
    Y: FloatArray,
    rew: FloatArray,
    done: Int8Array,
    cap: FloatArray,
    q: FloatArray,
    ql: FloatArray,
    nn: IntArray,
    dd: FloatArray,
    ncd: FloatArray,
    head: IntArray,
    enext: IntArray,
    queue: IntArray,
    inq: Int8Array,
    qs: IntArray,
    tlo: FloatArray,
    thi: FloatArray,
    umax: FloatArray,
    buf: FloatArray,
    par: FloatArray,
    A: int,
    max_work: int,
) -> int:
    """Prioritised sweeping: back up queued samples (FIFO), at most ``max_work``.

    When a value moves by more than ``tol``, its predecessors (reverse edges) are queued.
    Returns the number of backups done.
    """
    tol = par[4]
    work = 0
    while qs[2] > 0 and work < max_work:
        h = qs[0]
        j = queue[h]
        h += 1
        if h == queue.shape[0]:
            h = 0
        qs[0] = h
        qs[2] -= 1
        inq[j] = 0
        nq, nql = _backup(X, Y, rew, done, cap, q, ql, nn, dd, ncd, tlo, thi, umax, buf, par,
                          j, A)  # fmt: skip
        work += 1
        changed = abs(nq - q[j]) > tol or abs(nql - ql[j]) > tol
        q[j] = nq
        ql[j] = nql
        if changed:
            e = head[j]
            while e >= 0:
                _push(queue, inq, qs, e // A)
                e = enext[e]
    return work


def _propagate_g(G: tuple[Any, ...], par: FloatArray, A: int, max_work: int) -> int:
    """:func:`_propagate` on the arrays ``G``."""
    return _propagate(G[0], G[1], G[3], G[4], G[5], G[6], G[7], G[8], G[9], G[20], G[10],
                      G[11], G[13], G[14], G[15], G[16], G[17], G[18], G[19], par, A,
                      max_work)  # fmt: skip


# ---------------------------------------------------------------------------- insertion
def _store(
    G: tuple[Any, ...],
    par: FloatArray,
    i: int,
    x: FloatArray,
    a: int,
    r: float,
    y: FloatArray,
    dn: int,
    A: int,
) -> None:
    """Write sample ``i``'s fields, no neighbours yet, its cap, ``q = 1`` and ``ql = 0``."""
    X, Y, act, rew, done, cap, q, ql, nn, dd = (
        G[0],
        G[1],
        G[2],
        G[3],
        G[4],
        G[5],
        G[6],
        G[7],
        G[8],
        G[9],
    )
    head, enext, eprev, ncd = G[10], G[11], G[12], G[20]
    d = X.shape[1]
    for k in range(d):
        X[i, k] = x[k]
        Y[i, k] = y[k]
    act[i] = a
    rew[i] = r
    done[i] = dn
    head[i] = -1
    for b in range(A):
        nn[i, b] = -1
        dd[i, b] = BIG
        ncd[i, b] = BIG
        enext[i * A + b] = -1
        eprev[i * A + b] = -1
    cap[i] = cap_value(y, d, G[16], G[17], G[18], par[0])
    q[i] = 1.0
    ql[i] = 0.0


def _forward(G: tuple[Any, ...], H: tuple[Any, ...], par: FloatArray, i: int, A: int) -> None:
    """Link the bootstrapping successor ``y_i`` to its nearest sample of every action.

    Sample ``i`` itself is a candidate; also records ``y_i``'s distances to the stored
    collisions and puts ``y_i`` into the grid.
    """
    X, Y, act, nn, dd, ncd, coll, ncoll = G[0], G[1], G[2], G[8], G[9], G[20], G[21], G[22]
    y = Y[i]
    d = X.shape[1]
    for b in range(A):
        k, dist = _nearest(X, H[0], H[1], H[2], H[3], H[5], H[6], y, b, par[7], -1)
        if k >= 0:
            nn[i, b] = k
            dd[i, b] = dist
            _link(G[10], G[11], G[12], i * A + b, k)
    for t in range(ncoll[0]):
        c = coll[t]
        dist = 0.0
        for k in range(d):
            dist += abs(X[c, k] - y[k])
        if dist < ncd[i, act[c]]:
            ncd[i, act[c]] = dist
    _grid_add(H, H[4], i, y, A, d, 1.0 / par[7])


def _collision(G: tuple[Any, ...], par: FloatArray, i: int, a: int) -> None:
    """Record collision sample ``i``; with collision cones, tighten earlier successors'."""
    X, Y, done, ncd, coll, ncoll = G[0], G[1], G[4], G[20], G[21], G[22]
    coll[ncoll[0]] = i
    ncoll[0] += 1
    if par[6] <= 0.0:
        return
    d = X.shape[1]
    for j in range(i):
        if done[j] != 0:
            continue
        dist = 0.0
        for k in range(d):
            dist += abs(Y[j, k] - X[i, k])
        if dist < ncd[j, a]:
            ncd[j, a] = dist
            _push(G[13], G[14], G[15], j)


def _reverse(G: tuple[Any, ...], H: tuple[Any, ...], par: FloatArray, i: int, A: int) -> None:
    """Successors within ``R`` of ``x_i`` whose nearest action-``a_i`` sample is now ``i``."""
    X, Y, act, nn, dd = G[0], G[1], G[2], G[8], G[9]
    hkeys, hused, hfirst, nextY, offs, key = H[0], H[1], H[2], H[4], H[5], H[6]
    x = X[i]
    a = act[i]
    R = par[7]
    inv = 1.0 / R
    d = X.shape[1]
    for m in range(offs.shape[0]):
        for k in range(d):
            key[k] = _cell(x, k, inv) + offs[m, k]
        key[d] = A
        s, found = _slot(hkeys, hused, key, d + 1)
        if not found:
            continue
        j = hfirst[s]
        while j >= 0:
            if j != i:
                dist = 0.0
                for k in range(d):
                    dist += abs(Y[j, k] - x[k])
                if dist <= R and dist < dd[j, a]:
                    e = j * A + a
                    _unlink(nn, G[10], G[11], G[12], e, A)
                    nn[j, a] = i
                    dd[j, a] = dist
                    _link(G[10], G[11], G[12], e, i)
                    _push(G[13], G[14], G[15], j)
            j = nextY[j]


def _add_sample(
    G: tuple[Any, ...],
    H: tuple[Any, ...],
    par: FloatArray,
    i: int,
    x: FloatArray,
    a: int,
    r: float,
    y: FloatArray,
    dn: int,
    A: int,
    max_work: int,
) -> int:
    """Store sample ``i``, update the neighbour graph, sweep; returns the backups done."""
    _store(G, par, i, x, a, r, y, dn, A)
    _grid_add(H, H[3], i, x, a, G[0].shape[1], 1.0 / par[7])
    if dn == 0:
        _forward(G, H, par, i, A)
    if dn == 2:
        _collision(G, par, i, a)
    nq, nql = _backup_g(G, par, i, A)  # its own values first: predecessors see final ones
    G[6][i] = nq
    G[7][i] = nql
    _reverse(G, H, par, i, A)
    _push(G[13], G[14], G[15], i)
    return _propagate_g(G, par, A, max_work)


def _query(
    G: tuple[Any, ...],
    H: tuple[Any, ...],
    par: FloatArray,
    x: FloatArray,
    A: int,
    out_q: FloatArray,
    out_ql: FloatArray,
    out_d: FloatArray,
    out_dc: FloatArray,
) -> None:
    """Optimistic and pessimistic ``Q(x, b)`` of every action at features ``x``.

    Also the distance to the nearest sample of ``b`` (``out_d``) and to the nearest stored
    collision of ``b`` (``out_dc``).
    """
    X, act, q, ql, coll, ncoll = G[0], G[2], G[6], G[7], G[21], G[22]
    d = X.shape[1]
    capx = cap_value(x, d, G[16], G[17], G[18], par[0])
    for b in range(A):
        out_dc[b] = BIG
    for t in range(ncoll[0]):
        c = coll[t]
        dist = 0.0
        for k in range(d):
            dist += abs(X[c, k] - x[k])
        if dist < out_dc[act[c]]:
            out_dc[act[c]] = dist
    for b in range(A):
        best, bd = _nearest(X, H[0], H[1], H[2], H[3], H[5], H[6], x, b, par[7], -1)
        out_d[b] = bd
        out_ql[b] = NEG
        c = capx
        if par[6] > 0.0 and par[6] * out_dc[b] < c:
            c = par[6] * out_dc[b]
        if best < 0:
            out_q[b] = c
            continue
        if par[5] > 0.0:
            cm = _cap_q(x, best, X, G[1], d, G[16], G[17], G[18], par[0], G[19])
            if cm < c:
                c = cm
        v = q[best] + par[1] * bd
        out_q[b] = v if v < c else c
        if par[8] > 0.0:  # deploy on the sample values (no optimism bonus)
            out_ql[b] = q[best] - par[2] * bd
        else:
            out_ql[b] = ql[best] - par[2] * bd


# ---------------------------------------------------------------------------- entry points
def step_add(
    fb: FloatArray,
    ib: IntArray,
    bb: Int8Array,
    meta: IntArray,
    par: FloatArray,
    i: int,
    x: FloatArray,
    a: int,
    r: float,
    y: FloatArray,
    dn: int,
    max_work: int,
    out_q: FloatArray,
) -> int:
    """Add sample ``i`` (features), sweep; ``out_q`` = optimistic ``Q(y, .)`` if it bootstraps.

    Returns the number of backups done.
    """
    G, H = views(fb, ib, bb, meta)
    A = meta[2]
    work = _add_sample(G, H, par, i, x, a, r, y, dn, A, max_work)
    if dn == 0:
        for b in range(A):
            out_q[b] = _qopt_g(G, par, i, b)
    return work


def step_add_raw(
    fb: FloatArray,
    ib: IntArray,
    bb: Int8Array,
    meta: IntArray,
    par: FloatArray,
    i: int,
    s: FloatArray,
    a: int,
    r: float,
    s2: FloatArray,
    dn: int,
    max_work: int,
    out_q: FloatArray,
    offset: FloatArray,
    inv_unit: FloatArray,
    umax_seen: FloatArray,
    xb: FloatArray,
    yb: FloatArray,
) -> int:
    """:func:`step_add` from raw observations ``s, s2`` (their first ``d`` components).

    Also widens ``umax_seen`` (largest per-step change per feature) unless the step ended in
    a collision or another abnormal end.
    """
    d = xb.shape[0]
    for k in range(d):
        xb[k] = (s[k] - offset[k]) * inv_unit[k]
        yb[k] = (s2[k] - offset[k]) * inv_unit[k]
        if dn == 0 or dn == 1:
            c = abs(yb[k] - xb[k])
            if c > umax_seen[k]:
                umax_seen[k] = c
    return step_add(fb, ib, bb, meta, par, i, xb, a, r, yb, dn, max_work, out_q)


def step_query(
    fb: FloatArray,
    ib: IntArray,
    bb: Int8Array,
    meta: IntArray,
    par: FloatArray,
    x: FloatArray,
    out_q: FloatArray,
    out_ql: FloatArray,
    out_d: FloatArray,
    out_dc: FloatArray,
) -> None:
    """Values of every action at features ``x`` (see ``_query``)."""
    G, H = views(fb, ib, bb, meta)
    _query(G, H, par, x, meta[2], out_q, out_ql, out_d, out_dc)


def step_rebuild_grid(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, par: FloatArray, n: int
) -> None:
    """Rebuild the hash grid of samples ``0..n-1`` (after a reallocation)."""
    G, H = views(fb, ib, bb, meta)
    _grid_rebuild(G, H, par, n, meta[2])


def step_refresh(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, par: FloatArray, n: int
) -> int:
    """New caps after ``umax`` grew: queue every sample whose cap moved by more than ``tol``.

    The budgeted sweeps of the following steps restore the fixed point. Returns the number
    queued.
    """
    G, _ = views(fb, ib, bb, meta)
    Y, done, cap = G[1], G[4], G[5]
    d = Y.shape[1]
    m = 0
    for j in range(n):
        if done[j] != 0:
            continue
        c = cap_value(Y[j], d, G[16], G[17], G[18], par[0])
        if abs(c - cap[j]) > par[4]:
            cap[j] = c
            _push(G[13], G[14], G[15], j)
            m += 1
    return m


def step_requeue_all(fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, n: int) -> None:
    """Queue every stored sample ``0..n-1`` (in index order) that is not queued yet."""
    G, _ = views(fb, ib, bb, meta)
    for j in range(n):
        _push(G[13], G[14], G[15], j)


def step_drain(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, par: FloatArray, max_work: int
) -> int:
    """Run up to ``max_work`` queued backups (at an episode end); returns the number done."""
    G, _ = views(fb, ib, bb, meta)
    return _propagate_g(G, par, meta[2], max_work)


def argmax_tie(q: FloatArray, u: float) -> int:
    """Greedy action; ties (within 1e-12) broken by ``u`` in ``[0, 1)`` (uniformly)."""
    best = q[0]
    for b in range(1, q.shape[0]):
        if q[b] > best:
            best = q[b]
    cnt = 0
    for b in range(q.shape[0]):
        if q[b] >= best - 1e-12:
            cnt += 1
    pick = int(u * cnt)
    for b in range(q.shape[0]):
        if q[b] >= best - 1e-12:
            if pick == 0:
                return b
            pick -= 1
    return 0


# ---------------------------------------------------------------------------- compilation
#: The uncompiled functions, by name (the tests run them against the compiled ones).
PYTHON: dict[str, Callable[..., Any]] = {
    name: fn
    for name, fn in list(globals().items())
    if callable(fn) and getattr(fn, "__module__", None) == __name__ and name != "wraps"
}

_ENTRY = ("step_add", "step_add_raw", "step_query", "step_rebuild_grid", "step_refresh",
          "step_requeue_all", "step_drain", "argmax_tie")  # fmt: skip


def _quiet(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Run a Python-fallback entry point with uint64 overflow warnings silenced."""

    @wraps(fn)
    def run(*args: Any) -> Any:
        with np.errstate(over="ignore"):
            return fn(*args)

    return run


if NUMBA_ENABLED:  # compile: globals are looked up when a kernel is first compiled
    for _name, _fn in PYTHON.items():
        globals()[_name] = njit_kernel(_fn)
else:  # pragma: no cover - the numba-free install
    for _name in _ENTRY:
        globals()[_name] = _quiet(PYTHON[_name])
