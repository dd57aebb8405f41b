"""Dynamics: a small step-function protocol, exact-ZOH linear systems and the pendulum.

The learner never sees these models (the paper's dynamics are *unknown*); they are what the
environments simulate and what the exact oracle searches over.

A system whose class is defined outside ``spt_dgpq`` is *user code*: the env and the oracle
call it through :func:`user_step` / :func:`user_step_batch` (copies of the inputs; an
exception, a wrong shape or a NaN/inf next state is a one-line :class:`~spt_dgpq.ConfigError`
naming the class and the method; in the env, NaN/inf is an error only for a system built from
a task file, others end the episode as ``"non_finite"``), the library's own systems directly.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._checks import as_real_array
from spt_dgpq._errors import ConfigError

__all__ = [
    "NON_FINITE_ENDS_EPISODE",
    "Dynamics",
    "LinearSystem",
    "MaxStepDynamics",
    "PendulumDynamics",
    "StepBoxDynamics",
    "as_control",
    "call_user",
    "checked_next_state",
    "is_user_dynamics",
    "user_finite_mode",
    "user_step",
    "user_step_batch",
]

FloatArray = NDArray[np.float64]


@runtime_checkable
class Dynamics(Protocol):
    """A deterministic discrete-time system ``x_{k+1} = f(x_k, u_k)``.

    Implementations provide ``state_dim``, ``control_dim``, ``dt`` (seconds per step) and
    ``step`` for one state; ``step_batch`` maps ``(n, d)`` states and ``(n, m)`` controls to
    ``(n, d)`` next states (used by the oracle).

    Optional step-bound declarations (not part of this protocol: a class without them is
    still a ``Dynamics``). The exact oracle (:mod:`spt_dgpq.oracle`) turns them into
    an admissible reach-time lower bound and then *proves* minimum reach times for the
    system; without them its answers for a user system are upper bounds (``proved=False``)
    unless the search is exhaustive. Both must be *sound* for every state and every control
    of the action set, including the rounding of ``step`` (pad outward); the oracle
    spot-checks them on sample states and rejects a violated declaration with a
    :class:`~spt_dgpq.ConfigError`, but cannot verify them everywhere.

    * ``max_step`` (attribute or property): ``(d,)`` non-negative numbers (``inf`` allowed)
      with ``|step(x, u)[i] - x[i]| <= max_step[i]`` for all ``x`` and ``u``
      (:class:`MaxStepDynamics`).
    * ``max_step_norms`` (attribute or property): pairs ``(coordinates, bound)`` with
      ``|step(x, u)[coordinates] - x[coordinates]|_2 <= bound``, e.g. ``[((0, 1), v * dt)]``
      for a vehicle of speed ``v`` whose position is ``x[0:2]``. For a group of two
      coordinates the oracle also bounds the length of a path around box obstacles (and,
      for a 2-D state, ball obstacles) in that plane.
    * ``step_box(low, high, u) -> (low2, high2)``: an interval enclosure of the step, batched
      like ``step_batch``. For ``(n, d)`` arrays ``low <= high`` and ``(n, m)`` controls ``u``
      (rows of the action set), it returns two ``(n, d)`` arrays with
      ``low2[r] <= step(x, u[r]) <= high2[r]`` for every ``x`` in the box
      ``[low[r], high[r]]`` (:class:`StepBoxDynamics`). A Lipschitz constant ``L`` of the step
      in the max-norm gives one: ``step(c, u) +- (L * max(high - low) / 2 + pad)`` around
      the box centre ``c``.

    The oracle combines every declaration it finds (the largest of their bounds).

    ``step`` and ``step_batch`` must return finite next states (the oracle refuses NaN and
    inf); they are given copies of the states and controls, so writing into their arguments
    has no effect outside.
    """

    @property
    def state_dim(self) -> int:
        """State dimension ``d``."""
        ...

    @property
    def control_dim(self) -> int:
        """Control dimension ``m``."""
        ...

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        ...

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """One step from state ``(d,)`` under a held control ``(m,)``; returns ``(d,)``."""
        ...

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step: ``(n, d)`` states, ``(n, m)`` controls -> ``(n, d)``."""
        ...


@runtime_checkable
class MaxStepDynamics(Dynamics, Protocol):
    """A :class:`Dynamics` declaring a per-coordinate bound on the change in one step.

    ``|step(x, u)[i] - x[i]| <= max_step[i]`` for every state ``x`` and every control ``u`` of
    the action set (``inf``: no bound for that coordinate). Optional; see :class:`Dynamics`.
    """

    @property
    def max_step(self) -> ArrayLike:
        """``(d,)`` non-negative bounds on ``|x' - x|`` per coordinate."""
        ...


@runtime_checkable
class StepBoxDynamics(Dynamics, Protocol):
    """A :class:`Dynamics` declaring an interval enclosure of its step.

    Optional; see :class:`Dynamics`.
    """

    def step_box(
        self, low: FloatArray, high: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Bounds ``(low2, high2)`` ``(n, d)`` of ``step(x, u[r])`` over the boxes ``[low, high]``.

        Args:
            low: ``(n, d)`` lower corners.
            high: ``(n, d)`` upper corners (``>= low``).
            u: ``(n, m)`` controls, each a row of the action set.

        Returns:
            ``(low2, high2)`` with ``low2[r] <= step(x, u[r]) <= high2[r]`` for every ``x`` in
            ``[low[r], high[r]]``.
        """
        ...


def as_control(actions: ArrayLike, control_dim: int) -> FloatArray:
    """Normalise a discrete action set to shape ``(k, control_dim)``.

    Raises:
        ConfigError: Empty, non-finite or wrongly shaped action sets.
    """
    try:
        arr = as_real_array(actions, "actions")
    except ConfigError as exc:
        raise ConfigError(f"{exc}; pass a list of control values") from None
    if arr.ndim == 1 and control_dim > 1:
        raise ConfigError(
            f"actions: the plant has {control_dim} inputs, so pass a (k, {control_dim}) array, "
            f"one row per action (got a flat list of {arr.size} numbers)"
        )
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ConfigError(f"actions: expected shape (k,) or (k, m), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ConfigError("actions: the action set is empty; pass e.g. [-1.0, 1.0]")
    if arr.shape[1] != control_dim:
        raise ConfigError(
            f"actions: each action needs {control_dim} control value(s), got {arr.shape[1]}"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigError("actions: contains NaN or inf; pass finite control values")
    if len({tuple(a) for a in arr.tolist()}) != arr.shape[0]:
        raise ConfigError("actions: contains duplicates; list each control value once")
    return arr


class LinearSystem:
    """Continuous LTI model ``x' = A x + B u`` discretised once by exact zero-order hold.

    ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] * dt)``, exact for piecewise-constant
    inputs (the control is held for one step of ``dt`` seconds).

    Args:
        A: ``(d, d)`` state matrix.
        B: ``(d, m)`` (or ``(d,)`` for one input) input matrix.
        dt: Sampling period (s), ``> 0``.
    """

    def __init__(self, A: ArrayLike, B: ArrayLike, dt: float) -> None:
        a = np.asarray(A, dtype=np.float64)
        b = np.asarray(B, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
            raise ConfigError(f"A: must be a square (d, d) matrix (got shape {a.shape})")
        if b.ndim == 1:
            b = b[:, None]
        if b.ndim != 2 or b.shape[0] != a.shape[0]:
            raise ConfigError(
                f"B: must have shape ({a.shape[0]}, m) to match A (got {np.asarray(B).shape})"
            )
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ConfigError("A: A and B must be finite")
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt: must be > 0 seconds (got {dt!r}); pass e.g. 0.05")
        self.A = a
        self.B = b
        self._dt = float(dt)
        d, m = int(b.shape[0]), int(b.shape[1])
        aug = np.zeros((d + m, d + m))
        aug[:d, :d] = a
        aug[:d, d:] = b
        with np.errstate(all="ignore"):
            phi = scipy.linalg.expm(aug * self._dt)
        if not np.all(np.isfinite(phi)):
            raise ConfigError(
                f"dt: the zero-order hold of A and B over dt = {self._dt} s is not finite "
                "(expm(A dt) overflows), so every step would leave the float range; pass a "
                "smaller dt, e.g. 0.05"
            )
        self.Ad: FloatArray = np.ascontiguousarray(phi[:d, :d])
        self.Bd: FloatArray = np.ascontiguousarray(phi[:d, d:])
        self._d = d
        self._m = m

    @property
    def state_dim(self) -> int:
        """State dimension ``d``."""
        return self._d

    @property
    def control_dim(self) -> int:
        """Control dimension ``m``."""
        return self._m

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        return self._dt

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """``Ad x + Bd u`` for one state."""
        out: FloatArray = self.Ad @ x + self.Bd @ u
        return out

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """``x Ad^T + u Bd^T`` for a batch."""
        out: FloatArray = x @ self.Ad.T + u @ self.Bd.T
        return out

    def __repr__(self) -> str:
        return f"LinearSystem(d={self._d}, m={self._m}, dt={self._dt})"


class PendulumDynamics:
    """Gymnasium ``Pendulum-v1`` dynamics on the observation ``[cos th, sin th, thdot]``.

    Same update as Gymnasium (semi-implicit Euler): with ``th = atan2(sin, cos)``,
    ``thdot' = clip(thdot + (3 g / (2 l) sin th + 3 / (m l^2) u) dt, -max_speed, max_speed)``,
    ``th' = th + thdot' dt``; the torque is clipped to ``[-max_torque, max_torque]``.
    ``th = 0`` is upright, angles in rad, speeds in rad/s, torque in N m.

    Working on the observation (not on the unwrapped angle) makes the task sets of the paper,
    which live in observation space, apply directly; ``cos``/``sin`` are ``2 pi``-periodic so
    trajectories equal Gymnasium's up to floating-point rounding.
    """

    def __init__(
        self,
        g: float = 10.0,
        m: float = 1.0,
        length: float = 1.0,
        dt: float = 0.05,
        max_speed: float = 8.0,
        max_torque: float = 2.0,
    ) -> None:
        for name, v in (("g", g), ("m", m), ("length", length), ("dt", dt)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name}: must be > 0 (got {v})")
        if not (max_speed > 0 and max_torque > 0):
            raise ConfigError("max_speed: max_speed and max_torque must be > 0")
        self.g, self.m, self.length = float(g), float(m), float(length)
        self._dt = float(dt)
        self.max_speed = float(max_speed)
        self.max_torque = float(max_torque)
        self._ka = 3.0 * self.g / (2.0 * self.length)
        self._kb = 3.0 / (self.m * self.length**2)

    @property
    def state_dim(self) -> int:
        """3: ``[cos th, sin th, thdot]``."""
        return 3

    @property
    def control_dim(self) -> int:
        """1: the torque."""
        return 1

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        return self._dt

    def step_angle(
        self, th: FloatArray, thdot: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The Gymnasium update on angles (vectorised); returns ``(th', thdot')``."""
        uc = np.clip(u, -self.max_torque, self.max_torque)
        new_thdot = thdot + (self._ka * np.sin(th) + self._kb * uc) * self._dt
        new_thdot = np.clip(new_thdot, -self.max_speed, self.max_speed)
        return th + new_thdot * self._dt, new_thdot

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """One step on ``[cos, sin, thdot]``."""
        th = math.atan2(x[1], x[0])
        uc = min(max(float(u[0]), -self.max_torque), self.max_torque)
        thdot = float(x[2]) + (self._ka * math.sin(th) + self._kb * uc) * self._dt
        thdot = min(max(thdot, -self.max_speed), self.max_speed)
        th = th + thdot * self._dt
        return np.array([math.cos(th), math.sin(th), thdot])

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step."""
        th = np.arctan2(x[:, 1], x[:, 0])
        th2, thd2 = self.step_angle(th, x[:, 2], u[:, 0])
        return np.stack([np.cos(th2), np.sin(th2), thd2], axis=1)

    def __repr__(self) -> str:
        return f"PendulumDynamics(g={self.g}, dt={self._dt}, max_speed={self.max_speed})"


# ---------------------------------------------------------------------- calling user code
# A system whose class is not the library's is *user code*: its calls go through the guards
# below (copies of the inputs, exceptions and malformed or non-finite output as one-line
# ConfigErrors naming the class and the method). The library's own systems are called
# directly (the env step and the oracle are hot paths).


#: A user system's class attribute: ``True`` declares its NaN/inf states a failure of the
#: plant (the episode ends, ``termination_reason = "non_finite"``) instead of an error.
NON_FINITE_ENDS_EPISODE = "non_finite_ends_episode"


def is_user_dynamics(dyn: object) -> bool:
    """Whether ``dyn``'s class is user code (defined outside ``spt_dgpq``), so calls are guarded."""
    return not str(getattr(type(dyn), "__module__", "")).startswith("spt_dgpq.")


def user_finite_mode(dyn: object) -> bool | None:
    """How the env calls ``dyn`` (``None``: directly, a library system).

    User code goes through :func:`user_step` (copies in, one-line errors): ``True`` if its
    states must be finite (the default), ``False`` if it sets :data:`NON_FINITE_ENDS_EPISODE`.
    """
    if not is_user_dynamics(dyn):
        return None
    return not bool(getattr(dyn, NON_FINITE_ENDS_EPISODE, False))


def _shown(arr: ArrayLike) -> str:
    """A short one-line rendering of a state or a control."""
    text = " ".join(str(np.asarray(arr).tolist()).split())
    return text if len(text) <= 120 else text[:117] + "..."


def call_user(dyn: object, method: str, where: str, *args: Any) -> Any:
    """``dyn.<method>(*args)``; an exception (or ``SystemExit``) becomes one ConfigError line.

    ``KeyboardInterrupt`` still interrupts. ``where`` says at which inputs (for the message).

    Raises:
        ConfigError: ``dynamics: <Class>.<method> raised <Type>: <message> (<where>)``.
    """
    try:
        return getattr(dyn, method)(*args)
    except (Exception, SystemExit) as exc:
        text = " ".join(str(exc).split())
        text = text if len(text) <= 200 else text[:197] + "..."
        hint = "; user code must not exit the process" if isinstance(exc, SystemExit) else ""
        raise ConfigError(
            f"dynamics: {type(dyn).__name__}.{method} raised {type(exc).__name__}: {text} "
            f"({where}){hint}"
        ) from exc


def checked_next_state(nxt: Any, dyn: object, shape: tuple[int, ...]) -> FloatArray:
    """The output of ``dyn.step`` as a fresh float64 array of ``shape``, or a ConfigError."""
    name = type(dyn).__name__
    if not isinstance(nxt, np.ndarray):
        raise ConfigError(
            f"dynamics: {name}.step returned {type(nxt).__name__}, not a numpy array of "
            f"shape {shape}; return the next state as an array"
        )
    if nxt.shape != shape or not (
        np.issubdtype(nxt.dtype, np.floating) or np.issubdtype(nxt.dtype, np.integer)
    ):
        raise ConfigError(
            f"dynamics: {name}.step returned an array of shape {nxt.shape} and dtype "
            f"{nxt.dtype}, expected real values of shape {shape}"
        )
    out: FloatArray = nxt.astype(np.float64)
    return out


def _non_finite(dyn: object, method: str, y: FloatArray, x: FloatArray, u: FloatArray) -> str:
    return (
        f"dynamics: {type(dyn).__name__}.{method} returned a next state that is not finite "
        f"({_shown(y)}) at x = {_shown(x)}, u = {_shown(u)}; the dynamics must return finite "
        "numbers (NaN and inf are not states)"
    )


def user_step(dyn: Dynamics, x: FloatArray, u: FloatArray, finite: bool = True) -> FloatArray:
    """``dyn.step(x, u)`` for user code: copies in, a checked ``(d,)`` float64 array out.

    Args:
        dyn: A user system (:func:`is_user_dynamics`).
        x: State ``(d,)`` (not modified, whatever ``step`` does).
        u: Control ``(m,)`` (not modified).
        finite: Refuse NaN or inf in the next state.

    Raises:
        ConfigError: ``step`` raised, returned no ``(d,)`` real array, or (``finite``) a
            non-finite one; naming the class, the method, the state and the control.
    """
    where = f"at x = {_shown(x)}, u = {_shown(u)}"
    nxt = checked_next_state(call_user(dyn, "step", where, x.copy(), u.copy()), dyn, x.shape)
    if finite and not np.all(np.isfinite(nxt)):
        raise ConfigError(_non_finite(dyn, "step", nxt, x, u))
    return nxt


def user_step_batch(dyn: Dynamics, xs: FloatArray, us: FloatArray, copy: bool = True) -> FloatArray:
    """``dyn.step_batch(xs, us)`` for user code: a checked finite ``(n, d)`` float64 array.

    Args:
        dyn: A user system (:func:`is_user_dynamics`).
        xs: States ``(n, d)``.
        us: Controls ``(n, m)``.
        copy: Pass copies (``False`` when the caller made the arrays for this call only).

    Raises:
        ConfigError: ``step_batch`` raised, returned something that is not ``(n, d)`` real
            numbers, or NaN/inf (naming the class, the method and the first bad row).
    """
    n, d = xs.shape
    name = type(dyn).__name__
    where = f"on a batch of {n} states"
    out = call_user(dyn, "step_batch", where, *((xs.copy(), us.copy()) if copy else (xs, us)))
    try:
        if np.iscomplexobj(out):
            raise TypeError("complex")
        ys = np.array(out, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(
            f"dynamics: {name}.step_batch returned {type(out).__name__}, not real numbers of "
            f"shape (n_states, state_dim) = ({n}, {d}); return the next states as an array"
        ) from None
    if ys.shape != (n, d):
        raise ConfigError(
            f"dynamics: {name}.step_batch returned shape {ys.shape}; expected "
            f"(n_states, state_dim) = ({n}, {d}) (one next state per row of x)"
        )
    ok = np.isfinite(ys)
    if not ok.all():
        r = int(np.flatnonzero(~ok.all(axis=1))[0])
        raise ConfigError(_non_finite(dyn, "step_batch", ys[r], xs[r], us[r]))
    return ys
