"""Deprecated alias of :mod:`spt_dgpq.learner._kernels` (moved in 0.2.0); import from there."""

from spt_dgpq.learner._kernels import (
    BUCKET,
    NUMBA_ENABLED,
    dist_columns,
    insert_point,
    kd_order,
    rebuild_buckets,
    values_many,
    values_one,
)

__all__ = [
    "BUCKET",
    "NUMBA_ENABLED",
    "dist_columns",
    "insert_point",
    "kd_order",
    "rebuild_buckets",
    "values_many",
    "values_one",
]
