"""Deprecated alias of :mod:`spt_dgpq.learner.persist` (moved in 0.2.0); import from there."""

from spt_dgpq.learner.persist import (
    CHECKPOINT_FILE,
    SAVE_FORMAT,
    SAVE_VERSION,
    Logger,
    Resumption,
    TrainingStats,
    agent_metadata,
    join_state,
    jsonable,
    load_agent,
    load_agent_checkpoint,
    read_save,
    save_agent,
    save_agent_checkpoint,
    split_state,
    write_agent,
)

__all__ = [
    "CHECKPOINT_FILE",
    "SAVE_FORMAT",
    "SAVE_VERSION",
    "Logger",
    "Resumption",
    "TrainingStats",
    "agent_metadata",
    "join_state",
    "jsonable",
    "load_agent",
    "load_agent_checkpoint",
    "read_save",
    "save_agent",
    "save_agent_checkpoint",
    "split_state",
    "write_agent",
]
