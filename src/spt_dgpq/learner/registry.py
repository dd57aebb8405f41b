"""The learner registry: every learner named once, with what it supports.

The pipeline (``ExperimentConfig.algo``), the studies (compare's methods, sweeps, the demo,
the reproduction's labels) and the CLI (``--algo``) read this registry, so adding a learner
is its folder and one :func:`register_learner` call::

    from spt_dgpq.learner import LearnerSpec, register_learner

    register_learner(LearnerSpec("my-learner", "My learner", MyLearner, MyConfig))

A learner of the package subclasses :class:`~spt_dgpq.learner.common.base.BaseLearner` (it
is built as ``cls(env, seed=..., **settings)``, trained with ``learn``, saved, loaded,
checkpointed and resumed by the pipeline); a *peer* (the Stable-Baselines3 DQN) has no class
here and is trained by the pipeline's peer path.

:func:`saved_learner` names the registered learner that wrote a save file (from its
``metadata.json``, nothing else read), and :func:`load_learner` loads a model or checkpoint
file of any of them (``spt_dgpq.load`` builds on it).
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq._io import read_zip_member
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.learner.common.savefile import MAX_METADATA_BYTES, one_line
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.config import CPaceConfig
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.learner.dgpq.config import DGPQConfig

__all__ = [
    "LearnerSpec",
    "Variant",
    "ensure_registered",
    "learner_names",
    "learner_spec",
    "learners",
    "load_learner",
    "plugin_learners",
    "register_learner",
    "saved_learner",
    "unregister_learner",
]


@dataclass(frozen=True)
class Variant:
    """A named setting of a learner, one row group of ``spt-dgpq compare``.

    Attributes:
        key: The method's key (``--methods``) and folder name.
        label: Its name in the table.
        settings: Learner settings on top of the learner's defaults.
        default: Run when no methods are chosen (``False``: only on request).
        rank: Position in the table (lower first).
    """

    key: str
    label: str
    settings: Mapping[str, Any] = field(default_factory=dict)
    default: bool = True
    rank: float = 100.0


@dataclass(frozen=True)
class LearnerSpec:
    """One learner: its name, class, settings and what it supports.

    Attributes:
        algo: The key (``ExperimentConfig.algo``, ``--algo``), e.g. ``"spt-cpace"``.
        label: The display name, e.g. ``"SPT-CPACE"``.
        cls: The :class:`~spt_dgpq.learner.common.base.BaseLearner` subclass; ``None`` for a
            peer the pipeline trains itself (the DQN).
        config_class: The dataclass whose fields are the learner's settings (``None``: the
            peer checks its own).
        rewards: The rewards it learns on (``None``: all of them).
        tie_gamma: The SPT reward's ``gamma`` follows a ``gamma`` learner setting (so that
            Eq. 8's ``r_max`` uses the learner's discount).
        extra: The optional pip extra it needs (``None``: none).
        check_settings: Validate the settings with ``config_class.from_dict`` when a run's
            config is made (``False``: only when the agent is built, for settings that are
            completed by per-task defaults first).
        variants: Its rows in comparisons; empty: one row, ``algo`` and ``label``.
    """

    algo: str
    label: str
    cls: type[BaseLearner] | None = None
    config_class: type | None = None
    rewards: tuple[str, ...] | None = None
    tie_gamma: bool = False
    extra: str | None = None
    check_settings: bool = True
    variants: tuple[Variant, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.algo, str) or not self.algo or self.algo != self.algo.strip():
            raise ConfigError(f"algo: a learner needs a non-empty name (got {self.algo!r})")
        if self.cls is not None and not (
            isinstance(self.cls, type) and issubclass(self.cls, BaseLearner)
        ):
            raise ConfigError(f"cls: {self.cls!r} is not a BaseLearner subclass")
        if self.config_class is not None and not is_dataclass(self.config_class):
            raise ConfigError(f"config_class: {self.config_class!r} is not a dataclass")
        if not self.variants:
            object.__setattr__(self, "variants", (Variant(self.algo, self.label),))

    @property
    def resumable(self) -> bool:
        """Whether its runs checkpoint and resume (the learners of the package)."""
        return self.cls is not None

    @property
    def settings_keys(self) -> frozenset[str]:
        """The names of its settings (the fields of :attr:`config_class`)."""
        if self.config_class is None:
            return frozenset()
        return frozenset(f.name for f in fields(self.config_class))

    def learns(self, reward: str) -> bool:
        """Whether it learns on ``reward``."""
        return self.rewards is None or reward in self.rewards


_REGISTRY: dict[str, LearnerSpec] = {}


def register_learner(spec: LearnerSpec, *, replace: bool = False) -> LearnerSpec:
    """Add a learner to the registry (``replace=True``: overwrite one of the same name).

    Raises:
        ConfigError: The name is taken (and not ``replace``), or a variant key is another's.
    """
    if spec.algo in _REGISTRY and not replace:
        raise ConfigError(f"algo: a learner named {spec.algo!r} is registered already")
    taken = {v.key for s in _REGISTRY.values() if s.algo != spec.algo for v in s.variants}
    clash = sorted(taken & {v.key for v in spec.variants})
    if clash:
        raise ConfigError(f"variants: method keys {clash} belong to another learner")
    _REGISTRY[spec.algo] = spec
    return spec


def unregister_learner(algo: str) -> None:
    """Remove a learner (tests and plugins that registered one)."""
    _REGISTRY.pop(algo, None)


def learners() -> tuple[LearnerSpec, ...]:
    """Every registered learner, in registration order."""
    return tuple(_REGISTRY.values())


def learner_names() -> tuple[str, ...]:
    """The registered ``algo`` names, in registration order."""
    return tuple(_REGISTRY)


def plugin_learners() -> tuple[LearnerSpec, ...]:
    """The learners registered besides the package's own (passed on to pool workers).

    Pool workers are ``spawn`` processes: they import the package (which registers its own
    learners) but not the module that registered a plugin; a study hands these specs to its
    tasks, which call :func:`ensure_registered` (the classes travel by reference, so they must
    be importable module-level names).
    """
    return tuple(s for a, s in _REGISTRY.items() if a not in _BUILT_IN)


def ensure_registered(specs: tuple[LearnerSpec, ...]) -> None:
    """Register each of ``specs`` that is not registered yet (in a pool worker)."""
    for spec in specs:
        if spec.algo not in _REGISTRY:
            register_learner(spec)


def learner_spec(algo: str, field_name: str = "algo") -> LearnerSpec:
    """The registered learner ``algo``.

    Raises:
        ConfigError: No learner of that name (one line naming ``field_name`` and the choices).
    """
    spec = _REGISTRY.get(algo) if isinstance(algo, str) else None
    if spec is None:
        raise ConfigError(f"{field_name}: must be one of {list(_REGISTRY)} (got {algo!r})")
    return spec


def _metadata(p: Path) -> Any:
    """The ``metadata.json`` of save file ``p`` (size-limited, no other member read).

    Raises:
        SaveFileError: Not a zip holding ``metadata.json`` and ``arrays.npz``, or unreadable.
    """
    try:
        with zipfile.ZipFile(p) as zf:
            if not {"metadata.json", "arrays.npz"} <= set(zf.namelist()):
                raise SaveFileError(
                    f"{p}: not an spt-dgpq agent file (missing metadata.json/arrays.npz)"
                )
            raw = read_zip_member(zf, "metadata.json", MAX_METADATA_BYTES)
        return json.loads(raw.decode("utf-8"))
    except SaveFileError:
        raise
    except ConfigError as exc:  # the member is over its size limit
        raise SaveFileError(f"{p}: {exc}; not loaded") from None
    except (
        OSError,
        EOFError,
        zipfile.BadZipFile,
        zipfile.LargeZipFile,
        zlib.error,
        UnicodeDecodeError,
        ValueError,
        RuntimeError,
        NotImplementedError,
    ) as exc:
        raise SaveFileError(f"{p}: unreadable agent file ({one_line(exc)})") from None


def saved_learner(path: str | os.PathLike[str]) -> tuple[LearnerSpec, bool]:
    """The registered learner whose class wrote save file ``path``, and whether it is a checkpoint.

    Only the file's ``metadata.json`` is read (its ``class`` and ``checkpoint`` entries); the
    learner's ``load`` checks everything else.

    Raises:
        SaveFileError: Missing, not a learner's save file, unreadable, or written by a class
            that no registered learner has (one line naming the file).
    """
    p = Path(path)
    if not p.is_file():
        raise SaveFileError(f"path: no saved agent at {p}; check the file name")
    meta = _metadata(p)
    name = meta.get("class") if isinstance(meta, dict) else None
    for spec in learners():
        if spec.cls is not None and spec.cls.__name__ == name:
            return spec, isinstance(meta, dict) and "checkpoint" in meta
    known = ", ".join(s.cls.__name__ for s in learners() if s.cls is not None)
    shown = name if isinstance(name, str) else type(name).__name__
    raise SaveFileError(
        f"{p}: written by class {shown[:60]!r}, which no registered learner has ({known}); "
        "register its learner or load it with its class"
    )


def load_learner(path: str | os.PathLike[str], env: gym.Env[Any, Any] | None = None) -> BaseLearner:
    """Load a model or checkpoint file of any registered learner (:func:`saved_learner`).

    A checkpoint is loaded with ``load_checkpoint`` (ready to continue its run), a model file
    with ``load``.

    Args:
        path: A file written by ``save``, ``save_checkpoint`` or ``learn``'s checkpoints.
        env: The env to attach (``None``: re-made from the saved registered id).

    Raises:
        SaveFileError: As :func:`saved_learner` and the learner's ``load``.
    """
    spec, checkpoint = saved_learner(path)
    assert spec.cls is not None
    if checkpoint:
        return spec.cls.load_checkpoint(path, env)
    return spec.cls.load(path, env)


register_learner(
    LearnerSpec(
        "spt-dgpq",
        "SPT-DGPQ",
        SPTDGPQ,
        DGPQConfig,
        tie_gamma=True,
        check_settings=False,  # completed by the per-benchmark defaults when built
        variants=(
            Variant("spt-dgpq", "SPT-DGPQ", rank=1),
            Variant("dgpq-paper", "DGPQ (paper)", {"deploy": "optimistic"}, rank=2),
            # the SPT paper's Algorithm 1 exactly as printed, with the paper's output policy:
            # a measurement of the paper, not a user's choice (run only on request)
            Variant(
                "dgpq-printed",
                "Alg. 1 as printed (paper)",
                {"algorithm": "printed", "deploy": "optimistic"},
                default=False,
                rank=4,
            ),
        ),
    )
)
register_learner(
    LearnerSpec("dqn", "DQN", extra="peers", variants=(Variant("dqn", "SB3 DQN", rank=3),))
)
register_learner(
    LearnerSpec(
        "spt-cpace",
        "SPT-CPACE",
        SPTCPace,
        CPaceConfig,
        rewards=("spt",),
        variants=(Variant("spt-cpace", "SPT-CPACE (default)", rank=0),),
    )
)

#: The package's own learners (registered above, in every process that imports the package).
_BUILT_IN = frozenset(_REGISTRY)
