"""Tests for :mod:`spt_dgpq.oracle`: the exact minimum-reach-time search.

The pruned search is checked against plain brute-force enumeration on short horizons (the
three benchmarks and randomised linear, pendulum and generic problems with ball, box and
union targets, unsafe sets in the way, safety margins and state bounds), against closed-form
answers for a 1-D integrator, against the known pendulum values (infeasible within 20 steps
from ``th0 = pi/4``, 24 steps at ``T = 30``), and every witness is replayed through the env.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from numpy.typing import NDArray

import spt_dgpq.envs  # registers the benchmark ids
import spt_dgpq.oracle as new_oracle
import spt_dgpq.oracle as old_oracle
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import (
    AircraftPitchEnv,
    DCMotorEnv,
    InvertedPendulumEnv,
    LinearSystem,
    PendulumDynamics,
    ReachAvoidEnv,
)
from spt_dgpq.oracle import (
    OracleResult,
    brute_force_min_reach_time,
    min_reach_time,
    min_reach_times,
)
from spt_dgpq.oracle.pendulum import PendulumBound
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- helpers


def replay_env(env: ReachAvoidEnv, x0: FloatArray, actions: tuple[int, ...]) -> dict[str, Any]:
    """Run ``actions`` through the env from ``x0``; return the last info."""
    _, info = env.reset(options={"initial_state": x0})
    for i, a in enumerate(actions):
        _obs, _r, term, trunc, info = env.step(a)
        if term or trunc:
            assert i == len(actions) - 1, "episode ended before the witness did"
    return info


def assert_replays(env: ReachAvoidEnv, x0: FloatArray, res: OracleResult) -> None:
    """The witness reaches the target in exactly ``res.steps`` steps in the env."""
    assert res.steps is not None
    assert len(res.actions) == res.steps
    assert res.states.shape == (res.steps + 1, env.task.dim)
    np.testing.assert_array_equal(res.states[0], x0)
    if res.steps == 0:
        assert env.task.in_target(x0)
        return
    info = replay_env(env, x0, res.actions)
    assert info["reach_time"] == res.steps
    assert info["termination_reason"] == "target"
    assert info["cost"] == 0.0
    np.testing.assert_allclose(env.state, res.states[-1], rtol=0, atol=1e-12)


def assert_agree(problem: Any, starts: FloatArray, horizon: int) -> int:
    """Oracle == brute force on every start; returns the number of feasible starts."""
    feasible = 0
    for x0 in starts:
        res = min_reach_time(problem, x0, horizon=horizon)
        ref = brute_force_min_reach_time(problem, x0, horizon=horizon)
        assert res.steps == ref.steps, (x0.tolist(), res, ref)
        assert res.proved, res.method
        if ref.steps is not None:
            feasible += 1
            assert res.lower_bound == res.steps
        else:
            assert res.lower_bound == horizon + 1
    return feasible


def target_centre(env: ReachAvoidEnv) -> FloatArray:
    assert isinstance(env.task.target, Ball)
    out: FloatArray = env.task.target.center.copy()
    return out


def pendulum_obs(theta: FloatArray, w: FloatArray) -> FloatArray:
    out: FloatArray = np.stack([np.cos(theta), np.sin(theta), w], axis=1)
    return out


# --------------------------------------------------------------------------- vs brute force


def test_dc_motor_agrees_with_brute_force() -> None:
    env = DCMotorEnv()
    rng = np.random.default_rng(1)
    centre = target_centre(env)
    near = centre + rng.uniform([-1.0, -3.0, -10.0], [1.0, 3.0, 10.0], (240, 3))
    # around the unsafe ball, so that avoidance matters
    obstacle = np.array([math.pi / 4, 0.0, 0.0]) + rng.uniform(-0.6, 0.6, (40, 3))
    starts = np.concatenate([near, obstacle, env.task.sample_initial(rng, 20)])
    feasible = assert_agree(env, starts, horizon=6)
    assert 40 <= feasible <= 260  # both outcomes are exercised


@pytest.mark.slow
def test_dc_motor_agrees_with_brute_force_horizon_8() -> None:
    env = DCMotorEnv()
    rng = np.random.default_rng(2)
    starts = target_centre(env) + rng.uniform([-1.2, -3.0, -10.0], [1.2, 3.0, 10.0], (60, 3))
    assert assert_agree(env, starts, horizon=8) > 10


def test_aircraft_pitch_agrees_with_brute_force() -> None:
    env = AircraftPitchEnv()
    rng = np.random.default_rng(3)
    starts = np.concatenate(
        [
            rng.uniform([-1.2, -0.05, -1.2], [1.2, 0.05, 1.2], (260, 3)),
            np.array([0.7, 0.0, 0.0]) + rng.uniform(-0.25, 0.25, (40, 3)) * [1, 0.1, 1],
        ]
    )
    feasible = assert_agree(env, starts, horizon=8)
    assert 60 <= feasible <= 280


def test_pendulum_agrees_with_brute_force() -> None:
    env = InvertedPendulumEnv()
    rng = np.random.default_rng(4)
    wide = pendulum_obs(rng.uniform(-math.pi, math.pi, 150), rng.uniform(-8.0, 8.0, 150))
    near = pendulum_obs(rng.uniform(-1.5, 1.5, 150), rng.uniform(-3.0, 3.0, 150))
    feasible = assert_agree(env, np.concatenate([wide, near]), horizon=10)
    assert 30 <= feasible <= 250


def test_pendulum_paper_start_brute_force_horizon_20() -> None:
    env = InvertedPendulumEnv(variant="paper")
    x0 = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0])
    ref = brute_force_min_reach_time(env, x0, horizon=20)  # all 2^20 sequences
    res = min_reach_time(env, x0, horizon=20)
    assert ref.steps is None and res.steps is None and res.proved


def _random_linear_problem(
    rng: np.random.Generator, target_kind: str, m: int
) -> tuple[ReachAvoidTask, LinearSystem, FloatArray, FloatArray]:
    """A random stable-ish LTI system whose target is reachable along a random sequence."""
    d = int(rng.integers(2, 4))
    a = rng.normal(size=(d, d))
    a = a / max(np.abs(np.linalg.eigvals(a))) * rng.uniform(0.2, 1.0)
    b = rng.normal(size=(d, m))
    sys = LinearSystem(a, b, dt=0.1)
    k = int(rng.integers(2, 5))
    controls = rng.uniform(-2.0, 2.0, (k, m))
    x0 = rng.normal(size=d)
    x = x0.copy()
    path = []
    for _ in range(int(rng.integers(2, 7))):
        x = sys.step(x, controls[int(rng.integers(k))])
        path.append(x.copy())
    size = rng.uniform(0.05, 0.4)
    jitter = rng.normal(size=d) * size
    target: Any
    if target_kind == "ball":
        target = Ball(path[-1] + jitter, size)
    elif target_kind == "box":
        target = Box(path[-1] + jitter - size, path[-1] + jitter + size * rng.uniform(0.5, 2, d))
    else:
        target = Union([Ball(path[-1] + jitter, size), Box(path[0] - size, path[0] + size)])
    mid = path[len(path) // 2]
    unsafe = Ball(mid + rng.normal(size=d) * 0.05, rng.uniform(0.02, 0.15))
    spread = np.abs(x0) + 5.0
    task = ReachAvoidTask(
        initial_set=Box(x0 - 1e-3, x0 + 1e-3),
        target=target,
        unsafe=unsafe,
        horizon=8,
        safety_margin=float(rng.choice([0.0, 0.02])),
        state_bounds=Box(-spread * 3, spread * 3) if rng.random() < 0.3 else None,
    )
    return task, sys, controls, x0


@pytest.mark.parametrize("target_kind", ["ball", "box", "union"])
@pytest.mark.parametrize("m", [1, 2])
def test_random_linear_systems_agree_with_brute_force(target_kind: str, m: int) -> None:
    rng = np.random.default_rng(100 + 7 * m + len(target_kind))
    feasible = 0
    for _ in range(25):
        try:
            task, sys, controls, x0 = _random_linear_problem(rng, target_kind, m)
        except ConfigError:
            continue  # e.g. a start inside the target
        starts = np.concatenate([x0[None, :], x0 + rng.normal(size=(3, x0.size)) * 0.3])
        feasible += assert_agree((task, sys, controls), starts, horizon=int(rng.integers(4, 8)))
    assert feasible >= 10


@pytest.mark.parametrize("target_kind", ["ball", "box", "union"])
def test_pendulum_custom_targets_agree_with_brute_force(target_kind: str) -> None:
    rng = np.random.default_rng(200 + len(target_kind))
    dyn = PendulumDynamics()
    feasible = 0
    for _ in range(12):
        phi = rng.uniform(-math.pi, math.pi)
        c2 = rng.uniform(-3.0, 3.0)
        rho = rng.uniform(0.8, 1.2)
        centre = np.array([rho * math.cos(phi), rho * math.sin(phi), c2])
        target: Any
        if target_kind == "ball":
            target = Ball(centre, rng.uniform(0.3, 0.8))
        elif target_kind == "box":
            target = Box(centre - 0.3, centre + 0.3)
        else:
            target = Union([Ball(centre, 0.4), Box([-1.0, -0.3, -0.5], [-0.6, 0.3, 0.5])])
        th0 = phi + rng.uniform(-1.0, 1.0, 25)
        starts = pendulum_obs(th0, c2 + rng.uniform(-2.0, 2.0, 25))
        task = ReachAvoidTask(
            initial_set=Box([-1.0, -1.0, -8.0], [1.0, 1.0, 8.0]),
            target=target,
            unsafe=Ball(centre + np.array([0.3, 0.0, 1.0]), 0.2),
            horizon=9,
        )
        problem = (task, dyn, np.array([[-1.0], [0.0], [1.0]]))
        ok = [x for x in starts if not task.in_target(x)]
        feasible += assert_agree(problem, np.array(ok), horizon=9)
    assert feasible >= 20


class _Duffing:
    """A small nonlinear system without a specialised bound (generic search path)."""

    state_dim = 2
    control_dim = 1
    dt = 0.1

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        out: FloatArray = self.step_batch(x[None, :], u[None, :])[0]
        return out

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        v = x[:, 1] + self.dt * (x[:, 0] - x[:, 0] ** 3 + u[:, 0])
        out: FloatArray = np.stack([x[:, 0] + self.dt * v, v], axis=1)
        return out


def test_generic_dynamics_agree_with_brute_force() -> None:
    task = ReachAvoidTask(
        initial_set=Box([-1.5, -1.0], [1.5, 1.0]),
        target=Ball([1.0, 0.0], 0.15),
        unsafe=Box([0.3, -0.2], [0.5, 0.2]),
        horizon=9,
    )
    rng = np.random.default_rng(5)
    problem = (task, _Duffing(), np.array([[-2.0], [0.0], [2.0]]))
    feasible = assert_agree(problem, task.sample_initial(rng, 80), horizon=9)
    assert feasible >= 5


# --------------------------------------------------------------------------- closed form


def _integrator_problem(
    target: Any, dt: float, horizon: int, unsafe: Any = None
) -> tuple[ReachAvoidTask, LinearSystem, FloatArray]:
    task = ReachAvoidTask(
        initial_set=Box([-0.01], [0.01]),
        target=target,
        unsafe=unsafe if unsafe is not None else Box([-100.0], [-99.0]),
        horizon=horizon,
    )
    return task, LinearSystem([[0.0]], [[1.0]], dt), np.array([[-1.0], [1.0]])


@pytest.mark.parametrize("dist", [0.25, 1.0, 1.5, 2.75, 5.0, 7.25])
def test_integrator_exact_lattice_boundary_is_reached(dist: float) -> None:
    # dt = 0.25 is exact in binary: positions are exact multiples, and the closed target
    # [dist, dist + 1] is entered exactly on its boundary after dist / dt steps
    problem = _integrator_problem(Box([dist], [dist + 1.0]), 0.25, 40)
    res = min_reach_time(problem, np.array([0.0]))
    assert res.steps == round(dist / 0.25) and res.proved
    assert res.actions == (1,) * res.steps
    # a hair beyond the lattice point needs one more step
    problem = _integrator_problem(Box([dist + 1e-9], [dist + 1.0]), 0.25, 40)
    res = min_reach_time(problem, np.array([0.0]))
    assert res.steps == round(dist / 0.25) + 1 and res.proved


@pytest.mark.parametrize("dist", [0.03, 0.37, 1.02, 2.2222, 3.999])
def test_integrator_ceil_formula(dist: float) -> None:
    # distances away from the lattice: steps = ceil(D / (u_max dt)); the target is wide
    # enough (>= dt) for the last step to land inside; Ball and Box targets agree
    dt = 0.05
    expected = math.ceil(dist / dt)
    for target in (Box([dist], [dist + 0.5]), Ball([dist + 0.25], 0.25)):
        problem = _integrator_problem(target, dt, 100)
        res = min_reach_time(problem, np.array([0.0]))
        assert res.steps == expected and res.proved
        # and from the other side (mirror image)
        res = min_reach_time(problem, np.array([2 * dist + 0.5]))
        assert res.steps == expected and res.proved
        # a horizon one short is proven infeasible
        res = min_reach_time(problem, np.array([0.0]), horizon=expected - 1)
        assert res.steps is None and res.proved and res.lower_bound == expected


def test_integrator_blocked_by_unsafe_set_is_proven_infeasible() -> None:
    # the lattice point 0.5 lies in the unsafe box, and every path to x >= 1 must visit it
    problem = _integrator_problem(Box([1.0], [2.0]), 0.25, 40, unsafe=Box([0.4], [0.6]))
    res = min_reach_time(problem, np.array([0.0]))
    assert res.steps is None and res.proved
    # dedup merges the lattice, so the exhaustive refutation stays polynomial ...
    assert res.nodes_expanded < 20_000
    # ... while without it the 2^t sequences exhaust a budget 10x larger
    res = min_reach_time(problem, np.array([0.0]), dedup=False, max_nodes=200_000)
    assert res.steps is None and not res.proved and "budget" in res.method
    # when the lattice jumps over the unsafe set, the optimum is unchanged
    problem = _integrator_problem(Box([1.0], [2.0]), 0.25, 40, unsafe=Box([0.55], [0.7]))
    res = min_reach_time(problem, np.array([0.0]))
    assert res.steps == 4 and res.proved
    # a detour is impossible in 1-D, and the safety margin blocks too
    task, sys, ctrl = _integrator_problem(Box([1.0], [2.0]), 0.25, 40, unsafe=Box([0.55], [0.7]))
    task_m = ReachAvoidTask(task.initial_set, task.target, task.unsafe, 40, safety_margin=0.06)
    res = min_reach_time((task_m, sys, ctrl), np.array([0.0]))
    assert res.steps is None and res.proved


# --------------------------------------------------------------------------- known values


def test_pendulum_paper_start() -> None:
    env = InvertedPendulumEnv(variant="paper")
    x0 = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0])
    res = min_reach_time(env, x0)  # T = 20
    assert res.steps is None and res.proved and res.lower_bound == 21
    res = min_reach_time(env, x0, horizon=30)
    assert res.steps == 24 and res.proved
    long_env = InvertedPendulumEnv(variant="paper", horizon=30)
    assert_replays(long_env, x0, res)
    # the same through a Gymnasium wrapper
    wrapped = gym.make("spt_dgpq/InvertedPendulum-v0", variant="paper")
    assert min_reach_time(wrapped, x0, horizon=30).steps == 24


def test_trivial_cases() -> None:
    env = DCMotorEnv()
    inside = target_centre(env)
    res = min_reach_time(env, inside)
    assert (res.steps, res.actions, res.proved) == (0, (), True)
    assert res.states.shape == (1, 3)
    unsafe = np.array([math.pi / 4, 0.0, 0.0])
    res = min_reach_time(env, unsafe)
    assert res.steps is None and res.proved and res.states.shape == (1, 3)
    res = min_reach_time(env, np.array([0.5, 0.0, 0.0]), horizon=0)
    assert res.steps is None and res.proved


def test_upper_bound_caps_the_search() -> None:
    env = DCMotorEnv()
    x0 = np.array([0.3, 0.2, -0.5])
    best = min_reach_time(env, x0)
    assert best.steps is not None and best.proved
    same = min_reach_time(env, x0, upper_bound=best.steps + 5)
    assert same.steps == best.steps
    capped = min_reach_time(env, x0, upper_bound=best.steps - 1)
    assert capped.steps is None and capped.proved and capped.lower_bound == best.steps
    assert "upper_bound" in capped.method


def test_node_budget_reports_unproved() -> None:
    env = InvertedPendulumEnv()
    x0 = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    exact = min_reach_time(env, x0)
    res = min_reach_time(env, x0, max_nodes=20)
    assert exact.proved and not res.proved
    assert "budget" in res.method
    assert res.lower_bound <= exact.steps  # type: ignore[operator]
    if res.steps is not None:  # the best sequence found is still a valid witness
        assert res.steps >= exact.steps  # type: ignore[operator]
        assert_replays(env, x0, res)


def test_replay_through_env_for_every_benchmark() -> None:
    for env_id in spt_dgpq.envs.BENCHMARK_IDS:
        env = gym.make(env_id).unwrapped
        assert isinstance(env, ReachAvoidEnv)
        starts = env.task.sample_initial(np.random.default_rng(11), 8)
        for x0, res in zip(starts, min_reach_times(env, starts), strict=True):
            assert res.proved
            if res.steps is not None:
                assert_replays(env, x0, res)


def test_jobs_give_identical_results() -> None:
    env = DCMotorEnv()
    starts = env.task.sample_initial(np.random.default_rng(12), 12)
    one = min_reach_times(env, starts, jobs=1)
    two = min_reach_times(env, starts, jobs=2)
    for a, b in zip(one, two, strict=True):
        assert (a.steps, a.actions, a.proved, a.nodes_expanded) == (
            b.steps,
            b.actions,
            b.proved,
            b.nodes_expanded,
        )
        np.testing.assert_array_equal(a.states, b.states)


# --------------------------------------------------------------------------- feasibility

FEASIBILITY = [
    # env id, minimum feasible fraction (measured: 1.00 each), mean optimal steps range
    # (measured over these 100 starts: DC motor 18.1, aircraft pitch 3.4, pendulum 25.0)
    ("spt_dgpq/DCMotor-v0", 0.98, (15.0, 21.0)),
    ("spt_dgpq/AircraftPitch-v0", 0.95, (2.0, 5.0)),
    ("spt_dgpq/InvertedPendulum-v0", 0.98, (24.0, 26.0)),
]


@pytest.mark.parametrize(("env_id", "min_frac", "mean_range"), FEASIBILITY)
def test_benchmark_feasibility_fraction(
    env_id: str, min_frac: float, mean_range: tuple[float, float]
) -> None:
    env = gym.make(env_id).unwrapped
    assert isinstance(env, ReachAvoidEnv)
    starts = env.task.sample_initial(np.random.default_rng(0), 100)
    results = min_reach_times(env, starts)
    assert all(r.proved for r in results)
    steps = [r.steps for r in results if r.steps is not None]
    frac = len(steps) / len(results)
    mean = float(np.mean(steps))
    print(f"{env_id}: feasible {frac:.2f}, mean optimal steps {mean:.2f}, max {max(steps)}")
    assert frac >= min_frac
    assert mean_range[0] <= mean <= mean_range[1]
    if env_id.endswith("InvertedPendulum-v0"):
        assert 24 <= min(steps) and max(steps) <= 26


@pytest.mark.slow
def test_case_study_setting_feasibility() -> None:
    # paper section VI-F: actions {-2, -1, 1, 2}, T = 30 (measured: about 40 % feasible)
    env = DCMotorEnv(actions=(-2.0, -1.0, 1.0, 2.0), horizon=30)
    starts = env.task.sample_initial(np.random.default_rng(0), 200)
    results = min_reach_times(env, starts)
    assert all(r.proved for r in results)
    frac = sum(r.steps is not None for r in results) / len(results)
    print(f"case study: feasible {frac:.2f}")
    assert 0.25 <= frac <= 0.6


# --------------------------------------------------------------------------- validation


def test_invalid_inputs_raise_config_error() -> None:
    env = DCMotorEnv()
    with pytest.raises(ConfigError, match="x0"):
        min_reach_time(env, np.zeros(2))
    with pytest.raises(ConfigError, match="x0"):
        min_reach_time(env, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ConfigError, match="horizon"):
        min_reach_time(env, np.zeros(3), horizon=-1)
    with pytest.raises(ConfigError, match="horizon"):
        min_reach_time(env, np.zeros(3), horizon=2.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="upper_bound"):
        min_reach_time(env, np.zeros(3), upper_bound=-3)
    with pytest.raises(ConfigError, match="env_or_problem"):
        min_reach_time(object(), np.zeros(3))
    with pytest.raises(ConfigError, match="env_or_problem"):
        min_reach_time((env.task, env.dynamics), np.zeros(3))
    with pytest.raises(ConfigError, match="task"):
        min_reach_time(("task", env.dynamics, env.controls), np.zeros(3))
    with pytest.raises(ConfigError, match="actions"):
        min_reach_time((env.task, env.dynamics, []), np.zeros(3))
    with pytest.raises(ConfigError, match="jobs"):
        min_reach_times(env, np.zeros((2, 3)), jobs=0)
    with pytest.raises(ConfigError, match="starts"):
        min_reach_times(env, np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="max_nodes"):
        min_reach_time(env, np.zeros(3), max_nodes=0)
    with pytest.raises(ConfigError, match="horizon"):
        brute_force_min_reach_time(env, np.zeros(3), horizon=30)


def test_deprecated_module_path_reexports_the_package() -> None:
    assert old_oracle.__all__ == new_oracle.__all__
    for name in new_oracle.__all__:
        assert getattr(old_oracle, name) is getattr(new_oracle, name)


@pytest.mark.parametrize("kind", ["paper", "box_and_ball", "wide_ball"])
def test_pendulum_compiled_bound_equals_numpy_path(kind: str) -> None:
    dyn = PendulumDynamics()
    members: list[Any] = {
        "paper": [InvertedPendulumEnv().task.target],
        "box_and_ball": [Box([0.5, -0.5, -1.0], [1.0, 0.5, 1.0]), Ball([0.9, 0.3, 0.5], 0.3)],
        "wide_ball": [Ball([0.0, 1.0, 0.0], 2.0)],
    }[kind]
    bound = PendulumBound(dyn, np.array([[-2.0], [2.0]]), members)
    rng = np.random.default_rng(6)
    xs = pendulum_obs(rng.uniform(-math.pi, math.pi, 400), rng.uniform(-8.0, 8.0, 400))
    start = rng.integers(1, 20, 400)
    h_fast, s_fast = bound.lower_bound(xs, start, 30)
    h_ref, s_ref = bound._lower_bound_numpy(xs, start, 30)
    np.testing.assert_array_equal(h_fast, h_ref)
    np.testing.assert_allclose(s_fast, s_ref, rtol=0, atol=1e-12)
