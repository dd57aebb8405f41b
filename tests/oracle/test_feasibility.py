"""Feasibility of the registered benchmarks, shown by exact search (not by assumption).

From each benchmark's initial set (admissible starts), the exact oracle finds a safe action
sequence reaching the target within the horizon for (nearly) every start; the witness is
replayed through the environment. Measured fractions are recorded in docs/benchmarks.md.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq.envs  # noqa: F401
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.oracle import min_reach_times

CASES = [
    # (env id, starts, minimum feasible fraction, expected mean optimal steps range)
    ("spt_dgpq/DCMotor-v0", 60, 1.0, (12.0, 24.0)),
    ("spt_dgpq/AircraftPitch-v0", 60, 1.0, (2.0, 6.0)),
    ("spt_dgpq/InvertedPendulum-v0", 4, 1.0, (23.0, 27.0)),
]


def _replay(env: ReachAvoidEnv, x0: np.ndarray, actions: tuple[int, ...]) -> dict[str, object]:
    env.reset(options={"initial_state": x0})
    info: dict[str, object] = {}
    for a in actions:
        _obs, _r, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return info


@pytest.mark.parametrize(("env_id", "n", "min_frac", "mean_range"), CASES)
def test_benchmark_starts_are_feasible(
    env_id: str, n: int, min_frac: float, mean_range: tuple[float, float]
) -> None:
    env = gym.make(env_id).unwrapped
    assert isinstance(env, ReachAvoidEnv)
    starts = env.task.sample_initial(np.random.default_rng(7), n)
    results = min_reach_times(env, starts)
    feasible = [r for r in results if r.steps is not None]
    assert len(feasible) / n >= min_frac
    assert all(r.proved for r in results)
    mean = float(np.mean([r.steps for r in feasible]))
    assert mean_range[0] <= mean <= mean_range[1]
    for x0, r in zip(starts, results, strict=True):
        if r.steps is None:
            continue
        info = _replay(env, x0, r.actions)
        assert info["termination_reason"] == "target"
        assert info["reach_time"] == r.steps <= env.horizon


def test_paper_pendulum_variant_is_infeasible_with_proof() -> None:
    env = gym.make("spt_dgpq/InvertedPendulum-v0", variant="paper").unwrapped
    assert isinstance(env, ReachAvoidEnv)
    x0 = env.task.sample_initial(np.random.default_rng(0))
    (res,) = min_reach_times(env, x0[None, :])
    assert res.steps is None and res.proved
