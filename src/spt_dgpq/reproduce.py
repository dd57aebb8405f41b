"""One-command reproduction of the paper's Table II (section VI), plus a DQN peer.

:func:`run_reproduction` trains every method on every benchmark over several seeds,
evaluates each run on held-out starts and writes one output directory::

    OUT/
      config.json            resolved configuration (+ package versions)
      table2.md, table2.csv  Table II layout: mean ± std over seeds, paper reference rows
      results.json           every run's metrics and learning curve, the aggregate, the paper
      figures/               learning_curves.{png,svg}, trajectories_<benchmark>.{png,svg}
      <benchmark>/<method>/seed<k>/
        config.json  model.zip  progress.csv  curve.csv  metrics.json  episodes.csv
        trajectories.json

Methods (:data:`METHODS`): ``spt-dgpq`` (DGPQ with the SPT reward, Eq. 9), ``phi-reward``
(DGPQ with the windowed STL robustness reward), ``d-reward`` (DGPQ with the distance
heuristic) and ``dqn`` (Stable-Baselines3 DQN with the SPT reward, optional ``[peers]``
extra; see :mod:`spt_dgpq.peers`).

Protocol:

* training seed ``k`` of ``seed, seed + 1, ...``; every learner and its env are seeded with it;
* evaluation: ``eval_episodes`` starts drawn from the task's initial set with
  ``numpy.random.default_rng(eval_seed_offset + k)``, the same starts for every method
  (rewards do not change the start distribution or the metrics), evaluated greedily by
  :func:`~spt_dgpq.evaluation.evaluate` on the method's own training env configuration (the
  pendulum with the stable rate, which runs past the first reach);
* learning curves: every ``steps / curve_points`` steps the greedy policy is evaluated on a
  fixed set of ``curve_episodes`` starts (seed ``2 * eval_seed_offset + k``); that time is
  excluded from the training time;
* training time: wall-clock seconds (``train_time_s``, the table's "Train s") and CPU
  seconds (``train_cpu_s``, in ``results.json`` and ``table2.csv``) of the learner's
  training loop in its own worker process; the CPU time is the fairer number on a loaded
  machine.

The worker pool uses the ``spawn`` start method, so a script that calls
:func:`run_reproduction` must guard it with ``if __name__ == "__main__":`` (and cannot be fed
through stdin), as always with :mod:`multiprocessing`.

Every run is a pure function of its :class:`RunSpec` (:func:`run_one`): it trains in a
temporary folder next to its run directory and renames it into place when complete, so a
run directory either holds a finished run (with ``metrics.json``) or does not exist.
Re-running with the same output directory skips finished runs (resume); a finished run made
with different settings is an error instead of being mixed in. Runs execute in a pool of
``jobs`` worker processes (``spawn`` start method, BLAS limited to one thread per process);
results do not depend on ``jobs``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import multiprocessing
import os
import shutil
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_EXCEPTION, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._version import __version__
from spt_dgpq.envs import BENCHMARK_IDS, ReachAvoidEnv

__all__ = [
    "BENCHMARK_TITLES",
    "DEFAULT_METHODS",
    "EVAL_SEED_OFFSET",
    "METHODS",
    "PAPER_TABLE2",
    "MethodInfo",
    "ReproduceConfig",
    "RunSpec",
    "format_table2",
    "make_run_specs",
    "resolve_benchmark",
    "resolve_methods",
    "rollout_trajectories",
    "run_one",
    "run_reproduction",
    "summarize",
]

#: Evaluation seeds are ``EVAL_SEED_OFFSET + training seed`` (as for ``spt-dgpq evaluate``).
EVAL_SEED_OFFSET = 1_000_000

_FULL = {"seeds": 5, "steps": 40_000, "eval_episodes": 1000, "curve_points": 10}
_FULL |= {"curve_episodes": 50}
_QUICK = {"seeds": 2, "steps": 3000, "eval_episodes": 100, "curve_points": 5}
_QUICK |= {"curve_episodes": 20}

_BLAS_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)
_LOCK = ".reproduce.lock"
_PARTIAL = ".partial-"


@dataclass(frozen=True)
class MethodInfo:
    """One row of the table.

    Attributes:
        label: Display name.
        learner: ``"dgpq"`` (:class:`~spt_dgpq.agent.SPTDGPQ`) or ``"dqn"``
            (:func:`spt_dgpq.peers.train_dqn`).
        reward: The env's reward (``"spt" | "phi" | "distance"``).
        paper_key: Key of the paper's Table II row, or ``None``.
    """

    label: str
    learner: str
    reward: str
    paper_key: str | None


#: The methods, in table order.
METHODS: dict[str, MethodInfo] = {
    "spt-dgpq": MethodInfo("SPT-DGPQ", "dgpq", "spt", "spt-dgpq"),
    "phi-reward": MethodInfo("φ-reward", "dgpq", "phi", "phi-reward"),
    "d-reward": MethodInfo("d-reward", "dgpq", "distance", "d-reward"),
    "dqn": MethodInfo("DQN (SB3)", "dqn", "spt", None),
}
#: What ``methods=None`` runs (``dqn`` only when the ``[peers]`` extra is installed).
DEFAULT_METHODS: tuple[str, ...] = tuple(METHODS)

#: Column-group titles, as in the paper.
BENCHMARK_TITLES: dict[str, str] = {
    "spt_dgpq/DCMotor-v0": "DC Motor Position",
    "spt_dgpq/AircraftPitch-v0": "Aircraft Pitch",
    "spt_dgpq/InvertedPendulum-v0": "Inverted Pendulum",
}

#: The paper's Table II (rates in %, time in steps).
PAPER_TABLE2: dict[str, dict[str, dict[str, float]]] = {
    "spt_dgpq/DCMotor-v0": {
        "phi-reward": {"success": 85.0, "collision": 5.2, "time": 37.06},
        "d-reward": {"success": 72.7, "collision": 3.2, "time": 50.58},
        "spt-dgpq": {"success": 85.2, "collision": 0.9, "time": 36.63},
    },
    "spt_dgpq/AircraftPitch-v0": {
        "phi-reward": {"success": 68.5, "collision": 12.1, "time": 8.20},
        "d-reward": {"success": 69.3, "collision": 9.1, "time": 6.97},
        "spt-dgpq": {"success": 74.7, "collision": 12.2, "time": 4.30},
    },
    "spt_dgpq/InvertedPendulum-v0": {
        "phi-reward": {"success": 90.8, "collision": 0.0, "stable": 15.5, "time": 4.33},
        "d-reward": {"success": 92.3, "collision": 0.0, "stable": 18.3, "time": 3.88},
        "spt-dgpq": {"success": 97.7, "collision": 0.0, "stable": 24.4, "time": 2.89},
    },
}

_ALIASES: dict[str, str] = {
    "dcmotor": "spt_dgpq/DCMotor-v0",
    "motor": "spt_dgpq/DCMotor-v0",
    "dc": "spt_dgpq/DCMotor-v0",
    "aircraftpitch": "spt_dgpq/AircraftPitch-v0",
    "aircraft": "spt_dgpq/AircraftPitch-v0",
    "pitch": "spt_dgpq/AircraftPitch-v0",
    "invertedpendulum": "spt_dgpq/InvertedPendulum-v0",
    "pendulum": "spt_dgpq/InvertedPendulum-v0",
}


def resolve_benchmark(name: str) -> str:
    """A registered benchmark id from an id or a short name.

    Accepts ``spt_dgpq/DCMotor-v0``, ``DCMotor-v0``, ``DCMotor``, ``dc-motor``, ``motor``
    (likewise ``pitch`` / ``aircraft``, ``pendulum``), case-insensitively.

    Raises:
        ConfigError: Unknown name.
    """
    if name in BENCHMARK_IDS:
        return name
    key = name.strip().lower()
    key = key.removeprefix("spt_dgpq/").removesuffix("-v0")
    key = "".join(ch for ch in key if ch.isalnum())
    if key in _ALIASES:
        return _ALIASES[key]
    raise ConfigError(
        f"benchmarks: unknown benchmark {name!r}; use one of {', '.join(BENCHMARK_IDS)} "
        "(or motor, pitch, pendulum)"
    )


def _int_field(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ConfigError(f"{name}: must be an integer >= {lo} (got {value!r})")
    return int(value)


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
            object.__setattr__(self, name, _int_field(name, value, lo))
        _int_field("seed", self.seed, 0)
        _int_field("jobs", self.jobs, 1)
        _int_field("trajectory_starts", self.trajectory_starts, 0)
        offset = _int_field("eval_seed_offset", self.eval_seed_offset, 1)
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
    from spt_dgpq.peers import PEERS_MISSING_MESSAGE, peers_available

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
    """Everything one run depends on (see :func:`run_one`).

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
            :class:`~spt_dgpq.agent.DGPQConfig` as a dict, or the DQN hyperparameters),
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
        return f"{_short(self.benchmark)}/{self.method}/seed{self.seed_index}"


def _short(env_id: str) -> str:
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
                        run_dir=str(out / _short(bench) / method / f"seed{k}"),
                        learner_config=learner,
                    )
                )
    return specs


def _learner_config(benchmark: str, method: str, steps: int) -> dict[str, Any]:
    """The resolved learner settings of a method on a benchmark (JSON-friendly)."""
    info = METHODS[method]
    if info.learner == "dqn":
        from spt_dgpq.peers import resolve_dqn_hyperparams

        hp: dict[str, Any] = json.loads(json.dumps(resolve_dqn_hyperparams(steps)))
        return hp
    import gymnasium as gym

    from spt_dgpq.agent import SPTDGPQ

    env = gym.make(benchmark, reward=info.reward)
    try:
        cfg: dict[str, Any] = json.loads(json.dumps(asdict(SPTDGPQ(env).config)))
    finally:
        env.close()
    return cfg


# ---------------------------------------------------------------------------- one run


def rollout_trajectories(policy: Any, env: Any, starts: np.ndarray) -> list[dict[str, Any]]:
    """Greedy rollouts from ``starts`` for the full horizon (past the first reach).

    Episodes stop early only on a safety violation, a non-finite or an out-of-bounds state.

    Args:
        policy: Object with SB3-style ``predict``.
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`.
        starts: Initial states ``(n, d)``.

    Returns:
        One record per start: ``start``, ``states`` (``(t + 1, d)``), ``d_target``,
        ``reach_time`` and ``end`` (the termination reason).
    """
    inner = env.unwrapped
    old = inner.terminate_on_target
    inner.terminate_on_target = False
    out: list[dict[str, Any]] = []
    try:
        for x0 in np.asarray(starts, dtype=np.float64):
            obs, info = inner.reset(options={"initial_state": x0})
            states = [inner.state.tolist()]
            dist = [float(info["distance_to_target"])]
            reason: str | None = None
            while True:
                action, _ = policy.predict(obs, deterministic=True)
                obs, _r, terminated, truncated, info = inner.step(int(np.asarray(action)))
                states.append(inner.state.tolist())
                dist.append(float(info["distance_to_target"]))
                if terminated or truncated:
                    reason = info["termination_reason"]
                    break
            out.append(
                {
                    "start": x0.tolist(),
                    "states": states,
                    "d_target": dist,
                    "reach_time": info["reach_time"],
                    "end": reason,
                }
            )
    finally:
        inner.terminate_on_target = old
    return out


def _curve_point(step: int, policy: Any, env: Any, starts: np.ndarray, seed: int) -> dict[str, Any]:
    from spt_dgpq.evaluation import evaluate

    res = evaluate(policy, env, seed=seed, starts=starts)
    return {
        "step": int(step),
        "success_rate": res.success_rate,
        "collision_rate": res.collision_rate,
        "mean_reach_time": res.mean_reach_time,
        "stable_rate": res.stable_rate,
    }


def _curve_csv(points: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    cols = ["step", "success_rate", "collision_rate", "mean_reach_time", "stable_rate"]
    w = csv.writer(buf)
    w.writerow(cols)
    for p in points:
        w.writerow(["" if p[c] is None else p[c] for c in cols])
    return buf.getvalue()


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Train, evaluate and record one run; write its run directory atomically.

    The run is built in a temporary sibling folder and renamed to ``spec.run_dir`` when
    complete. The result depends only on ``spec`` (the times aside).

    Args:
        spec: The run.

    Returns:
        The run's ``metrics.json`` content (as read back from the file).

    Raises:
        ConfigError: Bad settings, or ``dqn`` without the ``[peers]`` extra.
    """
    import gymnasium as gym

    from spt_dgpq.cli import env_settings
    from spt_dgpq.evaluation import evaluate
    from spt_dgpq.runs import package_versions

    info = METHODS[spec.method]
    final = Path(spec.run_dir)
    final.parent.mkdir(parents=True, exist_ok=True)
    staging = final.parent / f".{final.name}{_PARTIAL}{uuid.uuid4().hex[:12]}"
    staging.mkdir()
    try:
        env = gym.make(spec.benchmark, reward=info.reward)
        eval_env = gym.make(spec.benchmark, reward=info.reward)
        curve_env = gym.make(spec.benchmark, reward=info.reward)
        inner = eval_env.unwrapped
        if not isinstance(inner, ReachAvoidEnv):
            raise ConfigError(f"benchmarks: {spec.benchmark} is not a reach-avoid environment")
        task = inner.task
        starts = task.sample_initial(np.random.default_rng(spec.eval_seed), spec.eval_episodes)
        starts = np.asarray(starts, dtype=np.float64).reshape(spec.eval_episodes, task.dim)
        curve_starts = np.asarray(
            task.sample_initial(np.random.default_rng(spec.curve_seed), spec.curve_episodes),
            dtype=np.float64,
        ).reshape(spec.curve_episodes, task.dim)
        curve: list[dict[str, Any]] = []
        learner: dict[str, Any]
        if info.learner == "dgpq":
            policy, (train_time, train_cpu), learner = _train_dgpq(
                spec, env, curve_env, curve_starts, curve, staging
            )
            policy.save(staging / "model.zip")
        else:
            policy, (train_time, train_cpu), learner, peer = _train_dqn(
                spec, env, curve_env, curve_starts, curve, staging
            )
            peer.save(staging / "model.zip")
        if spec.curve_every > 0 and (not curve or curve[-1]["step"] != spec.steps):
            curve.append(_curve_point(spec.steps, policy, curve_env, curve_starts, spec.curve_seed))
        t0 = time.perf_counter()
        res = evaluate(policy, eval_env, seed=spec.eval_seed, starts=starts)
        eval_time = time.perf_counter() - t0
        res.save_records(staging / "episodes.csv")
        trajs = rollout_trajectories(policy, eval_env, starts[: spec.trajectory_starts])
        settings = env_settings(eval_env)
        atomic_write_json(
            staging / "trajectories.json",
            {
                "benchmark": spec.benchmark,
                "method": spec.method,
                "env_class": settings["class"],
                "horizon": settings["horizon"],
                "trajectories": trajs,
            },
        )
        atomic_write_text(staging / "curve.csv", _curve_csv(curve))
        atomic_write_json(
            staging / "config.json",
            {
                "command": "reproduce",
                "spec": asdict(spec),
                "method": asdict(info),
                "env": settings,
                "learner": learner,
                "versions": package_versions(),
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            },
        )
        metrics = {
            "benchmark": spec.benchmark,
            "method": spec.method,
            "label": info.label,
            "reward": info.reward,
            "seed_index": spec.seed_index,
            "seed": spec.seed,
            "steps": spec.steps,
            "eval_seed": spec.eval_seed,
            **res.summary(),
            "train_time_s": round(train_time, 4),
            "train_cpu_s": round(train_cpu, 4),
            "eval_time_s": round(eval_time, 4),
            "curve": curve,
            "learner_stats": learner.get("stats", {}),
        }
        atomic_write_json(staging / "metrics.json", metrics)
        for e in (env, eval_env, curve_env):
            e.close()
        if final.exists():
            if (final / "metrics.json").is_file():
                # another process finished the same run first: keep its result
                shutil.rmtree(staging)
                return dict(_read_json(final / "metrics.json"))
            if any(final.iterdir()):
                raise ConfigError(
                    f"out: {final} exists without metrics.json and is not empty; delete it"
                )
            final.rmdir()
        os.replace(staging, final)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return dict(_read_json(final / "metrics.json"))


def _train_dgpq(
    spec: RunSpec,
    env: Any,
    curve_env: Any,
    curve_starts: np.ndarray,
    curve: list[dict[str, Any]],
    staging: Path,
) -> tuple[Any, tuple[float, float], dict[str, Any]]:
    from spt_dgpq.agent import SPTDGPQ, DGPQConfig

    config = DGPQConfig.from_dict(spec.learner_config) if spec.learner_config else None
    agent = SPTDGPQ(env, seed=spec.seed, config=config)
    excluded = [0.0, 0.0]
    every = spec.curve_every

    def on_step(a: SPTDGPQ) -> None:
        if every > 0 and a.num_timesteps % every == 0:
            t0, c0 = time.perf_counter(), time.process_time()
            curve.append(_curve_point(a.num_timesteps, a, curve_env, curve_starts, spec.curve_seed))
            excluded[0] += time.perf_counter() - t0
            excluded[1] += time.process_time() - c0

    if every > 0:
        curve.append(_curve_point(0, agent, curve_env, curve_starts, spec.curve_seed))
    t0, c0 = time.perf_counter(), time.process_time()
    agent.learn(
        spec.steps,
        callback=on_step if every > 0 else None,
        log_dir=staging,
        log_interval=max(1, min(1000, spec.steps // 20)),
    )
    train_time = time.perf_counter() - t0 - excluded[0]
    train_cpu = time.process_time() - c0 - excluded[1]
    learner = {
        "name": "SPTDGPQ",
        "config": asdict(agent.config),
        "resolved": {
            k: v for k, v in agent.resolved_settings().items() if k not in ("n_actions", "obs_dim")
        },
        "stats": agent.get_stats(),
    }
    return agent, (max(train_time, 0.0), max(train_cpu, 0.0)), learner


def _train_dqn(
    spec: RunSpec,
    env: Any,
    curve_env: Any,
    curve_starts: np.ndarray,
    curve: list[dict[str, Any]],
    staging: Path,
) -> tuple[Any, tuple[float, float], dict[str, Any], Any]:
    from spt_dgpq.peers import train_dqn

    def on_checkpoint(step: int, policy: Any) -> None:
        curve.append(_curve_point(step, policy, curve_env, curve_starts, spec.curve_seed))

    peer = train_dqn(
        env,
        spec.steps,
        spec.seed,
        log_dir=staging,
        on_checkpoint=on_checkpoint if spec.curve_every > 0 else None,
        checkpoint_every=spec.curve_every,
        hyperparams=dict(spec.learner_config) or None,
    )
    learner = {
        "name": "stable_baselines3.DQN",
        "hyperparams": peer.hyperparams,
        "reward_scale": peer.reward_scale,
        "obs_scale": peer.policy.obs_scale.tolist(),
        "obs_offset": peer.policy.obs_offset.tolist(),
        "stats": {},
    }
    return peer.policy, (peer.train_time_s, peer.train_cpu_s), learner, peer


# ---------------------------------------------------------------------------- aggregation

#: Table columns: (key, header, metrics key, factor, decimals, better).
_COLUMNS: tuple[tuple[str, str, str, float, int, str], ...] = (
    ("success", "Success %", "success_rate", 100.0, 1, "max"),
    ("collision", "Collision %", "collision_rate", 100.0, 1, "min"),
    ("stable", "Stable %", "stable_rate", 100.0, 1, "max"),
    ("time", "Time", "mean_reach_time", 1.0, 2, "min"),
    ("train_s", "Train s", "train_time_s", 1.0, 1, "min"),
)


def _stats(values: Sequence[float]) -> dict[str, float | int | None]:
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if arr.size == 0:
        return {"mean": None, "std": None, "n": 0}
    std = float(arr.std(ddof=1)) if arr.size > 1 else None
    return {"mean": float(arr.mean()), "std": std, "n": int(arr.size)}


def summarize(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """Mean and sample std over seeds per benchmark and method.

    Args:
        runs: Per-run metrics (:func:`run_one` results).

    Returns:
        ``summary[benchmark][method][column] = {"mean", "std", "n"}`` with rates in % and
        ``std`` ``None`` for a single seed; columns are ``success``, ``collision``,
        ``stable`` (only where measured), ``time``, ``train_s`` (wall-clock) and
        ``train_cpu_s`` (CPU seconds of the training process; not in the Markdown table).
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault((r["benchmark"], r["method"]), []).append(r)
    for (bench, method), rs in groups.items():
        cell: dict[str, Any] = {}
        for key, _h, metric, factor, _d, _b in _COLUMNS:
            vals = [r.get(metric) for r in rs]
            if key == "stable" and all(v is None for v in vals):
                continue
            cell[key] = _stats([factor * float(v) for v in vals if v is not None])
        cpu = [r.get("train_cpu_s") for r in rs]
        cell["train_cpu_s"] = _stats([float(v) for v in cpu if v is not None])
        cell["n_seeds"] = len(rs)
        out.setdefault(bench, {})[method] = cell
    return out


def _columns_for(bench: str, summary: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    has_stable = bench in PAPER_TABLE2 and "stable" in next(iter(PAPER_TABLE2[bench].values()))
    has_stable = has_stable or any("stable" in c for c in summary.get(bench, {}).values())
    return [c[0] for c in _COLUMNS if c[0] != "stable" or has_stable]


def _fmt(stat: dict[str, Any] | None, decimals: int, bold: bool = False) -> str:
    if stat is None or stat.get("mean") is None:
        return "–"
    text = f"{stat['mean']:.{decimals}f}"
    if stat.get("std") is not None:
        text += f" ± {stat['std']:.{decimals}f}"
    return f"**{text}**" if bold else text


def _best(values: list[float | None], better: str) -> float | None:
    vals = [v for v in values if v is not None]
    if len(vals) < 2 or min(vals) == max(vals):
        return None
    return max(vals) if better == "max" else min(vals)


def format_table2(
    summary: dict[str, dict[str, dict[str, Any]]],
    benchmarks: Sequence[str],
    methods: Sequence[str],
    notes: Sequence[str] = (),
    paper: bool = True,
) -> str:
    """Markdown in the paper's Table II layout.

    Rows are methods (each followed by the paper's row for it, when the paper has one), column
    groups are benchmarks with Success %, Collision %, (Stable % for the pendulum), Time (mean
    reach time in steps, failures counting ``T + 1``) and Train s (training wall-clock
    seconds). Cells are ``mean ± std`` over seeds; the best of our rows in a column is bold.

    Args:
        summary: :func:`summarize` output.
        benchmarks: Column groups, in order.
        methods: Rows, in order.
        notes: Lines appended under the table.
        paper: Add the paper's reference rows.

    Returns:
        The Markdown text (ends with a newline).
    """
    spec = {c[0]: c for c in _COLUMNS}
    cols = {b: _columns_for(b, summary) for b in benchmarks}
    group = [
        "",
        *[x for b in benchmarks for x in [BENCHMARK_TITLES.get(b, b)] + [""] * (len(cols[b]) - 1)],
    ]
    lines = ["| " + " | ".join(group) + " |"]
    lines.append("|" + "|".join([":---", *["---:"] * (len(group) - 1)]) + "|")
    sub = ["**Method**", *[f"**{spec[c][1]}**" for b in benchmarks for c in cols[b]]]
    lines.append("| " + " | ".join(sub) + " |")
    best: dict[tuple[str, str], float | None] = {}
    for b in benchmarks:
        for c in cols[b]:
            vals = [summary.get(b, {}).get(m, {}).get(c, {}).get("mean") for m in methods]
            best[(b, c)] = _best(vals, spec[c][5])
    for m in methods:
        info = METHODS[m]
        row = [info.label]
        for b in benchmarks:
            cell = summary.get(b, {}).get(m, {})
            for c in cols[b]:
                stat = cell.get(c)
                top = best[(b, c)]
                is_best = stat is not None and top is not None and stat.get("mean") == top
                row.append(_fmt(stat, spec[c][4], bold=is_best))
        lines.append("| " + " | ".join(row) + " |")
        if paper and info.paper_key is not None:
            prow = [f"*{info.label} (paper)*"]
            any_value = False
            for b in benchmarks:
                ref = PAPER_TABLE2.get(b, {}).get(info.paper_key, {})
                for c in cols[b]:
                    if c in ref:
                        any_value = True
                        prow.append(f"*{ref[c]:.{spec[c][4]}f}*")
                    else:
                        prow.append("–")
            if any_value:
                lines.append("| " + " | ".join(prow) + " |")
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + "\n".join(notes) + "\n"
    return text


def _table_csv(
    summary: dict[str, dict[str, dict[str, Any]]], benchmarks: Sequence[str], methods: Sequence[str]
) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    keys = [c[0] for c in _COLUMNS] + ["train_cpu_s"]
    w.writerow(
        ["benchmark", "method", "label", "source", "n_seeds"]
        + [f"{k}_{s}" for k in keys for s in ("mean", "std")]
    )

    def num(v: Any) -> str:
        return "" if v is None else repr(float(v))

    for b in benchmarks:
        for m in methods:
            cell = summary.get(b, {}).get(m)
            if cell is None:
                continue
            row = [b, m, METHODS[m].label, "ours", cell.get("n_seeds", 0)]
            for k in keys:
                st = cell.get(k) or {}
                row += [num(st.get("mean")), num(st.get("std"))]
            w.writerow(row)
            key = METHODS[m].paper_key
            ref = PAPER_TABLE2.get(b, {}).get(key or "", {})
            if ref:
                prow: list[Any] = [b, m, METHODS[m].label, "paper", ""]
                for k in keys:
                    prow += [num(ref.get(k)), ""]
                w.writerow(prow)
    return buf.getvalue()


# ---------------------------------------------------------------------------- orchestration


@contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Limit BLAS/OpenMP threads in worker processes spawned inside the block."""
    saved = {k: os.environ.get(k) for k in _BLAS_VARS}
    for k in _BLAS_VARS:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)  # signal 0: existence check only
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def _out_lock(out: Path) -> Iterator[None]:
    """One reproduction per output directory (a stale lock of a dead process is taken over)."""
    lock = out / _LOCK
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or "0")
            except (OSError, ValueError):
                pid = 0
            if pid != os.getpid() and _pid_alive(pid):
                raise ConfigError(
                    f"out: another `spt-dgpq reproduce` (pid {pid}) is writing to {out}; "
                    "wait for it or pass another --out"
                ) from None
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        break
    else:  # pragma: no cover - lost a race twice
        raise ConfigError(f"out: cannot lock {out}; is another reproduction running?")
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def _clean_partials(out: Path) -> None:
    """Remove temporary folders left by interrupted runs (only ours: ``.seed<k>.partial-*``)."""
    for p in out.glob(f"*/*/.seed*{_PARTIAL}*"):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)


def _finished(spec: RunSpec) -> dict[str, Any] | None:
    """The metrics of a finished run matching ``spec``; ``None`` if not finished."""
    d = Path(spec.run_dir)
    metrics = d / "metrics.json"
    if not metrics.is_file():
        return None
    try:
        old = _read_json(d / "config.json").get("spec", {})
        result = _read_json(metrics)
    except (OSError, json.JSONDecodeError, AttributeError):
        raise ConfigError(
            f"out: {d} holds an unreadable finished run; delete that folder to redo it"
        ) from None
    want = spec.key()
    for k, v in want.items():
        if k == "learner_config" and isinstance(v, dict) and isinstance(old.get(k), dict):
            for sub in sorted(set(v) | set(old[k])):
                if old[k].get(sub) != v.get(sub):
                    raise ConfigError(
                        f"out: {d} was trained with {sub}={old[k].get(sub)!r}, the current "
                        f"setting is {v.get(sub)!r}; pass another --out or delete that folder"
                    )
        if old.get(k) != v:
            raise ConfigError(
                f"out: {d} was made with {k}={old.get(k)!r}, this run needs {k}={v!r}; "
                "pass another --out or delete that folder"
            )
    if not isinstance(result, dict):
        raise ConfigError(f"out: {metrics} is not a JSON object; delete that folder to redo it")
    return result


_COST = {"spt-dgpq": 4.0, "dqn": 4.0, "phi-reward": 1.0, "d-reward": 1.0}
_BENCH_COST = {
    "spt_dgpq/DCMotor-v0": 2.0,
    "spt_dgpq/InvertedPendulum-v0": 1.5,
    "spt_dgpq/AircraftPitch-v0": 1.0,
}


def _execute(
    todo: list[RunSpec],
    jobs: int,
    on_done: Callable[[RunSpec, dict[str, Any]], None],
) -> None:
    """Run ``todo`` in a ``spawn`` process pool (largest first), reporting each result."""
    if not todo:
        return
    order = sorted(
        todo, key=lambda s: -_COST.get(s.method, 1.0) * _BENCH_COST.get(s.benchmark, 1.0)
    )
    ctx = multiprocessing.get_context("spawn")
    with _single_threaded_blas():
        pool = ProcessPoolExecutor(max_workers=min(jobs, len(order)), mp_context=ctx)
        try:
            futures: dict[Future[dict[str, Any]], RunSpec] = {
                pool.submit(run_one, s): s for s in order
            }
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for f in done:
                    exc = f.exception()
                    if exc is not None:
                        for p in pending:
                            p.cancel()
                        raise exc
                    on_done(futures[f], f.result())
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _run_key(
    r: dict[str, Any], benchmarks: Sequence[str], methods: Sequence[str]
) -> tuple[int, ...]:
    return (
        list(benchmarks).index(r["benchmark"]),
        list(methods).index(r["method"]),
        int(r["seed_index"]),
    )


def _notes(
    config: ReproduceConfig,
    methods: Sequence[str],
    runs: Sequence[dict[str, Any]],
    skipped_methods: Sequence[str],
) -> list[str]:
    seeds = config.training_seeds
    horizons: dict[str, Any] = {}
    for r in runs:
        horizons.setdefault(r["benchmark"], r.get("horizon"))
    hz = ", ".join(f"{BENCHMARK_TITLES.get(b, b)} T = {horizons.get(b)}" for b in config.benchmarks)
    lines = [
        f"Mean ± sample std over {len(seeds)} training seed(s) ({seeds[0]}..{seeds[-1]}); "
        f"{config.steps:,} training steps per run; {config.eval_episodes:,} held-out "
        f"evaluation starts per run (seed {config.eval_seed_offset:_} + training seed, the same "
        "starts for every method).",
        "Success, Collision and Stable in %; Time = mean reach time in steps over all "
        "episodes, failures counting T + 1; Train s = training wall-clock seconds of one run "
        "(one process per run, learning-curve checkpoints excluded). Bold: best of our rows.",
        f"Horizons: {hz}. The pendulum uses the feasible variant (T = 30; the paper's T = 20 "
        "from theta0 = pi/4 is unreachable, see docs/benchmarks.md), so its row is not like "
        "for like with the paper's.",
        "Italic rows: the paper's Table II (no training times reported).",
    ]
    if "dqn" in methods:
        lines.append(
            "DQN (SB3): stable-baselines3 DQN on the same env with the same SPT reward "
            "(divided by r_max) and budget, CPU, one thread; hyperparameters in "
            "spt_dgpq.peers.DQN_HYPERPARAMS."
        )
    for m in skipped_methods:
        lines.append(f"Not run: {m} (pip install 'spt-dgpq[peers]').")
    return lines


def _figures(
    out: Path, runs: Sequence[dict[str, Any]], config: ReproduceConfig, methods: Sequence[str]
) -> list[Path]:
    from spt_dgpq import plots

    fig_dir = out / "figures"
    written: list[Path] = []
    curves: dict[str, dict[str, list[list[dict[str, Any]]]]] = {}
    horizons: dict[str, int] = {}
    for b in config.benchmarks:
        curves[b] = {}
        for m in methods:
            rs = [r for r in runs if r["benchmark"] == b and r["method"] == m and r.get("curve")]
            if rs:
                curves[b][m] = [r["curve"] for r in rs]
            for r in rs:
                horizons[b] = int(r["horizon"])
    if any(curves[b] for b in curves):
        written += plots.plot_learning_curves(
            curves,
            fig_dir / "learning_curves",
            titles=BENCHMARK_TITLES,
            labels={m: METHODS[m].label for m in METHODS},
            horizons=horizons,
        )
    traj_method = "spt-dgpq" if "spt-dgpq" in methods else methods[0]
    for b in config.benchmarks:
        path = out / _short(b) / traj_method / "seed0" / "trajectories.json"
        if not path.is_file():
            continue
        data = _read_json(path)
        trajs = data.get("trajectories", [])
        if not trajs:
            continue
        dim = len(trajs[0]["states"][0])
        written += plots.plot_trajectories(
            trajs,
            fig_dir / f"trajectories_{_short(b)}",
            plots.state_labels(str(data.get("env_class", "")), dim),
            title=f"{METHODS[traj_method].label} on {BENCHMARK_TITLES.get(b, b)} (seed 0)",
            horizon=data.get("horizon"),
        )
    return written


def run_reproduction(
    config: ReproduceConfig,
    out_dir: str | os.PathLike[str],
    progress: bool | None = None,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train, evaluate and tabulate every method on every benchmark and seed.

    Args:
        config: The settings.
        out_dir: Output directory (created; reused for resume).
        progress: Show a tqdm bar over finished runs on stderr; ``None``: a bar when stderr
            is a terminal, otherwise one line per finished run through ``echo``.
        echo: Receives warning and log lines (e.g. the skipped ``dqn`` peer); ``None`` prints
            them to stderr.

    Returns:
        ``out_dir``, ``methods``, ``warnings``, ``runs`` (per-run metrics in table order),
        ``summary`` (:func:`summarize`), ``table_md``, ``trained`` and ``skipped`` (run
        names), ``files`` (written paths) and ``wall_time_s``.

    Raises:
        ConfigError: Bad settings, a locked or inconsistent output directory, or ``dqn``
            requested without the ``[peers]`` extra.
    """
    from tqdm.auto import tqdm

    from spt_dgpq.runs import make_run_dir, package_versions

    t_start = time.perf_counter()
    say = echo or (lambda m: print(m, file=sys.stderr))
    methods, warns = resolve_methods(config)
    for w in warns:
        say(f"warning: {w}")
    skipped_methods = (
        [m for m in DEFAULT_METHODS if m not in methods] if config.methods is None else []
    )
    out = make_run_dir(out_dir, "reproduce")
    results: dict[str, dict[str, Any]] = {}
    trained: list[str] = []
    skipped: list[str] = []
    with _out_lock(out):
        _clean_partials(out)
        specs = make_run_specs(config, out, methods)
        todo = []
        for s in specs:
            prev = _finished(s)
            if prev is None:
                todo.append(s)
            else:
                results[s.name] = prev
                skipped.append(s.name)
        resolved = {
            "command": "reproduce",
            **config.to_dict(),
            "methods_run": list(methods),
            "methods_skipped": skipped_methods,
            "spt_dgpq_version": __version__,
            "versions": package_versions(),
        }
        atomic_write_json(out / "config.json", resolved)
        tty = sys.stderr.isatty()
        show = tty if progress is None else progress
        log_lines = progress is None and not tty
        bar = tqdm(
            total=len(specs),
            initial=len(skipped),
            desc="reproduce",
            unit="run",
            disable=not show,
            file=sys.stderr,
        )
        if log_lines and skipped:
            say(f"reusing {len(skipped)} finished run(s) in {out}")

        def on_done(spec: RunSpec, result: dict[str, Any]) -> None:
            results[spec.name] = result
            trained.append(spec.name)
            bar.set_postfix_str(spec.name, refresh=False)
            bar.update(1)
            if log_lines:
                say(
                    f"[{len(results)}/{len(specs)}] {spec.name}: success "
                    f"{100 * result['success_rate']:.1f} %, trained in "
                    f"{result['train_time_s']:.1f} s"
                )

        try:
            _execute(todo, int(config.jobs), on_done)
        finally:
            bar.close()
        runs = sorted(results.values(), key=lambda r: _run_key(r, config.benchmarks, methods))
        summary = summarize(runs)
        notes = _notes(config, methods, runs, skipped_methods)
        table = format_table2(summary, config.benchmarks, methods, notes=notes)
        files = [
            atomic_write_text(out / "table2.md", "# Table II (reproduction)\n\n" + table),
            atomic_write_text(out / "table2.csv", _table_csv(summary, config.benchmarks, methods)),
        ]
        if config.figures:
            files += _figures(out, runs, config, methods)
        wall = time.perf_counter() - t_start
        payload = {
            "config": resolved,
            "methods": list(methods),
            "runs": runs,
            "summary": summary,
            "paper": PAPER_TABLE2,
            "trained": sorted(trained),
            "skipped": skipped,
            "wall_time_s": round(wall, 3),
        }
        files.append(atomic_write_json(out / "results.json", payload))
    return {
        "out_dir": out,
        "methods": list(methods),
        "warnings": warns,
        "runs": runs,
        "summary": summary,
        "table_md": table,
        "trained": sorted(trained),
        "skipped": skipped,
        "files": files,
        "wall_time_s": wall,
    }
