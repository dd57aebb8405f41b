"""``spt-dgpq train`` (and ``--resume``) and ``spt-dgpq evaluate``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.taskplots import FIGURES_DIR
from spt_dgpq.cli._app import main, parse_overrides
from spt_dgpq.cli._format import metric_lines, train_summary_lines
from spt_dgpq.cli._tasks import resolve_target, task_option, use_task_file
from spt_dgpq.envs.factory import DEFAULT_ENV, REWARDS
from spt_dgpq.learner.registry import learners
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.evaluate import evaluate_run
from spt_dgpq.pipeline.experiment import (
    check_same_experiment,
    config_from_record,
    is_finished,
    resume_experiment,
    run_experiment,
)
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import (
    EPISODES_FILE,
    EVAL_SEED_OFFSET,
    METRICS_FILE,
    clear_run_files,
    make_run_dir,
    read_run_config,
)

__all__ = ["evaluate_cmd", "train"]

_FIXED_BY_RUN = (
    ("env_id", "--env"),
    ("seed", "--seed"),
    ("out", "--out"),
    ("reward", "--reward"),
    ("settings", "--set"),
    ("env_kwargs", "--env-kwargs"),
    ("log_interval", "--log-interval"),
    ("overwrite", "--overwrite"),
    ("algo", "--algo"),
)


def _train_algos() -> tuple[str, ...]:
    """The learners ``train --algo`` offers: the package's (DQN runs go through ``compare``)."""
    return tuple(s.algo for s in learners() if s.cls is not None)


class _LearnerChoice(click.Choice):  # type: ignore[type-arg]
    """``--algo``: the registered learners, read when the option is parsed (plugins included)."""

    def __init__(self) -> None:
        super().__init__(_train_algos())

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        self.choices = _train_algos()
        return super().convert(value, param, ctx)


def _out_dir(value: str | None) -> Path | None:
    """``--out`` as a path; ``""`` is an error (click would turn it into ``.``)."""
    if value is None:
        return None
    if value == "":
        raise ConfigError("--out: must not be empty; pass a directory such as runs/dc0")
    return Path(value)


def _explicit(name: str) -> bool:
    source = click.get_current_context().get_parameter_source(name)
    return source not in (ParameterSource.DEFAULT, None)


def _resume(
    run_dir: Path,
    steps: int,
    checkpoint_every: int | None,
    show: bool,
    task_file: Path | None = None,
) -> None:
    for name, flag in _FIXED_BY_RUN:
        if _explicit(name):
            raise ConfigError(
                f"{flag}: cannot be combined with --resume (the run's config.json fixes it); "
                "drop the option or start a new run"
            )
    use_task_file(config_from_record(read_run_config(run_dir)), task_file)
    metrics, message = resume_experiment(
        run_dir, steps if _explicit("steps") else None, checkpoint_every, show
    )
    click.echo(message)
    if metrics is not None:
        for line in train_summary_lines(metrics, run_dir):
            click.echo(line)


def _prepare_out(
    cfg: ExperimentConfig, out: Path | None, overwrite: bool, name: str | None = None
) -> Path:
    """The run directory: claimed as ours; another run there needs ``--overwrite``."""
    run_dir = make_run_dir(out, name or cfg.env_id, cfg.resolved_algo, cfg.reward, cfg.seed)
    with writer_lock(run_dir, "spt-dgpq train"):
        if overwrite:
            clear_run_files(run_dir)
        else:
            hint = "pass --overwrite to replace it, or another --out"
            check_same_experiment(run_dir, cfg, "--out", hint)
    return run_dir


@main.command(short_help="Train a learner (SPT-CPACE; SPT-DGPQ with --algo spt-dgpq).")
@click.option(
    "--env",
    "env_id",
    default=None,
    metavar="ID",
    help=f"A registered env id, e.g. {DEFAULT_ENV} (or --task FILE; one of them is needed).",
)
@click.option(
    "--steps",
    type=click.IntRange(min=0),
    default=40_000,
    show_default=True,
    help="Environment steps.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    callback=lambda ctx, param, value: _out_dir(value),
    default=None,
    help="Run directory [default: runs/<env>__<algo>__<reward>__seed<k>__<time>]; must be "
    "new, empty or one of ours.",
)
@click.option("--reward", type=click.Choice(REWARDS), default="spt", show_default=True)
@click.option(
    "--algo",
    type=_LearnerChoice(),
    default=None,
    help="Learner: SPT-CPACE (the library's default: the optimistic Lipschitz fixed point over "
    "all stored transitions; spt reward only) or SPT-DGPQ (the paper's DGPQ with the "
    "lower-envelope deploy) [default: spt-cpace with --reward spt, spt-dgpq with --reward "
    "phi or distance].",
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a learner setting of the trained learner (a CPaceConfig field for "
    "SPT-CPACE, a DGPQConfig field with --algo spt-dgpq; VALUE is JSON or a string). "
    "With SPT-DGPQ and the spt reward, gamma also sets the reward's gamma (Eq. 8 must use "
    "the same).",
)
@click.option("--env-kwargs", metavar="JSON", default=None, help="JSON object for gym.make.")
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Progress bar [default: when stderr is a terminal].",
)
@click.option(
    "--log-interval",
    type=click.IntRange(min=1),
    default=1000,
    show_default=True,
    help="Steps between progress.csv rows.",
)
@click.option(
    "--checkpoint-every",
    type=click.IntRange(min=1),
    default=None,
    metavar="N",
    help="Write RUN_DIR/checkpoint.zip (atomically) at the first episode end after every N "
    "steps, so that --resume can continue the run.",
)
@click.option(
    "--resume",
    "resume_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    metavar="RUN_DIR",
    help="Continue an interrupted run from RUN_DIR/checkpoint.zip to its total steps (the "
    "settings come from RUN_DIR/config.json; --steps may raise the total). The result equals "
    "the uninterrupted run's.",
)
@click.option(
    "--overwrite",
    is_flag=True,
    help="Replace another run of ours in --out (its run files are removed first).",
)
@task_option
def train(
    env_id: str | None,
    steps: int,
    seed: int,
    out: Path | None,
    reward: str,
    settings: tuple[str, ...],
    env_kwargs: str | None,
    progress: bool | None,
    log_interval: int,
    checkpoint_every: int | None = None,
    resume_dir: Path | None = None,
    overwrite: bool = False,
    task_file: Path | None = None,
    algo: str | None = None,
) -> None:
    """Train the default learner SPT-CPACE (SPT-DGPQ with --algo spt-dgpq) and write a run dir.

    With --reward phi or distance the default is SPT-DGPQ (SPT-CPACE learns on the spt reward
    only).

    The directory gets model.zip, config.json, versions.json, progress.csv, train_stats.json
    and metrics.json (and checkpoint.zip with --checkpoint-every). Training the same settings
    into a finished run directory does nothing.
    """
    show = sys.stderr.isatty() if progress is None else progress
    if resume_dir is not None:
        _resume(resume_dir, steps, checkpoint_every, show, task_file)
        return
    if env_id is None and task_file is None:
        raise click.UsageError(
            f"--env: pass a registered env id (--env ID, e.g. --env {DEFAULT_ENV}) or a task "
            "file (--task FILE); train has no default env"
        )
    target = resolve_target(task_file, env_id, env_kwargs)
    if target.spec is not None and not _explicit("reward"):
        reward = target.spec.reward["name"]  # the task file's reward
    try:
        cfg = ExperimentConfig(
            env_id=target.env_id,
            reward=reward,
            env_kwargs=target.env_kwargs,
            learner=parse_overrides(settings),
            seed=seed,
            steps=steps,
            log_interval=log_interval,
            checkpoint_every=checkpoint_every,
            algo=algo,
        )
        cfg.validate()  # before any directory is made
    except ConfigError as exc:  # the learner settings are the --set options here
        text = str(exc)
        for name in _train_algos():  # the fix is an option here
            text = text.replace(f"algo='{name}' (--algo {name})", f"--algo {name}")
        raise ConfigError(
            "--set: " + text.removeprefix("learner: ") if text.startswith("learner") else text
        ) from None
    run_dir = _prepare_out(cfg, out, overwrite, f"task-{target.label}" if target.spec else None)
    if is_finished(run_dir, cfg, evaluated=False):
        click.echo(f"{run_dir} already holds this finished run; nothing to do")
        return
    metrics = run_experiment(
        cfg, run_dir, evaluate_policy=False, command="train", progress_bar=show, dir_field="--out"
    )
    for line in train_summary_lines(metrics, run_dir):
        click.echo(line)


@main.command("evaluate")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--episodes", type=click.IntRange(min=1), default=1000, show_default=True)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=None,
    help=f"Evaluation seed [default: {EVAL_SEED_OFFSET:_} + the training seed, disjoint "
    "from training seeds].",
)
@click.option(
    "--stability/--no-stability",
    default=None,
    help="Also measure the stable rate [default: only for the inverted pendulum].",
)
@click.option(
    "--deploy",
    type=click.Choice(["lower", "optimistic"]),
    default=None,
    help="Policy to evaluate: 'lower' (SPT-DGPQ: the lower envelope of demonstrated returns; "
    "SPT-CPACE: the pessimistic values where known) or 'optimistic' (SPT-DGPQ: the optimistic "
    "DGPQ table, the paper's output; SPT-CPACE: its optimistic values, as in training) "
    "[default: the model's setting].",
)
@click.option(
    "--plots",
    is_flag=True,
    help="Also draw state-space figures (PNG + SVG) into RUN_DIR/eval/figures/: greedy "
    "trajectories from the first 50 starts by outcome, exact optimal vs learned for 4 starts "
    "and, for a 2-D task, the gap to the exact optimum over a 12 x 12 grid of starts (the "
    "oracle runs on every cell: seconds to minutes).",
)
@task_option
def evaluate_cmd(
    run_dir: Path,
    episodes: int,
    seed: int | None,
    stability: bool | None,
    deploy: str | None,
    plots: bool = False,
    task_file: Path | None = None,
) -> None:
    """Evaluate the model of RUN_DIR (written by `spt-dgpq train`).

    Writes RUN_DIR/eval/metrics.json and RUN_DIR/eval/episodes.csv (with --deploy,
    RUN_DIR/eval-<deploy>/), with --plots also the figures in RUN_DIR/eval/figures/. The
    held-out starts are those of the run's own evaluation.
    """
    done = evaluate_run(
        run_dir,
        episodes,
        seed,
        stability,
        deploy,
        plots,
        check_config=lambda cfg: use_task_file(cfg, task_file),  # a user-code task: its file
    )
    res, out_dir = done.result, done.out_dir
    click.echo(
        f"evaluated {done.model_path} on {done.config.env_id}: {res.n_episodes} episodes, "
        f"seed {done.seed:_}"
    )
    for line in metric_lines(res):
        click.echo(line)
    click.echo(f"wrote {out_dir / METRICS_FILE} and {out_dir / EPISODES_FILE}")
    if done.figures:
        click.echo(f"wrote {len(done.figures)} figures (PNG + SVG) to {out_dir / FIGURES_DIR}")
