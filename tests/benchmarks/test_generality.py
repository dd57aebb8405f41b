"""``benchmarks/generality.py`` (issue 11 item 5) with tiny budgets.

* the suite's task files equal what they claim (dimensions, the user-code Dubins car) and the
  oracle proves optima on them;
* the verdicts of the summary against the issue's targets (pure functions);
* an end-to-end run on two tasks (a registered benchmark and the user-code Dubins car): the
  table's structure, success % equal to the successful episodes stored in the runs, the
  feasible-start share equal to the oracle's statuses, and a re-run that reuses everything.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from spt_dgpq.envs import ReachAvoidEnv
from spt_dgpq.learner.dqn.peer import peers_available
from spt_dgpq.oracle import min_reach_times

ROOT = Path(__file__).resolve().parents[2]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("generality", ROOT / "benchmarks/generality.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["generality"] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


gen = _load()


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(
    ("name", "dim", "actions"),
    [("integrator", 2, 3), ("dubins", 3, 3), ("two_masses", 4, 3), ("union_point", 2, 8)],
)
def test_task_files_load_and_the_oracle_proves_a_start(name: str, dim: int, actions: int) -> None:
    task = {t.name: t for t in gen.TASKS}[name]
    env_id, kwargs = task.target()
    env = gym.make(env_id, **kwargs)
    inner = env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    assert inner.task.dim == dim and inner.controls.shape[0] == actions
    x0 = inner.task.sample_initial(np.random.default_rng(3))
    budget = 10_000 if name == "union_point" else task.max_nodes  # a bound is enough there
    (res,) = min_reach_times(inner, x0[None, :], max_nodes=budget)
    assert res.steps is not None and res.steps <= inner.task.horizon
    if name != "union_point":  # union_point leaves some starts unproved (flagged)
        assert res.proved
    env.close()


def _row(seed: int, **kw: Any) -> dict[str, Any]:
    base = {
        "task": "t",
        "method": "spt-dgpq",
        "label": "SPT",
        "seed": seed,
        "success_pct": 100.0,
        "success_feasible_pct": 100.0,
        "collision_pct": 0.0,
        "mean_reach_time": 10.0,
        "time_over_optimum": 1.1,
        "train_s": 1.0,
    }
    return {**base, **kw}


def test_summary_checks_every_seed_not_the_mean() -> None:
    dqn = dict(method="dqn", label="DQN", success_pct=99.0, mean_reach_time=12.0, train_s=10.0)
    rows = [
        _row(0, train_cpu_s=1.0),
        _row(
            1, success_pct=98.5, success_feasible_pct=99.2, time_over_optimum=1.2, train_cpu_s=3.0
        ),
        _row(0, **dqn, train_cpu_s=10.0),
        _row(1, **dqn, train_cpu_s=10.0),
    ]
    (mine, theirs) = gen.summarize(rows, seeds=2)
    assert mine["complete"] and mine["seeds_done"] == 2
    assert mine["worst_seed"] == 1 and mine["worst_success_feasible_pct"] == 99.2
    assert mine["success"] is True  # 99.2 % of the feasible starts
    assert mine["ratio"] is False and mine["worst_time_over_optimum"] == 1.2
    assert mine["collision"] is True and mine["time_vs_dqn"] is True
    assert mine["success_vs_dqn"] is False  # seed 1: 98.5 < 99.0
    assert mine["train_vs_dqn"] is True  # 1.0 <= 10.0 / 5
    assert mine["train_cpu_vs_dqn"] is False  # seed 1: 3.0 CPU s > 10.0 / 5
    assert theirs["success_vs_dqn"] is None and theirs["method"] == "dqn"
    assert theirs["train_cpu_vs_dqn"] is None
    table = gen.targets_table([mine, theirs])
    assert "| t | SPT | 2 | 99.2 (seed 1) |" in table and "FAIL" in table
    # a method that reaches where DQN never does is faster; one that never reaches is not
    assert gen._time_vs(20.0, None) is True and gen._time_vs(None, 5.0) is False
    (one,) = gen.summarize([_row(0)], seeds=3)
    assert one["complete"] is False and one["success_vs_dqn"] is None
    # records without CPU seconds (written before they were kept): no CPU verdict
    (old,) = gen.summarize([_row(0), _row(0, **dqn)], seeds=1)[:1]
    assert old["train_cpu_vs_dqn"] is None and old["train_vs_dqn"] is True


@pytest.mark.slow
def test_suite_on_two_tasks_table_crosscheck_and_resume(tmp_path: Path) -> None:
    methods = "spt-dgpq,spt-cpace,dgpq-paper" + (",dqn" if peers_available() else "")
    out = tmp_path / "gen"
    argv = ["--tasks", "aircraft,dubins", "--methods", methods, "--steps", "150"]
    argv += ["--seeds", "2", "--starts", "4", "--jobs", "2", "--max-nodes", "20000"]
    assert gen.main([*argv, "--out", str(out)]) == 0
    rows = read_csv(out / "generality.csv")
    keys = [(r["task"], r["method"], r["seed"]) for r in rows]
    expected = [
        (t, m, s)
        for t in ("aircraft", "dubins")
        for m in [*methods.split(","), "optimum"]
        for s in ("0", "1")
    ]
    assert keys == expected
    assert list(rows[0]) == list(gen.ROW_COLUMNS)
    for r in rows:
        if r["method"] == "optimum":
            continue
        run = out / r["task"] / "runs" / r["method"] / f"seed{r['seed']}"
        episodes = read_csv(run / "episodes.csv")
        oracle = read_csv(out / r["task"] / "oracle" / f"seed{r['seed']}.csv")
        assert len(episodes) == int(r["starts"]) == 4
        wins = sum(e["outcome"] == "success" for e in episodes)
        assert float(r["success_pct"]) == pytest.approx(100.0 * wins / 4)
        assert int(r["successes"]) == wins
        assert int(r["collisions"]) == sum(e["outcome"] == "collision" for e in episodes)
        feasible = [i for i, o in enumerate(oracle) if o["status"] != "infeasible"]
        assert int(r["feasible_starts"]) == len(feasible)
        won = sum(episodes[i]["outcome"] == "success" for i in feasible)
        assert float(r["success_feasible_pct"]) == pytest.approx(100.0 * won / len(feasible))
        assert [e["start"] for e in episodes] == [o["x0"] for o in oracle]
    md = (out / "generality.md").read_text(encoding="utf-8")
    assert "## Per seed" in md and "## Targets" in md and "exact optimum" in md
    assert "| aircraft | SPT-CPACE (default) | 0 |" in md  # compare's labels
    assert "| aircraft | SPT-DGPQ | 0 |" in md and "SPT-DGPQ (default)" not in md
    data = json.loads((out / "generality.json").read_text(encoding="utf-8"))
    assert data["status"]["pending"] == [] and data["status"]["failed"] == []
    assert len(data["summary"]) == 2 * len(methods.split(","))
    assert (out / "dubins" / "compare.md").is_file()
    # resumable: nothing is re-run, the same table comes out
    res = gen.run_generality(gen.parse_args([*argv, "--out", str(out)]), echo=lambda m: None)
    assert res["ran"] == 0 and res["status"]["pending"] == []
    assert read_csv(out / "generality.csv") == rows
