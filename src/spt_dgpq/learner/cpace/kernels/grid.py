"""Storage of SPT-CPACE's kernels: flat buffers, their named views and the hash grid's table.

Storage: three flat buffers (float64 ``fb``, int64 ``ib``, int8 ``bb``) and the int64 vector
``meta`` of their dimensions, addressed by the ``M_*`` slots (capacity ``C``, feature
dimension ``d``, actions ``A``, target boxes ``M``, hash slots ``S``, ``NO = 3^d`` cell
offsets, grid levels); :func:`views` cuts the buffers into the named arrays of :class:`Store`
(``G``: the samples, their neighbour graph, values and sweep queue, the caps' data) and
:class:`Grid` (``H``: the hash grid below), each field a view documented with its shape and
dtype (calling a compiled function with ~30 arrays would cost ~30 us per call; three buffers
cost nothing). The kernels' float64 parameters ``par`` are addressed by the ``P_*`` slots
(:meth:`~spt_dgpq.learner.cpace.agent.SPTCPace._make_par` fills them). Both vectors stay
arrays (they are saved state, passed from Python); the slots are module constants, which
numba compiles as literals.

``H``: the hash grid, ``levels`` grids in one open-addressing table. Key = cell
coordinates + tag; items of a cell form a linked list, newest first. Level ``k`` has cells of
side ``r_k = R / 3^k``. Tags: ``k * LEVEL_TAG + b`` the samples ``x_j`` of action ``b`` at
level ``k`` (level 0: tag ``b``, cells of side ``R``); ``BAND + k * LEVEL_TAG + b`` the
band list of action ``b`` at level ``k``: bootstrapping successors ``y_j`` (items are edges
``e = j A + b``) whose distance ``dd[j, b]`` to their nearest action-``b`` sample was in band
``k`` (at most ``r_k``, more than ``r_{k+1}``; band 0: more than ``r_1`` or none) when they
were listed. Every edge with ``dd > 0`` is in exactly one band list; as ``dd`` only
shrinks, its band only grows, and an edge found in a coarser list than its band is moved (at
most ``MOVES_PER_STEP`` per reverse search; one left behind stays valid, only slower to
find). An edge at ``dd = 0`` can never switch (a switch needs a closer sample): it is not
listed, and one that reached 0 leaves its list when a reverse search meets it (a third of
the edges: ``y_j`` is the next step's sample ``x_{j+1}``).

The searches of the grid are :mod:`~spt_dgpq.learner.cpace.kernels.cells`'s.

Compiled with numba like :mod:`~spt_dgpq.learner.cpace.kernels.sweep` (same fallback rule);
:data:`PYTHON` holds the uncompiled functions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._numba import compile_kernels

__all__ = [
    "BAND",
    "BIG",
    "LEVEL_TAG",
    "MOVES_PER_STEP",
    "M_A",
    "M_C",
    "M_D",
    "M_LEVELS",
    "M_M",
    "M_NO",
    "M_S",
    "NEG",
    "N_META",
    "N_PAR",
    "PYTHON",
    "P_COLLISION_VALUE",
    "P_GAMMA",
    "P_L",
    "P_L_C",
    "P_L_LO",
    "P_MERGE_RADIUS",
    "P_MODEL_CAP",
    "P_R",
    "P_SAMPLE_DEPLOY",
    "P_SUBSTEPS",
    "P_TOL",
    "Grid",
    "Int8Array",
    "Store",
    "layout",
    "meta_vector",
    "views",
    "views_py",
]

#: "Minus infinity" of the value arrays (finite, so sums stay finite).
NEG = -1.0e18
#: "Infinity" of the distance arrays.
BIG = 1.0e18

#: int8 array of any shape.
Int8Array = NDArray[np.int8]

#: Tag offset of level ``k`` (``k * LEVEL_TAG``).
LEVEL_TAG = 1_000_000
#: Tag offset of the band lists.
BAND = 500_000
#: Band-list moves per reverse search (bounds the hash keys one step can add).
MOVES_PER_STEP = 64
#: Relative safety margin of the level bounds (rounding of the cell coordinates).
_SAFE = 1.0 - 1e-9


# ---------------------------------------------------------------------------- flat buffers
# The slots of ``par`` (float64, :meth:`~spt_dgpq.learner.cpace.agent.SPTCPace._make_par`).
#: ``par[P_GAMMA]``: the discount factor ``gamma``.
P_GAMMA = 0
#: ``par[P_L]``: the Lipschitz constant ``L`` of the optimistic values (per L1 feature unit).
P_L = 1
#: ``par[P_L_LO]``: the Lipschitz constant ``L_lo`` of the pessimistic values.
P_L_LO = 2
#: ``par[P_COLLISION_VALUE]``: the pessimistic value of a collision (``collision_value``).
P_COLLISION_VALUE = 3
#: ``par[P_TOL]``: a backup moving a value by more than this queues its predecessors.
P_TOL = 4
#: ``par[P_MODEL_CAP]``: 1 with the model caps ``mcq`` (``model_cap``), else 0.
P_MODEL_CAP = 5
#: ``par[P_L_C]``: the slope ``L_c`` of the collision cones (``L * collision_cone``; 0: none).
P_L_C = 6
#: ``par[P_R]``: the neighbour radius ``R`` (L1, feature units).
P_R = 7
#: ``par[P_SAMPLE_DEPLOY]``: 1 where a sample lends its ``q``, not its ``ql`` (``deploy="sample"``).
P_SAMPLE_DEPLOY = 8
#: ``par[P_MERGE_RADIUS]``: the merge radius of redundant transitions (0: store every one).
P_MERGE_RADIUS = 9
#: ``par[P_SUBSTEPS]``: environment steps per decision (the decision interval; 0 or 1: one).
P_SUBSTEPS = 10
#: Length of ``par``.
N_PAR = 11

# The slots of ``meta`` (int64, :func:`meta_vector`).
#: ``meta[M_C]``: the sample capacity ``C``.
M_C = 0
#: ``meta[M_D]``: the feature dimension ``d``.
M_D = 1
#: ``meta[M_A]``: the number of actions ``A``.
M_A = 2
#: ``meta[M_M]``: the target boxes ``M`` (a Union's members separately).
M_M = 3
#: ``meta[M_S]``: the hash slots ``S`` (a power of two).
M_S = 4
#: ``meta[M_NO]``: the cell offsets of a block, ``NO = 3^d``.
M_NO = 5
#: ``meta[M_LEVELS]``: the grid levels.
M_LEVELS = 6
#: Length of ``meta``.
N_META = 7


class Store(NamedTuple):
    """``G``: the samples and everything kept per sample, views of the buffers (:func:`views`).

    Sample ``j`` is the transition ``(x_j, a_j, r_j, y_j, done_j)`` in features; ``C``
    samples fit, ``A`` actions, ``d`` features, ``M`` target boxes.
    """

    #: ``(C, d)`` float64: sample features ``x_j``.
    X: FloatArray
    #: ``(C, d)`` float64: successor features ``y_j``.
    Y: FloatArray
    #: ``(C,)`` int64: action ``a_j``.
    act: IntArray
    #: ``(C,)`` float64: normalised reward.
    rew: FloatArray
    #: ``(C,)`` int8: 0 bootstraps (also truncation), 1 target, 2 collision, 3 other end.
    done: Int8Array
    #: ``(C,)`` float64: ``cap(y_j)``.
    cap: FloatArray
    #: ``(C,)`` float64: optimistic value of sample ``j``.
    q: FloatArray
    #: ``(C,)`` float64: pessimistic value.
    ql: FloatArray
    #: ``(C, A)`` int64: nearest sample of action ``b`` to ``y_j`` (-1: none within ``R``).
    nn: IntArray
    #: ``(C, A)`` float64: its L1 distance (feature units).
    dd: FloatArray
    #: ``(C,)`` int64: first reverse edge into ``j`` (edge ``e = i A + b``: ``nn[i, b] = j``).
    head: IntArray
    #: ``(C A,)`` int64: next reverse edge.
    enext: IntArray
    #: ``(C A,)`` int64: previous reverse edge.
    eprev: IntArray
    #: ``(C,)`` int64: FIFO ring of samples to back up.
    queue: IntArray
    #: ``(C,)`` int8: queued flag.
    inq: Int8Array
    #: ``(3,)`` int64: queue head, tail, count.
    qstate: IntArray
    #: ``(M, d)`` float64: target boxes (features), lower corners (a Union's members apart).
    tlo: FloatArray
    #: ``(M, d)`` float64: their upper corners.
    thi: FloatArray
    #: ``(d,)`` float64: per-step change bound of the caps.
    umax: FloatArray
    #: ``(d,)`` float64: scratch.
    buf: FloatArray
    #: ``(C, A)`` float64: L1 distance from ``y_j`` to the nearest stored collision of ``b``.
    ncd: FloatArray
    #: ``(C,)`` int64: indices of the collision samples.
    coll: IntArray
    #: ``(1,)`` int64: their count.
    ncoll: IntArray
    #: ``(C, A)`` float64: model cap of ``Q(y_j, b)`` through ``nn[j, b]`` (cached ``_cap_q``).
    mcq: FloatArray
    #: ``(A, d, d)`` float64, deploy only: per-action slope ``J_b`` of the one-step model.
    slope: FloatArray
    #: ``(1,)`` float64, deploy only: > 0 where the model uses ``slope`` (the shield's model).
    slope_on: FloatArray


class Grid(NamedTuple):
    """``H``: the hash grid of the module docstring, views of the buffers (:func:`views`).

    ``S`` hash slots, ``levels`` grid levels; a key is ``d + 1`` integers (the cell
    coordinates and the tag).
    """

    #: ``(S, d + 1)`` int64: the key of each used slot.
    hkeys: IntArray
    #: ``(S,)`` int8: 1 where the slot is used.
    hused: Int8Array
    #: ``(S,)`` int64: first item of the slot's list (-1: empty).
    hfirst: IntArray
    #: ``(levels, C)`` int64: per level, the next sample in its cell's list (-1: none).
    nextX: IntArray
    #: ``(C A,)`` int64: the next edge in its band list (-1: none).
    nextB: IntArray
    #: ``(3^d, d)`` int64: the cell offsets of a block (``{-1, 0, 1}^d``, the last fastest).
    offs: IntArray
    #: ``(d + 1,)`` int64: scratch key.
    key: IntArray
    #: ``(1,)`` int64: used slots.
    hcount: IntArray
    #: ``(C,)`` int64: scratch (the reverse search's hits).
    hits: IntArray
    #: ``(1,)`` int64: scratch (the reverse search's band-list moves).
    moves: IntArray


def layout(C: int, d: int, A: int, M: int, S: int, NO: int, levels: int) -> tuple[int, int, int]:
    """Sizes of the float64, int64 and int8 buffers for the given dimensions."""
    nf = 2 * C * d + 4 * C + 3 * C * A + 2 * M * d + 2 * d + A * d * d + 1
    ni = (5 + levels) * C + 4 * C * A + 4 + S + S * (d + 1) + NO * d + (d + 1) + 2
    nb = 2 * C + S
    return nf, ni, nb


def meta_vector(C: int, d: int, A: int, M: int, S: int, NO: int, levels: int) -> IntArray:
    """``meta``: the dimensions of :func:`layout`, each in its ``M_*`` slot (int64)."""
    meta = np.zeros(N_META, np.int64)
    meta[M_C] = C
    meta[M_D] = d
    meta[M_A] = A
    meta[M_M] = M
    meta[M_S] = S
    meta[M_NO] = NO
    meta[M_LEVELS] = levels
    return meta


def views(fb: FloatArray, ib: IntArray, bb: Int8Array, meta: IntArray) -> tuple[Store, Grid]:
    """``(G, H)``: the :class:`Store` and the :class:`Grid`, as views of the three buffers.

    Each line cuts the next array off its buffer at offset ``o`` and moves ``o`` past it:
    the order of the lines is the layout (:func:`layout` sums the sizes).
    """
    C, d, A, M = meta[M_C], meta[M_D], meta[M_A], meta[M_M]
    S, NO, levels = meta[M_S], meta[M_NO], meta[M_LEVELS]
    o = 0
    X, o = fb[o : o + C * d].reshape((C, d)), o + C * d
    Y, o = fb[o : o + C * d].reshape((C, d)), o + C * d
    rew, o = fb[o : o + C], o + C
    cap, o = fb[o : o + C], o + C
    q, o = fb[o : o + C], o + C
    ql, o = fb[o : o + C], o + C
    dd, o = fb[o : o + C * A].reshape((C, A)), o + C * A
    ncd, o = fb[o : o + C * A].reshape((C, A)), o + C * A
    tlo, o = fb[o : o + M * d].reshape((M, d)), o + M * d
    thi, o = fb[o : o + M * d].reshape((M, d)), o + M * d
    umax, o = fb[o : o + d], o + d
    buf, o = fb[o : o + d], o + d
    mcq, o = fb[o : o + C * A].reshape((C, A)), o + C * A
    slope, o = fb[o : o + A * d * d].reshape((A, d, d)), o + A * d * d
    slope_on = fb[o : o + 1]
    o = 0
    act, o = ib[o : o + C], o + C
    nn, o = ib[o : o + C * A].reshape((C, A)), o + C * A
    head, o = ib[o : o + C], o + C
    enext, o = ib[o : o + C * A], o + C * A
    eprev, o = ib[o : o + C * A], o + C * A
    queue, o = ib[o : o + C], o + C
    qstate, o = ib[o : o + 3], o + 3
    coll, o = ib[o : o + C], o + C
    ncoll, o = ib[o : o + 1], o + 1
    nextX, o = ib[o : o + levels * C].reshape((levels, C)), o + levels * C
    nextB, o = ib[o : o + C * A], o + C * A
    hfirst, o = ib[o : o + S], o + S
    hkeys, o = ib[o : o + S * (d + 1)].reshape((S, d + 1)), o + S * (d + 1)
    offs, o = ib[o : o + NO * d].reshape((NO, d)), o + NO * d
    key, o = ib[o : o + d + 1], o + d + 1
    hcount, o = ib[o : o + 1], o + 1
    hits, o = ib[o : o + C], o + C
    moves = ib[o : o + 1]
    done, inq, hused = bb[0:C], bb[C : 2 * C], bb[2 * C : 2 * C + S]
    G = Store(X, Y, act, rew, done, cap, q, ql, nn, dd, head, enext, eprev, queue, inq, qstate,
              tlo, thi, umax, buf, ncd, coll, ncoll, mcq, slope, slope_on)  # fmt: skip
    H = Grid(hkeys, hused, hfirst, nextX, nextB, offs, key, hcount, hits, moves)
    return G, H


# ---------------------------------------------------------------------------- hash grid
def _cell(x: FloatArray, k: int, inv_cell: float) -> np.int64:
    """Integer cell coordinate of ``x[k]`` (cell side ``1 / inv_cell``)."""
    return np.int64(np.floor(x[k] * inv_cell))


def level_sides(R: float, levels: int) -> FloatArray:
    """``[_side(R, 0), ..., _side(R, levels - 1)]``."""
    out = np.empty(levels)
    for lev in range(levels):
        out[lev] = _side(R, lev)
    return out


def band_of(dist: float, sides: FloatArray) -> int:
    """:func:`band` with the level sides precomputed (``sides[k] = _side(R, k)``)."""
    k = 0
    while k < sides.shape[0] - 1 and dist <= sides[k + 1] * _SAFE:
        k += 1
    return k


def _slot(hkeys: IntArray, hused: Int8Array, key: IntArray, d1: int) -> tuple[np.int64, bool]:
    """``(slot, found)`` of ``key`` in the open-addressing table (FNV-1a, linear probing)."""
    mask = hused.shape[0] - 1
    h = np.uint64(14695981039346656037)
    for k in range(d1):
        h = (h ^ np.uint64(key[k] & 0xFFFFFFFFFFFF)) * np.uint64(1099511628211)
    s = np.int64(h & np.uint64(mask))
    while True:
        if hused[s] == 0:
            return s, False
        same = True
        for k in range(d1):
            if hkeys[s, k] != key[k]:
                same = False
                break
        if same:
            return s, True
        s = (s + 1) & mask


def _grid_add(
    H: Grid, nxt: IntArray, item: int, p: FloatArray, tag: int, d: int, inv: float
) -> None:
    """Prepend ``item`` (point ``p``, tag) to its cell's list ``nxt``."""
    hkeys, hused, hfirst, key, hcount = H.hkeys, H.hused, H.hfirst, H.key, H.hcount
    for k in range(d):
        key[k] = _cell(p, k, inv)
    key[d] = tag
    s, found = _slot(hkeys, hused, key, d + 1)
    if not found:
        hcount[0] += 1
        hused[s] = 1
        for k in range(d + 1):
            hkeys[s, k] = key[k]
        hfirst[s] = -1
    nxt[item] = hfirst[s]
    hfirst[s] = item


def _side(R: float, lev: int) -> float:
    """Cell side of level ``lev``: ``R / 3^lev``, computed the same way everywhere."""
    r = R
    for _ in range(lev):
        r = r / 3.0
    return r


def band(dist: float, R: float, levels: int) -> int:
    """The band of a neighbour distance: the finest level ``k < levels`` with ``dist <= r_k``."""
    k = 0
    while k < levels - 1 and dist <= _side(R, k + 1) * _SAFE:
        k += 1
    return k


def _grid_add_x(H: Grid, i: int, x: FloatArray, a: int, d: int, R: float) -> None:
    """Put sample ``i`` (features ``x``, action ``a``) into the grid of every level."""
    for lev in range(H.nextX.shape[0]):
        _grid_add(H, H.nextX[lev], i, x, lev * LEVEL_TAG + a, d, 1.0 / _side(R, lev))


def _band_add(H: Grid, e: int, y: FloatArray, b: int, lev: int, d: int, R: float) -> None:
    """Put edge ``e`` (successor ``y``, action ``b``) into the band list of level ``lev``."""
    _grid_add(H, H.nextB, e, y, BAND + lev * LEVEL_TAG + b, d, 1.0 / _side(R, lev))


def _grid_rebuild(G: Store, H: Grid, par: FloatArray, n: int, A: int) -> None:
    """Insert samples ``0..n-1`` into fresh hash arrays ``H`` (every level, the band lists)."""
    X, Y, act, done, dd = G.X, G.Y, G.act, G.done, G.dd
    R = par[P_R]
    d = X.shape[1]
    H.hcount[0] = 0
    for i in range(n):
        _grid_add_x(H, i, X[i], act[i], d, R)
        if done[i] == 0:
            for b in range(A):
                if dd[i, b] > 0.0:  # never switches (see sweep._forward)
                    _band_add(H, i * A + b, Y[i], b, band(dd[i, b], R, H.nextX.shape[0]), d, R)


#: Compiled into their callers (numba ``inline="always"``, see
#: :data:`~spt_dgpq.learner.cpace.kernels.values.INLINE`).
INLINE = (
    "_cell",
    "band_of",
    "_slot",
    "_side",
    "_grid_add",
    "_band_add",
    "_grid_add_x",
)

#: :func:`views` uncompiled: Python callers get plain numpy views of the buffers.
views_py = views

#: The uncompiled functions, by name (the tests run them against the compiled ones).
PYTHON = compile_kernels(globals(), inline=INLINE, exclude=("views_py", "meta_vector"))
