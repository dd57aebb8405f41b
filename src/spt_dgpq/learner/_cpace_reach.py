"""The deploy-time reach look-ahead of :class:`~spt_dgpq.learner.cpace.SPTCPace` (compiled).

Near the target the pessimistic values are too cautious: a stored sample that reached the
target lends its value 1 to a query only minus ``L_lo`` times its distance, so the deployed
policy often takes a detour through demonstrated states where one or two steps would do.
The learned one-step model (the displacement ``y_k - x_k`` of the stored sample ``k`` of an
action nearest to the current point, as in :mod:`~spt_dgpq.learner._cpace_shield`) usually
knows better there: :func:`reach_depths` searches the action sequences of at most ``depth``
steps and reports, per first action, the fewest steps after which a predicted state lies in
the target, inside it by the path's error bound (signed distance ``<= -kappa_t * sqrt(sum
dist^2)``, the target shrunk as the unsafe set is inflated), with every predicted state before
it outside the unsafe set inflated as by the shield (``margin + kappa * sqrt(sum dist^2)``).
A step modelled by a
sample that ended abnormally is never taken; one modelled by a stored collision (the nearest
sample of that action hit the unsafe set) only where its predicted state clears the inflated
set by the step's own length as well (:func:`_step_clear`): it would stay outside even
were the step wrong by all of it, so the prediction cannot jump past the unsafe set where the
data says the action collides, while a collision stored far away (the aircraft's samples of
one action next to its small unsafe ball) no longer forbids a step that is well clear. The
agent raises that action's pessimistic value to ``gamma^(k - 1)``, the value of reaching on
the ``k``-th step.

The search is breadth first, one level per step, and merges states per (unit feature cell,
level, first action); at most ``max_nodes`` states are kept per level.

Far from the target the pessimistic values have the opposite fault: greedy on them, the
policy replays the actions of the demonstrated paths it is near, and those mix weak actions
into what is a bang-bang optimum (a DC motor trajectory of 36 optimal steps at full voltage
took 48, switching among all six voltages). :func:`hold_values` scores holding one action:
per action ``b``, the learned model holds ``b`` for ``m = 1 .. steps`` steps (the same model,
inflation and collision rule as the reach search) and the value of handing over to the
pessimistic values there is ``gamma^m max_b' ql(x_m, b')`` (or ``gamma^(m - 1)`` where
``x_m`` lies in the target); the agent raises ``b``'s value to the best of these where it
gains at least a step. Near the target, a pessimistic value above ``gamma`` claims reaching
on this step (lent by a stored success nearby); :func:`next_lower` gives the bound the agent
caps such a claim by where the model's step misses the target, and the hold's hand-over
values are checked the same way. Compiled with numba like
:mod:`~spt_dgpq.learner._cpace_kernels` (same fallback rule).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.learner import _cpace_kernels as _ck
from spt_dgpq.learner import _cpace_shield as _cs
from spt_dgpq.learner._cpace_grid import views
from spt_dgpq.learner._cpace_kernels import BIG, NEG, NUMBA_ENABLED
from spt_dgpq.learner._kernels import njit_kernel

__all__ = ["PYTHON", "hold_values", "next_lower", "reach_depths"]


def reach_depths(
    fb: FloatArray,
    ib: IntArray,
    bb: np.ndarray,
    meta: IntArray,
    par: FloatArray,
    x: FloatArray,
    depth: int,
    target: tuple[FloatArray, FloatArray],
    unsafe: tuple[FloatArray, FloatArray],
    margin: float,
    kappa: float,
    kappa_t: float,
    offset: FloatArray,
    unit: FloatArray,
    max_nodes: int,
    out: IntArray,
    inside: FloatArray,
) -> None:
    """``out[b]``: the fewest model steps (``<= depth``) into the target starting with ``b``.

    Args:
        fb: The learner's float64 buffer (see :mod:`~spt_dgpq.learner._cpace_kernels`).
        ib: Its int64 buffer.
        bb: Its int8 buffer.
        meta: Its dimensions.
        par: The learner's parameters (``par[7]`` is the neighbour radius).
        x: Features ``(d,)`` of the current state.
        depth: Steps searched at most (``>= 1``).
        target: The target as balls ``(nb, d + 1)`` and boxes ``(nx, 2 d)`` (raw units).
        unsafe: The unsafe set, the same way.
        margin: The task's safety margin (raw units).
        kappa: The model's error rate (raw units per L1 feature unit of distance to the
            sample whose displacement is used; the shield's ``kappa``).
        kappa_t: The same for the target: a predicted state is in it only where its signed
            distance is ``<= -kappa_t * sqrt(sum dist^2)`` over the path so far.
        offset: Features to raw states: ``raw = x * unit + offset``.
        unit: See ``offset``.
        max_nodes: States kept per level at most.
        out: Output ``(A,)``: the depth, or 0 where no searched sequence reaches the target.
        inside: Output ``(A,)``: the target's signed distance (``<= 0``) of the deepest
            predicted state in it at that depth (``BIG`` where ``out`` is 0).
    """
    G, H = views(fb, ib, bb, meta)
    done = G[4]
    A = meta[2]
    d = G[0].shape[1]
    R = par[7]
    xr = np.empty(d)
    front = np.empty((max_nodes, d))
    first = np.empty(max_nodes, np.int64)
    slack = np.empty(max_nodes)
    tslack = np.empty(max_nodes)
    nxt = np.empty((max_nodes, d))
    nfirst = np.empty(max_nodes, np.int64)
    nslack = np.empty(max_nodes)
    ntslack = np.empty(max_nodes)
    size = 1
    while size < 4 * max_nodes:
        size *= 2
    vkeys = np.empty((size, d + 1), np.int64)
    vused = np.zeros(size, np.int8)
    for b in range(A):
        out[b] = 0
        inside[b] = BIG
    front[0, :] = x
    first[0] = -1
    slack[0] = 0.0
    tslack[0] = 0.0
    nf = 1
    for level in range(1, depth + 1):
        nn = 0
        for i in range(nf):
            for b in range(A):
                fa = b if first[i] < 0 else first[i]
                if 0 < out[fa] < level:
                    continue  # this first action already reaches in fewer steps
                k, dist = _ck.nearest(G[0], H, front[i], b, R, -1)
                if k < 0 or done[k] == 3:
                    continue  # unknown here, or the data ends abnormally
                x1 = _cs._model_step(G, front[i], k, offset, unit, xr)
                e = kappa * dist
                s1 = slack[i] + e * e  # independent one-step errors add in quadrature
                if not _step_clear(G, k, xr, unsafe, margin + np.sqrt(s1), unit):
                    continue
                et = kappa_t * dist
                t1 = tslack[i] + et * et
                dt = _cs._sdist(xr, target[0], target[1])
                if dt <= -np.sqrt(t1):
                    out[fa] = level
                    if dt < inside[fa]:
                        inside[fa] = dt
                    continue
                if out[fa] > 0:
                    continue
                if level == depth or nn >= max_nodes:
                    continue
                if not _cs._visit(vkeys, vused, x1, level * A + fa, d):
                    continue
                nxt[nn, :] = x1
                nfirst[nn] = fa
                nslack[nn] = s1
                ntslack[nn] = t1
                nn += 1
        front, nxt = nxt, front
        first, nfirst = nfirst, first
        slack, nslack = nslack, slack
        tslack, ntslack = ntslack, tslack
        nf = nn
        if nf == 0:
            break


def _step_clear(
    G: tuple[Any, ...],
    k: int,
    xr: FloatArray,
    unsafe: tuple[FloatArray, FloatArray],
    margin: float,
    unit: FloatArray,
) -> bool:
    """Whether a look-ahead may take a model step (sample ``k``'s) that predicted ``xr``.

    The predicted state ``xr`` (raw) must lie farther than ``margin`` (the inflated margin)
    from the unsafe set. Where sample ``k`` ended in a collision it must clear that by the
    raw length of the step ``|y_k - x_k|`` as well: it would stay outside even were the
    model's step wrong by all of it, so the prediction cannot jump past the unsafe set where
    the data says the action collides.
    """
    sd = _cs._sdist(xr, unsafe[0], unsafe[1])
    if sd <= margin:
        return False
    if G[4][k] != 2:
        return True
    X, Y = G[0], G[1]
    s = 0.0
    for t in range(X.shape[1]):
        e = (Y[k, t] - X[k, t]) * unit[t]
        s += e * e
    return bool(sd > margin + np.sqrt(s))


def _lower_at(
    G: tuple[Any, ...], H: tuple[Any, ...], par: FloatArray, x: FloatArray, A: int
) -> float:
    """``max_b ql(x, b)``, the pessimistic value at features ``x`` (``NEG``: none known)."""
    best = NEG
    for b in range(A):
        k, dist = _ck.nearest(G[0], H, x, b, par[7], -1)
        if k < 0:
            continue
        v = _ck.lent_lower(G, par, k, dist)
        if v > best:
            best = v
    return best


def _claim_cap(
    G: tuple[Any, ...],
    H: tuple[Any, ...],
    par: FloatArray,
    x: FloatArray,
    k: int,
    need: float,
    target: tuple[FloatArray, FloatArray],
    offset: FloatArray,
    unit: FloatArray,
    A: int,
    xr: FloatArray,
) -> float:
    """The bound on a value above ``gamma`` lent at ``x`` by way of sample ``k``'s action.

    A value above ``gamma`` claims reaching the target on this step. ``BIG`` (no bound)
    where the model's step ``x + y_k - x_k`` lies in the target by at least ``need`` (raw
    units: the step's error bound ``kappa_t dist``), else ``gamma max_b' ql(x_1, b')`` at
    that step (``BIG`` where nothing is known there).
    """
    x1 = _cs._model_step(G, x, k, offset, unit, xr)
    if _cs._sdist(xr, target[0], target[1]) <= -need:
        return BIG
    lv = _lower_at(G, H, par, x1, A)
    return par[0] * lv if lv > NEG else BIG


def _lower_checked(
    G: tuple[Any, ...],
    H: tuple[Any, ...],
    par: FloatArray,
    x: FloatArray,
    A: int,
    kappa_t: float,
    target: tuple[FloatArray, FloatArray],
    offset: FloatArray,
    unit: FloatArray,
    xr: FloatArray,
) -> float:
    """:func:`_lower_at` with every claim of reaching now checked by :func:`_claim_cap`."""
    best = NEG
    for b in range(A):
        k, dist = _ck.nearest(G[0], H, x, b, par[7], -1)
        if k < 0:
            continue
        v = _ck.lent_lower(G, par, k, dist)
        if v > par[0]:
            c = _claim_cap(G, H, par, x, k, kappa_t * dist, target, offset, unit, A, xr)
            if c < v:
                v = c
        if v > best:
            best = v
    return best


def hold_values(
    fb: FloatArray,
    ib: IntArray,
    bb: np.ndarray,
    meta: IntArray,
    par: FloatArray,
    x: FloatArray,
    steps: int,
    skip_reach: int,
    target: tuple[FloatArray, FloatArray],
    unsafe: tuple[FloatArray, FloatArray],
    margin: float,
    kappa: float,
    kappa_t: float,
    floor: float,
    offset: FloatArray,
    unit: FloatArray,
    out: FloatArray,
) -> None:
    """``out[b]``: the best value of holding ``b`` for ``1 .. steps`` model steps.

    Args:
        fb: The learner's float64 buffer (see :mod:`~spt_dgpq.learner._cpace_kernels`).
        ib: Its int64 buffer.
        bb: Its int8 buffer.
        meta: Its dimensions.
        par: The learner's parameters (``par[0]`` gamma, ``par[2]`` ``L_lo``, ``par[7]`` the
            neighbour radius, ``par[8]`` deploy on the sample values).
        x: Features ``(d,)`` of the current state.
        steps: Steps held at most (``>= 1``).
        skip_reach: Reaching the target within this many steps scores nothing here (the
            reach search, which covers those sequences, decides them).
        target: The target as balls ``(nb, d + 1)`` and boxes ``(nx, 2 d)`` (raw units).
        unsafe: The unsafe set, the same way.
        margin: The task's safety margin (raw units).
        kappa: The model's error rate (as in :func:`reach_depths`).
        kappa_t: The target's (as in :func:`reach_depths`).
        floor: A hand-over value ``max_b' ql`` must exceed this (the agent's
            ``lower_floor``: below it nothing known continues from there).
        offset: Features to raw states: ``raw = x * unit + offset``.
        unit: See ``offset``.
        out: Output ``(A,)``: ``max_m gamma^m max_b' ql(x_m, b')`` over the held states
            ``x_m`` before the target, or ``gamma^(m - 1)`` where ``x_m`` lies in it
            (``m > skip_reach``); ``NEG`` where no held step scores. The hold stops at a
            state with no sample of ``b`` within the neighbour radius, a step modelled by an
            abnormal end, a predicted state in the inflated unsafe set (``margin + kappa *
            sqrt(sum dist^2)``) and a step modelled by a stored collision whose prediction
            does not clear that set by the step's length as well (as :func:`reach_depths`).
    """
    G, H = views(fb, ib, bb, meta)
    done = G[4]
    A = meta[2]
    d = G[0].shape[1]
    R = par[7]
    g = par[0]
    xr = np.empty(d)
    xr2 = np.empty(d)
    for b in range(A):
        out[b] = NEG
        xc = x.copy()
        slack = 0.0
        tslack = 0.0
        disc = 1.0  # gamma^(m - 1)
        for m in range(1, steps + 1):
            k, dist = _ck.nearest(G[0], H, xc, b, R, -1)
            if k < 0 or done[k] == 3:
                break
            xc = _cs._model_step(G, xc, k, offset, unit, xr)
            e = kappa * dist
            slack += e * e
            if not _step_clear(G, k, xr, unsafe, margin + np.sqrt(slack), unit):
                break
            et = kappa_t * dist
            tslack += et * et
            sd = _cs._sdist(xr, target[0], target[1])
            if sd <= -np.sqrt(tslack):
                if m > skip_reach and disc > out[b]:
                    out[b] = disc
                break
            disc *= g
            lv = _lower_checked(G, H, par, xc, A, kappa_t, target, offset, unit, xr2)
            if lv > floor and disc * lv > out[b]:
                out[b] = disc * lv


def next_lower(
    fb: FloatArray,
    ib: IntArray,
    bb: np.ndarray,
    meta: IntArray,
    par: FloatArray,
    x: FloatArray,
    kappa_t: float,
    target: tuple[FloatArray, FloatArray],
    offset: FloatArray,
    unit: FloatArray,
    out: FloatArray,
) -> None:
    """``out[b]``: :func:`_claim_cap` of ``b``'s nearest sample at ``x`` (``BIG``: none).

    ``kappa_t``: the target's error rate (as in :func:`reach_depths`).
    """
    G, H = views(fb, ib, bb, meta)
    A = meta[2]
    d = G[0].shape[1]
    xr = np.empty(d)
    for b in range(A):
        out[b] = BIG
        k, dist = _ck.nearest(G[0], H, x, b, par[7], -1)
        if k >= 0:
            out[b] = _claim_cap(G, H, par, x, k, kappa_t * dist, target, offset, unit, A, xr)


#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner._cpace_values.INLINE`).
INLINE = ("_step_clear", "_lower_at", "_claim_cap", "_lower_checked")

#: The uncompiled functions, by name.
PYTHON: dict[str, Callable[..., Any]] = {
    "_step_clear": _step_clear,
    "_lower_at": _lower_at,
    "_claim_cap": _claim_cap,
    "_lower_checked": _lower_checked,
    "hold_values": hold_values,
    "next_lower": next_lower,
    "reach_depths": reach_depths,
}

if NUMBA_ENABLED:
    for _name, _fn in PYTHON.items():
        globals()[_name] = njit_kernel(_fn, _name in INLINE)
else:  # pragma: no cover - the numba-free install
    reach_depths = _ck._quiet(PYTHON["reach_depths"])
    hold_values = _ck._quiet(PYTHON["hold_values"])
    next_lower = _ck._quiet(PYTHON["next_lower"])
