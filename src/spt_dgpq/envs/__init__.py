"""Reach-avoid environments; importing registers the benchmarks with Gymnasium.

Registered ids (namespace ``spt_dgpq``): ``spt_dgpq/DCMotor-v0``,
``spt_dgpq/AircraftPitch-v0``, ``spt_dgpq/InvertedPendulum-v0``. The horizon is handled by
the environment itself (``truncated`` at ``T``), so no ``TimeLimit`` wrapper is added.
"""

from __future__ import annotations

import gymnasium as gym

from spt_dgpq.envs.benchmarks import (
    AircraftPitchEnv,
    DCMotorEnv,
    InvertedPendulumEnv,
    PendulumStartSet,
    aircraft_pitch_system,
    dc_motor_system,
)
from spt_dgpq.envs.dynamics import Dynamics, LinearSystem, PendulumDynamics
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv

__all__ = [
    "BENCHMARK_IDS",
    "AircraftPitchEnv",
    "DCMotorEnv",
    "Dynamics",
    "InvertedPendulumEnv",
    "LinearSystem",
    "PendulumDynamics",
    "PendulumStartSet",
    "ReachAvoidEnv",
    "aircraft_pitch_system",
    "dc_motor_system",
    "register_benchmarks",
]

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


register_benchmarks()
