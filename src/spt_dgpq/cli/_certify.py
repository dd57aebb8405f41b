"""``spt-dgpq certify``: a statistical certificate of a run's controller, and ``--plan``."""

from __future__ import annotations

from pathlib import Path

import click

from spt_dgpq._errors import ConfigError
from spt_dgpq.cli._app import main, split_list
from spt_dgpq.cli._tasks import task_option, use_task_file
from spt_dgpq.studies.certify import (
    DEFAULT_SLACKS,
    CertifyConfig,
    certify_run,
    plan_certificate,
)
from spt_dgpq.studies.certify.report import certificate_markdown, plan_markdown

__all__ = ["certify"]

_PLAN_POWERS = (0.5, 0.8, 0.9, 0.95)


def _plan(target: float | None, rate: float | None, delta: float, power: float | None) -> None:
    if target is None or rate is None:
        raise ConfigError("--plan: needs --target P and --rate R (e.g. --target 0.99 --rate 0.999)")
    powers = _PLAN_POWERS if power is None else (power,)
    click.echo(plan_markdown([plan_certificate(target, rate, delta, p) for p in powers]), nl=False)


@main.command(short_help="Certify a run's controller: exact confidence bounds vs the optimum.")
@click.argument("run_dirs", nargs=-1, type=click.Path(path_type=Path), metavar="RUN_DIR...")
@click.option(
    "--n",
    "n",
    type=click.IntRange(min=1),
    default=2000,
    show_default=True,
    help="Starts drawn i.i.d. from the task's initial distribution.",
)
@click.option(
    "--delta",
    type=float,
    default=0.05,
    show_default=True,
    help="1 - confidence of each bound.",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the certificate's start stream (independent of training and evaluation).",
)
@click.option(
    "--slacks",
    default=None,
    metavar="LIST",
    help=f"Comma-separated slacks: +k (t <= t* + k), xf (t <= f t*), T [default: "
    f"{','.join(DEFAULT_SLACKS)}].",
)
@click.option("--simultaneous", is_flag=True, help="Bonferroni: all rows hold together.")
@click.option("--jobs", type=click.IntRange(min=1), default=2, show_default=True)
@click.option(
    "--max-nodes",
    type=click.IntRange(min=1),
    default=1_000_000,
    show_default=True,
    help="The oracle's node budget per start (exhausted: unproved, never certified).",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Output directory (one RUN_DIR only) [default: RUN_DIR/certificate].",
)
@click.option("--plan", is_flag=True, help="Only print the starts N a certificate needs.")
@click.option("--target", type=float, default=None, help="--plan: the lower bound wanted.")
@click.option("--rate", type=float, default=None, help="--plan: the assumed true rate.")
@click.option(
    "--power",
    type=float,
    default=None,
    help="--plan: probability of obtaining the certificate [default: 0.5, 0.8, 0.9, 0.95].",
)
@task_option
def certify(
    run_dirs: tuple[Path, ...],
    n: int,
    delta: float,
    seed: int,
    slacks: str | None,
    simultaneous: bool,
    jobs: int,
    max_nodes: int,
    out: Path | None,
    plan: bool,
    target: float | None,
    rate: float | None,
    power: float | None,
    task_file: Path | None = None,
) -> None:
    """Certify the controller of each RUN_DIR on its task's own start distribution.

    Draws --n starts i.i.d. from the task's initial set, solves each with the exact oracle,
    rolls the run's controller out and prints, per slack, the exact one-sided
    Clopper-Pearson lower bound on the probability of reaching the target safely within that
    slack of the optimum, and the upper bound on the collision probability. Writes
    RUN_DIR/certificate/ (certificate.md|csv|json, starts.csv, certificate.png|svg and the
    oracle's answers, reused by the next certificate of the same task and starts). With
    --plan, prints the N needed instead.
    """
    if plan:
        _plan(target, rate, delta, power)
        return
    if not run_dirs:
        raise ConfigError("RUN_DIR: give at least one run directory (or --plan)")
    if out is not None and len(run_dirs) > 1:
        raise ConfigError("--out: only with one RUN_DIR (each run's certificate is its own)")
    cfg = CertifyConfig(
        n=n,
        delta=delta,
        seed=seed,
        slacks=split_list(slacks) or DEFAULT_SLACKS,
        max_nodes=max_nodes,
        jobs=jobs,
        simultaneous=simultaneous,
    )
    done: list[Path] = []
    for run_dir in run_dirs:
        rep = certify_run(
            run_dir,
            cfg,
            out,
            check_config=lambda c: use_task_file(c, task_file),
            oracle_from=done,
        )
        done.append(rep.out_dir)
        click.echo(certificate_markdown(rep.certificate, f"{rep.label}, {run_dir}"))
        reused = " (oracle answers reused)" if rep.oracle_reused else ""
        click.echo(f"wrote {rep.out_dir}/certificate.md, .csv, .json and .png{reused}")
