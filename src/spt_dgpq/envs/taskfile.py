"""Task files: a whole reach-avoid problem in one TOML file (format: ``docs/tasks.md``).

A task file names the dynamics (a linear continuous-time ``A``, ``B`` with ``dt``, discretised
by exact zero-order hold; a built-in model by ``type``; or user code ``"file.py:Name"``), the
initial set, target and unsafe set (any registered set type), the horizon, the safety
margin, the discrete action set, the reward, optional state bounds and optional names and
units of the state coordinates (figure axes read ``"position [m]"``)::

    name = "double integrator"
    state_names = ["position", "velocity"]
    state_units = ["m", "m/s"]
    horizon = 60
    actions = [-1.0, 0.0, 1.0]

    [dynamics]
    type = "linear"
    A = [[0.0, 1.0], [0.0, -0.2]]
    B = [0.0, 1.0]
    dt = 0.1

    [initial_set]
    type = "box"
    low = [-2.5, -0.2]
    high = [-2.0, 0.2]
    ...

:func:`load_task` reads and validates a file (one-line :class:`~spt_dgpq.ConfigError` messages
naming the file and the key: ``"car.toml: dynamics.A: must be a square (d, d) matrix (got
shape (2, 3))"``; unknown keys are errors); :class:`TaskSpec` holds the validated task
(``to_dict`` / ``from_dict``, ``to_toml``, ``make_env``); :func:`save_task` writes it back
(``load -> save -> load`` gives an equal :class:`TaskSpec`). :class:`TaskEnv` is the
``spt_dgpq/Task-v0`` environment: ``gymnasium.make("spt_dgpq/Task-v0", task="car.toml")``
(or a task dict, or a :class:`TaskSpec`).

User code follows the rule of :mod:`spt_dgpq.envs._taskcode`: it is imported only from a task
file passed explicitly; a task *dict* with user code builds only when its file (recorded by
content hash in the dict's ``source``) has been passed in this process or its parent.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym

from spt_dgpq._checks import plain_json
from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_text
from spt_dgpq.envs import _taskcode
from spt_dgpq.envs import _taskschema as S
from spt_dgpq.envs._taskschema import BUILTIN_DYNAMICS, MAX_TASK_BYTES, TOP_KEYS
from spt_dgpq.envs._tasktrust import (
    check_source,
    needs_task_file,
    recorded_task,
    refuse_task_path,
    require_task_file,
    resolve_code,
)
from spt_dgpq.envs._toml import dumps
from spt_dgpq.envs.dynamics import Dynamics
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.envs.registration import TASK_ENV_ID
from spt_dgpq.rewards import Reward, make_reward
from spt_dgpq.sets import set_from_dict
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "BUILTIN_DYNAMICS",
    "MAX_TASK_BYTES",
    "TASK_ENV_ID",
    "TOP_KEYS",
    "TaskEnv",
    "TaskSpec",
    "as_task_spec",
    "check_recorded_task",
    "load_task",
    "needs_task_file",
    "recorded_task",
    "refuse_task_path",
    "require_task_file",
    "save_task",
]


class TaskSpec:
    """A validated task file: the problem's data, its dynamics and its reach-avoid task.

    Build one with :func:`load_task`, :meth:`from_dict` or :func:`as_task_spec`; two specs are
    equal when their content (:meth:`to_dict` without ``source``) is.

    Attributes:
        where: The file (or ``"task"``) named in error messages.
        source: For user-code dynamics: ``{"file", "sha256", "code_sha256"}`` of the task
            file it was loaded from (``None`` for built-in dynamics).
    """

    def __init__(
        self,
        data: dict[str, Any],
        where: str,
        base_dir: Path | None,
        source: dict[str, Any] | None,
        factory: Callable[..., Any] | None,
    ) -> None:
        self._data = data
        self.where = where
        self.base_dir = base_dir
        self.source = source
        self._factory = factory
        self._dynamics = self.build_dynamics()
        self._task = self._build_task()

    # -------------------------------------------------------------- construction
    @classmethod
    def _parse(
        cls,
        raw: Mapping[str, Any],
        where: str,
        base_dir: Path | None,
        source: dict[str, Any] | None,
    ) -> TaskSpec:
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{where}: must be a table/dict (got {type(raw).__name__})")
        S.only(raw, TOP_KEYS, where, "")
        for key in S.REQUIRED:
            if key not in raw:
                raise S.err(where, key, f"missing; add {S.HINTS[key]}")
        data = S.scalars(raw, where)
        data["dynamics"] = S.dynamics_dict(raw["dynamics"], where)
        factory = None
        if "code" in data["dynamics"]:
            factory, source = resolve_code(data["dynamics"], where, base_dir, source)
        else:
            source = None  # built-in dynamics: pure data
        data["actions"] = raw["actions"]  # checked once the control dimension is known
        for key in ("initial_set", "target", "unsafe"):
            data[key] = S.set_dict(raw[key], where, key)[1]
        bounds = raw.get("state_bounds")
        data["state_bounds"] = (
            None if bounds is None else S.set_dict(bounds, where, "state_bounds")[1]
        )
        data["reward"] = S.reward_dict(raw.get("reward", {"name": "spt"}), where)
        return cls(data, where, base_dir, source, factory)

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any], where: str = "task") -> TaskSpec:
        """Rebuild from :meth:`to_dict` output (or any mapping in the file's schema).

        A dict whose dynamics is user code needs its ``source`` entry and the task file it
        names by hash to have been passed explicitly (:func:`load_task`) in this process or
        its parent; otherwise this refuses.

        Raises:
            ConfigError: ``<where>: <key>: <what is wrong>``.
        """
        if not isinstance(spec, Mapping):
            raise ConfigError(f"{where}: must be a table/dict (got {type(spec).__name__})")
        raw = dict(spec)
        source = raw.pop("source", None)
        base = None
        if source is not None:
            source = check_source(source, where)
            path = _taskcode.trusted_path(source["sha256"])
            base = None if path is None else Path(path).parent
        return cls._parse(raw, where, base, source)

    # -------------------------------------------------------------- building
    def build_dynamics(self) -> Dynamics:
        """A new dynamics object for this task (one per environment).

        Raises:
            ConfigError: The factory failed or returned something that is not a Dynamics.
        """
        dyn = self._data["dynamics"]
        where = self.where
        if self._factory is not None:
            assert self.source is not None
            kwargs = dict(dyn["kwargs"])
            obj = _taskcode.make_user_object(
                self._factory, kwargs, self.source["sha256"], dyn["code"], f"{where}: dynamics"
            )
            if not isinstance(obj, Dynamics):
                raise S.err(
                    where,
                    "dynamics.code",
                    f"{dyn['code']} made a {type(obj).__name__}, not a Dynamics (it needs "
                    "state_dim, control_dim, dt, step and step_batch)",
                )
            return obj
        kind = dyn["type"]
        kwargs = {k: v for k, v in dyn.items() if k != "type"}
        try:
            return BUILTIN_DYNAMICS[kind](**kwargs)
        except ConfigError as exc:
            raise S.rekey(where, "dynamics", exc) from None

    def _build_task(self) -> ReachAvoidTask:
        d = self._data
        where = self.where
        dim = int(self._dynamics.state_dim)
        sets = {k: set_from_dict(d[k]) for k in ("initial_set", "target", "unsafe")}
        if d["state_bounds"] is not None:
            sets["state_bounds"] = set_from_dict(d["state_bounds"])
        for key, region in sets.items():
            if region.dim != dim:
                raise S.err(
                    where,
                    key,
                    f"dimension {region.dim} differs from the dynamics' state dimension {dim}",
                )
        d["actions"] = S.actions(d["actions"], int(self._dynamics.control_dim), where)
        try:
            task = ReachAvoidTask(
                initial_set=sets["initial_set"],
                target=sets["target"],
                unsafe=sets["unsafe"],
                horizon=d["horizon"],
                safety_margin=d["safety_margin"],
                d_max=d["d_max"],
                state_bounds=sets.get("state_bounds"),
                state_names=d.get("state_names"),
                state_units=d.get("state_units"),
            )
            make_reward(dict(d["reward"])).bind(task)  # r_max (Eq. 8) must be finite
        except ConfigError as exc:
            raise S.rekey(where, "", exc) from None
        S.check_bounds(task, where)
        S.check_time_step(self._dynamics, task, d["actions"], where, self._factory is None)
        return task

    # -------------------------------------------------------------- accessors
    @property
    def name(self) -> str | None:
        """The task's ``name`` (``None`` if the file gives none)."""
        out: str | None = self._data["name"]
        return out

    @property
    def description(self) -> str | None:
        """The task's ``description``."""
        out: str | None = self._data["description"]
        return out

    @property
    def label(self) -> str:
        """A short file-system friendly name: ``name``, else the file's stem, else ``task``."""
        text = self.name or (Path(self.where).stem if self.where.endswith(".toml") else "task")
        safe = "".join(c if c.isalnum() or c in "-_." else "-" for c in text.strip())
        return safe.strip("-.") or "task"

    @property
    def horizon(self) -> int:
        """``T`` (steps)."""
        return int(self._data["horizon"])

    @property
    def task(self) -> ReachAvoidTask:
        """The :class:`~spt_dgpq.tasks.ReachAvoidTask` (sets, horizon, margin)."""
        return self._task

    @property
    def dynamics(self) -> Dynamics:
        """The dynamics object built at validation (:meth:`build_dynamics` makes new ones)."""
        return self._dynamics

    @property
    def actions(self) -> list[Any]:
        """The discrete control values (a list, one entry per action)."""
        return json.loads(json.dumps(self._data["actions"]))  # type: ignore[no-any-return]

    @property
    def reward(self) -> dict[str, Any]:
        """The reward (``name`` plus its arguments)."""
        return dict(self._data["reward"])

    @property
    def terminate_on_target(self) -> bool:
        """End episodes at the first target entry (default ``True``)."""
        return bool(self._data["terminate_on_target"])

    @property
    def uses_code(self) -> bool:
        """Whether the dynamics is user code (then runs need the task file again)."""
        return "code" in self._data["dynamics"]

    # -------------------------------------------------------------- serialisation
    def to_dict(self, include_source: bool = True) -> dict[str, Any]:
        """The canonical content (every key, defaults filled in) as plain JSON.

        Args:
            include_source: Add ``source`` (file, hashes) for user-code dynamics, which
                :meth:`from_dict` needs to find the trusted file again.
        """
        out: dict[str, Any] = json.loads(json.dumps(self._data))
        if include_source and self.source is not None:
            out["source"] = dict(self.source)
        return out

    def content_hash(self) -> str:
        """SHA-256 of the canonical content (without ``source``)."""
        text = json.dumps(self.to_dict(False), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def to_toml(self, code_ref: str | None = None) -> str:
        """The task as task-file text (``load_task`` of it gives an equal spec).

        Args:
            code_ref: Replacement for the ``dynamics.code`` reference (a path relative to
                where the text will be saved); ``None`` keeps it.
        """
        data = self.to_dict(False)
        if code_ref is not None and "code" in data["dynamics"]:
            data["dynamics"]["code"] = code_ref
        ordered = {k: data.get(k) for k in TOP_KEYS}
        if ordered["terminate_on_target"] is True:
            ordered["terminate_on_target"] = None  # the default: not written
        header = ["spt-dgpq task file (format: docs/tasks.md)"]
        return dumps(ordered, header)

    def replace(self, **overrides: Any) -> TaskSpec:
        """A copy with top-level keys replaced (``horizon=50``, ``actions=[...]``, a set dict).

        Raises:
            ConfigError: Unknown keys or invalid values (named).
        """
        bad = sorted(set(overrides) - (set(TOP_KEYS) - {"dynamics"}))
        if bad:
            allowed = ", ".join(k for k in TOP_KEYS if k != "dynamics")
            raise ConfigError(
                f"{self.where}: {bad[0]}: not a task key to override; allowed: {allowed}"
            )
        data = self.to_dict(False)
        data.update(plain_json(overrides))
        spec = TaskSpec._parse(data, self.where, self.base_dir, self.source)
        return spec

    def env_kwargs(self) -> dict[str, Any]:
        """``gymnasium.make`` / ``ExperimentConfig.env_kwargs`` arguments: ``{"task": dict}``."""
        return {"task": self.to_dict()}

    def resolve_reward(
        self, reward: str | Reward | dict[str, Any] | None, reward_kwargs: dict[str, Any] | None
    ) -> str | Reward | dict[str, Any]:
        """The reward to build: the task's, or ``reward``, with ``reward_kwargs`` on top.

        ``None`` or the task's own reward name keep the task's reward arguments
        (``reward_kwargs`` update them); another name starts from that reward's defaults.
        """
        extra = dict(reward_kwargs or {})
        mine = self.reward
        if reward is None or reward == mine["name"]:
            return {**mine, **extra}
        if isinstance(reward, str):
            return {"name": reward, **extra}
        if extra:
            if isinstance(reward, dict):
                return {**reward, **extra}
            raise ConfigError("reward_kwargs: only allowed when the reward is given by name")
        return reward

    def make_env(
        self,
        reward: str | Reward | dict[str, Any] | None = None,
        reward_kwargs: dict[str, Any] | None = None,
        **overrides: Any,
    ) -> gym.Env[Any, Any]:
        """``gymnasium.make("spt_dgpq/Task-v0", task=self, ...)``: the task's environment.

        Args:
            reward: ``None`` (the task's reward), a name, a dict or a Reward.
            reward_kwargs: Reward arguments on top of the task's.
            **overrides: Top-level task keys to replace (``horizon=50``) or ``render_mode``.
        """
        return gym.make(
            TASK_ENV_ID, task=self, reward=reward, reward_kwargs=reward_kwargs, **overrides
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TaskSpec):
            return NotImplemented
        return self.to_dict(False) == other.to_dict(False)

    def __hash__(self) -> int:
        return hash(self.content_hash())

    def __repr__(self) -> str:
        name = self.name or self.where
        dyn = self._data["dynamics"].get("type") or self._data["dynamics"]["code"]
        return f"TaskSpec({name!r}, dynamics={dyn!r}, d={self.task.dim}, T={self.horizon})"

    def __deepcopy__(self, memo: dict[int, Any]) -> TaskSpec:
        return self  # immutable (gymnasium.make deep-copies its kwargs)

    def __reduce__(self) -> tuple[Any, ...]:
        return (TaskSpec.from_dict, (self.to_dict(), self.where))


def load_task(path: str | os.PathLike[str], allow_code: bool = True) -> TaskSpec:
    """Read and validate a task file.

    Loading a file whose dynamics is user code imports that code (the file is passed
    explicitly) and trusts the file for later task dicts that name it by hash.

    Args:
        path: The ``.toml`` file.
        allow_code: ``False`` refuses user code unless the file is already trusted (for
            files named inside other files, such as sweep specs).

    Returns:
        The :class:`TaskSpec`.

    Raises:
        ConfigError: ``"<file>: <key>: <what is wrong>"`` (missing file, a file over
            :data:`MAX_TASK_BYTES` (4 MiB), TOML syntax or nesting too
            deep to read, unknown or missing keys, invalid values, inconsistent sets).
    """
    p = Path(path)
    where = str(path)
    raw, raw_bytes = S.read_file(p, where)
    sha = hashlib.sha256(raw_bytes).hexdigest()
    dyn = raw.get("dynamics")
    source = None
    if isinstance(dyn, Mapping) and "code" in dyn:
        if not allow_code and not _taskcode.is_trusted(sha):
            raise S.err(
                where,
                "dynamics.code",
                f"{dyn['code']!r} is user code, imported only from a task file passed "
                f"explicitly; pass --task {where} as well",
            )
        _taskcode.trust(p, sha)
        source = {"file": str(p.resolve()), "sha256": sha, "code_sha256": None}
    return TaskSpec._parse(raw, where, p.resolve().parent, source)


def save_task(spec: TaskSpec, path: str | os.PathLike[str]) -> Path:
    """Write ``spec`` as a task file (atomically); a ``code`` path is made relative to it.

    Returns:
        The written path.
    """
    p = Path(path)
    ref = None
    code = spec.to_dict(False)["dynamics"].get("code")
    if code is not None and spec.base_dir is not None:
        parsed = _taskcode.parse_code_ref(code, "dynamics.code")
        if parsed.is_file:
            target = (spec.base_dir / parsed.target).resolve()
            rel = os.path.relpath(target, p.resolve().parent)
            ref = f"{Path(rel).as_posix()}:{parsed.attr}"
    return atomic_write_text(p, spec.to_toml(code_ref=ref))


def check_recorded_task(
    recorded: Mapping[str, Any], spec: TaskSpec, field: str = "--task", where: str = "RUN_DIR"
) -> None:
    """Refuse a task file that is not the one a run recorded.

    A user-code task must be the same file content (SHA-256 of the file); a built-in one the
    same task content (a reformatted file is fine).

    Raises:
        ConfigError: The file differs (naming the first differing key, or the hashes).
    """
    source = recorded.get("source")
    if isinstance(source, Mapping) and spec.source is not None:
        there, here = str(source.get("sha256")), str(spec.source["sha256"])
        if there != here:
            raise ConfigError(
                f"{field}: {spec.where} is not the task file of {where} (sha256 {there[:12]} "
                f"recorded, {here[:12]} given); pass the file the run was trained with"
            )
        return
    mine = spec.to_dict(False)
    theirs = {k: v for k, v in recorded.items() if k != "source"}
    if mine != theirs:
        key = next(k for k in sorted(set(mine) | set(theirs)) if mine.get(k) != theirs.get(k))
        raise ConfigError(
            f"{field}: {spec.where} differs from the task of {where} ({key}: "
            f"{json.dumps(theirs.get(key))} recorded, {json.dumps(mine.get(key))} given)"
        )


def as_task_spec(task: Any) -> TaskSpec:
    """A :class:`TaskSpec` from a spec, a task-file path or a task dict.

    Raises:
        ConfigError: Anything else, or an invalid task.
    """
    if isinstance(task, TaskSpec):
        return task
    if isinstance(task, (str, os.PathLike)):
        return load_task(task)
    if isinstance(task, Mapping):
        return TaskSpec.from_dict(task)
    raise ConfigError(
        f"task: pass a task file path, a task dict or a TaskSpec (got {type(task).__name__}); "
        f"e.g. gymnasium.make('{TASK_ENV_ID}', task='examples/tasks/double_integrator.toml')"
    )


class TaskEnv(ReachAvoidEnv):
    """The environment of a task file (``spt_dgpq/Task-v0``).

    Args:
        task: A task-file path, a task dict (:meth:`TaskSpec.to_dict`) or a
            :class:`TaskSpec`.
        reward: ``None`` (the task's reward), ``"spt" | "phi" | "distance"``, a dict or a
            :class:`~spt_dgpq.rewards.Reward`.
        reward_kwargs: Reward arguments on top of the task's (for the same reward name).
        render_mode: Passed to :class:`~spt_dgpq.envs.ReachAvoidEnv`.
        **overrides: Top-level task keys to replace, e.g. ``horizon=50``.

    ``env.spec.kwargs["task"]`` always holds the task *dict* (a path or a spec given to
    ``gymnasium.make`` is replaced by its content), so saved models record the task itself.
    """

    def __init__(
        self,
        task: Any = None,
        reward: str | Reward | dict[str, Any] | None = None,
        reward_kwargs: dict[str, Any] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if task is None:
            raise ConfigError(
                f"task: {TASK_ENV_ID} needs a task, e.g. gymnasium.make('{TASK_ENV_ID}', "
                "task='examples/tasks/double_integrator.toml')"
            )
        base = as_task_spec(task)
        spec = base.replace(**overrides) if overrides else base
        self.base_task_spec = base
        self.task_spec = spec
        if reward_kwargs is not None and not isinstance(reward_kwargs, dict):
            raise ConfigError(f"reward_kwargs: must be a dict (got {type(reward_kwargs).__name__})")
        super().__init__(
            spec.build_dynamics(),
            spec.task,
            spec.actions,
            reward=spec.resolve_reward(reward, reward_kwargs),
            terminate_on_target=spec.terminate_on_target,
            render_mode=render_mode,
        )

    @property
    def spec(self) -> gym.envs.registration.EnvSpec | None:
        """The Gymnasium spec, with ``kwargs["task"]`` as the task dict."""
        return self.__dict__.get("_gym_spec")

    @spec.setter
    def spec(self, value: gym.envs.registration.EnvSpec | None) -> None:
        if value is not None and isinstance(value.kwargs, dict) and "task" in value.kwargs:
            base = self.__dict__.get("base_task_spec")
            if base is not None:
                value = dataclasses.replace(value, kwargs={**value.kwargs, "task": base.to_dict()})
        self.__dict__["_gym_spec"] = value
