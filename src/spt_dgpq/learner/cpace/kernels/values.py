"""Values of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace`: caps, backups, prioritised sweeping.

The optimistic Lipschitz fixed point and its caps are described in
:mod:`~spt_dgpq.learner.cpace.kernels.sweep` (which adds and queries samples with these
functions); the named arrays ``G`` (:class:`~spt_dgpq.learner.cpace.kernels.grid.Store`)
and the slots of ``par`` in :mod:`~spt_dgpq.learner.cpace.kernels.grid`. Compiled with numba
like both (same fallback rule); :data:`PYTHON` holds the uncompiled functions.
"""

from __future__ import annotations

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import compile_kernels
from spt_dgpq.learner.cpace.kernels.grid import (
    BIG,
    NEG,
    P_COLLISION_VALUE,
    P_GAMMA,
    P_L,
    P_L_C,
    P_L_LO,
    P_MODEL_CAP,
    P_TOL,
    Int8Array,
    Store,
)

__all__ = ["PYTHON", "cap_value"]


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
def _bound(c: float, k: int, qk: float, djb: float, cm: float, cc: float, par: FloatArray) -> float:
    """The optimistic bound of one action: the smallest of the caps and the Lipschitz bound.

    ``c`` is the cap, ``cc`` the distance to the nearest stored collision (the cone ``L_c
    cc``); for a neighbour ``k >= 0`` at distance ``djb`` with value ``qk``, also its Lipschitz
    bound and its model cap ``cm``. Scalars, not the arrays: the backup calls it per action,
    and passing :func:`_qopt`'s nine arrays there cost more than the backup's arithmetic and
    memory reads together.
    """
    if par[P_L_C] > 0.0:
        cc = par[P_L_C] * cc
        if cc < c:
            c = cc
    if k < 0:
        return c
    v = qk + par[P_L] * djb
    if par[P_MODEL_CAP] > 0.0 and cm < c:
        c = cm
    return v if v < c else c


def _qopt(
    q: FloatArray,
    cap: FloatArray,
    nn: IntArray,
    dd: FloatArray,
    ncd: FloatArray,
    mcq: FloatArray,
    par: FloatArray,
    j: int,
    b: int,
) -> float:
    """Optimistic ``Q(y_j, b)``: the smallest of the caps and the Lipschitz bound."""
    k = nn[j, b]
    qk = q[k] if k >= 0 else 0.0
    return _bound(cap[j], k, qk, dd[j, b], mcq[j, b], ncd[j, b], par)


def _model_cap(G: Store, par: FloatArray, j: int, b: int) -> None:
    """Store ``mcq[j, b]``: :func:`_cap_q` of ``y_j`` through its neighbour ``nn[j, b]``."""
    k = G.nn[j, b]
    if k < 0 or par[P_MODEL_CAP] <= 0.0:
        G.mcq[j, b] = BIG
        return
    X, Y = G.X, G.Y
    G.mcq[j, b] = _cap_q(Y[j], k, X, Y, X.shape[1], G.tlo, G.thi, G.umax, par[P_GAMMA], G.buf)


def _backup(
    rew: FloatArray,
    done: Int8Array,
    cap: FloatArray,
    q: FloatArray,
    ql: FloatArray,
    nn: IntArray,
    dd: FloatArray,
    ncd: FloatArray,
    mcq: FloatArray,
    par: FloatArray,
    j: int,
    A: int,
) -> tuple[float, float]:
    """New ``(q_j, ql_j)`` from the current values of ``y_j``'s neighbours."""
    dj = done[j]
    if dj != 0:
        if dj == 2:
            return rew[j], par[P_COLLISION_VALUE]
        return rew[j], rew[j]
    V = NEG
    VL = 0.0  # nothing known: no better than a timeout (value ~ 0)
    cj = cap[j]
    for b in range(A):
        k = nn[j, b]
        qk = q[k] if k >= 0 else 0.0
        v = _bound(cj, k, qk, dd[j, b], mcq[j, b], ncd[j, b], par)
        if v > V:
            V = v
        if k >= 0:
            vl = ql[k] - par[P_L_LO] * dd[j, b]
            if vl > VL:
                VL = vl
    return rew[j] + par[P_GAMMA] * V, rew[j] + par[P_GAMMA] * VL


def _backup_g(G: Store, par: FloatArray, j: int, A: int) -> tuple[float, float]:
    """:func:`_backup` of sample ``j`` on the arrays ``G``."""
    return _backup(G.rew, G.done, G.cap, G.q, G.ql, G.nn, G.dd, G.ncd, G.mcq, par, j, A)


def _qopt_g(G: Store, par: FloatArray, j: int, b: int) -> float:
    """:func:`_qopt` of sample ``j`` and action ``b`` on the arrays ``G``."""
    return _qopt(G.q, G.cap, G.nn, G.dd, G.ncd, G.mcq, par, j, b)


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
    rew: FloatArray,
    done: Int8Array,
    cap: FloatArray,
    q: FloatArray,
    ql: FloatArray,
    nn: IntArray,
    dd: FloatArray,
    ncd: FloatArray,
    mcq: FloatArray,
    head: IntArray,
    enext: IntArray,
    queue: IntArray,
    inq: Int8Array,
    qs: IntArray,
    par: FloatArray,
    A: int,
    max_work: int,
) -> int:
    """Prioritised sweeping: back up queued samples (FIFO), at most ``max_work``.

    When a value moves by more than ``tol``, its predecessors (reverse edges) are queued.
    Returns the number of backups done.
    """
    tol = par[P_TOL]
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
        nq, nql = _backup(rew, done, cap, q, ql, nn, dd, ncd, mcq, par, j, A)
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


def _propagate_g(G: Store, par: FloatArray, A: int, max_work: int) -> int:
    """:func:`_propagate` on the arrays ``G``."""
    return _propagate(G.rew, G.done, G.cap, G.q, G.ql, G.nn, G.dd, G.ncd, G.mcq, G.head,
                      G.enext, G.queue, G.inq, G.qstate, par, A, max_work)  # fmt: skip


#: Compiled into their callers (numba ``inline="always"``): a call that is not inlined passes
#: every array as a struct and updates reference counts (of every array of ``G`` where the
#: tuple is passed), which cost these small helpers more than their work.
INLINE = ("_model_cap", "_backup_g", "_qopt_g", "_unlink", "_link", "_push", "_propagate_g")

#: The uncompiled functions, by name (the tests run them against the compiled ones).
PYTHON = compile_kernels(globals(), inline=INLINE)
