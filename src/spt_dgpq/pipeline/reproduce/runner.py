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
from typing import Any

from tqdm.auto import tqdm

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._pool import PoolTask, run_tasks
from spt_dgpq._version import __version__
from spt_dgpq.pipeline.experiment import check_same_experiment, is_finished, run_experiment
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.reproduce.config import (
    ReproduceConfig,
    RunSpec,
    make_run_specs,
    resolve_methods,
)
from spt_dgpq.pipeline.reproduce.figures import draw_figures
from spt_dgpq.pipeline.reproduce.paper import DEFAULT_METHODS, METHODS, PAPER_TABLE2
from spt_dgpq.pipeline.reproduce.report import (
    format_table2,
    summarize,
    table2_csv,
    table2_notes,
)
from spt_dgpq.pipeline.rundir import make_run_dir, package_versions, read_metrics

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


class _Progress:
    """A tqdm bar over runs, or one log line per finished run when not on a terminal."""

    def __init__(
        self, total: int, done: int, progress: bool | None, say: Callable[[str], None]
    ) -> None:
        tty = sys.stderr.isatty()
        self.log_lines = progress is None and not tty
        self.say = say
        self.total = total
        self.count = done
        self.bar = tqdm(
            total=total,
            initial=done,
            desc="reproduce",
            unit="run",
            disable=not (tty if progress is None else progress),
            file=sys.stderr,
        )

    def done(self, name: str, row: dict[str, Any]) -> None:
        self.count += 1
        self.bar.set_postfix_str(name, refresh=False)
        self.bar.update(1)
        if self.log_lines:
            self.say(
                f"[{self.count}/{self.total}] {name}: success "
                f"{100 * row['success_rate']:.1f} %, trained in {row['train_time_s']:.1f} s"
            )


def _execute(todo: list[RunSpec], jobs: int, on_done: Callable[[RunSpec, Any], None]) -> None:
    """Run ``todo`` on the process pool (largest first); the first final failure is raised."""
    order = sorted(
        todo, key=lambda s: -_COST.get(s.method, 1.0) * _BENCH_COST.get(s.benchmark, 1.0)
    )
    by_key = {s.name: s for s in order}

    def on_event(kind: str, task: PoolTask) -> None:
        if kind == "ok":
            on_done(by_key[task.key], task.result)

    tasks = [PoolTask(s.name, run_one, (s,)) for s in order]
    run_tasks(tasks, jobs, max_retries=1, on_event=on_event, fail_fast=True)
    failed = [t for t in tasks if t.status == "failed"]
    if failed:
        raise ConfigError(failed[0].errors[-1])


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
        ``summary`` (:func:`~spt_dgpq.pipeline.reproduce.report.summarize`), ``table_md``,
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
    results: dict[str, dict[str, Any]] = {}
    trained: list[str] = []
    skipped: list[str] = []
    with writer_lock(out, "spt-dgpq reproduce", "out"):
        specs = make_run_specs(config, out, methods)
        todo = []
        for s in specs:
            prev = _finished(s)
            if prev is None:
                todo.append(s)
            else:
                results[s.name] = prev
                skipped.append(s.name)
        resolved = {
            "command": "reproduce",
            **config.to_dict(),
            "methods_run": list(methods),
            "methods_skipped": skipped_methods,
            "spt_dgpq_version": __version__,
            "versions": package_versions(),
        }
        atomic_write_json(out / "config.json", resolved)
        bar = _Progress(len(specs), len(skipped), progress, say)
        if bar.log_lines and skipped:
            say(f"reusing {len(skipped)} finished run(s) in {out}")

        def on_done(spec: RunSpec, row: dict[str, Any]) -> None:
            results[spec.name] = row
            trained.append(spec.name)
            bar.done(spec.name, row)

        try:
            _execute(todo, int(config.jobs), on_done)
        finally:
            bar.bar.close()
        runs = sorted(results.values(), key=lambda r: _run_key(r, config.benchmarks, methods))
        summary = summarize(runs)
        notes = table2_notes(config, methods, runs, skipped_methods)
        table = format_table2(summary, config.benchmarks, methods, notes=notes)
        files = [
            atomic_write_text(out / "table2.md", "# Table II (reproduction)\n\n" + table),
            atomic_write_text(out / "table2.csv", table2_csv(summary, config.benchmarks, methods)),
        ]
        if config.figures:
            files += draw_figures(out, runs, config, methods)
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
