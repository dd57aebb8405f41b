"""Matplotlib artists of a task's sets and of trajectories on a 2-D projection."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, as_real_array
from spt_dgpq._errors import ConfigError
from spt_dgpq.drawing.shapes import (
    Cloud,
    Disc,
    Level,
    Polyline,
    Rect,
    Shape,
    check_axes,
    finite_box,
    projected_shapes,
    view_limits,
)
from spt_dgpq.sets import StateSet
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "OUTCOME_COLORS",
    "OUTCOME_LABELS",
    "PATH_COLOR",
    "SET_STYLES",
    "draw_set",
    "draw_task",
    "draw_trajectory",
    "outcome_of",
    "rounded_rectangle",
]

#: Matplotlib styles of the task's sets by role (fills are opaque so that colours are exact).
SET_STYLES: dict[str, dict[str, Any]] = {
    "bounds": {"facecolor": "none", "edgecolor": "0.45", "linewidth": 0.8, "linestyle": ":"},
    "initial": {"facecolor": "#c6dbef", "edgecolor": "#2171b5", "linewidth": 1.2},
    "target": {"facecolor": "#a1d99b", "edgecolor": "#238b45", "linewidth": 1.2},
    "unsafe": {"facecolor": "#fcae91", "edgecolor": "#cb181d", "linewidth": 1.2},
    "inflated": {"facecolor": "none", "edgecolor": "#cb181d", "linewidth": 1.0, "linestyle": "--"},
}
_ZORDER = {"bounds": 0.5, "initial": 1.0, "target": 2.0, "unsafe": 3.0, "inflated": 3.5}
_SET_LABELS = {
    "bounds": "state bounds",
    "initial": "initial set",
    "target": "target",
    "unsafe": "unsafe set",
    "inflated": "unsafe set + safety margin",
}

#: Trajectory colour per episode outcome (the outcomes of
#: :class:`~spt_dgpq.analysis.evaluation.EpisodeRecord`).
OUTCOME_COLORS: dict[str, str] = {
    "success": "#1b7837",
    "collision": "#b2182b",
    "timeout": "#e66101",
    "out_of_bounds": "#5e3c99",
    "non_finite": "#404040",
}
#: Legend names of the outcomes.
OUTCOME_LABELS: dict[str, str] = {
    "success": "reached",
    "collision": "collided",
    "timeout": "timed out",
    "out_of_bounds": "left the state bounds",
    "non_finite": "non-finite state",
}
PATH_COLOR = "#08306b"


def _artists_of(ax: Any, shape: Shape, style: Mapping[str, Any], zorder: float) -> list[Any]:
    """Add one shape to ``ax`` (data coordinates) and return its artists."""
    from matplotlib import patches  # lazily: matplotlib is slow to import

    if isinstance(shape, Disc):
        return [ax.add_patch(patches.Circle(shape.center, shape.radius, zorder=zorder, **style))]
    if isinstance(shape, Rect):
        (x0, y0), (x1, y1) = shape.low, shape.high
        patch: Any
        if shape.rounding > 0.0:
            outline = rounded_rectangle(shape.low, shape.high, shape.rounding)
            patch = patches.Polygon(outline, closed=True, zorder=zorder, **style)
        else:
            patch = patches.Rectangle((x0, y0), x1 - x0, y1 - y0, zorder=zorder, **style)
        return [ax.add_patch(patch)]
    if isinstance(shape, Polyline):
        if shape.closed:
            return [
                ax.add_patch(patches.Polygon(shape.points, closed=True, zorder=zorder, **style))
            ]
        color = style.get("edgecolor", "k")
        line_style = {k: v for k, v in style.items() if k in ("linestyle", "alpha")}
        width = max(float(style.get("linewidth", 1.0)), 2.0)
        xs, ys = shape.points[:, 0], shape.points[:, 1]
        marker = "D" if shape.points.shape[0] == 1 else "None"  # a single point: a marker
        return list(
            ax.plot(xs, ys, color=color, lw=width, marker=marker, ms=5, zorder=zorder, **line_style)
        )
    if isinstance(shape, Cloud):
        fill = style.get("facecolor", "none")
        color = style.get("edgecolor", "k") if fill == "none" else fill
        pts = shape.points
        return [ax.scatter(pts[:, 0], pts[:, 1], s=2.0, color=color, linewidths=0, zorder=zorder)]
    return _level_artists(ax, shape, style, zorder)


def rounded_rectangle(
    low: tuple[float, float], high: tuple[float, float], radius: float, points: int = 33
) -> FloatArray:
    """The outline ``(n, 2)`` of ``low .. high`` grown by ``radius`` with round corners.

    That is the boundary of the rectangle's Minkowski sum with a disc of ``radius`` (every
    vertex lies exactly ``radius`` away from the rectangle); each corner is an arc sampled at
    ``points`` angles (chord error ``<= radius * (1 - cos(pi / (4 (points - 1))))``).
    """
    (x0, y0), (x1, y1) = low, high
    corners = ((x1, y0, -0.5), (x1, y1, 0.0), (x0, y1, 0.5), (x0, y0, 1.0))
    arcs = []
    for cx, cy, start in corners:  # counter-clockwise, each corner a quarter circle
        t = np.pi * (start + np.linspace(0.0, 0.5, points))
        arcs.append(np.column_stack([cx + radius * np.cos(t), cy + radius * np.sin(t)]))
    out: FloatArray = np.concatenate(arcs)
    return out


def _level_artists(ax: Any, shape: Level, style: Mapping[str, Any], zorder: float) -> list[Any]:
    out: list[Any] = []
    fill = style.get("facecolor", "none")
    if fill != "none":
        out.append(
            ax.contourf(
                shape.xs,
                shape.ys,
                shape.values,
                levels=[-np.inf, 0.0],
                colors=[fill],
                zorder=zorder,
            )
        )
    edge = style.get("edgecolor", "k")
    ls = style.get("linestyle", "-")
    out.append(
        ax.contour(
            shape.xs,
            shape.ys,
            shape.values,
            levels=[0.0],
            colors=[edge],
            linewidths=style.get("linewidth", 1.0),
            linestyles=[ls],
            zorder=zorder,
        )
    )
    return out


def draw_set(
    ax: Any,
    region: StateSet,
    axes: Sequence[int] | None = None,
    role: str = "target",
    margin: float = 0.0,
    label: str | None = None,
    **style: Any,
) -> list[Any]:
    """Draw the projection of a set (inflated by ``margin``) on ``ax``.

    Args:
        ax: A :class:`matplotlib.axes.Axes`.
        region: The set.
        axes: The projection ``(i, j)``.
        role: ``"initial"``, ``"target"``, ``"unsafe"``, ``"inflated"`` or ``"bounds"``
            (the style of :data:`SET_STYLES`).
        margin: Inflation ``>= 0``.
        label: Legend entry (given to the first artist).
        **style: Overrides of the role's style (e.g. ``facecolor="none"``).

    Returns:
        The added artists (patches, lines, scatter collections, contour sets).
    """
    if role not in SET_STYLES:
        raise ConfigError(f"role: must be one of {sorted(SET_STYLES)} (got {role!r})")
    merged = {**SET_STYLES[role], **style}
    zorder = float(merged.pop("zorder", _ZORDER[role]))
    artists: list[Any] = []
    for shape in projected_shapes(region, axes, margin):
        artists += _artists_of(ax, shape, merged, zorder)
    if label is not None and artists and hasattr(artists[0], "set_label"):
        artists[0].set_label(label)
    return artists


def draw_task(
    ax: Any,
    task: ReachAvoidTask,
    axes: Sequence[int] | None = None,
    labels: Sequence[str] | None = None,
    *,
    limits: bool = True,
    points: ArrayLike | None = None,
    equal_aspect: bool = True,
) -> dict[str, list[Any]]:
    """Draw a task's sets to scale on ``ax`` (equal aspect) and label the axes.

    The initial set, the target, the unsafe set and (when ``safety_margin > 0``) the unsafe
    set inflated by the margin (dashed), and the state bounds if any (dotted).

    Args:
        ax: A :class:`matplotlib.axes.Axes`.
        task: The task.
        axes: The projection ``(i, j)``; ``None``: the first two coordinates.
        labels: Axis labels of all ``d`` state coordinates (``None``: the task's
            ``state_labels``, ``"name [unit]"`` or ``x0, x1, ...``).
        limits: Set the axis limits to the sets (and ``points``).
        points: Projected points ``(n, 2)`` the limits must include.
        equal_aspect: One unit is as long on both axes (the picture is to scale: a ball
            looks round; the axes box takes the shape of the limits). ``False`` stretches
            the axes to the box (shapes stay exact in data coordinates).

    Returns:
        The artists per role (``"initial"``, ``"target"``, ``"unsafe"``, and ``"inflated"``
        and ``"bounds"`` when drawn).
    """
    ij = check_axes(axes, task.dim)
    out: dict[str, list[Any]] = {}
    if task.state_bounds is not None and finite_box(task.state_bounds, 0.0) is not None:
        out["bounds"] = draw_set(ax, task.state_bounds, ij, "bounds", label=_SET_LABELS["bounds"])
    out["initial"] = draw_set(ax, task.initial_set, ij, "initial", label=_SET_LABELS["initial"])
    out["target"] = draw_set(ax, task.target, ij, "target", label=_SET_LABELS["target"])
    out["unsafe"] = draw_set(ax, task.unsafe, ij, "unsafe", label=_SET_LABELS["unsafe"])
    if task.safety_margin > 0.0:
        out["inflated"] = draw_set(
            ax, task.unsafe, ij, "inflated", task.safety_margin, label=_SET_LABELS["inflated"]
        )
    names = tuple(labels) if labels is not None else task.state_labels
    if len(names) != task.dim:
        raise ConfigError(
            f"labels: expected {task.dim} axis labels, one per state coordinate (got {len(names)})"
        )
    ax.set_xlabel(names[ij[0]])
    ax.set_ylabel(names[ij[1]])
    if equal_aspect:
        ax.set_aspect("equal", adjustable="box")
    if limits:
        xlim, ylim = view_limits(task, ij, points)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
    return out


def outcome_of(record: Mapping[str, Any]) -> str:
    """The outcome of a trajectory record (keys ``outcome``, or ``reach_time`` and ``end``).

    ``"success"`` if the target was reached (``reach_time`` not ``None``), else
    ``"collision"`` (ended on the unsafe set), ``"out_of_bounds"``, ``"non_finite"`` or
    ``"timeout"``, as in :class:`~spt_dgpq.analysis.evaluation.EpisodeRecord`.
    """
    given = record.get("outcome")
    if isinstance(given, str) and given in OUTCOME_COLORS:
        return given
    if record.get("reach_time") is not None:
        return "success"
    end = record.get("end")
    if end == "unsafe":
        return "collision"
    if end in ("out_of_bounds", "non_finite"):
        return str(end)
    return "timeout"


def draw_trajectory(
    ax: Any,
    states: ArrayLike,
    axes: Sequence[int] | None = None,
    *,
    color: str = PATH_COLOR,
    reach_time: int | None = None,
    label: str | None = None,
    start_marker: bool = True,
    **style: Any,
) -> list[Any]:
    """Draw a trajectory's projection: solid up to the first reach, faint after, a start dot.

    Args:
        ax: A :class:`matplotlib.axes.Axes`.
        states: The visited states ``(t + 1, d)``, ``s_0`` first.
        axes: The projection ``(i, j)``.
        color: Line colour (e.g. ``OUTCOME_COLORS[outcome]``).
        reach_time: First step in the target (``None``: the whole line is solid).
        label: Legend entry of the main line.
        start_marker: Mark ``s_0`` with a hollow circle.
        **style: Further :meth:`~matplotlib.axes.Axes.plot` keywords of the main line.

    Returns:
        The lines: the main line (its data are the projected states up to the first reach),
        then the faint tail and the start marker when drawn.
    """
    arr = as_real_array(states, "states")
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ConfigError(f"states: expected a trajectory of shape (t + 1, d) (got {arr.shape})")
    ij = check_axes(axes, arr.shape[1])
    pts = arr[:, list(ij)]
    cut = pts.shape[0] if reach_time is None else min(int(reach_time) + 1, pts.shape[0])
    opts = {"lw": 1.2, "alpha": 0.9, "zorder": 4.0, "linestyle": "-", **style}
    lines = list(ax.plot(pts[:cut, 0], pts[:cut, 1], color=color, label=label, **opts))
    if cut < pts.shape[0]:
        tail = pts[cut - 1 :]
        lines += ax.plot(tail[:, 0], tail[:, 1], "-", color=color, lw=0.7, alpha=0.25, zorder=3.9)
    if start_marker:
        lines += ax.plot(
            pts[:1, 0], pts[:1, 1], "o", ms=4, mfc="white", mec=color, mew=1.0, zorder=4.5
        )
    return lines
