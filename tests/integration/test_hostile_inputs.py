"""Hostile inputs that gave a traceback or a silent wrong result now give one clear line.

Each case is one found by trying the library as a hostile user would: a corrupt counter in a
model file, seeds and callbacks of the wrong type, a lock file with an absurd pid, a method
given twice to ``compare``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest

from spt_dgpq import ConfigError, SaveFileError
from spt_dgpq.learner import SPTDGPQ, SPTCPace
from spt_dgpq.pipeline.lock import LOCK_FILE, lock_owner, pid_alive, writer_lock
from spt_dgpq.studies.compare.config import CompareConfig
from tests.integration.savefiles import rewrite_meta

MOTOR = "spt_dgpq/DCMotor-v0"


@pytest.mark.parametrize("cls", [SPTDGPQ, SPTCPace])
@pytest.mark.parametrize("value", [-5, 1.5, "3", True])
def test_a_model_with_an_impossible_step_count_is_refused(
    cls: Any, value: Any, tmp_path: Path
) -> None:
    path = cls(gym.make(MOTOR), seed=0).learn(150).save(tmp_path / "m.zip")
    rewrite_meta(path, lambda m: m.update(num_timesteps=value))
    with pytest.raises(SaveFileError, match="num_timesteps: must be an integer >= 0"):
        cls.load(path)


@pytest.mark.parametrize("cls", [SPTDGPQ, SPTCPace])
@pytest.mark.parametrize("seed", [1.5, "0", -1, True])
def test_a_seed_that_is_not_a_natural_number_is_one_line(cls: Any, seed: Any) -> None:
    with pytest.raises(ConfigError, match=r"^seed: must be an integer >= 0"):
        cls(gym.make(MOTOR), seed=seed)


@pytest.mark.parametrize("cls", [SPTDGPQ, SPTCPace])
def test_a_callback_that_is_not_callable_is_one_line(cls: Any) -> None:
    agent = cls(gym.make(MOTOR), seed=0)
    with pytest.raises(ConfigError, match=r"^callback: must be a function callback\(agent\)"):
        agent.learn(10, callback=5)
    assert agent.num_timesteps == 0  # refused before anything ran


@pytest.mark.parametrize("text", [str(2**40), "1e23", '{"pid": 1099511627776, "command": "x"}'])
def test_a_lock_with_an_absurd_pid_is_stale(text: str, tmp_path: Path) -> None:
    (tmp_path / LOCK_FILE).write_text(text)
    owner = lock_owner(tmp_path)
    assert owner is not None and not pid_alive(owner[0])
    with writer_lock(tmp_path, "test"):  # taken over, no OverflowError
        assert json.loads((tmp_path / LOCK_FILE).read_text())["command"] == "test"


def test_compare_refuses_a_method_given_twice() -> None:
    with pytest.raises(ConfigError, match=r"^methods: 'spt-cpace' is given twice"):
        CompareConfig(env_id=MOTOR, methods=("spt-cpace", "spt-cpace"))


@pytest.mark.parametrize("bad", [{}, "garbage", {"success_rate": "x"}, "nan-rate"])
def test_a_stored_evaluation_that_no_run_writes_is_not_finished(bad: Any, tmp_path: Path) -> None:
    from spt_dgpq.pipeline import ExperimentConfig, is_finished, run_experiment

    cfg = ExperimentConfig(env_id=MOTOR, steps=100, eval_episodes=3)
    run_experiment(cfg, tmp_path / "run")
    assert is_finished(tmp_path / "run", cfg)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    metrics["eval"] = (
        {**metrics["eval"], "success_rate": float("nan")} if bad == "nan-rate" else bad
    )
    (tmp_path / "run" / "metrics.json").write_text(json.dumps(metrics))
    assert not is_finished(tmp_path / "run", cfg)  # redone, never shown as a number
    again = run_experiment(cfg, tmp_path / "run")
    assert again["eval"]["n_episodes"] == 3


def test_an_edited_oracle_cache_is_recomputed(tmp_path: Path) -> None:
    from spt_dgpq.studies.oracle_cache import read_oracle_csv as _read_oracle_csv

    good = (
        "start,x0,status,optimal,proved,lower_bound,nodes,method\n0,0.5 0.1,proved,7,True,7,9,m\n"
    )
    (tmp_path / "ok.csv").write_text(good)
    assert _read_oracle_csv(tmp_path / "ok.csv") is not None
    for edit in (",7,True,7,", ",-7,True,-7,", ",3,True,7,", ",7,yes,7,"):
        (tmp_path / "bad.csv").write_text(good.replace(",7,True,7,", edit))
        expect_ok = edit == ",7,True,7,"
        assert (_read_oracle_csv(tmp_path / "bad.csv") is not None) is expect_ok, edit


def _train(out: Path, *extra: str) -> Any:
    from click.testing import CliRunner

    from spt_dgpq.cli import main

    args = ["train", "--env", MOTOR, "--steps", "100", "--out", str(out), "--no-progress"]
    return CliRunner().invoke(main, [*args, *extra])


def test_train_never_replaces_a_compare_output(tmp_path: Path) -> None:
    from spt_dgpq.studies.compare.runner import run_compare

    out = tmp_path / "cmp"
    run_compare(
        CompareConfig(
            env_id=MOTOR, steps=100, seeds=1, starts=2, jobs=1, max_nodes=500,
            methods=("spt-cpace",), figures=False,
        ),
        out,
    )  # fmt: skip
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    res = _train(out)
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "something other than a run" in lines[0], res.output
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_train_never_replaces_an_old_run_of_another_seed(tmp_path: Path) -> None:
    run = tmp_path / "old"
    assert _train(run, "--seed", "3").exit_code == 0
    record = json.loads((run / "config.json").read_text())
    record.pop("config_hash")  # as 0.1.0 wrote it
    (run / "config.json").write_text(json.dumps(record))
    res = _train(run, "--seed", "4")
    assert res.exit_code == 2 and "holds a different experiment (seed" in res.output, res.output
    assert json.loads((run / "config.json").read_text())["experiment"]["seed"] == 3
    assert _train(run, "--seed", "4", "--overwrite").exit_code == 0


@pytest.mark.parametrize("cls", [SPTDGPQ, SPTCPace])
@pytest.mark.parametrize("env", [None, 5, "nope/Missing-v0"])
def test_a_learner_without_an_env_is_one_line(cls: Any, env: Any) -> None:
    with pytest.raises(ConfigError, match=r"^env: "):
        cls(env)


def test_bad_save_and_log_paths_and_seeds_are_one_line(tmp_path: Path) -> None:
    from spt_dgpq import evaluate

    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    for bad in (None, "", 5):
        with pytest.raises(ConfigError, match=r"^path: must be a file name"):
            agent.save(bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^path: cannot write .*File name too long"):
        agent.save(tmp_path / ("x" * 300))
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ConfigError, match=r"^log_dir: cannot use .*afile as a directory"):
        agent.learn(10, log_dir=tmp_path / "afile")
    with pytest.raises(ConfigError, match=r"^seed: must be an integer >= 0"):
        evaluate(agent, gym.make(MOTOR), n_episodes=2, seed=1.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^seed: must be an integer >= 0"):
        gym.make(MOTOR).reset(seed=1.5)  # type: ignore[arg-type]


def test_as_table_is_not_a_task_key(tmp_path: Path) -> None:
    from spt_dgpq.envs.taskfile import load_task

    src = Path(__file__).resolve().parents[2] / "examples" / "tasks" / "double_integrator.toml"
    (tmp_path / "t.toml").write_text("as_table = 5\n" + src.read_text())
    with pytest.raises(ConfigError, match=r"as_table") as info:
        load_task(tmp_path / "t.toml")
    assert "as_table" not in str(info.value).split("allowed:")[-1]


def test_resume_with_fewer_steps_than_trained_says_so(tmp_path: Path) -> None:
    from spt_dgpq.pipeline import resume_experiment

    run = tmp_path / "run"
    assert _train(run, "--steps", "300").exit_code == 0  # (the helper's 100 is overridden)
    metrics, message = resume_experiment(run, steps=100)
    assert metrics is None
    assert "already trained for 300 steps, more than --steps 100" in message


def test_a_lock_is_never_seen_empty(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    seen: list[str] = []
    real_link = os.link

    def spy(src: Any, dst: Any, **kw: Any) -> None:
        seen.append(Path(src).read_text())  # what the lock holds the moment it appears
        real_link(src, dst, **kw)

    monkeypatch.setattr(os, "link", spy)
    with writer_lock(tmp_path, "spt-dgpq test"):
        assert lock_owner(tmp_path) == (os.getpid(), "spt-dgpq test")
    assert seen and json.loads(seen[0])["pid"] == os.getpid()
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no temporary file left


def test_a_summary_with_a_rate_beyond_the_floats_is_corrupt_not_a_crash() -> None:
    from spt_dgpq.analysis.evaluation import valid_summary

    good = {
        "n_episodes": 5,
        "horizon": 10,
        "success_rate": 1.0,
        "collision_rate": 0.0,
        "mean_reach_time": 3.0,
        "success_reach_time_mean": 3.0,
    }
    assert valid_summary(good)
    for key in ("success_rate", "mean_reach_time", "success_reach_time_mean"):
        assert not valid_summary({**good, key: 10**400})  # float() raised OverflowError


@pytest.mark.parametrize(
    "run_info", [None, {}, {"train_s": "x"}, {"train_s": -1.0}, {"train_s": 1.0, "train_cpu_s": []}]
)
def test_metrics_whose_timings_no_run_writes_are_corrupt(run_info: Any) -> None:
    from spt_dgpq.pipeline.rundir import valid_counters

    metrics = {"train": {"timesteps": 5}, "run_info": {"train_s": 1.5, "train_cpu_s": None}}
    assert valid_counters(metrics)
    assert not valid_counters({**metrics, "run_info": run_info})
