"""Training step of :func:`~spt_dgpq.pipeline.experiment.run_experiment`: fresh or resumed.

:func:`train_learner` trains a learner of this package in its run directory, continuing from
``checkpoint.zip`` when that belongs to the same run; :func:`train_peer` trains the DQN peer.
Both save the model and return a :class:`Trained`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._io import atomic_write_json
from spt_dgpq._numba import compile_cpu_seconds, compile_seconds
from spt_dgpq.analysis.evaluation import Policy
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.learner.dqn.peer import train_dqn
from spt_dgpq.learner.dqn.weights import QNetWeights
from spt_dgpq.pipeline.config import ExperimentConfig, config_hash
from spt_dgpq.pipeline.curve import Curve
from spt_dgpq.pipeline.identity import check_run_identity
from spt_dgpq.pipeline.rundir import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    CURVE_FILE,
    MODEL_FILE,
    PROGRESS_FILE,
    QNET_FILE,
    STATS_FILE,
    read_json_object,
    stored_config_hash,
    trim_progress,
    write_run_metadata,
)

__all__ = ["Trained", "train_learner", "train_peer"]


@dataclass
class Trained:
    """What training produced.

    ``wall`` and ``cpu`` are the training seconds without learning-curve evaluations and
    without ``compile_s``, the wall seconds spent compiling kernels or loading them from
    numba's cache meanwhile (:func:`spt_dgpq._numba.compile_seconds`).
    """

    policy: Policy
    model_path: Path
    learner: dict[str, Any]
    train: dict[str, Any]
    wall: float
    cpu: float
    resumed_from: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    compile_s: float = 0.0


def _load_checkpoint(
    cfg: ExperimentConfig, env: Any, agent: BaseLearner, d: Path, field_name: str
) -> BaseLearner | None:
    """The checkpoint of this run in ``d`` (``None``: none, unusable, or past ``cfg.steps``).

    Raises:
        ConfigError: The checkpoint belongs to another run.
    """
    ckpt = d / CHECKPOINT_FILE
    stored = read_json_object(d / CONFIG_FILE)
    if stored is None or stored_config_hash(d) != config_hash(cfg) or not ckpt.is_file():
        return None
    if ckpt.is_symlink():
        raise ConfigError(f"{field_name}: {ckpt} is a symbolic link; links are never followed")
    try:
        loaded = type(agent).load_checkpoint(ckpt, env=env)
    except SaveFileError:
        return None  # unusable checkpoint: redo from the start
    check_run_identity(loaded, agent, stored.get("run_id"), ckpt, field_name)
    return loaded if loaded.num_timesteps <= cfg.steps else None


def _start(
    cfg: ExperimentConfig,
    env: Any,
    agent: BaseLearner,
    d: Path,
    record: dict[str, Any],
    curve: Curve | None,
    field_name: str,
) -> tuple[BaseLearner, int | None]:
    """The learner to train and the checkpoint step it continues from (``None``: fresh).

    A fresh start writes the run's metadata and drops an old checkpoint and curve; a resumed
    one trims ``progress.csv`` and the curve to the checkpoint.
    """
    resumed_from: int | None = None
    agent.experiment = cfg.to_dict()
    loaded = _load_checkpoint(cfg, env, agent, d, field_name)
    if loaded is not None:
        agent = loaded
        agent.experiment = cfg.to_dict()  # the same run, possibly with a new total
        resumed_from = agent.num_timesteps
    if resumed_from is None:
        # the run id is the config hash at the start; a resume with more --steps keeps it
        agent.run_id = record["run_id"] = record["config_hash"]
        write_run_metadata(d, record)
        (d / CHECKPOINT_FILE).unlink(missing_ok=True)
        (d / CURVE_FILE).unlink(missing_ok=True)
    else:
        trim_progress(d / PROGRESS_FILE, resumed_from)
        if curve is not None:
            curve.restore(resumed_from)
    return agent, resumed_from


def train_learner(
    cfg: ExperimentConfig,
    env: Any,
    agent: BaseLearner,
    d: Path,
    record: dict[str, Any],
    curve: Curve | None,
    progress_bar: bool,
    field_name: str,
) -> Trained:
    """Train ``agent`` for ``cfg.steps`` in run directory ``d`` (from its checkpoint if any).

    Raises:
        ConfigError: The checkpoint in ``d`` belongs to another run.
    """
    ckpt = d / CHECKPOINT_FILE
    agent, resumed_from = _start(cfg, env, agent, d, record, curve, field_name)
    every = cfg.curve_every

    def on_step(a: Any) -> None:
        if curve is not None and a.num_timesteps % every == 0:
            curve.add(a.num_timesteps, a)

    if curve is not None and resumed_from is None:
        curve.add(0, agent)
    t0, c0 = time.perf_counter(), time.process_time()
    k0, kc0 = compile_seconds(), compile_cpu_seconds()
    agent.learn(
        cfg.steps - (resumed_from or 0),
        callback=on_step if curve is not None else None,
        progress_bar=progress_bar,
        log_dir=d,
        log_interval=cfg.log_interval,
        reset_num_timesteps=resumed_from is None,
        checkpoint_every=cfg.checkpoint_every,
        checkpoint_path=ckpt if cfg.checkpoint_every is not None else None,
    )
    compiling = compile_seconds() - k0
    # compilation inside a curve evaluation is already in excluded_wall / excluded_cpu
    own = compiling - (curve.excluded_compile if curve else 0.0)
    own_cpu = compile_cpu_seconds() - kc0 - (curve.excluded_compile_cpu if curve else 0.0)
    wall = time.perf_counter() - t0 - (curve.excluded_wall if curve else 0.0) - own
    cpu = time.process_time() - c0 - (curve.excluded_cpu if curve else 0.0) - own_cpu
    model_path = agent.save(d / MODEL_FILE)
    stats = agent.get_stats()
    atomic_write_json(d / STATS_FILE, stats)
    train = asdict(agent.stats)
    train.pop("wall_time", None)
    train.pop("compile_time", None)
    train.pop("recent_reach_times", None)
    learner = {
        "name": type(agent).__name__,
        "config": asdict(agent.config),
        "resolved": agent.resolved_settings(),
    }
    extra = agent.size_counters()
    return Trained(
        agent,
        model_path,
        learner,
        train,
        max(wall, 0.0),
        max(cpu, 0.0),
        resumed_from,
        extra,
        stats,
        compiling,
    )


def train_peer(
    cfg: ExperimentConfig, env: Any, d: Path, record: dict[str, Any], curve: Curve | None
) -> Trained:
    """Train the DQN peer for ``cfg.steps`` in run directory ``d`` (always from the start)."""
    write_run_metadata(d, record)
    (d / CURVE_FILE).unlink(missing_ok=True)
    peer = train_dqn(
        env,
        cfg.steps,
        cfg.seed,
        log_dir=d,
        on_checkpoint=(lambda step, policy: curve.add(step, policy)) if curve else None,
        checkpoint_every=cfg.curve_every,
        hyperparams=dict(cfg.learner) or None,
    )
    model_path = peer.save(d / MODEL_FILE)
    policy = peer.policy
    QNetWeights.from_model(policy.model, policy.obs_scale, policy.obs_offset).save(d / QNET_FILE)
    learner = {
        "name": "stable_baselines3.DQN",
        "hyperparams": peer.hyperparams,
        "reward_scale": peer.reward_scale,
        "obs_scale": peer.policy.obs_scale.tolist(),
        "obs_offset": peer.policy.obs_offset.tolist(),
    }
    return Trained(peer.policy, model_path, learner, {}, peer.train_time_s, peer.train_cpu_s)
