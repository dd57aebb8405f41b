r"""A pessimistic Lipschitz *lower* table, the counterpart of DGPQ's Eq. 7.

:class:`LipschitzLowerTable` keeps, per action, a Lipschitz lower envelope of observed
returns; it is a :class:`~spt_dgpq.learner.dgpq.qtable.LipschitzQTable` of the negated
returns (the same kernels, pruning and bucket index).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, IntArray, finite_real
from spt_dgpq.learner.dgpq.qtable import LipschitzQTable, Metric, StateValue

__all__ = ["LipschitzLowerTable"]

_EMPTY = 1e300  # stand-in for +inf inside the wrapped table (its cap must be finite)


class LipschitzLowerTable:
    r"""Pessimistic counterpart of Eq. 7: a Lipschitz *lower* envelope of observed returns.

    For every action ``a`` it stores points ``(s_i, G_i)`` and represents

    .. math::

        \check Q_a(s) = \max_{(s_i, G_i) \in D_a} G_i - L \, d(s, s_i)

    (``-inf`` where ``D_a`` is empty). With deterministic dynamics the discounted return
    ``G_i`` realised after taking ``a`` in ``s_i`` is the value of an action sequence that
    exists, so ``G_i <= Q*(s_i, a)`` at the data points; ``L`` spreads it to neighbouring states
    (a lower bound there only if ``L`` bounds how fast ``Q*`` can fall). It is stored as a
    :class:`LipschitzQTable` of ``-G`` (the same kernels, pruning and bucket index): inserting
    ``(s, G)`` drops every point whose cone is below the new one, and a point below the current
    envelope is not stored.

    Args:
        n_actions: Number of actions ``|A| >= 1``.
        dim: State dimension ``d >= 1``.
        lipschitz: ``L > 0`` (value units per unit of distance).
        metric: ``"l1"``, ``"l2"`` or ``"linf"``.

    Raises:
        ConfigError: If an argument is invalid.
    """

    def __init__(self, n_actions: int, dim: int, lipschitz: float, metric: Metric = "l1") -> None:
        self._t = LipschitzQTable(n_actions, dim, lipschitz, _EMPTY, metric=metric)

    @staticmethod
    def _flip(u: FloatArray) -> FloatArray:
        out: FloatArray = np.where(u >= _EMPTY, -np.inf, -u)
        return out

    def values(self, s: ArrayLike) -> FloatArray:
        """``check Q_a(s)`` for every action, shape ``(n_actions,)`` (``-inf``: no data)."""
        return self._flip(self._t.values(s))

    def values_unchecked(self, x: FloatArray) -> FloatArray:
        """:meth:`values` for a validated float64 state ``(d,)`` (no checks)."""
        return self._flip(self._t.values_unchecked(x))

    def values_batch(self, states: ArrayLike) -> FloatArray:
        """``check Q_a(s_k)``, shape ``(n, n_actions)``."""
        return self._flip(self._t.values_batch(states))

    def update(self, s: ArrayLike, a: int, value: float) -> bool:
        """Add the observed return ``value`` of action ``a`` at ``s``; ``True`` if stored."""
        return self._t.update(s, a, -finite_real(value, "value"))

    def update_unchecked(self, x: FloatArray, a: int, value: float) -> bool:
        """:meth:`update` for a validated float64 state ``x`` ``(d,)`` and finite value."""
        return self._t.update_unchecked(x, x, a, -value)

    @property
    def lipschitz(self) -> float:
        """``L``."""
        return self._t.lipschitz

    @property
    def size(self) -> int:
        """Total number of stored points."""
        return self._t.size

    def sizes(self) -> IntArray:
        """Stored points per action, shape ``(n_actions,)``."""
        return self._t.sizes()

    def points(self, a: int) -> tuple[FloatArray, FloatArray]:
        """``(S_a, G_a)`` with shapes ``(k, d)`` and ``(k,)``, in insertion order."""
        pts, mu = self._t.points(a)
        return pts, -mu

    def state_dict(self) -> dict[str, StateValue]:
        """Everything needed to rebuild the table (``mu`` holds ``-G``).

        See :meth:`LipschitzQTable.state_dict`.
        """
        return self._t.state_dict()

    def load_state_dict(self, state: dict[str, StateValue]) -> None:
        """Replace the contents by a :meth:`state_dict` of a table of the same shape."""
        self._t.load_state_dict(state)

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return (
            f"LipschitzLowerTable(n_actions={self._t.n_actions}, dim={self._t.dim}, "
            f"lipschitz={self._t.lipschitz!r}, size={self.size})"
        )
