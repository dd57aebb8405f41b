"""Reach-avoid environments; importing registers them with Gymnasium.

Registered ids (namespace ``spt_dgpq``): ``spt_dgpq/DCMotor-v0``,
``spt_dgpq/AircraftPitch-v0``, ``spt_dgpq/InvertedPendulum-v0`` and ``spt_dgpq/Task-v0``
(any task file: ``gymnasium.make("spt_dgpq/Task-v0", task="file.toml")``). The horizon is
handled by the environment itself (``truncated`` at ``T``), so no ``TimeLimit`` wrapper is
added; ``max_episode_steps`` different from ``T`` is refused.

Modules: :mod:`~spt_dgpq.envs.dynamics` (the step-function protocol, exact-ZOH linear systems,
the pendulum), :mod:`~spt_dgpq.envs.reach_avoid` (the generic env),
:mod:`~spt_dgpq.envs.benchmarks` (the paper's three benchmarks),
:mod:`~spt_dgpq.envs.registration` (their ids) and :mod:`~spt_dgpq.envs.factory`
(:func:`make_env`, :func:`env_settings`) and :mod:`~spt_dgpq.envs.taskfile` (task files:
:func:`load_task`, :class:`TaskSpec`, :class:`TaskEnv`).
"""

from __future__ import annotations

from spt_dgpq.envs.benchmarks import (
    AircraftPitchEnv,
    DCMotorEnv,
    InvertedPendulumEnv,
    PendulumStartSet,
    aircraft_pitch_system,
    dc_motor_system,
)
from spt_dgpq.envs.dynamics import Dynamics, LinearSystem, PendulumDynamics
from spt_dgpq.envs.factory import DEFAULT_ENV, REWARDS, env_settings, make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.envs.registration import BENCHMARK_IDS, TASK_ENV_ID, register_benchmarks
from spt_dgpq.envs.taskfile import TaskEnv, TaskSpec, load_task, save_task

__all__ = [
    "BENCHMARK_IDS",
    "DEFAULT_ENV",
    "REWARDS",
    "TASK_ENV_ID",
    "AircraftPitchEnv",
    "DCMotorEnv",
    "Dynamics",
    "InvertedPendulumEnv",
    "LinearSystem",
    "PendulumDynamics",
    "PendulumStartSet",
    "ReachAvoidEnv",
    "TaskEnv",
    "TaskSpec",
    "aircraft_pitch_system",
    "dc_motor_system",
    "env_settings",
    "load_task",
    "make_env",
    "register_benchmarks",
    "save_task",
]

register_benchmarks()
