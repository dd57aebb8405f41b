"""Refuting a depth bound at the root of a linear problem with a mixed-integer program.

For ``x+ = Ad x + Bd u`` and the discrete action set ``{u_1 .. u_k}``, "some action sequence
brings ``x0`` into the target member ``K`` at step ``N``" is the feasibility of

    lo_K <= Ad^N x0 + sum_{t<N} Ad^(N-1-t) Bd u_t <= hi_K,   u_t in {u_1 .. u_k},

a mixed-integer linear program (one integer per step for a scalar arithmetic-progression
action set such as ``{-1, 0, 1}``, else ``k`` binaries per step that sum to 1). The unsafe
set, the state bounds and "first entry" are left out, and a ball member is replaced by its
bounding box, which only adds solutions: an infeasible program proves that no admissible
sequence reaches the target at step ``N``, which is exactly what an IDA* round ``N`` must show
once the rounds below it are refuted. Unlike the zonotope bound (:mod:`.linear`), this sees
the *gaps* between the actions, which on plants with several states per input is often a
few steps.

Solved with HiGHS (:func:`scipy.optimize.milp`). Only a definite "infeasible" (status 2) is
used, with the target box widened by ``1e-6 (1 + |bound|)`` so that the solver's
tolerances and the rounding of the matrix powers cannot cut off a solution; a node or time
limit, or any other status, refutes nothing.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp

from spt_dgpq._checks import FloatArray
from spt_dgpq.sets import Ball, Box

__all__ = ["RootMilp"]

_WIDEN = 1e-6


class RootMilp:
    """Root refutations of IDA* rounds by MILP for one linear problem.

    Args:
        apow: Matrix powers ``Ad^j`` for ``j = 0 .. H`` ``(H + 1, d, d)``.
        bd: ``(d, m)`` input matrix.
        controls: The action set ``(k, m)``.
        members: Balls and boxes whose union is the target.
        node_limit: Branch-and-bound nodes per program (a deterministic work limit, so
            that results do not depend on the machine's load; a program stopped by it
            refutes nothing).
        time_limit: Seconds per program, a safety net only (same effect).
    """

    def __init__(
        self,
        apow: FloatArray,
        bd: FloatArray,
        controls: FloatArray,
        members: list[Ball | Box],
        node_limit: int = 2000,
        time_limit: float = 60.0,
    ) -> None:
        """Store the model and the members' boxes (args above)."""
        self._apow = apow
        self._bd = bd
        self._ctrl = controls
        self._time = time_limit
        self._nodes = node_limit
        self._boxes = [
            (m.low, m.high) if isinstance(m, Box) else (m.center - m.radius, m.center + m.radius)
            for m in members
        ]
        k = controls.shape[0]
        self._ap: tuple[float, float] | None = None
        if controls.shape[1] == 1 and k >= 2:
            u = np.sort(controls[:, 0])
            step = (u[-1] - u[0]) / (k - 1)
            if np.all(np.abs(u - (u[0] + step * np.arange(k))) <= 1e-12 * (1 + np.abs(u))):
                self._ap = (float(u[0]), float(step))  # u_t = a0 + step * i_t, i_t in 0..k-1
        self.programs = 0

    def _program(self, x0: FloatArray, n: int) -> tuple[FloatArray, FloatArray, Bounds, int]:
        """``(rows, offset, variable bounds, picks)``: ``x_n = rows.T @ v + offset``.

        The first ``d`` rows of the constraint matrix give ``x_n``; with binaries, ``picks``
        more rows (one per step) must equal 1.
        """
        gen = np.einsum("tij,jl->tli", self._apow[n - 1 :: -1][:n], self._bd)  # (n, m, d)
        offset = self._apow[n] @ x0
        k = self._ctrl.shape[0]
        if self._ap is not None:
            a0, step = self._ap
            offset = offset + a0 * gen[:, 0, :].sum(axis=0)
            return step * gen[:, 0, :], offset, Bounds(0.0, k - 1.0), 0
        coef = np.einsum("tmd,am->tad", gen, self._ctrl).reshape(n * k, -1)
        return coef, offset, Bounds(0.0, 1.0), n

    def refutes(self, x0: FloatArray, n: int) -> bool:
        """Whether no action sequence of length ``n`` ends in the target (proved by HiGHS)."""
        if n <= 0 or n >= self._apow.shape[0]:
            return False
        coef, offset, bounds, picks = self._program(x0, n)
        k = self._ctrl.shape[0]
        a = coef.T
        if picks:
            a = np.concatenate([a, np.kron(np.eye(picks), np.ones((1, k)))], axis=0)
        ones = np.ones(picks)
        for low, high in self._boxes:
            widen = _WIDEN * (1.0 + np.maximum(np.abs(low), np.abs(high)))
            lb = np.concatenate([low - widen - offset, ones])
            ub = np.concatenate([high + widen - offset, ones])
            self.programs += 1
            res = milp(
                np.zeros(a.shape[1]),
                constraints=[LinearConstraint(a, lb, ub)],
                integrality=np.ones(a.shape[1]),
                bounds=bounds,
                options={"time_limit": self._time, "node_limit": self._nodes},
            )
            if res.status != 2:  # feasible, or undecided: no refutation
                return False
        return True
