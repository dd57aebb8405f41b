"""The commands that take a task file, with tiny budgets (CliRunner, in-process).

* ``oracle --task FILE|--env ID``: the CSV (one row per held-out start), the counts, the summary
  line, the held-out-start rule; ``--task`` and ``--env`` are exclusive;
* ``compare``: the table (per seed and mean, every method and the exact optimum), the CSV,
  resuming (nothing re-run), another setting into the same directory is refused;
* ``train --task`` / ``evaluate RUN_DIR [--task]`` / ``train --resume RUN_DIR --task``: built-in
  dynamics rebuild from the record; user code needs the file again, with a hash check;
* ``case-study --task`` and sweep specs with ``env = "task:FILE"`` (user code needs
  ``sweep --task``).

"A new process" is simulated by forgetting the trusted task files
(:func:`spt_dgpq.envs._taskcode.forget_trusted`).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from spt_dgpq._errors import ConfigError
from spt_dgpq.cli import main
from spt_dgpq.envs import TASK_ENV_ID, _taskcode, load_task
from spt_dgpq.learner.dqn.peer import peers_available
from spt_dgpq.pipeline.rundir import eval_seed, held_out_starts, read_run_config
from spt_dgpq.studies import oracle_cache
from spt_dgpq.studies.compare import runner as compare_module
from spt_dgpq.studies.compare.runner import (
    CompareConfig,
    compare_methods,
    compare_session,
    default_methods,
    execute_tasks,
    run_compare,
)
from spt_dgpq.studies.compare.runner import experiment as compare_experiment

TINY = """
name = "tiny-di"
horizon = 15
actions = [-1.0, 0.0, 1.0]

[dynamics]
type = "linear"
A = [[0.0, 1.0], [0.0, -0.1]]
B = [0.0, 1.0]
dt = 0.2

[initial_set]
type = "box"
low = [-0.6, -0.1]
high = [-0.4, 0.1]

[target]
type = "box"
low = [0.3, -0.6]
high = [0.7, 0.6]

[unsafe]
type = "ball"
center = [0.0, -1.5]
radius = 0.3
"""

CAR = '''
import numpy as np


class Car:
    """1-D car x' = x + v dt u (declares its step bound, so the oracle proves optima)."""

    state_dim = 1
    control_dim = 1

    def __init__(self, speed=1.0, dt=0.1):
        self.speed, self._dt = speed, dt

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
name = "car"
horizon = 20
actions = [-1.0, 1.0]

[dynamics]
code = "car.py:Car"

[dynamics.kwargs]
speed = 1.0

[initial_set]
type = "box"
low = [-0.9]
high = [-0.5]

[target]
type = "box"
low = [0.3]
high = [0.6]

[unsafe]
type = "box"
low = [-3.0]
high = [-2.5]
"""


@pytest.fixture(autouse=True)
def _fresh_trust() -> Iterator[None]:
    _taskcode.forget_trusted()
    yield
    _taskcode.forget_trusted()


def run(*args: str) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def ok(result: Result) -> Result:
    assert result.exit_code == 0, (result.output, result.exception)
    return result


def user_error(result: Result, *needles: str) -> str:
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(TINY, encoding="utf-8")
    return p


@pytest.fixture
def car(tmp_path: Path) -> Path:
    (tmp_path / "car.py").write_text(CAR, encoding="utf-8")
    p = tmp_path / "car.toml"
    p.write_text(CAR_TASK, encoding="utf-8")
    return p


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))


# --------------------------------------------------------------------------- oracle


def test_oracle_on_a_task_file(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "or"
    res = ok(run("oracle", "--task", tiny, "--starts", 6, "--seed", 2, "--out", out))
    rows = read_csv(out / "oracle.csv")
    assert len(rows) == 6
    assert set(rows[0]) >= {"start", "x0", "status", "optimal", "proved", "lower_bound", "nodes"}
    # the starts are the held-out starts of training seed 2
    starts = held_out_starts(load_task(tiny).task, eval_seed(2), 6)
    got = np.array([[float(v) for v in r["x0"].split()] for r in rows])
    assert np.array_equal(got, starts)
    assert all(r["status"] == "proved" for r in rows)
    summary = json.loads((out / "oracle.json").read_text(encoding="utf-8"))
    assert summary["proved"] == 6 and summary["unproved"] == summary["infeasible"] == 0
    assert "proved: 6" in res.stdout and "unproved: 0" in res.stdout
    assert "infeasible: 0" in res.stdout
    assert "tiny-di: 6 starts: 6 proved (mean optimum" in res.stdout


def test_oracle_on_an_env_id_and_budget(tmp_path: Path) -> None:
    out = tmp_path / "or"
    res = ok(
        run(
            "oracle",
            "--env",
            "spt_dgpq/AircraftPitch-v0",
            "--starts",
            3,
            "--max-nodes",
            1,
            "--out",
            out,
        )
    )
    rows = read_csv(out / "oracle.csv")
    assert len(rows) == 3
    assert {r["status"] for r in rows} <= {"unproved", "proved"}
    assert "AircraftPitch-v0: 3 starts:" in res.stdout


def test_oracle_needs_exactly_one_of_task_and_env(tiny: Path) -> None:
    user_error(run("oracle", "--task", tiny, "--env", "spt_dgpq/DCMotor-v0"), "--task")
    user_error(run("oracle"), "--task: pass a task file")
    user_error(run("oracle", "--env", "spt_dgpq/Task-v0"), "needs a task")
    bad = tiny.with_name("bad.toml")
    bad.write_text(TINY.replace("horizon = 15", "horizon = -1"), encoding="utf-8")
    user_error(run("oracle", "--task", bad), "bad.toml: horizon: must be")


# --------------------------------------------------------------------------- compare


def test_compare_table_resume_and_mismatch(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = ["compare", "--task", tiny, "--steps", 150, "--seeds", 2, "--starts", 4]
    res = ok(run(*args, "--jobs", 2, "--out", out, "--no-figures", "--no-progress"))
    methods = ["spt-cpace", "spt-dgpq", "dgpq-paper"] + (["dqn"] if peers_available() else [])
    rows = read_csv(out / "compare.csv")
    keys = [(r["method"], r["seed"]) for r in rows]
    expected = [(m, s) for m in [*methods, "optimum"] for s in ("0", "1", "mean")]
    assert keys == expected
    for r in rows:
        assert 0.0 <= float(r["success_pct"]) <= 100.0
        assert float(r["train_s"]) >= 0.0
        if r["method"] != "optimum":  # the learners' training CPU seconds are kept too
            assert 0.0 < float(r["train_cpu_s"]) <= 2.0 * float(r["train_s"]) + 1.0
        assert int(r["starts"]) == (8 if r["seed"] == "mean" else 4)
    opt = [r for r in rows if r["method"] == "optimum" and r["seed"] != "mean"]
    assert all(
        float(r["success_pct"]) == 100.0 and float(r["time_over_optimum"]) == 1.0 for r in opt
    )
    for r in rows:  # a learner is never faster than the proved optimum
        if r["time_over_optimum"]:
            assert float(r["time_over_optimum"]) >= 1.0 - 1e-12
    md = (out / "compare.md").read_text(encoding="utf-8")
    assert (
        "| method | seed | success % | collision % | mean reach time | time / optimum | train s |"
        in md
    )
    assert "SPT-CPACE (default)" in md and "DGPQ (paper)" in md and "exact optimum" in md
    assert "| SPT-DGPQ |" in md and "SPT-DGPQ (default)" not in md
    assert "printed" not in md  # the printed variant is opt-in
    assert "SPT-CPACE (default)" in res.stdout
    # every run saw the same held-out starts as the oracle; the counts are those of the records
    for k in (0, 1):
        oracle = read_csv(out / "oracle" / f"seed{k}.csv")
        episodes = read_csv(out / "runs" / "spt-dgpq" / f"seed{k}" / "episodes.csv")
        assert [o["x0"] for o in oracle] == [e["start"] for e in episodes]
        (row,) = [r for r in rows if r["method"] == "spt-dgpq" and r["seed"] == str(k)]
        wins = sum(e["outcome"] == "success" for e in episodes)
        assert int(row["successes"]) == wins
        assert float(row["success_pct"]) == pytest.approx(100.0 * wins / len(episodes))
        infeasible = sum(o["status"] == "infeasible" for o in oracle)
        assert int(row["feasible_starts"]) == len(oracle) - infeasible
        assert int(row["unproved_optima"]) == sum(o["status"] == "unproved" for o in oracle)
    results = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert results["config"]["steps"] == 150 and len(results["rows"]) == len(rows)
    # resumable: the same command re-runs nothing
    again = ok(run(*args, "--jobs", 1, "--out", out, "--no-figures", "--no-progress"))
    assert "0 task(s) run" in again.stdout
    assert read_csv(out / "compare.csv") == rows
    # other settings into the same directory: refused, naming the difference
    other = ["compare", "--task", tiny, "--steps", 160, "--seeds", 2, "--starts", 4]
    user_error(run(*other, "--out", out, "--no-figures"), "steps=150 there", "steps=160 here")


def test_compare_on_an_env_id_with_a_method_subset(tmp_path: Path) -> None:
    user_error(run("compare", "--env", "spt_dgpq/AircraftPitch-v0", "--methods", "nope"), "methods")
    out = tmp_path / "one"
    res = ok(
        run(
            "compare",
            "--env",
            "spt_dgpq/AircraftPitch-v0",
            "--steps",
            100,
            "--seeds",
            1,
            "--starts",
            3,
            "--jobs",
            1,
            "--methods",
            "dgpq-paper,dgpq-printed",
            "--set",
            "lipschitz=0.5",
            "--out",
            out,
            "--no-figures",
            "--progress",
        )
    )
    assert "compare" in res.stderr and "3/3" in res.stderr  # the bar over the runs
    rows = read_csv(out / "compare.csv")
    assert [r["method"] for r in rows] == [
        *["dgpq-paper"] * 2,
        *["dgpq-printed"] * 2,
        *["optimum"] * 2,
    ]
    learner = read_run_config(out / "runs" / "dgpq-paper" / "seed0")["experiment"]["learner"]
    assert learner == {"lipschitz": 0.5, "deploy": "optimistic"}
    printed = read_run_config(out / "runs" / "dgpq-printed" / "seed0")["experiment"]["learner"]
    assert printed == {"lipschitz": 0.5, "algorithm": "printed", "deploy": "optimistic"}
    assert "Alg. 1 as printed (paper)" in res.stdout
    user_error(run("compare", "--env", "spt_dgpq/AircraftPitch-v0", "--set", "lipshitz=1"), "--set")
    bad = tmp_path / "bad"
    user_error(
        run("compare", "--env", "spt_dgpq/AircraftPitch-v0", "--set", "lipschitz=-1", "--out", bad),
        "learner.lipschitz",
    )
    assert not bad.exists()  # validated before any directory is made
    assert "AircraftPitch-v0" in (out / "compare.md").read_text(encoding="utf-8")
    assert "DGPQ (paper)" in res.stdout and not (out / "figures").exists()


def test_compare_session_partial_rows_then_resume(tiny: Path, tmp_path: Path) -> None:
    """The plan API (what the generality suite uses): per-seed rows of what is finished."""
    cfg = CompareConfig(
        env_id=TASK_ENV_ID,
        env_kwargs=load_task(tiny).env_kwargs(),
        label="tiny",
        steps=120,
        seeds=2,
        starts=3,
        jobs=1,
        methods=("spt-dgpq", "dgpq-printed"),
        figures=False,
    )
    out = tmp_path / "plan"
    with compare_session(cfg, out, echo=lambda m: None) as plan:
        assert sorted(t.key for t in plan.tasks) == [
            "dgpq-printed/seed0",
            "dgpq-printed/seed1",
            "oracle/seed0",
            "oracle/seed1",
            "spt-dgpq/seed0",
            "spt-dgpq/seed1",
        ]
        first = [t for t in plan.tasks if t.key in ("oracle/seed0", "spt-dgpq/seed0")]
        failed = execute_tasks(first, 1, lambda t: plan.record(t.key, t.result))
        assert failed == [] and not plan.done
        rows = plan.seed_rows()
        assert [(r["method"], r["seed"]) for r in rows] == [("spt-dgpq", 0), ("optimum", 0)]
        assert rows[0]["starts"] == 3 and rows[1]["proved_optima"] == 3
    res = run_compare(cfg, out, progress=False, echo=lambda m: None)
    assert {"spt-dgpq/seed0", "oracle/seed0"} <= set(res["reused"])
    assert sorted(res["trained"]) == [
        "dgpq-printed/seed0",
        "dgpq-printed/seed1",
        "oracle/seed1",
        "spt-dgpq/seed1",
    ]
    assert [r["method"] for r in res["rows"]] == [
        *["spt-dgpq"] * 3,
        *["dgpq-printed"] * 3,
        *["optimum"] * 3,
    ]
    assert rows[0] == res["rows"][0]  # the same row, before and after


def test_compare_oracle_continues_a_killed_seed(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An oracle seed saves its rows every 50 starts; a killed one continues from there."""
    cfg = CompareConfig(
        env_id=TASK_ENV_ID, env_kwargs=load_task(tiny).env_kwargs(), starts=120, seeds=1
    )
    solve = oracle_cache.min_reach_times
    asked: list[int] = []
    die_at = [2]

    def counting(env: Any, starts: Any, **kw: Any) -> Any:
        asked.append(len(starts))
        if len(asked) == die_at[0]:
            raise KeyboardInterrupt  # the worker dies in this chunk
        return solve(env, starts, **kw)

    monkeypatch.setattr(oracle_cache, "min_reach_times", counting)  # where the solve loop is
    out = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        compare_module.oracle_one(cfg, 0, out)
    assert len(read_csv(out / "oracle" / "seed0.partial.csv")) == 50
    assert compare_module.cached_oracle(cfg, 0, out) is None
    asked.clear()
    die_at[0] = 0  # never
    again = compare_module.oracle_one(cfg, 0, out)
    assert asked == [50, 20]  # only the starts after the saved 50
    assert not (out / "oracle" / "seed0.partial.csv").exists()
    fresh = compare_module.oracle_one(cfg, 0, tmp_path / "fresh")
    assert again["rows"] == fresh["rows"]
    assert [r["start"] for r in again["rows"]] == list(range(120))
    assert compare_module.cached_oracle(cfg, 0, out) is not None


# --------------------------------------------------------------------------- train / evaluate


def test_train_and_evaluate_a_builtin_task(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # the automatic run directory goes under ./runs
    out = tmp_path / "run"
    ok(run("train", "--task", tiny, "--steps", 120, "--out", out, "--no-progress"))
    cfg = read_run_config(out)
    assert cfg["env_id"] == "spt_dgpq/Task-v0"
    assert cfg["experiment"]["env_kwargs"]["task"] == load_task(tiny).to_dict()
    _taskcode.forget_trusted()
    ok(run("evaluate", out, "--episodes", 3))  # pure data: no file needed
    ok(run("evaluate", out, "--episodes", 3, "--task", tiny))  # the same task: fine
    other = tiny.with_name("other.toml")
    other.write_text(TINY.replace("horizon = 15", "horizon = 16"), encoding="utf-8")
    user_error(run("evaluate", out, "--task", other), "--task:", "differs", "horizon")
    user_error(run("train", "--task", tiny, "--env", "spt_dgpq/DCMotor-v0"), "--task")
    # the automatic run name comes from the task
    auto = ok(run("train", "--task", tiny, "--steps", 0, "--no-progress"))
    assert "task-tiny-di" in auto.stdout
    assert [p.name.startswith("task-tiny-di") for p in (tmp_path / "runs").iterdir()] == [True]


def test_train_evaluate_and_resume_a_user_code_task(car: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    ok(
        run(
            "train",
            "--task",
            car,
            "--steps",
            200,
            "--checkpoint-every",
            50,
            "--out",
            out,
            "--no-progress",
        )
    )
    record = read_run_config(out)["experiment"]["env_kwargs"]["task"]
    assert record["source"]["sha256"] == _taskcode.file_sha256(car)
    assert record["source"]["file"] == str(car.resolve())
    _taskcode.forget_trusted()  # a new process: only the run directory
    user_error(run("evaluate", out, "--episodes", 2), "user code", f"--task {car.resolve()}")
    user_error(run("train", "--resume", out), "user code", "--task")
    ok(run("evaluate", out, "--episodes", 2, "--task", car))
    _taskcode.forget_trusted()
    edited = car.with_name("edited.toml")
    edited.write_text(CAR_TASK.replace("horizon = 20", "horizon = 21"), encoding="utf-8")
    user_error(run("evaluate", out, "--task", edited), "is not the task file", "sha256")
    res = ok(run("train", "--resume", out, "--task", car, "--steps", 260, "--no-progress"))
    assert "260" in res.stdout


# --------------------------------------------------------------------------- case study, sweep


def test_case_study_on_a_task_file(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "cs"
    res = ok(run("case-study", "--task", tiny, "--steps", 150, "--starts", 4, "--out", out))
    summary = json.loads((out / "task-tiny-di" / "summary.json").read_text(encoding="utf-8"))
    assert summary["starts"] == 4 and summary["env_id"] == "spt_dgpq/Task-v0"
    assert "task-tiny-di" in res.stdout


def test_sweep_with_task_files(tiny: Path, car: Path, tmp_path: Path) -> None:
    spec = tmp_path / "sweep.toml"
    spec.write_text(
        'name = "tasks"\nsteps = 60\neval_episodes = 2\n[grid]\nenv = ["task:tiny.toml"]\n'
        "[grid.env_kwargs]\nhorizon = [10, 12]\n",
        encoding="utf-8",
    )
    res = ok(run("sweep", spec, "--jobs", 2, "--out", tmp_path / "sw"))
    assert "task:tiny.toml" in res.stdout
    assert len(read_csv(tmp_path / "sw" / "results.csv")) == 2
    # a task with user code must be passed explicitly as well
    spec2 = tmp_path / "sweep2.toml"
    spec2.write_text(
        'name = "car"\nsteps = 40\neval_episodes = 2\n[fixed]\nenv = "task:car.toml"\n',
        encoding="utf-8",
    )
    user_error(run("sweep", spec2, "--out", tmp_path / "sw2"), "fixed.env", "--task")
    ok(run("sweep", spec2, "--task", car, "--jobs", 2, "--out", tmp_path / "sw2"))
    missing = tmp_path / "sweep3.toml"
    missing.write_text('[fixed]\nenv = "task:none.toml"\n', encoding="utf-8")
    user_error(run("sweep", missing), "fixed.env", "no such task file")


def test_envs_mentions_the_task_id() -> None:
    res = ok(run("envs"))
    assert "spt_dgpq/Task-v0" in res.stdout and "note:" not in res.stderr


# --------------------------------------------------------------------------- compare's methods


def test_compare_lists_the_default_learner_first() -> None:
    assert [m.key for m in compare_methods()] == [
        "spt-cpace",
        "spt-dgpq",
        "dgpq-paper",
        "dqn",
        "dgpq-printed",
    ]
    assert [m.label for m in compare_methods()[:3]] == [
        "SPT-CPACE (default)",
        "SPT-DGPQ",
        "DGPQ (paper)",
    ]
    assert default_methods() == ("spt-cpace", "spt-dgpq", "dgpq-paper", "dqn")


def test_compare_routes_each_learner_setting_to_the_learners_that_have_it() -> None:
    learner = {"lipschitz": 0.5, "shield_depth": 3, "lower_floor": 0.1}
    cfg = CompareConfig(env_id="spt_dgpq/AircraftPitch-v0", learner=learner)
    by_key = {m.key: m for m in compare_methods()}

    def settings(key: str) -> dict[str, Any]:
        exp = compare_experiment(cfg, by_key[key], 0)
        assert exp.algo == by_key[key].algo
        return dict(exp.learner)

    assert settings("spt-cpace") == {"shield_depth": 3, "lower_floor": 0.1}
    assert settings("spt-dgpq") == {"lipschitz": 0.5, "lower_floor": 0.1}
    assert settings("dgpq-paper") == {"lipschitz": 0.5, "lower_floor": 0.1, "deploy": "optimistic"}
    assert settings("dqn") == {}
    with pytest.raises(ConfigError) as err:  # taken by no method run: never dropped silently
        CompareConfig(env_id=TASK_ENV_ID, methods=("spt-cpace",), learner={"lipschitz": 0.5})
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("learner: setting 'lipschitz' is for spt-dgpq")
    assert "add spt-dgpq to methods (--methods)" in msg
    with pytest.raises(ConfigError, match=r"^learner: unknown setting 'bogus'"):
        CompareConfig(env_id=TASK_ENV_ID, learner={"bogus": 1})


def test_compare_figures_show_the_default_learner_as_a_policy(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first learner run (SPT-CPACE by default) is drawn from its model (with a gap map)."""
    from spt_dgpq.analysis import taskplots
    from spt_dgpq.learner.cpace.agent import SPTCPace

    seen: dict[str, Any] = {}

    def draw(env: Any, starts: Any, shown: dict[str, Any], *args: Any, **kwargs: Any) -> list[Path]:
        seen.update(shown)
        return []

    monkeypatch.setattr(taskplots, "draw_compare_figures", draw)
    cfg = CompareConfig(
        env_id=TASK_ENV_ID,
        env_kwargs=load_task(tiny).env_kwargs(),
        label="tiny",
        steps=100,
        seeds=1,
        starts=3,
        jobs=1,
        max_nodes=20_000,
        methods=("spt-cpace", "spt-dgpq"),
    )
    run_compare(cfg, tmp_path / "fig", progress=False, echo=lambda m: None)
    assert list(seen) == ["SPT-CPACE (default)", "SPT-DGPQ"]
    assert isinstance(seen["SPT-CPACE (default)"], SPTCPace)
    assert isinstance(seen["SPT-DGPQ"], list) and len(seen["SPT-DGPQ"]) == 3  # its records
