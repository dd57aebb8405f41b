"""Deprecated alias of :mod:`spt_dgpq.pipeline.sweep` (moved in 0.2.0); import from there."""

from spt_dgpq.pipeline.sweep import (
    BACKENDS,
    MAX_RUNS,
    SweepPoint,
    SweepResult,
    SweepSpec,
    aggregate,
    load_spec,
    parse_spec,
    run_sweep,
    start_local_ray,
)

__all__ = [
    "BACKENDS",
    "MAX_RUNS",
    "SweepPoint",
    "SweepResult",
    "SweepSpec",
    "aggregate",
    "load_spec",
    "parse_spec",
    "run_sweep",
    "start_local_ray",
]
