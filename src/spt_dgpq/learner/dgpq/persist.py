"""The :class:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ` save format, both ways, and its checkpoints.

A saved agent is a zip of ``metadata.json`` (settings, counters, generator state and the
scalar entries of the table/GP state dicts) and ``arrays.npz`` (their arrays); no pickle (the
container: :mod:`spt_dgpq.learner.common.savefile`). A checkpoint is the same file plus a
``checkpoint`` entry in the metadata holding the resumption state (the environment's
``np_random`` state, the step target and interval of the interrupted
:meth:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ.learn` call). The records every format shares
(identity, env checks, resumption) are in :mod:`spt_dgpq.learner.common.persist`.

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

:func:`write` and :func:`read` are what :class:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ`'s ``save``,
``load``, ``save_checkpoint`` and ``load_checkpoint`` delegate to (through
:class:`~spt_dgpq.learner.common.base.BaseLearner`); they read and write the agent's public
attributes only, and build the agent with the class they are given.
"""

from __future__ import annotations

import math
import os
from functools import partial
from pathlib import Path
from typing import Any, Protocol, TypeVar

import gymnasium as gym
import numpy as np

from spt_dgpq._checks import integer
from spt_dgpq._errors import ConfigError, SaveFileError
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
from spt_dgpq.learner.common.savefile import (
    MAX_ARRAYS_BYTES,
    MAX_METADATA_BYTES,
    join_state,
    read_save,
    split_state,
)
from spt_dgpq.learner.dgpq.config import DGPQConfig
from spt_dgpq.learner.dgpq.gp import SparseOnlineGP
from spt_dgpq.learner.dgpq.lower import LipschitzLowerTable
from spt_dgpq.learner.dgpq.qtable import LipschitzQTable
from spt_dgpq.learner.dgpq.stats import TrainingStats

__all__ = [
    "MAX_ARRAYS_BYTES",
    "MAX_METADATA_BYTES",
    "SAVE_FORMAT",
    "SAVE_VERSION",
    "agent_metadata",
    "read",
    "write",
]


class DGPQState(SavedLearner, Protocol):
    """What the save format reads from and writes to an SPT-DGPQ agent."""

    config: DGPQConfig
    obs_scale: np.ndarray
    obs_offset: np.ndarray
    reward_scale: float
    v_max: float
    stats: TrainingStats
    table: LipschitzQTable
    lower: LipschitzLowerTable
    gps: list[SparseOnlineGP]

    def __init__(self, env: gym.Env[Any, Any], *, seed: int | None, config: DGPQConfig) -> None: ...

    def resolved_settings(self) -> dict[str, Any]:
        """Values derived at construction, JSON-friendly."""


_Agent = TypeVar("_Agent", bound=DGPQState)

#: Format name of :class:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ` files.
SAVE_FORMAT = "spt-dgpq-agent"
#: Current version of that format (history in the module docstring).
SAVE_VERSION = 3


# ---------------------------------------------------------------------- saving
def agent_metadata(agent: DGPQState) -> dict[str, Any]:
    """The ``metadata.json`` record of ``agent`` (without the state-dict scalars)."""
    return {
        **common_metadata(agent, SAVE_FORMAT, SAVE_VERSION),
        "obs_scale": agent.obs_scale.tolist(),
        "obs_offset": agent.obs_offset.tolist(),
        "reward_scale": agent.reward_scale,
        "v_max": agent.v_max,
    }


def write(agent: DGPQState, path: str | os.PathLike[str], episode_started: bool | None) -> Path:
    """Write ``agent`` (with ``episode_started`` not ``None``: a checkpoint), atomically.

    What would be written is first loaded back (the same checks as :func:`read`), so a file
    that ``load`` would reject is never written.

    Args:
        agent: The agent.
        path: Target file; ``.zip`` is appended if missing.
        episode_started: For a checkpoint (at an episode boundary): whether the env has had
            its first (seeded) reset; ``None`` for a model file.

    Returns:
        The written path.

    Raises:
        ConfigError: ``path`` is a directory or cannot be written (one line).
        SaveFileError: The state would not load back (e.g. non-finite values); nothing is
            written.
    """
    meta = agent_metadata(agent)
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
    restore = partial(_restore, type(agent))
    fmt = (SAVE_FORMAT, SAVE_VERSION)
    return save_file(agent, path, episode_started, meta, arrays, fmt, restore, allow_nan=True)


# ---------------------------------------------------------------------- loading
def read(
    cls: type[_Agent],
    path: str | os.PathLike[str],
    env: gym.Env[Any, Any] | None,
    allow_other_env: bool,
    checkpoint: bool,
) -> tuple[_Agent, Resumption | None]:
    """Load a saved agent of class ``cls`` (with ``checkpoint``: and its resumption state).

    Raises:
        SaveFileError: Missing, corrupt, foreign or newer-format file, an unregistered saved
            env id (without ``env``), an ``env`` other than the saved one (unless
            ``allow_other_env``), or (``checkpoint``) a plain model file.
    """
    contents = read_save(Path(path), SAVE_FORMAT, SAVE_VERSION)
    return load_file(path, contents, env, allow_other_env, checkpoint, partial(_restore, cls))


def _saved_int(meta: dict[str, Any], key: str, path: str | os.PathLike[str]) -> int:
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SaveFileError(
            f"{path}: metadata.json {key} must be an integer >= 1 (got {value!r}); re-save "
            "the agent"
        )
    return value


def _restore_scales(agent: DGPQState, meta: dict[str, Any], path: str | os.PathLike[str]) -> None:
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
    used = {"obs_scale": agent.obs_scale.tolist(), "obs_offset": agent.obs_offset.tolist()}
    used.update(reward_scale=agent.reward_scale, v_max=agent.v_max)
    for key, value in used.items():  # the values the identity records (format 3)
        check_recorded(meta, path, key, value, key)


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
    restore_identity(agent, meta, path, legacy=int(meta["format_version"]) < 3)
    scalars = meta.get("scalars", {})
    try:
        agent.table.load_state_dict(join_state("table/", arrays, scalars))
        if int(meta.get("format_version", 1)) >= 2:
            agent.lower.load_state_dict(join_state("lower/", arrays, scalars))
        for i, gp in enumerate(agent.gps):
            gp.load_state_dict(join_state(f"gp{i}/", arrays, scalars))
        agent.rng.bit_generator.state = meta["rng_state"]
        agent.num_timesteps = integer(meta.get("num_timesteps", 0), "num_timesteps", 0)
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        raise SaveFileError(f"{path}: corrupt agent state ({exc})") from None
    agent.stats = TrainingStats.from_record(meta.get("stats", {}), f"{path}: metadata.json stats")
    return agent
