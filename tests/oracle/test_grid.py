"""Tests for :mod:`spt_dgpq.oracle.grid` (the approximate grid solver) and the time budget.

The grid solver is checked against the exact oracle on the double-integrator task file
(agreement within the stated error on most starts; a witness never beats a proved optimum;
every witness replays to the target through the env), against brute force on short horizons
(a linear and a nonlinear user plant), for its trivial starts, regions, input validation,
determinism and the compiled kernels against their numpy twins. The exact search's
wall-clock budget (``max_seconds``) turns a hard search into ``proved=False`` and leaves an
unhit search unchanged.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.taskfile import TASK_ENV_ID, load_task
from spt_dgpq.oracle import (
    GridResult,
    OracleResult,
    brute_force_min_reach_time,
    grid_min_reach_time,
    grid_min_reach_times,
    min_reach_time,
    min_reach_times,
)
from spt_dgpq.oracle import _grid_nb as nb
from spt_dgpq.oracle.grid import MAX_GRID_PAIRS, grid_region
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask

FloatArray = NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def di_env() -> ReachAvoidEnv:
    spec = load_task(ROOT / "examples" / "tasks" / "double_integrator.toml")
    env = make_env(TASK_ENV_ID, "spt", spec.env_kwargs()).unwrapped
    assert isinstance(env, ReachAvoidEnv)
    return env


def replays(env: ReachAvoidEnv, x0: FloatArray, res: GridResult) -> None:
    """The witness reaches the target safely in exactly ``res.steps`` env steps."""
    assert res.steps is not None and len(res.actions) == res.steps
    assert res.states.shape == (res.steps + 1, env.task.dim)
    np.testing.assert_array_equal(res.states[0], x0)
    _, info = env.reset(options={"initial_state": x0})
    for i, a in enumerate(res.actions):
        _obs, _r, term, trunc, info = env.step(a)
        assert not (term or trunc) or i == len(res.actions) - 1
    assert info["termination_reason"] == "target" and info["reach_time"] == res.steps
    assert info["cost"] == 0.0
    np.testing.assert_allclose(env.state, res.states[-1], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- vs the exact oracle
def test_grid_agrees_with_the_exact_oracle_on_the_double_integrator(
    di_env: ReachAvoidEnv,
) -> None:
    starts = di_env.task.sample_initial(np.random.default_rng(3), 40)
    exact = min_reach_times(di_env, starts)
    grid = grid_min_reach_times(di_env, starts)
    assert all(e.proved and e.steps is not None for e in exact)
    within = 0
    for x0, g, e in zip(starts, grid, exact, strict=True):
        assert e.steps is not None
        assert not g.proved and g.method.startswith("approximate (grid h=")
        assert g.steps is not None and g.steps >= e.steps  # never beats a proved optimum
        replays(di_env, x0, g)
        assert g.error >= g.value - g.steps  # a value above the witness is counted as error
        within += abs(g.value - e.steps) <= g.error + 1
    assert within >= 0.85 * len(starts)
    # most witnesses are optimal, and the value tracks the optimum
    assert sum(g.steps == e.steps for g, e in zip(grid, exact, strict=True)) >= 0.8 * len(starts)
    gaps = [abs(g.value - float(e.steps)) for g, e in zip(grid, exact, strict=True)]  # type: ignore[arg-type]
    assert float(np.median(gaps)) < 1.0


def test_finer_grids_shrink_the_error(di_env: ReachAvoidEnv) -> None:
    starts = di_env.task.sample_initial(np.random.default_rng(4), 20)
    coarse = grid_min_reach_times(di_env, starts, resolution=61)
    fine = grid_min_reach_times(di_env, starts, resolution=241)
    assert np.mean([r.error for r in fine]) < np.mean([r.error for r in coarse])
    assert fine[0].spacing == pytest.approx((10.0 / 240, 4.0 / 240))
    assert coarse[0].points == (61, 61) and fine[0].points == (241, 241)


# --------------------------------------------------------------------------- vs brute force
class _Duffing:
    """A nonlinear user plant without declared step bounds (a black box)."""

    state_dim = 2
    control_dim = 1
    dt = 0.1

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        out: FloatArray = self.step_batch(x[None, :], u[None, :])[0]
        return out

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        v = np.clip(x[:, 1] + self.dt * (x[:, 0] - x[:, 0] ** 3 + u[:, 0]), -2.0, 2.0)
        out: FloatArray = np.stack([x[:, 0] + self.dt * v, v], axis=1)
        return out


def _brute_check(problem: Any, starts: FloatArray, horizon: int, **kw: Any) -> tuple[int, int]:
    """Witness >= brute-force optimum always; returns (feasible starts, within error + 1)."""
    grid = grid_min_reach_times(problem, starts, horizon, **kw)
    feasible = within = 0
    for x0, g in zip(starts, grid, strict=True):
        ref = brute_force_min_reach_time(problem, x0, horizon=horizon)
        if ref.steps is None:
            assert g.steps is None  # no witness can beat an exhaustive refutation
            continue
        feasible += 1
        if g.steps is not None:
            assert g.steps >= ref.steps
            assert len(g.actions) == g.steps <= horizon
        within += abs(g.value - ref.steps) <= g.error + 1
    return feasible, within


def test_grid_against_brute_force_on_a_short_linear_horizon() -> None:
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -0.5], [-0.5, 0.5]),
        target=Box([0.0, -0.3], [0.3, 0.3]),
        unsafe=Ball([-0.2, 0.8], 0.2),
        horizon=9,
        state_bounds=Box([-2.0, -2.0], [2.0, 2.0]),
    )
    problem = (task, LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.2), [-1.0, 0.0, 1.0])
    starts = task.sample_initial(np.random.default_rng(0), 25)
    feasible, within = _brute_check(problem, starts, 9)
    assert feasible >= 10 and within >= 0.8 * feasible


def test_grid_against_brute_force_on_a_nonlinear_black_box() -> None:
    task = ReachAvoidTask(
        initial_set=Box([0.2, -0.5], [0.8, 0.5]),
        target=Ball([1.0, 0.0], 0.15),
        unsafe=Box([0.3, 0.6], [0.6, 0.9]),
        horizon=10,
    )
    problem = (task, _Duffing(), np.array([[-2.0], [0.0], [2.0]]))
    starts = task.sample_initial(np.random.default_rng(5), 30)
    feasible, within = _brute_check(problem, starts, 10, resolution=121)
    assert feasible >= 15 and within >= 0.7 * feasible


# --------------------------------------------------------------------------- results
def test_trivial_starts_and_oracle_results(di_env: ReachAvoidEnv) -> None:
    inside, unsafe, plain = [2.0, 0.0], [0.0, 1.0], [-2.0, 0.0]
    res = grid_min_reach_times(di_env, [inside, unsafe, plain], resolution=41)
    assert (res[0].steps, res[0].value, res[0].proved) == (0, 0.0, True)
    assert res[0].method == "start is in the target"
    assert res[1].steps is None and math.isinf(res[1].value) and res[1].proved
    o0, o1, o2 = (r.to_oracle_result() for r in res)
    assert isinstance(o2, OracleResult)
    assert (o0.steps, o0.proved, o0.lower_bound) == (0, True, 0)
    assert (o1.steps, o1.proved, o1.lower_bound) == (None, True, di_env.task.horizon + 1)
    assert not o2.proved and o2.lower_bound == 1 and o2.nodes_expanded == 0
    assert o2.steps == res[2].steps and o2.actions == res[2].actions
    assert o2.method.startswith("approximate (grid h=") and "not proved" in o2.method
    one = grid_min_reach_time(di_env, np.array(plain), resolution=41)
    assert one.steps == res[2].steps and one.value == res[2].value


def test_horizon_too_short_gives_no_witness(di_env: ReachAvoidEnv) -> None:
    (res,) = grid_min_reach_times(di_env, [[-2.0, 0.0]], horizon=5, resolution=41)
    assert res.steps is None and math.isinf(res.value) and not res.proved
    assert res.to_oracle_result().steps is None


def test_regions(di_env: ReachAvoidEnv) -> None:
    task = di_env.task
    lo, hi, source = grid_region(task)
    assert source == "padded box"  # sets' box [-2.5, 2.5] x [-0.5, 1.5], padded by half
    np.testing.assert_allclose(lo, [-5.0, -1.5])
    np.testing.assert_allclose(hi, [5.0, 2.5])
    lo, hi, source = grid_region(task, ([-3.0, -1.0], [3.0, 3.0]))
    assert source == "given region" and lo.tolist() == [-3.0, -1.0]
    bounded = ReachAvoidTask(
        initial_set=task.initial_set,
        target=task.target,
        unsafe=task.unsafe,
        horizon=task.horizon,
        state_bounds=Box([-4.0, -1.0], [4.0, 3.0]),
    )
    lo, hi, source = grid_region(bounded)
    assert source == "state_bounds" and hi.tolist() == [4.0, 3.0]
    (res,) = grid_min_reach_times((bounded, di_env.dynamics, di_env.controls), [[-2.0, 0.0]])
    assert res.region_source == "state_bounds" and "over the state_bounds" in res.method
    assert res.region == ((-4.0, -1.0), (4.0, 3.0))


def test_deterministic(di_env: ReachAvoidEnv) -> None:
    starts = di_env.task.sample_initial(np.random.default_rng(9), 6)
    a = grid_min_reach_times(di_env, starts, resolution=81)
    b = grid_min_reach_times(di_env, starts, resolution=81)
    for x, y in zip(a, b, strict=True):
        assert (x.value, x.error, x.steps, x.actions, x.method) == (
            y.value,
            y.error,
            y.steps,
            y.actions,
            y.method,
        )
        np.testing.assert_array_equal(x.states, y.states)


class _ScalarOnly(_Duffing):
    """``step_batch`` is not implemented: the grid falls back to a loop over ``step``."""

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        out: FloatArray = super().step_batch(x[None, :], u[None, :])[0]
        return out

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        raise NotImplementedError


def test_scalar_only_dynamics_falls_back_to_step() -> None:
    task = ReachAvoidTask(
        initial_set=Box([0.2, -0.5], [0.8, 0.5]),
        target=Ball([1.0, 0.0], 0.15),
        unsafe=Box([0.3, 0.6], [0.6, 0.9]),
        horizon=8,
    )
    starts = task.sample_initial(np.random.default_rng(5), 4)
    ctrl = np.array([[-2.0], [0.0], [2.0]])
    a = grid_min_reach_times((task, _ScalarOnly(), ctrl), starts, resolution=15)
    b = grid_min_reach_times((task, _Duffing(), ctrl), starts, resolution=15)
    assert [r.steps for r in a] == [r.steps for r in b]
    assert [r.value for r in a] == [r.value for r in b]


# --------------------------------------------------------------------------- validation
def test_invalid_inputs(di_env: ReachAvoidEnv) -> None:
    x = [[-2.0, 0.0]]
    with pytest.raises(ConfigError, match=r"^resolution: must be an integer >= 3"):
        grid_min_reach_times(di_env, x, resolution=2)
    with pytest.raises(ConfigError, match="resolution"):
        grid_min_reach_times(di_env, x, resolution=(11, 11, 11))
    with pytest.raises(ConfigError, match=f"limit of {MAX_GRID_PAIRS:,}"):
        grid_min_reach_times(di_env, x, resolution=5000)
    with pytest.raises(ConfigError, match="region"):
        grid_min_reach_times(di_env, x, region=([0.0, 0.0], [0.0, 1.0]))
    with pytest.raises(ConfigError, match="region"):
        grid_min_reach_times(di_env, x, region=[1.0, 2.0, 3.0])
    with pytest.raises(ConfigError, match="padding"):
        grid_min_reach_times(di_env, x, padding=-1.0)
    with pytest.raises(ConfigError, match="starts"):
        grid_min_reach_times(di_env, [[0.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match="starts\\[0\\]"):
        grid_min_reach_times(di_env, [[np.nan, 0.0]])
    with pytest.raises(ConfigError, match="horizon"):
        grid_min_reach_times(di_env, x, horizon=-1)
    with pytest.raises(ConfigError, match="x0"):
        grid_min_reach_time(di_env, [0.0])
    five = ReachAvoidTask(
        initial_set=Box([0.0] * 5, [0.1] * 5),
        target=Box([1.0] * 5, [1.1] * 5),
        unsafe=Ball([5.0] * 5, 0.1),
        horizon=5,
    )
    problem = (five, LinearSystem(np.zeros((5, 5)), np.eye(5)[:, :1], 0.1), [-1.0, 1.0])
    with pytest.raises(ConfigError, match=r"at most 4 state dimensions.*min_reach_time"):
        grid_min_reach_times(problem, [[0.0] * 5])
    # each message is one line
    try:
        grid_min_reach_times(problem, [[0.0] * 5])
    except ConfigError as exc:
        assert "\n" not in str(exc)


# --------------------------------------------------------------------------- kernels
@pytest.mark.parametrize("d", [1, 2, 3, 4])
def test_kernels_equal_their_numpy_twins(d: int) -> None:
    rng = np.random.default_rng(d)
    n_axis = 5
    n = n_axis**d
    k = 3
    strides = np.array([n_axis ** (d - 1 - i) for i in range(d)], dtype=np.int64)
    bits = (np.arange(2**d)[:, None] >> np.arange(d)) & 1
    offsets = (bits @ strides).astype(np.int64)
    node_kind = rng.choice([nb.INTERP, nb.HIT, nb.DEAD], n, p=[0.8, 0.1, 0.1]).astype(np.int8)
    kind = rng.choice([nb.INTERP, nb.HIT, nb.DEAD], n * k, p=[0.8, 0.1, 0.1]).astype(np.int8)
    cell = rng.integers(0, n_axis - 1, (n * k, d))
    base = (cell @ strides).astype(np.int64)
    frac = rng.uniform(0.0, 1.0, (n * k, d))
    big = 21.0
    v0 = np.where(node_kind == nb.HIT, 0.0, big)
    live = node_kind != nb.DEAD
    args = (node_kind, kind, base, frac, offsets, big, k, 20)
    v_a, s_a = nb.value_iteration(v0, *args)
    v_b, s_b = nb._value_iteration_np(v0, *args)
    v_c, s_c = nb.PYTHON["value_iteration"](v0, *args)
    np.testing.assert_array_equal(v_a, v_b)
    np.testing.assert_array_equal(v_a, v_c)
    assert s_a == s_b == s_c
    q_a = nb.interpolate(v_a, live, kind, base, frac, offsets, big)
    q_b = nb._interpolate_np(v_a, live, kind, base, frac, offsets, big)
    np.testing.assert_array_equal(q_a, q_b)
    assert np.all(q_a[kind == nb.HIT] == 0.0) and np.all(q_a[kind == nb.DEAD] == big)


def test_interpolation_is_exact_for_multilinear_values() -> None:
    # on a grid, multilinear interpolation reproduces a multilinear function exactly
    task = ReachAvoidTask(
        initial_set=Box([0.0, 0.0, 0.0], [0.1, 0.1, 0.1]),
        target=Box([0.9, 0.9, 0.9], [1.0, 1.0, 1.0]),
        unsafe=Ball([5.0, 5.0, 5.0], 0.1),
        horizon=5,
    )
    from spt_dgpq.oracle._grid_dp import Grid

    g = Grid(np.zeros(3), np.ones(3), [5, 6, 7])
    nodes = g.nodes(0, g.size)
    v = 1.0 + nodes[:, 0] + 2.0 * nodes[:, 1] * nodes[:, 2]
    ys = np.random.default_rng(0).uniform(0.0, 1.0, (50, 3))
    inside, base, frac = g.locate(ys)
    assert inside.all()
    kind = np.zeros(50, dtype=np.int8)
    q = nb.interpolate(v, np.ones(g.size, dtype=bool), kind, base, frac, g.offsets, 99.0)
    np.testing.assert_allclose(q, 1.0 + ys[:, 0] + 2.0 * ys[:, 1] * ys[:, 2], atol=1e-12)
    assert task.dim == 3


# --------------------------------------------------------------------------- time budget
class _BlackBoxIntegrator:
    """A double integrator as user code with no step bounds: the exact search has no bound."""

    state_dim = 2
    control_dim = 1
    dt = 0.1

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        out: FloatArray = self.step_batch(x[None, :], u[None, :])[0]
        return out

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        v = x[:, 1] + self.dt * u[:, 0]
        out: FloatArray = np.stack([x[:, 0] + self.dt * v, v], axis=1)
        return out


def test_wall_clock_budget_stops_a_hard_search() -> None:
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -0.1], [-0.9, 0.1]),
        target=Box([0.9, -0.1], [1.0, 0.1]),
        unsafe=Ball([0.0, 1.5], 0.3),
        horizon=60,
    )
    problem = (task, _BlackBoxIntegrator(), [-1.0, 0.0, 1.0])
    x0 = np.array([-0.95, 0.0])
    res = min_reach_time(problem, x0, max_seconds=0.2)
    assert not res.proved
    assert "wall-clock budget 0.2 s exhausted; not proved" in res.method
    (many,) = min_reach_times(problem, x0[None, :], max_seconds=0.2, max_nodes=10**9)
    assert not many.proved and "wall-clock budget" in many.method


def test_unhit_wall_clock_budget_changes_nothing() -> None:
    env = ReachAvoidEnv(
        LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.2),
        ReachAvoidTask(
            initial_set=Box([-1.0, -0.5], [-0.5, 0.5]),
            target=Box([0.0, -0.3], [0.3, 0.3]),
            unsafe=Ball([-0.2, 0.8], 0.2),
            horizon=20,
        ),
        [-1.0, 0.0, 1.0],
    )
    starts = env.task.sample_initial(np.random.default_rng(1), 5)
    plain = min_reach_times(env, starts)
    timed = min_reach_times(env, starts, max_seconds=60.0)
    for a, b in zip(plain, timed, strict=True):
        assert (a.steps, a.actions, a.proved, a.nodes_expanded, a.method, a.lower_bound) == (
            b.steps,
            b.actions,
            b.proved,
            b.nodes_expanded,
            b.method,
            b.lower_bound,
        )


@pytest.mark.parametrize("bad", [0, -1.0, math.inf, math.nan, "1", True])
def test_max_seconds_is_validated(bad: Any) -> None:
    env = ReachAvoidEnv(
        LinearSystem([[0.0]], [[1.0]], 0.1),
        ReachAvoidTask(
            initial_set=Box([0.0], [0.1]),
            target=Box([1.0], [1.1]),
            unsafe=Ball([5.0], 0.1),
            horizon=20,
        ),
        [-1.0, 1.0],
    )
    with pytest.raises(ConfigError, match="max_seconds"):
        min_reach_time(env, np.array([0.0]), max_seconds=bad)
    with pytest.raises(ConfigError, match="max_seconds"):
        min_reach_times(env, np.array([[0.0]]), max_seconds=bad)


# --------------------------------------------------------------------------- grid fallback
BLACK_BOX = '''
import numpy as np


class BlackBox:
    """A double integrator as user code, declaring no step bounds."""

    state_dim = 2
    control_dim = 1
    dt = 0.1

    def step(self, x, u):
        return self.step_batch(x[None, :], u[None, :])[0]

    def step_batch(self, x, u):
        v = x[:, 1] + self.dt * u[:, 0]
        return np.stack([x[:, 0] + self.dt * v, v], axis=1)
'''

BLACK_BOX_TASK = """
name = "black-box"
horizon = 40
actions = [-1.0, 0.0, 1.0]

[dynamics]
code = "bb.py:BlackBox"

[initial_set]
type = "box"
low = [-1.0, -0.1]
high = [-0.9, 0.1]

[target]
type = "box"
low = [0.9, -0.2]
high = [1.0, 0.2]

[unsafe]
type = "ball"
center = [0.0, 1.2]
radius = 0.3

[state_bounds]
type = "box"
low = [-2.0, -2.0]
high = [2.0, 2.0]
"""


@pytest.fixture
def black_box(tmp_path: Path) -> Path:
    (tmp_path / "bb.py").write_text(BLACK_BOX, encoding="utf-8")
    p = tmp_path / "bb.toml"
    p.write_text(BLACK_BOX_TASK, encoding="utf-8")
    return p


def _cli(*args: Any) -> Any:
    from click.testing import CliRunner

    from spt_dgpq.cli import main

    res = CliRunner().invoke(main, [str(a) for a in args])
    assert res.exit_code == 0, (res.output, res.exception)
    return res


def test_oracle_command_falls_back_to_the_grid_for_a_black_box(
    black_box: Path, tmp_path: Path
) -> None:
    import csv
    import json

    from spt_dgpq.oracle.grid import is_black_box
    from spt_dgpq.studies.oracle_cache import read_oracle_csv

    spec = load_task(black_box)
    env = make_env(TASK_ENV_ID, "spt", spec.env_kwargs()).unwrapped
    assert is_black_box(env)
    out = tmp_path / "or"
    res = _cli("oracle", "--task", black_box, "--starts", 4, "--max-nodes", 3000, "--out", out)
    rows = list(csv.DictReader((out / "oracle.csv").read_text(encoding="utf-8").splitlines()))
    assert {r["status"] for r in rows} == {"approximate"}
    for r in rows:
        assert r["proved"] == "False" and r["method"].startswith("approximate (grid h=")
        assert "exact search: IDA* with none bound" in r["method"]
        assert float(r["approx_value"]) > 0 and float(r["approx_error"]) >= 0
        assert int(r["optimal"]) >= int(r["lower_bound"])
    summary = json.loads((out / "oracle.json").read_text(encoding="utf-8"))
    assert summary["approximate"] == 4 and summary["proved"] == summary["unproved"] == 0
    assert summary["grid"] is True and summary["grid_s"] > 0
    assert "approximate (grid solver, not proved): 4" in res.stdout
    assert "4 approximate (grid, not proved)" in res.stdout
    cached = read_oracle_csv(out / "oracle.csv")  # a cache accepts what a solve writes
    assert cached is not None and cached[0]["approx_value"] == float(rows[0]["approx_value"])
    # the witnesses are true upper bounds: every one replays to the target in the env
    starts = np.array([[float(v) for v in r["x0"].split()] for r in rows])
    grid = grid_min_reach_times(env, starts)
    for x0, g, r in zip(starts, grid, rows, strict=True):
        assert g.steps is not None and int(r["optimal"]) <= g.steps
        replays(env, x0, g)
    # without the fallback the starts stay unproved
    plain = tmp_path / "plain"
    _cli("oracle", "--task", black_box, "--starts", 4, "--max-nodes", 3000, "--out", plain,
         "--no-grid")  # fmt: skip
    rows = list(csv.DictReader((plain / "oracle.csv").read_text(encoding="utf-8").splitlines()))
    assert {r["status"] for r in rows} == {"unproved"} and rows[0]["approx_value"] == ""


def test_no_fallback_where_the_exact_search_has_a_bound(di_env: ReachAvoidEnv) -> None:
    from spt_dgpq.oracle.grid import is_black_box
    from spt_dgpq.studies.oracle_run import grid_fallback, oracle_rows

    assert not is_black_box(di_env)
    starts = di_env.task.sample_initial(np.random.default_rng(0), 2)
    rows = oracle_rows(starts, min_reach_times(di_env, starts, max_nodes=5))
    assert grid_fallback(di_env, starts, rows) == rows


@pytest.fixture
def tiny_task(tmp_path: Path) -> Path:
    """The black-box task with the plant as a built-in linear system (the search is exact)."""
    linear = 'type = "linear"\nA = [[0.0, 1.0], [0.0, 0.0]]\nB = [0.0, 1.0]\ndt = 0.1'
    p = tmp_path / "tiny.toml"
    p.write_text(BLACK_BOX_TASK.replace('code = "bb.py:BlackBox"', linear), encoding="utf-8")
    return p


def test_oracle_time_budget_option(tiny_task: Path, tmp_path: Path) -> None:
    import json

    out = tmp_path / "or"
    res = _cli("oracle", "--task", tiny_task, "--starts", 2, "--max-seconds", 30, "--out", out)
    summary = json.loads((out / "oracle.json").read_text(encoding="utf-8"))
    assert summary["max_seconds"] == 30.0 and summary["proved"] == 2
    assert summary["approximate"] == 0 and "approximate" not in res.stdout


def test_compare_rows_count_approximate_starts_apart() -> None:
    from spt_dgpq.studies.compare.table import COLUMNS, optimum_row

    rows = [
        {"status": "proved", "optimal": 10},
        {"status": "approximate", "optimal": 12},
        {"status": "unproved", "optimal": 14},
        {"status": "infeasible", "optimal": None},
    ]
    summary = {"starts": 4, "proved": 1, "mean_optimal": 10.0, "wall_s": 1.0}
    row = optimum_row(0, {"summary": summary, "rows": rows})
    assert row["proved_optima"] == 1 and row["approximate_optima"] == 1
    assert row["unproved_optima"] == 1 and row["success_pct"] == 25.0
    assert row["bound_episodes"] == 2 and row["mean_upper_bound"] == 13.0
    assert set(row) >= set(COLUMNS)


def test_compare_config_oracle_settings() -> None:
    from spt_dgpq.studies.compare.config import DEFAULT_ORACLE_SECONDS, CompareConfig

    cfg = CompareConfig(env_id="spt_dgpq/DCMotor-v0")
    assert cfg.oracle_seconds == DEFAULT_ORACLE_SECONDS == 60.0 and cfg.oracle_grid is True
    assert CompareConfig(env_id="spt_dgpq/DCMotor-v0", oracle_seconds=None).oracle_seconds is None
    with pytest.raises(ConfigError, match=r"^oracle_seconds: must be > 0"):
        CompareConfig(env_id="spt_dgpq/DCMotor-v0", oracle_seconds=0)
    with pytest.raises(ConfigError, match=r"^oracle_grid"):
        CompareConfig(env_id="spt_dgpq/DCMotor-v0", oracle_grid="yes")  # type: ignore[arg-type]
