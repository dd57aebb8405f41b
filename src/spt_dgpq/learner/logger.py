"""Training counters and the training log writer of :class:`~spt_dgpq.learner.agent.SPTDGPQ`.

:class:`TrainingStats` holds the counters that are both saved (in the agent file) and logged;
:class:`Logger` writes the training log (``progress.csv``, optional TensorBoard, stdout).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import exit_if_orphaned, open_no_follow

if TYPE_CHECKING:  # the agent imports this module; only the type is needed here
    from spt_dgpq.learner.agent import SPTDGPQ

__all__ = ["Logger", "TrainingStats"]


# ---------------------------------------------------------------------- training counters
@dataclass
class TrainingStats:
    """Counters of a training run (all cumulative).

    ``non_finite`` and ``out_of_bounds`` count the episodes that the environment ended because
    the dynamics produced NaN/inf or left the task's declared ``state_bounds``; training goes
    on with a fresh episode after either.
    """

    timesteps: int = 0
    episodes: int = 0
    successes: int = 0
    collisions: int = 0
    gp_updates: int = 0
    attempted_updates: int = 0
    successful_updates: int = 0
    resets: int = 0
    non_finite: int = 0
    out_of_bounds: int = 0
    wall_time: float = 0.0
    recent_reach_times: list[int] = field(default_factory=list)

    def as_row(self, agent: SPTDGPQ) -> dict[str, float | int]:
        """A flat record for CSV / TensorBoard logging."""
        window = self.recent_reach_times[-100:]
        return {
            "time/timesteps": self.timesteps,
            "time/episodes": self.episodes,
            "time/wall_s": round(self.wall_time, 4),
            "time/steps_per_s": round(self.timesteps / self.wall_time, 1)
            if self.wall_time
            else 0.0,
            "rollout/success_rate_100": (
                round(float(np.mean([t >= 0 for t in window])), 4) if window else 0.0
            ),
            "train/table_size": agent.table.size,
            "train/lower_table_size": agent.lower.size,
            "train/gp_basis_total": sum(g.n_basis for g in agent.gps),
            "train/gp_updates": self.gp_updates,
            "train/attempted_updates": self.attempted_updates,
            "train/successful_updates": self.successful_updates,
            "train/resets": self.resets,
            "safety/collisions": self.collisions,
            "safety/non_finite": self.non_finite,
            "safety/out_of_bounds": self.out_of_bounds,
            "rollout/successes": self.successes,
        }


# ---------------------------------------------------------------------- training log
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
            d.mkdir(parents=True, exist_ok=True)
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
