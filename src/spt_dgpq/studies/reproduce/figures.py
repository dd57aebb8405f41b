"""Figures of a reproduction: learning curves, Fig. 2-style trajectories, state-space pictures.

The trajectory figures show :data:`FIGURE_METHODS` that ran, one row each and each row named
by the method's label: the library's default learner SPT-CPACE first, the paper's SPT-DGPQ
(its Fig. 2) beside it; with neither, the first method run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spt_dgpq.analysis import plots, taskplots
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.pipeline.experiment import config_from_record
from spt_dgpq.pipeline.rundir import TRAJECTORIES_FILE, read_run_config
from spt_dgpq.studies.reproduce.config import ReproduceConfig, short_name
from spt_dgpq.studies.reproduce.paper import BENCHMARK_TITLES, METHODS

__all__ = ["FIGURE_METHODS", "draw_figures"]

#: The methods whose recorded trajectories the figures show, in this order: the default
#: learner, then the paper's SPT-DGPQ (Fig. 2 of the paper).
FIGURE_METHODS: tuple[str, ...] = ("spt-cpace", "spt-dgpq")


def draw_figures(
    out: Path, runs: Sequence[dict[str, Any]], config: ReproduceConfig, methods: Sequence[str]
) -> list[Path]:
    """Draw the figures of a reproduction into ``out/figures/`` (PNG + SVG each).

    ``learning_curves``; per benchmark ``trajectories_<benchmark>`` (state components vs time)
    and ``state_space_<benchmark>`` (the same trajectories in the state space over the task's
    sets, coloured by outcome, one panel per pair of state coordinates), each with one row
    per method of :data:`FIGURE_METHODS` that ran (seed 0), labelled by the method. PNG and
    SVG; PNG only with ``config.quick`` (the smoke run: SVG takes about as long again).

    Returns:
        The written files.
    """
    formats = ("png",) if config.quick else plots.FIGURE_FORMATS
    fig_dir = out / "figures"
    written: list[Path] = []
    curves: dict[str, dict[str, list[list[dict[str, Any]]]]] = {}
    horizons: dict[str, int] = {}
    for b in config.benchmarks:
        curves[b] = {}
        for m in methods:
            rs = [r for r in runs if r["benchmark"] == b and r["method"] == m and r.get("curve")]
            if rs:
                curves[b][m] = [r["curve"] for r in rs]
            for r in rs:
                horizons[b] = int(r["horizon"])
    if any(curves[b] for b in curves):
        written += plots.plot_learning_curves(
            curves,
            fig_dir / "learning_curves",
            titles=BENCHMARK_TITLES,
            labels={m: METHODS[m].label for m in METHODS},
            horizons=horizons,
            formats=formats,
        )
    shown = [m for m in FIGURE_METHODS if m in methods] or list(methods[:1])
    for b in config.benchmarks:
        written += _benchmark_figures(out, fig_dir, b, shown, formats)
    return written


def _trajectories(out: Path, benchmark: str, method: str) -> dict[str, Any] | None:
    """The recorded trajectories (``trajectories.json``) of a method's seed 0, or ``None``."""
    path = out / short_name(benchmark) / method / "seed0" / TRAJECTORIES_FILE
    if not path.is_file():
        return None
    data = json.loads(path.read_text(encoding="utf-8"))
    return data if data.get("trajectories") else None


def _benchmark_figures(
    out: Path, fig_dir: Path, benchmark: str, methods: Sequence[str], formats: Sequence[str]
) -> list[Path]:
    """``trajectories_<benchmark>`` and ``state_space_<benchmark>``: one row per method."""
    data = {m: d for m in methods if (d := _trajectories(out, benchmark, m)) is not None}
    if not data:
        return []
    first = next(iter(data))
    run_dir = out / short_name(benchmark) / first / "seed0"
    cfg = config_from_record(read_run_config(run_dir))
    env = make_env(cfg.env_id, cfg.reward, cfg.resolved_env_kwargs)
    try:
        inner = env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        rows = {METHODS[m].label: d["trajectories"] for m, d in data.items()}
        title = f"{BENCHMARK_TITLES.get(benchmark, benchmark)} (seed 0)"
        name = short_name(benchmark)
        written = plots.plot_method_trajectories(
            rows,
            fig_dir / f"trajectories_{name}",
            inner.state_labels,
            title=title,
            horizon=data[first].get("horizon"),
            formats=formats,
        )
        pairs = taskplots.axes_pairs(inner.task.dim, every=True)
        written += taskplots.plot_methods_state_space(
            env, rows, fig_dir / f"state_space_{name}", axes=pairs, title=title, formats=formats
        )
    finally:
        env.close()
    return written
