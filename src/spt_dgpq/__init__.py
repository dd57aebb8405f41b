"""spt-dgpq: safe and PAC time-optimal reach-avoid control with Delayed GP Q-learning.

Learners: :class:`SPTCPace` (SPT-CPACE, the library's default: the optimistic Lipschitz fixed
point over all stored transitions, SPT reward) and :class:`SPTDGPQ` (SPT-DGPQ, the paper's
method; ``deploy="optimistic"`` is the paper's DGPQ output policy). Both have the
Stable-Baselines3-shaped ``learn`` / ``predict`` / ``save`` / ``load`` API (``learn`` also takes
SB3 callbacks, ``set_logger`` an SB3 logger). :func:`load` reads any file the package saves
(a learner's ``model.zip`` or ``checkpoint.zip``, a run directory, a DQN run's ``q_net.npz``).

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

import os
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym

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
from spt_dgpq.learner.registry import learner_spec, load_learner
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
    "load",
    "r_max_lower_bound",
    "r_max_monotonicity_bound",
]

#: What :func:`load` reads (its error messages name them).
_ACCEPTED = "pass a learner's model.zip or checkpoint.zip, a run directory or a DQN run's q_net.npz"


def load(path: str | os.PathLike[str], env: gym.Env[Any, Any] | None = None) -> Any:
    """Load any file (or run directory) that the package saves, whichever learner wrote it.

    * a learner's ``model.zip`` (:class:`SPTCPace`, :class:`SPTDGPQ` of any variant, a
      registered plugin learner): ``Learner.load(path, env)`` of the class that wrote it;
    * a ``checkpoint.zip``: ``Learner.load_checkpoint(path, env)``, ready to continue with
      ``agent.learn(agent.target_timesteps - agent.num_timesteps, reset_num_timesteps=False)``;
    * a run directory (``spt-dgpq train``, ``compare``, ...): its ``model.zip`` on the run's
      env, checked to be that run's model
      (:func:`spt_dgpq.pipeline.evaluate.load_run_model`); a DQN run's ``q_net.npz``;
    * a DQN run's ``q_net.npz``: its greedy policy,
      :class:`~spt_dgpq.learner.dqn.weights.QNetWeights`.

    No pickle is ever loaded (an SB3 ``model.zip`` is refused).

    Args:
        path: The file or run directory.
        env: For a learner's file: the env to attach (``None``: re-made from the saved
            registered id). A run directory uses its own env.

    Returns:
        The learner (a :class:`~spt_dgpq.learner.common.base.BaseLearner`) or the
        :class:`~spt_dgpq.learner.dqn.weights.QNetWeights`.

    Raises:
        ConfigError: Nothing there, or not one of these files (one line naming the path and
            the files accepted); ``env`` with a run directory or a ``q_net.npz``.
        SaveFileError: A corrupt, foreign or newer-format file, another run's model (as the
            learners' ``load`` and ``QNetWeights.load``).
    """
    if not isinstance(path, str | os.PathLike) or str(path) == "":
        raise ConfigError(f"path: must be a file or directory name (got {path!r}); {_ACCEPTED}")
    p = Path(path)
    if p.is_dir():
        _no_env(env, p)
        return _load_run(p)
    if not p.is_file():
        raise ConfigError(f"path: nothing at {p}; {_ACCEPTED}")
    names: set[str] = set()
    try:
        if zipfile.is_zipfile(p):
            with zipfile.ZipFile(p) as zf:
                names = set(zf.namelist())
    except (OSError, zipfile.BadZipFile, ValueError, RuntimeError):
        names = set()
    if {"metadata.json", "arrays.npz"} <= names:
        return load_learner(p, env)
    if "format.npy" in names:
        from spt_dgpq.learner.dqn.weights import QNetWeights  # plain arrays (no SB3, no torch)

        _no_env(env, p)
        return QNetWeights.load(p)
    if {"data", "policy.pth"} <= names:
        raise ConfigError(
            f"path: {p} is a Stable-Baselines3 model (pickled, never loaded); {_ACCEPTED}"
        )
    raise ConfigError(f"path: {p} is not a file spt_dgpq.load reads; {_ACCEPTED}")


def _no_env(env: Any, p: Path) -> None:
    if env is not None:
        raise ConfigError(
            f"env: only for a learner's model.zip or checkpoint.zip ({p} is not one); drop it"
        )


def _load_run(run_dir: Path) -> Any:
    """The model of run directory ``run_dir``, checked to be that run's (see :func:`load`)."""
    from spt_dgpq.pipeline.evaluate import load_run_model  # the pipeline sits above: lazily
    from spt_dgpq.pipeline.experiment import config_from_record
    from spt_dgpq.pipeline.rundir import (
        CHECKPOINT_FILE,
        CONFIG_FILE,
        MODEL_FILE,
        QNET_FILE,
        read_run_config,
    )

    if not (run_dir / CONFIG_FILE).exists():
        raise ConfigError(f"path: {run_dir} is a directory without {CONFIG_FILE}; {_ACCEPTED}")
    stored = read_run_config(run_dir)
    cfg = config_from_record(stored)
    spec = learner_spec(cfg.resolved_algo)
    model = run_dir / (MODEL_FILE if spec.cls is not None else QNET_FILE)
    if model.is_symlink():
        raise ConfigError(f"path: {model} is a symbolic link; links are never followed")
    if not model.is_file():
        ckpt = run_dir / CHECKPOINT_FILE
        hint = f"; continue it with spt-dgpq train --resume {run_dir}" if ckpt.is_file() else ""
        if ckpt.is_file():
            hint += f" or load {ckpt}"
        raise ConfigError(f"path: no {model.name} in {run_dir}; the training did not finish{hint}")
    if spec.cls is None:
        from spt_dgpq.learner.dqn.weights import QNetWeights

        return QNetWeights.load(model)
    env, reference = cfg.build()
    try:
        return load_run_model(model, spec.cls, env, reference, cfg, stored.get("run_id"))
    except BaseException:
        env.close()
        raise
