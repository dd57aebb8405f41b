"""Shared pieces of the oracle: the result type, problem extraction and the bound protocol.

A *problem* is a ``(task, dynamics, controls)`` triple, taken from a
:class:`~spt_dgpq.envs.ReachAvoidEnv` (a Gymnasium wrapper is unwrapped) or given directly.
A *lower bound* maps states to an admissible reach-time lower bound ``h(x)`` (see
:class:`LowerBound`); the search in :mod:`~spt_dgpq.oracle.search` prunes with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, IntArray, finite_vector
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.dynamics import Dynamics, LinearSystem, PendulumDynamics, as_control
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "EPS",
    "INF_H",
    "REL",
    "LowerBound",
    "NullBound",
    "OracleResult",
    "Problem",
    "as_problem",
    "check_state",
    "is_linear",
    "is_pendulum",
    "target_members",
]

Problem = tuple[ReachAvoidTask, Dynamics, FloatArray]

#: Separation margin (prune only if the gap exceeds it) and boundary band of the decisions.
EPS = 1e-9
#: Relative separation margin (round-off in long sums and matrix powers).
REL = 1e-10
#: "No admissible reach time within the limit" in the bound arrays.
INF_H = np.iinfo(np.int64).max // 4


@dataclass(frozen=True)
class OracleResult:
    """Result of an exact minimum-reach-time query.

    Attributes:
        steps: Minimum reach time, or ``None`` when no admissible sequence of length
            ``<= horizon`` was found.
        actions: Action indices (rows of the env's control array) of the witness,
            ``len(actions) == steps``; empty when infeasible.
        states: The witness trajectory ``(steps + 1, d)`` replayed with the dynamics' scalar
            ``step`` (``(1, d)``, the start, when infeasible).
        proved: For a feasible result, optimality is proven; for an infeasible one,
            infeasibility within the horizon is proven (exhaustively or by sound pruning).
            ``False`` when a node budget stopped the search (then ``steps`` is the best
            sequence found, an upper bound).
        nodes_expanded: Search nodes expanded (beam search included).
        method: How the answer was obtained (and, if not proved, why).
        lower_bound: Proven lower bound on the minimum reach time (``steps`` when proved
            feasible; ``horizon + 1`` when proved infeasible).
    """

    steps: int | None
    actions: tuple[int, ...]
    states: FloatArray
    proved: bool
    nodes_expanded: int
    method: str
    lower_bound: int = 0


class LowerBound(Protocol):
    """An admissible reach-time lower bound ``h``, evaluated for a batch of states.

    ``h(x)`` never exceeds the smallest number of steps in which *any* sequence of the
    action set's convex hull (ignoring the unsafe set and the state bounds) can bring ``x``
    into the target, so pruning nodes with ``depth + h > N`` never loses a sequence of
    length ``<= N``.
    """

    name: str

    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        """Smallest ``j`` in ``[start, limit]`` not refuted for each row (else ``INF_H``).

        Args:
            xs: States ``(n, d)``.
            start: Per row, the first ``j`` to test (``h(parent) - 1`` for a child).
            limit: Largest ``j`` of interest.

        Returns:
            ``(h, score)``: the bounds and a per-row ordering score (smaller is more
            promising).
        """
        ...


class NullBound:
    """No pruning information: ``h(x) = max(start, 1)``."""

    name = "none"

    def lower_bound(
        self, xs: FloatArray, start: IntArray, limit: int
    ) -> tuple[IntArray, FloatArray]:
        """``max(start, 1)`` where ``start <= limit`` (else ``INF_H``), score 0."""
        h: IntArray = np.where(start <= limit, np.maximum(start, 1), INF_H)
        return h, np.zeros(xs.shape[0])


def as_problem(env_or_problem: Any) -> Problem:
    """The ``(task, dynamics, controls)`` of an env or of a tuple, validated.

    Raises:
        ConfigError: Neither an env nor a well-formed triple.
    """
    obj = env_or_problem
    if isinstance(obj, tuple):
        if len(obj) != 3:
            raise ConfigError(
                "env_or_problem: expected a ReachAvoidEnv or a (task, dynamics, controls) tuple"
            )
        task, dynamics, controls = obj
    else:
        obj = getattr(obj, "unwrapped", obj)
        if not all(hasattr(obj, a) for a in ("task", "dynamics", "controls")):
            raise ConfigError(
                f"env_or_problem: expected a ReachAvoidEnv or a (task, dynamics, controls) "
                f"tuple (got {type(env_or_problem).__name__})"
            )
        task, dynamics, controls = obj.task, obj.dynamics, obj.controls
    if not isinstance(task, ReachAvoidTask):
        raise ConfigError(f"task: expected a ReachAvoidTask (got {type(task).__name__})")
    if not isinstance(dynamics, Dynamics):
        raise ConfigError(
            f"dynamics: expected a Dynamics implementation (got {type(dynamics).__name__})"
        )
    if dynamics.state_dim != task.dim:
        raise ConfigError(
            f"dynamics: state dimension {dynamics.state_dim} differs from the task's {task.dim}"
        )
    ctrl = as_control(controls, dynamics.control_dim)
    return task, dynamics, ctrl


def check_state(x0: ArrayLike, dim: int, name: str = "x0") -> FloatArray:
    """A finite state vector of ``dim`` numbers (a fresh copy).

    Raises:
        ConfigError: Naming ``name``.
    """
    out: FloatArray = finite_vector(x0, name, dim).copy()
    return out


def target_members(target: Any) -> list[Ball | Box] | None:
    """The balls and boxes whose union is ``target``; ``None`` for other set types."""
    if isinstance(target, (Ball, Box)):
        return [target]
    if isinstance(target, Union):
        out: list[Ball | Box] = []
        for mem in target.members:
            sub = target_members(mem)
            if sub is None:
                return None
            out.extend(sub)
        return out
    return None


def is_linear(dyn: Dynamics) -> bool:
    """A :class:`LinearSystem` whose step is the plain ``Ad x + Bd u`` (not overridden)."""
    cls = type(dyn)
    return (
        isinstance(dyn, LinearSystem)
        and cls.step is LinearSystem.step
        and cls.step_batch is LinearSystem.step_batch
    )


def is_pendulum(dyn: Dynamics) -> bool:
    """A :class:`PendulumDynamics` with the library's own update (not overridden)."""
    if not isinstance(dyn, PendulumDynamics):
        return False
    cls = type(dyn)
    return (
        cls.step is PendulumDynamics.step
        and cls.step_batch is PendulumDynamics.step_batch
        and cls.step_angle is PendulumDynamics.step_angle
    )
