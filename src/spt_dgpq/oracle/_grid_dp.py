"""The grid solver's dynamic programming: the grid, the values, the greedy rollouts.

:class:`GridSolver` builds, for one problem, a fine grid (the given points per axis) and a
coarse one (``(n + 1) // 2`` per axis), classifies every node and every node's successor under
every action once (``step_batch`` in chunks of 65,536 rows, a loop over ``step`` when
``step_batch`` raises ``NotImplementedError``), runs the value iteration of :mod:`._grid_nb`
on both, and evaluates start values and greedy rollouts. The scheme and its conventions are
described in :mod:`spt_dgpq.oracle.grid`, the public entry point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import BoolArray, FloatArray, IntArray
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.dynamics import is_user_dynamics, user_step
from spt_dgpq.oracle import _grid_nb as nb
from spt_dgpq.oracle._common import Problem
from spt_dgpq.oracle.api import _brute_status, _brute_step
from spt_dgpq.oracle.search import Solver

__all__ = ["CHUNK", "Grid", "GridSolver", "Level", "Witness"]

#: Rows per ``step_batch`` call.
CHUNK = 65_536

KindArray = NDArray[np.int8]
#: A witness: its actions and its states ``(steps + 1, d)``.
Witness = tuple[tuple[int, ...], FloatArray]


class Grid:
    """A regular grid of ``points[i]`` nodes per axis over ``[low, high]`` (flat C order)."""

    def __init__(self, low: FloatArray, high: FloatArray, points: Sequence[int]) -> None:
        self.low = low
        self.high = high
        self.n = np.asarray(points, dtype=np.int64)
        self.h = (high - low) / (self.n - 1)
        d = self.n.size
        strides = np.ones(d, dtype=np.int64)
        for i in range(d - 2, -1, -1):
            strides[i] = strides[i + 1] * self.n[i + 1]
        self.strides = strides
        self.size = int(np.prod(self.n))
        bits = (np.arange(2**d)[:, None] >> np.arange(d)) & 1  # corner c: bit i = axis i upper
        self.offsets: IntArray = (bits @ strides).astype(np.int64)

    def nodes(self, a: int, b: int) -> FloatArray:
        """Coordinates of the nodes with flat indices ``a .. b - 1``, ``(b - a, d)``."""
        multi = (np.arange(a, b, dtype=np.int64)[:, None] // self.strides) % self.n
        xs: FloatArray = np.where(multi == self.n - 1, self.high, self.low + multi * self.h)
        return xs

    def locate(self, ys: FloatArray) -> tuple[BoolArray, IntArray, FloatArray]:
        """``(inside, base, frac)`` of finite rows ``ys`` (see :mod:`._grid_nb`)."""
        inside: BoolArray = np.all((ys >= self.low) & (ys <= self.high), axis=1)
        t = (np.where(inside[:, None], ys, self.low) - self.low) / self.h
        cell = np.clip(np.floor(t), 0, self.n - 2).astype(np.int64)
        frac: FloatArray = np.clip(t - cell, 0.0, 1.0)
        base: IntArray = cell @ self.strides
        return inside, base, frac


@dataclass(frozen=True)
class Level:
    """One grid and its value."""

    grid: Grid
    v: FloatArray
    live: BoolArray
    sweeps: int


class GridSolver:
    """The value on the fine and the coarse grid of one problem, and the rollouts."""

    def __init__(
        self,
        problem: Problem,
        horizon: int,
        low: FloatArray,
        high: FloatArray,
        points: Sequence[int],
    ) -> None:
        self.task, self.dyn, self.ctrl = problem
        self.k = int(self.ctrl.shape[0])
        self.horizon = horizon
        self.big = float(horizon + 1)
        self._user = is_user_dynamics(self.dyn)
        self._scalar = Solver(problem, horizon, False, 1, 0, 1, prune=False)  # the env's rules
        self.fine = self._solve(Grid(low, high, points))
        self.coarse = self._solve(Grid(low, high, [(p + 1) // 2 for p in points]))

    # ------------------------------------------------------------- stepping, classifying
    def step_rows(self, xs: FloatArray, us: FloatArray) -> FloatArray:
        """``step_batch`` of ``(n, d)`` rows in chunks (a loop over ``step`` if it is missing)."""
        out = np.empty_like(xs)
        for a in range(0, xs.shape[0], CHUNK):
            b = min(a + CHUNK, xs.shape[0])
            out[a:b] = self._step_chunk(xs[a:b], us[a:b])
        return out

    def _step_chunk(self, xs: FloatArray, us: FloatArray) -> FloatArray:
        try:
            return _brute_step(self.dyn, np.ascontiguousarray(xs), np.ascontiguousarray(us))
        except ConfigError as exc:
            if not isinstance(exc.__cause__, NotImplementedError):
                raise
        return np.array([self.step_one(x, u) for x, u in zip(xs, us, strict=True)])

    def step_one(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """The plant's scalar ``step`` (user code guarded)."""
        if self._user:
            return user_step(self.dyn, x, u)
        return np.asarray(self.dyn.step(x, u), dtype=np.float64)

    def successors(self, xs: FloatArray) -> FloatArray:
        """All successors of ``(n, d)`` states, state-major ``(n * k, d)``."""
        n = xs.shape[0]
        return self.step_rows(np.repeat(xs, self.k, axis=0), np.tile(self.ctrl, (n, 1)))

    def queries(self, grid: Grid, ys: FloatArray) -> tuple[KindArray, IntArray, FloatArray]:
        """Query ``(kind, base, frac)`` of states ``ys`` (the env's rules, then the grid)."""
        hit, dead = _brute_status(self.task, ys)
        ok = np.all(np.isfinite(ys), axis=1)
        inside, base, frac = grid.locate(np.where(ok[:, None], ys, grid.low))
        kind = np.where(hit, nb.HIT, np.where(dead | ~inside | ~ok, nb.DEAD, nb.INTERP))
        return kind.astype(np.int8), base, frac

    def q_values(self, level: Level, ys: FloatArray) -> FloatArray:
        """``V(y)`` of the level at states ``ys`` (0 in the target, ``big`` on failure)."""
        kind, base, frac = self.queries(level.grid, ys)
        g = level.grid
        return nb.interpolate(level.v, level.live, kind, base, frac, g.offsets, self.big)

    # ------------------------------------------------------------- the value
    def _solve(self, grid: Grid) -> Level:
        n, k, d = grid.size, self.k, grid.n.size
        node_kind = np.empty(n, dtype=np.int8)
        kind = np.empty(n * k, dtype=np.int8)
        base = np.zeros(n * k, dtype=np.int64)
        frac = np.zeros((n * k, d))
        per = max(CHUNK // k, 1)
        for a in range(0, n, per):
            b = min(a + per, n)
            xs = grid.nodes(a, b)
            hit, dead = _brute_status(self.task, xs)
            node_kind[a:b] = np.where(hit, nb.HIT, np.where(dead, nb.DEAD, nb.INTERP))
            kd, bs, fr = self.queries(grid, self.successors(xs))
            kind[a * k : b * k], base[a * k : b * k], frac[a * k : b * k] = kd, bs, fr
        v0 = np.where(node_kind == nb.HIT, 0.0, self.big)
        v, sweeps = nb.value_iteration(
            v0, node_kind, kind, base, frac, grid.offsets, self.big, k,
            max(self.horizon - 1, 0),
        )  # fmt: skip
        return Level(grid, v, node_kind != nb.DEAD, int(sweeps))

    def start_values(self, level: Level, xs: FloatArray) -> FloatArray:
        """``1 + min_a V(f(x0, a))`` per start ``(n,)``; ``inf`` above ``T``."""
        q = self.q_values(level, self.successors(xs)).reshape(-1, self.k)
        val = 1.0 + q.min(axis=1)
        out: FloatArray = np.where(val > self.horizon, np.inf, val)
        return out

    # ------------------------------------------------------------- rollouts
    def rollout(self, level: Level, xs: FloatArray) -> list[Witness | None]:
        """The greedy policy of ``level`` from each start ``(m, d)``, in lockstep.

        Returns:
            Per start, the witness ``(actions, states (steps + 1, d))`` or ``None``.
        """
        m = xs.shape[0]
        paths: list[list[tuple[int, FloatArray]]] = [[] for _ in range(m)]
        out: list[Witness | None] = [None] * m
        active = np.arange(m)
        cur = xs.copy()
        for _ in range(self.horizon):
            if active.size == 0:
                break
            q = self.q_values(level, self.successors(cur)).reshape(-1, self.k)
            choice = np.argmin(q, axis=1)  # the first smallest: the lowest action index
            hopeful = q[np.arange(active.size), choice] < self.big
            keep: list[int] = []
            for j in np.flatnonzero(hopeful):
                i = int(active[j])
                a = int(choice[j])
                x = self.step_one(cur[j], self.ctrl[a])
                paths[i].append((a, x))
                hit, dead = self._scalar.classify_scalar(x)
                if hit:
                    states = np.array([xs[i]] + [p[1] for p in paths[i]])
                    out[i] = (tuple(p[0] for p in paths[i]), states)
                elif not dead:
                    cur[j] = x
                    keep.append(int(j))
            active, cur = active[keep], cur[keep]
        return out
