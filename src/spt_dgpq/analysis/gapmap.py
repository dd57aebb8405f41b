"""Gap maps: learned minus exact minimum reach time over a grid of starts (2-D tasks)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._checks import BoolArray, FloatArray, as_real_array, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis._figures import (
    component_labels,
    figure_legend,
    new_figure,
    suptitle,
    unwrap_task,
)
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.analysis.plots import save_figure
from spt_dgpq.drawing import AxesPair, draw_set
from spt_dgpq.oracle import min_reach_times

__all__ = [
    "GAP_STATUSES",
    "GapGrid",
    "compute_gap_grids",
    "figure_gap_map",
    "gap_grid",
    "plot_gap_map",
]

#: Cell states of a gap map: gap known (``ok``), gap against the oracle's best sequence
#: (``unproved``: optimality not proved), learned policy failed where the target is
#: reachable (``failed``), no admissible sequence within ``T`` (``infeasible``, proved),
#: the oracle found none and proved nothing (``unknown``), not an admissible start
#: (``outside``: outside the initial set, in the target or the inflated unsafe set).
GAP_STATUSES: tuple[str, ...] = ("ok", "unproved", "failed", "infeasible", "unknown", "outside")
_STATUS_COLORS = {"failed": "#b2182b", "infeasible": "0.55", "unknown": "0.82"}
_STATUS_LABELS = {
    "unproved": "optimum not proved (gap to the best sequence found)",
    "failed": "learned policy failed (target reachable)",
    "infeasible": "infeasible: no admissible sequence within T",
    "unknown": "oracle found no sequence, proved nothing",
}


@dataclass(frozen=True, eq=False)
class GapGrid:
    """Learned minus optimal reach time over a grid of starts (cell ``[iy, ix]``).

    Attributes:
        xs: Cell centres along the first projected coordinate ``(nx,)``.
        ys: Cell centres along the second ``(ny,)``.
        learned: Learned reach time ``(ny, nx)`` (NaN: not reached or not a start).
        optimal: Exact minimum reach time, or the best sequence found when not proved
            (NaN: none).
        gap: ``learned - optimal`` on ``ok`` and ``unproved`` cells, NaN elsewhere.
        status: One of :data:`GAP_STATUSES` per cell.
        axes: The state coordinates of ``xs`` and ``ys``.
    """

    xs: FloatArray
    ys: FloatArray
    learned: FloatArray
    optimal: FloatArray
    gap: FloatArray
    status: NDArray[np.str_]
    axes: AxesPair = (0, 1)

    def counts(self) -> dict[str, int]:
        """Cells per status (every status of :data:`GAP_STATUSES`)."""
        return {s: int(np.sum(self.status == s)) for s in GAP_STATUSES}


def gap_grid(
    xs: ArrayLike,
    ys: ArrayLike,
    learned: ArrayLike,
    optimal: ArrayLike,
    proved: ArrayLike,
    admissible: ArrayLike,
    axes: AxesPair = (0, 1),
) -> GapGrid:
    """Classify the cells of a gap map and compute the gaps.

    Args:
        xs: Cell centres ``(nx,)``.
        ys: Cell centres ``(ny,)``.
        learned: Learned reach time per cell ``(ny, nx)``, NaN where the policy failed.
        optimal: Oracle reach time per cell, NaN where it found no sequence.
        proved: Whether the oracle's answer is proved (optimal, or infeasible).
        admissible: Whether the cell's centre is an admissible start.
        axes: The coordinates of ``xs`` and ``ys``.

    Returns:
        The :class:`GapGrid`.

    Raises:
        ConfigError: Shapes that do not match ``(len(ys), len(xs))``.
    """
    x = as_real_array(xs, "xs").reshape(-1)
    y = as_real_array(ys, "ys").reshape(-1)
    shape = (y.shape[0], x.shape[0])
    lt = as_real_array(learned, "learned")
    opt = as_real_array(optimal, "optimal")
    pr: BoolArray = np.asarray(proved, dtype=bool)
    adm: BoolArray = np.asarray(admissible, dtype=bool)
    for name, arr in (("learned", lt), ("optimal", opt), ("proved", pr), ("admissible", adm)):
        if arr.shape != shape:
            raise ConfigError(f"{name}: expected shape {shape} (ny, nx) (got {arr.shape})")
    status = np.full(shape, "outside", dtype="<U10")
    found = ~np.isnan(opt)
    status[adm & ~found & pr] = "infeasible"
    status[adm & ~found & ~pr] = "unknown"
    status[adm & found & np.isnan(lt)] = "failed"
    status[adm & found & ~np.isnan(lt)] = np.where(pr, "ok", "unproved")[
        adm & found & ~np.isnan(lt)
    ]
    known = (status == "ok") | (status == "unproved")
    gap = np.where(known, lt - opt, np.nan)
    learned_out = np.where(adm, lt, np.nan)
    return GapGrid(x, y, learned_out, np.where(adm, opt, np.nan), gap, status, axes)


def _cell_centres(lo: float, hi: float, n: int) -> FloatArray:
    if hi <= lo or n == 1:
        return np.array([0.5 * (lo + hi)])
    width = (hi - lo) / n
    return np.asarray(lo + width * (np.arange(n) + 0.5), dtype=np.float64)


def compute_gap_grids(
    env: Any,
    policies: Mapping[str, Any],
    *,
    resolution: int | tuple[int, int] = 15,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    jobs: int = 1,
    max_nodes: int = 1_000_000,
) -> dict[str, GapGrid]:
    """Gap maps of several policies over one grid of starts (the oracle runs once).

    Args:
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv` with a 2-D state.
        policies: Policies (SB3-style ``predict``) per method label.
        resolution: Cells per side (or ``(nx, ny)``); a degenerate side gets one cell.
        bounds: ``(low, high)`` of the grid; ``None``: the initial set's bounding box.
        jobs: Worker processes of the oracle.
        max_nodes: The oracle's node budget per start.

    Returns:
        One :class:`GapGrid` per policy label.

    Raises:
        ConfigError: A task that is not 2-D, no admissible cell, or bad settings.
    """
    task, inner = unwrap_task(env)
    if inner is None or task.dim != 2:
        raise ConfigError(
            f"env: the gap map needs an env with a 2-D state (got dimension {task.dim})"
        )
    nx, ny = (resolution, resolution) if isinstance(resolution, int) else resolution
    nx, ny = integer(nx, "resolution", 1), integer(ny, "resolution", 1)
    lo, hi = task.initial_set.bounding_box() if bounds is None else bounds
    lo, hi = as_real_array(lo, "bounds"), as_real_array(hi, "bounds")
    if lo.shape != (2,) or hi.shape != (2,) or not np.all(np.isfinite([lo, hi])):
        raise ConfigError(
            f"bounds: expected finite (low, high) corners of shape (2,) (got {lo}, {hi})"
        )
    xs = _cell_centres(float(lo[0]), float(hi[0]), nx)
    ys = _cell_centres(float(lo[1]), float(hi[1]), ny)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    adm = (
        np.asarray(task.initial_set.contains(pts), dtype=bool)
        & (np.asarray(task.target_distance(pts)) > 0.0)
        & ~np.asarray(task.is_unsafe(pts), dtype=bool)
    )
    if not np.any(adm):
        raise ConfigError("bounds: no cell centre of the grid is an admissible start")
    results = min_reach_times(inner, pts[adm], jobs=jobs, max_nodes=max_nodes)
    optimal = np.full(pts.shape[0], np.nan)
    proved = np.zeros(pts.shape[0], dtype=bool)
    optimal[adm] = [np.nan if r.steps is None else r.steps for r in results]
    proved[adm] = [r.proved for r in results]
    shape = gx.shape
    out: dict[str, GapGrid] = {}
    for name, policy in policies.items():
        res = evaluate(policy, inner, starts=pts[adm], stability=False)
        learned = np.full(pts.shape[0], np.nan)
        learned[adm] = [
            np.nan if r.reach_time is None or r.outcome != "success" else r.reach_time
            for r in res.records
        ]
        out[name] = gap_grid(
            xs,
            ys,
            learned.reshape(shape),
            optimal.reshape(shape),
            proved.reshape(shape),
            adm.reshape(shape),
        )
    return out


def _edges(centres: FloatArray, other: FloatArray) -> FloatArray:
    if centres.shape[0] > 1:
        w = float(centres[1] - centres[0])
    else:
        span = float(other[-1] - other[0]) if other.shape[0] > 1 else 1.0
        w = max(0.05 * span, 1e-3)
    return np.concatenate([centres - 0.5 * w, centres[-1:] + 0.5 * w])


def figure_gap_map(
    grid: GapGrid,
    env_or_task: Any,
    *,
    labels: Sequence[str] | None = None,
    title: str = "",
) -> Any:
    """The figure of :func:`plot_gap_map` (not saved)."""
    task, env = unwrap_task(env_or_task)
    names = component_labels(task, env, labels)
    ex, ey = _edges(grid.xs, grid.ys), _edges(grid.ys, grid.xs)
    ratio = float(ey[-1] - ey[0]) / float(ex[-1] - ex[0])
    fig = new_figure(1, 1, 6.4, float(np.clip(5.0 * ratio, 2.6, 6.0)))
    ax = fig.subplots()
    gap = np.ma.masked_invalid(grid.gap)
    finite = grid.gap[np.isfinite(grid.gap)]
    vmax = max(float(finite.max()) if finite.size else 1.0, 1.0)
    vmin = min(float(finite.min()) if finite.size else 0.0, 0.0)
    mesh = ax.pcolormesh(ex, ey, gap, cmap="viridis", vmin=vmin, vmax=vmax, zorder=1)
    mesh.set_gid("gap")
    fig.colorbar(mesh, ax=ax, label="learned − optimal reach time (steps)")
    handles = _status_marks(ax, grid, ex, ey)
    iy, ix = np.nonzero(grid.status == "unproved")
    if iy.size:
        ax.plot(grid.xs[ix], grid.ys[iy], "k.", ms=3, zorder=2, label=_STATUS_LABELS["unproved"])
    for role, region in (("target", task.target), ("unsafe", task.unsafe)):
        draw_set(ax, region, grid.axes, role, facecolor="none", linewidth=1.5, zorder=3)
    if task.safety_margin > 0.0:
        draw_set(ax, task.unsafe, grid.axes, "inflated", task.safety_margin, zorder=3)
    draw_set(ax, task.initial_set, grid.axes, "initial", facecolor="none", zorder=3)
    ax.set_xlim(float(ex[0]), float(ex[-1]))
    ax.set_ylim(float(ey[0]), float(ey[-1]))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(names[grid.axes[0]])
    ax.set_ylabel(names[grid.axes[1]])
    figure_legend(fig, ax, handles)
    c = grid.counts()
    mean = f"mean gap {float(np.mean(finite)):.2f} steps" if finite.size else "no gap known"
    head = f"{title}\n" if title else ""
    suptitle(
        fig,
        f"{head}Learned minus exact minimum reach time over {c['ok'] + c['unproved']} starts "
        f"({mean}); {c['failed']} failed, {c['infeasible']} infeasible",
    )
    return fig


def _status_marks(ax: Any, grid: GapGrid, ex: FloatArray, ey: FloatArray) -> list[Any]:
    """Colour the failed, infeasible and unknown cells over the gap; their legend handles."""
    # matplotlib (about a second to import) loads only when a figure is drawn, not with the library
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    kinds = [s for s in ("failed", "infeasible", "unknown") if np.any(grid.status == s)]
    handles: list[Any] = []
    if kinds:
        code = np.full(grid.status.shape, np.nan)
        for k, s in enumerate(kinds):
            code[grid.status == s] = k
        cmap = ListedColormap([_STATUS_COLORS[s] for s in kinds])
        marks = ax.pcolormesh(
            ex,
            ey,
            np.ma.masked_invalid(code),
            cmap=cmap,
            vmin=-0.5,
            vmax=len(kinds) - 0.5,
            zorder=1,
        )
        marks.set_gid("status")
        handles += [Patch(color=_STATUS_COLORS[s], label=_STATUS_LABELS[s]) for s in kinds]
    return handles


def plot_gap_map(
    grid: GapGrid,
    env_or_task: Any,
    stem: str | os.PathLike[str],
    *,
    labels: Sequence[str] | None = None,
    title: str = "",
) -> list[Path]:
    """Draw a :class:`GapGrid` over the task's sets (outlines) and save it (PNG + SVG).

    Returns:
        The written paths.
    """
    return save_figure(figure_gap_map(grid, env_or_task, labels=labels, title=title), stem)
