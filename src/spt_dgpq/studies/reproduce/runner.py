"""Running a reproduction: every (benchmark, method, seed) on the process pool, then Table II.

Each run is one :func:`~spt_dgpq.pipeline.experiment.run_experiment` in
``OUT/<benchmark>/<method>/seed<k>/`` (a finished run there is reused; one made with other
settings is an error naming the difference); :func:`run_one` returns the flat per-run row that
``results.json`` and the table aggregate.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._pool import PoolTask, run_tasks
from spt_dgpq._version import __version__
from spt_dgpq.learner.cpace.kernels.precompile import GROUPS, precompile
from spt_dgpq.pipeline.experiment import check_same_experiment, is_finished, run_experiment
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import make_run_dir, package_versions, read_metrics
from spt_dgpq.studies.progress import RunProgress
from spt_dgpq.studies.reproduce.config import (
    ReproduceConfig,
    RunSpec,
    make_run_specs,
    resolve_methods,
)
from spt_dgpq.studies.reproduce.figures import draw_figures
from spt_dgpq.studies.reproduce.paper import DEFAULT_METHODS, METHODS, PAPER_TABLE2
from spt_dgpq.studies.reproduce.report import (
    format_table2,
    summarize,
    table2_csv,
    table2_notes,
)

__all__ = ["reproduce_row", "run_one", "run_reproduction"]

_COST = {"spt-dgpq": 4.0, "dqn": 4.0, "spt-cpace": 4.0, "phi-reward": 1.0, "d-reward": 1.0}
_BENCH_COST = {
    "spt_dgpq/DCMotor-v0": 2.0,
    "spt_dgpq/InvertedPendulum-v0": 1.5,
    "spt_dgpq/AircraftPitch-v0": 1.0,
}


def reproduce_row(spec: RunSpec, metrics: dict[str, Any]) -> dict[str, Any]:
    """The flat per-run row of ``results.json`` from a run's ``metrics.json``."""
    info = METHODS[spec.method]
    run = metrics["run_info"]
    return {
        "benchmark": spec.benchmark,
        "method": spec.method,
        "label": info.label,
        "reward": info.reward,
        "seed_index": spec.seed_index,
        "seed": spec.seed,
        "steps": spec.steps,
        "eval_seed": spec.eval_seed,
        **metrics["eval"],
        "train_time_s": run["train_s"],
        "train_cpu_s": run["train_cpu_s"],
        "eval_time_s": run["eval_s"],
        "compile_time_s": run.get("compile_s"),
        "curve": metrics.get("curve", []),
        "learner_stats": run.get("learner_stats", {}),
    }


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Train, evaluate and record one run in ``spec.run_dir``; return its row.

    The result depends only on ``spec`` (the times aside). A finished run of the same spec is
    returned as is.

    Raises:
        ConfigError: Bad settings, ``dqn`` without the ``[peers]`` extra, or ``spec.run_dir``
            holds a run made with other settings.
    """
    metrics = run_experiment(spec.experiment(), spec.run_dir, command="reproduce", dir_field="out")
    return reproduce_row(spec, metrics)


def _finished(spec: RunSpec) -> dict[str, Any] | None:
    """The row of a finished run matching ``spec``; ``None`` if not finished.

    Raises:
        ConfigError: The run directory holds a run made with other settings.
    """
    check_same_experiment(spec.run_dir, spec.experiment(), "out")
    if not is_finished(spec.run_dir, spec.experiment()):
        return None
    metrics = read_metrics(spec.run_dir)
    return None if metrics is None else reproduce_row(spec, metrics)


def _run_key(
    r: dict[str, Any], benchmarks: Sequence[str], methods: Sequence[str]
) -> tuple[int, ...]:
    return (
        list(benchmarks).index(r["benchmark"]),
        list(methods).index(r["method"]),
        int(r["seed_index"]),
    )


#: Runs of other methods that go ahead of SPT-CPACE's (see :func:`schedule`).
_LEAD = 4


def schedule(todo: Sequence[RunSpec]) -> list[RunSpec]:
    """The order the pool takes the runs in: largest first, a few other methods' runs ahead.

    SPT-CPACE's kernels take about a minute to compile in the first run after an install
    (numba caches them for every later run); :func:`_execute` compiles them in two pool tasks
    at once ahead of the runs. The worker that finishes its half first runs :data:`_LEAD`
    runs of other methods before any SPT-CPACE run, so that it does not compile the other
    half again while it is still being compiled. The results do not depend on the order.
    """
    order = sorted(
        todo, key=lambda s: -_COST.get(s.method, 1.0) * _BENCH_COST.get(s.benchmark, 1.0)
    )
    lead = [s for s in order if s.method != "spt-cpace"][:_LEAD]
    return lead + [s for s in order if s not in lead]


def _execute(todo: list[RunSpec], jobs: int, on_done: Callable[[RunSpec, Any], None]) -> float:
    """Run ``todo`` on the process pool (:func:`schedule`); the first final failure is raised.

    With SPT-CPACE among the runs, the pool's first tasks compile its training and its deploy
    kernels (:func:`~spt_dgpq.learner.cpace.kernels.precompile.precompile`), one per worker.

    Returns:
        The wall seconds of those compile tasks (summed; 0 without them).
    """
    order = schedule(todo)
    by_key = {s.name: s for s in order}

    def on_event(kind: str, task: PoolTask) -> None:
        if kind == "ok" and task.key in by_key:
            on_done(by_key[task.key], task.result)

    tasks = [PoolTask(s.name, run_one, (s,)) for s in order]
    if jobs > 1 and any(s.method == "spt-cpace" for s in order):
        tasks[:0] = [PoolTask(f"compile/spt-cpace/{g}", precompile, (g,)) for g in GROUPS]
    run_tasks(tasks, jobs, max_retries=1, on_event=on_event, fail_fast=True)
    failed = [t for t in tasks if t.status == "failed"]
    if failed:
        raise ConfigError(failed[0].errors[-1])
    return sum(t.seconds or 0.0 for t in tasks if t.key not in by_key)


def _split_finished(
    specs: Sequence[RunSpec],
) -> tuple[list[RunSpec], dict[str, dict[str, Any]], list[str]]:
    """``(to run, rows of the finished runs by name, names of the finished runs)``.

    Raises:
        ConfigError: A run directory holds a run made with other settings.
    """
    todo: list[RunSpec] = []
    results: dict[str, dict[str, Any]] = {}
    skipped: list[str] = []
    for s in specs:
        prev = _finished(s)
        if prev is None:
            todo.append(s)
        else:
            results[s.name] = prev
            skipped.append(s.name)
    return todo, results, skipped


def _write_config(
    out: Path, config: ReproduceConfig, methods: Sequence[str], skipped_methods: list[str]
) -> dict[str, Any]:
    """Write ``OUT/config.json`` (the settings, the methods run and skipped, the versions)."""
    resolved = {
        "command": "reproduce",
        **config.to_dict(),
        "methods_run": list(methods),
        "methods_skipped": skipped_methods,
        "spt_dgpq_version": __version__,
        "versions": package_versions(),
    }
    atomic_write_json(out / "config.json", resolved)
    return resolved


def _train_all(
    out: Path,
    todo: list[RunSpec],
    results: dict[str, dict[str, Any]],
    jobs: int,
    progress: bool | None,
    say: Callable[[str], None],
) -> tuple[list[str], float]:
    """Run ``todo`` under the progress bar, adding each row to ``results``.

    Returns:
        The names trained and the seconds of the compile tasks (:func:`_execute`).

    ``results`` holds the rows of the finished (reused) runs on entry.

    Raises:
        ConfigError: A run failed.
    """
    trained: list[str] = []
    reused = len(results)
    with RunProgress(reused + len(todo), reused, progress, say, "reproduce") as bar:
        if bar.log_lines and reused:
            say(f"reusing {reused} finished run(s) in {out}")

        def on_done(spec: RunSpec, row: dict[str, Any]) -> None:
            results[spec.name] = row
            trained.append(spec.name)
            bar.done(
                spec.name,
                f": success {100 * row['success_rate']:.1f} %, "
                f"trained in {row['train_time_s']:.1f} s",
            )

        compiled = _execute(todo, jobs, on_done)
    return trained, compiled


def _write_tables(
    out: Path,
    config: ReproduceConfig,
    methods: Sequence[str],
    runs: list[dict[str, Any]],
    skipped_methods: list[str],
    precompile_s: float = 0.0,
) -> tuple[dict[str, Any], str, list[Path]]:
    """Write Table II (markdown, CSV) and the figures; ``(summary, table, files written)``."""
    summary = summarize(runs)
    notes = table2_notes(config, methods, runs, skipped_methods, precompile_s)
    table = format_table2(summary, config.benchmarks, methods, notes=notes)
    files = [
        atomic_write_text(out / "table2.md", "# Table II (reproduction)\n\n" + table),
        atomic_write_text(out / "table2.csv", table2_csv(summary, config.benchmarks, methods)),
    ]
    if config.figures:
        files += draw_figures(out, runs, config, methods)
    return summary, table, files


def run_reproduction(
    config: ReproduceConfig,
    out_dir: str | os.PathLike[str],
    progress: bool | None = None,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train, evaluate and tabulate every method on every benchmark and seed.

    Args:
        config: The settings.
        out_dir: Output directory (created; reused for resume).
        progress: Show a tqdm bar over finished runs on stderr; ``None``: a bar when stderr
            is a terminal, otherwise one line per finished run through ``echo``.
        echo: Receives warning and log lines (e.g. the skipped ``dqn`` peer); ``None`` prints
            them to stderr.

    Returns:
        ``out_dir``, ``methods``, ``warnings``, ``runs`` (per-run rows in table order),
        ``summary`` (:func:`~spt_dgpq.studies.reproduce.report.summarize`), ``table_md``,
        ``trained`` and ``skipped`` (run names), ``files`` (written paths) and
        ``wall_time_s``.

    Raises:
        ConfigError: Bad settings, a locked or inconsistent output directory, or ``dqn``
            requested without the ``[peers]`` extra.
    """
    t_start = time.perf_counter()
    say = echo or (lambda m: print(m, file=sys.stderr))
    methods, warns = resolve_methods(config)
    for w in warns:
        say(f"warning: {w}")
    skipped_methods = (
        [m for m in DEFAULT_METHODS if m not in methods] if config.methods is None else []
    )
    out = make_run_dir(out_dir, "reproduce")
    with writer_lock(out, "spt-dgpq reproduce", "--out"):
        todo, results, skipped = _split_finished(make_run_specs(config, out, methods))
        resolved = _write_config(out, config, methods, skipped_methods)
        trained, precompile_s = _train_all(out, todo, results, int(config.jobs), progress, say)
        runs = sorted(results.values(), key=lambda r: _run_key(r, config.benchmarks, methods))
        summary, table, files = _write_tables(
            out, config, methods, runs, skipped_methods, precompile_s
        )
        wall = time.perf_counter() - t_start
        payload = {
            "config": resolved,
            "methods": list(methods),
            "runs": runs,
            "summary": summary,
            "paper": PAPER_TABLE2,
            "trained": sorted(trained),
            "skipped": skipped,
            "wall_time_s": round(wall, 3),
            "precompile_s": round(precompile_s, 3),
        }
        files.append(atomic_write_json(out / "results.json", payload))
    return {
        "out_dir": out,
        "methods": list(methods),
        "warnings": warns,
        "runs": runs,
        "summary": summary,
        "table_md": table,
        "trained": sorted(trained),
        "skipped": skipped,
        "files": files,
        "wall_time_s": wall,
    }
