"""Real plants nobody here wrote: Gymnasium's classic-control physics as user ``Dynamics``.

Each class owns one *unwrapped* Gymnasium environment, made once with ``gymnasium.make``. A
step sets ``env.unwrapped.state`` to the given state, calls ``env.unwrapped.step(action)`` and
reads ``env.unwrapped.state`` back, so the physics is Gymnasium's own code (nothing here
re-implements its equations) and a rollout equals Gymnasium's bit for bit.

* :class:`GymMountainCar`: ``MountainCar-v0``. State ``(position, velocity)`` (Gymnasium's
  units: position in ``[-1.2, 0.6]``, velocity in ``[-0.07, 0.07]`` per step), control the
  discrete action index ``0, 1, 2`` (push left, none, right), one step ``dt = 1.0`` (the
  plant has no physical time unit: one Gymnasium step).
* :class:`GymPendulum`: ``Pendulum-v1``. State ``(theta, theta_dot)`` (rad, rad/s), ``theta =
  0`` upright, wrapped to ``[-pi, pi)`` after each step (Gymnasium keeps it unwrapped; the
  dynamics are ``2 pi`` periodic, so wrapping only changes the last bits of later steps),
  control the torque (N m, clipped by Gymnasium to ``[-2, 2]``), ``dt = 0.05`` s.
* :class:`GymAcrobot`: ``Acrobot-v1``. State ``(theta1, theta2, dtheta1, dtheta2)`` (rad,
  rad, rad/s, rad/s) exactly as Gymnasium keeps it (angles wrapped to ``[-pi, pi]``, speeds
  clipped to ``4 pi`` and ``9 pi``), control the action index ``0, 1, 2`` (torque -1, 0,
  +1 N m on the second joint), ``dt = 0.2`` s.
* :class:`TipHeight`: the Acrobot's goal ``-cos(theta1) - cos(theta1 + theta2) >= threshold``
  as a user set type, registered as ``"tip_height"`` when this file is imported, so a task
  file names it as ``[target] type = "tip_height"``.

None of them declares step bounds: the exact oracle treats them as black boxes, and
``spt-dgpq compare`` / ``spt-dgpq oracle`` answer their starts with the grid solver
(``approximate``). Use them from a task file (``gym_mountain_car.toml``, ``gym_pendulum.toml``,
``gym_acrobot.toml`` next to this file)::

    spt-dgpq compare --task examples/tasks/gym_mountain_car.toml --max-nodes 200

or in Python: ``ReachAvoidEnv(GymMountainCar(), task, actions=[0.0, 1.0, 2.0])``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.acrobot import AcrobotEnv
from numpy.typing import ArrayLike, NDArray

from spt_dgpq import ConfigError
from spt_dgpq.sets import SetBase, register_set_type

__all__ = ["GymAcrobot", "GymMountainCar", "GymPendulum", "TipHeight", "wrap_angle"]

FloatArray = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi


def _one_control(u: ArrayLike, owner: str) -> float:
    """The single finite control value of ``u`` (shape ``(1,)``).

    Raises:
        ValueError: Another shape, or NaN / inf.
    """
    arr = np.asarray(u, dtype=np.float64).reshape(-1)
    if arr.shape != (1,) or not math.isfinite(float(arr[0])):
        raise ValueError(f"{owner}: expected one finite control value, got {arr.tolist()}")
    return float(arr[0])


def _action_index(u: ArrayLike, owner: str, meaning: str) -> int:
    """The Gymnasium action index ``0, 1, 2`` that the control ``u`` holds.

    Raises:
        ValueError: Anything but (a float equal to) 0, 1 or 2.
    """
    value = _one_control(u, owner)
    index = round(value)
    if index not in (0, 1, 2) or abs(value - index) > 1e-9:
        raise ValueError(
            f"{owner}: the control is Gymnasium's discrete action index 0, 1 or 2 ({meaning}); "
            f"got {value!r}: use actions = [0.0, 1.0, 2.0]"
        )
    return index


class _GymPlant:
    """One unwrapped Gymnasium env stepped from a given state (the shared machinery).

    Subclasses set :attr:`env_id`, :attr:`_dim` and :meth:`_action`; :meth:`_after` may
    post-process the state Gymnasium returns.
    """

    env_id = ""
    _dim = 0

    def __init__(self, **make_kwargs: Any) -> None:
        """Make the env (``gymnasium.make(env_id, **make_kwargs)``) and keep it unwrapped."""
        self._make_kwargs = dict(make_kwargs)
        self._env: Any = gym.make(self.env_id, **make_kwargs).unwrapped
        self._env.reset(seed=0)  # seeds its generator; the state is set before every step

    @property
    def state_dim(self) -> int:
        """The state dimension ``d``."""
        return self._dim

    @property
    def control_dim(self) -> int:
        """1: one control value (an action index or a torque)."""
        return 1

    def _action(self, u: FloatArray) -> Any:
        """The Gymnasium action for the control ``u``."""
        raise NotImplementedError

    def _after(self, state: FloatArray) -> FloatArray:
        """The state returned to the library (default: Gymnasium's, unchanged)."""
        return state

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """One Gymnasium step from state ``x`` ``(d,)`` under control ``u`` ``(1,)``.

        Returns:
            The next state ``(d,)`` as float64.

        Raises:
            ValueError: A control the plant does not accept.
        """
        action = self._action(u)
        self._env.state = np.array(x, dtype=np.float64).reshape(self._dim)
        self._env.step(action)
        return self._after(np.array(self._env.state, dtype=np.float64).reshape(self._dim))

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Row-wise :meth:`step`: ``(n, d)`` states, ``(n, 1)`` controls -> ``(n, d)``."""
        xs = np.asarray(x, dtype=np.float64).reshape(-1, self._dim)
        us = np.asarray(u, dtype=np.float64).reshape(xs.shape[0], self.control_dim)
        out = np.empty_like(xs)
        for i in range(xs.shape[0]):
            out[i] = self.step(xs[i], us[i])
        return out

    def __getstate__(self) -> dict[str, Any]:
        """Pickle the make arguments only (the env is made again on unpickling)."""
        return {"make_kwargs": self._make_kwargs}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Re-make the env from the pickled make arguments."""
        _GymPlant.__init__(self, **state["make_kwargs"])

    def __repr__(self) -> str:
        """``ClassName(env_id)``."""
        return f"{type(self).__name__}({self.env_id})"


class GymMountainCar(_GymPlant):
    """Gymnasium's ``MountainCar-v0`` physics.

    State ``(position, velocity)``: Gymnasium's units (position in ``[-1.2, 0.6]``, velocity
    in ``[-0.07, 0.07]`` position units per step). Control: the action index as a float,
    ``0.0`` push left, ``1.0`` no push, ``2.0`` push right; anything else is a
    ``ValueError``. One step is ``dt = 1.0`` (Gymnasium's step; the plant has no seconds).
    """

    env_id = "MountainCar-v0"
    _dim = 2

    def __init__(self) -> None:
        """Make one unwrapped ``MountainCar-v0``."""
        super().__init__()

    @property
    def dt(self) -> float:
        """1.0: one Gymnasium step (the plant has no physical time unit)."""
        return 1.0

    def _action(self, u: FloatArray) -> int:
        return _action_index(u, "GymMountainCar", "push left, none, right")


class GymPendulum(_GymPlant):
    """Gymnasium's ``Pendulum-v1`` physics, the angle wrapped to ``[-pi, pi)``.

    State ``(theta, theta_dot)`` (rad, rad/s), ``theta = 0`` upright, ``+-pi`` hanging.
    Control: the torque (N m), given to Gymnasium as its action, a float32 array of shape
    ``(1,)`` like Pendulum's action space (Gymnasium clips it to ``[-2, 2]``; ``-2, 0, 2``
    are exact in float32). After Gymnasium's step the angle is wrapped to ``[-pi, pi)``
    (Gymnasium leaves it unwrapped; ``sin`` is ``2 pi`` periodic, so the wrap is a choice of
    coordinates, not a change of the plant). ``dt`` (s) is read from the env (0.05).

    Args:
        g: Gravity (m/s^2), ``gymnasium.make("Pendulum-v1", g=g)``.
    """

    env_id = "Pendulum-v1"
    _dim = 2

    def __init__(self, g: float = 10.0) -> None:
        """Make one unwrapped ``Pendulum-v1`` with gravity ``g`` (m/s^2)."""
        if isinstance(g, bool) or not (isinstance(g, (int, float)) and math.isfinite(g) and g > 0):
            raise ValueError(f"g: must be a finite number > 0 (m/s^2), got {g!r}")
        super().__init__(g=float(g))

    @property
    def dt(self) -> float:
        """Gymnasium's step (s): 0.05."""
        return float(self._env.dt)

    def _action(self, u: FloatArray) -> NDArray[Any]:
        torque = _one_control(u, "GymPendulum")
        return np.array([torque], dtype=self._env.action_space.dtype)

    def _after(self, state: FloatArray) -> FloatArray:
        state[0] = wrap_angle(float(state[0]))
        return state


class GymAcrobot(_GymPlant):
    """Gymnasium's ``Acrobot-v1`` physics (RK4 over ``dt = 0.2`` s, no torque noise).

    State ``(theta1, theta2, dtheta1, dtheta2)`` (rad, rad, rad/s, rad/s) exactly as
    Gymnasium keeps it: it wraps both angles to ``[-pi, pi]`` and clips the speeds to
    ``4 pi`` and ``9 pi`` rad/s itself. Control: the action index as a float, ``0.0`` torque
    -1, ``1.0`` torque 0, ``2.0`` torque +1 (N m on the second joint); anything else is a
    ``ValueError``.
    """

    env_id = "Acrobot-v1"
    _dim = 4

    def __init__(self) -> None:
        """Make one unwrapped ``Acrobot-v1``."""
        super().__init__()

    @property
    def dt(self) -> float:
        """Gymnasium's step (s): 0.2."""
        return float(self._env.dt)

    def _action(self, u: FloatArray) -> int:
        return _action_index(u, "GymAcrobot", "torque -1, 0, +1")


def wrap_angle(theta: float) -> float:
    """``theta`` wrapped to ``[-pi, pi)`` (rad)."""
    out = (theta + math.pi) % _TWO_PI - math.pi
    return out - _TWO_PI if out >= math.pi else out  # the rounding of % can give 2 pi


# ---------------------------------------------------------------------- the Acrobot's goal
#: Largest slope of the tip height over ``(theta1, theta2)`` (Euclidean): ``|grad h|^2 =
#: (sin t1 + sin(t1 + t2))^2 + sin(t1 + t2)^2 <= 5``, attained at ``t1 = pi / 2, t2 = 0``.
_LIPSCHITZ = math.sqrt(5.0)
#: Acrobot's speed limits (rad/s), from Gymnasium's class.
_MAX_VEL = (float(AcrobotEnv.MAX_VEL_1), float(AcrobotEnv.MAX_VEL_2))


def _cos_max(lo: FloatArray, hi: FloatArray) -> FloatArray:
    """The exact maximum of ``cos`` over each interval ``[lo, hi]`` (1 if it holds 2 k pi)."""
    holds_zero = np.ceil(lo / _TWO_PI) <= np.floor(hi / _TWO_PI)
    out: FloatArray = np.where(holds_zero, 1.0, np.maximum(np.cos(lo), np.cos(hi)))
    return out


class TipHeight(SetBase):
    """The Acrobot's goal: tip height ``-cos(theta1) - cos(theta1 + theta2) >= threshold``.

    ``h(x) = -cos(theta1) - cos(theta1 + theta2)`` is the height of the tip above the pivot
    (m; link lengths 1 m, ``-2`` hanging); Gymnasium's goal is ``h > 1.0`` (this closed set
    differs only on the boundary). A set of 4-D Acrobot states; the speeds are free.

    Its ``distance`` is a signed *surrogate*, not the exact Euclidean distance:
    ``(threshold - h(x)) / sqrt(5)``. ``h`` is ``sqrt(5)``-Lipschitz in the Euclidean norm of
    ``(theta1, theta2)``, so in that of the whole state (the constant is ``sqrt(5)``, not 2:
    at ``theta1 = pi / 2, theta2 = 0`` the gradient is ``(2, 1)``). Hence outside the set the
    surrogate is at most the true distance, inside its magnitude is at most the true depth,
    and its sign is exact: ``<= 0`` exactly where ``h(x) >= threshold`` (:meth:`contains`).

    Args:
        threshold: The least tip height (m), ``-2 < threshold < 2``.

    Raises:
        ConfigError: A threshold outside ``(-2, 2)`` (the set would be everything or empty).
    """

    def __init__(self, threshold: float = 1.0) -> None:
        """Store the threshold (validated)."""
        if isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
            raise ConfigError(f"threshold: must be a number (got {threshold!r})")
        value = float(threshold)
        if not (math.isfinite(value) and -2.0 < value < 2.0):
            raise ConfigError(
                f"threshold: the tip height lies in [-2, 2] m, so the threshold must be in "
                f"(-2, 2) (got {threshold!r}); Gymnasium's Acrobot uses 1.0"
            )
        self.threshold = value
        self._dim = 4

    @staticmethod
    def height(xs: FloatArray) -> FloatArray:
        """Tip height ``-cos(theta1) - cos(theta1 + theta2)`` (m) of states ``(n, 4)``."""
        out: FloatArray = -np.cos(xs[:, 0]) - np.cos(xs[:, 1] + xs[:, 0])
        return out

    def _signed_distance(self, xs: FloatArray) -> FloatArray:
        out: FloatArray = (self.threshold - self.height(xs)) / _LIPSCHITZ
        return out

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        """``n`` states uniform in the set within :meth:`bounding_box` (rejection), ``(n, 4)``."""
        lo, hi = self.bounding_box()
        found: list[FloatArray] = []
        total = 0
        while total < n:
            cand = lo + (hi - lo) * rng.random((max(64, 4 * n), 4))
            keep = cand[self.height(cand) >= self.threshold]
            found.append(keep)
            total += keep.shape[0]
        return np.concatenate(found)[:n] if found else np.empty((0, 4))

    def max_distance_over_box(self, low: FloatArray, high: FloatArray) -> float:
        """An upper bound of the surrogate distance over the box ``[low, high]``.

        ``h >= -max cos(theta1) - max cos(theta1 + theta2)`` over the box (the exact maxima
        of ``cos`` over the angle intervals), padded by ``1e-12``; at most
        ``(threshold + 2) / sqrt(5)``.
        """
        lo, hi = self._check_box(low, high)
        if not (np.all(np.isfinite(lo[:2])) and np.all(np.isfinite(hi[:2]))):
            return (self.threshold + 2.0) / _LIPSCHITZ
        c1 = _cos_max(lo[:1], hi[:1])[0]
        c12 = _cos_max(lo[:1] + lo[1:2], hi[:1] + hi[1:2])[0]
        return float((self.threshold + c1 + c12) / _LIPSCHITZ + 1e-12)

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """The box of Acrobot's state space: angles ``[-pi, pi]``, speeds ``4 pi``, ``9 pi``.

        The set itself is ``2 pi`` periodic in the angles and free in the speeds; this is the
        bounding box of its part that Gymnasium's Acrobot states can be in.
        """
        high = np.array([math.pi, math.pi, *_MAX_VEL])
        return -high, high

    def to_dict(self) -> dict[str, Any]:
        """``{"type": "tip_height", "threshold": ...}``."""
        return {"type": "tip_height", "threshold": self.threshold}

    def describe(self) -> str:
        """``tip_height(>= threshold)``."""
        return f"tip_height(>= {self.threshold:g})"

    def __repr__(self) -> str:
        """``TipHeight(threshold=...)``."""
        return f"TipHeight(threshold={self.threshold})"


register_set_type("tip_height", TipHeight, replace=True)
