"""Exact minimum reach time ("time-optimal oracle") over a discrete action set.

For a reach-avoid problem (Definition 2 of the paper) and a start ``x0`` this module finds the
smallest ``t`` in ``{0, ..., T}`` such that some action sequence ``a_0 .. a_{t-1}`` drives
``x_{k+1} = f(x_k, u_{a_k})`` from ``x0`` into the target at step ``t`` while every visited
state ``x_0 .. x_t`` stays more than ``safety_margin`` away from the unsafe set (a state in both
the target and the unsafe set counts as unsafe; leaving the task's ``state_bounds`` or becoming
non-finite ends the episode without success, as in :class:`~spt_dgpq.envs.ReachAvoidEnv`). It
returns a witness (the action sequence, replayed with the dynamics' own ``step``) and a proof
flag: for a feasible result ``proved=True`` means no shorter sequence exists, for an infeasible
one that no sequence of length ``<= T`` exists.

Algorithm (see :func:`min_reach_time`)
--------------------------------------
Tree search over action sequences, vectorised with numpy over chunks of nodes, with

* an admissible *reach-time lower bound* ``h(x)`` (the smallest ``j`` for which a convex
  over-approximation of the ``j``-step reachable set from ``x`` may meet the target); a node at
  depth ``t`` is pruned when ``t + h(x)`` exceeds the current depth bound ``N``. The bound is

  - for :class:`~spt_dgpq.envs.LinearSystem`: a zonotope. With ``conv(U)`` the box hull of the
    action set (an interval ``[u_min, u_max]`` for one input), every state reachable in
    exactly ``j`` steps lies in ``Z_j(x) = A^j x + o_j + {sum_{i<j} A^i B diag(r) l_i :
    |l_i|_inf <= 1}`` with ``o_j = sum_{i<j} A^i B u_c`` (``u_c`` the box centre, ``r`` its
    half-widths), because ``x_j = A^j x + sum_i A^{j-1-i} B u_i`` is affine in the inputs.
    ``Z_j`` misses a convex target ``K`` if some unit direction ``d`` separates them:
    ``d.(A^j x + o_j) - sum_{i<j} |d.A^i B diag(r)|_1 > h_K(d)`` (``h_K`` the support
    function: ``d.c + r`` for a ball, ``sum_k max(d_k lo_k, d_k hi_k)`` for a box). The test
    uses a fixed set of template directions (the axes and a Fibonacci sphere) and, for balls,
    a few Frank-Wolfe iterations on ``min_{p in Z_j} |p - c|``, whose every iterate gives a
    valid separating direction; any direction gives a *sound* test, so the choice only
    affects the strength of pruning. Union targets are missed when every member is missed;
    for other target types nothing is pruned;
  - for :class:`~spt_dgpq.envs.PendulumDynamics`: interval arithmetic on ``(theta,
    theta_dot)`` with ``u`` in ``[u_min, u_max]`` (exact ranges of ``sin`` over intervals, the
    speed clip is monotone), and an exact box-versus-target test on the ``[cos, sin, w]``
    image of the box (balls and boxes in observation space);
  - for other dynamics: no bound (exhaustive search with exact de-duplication).

  Both bounds are *inclusion monotone*: the children of ``x`` lie in its one-step set, and the
  ``j``-step set of a point of the one-step set lies in the ``(j+1)``-step set of ``x``, so
  ``h(child) >= h(parent) - 1`` and the scan for a child's bound starts there.
  The unsafe set and the gaps between the discrete actions only *remove* trajectories, so
  ignoring them keeps the bound a lower bound: no node that can reach the target within the
  depth bound is ever pruned. Separation tests keep a margin of ``1e-9`` against round-off.
* an upper bound from a beam search (the ``beam_width`` nodes of lowest ``(h, distance)`` per
  depth), which is often equal to the root lower bound ``h(x0)``, in which case it is optimal
  without further search; a caller's ``upper_bound`` caps the search depth;
* iterative deepening on the depth bound ``N = h(x0), h(x0) + 1, ...`` (IDA*): each round is
  a depth-first search over chunks of at most ``chunk_size`` nodes (children sorted by
  ``h``); a round either finds a sequence of length ``N`` (optimal, since ``N - 1`` was refuted)
  or refutes ``N``. Memory is bounded by ``depth * |U| * chunk_size`` nodes;
* optional exact de-duplication of bitwise-identical states within a chunk (on by default for
  nonlinear dynamics, where speed clipping merges states; for generic linear systems two
  different sequences essentially never coincide). No state is ever merged with a merely
  *close* state: that would not be exact.

Arithmetic: the search steps states in batches; target and unsafe decisions for states within
``1e-9`` of a set boundary are re-made on the state replayed with the dynamics' scalar ``step``
(the environment's arithmetic), and the returned witness is always replayed that way. A
node budget (``max_nodes``) turns an unfinished search into ``proved=False`` (stated in
``method``), never into a silent approximation.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import multiprocessing as mp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.dynamics import Dynamics, LinearSystem, PendulumDynamics, as_control
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "OracleResult",
    "brute_force_min_reach_time",
    "min_reach_time",
    "min_reach_times",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Problem = tuple[ReachAvoidTask, Dynamics, FloatArray]

_EPS = 1e-9  # separation margin (prune only if the gap exceeds it) and boundary band
_INF_H = np.iinfo(np.int64).max // 4


@dataclass(frozen=True)
class OracleResult:
    """Result of an exact minimum-reach-time query.

    Attributes:
        steps: Minimum reach time, or ``None`` when no admissible sequence of length
            ``<= horizon`` was found.
        actions: Action indices (rows of the env's control array) of the witness,
            ``len(actions) == steps``; empty when infeasible.
        states: The witness trajectory ``(steps + 1, d)`` replayed with the dynamics' scalar
            ``step`` (``(1, d)``, the start, when infeasible).
        proved: For a feasible result, optimality is proven; for an infeasible one,
            infeasibility within the horizon is proven (exhaustively or by sound pruning).
            ``False`` when a node budget stopped the search (then ``steps`` is the best
            sequence found, an upper bound).
        nodes_expanded: Search nodes expanded (beam search included).
        method: How the answer was obtained (and, if not proved, why).
        lower_bound: Proven lower bound on the minimum reach time (``steps`` when proved
            feasible; ``horizon + 1`` when proved infeasible).
    """

    steps: int | None
    actions: tuple[int, ...]
    states: FloatArray
    proved: bool
    nodes_expanded: int
    method: str
    lower_bound: int = 0


# ============================================================================ problem setup


def _as_problem(env_or_problem: Any) -> Problem:
    obj = env_or_problem
    if isinstance(obj, tuple):
        if len(obj) != 3:
            raise ConfigError(
                "env_or_problem: expected a ReachAvoidEnv or a (task, dynamics, controls) tuple"
            )
        task, dynamics, controls = obj
    else:
        obj = getattr(obj, "unwrapped", obj)
        if not all(hasattr(obj, a) for a in ("task", "dynamics", "controls")):
            raise ConfigError(
                f"env_or_problem: expected a ReachAvoidEnv or a (task, dynamics, controls) "
                f"tuple (got {type(env_or_problem).__name__})"
            )
        task, dynamics, controls = obj.task, obj.dynamics, obj.controls
    if not isinstance(task, ReachAvoidTask):
        raise ConfigError(f"task: expected a ReachAvoidTask (got {type(task).__name__})")
    if not isinstance(dynamics, Dynamics):
        raise ConfigError(
            f"dynamics: expected a Dynamics implementation (got {type(dynamics).__name__})"
        )
    if dynamics.state_dim != task.dim:
        raise ConfigError(
            f"dynamics: state dimension {dynamics.state_dim} differs from the task's {task.dim}"
        )
    ctrl = as_control(controls, dynamics.control_dim)
    return task, dynamics, ctrl


def _check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"{name}: must be an integer (got {value!r})")
    if int(value) < minimum:
        raise ConfigError(f"{name}: must be >= {minimum} (got {value})")
    return int(value)


def _check_state(x0: ArrayLike, dim: int, name: str = "x0") -> FloatArray:
    try:
        x = np.array(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be a state vector of {dim} numbers") from None
    if x.shape != (dim,):
        raise ConfigError(f"{name}: expected shape ({dim},), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ConfigError(f"{name}: contains NaN or inf; pass a finite state")
    return x


# ============================================================================ lower bounds


class _NullBound:
    """No pruning information: ``h(x) = max(start, 1)``."""

    name = "none"

    def lower_bound(self, xs: FloatArray, start: IntArray, limit: int) -> IntArray:
        out: IntArray = np.where(start <= limit, start, _INF_H)
        return out


def _sphere_directions(d: int, n: int) -> FloatArray:
    """Deterministic unit directions: +-axes, +-pair diagonals (small d) and a spread set."""
    dirs: list[FloatArray] = []
    eye = np.eye(d)
    dirs.extend([eye, -eye])
    if d == 3:
        k = np.arange(n) + 0.5
        z = 1.0 - 2.0 * k / n
        rad = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        phi = k * math.pi * (3.0 - math.sqrt(5.0))
        dirs.append(np.stack([rad * np.cos(phi), rad * np.sin(phi), z], axis=1))
    elif d == 2:
        ang = np.arange(n) * (2 * math.pi / n)
        dirs.append(np.stack([np.cos(ang), np.sin(ang)], axis=1))
    elif d > 3:
        g = np.random.default_rng(20240607).standard_normal((n, d))
        dirs.append(g / np.linalg.norm(g, axis=1, keepdims=True))
    out: FloatArray = np.concatenate(dirs, axis=0)
    return out


class _ZonotopeBound:
    """Reach-time lower bound for ``x+ = Ad x + Bd u`` from zonotope over-approximations.

    See the module docstring for the soundness argument.
    """

    name = "zonotope"

    def __init__(
        self,
        ad: FloatArray,
        bd: FloatArray,
        controls: FloatArray,
        members: list[Ball | Box],
        horizon: int,
        n_dirs: int = 64,
        fw_iters: int = 8,
    ) -> None:
        d = ad.shape[0]
        m = bd.shape[1]
        hmax = max(horizon, 1)
        u_lo = controls.min(axis=0)
        u_hi = controls.max(axis=0)
        u_c = 0.5 * (u_lo + u_hi)
        u_r = 0.5 * (u_hi - u_lo)
        apow = np.empty((hmax + 1, d, d))
        apow[0] = np.eye(d)
        for j in range(1, hmax + 1):
            apow[j] = ad @ apow[j - 1]
        # generators g_{i,l} = A^i B_l r_l (i < hmax), flattened in order of i
        gens = np.einsum("ijk,kl->ilj", apow[:hmax], bd * u_r[None, :]).reshape(hmax * m, d)
        drift = apow[:hmax] @ (bd @ u_c)  # (hmax, d): A^i B u_c
        off = np.zeros((hmax + 1, d))
        off[1:] = np.cumsum(drift, axis=0)
        dirs = _sphere_directions(d, n_dirs)
        proj = np.abs(gens @ dirs.T).reshape(hmax, m, -1).sum(axis=1)  # (hmax, D)
        supp = np.zeros((hmax + 1, dirs.shape[0]))
        supp[1:] = np.cumsum(proj, axis=0)
        hk_list = []
        for mem in members:
            if isinstance(mem, Ball):
                hk_list.append(dirs @ mem.center + mem.radius)
            else:
                hk_list.append(np.maximum(dirs * mem.low, dirs * mem.high).sum(axis=1))
        n_mem = len(members)
        # threshold[j, member, dir]: the zonotope misses member at j if d.zc > threshold
        self._thr = (supp[:, None, :] + np.stack(hk_list)[None, :, :] + _EPS).reshape(
            hmax + 1, n_mem * dirs.shape[0]
        )
        self._dirs_t = np.ascontiguousarray(dirs.T)
        self._apow = apow
        self._off = off
        self._gens = gens  # (hmax*m, d)
        self._m = m
        self._n_mem = n_mem
        self._n_dir = dirs.shape[0]
        self._balls = [(i, mem) for i, mem in enumerate(members) if isinstance(mem, Ball)]
        self._fw_iters = fw_iters
        self.horizon = hmax

    def _centres(self, xs: FloatArray, j: IntArray) -> FloatArray:
        out: FloatArray = np.einsum("nij,nj->ni", self._apow[j], xs) + self._off[j]
        return out

    def _miss(self, xs: FloatArray, j: IntArray) -> NDArray[np.bool_]:
        """``True`` where ``Z_j(x)`` provably misses every target member."""
        zc = self._centres(xs, j)
        vals = zc @ self._dirs_t  # (n, D)
        n = xs.shape[0]
        thr = self._thr[j].reshape(n, self._n_mem, self._n_dir)
        sep = np.any(vals[:, None, :] > thr, axis=2)  # (n, n_mem)
        if self._balls and self._fw_iters > 0:
            undecided = ~sep
            for i, ball in self._balls:
                rows = np.flatnonzero(undecided[:, i])
                if rows.size:
                    sep[rows, i] = self._fw_miss(zc[rows], j[rows], ball)
        miss: NDArray[np.bool_] = np.all(sep, axis=1)
        return miss

    def _fw_miss(self, zc: FloatArray, j: IntArray, ball: Ball) -> NDArray[np.bool_]:
        """Frank-Wolfe on ``min_{p in Z} |p - c|``; ``True`` where a separation is certified.

        Iterates ``p`` stay in ``Z`` (upper bounds on the distance, used to stop early) and
        every direction ``w = (p - c)/|p - c|`` certifies ``dist >= w.zc - h_G(w) - w.c``.
        """
        n = zc.shape[0]
        m = self._m
        mask = (np.arange(self.horizon * m)[None, :] < (j * m)[:, None]).astype(np.float64)
        g = self._gens
        c = ball.center
        r = ball.radius + _EPS
        p = zc.copy()
        miss = np.zeros(n, dtype=bool)
        active = np.arange(n)
        for _ in range(self._fw_iters):
            q = p[active] - c
            nq = np.sqrt(np.einsum("ij,ij->i", q, q))
            close = nq <= r  # a point of Z inside the ball: may intersect
            keep = ~close
            active, q, nq = active[keep], q[keep], nq[keep]
            if active.size == 0:
                break
            w = q / nq[:, None]
            proj = (w @ g.T) * mask[active]  # (n, G)
            # support of the generator part in direction -w: sum |w.g|
            lb = np.einsum("ij,ij->i", w, zc[active] - c) - np.abs(proj).sum(axis=1)
            sep = lb > ball.radius + _EPS
            miss[active[sep]] = True
            keep = ~sep
            active, proj = active[keep], proj[keep]
            if active.size == 0:
                break
            # vertex of Z minimising w.p: zc - sum sign(w.g) g
            v = zc[active] - np.sign(proj) @ g
            pa = p[active]
            dvec = v - pa
            denom = np.einsum("ij,ij->i", dvec, dvec)
            num = -np.einsum("ij,ij->i", pa - c, dvec)
            gamma = np.clip(np.where(denom > 0, num / np.where(denom > 0, denom, 1.0), 0.0), 0, 1)
            p[active] = pa + gamma[:, None] * dvec
        return miss

    def lower_bound(self, xs: FloatArray, start: IntArray, limit: int) -> IntArray:
        """Smallest ``j`` in ``[start, limit]`` not refuted, else ``_INF_H``."""
        n = xs.shape[0]
        h = np.full(n, _INF_H, dtype=np.int64)
        j = np.maximum(start, 1).astype(np.int64)
        lim = min(limit, self.horizon)
        active = np.flatnonzero(j <= lim)
        while active.size:
            ja = j[active]
            miss = self._miss(xs[active], ja)
            found = active[~miss]
            h[found] = j[found]
            nxt = active[miss]
            j[nxt] += 1
            active = nxt[j[nxt] <= lim]
        return h


def _angle_contains(lo: FloatArray, hi: FloatArray, p: float) -> NDArray[np.bool_]:
    """Whether ``[lo, hi]`` contains ``p + 2 k pi`` for some integer ``k``."""
    two_pi = 2.0 * math.pi
    out: NDArray[np.bool_] = np.ceil((lo - p) / two_pi) <= np.floor((hi - p) / two_pi)
    return out


def _sin_range(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    sa, sb = np.sin(lo), np.sin(hi)
    s_lo = np.minimum(sa, sb)
    s_hi = np.maximum(sa, sb)
    s_hi = np.where(_angle_contains(lo, hi, 0.5 * math.pi), 1.0, s_hi)
    s_lo = np.where(_angle_contains(lo, hi, -0.5 * math.pi), -1.0, s_lo)
    wide = hi - lo >= 2.0 * math.pi
    return np.where(wide, -1.0, s_lo), np.where(wide, 1.0, s_hi)


class _PendulumBound:
    """Interval-arithmetic reach-time lower bound for :class:`PendulumDynamics`."""

    name = "interval"

    def __init__(
        self, dyn: PendulumDynamics, controls: FloatArray, members: list[Ball | Box]
    ) -> None:
        u = np.clip(controls[:, 0], -dyn.max_torque, dyn.max_torque)
        self._u_lo, self._u_hi = float(u.min()), float(u.max())
        self._ka = 3.0 * dyn.g / (2.0 * dyn.length)
        self._kb = 3.0 / (dyn.m * dyn.length**2)
        self._dt = dyn.dt
        self._vmax = dyn.max_speed
        self._members = members

    def _may_hit(
        self, a: FloatArray, b: FloatArray, wl: FloatArray, wh: FloatArray
    ) -> NDArray[np.bool_]:
        """Whether the image of ``[a, b] x [wl, wh]`` in ``[cos, sin, w]`` may meet the target."""
        hit = np.zeros(a.shape[0], dtype=bool)
        for mem in self._members:
            if isinstance(mem, Ball):
                c0, c1, c2 = (float(v) for v in mem.center)
                rho = math.hypot(c0, c1)
                phi = math.atan2(c1, c0)
                # |(cos th, sin th) - (c0, c1)|^2 = 1 + rho^2 - 2 rho cos(th - phi)
                cmax = np.maximum(np.cos(a - phi), np.cos(b - phi))
                cmax = np.where(_angle_contains(a, b, phi), 1.0, cmax)
                arc = np.maximum(1.0 + rho * rho - 2.0 * rho * cmax, 0.0)
                dw = np.maximum(np.maximum(wl - c2, c2 - wh), 0.0)
                hit |= arc + dw * dw <= (mem.radius + _EPS) ** 2
            else:
                s_lo, s_hi = _sin_range(a, b)
                c_lo, c_hi = _sin_range(a + 0.5 * math.pi, b + 0.5 * math.pi)
                lo, hi = mem.low - _EPS, mem.high + _EPS
                hit |= (
                    (c_hi >= lo[0])
                    & (c_lo <= hi[0])
                    & (s_hi >= lo[1])
                    & (s_lo <= hi[1])
                    & (wh >= lo[2])
                    & (wl <= hi[2])
                )
        return hit

    def lower_bound(self, xs: FloatArray, start: IntArray, limit: int) -> IntArray:
        """Smallest ``j`` in ``[start, limit]`` whose interval box may meet the target."""
        n = xs.shape[0]
        h = np.full(n, _INF_H, dtype=np.int64)
        start = np.maximum(start, 1)
        th = np.arctan2(xs[:, 1], xs[:, 0])
        a, b = th.copy(), th.copy()
        wl, wh = xs[:, 2].copy(), xs[:, 2].copy()
        active = np.flatnonzero(start <= limit)
        a, b, wl, wh = a[active], b[active], wl[active], wh[active]
        st = start[active]
        dt, ka, kb, vmax = self._dt, self._ka, self._kb, self._vmax
        pad = 1e-12
        for j in range(1, limit + 1):
            if active.size == 0:
                break
            s_lo, s_hi = _sin_range(a, b)
            wl = np.clip(wl + (ka * s_lo + kb * self._u_lo) * dt - pad, -vmax, vmax)
            wh = np.clip(wh + (ka * s_hi + kb * self._u_hi) * dt + pad, -vmax, vmax)
            a = a + wl * dt - pad
            b = b + wh * dt + pad
            if j < int(st.min()):
                continue
            hit = (st <= j) & self._may_hit(a, b, wl, wh)
            if hit.any():
                h[active[hit]] = j
                keep = ~hit
                active, a, b, wl, wh, st = (
                    active[keep],
                    a[keep],
                    b[keep],
                    wl[keep],
                    wh[keep],
                    st[keep],
                )
        return h


def _target_members(target: Any) -> list[Ball | Box] | None:
    if isinstance(target, (Ball, Box)):
        return [target]
    if isinstance(target, Union):
        out: list[Ball | Box] = []
        for mem in target.members:
            sub = _target_members(mem)
            if sub is None:
                return None
            out.extend(sub)
        return out
    return None


# ============================================================================ search engine


class _Chunk:
    """Nodes of one depth sharing a parent chunk (parent pointers give the paths)."""

    __slots__ = ("act", "depth", "h", "parent", "pidx", "xs")

    def __init__(
        self,
        xs: FloatArray,
        h: IntArray,
        depth: int,
        parent: _Chunk | None,
        pidx: IntArray,
        act: IntArray,
    ) -> None:
        self.xs = xs
        self.h = h
        self.depth = depth
        self.parent = parent
        self.pidx = pidx
        self.act = act

    def __len__(self) -> int:
        return int(self.xs.shape[0])

    def take(self, sel: IntArray | slice) -> _Chunk:
        return _Chunk(
            self.xs[sel], self.h[sel], self.depth, self.parent, self.pidx[sel], self.act[sel]
        )

    def path(self, i: int) -> list[int]:
        acts: list[int] = []
        node: _Chunk | None = self
        idx = i
        while node is not None and node.depth > 0:
            acts.append(int(node.act[idx]))
            idx = int(node.pidx[idx])
            node = node.parent
        acts.reverse()
        return acts


class _Found(Exception):
    def __init__(self, actions: list[int]) -> None:
        super().__init__()
        self.actions = actions


class _Budget(Exception):
    pass


class _Solver:
    """Precomputed search machinery for one problem and horizon."""

    def __init__(
        self,
        problem: Problem,
        horizon: int,
        dedup: bool | None,
        chunk_size: int,
        beam_width: int,
        max_nodes: int,
        prune: bool = True,
    ) -> None:
        task, dyn, ctrl = problem
        self.task = task
        self.dyn = dyn
        self.ctrl = ctrl
        self.k = ctrl.shape[0]
        self.horizon = horizon
        self.chunk_size = chunk_size
        self.beam_width = beam_width
        self.max_nodes = max_nodes
        self.nodes = 0
        self._margin = task.safety_margin
        self._linear = isinstance(dyn, LinearSystem)
        self.dedup = (not self._linear) if dedup is None else bool(dedup)
        members = _target_members(task.target)
        self.bound: _NullBound | _ZonotopeBound | _PendulumBound
        if not prune or members is None or horizon == 0:
            self.bound = _NullBound()
        elif isinstance(dyn, LinearSystem):
            self.bound = _ZonotopeBound(dyn.Ad, dyn.Bd, ctrl, members, horizon)
        elif isinstance(dyn, PendulumDynamics) and task.dim == 3:
            self.bound = _PendulumBound(dyn, ctrl, members)
        else:
            self.bound = _NullBound()
        if self._linear:
            assert isinstance(dyn, LinearSystem)
            self._adt = np.ascontiguousarray(dyn.Ad.T)
            self._bu = ctrl @ dyn.Bd.T  # (k, d)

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
        res: FloatArray = np.asarray(self.dyn.step_batch(rep, u), dtype=np.float64)
        return res

    def classify_scalar(self, x: FloatArray) -> tuple[bool, bool]:
        """``(hit, dead)`` with the env's scalar conventions."""
        task = self.task
        if not np.all(np.isfinite(x)):
            return False, True
        unsafe = float(task.unsafe_distance(x)) <= self._margin
        hit = (float(task.target_distance(x)) <= 0.0) and not unsafe
        oob = task.state_bounds is not None and bool(task.out_of_bounds(x))
        return hit, unsafe or (oob and not hit)

    def classify(
        self, xs: FloatArray, path_of: Callable[[int], list[int]], x0: FloatArray
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_], FloatArray]:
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
        band = finite & ((np.abs(td) <= _EPS) | (np.abs(ud) <= _EPS))
        for i in np.flatnonzero(band):
            traj = self.replay(x0, path_of(int(i)))
            h_i, d_i = self.classify_scalar(traj[-1])
            hit[i], dead[i] = h_i, d_i
        return hit, dead, np.where(finite, td, np.inf)

    def replay(self, x0: FloatArray, actions: Sequence[int]) -> FloatArray:
        out = [x0.copy()]
        x = x0.copy()
        for a in actions:
            x = np.asarray(self.dyn.step(x, self.ctrl[a]), dtype=np.float64)
            out.append(x)
        return np.array(out)

    def check_witness(self, x0: FloatArray, actions: Sequence[int]) -> bool:
        """The replayed witness is safe throughout and first enters the target at the end."""
        traj = self.replay(x0, actions)
        for t, x in enumerate(traj):
            hit, dead = self.classify_scalar(x)
            if dead or (hit and t < len(actions)):
                return False
            if t == len(actions):
                return hit
        return False

    # ---------------------------------------------------------------- expansion
    def expand(
        self, chunk: _Chunk, bound_n: int, x0: FloatArray
    ) -> tuple[_Chunk | None, int | None, FloatArray]:
        """Children of ``chunk`` that survive the depth bound, sorted by ``h``.

        Returns ``(children, hit_index, child_target_distance)``; ``hit_index`` is the first
        child (parent-major) that enters the target, if any.
        """
        n = len(chunk)
        self.nodes += n
        if self.nodes > self.max_nodes:
            raise _Budget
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
            _, first = np.unique(kids[keep], axis=0, return_index=True)
            keep = keep[np.sort(first)]
        start = np.maximum(chunk.h[pidx[keep]] - 1, 1)
        h = self.bound.lower_bound(kids[keep], start, remaining)
        ok = h <= remaining
        keep, h = keep[ok], h[ok]
        if keep.size == 0:
            return None, None, td
        order = np.lexsort((td[keep], h))
        keep, h = keep[order], h[order]
        child = _Chunk(kids[keep], h, depth, chunk, pidx[keep], act[keep])
        return child, None, td

    def _found_path(self, chunk: _Chunk, hit: int) -> list[int]:
        return [*chunk.path(hit // self.k), hit % self.k]

    # ---------------------------------------------------------------- searches
    def root(self, x0: FloatArray, h0: int) -> _Chunk:
        return _Chunk(
            x0[None, :].copy(),
            np.array([h0], dtype=np.int64),
            0,
            None,
            np.zeros(1, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
        )

    def beam(self, x0: FloatArray, h0: int, bound_n: int) -> list[int] | None:
        """Greedy beam search: a feasible sequence of length ``<= bound_n`` or ``None``."""
        chunk: _Chunk | None = self.root(x0, h0)
        while chunk is not None:
            child, hit, _ = self.expand(chunk, bound_n, x0)
            if hit is not None:
                return self._found_path(chunk, hit)
            if child is not None and len(child) > self.beam_width:
                child = child.take(slice(0, self.beam_width))
            chunk = child
        return None

    def dfs(self, x0: FloatArray, h0: int, bound_n: int) -> list[int] | None:
        """Depth-first search over chunks: any sequence of length ``<= bound_n``."""
        stack: list[_Chunk] = [self.root(x0, h0)]
        cs = self.chunk_size
        while stack:
            chunk = stack.pop()
            if len(chunk) > cs:
                stack.append(chunk.take(slice(cs, None)))
                chunk = chunk.take(slice(0, cs))
            child, hit, _ = self.expand(chunk, bound_n, x0)
            if hit is not None:
                return self._found_path(chunk, hit)
            if child is not None:
                stack.append(child)
        return None

    def solve(self, x0: FloatArray, upper_bound: int | None) -> OracleResult:
        self.nodes = 0
        hz = self.horizon
        cap = hz if upper_bound is None else min(hz, upper_bound)
        hit0, dead0 = self.classify_scalar(x0)
        trivial = np.array([x0])
        if dead0:
            return OracleResult(None, (), trivial, True, 0, "start is unsafe", cap + 1)
        if hit0:
            return OracleResult(0, (), trivial, True, 0, "start is in the target", 0)
        if cap == 0:
            return OracleResult(None, (), trivial, True, 0, "horizon 0", 1)
        h0 = int(self.bound.lower_bound(x0[None, :], np.ones(1, dtype=np.int64), cap)[0])
        name = f"IDA* with {self.bound.name} bound"
        if h0 > cap:
            return OracleResult(
                None, (), trivial, True, 0, f"root {self.bound.name} bound > {cap}", cap + 1
            )
        best: list[int] | None = None
        lb = h0
        try:
            if self.beam_width > 0:
                best = self.beam(x0, h0, cap)
            n_hi = cap if best is None else len(best) - 1
            for n_bound in range(h0, n_hi + 1):
                found = self.dfs(x0, h0, n_bound)
                if found is not None:
                    best = found
                    break
                lb = n_bound + 1
            else:
                lb = n_hi + 1
        except _Budget:
            msg = f"{name}: node budget {self.max_nodes} exhausted; not proved (lower bound {lb})"
            if best is None:
                return OracleResult(None, (), trivial, False, self.nodes, msg, lb)
            return self._result(x0, best, False, msg, lb)
        if best is None:
            return OracleResult(None, (), trivial, True, self.nodes, name, cap + 1)
        return self._result(x0, best, True, name, len(best))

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


# ============================================================================ public API


def _make_solver(
    problem: Problem,
    horizon: int | None,
    dedup: bool | None,
    chunk_size: int,
    beam_width: int,
    max_nodes: int,
) -> _Solver:
    hz = problem[0].horizon if horizon is None else _check_int(horizon, "horizon", 0)
    _check_int(chunk_size, "chunk_size", 1)
    _check_int(beam_width, "beam_width", 0)
    _check_int(max_nodes, "max_nodes", 1)
    if dedup is not None and not isinstance(dedup, bool):
        raise ConfigError(f"dedup: must be True, False or None (got {dedup!r})")
    return _Solver(problem, hz, dedup, chunk_size, beam_width, max_nodes)


def min_reach_time(
    env_or_problem: Any,
    x0: ArrayLike,
    horizon: int | None = None,
    upper_bound: int | None = None,
    *,
    dedup: bool | None = None,
    chunk_size: int = 8192,
    beam_width: int = 64,
    max_nodes: int = 200_000_000,
) -> OracleResult:
    """Exact minimum reach time from ``x0`` (see the module docstring for the algorithm).

    Args:
        env_or_problem: A :class:`~spt_dgpq.envs.ReachAvoidEnv` (a Gymnasium wrapper is
            unwrapped) or a ``(task, dynamics, controls)`` tuple.
        x0: Start state ``(d,)``.
        horizon: Largest admissible reach time ``T``; ``None`` uses ``task.horizon``.
        upper_bound: Only sequences of at most this many steps are searched (e.g. a learned
            policy's reach time); the answer is exact whenever the true minimum is
            ``<= upper_bound``, and "infeasible within ``min(horizon, upper_bound)``"
            otherwise.
        dedup: Merge bitwise-identical states within a chunk (``None``: only for nonlinear
            dynamics).
        chunk_size: Nodes expanded per vectorised step (memory ~ ``T * k * chunk_size``).
        beam_width: Beam width of the upper-bound search (0 disables it).
        max_nodes: Node budget; when exhausted the result has ``proved=False``.

    Returns:
        The :class:`OracleResult`.

    Raises:
        ConfigError: On a malformed problem, start or setting.
    """
    problem = _as_problem(env_or_problem)
    solver = _make_solver(problem, horizon, dedup, chunk_size, beam_width, max_nodes)
    x = _check_state(x0, problem[0].dim)
    ub = None if upper_bound is None else _check_int(upper_bound, "upper_bound", 0)
    return solver.solve(x, ub)


def _solve_many(
    problem: Problem, starts: FloatArray, horizon: int | None, options: dict[str, Any]
) -> list[OracleResult]:
    solver = _make_solver(problem, horizon, **options)
    return [solver.solve(x, None) for x in starts]


def min_reach_times(
    env: Any,
    starts: ArrayLike,
    horizon: int | None = None,
    jobs: int = 1,
    *,
    dedup: bool | None = None,
    chunk_size: int = 8192,
    beam_width: int = 64,
    max_nodes: int = 200_000_000,
) -> list[OracleResult]:
    """:func:`min_reach_time` for each row of ``starts`` ``(n, d)``.

    Args:
        env: As ``env_or_problem`` of :func:`min_reach_time`.
        starts: Start states ``(n, d)``.
        horizon: As in :func:`min_reach_time`.
        jobs: Worker processes (``1``: in-process; results are identical for any value).
        dedup: As in :func:`min_reach_time`.
        chunk_size: As in :func:`min_reach_time`.
        beam_width: As in :func:`min_reach_time`.
        max_nodes: Per-start node budget.

    Returns:
        One :class:`OracleResult` per start, in order.

    Raises:
        ConfigError: On malformed inputs.
    """
    problem = _as_problem(env)
    jobs = _check_int(jobs, "jobs", 1)
    arr = np.asarray(starts, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != problem[0].dim:
        raise ConfigError(f"starts: expected shape (n, {problem[0].dim}), got {arr.shape}")
    for i in range(arr.shape[0]):
        _check_state(arr[i], problem[0].dim, f"starts[{i}]")
    options: dict[str, Any] = {
        "dedup": dedup,
        "chunk_size": chunk_size,
        "beam_width": beam_width,
        "max_nodes": max_nodes,
    }
    _make_solver(problem, horizon, **options)  # validate before spawning
    n = arr.shape[0]
    if jobs == 1 or n <= 1:
        return _solve_many(problem, arr, horizon, options)
    n_parts = min(n, jobs * 8)
    parts = [np.arange(i, n, n_parts) for i in range(n_parts)]  # interleaved for balance
    out: list[OracleResult | None] = [None] * n
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, os.cpu_count() or jobs), mp_context=ctx) as ex:
        futs = [ex.submit(_solve_many, problem, arr[p], horizon, options) for p in parts]
        for p, fut in zip(parts, futs, strict=True):
            for i, res in zip(p, fut.result(), strict=True):
                out[int(i)] = res
    return [r for r in out if r is not None]


def brute_force_min_reach_time(
    env_or_problem: Any,
    x0: ArrayLike,
    horizon: int | None = None,
    max_sequences: int = 50_000_000,
) -> OracleResult:
    """Plain exhaustive enumeration (no pruning, no de-duplication), breadth first.

    Steps every live sequence with the dynamics' ``step_batch`` and stops at the first depth
    at which one enters the target. For tests on short horizons.

    Args:
        env_or_problem: As in :func:`min_reach_time`.
        x0: Start state ``(d,)``.
        horizon: ``None`` uses ``task.horizon``.
        max_sequences: Refuse problems with more than this many sequences of full length.

    Returns:
        The :class:`OracleResult` (always ``proved=True``).

    Raises:
        ConfigError: On malformed inputs or when ``k ** horizon > max_sequences``.
    """
    task, dyn, ctrl = _as_problem(env_or_problem)
    hz = task.horizon if horizon is None else _check_int(horizon, "horizon", 0)
    x = _check_state(x0, task.dim)
    k = ctrl.shape[0]
    if k**hz > max_sequences:
        raise ConfigError(
            f"horizon: {k}^{hz} sequences exceed max_sequences={max_sequences}; shorten it"
        )
    margin = task.safety_margin

    def status(xs: FloatArray) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        finite = np.all(np.isfinite(xs), axis=1)
        xsf = np.where(finite[:, None], xs, 0.0)
        unsafe = np.asarray(task.unsafe_distance(xsf)) <= margin
        hit = (np.asarray(task.target_distance(xsf)) <= 0.0) & ~unsafe & finite
        dead = unsafe | ~finite
        if task.state_bounds is not None:
            dead |= np.asarray(task.out_of_bounds(xsf), dtype=bool) & ~hit
        return hit, dead

    hit0, dead0 = status(x[None, :])
    if dead0[0]:
        return OracleResult(None, (), x[None, :], True, 0, "brute force: start unsafe", hz + 1)
    if hit0[0]:
        return OracleResult(0, (), x[None, :], True, 0, "brute force", 0)
    xs = x[None, :]
    seqs = np.zeros((1, 0), dtype=np.int64)
    nodes = 0
    for t in range(1, hz + 1):
        n = xs.shape[0]
        nodes += n
        kids = np.asarray(
            dyn.step_batch(np.repeat(xs, k, axis=0), np.tile(ctrl, (n, 1))), dtype=np.float64
        )
        kseq = np.concatenate(
            [np.repeat(seqs, k, axis=0), np.tile(np.arange(k), n)[:, None]], axis=1
        )
        hit, dead = status(kids)
        if hit.any():
            i = int(np.flatnonzero(hit)[0])
            acts = tuple(int(a) for a in kseq[i])
            traj = [x]
            for a in acts:
                traj.append(np.asarray(dyn.step(traj[-1], ctrl[a]), dtype=np.float64))
            return OracleResult(t, acts, np.array(traj), True, nodes, "brute force", t)
        xs, seqs = kids[~dead], kseq[~dead]
        if xs.shape[0] == 0:
            break
    return OracleResult(None, (), x[None, :], True, nodes, "brute force", hz + 1)
