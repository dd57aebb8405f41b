"""Shared helpers of the state-space figures (:mod:`~spt_dgpq.analysis.taskplots`)."""

from __future__ import annotations

import re
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any, TypeAlias

import numpy as np

from spt_dgpq._checks import FloatArray, as_real_array
from spt_dgpq._errors import ConfigError
from spt_dgpq.drawing import AxesPair, check_axes, state_labels, view_limits
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "AxesArg",
    "Record",
    "axes_pairs",
    "component_labels",
    "env_name",
    "figure_legend",
    "line_handle",
    "new_figure",
    "panel_height",
    "slug",
    "suptitle",
    "trajectory_states",
    "unwrap_task",
]

#: A trajectory record (``states``, ``reach_time``, ``end`` or ``outcome``).
Record: TypeAlias = Mapping[str, Any]
#: One projection ``(i, j)``, several, or ``None``.
AxesArg: TypeAlias = Sequence[int] | Sequence[Sequence[int]] | None


def slug(name: str) -> str:
    """A file-name part for a method label (``"SB3 DQN"`` -> ``"sb3-dqn"``)."""
    out = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")
    return out or "method"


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
    """``labels``, or the names of the env class's state components (``x0, x1, ...``)."""
    if labels is not None:
        return tuple(labels)
    return state_labels(type(env).__name__ if env is not None else "", task.dim)


def trajectory_states(record: Record, dim: int) -> FloatArray:
    """The ``states`` ``(t + 1, d)`` of a trajectory record, checked.

    Raises:
        ConfigError: Missing or of the wrong shape.
    """
    states = as_real_array(record.get("states"), "trajectory.states")
    if states.ndim != 2 or states.shape[1] != dim or states.shape[0] == 0:
        raise ConfigError(f"trajectory.states: expected shape (t + 1, {dim}) (got {states.shape})")
    return states


def panel_height(task: ReachAvoidTask, pairs: Sequence[AxesPair], width: float) -> float:
    """A panel height (inches) for to-scale panels of ``width`` inches (within 2.4 .. 1.3 w)."""
    ratios = []
    for pair in pairs:
        (x0, x1), (y0, y1) = view_limits(task, pair)
        ratios.append((y1 - y0) / (x1 - x0))
    return float(np.clip(width * max(ratios), 2.4, 1.3 * width))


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
