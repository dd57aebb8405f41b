"""Frames (``render_mode="rgb_array"``) and windows (``"human"``) of a task and a trajectory."""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.drawing.artists import OUTCOME_COLORS, OUTCOME_LABELS, PATH_COLOR, draw_task
from spt_dgpq.drawing.shapes import check_axes, view_limits
from spt_dgpq.tasks import ReachAvoidTask

__all__ = ["TaskCanvas", "TaskWindow", "has_display"]


def has_display() -> bool:
    """Whether a window can be opened (on Linux/BSD: ``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class _Picture:
    """The task drawn once on a figure; the trajectory so far is updated per frame.

    The limits keep one unit equally long on both axes (for the axes box's shape at
    construction) and grow when the trajectory leaves them.
    """

    def __init__(
        self,
        fig: Any,
        task: ReachAvoidTask,
        axes: Sequence[int] | None,
        labels: Sequence[str] | None,
        title: str,
        animated: bool = False,
    ) -> None:
        self.task = task
        self.axes = check_axes(axes, task.dim)
        self.title = title
        self.fig = fig
        self.ax = fig.add_subplot()
        fig.subplots_adjust(left=0.15, right=0.97, bottom=0.11, top=0.93)
        pos = self.ax.get_position()
        width, height = fig.get_size_inches()
        self.box_ratio = float(pos.height * height / (pos.width * width))
        draw_task(self.ax, task, self.axes, labels, limits=False, equal_aspect=False)
        self.limits = view_limits(task, self.axes, box_ratio=self.box_ratio)
        self.ax.set_xlim(*self.limits[0])
        self.ax.set_ylim(*self.limits[1])
        self.ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
        kw = {"animated": animated}
        (self.path,) = self.ax.plot([], [], "-", color=PATH_COLOR, lw=1.5, zorder=5, **kw)
        (self.start,) = self.ax.plot([], [], "o", ms=5, mfc="white", mec=PATH_COLOR, zorder=6, **kw)
        (self.head,) = self.ax.plot([], [], "o", ms=6, color=PATH_COLOR, zorder=7, **kw)
        self.text = self.ax.text(
            0.5, 1.01, "", transform=self.ax.transAxes, ha="center", va="bottom", fontsize=9, **kw
        )
        self.dynamic = (self.path, self.start, self.head, self.text)

    def update(
        self, states: ArrayLike, step: int | None = None, outcome: str | None = None
    ) -> bool:
        """Show ``states``; returns whether the limits changed (the background must be redrawn)."""
        pts = np.asarray(states, dtype=np.float64).reshape(-1, self.task.dim)[:, list(self.axes)]
        color = OUTCOME_COLORS.get(outcome or "", PATH_COLOR)
        self.path.set_color(color)
        self.head.set_color(color)
        self.start.set_markeredgecolor(color)
        self.path.set_data(pts[:, 0], pts[:, 1])
        self.start.set_data(pts[:1, 0], pts[:1, 1])
        self.head.set_data(pts[-1:, 0], pts[-1:, 1])
        parts = [self.title] if self.title else []
        if step is not None:
            parts.append(f"t = {step}")
        if outcome is not None:
            parts.append(OUTCOME_LABELS.get(outcome, outcome))
        self.text.set_text(" · ".join(parts))
        (x0, x1), (y0, y1) = self.limits
        finite = pts[np.all(np.isfinite(pts), axis=1)]
        if finite.shape[0] == 0:
            return False
        (lx, ly), (hx, hy) = finite.min(axis=0), finite.max(axis=0)
        if lx >= x0 and hx <= x1 and ly >= y0 and hy <= y1:
            return False
        self.limits = view_limits(self.task, self.axes, finite, box_ratio=self.box_ratio)
        self.ax.set_xlim(*self.limits[0])
        self.ax.set_ylim(*self.limits[1])
        return True


class TaskCanvas:
    """An off-screen picture of a task: RGB frames of the projection and a trajectory so far.

    The sets, axes and legend are drawn once (and again only when the limits grow); each
    :meth:`frame` draws the trajectory (a line), its start (hollow dot) and the current state
    (filled dot) over that background, coloured by the outcome once known. One unit is
    equally long on both axes; the limits show the sets and grow when the trajectory leaves
    them.

    Args:
        task: The task.
        axes: The projection ``(i, j)`` (``None``: the first two coordinates).
        size: Frame ``(width, height)`` in pixels.
        labels: Axis labels of the ``d`` state coordinates (``None``: the task's ``state_labels``).
        title: Title prefix (e.g. the env's name).
    """

    def __init__(
        self,
        task: ReachAvoidTask,
        axes: Sequence[int] | None = None,
        size: tuple[int, int] = (480, 480),
        labels: Sequence[str] | None = None,
        title: str = "",
    ) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazily: slow import
        from matplotlib.figure import Figure

        width, height = (int(v) for v in size)
        if width < 64 or height < 64:
            raise ConfigError(f"size: frames need at least 64 x 64 pixels (got {size!r})")
        dpi = 100
        fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas: Any = FigureCanvasAgg(fig)
        self.picture = _Picture(fig, task, axes, labels, title, animated=True)
        self.size = (width, height)
        self._background: Any = None

    @property
    def figure(self) -> Any:
        """The :class:`matplotlib.figure.Figure`."""
        return self.picture.fig

    @property
    def ax(self) -> Any:
        """The :class:`matplotlib.axes.Axes` the task is drawn on."""
        return self.picture.ax

    def frame(
        self, states: ArrayLike, step: int | None = None, outcome: str | None = None
    ) -> NDArray[np.uint8]:
        """An RGB frame ``(height, width, 3)`` (uint8) with the trajectory ``states``.

        Args:
            states: The states so far ``(t + 1, d)``, the current one last.
            step: Shown in the title (``t = step``).
            outcome: Colours the trajectory (:data:`OUTCOME_COLORS`) and names the outcome.
        """
        if self.picture.update(states, step, outcome) or self._background is None:
            self.canvas.draw()  # the animated (trajectory) artists are left out
            self._background = self.canvas.copy_from_bbox(self.figure.bbox)
        else:
            self.canvas.restore_region(self._background)
        for artist in self.picture.dynamic:
            self.ax.draw_artist(artist)
        rgba = np.asarray(self.canvas.buffer_rgba())
        return np.array(rgba[..., :3], dtype=np.uint8)


class TaskWindow:
    """A matplotlib window showing a task and a trajectory so far (``render_mode="human"``).

    Without a display (see :func:`has_display`) or with a non-interactive matplotlib backend,
    it warns once and draws nothing.

    Args:
        task: The task.
        axes: The projection ``(i, j)``.
        labels: Axis labels of the ``d`` state coordinates (``None``: the task's ``state_labels``).
        title: Title prefix.
        fps: Frames per second (the window pauses ``1 / fps`` s per frame).
    """

    _NON_INTERACTIVE = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})

    def __init__(
        self,
        task: ReachAvoidTask,
        axes: Sequence[int] | None = None,
        labels: Sequence[str] | None = None,
        title: str = "",
        fps: float = 20.0,
    ) -> None:
        self.task = task
        self.axes = check_axes(axes, task.dim)
        self.labels = labels
        self.title = title
        self.pause = 1.0 / max(float(fps), 1e-3)
        self._picture: _Picture | None = None
        self._plt: Any = None
        self.active = True

    def _open(self) -> bool:
        if not has_display():
            self._disable("no display (DISPLAY / WAYLAND_DISPLAY unset)")
            return False
        import matplotlib.pyplot as plt  # lazily, and only here: a window needs pyplot

        if plt.get_backend().lower() in self._NON_INTERACTIVE:
            self._disable(f"matplotlib backend {plt.get_backend()!r} is not interactive")
            return False
        self._plt = plt
        fig = plt.figure(figsize=(5.5, 5.0))
        self._picture = _Picture(fig, self.task, self.axes, self.labels, self.title)
        fig.show()
        return True

    def _disable(self, why: str) -> None:
        self.active = False
        warnings.warn(
            f"render_mode='human': {why}; nothing is shown (use render_mode='rgb_array' to get "
            "frames, e.g. for gymnasium.wrappers.RecordVideo)",
            UserWarning,
            stacklevel=4,
        )

    def show(self, states: ArrayLike, step: int | None = None, outcome: str | None = None) -> None:
        """Draw the trajectory ``states`` (no-op without a display)."""
        if not self.active or (self._picture is None and not self._open()):
            return
        assert self._picture is not None
        self._picture.update(states, step, outcome)
        self._picture.fig.canvas.draw_idle()
        self._plt.pause(self.pause)

    def close(self) -> None:
        """Close the window."""
        if self._picture is not None and self._plt is not None:
            self._plt.close(self._picture.fig)
        self._picture = None
