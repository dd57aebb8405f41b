"""Experiment sweeps: a grid (plus optional random samples) x seeds, on a process pool or Ray.

A sweep spec (TOML, YAML or JSON) names the points; every point and seed is one
:func:`~spt_dgpq.experiment.run_experiment` call writing its own run directory
``OUT/runs/<env>__<reward>__seed<k>__<hash>``. Example::

    name = "tiny"
    seeds = [0, 1, 2]          # or a count: seeds = 3 means 0, 1, 2
    steps = 300                # training steps per run
    eval_episodes = 10
    checkpoint_every = 100     # optional: killed runs continue from their last checkpoint

    [grid]                     # the Cartesian product of these lists
    env = ["spt_dgpq/AircraftPitch-v0", "spt_dgpq/DCMotor-v0"]
    reward = ["spt"]
    [grid.learner]             # DGPQConfig fields
    lipschitz = [0.5, 1.0]
    [grid.env_kwargs]          # gymnasium.make arguments
    horizon = [30]

    [fixed.learner]            # the same for every point
    budget = 50

    [random]                   # optional: `samples` draws (generator seeded by `seed`),
    samples = 2                # crossed with the grid
    seed = 0
    [random.learner]
    length_scale = { low = 0.05, high = 0.3, log = true }
    budget = { low = 20, high = 80, integer = true }
    sigma_tol = { choice = [0.3, 0.5] }

Top-level keys: ``name``, ``seeds``, ``steps``, ``eval_episodes``, ``eval_seed``,
``checkpoint_every``, ``log_interval``, ``grid``, ``fixed``, ``random``. ``grid`` and
``fixed`` take ``env``, ``reward``, ``learner`` and ``env_kwargs`` (lists in ``grid``, single
values in ``fixed``); a key may be set in only one of ``grid``, ``fixed`` and ``random``.
Every point is validated before anything runs (unknown keys, wrong types, out-of-range values,
NaN/inf and each point's env and learner settings): a :class:`~spt_dgpq.ConfigError` names
the field.

Running: finished runs (``metrics.json`` with the config's hash) are never redone, so
re-running the same command resumes a sweep. A run whose worker raised or died is retried up
to ``max_retries`` times and reported. Backends: ``"local"`` (a
:class:`~concurrent.futures.ProcessPoolExecutor` with ``spawn`` workers; a killed worker
breaks the pool, which is recreated, and the unfinished runs are resubmitted) and ``"ray"``
(the same function as Ray tasks with ``max_retries``, on ``ray.init(address=...)`` or a local
Ray started on loopback; needs ``pip install 'spt-dgpq[ray]'``). With Ray on a real cluster,
``OUT`` must be on a file system every node sees.

At the end ``OUT`` holds ``results.csv`` (one row per run), ``summary.csv`` and
``summary.md`` (aggregated over seeds: mean and sample standard deviation), ``sweep.json``
(the spec and the run list) and ``sweep_report.json`` (attempts, errors, timings). Everything
but ``sweep_report.json`` is identical whatever the backend, the number of jobs or the
interruptions.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import logging
import math
import multiprocessing
import os
import statistics
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq._version import __version__
from spt_dgpq.experiment import (
    ExperimentConfig,
    config_hash,
    is_finished,
    read_metrics,
    run_experiment,
    run_name,
)

__all__ = [
    "BACKENDS",
    "MAX_RUNS",
    "SweepPoint",
    "SweepResult",
    "SweepSpec",
    "aggregate",
    "load_spec",
    "parse_spec",
    "run_sweep",
    "start_local_ray",
]

#: Accepted backend names.
BACKENDS = ("local", "ray")
#: Upper bound on the number of runs of one spec (guards against an accidental explosion).
MAX_RUNS = 10_000

Backend = Literal["local", "ray"]
Echo = Callable[[str], None]

_TOP_KEYS = (
    "name",
    "seeds",
    "steps",
    "eval_episodes",
    "eval_seed",
    "checkpoint_every",
    "log_interval",
    "grid",
    "fixed",
    "random",
)
_SECTION_KEYS = ("env", "reward", "learner", "env_kwargs")
_RANDOM_KEYS = ("samples", "seed", "learner", "env_kwargs")
_DIST_KEYS = ("low", "high", "log", "integer", "choice")
_METRICS = ("success_rate", "collision_rate", "mean_reach_time", "stable_rate")
_RAY_HINT = "pip install 'spt-dgpq[ray]'"


# --------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class SweepPoint:
    """One point of the sweep (all its seeds).

    Attributes:
        index: Position in the sweep (0-based).
        params: Column name -> value (``env``, ``reward`` and every varied setting, e.g.
            ``learner.lipschitz``).
        configs: One :class:`~spt_dgpq.experiment.ExperimentConfig` per seed.
    """

    index: int
    params: dict[str, Any]
    configs: tuple[ExperimentConfig, ...]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep.

    Attributes:
        name: The sweep's name.
        points: The points in order.
        columns: The parameter columns of the result tables.
        seeds: The seeds every point runs with.
        raw: The spec as given (recorded in ``sweep.json``).
    """

    name: str
    points: tuple[SweepPoint, ...]
    columns: tuple[str, ...]
    seeds: tuple[int, ...]
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        """Number of runs (points x seeds)."""
        return sum(len(p.configs) for p in self.points)


def _fail(path: str, message: str) -> ConfigError:
    return ConfigError(f"{path}: {message}")


def _table(value: Any, path: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise _fail(path, f"must be a table (got {type(value).__name__})")
    for k in value:
        if not isinstance(k, str):
            raise _fail(path, f"keys must be strings (got {k!r})")
    return dict(value)


def _only(table: Mapping[str, Any], allowed: Sequence[str], path: str) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise _fail(path, f"unknown keys {unknown}; allowed: {', '.join(allowed)}")


def _int_value(value: Any, path: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(path, f"must be an integer (got {value!r})")
    if value < lo:
        raise _fail(path, f"must be >= {lo} (got {value})")
    return int(value)


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(path, f"must be a number (got {value!r})")
    if not math.isfinite(value):
        raise _fail(path, f"must be finite (got {value})")
    return float(value)


def _nonempty_list(value: Any, path: str) -> list[Any]:
    if not isinstance(value, (list, tuple)):
        raise _fail(path, f"must be a list of values (got {type(value).__name__})")
    if not value:
        raise _fail(path, "must not be empty")
    return list(value)


def _dedupe(values: list[Any], path: str) -> list[Any]:
    seen: set[str] = set()
    for v in values:
        key = json.dumps(v, sort_keys=True, default=repr)
        if key in seen:
            raise _fail(path, f"lists {v!r} twice")
        seen.add(key)
    return values


def _seeds(value: Any) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        n = _int_value(value, "seeds", 1)
        if n > MAX_RUNS:
            raise _fail("seeds", f"at most {MAX_RUNS} (got {n})")
        return tuple(range(n))
    if not isinstance(value, (list, tuple)):
        raise _fail("seeds", f"must be a count or a list of integers (got {value!r})")
    if not value:
        raise _fail("seeds", "must not be empty")
    seeds = [_int_value(v, f"seeds[{i}]", 0) for i, v in enumerate(value)]
    _dedupe(list(seeds), "seeds")
    return tuple(seeds)


class _Dist:
    """A random-search distribution: uniform (optionally log or integer) or a choice."""

    def __init__(self, spec: Any, path: str) -> None:
        table = _table(spec, path)
        _only(table, _DIST_KEYS, path)
        self.path = path
        self.choice: list[Any] | None = None
        if "choice" in table:
            extra = sorted(set(table) - {"choice"})
            if extra:
                raise _fail(path, f"'choice' cannot be combined with {extra}")
            self.choice = _nonempty_list(table["choice"], f"{path}.choice")
            return
        if "low" not in table or "high" not in table:
            raise _fail(path, "needs low and high (or choice = [...])")
        for flag in ("log", "integer"):
            if not isinstance(table.get(flag, False), bool):
                raise _fail(f"{path}.{flag}", f"must be true or false (got {table[flag]!r})")
        self.log = bool(table.get("log", False))
        self.integer = bool(table.get("integer", False))
        if self.integer:
            self.low = float(_int_value_any(table["low"], f"{path}.low"))
            self.high = float(_int_value_any(table["high"], f"{path}.high"))
        else:
            self.low = _number(table["low"], f"{path}.low")
            self.high = _number(table["high"], f"{path}.high")
        if self.low > self.high:
            raise _fail(path, f"low must be <= high (got {self.low} > {self.high})")
        if self.log and self.low <= 0:
            raise _fail(f"{path}.low", f"must be > 0 with log = true (got {self.low})")
        if self.log and self.integer:
            raise _fail(path, "log and integer cannot both be true")

    def draw(self, rng: np.random.Generator) -> Any:
        if self.choice is not None:
            return self.choice[int(rng.integers(len(self.choice)))]
        if self.integer:
            return int(rng.integers(int(self.low), int(self.high) + 1))
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return float(rng.uniform(self.low, self.high))


def _int_value_any(value: Any, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(path, f"must be an integer with integer = true (got {value!r})")
    return int(value)


def _describe(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in params.items())


def parse_spec(data: Mapping[str, Any], source: str = "spec", validate: bool = True) -> SweepSpec:
    """Parse and validate a sweep spec given as a mapping (as read from TOML/YAML/JSON).

    Args:
        data: The spec (see the module docstring).
        source: Name used in error messages (e.g. the file name).
        validate: Also build every point's env and learner (catches bad env kwargs and
            learner values before anything runs).

    Returns:
        The :class:`SweepSpec`.

    Raises:
        ConfigError: ``<source>: <field>: <what is wrong>``.
    """
    try:
        return _parse(data, source, validate)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(f"{source}:") else f"{source}: {msg}") from None


def _parse(data: Mapping[str, Any], source: str, validate: bool) -> SweepSpec:
    top = _table(data, "top level")
    _only(top, _TOP_KEYS, "top level")
    name = top.get("name", Path(source).stem or "sweep")
    if not isinstance(name, str) or not name.strip():
        raise _fail("name", f"must be a non-empty string (got {name!r})")
    seeds = _seeds(top.get("seeds", [0]))
    base: dict[str, Any] = {}
    for key, lo in (("steps", 0), ("eval_episodes", 1), ("log_interval", 1)):
        if key in top:
            base[key] = _int_value(top[key], key, lo)
    for key, lo in (("eval_seed", 0), ("checkpoint_every", 1)):
        if key in top and top[key] is not None:
            base[key] = _int_value(top[key], key, lo)

    grid = _table(top.get("grid", {}), "grid")
    _only(grid, _SECTION_KEYS, "grid")
    fixed = _table(top.get("fixed", {}), "fixed")
    _only(fixed, _SECTION_KEYS, "fixed")
    rand = _table(top.get("random", {}), "random")
    _only(rand, _RANDOM_KEYS, "random")

    # single-valued choices: env and reward
    def one_of(key: str, default: str) -> list[str]:
        if key in grid and key in fixed:
            raise _fail(f"grid.{key}", f"also set in fixed.{key}; set it in one place")
        if key in grid:
            values = _dedupe(_nonempty_list(grid[key], f"grid.{key}"), f"grid.{key}")
            for i, v in enumerate(values):
                if not isinstance(v, str):
                    raise _fail(f"grid.{key}[{i}]", f"must be a string (got {v!r})")
            return [str(v) for v in values]
        value = fixed.get(key, default)
        if not isinstance(value, str):
            raise _fail(f"fixed.{key}", f"must be a string (got {value!r})")
        return [value]

    envs = one_of("env", "spt_dgpq/DCMotor-v0")
    rewards = one_of("reward", "spt")

    sections: dict[str, dict[str, Any]] = {}
    for part in ("learner", "env_kwargs"):
        g = _table(grid.get(part, {}), f"grid.{part}")
        f = _table(fixed.get(part, {}), f"fixed.{part}")
        r = _table(rand.get(part, {}), f"random.{part}")
        for k in sorted(set(g) & set(f)):
            raise _fail(f"grid.{part}.{k}", f"also set in fixed.{part}.{k}; set it in one place")
        for k in sorted(set(r) & (set(g) | set(f))):
            raise _fail(f"random.{part}.{k}", "also set in grid or fixed; set it in one place")
        for k, v in g.items():
            _dedupe(_nonempty_list(v, f"grid.{part}.{k}"), f"grid.{part}.{k}")
        sections[part] = {"grid": g, "fixed": f, "random": r}
    from spt_dgpq.agent import DGPQConfig

    allowed = sorted(fl.name for fl in fields(DGPQConfig))
    for where in ("grid", "fixed", "random"):
        unknown = sorted(set(sections["learner"][where]) - set(allowed))
        if unknown:
            raise _fail(
                f"{where}.learner", f"unknown settings {unknown}; allowed: {', '.join(allowed)}"
            )

    # random samples
    samples: list[dict[str, dict[str, Any]]] = [{"learner": {}, "env_kwargs": {}}]
    has_random = any(sections[p]["random"] for p in sections)
    if "samples" in rand or has_random:
        n = _int_value(rand.get("samples", 1), "random.samples", 1)
        if n > MAX_RUNS:
            raise _fail("random.samples", f"at most {MAX_RUNS} (got {n})")
        rseed = _int_value(rand.get("seed", 0), "random.seed", 0)
        if not has_random:
            raise _fail("random", "samples given but no random.learner / random.env_kwargs")
        dists = {
            (part, k): _Dist(v, f"random.{part}.{k}")
            for part in ("learner", "env_kwargs")
            for k, v in sorted(sections[part]["random"].items())
        }
        rng = np.random.default_rng(rseed)
        samples = []
        for _ in range(n):
            s: dict[str, dict[str, Any]] = {"learner": {}, "env_kwargs": {}}
            for (part, k), dist in dists.items():
                s[part][k] = dist.draw(rng)
            samples.append(s)
    elif "seed" in rand:
        raise _fail("random.seed", "given without random.learner / random.env_kwargs")

    grid_keys = [
        (part, k) for part in ("learner", "env_kwargs") for k in sorted(sections[part]["grid"])
    ]
    random_keys = [
        (part, k) for part in ("learner", "env_kwargs") for k in sorted(sections[part]["random"])
    ]
    columns = ["env", "reward"] + [f"{p}.{k}" for p, k in grid_keys + random_keys]
    grid_values = [sections[p]["grid"][k] for p, k in grid_keys]
    n_points = len(envs) * len(rewards) * len(samples) * math.prod(len(v) for v in grid_values)
    if n_points * len(seeds) > MAX_RUNS:
        raise _fail("grid", f"{n_points} points x {len(seeds)} seeds is more than {MAX_RUNS} runs")

    points: list[SweepPoint] = []
    validated: set[str] = set()
    for env_id, reward, combo, sample in itertools.product(
        envs, rewards, itertools.product(*grid_values), samples
    ):
        learner = dict(sections["learner"]["fixed"])
        env_kwargs = dict(sections["env_kwargs"]["fixed"])
        params: dict[str, Any] = {"env": env_id, "reward": reward}
        for (part, k), v in zip(grid_keys, combo, strict=True):
            (learner if part == "learner" else env_kwargs)[k] = v
            params[f"{part}.{k}"] = v
        for part, k in random_keys:
            v = sample[part][k]
            (learner if part == "learner" else env_kwargs)[k] = v
            params[f"{part}.{k}"] = v
        where = f"point {len(points)} ({_describe(params)})"
        configs = []
        for seed in seeds:
            try:
                cfg = ExperimentConfig(
                    env_id=env_id,
                    reward=reward,
                    env_kwargs=env_kwargs,
                    learner=learner,
                    seed=seed,
                    **base,
                )
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
            configs.append(cfg)
        if validate:
            probe = configs[0]
            key = json.dumps(
                [probe.env_id, probe.reward, probe.env_kwargs, probe.learner], sort_keys=True
            )
            if key not in validated:
                try:
                    probe.validate()
                except ConfigError as exc:
                    raise ConfigError(f"{where}: {exc}") from None
                validated.add(key)
        points.append(SweepPoint(len(points), params, tuple(configs)))
    return SweepSpec(
        name=name.strip(),
        points=tuple(points),
        columns=tuple(columns),
        seeds=seeds,
        raw=json.loads(json.dumps(dict(top), default=str)),
    )


def load_spec(path: str | os.PathLike[str], validate: bool = True) -> SweepSpec:
    """Read a sweep spec file (``.toml``, ``.yaml``/``.yml`` or ``.json``) and parse it.

    Raises:
        ConfigError: Missing or unreadable file, a syntax error, or an invalid spec.
    """
    p = Path(path)
    src = p.name
    if not p.is_file():
        raise ConfigError(f"SPEC: no file {p}; pass a .toml, .yaml or .json sweep spec")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"SPEC: cannot read {p} ({exc})") from None
    suffix = p.suffix.lower()
    data: Any
    if suffix == ".toml":
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{src}: invalid TOML ({exc})") from None
    elif suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise ConfigError(
                f"{src}: reading YAML needs PyYAML (pip install pyyaml); or use TOML"
            ) from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{src}: invalid YAML ({_one_line(exc)})") from None
    elif suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{src}: invalid JSON ({exc})") from None
    else:
        raise ConfigError(f"SPEC: {p} must end in .toml, .yaml, .yml or .json")
    if data is None:
        data = {}
    return parse_spec(data, source=src, validate=validate)


def _one_line(message: object) -> str:
    return " ".join(str(message).split())


# --------------------------------------------------------------------------- workers


def _execute(config: dict[str, Any], run_dir: str) -> dict[str, Any]:
    """Worker entry point (module level, so process pools and Ray can ship it by name)."""
    t0 = time.perf_counter()
    try:
        run_experiment(config, run_dir)
    except ConfigError as exc:
        return {"status": "error", "retry": False, "error": _one_line(exc)}
    except Exception as exc:
        return {"status": "error", "retry": True, "error": f"{type(exc).__name__}: {exc}"}
    return {"status": "ok", "seconds": round(time.perf_counter() - t0, 4), "pid": os.getpid()}


@dataclass
class _Task:
    point: SweepPoint
    config: ExperimentConfig
    run_dir: Path
    attempts: int = 0
    status: str = "pending"
    errors: list[str] = field(default_factory=list)
    seconds: float | None = None

    @property
    def name(self) -> str:
        return self.run_dir.name


class _Driver:
    """Bookkeeping shared by the backends: retries, reporting, progress lines."""

    def __init__(self, tasks: list[_Task], max_retries: int, echo: Echo | None) -> None:
        self.queue: deque[_Task] = deque(tasks)
        self.max_retries = max_retries
        self.echo = echo
        self.total = len(tasks)
        self.finished = 0

    def _say(self, text: str) -> None:
        if self.echo is not None:
            self.echo(text)

    def start(self) -> _Task:
        task = self.queue.popleft()
        task.attempts += 1
        task.status = "running"
        return task

    def handle(self, task: _Task, outcome: Mapping[str, Any]) -> None:
        if outcome.get("status") == "ok":
            task.status = "ok"
            task.seconds = float(outcome.get("seconds") or 0.0)
            self.finished += 1
            self._say(f"[{self.finished}/{self.total}] ok      {task.name} ({task.seconds:.1f} s)")
            return
        error = str(outcome.get("error") or "unknown error")
        task.errors.append(error)
        retry = bool(outcome.get("retry", True)) and task.attempts <= self.max_retries
        if retry:
            task.status = "pending"
            self.queue.append(task)
            self._say(
                f"retry   {task.name}: attempt {task.attempts} failed ({error}); "
                f"retrying ({task.attempts + 1} of {self.max_retries + 1})"
            )
        else:
            task.status = "failed"
            self.finished += 1
            self._say(f"[{self.finished}/{self.total}] FAILED  {task.name}: {error}")


def _run_local(driver: _Driver, jobs: int) -> None:
    ctx = multiprocessing.get_context("spawn")

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)

    pool = new_pool()
    inflight: dict[Future[dict[str, Any]], _Task] = {}
    try:
        while driver.queue or inflight:
            broken = False
            while driver.queue and len(inflight) < jobs:
                task = driver.start()
                try:
                    fut = pool.submit(_execute, task.config.to_dict(), str(task.run_dir))
                except BrokenProcessPool:
                    task.attempts -= 1
                    task.status = "pending"
                    driver.queue.appendleft(task)
                    broken = True
                    break
                inflight[fut] = task
            if not broken:
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for fut in done:
                    task = inflight.pop(fut)
                    try:
                        outcome = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        outcome = {
                            "status": "error",
                            "retry": True,
                            "error": "worker process died (killed or crashed)",
                        }
                    except Exception as exc:  # e.g. a pickling error
                        outcome = {"status": "error", "retry": True, "error": _one_line(exc)}
                    driver.handle(task, outcome)
            if broken:
                # every future of a broken pool fails; resubmit them on a new pool once the
                # old workers are gone (so two processes never write one run directory)
                for task in list(inflight.values()):
                    driver.handle(
                        task,
                        {
                            "status": "error",
                            "retry": True,
                            "error": "worker pool broke (another worker died)",
                        },
                    )
                inflight.clear()
                pool.shutdown(wait=True, cancel_futures=True)
                pool = new_pool()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _ray_module() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--backend ray: Ray is not installed; {_RAY_HINT}") from None
    return ray


def start_local_ray(num_cpus: int = 2, object_store_mb: int = 256) -> None:
    """Start a local single-node Ray on loopback (no dashboard, no usage reporting).

    Args:
        num_cpus: CPUs Ray may schedule on.
        object_store_mb: Object store size (runs exchange only small dicts).

    Raises:
        ConfigError: Ray is not installed (``pip install 'spt-dgpq[ray]'``).
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    # a single local node: bind to 127.0.0.1 rather than the machine's address
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    ray = _ray_module()
    try:  # the variable is read when Ray is imported; set it again if Ray came in earlier
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = False
    except (ImportError, AttributeError):  # pragma: no cover - other Ray versions
        pass
    ray.init(
        num_cpus=int(num_cpus),
        include_dashboard=False,
        object_store_memory=int(object_store_mb) * 1024 * 1024,
        log_to_driver=False,
        logging_level=logging.WARNING,
        _node_ip_address="127.0.0.1",
    )


def _run_ray(
    driver: _Driver, jobs: int | None, address: str | None, max_retries: int
) -> tuple[int, str]:
    ray = _ray_module()
    started = False
    if not ray.is_initialized():
        if address:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            try:
                ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(
                    f"--address: cannot connect to Ray at {address!r} ({_one_line(exc)})"
                ) from None
        else:
            start_local_ray(num_cpus=jobs or 2)
        started = True
    where = "ray:" + (address or "local")
    try:
        n = jobs or max(1, int(ray.cluster_resources().get("CPU", 1)))
        remote = ray.remote(_execute).options(
            num_cpus=1, max_retries=max_retries, retry_exceptions=False
        )
        inflight: dict[Any, _Task] = {}
        while driver.queue or inflight:
            while driver.queue and len(inflight) < n:
                task = driver.start()
                inflight[remote.remote(task.config.to_dict(), str(task.run_dir))] = task
            ready, _ = ray.wait(list(inflight), num_returns=1)
            for ref in ready:
                task = inflight.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    # Ray already retried a dead worker max_retries times
                    outcome = {
                        "status": "error",
                        "retry": False,
                        "error": f"Ray task failed after {max_retries} retries "
                        f"({type(exc).__name__}: {_one_line(exc)[:300]})",
                    }
                driver.handle(task, outcome)
        return n, where
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- results


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out_dir: The sweep directory.
        backend: ``"local"`` or ``"ray:<address|local>"``.
        jobs: Concurrent runs.
        n_runs: Runs in the spec.
        n_skipped: Runs already finished before this call (not redone).
        n_ran: Runs completed by this call.
        failed: ``{"run", "attempts", "errors"}`` of runs that failed after all retries.
        retried: ``{"run", "attempts", "errors"}`` of runs that needed more than one attempt.
        wall_time: Seconds.
        rows: Per-run rows (``results.csv``).
        summary: Per-point rows aggregated over seeds (``summary.csv``).
        files: Name -> path of the written tables.
    """

    out_dir: Path
    backend: str
    jobs: int
    n_runs: int
    n_skipped: int
    n_ran: int
    failed: list[dict[str, Any]]
    retried: list[dict[str, Any]]
    wall_time: float
    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    files: dict[str, Path]

    @property
    def ok(self) -> bool:
        """No run failed."""
        return not self.failed


def _run_row(spec: SweepSpec, point: SweepPoint, cfg: ExperimentConfig, d: Path) -> dict[str, Any]:
    metrics = read_metrics(d) if is_finished(d, cfg) else None
    row: dict[str, Any] = {"run": d.name, "point": point.index}
    row.update({c: point.params.get(c) for c in spec.columns})
    row["seed"] = cfg.seed
    row["status"] = "ok" if metrics is not None else "failed"
    ev = (metrics or {}).get("eval", {})
    tr = (metrics or {}).get("train", {})
    for key in (*_METRICS, "success_reach_time_mean"):
        row[key] = ev.get(key)
    row["table_size"] = (metrics or {}).get("table_size")
    for key in ("episodes", "collisions", "non_finite", "out_of_bounds"):
        row[f"train_{key}"] = tr.get(key)
    row["config_hash"] = config_hash(cfg)
    return row


def _stats(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean = statistics.fmean(values)
    std = statistics.stdev(values) if len(values) > 1 else None
    return mean, std


def aggregate(rows: list[dict[str, Any]], columns: Sequence[str]) -> list[dict[str, Any]]:
    """Aggregate per-run rows over seeds: one row per point.

    Args:
        rows: Rows as in ``results.csv`` (keys ``point``, the parameter columns, ``status``
            and the metrics).
        columns: The parameter columns to carry over.

    Returns:
        Rows with ``point``, the columns, ``n_seeds``, ``n_ok``, ``n_failed``, for each of
        ``success_rate``, ``collision_rate``, ``mean_reach_time`` and ``stable_rate`` a
        ``_mean`` and a ``_std`` (sample standard deviation over seeds; ``None`` with fewer
        than two), ``table_size_mean`` and the summed training ``non_finite`` and
        ``out_of_bounds`` episode counts.
    """
    by_point: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_point.setdefault(int(r["point"]), []).append(r)
    out = []
    for index in sorted(by_point):
        group = by_point[index]
        ok = [r for r in group if r["status"] == "ok"]
        agg: dict[str, Any] = {"point": index}
        agg.update({c: group[0].get(c) for c in columns})
        agg["n_seeds"] = len(group)
        agg["n_ok"] = len(ok)
        agg["n_failed"] = len(group) - len(ok)
        for key in _METRICS:
            vals = [float(r[key]) for r in ok if r.get(key) is not None]
            agg[f"{key}_mean"], agg[f"{key}_std"] = _stats(vals)
        sizes = [float(r["table_size"]) for r in ok if r.get("table_size") is not None]
        agg["table_size_mean"] = _stats(sizes)[0]
        for key in ("train_non_finite", "train_out_of_bounds"):
            agg[key] = sum(int(r[key]) for r in ok if r.get(key) is not None)
        out.append(agg)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    return json.dumps(value, sort_keys=True)


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    if not rows:
        return ""
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(rows[0]))
    for r in rows:
        w.writerow([_cell(v) for v in r.values()])
    return buf.getvalue()


def _fmt(mean: float | None, std: float | None, pct: bool) -> str:
    if mean is None:
        return "n/a"
    k = 100.0 if pct else 1.0
    text = f"{k * mean:.1f}" if pct else f"{mean:.2f}"
    if std is not None:
        text += f" ± {k * std:.1f}" if pct else f" ± {std:.2f}"
    return text


def _markdown(spec: SweepSpec, summary: list[dict[str, Any]]) -> str:
    cols = list(spec.columns)
    head = ["point", *cols, "seeds ok", "success %", "collision %", "mean reach time"]
    stable = any(r.get("stable_rate_mean") is not None for r in summary)
    if stable:
        head.append("stable %")
    lines = [
        f"# Sweep {spec.name}: {len(spec.points)} points x {len(spec.seeds)} seeds",
        "",
        "Mean ± sample standard deviation over seeds; failures count T + 1 in the reach time.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---:" if h not in cols else "---" for h in head) + "|",
    ]
    for r in summary:
        cells = [str(r["point"])]
        for c in cols:
            v = r.get(c)
            cells.append(v if isinstance(v, str) else json.dumps(v))
        cells.append(f"{r['n_ok']}/{r['n_seeds']}")
        cells.append(_fmt(r["success_rate_mean"], r["success_rate_std"], True))
        cells.append(_fmt(r["collision_rate_mean"], r["collision_rate_std"], True))
        cells.append(_fmt(r["mean_reach_time_mean"], r["mean_reach_time_std"], False))
        if stable:
            cells.append(_fmt(r.get("stable_rate_mean"), r.get("stable_rate_std"), True))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run_sweep(
    spec: SweepSpec | Mapping[str, Any] | str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    backend: str = "local",
    jobs: int | None = None,
    address: str | None = None,
    max_retries: int = 2,
    echo: Echo | None = None,
) -> SweepResult:
    """Run (or resume) a sweep and write its result tables.

    Args:
        spec: A :class:`SweepSpec`, a spec mapping or a spec file path.
        out_dir: The sweep directory; default ``runs/sweep__<name>``. Re-running with the same
            directory skips finished runs.
        backend: ``"local"`` (process pool) or ``"ray"``.
        jobs: Concurrent runs; default the CPU count (local) or the cluster's CPUs (Ray).
        address: Ray cluster address (``ray`` backend only); ``None`` reuses an initialised
            Ray or starts a local one on loopback.
        max_retries: Retries per run after an error or a worker death (``>= 0``).
        echo: Called with one progress line per event (``None``: silent).

    Returns:
        A :class:`SweepResult` (``ok`` is false when some runs failed after all retries; the
        tables then list them with status ``failed``).

    Raises:
        ConfigError: Invalid spec or arguments, Ray missing or unreachable.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: must be one of {list(BACKENDS)} (got {backend!r})")
    if jobs is not None:
        _int_value(jobs, "--jobs", 1)
    _int_value(max_retries, "--max-retries", 0)
    if address is not None and backend != "ray":
        raise ConfigError("--address: only used with --backend ray")
    if not isinstance(spec, SweepSpec):
        spec = parse_spec(spec) if isinstance(spec, Mapping) else load_spec(spec)
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"sweep__{spec.name}"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create {out} ({exc.strerror or exc})") from None
    out = out.resolve()
    t0 = time.perf_counter()
    tasks: list[_Task] = []
    skipped: list[_Task] = []
    for point in spec.points:
        for cfg in point.configs:
            task = _Task(point, cfg, out / "runs" / run_name(cfg))
            if is_finished(task.run_dir, cfg):
                task.status = "skipped"
                skipped.append(task)
            else:
                tasks.append(task)
    atomic_write_json(
        out / "sweep.json",
        {
            "name": spec.name,
            "spec": spec.raw,
            "columns": list(spec.columns),
            "seeds": list(spec.seeds),
            "runs": [
                {
                    "run": run_name(cfg),
                    "point": p.index,
                    "seed": cfg.seed,
                    "config_hash": config_hash(cfg),
                    "params": p.params,
                }
                for p in spec.points
                for cfg in p.configs
            ],
            "spt_dgpq_version": __version__,
        },
    )
    if echo is not None:
        echo(
            f"sweep {spec.name}: {spec.n_runs} runs ({len(spec.points)} points x "
            f"{len(spec.seeds)} seeds), {len(skipped)} already finished, {len(tasks)} to run "
            f"on {backend}"
        )
    driver = _Driver(tasks, max_retries, echo)
    where = backend
    n_jobs = jobs or 1
    if tasks:
        if backend == "local":
            n_jobs = max(1, min(jobs or (os.cpu_count() or 1), len(tasks)))
            _run_local(driver, n_jobs)
        else:
            n_jobs, where = _run_ray(driver, jobs, address, max_retries)
    elif backend == "ray":
        where = "ray:" + (address or "local")
    wall = time.perf_counter() - t0

    rows = [
        _run_row(spec, p, cfg, out / "runs" / run_name(cfg))
        for p in spec.points
        for cfg in p.configs
    ]
    summary = aggregate(rows, spec.columns)
    files = {
        "results.csv": out / "results.csv",
        "summary.csv": out / "summary.csv",
        "summary.md": out / "summary.md",
        "sweep_report.json": out / "sweep_report.json",
    }
    atomic_write_text(files["results.csv"], _csv(rows))
    atomic_write_text(files["summary.csv"], _csv(summary))
    atomic_write_text(files["summary.md"], _markdown(spec, summary))

    def info(t: _Task) -> dict[str, Any]:
        return {"run": t.name, "attempts": t.attempts, "errors": t.errors}

    done_ok = {r["run"] for r in rows if r["status"] == "ok"}
    failed = [info(t) for t in tasks if t.name not in done_ok]
    retried = [info(t) for t in tasks if t.attempts > 1 or (t.errors and t.name in done_ok)]
    report = {
        "name": spec.name,
        "backend": where,
        "jobs": n_jobs,
        "max_retries": max_retries,
        "n_runs": spec.n_runs,
        "n_skipped": len(skipped),
        "n_ran": len(tasks) - len(failed),
        "failed": failed,
        "retried": retried,
        "wall_time_s": round(wall, 3),
        "runs": [
            {
                "run": t.name,
                "status": t.status,
                "attempts": t.attempts,
                "seconds": t.seconds,
                "errors": t.errors,
            }
            for t in skipped + tasks
        ],
        "spt_dgpq_version": __version__,
    }
    atomic_write_json(files["sweep_report.json"], report)
    return SweepResult(
        out_dir=out,
        backend=where,
        jobs=n_jobs,
        n_runs=spec.n_runs,
        n_skipped=len(skipped),
        n_ran=len(tasks) - len(failed),
        failed=failed,
        retried=retried,
        wall_time=wall,
        rows=rows,
        summary=summary,
        files=files,
    )
