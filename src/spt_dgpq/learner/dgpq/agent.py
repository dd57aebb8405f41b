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
Lipschitz *lower* envelope (:class:`~spt_dgpq.learner.dgpq.lower.LipschitzLowerTable`); with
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
from dataclasses import asdict
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.common.base import BaseLearner, SaveFormat, TrainLoop
from spt_dgpq.learner.common.envinfo import default_obs_scale, env_id_of
from spt_dgpq.learner.dgpq import persist
from spt_dgpq.learner.dgpq.config import DGPQConfig, benchmark_defaults, check_size, tie_gamma
from spt_dgpq.learner.dgpq.gp import RBFKernel, SparseOnlineGP
from spt_dgpq.learner.dgpq.lower import LipschitzLowerTable
from spt_dgpq.learner.dgpq.qtable import LipschitzQTable
from spt_dgpq.learner.dgpq.stats import TrainingStats
from spt_dgpq.rewards import SPTReward

__all__ = ["SPTDGPQ"]


class SPTDGPQ(BaseLearner):
    """The SPT-DGPQ learner with a Stable-Baselines3-shaped API.

    Args:
        env: A Gymnasium env with ``Discrete`` actions and a ``Box`` observation (normally a
            :class:`~spt_dgpq.envs.ReachAvoidEnv`, possibly wrapped), or a registered id.
        gamma: Discount (:class:`DGPQConfig`). This and the other settings left ``None``
            take the registered per-benchmark default (``BENCHMARK_DEFAULTS``) and then the
            :class:`DGPQConfig` default.
        epsilon: PAC accuracy ``eps`` of the value (:class:`DGPQConfig`).
        sigma_tol: GP standard-deviation tolerance (:class:`DGPQConfig`).
        lipschitz: ``L_Q`` of the table (:class:`DGPQConfig`).
        kernel: An :class:`~spt_dgpq.learner.dgpq.gp.RBFKernel` (overrides ``length_scale`` and
            ``amplitude``).
        budget: Basis-vector budget per GP (:class:`DGPQConfig`).
        seed: Seeds the learner's generator (tie-breaking) and the env's first reset.
        config: A full :class:`DGPQConfig` (keyword arguments override its fields).
        verbose: 0 silent, 1 prints a line per ``log_interval``.
        tensorboard_log: Directory for TensorBoard scalars (needs ``tensorboardX``).
        **kwargs: Any other :class:`DGPQConfig` field by name.

    Raises:
        ConfigError: Not Discrete actions or not a 1-D Box observation, a wrapper that
            changes a reach-avoid env's observations, rewards or actions, GPs (one per
            action) larger than the machine's memory, or an invalid setting (one line, named).

    Warns:
        CostWarning: Many actions or observation components (the expected cost of a step
            and of the GPs in the message, :func:`~spt_dgpq.learner.dgpq.config.check_size`).
    """

    algo = "spt-dgpq"
    label = "SPT-DGPQ"
    save_format: ClassVar[SaveFormat | None] = persist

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
        env = self.as_env(env)
        inner = env.unwrapped
        self._ra_env: ReachAvoidEnv | None = inner if isinstance(inner, ReachAvoidEnv) else None
        # fast path: skip the checker/order wrappers of gym.make (they only validate); wrappers
        # that change what the learner reads of a reach-avoid env are refused
        step_env = env if self._ra_env is None else self.step_env_of(env)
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
        env_id, _ = env_id_of(env)
        base = dict(benchmark_defaults(env, env_id))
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
        self._init_learner(env, step_env, seed, verbose, tensorboard_log)
        self._setup()

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        cfg = self.config
        env = self.env
        space = env.action_space
        assert isinstance(space, gym.spaces.Discrete)
        self.n_actions = int(space.n)
        self.obs_dim = int(env.observation_space.shape[0])  # type: ignore[index]
        check_size(self.obs_dim, self.n_actions, cfg.budget)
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
        self.stats: TrainingStats = TrainingStats()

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

    def _predict(self, obs: FloatArray, deterministic: bool) -> IntArray:
        """Greedy action(s) on :meth:`policy_values` (checked observations)."""
        rng = None if deterministic else self.rng
        if obs.ndim == 1:
            return np.array(self._greedy(self.policy_values(obs), rng), dtype=np.int64)
        q = self.policy_values(obs)
        return np.array([self._greedy(row, rng) for row in q], dtype=np.int64)

    # ------------------------------------------------------------------ learning
    def _run(self, total: int, loop: TrainLoop) -> None:
        """Algorithm 1 for ``total`` steps (the module docstring's three rules per step)."""
        env = self._step_env
        table = self.table
        gps = self.gps
        gamma = self.config.gamma
        var_tol = self.var_tol
        r_scale = 1.0 / self.reward_scale
        scale, offset = self.obs_scale, self.obs_offset
        rng = self.rng
        stats = self.stats
        if self._needs_reset or self._obs is None:
            self._obs = self._reset_env()
            self._needs_reset = False
            self._episode.clear()
        f = (self._obs - offset) * scale
        values = table.values_unchecked
        printed, same_action, margin, bonus = self._update_rule()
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
                self._gp_update(gp, f, f2, q, a, target, q2, margin, bonus, printed)
            done_steps += 1
            self.num_timesteps += 1
            stats.timesteps += 1
            if terminated or truncated:
                f, q = self._next_episode(terminated, info, loop)
            else:
                f = f2
                q = q2 if q2 is not None else values(f2)
                self._obs = o2
            if not loop.step_done(done_steps):
                break
        loop.finish(done_steps)

    def _update_rule(self) -> tuple[bool, bool, float, float]:
        """``(printed, same_action, margin, bonus)``: the update rule :meth:`_run` applies.

        ``printed`` is the SPT paper's Algorithm 1 as printed (only the updated GP is reset);
        ``same_action`` bootstraps on ``Q_hat(s', a)`` rather than ``max_a Q_hat(s', a)``;
        a table insertion needs ``Q_hat(s, a) - mean > margin`` and stores ``mean + bonus``.
        """
        cfg = self.config
        printed = cfg.algorithm == "printed"  # the SPT paper's Algorithm 1 as printed
        same_action = printed or cfg.bootstrap == "same"
        margin = cfg.epsilon if printed else 2.0 * self.eps1
        bonus = 0.5 * cfg.epsilon if printed else self.eps1
        return printed, same_action, margin, bonus

    def _gp_update(
        self,
        gp: SparseOnlineGP,
        f: FloatArray,
        f2: FloatArray,
        q: FloatArray,
        a: int,
        target: float,
        q2: FloatArray | None,
        margin: float,
        bonus: float,
        printed: bool,
    ) -> None:
        """Rule 3 of :meth:`_run` at a step where ``GP_a``'s variance at ``f`` exceeds ``var_tol``.

        Updates ``gp`` with the residual target; on an attempted update whose mean is more
        than ``margin`` below ``q[a]`` it inserts ``mean + bonus`` into the table, lowers
        ``q2[a]`` (the next state's values, ``None`` on termination) in place by the new cone
        and resets the GPs.
        """
        stats = self.stats
        qa = float(q[a])
        gp._update(f, target - qa)
        stats.gp_updates += 1
        resid, var2 = gp._predict_point(f)
        if var2 <= self.var_tol:
            stats.attempted_updates += 1
            if -resid > margin:
                mu_new = qa + resid + bonus
                if self.table.update_unchecked(f, f, a, mu_new) and q2 is not None:
                    # only Q_a changed, by the new cone: no second table pass
                    q2[a] = min(q2[a], self.table.cone(f, f2, mu_new))
                for g in (gp,) if printed else self.gps:
                    g.reset()
                stats.successful_updates += 1
                stats.resets += 1

    def _next_episode(
        self, terminated: bool, info: dict[str, Any], loop: TrainLoop
    ) -> tuple[FloatArray, FloatArray]:
        """Close the episode in :meth:`_run` and reset the env: the new features and values."""
        self._end_episode(terminated, info)
        loop.episode_end()
        obs_next = self._reset_env()
        f = (obs_next - self.obs_offset) * self.obs_scale
        q = self.table.values_unchecked(f)
        self._obs = obs_next
        return f, q

    def _end_episode(self, terminated: bool, info: dict[str, Any]) -> None:
        """Episode-end bookkeeping of :meth:`_run`: the counters and the lower envelope.

        After a demonstrated reach (``terminated`` with success) the exact discounted return
        of every step of the episode is added to the lower envelope.
        """
        episode = self._episode
        self.stats.record_episode(info)
        if terminated and info.get("is_success"):  # a demonstrated reach: exact returns
            gamma = self.config.gamma
            lower_insert = self.lower.update_unchecked
            ret = 0.0
            for fk, ak, rk in reversed(episode):
                ret = rk + gamma * ret
                lower_insert(fk, ak, ret)
        episode.clear()

    # ------------------------------------------------------------------ info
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

    def size_counters(self) -> dict[str, int]:
        """Table points and GP basis vectors (``metrics.json``)."""
        return {
            "table_size": int(self.table.size),
            "gp_basis_total": int(sum(g.n_basis for g in self.gps)),
        }

    def _log_sizes(self) -> dict[str, float | int]:
        return {
            "train/table_size": self.table.size,
            "train/lower_table_size": self.lower.size,
            "train/gp_basis_total": sum(g.n_basis for g in self.gps),
        }

    def __repr__(self) -> str:
        return (
            f"SPTDGPQ(env={self.env_id or type(self.env.unwrapped).__name__}, "
            f"table={self.table.size}, steps={self.num_timesteps})"
        )
