"""The paper's three benchmarks (section VI-A/C) as :class:`ReachAvoidEnv` subclasses.

Every setting is a constructor argument, so ``gymnasium.make(id, **kwargs)`` overrides it.
Models, units, sources and every interpretation or deviation from the paper are documented
in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.drawing import AxesPair, Polyline, Rect, Shape, register_projection
from spt_dgpq.envs.dynamics import LinearSystem, PendulumDynamics
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.rewards import Reward
from spt_dgpq.sets import Ball, Box, SetBase, as_state_batch
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "AircraftPitchEnv",
    "DCMotorEnv",
    "InvertedPendulumEnv",
    "PendulumStartSet",
    "aircraft_pitch_system",
    "dc_motor_system",
]

FloatArray = NDArray[np.float64]
RewardArg = str | Reward | dict[str, Any]


def dc_motor_system(
    J: float = 0.01,
    b: float = 0.1,
    K: float = 0.01,
    R: float = 1.0,
    L: float = 0.5,
    dt: float = 0.05,
) -> LinearSystem:
    """DC motor position model, state ``[theta (rad), theta_dot (rad/s), i (A)]``, input V.

    ``J theta'' + b theta' = K i`` and ``L di/dt + R i = V - K theta'``. Defaults are the
    research group's parameter set (CTMS "motor speed" numbers); see ``docs/benchmarks.md``.
    """
    for name, v in (("J", J), ("b", b), ("K", K), ("R", R), ("L", L)):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{name}: motor parameter must be > 0 (got {v})")
    A = [[0.0, 1.0, 0.0], [0.0, -b / J, K / J], [0.0, -K / L, -R / L]]
    B = [0.0, 0.0, 1.0 / L]
    return LinearSystem(A, B, dt)


def aircraft_pitch_system(dt: float = 0.05) -> LinearSystem:
    """CTMS aircraft pitch model, state ``[alpha, q, theta]`` (rad, normalised rate, rad).

    Input: elevator deflection ``delta`` (rad).
    """
    A = [[-0.313, 56.7, 0.0], [-0.0139, -0.426, 0.0], [0.0, 56.7, 0.0]]
    B = [0.232, 0.0203, 0.0]
    return LinearSystem(A, B, dt)


def _pair(value: Sequence[float], name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a (low, high) pair (got {value!r})") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ConfigError(f"{name}: expected finite low <= high (got {value!r})")
    return lo, hi


class PendulumStartSet(SetBase):
    """Pendulum starts ``{[cos th, sin th, w] : th in [th_lo, th_hi], w in [w_lo, w_hi]}``.

    A curved surface in observation space (empty interior), so its signed distance is the
    unsigned Euclidean distance ``sqrt(d_arc^2 + d_w^2)``, exact: the ``(cos, sin)`` and ``w``
    parts separate. Sampling is uniform in ``(th, w)``. It is also an example of a user-defined
    set implementing :class:`~spt_dgpq.sets.StateSet`.

    Args:
        theta: ``(th_lo, th_hi)`` in rad, ``th_hi - th_lo < 2 pi``.
        theta_dot: ``(w_lo, w_hi)`` in rad/s.
    """

    set_type = "pendulum_start"

    def __init__(self, theta: Sequence[float], theta_dot: Sequence[float]) -> None:
        self.theta = _pair(theta, "theta")
        self.theta_dot = _pair(theta_dot, "theta_dot")
        if self.theta[1] - self.theta[0] >= 2 * math.pi:
            raise ConfigError("theta: the angle range must be shorter than 2 pi")
        self._dim = 3

    def _arc_distance(self, a: FloatArray, b: FloatArray) -> FloatArray:
        lo, hi = self.theta
        mid = 0.5 * (lo + hi)
        phi = np.arctan2(b, a)
        # angle relative to the arc's middle, wrapped to (-pi, pi]
        rel = (phi - mid + math.pi) % (2 * math.pi) - math.pi
        half = 0.5 * (hi - lo)
        radius = np.hypot(a, b)
        inside = np.abs(rel) <= half
        ends = np.stack([np.cos([lo, hi]), np.sin([lo, hi])], axis=1)  # (2, 2)
        d_end = np.min(
            np.hypot(a[:, None] - ends[None, :, 0], b[:, None] - ends[None, :, 1]), axis=1
        )
        out: FloatArray = np.where(inside, np.abs(radius - 1.0), d_end)
        return out

    def _signed_distance(self, xs: FloatArray) -> FloatArray:
        d_arc = self._arc_distance(xs[:, 0], xs[:, 1])
        w = xs[:, 2]
        d_w = np.maximum(np.maximum(self.theta_dot[0] - w, w - self.theta_dot[1]), 0.0)
        out: FloatArray = np.hypot(d_arc, d_w)
        return out

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        """Uniform in ``(theta, theta_dot)``; returns observations ``(n, 3)``."""
        th = rng.uniform(self.theta[0], self.theta[1], n)
        w = rng.uniform(self.theta_dot[0], self.theta_dot[1], n)
        return np.stack([np.cos(th), np.sin(th), w], axis=1)

    def _samples_for_bounds(self) -> FloatArray:
        th = np.linspace(self.theta[0], self.theta[1], 721)
        pts = []
        for w in self.theta_dot:
            pts.append(np.stack([np.cos(th), np.sin(th), np.full_like(th, w)], axis=1))
        return np.concatenate(pts)

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """Box around the arc (both ends, interior extrema of cos and sin) times the speeds."""
        lo, hi = self.theta
        th = [lo, hi] + [k * math.pi / 2 for k in range(-8, 9) if lo <= k * math.pi / 2 <= hi]
        c, s = np.cos(th), np.sin(th)
        low = np.array([c.min(), s.min(), self.theta_dot[0]])
        high = np.array([c.max(), s.max(), self.theta_dot[1]])
        return low, high

    def max_distance_over_box(self, low: FloatArray, high: FloatArray) -> float:
        """An upper bound of the distance over a box.

        The distance to any one point of the set bounds the distance to the set, and the
        distance from a point to a box is maximised at a corner, so the minimum over set points
        of the corner maximum is an upper bound; we use a grid of 1442 set points.
        """
        lo, hi = self._check_box(low, high)
        corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T
        pts = self._samples_for_bounds()
        dmax = np.min(np.max(np.linalg.norm(corners[:, None, :] - pts[None], axis=2), axis=0))
        return float(dmax)

    def to_dict(self) -> dict[str, Any]:
        """JSON description."""
        return {
            "type": "pendulum_start",
            "theta": list(self.theta),
            "theta_dot": list(self.theta_dot),
        }

    def contains(self, x: ArrayLike) -> Any:
        """Membership up to 1e-9 (the set has no interior)."""
        xs, single = as_state_batch(x, 3)
        inside = self._signed_distance(xs) <= 1e-9
        return bool(inside[0]) if single else inside

    def describe(self) -> str:
        """``pendulum(theta=[lo, hi], theta_dot=[lo, hi])``."""
        th = ", ".join(f"{v:.4g}" for v in self.theta)
        w = ", ".join(f"{v:.4g}" for v in self.theta_dot)
        return f"pendulum(theta=[{th}], theta_dot=[{w}])"

    def __repr__(self) -> str:
        return f"PendulumStartSet(theta={self.theta}, theta_dot={self.theta_dot})"


def _pendulum_projection(
    region: PendulumStartSet, axes: AxesPair, margin: float
) -> list[Shape] | None:
    """Exact projections of the pendulum's start set (for :mod:`spt_dgpq.drawing`).

    An arc of the unit circle on ``(cos, sin)``; a rectangle (the ``cos`` or ``sin`` range
    times the speed range) on a plane with ``theta_dot``. The set inflated by a margin is
    sampled instead (``None``).
    """
    if margin > 0.0:
        return None
    th = np.linspace(region.theta[0], region.theta[1], 361)
    coords = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)
    i, j = axes
    if 2 not in axes:
        return [Polyline(coords[:, [i, j]] if th[0] < th[-1] else coords[:1, [i, j]])]
    c = i if j == 2 else j
    lo, hi = region.bounding_box()
    ranges = {c: (float(lo[c]), float(hi[c])), 2: region.theta_dot}
    return [Rect((ranges[i][0], ranges[j][0]), (ranges[i][1], ranges[j][1]))]


register_projection(PendulumStartSet, _pendulum_projection)


BoundsArg = tuple[ArrayLike, ArrayLike] | None
"""``(low, high)`` corners of the state region ``S`` (leaving it ends the episode), or ``None``."""


def _bounds(spec: BoundsArg) -> Box | None:
    if spec is None:
        return None
    if not isinstance(spec, (tuple, list)) or len(spec) != 2:
        raise ConfigError(f"state_bounds: expected (low, high) corners or None (got {spec!r})")
    return Box(spec[0], spec[1])


class DCMotorEnv(ReachAvoidEnv):
    """DC motor position (``spt_dgpq/DCMotor-v0``): drive the angle to ``pi/2`` rad.

    ## Dynamics
    :func:`dc_motor_system` (exact ZOH at ``dt``), state ``[theta, theta_dot, i]``, input V.

    ## Task (paper section VI-C)
    Initial box ``[0, -1, -1] .. [pi, 1, 1]``; target ball radius 0.5 at ``[pi/2, 0, 0]``;
    unsafe ball radius 0.2 at ``[pi/4, 0, 0]``; ``dt = 0.05`` s; ``T = 100``; actions
    ``{-10, -5, -2, 2, 5, 10}`` V.
    """

    def __init__(
        self,
        dt: float = 0.05,
        horizon: int = 100,
        actions: ArrayLike = (-10.0, -5.0, -2.0, 2.0, 5.0, 10.0),
        initial_low: ArrayLike = (0.0, -1.0, -1.0),
        initial_high: ArrayLike = (math.pi, 1.0, 1.0),
        target_center: ArrayLike = (math.pi / 2, 0.0, 0.0),
        target_radius: float = 0.5,
        unsafe_center: ArrayLike = (math.pi / 4, 0.0, 0.0),
        unsafe_radius: float = 0.2,
        safety_margin: float = 0.0,
        state_bounds: BoundsArg = None,
        motor: dict[str, float] | None = None,
        reward: RewardArg = "spt",
        reward_kwargs: dict[str, Any] | None = None,
        terminate_on_target: bool = True,
        render_mode: str | None = None,
    ) -> None:
        task = ReachAvoidTask(
            initial_set=Box(initial_low, initial_high),
            target=Ball(target_center, target_radius),
            unsafe=Ball(unsafe_center, unsafe_radius),
            horizon=horizon,
            safety_margin=safety_margin,
            state_bounds=_bounds(state_bounds),
        )
        super().__init__(
            dc_motor_system(dt=dt, **(motor or {})),
            task,
            actions,
            reward=reward,
            reward_kwargs=reward_kwargs,
            terminate_on_target=terminate_on_target,
            render_mode=render_mode,
        )


class AircraftPitchEnv(ReachAvoidEnv):
    r"""Aircraft pitch (``spt_dgpq/AircraftPitch-v0``): bring ``[alpha, q, theta]`` to 0.

    ## Dynamics
    :func:`aircraft_pitch_system` (CTMS, exact ZOH at ``dt``), input elevator deflection.

    ## Task (paper section VI-C)
    Initial set ``[-1, 0, 0] .. [1, 0, 0]`` (a segment in ``alpha``); target ball radius 0.5
    at the origin; unsafe ball radius 0.1 at ``[0.7, 0, 0]``; ``dt = 0.05`` s; ``T = 30``;
    actions ``{-10, 0, 10}``. Starts inside the target (``|alpha| <= 0.5``) or the unsafe ball
    (``alpha`` in ``[0.6, 0.8]``) are rejected (the paper starts in ``S_safe \\ S_target``).
    """

    def __init__(
        self,
        dt: float = 0.05,
        horizon: int = 30,
        actions: ArrayLike = (-10.0, 0.0, 10.0),
        initial_low: ArrayLike = (-1.0, 0.0, 0.0),
        initial_high: ArrayLike = (1.0, 0.0, 0.0),
        target_center: ArrayLike = (0.0, 0.0, 0.0),
        target_radius: float = 0.5,
        unsafe_center: ArrayLike = (0.7, 0.0, 0.0),
        unsafe_radius: float = 0.1,
        safety_margin: float = 0.0,
        state_bounds: BoundsArg = None,
        reward: RewardArg = "spt",
        reward_kwargs: dict[str, Any] | None = None,
        terminate_on_target: bool = True,
        render_mode: str | None = None,
    ) -> None:
        task = ReachAvoidTask(
            initial_set=Box(initial_low, initial_high),
            target=Ball(target_center, target_radius),
            unsafe=Ball(unsafe_center, unsafe_radius),
            horizon=horizon,
            safety_margin=safety_margin,
            state_bounds=_bounds(state_bounds),
        )
        super().__init__(
            aircraft_pitch_system(dt=dt),
            task,
            actions,
            reward=reward,
            reward_kwargs=reward_kwargs,
            terminate_on_target=terminate_on_target,
            render_mode=render_mode,
        )


_PENDULUM_VARIANTS: dict[str, dict[str, Any]] = {
    # feasible reading (default): Gymnasium-style reset range th0 ~ U[-pi/4, pi/4] at rest,
    # horizon 30 (every admissible start needs 24-26 steps; see docs/benchmarks.md)
    "feasible": {
        "initial_theta": (-math.pi / 4, math.pi / 4),
        "initial_theta_dot": (0.0, 0.0),
        "horizon": 30,
    },
    # the paper's literal setting: the single start th0 = pi/4 at rest and T = 20
    # (the target is provably unreachable within 20 steps from there)
    "paper": {
        "initial_theta": (math.pi / 4, math.pi / 4),
        "initial_theta_dot": (0.0, 0.0),
        "horizon": 20,
    },
}


class InvertedPendulumEnv(ReachAvoidEnv):
    """Inverted pendulum swing-up (``spt_dgpq/InvertedPendulum-v0``), Gymnasium Pendulum-v1.

    ## Dynamics
    :class:`~spt_dgpq.envs.dynamics.PendulumDynamics` (g = 10, m = l = 1, dt = 0.05, speed
    clipped to 8 rad/s) on the observation ``[cos th, sin th, thdot]``.

    ## Task
    Target ball radius 0.5 at ``[1, 0, 0]`` (upright, at rest); unsafe ball radius 0.1 at
    ``[0, 1, 3]``; actions ``{-1, 1}`` N m. ``variant="feasible"`` (default): starts
    ``th0 ~ U[-pi/4, pi/4]``, ``thdot0 = 0`` outside the target, ``T = 30``.
    ``variant="paper"``: the literal single start ``th0 = pi/4`` at rest with ``T = 20``
    (infeasible: the earliest entry is at step 24). Explicit ``initial_theta``,
    ``initial_theta_dot`` or ``horizon`` override the variant.
    """

    def __init__(
        self,
        variant: Literal["feasible", "paper"] = "feasible",
        initial_theta: Sequence[float] | None = None,
        initial_theta_dot: Sequence[float] | None = None,
        horizon: int | None = None,
        dt: float = 0.05,
        actions: ArrayLike = (-1.0, 1.0),
        target_center: ArrayLike = (1.0, 0.0, 0.0),
        target_radius: float = 0.5,
        unsafe_center: ArrayLike = (0.0, 1.0, 3.0),
        unsafe_radius: float = 0.1,
        safety_margin: float = 0.0,
        g: float = 10.0,
        max_speed: float = 8.0,
        reward: RewardArg = "spt",
        reward_kwargs: dict[str, Any] | None = None,
        terminate_on_target: bool = True,
        render_mode: str | None = None,
    ) -> None:
        if variant not in _PENDULUM_VARIANTS:
            raise ConfigError(
                f"variant: must be one of {sorted(_PENDULUM_VARIANTS)} (got {variant!r})"
            )
        base = _PENDULUM_VARIANTS[variant]
        self.variant = variant
        task = ReachAvoidTask(
            initial_set=PendulumStartSet(
                initial_theta if initial_theta is not None else base["initial_theta"],
                initial_theta_dot if initial_theta_dot is not None else base["initial_theta_dot"],
            ),
            target=Ball(target_center, target_radius),
            unsafe=Ball(unsafe_center, unsafe_radius),
            horizon=horizon if horizon is not None else base["horizon"],
            safety_margin=safety_margin,
        )
        super().__init__(
            PendulumDynamics(g=g, dt=dt, max_speed=max_speed),
            task,
            actions,
            reward=reward,
            reward_kwargs=reward_kwargs,
            terminate_on_target=terminate_on_target,
            render_mode=render_mode,
        )
