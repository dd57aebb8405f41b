"""Save format of :class:`~spt_dgpq.learner.cpace.SPTCPace`, both ways, and its checkpoints.

The container is SPT-DGPQ's (:mod:`~spt_dgpq.learner.persist`): a zip of ``metadata.json``
and ``arrays.npz`` (``np.load(allow_pickle=False)``; members size-limited before they are
decompressed), written atomically after what would be written has been loaded back. The
format name is :data:`CPACE_FORMAT` (version :data:`CPACE_VERSION`), so each class refuses
the other's files with one line. The metadata carries the same ``identity`` record as
SPT-DGPQ's format 3 (run id, env id and kwargs, problem fingerprint, seed, resolved config,
experiment) and loading applies the same env checks; without ``env=`` only a registered env
id is built, nothing named by the file is imported. The arrays are the compact learner
state (:func:`~spt_dgpq.learner.cpace_state.compact_state`, prefix ``s/``) and, during the
warm-up, its transitions (prefix ``w/``); everything is validated on load
(:func:`~spt_dgpq.learner.cpace_state.check_compact`).

Version history: 1 = first version.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar, cast

import gymnasium as gym
import numpy as np

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._version import __version__
from spt_dgpq.learner import persist as _dgpq
from spt_dgpq.learner.cpace_config import CPaceConfig, DerivedSettings
from spt_dgpq.learner.cpace_state import (
    LEVEL_CHECK,
    CPaceStats,
    Warmup,
    alloc_buffers,
    check_compact,
    compact_state,
    grid_levels,
)
from spt_dgpq.learner.persist import Resumption, agent_identity
from spt_dgpq.learner.savefile import (
    SAVE_FORMAT,
    check_format,
    jsonable,
    one_line,
    read_save,
    write_container,
    zip_target,
)

if TYPE_CHECKING:  # the agent imports this module lazily; only the type is needed here
    from spt_dgpq.learner.cpace import SPTCPace

__all__ = [
    "CPACE_FORMAT",
    "CPACE_VERSION",
    "load_cpace",
    "load_cpace_checkpoint",
    "read_cpace",
    "save_cpace",
    "save_cpace_checkpoint",
]

CPACE_FORMAT = "spt-cpace-agent"
CPACE_VERSION = 1

_Agent = TypeVar("_Agent", bound="SPTCPace")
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
        if f"(format {SAVE_FORMAT!r})" in str(exc):  # the container check names the format
            raise SaveFileError(
                f"{p}: an SPT-DGPQ agent file, not SPT-CPACE; load it with SPTDGPQ.load"
            ) from None
        raise


# ---------------------------------------------------------------------- writing
def _metadata(agent: SPTCPace) -> dict[str, Any]:
    return {
        "format": CPACE_FORMAT,
        "format_version": CPACE_VERSION,
        "library_version": __version__,
        "class": type(agent).__name__,
        "config": asdict(agent.config),
        "seed": agent.seed,
        "env_id": agent.env_id,
        "env_kwargs": jsonable(agent.env_kwargs),
        "n_actions": agent.n_actions,
        "obs_dim": agent.obs_dim,
        "dim": agent.dim,
        "n": agent.n,
        "num_timesteps": agent.num_timesteps,
        "stats": asdict(agent.stats),
        "rng_state": agent.rng.bit_generator.state,
        "settings": None if agent.settings is None else agent.settings.to_dict(),
        "umax_seen": agent.umax_seen.tolist(),
        "prev_a": agent._prev_a,
        "identity": agent_identity(cast(Any, agent)),
    }


def _arrays(agent: SPTCPace) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    if agent.settings is not None:
        for k, v in compact_state(agent.buffers, agent.n).items():
            out[f"s/{k}"] = v
    else:
        for k, v in zip(_WARM, agent.warmup.arrays(), strict=True):
            out[f"w/{k}"] = v
    return out


def _write(agent: SPTCPace, path: str | os.PathLike[str], meta: dict[str, Any]) -> Path:
    p = zip_target(path)
    arrays = _arrays(agent)
    try:
        text = json.dumps(meta, indent=2, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise SaveFileError(
            f"{p}: not saved (nothing written): metadata is not finite JSON ({one_line(exc)})"
        ) from None
    try:
        back = json.loads(text)
        check_format(back, p, CPACE_FORMAT, CPACE_VERSION)
        _from_saved(type(agent), back, arrays, p, agent.env, allow_other_env=True)
        if "checkpoint" in back:
            _dgpq.resumption_state(back["checkpoint"], p)
    except SaveFileError as exc:
        raise SaveFileError(
            f"{p}: not saved (nothing written): the file would not load back ({exc})"
        ) from None
    return write_container(p, text, arrays)


def save_cpace(agent: SPTCPace, path: str | os.PathLike[str]) -> Path:
    """Save ``agent`` (see :meth:`SPTCPace.save`); returns the written path."""
    return _write(agent, path, _metadata(agent))


def save_cpace_checkpoint(
    agent: SPTCPace, path: str | os.PathLike[str], episode_started: bool
) -> Path:
    """Save ``agent`` with its resumption state (at an episode boundary)."""
    meta = _metadata(agent)
    meta["checkpoint"] = {
        "resume_at": "episode_boundary",
        "target_timesteps": agent.target_timesteps,
        "checkpoint_every": agent.checkpoint_every,
        "episode_started": episode_started,
        "env_rng_state": jsonable(agent.inner.np_random.bit_generator.state),
    }
    return _write(agent, path, meta)


# ---------------------------------------------------------------------- loading
def load_cpace(
    cls: type[_Agent],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None = None,
    allow_other_env: bool = False,
) -> _Agent:
    """Load a saved SPT-CPACE agent of class ``cls`` (see :meth:`SPTCPace.load`)."""
    meta, arrays = read_cpace(path)
    return _from_saved(cls, meta, arrays, path, env, allow_other_env)


def load_cpace_checkpoint(
    cls: type[_Agent], path: str | os.PathLike[str], env: gym.Env[Any, Any] | None = None
) -> tuple[_Agent, Resumption]:
    """Load a checkpoint: the agent and its resumption state.

    Raises:
        SaveFileError: As :func:`load_cpace`, a plain model file, or another env.
    """
    meta, arrays = read_cpace(path)
    ck = meta.get("checkpoint")
    if not isinstance(ck, dict):
        raise SaveFileError(
            f"{path}: a model file, not a checkpoint (no resumption state); pass a file "
            "written with checkpoint_every / --checkpoint-every"
        )
    agent = _from_saved(cls, meta, arrays, path, env, allow_other_env=False)
    if agent.env_id and json.loads(json.dumps(jsonable(agent.env_kwargs))) != meta.get(
        "env_kwargs", {}
    ):
        raise SaveFileError(
            "env: its kwargs differ from the checkpoint's; pass the same env (or env=None)"
        )
    return agent, _dgpq.resumption_state(ck, path)


def _from_saved(
    cls: type[_Agent],
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool,
) -> _Agent:
    try:
        return _restore(cls, meta, arrays, path, env, allow_other_env)
    except SaveFileError:
        raise
    except (ConfigError, KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise SaveFileError(
            f"{path}: corrupt or foreign metadata ({type(exc).__name__}: "
            f"{one_line(exc)}); re-save the agent"
        ) from None


def _restore(
    cls: type[_Agent],
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool,
) -> _Agent:
    if env is None:
        env = _dgpq.saved_env(meta, path)
    try:
        spec = meta["config"]
        if isinstance(spec, dict) and "merge_radius" not in spec:
            spec = {**spec, "merge_radius": 0.0}  # saved before merging: stored everything
        if isinstance(spec, dict) and "reach_depth" not in spec:
            spec = {**spec, "reach_depth": 0}  # saved before the reach look-ahead: deploy as then
        if isinstance(spec, dict) and "hold_steps" not in spec:
            spec = {**spec, "hold_steps": 0}  # saved before the hold look-ahead: deploy as then
        if isinstance(spec, dict) and "check_claims" not in spec:
            spec = {**spec, "check_claims": False}
        if isinstance(spec, dict) and "target_inflation" not in spec:
            spec = {**spec, "target_inflation": 0.0}  # saved before it: any inside counted
        if isinstance(spec, dict) and "check_values" not in spec:
            spec = {**spec, "check_values": False}  # saved before it: claims checked only
        config = CPaceConfig.from_dict(spec)
    except ConfigError as exc:
        raise SaveFileError(f"{path}: metadata.json has an invalid config ({exc})") from None
    agent = cls(env, config=config, seed=meta.get("seed"))
    if not allow_other_env:
        _dgpq.check_env_identity(meta, cast(Any, agent), path)
    for key in ("n_actions", "obs_dim", "dim"):
        if meta[key] != getattr(agent, key):
            raise SaveFileError(
                f"env: has {key} {getattr(agent, key)}, the file expects {meta[key]!r}; pass "
                "the env the agent was trained on"
            )
    ident = meta.get("identity")
    if not isinstance(ident, dict):
        raise SaveFileError(f"{path}: metadata.json identity is not an object; re-save the agent")
    agent.run_id = ident.get("run_id")
    agent.experiment = ident.get("experiment")
    _restore_state(agent, meta, arrays, path)
    return agent


def _restore_state(
    agent: SPTCPace, meta: dict[str, Any], arrays: dict[str, np.ndarray], path: Any
) -> None:
    d, A = agent.dim, agent.n_actions
    agent.rng.bit_generator.state = meta["rng_state"]
    agent.num_timesteps = int(meta["num_timesteps"])
    agent.stats = CPaceStats(**dict(meta["stats"]))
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
    agent._make_par()
    agent.n = n
    agent.levels = grid_levels(state["X"][:n], agent.settings.R)
    agent._level_check = LEVEL_CHECK
    while agent._level_check <= n:
        agent._level_check *= 2
    agent.buffers, agent.capacity, agent.hash_slots = alloc_buffers(
        state, n, n + 1, 1024, A, agent.settings, agent.par, agent.levels
    )
