"""``spt-dgpq compare``: the library's learners against each other and the exact optimum.

For one task (a task file or a registered env id), every method of :func:`compare_methods` (the
library's default learner SPT-CPACE first, then SPT-DGPQ, the paper's DGPQ and SB3 DQN) is
trained with library defaults for ``steps`` steps on each of ``seeds`` training seeds and
evaluated on that seed's held-out starts (:func:`~spt_dgpq.pipeline.rundir.held_out_starts`, seed
``1_000_000 + k``); the exact oracle (:mod:`spt_dgpq.oracle`) solves the same starts.
One table (markdown + CSV) gives per seed and as a mean over seeds: success %, collision %,
mean reach time over successful episodes, time / optimum (the mean of ``t / t*`` over the
successful episodes whose optimum ``t*`` is proved) and the training wall seconds. The
"exact optimum" row gives the share of starts with a proved optimum, the mean optimum and the
oracle's wall seconds.

Every run is one :func:`~spt_dgpq.pipeline.experiment.run_experiment` in
``OUT/runs/<method>/seed<k>/``; every oracle result is cached in ``OUT/oracle/seed<k>.csv``.
All of it runs on the process pool (:func:`spt_dgpq._pool.run_tasks`) under a progress bar.
Re-running the same command reuses everything finished (resumable like ``reproduce``); the
same directory with other settings is an error naming the difference. The methods, the
settings and the runs they expand to are in :mod:`spt_dgpq.studies.compare.config` (their
names are importable from here too).

Output::

    OUT/
      compare.md, compare.csv   the table
      results.json              settings, every row, the oracle summaries
      config.json               the settings (+ package versions)
      oracle/seed<k>.csv|json   exact optima of the held-out starts of seed k
      runs/<method>/seed<k>/    one run directory per method and seed
      figures/                  state-space pictures (spt_dgpq.analysis.taskplots, when present)
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._pool import PoolTask, run_tasks
from spt_dgpq._version import __version__
from spt_dgpq.analysis.evaluation import read_records
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.registry import LearnerSpec, ensure_registered, learner_spec, plugin_learners
from spt_dgpq.oracle import min_reach_times
from spt_dgpq.pipeline.experiment import check_same_experiment, is_finished, run_experiment
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import (
    EPISODES_FILE,
    MODEL_FILE,
    TRAJECTORIES_FILE,
    eval_seed,
    held_out_starts,
    make_run_dir,
    package_versions,
    read_json_object,
    read_metrics,
)
from spt_dgpq.studies.compare.certified import certify_runs
from spt_dgpq.studies.compare.config import (
    CompareConfig,
    CompareMethod,
    CompareRun,
    compare_methods,
    default_methods,
    experiment,
    make_runs,
    resolve_methods,
)
from spt_dgpq.studies.compare.oracle import cached_oracle, oracle_one
from spt_dgpq.studies.compare.table import (
    COLUMNS,
    OPTIMUM,
    compare_table,
    csv_table,
    mean_row,
    optimum_row,
    run_row,
)
from spt_dgpq.studies.progress import RunProgress

__all__ = [
    "COLUMNS",
    "CompareConfig",
    "CompareMethod",
    "ComparePlan",
    "CompareRun",
    "compare_methods",
    "compare_session",
    "compare_table",
    "default_methods",
    "execute_tasks",
    "experiment",
    "finish_compare",
    "make_runs",
    "resolve_methods",
    "run_compare",
]


# ---------------------------------------------------------------------- workers (spawned)
def train_one(run: CompareRun, plugins: tuple[LearnerSpec, ...] = ()) -> dict[str, Any]:
    """Train and evaluate one run (a pool task); returns its ``metrics.json``.

    ``plugins``: learners registered in the parent besides the package's own
    (:func:`~spt_dgpq.learner.registry.plugin_learners`), registered here first.
    """
    ensure_registered(plugins)
    return run_experiment(run.config, run.run_dir, command="compare", dir_field="--out")


# ---------------------------------------------------------------------- notes
def _notes(cfg: CompareConfig, oracles: dict[int, dict[str, Any]], warns: list[str]) -> list[str]:
    proved = sum(o["summary"]["proved"] for o in oracles.values())
    unproved = sum(o["summary"]["unproved"] for o in oracles.values())
    approx = sum(o["summary"].get("approximate", 0) for o in oracles.values())
    infeasible = sum(o["summary"]["infeasible"] for o in oracles.values())
    seconds = "" if cfg.oracle_seconds is None else f", {cfg.oracle_seconds:g} s"
    grid = (
        f", {approx} approximate (the grid solver's upper bound and value, not proved)"
        if approx
        else ""
    )
    total = cfg.starts * cfg.seeds
    last = cfg.seed + cfg.seeds - 1
    return [
        f"{cfg.label}: {cfg.seeds} training seed(s) ({cfg.seed}..{last}) x {cfg.steps} steps; "
        f"{cfg.starts} held-out starts per seed (generator seed 1_000_000 + seed), the same "
        "for every method and the oracle",
        "success / collision %: of the held-out episodes; mean reach time: over successful "
        "episodes (steps); time / optimum: mean of t / t* over successful episodes whose "
        "optimum t* is proved",
        f"exact optimum: {proved} of {total} starts proved, {unproved} unproved (node budget "
        f"{cfg.max_nodes}{seconds} per start){grid}, {infeasible} proved infeasible within T; "
        "its success % is the share of starts with a proved optimum and its 'train s' the "
        "oracle's wall time",
        *(
            [
                "learner settings (--set, to every method whose learner has the field): "
                + ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(cfg.learner.items()))
            ]
            if cfg.learner
            else []
        ),
        *warns,
    ]


# ---------------------------------------------------------------------- figures hook
_FIGURE_STARTS = 20  # held-out starts drawn (= the trajectories each run records)
_GAP_MAP_NODES = 20_000  # oracle budget per gap-map cell (unproved cells are shown as such)


def _draw_figures(
    out: Path, cfg: CompareConfig, methods: Sequence[CompareMethod], say: Callable[[str], None]
) -> list[Path]:
    """The state-space pictures of the first seed, or nothing when the drawing is missing."""
    # ------------------------------------------------------------------------------------
    # PICTURES (issue 12, item 3): the task's state-space projection with the sets, greedy
    # trajectories coloured by outcome per method, exact optimal vs learned trajectories and,
    # for a 2-D task, the map of learned minus optimal reach time over a grid of starts.
    # Drawn by spt_dgpq.analysis.taskplots.draw_compare_figures (another engineer's module);
    # skipped while it does not exist.
    # ------------------------------------------------------------------------------------
    if not cfg.figures or importlib.util.find_spec("spt_dgpq.analysis.taskplots") is None:
        return []
    module = importlib.import_module("spt_dgpq.analysis.taskplots")
    draw = getattr(module, "draw_compare_figures", None)
    if draw is None:
        return []
    env = make_env(cfg.env_id, "spt", cfg.env_kwargs)
    try:
        inner = env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        starts = held_out_starts(inner.task, eval_seed(cfg.seed), cfg.starts)
        starts = starts[: min(cfg.starts, _FIGURE_STARTS)]
        shown: dict[str, Any] = {}
        main = next((m for m in methods if learner_spec(m.algo).cls is not None), None)
        for m in methods:
            d = out / "runs" / m.key / f"seed{cfg.seed}"
            if m is main:  # the first learner run (SPT-CPACE by default) also gets a gap map
                cls = learner_spec(m.algo).cls
                assert cls is not None
                shown[m.label] = cls.load(d / MODEL_FILE, env=env)
                continue
            data = read_json_object(d / TRAJECTORIES_FILE)
            if data is not None and len(data.get("trajectories", [])) == len(starts):
                shown[m.label] = data["trajectories"]
        optimal = min_reach_times(
            inner, starts[:4], max_nodes=cfg.max_nodes, max_seconds=cfg.oracle_seconds
        )
        written = draw(
            env,
            starts,
            shown,
            optimal,
            out / "figures",
            jobs=cfg.jobs,
            max_nodes=_GAP_MAP_NODES,  # per grid cell: a picture, not a proof
            title=cfg.label,
        )
    except ConfigError as exc:
        say(f"note: figures skipped ({exc})")
        return []
    finally:
        env.close()
    return [Path(p) for p in written or []]


# ---------------------------------------------------------------------- running
def _finished(run: CompareRun) -> dict[str, Any] | None:
    check_same_experiment(run.run_dir, run.config, "--out", "use another --out")
    if not is_finished(run.run_dir, run.config):
        return None
    return read_metrics(run.run_dir)


def _pool_tasks(
    cfg: CompareConfig,
    out: Path,
    runs: Sequence[CompareRun],
    metrics: dict[str, dict[str, Any]],
    oracles: dict[int, dict[str, Any]],
) -> list[PoolTask]:
    plugins = plugin_learners()
    tasks = [PoolTask(r.name, train_one, (r, plugins)) for r in runs if r.name not in metrics]
    seeds = range(cfg.seed, cfg.seed + cfg.seeds)
    tasks += [
        PoolTask(f"oracle/seed{k}", oracle_one, (cfg, k, out)) for k in seeds if k not in oracles
    ]
    return tasks


@dataclass
class ComparePlan:
    """A comparison being run: its settings, directory and what is done or still to do.

    Made by :func:`compare_session`; :meth:`record` stores the result of one of
    :attr:`tasks`, :meth:`rows` tabulates what is done so far, :func:`finish_compare` writes
    the tables. A caller may run the tasks of several plans on one process pool (the
    generality suite does).

    Attributes:
        cfg: The settings.
        out: The output directory (locked while the session is open).
        methods: The methods run.
        warnings: Notes on skipped methods.
        runs: Every (method, seed) run.
        metrics: ``metrics.json`` of every finished run, by :attr:`CompareRun.name`.
        oracles: The oracle result (``rows``, ``summary``) of every finished seed.
        reused: Names of the runs and oracle seeds that were already done.
        tasks: The pool tasks still to run (keys ``<method>/seed<k>``, ``oracle/seed<k>``).
        started: ``time.perf_counter()`` at the start.
    """

    cfg: CompareConfig
    out: Path
    methods: list[CompareMethod]
    warnings: list[str]
    runs: list[CompareRun]
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    oracles: dict[int, dict[str, Any]] = field(default_factory=dict)
    reused: list[str] = field(default_factory=list)
    tasks: list[PoolTask] = field(default_factory=list)
    started: float = 0.0
    _rows: dict[str, dict[str, Any]] = field(default_factory=dict, repr=False)

    def record(self, key: str, result: dict[str, Any]) -> None:
        """Store the result of the pool task ``key`` (one of :attr:`tasks`)."""
        if key.startswith("oracle/seed"):
            self.oracles[int(key.removeprefix("oracle/seed"))] = result
        else:
            self.metrics[key] = result

    @property
    def done(self) -> bool:
        """Every run and every oracle seed has a result."""
        return len(self.metrics) == len(self.runs) and len(self.oracles) == self.cfg.seeds

    def seed_rows(self) -> list[dict[str, Any]]:
        """Per-seed rows of every finished (method, seed) whose seed's oracle is done.

        Methods in table order, then the optimum rows of the finished oracle seeds; no mean
        rows. The rows are computed once per run (the records are read from disk).
        """
        out: list[dict[str, Any]] = []
        by_key = {m.key: m for m in self.methods}
        for r in self.runs:
            if r.name not in self.metrics or r.seed not in self.oracles:
                continue
            if r.name not in self._rows:
                records = read_records(r.run_dir / EPISODES_FILE)
                oracle = self.oracles[r.seed]["rows"]
                self._rows[r.name] = run_row(
                    by_key[r.method], r.seed, self.metrics[r.name], records, oracle
                )
            out.append(self._rows[r.name])
        return out + [optimum_row(k, self.oracles[k]) for k in sorted(self.oracles)]

    def rows(self) -> list[dict[str, Any]]:
        """The table rows (per seed and mean, methods then the optimum); needs :attr:`done`."""
        per_seed = self.seed_rows()
        rows: list[dict[str, Any]] = []
        for key in [m.key for m in self.methods] + [OPTIMUM]:
            mine = [r for r in per_seed if r["method"] == key]
            rows += [*mine, mean_row(mine)] if mine else []
        return rows


def _open_plan(
    cfg: CompareConfig, out: Path, methods: list[CompareMethod], warns: list[str]
) -> ComparePlan:
    plan = ComparePlan(cfg, out, methods, warns, make_runs(cfg, out, methods))
    plan.started = time.perf_counter()
    for r in plan.runs:
        done = _finished(r)
        if done is not None:
            plan.metrics[r.name] = done
    for k in range(cfg.seed, cfg.seed + cfg.seeds):
        hit = cached_oracle(cfg, k, out)
        if hit is not None:
            plan.oracles[k] = hit
    plan.reused = sorted(plan.metrics) + [f"oracle/seed{k}" for k in sorted(plan.oracles)]
    atomic_write_json(
        out / "config.json",
        {
            "command": "compare",
            **cfg.to_dict(),
            "methods_run": [m.key for m in methods],
            "spt_dgpq_version": __version__,
            "versions": package_versions(),
        },
    )
    plan.tasks = _pool_tasks(cfg, out, plan.runs, plan.metrics, plan.oracles)
    return plan


@contextmanager
def compare_session(
    cfg: CompareConfig,
    out_dir: str | os.PathLike[str] | None = None,
    echo: Callable[[str], None] | None = None,
) -> Iterator[ComparePlan]:
    """Validate, claim and lock the output directory, and plan what is left to run.

    Every method's settings are validated before any directory is made. Inside the ``with``
    block the directory is locked; finished runs and oracle seeds are already in the plan.

    Args:
        cfg: The settings.
        out_dir: Output directory (``None``: ``runs/compare__<label>``).
        echo: Receives notes (``None``: stderr).

    Yields:
        The :class:`ComparePlan`.

    Raises:
        ConfigError: Bad settings, a locked or inconsistent output directory.
    """
    say = echo or (lambda m: print(m, file=sys.stderr))
    methods, warns = resolve_methods(cfg)
    for m in methods:  # bad env or learner settings fail here, before any directory is made
        experiment(cfg, m, cfg.seed).validate()
    for w in warns:
        say(f"note: {w}")
    out = make_run_dir(
        out_dir if out_dir is not None else Path("runs") / f"compare__{cfg.label}", "compare"
    )
    with writer_lock(out, "spt-dgpq compare", "--out"):
        yield _open_plan(cfg, out, methods, warns)


def execute_tasks(
    tasks: list[PoolTask],
    jobs: int,
    on_done: Callable[[PoolTask], None],
    fail_fast: bool = True,
) -> list[PoolTask]:
    """Run pool tasks; ``on_done`` gets each finished one (in this process).

    Returns:
        The failed tasks (empty when all succeeded, or with ``fail_fast`` the first one).
    """

    def on_event(kind: str, task: PoolTask) -> None:
        if kind == "ok":
            on_done(task)

    run_tasks(tasks, jobs, max_retries=1, on_event=on_event, fail_fast=fail_fast)
    return [t for t in tasks if t.status == "failed"]


def finish_compare(plan: ComparePlan, echo: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Write the table, CSV, figures and ``results.json`` of a :attr:`~ComparePlan.done` plan.

    Returns:
        As :func:`run_compare`.
    """
    say = echo or (lambda m: print(m, file=sys.stderr))
    cfg, out = plan.cfg, plan.out
    rows = plan.rows()
    table = compare_table(rows, _notes(cfg, plan.oracles, plan.warnings))
    title = f"# spt-dgpq compare: {cfg.label}\n\n"
    files = [
        atomic_write_text(out / "compare.md", title + table),
        atomic_write_text(out / "compare.csv", csv_table(rows)),
    ]
    files += _draw_figures(out, cfg, plan.methods, say)
    wall = time.perf_counter() - plan.started
    summaries = {str(k): o["summary"] for k, o in sorted(plan.oracles.items())}
    files.append(
        atomic_write_json(
            out / "results.json",
            {"config": cfg.to_dict(), "rows": rows, "oracle": summaries, "wall_time_s": wall},
        )
    )
    return {
        "out_dir": out,
        "rows": rows,
        "table_md": table,
        "warnings": plan.warnings,
        "trained": sorted(t.key for t in plan.tasks),
        "reused": plan.reused,
        "files": files,
        "wall_time_s": wall,
    }


def run_compare(
    cfg: CompareConfig,
    out_dir: str | os.PathLike[str] | None = None,
    progress: bool | None = None,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train and evaluate every method on every seed, solve the starts exactly, tabulate.

    Args:
        cfg: The settings.
        out_dir: Output directory (``None``: ``runs/compare__<label>``); re-running the same
            settings into it reuses every finished run and oracle result.
        progress: A tqdm bar over the runs on stderr; ``None``: a bar on a terminal,
            otherwise one line per finished run through ``echo``.
        echo: Receives notes and log lines (``None``: stderr).

    Returns:
        ``out_dir``, ``rows`` (per seed and mean, methods then the optimum), ``table_md``,
        ``warnings``, ``trained`` and ``reused`` (task names), ``files`` and ``wall_time_s``;
        with ``cfg.certify``, also ``certificate_rows`` and ``certificate_md``.

    Raises:
        ConfigError: Bad settings, a locked or inconsistent output directory, a failed run.
    """
    say = echo or (lambda m: print(m, file=sys.stderr))
    with compare_session(cfg, out_dir, say) as plan:
        total, done = len(plan.reused) + len(plan.tasks), len(plan.reused)
        with RunProgress(total, done, progress, say, "compare") as bar:

            def on_done(task: PoolTask) -> None:
                plan.record(task.key, task.result)
                bar.done(task.key, f" done ({task.seconds or 0.0:.1f} s)")

            failed = execute_tasks(plan.tasks, cfg.jobs, on_done)
        if failed:
            raise ConfigError(f"{failed[0].key}: {failed[0].errors[-1]}")
        res = finish_compare(plan, say)
        if cfg.certify:
            rows, table, files = certify_runs(cfg, plan.out, plan.runs, say)
            res.update(certificate_rows=rows, certificate_md=table)
            res["files"] += files
        return res
