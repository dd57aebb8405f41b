"""One experiment = train one learner on one env with one seed, then evaluate: a pure function.

:func:`run_experiment` is the single run path of the project: ``spt-dgpq train`` (and
``--resume``), ``sweep``, ``reproduce`` and ``case-study`` all call it. It maps an
:class:`~spt_dgpq.pipeline.config.ExperimentConfig` to its metrics and writes its own run
directory (the schema of :mod:`spt_dgpq.pipeline.rundir`), every file atomically.

A run directory whose ``metrics.json`` carries the config's hash is *finished*: calling
:func:`run_experiment` on it again returns the stored metrics without redoing anything. An
unfinished one (a crash or a kill) is redone, continuing from ``checkpoint.zip`` when there is
one; the checkpoint contract of :meth:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ.learn` makes the result
identical to an uninterrupted run.

Everything except ``metrics["run_info"]`` and the wall-clock fields of ``train_stats.json``
and ``progress.csv`` is a deterministic function of the config: the same config gives
bit-identical model arrays, ``episodes.csv`` and metrics in any process, on any backend.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._io import atomic_write_json
from spt_dgpq._numba import compile_seconds
from spt_dgpq._version import __version__
from spt_dgpq.analysis.evaluation import (
    EvaluationResult,
    check_episode_memory,
    evaluate,
    valid_summary,
)
from spt_dgpq.analysis.rollouts import rollout_trajectories
from spt_dgpq.envs.factory import env_settings, make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.learner.dqn.peer import resolve_dqn_hyperparams
from spt_dgpq.learner.registry import learner_spec, learners
from spt_dgpq.pipeline.config import (
    ExperimentConfig,
    as_config,
    config_hash,
    hash_fields,
)
from spt_dgpq.pipeline.curve import Curve
from spt_dgpq.pipeline.identity import check_run_identity, checkpoint_env_error, difference
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    CURVE_FILE,
    EPISODES_FILE,
    METRICS_FILE,
    MODEL_FILE,
    TRAJECTORIES_FILE,
    claim_dir,
    clean_stale_tmp,
    held_out_starts,
    make_run_dir,
    package_versions,
    read_json_object,
    read_metrics,
    read_run_config,
    stored_config_hash,
    trim_progress,
    valid_counters,
    write_run_metadata,
)
from spt_dgpq.pipeline.training import Trained, train_learner, train_peer

__all__ = [
    "EPISODES_FILE",
    "METRICS_FILE",
    "ExperimentConfig",
    "check_run_identity",
    "check_same_experiment",
    "config_from_record",
    "config_hash",
    "is_finished",
    "read_metrics",
    "resume_experiment",
    "run_experiment",
    "trim_progress",
]


def is_finished(
    run_dir: str | os.PathLike[str],
    config: ExperimentConfig | Mapping[str, Any],
    evaluated: bool = True,
) -> bool:
    """Whether ``run_dir`` holds the finished run of ``config`` (metrics with its hash).

    Metrics whose evaluation summary or training counters are not ones a run writes
    (:func:`~spt_dgpq.analysis.evaluation.valid_summary`,
    :func:`~spt_dgpq.pipeline.rundir.valid_counters`) are corrupt: the run is unfinished.

    Args:
        run_dir: The run directory.
        config: The experiment.
        evaluated: Also require the held-out evaluation (``episodes.csv``).
    """
    d = Path(run_dir)
    h = config_hash(config)
    metrics = read_metrics(d)
    if metrics is None or metrics.get("config_hash") != h:
        return False
    if stored_config_hash(d) not in (None, h):  # config.json was replaced since (another run)
        return False
    if not valid_counters(metrics):  # training counters no run writes: corrupt, redone
        return False
    if evaluated and not (valid_summary(metrics.get("eval")) and (d / EPISODES_FILE).is_file()):
        return False  # a summary that is not one a run writes is corrupt: the run is redone
    return (d / MODEL_FILE).is_file()


def config_from_record(record: Mapping[str, Any], where: str = "RUN_DIR") -> ExperimentConfig:
    """The :class:`ExperimentConfig` stored in a run directory's ``config.json``.

    Reads the ``experiment`` entry, or for run directories of 0.1.0's ``spt-dgpq train`` the
    top-level ``env_id``, ``reward``, ``env_kwargs``, ``seed``, ``steps``, ``overrides``,
    ``log_interval`` and ``checkpoint_every`` keys. A record without ``algo`` is an SPT-DGPQ
    run (:meth:`ExperimentConfig.from_record`: the default when it was written), whatever the
    library's default is now.

    Raises:
        ConfigError: The record holds no valid experiment (naming ``where``).
    """
    hint = "it was not written by `spt-dgpq train`"
    exp = record.get("experiment")
    if isinstance(exp, Mapping):
        try:
            return ExperimentConfig.from_record(exp)
        except ConfigError as exc:
            raise ConfigError(f"{where}: config.json holds an invalid experiment ({exc})") from None
    legacy = {
        "env_id": record.get("env_id"),
        "reward": record.get("reward", "spt"),
        "env_kwargs": record.get("env_kwargs") or {},
        "learner": record.get("overrides") or {},
        "seed": record.get("seed", 0),
        "steps": record.get("steps"),
        "log_interval": record.get("log_interval", 1000),
        "checkpoint_every": record.get("checkpoint_every"),
    }
    try:
        return ExperimentConfig.from_record(legacy)
    except ConfigError as exc:  # e.g. seed "abc" or NaN: an error, never a silent default
        raise ConfigError(
            f"{where}: config.json lacks valid env_id, reward, env_kwargs, seed, steps or "
            f"overrides ({exc}); {hint}"
        ) from None


#: A learner of this package (trained, checkpointed and resumed by :func:`run_experiment`).
Learner = BaseLearner


def _run_record(
    cfg: ExperimentConfig, env: Any, agent: Learner | None, h: str, command: str
) -> dict[str, Any]:
    learner: dict[str, Any]
    if agent is not None:
        learner = {
            "name": type(agent).__name__,
            "config": asdict(agent.config),
            "resolved": agent.resolved_settings(),
        }
    else:
        hp = resolve_dqn_hyperparams(cfg.steps, dict(cfg.learner) or None)
        learner = {"name": "stable_baselines3.DQN", "hyperparams": hp}
    return {
        "command": command,
        "algo": cfg.algo,
        "experiment": cfg.to_dict(),
        "config_hash": h,
        # the keys `spt-dgpq evaluate` / `spt-dgpq train --resume` of 0.1.0 read
        "env_id": cfg.env_id,
        "reward": cfg.reward,
        "env_kwargs": cfg.resolved_env_kwargs,
        "seed": cfg.seed,
        "steps": cfg.steps,
        "log_interval": cfg.log_interval,
        "checkpoint_every": cfg.checkpoint_every,
        "overrides": cfg.learner,
        "eval_seed_default": cfg.resolved_eval_seed,
        "learner": learner,
        "env": env_settings(env),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "spt_dgpq_version": __version__,
    }


def _evaluate_run(
    cfg: ExperimentConfig, trained: Trained, d: Path
) -> tuple[EvaluationResult, float, float]:
    """Evaluate the saved policy on the held-out starts; write episodes and trajectories.

    Returns:
        The result, the evaluation's wall seconds without compilation, and the seconds it
        spent compiling kernels or loading them from numba's cache.
    """
    t0, k0 = time.perf_counter(), compile_seconds()
    eval_env = make_env(cfg.env_id, cfg.reward, cfg.resolved_env_kwargs)
    try:
        inner = eval_env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        seed = cfg.resolved_eval_seed
        starts = held_out_starts(inner.task, seed, cfg.eval_episodes, "eval_episodes")
        policy = trained.policy
        cls = learner_spec(cfg.resolved_algo).cls
        if cls is not None:  # evaluate what was saved: the file is the product
            policy = cls.load(trained.model_path, env=eval_env)
        res = evaluate(
            policy, eval_env, seed=cfg.resolved_eval_seed, stability=cfg.stability, starts=starts
        )
        res.save_records(d / EPISODES_FILE)
        if cfg.trajectories > 0:
            settings = env_settings(eval_env)
            atomic_write_json(
                d / TRAJECTORIES_FILE,
                {
                    "benchmark": cfg.env_id,
                    "algo": cfg.algo,
                    "reward": cfg.reward,
                    "env_class": settings["class"],
                    "horizon": settings["horizon"],
                    "trajectories": rollout_trajectories(
                        policy, eval_env, starts[: cfg.trajectories]
                    ),
                },
            )
    finally:
        eval_env.close()
    compiling = compile_seconds() - k0
    return res, max(time.perf_counter() - t0 - compiling, 0.0), compiling


def _make_curve(cfg: ExperimentConfig, d: Path) -> Curve | None:
    if cfg.curve_every == 0:
        return None
    env = make_env(cfg.env_id, cfg.reward, cfg.resolved_env_kwargs)
    inner = env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    seed = cfg.resolved_curve_seed
    try:
        starts = held_out_starts(inner.task, seed, cfg.curve_episodes, "curve_episodes")
    except ConfigError:
        env.close()
        raise
    return Curve(env, starts, seed, d / CURVE_FILE)


def check_same_experiment(
    run_dir: str | os.PathLike[str],
    config: ExperimentConfig | Mapping[str, Any],
    field_name: str = "run_dir",
    hint: str = "use another directory",
) -> None:
    """Refuse a run directory that holds a different experiment.

    Raises:
        ConfigError: ``run_dir/config.json`` carries another config hash (the message names
            the first differing setting).
    """
    d = Path(run_dir)
    cfg = as_config(config)
    h = config_hash(cfg)
    record = read_json_object(d / CONFIG_FILE)  # read once: another writer may be writing it
    if record is None and (d / CONFIG_FILE).exists():
        record = read_json_object(d / CONFIG_FILE)  # written between the read and the check
    stored_hash = record.get("config_hash") if record is not None else None
    stored_hash = stored_hash if isinstance(stored_hash, str) else None
    if stored_hash == h:
        return
    if stored_hash is None and record is None and not (d / CONFIG_FILE).exists():
        return  # no run here yet
    legacy = record is not None and ("experiment" in record or "overrides" in record)
    try:  # a run without a hash (0.1.0) is the same run only if its experiment is
        if stored_hash is None and not legacy:
            raise ConfigError("not a run record")
        other = config_from_record(record or {})
    except ConfigError:
        raise ConfigError(
            f"{field_name}: {d} holds {CONFIG_FILE} of something other than a run (a compare, "
            f"sweep or reproduce output?); {hint}"
        ) from None
    if stored_hash is None and config_hash(other) == h:
        return
    why = difference(hash_fields(other), hash_fields(cfg)) or (
        f"config hash {(stored_hash or config_hash(other))[:12]} != {h[:12]}"
    )
    raise ConfigError(f"{field_name}: {d} holds a different experiment ({why}); {hint}")


def _prepare_dir(
    cfg: ExperimentConfig, run_dir: str | os.PathLike[str] | None, field_name: str
) -> Path:
    if run_dir is None:
        d = make_run_dir(
            None, cfg.env_id, cfg.resolved_algo, cfg.reward, cfg.seed, field=field_name
        )
    else:
        d = make_run_dir(run_dir, cfg.env_id, field=field_name)
    check_same_experiment(d, cfg, field_name)
    return d


def run_experiment(
    config: ExperimentConfig | Mapping[str, Any],
    run_dir: str | os.PathLike[str] | None = None,
    *,
    evaluate_policy: bool = True,
    command: str = "experiment",
    progress_bar: bool = False,
    dir_field: str = "run_dir",
) -> dict[str, Any]:
    """Train, save and evaluate one config, writing its run directory; return the metrics.

    Args:
        config: An :class:`ExperimentConfig` or a mapping for :meth:`ExperimentConfig.from_dict`.
        run_dir: The run directory; ``None`` names one under ``runs/`` automatically. A
            finished run there (same config hash) is returned as is; an unfinished one of the
            same config is continued from its checkpoint (or redone).
        evaluate_policy: Evaluate on the held-out starts (``spt-dgpq train`` only trains).
        command: The entry point, recorded in ``config.json``.
        progress_bar: Show a tqdm bar while training (SPT-DGPQ).
        dir_field: Name of the directory argument in error messages (``--out`` for the CLI).

    Returns:
        The contents of ``metrics.json``: ``config_hash``, ``config``, ``command``,
        ``eval_seed``, ``eval`` (the :meth:`~spt_dgpq.analysis.evaluation.EvaluationResult.
        summary`, ``None`` without evaluation), ``outcomes`` (episode count per outcome),
        ``train`` (the training counters, without wall time; empty for DQN), ``table_size``
        and ``gp_basis_total`` (SPT-DGPQ), ``learner`` (name and resolved settings),
        ``curve`` (learning-curve points), ``versions`` and ``run_info`` (timings, worker pid,
        ``resumed_from``, the checkpoint step continued from or ``None``, and
        ``learner_stats``, the ``progress.csv`` counters with wall times: the only
        non-deterministic part).

    Raises:
        ConfigError: Invalid config (named field), or ``run_dir`` holds a different
            experiment.
    """
    cfg = as_config(config)
    h = config_hash(cfg)
    t0 = time.perf_counter()
    d = _prepare_dir(cfg, run_dir, dir_field)
    with writer_lock(d, f"spt-dgpq {command}", dir_field):
        return _run_locked(cfg, d, h, t0, evaluate_policy, command, progress_bar, dir_field)


def _run_locked(
    cfg: ExperimentConfig,
    d: Path,
    h: str,
    t0: float,
    evaluate_policy: bool,
    command: str,
    progress_bar: bool,
    dir_field: str,
    redo: bool = False,
) -> dict[str, Any]:
    """:func:`run_experiment` under the lock (``redo``: even if ``metrics.json`` says done)."""
    if not redo and is_finished(d, cfg, evaluated=evaluate_policy):
        stored = read_metrics(d)
        assert stored is not None
        return stored
    check_same_experiment(d, cfg)  # re-checked under the lock
    clean_stale_tmp(d)  # what a killed writer left (we hold the lock: nobody else writes)
    env, agent = cfg.build()
    try:  # the held-out evaluation must fit in memory: known before anything is trained
        check_episode_memory(cfg.eval_episodes, env.unwrapped.task.dim, "eval_episodes")
        curve = _make_curve(cfg, d)
    except ConfigError:
        env.close()
        raise
    try:
        record = _run_record(cfg, env, agent, h, command)
        if agent is None:  # the peer (DQN)
            trained = train_peer(cfg, env, d, record, curve)
        else:
            trained = train_learner(cfg, env, agent, d, record, curve, progress_bar, dir_field)
        if curve is not None and (not curve.points or curve.points[-1]["step"] != cfg.steps):
            curve.add(cfg.steps, trained.policy)
    finally:
        env.close()
        if curve is not None:
            curve.env.close()
    res, eval_s, eval_compile = (None, 0.0, 0.0)
    if evaluate_policy:
        res, eval_s, eval_compile = _evaluate_run(cfg, trained, d)
    metrics = _metrics(cfg, h, command, res, trained, curve, eval_s, eval_compile, t0)
    written: dict[str, Any] = json.loads(json.dumps(metrics))  # as the file holds it (lists)
    atomic_write_json(d / METRICS_FILE, written)
    return written


def _metrics(
    cfg: ExperimentConfig,
    h: str,
    command: str,
    res: EvaluationResult | None,
    trained: Trained,
    curve: Curve | None,
    eval_s: float,
    eval_compile: float,
    t0: float,
) -> dict[str, Any]:
    """The ``metrics.json`` record of a run (``t0``: when it started, for ``total_s``)."""
    return {
        "config_hash": h,
        "config": cfg.to_dict(),
        "command": command,
        "eval_seed": cfg.resolved_eval_seed,
        "eval": None if res is None else res.summary(),
        "outcomes": {}
        if res is None
        else dict(sorted(Counter(r.outcome for r in res.records).items())),
        "train": trained.train,
        **trained.extra,
        "learner": trained.learner,
        "curve": [] if curve is None else curve.points,
        "versions": package_versions(),
        "run_info": {
            "train_s": round(trained.wall, 4),
            "train_cpu_s": round(trained.cpu, 4),
            "eval_s": round(eval_s, 4),
            "compile_s": round(trained.compile_s + eval_compile, 4),
            "total_s": round(time.perf_counter() - t0, 4),
            "pid": os.getpid(),
            "resumed_from": trained.resumed_from,
            "learner_stats": trained.stats,
        },
    }


def resume_experiment(
    run_dir: str | os.PathLike[str],
    steps: int | None = None,
    checkpoint_every: int | None = None,
    progress_bar: bool = False,
) -> tuple[dict[str, Any] | None, str]:
    """Continue an interrupted ``spt-dgpq train`` run to its (possibly raised) total.

    Args:
        run_dir: A run directory written by ``spt-dgpq train``.
        steps: New total of training steps (``None``: the stored one).
        checkpoint_every: New checkpoint interval (``None``: the stored one).
        progress_bar: Show a tqdm bar while training.

    Returns:
        ``(metrics, message)``: the metrics of the finished run (``None`` if it was already
        complete) and a one-line description of what was done.

    Raises:
        ConfigError: The directory holds no valid run, or its checkpoint is past ``steps``.
    """
    d = Path(run_dir)
    cfg = config_from_record(read_run_config(d))
    if not learner_spec(cfg.resolved_algo).resumable:
        names = " and ".join(s.label for s in learners() if s.resumable)
        raise ConfigError(f"RUN_DIR: {d} is a {cfg.algo} run; --resume continues {names} runs")
    claim_dir(d, "RUN_DIR")
    with writer_lock(d, "spt-dgpq train", "RUN_DIR"):
        stored = read_run_config(d)  # re-read under the lock
        cfg = config_from_record(stored)
        changes: dict[str, Any] = {}
        if steps is not None:
            changes["steps"] = steps
        if checkpoint_every is not None:
            changes["checkpoint_every"] = checkpoint_every
        new = replace(cfg, **changes)
        return _resume_locked(d, stored, cfg, new, progress_bar)


def _unreadable(d: Path, model_error: SaveFileError | None, exc: SaveFileError) -> SaveFileError:
    """The one-line error of a resume whose checkpoint (and maybe model) cannot be read."""

    def why(err: SaveFileError, path: Path) -> str:
        text = str(err).removeprefix(f"{path}: ").removesuffix("; re-save the agent")
        return text.removesuffix(" re-save the agent")

    ckpt, model = d / CHECKPOINT_FILE, d / MODEL_FILE
    what = f"{ckpt} is unreadable ({why(exc, ckpt)})"
    if model_error is not None:
        what = (
            f"both {model} and {CHECKPOINT_FILE} are unreadable (model: "
            f"{why(model_error, model)}; checkpoint: {why(exc, ckpt)})"
        )
    return SaveFileError(
        f"RUN_DIR: {what}; nothing was changed. To start the run over, train it again with "
        f"--out {d} --overwrite"
    )


def _resume_start(
    d: Path, stored: dict[str, Any], new: ExperimentConfig
) -> tuple[int | None, int, bool]:
    """``(steps of a complete model or None, checkpoint step or 0, model unreadable)``.

    A corrupt ``model.zip`` is ignored when the checkpoint is good (the checkpoint decides,
    and the run is redone from it although ``metrics.json`` may say it is finished); nothing
    is deleted here. A model or checkpoint of another run is refused.

    Raises:
        ConfigError: Another run's model or checkpoint, a linked checkpoint, or a checkpoint
            past ``new.steps``.
        SaveFileError: The checkpoint is unreadable (naming the model too when it is).
    """
    env, reference = new.build()
    assert reference is not None  # resume_experiment refuses peers' runs
    model_error: SaveFileError | None = None
    try:
        reference.experiment = new.to_dict()
        run_id = stored.get("run_id")
        model_path = d / MODEL_FILE
        if model_path.is_file() and not model_path.is_symlink():
            try:
                done = type(reference).load(model_path, env=env)
            except SaveFileError as exc:
                done, model_error = None, exc  # the checkpoint (if good) resumes the run
            if done is not None:
                check_run_identity(done, reference, run_id, model_path)
                if done.num_timesteps >= new.steps:
                    return done.num_timesteps, 0, False
        ckpt = d / CHECKPOINT_FILE
        start = 0
        if ckpt.is_symlink():
            raise ConfigError(f"RUN_DIR: {ckpt} is a symbolic link; links are never followed")
        if ckpt.is_file():
            try:
                loaded = type(reference).load_checkpoint(ckpt, env=env)
            except SaveFileError as exc:
                if str(exc).startswith("env:"):  # readable, but not on config.json's env
                    raise checkpoint_env_error(ckpt, reference, exc) from None
                raise _unreadable(d, model_error, exc) from None
            check_run_identity(loaded, reference, run_id, ckpt)
            start = loaded.num_timesteps
    finally:
        env.close()
    if start > new.steps:
        raise ConfigError(
            f"--steps: the checkpoint is at step {start}, beyond the requested total "
            f"{new.steps}; pass a larger --steps"
        )
    return None, start, model_error is not None


def _resume_locked(
    d: Path,
    stored: dict[str, Any],
    cfg: ExperimentConfig,
    new: ExperimentConfig,
    progress_bar: bool,
) -> tuple[dict[str, Any] | None, str]:
    complete, start, redo = _resume_start(d, stored, new)
    if complete is not None and complete > new.steps:
        return None, (
            f"{d} is already trained for {complete} steps, more than --steps {new.steps}; "
            "nothing to do"
        )
    if complete is not None:
        return None, f"{d} is complete ({complete} of {new.steps} steps); nothing to do"
    if new != cfg:
        # the run's identity moves to the new total: re-key config.json, keep the checkpoint
        record = dict(stored)
        record.update(
            {
                "experiment": new.to_dict(),
                "config_hash": config_hash(new),
                "steps": new.steps,
                "checkpoint_every": new.checkpoint_every,
            }
        )
        write_run_metadata(d, record)
    elif stored_config_hash(d) is None:  # a 0.1.0 train directory: adopt it
        write_run_metadata(
            d, {**stored, "experiment": new.to_dict(), "config_hash": config_hash(new)}
        )
    message = (
        f"resuming {d} from the checkpoint at step {start} of {new.steps}"
        if start
        else f"no checkpoint in {d}; training from the start ({new.steps} steps)"
    )
    check_same_experiment(d, new, "RUN_DIR")
    t0 = time.perf_counter()  # (we hold the lock: run_experiment's path, with `redo`)
    h = config_hash(new)
    metrics = _run_locked(new, d, h, t0, False, "train", progress_bar, "RUN_DIR", redo)
    return metrics, message
