"""Deprecated alias of :mod:`spt_dgpq.learner.qtable` (moved in 0.2.0); import from there."""

from spt_dgpq.learner.qtable import LipschitzLowerTable, LipschitzQTable, Metric, StateValue

__all__ = ["LipschitzLowerTable", "LipschitzQTable", "Metric", "StateValue"]
