"""Settings of a reproduction and the run specs they expand to."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from spt_dgpq._checks import integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.registration import BENCHMARK_IDS
from spt_dgpq.learner.dqn.peer import (
    PEERS_MISSING_MESSAGE,
    peers_available,
    resolve_dqn_hyperparams,
)
from spt_dgpq.learner.registry import learner_spec
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.rundir import EVAL_SEED_OFFSET
from spt_dgpq.studies.reproduce.paper import DEFAULT_METHODS, METHODS, resolve_benchmark

__all__ = ["ReproduceConfig", "RunSpec", "make_run_specs", "resolve_methods", "short_name"]

_FULL = {"seeds": 5, "steps": 40_000, "eval_episodes": 1000, "curve_points": 10}
_FULL |= {"curve_episodes": 50}
_QUICK = {"seeds": 2, "steps": 3000, "eval_episodes": 100, "curve_points": 5}
_QUICK |= {"curve_episodes": 20}


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of a reproduction, validated and resolved at construction.

    Fields left ``None`` take the full-size default, or the ``quick`` one when ``quick`` is
    set (full / quick): ``seeds`` 5 / 2, ``steps`` 40,000 / 3,000, ``eval_episodes``
    1,000 / 100, ``curve_points`` 10 / 5, ``curve_episodes`` 50 / 20.

    Attributes:
        benchmarks: Benchmark ids or short names (see :func:`resolve_benchmark`); resolved to
            ids.
        methods: Method names from :data:`METHODS`; ``None`` runs all of them, skipping
            ``dqn`` with a warning when the ``[peers]`` extra is missing (requesting ``dqn``
            explicitly makes that an error).
        seeds: Number of training seeds.
        steps: Environment steps per run (the paper's 40,000).
        eval_episodes: Held-out evaluation episodes per run (the paper's 1,000).
        seed: First training seed; seeds are ``seed .. seed + seeds - 1``.
        eval_seed_offset: Evaluation seed = offset + training seed; must exceed every
            training seed so the two never coincide.
        jobs: Worker processes.
        quick: Use the small smoke-test defaults.
        curve_points: Learning-curve checkpoints per run (0 disables the curves).
        curve_episodes: Starts per learning-curve checkpoint.
        trajectory_starts: Trajectories recorded per run for the Fig. 2-style plots.
        figures: Draw the figures.
    """

    benchmarks: tuple[str, ...] = BENCHMARK_IDS
    methods: tuple[str, ...] | None = None
    seeds: int | None = None
    steps: int | None = None
    eval_episodes: int | None = None
    seed: int = 0
    eval_seed_offset: int = EVAL_SEED_OFFSET
    jobs: int = 2
    quick: bool = False
    curve_points: int | None = None
    curve_episodes: int | None = None
    trajectory_starts: int = 20
    figures: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.quick, bool):
            raise ConfigError(f"quick: must be True or False (got {self.quick!r})")
        defaults = _QUICK if self.quick else _FULL
        for name, lo in (
            ("seeds", 1),
            ("steps", 1),
            ("eval_episodes", 1),
            ("curve_points", 0),
            ("curve_episodes", 1),
        ):
            value = getattr(self, name)
            value = defaults[name] if value is None else value
            object.__setattr__(self, name, integer(value, name, lo))
        integer(self.seed, "seed", 0)
        integer(self.jobs, "jobs", 1)
        integer(self.trajectory_starts, "trajectory_starts", 0)
        offset = integer(self.eval_seed_offset, "eval_seed_offset", 1)
        last = int(self.seed) + int(self.seeds or 0) - 1
        if offset <= last:
            raise ConfigError(
                f"eval_seed_offset: must exceed the last training seed {last} so evaluation "
                f"starts are held out (got {offset})"
            )
        if isinstance(self.benchmarks, str) or not isinstance(self.benchmarks, (tuple, list)):
            raise ConfigError(
                f"benchmarks: expected a list of benchmark ids (got {self.benchmarks!r})"
            )
        if not self.benchmarks:
            raise ConfigError("benchmarks: needs at least one benchmark")
        benches = tuple(resolve_benchmark(str(b)) for b in self.benchmarks)
        if len(set(benches)) != len(benches):
            raise ConfigError(f"benchmarks: listed twice ({', '.join(self.benchmarks)})")
        object.__setattr__(self, "benchmarks", benches)
        if self.methods is not None:
            if isinstance(self.methods, str) or not isinstance(self.methods, (tuple, list)):
                raise ConfigError(
                    f"methods: expected a list of method names (got {self.methods!r})"
                )
            if not self.methods:
                raise ConfigError(f"methods: needs at least one of {', '.join(METHODS)}")
            bad = [m for m in self.methods if m not in METHODS]
            if bad:
                raise ConfigError(
                    f"methods: unknown method {bad[0]!r}; use one of {', '.join(METHODS)}"
                )
            if len(set(self.methods)) != len(self.methods):
                raise ConfigError(f"methods: listed twice ({', '.join(self.methods)})")
            order = [m for m in METHODS if m in self.methods]
            object.__setattr__(self, "methods", tuple(order))
        if not isinstance(self.figures, bool):
            raise ConfigError(f"figures: must be True or False (got {self.figures!r})")

    @property
    def training_seeds(self) -> tuple[int, ...]:
        """The training seeds."""
        return tuple(range(int(self.seed), int(self.seed) + int(self.seeds or 0)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly resolved configuration."""
        d = asdict(self)
        d["benchmarks"] = list(self.benchmarks)
        d["methods"] = None if self.methods is None else list(self.methods)
        d["training_seeds"] = list(self.training_seeds)
        return d


def resolve_methods(config: ReproduceConfig) -> tuple[tuple[str, ...], list[str]]:
    """The methods to run and warnings about skipped ones.

    Args:
        config: The configuration.

    Returns:
        ``(methods, warnings)``.

    Raises:
        ConfigError: ``dqn`` was requested explicitly but the ``[peers]`` extra is missing.
    """
    if config.methods is not None:
        if "dqn" in config.methods and not peers_available():
            raise ConfigError(PEERS_MISSING_MESSAGE)
        return tuple(config.methods), []
    if peers_available():
        return DEFAULT_METHODS, []
    kept = tuple(m for m in DEFAULT_METHODS if m != "dqn")
    return kept, [
        "skipping the dqn peer: stable-baselines3 and torch are not installed "
        "(pip install 'spt-dgpq[peers]' to add it to the table)"
    ]


@dataclass(frozen=True)
class RunSpec:
    """Everything one run depends on (see :func:`~spt_dgpq.studies.reproduce.runner.run_one`).

    Attributes:
        benchmark: Env id.
        method: Key of :data:`METHODS`.
        seed_index: Index of the seed (``seed<k>`` folder name).
        seed: Training seed.
        steps: Training steps.
        eval_episodes: Held-out evaluation episodes.
        eval_seed: Seed of the held-out starts.
        curve_every: Steps between learning-curve checkpoints (0: none).
        curve_episodes: Starts per checkpoint.
        curve_seed: Seed of the checkpoint starts.
        trajectory_starts: Trajectories to record (the first held-out starts).
        run_dir: The run directory.
        learner_config: The fully resolved learner settings (a
            :class:`~spt_dgpq.learner.dgpq.config.DGPQConfig` as a dict, or the DQN
            hyperparameters),
            fixed when the specs are made so a run does not depend on defaults changing later.
    """

    benchmark: str
    method: str
    seed_index: int
    seed: int
    steps: int
    eval_episodes: int
    eval_seed: int
    curve_every: int
    curve_episodes: int
    curve_seed: int
    trajectory_starts: int
    run_dir: str
    learner_config: dict[str, Any] = field(default_factory=dict)

    def key(self) -> dict[str, Any]:
        """The settings a finished run must match to be reused (all but ``run_dir``; JSON)."""
        d = asdict(self)
        d.pop("run_dir")
        out: dict[str, Any] = json.loads(json.dumps(d))
        return out

    @property
    def name(self) -> str:
        """``<benchmark>/<method>/seed<k>``."""
        return f"{short_name(self.benchmark)}/{self.method}/seed{self.seed_index}"

    def experiment(self) -> ExperimentConfig:
        """The :class:`~spt_dgpq.pipeline.config.ExperimentConfig` this run executes."""
        info = METHODS[self.method]
        return ExperimentConfig(
            env_id=self.benchmark,
            reward=info.reward,
            learner=self.learner_config,
            seed=self.seed,
            steps=self.steps,
            eval_episodes=self.eval_episodes,
            eval_seed=self.eval_seed,
            log_interval=max(1, min(1000, self.steps // 20)),
            algo=info.algo,
            curve_every=self.curve_every,
            curve_episodes=self.curve_episodes,
            curve_seed=self.curve_seed,
            trajectories=self.trajectory_starts,
        )


def short_name(env_id: str) -> str:
    """``DCMotor-v0`` for ``spt_dgpq/DCMotor-v0`` (folder names)."""
    return env_id.split("/")[-1]


def make_run_specs(
    config: ReproduceConfig, out_dir: str | os.PathLike[str], methods: Sequence[str]
) -> list[RunSpec]:
    """One :class:`RunSpec` per benchmark, method and seed, in table order."""
    out = Path(out_dir)
    steps = int(config.steps or 1)
    points = int(config.curve_points or 0)
    every = 0 if points == 0 else max(1, steps // points)
    specs = []
    for bench in config.benchmarks:
        for method in methods:
            learner = _learner_config(bench, method, steps)
            for k, seed in enumerate(config.training_seeds):
                specs.append(
                    RunSpec(
                        benchmark=bench,
                        method=method,
                        seed_index=k,
                        seed=seed,
                        steps=steps,
                        eval_episodes=int(config.eval_episodes or 1),
                        eval_seed=config.eval_seed_offset + seed,
                        curve_every=every,
                        curve_episodes=int(config.curve_episodes or 1),
                        curve_seed=2 * config.eval_seed_offset + seed,
                        trajectory_starts=min(config.trajectory_starts, config.eval_episodes or 1),
                        run_dir=str(out / short_name(bench) / method / f"seed{k}"),
                        learner_config=learner,
                    )
                )
    return specs


def _learner_config(benchmark: str, method: str, steps: int) -> dict[str, Any]:
    """The resolved learner settings of a method on a benchmark (JSON-friendly)."""
    info = METHODS[method]
    cls = learner_spec(info.algo).cls
    if cls is None:  # the DQN peer
        hp: dict[str, Any] = json.loads(json.dumps(resolve_dqn_hyperparams(steps)))
        return hp
    env = make_env(benchmark, info.reward)
    try:  # what the learner resolves on this benchmark (per-benchmark defaults included)
        cfg: dict[str, Any] = json.loads(json.dumps(asdict(cls(env).config)))
    finally:
        env.close()
    return cfg
