"""spt-dgpq: safe and PAC time-optimal reach-avoid control with Delayed GP Q-learning.

Learners: :class:`SPTCPace` (SPT-CPACE, the library's default: the optimistic Lipschitz fixed
point over all stored transitions, SPT reward) and :class:`SPTDGPQ` (SPT-DGPQ, the paper's
method; ``deploy="optimistic"`` is the paper's DGPQ output policy). Both have the
Stable-Baselines3-shaped ``learn`` / ``predict`` / ``save`` / ``load`` API.

Importing the package registers the benchmark environments with Gymnasium
(``spt_dgpq/DCMotor-v0``, ``spt_dgpq/AircraftPitch-v0``, ``spt_dgpq/InvertedPendulum-v0``).

Layers, bottom-up (``docs/architecture.md``): base (``_errors``, ``_io``, ``_checks``,
``_pool``), the problem (:mod:`~spt_dgpq.sets`, :mod:`~spt_dgpq.tasks`, :mod:`~spt_dgpq.stl`,
:mod:`~spt_dgpq.bounds`, :mod:`~spt_dgpq.rewards`), :mod:`spt_dgpq.envs`,
:mod:`spt_dgpq.learner`, :mod:`spt_dgpq.analysis`, :mod:`spt_dgpq.pipeline` and the CLI
(:mod:`spt_dgpq.cli`). ``Union`` (the set union) is importable by name but left out of
``__all__`` so that ``from spt_dgpq import *`` does not shadow :data:`typing.Union`; it is also
exported as ``SetUnion``.
"""

from __future__ import annotations

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._version import __version__
from spt_dgpq.analysis.evaluation import EvaluationResult, evaluate
from spt_dgpq.bounds import eps_rec, r_max_lower_bound, r_max_monotonicity_bound
from spt_dgpq.envs import (
    BENCHMARK_IDS,
    AircraftPitchEnv,
    DCMotorEnv,
    Dynamics,
    InvertedPendulumEnv,
    LinearSystem,
    PendulumDynamics,
    ReachAvoidEnv,
)
from spt_dgpq.learner import (
    SPTDGPQ,
    CPaceConfig,
    DGPQConfig,
    LipschitzLowerTable,
    LipschitzQTable,
    RBFKernel,
    SparseOnlineGP,
    SPTCPace,
)
from spt_dgpq.rewards import DistanceReward, PhiReward, Reward, SPTReward
from spt_dgpq.sets import Ball, Box, StateSet
from spt_dgpq.sets import Union as SetUnion
from spt_dgpq.sets import Union as Union  # importable, not in __all__ (typing.Union)
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "BENCHMARK_IDS",
    "SPTDGPQ",
    "AircraftPitchEnv",
    "Ball",
    "Box",
    "CPaceConfig",
    "ConfigError",
    "DCMotorEnv",
    "DGPQConfig",
    "DistanceReward",
    "Dynamics",
    "EvaluationResult",
    "InvertedPendulumEnv",
    "LinearSystem",
    "LipschitzLowerTable",
    "LipschitzQTable",
    "PendulumDynamics",
    "PhiReward",
    "RBFKernel",
    "ReachAvoidEnv",
    "ReachAvoidTask",
    "Reward",
    "SPTCPace",
    "SPTReward",
    "SaveFileError",
    "SetUnion",
    "SparseOnlineGP",
    "StateSet",
    "__version__",
    "eps_rec",
    "evaluate",
    "r_max_lower_bound",
    "r_max_monotonicity_bound",
]
