"""Rewards for reach-avoid environments: SPT (Eq. 9), phi-reward and d-reward.

A reward is an object implementing :class:`Reward`. The environment computes the signed
distances of each new state once and hands them to the reward, so a reward costs O(1) per
step. A reward may need extra observation components to be Markovian (``extra_obs``); the
environment appends them to the state in the observation.

* ``"spt"`` (:class:`SPTReward`, Eq. 9): ``max(r_prev, -d_target(s_{t+1}))`` before reaching,
  ``r_max`` on reaching. ``r_prev`` (the STL robustness of ``F[0,t] d_target <= 0`` so far) is
  the one extra observation component. ``r_max`` defaults to the Eq. 8 lower bound.
* ``"phi"`` (:class:`PhiReward`): dense STL robustness of the reach-avoid specification
  ``F reach AND G avoid`` over a sliding window of the last ``window`` states (Balakrishnan &
  Deshmukh, IROS 2019; ``window=None`` gives the per-step prefix variant of STLGym). Not
  Markovian in the state alone (as in the paper's baseline); no extra observation.
* ``"distance"`` (:class:`DistanceReward`): ``-w_target d_target(s') + w_unsafe d_unsafe(s')``,
  untuned weights 1 and 1. The identity of the paper's reference [33] is inferred (HPRS's
  "continuous" baseline), not verified.
"""

from __future__ import annotations

import math
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.bounds import r_max_lower_bound, r_max_monotonicity_bound
from spt_dgpq.sets import Ball, StateSet
from spt_dgpq.stl import WindowedReachAvoidMonitor
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "DistanceReward",
    "PhiReward",
    "Reward",
    "SPTReward",
    "make_reward",
]

FloatArray = NDArray[np.float64]
_EMPTY = np.zeros(0)


@runtime_checkable
class Reward(Protocol):
    """What :class:`~spt_dgpq.envs.ReachAvoidEnv` needs from a reward."""

    name: str
    extra_obs_dim: int

    def bind(self, task: ReachAvoidTask) -> None:
        """Attach the task (called once by the environment)."""
        ...

    def reset(self, d_target: float, d_unsafe: float) -> None:
        """Start an episode at ``s_0`` with its signed distances."""
        ...

    def step(self, d_target: float, d_unsafe: float, reached: bool, unsafe: bool) -> float:
        """Reward of the transition into ``s_{t+1}`` (given its signed distances)."""
        ...

    def extra_obs(self) -> FloatArray:
        """Extra observation components ``(extra_obs_dim,)`` (empty if none)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON description (``name`` plus constructor arguments)."""
        ...


class SPTReward:
    """The Markovian PAC time-optimal reward of Eq. 9.

    ``r_prev`` starts at ``-d_target(s_0)`` (the robustness of the one-sample prefix, i.e.
    ``max(-inf, -d_target(s_0))``), then each transition into ``s_{t+1}`` earns
    ``r_max`` if ``s_{t+1}`` is in the target, else ``r_prev <- max(r_prev, -d_target(s_{t+1}))``.
    The paper writes the reward on ``s_t`` (Algorithm 1, line 11); we attach it to the state the
    action leads to, so the reward depends on the action and ``r_max`` is paid on the step that
    reaches the target (this is how Lemma 1's proof counts it).

    Args:
        gamma: Discount used in Eq. 8's bound (must match the learner's).
        r_max: Reward on reaching; ``None`` derives it from the task by ``r_max_rule``.
        r_max_rule: ``"eq8"`` (default) uses the paper's Eq. 8 bound
            ``d_max * sum_{t=0}^T gamma^t / gamma^T``. That bound is too small for Lemma 1's
            proof (its Eq. 11 bounds ``gamma^t1 - gamma^t2`` by ``gamma^T``; the true minimum is
            ``gamma^{T-1} (1 - gamma)``); ``"lemma1"`` uses the smallest ``r_max`` for which
            Lemma 1 really holds, ``d_max (gamma^{1-T} - 1) / (1 - gamma)^2``
            (:func:`~spt_dgpq.bounds.r_max_monotonicity_bound`). See ``docs/deviations.md``.
        unsafe_penalty: Added (negated) on a safety violation; 0 is the paper's version
            (safety is encouraged by termination only).
    """

    name = "spt"
    extra_obs_dim = 1

    def __init__(
        self,
        gamma: float = 0.95,
        r_max: float | None = None,
        unsafe_penalty: float = 0.0,
        r_max_rule: Literal["lemma1", "eq8"] = "eq8",
    ) -> None:
        if r_max_rule not in ("lemma1", "eq8"):
            raise ConfigError(f"r_max_rule: must be 'lemma1' or 'eq8' (got {r_max_rule!r})")
        self.r_max_rule = r_max_rule
        if not (isinstance(gamma, (int, float)) and 0.0 < gamma < 1.0):
            raise ConfigError(f"gamma: must be in (0, 1) (got {gamma!r}); pass e.g. 0.95")
        if r_max is not None and not (_is_real(r_max) and math.isfinite(r_max) and r_max > 0):
            raise ConfigError(f"r_max: must be > 0 and finite (got {r_max!r})")
        if not (_is_real(unsafe_penalty) and math.isfinite(unsafe_penalty) and unsafe_penalty >= 0):
            raise ConfigError(f"unsafe_penalty: must be >= 0 (got {unsafe_penalty!r})")
        self.gamma = float(gamma)
        self._r_max_arg = r_max
        self.r_max = float(r_max) if r_max is not None else math.nan
        self.unsafe_penalty = float(unsafe_penalty)
        self.r_prev = -math.inf
        self._obs = np.zeros(1)

    def bind(self, task: ReachAvoidTask) -> None:
        """Derive ``r_max`` from the task when not given.

        Raises:
            ConfigError: The derived ``r_max`` overflows (it grows like ``gamma^-T``): one line
                naming the largest horizon for which it is finite.
        """
        if self._r_max_arg is None:
            d_max, horizon = task.distance_bound, task.horizon
            self.r_max = self._derived_r_max(d_max, horizon)
            if not math.isfinite(self.r_max):
                raise self._overflow(d_max, horizon)

    def _derived_r_max(self, d_max: float, horizon: int) -> float:
        rule = r_max_monotonicity_bound if self.r_max_rule == "lemma1" else r_max_lower_bound
        # Lemma 1's bound is 0 for T = 1 (nothing to order); keep r_max positive
        return max(rule(d_max, self.gamma, horizon), d_max)

    def _overflow(self, d_max: float, horizon: int) -> ConfigError:
        """The error for an ``r_max`` that is not finite, with the largest horizon that is."""
        lo, hi = 0, horizon  # r_max is finite at lo (0: none) and not at hi; it grows with T
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if math.isfinite(self._derived_r_max(d_max, mid)) else (lo, mid)
        what = f"r_max of the SPT reward ({self.r_max_rule} rule, gamma = {self.gamma}"
        if lo == 0:
            return ConfigError(
                f"d_max: {d_max:.6g} is too large: {what}) is not finite even for T = 1; move "
                "the initial set closer to the target, or give the reward a finite r_max"
            )
        return ConfigError(
            f"horizon: T = {horizon} makes {what}, d_max = {d_max:.6g}) overflow to inf; the "
            f"largest horizon supported here is T = {lo}; lower horizon, raise the reward's "
            "gamma towards 1, or give the reward a finite r_max"
        )

    def reset(self, d_target: float, d_unsafe: float) -> None:
        """``r_prev <- -d_target(s_0)``."""
        self.r_prev = -d_target
        self._obs[0] = self.r_prev

    def step(self, d_target: float, d_unsafe: float, reached: bool, unsafe: bool) -> float:
        """Eq. 9 on the new state."""
        r = -d_target
        if r > self.r_prev:
            self.r_prev = r
        self._obs[0] = self.r_prev
        if reached:
            return self.r_max
        return self.r_prev - self.unsafe_penalty if unsafe else self.r_prev

    def extra_obs(self) -> FloatArray:
        """``[r_prev]``."""
        return self._obs

    def to_dict(self) -> dict[str, Any]:
        """JSON description."""
        return {
            "name": self.name,
            "gamma": self.gamma,
            "r_max": self._r_max_arg,
            "unsafe_penalty": self.unsafe_penalty,
            "r_max_rule": self.r_max_rule,
        }


class PhiReward:
    """Dense STL reach-avoid robustness over a sliding window (phi-reward baseline).

    Args:
        window: Number of most recent states (including the new one); ``None`` = whole prefix.
    """

    name = "phi"
    extra_obs_dim = 0

    def __init__(self, window: int | None = 10) -> None:
        if window is not None and (
            isinstance(window, bool) or not isinstance(window, int) or window < 1
        ):
            raise ConfigError(f"window: must be an integer >= 1 or None (got {window!r})")
        self.window = None if window is None else int(window)
        self._mon = WindowedReachAvoidMonitor(self.window or 1)
        self._reach = -math.inf
        self._avoid = math.inf
        self._upper: float | None = None

    def bind(self, task: ReachAvoidTask) -> None:
        """Use the task's safety margin in the avoid predicate; derive :meth:`upper_bound`."""
        self._mon = WindowedReachAvoidMonitor(self.window or 1, task.safety_margin)
        self._margin = task.safety_margin
        self._upper = _target_inradius(task.target)

    def upper_bound(self) -> float:
        """Largest possible reward: the target's inradius.

        The reward is ``min(reach, avoid) <= reach = max_{window} -d_target(s)`` and
        ``-d_target(s)`` (the depth of ``s`` inside the target) is at most the inradius
        (:func:`_target_inradius`; the radius for a :class:`~spt_dgpq.sets.Ball`).

        Raises:
            ConfigError: If the reward is not bound to a task yet.
        """
        if self._upper is None:
            raise ConfigError("reward: call bind(task) before upper_bound() (phi reward)")
        return self._upper

    def reset(self, d_target: float, d_unsafe: float) -> None:
        """Start the window at ``s_0``."""
        self._mon.reset(d_target, d_unsafe)
        self._reach = -d_target
        self._avoid = d_unsafe - getattr(self, "_margin", 0.0)

    def step(self, d_target: float, d_unsafe: float, reached: bool, unsafe: bool) -> float:
        """Robustness of the reach-avoid spec over the window ending at ``s_{t+1}``."""
        if self.window is None:
            self._reach = max(self._reach, -d_target)
            self._avoid = min(self._avoid, d_unsafe - getattr(self, "_margin", 0.0))
            return min(self._reach, self._avoid)
        return self._mon.update(d_target, d_unsafe)

    def extra_obs(self) -> FloatArray:
        """No extra observation."""
        return _EMPTY

    def to_dict(self) -> dict[str, Any]:
        """JSON description."""
        return {"name": self.name, "window": self.window}


class DistanceReward:
    """Distance heuristic ``-w_target d_target(s') + w_unsafe d_unsafe(s')`` (d-reward).

    Both distances are signed (negative inside the set).
    """

    name = "distance"
    extra_obs_dim = 0

    def __init__(self, w_target: float = 1.0, w_unsafe: float = 1.0) -> None:
        for n, v in (("w_target", w_target), ("w_unsafe", w_unsafe)):
            if not (_is_real(v) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{n}: must be a finite number >= 0 (got {v!r})")
        self.w_target = float(w_target)
        self.w_unsafe = float(w_unsafe)
        self._upper: float | None = None

    def bind(self, task: ReachAvoidTask) -> None:
        """Derive :meth:`upper_bound` from the task's sets."""
        inradius = _target_inradius(task.target)
        far = _max_unsafe_distance_over_target(task)
        upper = self.w_target * inradius + self.w_unsafe * far
        # the (w_unsafe - w_target) d_target term is unbounded above when w_unsafe > w_target
        if self.w_unsafe > self.w_target:
            upper += (self.w_unsafe - self.w_target) * task.distance_bound
        self._upper = float(upper)

    def upper_bound(self) -> float:
        """An upper bound of the reward, ``w_target * inradius + w_unsafe * D``.

        ``D = max_{p in target} d_unsafe(p)`` (:func:`_max_unsafe_distance_over_target`). Since
        ``d_unsafe`` is 1-Lipschitz, ``d_unsafe(s) <= max(d_target(s), 0) + D`` for every
        state ``s`` (go to the nearest target point), so the reward is at most
        ``(w_unsafe - w_target) * d_target(s) + w_unsafe * D`` outside the target and at most
        ``w_target * inradius + w_unsafe * D`` inside. With ``w_unsafe <= w_target`` (the
        default 1:1) this is a true bound over the whole state space.

        With ``w_unsafe > w_target`` no finite bound exists (moving away from both sets
        raises the reward without limit); the value returned then adds
        ``(w_unsafe - w_target) * d_max``, a bound over the states within ``d_max`` of the
        target (which contain the initial set); the learner's optimism is only guaranteed
        there.

        Raises:
            ConfigError: If the reward is not bound to a task yet.
        """
        if self._upper is None:
            raise ConfigError("reward: call bind(task) before upper_bound() (distance reward)")
        return self._upper

    def reset(self, d_target: float, d_unsafe: float) -> None:
        """Stateless."""

    def step(self, d_target: float, d_unsafe: float, reached: bool, unsafe: bool) -> float:
        """Linear combination of the two distances of the new state."""
        return -self.w_target * d_target + self.w_unsafe * d_unsafe

    def extra_obs(self) -> FloatArray:
        """No extra observation."""
        return _EMPTY

    def to_dict(self) -> dict[str, Any]:
        """JSON description."""
        return {"name": self.name, "w_target": self.w_target, "w_unsafe": self.w_unsafe}


def _target_inradius(target: StateSet) -> float:
    """An upper bound of the depth ``-d(x)`` of any point inside ``target``.

    Exact for a :class:`~spt_dgpq.sets.Ball` (its radius) and a
    :class:`~spt_dgpq.sets.Box` (half its smallest width); for any other set half the smallest
    width of its bounding box (a ball inside a set fits inside its bounding box), which
    assumes the set's signed distance is exact inside (as for every set of
    :mod:`spt_dgpq.sets`).
    """
    if isinstance(target, Ball):
        return float(target.radius)
    low, high = target.bounding_box()
    return float(0.5 * np.min(np.asarray(high, dtype=np.float64) - low))


def _max_unsafe_distance_over_target(task: ReachAvoidTask) -> float:
    """An upper bound ``D`` of ``d_unsafe(p)`` over the target's points ``p``.

    Exact for a ball target and a ball unsafe set (``|c_T - c_U| + r_T - r_U``); otherwise the
    unsafe set's ``max_distance_over_box`` over the target's bounding box (an upper bound).
    """
    target, unsafe = task.target, task.unsafe
    if isinstance(target, Ball) and isinstance(unsafe, Ball):
        gap = float(np.linalg.norm(target.center - unsafe.center))
        return gap + target.radius - unsafe.radius
    low, high = target.bounding_box()
    return float(unsafe.max_distance_over_box(low, high))


def _is_real(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


_REWARDS: dict[str, type[SPTReward] | type[PhiReward] | type[DistanceReward]] = {
    "spt": SPTReward,
    "phi": PhiReward,
    "distance": DistanceReward,
}


def make_reward(reward: str | Reward | dict[str, Any], **kwargs: Any) -> Reward:
    """Build a reward from a name (``"spt" | "phi" | "distance"``), a dict or an instance.

    Raises:
        ConfigError: Unknown name or bad arguments.
    """
    if isinstance(reward, dict):
        spec = dict(reward)
        name = spec.pop("name", None)
        if not isinstance(name, str):
            raise ConfigError("reward: a reward dict needs a 'name' key ('spt', 'phi', 'distance')")
        spec.update(kwargs)
        return make_reward(name, **spec)
    if isinstance(reward, str):
        cls = _REWARDS.get(reward)
        if cls is None:
            raise ConfigError(
                f"reward: unknown reward {reward!r}; use one of {sorted(_REWARDS)} "
                "or pass an object implementing spt_dgpq.rewards.Reward"
            )
        try:
            return cls(**kwargs)
        except TypeError as exc:
            raise ConfigError(f"reward_kwargs: {exc}") from None
    if isinstance(reward, Reward):
        if kwargs:
            raise ConfigError("reward_kwargs: only allowed when the reward is given by name")
        return reward
    raise ConfigError(f"reward: expected a name or a Reward object (got {type(reward).__name__})")
