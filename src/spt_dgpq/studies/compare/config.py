"""Settings of ``spt-dgpq compare``: the compared methods, the config and the runs it expands to.

:func:`compare_methods` lists the methods (every variant of every registered learner, in table
order); a :class:`CompareConfig` (validated) chooses among them (:func:`resolve_methods`) and
expands to one :class:`CompareRun` per method and training seed (:func:`make_runs`), each an
:class:`~spt_dgpq.pipeline.config.ExperimentConfig` (:func:`experiment`). Run by
:mod:`spt_dgpq.studies.compare.runner`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from spt_dgpq._checks import integer, plain_json
from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.dqn.peer import PEERS_MISSING_MESSAGE, peers_available
from spt_dgpq.learner.registry import learner_spec, learners
from spt_dgpq.oracle.api import check_max_seconds
from spt_dgpq.pipeline.config import ExperimentConfig

__all__ = [
    "DEFAULT_ORACLE_SECONDS",
    "CompareConfig",
    "CompareMethod",
    "CompareRun",
    "compare_methods",
    "default_methods",
    "experiment",
    "make_runs",
    "resolve_methods",
]


@dataclass(frozen=True)
class CompareMethod:
    """One row group of the comparison.

    Attributes:
        key: Folder and CSV name (``OUT/runs/<key>/``).
        label: Name in the table.
        algo: The registered learner (:func:`~spt_dgpq.learner.registry.learner_names`).
        learner: Learner settings on top of the library defaults.
        needs_peers: Needs the ``[peers]`` extra (skipped with a note when missing).
        default: Run when no ``methods`` are given (``False``: only on request, e.g.
            ``--methods dgpq-printed``).
    """

    key: str
    label: str
    algo: str
    learner: Mapping[str, Any] = field(default_factory=dict)
    needs_peers: bool = False
    default: bool = True


def compare_methods() -> tuple[CompareMethod, ...]:
    """The compared methods, in table order: every variant of every registered learner.

    Each learner's rows are its :class:`~spt_dgpq.learner.registry.Variant` entries (a key, a
    label, learner settings; the registry is the one place to add one). Built in: SPT-CPACE
    (the library's default learner, first), ``spt-dgpq`` (the paper's learner with this
    library's deploy), ``dgpq-paper`` (the paper's output policy), the SB3 DQN, and
    ``dgpq-printed`` (the SPT paper's Algorithm 1 exactly as printed: a measurement of the
    paper, run only on request). The keys (folder names) are those of earlier versions, so
    their finished runs are reused.
    """
    rows = [
        (
            v.rank,
            CompareMethod(v.key, v.label, s.algo, dict(v.settings), s.extra == "peers", v.default),
        )
        for s in learners()
        for v in s.variants
    ]
    return tuple(m for _, m in sorted(rows, key=lambda r: r[0]))


def default_methods() -> tuple[str, ...]:
    """The keys of the methods run when none are given."""
    return tuple(m.key for m in compare_methods() if m.default)


#: The oracle's default wall-clock budget per start in a comparison (seconds).
DEFAULT_ORACLE_SECONDS = 60.0


def _by_key() -> dict[str, CompareMethod]:
    return {m.key: m for m in compare_methods()}


@dataclass(frozen=True)
class CompareConfig:
    """Settings of one comparison (validated).

    Attributes:
        env_id: A reach-avoid env id (``spt_dgpq/Task-v0`` for a task file).
        env_kwargs: Its ``gymnasium.make`` arguments (``{"task": {...}}`` for a task file).
        label: Name of the task in the table.
        steps: Training steps per run.
        seeds: Training seeds ``seed, seed + 1, ...``.
        seed: First training seed.
        starts: Held-out starts per seed (every method and the oracle see the same ones).
        jobs: Worker processes.
        max_nodes: The oracle's per-start node budget.
        oracle_seconds: The oracle's per-start wall-clock budget in seconds (``None``: none),
            so that no start can hold the comparison for long; a start it stops is
            ``unproved`` (and depends on the machine's speed).
        oracle_grid: Answer the oracle's unproved starts of a black-box plant (no declared
            step bounds, at most 4 dimensions) with the grid solver: status ``approximate``,
            an upper bound and an approximate value, never counted as proved
            (:func:`~spt_dgpq.studies.oracle_run.grid_fallback`).
        methods: Keys of :func:`compare_methods` (``None``: :func:`default_methods`; ``dqn`` only
            with ``[peers]``).
        figures: Draw the state-space figures (with a gap map for a 2-D task).
        learner: Learner settings (``--set``), each routed by its name to the methods whose
            learner has that field: a :class:`~spt_dgpq.learner.cpace.config.CPaceConfig`
            field to SPT-CPACE, a :class:`~spt_dgpq.learner.dgpq.config.DGPQConfig` field (e.g. a
            tuned ``lipschitz`` for your task) to every SPT-DGPQ method (under each method's
            own settings), a field of both (``deploy``, ``lower_floor``) to both. DQN is not
            affected. A key that no method run takes is an error.
        certify: Certify every run on this many i.i.d. starts (``0``: no certificates;
            :mod:`spt_dgpq.studies.compare.certified`).
    """

    env_id: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    label: str = "task"
    steps: int = 20_000
    seeds: int = 3
    seed: int = 0
    starts: int = 200
    jobs: int = 2
    max_nodes: int = 1_000_000
    oracle_seconds: float | None = DEFAULT_ORACLE_SECONDS
    oracle_grid: bool = True
    methods: tuple[str, ...] | None = None
    figures: bool = True
    learner: dict[str, Any] = field(default_factory=dict)
    certify: int = 0

    def __post_init__(self) -> None:
        """Validate the settings (one-line :class:`ConfigError` naming the field)."""
        integer(self.steps, "steps", 1)
        integer(self.seeds, "seeds", 1)
        integer(self.seed, "seed", 0)
        integer(self.starts, "starts", 1)
        integer(self.jobs, "jobs", 1)
        integer(self.max_nodes, "max_nodes", 1)
        object.__setattr__(
            self, "oracle_seconds", check_max_seconds(self.oracle_seconds, "oracle_seconds")
        )
        integer(self.certify, "certify", 0)
        if not isinstance(self.oracle_grid, bool):
            raise ConfigError(f"oracle_grid: must be True or False (got {self.oracle_grid!r})")
        if self.methods is not None:
            by_key = _by_key()
            if not self.methods:
                raise ConfigError(f"methods: give at least one of {', '.join(by_key)}")
            for k, m in enumerate(self.methods):
                if m not in by_key:
                    raise ConfigError(f"methods: unknown method {m!r}; use {', '.join(by_key)}")
                if m in self.methods[:k]:
                    raise ConfigError(f"methods: {m!r} is given twice; give each method once")
        object.__setattr__(self, "env_kwargs", plain_json(self.env_kwargs))
        object.__setattr__(self, "learner", plain_json(self.learner))
        self._check_learner_keys()

    def _check_learner_keys(self) -> None:
        """Every ``learner`` key is taken by some method run (or it would be dropped)."""
        keys = self.methods if self.methods is not None else default_methods()
        by_key = _by_key()
        algos = {by_key[k].algo for k in keys}
        taken = set().union(*(learner_spec(a).settings_keys for a in algos))
        for key in sorted(self.learner):
            if key in taken:
                continue
            owners = [s.algo for s in learners() if key in s.settings_keys]
            if owners:
                users = [m.key for m in by_key.values() if m.algo in owners]
                raise ConfigError(
                    f"learner: setting {key!r} is for {' and '.join(owners)}, which no method "
                    f"run uses; add {users[0]} to methods (--methods) or drop it"
                )
            allowed = sorted(taken)
            raise ConfigError(
                f"learner: unknown setting {key!r} for methods {', '.join(keys)}; allowed: "
                f"{', '.join(allowed)}"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly settings."""
        out: dict[str, Any] = plain_json(asdict(self))
        return out


@dataclass(frozen=True)
class CompareRun:
    """One training run of the comparison."""

    method: str
    seed: int
    run_dir: Path
    config: ExperimentConfig

    @property
    def name(self) -> str:
        """``<method>/seed<k>``."""
        return f"{self.method}/seed{self.seed}"


def resolve_methods(cfg: CompareConfig) -> tuple[list[CompareMethod], list[str]]:
    """The methods to run and notes on skipped ones.

    Raises:
        ConfigError: ``dqn`` requested explicitly without the ``[peers]`` extra.
    """
    by_key = _by_key()
    if cfg.methods is not None:
        chosen = [by_key[m] for m in cfg.methods]
        if any(m.needs_peers for m in chosen) and not peers_available():
            raise ConfigError(PEERS_MISSING_MESSAGE)
        return chosen, []
    defaults = [m for m in by_key.values() if m.default]
    if peers_available():
        return defaults, []
    kept = [m for m in defaults if not m.needs_peers]
    skipped = [m.label for m in defaults if m.needs_peers]
    return kept, [
        f"skipped {', '.join(skipped)}: the [peers] extra is not installed "
        "(pip install 'spt-dgpq[peers]')"
    ]


def experiment(cfg: CompareConfig, method: CompareMethod, seed: int) -> ExperimentConfig:
    """The :class:`~spt_dgpq.pipeline.config.ExperimentConfig` of one method and seed.

    The method's learner settings are those of ``cfg.learner`` its learner has a field for
    (its registry entry's ``settings_keys``), under the method's own.
    """
    keys = learner_spec(method.algo).settings_keys
    mine = {k: v for k, v in cfg.learner.items() if k in keys}
    learner = {**mine, **method.learner}
    return ExperimentConfig(
        env_id=cfg.env_id,
        reward="spt",
        env_kwargs=cfg.env_kwargs,
        learner=learner,
        seed=seed,
        steps=cfg.steps,
        eval_episodes=cfg.starts,
        log_interval=500,  # fixed: a changed --steps is named as such in errors
        algo=method.algo,
        trajectories=min(cfg.starts, 20),
        stability=False,
    )


def make_runs(cfg: CompareConfig, out: Path, methods: Sequence[CompareMethod]) -> list[CompareRun]:
    """Every (method, seed) run, with its run directory and experiment."""
    return [
        CompareRun(m.key, k, out / "runs" / m.key / f"seed{k}", experiment(cfg, m, k))
        for m in methods
        for k in range(cfg.seed, cfg.seed + cfg.seeds)
    ]
