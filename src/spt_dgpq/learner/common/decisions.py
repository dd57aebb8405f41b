"""Decisions that hold their action for several environment steps (``predict``'s ``state``).

A learner whose decision interval is ``k > 1`` (SPT-CPACE's ``decision_interval``) trains on
decisions that hold one action for ``k`` environment steps. At deployment the same holding
is carried by SB3's recurrent-policy contract: ``predict`` returns a ``state`` that the
caller passes back with the next observation of the same episode (``episode_start`` true
where an episode begins), exactly as SB3's ``evaluate_policy`` does for recurrent policies.
The state is an int array ``(2,)`` per observation (``(n, 2)`` for a batch): the held action
and the steps it still holds. Without a state (``None``) every call decides afresh.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq._errors import ConfigError

__all__ = ["held_actions"]


def _checked_state(state: Any, n: int, single: bool, n_actions: int) -> IntArray:
    """``state`` as an ``(n, 2)`` int array of (held action, steps still held), checked."""
    want = "(2,)" if single else f"({n}, 2)"
    try:
        arr = np.asarray(state)
    except (TypeError, ValueError):  # pragma: no cover - ragged input
        arr = np.empty(0)
    rows = arr[None, :] if single and arr.ndim == 1 else arr
    if rows.shape != (n, 2) or not np.issubdtype(rows.dtype, np.integer):
        raise ConfigError(
            f"state: expected the int array {want} that predict returned for the previous step "
            f"(got {type(state).__name__} of shape {np.shape(state)}); pass None to decide afresh"
        )
    out: IntArray = rows.astype(np.int64)
    if np.any(out[:, 0] < 0) or np.any(out[:, 0] >= n_actions) or np.any(out[:, 1] < 0):
        raise ConfigError(
            "state: holds an action or a step count out of range; pass the state predict "
            "returned (or None)"
        )
    return out


def _checked_starts(episode_start: Any, n: int) -> np.ndarray:
    """``episode_start`` as ``(n,)`` booleans (``None``: no episode begins)."""
    if episode_start is None:
        return np.zeros(n, dtype=bool)
    arr = np.asarray(episode_start)
    if arr.ndim == 0:
        arr = np.full(n, bool(arr))
    if arr.shape != (n,):
        raise ConfigError(
            f"episode_start: expected one boolean per observation ({n}), got shape {arr.shape}"
        )
    return arr.astype(bool)


def held_actions(
    decide: Callable[[FloatArray], IntArray],
    obs: FloatArray,
    state: Any,
    episode_start: Any,
    interval: int,
    n_actions: int,
) -> tuple[IntArray, IntArray]:
    """Actions for ``obs`` with each decision held for ``interval`` steps.

    Args:
        decide: Fresh decisions for a batch ``(m, obs_dim)`` -> ``(m,)``.
        obs: One checked observation ``(obs_dim,)`` or a batch ``(n, obs_dim)``.
        state: ``None`` or the state returned for the previous step (see the module).
        episode_start: Booleans (one, or ``(n,)``): where true a new decision is taken.
        interval: Environment steps per decision ``k >= 1``.
        n_actions: Number of actions (the state's actions are checked against it).

    Returns:
        ``(actions, state)``: a 0-d action and a ``(2,)`` state for one observation, else
        ``(n,)`` and ``(n, 2)``.

    Raises:
        ConfigError: A state or ``episode_start`` of the wrong shape or range.
    """
    single = obs.ndim == 1
    rows = obs[None, :] if single else obs
    n = rows.shape[0]
    starts = _checked_starts(episode_start, n)
    if state is None:
        fresh = np.ones(n, dtype=bool)
        held = np.zeros((n, 2), dtype=np.int64)
    else:
        held = _checked_state(state, n, single, n_actions)
        fresh = starts | (held[:, 1] <= 0)
    acts = held[:, 0].copy()
    if fresh.any():
        acts[fresh] = np.asarray(decide(rows[fresh]), dtype=np.int64).reshape(-1)
    out = np.empty((n, 2), dtype=np.int64)
    out[:, 0] = acts
    out[:, 1] = np.where(fresh, interval - 1, held[:, 1] - 1)
    if single:
        return np.array(acts[0], dtype=np.int64), out[0]
    return acts, out
