"""Public functions of the oracle: one start, many starts (process pool), brute force."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._checks import (
    BoolArray,
    FloatArray,
    as_real_array,
    integer,
    optional_integer,
    positive_real,
)
from spt_dgpq._errors import ConfigError
from spt_dgpq._pool import process_pool
from spt_dgpq.envs.dynamics import Dynamics, is_user_dynamics, user_step, user_step_batch
from spt_dgpq.oracle._common import (
    OracleResult,
    Problem,
    as_problem,
    check_state,
)
from spt_dgpq.oracle.search import Solver
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "MAX_STARTS_BYTES",
    "brute_force_min_reach_time",
    "check_max_seconds",
    "check_start_count",
    "min_reach_time",
    "min_reach_times",
]

#: Memory the starts of :func:`min_reach_times` and their results may take (4 GiB).
MAX_STARTS_BYTES = 4 * 2**30


def check_start_count(n: int, dim: int, field: str = "starts") -> int:
    """``n``, if ``n`` starts of a ``dim``-dimensional task and their results fit in memory.

    A start costs about ``1536 + 128 * dim`` bytes (the start as drawn and kept, its
    :class:`OracleResult` and its ``oracle.csv`` row), which must stay within
    :data:`MAX_STARTS_BYTES`; checked before any start is drawn.

    Raises:
        ConfigError: ``n`` is not an integer >= 1 or too large (one line naming ``field``, the
            estimate and the largest count that fits).
    """
    n = integer(n, field, 1)
    each = 1536 + 128 * max(int(dim), 1)
    if n * each > MAX_STARTS_BYTES:
        raise ConfigError(
            f"{field}: {n} starts would need about {n * each / 2**30:.1f} GiB of memory "
            f"({each} bytes each for a {dim}-dimensional state); at most "
            f"{MAX_STARTS_BYTES // each} fit the limit of {MAX_STARTS_BYTES // 2**30} GiB, "
            "pass fewer"
        )
    return n


def check_max_seconds(value: object, field: str = "max_seconds") -> float | None:
    """``None``, or a finite number of seconds ``> 0`` as ``float``.

    Raises:
        ConfigError: Anything else (one line naming ``field``).
    """
    if value is None:
        return None
    return positive_real(value, field, "pass e.g. 60 seconds, or None for no time budget")


def _make_solver(
    problem: Problem,
    horizon: int | None,
    dedup: bool | None,
    chunk_size: int,
    beam_width: int,
    max_nodes: int,
    max_seconds: float | None = None,
) -> Solver:
    hz = problem[0].horizon if horizon is None else integer(horizon, "horizon", 0)
    integer(chunk_size, "chunk_size", 1)
    integer(beam_width, "beam_width", 0)
    integer(max_nodes, "max_nodes", 1)
    seconds = check_max_seconds(max_seconds)
    if dedup is not None and not isinstance(dedup, bool):
        raise ConfigError(f"dedup: must be True, False or None (got {dedup!r})")
    return Solver(problem, hz, dedup, chunk_size, beam_width, max_nodes, max_seconds=seconds)


def min_reach_time(
    env_or_problem: Any,
    x0: ArrayLike,
    horizon: int | None = None,
    upper_bound: int | None = None,
    *,
    dedup: bool | None = None,
    chunk_size: int = 256,
    beam_width: int = 64,
    max_nodes: int = 20_000_000,
    max_seconds: float | None = None,
) -> OracleResult:
    """Exact minimum reach time from ``x0`` (see :mod:`spt_dgpq.oracle`).

    Args:
        env_or_problem: A :class:`~spt_dgpq.envs.ReachAvoidEnv` (a Gymnasium wrapper is
            unwrapped) or a ``(task, dynamics, controls)`` tuple.
        x0: Start state ``(d,)``.
        horizon: Largest admissible reach time ``T``; ``None`` uses ``task.horizon``.
        upper_bound: Only sequences of at most this many steps are searched (e.g. a learned
            policy's reach time); the answer is exact whenever the true minimum is
            ``<= upper_bound``, and "infeasible within ``min(horizon, upper_bound)``"
            otherwise.
        dedup: Merge bitwise-identical states within a chunk. ``None`` (default): for
            nonlinear dynamics, and for linear ones where swapping two actions can give the
            same state (``(A - I) B (u_a - u_b) = 0``, e.g. integrators).
        chunk_size: Nodes expanded per vectorised step (memory ~ ``T * k * chunk_size``).
        beam_width: Beam width of the upper-bound search (0 disables it).
        max_nodes: Node budget; when exhausted the result has ``proved=False``.
        max_seconds: Wall-clock budget in seconds (``None``: none), checked where the node
            budget is; when exhausted the result has ``proved=False`` and ``method`` says
            "wall-clock budget ... exhausted". An answer found within the budget is the same
            on every machine; one stopped by it depends on the machine's speed and load.

    Returns:
        The :class:`OracleResult`.

    Raises:
        ConfigError: On a malformed problem, start or setting.
    """
    problem = as_problem(env_or_problem)
    solver = _make_solver(problem, horizon, dedup, chunk_size, beam_width, max_nodes, max_seconds)
    x = check_state(x0, problem[0].dim)
    ub = optional_integer(upper_bound, "upper_bound", 0)
    return solver.solve(x, ub)


def _solve_many(
    problem: Problem, starts: FloatArray, horizon: int | None, options: dict[str, Any]
) -> list[OracleResult]:
    solver = _make_solver(problem, horizon, **options)
    solver.prepare(starts)
    return [solver.solve(x, None) for x in starts]


def min_reach_times(
    env: Any,
    starts: ArrayLike,
    horizon: int | None = None,
    jobs: int = 1,
    *,
    dedup: bool | None = None,
    chunk_size: int = 256,
    beam_width: int = 64,
    max_nodes: int = 20_000_000,
    max_seconds: float | None = None,
) -> list[OracleResult]:
    """:func:`min_reach_time` for each row of ``starts`` ``(n, d)``.

    Args:
        env: As ``env_or_problem`` of :func:`min_reach_time`.
        starts: Start states ``(n, d)``.
        horizon: As in :func:`min_reach_time`.
        jobs: Worker processes (``1``: in-process; at most the CPU count is used; results
            are identical for any value). Workers are started with the ``spawn`` method, so
            the problem must be picklable and a calling script needs the usual
            ``if __name__ == "__main__":`` guard.
        dedup: As in :func:`min_reach_time`.
        chunk_size: As in :func:`min_reach_time`.
        beam_width: As in :func:`min_reach_time`.
        max_nodes: Per-start node budget.
        max_seconds: Per-start wall-clock budget (seconds; ``None``: none), as in
            :func:`min_reach_time`. Results stopped by it depend on the machine (and, with
            ``jobs > 1``, on what else the workers run); the others are identical for any
            ``jobs``.

    Returns:
        One :class:`OracleResult` per start, in order.

    Raises:
        ConfigError: On malformed inputs.
    """
    problem = as_problem(env)
    jobs = integer(jobs, "jobs", 1)
    arr = as_real_array(starts, "starts")
    if arr.ndim != 2 or arr.shape[1] != problem[0].dim:
        raise ConfigError(f"starts: expected shape (n, {problem[0].dim}), got {arr.shape}")
    if arr.shape[0]:
        check_start_count(arr.shape[0], problem[0].dim)  # the results must fit too
    for i in range(arr.shape[0]):
        check_state(arr[i], problem[0].dim, f"starts[{i}]")
    options: dict[str, Any] = {
        "dedup": dedup,
        "chunk_size": chunk_size,
        "beam_width": beam_width,
        "max_nodes": max_nodes,
        "max_seconds": max_seconds,
    }
    _make_solver(problem, horizon, **options)  # validate before spawning
    n = arr.shape[0]
    if jobs == 1 or n <= 1:
        return _solve_many(problem, arr, horizon, options)
    n_parts = min(n, jobs * 8)
    parts = [np.arange(i, n, n_parts) for i in range(n_parts)]  # interleaved for balance
    out: list[OracleResult | None] = [None] * n
    # workers exit with this process (a killed parent leaves no orphans)
    with process_pool(min(jobs, os.cpu_count() or jobs)) as ex:
        futs = [ex.submit(_solve_many, problem, arr[p], horizon, options) for p in parts]
        for p, fut in zip(parts, futs, strict=True):
            for j, res in zip(p, fut.result(), strict=True):
                out[int(j)] = res
    return [r for r in out if r is not None]


def _brute_status(
    task: ReachAvoidTask, xs: FloatArray, start: bool = False
) -> tuple[BoolArray, BoolArray]:
    """``(hit, dead)`` per row, with the env's conventions (bounds only after a step)."""
    finite = np.all(np.isfinite(xs), axis=1)
    xsf = np.where(finite[:, None], xs, 0.0)
    unsafe = np.asarray(task.unsafe_distance(xsf)) <= task.safety_margin
    hit = (np.asarray(task.target_distance(xsf)) <= 0.0) & ~unsafe & finite
    dead = unsafe | ~finite
    if task.state_bounds is not None and not start:
        dead |= np.asarray(task.out_of_bounds(xsf), dtype=bool) & ~hit
    return hit, dead


def _brute_step(dyn: Dynamics, xs: FloatArray, us: FloatArray) -> FloatArray:
    """``step_batch`` of ``(n, d)`` rows, or ``step`` of one ``(d,)`` state (user code guarded)."""
    user = is_user_dynamics(dyn)
    if xs.ndim == 1:
        return user_step(dyn, xs, us) if user else np.asarray(dyn.step(xs, us), dtype=np.float64)
    if user:
        return user_step_batch(dyn, xs, us, copy=False)
    out: FloatArray = np.asarray(dyn.step_batch(xs, us), dtype=np.float64)
    return out


def brute_force_min_reach_time(
    env_or_problem: Any,
    x0: ArrayLike,
    horizon: int | None = None,
    max_sequences: int = 50_000_000,
) -> OracleResult:
    """Plain exhaustive enumeration (no pruning, no de-duplication), breadth first.

    Steps every live sequence with the dynamics' ``step_batch`` and stops at the first depth
    at which one enters the target. For tests on short horizons.

    Args:
        env_or_problem: As in :func:`min_reach_time`.
        x0: Start state ``(d,)``.
        horizon: ``None`` uses ``task.horizon``.
        max_sequences: Refuse problems with more than this many sequences of full length.

    Returns:
        The :class:`OracleResult` (always ``proved=True``).

    Raises:
        ConfigError: On malformed inputs or when ``k ** horizon > max_sequences``.
    """
    task, dyn, ctrl = as_problem(env_or_problem)
    hz = task.horizon if horizon is None else integer(horizon, "horizon", 0)
    x = check_state(x0, task.dim)
    k = ctrl.shape[0]
    if k**hz > max_sequences:
        raise ConfigError(
            f"horizon: {k}^{hz} sequences exceed max_sequences={max_sequences}; shorten it"
        )
    hit0, dead0 = _brute_status(task, x[None, :], start=True)
    if dead0[0]:
        return OracleResult(None, (), x[None, :], True, 0, "brute force: start unsafe", hz + 1)
    if hit0[0]:
        return OracleResult(0, (), x[None, :], True, 0, "brute force", 0)
    xs = x[None, :]
    # per depth: for every live node its parent's index at the previous depth and its action
    parents: list[NDArray[np.int32]] = []
    acts: list[NDArray[np.int8 | np.int32]] = []
    act_type = np.int8 if k <= 127 else np.int32
    nodes = 0
    for t in range(1, hz + 1):
        n = xs.shape[0]
        nodes += n
        kids = _brute_step(dyn, np.repeat(xs, k, axis=0), np.tile(ctrl, (n, 1)))
        hit, dead = _brute_status(task, kids)
        if hit.any():
            i = int(np.flatnonzero(hit)[0])
            seq = [i % k]
            node = i // k
            for level in range(t - 2, -1, -1):
                seq.append(int(acts[level][node]))
                node = int(parents[level][node])
            seq.reverse()
            traj = [x]
            for a in seq:
                traj.append(_brute_step(dyn, traj[-1], ctrl[a]))
            return OracleResult(t, tuple(seq), np.array(traj), True, nodes, "brute force", t)
        alive = np.flatnonzero(~dead)
        parents.append((alive // k).astype(np.int32))
        acts.append((alive % k).astype(act_type))
        xs = kids[alive]
        if xs.shape[0] == 0:
            break
    return OracleResult(None, (), x[None, :], True, nodes, "brute force", hz + 1)
