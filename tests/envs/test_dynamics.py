"""Tests for :mod:`spt_dgpq.envs.dynamics`: exact ZOH, pendulum vs Gymnasium, validation."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from spt_dgpq import ConfigError
from spt_dgpq.envs.benchmarks import aircraft_pitch_system, dc_motor_system
from spt_dgpq.envs.dynamics import Dynamics, LinearSystem, PendulumDynamics, as_control


def random_system(rng, stable):
    d = int(rng.integers(1, 6))
    m = int(rng.integers(1, 4))
    a = rng.normal(size=(d, d))
    shift = np.max(np.linalg.eigvals(a).real)
    a = (
        a - (shift + rng.uniform(0.1, 1.0)) * np.eye(d)
        if stable
        else a + (rng.uniform(0.1, 1.0) - min(shift, 0.0)) * np.eye(d)
    )
    b = rng.normal(size=(d, m))
    return a, b, float(rng.uniform(0.01, 0.5))


def named_systems():
    return {
        "dc_motor": dc_motor_system(),
        "dc_motor_dt0.1": dc_motor_system(dt=0.1),
        "aircraft": aircraft_pitch_system(),
        "aircraft_dt0.02": aircraft_pitch_system(dt=0.02),
    }


# --------------------------------------------------------------------------- ZOH


@pytest.mark.parametrize("name", list(named_systems()))
def test_zoh_equals_scipy_cont2discrete_benchmarks(name):
    sys_ = named_systems()[name]
    d, m = sys_.state_dim, sys_.control_dim
    ad, bd, *_ = cont2discrete((sys_.A, sys_.B, np.eye(d), np.zeros((d, m))), sys_.dt, "zoh")
    np.testing.assert_allclose(sys_.Ad, ad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sys_.Bd, bd, rtol=0, atol=1e-12)


@pytest.mark.parametrize("stable", [True, False], ids=["stable", "unstable"])
def test_zoh_equals_scipy_cont2discrete_random(stable):
    rng = np.random.default_rng(0 if stable else 1)
    for _ in range(20):
        a, b, dt = random_system(rng, stable)
        eig = np.linalg.eigvals(a).real
        assert np.all(eig < 0) if stable else np.any(eig > 0)
        sys_ = LinearSystem(a, b, dt)
        d, m = b.shape
        ad, bd, *_ = cont2discrete((a, b, np.eye(d), np.zeros((d, m))), dt, method="zoh")
        scale = max(1.0, float(np.max(np.abs(ad))))
        np.testing.assert_allclose(sys_.Ad, ad, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(sys_.Bd, bd, rtol=0, atol=1e-12 * scale)


def _ivp_step(a, b, x0, u, dt):
    sol = solve_ivp(
        lambda _t, x: a @ x + b @ u, (0.0, dt), x0, method="DOP853", rtol=1e-10, atol=1e-12
    )
    assert sol.success
    return sol.y[:, -1]


def test_one_held_input_step_equals_ode_solution():
    rng = np.random.default_rng(2)
    systems = list(named_systems().values())
    for stable in (True, False):
        for _ in range(4):
            a, b, dt = random_system(rng, stable)
            systems.append(LinearSystem(a, b, dt))
    for sys_ in systems:
        for _ in range(3):
            x0 = rng.normal(size=sys_.state_dim)
            u = rng.uniform(-10, 10, size=sys_.control_dim)
            expected = _ivp_step(sys_.A, sys_.B, x0, u, sys_.dt)
            got = sys_.step(x0, u)
            scale = max(1.0, float(np.max(np.abs(expected))))
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-8 * scale)


def test_dc_motor_research_note_numbers():
    s = dc_motor_system()
    np.testing.assert_allclose(s.A, [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]], rtol=1e-15)
    np.testing.assert_allclose(s.B.ravel(), [0, 0, 2], rtol=1e-15)
    ad = [[1, 3.93466e-2, 1.02929e-3], [0, 6.06513e-1, 3.72880e-2], [0, -7.45761e-4, 9.04818e-1]]
    bd = [3.60119e-5, 2.05858e-3, 9.51619e-2]
    np.testing.assert_allclose(s.Ad, ad, rtol=1e-5, atol=1e-15)
    np.testing.assert_allclose(s.Bd.ravel(), bd, rtol=1e-5)
    assert s.Ad[0, 1] == pytest.approx(0.0393466, abs=5e-8)
    assert s.Bd[2, 0] == pytest.approx(0.0951619, abs=5e-8)
    # the CTMS position parameters (stiff; exact ZOH is still fine)
    ctms = dc_motor_system(J=3.2284e-6, b=3.5077e-6, K=0.0274, R=4.0, L=2.75e-6)
    ad = [[1, 1.60113e-2, 9.34247e-5], [0, 5.17536e-2, 3.01991e-4], [0, -3.54526e-4, -2.06872e-6]]
    np.testing.assert_allclose(ctms.Ad, ad, rtol=1e-5, atol=1e-15)
    np.testing.assert_allclose(ctms.Bd.ravel(), [1.217705, 33.97263, 1.728803e-2], rtol=1e-6)


def test_aircraft_research_note_numbers():
    s = aircraft_pitch_system()
    ad = [[0.983504, 2.782194, 0], [-6.82055e-4, 0.977959, 0], [-9.72954e-4, 2.804103, 1]]
    np.testing.assert_allclose(s.Ad, ad, rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(s.Bd.ravel(), [0.0129269, 9.99957e-4, 1.42459e-3], rtol=1e-5)
    assert s.dt == 0.05 and s.state_dim == 3 and s.control_dim == 1


def test_linear_step_batch_equals_step():
    rng = np.random.default_rng(3)
    a, b, dt = random_system(rng, stable=True)
    for sys_ in [*named_systems().values(), LinearSystem(a, b, dt)]:
        x = rng.normal(size=(40, sys_.state_dim))
        u = rng.normal(size=(40, sys_.control_dim))
        batch = sys_.step_batch(x, u)
        assert batch.shape == (40, sys_.state_dim)
        single = np.array([sys_.step(xi, ui) for xi, ui in zip(x, u, strict=True)])
        np.testing.assert_allclose(batch, single, rtol=1e-14, atol=1e-14)
        # and the step is literally Ad x + Bd u
        np.testing.assert_allclose(single[0], sys_.Ad @ x[0] + sys_.Bd @ u[0], rtol=0, atol=0)


def test_dynamics_protocol_and_one_d_input():
    s = LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1)
    assert isinstance(s, Dynamics) and isinstance(PendulumDynamics(), Dynamics)
    assert s.B.shape == (2, 1) and s.control_dim == 1
    # double integrator: exact ZOH closed form
    np.testing.assert_allclose(s.Ad, [[1.0, 0.1], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(s.Bd.ravel(), [0.005, 0.1], atol=1e-15)


# --------------------------------------------------------------------------- pendulum


@pytest.fixture(scope="module")
def gym_pendulum():
    gym = pytest.importorskip("gymnasium")
    env = gym.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    yield env
    env.close()


def test_pendulum_step_equals_gymnasium_random_states(gym_pendulum):
    env = gym_pendulum
    dyn = PendulumDynamics()
    rng = np.random.default_rng(4)
    for _ in range(200):
        th, thd = rng.uniform(-math.pi, math.pi), rng.uniform(-8.0, 8.0)
        u = float(rng.choice([-1.0, 1.0]))
        env.state = np.array([th, thd])
        obs, *_ = env.step(np.array([u], dtype=np.float32))
        ours = dyn.step(np.array([math.cos(th), math.sin(th), thd]), np.array([u]))
        # gymnasium's observation is float32: half an ulp at |x| <= 8 is 4.8e-7
        np.testing.assert_allclose(ours, obs, rtol=0, atol=1e-6)
        # against gymnasium's float64 internal state the match is much tighter
        th2, thd2 = env.state
        np.testing.assert_allclose(ours, [math.cos(th2), math.sin(th2), thd2], rtol=0, atol=1e-12)


def test_pendulum_rollout_equals_gymnasium(gym_pendulum):
    env = gym_pendulum
    dyn = PendulumDynamics()
    rng = np.random.default_rng(5)
    env.reset(seed=5)
    th, thd = env.state
    x = np.array([math.cos(th), math.sin(th), thd])
    for _ in range(200):
        u = float(rng.choice([-1.0, 1.0]))
        obs, *_ = env.step(np.array([u], dtype=np.float32))
        x = dyn.step(x, np.array([u]))
        np.testing.assert_allclose(x, obs, rtol=0, atol=1e-6)


def test_pendulum_torque_and_speed_clipping_match_gymnasium(gym_pendulum):
    env = gym_pendulum
    dyn = PendulumDynamics()
    for th, thd, u in [(1.0, 7.9, 2.0), (-1.0, -7.9, -2.0), (0.3, 0.0, 5.0), (0.3, 0.0, -7.5)]:
        env.state = np.array([th, thd])
        obs, *_ = env.step(np.array([u], dtype=np.float32))
        ours = dyn.step(np.array([math.cos(th), math.sin(th), thd]), np.array([u]))
        np.testing.assert_allclose(ours, obs, rtol=0, atol=1e-6)
    x = dyn.step(np.array([math.cos(1.0), math.sin(1.0), 7.9]), np.array([2.0]))
    assert x[2] == 8.0
    np.testing.assert_array_equal(
        dyn.step(np.array([1.0, 0.0, 0.0]), np.array([5.0])),
        dyn.step(np.array([1.0, 0.0, 0.0]), np.array([2.0])),
    )


def test_pendulum_hand_step():
    dyn = PendulumDynamics()
    th, thd, u = 0.5, 1.0, 1.0
    new_thd = thd + (15.0 * math.sin(th) + 3.0 * u) * 0.05
    new_th = th + new_thd * 0.05
    np.testing.assert_allclose(
        dyn.step(np.array([math.cos(th), math.sin(th), thd]), np.array([u])),
        [math.cos(new_th), math.sin(new_th), new_thd],
        rtol=0,
        atol=1e-15,
    )
    # the angle is read from (cos, sin) only: a scaled (cos, sin) gives the same step
    np.testing.assert_allclose(
        dyn.step(np.array([2 * math.cos(th), 2 * math.sin(th), thd]), np.array([u])),
        [math.cos(new_th), math.sin(new_th), new_thd],
        rtol=0,
        atol=1e-15,
    )


def test_pendulum_step_batch_equals_step():
    dyn = PendulumDynamics(g=9.81, dt=0.02, max_speed=6.0)
    rng = np.random.default_rng(6)
    th = rng.uniform(-math.pi, math.pi, 100)
    x = np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, 100)], axis=1)
    u = rng.choice([-3.0, -1.0, 1.0, 3.0], size=(100, 1))
    batch = dyn.step_batch(x, u)
    single = np.array([dyn.step(xi, ui) for xi, ui in zip(x, u, strict=True)])
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-12)
    th2, thd2 = dyn.step_angle(th, x[:, 2], u[:, 0])
    np.testing.assert_allclose(np.stack([np.cos(th2), np.sin(th2), thd2], 1), batch, atol=1e-12)
    assert np.all(np.abs(batch[:, 2]) <= 6.0)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("a", "b", "dt", "field"),
    [
        ([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [1.0, 1.0], 0.1, "A"),
        ([1.0, 2.0], [1.0, 1.0], 0.1, "A"),
        (np.zeros((0, 0)), np.zeros((0, 1)), 0.1, "A"),
        ([[0.0, 1.0], [0.0, 0.0]], [1.0, 1.0, 1.0], 0.1, "B"),
        ([[0.0, 1.0], [0.0, 0.0]], [[1.0, 0.0, 1.0]], 0.1, "B"),
        ([[0.0, 1.0], [0.0, 0.0]], np.zeros((2, 1, 1)), 0.1, "B"),
        ([[0.0, math.nan], [0.0, 0.0]], [0.0, 1.0], 0.1, "A"),
        ([[0.0, 1.0], [0.0, 0.0]], [0.0, math.inf], 0.1, "A"),
        ([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.0, "dt"),
        ([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], -0.05, "dt"),
        ([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], math.nan, "dt"),
        ([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], math.inf, "dt"),
        ([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], "0.1", "dt"),
    ],
)
def test_linear_system_validation(config_error: Any, a, b, dt, field):
    with config_error(field):
        LinearSystem(a, b, dt)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"g": 0.0}, "g"),
        ({"m": -1.0}, "m"),
        ({"length": math.nan}, "length"),
        ({"dt": 0.0}, "dt"),
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_torque": -1.0}, "max_speed"),
    ],
)
def test_pendulum_validation(config_error: Any, kwargs, field):
    with config_error(field):
        PendulumDynamics(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field"), [({"J": 0.0}, "J"), ({"L": -1.0}, "L"), ({"R": math.nan}, "R")]
)
def test_dc_motor_parameter_validation(config_error: Any, kwargs, field):
    with config_error(field):
        dc_motor_system(**kwargs)


def test_a_flat_action_list_for_several_inputs_is_refused():
    """[1.0, 2.0] for a 2-input plant: one action or two? Refused (it became one action)."""
    with pytest.raises(ConfigError, match=r"^actions: the plant has 2 inputs, so pass a \(k, 2\)"):
        as_control([1.0, 2.0], 2)


@pytest.mark.parametrize("actions", [["1", "2"], [True, False], "1"])
def test_actions_of_text_or_booleans_are_refused(actions: object) -> None:
    with pytest.raises(ConfigError, match=r"^actions: must be numbers, not"):
        as_control(actions, 1)


def test_as_control_normalises_shapes():
    np.testing.assert_array_equal(as_control([-1.0, 1.0], 1), [[-1.0], [1.0]])
    np.testing.assert_array_equal(as_control([[1.0, 2.0]], 2), [[1.0, 2.0]])
    out = as_control([[1.0, 2.0], [3.0, 4.0]], 2)
    assert out.shape == (2, 2) and out.dtype == np.float64
    np.testing.assert_array_equal(as_control((5,), 1), [[5.0]])


@pytest.mark.parametrize(
    ("actions", "dim"),
    [
        ([], 1),
        (np.zeros((0, 2)), 2),
        ([1.0, 1.0], 1),
        ([[1.0, 2.0], [1.0, 2.0]], 2),
        ([1.0, math.nan], 1),
        ([1.0, math.inf], 1),
        ([[1.0, 2.0]], 1),
        ([1.0, 2.0, 3.0], 2),
        (["a", "b"], 1),
        (np.zeros((2, 2, 1)), 1),
    ],
    ids=[
        "empty",
        "empty2d",
        "duplicate",
        "duplicate2d",
        "nan",
        "inf",
        "too_wide",
        "too_narrow",
        "strings",
        "3d",
    ],
)
def test_as_control_errors(config_error: Any, actions, dim):
    with config_error("actions"):
        as_control(actions, dim)
