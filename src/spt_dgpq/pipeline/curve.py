"""A run's learning curve: greedy evaluations on fixed starts during training (``curve.csv``)."""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spt_dgpq._checks import FloatArray
from spt_dgpq._io import atomic_write_text
from spt_dgpq._numba import compile_cpu_seconds, compile_seconds
from spt_dgpq.analysis.evaluation import Policy, evaluate

__all__ = ["CURVE_COLUMNS", "Curve", "curve_csv", "read_curve"]

#: Columns of ``curve.csv``.
CURVE_COLUMNS = ("step", "success_rate", "collision_rate", "mean_reach_time", "stable_rate")


@dataclass
class Curve:
    """Learning-curve checkpoints: greedy evaluation on fixed starts, timed apart.

    Attributes:
        env: The evaluation env.
        starts: Fixed start states, shape ``(n, d)``.
        seed: Evaluation seed.
        path: ``curve.csv`` of the run (rewritten atomically at every point).
        points: One record per checkpoint (:data:`CURVE_COLUMNS`).
        excluded_wall: Wall seconds spent evaluating (left out of the training time).
        excluded_cpu: CPU seconds spent evaluating.
        excluded_compile: Of ``excluded_wall``, the seconds spent compiling kernels or
            loading them from numba's cache.
        excluded_compile_cpu: Of ``excluded_cpu``, the CPU seconds of that.
    """

    env: Any
    starts: FloatArray
    seed: int
    path: Path
    points: list[dict[str, Any]] = field(default_factory=list)
    excluded_wall: float = 0.0
    excluded_cpu: float = 0.0
    excluded_compile: float = 0.0
    excluded_compile_cpu: float = 0.0

    def add(self, step: int, policy: Policy) -> None:
        """Evaluate ``policy`` at training step ``step`` and rewrite ``curve.csv``."""
        t0, c0 = time.perf_counter(), time.process_time()
        k0, kc0 = compile_seconds(), compile_cpu_seconds()
        res = evaluate(policy, self.env, seed=self.seed, starts=self.starts)
        self.points.append(
            {
                "step": int(step),
                "success_rate": res.success_rate,
                "collision_rate": res.collision_rate,
                "mean_reach_time": res.mean_reach_time,
                "stable_rate": res.stable_rate,
            }
        )
        atomic_write_text(self.path, curve_csv(self.points))
        self.excluded_wall += time.perf_counter() - t0
        self.excluded_cpu += time.process_time() - c0
        self.excluded_compile += compile_seconds() - k0
        self.excluded_compile_cpu += compile_cpu_seconds() - kc0

    def restore(self, upto: int) -> None:
        """Reload the points up to step ``upto`` (resume from a checkpoint)."""
        self.points = [p for p in read_curve(self.path) if p["step"] <= upto]


def curve_csv(points: list[dict[str, Any]]) -> str:
    """``curve.csv``'s text for ``points`` (empty metrics as empty cells)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CURVE_COLUMNS)
    for p in points:
        w.writerow(["" if p[c] is None else p[c] for c in CURVE_COLUMNS])
    return buf.getvalue()


def read_curve(path: Path) -> list[dict[str, Any]]:
    """The points of a ``curve.csv`` (``[]`` if it is missing or unreadable)."""
    try:
        rows = list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error):
        return []
    out = []
    for r in rows:
        try:
            out.append(
                {
                    "step": int(r["step"]),
                    **{c: None if r[c] == "" else float(r[c]) for c in CURVE_COLUMNS[1:]},
                }
            )
        except (KeyError, ValueError):
            return []
    return out
