"""The training log writer every learner uses (``progress.csv``, optional TensorBoard, stdout).

:class:`Logger` writes the rows of one ``learn`` call (``progress.csv`` in ``log_dir``, with
fixed columns that the pipeline reads). :class:`RecordLogger` is a learner's default
``agent.logger``: Stable-Baselines3's ``record`` / ``record_mean`` / ``dump`` API, for SB3
callbacks (``EvalCallback`` records ``eval/...``) and user code. What it dumps during ``learn``
is printed (``verbose >= 1``) and written to TensorBoard (``tensorboard_log``), never to
``progress.csv``; outside ``learn`` a dump is discarded. To keep such values in files, set an
SB3 logger (``agent.set_logger(configure(folder, ["csv"]))``).
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import numpy as np

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import exit_if_orphaned, open_no_follow

__all__ = ["Logger", "RecordLogger"]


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

    @property
    def log_dir(self) -> Path | None:
        """The directory of ``progress.csv`` (``None``: no CSV)."""
        return self._path.parent if self._file is not None else None

    def write_values(
        self,
        values: dict[str, Any],
        step: int,
        excluded: dict[str, tuple[str, ...]] | None = None,
    ) -> None:
        """Write values recorded outside the rows (an SB3 callback's) to TensorBoard and stdout.

        Never to ``progress.csv``, whose columns are fixed by its first row.

        Args:
            values: Key to value; TensorBoard gets the real numbers among them.
            step: The step they belong to.
            excluded: Key to the formats it is not written to (SB3's ``exclude``:
                ``"tensorboard"``, ``"stdout"``, ``"log"``).
        """
        excluded = excluded or {}
        if self._tb is not None:
            for k, v in values.items():
                if "tensorboard" not in excluded.get(k, ()) and _is_number(v):
                    self._tb.add_scalar(k, float(v), int(step))
        quiet = {"stdout", "log"}
        shown = {k: v for k, v in values.items() if not quiet & set(excluded.get(k, ()))}
        if self.verbose and shown:
            print(" ".join(f"{k}={v}" for k, v in shown.items()))

    def close(self) -> None:
        """Close the CSV file and the TensorBoard writer."""
        if self._file is not None:
            self._file.close()
        if self._tb is not None:
            self._tb.close()


def _is_number(value: Any) -> bool:
    """A real number (a NumPy scalar or 0-d array included), not a boolean."""
    if isinstance(value, np.ndarray):
        return value.shape == () and value.dtype.kind in "iuf"
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


def _as_excluded(exclude: str | tuple[str, ...] | None) -> tuple[str, ...]:
    if exclude is None:
        return ()
    return (exclude,) if isinstance(exclude, str) else tuple(exclude)


class RecordLogger:
    """A learner's default ``agent.logger``: Stable-Baselines3's logger API, no files of its own.

    ``record(key, value)`` keeps a value and ``record_mean(key, value)`` a running mean until
    :meth:`dump`, as SB3's ``Logger`` does. During :meth:`BaseLearner.learn
    <spt_dgpq.learner.common.base.BaseLearner.learn>` a dump goes to that call's
    :class:`Logger`: printed with ``verbose >= 1``, written to TensorBoard with
    ``tensorboard_log``, never to ``progress.csv`` (whose columns are fixed and read by the
    pipeline); outside ``learn`` it is discarded. Either way :attr:`last_dump` holds the values
    of the latest dump.

    Attributes:
        name_to_value: Values recorded since the last dump.
        name_to_count: For ``record_mean`` keys: how many values the mean is over.
        name_to_excluded: Key to the output formats it is not written to.
        last_dump: The values of the latest :meth:`dump` (``{}`` before the first).
        last_step: The step of the latest :meth:`dump` (``None`` before the first).
    """

    def __init__(self) -> None:
        self.name_to_value: dict[str, Any] = {}
        self.name_to_count: dict[str, int] = {}
        self.name_to_excluded: dict[str, tuple[str, ...]] = {}
        self.last_dump: dict[str, Any] = {}
        self.last_step: int | None = None
        self._sink: Logger | None = None

    def bind(self, sink: Logger | None) -> None:
        """Send dumps to ``sink`` (``learn`` binds its log, and ``None`` when it ends)."""
        self._sink = sink

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        """Keep ``value`` under ``key`` until the next dump (the last one recorded wins)."""
        self.name_to_value[key] = value
        self.name_to_excluded[key] = _as_excluded(exclude)

    def record_mean(
        self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None
    ) -> None:
        """Average ``value`` into ``key`` until the next dump (``None`` is ignored)."""
        if value is None:
            return
        old, n = self.name_to_value.get(key, 0.0), self.name_to_count.get(key, 0)
        self.name_to_value[key] = old * n / (n + 1) + value / (n + 1)
        self.name_to_count[key] = n + 1
        self.name_to_excluded[key] = _as_excluded(exclude)

    def dump(self, step: int = 0) -> None:
        """Write the recorded values (see the class docstring) and clear them."""
        self.last_dump, self.last_step = dict(self.name_to_value), int(step)
        if self._sink is not None and self.name_to_value:
            self._sink.write_values(self.name_to_value, int(step), self.name_to_excluded)
        self.name_to_value.clear()
        self.name_to_count.clear()
        self.name_to_excluded.clear()

    def get_dir(self) -> str | None:
        """The ``log_dir`` of the running ``learn`` call (``None``: none, or not learning)."""
        d = self._sink.log_dir if self._sink is not None else None
        return None if d is None else str(d)

    def log(self, *args: Any, **kwargs: Any) -> None:
        """Print ``args`` while a ``learn`` call with ``verbose >= 1`` runs (SB3's ``log``)."""
        if self._sink is not None and self._sink.verbose:
            print(*args)

    def close(self) -> None:
        """Nothing to close (SB3's API)."""
