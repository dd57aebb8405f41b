"""SPT-CPACE: the optimistic Lipschitz fixed point over all stored transitions.

A sample-based alternative to DGPQ's one-backup-per-visit table, after C-PACE (Pazis & Parr,
AAAI 2013) with one nearest neighbour, on the paper's SPT reward (Eq. 9, unchanged):

1. **warm-up**: random actions for about ``2 T`` steps (to the next episode end); their
   transitions set the feature units and the neighbour radius
   (:func:`~spt_dgpq.learner.cpace.config.derive_settings`), then all of them are stored;
2. every later step is greedy on the optimistic values ``Q(s, b)`` (ties at random with the
   learner's generator), stores the transition (past ``merge_after`` stored samples only
   where no stored one of its action covers it, ``merge_cover``) and restores the fixed point of
   :mod:`~spt_dgpq.learner.cpace.kernels.sweep` by prioritised sweeping (at most
   ``max_backups_per_step`` backups, the rest stays queued), so that a value learnt at the
   target reaches every stored state that leads there within a few steps, not one
   discount factor per visit;
3. the optimism is bounded by what the task says: a value never exceeds ``gamma^(h - 1)``,
   ``h`` the fewest steps to the target at the largest per-step change seen (times
   ``cap_slack``), nor ``gamma^h`` of the state the nearest sample of the action moves to
   ("directed optimism"): states far from the target lose their optimism in proportion to
   their distance instead of luring exploration away;
4. deployment (:meth:`SPTCPace.predict`) is greedy on the pessimistic values (a Lipschitz
   lower envelope of the same fixed point with ``L_lo``) where one exceeds ``lower_floor``,
   else on the optimistic values; actions the learned one-step model says lead into the
   known unsafe set within ``shield_depth`` steps are removed first
   (:mod:`~spt_dgpq.learner.cpace.kernels.shield`).

Values are normalised (rewards divided by ``r_max``: reaching now is worth 1); features are
``(s - offset) * inv_unit`` of the state part of the observation. One seed makes a run
bit-identical (all randomness comes from the learner's generator and the env's seeded
reset). What is kept from the paper and what is lost: ``docs/learner.md``.
"""

from __future__ import annotations

import os
from dataclasses import asdict
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, IntArray, finite_real, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.common.base import BaseLearner, SaveFormat, TrainLoop
from spt_dgpq.learner.common.envinfo import spt_task_parts
from spt_dgpq.learner.common.limits import check_memory
from spt_dgpq.learner.cpace import deploy as _cpace_deploy
from spt_dgpq.learner.cpace import persist
from spt_dgpq.learner.cpace.config import (
    CPaceConfig,
    DerivedSettings,
    check_size,
    derive_settings,
    step_cost,
    unsafe_arrays,
)
from spt_dgpq.learner.cpace.escalation import escalation_due, next_interval
from spt_dgpq.learner.cpace.kernels import sweep as K
from spt_dgpq.learner.cpace.kernels.grid import (
    N_PAR,
    P_COLLISION_VALUE,
    P_GAMMA,
    P_L,
    P_L_C,
    P_L_LO,
    P_MERGE_RADIUS,
    P_MODEL_CAP,
    P_R,
    P_SAMPLE_DEPLOY,
    P_SUBSTEPS,
    P_TOL,
)
from spt_dgpq.learner.cpace.state import (
    DEFAULT_LEVELS,
    FIRST_CAPACITY,
    LEVEL_CHECK,
    CPaceStats,
    Warmup,
    alloc_buffers,
    grid_levels,
    grow_buffers,
)

__all__ = ["SPTCPace"]


class SPTCPace(BaseLearner):
    """The SPT-CPACE learner with a Stable-Baselines3-shaped API.

    ``SPTCPace(env, seed=0).learn(40_000).predict(obs)``; ``save`` / ``load`` /
    ``save_checkpoint`` / ``load_checkpoint`` as :class:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ`.

    Args:
        env: A :class:`~spt_dgpq.envs.ReachAvoidEnv` (possibly wrapped) with the SPT reward,
            or a registered id.
        seed: Seeds the learner's generator (warm-up actions, tie-breaking) and the env's
            first reset.
        config: A full :class:`CPaceConfig` (keyword arguments override its fields).
        verbose: 0 silent, 1 prints a line per ``log_interval``.
        tensorboard_log: Directory for TensorBoard scalars (needs ``tensorboardX``).
        **kwargs: :class:`CPaceConfig` fields.

    Raises:
        ConfigError: Not a reach-avoid env with the SPT reward, a wrapper that changes its
            observations, rewards or actions, a state of more than ``MAX_DIM`` (12)
            dimensions, an invalid setting, or a shield on an unsafe set that is not made of
            balls and boxes (one line, named).

    Warns:
        CostWarning: A large state or action set (the expected cost of a step in the
            message, :func:`~spt_dgpq.learner.cpace.config.check_size`).
    """

    algo = "spt-cpace"
    label = "SPT-CPACE"
    save_format: ClassVar[SaveFormat | None] = persist

    def __init__(
        self,
        env: gym.Env[Any, Any] | str,
        seed: int | None = None,
        config: CPaceConfig | None = None,
        verbose: int = 0,
        tensorboard_log: str | os.PathLike[str] | None = None,
        **kwargs: Any,
    ) -> None:
        env = self.as_env(env)
        inner, actions, reward = spt_task_parts(env, self.label)
        spec = asdict(config) if config is not None else {}
        spec.update(kwargs)
        self.config = CPaceConfig.from_dict(spec)
        self.inner = inner
        seed = None if seed is None else integer(seed, "seed", 0)
        self._init_learner(env, self.step_env_of(env), seed, verbose, tensorboard_log)
        self.n_actions = int(actions.n)
        self.obs_dim = int(inner.observation_space.shape[0])  # type: ignore[index]
        self.dim = int(inner.task.dim)
        check_size(self.dim, self.n_actions)
        #: The reward's discount per environment step.
        self.step_gamma = float(reward.gamma)
        self.reward_scale = float(reward.r_max)
        unsafe = unsafe_arrays(inner.task.unsafe, self.dim)
        if unsafe is None and self.config.shield_depth > 0:
            raise ConfigError(
                "shield_depth: the deploy shield needs an unsafe set of Ball/Box sets (or "
                f"Unions of them), got {type(inner.task.unsafe).__name__}; pass shield_depth=0"
            )
        self._unsafe = unsafe
        target = unsafe_arrays(inner.task.target, self.dim)
        self._reach_sets = None if unsafe is None or target is None else (target, unsafe)
        self.stats: CPaceStats = CPaceStats()
        self._start_interval(self.config.decision_interval)

    def _start_interval(self, k: int) -> None:
        """Empty learner state at decision interval ``k`` (a new warm-up comes next)."""
        #: Environment steps per decision, and the discount per decision.
        self.interval = int(k)
        self.gamma = self.step_gamma**self.interval
        #: (training steps, successes) when this interval began (``escalate_after``).
        self._level_mark = (self.stats.timesteps, self.stats.successes)
        self.settings: DerivedSettings | None = None
        self.warmup = Warmup(self.dim)
        self.n = 0
        self.capacity = 0
        self.hash_slots = 0
        #: Grid levels (speed only, :func:`~spt_dgpq.learner.cpace.state.grid_levels`),
        #: re-chosen whenever the sample count reaches ``_level_check`` (then doubled).
        self.levels = DEFAULT_LEVELS
        self._level_check = LEVEL_CHECK
        self.umax_seen = np.ones(self.dim)
        self.buffers: dict[str, np.ndarray] = {}
        self.par = np.zeros(N_PAR)
        #: Sample count at which ``par``'s merge radius widens to the covering radius
        #: (:meth:`_merge_check`; -1: never, or already).
        self._merge_at = -1
        self._stored = np.zeros(1, np.int64)
        #: ``_store``'s scratch: the next step's optimistic values, the features of s and s'.
        self._scratch = (np.empty(self.n_actions), np.empty(self.dim), np.empty(self.dim))
        self._cur_q: FloatArray | None = None
        self._prev_a = -1
        self._last_d = np.full(self.n_actions, K.BIG)
        self._last_dc = np.full(self.n_actions, K.BIG)
        # (samples, model error rate, the float buffer the model slopes were written into)
        self._kappa: tuple[int, float, np.ndarray] | None = None

    # ------------------------------------------------------------------ storage
    def _make_par(self) -> None:
        st = self.settings
        assert st is not None
        cfg = self.config
        par = np.zeros(N_PAR)
        par[P_GAMMA] = self.gamma
        par[P_L] = st.L
        par[P_L_LO] = st.L_lo
        par[P_COLLISION_VALUE] = cfg.collision_value
        par[P_TOL] = cfg.tol
        par[P_MODEL_CAP] = 1.0 if cfg.model_cap else 0.0
        par[P_L_C] = st.L * cfg.collision_cone
        par[P_R] = st.R
        par[P_SAMPLE_DEPLOY] = 1.0 if cfg.deploy == "sample" else 0.0
        par[P_SUBSTEPS] = self.interval
        self.par = par
        self._merge_at = cfg.merge_after if cfg.merge_cover > 0 else -1
        self._merge_check()

    def _merge_check(self) -> None:
        """Set ``par``'s merge radius (L1, feature units).

        ``merge_radius``, and at least ``merge_cover * R`` once ``merge_after`` samples are
        stored.
        """
        st = self.settings
        assert st is not None
        cfg = self.config
        r = float(cfg.merge_radius)
        if cfg.merge_cover > 0 and self.n >= cfg.merge_after:
            r = max(r, float(cfg.merge_cover) * st.R)
            self._merge_at = -1
        self.par[P_MERGE_RADIUS] = r

    def _alloc(self, capacity: int, slots: int) -> None:
        """(Re)allocate for ``capacity`` samples and ``slots`` hash slots, keeping the state."""
        st = self.settings
        assert st is not None
        self._kappa = None  # it refers to the old buffers (and would keep them alive)
        self.buffers, self.capacity, self.hash_slots = alloc_buffers(
            self.buffers, self.n, capacity, slots, self.n_actions, st, self.par, self.levels
        )

    def _recheck_levels(self) -> None:
        """Re-choose the grid levels from the samples so far; rebuild the grid if they change."""
        st = self.settings
        assert st is not None
        while self._level_check <= self.n:
            self._level_check *= 2
        levels = grid_levels(self.buffers["X"][: self.n], st.R)
        if levels != self.levels:
            self.levels = levels
            self._alloc(self.capacity, self.hash_slots)

    def _make_room(self) -> None:
        """Grow the buffers so that one more sample fits and leaves the hash table half free.

        The capacity grows by half when full (:func:`~spt_dgpq.learner.cpace.state.grow_buffers`:
        in place where it can, the grid kept as it is), so the buffers follow the stored
        samples, not the steps. A sample adds at most ``levels + A + MOVES_PER_STEP`` hash
        keys (its grid cells, its band lists, the band-list moves of its reverse search); the
        slots double until those would leave the table at most half full (with more than
        about a thousand actions a table that filled up made the probe loop forever), and the
        grid is rebuilt in them (:func:`~spt_dgpq.learner.cpace.state.alloc_buffers` leaves
        at most a quarter used).
        """
        if self.n >= self.capacity:
            self._kappa = None  # it refers to the old buffers
            self.buffers, self.capacity = grow_buffers(
                self.buffers, self.n, self.capacity + self.capacity // 2, self.par
            )
        need = 2 * (
            int(self.buffers["hcount"][0]) + self.levels + self.n_actions + K.MOVES_PER_STEP
        )
        slots = self.hash_slots
        while need > slots:
            slots *= 2
        if slots != self.hash_slots:
            self._alloc(self.capacity, slots)

    @property
    def _fb(self) -> tuple[FloatArray, IntArray, np.ndarray, IntArray]:
        b = self.buffers
        return b["fb"], b["ib"], b["bb"], b["meta"]

    def features(self, obs: ArrayLike) -> FloatArray:
        """Features ``(..., d)`` of observations ``(..., obs_dim)`` (after the warm-up)."""
        st = self.settings
        if st is None:
            raise ConfigError("features: not available before the warm-up has ended; call learn")
        arr = np.asarray(obs, dtype=np.float64)[..., : self.dim]
        out: FloatArray = (arr - st.offset) * st.inv_unit
        return out

    def values(self, obs: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(optimistic Q, pessimistic Q)`` of every action at one observation, ``(A,)``.

        Before the warm-up has ended: 1 (optimistic) and ``NEG`` (unknown) for every action.
        """
        A = self.n_actions
        if self.settings is None or self.n == 0:
            self._last_d = np.full(A, K.BIG)
            self._last_dc = np.full(A, K.BIG)
            return np.ones(A), np.full(A, K.NEG)
        x = self.features(obs)
        oq, ol, od, odc = np.empty(A), np.empty(A), np.empty(A), np.empty(A)
        K.step_query(*self._fb, self.par, x, oq, ol, od, odc)
        self._last_d = od
        self._last_dc = odc
        return oq, ol

    # ------------------------------------------------------------------ deploy
    def _shield(self, observation: FloatArray) -> IntArray:
        """``(A,)`` 1 where the deploy shield allows an action (:mod:`._cpace_deploy`)."""
        return _cpace_deploy.shield_mask(self, self.features(observation))

    def model_error_rate(self) -> float:
        """The shield's ``kappa`` (see :func:`._cpace_deploy.model_error_rate`)."""
        return _cpace_deploy.model_error_rate(self)

    def policy_values(self, observation: ArrayLike) -> FloatArray:
        """The values :meth:`predict` is greedy on at one observation ``(A,)``.

        Shielded-out and (with ``safety_radius``) collision-adjacent actions get ``NEG``; the
        pessimistic values (raised by the reach look-ahead,
        :func:`~spt_dgpq.learner.cpace.deploy.reach_lower`) decide where their best exceeds
        ``lower_floor`` (deploy ``"lower"``/``"sample"``), else the optimistic ones.
        """
        return _cpace_deploy.policy_values(self, np.asarray(observation, dtype=np.float64))

    @property
    def decision_interval(self) -> int:
        """Environment steps per decision (``config.decision_interval``, or as escalated)."""
        return self.interval

    def _predict(self, obs: FloatArray, deterministic: bool) -> IntArray:
        """Greedy action(s) on :meth:`policy_values` (checked observations)."""
        rows = obs[None, :] if obs.ndim == 1 else obs
        acts = np.empty(rows.shape[0], dtype=np.int64)
        lazy = deterministic and self.config.shield_depth > 0 and self.config.safety_radius == 0
        for i, row in enumerate(rows):
            if lazy and self.n:
                acts[i] = _cpace_deploy.greedy_shielded(self, row)
                continue
            v = self.policy_values(row)
            ties = np.flatnonzero(v >= v.max())
            pick = 0 if deterministic or ties.shape[0] == 1 else int(self.rng.integers(len(ties)))
            acts[i] = ties[pick]
        return np.array(acts[0], dtype=np.int64) if obs.ndim == 1 else acts

    # ------------------------------------------------------------------ learning
    def _check_resources(self, total: int) -> None:
        """Refuse a ``learn`` whose sample buffers would exceed the machine's memory."""
        samples = self.n + self.warmup.size + total + 1
        check_memory(
            "total_timesteps",
            samples * step_cost(self.dim, self.n_actions)[1],
            f"SPT-CPACE's buffers for {samples} samples of {self.n_actions} actions",
            "learn fewer steps or use fewer actions",
        )

    def _on_reset(self) -> None:
        self._cur_q = None
        self._prev_a = -1

    def _act(self, obs: FloatArray) -> int:
        """The training action (one generator draw per step, warm-up or not)."""
        u = self.rng.random()
        if self.settings is None:
            cfg = self.config
            if self._prev_a < 0 or u < cfg.warmup_switch:
                return int(self.rng.integers(self.n_actions))
            return self._prev_a
        if self._cur_q is None:
            self._cur_q, _ = self.values(obs)
        return int(K.argmax_tie(self._cur_q, u))

    def _store(self, obs: FloatArray, a: int, r: float, obs2: FloatArray, dn: int) -> None:
        """Add one transition (after the warm-up) and sweep; sets the next step's values."""
        st = self.settings
        assert st is not None
        if self.n >= self._level_check:
            self._recheck_levels()
        if self.n == self._merge_at:
            self._merge_check()
        self._make_room()
        cq, xb, yb = self._scratch
        b = self.buffers
        self.stats.backups += int(
            K.step_add_raw(
                b["fb"],
                b["ib"],
                b["bb"],
                b["meta"],
                self.par,
                self.n,
                obs,
                a,
                r,
                obs2,
                dn,
                self.config.max_backups_per_step,
                cq,
                st.offset,
                st.inv_unit,
                self.umax_seen,
                xb,
                yb,
                self._stored,
            )
        )
        self.n += int(self._stored[0])
        # cq is rewritten by the next call, after the next step's _act has read it
        self._cur_q = cq if dn == 0 else None

    def _run(self, total: int, loop: TrainLoop) -> None:
        """Warm-up, then store-and-sweep, for ``total`` steps (the module docstring's steps).

        One decision holds its action for ``decision_interval`` environment steps (fewer
        where the episode ends) and is stored as one transition; one cut short by the
        horizon or by the end of training is dropped.
        """
        env = self._step_env
        stats = self.stats
        if self._needs_reset or self._obs is None:
            self._obs = self._reset_env()
            self._needs_reset = False
        obs = self._obs
        r_scale = 1.0 / self.reward_scale
        done_steps = 0
        while done_steps < total:
            a = self._act(obs)
            x0 = obs
            ret, disc, held = 0.0, 1.0, 0
            while True:
                obs2_raw, reward, term, trunc, info = env.step(a)
                obs2 = np.asarray(obs2_raw, dtype=np.float64)
                x = float(reward) * r_scale
                ret = x if held == 0 else ret + disc * x
                disc *= self.step_gamma
                held += 1
                done_steps += 1
                self.num_timesteps += 1
                stats.timesteps += 1
                if term or trunc or held == self.interval or done_steps >= total:
                    break
                obs = obs2
                self._obs = obs
                if not loop.step_done(done_steps):  # stopped inside a decision: none stored
                    self._cur_q, self._prev_a = None, a
                    loop.finish(done_steps)
                    return
            dn = 0
            if term:
                reason = info["termination_reason"]
                dn = 1 if reason == "target" else (2 if reason == "unsafe" else 3)
            self._cur_q = None
            self._prev_a = a
            if held == self.interval or term:
                if self.settings is None:
                    self.warmup.add(x0[: self.dim], a, ret, obs2[: self.dim], dn)
                else:
                    self._store(x0, a, ret, obs2, dn)
            if (
                self.settings is None
                and self.warmup.size >= self._warmup_steps()
                and (term or trunc)
            ):
                self._finish_warmup()
            if term or trunc:
                self._end_episode(info)
                self._obs = None
                loop.episode_end()
                obs2 = self._reset_env()
            obs = obs2
            self._obs = obs
            if not loop.step_done(done_steps):
                break
        loop.finish(done_steps)

    def _warmup_steps(self) -> int:
        """Warm-up transitions (decisions): ``warmup_steps`` or ``2 T`` environment steps."""
        w = self.config.warmup_steps
        steps = int(w) if w is not None else 2 * int(self.inner.task.horizon)
        return -(-steps // self.interval)

    def _end_episode(self, info: dict[str, Any]) -> None:
        """Episode-end bookkeeping: counters, the caps if larger steps were seen, the drain."""
        stats = self.stats
        stats.record_episode(info)
        if self.settings is None:
            return
        if escalation_due(self.config, self.interval, self._level_mark, stats):
            stats.escalations += 1
            self._start_interval(next_interval(self.config, self.interval))
            return
        cap_slack = self.config.cap_slack
        umax = self.buffers["umax"]
        if np.any(self.umax_seen > umax):
            umax[:] = cap_slack * self.umax_seen
            stats.cap_refreshes += 1
            stats.refresh_queued += int(K.step_refresh(*self._fb, self.par, self.n))
        if self.config.episode_backups > 0:
            stats.backups += int(K.step_drain(*self._fb, self.par, self.config.episode_backups))

    def _finish_warmup(self) -> None:
        """Derive the settings from the warm-up and store its transitions."""
        w = self.warmup
        S, a, r, S2, dn = w.arrays()
        st = derive_settings(self.inner.task, S, S2, self.gamma, self.config)
        self.settings = st
        self.umax_seen = np.ones(self.dim)
        for k in range(S.shape[0]):
            if dn[k] in (0, 1):
                step = np.abs((S2[k] - st.offset) * st.inv_unit - (S[k] - st.offset) * st.inv_unit)
                np.maximum(self.umax_seen, step, out=self.umax_seen)
        self._make_par()
        need = max(int(self.target_timesteps or 0) - self.num_timesteps + w.size + 1, w.size + 1)
        need = min(need, max(FIRST_CAPACITY, w.size + 1))  # then grown as samples come
        # hash slots for ~2 keys per sample at most half full: no regrowth (a rebuild each) on
        # the tasks measured (1-2.4 keys per sample); the searches' results never depend on it
        self._alloc(need, 4 * need)
        self.buffers["umax"][:] = self.config.cap_slack * self.umax_seen
        cq = np.empty(self.n_actions)
        for k in range(S.shape[0]):
            if self.n == self._merge_at:
                self._merge_check()
            self._make_room()
            x = (S[k] - st.offset) * st.inv_unit
            y = (S2[k] - st.offset) * st.inv_unit
            self.stats.backups += int(
                K.step_add(
                    *self._fb,
                    self.par,
                    self.n,
                    x,
                    int(a[k]),
                    float(r[k]),
                    y,
                    int(dn[k]),
                    self.config.max_backups_per_step,
                    cq,
                    self._stored,
                )
            )
            self.n += int(self._stored[0])
        self.warmup = Warmup(self.dim)

    def solve(self, tol: float = 1e-12) -> int:
        """Sweep the stored samples to their fixed point within ``tol`` (normalised value).

        Training keeps the fixed point only approximately (``tol`` and the per-step backup
        budget of the config); this re-queues every sample and backs up until no value moves
        by more than ``tol``, so that afterwards every value is within ``tol / (1 - gamma)``
        of the exact fixed point on the stored samples. Deterministic; the next
        :meth:`learn` continues from the solved values.

        Returns:
            The number of backups done.
        """
        tol = finite_real(tol, "tol")
        if tol < 0:
            raise ConfigError(f"tol: must be >= 0 (got {tol})")
        if self.settings is None:
            return 0
        par = self.par.copy()
        par[P_TOL] = tol
        K.step_requeue_all(*self._fb, self.n)
        chunk = 10_000_000
        work = chunk
        total = 0
        while work == chunk:
            work = int(K.step_drain(*self._fb, par, chunk))
            total += work
        self.stats.backups += total
        return total

    # ------------------------------------------------------------------ info
    def resolved_settings(self) -> dict[str, Any]:
        """The derived settings (``None`` before the warm-up ends), JSON-friendly."""
        return {
            "gamma": self.gamma,
            "reward_scale": self.reward_scale,
            "n_actions": self.n_actions,
            "obs_dim": self.obs_dim,
            "derived": None if self.settings is None else self.settings.to_dict(),
        }

    def size_counters(self) -> dict[str, int]:
        """Stored samples (``metrics.json``)."""
        return {"samples": int(self.n)}

    def _log_sizes(self) -> dict[str, float | int]:
        return {"train/samples": self.n}

    def __repr__(self) -> str:
        return (
            f"SPTCPace(env={self.env_id or type(self.inner).__name__}, samples={self.n}, "
            f"steps={self.num_timesteps})"
        )
