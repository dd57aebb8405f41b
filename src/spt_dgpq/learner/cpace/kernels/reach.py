"""The deploy-time reach look-ahead of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace` (compiled).

Near the target the pessimistic values are too cautious: a stored sample that reached the
target lends its value 1 to a query only minus ``L_lo`` times its distance, so the deployed
policy often takes a detour through demonstrated states where one or two steps would do.
The learned one-step model (the displacement ``y_k - x_k`` of the stored sample ``k`` of an
action nearest to the current point, as in :mod:`~spt_dgpq.learner.cpace.kernels.shield`) usually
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
:mod:`~spt_dgpq.learner.cpace.kernels.sweep` (same fallback rule).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import compile_kernels
from spt_dgpq.learner.cpace.kernels import shield as _cs
from spt_dgpq.learner.cpace.kernels import sweep as _ck
from spt_dgpq.learner.cpace.kernels.grid import (
    BIG,
    M_A,
    NEG,
    P_GAMMA,
    P_R,
    P_SUBSTEPS,
    Grid,
    Int8Array,
    Store,
    views,
)

__all__ = ["PYTHON", "hold_values", "next_lower", "reach_depths"]


class _Look(NamedTuple):
    """What the look-ahead paths are checked against (the arguments of :func:`reach_depths`)."""

    #: The target as balls ``(nb, d + 1)`` and boxes ``(nx, 2 d)`` (raw units).
    target: tuple[FloatArray, FloatArray]
    #: The unsafe set, the same way.
    unsafe: tuple[FloatArray, FloatArray]
    #: The task's safety margin (raw units).
    margin: float
    #: The model's error rate (raw units per L1 feature unit; the shield's ``kappa``).
    kappa: float
    #: The same for the target (``kappa_t``).
    kappa_t: float
    #: ``(d,)``: features to raw states, ``raw = x * unit + offset``.
    offset: FloatArray
    #: ``(d,)``: see ``offset``.
    unit: FloatArray
    #: Environment steps per decision (``par[P_SUBSTEPS]``, at least 1).
    sub: int


class _Front(NamedTuple):
    """One level of the breadth-first search of :func:`reach_depths` (``max_nodes`` states)."""

    #: ``(max_nodes, d)`` float64: the predicted states (features).
    x: FloatArray
    #: ``(max_nodes,)`` int64: the first action of each state's path (-1: the current state).
    first: IntArray
    #: ``(max_nodes,)`` float64: the sum of the squared error bounds ``(kappa dist)^2`` so far.
    slack: FloatArray
    #: ``(max_nodes,)`` float64: the same with the target's ``kappa_t``.
    tslack: FloatArray


def _front(max_nodes: int, d: int) -> _Front:
    """An empty level of the search."""
    return _Front(
        np.empty((max_nodes, d)),
        np.empty(max_nodes, np.int64),
        np.empty(max_nodes),
        np.empty(max_nodes),
    )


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
        fb: The learner's float64 buffer (see :mod:`~spt_dgpq.learner.cpace.kernels.sweep`).
        ib: Its int64 buffer.
        bb: Its int8 buffer.
        meta: Its dimensions.
        par: The learner's parameters (``par[P_R]`` is the neighbour radius).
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
    A = meta[M_A]
    d = G.X.shape[1]
    look = _Look(target, unsafe, margin, kappa, kappa_t, offset, unit, int(par[P_SUBSTEPS]))
    xr = np.empty(d)
    cur, new = _front(max_nodes, d), _front(max_nodes, d)
    vkeys, vused = _cs._visit_table(max_nodes, d)
    for b in range(A):
        out[b] = 0
        inside[b] = BIG
    cur.x[0, :] = x
    cur.first[0] = -1
    cur.slack[0] = 0.0
    cur.tslack[0] = 0.0
    nf = 1
    for level in range(1, depth + 1):
        nf = _reach_level(
            G, H, par[P_R], look, level, depth, A, cur, nf, new, vkeys, vused, out, inside, xr
        )
        cur, new = new, cur
        if nf == 0:
            break


def _reach_level(
    G: Store,
    H: Grid,
    R: float,
    look: _Look,
    level: int,
    depth: int,
    A: int,
    cur: _Front,
    nf: int,
    new: _Front,
    vkeys: IntArray,
    vused: Int8Array,
    out: IntArray,
    inside: FloatArray,
    xr: FloatArray,
) -> int:
    """One level of :func:`reach_depths`: the ``nf`` states of ``cur`` stepped into ``new``.

    Every action steps every state (:func:`_path_step`) ``level`` steps deep; a step into
    the target records its first action in ``out`` and ``inside``, the others not merged
    with an equivalent state are kept (up to ``max_nodes``, none at the last level).
    Returns the number of states of ``new``.
    """
    d = G.X.shape[1]
    max_nodes = new.first.shape[0]
    nn = 0
    for i in range(nf):
        for b in range(A):
            fa = b if cur.first[i] < 0 else cur.first[i]
            if 0 < out[fa] < level:
                continue  # this first action already reaches in fewer steps
            ok, x1, s1, t1, dt = _path_step(
                G, H, R, look, cur.x[i], b, cur.slack[i], cur.tslack[i], xr
            )
            if not ok:
                continue
            if dt <= -np.sqrt(t1):
                out[fa] = level
                if dt < inside[fa]:
                    inside[fa] = dt
                continue
            if out[fa] > 0 or level == depth or nn >= max_nodes:
                continue
            if not _cs._visit(vkeys, vused, x1, level * A + fa, d):
                continue  # an equivalent state was (or is being) explored
            new.x[nn, :] = x1
            new.first[nn] = fa
            new.slack[nn] = s1
            new.tslack[nn] = t1
            nn += 1
    return nn


def _path_step(
    G: Store,
    H: Grid,
    R: float,
    look: _Look,
    x: FloatArray,
    b: int,
    slack: float,
    tslack: float,
    xr: FloatArray,
) -> tuple[bool, FloatArray, float, float, float]:
    """One model step of a look-ahead path: action ``b`` at features ``x``.

    ``(ok, x_1, slack_1, tslack_1, sd)``: the predicted state (raw into ``xr``), the path's
    sums of squared error bounds with this step's ``kappa dist`` and ``kappa_t dist`` added,
    and the target's signed distance of ``x_1``. Not ``ok`` (the path stops) where ``b``
    has no sample within ``R`` of ``x``, its nearest one ended abnormally, or the step is not
    clear of the inflated unsafe set (:func:`_step_clear`).
    """
    k, dist = _ck.nearest(G.X, H, x, b, R, -1)
    if k < 0 or G.done[k] == 3:
        return False, x, slack, tslack, BIG  # unknown here, or the data ends abnormally
    x1 = _cs._model_step(G, x, k, look.offset, look.unit, xr)
    e = look.kappa * dist
    s1 = slack + e * e  # independent one-step errors add in quadrature
    if not _step_clear(G, k, xr, look.unsafe, look.margin + np.sqrt(s1), look.unit):
        return False, x1, s1, tslack, BIG
    scale = (look.offset, look.unit)
    m = look.margin + np.sqrt(s1)
    if look.sub > 1 and _cs._unsafe_move(
        x, x1, xr, look.sub, scale, look.unsafe[0], look.unsafe[1], m
    ):
        return False, x1, s1, tslack, BIG  # a held action would pass through it
    et = look.kappa_t * dist
    t1 = tslack + et * et
    return True, x1, s1, t1, _cs._sdist(xr, look.target[0], look.target[1])


def _step_clear(
    G: Store,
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
    if G.done[k] != 2:
        return True
    X, Y = G.X, G.Y
    s = 0.0
    for t in range(X.shape[1]):
        e = (Y[k, t] - X[k, t]) * unit[t]
        s += e * e
    return bool(sd > margin + np.sqrt(s))


def _lower_at(G: Store, H: Grid, par: FloatArray, x: FloatArray, A: int) -> float:
    """``max_b ql(x, b)``, the pessimistic value at features ``x`` (``NEG``: none known)."""
    best = NEG
    for b in range(A):
        k, dist = _ck.nearest(G.X, H, x, b, par[P_R], -1)
        if k < 0:
            continue
        v = _ck.lent_lower(G, par, k, dist)
        if v > best:
            best = v
    return best


def _claim_cap(
    G: Store,
    H: Grid,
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
    return par[P_GAMMA] * lv if lv > NEG else BIG


def _lower_checked(
    G: Store,
    H: Grid,
    par: FloatArray,
    x: FloatArray,
    A: int,
    kappa_t: float,
    target: tuple[FloatArray, FloatArray],
    offset: FloatArray,
    unit: FloatArray,
    xr: FloatArray,
    thr: float,
) -> float:
    """:func:`_lower_at` with every claim of reaching now checked by :func:`_claim_cap`.

    Exact where the result exceeds ``thr``; at most ``thr`` otherwise (a claim that could
    not lift the result above ``max(best so far, thr)`` is not checked: checking only
    lowers it).
    """
    best = NEG
    for b in range(A):
        k, dist = _ck.nearest(G.X, H, x, b, par[P_R], -1)
        if k < 0:
            continue
        v = _ck.lent_lower(G, par, k, dist)
        if v > par[P_GAMMA] and v > best and v > thr:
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
    need: float,
    vtop: float,
    out: FloatArray,
) -> None:
    """``out[b]``: the best value of holding ``b`` for ``1 .. steps`` model steps.

    Args:
        fb: The learner's float64 buffer (see :mod:`~spt_dgpq.learner.cpace.kernels.sweep`).
        ib: Its int64 buffer.
        bb: Its int8 buffer.
        meta: Its dimensions.
        par: The learner's parameters (slots ``P_GAMMA`` gamma, ``P_L_LO`` ``L_lo``, ``P_R``
            the neighbour radius, ``P_SAMPLE_DEPLOY`` deploy on the sample values).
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
        need: Only values above this matter to the caller (``NEG``: every value): a hold
            stops where no later step can score above ``max(need, out[b])``, and a value
            that ends at most ``need`` may be any value at most ``need``.
        vtop: An upper bound on every pessimistic value lent (the largest stored one).
        out: Output ``(A,)``: ``max_m gamma^m max_b' ql(x_m, b')`` over the held states
            ``x_m`` before the target, or ``gamma^(m - 1)`` where ``x_m`` lies in it
            (``m > skip_reach``); ``NEG`` where no held step scores. The hold stops at a
            state with no sample of ``b`` within the neighbour radius, a step modelled by an
            abnormal end, a predicted state in the inflated unsafe set (``margin + kappa *
            sqrt(sum dist^2)``) and a step modelled by a stored collision whose prediction
            does not clear that set by the step's length as well (as :func:`reach_depths`).
    """
    G, H = views(fb, ib, bb, meta)
    A = meta[M_A]
    d = G.X.shape[1]
    R = par[P_R]
    g = par[P_GAMMA]
    look = _Look(target, unsafe, margin, kappa, kappa_t, offset, unit, int(par[P_SUBSTEPS]))
    xr = np.empty(d)
    xr2 = np.empty(d)
    for b in range(A):
        out[b] = NEG
        xc = x.copy()
        slack = 0.0
        tslack = 0.0
        disc = 1.0  # gamma^(m - 1)
        top = max(1.0, g * vtop)  # step m scores at most disc * top
        for m in range(1, steps + 1):
            cut = max(need, out[b])
            if disc * top <= cut:
                break  # no later step scores above cut
            ok, xc, slack, tslack, sd = _path_step(G, H, R, look, xc, b, slack, tslack, xr)
            if not ok:
                break
            if sd <= -np.sqrt(tslack):
                if m > skip_reach and disc > out[b]:
                    out[b] = disc
                break
            disc *= g
            thr = cut / disc * (1.0 - 1e-12)  # a value at most thr cannot score above cut
            lv = _lower_checked(G, H, par, xc, A, kappa_t, target, offset, unit, xr2, thr)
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
    A = meta[M_A]
    d = G.X.shape[1]
    xr = np.empty(d)
    for b in range(A):
        out[b] = BIG
        k, dist = _ck.nearest(G.X, H, x, b, par[P_R], -1)
        if k >= 0:
            out[b] = _claim_cap(G, H, par, x, k, kappa_t * dist, target, offset, unit, A, xr)


#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner.cpace.kernels.values.INLINE`).
INLINE = (
    "_front",
    "_reach_level",
    "_path_step",
    "_step_clear",
    "_lower_at",
    "_claim_cap",
    "_lower_checked",
)

#: The uncompiled functions, by name.
PYTHON = compile_kernels(
    globals(), inline=INLINE, entry=("reach_depths", "hold_values", "next_lower")
)
