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


def _side_above(p: FloatArray, g: float, c: float, member: Member, base: FloatArray) -> FloatArray:
    """Lower bound of ``min_{y >= c} |p - (g, y)| + dist((g, y), K)`` (``base`` = fallback)."""
    z = np.empty_like(p)
    z[:, 0] = g
    z[:, 1] = c
    off = z - p
    dpz = np.sqrt(np.einsum("ij,ij->i", off, off))
    dzk, dk = member_distance(z, member)
    slope = np.where(dpz > 0.0, off[:, 1] / np.maximum(dpz, 1e-300), -1.0) + dk
    out: FloatArray = np.where(slope >= _TINY, dpz + dzk, base)
    return out


def _gate_bound(p: FloatArray, gate: Gate, member: Member, base: FloatArray) -> FloatArray:
    """The best gate of one obstacle for one member (``base`` where no gate separates)."""
    e_lo, e_hi = gate
    kind, p1, p2 = member
    k_lo = p1 - p2[0] if kind == "ball" else p1
    k_hi = p1 + p2[0] if kind == "ball" else p2
    best = base.copy()
    for axis in (0, 1):
        other = 1 - axis
        swap = [axis, other]
        pa = p[:, swap]  # gate coordinate first
        mem: Member = (kind, p1[swap], p2[swap]) if kind == "box" else (kind, p1[swap], p2)
        width = e_hi[axis] - e_lo[axis]
        if width <= 4.0 * _TINY * (1.0 + abs(e_hi[axis])):
            continue
        for g in (e_lo[axis] + width * 1e-9, e_hi[axis] - width * 1e-9):
            valid = ((pa[:, 0] <= g) & (g <= k_lo[axis])) | ((pa[:, 0] >= g) & (g >= k_hi[axis]))
            if not valid.any():
                continue
            above = _side_above(pa, g, e_hi[other], mem, base)
            refl = pa * np.array([1.0, -1.0])
            below = _side_above(refl, g, -e_lo[other], _reflect(mem), base)
            best = np.where(valid, np.maximum(best, np.minimum(above, below)), best)
    return best


def gate_length(p: FloatArray, gates: list[Gate], members: list[Member]) -> FloatArray:
    """Lower bound ``(n,)`` on the length of a path from ``p`` ``(n, 2)`` to the target.

    Args:
        p: Positions in the plane.
        gates: The open boxes ``E`` the path avoids (see the module docstring).
        members: The target's members projected on the plane.

    Returns:
        The bound (``>= dist(p, target)``), scaled down by ``1e-9`` for rounding.
    """
    out = np.full(p.shape[0], np.inf)
    for member in members:
        base, _ = member_distance(p, member)
        best = base
        for gate in gates:
            best = np.maximum(best, _gate_bound(p, gate, member, base))
        out = np.minimum(out, best)
    res: FloatArray = out * (1.0 - _TINY)
    return res
