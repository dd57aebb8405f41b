"""The :class:`~spt_dgpq.learner.agent.SPTDGPQ` save format, both ways, and its checkpoints.

A saved agent is a zip of ``metadata.json`` (settings, counters, generator state and the
scalar entries of the table/GP state dicts) and ``arrays.npz`` (their arrays); no pickle (the
container: :mod:`spt_dgpq.learner.savefile`). A checkpoint is the same file plus a
``checkpoint`` entry in the metadata holding the resumption state (the environment's
``np_random`` state, the step target and interval of the interrupted
:meth:`~spt_dgpq.learner.agent.SPTDGPQ.learn` call). The training counters and log writer
(:class:`TrainingStats`, :class:`Logger`) live in :mod:`spt_dgpq.learner.logger` and are
re-exported here.

Version history of :data:`SAVE_VERSION`: 1 = optimistic table, GPs, learner state; 2 = adds the
lower table (version-1 files load with an empty one); 3 = adds ``identity``: the run id, the
env id and kwargs, a fingerprint of the reach-avoid problem, the seed, the full resolved
learner config and (for runs of the pipeline) the experiment (versions 1-2 load with the
identity rebuilt from their other fields and no run id).

What loading trusts (see ``docs/reliability.md``):

* without ``env=``, only an id that is registered with Gymnasium is built (an id of the form
  ``module:Env``, which ``gymnasium.make`` would import, is refused before anything is
  imported); nothing named by the file is ever imported;
* with ``env=``, an env whose id (or, without ids, whose problem) differs from the saved one
  is refused unless ``allow_other_env=True``;
* members are read with a limit on their decompressed size (:data:`MAX_METADATA_BYTES`,
  :data:`MAX_ARRAYS_BYTES`), checked before decompression; no pickle is ever loaded;
* saving checks that the file it would write loads back, and refuses (writing nothing)
  otherwise.

The functions here are what :class:`~spt_dgpq.learner.agent.SPTDGPQ`'s ``save``, ``load``,
``save_checkpoint`` and ``load_checkpoint`` delegate to; they read and write the agent's
public attributes only.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import gymnasium as gym
import numpy as np

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._version import __version__
from spt_dgpq.learner.config import DGPQConfig
from spt_dgpq.learner.logger import Logger, TrainingStats
from spt_dgpq.learner.savefile import (
    MAX_ARRAYS_BYTES,
    MAX_METADATA_BYTES,
    SAVE_FORMAT,
    SAVE_VERSION,
    check_format,
    env_fingerprint,
    join_state,
    jsonable,
    one_line,
    read_save,
    split_state,
    write_container,
    zip_target,
)

if TYPE_CHECKING:  # the agent imports this module; only the type is needed here
    from spt_dgpq.learner.agent import SPTDGPQ

__all__ = [
    "CHECKPOINT_FILE",
    "MAX_ARRAYS_BYTES",
    "MAX_METADATA_BYTES",
    "SAVE_FORMAT",
    "SAVE_VERSION",
    "Logger",
    "Resumption",
    "TrainingStats",
    "agent_identity",
    "agent_metadata",
    "check_env_identity",
    "env_fingerprint",
    "join_state",
    "jsonable",
    "load_agent",
    "load_agent_checkpoint",
    "read_save",
    "resumption_state",
    "save_agent",
    "save_agent_checkpoint",
    "saved_env",
    "split_state",
    "write_agent",
]

#: Default checkpoint file name inside ``log_dir`` (see :meth:`SPTDGPQ.learn`).
CHECKPOINT_FILE = "checkpoint.zip"

_BIT_GENERATORS: dict[str, Callable[[], np.random.BitGenerator]] = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
    "MT19937": np.random.MT19937,
    "Philox": np.random.Philox,
    "SFC64": np.random.SFC64,
}

_Agent = TypeVar("_Agent", bound="SPTDGPQ")


# ---------------------------------------------------------------------- identity
def agent_identity(agent: SPTDGPQ) -> dict[str, Any]:
    """What identifies the run an agent belongs to (saved as ``identity``, format 3).

    ``run_id`` (set by the pipeline: fixed for the life of a run and kept by its checkpoints;
    ``None`` for an agent used on its own), ``env_id``,
    ``env_kwargs``, ``env`` (:func:`env_fingerprint`), ``seed``, ``config`` (the full resolved
    :class:`DGPQConfig`), ``resolved`` (:meth:`SPTDGPQ.resolved_settings`) and
    ``experiment`` (the pipeline's experiment record, or ``None``).
    """
    record = {
        "run_id": agent.run_id,
        "env_id": agent.env_id,
        "env_kwargs": jsonable(agent.env_kwargs),
        "env": env_fingerprint(agent.env),
        "seed": agent.seed,
        "config": asdict(agent.config),
        "resolved": agent.resolved_settings(),
        "experiment": jsonable(agent.experiment),
    }
    out: dict[str, Any] = json.loads(json.dumps(jsonable(record)))
    return out


# ---------------------------------------------------------------------- saving
def agent_metadata(agent: SPTDGPQ) -> dict[str, Any]:
    """The ``metadata.json`` record of ``agent`` (without the state-dict scalars)."""
    return {
        "format": SAVE_FORMAT,
        "format_version": SAVE_VERSION,
        "library_version": __version__,
        "class": type(agent).__name__,
        "config": asdict(agent.config),
        "seed": agent.seed,
        "env_id": agent.env_id,
        "env_kwargs": jsonable(agent.env_kwargs),
        "n_actions": agent.n_actions,
        "obs_dim": agent.obs_dim,
        "obs_scale": agent.obs_scale.tolist(),
        "obs_offset": agent.obs_offset.tolist(),
        "reward_scale": agent.reward_scale,
        "v_max": agent.v_max,
        "num_timesteps": agent.num_timesteps,
        "stats": asdict(agent.stats),
        "rng_state": agent.rng.bit_generator.state,
        "identity": agent_identity(agent),
    }


def _check_loadable(
    agent: SPTDGPQ, meta: dict[str, Any], arrays: dict[str, np.ndarray], p: Path
) -> None:
    """Load ``meta`` and ``arrays`` back onto ``agent.env``; refuse what would not load."""
    try:
        check_format(meta, p)
        _from_saved(type(agent), meta, arrays, p, agent.env, allow_other_env=True)
        if "checkpoint" in meta:
            resumption_state(meta["checkpoint"], p)
    except SaveFileError as exc:
        raise SaveFileError(
            f"{p}: not saved (nothing written): the file would not load back ({exc}); the "
            "agent's state is not finite or not consistent"
        ) from None


def write_agent(agent: SPTDGPQ, path: str | os.PathLike[str], meta: dict[str, Any]) -> Path:
    """Write ``meta`` and the agent's table, lower table and GP states, atomically.

    What would be written is first loaded back (the same checks as :func:`load_agent`), so a
    file that ``load`` would reject is never written.

    Args:
        agent: The agent whose learner state is written.
        path: Target file; ``.zip`` is appended if missing.
        meta: The metadata record (its ``scalars`` entry is set here).

    Returns:
        The written path.

    Raises:
        ConfigError: ``path`` is a directory or cannot be written (one line).
        SaveFileError: The state would not load back (e.g. non-finite values); nothing is
            written.
    """
    p = zip_target(path)
    arrays: dict[str, np.ndarray] = {}
    scalars: dict[str, Any] = {}
    for key, tvalue in agent.table.state_dict().items():
        split_state(f"table/{key}", tvalue, arrays, scalars)
    for key, tvalue in agent.lower.state_dict().items():
        split_state(f"lower/{key}", tvalue, arrays, scalars)
    for i, gp in enumerate(agent.gps):
        for key, value in gp.state_dict().items():
            split_state(f"gp{i}/{key}", value, arrays, scalars)
    meta["scalars"] = scalars
    try:
        text = json.dumps(meta, indent=2, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise SaveFileError(f"{p}: not saved: metadata is not JSON ({one_line(exc)})") from None
    _check_loadable(agent, json.loads(text), arrays, p)
    return write_container(p, text, arrays)


def save_agent(agent: SPTDGPQ, path: str | os.PathLike[str]) -> Path:
    """Save ``agent`` (see :meth:`SPTDGPQ.save`); returns the written path."""
    return write_agent(agent, path, agent_metadata(agent))


def save_agent_checkpoint(
    agent: SPTDGPQ, path: str | os.PathLike[str], episode_started: bool
) -> Path:
    """Save ``agent`` with its resumption state (see :meth:`SPTDGPQ.save_checkpoint`).

    Args:
        agent: The agent, at an episode boundary.
        path: Target file; ``.zip`` is appended if missing.
        episode_started: Whether the env has had its first (seeded) reset.

    Returns:
        The written path.
    """
    meta = agent_metadata(agent)
    meta["checkpoint"] = {
        "resume_at": "episode_boundary",
        "target_timesteps": agent.target_timesteps,
        "checkpoint_every": agent.checkpoint_every,
        "episode_started": episode_started,
        "env_rng_state": jsonable(agent.env.unwrapped.np_random.bit_generator.state),
    }
    return write_agent(agent, path, meta)


# ---------------------------------------------------------------------- loading
@dataclass(frozen=True)
class Resumption:
    """The resumption state of a checkpoint (see :func:`load_agent_checkpoint`).

    Attributes:
        target_timesteps: Step count at which the interrupted ``learn`` call ends.
        checkpoint_every: Its checkpoint interval (``None``: none).
        episode_started: Whether the env had had its first (seeded) reset.
        env_rng: The environment's ``np_random`` generator at the checkpoint.
    """

    target_timesteps: int
    checkpoint_every: int | None
    episode_started: bool
    env_rng: np.random.Generator


def load_agent(
    cls: type[_Agent],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None = None,
    allow_other_env: bool = False,
) -> _Agent:
    """Load a saved agent of class ``cls`` (see :meth:`SPTDGPQ.load`).

    Raises:
        SaveFileError: Missing, corrupt, foreign or newer-format file, an unregistered saved
            env id (without ``env``), or an ``env`` other than the saved one (unless
            ``allow_other_env``).
    """
    meta, arrays = read_save(Path(path))
    return _from_saved(cls, meta, arrays, path, env, allow_other_env)


def load_agent_checkpoint(
    cls: type[_Agent], path: str | os.PathLike[str], env: gym.Env[Any, Any] | None = None
) -> tuple[_Agent, Resumption]:
    """Load a checkpoint: the agent and its resumption state.

    :meth:`SPTDGPQ.load_checkpoint` applies the resumption state to the agent.

    Raises:
        SaveFileError: Missing, corrupt, foreign or newer-format file, a plain model file
            (no checkpoint state), or an env that differs from the checkpoint's.
    """
    meta, arrays = read_save(Path(path))
    ck = meta.get("checkpoint")
    if not isinstance(ck, dict):
        raise SaveFileError(
            f"{path}: a model file, not a checkpoint (no resumption state); pass a file "
            "written with checkpoint_every / --checkpoint-every"
        )
    agent = _from_saved(cls, meta, arrays, path, env, allow_other_env=False)
    if meta.get("env_id") and agent.env_id and meta["env_id"] != agent.env_id:
        raise SaveFileError(
            f"env: the checkpoint was taken on {meta['env_id']!r}, not {agent.env_id!r}; "
            "pass the same env (or env=None)"
        )
    if agent.env_id and json.loads(json.dumps(jsonable(agent.env_kwargs))) != meta.get(
        "env_kwargs", {}
    ):
        raise SaveFileError(
            "env: its kwargs differ from the checkpoint's; pass the same env (or env=None)"
        )
    return agent, resumption_state(ck, path)


def resumption_state(ck: dict[str, Any], path: str | os.PathLike[str]) -> Resumption:
    """The :class:`Resumption` of a checkpoint's ``checkpoint`` record, validated.

    Raises:
        SaveFileError: A missing or invalid field (one line).
    """
    try:
        target = ck["target_timesteps"]
        every = ck.get("checkpoint_every")
        for name, value in (("target_timesteps", target), ("checkpoint_every", every)):
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int) or value < 0
            ):
                raise ValueError(f"{name} {value!r}")
        state = ck["env_rng_state"]
        bitgen = _BIT_GENERATORS[state["bit_generator"]]()
        bitgen.state = state
        episode_started = bool(ck.get("episode_started", True))
    except (KeyError, TypeError, ValueError) as exc:
        raise SaveFileError(f"{path}: corrupt checkpoint state ({exc})") from None
    return Resumption(target, every, episode_started, np.random.Generator(bitgen))


def _from_saved(
    cls: type[_Agent],
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool = False,
) -> _Agent:
    try:
        return _restore(cls, meta, arrays, path, env, allow_other_env)
    except SaveFileError:
        raise
    except (
        ConfigError,
        KeyError,
        TypeError,
        ValueError,
        AttributeError,
        OverflowError,
        IndexError,
    ) as exc:
        raise SaveFileError(
            f"{path}: corrupt or foreign metadata ({type(exc).__name__}: {one_line(exc)}); "
            "re-save the agent"
        ) from None


def saved_env(meta: dict[str, Any], path: str | os.PathLike[str]) -> gym.Env[Any, Any]:
    """Re-make the env from the saved id and kwargs: registered ids only, nothing imported."""
    env_id = meta.get("env_id")
    if not env_id:
        raise SaveFileError("env: the saved agent has no registered env id; pass env= to load()")
    kwargs = meta.get("env_kwargs", {})
    if not isinstance(env_id, str) or not isinstance(kwargs, dict):
        raise SaveFileError(f"{path}: metadata.json has an invalid env_id / env_kwargs")
    if ":" in env_id or env_id not in gym.registry:
        raise SaveFileError(
            f"env: the file names {env_id!r}, which is not a registered env id; without env= "
            "load() builds only registered ids and never imports a module named by a file: "
            "pass env= (the env the agent was trained on)"
        )
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise SaveFileError(
            f"env: cannot re-make {env_id!r} ({one_line(exc)}); pass env= to load()"
        ) from None


def _saved_int(meta: dict[str, Any], key: str, path: str | os.PathLike[str]) -> int:
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SaveFileError(
            f"{path}: metadata.json {key} must be an integer >= 1 (got {value!r}); re-save "
            "the agent"
        )
    return value


def check_env_identity(meta: dict[str, Any], agent: SPTDGPQ, path: str | os.PathLike[str]) -> None:
    """Refuse an env other than the saved one: another id, or (without ids) another problem."""
    hint = "pass the env the agent was trained on, or allow_other_env=True to load it anyway"
    saved_id = meta.get("env_id")
    if saved_id and agent.env_id and saved_id != agent.env_id:
        raise SaveFileError(
            f"env: the model was saved for {saved_id!r}, not {agent.env_id!r}; {hint}"
        )
    if saved_id and agent.env_id:
        return
    identity = meta.get("identity")
    saved = identity.get("env") if isinstance(identity, dict) else None
    here = env_fingerprint(agent.env)
    if saved is not None and here is not None and saved != here:
        raise SaveFileError(
            f"env: its task or actions differ from those the model was saved with "
            f"({saved_id or 'an unregistered env'}); {hint}"
        )


def _restore_scales(agent: SPTDGPQ, meta: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Set the saved feature scales and value bounds on ``agent``, checked."""
    agent.obs_scale = np.asarray(meta["obs_scale"], dtype=np.float64)
    agent.obs_offset = np.asarray(meta["obs_offset"], dtype=np.float64)
    agent.reward_scale = float(meta["reward_scale"])
    agent.v_max = float(meta["v_max"])
    for name, vec in (("obs_scale", agent.obs_scale), ("obs_offset", agent.obs_offset)):
        if vec.shape != (agent.obs_dim,) or not np.all(np.isfinite(vec)):
            raise SaveFileError(
                f"{path}: metadata.json {name} is not a finite ({agent.obs_dim},) vector"
            )
    if not (math.isfinite(agent.reward_scale) and agent.reward_scale > 0):
        raise SaveFileError(f"{path}: metadata.json reward_scale must be finite and > 0")
    if not math.isfinite(agent.v_max):
        raise SaveFileError(f"{path}: metadata.json v_max must be finite")


def _restore_identity(agent: SPTDGPQ, meta: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Set the saved run id and experiment (format 3; older files have none)."""
    identity = meta.get("identity")
    if identity is None and int(meta["format_version"]) < 3:
        agent.run_id = None
        return
    if not isinstance(identity, dict):
        raise SaveFileError(f"{path}: metadata.json identity is not an object; re-save the agent")
    run_id = identity.get("run_id")
    experiment = identity.get("experiment")
    if run_id is not None and not isinstance(run_id, str):
        raise SaveFileError(f"{path}: metadata.json identity.run_id must be a string or null")
    if experiment is not None and not isinstance(experiment, dict):
        raise SaveFileError(f"{path}: metadata.json identity.experiment must be an object")
    agent.run_id = run_id
    agent.experiment = experiment


def _restore(
    cls: type[_Agent],
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool = False,
) -> _Agent:
    required = ("config", "n_actions", "obs_dim", "obs_scale", "obs_offset")
    missing = [k for k in (*required, "reward_scale", "v_max") if k not in meta]
    if missing:
        raise SaveFileError(f"{path}: metadata.json lacks {missing}; re-save the agent")
    n_actions = _saved_int(meta, "n_actions", path)
    obs_dim = _saved_int(meta, "obs_dim", path)
    if env is None:
        env = saved_env(meta, path)
    try:
        config = DGPQConfig.from_dict(meta["config"])
    except (ConfigError, TypeError) as exc:
        raise SaveFileError(f"metadata.json: invalid config ({exc})") from None
    agent = cls(env, config=config, seed=meta.get("seed"))
    if agent.n_actions != n_actions or agent.obs_dim != obs_dim:
        raise SaveFileError(
            f"env: has {agent.n_actions} actions / obs dim {agent.obs_dim}, the file expects "
            f"{n_actions} / {obs_dim}; pass the env the agent was trained on"
        )
    if not allow_other_env:
        check_env_identity(meta, agent, path)
    _restore_scales(agent, meta, path)
    _restore_identity(agent, meta, path)
    scalars = meta.get("scalars", {})
    try:
        agent.table.load_state_dict(join_state("table/", arrays, scalars))
        if int(meta.get("format_version", 1)) >= 2:
            agent.lower.load_state_dict(join_state("lower/", arrays, scalars))
        for i, gp in enumerate(agent.gps):
            gp.load_state_dict(join_state(f"gp{i}/", arrays, scalars))
        agent.rng.bit_generator.state = meta["rng_state"]
        agent.num_timesteps = int(meta.get("num_timesteps", 0))
        agent.stats = TrainingStats(**dict(meta.get("stats", {})))
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        raise SaveFileError(f"{path}: corrupt agent state ({exc})") from None
    return agent
