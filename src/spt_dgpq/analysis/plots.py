"""Figures of the reproduction: learning curves and Fig. 2-style trajectory plots.

Matplotlib is imported lazily inside the functions and used through its object-oriented API
(:class:`matplotlib.figure.Figure`, rendered by the Agg / SVG backends at save time), so the
functions never touch ``pyplot``'s global state or the user's interactive backend. Every
figure is saved as PNG and SVG, each written atomically (:func:`save_figure`); SVGs carry no
date and a fixed hash salt, so they are reproducible.

Inputs are plain JSON-like data (the ``curve`` and ``trajectories`` records that
:mod:`spt_dgpq.studies.reproduce` writes), so figures can be redrawn from a finished run
directory. :func:`plot_trajectories` draws one method's trajectories,
:func:`plot_method_trajectories` several methods', one row each (the reproduction's Fig. 2:
the default learner first, the paper's SPT-DGPQ beside it). The axis labels are the env's
``state_labels`` (:class:`~spt_dgpq.envs.ReachAvoidEnv`: ``"name [unit]"``).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray
from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_bytes

__all__ = [
    "FIGURE_FORMATS",
    "figure_trajectories",
    "plot_learning_curves",
    "plot_method_trajectories",
    "plot_trajectories",
    "save_figure",
]

#: Formats every figure is saved in.
FIGURE_FORMATS: tuple[str, ...] = ("png", "svg")

CurvePoint = Mapping[str, Any]


def save_figure(
    fig: Any, stem: str | os.PathLike[str], formats: Sequence[str] = FIGURE_FORMATS
) -> list[Path]:
    """Save ``fig`` as ``<stem>.png`` and ``<stem>.svg`` (``formats``), each atomically.

    Each format is rendered into memory, then written by
    :func:`~spt_dgpq._io.atomic_write_bytes` (a temporary file renamed over the target, the
    umask honoured), so a failure leaves the old file intact.

    Args:
        fig: A :class:`matplotlib.figure.Figure`.
        stem: Output path without suffix; its folder is created if needed.
        formats: Some of :data:`FIGURE_FORMATS`.

    Returns:
        The written paths.
    """
    # matplotlib (about a second to import) loads only when a figure is drawn, not with the library
    import matplotlib

    base = Path(stem)
    written: list[Path] = []
    for fmt in formats:
        buf = io.BytesIO()
        metadata = {"Date": None} if fmt == "svg" else {"Software": None}
        with matplotlib.rc_context({"svg.hashsalt": "spt-dgpq", "svg.fonttype": "path"}):
            fig.savefig(buf, format=fmt, dpi=120, metadata=metadata)
        written.append(atomic_write_bytes(base.with_name(f"{base.name}.{fmt}"), buf.getvalue()))
    return written


def _aligned(runs: Sequence[Sequence[CurvePoint]], key: str) -> tuple[Any, Any, Any]:
    """Steps common to all seeds and the mean / std of ``key`` there."""
    if not runs:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    common = set.intersection(*({int(p["step"]) for p in run} for run in runs))
    steps = np.array(sorted(common), dtype=np.float64)
    rows = []
    for run in runs:
        by_step: dict[int, Any] = {int(p["step"]): p.get(key) for p in run}
        row = []
        for s in steps:
            v = by_step[int(s)]
            row.append(math.nan if v is None else float(v))
        rows.append(row)
    values = np.asarray(rows, dtype=np.float64).reshape(len(runs), steps.shape[0])
    mean = np.nanmean(values, axis=0) if values.size else np.zeros(0)
    std = np.nanstd(values, axis=0) if values.size else np.zeros(0)
    return steps, mean, std


def plot_learning_curves(
    curves: Mapping[str, Mapping[str, Sequence[Sequence[CurvePoint]]]],
    stem: str | os.PathLike[str],
    titles: Mapping[str, str] | None = None,
    labels: Mapping[str, str] | None = None,
    horizons: Mapping[str, int] | None = None,
    formats: Sequence[str] = FIGURE_FORMATS,
) -> list[Path]:
    """Success rate and mean reach time vs training steps, one column per benchmark.

    Args:
        curves: ``curves[benchmark][method]`` is one list of checkpoint records per seed;
            a record has ``step``, ``success_rate`` (in [0, 1]) and ``mean_reach_time``.
            Lines are the mean over seeds at the steps all seeds share, bands +- one std.
        stem: Output path without suffix.
        titles: Display name per benchmark.
        labels: Display name per method.
        horizons: ``T`` per benchmark (drawn as the ``T + 1`` failure level of reach time).
        formats: The file formats (:func:`save_figure`).

    Returns:
        The written PNG and SVG paths.
    """
    # matplotlib (about a second to import) loads only when a figure is drawn, not with the library
    from matplotlib.figure import Figure

    benchmarks = list(curves)
    n = max(len(benchmarks), 1)
    fig = Figure(figsize=(4.2 * n, 6.0), layout="constrained")
    axes = fig.subplots(2, n, squeeze=False)
    for j, bench in enumerate(benchmarks):
        ax_s, ax_t = axes[0][j], axes[1][j]
        for k, (method, runs) in enumerate(curves[bench].items()):
            name = (labels or {}).get(method, method)
            color = f"C{k}"
            for ax, key, factor in ((ax_s, "success_rate", 100.0), (ax_t, "mean_reach_time", 1.0)):
                steps, mean, std = _aligned(runs, key)
                if steps.shape[0] == 0:
                    continue
                ax.plot(steps, factor * mean, color=color, marker="o", ms=3, label=name)
                if len(runs) > 1:
                    ax.fill_between(
                        steps,
                        factor * (mean - std),
                        factor * (mean + std),
                        color=color,
                        alpha=0.15,
                        linewidth=0,
                    )
        horizon = (horizons or {}).get(bench)
        if horizon is not None:
            ax_t.axhline(horizon + 1, color="0.5", lw=0.8, ls=":", label="T + 1 (failure)")
        ax_s.set_title((titles or {}).get(bench, bench))
        ax_s.set_ylabel("success rate (%)")
        ax_s.set_ylim(-3, 103)
        ax_t.set_ylabel("mean reach time (steps)")
        ax_t.set_xlabel("training steps")
        for ax in (ax_s, ax_t):
            ax.grid(True, alpha=0.3)
        if j == 0:
            ax_s.legend(fontsize=8, loc="best")
            ax_t.legend(fontsize=8, loc="best")
    fig.suptitle(
        "Learning curves (greedy policy on fixed checkpoint starts; mean ± std over seeds)"
    )
    return save_figure(fig, stem, formats)


def plot_trajectories(
    trajectories: Sequence[Mapping[str, Any]],
    stem: str | os.PathLike[str],
    labels: Sequence[str],
    title: str = "",
    horizon: int | None = None,
) -> list[Path]:
    """Distance to the target and each state component vs time (the paper's Fig. 2).

    A trajectory that reaches the target is drawn solid up to its first reach (a dot) and
    faint afterwards (training episodes end at the first reach, so the learned policy is not
    trained there; the pendulum's stable rate is about that part); one that never reaches is
    dashed. The axes are scaled to the solid and dashed parts.

    Args:
        trajectories: Records with ``states`` (``(t + 1, d)`` nested lists, ``s_0`` first),
            ``d_target`` (signed distance per state, ``<= 0`` inside the target) and
            ``reach_time`` (first step in the target or ``None``).
        stem: Output path without suffix.
        labels: Axis labels of the ``d`` state components (an env's ``state_labels``).
        title: Figure title (e.g. which learner on which task).
        horizon: ``T`` (a vertical line marks it).

    Returns:
        The written PNG and SVG paths.
    """
    fig = figure_trajectories({"": trajectories}, labels, title=title, horizon=horizon)
    return save_figure(fig, stem)


def plot_method_trajectories(
    by_method: Mapping[str, Sequence[Mapping[str, Any]]],
    stem: str | os.PathLike[str],
    labels: Sequence[str],
    title: str = "",
    horizon: int | None = None,
    formats: Sequence[str] = FIGURE_FORMATS,
) -> list[Path]:
    """:func:`plot_trajectories` of several methods: one row per method, in the given order.

    Each column (the distance, then each state component) has the same limits in every row,
    so that the methods compare at a glance.

    Args:
        by_method: Trajectory records per method label (as :func:`plot_trajectories` takes).
        stem: Output path without suffix.
        labels: Axis labels of the ``d`` state components.
        title: Figure title.
        horizon: ``T``.
        formats: The file formats (:func:`save_figure`).

    Returns:
        The written PNG and SVG paths.

    Raises:
        ConfigError: No method.
    """
    if not by_method:
        raise ConfigError("by_method: pass the trajectories of at least one method")
    fig = figure_trajectories(by_method, labels, title=title, horizon=horizon)
    return save_figure(fig, stem, formats)


def _trajectory_grid(fig: Any, n_methods: int, panels: int) -> list[list[Any]]:
    """The panels of :func:`figure_trajectories`: one list per method (one row each)."""
    if n_methods == 1:  # one method: the panels wrap to at most 3 columns
        ncols = panels if panels <= 3 else math.ceil(panels / 2)
        grid = fig.subplots(math.ceil(panels / ncols), ncols, squeeze=False)
        for extra in grid.flat[panels:]:
            extra.set_visible(False)
        return [list(grid.flat[:panels])]
    grid = fig.subplots(n_methods, panels, squeeze=False)
    return [list(row) for row in grid]


def _label_trajectory_panels(
    axes: Sequence[Any], labels: Sequence[str], head: str, horizon: int | None
) -> None:
    """Titles, axis labels, grid and the ``T`` line of one row of :func:`figure_trajectories`."""
    axes[0].axhline(0.0, color="k", lw=0.8, ls=":")
    axes[0].set_ylabel("signed distance to target")
    axes[0].set_title(f"{head}distance to target (dots: first reach)", fontsize=10)
    for c, label in enumerate(labels):
        axes[1 + c].set_ylabel(label)
        axes[1 + c].set_title(f"{head}{label}", fontsize=10)
    for ax in axes:
        ax.set_xlabel("time step")
        ax.grid(True, alpha=0.3)
        if horizon is not None:
            ax.axvline(horizon, color="0.5", lw=0.8, ls=":")


def figure_trajectories(
    by_method: Mapping[str, Sequence[Mapping[str, Any]]],
    labels: Sequence[str],
    title: str = "",
    horizon: int | None = None,
) -> Any:
    """The figure of :func:`plot_method_trajectories` (not saved).

    A single method labelled ``""`` is :func:`plot_trajectories`'s figure (no row label).
    """
    # matplotlib (about a second to import) loads only when a figure is drawn, not with the library
    from matplotlib.figure import Figure

    d = len(labels)
    panels = 1 + d
    methods = list(by_method)
    ncols = panels if len(methods) > 1 or panels <= 3 else math.ceil(panels / 2)
    nrows = len(methods) if len(methods) > 1 else math.ceil(panels / ncols)
    fig = Figure(figsize=(4.6 * ncols, 3.4 * nrows + 0.4), layout="constrained")
    rows = _trajectory_grid(fig, len(methods), panels)
    lows = np.full(panels, np.inf)
    highs = np.full(panels, -np.inf)
    reached = []
    for method, axes in zip(methods, rows, strict=True):
        drawn = [
            _draw_trajectory(axes, t, d, f"C{i % 10}", lows, highs)
            for i, t in enumerate(by_method[method])
        ]
        reached.append(sum(drawn))
        _label_trajectory_panels(axes, labels, f"{method}: " if method else "", horizon)
    for axes in rows:
        for k, ax in enumerate(axes):
            if np.isfinite(lows[k]) and np.isfinite(highs[k]):
                pad = 0.08 * max(highs[k] - lows[k], 1e-6)
                ax.set_ylim(lows[k] - pad, highs[k] + pad)
    if methods == [""]:
        n = len(by_method[""])
        what = f"{n} greedy trajectories from held-out starts, {reached[0]} reach the target"
    else:
        parts = [f"{m} {r} of {len(by_method[m])}" for m, r in zip(methods, reached, strict=True)]
        what = f"Greedy trajectories from the same held-out starts, reaching: {'; '.join(parts)}"
    head = f"{title}\n" if title else ""
    fig.suptitle(
        f"{head}{what} (solid to the first reach, faint after; dashed: never reached)",
        fontsize=10,
    )
    return fig


def _draw_trajectory(
    axes: Sequence[Any],
    traj: Mapping[str, Any],
    d: int,
    color: str,
    lows: FloatArray,
    highs: FloatArray,
) -> bool:
    """Draw one trajectory of :func:`plot_trajectories`; ``True`` if it reaches the target.

    ``lows`` and ``highs`` (one per panel) are widened in place to the drawn solid or dashed
    part.
    """
    states = np.asarray(traj["states"], dtype=np.float64).reshape(-1, d)
    dist = np.asarray(traj["d_target"], dtype=np.float64)[: states.shape[0]]
    series = [dist, *(states[:, c] for c in range(d))]
    reach = traj.get("reach_time")
    if reach is not None and 0 <= int(reach) < states.shape[0]:
        cut = int(reach) + 1
        for k, (ax, y) in enumerate(zip(axes, series, strict=True)):
            ts = np.arange(y.shape[0])
            ax.plot(ts[:cut], y[:cut], "-", color=color, lw=1.2, alpha=0.9)
            ax.plot(ts[cut - 1 :], y[cut - 1 :], "-", color=color, lw=0.7, alpha=0.25)
            ax.plot([cut - 1], [y[cut - 1]], "o", color=color, ms=3)
            lows[k] = min(lows[k], float(np.min(y[:cut])))
            highs[k] = max(highs[k], float(np.max(y[:cut])))
        return True
    for k, (ax, y) in enumerate(zip(axes, series, strict=True)):
        ax.plot(np.arange(y.shape[0]), y, "--", color=color, lw=1.0, alpha=0.8)
        lows[k] = min(lows[k], float(np.min(y)))
        highs[k] = max(highs[k], float(np.max(y)))
    return False
