"""The learners: SPT-CPACE (the default) and the paper's SPT-DGPQ, their base class and registry.

One folder per learner, Stable-Baselines3's layout: :mod:`spt_dgpq.learner.cpace` (SPT-CPACE,
:class:`SPTCPace`, the library's default: the optimistic Lipschitz fixed point over all stored
transitions), :mod:`spt_dgpq.learner.dgpq` (SPT-DGPQ, :class:`SPTDGPQ`, the paper's method)
and :mod:`spt_dgpq.learner.dqn` (the Stable-Baselines3 DQN peer; not imported here: it needs
the optional ``[peers]`` extra). :mod:`spt_dgpq.learner.common` holds what they share (the
base class :class:`BaseLearner`, the save-file container, identity and resumption records,
training counters and log) and imports none of them. :mod:`spt_dgpq.learner.registry` names
every learner once (:func:`register_learner`): the pipeline, the studies and the CLI read it,
so adding a learner is its folder and one registry entry; :func:`load_learner` loads a model or
checkpoint file of any registered learner. A learner's default ``agent.logger`` is a
:class:`RecordLogger` (Stable-Baselines3's ``record`` / ``dump`` API).
"""

from __future__ import annotations

from spt_dgpq.learner.common.base import BaseLearner, TrainLoop
from spt_dgpq.learner.common.envinfo import default_obs_scale
from spt_dgpq.learner.common.limits import CostWarning
from spt_dgpq.learner.common.logger import RecordLogger
from spt_dgpq.learner.common.persist import CHECKPOINT_FILE
from spt_dgpq.learner.common.stats import LearnerStats
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.config import CPaceConfig
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.learner.dgpq.config import BENCHMARK_DEFAULTS, DGPQConfig, benchmark_defaults
from spt_dgpq.learner.dgpq.gp import PriorMean, RBFKernel, SparseOnlineGP
from spt_dgpq.learner.dgpq.lower import LipschitzLowerTable
from spt_dgpq.learner.dgpq.qtable import LipschitzQTable, Metric
from spt_dgpq.learner.dgpq.stats import TrainingStats
from spt_dgpq.learner.registry import (
    LearnerSpec,
    Variant,
    ensure_registered,
    learner_names,
    learner_spec,
    learners,
    load_learner,
    plugin_learners,
    register_learner,
    saved_learner,
    unregister_learner,
)

__all__ = [
    "BENCHMARK_DEFAULTS",
    "CHECKPOINT_FILE",
    "SPTDGPQ",
    "BaseLearner",
    "CPaceConfig",
    "CostWarning",
    "DGPQConfig",
    "LearnerSpec",
    "LearnerStats",
    "LipschitzLowerTable",
    "LipschitzQTable",
    "Metric",
    "PriorMean",
    "RBFKernel",
    "RecordLogger",
    "SPTCPace",
    "SparseOnlineGP",
    "TrainLoop",
    "TrainingStats",
    "Variant",
    "benchmark_defaults",
    "default_obs_scale",
    "ensure_registered",
    "learner_names",
    "learner_spec",
    "learners",
    "load_learner",
    "plugin_learners",
    "register_learner",
    "saved_learner",
    "unregister_learner",
]
