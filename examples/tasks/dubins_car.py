"""A user-written nonlinear system: the Dubins car, with a declared step bound.

State ``(x, y, heading)`` (m, m, rad; the heading wrapped to ``[-pi, pi)``), constant forward
speed ``v``, control the turn rate ``w`` (rad/s), held for one step of ``dt`` seconds.

Integration is **exact** for the held turn rate (the car drives along a circular arc; for
``w = 0`` a straight segment): the position moves by the arc's chord,
``c(w) = v dt sinc(w dt / 2)`` with ``sinc(a) = sin(a) / a``, in the direction of the mean
heading ``heading + w dt / 2``, which equals
``x' = x + (v / w) (sin(heading + w dt) - sin(heading))`` and
``y' = y - (v / w) (cos(heading + w dt) - cos(heading))``.

The class declares the three optional step bounds of :class:`spt_dgpq.envs.Dynamics`, so that the
exact oracle can prove minimum reach times for it:

* ``max_step``: ``|dx|, |dy| <= v dt`` (a chord is never longer than its arc), no bound
  on the heading (``inf``: the wrap can jump);
* ``max_step_norms``: ``|(dx, dy)| <= v dt`` (the same, in the Euclidean norm; this lets
  the oracle route around obstacles in the plane);
* ``step_box``: an interval enclosure of one step over a box of states (the ranges of
  ``cos`` and ``sin`` over the mean-heading interval, and the wrapped heading interval),
  padded outward for rounding.

Use it as ``ReachAvoidEnv(DubinsCar(speed=1.0, dt=0.1), task, actions=[-2.0, 0.0, 2.0])``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["DubinsCar"]

FloatArray = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi
_PAD = 1e-9  # outward padding of the enclosure (covers the rounding of step)


def _contains_angle(lo: FloatArray, hi: FloatArray, p: float) -> NDArray[np.bool_]:
    """Whether ``[lo, hi]`` contains ``p + 2 k pi`` for some integer ``k``."""
    out: NDArray[np.bool_] = np.ceil((lo - p) / _TWO_PI) <= np.floor((hi - p) / _TWO_PI)
    return out


def _cos_range(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Exact range of ``cos`` over the intervals ``[lo, hi]`` (elementwise)."""
    ca, cb = np.cos(lo), np.cos(hi)
    c_lo = np.where(_contains_angle(lo, hi, math.pi), -1.0, np.minimum(ca, cb))
    c_hi = np.where(_contains_angle(lo, hi, 0.0), 1.0, np.maximum(ca, cb))
    return c_lo, c_hi


class DubinsCar:
    """Dubins car ``x' = v cos(heading), y' = v sin(heading), heading' = w``, exact arcs.

    Args:
        speed: Forward speed ``v`` (m/s), ``> 0``.
        dt: Sampling period (s), ``> 0``.
    """

    def __init__(self, speed: float = 1.0, dt: float = 0.1) -> None:
        """Store the speed and the period (validated)."""
        for name, value in (("speed", speed), ("dt", dt)):
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0
            ):
                raise ValueError(f"{name}: must be a finite number > 0 (got {value!r})")
        self.speed = float(speed)
        self._dt = float(dt)

    @property
    def state_dim(self) -> int:
        """3: ``(x, y, heading)``."""
        return 3

    @property
    def control_dim(self) -> int:
        """1: the turn rate."""
        return 1

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        return self._dt

    def _chord(self, w: FloatArray) -> FloatArray:
        """Chord length ``v dt sinc(w dt / 2)`` of the arc driven at turn rate ``w``."""
        out: FloatArray = self.speed * self._dt * np.sinc(w * self._dt / _TWO_PI)
        return out

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step: ``(n, 3)`` states, ``(n, 1)`` turn rates -> ``(n, 3)``."""
        x = np.asarray(x, dtype=np.float64)
        w = np.asarray(u, dtype=np.float64)[:, 0]
        mid = x[:, 2] + 0.5 * w * self._dt
        chord = self._chord(w)
        heading = np.mod(x[:, 2] + w * self._dt + math.pi, _TWO_PI) - math.pi
        return np.stack(
            [x[:, 0] + chord * np.cos(mid), x[:, 1] + chord * np.sin(mid), heading], axis=1
        )

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """One step (the same arithmetic as :meth:`step_batch`)."""
        xs = np.asarray(x, dtype=np.float64)[None, :]
        us = np.asarray(u, dtype=np.float64).reshape(1, 1)
        out: FloatArray = self.step_batch(xs, us)[0]
        return out

    # ------------------------------------------------------------------ declared bounds
    @property
    def max_step(self) -> FloatArray:
        """``(v dt, v dt, inf)``: bounds on ``|x' - x|`` per coordinate in one step.

        The heading gets none: wrapping a heading given outside ``[-pi, pi)`` can move it by
        any multiple of ``2 pi``.
        """
        vdt = self.speed * self._dt
        return np.array([vdt, vdt, math.inf])

    @property
    def max_step_norms(self) -> list[tuple[tuple[int, ...], float]]:
        """``[((0, 1), v dt)]``: the position moves at most ``v dt`` (Euclidean) per step."""
        return [((0, 1), self.speed * self._dt)]

    def step_box(
        self, low: FloatArray, high: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Interval enclosure of :meth:`step` over the boxes ``[low, high]`` ``(n, 3)``.

        ``u`` holds one turn rate per row ``(n, 1)``. The mean heading ranges over
        ``[low_h, high_h] + w dt / 2``; the position moves by the (non-negative) chord times
        the range of ``cos`` / ``sin`` there. The new heading interval is wrapped to
        ``[-pi, pi)``; one that straddles the cut becomes ``[-pi, pi]``.
        """
        w = np.asarray(u, dtype=np.float64)[:, 0]
        chord = self._chord(w)
        m_lo = low[:, 2] + 0.5 * w * self._dt
        m_hi = high[:, 2] + 0.5 * w * self._dt
        c_lo, c_hi = _cos_range(m_lo, m_hi)
        s_lo, s_hi = _cos_range(m_lo - 0.5 * math.pi, m_hi - 0.5 * math.pi)  # sin = cos(. - pi/2)
        h_lo = low[:, 2] + w * self._dt
        h_hi = high[:, 2] + w * self._dt
        turns = np.floor((h_lo + math.pi) / _TWO_PI)  # wrap both ends by the same turn count
        h_lo = h_lo - turns * _TWO_PI
        h_hi = h_hi - turns * _TWO_PI
        # straddling the cut, or so close to it that the rounding of np.mod may cross it
        full = (h_hi >= math.pi - _PAD) | (h_lo <= -math.pi + _PAD) | (h_hi - h_lo >= _TWO_PI)
        h_lo = np.where(full, -math.pi, h_lo)
        h_hi = np.where(full, math.pi, h_hi)
        out_lo = np.stack([low[:, 0] + chord * c_lo, low[:, 1] + chord * s_lo, h_lo], axis=1)
        out_hi = np.stack([high[:, 0] + chord * c_hi, high[:, 1] + chord * s_hi, h_hi], axis=1)
        pad = _PAD * (1.0 + np.maximum(np.abs(out_lo), np.abs(out_hi)))
        return out_lo - pad, out_hi + pad

    def __repr__(self) -> str:
        """``DubinsCar(speed=..., dt=...)``."""
        return f"DubinsCar(speed={self.speed}, dt={self._dt})"
