"""Deprecated alias of :mod:`spt_dgpq.analysis.oracle` (moved in 0.2.0); import from there."""

from spt_dgpq.analysis.oracle import (
    OracleResult,
    brute_force_min_reach_time,
    min_reach_time,
    min_reach_times,
)

__all__ = [
    "OracleResult",
    "brute_force_min_reach_time",
    "min_reach_time",
    "min_reach_times",
]
