"""Figures of a reproduction: learning curves, Fig. 2-style trajectories, state-space pictures."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spt_dgpq.analysis import plots, taskplots
from spt_dgpq.envs.factory import make_env
from spt_dgpq.pipeline.experiment import config_from_record
from spt_dgpq.pipeline.rundir import TRAJECTORIES_FILE, read_run_config
from spt_dgpq.studies.reproduce.config import ReproduceConfig, short_name
from spt_dgpq.studies.reproduce.paper import BENCHMARK_TITLES, METHODS

__all__ = ["draw_figures"]


def draw_figures(
    out: Path, runs: Sequence[dict[str, Any]], config: ReproduceConfig, methods: Sequence[str]
) -> list[Path]:
    """Draw the figures of a reproduction into ``out/figures/`` (PNG + SVG each).

    ``learning_curves``; per benchmark ``trajectories_<benchmark>`` (state components vs time)
    and ``state_space_<benchmark>`` (the same trajectories in the state space over the task's
    sets, coloured by outcome, one panel per pair of state coordinates).

    Returns:
        The written files.
    """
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
        )
    # Fig. 2 of the paper shows SPT-DGPQ: its trajectories when it ran, else the first method's
    traj_method = "spt-dgpq" if "spt-dgpq" in methods else methods[0]
    for b in config.benchmarks:
        path = out / short_name(b) / traj_method / "seed0" / TRAJECTORIES_FILE
        if not path.is_file():
            continue
        data = json.loads(path.read_text(encoding="utf-8"))
        trajs = data.get("trajectories", [])
        if not trajs:
            continue
        dim = len(trajs[0]["states"][0])
        title = f"{METHODS[traj_method].label} on {BENCHMARK_TITLES.get(b, b)} (seed 0)"
        written += plots.plot_trajectories(
            trajs,
            fig_dir / f"trajectories_{short_name(b)}",
            plots.state_labels(str(data.get("env_class", "")), dim),
            title=title,
            horizon=data.get("horizon"),
        )
        written += _state_space(path.parent, trajs, fig_dir / f"state_space_{short_name(b)}", title)
    return written


def _state_space(run_dir: Path, trajs: list[dict[str, Any]], stem: Path, title: str) -> list[Path]:
    """The run's trajectories in the state space of its own env (every coordinate pair)."""
    cfg = config_from_record(read_run_config(run_dir))
    env = make_env(cfg.env_id, cfg.reward, cfg.resolved_env_kwargs)
    try:
        pairs = taskplots.axes_pairs(len(trajs[0]["states"][0]), every=True)
        return taskplots.plot_state_space(env, trajs, stem, axes=pairs, title=title)
    finally:
        env.close()
