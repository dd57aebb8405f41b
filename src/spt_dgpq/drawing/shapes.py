"""Projections of sets onto two state coordinates, as plain data (no matplotlib).

See :mod:`spt_dgpq.drawing` for which set projects to which shape.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray
from spt_dgpq._errors import ConfigError
from spt_dgpq.sets import Ball, Box, StateSet, Union, describe_set
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "DEFAULT_AXES",
    "AxesPair",
    "Cloud",
    "Disc",
    "Level",
    "Polyline",
    "Projector",
    "Rect",
    "Shape",
    "check_axes",
    "finite_box",
    "projected_shapes",
    "register_projection",
    "shape_bounds",
    "view_limits",
]

#: Two state coordinates ``(i, j)`` shown on the horizontal and vertical axis.
AxesPair: TypeAlias = tuple[int, int]
#: The projection used unless one is chosen: the first two state coordinates.
DEFAULT_AXES: AxesPair = (0, 1)

_SAMPLES = 4000
_GRID = 201


@dataclass(frozen=True, eq=False)
class Disc:
    """A disc: the projection of a ball (``radius`` includes any safety margin)."""

    center: tuple[float, float]
    radius: float


@dataclass(frozen=True, eq=False)
class Rect:
    """An axis-aligned rectangle ``low .. high``; ``rounding`` rounds its corners outwards.

    A box inflated by a margin ``m`` is ``Rect(low, high, rounding=m)``: the rectangle
    ``low - m .. high + m`` with corners rounded by ``m``.
    """

    low: tuple[float, float]
    high: tuple[float, float]
    rounding: float = 0.0


@dataclass(frozen=True, eq=False)
class Polyline:
    """A curve through ``points`` ``(n, 2)``; ``closed`` makes it a filled polygon."""

    points: FloatArray
    closed: bool = False


@dataclass(frozen=True, eq=False)
class Cloud:
    """Projected sample points ``(n, 2)`` of a set without a known projection."""

    points: FloatArray


@dataclass(frozen=True, eq=False)
class Level:
    """The region ``values <= 0`` of a grid (``values[iy, ix]`` at ``(xs[ix], ys[iy])``)."""

    xs: FloatArray
    ys: FloatArray
    values: FloatArray


Shape: TypeAlias = Disc | Rect | Polyline | Cloud | Level
#: ``projector(region, axes, margin)`` -> the shapes, or ``None`` to fall back to sampling.
Projector: TypeAlias = Callable[[Any, AxesPair, float], "list[Shape] | None"]
_PROJECTORS: dict[type, Projector] = {}


def register_projection(cls: type, projector: Projector) -> None:
    """Teach :func:`projected_shapes` the exact projection of a set type (and subclasses).

    Args:
        cls: The set class.
        projector: ``projector(region, axes, margin)`` returning a list of shapes on the
            plane of ``axes`` for the set inflated by ``margin``, or ``None`` when it has no
            exact answer for these arguments (the set is then sampled).

    Raises:
        ConfigError: ``cls`` is not a class or ``projector`` is not callable.
    """
    if not isinstance(cls, type):
        raise ConfigError(f"cls: expected a set class (got {cls!r})")
    if not callable(projector):
        raise ConfigError(f"projector: must be callable (got {projector!r})")
    _PROJECTORS[cls] = projector


def check_axes(axes: Sequence[int] | None, dim: int) -> AxesPair:
    """Validate a projection ``(i, j)`` for a ``dim``-dimensional state (``None``: default).

    Raises:
        ConfigError: Not two distinct integer coordinates in ``0 .. dim - 1``.
    """
    if dim < 2:
        raise ConfigError(
            f"axes: a state-space picture needs a state of dimension >= 2 (got {dim})"
        )
    if axes is None:
        return DEFAULT_AXES
    try:
        i, j = (int(a) for a in axes)
    except (TypeError, ValueError):
        raise ConfigError(f"axes: expected two state coordinates (i, j) (got {axes!r})") from None
    if isinstance(axes, str) or any(isinstance(a, bool) for a in axes):
        raise ConfigError(f"axes: expected two state coordinates (i, j) (got {axes!r})")
    if i == j or not (0 <= i < dim and 0 <= j < dim):
        raise ConfigError(
            f"axes: must be two different coordinates in 0 .. {dim - 1} (got {tuple(axes)!r})"
        )
    return (i, j)


def _ball(region: Ball, axes: AxesPair, margin: float) -> list[Shape]:
    c = region.center[list(axes)]
    return [Disc((float(c[0]), float(c[1])), region.radius + margin)]


def _box(region: Box, axes: AxesPair, margin: float) -> list[Shape]:
    lo, hi = region.low[list(axes)], region.high[list(axes)]
    return [Rect((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])), margin)]


def _union(region: Union, axes: AxesPair, margin: float) -> list[Shape]:
    out: list[Shape] = []
    for member in region.members:
        out += projected_shapes(member, axes, margin)
    return out


register_projection(Ball, _ball)
register_projection(Box, _box)
register_projection(Union, _union)


def finite_box(region: StateSet, margin: float) -> tuple[FloatArray, FloatArray] | None:
    """The bounding box of ``region`` widened by ``margin``; ``None`` if not finite."""
    try:
        lo, hi = (np.asarray(v, dtype=np.float64) for v in region.bounding_box())
    except (NotImplementedError, ConfigError, ValueError, TypeError):
        return None
    if lo.shape != (region.dim,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None
    return lo - margin, hi + margin


def _grid_level(region: StateSet, margin: float, samples: int, grid: int) -> list[Shape]:
    """2-D states: ``distance - margin`` on a grid over the (inflated, padded) bounding box."""
    box = finite_box(region, margin)
    if box is None:
        return []
    lo, hi = box
    pad = 0.05 * np.maximum(hi - lo, 1e-9)
    xs = np.linspace(lo[0] - pad[0], hi[0] + pad[0], grid)
    ys = np.linspace(lo[1] - pad[1], hi[1] + pad[1], grid)
    gx, gy = np.meshgrid(xs, ys)
    values = np.asarray(region.distance(np.stack([gx.ravel(), gy.ravel()], axis=1)))
    values = values.reshape(gy.shape) - margin
    if np.any(values <= 0.0):
        return [Level(xs, ys, values)]
    return []  # thinner than a grid cell: drawn by its samples


def _sampled(region: StateSet, axes: AxesPair, margin: float, samples: int) -> list[Shape]:
    """Projected points of the set (``sample()``) and of its inflation by ``margin``."""
    rng = np.random.default_rng(0)  # pictures are reproducible
    parts: list[FloatArray] = []
    try:
        parts.append(
            np.asarray(region.sample(rng, samples), dtype=np.float64).reshape(-1, region.dim)
        )
    except (NotImplementedError, ConfigError, ValueError):
        pass
    box = finite_box(region, margin) if margin > 0.0 else None
    if box is not None:
        cand = box[0] + (box[1] - box[0]) * rng.random((8 * samples, region.dim))
        parts.append(cand[np.asarray(region.distance(cand)) <= margin])
    pts = np.concatenate(parts) if parts else np.empty((0, region.dim))
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    return [Cloud(pts[:, list(axes)])] if pts.shape[0] else []


def projected_shapes(
    region: StateSet,
    axes: Sequence[int] | None = None,
    margin: float = 0.0,
    *,
    samples: int = _SAMPLES,
    grid: int = _GRID,
) -> list[Shape]:
    """The shapes of the projection of ``{x : distance(x) <= margin}`` onto ``axes``.

    Args:
        region: Any :class:`~spt_dgpq.sets.StateSet`.
        axes: The two state coordinates ``(i, j)`` (``None``: the first two).
        margin: Inflation ``>= 0`` (the task's safety margin for the unsafe set).
        samples: Sample points for sets drawn by sampling (more than two dimensions).
        grid: Grid points per side for sets drawn by sampling in a 2-D state space.

    Returns:
        A non-empty list of shapes (see the module docstring for which ones).
    """
    ij = check_axes(axes, region.dim)
    for cls in type(region).__mro__:
        projector = _PROJECTORS.get(cls)
        if projector is not None:
            shapes = projector(region, ij, float(margin))
            if shapes is not None:
                return shapes
            break
    shapes = _grid_level(region, margin, samples, grid) if region.dim == 2 else []
    if not shapes:
        shapes = _sampled(region, ij, margin, samples)
    if shapes:
        return shapes
    box = finite_box(region, margin)
    if box is None:
        raise ConfigError(
            f"set: cannot draw {describe_set(region)} (no samples, no finite bounding box); "
            "register its projection with spt_dgpq.drawing.register_projection"
        )
    warnings.warn(
        f"set: no point of {describe_set(region)} found by sampling; drawn as its bounding "
        "box (register its projection with spt_dgpq.drawing.register_projection)",
        UserWarning,
        stacklevel=2,
    )
    lo, hi = box[0][list(ij)], box[1][list(ij)]
    return [Rect((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])))]


def shape_bounds(shape: Shape) -> tuple[FloatArray, FloatArray]:
    """The ``(low, high)`` corners ``(2,)`` of a shape's bounding rectangle."""
    if isinstance(shape, Disc):
        c = np.asarray(shape.center)
        return c - shape.radius, c + shape.radius
    if isinstance(shape, Rect):
        return np.asarray(shape.low) - shape.rounding, np.asarray(shape.high) + shape.rounding
    if isinstance(shape, Level):
        inside = shape.values <= 0.0
        ys, xs = shape.ys[np.any(inside, axis=1)], shape.xs[np.any(inside, axis=0)]
        return np.array([xs.min(), ys.min()]), np.array([xs.max(), ys.max()])
    pts = shape.points
    return pts.min(axis=0), pts.max(axis=0)


def view_limits(
    task: ReachAvoidTask,
    axes: Sequence[int] | None = None,
    points: ArrayLike | None = None,
    pad: float = 0.08,
    box_ratio: float | None = None,
    min_ratio: float = 0.25,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis limits ``(xlim, ylim)`` showing the task's sets and ``points`` (``(n, 2)``).

    Args:
        task: The task (initial set, target, unsafe set inflated by the margin).
        axes: The projection.
        points: Extra projected points to include (e.g. trajectories).
        pad: Fraction of the span added on each side.
        box_ratio: Height / width of the axes box in display units: the shorter range is
            widened (about its centre) so that one unit is as long on both axes.
        min_ratio: Without ``box_ratio``, the shorter range is widened to at least this
            fraction of the longer one (a to-scale picture of a flat task stays readable).
    """
    ij = check_axes(axes, task.dim)
    lows, highs = [], []
    parts = ((task.initial_set, 0.0), (task.target, 0.0), (task.unsafe, task.safety_margin))
    for region, margin in parts:
        for shape in projected_shapes(region, ij, margin):
            lo, hi = shape_bounds(shape)
            lows.append(lo)
            highs.append(hi)
    if points is not None:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if pts.shape[0]:
            lows.append(pts.min(axis=0))
            highs.append(pts.max(axis=0))
    lo, hi = np.min(lows, axis=0), np.max(highs, axis=0)
    span = np.maximum(hi - lo, 1e-6 * np.maximum(np.max(np.abs(hi)), 1.0))
    if box_ratio is not None:
        want = np.array([max(span[0], span[1] / box_ratio), max(span[1], span[0] * box_ratio)])
    else:
        want = np.maximum(span, min_ratio * span[::-1])
    mid = 0.5 * (lo + hi)
    half = 0.5 * want * (1.0 + 2.0 * pad)
    lo, hi = mid - half, mid + half
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))
