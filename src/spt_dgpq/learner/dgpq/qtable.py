r"""DGPQ's optimistic Lipschitz Q table (Grande, Walsh & How 2014, Eq. 7).

For every action ``a`` the table stores a set of "basis vectors" ``BV_a = {(s_i, mu_i)}`` and
represents the optimistic upper bound

.. math::

    \hat Q_a(s) = \min\Big(V_{max},\; \min_{(s_i, \mu_i) \in BV_a}
        \mu_i + L \, d(s, s_i)\Big)                                   \qquad (7)

where ``L`` is the Lipschitz constant ``L_Q`` of ``Q*`` in the chosen metric ``d`` and only the
points stored for the *same* action enter the minimum. An empty table is ``V_max`` everywhere.
The metric is evaluated on the weighted difference ``scale * (s - s_i)`` (``scale`` is a
per-dimension positive weight, e.g. the inverse of each state coordinate's range), with
``"l1"`` (the paper's choice), ``"l2"`` or ``"linf"``.

Inserting a point ``(s, mu)`` for action ``a`` (DGPQ Algorithm 1, line 14) removes every stored
point ``j`` of that action whose cone the new one dominates, ``mu + L d(s, s_j) <= mu_j``; by
the triangle inequality this does not change the represented function other than lowering it
where the new cone is lower. DGPQ only inserts when the new value is more than ``2 eps1`` below
``Q_a(s)``, so the new point is never dominated there; this class stays correct regardless: a
point that is dominated by a stored point (``mu_j + L d(s_j, s) <= mu``) or by the cap
(``mu >= V_max``) is not inserted, and :meth:`LipschitzQTable.update` returns ``False``.
Equivalently, a point is inserted iff ``mu < Q_a(s)``.

Layout (for speed): all actions' points live in one column-major array of shape
``(d, capacity)``, one contiguous block of columns per action with spare room (a block doubles
when full); unused columns hold the value ``+inf``, so they never win the minimum. Eq. 7 for
every action at once (the learner's hot path: the greedy action and the bootstrap target of
Algorithm 1, lines 6 and 8) and the insertion with pruning run in
:mod:`spt_dgpq.learner.dgpq.kernels`
(numba when installed, else numpy; both give the same bits).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal, cast, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._checks import FloatArray, IntArray, finite_real, integer, positive_real
from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.learner.dgpq import kernels as _k
from spt_dgpq.learner.dgpq.tablechecks import (
    FORMAT,
    FORMAT_VERSION,
    action_index,
    check_format,
    saved_points,
    scale_vector,
    state_batch,
    state_item,
    state_vector,
)

__all__ = ["LipschitzQTable", "Metric", "StateValue"]

Metric = Literal["l1", "l2", "linf"]
"""Name of the distance used in Eq. 7: ``"l1"`` (paper, §6), ``"l2"`` or ``"linf"``."""

StateValue = NDArray[Any] | float | int | str
"""Value type of :meth:`LipschitzQTable.state_dict` entries."""

_METRICS: tuple[str, ...] = get_args(Metric)
_METRIC_CODE = {"l1": 0, "l2": 1, "linf": 2}
_INITIAL_CAPACITY = 64
_REORDER_MIN = 256  # re-sort a block once it has grown past 2x its sorted part + this
_TAIL_SORT = 512  # k-d sort the newest slots of a block in chunks of this many


class LipschitzQTable:
    """Optimistic Lipschitz upper-bound Q table for ``n_actions`` actions (DGPQ Eq. 7).

    Args:
        n_actions: Number of discrete actions ``|A| >= 1``.
        dim: State dimension ``d >= 1``.
        lipschitz: Lipschitz constant ``L_Q > 0`` of ``Q*`` in the chosen metric (value units
            per unit of weighted distance).
        v_max: Value cap ``V_max`` (finite), the value of an empty table, typically
            ``R_max / (1 - gamma)``.
        metric: Distance ``d`` of Eq. 7: ``"l1"`` (the paper's), ``"l2"`` or ``"linf"``.
        scale: Per-dimension positive weights, shape ``(d,)``; distances are computed on
            ``scale * (s - s_i)``. ``None`` means all ones.

    Raises:
        ConfigError: If an argument is invalid.
    """

    def __init__(
        self,
        n_actions: int,
        dim: int,
        lipschitz: float,
        v_max: float,
        metric: Metric = "l1",
        scale: ArrayLike | None = None,
    ) -> None:
        self._n_actions = integer(n_actions, "n_actions", 1)
        self._dim = integer(dim, "dim", 1)
        self._lipschitz = positive_real(
            lipschitz, "lipschitz", "pass a positive Lipschitz constant"
        )
        self._v_max = finite_real(v_max, "v_max")
        if metric not in _METRICS:
            raise ConfigError(f"metric: must be one of {list(_METRICS)} (got {metric!r})")
        self._metric: Metric = metric
        self._metric_code = _METRIC_CODE[metric]
        self._scale = scale_vector(scale, self._dim)
        self._scaled = bool(np.any(self._scale != 1.0))
        self._reset_storage(_INITIAL_CAPACITY)

    # ------------------------------------------------------------------ storage

    def _reset_storage(self, capacity: int) -> None:
        """Allocate empty storage: a block of ``capacity`` slots per action, no points."""
        n_act = self._n_actions
        bucket = _k.BUCKET
        cap = max(bucket, -(-int(capacity) // bucket) * bucket)
        self._cap = np.full(n_act, cap, dtype=np.int64)
        self._base = np.arange(n_act, dtype=np.int64) * cap
        self._slots = np.zeros(n_act, dtype=np.int64)  # used slots, tombstones included
        self._counts = np.zeros(n_act, dtype=np.int64)  # live points
        self._sorted = np.zeros(n_act, dtype=np.int64)  # slots at the last k-d reorder
        self._tail = np.zeros(n_act, dtype=np.int64)  # first slot of the unsorted tail
        self._inserted = 0  # insertions so far (the next point's number)
        self._allocate(n_act * cap)

    def _allocate(self, total: int) -> None:
        d, nb = self._dim, total // _k.BUCKET
        # Scaled coordinates used for distances, and raw coordinates returned to users.
        self._pts = np.zeros((d, total), dtype=np.float64)
        self._raw = np.zeros((d, total), dtype=np.float64) if self._scaled else self._pts
        self._mu = np.full(total, np.inf, dtype=np.float64)
        self._seq = np.zeros(total, dtype=np.int64)  # insertion number of each slot
        self._blo = np.full((d, nb), np.inf, dtype=np.float64)
        self._bhi = np.full((d, nb), -np.inf, dtype=np.float64)
        self._bmin = np.full(nb, np.inf, dtype=np.float64)
        self._bmax = np.full(nb, -np.inf, dtype=np.float64)

    def _rebuild(self, a: int, lo: int | None = None, n: int | None = None) -> None:
        """Recompute the bucket index over slots ``[lo, lo + n)`` (default: all of block a)."""
        lo = int(self._base[a]) if lo is None else lo
        n = int(self._cap[a]) if n is None else n
        bucket = _k.BUCKET
        _k.rebuild_buckets(
            self._pts,
            self._mu,
            self._blo,
            self._bhi,
            self._bmin,
            self._bmax,
            lo,
            -(-n // bucket) * bucket,
        )

    def _gather(self, lo: int, cols: NDArray[np.intp]) -> None:
        """Write the slots ``cols`` (all arrays of a slot) to ``lo, lo + 1, ...`` in order."""
        hi = lo + cols.shape[0]
        self._pts[:, lo:hi] = self._pts[:, cols]
        if self._scaled:
            self._raw[:, lo:hi] = self._raw[:, cols]
        self._mu[lo:hi] = self._mu[cols]
        self._seq[lo:hi] = self._seq[cols]

    def _live(self, a: int) -> NDArray[np.intp]:
        """Slots of action ``a``'s live points, in storage order."""
        lo = int(self._base[a])
        return np.flatnonzero(np.isfinite(self._mu[lo : lo + int(self._slots[a])])) + lo

    def _compact(self, a: int, sort: bool) -> None:
        """Drop the tombstones of block ``a`` (stably, or into k-d leaf order if ``sort``)."""
        lo, n = int(self._base[a]), int(self._slots[a])
        live = self._live(a)
        k = live.shape[0]
        self._gather(lo, live[_k.kd_order(self._pts[:, live])] if sort else live)
        self._mu[lo + k : lo + n] = np.inf
        self._slots[a] = k
        if sort:
            self._sorted[a] = k
            self._tail[a] = k // _k.BUCKET * _k.BUCKET
        else:
            self._tail[a] = min(int(self._tail[a]), k // _k.BUCKET * _k.BUCKET)
        self._rebuild(a)

    def _sort_tail(self, a: int) -> None:
        """k-d sort the slots appended since the last sort (bucket-aligned).

        This keeps their buckets spatially compact too (consecutive states of a fast
        trajectory are not).
        """
        lo = int(self._base[a]) + int(self._tail[a])
        hi = int(self._base[a]) + int(self._slots[a])
        self._gather(lo, _k.kd_order(self._pts[:, lo:hi]) + lo)
        self._rebuild(a, lo, hi - lo)
        self._tail[a] = int(self._slots[a]) // _k.BUCKET * _k.BUCKET

    def _make_room(self, a: int) -> None:
        """Block ``a`` is full: compact it if at least half are tombstones, else double it."""
        if 2 * int(self._counts[a]) <= int(self._cap[a]):
            self._compact(a, sort=False)
            return
        old = (self._pts, self._raw, self._mu, self._seq, self._base.copy(), self._slots.copy())
        self._cap[a] *= 2
        self._base = np.concatenate([[0], np.cumsum(self._cap)[:-1]]).astype(np.int64)
        self._allocate(int(self._cap.sum()))
        pts, raw, mu, seq, base, slots = old
        for b in range(self._n_actions):
            src, n, dst = int(base[b]), int(slots[b]), int(self._base[b])
            self._pts[:, dst : dst + n] = pts[:, src : src + n]
            if self._scaled:
                self._raw[:, dst : dst + n] = raw[:, src : src + n]
            self._mu[dst : dst + n] = mu[src : src + n]
            self._seq[dst : dst + n] = seq[src : src + n]
            self._rebuild(b)

    # ------------------------------------------------------------------ validation

    def _state(self, s: ArrayLike, field: str = "s") -> FloatArray:
        """Validate one state ``(d,)``; return its *scaled* coordinates."""
        x = state_vector(s, self._dim, field)
        return x * self._scale if self._scaled else x

    def _action(self, a: object) -> int:
        return action_index(a, self._n_actions)

    # ------------------------------------------------------------------ queries

    def values(self, s: ArrayLike) -> FloatArray:
        """All actions' values at one state (Eq. 7).

        Args:
            s: State, shape ``(d,)``.

        Returns:
            ``Q_a(s)`` for every action, shape ``(n_actions,)`` (a new array).

        Raises:
            ConfigError: If ``s`` has the wrong shape or is not finite.
        """
        return self.values_unchecked(self._state(s))

    def values_unchecked(self, x: FloatArray) -> FloatArray:
        """:meth:`values` for an already validated, *scaled*, float64 state ``(d,)``.

        The learner's hot path (it validates its features once); no checks are made.
        """
        out = np.empty(self._n_actions, dtype=np.float64)
        _k.values_one(
            self._pts,
            self._mu,
            self._base,
            self._slots,
            self._blo,
            self._bhi,
            self._bmin,
            x,
            self._lipschitz,
            self._v_max,
            self._metric_code,
            out,
        )
        return out

    def value(self, s: ArrayLike, a: int) -> float:
        """One action's value ``Q_a(s)`` (Eq. 7).

        Args:
            s: State, shape ``(d,)``.
            a: Action index in ``[0, n_actions)``.

        Returns:
            ``Q_a(s)`` as a float; bit-identical to ``values(s)[a]``.

        Raises:
            ConfigError: If ``s`` or ``a`` is invalid.
        """
        x = self._state(s)
        a = self._action(a)
        return float(self.values_unchecked(x)[a])

    def cone(self, s: ArrayLike, x: ArrayLike, mu: float) -> float:
        """The value ``mu + L d(s, x)`` of one cone (same formula and bits as Eq. 7's terms).

        Args:
            s: Apex of the cone, *scaled* coordinates ``(d,)``.
            x: Query state, *scaled* coordinates ``(d,)``.
            mu: Value at the apex.

        Returns:
            ``mu + L d(s, x)``.
        """
        code = self._metric_code
        acc = 0.0
        for k, (si, xi) in enumerate(
            zip(np.asarray(s, float).tolist(), np.asarray(x, float).tolist(), strict=True)
        ):
            t = si - xi
            if code == 0:
                acc = abs(t) if k == 0 else acc + abs(t)
            elif code == 1:
                acc = t * t if k == 0 else acc + t * t
            elif abs(t) > acc or k == 0:
                acc = abs(t)
        if code == 1:
            acc = math.sqrt(acc)
        return acc * self._lipschitz + mu

    def values_batch(self, states: ArrayLike) -> FloatArray:
        """All actions' values at many states (vectorised Eq. 7).

        Args:
            states: States, shape ``(n, d)`` (``n`` may be 0).

        Returns:
            ``Q_a(s_k)``, shape ``(n, n_actions)``; row ``k`` equals ``values(states[k])``
            bit for bit.

        Raises:
            ConfigError: If ``states`` has the wrong shape or is not finite.
        """
        x = state_batch(states, self._dim)
        x = np.ascontiguousarray(x * self._scale if self._scaled else x)
        out = np.empty((x.shape[0], self._n_actions), dtype=np.float64)
        if x.shape[0]:
            _k.values_many(
                self._pts,
                self._mu,
                self._base,
                self._slots,
                self._blo,
                self._bhi,
                self._bmin,
                x,
                self._lipschitz,
                self._v_max,
                self._metric_code,
                out,
            )
        return out

    # ------------------------------------------------------------------ update

    def update(self, s: ArrayLike, a: int, mu: float) -> bool:
        """Insert the cone ``mu + L d(s, .)`` for action ``a`` and prune what it dominates.

        Implements the table update of DGPQ (Algorithm 1, line 14, §4.2): the point ``(s, mu)``
        is added and every stored point ``j`` of action ``a`` with ``mu + L d(s, s_j) <= mu_j``
        is deleted. If the new point is itself dominated, i.e. ``mu_j + L d(s_j, s) <= mu`` for
        some stored ``j`` of action ``a`` or ``mu >= v_max``, the table is left unchanged (the
        point would never be the minimum in Eq. 7). So the point is inserted iff
        ``mu < Q_a(s)``, and afterwards ``Q_a = min(Q_a_old, mu + L d(s, .), v_max)``.

        Args:
            s: State, shape ``(d,)``.
            a: Action index in ``[0, n_actions)``.
            mu: Value at ``s`` (finite; DGPQ passes the GP mean plus ``eps1``).

        Returns:
            ``True`` if the point was inserted, ``False`` if it was dominated.

        Raises:
            ConfigError: If ``s``, ``a`` or ``mu`` is invalid.
        """
        x = self._state(s)
        x_raw = np.array(s, dtype=np.float64)
        return self.update_unchecked(x, x_raw, self._action(a), finite_real(mu, "mu"))

    def update_unchecked(self, x: FloatArray, x_raw: FloatArray, a: int, mu: float) -> bool:
        """:meth:`update` for a validated *scaled* state ``x`` (``x_raw`` unscaled), no checks."""
        if mu >= self._v_max:
            return False
        if self._slots[a] >= self._cap[a]:
            self._make_room(a)
        if self._slots[a] >= 2 * self._sorted[a] + _REORDER_MIN:
            self._compact(a, sort=True)
        elif self._slots[a] - self._tail[a] >= _TAIL_SORT:
            self._sort_tail(a)
        pruned = _k.insert_point(
            self._pts,
            self._raw,
            self._mu,
            self._blo,
            self._bhi,
            self._bmin,
            self._bmax,
            int(self._base[a]),
            int(self._slots[a]),
            x,
            x_raw,
            float(mu),
            self._lipschitz,
            self._metric_code,
            self._scaled,
        )
        if pruned < 0:
            return False
        self._seq[self._base[a] + self._slots[a]] = self._inserted
        self._inserted += 1
        self._slots[a] += 1
        self._counts[a] += 1 - pruned
        return True

    # ------------------------------------------------------------------ introspection

    @property
    def n_actions(self) -> int:
        """Number of actions ``|A|``."""
        return self._n_actions

    @property
    def dim(self) -> int:
        """State dimension ``d``."""
        return self._dim

    @property
    def lipschitz(self) -> float:
        """Lipschitz constant ``L_Q`` of Eq. 7."""
        return self._lipschitz

    @property
    def v_max(self) -> float:
        """Value cap ``V_max`` of Eq. 7 (the value of an empty table)."""
        return self._v_max

    @property
    def metric(self) -> Metric:
        """Distance name: ``"l1"``, ``"l2"`` or ``"linf"``."""
        return self._metric

    @property
    def scale(self) -> FloatArray:
        """Per-dimension distance weights, shape ``(d,)`` (a copy)."""
        return self._scale.copy()

    @property
    def size(self) -> int:
        """Total number of stored points over all actions."""
        return int(self._counts.sum())

    def sizes(self) -> IntArray:
        """Number of stored points per action, shape ``(n_actions,)``."""
        return self._counts.copy()

    def points(self, a: int) -> tuple[FloatArray, FloatArray]:
        """Copies of the points stored for action ``a``.

        Args:
            a: Action index in ``[0, n_actions)``.

        Returns:
            ``(S_a, mu_a)`` with shapes ``(k, d)`` (unscaled states) and ``(k,)``, in storage
            order (insertion order among the surviving points).

        Raises:
            ConfigError: If ``a`` is invalid.
        """
        a = self._action(a)
        cols = self._live_columns(a)
        return self._raw[:, cols].T.copy(), self._mu[cols].copy()

    def _live_columns(self, a: int) -> NDArray[np.intp]:
        """Columns of action ``a``'s live points in insertion order."""
        cols = self._live(a)
        return cols[np.argsort(self._seq[cols], kind="stable")]

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return (
            f"LipschitzQTable(n_actions={self._n_actions}, dim={self._dim}, "
            f"lipschitz={self._lipschitz!r}, v_max={self._v_max!r}, metric={self._metric!r}, "
            f"size={self.size})"
        )

    # ------------------------------------------------------------------ save / load

    def state_dict(self) -> dict[str, StateValue]:
        """Everything needed to rebuild the table bit for bit (numpy arrays and scalars only).

        Returns:
            A dict with keys ``format``, ``version``, ``n_actions``, ``dim``, ``lipschitz``,
            ``v_max``, ``metric``, ``scale`` ``(d,)``, ``points`` ``(size, d)`` (unscaled),
            ``mu`` ``(size,)`` and ``actions`` ``(size,)`` (int64). Arrays are copies.
        """
        actions = np.repeat(np.arange(self._n_actions, dtype=np.int64), self._counts)
        cols = np.concatenate([self._live_columns(a) for a in range(self._n_actions)])
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "n_actions": self._n_actions,
            "dim": self._dim,
            "lipschitz": self._lipschitz,
            "v_max": self._v_max,
            "metric": self._metric,
            "scale": self._scale.copy(),
            "points": self._raw[:, cols].T.copy(),
            "mu": self._mu[cols].copy(),
            "actions": actions,
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, StateValue]) -> LipschitzQTable:
        """Build a table from :meth:`state_dict` output.

        Args:
            state: A dict produced by :meth:`state_dict` (e.g. after ``np.savez`` / ``np.load``,
                where scalars come back as 0-d arrays; both forms are accepted).

        Returns:
            A new table identical to the saved one.

        Raises:
            SaveFileError: If keys are missing or arrays are malformed (a ConfigError).
        """
        table = cls.__new__(cls)
        table._load(state, expect=None)
        return table

    def load_state_dict(self, state: dict[str, StateValue]) -> None:
        """Replace this table's contents (points and hyper-parameters) by a saved state.

        Args:
            state: A dict produced by :meth:`state_dict` of a table with the same
                ``n_actions`` and ``dim``.

        Raises:
            SaveFileError: If keys are missing, arrays are malformed, or ``n_actions`` / ``dim``
                differ from this table's.
        """
        self._load(state, expect=(self._n_actions, self._dim))

    def _load(self, state: dict[str, StateValue], expect: tuple[int, int] | None) -> None:
        """Replace everything by ``state``; its ``(n_actions, dim)`` must be ``expect`` if set."""

        def get(key: str) -> object:
            return state_item(state, key)

        check_format(get)
        fresh = _fresh_table(get, expect)
        points, mu, actions = saved_points(get, fresh.n_actions, fresh.dim)
        order = np.argsort(actions, kind="stable")
        points, mu, actions = points[order], mu[order], actions[order]
        self.__dict__.update(fresh.__dict__)
        self._fill(points, mu, actions)

    def _fill(self, points: FloatArray, mu: FloatArray, actions: NDArray[Any]) -> None:
        """Store validated points sorted by action (fresh storage; insertion numbers kept)."""
        n_act = self._n_actions
        counts = np.bincount(actions, minlength=n_act).astype(np.int64)
        self._reset_storage(max(_INITIAL_CAPACITY, 2 * int(counts.max(initial=0))))
        for b in range(n_act):
            sel = actions == b
            lo, n = int(self._base[b]), int(counts[b])
            self._raw[:, lo : lo + n] = points[sel].T
            if self._scaled:
                self._pts[:, lo : lo + n] = points[sel].T * self._scale[:, np.newaxis]
            self._mu[lo : lo + n] = mu[sel]
            self._seq[lo : lo + n] = np.flatnonzero(sel)
            self._rebuild(b)
        self._counts = counts
        self._slots = counts.copy()
        self._tail = counts // _k.BUCKET * _k.BUCKET
        self._inserted = mu.shape[0]


def _fresh_table(get: Callable[[str], object], expect: tuple[int, int] | None) -> LipschitzQTable:
    """An empty table with the saved hyper-parameters (of shape ``expect`` if that is set)."""
    try:
        fresh = LipschitzQTable(
            n_actions=cast(int, get("n_actions")),
            dim=cast(int, get("dim")),
            lipschitz=cast(float, get("lipschitz")),
            v_max=cast(float, get("v_max")),
            metric=cast(Metric, get("metric")),
            scale=np.asarray(get("scale")),
        )
    except SaveFileError:
        raise
    except ConfigError as exc:
        raise SaveFileError(f"state: {exc}") from None
    if expect is not None and (fresh.n_actions, fresh.dim) != expect:
        raise SaveFileError(
            f"state['n_actions'], state['dim']: saved ({fresh.n_actions}, {fresh.dim}) != "
            f"this table's {expect}; load into a table of the same shape or use "
            "from_state_dict"
        )
    return fresh
