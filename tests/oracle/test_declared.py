"""Tests for the oracle's bounds from declared step bounds (user nonlinear systems).

The Dubins car of ``examples/tasks/dubins_car.py`` declares ``step_box``, ``max_step`` and
``max_step_norms``. On short horizons (plain enumeration still feasible) the declared bound
of the start never exceeds the brute-force optimum, for every declaration alone and all
together, with a box obstacle in the way; proved answers equal brute force; a node budget
gives ``proved=False``; systems without a declaration still work; malformed or violated
declarations are one-line ``ConfigError``s naming the field.
"""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import Dynamics, ReachAvoidEnv
from spt_dgpq.envs.dynamics import MaxStepDynamics, StepBoxDynamics
from spt_dgpq.oracle import brute_force_min_reach_time, min_reach_time, min_reach_times
from spt_dgpq.oracle.declared import DeclaredBound
from spt_dgpq.oracle.gates import gate_length, member_distance
from spt_dgpq.oracle.search import make_bound
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

FloatArray = NDArray[np.float64]

_EXAMPLES = str(Path(__file__).resolve().parents[2] / "examples" / "tasks")


def _load_dubins() -> Any:
    # on sys.path (not loaded from the file) so that spawned oracle workers can unpickle it
    if _EXAMPLES not in sys.path:
        sys.path.insert(0, _EXAMPLES)
    return importlib.import_module("dubins_car").DubinsCar


DubinsCar = _load_dubins()


class _BoxOnly(DubinsCar):  # type: ignore[misc, valid-type]
    max_step = None
    max_step_norms = None


class _MaxStepOnly(DubinsCar):  # type: ignore[misc, valid-type]
    step_box = None
    max_step_norms = None


class _NormsOnly(DubinsCar):  # type: ignore[misc, valid-type]
    step_box = None
    max_step = None


class _Undeclared(DubinsCar):  # type: ignore[misc, valid-type]
    step_box = None
    max_step = None
    max_step_norms = None


ANG = 4.0  # the sets span every (wrapped) heading


def short_task(horizon: int = 10, margin: float = 0.02) -> ReachAvoidTask:
    """Start left, a box obstacle, the target right: optima of 5-10 steps at v dt = 0.1."""
    return ReachAvoidTask(
        initial_set=Box([-0.05, -0.25, -0.6], [0.1, 0.25, 0.6]),
        target=Box([0.65, -0.25, -ANG], [0.85, 0.25, ANG]),
        unsafe=Box([0.3, -0.12, -ANG], [0.45, 0.12, ANG]),
        horizon=horizon,
        safety_margin=margin,
    )


def starts_of(task: ReachAvoidTask, n: int, seed: int) -> FloatArray:
    out: FloatArray = task.sample_initial(np.random.default_rng(seed), n)
    return out


def root_bound(problem: tuple[Any, Any, Any], x0: FloatArray, horizon: int) -> int:
    bound = make_bound(problem[0], problem[1], np.asarray(problem[2]).reshape(-1, 1), horizon)
    start_bound = bound.for_start(x0, horizon) if hasattr(bound, "for_start") else bound
    h, _ = start_bound.lower_bound(x0[None, :], np.ones(1, dtype=np.int64), horizon)
    return int(h[0])


@pytest.mark.parametrize("cls", [DubinsCar, _BoxOnly, _MaxStepOnly, _NormsOnly])
def test_declared_bound_is_admissible_and_answers_are_exact(cls: type) -> None:
    task = short_task()
    problem = (task, cls(speed=1.0, dt=0.1), np.array([[-2.0], [0.0], [2.0]]))
    feasible = 0
    for x0 in starts_of(task, 40, 1):
        ref = brute_force_min_reach_time(problem, x0, horizon=10)
        res = min_reach_time(problem, x0, horizon=10)
        assert res.proved, res.method
        assert res.steps == ref.steps, (x0.tolist(), res, ref)
        h = root_bound(problem, x0, 10)
        if ref.steps is not None:
            feasible += 1
            assert h <= ref.steps, (x0.tolist(), h, ref.steps)
            assert res.lower_bound == res.steps
            for t, x in enumerate(ref.states[1:-1], start=1):  # along the optimal path
                assert root_bound(problem, x, 10) <= ref.steps - t, (x.tolist(), t)
    assert feasible >= 25


def test_bound_is_admissible_along_optimal_paths_and_wrapped_headings() -> None:
    # intermediate states of optimal witnesses (headings near the wrap included)
    task = ReachAvoidTask(
        initial_set=Box([-0.05, -0.25, 2.6], [0.1, 0.25, 3.14]),
        target=Box([-0.85, -0.25, -ANG], [-0.65, 0.25, ANG]),
        unsafe=Box([-0.45, -0.12, -ANG], [-0.3, 0.12, ANG]),
        horizon=10,
        safety_margin=0.02,
    )
    problem = (task, DubinsCar(1.0, 0.1), np.array([[-2.0], [0.0], [2.0]]))
    checked = 0
    for x0 in starts_of(task, 15, 2):
        ref = brute_force_min_reach_time(problem, x0, horizon=10)
        if ref.steps is None:
            continue
        for t, x in enumerate(ref.states[:-1]):
            # x is t steps into an optimal path: its own optimum is steps - t
            assert root_bound(problem, x, 10) <= ref.steps - t
            checked += 1
        assert min_reach_time(problem, x0, horizon=10).steps == ref.steps
    assert checked >= 30


def test_infeasible_is_proved_and_budget_is_flagged() -> None:
    task = short_task(horizon=4)  # too short to reach the target from the start set
    problem = (task, DubinsCar(1.0, 0.1), [-2.0, 0.0, 2.0])
    x0 = np.array([0.0, 0.2, 0.0])
    res = min_reach_time(problem, x0)
    assert res.steps is None and res.proved and res.lower_bound == 5
    # head-on at 0.3 m the car cannot turn away in time (proved by the cut boxes) ...
    head_on = brute_force_min_reach_time(problem, np.array([0.0, 0.0, 0.0]), horizon=10)
    long_problem = (short_task(horizon=30), DubinsCar(1.0, 0.1), [-2.0, 0.0, 2.0])
    res = min_reach_time(long_problem, np.array([0.0, 0.0, 0.0]))
    assert head_on.steps is None and res.steps is None and res.proved
    # ... but from 0.2 m to the side it can
    exact = min_reach_time(long_problem, x0)
    assert exact.proved and exact.steps is not None
    cut = min_reach_time(long_problem, x0, max_nodes=3, beam_width=0)
    assert not cut.proved and "budget" in cut.method
    assert cut.lower_bound <= exact.steps


def test_without_declaration_results_are_unproved_upper_bounds() -> None:
    task = short_task(horizon=30)
    problem = (task, _Undeclared(1.0, 0.1), [-2.0, 0.0, 2.0])
    x0 = np.array([-1.0, 0.2, 0.0])  # optimum ~17 steps: no exhaustive search within 20k nodes
    res = min_reach_time(problem, x0, max_nodes=20_000)
    declared = min_reach_time((task, DubinsCar(1.0, 0.1), [-2.0, 0.0, 2.0]), x0)
    assert declared.proved and "declared" in declared.method
    assert not res.proved and "none bound" in res.method
    assert res.steps is not None and res.steps >= declared.steps  # type: ignore[operator]
    # short horizons are still exhaustive (and exact) without any bound
    short = short_task()
    for x0 in starts_of(short, 5, 3):
        res = min_reach_time((short, _Undeclared(1.0, 0.1), [-2.0, 0.0, 2.0]), x0)
        ref = brute_force_min_reach_time((short, DubinsCar(1.0, 0.1), [-2.0, 0.0, 2.0]), x0)
        assert res.proved and res.steps == ref.steps


def test_protocols_are_optional() -> None:
    car = DubinsCar(1.0, 0.1)
    plain = _Undeclared(1.0, 0.1)
    assert isinstance(car, Dynamics) and isinstance(plain, Dynamics)
    assert isinstance(car, StepBoxDynamics) and isinstance(car, MaxStepDynamics)
    env = ReachAvoidEnv(plain, short_task(), [-2.0, 0.0, 2.0])
    assert env.reset(seed=0)[0].shape[0] >= 3


def test_env_and_process_pool_agree() -> None:
    env = ReachAvoidEnv(DubinsCar(1.0, 0.1), short_task(horizon=12), [-2.0, 0.0, 2.0])
    starts = starts_of(env.task, 6, 4)
    one = min_reach_times(env, starts)
    two = min_reach_times(env, starts, jobs=2)
    assert [(r.steps, r.actions, r.proved) for r in one] == [
        (r.steps, r.actions, r.proved) for r in two
    ]
    for x0, r in zip(starts, one, strict=True):
        if r.steps is None:
            continue
        env.reset(options={"initial_state": x0})
        info: dict[str, Any] = {}
        for a in r.actions:
            info = env.step(a)[4]
        assert info["termination_reason"] == "target" and info["reach_time"] == r.steps


def test_gate_length_is_a_lower_bound_on_polyline_length() -> None:
    # random polylines with steps <= L = 0.1, vertices outside the obstacle (margin 0.05 =
    # L / 2, so the continuous path avoids the obstacle's interior), ending in the target
    rng = np.random.default_rng(5)
    lo, hi = np.array([0.3, -0.12]), np.array([0.45, 0.12])
    member = ("box", np.array([0.65, -0.25]), np.array([0.85, 0.25]))
    goal = np.array([0.75, 0.0])
    starts, lengths = [], []
    for _ in range(3000):
        p = np.array([rng.uniform(-0.2, 0.25), rng.uniform(-0.3, 0.3)])
        q, length = p.copy(), 0.0
        for _ in range(25):
            step = (goal - q) / np.linalg.norm(goal - q) + rng.normal(size=2) * 1.5
            step *= 0.1 * rng.uniform(0.5, 1.0) / np.linalg.norm(step)
            q, length = q + step, length + float(np.linalg.norm(step))
            gap = np.maximum(np.maximum(lo - q, q - hi), 0.0)
            if np.linalg.norm(gap) <= 0.05:
                break  # unsafe vertex
            if np.all((q >= member[1]) & (q <= member[2])):
                starts.append(p)
                lengths.append(length)
                break
    assert len(starts) >= 100
    bound = gate_length(np.array(starts), [(lo, hi)], [member])
    assert np.all(bound <= np.array(lengths) + 1e-12)
    plain, _ = member_distance(np.array(starts), member)
    assert np.mean(bound > plain + 0.01) > 0.03  # the detour is seen (blocked starts)


@pytest.mark.parametrize("kind", ["box", "ball"])
def test_gate_length_of_a_box_is_at_most_that_of_each_of_its_points(kind: str) -> None:
    # the bound for the boxes [lo, hi] must hold for paths from any point of the box; the
    # mirrored ("below") side once swapped the box's first-coordinate corners (too large)
    gates = [(np.array([2.55, -0.75]), np.array([3.45, 0.75]))]
    member: Any = (
        ("box", np.array([5.0, -1.0]), np.array([6.0, 1.0]))
        if kind == "box"
        else ("ball", np.array([5.5, 0.2]), np.array([0.6]))
    )
    rng = np.random.default_rng(4)
    lo = rng.uniform([0.0, -2.0], [2.5, 2.0], (400, 2))
    hi = lo + rng.uniform(0.0, 0.5, (400, 2))
    boxes = gate_length(lo, gates, [member], hi)
    corners = [lo, hi, np.stack([lo[:, 0], hi[:, 1]], 1), np.stack([hi[:, 0], lo[:, 1]], 1)]
    inner = [lo + rng.uniform(0.0, 1.0, lo.shape) * (hi - lo) for _ in range(30)]
    points = np.min([gate_length(p, gates, [member]) for p in corners + inner], axis=0)
    assert np.all(boxes <= points + 1e-12)
    assert np.mean(boxes > 1.0) > 0.5  # not vacuous


def test_compiled_gate_kernel_equals_the_numpy_gate_length() -> None:
    # the per-row kernel the declared bound uses and gates.gate_length agree bitwise
    from spt_dgpq.oracle import _declared_nb

    gates = [
        (np.array([2.55, -0.75]), np.array([3.45, 0.75])),
        (np.array([1.0, 1.0]), np.array([1.5, 1.8])),
    ]
    members: list[Any] = [
        ("ball", np.array([5.5, 0.2]), np.array([0.6])),
        ("box", np.array([5.0, -1.0]), np.array([6.0, 1.0])),
    ]
    rng = np.random.default_rng(8)
    lo = rng.uniform([0.0, -2.0], [7.0, 2.0], (3000, 2))
    hi = lo + rng.uniform(0.0, 0.5, (3000, 2)) * (rng.uniform(size=(3000, 1)) < 0.5)
    packed = _declared_nb.pack(gates, members)
    for sub in ([members[0]], [members[1]], members):
        ref = gate_length(lo, gates, sub, hi)
        got = _declared_nb.gate_rows(lo, hi, packed[0], _declared_nb.pack(gates, sub)[1])
        np.testing.assert_array_equal(got, ref)


# --------------------------------------------------------------------------- validation


class _Declared:
    """A 2-D integrator-like system whose declarations the tests overwrite."""

    state_dim = 2
    control_dim = 1
    dt = 0.1

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        out: FloatArray = self.step_batch(x[None, :], u[None, :])[0]
        return out

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        out: FloatArray = x + 0.1 * np.concatenate([u, u], axis=1)
        return out


def _problem(**decl: Any) -> tuple[ReachAvoidTask, Any, FloatArray]:
    dyn = _Declared()
    for name, value in decl.items():
        setattr(dyn, name, value)
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -1.0], [-0.5, -0.5]),
        target=Union([Ball([1.0, 1.0], 0.2), Box([2.0, 2.0], [3.0, 3.0])]),
        unsafe=Box([5.0, 5.0], [6.0, 6.0]),
        horizon=40,
    )
    return task, dyn, np.array([[-1.0], [1.0]])


def _good_box(low: FloatArray, high: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    return low + 0.1 * u - 1e-12, high + 0.1 * u + 1e-12


@pytest.mark.parametrize(
    ("decl", "field"),
    [
        ({"max_step": [0.1]}, "max_step"),
        ({"max_step": [0.1, -0.1]}, "max_step"),
        ({"max_step": [0.1, math.nan]}, "max_step"),
        ({"max_step": "big"}, "max_step"),
        ({"max_step": [0.05, 0.05]}, "max_step"),  # violated by the step itself
        ({"max_step_norms": 0.1}, "max_step_norms"),
        ({"max_step_norms": [((0, 1),)]}, "max_step_norms[0]"),
        ({"max_step_norms": [((0, 2), 0.2)]}, "max_step_norms[0]"),
        ({"max_step_norms": [((0, 1), -1.0)]}, "max_step_norms[0]"),
        ({"max_step_norms": [((0, 1), 0.2), ((0, 1), 0.1)]}, "max_step_norms[1]"),
        ({"step_box": 3}, "step_box"),
        ({"step_box": lambda lo, hi, u: (lo, hi)}, "step_box"),  # does not enclose
        ({"step_box": lambda lo, hi, u: (lo[:1], hi)}, "step_box"),
        ({"step_box": lambda lo, hi, u: (hi + 1, lo)}, "step_box"),
        ({"step_box": lambda lo, hi, u: lo}, "step_box"),
    ],
)
def test_bad_declarations_are_one_line_config_errors(decl: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        min_reach_time(_problem(**decl), np.array([-0.7, -0.7]))
    message = str(err.value)
    assert message.startswith(field + ":"), message
    assert "\n" not in message


def test_good_declarations_prove_union_targets() -> None:
    for decl in (
        {"max_step": [0.1, 0.1]},
        {"max_step_norms": [((0, 1), 0.1 * math.sqrt(2.0))]},
        {"step_box": _good_box},
    ):
        problem = _problem(**decl)
        res = min_reach_time(problem, np.array([-0.7, -0.7]))
        assert res.proved and res.steps == 16, (decl, res)  # (1.7 sqrt(2) - 0.2) / 0.1414
        assert isinstance(make_bound(problem[0], problem[1], problem[2], 40), DeclaredBound)


def test_bound_is_admissible_from_random_states_around_the_obstacle() -> None:
    task = short_task(horizon=8)
    problem = (task, DubinsCar(1.0, 0.1), np.array([[-2.0], [0.0], [2.0]]))
    rng = np.random.default_rng(11)
    xs = np.stack(
        [rng.uniform(0.0, 0.6, 300), rng.uniform(-0.35, 0.35, 300), rng.uniform(-3.1, 3.1, 300)],
        axis=1,
    )
    xs = xs[~np.asarray(task.is_unsafe(xs)) & ~np.asarray(task.in_target(xs))][:120]
    feasible = 0
    for x in xs:
        ref = brute_force_min_reach_time(problem, x, horizon=8)
        if ref.steps is not None:
            feasible += 1
            assert root_bound(problem, x, 8) <= ref.steps, x.tolist()
    assert feasible >= 20
