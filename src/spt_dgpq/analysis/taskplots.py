"""Pictures of a task's state space: trajectories by outcome, optimal vs learned, the gap map.

Every figure is a 2-D projection of the state space (:mod:`spt_dgpq.drawing`: the sets to
scale, default the first two state coordinates) saved as PNG and SVG by
:func:`~spt_dgpq.analysis.plots.save_figure` (atomic, reproducible, no ``pyplot``):

* :func:`plot_state_space`: greedy trajectories from held-out starts, coloured by outcome
  (reached / collided / timed out / left the bounds), each start marked;
  :func:`plot_methods_state_space` the same for several methods, one row each;
* :func:`plot_optimal_vs_learned`: for a few starts, the exact optimal trajectory (the
  oracle's witness, :class:`~spt_dgpq.oracle.OracleResult`) beside the learned ones;
* :func:`plot_gap_map` (2-D tasks): over a grid of starts, the learned reach time minus the
  exact optimum (:func:`compute_gap_grids`); cells where no admissible sequence exists
  (infeasible), where the policy failed, or where the oracle did not finish are marked
  distinctly.

:func:`draw_compare_figures` draws all of them for several methods (``spt-dgpq compare``),
:func:`draw_evaluation_figures` for one policy (``spt-dgpq evaluate --plots``), each
figure's file name and title naming the method (a learner's ``label``: ``SPT-CPACE`` gives
``state_space_spt-cpace``). The axes read the env's ``state_labels`` (``"name [unit]"``).
Each panel has its own view (:func:`~spt_dgpq.analysis._figures.panel_view`): to scale
unless its region is much flatter or taller than wide. The ``figure_*`` functions return the
:class:`matplotlib.figure.Figure` without saving it. The gap maps live in
:mod:`~spt_dgpq.analysis.gapmap` (re-exported here).
"""

from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, as_real_array, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis._figures import (
    AxesArg,
    PanelView,
    Record,
    apply_view,
    axes_pairs,
    component_labels,
    env_name,
    figure_legend,
    line_handle,
    outcome_summary,
    panel_figure,
    panel_view,
    policy_label,
    shown_points,
    slug,
    suptitle,
    trajectory_states,
    unwrap_task,
)
from spt_dgpq.analysis.gapmap import (
    GAP_STATUSES,
    GapGrid,
    compute_gap_grids,
    figure_gap_map,
    gap_grid,
    plot_gap_map,
)
from spt_dgpq.analysis.plots import FIGURE_FORMATS, save_figure
from spt_dgpq.analysis.rollouts import rollout_trajectories
from spt_dgpq.drawing import (
    OUTCOME_COLORS,
    OUTCOME_LABELS,
    AxesPair,
    check_axes,
    draw_task,
    draw_trajectory,
    outcome_of,
)
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.oracle import OracleResult, min_reach_times

__all__ = [
    "FIGURES_DIR",
    "GAP_STATUSES",
    "GapGrid",
    "axes_pairs",
    "compute_gap_grids",
    "draw_compare_figures",
    "draw_evaluation_figures",
    "figure_gap_map",
    "figure_methods_state_space",
    "figure_optimal_vs_learned",
    "figure_state_space",
    "gap_grid",
    "plot_gap_map",
    "plot_methods_state_space",
    "plot_optimal_vs_learned",
    "plot_state_space",
    "policy_label",
    "slug",
]

#: Folder (inside an evaluation folder) that ``spt-dgpq evaluate --plots`` writes into.
FIGURES_DIR = "figures"
_OPTIMAL_COLOR = "black"


# ---------------------------------------------------------------------- trajectories by outcome
def _state_space_figure(
    task: Any,
    names: Sequence[str],
    rows: Mapping[str, Sequence[Record]],
    pairs: Sequence[AxesPair],
    title: str,
) -> Any:
    """Trajectories by outcome, one row per method and one column per projection.

    The method ``""`` is one unlabelled row; every row of a column shows the same region.
    """
    paths = {m: [trajectory_states(r, task.dim) for r in recs] for m, recs in rows.items()}
    views = []
    for pair in pairs:
        parts = [shown_points(paths[m], rows[m], pair) for m in rows]
        shown = [p for p in parts if p is not None]
        views.append(panel_view(task, pair, np.concatenate(shown) if shown else None))
    fig, grid, ratios = panel_figure([views] * len(rows), 5.4 if len(pairs) == 1 else 4.6)
    every: list[str] = []
    for panels, (method, recs) in zip(grid, rows.items(), strict=True):
        outcomes = [outcome_of(r) for r in recs]
        every += outcomes
        for ax, view, ratio in zip(panels, views, ratios, strict=True):
            draw_task(ax, task, view.pair, names, limits=False, equal_aspect=False)
            apply_view(ax, task, view, ratio)
            for states, rec, outcome in zip(paths[method], recs, outcomes, strict=True):
                color = OUTCOME_COLORS[outcome]
                reach = rec.get("reach_time")
                draw_trajectory(ax, states, view.pair, color=color, reach_time=reach, lw=1.0)
            ax.grid(True, alpha=0.25)
        if method:
            panels[0].set_title(f"{method}: {outcome_summary(outcomes)[1]}", fontsize=9)
    single = list(rows) == [""]
    counts, summary = outcome_summary(every)
    handles = [
        line_handle(OUTCOME_COLORS[o], OUTCOME_LABELS[o] + (f" ({n})" if single else ""))
        for o, n in counts.items()
    ]
    handles.append(line_handle("0.3", "start", marker="o", mfc="white", linestyle="None", ms=5))
    figure_legend(fig, grid[0][0], handles)
    head = f"{title}\n" if title else ""
    n = len(next(iter(rows.values())))
    what = (
        f"{n} greedy trajectories from held-out starts: {summary}"
        if single
        else f"{n} greedy trajectories per method from the same held-out starts"
    )
    suptitle(fig, f"{head}{what} (solid to the first reach, faint after)")
    return fig


def figure_state_space(
    env_or_task: Any,
    trajectories: Sequence[Record],
    *,
    axes: AxesArg = None,
    labels: Sequence[str] | None = None,
    title: str = "",
) -> Any:
    """The figure of :func:`plot_state_space` (not saved)."""
    task, env = unwrap_task(env_or_task)
    names = component_labels(task, env, labels)
    return _state_space_figure(task, names, {"": trajectories}, axes_pairs(task.dim, axes), title)


def figure_methods_state_space(
    env_or_task: Any,
    methods: Mapping[str, Sequence[Record]],
    *,
    axes: AxesArg = None,
    labels: Sequence[str] | None = None,
    title: str = "",
) -> Any:
    """The figure of :func:`plot_methods_state_space` (not saved).

    Raises:
        ConfigError: No method, or a method label that is empty.
    """
    if not methods or any(not str(m) for m in methods):
        raise ConfigError("methods: pass the trajectory records of each method by its label")
    task, env = unwrap_task(env_or_task)
    names = component_labels(task, env, labels)
    return _state_space_figure(task, names, methods, axes_pairs(task.dim, axes), title)


def plot_methods_state_space(
    env_or_task: Any,
    methods: Mapping[str, Sequence[Record]],
    stem: str | os.PathLike[str],
    *,
    axes: AxesArg = None,
    labels: Sequence[str] | None = None,
    title: str = "",
    formats: Sequence[str] = FIGURE_FORMATS,
) -> list[Path]:
    """:func:`plot_state_space` of several methods: one row per method (in the given order).

    Each row's first panel is titled with the method's label and its outcomes; every row of
    a column shows the same region, so the methods compare at a glance.

    Args:
        env_or_task: The env (possibly wrapped) or the task.
        methods: Trajectory records per method label (e.g. ``{"SPT-CPACE": [...],
            "SPT-DGPQ": [...]}``), from the same starts.
        stem: Output path without suffix.
        axes: A projection ``(i, j)`` or several (one column each).
        labels: Axis labels of the ``d`` state coordinates (default: the env's).
        title: Figure title.
        formats: The file formats (:func:`~spt_dgpq.analysis.plots.save_figure`).

    Returns:
        The written PNG and SVG paths.
    """
    fig = figure_methods_state_space(env_or_task, methods, axes=axes, labels=labels, title=title)
    return save_figure(fig, stem, formats)


def plot_state_space(
    env_or_task: Any,
    trajectories: Sequence[Record],
    stem: str | os.PathLike[str],
    *,
    axes: AxesArg = None,
    labels: Sequence[str] | None = None,
    title: str = "",
) -> list[Path]:
    """Trajectories in the state space, coloured by outcome, over the task's sets.

    Args:
        env_or_task: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv` or a
            :class:`~spt_dgpq.tasks.ReachAvoidTask`.
        trajectories: Records with ``states`` (``(t + 1, d)``), ``reach_time`` and ``end``
            (as :func:`~spt_dgpq.analysis.rollouts.rollout_trajectories` returns) or
            ``outcome``.
        stem: Output path without suffix.
        axes: A projection ``(i, j)`` or several (one panel each); ``None``: ``(0, 1)``.
        labels: Axis labels of the ``d`` state coordinates (default: the env's
            ``state_labels``, ``"name [unit]"``).
        title: Figure title.

    Returns:
        The written PNG and SVG paths.
    """
    fig = figure_state_space(env_or_task, trajectories, axes=axes, labels=labels, title=title)
    return save_figure(fig, stem)


# ---------------------------------------------------------------------- optimal vs learned
def _optimum_text(res: OracleResult | None, horizon: int) -> str:
    if res is None:
        return "optimum not computed"
    if res.steps is None:
        return f"infeasible within T = {horizon}" if res.proved else "no sequence found"
    return f"optimum {res.steps}" if res.proved else f"optimum <= {res.steps} (not proved)"


def _learned_text(name: str, rec: Record) -> str:
    outcome = outcome_of(rec)
    if outcome == "success":
        return f"{name} {rec.get('reach_time')}"
    return f"{name} {OUTCOME_LABELS[outcome]}"


def _optimal_views(
    task: Any,
    optimal: Sequence[OracleResult | None],
    learned: Mapping[str, Sequence[Record]],
    pair: AxesPair,
) -> list[PanelView]:
    """The view of each start's panel: its learned paths (to the first reach) and witness."""
    views = []
    for k, res in enumerate(optimal):
        paths = [trajectory_states(recs[k], task.dim) for recs in learned.values()]
        shown = shown_points(paths, [recs[k] for recs in learned.values()], pair)
        if res is not None:
            witness = np.asarray(res.states)[:, list(pair)]
            shown = witness if shown is None else np.concatenate([shown, witness])
        views.append(panel_view(task, pair, shown))
    return views


def figure_optimal_vs_learned(
    env_or_task: Any,
    optimal: Sequence[OracleResult | None],
    learned: Mapping[str, Sequence[Record]],
    *,
    axes: Sequence[int] | None = None,
    labels: Sequence[str] | None = None,
    title: str = "",
) -> Any:
    """The figure of :func:`plot_optimal_vs_learned` (not saved)."""
    task, env = unwrap_task(env_or_task)
    names = component_labels(task, env, labels)
    pair = check_axes(axes, task.dim)
    n = len(optimal)
    if n == 0:
        raise ConfigError("optimal: no start to draw (pass at least one oracle result)")
    for method, recs in learned.items():
        if len(recs) < n:
            raise ConfigError(
                f"learned: {method!r} has {len(recs)} trajectories for {n} starts; pass one "
                "per start, in the order of the oracle results"
            )
    ncols = min(n, 4)
    nrows = math.ceil(n / ncols)
    views = _optimal_views(task, optimal, learned, pair)
    padded = views + [views[-1]] * (nrows * ncols - n)  # hidden panels: any view
    rows = [padded[r * ncols : (r + 1) * ncols] for r in range(nrows)]
    fig, grid, ratios = panel_figure(rows, 4.2)
    for extra in grid.flat[n:]:
        extra.set_visible(False)
    for k, ax in enumerate(grid.flat[:n]):
        res = optimal[k]
        paths = [trajectory_states(recs[k], task.dim) for recs in learned.values()]
        draw_task(ax, task, pair, names, limits=False, equal_aspect=False)
        apply_view(ax, task, views[k], ratios[k % ncols])
        texts = []
        for m, (method, recs) in enumerate(learned.items()):
            width = 1.4 + 1.2 * (len(learned) - 1 - m)  # the first widest: coinciding paths show
            reach = recs[k].get("reach_time")
            draw_trajectory(ax, paths[m], pair, color=f"C{m}", reach_time=reach, lw=width)
            texts.append(_learned_text(method, recs[k]))
        if res is not None and res.steps is not None:
            draw_trajectory(
                ax, np.asarray(res.states), pair, color=_OPTIMAL_COLOR, lw=1.4, linestyle="--"
            )
        head = f"start {k + 1}: {_optimum_text(res, task.horizon)}"
        ax.set_title(head + "\n" + textwrap.fill(" · ".join(texts), 62), fontsize=8)
        ax.grid(True, alpha=0.25)
    handles = [line_handle(_OPTIMAL_COLOR, "exact optimum (oracle witness)", linestyle="--")]
    handles += [line_handle(f"C{m}", str(method)) for m, method in enumerate(learned)]
    figure_legend(fig, grid.flat[0], handles)
    head = f"{title}\n" if title else ""
    suptitle(fig, f"{head}Exact optimal vs learned trajectories (reach times in steps)")
    return fig


def plot_optimal_vs_learned(
    env_or_task: Any,
    optimal: Sequence[OracleResult | None],
    learned: Mapping[str, Sequence[Record]],
    stem: str | os.PathLike[str],
    *,
    axes: Sequence[int] | None = None,
    labels: Sequence[str] | None = None,
    title: str = "",
) -> list[Path]:
    """The exact optimal trajectory beside the learned ones, one panel per start.

    Args:
        env_or_task: The env (possibly wrapped) or the task.
        optimal: One oracle result per start (``states`` is the witness trajectory; a
            ``None`` entry: not computed).
        learned: Trajectory records per method label, ``learned[m][k]`` from the start of
            ``optimal[k]``.
        stem: Output path without suffix.
        axes: The projection ``(i, j)``.
        labels: Axis labels of the ``d`` state coordinates (default: the env's).
        title: Figure title.

    Returns:
        The written PNG and SVG paths.
    """
    fig = figure_optimal_vs_learned(
        env_or_task, optimal, learned, axes=axes, labels=labels, title=title
    )
    return save_figure(fig, stem)


# ---------------------------------------------------------------------- assemblies
def _records(
    method: str, given: Any, inner: ReachAvoidEnv | None, starts: FloatArray
) -> list[Record]:
    """Trajectory records of a method: rolled out when it is a policy, else as given."""
    if hasattr(given, "predict"):
        if inner is None:
            raise ConfigError(
                f"methods: {method!r} is a policy; rolling it out needs the env, not a task"
            )
        return list(rollout_trajectories(given, inner, starts))
    if not isinstance(given, Sequence) or not all(isinstance(r, Mapping) for r in given):
        raise ConfigError(
            f"methods: {method!r} must be a policy (with predict) or a list of trajectory "
            f"records (got {type(given).__name__})"
        )
    return list(given)


def draw_compare_figures(
    env: Any,
    starts: ArrayLike,
    methods: Mapping[str, Any],
    oracle: Sequence[OracleResult | None] | None,
    out_dir: str | os.PathLike[str],
    *,
    axes: AxesArg = None,
    labels: Sequence[str] | None = None,
    n_optimal: int = 4,
    gap_map: bool = True,
    gap_resolution: int | tuple[int, int] = 15,
    jobs: int = 1,
    max_nodes: int = 1_000_000,
    title: str = "",
) -> list[Path]:
    """Draw the state-space figures of several methods on the same held-out starts.

    Writes into ``out_dir`` (PNG + SVG each): ``state_space_<method>`` (trajectories by
    outcome), ``optimal_vs_learned`` (the first ``n_optimal`` starts with an oracle result)
    and, for a 2-D task with ``gap_map``, ``gap_map_<method>`` for every method given as a
    policy (the oracle runs on the grid once, with ``jobs`` and ``max_nodes``).
    ``<method>`` is :func:`slug` of the label.

    Args:
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`, or a
            :class:`~spt_dgpq.tasks.ReachAvoidTask` when every method is given as records.
        starts: The held-out starts ``(n, d)`` (the trajectories' starts).
        methods: Per method label, a policy (SB3-style ``predict``; rolled out here from
            ``starts`` for the full horizon) or its trajectory records from ``starts``
            (:func:`~spt_dgpq.analysis.rollouts.rollout_trajectories` output).
        oracle: Oracle results, ``oracle[k]`` for ``starts[k]`` (may be shorter than
            ``starts``; ``None`` entries are skipped); ``None``: no optimal-vs-learned figure.
        out_dir: Output folder (created).
        axes: Projection(s) of the state-space figures (``None``: the first two coordinates);
            the other figures use the first pair.
        labels: Axis labels of the ``d`` state coordinates (default: the env's
            ``state_labels``).
        n_optimal: Starts of the optimal-vs-learned figure.
        gap_map: Draw gap maps (2-D tasks only).
        gap_resolution: Cells per side of the gap map grid.
        jobs: Oracle worker processes for the gap map.
        max_nodes: Oracle node budget per gap-map start.
        title: Title prefix of every figure (e.g. the task's name).

    Returns:
        The written paths.

    Raises:
        ConfigError: Bad inputs (no method, shapes, records of the wrong length).
    """
    task, inner = unwrap_task(env)
    pts = as_real_array(starts, "starts")
    if pts.ndim != 2 or pts.shape[1] != task.dim:
        raise ConfigError(f"starts: expected shape (n, {task.dim}) (got {pts.shape})")
    if not methods:
        raise ConfigError("methods: pass at least one method (a policy or trajectory records)")
    out = Path(out_dir)
    pairs = axes_pairs(task.dim, axes)
    records = {m: _records(m, given, inner, pts) for m, given in methods.items()}
    written: list[Path] = []
    for method, recs in records.items():
        head = f"{title} · {method}" if title else str(method)
        written += plot_state_space(
            inner or task,
            recs,
            out / f"state_space_{slug(method)}",
            axes=pairs,
            labels=labels,
            title=head,
        )
    written += _optimal_figure(
        inner or task, oracle, records, n_optimal, out, pairs[0], labels, title
    )
    policies = {m: g for m, g in methods.items() if hasattr(g, "predict")}
    if gap_map and task.dim == 2 and inner is not None and policies:
        grids = compute_gap_grids(
            inner, policies, resolution=gap_resolution, jobs=jobs, max_nodes=max_nodes
        )
        for method, grid in grids.items():
            head = f"{title} · {method}" if title else str(method)
            written += plot_gap_map(
                grid, inner, out / f"gap_map_{slug(method)}", labels=labels, title=head
            )
    return written


def _optimal_figure(
    env: Any,
    oracle: Sequence[OracleResult | None] | None,
    records: Mapping[str, Sequence[Record]],
    n_optimal: int,
    out: Path,
    pair: AxesPair,
    labels: Sequence[str] | None,
    title: str,
) -> list[Path]:
    """The ``optimal_vs_learned`` figure of :func:`draw_compare_figures` (none without data).

    It shows the first ``n_optimal`` starts with an oracle result that every method has a
    record for.
    """
    chosen = [k for k, r in enumerate(oracle or []) if r is not None][
        : integer(n_optimal, "n_optimal", 0)
    ]
    chosen = [k for k in chosen if all(k < len(recs) for recs in records.values())]
    if not (chosen and oracle is not None):
        return []
    return plot_optimal_vs_learned(
        env,
        [oracle[k] for k in chosen],
        {m: [recs[k] for k in chosen] for m, recs in records.items()},
        out / "optimal_vs_learned",
        axes=pair,
        labels=labels,
        title=title,
    )


def draw_evaluation_figures(
    env: Any,
    policy: Any,
    starts: ArrayLike,
    out_dir: str | os.PathLike[str],
    *,
    label: str | None = None,
    n_trajectories: int = 50,
    n_optimal: int = 4,
    gap_map: bool = True,
    gap_resolution: int = 12,
    jobs: int = 1,
    max_nodes: int = 1_000_000,
    title: str = "",
) -> list[Path]:
    """The figures of one evaluated policy (``spt-dgpq evaluate --plots``).

    Rolls the policy out from the first ``n_trajectories`` starts, runs the oracle on the
    first ``n_optimal`` of them and calls :func:`draw_compare_figures` with one method (the
    gap map of a 2-D task runs the oracle on ``gap_resolution ** 2`` starts more). The titles
    start with ``title``, by default the task file's name or the env id.

    Args:
        env: The (possibly wrapped) env the policy acts in.
        policy: The policy (SB3-style ``predict``), e.g. a learner.
        starts: The held-out starts ``(n, d)``.
        out_dir: Output folder (created).
        label: The method's name in titles and file names (``state_space_<slug>``);
            ``None``: the policy's ``label`` (:func:`policy_label`: ``"SPT-CPACE"`` for
            :class:`~spt_dgpq.SPTCPace`, ``"SPT-DGPQ"`` for SPT-DGPQ), else its class name.
        n_trajectories: Starts rolled out.
        n_optimal: Starts of the optimal-vs-learned figure.
        gap_map: Draw the gap map (2-D tasks only).
        gap_resolution: Cells per side of the gap map.
        jobs: Oracle worker processes.
        max_nodes: Oracle node budget per start.
        title: Title prefix (``""``: the task file's name or the env id).

    Returns:
        The written paths.
    """
    title = title or env_name(env)
    name = policy_label(policy) if label is None else str(label)
    pts = as_real_array(starts, "starts")
    if pts.ndim != 2 or pts.shape[0] == 0:
        raise ConfigError(f"starts: expected a non-empty (n, d) array (got {pts.shape})")
    pts = pts[: integer(n_trajectories, "n_trajectories", 1)]
    k = min(integer(n_optimal, "n_optimal", 0), pts.shape[0])
    oracle = min_reach_times(env, pts[:k], jobs=jobs, max_nodes=max_nodes) if k else []
    return draw_compare_figures(
        env,
        pts,
        {name: policy},
        list(oracle),
        out_dir,
        n_optimal=k,
        gap_map=gap_map,
        gap_resolution=gap_resolution,
        jobs=jobs,
        max_nodes=max_nodes,
        title=title,
    )
