"""Exact minimum reach time ("time-optimal oracle") over a discrete action set.

For a reach-avoid problem (Definition 2 of the paper) and a start ``x0`` this package finds the
smallest ``t`` in ``{0, ..., T}`` such that some action sequence ``a_0 .. a_{t-1}`` drives
``x_{k+1} = f(x_k, u_{a_k})`` from ``x0`` into the target at step ``t`` while every visited
state ``x_0 .. x_t`` stays more than ``safety_margin`` away from the unsafe set (a state in both
the target and the unsafe set counts as unsafe; leaving the task's ``state_bounds`` or becoming
non-finite ends the episode without success, as in :class:`~spt_dgpq.envs.ReachAvoidEnv`). It
returns a witness (the action sequence, replayed with the dynamics' own ``step``) and a proof
flag: for a feasible result ``proved=True`` means no shorter sequence exists, for an infeasible
one that no sequence of length ``<= T`` exists.

Algorithm
---------
Tree search over action sequences, vectorised with numpy over chunks of nodes, with

* an admissible *reach-time lower bound* ``h(x)``: the smallest ``j`` for which a convex
  over-approximation of the ``j``-step reachable set from ``x`` may meet the target. A node at
  depth ``t`` is pruned when ``t + h(x)`` exceeds the current depth bound ``N``.

  - :class:`~spt_dgpq.envs.LinearSystem`: zonotopes (:mod:`.linear`).
  - :class:`~spt_dgpq.envs.PendulumDynamics`: affine arithmetic (:mod:`.pendulum`).
  - Union targets are missed when every member is missed; other targets, other dynamics and
    subclasses that override ``step`` get no bound (exhaustive search with
    de-duplication).

  Both bounds are *inclusion monotone*: a child lies in its parent's one-step set, and the
  ``j``-step set of a point of the parent's one-step set lies in the parent's
  ``(j+1)``-step set, so ``h(child) >= h(parent) - 1`` and a child's scan starts there.
  The unsafe set and the gaps between the discrete actions only *remove* trajectories, so
  ignoring them keeps ``h`` a lower bound: **no node that can reach the target within the
  depth bound is ever pruned**.
* iterative deepening (IDA*) on the depth bound ``N = h(x0), h(x0) + 1, ..., T``
  (:mod:`.search`). Each round first runs a beam search (the ``beam_width`` children of lowest
  ``(h, score)`` per depth, ``score`` measuring how deep the relaxed reachable set reaches into
  the target), which usually finds a length-``N`` sequence at once (and, if it never had to
  drop a node, is itself exhaustive), and otherwise an exhaustive depth-first search over
  chunks of at most ``chunk_size`` nodes, which finds one or refutes ``N``. Since every
  ``N' < N`` was refuted before, a sequence found in round ``N`` is optimal. Memory is bounded
  by about ``T * |U| * chunk_size`` nodes. ``upper_bound`` (e.g. a learned policy's reach
  time) caps ``N``;
* exact de-duplication of bitwise-identical states within a chunk, where sequences can
  coincide: nonlinear dynamics (speed clipping merges states) and linear systems in which
  swapping two actions gives the same state (``(A - I) B (u_a - u_b) = 0``, e.g.
  integrators). States that are merely *close* are never merged: that would not be exact.

Arithmetic: the search steps states in batches; target and unsafe decisions for states within
``1e-9`` of a set boundary are re-made on the state replayed with the dynamics' scalar ``step``
(the environment's arithmetic), and the returned witness is always replayed and re-checked
that way. A node budget (``max_nodes``) or a wall-clock budget (``max_seconds``) turns an
unfinished search into ``proved=False`` (said in ``method``, with the best sequence found and
the proven lower bound), never into a silent approximation. Results are deterministic, except
that one stopped by ``max_seconds`` depends on the machine's speed.

Black-box plants
----------------
For a plant of at most 4 dimensions that the search cannot prove anything about (a user
system with no declared step bounds, a long horizon), :func:`grid_min_reach_times`
(:mod:`.grid`) computes the first-passage time by dynamic programming on a grid, with a
resolution error estimate and a greedy witness replayed with the plant's ``step`` (a true
upper bound). Its answers are :class:`GridResult` objects, approximate and labelled so
(``proved=False``, ``method`` starting with ``"approximate (grid h=..."``).

Modules: :mod:`._common` (result type, problem extraction, the bound protocol),
:mod:`.linear`, :mod:`.pendulum` (the bounds), :mod:`.search` (the solver), :mod:`.api`
(the public functions re-exported here) and :mod:`.grid` (the approximate grid solver).
"""

from __future__ import annotations

from spt_dgpq.oracle._common import OracleResult
from spt_dgpq.oracle.api import (
    brute_force_min_reach_time,
    min_reach_time,
    min_reach_times,
)
from spt_dgpq.oracle.grid import GridResult, grid_min_reach_time, grid_min_reach_times

__all__ = [
    "GridResult",
    "OracleResult",
    "brute_force_min_reach_time",
    "grid_min_reach_time",
    "grid_min_reach_times",
    "min_reach_time",
    "min_reach_times",
]
