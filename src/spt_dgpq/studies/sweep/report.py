"""Sweep results: one row per run, the aggregate over seeds, and the files that hold them.

``results.csv`` has one row per run (its parameter columns, seed, status, held-out metrics,
table size and training counters); ``summary.csv`` and ``summary.md`` one row per point
(mean and sample standard deviation over seeds, see :func:`aggregate`); ``sweep.json`` the
spec and the run list; ``sweep_report.json`` what the backend did (attempts, errors, timings).
Everything but ``sweep_report.json`` depends only on the run directories, not on the backend,
the number of jobs or the interruptions.
"""

from __future__ import annotations

import csv
import io
import json
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._pool import PoolTask
from spt_dgpq._version import __version__
from spt_dgpq.pipeline.config import ExperimentConfig, config_hash, run_name
from spt_dgpq.pipeline.experiment import is_finished
from spt_dgpq.pipeline.rundir import read_metrics
from spt_dgpq.studies.sweep.spec import SweepPoint, SweepSpec

__all__ = [
    "METRICS",
    "TABLE_FILES",
    "aggregate",
    "markdown_table",
    "run_report",
    "run_row",
    "sweep_record",
    "to_csv",
    "write_report",
    "write_tables",
]

#: Held-out metrics aggregated over seeds.
METRICS = ("success_rate", "collision_rate", "mean_reach_time", "stable_rate")
#: The files :func:`write_tables` writes, and the report written after them.
TABLE_FILES = ("results.csv", "summary.csv", "summary.md", "sweep_report.json")


def sweep_record(spec: SweepSpec) -> dict[str, Any]:
    """The contents of ``sweep.json``: the spec, its columns and seeds, and every run.

    Every run records its resolved ``algo`` (a run of a ``sweep.json`` without it, written
    before SPT-CPACE became the default, trained SPT-DGPQ).
    """
    return {
        "name": spec.name,
        "spec": spec.raw,
        "columns": list(spec.columns),
        "seeds": list(spec.seeds),
        "runs": [
            {
                "run": run_name(cfg),
                "point": p.index,
                "seed": cfg.seed,
                "algo": cfg.algo,
                "config_hash": config_hash(cfg),
                "params": p.params,
            }
            for p in spec.points
            for cfg in p.configs
        ],
        "spt_dgpq_version": __version__,
    }


def run_row(
    spec: SweepSpec, point: SweepPoint, cfg: ExperimentConfig, run_dir: Path
) -> dict[str, Any]:
    """One ``results.csv`` row: status ``ok`` when ``run_dir`` holds the finished run."""
    metrics = read_metrics(run_dir) if is_finished(run_dir, cfg) else None
    row: dict[str, Any] = {"run": run_dir.name, "point": point.index}
    row.update({c: point.params.get(c) for c in spec.columns})
    row["seed"] = cfg.seed
    row["status"] = "ok" if metrics is not None else "failed"
    ev = (metrics or {}).get("eval", {})
    tr = (metrics or {}).get("train", {})
    for key in (*METRICS, "success_reach_time_mean"):
        row[key] = ev.get(key)
    row["table_size"] = (metrics or {}).get("table_size")
    for key in ("episodes", "collisions", "non_finite", "out_of_bounds"):
        row[f"train_{key}"] = tr.get(key)
    row["config_hash"] = config_hash(cfg)
    return row


def _stats(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean = statistics.fmean(values)
    std = statistics.stdev(values) if len(values) > 1 else None
    return mean, std


def aggregate(rows: list[dict[str, Any]], columns: Sequence[str]) -> list[dict[str, Any]]:
    """Aggregate per-run rows over seeds: one row per point.

    Args:
        rows: Rows as in ``results.csv`` (keys ``point``, the parameter columns, ``status``
            and the metrics).
        columns: The parameter columns to carry over.

    Returns:
        Rows with ``point``, the columns, ``n_seeds``, ``n_ok``, ``n_failed``, for each of
        ``success_rate``, ``collision_rate``, ``mean_reach_time`` and ``stable_rate`` a
        ``_mean`` and a ``_std`` (sample standard deviation over seeds; ``None`` with fewer
        than two), ``table_size_mean`` and the summed training ``non_finite`` and
        ``out_of_bounds`` episode counts.
    """
    by_point: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_point.setdefault(int(r["point"]), []).append(r)
    out = []
    for index in sorted(by_point):
        group = by_point[index]
        ok = [r for r in group if r["status"] == "ok"]
        agg: dict[str, Any] = {"point": index}
        agg.update({c: group[0].get(c) for c in columns})
        agg["n_seeds"] = len(group)
        agg["n_ok"] = len(ok)
        agg["n_failed"] = len(group) - len(ok)
        for key in METRICS:
            vals = [float(r[key]) for r in ok if r.get(key) is not None]
            agg[f"{key}_mean"], agg[f"{key}_std"] = _stats(vals)
        sizes = [float(r["table_size"]) for r in ok if r.get("table_size") is not None]
        agg["table_size_mean"] = _stats(sizes)[0]
        for key in ("train_non_finite", "train_out_of_bounds"):
            agg[key] = sum(int(r[key]) for r in ok if r.get(key) is not None)
        out.append(agg)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    return json.dumps(value, sort_keys=True)


def to_csv(rows: list[dict[str, Any]]) -> str:
    """Rows as CSV (header from the first row; floats in full precision; ``""`` when empty)."""
    buf = io.StringIO()
    if not rows:
        return ""
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(rows[0]))
    for r in rows:
        w.writerow([_cell(v) for v in r.values()])
    return buf.getvalue()


def _fmt(mean: float | None, std: float | None, pct: bool) -> str:
    if mean is None:
        return "n/a"
    k = 100.0 if pct else 1.0
    text = f"{k * mean:.1f}" if pct else f"{mean:.2f}"
    if std is not None:
        text += f" ± {k * std:.1f}" if pct else f" ± {std:.2f}"
    return text


def _markdown_row(r: dict[str, Any], cols: list[str], stable: bool) -> str:
    cells = [str(r["point"])]
    for c in cols:
        v = r.get(c)
        cells.append(v if isinstance(v, str) else json.dumps(v))
    cells.append(f"{r['n_ok']}/{r['n_seeds']}")
    cells.append(_fmt(r["success_rate_mean"], r["success_rate_std"], True))
    cells.append(_fmt(r["collision_rate_mean"], r["collision_rate_std"], True))
    cells.append(_fmt(r["mean_reach_time_mean"], r["mean_reach_time_std"], False))
    if stable:
        cells.append(_fmt(r.get("stable_rate_mean"), r.get("stable_rate_std"), True))
    return "| " + " | ".join(cells) + " |"


def markdown_table(spec: SweepSpec, summary: list[dict[str, Any]]) -> str:
    """``summary.md``: a title and the per-point table (the stable rate only when measured)."""
    cols = list(spec.columns)
    head = ["point", *cols, "seeds ok", "success %", "collision %", "mean reach time"]
    stable = any(r.get("stable_rate_mean") is not None for r in summary)
    if stable:
        head.append("stable %")
    lines = [
        f"# Sweep {spec.name}: {len(spec.points)} points x {len(spec.seeds)} seeds",
        "",
        "Mean ± sample standard deviation over seeds; failures count T + 1 in the reach time.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---:" if h not in cols else "---" for h in head) + "|",
    ]
    lines += [_markdown_row(r, cols, stable) for r in summary]
    return "\n".join(lines) + "\n"


def write_tables(
    spec: SweepSpec, out: Path
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[str, Path]]:
    """Read every run directory under ``out/runs`` and write the three result tables.

    Returns:
        ``(rows, summary, files)``: the ``results.csv`` rows, the ``summary.csv`` rows and
        name -> path of :data:`TABLE_FILES` (``sweep_report.json`` is written afterwards by
        the caller).
    """
    rows = [
        run_row(spec, p, cfg, out / "runs" / run_name(cfg))
        for p in spec.points
        for cfg in p.configs
    ]
    summary = aggregate(rows, spec.columns)
    files = {name: out / name for name in TABLE_FILES}
    atomic_write_text(files["results.csv"], to_csv(rows))
    atomic_write_text(files["summary.csv"], to_csv(summary))
    atomic_write_text(files["summary.md"], markdown_table(spec, summary))
    return rows, summary, files


def _info(t: PoolTask) -> dict[str, Any]:
    return {"run": t.key, "attempts": t.attempts, "errors": t.errors}


def run_report(
    spec: SweepSpec,
    rows: list[dict[str, Any]],
    tasks: list[PoolTask],
    skipped: list[PoolTask],
    settings: dict[str, Any],
    wall: float,
) -> dict[str, Any]:
    """The contents of ``sweep_report.json``.

    Args:
        spec: The sweep.
        rows: The ``results.csv`` rows.
        tasks: The runs this call started, with their attempts and errors.
        skipped: The runs finished before this call.
        settings: ``backend``, ``jobs`` and ``max_retries``.
        wall: Seconds this call ran.

    Returns:
        ``name``, the settings, ``n_runs``, ``n_skipped``, ``n_ran``, ``failed`` and
        ``retried`` (``{"run", "attempts", "errors"}`` each), ``wall_time_s``, ``runs``
        (status, attempts, seconds, errors per run) and ``spt_dgpq_version``.
    """
    done_ok = {r["run"] for r in rows if r["status"] == "ok"}
    failed = [_info(t) for t in tasks if t.key not in done_ok]
    retried = [_info(t) for t in tasks if t.attempts > 1 or (t.errors and t.key in done_ok)]
    return {
        "name": spec.name,
        **settings,
        "n_runs": spec.n_runs,
        "n_skipped": len(skipped),
        "n_ran": len(tasks) - len(failed),
        "failed": failed,
        "retried": retried,
        "wall_time_s": round(wall, 3),
        "runs": [
            {
                "run": t.key,
                "status": t.status,
                "attempts": t.attempts,
                "seconds": t.seconds,
                "errors": t.errors,
            }
            for t in skipped + tasks
        ],
        "spt_dgpq_version": __version__,
    }


def write_report(out: Path, report: dict[str, Any]) -> Path:
    """Write ``sweep_report.json`` into ``out``; return its path."""
    return atomic_write_json(out / "sweep_report.json", report)
