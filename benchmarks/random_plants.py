"""User ``Dynamics`` classes of the random task generator (``benchmarks/random_tasks.py``).

Written from the equations of motion, only against the public ``Dynamics`` protocol
(``state_dim``, ``control_dim``, ``dt``, ``step``, ``step_batch``), exactly as a user of the
library would write them. They live in a module of their own, with no import beyond numpy, so
that the generator's runner can copy this file next to the task files it writes
(``code = "random_plants.py:Name"``, imported under the task-file trust rules of
``spt_dgpq.envs``) and a run is pinned to the code's hash.

* :class:`SwingPendulum`: point-mass pendulum (angle from hanging, wrapped), torque input;
* :class:`HillCar`: a car in a sinusoidal valley with an inelastic left wall (mountain car);
* :class:`Unicycle`: planar unicycle with speed and turn-rate inputs, exact arcs, declared
  step bounds (so the exact oracle proves optima);
* :class:`CartPole`: cart with a point-mass pole (hanging or inverted), horizontal force.

Every integrator is a fixed number of RK4 (or exact) sub-steps per held control, so ``step``
and ``step_batch`` give the same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["CartPole", "HillCar", "SwingPendulum", "Unicycle"]

FloatArray = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi


def _positive(name: str, value: float) -> float:
    """``value`` as a finite float ``> 0`` (``ValueError`` otherwise)."""
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and value > 0
    ):
        raise ValueError(f"{name}: must be a finite number > 0 (got {value!r})")
    return float(value)


def _nonneg(name: str, value: float) -> float:
    """``value`` as a finite float ``>= 0`` (``ValueError`` otherwise)."""
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
    ):
        raise ValueError(f"{name}: must be a finite number >= 0 (got {value!r})")
    return float(value)


def _wrap(angle: FloatArray) -> FloatArray:
    """Angles wrapped to ``[-pi, pi)`` (rad)."""
    out: FloatArray = np.mod(angle + math.pi, _TWO_PI) - math.pi
    return out


def _rk4(
    f: Callable[[FloatArray, FloatArray], FloatArray], x: FloatArray, u: FloatArray, h: float
) -> FloatArray:
    """One classical Runge-Kutta step of ``x' = f(x, u)`` with ``u`` held, step ``h`` (s)."""
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    out: FloatArray = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return out


class _Base:
    """Shared plumbing: ``dt``, ``control_dim``, ``step`` through ``step_batch``."""

    _dim = 0
    _controls = 1

    def __init__(self, dt: float, substeps: int) -> None:
        """Store the sampling period ``dt`` (s) and the sub-steps per period (>= 1)."""
        self._dt = _positive("dt", dt)
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps: must be an integer >= 1 (got {substeps!r})")
        self.substeps = substeps

    @property
    def state_dim(self) -> int:
        """State dimension ``d``."""
        return self._dim

    @property
    def control_dim(self) -> int:
        """Control dimension ``m``."""
        return self._controls

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        return self._dt

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:  # pragma: no cover
        """Vectorised step ``(n, d), (n, m) -> (n, d)`` (subclasses)."""
        raise NotImplementedError

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """One step (the same arithmetic as :meth:`step_batch`)."""
        xs = np.asarray(x, dtype=np.float64).reshape(1, self._dim)
        us = np.asarray(u, dtype=np.float64).reshape(1, self._controls)
        out: FloatArray = self.step_batch(xs, us)[0]
        return out


class SwingPendulum(_Base):
    """Point-mass pendulum ``m l^2 th'' = -m g l sin th - b th' + u``, th from hanging down.

    State ``(th, om)``: angle from the downward vertical (rad, wrapped to ``[-pi, pi)``;
    upright is ``+-pi``) and angular velocity (rad/s). Control: torque ``u`` (N m). With
    ``|u| < m g l`` the pendulum cannot be lifted directly: it must pump energy.

    Args:
        mass: Bob mass ``m`` (kg).
        length: Rod length ``l`` (m).
        gravity: ``g`` (m/s^2).
        damping: Viscous damping ``b`` (N m s / rad), >= 0.
        dt: Sampling period (s).
        substeps: RK4 sub-steps per period.
    """

    _dim = 2

    def __init__(
        self,
        mass: float = 1.0,
        length: float = 1.0,
        gravity: float = 9.81,
        damping: float = 0.0,
        dt: float = 0.05,
        substeps: int = 4,
    ) -> None:
        """Store the physical parameters (validated)."""
        super().__init__(dt, substeps)
        self.mass = _positive("mass", mass)
        self.length = _positive("length", length)
        self.gravity = _positive("gravity", gravity)
        self.damping = _nonneg("damping", damping)

    def _f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        inertia = self.mass * self.length**2
        th, om = x[:, 0], x[:, 1]
        acc = (-self.mass * self.gravity * self.length * np.sin(th) - self.damping * om) / inertia
        return np.stack([om, acc + u[:, 0] / inertia], axis=1)

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step: ``(n, 2)`` states, ``(n, 1)`` torques (N m) -> ``(n, 2)``."""
        y = np.asarray(x, dtype=np.float64).copy()
        uu = np.asarray(u, dtype=np.float64)
        h = self._dt / self.substeps
        for _ in range(self.substeps):
            y = _rk4(self._f, y, uu, h)
        y[:, 0] = _wrap(y[:, 0])
        return y

    def __repr__(self) -> str:
        """The constructor call."""
        return (
            f"SwingPendulum(mass={self.mass}, length={self.length}, gravity={self.gravity}, "
            f"damping={self.damping}, dt={self._dt}, substeps={self.substeps})"
        )


class HillCar(_Base):
    """A car in the valley of the terrain ``h(p) = H sin(k p)`` (mountain car).

    ``p'' = u - g H k cos(k p) - c p'`` (the along-track force per unit mass of a bead on
    the curve, small-slope form), state ``(p, v)`` (m, m/s), control ``u`` (m/s^2, a
    thrust per unit mass). An inelastic wall at ``p = wall`` stops the car (``p`` clipped,
    a negative ``v`` set to 0), as in Gymnasium's MountainCar. With ``|u| < g H k`` the car
    cannot climb the steepest slope directly: it must first back up the other side.

    Args:
        height: Hill amplitude ``H`` (m).
        wavenumber: ``k`` (rad/m); valley bottom at ``p = -pi / (2 k)``.
        wall: Left wall position (m).
        gravity: ``g`` (m/s^2).
        friction: Linear friction ``c`` (1/s), >= 0.
        dt: Sampling period (s).
        substeps: RK4 sub-steps per period (the wall is applied after each).
    """

    _dim = 2

    def __init__(
        self,
        height: float = 0.45,
        wavenumber: float = 3.0,
        wall: float = -1.2,
        gravity: float = 9.81,
        friction: float = 0.0,
        dt: float = 0.1,
        substeps: int = 4,
    ) -> None:
        """Store the terrain and the car's parameters (validated)."""
        super().__init__(dt, substeps)
        self.height = _positive("height", height)
        self.wavenumber = _positive("wavenumber", wavenumber)
        if isinstance(wall, bool) or not math.isfinite(wall):
            raise ValueError(f"wall: must be a finite number (got {wall!r})")
        self.wall = float(wall)
        self.gravity = _positive("gravity", gravity)
        self.friction = _nonneg("friction", friction)

    def _f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        p, v = x[:, 0], x[:, 1]
        slope = self.gravity * self.height * self.wavenumber * np.cos(self.wavenumber * p)
        return np.stack([v, u[:, 0] - slope - self.friction * v], axis=1)

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step: ``(n, 2)`` states, ``(n, 1)`` thrusts (m/s^2) -> ``(n, 2)``."""
        y = np.asarray(x, dtype=np.float64).copy()
        uu = np.asarray(u, dtype=np.float64)
        h = self._dt / self.substeps
        for _ in range(self.substeps):
            y = _rk4(self._f, y, uu, h)
            hit = y[:, 0] < self.wall
            y[:, 0] = np.where(hit, self.wall, y[:, 0])
            y[:, 1] = np.where(hit, np.maximum(y[:, 1], 0.0), y[:, 1])
        return y

    def __repr__(self) -> str:
        """The constructor call."""
        return (
            f"HillCar(height={self.height}, wavenumber={self.wavenumber}, wall={self.wall}, "
            f"gravity={self.gravity}, friction={self.friction}, dt={self._dt}, "
            f"substeps={self.substeps})"
        )


class Unicycle(_Base):
    """Unicycle ``x' = v cos th, y' = v sin th, th' = w``, integrated exactly (circular arcs).

    State ``(x, y, th)`` (m, m, rad wrapped to ``[-pi, pi)``). Controls: ``(v, w)`` (m/s,
    rad/s) with ``two_inputs``, else the turn rate ``w`` only at the fixed ``speed``. Declares
    ``max_step`` and ``max_step_norms`` (``|(dx, dy)| <= v_max dt``, a chord is never longer
    than its arc) so that the exact oracle can prove minimum reach times.

    Args:
        speed: Fixed forward speed (m/s) with one input; the largest speed of the action set
            (the declared bound) with two.
        two_inputs: Whether the speed is an input too.
        dt: Sampling period (s).
    """

    _dim = 3

    def __init__(self, speed: float = 1.0, two_inputs: bool = False, dt: float = 0.1) -> None:
        """Store the (largest) speed and the period (validated)."""
        super().__init__(dt, 1)
        self.speed = _positive("speed", speed)
        if not isinstance(two_inputs, bool):
            raise ValueError(f"two_inputs: must be true or false (got {two_inputs!r})")
        self.two_inputs = two_inputs
        self._controls = 2 if two_inputs else 1

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step: ``(n, 3)`` states, ``(n, m)`` controls -> ``(n, 3)``."""
        x = np.asarray(x, dtype=np.float64)
        uu = np.asarray(u, dtype=np.float64)
        if self.two_inputs:
            v = np.clip(uu[:, 0], 0.0, self.speed)
            w = uu[:, 1]
        else:
            v = np.full(x.shape[0], self.speed)
            w = uu[:, 0]
        mid = x[:, 2] + 0.5 * w * self._dt
        chord = v * self._dt * np.sinc(w * self._dt / _TWO_PI)
        heading = _wrap(x[:, 2] + w * self._dt)
        return np.stack(
            [x[:, 0] + chord * np.cos(mid), x[:, 1] + chord * np.sin(mid), heading], axis=1
        )

    @property
    def max_step(self) -> FloatArray:
        """``(v dt, v dt, inf)`` (+ rounding pad): per-coordinate step bounds (m, m, rad)."""
        vdt = self.speed * self._dt * (1.0 + 1e-12) + 1e-12
        return np.array([vdt, vdt, math.inf])

    @property
    def max_step_norms(self) -> list[tuple[tuple[int, ...], float]]:
        """``[((0, 1), v dt)]``: the position moves at most ``v dt`` (m) per step."""
        return [((0, 1), self.speed * self._dt * (1.0 + 1e-12) + 1e-12)]

    def __repr__(self) -> str:
        """The constructor call."""
        return f"Unicycle(speed={self.speed}, two_inputs={self.two_inputs}, dt={self._dt})"


class CartPole(_Base):
    """Cart (mass ``M``) with a point-mass pole (mass ``m``, length ``l``), force input.

    State ``(p, v, phi, om)``: cart position (m), velocity (m/s), pole angle (rad, from
    hanging down, or from upright with ``inverted``; not wrapped) and its rate (rad/s).
    Control: horizontal force ``F`` (N). Frictionless Lagrangian equations::

        p'' (M + m sin^2 phi) = F + m sin phi (l om^2 + s g cos phi)
        phi'' = -(p'' cos phi + s g sin phi) / l

    with ``s = +1`` hanging and ``s = -1`` inverted (``phi`` then measured from upright).

    Args:
        cart_mass: ``M`` (kg).
        pole_mass: ``m`` (kg).
        length: ``l`` (m).
        gravity: ``g`` (m/s^2).
        inverted: Whether the pole is balanced upright (unstable) instead of hanging.
        dt: Sampling period (s).
        substeps: RK4 sub-steps per period.
    """

    _dim = 4

    def __init__(
        self,
        cart_mass: float = 1.0,
        pole_mass: float = 0.1,
        length: float = 0.5,
        gravity: float = 9.81,
        inverted: bool = False,
        dt: float = 0.05,
        substeps: int = 4,
    ) -> None:
        """Store the parameters (validated)."""
        super().__init__(dt, substeps)
        self.cart_mass = _positive("cart_mass", cart_mass)
        self.pole_mass = _positive("pole_mass", pole_mass)
        self.length = _positive("length", length)
        self.gravity = _positive("gravity", gravity)
        if not isinstance(inverted, bool):
            raise ValueError(f"inverted: must be true or false (got {inverted!r})")
        self.inverted = inverted

    def _f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        s = -1.0 if self.inverted else 1.0
        m, big_m, ell, g = self.pole_mass, self.cart_mass, self.length, self.gravity
        v, phi, om = x[:, 1], x[:, 2], x[:, 3]
        sn, cs = np.sin(phi), np.cos(phi)
        acc = (u[:, 0] + m * sn * (ell * om**2 + s * g * cs)) / (big_m + m * sn**2)
        alpha = -(acc * cs + s * g * sn) / ell
        return np.stack([v, acc, om, alpha], axis=1)

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step: ``(n, 4)`` states, ``(n, 1)`` forces (N) -> ``(n, 4)``."""
        y = np.asarray(x, dtype=np.float64).copy()
        uu = np.asarray(u, dtype=np.float64)
        h = self._dt / self.substeps
        for _ in range(self.substeps):
            y = _rk4(self._f, y, uu, h)
        return y

    def __repr__(self) -> str:
        """The constructor call."""
        return (
            f"CartPole(cart_mass={self.cart_mass}, pole_mass={self.pole_mass}, "
            f"length={self.length}, gravity={self.gravity}, inverted={self.inverted}, "
            f"dt={self._dt}, substeps={self.substeps})"
        )
