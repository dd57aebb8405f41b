"""Deprecated alias of :mod:`spt_dgpq.analysis.plots` (moved in 0.2.0); import from there."""

from spt_dgpq.analysis.plots import (
    FIGURE_FORMATS,
    STATE_LABELS,
    plot_learning_curves,
    plot_trajectories,
    save_figure,
    state_labels,
)

__all__ = [
    "FIGURE_FORMATS",
    "STATE_LABELS",
    "plot_learning_curves",
    "plot_trajectories",
    "save_figure",
    "state_labels",
]
