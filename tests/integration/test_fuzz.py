"""Property-based bad-input tests (hypothesis): random malformed configs and states thrown at
the public entry points must either work or raise the documented error type
(:class:`~spt_dgpq.ConfigError`, or its subclass :class:`~spt_dgpq.SaveFileError` for files),
never anything else.

Entry points: ``Ball`` / ``Box`` (and their ``distance``), ``ReachAvoidTask``,
``DGPQConfig`` (and ``from_dict``), ``SPTDGPQ`` construction and ``predict``,
``ReachAvoidEnv.reset(options=...)``, ``SPTDGPQ.load`` / ``load_checkpoint`` on corrupted
files, ``ExperimentConfig``, sweep spec parsing, and the CLI through click's ``CliRunner``;
and those of issue 13 (``docs/reliability.md``): ``ReachAvoidEnv.step`` with any action,
``gymnasium.make`` with any keyword arguments, user dynamics returning anything, checkpoint
identity (mutated ``identity`` / top-level fields, then ``load_checkpoint`` and
``check_run_identity``), run-directory files (mutated ``config.json`` records, junk
``metrics.json`` / ``progress.csv`` / zips), save paths (directories, links, files as
folders), the bounds (any numbers), and task files (mutated task dicts and TOML files through
``TaskSpec.from_dict``, ``load_task`` and ``gymnasium.make("spt_dgpq/Task-v0", task=...)``).
The number of inputs tried is printed at the end of the module (run with ``-s`` to see it,
or set ``SPT_DGPQ_FUZZ_REPORT`` to a file; ``SPT_DGPQ_FUZZ_EXAMPLES`` sets the examples per
test, 150 by default: about 4,500 inputs, 3,000 of them rejected, in about a minute on two
loaded cores).

No exception other than the documented ones is tolerated: every bug this suite has found
(``TypeError`` / ``ValueError`` from non-numeric states, non-mapping ``options``, a numpy
array as ``metric``, an overflowing ``sigma_tol``, a ``state_bounds`` that is not a set) is
fixed and now guarded here (issue 13's run found a ``TypeError`` for a list as a task's
``dynamics.type``).
"""

from __future__ import annotations

import io
import json
import math
import os
import sys
import zipfile
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from spt_dgpq import bounds
from spt_dgpq._errors import ConfigError
from spt_dgpq.cli import main
from spt_dgpq.envs import ReachAvoidEnv
from spt_dgpq.envs.taskfile import TaskSpec, load_task
from spt_dgpq.learner import SPTDGPQ, DGPQConfig
from spt_dgpq.pipeline import ExperimentConfig, run_experiment
from spt_dgpq.pipeline.experiment import (
    check_run_identity,
    check_same_experiment,
    config_from_record,
    is_finished,
)
from spt_dgpq.pipeline.rundir import MARKER_FILE, read_run_config
from spt_dgpq.sets import Ball, Box
from spt_dgpq.studies.sweep import parse_spec
from spt_dgpq.studies.sweep.spec import _TOP_KEYS
from spt_dgpq.tasks import ReachAvoidTask

PITCH = "spt_dgpq/AircraftPitch-v0"
PITCH_ENV_MADE = gym.make(PITCH)  # shared by the tests that only read it or reset it
PITCH_ENV = PITCH_ENV_MADE.unwrapped

TRIED: Counter[str] = Counter()
REJECTED: Counter[str] = Counter()
MULTILINE: Counter[str] = Counter()

EXAMPLES = int(os.environ.get("SPT_DGPQ_FUZZ_EXAMPLES", "150"))


def fuzz(share: float = 1.0) -> settings:
    """Hypothesis settings with ``share`` of the examples per test (slow entry points less)."""
    return settings(
        max_examples=max(1, round(EXAMPLES * share)),
        deadline=None,
        # the same inputs on every run (a CI result must not depend on luck);
        # SPT_DGPQ_FUZZ_RANDOM=1 draws new ones to hunt for failures
        derandomize=not os.environ.get("SPT_DGPQ_FUZZ_RANDOM"),
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


FUZZ = fuzz()


@pytest.fixture(scope="module", autouse=True)
def report_counts() -> Iterator[None]:
    yield
    total, rejected = sum(TRIED.values()), sum(REJECTED.values())
    lines = [f"fuzz: {total} inputs tried, {rejected} rejected with ConfigError/SaveFileError"]
    lines += [
        f"  {k}: {TRIED[k]} tried, {REJECTED[k]} rejected"
        + (f", {MULTILINE[k]} multi-line messages" if MULTILINE[k] else "")
        for k in sorted(TRIED)
    ]
    print("\n" + "\n".join(lines))
    out = os.environ.get("SPT_DGPQ_FUZZ_REPORT")
    if out:
        with open(out, "a", encoding="utf-8") as fh:
            record = {
                "tried": dict(TRIED),
                "rejected": dict(REJECTED),
                "multi": dict(MULTILINE),
            }
            fh.write(json.dumps(record) + "\n")


def numeric(value: Any) -> bool:
    """Whether ``value`` converts to a float array (the inputs the entry points must handle)."""
    try:
        np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return False
    return True


def attempt(name: str, fn: Callable[[], Any]) -> Any:
    """Call ``fn``; the documented errors are fine, anything else fails the test."""
    TRIED[name] += 1
    try:
        return fn()
    except ConfigError as exc:  # includes SaveFileError
        REJECTED[name] += 1
        msg = str(exc)
        assert msg
        if "\n" in msg:  # documented as one line; see MULTILINE in the report
            MULTILINE[name] += 1
        return None


# --------------------------------------------------------------------------- strategies

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
weird_float = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -0.0, 5e-324])
scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    finite,
    weird_float,
    st.text(max_size=4),
    st.binary(max_size=3),
    st.just(object()),
)
garbage = st.recursive(
    scalar,
    lambda c: (
        st.lists(c, max_size=3)
        | st.tuples(c, c)
        | st.dictionaries(st.text(max_size=4), c, max_size=3)
    ),
    max_leaves=6,
)
arrays = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.bool_, np.complex128]),
    shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4),
    elements=None,
)
vector = st.one_of(st.lists(finite | weird_float, max_size=4), arrays, garbage)


def mostly(valid: st.SearchStrategy[Any], bad: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """``valid`` three times in four, ``bad`` otherwise (so other fields get exercised too)."""
    return st.tuples(st.integers(0, 3), valid, bad).map(lambda t: t[2] if t[0] == 0 else t[1])


def _set(rng: np.random.Generator, dim: int) -> Ball | Box:
    center = rng.uniform(-2, 2, dim)
    if rng.integers(2):
        return Ball(center, float(rng.uniform(0.05, 1.5)))
    return Box(center, center + rng.uniform(0.0, 1.5, dim))


@st.composite
def sets(draw: st.DrawFn) -> Any:
    if draw(st.integers(0, 4)) == 0:
        return draw(garbage)
    return _set(np.random.default_rng(draw(st.integers(0, 2**16))), draw(st.integers(1, 3)))


# --------------------------------------------------------------------------- sets, tasks


@FUZZ
@given(center=vector, radius=scalar | finite, x=vector)
def test_ball(center: Any, radius: Any, x: Any) -> None:
    ball = attempt("Ball", lambda: Ball(center, radius))
    if ball is not None:
        attempt("Ball.distance", lambda: ball.distance(x))


@FUZZ
@given(low=vector, high=vector, x=vector)
def test_box(low: Any, high: Any, x: Any) -> None:
    box = attempt("Box", lambda: Box(low, high))
    if box is not None:
        attempt("Box.contains", lambda: box.contains(x))


@FUZZ
@given(
    dim=st.integers(1, 3),
    seeds=st.tuples(st.integers(0, 2**16), st.integers(0, 2**16), st.integers(0, 2**16)),
    garbage_set=mostly(st.none(), garbage),
    horizon=mostly(st.integers(1, 200), st.integers(-3, 0) | scalar),
    margin=mostly(st.floats(0, 0.5), st.floats(-1, 2) | scalar),
    d_max=mostly(st.none() | st.floats(0.1, 20), st.floats(-1, 0.1) | scalar),
    bounds=mostly(st.none() | st.floats(0.5, 10.0).map(lambda w: ("box", w)), sets()),
    tries=mostly(st.integers(1, 50), st.integers(-2, 0) | scalar),
)
def test_reach_avoid_task(
    dim: int,
    seeds: tuple[int, int, int],
    garbage_set: Any,
    horizon: Any,
    margin: Any,
    d_max: Any,
    bounds: Any,
    tries: Any,
) -> None:
    # mostly well-formed sets of one dimension (so that other fields get exercised), sometimes
    # a garbage object or a set of another dimension in one of the slots
    made = [_set(np.random.default_rng(s), dim) for s in seeds]
    if garbage_set is not None:
        made[seeds[0] % 3] = garbage_set if seeds[1] % 2 else _set(np.random.default_rng(1), 4)
    initial, target, unsafe = made
    if isinstance(bounds, tuple) and bounds[:1] == ("box",):  # a box of the task's dimension
        bounds = Box(np.full(dim, -bounds[1]), np.full(dim, bounds[1]))
    task = attempt(
        "ReachAvoidTask",
        lambda: ReachAvoidTask(
            initial_set=initial,
            target=target,
            unsafe=unsafe,
            horizon=horizon,
            safety_margin=margin,
            d_max=d_max,
            state_bounds=bounds,
            max_sample_tries=tries,
        ),
    )
    if task is not None:
        attempt(
            "ReachAvoidTask.sample_initial",
            lambda: task.sample_initial(np.random.default_rng(0)),
        )
        attempt("ReachAvoidTask.to_dict", lambda: ReachAvoidTask.from_dict(task.to_dict()))


@FUZZ
@given(
    spec=st.dictionaries(
        st.sampled_from(["initial_set", "target", "unsafe", "horizon", "safety_margin", "x"]),
        garbage,
        max_size=5,
    )
)
def test_reach_avoid_task_from_dict(spec: dict[str, Any]) -> None:
    attempt("ReachAvoidTask.from_dict", lambda: ReachAvoidTask.from_dict(spec))


# --------------------------------------------------------------------------- learner config

_FIELDS = [
    "gamma",
    "epsilon",
    "epsilon1",
    "sigma_tol",
    "lipschitz",
    "length_scale",
    "amplitude",
    "noise_var",
    "budget",
    "novelty_tol",
    "metric",
    "obs_scale",
    "obs_offset",
    "reward_scale",
    "v_max",
]
config_value = st.one_of(
    st.floats(-2, 2), st.integers(-5, 300), weird_float, vector, st.sampled_from(["l1", "l9"])
)


config_dict = st.dictionaries(st.sampled_from([*_FIELDS, "not_a_field"]), config_value, max_size=6)


@FUZZ
@given(spec=config_dict)
def test_dgpq_config(spec: dict[str, Any]) -> None:
    attempt("DGPQConfig.from_dict", lambda: DGPQConfig.from_dict(spec))
    fields_only = {k: v for k, v in spec.items() if k != "not_a_field"}
    attempt("DGPQConfig", lambda: DGPQConfig(**fields_only))


@FUZZ
@given(spec=config_dict)
def test_agent_construction(spec: dict[str, Any]) -> None:
    attempt("SPTDGPQ()", lambda: SPTDGPQ(PITCH_ENV_MADE, seed=0, **spec))


@pytest.fixture(scope="module")
def agent() -> SPTDGPQ:
    return SPTDGPQ(gym.make(PITCH), seed=0).learn(200)


observation = st.one_of(
    arrays,
    hnp.arrays(np.float64, st.sampled_from([(4,), (3, 4), (0, 4), (1, 4)]), elements=finite),
    garbage,
)


@FUZZ
@given(obs=observation, deterministic=st.booleans())
def test_predict(agent: SPTDGPQ, obs: Any, deterministic: bool) -> None:
    out = attempt(
        "SPTDGPQ.predict",
        lambda: agent.predict(obs, deterministic=deterministic),
    )
    if out is not None:
        actions = np.asarray(out[0])
        assert actions.dtype == np.int64
        assert np.all((0 <= actions) & (actions < agent.n_actions))


@FUZZ
@given(
    options=st.none()
    | st.dictionaries(st.sampled_from(["initial_state", "x"]), vector, max_size=2)
    | garbage,
    seed=st.none() | st.integers(0, 2**32),
)
def test_env_reset_options(options: Any, seed: int | None) -> None:
    env = PITCH_ENV
    out = attempt("ReachAvoidEnv.reset", lambda: env.reset(seed=seed, options=options))
    if out is not None:
        obs, _info = out
        assert obs.shape == env.observation_space.shape
        # (a finite float64 start beyond the float32 range gives an inf observation: allowed
        # by the Box(-inf, inf) space, and then rejected by SPTDGPQ.predict)
        attempt("ReachAvoidEnv.step", lambda: env.step(0))


# --------------------------------------------------------------------------- saved files


@pytest.fixture(scope="module")
def checkpoint_bytes(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    d = tmp_path_factory.mktemp("ck")
    SPTDGPQ(gym.make(PITCH), seed=0).learn(150, checkpoint_every=50, checkpoint_path=d / "c.zip")
    return (d / "c.zip").read_bytes()


def _mutate_zip(data: bytes, member: str, edit: Callable[[bytes], bytes]) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            raw = zin.read(name)
            zout.writestr(name, edit(raw) if name == member else raw)
    return out.getvalue()


@FUZZ
@given(
    mode=st.sampled_from(["truncate", "flip", "meta", "arrays", "random"]),
    pos=st.integers(0, 10**6),
    key=st.sampled_from(
        [
            "format",
            "format_version",
            "config",
            "rng_state",
            "stats",
            "checkpoint",
            "scalars",
            "n_actions",
            "obs_scale",
            "env_id",
            "num_timesteps",
        ]
    ),
    value=garbage,
    noise=st.binary(min_size=1, max_size=64),
)
def test_load_corrupted_files(
    tmp_path_factory: pytest.TempPathFactory,
    checkpoint_bytes: bytes,
    mode: str,
    pos: int,
    key: str,
    value: Any,
    noise: bytes,
) -> None:
    data = checkpoint_bytes
    if mode == "truncate":
        data = data[: pos % len(data)]
    elif mode == "flip":
        i = pos % len(data)
        data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :]
    elif mode == "meta":

        def edit(raw: bytes) -> bytes:
            meta = json.loads(raw)
            meta[key] = value
            return json.dumps(meta, default=repr).encode()

        data = _mutate_zip(data, "metadata.json", edit)
    elif mode == "arrays":
        data = _mutate_zip(data, "arrays.npz", lambda raw: raw[: pos % max(len(raw), 1)] + noise)
    else:
        data = noise
    path = tmp_path_factory.mktemp("bad") / "m.zip"
    path.write_bytes(data)
    attempt("SPTDGPQ.load", lambda: SPTDGPQ.load(path))
    attempt("SPTDGPQ.load_checkpoint", lambda: SPTDGPQ.load_checkpoint(path))


# --------------------------------------------------------------------------- experiments, sweeps

experiment_dict = st.dictionaries(
    st.sampled_from(
        [
            "env_id",
            "reward",
            "env_kwargs",
            "learner",
            "seed",
            "steps",
            "eval_episodes",
            "eval_seed",
            "checkpoint_every",
            "log_interval",
            "other",
        ]
    ),
    garbage | st.integers(-3, 10) | st.sampled_from([PITCH, "spt", "phi"]) | config_dict,
    max_size=5,
)


@FUZZ
@given(spec=experiment_dict)
def test_experiment_config(spec: dict[str, Any]) -> None:
    cfg = attempt("ExperimentConfig.from_dict", lambda: ExperimentConfig.from_dict(spec))
    if cfg is not None:
        attempt("ExperimentConfig.validate", cfg.validate)


section = st.dictionaries(
    st.sampled_from(["env", "reward", "learner", "env_kwargs", "samples", "seed", "zzz"]),
    garbage
    | st.lists(st.sampled_from([PITCH, "spt", "phi", 0.5, 1]), max_size=3)
    | st.dictionaries(
        st.sampled_from(["gamma", "lipschitz", "budget", "horizon", "bogus"]),
        garbage
        | st.lists(st.floats(-1, 2) | st.integers(-1, 50), max_size=3)
        | st.fixed_dictionaries(
            {},
            optional={
                "low": st.floats(-1, 2) | garbage,
                "high": st.floats(-1, 2) | garbage,
                "log": st.booleans() | garbage,
                "integer": st.booleans(),
                "choice": st.lists(st.floats(0.1, 1), max_size=3) | garbage,
            },
        ),
        max_size=3,
    ),
    max_size=4,
)
sweep_dict = st.dictionaries(
    st.sampled_from([*_TOP_KEYS, "other"]),
    garbage | st.integers(-3, 20) | st.lists(st.integers(-1, 5), max_size=3) | section,
    max_size=6,
)


@FUZZ
@given(spec=sweep_dict | garbage)
def test_sweep_spec(spec: Any) -> None:
    attempt("parse_spec", lambda: parse_spec(spec, validate=True))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else "inf")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))


# --------------------------------------------------------------------------- CLI

_TRAIN_OPTS = st.lists(
    st.one_of(
        st.tuples(st.just("--env"), st.sampled_from([PITCH, "nope", "", "spt_dgpq/Nope-v0"])),
        st.tuples(st.just("--seed"), st.sampled_from(["0", "-1", "x", "1.5"])),
        st.tuples(st.just("--reward"), st.sampled_from(["spt", "phi", "bad"])),
        st.tuples(
            st.just("--set"),
            st.sampled_from(
                [
                    "gamma=0.9",
                    "gamma=2",
                    "gamma=nan",
                    "budget=0",
                    "x=1",
                    "metric=l9",
                    "=",
                    "a",
                    "obs_scale=[1,2]",
                    "length_scale=[0.1,-1]",
                    "lipschitz=inf",
                ]
            ),
        ),
        st.tuples(
            st.just("--env-kwargs"),
            st.sampled_from(
                [
                    '{"horizon": 0}',
                    "[1]",
                    "{",
                    '{"reward": 1}',
                    '{"warp": 1}',
                    '{"horizon": 5}',
                    '{"actions": []}',
                    '{"target_radius": -1}',
                ]
            ),
        ),
        st.tuples(st.just("--log-interval"), st.sampled_from(["0", "1", "x"])),
        st.tuples(st.just("--checkpoint-every"), st.sampled_from(["0", "2", "x", "-3"])),
    ),
    max_size=4,
)


@fuzz(0.25)  # each example runs a command (some train): the slowest test of the module
@given(
    command=st.sampled_from(["train", "evaluate", "bound", "sweep", "resume"]),
    opts=_TRAIN_OPTS,
    numbers=st.lists(
        st.sampled_from(["0", "-1", "0.95", "1", "nan", "inf", "x", "1e309"]),
        min_size=4,
        max_size=4,
    ),
    blob=garbage | sweep_dict,
)
def test_cli(
    tmp_path_factory: pytest.TempPathFactory,
    command: str,
    opts: list[tuple[str, str]],
    numbers: list[str],
    blob: Any,
) -> None:
    d = tmp_path_factory.mktemp("cli")
    flat = [x for pair in opts for x in pair]
    if command == "train":
        # a fuzzed --env or --task comes later and wins
        args = ["train", "--env", "spt_dgpq/DCMotor-v0", *flat, "--steps", "5"]
        args += ["--out", str(d / "run")]
    elif command == "resume":
        (d / "run").mkdir()
        (d / "run" / "config.json").write_text(json.dumps(blob, default=repr))
        args = ["train", "--resume", str(d / "run")]
    elif command == "evaluate":
        (d / "run").mkdir()
        (d / "run" / "config.json").write_text(json.dumps(blob, default=repr))
        (d / "run" / "model.zip").write_bytes(b"PK\x03\x04junk")
        args = ["evaluate", str(d / "run"), "--episodes", numbers[0]]
    elif command == "bound":
        args = ["bound", "--eps", numbers[0], "--gamma", numbers[1], "-T", numbers[2]]
        args += ["--d-max", numbers[3], "--r-max", numbers[0]]
    else:
        spec = d / "spec.toml"
        body = dict(blob) if isinstance(blob, dict) else {"name": blob}
        for key, small in (("steps", 5), ("eval_episodes", 1), ("seeds", [0])):
            body.setdefault(key, small)  # keep the valid specs' runs tiny
        lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in body.items()]
        spec.write_text("\n".join(lines) + "\n")
        args = ["sweep", str(spec), "--out", str(d / "out"), "-j", "1", "--max-retries", "0"]
    TRIED[f"cli {command}"] += 1
    res = CliRunner().invoke(main, args)
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception
    assert res.exit_code in (0, 1, 2), (args, res.output)
    assert "Traceback" not in res.output
    if res.exit_code:
        REJECTED[f"cli {command}"] += 1
        assert "error:" in res.output or "Error:" in res.output, res.output


# --------------------------------------------------------------------------- env inputs (issue 13)

action_value = st.one_of(
    st.integers(-3, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.none(),
    st.text(max_size=2),
    st.lists(st.integers(0, 2), max_size=2),
    hnp.arrays(
        st.sampled_from([np.int64, np.int8, np.uint16, np.float64, np.bool_, np.complex64]),
        st.sampled_from([(), (1,), (2,)]),
    ),
    st.sampled_from([np.int64(1), np.int32(2), np.float32(1.0), 1 + 0j, np.bool_(True)]),
)


@FUZZ
@given(actions=st.lists(action_value, min_size=1, max_size=6), seed=st.integers(0, 2**16))
def test_env_step_inputs(actions: list[Any], seed: int) -> None:
    env = PITCH_ENV
    env.reset(seed=seed)
    for a in actions:
        out = attempt("ReachAvoidEnv.step(action)", lambda a=a: env.step(a))
        if out is None:
            assert not env.action_space.contains(a) if _hashable_scalar(a) else True
            continue
        assert env.action_space.contains(a)  # accepted exactly what Gymnasium accepts
        obs, _r, term, trunc, _info = out
        assert obs.shape == (4,) and np.all(np.isfinite(obs))
        if term or trunc:
            env.reset(seed=seed)


def _hashable_scalar(a: Any) -> bool:
    """Whether ``Discrete.contains`` can judge ``a`` without raising (it may, for odd types)."""
    try:
        PITCH_ENV.action_space.contains(a)
    except Exception:  # what Gymnasium does with odd input is not ours to test
        return False
    return True


_MAKE_KEYS = [
    "dt",
    "horizon",
    "actions",
    "initial_low",
    "target_center",
    "target_radius",
    "unsafe_radius",
    "safety_margin",
    "state_bounds",
    "motor",
    "reward",
    "reward_kwargs",
    "terminate_on_target",
    "variant",
    "initial_theta",
    "g",
    "bad_kwarg",
]
make_value = st.one_of(
    garbage,
    st.integers(-2, 50),
    st.floats(-2, 2),
    st.lists(st.floats(-2, 2), max_size=4),
    st.dictionaries(
        st.sampled_from(["J", "b", "gamma", "r_max", "bad", "name"]), garbage, max_size=2
    ),
    st.sampled_from(["spt", "phi", "distance", "paper", "feasible"]),
)


@FUZZ
@given(
    env_id=st.sampled_from([PITCH, "spt_dgpq/DCMotor-v0", "spt_dgpq/InvertedPendulum-v0"]),
    kwargs=st.dictionaries(st.sampled_from(_MAKE_KEYS), make_value, max_size=3),
)
def test_gym_make_kwargs(env_id: str, kwargs: dict[str, Any]) -> None:
    env = attempt("gymnasium.make(id, **kwargs)", lambda: gym.make(env_id, **kwargs))
    if env is not None:
        attempt("ReachAvoidEnv.reset (made)", lambda: env.reset(seed=0))
        env.close()


class _Returns:
    """A user dynamics (2-D state) whose ``step`` returns a fixed object."""

    state_dim, control_dim, dt = 2, 1, 0.1

    def __init__(self, out: Any) -> None:
        self.out = out

    def step(self, x: Any, u: Any) -> Any:
        return self.out

    def step_batch(self, xs: Any, u: Any) -> Any:
        return xs


_TASK_2D = ReachAvoidTask(
    Box([-1.0, -1.0], [1.0, 1.0]), Ball([1.5, 0.0], 0.3), Ball([0.0, 1.5], 0.1), 20
)


@FUZZ
@given(out=st.one_of(garbage, arrays, vector, hnp.arrays(np.float64, (2,), elements=None)))
def test_user_dynamics_outputs(out: Any) -> None:

    env = ReachAvoidEnv(_Returns(out), _TASK_2D, [-1.0, 1.0])  # type: ignore[arg-type]
    env.reset(seed=0)
    res = attempt("ReachAvoidEnv.step(user dynamics)", lambda: env.step(0))
    if res is not None:
        assert res[0].shape == (3,) and np.all(np.isfinite(res[0]))


# --------------------------------------------------------------------------- checkpoint identity


@pytest.fixture(scope="module")
def pipeline_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ExperimentConfig]:

    cfg = ExperimentConfig(env_id=PITCH, steps=150, checkpoint_every=50, log_interval=50)
    d = tmp_path_factory.mktemp("pipe") / "run"
    run_experiment(cfg, d, evaluate_policy=False)
    env, reference = cfg.build()  # the run's env and an untrained agent: the identity reference
    reference.experiment = cfg.to_dict()
    REFERENCE[:] = [env, reference]
    return d, cfg


REFERENCE: list[Any] = []


identity_key = st.sampled_from(
    ["run_id", "seed", "config", "experiment", "env", "env_id", "env_kwargs", "resolved", "zzz"]
)


@fuzz(0.4)
@given(
    key=identity_key,
    value=garbage | st.text(max_size=8) | st.integers(-2, 10),
    where=st.sampled_from(["identity", "top", "drop"]),
)
def test_checkpoint_identity(
    tmp_path_factory: pytest.TempPathFactory,
    pipeline_run: tuple[Path, ExperimentConfig],
    key: str,
    value: Any,
    where: str,
) -> None:
    run, _cfg = pipeline_run

    def edit(raw: bytes) -> bytes:
        meta = json.loads(raw)
        if where == "identity":
            meta["identity"][key] = value
        elif where == "top":
            meta[key] = value
        else:
            meta["identity"].pop(key, None)
        return json.dumps(meta, default=repr).encode()

    path = tmp_path_factory.mktemp("ident") / "checkpoint.zip"
    path.write_bytes(_mutate_zip((run / "checkpoint.zip").read_bytes(), "metadata.json", edit))
    env, reference = REFERENCE
    run_id = json.loads((run / "config.json").read_text())["run_id"]
    loaded = attempt(
        "SPTDGPQ.load_checkpoint (identity)", lambda: SPTDGPQ.load_checkpoint(path, env)
    )
    if loaded is not None:
        attempt("check_run_identity", lambda: check_run_identity(loaded, reference, run_id, path))
    attempt("SPTDGPQ.load (identity, no env)", lambda: SPTDGPQ.load(path))


# --------------------------------------------------------------------------- run-directory files

record_key = st.sampled_from(
    ["experiment", "seed", "env_id", "steps", "reward", "env_kwargs", "overrides", "config_hash",
     "run_id", "log_interval", "checkpoint_every"]
)  # fmt: skip
experiment_key = st.sampled_from(
    ["seed", "env_id", "steps", "learner", "env_kwargs", "eval_seed", "algo", "zzz"]
)


@FUZZ
@given(
    key=record_key,
    sub=experiment_key,
    value=garbage | st.integers(-3, 10**6) | st.sampled_from([math.nan, "abc", "mod:Env"]),
    other=st.sampled_from(["metrics.json", "progress.csv", "model.zip", "checkpoint.zip", "none"]),
    blob=st.binary(max_size=40) | st.text(max_size=20).map(str.encode),
)
def test_run_dir_files(
    tmp_path_factory: pytest.TempPathFactory,
    pipeline_run: tuple[Path, ExperimentConfig],
    key: str,
    sub: str,
    value: Any,
    other: str,
    blob: bytes,
) -> None:

    run, cfg = pipeline_run
    record = json.loads((run / "config.json").read_text())
    if key == "experiment":
        record["experiment"][sub] = value
    else:
        record[key] = value
    d = tmp_path_factory.mktemp("rundir")
    (d / MARKER_FILE).write_text("spt-dgpq\n")
    (d / "config.json").write_text(json.dumps(record, default=repr))
    if other != "none":
        (d / other).write_bytes(blob)
    stored = attempt("read_run_config", lambda: read_run_config(d))
    if stored is not None:
        attempt("config_from_record", lambda: config_from_record(stored))
    attempt("is_finished", lambda: is_finished(d, cfg))
    attempt("check_same_experiment", lambda: check_same_experiment(d, cfg))


# --------------------------------------------------------------------------- save paths, bounds


@pytest.fixture(scope="module")
def small_agent() -> SPTDGPQ:
    return SPTDGPQ(gym.make(PITCH), seed=0).learn(30)


@fuzz(0.5)
@given(
    name=st.sampled_from(["m", "m.zip", "dir", "dir.zip", "file/m", "link.zip", "", ".", "a/b/c"])
)
def test_save_paths(
    tmp_path_factory: pytest.TempPathFactory, small_agent: SPTDGPQ, name: str
) -> None:
    d = tmp_path_factory.mktemp("save")
    (d / "dir").mkdir()
    (d / "dir.zip").mkdir()
    (d / "file").write_text("a file")
    (d / "target").write_text("precious")
    (d / "link.zip").symlink_to(d / "target")
    attempt("SPTDGPQ.save(path)", lambda: small_agent.save(d / name))
    assert (d / "target").read_text() == "precious"


bound_number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 10**6),
    st.sampled_from([0.95, 0.999999, 1.0, 1e-300, 1e308]),
    garbage,
)


@FUZZ
@given(
    eps=mostly(st.floats(0.0, 1.0), bound_number),
    gamma=mostly(st.floats(0.5, 0.99999), bound_number),
    horizon=mostly(st.integers(1, 10**6), bound_number),
    d_max=mostly(st.floats(0.1, 100.0), bound_number),
    r_max=mostly(st.floats(1.0, 1e300), bound_number),
)
@example(eps=0.0, gamma=0.5, horizon=1, d_max=5e-324, r_max=0.0)  # a subnormal bound
def test_bounds(eps: Any, gamma: Any, horizon: Any, d_max: Any, r_max: Any) -> None:
    got = {}
    for name, call in (
        ("r_max_lower_bound", lambda: bounds.r_max_lower_bound(d_max, gamma, horizon)),
        ("log10_r_max_lower_bound", lambda: bounds.log10_r_max_lower_bound(d_max, gamma, horizon)),
        ("eps_rec_report", lambda: bounds.eps_rec_report(eps, gamma, horizon, d_max, r_max)),
    ):
        out = attempt(f"bounds.{name}", call)
        value = getattr(out, "eps_rec", out)
        if value is not None:
            assert not math.isnan(value), (name, eps, gamma, horizon, d_max, r_max)
            got[name] = value
    lower, log10 = got.get("r_max_lower_bound"), got.get("log10_r_max_lower_bound")
    if lower is not None and log10 is not None:
        assert math.isfinite(log10)  # the logarithm is always representable
        if sys.float_info.min <= lower < math.inf:
            assert log10 == pytest.approx(math.log10(lower), rel=1e-9, abs=1e-9)
        elif 0.0 < lower < sys.float_info.min:
            # a subnormal bound keeps only a few significant bits: compare in absolute ulps
            assert abs(10.0**log10 - lower) <= 4 * math.ulp(0.0)


# --------------------------------------------------------------------------- task files

_TASK = {
    "name": "fuzz",
    "horizon": 30,
    "actions": [-1.0, 0.0, 1.0],
    "dynamics": {"type": "linear", "A": [[0.0, 1.0], [0.0, -0.2]], "B": [0.0, 1.0], "dt": 0.1},
    "initial_set": {"type": "box", "low": [-2.5, -0.3], "high": [-1.5, 0.3]},
    "target": {"type": "box", "low": [1.5, -0.5], "high": [2.5, 0.5]},
    "unsafe": {"type": "ball", "center": [0.0, 1.0], "radius": 0.5},
}
task_key = st.sampled_from([*_TASK, "safety_margin", "reward", "state_bounds", "d_max", "zzz"])
task_sub = st.sampled_from(["type", "A", "B", "dt", "low", "high", "center", "radius", "code", "q"])
task_value = st.one_of(
    garbage,
    st.integers(-3, 100),
    st.floats(-3, 3),
    st.lists(st.floats(-3, 3), max_size=3),
    st.lists(st.lists(st.floats(-2, 2), max_size=3), max_size=3),
    st.sampled_from(["linear", "pendulum", "box", "ball", "evil_mod.py:Env", "../x.py:F"]),
)


@st.composite
def task_dicts(draw: st.DrawFn) -> dict[str, Any]:
    spec = json.loads(json.dumps(_TASK))
    for _ in range(draw(st.integers(1, 3))):
        key, sub, value = draw(task_key), draw(task_sub), draw(task_value)
        if isinstance(spec.get(key), dict) and draw(st.booleans()):
            spec[key][sub] = value
        elif draw(st.integers(0, 5)) == 0:
            spec.pop(key, None)
        else:
            spec[key] = value
    return spec


@FUZZ
@given(spec=task_dicts())
def test_task_dicts(spec: dict[str, Any]) -> None:

    task = attempt("TaskSpec.from_dict", lambda: TaskSpec.from_dict(spec))
    if task is not None:
        attempt("TaskSpec.make_env", lambda: task.make_env().reset(seed=0))


@fuzz(0.7)
@given(spec=task_dicts())
def test_task_files(tmp_path_factory: pytest.TempPathFactory, spec: dict[str, Any]) -> None:

    path = tmp_path_factory.mktemp("task") / "t.toml"
    scalars = [
        f"{json.dumps(k)} = {_toml_value(v)}" for k, v in spec.items() if not isinstance(v, dict)
    ]
    tables = [
        f"[{json.dumps(k)}]\n"
        + "\n".join(f"{json.dumps(a)} = {_toml_value(b)}" for a, b in v.items())
        for k, v in spec.items()
        if isinstance(v, dict)
    ]
    path.write_text("\n".join(scalars) + "\n" + "\n".join(tables) + "\n")
    attempt("load_task(file)", lambda: load_task(path))
    attempt(
        "gymnasium.make(Task-v0, task=file)", lambda: gym.make("spt_dgpq/Task-v0", task=str(path))
    )
