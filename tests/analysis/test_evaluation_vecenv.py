"""``evaluate`` on a Stable-Baselines3 VecEnv: the same metrics (and records) as on the env."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq  # noqa: F401  (registers the benchmark ids)
from spt_dgpq import SPTDGPQ, ConfigError, SPTCPace
from spt_dgpq.analysis.evaluation import EvaluationResult, evaluate
from spt_dgpq.envs import DCMotorEnv

vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
DummyVecEnv = vec_env.DummyVecEnv

MOTOR = "spt_dgpq/DCMotor-v0"
PITCH = "spt_dgpq/AircraftPitch-v0"
PENDULUM = "spt_dgpq/InvertedPendulum-v0"


def maker(env_id: str) -> Callable[[], gym.Env[Any, Any]]:
    return lambda: gym.make(env_id)


def make_motor() -> gym.Env[Any, Any]:
    """The DC motor env, in any process (a SubprocVecEnv worker imports nothing else)."""
    import spt_dgpq.envs  # noqa: F401  (registers the ids in the worker)

    return gym.make(MOTOR)


@pytest.fixture(scope="module")
def motor_agent() -> SPTDGPQ:
    return SPTDGPQ(gym.make(MOTOR), seed=0).learn(600)


def records_without_index(res: EvaluationResult) -> list[tuple[Any, ...]]:
    return [(r.start, r.outcome, r.reach_time, r.stable, r.steps) for r in res.records]


class Batches:
    """Wraps a policy and records the observation shapes and ``episode_start`` it was given."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.shapes: set[tuple[int, ...]] = set()
        self.starts: list[np.ndarray] = []

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[Any, Any]:
        self.shapes.add(np.shape(observation))
        self.starts.append(np.asarray(episode_start).copy())
        return self.policy.predict(observation, deterministic=deterministic)


def test_a_vecenv_of_one_env_gives_the_plain_envs_records(motor_agent: SPTDGPQ) -> None:
    plain = evaluate(motor_agent, gym.make(MOTOR), n_episodes=12, seed=3)
    policy = Batches(motor_agent)
    vec = evaluate(policy, DummyVecEnv([maker(MOTOR)]), n_episodes=12, seed=3)
    assert vec.records == plain.records
    assert vec.summary() == plain.summary()
    assert policy.shapes == {(1, motor_agent.obs_dim)}
    assert policy.starts[0].tolist() == [True]


def test_with_starts_any_number_of_envs_gives_the_plain_envs_records(
    motor_agent: SPTDGPQ,
) -> None:
    plain = evaluate(motor_agent, gym.make(MOTOR), n_episodes=10, seed=5)
    starts = np.array([r.start for r in plain.records])
    for k in (1, 3):
        policy = Batches(motor_agent)
        vec = evaluate(policy, DummyVecEnv([maker(MOTOR) for _ in range(k)]), starts=starts)
        assert vec.records == plain.records, k
        assert policy.shapes == {(k, motor_agent.obs_dim)}


def test_seeds_and_episodes_are_split_over_the_envs_as_in_sb3(motor_agent: SPTDGPQ) -> None:
    # env i runs (n + i) // k episodes from seed + i; records numbered env by env
    vec = evaluate(motor_agent, DummyVecEnv([maker(MOTOR), maker(MOTOR)]), 7, seed=11)
    first = evaluate(motor_agent, gym.make(MOTOR), n_episodes=3, seed=11)
    second = evaluate(motor_agent, gym.make(MOTOR), n_episodes=4, seed=12)
    assert [r.episode for r in vec.records] == list(range(7))
    assert records_without_index(vec) == records_without_index(first) + records_without_index(
        second
    )


def test_the_stable_rate_of_the_pendulum_and_the_flag_is_restored() -> None:
    agent = SPTCPace(gym.make(PENDULUM), seed=0).learn(300)
    plain = evaluate(agent, gym.make(PENDULUM), n_episodes=6, seed=2)
    venv = DummyVecEnv([maker(PENDULUM)])
    vec = evaluate(agent, venv, n_episodes=6, seed=2)
    assert plain.stable_rate is not None
    assert vec.records == plain.records and vec.stable_rate == plain.stable_rate
    assert venv.get_attr("terminate_on_target") == [True]  # put back after the run
    off = evaluate(agent, DummyVecEnv([maker(PENDULUM)]), n_episodes=2, seed=2, stability=False)
    assert off.stable_rate is None


def test_a_wrapped_vecenv_without_starts(motor_agent: SPTDGPQ) -> None:
    plain = evaluate(motor_agent, gym.make(MOTOR), n_episodes=5, seed=8)
    vec = evaluate(motor_agent, vec_env.VecMonitor(DummyVecEnv([maker(MOTOR)])), 5, seed=8)
    assert vec.records == plain.records


def test_vecenv_refusals(motor_agent: SPTDGPQ) -> None:
    with pytest.raises(ConfigError, match=r"^env: evaluate\(\) needs a VecEnv of ReachAvoidEnvs"):
        evaluate(motor_agent, DummyVecEnv([maker("CartPole-v1")]), n_episodes=2)
    with pytest.raises(ConfigError, match=r"^env: the VecEnv's envs must share one task"):
        evaluate(motor_agent, DummyVecEnv([maker(MOTOR), maker(PITCH)]), n_episodes=2)
    dim = gym.make(MOTOR).unwrapped.task.dim  # type: ignore[attr-defined]
    wrapped = vec_env.VecMonitor(DummyVecEnv([maker(MOTOR)]))
    with pytest.raises(ConfigError, match=r"^starts: cannot be set through the VecEnvWrapper"):
        evaluate(motor_agent, wrapped, starts=np.zeros((1, dim)))
    with pytest.raises(ConfigError, match=rf"^starts: expected shape \(n, {dim}\)"):
        evaluate(motor_agent, DummyVecEnv([maker(MOTOR)]), starts=np.zeros((2, dim + 1)))
    with pytest.raises(ConfigError, match=r"^policy: needs a predict"):
        evaluate(object(), DummyVecEnv([maker(MOTOR)]), n_episodes=2)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^n_episodes"):
        evaluate(motor_agent, DummyVecEnv([maker(MOTOR)]), n_episodes=0)


@pytest.mark.slow
def test_a_subprocvecenv(motor_agent: SPTDGPQ) -> None:
    plain = evaluate(motor_agent, gym.make(MOTOR), n_episodes=4, seed=1)
    starts = np.array([r.start for r in plain.records])
    venv = vec_env.SubprocVecEnv([make_motor, make_motor])
    try:
        assert evaluate(motor_agent, venv, starts=starts).records == plain.records
        assert evaluate(motor_agent, venv, n_episodes=4, seed=1).n_episodes == 4
    finally:
        venv.close()
    bare = vec_env.SubprocVecEnv([DCMotorEnv])  # made without gymnasium.make: no spec
    try:
        with pytest.raises(ConfigError, match=r"^stability: cannot tell the task"):
            evaluate(motor_agent, bare, n_episodes=2)
        assert evaluate(motor_agent, bare, n_episodes=2, stability=False).n_episodes == 2
    finally:
        bare.close()
