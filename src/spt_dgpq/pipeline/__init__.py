"""The pipeline: run directories, the single run path, pools, sweeps, reproduction, case study.

Modules: :mod:`~spt_dgpq.pipeline.rundir` (the run-directory schema and the evaluation-seed
rule), :mod:`~spt_dgpq.pipeline.config` (:class:`ExperimentConfig`),
:mod:`~spt_dgpq.pipeline.experiment` (:func:`run_experiment`, the one run path every entry
point uses; it trains through :mod:`~spt_dgpq.pipeline.training`),
:mod:`~spt_dgpq.pipeline.lock` (one writer per directory),
:mod:`~spt_dgpq.studies.sweep`,
:mod:`~spt_dgpq.studies.reproduce` and :mod:`~spt_dgpq.studies.casestudy`. The pipeline never
imports the CLI. Parallel runs use the base layer's process pool, :mod:`spt_dgpq._pool`.
"""

from __future__ import annotations

from spt_dgpq.pipeline.config import ExperimentConfig, config_hash, run_name
from spt_dgpq.pipeline.experiment import is_finished, resume_experiment, run_experiment

__all__ = [
    "ExperimentConfig",
    "config_hash",
    "is_finished",
    "resume_experiment",
    "run_experiment",
    "run_name",
]
