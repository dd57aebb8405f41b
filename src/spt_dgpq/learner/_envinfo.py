"""What the learners read from the env they are given: its id, its reward's discount, wrappers."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.config import DGPQConfig
from spt_dgpq.rewards import SPTReward

__all__ = ["env_id_of", "only_passive_wrappers", "tie_gamma"]


def env_id_of(env: gym.Env[Any, Any]) -> tuple[str | None, dict[str, Any]]:
    """``(id, kwargs)`` of the env's registration spec, ``(None, {})`` without one."""
    spec = getattr(env, "spec", None) or getattr(env.unwrapped, "spec", None)
    if spec is None:
        return None, {}
    return spec.id, dict(spec.kwargs or {})


def tie_gamma(cfg: dict[str, Any], env: gym.Env[Any, Any], given: bool) -> None:
    """The learner's ``gamma`` is the one the env's SPT reward derived ``r_max`` with.

    Left unset it takes the reward's; set to another value it is a one-line error (Eq. 8's
    ``r_max`` would silently belong to another discount). An explicit ``r_max`` is exempt.
    """
    reward = getattr(env.unwrapped, "reward_fn", None)
    if not isinstance(reward, SPTReward) or reward.to_dict().get("r_max") is not None:
        return
    if not given:
        cfg["gamma"] = reward.gamma
        return
    g = cfg.get("gamma", DGPQConfig.gamma)
    if isinstance(g, (int, float)) and not isinstance(g, bool) and float(g) != reward.gamma:
        raise ConfigError(
            f"gamma: {g} differs from gamma = {reward.gamma} of the env's SPT reward, whose "
            f"r_max (Eq. 8) is derived with it; make the env with reward_kwargs={{'gamma': {g}}} "
            "(as `spt-dgpq train --set gamma=...` does) or leave gamma unset to use the reward's"
        )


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
