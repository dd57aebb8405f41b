"""``benchmarks/random_tasks.py``: the random task generator and its runner, tiny budgets.

* the same seed gives the same task; dev and report seeds are disjoint and the report list
  is a fixed function of its seed range;
* every family builds a valid Gymnasium env (``check_env``), named states, state bounds;
* obstacles meet the straight segment between the initial and target centres where the
  family says so; linear draws are controllable; task files round-trip to the same task;
* ``--quick`` end to end (two dev tasks, one seed, a few hundred steps).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from spt_dgpq.envs import ReachAvoidEnv, load_task

ROOT = Path(__file__).resolve().parents[2]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "random_tasks", ROOT / "benchmarks/random_tasks.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["random_tasks"] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


rt = _load()

#: One seed per family (FAMILY_CYCLE[seed % 8]).
FAMILY_SEEDS = {"linear": 0, "pendulum": 1, "mountain_car": 3, "unicycle": 5, "cartpole": 7}


def test_seed_ranges_are_disjoint_and_the_report_list_is_fixed() -> None:
    assert set(rt.DEV_SEEDS).isdisjoint(rt.REPORT_SEEDS)
    assert len(rt.REPORT_SEEDS) == rt.REPORT_SIZE >= 40
    assert rt.split_seeds("report") == list(range(10_000, 10_040))
    assert rt.split_seeds("report") == rt.split_seeds("report")
    fams = [rt.family_of(s) for s in rt.REPORT_SEEDS]
    assert set(fams) == set(rt.FAMILIES)
    assert fams.count("linear") == 20
    assert "develop/tune only on dev" in " ".join((rt.__doc__ or "").lower().split()).replace(
        "develop and tune only on dev", "develop/tune only on dev"
    )


@pytest.mark.parametrize("seed", [0, 5, 10_000, 10_003])
def test_same_seed_same_task(seed: int) -> None:
    a, b = rt.draw(seed, check=False), rt.draw(seed, check=False)
    assert rt.task_file_dict(a) == rt.task_file_dict(b)
    assert a.attempt == b.attempt


def test_report_draws_are_stable_without_the_oracle() -> None:
    first = [rt.task_file_dict(rt.draw(s, check=False)) for s in list(rt.REPORT_SEEDS)[:8]]
    again = [rt.task_file_dict(rt.draw(s, check=False)) for s in list(rt.REPORT_SEEDS)[:8]]
    assert first == again
    assert len({json.dumps(d, sort_keys=True) for d in first}) == 8


@pytest.mark.parametrize("family", list(FAMILY_SEEDS))
def test_each_family_builds_a_valid_env(family: str) -> None:
    t = rt.draw(FAMILY_SEEDS[family], check=False)
    assert t.family == family
    env = t.env
    task = env.task
    assert task.state_names is not None and len(task.state_names) == task.dim
    assert task.state_units is not None
    assert task.state_bounds is not None
    assert 30 <= task.horizon <= 300
    assert 3 <= env.controls.shape[0] <= 9
    check_env(env, skip_render_check=True)
    env.close()


def test_obstacles_cross_the_straight_segment() -> None:
    """Every draw that says so has an obstacle on the segment between the sets' centres."""
    checked = 0
    for seed in [*range(0, 16), *range(10_000, 10_016)]:
        t = rt.draw(seed, check=False)
        if not t.meta.get("obstacle_on_segment"):
            continue
        a, b = (np.asarray(p, dtype=float) for p in t.meta["segment"])
        pts = a[None, :] + np.linspace(0.0, 1.0, 2001)[:, None] * (b - a)[None, :]
        assert np.any(t.env.task.is_unsafe(pts)), t.name
        assert not t.env.task.is_unsafe(a) and not t.env.task.is_unsafe(b), t.name
        checked += 1
    assert checked >= 8  # the linear and unicycle families put one there most of the time


@pytest.mark.parametrize("seed", [0, 2, 4, 6, 8, 10, 10_000, 10_002])
def test_linear_draws_are_controllable(seed: int) -> None:
    t = rt.draw(seed, check=False)
    assert t.family == "linear"
    dyn = t.meta["dynamics"]
    a, b = np.asarray(dyn["A"]), np.asarray(dyn["B"]).reshape(len(dyn["A"]), -1)
    assert rt.is_controllable(a, b) and t.meta["controllable"]
    assert 2 <= a.shape[0] <= 8


def test_pbh_detects_an_uncontrollable_pair() -> None:
    a = np.diag([-1.0, -2.0])
    assert not rt.is_controllable(a, np.array([[1.0], [0.0]]))
    assert rt.is_controllable(a, np.array([[1.0], [1.0]]))


def test_feasibility_check_and_task_file_round_trip(tmp_path: Path) -> None:
    for seed in (1, 5):  # a grid-checked black box and an exact-checked user plant
        t = rt.draw(seed)
        assert t.feasibility["feasible"] >= rt.MIN_FEASIBLE
        assert t.feasibility["oracle"] == ("grid" if seed == 1 else "exact")
        if t.feasibility["oracle"] == "grid":
            assert t.feasibility["optimum"] == "approximate"
        spec = load_task(rt.write_task_file(t, tmp_path))
        env = spec.make_env().unwrapped
        assert isinstance(env, ReachAvoidEnv)
        assert env.task.to_dict() == t.env.task.to_dict()
        x = t.env.task.sample_initial(np.random.default_rng(0))
        u = t.env.controls[-1]
        assert np.allclose(env.dynamics.step(x, u), t.env.dynamics.step(x, u))


def test_quick_run_end_to_end(tmp_path: Path) -> None:
    args = rt.parse_args(["--quick", "--methods", "spt-cpace", "--out", str(tmp_path / "q")])
    res = rt.run_tasks(args, echo=lambda m: None)
    assert not res["failed"]
    out = Path(res["out"])
    md = (out / "random_tasks.md").read_text(encoding="utf-8")
    assert "## Per seed" in md and "## Targets" in md and "Approximate optima" in md
    data = json.loads((out / "random_tasks.json").read_text(encoding="utf-8"))
    assert [r["family"] for r in data["tasks"]] == ["linear", "pendulum"]
    methods = {(r["task"], r["method"]) for r in data["rows"]}
    assert {m for _, m in methods} == {"spt-cpace", "optimum"}
    assert len(list((out / "tasks").glob("*.toml"))) == 2
