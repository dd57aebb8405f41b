"""Evaluation of a policy on a reach-avoid env: the paper's four metrics (section VI-D).

* success rate: the target is reached within ``T`` without touching the unsafe set;
* collision rate: the episode ended on a safety violation;
* mean reach time: over all episodes, failures counting as ``T + 1`` (the paper's rule);
* stable rate (pendulum): reached, and stayed in the target from the first reach until
  ``T`` (the env is run past the first reach for this, ``terminate_on_target=False``).

Any object with an SB3-style ``predict(obs, deterministic=True) -> (action, state)`` is a
policy (:class:`Policy`). An evaluation keeps one record per episode: a count of episodes whose
records (and starts) would need more than :data:`MAX_EVAL_BYTES` of memory is refused before
anything is allocated (:func:`check_episode_memory`).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from spt_dgpq._checks import integer, is_real, optional_integer
from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_text
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv

__all__ = [
    "MAX_EVAL_BYTES",
    "EpisodeRecord",
    "EvaluationResult",
    "Policy",
    "check_episode_memory",
    "episode_bytes",
    "evaluate",
    "read_records",
    "valid_summary",
]


#: Memory an evaluation may use for its starts and episode records (4 GiB).
MAX_EVAL_BYTES = 4 * 2**30


def episode_bytes(dim: int) -> int:
    """Estimated memory of one evaluated episode with a ``dim``-dimensional state (bytes).

    Its start as drawn (rejection sampling draws about twice as many) and kept, its
    :class:`EpisodeRecord` (with the start as a tuple of floats) and its ``episodes.csv`` row;
    an episode's steps are not kept, so the horizon does not enter.
    """
    return 512 + 96 * max(int(dim), 1)


def check_episode_memory(n: int, dim: int, field: str = "n_episodes") -> int:
    """``n``, if an evaluation of ``n`` episodes fits :data:`MAX_EVAL_BYTES`.

    Raises:
        ConfigError: ``n`` is not an integer >= 1, or its episodes would need more memory than
            the limit (one line naming ``field``, the estimate and the largest count that fits).
    """
    n = integer(n, field, 1)
    each = episode_bytes(dim)
    if n * each > MAX_EVAL_BYTES:
        raise ConfigError(
            f"{field}: {n} episodes would need about {n * each / 2**30:.1f} GiB of memory "
            f"({each} bytes each for a {dim}-dimensional state); at most "
            f"{MAX_EVAL_BYTES // each} fit the limit of {MAX_EVAL_BYTES // 2**30} GiB, pass fewer"
        )
    return n


class Policy(Protocol):
    """Anything with SB3's ``predict`` signature."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[Any, Any]:
        """Return ``(action, state)``."""
        ...


@dataclass(frozen=True)
class EpisodeRecord:
    """One evaluation episode.

    Attributes:
        episode: Index of the episode.
        start: Initial state ``(d,)``.
        outcome: ``"success"``, ``"collision"``, ``"timeout"``, ``"non_finite"`` or
            ``"out_of_bounds"``.
        reach_time: Step of the first reach (successes only).
        stable: Stayed in the target from the first reach until ``T`` (``None`` when the
            stable rate is not measured).
        steps: Steps taken.
    """

    episode: int
    start: tuple[float, ...]
    outcome: str  # "success" | "collision" | "timeout" | "non_finite" | "out_of_bounds"
    reach_time: int | None
    stable: bool | None
    steps: int


@dataclass
class EvaluationResult:
    """Aggregate metrics (rates in [0, 1], times in steps) and per-episode records.

    Attributes:
        n_episodes: Episodes evaluated.
        horizon: ``T``.
        success_rate: Fraction reaching the target within ``T`` without a collision.
        collision_rate: Fraction ending on a safety violation.
        mean_reach_time: Mean over all episodes, failures counting ``T + 1``.
        stable_rate: Fraction reached and stayed (``None`` when not measured).
        success_reach_time_mean: Mean reach time over successes (``None`` without any).
        success_reach_time_percentiles: ``p5``, ``p25``, ``p50``, ``p75``, ``p95`` over
            successes.
        records: One :class:`EpisodeRecord` per episode.
    """

    n_episodes: int
    horizon: int
    success_rate: float
    collision_rate: float
    mean_reach_time: float
    stable_rate: float | None
    success_reach_time_mean: float | None
    success_reach_time_percentiles: dict[str, float] = field(default_factory=dict)
    records: list[EpisodeRecord] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """Metrics without the records (JSON-friendly)."""
        d = asdict(self)
        d.pop("records")
        return d

    def records_csv(self) -> str:
        """Per-episode records as CSV text."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["episode", "start", "outcome", "reach_time", "stable", "steps"])
        for r in self.records:
            start = " ".join(repr(float(v)) for v in r.start)
            w.writerow(
                [
                    r.episode,
                    start,
                    r.outcome,
                    "" if r.reach_time is None else r.reach_time,
                    "" if r.stable is None else int(r.stable),
                    r.steps,
                ]
            )
        return buf.getvalue()

    def save_records(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`records_csv` atomically."""
        return atomic_write_text(path, self.records_csv())


def _as_float(value: Any) -> float:
    """``float(value)`` of a real, ``nan`` for anything else (an integer beyond the floats too)."""
    if not is_real(value):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


def _rate(value: Any) -> bool:
    v = _as_float(value)
    return math.isfinite(v) and 0.0 <= v <= 1.0


def valid_summary(summary: Any) -> bool:
    """Whether ``summary`` is an :meth:`EvaluationResult.summary` a run could have written.

    A stored summary that is not (``{}``, ``"garbage"``, a rate outside ``[0, 1]``, a non-finite
    time) is treated as corrupt by the readers (the run is redone), never shown as a number.
    """
    if not isinstance(summary, dict):
        return False
    n, horizon = summary.get("n_episodes"), summary.get("horizon")
    if not isinstance(n, int) or not isinstance(horizon, int) or isinstance(n, bool):
        return False
    if n < 1 or horizon < 1 or isinstance(horizon, bool):
        return False
    if not (_rate(summary.get("success_rate")) and _rate(summary.get("collision_rate"))):
        return False
    stable = summary.get("stable_rate")
    if stable is not None and not _rate(stable):
        return False
    times = (summary.get("mean_reach_time"), summary.get("success_reach_time_mean"))
    for k, v in enumerate(times):
        if v is None and k == 1:  # no success: no mean over successes
            continue
        if not 0.0 <= _as_float(v) <= horizon + 1:
            return False  # (NaN fails the comparison)
    return True


def read_records(path: str | os.PathLike[str]) -> list[EpisodeRecord]:
    """Parse an ``episodes.csv`` written by :meth:`EvaluationResult.save_records`.

    Raises:
        ConfigError: The file is missing or not an episodes table (naming the file).
    """
    try:
        rows = list(csv.DictReader(Path(path).read_text(encoding="utf-8").splitlines()))
        return [
            EpisodeRecord(
                episode=int(r["episode"]),
                start=tuple(float(v) for v in r["start"].split()),
                outcome=r["outcome"],
                reach_time=None if r["reach_time"] == "" else int(r["reach_time"]),
                stable=None if r["stable"] == "" else bool(int(r["stable"])),
                steps=int(r["steps"]),
            )
            for r in rows
        ]
    except (OSError, UnicodeDecodeError, csv.Error, KeyError, ValueError, AttributeError) as exc:
        raise ConfigError(f"episodes: cannot read {path} ({exc})") from None


def _check_inputs(
    policy: Policy, env: gym.Env[Any, Any], n_episodes: int, starts: np.ndarray | None
) -> tuple[ReachAvoidEnv, int, np.ndarray | None]:
    inner = env.unwrapped
    if not isinstance(inner, ReachAvoidEnv):
        raise ConfigError("env: evaluate() needs a ReachAvoidEnv (possibly wrapped)")
    if not hasattr(policy, "predict"):
        raise ConfigError("policy: needs a predict(obs, deterministic=True) method")
    if starts is not None:
        starts = np.asarray(starts, dtype=np.float64)
        if starts.ndim != 2 or starts.shape[1] != inner.task.dim:
            raise ConfigError(f"starts: expected shape (n, {inner.task.dim}), got {starts.shape}")
        n_episodes = starts.shape[0]
    return inner, check_episode_memory(n_episodes, inner.task.dim, "n_episodes"), starts


def _episode(
    policy: Policy,
    inner: ReachAvoidEnv,
    ep: int,
    seed: int | None,
    x0: np.ndarray | None,
    stability: bool,
) -> EpisodeRecord:
    """Run one greedy episode and classify it."""
    opts = None if x0 is None else {"initial_state": x0}
    obs, info = inner.reset(seed=seed, options=opts)
    start = tuple(float(v) for v in inner.state)
    reach: int | None = None
    left_after_reach = False
    outcome = "timeout"
    steps = 0
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _r, terminated, truncated, info = inner.step(int(np.asarray(action)))
        steps += 1
        if reach is None and info["reach_time"] is not None:
            reach = int(info["reach_time"])
        elif reach is not None and info["distance_to_target"] > 0.0:
            left_after_reach = True
        if terminated or truncated:
            break
    reason = info["termination_reason"]
    if reach is not None:
        # reached first; a later ending (only possible when running past the first reach
        # for the stable rate) makes it unstable, not a failure
        outcome = "success"
        left_after_reach |= reason in ("unsafe", "non_finite", "out_of_bounds")
    elif reason == "unsafe":
        outcome = "collision"
    elif reason in ("non_finite", "out_of_bounds"):
        outcome = reason
    stable = (reach is not None and not left_after_reach) if stability else None
    return EpisodeRecord(ep, start, outcome, reach if outcome == "success" else None, stable, steps)


def _aggregate(records: list[EpisodeRecord], horizon: int, stability: bool) -> EvaluationResult:
    n = len(records)
    succ = [r for r in records if r.outcome == "success"]
    times = [r.reach_time if r.reach_time is not None else horizon + 1 for r in records]
    st = np.array([float(r.reach_time) for r in succ if r.reach_time is not None])
    pct = {f"p{q}": float(np.percentile(st, q)) for q in (5, 25, 50, 75, 95)} if st.size else {}
    return EvaluationResult(
        n_episodes=n,
        horizon=horizon,
        success_rate=len(succ) / n,
        collision_rate=sum(r.outcome == "collision" for r in records) / n,
        mean_reach_time=float(np.mean(times)),
        stable_rate=(sum(bool(r.stable) for r in records) / n) if stability else None,
        success_reach_time_mean=float(st.mean()) if st.size else None,
        success_reach_time_percentiles=pct,
        records=records,
    )


def evaluate(
    policy: Policy,
    env: gym.Env[Any, Any],
    n_episodes: int = 1000,
    seed: int | None = 12345,
    stability: bool | None = None,
    starts: np.ndarray | None = None,
) -> EvaluationResult:
    """Roll out ``policy`` greedily and compute the paper's metrics.

    Args:
        policy: Object with SB3-style ``predict``.
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`.
        n_episodes: Number of episodes (ignored when ``starts`` is given).
        seed: Seeds the env once; use a seed disjoint from training.
        stability: Also measure the stable rate by running past the first reach. ``None``:
            only for the inverted pendulum.
        starts: Optional explicit initial states ``(n, d)``.

    Returns:
        An :class:`EvaluationResult`.

    Raises:
        ConfigError: Not a reach-avoid env, no ``predict``, bad ``starts`` or
            ``n_episodes`` (also: more episodes than fit :data:`MAX_EVAL_BYTES`).
    """
    inner, n, starts = _check_inputs(policy, env, n_episodes, starts)
    seed = optional_integer(seed, "seed", 0)
    if stability is None:
        stability = type(inner).__name__ == "InvertedPendulumEnv"
    old_flag = inner.terminate_on_target
    inner.terminate_on_target = not stability
    try:
        records = [
            _episode(
                policy,
                inner,
                ep,
                seed if ep == 0 else None,
                None if starts is None else starts[ep],
                stability,
            )
            for ep in range(n)
        ]
    finally:
        inner.terminate_on_target = old_flag
    return _aggregate(records, inner.horizon, stability)
