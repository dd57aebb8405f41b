"""Stable-Baselines3 habits for the learners: SB3 callbacks in ``learn``, ``get_env()``, loggers.

stable-baselines3 is optional (the ``[peers]`` extra): nothing here imports it at module level,
and the learners do not depend on it. It is imported by name (:func:`sb3_module`) only when a
user hands a learner one of its objects or asks for its VecEnv, so the package imports and
trains without it.

``learn(callback=...)`` takes (:func:`callback_hooks`):

* a function ``callback(agent)``, called after every step; returning ``False`` stops training
  (anything else continues);
* an SB3 ``BaseCallback`` (``CheckpointCallback``, ``EvalCallback``, ``CallbackList``, ...),
  run with SB3's lifecycle (:class:`SB3Hooks`); as in SB3, an ``on_step`` that returns a false
  value (``False``, ``None``) stops training;
* a list of either, which becomes SB3's ``CallbackList`` (functions wrapped as callbacks) when
  it holds an SB3 callback, and otherwise calls each function in turn (training stops when
  any returns ``False``; all are called).

An SB3 callback sees the learner as ``model``: ``num_timesteps``, ``get_env()`` (a
``DummyVecEnv`` over the training env, :func:`training_vec_env`: read it, do not step it),
``get_vec_normalize_env()`` (``None``), ``logger``, ``save(path)`` and ``predict`` (batched,
with SB3's ``state`` / ``episode_start``), which is what ``CheckpointCallback``,
``EvalCallback`` and ``evaluate_policy`` use.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import Any

import gymnasium as gym
import numpy as np

from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.common.logger import RecordLogger

__all__ = [
    "PEERS_HINT",
    "CallbackHooks",
    "FunctionHooks",
    "MaybeCallback",
    "SB3Habits",
    "SB3Hooks",
    "callback_hooks",
    "check_logger",
    "is_sb3_callback_like",
    "learn_locals",
    "sb3_module",
    "training_vec_env",
]

#: How to install stable-baselines3 with the package.
PEERS_HINT = "pip install 'spt-dgpq[peers]'"

#: What ``learn(callback=...)`` takes (SB3's ``MaybeCallback``): ``None``, a function
#: ``callback(agent)``, an SB3 ``BaseCallback`` or a list of them (:func:`callback_hooks`).
#: ``Any``: SB3's classes cannot be named without importing the optional package.
MaybeCallback = Any


def sb3_module(name: str, field: str, what: str) -> Any:
    """``stable_baselines3.<name>``, imported on demand.

    Args:
        name: The submodule, e.g. ``"common.callbacks"``.
        field: The argument or method that needs it (the message names it).
        what: What needs it, for the message.

    Raises:
        ConfigError: stable-baselines3 is not installed (one line naming :data:`PEERS_HINT`).
    """
    try:  # only here, on demand (pyproject's import contract allows this one module)
        if name == "common.callbacks":
            import stable_baselines3.common.callbacks as callbacks

            return callbacks
        import stable_baselines3.common.vec_env as vec_env

        return vec_env
    except ImportError:
        raise ConfigError(f"{field}: {what} needs stable-baselines3; {PEERS_HINT}") from None


def is_sb3_callback_like(obj: Any) -> bool:
    """Whether ``obj`` looks like an SB3 callback (``init_callback`` and ``on_step``)."""
    return callable(getattr(obj, "init_callback", None)) and callable(getattr(obj, "on_step", None))


class CallbackHooks:
    """What :class:`~spt_dgpq.learner.common.base.TrainLoop` calls around a ``learn``.

    The base class does nothing and never stops training.
    """

    def training_start(self, agent: Any, locals_: dict[str, Any]) -> None:
        """Before the first step (``locals_``: SB3's ``locals`` of ``learn``)."""

    def step(self, agent: Any, done_steps: int, total: int, episode_done: bool) -> bool:
        """After a step (``episode_done``: it ended an episode); ``False``: stop training."""
        return True

    def finish(self, stopped: bool) -> None:
        """When the training loop ends (``stopped``: by a callback)."""

    def training_end(self) -> None:
        """After the training loop (not after an exception)."""


class FunctionHooks(CallbackHooks):
    """Plain functions ``fn(agent)``: training stops when one returns ``False`` (all are called).

    Args:
        functions: The functions, called in order after every step.
    """

    def __init__(self, functions: list[Callable[[Any], Any]]) -> None:
        self.functions = functions

    def step(self, agent: Any, done_steps: int, total: int, episode_done: bool) -> bool:
        """Call every function with ``agent``; ``False`` if one returned ``False``."""
        go = True
        for fn in self.functions:
            go = (fn(agent) is not False) and go
        return go


class SB3Hooks(CallbackHooks):
    """An SB3 ``BaseCallback`` run with SB3's lifecycle.

    * ``init_callback(agent)`` then ``on_training_start(locals, {})`` at the start of every
      ``learn`` call, where ``locals`` holds ``self`` (the learner), ``total_timesteps`` (the
      step count at which this call ends, as in SB3), ``callback``, ``log_interval``,
      ``reset_num_timesteps``, ``progress_bar`` and ``tb_log_name`` (the learner's label);
    * a *rollout* is an episode: ``on_rollout_start()`` when training starts and after every
      episode end (unless the ``learn`` call is over), ``on_rollout_end()`` after the ``on_step``
      of the step that ends an episode, and when ``learn`` ends within an episode (not when a
      callback stopped training: SB3 does not call it then either);
    * per step ``update_locals({...})`` then ``on_step()``: the locals are ``dones`` (shape
      ``(1,)``), ``infos`` (``[{}]``; at an episode end ``[{"is_success": ...}]``),
      ``new_obs`` (``(1, obs_dim)``: the next observation, the new episode's first one after an
      episode end, as a VecEnv returns it) and ``num_collected_steps`` (steps of this ``learn``
      call). A false return value stops training, as in SB3;
    * ``on_training_end()`` after the training loop.

    Rewards and actions are not passed (``rewards`` / ``actions`` are absent from ``locals``).

    Args:
        callback: The SB3 callback (a ``CallbackList`` for several).
    """

    def __init__(self, callback: Any) -> None:
        self.callback = callback
        self.locals: dict[str, Any] = {}
        self._open = False
        self._episodes = 0

    def training_start(self, agent: Any, locals_: dict[str, Any]) -> None:
        """``init_callback``, ``on_training_start`` and the first ``on_rollout_start``."""
        self.callback.init_callback(agent)
        self.locals = {**locals_, "callback": self.callback}
        self._episodes = int(agent.stats.episodes)
        self.callback.on_training_start(self.locals, {})
        self.callback.on_rollout_start()
        self._open = True

    def step(self, agent: Any, done_steps: int, total: int, episode_done: bool) -> bool:
        """``update_locals`` and ``on_step``; at an episode end the rollout ends (and restarts)."""
        info: dict[str, Any] = {}
        episodes = int(agent.stats.episodes)
        if episode_done and episodes > self._episodes and agent.stats.recent_reach_times:
            info["is_success"] = agent.stats.recent_reach_times[-1] >= 0
        self._episodes = episodes
        obs = agent._obs
        self.callback.update_locals(
            {
                "dones": np.array([episode_done]),
                "infos": [info],
                "new_obs": None if obs is None else np.asarray(obs)[None, :],
                "num_collected_steps": done_steps,
            }
        )
        go = bool(self.callback.on_step())
        if go and episode_done:
            self.callback.on_rollout_end()
            self._open = done_steps < total
            if self._open:
                self.callback.on_rollout_start()
        return go

    def finish(self, stopped: bool) -> None:
        """End an open rollout, unless a callback stopped training."""
        if self._open and not stopped:
            self.callback.on_rollout_end()
        self._open = False

    def training_end(self) -> None:
        """``on_training_end``."""
        self.callback.on_training_end()


@cache
def _function_callback_class(base: type) -> type:
    """An SB3 ``BaseCallback`` subclass running a function ``fn(model)`` per step."""

    class FunctionCallback(base):  # type: ignore[misc]
        """``fn(model)`` after every step; ``False`` stops training (a list's plain function)."""

        def __init__(self, fn: Callable[[Any], Any]) -> None:
            super().__init__()
            self.fn = fn

        def _on_step(self) -> bool:
            return self.fn(self.model) is not False

    return FunctionCallback


def _not_a_callback(callback: Any) -> ConfigError:
    return ConfigError(
        "callback: must be a function callback(agent), a Stable-Baselines3 BaseCallback or a "
        f"list of them (got {type(callback).__name__})"
    )


def _sb3_callbacks(first: Any) -> Any:
    """SB3's ``callbacks`` module for an SB3-like ``first`` (one line without SB3)."""
    what = f"{type(first).__name__} (a Stable-Baselines3 callback)"
    return sb3_module("common.callbacks", "callback", what)


def callback_hooks(callback: Any) -> CallbackHooks | None:
    """The hooks that run ``learn``'s ``callback`` (see the module docstring); ``None``: none.

    Raises:
        ConfigError: Not a function, an SB3 callback or a list of them; an SB3-like callback
            without stable-baselines3 installed; an SB3-like object that is not an SB3
            ``BaseCallback`` (one line each).
    """
    if callback is None or isinstance(callback, CallbackHooks):
        return callback
    several = isinstance(callback, list)
    items = list(callback) if several else [callback]
    sb3_like = [is_sb3_callback_like(c) for c in items]
    for c, like in zip(items, sb3_like, strict=True):
        if not like and not callable(c):
            raise _not_a_callback(c)
    if not any(sb3_like):
        return FunctionHooks(items) if items else None
    cbs = _sb3_callbacks(items[sb3_like.index(True)])
    for c, like in zip(items, sb3_like, strict=True):
        if like and not isinstance(c, cbs.BaseCallback):
            raise ConfigError(
                f"callback: {type(c).__name__} has on_step but is no "
                "stable_baselines3 BaseCallback; subclass BaseCallback or pass a function"
            )
    if not several:
        return SB3Hooks(callback)
    wrap = _function_callback_class(cbs.BaseCallback)
    listed = [c if like else wrap(c) for c, like in zip(items, sb3_like, strict=True)]
    return SB3Hooks(cbs.CallbackList(listed))


class _Same:
    """``() -> env`` (the env factory of a DummyVecEnv over an existing env)."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        self.env = env

    def __call__(self) -> gym.Env[Any, Any]:
        return self.env


def training_vec_env(env: gym.Env[Any, Any]) -> Any:
    """SB3's ``DummyVecEnv`` over ``env`` itself (what SB3's ``model.get_env()`` returns).

    Stepping or resetting it steps or resets the training env.

    Raises:
        ConfigError: stable-baselines3 is not installed (one line).
    """
    vec = sb3_module("common.vec_env", "get_env", "a VecEnv of the training env")
    return vec.DummyVecEnv([_Same(env)])


class SB3Habits:
    """What SB3 users and callbacks read from a model; a base of every learner.

    ``logger`` / :meth:`set_logger`, :meth:`get_env`, :meth:`get_vec_normalize_env` and
    :meth:`dump_logs` (``num_timesteps``, ``save`` and ``predict`` are the learner's own).
    """

    env: gym.Env[Any, Any]
    num_timesteps: int
    _logger: Any = None  # agent.logger (made on first use; set_logger replaces it)
    _custom_logger: bool = False  # the logger came from set_logger
    _vec_env: Any = None  # get_env()'s DummyVecEnv (made on first use)

    def get_stats(self) -> dict[str, float | int]:
        """The current training statistics (the learner's)."""
        raise NotImplementedError

    @property
    def logger(self) -> Any:
        """The logger that SB3 callbacks (``self.logger.record(...)``) and user code write to.

        The one given to :meth:`set_logger`; otherwise the learner's default
        :class:`~spt_dgpq.learner.common.logger.RecordLogger`, whose dumps during ``learn`` are
        printed (``verbose >= 1``) and written to TensorBoard (``tensorboard_log``), never to
        ``progress.csv``, and discarded outside ``learn``.
        """
        if self._logger is None:
            self._logger = RecordLogger()
        return self._logger

    def set_logger(self, logger: Any) -> None:
        """Use a Stable-Baselines3 logger (``stable_baselines3.common.logger.configure(...)``).

        During ``learn`` every log row (the columns of ``progress.csv``) is recorded into
        it with ``logger.record(key, value)`` and written with ``logger.dump(step=
        num_timesteps)``, every ``log_interval`` steps and at the end, and SB3 callbacks
        write their records (``eval/mean_reward``, ...) to it. ``log_dir``'s
        ``progress.csv``, ``tensorboard_log`` and ``verbose`` work as without it. The logger
        is not saved with the agent.

        Args:
            logger: Any object with ``record(key, value)`` and ``dump(step)``; ``None``
                restores the default logger.

        Raises:
            ConfigError: ``logger`` has no ``record`` or ``dump`` (one line).
        """
        self._logger = None if logger is None else check_logger(logger)
        self._custom_logger = logger is not None

    def _user_logger(self) -> Any:
        """The logger of :meth:`set_logger` (``None``: the default one)."""
        return self._logger if self._custom_logger else None

    def _bind_logger(self, sink: Any) -> None:
        """Send the default logger's dumps to ``learn``'s log ``sink`` (``None``: discard)."""
        default = None if self._custom_logger else self.logger
        if isinstance(default, RecordLogger):
            default.bind(sink)

    def get_env(self) -> Any:
        """The training env as SB3's ``model.get_env()`` gives it: a VecEnv of one env.

        A ``stable_baselines3`` ``DummyVecEnv`` over :attr:`env` itself (SB3 callbacks read
        it as ``self.training_env``); stepping or resetting it steps or resets the training
        env. Needs stable-baselines3.

        Raises:
            ConfigError: stable-baselines3 is not installed (one line naming
                ``pip install 'spt-dgpq[peers]'``).
        """
        vec = self._vec_env
        if vec is None or vec.envs[0] is not self.env:
            vec = self._vec_env = training_vec_env(self.env)
        return vec

    def get_vec_normalize_env(self) -> None:
        """``None``: the training env has no ``VecNormalize`` (SB3's API, read by callbacks)."""
        return None

    def dump_logs(self) -> None:
        """Record the current statistics into :attr:`logger` and dump them (SB3's ``dump_logs``).

        The keys are those of ``progress.csv``; the step is :attr:`num_timesteps`.
        """
        logger = self.logger
        for key, value in self.get_stats().items():
            logger.record(key, value)
        logger.dump(step=self.num_timesteps)


def learn_locals(
    agent: Any, log_interval: int, reset_num_timesteps: bool, progress_bar: bool
) -> dict[str, Any]:
    """SB3's ``locals`` at ``on_training_start`` (see :class:`SB3Hooks`)."""
    return {
        "self": agent,
        "total_timesteps": agent.target_timesteps,
        "log_interval": log_interval,
        "reset_num_timesteps": reset_num_timesteps,
        "progress_bar": progress_bar,
        "tb_log_name": agent.label or type(agent).__name__,
    }


def check_logger(logger: Any) -> Any:
    """``logger`` if it has SB3's ``record(key, value)`` and ``dump(step)``.

    Raises:
        ConfigError: It lacks them (one line).
    """
    if not (callable(getattr(logger, "record", None)) and callable(getattr(logger, "dump", None))):
        raise ConfigError(
            "logger: must have record(key, value) and dump(step), such as "
            "stable_baselines3.common.logger.configure(folder, ['csv']) "
            f"(got {type(logger).__name__})"
        )
    return logger
