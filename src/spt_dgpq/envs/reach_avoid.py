"""A generic reach-avoid Gymnasium environment over a discrete set of control values."""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._checks import optional_integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.drawing import TaskCanvas, TaskWindow
from spt_dgpq.envs.dynamics import (
    Dynamics,
    as_control,
    checked_next_state,
    user_finite_mode,
    user_step,
)
from spt_dgpq.rewards import Reward, make_reward
from spt_dgpq.sets import SetBase, as_real_array, point_distance_fn
from spt_dgpq.tasks import ReachAvoidTask, axis_labels, coordinate_text

__all__ = ["BENCHMARK_STATES", "ReachAvoidEnv"]

FloatArray = NDArray[np.float64]
_F32_MAX = float(np.finfo(np.float32).max)

#: ``(names, units)`` of the state coordinates of the paper's benchmarks (observation order),
#: by the name of their class in :mod:`spt_dgpq.envs.benchmarks` (``""``: no unit).
BENCHMARK_STATES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "DCMotorEnv": (("angle θ", "angular velocity θ̇", "current i"), ("rad", "rad/s", "A")),
    "AircraftPitchEnv": (
        ("angle of attack α", "pitch rate q", "pitch angle θ"),
        ("rad", "", "rad"),
    ),
    "InvertedPendulumEnv": (("cos θ", "sin θ", "angular velocity θ̇"), ("", "", "rad/s")),
}


def _checked_init(init: Callable[..., None]) -> Callable[..., None]:
    """``init`` whose bad arguments are a one-line ConfigError, not a raw TypeError.

    Unknown or missing arguments are named; a ``TypeError`` / ``ValueError`` raised while
    building from the arguments (e.g. an unknown key in a nested dict) is reported with the
    class name.
    """
    sig = inspect.signature(init)

    @functools.wraps(init)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> None:
        try:
            sig.bind(self, *args, **kwargs)
        except TypeError as exc:
            cls = type(self).__name__
            names = [n for n in sig.parameters if n != "self"]
            unknown = sorted(set(kwargs) - set(names))
            if unknown:
                raise ConfigError(
                    f"{unknown[0]}: not an argument of {cls}; allowed: {', '.join(names)}"
                ) from None
            raise ConfigError(f"{cls}: {' '.join(str(exc).split())}") from None
        try:
            init(self, *args, **kwargs)
        except ConfigError:
            raise
        except (TypeError, ValueError) as exc:  # a bad argument value met deeper down
            cls = type(self).__name__
            raise ConfigError(
                f"{cls}: invalid arguments ({type(exc).__name__}: {' '.join(str(exc).split())})"
            ) from None

    return wrapper


class ReachAvoidEnv(gym.Env[NDArray[np.float32], np.int64]):
    r"""Reach a target set within ``T`` steps while keeping ``d_safe`` away from an unsafe set.

    ## Action Space
    ``Discrete(k)``: action ``i`` holds the control value ``actions[i]`` for one step.

    ## Observation Space
    ``Box(float32)`` holding the state ``s_t`` (``d`` components) followed by the reward's
    extra components (for ``reward="spt"`` one component, ``r_prev`` of Eq. 9, which makes the
    reward Markovian). Internals are float64; observations are float32.

    ## Episode End
    * ``terminated``: the state enters the target (``is_success``; unless
      ``terminate_on_target=False``), comes within ``safety_margin`` of the unsafe set
      (``cost = 1.0``), becomes NaN/inf or so large that its float32 observation is not
      finite (``termination_reason = "non_finite"``; the last finite state is kept, so the
      observation stays finite), or leaves the task's ``state_bounds``. A user system
      (a class defined outside ``spt_dgpq``, from a task file's ``code`` or passed from Python)
      that returns NaN/inf is a ``ConfigError`` instead, naming the class, method, state and
      action, unless the class sets ``non_finite_ends_episode = True`` (its blow-up is a
      failure of the plant, which then ends the episode as for the library's systems);
    * ``truncated``: ``T`` steps were taken (the learner bootstraps on truncation only).

    ## Info
    ``cost`` (1.0 on a safety violation), ``is_success`` (target reached in this episode),
    ``robustness`` (reach-avoid robustness of the prefix), ``distance_to_target``,
    ``t`` (steps taken), ``reach_time`` (first step in the target or ``None``) and
    ``termination_reason`` (``"target" | "unsafe" | "non_finite" | "out_of_bounds" |
    "horizon" | None``); with ``"non_finite"`` also ``non_finite``: ``"state"`` (the
    dynamics returned NaN/inf) or ``"observation"`` (a finite state beyond the float32 range).

    ## Starting State
    Uniform over ``initial_set \\ (target ∪ inflated unsafe)`` drawn with ``self.np_random``;
    ``reset(options={"initial_state": x0})`` starts at ``x0`` instead. ``x0`` must be a finite
    state of shape ``(d,)`` within the float32 range, outside the target and farther than
    ``safety_margin`` from the unsafe set (the same rule as the sampled starts): a start in
    the target or in the (inflated) unsafe set is **rejected** with a one-line
    :class:`~spt_dgpq.ConfigError`, not counted as a reach or a collision.

    ## Inputs
    ``step`` takes an integer action in ``[0, k)`` (a Python or numpy integer, or a 0-d integer
    array, as ``Discrete.contains`` accepts); anything else, such as ``1.7``, is a
    ``ConfigError``. Unknown constructor arguments (``gymnasium.make(id, bad=...)``) and a
    ``reward_kwargs`` that is not a dict are ``ConfigError`` too, and so is a
    :class:`~spt_dgpq.envs.dynamics.Dynamics` whose ``step`` returns anything but a real
    array of the state's shape (the message names the dynamics class). A system defined
    outside ``spt_dgpq`` (user code) gets copies of the state and the control, so writing
    into them changes nothing here; an exception it raises (``SystemExit`` too, not
    ``KeyboardInterrupt``) is a one-line ``ConfigError`` naming its class, the method, the
    state and the control, and so is a NaN/inf next state of a system built from a task
    file (:func:`~spt_dgpq.envs.dynamics.user_step`).

    ## State names
    :attr:`state_names` and :attr:`state_units` are the task's
    (:class:`~spt_dgpq.tasks.ReachAvoidTask` ``state_names`` / ``state_units``, a task
    file's ``state_names`` / ``state_units``), else the class's ``default_state_names`` /
    ``default_state_units`` (the benchmarks': :data:`BENCHMARK_STATES`), else ``None``;
    :attr:`state_labels` are the axis labels every picture uses (``"name [unit]"``, or
    ``x0, x1, ...``).

    ## Rendering
    ``render_mode="rgb_array"``: :meth:`render` returns an RGB frame ``(480, 480, 3)`` (uint8)
    of the projection of the state space onto :attr:`render_axes` (default the first two
    coordinates) with the sets drawn to scale and the trajectory so far (the current state a
    filled dot), coloured by the outcome once the episode ends (:mod:`spt_dgpq.drawing`).
    ``"human"``: the same picture in a matplotlib window, updated at every reset and step;
    without a display it warns once and shows nothing. ``metadata["render_fps"]`` is
    ``1 / dt`` (real time, within 1 .. 120). With ``render_mode=None`` (default) nothing is
    recorded or drawn.

    Args:
        dynamics: The simulated (for the learner: unknown) system.
        task: The reach-avoid task; its sets live in the dynamics' state space.
        actions: Discrete control values, ``(k,)`` or ``(k, m)``.
        reward: ``"spt" | "phi" | "distance"``, a dict with a ``name``, or a
            :class:`~spt_dgpq.rewards.Reward`.
        reward_kwargs: Constructor arguments for a reward given by name.
        terminate_on_target: End the episode at the first target entry (the paper's
            setting). ``False`` lets the episode run to ``T`` (for the pendulum's stable rate).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (see Rendering).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012
        "render_modes": ["human", "rgb_array"],
        "render_fps": 20,
    }
    #: State coordinates ``(i, j)`` that :meth:`render` shows (set before the first render).
    render_axes: tuple[int, int] = (0, 1)
    #: Names of the state coordinates when the task gives none (a subclass may set them).
    default_state_names: ClassVar[tuple[str, ...] | None] = None
    #: Their units (``""``: none), with ``default_state_names``.
    default_state_units: ClassVar[tuple[str, ...] | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Give each subclass's ``__init__`` the same argument check (gymnasium.make)."""
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:
            cls.__init__ = _checked_init(cls.__dict__["__init__"])  # type: ignore[method-assign]

    @_checked_init
    def __init__(
        self,
        dynamics: Dynamics,
        task: ReachAvoidTask,
        actions: ArrayLike,
        reward: str | Reward | dict[str, Any] = "spt",
        reward_kwargs: dict[str, Any] | None = None,
        terminate_on_target: bool = True,
        render_mode: str | None = None,
    ) -> None:
        if not isinstance(task, ReachAvoidTask):
            raise ConfigError(f"task: expected a ReachAvoidTask (got {type(task).__name__})")
        if not isinstance(dynamics, Dynamics):
            raise ConfigError(
                f"dynamics: expected an object with state_dim, control_dim, dt, step and "
                f"step_batch (got {type(dynamics).__name__})"
            )
        if dynamics.state_dim != task.dim:
            raise ConfigError(
                f"task: state dimension {task.dim} differs from the dynamics' "
                f"{dynamics.state_dim}; define the sets in the system's state space"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode: must be None, 'rgb_array' or 'human' (got {render_mode!r})"
            )
        self.dynamics = dynamics
        self._user_finite = user_finite_mode(dynamics)
        self.task = task
        self.controls = as_control(actions, dynamics.control_dim)
        if reward_kwargs is not None and not isinstance(reward_kwargs, dict):
            raise ConfigError(
                f"reward_kwargs: must be a dict of reward arguments such as {{'gamma': 0.95}} "
                f"(got {type(reward_kwargs).__name__})"
            )
        self.reward_fn: Reward = make_reward(reward, **(reward_kwargs or {}))
        self.reward_fn.bind(task)
        self.terminate_on_target = bool(terminate_on_target)
        self.render_mode = render_mode
        fps = 1.0 / dynamics.dt if dynamics.dt > 0 else 20.0
        self.metadata = {**type(self).metadata, "render_fps": int(min(max(round(fps), 1), 120))}
        self._render_states: list[FloatArray] = []
        self._renderer: TaskCanvas | TaskWindow | None = None
        self._render_end: str | None = None
        d = task.dim
        self._obs_dim = d + int(self.reward_fn.extra_obs_dim)
        self.action_space = spaces.Discrete(self.controls.shape[0])
        self.observation_space = spaces.Box(-np.inf, np.inf, (self._obs_dim,), np.float32)
        self._controls_rows = [np.ascontiguousarray(c) for c in self.controls]
        self._margin = task.safety_margin
        self._d_target = _point_distance(task.target)
        self._d_unsafe = _point_distance(task.unsafe)
        self._horizon = task.horizon
        self._state = np.zeros(d)
        self._t = 0
        self._reach_time: int | None = None
        self._monitor_reach = -math.inf
        self._monitor_avoid = math.inf
        self._done = True

    # ------------------------------------------------------------------ properties
    @property
    def state(self) -> FloatArray:
        """Current state ``(d,)`` (float64 copy)."""
        return self._state.copy()

    @property
    def t(self) -> int:
        """Steps taken in the current episode."""
        return self._t

    @property
    def horizon(self) -> int:
        """``T``."""
        return self._horizon

    def _named_states(self) -> tuple[tuple[str, ...] | None, tuple[str, ...] | None]:
        """``(names, units)``: the task's, else the class's (see State names), else ``None``."""
        if self.task.state_names is not None:
            return self.task.state_names, self.task.state_units
        cls = type(self)
        names, units = cls.default_state_names, cls.default_state_units
        if names is None and cls.__module__ == "spt_dgpq.envs.benchmarks":
            names, units = BENCHMARK_STATES.get(cls.__name__, (None, None))
        d = self.task.dim
        if names is None or len(names) != d or (units is not None and len(units) != d):
            return None, None
        return tuple(names), None if units is None else tuple(units)

    @property
    def state_names(self) -> tuple[str, ...] | None:
        """Names of the ``d`` state coordinates, or ``None`` (see State names)."""
        return self._named_states()[0]

    @property
    def state_units(self) -> tuple[str, ...] | None:
        """Units of the named state coordinates (``""``: none), or ``None``."""
        return self._named_states()[1]

    @property
    def state_labels(self) -> tuple[str, ...]:
        """Axis labels of the state coordinates: ``"name [unit]"``, or ``x0, x1, ...``."""
        names, units = self._named_states()
        return axis_labels(names, units, self.task.dim)

    def coordinate_text(self, i: int) -> str:
        """State coordinate ``i`` in a message: ``"x1"``, or ``"x1 (velocity)"`` when named."""
        return coordinate_text(i, self.state_names)

    @property
    def actions(self) -> FloatArray:
        """The discrete control values ``(k, m)``."""
        return self.controls.copy()

    # ------------------------------------------------------------------ gym API
    def _obs(self) -> NDArray[np.float32]:
        extra = self.reward_fn.extra_obs()
        if extra.shape[0]:
            return np.concatenate([self._state, extra]).astype(np.float32)
        return self._state.astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode (see the class docstring for ``options``)."""
        super().reset(seed=optional_integer(seed, "seed", 0))
        if options is not None and not isinstance(options, dict):
            raise ConfigError(
                f"options: must be a dict such as {{'initial_state': x0}} "
                f"(got {type(options).__name__})"
            )
        opts = dict(options or {})
        x0 = opts.pop("initial_state", None)
        if opts:
            raise ConfigError(f"options: unknown keys {sorted(opts)}; allowed: ['initial_state']")
        if x0 is None:
            state = self.task.sample_initial(self.np_random)
        else:
            state = as_real_array(x0, "initial_state").copy()
            if state.shape != (self.task.dim,):
                raise ConfigError(
                    f"initial_state: expected shape ({self.task.dim},), got {state.shape}"
                )
            if not np.all(np.isfinite(state)):
                k = int(np.argmax(~np.isfinite(state)))
                raise ConfigError(
                    f"initial_state: {self.coordinate_text(k)} is {state[k]}; pass a finite state"
                )
            if np.any(np.abs(state) > _F32_MAX):
                k = int(np.argmax(np.abs(state) > _F32_MAX))
                raise ConfigError(
                    f"initial_state: {self.coordinate_text(k)} = {state[k]:.6g} exceeds the "
                    "float32 range of observations; pass a smaller state"
                )
            self._check_start(state)
        self._state = state
        self._t = 0
        self._done = False
        vals = state.tolist()
        dt = self._d_target(state, vals)
        du = self._d_unsafe(state, vals)
        self.reward_fn.reset(dt, du)
        self._monitor_reach = -dt
        self._monitor_avoid = du - self._margin
        self._reach_time = 0 if dt <= 0.0 else None
        info = {
            "cost": 0.0,
            "is_success": self._reach_time is not None,
            "robustness": min(self._monitor_reach, self._monitor_avoid),
            "distance_to_target": dt,
            "t": 0,
            "reach_time": self._reach_time,
            "termination_reason": None,
        }
        if self.render_mode is not None:
            self._render_track(None, reset=True)
        return self._obs(), info

    def _check_start(self, state: FloatArray) -> None:
        """Refuse an explicit start in the target or within ``safety_margin`` of the unsafe set."""
        dt = float(self.task.target_distance(state))
        du = float(self.task.unsafe_distance(state))
        if dt <= 0.0:
            raise ConfigError(
                f"initial_state: {state.tolist()} is inside the target (distance {dt:.6g}); "
                "pass a start outside it"
            )
        if du <= self._margin:
            raise ConfigError(
                f"initial_state: {state.tolist()} is inside the unsafe set or within the safety "
                f"margin {self._margin:g} of it (distance {du:.6g}); pass a safe start"
            )

    def _action_index(self, action: Any) -> int:
        """``action`` as an index in ``[0, k)``, accepted as ``Discrete.contains`` does."""
        if isinstance(action, (int, np.integer)):  # (a Python bool too, as Discrete does)
            a = int(action)
        elif (
            isinstance(action, np.ndarray)
            and action.shape == ()
            and np.issubdtype(action.dtype, np.integer)
        ):
            a = int(action)
        else:
            shown = " ".join(repr(action).split())[:80]
            raise ConfigError(
                f"action: must be an integer in [0, {len(self._controls_rows)}) (got "
                f"{shown} of type {type(action).__name__})"
            )
        if not 0 <= a < len(self._controls_rows):
            raise ConfigError(
                f"action: must be in [0, {len(self._controls_rows)}) (got {action!r})"
            )
        return a

    def _fault_step(self, nxt: FloatArray) -> tuple[str, float, float, float]:
        """``(kind, d_target, d_unsafe, reward)`` of a step to a state that is not kept.

        The last finite state is kept so that observations stay finite; a finite state beyond
        the float32 range would give an inf observation (and a model that never loads).
        """
        kind = "state" if not np.all(np.isfinite(nxt)) else "observation"
        dt = float(self.task.target_distance(self._state))
        du = float(self.task.unsafe_distance(self._state))
        return kind, dt, du, float(self.reward_fn.step(dt, du, False, False))

    def step(
        self, action: np.int64 | int
    ) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply ``actions[action]`` for one step (see Inputs in the class docstring)."""
        if self._done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        a = action if type(action) is int else self._action_index(action)
        if not 0 <= a < len(self._controls_rows):
            a = self._action_index(action)
        u = self._controls_rows[a]
        if self._user_finite is None:
            nxt = self.dynamics.step(self._state, u)
        else:  # user code: copies in, errors as one line
            nxt = user_step(self.dynamics, self._state, u, self._user_finite)
        if type(nxt) is not np.ndarray or nxt.shape != self._state.shape or nxt.dtype != np.float64:
            nxt = checked_next_state(nxt, self.dynamics, self._state.shape)
        self._t += 1
        reason: str | None = None
        cost = 0.0
        non_finite: str | None = None
        vals = nxt.tolist()
        if not all(-_F32_MAX <= v <= _F32_MAX for v in vals):  # False for NaN too
            reason, (non_finite, dt, du, reward) = "non_finite", self._fault_step(nxt)
        else:
            self._state = nxt
            dt = self._d_target(nxt, vals)
            du = self._d_unsafe(nxt, vals)
            reached = dt <= 0.0
            unsafe = du <= self._margin
            if unsafe:
                reason, cost = "unsafe", 1.0
            elif reached and self.terminate_on_target:
                reason = "target"
            elif self.task.state_bounds is not None and bool(self.task.out_of_bounds(nxt)):
                reason = "out_of_bounds"
            if reached and self._reach_time is None and not unsafe:
                self._reach_time = self._t
            reward = self.reward_fn.step(dt, du, reached and not unsafe, unsafe)
            if -dt > self._monitor_reach:
                self._monitor_reach = -dt
            if du - self._margin < self._monitor_avoid:
                self._monitor_avoid = du - self._margin
        terminated = reason is not None
        truncated = (not terminated) and self._t >= self._horizon
        if truncated:
            reason = "horizon"
        self._done = terminated or truncated
        info = {
            "cost": cost,
            "is_success": self._reach_time is not None,
            "robustness": min(self._monitor_reach, self._monitor_avoid),
            "distance_to_target": dt,
            "t": self._t,
            "reach_time": self._reach_time,
            "termination_reason": reason,
        }
        if non_finite is not None:
            info["non_finite"] = non_finite
        if self.render_mode is not None:
            self._render_track(reason)
        return self._obs(), float(reward), terminated, truncated, info

    # ------------------------------------------------------------------ rendering
    def _render_track(self, reason: str | None, reset: bool = False) -> None:
        """Record the state for the picture (only with a render mode); draw in human mode."""
        if reset:
            self._render_states = []
        self._render_states.append(self._state.copy())
        outcome = None
        if reason is not None:
            outcome = {"target": "success", "unsafe": "collision", "horizon": "timeout"}.get(
                reason, reason
            )
            if reason == "horizon" and self._reach_time is not None:
                outcome = "success"
        self._render_end = outcome
        if self.render_mode == "human":
            self.render()

    def render(self) -> NDArray[np.uint8] | None:
        """The picture of the episode so far (see Rendering in the class docstring).

        Returns:
            ``"rgb_array"``: an RGB frame ``(H, W, 3)`` (uint8); ``"human"`` and ``None``:
            ``None``.
        """
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' or "
                "'human' to the constructor or gymnasium.make"
            )
            return None
        states = self._render_states or [self._state.copy()]
        if self._renderer is None:
            labels = self.state_labels
            # a task file's name (spt_dgpq/Task-v0 envs carry their TaskSpec), else the class
            name = getattr(getattr(self, "task_spec", None), "name", None) or type(self).__name__
            if self.render_mode == "rgb_array":
                self._renderer = TaskCanvas(self.task, self.render_axes, labels=labels, title=name)
            else:
                fps = float(self.metadata["render_fps"])
                self._renderer = TaskWindow(self.task, self.render_axes, labels, name, fps)
        if isinstance(self._renderer, TaskCanvas):
            return self._renderer.frame(np.asarray(states), self._t, self._render_end)
        self._renderer.show(np.asarray(states), self._t, self._render_end)
        return None

    def close(self) -> None:
        """Release the picture (closes the window in human mode)."""
        if isinstance(self._renderer, TaskWindow):
            self._renderer.close()
        self._renderer = None
        super().close()

    def state_from_obs(self, obs: ArrayLike) -> FloatArray:
        """The state part ``(d,)`` of an observation (drops the reward's extra components)."""
        arr = np.asarray(obs, dtype=np.float64)
        return arr[..., : self.task.dim]

    def describe(self) -> dict[str, Any]:
        """JSON description of the environment's settings."""
        return {
            "task": self.task.to_dict(),
            "actions": self.controls.tolist(),
            "reward": self.reward_fn.to_dict(),
            "terminate_on_target": self.terminate_on_target,
            "dynamics": repr(self.dynamics),
        }


def _point_distance(region: Any) -> Callable[[FloatArray, list[float]], float]:
    """Signed distance of one finite float64 state, given as ``(x, x.tolist())``.

    The library's sets compute it exactly as ``region.distance(x)`` does (same bits; boxes,
    balls and their unions on the list, :func:`~spt_dgpq.sets.point_distance_fn`); other
    :class:`~spt_dgpq.sets.StateSet` implementations go through their ``distance``.
    """
    fast = point_distance_fn(region)
    if fast is not None:
        return lambda x, xl: fast(xl)
    if isinstance(region, SetBase) and type(region).distance is SetBase.distance:
        signed = region._signed_distance
        return lambda x, xl: float(signed(x[None, :])[0])
    return lambda x, xl: float(region.distance(x))
