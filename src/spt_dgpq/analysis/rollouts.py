"""Policies and rollouts for analysis: a seeded random policy and full-horizon greedy rollouts."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import Policy

__all__ = ["UniformRandomPolicy", "rollout_trajectories"]


class UniformRandomPolicy:
    """Uniformly random actions from a seeded :class:`numpy.random.Generator` (SB3 ``predict``).

    Args:
        n_actions: Number of discrete actions.
        seed: Seed of the generator.
    """

    def __init__(self, n_actions: int, seed: int | None = None) -> None:
        if n_actions < 1:
            raise ConfigError(f"n_actions: must be >= 1 (got {n_actions})")
        self.n_actions = int(n_actions)
        self.rng = np.random.default_rng(seed)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.int64], None]:
        """A random action (0-d array) or one per row of a batch (``(n,)``)."""
        obs = np.asarray(observation)
        if obs.ndim == 2:
            acts = np.asarray(self.rng.integers(self.n_actions, size=obs.shape[0]), np.int64)
            return acts, None
        return np.asarray(self.rng.integers(self.n_actions), dtype=np.int64), None


def rollout_trajectories(policy: Policy, env: Any, starts: np.ndarray) -> list[dict[str, Any]]:
    """Greedy rollouts from ``starts`` for the full horizon (past the first reach).

    Episodes stop early only on a safety violation, a non-finite or an out-of-bounds state.

    Args:
        policy: Object with SB3-style ``predict``.
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`.
        starts: Initial states ``(n, d)``.

    Returns:
        One record per start: ``start``, ``states`` (``(t + 1, d)``), ``d_target``,
        ``reach_time`` and ``end`` (the termination reason).
    """
    inner = env.unwrapped
    old = inner.terminate_on_target
    inner.terminate_on_target = False
    out: list[dict[str, Any]] = []
    try:
        for x0 in np.asarray(starts, dtype=np.float64):
            obs, info = inner.reset(options={"initial_state": x0})
            states = [inner.state.tolist()]
            dist = [float(info["distance_to_target"])]
            state: Any = None  # a policy's recurrent state (held decisions), as in SB3
            begin = True
            while True:
                action, state = policy.predict(
                    obs, state=state, episode_start=begin, deterministic=True
                )
                begin = False
                obs, _r, terminated, truncated, info = inner.step(int(np.asarray(action)))
                states.append(inner.state.tolist())
                dist.append(float(info["distance_to_target"]))
                if terminated or truncated:
                    break
            out.append(
                {
                    "start": x0.tolist(),
                    "states": states,
                    "d_target": dist,
                    "reach_time": info["reach_time"],
                    "end": info["termination_reason"],
                }
            )
    finally:
        inner.terminate_on_target = old
    return out
