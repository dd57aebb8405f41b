"""spt-dgpq: safe and PAC time-optimal reach-avoid control with Delayed GP Q-learning.

Importing the package registers the benchmark environments with Gymnasium
(``spt_dgpq/DCMotor-v0``, ``spt_dgpq/AircraftPitch-v0``, ``spt_dgpq/InvertedPendulum-v0``).
"""

from __future__ import annotations

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._version import __version__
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
from spt_dgpq.evaluation import EvaluationResult, evaluate
from spt_dgpq.learner import (
    SPTDGPQ,
    DGPQConfig,
    LipschitzLowerTable,
    LipschitzQTable,
    RBFKernel,
    SparseOnlineGP,
)
from spt_dgpq.rewards import DistanceReward, PhiReward, Reward, SPTReward
from spt_dgpq.sets import Ball, Box, StateSet, Union
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "BENCHMARK_IDS",
    "SPTDGPQ",
    "AircraftPitchEnv",
    "Ball",
    "Box",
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
    "SPTReward",
    "SaveFileError",
    "SparseOnlineGP",
    "StateSet",
    "Union",
    "__version__",
    "eps_rec",
    "evaluate",
    "r_max_lower_bound",
    "r_max_monotonicity_bound",
]
