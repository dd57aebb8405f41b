"""What the learners read from the env they are given: its id, its wrappers, its feature scale."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

from spt_dgpq._checks import FloatArray
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv

__all__ = ["default_obs_scale", "env_id_of", "only_passive_wrappers"]


def env_id_of(env: gym.Env[Any, Any]) -> tuple[str | None, dict[str, Any]]:
    """``(id, kwargs)`` of the env's registration spec, ``(None, {})`` without one."""
    spec = getattr(env, "spec", None) or getattr(env.unwrapped, "spec", None)
    if spec is None:
        return None, {}
    return spec.id, dict(spec.kwargs or {})


def only_passive_wrappers(env: gym.Env[Any, Any]) -> bool:
    """Whether every wrapper around the env only validates (Gymnasium's checker, order).

    Such wrappers can be stepped past: the learners then step the unwrapped env directly.
    """
    e: Any = env
    while isinstance(e, gym.Wrapper):
        if not isinstance(e, (OrderEnforcing, PassiveEnvChecker)):
            return False
        e = e.env
    return True


def default_obs_scale(env: ReachAvoidEnv) -> tuple[FloatArray, FloatArray]:
    """Feature scale and offset from the task's characteristic box.

    The box is the hull of the initial set's and the target's bounding boxes; each state
    component is divided by the box width (components whose width is below 1e-9, e.g. the
    aircraft's pitch-rate, use the target's width). Reward extra components (``r_prev``) are
    divided by ``d_max``.
    """
    task = env.task
    lo_i, hi_i = task.initial_set.bounding_box()
    lo_t, hi_t = task.target.bounding_box()
    lo = np.minimum(lo_i, lo_t)
    hi = np.maximum(hi_i, hi_t)
    width = hi - lo
    width = np.where(width > 1e-9, width, np.maximum(hi_t - lo_t, 1e-9))
    extra = int(env.reward_fn.extra_obs_dim)
    scale = np.concatenate([1.0 / width, np.full(extra, 1.0 / task.distance_bound)])
    offset = np.concatenate([lo, np.zeros(extra)])
    return scale, offset
