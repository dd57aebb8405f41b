"""SPT-CPACE through the pipeline: ``ExperimentConfig(algo="spt-cpace")``, checkpoints, resume.

The resume contract is SPT-DGPQ's (``tests/learner/dgpq/test_checkpoint.py``): a run killed
at any point (here: SIGKILL of a ``spt-dgpq train --algo spt-cpace`` process after a random
delay) and resumed from its last checkpoint ends with the same model, counters, log and evaluation
records as the uninterrupted run with the same seed.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from spt_dgpq._errors import ConfigError
from spt_dgpq.cli import main
from spt_dgpq.learner import learner_names
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.state import compact_state
from spt_dgpq.pipeline.config import ExperimentConfig, config_hash
from spt_dgpq.pipeline.experiment import resume_experiment, run_experiment
from spt_dgpq.pipeline.rundir import CHECKPOINT_FILE, EPISODES_FILE, METRICS_FILE

MOTOR = "spt_dgpq/DCMotor-v0"
TINY = {"env_id": MOTOR, "algo": "spt-cpace", "steps": 1200, "eval_episodes": 10}
_WALL = {"time/wall_s", "time/compile_s", "time/steps_per_s"}


def deterministic(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in metrics.items() if k != "run_info"}


def model_state(path: Path) -> dict[str, Any]:
    agent = SPTCPace.load(path)
    out: dict[str, Any] = {f"s/{k}": v for k, v in compact_state(agent.buffers, agent.n).items()}
    out["rng"] = agent.rng.bit_generator.state
    out["stats"] = {
        k: v for k, v in vars(agent.stats).items() if k not in ("wall_time", "compile_time")
    }
    out["n"] = agent.n
    return out


def assert_same_model(a: Path, b: Path) -> None:
    ma, mb = model_state(a), model_state(b)
    assert set(ma) == set(mb)
    for key, va in ma.items():
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, mb[key], err_msg=key)
        else:
            assert va == mb[key], key


def rows(path: Path) -> list[dict[str, str]]:
    return [
        {k: v for k, v in r.items() if k not in _WALL}
        for r in csv.DictReader(path.read_text().splitlines())
    ]


# --------------------------------------------------------------------------- config


def test_algo_is_selectable_and_validated(config_error: Any) -> None:
    assert "spt-cpace" in learner_names() and ExperimentConfig().algo == "spt-cpace"  # default
    cfg = ExperimentConfig(**TINY, learner={"tol": 0.02}, checkpoint_every=100)
    assert ExperimentConfig.from_dict(cfg.to_dict()) == cfg
    assert config_hash(cfg) != config_hash({**cfg.to_dict(), "algo": "spt-dgpq", "learner": {}})
    env, agent = cfg.build()
    assert isinstance(agent, SPTCPace) and agent.config.tol == 0.02
    env.close()
    with config_error("learner.tol"):
        ExperimentConfig(**TINY, learner={"tol": -1})
    with config_error("learner: unknown SPT-CPACE"):
        ExperimentConfig(**TINY, learner={"lipschitz": 1.0})
    with config_error("reward"):
        ExperimentConfig(**TINY, reward="phi")
    with config_error("algo"):
        ExperimentConfig(**{**TINY, "algo": "cpace"})


# --------------------------------------------------------------------------- runs


def test_run_experiment_trains_saves_evaluates_and_is_deterministic(tmp_path: Path) -> None:
    cfg = ExperimentConfig(**TINY, seed=2)
    a = run_experiment(cfg, tmp_path / "a")
    b = run_experiment(cfg, tmp_path / "b")
    assert a["learner"]["name"] == "SPTCPace" and a["samples"] == 1200
    assert a["eval"] is not None and sum(a["outcomes"].values()) == 10
    assert deterministic(a) == deterministic(b)
    assert (tmp_path / "a" / EPISODES_FILE).read_bytes() == (
        tmp_path / "b" / EPISODES_FILE
    ).read_bytes()
    assert_same_model(tmp_path / "a" / "model.zip", tmp_path / "b" / "model.zip")
    assert run_experiment(cfg, tmp_path / "a") == a  # finished: nothing redone


def test_crashed_run_continues_from_its_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = ExperimentConfig(**TINY, seed=3, checkpoint_every=300, log_interval=200)
    crashed, fresh = tmp_path / "crashed", tmp_path / "fresh"
    original = SPTCPace.save

    def crash(self: SPTCPace, path: Any) -> Path:
        raise RuntimeError("simulated crash after training")

    monkeypatch.setattr(SPTCPace, "save", crash)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run_experiment(cfg, crashed)
    monkeypatch.setattr(SPTCPace, "save", original)
    assert (crashed / CHECKPOINT_FILE).is_file()
    assert not (crashed / METRICS_FILE).exists()
    resumed = run_experiment(cfg, crashed)
    assert 300 <= resumed["run_info"]["resumed_from"] <= 1200
    ref = run_experiment(cfg, fresh)
    assert deterministic(resumed) == deterministic(ref)
    assert (crashed / EPISODES_FILE).read_bytes() == (fresh / EPISODES_FILE).read_bytes()
    assert_same_model(crashed / "model.zip", fresh / "model.zip")
    assert rows(crashed / "progress.csv") == rows(fresh / "progress.csv")


def test_resume_experiment_raises_the_total_like_a_longer_run(tmp_path: Path) -> None:
    short = ExperimentConfig(**TINY, seed=4, checkpoint_every=250)
    run_experiment(short, tmp_path / "r", evaluate_policy=False, command="train")
    metrics, message = resume_experiment(tmp_path / "r", steps=1500)
    assert metrics is not None and "1500" in message
    longer = ExperimentConfig(**{**TINY, "steps": 1500}, seed=4, checkpoint_every=250)
    run_experiment(longer, tmp_path / "ref", evaluate_policy=False, command="train")
    assert_same_model(tmp_path / "r" / "model.zip", tmp_path / "ref" / "model.zip")
    done, message = resume_experiment(tmp_path / "r")
    assert done is None and "complete" in message


def test_another_runs_checkpoint_is_refused(tmp_path: Path) -> None:
    a = ExperimentConfig(**TINY, seed=5, checkpoint_every=300)
    b = ExperimentConfig(**TINY, seed=6, checkpoint_every=300)
    run_experiment(a, tmp_path / "a", evaluate_policy=False, command="train")
    run_experiment(b, tmp_path / "b", evaluate_policy=False, command="train")
    (tmp_path / "a" / "model.zip").unlink()
    (tmp_path / "a" / CHECKPOINT_FILE).write_bytes((tmp_path / "b" / CHECKPOINT_FILE).read_bytes())
    with pytest.raises(ConfigError, match="belongs to another run"):
        resume_experiment(tmp_path / "a")


# --------------------------------------------------------------------------- CLI


def ok(res: Result) -> Result:
    assert res.exit_code == 0, res.output
    return res


def test_cli_train_algo_and_evaluate(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["train", "--algo", "spt-cpace", "--env", MOTOR, "--steps", "800", "--seed", "1"]
    ok(CliRunner().invoke(main, [*args, "--out", str(out), "--no-progress"]))
    record = json.loads((out / "config.json").read_text())
    assert record["algo"] == "spt-cpace" and record["learner"]["name"] == "SPTCPace"
    res = ok(CliRunner().invoke(main, ["evaluate", str(out), "--episodes", "5"]))
    assert "evaluated" in res.output and (out / "eval" / EPISODES_FILE).is_file()
    res = CliRunner().invoke(main, ["train", "--resume", str(out), "--algo", "spt-dgpq"])
    assert res.exit_code != 0 and "--algo: cannot be combined with --resume" in res.output


def test_sigkill_at_a_random_point_then_resume_equals_uninterrupted(tmp_path: Path) -> None:
    """The checkpoint contract end to end: a real process killed, resumed by the CLI."""
    seed = int.from_bytes(os.urandom(4), "little")
    delay = float(np.random.default_rng(seed).uniform(0.0, 0.8))
    killed = tmp_path / "killed"
    args = ["train", "--algo", "spt-cpace", "--env", MOTOR, "--steps", "12000", "--seed", "3"]
    args += ["--log-interval", "500"]
    cli_tail = ["--checkpoint-every", "500", "--out", str(killed), "--no-progress"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "spt_dgpq.cli", *args, *cli_tail],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 90
        while not (killed / CHECKPOINT_FILE).exists():
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "no checkpoint after 90 s"
            time.sleep(0.01)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()
    at = SPTCPace.load_checkpoint(killed / CHECKPOINT_FILE).num_timesteps
    note = f"(seed {seed}, delay {delay:.3f} s, checkpoint at step {at})"
    assert proc.returncode == -signal.SIGKILL, f"the run finished before the kill {note}"
    assert not (killed / "model.zip").exists(), note
    res = ok(CliRunner().invoke(main, ["train", "--resume", str(killed)]))
    assert f"from the checkpoint at step {at} of 12000" in res.output, note
    ref = tmp_path / "ref"
    ok(CliRunner().invoke(main, [*args, "--out", str(ref), "--no-progress"]))
    assert_same_model(killed / "model.zip", ref / "model.zip")
    assert rows(killed / "progress.csv") == rows(ref / "progress.csv"), note
    sa = json.loads((killed / "train_stats.json").read_text())
    sb = json.loads((ref / "train_stats.json").read_text())
    assert {k: v for k, v in sa.items() if k not in _WALL} == {
        k: v for k, v in sb.items() if k not in _WALL
    }
    for d in (killed, ref):
        ok(CliRunner().invoke(main, ["evaluate", str(d), "--episodes", "20"]))
    assert (killed / "eval" / EPISODES_FILE).read_bytes() == (
        ref / "eval" / EPISODES_FILE
    ).read_bytes()
