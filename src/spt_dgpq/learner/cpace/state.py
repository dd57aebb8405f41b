"""The state of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace`: counters, warm-up, sample buffers.

:func:`alloc_buffers` allocates the flat buffers of
:mod:`~spt_dgpq.learner.cpace.kernels.sweep` from a *compact state* (:func:`compact_state`: the
per-sample arrays cut to the ``n`` stored samples, the sweep queue in order, the caps'
per-step bound), which is also what a saved file holds; the hash grid is then rebuilt from
the samples (in insertion order, so its lists are the same as when the samples were added
one by one). Buffers in use are re-laid instead (:func:`relayout_buffers`: more samples,
hash slots or grid levels), in place where the platform can remap memory, so that growing
them never holds the old and the new buffers at once; more capacity alone keeps the grid as
it is (:func:`grow_buffers`). :func:`check_compact` validates a compact state read from a
file (shapes, finiteness, index ranges, the reverse-edge lists), so a tampered file can
never make a compiled kernel index out of bounds or loop forever.
"""

from __future__ import annotations

import contextlib
import mmap
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.learner.common.stats import LearnerStats
from spt_dgpq.learner.cpace.config import DerivedSettings
from spt_dgpq.learner.cpace.kernels import sweep as K
from spt_dgpq.learner.cpace.kernels.grid import (
    M_A,
    M_C,
    M_D,
    M_LEVELS,
    M_M,
    M_NO,
    M_S,
    Grid,
    Store,
    meta_vector,
)

__all__ = [
    "COMPACT_KEYS",
    "DEFAULT_LEVELS",
    "FIRST_CAPACITY",
    "LEVEL_CHECK",
    "MAX_LEVELS",
    "CPaceStats",
    "Warmup",
    "alloc_buffers",
    "check_compact",
    "compact_state",
    "grid_levels",
    "grow_buffers",
    "relayout_buffers",
]

#: The fewest grid levels (and the count of every version before it was chosen).
DEFAULT_LEVELS = 4
#: Most grid levels.
MAX_LEVELS = 8
#: Sample count of the first level check (then at every doubling).
LEVEL_CHECK = 1024
#: Sample capacity of the first buffers at most (then doubled when full): a
#: ``learn(40_000)`` gets all of its samples at once, a longer one memory that follows the
#: stored samples, not its step count.
FIRST_CAPACITY = 65_536
#: Sample-weighted mean number of samples per finest cell above which :func:`grid_levels`
#: adds a level.
LEVEL_OCCUPANCY = 256.0

#: Per-sample arrays of the compact state (first axis = the ``n`` samples).
_PER_SAMPLE = ("X", "Y", "act", "rew", "done", "cap", "q", "ql", "nn", "dd", "head", "ncd")
#: Every array of a compact state.
COMPACT_KEYS = (*_PER_SAMPLE, "enext", "eprev", "coll", "queue_items", "umax")


@dataclass
class CPaceStats(LearnerStats):
    """Counters of an SPT-CPACE run (cumulative): the shared ones, backups and cap refreshes."""

    backups: int = 0
    cap_refreshes: int = 0
    refresh_queued: int = 0
    #: Times ``escalate_after`` raised the decision interval.
    escalations: int = 0

    def _train_columns(self) -> dict[str, float | int]:
        return {
            "train/backups": self.backups,
            "train/cap_refreshes": self.cap_refreshes,
            "train/escalations": self.escalations,
        }


class Warmup:
    """The warm-up transitions (state units), kept until the settings are derived.

    Args:
        dim: State dimension ``d``.
    """

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self._rows: list[tuple[FloatArray, int, float, FloatArray, int]] = []

    @property
    def size(self) -> int:
        """Transitions stored."""
        return len(self._rows)

    def add(self, s: FloatArray, a: int, r: float, s2: FloatArray, dn: int) -> None:
        """Store one transition (``s, s2``: ``(d,)`` states; ``r``: normalised reward)."""
        self._rows.append((np.array(s, np.float64), int(a), float(r), np.array(s2, np.float64), dn))

    def arrays(self) -> tuple[FloatArray, IntArray, FloatArray, FloatArray, IntArray]:
        """``(S (n, d), actions (n,), rewards (n,), S2 (n, d), done codes (n,))``."""
        d = self.dim
        rows = self._rows
        S = np.array([w[0] for w in rows], np.float64).reshape(-1, d)
        a = np.array([w[1] for w in rows], np.int64)
        r = np.array([w[2] for w in rows], np.float64)
        S2 = np.array([w[3] for w in rows], np.float64).reshape(-1, d)
        dn = np.array([w[4] for w in rows], np.int64)
        return S, a, r, S2, dn

    @classmethod
    def from_arrays(
        cls, dim: int, S: FloatArray, a: IntArray, r: FloatArray, S2: FloatArray, dn: IntArray
    ) -> Warmup:
        """Inverse of :meth:`arrays`."""
        w = cls(dim)
        for k in range(S.shape[0]):
            w.add(S[k], int(a[k]), float(r[k]), S2[k], int(dn[k]))
        return w


def _pow2(n: int) -> int:
    return 1 << int(np.ceil(np.log2(max(n, 16))))


def compact_state(buffers: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """The compact state of the first ``n`` samples (copies)."""
    A = int(buffers["meta"][M_A])
    out = {k: buffers[k][:n].copy() for k in _PER_SAMPLE}
    out["enext"] = buffers["enext"][: n * A].copy()
    out["eprev"] = buffers["eprev"][: n * A].copy()
    out["coll"] = buffers["coll"][: int(buffers["ncoll"][0])].copy()
    qs, queue = buffers["qstate"], buffers["queue"]
    C = queue.shape[0]
    out["queue_items"] = np.array(
        [int(queue[(int(qs[0]) + t) % C]) for t in range(int(qs[2]))], np.int64
    )
    out["umax"] = buffers["umax"].copy()
    return out


def _grid_cells(state: dict[str, np.ndarray], R: float, A: int, levels: int) -> int:
    """Distinct hash keys the samples of ``state`` occupy (every level, the band lists).

    Counted on one 64-bit hash per key (:func:`_cell_hash`; a collision, as rare as in any
    64-bit hash, would undercount by one, and the table is sized at 4x the count).
    """
    X, Y, act = state["X"], state["Y"], state["act"]
    boot = state["done"] == 0
    dd = state["dd"].reshape(-1, A)
    sides = [R / 3.0**lev for lev in range(levels)]
    keys = [_cell_hash(X, r, act + lev * 1_000_000) for lev, r in enumerate(sides)]
    for b in range(A):
        bands = np.zeros(dd.shape[0], np.int64)
        for lev in range(1, levels):
            bands[dd[:, b] <= sides[lev]] = lev
        for lev, r in enumerate(sides):
            sel = boot & (bands == lev)
            keys.append(
                _cell_hash(Y[sel], r, np.full(int(sel.sum()), 500_000 + lev * 1_000_000 + b))
            )
    allk = np.concatenate(keys)
    return int(np.unique(allk).shape[0]) if allk.shape[0] else 0


def _cell_hash(P: FloatArray, side: float, tag: IntArray) -> NDArray[np.uint64]:
    """One 64-bit hash per point of ``P`` ``(n, d)``: its cell at ``side`` and its tag."""
    d = P.shape[1]
    mix = np.array([0x9E3779B97F4A7C15 >> (3 * k) | 1 for k in range(d + 1)], np.uint64)
    cells = np.clip(np.floor(P / side), -(2.0**62), 2.0**62).astype(np.int64).view(np.uint64)
    out: NDArray[np.uint64] = cells @ mix[:d] + tag.astype(np.int64).view(np.uint64) * mix[d]
    return out


def grid_levels(X: FloatArray, R: float) -> int:
    """Levels of the neighbour-search grid for the sample features ``X`` ``(n, d)``.

    A search scans the ``3^d`` cells around a point at every level down to the finest, and
    every sample listed in the finest ones; where samples crowd into few cells (an initial
    set of lower dimension than the state: the aircraft's segment of pitch angles gets
    every episode's first sample) a finer level pays, elsewhere it only adds lookups.
    Levels are added from :data:`DEFAULT_LEVELS` while the sample-weighted mean occupancy
    of the finest cells exceeds :data:`LEVEL_OCCUPANCY`, up to :data:`MAX_LEVELS`. Speed
    only: the search is exact at any level count, so the results never depend on it.
    """
    levels = DEFAULT_LEVELS
    if X.shape[0] == 0 or not R > 0.0:
        return levels
    none = np.zeros(X.shape[0], np.int64)
    while levels < MAX_LEVELS:
        # one hash per cell (a collision, as rare as in any 64-bit hash, merges two cells)
        _, counts = np.unique(_cell_hash(X, R / 3.0 ** (levels - 1), none), return_counts=True)
        if float(counts @ counts) / float(counts.sum()) <= LEVEL_OCCUPANCY:
            break
        levels += 1
    return levels


def alloc_buffers(
    state: dict[str, np.ndarray] | None,
    n: int,
    capacity: int,
    slots: int,
    A: int,
    st: DerivedSettings,
    par: FloatArray,
    levels: int = DEFAULT_LEVELS,
) -> tuple[dict[str, np.ndarray], int, int]:
    """Buffers for ``capacity`` samples holding ``state`` (compact or full buffers).

    Args:
        state: A compact state, the current buffers (re-laid by :func:`relayout_buffers`,
            which empties the dict), ``None`` or empty for none.
        n: Samples in ``state``.
        capacity: Samples the new buffers hold (``>= n + 1``).
        slots: Hash slots wanted (rounded up to a power of two, enlarged if the samples need
            more).
        A: Number of actions.
        st: The derived settings (target boxes, neighbour radius).
        par: The kernels' parameter vector.
        levels: Levels of the neighbour-search grid (:func:`grid_levels`).

    Returns:
        ``(buffers, capacity, slots)``: the named views (plus ``fb``, ``ib``, ``bb``,
        ``meta``).
    """
    C = max(int(capacity), n + 1)
    S = _pow2(slots)
    if state and "fb" in state:
        if int(state["meta"][M_LEVELS]) == levels:  # hash keys the samples need at most
            keys = int(state["hcount"][0])
        else:  # the new levels' keys, counted on the samples (views, no copies)
            keys = _grid_cells({k: state[k][:n] for k in _CELL_KEYS}, st.R, A, levels)
        S = max(S, _pow2(4 * (keys + 2)))
        return relayout_buffers(state, n, C, S, levels, par)
    d = st.offset.shape[0]
    M = st.tlo.shape[0]
    NO = 3**d
    if state:
        S = max(S, _pow2(4 * (_grid_cells(state, st.R, A, levels) + 2)))
    nf, ni, nb = K.layout(C, d, A, M, S, NO, levels)
    fb, ib, bb = _flat(nf, np.float64), _flat(ni, np.int64), _flat(nb, np.int8)
    meta = meta_vector(C, d, A, M, S, NO, levels)
    G, H = K.views_py(fb, ib, bb, meta)
    new: dict[str, np.ndarray] = {**G._asdict(), **H._asdict()}
    for k, fill in _FILL.items():
        new[k][:] = fill
    if state:
        for k in _PER_SAMPLE:
            new[k][:n] = state[k]
        new["enext"][: n * A] = state["enext"]
        new["eprev"][: n * A] = state["eprev"]
        nc = state["coll"].shape[0]
        new["coll"][:nc] = state["coll"]
        new["ncoll"][0] = nc
        items = state["queue_items"]
        new["queue"][: items.shape[0]] = items
        new["inq"][items] = 1
        new["qstate"][:] = [0, items.shape[0] % C, items.shape[0]]
        new["umax"][:] = state["umax"]
    new["tlo"][:] = st.tlo
    new["thi"][:] = st.thi
    new["offs"][:] = np.array(np.meshgrid(*([[-1, 0, 1]] * d), indexing="ij")).reshape(d, -1).T
    new.update(fb=fb, ib=ib, bb=bb, meta=meta)
    K.step_rebuild_grid(fb, ib, bb, meta, par, n)
    return new, C, S


#: The sample arrays :func:`_grid_cells` reads.
_CELL_KEYS = ("X", "Y", "act", "done", "dd")
#: Initial value of the entries no sample uses yet (the other arrays start at 0).
_FILL: dict[str, float] = {
    "nn": -1, "head": -1, "enext": -1, "eprev": -1, "hfirst": -1, "nextX": -1, "nextB": -1,
    "coll": -1, "dd": K.BIG, "ncd": K.BIG,
}  # fmt: skip
#: Arrays whose first axis is the sample: their first ``n`` rows are state.
_ROWS = (*_PER_SAMPLE, "mcq", "inq")
#: The hash grid (copied when the slots and levels stay, else rebuilt).
_GRID = ("hkeys", "hused", "hfirst", "hcount", "nextX", "nextB")
#: Arrays kept whole.
_WHOLE = ("tlo", "thi", "umax", "offs", "ncoll")
#: Items a move copies at once (8 MiB of float64).
_CHUNK = 1 << 20


def _flat(size: int, dtype: type) -> np.ndarray:
    """A zeroed flat buffer of ``size`` items that :func:`_enlarged` can grow in place.

    Backed by an anonymous private memory map where the platform has one (growing remaps
    its pages, nothing is copied), else by an ordinary array.
    """
    item = np.dtype(dtype).itemsize
    try:
        mm = mmap.mmap(-1, max(size, 1) * item, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    except (AttributeError, OSError, ValueError):
        return np.zeros(size, dtype)
    with contextlib.suppress(AttributeError, OSError):
        mm.madvise(mmap.MADV_HUGEPAGE)  # as numpy does for its large arrays
    return np.frombuffer(mm, dtype, count=size)


def _enlarged(flats: dict[str, np.ndarray], key: str, size: int) -> tuple[np.ndarray, bool]:
    """``flats[key]`` (popped) grown to ``size`` items in place, or as it was.

    ``(array, grown)``: grown in place (the first items kept, the rest 0) where it is a
    :func:`_flat` mapping that nothing else refers to, else the array unchanged.
    """
    arr = flats.pop(key)
    base = arr.base
    mm = base.obj if isinstance(base, memoryview) else None
    if not isinstance(mm, mmap.mmap) or size < arr.shape[0]:
        return arr, False
    dtype, old = arr.dtype, arr.shape[0]
    del arr, base  # the array's export of the map: a resize needs none left
    try:
        mm.resize(max(size, 1) * dtype.itemsize)
    except (BufferError, OSError, SystemError, ValueError):  # another view, or no mremap
        return np.frombuffer(mm, dtype, count=old), False
    return np.frombuffer(mm, dtype, count=size), True


def _move(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:] = src`` (1-D) where ``dst`` lies above ``src`` or elsewhere: back to front."""
    for hi in range(src.shape[0], 0, -_CHUNK):
        lo = max(hi - _CHUNK, 0)
        dst[lo:hi] = src[lo:hi]  # numpy buffers an overlap within the chunk


def _move_state(
    old_views: tuple[Store, Grid], new: dict[str, np.ndarray], n: int, keep_grid: bool
) -> IntArray:
    """Move the state of ``n`` samples from the old layout's views into the new one's.

    The arrays go highest address first, each back to front (:func:`_move`), so that in a
    buffer grown in place a move only overwrites what has been moved already. Returns the
    sweep queue in its order (a copy; the new queue is written by the caller).
    """
    G0, H0 = old_views
    old = {**G0._asdict(), **H0._asdict()}
    A = G0.nn.shape[1]
    qs = old["qstate"]
    queue: IntArray = old["queue"][(int(qs[0]) + np.arange(int(qs[2]))) % old["queue"].shape[0]]
    nc = int(old["ncoll"][0])
    address = {k: v.__array_interface__["data"][0] for k, v in old.items()}
    for k in sorted(old, key=address.__getitem__, reverse=True):
        src, dst, fill = old[k], new[k], _FILL.get(k, 0)
        if k in _GRID and not keep_grid:
            dst[...] = fill
        elif k == "nextX":
            for lev in range(dst.shape[0] - 1, -1, -1):
                _move(dst[lev, :n], src[lev, :n])
                dst[lev, n:] = fill
        elif k in _ROWS or k in ("enext", "eprev", "nextB", "coll"):
            used = nc if k == "coll" else (n * A if k in ("enext", "eprev", "nextB") else n)
            width = src.size // src.shape[0] if k in _ROWS else 1
            flat_dst = dst.reshape(-1)
            _move(flat_dst[: used * width], src.reshape(-1)[: used * width])
            flat_dst[used * width :] = fill
        elif k in _GRID or k in _WHOLE:
            _move(dst.reshape(-1), src.reshape(-1))
        else:  # the queue and its state (the caller), scratch, the deploy slopes
            dst[...] = 0
    return queue


def relayout_buffers(
    buffers: dict[str, np.ndarray], n: int, capacity: int, slots: int, levels: int, par: FloatArray
) -> tuple[dict[str, np.ndarray], int, int]:
    """The buffers re-laid for ``capacity`` samples, ``slots`` hash slots and ``levels``.

    Every piece of state is kept: the samples, the neighbour graph, the values and the
    collisions as they are, the sweep queue in its order (re-laid from the front of its
    ring), the hash grid copied when the slots and levels stay (its lists hold sample and
    edge indices, which do not depend on the capacity) and rebuilt otherwise. A run goes on
    bit for bit as with buffers of that size from the start. The deploy model's slopes are
    not kept (the deploy code refits them).

    Where no array grows smaller, each flat buffer is grown in place (:func:`_enlarged`)
    and its arrays moved up to their new offsets, last first, so that the old and the new
    buffers are never held at once; elsewhere (or while something else holds a view of a
    buffer) the state is copied into new buffers.

    Args:
        buffers: The current buffers (:func:`alloc_buffers`'s); emptied (its views would
            refer to the old layout).
        n: Samples stored in them.
        capacity: Samples the new buffers hold (raised to ``n + 1``).
        slots: Hash slots (a power of two, at least twice the keys in use).
        levels: Grid levels.
        par: The kernels' parameter vector (for a rebuild of the grid).

    Returns:
        ``(buffers, capacity, slots)``.
    """
    meta0 = buffers["meta"]
    d, A, M, NO = int(meta0[M_D]), int(meta0[M_A]), int(meta0[M_M]), int(meta0[M_NO])
    C0, S0, L0 = int(meta0[M_C]), int(meta0[M_S]), int(meta0[M_LEVELS])
    C, S = max(int(capacity), n + 1), int(slots)
    keep_grid = S == S0 and levels == L0
    up = C >= C0 and S >= S0 and levels >= L0  # every array as large: offsets only move up
    meta = meta_vector(C, d, A, M, S, NO, levels)
    flats = {k: buffers.pop(k) for k in ("fb", "ib", "bb")}
    buffers.clear()
    olds: list[np.ndarray] = []
    news: list[np.ndarray] = []
    for key, size, dtype in zip(tuple(flats), K.layout(C, d, A, M, S, NO, levels),
                                (np.float64, np.int64, np.int8), strict=True):  # fmt: skip
        arr, grown = _enlarged(flats, key, size) if up else (flats.pop(key), False)
        olds.append(arr)
        news.append(arr if grown else _flat(size, dtype))
    fb, ib, bb = news
    G1, H1 = K.views_py(fb, ib, bb, meta)
    new = {**G1._asdict(), **H1._asdict()}
    queue = _move_state(K.views_py(olds[0], olds[1], olds[2], meta0), new, n, keep_grid)
    del olds, arr  # the old buffers, where they were not grown in place
    new["queue"][: queue.shape[0]] = queue
    new["qstate"][:] = [0, queue.shape[0] % C, queue.shape[0]]
    new.update(fb=fb, ib=ib, bb=bb, meta=meta)
    if not keep_grid:
        K.step_rebuild_grid(fb, ib, bb, meta, par, n)
    return new, C, S


def grow_buffers(
    buffers: dict[str, np.ndarray], n: int, capacity: int, par: FloatArray
) -> tuple[dict[str, np.ndarray], int]:
    """:func:`relayout_buffers` to ``capacity`` samples, the hash slots and levels kept.

    Returns:
        ``(buffers, capacity)``.
    """
    meta = buffers["meta"]
    out, C, _ = relayout_buffers(buffers, n, capacity, int(meta[M_S]), int(meta[M_LEVELS]), par)
    return out, C


def _check_edges(state: dict[str, np.ndarray], n: int, A: int) -> str | None:
    """The reverse-edge lists are consistent with ``nn`` (``None``) or what is wrong."""
    nn = state["nn"].reshape(-1)
    enext, eprev, head = state["enext"], state["eprev"], state["head"]
    E = n * A
    for name, arr, hi in (
        ("nn", nn, n),
        ("enext", enext, E),
        ("eprev", eprev, E),
        ("head", head, E),
    ):
        if arr.shape[0] and (arr.min() < -1 or arr.max() >= hi):
            return f"{name} out of range"
    linked = nn >= 0
    if np.any(enext[~linked] != -1) or np.any(eprev[~linked] != -1):
        return "an unlinked edge has list pointers"
    nx = enext[linked]
    e_ids = np.flatnonzero(linked)
    has_next = nx >= 0
    if np.any(nn[nx[has_next]] != nn[e_ids[has_next]]) or np.any(
        eprev[nx[has_next]] != e_ids[has_next]
    ):
        return "enext/eprev disagree"
    heads = head >= 0
    if np.any(nn[head[heads]] != np.flatnonzero(heads)) or np.any(eprev[head[heads]] != -1):
        return "head disagrees with nn"
    first = e_ids[eprev[linked] == -1]
    if not np.array_equal(np.sort(head[nn[first]]), np.sort(first)):
        return "a list start is not its sample's head"
    return None


def check_compact(state: dict[str, np.ndarray], n: int, A: int, d: int) -> str | None:
    """Validate a compact state read from a file: ``None`` if sound, else what is wrong."""
    shapes: dict[str, tuple[int, ...]] = {
        "X": (n, d), "Y": (n, d), "act": (n,), "rew": (n,), "done": (n,), "cap": (n,),
        "q": (n,), "ql": (n,), "nn": (n, A), "dd": (n, A), "head": (n,), "ncd": (n, A),
        "enext": (n * A,), "eprev": (n * A,), "umax": (d,),
    }  # fmt: skip
    for k in COMPACT_KEYS:
        if k not in state:
            return f"{k} missing"
    for k, shape in shapes.items():
        if state[k].shape != shape:
            return f"{k} has shape {state[k].shape}, expected {shape}"
    for k in ("X", "Y", "rew", "cap", "q", "ql", "umax", "dd", "ncd"):
        if state[k].dtype.kind != "f" or not np.all(np.isfinite(state[k])):
            return f"{k} is not finite"
    if np.any(state["umax"] <= 0):
        return "umax must be > 0"
    for k in ("act", "done", "nn", "head", "enext", "eprev", "coll", "queue_items"):
        if state[k].dtype.kind not in "iu":
            return f"{k} is not an integer array"
    if n and (state["act"].min() < 0 or state["act"].max() >= A):
        return "act out of range"
    if not np.all(np.isin(state["done"], (0, 1, 2, 3))):
        return "done codes must be 0-3"
    why = _check_index_sets(state, n)
    return why if why is not None else _check_edges(state, n, A)


def _check_index_sets(state: dict[str, np.ndarray], n: int) -> str | None:
    """``coll`` and ``queue_items`` hold distinct sample indices (collisions for ``coll``)."""
    for k in ("coll", "queue_items"):
        arr = state[k]
        if arr.ndim != 1 or (arr.shape[0] and (arr.min() < 0 or arr.max() >= n)):
            return f"{k} out of range"
        if np.unique(arr).shape[0] != arr.shape[0]:
            return f"{k} has repeats"
    if np.any(state["done"][state["coll"]] != 2):
        return "coll names a sample that is not a collision"
    return None
