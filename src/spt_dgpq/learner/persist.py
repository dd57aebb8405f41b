"""The agent's save format: a zip of ``metadata.json`` + ``arrays.npz`` (no pickle), and the
training log writer (CSV, optional TensorBoard, stdout).

Version history of :data:`SAVE_VERSION`: 1 = optimistic table, GPs, learner state; 2 = adds the
lower table (version-1 files load with an empty one).
"""

from __future__ import annotations

import csv
import io
import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from spt_dgpq._errors import ConfigError, SaveFileError

__all__ = [
    "SAVE_FORMAT",
    "SAVE_VERSION",
    "Logger",
    "join_state",
    "jsonable",
    "read_save",
    "split_state",
]

SAVE_FORMAT = "spt-dgpq-agent"
SAVE_VERSION = 2


def jsonable(value: Any) -> Any:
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
    if isinstance(value, np.ndarray):
        arrays[key] = value
    elif isinstance(value, (np.integer, np.floating)):
        scalars[key] = value.item()
    else:
        scalars[key] = value


def join_state(
    prefix: str, arrays: dict[str, np.ndarray], scalars: dict[str, Any]
) -> dict[str, Any]:
    out: dict[str, Any] = {k[len(prefix) :]: v for k, v in scalars.items() if k.startswith(prefix)}
    out.update({k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)})
    if not out:
        raise KeyError(f"no entries for {prefix!r}")
    return out


def read_save(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:

    if not path.exists() and path.with_suffix(".zip").exists():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise SaveFileError(f"path: no saved agent at {path}; check the file name")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "metadata.json" not in names or "arrays.npz" not in names:
                raise SaveFileError(
                    f"{path}: not an spt-dgpq agent file (missing metadata.json/arrays.npz)"
                )
            meta = json.loads(zf.read("metadata.json").decode("utf-8"))
            raw = zf.read("arrays.npz")
    except zipfile.BadZipFile:
        raise SaveFileError(f"{path}: not a zip file or truncated; re-save the agent") from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise SaveFileError(f"{path}: metadata.json is corrupt; re-save the agent") from None
    except (OSError, zipfile.LargeZipFile, EOFError, zlib.error, RuntimeError) as exc:
        raise SaveFileError(f"{path}: unreadable ({exc}); re-save the agent") from None
    if not isinstance(meta, dict) or meta.get("format") != SAVE_FORMAT:
        raise SaveFileError(
            f"{path}: not an spt-dgpq agent file (format {meta.get('format')!r})"
            if isinstance(meta, dict)
            else f"{path}: not an spt-dgpq agent file"
        )
    version = meta.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise SaveFileError(f"{path}: invalid format_version {version!r}; re-save the agent")
    if version > SAVE_VERSION:
        raise SaveFileError(
            f"{path}: format version {version!r} is newer than this library's {SAVE_VERSION}; "
            "upgrade spt-dgpq to load it"
        )
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise SaveFileError(f"{path}: arrays.npz is corrupt ({exc}); re-save the agent") from None
    return meta, arrays


class Logger:
    """CSV (+ optional TensorBoard, + stdout) training log."""

    def __init__(
        self,
        log_dir: str | os.PathLike[str] | None,
        tb_dir: str | os.PathLike[str] | None,
        verbose: int,
        append: bool = False,
    ) -> None:
        self.verbose = verbose
        self._file: Any = None
        self._writer: Any = None
        self._tb: Any = None
        self._header_done = False
        if log_dir is not None:
            d = Path(log_dir)
            d.mkdir(parents=True, exist_ok=True)
            self._path = d / "progress.csv"
            has_rows = append and self._path.is_file() and self._path.stat().st_size > 0
            self._file = open(self._path, "a" if has_rows else "w", newline="")
            self._header_done = has_rows
        if tb_dir is not None:
            try:
                from tensorboardX import SummaryWriter
            except ImportError:
                raise ConfigError(
                    "tensorboard_log: needs tensorboardX; pip install 'spt-dgpq[tensorboard]'"
                ) from None
            self._tb = SummaryWriter(str(tb_dir))

    def write(self, row: dict[str, float | int]) -> None:
        if self._file is not None:
            if self._writer is None:
                self._writer = csv.DictWriter(self._file, fieldnames=list(row))
                if not self._header_done:
                    self._writer.writeheader()
            self._writer.writerow(row)
            self._file.flush()
        if self._tb is not None:
            step = int(row["time/timesteps"])
            for k, v in row.items():
                self._tb.add_scalar(k, v, step)
        if self.verbose:
            print(" ".join(f"{k.split('/')[-1]}={v}" for k, v in row.items()))

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
        if self._tb is not None:
            self._tb.close()
