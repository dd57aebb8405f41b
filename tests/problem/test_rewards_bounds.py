"""``upper_bound()`` of the phi- and d-rewards: hand-computed values and true upper bounds.

The learner sets its optimistic value ``v_max`` from ``upper_bound()``, so the bound must hold
for every state a trajectory can visit; we check it on random states (inside the target,
inside the unsafe set, and far away) and random trajectories.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq.envs  # noqa: F401  (registers the benchmarks)
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import BENCHMARK_IDS
from spt_dgpq.rewards import DistanceReward, PhiReward
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

MOTOR, PITCH, PENDULUM = BENCHMARK_IDS

# hand-computed: target radius, and D = |c_T - c_U| + r_T - r_U (farthest target point from
# the unsafe ball)
HAND = {
    MOTOR: (0.5, math.pi / 4 + 0.5 - 0.2),
    PITCH: (0.5, 0.7 + 0.5 - 0.1),
    PENDULUM: (0.5, math.sqrt(1 + 1 + 9) + 0.5 - 0.1),
}


def _task(env_id: str) -> ReachAvoidTask:
    task: ReachAvoidTask = gym.make(env_id).unwrapped.task  # type: ignore[attr-defined]
    return task


def _random_states(task: ReachAvoidTask, rng: np.random.Generator, n: int) -> np.ndarray:
    """States around and inside the sets, and far away."""
    parts = [
        task.target.sample(rng, n),
        task.unsafe.sample(rng, n),
        task.initial_set.sample(rng, n),
        rng.uniform(-5, 5, (n, task.dim)),
        rng.uniform(-100, 100, (n, task.dim)),
    ]
    t = task.target
    assert isinstance(t, Ball)
    u = task.unsafe
    assert isinstance(u, Ball)
    # the target point farthest from the unsafe centre, and the target centre
    direction = (t.center - u.center) / np.linalg.norm(t.center - u.center)
    parts.append(np.stack([t.center + t.radius * direction, t.center]))
    return np.concatenate(parts)


def _distances(task: ReachAvoidTask, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.asarray(task.target_distance(xs), dtype=np.float64),
        np.asarray(task.unsafe_distance(xs), dtype=np.float64),
    )


@pytest.mark.parametrize("env_id", BENCHMARK_IDS)
def test_hand_computed_values(env_id: str) -> None:
    task = _task(env_id)
    inradius, far = HAND[env_id]
    phi = PhiReward()
    phi.bind(task)
    assert phi.upper_bound() == pytest.approx(inradius, abs=1e-12)
    d = DistanceReward()
    d.bind(task)
    assert d.upper_bound() == pytest.approx(inradius + far, abs=1e-12)
    d2 = DistanceReward(w_target=2.0, w_unsafe=0.5)
    d2.bind(task)
    assert d2.upper_bound() == pytest.approx(2.0 * inradius + 0.5 * far, abs=1e-12)


@pytest.mark.parametrize("env_id", BENCHMARK_IDS)
@pytest.mark.parametrize("weights", [(1.0, 1.0), (2.0, 1.0), (1.0, 0.0), (3.0, 2.5)])
def test_distance_bound_holds_on_random_states(env_id: str, weights: tuple[float, float]) -> None:
    task = _task(env_id)
    reward = DistanceReward(*weights)
    reward.bind(task)
    xs = _random_states(task, np.random.default_rng(0), 4000)
    dt, du = _distances(task, xs)
    values = np.array(
        [reward.step(a, b, a <= 0, b <= 0) for a, b in zip(dt, du, strict=True)], dtype=float
    )
    upper = reward.upper_bound()
    assert np.all(values <= upper + 1e-12), (values.max(), upper)
    # not wildly loose: within w_target * inradius of the best sampled value
    assert upper - values.max() <= weights[0] * 0.5 + 1e-9


@pytest.mark.parametrize("env_id", BENCHMARK_IDS)
@pytest.mark.parametrize("window", [1, 3, 10, None])
def test_phi_bound_holds_on_random_trajectories(env_id: str, window: int | None) -> None:
    task = _task(env_id)
    reward = PhiReward(window=window)
    reward.bind(task)
    upper = reward.upper_bound()
    rng = np.random.default_rng(1)
    xs = _random_states(task, rng, 600)
    dt, du = _distances(task, xs)
    best = -math.inf
    for _ in range(40):
        idx = rng.integers(0, xs.shape[0], size=25)
        reward.reset(float(dt[idx[0]]), float(du[idx[0]]))
        for i in idx[1:]:
            r = reward.step(float(dt[i]), float(du[i]), bool(dt[i] <= 0), bool(du[i] <= 0))
            assert r <= upper + 1e-12
            best = max(best, r)
    # attained: the target centre is 0.5 deep and at least 0.5 from the unsafe set
    center = np.asarray(task.target.bounding_box()).mean(axis=0)
    a, b = _distances(task, center[None, :])
    reward.reset(float(a[0]), float(b[0]))
    assert reward.step(float(a[0]), float(b[0]), True, False) == pytest.approx(upper)


def test_box_and_union_targets() -> None:
    box = Box([0.0, 0.0], [2.0, 1.0])  # inradius 0.5
    task = ReachAvoidTask(
        initial_set=Box([5.0, 5.0], [6.0, 6.0]),
        target=box,
        unsafe=Ball([3.0, 0.5], 0.25),
        horizon=10,
    )
    phi = PhiReward()
    phi.bind(task)
    assert phi.upper_bound() == pytest.approx(0.5)
    d = DistanceReward()
    d.bind(task)
    # D <= distance of the unsafe ball over the box's corners: farthest corner (0, 0) / (0, 1)
    far = math.hypot(3.0, 0.5) - 0.25
    assert d.upper_bound() == pytest.approx(0.5 + far)
    rng = np.random.default_rng(2)
    xs = np.concatenate([box.sample(rng, 3000), rng.uniform(-20, 20, (3000, 2))])
    dt, du = _distances(task, xs)
    assert np.all(-dt + du <= d.upper_bound() + 1e-12)
    assert np.all(-dt <= phi.upper_bound() + 1e-12)
    # a union's inradius is bounded by half the smallest width of its bounding box
    union = Union([Ball([0.0, 0.0], 0.3), Ball([0.5, 0.0], 0.3)])
    task_u = ReachAvoidTask(
        initial_set=Box([5.0, 5.0], [6.0, 6.0]), target=union, unsafe=Ball([3, 3], 0.2), horizon=5
    )
    phi.bind(task_u)
    assert phi.upper_bound() == pytest.approx(0.3)
    ys = union.sample(rng, 2000)
    assert np.all(-np.asarray(union.distance(ys)) <= phi.upper_bound() + 1e-12)


def test_unsafe_weight_above_target_weight_is_finite_and_documented() -> None:
    task = _task(MOTOR)
    reward = DistanceReward(w_target=1.0, w_unsafe=2.0)
    reward.bind(task)
    inradius, far = HAND[MOTOR]
    d_max = task.distance_bound
    upper = reward.upper_bound()
    assert math.isfinite(upper)
    assert upper == pytest.approx(inradius + 2.0 * far + (2.0 - 1.0) * d_max)
    # a true bound on the states within d_max of the target (they contain the initial set) ...
    rng = np.random.default_rng(3)
    xs = _random_states(task, rng, 4000)
    dt, du = _distances(task, xs)
    near = dt <= d_max
    assert np.all((-dt + 2.0 * du)[near] <= upper + 1e-12)
    # ... but not globally: no finite bound exists
    assert np.any((-dt + 2.0 * du)[~near] > upper)


def test_unbound_reward_raises() -> None:
    for reward in (PhiReward(), DistanceReward()):
        with pytest.raises(ConfigError, match="bind"):
            reward.upper_bound()


@pytest.mark.parametrize("reward", ["phi", "distance"])
def test_env_binds_and_learner_uses_the_bound(reward: str) -> None:
    from spt_dgpq.learner.dgpq.agent import SPTDGPQ

    env = gym.make(PITCH, reward=reward)
    inner = env.unwrapped
    upper = inner.reward_fn.upper_bound()  # type: ignore[attr-defined]
    inradius, far = HAND[PITCH]
    assert upper == pytest.approx(inradius if reward == "phi" else inradius + far)
    agent = SPTDGPQ(env, seed=0)
    d_max = inner.task.distance_bound  # type: ignore[attr-defined]
    assert agent.v_max == pytest.approx(upper / (d_max * (1.0 - agent.config.gamma)))
