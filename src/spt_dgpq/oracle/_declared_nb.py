"""Per-row kernels of the declared bound (:mod:`.declared`), compiled with numba.

The obstacle-gate path length (the formulas of
:func:`~spt_dgpq.oracle.gates.gate_length`, see there for the argument), the
closed-form step count of boxes and the cut of boxes by unsafe boxes (``DeclaredBound``'s
``_steps_from_boxes`` and ``_cut``), written per row so that numba can compile them: the
declared bound evaluates them on small batches, where numpy's per-call overhead dominated.
``available`` is ``False`` without numba (or with ``SPT_DGPQ_NUMBA=0``); the same functions
then run as plain Python (identical arithmetic, identical answers).

Packed inputs: ``gates`` ``(G, 4)`` rows ``(lo_a, lo_b, hi_a, hi_b)`` of the open boxes ``E``;
``members`` ``(M, 5)`` rows ``(kind, p1_a, p1_b, p2_a, p2_b)`` with kind 0 a box
``[p1, p2]`` and kind 1 a ball of centre ``p1`` and radius ``p2_a``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray
from spt_dgpq._numba import NUMBA_ENABLED, kernel

__all__ = ["available", "cut_rows", "gate_rows", "pack", "steps_rows"]

_TINY = 1e-9


available = NUMBA_ENABLED
_njit = kernel


@_njit
def _clip(z: float, lo: float, hi: float) -> float:
    return min(max(z, lo), hi)  # np.clip's order (hi wins when lo > hi)


@_njit
def _side(
    lo0: float,
    lo1: float,
    hi0: float,
    hi1: float,
    g: float,
    c: float,
    kind: float,
    q10: float,
    q11: float,
    q20: float,
    q21: float,
    base: float,
) -> float:
    """``_side_above`` of :mod:`.gates` for one row (``base``: the fallback)."""
    d0 = g - _clip(g, lo0, hi0)
    d1 = c - _clip(c, lo1, hi1)
    dpz = math.sqrt(d0 * d0 + d1 * d1)
    dp = d1 / max(dpz, 1e-300) if dpz > 0.0 else -1.0
    if kind == 0.0:
        e0 = g - _clip(g, q10, q20)
        e1 = c - _clip(c, q11, q21)
        dzk = math.sqrt(e0 * e0 + e1 * e1)
        dk = e1 / max(dzk, 1e-300) if dzk > 0.0 else 0.0
    else:
        o0 = g - q10
        o1 = c - q11
        norm = math.sqrt(o0 * o0 + o1 * o1)
        dzk = max(norm - q20, 0.0)
        dk = o1 / max(norm, 1e-300) if dzk > 0.0 else 0.0
    return dpz + dzk if dp + dk >= _TINY else base


@_njit
def _gate_row(
    lo: FloatArray, hi: FloatArray, gate: FloatArray, mem: FloatArray, base: float
) -> float:
    """The best gate of one obstacle for one member and one row (``_gate_bound``)."""
    kind = mem[0]
    best = base
    for axis in range(2):
        other = 1 - axis
        if kind == 0.0:
            k_lo = mem[1 + axis]
            k_hi = mem[3 + axis]
            q10, q11, q20, q21 = mem[1 + axis], mem[1 + other], mem[3 + axis], mem[3 + other]
        else:
            k_lo = mem[1 + axis] - mem[3]
            k_hi = mem[1 + axis] + mem[3]
            q10, q11, q20, q21 = mem[1 + axis], mem[1 + other], mem[3], mem[4]
        e_lo_a, e_hi_a = gate[axis], gate[2 + axis]
        width = e_hi_a - e_lo_a
        if width <= 4.0 * _TINY * (1.0 + abs(e_hi_a)):
            continue
        la0, la1, ha0, ha1 = lo[axis], lo[other], hi[axis], hi[other]
        for side in range(2):
            g = e_lo_a + width * 1e-9 if side == 0 else e_hi_a - width * 1e-9
            if not ((ha0 <= g and g <= k_lo) or (la0 >= g and g >= k_hi)):
                continue
            above = _side(la0, la1, ha0, ha1, g, gate[2 + other], kind, q10, q11, q20, q21, base)
            if kind == 0.0:  # the mirror image of the member in the second coordinate
                r10, r11, r20, r21 = q10, -q21, q20, -q11
            else:
                r10, r11, r20, r21 = q10, -q11, q20, q21
            below = _side(la0, -ha1, ha0, -la1, g, -gate[other], kind, r10, r11, r20, r21, base)
            best = max(best, min(above, below))
    return best


@_njit
def gate_rows(lo: FloatArray, hi: FloatArray, gates: FloatArray, members: FloatArray) -> FloatArray:
    """Lower bounds ``(n,)`` on the path length from the boxes ``[lo, hi]`` to the target.

    Args:
        lo: Lower corners ``(n, 2)`` (points: ``lo == hi``).
        hi: Upper corners ``(n, 2)``.
        gates: Packed gates (see the module docstring).
        members: Packed target members.

    Returns:
        As :func:`~spt_dgpq.oracle.gates.gate_length`.
    """
    n = lo.shape[0]
    out = np.empty(n)
    for r in range(n):
        res = math.inf
        for mm in range(members.shape[0]):
            mem = members[mm]
            if mem[0] == 0.0:
                g0 = max(max(mem[1] - hi[r, 0], lo[r, 0] - mem[3]), 0.0)
                g1 = max(max(mem[2] - hi[r, 1], lo[r, 1] - mem[4]), 0.0)
                base = math.sqrt(g0 * g0 + g1 * g1)
            else:
                n0 = _clip(mem[1], lo[r, 0], hi[r, 0]) - mem[1]
                n1 = _clip(mem[2], lo[r, 1], hi[r, 1]) - mem[2]
                base = max(math.sqrt(n0 * n0 + n1 * n1) - mem[3], 0.0)
            best = base
            for gi in range(gates.shape[0]):
                best = max(best, _gate_row(lo[r], hi[r], gates[gi], mem, base))
            res = min(res, best)
        out[r] = res * (1.0 - _TINY)
    return out


def pack(
    gates: list[tuple[FloatArray, FloatArray]], members: list[tuple[str, FloatArray, FloatArray]]
) -> tuple[FloatArray, FloatArray]:
    """The arrays ``(gates, members)`` of :func:`gate_rows` from the lists of :mod:`.gates`."""
    g = np.array([[*lo, *hi] for lo, hi in gates], dtype=np.float64).reshape(-1, 4)
    rows = []
    for kind, p1, p2 in members:
        if kind == "box":
            rows.append([0.0, p1[0], p1[1], p2[0], p2[1]])
        else:
            rows.append([1.0, p1[0], p1[1], float(p2[0]), 0.0])
    return g, np.array(rows, dtype=np.float64).reshape(-1, 5)


@_njit
def steps_rows(
    lo: FloatArray,
    hi: FloatArray,
    k_lo: FloatArray,
    k_hi: FloatArray,
    delta: FloatArray,
    g_idx: Any,
    g_bound: FloatArray,
) -> FloatArray:
    """Fractional ``j`` ``(n,)`` with ``[lo, hi] + j D`` meeting a member's box.

    Args:
        lo: Lower corners ``(n, d)``.
        hi: Upper corners ``(n, d)``.
        k_lo: The members' boxes' lower corners ``(M, d)``.
        k_hi: Upper corners ``(M, d)``.
        delta: ``max_step`` ``(d,)`` (``inf``: none).
        g_idx: ``max_step_norms`` coordinates ``(G, L)``, padded with ``-1``.
        g_bound: Their bounds ``(G,)``.
    """
    n, d = lo.shape
    out = np.empty(n)
    gap = np.empty(d)
    for r in range(n):
        best = math.inf
        for mm in range(k_lo.shape[0]):
            steps = 0.0
            for c in range(d):
                gc = max(max(k_lo[mm, c] - hi[r, c], lo[r, c] - k_hi[mm, c]), 0.0)
                gap[c] = gc
                if gc > 0.0:  # a zero bound: never (numpy's x / 0 = inf)
                    steps = max(steps, gc / delta[c] if delta[c] > 0.0 else math.inf)
            for gi in range(g_idx.shape[0]):
                sq = 0.0
                for e in range(g_idx.shape[1]):
                    c = g_idx[gi, e]
                    if c >= 0:
                        sq += gap[c] * gap[c]
                norm = math.sqrt(sq)
                if norm > 0.0:
                    steps = max(steps, norm / g_bound[gi] if g_bound[gi] > 0.0 else math.inf)
            best = min(best, steps)
        out[r] = best
    return out


@_njit
def cut_rows(lo: FloatArray, hi: FloatArray, u_lo: FloatArray, u_hi: FloatArray, m: float) -> None:
    """``DeclaredBound._cut`` in place: the hull of the live part of the boxes ``[lo, hi]``.

    Args:
        lo: Lower corners ``(n, d)`` (modified).
        hi: Upper corners ``(n, d)`` (modified).
        u_lo: The unsafe boxes' lower corners ``(U, d)``.
        u_hi: Upper corners ``(U, d)``.
        m: The safety margin.
    """
    n, d = lo.shape
    inside = np.empty(d, dtype=np.bool_)
    for u in range(u_lo.shape[0]):
        for r in range(n):
            n_in = 0
            for c in range(d):
                inside[c] = lo[r, c] >= u_lo[u, c] and hi[r, c] <= u_hi[u, c]
                n_in += 1 if inside[c] else 0
            for c in range(d):
                if n_in - (1 if inside[c] else 0) != d - 1:
                    continue
                d_lo = u_lo[u, c] - m
                d_hi = u_hi[u, c] + m
                l_c = lo[r, c]
                h_c = hi[r, c]
                below = l_c < d_lo  # some live states below the dead band
                above = h_c > d_hi
                lo[r, c] = l_c if below else max(l_c, d_hi)
                hi[r, c] = h_c if above else min(h_c, d_lo)
                if not below and not above:
                    lo[r, c] = math.inf
                    hi[r, c] = -math.inf
