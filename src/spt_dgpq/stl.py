"""STL robustness of the reach-avoid specification, offline (vectorised) and online (O(1)).

Discrete-time quantitative semantics (Donzé & Maler) on a trajectory ``s_0 s_1 ... s_t``,
evaluated at time 0 over the *prefix* available so far (bounded operators truncated at the
end of the trace, as rtamt does):

* reach, Eq. 7 of the paper: ``phi(t) = F[0,t] (d_target(s) <= 0)``, robustness
  ``rho_reach(t) = max_{t' <= t} -d_target(s_t')`` (``>= 0`` iff the target was reached);
* avoid: ``G[0,t] not unsafe`` with the predicate ``d_unsafe(s) > d_safe``, robustness
  ``rho_avoid(t) = min_{t' <= t} (d_unsafe(s_t') - d_safe)``;
* reach-avoid: ``rho(t) = min(rho_reach(t), rho_avoid(t))``.

A sliding-window variant (the last ``w`` samples, the dense STL reward of Balakrishnan &
Deshmukh, IROS 2019) is provided for the phi-reward baseline.

All offline functions take per-step predicate inputs (signed distances) of shape ``(n,)``
and return the robustness of every prefix, shape ``(n,)``; the online monitors return the
same values one step at a time.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "ReachAvoidMonitor",
    "WindowedReachAvoidMonitor",
    "always_robustness",
    "eventually_robustness",
    "reach_avoid_robustness",
    "task_robustness",
    "windowed_reach_avoid_robustness",
]

FloatArray = NDArray[np.float64]


def _trace(values: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(f"{name}: expected a non-empty 1-D trace, got shape {arr.shape}")
    return arr


def eventually_robustness(d_target: ArrayLike) -> FloatArray:
    """Robustness of ``F[0,t] (d_target <= 0)`` for every prefix ``t`` (Eq. 7).

    Args:
        d_target: Signed target distance per step, ``(n,)``.

    Returns:
        ``max_{t'<=t} -d_target[t']`` for ``t = 0..n-1``, shape ``(n,)``.
    """
    out: FloatArray = np.maximum.accumulate(-_trace(d_target, "d_target"))
    return out


def always_robustness(d_unsafe: ArrayLike, safety_margin: float = 0.0) -> FloatArray:
    """Robustness of ``G[0,t] (d_unsafe > safety_margin)`` for every prefix.

    Args:
        d_unsafe: Signed distance to the unsafe set per step, ``(n,)``.
        safety_margin: ``d_safe >= 0``.

    Returns:
        ``min_{t'<=t} (d_unsafe[t'] - safety_margin)``, shape ``(n,)``.
    """
    out: FloatArray = np.minimum.accumulate(_trace(d_unsafe, "d_unsafe") - safety_margin)
    return out


def reach_avoid_robustness(
    d_target: ArrayLike, d_unsafe: ArrayLike, safety_margin: float = 0.0
) -> FloatArray:
    """Robustness of ``F[0,t] reach  AND  G[0,t] avoid`` for every prefix, ``(n,)``."""
    dt = _trace(d_target, "d_target")
    du = _trace(d_unsafe, "d_unsafe")
    if dt.shape != du.shape:
        raise ConfigError(f"d_unsafe: length {du.shape[0]} differs from d_target's {dt.shape[0]}")
    out: FloatArray = np.minimum(eventually_robustness(dt), always_robustness(du, safety_margin))
    return out


def windowed_reach_avoid_robustness(
    d_target: ArrayLike, d_unsafe: ArrayLike, window: int, safety_margin: float = 0.0
) -> FloatArray:
    """Reach-avoid robustness over the sliding window of the last ``window`` samples.

    At step ``t`` the specification is evaluated on ``s_{max(0, t-window+1)} .. s_t``
    (fewer samples at the start of a trace).

    Args:
        d_target: ``(n,)`` signed target distances.
        d_unsafe: ``(n,)`` signed unsafe distances.
        window: Window length ``w >= 1``.
        safety_margin: ``d_safe``.

    Returns:
        ``(n,)`` windowed robustness values.
    """
    if window < 1:
        raise ConfigError(f"window: must be >= 1 (got {window}); pass e.g. 10")
    dt = -_trace(d_target, "d_target")
    du = _trace(d_unsafe, "d_unsafe") - safety_margin
    if dt.shape != du.shape:
        raise ConfigError(f"d_unsafe: length {du.shape[0]} differs from d_target's {dt.shape[0]}")
    pad = window - 1
    dt_p = np.concatenate([np.full(pad, -np.inf), dt])
    du_p = np.concatenate([np.full(pad, np.inf), du])
    reach = sliding_window_view(dt_p, window).max(axis=1)
    avoid = sliding_window_view(du_p, window).min(axis=1)
    out: FloatArray = np.minimum(reach, avoid)
    return out


def task_robustness(task: ReachAvoidTask, states: ArrayLike) -> dict[str, FloatArray]:
    """Prefix robustness of a whole trajectory for a task.

    Args:
        task: The reach-avoid task.
        states: Trajectory ``(n, d)`` (``s_0`` first).

    Returns:
        Dict with ``reach``, ``avoid`` and ``reach_avoid``, each ``(n,)``.
    """
    xs = np.asarray(states, dtype=np.float64)
    dt = np.atleast_1d(np.asarray(task.target_distance(xs), dtype=np.float64))
    du = np.atleast_1d(np.asarray(task.unsafe_distance(xs), dtype=np.float64))
    return {
        "reach": eventually_robustness(dt),
        "avoid": always_robustness(du, task.safety_margin),
        "reach_avoid": reach_avoid_robustness(dt, du, task.safety_margin),
    }


class ReachAvoidMonitor:
    """Online monitor of the reach-avoid robustness, O(1) per step.

    Example:
        >>> m = ReachAvoidMonitor(safety_margin=0.0)
        >>> m.reset(d_target=1.0, d_unsafe=2.0)
        -1.0
        >>> m.update(d_target=-0.1, d_unsafe=1.5)
        0.1
    """

    def __init__(self, safety_margin: float = 0.0) -> None:
        self.safety_margin = float(safety_margin)
        self.reach = -np.inf
        self.avoid = np.inf

    def reset(self, d_target: float, d_unsafe: float) -> float:
        """Start a new trace at ``s_0``; returns the reach-avoid robustness of ``s_0``."""
        self.reach = -np.inf
        self.avoid = np.inf
        return self.update(d_target, d_unsafe)

    def update(self, d_target: float, d_unsafe: float) -> float:
        """Append one sample; returns the reach-avoid robustness of the prefix."""
        r = -float(d_target)
        if r > self.reach:
            self.reach = r
        a = float(d_unsafe) - self.safety_margin
        if a < self.avoid:
            self.avoid = a
        return min(self.reach, self.avoid)

    @property
    def value(self) -> float:
        """Current reach-avoid robustness."""
        return float(min(self.reach, self.avoid))


class WindowedReachAvoidMonitor:
    """Online sliding-window reach-avoid robustness (amortised O(1) monotonic deques)."""

    def __init__(self, window: int, safety_margin: float = 0.0) -> None:
        if window < 1:
            raise ConfigError(f"window: must be >= 1 (got {window}); pass e.g. 10")
        self.window = int(window)
        self.safety_margin = float(safety_margin)
        self._t = 0
        self._max: deque[tuple[int, float]] = deque()
        self._min: deque[tuple[int, float]] = deque()

    def reset(self, d_target: float, d_unsafe: float) -> float:
        """Start a new trace at ``s_0``."""
        self._t = 0
        self._max.clear()
        self._min.clear()
        return self.update(d_target, d_unsafe)

    def update(self, d_target: float, d_unsafe: float) -> float:
        """Append one sample; returns the robustness over the last ``window`` samples."""
        t = self._t
        r = -float(d_target)
        a = float(d_unsafe) - self.safety_margin
        while self._max and self._max[-1][1] <= r:
            self._max.pop()
        self._max.append((t, r))
        while self._min and self._min[-1][1] >= a:
            self._min.pop()
        self._min.append((t, a))
        start = t - self.window + 1
        while self._max[0][0] < start:
            self._max.popleft()
        while self._min[0][0] < start:
            self._min.popleft()
        self._t = t + 1
        return min(self._max[0][1], self._min[0][1])
