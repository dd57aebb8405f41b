"""Save format of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace`, both ways, and its checkpoints.

The container is every learner's (:mod:`~spt_dgpq.learner.common.savefile`): a zip of
``metadata.json``
and ``arrays.npz`` (``np.load(allow_pickle=False)``; members size-limited before they are
decompressed), written atomically after what would be written has been loaded back. The
format name is :data:`CPACE_FORMAT` (version :data:`CPACE_VERSION`), so each class refuses
the other's files with one line. The metadata carries the same ``identity`` record as
SPT-DGPQ's format 3 (run id, env id and kwargs, problem fingerprint, seed, resolved config,
experiment) and loading applies the same env checks; without ``env=`` only a registered env
id is built, nothing named by the file is imported. The arrays are the compact learner
state (:func:`~spt_dgpq.learner.cpace.state.compact_state`, prefix ``s/``) and, during the
warm-up, its transitions (prefix ``w/``); everything is validated on load
(:func:`~spt_dgpq.learner.cpace.state.check_compact`).

Version history: 1 = first version.
"""

from __future__ import annotations

import os
from functools import partial
from pathlib import Path
from typing import Any, Protocol, TypeVar

import gymnasium as gym
import numpy as np

from spt_dgpq._checks import integer
from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.common.persist import (
    Resumption,
    SavedLearner,
    check_env_identity,
    check_recorded,
    common_metadata,
    load_file,
    restore_identity,
    save_file,
    saved_env,
)
from spt_dgpq.learner.common.savefile import read_save
from spt_dgpq.learner.cpace.config import CPaceConfig, DerivedSettings
from spt_dgpq.learner.cpace.state import (
    LEVEL_CHECK,
    CPaceStats,
    Warmup,
    alloc_buffers,
    check_compact,
    compact_state,
    grid_levels,
)

__all__ = ["CPACE_FORMAT", "CPACE_VERSION", "CPaceState", "read", "read_cpace", "write"]

CPACE_FORMAT = "spt-cpace-agent"
CPACE_VERSION = 1


class CPaceState(SavedLearner, Protocol):
    """What the save format reads from and writes to an SPT-CPACE agent."""

    inner: ReachAvoidEnv
    config: CPaceConfig
    dim: int
    n: int
    stats: CPaceStats
    settings: DerivedSettings | None
    umax_seen: np.ndarray
    warmup: Warmup
    buffers: dict[str, np.ndarray]
    capacity: int
    hash_slots: int
    levels: int
    par: np.ndarray
    _prev_a: int
    _level_check: int
    interval: int
    _level_mark: tuple[int, int]

    def __init__(
        self, env: gym.Env[Any, Any], *, seed: int | None, config: CPaceConfig
    ) -> None: ...

    def resolved_settings(self) -> dict[str, Any]:
        """The derived settings, JSON-friendly."""

    def _make_par(self) -> None:
        """Set the kernels' parameter vector from the settings."""

    def _start_interval(self, k: int) -> None:
        """Empty learner state at decision interval ``k``."""


_Agent = TypeVar("_Agent", bound=CPaceState)

#: Settings added after the format's first version, with the value that reproduces what an
#: older file's agent did (deploy and training as then).
_LEGACY_DEFAULTS: dict[str, Any] = {
    "merge_radius": 0.0,  # saved before merging: stored everything
    "merge_cover": 0.0,  # saved before the covering budget: stored everything
    "reach_depth": 0,  # saved before the reach look-ahead
    "hold_steps": 0,  # saved before the hold look-ahead
    "check_claims": False,
    "target_inflation": 0.0,  # saved before it: any inside counted
    "check_values": False,  # saved before it: claims checked only
    "escalate_after": 0,  # saved before escalation: the interval never changed
}
_WARM = ("S", "a", "r", "S2", "dn")


# ---------------------------------------------------------------------- reading
def read_cpace(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Metadata and arrays of an SPT-CPACE file (``.zip`` appended if ``path`` is missing).

    Raises:
        SaveFileError: Missing, corrupt, oversized, foreign, SPT-DGPQ or newer-format file.
    """
    p = Path(path)
    try:
        return read_save(p, CPACE_FORMAT, CPACE_VERSION)
    except SaveFileError as exc:
        if "(format 'spt-dgpq-agent')" in str(exc):  # the container check names the format
            raise SaveFileError(
                f"{p}: an SPT-DGPQ agent file, not SPT-CPACE; load it with SPTDGPQ.load"
            ) from None
        raise


# ---------------------------------------------------------------------- writing
def _metadata(agent: CPaceState) -> dict[str, Any]:
    return {
        **common_metadata(agent, CPACE_FORMAT, CPACE_VERSION),
        "dim": agent.dim,
        "n": agent.n,
        "settings": None if agent.settings is None else agent.settings.to_dict(),
        "umax_seen": agent.umax_seen.tolist(),
        "prev_a": agent._prev_a,
        "interval": agent.interval,
        "level_mark": list(agent._level_mark),
    }


def _arrays(agent: CPaceState) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    if agent.settings is not None:
        for k, v in compact_state(agent.buffers, agent.n).items():
            out[f"s/{k}"] = v
    else:
        for k, v in zip(_WARM, agent.warmup.arrays(), strict=True):
            out[f"w/{k}"] = v
    return out


def write(agent: CPaceState, path: str | os.PathLike[str], episode_started: bool | None) -> Path:
    """Write ``agent`` (with ``episode_started`` not ``None``: a checkpoint), atomically.

    What would be written is loaded back first; nothing is written if that fails.

    Raises:
        ConfigError: ``path`` is a directory or cannot be written.
        SaveFileError: The state would not load back (nothing written).
    """
    restore = partial(_restore, type(agent))
    fmt = (CPACE_FORMAT, CPACE_VERSION)
    return save_file(agent, path, episode_started, _metadata(agent), _arrays(agent), fmt, restore)


# ---------------------------------------------------------------------- loading
def read(
    cls: type[_Agent],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool,
    checkpoint: bool,
) -> tuple[_Agent, Resumption | None]:
    """Load a saved SPT-CPACE agent of class ``cls`` (``checkpoint``: and its resumption state).

    Raises:
        SaveFileError: Missing, corrupt, foreign, newer-format or SPT-DGPQ file, an
            unregistered saved env id (without ``env``), another env (without
            ``allow_other_env``), or (``checkpoint``) a plain model file.
    """
    contents = read_cpace(path)
    return load_file(path, contents, env, allow_other_env, checkpoint, partial(_restore, cls))


def _restore(
    cls: type[_Agent],
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool,
) -> _Agent:
    if env is None:
        env = saved_env(meta, path)
    try:
        spec = meta["config"]
        if isinstance(spec, dict):
            spec = {**_LEGACY_DEFAULTS, **spec}
        config = CPaceConfig.from_dict(spec)
    except ConfigError as exc:
        raise SaveFileError(f"{path}: metadata.json has an invalid config ({exc})") from None
    agent = cls(env, config=config, seed=meta.get("seed"))
    if not allow_other_env:
        check_env_identity(meta, agent, path)
    for key in ("n_actions", "obs_dim", "dim"):
        if meta[key] != getattr(agent, key):
            raise SaveFileError(
                f"env: has {key} {getattr(agent, key)}, the file expects {meta[key]!r}; pass "
                "the env the agent was trained on"
            )
    restore_identity(agent, meta, path, legacy=False)
    _restore_state(agent, meta, arrays, path)
    derived = None if agent.settings is None else agent.settings.to_dict()
    check_recorded(meta, path, "derived", derived, "settings")
    return agent


def _restore_interval(agent: CPaceState, meta: dict[str, Any], path: Any) -> None:
    """The decision interval and its escalation mark (files without them: the config's)."""
    cfg = agent.config
    k = meta.get("interval", cfg.decision_interval)
    mark = meta.get("level_mark", [0, 0])
    largest = max(cfg.decision_interval, cfg.max_decision_interval)
    if isinstance(k, bool) or not (isinstance(k, int) and cfg.decision_interval <= k <= largest):
        raise SaveFileError(
            f"{path}: metadata.json interval must be an integer in "
            f"[{cfg.decision_interval}, {largest}] (got {k!r}); re-save the agent"
        )
    ok = isinstance(mark, list) and len(mark) == 2 and all(isinstance(v, int) for v in mark)
    if not ok or mark[0] < 0 or mark[1] < 0:
        raise SaveFileError(
            f"{path}: metadata.json level_mark must be two integers >= 0 "
            f"(got {mark!r}); re-save the agent"
        )
    agent._start_interval(k)
    agent._level_mark = (mark[0], mark[1])


def _restore_state(
    agent: CPaceState, meta: dict[str, Any], arrays: dict[str, np.ndarray], path: Any
) -> None:
    d, A = agent.dim, agent.n_actions
    agent.rng.bit_generator.state = meta["rng_state"]
    agent.num_timesteps = integer(meta["num_timesteps"], "metadata.json num_timesteps", 0)
    agent.stats = CPaceStats.from_record(meta["stats"], f"{path}: metadata.json stats")
    _restore_interval(agent, meta, path)
    agent._prev_a = int(meta.get("prev_a", -1))
    umax_seen = np.asarray(meta["umax_seen"], np.float64)
    if umax_seen.shape != (d,) or not np.all(np.isfinite(umax_seen)):
        raise SaveFileError(f"{path}: metadata.json umax_seen is not a finite ({d},) vector")
    agent.umax_seen = umax_seen
    n = int(meta["n"])
    if meta["settings"] is None:
        w = [arrays[f"w/{k}"] for k in _WARM]
        ok = w[0].ndim == 2 and w[0].shape[1] == d and w[3].shape == w[0].shape
        if not ok or n != 0 or any(x.shape[0] != w[0].shape[0] for x in w):
            raise SaveFileError(f"{path}: corrupt warm-up arrays; re-save the agent")
        agent.warmup = Warmup.from_arrays(d, *w)
        return
    try:
        agent.settings = DerivedSettings.from_dict(meta["settings"], d)
    except ConfigError as exc:
        raise SaveFileError(f"{path}: metadata.json has invalid settings ({exc})") from None
    state = {k[2:]: v for k, v in arrays.items() if k.startswith("s/")}
    why = check_compact(state, n, A, d) if n >= 1 else "no samples"
    if why is not None:
        raise SaveFileError(f"{path}: corrupt learner state ({why}); re-save the agent")
    agent.n = n
    agent._make_par()  # after n: the merge radius depends on the samples stored
    agent.levels = grid_levels(state["X"][:n], agent.settings.R)
    agent._level_check = LEVEL_CHECK
    while agent._level_check <= n:
        agent._level_check *= 2
    agent.buffers, agent.capacity, agent.hash_slots = alloc_buffers(
        state, n, n + 1, 1024, A, agent.settings, agent.par, agent.levels
    )
