"""``--task FILE`` for the commands, and the task commands ``oracle`` and ``compare``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import click

from spt_dgpq._errors import ConfigError
from spt_dgpq.cli._app import main, parse_env_kwargs, parse_overrides, split_list
from spt_dgpq.envs.factory import DEFAULT_ENV, make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.envs.taskfile import (
    TASK_ENV_ID,
    TaskSpec,
    check_recorded_task,
    load_task,
    recorded_task,
    require_task_file,
)
from spt_dgpq.oracle.api import check_start_count
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.rundir import eval_seed
from spt_dgpq.studies.compare.config import (
    DEFAULT_ORACLE_SECONDS,
    CompareConfig,
    compare_methods,
    default_methods,
)
from spt_dgpq.studies.compare.runner import run_compare
from spt_dgpq.studies.oracle_run import DEFAULT_MAX_NODES, run_oracle, summary_line

__all__ = ["Target", "compare", "oracle", "resolve_target", "task_option", "use_task_file"]

F = TypeVar("F", bound=Callable[..., Any])


def task_option(f: F) -> F:
    """The ``--task FILE`` option (a task file; exclusive with ``--env``)."""
    return click.option(
        "--task",
        "task_file",
        type=click.Path(dir_okay=False, path_type=Path),
        default=None,
        metavar="FILE",
        help="A task file (TOML, see docs/tasks.md) instead of --env.",
    )(f)


@dataclass(frozen=True)
class Target:
    """What a command runs on: an env id and its kwargs (a task file: Task-v0 + the task)."""

    env_id: str
    env_kwargs: dict[str, Any]
    spec: TaskSpec | None
    label: str


def resolve_target(
    task_file: Path | None,
    env_id: str | None,
    env_kwargs: str | None = None,
    required: bool = True,
) -> Target:
    """The env of ``--task FILE`` or ``--env ID`` (with ``--env-kwargs``).

    Raises:
        ConfigError: Both given, neither given (when ``required``), or an invalid file.
    """
    kwargs = parse_env_kwargs(env_kwargs)
    if task_file is not None and env_id is not None:
        raise ConfigError("--task: cannot be combined with --env; pass one of them")
    if task_file is not None:
        spec = load_task(task_file)
        return Target(TASK_ENV_ID, {**spec.env_kwargs(), **kwargs}, spec, spec.label)
    if env_id is None:
        if required:
            raise ConfigError(
                "--task: pass a task file (--task FILE) or a registered env id (--env ID)"
            )
        env_id = DEFAULT_ENV
    if env_id == TASK_ENV_ID and "task" not in kwargs:
        raise ConfigError(f"--env: {TASK_ENV_ID} needs a task; pass --task FILE instead")
    return Target(env_id, kwargs, None, env_id.split("/")[-1])


@main.command(short_help="Exact minimum reach times of the held-out starts of a task.")
@task_option
@click.option("--env", "env_id", default=None, metavar="ID", help="A registered env id.")
@click.option("--env-kwargs", metavar="JSON", default=None, help="JSON object for gym.make.")
@click.option(
    "--starts", type=click.IntRange(min=1), default=100, show_default=True, help="Starts."
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Training seed whose held-out starts are solved (generator seed 1_000_000 + it).",
)
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True)
@click.option(
    "--max-nodes",
    type=click.IntRange(min=1),
    default=DEFAULT_MAX_NODES,
    show_default=True,
    help="Node budget per start; when exhausted the start is 'unproved'.",
)
@click.option(
    "--max-seconds",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    metavar="SECONDS",
    help="Wall-clock budget per start; when exhausted the start is 'unproved' (such answers "
    "depend on the machine) [default: none].",
)
@click.option(
    "--grid/--no-grid",
    default=True,
    show_default=True,
    help="Answer the unproved starts of a black-box plant (no declared step bounds, at most 4 "
    "dimensions) with the grid solver: status 'approximate', never counted as proved.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Output directory [default: runs/oracle__<task>].",
)
def oracle(
    task_file: Path | None,
    env_id: str | None,
    env_kwargs: str | None,
    starts: int,
    seed: int,
    jobs: int,
    max_nodes: int,
    out: Path | None,
    max_seconds: float | None = None,
    grid: bool = True,
) -> None:
    """Exact optimum (minimum reach time) of each held-out start of --task FILE or --env ID.

    The starts are those every run of training seed --seed is evaluated on. Writes
    OUT/oracle.csv (per start: status proved / unproved / approximate / infeasible, optimum,
    lower bound, nodes; an approximate start also its grid value and error) and
    OUT/oracle.json, and prints the counts.
    """
    target = resolve_target(task_file, env_id, env_kwargs)
    env = make_env(target.env_id, "spt", target.env_kwargs)
    try:  # a start count that cannot fit is refused before the banner (one error line)
        inner = env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        check_start_count(starts, inner.task.dim, "--starts")
    finally:
        env.close()
    out_dir = out if out is not None else Path("runs") / f"oracle__{target.label}"
    timed = "" if max_seconds is None else f" and {max_seconds:g} s"
    click.echo(
        f"oracle: {target.label}, {starts} held-out starts of seed {seed} (generator seed "
        f"{eval_seed(seed)}), {jobs} job(s), node budget {max_nodes}{timed} per start",
        err=True,
    )
    rep = run_oracle(
        target.env_id,
        target.env_kwargs,
        starts,
        out_dir,
        seed,
        jobs,
        max_nodes,
        target.label,
        max_seconds=max_seconds,
        grid=grid,
    )
    s = rep.summary
    click.echo(f"proved: {s['proved']}")
    click.echo(f"unproved: {s['unproved']}")
    if s["approximate"]:
        click.echo(f"approximate (grid solver, not proved): {s['approximate']}")
    click.echo(f"infeasible: {s['infeasible']}")
    click.echo(f"{target.label}: {summary_line(s)}")
    click.echo(f"wrote {rep.files[0]} and {rep.files[1]}")


@main.command(short_help="The learners (SPT-CPACE, SPT-DGPQ, DGPQ, DQN) vs the exact optimum.")
@task_option
@click.option("--env", "env_id", default=None, metavar="ID", help="A registered env id.")
@click.option("--env-kwargs", metavar="JSON", default=None, help="JSON object for gym.make.")
@click.option(
    "--steps", type=click.IntRange(min=1), default=20_000, show_default=True, help="Per run."
)
@click.option(
    "--seeds", type=click.IntRange(min=1), default=3, show_default=True, help="Training seeds."
)
@click.option(
    "--seed", type=click.IntRange(min=0), default=0, show_default=True, help="First seed."
)
@click.option(
    "--starts",
    type=click.IntRange(min=1),
    default=200,
    show_default=True,
    help="Held-out starts per seed (the same for every method and the oracle).",
)
@click.option("--jobs", type=click.IntRange(min=1), default=2, show_default=True)
@click.option(
    "--max-nodes",
    type=click.IntRange(min=1),
    default=1_000_000,
    show_default=True,
    help="The oracle's node budget per start.",
)
@click.option(
    "--oracle-seconds",
    type=click.FloatRange(min=0.0, min_open=True),
    default=DEFAULT_ORACLE_SECONDS,
    show_default=True,
    metavar="SECONDS",
    help="The oracle's wall-clock budget per start; when exhausted the start is 'unproved' "
    "(such answers depend on the machine).",
)
@click.option(
    "--oracle-grid/--no-oracle-grid",
    default=True,
    show_default=True,
    help="Answer the oracle's unproved starts of a black-box plant (no declared step bounds, "
    "at most 4 dimensions) with the grid solver: 'approximate', never counted as proved.",
)
@click.option(
    "--methods",
    default=None,
    metavar="LIST",
    help=f"Comma-separated subset of {','.join(m.key for m in compare_methods())} [default: "
    f"{','.join(default_methods())}; dqn only if the [peers] extra is installed].",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Output directory; re-running with it resumes [default: runs/compare__<task>].",
)
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Progress bar over the runs [default: a bar on a terminal, else one line per run].",
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="KEY=VALUE",
    help="A learner setting, given to every method whose learner has it: a CPaceConfig field "
    "to SPT-CPACE, a DGPQConfig field (e.g. lipschitz=0.1) to the SPT-DGPQ methods.",
)
@click.option(
    "--figures/--no-figures",
    default=True,
    show_default=True,
    help="Draw the state-space figures into OUT/figures (a 2-D task also gets a gap map).",
)
@click.option(
    "--certify",
    "certify_n",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    metavar="N",
    help="Also certify every run on N i.i.d. starts (spt-dgpq certify; 0: no certificates).",
)
def compare(
    task_file: Path | None,
    env_id: str | None,
    env_kwargs: str | None,
    steps: int,
    seeds: int,
    seed: int,
    starts: int,
    jobs: int,
    max_nodes: int,
    methods: str | None,
    out: Path | None,
    progress: bool | None,
    figures: bool = True,
    settings: tuple[str, ...] = (),
    certify_n: int = 0,
    oracle_seconds: float = DEFAULT_ORACLE_SECONDS,
    oracle_grid: bool = True,
) -> None:
    """Compare the learners with library defaults and the exact optimum on one task.

    SPT-CPACE (the library's default learner), SPT-DGPQ, the paper's DGPQ (the optimistic
    table as the policy) and SB3 DQN (with the [peers] extra) are trained on --seeds seeds and
    evaluated on the same held-out starts, which the exact oracle also solves. Writes
    OUT/compare.md, compare.csv, results.json, the run directories and (when available)
    figures/; with --certify N also each run's certificate (RUN_DIR/certificate/) and
    OUT/certificate.md|csv|json.
    """
    target = resolve_target(task_file, env_id, env_kwargs)
    cfg = CompareConfig(
        env_id=target.env_id,
        env_kwargs=target.env_kwargs,
        label=target.label,
        steps=steps,
        seeds=seeds,
        seed=seed,
        starts=starts,
        jobs=jobs,
        max_nodes=max_nodes,
        oracle_seconds=oracle_seconds,
        oracle_grid=oracle_grid,
        methods=split_list(methods),
        figures=figures,
        learner=parse_overrides(settings),
        certify=certify_n,
    )
    res = run_compare(cfg, out, progress=progress, echo=lambda line: click.echo(line, err=True))
    click.echo(res["table_md"])
    click.echo(
        f"wrote {res['out_dir'] / 'compare.md'}, compare.csv and results.json "
        f"({res['wall_time_s']:.1f} s; {len(res['trained'])} task(s) run, "
        f"{len(res['reused'])} reused)"
    )
    if certify_n:
        click.echo(res["certificate_md"])
        click.echo(f"wrote {res['out_dir'] / 'certificate.md'}, certificate.csv and .json")


def use_task_file(cfg: ExperimentConfig, task_file: Path | None, where: str = "RUN_DIR") -> None:
    """``--task FILE`` for a recorded run (``evaluate``, ``train --resume``).

    A run on a task whose dynamics is user code needs its task file again (same content hash);
    a built-in task rebuilds from the record, and a given file must hold the same task.

    Raises:
        ConfigError: A file for a run without a task, another file, or a missing file.
    """
    recorded = recorded_task(cfg.env_id, cfg.env_kwargs)
    if recorded is None:
        if task_file is not None:
            raise ConfigError(f"--task: {where} was not trained on a task file ({cfg.env_id})")
        return
    if task_file is not None:
        check_recorded_task(recorded, load_task(task_file), "--task", where)
    require_task_file(recorded, where)
