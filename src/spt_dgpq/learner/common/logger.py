"""The training log writer every learner uses (``progress.csv``, optional TensorBoard, stdout)."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import exit_if_orphaned, open_no_follow

__all__ = ["Logger"]


class Logger:
    """CSV (+ optional TensorBoard, + stdout) training log.

    Args:
        log_dir: Directory of ``progress.csv`` (``None``: no CSV).
        tb_dir: TensorBoard directory (``None``: none; needs ``tensorboardX``).
        verbose: Print each row to stdout when non-zero.
        append: Append to an existing non-empty ``progress.csv`` (no second header).

    Raises:
        ConfigError: ``tb_dir`` given without ``tensorboardX`` installed.
    """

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
            try:
                d.mkdir(parents=True, exist_ok=True)
            except OSError as exc:  # a file there, or a name the file system refuses
                raise ConfigError(
                    f"log_dir: cannot use {d} as a directory ({exc.strerror or exc}); pass a folder"
                ) from None
            self._path = d / "progress.csv"
            has_rows = (
                append
                and self._path.is_file()
                and not self._path.is_symlink()
                and self._path.stat().st_size > 0
            )
            self._file = open_no_follow(self._path, append=has_rows)  # never through a link
            self._header_done = has_rows
        if tb_dir is not None:
            try:  # optional dependency (the [tensorboard] extra), imported only when asked for
                from tensorboardX import SummaryWriter
            except ImportError:
                raise ConfigError(
                    "tensorboard_log: needs tensorboardX; pip install 'spt-dgpq[tensorboard]'"
                ) from None
            self._tb = SummaryWriter(str(tb_dir))

    def write(self, row: dict[str, float | int]) -> None:
        """Write one row (the keys of the first row fix the CSV columns)."""
        if self._file is not None:
            exit_if_orphaned()  # a pool worker whose parent died writes nothing more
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
        """Close the CSV file and the TensorBoard writer."""
        if self._file is not None:
            self._file.close()
        if self._tb is not None:
            self._tb.close()
