"""Compiled inner loops of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace` (numba, Python fallback).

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

Storage (the flat buffers, the named arrays ``G`` and the hash grid ``H``, the slots of
``par`` and ``meta``): :mod:`~spt_dgpq.learner.cpace.kernels.grid`. ``par`` holds ``gamma``
(``P_GAMMA``), ``L`` (``P_L``), ``L_lo`` (``P_L_LO``), ``collision_value``
(``P_COLLISION_VALUE``), ``tol`` (``P_TOL``), ``model_cap`` 0/1 (``P_MODEL_CAP``), ``L_c``
(``P_L_C``, 0: no collision cones), ``R`` (``P_R``), ``deploy="sample"`` 0/1
(``P_SAMPLE_DEPLOY``) and ``merge_radius`` (``P_MERGE_RADIUS``).

Without numba (or with ``SPT_DGPQ_NUMBA=0``, the convention of
:mod:`~spt_dgpq.learner.dgpq.kernels`) the same functions run as plain Python (slow; the hash
arithmetic wraps around in ``uint64`` as in compiled code, its overflow warnings silenced);
:data:`PYTHON` holds the uncompiled functions, which the tests compare with the compiled ones
bit for bit.
"""

from __future__ import annotations

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import NUMBA_ENABLED, compile_kernels
from spt_dgpq.learner.cpace.kernels.cells import nearest
from spt_dgpq.learner.cpace.kernels.grid import (
    BIG,
    M_A,
    MOVES_PER_STEP,
    NEG,
    P_GAMMA,
    P_L,
    P_L_C,
    P_L_LO,
    P_MERGE_RADIUS,
    P_MODEL_CAP,
    P_R,
    P_SAMPLE_DEPLOY,
    P_TOL,
    Grid,
    Int8Array,
    Store,
    _band_add,
    _grid_add_x,
    _grid_rebuild,
    band,
    layout,
    views,
    views_py,
)
from spt_dgpq.learner.cpace.kernels.reverse import _reverse
from spt_dgpq.learner.cpace.kernels.values import (
    _backup_g,
    _cap_q,
    _link,
    _model_cap,
    _propagate_g,
    _push,
    _qopt_g,
    cap_value,
)

__all__ = [
    "BIG",
    "MOVES_PER_STEP",
    "NEG",
    "NUMBA_ENABLED",
    "PYTHON",
    "Int8Array",
    "argmax_tie",
    "cap_value",
    "layout",
    "lent_lower",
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


# ---------------------------------------------------------------------------- insertion
def _store(
    G: Store,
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
    X, Y, act, rew, done, cap, q, ql = G.X, G.Y, G.act, G.rew, G.done, G.cap, G.q, G.ql
    nn, dd, head, enext, eprev, ncd = G.nn, G.dd, G.head, G.enext, G.eprev, G.ncd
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
        G.mcq[i, b] = BIG
        enext[i * A + b] = -1
        eprev[i * A + b] = -1
    cap[i] = cap_value(y, d, G.tlo, G.thi, G.umax, par[P_GAMMA])
    q[i] = 1.0
    ql[i] = 0.0


def _forward(G: Store, H: Grid, par: FloatArray, i: int, A: int) -> None:
    """Link the bootstrapping successor ``y_i`` to its nearest sample of every action.

    Sample ``i`` itself is a candidate; also records ``y_i``'s distances to the stored
    collisions and puts ``y_i`` into the band list of every action.
    """
    X, Y, act, nn, dd, ncd, coll, ncoll = G.X, G.Y, G.act, G.nn, G.dd, G.ncd, G.coll, G.ncoll
    y = Y[i]
    d = X.shape[1]
    R = par[P_R]
    for b in range(A):
        k, dist = nearest(X, H, y, b, R, -1)
        if k >= 0:
            nn[i, b] = k
            dd[i, b] = dist
            _link(G.head, G.enext, G.eprev, i * A + b, k)
            _model_cap(G, par, i, b)
    for t in range(ncoll[0]):
        c = coll[t]
        dist = 0.0
        for k in range(d):
            dist += abs(X[c, k] - y[k])
        if dist < ncd[i, act[c]]:
            ncd[i, act[c]] = dist
    for b in range(A):
        if dd[i, b] > 0.0:  # at distance 0 no later sample is closer: the edge never switches
            _band_add(H, i * A + b, y, b, band(dd[i, b], R, H.nextX.shape[0]), d, R)


def _collision(G: Store, par: FloatArray, i: int, a: int) -> None:
    """Record collision sample ``i``; with collision cones, tighten earlier successors'."""
    X, Y, done, ncd, coll, ncoll = G.X, G.Y, G.done, G.ncd, G.coll, G.ncoll
    coll[ncoll[0]] = i
    ncoll[0] += 1
    if par[P_L_C] <= 0.0:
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
            _push(G.queue, G.inq, G.qstate, j)


def _add_sample(
    G: Store,
    H: Grid,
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
    _grid_add_x(H, i, x, a, G.X.shape[1], par[P_R])
    if dn == 0:
        _forward(G, H, par, i, A)
    if dn == 2:
        _collision(G, par, i, a)
    nq, nql = _backup_g(G, par, i, A)  # its own values first: predecessors see final ones
    G.q[i] = nq
    G.ql[i] = nql
    _reverse(G, H, par, i, A)
    _push(G.queue, G.inq, G.qstate, i)
    return _propagate_g(G, par, A, max_work)


def lent_lower(G: Store, par: FloatArray, k: int, dist: float) -> float:
    """The pessimistic value stored sample ``k`` lends a point ``dist`` away (L1 features).

    ``ql_k - L_lo dist``, or ``q_k - L_lo dist`` with ``deploy="sample"`` (no optimism bonus).
    """
    v = G.q[k] if par[P_SAMPLE_DEPLOY] > 0.0 else G.ql[k]
    return float(v - par[P_L_LO] * dist)


def _query(
    G: Store,
    H: Grid,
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
    X, act, q, coll, ncoll = G.X, G.act, G.q, G.coll, G.ncoll
    d = X.shape[1]
    capx = cap_value(x, d, G.tlo, G.thi, G.umax, par[P_GAMMA])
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
        best, bd = nearest(X, H, x, b, par[P_R], -1)
        out_d[b] = bd
        out_ql[b] = NEG
        c = capx
        if par[P_L_C] > 0.0 and par[P_L_C] * out_dc[b] < c:
            c = par[P_L_C] * out_dc[b]
        if best < 0:
            out_q[b] = c
            continue
        if par[P_MODEL_CAP] > 0.0:
            cm = _cap_q(x, best, X, G.Y, d, G.tlo, G.thi, G.umax, par[P_GAMMA], G.buf)
            if cm < c:
                c = cm
        v = q[best] + par[P_L] * bd
        out_q[b] = v if v < c else c
        out_ql[b] = lent_lower(G, par, best, bd)


# ---------------------------------------------------------------------------- entry points
def _duplicate(
    G: Store,
    H: Grid,
    par: FloatArray,
    x: FloatArray,
    a: int,
    y: FloatArray,
    dn: int,
) -> bool:
    """Whether a stored sample of action ``a`` makes ``(x, a, y, dn)`` redundant.

    Its state within ``merge_radius`` of ``x`` (L1), the same ending ``dn``, and its
    displacement within ``merge_radius`` of ``y - x``.
    """
    X, Y, done = G.X, G.Y, G.done
    k, dist = nearest(X, H, x, a, par[P_R], -1)
    if k < 0 or dist > par[P_MERGE_RADIUS] or done[k] != dn:
        return False
    e = 0.0
    for t in range(X.shape[1]):
        e += abs((y[t] - x[t]) - (Y[k, t] - X[k, t]))
    return e <= par[P_MERGE_RADIUS]  # type: ignore[no-any-return]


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
    stored: IntArray,
) -> int:
    """Add sample ``i`` (features), sweep; ``out_q`` = optimistic ``Q(y, .)`` if it bootstraps.

    A redundant transition (:func:`_duplicate`, with ``merge_radius > 0``) is not stored
    (``stored[0] = 0``, else 1); the sweep runs either way. Returns the number of backups done.
    """
    G, H = views(fb, ib, bb, meta)
    A = meta[M_A]
    if par[P_MERGE_RADIUS] > 0.0 and _duplicate(G, H, par, x, a, y, dn):
        stored[0] = 0
        work = _propagate_g(G, par, A, max_work)
        if dn == 0:
            scratch = np.empty((3, A))
            _query(G, H, par, y, A, out_q, scratch[0], scratch[1], scratch[2])
        return work
    stored[0] = 1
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
    stored: IntArray,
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
    return step_add(fb, ib, bb, meta, par, i, xb, a, r, yb, dn, max_work, out_q, stored)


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
    _query(G, H, par, x, meta[M_A], out_q, out_ql, out_d, out_dc)


def step_rebuild_grid(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, par: FloatArray, n: int
) -> None:
    """Rebuild the hash grid and the model caps of samples ``0..n-1`` (after a reallocation)."""
    G, H = views(fb, ib, bb, meta)
    _grid_rebuild(G, H, par, n, meta[M_A])
    for j in range(n):
        for b in range(meta[M_A]):
            _model_cap(G, par, j, b)


def step_refresh(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, par: FloatArray, n: int
) -> int:
    """New caps after ``umax`` grew: queue every sample whose cap moved by more than ``tol``.

    The budgeted sweeps of the following steps restore the fixed point. Returns the number
    queued.
    """
    G, _ = views(fb, ib, bb, meta)
    Y, done, cap = G.Y, G.done, G.cap
    d = Y.shape[1]
    m = 0
    for j in range(n):
        if done[j] != 0:
            continue
        c = cap_value(Y[j], d, G.tlo, G.thi, G.umax, par[P_GAMMA])
        if abs(c - cap[j]) > par[P_TOL]:
            cap[j] = c
            _push(G.queue, G.inq, G.qstate, j)
            m += 1
    for j in range(n):  # the model caps follow umax exactly (they are recomputed, not queued)
        for b in range(meta[M_A]):
            _model_cap(G, par, j, b)
    return m


def step_requeue_all(fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, n: int) -> None:
    """Queue every stored sample ``0..n-1`` (in index order) that is not queued yet."""
    G, _ = views(fb, ib, bb, meta)
    for j in range(n):
        _push(G.queue, G.inq, G.qstate, j)


def step_drain(
    fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray, par: FloatArray, max_work: int
) -> int:
    """Run up to ``max_work`` queued backups (at an episode end); returns the number done."""
    G, _ = views(fb, ib, bb, meta)
    return _propagate_g(G, par, meta[M_A], max_work)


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
#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner.cpace.kernels.values.INLINE`): the per-step functions take the tuples
#: ``G`` and ``H``.
INLINE = (
    "_store",
    "_forward",
    "_collision",
    "_add_sample",
    "lent_lower",
    "nearest",
)

_ENTRY = ("step_add", "step_add_raw", "step_query", "step_rebuild_grid", "step_refresh",
          "step_requeue_all", "step_drain", "argmax_tie")  # fmt: skip

#: The uncompiled functions, by name (the tests run them against the compiled ones).
PYTHON = compile_kernels(globals(), inline=INLINE, entry=_ENTRY)
