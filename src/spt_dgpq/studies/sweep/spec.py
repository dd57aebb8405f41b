"""Sweep specs: parsing and validation of the grid, the fixed settings and random samples.

A sweep spec (TOML, YAML or JSON) names the points; every point and seed is one
:class:`~spt_dgpq.pipeline.config.ExperimentConfig`. Example::

    name = "tiny"
    algo = "spt-dgpq"          # the learner; default: spt-cpace (spt reward), else spt-dgpq
    seeds = [0, 1, 2]          # or a count: seeds = 3 means 0, 1, 2
    steps = 300                # training steps per run
    eval_episodes = 10
    checkpoint_every = 100     # optional: killed runs continue from their last checkpoint

    [grid]                     # the Cartesian product of these lists
    env = ["spt_dgpq/AircraftPitch-v0", "spt_dgpq/DCMotor-v0"]
    reward = ["spt"]
    [grid.learner]             # fields of the learner's config (DGPQConfig for spt-dgpq)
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

A task file (``docs/tasks.md``) is an env too: ``env = "task:my_task.toml"`` (in ``grid.env``
or ``fixed.env``; the path is relative to the spec) runs ``spt_dgpq/Task-v0`` on that task,
``env_kwargs`` then override its top-level keys. A task whose dynamics is user code must also
be passed explicitly (``spt-dgpq sweep SPEC --task my_task.toml``): user code is never
imported because a spec names it.

Top-level keys: ``name``, ``algo``, ``seeds``, ``steps``, ``eval_episodes``, ``eval_seed``,
``checkpoint_every``, ``log_interval``, ``grid``, ``fixed``, ``random``. ``algo`` is the
learner of every run (:func:`~spt_dgpq.learner.registry.learner_names`); without it each point
trains
the library's default (:func:`~spt_dgpq.pipeline.config.default_algo`): SPT-CPACE with the
SPT reward, SPT-DGPQ with ``phi`` / ``distance``. The learner settings are fields of that
learner's config class (:class:`~spt_dgpq.learner.cpace.config.CPaceConfig` or
:class:`~spt_dgpq.learner.dgpq.config.DGPQConfig`; DQN hyperparameters for ``"dqn"``), and
every point has an ``algo`` column. ``grid`` and
``fixed`` take ``env``, ``reward``, ``learner`` and ``env_kwargs`` (lists in ``grid``, single
values in ``fixed``); a key may be set in only one of ``grid``, ``fixed`` and ``random``.
Every point is validated before anything runs (unknown keys, wrong types, out-of-range values,
NaN/inf and each point's env and learner settings): a :class:`~spt_dgpq.ConfigError` names
the field.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import check_nesting, loads_json, parse_nested
from spt_dgpq._pool import one_line
from spt_dgpq.envs.factory import DEFAULT_ENV
from spt_dgpq.envs.taskfile import TASK_ENV_ID, load_task, refuse_task_path
from spt_dgpq.learner.registry import learner_names, learner_spec, learners
from spt_dgpq.pipeline.config import ExperimentConfig, default_algo
from spt_dgpq.studies.sweep.values import (
    MAX_RUNS,
    PARTS,
    Sample,
    Settings,
    as_table,
    dedupe,
    draw_samples,
    fail,
    int_value,
    nonempty_list,
    only_keys,
    parse_seeds,
)

__all__ = ["MAX_RUNS", "SweepPoint", "SweepSpec", "load_spec", "parse_spec"]

_TOP_KEYS = (
    "name",
    "algo",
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
_WHERE = ("grid", "fixed", "random")

_Key = tuple[str, str]


@dataclass(frozen=True)
class SweepPoint:
    """One point of the sweep (all its seeds).

    Attributes:
        index: Position in the sweep (0-based).
        params: Column name -> value (``env``, ``reward``, ``algo`` (as resolved) and every
            varied setting, e.g. ``learner.lipschitz``).
        configs: One :class:`~spt_dgpq.pipeline.config.ExperimentConfig` per seed.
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


# --------------------------------------------------------------------------- parsing steps
# (the checks of single values, the seeds and the random draws: :mod:`.values`)


def _describe(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in params.items())


_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


def _name(top: Mapping[str, Any], source: str) -> str:
    if "name" not in top:  # from the file name: made safe rather than refused
        stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(source).stem).strip("._") or "sweep"
        return stem[:100]
    name = top["name"]
    if not isinstance(name, str) or not name.strip():
        raise fail("name", f"must be a non-empty string (got {name!r})")
    name = name.strip()
    # it names the default directory runs/sweep__<name>: no separators, no "..", no dot first
    if not _NAME_RE.match(name) or ".." in name:
        raise fail(
            "name",
            f"must be letters, digits, '.', '_' or '-' (at most 100, not starting with '.' and "
            f"without '..' or path separators; got {name!r})",
        )
    return name


def _run_settings(top: Mapping[str, Any]) -> dict[str, Any]:
    """The per-run integers given at the top level (``steps``, ``eval_episodes``, ...)."""
    base: dict[str, Any] = {}
    for key, lo in (("steps", 0), ("eval_episodes", 1), ("log_interval", 1)):
        if key in top:
            base[key] = int_value(top[key], key, lo)
    for key, lo in (("eval_seed", 0), ("checkpoint_every", 1)):
        if key in top and top[key] is not None:
            base[key] = int_value(top[key], key, lo)
    return base


def _section(top: Mapping[str, Any], key: str, allowed: Sequence[str]) -> dict[str, Any]:
    table = as_table(top.get(key, {}), key)
    only_keys(table, allowed, key)
    return table


def _one_of(grid: Mapping[str, Any], fixed: Mapping[str, Any], key: str, default: str) -> list[str]:
    """The values of a single-valued choice (``env``, ``reward``): a grid list or one value."""
    if key in grid and key in fixed:
        raise fail(f"grid.{key}", f"also set in fixed.{key}; set it in one place")
    if key in grid:
        values = dedupe(nonempty_list(grid[key], f"grid.{key}"), f"grid.{key}")
        for i, v in enumerate(values):
            if not isinstance(v, str):
                raise fail(f"grid.{key}[{i}]", f"must be a string (got {v!r})")
        return [str(v) for v in values]
    value = fixed.get(key, default)
    if not isinstance(value, str):
        raise fail(f"fixed.{key}", f"must be a string (got {value!r})")
    return [value]


def _settings(
    grid: Mapping[str, Any], fixed: Mapping[str, Any], rand: Mapping[str, Any]
) -> Settings:
    """The ``learner`` and ``env_kwargs`` tables of each section, each key set once."""
    out: Settings = {}
    for part in PARTS:
        g = as_table(grid.get(part, {}), f"grid.{part}")
        f = as_table(fixed.get(part, {}), f"fixed.{part}")
        r = as_table(rand.get(part, {}), f"random.{part}")
        for k in sorted(set(g) & set(f)):
            raise fail(f"grid.{part}.{k}", f"also set in fixed.{part}.{k}; set it in one place")
        for k in sorted(set(r) & (set(g) | set(f))):
            raise fail(f"random.{part}.{k}", "also set in grid or fixed; set it in one place")
        for k, v in g.items():
            dedupe(nonempty_list(v, f"grid.{part}.{k}"), f"grid.{part}.{k}")
        out[part] = {"grid": g, "fixed": f, "random": r}
    return out


def _algo(top: Mapping[str, Any]) -> str | None:
    """The spec's ``algo`` (``None``: the default learner of each point's reward)."""
    value = top.get("algo")
    if value is not None and value not in learner_names():
        raise fail("algo", f"must be one of {list(learner_names())} (got {value!r})")
    return value


def _check_learner_keys(settings: Settings, algo: str | None, rewards: Sequence[str]) -> None:
    """Every learner key is a field of the learner each point trains (one line naming it)."""
    for reward in rewards:
        chosen = algo if algo is not None else default_algo(reward)
        spec = learner_spec(chosen)
        if spec.config_class is None:  # a peer: checked when built
            continue
        allowed = sorted(spec.settings_keys)
        for where in _WHERE:
            unknown = sorted(set(settings["learner"][where]) - set(allowed))
            if not unknown:
                continue
            why = f"algo '{chosen}'" + (
                "" if algo is not None else f", the default with reward '{reward}'"
            )
            hint = ""
            for other in learners():
                theirs = sorted(set(unknown) & other.settings_keys)
                if other.algo != chosen and theirs:
                    hint = (
                        f'; {theirs} belong to {other.algo}: add algo = "{other.algo}" to the spec'
                    )
                    break
            raise fail(
                f"{where}.learner",
                f"unknown settings {unknown} ({why}){hint}; allowed: {', '.join(allowed)}",
            )


@dataclass(frozen=True)
class _Plan:
    """Everything the points are built from."""

    envs: list[str]
    rewards: list[str]
    grid_keys: list[_Key]
    random_keys: list[_Key]
    samples: list[Sample]
    settings: Settings
    seeds: tuple[int, ...]
    base: dict[str, Any]
    tasks: dict[str, dict[str, Any]] = field(default_factory=dict)
    algo: str | None = None

    @property
    def columns(self) -> list[str]:
        varied = [f"{p}.{k}" for p, k in self.grid_keys + self.random_keys]
        return ["env", "reward", "algo", *varied]

    @property
    def grid_values(self) -> list[list[Any]]:
        return [self.settings[p]["grid"][k] for p, k in self.grid_keys]

    def check_size(self) -> None:
        sizes = [len(v) for v in self.grid_values]
        n_points = len(self.envs) * len(self.rewards) * len(self.samples) * math.prod(sizes)
        if n_points * len(self.seeds) > MAX_RUNS:
            raise fail(
                "grid", f"{n_points} points x {len(self.seeds)} seeds is more than {MAX_RUNS} runs"
            )


def _configs(
    plan: _Plan, env_id: str, reward: str, chosen: list[tuple[_Key, Any]], index: int
) -> tuple[dict[str, Any], tuple[ExperimentConfig, ...]]:
    """A point's parameter columns and its config per seed."""
    learner = dict(plan.settings["learner"]["fixed"])
    env_kwargs = dict(plan.settings["env_kwargs"]["fixed"])
    algo = plan.algo if plan.algo is not None else default_algo(reward)
    params: dict[str, Any] = {"env": env_id, "reward": reward, "algo": algo}
    for (part, k), v in chosen:
        (learner if part == "learner" else env_kwargs)[k] = v
        params[f"{part}.{k}"] = v
    configs = []
    task = plan.tasks.get(env_id)  # env = "task:FILE": Task-v0 with the task, kwargs on top
    where = f"point {index} ({_describe(params)})"
    refuse_task_path(env_id, env_kwargs, f"{where}: a sweep spec is data; use env = 'task:FILE'")
    for seed in plan.seeds:
        try:
            cfg = ExperimentConfig(
                env_id=env_id if task is None else TASK_ENV_ID,
                reward=reward,
                env_kwargs=env_kwargs if task is None else {**task, **env_kwargs},
                learner=learner,
                seed=seed,
                algo=algo,
                **plan.base,
            )
        except ConfigError as exc:
            raise ConfigError(f"point {index} ({_describe(params)}): {exc}") from None
        configs.append(cfg)
    return params, tuple(configs)


def _validate_once(probe: ExperimentConfig, where: str, validated: set[str]) -> None:
    """Build the env and learner of ``probe`` unless a point with its settings already was."""
    key = json.dumps([probe.env_id, probe.reward, probe.env_kwargs, probe.learner], sort_keys=True)
    if key in validated:
        return
    try:
        probe.validate()
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    validated.add(key)


def _points(plan: _Plan, validate: bool) -> list[SweepPoint]:
    points: list[SweepPoint] = []
    validated: set[str] = set()
    for env_id, reward, combo, sample in itertools.product(
        plan.envs, plan.rewards, itertools.product(*plan.grid_values), plan.samples
    ):
        chosen = list(zip(plan.grid_keys, combo, strict=True))
        chosen += [((part, k), sample[part][k]) for part, k in plan.random_keys]
        params, configs = _configs(plan, env_id, reward, chosen, len(points))
        if validate:
            _validate_once(configs[0], f"point {len(points)} ({_describe(params)})", validated)
        points.append(SweepPoint(len(points), params, configs))
    return points


#: ``env = "task:FILE"`` names a task file.
TASK_PREFIX = "task:"


def _task_envs(
    envs: list[str], in_grid: bool, base_dir: str | os.PathLike[str] | None
) -> dict[str, dict[str, Any]]:
    """The task envs (``task:FILE``) of the spec and their env kwargs ``{"task": ...}``."""
    out: dict[str, dict[str, Any]] = {}
    for i, env in enumerate(envs):
        if not env.startswith(TASK_PREFIX):
            continue
        path = Path(env[len(TASK_PREFIX) :].strip())
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        where = f"grid.env[{i}]" if in_grid else "fixed.env"
        try:
            out[env] = load_task(path, allow_code=False).env_kwargs()
        except ConfigError as exc:
            raise fail(where, str(exc)) from None
    return out


def _parse(
    data: Mapping[str, Any],
    source: str,
    validate: bool,
    base_dir: str | os.PathLike[str] | None = None,
) -> SweepSpec:
    top = as_table(data, "top level")
    only_keys(top, _TOP_KEYS, "top level")
    name = _name(top, source)
    seeds = parse_seeds(top.get("seeds", [0]))
    base = _run_settings(top)
    grid = _section(top, "grid", _SECTION_KEYS)
    fixed = _section(top, "fixed", _SECTION_KEYS)
    rand = _section(top, "random", _RANDOM_KEYS)
    envs = _one_of(grid, fixed, "env", DEFAULT_ENV)
    tasks = _task_envs(envs, "env" in grid, base_dir)
    rewards = _one_of(grid, fixed, "reward", "spt")
    algo = _algo(top)
    settings = _settings(grid, fixed, rand)
    _check_learner_keys(settings, algo, rewards)
    samples = draw_samples(rand, settings)
    plan = _Plan(
        envs=envs,
        rewards=rewards,
        grid_keys=[(part, k) for part in PARTS for k in sorted(settings[part]["grid"])],
        random_keys=[(part, k) for part in PARTS for k in sorted(settings[part]["random"])],
        samples=samples,
        settings=settings,
        seeds=seeds,
        base=base,
        tasks=tasks,
        algo=algo,
    )
    plan.check_size()
    return SweepSpec(
        name=name,
        points=tuple(_points(plan, validate)),
        columns=tuple(plan.columns),
        seeds=seeds,
        raw=json.loads(json.dumps(dict(top), default=str)),
    )


def parse_spec(
    data: Mapping[str, Any],
    source: str = "spec",
    validate: bool = True,
    base_dir: str | os.PathLike[str] | None = None,
) -> SweepSpec:
    """Parse and validate a sweep spec given as a mapping (as read from TOML/YAML/JSON).

    Args:
        data: The spec (see the module docstring).
        source: Name used in error messages (e.g. the file name).
        validate: Also build every point's env and learner (catches bad env kwargs and
            learner values before anything runs).
        base_dir: Folder that ``task:FILE`` paths are relative to (``None``: the working
            directory).

    Returns:
        The :class:`SweepSpec`.

    Raises:
        ConfigError: ``<source>: <field>: <what is wrong>``.
    """
    try:
        check_nesting(data, source)  # (no RecursionError from data nested thousands deep)
        return _parse(data, source, validate, base_dir)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(f"{source}:") else f"{source}: {msg}") from None


# --------------------------------------------------------------------------- files


def _read_toml(text: str, src: str) -> Any:
    try:
        return parse_nested(tomllib.loads, text, src)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: invalid TOML ({exc})") from None


def _read_yaml(text: str, src: str) -> Any:
    try:
        import yaml  # optional dependency (PyYAML): only needed for .yaml specs
    except ImportError:
        raise ConfigError(
            f"{src}: reading YAML needs PyYAML (pip install pyyaml); or use TOML"
        ) from None
    try:
        return parse_nested(yaml.safe_load, text, src)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{src}: invalid YAML ({one_line(exc)})") from None


def _read_json(text: str, src: str) -> Any:
    try:
        return loads_json(text, src)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{src}: invalid JSON ({exc})") from None


_READERS = {".toml": _read_toml, ".yaml": _read_yaml, ".yml": _read_yaml, ".json": _read_json}


def load_spec(path: str | os.PathLike[str], validate: bool = True) -> SweepSpec:
    """Read a sweep spec file (``.toml``, ``.yaml``/``.yml`` or ``.json``) and parse it.

    Raises:
        ConfigError: Missing or unreadable file, a syntax error, or an invalid spec.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"SPEC: no file {p}; pass a .toml, .yaml or .json sweep spec")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"SPEC: cannot read {p} ({exc})") from None
    reader = _READERS.get(p.suffix.lower())
    if reader is None:
        raise ConfigError(f"SPEC: {p} must end in .toml, .yaml, .yml or .json")
    data = reader(text, p.name)
    if data is None:
        data = {}
    return parse_spec(data, source=p.name, validate=validate, base_dir=p.parent)
