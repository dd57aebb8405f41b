"""Exact optima of given starts, cached on disk: :func:`solve_cached`, :func:`cached_rows`.

``<stem>.csv`` holds one row per start (as :func:`~spt_dgpq.studies.oracle_run.oracle_rows`
writes them) and ``<stem>.json`` the key they were computed under and their summary; an
interrupted solve continues from ``<stem>.partial.csv`` (saved after every chunk). Rows read
back are checked: a row no solve can have written (an optimum below its lower bound, ...)
makes the cache a miss, so the starts are solved again.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any

from spt_dgpq._checks import FloatArray
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.oracle import min_reach_times
from spt_dgpq.pipeline.rundir import read_json_object
from spt_dgpq.studies.oracle_run import csv_text, grid_fallback, oracle_rows, summarize_rows

__all__ = ["cached_rows", "read_oracle_csv", "solve_cached"]


_STATUSES = ("proved", "unproved", "approximate", "infeasible")


def _approx(text: str | None, k: int) -> float | None:
    """An ``approx_value`` / ``approx_error`` cell: empty (or missing: older files), or >= 0."""
    if text is None or text == "":
        return None
    v = float(text)
    if not v >= 0.0:  # NaN too
        raise ValueError(f"row {k}: approximate value {text!r}")
    return v


def _x0(text: str, k: int) -> str:
    """The start as written (space-separated finite floats), checked."""
    xs = [float(v) for v in str(text).split()]
    if not xs or not all(math.isfinite(v) for v in xs):
        raise ValueError(f"row {k}: x0")
    return str(text)


def _oracle_row(k: int, r: dict[str, str]) -> dict[str, Any]:
    """One cached row, checked (``ValueError`` for anything a solve cannot have written)."""
    row: dict[str, Any] = {
        "start": int(r["start"]),
        "x0": _x0(r["x0"], k),
        "status": r["status"],
        "optimal": None if r["optimal"] == "" else int(r["optimal"]),
        "proved": {"True": True, "False": False}[r["proved"]],
        "lower_bound": int(r["lower_bound"]),
        "nodes": int(r["nodes"]),
        "method": str(r["method"]),
        "approx_value": _approx(r.get("approx_value"), k),
        "approx_error": _approx(r.get("approx_error"), k),
    }
    opt, lower, proved = row["optimal"], row["lower_bound"], row["proved"]
    if row["start"] != k or row["nodes"] < 0 or lower < 0:
        raise ValueError(f"row {k}")
    if opt is not None and (opt < max(lower, 0) or (proved and opt != lower)):
        raise ValueError(f"row {k}: optimum {opt} against lower bound {lower}")
    # the status is a function of (proved, optimal), as oracle_run writes it, except that an
    # unproved start may have been answered by the grid solver (approximate, with its value)
    status = "unproved" if not proved else ("infeasible" if opt is None else "proved")
    approx = row["status"] == "approximate"
    if approx and (proved or row["approx_value"] is None or row["approx_error"] is None):
        raise ValueError(f"row {k}: approximate without its grid value")
    if not approx and (row["status"] != status or row["approx_value"] is not None):
        raise ValueError(f"row {k}: status {row['status']!r}")
    return row


def read_oracle_csv(path: Path) -> list[dict[str, Any]] | None:
    """The cached rows of a seed, or ``None`` (missing, or not what a solve writes: redone)."""
    try:
        rows = list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))
        return [_oracle_row(k, r) for k, r in enumerate(rows)]
    except (OSError, UnicodeDecodeError, KeyError, TypeError, ValueError):
        return None


def _seconds(value: Any) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    return float(value) if ok and math.isfinite(value) and value >= 0 else 0.0


def cached_rows(stem: Path, key: dict[str, Any], n: int) -> dict[str, Any] | None:
    """The rows and summary cached at ``<stem>.csv|json`` under ``key``, or ``None``.

    The summary's counts and optima are computed again from the checked rows (a stored
    summary is never shown as it is); its wall time is kept if it is a number >= 0.
    """
    meta = read_json_object(stem.with_name(stem.name + ".json"))
    if meta is None or meta.get("key") != json.loads(json.dumps(key)):
        return None
    rows = read_oracle_csv(stem.with_name(stem.name + ".csv"))
    stored = meta.get("summary")
    if rows is None or len(rows) != n or not isinstance(stored, dict):
        return None
    summary = {**summarize_rows(rows), "wall_s": _seconds(stored.get("wall_s"))}
    jobs = stored.get("jobs")
    if isinstance(jobs, int) and not isinstance(jobs, bool) and jobs >= 1:
        summary["jobs"] = jobs
    return {"rows": rows, "summary": summary}


_ORACLE_CHUNK = 50  # starts solved between two saves of a seed's partial oracle results


def _read_partial(stem: Path, key: dict[str, Any], n: int) -> tuple[list[dict[str, Any]], float]:
    """The saved first starts of an interrupted solve (same key) and their wall seconds."""
    meta = read_json_object(stem.with_name(stem.name + ".partial.json"))
    if meta is None or meta.get("key") != json.loads(json.dumps(key)):
        return [], 0.0
    rows = read_oracle_csv(stem.with_name(stem.name + ".partial.csv"))
    if rows is None or len(rows) != meta.get("done") or len(rows) > n:
        return [], 0.0
    wall = meta.get("wall_s", 0.0)
    return rows, float(wall) if isinstance(wall, (int, float)) else 0.0


def solve_cached(
    inner: ReachAvoidEnv,
    starts: FloatArray,
    key: dict[str, Any],
    stem: Path,
    max_nodes: int,
    jobs: int = 1,
    max_seconds: float | None = None,
    grid: bool = False,
) -> dict[str, Any]:
    """Exact optima of ``starts`` ``(n, d)``, cached at ``<stem>.csv|json`` under ``key``.

    The starts are solved in chunks (50 per job); after each chunk the rows so far are saved
    (``<stem>.partial.csv``), so a killed solve continues where it stopped. ``key`` must
    determine the starts (a cache under another key is ignored and overwritten) and should
    hold ``max_nodes``, ``max_seconds`` (the per-start node and wall-clock budgets) and
    ``grid``: with it, once every start is solved, the unproved starts of a black-box plant
    are answered by the grid solver
    (:func:`~spt_dgpq.studies.oracle_run.grid_fallback`, status ``approximate``; its time is
    in the summary's ``wall_s`` and ``grid_s``).

    Returns:
        ``{"rows": [...], "summary": {...}}`` (rows as :func:`oracle_rows` writes them).
    """
    n = int(starts.shape[0])
    hit = cached_rows(stem, key, n)
    if hit is not None:
        return hit
    part_csv = stem.with_name(stem.name + ".partial.csv")
    part_json = stem.with_name(stem.name + ".partial.json")
    rows, wall = _read_partial(stem, key, n)
    done = [" ".join(repr(float(v)) for v in x) for x in starts[: len(rows)]]
    if [r["x0"] for r in rows] != done:  # other starts (cannot happen with the same key)
        rows, wall = [], 0.0
    while len(rows) < n:
        lo, hi = len(rows), min(n, len(rows) + _ORACLE_CHUNK * jobs)
        t0 = time.perf_counter()
        results = min_reach_times(
            inner, starts[lo:hi], jobs=jobs, max_nodes=max_nodes, max_seconds=max_seconds
        )
        wall += time.perf_counter() - t0
        rows += [{**r, "start": lo + i} for i, r in enumerate(oracle_rows(starts[lo:hi], results))]
        if len(rows) < n:
            atomic_write_text(part_csv, csv_text(rows))
            atomic_write_json(part_json, {"key": key, "done": len(rows), "wall_s": wall})
    grid_s = 0.0
    if grid:
        t0 = time.perf_counter()
        rows = grid_fallback(inner, starts, rows)
        grid_s = time.perf_counter() - t0
    summary = {
        **summarize_rows(rows),
        "wall_s": round(wall + grid_s, 3),
        "grid_s": round(grid_s, 3),
        "jobs": jobs,
    }
    atomic_write_text(stem.with_name(stem.name + ".csv"), csv_text(rows))
    atomic_write_json(stem.with_name(stem.name + ".json"), {"key": key, "summary": summary})
    part_csv.unlink(missing_ok=True)
    part_json.unlink(missing_ok=True)
    return {"rows": rows, "summary": summary}
