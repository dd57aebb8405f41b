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

:func:`evaluate` also takes a Stable-Baselines3 ``VecEnv`` of reach-avoid envs
(``DummyVecEnv``, ``SubprocVecEnv``; see :func:`evaluate` for how episodes, seeds and starts
are spread over its envs).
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


class _Tracker:
    """One episode's first reach and whether the state left the target after it."""

    __slots__ = ("left_after_reach", "reach", "steps")

    def __init__(self) -> None:
        self.reach: int | None = None
        self.left_after_reach = False
        self.steps = 0

    def update(self, info: dict[str, Any]) -> None:
        """Account for one step's ``info``."""
        self.steps += 1
        if self.reach is None and info["reach_time"] is not None:
            self.reach = int(info["reach_time"])
        elif self.reach is not None and info["distance_to_target"] > 0.0:
            self.left_after_reach = True

    def record(
        self, ep: int, start: tuple[float, ...], info: dict[str, Any], stability: bool
    ) -> EpisodeRecord:
        """The record of the episode that ended with ``info``."""
        reach, left_after_reach = self.reach, self.left_after_reach
        reason = info["termination_reason"]
        outcome = "timeout"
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
        reach_time = reach if outcome == "success" else None
        return EpisodeRecord(ep, start, outcome, reach_time, stable, self.steps)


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
    track = _Tracker()
    state: Any = None  # a policy's recurrent state (held decisions), passed back as in SB3
    begin = True
    while True:
        action, state = policy.predict(obs, state=state, episode_start=begin, deterministic=True)
        begin = False
        obs, _r, terminated, truncated, info = inner.step(int(np.asarray(action)))
        track.update(info)
        if terminated or truncated:
            break
    return track.record(ep, start, info, stability)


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
    env: gym.Env[Any, Any] | Any,
    n_episodes: int = 1000,
    seed: int | None = 12345,
    stability: bool | None = None,
    starts: np.ndarray | None = None,
) -> EvaluationResult:
    """Roll out ``policy`` greedily and compute the paper's metrics.

    With a Stable-Baselines3 ``VecEnv`` of ``k`` reach-avoid envs (of one task: same state
    dimension and horizon) the envs step together and the policy gets batches ``(k,
    obs_dim)`` (with SB3's ``state`` / ``episode_start``), as in SB3's ``evaluate_policy``:

    * env ``i`` runs ``(n + i) // k`` of the ``n`` episodes (SB3's split); the records are
      numbered env by env (env 0's episodes first);
    * ``seed`` seeds env ``i`` with ``seed + i`` (SB3's ``VecEnv.seed``) at its first reset,
      later episodes start where its auto-reset puts them;
    * ``starts``: episode ``j`` starts at ``starts[j]``, set by resetting its env through
      ``env_method("reset", options={"initial_state": x0})`` (so a VecEnv wrapped in a
      ``VecEnvWrapper``, which such resets would bypass, is refused with ``starts``).

    A ``VecEnv`` of one env therefore gives the records of the plain env for the same
    ``seed`` (or ``starts``), and with ``starts`` any ``k`` does (the dynamics are
    deterministic). Unlike a plain env, which is stepped unwrapped, a VecEnv is stepped
    through its wrappers. The envs are left in an episode (reset them before reuse).

    Args:
        policy: Object with SB3-style ``predict``.
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`, or an SB3
            ``VecEnv`` of them.
        n_episodes: Number of episodes (ignored when ``starts`` is given).
        seed: Seeds the env once; use a seed disjoint from training.
        stability: Also measure the stable rate by running past the first reach. ``None``:
            only for the inverted pendulum (with a ``SubprocVecEnv``: envs made by
            ``gymnasium.make("spt_dgpq/InvertedPendulum-v0")``; pass it for others).
        starts: Optional explicit initial states ``(n, d)``.

    Returns:
        An :class:`EvaluationResult`.

    Raises:
        ConfigError: Not a reach-avoid env (or VecEnv of them, of one task), no
            ``predict``, bad ``starts`` or ``n_episodes`` (also: more episodes than fit
            :data:`MAX_EVAL_BYTES`), ``starts`` with a ``VecEnvWrapper``.
    """
    venv = _vec_env(env)
    if venv is not None:
        return _evaluate_vec(policy, venv, n_episodes, seed, stability, starts)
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


# ---------------------------------------------------------------------- VecEnv
_PENDULUM_ID = "spt_dgpq/InvertedPendulum-v0"  # whose stable rate is measured by default


def _vec_env(env: Any) -> Any:
    """``env`` if it is a Stable-Baselines3 ``VecEnv``, else ``None`` (SB3 is optional)."""
    if isinstance(env, gym.Env):
        return None
    try:  # the optional [peers] extra: a VecEnv exists only if it is installed
        from stable_baselines3.common.vec_env import VecEnv
    except ImportError:
        return None
    return env if isinstance(env, VecEnv) else None


def _vec_problem(venv: Any, stability: bool | None) -> tuple[int, int, bool]:
    """``(state dimension, horizon, stability)`` of a VecEnv of one reach-avoid task.

    The envs of a ``DummyVecEnv`` (also inside ``VecEnvWrapper``s) are inspected directly;
    those of another VecEnv (``SubprocVecEnv``) through ``has_attr`` / ``get_attr``.

    Raises:
        ConfigError: An env that is not a reach-avoid env, or envs of different dimensions or
            horizons; with a remote VecEnv and ``stability=None``, an env without a
            ``gymnasium.make`` spec.
    """
    base = getattr(venv, "unwrapped", venv)
    local = getattr(base, "envs", None)
    what = "evaluate() needs a VecEnv of ReachAvoidEnvs (possibly wrapped)"
    if local is not None:
        inners = [e.unwrapped for e in local]
        if not all(isinstance(e, ReachAvoidEnv) for e in inners):
            raise ConfigError(f"env: {what}")
        dims = {e.task.dim for e in inners}
        horizons = {e.horizon for e in inners}
        pendulum = all(type(e).__name__ == "InvertedPendulumEnv" for e in inners)
    else:
        needed = ("horizon", "state", "terminate_on_target", "task")
        if not all(venv.has_attr(a) for a in needed):
            raise ConfigError(f"env: {what}")
        dims = {len(np.asarray(s)) for s in venv.get_attr("state")}
        horizons = {int(h) for h in venv.get_attr("horizon")}
        pendulum = False
        if stability is None:
            specs = venv.get_attr("spec")
            if any(spec is None for spec in specs):
                raise ConfigError(
                    "stability: cannot tell the task of a remote VecEnv's envs made without "
                    "gymnasium.make; pass stability=True or False"
                )
            pendulum = all(spec.id == _PENDULUM_ID for spec in specs)
    if len(dims) != 1 or len(horizons) != 1:
        raise ConfigError(
            f"env: the VecEnv's envs must share one task (state dimensions {sorted(dims)}, "
            f"horizons {sorted(horizons)}); pass envs of one task"
        )
    return dims.pop(), horizons.pop(), pendulum if stability is None else bool(stability)


def _evaluate_vec(
    policy: Policy,
    venv: Any,
    n_episodes: int,
    seed: int | None,
    stability: bool | None,
    starts: np.ndarray | None,
) -> EvaluationResult:
    """:func:`evaluate` on a Stable-Baselines3 VecEnv (see its docstring)."""
    if not hasattr(policy, "predict"):
        raise ConfigError("policy: needs a predict(obs, deterministic=True) method")
    dim, horizon, stable = _vec_problem(venv, stability)
    if starts is not None:
        if getattr(venv, "unwrapped", venv) is not venv:
            raise ConfigError(
                f"starts: cannot be set through the VecEnvWrapper {type(venv).__name__} "
                "(its resets would be bypassed); pass the VecEnv it wraps"
            )
        starts = np.asarray(starts, dtype=np.float64)
        if starts.ndim != 2 or starts.shape[1] != dim:
            raise ConfigError(f"starts: expected shape (n, {dim}), got {starts.shape}")
        n_episodes = starts.shape[0]
    n = check_episode_memory(n_episodes, dim, "n_episodes")
    seed = optional_integer(seed, "seed", 0)
    k = int(venv.num_envs)
    counts = [(n + i) // k for i in range(k)]
    firsts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int).tolist()
    old_flags = list(venv.get_attr("terminate_on_target"))
    venv.env_method("set_wrapper_attr", "terminate_on_target", not stable)
    try:
        records = _vec_rollouts(policy, venv, counts, firsts, seed, stable, starts)
    finally:
        for i, flag in enumerate(old_flags):
            venv.env_method("set_wrapper_attr", "terminate_on_target", flag, indices=[i])
    return _aggregate(records, horizon, stable)


def _vec_rollouts(
    policy: Policy,
    venv: Any,
    counts: list[int],
    firsts: list[int],
    seed: int | None,
    stability: bool,
    starts: np.ndarray | None,
) -> list[EpisodeRecord]:
    """Env ``i`` runs episodes ``firsts[i] .. firsts[i] + counts[i] - 1``; their records."""
    k = len(counts)

    def start_of(i: int) -> tuple[float, ...]:
        return tuple(float(v) for v in venv.get_attr("state", indices=[i])[0])

    def reset_at(i: int, ep: int, first: bool) -> Any:
        opts = {"initial_state": starts[ep]} if starts is not None else None
        env_seed = seed + i if first and seed is not None else None
        obs, _ = venv.env_method("reset", seed=env_seed, options=opts, indices=[i])[0]
        return obs

    if starts is None:
        if seed is not None:
            venv.seed(seed)
        obs = venv.reset()
    else:
        obs = np.stack([reset_at(i, firsts[i], True) for i in range(k)])
    begun = [start_of(i) for i in range(k)]
    done = [0] * k
    tracks = [_Tracker() for _ in range(k)]
    records: list[EpisodeRecord | None] = [None] * sum(counts)
    state: Any = None
    episode_start = np.ones(k, dtype=bool)
    while any(done[i] < counts[i] for i in range(k)):
        actions, state = policy.predict(
            obs, state=state, episode_start=episode_start, deterministic=True
        )
        obs, _rewards, dones, infos = venv.step(np.asarray(actions).reshape(k))
        episode_start = np.asarray(dones, dtype=bool).copy()
        for i in range(k):
            if done[i] >= counts[i]:
                continue  # this env's episodes are over; it is stepped along (as SB3 does)
            tracks[i].update(infos[i])
            if not dones[i]:
                continue
            ep = firsts[i] + done[i]
            records[ep] = tracks[i].record(ep, begun[i], infos[i], stability)
            done[i] += 1
            tracks[i] = _Tracker()
            if done[i] < counts[i]:
                if starts is not None:
                    obs[i] = reset_at(i, ep + 1, False)
                begun[i] = start_of(i)
    return [r for r in records if r is not None]
