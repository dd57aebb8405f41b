"""The user-code rule of task files, applied: a trusted task's code and recorded tasks.

:func:`resolve_code` imports the dynamics factory of a task whose file was passed explicitly
(the rule of :mod:`spt_dgpq.envs._taskcode`); :func:`recorded_task`, :func:`needs_task_file`
and :func:`require_task_file` read the task dict a run recorded and refuse to rebuild one with
user code whose file was not passed. Used by (and re-exported from)
:mod:`spt_dgpq.envs.taskfile`.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import _taskcode
from spt_dgpq.envs import _taskschema as S
from spt_dgpq.envs.registration import TASK_ENV_ID

__all__ = [
    "check_source",
    "needs_task_file",
    "recorded_task",
    "refuse_task_path",
    "require_task_file",
    "resolve_code",
]

_SOURCE_KEYS = ("file", "sha256", "code_sha256")


def check_source(value: Any, where: str) -> dict[str, Any]:
    """The ``source`` entry of a task dict: ``file``, ``sha256`` and ``code_sha256``."""
    table = S.as_table(value, where, "source")
    S.only(table, _SOURCE_KEYS, where, "source")
    sha = table.get("sha256")
    if not isinstance(sha, str) or len(sha) != 64:
        raise S.err(where, "source.sha256", f"must be a SHA-256 hex digest (got {sha!r})")
    return {k: table.get(k) for k in _SOURCE_KEYS}


def resolve_code(
    dyn: dict[str, Any], where: str, base_dir: Path | None, source: dict[str, Any] | None
) -> tuple[Callable[..., Any], dict[str, Any]]:
    """Import the user factory of a trusted task (see the module docstring)."""
    ref = _taskcode.parse_code_ref(dyn["code"], f"{where}: dynamics.code")
    if source is None or base_dir is None or not _taskcode.is_trusted(source["sha256"]):
        shown = source.get("file") if source else None
        hint = f"pass the task file {shown} again" if shown else "pass the task file"
        raise S.err(
            where,
            "dynamics.code",
            f"{dyn['code']!r} is user code; it is imported only from a task file passed "
            f"explicitly (--task FILE, load_task(path), gymnasium.make('{TASK_ENV_ID}', "
            f"task=path)); {hint}",
        )
    _same_as_trusted(dyn, where, source["sha256"])
    factory, code_sha = _taskcode.load_factory(ref, base_dir, f"{where}: dynamics.code")
    recorded = source.get("code_sha256")
    if recorded is not None and code_sha is not None and recorded != code_sha:
        raise S.err(
            where,
            "dynamics.code",
            f"{ref.target} changed since this task was recorded (sha256 {recorded[:12]} there, "
            f"{code_sha[:12]} here)",
        )
    S.check_kwargs(factory, dyn["kwargs"], where, "dynamics.kwargs", dyn["code"])
    return factory, {**source, "code_sha256": code_sha}


def _same_as_trusted(dyn: Mapping[str, Any], where: str, sha256: str) -> None:
    """The dynamics to import must be the trusted file's own (a record is only compared).

    A task dict names its file by content hash; the code reference and its arguments are
    taken from that file, so a record that kept the hash but changed ``code`` or ``kwargs``
    is refused before anything is imported.

    Raises:
        ConfigError: The trusted file is unreadable or changed, or its dynamics differ.
    """
    path = _taskcode.trusted_path(sha256)
    try:
        raw_bytes = Path(str(path)).read_bytes()
        raw = tomllib.loads(raw_bytes.decode("utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        raise S.err(where, "dynamics.code", f"cannot read its trusted task file {path}") from None
    if hashlib.sha256(raw_bytes).hexdigest() != sha256:
        raise S.err(where, "dynamics.code", f"{path} changed since it was passed; pass it again")
    theirs = raw.get("dynamics")
    theirs = theirs if isinstance(theirs, Mapping) else {}
    same_code = theirs.get("code") == dyn.get("code")
    canon = [
        json.dumps(k, sort_keys=True, default=str)
        for k in (theirs.get("kwargs", {}), dyn.get("kwargs", {}))
    ]
    if not same_code or canon[0] != canon[1]:
        raise S.err(
            where,
            "dynamics",
            f"the recorded code {dyn.get('code')!r} and its kwargs are not those of the task "
            f"file {path} it names by hash; a record is only compared with the file, never "
            "imported on its own",
        )


def refuse_task_path(env_id: Any, env_kwargs: Any, where: str) -> None:
    """Refuse a record whose task is a path: a record carries the task's content, never a path.

    A path in a record (``config.json``, a model's metadata, a checkpoint, a sweep spec) would
    be opened, and its user code imported, on the record's say-so; the task's content (with its
    file's hashes) is what a run records, and user code comes only from a file passed now.

    Raises:
        ConfigError: ``env_kwargs["task"]`` of ``spt_dgpq/Task-v0`` is not a task table (one
            line naming ``where``).
    """
    if env_id != TASK_ENV_ID or not isinstance(env_kwargs, Mapping) or "task" not in env_kwargs:
        return
    task = env_kwargs["task"]
    if not isinstance(task, Mapping):
        raise ConfigError(
            f"{where}: env_kwargs.task is {type(task).__name__} {task!r}, not a task table; a "
            "record carries the task's content, never a path that would be opened (pass the "
            "task file explicitly: --task FILE, load_task(path), or env= when loading a model)"
        )


def recorded_task(env_id: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any] | None:
    """The task dict a run recorded (``env_kwargs["task"]`` of Task-v0), or ``None``."""
    task = env_kwargs.get("task") if env_id == TASK_ENV_ID else None
    return dict(task) if isinstance(task, Mapping) else None


def needs_task_file(task: Mapping[str, Any]) -> bool:
    """Whether a recorded task dict has user-code dynamics (rebuilding it needs its file)."""
    dyn = task.get("dynamics")
    return isinstance(dyn, Mapping) and "code" in dyn


def require_task_file(recorded: Mapping[str, Any], where: str = "RUN_DIR") -> None:
    """Refuse to rebuild a recorded user-code task whose file was not passed (one line).

    Raises:
        ConfigError: The dynamics is user code and its task file is not trusted here.
    """
    if not needs_task_file(recorded):
        return
    source = recorded.get("source")
    sha = source.get("sha256") if isinstance(source, Mapping) else None
    if isinstance(sha, str) and _taskcode.is_trusted(sha):
        return
    shown = source.get("file") if isinstance(source, Mapping) else None
    code = recorded["dynamics"].get("code")
    raise ConfigError(
        f"{where}: the run's dynamics is user code ({code!r}), imported only from a task file "
        f"passed explicitly; pass --task {shown or 'FILE'} again"
    )
