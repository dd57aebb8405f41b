"""State-space pictures of a reach-avoid task: its sets drawn to scale and trajectories.

A picture is a 2-D *projection* onto two chosen state coordinates ``axes = (i, j)`` (default
the first two). Sets are drawn as their exact shadows on that plane:

* a :class:`~spt_dgpq.sets.Ball` projects to a disc of the same centre and radius, and the
  ball inflated by a safety margin ``m`` to the disc of radius ``r + m``;
* a :class:`~spt_dgpq.sets.Box` projects to the rectangle of its two coordinate ranges, the
  inflated box to that rectangle with corners rounded by ``m`` (its Minkowski sum with a disc);
* a :class:`~spt_dgpq.sets.Union` projects to its members' projections;
* a set type registered with :func:`register_projection` (the pendulum's start set registers
  itself in :mod:`spt_dgpq.envs.benchmarks`) draws its own shapes;
* any other set is *sampled*, never skipped: in a 2-D state space, the region
  ``distance <= margin`` on a 201 x 201 grid (its boundary is drawn as a contour); in more
  dimensions, the projected points of ``sample()`` (and, for ``margin > 0``, points of the
  inflated bounding box with ``distance <= margin``). A set of which nothing can be drawn
  this way is drawn as the outline of its bounding box, with a warning.

:func:`projected_shapes` computes those shapes as plain data (:class:`Disc`, :class:`Rect`,
:class:`Polyline`, :class:`Cloud`, :class:`Level`); :func:`draw_task`,
:func:`draw_set` and :func:`draw_trajectory` turn them into matplotlib artists on a given
:class:`matplotlib.axes.Axes`; :class:`TaskCanvas` is an off-screen picture that renders
frames (the envs' ``render_mode="rgb_array"``) and :class:`TaskWindow` a window
(``render_mode="human"``). A projection is a shadow: a trajectory that crosses the shadow of
the unsafe set need not touch the set itself (the other coordinates may differ).

Modules: :mod:`~spt_dgpq.drawing.shapes` (projections as data), :mod:`~.artists`
(matplotlib artists on an ``Axes``) and :mod:`~.frames` (frames and windows). The package
belongs to the problem layer: it imports only :mod:`spt_dgpq.sets` and :mod:`spt_dgpq.tasks`,
and matplotlib lazily (through its object-oriented API; only :class:`TaskWindow` uses
``pyplot``, which a window needs).
"""

from __future__ import annotations

from spt_dgpq.drawing.artists import (
    OUTCOME_COLORS,
    OUTCOME_LABELS,
    PATH_COLOR,
    SET_STYLES,
    draw_set,
    draw_task,
    draw_trajectory,
    outcome_of,
)
from spt_dgpq.drawing.frames import TaskCanvas, TaskWindow, has_display
from spt_dgpq.drawing.shapes import (
    DEFAULT_AXES,
    AxesPair,
    Cloud,
    Disc,
    Level,
    Polyline,
    Projector,
    Rect,
    Shape,
    check_axes,
    projected_shapes,
    register_projection,
    view_limits,
)

__all__ = [
    "DEFAULT_AXES",
    "OUTCOME_COLORS",
    "OUTCOME_LABELS",
    "PATH_COLOR",
    "SET_STYLES",
    "AxesPair",
    "Cloud",
    "Disc",
    "Level",
    "Polyline",
    "Projector",
    "Rect",
    "Shape",
    "TaskCanvas",
    "TaskWindow",
    "check_axes",
    "draw_set",
    "draw_task",
    "draw_trajectory",
    "has_display",
    "outcome_of",
    "projected_shapes",
    "register_projection",
    "view_limits",
]
