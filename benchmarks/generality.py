"""Generality suite (issue 11 item 5): every learner on seven reach-avoid tasks vs the optimum.

The three registered benchmarks (``spt_dgpq/DCMotor-v0``, ``spt_dgpq/AircraftPitch-v0``,
``spt_dgpq/InvertedPendulum-v0``, library defaults) and four user-style tasks built only
through the public API, as task files in ``benchmarks/tasks/`` (parameters fixed before any
tuning of the learner and never used for it):

* ``integrator``: 2-D damped double integrator, a ball obstacle between start and target;
* ``dubins``: 3-D nonlinear Dubins car, a user ``Dynamics`` (the class of
  ``examples/tasks/dubins_car.py``, which declares step bounds so the oracle proves optima);
* ``two_masses``: 4-D linear, two coupled masses, the force on the first only;
* ``union_point``: 2-D kinematic point, a ``Union`` target and a ``Union`` obstacle.

Each task is one ``spt-dgpq compare`` (:mod:`spt_dgpq.studies.compare.runner`: the same
``run_experiment`` runs, held-out starts and exact oracle) in ``OUT/<task>/``; the runs and
oracle seeds of all tasks share one process pool of ``--jobs`` workers, task by task in the
order above. Every method is trained with library defaults for ``--steps`` steps on training
seeds ``0 .. --seeds - 1`` and evaluated on ``--starts`` held-out starts per seed (generator
seed ``1_000_000 + seed``: disjoint from every training seed); the oracle solves the same
starts (per-task node budget :data:`TASKS`; a start it cannot prove keeps its best known
reach time as an upper bound, flagged). Re-running the same command resumes: finished runs and
oracle seeds are reused; ``OUT/generality.*`` is rewritten after every finished run, so a
long run can be read while it goes.

Usage::

    .venv/bin/python benchmarks/generality.py --out runs/generality         # 5 x 1000, 40k
    .venv/bin/python benchmarks/generality.py --seeds 2 --jobs 2 --out runs/generality
    .venv/bin/python benchmarks/generality.py --tasks dubins,union_point --methods spt-dgpq,dqn
    .venv/bin/python benchmarks/generality.py --quick                        # CI smoke, < 2 min

Output (``OUT/``): ``generality.md`` (the per-seed table and the per-task summary),
``generality.csv`` (one row per task x method x seed, plus the oracle's), ``generality.json``
(settings, machine, rows, summary, what is unfinished) and ``<task>/`` (the compare
directories: ``compare.md``, ``oracle/seed<k>.csv``, ``runs/<method>/seed<k>/``).

The summary checks each method against the issue's targets on every seed (not the mean):
success >= 99 % of the oracle-feasible starts, collisions <= 0.5 %, mean time / optimum
<= 1.15 (over successes with a proved optimum), and against SB3 DQN of the same seed:
success at least DQN's, mean reach time at most DQN's, training wall time <= 1/5 of DQN's.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._pool import PoolTask
from spt_dgpq.envs import TASK_ENV_ID, load_task
from spt_dgpq.learner.dqn.peer import peers_available
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import claim_dir
from spt_dgpq.studies.compare.runner import (
    CompareConfig,
    ComparePlan,
    compare_methods,
    compare_session,
    execute_tasks,
    finish_compare,
)

__all__ = ["TASKS", "GenTask", "main", "run_generality", "summarize", "targets_table"]

_HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class GenTask:
    """One task of the suite.

    Attributes:
        name: Short name (folder, table).
        kind: What it is, for the table.
        env_id: A registered env id, or ``None`` for a task file.
        task_file: The task file (relative to ``benchmarks/``), or ``None``.
        max_nodes: The oracle's node budget per start (an unproved start keeps its best known
            reach time, an upper bound, flagged in the table).
    """

    name: str
    kind: str
    env_id: str | None = None
    task_file: str | None = None
    max_nodes: int = 1_000_000

    def target(self) -> tuple[str, dict[str, Any]]:
        """The env id and ``gymnasium.make`` kwargs (a task file is loaded and trusted)."""
        if self.task_file is None:
            assert self.env_id is not None
            return self.env_id, {}
        spec = load_task(_HERE / self.task_file)
        return TASK_ENV_ID, spec.env_kwargs()


#: The suite, in run order. Node budgets: the benchmarks and the two masses prove every start
#: well within 1M nodes; the double integrator needs up to ~150k, the Dubins car ~10k; the
#: union point (8 actions, optima ~40 steps) leaves ~20 % of starts unproved even at 200k,
#: so it gets 50k (~1 s per start) and those starts are flagged.
TASKS: tuple[GenTask, ...] = (
    GenTask("aircraft", "benchmark: 3-D linear", env_id="spt_dgpq/AircraftPitch-v0"),
    GenTask("pendulum", "benchmark: 3-D nonlinear", env_id="spt_dgpq/InvertedPendulum-v0"),
    GenTask("dc_motor", "benchmark: 3-D linear", env_id="spt_dgpq/DCMotor-v0"),
    GenTask("two_masses", "user: 4-D linear", task_file="tasks/two_masses.toml"),
    GenTask(
        "dubins",
        "user: 3-D nonlinear Dynamics",
        task_file="tasks/dubins.toml",
        max_nodes=100_000,
    ),
    GenTask("integrator", "user: 2-D linear", task_file="tasks/integrator.toml", max_nodes=200_000),
    GenTask(
        "union_point",
        "user: 2-D, Union sets",
        task_file="tasks/union_point.toml",
        max_nodes=50_000,
    ),
)
_BY_NAME = {t.name: t for t in TASKS}

#: The issue's targets (every seed).
SUCCESS_MIN = 99.0  # % of the oracle-feasible starts
COLLISION_MAX = 0.5  # %
RATIO_MAX = 1.15  # mean time / optimum
TRAIN_FRACTION = 0.2  # of DQN's training wall time (and, load-robust, of its CPU time)
_DQN = "dqn"

QUICK = {"steps": 300, "starts": 6, "seeds": 1, "max_nodes": 3_000}

ROW_COLUMNS = (
    "task",
    "method",
    "label",
    "seed",
    "success_pct",
    "success_feasible_pct",
    "collision_pct",
    "mean_reach_time",
    "time_over_optimum",
    "ratio_episodes",
    "time_over_bound",
    "bound_episodes",
    "train_s",
    "train_cpu_s",
    "starts",
    "successes",
    "collisions",
    "feasible_starts",
    "proved_optima",
    "unproved_optima",
    "infeasible_starts",
    "mean_upper_bound",
)


# ---------------------------------------------------------------------- summary
def _seed_rows(rows: Sequence[dict[str, Any]], task: str, method: str) -> list[dict[str, Any]]:
    return [r for r in rows if r["task"] == task and r["method"] == method]


def _check(ok: bool | None) -> str:
    return "n/a" if ok is None else ("pass" if ok else "FAIL")


def _all(values: Sequence[bool | None]) -> bool | None:
    known = [v for v in values if v is not None]
    return None if not known else all(known)


def _time_vs(t: float | None, td: float | None) -> bool | None:
    """Mean reach time at most DQN's; reaching at all beats never reaching."""
    if t is None or td is None:
        return None if t is None and td is None else td is None
    return t <= td


def _vs_dqn(mine: dict[str, Any], dqn: dict[str, Any] | None) -> dict[str, bool | None]:
    if dqn is None:
        return {
            "success_vs_dqn": None,
            "time_vs_dqn": None,
            "train_vs_dqn": None,
            "train_cpu_vs_dqn": None,
        }
    t, td = mine["mean_reach_time"], dqn["mean_reach_time"]
    cpu, cpu_d = mine.get("train_cpu_s"), dqn.get("train_cpu_s")
    return {
        "success_vs_dqn": mine["success_pct"] >= dqn["success_pct"],
        "time_vs_dqn": _time_vs(t, td),
        "train_vs_dqn": mine["train_s"] <= TRAIN_FRACTION * dqn["train_s"],
        "train_cpu_vs_dqn": None if cpu is None or cpu_d is None else cpu <= TRAIN_FRACTION * cpu_d,
    }


def _seed_checks(r: dict[str, Any], dqn: dict[str, Any] | None) -> dict[str, bool | None]:
    feas, ratio = r["success_feasible_pct"], r["time_over_optimum"]
    return {
        "success": None if feas is None else feas >= SUCCESS_MIN,
        "collision": r["collision_pct"] <= COLLISION_MAX,
        "ratio": None if ratio is None else ratio <= RATIO_MAX,
        **_vs_dqn(r, dqn),
    }


def summarize(rows: Sequence[dict[str, Any]], seeds: int) -> list[dict[str, Any]]:
    """Per task and method: the worst seed and pass/fail against the targets on every seed.

    Args:
        rows: The per-seed rows (:data:`ROW_COLUMNS`; the oracle's are skipped).
        seeds: Seeds asked for (a method with fewer finished seeds is ``complete: False``).

    Returns:
        One dict per (task, method) with ``worst_seed`` (lowest success % of feasible starts),
        its figures, the worst collision % and time / optimum over seeds, and the checks
        (``True`` / ``False``, ``None`` where not applicable, e.g. DQN against itself).
    """
    out = []
    pairs = list(dict.fromkeys((r["task"], r["method"]) for r in rows if r["method"] != "optimum"))
    for task, method in pairs:
        mine = _seed_rows(rows, task, method)
        dqn = {r["seed"]: r for r in _seed_rows(rows, task, _DQN)} if method != _DQN else {}
        checks = [_seed_checks(r, dqn.get(r["seed"])) for r in mine]
        worst = min(mine, key=lambda r: (r["success_feasible_pct"] or 0.0, -r["collision_pct"]))
        ratios = [r["time_over_optimum"] for r in mine if r["time_over_optimum"] is not None]
        summary = {
            "task": task,
            "method": method,
            "label": mine[0]["label"],
            "seeds_done": len(mine),
            "complete": len(mine) >= seeds,
            "worst_seed": worst["seed"],
            "worst_success_feasible_pct": worst["success_feasible_pct"],
            "worst_collision_pct": max(r["collision_pct"] for r in mine),
            "worst_time_over_optimum": max(ratios) if ratios else None,
            "max_train_s": max(r["train_s"] for r in mine),
        }
        for key in checks[0]:
            summary[key] = _all([c[key] for c in checks])
        if method == _DQN:
            for key in ("success_vs_dqn", "time_vs_dqn", "train_vs_dqn", "train_cpu_vs_dqn"):
                summary[key] = None
        out.append(summary)
    return out


def _fmt(v: Any, nd: int) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def _optimum_line(r: dict[str, Any]) -> str:
    n, proved = r["starts"], r["proved_optima"]
    bound = "-"
    if r["unproved_optima"]:
        ub = _fmt(r["mean_upper_bound"], 2)
        bound = f"{r['unproved_optima']} unproved: best known mean {ub} (upper bound)"
    return (
        f"| {r['task']} | exact optimum | {r['seed']} | proved {proved}/{n} | "
        f"{_fmt(r['success_feasible_pct'], 1)} | - | {_fmt(r['mean_reach_time'], 2)} | "
        f"1 ({proved}) | {bound} | oracle {_fmt(r['train_s'], 1)} | - |"
    )


def _method_line(r: dict[str, Any]) -> str:
    bound = "-"
    if r["bound_episodes"]:
        bound = f"{_fmt(r['time_over_bound'], 3)} ({r['bound_episodes']})"
    return (
        f"| {r['task']} | {r['label']} | {r['seed']} | {_fmt(r['success_pct'], 1)} | "
        f"{_fmt(r['success_feasible_pct'], 1)} | {_fmt(r['collision_pct'], 1)} | "
        f"{_fmt(r['mean_reach_time'], 2)} | {_fmt(r['time_over_optimum'], 3)} "
        f"({r['ratio_episodes']}) | {bound} | {_fmt(r['train_s'], 1)} | "
        f"{_fmt(r.get('train_cpu_s'), 1)} |"
    )


def rows_table(rows: Sequence[dict[str, Any]]) -> str:
    """The per-seed Markdown table (methods, then the oracle's row, per task).

    ``time / optimum (n)``: mean over the ``n`` successful episodes with a proved optimum;
    ``time / bound``: over successes on unproved starts, against the best known reach time
    (an upper bound on the optimum, so the ratio may be optimistic or below 1; flagged).
    """
    lines = [
        "| task | method | seed | success % | success % of feasible | collision % | "
        "mean reach time | time / optimum (n) | time / bound (n, unproved) | train s | "
        "train CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [_optimum_line(r) if r["method"] == "optimum" else _method_line(r) for r in rows]
    return "\n".join(lines) + "\n"


def targets_table(summary: Sequence[dict[str, Any]]) -> str:
    """The per-task summary: the worst seed and pass/fail against each target."""
    lines = [
        "| task | method | seeds | worst seed: success % of feasible | max collision % | "
        "max time / optimum | max train s | success >= 99 | collision <= 0.5 | "
        "time/opt <= 1.15 | success >= DQN | time <= DQN | train <= DQN/5 | "
        "train CPU <= DQN/5 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        seeds = f"{s['seeds_done']}" + ("" if s["complete"] else " (incomplete)")
        lines.append(
            f"| {s['task']} | {s['label']} | {seeds} | "
            f"{_fmt(s['worst_success_feasible_pct'], 1)} (seed {s['worst_seed']}) | "
            f"{_fmt(s['worst_collision_pct'], 1)} | {_fmt(s['worst_time_over_optimum'], 3)} | "
            f"{_fmt(s['max_train_s'], 1)} | {_check(s['success'])} | {_check(s['collision'])} | "
            f"{_check(s['ratio'])} | {_check(s['success_vs_dqn'])} | {_check(s['time_vs_dqn'])} | "
            f"{_check(s['train_vs_dqn'])} | {_check(s['train_cpu_vs_dqn'])} |"
        )
    return "\n".join(lines) + "\n"


def _csv(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(ROW_COLUMNS)
    for r in rows:
        w.writerow(["" if r.get(c) is None else r[c] for c in ROW_COLUMNS])
    return buf.getvalue()


# ---------------------------------------------------------------------- running
def _git(*args: str) -> str | None:
    try:
        res = subprocess.run(
            ["git", *args], cwd=_HERE, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip()


def machine() -> dict[str, Any]:
    """Where it ran: host, CPU count, load average, Python, time (UTC), git revision."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    dirty = _git("status", "--porcelain", "--", "src")
    return {
        "git_head": _git("rev-parse", "--short", "HEAD"),
        "src_modified_files": None if dirty is None else len(dirty.splitlines()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_avg": None if load is None else [round(x, 2) for x in load],
        "utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


@dataclass
class _Suite:
    """The open compare plans of a run and the writer of the suite's files."""

    out: Path
    settings: dict[str, Any]
    plans: dict[str, ComparePlan]
    say: Callable[[str], None]
    started: float
    machine_start: dict[str, Any]

    def rows(self) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        for name, plan in self.plans.items():
            rows += [{"task": name, **r} for r in plan.seed_rows()]
        return rows

    def status(self) -> dict[str, Any]:
        done: list[str] = []
        pending: list[str] = []
        for name, plan in self.plans.items():
            for r in plan.runs:
                (done if r.name in plan.metrics else pending).append(f"{name}/{r.name}")
            for k in range(plan.cfg.seed, plan.cfg.seed + plan.cfg.seeds):
                key = f"{name}/oracle/seed{k}"
                (done if k in plan.oracles else pending).append(key)
        return {"done": len(done), "pending": pending}

    def write(self, failed: Sequence[str] = ()) -> dict[str, Any]:
        rows = self.rows()
        summary = summarize(rows, self.settings["seeds"])
        status = self.status()
        head = (
            f"# Generality suite (issue 11)\n\n"
            f"steps {self.settings['steps']}, seeds {self.settings['seeds']}, starts "
            f"{self.settings['starts']} per seed; {status['done']} of "
            f"{status['done'] + len(status['pending'])} runs / oracle seeds finished; "
            f"wall {time.perf_counter() - self.started:.0f} s; machine "
            f"{self.machine_start['cpus']} CPUs, load {self.machine_start['load_avg']} at start\n\n"
        )
        md = (
            head
            + "## Per seed\n\n"
            + rows_table(rows)
            + "\n## Targets\n\n"
            + targets_table(summary)
        )
        if failed:
            md += "\n" + "\n".join(f"* failed: {f}" for f in failed) + "\n"
        atomic_write_text(self.out / "generality.md", md)
        atomic_write_text(self.out / "generality.csv", _csv(rows))
        atomic_write_json(
            self.out / "generality.json",
            {
                "settings": self.settings,
                "machine_start": self.machine_start,
                "machine_now": machine(),
                "rows": rows,
                "summary": summary,
                "status": {**status, "failed": list(failed)},
                "wall_s": time.perf_counter() - self.started,
            },
        )
        return {"rows": rows, "summary": summary, "table_md": md, "status": status}


def _configs(args: argparse.Namespace, tasks: Sequence[GenTask]) -> dict[str, CompareConfig]:
    out = {}
    for t in tasks:
        env_id, kwargs = t.target()
        out[t.name] = CompareConfig(
            env_id=env_id,
            env_kwargs=kwargs,
            label=t.name,
            steps=args.steps,
            seeds=args.seeds,
            seed=0,
            starts=args.starts,
            jobs=args.jobs,
            max_nodes=min(t.max_nodes, args.max_nodes) if args.max_nodes else t.max_nodes,
            methods=tuple(args.methods),
            figures=False,
        )
    return out


def _ordered(plans: dict[str, ComparePlan]) -> list[PoolTask]:
    """All pool tasks, task by task; within a task the oracle seeds first (the longest)."""
    tasks = []
    for name, plan in plans.items():
        mine = sorted(plan.tasks, key=lambda t: not t.key.startswith("oracle/"))
        tasks += [PoolTask(f"{name}:{t.key}", t.fn, t.args) for t in mine]
    return tasks


def run_generality(
    args: argparse.Namespace, echo: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run the suite with parsed arguments (see :func:`main`); returns the written result."""
    say = echo or (lambda m: print(m, file=sys.stderr, flush=True))
    tasks = [_BY_NAME[n] for n in args.tasks]
    out = claim_dir(args.out, "--out")
    settings = {
        "steps": args.steps,
        "seeds": args.seeds,
        "starts": args.starts,
        "jobs": args.jobs,
        "tasks": list(args.tasks),
        "methods": list(args.methods),
        "max_nodes": {t.name: t.max_nodes for t in tasks},
        "quick": bool(args.quick),
        "command": " ".join(["python", "benchmarks/generality.py", *args.argv]),
    }
    t0 = time.perf_counter()
    configs = _configs(args, tasks)
    with ExitStack() as stack:
        stack.enter_context(writer_lock(out, "benchmarks/generality.py", "--out"))
        plans = {
            name: stack.enter_context(compare_session(cfg, out / name, say))
            for name, cfg in configs.items()
        }
        suite = _Suite(out, settings, plans, say, t0, machine())
        pool = _ordered(plans)
        total, count = len(pool), 0
        say(f"generality: {total} task(s) to run on {args.jobs} job(s) into {out}")
        suite.write()

        def on_done(task: PoolTask) -> None:
            nonlocal count
            count += 1
            name, key = task.key.split(":", 1)
            plan = plans[name]
            plan.record(key, task.result)
            say(f"[{count}/{total}] {task.key} done ({task.seconds or 0.0:.1f} s)")
            if plan.done:
                finish_compare(plan, say)
            suite.write()

        failed = execute_tasks(pool, args.jobs, on_done, fail_fast=False)
        for plan in plans.values():  # everything reused: tables of the tasks still written
            if plan.done and not plan.tasks:
                finish_compare(plan, say)
        errors = [f"{t.key}: {t.errors[-1] if t.errors else 'not run'}" for t in failed]
        result = suite.write(errors)
    result["failed"] = errors
    result["ran"] = total
    result["out"] = out
    return result


def _split(text: str | None, allowed: Sequence[str], what: str) -> list[str] | None:
    if text is None:
        return None
    items = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in items if s not in allowed]
    if bad or not items:
        raise SystemExit(f"--{what}: unknown {bad or 'empty'}; choose from {', '.join(allowed)}")
    return items


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (``--quick`` replaces steps, starts, seeds and caps the node budget)."""
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--steps", type=int, default=40_000, help="Training steps per run.")
    p.add_argument("--seeds", type=int, default=5, help="Training seeds 0 .. N-1.")
    p.add_argument("--starts", type=int, default=1000, help="Held-out starts per seed.")
    p.add_argument("--jobs", type=int, default=2, help="Worker processes.")
    p.add_argument("--out", default=None, help="Output directory (re-running resumes).")
    p.add_argument("--tasks", default=None, help=f"Subset of {','.join(_BY_NAME)}.")
    keys = [m.key for m in compare_methods()]
    p.add_argument("--methods", default=None, help=f"Subset of {','.join(keys)} [all].")
    p.add_argument("--max-nodes", type=int, default=0, help="Cap on every task's node budget.")
    p.add_argument("--quick", action="store_true", help="CI-sized smoke run (all tasks).")
    argv = list(sys.argv[1:] if argv is None else argv)
    args = p.parse_args(argv)
    args.argv = argv
    args.tasks = _split(args.tasks, list(_BY_NAME), "tasks") or list(_BY_NAME)
    default_methods = [m.key for m in compare_methods() if not m.needs_peers or peers_available()]
    args.methods = _split(args.methods, keys, "methods") or default_methods
    if args.quick:
        for key, value in QUICK.items():
            setattr(args, key, value)
    if args.out is None:
        args.out = "runs/generality_quick" if args.quick else "runs/generality"
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the suite and print the tables; exit status 1 if a run failed."""
    args = parse_args(argv)
    try:
        res = run_generality(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(res["table_md"])
    print(f"wrote {res['out'] / 'generality.md'}, generality.csv and generality.json")
    return 1 if res["failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
