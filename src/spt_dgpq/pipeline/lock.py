"""One writer per directory: the lock every writing entry point takes.

``spt-dgpq train`` (and ``--resume``), :func:`~spt_dgpq.pipeline.experiment.run_experiment`,
``sweep``, ``reproduce`` and ``case-study`` hold :func:`writer_lock` on the directory they
write. The lock is a file (:data:`LOCK_FILE`) created with ``O_CREAT | O_EXCL`` that holds the
owner's pid and command; a second writer finds it and stops with a one-line error naming the
owner. A lock whose owner is dead (killed, crashed) is stale: it is detected (the pid no longer
exists) and taken over. The lock is re-entrant within one *thread* (a sweep that also runs
experiments in-process, on the same call stack, does not lock itself out); another thread of
the same process is a second writer like another process, and is refused the same way.
"""

from __future__ import annotations

import json
import os
import secrets
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import TMP_SUFFIX, loads_json

__all__ = ["LOCK_FILE", "lock_owner", "pid_alive", "writer_lock"]

#: Name of the lock file inside a locked directory.
LOCK_FILE = ".spt-dgpq.lock"


@dataclass
class _Hold:
    """A lock this process holds: the thread that took it, its command and the nesting depth."""

    thread: int
    command: str
    depth: int = 1


_HELD: dict[Path, _Hold] = {}
_HELD_GUARD = threading.Lock()  # taking or releasing a lock is one step for this process


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (on this machine)."""
    if pid <= 0 or pid > 2**31 - 1:  # no such pid (os.kill would overflow)
        return False
    try:
        os.kill(pid, 0)  # signal 0: existence check only
    except (ProcessLookupError, OverflowError):
        return False
    except PermissionError:
        return True
    return True


def lock_owner(directory: str | os.PathLike[str]) -> tuple[int, str] | None:
    """``(pid, command)`` of the lock in ``directory``, or ``None`` when unlocked or unreadable.

    Accepts the JSON lock written here and a bare pid (the lock format of 0.1.0's reproduce).
    """
    path = Path(directory) / LOCK_FILE
    try:
        text = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError):
        return None
    try:
        data = loads_json(text or "0", str(path))
    except (json.JSONDecodeError, ConfigError):
        return 0, "?"
    if isinstance(data, int) and not isinstance(data, bool):
        return data, "?"
    if isinstance(data, dict) and isinstance(data.get("pid"), int):
        return int(data["pid"]), str(data.get("command", "?"))
    return 0, "?"


def _try_create(lock: Path, command: str) -> bool:
    """Create the lock with its content in one step (never seen empty by a second writer).

    The record is written to a temporary file that is then hard-linked to the lock name
    (``link`` fails if the lock exists); where hard links are not supported, an exclusive
    create followed by the write is used.
    """
    record = json.dumps({"pid": os.getpid(), "command": command})
    tmp = lock.with_name(f"{lock.name}.{os.getpid()}.{secrets.token_hex(4)}{TMP_SUFFIX}")
    try:
        fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY | os.O_NOFOLLOW, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(record)
        try:
            os.link(tmp, lock, follow_symlinks=False)
            return True
        except FileExistsError:
            return False
        except OSError:  # no hard links here: exclusive create, then the record
            pass
    finally:
        tmp.unlink(missing_ok=True)
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY | os.O_NOFOLLOW, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(record)
    return True


def _busy(field: str, d: Path, pid: int, command: str) -> ConfigError:
    what = f"`{command}`" if command != "?" else "process"
    return ConfigError(
        f"{field}: another {what} (pid {pid}) is writing to {d}; wait for it or pass "
        f"another {field}"
    )


def _acquire(d: Path, command: str, field: str) -> None:
    """Create the lock file of ``d`` (taking over a stale one); call with ``_HELD_GUARD`` held.

    A lock file with this process's pid that no thread here holds is stale too (a dead
    process whose pid was reused).
    """
    lock = d / LOCK_FILE
    for _ in range(3):
        if _try_create(lock, command):
            return
        owner = lock_owner(d)
        pid, other = owner if owner is not None else (0, "?")
        if pid != os.getpid() and pid_alive(pid):
            raise _busy(field, d, pid, other)
        lock.unlink(missing_ok=True)  # stale: its owner is dead
    raise ConfigError(  # pragma: no cover - lost a race three times
        f"{field}: cannot lock {d}; is another process writing to it?"
    )


@contextmanager
def writer_lock(
    directory: str | os.PathLike[str], command: str, field: str = "--out"
) -> Iterator[None]:
    """Hold the writer lock of ``directory`` for the duration of the block.

    Re-entrant in the thread that holds it; another thread (like another process) is refused.

    Args:
        directory: An existing directory.
        command: What is writing (``"spt-dgpq train"``), shown to a second writer.
        field: The argument that named ``directory``, used in the error message.

    Raises:
        ConfigError: Another live process, or another thread of this one, holds the lock.
    """
    d = Path(directory).resolve()
    me = threading.get_ident()
    with _HELD_GUARD:
        hold = _HELD.get(d)
        if hold is not None and hold.thread != me:
            raise _busy(field, d, os.getpid(), hold.command)
        if hold is not None:  # re-entrant within this thread
            hold.depth += 1
        else:
            _acquire(d, command, field)
            hold = _HELD[d] = _Hold(me, command)
    try:
        yield
    finally:
        with _HELD_GUARD:
            hold.depth -= 1
            if hold.depth == 0:
                del _HELD[d]
                (d / LOCK_FILE).unlink(missing_ok=True)
