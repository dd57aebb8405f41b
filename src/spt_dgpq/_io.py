"""File I/O of the base layer: atomic writes, no-follow opens, bounded reads, stale temp files.

Every file the project writes goes through :func:`atomic_write_bytes` (or the log writer's
:func:`open_no_follow`), which guarantees:

* **atomic**: the data goes to a temporary file ``.<name>.<random>.tmp`` in the same folder,
  is flushed and ``fsync``-ed, then renamed over the target; a crash or ``kill -9`` leaves the
  old file intact (and at worst a stale temporary file, which :func:`remove_stale_tmp`
  deletes when a run starts or resumes);
* **the umask is honoured**: the new file gets ``0o666 & ~umask`` (like ``open``), not the
  ``0o600`` of :func:`tempfile.mkstemp`;
* **no symbolic link is followed or replaced**: a target that is a symlink is refused
  (:func:`open_no_follow` opens with ``O_NOFOLLOW``), so a link planted in a run directory
  cannot redirect a write to a file elsewhere;
* **one-line errors**: an unwritable or uncreatable location is a
  :class:`~spt_dgpq.ConfigError` naming the path, not a raw ``OSError`` (an I/O failure
  midway, such as a full disk, stays an ``OSError``);
* **no write after the parent of a pool worker died**: a worker of :mod:`spt_dgpq._pool`
  records its parent in :data:`PARENT_ENV`; every write first checks that the parent is still
  there and ends the process otherwise (:func:`exit_if_orphaned`).

Reads of files named by a run directory use :func:`read_bytes_no_follow` (no symlinks, a size
limit) and zip members :func:`read_zip_member` (a limit on the *decompressed* size, checked
before anything is decompressed). Records are parsed with :func:`loads_json` (any parser with
:func:`parse_nested`): data nested more than :data:`MAX_NESTING` levels deep is a one-line
:class:`~spt_dgpq.ConfigError` naming the file, never a ``RecursionError``.
"""

from __future__ import annotations

import errno
import json
import os
import re
import stat
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from spt_dgpq._errors import ConfigError

__all__ = [
    "MAX_NESTING",
    "PARENT_ENV",
    "TMP_SUFFIX",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_nesting",
    "exit_if_orphaned",
    "loads_json",
    "open_no_follow",
    "parse_nested",
    "read_bytes_no_follow",
    "read_zip_member",
    "real_dir",
    "refuse_link",
    "remove_stale_tmp",
    "stale_tmp_files",
]

#: ``"<worker pid>:<parent pid>"`` in a pool worker (set by :func:`spt_dgpq._pool.watch_parent`).
PARENT_ENV = "SPT_DGPQ_POOL_PARENT"
#: Suffix of the temporary files of :func:`atomic_write_bytes`.
TMP_SUFFIX = ".tmp"
#: Deepest nesting of lists and objects in a record that is read (no record of ours has 20).
MAX_NESTING = 100
_ORPHAN_EXIT = 70


def exit_if_orphaned() -> None:
    """End this process at once if it is a pool worker whose parent process is gone."""
    value = os.environ.get(PARENT_ENV)
    if not value:
        return
    try:
        me, parent = (int(v) for v in value.split(":"))
    except ValueError:
        return
    if me == os.getpid() and os.getppid() != parent:
        os._exit(_ORPHAN_EXIT)  # the parent died: never write on its behalf


def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # no /proc: read it by setting it (and put it back)
    os.umask(mask)
    return mask


def _why(exc: OSError) -> str:
    return exc.strerror or " ".join(str(exc).split()) or type(exc).__name__


def refuse_link(path: str | os.PathLike[str]) -> None:
    """Raise if ``path`` is a symbolic link (checked with ``lstat``, never followed).

    Raises:
        ConfigError: ``path`` is a symlink.
    """
    if os.path.islink(path):
        raise ConfigError(
            f"{path}: is a symbolic link; spt-dgpq never writes or reads through links in "
            "its files (remove the link)"
        )


def real_dir(path: str | os.PathLike[str]) -> Path:
    """Create directory ``path`` (one level) or check it is a real one, never following a link.

    Raises:
        ConfigError: ``path`` is a symlink, a file, or cannot be created.
    """
    p = Path(path)
    refuse_link(p)
    try:
        p.mkdir(exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"{p}: exists and is not a directory") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot create the directory ({_why(exc)})") from None
    refuse_link(p)  # lost a race against a link planted meanwhile
    return p


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: a crash leaves the old file intact.

    The file gets the mode ``0o666 & ~umask``; a symlink at ``path`` is refused, not followed
    or replaced; missing parent folders are created.

    Raises:
        ConfigError: ``path`` is a symlink, or its folder cannot be created or written to (one
            line, naming the path).
        OSError: Writing failed midway (e.g. disk full, or ``path`` is a directory); the old
            file is intact.
    """
    exit_if_orphaned()
    p = Path(path)
    refuse_link(p)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=TMP_SUFFIX, dir=p.parent)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot write ({_why(exc)}); check the folder") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o666 & ~_umask())
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        refuse_link(p)  # a link planted while we wrote is not replaced either
        os.replace(tmp, p)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise  # an I/O failure midway (disk full, ...) is not bad input: the OSError stays
    return p


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Atomic UTF-8 text write (see :func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Atomic JSON write (indented, sorted keys; see :func:`atomic_write_bytes`)."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def open_no_follow(path: str | os.PathLike[str], append: bool) -> IO[str]:
    """Open a text file for writing (``append`` or truncate) without following a symlink.

    The orphan check of :func:`exit_if_orphaned` runs first; new files get ``0o666 & ~umask``.

    Raises:
        ConfigError: ``path`` is a symlink or cannot be opened.
    """
    exit_if_orphaned()
    flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | (os.O_APPEND if append else os.O_TRUNC)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            refuse_link(path)
        raise ConfigError(f"{path}: cannot open for writing ({_why(exc)})") from None
    return os.fdopen(fd, "a" if append else "w", encoding="utf-8", newline="")


def read_bytes_no_follow(path: str | os.PathLike[str], limit: int) -> bytes:
    """The contents of regular file ``path`` (at most ``limit`` bytes), never via a symlink.

    Raises:
        ConfigError: ``path`` is a symlink or not a regular file, is larger than ``limit``
            bytes, or cannot be read.
        FileNotFoundError: ``path`` does not exist.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except FileNotFoundError:
        raise
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            refuse_link(path)
        raise ConfigError(f"{path}: cannot read ({_why(exc)})") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{path}: not a regular file")
        if st.st_size > limit:
            raise ConfigError(f"{path}: {st.st_size} bytes, more than the limit of {limit}")
        chunks, size = [], 0
        while size <= limit:
            chunk = fh.read(min(limit + 1 - size, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    if size > limit:
        raise ConfigError(f"{path}: more than the limit of {limit} bytes")
    return b"".join(chunks)


def read_zip_member(zf: zipfile.ZipFile, name: str, limit: int) -> bytes:
    """Member ``name`` of ``zf``, refused before decompression if it would exceed ``limit``.

    The declared size is checked first, and the read stops at ``limit + 1`` bytes whatever the
    header says (``zipfile`` never returns more than the declared size).

    Raises:
        ConfigError: The member is (declared or actually) larger than ``limit`` bytes.
        KeyError: No such member.
    """
    info = zf.getinfo(name)
    if info.file_size > limit:
        raise ConfigError(
            f"{name}: decompresses to {info.file_size} bytes, more than the limit of {limit}"
        )
    with zf.open(info) as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise ConfigError(f"{name}: decompresses to more than the limit of {limit} bytes")
    return data


def _too_deep(where: str, limit: int) -> ConfigError:
    return ConfigError(
        f"{where}: nested more than {limit} levels deep (the limit of the files spt-dgpq reads)"
    )


def check_nesting(value: Any, where: str, limit: int = MAX_NESTING) -> None:
    """Refuse data (parsed JSON / TOML / YAML) whose lists and dicts nest over ``limit`` deep.

    Walks ``value`` without recursion, so any depth is checked.

    Raises:
        ConfigError: Nested deeper than ``limit`` (one line naming ``where``).
    """
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children: Any = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        if depth >= limit:
            raise _too_deep(where, limit)
        stack.extend((child, depth + 1) for child in children)


def parse_nested(parse: Callable[[Any], Any], text: Any, where: str) -> Any:
    """``parse(text)`` (``json.loads``, ``tomllib.loads``, ...) with the nesting limit.

    Data nested over :data:`MAX_NESTING` levels is refused, whether the parser's own recursion
    gives up first (a ``RecursionError`` never escapes) or :func:`check_nesting` finds it.

    Raises:
        ConfigError: Nested too deep, or a value the parser refuses outright (an integer of
            more than 4300 digits); one line naming ``where``.
        Exception: Whatever ``parse`` raises for malformed text (the caller words it).
    """
    try:
        data = parse(text)
    except RecursionError:
        raise _too_deep(where, MAX_NESTING) from None
    except ValueError as exc:
        if type(exc) is not ValueError:  # the parser's own decode error: the caller words it
            raise
        # e.g. an integer beyond Python's 4300-digit conversion limit
        raise ConfigError(f"{where}: cannot be read ({exc})") from None
    check_nesting(data, where)
    return data


def loads_json(text: str | bytes, where: str) -> Any:
    """``json.loads(text)`` with the nesting limit (:func:`parse_nested`).

    Raises:
        ConfigError: Nested too deep (one line naming ``where``).
        json.JSONDecodeError: Not JSON (the caller words it).
        UnicodeDecodeError: ``text`` is bytes that are not UTF-8.
    """
    return parse_nested(json.loads, text, where)


_TMP_RE = re.compile(r"^\.(?P<name>.+)\.[A-Za-z0-9_]{6,}" + re.escape(TMP_SUFFIX) + "$")


def stale_tmp_files(directory: str | os.PathLike[str], names: tuple[str, ...]) -> list[Path]:
    """Temporary files of :func:`atomic_write_bytes` for the files ``names`` in ``directory``.

    Only regular files (not links) named ``.<name>.<random>.tmp`` with ``name`` in ``names``.
    """
    d = Path(directory)
    try:
        entries = list(os.scandir(d))
    except OSError:
        return []
    out = []
    for entry in entries:
        m = _TMP_RE.match(entry.name)
        if m and m.group("name") in names and entry.is_file(follow_symlinks=False):
            out.append(d / entry.name)
    return sorted(out)


def remove_stale_tmp(directory: str | os.PathLike[str], names: tuple[str, ...]) -> list[Path]:
    """Delete :func:`stale_tmp_files` (call it only while holding the directory's writer lock).

    Returns:
        The removed files.
    """
    removed = []
    for p in stale_tmp_files(directory, names):
        try:
            p.unlink()
        except OSError:
            continue
        removed.append(p)
    return removed
