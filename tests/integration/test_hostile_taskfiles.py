"""Hostile task files that were silently accepted or gave a traceback are one clear line.

Each case is one found by trying task files as a hostile user would:

* strings and booleans where numbers belong (``radius = "0.5"``, ``actions = [true, false]``)
  were converted, while ``dt = "0.1"`` was refused: numbers are TOML integers or floats;
* a flat ``actions = [1.0, 0.0]`` for a two-input plant was one action (``Discrete(1)``);
* ``dt = 1e300`` (every episode ended at step 1) and ``state_bounds`` that exclude the initial
  set were accepted;
* a union nested 200 levels deep was a ``RecursionError``;
* an initial box at ``1e308`` gave ``"d_max: must be finite"`` without the file or the key;
* a task file over the size limit gave an error without the path;
* a horizon whose Eq. 8 ``r_max`` overflows (``T >= ~13,750`` at ``gamma = 0.95``) was
  accepted, and training then failed to save.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import pytest

from spt_dgpq import ConfigError
from spt_dgpq.bounds import r_max_lower_bound
from spt_dgpq.envs import ReachAvoidEnv, load_task
from spt_dgpq.envs._taskschema import MAX_SET_DEPTH, MAX_TASK_BYTES
from spt_dgpq.envs.dynamics import LinearSystem
from spt_dgpq.tasks import ReachAvoidTask

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "tasks" / "double_integrator.toml"
TEXT = EXAMPLE.read_text()
BALL = '{type = "ball", center = [0.0, 1.0], radius = 0.5}'
# the [unsafe] table of the example, replaced by the test's own
UNSAFE = '[unsafe]                     # between start and target: cross x = 0 fast or go around it\ntype = "ball"\ncenter = [0.0, 1.0]\nradius = 0.5\n'  # noqa: E501


def edit(old: str, new: str) -> Callable[[str], str]:
    def apply(text: str) -> str:
        assert old in text, old
        return text.replace(old, new)

    return apply


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "task.toml"
    path.write_text(text, encoding="utf-8")
    return path


def refused(tmp_path: Path, text: str) -> str:
    """The one-line error of loading ``text``, checked to name the file."""
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_task(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{path}: "), msg
    return msg[len(f"{path}: ") :]


# --------------------------------------------------------------------------- 1. numbers
NUMBER = "must be a number (TOML integers or floats), not "
ARRAY = "must be an array of numbers (TOML integers or floats), but "
TEXT_FIX = "; write the number without quotes"
BOOL_FIX = "; write a number such as 1.0 or 0.0, not true or false"
NOT_NUMBERS = [
    (
        "radius text",
        edit("radius = 0.5", 'radius = "0.5"'),
        f"unsafe.radius: {NUMBER}the string '0.5'{TEXT_FIX}",
    ),
    (
        "radius bool",
        edit("radius = 0.5", "radius = true"),
        f"unsafe.radius: {NUMBER}the boolean true{BOOL_FIX}",
    ),
    (
        "A text",
        edit("A = [[0.0, 1.0], [0.0, -0.2]]", 'A = [["0.0", "1.0"], [0.0, -0.2]]'),
        f"dynamics.A: {ARRAY}dynamics.A[0][0] is the string '0.0'{TEXT_FIX}",
    ),
    (
        "A bool",
        edit("A = [[0.0, 1.0], [0.0, -0.2]]", "A = [[false, true], [false, false]]"),
        f"dynamics.A: {ARRAY}dynamics.A[0][0] is the boolean false{BOOL_FIX}",
    ),
    (
        "B text",
        edit("B = [0.0, 1.0]", 'B = ["0.0", "1.0"]'),
        f"dynamics.B: {ARRAY}dynamics.B[0] is the string '0.0'{TEXT_FIX}",
    ),
    (
        "B bool",
        edit("B = [0.0, 1.0]", "B = [false, true]"),
        f"dynamics.B: {ARRAY}dynamics.B[0] is the boolean false{BOOL_FIX}",
    ),
    (
        "center text",
        edit("center = [0.0, 1.0]", 'center = ["0.0", "1.0"]'),
        f"unsafe.center: {ARRAY}unsafe.center[0] is the string '0.0'{TEXT_FIX}",
    ),
    (
        "low bool",
        edit("low = [-2.5, -0.3]", "low = [-2.5, false]"),
        f"initial_set.low: {ARRAY}initial_set.low[1] is the boolean false{BOOL_FIX}",
    ),
    (
        "actions text",
        edit("actions = [-1.0, 0.0, 1.0]", 'actions = ["1", "0"]'),
        f"actions: {ARRAY}actions[0] is the string '1'{TEXT_FIX}",
    ),
    (
        "actions bool",
        edit("actions = [-1.0, 0.0, 1.0]", "actions = [true, false]"),
        f"actions: {ARRAY}actions[0] is the boolean true{BOOL_FIX}",
    ),
    (
        "reward weight bool",
        lambda t: t + '\n[reward]\nname = "distance"\nw_target = true\n',
        f"reward.w_target: {NUMBER}the boolean true{BOOL_FIX}",
    ),
]


@pytest.mark.parametrize("case", NOT_NUMBERS, ids=[c[0] for c in NOT_NUMBERS])
def test_strings_and_booleans_are_never_numbers(
    case: tuple[str, Callable[[str], str], str], tmp_path: Path
) -> None:
    _, change, expected = case
    assert refused(tmp_path, change(TEXT)) == expected


def test_dt_as_text_is_refused_in_the_same_words(tmp_path: Path) -> None:
    msg = refused(tmp_path, TEXT.replace("dt = 0.1", 'dt = "0.1"'))
    assert msg == (
        "dynamics.dt: must be a number (TOML integers or floats), not the string '0.1'; "
        "write the number without quotes"
    )


# --------------------------------------------------------------------------- 2. actions
TWO_INPUTS = TEXT.replace("B = [0.0, 1.0]", "B = [[0.0, 1.0], [1.0, 0.0]]")


def test_a_flat_action_list_for_two_inputs_is_refused(tmp_path: Path) -> None:
    msg = refused(
        tmp_path, TWO_INPUTS.replace("actions = [-1.0, 0.0, 1.0]", "actions = [1.0, 0.0]")
    )
    assert msg == (
        "actions: the plant has 2 inputs, so actions must be a list of 2-element lists, one "
        "per action (got a flat list of 2 numbers); write e.g. actions = [[1.0, 0.0], [-1.0, 0.0]]"
    )
    nested = TWO_INPUTS.replace("actions = [-1.0, 0.0, 1.0]", "actions = [[1.0, 0.0], [0.0, 1.0]]")
    spec = load_task(write(tmp_path, nested))
    assert spec.actions == [[1.0, 0.0], [0.0, 1.0]]
    assert spec.make_env().action_space == gym.spaces.Discrete(2)
    one_input = load_task(write(tmp_path, TEXT))  # a single-input plant keeps its flat list
    assert one_input.actions == [-1.0, 0.0, 1.0]


# --------------------------------------------------------------------------- 3. dt, bounds
def test_a_dt_that_overflows_the_step_is_refused(tmp_path: Path) -> None:
    msg = refused(tmp_path, TEXT.replace("dt = 0.1", "dt = 1e300"))
    assert msg.startswith(
        "dynamics.dt: the zero-order hold of A and B over dt = 1e+300 s is not finite"
    )
    integrator = TEXT.replace("A = [[0.0, 1.0], [0.0, -0.2]]", "A = [[0.0, 0.0], [0.0, 0.0]]")
    msg = refused(tmp_path, integrator.replace("dt = 0.1", "dt = 1e300"))
    assert msg.startswith(
        "dynamics.dt: one step of dt = 1e+300 s from the initial set leaves the float32 range"
    )
    tiny_b = integrator.replace("B = [0.0, 1.0]", "B = [0.0, 1e-300]")
    msg = refused(tmp_path, tiny_b.replace("dt = 0.1", "dt = 1e307"))
    assert msg == (
        "dynamics.dt: dt = 1e+307 s times horizon = 60 steps is not a finite episode length; "
        "pass a finite dt > 0 such as 0.1"
    )
    with pytest.raises(ConfigError, match=r"^dt: the zero-order hold"):
        LinearSystem([[0.0, 1.0], [0.0, -0.2]], [0.0, 1.0], 1e300)


@pytest.mark.parametrize(
    ("low", "high"),
    [([10.0, 10.0], [11.0, 11.0]), ([-2.0, -1.0], [3.0, 1.0])],
    ids=["excluded", "partly"],
)
def test_state_bounds_must_contain_the_initial_set(
    low: list[float], high: list[float], tmp_path: Path
) -> None:
    bounds = f'\n[state_bounds]\ntype = "box"\nlow = {low}\nhigh = {high}\n'
    msg = refused(tmp_path, TEXT + bounds)
    if low[0] > 5.0:  # disjoint boxes: the task itself refuses them (the Python API too)
        assert msg.startswith("state_bounds: do not meet the initial set"), msg
        return
    assert re.match(
        r"state_bounds: do not contain the initial set \(its point \[.*\] lies outside them "
        r"in x\d( \([^)]*\))?, so episodes could start out of bounds\); enlarge state_bounds "
        r"or move the initial set inside$",
        msg,
    ), msg
    ok = '\n[state_bounds]\ntype = "box"\nlow = [-2.5, -0.3]\nhigh = [3.0, 2.0]\n'
    assert load_task(write(tmp_path, TEXT + ok)).task.state_bounds is not None


# --------------------------------------------------------------------------- 4. deep unions
def _inline_union(levels: int) -> str:
    text = BALL
    for _ in range(levels):
        text = f'{{type = "union", members = [{text}]}}'
    return text


def _nested_tables(levels: int) -> str:
    lines = ['[unsafe]\ntype = "union"']
    for n in range(1, levels):
        lines.append(f'[[unsafe{".members" * n}]]\ntype = "union"')
    lines.append(f'[[unsafe{".members" * levels}]]\ntype = "ball"\ncenter = [0.0, 1.0]')
    return "\n".join(lines) + "\nradius = 0.5\n"


def test_a_union_nested_too_deeply_is_one_line(tmp_path: Path) -> None:
    inline = f"unsafe = {_inline_union(200)}\n" + TEXT.replace(UNSAFE, "")
    msg = refused(tmp_path, inline)  # too deep for the TOML reader itself
    assert msg == (
        "unsafe: nested 402 levels of [ ] and { } deep, too deep to read; flatten it (a union "
        "nests at most 32 levels: one union can list all the members)"
    )
    tables = TEXT.replace(UNSAFE, _nested_tables(MAX_SET_DEPTH + 1))
    msg = refused(tmp_path, tables)  # read, then refused by the schema
    assert msg == (
        "unsafe: unions nested more than 32 levels deep; flatten them (one union can list "
        "all the members)"
    )
    deepest = TEXT.replace(UNSAFE, _nested_tables(MAX_SET_DEPTH))
    assert load_task(write(tmp_path, deepest)).task.unsafe.distance([0.0, 1.0]) < 0


# --------------------------------------------------------------------------- 5. far sets
def test_an_initial_set_out_of_range_names_the_file_and_the_key(tmp_path: Path) -> None:
    far = TEXT.replace(
        "low = [-2.5, -0.3]\nhigh = [-1.5, 0.3]", "low = [1e308, 1e308]\nhigh = [1.5e308, 1.5e308]"
    )
    msg = refused(tmp_path, far)
    assert msg == (
        "initial_set: its largest distance to the target (d_max of Eq. 8) is not finite (inf); "
        "keep the initial set and the target within about 1e150 of the origin, or give a "
        "finite d_max"
    )


# --------------------------------------------------------------------------- 6. file size
def test_a_task_file_over_the_size_limit_names_the_path_and_the_limit(tmp_path: Path) -> None:
    padding = "# padding\n" * (MAX_TASK_BYTES // 10)
    msg = refused(tmp_path, TEXT + padding)
    size = len((TEXT + padding).encode())
    assert msg == (
        f"{size} bytes, more than the limit of {MAX_TASK_BYTES} bytes (4 MiB) for a task "
        "file; a task file describes one task (keep large data in the dynamics' code, "
        'code = "file.py:Name")'
    )
    assert load_task(write(tmp_path, TEXT + "# padding\n" * 1000)).horizon == 60


# --------------------------------------------------------------------------- 7. horizon
def _largest_horizon(d_max: float, gamma: float) -> int:
    t = 1
    while math.isfinite(r_max_lower_bound(d_max, gamma, t + 1)):
        t += 1
    return t


def test_a_horizon_whose_r_max_overflows_is_refused(tmp_path: Path) -> None:
    largest = _largest_horizon(4.0, 0.95)  # the example's d_max is 4.0
    assert 13000 < largest < 14000
    msg = refused(tmp_path, TEXT.replace("horizon = 60 ", "horizon = 20000 "))
    assert msg == (
        "horizon: T = 20000 makes r_max of the SPT reward (eq8 rule, gamma = 0.95, d_max = 4) "
        f"overflow to inf; the largest horizon supported here is T = {largest}; lower "
        "horizon, raise the reward's gamma towards 1, or give the reward a finite r_max"
    )
    refused(tmp_path, TEXT.replace("horizon = 60 ", f"horizon = {largest + 1} "))
    spec = load_task(write(tmp_path, TEXT.replace("horizon = 60 ", f"horizon = {largest} ")))
    env = spec.make_env()
    assert math.isfinite(env.unwrapped.reward_fn.r_max)  # type: ignore[attr-defined]
    task = spec.task
    long = ReachAvoidTask(task.initial_set, task.target, task.unsafe, horizon=20000)
    with pytest.raises(ConfigError, match=r"^horizon: T = 20000 makes r_max of the SPT reward"):
        ReachAvoidEnv(spec.dynamics, long, spec.actions)  # the Python API refuses it too


def test_python_state_bounds_that_miss_the_initial_box_are_refused() -> None:
    """The Python API too (task files check containment; a box may still bound one start)."""
    from spt_dgpq import ConfigError
    from spt_dgpq.sets import Box
    from spt_dgpq.tasks import ReachAvoidTask

    kw = {
        "initial_set": Box([0.0, 0.0], [1.0, 1.0]),
        "target": Box([4.0, 4.0], [5.0, 5.0]),
        "unsafe": Box([2.0, 8.0], [3.0, 9.0]),
        "horizon": 10,
    }
    with pytest.raises(ConfigError, match=r"^state_bounds: do not meet the initial set"):
        ReachAvoidTask(**kw, state_bounds=Box([2.0, 2.0], [6.0, 6.0]))
    ReachAvoidTask(**kw, state_bounds=Box([0.5, 0.5], [0.501, 0.501]))  # meets it: accepted
