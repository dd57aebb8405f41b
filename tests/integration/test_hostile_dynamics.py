"""Hostile user dynamics: what a task file's ``Dynamics`` code does is contained in one line.

Each case is one found by trying the library as a hostile user would, with a system written
into a task file's ``code``:

* a ``step`` that writes into its arguments changed the env's action table (and the oracle's
  controls) for good; a ``step_batch`` that writes into its states fooled the ``max_step``
  spot check;
* NaN or inf from ``step`` / ``step_batch`` made the oracle report "infeasible, proved"
  while the learner reached the target: non-finite output is now an error naming the class,
  the method, the state and the control (env step, oracle search, replay, brute force,
  spot checks);
* an exception in ``step``, ``step_batch`` or ``step_box`` was a raw traceback from
  ``spt-dgpq train`` / ``oracle``, and ``SystemExit(0)`` made ``train`` exit 0 without a
  model: both are one-line ConfigErrors (exit 2), while ``KeyboardInterrupt`` still
  interrupts;
* a ``step_batch`` of the wrong shape gave a misleading numpy message.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from spt_dgpq import ConfigError
from spt_dgpq.cli import main
from spt_dgpq.envs import _taskcode, load_task
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.oracle import brute_force_min_reach_time, min_reach_time, min_reach_times
from spt_dgpq.sets import Box
from spt_dgpq.tasks import ReachAvoidTask

CAR = '''
import numpy as np


class Car:
    """2-D cart: x' = x + dt (u, 0); ``mode`` picks the hostile behaviour."""

    state_dim = 2
    control_dim = 1
    dt = 0.1

    def __init__(self, mode="ok", declare=None):
        self.mode, self.declare = mode, declare

    @property
    def max_step(self):
        return None if self.declare is None else np.array([self.declare, 0.0])

    def _next(self, x, u):
        return np.stack([x[:, 0] + self.dt * u[:, 0], x[:, 1]], axis=1)

    def step(self, x, u):
        out = self._next(x[None, :], u[None, :])[0]
        mode = self.mode
        if mode == "write":
            u *= 10.0
            x[:] = 123.0
        elif mode == "nan_step" and out[0] > 0.0:
            out[0] = np.nan
        elif mode == "inf_step" and out[0] > 0.0:
            out[0] = np.inf
        elif mode == "zero":
            return 1 / 0
        elif mode == "exit":
            raise SystemExit(0)
        elif mode == "interrupt":
            raise KeyboardInterrupt
        return out

    def step_batch(self, x, u):
        out = self._next(x, u)
        mode = self.mode
        if mode == "write":
            x[:] = out
            u *= 10.0
        elif mode == "nan_batch":
            out[out[:, 0] > 0.0, 0] = np.nan
        elif mode == "inf_batch":
            out[out[:, 0] > 0.0, 1] = -np.inf
        elif mode == "bad_batch":
            raise ValueError("no batch today")
        elif mode == "exit_batch":
            raise SystemExit(0)
        elif mode == "flat":
            return out[:, 0]
        elif mode == "wide":
            return np.hstack([out, out[:, :1]])
        elif mode == "text":
            return "next"
        return out


class BoxCar(Car):
    """A Car with a step_box that fails."""

    def step_box(self, low, high, u):
        raise ZeroDivisionError("box of zero width")
'''

TASK = """
name = "hostile-car"
horizon = 20
actions = [-1.0, 1.0]

[dynamics]
code = "car.py:{cls}"

[dynamics.kwargs]
mode = "{mode}"
{declare}
[initial_set]
type = "box"
low = [-0.9, 0.0]
high = [-0.5, 0.0]

[target]
type = "box"
low = [0.3, -0.1]
high = [0.6, 0.1]

[unsafe]
type = "box"
low = [-3.0, -0.1]
high = [-2.5, 0.1]
"""

X0 = np.array([-0.7, 0.0])


@pytest.fixture(autouse=True)
def _fresh_trust() -> Iterator[None]:
    _taskcode.forget_trusted()
    yield
    _taskcode.forget_trusted()


def task_file(tmp_path: Path, mode: str, cls: str = "Car", declare: float | None = None) -> Path:
    """A task file (and ``car.py`` next to it) whose dynamics is ``cls(mode=mode)``."""
    (tmp_path / "car.py").write_text(CAR, encoding="utf-8")
    extra = "" if declare is None else f"declare = {declare}\n"
    path = tmp_path / f"{cls}_{mode}.toml"
    path.write_text(TASK.format(cls=cls, mode=mode, declare=extra), encoding="utf-8")
    return path


def env_of(tmp_path: Path, mode: str, **kw: Any) -> ReachAvoidEnv:
    env = load_task(task_file(tmp_path, mode, **kw)).make_env().unwrapped
    assert isinstance(env, ReachAvoidEnv)
    return env


def one_line(exc: pytest.ExceptionInfo[ConfigError]) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and "Traceback" not in msg
    return msg


def run(*args: Any) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def user_error(result: Result, *needles: str) -> str:
    """Exit code 2, no traceback, and one last stderr line ``error: ...`` with every needle.

    (``oracle`` prints its plan to stderr first.)
    """
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and result.stderr.strip().endswith(errors[0]), result.stderr
    for needle in needles:
        assert needle in errors[0], (needle, errors[0])
    return errors[0]


# =========================================================================== 1. copies


def test_a_step_writing_into_its_arguments_leaves_the_action_table_alone(tmp_path: Path) -> None:
    env = env_of(tmp_path, "write")
    env.reset(options={"initial_state": X0})
    for _ in range(3):
        env.step(1)
    np.testing.assert_array_equal(env.actions, [[-1.0], [1.0]])
    np.testing.assert_allclose(env.state, [-0.4, 0.0], atol=1e-12)


def test_a_step_writing_into_its_arguments_does_not_spoil_the_oracle(tmp_path: Path) -> None:
    env = env_of(tmp_path, "write")
    clean = env_of(tmp_path, "ok")
    got = min_reach_time(env, X0)
    want = min_reach_time(clean, X0)
    assert (got.steps, got.proved, got.actions) == (want.steps, True, want.actions)
    np.testing.assert_array_equal(got.states, want.states)
    np.testing.assert_array_equal(env.actions, [[-1.0], [1.0]])


def test_a_step_batch_writing_into_its_states_cannot_fool_the_max_step_check(
    tmp_path: Path,
) -> None:
    env = env_of(tmp_path, "write", declare=0.05)  # the true bound is 0.1
    with pytest.raises(ConfigError, match=r"max_step: \|step\(x, u\) - x\| = ") as info:
        min_reach_time(env, X0)
    one_line(info)


# =========================================================================== 2. non-finite output


@pytest.mark.parametrize("mode", ["nan_step", "inf_step"])
def test_a_non_finite_step_in_the_env_is_an_error(mode: str, tmp_path: Path) -> None:
    env = env_of(tmp_path, mode)
    env.reset(options={"initial_state": [-0.05, 0.0]})
    with pytest.raises(ConfigError) as info:
        env.step(1)
    msg = one_line(info)
    assert msg.startswith("dynamics: Car.step returned a next state that is not finite (")
    assert "at x = [-0.05, 0.0], u = [1.0]" in msg
    np.testing.assert_array_equal(env.state, [-0.05, 0.0])  # nothing was kept


@pytest.mark.parametrize("mode", ["nan_batch", "inf_batch"])
@pytest.mark.parametrize("how", ["search", "many", "brute"])
def test_a_non_finite_step_batch_is_an_error_not_a_proof(
    mode: str, how: str, tmp_path: Path
) -> None:
    env = env_of(tmp_path, mode)
    with pytest.raises(ConfigError) as info:
        if how == "search":
            min_reach_time(env, X0)
        elif how == "many":
            min_reach_times(env, np.array([X0, [-0.6, 0.0]]))
        else:
            brute_force_min_reach_time(env, X0, horizon=12)
    msg = one_line(info)
    assert msg.startswith("dynamics: Car.step_batch returned a next state that is not finite (")
    assert ", u = [1.0]" in msg and "at x = [" in msg


def test_a_non_finite_step_batch_in_the_max_step_check_is_an_error(tmp_path: Path) -> None:
    env = env_of(tmp_path, "nan_batch", declare=0.1)
    with pytest.raises(ConfigError, match=r"^dynamics: Car\.step_batch returned a next state th"):
        min_reach_time(env, X0)


def test_a_non_finite_replay_of_the_witness_is_an_error(tmp_path: Path) -> None:
    # step_batch is finite (the search finds a sequence), the scalar step replay is not
    env = env_of(tmp_path, "nan_step")
    with pytest.raises(ConfigError, match=r"^dynamics: Car\.step returned a next state that is no"):
        min_reach_time(env, X0)


class _NaNBatch:
    """A system made in Python (no task file): its NaN is an error in the oracle too."""

    state_dim, control_dim, dt = 1, 1, 0.1

    def step(self, x: Any, u: Any) -> Any:
        return x + 0.1 * u

    def step_batch(self, x: Any, u: Any) -> Any:
        out = x + 0.1 * u
        out[out > 0.0] = np.nan
        return out


def test_a_non_finite_step_batch_of_a_python_system_is_an_error_in_the_oracle() -> None:
    task = ReachAvoidTask(Box([-0.5], [-0.4]), Box([0.3], [0.6]), Box([-3.0], [-2.5]), 20)
    with pytest.raises(ConfigError, match=r"^dynamics: _NaNBatch\.step_batch returned a next st"):
        min_reach_time((task, _NaNBatch(), np.array([[-1.0], [1.0]])), [-0.45])


def test_oracle_cli_on_a_non_finite_step_batch(tmp_path: Path) -> None:
    path = task_file(tmp_path, "nan_batch")
    res = run("oracle", "--task", path, "--starts", 3, "--out", tmp_path / "or")
    user_error(res, "Car.step_batch returned a next state that is not finite", "at x = [")
    assert not (tmp_path / "or" / "oracle.json").exists()


# =========================================================================== 3. exceptions


def test_an_exception_in_step_is_one_line_with_its_cause(tmp_path: Path) -> None:
    env = env_of(tmp_path, "zero")
    env.reset(options={"initial_state": X0})
    with pytest.raises(ConfigError) as info:
        env.step(0)
    msg = one_line(info)
    assert msg == (
        "dynamics: Car.step raised ZeroDivisionError: division by zero "
        "(at x = [-0.7, 0.0], u = [-1.0])"
    )
    assert isinstance(info.value.__cause__, ZeroDivisionError)


@pytest.mark.parametrize("how", ["search", "brute"])
def test_an_exception_in_step_batch_is_one_line_with_its_cause(how: str, tmp_path: Path) -> None:
    env = env_of(tmp_path, "bad_batch")
    with pytest.raises(ConfigError) as info:
        if how == "search":
            min_reach_time(env, X0)
        else:
            brute_force_min_reach_time(env, X0, horizon=5)
    assert one_line(info) == (
        "dynamics: Car.step_batch raised ValueError: no batch today (on a batch of 2 states)"
    )
    assert isinstance(info.value.__cause__, ValueError)


def test_an_exception_in_step_box_is_one_line(tmp_path: Path) -> None:
    env = env_of(tmp_path, "ok", cls="BoxCar")
    with pytest.raises(ConfigError, match=r"^dynamics: BoxCar\.step_box raised ZeroDivisionError"):
        min_reach_time(env, X0)


def test_system_exit_in_user_code_is_an_error_but_keyboard_interrupt_interrupts(
    tmp_path: Path,
) -> None:
    env = env_of(tmp_path, "exit")
    env.reset(options={"initial_state": X0})
    with pytest.raises(ConfigError, match=r"^dynamics: Car\.step raised SystemExit: 0 \(at x ="):
        env.step(0)
    with pytest.raises(ConfigError, match=r"^dynamics: Car\.step_batch raised SystemExit: 0 "):
        min_reach_time(env_of(tmp_path, "exit_batch"), X0)
    stop = env_of(tmp_path, "interrupt")
    stop.reset(options={"initial_state": X0})
    with pytest.raises(KeyboardInterrupt):
        stop.step(0)


@pytest.mark.parametrize(
    ("code", "needle"),
    [
        ("quits.py:Car", "importing"),  # a file that exits on import
        ("quits_as_module:Car", "cannot import module 'quits_as_module' (SystemExit: 0)"),
        ("factory.py:make", "factory.py:make raised SystemExit: 0"),  # a factory that exits
    ],
)
def test_system_exit_while_importing_or_building_user_code_is_an_error(
    code: str, needle: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    for name in ("quits.py", "quits_as_module.py"):
        (tmp_path / name).write_text("raise SystemExit(0)\n", encoding="utf-8")
    (tmp_path / "factory.py").write_text("def make():\n    raise SystemExit(0)\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    text = TASK.format(cls="Car", mode="ok", declare="").replace("car.py:Car", code)
    path = tmp_path / "t.toml"
    path.write_text(text.replace('mode = "ok"', ""), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_task(path).make_env()
    msg = one_line(info)
    assert needle in msg and "SystemExit" in msg, msg


@pytest.mark.parametrize(
    ("mode", "needle"),
    [
        ("zero", "dynamics: Car.step raised ZeroDivisionError: division by zero (at x = ["),
        ("exit", "dynamics: Car.step raised SystemExit: 0 (at x = ["),
        ("nan_step", "dynamics: Car.step returned a next state that is not finite"),
    ],
)
def test_train_cli_on_failing_dynamics_exits_2_in_one_line(
    mode: str, needle: str, tmp_path: Path
) -> None:
    # nan_step: the cart starts left of 0 and is NaN right of it, which random actions reach
    path = task_file(tmp_path, mode)
    res = run("train", "--task", path, "--steps", 400, "--out", tmp_path / "run")
    user_error(res, needle)
    assert not (tmp_path / "run" / "model.zip").exists()


@pytest.mark.parametrize(
    ("mode", "needle"),
    [
        ("bad_batch", "dynamics: Car.step_batch raised ValueError: no batch today"),
        ("exit_batch", "dynamics: Car.step_batch raised SystemExit: 0"),
    ],
)
def test_oracle_cli_on_failing_dynamics_exits_2_in_one_line(
    mode: str, needle: str, tmp_path: Path
) -> None:
    res = run("oracle", "--task", task_file(tmp_path, mode), "--out", tmp_path / "or")
    user_error(res, needle)


# =========================================================================== 4. shapes


@pytest.mark.parametrize(
    ("mode", "needle"),
    [
        ("flat", "returned shape (2,); expected (n_states, state_dim) = (2, 2)"),
        ("wide", "returned shape (2, 3); expected (n_states, state_dim) = (2, 2)"),
        ("text", "returned str, not real numbers of shape (n_states, state_dim) = (2, 2)"),
    ],
)
def test_a_step_batch_of_the_wrong_shape_says_which_shape(
    mode: str, needle: str, tmp_path: Path
) -> None:
    with pytest.raises(ConfigError) as info:
        min_reach_time(env_of(tmp_path, mode), X0)
    assert one_line(info).startswith(f"dynamics: Car.step_batch {needle}")


def test_a_step_batch_of_the_wrong_shape_in_the_max_step_check(tmp_path: Path) -> None:
    env = env_of(tmp_path, "flat", declare=0.1)
    with pytest.raises(ConfigError) as info:
        min_reach_time(env, X0)
    assert one_line(info).startswith(
        "dynamics: Car.step_batch returned shape (32,); expected (n_states, state_dim) = (32, 2)"
    )


class _PythonNaN:
    """A user system passed from Python (not a task file) that returns NaN past x = 0.15."""

    state_dim = 2
    control_dim = 1
    dt = 0.1

    def step(self, x: Any, u: Any) -> Any:
        nxt = np.asarray(x, dtype=float) + np.array([0.1 * float(u[0]), 0.0])
        return np.array([np.nan, 0.0]) if nxt[0] > 0.15 else nxt

    def step_batch(self, x: Any, u: Any) -> Any:
        return np.stack([self.step(a, b) for a, b in zip(x, u, strict=True)])


class _PythonNaNFailure(_PythonNaN):
    non_finite_ends_episode = True


def _python_env(dyn: Any) -> ReachAvoidEnv:
    task = ReachAvoidTask(
        initial_set=Box([0.0, -0.1], [0.1, 0.1]),
        target=Box([0.9, -0.5], [1.0, 0.5]),
        unsafe=Box([0.4, 0.8], [0.5, 0.9]),
        horizon=10,
    )
    return ReachAvoidEnv(dyn, task, [1.0, -1.0])


def test_a_non_finite_step_of_a_python_system_is_an_error_in_the_env() -> None:
    """Non-finite output is an error for user code wherever it comes from (it ended the
    episode for a class passed from Python, as if the plant had failed)."""
    env = _python_env(_PythonNaN())
    env.reset(options={"initial_state": [0.1, 0.0]})
    with pytest.raises(ConfigError, match=r"^dynamics: _PythonNaN.step returned a next state"):
        env.step(0)


def test_a_python_system_may_declare_its_blow_up_a_failure_of_the_plant() -> None:
    env = _python_env(_PythonNaNFailure())
    env.reset(options={"initial_state": [0.1, 0.0]})
    _obs, _r, terminated, _trunc, info = env.step(0)
    assert terminated and info["termination_reason"] == "non_finite"
