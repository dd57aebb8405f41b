"""Tests for :mod:`spt_dgpq.rewards`: Eq. 9 (SPT), phi-reward, d-reward and the factory."""

from __future__ import annotations

import inspect
import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from spt_dgpq.bounds import r_max_lower_bound, r_max_monotonicity_bound
from spt_dgpq.envs import ReachAvoidEnv
from spt_dgpq.envs.dynamics import LinearSystem
from spt_dgpq.rewards import DistanceReward, PhiReward, Reward, SPTReward, make_reward
from spt_dgpq.sets import Ball, Box
from spt_dgpq.stl import (
    eventually_robustness,
    reach_avoid_robustness,
    windowed_reach_avoid_robustness,
)
from spt_dgpq.tasks import ReachAvoidTask


def make_task(horizon=25, safety_margin=0.0):
    return ReachAvoidTask(
        initial_set=Box([-3.0, -1.0], [-2.0, 1.0]),
        target=Ball([0.0, 0.0], 0.5),
        unsafe=Ball([-1.0, 1.0], 0.3),
        horizon=horizon,
        safety_margin=safety_margin,
    )


def random_trace(seed, n):
    rng = np.random.default_rng(seed)
    return rng.normal(1.0, 1.0, n), rng.normal(1.0, 1.0, n)


# --------------------------------------------------------------------------- SPT (Eq. 9)


def test_spt_reward_hand_trace():
    r = SPTReward(r_max=100.0)
    assert r.name == "spt" and r.extra_obs_dim == 1
    r.reset(d_target=2.0, d_unsafe=1.0)
    assert r.r_prev == -2.0  # -d_target(s_0), i.e. max(-inf, -d_target(s_0))
    np.testing.assert_array_equal(r.extra_obs(), [-2.0])
    expected = [
        ((1.5, 1.0, False, False), -1.5),  # closer: running max moves up
        ((1.8, 1.0, False, False), -1.5),  # farther: running max stays
        ((0.7, 1.0, False, False), -0.7),
        ((1.0, 1.0, False, False), -0.7),
        ((-0.1, 1.0, True, False), 100.0),  # reached: r_max
    ]
    for args, value in expected:
        assert r.step(*args) == value
    # r_prev keeps tracking the F[0,t] robustness on the reaching step too
    np.testing.assert_array_equal(r.extra_obs(), [0.1])
    # reset starts over
    r.reset(d_target=3.0, d_unsafe=1.0)
    assert r.step(4.0, 1.0, False, False) == -3.0
    np.testing.assert_array_equal(r.extra_obs(), [-3.0])


def test_spt_unsafe_penalty():
    r = SPTReward(r_max=10.0, unsafe_penalty=0.25)
    r.reset(2.0, 1.0)
    assert r.step(1.0, -0.1, False, True) == pytest.approx(-1.25, abs=1e-15)
    assert r.r_prev == -1.0  # the penalty does not enter the running max
    assert r.step(1.5, 0.5, False, False) == -1.0
    # the paper's version: no penalty
    p = SPTReward(r_max=10.0)
    p.reset(2.0, 1.0)
    assert p.step(1.0, -0.1, False, True) == -1.0


def test_spt_rewards_match_eq8_on_a_trace():
    """Eq. 9 with the cached r_prev equals Eq. 8's max over the whole prefix (before reaching)."""
    rng = np.random.default_rng(0)
    d_t = np.abs(rng.normal(2.0, 1.0, 40)) + 0.01
    r = SPTReward(r_max=1e3)
    r.reset(d_t[0], 1.0)
    got = [r.step(x, 1.0, False, False) for x in d_t[1:]]
    np.testing.assert_array_equal(got, eventually_robustness(d_t)[1:])
    assert all(-d_t.max() <= g <= 0 for g in got)


def test_spt_r_prev_tracks_robustness_after_reaching():
    r = SPTReward(r_max=10.0)
    r.reset(2.0, 1.0)
    assert r.step(-0.5, 1.0, True, False) == 10.0
    # F[0,2](d <= 0) robustness of d = [2.0, -0.5, 0.3] is max(-2.0, 0.5, -0.3) = 0.5
    assert r.step(0.3, 1.0, False, False) == 0.5
    np.testing.assert_array_equal(r.extra_obs(), [0.5])


def _rule_bound(rule):
    return r_max_monotonicity_bound if rule == "lemma1" else r_max_lower_bound


@pytest.mark.parametrize(("horizon", "gamma"), [(25, 0.95), (100, 0.95), (10, 0.8), (1, 0.9)])
def test_spt_r_max_rules(horizon, gamma):
    task = make_task(horizon=horizon)
    d_max = task.distance_bound
    lemma1 = SPTReward(gamma=gamma, r_max_rule="lemma1")
    lemma1.bind(task)
    # Lemma 1's bound is 0 for T = 1; the reward keeps r_max >= d_max > 0
    assert lemma1.r_max == max(r_max_monotonicity_bound(d_max, gamma, horizon), d_max)
    eq8 = SPTReward(gamma=gamma, r_max_rule="eq8")
    eq8.bind(task)
    assert eq8.r_max == r_max_lower_bound(d_max, gamma, horizon)
    # hand value of Eq. 8: d_max * sum_{t=0}^T gamma^t / gamma^T
    s_t = sum(gamma**t for t in range(horizon + 1))
    assert eq8.r_max == pytest.approx(d_max * s_t / gamma**horizon, rel=1e-12)
    # the default follows the documented default rule
    default_rule = inspect.signature(SPTReward).parameters["r_max_rule"].default
    default = SPTReward(gamma=gamma)
    assert default.r_max_rule == default_rule
    default.bind(task)
    assert default.r_max == _rule_bound(default_rule)(d_max, gamma, horizon)
    # an explicit r_max wins over the rule
    explicit = SPTReward(gamma=gamma, r_max=123.0, r_max_rule="lemma1")
    explicit.bind(task)
    assert explicit.r_max == 123.0


def test_spt_r_max_in_benchmark_env():
    for rule in ("lemma1", "eq8"):
        env = gym.make("spt_dgpq/DCMotor-v0", reward_kwargs={"r_max_rule": rule}).unwrapped
        d_max = math.sqrt((math.pi / 2) ** 2 + 2.0) - 0.5
        assert env.task.distance_bound == pytest.approx(d_max, abs=1e-12)
        assert env.reward_fn.r_max == _rule_bound(rule)(env.task.distance_bound, 0.95, 100)


def test_spt_rewards_in_env_follow_eq9():
    env = gym.make("spt_dgpq/AircraftPitch-v0", horizon=30).unwrapped
    env.reset(options={"initial_state": [-1.0, 0.0, 0.0]})
    states, rewards = [env.state], []
    for _ in range(30):
        _, r, term, trunc, info = env.step(2)
        states.append(env.state)
        rewards.append(r)
        if term or trunc:
            break
    assert info["termination_reason"] == "target"
    d_t = env.task.target_distance(np.array(states))
    expected = [*eventually_robustness(d_t)[1:-1], env.reward_fn.r_max]
    np.testing.assert_allclose(rewards, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": 1.0}, "gamma"),
        ({"gamma": 1.5}, "gamma"),
        ({"gamma": "0.9"}, "gamma"),
        ({"r_max": 0.0}, "r_max"),
        ({"r_max": -5.0}, "r_max"),
        ({"r_max": math.nan}, "r_max"),
        ({"r_max": math.inf}, "r_max"),
        ({"unsafe_penalty": -1.0}, "unsafe_penalty"),
        ({"unsafe_penalty": math.nan}, "unsafe_penalty"),
        ({"r_max_rule": "eq9"}, "r_max_rule"),
    ],
)
def test_spt_validation(config_error: Any, kwargs, field):
    with config_error(field):
        SPTReward(**kwargs)


# --------------------------------------------------------------------------- phi-reward


@pytest.mark.parametrize("window", [1, 3, 10, 50])
@pytest.mark.parametrize("margin", [0.0, 0.2])
def test_phi_windowed_equals_offline(window, margin):
    d_t, d_u = random_trace(seed=window, n=40)
    r = PhiReward(window=window)
    r.bind(make_task(safety_margin=margin))
    r.reset(d_t[0], d_u[0])
    got = [r.step(a, b, a <= 0, b <= margin) for a, b in zip(d_t[1:], d_u[1:], strict=True)]
    np.testing.assert_array_equal(
        got, windowed_reach_avoid_robustness(d_t, d_u, window, margin)[1:]
    )
    assert r.extra_obs().shape == (0,) and r.extra_obs_dim == 0


@pytest.mark.parametrize("margin", [0.0, 0.3])
def test_phi_prefix_equals_reach_avoid_robustness(margin):
    d_t, d_u = random_trace(seed=7, n=50)
    r = PhiReward(window=None)
    r.bind(make_task(safety_margin=margin))
    for _ in range(2):  # a second episode starts from scratch
        r.reset(d_t[0], d_u[0])
        got = [r.step(a, b, False, False) for a, b in zip(d_t[1:], d_u[1:], strict=True)]
        np.testing.assert_array_equal(got, reach_avoid_robustness(d_t, d_u, margin)[1:])


def test_phi_hand_values():
    r = PhiReward(window=2)
    r.bind(make_task(safety_margin=0.1))
    r.reset(3.0, 2.0)
    assert r.step(1.0, 1.5, False, False) == -1.0
    assert r.step(2.0, 3.0, False, False) == -1.0
    assert r.step(-0.5, 0.2, True, False) == pytest.approx(0.1, abs=1e-15)
    assert r.step(4.0, 1.0, False, False) == pytest.approx(0.1, abs=1e-15)
    assert r.step(5.0, -1.0, False, True) == -4.0


@pytest.mark.parametrize("window", [0, -1, 2.5, True])
def test_phi_validation(config_error: Any, window):
    with config_error("window"):
        PhiReward(window=window)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: PhiReward(window="ten"), "window"),
        (lambda: PhiReward(window=[3]), "window"),
        (lambda: SPTReward(r_max="big"), "r_max"),
        (lambda: SPTReward(unsafe_penalty=None), "unsafe_penalty"),
        (lambda: make_reward("phi", window="ten"), "window"),
    ],
    ids=["phi_str", "phi_list", "spt_r_max_str", "spt_penalty_none", "make_reward_phi_str"],
)
def test_non_numeric_reward_arguments_are_config_errors(config_error: Any, call, field):
    with config_error(field):
        call()


# --------------------------------------------------------------------------- d-reward


def test_distance_reward():
    r = DistanceReward()
    r.bind(make_task())
    r.reset(1.0, 1.0)
    assert r.step(2.0, 0.5, False, False) == -1.5
    assert r.step(-0.2, 3.0, True, False) == pytest.approx(3.2, abs=1e-15)
    w = DistanceReward(w_target=2.0, w_unsafe=0.5)
    rng = np.random.default_rng(1)
    for d_t, d_u in rng.normal(size=(50, 2)):
        assert w.step(d_t, d_u, False, False) == pytest.approx(-2.0 * d_t + 0.5 * d_u, abs=1e-15)
    assert w.extra_obs().shape == (0,)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"w_target": -1.0}, "w_target"),
        ({"w_unsafe": math.nan}, "w_unsafe"),
        ({"w_unsafe": math.inf}, "w_unsafe"),
        ({"w_target": "1"}, "w_target"),
    ],
)
def test_distance_validation(config_error: Any, kwargs, field):
    with config_error(field):
        DistanceReward(**kwargs)


def test_distance_reward_in_env_is_linear_combination():
    env = gym.make("spt_dgpq/DCMotor-v0", reward="distance").unwrapped
    env.reset(seed=4)
    for a in [0, 5, 2, 3]:
        _, r, term, trunc, _ = env.step(a)
        x = env.state
        expected = -env.task.target_distance(x) + env.task.unsafe_distance(x)
        assert r == pytest.approx(expected, abs=1e-12)
        if term or trunc:
            break


# --------------------------------------------------------------------------- factory


def test_make_reward_by_name_dict_instance():
    assert isinstance(make_reward("spt"), SPTReward)
    assert isinstance(make_reward("phi"), PhiReward)
    assert isinstance(make_reward("distance"), DistanceReward)
    assert make_reward("spt", gamma=0.9).gamma == 0.9
    phi = make_reward({"name": "phi", "window": 3})
    assert isinstance(phi, PhiReward) and phi.window == 3
    # keyword arguments override the dict
    assert make_reward({"name": "phi", "window": 3}, window=5).window == 5
    inst = DistanceReward(w_target=3.0)
    assert make_reward(inst) is inst
    for r in (SPTReward(gamma=0.9, r_max=5.0, unsafe_penalty=1.0), PhiReward(None), inst):
        assert make_reward(r.to_dict()).to_dict() == r.to_dict()
        assert isinstance(r, Reward)


@pytest.mark.parametrize(
    ("args", "kwargs", "field"),
    [
        (("sparse",), {}, "reward"),
        (({"window": 3},), {}, "reward"),
        (({"name": 3},), {}, "reward"),
        ((3,), {}, "reward"),
        ((None,), {}, "reward"),
        (("spt",), {"gama": 0.9}, "reward_kwargs"),
        (("distance",), {"w_obstacle": 1.0}, "reward_kwargs"),
        (({"name": "phi", "size": 3},), {}, "reward_kwargs"),
        ((DistanceReward(),), {"w_target": 2.0}, "reward_kwargs"),
        (("spt",), {"gamma": 2.0}, "gamma"),
        (("phi",), {"window": 0}, "window"),
    ],
)
def test_make_reward_errors(config_error: Any, args, kwargs, field):
    with config_error(field):
        make_reward(*args, **kwargs)


# --------------------------------------------------------------------------- user-defined reward


class ProgressReward:
    """A user reward with two extra observation components: [steps, best distance so far]."""

    name = "progress"
    extra_obs_dim = 2

    def __init__(self):
        self.bound_task = None
        self.calls = []
        self._obs = np.zeros(2)

    def bind(self, task):
        self.bound_task = task

    def reset(self, d_target, d_unsafe):
        self.calls.append(("reset", d_target, d_unsafe))
        self._obs[:] = [0.0, d_target]

    def step(self, d_target, d_unsafe, reached, unsafe):
        self.calls.append(("step", d_target, d_unsafe, reached, unsafe))
        self._obs[0] += 1.0
        self._obs[1] = min(self._obs[1], d_target)
        return 5.0 if reached else -self._obs[1]

    def extra_obs(self):
        return self._obs

    def to_dict(self):
        return {"name": self.name}


def test_user_defined_reward_in_env(config_error: Any):
    task = ReachAvoidTask(
        initial_set=Box([-1.0, 0.0], [-0.5, 0.0]),
        target=Ball([0.0, 0.0], 0.1),
        unsafe=Ball([5.0, 5.0], 0.1),
        horizon=20,
    )
    dyn = LinearSystem([[0.0, 0.0], [0.0, 0.0]], [[1.0], [0.0]], 1.0)  # x <- x + u
    reward = ProgressReward()
    assert isinstance(reward, Reward)
    env = ReachAvoidEnv(dyn, task, [0.25, -0.25], reward=reward)
    assert env.reward_fn is reward and reward.bound_task is task
    assert env.observation_space.shape == (4,)
    obs, _ = env.reset(options={"initial_state": [-0.5, 0.0]})
    np.testing.assert_allclose(obs, [-0.5, 0.0, 0.0, 0.4], atol=1e-7)
    d_u0 = math.hypot(5.5, 5.0) - 0.1
    assert reward.calls[-1] == ("reset", pytest.approx(0.4), pytest.approx(d_u0))
    obs, r, term, _, _ = env.step(0)  # -> -0.25
    np.testing.assert_allclose(obs, [-0.25, 0.0, 1.0, 0.15], atol=1e-7)
    assert r == pytest.approx(-0.15) and not term
    obs, r, term, _, info = env.step(0)  # -> 0.0: in the target
    assert r == 5.0 and term and info["termination_reason"] == "target"
    assert reward.calls[-1][3] is True and reward.calls[-1][4] is False
    np.testing.assert_allclose(obs[2:], [2.0, -0.1], atol=1e-7)
    assert env.describe()["reward"] == {"name": "progress"}
    # kwargs with an instance are rejected
    with config_error("reward_kwargs"):
        ReachAvoidEnv(dyn, task, [0.25, -0.25], reward=ProgressReward(), reward_kwargs={"a": 1})


def test_spt_observation_after_leaving_target_in_env():
    env = gym.make("spt_dgpq/AircraftPitch-v0", terminate_on_target=False).unwrapped
    env.reset(options={"initial_state": [0.55, 0.0, 0.0]})
    states = [env.state]
    _, _, _, _, info = env.step(0)  # enters the target
    states.append(env.state)
    assert info["reach_time"] == 1
    obs, r, _, _, _ = env.step(2)  # leaves it again
    states.append(env.state)
    assert not env.task.in_target(env.state)
    rho = eventually_robustness(env.task.target_distance(np.array(states)))
    assert rho[-1] > 0
    assert obs[-1] == np.float32(rho[-1])
    assert r == pytest.approx(rho[-1], abs=1e-12)
