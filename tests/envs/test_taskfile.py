"""Task files (``spt_dgpq.envs.taskfile``): the format, its errors, the round trip, Task-v0.

* every example file loads, and ``load -> save -> load`` gives an equal spec (and the same
  env behaviour);
* the three benchmark files build envs equal in behaviour to the registered benchmarks
  (same observations, rewards, flags and info on random rollouts);
* each kind of malformed file is a one-line ``ConfigError`` naming the file and the key;
* ``gymnasium.make("spt_dgpq/Task-v0", task=...)`` with a path, a dict or a spec passes
  ``check_env``; its ``spec.kwargs["task"]`` is the task dict;
* the rule for user code: imported only from a task file passed explicitly; a task dict
  with user code builds only when that file is trusted (here or in a parent process);
* ``max_episode_steps`` different from the horizon is refused.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tomllib
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from spt_dgpq import ConfigError
from spt_dgpq.envs import TASK_ENV_ID, TaskEnv, TaskSpec, _taskcode, load_task, make_env, save_task
from spt_dgpq.envs._toml import dumps
from spt_dgpq.envs.taskfile import as_task_spec
from spt_dgpq.oracle import min_reach_times

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "tasks"
TASK_FILES = sorted(EXAMPLES.glob("*.toml"))
BENCHMARK_FILES = {
    "dc_motor.toml": "spt_dgpq/DCMotor-v0",
    "aircraft_pitch.toml": "spt_dgpq/AircraftPitch-v0",
    "inverted_pendulum.toml": "spt_dgpq/InvertedPendulum-v0",
}

GOOD = """
name = "tiny"
horizon = 20
actions = [-1.0, 1.0]

[dynamics]
type = "linear"
A = [[0.0, 1.0], [0.0, 0.0]]
B = [0.0, 1.0]
dt = 0.1

[initial_set]
type = "box"
low = [-1.0, -0.1]
high = [-0.8, 0.1]

[target]
type = "ball"
center = [0.5, 0.0]
radius = 0.3

[unsafe]
type = "ball"
center = [0.0, 2.0]
radius = 0.2
"""


@pytest.fixture(autouse=True)
def _fresh_trust() -> Iterator[None]:
    _taskcode.forget_trusted()
    yield
    _taskcode.forget_trusted()


def write(tmp_path: Path, text: str, name: str = "car.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def rollout(env: gym.Env[Any, Any], seed: int, steps: int = 400) -> list[Any]:
    rng = np.random.default_rng(seed)
    out: list[Any] = []
    obs, info = env.reset(seed=seed)
    out.append((obs.tobytes(), sorted(info.items())))
    for _ in range(steps):
        a = int(rng.integers(env.action_space.n))  # type: ignore[attr-defined]
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.tobytes(), r, term, trunc, sorted(info.items())))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs.tobytes(), sorted(info.items())))
    return out


def same_but_code_ref(a: TaskSpec, b: TaskSpec) -> bool:
    da, db = a.to_dict(False), b.to_dict(False)
    ra, rb = da["dynamics"].pop("code"), db["dynamics"].pop("code")
    assert a.base_dir is not None and b.base_dir is not None
    fa = (a.base_dir / ra.split(":")[0]).resolve()
    fb = (b.base_dir / rb.split(":")[0]).resolve()
    return da == db and fa == fb and ra.split(":")[1] == rb.split(":")[1]


def quiet_check_env(env: gym.Env[Any, Any]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)


# --------------------------------------------------------------------------- valid files


@pytest.mark.parametrize("path", TASK_FILES, ids=lambda p: p.name)
def test_examples_load_and_round_trip(path: Path, tmp_path: Path) -> None:
    spec = load_task(path)
    again = tmp_path / path.name
    save_task(spec, again)
    back = load_task(again)
    if spec.uses_code:  # saved elsewhere, the code path is rewritten relative to the new file
        assert same_but_code_ref(back, spec)
        save_task(spec, path.parent / f".{path.stem}.roundtrip.toml")
        try:
            back = load_task(path.parent / f".{path.stem}.roundtrip.toml")
        finally:
            (path.parent / f".{path.stem}.roundtrip.toml").unlink()
    assert back == spec
    assert back.to_dict(False) == spec.to_dict(False)
    assert TaskSpec.from_dict(spec.to_dict()) == spec
    # the saved text is plain TOML that reads back to the canonical dict
    data = tomllib.loads(again.read_text(encoding="utf-8"))
    assert data["horizon"] == spec.horizon
    assert rollout(spec.make_env(), 3, 150) == rollout(back.make_env(), 3, 150)


def test_at_least_the_required_examples_exist() -> None:
    names = {p.name for p in TASK_FILES}
    assert set(BENCHMARK_FILES) <= names
    assert {"double_integrator.toml", "dubins_car.toml", "two_masses.toml"} <= names
    unions = [p for p in TASK_FILES if '"union"' in p.read_text(encoding="utf-8")]
    assert unions, "one example uses a union set"
    di = load_task(EXAMPLES / "double_integrator.toml")
    assert (di.task.dim, di.horizon, len(di.actions)) == (2, 60, 3)
    assert type(di.task.target).__name__ == "Box" and type(di.task.unsafe).__name__ == "Ball"
    tm = load_task(EXAMPLES / "two_masses.toml")
    assert (tm.task.dim, tm.horizon, len(tm.actions)) == (4, 80, 3)
    assert load_task(EXAMPLES / "dubins_car.toml").uses_code


@pytest.mark.parametrize("name", sorted(BENCHMARK_FILES))
def test_benchmark_files_equal_the_registered_benchmarks(name: str) -> None:
    from_file = gym.make(TASK_ENV_ID, task=str(EXAMPLES / name))
    registered = gym.make(BENCHMARK_FILES[name])
    for seed in range(4):
        assert rollout(from_file, seed) == rollout(registered, seed)
    a, b = from_file.unwrapped, registered.unwrapped
    assert a.reward_fn.to_dict() == b.reward_fn.to_dict()  # type: ignore[attr-defined]
    assert a.reward_fn.r_max == b.reward_fn.r_max  # type: ignore[attr-defined]
    assert a.task.distance_bound == b.task.distance_bound  # type: ignore[attr-defined]


def test_defaults_and_canonical_form(tmp_path: Path) -> None:
    spec = load_task(write(tmp_path, GOOD))
    d = spec.to_dict()
    assert d["safety_margin"] == 0.0 and d["terminate_on_target"] is True
    assert d["state_bounds"] is None and d["d_max"] is None and d["description"] is None
    assert d["reward"]["name"] == "spt" and d["reward"]["gamma"] == 0.95
    assert d["dynamics"]["B"] == [[0.0], [1.0]]  # canonical (d, m)
    assert "source" not in d
    # ints and floats, 1-D and 2-D B, default keys written out: the same task
    text = GOOD.replace("B = [0.0, 1.0]", "B = [[0], [1]]").replace(
        "horizon = 20", "horizon = 20\nsafety_margin = 0"
    )
    assert load_task(write(tmp_path, text, "b.toml")) == spec
    assert (
        load_task(write(tmp_path, text.replace("horizon = 20", "horizon = 21"), "c.toml")) != spec
    )


def test_optional_keys_round_trip(tmp_path: Path) -> None:
    text = (
        GOOD
        + """
[state_bounds]
type = "box"
low = [-3.0, -3.0]
high = [3.0, 3.0]

[reward]
name = "phi"
window = 5
"""
    )
    text = text.replace(
        'name = "tiny"',
        'name = "tiny"\ndescription = "a \\"quoted\\" text"\nd_max = 4.0\n'
        "terminate_on_target = false",
    )
    spec = load_task(write(tmp_path, text))
    assert spec.description == 'a "quoted" text'
    assert spec.task.state_bounds is not None and spec.task.distance_bound == 4.0
    assert spec.reward == {"name": "phi", "window": 5} and not spec.terminate_on_target
    save_task(spec, tmp_path / "again.toml")
    assert load_task(tmp_path / "again.toml") == spec
    env = spec.make_env()
    assert type(env.unwrapped.reward_fn).__name__ == "PhiReward"  # type: ignore[attr-defined]
    assert not env.unwrapped.terminate_on_target  # type: ignore[attr-defined]


def test_state_names_and_units(tmp_path: Path) -> None:
    named = GOOD.replace(
        'name = "tiny"',
        'name = "tiny"\nstate_names = ["position", "velocity"]\nstate_units = ["m", "m/s"]',
    )
    spec = load_task(write(tmp_path, named))
    assert spec.task.state_names == ("position", "velocity")
    assert spec.task.state_units == ("m", "m/s")
    assert spec.to_dict()["state_names"] == ["position", "velocity"]
    env = spec.make_env().unwrapped
    assert env.state_labels == ("position [m]", "velocity [m/s]")  # type: ignore[attr-defined]
    save_task(spec, tmp_path / "again.toml")
    assert load_task(tmp_path / "again.toml") == spec
    assert 'state_names = ["position", "velocity"]' in (tmp_path / "again.toml").read_text()
    # names only; overrides through Task-v0; no names: the canonical form has no such keys
    only = load_task(write(tmp_path, named.replace('state_units = ["m", "m/s"]\n', ""), "o.toml"))
    assert only.task.state_labels == ("position", "velocity") and only.task.state_units is None
    other = gym.make(TASK_ENV_ID, task=spec, state_names=["p", "v"], state_units=None)
    assert other.unwrapped.state_labels == ("p", "v")  # type: ignore[attr-defined]
    plain = load_task(write(tmp_path, GOOD, "plain.toml"))
    assert "state_names" not in plain.to_dict() and "state_units" not in plain.to_dict()
    assert plain.task.state_labels == ("x0", "x1") and plain != spec


def test_task_file_errors_name_the_coordinate(tmp_path: Path) -> None:
    named = GOOD.replace('name = "tiny"', 'name = "tiny"\nstate_names = ["position", "velocity"]')
    bounds = '\n[state_bounds]\ntype = "box"\nlow = [-2.0, -0.05]\nhigh = [2.0, 1.0]\n'
    with pytest.raises(ConfigError, match=r"lies outside them in x1 \(velocity\), so episodes"):
        load_task(write(tmp_path, named + bounds))


def test_union_and_registered_set_types(tmp_path: Path) -> None:
    text = GOOD.replace(
        '[unsafe]\ntype = "ball"\ncenter = [0.0, 2.0]\nradius = 0.2',
        '[unsafe]\ntype = "union"\n[[unsafe.members]]\ntype = "ball"\ncenter = [0.0, 2.0]\n'
        'radius = 0.2\n[[unsafe.members]]\ntype = "box"\nlow = [0.0, -3.0]\nhigh = [0.1, -2.0]',
    )
    spec = load_task(write(tmp_path, text))
    assert type(spec.task.unsafe).__name__ == "Union"
    save_task(spec, tmp_path / "u.toml")
    assert load_task(tmp_path / "u.toml") == spec


def test_toml_writer_round_trips_plain_data() -> None:
    data = {
        "a": 1,
        "b": -0.1,
        "c": 1e-300,
        "s": 'we"ird\\ \n text é',
        "t": True,
        "l": [[1.0, 2.5], [3.0, 4.0]],
        "sec": {"x": [1, 2], "inner": {"k": "v", "n": 0.30000000000000004}, "m": [{"a": 1}]},
        "e": {},
    }
    assert tomllib.loads(dumps(data)) == data
    with pytest.raises(ConfigError, match=r"^x: must be finite"):
        dumps({"x": float("nan")})


# --------------------------------------------------------------------------- malformed files

BAD_CASES: list[tuple[str, Callable[[str], str], str]] = [
    ("unknown top key", lambda t: "horizn = 3\n" + t, "horizn: unknown key"),
    ("missing horizon", lambda t: t.replace("horizon = 20\n", ""), "horizon: missing"),
    ("missing target", lambda t: t.replace("[target]", "[target_set]"), "target_set: unknown key"),
    ("missing actions", lambda t: t.replace("actions = [-1.0, 1.0]\n", ""), "actions: missing"),
    ("bad horizon", lambda t: t.replace("horizon = 20", "horizon = 0"), "horizon: must be"),
    ("float horizon", lambda t: t.replace("horizon = 20", "horizon = 2.5"), "horizon: must be"),
    (
        "negative margin",
        lambda t: t.replace("horizon = 20", "horizon = 20\nsafety_margin = -1"),
        "safety_margin: must be >= 0",
    ),
    ("name type", lambda t: t.replace('name = "tiny"', "name = 3"), "name: must be a string"),
    (
        "state names length",
        lambda t: t.replace('name = "tiny"', 'name = "tiny"\nstate_names = ["p"]'),
        r"state_names: expected 2 entries, one per state coordinate \(got 1\); the state has "
        "dimension 2$",
    ),
    (
        "state names type",
        lambda t: t.replace('name = "tiny"', 'name = "tiny"\nstate_names = "p, v"'),
        r"state_names: expected a list of 2 strings",
    ),
    (
        "state name not a string",
        lambda t: t.replace('name = "tiny"', 'name = "tiny"\nstate_names = ["p", 1.5]'),
        r"state_names\[1\]: must be a string \(got float 1.5\)$",
    ),
    (
        "state names twice",
        lambda t: t.replace('name = "tiny"', 'name = "tiny"\nstate_names = ["p", "p"]'),
        r"state_names: 'p' is given twice \(entries 0 and 1\)",
    ),
    (
        "state name empty",
        lambda t: t.replace('name = "tiny"', 'name = "tiny"\nstate_names = ["p", ""]'),
        r"state_names\[1\]: must be a non-empty string",
    ),
    (
        "state name too long",
        lambda t: t.replace('name = "tiny"', f'name = "tiny"\nstate_names = ["p", "{"v" * 50}"]'),
        r"state_names\[1\]: 50 characters, more than the limit of 40; shorten it$",
    ),
    (
        "state units alone",
        lambda t: t.replace('name = "tiny"', 'name = "tiny"\nstate_units = ["m", "m/s"]'),
        r"state_units: needs state_names too",
    ),
    (
        "state units length",
        lambda t: t.replace(
            'name = "tiny"', 'name = "tiny"\nstate_names = ["p", "v"]\nstate_units = ["m"]'
        ),
        r"state_units: expected 2 entries",
    ),
    (
        "A not square",
        lambda t: t.replace(
            "A = [[0.0, 1.0], [0.0, 0.0]]", "A = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"
        ),
        r"dynamics.A: must be a square matrix \(got shape \(2, 3\)\)",
    ),
    (
        "A ragged",
        lambda t: t.replace("A = [[0.0, 1.0], [0.0, 0.0]]", "A = [[0.0, 1.0], [0.0]]"),
        "dynamics.A: must be an array of numbers",
    ),
    (
        "A text",
        lambda t: t.replace("A = [[0.0, 1.0], [0.0, 0.0]]", 'A = "eye"'),
        "dynamics.A: must be",
    ),
    (
        "B rows",
        lambda t: t.replace("B = [0.0, 1.0]", "B = [0.0, 1.0, 2.0]"),
        r"dynamics.B: must have shape \(2, m\)",
    ),
    ("dt negative", lambda t: t.replace("dt = 0.1", "dt = -0.1"), "dynamics.dt: must be > 0"),
    ("dt missing", lambda t: t.replace("dt = 0.1\n", ""), "dynamics.dt: missing"),
    ("dynamics key", lambda t: t.replace("dt = 0.1", "dt = 0.1\nC = 1"), "dynamics.C: unknown key"),
    (
        "dynamics type",
        lambda t: t.replace('type = "linear"', 'type = "quadratic"'),
        "dynamics.type: unknown model 'quadratic'",
    ),
    (
        "dynamics both",
        lambda t: t.replace('type = "linear"', 'type = "linear"\ncode = "x.py:X"'),
        "dynamics: give either type",
    ),
    (
        "pendulum arg",
        lambda t: t.replace(
            'type = "linear"\nA = [[0.0, 1.0], [0.0, 0.0]]\nB = [0.0, 1.0]\ndt = 0.1',
            'type = "pendulum"\nmass = 2.0',
        ),
        "dynamics.mass: unknown argument",
    ),
    (
        "set type",
        lambda t: t.replace('[target]\ntype = "ball"', '[target]\ntype = "blob"'),
        "target.type: unknown set type 'blob'",
    ),
    (
        "set no type",
        lambda t: t.replace('[target]\ntype = "ball"\n', "[target]\n"),
        "target.type: missing",
    ),
    (
        "set key",
        lambda t: t.replace("radius = 0.3", "radius = 0.3\nradiu = 1"),
        "target.radiu: unknown argument",
    ),
    ("set missing field", lambda t: t.replace("radius = 0.3\n", ""), "target.radius: missing"),
    (
        "set bad radius",
        lambda t: t.replace("radius = 0.3", "radius = -1"),
        "target.radius: must be > 0",
    ),
    (
        "set low > high",
        lambda t: t.replace("high = [-0.8, 0.1]", "high = [-1.2, 0.1]"),
        "initial_set.low: low",
    ),
    (
        "set dimension",
        lambda t: t.replace("center = [0.5, 0.0]", "center = [0.5, 0.0, 0.0]"),
        "target: dimension 3 differs from the dynamics' state dimension 2",
    ),
    (
        "set not a table",
        lambda t: (
            "unsafe = 3\n"
            + t.replace('[unsafe]\ntype = "ball"\ncenter = [0.0, 2.0]\nradius = 0.2', "")
        ),
        "unsafe: must be a table",
    ),
    (
        "union empty",
        lambda t: t.replace(
            '[unsafe]\ntype = "ball"\ncenter = [0.0, 2.0]\nradius = 0.2',
            '[unsafe]\ntype = "union"\nmembers = []',
        ),
        "unsafe.members: must be a non-empty list",
    ),
    (
        "union member",
        lambda t: t.replace(
            '[unsafe]\ntype = "ball"\ncenter = [0.0, 2.0]\nradius = 0.2',
            '[unsafe]\ntype = "union"\n[[unsafe.members]]\ntype = "ball"\n'
            "center = [0.0, 2.0]\nradius = 0.0",
        ),
        r"unsafe.members\[0\].radius: must be > 0",
    ),
    (
        "actions width",
        lambda t: t.replace("actions = [-1.0, 1.0]", "actions = [[-1.0, 1.0], [1.0, 1.0]]"),
        "actions: each action needs 1 control value",
    ),
    (
        "actions dup",
        lambda t: t.replace("actions = [-1.0, 1.0]", "actions = [1.0, 1.0]"),
        "actions: contains duplicates",
    ),
    (
        "actions text",
        lambda t: t.replace("actions = [-1.0, 1.0]", 'actions = ["left", "right"]'),
        "actions: must be an array of numbers",
    ),
    ("reward name", lambda t: t + '\n[reward]\nname = "fast"\n', "reward: unknown reward 'fast'"),
    (
        "reward arg",
        lambda t: t + '\n[reward]\nname = "spt"\ngama = 0.9\n',
        "reward.gama: unknown argument",
    ),
    (
        "reward value",
        lambda t: t + '\n[reward]\nname = "spt"\ngamma = 1.5\n',
        "reward.gamma: must be in",
    ),
    (
        "target in unsafe",
        lambda t: t.replace(
            "center = [0.0, 2.0]\nradius = 0.2", "center = [0.5, 0.0]\nradius = 0.9"
        ),
        "target: lies entirely inside the unsafe set",
    ),
    (
        "start in target",
        lambda t: t.replace(
            "center = [0.5, 0.0]\nradius = 0.3", "center = [-0.9, 0.0]\nradius = 0.9"
        ),
        "initial_set: lies inside the target",
    ),
    (
        "terminate type",
        lambda t: t.replace("horizon = 20", "horizon = 20\nterminate_on_target = 1"),
        "terminate_on_target: must be true or false",
    ),
    (
        "code ref",
        lambda t: t.replace(
            'type = "linear"\nA = [[0.0, 1.0], [0.0, 0.0]]\nB = [0.0, 1.0]\ndt = 0.1',
            'code = "nothing"',
        ),
        "dynamics.code: must be 'file.py:attr'",
    ),
    (
        "code file",
        lambda t: t.replace(
            'type = "linear"\nA = [[0.0, 1.0], [0.0, 0.0]]\nB = [0.0, 1.0]\ndt = 0.1',
            'code = "missing.py:Car"',
        ),
        "dynamics.code: no file",
    ),
    ("syntax", lambda t: t + "\n[[[\n", "invalid TOML"),
]


@pytest.mark.parametrize("case", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_malformed_files_give_one_line_errors(case: tuple[str, Any, str], tmp_path: Path) -> None:
    _, edit, expected = case
    path = write(tmp_path, edit(GOOD))
    with pytest.raises(ConfigError) as info:
        load_task(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: "), msg
    assert __import__("re").search(expected, msg), msg


def test_missing_file_and_bad_task_argument(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"no such task file"):
        load_task(tmp_path / "none.toml")
    with pytest.raises(ConfigError, match=r"^task: pass a task file path"):
        as_task_spec(3)
    with pytest.raises(ConfigError, match=r"^task: spt_dgpq/Task-v0 needs a task"):
        gym.make(TASK_ENV_ID)


# --------------------------------------------------------------------------- Task-v0


def test_task_v0_from_path_dict_and_spec_pass_check_env(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD)
    spec = load_task(path)
    for task in (str(path), path, spec.to_dict(), spec):
        env = gym.make(TASK_ENV_ID, task=task)
        inner = env.unwrapped
        assert isinstance(inner, TaskEnv)
        assert env.spec is not None and env.spec.kwargs["task"] == spec.to_dict()
        quiet_check_env(env.unwrapped)
        env.close()
    # the factory accepts it (a ReachAvoidEnv subclass), with the reward chosen by name
    env = make_env(TASK_ENV_ID, "distance", spec.env_kwargs())
    assert type(env.unwrapped.reward_fn).__name__ == "DistanceReward"  # type: ignore[attr-defined]


def test_task_v0_overrides_and_reward(tmp_path: Path) -> None:
    spec = load_task(write(tmp_path, GOOD))
    env = gym.make(TASK_ENV_ID, task=spec, horizon=7, actions=[-2.0, 0.0, 2.0])
    inner = env.unwrapped
    assert inner.horizon == 7 and inner.action_space.n == 3  # type: ignore[attr-defined]
    assert env.spec is not None and env.spec.kwargs["horizon"] == 7
    with pytest.raises(ConfigError, match=r"horizn: not a task key"):
        gym.make(TASK_ENV_ID, task=spec, horizn=7)
    env = spec.make_env(reward_kwargs={"gamma": 0.9})
    assert env.unwrapped.reward_fn.gamma == 0.9  # type: ignore[attr-defined]
    env = spec.make_env(reward="phi")
    assert type(env.unwrapped.reward_fn).__name__ == "PhiReward"  # type: ignore[attr-defined]


def test_task_v0_renders_and_vectorises() -> None:
    env = gym.make(TASK_ENV_ID, task=str(EXAMPLES / "planar_gates.toml"), render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] == 3
    sb3 = pytest.importorskip("stable_baselines3.common.env_util")
    vec = sb3.make_vec_env(
        TASK_ENV_ID, n_envs=2, env_kwargs={"task": str(EXAMPLES / "dc_motor.toml")}
    )
    assert vec.reset().shape == (2, 4)


def test_max_episode_steps_must_match_the_horizon(tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match=r"^max_episode_steps: 50 differs from the task horizon T = 100"
    ):
        gym.make("spt_dgpq/DCMotor-v0", max_episode_steps=50)
    with pytest.raises(ConfigError, match=r"^max_episode_steps: 25 differs .* T = 20"):
        gym.make(TASK_ENV_ID, task=write(tmp_path, GOOD), max_episode_steps=25)
    env = gym.make("spt_dgpq/DCMotor-v0", max_episode_steps=100)  # agrees: accepted
    assert env.spec is not None and env.spec.max_episode_steps == 100
    env = gym.make("spt_dgpq/DCMotor-v0", horizon=50)  # the documented way
    assert env.unwrapped.horizon == 50  # type: ignore[attr-defined]


# --------------------------------------------------------------------------- user code

CAR = '''
import numpy as np

BUILT = []


class Car:
    """1-D car: x' = x + v dt u."""

    def __init__(self, speed=1.0, dt=0.1):
        if speed <= 0:
            raise ValueError(f"speed: must be > 0 (got {speed})")
        self.speed, self._dt = speed, dt
        BUILT.append(self)

    state_dim = 1
    control_dim = 1

    @property
    def dt(self):
        return self._dt

    def step(self, x, u):
        return x + self.speed * self._dt * u

    def step_batch(self, x, u):
        return x + self.speed * self._dt * u

    @property
    def max_step(self):
        return np.array([self.speed * self._dt])
'''

CAR_TASK = """
horizon = 30
actions = [-1.0, 1.0]

[dynamics]
code = "car.py:Car"

[dynamics.kwargs]
speed = 1.0

[initial_set]
type = "box"
low = [-1.0]
high = [-0.5]

[target]
type = "box"
low = [0.5]
high = [1.0]

[unsafe]
type = "box"
low = [-3.0]
high = [-2.5]
"""


@pytest.fixture
def car_task(tmp_path: Path) -> Path:
    (tmp_path / "car.py").write_text(CAR, encoding="utf-8")
    return write(tmp_path, CAR_TASK, "car.toml")


def test_user_code_from_an_explicit_task_file(car_task: Path, tmp_path: Path) -> None:
    spec = load_task(car_task)
    assert spec.uses_code and spec.source is not None
    assert spec.source["sha256"] == _taskcode.file_sha256(car_task)
    env = gym.make(TASK_ENV_ID, task=str(car_task))
    quiet_check_env(env.unwrapped)
    # the spec records the content (with source), and builds again in this process
    d = env.spec.kwargs["task"]  # type: ignore[union-attr]
    assert d["dynamics"] == {"code": "car.py:Car", "kwargs": {"speed": 1.0}}
    assert d["source"]["sha256"] == spec.source["sha256"]
    assert gym.make(TASK_ENV_ID, task=d).unwrapped.horizon == 30  # type: ignore[attr-defined]
    # round trip, also into another folder (the code path is rewritten relative to it)
    other = tmp_path / "sub" / "copy.toml"
    other.parent.mkdir()
    save_task(spec, other)
    assert '"../car.py:Car"' in other.read_text(encoding="utf-8")
    assert same_but_code_ref(load_task(other), spec)
    save_task(spec, tmp_path / "same.toml")
    assert load_task(tmp_path / "same.toml") == spec


def test_user_code_is_never_imported_from_a_dict_alone(car_task: Path) -> None:
    d = load_task(car_task).to_dict()
    _taskcode.forget_trusted()  # a new process that only has the dict (config.json, model.zip)
    marker = [m for m in sys.modules if m.startswith("_spt_dgpq_user_car")]
    for m in marker:
        del sys.modules[m]
    with pytest.raises(
        ConfigError, match=r"^task: dynamics.code: 'car.py:Car' is user code"
    ) as info:
        gym.make(TASK_ENV_ID, task=d)
    assert str(car_task.resolve()) in str(info.value)
    assert not [m for m in sys.modules if m.startswith("_spt_dgpq_user_car")]
    without_source = {k: v for k, v in d.items() if k != "source"}
    with pytest.raises(ConfigError, match=r"is user code"):
        TaskSpec.from_dict(without_source)
    # files named inside other files (sweep specs) need the file passed explicitly
    with pytest.raises(ConfigError, match=r"pass --task"):
        load_task(car_task, allow_code=False)
    load_task(car_task)
    assert load_task(car_task, allow_code=False).uses_code


def test_user_code_edits_are_detected(car_task: Path) -> None:
    d = load_task(car_task).to_dict()
    (car_task.parent / "car.py").write_text(CAR + "\n# edited\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"dynamics.code: car.py changed since"):
        TaskSpec.from_dict(d)


def test_user_code_errors_are_one_line(car_task: Path) -> None:
    text = car_task.read_text(encoding="utf-8")
    car_task.write_text(text.replace("speed = 1.0", "speed = -1.0"), encoding="utf-8")
    with pytest.raises(
        ConfigError, match=r"car.toml: dynamics: car.py:Car raised ValueError: speed: must be > 0"
    ):
        load_task(car_task)
    car_task.write_text(text.replace("speed = 1.0", "sped = 1.0"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"car.toml: dynamics.kwargs.sped: unknown argument"):
        load_task(car_task)
    car_task.write_text(text.replace("car.py:Car", "car.py:Nope"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"dynamics.code: .*has no attribute 'Nope'"):
        load_task(car_task)
    car_task.write_text(text.replace("car.py:Car", "car.py:BUILT"), encoding="utf-8")
    with pytest.raises(
        ConfigError, match=r"dynamics.code: car.py:BUILT is not a class or a function"
    ):
        load_task(car_task)


def test_user_code_from_an_importable_module(tmp_path: Path) -> None:
    text = (EXAMPLES / "inverted_pendulum.toml").read_text(encoding="utf-8")
    text = text.replace('type = "pendulum"', 'code = "spt_dgpq.envs.dynamics:PendulumDynamics"')
    text = text.replace("g = 10.0\ndt = 0.05\nmax_speed = 8.0", "[dynamics.kwargs]\ng = 10.0")
    spec = load_task(write(tmp_path, text, "pend.toml"))
    assert spec.uses_code and spec.source is not None and spec.source["code_sha256"]
    builtin = gym.make("spt_dgpq/InvertedPendulum-v0")
    assert rollout(spec.make_env(), 1, 60) == rollout(builtin, 1, 60)
    bad = write(tmp_path, text.replace("spt_dgpq.envs.dynamics", "no_such_module_xyz"), "b.toml")
    with pytest.raises(ConfigError, match=r"dynamics.code: cannot import module 'no_such"):
        load_task(bad)


def test_user_dynamics_reach_spawn_workers(car_task: Path) -> None:
    env = load_task(car_task).make_env()
    starts = np.array([[-1.0], [-0.75], [-0.5]])
    here = min_reach_times(env, starts)
    there = min_reach_times(env, starts, jobs=2)  # spawn workers rebuild Car from the file
    assert [r.steps for r in here] == [r.steps for r in there]
    assert all(r.proved and r.steps is not None for r in there)
    clone = pickle.loads(pickle.dumps(env.unwrapped.dynamics))  # type: ignore[attr-defined]
    assert clone.speed == 1.0


def test_trust_is_inherited_by_child_processes(car_task: Path) -> None:
    d = load_task(car_task).to_dict()
    code = (
        "import json, sys, gymnasium as gym, spt_dgpq\n"
        "env = gym.make('spt_dgpq/Task-v0', task=json.loads(sys.argv[1]))\n"
        "print(env.unwrapped.horizon)\n"
    )
    import json

    env = dict(os.environ)
    ok = subprocess.run(
        [sys.executable, "-c", code, json.dumps(d)], env=env, capture_output=True, text=True
    )
    assert ok.returncode == 0 and ok.stdout.strip() == "30", ok.stderr
    env.pop(_taskcode.TRUST_ENV)
    refused = subprocess.run(
        [sys.executable, "-c", code, json.dumps(d)], env=env, capture_output=True, text=True
    )
    assert refused.returncode != 0 and "is user code" in refused.stderr
