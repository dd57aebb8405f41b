"""The exact search: IDA* over action sequences with a beam upper bound and exact de-dup.

Iterative deepening on the depth bound ``N = h(x0), h(x0) + 1, ..., T``. Each round first
runs a beam search (the ``beam_width`` children of lowest ``(h, score)`` per depth; a beam 8
times narrower first, when ``beam_width >= 16``), which
usually finds a length-``N`` sequence at once (and, if it never had to drop a node, is itself
exhaustive), and otherwise an exhaustive depth-first search over chunks of at most
``chunk_size`` nodes, which finds one or refutes ``N``. Since every ``N' < N`` was refuted
before, a sequence found in round ``N`` is optimal. For the same reason a node at depth ``t``
of round ``N`` can only lie on a sequence of length exactly ``N``, so it is pruned unless the
bound chosen by :func:`make_bound` cannot rule out the target at exactly step ``N - t`` (the
one ``j`` tested; outside the rounds, e.g. the beam after an exhausted budget, nodes are pruned
when ``t + h(x) > N``). When a round's depth-first search passes ``milp_after`` nodes, the
bound's ``refutes_root`` (the MILP of linear systems) is asked once before it goes on.

Bitwise-identical states within a chunk are merged when de-duplication is on (see
:func:`auto_dedup`); states that are merely *close* are never merged. Target and unsafe
decisions within ``1e-9`` of a set boundary are re-made on the state replayed with the
dynamics' scalar ``step``, and the witness is always replayed and re-checked that way.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from spt_dgpq._checks import BoolArray, FloatArray, IntArray
from spt_dgpq.envs.dynamics import (
    Dynamics,
    LinearSystem,
    PendulumDynamics,
    is_user_dynamics,
    user_step,
    user_step_batch,
)
from spt_dgpq.oracle._common import (
    EPS,
    LowerBound,
    NullBound,
    OracleResult,
    Problem,
    is_linear,
    is_pendulum,
    target_members,
)
from spt_dgpq.oracle.declared import declared_bound
from spt_dgpq.oracle.linear import ZonotopeBound
from spt_dgpq.oracle.pendulum import PendulumBound
from spt_dgpq.tasks import ReachAvoidTask

__all__ = ["Budget", "Chunk", "Solver", "auto_dedup", "make_bound"]

_BOUND_CACHE: dict[tuple[Any, ...], tuple[ReachAvoidTask, Dynamics, LowerBound]] = {}
_BOUND_CACHE_SIZE = 8


def make_bound(task: ReachAvoidTask, dyn: Dynamics, ctrl: FloatArray, horizon: int) -> LowerBound:
    """The strongest available bound for the problem (cached: precomputation is O(T^2)).

    Linear systems get :class:`~spt_dgpq.oracle.linear.ZonotopeBound`, the
    pendulum :class:`~spt_dgpq.oracle.pendulum.PendulumBound`, other systems the
    bound of their declared ``step_box`` / ``max_step``
    (:func:`~spt_dgpq.oracle.declared.declared_bound`); targets other than balls,
    boxes and unions of them, and systems without a declaration, get no bound.
    """
    key: tuple[Any, ...] = (id(task), id(dyn), ctrl.tobytes(), ctrl.shape, horizon)
    if is_linear(dyn):
        assert isinstance(dyn, LinearSystem)
        key += (dyn.Ad.tobytes(), dyn.Bd.tobytes())
    hit = _BOUND_CACHE.get(key)
    if hit is not None and hit[0] is task and hit[1] is dyn:
        return hit[2]
    members = target_members(task.target)
    bound: LowerBound
    if members is None or horizon == 0:
        bound = NullBound()
    elif is_linear(dyn):
        assert isinstance(dyn, LinearSystem)
        bound = ZonotopeBound(dyn.Ad, dyn.Bd, ctrl, members, horizon)
    elif is_pendulum(dyn) and task.dim == 3:
        assert isinstance(dyn, PendulumDynamics)
        bound = PendulumBound(dyn, ctrl, members)
    else:
        bound = declared_bound(task, dyn, ctrl, members) or NullBound()
    if len(_BOUND_CACHE) >= _BOUND_CACHE_SIZE:
        _BOUND_CACHE.pop(next(iter(_BOUND_CACHE)))
    _BOUND_CACHE[key] = (task, dyn, bound)
    return bound


class Chunk:
    """Nodes of one depth sharing a parent chunk (parent pointers give the paths).

    Args:
        xs: States ``(n, d)``.
        h: Their reach-time lower bounds ``(n,)``.
        depth: Their depth (steps from the start).
        parent: The chunk of their parents (``None`` at the root).
        pidx: Index of each node's parent in ``parent``.
        act: The action that led to each node.
    """

    __slots__ = ("act", "depth", "h", "parent", "pidx", "xs")

    def __init__(
        self,
        xs: FloatArray,
        h: IntArray,
        depth: int,
        parent: Chunk | None,
        pidx: IntArray,
        act: IntArray,
    ) -> None:
        """Store the arrays (args above)."""
        self.xs = xs
        self.h = h
        self.depth = depth
        self.parent = parent
        self.pidx = pidx
        self.act = act

    def __len__(self) -> int:
        """Number of nodes."""
        return int(self.xs.shape[0])

    def take(self, sel: IntArray | slice) -> Chunk:
        """The nodes ``sel`` (same depth and parent chunk)."""
        return Chunk(
            self.xs[sel], self.h[sel], self.depth, self.parent, self.pidx[sel], self.act[sel]
        )

    def path(self, i: int) -> list[int]:
        """The action sequence from the root to node ``i``."""
        acts: list[int] = []
        node: Chunk | None = self
        idx = i
        while node is not None and node.depth > 0:
            acts.append(int(node.act[idx]))
            idx = int(node.pidx[idx])
            node = node.parent
        acts.reverse()
        return acts


class Budget(Exception):
    """The node or wall-clock budget is exhausted (caught by :meth:`Solver.solve`)."""


def auto_dedup(dyn: Dynamics, ctrl: FloatArray) -> bool:
    """Whether different sequences can end in the same state (then de-duplication pays).

    For ``x+ = A x + B u``, swapping two consecutive actions ``a, b`` gives the same state iff
    ``(A - I) B (u_a - u_b) = 0``; if that never holds, coincidences are accidental. Nonlinear
    dynamics (e.g. speed clipping) can merge states, so they always de-duplicate.
    """
    if not is_linear(dyn):
        return True
    assert isinstance(dyn, LinearSystem)
    bu = ctrl @ dyn.Bd.T  # (k, d)
    diffs = bu[:, None, :] - bu[None, :, :]
    swapped = diffs @ (dyn.Ad - np.eye(dyn.state_dim)).T
    scale = max(float(np.abs(bu).max()), 1e-300)
    k = ctrl.shape[0]
    off_diag = ~np.eye(k, dtype=bool)
    return bool(np.any(np.abs(swapped[off_diag]).max(axis=-1) <= 1e-12 * scale))


class Solver:
    """Precomputed search machinery for one problem and horizon.

    Args:
        problem: ``(task, dynamics, controls)``, validated.
        horizon: Largest admissible reach time.
        dedup: Merge bitwise-identical states; ``None``: :func:`auto_dedup`.
        chunk_size: Nodes expanded per vectorised step.
        beam_width: Beam width of the upper-bound search (0 disables it).
        max_nodes: Node budget per start.
        prune: Use the problem's lower bound (``False``: exhaustive search).
        max_seconds: Wall-clock budget per start (seconds, ``None``: none), checked where the
            node budget is (once per expanded chunk). When it runs out the result is
            unproved, like an exhausted node budget; a result that hit it depends on the
            machine's speed (one that did not is the same on every machine).
    """

    def __init__(
        self,
        problem: Problem,
        horizon: int,
        dedup: bool | None,
        chunk_size: int,
        beam_width: int,
        max_nodes: int,
        prune: bool = True,
        max_seconds: float | None = None,
    ) -> None:
        """Precompute the bound and the batched step (args above)."""
        task, dyn, ctrl = problem
        self.task = task
        self.dyn = dyn
        self.ctrl = ctrl
        self.k = ctrl.shape[0]
        self.horizon = horizon
        self.chunk_size = chunk_size
        self.beam_width = beam_width
        self.max_nodes = max_nodes
        #: DFS nodes of a round before the bound's ``refutes_root`` (the MILP) is consulted
        self.milp_after = 20_000
        self._max_nodes = max_nodes
        self.max_seconds = max_seconds
        #: ``time.perf_counter()`` deadline of the current start (``None``: no time budget)
        self.deadline: float | None = None
        #: what stopped the last search: ``"nodes"``, ``"time"`` or ``None``
        self.stopped: str | None = None
        self.nodes = 0
        self._margin = task.safety_margin
        self._linear = is_linear(dyn)
        self._user = is_user_dynamics(dyn)  # guarded calls: errors as one line, finite output
        self.dedup = auto_dedup(dyn, ctrl) if dedup is None else bool(dedup)
        self._base_bound: LowerBound = (
            NullBound() if not prune else make_bound(task, dyn, ctrl, horizon)
        )
        self.bound = self._base_bound
        if self._linear:
            assert isinstance(dyn, LinearSystem)
            self._adt = np.ascontiguousarray(dyn.Ad.T)
            self._bu = ctrl @ dyn.Bd.T  # (k, d)

    def prepare(self, starts: FloatArray) -> None:
        """Let the bound precompute per-start data for many starts at once (if it can)."""
        prepare = getattr(self._base_bound, "prepare", None)
        if prepare is not None:
            prepare(starts, self.horizon)

    # ---------------------------------------------------------------- primitives
    def step(self, xs: FloatArray) -> FloatArray:
        """All children, parent-major: ``(n * k, d)``."""
        n, d = xs.shape
        if self._linear:
            y = xs[:, 0, None] * self._adt[0]
            for i in range(1, d):
                y = y + xs[:, i, None] * self._adt[i]
            out: FloatArray = (y[:, None, :] + self._bu[None, :, :]).reshape(n * self.k, d)
            return out
        rep = np.repeat(xs, self.k, axis=0)
        u = np.tile(self.ctrl, (n, 1))
        if self._user:  # (rep and u are made for this call: no copies needed)
            return user_step_batch(self.dyn, rep, u, copy=False)
        res: FloatArray = np.asarray(self.dyn.step_batch(rep, u), dtype=np.float64)
        return res

    def classify_scalar(self, x: FloatArray, start: bool = False) -> tuple[bool, bool]:
        """``(hit, dead)`` with the env's scalar conventions.

        ``start``: the state bounds are only checked after a step (as in the env).
        """
        task = self.task
        if not np.all(np.isfinite(x)):
            return False, True
        unsafe = float(task.unsafe_distance(x)) <= self._margin
        hit = (float(task.target_distance(x)) <= 0.0) and not unsafe
        oob = (not start) and task.state_bounds is not None and bool(task.out_of_bounds(x))
        return hit, unsafe or (oob and not hit)

    def classify(
        self, xs: FloatArray, path_of: Callable[[int], list[int]], x0: FloatArray
    ) -> tuple[BoolArray, BoolArray, FloatArray]:
        """Vectorised ``(hit, dead, target_distance)``; boundary cases re-made on replays."""
        task = self.task
        finite = np.all(np.isfinite(xs), axis=1)
        xsf = np.where(finite[:, None], xs, 0.0)
        td = np.asarray(task.target_distance(xsf), dtype=np.float64)
        ud = np.asarray(task.unsafe_distance(xsf), dtype=np.float64) - self._margin
        unsafe = ud <= 0.0
        hit = (td <= 0.0) & ~unsafe & finite
        dead = unsafe | ~finite
        if task.state_bounds is not None:
            oob = np.asarray(task.out_of_bounds(xsf), dtype=bool)
            dead |= oob & ~hit
        band = finite & ((np.abs(td) <= EPS) | (np.abs(ud) <= EPS))
        for i in np.flatnonzero(band):
            traj = self.replay(x0, path_of(int(i)))
            h_i, d_i = self.classify_scalar(traj[-1])
            hit[i], dead[i] = h_i, d_i
        return hit, dead, np.where(finite, td, np.inf)

    def replay(self, x0: FloatArray, actions: Sequence[int]) -> FloatArray:
        """The trajectory ``(len(actions) + 1, d)`` under the dynamics' scalar ``step``."""
        out = [x0.copy()]
        x = x0.copy()
        for a in actions:
            if self._user:
                x = user_step(self.dyn, x, self.ctrl[a])
            else:
                x = np.asarray(self.dyn.step(x, self.ctrl[a]), dtype=np.float64)
            out.append(x)
        return np.array(out)

    def check_witness(self, x0: FloatArray, actions: Sequence[int]) -> bool:
        """The replayed witness is safe throughout and first enters the target at the end."""
        traj = self.replay(x0, actions)
        for t, x in enumerate(traj):
            hit, dead = self.classify_scalar(x, start=t == 0)
            if dead or (hit and t < len(actions)):
                return False
            if t == len(actions):
                return hit
        return False

    # ---------------------------------------------------------------- expansion
    def expand(
        self, chunk: Chunk, bound_n: int, x0: FloatArray, exact: bool = False
    ) -> tuple[Chunk | None, int | None, FloatArray]:
        """Children of ``chunk`` that survive the depth bound, sorted by ``h``.

        Returns ``(children, hit_index, child_target_distance)``; ``hit_index`` is the first
        child (parent-major) that enters the target, if any. ``exact``: every length below
        ``bound_n`` is refuted already, so a child at depth ``t`` only matters if the bound
        cannot rule out the target at *exactly* step ``bound_n - t`` (the only ``j`` tested).

        Raises:
            Budget: The node or the wall-clock budget is exhausted.
        """
        n = len(chunk)
        self.nodes += n
        if self.nodes > self.max_nodes:
            self.stopped = "nodes"
            raise Budget
        if self.deadline is not None and time.perf_counter() > self.deadline:
            self.stopped = "time"
            raise Budget
        kids = self.step(chunk.xs)
        pidx = np.repeat(np.arange(n, dtype=np.int64), self.k)
        act = np.tile(np.arange(self.k, dtype=np.int64), n)

        def path_of(i: int) -> list[int]:
            return [*chunk.path(int(pidx[i])), int(act[i])]

        hit, dead, td = self.classify(kids, path_of, x0)
        hits = np.flatnonzero(hit)
        if hits.size:
            return None, int(hits[0]), td
        depth = chunk.depth + 1
        remaining = bound_n - depth
        if remaining <= 0:
            return None, None, td
        keep = np.flatnonzero(~dead)
        if keep.size == 0:
            return None, None, td
        if self.dedup:
            rows = np.ascontiguousarray(kids[keep]).view(np.dtype((np.void, 8 * kids.shape[1])))
            _, first = np.unique(rows.ravel(), return_index=True)  # bitwise-identical states
            keep = keep[np.sort(first)]
        if exact:
            start = np.full(keep.size, remaining, dtype=np.int64)
        else:
            start = np.maximum(chunk.h[pidx[keep]] - 1, 1)
        h, score = self.bound.lower_bound(kids[keep], start, remaining)
        ok = h <= remaining
        keep, h, score = keep[ok], h[ok], score[ok]
        if keep.size == 0:
            return None, None, td
        order = np.lexsort((td[keep], score, h))
        keep, h = keep[order], h[order]
        child = Chunk(kids[keep], h, depth, chunk, pidx[keep], act[keep])
        return child, None, td

    def _found_path(self, chunk: Chunk, hit: int) -> list[int]:
        return [*chunk.path(hit // self.k), hit % self.k]

    # ---------------------------------------------------------------- searches
    def root(self, x0: FloatArray, h0: int) -> Chunk:
        """The one-node chunk of the start."""
        return Chunk(
            x0[None, :].copy(),
            np.array([h0], dtype=np.int64),
            0,
            None,
            np.zeros(1, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
        )

    def beam(
        self, x0: FloatArray, h0: int, bound_n: int, exact: bool = False
    ) -> tuple[list[int] | None, bool]:
        """Beam search for a sequence of length ``<= bound_n`` (``exact``: see :meth:`expand`).

        Returns ``(sequence or None, exhaustive)``; ``exhaustive`` is ``True`` when no node
        was ever cut from the beam, so that a failed beam search is a refutation.
        """
        chunk: Chunk | None = self.root(x0, h0)
        exhaustive = True
        while chunk is not None:
            child, hit, _ = self.expand(chunk, bound_n, x0, exact)
            if hit is not None:
                return self._found_path(chunk, hit), exhaustive
            if child is not None and len(child) > self.beam_width:
                child = child.take(self._diverse(child.xs, self.beam_width))
                exhaustive = False
            chunk = child
        return None, exhaustive

    def _diverse(self, xs: FloatArray, width: int) -> IntArray:
        """``width`` rows of ``xs`` (sorted best first): best per grid cell first, in order."""
        span = xs.max(axis=0) - xs.min(axis=0)
        cell = np.where(span > 0, span / 16.0, 1.0)
        keys = np.floor((xs - xs.min(axis=0)) / cell).astype(np.int64)
        rows = np.ascontiguousarray(keys).view(np.dtype((np.void, 8 * keys.shape[1]))).ravel()
        _, first = np.unique(rows, return_index=True)
        first = np.sort(first)
        if first.size >= width:
            return first[:width]
        rest = np.setdiff1d(np.arange(xs.shape[0]), first, assume_unique=True)
        return np.sort(np.concatenate([first, rest[: width - first.size]]))

    def dfs(self, x0: FloatArray, h0: int, bound_n: int, exact: bool = False) -> list[int] | None:
        """Depth-first search over chunks: any sequence of length ``<= bound_n``.

        ``exact``: every shorter length is refuted (see :meth:`expand`).
        """
        return self._dfs_run([self.root(x0, h0)], x0, bound_n, exact, None)

    def _dfs_run(
        self, stack: list[Chunk], x0: FloatArray, bound_n: int, exact: bool, stop_at: int | None
    ) -> list[int] | None:
        """Expand ``stack`` depth first: the first hit's sequence, else ``None``.

        ``None`` with an empty ``stack`` is a refutation; with ``stop_at``, the search also
        stops (``None``, the rest left on ``stack`` to be resumed) once
        ``self.nodes >= stop_at``.
        """
        cs = self.chunk_size
        while stack:
            if stop_at is not None and self.nodes >= stop_at:
                return None
            chunk = stack.pop()
            if len(chunk) > cs:
                stack.append(chunk.take(slice(cs, None)))
                chunk = chunk.take(slice(0, cs))
            child, hit, _ = self.expand(chunk, bound_n, x0, exact)
            if hit is not None:
                return self._found_path(chunk, hit)
            if child is not None:
                stack.append(child)
        return None

    def solve(self, x0: FloatArray, upper_bound: int | None) -> OracleResult:
        """The exact minimum reach time from ``x0`` (``upper_bound`` caps the depth)."""
        self.nodes = 0
        self.stopped = None
        if self.max_seconds is not None:
            self.deadline = time.perf_counter() + self.max_seconds
        hz = self.horizon
        cap = hz if upper_bound is None else min(hz, upper_bound)
        hit0, dead0 = self.classify_scalar(x0, start=True)
        trivial = np.array([x0])
        if dead0:
            return OracleResult(None, (), trivial, True, 0, "start is unsafe", cap + 1)
        if hit0:
            return OracleResult(0, (), trivial, True, 0, "start is in the target", 0)
        if cap == 0:
            return OracleResult(None, (), trivial, True, 0, "horizon 0", 1)
        for_start = getattr(self._base_bound, "for_start", None)
        self.bound = self._base_bound if for_start is None else for_start(x0, cap)
        h0 = int(self.bound.lower_bound(x0[None, :], np.ones(1, dtype=np.int64), cap)[0][0])
        name = f"IDA* with {self.bound.name} bound"
        if cap < hz:
            name += f" (depth capped at {cap} by upper_bound)"
        if h0 > cap:
            return OracleResult(None, (), trivial, True, 0, f"{name}: root bound > {cap}", cap + 1)
        return self._deepen(x0, h0, cap, name)

    def _deepen(self, x0: FloatArray, h0: int, cap: int, name: str) -> OracleResult:
        """The IDA* rounds ``N = h0 .. cap`` (then the budget fallback, if needed)."""
        lb = h0
        refute_root = getattr(self.bound, "refutes_root", None)
        try:
            for n_bound in range(h0, cap + 1):
                # cheap beam first (it usually finds the optimum), then the exhaustive
                # depth-first round, which either finds a sequence or refutes n_bound
                found, refuted = None, False
                if self.beam_width > 0:
                    found, refuted = self._beams(x0, h0, n_bound)
                if found is None and not refuted:
                    stack = [self.root(x0, h0)]
                    quota = None if refute_root is None else self.nodes + self.milp_after
                    found = self._dfs_run(stack, x0, n_bound, True, quota)
                    if found is None and stack and refute_root is not None:
                        # a long refutation: ask the MILP first (rounds below are refuted)
                        if not refute_root(x0, n_bound):
                            found = self._dfs_run(stack, x0, n_bound, True, None)
                if found is not None:
                    return self._result(x0, found, True, name, len(found))
                lb = n_bound + 1
        except Budget:
            return self._after_budget(x0, h0, cap, name, lb)
        return OracleResult(None, (), np.array([x0]), True, self.nodes, name, cap + 1)

    def _beams(self, x0: FloatArray, h0: int, bound_n: int) -> tuple[list[int] | None, bool]:
        """A beam 8 times narrower than ``beam_width`` first, then the full one if needed."""
        width = self.beam_width
        if width >= 16:
            self.beam_width = width // 8
            try:
                found, exhaustive = self.beam(x0, h0, bound_n, exact=True)
            finally:
                self.beam_width = width
            if found is not None or exhaustive:
                return found, exhaustive
        return self.beam(x0, h0, bound_n, exact=True)

    def _after_budget(self, x0: FloatArray, h0: int, cap: int, name: str, lb: int) -> OracleResult:
        """The best sequence a bounded beam search finds once a budget is spent.

        The beam gets ``100 * beam_width * k * (cap + 1)`` more nodes and, when a wall-clock
        budget is set, a tenth of ``max_seconds`` more time.
        """
        by_time = self.stopped == "time"
        if by_time:
            spent = f"wall-clock budget {self.max_seconds:g} s"
        else:
            spent = f"node budget {self.max_nodes}"
        msg = f"{name}: {spent} exhausted; not proved (lower bound {lb})"
        self.max_nodes = self.nodes + 100 * self.beam_width * self.k * (cap + 1)
        if self.max_seconds is not None:
            self.deadline = time.perf_counter() + 0.1 * self.max_seconds
        try:
            best = self.beam(x0, h0, cap)[0] if self.beam_width > 0 else None
        except Budget:
            best = None
        finally:
            self.max_nodes = self._max_nodes
            self.deadline = None
        if best is None:
            return OracleResult(None, (), np.array([x0]), False, self.nodes, msg, lb)
        if len(best) == lb:  # the fallback sequence meets the proven lower bound
            what = "wall-clock budget" if by_time else "node budget"
            return self._result(x0, best, True, f"{name} (beam after {what})", lb)
        return self._result(x0, best, False, msg, lb)

    def _result(
        self, x0: FloatArray, actions: list[int], proved: bool, method: str, lb: int
    ) -> OracleResult:
        if not self.check_witness(x0, actions):
            proved = False
            method += "; WARNING: witness failed the scalar replay"
        return OracleResult(
            len(actions),
            tuple(int(a) for a in actions),
            self.replay(x0, actions),
            proved,
            self.nodes,
            method,
            lb,
        )
