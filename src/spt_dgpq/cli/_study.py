"""Commands that run many trainings: ``demo``, ``reproduce``, ``case-study`` and ``sweep``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from spt_dgpq._errors import ConfigError
from spt_dgpq.cli._app import fail, main, split_list
from spt_dgpq.cli._format import demo_table, pct, settings_lines
from spt_dgpq.cli._tasks import task_option
from spt_dgpq.envs.registration import BENCHMARK_IDS
from spt_dgpq.envs.taskfile import load_task
from spt_dgpq.pipeline.config import DEFAULT_ALGO
from spt_dgpq.studies.casestudy import CaseStudyConfig, run_case_study, summary_markdown
from spt_dgpq.studies.demo import demo_algos, run_demo
from spt_dgpq.studies.reproduce import ReproduceConfig, run_reproduction
from spt_dgpq.studies.sweep import load_spec, run_sweep

__all__ = ["case_study", "demo", "reproduce", "sweep"]


@main.command(short_help="Random policy vs. a short SPT-CPACE run on the 3 benchmarks.")
@click.option(
    "--steps",
    type=click.IntRange(min=0),
    default=4000,
    show_default=True,
    help="Training steps per benchmark.",
)
@click.option(
    "--algo",
    type=click.Choice(list(demo_algos())),
    default=DEFAULT_ALGO,
    show_default=True,
    help="Learner: SPT-CPACE (the library's default) or SPT-DGPQ (the paper's).",
)
@click.option(
    "--episodes",
    type=click.IntRange(min=1),
    default=100,
    show_default=True,
    help="Evaluation episodes per policy.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/demo"),
    show_default=True,
)
def demo(steps: int, episodes: int, seed: int, out: Path, algo: str = DEFAULT_ALGO) -> None:
    """The main job on a small default: random policy vs. a short training of the learner.

    For each benchmark: print its settings, train the default learner SPT-CPACE (SPT-DGPQ
    with --algo spt-dgpq) for --steps steps in the run directory --out/<benchmark>/, evaluate
    it and a uniformly random policy on the same --episodes held-out starts (seed
    1_000_000 + --seed), print a Markdown table and write results.json into --out. A
    finished run in --out is reused; other settings need another --out.
    """

    def show(env_id: str, settings: dict[str, Any], rows: list[dict[str, Any]]) -> None:
        for line in settings_lines(env_id, settings):
            click.echo(line)
        click.echo(
            f"  random: {pct(rows[0]['success_rate'])} % reached; {algo}: "
            f"{pct(rows[1]['success_rate'])} % reached"
        )

    res = run_demo(steps, episodes, seed, out, on_benchmark=show, algo=algo)
    click.echo("")
    for line in demo_table(res["results"]):
        click.echo(line)
    click.echo("")
    click.echo(f"wrote {res['out_dir'] / 'results.json'} ({res['seconds']:.1f} s)")


def _sweep_echo(line: str) -> None:
    click.echo(line, err=line.startswith("retry") or "FAILED" in line)


@main.command(short_help="Run a sweep spec (grid/random x seeds) on a process pool or Ray.")
@click.argument("spec", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--jobs",
    "-j",
    type=click.IntRange(min=1),
    default=None,
    help="Concurrent runs [default: the CPU count (local), the Ray cluster's CPUs (ray)].",
)
@click.option(
    "--backend",
    type=click.Choice(["local", "ray"]),
    default="local",
    show_default=True,
    help="local: a process pool; ray: Ray tasks (pip install 'spt-dgpq[ray]').",
)
@click.option(
    "--address",
    default=None,
    metavar="ADDR",
    help="Ray cluster address (--backend ray) [default: start a local Ray on loopback].",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Sweep directory [default: runs/sweep__<name>]; re-run the same command to resume.",
)
@click.option(
    "--max-retries",
    type=click.IntRange(min=0),
    default=2,
    show_default=True,
    help="Retries of a run whose worker failed or died.",
)
@click.option(
    "--task",
    "task_files",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE",
    help='A task file the spec names (env = "task:FILE") whose dynamics is user code; user '
    "code is imported only from files passed here (repeatable).",
)
def sweep(
    spec: Path,
    jobs: int | None,
    backend: str,
    address: str | None,
    out: Path | None,
    max_retries: int,
    task_files: tuple[Path, ...] = (),
) -> None:
    """Run every point x seed of the sweep SPEC (.toml, .yaml or .json) and tabulate them.

    Each run writes OUT/runs/<name>/ (config.json, model.zip, metrics.json, episodes.csv);
    finished runs are never redone. At the end OUT gets results.csv, summary.csv and
    summary.md (aggregated over seeds) and sweep_report.json. See spt_dgpq.sweep for the
    spec format (env = "task:FILE" runs a task file, docs/tasks.md).
    """
    if address is not None and backend != "ray":
        raise ConfigError("--address: only used with --backend ray")
    for f in task_files:
        load_task(f)  # passed explicitly: its user code may be imported
    parsed = load_spec(spec)
    res = run_sweep(
        parsed,
        out,
        backend=backend,
        jobs=jobs,
        address=address,
        max_retries=max_retries,
        echo=_sweep_echo,
    )
    click.echo("")
    click.echo(res.files["summary.md"].read_text(encoding="utf-8").rstrip())
    click.echo("")
    click.echo(
        f"{res.n_runs} runs ({res.n_skipped} already finished, {res.n_ran} run now) in "
        f"{res.wall_time:.1f} s on {res.backend} with {res.jobs} jobs"
    )
    names = ", ".join(str(res.files[k]) for k in ("results.csv", "summary.csv", "summary.md"))
    click.echo(f"wrote {names}")
    if res.failed:
        shown = ", ".join(f["run"] for f in res.failed[:3])
        more = f" and {len(res.failed) - 3} more" if len(res.failed) > 3 else ""
        fail(
            f"{len(res.failed)} of {res.n_runs} runs failed after {max_retries} retries "
            f"({shown}{more}); see {res.files['sweep_report.json']}; re-run the same command "
            "to retry them",
            1,
        )


@main.command(short_help="The paper's Table II (+ SPT-CPACE and a DQN peer) with figures.")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Output directory; re-running with it resumes [default: runs/reproduce, or "
    "runs/reproduce-quick with --quick].",
)
@click.option(
    "--seeds", type=click.IntRange(min=1), default=None, help="Training seeds [default: 5; 2]."
)
@click.option(
    "--steps",
    type=click.IntRange(min=1),
    default=None,
    help="Training steps per run [default: 40000; 3000].",
)
@click.option(
    "--episodes",
    type=click.IntRange(min=1),
    default=None,
    help="Held-out evaluation episodes per run [default: 1000; 100].",
)
@click.option(
    "--jobs", type=click.IntRange(min=1), default=2, show_default=True, help="Worker processes."
)
@click.option(
    "--quick",
    is_flag=True,
    help="Small smoke version (2 seeds, 3000 steps, 100 episodes; explicit options win).",
)
@click.option(
    "--methods",
    default=None,
    metavar="LIST",
    help="Comma-separated subset of spt-cpace,spt-dgpq,phi-reward,d-reward,dqn [default: all: "
    "the default learner SPT-CPACE, the paper's rows and DQN; dqn only if the [peers] extra "
    "is installed].",
)
@click.option(
    "--benchmarks",
    default=None,
    metavar="LIST",
    help="Comma-separated benchmark ids or short names (motor, pitch, pendulum) [default: all].",
)
@click.option(
    "--seed", type=click.IntRange(min=0), default=0, show_default=True, help="First seed."
)
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Progress bar over finished runs [default: a bar on a terminal, otherwise one log "
    "line per finished run].",
)
def reproduce(
    out: Path | None,
    seeds: int | None,
    steps: int | None,
    episodes: int | None,
    jobs: int,
    quick: bool,
    methods: str | None,
    benchmarks: str | None,
    seed: int,
    progress: bool | None,
) -> None:
    """Train and evaluate every method on every benchmark and print Table II.

    Writes OUT/table2.md, table2.csv, results.json, config.json, figures/ and one run
    directory per benchmark, method and seed; finished runs are skipped on a re-run.
    """
    bench = split_list(benchmarks)
    config = ReproduceConfig(
        benchmarks=BENCHMARK_IDS if bench is None else bench,
        methods=split_list(methods),
        seeds=seeds,
        steps=steps,
        eval_episodes=episodes,
        seed=seed,
        jobs=jobs,
        quick=quick,
    )
    out_dir = (
        out if out is not None else Path("runs/reproduce-quick" if quick else "runs/reproduce")
    )
    click.echo(
        f"reproducing Table II into {out_dir}: {len(config.benchmarks)} benchmark(s), "
        f"{config.seeds} seed(s) x {config.steps} steps, {config.eval_episodes} evaluation "
        f"episodes per run, {jobs} job(s)",
        err=True,
    )
    result = run_reproduction(
        config, out_dir, progress=progress, echo=lambda line: click.echo(line, err=True)
    )
    click.echo(result["table_md"])
    trained, skipped = len(result["trained"]), len(result["skipped"])
    click.echo(
        f"wrote {result['out_dir'] / 'table2.md'}, table2.csv, results.json, config.json and "
        f"figures/ ({result['wall_time_s']:.1f} s; {trained} run(s) trained, {skipped} "
        "finished run(s) reused)"
    )


@main.command(
    "case-study", short_help="SPT-DGPQ's learned vs exact optimal reach times (paper VI-F)."
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("runs/case-study"),
    show_default=True,
    help="Output directory.",
)
@click.option(
    "--settings",
    default="case-study,dc-motor,aircraft-pitch",
    show_default=True,
    help="Comma-separated: case-study (DC motor, {-2,-1,1,2}, T=30), dc-motor, aircraft-pitch.",
)
@click.option("--steps", type=int, default=40_000, show_default=True)
@click.option("--starts", type=int, default=500, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--epsilon", type=float, default=0.05, show_default=True)
@click.option("--delta", type=float, default=0.05, show_default=True)
@click.option(
    "--r-max-rule", type=click.Choice(["lemma1", "eq8"]), default="lemma1", show_default=True
)
@click.option("--jobs", type=int, default=1, show_default=True, help="Oracle processes.")
@task_option
def case_study(
    out: Path,
    settings: str,
    steps: int,
    starts: int,
    seed: int,
    epsilon: float,
    delta: float,
    r_max_rule: str,
    jobs: int,
    task_file: Path | None = None,
) -> None:
    """Train SPT-DGPQ, compute exact optimal times for many starts and report the gaps.

    The learner is the paper's SPT-DGPQ (section VI-F studies its PAC guarantee), not the
    library's default SPT-CPACE.

    With --task FILE the case study runs on that task (setting task-<name>; add built-in
    settings with an explicit --settings).
    """
    names = tuple(x.strip() for x in settings.split(",") if x.strip())
    tasks = {}
    if task_file is not None:
        spec = load_task(task_file)
        explicit = click.get_current_context().get_parameter_source("settings")
        names = (names if explicit == ParameterSource.COMMANDLINE else ()) + (f"task-{spec.label}",)
        tasks = {f"task-{spec.label}": spec.env_kwargs()}
    cfg = CaseStudyConfig(
        settings=names,
        steps=steps,
        starts=starts,
        seed=seed,
        epsilon=epsilon,
        delta=delta,
        r_max_rule=r_max_rule,
        jobs=jobs,
        tasks=tasks,
    )
    res = run_case_study(cfg, out)
    click.echo(summary_markdown(res["settings"]), nl=False)
    click.echo(f"wrote {out}")
