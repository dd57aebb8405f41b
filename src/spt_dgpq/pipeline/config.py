"""What one run depends on: :class:`ExperimentConfig`, its hash and its directory name.

Config is data: a frozen dataclass validated at construction (one-line
:class:`~spt_dgpq.ConfigError` messages naming the field), serialised as plain JSON.
:func:`config_hash` identifies a run across resumes and processes; fields added after 0.1.0
(``algo``, ``curve_every``, ``curve_episodes``, ``curve_seed``, ``trajectories``,
``stability``) enter the
hash only when they differ from their defaults, so the hashes (and the run names) of 0.1.0
configs are unchanged.

The default learner is SPT-CPACE (:class:`~spt_dgpq.learner.cpace.agent.SPTCPace`) with the SPT
reward and SPT-DGPQ with the phi / distance rewards (:func:`default_algo`). A *stored*
experiment without an ``algo`` key (a run directory, a checkpoint or a sweep written before
SPT-CPACE became the default) was an SPT-DGPQ run: :meth:`ExperimentConfig.from_record` reads
it so, and its hash (which leaves out ``algo="spt-dgpq"``) is unchanged.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from spt_dgpq._checks import check_json, integer, optional_integer, plain_json
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.factory import DEFAULT_ENV, REWARDS, make_env
from spt_dgpq.envs.registration import TASK_ENV_ID
from spt_dgpq.envs.taskfile import load_task, refuse_task_path
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.learner.registry import LearnerSpec, learner_spec, learners
from spt_dgpq.pipeline.rundir import curve_seed, eval_seed

__all__ = [
    "DEFAULT_ALGO",
    "STORED_DEFAULT_ALGO",
    "ExperimentConfig",
    "as_config",
    "config_hash",
    "default_algo",
    "hash_fields",
    "run_name",
]

# The learners a run can train are those of the registry (spt_dgpq.learner.registry):
# SPT-DGPQ (the paper's), the SB3 DQN peer (the [peers] extra) and SPT-CPACE (the default).
#: The library's default learner (with the SPT reward; :func:`default_algo`).
DEFAULT_ALGO = "spt-cpace"
#: What a stored experiment without an ``algo`` key ran: the default when it was written.
STORED_DEFAULT_ALGO = "spt-dgpq"


def default_algo(reward: str) -> str:
    """The learner trained when none is chosen: SPT-CPACE with the SPT reward, else SPT-DGPQ.

    SPT-CPACE learns on the SPT reward only; the phi / distance rewards (the paper's
    baselines) train SPT-DGPQ.
    """
    return DEFAULT_ALGO if reward == "spt" else STORED_DEFAULT_ALGO


# fields added after 0.1.0 and their defaults (left out of the hash while at the default)
_LATER_FIELDS: dict[str, Any] = {
    "algo": STORED_DEFAULT_ALGO,
    "curve_every": 0,
    "curve_episodes": 20,
    "curve_seed": None,
    "trajectories": 0,
    "stability": None,
}


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything that determines one experiment (validated at construction).

    Attributes:
        env_id: A registered reach-avoid env id (``spt-dgpq envs`` lists them).
        reward: ``"spt"``, ``"phi"`` or ``"distance"``.
        env_kwargs: Further ``gymnasium.make`` arguments (not ``reward``). With the SPT reward
            and a ``gamma`` learner override, ``reward_kwargs.gamma`` defaults to it (as
            ``spt-dgpq train`` does), so Eq. 8 uses the learner's discount.
        learner: Learner settings of the chosen (or default) ``algo``:
            :class:`~spt_dgpq.learner.cpace.config.CPaceConfig` fields for
            ``algo="spt-cpace"``, :class:`~spt_dgpq.learner.dgpq.config.DGPQConfig` overrides for
            ``algo="spt-dgpq"`` (unset fields take the per-benchmark default, then the
            DGPQConfig default), DQN hyperparameter overrides for ``algo="dqn"`` (the keys
            of the two learners of this package are validated here).
        seed: Training seed (learner generator and the env's first reset), ``>= 0``.
        steps: Training steps, ``>= 0``.
        eval_episodes: Held-out evaluation episodes, ``>= 1``.
        eval_seed: Evaluation seed; ``None`` = ``1_000_000 + seed`` (disjoint from training).
        checkpoint_every: Checkpoint interval in steps (``None``: no checkpoints, a killed run
            is redone from the start; with it, from the last checkpoint). SPT-DGPQ and
            SPT-CPACE only.
        log_interval: Steps between ``progress.csv`` rows.
        algo: A registered learner (:func:`~spt_dgpq.learner.registry.learner_names`:
            ``"spt-dgpq"``, ``"dqn"``, ``"spt-cpace"`` and any registered since); ``None`` (the
            default) resolves at construction to the library's default learner
            (:func:`default_algo`): ``"spt-cpace"`` with ``reward="spt"``, ``"spt-dgpq"``
            with ``"phi"`` or ``"distance"`` (SPT-CPACE learns on the SPT reward only). The
            resolved value is what :meth:`to_dict` writes and the hash sees (``"spt-dgpq"``
            is left out of the hash, so configs of earlier versions keep theirs). A stored
            experiment without ``algo`` is read with :meth:`from_record` (SPT-DGPQ).
        curve_every: Steps between learning-curve checkpoints (the greedy policy is evaluated
            on ``curve_episodes`` fixed starts at step 0, every ``curve_every`` steps and at
            the end); 0: no curve.
        curve_episodes: Starts per learning-curve checkpoint, ``>= 1``.
        curve_seed: Seed of the learning-curve starts; ``None`` = ``2_000_000 + seed``.
        trajectories: Full-horizon trajectories to record from the first held-out starts.
        stability: Also measure the stable rate; ``None``: only for the inverted pendulum.

    Raises:
        ConfigError: One line naming the field (wrong type, out of range, NaN/inf, unknown
            learner key, ``reward`` in ``env_kwargs``).
    """

    env_id: str = DEFAULT_ENV
    reward: str = "spt"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    learner: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    steps: int = 2000
    eval_episodes: int = 100
    eval_seed: int | None = None
    checkpoint_every: int | None = None
    log_interval: int = 1000
    algo: str | None = None
    curve_every: int = 0
    curve_episodes: int = 20
    curve_seed: int | None = None
    trajectories: int = 0
    stability: bool | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.env_id, str) or not self.env_id.strip():
            raise ConfigError(f"env_id: must be a registered env id (got {self.env_id!r})")
        if self.reward not in REWARDS:
            raise ConfigError(f"reward: must be one of {list(REWARDS)} (got {self.reward!r})")
        if self.algo is None:
            object.__setattr__(self, "algo", default_algo(self.reward))
        spec = learner_spec(self.resolved_algo)
        for name in ("env_kwargs", "learner"):
            value = getattr(self, name)
            if not isinstance(value, Mapping):
                raise ConfigError(f"{name}: must be a table/dict (got {type(value).__name__})")
            check_json(value, name)
            object.__setattr__(self, name, plain_json(value))
        if "reward" in self.env_kwargs:
            raise ConfigError("env_kwargs: 'reward' is chosen with the reward field")
        self._task_content()
        if not spec.learns(self.reward):
            names = " or ".join(r.upper() for r in spec.rewards or ())
            raise ConfigError(
                f"reward: algo '{spec.algo}' needs the {names} reward (got {self.reward!r}); "
                f"pass reward='{(spec.rewards or ('spt',))[0]}'"
            )
        if spec.config_class is not None:
            check_learner_keys(spec, self.learner)
            from_dict = getattr(spec.config_class, "from_dict", None)
            if callable(from_dict) and spec.check_settings:
                try:
                    from_dict(dict(self.learner))
                except ConfigError as exc:
                    raise ConfigError(f"learner.{exc}") from None
        if not spec.resumable and self.checkpoint_every is not None:
            resumable = [s.algo for s in learners() if s.resumable]
            raise ConfigError(
                f"checkpoint_every: only supported for algo {' or '.join(map(repr, resumable))}"
            )
        self._check_numbers()

    def _task_content(self) -> None:
        """A task file given by path (the user's own call) is recorded as its content.

        ``env_kwargs={"task": "my_task.toml"}`` loads the file now (:func:`load_task`: the
        user passes it, so its user code is trusted in this process) and keeps the task table
        with its file's hashes, so the run's record never holds a path.
        """
        task = self.env_kwargs.get("task") if self.env_id == TASK_ENV_ID else None
        if isinstance(task, str):
            content = load_task(task).env_kwargs()["task"]
            object.__setattr__(self, "env_kwargs", {**self.env_kwargs, "task": content})

    def _check_numbers(self) -> None:
        integer(self.seed, "seed", 0)
        integer(self.steps, "steps", 0)
        integer(self.eval_episodes, "eval_episodes", 1)
        optional_integer(self.eval_seed, "eval_seed", 0)
        optional_integer(self.checkpoint_every, "checkpoint_every", 1)
        integer(self.log_interval, "log_interval", 1)
        integer(self.curve_every, "curve_every", 0)
        integer(self.curve_episodes, "curve_episodes", 1)
        optional_integer(self.curve_seed, "curve_seed", 0)
        integer(self.trajectories, "trajectories", 0)
        if self.stability is not None and not isinstance(self.stability, bool):
            raise ConfigError(f"stability: must be true, false or null (got {self.stability!r})")

    # ------------------------------------------------------------------ derived
    @property
    def resolved_algo(self) -> str:
        """``algo`` as resolved at construction (:func:`default_algo` when given as ``None``)."""
        assert self.algo is not None  # resolved in __post_init__
        return self.algo

    @property
    def resolved_eval_seed(self) -> int:
        """``eval_seed``, or ``1_000_000 + seed`` when unset (:func:`~.rundir.eval_seed`)."""
        return self.eval_seed if self.eval_seed is not None else eval_seed(self.seed)

    @property
    def resolved_curve_seed(self) -> int:
        """``curve_seed``, or ``2_000_000 + seed`` when unset (:func:`~.rundir.curve_seed`)."""
        return self.curve_seed if self.curve_seed is not None else curve_seed(self.seed)

    @property
    def resolved_env_kwargs(self) -> dict[str, Any]:
        """``env_kwargs`` with the SPT reward's ``gamma`` tied to the learner's (if set)."""
        kwargs: dict[str, Any] = json.loads(json.dumps(self.env_kwargs))
        tied = learner_spec(self.resolved_algo).tie_gamma
        if self.reward == "spt" and tied and "gamma" in self.learner:
            rk = kwargs.get("reward_kwargs")
            if rk is None or isinstance(rk, dict):
                rk = dict(rk or {})
                rk.setdefault("gamma", self.learner["gamma"])
                kwargs["reward_kwargs"] = rk
        return kwargs

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-serialisable dict (inverse of :meth:`from_dict`)."""
        out: dict[str, Any] = plain_json(asdict(self))
        return out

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

    @classmethod
    def from_record(cls, spec: Mapping[str, Any]) -> ExperimentConfig:
        """Build from a *stored* experiment (a ``config.json``, a checkpoint, a sweep record).

        As :meth:`from_dict`, except that a missing ``algo`` means ``"spt-dgpq"``
        (:data:`STORED_DEFAULT_ALGO`): what a record without it ran when it was written, before
        SPT-CPACE became the default; and a task given by path is refused (a record carries
        the task's content: :func:`~spt_dgpq.envs.taskfile.refuse_task_path`).

        Raises:
            ConfigError: As :meth:`from_dict`, or a task path in the record.
        """
        if isinstance(spec, Mapping):
            refuse_task_path(spec.get("env_id"), spec.get("env_kwargs"), "experiment")
        if isinstance(spec, Mapping) and spec.get("algo") is None:
            spec = {**spec, "algo": STORED_DEFAULT_ALGO}
        return cls.from_dict(spec)

    def build(self) -> tuple[Any, BaseLearner | None]:
        """Make the env and an untrained agent (full validation of both settings).

        Returns:
            ``(env, agent)``: an instance of the registered learner's class; ``agent`` is
            ``None`` for a peer (``algo="dqn"``, whose hyperparameters are checked by
            :func:`~spt_dgpq.learner.dqn.peer.resolve_dqn_hyperparams`).

        Raises:
            ConfigError: Unknown env, bad env kwargs or learner settings (named).
        """
        spec = learner_spec(self.resolved_algo)
        if spec.tie_gamma and spec.config_class is not None and "gamma" in self.learner:
            try:  # checked first: the SPT reward's gamma is tied to it
                spec.config_class(gamma=self.learner["gamma"])
            except ConfigError as exc:
                raise ConfigError(f"learner.{exc}") from None
        env = make_env(self.env_id, self.reward, self.resolved_env_kwargs)
        if spec.cls is None:
            return env, None
        try:
            agent = spec.cls(env, seed=self.seed, **self.learner)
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


def check_learner_keys(spec: LearnerSpec, learner: Mapping[str, Any]) -> None:
    """Every learner key is a setting of the chosen learner.

    Raises:
        ConfigError: One line naming the unknown keys, the learner and the fix (a key of
            another learner names the ``algo`` that takes it).
    """
    allowed = sorted(spec.settings_keys)
    unknown = sorted(set(learner) - set(allowed))
    if not unknown:
        return
    hint = ""
    for other in learners():
        theirs = sorted(set(unknown) & other.settings_keys)
        if other.algo == spec.algo or not theirs or other.config_class is None:
            continue
        one = len(theirs) == 1
        hint = (
            f"; {theirs} {'is a' if one else 'are'} {other.config_class.__name__} "
            f"setting{'' if one else 's'} of {other.label}: pass "
            f"algo='{other.algo}' (--algo {other.algo})"
        )
        break
    raise ConfigError(
        f"learner: unknown {spec.label} (algo '{spec.algo}') settings "
        f"{unknown}{hint}; allowed: {', '.join(allowed)}"
    )


def as_config(config: ExperimentConfig | Mapping[str, Any]) -> ExperimentConfig:
    """``config`` itself, or :meth:`ExperimentConfig.from_dict` of a mapping."""
    if isinstance(config, ExperimentConfig):
        return config
    return ExperimentConfig.from_dict(config)


def hash_fields(config: ExperimentConfig | Mapping[str, Any]) -> dict[str, Any]:
    """The fields that identify a run (later fields only when not at their defaults)."""
    d = as_config(config).to_dict()
    for key, default in _LATER_FIELDS.items():
        if d.get(key) == default:
            d.pop(key, None)
    return d


def config_hash(config: ExperimentConfig | Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the canonical JSON of the config; identifies a run across resumes."""
    text = json.dumps(hash_fields(config), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def run_name(config: ExperimentConfig | Mapping[str, Any]) -> str:
    """A readable, unique directory name: ``<env>__<reward>__seed<k>__<hash[:12]>``."""
    cfg = as_config(config)
    env = cfg.env_id.split("/")[-1].replace("\\", "_").strip(". ") or "env"
    return f"{env}__{cfg.reward}__seed{cfg.seed}__{config_hash(cfg)[:12]}"
