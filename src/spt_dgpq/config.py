"""Deprecated alias of :mod:`spt_dgpq.learner.config` (moved in 0.2.0); import from there."""

from spt_dgpq.learner.config import (
    BENCHMARK_DEFAULTS,
    DGPQConfig,
    benchmark_defaults,
    default_obs_scale,
)

__all__ = ["BENCHMARK_DEFAULTS", "DGPQConfig", "benchmark_defaults", "default_obs_scale"]
