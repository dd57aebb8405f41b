"""Tests for :mod:`spt_dgpq.analysis.evaluation` on hand-made episodes of a 1-D integrator.

The integrator ``x_{k+1} = x_k + u_k`` (``dt = 1``, actions ``{-1, 0, +1}``) makes every
trajectory computable by hand: the target is the ball ``[2.5, 3.5]`` and the unsafe set the
ball ``[-2.5, -1.5]`` unless a test says otherwise.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import EpisodeRecord, EvaluationResult, evaluate
from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask

LEFT, STAY, RIGHT = 0, 1, 2
T = 10


def integrator_env(
    horizon: int = T,
    target: tuple[float, float] = (3.0, 0.5),
    unsafe: tuple[float, float] = (-2.0, 0.5),
    state_bounds: Box | None = None,
    reward: str = "spt",
) -> ReachAvoidEnv:
    task = ReachAvoidTask(
        initial_set=Box([0.0], [1.0]),
        target=Ball([target[0]], target[1]),
        unsafe=Ball([unsafe[0]], unsafe[1]),
        horizon=horizon,
        state_bounds=state_bounds,
    )
    return ReachAvoidEnv(
        LinearSystem([[0.0]], [[1.0]], dt=1.0), task, [-1.0, 0.0, 1.0], reward=reward
    )


class Scripted:
    """A policy whose action is a function of the state part of the observation."""

    def __init__(self, fn: Callable[[float], int]) -> None:
        self.fn = fn
        self.calls = 0
        self.deterministic_flags: set[bool] = set()

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[Any, Any]:
        self.calls += 1
        self.deterministic_flags.add(deterministic)
        x = float(np.asarray(observation)[0])
        return np.asarray(self.fn(x)), None


def always(action: int) -> Scripted:
    return Scripted(lambda x: action)


def starts(*xs: float) -> np.ndarray:
    return np.array([[x] for x in xs], dtype=np.float64)


# --------------------------------------------------------------------------- single outcomes


def test_success_with_known_reach_time() -> None:
    env = integrator_env()
    pol = always(RIGHT)
    res = evaluate(pol, env, starts=starts(0.2))  # 1.2, 2.2, 3.2 -> reached at t = 3
    assert isinstance(res, EvaluationResult)
    (rec,) = res.records
    assert rec == EpisodeRecord(0, (0.2,), "success", 3, None, 3)
    assert res.n_episodes == 1
    assert res.horizon == T
    assert res.success_rate == 1.0
    assert res.collision_rate == 0.0
    assert res.mean_reach_time == 3.0
    assert res.success_reach_time_mean == 3.0
    assert res.stable_rate is None  # not the pendulum: not measured by default
    assert res.success_reach_time_percentiles == {
        "p5": 3.0,
        "p25": 3.0,
        "p50": 3.0,
        "p75": 3.0,
        "p95": 3.0,
    }
    assert pol.calls == 3
    assert pol.deterministic_flags == {True}


def test_collision_with_unsafe_ball_in_the_way() -> None:
    # unsafe ball [1.2, 1.8] between the start and the target [2.5, 3.5]
    env = integrator_env(unsafe=(1.5, 0.3))
    res = evaluate(always(RIGHT), env, starts=starts(0.4))  # 1.4 is inside the unsafe ball
    (rec,) = res.records
    assert rec.outcome == "collision"
    assert rec.reach_time is None
    assert rec.steps == 1
    assert res.collision_rate == 1.0
    assert res.success_rate == 0.0
    assert res.mean_reach_time == T + 1  # failures count T + 1
    assert res.success_reach_time_mean is None
    assert res.success_reach_time_percentiles == {}


def test_timeout_counts_horizon_plus_one() -> None:
    env = integrator_env()
    res = evaluate(always(STAY), env, starts=starts(0.5))
    (rec,) = res.records
    assert rec.outcome == "timeout"
    assert rec.reach_time is None
    assert rec.steps == T
    assert res.mean_reach_time == T + 1
    assert res.success_rate == 0.0
    assert res.collision_rate == 0.0


def test_mixed_outcomes_exact_mean_and_percentiles() -> None:
    """Success at 3 and 2, a collision and a timeout: mean = (3 + 2 + 11 + 11) / 4."""

    def policy(x: float) -> int:
        if x >= 0.0:
            return RIGHT
        if x > -5.0:
            return LEFT
        return STAY

    env = integrator_env()
    res = evaluate(Scripted(policy), env, starts=starts(0.2, 1.2, -0.2, -6.0))
    assert [r.outcome for r in res.records] == ["success", "success", "collision", "timeout"]
    assert [r.reach_time for r in res.records] == [3, 2, None, None]
    assert [r.steps for r in res.records] == [3, 2, 2, T]
    assert res.n_episodes == 4
    assert res.success_rate == 0.5
    assert res.collision_rate == 0.25
    assert res.mean_reach_time == pytest.approx((3 + 2 + (T + 1) + (T + 1)) / 4)
    assert res.mean_reach_time == pytest.approx(6.75)
    assert res.success_reach_time_mean == pytest.approx(2.5)
    pct = res.success_reach_time_percentiles
    assert set(pct) == {"p5", "p25", "p50", "p75", "p95"}
    for q in (5, 25, 50, 75, 95):
        assert pct[f"p{q}"] == pytest.approx(float(np.percentile([3.0, 2.0], q)))
    assert pct["p50"] == pytest.approx(2.5)
    assert pct["p5"] == pytest.approx(2.05)
    assert pct["p95"] == pytest.approx(2.95)


# --------------------------------------------------------------------------- stability


def test_stable_rate_stay_vs_leave() -> None:
    env = integrator_env()
    stay = Scripted(lambda x: RIGHT if x < 2.9 else STAY)  # 3.2 and stays
    leave = always(RIGHT)  # 3.2, then 4.2: leaves the target
    r_stay = evaluate(stay, env, starts=starts(0.2, 0.2), stability=True)
    r_leave = evaluate(leave, env, starts=starts(0.2, 0.2), stability=True)
    assert r_stay.stable_rate == 1.0
    assert r_leave.stable_rate == 0.0
    for res in (r_stay, r_leave):
        assert res.success_rate == 1.0
        assert [r.reach_time for r in res.records] == [3, 3]
        assert [r.steps for r in res.records] == [T, T]  # run past the first reach
    assert [r.stable for r in r_stay.records] == [True, True]
    assert [r.stable for r in r_leave.records] == [False, False]
    assert env.terminate_on_target is True  # restored


def test_stability_false_and_none_do_not_measure() -> None:
    env = integrator_env()
    for flag in (False, None):
        res = evaluate(always(RIGHT), env, starts=starts(0.2), stability=flag)
        assert res.stable_rate is None
        assert res.records[0].stable is None
        assert res.records[0].steps == 3


def test_stability_restores_env_flag_even_on_error() -> None:
    env = integrator_env()

    class Boom:
        def predict(self, observation: Any, **kwargs: Any) -> tuple[Any, Any]:
            raise RuntimeError("policy failed")

    with pytest.raises(RuntimeError):
        evaluate(Boom(), env, starts=starts(0.2), stability=True)
    assert env.terminate_on_target is True


def test_collision_after_reach_counts_as_reached_but_not_stable() -> None:
    # target [2.5, 3.5], unsafe ball [4.2, 4.8]: reach at 3 (3.2), then 4.2 is unsafe
    env = integrator_env(unsafe=(4.5, 0.3))
    res = evaluate(always(RIGHT), env, starts=starts(0.2), stability=True)
    (rec,) = res.records
    assert rec.outcome == "success"
    assert rec.reach_time == 3
    assert rec.stable is False
    assert res.stable_rate == 0.0
    # same success metric as without stability measurement
    plain = evaluate(always(RIGHT), env, starts=starts(0.2), stability=False)
    assert plain.success_rate == res.success_rate == 1.0


def test_out_of_bounds_after_reach_keeps_success_with_stability() -> None:
    env = integrator_env(state_bounds=Box([-10.0], [4.0]))
    plain = evaluate(always(RIGHT), env, starts=starts(0.2), stability=False)
    assert plain.records[0].outcome == "success"
    res = evaluate(always(RIGHT), env, starts=starts(0.2), stability=True)  # 3.2, 4.2: out
    assert res.records[0].reach_time == 3
    assert res.success_rate == plain.success_rate


# --------------------------------------------------------------------------- starts and seeds


def test_starts_argument_overrides_n_episodes() -> None:
    env = integrator_env()
    s = starts(0.2, 0.7, 0.9)
    res = evaluate(always(STAY), env, n_episodes=1000, starts=s)
    assert res.n_episodes == 3
    assert [r.start for r in res.records] == [(0.2,), (0.7,), (0.9,)]
    assert [r.episode for r in res.records] == [0, 1, 2]


def test_seeded_random_starts_are_reproducible() -> None:
    env = integrator_env()
    a = evaluate(always(STAY), env, n_episodes=6, seed=7)
    b = evaluate(always(STAY), env, n_episodes=6, seed=7)
    c = evaluate(always(STAY), env, n_episodes=6, seed=8)
    assert [r.start for r in a.records] == [r.start for r in b.records]
    assert [r.start for r in a.records] != [r.start for r in c.records]
    for r in a.records:
        assert 0.0 <= r.start[0] <= 1.0  # drawn from the initial set
    assert len({r.start for r in a.records}) == 6


def test_wrapped_benchmark_env() -> None:
    env = gym.make("spt_dgpq/AircraftPitch-v0")

    class Zero:
        def predict(self, observation: Any, **kwargs: Any) -> tuple[Any, Any]:
            return np.int64(1), None

    res = evaluate(Zero(), env, n_episodes=4, seed=3)
    assert res.n_episodes == 4
    assert res.horizon == 30
    assert 0.0 <= res.success_rate <= 1.0
    assert 0.0 <= res.collision_rate <= 1.0
    assert 0.0 <= res.mean_reach_time <= 31.0


# --------------------------------------------------------------------------- output formats


def test_records_csv_columns_and_values(tmp_path: Path) -> None:
    def policy(x: float) -> int:
        return RIGHT if x >= 0.0 else LEFT

    env = integrator_env()
    res = evaluate(Scripted(policy), env, starts=starts(0.2, -0.2))
    text = res.records_csv()
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["episode", "start", "outcome", "reach_time", "stable", "steps"]
    assert rows[1] == ["0", "0.2", "success", "3", "", "3"]
    assert rows[2] == ["1", "-0.2", "collision", "", "", "2"]
    assert len(rows) == 3
    out = res.save_records(tmp_path / "sub" / "episodes.csv")
    assert out.read_bytes().decode("utf-8") == text

    stab = evaluate(always(RIGHT), env, starts=starts(0.2), stability=True)
    rows = list(csv.DictReader(io.StringIO(stab.records_csv())))
    assert rows[0]["stable"] == "0"


def test_summary_is_json_without_records() -> None:
    env = integrator_env()
    res = evaluate(always(RIGHT), env, starts=starts(0.2, 0.3))
    s = res.summary()
    assert "records" not in s
    assert set(s) == {
        "n_episodes",
        "horizon",
        "success_rate",
        "collision_rate",
        "mean_reach_time",
        "stable_rate",
        "success_reach_time_mean",
        "success_reach_time_percentiles",
    }
    assert json.loads(json.dumps(s)) == s
    assert len(res.records) == 2  # summary() does not mutate


# --------------------------------------------------------------------------- invalid arguments


@pytest.mark.parametrize("n", [0, -1, 2.5, True, "3"])
def test_bad_n_episodes(n: Any) -> None:
    with pytest.raises(ConfigError, match="n_episodes"):
        evaluate(always(STAY), integrator_env(), n_episodes=n)


@pytest.mark.parametrize("n", [None, math.nan])
def test_bad_n_episodes_none_or_nan(n: Any) -> None:
    with pytest.raises(ConfigError, match="n_episodes"):
        evaluate(always(STAY), integrator_env(), n_episodes=n)


@pytest.mark.parametrize(
    "bad", [np.zeros(3), np.zeros((2, 2)), np.zeros((1, 1, 1))], ids=["1d", "dim2", "3d"]
)
def test_bad_starts_shape(bad: np.ndarray) -> None:
    with pytest.raises(ConfigError, match="starts"):
        evaluate(always(STAY), integrator_env(), starts=bad)


def test_non_reach_avoid_env() -> None:
    with pytest.raises(ConfigError, match="env"):
        evaluate(always(STAY), gym.make("CartPole-v1"), n_episodes=1)


def test_policy_without_predict() -> None:
    with pytest.raises(ConfigError, match="policy"):
        evaluate(object(), integrator_env(), n_episodes=1)  # type: ignore[arg-type]
