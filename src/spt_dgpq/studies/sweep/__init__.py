"""Experiment sweeps: a grid (plus optional random samples) x seeds, on a process pool or Ray.

A sweep spec (TOML, YAML or JSON; format in :mod:`~spt_dgpq.studies.sweep.spec`, checks of its
values in :mod:`~spt_dgpq.studies.sweep.values`) names the points; every point and seed is one
:func:`~spt_dgpq.pipeline.experiment.run_experiment` call writing its own run directory
``OUT/runs/<env>__<reward>__seed<k>__<hash>``.

Running: finished runs (``metrics.json`` with the config's hash) are never redone, so
re-running the same command resumes a sweep. A spec without ``algo`` trains the library's
default learner; resuming a sweep directory whose ``sweep.json`` ran another learner for the
same point and seed (e.g. SPT-DGPQ, the default before SPT-CPACE) is an error naming the
fix (``algo = "spt-dgpq"`` in the spec), never a silent mix of learners. A run whose worker
raised or died is retried up to ``max_retries`` times and reported. One sweep at a time
writes to ``OUT`` (it holds :func:`~spt_dgpq.pipeline.lock.writer_lock`); backends in
:mod:`~spt_dgpq.studies.sweep.backends`: ``"local"`` (a process pool of ``spawn`` workers)
and ``"ray"`` (``pip install 'spt-dgpq[ray]'``).

At the end ``OUT`` holds ``results.csv`` (one row per run), ``summary.csv`` and
``summary.md`` (aggregated over seeds: mean and sample standard deviation), ``sweep.json``
(the spec and the run list) and ``sweep_report.json`` (attempts, errors, timings); see
:mod:`~spt_dgpq.studies.sweep.report`. Everything but ``sweep_report.json`` is identical
whatever the backend, the number of jobs or the interruptions.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._pool import PoolTask
from spt_dgpq._version import __version__
from spt_dgpq.pipeline.config import STORED_DEFAULT_ALGO, run_name
from spt_dgpq.pipeline.experiment import is_finished
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import MARKER_FILE, claim_dir, read_json_object
from spt_dgpq.studies.sweep.backends import (
    BACKENDS,
    backend_label,
    run_local,
    run_ray,
    start_local_ray,
    sweep_task,
)
from spt_dgpq.studies.sweep.report import (
    TABLE_FILES,
    aggregate,
    run_report,
    sweep_record,
    write_report,
    write_tables,
)
from spt_dgpq.studies.sweep.spec import (
    MAX_RUNS,
    SweepPoint,
    SweepSpec,
    load_spec,
    parse_spec,
)
from spt_dgpq.studies.sweep.values import int_value

__all__ = [
    "BACKENDS",
    "MAX_RUNS",
    "SweepPoint",
    "SweepResult",
    "SweepSpec",
    "aggregate",
    "check_stored_algos",
    "load_spec",
    "parse_spec",
    "run_sweep",
    "start_local_ray",
]

Echo = Callable[[str], None]


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out_dir: The sweep directory.
        backend: ``"local"`` or ``"ray:<address|local>"``.
        jobs: Concurrent runs.
        n_runs: Runs in the spec.
        n_skipped: Runs already finished before this call (not redone).
        n_ran: Runs completed by this call.
        failed: ``{"run", "attempts", "errors"}`` of runs that failed after all retries.
        retried: ``{"run", "attempts", "errors"}`` of runs that needed more than one attempt.
        wall_time: Seconds.
        rows: Per-run rows (``results.csv``).
        summary: Per-point rows aggregated over seeds (``summary.csv``).
        files: Name -> path of the written tables.
    """

    out_dir: Path
    backend: str
    jobs: int
    n_runs: int
    n_skipped: int
    n_ran: int
    failed: list[dict[str, Any]]
    retried: list[dict[str, Any]]
    wall_time: float
    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    files: dict[str, Path]

    @property
    def ok(self) -> bool:
        """No run failed."""
        return not self.failed


class _Progress:
    """The ``on_event`` hook that prints one line per outcome through ``echo``."""

    def __init__(self, total: int, max_retries: int, echo: Echo | None) -> None:
        self.total = total
        self.max_retries = max_retries
        self.echo = echo
        self.finished = 0

    def __call__(self, kind: str, task: PoolTask) -> None:
        if kind != "retry":
            self.finished += 1
        if self.echo is None:
            return
        error = task.errors[-1] if task.errors else "unknown error"
        if kind == "ok":
            line = (
                f"[{self.finished}/{self.total}] ok      {task.key} ({task.seconds or 0.0:.1f} s)"
            )
        elif kind == "retry":
            line = (
                f"retry   {task.key}: attempt {task.attempts} failed ({error}); "
                f"retrying ({task.attempts + 1} of {self.max_retries + 1})"
            )
        else:
            line = f"[{self.finished}/{self.total}] FAILED  {task.key}: {error}"
        self.echo(line)


def _check_arguments(backend: str, jobs: int | None, address: str | None, retries: int) -> None:
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: must be one of {list(BACKENDS)} (got {backend!r})")
    if jobs is not None:
        int_value(jobs, "--jobs", 1)
    int_value(retries, "--max-retries", 0)
    if address is not None and backend != "ray":
        raise ConfigError("--address: only used with --backend ray")


def _out_dir(out_dir: str | os.PathLike[str] | None, spec: SweepSpec) -> Path:
    """The sweep directory: new, empty or ours (claimed, with ``runs/``), resolved.

    A user's non-empty folder is refused untouched; a sweep directory an earlier version wrote
    (its ``sweep.json`` and only the sweep's files, no marker yet) is adopted.
    """
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"sweep__{spec.name}"
    if _is_unmarked_sweep(out):
        atomic_write_text(out / MARKER_FILE, f"spt-dgpq {__version__}\n")
    claim_dir(out, "--out")
    try:
        (out / "runs").mkdir(exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create {out} ({exc.strerror or exc})") from None
    return out.resolve()


def _is_unmarked_sweep(out: Path) -> bool:
    """A sweep directory of an earlier version: our ``sweep.json`` and only the sweep's files."""
    if out.is_symlink() or not out.is_dir() or (out / MARKER_FILE).exists():
        return False
    record = read_json_object(out / "sweep.json")
    if record is None or "spec" not in record:
        return False
    ours = {"sweep.json", "runs", *TABLE_FILES}
    return all(p.name in ours or p.name.startswith(".") for p in out.iterdir())


def _tasks(spec: SweepSpec, out: Path) -> tuple[list[PoolTask], list[PoolTask]]:
    """``(to_run, skipped)``: one task per run, the finished ones marked ``"skipped"``."""
    tasks: list[PoolTask] = []
    skipped: list[PoolTask] = []
    for point in spec.points:
        for cfg in point.configs:
            run_dir = out / "runs" / run_name(cfg)
            task = sweep_task(cfg, run_dir)
            if is_finished(run_dir, cfg):
                task.status = "skipped"
                skipped.append(task)
            else:
                tasks.append(task)
    return tasks, skipped


@dataclass(frozen=True)
class _Options:
    backend: str
    jobs: int | None
    address: str | None
    max_retries: int
    echo: Echo | None


def _execute(tasks: list[PoolTask], opts: _Options) -> tuple[int, str]:
    """Run ``tasks`` on the chosen backend; return ``(jobs, backend label)``."""
    where = backend_label(opts.backend, opts.address)
    if not tasks:
        return opts.jobs or 1, where
    progress = _Progress(len(tasks), opts.max_retries, opts.echo)
    if opts.backend == "local":
        return run_local(tasks, opts.jobs, opts.max_retries, progress), where
    return run_ray(tasks, opts.jobs, opts.address, opts.max_retries, progress), where


def _run_key(params: Mapping[str, Any], seed: Any) -> str:
    """A run's point (its parameters but the learner) and seed, as a comparable key."""
    rest = {k: v for k, v in params.items() if k != "algo"}
    return json.dumps([rest, seed], sort_keys=True, default=str)


def check_stored_algos(spec: SweepSpec, out: Path) -> None:
    """Refuse to resume a sweep whose stored runs trained another learner than ``spec`` would.

    ``out/sweep.json`` records every run's point, seed and ``algo`` (none before SPT-CPACE
    became the default: those runs trained SPT-DGPQ). A spec that names no ``algo`` and now
    resolves a stored point and seed to another learner would silently train a second learner
    beside the first; a spec that names ``algo`` chose it.

    Raises:
        ConfigError: One line naming the stored and the new learner and the fix.
    """
    if spec.raw.get("algo") is not None:
        return
    stored = read_json_object(out / "sweep.json")
    runs = stored.get("runs") if stored is not None else None
    if not isinstance(runs, list):
        return
    before: dict[str, str] = {}
    for r in runs:
        if isinstance(r, Mapping) and isinstance(r.get("params"), Mapping):
            algo = r.get("algo") or r["params"].get("algo") or STORED_DEFAULT_ALGO
            before[_run_key(r["params"], r.get("seed"))] = str(algo)
    for point in spec.points:
        for cfg in point.configs:
            old = before.get(_run_key(point.params, cfg.seed))
            if old is not None and old != cfg.algo:
                raise ConfigError(
                    f"--out: {out} holds this sweep's runs with algo '{old}' (the default when "
                    f"they were made), the spec without algo now trains '{cfg.algo}'; add "
                    f'algo = "{old}" to the spec to resume them, or pass another --out'
                )


def _run_locked(spec: SweepSpec, out: Path, opts: _Options) -> SweepResult:
    t0 = time.perf_counter()
    check_stored_algos(spec, out)
    tasks, skipped = _tasks(spec, out)
    atomic_write_json(out / "sweep.json", sweep_record(spec))
    if opts.echo is not None:
        opts.echo(
            f"sweep {spec.name}: {spec.n_runs} runs ({len(spec.points)} points x "
            f"{len(spec.seeds)} seeds), {len(skipped)} already finished, {len(tasks)} to run "
            f"on {opts.backend}"
        )
    n_jobs, where = _execute(tasks, opts)
    wall = time.perf_counter() - t0
    rows, summary, files = write_tables(spec, out)
    settings = {"backend": where, "jobs": n_jobs, "max_retries": opts.max_retries}
    report = run_report(spec, rows, tasks, skipped, settings, wall)
    write_report(out, report)
    return SweepResult(
        out_dir=out,
        backend=where,
        jobs=n_jobs,
        n_runs=spec.n_runs,
        n_skipped=len(skipped),
        n_ran=report["n_ran"],
        failed=report["failed"],
        retried=report["retried"],
        wall_time=wall,
        rows=rows,
        summary=summary,
        files=files,
    )


def run_sweep(
    spec: SweepSpec | Mapping[str, Any] | str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    backend: str = "local",
    jobs: int | None = None,
    address: str | None = None,
    max_retries: int = 2,
    echo: Echo | None = None,
) -> SweepResult:
    """Run (or resume) a sweep and write its result tables.

    Args:
        spec: A :class:`SweepSpec`, a spec mapping or a spec file path.
        out_dir: The sweep directory; default ``runs/sweep__<name>``. Re-running with the same
            directory skips finished runs; a second sweep into a directory that another
            process is writing to is refused.
        backend: ``"local"`` (process pool) or ``"ray"``.
        jobs: Concurrent runs; default the CPU count (local) or the cluster's CPUs (Ray).
        address: Ray cluster address (``ray`` backend only); ``None`` reuses an initialised
            Ray or starts a local one on loopback.
        max_retries: Retries per run after an error or a worker death (``>= 0``).
        echo: Called with one progress line per event (``None``: silent).

    Returns:
        A :class:`SweepResult` (``ok`` is false when some runs failed after all retries; the
        tables then list them with status ``failed``).

    Raises:
        ConfigError: Invalid spec or arguments, Ray missing or unreachable, another process
            writing to ``out_dir``, or ``out_dir`` holding the same runs trained with another
            learner than the spec's default (:func:`check_stored_algos`).
    """
    _check_arguments(backend, jobs, address, max_retries)
    if not isinstance(spec, SweepSpec):
        spec = parse_spec(spec) if isinstance(spec, Mapping) else load_spec(spec)
    out = _out_dir(out_dir, spec)
    opts = _Options(backend, jobs, address, max_retries, echo)
    with writer_lock(out, "spt-dgpq sweep", "--out"):
        return _run_locked(spec, out, opts)
