"""Gymnasium registration of the benchmark ids (namespace ``spt_dgpq``).

The horizon is handled by the environment itself (``truncated`` at ``T``), so no
``TimeLimit`` wrapper is added.
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["BENCHMARK_IDS", "register_benchmarks"]

BENCHMARK_IDS: tuple[str, ...] = (
    "spt_dgpq/DCMotor-v0",
    "spt_dgpq/AircraftPitch-v0",
    "spt_dgpq/InvertedPendulum-v0",
)

_ENTRY_POINTS = {
    "spt_dgpq/DCMotor-v0": "spt_dgpq.envs.benchmarks:DCMotorEnv",
    "spt_dgpq/AircraftPitch-v0": "spt_dgpq.envs.benchmarks:AircraftPitchEnv",
    "spt_dgpq/InvertedPendulum-v0": "spt_dgpq.envs.benchmarks:InvertedPendulumEnv",
}


def register_benchmarks() -> None:
    """Register the three benchmark ids (idempotent)."""
    for env_id, entry in _ENTRY_POINTS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)
