"""What the learners read from the env they are given: its id, its wrappers, its feature scale.

The learners read the reach-avoid task's own state and reward: the features, the feature
scale, the caps and the deploy shield are all in the task's units. A wrapper that changes
the observations, the rewards or the actions in between (``NormalizeObservation``,
``TransformReward``, ``StickyAction``, ...) would make them learn from something else,
silently; :func:`check_wrappers` refuses it. Wrappers that only validate, limit the episode,
record or render are accepted (:data:`HARMLESS_WRAPPERS`). A wrapper of another kind, a plain
``gymnasium.Wrapper`` subclass (a monitor, a logger), is accepted when it keeps the task's
observation and action spaces: the learners step the outer env, so at every reset
:func:`check_reset_obs` compares what it returned with the task's state.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import wrappers as W

from spt_dgpq._checks import FloatArray
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.rewards import SPTReward

__all__ = [
    "HARMLESS_WRAPPERS",
    "check_reset_obs",
    "check_wrappers",
    "default_obs_scale",
    "env_id_of",
    "only_passive_wrappers",
    "spt_task_parts",
]


def _classes(*names: str) -> tuple[type, ...]:
    """The classes of those names that this Gymnasium version has."""
    return tuple(c for c in (getattr(W, n, None) for n in names) if isinstance(c, type))


#: Wrappers that leave the observations, rewards and actions alone: they validate, limit
#: the episode, record or render.
HARMLESS_WRAPPERS: tuple[type, ...] = _classes(
    "OrderEnforcing",
    "PassiveEnvChecker",
    "TimeLimit",
    "RecordEpisodeStatistics",
    "RecordVideo",
    "HumanRendering",
    "RenderCollection",
    "AddWhiteNoise",
    "ObstructView",
)
#: Gymnasium's plain ``Wrapper`` subclasses that change what the learners read, and what.
_CHANGING: tuple[tuple[tuple[type, ...], str], ...] = (
    (_classes("NormalizeReward"), "rewards"),
    (_classes("FrameStackObservation", "AtariPreprocessing"), "observations"),
    (_classes("MaxAndSkipObservation"), "observations, rewards and steps"),
    (_classes("RepeatAction"), "rewards and steps"),
    ((gym.ObservationWrapper,), "observations"),
    ((gym.RewardWrapper,), "rewards"),
    ((gym.ActionWrapper,), "actions"),
)


def _layers(env: gym.Env[Any, Any]) -> list[gym.Wrapper[Any, Any, Any, Any]]:
    """The wrappers around the env, outermost first."""
    out = []
    e: Any = env
    while isinstance(e, gym.Wrapper):
        out.append(e)
        e = e.env
    return out


def check_wrappers(env: gym.Env[Any, Any], label: str) -> tuple[str, ...]:
    """Refuse wrappers that change what ``label`` reads; the names of unknown ones.

    Returns:
        The class names of the accepted wrappers that are neither harmless nor known to
        change anything (outermost first; their resets are checked by
        :func:`check_reset_obs`).

    Raises:
        ConfigError: A wrapper that changes the observations, rewards or actions (named).
    """
    inner = env.unwrapped
    unknown: list[str] = []
    for layer in _layers(env):
        name = type(layer).__name__
        if isinstance(layer, HARMLESS_WRAPPERS):
            continue
        what = next((w for classes, w in _CHANGING if isinstance(layer, classes)), None)
        if what is None and (
            layer.observation_space != inner.observation_space
            or layer.action_space != inner.action_space
        ):
            what = "observation or action space"
        if what is not None:
            reason = (
                "picks the task's own actions"
                if what == "actions"
                else "reads the task's own state and reward"
            )
            raise ConfigError(
                f"env: {name} changes the {what}, but {label} {reason}; pass the env without {name}"
            )
        unknown.append(name)
    return tuple(unknown)


def check_reset_obs(inner: ReachAvoidEnv, obs: Any, wrappers: tuple[str, ...], label: str) -> None:
    """Refuse a reset observation of ``wrappers`` that is not the task's state.

    Raises:
        ConfigError: ``obs`` has another shape or another state part than ``inner``'s.
    """
    arr = np.asarray(obs)
    state = inner.state.astype(np.float32)
    if arr.shape != inner.observation_space.shape or not np.array_equal(
        arr[: state.shape[0]].astype(np.float32), state
    ):
        names = ", ".join(wrappers)
        raise ConfigError(
            f"env: {names} returned an observation at a reset that is not the task's state, "
            f"but {label} reads the task's own state and reward; pass the env without {names}"
        )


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
        if not isinstance(e, (W.OrderEnforcing, W.PassiveEnvChecker)):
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


def spt_task_parts(
    env: gym.Env[Any, Any], label: str
) -> tuple[ReachAvoidEnv, gym.spaces.Discrete, SPTReward]:
    """The reach-avoid env under ``env``, its Discrete action space and its SPT reward.

    Args:
        env: The env a learner is given (possibly wrapped).
        label: The learner's name, for messages (``"SPT-CPACE"``).

    Raises:
        ConfigError: Not a reach-avoid env, not Discrete actions or not the SPT reward.
    """
    inner = env.unwrapped
    if not isinstance(inner, ReachAvoidEnv):
        raise ConfigError(
            f"env: {label} needs a spt_dgpq ReachAvoidEnv (its task's sets derive the "
            f"settings); got {type(inner).__name__}"
        )
    if not isinstance(inner.action_space, gym.spaces.Discrete):
        raise ConfigError(f"env: {label} needs a Discrete action space (got {inner.action_space})")
    if not isinstance(inner.reward_fn, SPTReward):
        raise ConfigError(
            f"env: {label} needs the SPT reward (reward='spt', Eq. 9); got "
            f"{type(inner.reward_fn).__name__}"
        )
    return inner, inner.action_space, inner.reward_fn
