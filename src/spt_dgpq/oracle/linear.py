"""Reach-time lower bound for linear systems ``x+ = Ad x + Bd u`` from zonotopes.

With ``conv(U)`` replaced by its box hull ``u_c + diag(r) [-1, 1]^m`` (the interval
``[u_min, u_max]`` for one input), ``x_j = A^j x + sum_{i<j} A^i B u_{j-1-i}`` is affine in the
inputs, so every state reachable in exactly ``j`` steps lies in the zonotope
``Z_j(x) = A^j x + o_j + {sum_{i<j} A^i B diag(r) l_i : |l_i|_inf <= 1}`` with
``o_j = sum_{i<j} A^i B u_c``. ``Z_j`` misses a convex target ``K`` if a unit direction ``w``
separates them, ``w.(A^j x + o_j) - sum_{i<j} |w.A^i B diag(r)|_1 > h_K(w)``, with the support
function ``h_K(w) = w.c + r`` (ball) or ``sum_k max(w_k lo_k, w_k hi_k)`` (box); the test keeps
an absolute (``1e-9``) and a relative (``1e-10``) margin. *Any* ``w`` gives a sound test. Per
``j`` and member the test tries, in order (:mod:`._linear_nb`, compiled with numba): the last
two certificates that worked on earlier rows; 256 templates (axes and a Fibonacci sphere,
mapped by the whitening transform of ``Z_j``'s generator Gram matrix so that they are dense
where its support function turns fast); then, for a **box** member, the *exact* test, a
phase-1 simplex (at most 200 iterations) on ``Z_j`` meeting the box as a linear program, whose
multipliers give the separating ``w`` when it is infeasible (re-checked with the margins
above), and for a **ball** member Frank-Wolfe iterations on ``min_{p in Z_j} |p - c|``
started at the best template's vertex (every iterate ``p`` gives the direction
``(p - c)/|p - c|``, and ``|p - c| <= r`` proves an intersection, which ends the test).

Note that a box target is *not* decided per coordinate: the projections of ``Z_j`` and of the
box can overlap on every axis while the sets are disjoint (a thin diagonal zonotope next to a
corner); only a separating direction, here the simplex's, refutes in general.
"""

from __future__ import annotations

import math

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.oracle import _linear_nb as _nb
from spt_dgpq.oracle._common import EPS, INF_H, REL
from spt_dgpq.oracle.milp import RootMilp
from spt_dgpq.sets import Ball, Box

__all__ = ["ZonotopeBound", "sphere_directions"]


def sphere_directions(d: int, n: int) -> FloatArray:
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


def _adapted_directions(
    gens: FloatArray, hmax: int, m: int, base: FloatArray, members: list[Ball | Box]
) -> FloatArray:
    """Template directions ``(hmax + 1, D, d)`` adapted to each ``j``-step zonotope's shape.

    A whitening map from the generator Gram matrix makes the directions dense where the
    support function turns fast. Any unit direction gives a sound test; this only makes it
    tighter.
    """
    d = gens.shape[1]
    sizes = [
        mem.radius if isinstance(mem, Ball) else 0.5 * float(np.mean(mem.high - mem.low))
        for mem in members
    ]
    ridge = max(float(np.mean(sizes)) ** 2 / 5.0, 1e-12)
    inc = (gens[:, :, None] * gens[:, None, :]).reshape(hmax, m, d, d).sum(axis=1) / 3.0
    gram = np.zeros((hmax + 1, d, d))
    gram[1:] = np.cumsum(inc, axis=0)
    finite = np.all(np.isfinite(gram), axis=(1, 2))
    gram = np.where(finite[:, None, None], gram, np.eye(d))
    evals, evecs = np.linalg.eigh(gram + ridge * np.eye(d))
    tmap = (evecs * evals[:, None, :] ** -0.5) @ np.transpose(evecs, (0, 2, 1))
    w_all: FloatArray = base[None, :, :] @ tmap
    w_all /= np.linalg.norm(w_all, axis=2, keepdims=True)
    return w_all


def _support_table(w_all: FloatArray, gens: FloatArray, hmax: int, m: int) -> FloatArray:
    """``supp[j, k] = sum_{i < j m} |w_{j,k} . g_i|``: the generators' support per direction."""
    n_dir = w_all.shape[1]
    supp = np.zeros((hmax + 1, n_dir))
    block = max(1, 2_000_000 // (n_dir * hmax * m))
    for j0 in range(1, hmax + 1, block):
        js = np.arange(j0, min(j0 + block, hmax + 1))
        cum = np.cumsum(np.abs(w_all[js] @ gens.T), axis=2)
        supp[js] = cum[np.arange(js.size), :, js * m - 1]
    return supp


def _thresholds(w_all: FloatArray, supp: FloatArray, members: list[Ball | Box]) -> FloatArray:
    """``thr[j, k * D + l]``: ``Z_j(x)`` misses member k if ``w_{j,l} . zc > thr`` (with margin)."""
    hks = []
    for mem in members:
        if isinstance(mem, Ball):
            hks.append(w_all @ mem.center + mem.radius)
        else:
            hks.append(np.maximum(w_all * mem.low, w_all * mem.high).sum(axis=2))
    # Z_j(x) misses a member if w.zc > thr for some template direction w
    hk = np.stack(hks, axis=1)  # (hmax+1, n_mem, D)
    margin = EPS + REL * (supp[:, None, :] + np.abs(hk))
    thr: FloatArray = (supp[:, None, :] + hk + margin).reshape(w_all.shape[0], -1)
    return thr


def _member_arrays(
    members: list[Ball | Box],
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
    """The target members for the kernels: kind (1 ball, 0 box), low/centre, high/centre, radius."""
    kinds = np.array([1 if isinstance(mem, Ball) else 0 for mem in members], dtype=np.int64)
    mlo = np.array([mem.center if isinstance(mem, Ball) else mem.low for mem in members])
    mhi = np.array([mem.center if isinstance(mem, Ball) else mem.high for mem in members])
    radii = np.array([mem.radius + EPS if isinstance(mem, Ball) else 0.0 for mem in members])
    return kinds, mlo, mhi, radii


class ZonotopeBound:
    """Reach-time lower bound for ``x+ = Ad x + Bd u`` from zonotope over-approximations.

    See the module docstring for the soundness argument.

    Args:
        ad: ``(d, d)`` discrete state matrix.
        bd: ``(d, m)`` discrete input matrix.
        controls: The action set ``(k, m)`` (only its box hull is used).
        members: Balls and boxes whose union is the target.
        horizon: Largest ``j`` tested.
        n_dirs: Spread template directions per ``j`` (on top of the ``2 d`` axes).
        fw_iters: Frank-Wolfe iterations for ball members.
        lp_iters: Simplex iterations of the exact test of box members (0: templates only).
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
        fw_iters: int = 16,
        lp_iters: int = 200,
    ) -> None:
        """Precompute the matrix powers, generators and threshold tables (args above)."""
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
        base = sphere_directions(d, n_dirs)
        n_dir = base.shape[0]
        n_mem = len(members)
        w_all = _adapted_directions(gens, hmax, m, base, members)  # (hmax+1, D, d)
        supp = _support_table(w_all, gens, hmax, m)
        thr = _thresholds(w_all, supp, members)
        kinds, mlo, mhi, radii = _member_arrays(members)
        self._tables = (
            apow,
            off,
            np.ascontiguousarray(w_all),
            np.ascontiguousarray(thr.reshape(hmax + 1, n_mem, n_dir)),
            np.ascontiguousarray(gens),
            m,
            kinds,
            np.ascontiguousarray(mlo, dtype=np.float64),
            np.ascontiguousarray(mhi, dtype=np.float64),
            radii,
            np.array([lp_iters, fw_iters], dtype=np.int64),
            int(INF_H),
            EPS,
            REL,
        )
        self.horizon = hmax
        self._milp = RootMilp(apow, bd, controls, members)

    def refutes_root(self, x0: FloatArray, n: int) -> bool:
        """Whether no sequence reaches the target at exactly step ``n`` (MILP, see .milp)."""
        return self._milp.refutes(x0, n)

    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        """Smallest ``j`` in ``[start, limit]`` not refuted (else ``INF_H``), and a score.

        The score is the lowest template separation value over the members at the last
        ``j`` tested (``> 0`` separates; smaller means the relaxed set reaches deeper into
        the target, used to order nodes).
        """
        return _nb.lower_bound(xs, start, min(limit, self.horizon), self._tables)
