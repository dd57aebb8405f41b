"""What every learner's save format shares: identity, the env checks, resumption, writing.

A learner's save file is the container of :mod:`spt_dgpq.learner.common.savefile` (a zip of
``metadata.json`` and ``arrays.npz``, no pickle) with the learner's own format name. This
module holds the records and checks every format has:

* ``identity`` (:func:`agent_identity`): the run id, the env id and kwargs, a fingerprint of the
  reach-avoid problem, the seed, the full resolved learner config and the pipeline's
  experiment record;
* the env checks on load (:func:`saved_env`, :func:`check_env_identity`): without ``env=``
  only an id that is registered with Gymnasium is built (an id of the form ``module:Env``,
  which ``gymnasium.make`` would import, is refused before anything is imported); with
  ``env=``, an env whose id (or, without ids, whose problem) differs from the saved one is
  refused unless ``allow_other_env=True``;
* the ``checkpoint`` record (:func:`checkpoint_record`, :func:`resumption_state`): the
  environment's ``np_random`` state, the step target and interval of the interrupted
  ``learn`` call;
* :func:`write_checked`: what would be written is loaded back first, and nothing is written
  if that fails (a file that ``load`` would refuse is never saved).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

import gymnasium as gym
import numpy as np

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._version import __version__
from spt_dgpq.envs.taskfile import refuse_task_path
from spt_dgpq.learner.common.savefile import (
    check_format,
    env_fingerprint,
    jsonable,
    one_line,
    write_container,
    zip_target,
)

__all__ = [
    "CHECKPOINT_FILE",
    "Resumption",
    "SavedLearner",
    "agent_identity",
    "check_env_identity",
    "check_recorded",
    "checkpoint_record",
    "checkpoint_state",
    "common_metadata",
    "guard_restore",
    "load_file",
    "require_checkpoint",
    "restore_identity",
    "resumption_state",
    "save_file",
    "saved_env",
    "write_checked",
]

#: Default checkpoint file name inside ``log_dir`` (see ``BaseLearner.learn``).
CHECKPOINT_FILE = "checkpoint.zip"

_BIT_GENERATORS: dict[str, Callable[[], np.random.BitGenerator]] = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
    "MT19937": np.random.MT19937,
    "Philox": np.random.Philox,
    "SFC64": np.random.SFC64,
}

_T = TypeVar("_T")
_S = TypeVar("_S", bound="SavedLearner")


class SavedLearner(Protocol):
    """What the shared records read from a learner (a ``BaseLearner`` has all of it)."""

    env: gym.Env[Any, Any]
    env_id: str | None
    env_kwargs: dict[str, Any]
    seed: int | None
    config: Any
    run_id: str | None
    experiment: dict[str, Any] | None
    target_timesteps: int | None
    checkpoint_every: int | None
    n_actions: int
    obs_dim: int
    num_timesteps: int
    stats: Any
    rng: np.random.Generator

    def resolved_settings(self) -> dict[str, Any]:
        """Values derived at construction, JSON-friendly."""


# ---------------------------------------------------------------------- identity
def agent_identity(agent: SavedLearner) -> dict[str, Any]:
    """What identifies the run an agent belongs to (saved as ``identity``).

    ``run_id`` (set by the pipeline: fixed for the life of a run and kept by its checkpoints;
    ``None`` for an agent used on its own), ``env_id``, ``env_kwargs``, ``env``
    (:func:`~spt_dgpq.learner.common.savefile.env_fingerprint`), ``seed``, ``config`` (the
    full resolved learner config), ``resolved`` (the agent's ``resolved_settings()``) and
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


def common_metadata(agent: SavedLearner, fmt: str, version: int) -> dict[str, Any]:
    """The ``metadata.json`` entries every format has (a format adds its own).

    Args:
        agent: The agent saved.
        fmt: The format's name (``check_format`` refuses any other on load).
        version: The format's current version.
    """
    return {
        "format": fmt,
        "format_version": version,
        "library_version": __version__,
        "class": type(agent).__name__,
        "config": asdict(agent.config),
        "seed": agent.seed,
        "env_id": agent.env_id,
        "env_kwargs": jsonable(agent.env_kwargs),
        "n_actions": agent.n_actions,
        "obs_dim": agent.obs_dim,
        "num_timesteps": agent.num_timesteps,
        "stats": asdict(agent.stats),
        "rng_state": agent.rng.bit_generator.state,
        "identity": agent_identity(agent),
    }


def restore_identity(
    agent: SavedLearner, meta: dict[str, Any], path: str | os.PathLike[str], legacy: bool
) -> None:
    """Set the saved run id and experiment on ``agent``, checked.

    Args:
        agent: The agent being loaded.
        meta: The file's metadata.
        path: The file (for messages).
        legacy: The format version predates ``identity``: a missing one means no run id.

    Raises:
        SaveFileError: A malformed ``identity`` record (one line).
    """
    identity = meta.get("identity")
    if identity is None and legacy:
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


def check_recorded(
    meta: dict[str, Any], path: str | os.PathLike[str], key: str, used: Any, field: str
) -> None:
    """Refuse a file whose ``field`` differs from ``identity.resolved[key]``, its record.

    ``identity.resolved`` is the agent's ``resolved_settings()`` when it was saved: the
    values a format also stores in its own fields (SPT-CPACE's ``settings``, SPT-DGPQ's
    scales), which a loaded agent must use unchanged. Files without the record (no
    ``identity``, no ``resolved`` or no ``key`` in it: older versions) are not checked.

    Args:
        meta: The file's metadata.
        path: The file (for messages).
        key: The entry of ``identity.resolved``.
        used: What the loaded agent uses, JSON-friendly (as ``resolved_settings()`` has it).
        field: The metadata field it was read from (for messages).

    Raises:
        SaveFileError: ``identity.resolved`` is not an object, or the values differ (one
            line naming the first differing entry).
    """
    identity = meta.get("identity")
    if not isinstance(identity, dict) or "resolved" not in identity:
        return
    resolved = identity["resolved"]
    if not isinstance(resolved, dict):
        raise SaveFileError(
            f"{path}: metadata.json identity.resolved is not an object; re-save the agent"
        )
    if key not in resolved or resolved[key] == used:
        return
    recorded, sub = resolved[key], ""
    if isinstance(recorded, dict) and isinstance(used, dict):
        names = sorted(set(recorded) | set(used), key=str)
        sub = "." + next(str(k) for k in names if recorded.get(k) != used.get(k))
    raise SaveFileError(
        f"{path}: metadata.json {field}{sub} differs from identity.resolved.{key}{sub}, the "
        "value the agent was saved with (an edited file?); re-save the agent"
    )


# ---------------------------------------------------------------------- the env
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
    try:  # a task path would be opened (and its code imported) on the file's say-so
        refuse_task_path(env_id, kwargs, f"{path}: metadata.json")
    except ConfigError as exc:
        raise SaveFileError(str(exc)) from None
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise SaveFileError(
            f"env: cannot re-make {env_id!r} ({one_line(exc)}); pass env= to load()"
        ) from None


def check_env_identity(
    meta: dict[str, Any], agent: SavedLearner, path: str | os.PathLike[str]
) -> None:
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


# ---------------------------------------------------------------------- checkpoints
@dataclass(frozen=True)
class Resumption:
    """The resumption state of a checkpoint.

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


def checkpoint_record(agent: SavedLearner, episode_started: bool) -> dict[str, Any]:
    """The ``checkpoint`` entry of a checkpoint's metadata (taken at an episode boundary)."""
    return {
        "resume_at": "episode_boundary",
        "target_timesteps": agent.target_timesteps,
        "checkpoint_every": agent.checkpoint_every,
        "episode_started": episode_started,
        "env_rng_state": jsonable(agent.env.unwrapped.np_random.bit_generator.state),
    }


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


def checkpoint_state(
    meta: dict[str, Any], agent: SavedLearner, path: str | os.PathLike[str]
) -> Resumption:
    """The resumption state of a loaded checkpoint, after the checkpoint-only env check.

    Raises:
        SaveFileError: A plain model file (no checkpoint state), an env whose kwargs differ
            from the checkpoint's, or a corrupt record.
    """
    require_checkpoint(meta, path)
    if agent.env_id and json.loads(json.dumps(jsonable(agent.env_kwargs))) != meta.get(
        "env_kwargs", {}
    ):
        raise SaveFileError(
            "env: its kwargs differ from the checkpoint's; pass the same env (or env=None)"
        )
    return resumption_state(meta["checkpoint"], path)


def require_checkpoint(meta: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Refuse a plain model file where a checkpoint is asked for (before building anything)."""
    if not isinstance(meta.get("checkpoint"), dict):
        raise SaveFileError(
            f"{path}: a model file, not a checkpoint (no resumption state); pass a file "
            "written with checkpoint_every / --checkpoint-every"
        )


# ---------------------------------------------------------------------- reading and writing
def guard_restore(path: str | os.PathLike[str], restore: Callable[[], _T]) -> _T:
    """``restore()``, with any error a malformed file can cause turned into one SaveFileError."""
    try:
        return restore()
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


def write_checked(
    path: str | os.PathLike[str],
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    load_back: Callable[[dict[str, Any], Path], None],
    allow_nan: bool = False,
) -> Path:
    """Write a save file atomically, after checking that it loads back.

    Args:
        path: Target file; ``.zip`` is appended if missing.
        meta: The metadata record.
        arrays: The arrays.
        load_back: Loads ``(metadata as read back from its JSON, target path)`` with the
            ``arrays``, raising :class:`SaveFileError` if it would not load.
        allow_nan: Let non-finite floats into the JSON (format compatibility only).

    Returns:
        The written path.

    Raises:
        ConfigError: ``path`` is a directory or cannot be written (one line).
        SaveFileError: The metadata is not JSON or the file would not load back; nothing is
            written.
    """
    p = zip_target(path)
    try:
        text = json.dumps(meta, indent=2, sort_keys=True, allow_nan=allow_nan)
    except (TypeError, ValueError) as exc:
        raise SaveFileError(
            f"{p}: not saved (nothing written): metadata is not finite JSON ({one_line(exc)})"
        ) from None
    try:
        back = json.loads(text)
        load_back(back, p)
        if "checkpoint" in back:
            resumption_state(back["checkpoint"], p)
    except SaveFileError as exc:
        raise SaveFileError(
            f"{p}: not saved (nothing written): the file would not load back ({exc}); the "
            "agent's state is not finite or not consistent"
        ) from None
    return write_container(p, text, arrays)


#: ``restore(meta, arrays, path, env, allow_other_env)``: build the agent a file describes.
Restore = Callable[
    [dict[str, Any], dict[str, np.ndarray], Path, "gym.Env[Any, Any] | None", bool], _T
]


def save_file(
    agent: SavedLearner,
    path: str | os.PathLike[str],
    episode_started: bool | None,
    meta: dict[str, Any],
    arrays: dict[str, np.ndarray],
    fmt: tuple[str, int],
    restore: Restore[Any],
    allow_nan: bool = False,
) -> Path:
    """Save ``agent`` in format ``fmt`` (with ``episode_started`` not ``None``: a checkpoint).

    Adds the ``checkpoint`` record, then writes with :func:`write_checked`, the load-back
    check being the format check and ``restore`` on the agent's env.

    Args:
        agent: The agent saved.
        path: Target file; ``.zip`` is appended if missing.
        episode_started: For a checkpoint (at an episode boundary): whether the env has had
            its first (seeded) reset; ``None`` for a model file.
        meta: The format's metadata record (:func:`common_metadata` plus its own).
        arrays: The format's arrays.
        fmt: ``(format name, version)``.
        restore: Builds the agent from a file's contents (what loading does).
        allow_nan: See :func:`write_checked`.

    Raises:
        ConfigError: ``path`` is a directory or cannot be written.
        SaveFileError: The file would not load back (nothing written).
    """
    if episode_started is not None:
        meta["checkpoint"] = checkpoint_record(agent, episode_started)

    def load_back(back: dict[str, Any], p: Path) -> None:
        check_format(back, p, *fmt)
        guard_restore(p, lambda: restore(back, arrays, p, agent.env, True))

    return write_checked(path, meta, arrays, load_back, allow_nan)


def load_file(
    path: str | os.PathLike[str],
    contents: tuple[dict[str, Any], dict[str, np.ndarray]],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool,
    checkpoint: bool,
    restore: Restore[_S],
) -> tuple[_S, Resumption | None]:
    """Build the agent of a read file (with ``checkpoint``: and its resumption state).

    Args:
        path: The file (for messages).
        contents: Its ``(metadata, arrays)``, format-checked.
        env: The env to attach (``None``: the saved registered id).
        allow_other_env: Attach ``env`` even if it is not the saved one.
        checkpoint: Require a checkpoint and return its resumption state.
        restore: Builds the agent from the contents.

    Raises:
        SaveFileError: One line for anything wrong (see :func:`guard_restore`), a plain model
            file where a checkpoint is asked for, or another env's kwargs.
    """
    meta, arrays = contents
    if checkpoint:
        require_checkpoint(meta, path)
    p = Path(path)
    agent = guard_restore(p, lambda: restore(meta, arrays, p, env, allow_other_env))
    return agent, (checkpoint_state(meta, agent, path) if checkpoint else None)
