"""Learner configuration: :class:`DGPQConfig`, the per-benchmark defaults, the feature scale.

Config is data: a frozen dataclass validated at construction (one-line :class:`ConfigError`
messages naming the field). :data:`BENCHMARK_DEFAULTS` holds the settings tuned once per
benchmark (``docs/learner.md``); :class:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ` applies them by env
id or by benchmark class, and explicit arguments override them; :func:`tie_gamma` ties the
discount to the SPT reward's. The feature scale used when the config sets none is
:func:`~spt_dgpq.learner.common.envinfo.default_obs_scale` (shared with the DQN peer).
:func:`check_size` states the limits up front: GPs (one per action) beyond the machine's
memory are refused, and a training step :func:`step_cost` estimates as slow or large is
warned about.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from spt_dgpq._checks import as_real_array, finite_real, integer, is_real, positive_real
from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.common.limits import (
    LARGE_BYTES,
    REFERENCE_STEPS,
    SLOW_STEP_SECONDS,
    check_memory,
    format_bytes,
    format_seconds,
    warn_cost,
)
from spt_dgpq.rewards import SPTReward

__all__ = [
    "BENCHMARK_DEFAULTS",
    "DGPQConfig",
    "benchmark_defaults",
    "check_size",
    "step_cost",
    "tie_gamma",
]

#: The real-valued fields, in checking order: (name, lower bound, strict, upper bound).
_REAL_FIELDS: tuple[tuple[str, float | None, bool, float | None], ...] = (
    ("gamma", 0.0, True, 1.0),
    ("epsilon", 0.0, False, None),
    ("epsilon1", 0.0, False, None),
    ("sigma_tol", 0.0, True, None),
    ("lipschitz", 0.0, True, None),
    ("amplitude", 0.0, True, None),
    ("noise_var", 0.0, True, None),
    ("novelty_tol", 0.0, False, None),
    ("extra_scale", 0.0, False, None),
    ("reward_scale", 0.0, True, None),
    ("v_max", None, True, None),
    ("lipschitz_lower", 0.0, True, None),
    ("lower_floor", None, True, None),
)
#: The real-valued fields that may be ``None`` (derived).
_OPTIONAL = frozenset(
    {"epsilon1", "extra_scale", "reward_scale", "v_max", "lipschitz_lower", "lower_floor"}
)
#: The string-valued fields and their allowed values.
_CHOICES: dict[str, tuple[str, ...]] = {
    "metric": ("l1", "l2", "linf"),
    "bootstrap": ("max", "same"),
    "deploy": ("lower", "optimistic"),
    "algorithm": ("dgpq", "printed"),
}


@dataclass(frozen=True)
class DGPQConfig:
    """Hyperparameters of the learner (validated at construction; ``None`` = derive).

    Attributes:
        gamma: Discount factor in (0, 1).
        epsilon: PAC accuracy ``eps`` of the value, in normalised value units (fraction of
            ``reward_scale``). The paper's 0.05.
        epsilon1: DGPQ's ``eps1`` (update margin ``2 eps1`` and optimism bonus ``+eps1``);
            ``None`` uses DGPQ's Theorem 2 value ``eps (1 - gamma) / 3``. Note that with
            ``gamma = 0.95`` any ``eps1 >= (1 - gamma) / 2`` blocks every update away from the
            target, so the paper's 0.05 cannot be ``eps1`` itself.
        sigma_tol: GP standard-deviation tolerance; the variance gate is ``sigma^2 >
            sigma_tol^2``. The paper's "delta tolerance" 0.5.
        lipschitz: ``L_Q`` of the table (normalised value per feature unit).
        length_scale: RBF length scale(s) in feature units.
        amplitude: RBF signal variance (prior variance of an empty GP).
        noise_var: GP observation noise variance ``omega_n^2``.
        budget: Basis-vector budget per GP.
        novelty_tol: GP novelty tolerance relative to ``amplitude``.
        metric: Table metric (``"l1"`` as DGPQ, ``"l2"``, ``"linf"``).
        obs_scale: Per-observation-component feature scale ``(obs_dim,)``, each ``>= 0`` (0
            drops a component, e.g. ``r_prev``); ``None`` derives ``1 / width`` of the task's
            characteristic box (see :func:`default_obs_scale`).
        obs_offset: Feature offset ``(obs_dim,)``; ``None`` = the characteristic box's lower
            corner (features are translation invariant, so this only affects readability).
        state_scale: Scale of the *state* components only ``(d,)`` (used when ``obs_scale``
            is ``None``); the reward's extra components (``r_prev``) get ``extra_scale``.
        extra_scale: Scale of the extra components; ``None`` = ``1 / d_max``; ``0`` drops
            them. Under the SPT reward ``r_prev`` changes the normalised value by at most
            ``d_max sum_t gamma^t / r_max`` (``<= gamma^T`` with Eq. 8's ``r_max``), so
            dropping it trades a bounded bias for one dimension less to explore.
        reward_scale: Divides rewards; ``None`` = ``r_max`` for the SPT reward, else ``d_max``.
        v_max: Optimistic value bound in normalised units; ``None`` = 1 for the SPT reward
            (``r_max`` is paid once and the episode ends; every other reward is ``<= 0``), else
            ``reward_upper / (1 - gamma)`` with ``reward_upper`` from the reward if it has
            ``upper_bound()`` or 1.
        deploy: The policy :meth:`SPTDGPQ.predict` returns. ``"lower"`` (default): greedy on
            the Lipschitz lower envelope of the returns realised in terminated training
            episodes (:class:`~spt_dgpq.learner.dgpq.lower.LipschitzLowerTable`), falling back to
            the
            optimistic table where no action has data; ``"optimistic"``: greedy on the DGPQ
            table, the paper's output (Algorithm 1 returns ``q_hat``). Training always explores
            with the optimistic table. See ``docs/learner.md``.
        lipschitz_lower: ``L`` of the lower envelope (normalised value per feature unit);
            ``None`` = ``10 * lipschitz``.
        lower_floor: The lower envelope decides only where its best value exceeds this
            (normalised) floor, i.e. within ``(G_i - floor) / lipschitz_lower`` of a stored
            return ``G_i``; elsewhere the optimistic table does. ``None``: -1 for the SPT
            reward (reaching returns lie in ``(0, 1]``), ``-inf`` otherwise.
        bootstrap: ``"max"`` (DGPQ Algorithm 1 line 8, the default): targets
            ``r + gamma max_a Q_hat(s', a)``; ``"same"``: ``r + gamma Q_hat(s', a_t)``, the
            paper's Algorithm 1 line 14 as printed (see ``docs/deviations.md``).
        algorithm: The update rules. ``"dgpq"``: DGPQ's (Grande et al. 2014, Algorithm 1):
            an update succeeds when ``Q_hat(s, a) - mean > 2 eps1``, writes ``mean + eps1``
            and resets every action's GP; the bootstrap is ``bootstrap``. ``"printed"``: the
            SPT paper's Algorithm 1 exactly as printed: same-action bootstrap (line 14,
            whatever ``bootstrap`` says), threshold ``eps`` (line 17), written value
            ``mean + eps / 2`` (line 18) and a reset of ``GP_{a_t}`` only (line 19), with
            ``eps = epsilon`` in normalised value units.
    """

    gamma: float = 0.95
    epsilon: float = 0.05
    epsilon1: float | None = None
    sigma_tol: float = 0.5
    lipschitz: float = 1.0
    length_scale: float | tuple[float, ...] = 0.1
    amplitude: float = 1.0
    noise_var: float = 0.1
    budget: int = 100
    novelty_tol: float = 1e-3
    metric: Literal["l1", "l2", "linf"] = "l1"
    obs_scale: tuple[float, ...] | None = None
    obs_offset: tuple[float, ...] | None = None
    state_scale: tuple[float, ...] | None = None
    extra_scale: float | None = None
    reward_scale: float | None = None
    v_max: float | None = None
    bootstrap: Literal["max", "same"] = "max"
    deploy: Literal["lower", "optimistic"] = "lower"
    lipschitz_lower: float | None = None
    lower_floor: float | None = None
    algorithm: Literal["dgpq", "printed"] = "dgpq"

    def __post_init__(self) -> None:
        for name, lo, strict, hi in _REAL_FIELDS:
            if getattr(self, name) is None and name in _OPTIONAL:
                continue
            self._check_real(name, lo, strict, hi)
        if self.sigma_tol >= math.sqrt(self.amplitude):
            raise ConfigError(
                f"sigma_tol: sigma_tol={self.sigma_tol} must be below sqrt(amplitude)="
                f"{math.sqrt(self.amplitude):.4g}, otherwise no GP update ever happens"
            )
        object.__setattr__(self, "budget", integer(self.budget, "budget", 1))
        for name, choices in _CHOICES.items():
            value = getattr(self, name)
            if not isinstance(value, str) or value not in choices:
                allowed = ", ".join(repr(c) for c in choices[:-1]) + f" or {choices[-1]!r}"
                raise ConfigError(f"{name}: must be {allowed} (got {value!r})")
        self._check_length_scale()
        for name in ("obs_scale", "obs_offset", "state_scale"):
            self._check_vector(name)

    def _check_real(self, name: str, lo: float | None, strict: bool, hi: float | None) -> None:
        """A finite real field within ``(lo, hi)`` (``[lo, hi)`` if not ``strict``).

        Python numbers are kept as given; numpy scalars are stored as ``float``.
        """
        v = getattr(self, name)
        if not is_real(v):
            raise ConfigError(f"{name}: must be a finite real number (got {v!r})")
        x = finite_real(v, name)
        if lo is not None and (x <= lo if strict else x < lo):
            raise ConfigError(f"{name}: must be {'>' if strict else '>='} {lo} (got {v})")
        if hi is not None and x >= hi:
            raise ConfigError(f"{name}: must be < {hi} (got {v})")
        if not isinstance(v, (int, float)):
            object.__setattr__(self, name, x)

    def _check_length_scale(self) -> None:
        """One positive finite length scale, or a sequence of them.

        A list becomes a tuple of floats; numpy scalars are stored as ``float``.
        """
        ls = self.length_scale
        ls_t = tuple(ls) if isinstance(ls, (list, tuple)) else (ls,)
        for v in ls_t:
            if not is_real(v):
                raise ConfigError(f"length_scale: must be > 0 and finite (got {ls!r})")
            positive_real(v, "length_scale")
        plain = all(isinstance(v, (int, float)) for v in ls_t)
        if isinstance(ls, (list, tuple)) and (isinstance(ls, list) or not plain):
            object.__setattr__(self, "length_scale", tuple(float(v) for v in ls))
        elif not plain:
            object.__setattr__(self, "length_scale", float(ls))  # type: ignore[arg-type]

    def _check_vector(self, name: str) -> None:
        """An optional finite 1-D vector field, stored as a tuple of floats."""
        vec = getattr(self, name)
        if vec is None:
            return
        arr = as_real_array(vec, name)
        if arr.ndim != 1 or not np.all(np.isfinite(arr)):
            raise ConfigError(f"{name}: must be a finite 1-D vector (got {vec!r})")
        if name in ("obs_scale", "state_scale") and (np.any(arr < 0) or not np.any(arr > 0)):
            raise ConfigError(
                f"{name}: components must be >= 0 (0 ignores one) and not all 0 (got {vec!r})"
            )
        object.__setattr__(self, name, tuple(float(v) for v in arr))

    @property
    def lipschitz_lower_resolved(self) -> float:
        """The resolved ``L`` of the lower envelope."""
        if self.lipschitz_lower is not None:
            return float(self.lipschitz_lower)
        return 10.0 * self.lipschitz

    @property
    def eps1(self) -> float:
        """The resolved ``eps1``."""
        if self.epsilon1 is not None:
            return float(self.epsilon1)
        return self.epsilon * (1.0 - self.gamma) / 3.0

    @classmethod
    def from_dict(cls, spec: dict[str, Any]) -> DGPQConfig:
        """Build from a mapping, rejecting unknown keys."""
        known = {f.name for f in fields(cls)}
        unknown = set(spec) - known
        if unknown:
            raise ConfigError(f"config: unknown keys {sorted(unknown)}; allowed: {sorted(known)}")
        return cls(**spec)


#: Per-benchmark defaults, tuned once (see ``docs/learner.md``); passed arguments override.
BENCHMARK_DEFAULTS: dict[str, dict[str, Any]] = {
    # features in rough "steps of control" units (theta, theta_dot, i), r_prev dropped
    "spt_dgpq/DCMotor-v0": {
        "state_scale": (20.0, 2.0, 1.0),
        "extra_scale": 0.0,
        "lipschitz": 0.05,
        "lipschitz_lower": 0.5,
        "length_scale": 1.0,
    },
    "spt_dgpq/AircraftPitch-v0": {
        "state_scale": (0.5, 3.0, 1.0),
        "extra_scale": 0.0,
        "lipschitz": 8.0,
        "lipschitz_lower": 8.0,
        "noise_var": 0.01,
    },
    "spt_dgpq/InvertedPendulum-v0": {
        "state_scale": (20.0, 20.0, 3.0),
        "extra_scale": 0.0,
        "lipschitz": 0.1,
        "lipschitz_lower": 1.0,
        "length_scale": 1.0,
    },
}


_CLASS_IDS = {
    "DCMotorEnv": "spt_dgpq/DCMotor-v0",
    "AircraftPitchEnv": "spt_dgpq/AircraftPitch-v0",
    "InvertedPendulumEnv": "spt_dgpq/InvertedPendulum-v0",
}


def benchmark_defaults(env: gym.Env[Any, Any], env_id: str | None) -> dict[str, Any]:
    """Registered defaults by env id, else by benchmark class (plain instances)."""
    if env_id in BENCHMARK_DEFAULTS:
        return BENCHMARK_DEFAULTS[env_id]
    inner = env.unwrapped
    if type(inner).__module__ == "spt_dgpq.envs.benchmarks":
        return BENCHMARK_DEFAULTS.get(_CLASS_IDS.get(type(inner).__name__, ""), {})
    return {}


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


def step_cost(obs_dim: int, n_actions: int, budget: int) -> tuple[float, float]:
    """``(seconds per training step early in training, bytes at construction)``, about.

    Memory: every action has a GP of ``budget + 1`` basis vectors (five ``(b + 1)^2`` matrix
    buffers and two of the basis) and a slot block in each of the two tables. Time: fitted
    within about 2x to steps measured on linear tasks (2-1000-D, 4-10,000 actions, one core;
    each step evaluates the table for every action); it grows as the table does.
    """
    c = budget + 1
    per_action = 8.0 * (5 * c * c + 2 * c * obs_dim + 7 * c) + 2 * 8.0 * 64 * (2 * obs_dim + 3)
    seconds = 1e-4 + 7e-7 * n_actions * (1.0 + obs_dim / 100.0) + 1e-8 * obs_dim**2
    return seconds, n_actions * per_action


def check_size(obs_dim: int, n_actions: int, budget: int) -> None:
    """Refuse GPs that exceed the machine's memory; warn where training is costly.

    The warning (a :class:`~spt_dgpq.learner.common.limits.CostWarning`) states the
    :func:`step_cost` estimate when a step would take more than ``SLOW_STEP_SECONDS`` or the
    GPs more than ``LARGE_BYTES``.

    Raises:
        ConfigError: The GPs and tables would need more than the physical memory.
    """
    seconds, nbytes = step_cost(obs_dim, n_actions, budget)
    gps = f"{n_actions} GPs (one per action, budget {budget})"
    field = "budget" if budget > DGPQConfig.budget else "env"  # what is out of the ordinary
    check_memory(
        field, nbytes, f"SPT-DGPQ's {gps} and tables", "use fewer actions or a smaller budget"
    )
    if seconds > SLOW_STEP_SECONDS or nbytes > LARGE_BYTES:
        warn_cost(
            f"SPT-DGPQ: a {obs_dim}-D observation with {n_actions} actions costs about "
            f"{format_seconds(seconds)} per training step (learn({REFERENCE_STEPS:_}): about "
            f"{format_seconds(seconds * REFERENCE_STEPS)}) and its {gps} take "
            f"{format_bytes(nbytes)}; fewer actions or observation components, or a smaller "
            "budget, cost less",
            stacklevel=4,
        )
