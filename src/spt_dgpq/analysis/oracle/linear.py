"""Reach-time lower bound for linear systems ``x+ = Ad x + Bd u`` from zonotopes.

With ``conv(U)`` replaced by its box hull ``u_c + diag(r) [-1, 1]^m`` (the interval
``[u_min, u_max]`` for one input), ``x_j = A^j x + sum_{i<j} A^i B u_{j-1-i}`` is affine in the
inputs, so every state reachable in exactly ``j`` steps lies in the zonotope
``Z_j(x) = A^j x + o_j + {sum_{i<j} A^i B diag(r) l_i : |l_i|_inf <= 1}`` with
``o_j = sum_{i<j} A^i B u_c``. ``Z_j`` misses a convex target ``K`` if a unit direction ``w``
separates them, ``w.(A^j x + o_j) - sum_{i<j} |w.A^i B diag(r)|_1 > h_K(w)``, with the support
function ``h_K(w) = w.c + r`` (ball) or ``sum_k max(w_k lo_k, w_k hi_k)`` (box); the test keeps
an absolute (``1e-9``) and a relative (``1e-10``) margin. *Any* ``w`` gives a sound test; the
directions tried are 256 templates per ``j`` (axes and a Fibonacci sphere, mapped by the
whitening transform of ``Z_j``'s generator Gram matrix so that they are dense where its
support function turns fast) and, for balls, a few Frank-Wolfe iterations on
``min_{p in Z_j} |p - c|`` started at the best template's vertex (every iterate ``p`` gives the
direction ``(p - c)/|p - c|``, and ``|p - c| <= r`` proves an intersection, which ends the
test).
"""

from __future__ import annotations

import math

import numpy as np

from spt_dgpq._checks import BoolArray, FloatArray, IntArray
from spt_dgpq.analysis.oracle._common import EPS, INF_H, REL
from spt_dgpq.analysis.oracle.milp import RootMilp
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
        hks = []
        for mem in members:
            if isinstance(mem, Ball):
                hks.append(w_all @ mem.center + mem.radius)
            else:
                hks.append(np.maximum(w_all * mem.low, w_all * mem.high).sum(axis=2))
        # Z_j(x) misses a member if w.zc > thr for some template direction w
        hk = np.stack(hks, axis=1)  # (hmax+1, n_mem, D)
        margin = EPS + REL * (supp[:, None, :] + np.abs(hk))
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
        self._fw_members = [
            (mem.center, mem.radius + EPS, None)
            if isinstance(mem, Ball)
            else (0.5 * (mem.low + mem.high), EPS, np.diag(0.5 * (mem.high - mem.low)))
            for mem in members
        ]
        self._fw_iters = fw_iters
        self.horizon = hmax
        self._milp = RootMilp(apow, bd, controls, members)

    def refutes_root(self, x0: FloatArray, n: int) -> bool:
        """Whether no sequence reaches the target at exactly step ``n`` (MILP, see .milp)."""
        return self._milp.refutes(x0, n)

    def _test(self, xs: FloatArray, j: int) -> tuple[BoolArray, FloatArray]:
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
        sep = best > REL * np.abs(zc).sum(axis=1)[:, None]
        if self._fw_iters > 0:
            g_j = self._gens[: j * self._m]
            for i, (centre, radius, extra) in enumerate(self._fw_members):
                rows = np.flatnonzero(~sep[:, i])
                if rows.size:
                    w0 = self._dirs_t[j][:, arg[rows, i]].T
                    g = g_j if extra is None else np.concatenate([g_j, extra], axis=0)
                    sep[rows, i] = self._fw_miss(zc[rows], w0, g, centre, radius)
        miss: BoolArray = np.all(sep, axis=1)
        score: FloatArray = best.min(axis=1)
        return miss, score

    def _fw_miss(
        self, zc: FloatArray, w0: FloatArray, g: FloatArray, c: FloatArray, r: float
    ) -> BoolArray:
        """Frank-Wolfe on ``min_{p in Z} |p - c|``; ``True`` where a separation is certified.

        ``Z = zc + g [-1, 1]^G``. Iterates ``p`` stay in ``Z`` (so ``|p - c| <= r`` proves an
        intersection and stops), and every direction ``w = (p - c) / |p - c|`` certifies
        ``dist(c, Z) >= w.(zc - c) - sum_i |w.g_i|``. A box target ``c + diag(h) [-1, 1]^d``
        is the point ``c`` (``r = 1e-9``) against ``Z`` with the box's half-widths appended
        to ``g`` (``Z`` meets the box iff ``Z - box`` contains ``c``).
        """
        n = zc.shape[0]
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
            sep = lb > r + REL * (np.abs(zca).sum(axis=1) + supp)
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
        """Smallest ``j`` in ``[start, limit]`` not refuted (else ``INF_H``), and a score."""
        n = xs.shape[0]
        h = np.full(n, INF_H, dtype=np.int64)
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
