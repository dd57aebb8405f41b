"""Shared helpers of the state-space figures (:mod:`~spt_dgpq.analysis.taskplots`).

Labels: :func:`component_labels` (the axes: the env's or the task's ``state_labels``,
``"name [unit]"``), :func:`policy_label` and :func:`slug` (a method's name and its file-name
part). Panels: each has its own view (:func:`panel_view`): drawn to scale (one unit equally
long on both axes) when its height / width ratio lies within :data:`TO_SCALE_RATIOS`, else
with one scale per axis (marked "axes not to scale"); :func:`panel_figure` gives each column
of panels a width that fits its ratio, so no panel is squashed into a strip.
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np

from spt_dgpq._checks import FloatArray, as_real_array
from spt_dgpq._errors import ConfigError
from spt_dgpq.drawing import OUTCOME_COLORS, OUTCOME_LABELS, AxesPair, check_axes, view_limits
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "TO_SCALE_RATIOS",
    "AxesArg",
    "PanelView",
    "Record",
    "apply_view",
    "axes_pairs",
    "component_labels",
    "env_name",
    "figure_legend",
    "line_handle",
    "new_figure",
    "outcome_summary",
    "panel_figure",
    "panel_view",
    "policy_label",
    "shown_points",
    "slug",
    "suptitle",
    "trajectory_states",
    "unwrap_task",
]

#: A trajectory record (``states``, ``reach_time``, ``end`` or ``outcome``).
Record: TypeAlias = Mapping[str, Any]
#: One projection ``(i, j)``, several, or ``None``.
AxesArg: TypeAlias = Sequence[int] | Sequence[Sequence[int]] | None
#: Height / width ratios of the shown region that a panel draws to scale; outside them the
#: panel has one scale per axis and an ordinary box (:data:`_STRETCHED_RATIO`).
TO_SCALE_RATIOS: tuple[float, float] = (1 / 3, 2.0)
_STRETCHED_RATIO = 0.75
_NOT_TO_SCALE = "axes not to scale"


def slug(name: str) -> str:
    """A file-name part for a method label (``"SB3 DQN"`` -> ``"sb3-dqn"``)."""
    out = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")
    return out or "method"


def policy_label(policy: Any) -> str:
    """A policy's display name: its ``label`` (a learner's: ``"SPT-CPACE"``), else its class."""
    label = getattr(policy, "label", None)
    return label if isinstance(label, str) and label.strip() else type(policy).__name__


def axes_pairs(dim: int, axes: AxesArg = None, every: bool = False) -> list[AxesPair]:
    """The projections to draw.

    Args:
        dim: State dimension.
        axes: One pair ``(i, j)``, several pairs, or ``None``.
        every: With ``axes=None``: every pair for ``dim <= 3`` (``(0, 1), (0, 2), (1, 2)``),
            else only the first two coordinates.

    Raises:
        ConfigError: A bad pair.
    """
    if axes is None:
        if every and dim <= 3:
            return [(i, j) for i in range(dim) for j in range(i + 1, dim)]
        return [check_axes(None, dim)]
    items = list(axes)
    if items and all(isinstance(a, Sequence) and not isinstance(a, str) for a in items):
        return [check_axes(a, dim) for a in items]  # type: ignore[arg-type]
    return [check_axes(items, dim)]  # type: ignore[arg-type]


def unwrap_task(env_or_task: Any) -> tuple[ReachAvoidTask, ReachAvoidEnv | None]:
    """The task and the env (``None`` when a task is given) of an env or a task.

    Raises:
        ConfigError: Neither a (possibly wrapped) ReachAvoidEnv nor a ReachAvoidTask.
    """
    if isinstance(env_or_task, ReachAvoidTask):
        return env_or_task, None
    inner = getattr(env_or_task, "unwrapped", env_or_task)
    if not isinstance(inner, ReachAvoidEnv):
        raise ConfigError(
            f"env: expected a ReachAvoidEnv (possibly wrapped) or a ReachAvoidTask "
            f"(got {type(env_or_task).__name__})"
        )
    return inner.task, inner


def env_name(env_or_task: Any) -> str:
    """A display name: a task file's ``name``, else the env's registered id, else its class."""
    inner = getattr(env_or_task, "unwrapped", env_or_task)
    name = getattr(getattr(inner, "task_spec", None), "name", None)
    if name:
        return str(name)
    spec = getattr(inner, "spec", None)
    return str(getattr(spec, "id", None) or type(inner).__name__)


def component_labels(
    task: ReachAvoidTask, env: ReachAvoidEnv | None, labels: Sequence[str] | None
) -> tuple[str, ...]:
    """``labels``, else the env's ``state_labels``, else the task's (``x0, x1, ...`` unnamed).

    Raises:
        ConfigError: ``labels`` of the wrong length.
    """
    if labels is not None:
        out = tuple(str(v) for v in labels)
        if len(out) != task.dim:
            raise ConfigError(
                f"labels: expected {task.dim} axis labels, one per state coordinate "
                f"(got {len(out)})"
            )
        return out
    return env.state_labels if env is not None else task.state_labels


def trajectory_states(record: Record, dim: int) -> FloatArray:
    """The ``states`` ``(t + 1, d)`` of a trajectory record, checked.

    Raises:
        ConfigError: Missing or of the wrong shape.
    """
    states = as_real_array(record.get("states"), "trajectory.states")
    if states.ndim != 2 or states.shape[1] != dim or states.shape[0] == 0:
        raise ConfigError(f"trajectory.states: expected shape (t + 1, {dim}) (got {states.shape})")
    return states


def shown_points(
    paths: Sequence[FloatArray], records: Sequence[Record], pair: AxesPair
) -> FloatArray | None:
    """The projected points the view must show: each path up to its first reach.

    What a policy does after reaching (rollouts run the full horizon; the faint tail) may
    leave the view, as in the time-series figures.
    """
    parts = []
    for states, rec in zip(paths, records, strict=True):
        reach = rec.get("reach_time")
        cut = states.shape[0] if reach is None else min(int(reach) + 1, states.shape[0])
        parts.append(states[:cut, list(pair)])
    return np.concatenate(parts) if parts else None


def outcome_summary(outcomes: Sequence[str]) -> tuple[dict[str, int], str]:
    """Counts per outcome (in :data:`~spt_dgpq.drawing.OUTCOME_COLORS` order) and their text."""
    counts = {o: list(outcomes).count(o) for o in OUTCOME_COLORS if o in outcomes}
    text = ", ".join(f"{n} {OUTCOME_LABELS[o]}" for o, n in counts.items()) or "none"
    return counts, text


@dataclass(frozen=True)
class PanelView:
    """What one panel shows: the region of the sets and paths, and how it is drawn.

    Attributes:
        pair: The projection ``(i, j)``.
        points: The projected points the view includes (``None``: only the sets).
        ratio: Height / width of the panel's box (the region's when drawn to scale).
        to_scale: One unit is equally long on both axes (else each axis has its scale).
    """

    pair: AxesPair
    points: FloatArray | None
    ratio: float
    to_scale: bool


def panel_view(task: ReachAvoidTask, pair: AxesPair, points: FloatArray | None) -> PanelView:
    """The view of a panel showing the task's sets and ``points`` (``(n, 2)``) on ``pair``."""
    (x0, x1), (y0, y1) = view_limits(task, pair, points, min_ratio=0.0)
    ratio = (y1 - y0) / (x1 - x0)
    lo, hi = TO_SCALE_RATIOS
    if lo <= ratio <= hi:
        return PanelView(pair, points, float(ratio), True)
    return PanelView(pair, points, _STRETCHED_RATIO, False)


def panel_figure(
    views: Sequence[Sequence[PanelView]], width: float = 4.6, extra: float = 1.9
) -> tuple[Any, Any, list[float]]:
    """A figure, its ``rows x columns`` axes for ``views`` and the columns' box ratios.

    A column's boxes take the largest ratio of its views and a width that fits it; the row
    height makes the columns ``width`` inches wide on average (within 2.2 .. 5.5 inches), so
    that every panel fills its box (:func:`apply_view`). ``extra`` inches hold the title and
    the legend.
    """
    from matplotlib.figure import Figure  # lazily: matplotlib is slow to import

    nrows, ncols = len(views), len(views[0])
    col = [max(views[r][c].ratio for r in range(nrows)) for c in range(ncols)]
    height = float(np.clip(width * ncols / sum(1.0 / v for v in col), 2.2, 5.5))
    widths = [height / v for v in col]
    fig = Figure(figsize=(sum(widths), height * nrows + extra), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, width_ratios=widths)
    return fig, axes, col


def apply_view(ax: Any, task: ReachAvoidTask, view: PanelView, box_ratio: float) -> None:
    """Set the limits and aspect of ``ax`` (a box of ``box_ratio``, height / width) to ``view``.

    To scale: the region widened to fill the box, equal aspect. Otherwise: the region itself
    with one scale per axis, marked "axes not to scale".
    """
    if view.to_scale:
        xlim, ylim = view_limits(task, view.pair, view.points, box_ratio=box_ratio)
        ax.set_aspect("equal", adjustable="box")
    else:
        xlim, ylim = view_limits(task, view.pair, view.points, min_ratio=0.0)
        ax.set_aspect("auto")
        ax.text(
            0.99,
            0.01,
            _NOT_TO_SCALE,
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=7,
            color="0.35",
            zorder=10,
        )
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)


def new_figure(ncols: int, nrows: int = 1, width: float = 4.6, height: float = 4.2) -> Any:
    """A constrained-layout figure for ``nrows x ncols`` panels, a title and a legend."""
    from matplotlib.figure import Figure  # lazily: matplotlib is slow to import

    return Figure(figsize=(width * ncols, height * nrows + 1.9), layout="constrained")


def suptitle(fig: Any, text: str) -> None:
    """A figure title wrapped to the figure's width."""
    chars = max(int(fig.get_figwidth() * 11), 30)
    lines = [textwrap.fill(line, chars) for line in text.split("\n")]
    fig.suptitle("\n".join(lines), fontsize=10)


def figure_legend(fig: Any, ax: Any, extra: Sequence[Any] = ()) -> None:
    """One figure legend below the panels: the sets of ``ax`` and the ``extra`` handles."""
    handles, names = ax.get_legend_handles_labels()
    for h in extra:
        handles.append(h)
        names.append(h.get_label())
    if handles:
        longest = max(len(n) for n in names)
        ncols = max(1, min(len(handles), int(fig.get_figwidth() * 13 / (longest + 6))))
        fig.legend(handles, names, loc="outside lower center", ncols=ncols, fontsize=8)


def line_handle(color: str, label: str, **style: Any) -> Any:
    """A legend entry for a line of ``color``."""
    # matplotlib (about a second to import) loads only when a figure is drawn, not with the library
    from matplotlib.lines import Line2D

    return Line2D([], [], color=color, label=label, **style)
