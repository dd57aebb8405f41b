"""``spt-dgpq bound`` (the paper's PAC bounds) and ``spt-dgpq envs`` (the registered envs)."""

from __future__ import annotations

import json
import math
from typing import Any

import click
import gymnasium as gym

from spt_dgpq._errors import ConfigError
from spt_dgpq._pool import one_line
from spt_dgpq.bounds import (
    BoundReport,
    eps_rec_report,
    format_log10,
    log10_r_max_lower_bound,
    log10_r_max_monotonicity_bound,
    r_max_lower_bound,
    r_max_monotonicity_bound,
)
from spt_dgpq.cli._app import main
from spt_dgpq.cli._format import settings_lines
from spt_dgpq.envs.factory import env_settings, make_env
from spt_dgpq.envs.registration import BENCHMARK_IDS, TASK_ENV_ID

__all__ = ["bound", "envs"]


@main.command(short_help="The Eq. 8 and Lemma 1 bounds on r_max and eps_rec (Eq. 12).")
@click.option(
    "--eps",
    type=click.FloatRange(min=0.0),
    default=0.1,
    show_default=True,
    help="PAC value error (reward units).",
)
@click.option("--gamma", type=float, default=0.95, show_default=True, help="Discount factor.")
@click.option("--horizon", "-T", type=int, default=100, show_default=True, help="T (steps).")
@click.option(
    "--d-max", type=float, default=10.0, show_default=True, help="Largest distance to target."
)
@click.option(
    "--r-max", type=float, default=None, help="Terminal reward; enables eps_rec (Eq. 12)."
)
@click.option("--json", "as_json", is_flag=True, help="Print the numbers as JSON.")
def bound(
    eps: float, gamma: float, horizon: int, d_max: float, r_max: float | None, as_json: bool
) -> None:
    """The paper's PAC bounds: Eq. 8, the Lemma 1 bound and eps_rec (Eq. 12).

    Defaults are the paper's worked example (section V-A).
    """
    out, report = _bound_numbers(eps, gamma, horizon, d_max, r_max)
    if as_json:
        finite = {
            k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in out.items()
        }
        click.echo(json.dumps(finite, indent=2))
        return
    _echo_bounds(out, report)


def _bound_numbers(
    eps: float, gamma: float, horizon: int, d_max: float, r_max: float | None
) -> tuple[dict[str, Any], BoundReport | None]:
    """The numbers ``bound`` prints, and the eps_rec report (None without ``r_max``)."""
    out: dict[str, Any] = {
        "eps": eps,
        "gamma": gamma,
        "horizon": horizon,
        "d_max": d_max,
        "r_max": r_max,
        "r_max_lower_bound": r_max_lower_bound(d_max, gamma, horizon),
        "r_max_monotonicity_bound": r_max_monotonicity_bound(d_max, gamma, horizon),
        # finite where the bounds themselves exceed the float range
        "r_max_lower_bound_log10": log10_r_max_lower_bound(d_max, gamma, horizon),
        "r_max_monotonicity_bound_log10": log10_r_max_monotonicity_bound(d_max, gamma, horizon),
    }
    report = None if r_max is None else eps_rec_report(eps, gamma, horizon, d_max, r_max)
    if report is not None:
        out.update(
            {
                "eps_rec": None if report.vacuous else report.eps_rec,
                "vacuous": report.vacuous,
                "reason": report.reason,
            }
        )
    return out, report


def _big(x: float, log10: float | None = None) -> str:
    """A bound on r_max for the text output (its log10 where it exceeds the float range)."""
    if math.isinf(x) and log10 is not None:
        return f"{format_log10(log10)} (beyond the float range: no r_max can meet it)"
    return "inf" if math.isinf(x) else (f"{x:.1f}" if abs(x) < 1e12 else f"{x:.6g}")


def _echo_bounds(out: dict[str, Any], report: BoundReport | None) -> None:
    """Print the numbers of :func:`_bound_numbers` as text."""
    gamma, horizon, r_max = out["gamma"], out["horizon"], out["r_max"]
    lower, mono = out["r_max_lower_bound"], out["r_max_monotonicity_bound"]
    big_lower = _big(lower, out["r_max_lower_bound_log10"])
    big_mono = _big(mono, out["r_max_monotonicity_bound_log10"])

    click.echo(f"gamma = {gamma:g}, T = {horizon}, d_max = {out['d_max']:g}, eps = {out['eps']:g}")
    click.echo(f"Eq. 8 lower bound on r_max:       r_max >= {big_lower}")
    click.echo(
        f"Lemma 1 monotonicity bound:       r_max >= {big_mono} "
        "(earlier reaching is never worth less)"
    )
    if report is None:
        click.echo("eps_rec (Lemma 2, Eq. 12):        pass --r-max to evaluate it")
        return
    if report.vacuous:
        click.echo(f"eps_rec (Lemma 2, Eq. 12):        vacuous (inf) at r_max = {r_max:g}")
        click.echo(f"  reason: {report.reason}")
        return
    click.echo(
        f"eps_rec (Lemma 2, Eq. 12):        {report.eps_rec:.2f} steps "
        f"({report.eps_rec:.6g}) at r_max = {r_max:g}"
    )
    assert r_max is not None
    if report.eps_rec >= horizon:
        click.echo(f"  note: eps_rec >= T = {horizon}, so the bound says nothing")
    if r_max < lower:
        click.echo(f"  note: r_max = {r_max:g} is below the Eq. 8 bound {big_lower}")
    if r_max < mono:
        click.echo(
            f"  note: r_max = {r_max:g} is below the Lemma 1 bound {big_mono}: the "
            "value-optimal policy need not be time-optimal"
        )


@main.command()
@click.option("--json", "as_json", is_flag=True, help="Print the settings as JSON.")
def envs(as_json: bool) -> None:
    """List the registered benchmark ids with their default settings."""
    ids = list(BENCHMARK_IDS)
    ids += sorted(
        k for k in gym.registry if k.startswith("spt_dgpq/") and k not in ids and k != TASK_ENV_ID
    )
    table: dict[str, Any] = {}
    for env_id in ids:
        try:
            env = make_env(env_id)
        except ConfigError as exc:
            if env_id in BENCHMARK_IDS:
                raise
            click.echo(f"note: skipping {env_id} ({one_line(exc)})", err=True)
            continue
        table[env_id] = env_settings(env)
        env.close()
    if as_json:
        click.echo(json.dumps(table, indent=2))
        return
    for env_id, s in table.items():
        for line in settings_lines(env_id, s):
            click.echo(line)
    click.echo(
        f"{TASK_ENV_ID}  (TaskEnv): any task file, gymnasium.make('{TASK_ENV_ID}', "
        "task='file.toml') or --task FILE (docs/tasks.md)"
    )
