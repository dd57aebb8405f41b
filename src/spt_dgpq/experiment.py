"""One experiment = train SPT-DGPQ on one env with one seed, then evaluate: a pure function.

:func:`run_experiment` maps an :class:`ExperimentConfig` to its metrics and writes its own
run directory, every file atomically (:mod:`spt_dgpq._io`):

* ``config.json`` (the fully resolved configuration, its :func:`config_hash`, the seed, the
  resolved learner settings and the env settings) and ``versions.json`` (package, Python and
  dependency versions), see :func:`spt_dgpq.runs.write_run_metadata`;
* ``model.zip`` (:meth:`spt_dgpq.agent.SPTDGPQ.save`), ``progress.csv``, ``train_stats.json``
  and, when ``checkpoint_every`` is set, ``checkpoint.zip``;
* ``episodes.csv`` (one row per evaluation episode) and, written last, ``metrics.json``.

A run directory whose ``metrics.json`` carries the config's hash is *finished*: calling
:func:`run_experiment` on it again returns the stored metrics without redoing anything. An
unfinished one (a crash or a kill) is redone, continuing from ``checkpoint.zip`` when there is
one; the checkpoint contract of :meth:`~spt_dgpq.agent.SPTDGPQ.learn` makes the result
identical to an uninterrupted run. The directory layout is that of ``spt-dgpq train``, so
``spt-dgpq evaluate RUN_DIR`` works on it too.

Everything except ``metrics["run_info"]`` (and the wall-clock fields of ``train_stats.json``
and ``progress.csv``) is a deterministic function of the config: the same config gives
bit-identical model arrays, ``episodes.csv`` and metrics in any process, on any backend.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._version import __version__
from spt_dgpq.runs import CONFIG_FILE, make_run_dir, write_run_metadata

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

#: Written last: its presence (with the right ``config_hash``) marks a finished run.
METRICS_FILE = "metrics.json"
#: Per-episode evaluation records.
EPISODES_FILE = "episodes.csv"
_MODEL_FILE = "model.zip"
_STATS_FILE = "train_stats.json"
_CHECKPOINT_FILE = "checkpoint.zip"
_PROGRESS_FILE = "progress.csv"
_REWARDS = ("spt", "phi", "distance")
_DEFAULT_ENV = "spt_dgpq/DCMotor-v0"
_EVAL_SEED_OFFSET = 1_000_000


def _int(value: Any, name: str, lo: int, optional: bool = False) -> int | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name}: must be an integer (got {value!r})")
    if value < lo:
        raise ConfigError(f"{name}: must be >= {lo} (got {value})")
    return int(value)


def _check_json(value: Any, name: str) -> None:
    """Reject values that are not plain JSON, and NaN/inf floats, naming the path."""
    if value is None or isinstance(value, (bool, str, int)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{name}: must be finite (got {value})")
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_json(v, f"{name}[{i}]")
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ConfigError(f"{name}: keys must be strings (got {k!r})")
            _check_json(v, f"{name}.{k}")
        return
    raise ConfigError(
        f"{name}: must be a number, string, boolean, list or table (got {type(value).__name__})"
    )


def _plain(value: Any) -> Any:
    """Tuples to lists, mappings to dicts (the JSON form used for hashing)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything that determines one experiment (validated at construction).

    Attributes:
        env_id: A registered reach-avoid env id (``spt-dgpq envs`` lists them).
        reward: ``"spt"``, ``"phi"`` or ``"distance"``.
        env_kwargs: Further ``gymnasium.make`` arguments (not ``reward``). With the SPT reward
            and a ``gamma`` learner override, ``reward_kwargs.gamma`` defaults to it (as
            ``spt-dgpq train`` does), so Eq. 8 uses the learner's discount.
        learner: :class:`~spt_dgpq.agent.DGPQConfig` overrides (unset fields take the
            per-benchmark default, then the DGPQConfig default).
        seed: Training seed (learner generator and the env's first reset), ``>= 0``.
        steps: Training steps, ``>= 0``.
        eval_episodes: Evaluation episodes, ``>= 1``.
        eval_seed: Evaluation seed; ``None`` = ``1_000_000 + seed`` (disjoint from training).
        checkpoint_every: Checkpoint interval in steps (``None``: no checkpoints, a killed run
            is redone from the start; with it, from the last checkpoint).
        log_interval: Steps between ``progress.csv`` rows.

    Raises:
        ConfigError: One line naming the field (wrong type, out of range, NaN/inf, unknown
            learner key, ``reward`` in ``env_kwargs``).
    """

    env_id: str = _DEFAULT_ENV
    reward: str = "spt"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    learner: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    steps: int = 2000
    eval_episodes: int = 100
    eval_seed: int | None = None
    checkpoint_every: int | None = None
    log_interval: int = 1000

    def __post_init__(self) -> None:
        from spt_dgpq.agent import DGPQConfig

        if not isinstance(self.env_id, str) or not self.env_id.strip():
            raise ConfigError(f"env_id: must be a registered env id (got {self.env_id!r})")
        if self.reward not in _REWARDS:
            raise ConfigError(f"reward: must be one of {list(_REWARDS)} (got {self.reward!r})")
        for name in ("env_kwargs", "learner"):
            value = getattr(self, name)
            if not isinstance(value, Mapping):
                raise ConfigError(f"{name}: must be a table/dict (got {type(value).__name__})")
            _check_json(value, name)
            object.__setattr__(self, name, _plain(value))
        if "reward" in self.env_kwargs:
            raise ConfigError("env_kwargs: 'reward' is chosen with the reward field")
        allowed = sorted(f.name for f in fields(DGPQConfig))
        unknown = sorted(set(self.learner) - set(allowed))
        if unknown:
            raise ConfigError(f"learner: unknown settings {unknown}; allowed: {', '.join(allowed)}")
        _int(self.seed, "seed", 0)
        _int(self.steps, "steps", 0)
        _int(self.eval_episodes, "eval_episodes", 1)
        _int(self.eval_seed, "eval_seed", 0, optional=True)
        _int(self.checkpoint_every, "checkpoint_every", 1, optional=True)
        _int(self.log_interval, "log_interval", 1)

    # ------------------------------------------------------------------ derived
    @property
    def resolved_eval_seed(self) -> int:
        """``eval_seed``, or ``1_000_000 + seed`` when unset."""
        return self.eval_seed if self.eval_seed is not None else _EVAL_SEED_OFFSET + self.seed

    @property
    def resolved_env_kwargs(self) -> dict[str, Any]:
        """``env_kwargs`` with the SPT reward's ``gamma`` tied to the learner's (if set)."""
        kwargs = json.loads(json.dumps(self.env_kwargs))
        if self.reward == "spt" and "gamma" in self.learner:
            rk = kwargs.get("reward_kwargs")
            if rk is None or isinstance(rk, dict):
                rk = dict(rk or {})
                rk.setdefault("gamma", self.learner["gamma"])
                kwargs["reward_kwargs"] = rk
        out: dict[str, Any] = kwargs
        return out

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-serialisable dict (inverse of :meth:`from_dict`)."""
        return _plain(asdict(self))  # type: ignore[no-any-return]

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> ExperimentConfig:
        """Build from a mapping, rejecting unknown keys.

        Raises:
            ConfigError: Not a mapping, unknown keys, or invalid values (named).
        """
        if not isinstance(spec, Mapping):
            raise ConfigError(f"config: must be a table/dict (got {type(spec).__name__})")
        known = [f.name for f in fields(cls)]
        unknown = sorted(str(k) for k in set(spec) - set(known))
        if unknown:
            raise ConfigError(f"config: unknown keys {unknown}; allowed: {', '.join(known)}")
        return cls(**{str(k): v for k, v in spec.items()})

    def build(self) -> tuple[Any, Any]:
        """Make the env and an untrained agent (full validation of env and learner settings).

        Returns:
            ``(env, agent)``.

        Raises:
            ConfigError: Unknown env, bad env kwargs or learner settings (named).
        """
        from spt_dgpq.agent import SPTDGPQ, DGPQConfig
        from spt_dgpq.cli import make_env

        if "gamma" in self.learner:  # checked first: the SPT reward's gamma is tied to it
            try:
                DGPQConfig(gamma=self.learner["gamma"])
            except ConfigError as exc:
                raise ConfigError(f"learner.{exc}") from None
        env = make_env(self.env_id, self.reward, self.resolved_env_kwargs)
        try:
            agent = SPTDGPQ(env, seed=self.seed, **self.learner)
        except ConfigError as exc:
            env.close()
            raise ConfigError(f"learner.{exc}") from None
        except (TypeError, ValueError) as exc:
            env.close()
            raise ConfigError(f"learner: invalid setting ({exc})") from None
        return env, agent

    def validate(self) -> None:
        """Check that the env can be made and the learner built (then discard both).

        Raises:
            ConfigError: As :meth:`build`.
        """
        env, _ = self.build()
        env.close()


def _as_config(config: ExperimentConfig | Mapping[str, Any]) -> ExperimentConfig:
    if isinstance(config, ExperimentConfig):
        return config
    return ExperimentConfig.from_dict(config)


def config_hash(config: ExperimentConfig | Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the canonical JSON of the config; identifies a run across resumes."""
    cfg = _as_config(config)
    text = json.dumps(cfg.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def run_name(config: ExperimentConfig | Mapping[str, Any]) -> str:
    """A readable, unique directory name: ``<env>__<reward>__seed<k>__<hash[:12]>``."""
    cfg = _as_config(config)
    env = cfg.env_id.split("/")[-1].replace("\\", "_").strip(". ") or "env"
    return f"{env}__{cfg.reward}__seed{cfg.seed}__{config_hash(cfg)[:12]}"


def read_metrics(run_dir: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The ``metrics.json`` of a run directory, or ``None`` if missing or unreadable."""
    path = Path(run_dir) / METRICS_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def is_finished(
    run_dir: str | os.PathLike[str], config: ExperimentConfig | Mapping[str, Any]
) -> bool:
    """Whether ``run_dir`` holds the finished run of ``config`` (metrics with its hash)."""
    d = Path(run_dir)
    metrics = read_metrics(d)
    if metrics is None or metrics.get("config_hash") != config_hash(config):
        return False
    return (d / _MODEL_FILE).is_file() and (d / EPISODES_FILE).is_file()


def _stored_hash(run_dir: Path) -> str | None:
    try:
        data = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    h = data.get("config_hash") if isinstance(data, dict) else None
    return h if isinstance(h, str) else None


def trim_progress(path: str | os.PathLike[str], upto: int) -> None:
    """Keep the ``progress.csv`` rows up to step ``upto`` (the rest is redone on resume).

    Args:
        path: The ``progress.csv`` file (nothing happens if it is missing).
        upto: Last step to keep (the checkpoint's step).
    """
    path = Path(path)
    if not path.is_file():
        return
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error):
        rows = []
    if not rows:
        atomic_write_text(path, "")
        return
    header, body = rows[0], rows[1:]
    try:
        col = header.index("time/timesteps")
    except ValueError:
        atomic_write_text(path, "")
        return
    keep = []
    for row in body:
        try:
            if len(row) == len(header) and int(row[col]) <= upto:
                keep.append(row)
        except ValueError:
            continue
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(header)
    w.writerows(keep)
    atomic_write_text(path, buf.getvalue())


def _resolved_record(cfg: ExperimentConfig, agent: Any, env: Any, h: str) -> dict[str, Any]:
    from spt_dgpq.cli import env_settings

    return {
        "command": "experiment",
        "algo": "spt-dgpq",
        "experiment": cfg.to_dict(),
        "config_hash": h,
        # the keys `spt-dgpq evaluate` / `spt-dgpq train --resume` read
        "env_id": cfg.env_id,
        "reward": cfg.reward,
        "env_kwargs": cfg.resolved_env_kwargs,
        "seed": cfg.seed,
        "steps": cfg.steps,
        "log_interval": cfg.log_interval,
        "checkpoint_every": cfg.checkpoint_every,
        "overrides": cfg.learner,
        "eval_seed_default": cfg.resolved_eval_seed,
        "learner": {
            "config": asdict(agent.config),
            "resolved": agent.resolved_settings(),
        },
        "env": env_settings(env),
        "spt_dgpq_version": __version__,
    }


def run_experiment(
    config: ExperimentConfig | Mapping[str, Any],
    run_dir: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Train, save and evaluate one config, writing its run directory; return the metrics.

    Args:
        config: An :class:`ExperimentConfig` or a mapping for :meth:`ExperimentConfig.from_dict`.
        run_dir: The run directory; ``None`` names one under ``runs/`` automatically. A
            finished run there (same config hash) is returned as is; an unfinished one of the
            same config is continued from its checkpoint (or redone).

    Returns:
        The contents of ``metrics.json``: ``config_hash``, ``config``, ``eval`` (the
        :meth:`~spt_dgpq.evaluation.EvaluationResult.summary`), ``outcomes`` (episode count
        per outcome), ``train`` (the training counters, including ``non_finite`` and
        ``out_of_bounds``, without wall time), ``table_size``, ``gp_basis_total``,
        ``versions`` and ``run_info`` (timings, worker pid and ``resumed_from``, the
        checkpoint step continued from or ``None``: the only non-deterministic part).

    Raises:
        ConfigError: Invalid config (named field), or ``run_dir`` holds a different
            experiment.
    """
    from spt_dgpq.agent import SPTDGPQ
    from spt_dgpq.cli import make_env
    from spt_dgpq.evaluation import evaluate
    from spt_dgpq.runs import package_versions

    cfg = _as_config(config)
    h = config_hash(cfg)
    t0 = time.perf_counter()
    if run_dir is None:
        d = make_run_dir(None, cfg.env_id, "spt-dgpq", cfg.reward, cfg.seed)
    else:
        d = make_run_dir(run_dir, cfg.env_id)
    if is_finished(d, cfg):
        stored = read_metrics(d)
        assert stored is not None
        return stored
    stored_hash = _stored_hash(d)
    if stored_hash is not None and stored_hash != h:
        raise ConfigError(
            f"run_dir: {d} holds a different experiment (config hash {stored_hash[:12]} != "
            f"{h[:12]}); use another directory"
        )
    env, agent = cfg.build()
    resumed_from: int | None = None
    ckpt = d / _CHECKPOINT_FILE
    try:
        if stored_hash == h and ckpt.is_file():
            try:
                loaded = SPTDGPQ.load_checkpoint(ckpt, env=env)
            except SaveFileError:
                loaded = None  # unusable checkpoint: redo from the start
            if loaded is not None and loaded.num_timesteps <= cfg.steps:
                agent = loaded
                resumed_from = agent.num_timesteps
        if resumed_from is None:
            write_run_metadata(d, _resolved_record(cfg, agent, env, h))
            if ckpt.exists():
                ckpt.unlink()
        else:
            trim_progress(d / _PROGRESS_FILE, resumed_from)
        t_train = time.perf_counter()
        agent.learn(
            cfg.steps - (resumed_from or 0),
            log_dir=d,
            log_interval=cfg.log_interval,
            reset_num_timesteps=resumed_from is None,
            checkpoint_every=cfg.checkpoint_every,
            checkpoint_path=ckpt if cfg.checkpoint_every is not None else None,
        )
        train_s = time.perf_counter() - t_train
        model_path = agent.save(d / _MODEL_FILE)
        atomic_write_json(d / _STATS_FILE, agent.get_stats())
    finally:
        env.close()
    t_eval = time.perf_counter()
    eval_env = make_env(cfg.env_id, cfg.reward, cfg.resolved_env_kwargs)
    try:
        policy = SPTDGPQ.load(model_path, env=eval_env)
        res = evaluate(policy, eval_env, n_episodes=cfg.eval_episodes, seed=cfg.resolved_eval_seed)
    finally:
        eval_env.close()
    res.save_records(d / EPISODES_FILE)
    eval_s = time.perf_counter() - t_eval
    train = asdict(agent.stats)
    train.pop("wall_time", None)
    train.pop("recent_reach_times", None)
    metrics: dict[str, Any] = {
        "config_hash": h,
        "config": cfg.to_dict(),
        "eval_seed": cfg.resolved_eval_seed,
        "eval": res.summary(),
        "outcomes": dict(sorted(Counter(r.outcome for r in res.records).items())),
        "train": train,
        "table_size": int(agent.table.size),
        "gp_basis_total": int(sum(g.n_basis for g in agent.gps)),
        "versions": package_versions(),
        "run_info": {
            "train_s": round(train_s, 4),
            "eval_s": round(eval_s, 4),
            "total_s": round(time.perf_counter() - t0, 4),
            "pid": os.getpid(),
            "resumed_from": resumed_from,
        },
    }
    atomic_write_json(d / METRICS_FILE, metrics)
    return metrics
