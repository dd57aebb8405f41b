"""Deprecated alias of :mod:`spt_dgpq.learner.persist` (moved in 0.2.0); import from there."""

from spt_dgpq.learner.persist import (
    SAVE_FORMAT,
    SAVE_VERSION,
    Logger,
    join_state,
    jsonable,
    read_save,
    split_state,
)

__all__ = [
    "SAVE_FORMAT",
    "SAVE_VERSION",
    "Logger",
    "join_state",
    "jsonable",
    "read_save",
    "split_state",
]
