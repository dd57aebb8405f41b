"""Which run a loaded checkpoint or model belongs to, and how two experiments differ.

A resume continues a run only from its own checkpoint: run ids (save format 3) decide when both
sides have one; older files are compared by seed, resolved learner config and experiment. A
file of the run is also compared with what ``config.json`` says the run is: the experiment the
file records (its env id, env kwargs and task content included) must be the one of
``config.json``, so an edited ``config.json`` is never evaluated or resumed as the same run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.pipeline.config import _LATER_FIELDS

__all__ = [
    "RESUMABLE_FIELDS",
    "check_run_identity",
    "checkpoint_env_error",
    "difference",
    "edited_config_error",
    "identity_difference",
    "record_difference",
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


def _nested_difference(old: Any, new: Any, key: str, depth: int = 0) -> str:
    """``key.sub[i] OLD when trained, NEW in config.json`` at the first differing leaf."""
    if isinstance(old, Mapping) and isinstance(new, Mapping) and depth < 12:
        for sub in sorted(set(old) | set(new), key=str):
            if old.get(sub) != new.get(sub):
                return _nested_difference(old.get(sub), new.get(sub), f"{key}.{sub}", depth + 1)
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new) and depth < 12:
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            if a != b:
                return _nested_difference(a, b, f"{key}[{i}]", depth + 1)
    return f"{key} {_short(old)} when trained, {_short(new)} in config.json"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def record_difference(saved: _Agent, reference: _Agent) -> str | None:
    """How ``reference``'s experiment (``config.json``'s) differs from the one ``saved`` records.

    Only the fields that make the run (not ``steps`` / ``checkpoint_every``, which a resume may
    raise) are compared; ``None``: the same, or one side records no experiment (a file saved
    outside the pipeline).
    """
    if saved.experiment is None or reference.experiment is None:
        return None
    a, b = _run_fields(saved.experiment), _run_fields(reference.experiment)
    if a == b:
        return None
    key = next(k for k in sorted(set(a) | set(b), key=str) if a.get(k) != b.get(k))
    return _nested_difference(a.get(key), b.get(key), str(key))


def check_run_identity(
    saved: _Agent,
    reference: _Agent,
    run_id: Any,
    path: Path,
    field_name: str = "RUN_DIR",
) -> None:
    """Refuse a checkpoint or model that belongs to another run than ``reference``'s.

    Raises:
        ConfigError: Another run id, seed, learner setting or experiment (named), or the run's
            ``config.json`` no longer describes the experiment the file was trained on (an
            edited env id, env kwargs or task: named).
    """
    why = identity_difference(saved, reference, run_id)
    if why is not None:
        raise ConfigError(
            f"{field_name}: {path} belongs to another run ({why}); remove it to start the run "
            "over, or use the run directory it came from"
        )
    edited = record_difference(saved, reference)
    if edited is not None:
        raise edited_config_error(path, edited, field_name)


def edited_config_error(path: Path, why: str, field_name: str = "RUN_DIR") -> ConfigError:
    """The one-line error of a run file that ``config.json`` no longer describes."""
    return ConfigError(
        f"{field_name}: config.json was changed since {path} was written ({why}); restore it, "
        "or train a new run with the new settings"
    )


def checkpoint_env_error(path: Path, reference: _Agent, exc: SaveFileError) -> ConfigError:
    """A checkpoint refused for the env of ``config.json`` (``exc``): what changed, named.

    The checkpoint is loaded once more on the env it records (a registered id: nothing is
    imported) to name the first differing field; if that fails too, ``exc`` says what.
    """
    why = str(exc).removeprefix("env: ")
    try:
        theirs = type(reference).load_checkpoint(path)
    except ConfigError:  # (SaveFileError included)
        return edited_config_error(path, why)
    try:
        return edited_config_error(path, record_difference(theirs, reference) or why)
    finally:
        theirs.env.close()
