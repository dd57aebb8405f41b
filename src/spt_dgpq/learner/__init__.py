"""The learners: SPT-CPACE (the default) and the paper's SPT-DGPQ, with their save formats.

SPT-CPACE, the library's default learner (the optimistic Lipschitz fixed point over all
stored transitions), is :class:`~spt_dgpq.learner.cpace.SPTCPace` with
:class:`~spt_dgpq.learner.cpace_config.CPaceConfig` (modules ``cpace_config``,
``cpace_state``, ``cpace_persist``, ``cpace`` and the compiled ``_cpace_grid`` (hash grid),
``_cpace_values`` (caps, backups, sweeping), ``_cpace_kernels`` (insertion, queries) and
``_cpace_shield``, with ``_cpace_deploy``). The paper's SPT-DGPQ, bottom-up:
:mod:`~spt_dgpq.learner.config` (:class:`DGPQConfig`, per-benchmark defaults),
:mod:`~spt_dgpq.learner.gp` (sparse online GP), :mod:`~spt_dgpq.learner.qtable` (Lipschitz
upper and lower tables, with the compiled inner loops in ``_kernels``),
:mod:`~spt_dgpq.learner.savefile` (the zip container), :mod:`~spt_dgpq.learner.logger`
(training counters and log), :mod:`~spt_dgpq.learner.persist` (save format, checkpoints) and
:mod:`~spt_dgpq.learner.agent` (:class:`SPTDGPQ`). The DQN peer,
:mod:`spt_dgpq.learner.peers`, is not imported here: it needs the optional ``[peers]`` extra
(imported lazily inside it), so import it explicitly.
"""

from __future__ import annotations

from spt_dgpq.learner.agent import (
    CHECKPOINT_FILE,
    SPTDGPQ,
    TrainingStats,
    default_obs_scale,
)
from spt_dgpq.learner.config import BENCHMARK_DEFAULTS, DGPQConfig, benchmark_defaults
from spt_dgpq.learner.cpace import SPTCPace
from spt_dgpq.learner.cpace_config import CPaceConfig
from spt_dgpq.learner.gp import PriorMean, RBFKernel, SparseOnlineGP
from spt_dgpq.learner.qtable import LipschitzLowerTable, LipschitzQTable, Metric

__all__ = [
    "BENCHMARK_DEFAULTS",
    "CHECKPOINT_FILE",
    "SPTDGPQ",
    "CPaceConfig",
    "DGPQConfig",
    "LipschitzLowerTable",
    "LipschitzQTable",
    "Metric",
    "PriorMean",
    "RBFKernel",
    "SPTCPace",
    "SparseOnlineGP",
    "TrainingStats",
    "benchmark_defaults",
    "default_obs_scale",
]
