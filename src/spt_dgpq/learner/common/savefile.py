"""The zip container of saved agents: size-limited reading, atomic writing, state dicts.

A saved agent is a zip of ``metadata.json`` and ``arrays.npz``; no pickle is ever written or
loaded. This module knows the container, not any agent: it reads and checks the two members
(each refused before decompression if larger than :data:`MAX_METADATA_BYTES` /
:data:`MAX_ARRAYS_BYTES`), files state-dict entries into arrays and JSON scalars, and writes a
container atomically. :mod:`spt_dgpq.learner.dgpq.persist` builds the :class:`SPTDGPQ` file on it.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._io import atomic_write_bytes, read_zip_member
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv

__all__ = [
    "MAX_ARRAYS_BYTES",
    "MAX_METADATA_BYTES",
    "check_format",
    "env_fingerprint",
    "join_state",
    "jsonable",
    "one_line",
    "read_save",
    "split_state",
    "write_container",
    "zip_target",
]

#: Largest decompressed ``metadata.json`` that is read (checked before decompressing).
MAX_METADATA_BYTES = 64 * 2**20
#: Largest decompressed ``arrays.npz`` (and sum of its members) that is read.
MAX_ARRAYS_BYTES = 1024 * 2**20


# ---------------------------------------------------------------------- state dicts
def jsonable(value: Any) -> Any:
    """``value`` if it serialises to JSON, else a JSON-friendly copy.

    Mappings and sequences are converted recursively, arrays to lists, anything else to its
    ``repr``.
    """
    try:
        json.dumps(value)
        return value
    except TypeError:
        if isinstance(value, dict):
            return {str(k): jsonable(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [jsonable(v) for v in value]
        if isinstance(value, np.ndarray):
            return value.tolist()
        return repr(value)


def split_state(
    key: str, value: Any, arrays: dict[str, np.ndarray], scalars: dict[str, Any]
) -> None:
    """File one state-dict entry under ``key``.

    Arrays go into ``arrays``, the rest into ``scalars`` (numpy scalars as Python ones).
    """
    if isinstance(value, np.ndarray):
        arrays[key] = value
    elif isinstance(value, (np.integer, np.floating)):
        scalars[key] = value.item()
    else:
        scalars[key] = value


def join_state(
    prefix: str, arrays: dict[str, np.ndarray], scalars: dict[str, Any]
) -> dict[str, Any]:
    """The state dict filed under ``prefix`` by :func:`split_state`, prefix removed.

    Raises:
        KeyError: Nothing is filed under ``prefix``.
    """
    out: dict[str, Any] = {k[len(prefix) :]: v for k, v in scalars.items() if k.startswith(prefix)}
    out.update({k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)})
    if not out:
        raise KeyError(f"no entries for {prefix!r}")
    return out


# ---------------------------------------------------------------------- the file
def check_format(meta: Any, path: Path, fmt: str, version_max: int) -> None:
    """Refuse ``meta`` unless it is a ``fmt`` file of a version in ``1..version_max``.

    Raises:
        SaveFileError: Another format, or an invalid or newer version (one line).
    """
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise SaveFileError(
            f"{path}: not an spt-dgpq agent file (format {meta.get('format')!r})"
            if isinstance(meta, dict)
            else f"{path}: not an spt-dgpq agent file"
        )
    version = meta.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise SaveFileError(f"{path}: invalid format_version {version!r}; re-save the agent")
    if version > version_max:
        raise SaveFileError(
            f"{path}: format version {version!r} is newer than this library's {version_max}; "
            "upgrade spt-dgpq to load it"
        )


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (its type name if empty)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _read_members(path: Path) -> tuple[Any, bytes]:
    """``(metadata, raw arrays.npz)``, each member refused before decompression if too big."""
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        if "metadata.json" not in names or "arrays.npz" not in names:
            raise SaveFileError(
                f"{path}: not an spt-dgpq agent file (missing metadata.json/arrays.npz)"
            )
        meta_raw = read_zip_member(zf, "metadata.json", MAX_METADATA_BYTES)
        raw = read_zip_member(zf, "arrays.npz", MAX_ARRAYS_BYTES)
    return json.loads(meta_raw.decode("utf-8")), raw


def _read_arrays(raw: bytes, path: Path) -> dict[str, np.ndarray]:
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as inner:
            total = sum(info.file_size for info in inner.infolist())
        if total > MAX_ARRAYS_BYTES:
            raise SaveFileError(
                f"{path}: arrays.npz decompresses to {total} bytes, more than the limit of "
                f"{MAX_ARRAYS_BYTES}; not loaded"
            )
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except SaveFileError:
        raise
    except (
        ValueError,
        OSError,
        EOFError,
        zipfile.BadZipFile,
        zlib.error,
        MemoryError,
        NotImplementedError,
        RuntimeError,
    ) as exc:
        raise SaveFileError(
            f"{path}: arrays.npz is corrupt ({one_line(exc)}); re-save the agent"
        ) from None


def read_save(
    path: Path, fmt: str, version_max: int
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a saved agent's metadata and arrays (``.zip`` is appended if ``path`` is missing).

    ``fmt`` and ``version_max`` name the accepted format (each learner's persist module has one).

    Each member's decompressed size is limited (:data:`MAX_METADATA_BYTES`,
    :data:`MAX_ARRAYS_BYTES`) before it is decompressed; no pickle is loaded.

    Raises:
        SaveFileError: Missing, corrupt, oversized, foreign or newer-format file.
    """
    if not path.exists() and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if path.is_dir():
        raise SaveFileError(
            f"path: no saved agent at {path} (a directory); pass a file written by save()"
        )
    if not path.is_file():
        raise SaveFileError(f"path: no saved agent at {path}; check the file name")
    try:
        meta, raw = _read_members(path)
    except SaveFileError:
        raise
    except ConfigError as exc:  # a member over its size limit
        raise SaveFileError(f"{path}: {exc}; not loaded") from None
    except zipfile.BadZipFile:
        raise SaveFileError(f"{path}: not a zip file or truncated; re-save the agent") from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise SaveFileError(f"{path}: metadata.json is corrupt; re-save the agent") from None
    except (
        OSError,
        zipfile.LargeZipFile,
        EOFError,
        zlib.error,
        RuntimeError,
        NotImplementedError,
        ValueError,
        MemoryError,
    ) as exc:
        raise SaveFileError(f"{path}: unreadable ({one_line(exc)}); re-save the agent") from None
    check_format(meta, path, fmt, version_max)
    return meta, _read_arrays(raw, path)


# ---------------------------------------------------------------------- identity
def env_fingerprint(env: gym.Env[Any, Any]) -> dict[str, Any] | None:
    """The reach-avoid problem of ``env`` (task and action values) as JSON, or ``None``."""
    inner = getattr(env, "unwrapped", None)
    if not isinstance(inner, ReachAvoidEnv):
        return None
    try:
        record = {"task": inner.task.to_dict(), "actions": inner.controls.tolist()}
        out: dict[str, Any] = json.loads(json.dumps(jsonable(record)))
    except (TypeError, ValueError, AttributeError, ConfigError):
        return None
    return out


def zip_target(path: str | os.PathLike[str]) -> Path:
    """The file a save writes: ``path`` with ``.zip`` appended if missing.

    Raises:
        ConfigError: Not a path, a directory, or a name the file system refuses (one line).
    """
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise ConfigError(f"path: must be a file name such as model.zip (got {path!r})")
    p = Path(path)
    hint = "pass a file name such as"
    try:
        if p.is_dir():
            raise ConfigError(f"path: {p} is a directory; {hint} {p / 'model.zip'}")
        if p.suffix != ".zip":
            p = p.with_suffix(p.suffix + ".zip") if p.suffix else p.with_suffix(".zip")
        if p.is_dir():
            raise ConfigError(f"path: {p} is a directory; {hint} {p / 'model.zip'}")
    except OSError as exc:  # e.g. a name longer than the file system allows
        raise ConfigError(f"path: cannot write {p} ({exc.strerror or exc})") from None
    return p


def write_container(path: Path, text: str, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``metadata.json`` (``text``) and ``arrays.npz`` (``arrays``) to ``path`` atomically.

    The caller checks first that the content loads back (a file ``load`` would refuse is never
    written).

    Returns:
        ``path``.
    """
    npz = io.BytesIO()
    np.savez(npz, **arrays)  # type: ignore[arg-type]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("metadata.json", text)
        zf.writestr("arrays.npz", npz.getvalue())
    atomic_write_bytes(path, buf.getvalue())
    return path
