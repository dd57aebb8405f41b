"""Reach-time lower bounds from a user system's declared step bounds.

A :class:`~spt_dgpq.envs.Dynamics` may declare (all optional, see its docstring)

* ``max_step``, ``(d,)``: ``|step(x, u)[i] - x[i]| <= max_step[i]``;
* ``max_step_norms``, pairs ``(coordinates, bound)``: the Euclidean norm of the change of
  those coordinates in one step is at most ``bound`` (e.g. ``[((0, 1), v * dt)]`` for a
  vehicle of speed ``v``);
* ``step_box(low, high, u) -> (low2, high2)``: an interval enclosure of the step over boxes.

All three say where the states reachable in ``j`` steps from ``x`` can lie:

* ``x + j D`` with ``D = {v : |v_i| <= max_step_i, |v_S| <= bound_S}``: it meets a target
  member's bounding box iff the per-coordinate gaps ``g`` satisfy ``g_i <= j max_step_i``
  and ``|g_S| <= j bound_S``, which gives the smallest such ``j`` in closed form;
* the boxes ``B_0 = {x}``, ``B_{i+1} = hull_a step_box(B_i, u_a)`` (by induction over the
  *discrete* actions), propagated for at most ``box_steps`` steps and then continued as
  ``B_r + (j - r) D`` in closed form;
* in the plane of a two-coordinate ``max_step_norms`` group, a path around the unsafe set
  (:mod:`~spt_dgpq.oracle.gates`), for unsafe members that are cylinders over the
  plane for the start at hand (their other coordinates contain every state reachable within
  the horizon, per the root's propagated boxes).

``h(x)`` is the smallest ``j`` allowed by every one of them. Ignoring the rest of the unsafe
set, the state bounds and the gaps between actions only adds trajectories, so ``h`` is a
lower bound. A child's scan starts at ``h(parent) - 1`` with no monotonicity assumption on
the enclosure: the child's true reach time is at least the parent's minus one.

:func:`declared_bound` validates the declarations (shape, sign, NaN) and spot-checks them
against ``step`` on sample states, so that a wrong declaration fails with a
:class:`~spt_dgpq.ConfigError` instead of "proving" a wrong optimum. The check cannot cover
every state: soundness remains the declaring class's promise.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from spt_dgpq._checks import BoolArray, FloatArray, IntArray
from spt_dgpq.envs.dynamics import Dynamics, call_user
from spt_dgpq.oracle import _declared_nb as _nb
from spt_dgpq.oracle._common import EPS, INF_H, LowerBound, target_members
from spt_dgpq.oracle.declarations import (
    Group,
    check_max_step,
    check_max_step_norms,
    check_step_box,
    max_step_norms_of,
    max_step_of,
    probe_states,
)
from spt_dgpq.oracle.gates import Gate, Member
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask

__all__ = ["DeclaredBound", "declared_bound"]

_REL_TOL = 1e-12  # declared bounds are inflated by this (rounding of the closed forms)


def _member_boxes(members: list[Ball | Box]) -> tuple[FloatArray, FloatArray]:
    """Bounding boxes ``(n_mem, d)`` of the members, widened by ``EPS``."""
    lo = [m.low if isinstance(m, Box) else m.center - m.radius for m in members]
    hi = [m.high if isinstance(m, Box) else m.center + m.radius for m in members]
    return np.array(lo) - EPS, np.array(hi) + EPS


def _box_hits(
    lo: FloatArray, hi: FloatArray, members: list[Ball | Box]
) -> tuple[BoolArray, FloatArray]:
    """Rows whose box may meet a member, and a score (squared gap of the box centre)."""
    hit = np.zeros(lo.shape[0], dtype=bool)
    score = np.full(lo.shape[0], np.inf)
    mid = 0.5 * (lo + hi)
    for m in members:
        if isinstance(m, Box):
            k_lo, k_hi = m.low - EPS, m.high + EPS
            hit |= np.all((lo <= k_hi) & (hi >= k_lo), axis=1)
            gap = np.maximum(np.maximum(k_lo - mid, mid - k_hi), 0.0)
            score = np.minimum(score, np.einsum("ij,ij->i", gap, gap))
        else:
            near = np.clip(m.center, lo, hi) - m.center
            hit |= np.einsum("ij,ij->i", near, near) <= (m.radius + EPS) ** 2
            off = mid - m.center
            score = np.minimum(score, np.einsum("ij,ij->i", off, off) - m.radius**2)
    return hit, score


class DeclaredBound:
    """``h(x)`` from the declared step bounds (see the module docstring).

    Args:
        task: The task (its target, unsafe set and safety margin).
        dyn: The system.
        controls: The action set ``(k, m)``.
        members: Balls and boxes whose union is the target.
        max_step: Validated ``max_step`` or ``None``.
        groups: Validated ``max_step_norms`` (possibly empty).
        step_box: Whether to propagate ``step_box`` boxes.
        box_steps: Steps of box propagation before the closed-form continuation (when
            ``max_step`` or ``max_step_norms`` is declared).
    """

    def __init__(
        self,
        task: ReachAvoidTask,
        dyn: Dynamics,
        controls: FloatArray,
        members: list[Ball | Box],
        max_step: FloatArray | None,
        groups: list[Group],
        step_box: bool,
        box_steps: int = 3,
    ) -> None:
        """Precompute the closed-form pieces (args above)."""
        d = task.dim
        parts = [
            n
            for n, on in (
                ("step_box", step_box),
                ("max_step", max_step is not None),
                ("max_step_norms", bool(groups)),
            )
            if on
        ]
        self.name = "declared " + " + ".join(parts)
        self._task = task
        self._dyn: Any = dyn
        self._ctrl = controls
        self._members = members
        self._delta = np.full(d, np.inf) if max_step is None else max_step * (1.0 + _REL_TOL)
        self._groups = [(np.array(idx), bound * (1.0 + _REL_TOL)) for idx, bound in groups]
        self._closed = max_step is not None or bool(groups)
        self._box = step_box
        self._box_steps = box_steps if self._closed else 1 << 30
        self._k_lo, self._k_hi = _member_boxes(members)
        self._planes = [(np.array(idx), b) for idx, b in self._groups if len(idx) == 2]
        unsafe = target_members(task.unsafe) or []
        boxes = [(u.low, u.high) for u in unsafe if isinstance(u, Box)]
        self._u_lo = np.array([b[0] for b in boxes], dtype=np.float64).reshape(-1, d)
        self._u_hi = np.array([b[1] for b in boxes], dtype=np.float64).reshape(-1, d)
        width = max((len(idx) for idx, _ in self._groups), default=0)
        self._g_idx = np.full((len(self._groups), width), -1, dtype=np.int64)
        for gi, (idx, _) in enumerate(self._groups):
            self._g_idx[gi, : len(idx)] = idx
        self._g_bound = np.array([b for _, b in self._groups], dtype=np.float64)
        self._gates: list[tuple[IntArray, float, FloatArray, FloatArray]] = []  # packed
        self._hulls: dict[tuple[bytes, int], tuple[FloatArray, FloatArray]] = {}

    # ------------------------------------------------------------------ closed forms
    def _steps_from_boxes(self, lo: FloatArray, hi: FloatArray) -> FloatArray:
        """Fractional ``j`` (``(n,)``) with ``[lo, hi] + j D`` meeting a member's box."""
        out: FloatArray = _nb.steps_rows(
            np.ascontiguousarray(lo, dtype=np.float64),
            np.ascontiguousarray(hi, dtype=np.float64),
            self._k_lo,
            self._k_hi,
            self._delta,
            self._g_idx,
            self._g_bound,
        )
        return out

    def _gate_steps(self, xs: FloatArray, high: FloatArray | None = None) -> FloatArray:
        """Fractional ``j`` from the obstacle gates of the current start (0 without).

        From the states ``xs``, or from anywhere in the boxes ``[xs, high]``.
        """
        steps = np.zeros(xs.shape[0])
        for idx, bound, gates, members in self._gates:
            lo = np.ascontiguousarray(xs[:, idx], dtype=np.float64)
            top = lo if high is None else np.ascontiguousarray(high[:, idx], dtype=np.float64)
            length = _nb.gate_rows(lo, top, gates, members)
            with np.errstate(divide="ignore", invalid="ignore"):
                steps = np.maximum(steps, np.where(length > 0.0, length / bound, 0.0))
        return steps

    # ------------------------------------------------------------------ per start
    def _propagate(self, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One step of the boxes: the hull over the actions, clipped by ``max_step``."""
        n, d = lo.shape
        k = self._ctrl.shape[0]
        a_lo, a_hi = call_user(  # an exception in user code: one line
            self._dyn,
            "step_box",
            f"on a batch of {n * k} boxes",
            np.repeat(lo, k, axis=0),
            np.repeat(hi, k, axis=0),
            np.tile(self._ctrl, (n, 1)),
        )
        new_lo = np.asarray(a_lo, dtype=np.float64).reshape(n, k, d).min(axis=1)
        new_hi = np.asarray(a_hi, dtype=np.float64).reshape(n, k, d).max(axis=1)
        new_lo = np.maximum(new_lo, lo - self._delta)
        new_hi = np.minimum(new_hi, hi + self._delta)
        return self._cut(new_lo, new_hi)

    def _cut(self, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The hull of the live part of the boxes (rows with none get ``lo > hi``).

        Where a box lies inside an unsafe box ``U`` in every coordinate but ``c``, its states
        with ``x_c`` in ``[U_lo_c - margin, U_hi_c + margin]`` are unsafe (their distance to
        ``U`` is the gap in ``c``); what is left is an interval's complement, whose hull
        shrinks when the box reaches past only one side.
        """
        lo = np.ascontiguousarray(lo, dtype=np.float64)
        hi = np.ascontiguousarray(hi, dtype=np.float64)
        if self._u_lo.shape[0]:
            _nb.cut_rows(lo, hi, self._u_lo, self._u_hi, float(self._task.safety_margin))
        return lo, hi

    def _reach_hulls(self, xs: FloatArray, limit: int) -> tuple[FloatArray, FloatArray]:
        """Boxes ``(n, d)`` containing every state reachable from each row within ``limit``."""
        if not self._box:
            with np.errstate(invalid="ignore"):
                return xs - limit * self._delta, xs + limit * self._delta
        lo, hi = xs.copy(), xs.copy()
        r_lo, r_hi = lo.copy(), hi.copy()
        live = np.arange(xs.shape[0])
        for _ in range(limit):
            lo, hi = self._propagate(lo, hi)
            ok = ~np.any(lo > hi, axis=1)  # else nothing survives: the hull so far is final
            live, lo, hi = live[ok], lo[ok], hi[ok]
            if live.size == 0:
                break
            r_lo[live] = np.minimum(r_lo[live], lo)
            r_hi[live] = np.maximum(r_hi[live], hi)
        return r_lo, r_hi

    def prepare(self, xs: FloatArray, limit: int) -> None:
        """Compute the reach hulls of many starts at once (vectorised) for :meth:`for_start`."""
        if not self._planes or xs.shape[0] == 0:
            return
        r_lo, r_hi = self._reach_hulls(xs, limit)
        self._hulls = {
            (x.tobytes(), limit): (r_lo[i], r_hi[i]) for i, x in enumerate(np.asarray(xs))
        }

    def _reach_hull(self, x0: FloatArray, limit: int) -> tuple[FloatArray, FloatArray]:
        """A box containing every state reachable from ``x0`` within ``limit`` steps."""
        hit = self._hulls.get((x0.tobytes(), limit))
        if hit is not None:
            return hit
        r_lo, r_hi = self._reach_hulls(x0[None, :], limit)
        return r_lo[0], r_hi[0]

    def _plane_gates(
        self, idx: IntArray, bound: float, r_lo: FloatArray, r_hi: FloatArray
    ) -> list[Gate]:
        """Gates of the unsafe members that are cylinders over the plane ``idx``."""
        unsafe = target_members(self._task.unsafe) or []
        d = self._task.dim
        rest = np.setdiff1d(np.arange(d), idx)
        shrink = max(0.5 * bound - self._task.safety_margin, 0.0)
        gates: list[Gate] = []
        for u in unsafe:
            if isinstance(u, Box):
                if np.all(u.low[rest] <= r_lo[rest]) and np.all(r_hi[rest] <= u.high[rest]):
                    e_lo, e_hi = u.low[idx] + shrink, u.high[idx] - shrink
                    if np.all(e_hi - e_lo > 1e-9 * (1.0 + np.abs(e_hi))):
                        gates.append((e_lo, e_hi))
            elif rest.size == 0:
                rad = u.radius + self._task.safety_margin - 0.5 * bound
                if rad > 0.0:
                    half = np.array([0.5 * rad, 0.5 * math.sqrt(3.0) * rad]) * (1.0 - 1e-9)
                    c = u.center[idx]
                    gates.append((c - half, c + half))
                    gates.append((c - half[::-1], c + half[::-1]))
        return gates

    def for_start(self, x0: FloatArray, limit: int) -> DeclaredBound:
        """This bound with the obstacle gates valid for searches from ``x0`` (``limit`` steps)."""
        if not self._planes:
            return self
        r_lo, r_hi = self._reach_hull(x0, limit)
        out = copy.copy(self)
        out._gates = []
        for idx, bound in self._planes:
            gates = self._plane_gates(idx, bound, r_lo, r_hi)
            if gates:
                members: list[Member] = [
                    ("box", m.low[idx] - EPS, m.high[idx] + EPS)
                    if isinstance(m, Box)
                    else ("ball", m.center[idx], np.array([m.radius + EPS]))
                    for m in self._members
                ]
                out._gates.append((idx, bound, *_nb.pack(gates, members)))
        return out

    # ------------------------------------------------------------------ the bound
    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        """Smallest ``j`` in ``[start, limit]`` allowed by every declaration (else ``INF_H``)."""
        n = xs.shape[0]
        h = np.full(n, INF_H, dtype=np.int64)
        frac = np.maximum(self._steps_from_boxes(xs, xs), self._gate_steps(xs))
        cheap = np.maximum(np.ceil(frac), 1.0)
        first = np.maximum(start, np.minimum(cheap, limit + 1).astype(np.int64))
        active = np.flatnonzero(first <= limit)
        if not self._box:
            h[active] = first[active]
            return h, frac
        lo, hi = xs[active].copy(), xs[active].copy()
        for j in range(1, min(limit, self._box_steps) + 1):
            if active.size == 0:
                break
            lo, hi = self._propagate(lo, hi)
            keep = ~np.any(lo > hi, axis=1)  # empty: every trajectory is dead by step j
            test = np.flatnonzero(keep & (first[active] <= j))
            if test.size:
                hit, _ = _box_hits(lo[test], hi[test], self._members)
                rows = test[hit]
                h[active[rows]] = j
                keep[rows] = False
            if self._closed and j < limit and keep.any():
                # not in the target by step j: at least j + ahead(B_j) steps in all
                ok = np.flatnonzero(keep)
                ahead = np.maximum(
                    self._steps_from_boxes(lo[ok], hi[ok]), self._gate_steps(lo[ok], hi[ok])
                )
                later = np.minimum(j + np.maximum(np.ceil(ahead), 1.0), limit + 1)
                first[active[ok]] = np.maximum(first[active[ok]], later.astype(np.int64))
            keep &= first[active] <= limit
            active, lo, hi = active[keep], lo[keep], hi[keep]
        if active.size and limit > self._box_steps:
            h[active] = first[active]  # max over the propagated steps of j + ahead(B_j)
        return h, frac


def declared_bound(
    task: ReachAvoidTask, dyn: Dynamics, ctrl: FloatArray, members: list[Ball | Box]
) -> LowerBound | None:
    """The bound from ``dyn``'s declarations (validated and spot-checked), or ``None``.

    Raises:
        ConfigError: A malformed or violated declaration (naming ``max_step``,
            ``max_step_norms`` or ``step_box``).
    """
    delta = max_step_of(dyn)
    groups = max_step_norms_of(dyn)
    has_box = getattr(dyn, "step_box", None) is not None
    if delta is None and not groups and not has_box:
        return None
    xs = probe_states(task, dyn.state_dim)
    if delta is not None:
        check_max_step(dyn, ctrl, delta, xs)
    if groups:
        check_max_step_norms(dyn, ctrl, groups, xs)
    if has_box:
        check_step_box(dyn, ctrl, xs)
    return DeclaredBound(task, dyn, ctrl, members, delta, groups, has_box)
