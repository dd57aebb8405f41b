"""The bookkeeping of one ``learn`` call: progress bar, log rows, callbacks, checkpoints.

A learner's ``_run`` (:class:`~spt_dgpq.learner.common.base.BaseLearner`) calls
:meth:`TrainLoop.episode_end` at every episode end (before the reset) and
:meth:`TrainLoop.step_done` after every environment step, and stops when the latter says so.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from spt_dgpq._numba import compile_seconds
from spt_dgpq.learner.common.logger import Logger
from spt_dgpq.learner.common.sb3compat import MaybeCallback, callback_hooks

__all__ = ["TrainLoop"]

#: Steps between progress-bar updates.
_BAR_CHUNK = 500


class TrainLoop:
    """The bookkeeping of one ``BaseLearner.learn`` call, used by the learner's ``_run``.

    Args:
        agent: The learner being trained.
        total: Steps of this call.
        callback: See ``BaseLearner.learn`` (or its resolved
            :class:`~spt_dgpq.learner.common.sb3compat.CallbackHooks`).
        logger: The training log.
        bar: A tqdm bar, or ``None``.
        log_interval: Steps between log rows.
        ckpt_path: The checkpoint file (``None``: no checkpoints).
        ckpt_every: The checkpoint interval in steps (``None``: no checkpoints).
    """

    def __init__(
        self,
        agent: Any,  # the BaseLearner being trained (not imported: base imports this module)
        total: int,
        callback: MaybeCallback,
        logger: Logger,
        bar: Any,
        log_interval: int,
        ckpt_path: Path | None,
        ckpt_every: int | None,
    ) -> None:
        self.agent = agent
        self.total = total
        self.callback = callback
        self.hooks = callback_hooks(callback)
        self.logger = logger
        #: The user's SB3-style logger (``BaseLearner.set_logger``) that gets the rows too.
        self.user_logger = agent._user_logger()
        self.bar = bar
        self.log_interval = log_interval
        self.ckpt_path = ckpt_path
        self.ckpt_every = ckpt_every
        self.next_ckpt = None if ckpt_every is None else agent.num_timesteps + ckpt_every
        self._start = time.perf_counter()
        self._compile_start = compile_seconds()
        self._wall0 = agent.stats.wall_time
        self._compile0 = agent.stats.compile_time
        self._episode_done = False
        self._stopped = False

    def _clock(self) -> None:
        """Update the agent's training wall time, compilation time kept apart."""
        compiling = compile_seconds() - self._compile_start
        stats = self.agent.stats
        stats.compile_time = self._compile0 + compiling
        stats.wall_time = self._wall0 + max(time.perf_counter() - self._start - compiling, 0.0)

    def checkpoint_due(self) -> bool:
        """Whether the episode that just ended is where the next checkpoint is taken."""
        return (
            self.next_ckpt is not None
            and self.ckpt_path is not None
            and self.agent.num_timesteps >= self.next_ckpt
        )

    def start(self, locals_: dict[str, Any]) -> None:
        """Start the callbacks (``learn`` calls it before ``_run``; ``locals_``: SB3's locals)."""
        if self.hooks is not None:
            self.hooks.training_start(self.agent, locals_)

    def episode_end(self) -> None:
        """Take the checkpoint if one is due (call at an episode end, before the reset)."""
        self._episode_done = True
        if self.checkpoint_due():
            assert self.ckpt_path is not None and self.ckpt_every is not None
            self._clock()
            self.agent.save_checkpoint(self.ckpt_path)
            self.next_ckpt = self.agent.num_timesteps + self.ckpt_every

    def step_done(self, done_steps: int) -> bool:
        """Progress bar, log row and callback after a step; ``False``: stop training.

        The log row goes to ``progress.csv`` (and TensorBoard, stdout) and, when the learner
        has a user logger (``BaseLearner.set_logger``), to it as well:
        ``logger.record(key, value)`` per column, then ``logger.dump(step=num_timesteps)``.
        """
        if self.bar is not None and done_steps % _BAR_CHUNK == 0:
            self.bar.update(_BAR_CHUNK)
        agent = self.agent
        if agent.num_timesteps % self.log_interval == 0 or done_steps == self.total:
            self._clock()
            row = agent.get_stats()
            self.logger.write(row)
            if self.user_logger is not None:
                for key, value in row.items():
                    self.user_logger.record(key, value)
                self.user_logger.dump(step=agent.num_timesteps)
        if self.hooks is None:
            return True
        ended, self._episode_done = self._episode_done, False
        if self.hooks.step(agent, done_steps, self.total, ended):
            return True
        self._stopped = True
        return False

    def finish(self, done_steps: int) -> None:
        """Final wall-clock time and progress-bar update (call when ``_run`` ends)."""
        self._clock()
        if self.bar is not None:
            self.bar.update(done_steps % _BAR_CHUNK)
        if self.hooks is not None:
            self.hooks.finish(self._stopped)
