"""SPT-DGPQ: Delayed GP Q-learning (Grande et al. 2014) with the PAC time-optimal reward.

Algorithm 1 of the paper on top of DGPQ's Algorithm 1, per environment step:

1. act greedily on the optimistic Lipschitz table ``Q_hat`` (random tie-breaking);
2. target ``q_t = r_t + gamma * max_a Q_hat(s_{t+1})`` (``q_t = r_t`` on ``terminated``;
   truncation at ``T`` bootstraps);
3. if the latent variance of ``GP_{a_t}`` at ``s_t`` exceeds ``sigma_tol**2``, update the GP
   with ``q_t``; if that update makes the variance cross the threshold (``sigma_1^2 >
   sigma_tol^2 >= sigma_2^2``, an *attempted update*) and ``Q_hat(s_t, a_t) - mean > 2 eps1``,
   insert ``mean + eps1`` into the table and reset **every** action's GP with the new table as
   prior mean.

When an episode reaches the target, the discounted return of each of its steps is added to a
Lipschitz *lower* envelope (:class:`~spt_dgpq.learner.qtable.LipschitzLowerTable`); with
``deploy="lower"`` (default) :meth:`SPTDGPQ.predict` is greedy on that envelope near
demonstrations and on ``Q_hat`` elsewhere; ``deploy="optimistic"`` is greedy on ``Q_hat`` (the
paper's output). Training is the same either way.

The GPs regress residuals ``q_t - Q_hat_a(s_t)`` with a zero prior and the table value is
added back (the paper's "in practice" implementation of ``GP.init(mu = Q_hat_a)``); since the
table only changes at a reset, residuals never need recomputing.

Value scale: rewards are divided by ``reward_scale`` (``r_max`` for the SPT reward), so values
live in ``[-gamma^T-ish, 1]`` whatever ``r_max`` is; a positive scaling does not change the
greedy policy, and it makes ``epsilon``, ``lipschitz`` and the GP hyperparameters scale-free.
State scale: observations are mapped to features ``(obs - obs_offset) * obs_scale`` before the
GP and the table see them (``lipschitz`` and ``length_scale`` are in feature units).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, IntArray, as_real_array, integer, optional_integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner._envinfo import env_id_of, only_passive_wrappers, tie_gamma
from spt_dgpq.learner.config import (
    BENCHMARK_DEFAULTS,
    DGPQConfig,
    benchmark_defaults,
    default_obs_scale,
)
from spt_dgpq.learner.gp import RBFKernel, SparseOnlineGP
from spt_dgpq.learner.persist import (
    CHECKPOINT_FILE,
    Logger,
    TrainingStats,
    load_agent,
    load_agent_checkpoint,
    save_agent,
    save_agent_checkpoint,
)
from spt_dgpq.learner.qtable import LipschitzLowerTable, LipschitzQTable
from spt_dgpq.rewards import SPTReward

__all__ = [
    "BENCHMARK_DEFAULTS",
    "CHECKPOINT_FILE",
    "SPTDGPQ",
    "DGPQConfig",
    "TrainingStats",
    "default_obs_scale",
]

Callback = Callable[["SPTDGPQ"], bool | None]


class SPTDGPQ:
    """The SPT-DGPQ learner with a Stable-Baselines3-shaped API.

    Args:
        env: A Gymnasium env with ``Discrete`` actions and a ``Box`` observation (normally a
            :class:`~spt_dgpq.envs.ReachAvoidEnv`, possibly wrapped), or a registered id.
        gamma, epsilon, sigma_tol, lipschitz, ...: See :class:`DGPQConfig`. Arguments left
            ``None`` take the registered per-benchmark default (``BENCHMARK_DEFAULTS``) and
            then the :class:`DGPQConfig` default.
        kernel: An :class:`~spt_dgpq.learner.gp.RBFKernel` (overrides ``length_scale`` and
            ``amplitude``).
        config: A full :class:`DGPQConfig` (keyword arguments override its fields).
        seed: Seeds the learner's generator (tie-breaking) and the env's first reset.
        verbose: 0 silent, 1 prints a line per ``log_interval``.
        tensorboard_log: Directory for TensorBoard scalars (needs ``tensorboardX``).
    """

    def __init__(
        self,
        env: gym.Env[Any, Any] | str,
        gamma: float | None = None,
        epsilon: float | None = None,
        sigma_tol: float | None = None,
        lipschitz: float | None = None,
        kernel: RBFKernel | None = None,
        budget: int | None = None,
        seed: int | None = None,
        config: DGPQConfig | None = None,
        verbose: int = 0,
        tensorboard_log: str | os.PathLike[str] | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(env, str):
            env = gym.make(env)
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise ConfigError(
                f"env: SPT-DGPQ needs a Discrete action space (got {env.action_space}); "
                "use a ReachAvoidEnv with a discrete action set"
            )
        if (
            not isinstance(env.observation_space, gym.spaces.Box)
            or len(env.observation_space.shape) != 1
        ):
            raise ConfigError("env: SPT-DGPQ needs a 1-D Box observation space")
        self.env = env
        self.env_id, self.env_kwargs = env_id_of(env)
        base = dict(benchmark_defaults(env, self.env_id))
        cfg = asdict(config) if config is not None else {}
        if config is None:
            cfg.update(base)
        explicit = {
            "gamma": gamma,
            "epsilon": epsilon,
            "sigma_tol": sigma_tol,
            "lipschitz": lipschitz,
            "budget": budget,
        }
        cfg.update({k: v for k, v in explicit.items() if v is not None})
        if kernel is not None:
            cfg["length_scale"] = kernel.length_scale
            cfg["amplitude"] = kernel.amplitude
        cfg.update(kwargs)
        tie_gamma(cfg, env, config is not None or gamma is not None or "gamma" in kwargs)
        self.config = DGPQConfig.from_dict(cfg)
        self.seed = seed
        self.verbose = int(verbose)
        self.tensorboard_log = tensorboard_log
        self._setup()
        #: The run this agent belongs to (saved with it, kept by checkpoints; persist.py);
        #: the pipeline sets it, ``None`` for an agent used on its own.
        self.run_id: str | None = None
        #: The pipeline's experiment record of the run (``None`` outside the pipeline).
        self.experiment: dict[str, Any] | None = None

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        cfg = self.config
        env = self.env
        space = env.action_space
        assert isinstance(space, gym.spaces.Discrete)
        self.n_actions = int(space.n)
        self.obs_dim = int(env.observation_space.shape[0])  # type: ignore[index]
        inner = env.unwrapped
        self._ra_env: ReachAvoidEnv | None = inner if isinstance(inner, ReachAvoidEnv) else None
        self.obs_scale, self.obs_offset = self._feature_scales()
        reward_fn = self._ra_env.reward_fn if self._ra_env is not None else None
        is_spt = isinstance(reward_fn, SPTReward)
        self.reward_scale, self.v_max = self._value_scales(reward_fn)
        self.eps1 = cfg.eps1
        self.var_tol = cfg.sigma_tol**2
        self.kernel = RBFKernel(cfg.length_scale, cfg.amplitude)
        self.table = LipschitzQTable(
            self.n_actions, self.obs_dim, cfg.lipschitz, self.v_max, metric=cfg.metric
        )
        self.lower = LipschitzLowerTable(
            self.n_actions, self.obs_dim, cfg.lipschitz_lower_resolved, metric=cfg.metric
        )
        self._episode: list[tuple[FloatArray, int, float]] = []
        if cfg.lower_floor is not None:
            self.lower_floor = float(cfg.lower_floor)
        else:
            self.lower_floor = -1.0 if is_spt else -math.inf
        self.gps = [
            SparseOnlineGP(
                self.obs_dim,
                self.kernel,
                noise_var=cfg.noise_var,
                budget=cfg.budget,
                novelty_tol=cfg.novelty_tol,
            )
            for _ in range(self.n_actions)
        ]
        self.rng = np.random.default_rng(self.seed)
        self.stats = TrainingStats()
        self.num_timesteps = 0
        self._obs: FloatArray | None = None
        self._needs_reset = True
        self._episode_started = False
        # fast path: skip the checker/order wrappers of gym.make (they only validate)
        self._step_env: gym.Env[Any, Any] = self.env
        if self._ra_env is not None and only_passive_wrappers(self.env):
            self._step_env = self._ra_env

    def _feature_scales(self) -> tuple[FloatArray, FloatArray]:
        """``(obs_scale, obs_offset)``: the task's defaults overridden by the config."""
        cfg = self.config
        scale = np.ones(self.obs_dim)
        offset = np.zeros(self.obs_dim)
        if self._ra_env is not None:
            scale, offset = default_obs_scale(self._ra_env)
        n_state = self._ra_env.task.dim if self._ra_env is not None else self.obs_dim
        if cfg.state_scale is not None:
            if len(cfg.state_scale) != n_state:
                raise ConfigError(
                    f"state_scale: needs {n_state} components to match the state "
                    f"(got {len(cfg.state_scale)})"
                )
            scale[:n_state] = cfg.state_scale
        if cfg.extra_scale is not None:
            scale[n_state:] = cfg.extra_scale
        if cfg.obs_scale is not None:
            scale = np.asarray(cfg.obs_scale, dtype=np.float64)
        if cfg.obs_offset is not None:
            offset = np.asarray(cfg.obs_offset, dtype=np.float64)
        for name, vec in (("obs_scale", scale), ("obs_offset", offset)):
            if vec.shape != (self.obs_dim,):
                raise ConfigError(
                    f"{name}: needs {self.obs_dim} components to match the observation "
                    f"(got {vec.shape[0]})"
                )
        return scale, offset

    def _value_scales(self, reward_fn: object) -> tuple[float, float]:
        """``(reward_scale, v_max)``: derived from the reward unless the config sets them."""
        cfg = self.config
        is_spt = isinstance(reward_fn, SPTReward)
        if cfg.reward_scale is not None:
            reward_scale = float(cfg.reward_scale)
        elif isinstance(reward_fn, SPTReward):
            reward_scale = float(reward_fn.r_max)
        elif self._ra_env is not None:
            reward_scale = float(self._ra_env.task.distance_bound)
        else:
            reward_scale = 1.0
        if cfg.v_max is not None:
            v_max = float(cfg.v_max)
        elif is_spt:
            v_max = 1.0
        else:
            upper = getattr(reward_fn, "upper_bound", None)
            r_up = float(upper()) / reward_scale if callable(upper) else 1.0
            v_max = max(r_up, 0.0) / (1.0 - cfg.gamma) if r_up > 0 else 0.0
        return reward_scale, v_max

    # ------------------------------------------------------------------ features
    def features(self, obs: ArrayLike) -> FloatArray:
        """Map observations ``(obs_dim,)`` or ``(n, obs_dim)`` to learner features."""
        arr = np.asarray(obs, dtype=np.float64)
        out: FloatArray = (arr - self.obs_offset) * self.obs_scale
        return out

    def q_values(self, obs: ArrayLike) -> FloatArray:
        """Optimistic table values ``(n_actions,)`` or ``(n, n_actions)``, normalised units."""
        f = self.features(obs)
        if f.ndim == 1:
            return self.table.values(f)
        return self.table.values_batch(f)

    def lower_values(self, obs: ArrayLike) -> FloatArray:
        """Lower-envelope values ``(n_actions,)`` or ``(n, n_actions)`` (``-inf``: no data)."""
        f = self.features(obs)
        if f.ndim == 1:
            return self.lower.values(f)
        return self.lower.values_batch(f)

    def policy_values(self, obs: ArrayLike) -> FloatArray:
        """The values :meth:`predict` is greedy on, ``(n_actions,)`` or ``(n, n_actions)``.

        With ``deploy="lower"``: the lower envelope where its best value exceeds
        ``lower_floor`` (a demonstrated reach nearby), else the optimistic table (per
        observation); with ``deploy="optimistic"``: :meth:`q_values`.
        """
        q = self.q_values(obs)
        if self.config.deploy != "lower":
            return q
        lo = self.lower_values(obs)
        known = lo.max(axis=-1, keepdims=True) > self.lower_floor
        out: FloatArray = np.where(known, lo, q)
        return out

    # ------------------------------------------------------------------ acting
    def _greedy(self, q: FloatArray, rng: np.random.Generator | None) -> int:
        best = q.max()
        ties = np.flatnonzero(q >= best)
        if ties.shape[0] == 1 or rng is None:
            return int(ties[0])
        return int(ties[rng.integers(ties.shape[0])])

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[IntArray, None]:
        """Greedy action(s) on :meth:`policy_values`.

        The signature is SB3's, so this works with SB3's ``evaluate_policy``.

        Args:
            observation: ``(obs_dim,)`` or a batch ``(n, obs_dim)``.
            state: Ignored (no recurrent state).
            episode_start: Ignored.
            deterministic: Ties go to the lowest action index; otherwise they are broken at
                random with the learner's generator.

        Returns:
            ``(actions, None)``: a 0-d array for one observation, ``(n,)`` for a batch.
        """
        obs = as_real_array(observation, "observation")
        if obs.ndim not in (1, 2) or obs.shape[-1] != self.obs_dim:
            raise ConfigError(
                f"observation: expected shape ({self.obs_dim},) or (n, {self.obs_dim}), "
                f"got {obs.shape}"
            )
        if not np.all(np.isfinite(obs)):
            raise ConfigError("observation: contains NaN or inf")
        rng = None if deterministic else self.rng
        if obs.ndim == 1:
            return np.array(self._greedy(self.policy_values(obs), rng), dtype=np.int64), None
        q = self.policy_values(obs)
        return np.array([self._greedy(row, rng) for row in q], dtype=np.int64), None

    # ------------------------------------------------------------------ learning
    #: Step count at which the current (or checkpointed) :meth:`learn` call ends.
    target_timesteps: int | None = None
    #: Checkpoint interval of the current (or checkpointed) :meth:`learn` call.
    checkpoint_every: int | None = None

    def learn(
        self,
        total_timesteps: int,
        callback: Callback | None = None,
        progress_bar: bool = False,
        log_dir: str | os.PathLike[str] | None = None,
        log_interval: int = 1000,
        reset_num_timesteps: bool = True,
        checkpoint_every: int | None = None,
        checkpoint_path: str | os.PathLike[str] | None = None,
    ) -> SPTDGPQ:
        """Run DGPQ for ``total_timesteps`` environment steps.

        Checkpoints are taken at episode boundaries: once ``checkpoint_every`` steps have
        passed since the last one, the checkpoint is written (atomically) when the current
        episode ends, before the next reset. It holds the full learner state (table, GPs,
        tie-breaking generator, counters, statistics) and the environment's ``np_random``
        state, so no mid-episode environment state is needed: :meth:`load_checkpoint`
        followed by ``learn(agent.target_timesteps - agent.num_timesteps,
        reset_num_timesteps=False)`` continues exactly as the uninterrupted run would have
        (same actions, same final table and GPs). Wrappers that keep state across episodes
        (other than Gymnasium's passive checkers) are not captured.

        Args:
            total_timesteps: Number of environment steps (``m`` of Algorithm 1).
            callback: Called as ``callback(agent)`` after every step; returning ``False``
                stops training.
            progress_bar: Show a tqdm progress bar.
            log_dir: Write ``progress.csv`` (one row whenever the step counter is a multiple
                of ``log_interval``, plus a final row) here; with
                ``reset_num_timesteps=False`` rows are appended to an existing file.
            log_interval: Steps between log rows.
            reset_num_timesteps: Start the step counter at 0 (``False`` continues). A warm
                start, ``SPTDGPQ.load(path).learn(n, reset_num_timesteps=False)``, continues
                the saved learner (table, GPs, lower envelope, generator, counters) for ``n``
                more steps; a model file holds no environment state, so it begins a fresh
                episode (reseeded with the agent's seed) and is not the uninterrupted run. For
                that, continue a checkpoint with :meth:`load_checkpoint` (see above).
            checkpoint_every: Take a checkpoint at the first episode end after this many steps
                (``None``: no checkpoints).
            checkpoint_path: The checkpoint file (overwritten each time); default
                ``log_dir/checkpoint.zip``.

        Returns:
            ``self``.

        Raises:
            ConfigError: Invalid arguments (named).
        """
        total = integer(total_timesteps, "total_timesteps", 0)
        log_every = integer(log_interval, "log_interval", 1)
        ckpt_every = optional_integer(checkpoint_every, "checkpoint_every", 1)
        ckpt_path: Path | None = None
        if ckpt_every is not None:
            if checkpoint_path is None and log_dir is None:
                raise ConfigError(
                    "checkpoint_path: needed with checkpoint_every (or pass log_dir to use "
                    "log_dir/checkpoint.zip)"
                )
            ckpt_path = Path(checkpoint_path or Path(log_dir or ".") / CHECKPOINT_FILE)
        elif checkpoint_path is not None:
            raise ConfigError("checkpoint_path: given without checkpoint_every; pass both")
        if reset_num_timesteps:
            self.num_timesteps = 0
        self.target_timesteps = self.num_timesteps + total
        self.checkpoint_every = ckpt_every
        logger = Logger(log_dir, self.tensorboard_log, self.verbose, append=not reset_num_timesteps)
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm  # imported on demand: it is slow to import

            bar = tqdm(total=total, unit="step", desc="SPT-DGPQ")
        try:
            self._run(total, callback, logger, bar, log_every, ckpt_path, ckpt_every)
        finally:
            if bar is not None:
                bar.close()
            logger.close()
        return self

    def _reset_env(self) -> FloatArray:
        if not self._episode_started and self.seed is not None:
            obs, _ = self._step_env.reset(seed=self.seed)
        else:
            obs, _ = self._step_env.reset()
        self._episode_started = True
        return np.asarray(obs, dtype=np.float64)

    def _run(
        self,
        total: int,
        callback: Callback | None,
        logger: Logger,
        bar: Any,
        log_interval: int,
        ckpt_path: Path | None = None,
        ckpt_every: int | None = None,
    ) -> None:
        env = self._step_env
        table = self.table
        gps = self.gps
        gamma = self.config.gamma
        var_tol = self.var_tol
        eps1 = self.eps1
        two_eps1 = 2.0 * eps1
        r_scale = 1.0 / self.reward_scale
        scale, offset = self.obs_scale, self.obs_offset
        rng = self.rng
        stats = self.stats
        start = time.perf_counter()
        wall0 = stats.wall_time
        next_ckpt = None if ckpt_every is None else self.num_timesteps + ckpt_every
        if self._needs_reset or self._obs is None:
            self._obs = self._reset_env()
            self._needs_reset = False
            self._episode.clear()
        f = (self._obs - offset) * scale
        values = table.values_unchecked
        insert = table.update_unchecked
        cone = table.cone
        printed = self.config.algorithm == "printed"  # the SPT paper's Algorithm 1 as printed
        same_action = printed or self.config.bootstrap == "same"
        margin = self.config.epsilon if printed else two_eps1
        bonus = 0.5 * self.config.epsilon if printed else eps1
        episode = self._episode
        q = values(f)
        done_steps = 0
        while done_steps < total:
            best = q.max()
            ties = np.flatnonzero(q >= best)
            a = int(ties[0]) if ties.shape[0] == 1 else int(ties[rng.integers(ties.shape[0])])
            obs2, reward, terminated, truncated, info = env.step(a)
            o2 = np.asarray(obs2, dtype=np.float64)
            f2 = (o2 - offset) * scale
            r = float(reward) * r_scale
            episode.append((f, a, r))
            if terminated:
                target = r
                q2 = None
            else:
                q2 = values(f2)
                target = r + gamma * float(q2[a] if same_action else q2.max())
            gp = gps[a]
            var1 = gp._variance(f)
            if var1 > var_tol:
                qa = float(q[a])
                gp._update(f, target - qa)
                stats.gp_updates += 1
                resid, var2 = gp._predict_point(f)
                if var2 <= var_tol:
                    stats.attempted_updates += 1
                    if -resid > margin:
                        mu_new = qa + resid + bonus
                        if insert(f, f, a, mu_new) and q2 is not None:
                            # only Q_a changed, by the new cone: no second table pass
                            q2[a] = min(q2[a], cone(f, f2, mu_new))
                        for g in (gp,) if printed else gps:
                            g.reset()
                        stats.successful_updates += 1
                        stats.resets += 1
            done_steps += 1
            self.num_timesteps += 1
            stats.timesteps += 1
            if terminated or truncated:
                self._end_episode(terminated, info)
                if (
                    next_ckpt is not None
                    and ckpt_every is not None
                    and ckpt_path is not None
                    and self.num_timesteps >= next_ckpt
                ):
                    stats.wall_time = wall0 + time.perf_counter() - start
                    self.save_checkpoint(ckpt_path)
                    next_ckpt = self.num_timesteps + ckpt_every
                obs_next = self._reset_env()
                f = (obs_next - offset) * scale
                q = values(f)
                self._obs = obs_next
            else:
                f = f2
                q = q2 if q2 is not None else values(f2)
                self._obs = o2
            if bar is not None and done_steps % 500 == 0:
                bar.update(500)
            if self.num_timesteps % log_interval == 0 or done_steps == total:
                stats.wall_time = wall0 + time.perf_counter() - start
                logger.write(stats.as_row(self))
            if callback is not None and callback(self) is False:
                break
        stats.wall_time = wall0 + time.perf_counter() - start
        if bar is not None:
            bar.update(done_steps % 500)

    def _end_episode(self, terminated: bool, info: dict[str, Any]) -> None:
        """Episode-end bookkeeping of :meth:`_run`: the counters and the lower envelope.

        After a demonstrated reach (``terminated`` with success) the exact discounted return
        of every step of the episode is added to the lower envelope.
        """
        stats = self.stats
        episode = self._episode
        stats.episodes += 1
        if terminated and info.get("is_success"):  # a demonstrated reach: exact returns
            gamma = self.config.gamma
            lower_insert = self.lower.update_unchecked
            ret = 0.0
            for fk, ak, rk in reversed(episode):
                ret = rk + gamma * ret
                lower_insert(fk, ak, ret)
        episode.clear()
        reason = info.get("termination_reason")
        if reason == "unsafe":
            stats.collisions += 1
        elif reason == "non_finite":
            stats.non_finite += 1
        elif reason == "out_of_bounds":
            stats.out_of_bounds += 1
        if info.get("is_success"):
            stats.successes += 1
            stats.recent_reach_times.append(int(info.get("reach_time") or 0))
        else:
            stats.recent_reach_times.append(-1)
        if len(stats.recent_reach_times) > 1000:
            del stats.recent_reach_times[:-100]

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
        return save_agent(self, path)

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
        return save_agent_checkpoint(self, path, self._episode_started)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        env: gym.Env[Any, Any] | None = None,
        *,
        allow_other_env: bool = False,
    ) -> SPTDGPQ:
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
            SaveFileError: Missing, corrupt, oversized, foreign or newer-format file, an
                unregistered saved env id (without ``env``), or another env (without
                ``allow_other_env``).
        """
        return load_agent(cls, path, env, allow_other_env)

    @classmethod
    def load_checkpoint(
        cls, path: str | os.PathLike[str], env: gym.Env[Any, Any] | None = None
    ) -> SPTDGPQ:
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
            SaveFileError: Missing, corrupt, foreign or newer-format file, a plain model file
                (no checkpoint state), or an env that differs from the checkpoint's.
        """
        agent, resume = load_agent_checkpoint(cls, path, env)
        agent.env.unwrapped.np_random = resume.env_rng
        agent.target_timesteps = resume.target_timesteps
        agent.checkpoint_every = resume.checkpoint_every
        agent._episode_started = resume.episode_started
        agent._needs_reset = True
        agent._obs = None
        return agent

    def resolved_settings(self) -> dict[str, Any]:
        """Values derived at construction (``eps1``, scales, ``v_max``, sizes), JSON-friendly."""
        return {
            "eps1": float(self.eps1),
            "lipschitz_lower": float(self.config.lipschitz_lower_resolved),
            "lower_floor": float(self.lower_floor),
            "reward_scale": float(self.reward_scale),
            "v_max": float(self.v_max),
            "obs_scale": self.obs_scale.tolist(),
            "obs_offset": self.obs_offset.tolist(),
            "n_actions": int(self.n_actions),
            "obs_dim": int(self.obs_dim),
        }

    def get_stats(self) -> dict[str, float | int]:
        """Current training statistics (the same keys as ``progress.csv``)."""
        return self.stats.as_row(self)

    def __repr__(self) -> str:
        return (
            f"SPTDGPQ(env={self.env_id or type(self.env.unwrapped).__name__}, "
            f"table={self.table.size}, steps={self.num_timesteps})"
        )
