"""The learner base class: the Stable-Baselines3-shaped API every learner of the package has.

:class:`BaseLearner` holds what does not depend on the algorithm: ``learn``'s argument checks,
the training log, the progress bar and the checkpoint schedule (:class:`TrainLoop`), the
env's wrappers (those that change the task's observations, rewards or actions are refused,
:mod:`~spt_dgpq.learner.common.envinfo`), the seeded first reset, ``predict``'s observation
checks, and the ``save`` / ``load`` / ``save_checkpoint`` / ``load_checkpoint`` entry points.
A learner subclasses it and supplies:

* ``__init__`` (which calls :meth:`BaseLearner._init_learner`),
* :meth:`~BaseLearner._run`: the training loop over ``total`` steps, calling the loop's
  :meth:`TrainLoop.episode_end` and :meth:`TrainLoop.step_done`;
* :meth:`~BaseLearner._predict`: greedy actions for a checked batch of observations;
* its save format: a module with ``write`` and ``read`` named by the class attribute
  ``save_format`` (or overrides of :meth:`~BaseLearner._write` and :meth:`~BaseLearner._read`);
  the container, identity and resumption records are in :mod:`spt_dgpq.learner.common.persist`;
* :meth:`~BaseLearner.resolved_settings` and :meth:`~BaseLearner.size_counters`;
* optionally :meth:`~BaseLearner._check_resources`: refuse a ``learn`` too large for the
  machine before it starts.

The class attributes :attr:`~BaseLearner.algo` (the registry key, e.g. ``"spt-cpace"``) and
:attr:`~BaseLearner.label` (its display name) name the learner in logs, figures and tables.

Stable-Baselines3 habits carry over (:mod:`~spt_dgpq.learner.common.sb3compat`): ``learn``
takes SB3 callbacks (``CheckpointCallback``, ``EvalCallback``, ``CallbackList``, ...) besides
plain functions, and a learner has SB3's ``num_timesteps``, ``get_env()``,
``get_vec_normalize_env()``, ``logger`` / ``set_logger()`` and ``dump_logs()``.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, Protocol, TypeVar

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, IntArray, as_real_array, integer, optional_integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.common.decisions import held_actions
from spt_dgpq.learner.common.envinfo import (
    check_reset_obs,
    check_wrappers,
    env_id_of,
    only_passive_wrappers,
)
from spt_dgpq.learner.common.logger import Logger
from spt_dgpq.learner.common.persist import CHECKPOINT_FILE, Resumption
from spt_dgpq.learner.common.sb3compat import MaybeCallback, SB3Habits, callback_hooks, learn_locals
from spt_dgpq.learner.common.stats import LearnerStats
from spt_dgpq.learner.common.trainloop import TrainLoop

__all__ = ["BaseLearner", "Callback", "SaveFormat", "TrainLoop"]

_L = TypeVar("_L", bound="BaseLearner")

#: ``callback(agent)``, called after every training step; returning ``False`` stops training.
#: (``learn`` also takes Stable-Baselines3 callbacks and lists, see
#: :func:`~spt_dgpq.learner.common.sb3compat.callback_hooks`.)
Callback = Callable[[Any], "bool | None"]


class SaveFormat(Protocol):
    """A learner's save format: a module with ``write`` and ``read`` (``dgpq/persist.py``)."""

    def write(self, agent: Any, path: str | os.PathLike[str], episode_started: bool | None) -> Path:
        """Write ``agent`` (with ``episode_started`` not ``None``: a checkpoint), atomically."""

    def read(
        self,
        cls: Any,
        path: str | os.PathLike[str],
        env: gym.Env[Any, Any] | None,
        allow_other_env: bool,
        checkpoint: bool,
    ) -> tuple[Any, Resumption | None]:
        """Load an agent of class ``cls`` (with ``checkpoint``: and its resumption state)."""


class BaseLearner(SB3Habits, ABC):
    """A learner of the package (see the module docstring for what a subclass supplies).

    Attributes:
        env: The env trained on (as given).
        env_id: Its registered id (``None`` for an env made without ``gym.make``).
        env_kwargs: Its ``gym.make`` keyword arguments.
        seed: Seeds the learner's generator and the env's first reset.
        rng: The learner's generator (all its randomness).
        num_timesteps: Steps trained so far.
        stats: The training counters (saved with the agent, logged).
        run_id: The run this agent belongs to (the pipeline sets it; saved with it).
        experiment: The pipeline's experiment record of the run (``None`` outside it).
        target_timesteps: Step count at which the current (or checkpointed) ``learn`` ends.
        checkpoint_every: Checkpoint interval of the current (or checkpointed) ``learn``.
    """

    #: The registry key (``ExperimentConfig.algo``, ``--algo``).
    algo: ClassVar[str] = ""
    #: The display name (progress bar, tables, figures).
    label: ClassVar[str] = ""
    #: The save format (``None``: the subclass overrides ``_write`` and ``_read``).
    save_format: ClassVar[SaveFormat | None] = None

    target_timesteps: int | None = None
    checkpoint_every: int | None = None

    env: gym.Env[Any, Any]
    obs_dim: int
    n_actions: int
    config: Any
    stats: LearnerStats

    def __init__(
        self, env: gym.Env[Any, Any] | str, seed: int | None = None, **kwargs: Any
    ) -> None:
        """Build the learner on ``env`` (a learner's ``__init__`` calls :meth:`_init_learner`).

        Args:
            env: A Gymnasium env or a registered id.
            seed: Seeds the learner's generator and the env's first reset.
            **kwargs: The learner's settings (its config fields, ``verbose``, ...).
        """
        raise NotImplementedError(f"{type(self).__name__} defines its own __init__")

    def _init_learner(
        self,
        env: gym.Env[Any, Any],
        step_env: gym.Env[Any, Any],
        seed: int | None,
        verbose: int,
        tensorboard_log: str | os.PathLike[str] | None,
    ) -> None:
        """Set the attributes every learner has (call from ``__init__``).

        Args:
            env: The env as given.
            step_env: The env stepped in training: ``env`` itself, or its unwrapped env when
                ``env`` has only Gymnasium's passive checkers (they cost time, change nothing).
            seed: See the class docstring.
            verbose: 0 silent, 1 prints a log row per ``log_interval``.
            tensorboard_log: Directory for TensorBoard scalars (needs ``tensorboardX``).
        """
        self.env = env
        self.env_id, self.env_kwargs = env_id_of(env)
        self.seed = optional_integer(seed, "seed", 0)
        self.verbose = int(verbose)
        self.tensorboard_log = tensorboard_log
        self.rng = np.random.default_rng(self.seed)
        self.num_timesteps = 0
        self.run_id: str | None = None
        self.experiment: dict[str, Any] | None = None
        self._step_env = step_env
        inner = step_env.unwrapped
        #: Wrappers stepped through whose reset observations are checked (envinfo).
        self._reset_checks: tuple[ReachAvoidEnv, tuple[str, ...]] | None = None
        if step_env is not inner and isinstance(inner, ReachAvoidEnv):
            unknown = check_wrappers(step_env, self.label or type(self).__name__)
            self._reset_checks = (inner, unknown) if unknown else None
        self._obs: FloatArray | None = None
        self._needs_reset = True
        self._episode_started = False

    @staticmethod
    def as_env(env: Any) -> gym.Env[Any, Any]:
        """``env`` itself, or ``gymnasium.make(env)`` of a registered id (one-line errors)."""
        if isinstance(env, str):
            try:
                env = gym.make(env)
            except gym.error.Error as exc:
                raise ConfigError(
                    f"env: cannot make {env!r} ({exc}); pass a registered id"
                ) from None
        if not isinstance(env, gym.Env):
            raise ConfigError(
                f"env: must be a gymnasium.Env or a registered id such as "
                f"'spt_dgpq/DCMotor-v0' (got {type(env).__name__})"
            )
        return env

    @classmethod
    def step_env_of(cls, env: gym.Env[Any, Any]) -> gym.Env[Any, Any]:
        """The env to step: unwrapped when ``env`` has only passive checker wrappers.

        Raises:
            ConfigError: A wrapper that changes the observations, rewards or actions of the
                reach-avoid env (:func:`~spt_dgpq.learner.common.envinfo.check_wrappers`).
        """
        if isinstance(env.unwrapped, ReachAvoidEnv):
            check_wrappers(env, cls.label or cls.__name__)
        return env.unwrapped if only_passive_wrappers(env) else env

    # ------------------------------------------------------------------ acting
    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[IntArray, IntArray | None]:
        """Greedy action(s) of the deployed policy (SB3's signature and return value).

        Works with SB3's ``evaluate_policy``; with a decision every ``k > 1`` steps
        (SPT-CPACE's ``decision_interval``) the returned ``state``, passed back, holds each
        decision's action for ``k`` steps (:mod:`~spt_dgpq.learner.common.decisions`).

        Args:
            observation: ``(obs_dim,)`` or a batch ``(n, obs_dim)``.
            state: ``None`` (decide now) or the state returned for the previous step.
            episode_start: Where true (one boolean, or ``(n,)``), an episode begins.
            deterministic: Ties go to the lowest action index; otherwise they are broken at
                random with the learner's generator.

        Returns:
            ``(actions, state)``: 0-d / ``(n,)`` actions; ``state`` ``None`` for ``k = 1``.

        Raises:
            ConfigError: Wrong shape or non-finite observation, or a malformed ``state``.
        """
        obs = as_real_array(observation, "observation")
        if obs.ndim not in (1, 2) or obs.shape[-1] != self.obs_dim:
            raise ConfigError(
                f"observation: expected shape ({self.obs_dim},) or (n, {self.obs_dim}), "
                f"got {obs.shape}"
            )
        if not np.all(np.isfinite(obs)):
            raise ConfigError("observation: contains NaN or inf")
        return self._deploy(obs, state, episode_start, deterministic)

    def _deploy(
        self, obs: FloatArray, state: Any, episode_start: Any, deterministic: bool
    ) -> tuple[IntArray, IntArray | None]:
        """:meth:`predict` for checked observations: each decision held via ``state``."""
        k = self.decision_interval
        if k == 1:
            return self._predict(obs, deterministic), None
        decide = lambda rows: self._predict(rows, deterministic)  # noqa: E731
        return held_actions(decide, obs, state, episode_start, k, self.n_actions)

    @property
    def decision_interval(self) -> int:
        """Environment steps per decision (1: a decision at every step)."""
        return 1

    @abstractmethod
    def _predict(self, obs: FloatArray, deterministic: bool) -> IntArray:
        """Actions for checked finite observations: 0-d for ``(obs_dim,)``, ``(n,)`` for a batch."""

    # ------------------------------------------------------------------ learning
    def learn(
        self: _L,
        total_timesteps: int,
        callback: MaybeCallback = None,
        progress_bar: bool = False,
        log_dir: str | os.PathLike[str] | None = None,
        log_interval: int = 1000,
        reset_num_timesteps: bool = True,
        checkpoint_every: int | None = None,
        checkpoint_path: str | os.PathLike[str] | None = None,
    ) -> _L:
        """Train for ``total_timesteps`` environment steps.

        Checkpoints are taken at episode boundaries: once ``checkpoint_every`` steps have
        passed since the last one, the checkpoint is written (atomically) when the current
        episode ends, before the next reset. It holds the full learner state and the
        environment's ``np_random`` state, so no mid-episode environment state is needed:
        :meth:`load_checkpoint` followed by ``learn(agent.target_timesteps -
        agent.num_timesteps, reset_num_timesteps=False)`` continues exactly as the
        uninterrupted run would have. Wrappers that keep state across episodes (other than
        Gymnasium's passive checkers) are not captured.

        Args:
            total_timesteps: Number of environment steps.
            callback: A function called as ``callback(agent)`` after every step (returning
                ``False`` stops training); with stable-baselines3 installed also an SB3
                ``BaseCallback`` (``CheckpointCallback``, ``EvalCallback``, ``CallbackList``,
                ...), run with SB3's lifecycle (``init_callback``, ``on_training_start``,
                per step ``update_locals`` + ``on_step``, whose false return value stops
                training; an episode is a rollout; ``on_training_end``), or a list of
                functions and SB3 callbacks (SB3's ``CallbackList``). See
                :mod:`~spt_dgpq.learner.common.sb3compat`.
            progress_bar: Show a tqdm progress bar.
            log_dir: Write ``progress.csv`` (one row whenever the step counter is a multiple
                of ``log_interval``, plus a final row) here; with
                ``reset_num_timesteps=False`` rows are appended to an existing file.
            log_interval: Steps between log rows.
            reset_num_timesteps: Start the step counter at 0 (``False`` continues it). A
                warm start, ``Learner.load(path).learn(n, reset_num_timesteps=False)``,
                continues the saved learner for ``n`` more steps; a model file holds no
                environment state, so it begins a fresh episode (reseeded with the agent's
                seed). For the uninterrupted run, continue a checkpoint.
            checkpoint_every: Take a checkpoint at the first episode end after this many steps
                (``None``: no checkpoints).
            checkpoint_path: The checkpoint file (overwritten each time); default
                ``log_dir/checkpoint.zip``.

        Returns:
            ``self``.

        Raises:
            ConfigError: Invalid arguments (named; an SB3 callback without stable-baselines3
                installed names ``pip install 'spt-dgpq[peers]'``), or a run whose buffers
                would exceed the machine's memory.
        """
        total = integer(total_timesteps, "total_timesteps", 0)
        hooks = callback_hooks(callback)
        log_every = integer(log_interval, "log_interval", 1)
        every = optional_integer(checkpoint_every, "checkpoint_every", 1)
        ckpt: Path | None = None
        if every is not None:
            if checkpoint_path is None and log_dir is None:
                raise ConfigError(
                    "checkpoint_path: needed with checkpoint_every (or pass log_dir to use "
                    "log_dir/checkpoint.zip)"
                )
            ckpt = Path(checkpoint_path or Path(log_dir or ".") / CHECKPOINT_FILE)
        elif checkpoint_path is not None:
            raise ConfigError("checkpoint_path: given without checkpoint_every; pass both")
        self._check_resources(total)
        if reset_num_timesteps:
            self.num_timesteps = 0
        self.target_timesteps = self.num_timesteps + total
        self.checkpoint_every = every
        logger = Logger(log_dir, self.tensorboard_log, self.verbose, append=not reset_num_timesteps)
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm  # imported on demand: it is slow to import

            bar = tqdm(total=total, unit="step", desc=self.label or type(self).__name__)
        loop = TrainLoop(self, total, hooks, logger, bar, log_every, ckpt, every)
        self._bind_logger(logger)  # callbacks' records go to this call's TensorBoard / stdout
        try:
            loop.start(learn_locals(self, log_every, reset_num_timesteps, progress_bar))
            self._run(total, loop)
            if loop.hooks is not None:
                loop.hooks.training_end()
        finally:
            self._bind_logger(None)
            if bar is not None:
                bar.close()
            logger.close()
        return self

    def _check_resources(self, total: int) -> None:  # a hook: no limit by default
        """Hook: refuse a ``learn`` of ``total`` steps that cannot fit (one-line ConfigError)."""

    @abstractmethod
    def _run(self, total: int, loop: TrainLoop) -> None:
        """Train for ``total`` steps; call ``loop.episode_end()`` and ``loop.step_done(k)``."""

    def _reset_env(self) -> FloatArray:
        """Reset the training env (seeded with :attr:`seed` the first time); the observation."""
        if not self._episode_started and self.seed is not None:
            obs, _ = self._step_env.reset(seed=self.seed)
        else:
            obs, _ = self._step_env.reset()
        self._episode_started = True
        if self._reset_checks is not None:
            inner, wrappers = self._reset_checks
            check_reset_obs(inner, obs, wrappers, self.label or type(self).__name__)
        self._on_reset()
        return np.asarray(obs, dtype=np.float64)

    def _on_reset(self) -> None:  # a hook: nothing to clear unless overridden
        """Hook: per-episode state to clear at a reset."""

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Save to a zip of ``metadata.json`` + ``arrays.npz`` (no pickle), atomically.

        The file carries the run's identity (:attr:`run_id`, env id, seed, resolved config);
        what would be written is loaded back first, and nothing is written if that fails.

        Args:
            path: Target file; ``.zip`` is appended if missing (an existing directory is an
                error).

        Returns:
            The written path.

        Raises:
            ConfigError: ``path`` is a directory or cannot be written.
            SaveFileError: The state would not load back (nothing written).
        """
        return self._write(path, None)

    def save_checkpoint(self, path: str | os.PathLike[str]) -> Path:
        """Write a resumable checkpoint (a :meth:`save` file plus the resumption state).

        Only valid at an episode boundary (as :meth:`learn` calls it): besides the learner
        state it records the environment's ``np_random`` bit-generator state, the step target
        of the current :meth:`learn` call and the checkpoint interval. The file is also a
        valid model for :meth:`load`.

        Args:
            path: Target file; ``.zip`` is appended if missing.

        Returns:
            The written path.
        """
        return self._write(path, self._episode_started)

    def _write(self, path: str | os.PathLike[str], episode_started: bool | None) -> Path:
        """Write the save file; with ``episode_started`` not ``None``, a checkpoint."""
        if self.save_format is None:
            raise NotImplementedError(f"{type(self).__name__}: set save_format or override _write")
        return self.save_format.write(self, path, episode_started)

    @classmethod
    def load(
        cls: type[_L],
        path: str | os.PathLike[str],
        env: gym.Env[Any, Any] | None = None,
        *,
        allow_other_env: bool = False,
    ) -> _L:
        """Load a saved agent.

        Args:
            path: A file written by :meth:`save`.
            env: The env to attach; ``None`` re-makes it from the saved env id and kwargs,
                which must be registered with Gymnasium (an unregistered or ``module:Env``
                id is refused: nothing named by the file is imported).
            allow_other_env: Attach ``env`` even if its id (or, for envs without an id, its
                task and actions) differs from the one the agent was saved for. Sizes must
                still match.

        Raises:
            SaveFileError: Missing, corrupt, oversized, foreign or newer-format file, another
                learner's file, an unregistered saved env id (without ``env``), or another
                env (without ``allow_other_env``).
        """
        agent, _ = cls._read(path, env, allow_other_env, checkpoint=False)
        return agent

    @classmethod
    def load_checkpoint(
        cls: type[_L], path: str | os.PathLike[str], env: gym.Env[Any, Any] | None = None
    ) -> _L:
        """Load a checkpoint written by :meth:`save_checkpoint` (e.g. by ``learn``).

        Restores the learner and the environment's ``np_random`` state; the next
        :meth:`learn` call starts a fresh episode. Continue the interrupted run with
        ``agent.learn(agent.target_timesteps - agent.num_timesteps,
        reset_num_timesteps=False, checkpoint_every=agent.checkpoint_every, ...)``.

        Args:
            path: The checkpoint file.
            env: The env to attach (must be the one the checkpoint was taken on); ``None``
                re-makes it from the saved env id and kwargs.

        Raises:
            SaveFileError: As :meth:`load`, a plain model file (no checkpoint state), or an
                env that differs from the checkpoint's.
        """
        agent, resume = cls._read(path, env, False, checkpoint=True)
        assert resume is not None
        agent.env.unwrapped.np_random = resume.env_rng
        agent.target_timesteps = resume.target_timesteps
        agent.checkpoint_every = resume.checkpoint_every
        agent._episode_started = resume.episode_started
        agent._needs_reset = True
        agent._obs = None
        return agent

    @classmethod
    def _read(
        cls: type[_L],
        path: str | os.PathLike[str],
        env: gym.Env[Any, Any] | None,
        allow_other_env: bool,
        checkpoint: bool,
    ) -> tuple[_L, Resumption | None]:
        """Read a save file (with ``checkpoint``: a checkpoint, and its resumption state)."""
        if cls.save_format is None:
            raise NotImplementedError(f"{cls.__name__}: set save_format or override _read")
        agent, resume = cls.save_format.read(cls, path, env, allow_other_env, checkpoint)
        assert isinstance(agent, cls)
        return agent, resume

    # ------------------------------------------------------------------ info
    @abstractmethod
    def resolved_settings(self) -> dict[str, Any]:
        """Values derived at construction or in training, JSON-friendly."""

    @abstractmethod
    def size_counters(self) -> dict[str, int]:
        """The learner's size counters for a run's ``metrics.json`` (e.g. stored samples)."""

    def get_stats(self) -> dict[str, float | int]:
        """Current training statistics (the same keys as ``progress.csv``)."""
        return self.stats.as_row(self._log_sizes())

    def _log_sizes(self) -> dict[str, float | int]:
        """The learner's size columns of a log row (``train/...``, before the counters)."""
        return {}
