"""Approximate minimum reach times of black-box plants by dynamic programming on a grid.

For plants the exact search (:func:`~spt_dgpq.oracle.min_reach_time`) cannot prove anything
about (a user system with no declared step bounds and a long horizon), this module computes
the discrete-time first-passage time on a regular grid of at most :data:`MAX_GRID_DIM`
dimensions (a Hamilton-Jacobi style semi-Lagrangian scheme), and for every start a *witness*:
the greedy policy of that value rolled out with the plant's own scalar ``step``, every state
re-checked as the env checks it. The witness's length is a true upper bound on the optimum;
the grid value is an approximation, with a resolution error estimate. Nothing here is a
proof: the results are :class:`GridResult` objects (``proved=False``), and their
:meth:`GridResult.to_oracle_result` is an :class:`~spt_dgpq.oracle.OracleResult` with
``proved=False`` and a ``method`` starting with ``"approximate (grid h=..."``.

The scheme
----------
The grid has ``n_i`` points per axis over a box ``[low, high]``: the task's ``state_bounds``
(their bounding box) if declared, else the bounding box of the initial, target and unsafe
sets padded by ``padding`` (default half) of its width on every side, or a ``region`` given.
Every node ``x`` is classified as the env classifies a state after a step: *target* (in the
target and not unsafe: value 0), *dead* (unsafe within the safety margin, out of the
``state_bounds`` while not in the target, or non-finite) or *free*. For every free node and
action the successor ``y = f(x, a)`` is computed once (``step_batch`` in chunks) and
classified the same way *at ``y`` itself*: in the target (value 0), dead or outside the grid
(failure) or inside a cell. The free nodes' values follow the Jacobi sweeps

    ``V_{j+1}(x) = min(T + 1, 1 + min_a V_j(f(x, a)))``,   ``V_0 = 0`` on target nodes, ``T + 1``
    elsewhere,

where ``V_j(y)`` inside a cell is the multilinear interpolation of the node values over the
cell's live (not dead) corners, renormalised (a dead corner's weight is dropped: the state
``y`` is safe, its unsafe neighbours carry no information about it). ``T + 1`` is the value of
failure. The sweeps stop when no value changes or after ``T - 1`` sweeps, so that a start's
value ``1 + min_a V_{T-1}(f(x0, a))`` counts at most ``T`` steps. This is the expected
first-passage time of a Markov chain on the nodes (the interpolation weights are its
transition probabilities); it is real-valued, and a start's value above ``T`` is reported as
``inf`` (the grid finds the target unreachable within ``T``).

The resolution error
--------------------
The same value is computed on a grid with about twice the spacing (``(n_i + 1) // 2`` points
per axis: exactly ``2 h`` for an odd ``n_i``). A start's ``error`` is the larger of

* ``|V_h(x0) - V_{2h}(x0)|``, how much the value moves when the spacing doubles: for a
  first-order scheme the error of ``V_h`` is about that large (halving ``h`` halves the
  error, so ``V_{2h} - V_h`` is about the error of ``V_h``); and
* ``V_h(x0) - steps`` when the witness is shorter than the value: the optimum is at most
  ``steps``, so the value is too high by at least that much. This catches what the first
  term misses where the value is discontinuous (an optimal path that grazes an obstacle: the
  interpolation smears the jump between passing it and going around it at any ``h``).

It is an estimate, not a bound: the tests and ``benchmarks/grid_oracle.py`` measure how often
the proved optimum lies within ``error + 1`` of the value (the ``1``: the optimum is an
integer, the value is not). ``inf`` when exactly one of ``V_h``, ``V_{2h}`` is ``inf`` or the
value is ``inf`` despite a witness, ``0`` when both are ``inf``.

Witnesses
---------
The greedy policy picks, in state ``x``, the action with the smallest ``V_{T-1}(f(x, a))``
(successors from ``step_batch``, classified as above; ties to the lowest action index), then
steps the plant with its scalar ``step`` and classifies the new state with the exact oracle's
scalar conventions (:meth:`~spt_dgpq.oracle.search.Solver.classify_scalar`, the env's
rules). It stops in the target (a witness), when a state is dead, when every action's value
is the failure value, or after ``T`` steps (no witness). Both grids' greedy policies are
rolled out and the shorter witness is kept (the fine grid's on a tie). A start in the target
(0 steps) and an unsafe start are exact answers and come back ``proved=True``.

Why a result type of its own: an :class:`~spt_dgpq.oracle.OracleResult` has no place for an
approximate value and its error, and its ``proved`` / ``lower_bound`` fields are proofs; a
:class:`GridResult` keeps the approximation apart by type. Code written for the exact oracle
(``spt-dgpq oracle``, ``compare``) takes :meth:`GridResult.to_oracle_result` (the witness as an
unproved upper bound) or, as :func:`spt_dgpq.studies.oracle_run.grid_fallback` does, its own
row status ``approximate``.

Costs: ``prod(n_i) * k`` successors (the precomputation), then ``T - 1`` sweeps of
``prod(n_i) * k * 2^d`` interpolation terms (numba kernels in :mod:`._grid_nb`, numpy without
numba), and per start at most ``T`` batched look-aheads and scalar steps per grid. The
results are deterministic (no randomness; the same on every machine up to the plant's own
floating point).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, as_real_array, finite_real, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.oracle._common import NullBound, OracleResult, Problem, as_problem, check_state
from spt_dgpq.oracle._grid_dp import GridSolver, Level
from spt_dgpq.oracle.api import _brute_status, check_start_count
from spt_dgpq.oracle.search import make_bound
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "DEFAULT_PADDING",
    "DEFAULT_POINTS",
    "MAX_GRID_DIM",
    "MAX_GRID_PAIRS",
    "GridResult",
    "grid_min_reach_time",
    "grid_min_reach_times",
    "grid_region",
    "is_black_box",
]

#: Largest state dimension of the grid solver.
MAX_GRID_DIM = 4
#: Grid points per axis by state dimension (``resolution=None``).
DEFAULT_POINTS = {1: 2001, 2: 201, 3: 51, 4: 25}
#: Largest ``grid points x actions`` (the successors stored: about 50 bytes each in 4-D).
MAX_GRID_PAIRS = 8_000_000
#: Padding of the default region (a fraction of its width per side).
DEFAULT_PADDING = 0.5


@dataclass(frozen=True)
class GridResult:
    """Approximate minimum reach time of one start (see :mod:`spt_dgpq.oracle.grid`).

    Attributes:
        value: The grid value ``V_h(x0)`` (steps, real-valued): 0 in the target, ``inf`` when
            the grid finds the target unreachable within ``T``. An approximation.
        error: Resolution error estimate (steps): the larger of ``|V_h(x0) - V_2h(x0)|`` and
            ``value - steps`` (see :mod:`spt_dgpq.oracle.grid`); an estimate, not a bound.
        steps: Length of the greedy witness (a true upper bound on the minimum reach time),
            or ``None`` when the rollouts found none.
        actions: The witness's action indices (empty without a witness).
        states: The witness trajectory ``(steps + 1, d)`` from the plant's scalar ``step``
            (``(1, d)``, the start, without a witness).
        coarse_value: ``V_2h(x0)``.
        spacing: Grid spacing ``h`` per axis (state units).
        points: Grid points per axis.
        region: ``(low, high)`` of the grid.
        region_source: ``"state_bounds"``, ``"padded box"`` or ``"given region"``.
        horizon: ``T``.
        method: One line: how the answer was obtained, starting with
            ``"approximate (grid h=..."`` (the trivial starts: ``"start is in the target"``,
            ``"start is unsafe"``).
        proved: ``False``, except for a start in the target (0 steps) or an unsafe start.
    """

    value: float
    error: float
    steps: int | None
    actions: tuple[int, ...]
    states: FloatArray
    coarse_value: float
    spacing: tuple[float, ...]
    points: tuple[int, ...]
    region: tuple[tuple[float, ...], tuple[float, ...]]
    region_source: str
    horizon: int
    method: str
    proved: bool = False

    def to_oracle_result(self) -> OracleResult:
        """The :class:`OracleResult` of the witness, for the exact oracle's callers.

        ``steps`` is the witness length (an upper bound, ``proved=False``), ``lower_bound`` 1
        (the start is not in the target), ``nodes_expanded`` 0 and ``method`` this result's
        ``method``; a trivial start keeps its proof (``lower_bound`` 0 in the target,
        ``T + 1`` when unsafe).
        """
        if self.proved:
            lb = 0 if self.steps == 0 else self.horizon + 1
            return OracleResult(self.steps, self.actions, self.states, True, 0, self.method, lb)
        return OracleResult(self.steps, self.actions, self.states, False, 0, self.method, 1)


# ---------------------------------------------------------------------- inputs
def _box_of(region: Any, name: str, dim: int) -> tuple[FloatArray, FloatArray]:
    """The finite bounding box of a set."""
    lo, hi = region.bounding_box()
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if lo.shape != (dim,) or hi.shape != (dim,) or not np.all(np.isfinite([lo, hi])):
        raise ConfigError(
            f"region: the {name} has no finite bounding box; pass region=(low, high) "
            "to grid_min_reach_times"
        )
    return lo, hi


def grid_region(
    task: ReachAvoidTask,
    region: Any = None,
    padding: float = DEFAULT_PADDING,
) -> tuple[FloatArray, FloatArray, str]:
    """The box the grid covers and where it comes from.

    Args:
        task: The reach-avoid task.
        region: ``(low, high)`` (two ``(d,)`` vectors, ``low < high``), or ``None``.
        padding: Without ``region`` and ``state_bounds``: the bounding box of the initial,
            target and unsafe sets grows by this fraction of its width on each side (a
            side of width 0 by this fraction of the widest side, or of 1).

    Returns:
        ``(low, high, source)``, ``source`` one of ``"given region"``, ``"state_bounds"``,
        ``"padded box"``.

    Raises:
        ConfigError: A malformed ``region`` or ``padding``, or a set with no finite bounding
            box.
    """
    d = task.dim
    if region is not None:
        if not isinstance(region, (tuple, list)) or len(region) != 2:
            raise ConfigError("region: expected (low, high), two vectors of the state dimension")
        lo = check_state(region[0], d, "region low")
        hi = check_state(region[1], d, "region high")
        if np.any(hi <= lo):
            i = int(np.argmax(hi <= lo))
            raise ConfigError(
                f"region: high[{i}]={hi[i]} must exceed low[{i}]={lo[i]}; give a box of "
                "positive width on every axis"
            )
        return lo, hi, "given region"
    pad = finite_real(padding, "padding")
    if pad < 0:
        raise ConfigError(f"padding: must be >= 0 (got {padding!r}); pass e.g. 0.5")
    if task.state_bounds is not None:
        lo, hi = _box_of(task.state_bounds, "state_bounds", d)
        if np.all(hi > lo):
            return lo, hi, "state_bounds"
    boxes = [_box_of(getattr(task, name), name, d) for name in ("initial_set", "target", "unsafe")]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    width = hi - lo
    widest = float(width.max()) if float(width.max()) > 0 else 1.0
    grow = pad * np.where(width > 0, width, widest)
    lo, hi = lo - grow, hi + grow
    if np.any(hi <= lo):
        i = int(np.argmax(hi <= lo))
        raise ConfigError(
            f"padding: the sets have width 0 along axis {i}, so padding 0 leaves no grid "
            "there; pass padding > 0 or region=(low, high)"
        )
    return lo, hi, "padded box"


def _points(resolution: Any, d: int, k: int) -> list[int]:
    """Grid points per axis, validated (at least 3, at most :data:`MAX_GRID_PAIRS` in all)."""
    if resolution is None:
        pts = [DEFAULT_POINTS[d]] * d
    elif isinstance(resolution, (int, np.integer)) and not isinstance(resolution, bool):
        pts = [integer(resolution, "resolution", 3, "pass e.g. 201 points per axis")] * d
    elif isinstance(resolution, (tuple, list)) and len(resolution) == d:
        pts = [integer(r, f"resolution[{i}]", 3, "pass e.g. 201") for i, r in enumerate(resolution)]
    else:
        raise ConfigError(
            f"resolution: expected grid points per axis, an integer >= 3 or {d} of them "
            f"(got {resolution!r})"
        )
    total = math.prod(pts) * k
    if total > MAX_GRID_PAIRS:
        raise ConfigError(
            f"resolution: {' x '.join(map(str, pts))} points x {k} actions = {total:,} "
            f"successors exceed the limit of {MAX_GRID_PAIRS:,}; pass fewer points per axis"
        )
    return pts


def _problem(env_or_problem: Any, horizon: int | None) -> tuple[Problem, int]:
    problem = as_problem(env_or_problem)
    d = problem[0].dim
    if d > MAX_GRID_DIM:
        raise ConfigError(
            f"dynamics: the grid solver handles at most {MAX_GRID_DIM} state dimensions (this "
            f"plant has {d}); use the exact oracle min_reach_time / min_reach_times instead"
        )
    hz = problem[0].horizon if horizon is None else integer(horizon, "horizon", 0)
    return problem, hz


def _starts(starts: ArrayLike, d: int) -> FloatArray:
    """The starts ``(n, d)``, finite and not too many (one-line errors naming the row)."""
    arr = as_real_array(starts, "starts")
    if arr.ndim != 2 or arr.shape[1] != d:
        raise ConfigError(f"starts: expected shape (n, {d}), got {arr.shape}")
    if arr.shape[0]:
        check_start_count(arr.shape[0], d)
    xs = np.array([check_state(arr[i], d, f"starts[{i}]") for i in range(arr.shape[0])])
    return xs.reshape(arr.shape)


def _trivial(x0: FloatArray, hit: bool, common: dict[str, Any]) -> GridResult:
    """The exact result of a start in the target (0 steps) or an unsafe one."""
    val = 0.0 if hit else math.inf
    return GridResult(
        val, 0.0, 0 if hit else None, (), x0[None, :].copy(), val, **common,
        method="start is in the target" if hit else "start is unsafe", proved=True,
    )  # fmt: skip


def _error(fine: float, coarse: float, steps: int | None) -> float:
    """The larger of ``|V_h - V_2h|`` and ``V_h - steps`` (a value above a witness is wrong)."""
    if math.isinf(fine) or math.isinf(coarse):
        err = 0.0 if math.isinf(fine) and math.isinf(coarse) else math.inf
    else:
        err = abs(fine - coarse)
    if steps is not None:
        err = max(err, fine - steps)
    return err


def _fmt(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.2f}"


def _method(
    level: Level, source: str, value: float, error: float, steps: int | None, coarse: bool
) -> str:
    g = level.grid
    h = " x ".join(f"{x:.3g}" for x in g.h)
    pts = " x ".join(str(int(p)) for p in g.n)
    wit = "none found" if steps is None else f"{steps} steps ({'2h' if coarse else 'h'} grid)"
    return (
        f"approximate (grid h={h}, {pts} points over the {source}): value {_fmt(value)} "
        f"steps, resolution error {_fmt(error)}, greedy witness {wit}; not proved"
    )


# ---------------------------------------------------------------------- public
def grid_min_reach_times(
    env_or_problem: Any,
    starts: ArrayLike,
    horizon: int | None = None,
    *,
    resolution: int | Sequence[int] | None = None,
    region: Any = None,
    padding: float = DEFAULT_PADDING,
) -> list[GridResult]:
    """Approximate minimum reach times of the starts ``(n, d)`` on a grid (``d <= 4``).

    See :mod:`spt_dgpq.oracle.grid` for what is computed and what the error means. Every
    result with a witness carries a true upper bound on the minimum reach time (``steps``);
    ``value`` is an approximation and nothing is proved (``proved=False``), except for a start
    in the target or an unsafe one.

    Args:
        env_or_problem: A :class:`~spt_dgpq.envs.ReachAvoidEnv` (a Gymnasium wrapper is
            unwrapped) or a ``(task, dynamics, controls)`` tuple; the dynamics is a black box
            (``step_batch`` in chunks of 65,536 rows, ``step`` for the witnesses).
        starts: Start states ``(n, d)``.
        horizon: ``T``; ``None`` uses ``task.horizon``.
        resolution: Grid points per axis (an integer >= 3, or one per axis); ``None`` uses
            :data:`DEFAULT_POINTS` (201 per axis in 2-D, 51 in 3-D, 25 in 4-D). At most
            :data:`MAX_GRID_PAIRS` points x actions.
        region: ``(low, high)`` of the grid; ``None``: the task's ``state_bounds``, else the
            padded box of :func:`grid_region`. Leaving the grid counts as failure.
        padding: See :func:`grid_region`.

    Returns:
        One :class:`GridResult` per start, in order
        (:meth:`GridResult.to_oracle_result` for an :class:`~spt_dgpq.oracle.OracleResult`).

    Raises:
        ConfigError: A state dimension above :data:`MAX_GRID_DIM` (use the exact oracle), a
            malformed problem, start, resolution or region.
    """
    problem, hz = _problem(env_or_problem, horizon)
    task = problem[0]
    d = task.dim
    xs = _starts(starts, d)
    pts = _points(resolution, d, int(problem[2].shape[0]))
    lo, hi, source = grid_region(task, region, padding)
    solver = GridSolver(problem, hz, lo, hi, pts)
    hit0, dead0 = _brute_status(task, xs, start=True)
    todo = np.flatnonzero(~hit0 & ~dead0)
    fine = solver.start_values(solver.fine, xs[todo])
    coarse = solver.start_values(solver.coarse, xs[todo])
    wit_fine = solver.rollout(solver.fine, xs[todo])
    wit_coarse = solver.rollout(solver.coarse, xs[todo])
    g = solver.fine.grid
    common: dict[str, Any] = {
        "spacing": tuple(float(v) for v in g.h),
        "points": tuple(int(p) for p in g.n),
        "region": (tuple(float(v) for v in lo), tuple(float(v) for v in hi)),
        "region_source": source,
        "horizon": hz,
    }
    out: list[GridResult] = []
    j = 0
    for i, x0 in enumerate(xs):
        if hit0[i] or dead0[i]:
            out.append(_trivial(x0, bool(hit0[i]), common))
            continue
        vf, vc = float(fine[j]), float(coarse[j])
        a, b = wit_fine[j], wit_coarse[j]
        use_coarse = b is not None and (a is None or len(b[0]) < len(a[0]))
        wit = b if use_coarse else a
        steps = None if wit is None else len(wit[0])
        err = _error(vf, vc, steps)
        out.append(
            GridResult(
                vf, err, steps, () if wit is None else wit[0],
                x0[None, :].copy() if wit is None else wit[1], vc, **common,
                method=_method(solver.fine, source, vf, err, steps, use_coarse),
            )
        )  # fmt: skip
        j += 1
    return out


def is_black_box(env_or_problem: Any, horizon: int | None = None) -> bool:
    """Whether the exact search has no reach-time lower bound for the problem.

    True for a plant with neither a specialised bound (linear systems, the pendulum) nor
    declared step bounds (``max_step``, ``max_step_norms``, ``step_box``), or a target that
    is not a union of balls and boxes: the exact search then proves only what an exhaustive
    search reaches (short horizons), and the grid solver is the fallback for the rest.

    Raises:
        ConfigError: A malformed problem or a violated step-bound declaration.
    """
    task, dyn, ctrl = as_problem(env_or_problem)
    hz = task.horizon if horizon is None else integer(horizon, "horizon", 0)
    return isinstance(make_bound(task, dyn, ctrl, max(hz, 1)), NullBound)


def grid_min_reach_time(
    env_or_problem: Any,
    x0: ArrayLike,
    horizon: int | None = None,
    *,
    resolution: int | Sequence[int] | None = None,
    region: Any = None,
    padding: float = DEFAULT_PADDING,
) -> GridResult:
    """:func:`grid_min_reach_times` for one start ``(d,)`` (the grid is computed for it).

    Raises:
        ConfigError: As :func:`grid_min_reach_times`.
    """
    problem, _ = _problem(env_or_problem, horizon)
    x = check_state(x0, problem[0].dim)
    (res,) = grid_min_reach_times(
        problem, x[None, :], horizon, resolution=resolution, region=region, padding=padding
    )
    return res
