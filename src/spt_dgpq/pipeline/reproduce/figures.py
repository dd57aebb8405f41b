"""Figures of a reproduction: learning curves and Fig. 2-style trajectories."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spt_dgpq.analysis import plots
from spt_dgpq.pipeline.reproduce.config import ReproduceConfig, short_name
from spt_dgpq.pipeline.reproduce.paper import BENCHMARK_TITLES, METHODS
from spt_dgpq.pipeline.rundir import TRAJECTORIES_FILE

__all__ = ["draw_figures"]


def draw_figures(
    out: Path, runs: Sequence[dict[str, Any]], config: ReproduceConfig, methods: Sequence[str]
) -> list[Path]:
    """Draw ``figures/learning_curves`` and ``figures/trajectories_<benchmark>`` (PNG + SVG).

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
        written += plots.plot_trajectories(
            trajs,
            fig_dir / f"trajectories_{short_name(b)}",
            plots.state_labels(str(data.get("env_class", "")), dim),
            title=f"{METHODS[traj_method].label} on {BENCHMARK_TITLES.get(b, b)} (seed 0)",
            horizon=data.get("horizon"),
        )
    return written
