"""Deprecated alias of :mod:`spt_dgpq.pipeline.experiment` (moved in 0.2.0); import from there."""

from spt_dgpq.pipeline.config import ExperimentConfig, config_hash, run_name
from spt_dgpq.pipeline.experiment import is_finished, run_experiment
from spt_dgpq.pipeline.rundir import EPISODES_FILE, METRICS_FILE, read_metrics, trim_progress

__all__ = [
    "EPISODES_FILE",
    "METRICS_FILE",
    "ExperimentConfig",
    "config_hash",
    "is_finished",
    "read_metrics",
    "run_experiment",
    "run_name",
    "trim_progress",
]
