"""Training counters every learner keeps (saved with the agent, written to ``progress.csv``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Self

import numpy as np

from spt_dgpq._errors import SaveFileError

__all__ = ["LearnerStats"]

#: Reach times kept for the rolling success rate (trimmed to the last 100 past 1000).
_KEEP, _TRIM_AT = 100, 1000
_MAX_COUNT = 2**63  # no run counts this far


def _count(value: Any, low: int = 0) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and low <= value < _MAX_COUNT


@dataclass
class LearnerStats:
    """Counters of a training run (all cumulative); learners subclass it with their own.

    ``non_finite`` and ``out_of_bounds`` count the episodes that the environment ended because
    the dynamics produced NaN/inf or left the task's declared ``state_bounds``; training goes
    on with a fresh episode after either. ``wall_time`` is the training wall time in seconds
    without ``compile_time``, the seconds spent compiling kernels or loading them from numba's
    cache during training (:func:`spt_dgpq._numba.compile_seconds`). ``recent_reach_times``
    holds the reach time of each recent episode (``-1``: not reached), for the rolling
    success rate.
    """

    timesteps: int = 0
    episodes: int = 0
    successes: int = 0
    collisions: int = 0
    non_finite: int = 0
    out_of_bounds: int = 0
    wall_time: float = 0.0
    compile_time: float = 0.0
    recent_reach_times: list[int] = field(default_factory=list)

    @classmethod
    def from_record(cls, record: Any, where: str) -> Self:
        """The counters of a saved ``stats`` record (``asdict`` of one), checked.

        A counter the record lacks starts at its default (files of older versions).

        Args:
            record: The record read back.
            where: What it is, for messages (``"PATH: metadata.json stats"``).

        Raises:
            SaveFileError: Not an object, a key that is no counter of ``cls``, or a value no
                run writes: a counter that is not an integer >= 0, a wall time that is not a
                finite number >= 0, reach times that are not integers >= -1 (one line,
                naming the field).
        """
        if not isinstance(record, dict):
            raise SaveFileError(f"{where} is not an object; re-save the agent")
        defaults = {f.name: getattr(cls(), f.name) for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in record.items():
            if key not in defaults:
                raise SaveFileError(
                    f"{where}.{key}: not a counter of {cls.__name__}; re-save the agent"
                )
            if isinstance(defaults[key], float):
                ok = _count(value) or (isinstance(value, float) and 0 <= value < math.inf)
                what, values[key] = "a finite number >= 0", float(value) if ok else None
            elif isinstance(defaults[key], list):
                ok = isinstance(value, list) and all(_count(t, -1) for t in value)
                what, values[key] = "a list of integers >= -1", list(value) if ok else None
            else:
                ok, what, values[key] = _count(value), "an integer >= 0", value
            if not ok:
                raise SaveFileError(
                    f"{where}.{key} must be {what} (got {_short(value)}); re-save the agent"
                )
        return cls(**values)

    def record_episode(self, info: dict[str, Any]) -> None:
        """Count one finished episode from the env's last ``info``."""
        self.episodes += 1
        reason = info.get("termination_reason")
        self.collisions += int(reason == "unsafe")
        self.non_finite += int(reason == "non_finite")
        self.out_of_bounds += int(reason == "out_of_bounds")
        if info.get("is_success"):
            self.successes += 1
            self.recent_reach_times.append(int(info.get("reach_time") or 0))
        else:
            self.recent_reach_times.append(-1)
        if len(self.recent_reach_times) > _TRIM_AT:
            del self.recent_reach_times[:-_KEEP]

    def _train_columns(self) -> dict[str, float | int]:
        """The learner's own counters as ``train/...`` columns (after its size columns)."""
        return {}

    def as_row(self, sizes: dict[str, float | int]) -> dict[str, float | int]:
        """A flat record for CSV / TensorBoard logging.

        Args:
            sizes: The learner's size columns (``train/...``), placed before its counters.
        """
        window = self.recent_reach_times[-_KEEP:]
        return {
            "time/timesteps": self.timesteps,
            "time/episodes": self.episodes,
            "time/wall_s": round(self.wall_time, 4),
            "time/compile_s": round(self.compile_time, 4),
            "time/steps_per_s": round(self.timesteps / self.wall_time, 1)
            if self.wall_time
            else 0.0,
            "rollout/success_rate_100": (
                round(float(np.mean([t >= 0 for t in window])), 4) if window else 0.0
            ),
            **sizes,
            **self._train_columns(),
            "safety/collisions": self.collisions,
            "safety/non_finite": self.non_finite,
            "safety/out_of_bounds": self.out_of_bounds,
            "rollout/successes": self.successes,
        }


def _short(value: Any) -> str:
    """``value`` for a message: a scalar's repr (cut at 60 characters), else its type."""
    if value is not None and not isinstance(value, str | int | float):
        return f"a {type(value).__name__}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
