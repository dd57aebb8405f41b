"""The env factory: build a reach-avoid env by id and describe its settings.

:func:`make_env` is ``gymnasium.make`` with the checks every entry point needs (a registered
id whose entry point is a :class:`~spt_dgpq.envs.ReachAvoidEnv`, the reward chosen by name,
one-line :class:`~spt_dgpq.ConfigError` messages); :func:`env_settings` is the JSON-friendly
record of an env's settings that run directories store in ``config.json``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.envs.registration import BENCHMARK_IDS

__all__ = ["DEFAULT_ENV", "REWARDS", "env_settings", "make_env"]

#: Environment trained by default.
DEFAULT_ENV = "spt_dgpq/DCMotor-v0"
#: Reward names accepted by :func:`make_env` (``--reward``).
REWARDS = ("spt", "phi", "distance")


def _check_entry_point(env_id: str, spec: gym.envs.registration.EnvSpec, known: str) -> None:
    """Refuse ids whose (string) entry point is not a ReachAvoidEnv class, before making one."""
    entry = spec.entry_point
    if not isinstance(entry, str):
        return
    try:
        cls = gym.envs.registration.load_env_creator(entry)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ConfigError(f"--env: cannot load {env_id!r} ({exc}); {known}") from None
    if not (isinstance(cls, type) and issubclass(cls, ReachAvoidEnv)):
        raise ConfigError(
            f"--env: {env_id!r} is not a reach-avoid environment (a ReachAvoidEnv); {known}"
        )


def make_env(
    env_id: str, reward: str = "spt", env_kwargs: dict[str, Any] | None = None
) -> gym.Env[Any, Any]:
    """``gymnasium.make(env_id, reward=reward, **env_kwargs)`` for a reach-avoid env.

    Args:
        env_id: A registered id (the benchmarks register on ``import spt_dgpq``).
        reward: ``"spt"``, ``"phi"`` or ``"distance"``.
        env_kwargs: Further constructor arguments (not ``reward``).

    Returns:
        The env (its ``unwrapped`` is a :class:`~spt_dgpq.envs.ReachAvoidEnv`).

    Raises:
        ConfigError: Unknown id (ids of the form ``module:Env`` are refused before anything is
            imported), a non reach-avoid env, or bad kwargs.
    """
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise ConfigError(f"--env-kwargs: must be a JSON object (got {type(env_kwargs).__name__})")
    kwargs = dict(env_kwargs or {})
    if "reward" in kwargs:
        raise ConfigError("--env-kwargs: 'reward' is chosen with --reward")
    known = f"registered benchmarks: {', '.join(BENCHMARK_IDS)} (see `spt-dgpq envs`)"
    if not isinstance(env_id, str) or ":" in env_id:
        # gymnasium.make would import the module of a "module:Env" id: never for a file's id
        raise ConfigError(
            f"--env: {env_id!r} is not a registered env id (a module:Env id is never "
            f"imported); {known}"
        )
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        raise ConfigError(f"--env: unknown environment {env_id!r} ({exc}); {known}") from None
    _check_entry_point(env_id, spec, known)
    try:
        env = gym.make(env_id, reward=reward, **kwargs)
    except ConfigError as exc:
        if any(str(exc).startswith(f"{k}: not an argument of") for k in kwargs):
            raise ConfigError(f"--env-kwargs: {exc}") from None  # an unknown key of the JSON
        raise
    except gym.error.Error as exc:
        raise ConfigError(f"--env: cannot make {env_id!r} ({exc})") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--env-kwargs: invalid arguments for {env_id!r} ({exc})") from None
    if not isinstance(env.unwrapped, ReachAvoidEnv):
        env.close()
        raise ConfigError(f"--env: {env_id!r} is not a reach-avoid environment; {known}")
    return env


def env_settings(env: gym.Env[Any, Any]) -> dict[str, Any]:
    """The settings of a reach-avoid env as a JSON-friendly dict.

    Args:
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`.

    Returns:
        ``class``, ``state_dim``, ``state_labels`` (a name and unit per state coordinate,
        ``x0, x1, ...`` without names), ``obs_dim``, ``n_actions``, ``actions``, ``horizon``
        (``T``), ``dt``, ``d_max``, ``r_max`` (``None`` for non-SPT rewards), ``reward``,
        ``safety_margin`` and the ``initial_set``, ``target`` and ``unsafe`` descriptions.

    Raises:
        ConfigError: ``env`` is not a reach-avoid env.
    """
    inner = env.unwrapped
    if not isinstance(inner, ReachAvoidEnv):
        raise ConfigError("env: not a ReachAvoidEnv")
    task = inner.task
    controls = inner.actions
    actions: list[Any] = controls[:, 0].tolist() if controls.shape[1] == 1 else controls.tolist()
    r_max = getattr(inner.reward_fn, "r_max", None)
    return {
        "class": type(inner).__name__,
        "state_dim": int(task.dim),
        "state_labels": list(inner.state_labels),
        "obs_dim": int(np.prod(inner.observation_space.shape or (0,))),
        "n_actions": int(controls.shape[0]),
        "actions": actions,
        "horizon": int(inner.horizon),
        "dt": float(inner.dynamics.dt),
        "d_max": float(task.distance_bound),
        "r_max": None if r_max is None else float(r_max),
        "reward": inner.reward_fn.to_dict(),
        "safety_margin": float(task.safety_margin),
        "initial_set": task.initial_set.to_dict(),
        "target": task.target.to_dict(),
        "unsafe": task.unsafe.to_dict(),
    }
