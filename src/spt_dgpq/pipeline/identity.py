"""Which run a loaded checkpoint or model belongs to, and how two experiments differ.

A resume continues a run only from its own checkpoint: run ids (save format 3) decide when both
sides have one; older files are compared by seed, resolved learner config and experiment.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.pipeline.config import _LATER_FIELDS

__all__ = [
    "RESUMABLE_FIELDS",
    "check_run_identity",
    "difference",
    "identity_difference",
    "settings_difference",
]


#: The learners whose runs carry an identity (SPT-DGPQ and SPT-CPACE files).
_Agent = BaseLearner


def difference(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    """``key=old there, key=new here`` for the first differing field (nested in learner)."""
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            for sub in sorted(set(a) | set(b)):
                if a.get(sub) != b.get(sub):
                    return f"{key}.{sub}={a.get(sub)!r} there, {sub}={b.get(sub)!r} here"
        return f"{key}={a!r} there, {key}={b!r} here"
    return "same settings, different hash"


#: Experiment fields a resume may change (``train --resume --steps``); the rest is the run.
RESUMABLE_FIELDS = ("steps", "checkpoint_every")


def _run_fields(experiment: Mapping[str, Any]) -> dict[str, Any]:
    """An experiment record without the resumable fields, with every field it may lack.

    A record written before a field existed meant its default then (a missing ``algo`` is an
    SPT-DGPQ run, not the library's default learner of today).
    """
    out = {k: v for k, v in experiment.items() if k not in RESUMABLE_FIELDS}
    for key, default in _LATER_FIELDS.items():
        if out.get(key) is None:
            out[key] = default
    return out


def settings_difference(saved: _Agent, reference: _Agent) -> str | None:
    """The first of seed, learner setting and experiment field that differs (``None``: none)."""
    if saved.seed != reference.seed:
        return f"seed {saved.seed!r} there, {reference.seed!r} here"
    mine, theirs = asdict(reference.config), asdict(saved.config)
    for key in sorted(mine):
        if mine[key] != theirs.get(key):
            return f"learner {key}={theirs.get(key)!r} there, {mine[key]!r} here"
    if saved.experiment is not None and reference.experiment is not None:
        a, b = _run_fields(saved.experiment), _run_fields(reference.experiment)
        if a != b:
            return difference(a, b)
    return None


def identity_difference(saved: _Agent, reference: _Agent, run_id: Any) -> str | None:
    """How a loaded checkpoint/model differs from the run it is meant for (``None``: same).

    With run ids on both sides (format 3, run directories of this version) they decide: the
    same id is the same run, even if a later library resolves some default differently. Older
    files (no run id) are compared by seed and resolved learner config.

    Args:
        saved: The loaded agent (its ``run_id``, ``seed``, ``config`` and ``experiment``).
        reference: An untrained agent built from the run's config.
        run_id: The run id recorded in ``config.json`` (``None`` for older directories).
    """
    if run_id is not None and saved.run_id == run_id:
        return None
    why = settings_difference(saved, reference)
    if why is not None or (run_id is None and saved.run_id is None):
        return why
    there = "none" if saved.run_id is None else str(saved.run_id)[:12]
    here = "none" if run_id is None else str(run_id)[:12]
    return f"run id {there} there, {here} in config.json"


def check_run_identity(
    saved: _Agent,
    reference: _Agent,
    run_id: Any,
    path: Path,
    field_name: str = "RUN_DIR",
) -> None:
    """Refuse a checkpoint or model that belongs to another run than ``reference``'s.

    Raises:
        ConfigError: Another run id, seed, learner setting or experiment (named).
    """
    why = identity_difference(saved, reference, run_id)
    if why is not None:
        raise ConfigError(
            f"{field_name}: {path} belongs to another run ({why}); remove it to start the run "
            "over, or use the run directory it came from"
        )
