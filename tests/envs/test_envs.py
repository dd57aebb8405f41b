"""Tests for :mod:`spt_dgpq.envs`: Gymnasium API, episode logic, benchmarks and overrides."""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import (
    BENCHMARK_IDS,
    AircraftPitchEnv,
    DCMotorEnv,
    InvertedPendulumEnv,
    LinearSystem,
    PendulumStartSet,
    ReachAvoidEnv,
    dc_motor_system,
)
from spt_dgpq.sets import Ball, Box
from spt_dgpq.stl import eventually_robustness, reach_avoid_robustness
from spt_dgpq.tasks import ReachAvoidTask

AIRCRAFT = "spt_dgpq/AircraftPitch-v0"
DCMOTOR = "spt_dgpq/DCMotor-v0"
PENDULUM = "spt_dgpq/InvertedPendulum-v0"


def make(env_id, **kwargs):
    return gym.make(env_id, **kwargs).unwrapped


def quiet_check_env(env):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*Box observation space (min|max)imum.*")
        check_env(env)


def rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), None, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.copy(), r, info))
        if term or trunc:
            break
    return out


def double_integrator_env(**kwargs):
    task = ReachAvoidTask(
        initial_set=Box([-2.0, 0.0], [-1.0, 0.0]),
        target=Ball([0.0, 0.0], 0.2),
        unsafe=Ball([5.0, 5.0], 0.1),
        horizon=kwargs.pop("horizon", 50),
    )
    dyn = LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1)
    return ReachAvoidEnv(dyn, task, kwargs.pop("actions", [-1.0, 0.0, 1.0]), **kwargs)


# --------------------------------------------------------------------------- Gymnasium API


def test_benchmark_ids_registered():
    assert set(BENCHMARK_IDS) == {DCMOTOR, AIRCRAFT, PENDULUM}
    for env_id in BENCHMARK_IDS:
        assert env_id in gym.registry
    assert isinstance(make(DCMOTOR), DCMotorEnv)
    assert isinstance(make(AIRCRAFT), AircraftPitchEnv)
    assert isinstance(make(PENDULUM), InvertedPendulumEnv)


@pytest.mark.parametrize("env_id", BENCHMARK_IDS)
def test_check_env_on_every_benchmark(env_id):
    quiet_check_env(make(env_id))


@pytest.mark.parametrize("env_id", BENCHMARK_IDS)
@pytest.mark.parametrize("reward", ["spt", "phi", "distance"])
def test_check_env_every_reward(env_id, reward):
    quiet_check_env(make(env_id, reward=reward))


def test_spaces_and_observation_layout():
    for env_id in BENCHMARK_IDS:
        for reward, extra in (("spt", 1), ("phi", 0), ("distance", 0)):
            env = make(env_id, reward=reward)
            d = env.task.dim
            assert env.observation_space.shape == (d + extra,)
            assert env.observation_space.dtype == np.float32
            assert env.action_space.n == env.actions.shape[0]
            obs, _ = env.reset(seed=3)
            assert obs.dtype == np.float32 and obs.shape == (d + extra,)
            np.testing.assert_array_equal(obs[:d], env.state.astype(np.float32))
            np.testing.assert_array_equal(env.state_from_obs(obs), obs[:d].astype(np.float64))
            if extra:
                assert obs[d] == np.float32(-env.task.target_distance(env.state))
            states = [env.state]
            for a in [0, env.action_space.n - 1, 0]:
                obs, _, term, trunc, _ = env.step(a)
                states.append(env.state)
                assert obs.dtype == np.float32 and obs.shape == (d + extra,)
                np.testing.assert_array_equal(obs[:d], env.state.astype(np.float32))
                if extra:
                    r_prev = eventually_robustness(env.task.target_distance(np.array(states)))
                    assert obs[d] == np.float32(r_prev[-1])
                if term or trunc:
                    break


def test_info_robustness_matches_offline_stl():
    env = make(DCMOTOR, safety_margin=0.05)
    env.reset(seed=11)
    states = [env.state]
    infos = []
    rng = np.random.default_rng(0)
    for _ in range(30):
        _, _, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
        states.append(env.state)
        infos.append(info)
        if term or trunc:
            break
    xs = np.array(states)
    rho = reach_avoid_robustness(
        env.task.target_distance(xs), env.task.unsafe_distance(xs), env.task.safety_margin
    )
    got = [info["robustness"] for info in infos]
    np.testing.assert_allclose(got, rho[1:], rtol=0, atol=1e-12)
    assert [info["t"] for info in infos] == list(range(1, len(infos) + 1))
    np.testing.assert_allclose(
        [info["distance_to_target"] for info in infos],
        env.task.target_distance(xs[1:]),
        atol=1e-12,
    )


# --------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("env_id", BENCHMARK_IDS)
def test_same_seed_same_episode(env_id):
    actions = list(np.random.default_rng(1).integers(0, 2, size=40))
    runs = [rollout(make(env_id), 7, actions) for _ in range(2)]
    assert len(runs[0]) == len(runs[1])
    for (o1, r1, i1), (o2, r2, i2) in zip(*runs, strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and i1 == i2
    # re-seeding the same instance reproduces the episode too
    env = make(env_id)
    first = rollout(env, 7, actions)
    again = rollout(env, 7, actions)
    for (o1, r1, _), (o2, r2, _) in zip(first, again, strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


@pytest.mark.parametrize("env_id", [DCMOTOR, AIRCRAFT])
def test_different_seeds_differ(env_id):
    starts = {tuple(make(env_id).reset(seed=s)[0].tolist()) for s in range(5)}
    assert len(starts) == 5


def test_pendulum_feasible_starts_differ_across_seeds():
    starts = {tuple(make(PENDULUM).reset(seed=s)[0].tolist()) for s in range(5)}
    assert len(starts) == 5


# --------------------------------------------------------------------------- reset options


@pytest.mark.parametrize("env_id", BENCHMARK_IDS)
def test_reset_initial_state(env_id):
    env = make(env_id)
    x0 = np.array(env.task.sample_initial(np.random.default_rng(2)))
    obs, info = env.reset(seed=0, options={"initial_state": x0.tolist()})
    np.testing.assert_array_equal(env.state, x0)
    np.testing.assert_array_equal(obs[: x0.shape[0]], x0.astype(np.float32))
    assert info["t"] == 0 and info["cost"] == 0.0 and info["termination_reason"] is None
    assert info["distance_to_target"] == env.task.target_distance(x0)
    # the env keeps its own copy
    x0[0] += 1.0
    assert env.state[0] != x0[0]


def test_reset_option_errors(config_error: Any):
    env = make(DCMOTOR)
    with config_error("options"):
        env.reset(options={"init_state": [0.0, 0.0, 0.0]})
    with config_error("options"):
        env.reset(options={"initial_state": [3.0, 0.0, 0.0], "x_init": 1.0})
    with config_error("initial_state"):
        env.reset(options={"initial_state": [0.0, 0.0]})
    with config_error("initial_state"):
        env.reset(options={"initial_state": [0.0, math.nan, 0.0]})
    # options=None and an empty dict are fine
    env.reset(options=None)
    env.reset(options={})


def test_builtin_and_task_state_names_are_exposed_the_same_way():
    motor = make(DCMOTOR)
    assert motor.state_names == ("angle θ", "angular velocity θ̇", "current i")
    assert motor.state_units == ("rad", "rad/s", "A")
    assert motor.state_labels == ("angle θ [rad]", "angular velocity θ̇ [rad/s]", "current i [A]")
    assert make(AIRCRAFT).state_labels[1] == "pitch rate q"  # no unit: no brackets
    assert make(PENDULUM).state_labels == ("cos θ", "sin θ", "angular velocity θ̇ [rad/s]")
    assert motor.task.state_names is None  # the benchmarks' tasks (and their records) unchanged
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -0.1], [-0.8, 0.1]),
        target=Ball([0.5, 0.0], 0.3),
        unsafe=Ball([0.0, 2.0], 0.2),
        horizon=20,
        state_names=("p", "v"),
        state_units=("m", "m/s"),
    )
    dyn = LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1)
    env = ReachAvoidEnv(dyn, task, [-1.0, 1.0])
    assert env.state_names == ("p", "v") and env.state_labels == ("p [m]", "v [m/s]")
    assert DCMotorEnv().coordinate_text(2) == "x2 (current i)"
    unnamed = ReachAvoidTask(task.initial_set, task.target, task.unsafe, 20)
    plain = ReactiveUnnamed(dyn, unnamed, [-1.0, 1.0])
    assert plain.state_names is None and plain.state_labels == ("x0", "x1")
    assert plain.coordinate_text(1) == "x1"


class ReactiveUnnamed(ReachAvoidEnv):
    """A user subclass without names (its class name must not matter)."""


class NamedByClass(ReachAvoidEnv):
    """A user subclass that names its coordinates."""

    default_state_names = ("p", "v")
    default_state_units = ("m", "")


def test_a_subclass_names_its_coordinates():
    task = ReachAvoidTask(
        Box([-1.0, -0.1], [-0.8, 0.1]), Ball([0.5, 0.0], 0.3), Ball([0, 2], 0.2), 9
    )
    env = NamedByClass(LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1), task, [-1.0, 1.0])
    assert env.state_labels == ("p [m]", "v")


def test_initial_state_errors_name_the_coordinate(config_error: Any):
    env = make(DCMOTOR)
    with config_error(r"initial_state: x1 \(angular velocity θ̇\) is nan; pass a finite state"):
        env.reset(options={"initial_state": [0.0, math.nan, 0.0]})
    with config_error(r"initial_state: x2 \(current i\) = 1e\+39 exceeds the float32 range"):
        env.reset(options={"initial_state": [0.0, 0.0, 1e39]})


def test_reset_in_target_is_refused(config_error):
    env = make(AIRCRAFT)
    with config_error("initial_state: .* inside the target"):
        env.reset(options={"initial_state": [0.1, 0.0, 0.0]})


# --------------------------------------------------------------------------- episode end


def test_terminated_on_target():
    env = make(AIRCRAFT)
    x0 = np.array([0.55, 0.0, 0.0])
    nxt = env.dynamics.step(x0, env.actions[0])
    assert env.task.target_distance(x0) > 0 and env.task.target_distance(nxt) <= 0
    assert not env.task.is_unsafe(nxt)
    _, info0 = env.reset(options={"initial_state": x0})
    assert info0["is_success"] is False and info0["reach_time"] is None
    _, r, term, trunc, info = env.step(0)
    assert term is True and trunc is False
    assert info["is_success"] is True and info["reach_time"] == info["t"] == 1
    assert info["termination_reason"] == "target" and info["cost"] == 0.0
    assert r == env.reward_fn.r_max
    assert info["robustness"] >= 0.0
    np.testing.assert_allclose(env.state, nxt, rtol=0, atol=0)
    with pytest.raises(RuntimeError):
        env.step(0)


def test_terminated_on_unsafe():
    env = make(AIRCRAFT, reward_kwargs={"unsafe_penalty": 2.0})
    x0 = np.array([0.9, 0.0, 0.0])
    nxt = env.dynamics.step(x0, env.actions[0])
    assert env.task.unsafe_distance(nxt) <= 0.0 < env.task.unsafe_distance(x0)
    env.reset(options={"initial_state": x0})
    _, r, term, trunc, info = env.step(0)
    assert term is True and trunc is False
    assert info["termination_reason"] == "unsafe" and info["cost"] == 1.0
    assert info["is_success"] is False and info["reach_time"] is None
    assert info["robustness"] < 0
    expected_prev = max(-env.task.target_distance(x0), -env.task.target_distance(nxt))
    assert r == pytest.approx(expected_prev - 2.0, abs=1e-12)
    with pytest.raises(RuntimeError):
        env.step(1)


def test_terminated_on_unsafe_margin():
    x0 = np.array([0.9, 0.0, 0.0])
    plain = make(AIRCRAFT)
    nxt = plain.dynamics.step(x0, plain.actions[1])
    du = plain.task.unsafe_distance(nxt)
    assert 0.0 < du < 0.09 < plain.task.unsafe_distance(x0)
    plain.reset(options={"initial_state": x0})
    _, _, term, _, info = plain.step(1)
    assert term is False and info["cost"] == 0.0
    margin = make(AIRCRAFT, safety_margin=0.09)
    margin.reset(options={"initial_state": x0})
    _, _, term, trunc, info = margin.step(1)
    assert term is True and trunc is False
    assert info["termination_reason"] == "unsafe" and info["cost"] == 1.0
    reach = max(-margin.task.target_distance(x0), -margin.task.target_distance(nxt))
    assert info["robustness"] == pytest.approx(min(reach, du - 0.09), abs=1e-12)


def test_truncated_at_horizon():
    env = gym.make(DCMOTOR, horizon=3)
    assert env.unwrapped.horizon == 3 and env.unwrapped.task.horizon == 3
    env.reset(seed=0, options={"initial_state": [math.pi, 0.0, 0.0]})
    for t in range(1, 4):
        _, _, term, trunc, info = env.step(0)
        assert term is False
        assert trunc is (t == 3)
        assert info["t"] == t
    assert info["termination_reason"] == "horizon" and info["is_success"] is False
    with pytest.raises(RuntimeError):
        env.step(0)
    # reset starts a fresh episode
    _, info = env.reset(seed=1)
    assert info["t"] == 0
    env.step(0)


class NaNDynamics:
    """A tiny user-defined system that blows up on the second step (a plant failure)."""

    state_dim = 2
    control_dim = 1
    dt = 0.1
    non_finite_ends_episode = True  # without it, its NaN would be a ConfigError

    def __init__(self):
        self.calls = 0

    def step(self, x, u):
        self.calls += 1
        if self.calls >= 2:
            return np.array([math.nan, 0.0])
        return x + np.array([0.1 * u[0], 0.0])

    def step_batch(self, x, u):
        return np.stack([self.step(xi, ui) for xi, ui in zip(x, u, strict=True)])


@pytest.mark.parametrize("reward", ["spt", "phi", "distance"])
def test_non_finite_dynamics_end_the_episode(reward):
    task = ReachAvoidTask(
        initial_set=Box([-2.0, 0.0], [-1.0, 0.0]),
        target=Ball([0.0, 0.0], 0.2),
        unsafe=Ball([5.0, 5.0], 0.1),
        horizon=10,
    )
    env = ReachAvoidEnv(NaNDynamics(), task, [-1.0, 1.0], reward=reward)
    env.reset(options={"initial_state": [-1.5, 0.0]})
    obs1, _, term, _, _ = env.step(1)
    assert term is False
    obs, r, term, trunc, info = env.step(1)
    assert term is True and trunc is False
    assert info["termination_reason"] == "non_finite"
    assert info["cost"] == 0.0 and info["is_success"] is False
    assert np.all(np.isfinite(obs)) and math.isfinite(r)
    np.testing.assert_array_equal(obs, obs1)  # the last finite state is kept
    np.testing.assert_allclose(env.state, [-1.4, 0.0], atol=1e-15)
    with pytest.raises(RuntimeError):
        env.step(0)


def test_out_of_bounds_ends_episode():
    task = ReachAvoidTask(
        initial_set=Box([-2.0, 0.0], [-1.0, 0.0]),
        target=Ball([0.0, 0.0], 0.2),
        unsafe=Ball([5.0, 5.0], 0.1),
        horizon=50,
        state_bounds=Box([-2.001, -1.0], [2.0, 1.0]),
    )
    env = ReachAvoidEnv(LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1), task, [-1.0])
    env.reset(options={"initial_state": [-2.0, 0.0]})
    _, _, term, _, info = env.step(0)
    assert term is True and info["termination_reason"] == "out_of_bounds"
    assert info["cost"] == 0.0


def test_step_before_reset_and_bad_action(config_error: Any):
    env = double_integrator_env()
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset(seed=0)
    with config_error("action"):
        env.step(3)
    with config_error("action"):
        env.step(-1)
    env.step(np.int64(2))


def test_terminate_on_target_false_continues():
    env = make(AIRCRAFT, terminate_on_target=False)
    env.reset(options={"initial_state": [0.55, 0.0, 0.0]})
    _, r, term, trunc, info = env.step(0)
    assert not term and not trunc
    assert info["is_success"] and info["reach_time"] == 1 and info["termination_reason"] is None
    assert r == env.reward_fn.r_max
    steps_after = 0
    while True:
        _, r, term, trunc, info = env.step(2)
        steps_after += 1
        assert info["is_success"] is True and info["reach_time"] == 1
        if term or trunc:
            break
    assert steps_after >= 2
    # in-target steps keep paying r_max while the episode runs
    env.reset(options={"initial_state": [0.55, 0.0, 0.0]})
    env.step(0)
    _, r, term, trunc, info = env.step(1)
    assert env.task.in_target(env.state)
    assert r == env.reward_fn.r_max and not term and not trunc
    assert info["reach_time"] == 1 and info["t"] == 2


def test_pendulum_terminate_on_target_false_runs_to_horizon():
    env = make(PENDULUM, terminate_on_target=False, horizon=5)
    th = 0.52  # just outside the target (a start inside it is refused, see test_reliability)
    env.reset(options={"initial_state": [math.cos(th), math.sin(th), -2.0]})
    for t in range(1, 6):
        _, _, term, trunc, info = env.step(1)
        assert term is False and trunc is (t == 5)
    assert info["termination_reason"] == "horizon"


# --------------------------------------------------------------------------- benchmarks


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        (DCMOTOR, {}),
        (DCMOTOR, {"safety_margin": 0.2}),
        (AIRCRAFT, {}),
        (AIRCRAFT, {"safety_margin": 0.05}),
        (PENDULUM, {}),
    ],
)
def test_benchmark_starts_never_in_target_or_unsafe(env_id, kwargs):
    env = make(env_id, **kwargs)
    env.reset(seed=123)
    starts = [env.state]
    for _ in range(1999):
        env.reset()
        starts.append(env.state)
    xs = np.array(starts)
    assert np.all(env.task.target_distance(xs) > 0.0)
    assert np.all(env.task.unsafe_distance(xs) > env.task.safety_margin)
    assert np.all(env.task.initial_set.contains(xs))
    assert len({tuple(x) for x in xs.tolist()}) > 1900


def test_benchmark_defaults_match_paper():
    dc = make(DCMOTOR)
    assert dc.horizon == 100 and dc.dynamics.dt == 0.05
    np.testing.assert_array_equal(dc.actions.ravel(), [-10, -5, -2, 2, 5, 10])
    np.testing.assert_array_equal(dc.task.initial_set.low, [0, -1, -1])
    np.testing.assert_array_equal(dc.task.initial_set.high, [math.pi, 1, 1])
    np.testing.assert_array_equal(dc.task.target.center, [math.pi / 2, 0, 0])
    assert dc.task.target.radius == 0.5 and dc.task.unsafe.radius == 0.2
    np.testing.assert_array_equal(dc.task.unsafe.center, [math.pi / 4, 0, 0])
    assert dc.task.distance_bound == pytest.approx(math.sqrt((math.pi / 2) ** 2 + 2) - 0.5)
    ac = make(AIRCRAFT)
    assert ac.horizon == 30
    np.testing.assert_array_equal(ac.actions.ravel(), [-10, 0, 10])
    np.testing.assert_array_equal(ac.task.unsafe.center, [0.7, 0, 0])
    assert ac.task.unsafe.radius == 0.1 and ac.task.target.radius == 0.5
    pe = make(PENDULUM)
    assert pe.variant == "feasible" and pe.horizon == 30
    np.testing.assert_array_equal(pe.actions.ravel(), [-1, 1])
    np.testing.assert_array_equal(pe.task.target.center, [1, 0, 0])
    np.testing.assert_array_equal(pe.task.unsafe.center, [0, 1, 3])
    assert isinstance(pe.task.initial_set, PendulumStartSet)
    assert pe.task.initial_set.theta == (-math.pi / 4, math.pi / 4)


def test_pendulum_paper_variant_start():
    env = make(PENDULUM, variant="paper")
    assert env.horizon == 20
    expected = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(env.state, expected)
        np.testing.assert_array_equal(env.state, [math.cos(math.pi / 4), math.sin(math.pi / 4), 0])
        np.testing.assert_array_equal(obs[:3], expected.astype(np.float32))
        assert info["is_success"] is False
    # explicit overrides win over the variant
    env = make(PENDULUM, variant="paper", horizon=25, initial_theta=(0.6, 0.6))
    assert env.horizon == 25
    env.reset(seed=0)
    np.testing.assert_allclose(env.state, [math.cos(0.6), math.sin(0.6), 0.0], atol=1e-15)


def test_pendulum_feasible_starts_are_at_rest_in_range():
    env = make(PENDULUM)
    env.reset(seed=0)
    for _ in range(200):
        env.reset()
        c, s, w = env.state
        assert w == 0.0 and abs(math.hypot(c, s) - 1.0) < 1e-12
        assert abs(math.atan2(s, c)) <= math.pi / 4 + 1e-12


OVERRIDES = [
    (DCMOTOR, {"dt": 0.1}, lambda e: e.dynamics.dt == 0.1),
    (DCMOTOR, {"horizon": 7}, lambda e: e.horizon == e.task.horizon == 7),
    (DCMOTOR, {"actions": [-1.0, 1.0]}, lambda e: e.actions.ravel().tolist() == [-1.0, 1.0]),
    (
        DCMOTOR,
        {"initial_low": [0.0, 0.0, 0.0], "initial_high": [1.0, 0.5, 0.5]},
        lambda e: e.task.initial_set.high.tolist() == [1.0, 0.5, 0.5],
    ),
    (DCMOTOR, {"target_center": [2.0, 0.0, 0.0]}, lambda e: e.task.target.center[0] == 2.0),
    (DCMOTOR, {"target_radius": 0.3}, lambda e: e.task.target.radius == 0.3),
    (DCMOTOR, {"unsafe_center": [3.0, 0.0, 0.0]}, lambda e: e.task.unsafe.center[0] == 3.0),
    (DCMOTOR, {"unsafe_radius": 0.1}, lambda e: e.task.unsafe.radius == 0.1),
    (DCMOTOR, {"safety_margin": 0.05}, lambda e: e.task.safety_margin == 0.05),
    (
        DCMOTOR,
        {"motor": {"J": 0.02, "L": 0.25}},
        lambda e: np.array_equal(e.dynamics.A, dc_motor_system(J=0.02, L=0.25).A),
    ),
    (DCMOTOR, {"reward": "phi"}, lambda e: e.reward_fn.name == "phi"),
    (DCMOTOR, {"reward_kwargs": {"gamma": 0.9}}, lambda e: e.reward_fn.gamma == 0.9),
    (DCMOTOR, {"terminate_on_target": False}, lambda e: e.terminate_on_target is False),
    (AIRCRAFT, {"dt": 0.02}, lambda e: e.dynamics.dt == 0.02),
    (AIRCRAFT, {"horizon": 3}, lambda e: e.horizon == 3),
    (AIRCRAFT, {"actions": [-5.0, 5.0]}, lambda e: e.actions.ravel().tolist() == [-5.0, 5.0]),
    (
        AIRCRAFT,
        {"initial_low": [-1.0, 0.0, 0.0], "initial_high": [-0.6, 0.0, 0.0]},
        lambda e: e.task.initial_set.high[0] == -0.6,
    ),
    (AIRCRAFT, {"target_center": [0.1, 0.0, 0.0]}, lambda e: e.task.target.center[0] == 0.1),
    (AIRCRAFT, {"target_radius": 0.4}, lambda e: e.task.target.radius == 0.4),
    (AIRCRAFT, {"unsafe_center": [-0.8, 0.0, 0.0]}, lambda e: e.task.unsafe.center[0] == -0.8),
    (AIRCRAFT, {"unsafe_radius": 0.05}, lambda e: e.task.unsafe.radius == 0.05),
    (AIRCRAFT, {"safety_margin": 0.02}, lambda e: e.task.safety_margin == 0.02),
    (AIRCRAFT, {"reward": "distance"}, lambda e: e.reward_fn.name == "distance"),
    (
        AIRCRAFT,
        {"reward": "phi", "reward_kwargs": {"window": 4}},
        lambda e: e.reward_fn.window == 4,
    ),
    (AIRCRAFT, {"terminate_on_target": False}, lambda e: e.terminate_on_target is False),
    (PENDULUM, {"variant": "paper"}, lambda e: e.variant == "paper" and e.horizon == 20),
    (
        PENDULUM,
        {"initial_theta": (0.6, 0.7)},
        lambda e: e.task.initial_set.theta == (0.6, 0.7),
    ),
    (
        PENDULUM,
        {"initial_theta_dot": (-0.5, 0.5)},
        lambda e: e.task.initial_set.theta_dot == (-0.5, 0.5),
    ),
    (PENDULUM, {"horizon": 40}, lambda e: e.horizon == 40),
    (PENDULUM, {"dt": 0.02}, lambda e: e.dynamics.dt == 0.02),
    (PENDULUM, {"actions": [-2.0, 0.0, 2.0]}, lambda e: e.action_space.n == 3),
    (PENDULUM, {"target_center": [1.0, 0.0, 0.5]}, lambda e: e.task.target.center[2] == 0.5),
    (PENDULUM, {"target_radius": 0.3}, lambda e: e.task.target.radius == 0.3),
    (PENDULUM, {"unsafe_center": [0.0, -1.0, -3.0]}, lambda e: e.task.unsafe.center[2] == -3.0),
    (PENDULUM, {"unsafe_radius": 0.2}, lambda e: e.task.unsafe.radius == 0.2),
    (PENDULUM, {"safety_margin": 0.1}, lambda e: e.task.safety_margin == 0.1),
    (PENDULUM, {"g": 9.81}, lambda e: e.dynamics.g == 9.81),
    (PENDULUM, {"max_speed": 5.0}, lambda e: e.dynamics.max_speed == 5.0),
    (PENDULUM, {"reward": "distance"}, lambda e: e.reward_fn.name == "distance"),
    (
        PENDULUM,
        {"reward_kwargs": {"r_max": 50.0}},
        lambda e: e.reward_fn.r_max == 50.0,
    ),
    (PENDULUM, {"terminate_on_target": False}, lambda e: e.terminate_on_target is False),
]


@pytest.mark.parametrize(
    ("env_id", "kwargs", "check"),
    OVERRIDES,
    ids=[f"{i.split('/')[1]}-{'-'.join(k)}" for i, k, _ in OVERRIDES],
)
def test_gym_make_overrides(env_id, kwargs, check):
    env = make(env_id, **kwargs)
    assert check(env)
    env.reset(seed=0)
    env.step(0)


def test_gym_make_overrides_change_behaviour():
    # a dt override changes the discretisation (not only the attribute)
    a = make(AIRCRAFT)
    b = make(AIRCRAFT, dt=0.1)
    assert not np.allclose(a.dynamics.Ad, b.dynamics.Ad)
    np.testing.assert_allclose(b.dynamics.Ad, (a.dynamics.Ad @ a.dynamics.Ad), atol=1e-12)
    # the pendulum dt and g reach the dynamics
    p = make(PENDULUM, dt=0.02, g=9.81)
    x = np.array([math.cos(0.5), math.sin(0.5), 0.0])
    nxt = p.dynamics.step(x, np.array([1.0]))
    assert nxt[2] == pytest.approx((1.5 * 9.81 * math.sin(0.5) + 3.0) * 0.02, rel=1e-12)


@pytest.mark.filterwarnings("ignore:.*render_mode")
@pytest.mark.parametrize(
    ("env_id", "kwargs", "field"),
    [
        (DCMOTOR, {"target_radius": -1.0}, "radius"),
        (DCMOTOR, {"horizon": 0}, "horizon"),
        (DCMOTOR, {"dt": 0.0}, "dt"),
        (DCMOTOR, {"actions": []}, "actions"),
        (DCMOTOR, {"motor": {"J": -1.0}}, "J"),
        (DCMOTOR, {"reward": "sparse"}, "reward"),
        (DCMOTOR, {"reward_kwargs": {"gama": 0.9}}, "reward_kwargs"),
        (DCMOTOR, {"render_mode": "ascii"}, "render_mode"),
        (AIRCRAFT, {"safety_margin": -0.1}, "safety_margin"),
        (AIRCRAFT, {"initial_low": [1.5, 0.0, 0.0]}, "low"),
        (PENDULUM, {"variant": "easy"}, "variant"),
        (PENDULUM, {"initial_theta": (1.0, 0.0)}, "theta"),
        (PENDULUM, {"initial_theta": (-4.0, 4.0)}, "theta"),
        (PENDULUM, {"g": 0.0}, "g"),
    ],
)
def test_gym_make_bad_overrides(config_error: Any, env_id, kwargs, field):
    with config_error(field):
        gym.make(env_id, **kwargs)


def test_env_constructor_validation(config_error: Any):
    task = ReachAvoidTask(
        initial_set=Box([-2.0, 0.0], [-1.0, 0.0]),
        target=Ball([0.0, 0.0], 0.2),
        unsafe=Ball([5.0, 5.0], 0.1),
        horizon=10,
    )
    dyn = LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1)
    with config_error("task"):
        ReachAvoidEnv(dyn, "task", [-1.0, 1.0])
    with config_error("dynamics"):
        ReachAvoidEnv(object(), task, [-1.0, 1.0])
    with config_error("task"):
        ReachAvoidEnv(dc_motor_system(), task, [-1.0, 1.0])
    with config_error("actions"):
        ReachAvoidEnv(dyn, task, [1.0, 1.0])


def test_describe_is_json_serialisable():
    import json

    env = make(DCMOTOR, safety_margin=0.1)
    desc = json.loads(json.dumps(env.describe()))
    assert desc["task"]["safety_margin"] == 0.1
    assert desc["reward"]["name"] == "spt"
    assert ReachAvoidTask.from_dict(desc["task"]).to_dict() == env.task.to_dict()


def test_pendulum_start_set_in_task():
    s = PendulumStartSet((-0.5, 0.5), (-1.0, 1.0))
    rng = np.random.default_rng(0)
    pts = s.sample(rng, 500)
    assert np.all(s.contains(pts))
    np.testing.assert_allclose(s.distance(pts), 0.0, atol=1e-12)
    # a point off the arc: exact distance by brute force over a fine (theta, w) grid
    th = np.linspace(-0.5, 0.5, 4001)
    w = np.linspace(-1.0, 1.0, 401)
    grid = np.stack(
        [np.repeat(np.cos(th), w.size), np.repeat(np.sin(th), w.size), np.tile(w, th.size)], 1
    )
    for x in [np.array([0.0, 1.0, 2.0]), np.array([1.5, 0.1, 0.0]), np.array([0.2, -0.1, -3.0])]:
        brute = float(np.min(np.linalg.norm(grid - x, axis=1)))
        # grid spacing: 2.5e-4 rad along the arc, 5e-3 in w -> |error| <= half the diagonal
        assert s.distance(x) == pytest.approx(brute, abs=3e-3)
        assert s.distance(x) <= brute + 1e-12


@pytest.mark.parametrize("env_id", ["spt_dgpq/DCMotor-v0", "spt_dgpq/AircraftPitch-v0"])
def test_optional_state_region_ends_episodes_out_of_bounds(env_id: str) -> None:
    env = gym.make(env_id).unwrapped
    assert env.task.state_bounds is None  # the paper's benchmarks: no state region
    x0 = np.asarray(env.reset(seed=0)[0], dtype=np.float64)[: env.task.dim]
    lo, hi = x0 - 1e-3, x0 + 1e-3
    bounded = gym.make(env_id, state_bounds=(lo, hi)).unwrapped
    bounded.reset(seed=0, options={"initial_state": x0})
    reason = None
    for _ in range(bounded.task.horizon):
        _, _, terminated, truncated, info = bounded.step(0)
        if terminated or truncated:
            reason = info["termination_reason"]
            break
    assert reason == "out_of_bounds"
    assert not info["is_success"] and info["cost"] == 0.0


@pytest.mark.parametrize("bad", [(0.0, 1.0, 2.0), "box", ((0.0,), (1.0, 2.0, 3.0))])
def test_state_region_spec_checked(bad: Any) -> None:
    with pytest.raises(ConfigError):
        gym.make("spt_dgpq/DCMotor-v0", state_bounds=bad)
