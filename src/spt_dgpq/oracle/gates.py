"""Obstacle-aware path-length lower bounds in a plane of position-like coordinates.

Setting: two state coordinates ``S = (a, b)`` whose Euclidean change per step is at most
``L`` (a declared ``max_step_norms`` group), and an unsafe member that is a *cylinder over
S* for the search at hand: a box whose other coordinates contain every state the search can
visit (checked by the caller), or a ball when ``S`` is the whole state. A live state keeps its
projection ``p`` more than ``margin`` away from the member's projection ``U``; two consecutive
live positions are at most ``L`` apart, so every point of the segment between them is within
``L / 2`` of a live end point, and the *continuous* polyline of positions avoids the open set
``E`` of points deeper than ``s = max(L / 2 - margin, 0)`` inside ``U`` (``U`` shrunk by
``s``; for a margin of at least ``L / 2``, the interior of ``U`` itself).

A *gate* is a line ``z_a = g`` with ``g`` strictly inside ``E``'s ``a``-range that separates
``p`` from a target member ``K`` (``p_a <= g <= min K_a`` or the mirror image). Every path from
``p`` to ``K`` crosses it at some ``z = (g, y)`` outside ``E``, i.e. with ``y`` above or below
``E``'s ``b``-range, so its length is at least
``min over the sides of min_y |p - z| + dist(z, K)``. That function of ``y`` is convex, so
on the side above (``y >= c``) its minimum is its value at ``c`` when its right derivative
there is ``>= 0``, and otherwise at least the plain distance ``dist(p, K)``; the derivative
used is a lower estimate, which can only choose the second, weaker value. The side below is
the mirror image. The bound of a member is the largest over its valid gates (and
``dist(p, K)``), that of the target the smallest over its members, and that of several
obstacles the largest over them; the number of steps is at least the length over ``L``.
"""

from __future__ import annotations

import numpy as np

from spt_dgpq._checks import FloatArray

__all__ = ["Gate", "gate_length", "member_distance"]

#: A gate obstacle in the plane: ``(low, high)`` of the open box ``E`` (``(2,)`` each).
Gate = tuple[FloatArray, FloatArray]
#: A target member in the plane: ``("box", low, high)`` or ``("ball", centre, radius)``.
Member = tuple[str, FloatArray, FloatArray]

_TINY = 1e-9


def member_distance(z: FloatArray, member: Member) -> tuple[FloatArray, FloatArray]:
    """Distances of the points ``z`` ``(n, 2)`` to a member, and their ``+b`` slopes.

    The slope (derivative along the second coordinate) is exact outside the member and 0
    on it, a lower estimate of the right derivative there.
    """
    kind, p1, p2 = member
    if kind == "box":
        q = np.clip(z, p1, p2)
        diff = z - q
        dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        deriv = np.where(dist > 0.0, diff[:, 1] / np.maximum(dist, 1e-300), 0.0)
        return dist, deriv
    off = z - p1
    norm = np.sqrt(np.einsum("ij,ij->i", off, off))
    dist = np.maximum(norm - float(p2[0]), 0.0)
    deriv = np.where(dist > 0.0, off[:, 1] / np.maximum(norm, 1e-300), 0.0)
    return dist, deriv


def _reflect(member: Member) -> Member:
    kind, p1, p2 = member
    if kind == "box":
        return kind, np.array([p1[0], -p2[1]]), np.array([p2[0], -p1[1]])
    return kind, np.array([p1[0], -p1[1]]), p2


def _box_distance(z: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Distances of the points ``z`` to the boxes ``[lo, hi]`` (rows), and ``+b`` slopes.

    The slope is a lower estimate of the right derivative (``-1`` on the box).
    """
    diff = z - np.clip(z, lo, hi)
    dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    slope = np.where(dist > 0.0, diff[:, 1] / np.maximum(dist, 1e-300), -1.0)
    return dist, slope


def _side_above(
    lo: FloatArray, hi: FloatArray, g: float, c: float, member: Member, base: FloatArray
) -> FloatArray:
    """Lower bound of ``min_{y >= c} dist((g, y), P) + dist((g, y), K)`` (``base``: fallback).

    ``P`` are the boxes ``[lo, hi]`` (points when ``lo == hi``); the function of ``y`` is
    convex (a sum of distances to convex sets).
    """
    z = np.empty_like(lo)
    z[:, 0] = g
    z[:, 1] = c
    dpz, dp = _box_distance(z, lo, hi)
    dzk, dk = member_distance(z, member)
    out: FloatArray = np.where(dp + dk >= _TINY, dpz + dzk, base)
    return out


def _gate_bound(
    lo: FloatArray, hi: FloatArray, gate: Gate, member: Member, base: FloatArray
) -> FloatArray:
    """The best gate of one obstacle for one member (``base`` where no gate separates)."""
    e_lo, e_hi = gate
    kind, p1, p2 = member
    k_lo = p1 - p2[0] if kind == "ball" else p1
    k_hi = p1 + p2[0] if kind == "ball" else p2
    best = base.copy()
    for axis in (0, 1):
        other = 1 - axis
        swap = [axis, other]
        la, ha = lo[:, swap], hi[:, swap]  # gate coordinate first
        mem: Member = (kind, p1[swap], p2[swap]) if kind == "box" else (kind, p1[swap], p2)
        width = e_hi[axis] - e_lo[axis]
        if width <= 4.0 * _TINY * (1.0 + abs(e_hi[axis])):
            continue
        for g in (e_lo[axis] + width * 1e-9, e_hi[axis] - width * 1e-9):
            valid = ((ha[:, 0] <= g) & (g <= k_lo[axis])) | ((la[:, 0] >= g) & (g >= k_hi[axis]))
            if not valid.any():
                continue
            above = _side_above(la, ha, g, e_hi[other], mem, base)
            # the mirror image in the second coordinate: [la, ha] becomes
            # [(la_0, -ha_1), (ha_0, -la_1)] (the first coordinate keeps its order)
            r_lo = np.stack([la[:, 0], -ha[:, 1]], axis=1)
            r_hi = np.stack([ha[:, 0], -la[:, 1]], axis=1)
            below = _side_above(r_lo, r_hi, g, -e_lo[other], _reflect(mem), base)
            best = np.where(valid, np.maximum(best, np.minimum(above, below)), best)
    return best


def gate_length(
    p: FloatArray, gates: list[Gate], members: list[Member], high: FloatArray | None = None
) -> FloatArray:
    """Lower bound ``(n,)`` on the length of a path from ``p`` ``(n, 2)`` to the target.

    Args:
        p: Positions in the plane (with ``high``: the lower corners of boxes of positions,
            and the bound holds for paths from any point of each box).
        gates: The open boxes ``E`` the path avoids (see the module docstring).
        members: The target's members projected on the plane.
        high: Upper corners of the boxes (``None``: points).

    Returns:
        The bound (``>= dist(p, target)``), scaled down by ``1e-9`` for rounding.
    """
    lo = p
    hi = p if high is None else high
    out = np.full(p.shape[0], np.inf)
    for member in members:
        kind, p1, p2 = member
        if kind == "box":
            gap = np.maximum(np.maximum(p1 - hi, lo - p2), 0.0)
            base = np.sqrt(np.einsum("ij,ij->i", gap, gap))
        else:
            near = np.clip(p1, lo, hi) - p1
            base = np.maximum(np.sqrt(np.einsum("ij,ij->i", near, near)) - float(p2[0]), 0.0)
        best = base
        for gate in gates:
            best = np.maximum(best, _gate_bound(lo, hi, gate, member, base))
        out = np.minimum(out, best)
    res: FloatArray = out * (1.0 - _TINY)
    return res
