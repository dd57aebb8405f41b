"""The state of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace`: counters, warm-up, sample buffers.

:func:`alloc_buffers` (re)allocates the flat buffers of
:mod:`~spt_dgpq.learner.cpace.kernels.sweep` from a *compact state* (:func:`compact_state`: the
per-sample arrays cut to the ``n`` stored samples, the sweep queue in order, the caps'
per-step bound), which is also what a saved file holds; the hash grid is always rebuilt from
the samples (in insertion order, so its lists are the same as when the samples were added
one by one). :func:`check_compact` validates a compact state read from a file (shapes,
finiteness, index ranges, the reverse-edge lists), so a tampered file can never make a
compiled kernel index out of bounds or loop forever.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.learner.common.stats import LearnerStats
from spt_dgpq.learner.cpace.config import DerivedSettings
from spt_dgpq.learner.cpace.kernels import sweep as K
from spt_dgpq.learner.cpace.kernels.grid import M_A, M_LEVELS, meta_vector

__all__ = [
    "COMPACT_KEYS",
    "DEFAULT_LEVELS",
    "LEVEL_CHECK",
    "MAX_LEVELS",
    "CPaceStats",
    "Warmup",
    "alloc_buffers",
    "check_compact",
    "compact_state",
    "grid_levels",
]

#: The fewest grid levels (and the count of every version before it was chosen).
DEFAULT_LEVELS = 4
#: Most grid levels.
MAX_LEVELS = 8
#: Sample count of the first level check (then at every doubling).
LEVEL_CHECK = 1024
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

    def _train_columns(self) -> dict[str, float | int]:
        return {"train/backups": self.backups, "train/cap_refreshes": self.cap_refreshes}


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
    """Fresh buffers for ``capacity`` samples holding ``state`` (compact or full buffers).

    Args:
        state: A compact state (or the current buffers, which are compacted first), ``None``
            or empty for none.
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
    keys: int | None = None  # hash keys the samples need (at most the keys in use)
    if state and "fb" in state:
        if int(state["meta"][M_LEVELS]) == levels:  # else the new levels' keys are counted below
            keys = int(state["hcount"][0])
        state = compact_state(state, n)
    d = st.offset.shape[0]
    M = st.tlo.shape[0]
    NO = 3**d
    C = max(int(capacity), n + 1)
    S = _pow2(slots)
    if state:
        if keys is None:  # a loaded state or new levels: count them
            keys = _grid_cells(state, st.R, A, levels)
        S = max(S, _pow2(4 * (keys + 2)))
    nf, ni, nb = K.layout(C, d, A, M, S, NO, levels)
    fb, ib, bb = np.zeros(nf), np.zeros(ni, np.int64), np.zeros(nb, np.int8)
    meta = meta_vector(C, d, A, M, S, NO, levels)
    G, H = K.views_py(fb, ib, bb, meta)
    new: dict[str, np.ndarray] = {**G._asdict(), **H._asdict()}
    for k in ("nn", "head", "enext", "eprev", "hfirst", "nextX", "nextB", "coll"):
        new[k][:] = -1
    new["dd"][:] = K.BIG
    new["ncd"][:] = K.BIG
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
