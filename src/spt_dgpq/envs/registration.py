"""Gymnasium registration of the benchmark ids and the task-file id (namespace ``spt_dgpq``).

The horizon is handled by the environment itself (``truncated`` at ``T``), so no
``TimeLimit`` wrapper is added. ``gymnasium.make(id, max_episode_steps=N)`` with ``N``
different from the task horizon ``T`` is refused (a :class:`~spt_dgpq.ConfigError` asking for
``horizon=N``): the env would still end episodes at ``T``, and the SPT reward's ``r_max`` is
derived from ``T``, so the two limits would silently disagree. ``N == T`` is accepted.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec

from spt_dgpq._errors import ConfigError

__all__ = [
    "BENCHMARK_IDS",
    "TASK_ENV_ID",
    "check_time_limit",
    "register_benchmarks",
]

BENCHMARK_IDS: tuple[str, ...] = (
    "spt_dgpq/DCMotor-v0",
    "spt_dgpq/AircraftPitch-v0",
    "spt_dgpq/InvertedPendulum-v0",
)
#: The task-file environment (``gymnasium.make(TASK_ENV_ID, task="file.toml")``).
TASK_ENV_ID = "spt_dgpq/Task-v0"

_ENTRY_POINTS = {
    "spt_dgpq/DCMotor-v0": "spt_dgpq.envs.benchmarks:DCMotorEnv",
    "spt_dgpq/AircraftPitch-v0": "spt_dgpq.envs.benchmarks:AircraftPitchEnv",
    "spt_dgpq/InvertedPendulum-v0": "spt_dgpq.envs.benchmarks:InvertedPendulumEnv",
    TASK_ENV_ID: "spt_dgpq.envs.taskfile:TaskEnv",
}

# applied by gymnasium.make after its TimeLimit: refuses a max_episode_steps != T
_HORIZON_CHECK = WrapperSpec(
    name="SptDgpqHorizonCheck",
    entry_point="spt_dgpq.envs.registration:check_time_limit",
    kwargs={},
)


def check_time_limit(env: gym.Env[Any, Any]) -> gym.Env[Any, Any]:
    """Refuse a ``TimeLimit`` that disagrees with the task horizon; return ``env`` unchanged.

    Raises:
        ConfigError: ``gymnasium.make(..., max_episode_steps=N)`` with ``N != T``.
    """
    horizon = getattr(env.unwrapped, "horizon", None)
    e: Any = env
    while isinstance(e, gym.Wrapper):
        if isinstance(e, gym.wrappers.TimeLimit):
            limit = int(e._max_episode_steps)
            if horizon is not None and limit != int(horizon):
                env.close()
                raise ConfigError(
                    f"max_episode_steps: {limit} differs from the task horizon T = {horizon} "
                    f"(the env ends episodes at T itself and derives r_max from it); pass "
                    f"horizon={limit} instead"
                )
        e = e.env
    return env


def register_benchmarks() -> None:
    """Register the three benchmark ids and ``spt_dgpq/Task-v0`` (idempotent)."""
    for env_id, entry in _ENTRY_POINTS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, additional_wrappers=(_HORIZON_CHECK,))
