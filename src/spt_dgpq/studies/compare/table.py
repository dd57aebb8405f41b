"""The rows and the table of ``spt-dgpq compare`` (:mod:`spt_dgpq.studies.compare.runner`).

One row per method and training seed (:func:`run_row`: a method's evaluation on that seed's
held-out starts against the oracle's results for the same starts), the exact optimum's row of
a seed (:func:`optimum_row`), the mean over seeds (:func:`mean_row`) and the markdown / CSV
forms (:func:`compare_table`, :func:`csv_table`). The columns (:data:`COLUMNS`):

* ``success_pct``, ``collision_pct``: of the held-out episodes (``successes``, ``collisions``
  episodes); ``success_feasible_pct``: successes among the ``feasible_starts`` (the starts the
  oracle did not prove infeasible within ``T``);
* ``mean_reach_time``: over successful episodes (steps);
* ``time_over_optimum``: mean ``t / t*`` over the ``ratio_episodes`` successful episodes whose
  optimum ``t*`` is proved (``proved_optima`` starts);
* ``time_over_bound``: mean ``t / t_ub`` over the ``bound_episodes`` successful episodes on
  ``unproved_optima`` and ``approximate_optima`` starts, ``t_ub`` the oracle's best known reach
  time (an upper bound on the optimum; flagged, never mixed into ``time_over_optimum``); in
  the optimum's row ``mean_upper_bound`` is the mean of those bounds;
* ``approximate_optima``: unproved starts of a black-box plant answered by the grid solver
  (an upper bound and an approximate value; never counted as proved);
* ``train_s``: training wall seconds (the optimum's row: the oracle's wall seconds);
  ``compile_s``: the run's seconds compiling kernels or loading them from numba's cache
  (tens of seconds in the first run after an install, under a second later), never inside
  ``train_s`` (``None`` in the optimum's row and for runs recorded without it).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import EpisodeRecord

__all__ = [
    "COLUMNS",
    "OPTIMUM",
    "MethodLike",
    "compare_table",
    "csv_table",
    "mean_row",
    "optimum_row",
    "run_row",
]


class MethodLike(Protocol):
    """What a row needs of a method: its key and its label."""

    @property
    def key(self) -> str:
        """Folder and CSV name."""

    @property
    def label(self) -> str:
        """Name in the table."""


#: The ``method`` of the exact optimum's rows.
OPTIMUM = "optimum"
#: The CSV columns, in order.
COLUMNS = (
    "method",
    "label",
    "seed",
    "success_pct",
    "collision_pct",
    "mean_reach_time",
    "time_over_optimum",
    "train_s",
    "train_cpu_s",
    "compile_s",
    "starts",
    "ratio_episodes",
    "proved_optima",
    "successes",
    "collisions",
    "feasible_starts",
    "success_feasible_pct",
    "unproved_optima",
    "infeasible_starts",
    "time_over_bound",
    "bound_episodes",
    "mean_upper_bound",
    "approximate_optima",
)
#: Oracle statuses with a best known reach time that is only an upper bound.
_BOUNDED = ("unproved", "approximate")


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.mean(vals)) if vals else None


def run_row(
    method: MethodLike,
    seed: int,
    metrics: dict[str, Any],
    records: list[EpisodeRecord],
    oracle: list[dict[str, Any]],
) -> dict[str, Any]:
    """One table row: a method's evaluation on the held-out starts of one seed.

    Raises:
        ConfigError: The run was evaluated on other starts than the oracle solved.
    """
    if len(records) != len(oracle):
        raise ConfigError(
            f"out: {method.key}/seed{seed} has {len(records)} episodes, the oracle "
            f"{len(oracle)} starts; use a new --out"
        )
    ratios, bound_ratios, times = [], [], []
    feasible_successes = 0
    for rec, opt in zip(records, oracle, strict=True):
        x0 = np.array([float(v) for v in str(opt["x0"]).split()])
        if not np.allclose(np.asarray(rec.start, dtype=float), x0, rtol=0, atol=1e-6):
            raise ConfigError(f"out: {method.key}/seed{seed} was evaluated on other starts")
        if rec.outcome != "success" or rec.reach_time is None:
            continue
        times.append(float(rec.reach_time))
        feasible_successes += opt["status"] != "infeasible"
        if opt["status"] == "proved" and opt["optimal"]:
            ratios.append(rec.reach_time / opt["optimal"])
        elif opt["status"] in _BOUNDED and opt["optimal"]:
            bound_ratios.append(rec.reach_time / opt["optimal"])
    ev = metrics["eval"]
    return {
        "method": method.key,
        "label": method.label,
        "seed": seed,
        "success_pct": 100.0 * float(ev["success_rate"]),
        "collision_pct": 100.0 * float(ev["collision_rate"]),
        "mean_reach_time": _mean(times),
        "time_over_optimum": _mean(ratios),
        "train_s": float(metrics["run_info"]["train_s"]),
        "train_cpu_s": _cpu_s(metrics["run_info"]),
        "compile_s": _compile_s(metrics["run_info"]),
        "starts": len(records),
        "ratio_episodes": len(ratios),
        **_oracle_counts(oracle),
        "successes": len(times),
        "collisions": sum(r.outcome == "collision" for r in records),
        "success_feasible_pct": _pct(feasible_successes, _oracle_counts(oracle)["feasible_starts"]),
        "time_over_bound": _mean(bound_ratios),
        "bound_episodes": len(bound_ratios),
        "mean_upper_bound": None,
    }


def _cpu_s(run_info: Mapping[str, Any]) -> float | None:
    """The run's training CPU seconds (``None`` for records written before they were kept)."""
    v = run_info.get("train_cpu_s")
    return None if v is None else float(v)


def _compile_s(run_info: Mapping[str, Any]) -> float | None:
    """The run's compilation seconds (``None`` for records written before they were kept)."""
    v = run_info.get("compile_s")
    return None if v is None else float(v)


def _pct(count: int, total: int) -> float | None:
    return 100.0 * count / total if total else None


def _oracle_counts(oracle: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Starts per oracle status: proved, unproved, approximate, infeasible, not infeasible."""
    infeasible = sum(o["status"] == "infeasible" for o in oracle)
    return {
        "proved_optima": sum(o["status"] == "proved" for o in oracle),
        "unproved_optima": sum(o["status"] == "unproved" for o in oracle),
        "approximate_optima": sum(o["status"] == "approximate" for o in oracle),
        "infeasible_starts": infeasible,
        "feasible_starts": len(oracle) - infeasible,
    }


def optimum_row(seed: int, oracle: dict[str, Any]) -> dict[str, Any]:
    """The exact optimum's row of one seed (``train_s`` is the oracle's wall time).

    ``success_pct`` is the share of starts with a proved optimum; an unproved or approximate
    start's best known reach time (an upper bound) enters only ``mean_upper_bound`` /
    ``bound_episodes``.
    """
    s = oracle["summary"]
    n = int(s["starts"])
    counts = _oracle_counts(oracle["rows"])
    bounds = [
        float(o["optimal"]) for o in oracle["rows"] if o["status"] in _BOUNDED and o["optimal"]
    ]
    return {
        "method": OPTIMUM,
        "label": "exact optimum",
        "seed": seed,
        "success_pct": 100.0 * s["proved"] / n,
        "collision_pct": 0.0,
        "mean_reach_time": s["mean_optimal"],
        "time_over_optimum": 1.0 if s["proved"] else None,
        "train_s": float(s["wall_s"]),
        "train_cpu_s": None,
        "compile_s": None,
        "starts": n,
        "ratio_episodes": int(s["proved"]),
        **counts,
        "successes": int(s["proved"]),
        "collisions": 0,
        "success_feasible_pct": _pct(int(s["proved"]), counts["feasible_starts"]),
        "time_over_bound": 1.0 if bounds else None,
        "bound_episodes": len(bounds),
        "mean_upper_bound": _mean(bounds),
    }


_MEAN_KEYS = (
    "success_pct",
    "collision_pct",
    "mean_reach_time",
    "time_over_optimum",
    "train_s",
    "train_cpu_s",
    "compile_s",
    "success_feasible_pct",
    "time_over_bound",
    "mean_upper_bound",
)
_SUM_KEYS = (
    "starts",
    "ratio_episodes",
    "proved_optima",
    "successes",
    "collisions",
    "feasible_starts",
    "unproved_optima",
    "infeasible_starts",
    "bound_episodes",
    "approximate_optima",
)


def mean_row(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The mean over seeds of one method's rows (counts are summed)."""
    out = dict(rows[0])
    out["seed"] = "mean"
    for key in _MEAN_KEYS:
        out[key] = _mean([r[key] for r in rows])
    for key in _SUM_KEYS:
        out[key] = int(sum(r[key] for r in rows))
    return out


def _fmt(v: Any, nd: int) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def compare_table(rows: Sequence[dict[str, Any]], notes: Sequence[str] = ()) -> str:
    """The markdown table of :func:`run_compare` (rows in order, then the notes)."""
    lines = [
        "| method | seed | success % | collision % | mean reach time | time / optimum | train s "
        "| compile s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        label = f"**{r['label']}**" if r["seed"] == "mean" else r["label"]
        lines.append(
            f"| {label} | {r['seed']} | {_fmt(r['success_pct'], 1)} | "
            f"{_fmt(r['collision_pct'], 1)} | {_fmt(r['mean_reach_time'], 2)} | "
            f"{_fmt(r['time_over_optimum'], 3)} | {_fmt(r['train_s'], 1)} | "
            f"{_fmt(r['compile_s'], 1)} |"
        )
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + "\n".join(f"* {n}" for n in notes) + "\n"
    return text


def csv_table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as CSV text (:data:`COLUMNS`; empty cells for ``None``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow(["" if r[c] is None else r[c] for c in COLUMNS])
    return buf.getvalue()
