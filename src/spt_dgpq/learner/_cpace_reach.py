"""The deploy-time reach look-ahead of :class:`~spt_dgpq.learner.cpace.SPTCPace` (compiled).

Near the target the pessimistic values are too cautious: a stored sample that reached the
target lends its value 1 to a query only minus ``L_lo`` times its distance, so the deployed
policy often takes a detour through demonstrated states where one or two steps would do.
The learned one-step model (the displacement ``y_k - x_k`` of the stored sample ``k`` of an
action nearest to the current point, as in :mod:`~spt_dgpq.learner._cpace_shield`) usually
knows better there: :func:`reach_depths` searches the action sequences of at most ``depth``
steps and reports, per first action, the fewest steps after which a predicted state lies in
the target (signed distance ``<= 0``) with every predicted state before it outside the unsafe
set inflated as by the shield (``margin + kappa * sqrt(sum dist^2)``) and no step modelled by
a sample that ended in a collision (or abnormally): where the nearest sample of an action hit
the unsafe set, the data, not the model's extrapolation of it, decides. The agent raises that
action's pessimistic value to ``gamma^(k - 1)``, the value of reaching on the ``k``-th step.

The search is breadth first, one level per step, and merges states per (unit feature cell,
level, first action); at most ``max_nodes`` states are kept per level. Compiled with numba
like :mod:`~spt_dgpq.learner._cpace_kernels` (same fallback rule).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.learner import _cpace_kernels as _ck
from spt_dgpq.learner import _cpace_shield as _cs
from spt_dgpq.learner._cpace_grid import views
from spt_dgpq.learner._cpace_kernels import BIG, NUMBA_ENABLED
from spt_dgpq.learner._kernels import njit_kernel

__all__ = ["PYTHON", "reach_depths"]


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
    nxt = np.empty((max_nodes, d))
    nfirst = np.empty(max_nodes, np.int64)
    nslack = np.empty(max_nodes)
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
    nf = 1
    for level in range(1, depth + 1):
        nn = 0
        for i in range(nf):
            for b in range(A):
                fa = b if first[i] < 0 else first[i]
                if 0 < out[fa] < level:
                    continue  # this first action already reaches in fewer steps
                k, dist = _ck.nearest(G[0], H, front[i], b, R, -1)
                if k < 0 or done[k] >= 2:
                    continue  # unknown here, or the data says b collides (or ends abnormally)
                x1 = _cs._model_step(G, front[i], k, offset, unit, xr)
                e = kappa * dist
                s1 = slack[i] + e * e  # independent one-step errors add in quadrature
                if _cs._unsafe_raw(xr, unsafe[0], unsafe[1], margin + np.sqrt(s1)):
                    continue
                dt = _cs._sdist(xr, target[0], target[1])
                if dt <= 0.0:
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
                nn += 1
        front, nxt = nxt, front
        first, nfirst = nfirst, first
        slack, nslack = nslack, slack
        nf = nn
        if nf == 0:
            break


#: The uncompiled functions, by name.
PYTHON: dict[str, Callable[..., Any]] = {"reach_depths": reach_depths}

if NUMBA_ENABLED:
    reach_depths = njit_kernel(reach_depths)
else:  # pragma: no cover - the numba-free install
    reach_depths = _ck._quiet(PYTHON["reach_depths"])
