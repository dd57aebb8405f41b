"""Deprecated alias of :mod:`spt_dgpq.learner.agent` (moved in 0.2.0); import from there."""

from spt_dgpq.learner.agent import (
    BENCHMARK_DEFAULTS,
    CHECKPOINT_FILE,
    SPTDGPQ,
    DGPQConfig,
    TrainingStats,
    default_obs_scale,
)

__all__ = [
    "BENCHMARK_DEFAULTS",
    "CHECKPOINT_FILE",
    "SPTDGPQ",
    "DGPQConfig",
    "TrainingStats",
    "default_obs_scale",
]
