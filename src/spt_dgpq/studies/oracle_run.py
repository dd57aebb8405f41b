"""``spt-dgpq oracle``: the exact minimum reach time of every held-out start of a task.

The starts are the pipeline's held-out starts of training seed ``seed``
(:func:`~spt_dgpq.pipeline.rundir.held_out_starts` with
:func:`~spt_dgpq.pipeline.rundir.eval_seed`), so the optimum of start ``i`` is the one a run of
that seed is evaluated on. Each start gets a status:

* ``proved``: ``optimal`` is the proven minimum reach time;
* ``infeasible``: proven that no admissible action sequence reaches the target within ``T``;
* ``unproved``: the node budget (or the wall-clock budget ``max_seconds``) stopped the search;
  ``optimal`` is the best reach time found (an upper bound, or empty) and ``lower_bound`` the
  proven lower bound.

* ``approximate`` (with ``grid=True``, the default): an ``unproved`` start of a plant the
  exact search has no lower bound for (a black box: no declared step bounds; see
  :func:`~spt_dgpq.oracle.grid.is_black_box`) of at most 4 dimensions, answered by the grid
  solver (:func:`~spt_dgpq.oracle.grid_min_reach_times`): ``approx_value`` is the grid's
  approximate minimum reach time, ``approx_error`` its resolution error, ``optimal`` the
  shorter of the search's and the grid's witnesses (an upper bound, or empty),
  ``lower_bound`` the search's proven lower bound and ``method`` names the grid spacing.
  Never counted as proved.

The answers are the same on every machine, except those stopped by ``max_seconds``, which
depend on the machine's speed and load.

Writes ``OUT/oracle.csv`` (one row per start) and ``OUT/oracle.json`` (the summary).
"""

from __future__ import annotations

import csv
import io
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.oracle import OracleResult, grid_min_reach_times, min_reach_times
from spt_dgpq.oracle.api import check_max_seconds, check_start_count
from spt_dgpq.oracle.grid import MAX_GRID_DIM, is_black_box
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import claim_dir, eval_seed, held_out_starts

__all__ = [
    "DEFAULT_MAX_NODES",
    "ORACLE_COLUMNS",
    "OracleReport",
    "csv_text",
    "grid_fallback",
    "oracle_rows",
    "run_oracle",
    "solve_starts",
    "summarize_rows",
    "summary_line",
]

#: Per-start node budget of ``spt-dgpq oracle`` (the issue's "2 million nodes").
DEFAULT_MAX_NODES = 2_000_000
#: Columns of ``oracle.csv``.
ORACLE_COLUMNS = (
    "start",
    "x0",
    "status",
    "optimal",
    "proved",
    "lower_bound",
    "nodes",
    "method",
    "approx_value",
    "approx_error",
)


@dataclass(frozen=True)
class OracleReport:
    """What :func:`run_oracle` computed and wrote.

    Attributes:
        rows: One dict per start (the :data:`ORACLE_COLUMNS`).
        summary: Counts, mean optimum, timing and settings (``oracle.json``).
        files: The written files.
    """

    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    files: list[Path]


def _status(r: OracleResult) -> str:
    if not r.proved:
        return "unproved"
    return "infeasible" if r.steps is None else "proved"


def oracle_rows(starts: FloatArray, results: list[OracleResult]) -> list[dict[str, Any]]:
    """The ``oracle.csv`` rows of ``results`` (one per start)."""
    return [
        {
            "start": i,
            "x0": " ".join(repr(float(v)) for v in x),
            "status": _status(r),
            "optimal": r.steps,
            "proved": bool(r.proved),
            "lower_bound": int(r.lower_bound),
            "nodes": int(r.nodes_expanded),
            "method": r.method,
            "approx_value": None,
            "approx_error": None,
        }
        for i, (x, r) in enumerate(zip(starts, results, strict=True))
    ]


def grid_fallback(
    env: ReachAvoidEnv, starts: FloatArray, rows: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """``rows`` with the grid solver's answer for the unproved starts of a black-box plant.

    Applies when some row is ``unproved``, the plant has at most
    :data:`~spt_dgpq.oracle.grid.MAX_GRID_DIM` dimensions and the exact search has no lower
    bound for it (:func:`~spt_dgpq.oracle.grid.is_black_box`); the grid (default resolution,
    the task's region) is computed once for all of those starts. Each becomes
    ``approximate`` (see the module docstring); other rows are returned as they are.
    """
    todo = [i for i, r in enumerate(rows) if r["status"] == "unproved"]
    if not todo or env.task.dim > MAX_GRID_DIM or not is_black_box(env):
        return rows
    out = list(rows)
    for i, g in zip(todo, grid_min_reach_times(env, starts[todo]), strict=True):
        r = rows[i]
        known = [v for v in (r["optimal"], g.steps) if v is not None]
        out[i] = {
            **r,
            "status": "approximate",
            "optimal": min(known) if known else None,
            "method": f"{g.method}; exact search: {r['method']}",
            "approx_value": g.value,
            "approx_error": g.error,
        }
    return out


def summarize_rows(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts per status and the mean proven optimum."""
    proved = [int(r["optimal"]) for r in rows if r["status"] == "proved"]
    return {
        "starts": len(rows),
        "proved": len(proved),
        "unproved": sum(r["status"] == "unproved" for r in rows),
        "approximate": sum(r["status"] == "approximate" for r in rows),
        "infeasible": sum(r["status"] == "infeasible" for r in rows),
        "mean_optimal": float(np.mean(proved)) if proved else None,
        "min_optimal": min(proved) if proved else None,
        "max_optimal": max(proved) if proved else None,
    }


def summary_line(summary: dict[str, Any]) -> str:
    """``"100 starts: 98 proved (mean optimum 34.20 steps), 1 unproved, 1 infeasible; ..."``.

    Approximate (grid) answers are counted after the unproved ones when there are any.
    """
    mean = summary.get("mean_optimal")
    opt = "" if mean is None else f" (mean optimum {mean:.2f} steps)"
    timing = ""
    if "wall_s" in summary:
        timing = f"; {summary['wall_s']:.1f} s with {summary.get('jobs', 1)} job(s)"
    approx = summary.get("approximate", 0)
    grid = f", {approx} approximate (grid, not proved)" if approx else ""
    return (
        f"{summary['starts']} starts: {summary['proved']} proved{opt}, "
        f"{summary['unproved']} unproved{grid}, {summary['infeasible']} infeasible{timing}"
    )


def csv_text(rows: list[dict[str, Any]]) -> str:
    """``oracle.csv`` text (empty cells for ``None``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(ORACLE_COLUMNS)
    for r in rows:
        w.writerow(["" if r[c] is None else r[c] for c in ORACLE_COLUMNS])
    return buf.getvalue()


def solve_starts(
    env_id: str,
    env_kwargs: dict[str, Any],
    seed: int,
    n: int,
    jobs: int = 1,
    max_nodes: int = DEFAULT_MAX_NODES,
    max_seconds: float | None = None,
) -> tuple[FloatArray, list[OracleResult], float]:
    """The held-out starts of training seed ``seed`` and their exact optima.

    ``max_seconds``: the wall-clock budget per start (``None``: none).

    Returns:
        ``(starts, results, wall_seconds)``.

    Raises:
        ConfigError: Unknown env, bad kwargs or settings, or more starts than fit in memory
            (:func:`~spt_dgpq.oracle.api.check_start_count`).
    """
    integer(n, "starts", 1)
    integer(seed, "seed", 0)
    integer(max_nodes, "max_nodes", 1)
    check_max_seconds(max_seconds)
    env = make_env(env_id, "spt", env_kwargs)
    try:
        inner = env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        check_start_count(n, inner.task.dim, "starts")  # before any start is drawn
        starts = held_out_starts(inner.task, eval_seed(seed), n, "starts")
        t0 = time.perf_counter()
        results = min_reach_times(
            inner, starts, jobs=jobs, max_nodes=max_nodes, max_seconds=max_seconds
        )
        wall = time.perf_counter() - t0
    finally:
        env.close()
    return starts, results, wall


def run_oracle(
    env_id: str,
    env_kwargs: dict[str, Any],
    starts: int,
    out: str | os.PathLike[str],
    seed: int = 0,
    jobs: int = 1,
    max_nodes: int = DEFAULT_MAX_NODES,
    label: str | None = None,
    max_seconds: float | None = None,
    grid: bool = True,
) -> OracleReport:
    """Solve the held-out starts of ``seed`` exactly and write ``oracle.csv`` / ``oracle.json``.

    Args:
        env_id: A reach-avoid env id (``spt_dgpq/Task-v0`` for a task file).
        env_kwargs: Its ``gymnasium.make`` arguments (``{"task": ...}`` for a task file).
        starts: Number of held-out starts.
        out: Output directory (created; must be new, empty or one of ours).
        seed: Training seed whose held-out starts are solved (``1_000_000 + seed``).
        jobs: Oracle worker processes.
        max_nodes: Per-start node budget (exhausted: ``unproved``).
        label: Name of the task in the summary.
        max_seconds: Per-start wall-clock budget in seconds (``None``: none; exhausted:
            ``unproved``, an answer that depends on the machine).
        grid: Answer the unproved starts of a black-box plant of at most 4 dimensions with
            the grid solver (:func:`grid_fallback`; status ``approximate``).

    Returns:
        The :class:`OracleReport`.

    Raises:
        ConfigError: Bad settings, or ``out`` is not usable.
    """
    integer(jobs, "jobs", 1)
    seconds = check_max_seconds(max_seconds, "max_seconds")
    if not isinstance(grid, bool):
        raise ConfigError(f"grid: must be True or False (got {grid!r})")
    d = claim_dir(out, "--out")
    with writer_lock(d, "spt-dgpq oracle", "--out"):
        points, results, wall = solve_starts(
            env_id, env_kwargs, seed, starts, jobs, max_nodes, seconds
        )
        rows = oracle_rows(points, results)
        t0 = time.perf_counter()
        if grid:
            env = make_env(env_id, "spt", env_kwargs)
            try:
                inner = env.unwrapped
                assert isinstance(inner, ReachAvoidEnv)
                rows = grid_fallback(inner, points, rows)
            finally:
                env.close()
        grid_s = time.perf_counter() - t0
        summary = {
            "task": label or env_id,
            "env_id": env_id,
            "seed": int(seed),
            "eval_seed": eval_seed(seed),
            "max_nodes": int(max_nodes),
            "max_seconds": seconds,
            "grid": bool(grid),
            **summarize_rows(rows),
            "wall_s": round(wall, 3),
            "grid_s": round(grid_s, 3),
            "jobs": int(jobs),
        }
        files = [
            atomic_write_text(d / "oracle.csv", csv_text(rows)),
            atomic_write_json(d / "oracle.json", {**summary, "env_kwargs": env_kwargs}),
        ]
    return OracleReport(rows, summary, files)
