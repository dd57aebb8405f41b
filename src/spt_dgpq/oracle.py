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

Algorithm
---------
Tree search over action sequences, vectorised with numpy over chunks of nodes, with

* an admissible *reach-time lower bound* ``h(x)``: the smallest ``j`` for which a convex
  over-approximation of the ``j``-step reachable set from ``x`` may meet the target. A node at
  depth ``t`` is pruned when ``t + h(x)`` exceeds the current depth bound ``N``.

  - :class:`~spt_dgpq.envs.LinearSystem` (zonotopes). With ``conv(U)`` replaced by its box
    hull ``u_c + diag(r) [-1, 1]^m`` (the interval ``[u_min, u_max]`` for one input),
    ``x_j = A^j x + sum_{i<j} A^i B u_{j-1-i}`` is affine in the inputs, so every state
    reachable in exactly ``j`` steps lies in the zonotope
    ``Z_j(x) = A^j x + o_j + {sum_{i<j} A^i B diag(r) l_i : |l_i|_inf <= 1}`` with
    ``o_j = sum_{i<j} A^i B u_c``. ``Z_j`` misses a convex target ``K`` if a unit direction
    ``w`` separates them, ``w.(A^j x + o_j) - sum_{i<j} |w.A^i B diag(r)|_1 > h_K(w)``, with
    the support function ``h_K(w) = w.c + r`` (ball) or ``sum_k max(w_k lo_k, w_k hi_k)``
    (box); the test keeps an absolute (``1e-9``) and a relative (``1e-10``) margin. *Any*
    ``w`` gives a sound test; the directions tried are 256 templates per ``j`` (axes and a
    Fibonacci sphere, mapped by the whitening transform of ``Z_j``'s generator Gram matrix
    so that they are dense where its support function turns fast) and, for balls, a few
    Frank-Wolfe iterations on ``min_{p in Z_j} |p - c|`` started at the best template's
    vertex (every iterate ``p`` gives the direction ``(p - c)/|p - c|``, and
    ``|p - c| <= r`` proves an intersection, which ends the test).
  - :class:`~spt_dgpq.envs.PendulumDynamics` (affine arithmetic): the set reachable in
    ``(theta, theta_dot)`` is enclosed in a 2-D zonotope propagated step by step, ``sin``
    being replaced by an exact affine enclosure over the zonotope's angle range (secant slope
    plus an error generator), ``u`` by its interval, and the speed clip (monotone) applied
    to the speed's interval hull when the range reaches it. A ball target in observation
    space, ``|[cos, sin, w] - c| <= r``, is contained in ellipses in ``(theta, w)`` that are
    tested exactly against the zonotope (polygon distance); box targets use the interval
    hull. See :class:`_PendulumBound`.
  - Union targets are missed when every member is missed; other targets, other dynamics and
    subclasses that override ``step`` get no bound (exhaustive search with
    de-duplication).

  Both bounds are *inclusion monotone*: a child lies in its parent's one-step set, and the
  ``j``-step set of a point of the parent's one-step set lies in the parent's
  ``(j+1)``-step set, so ``h(child) >= h(parent) - 1`` and a child's scan starts there.
  The unsafe set and the gaps between the discrete actions only *remove* trajectories, so
  ignoring them keeps ``h`` a lower bound: **no node that can reach the target within the
  depth bound is ever pruned**.
* iterative deepening (IDA*) on the depth bound ``N = h(x0), h(x0) + 1, ..., T``. Each round
  first runs a beam search (the ``beam_width`` children of lowest ``(h, score)`` per depth,
  ``score`` measuring how deep the relaxed reachable set reaches into the target), which
  usually finds a length-``N`` sequence at once (and, if it never had to drop a node, is
  itself exhaustive), and otherwise an exhaustive depth-first search over chunks of at most
  ``chunk_size`` nodes, which finds one or refutes ``N``. Since every ``N' < N`` was refuted
  before, a sequence found in round ``N`` is optimal. Memory is bounded by about
  ``T * |U| * chunk_size`` nodes. ``upper_bound`` (e.g. a learned policy's reach time) caps
  ``N``;
* exact de-duplication of bitwise-identical states within a chunk, where sequences can
  coincide: nonlinear dynamics (speed clipping merges states) and linear systems in which
  swapping two actions gives the same state (``(A - I) B (u_a - u_b) = 0``, e.g.
  integrators). States that are merely *close* are never merged: that would not be exact.

Arithmetic: the search steps states in batches; target and unsafe decisions for states within
``1e-9`` of a set boundary are re-made on the state replayed with the dynamics' scalar ``step``
(the environment's arithmetic), and the returned witness is always replayed and re-checked
that way. A node budget (``max_nodes``) turns an unfinished search into ``proved=False`` (said
in ``method``, with the best sequence found and the proven lower bound), never into a silent
approximation.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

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
_REL = 1e-10  # relative separation margin (round-off in long sums and matrix powers)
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

    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        h: IntArray = np.where(start <= limit, np.maximum(start, 1), _INF_H)
        return h, np.zeros(xs.shape[0])


def _sphere_directions(d: int, n: int) -> FloatArray:
    """Deterministic unit directions: the +-axes and ``n`` spread ones (Fibonacci in 3-D)."""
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
        n_dirs: int = 256,
        fw_iters: int = 4,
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
        base = _sphere_directions(d, n_dirs)
        sizes = [
            mem.radius if isinstance(mem, Ball) else 0.5 * float(np.mean(mem.high - mem.low))
            for mem in members
        ]
        ridge = max(float(np.mean(sizes)) ** 2 / 5.0, 1e-12)
        n_dir = base.shape[0]
        n_mem = len(members)
        # template directions adapted to the shape of each j-step zonotope (a whitening map
        # from its generator Gram matrix): dense where the support function turns fast.
        # Any unit direction gives a sound test; this only makes it tighter.
        inc = (gens[:, :, None] * gens[:, None, :]).reshape(hmax, m, d, d).sum(axis=1) / 3.0
        gram = np.zeros((hmax + 1, d, d))
        gram[1:] = np.cumsum(inc, axis=0)
        finite = np.all(np.isfinite(gram), axis=(1, 2))
        gram = np.where(finite[:, None, None], gram, np.eye(d))
        evals, evecs = np.linalg.eigh(gram + ridge * np.eye(d))
        tmap = (evecs * evals[:, None, :] ** -0.5) @ np.transpose(evecs, (0, 2, 1))
        w_all = base[None, :, :] @ tmap
        w_all /= np.linalg.norm(w_all, axis=2, keepdims=True)  # (hmax+1, D, d)
        supp = np.zeros((hmax + 1, n_dir))
        block = max(1, 2_000_000 // (n_dir * hmax * m))
        for j0 in range(1, hmax + 1, block):
            js = np.arange(j0, min(j0 + block, hmax + 1))
            cum = np.cumsum(np.abs(w_all[js] @ gens.T), axis=2)
            supp[js] = cum[np.arange(js.size), :, js * m - 1]
        hks = []
        for mem in members:
            if isinstance(mem, Ball):
                hks.append(w_all @ mem.center + mem.radius)
            else:
                hks.append(np.maximum(w_all * mem.low, w_all * mem.high).sum(axis=2))
        # Z_j(x) misses a member if w.zc > thr for some template direction w
        hk = np.stack(hks, axis=1)  # (hmax+1, n_mem, D)
        margin = _EPS + _REL * (supp[:, None, :] + np.abs(hk))
        thr = (supp[:, None, :] + hk + margin).reshape(hmax + 1, -1)
        dirs_t = np.ascontiguousarray(np.transpose(w_all, (0, 2, 1)))
        self._thr = thr
        self._dirs_t = dirs_t
        self._apow = apow
        self._off = off
        self._gens = gens  # (hmax*m, d)
        self._m = m
        self._n_mem = n_mem
        self._n_dir = n_dir
        self._balls = [(i, mem) for i, mem in enumerate(members) if isinstance(mem, Ball)]
        self._fw_iters = fw_iters
        self.horizon = hmax

    def _test(self, xs: FloatArray, j: int) -> tuple[NDArray[np.bool_], FloatArray]:
        """Separation test of ``Z_j(x)`` for all rows at one ``j``.

        Returns ``(miss, score)``: ``miss`` where every target member is provably missed;
        ``score`` the best template separation value (``> 0`` separates; smaller means the
        relaxed ``j``-step set reaches deeper into the target, used to order nodes).
        """
        zc = xs @ self._apow[j].T + self._off[j]
        proj = zc @ self._dirs_t[j]  # (n, D)
        vals = proj[:, None, :] - self._thr[j].reshape(self._n_mem, self._n_dir)
        arg = vals.argmax(axis=2)  # (n, n_mem)
        best = np.take_along_axis(vals, arg[:, :, None], axis=2)[:, :, 0]
        # relative margin for the round-off in x_j and in A^j x (both ~ eps_mach |x_j|)
        sep = best > _REL * np.abs(zc).sum(axis=1)[:, None]
        if self._balls and self._fw_iters > 0:
            for i, ball in self._balls:
                rows = np.flatnonzero(~sep[:, i])
                if rows.size:
                    w0 = self._dirs_t[j][:, arg[rows, i]].T
                    sep[rows, i] = self._fw_miss(zc[rows], w0, j, ball)
        miss: NDArray[np.bool_] = np.all(sep, axis=1)
        score: FloatArray = best.min(axis=1)
        return miss, score

    def _fw_miss(self, zc: FloatArray, w0: FloatArray, j: int, ball: Ball) -> NDArray[np.bool_]:
        """Frank-Wolfe on ``min_{p in Z} |p - c|``; ``True`` where a separation is certified.

        Iterates ``p`` stay in ``Z`` (so ``|p - c| <= r`` proves an intersection and stops),
        and every direction ``w = (p - c) / |p - c|`` certifies
        ``dist(c, Z) >= w.(zc - c) - sum_i |w.g_i|``.
        """
        n = zc.shape[0]
        g = self._gens[: j * self._m]
        c = ball.center
        r = ball.radius + _EPS
        # start at the vertex of Z nearest to c in the best template direction
        p = zc - np.sign(w0 @ g.T) @ g
        miss = np.zeros(n, dtype=bool)
        active = np.arange(n)
        zca = zc
        for _ in range(self._fw_iters):
            q = p - c
            nq = np.sqrt(np.einsum("ij,ij->i", q, q))
            keep = nq > r  # else a point of Z lies in the ball: may intersect
            if not keep.all():
                active, q, nq, p, zca = active[keep], q[keep], nq[keep], p[keep], zca[keep]
            if active.size == 0:
                break
            w = q / nq[:, None]
            proj = w @ g.T  # (n, G)
            supp = np.abs(proj).sum(axis=1)
            lb = np.einsum("ij,ij->i", w, zca - c) - supp
            sep = lb > r + _REL * (np.abs(zca).sum(axis=1) + supp)
            if sep.any():
                miss[active[sep]] = True
                keep = ~sep
                active, proj, p, zca = active[keep], proj[keep], p[keep], zca[keep]
                if active.size == 0:
                    break
            # vertex of Z minimising w.p, then exact line search towards it
            v = zca - np.sign(proj) @ g
            dvec = v - p
            denom = np.einsum("ij,ij->i", dvec, dvec)
            num = -np.einsum("ij,ij->i", p - c, dvec)
            gamma = np.clip(num / np.maximum(denom, 1e-300), 0.0, 1.0)
            p = p + gamma[:, None] * dvec
        return miss

    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        """Smallest ``j`` in ``[start, limit]`` not refuted (else ``_INF_H``), and a score."""
        n = xs.shape[0]
        h = np.full(n, _INF_H, dtype=np.int64)
        score = np.zeros(n)
        j = np.maximum(start, 1).astype(np.int64)
        lim = min(limit, self.horizon)
        active = np.flatnonzero(j <= lim)
        while active.size:
            ja = j[active]
            lo, hi = int(ja.min()), int(ja.max())
            miss = np.empty(active.size, dtype=bool)
            if lo == hi:
                miss[:], score[active] = self._test(xs[active], lo)
            else:
                for jj in np.unique(ja):
                    sel = np.flatnonzero(ja == jj)
                    rows = active[sel]
                    miss[sel], score[rows] = self._test(xs[rows], int(jj))
            found = active[~miss]
            h[found] = j[found]
            nxt = active[miss]
            j[nxt] += 1
            active = nxt[j[nxt] <= lim]
        return h, score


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


def _sin_enclosure(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Affine enclosure ``sin t in k t + [lo, hi]`` for ``t in [a, b]`` (secant slope).

    For any slope ``k`` the range of ``f(t) = sin t - k t`` over ``[a, b]`` is attained at the
    end points or at the critical points ``cos t = k``; all are evaluated, so the enclosure is
    exact up to round-off (padded). Intervals of width ``>= 2 pi`` get ``k = 0, [-1, 1]``.
    """
    two_pi = 2.0 * math.pi
    width = b - a
    sa, sb = np.sin(a), np.sin(b)
    k = np.where(width > 1e-9, (sb - sa) / np.maximum(width, 1e-9), np.cos(a))
    wide = width >= two_pi
    k = np.where(wide, 0.0, k)
    t0 = np.arccos(np.clip(k, -1.0, 1.0))
    fa, fb = sa - k * a, sb - k * b
    # first critical point >= a of each family t0 + 2 pi m and -t0 + 2 pi m
    base = np.stack([t0, -t0])
    t = base + two_pi * np.ceil((a - base) / two_pi)
    t = np.where(t <= b, t, a)  # outside [a, b]: use the end point instead
    ft = np.sin(t) - k * t
    f_lo = np.minimum(np.minimum(fa, fb), ft.min(axis=0))
    f_hi = np.maximum(np.maximum(fa, fb), ft.max(axis=0))
    pad = 1e-12 * (1.0 + np.abs(k) * (np.abs(a) + np.abs(b)))
    f_lo = np.where(wide, -1.0, f_lo - pad)
    f_hi = np.where(wide, 1.0, f_hi + pad)
    return k, f_lo, f_hi


def _zonotope2d_distance(q: FloatArray, zc: FloatArray, g: FloatArray) -> FloatArray:
    """Exact Euclidean distance from points ``q (n, 2)`` to zonotopes ``zc + g [-1, 1]^p``.

    ``g`` is ``(n, p, 2)``. The boundary is traversed counter-clockwise (generators sorted by
    angle in ``[0, pi)``); inside points get distance 0.
    """
    flip = (g[:, :, 1] < 0) | ((g[:, :, 1] == 0) & (g[:, :, 0] < 0))
    g = np.where(flip[:, :, None], -g, g)
    order = np.argsort(np.arctan2(g[:, :, 1], g[:, :, 0]), axis=1)
    gs = np.take_along_axis(g, order[:, :, None], axis=1)
    edges = 2.0 * np.concatenate([gs, -gs], axis=1)  # (n, 2p, 2)
    v0 = zc - g.sum(axis=1)
    verts = v0[:, None, :] + np.concatenate(
        [np.zeros((g.shape[0], 1, 2)), np.cumsum(edges[:, :-1, :], axis=1)], axis=1
    )
    rel = q[:, None, :] - verts
    cross = edges[:, :, 0] * rel[:, :, 1] - edges[:, :, 1] * rel[:, :, 0]
    inside = np.all(cross >= 0.0, axis=1)
    e2 = np.einsum("npk,npk->np", edges, edges)
    lam = np.clip(np.einsum("npk,npk->np", rel, edges) / np.maximum(e2, 1e-300), 0.0, 1.0)
    diff = rel - lam[:, :, None] * edges
    dist = np.sqrt(np.min(np.einsum("npk,npk->np", diff, diff), axis=1))
    out: FloatArray = np.where(inside, 0.0, dist)
    return out


class _PendulumBound:
    """Reach-time lower bound for :class:`PendulumDynamics` from affine-arithmetic zonotopes.

    The reachable set in ``(theta, w)`` is enclosed in a zonotope propagated step by step:
    ``sin`` is replaced by an exact affine enclosure over the zonotope's angle range
    (:func:`_sin_enclosure`, error term as a new generator), the input interval adds a
    generator, and the speed clip (monotone) is applied to the speed's interval hull when
    the range reaches ``+-max_speed`` (correlation with the speed is then dropped). A ball
    target ``|[cos, sin, w] - c| <= r`` is, in ``(theta, w)``, contained in ellipses
    ``kappa (theta - phi - 2 pi m)^2 + (w - c_2)^2 <= r'^2`` (``4 rho sin^2(a/2) >= kappa a^2``
    on ``|a| <= a_max`` since ``sin x / x`` decreases), tested exactly against the 2-D
    zonotope; box targets use the interval hull. All steps are inclusion monotone.
    """

    name = "zonotope (affine arithmetic)"

    def __init__(
        self, dyn: PendulumDynamics, controls: FloatArray, members: list[Ball | Box]
    ) -> None:
        u = np.clip(controls[:, 0], -dyn.max_torque, dyn.max_torque)
        self._u_c = 0.5 * float(u.min() + u.max())
        self._u_r = 0.5 * float(u.max() - u.min())
        self._ka = 3.0 * dyn.g / (2.0 * dyn.length)
        self._kb = 3.0 / (dyn.m * dyn.length**2)
        self._dt = dyn.dt
        self._vmax = dyn.max_speed
        # ball members as (phi, c2, r', a_max, kappa); a_max = None: no angle constraint
        self._ellipses: list[tuple[float, float, float, float | None, float]] = []
        self._boxes = [mem for mem in members if isinstance(mem, Box)]
        self._never = False
        for mem in members:
            if not isinstance(mem, Ball):
                continue
            c0, c1, c2 = (float(v) for v in mem.center)
            rho = math.hypot(c0, c1)
            r2 = (mem.radius + _EPS) ** 2 - (1.0 - rho) ** 2
            if r2 < 0.0:
                continue  # the ball misses the cylinder cos^2 + sin^2 = 1
            rp = math.sqrt(r2)
            half = rp / (2.0 * math.sqrt(rho)) if rho > 0.0 else math.inf
            if half >= 1.0:
                self._ellipses.append((math.atan2(c1, c0), c2, rp, None, 0.0))
            else:
                a_max = 2.0 * math.asin(half)
                kappa = (rp / a_max) ** 2 * (1.0 - 1e-9)
                self._ellipses.append((math.atan2(c1, c0), c2, rp, a_max, kappa))

    def _may_hit(
        self, ct: FloatArray, cw: FloatArray, g: FloatArray
    ) -> tuple[NDArray[np.bool_], FloatArray]:
        """Whether the zonotopes (centres ``ct, cw``, generators ``g (n, 2, p)``) may hit."""
        n = ct.shape[0]
        rt = np.abs(g[:, 0, :]).sum(axis=1)
        rw = np.abs(g[:, 1, :]).sum(axis=1)
        a, b, wl, wh = ct - rt, ct + rt, cw - rw, cw + rw
        hit = np.zeros(n, dtype=bool)
        score = np.full(n, np.inf)
        two_pi = 2.0 * math.pi
        for phi, c2, rp, a_max, kappa in self._ellipses:
            w_ok = (wl <= c2 + rp) & (wh >= c2 - rp)
            if a_max is None:
                hit |= w_ok
                score = np.where(w_ok, np.minimum(score, 0.0), score)
                continue
            m_lo = np.ceil((a - phi - a_max) / two_pi)
            m_hi = np.floor((b - phi + a_max) / two_pi)
            multi = w_ok & (m_hi > m_lo)  # several branches: keep (sound)
            hit |= multi
            score = np.where(multi, np.minimum(score, 0.0), score)
            one = np.flatnonzero(w_ok & (m_hi == m_lo))
            if one.size:
                sk = math.sqrt(kappa)
                q = np.stack([sk * (phi + two_pi * m_lo[one]), np.full(one.size, c2)], axis=1)
                zc = np.stack([sk * ct[one], cw[one]], axis=1)
                gg = np.stack([sk * g[one, 0, :], g[one, 1, :]], axis=2)
                dist = _zonotope2d_distance(q, zc, gg) - rp
                ok = dist <= _EPS
                hit[one[ok]] = True
                score[one] = np.minimum(score[one], dist)
        for box in self._boxes:
            s_lo, s_hi = _sin_range(a, b)
            c_lo, c_hi = _sin_range(a + 0.5 * math.pi, b + 0.5 * math.pi)
            lo, hi = box.low - _EPS, box.high + _EPS
            ok = (
                (c_hi >= lo[0])
                & (c_lo <= hi[0])
                & (s_hi >= lo[1])
                & (s_lo <= hi[1])
                & (wh >= lo[2])
                & (wl <= hi[2])
            )
            hit |= ok
            score = np.where(ok, np.minimum(score, 0.0), score)
        return hit, score

    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        """Smallest ``j`` in ``[start, limit]`` whose zonotope may meet the target."""
        n = xs.shape[0]
        h = np.full(n, _INF_H, dtype=np.int64)
        score = np.zeros(n)
        start = np.maximum(start, 1)
        active = np.flatnonzero(start <= limit)
        if active.size == 0:
            return h, score
        ct = np.arctan2(xs[active, 1], xs[active, 0])
        cw = xs[active, 2].copy()
        st = start[active]
        g = np.zeros((active.size, 2, 3 * limit))
        dt, ka, kb, vmax = self._dt, self._ka, self._kb, self._vmax
        for j in range(1, limit + 1):
            p = 3 * (j - 1)
            gt, gw = g[:, 0, :p], g[:, 1, :p]
            rt = np.abs(gt).sum(axis=1)
            k, e_lo, e_hi = _sin_enclosure(ct - rt, ct + rt)
            cw = cw + dt * (ka * (k * ct + 0.5 * (e_lo + e_hi)) + kb * self._u_c)
            g[:, 1, :p] = gw + (dt * ka * k)[:, None] * gt
            g[:, 1, p] = dt * kb * self._u_r
            g[:, 1, p + 1] = dt * ka * 0.5 * (e_hi - e_lo)
            rw = np.abs(g[:, 1, : p + 3]).sum(axis=1)
            w_lo, w_hi = cw - rw, cw + rw
            clipped = np.flatnonzero((w_hi > vmax) | (w_lo < -vmax))
            if clipped.size:
                lo_c = np.clip(w_lo[clipped], -vmax, vmax)
                hi_c = np.clip(w_hi[clipped], -vmax, vmax)
                g[clipped, 1, : p + 3] = 0.0
                g[clipped, 1, p + 2] = 0.5 * (hi_c - lo_c) + 1e-12
                cw[clipped] = 0.5 * (lo_c + hi_c)
            g[:, 0, : p + 3] += dt * g[:, 1, : p + 3]
            ct = ct + dt * cw
            test = np.flatnonzero(st <= j)
            if test.size == 0:
                continue
            hit, sc = self._may_hit(ct[test], cw[test], g[test, :, : p + 3])
            if hit.any():
                rows = test[hit]
                h[active[rows]] = j
                score[active[rows]] = sc[hit]
                keep = np.ones(active.size, dtype=bool)
                keep[rows] = False
                active, ct, cw, st, g = active[keep], ct[keep], cw[keep], st[keep], g[keep]
                if active.size == 0:
                    break
        return h, score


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


def _is_linear(dyn: Dynamics) -> bool:
    """A :class:`LinearSystem` whose step is the plain ``Ad x + Bd u`` (not overridden)."""
    cls = type(dyn)
    return (
        isinstance(dyn, LinearSystem)
        and cls.step is LinearSystem.step
        and cls.step_batch is LinearSystem.step_batch
    )


def _is_pendulum(dyn: Dynamics) -> bool:
    """A :class:`PendulumDynamics` with the library's own update (not overridden)."""
    if not isinstance(dyn, PendulumDynamics):
        return False
    cls = type(dyn)
    return (
        cls.step is PendulumDynamics.step
        and cls.step_batch is PendulumDynamics.step_batch
        and cls.step_angle is PendulumDynamics.step_angle
    )


_Bound = _NullBound | _ZonotopeBound | _PendulumBound
_BOUND_CACHE: dict[tuple[Any, ...], tuple[ReachAvoidTask, Dynamics, _Bound]] = {}
_BOUND_CACHE_SIZE = 8


def _make_bound(task: ReachAvoidTask, dyn: Dynamics, ctrl: FloatArray, horizon: int) -> _Bound:
    """The strongest available bound for the problem (cached: precomputation is O(T^2))."""
    key: tuple[Any, ...] = (id(task), id(dyn), ctrl.tobytes(), ctrl.shape, horizon)
    if _is_linear(dyn):
        assert isinstance(dyn, LinearSystem)
        key += (dyn.Ad.tobytes(), dyn.Bd.tobytes())
    hit = _BOUND_CACHE.get(key)
    if hit is not None and hit[0] is task and hit[1] is dyn:
        return hit[2]
    members = _target_members(task.target)
    bound: _Bound
    if members is None or horizon == 0:
        bound = _NullBound()
    elif _is_linear(dyn):
        assert isinstance(dyn, LinearSystem)
        bound = _ZonotopeBound(dyn.Ad, dyn.Bd, ctrl, members, horizon)
    elif _is_pendulum(dyn) and task.dim == 3:
        assert isinstance(dyn, PendulumDynamics)
        bound = _PendulumBound(dyn, ctrl, members)
    else:
        bound = _NullBound()
    if len(_BOUND_CACHE) >= _BOUND_CACHE_SIZE:
        _BOUND_CACHE.pop(next(iter(_BOUND_CACHE)))
    _BOUND_CACHE[key] = (task, dyn, bound)
    return bound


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


def _auto_dedup(dyn: Dynamics, ctrl: FloatArray) -> bool:
    """Whether different sequences can end in the same state (then de-duplication pays).

    For ``x+ = A x + B u``, swapping two consecutive actions ``a, b`` gives the same state iff
    ``(A - I) B (u_a - u_b) = 0``; if that never holds, coincidences are accidental. Nonlinear
    dynamics (e.g. speed clipping) can merge states, so they always de-duplicate.
    """
    if not _is_linear(dyn):
        return True
    assert isinstance(dyn, LinearSystem)
    bu = ctrl @ dyn.Bd.T  # (k, d)
    diffs = bu[:, None, :] - bu[None, :, :]
    swapped = diffs @ (dyn.Ad - np.eye(dyn.state_dim)).T
    scale = max(float(np.abs(bu).max()), 1e-300)
    k = ctrl.shape[0]
    off_diag = ~np.eye(k, dtype=bool)
    return bool(np.any(np.abs(swapped[off_diag]).max(axis=-1) <= 1e-12 * scale))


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
        self._max_nodes = max_nodes
        self.nodes = 0
        self._margin = task.safety_margin
        self._linear = _is_linear(dyn)
        self.dedup = _auto_dedup(dyn, ctrl) if dedup is None else bool(dedup)
        self.bound = _NullBound() if not prune else _make_bound(task, dyn, ctrl, horizon)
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
            hit, dead = self.classify_scalar(x, start=t == 0)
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
            rows = np.ascontiguousarray(kids[keep]).view(np.dtype((np.void, 8 * kids.shape[1])))
            _, first = np.unique(rows.ravel(), return_index=True)  # bitwise-identical states
            keep = keep[np.sort(first)]
        start = np.maximum(chunk.h[pidx[keep]] - 1, 1)
        h, score = self.bound.lower_bound(kids[keep], start, remaining)
        ok = h <= remaining
        keep, h, score = keep[ok], h[ok], score[ok]
        if keep.size == 0:
            return None, None, td
        order = np.lexsort((td[keep], score, h))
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

    def beam(self, x0: FloatArray, h0: int, bound_n: int) -> tuple[list[int] | None, bool]:
        """Beam search for a sequence of length ``<= bound_n``.

        Returns ``(sequence or None, exhaustive)``; ``exhaustive`` is ``True`` when no node
        was ever cut from the beam, so that a failed beam search is a refutation.
        """
        chunk: _Chunk | None = self.root(x0, h0)
        exhaustive = True
        while chunk is not None:
            child, hit, _ = self.expand(chunk, bound_n, x0)
            if hit is not None:
                return self._found_path(chunk, hit), exhaustive
            if child is not None and len(child) > self.beam_width:
                child = child.take(slice(0, self.beam_width))
                exhaustive = False
            chunk = child
        return None, exhaustive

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
        hit0, dead0 = self.classify_scalar(x0, start=True)
        trivial = np.array([x0])
        if dead0:
            return OracleResult(None, (), trivial, True, 0, "start is unsafe", cap + 1)
        if hit0:
            return OracleResult(0, (), trivial, True, 0, "start is in the target", 0)
        if cap == 0:
            return OracleResult(None, (), trivial, True, 0, "horizon 0", 1)
        h0 = int(self.bound.lower_bound(x0[None, :], np.ones(1, dtype=np.int64), cap)[0][0])
        name = f"IDA* with {self.bound.name} bound"
        if cap < hz:
            name += f" (depth capped at {cap} by upper_bound)"
        if h0 > cap:
            return OracleResult(None, (), trivial, True, 0, f"{name}: root bound > {cap}", cap + 1)
        lb = h0
        try:
            for n_bound in range(h0, cap + 1):
                # cheap beam first (it usually finds the optimum), then the exhaustive
                # depth-first round, which either finds a sequence or refutes n_bound
                found, refuted = None, False
                if self.beam_width > 0:
                    found, refuted = self.beam(x0, h0, n_bound)
                if found is None and not refuted:
                    found = self.dfs(x0, h0, n_bound)
                if found is not None:
                    return self._result(x0, found, True, name, len(found))
                lb = n_bound + 1
        except _Budget:
            msg = f"{name}: node budget {self.max_nodes} exhausted; not proved (lower bound {lb})"
            self.max_nodes = self.nodes + 100 * self.beam_width * self.k * (cap + 1)
            try:
                best = self.beam(x0, h0, cap)[0] if self.beam_width > 0 else None
            except _Budget:
                best = None
            finally:
                self.max_nodes = self._max_nodes
            if best is None:
                return OracleResult(None, (), trivial, False, self.nodes, msg, lb)
            if len(best) == lb:  # the fallback sequence meets the proven lower bound
                return self._result(x0, best, True, f"{name} (beam after node budget)", lb)
            return self._result(x0, best, False, msg, lb)
        return OracleResult(None, (), trivial, True, self.nodes, name, cap + 1)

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
    max_nodes: int = 20_000_000,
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
        dedup: Merge bitwise-identical states within a chunk. ``None`` (default): for
            nonlinear dynamics, and for linear ones where swapping two actions can give the
            same state (``(A - I) B (u_a - u_b) = 0``, e.g. integrators).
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
    max_nodes: int = 20_000_000,
) -> list[OracleResult]:
    """:func:`min_reach_time` for each row of ``starts`` ``(n, d)``.

    Args:
        env: As ``env_or_problem`` of :func:`min_reach_time`.
        starts: Start states ``(n, d)``.
        horizon: As in :func:`min_reach_time`.
        jobs: Worker processes (``1``: in-process; at most the CPU count is used; results
            are identical for any value). Workers are started with the ``spawn`` method, so
            the problem must be picklable and a calling script needs the usual
            ``if __name__ == "__main__":`` guard.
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

    def status(xs: FloatArray, start: bool = False) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        finite = np.all(np.isfinite(xs), axis=1)
        xsf = np.where(finite[:, None], xs, 0.0)
        unsafe = np.asarray(task.unsafe_distance(xsf)) <= margin
        hit = (np.asarray(task.target_distance(xsf)) <= 0.0) & ~unsafe & finite
        dead = unsafe | ~finite
        if task.state_bounds is not None and not start:
            dead |= np.asarray(task.out_of_bounds(xsf), dtype=bool) & ~hit
        return hit, dead

    hit0, dead0 = status(x[None, :], start=True)
    if dead0[0]:
        return OracleResult(None, (), x[None, :], True, 0, "brute force: start unsafe", hz + 1)
    if hit0[0]:
        return OracleResult(0, (), x[None, :], True, 0, "brute force", 0)
    xs = x[None, :]
    # per depth: for every live node its parent's index at the previous depth and its action
    parents: list[NDArray[np.int32]] = []
    acts: list[NDArray[np.int8 | np.int32]] = []
    act_type = np.int8 if k <= 127 else np.int32
    nodes = 0
    for t in range(1, hz + 1):
        n = xs.shape[0]
        nodes += n
        kids = np.asarray(
            dyn.step_batch(np.repeat(xs, k, axis=0), np.tile(ctrl, (n, 1))), dtype=np.float64
        )
        hit, dead = status(kids)
        if hit.any():
            i = int(np.flatnonzero(hit)[0])
            seq = [i % k]
            node = i // k
            for level in range(t - 2, -1, -1):
                seq.append(int(acts[level][node]))
                node = int(parents[level][node])
            seq.reverse()
            traj = [x]
            for a in seq:
                traj.append(np.asarray(dyn.step(traj[-1], ctrl[a]), dtype=np.float64))
            return OracleResult(t, tuple(seq), np.array(traj), True, nodes, "brute force", t)
        alive = np.flatnonzero(~dead)
        parents.append((alive // k).astype(np.int32))
        acts.append((alive % k).astype(act_type))
        xs = kids[alive]
        if xs.shape[0] == 0:
            break
    return OracleResult(None, (), x[None, :], True, nodes, "brute force", hz + 1)
