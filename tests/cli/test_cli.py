"""Tests for the ``spt-dgpq`` command line (:mod:`spt_dgpq.cli`) and
:mod:`spt_dgpq.pipeline.rundir`.

Budgets are tiny (a few hundred steps, a handful of episodes): these pin the contracts (files,
keys, exit codes, messages), not learning quality.
"""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner, Result

from spt_dgpq._errors import ConfigError
from spt_dgpq._version import __version__
from spt_dgpq.cli import (
    EVAL_SEED_OFFSET,
    UniformRandomPolicy,
    main,
    make_env,
    parse_env_kwargs,
    parse_overrides,
)
from spt_dgpq.envs import BENCHMARK_IDS, ReachAvoidEnv
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.pipeline.rundir import make_run_dir, read_run_config, write_run_metadata

PITCH = "spt_dgpq/AircraftPitch-v0"


def run(*args: str) -> Result:
    return CliRunner().invoke(main, list(args))


def ok(result: Result) -> Result:
    assert result.exit_code == 0, (result.output, result.exception)
    return result


def assert_user_error(result: Result, *needles: str) -> str:
    """Exit code 2, exactly one stderr line ``error: ...`` containing ``needles``, no traceback."""
    assert result.exit_code == 2, (result.output, result.exception)
    assert "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "run"
    res = run(
        "train",
        "--algo",
        "spt-dgpq",  # the paper's learner: these tests read its model
        "--env",
        PITCH,
        "--steps",
        "300",
        "--seed",
        "1",
        "--out",
        str(out),
        "--no-progress",
        "--log-interval",
        "100",
    )
    ok(res)
    return out


# --------------------------------------------------------------------------- group


def test_version() -> None:
    res = ok(run("--version"))
    assert res.stdout.strip() == f"spt-dgpq {__version__}"


@pytest.mark.parametrize("cmd", [[], ["train"], ["evaluate"], ["bound"], ["demo"], ["envs"]])
def test_help(cmd: list[str]) -> None:
    res = ok(run(*cmd, "--help"))
    assert "Usage:" in res.stdout


def test_main_is_a_click_group() -> None:
    import click

    assert isinstance(main, click.Group)
    assert {"train", "evaluate", "bound", "demo", "envs"} <= set(main.commands)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["nocmd"], "No such command"),
        (["train", "--bogus"], "--bogus"),
        (["train", "--steps", "-5"], "--steps"),
        (["train", "--reward", "nope"], "--reward"),
        (["evaluate"], "RUN_DIR"),
        (["bound", "--eps", "-1"], "--eps"),
        (["bound", "--horizon", "abc"], "--horizon"),
    ],
)
def test_usage_errors_exit_2(args: list[str], needle: str) -> None:
    assert_user_error(run(*args), needle)


def test_standalone_mode_false_propagates() -> None:
    with pytest.raises(ConfigError, match="nope"):
        main.main(args=["train", "--env", PITCH, "--set", "nope=1"], standalone_mode=False)


def test_keyboard_interrupt_is_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def interrupted(self: SPTCPace, *args: Any, **kwargs: Any) -> SPTCPace:
        raise KeyboardInterrupt

    monkeypatch.setattr(SPTCPace, "learn", interrupted)  # the default learner
    res = run("train", "--env", PITCH, "--steps", "10", "--out", str(tmp_path / "r"))
    assert res.exit_code == 130
    assert "Traceback" not in res.output
    assert res.stderr.strip().splitlines()[-1] == "error: interrupted"


def _script_cmd() -> list[list[str]]:
    cmds = [[sys.executable, "-m", "spt_dgpq.cli"]]
    script = Path(sys.executable).parent / "spt-dgpq"
    if script.is_file():
        cmds.append([str(script)])
    return cmds


@pytest.mark.parametrize("cmd", _script_cmd(), ids=lambda c: Path(c[-1]).name)
def test_real_process_exit_code_and_one_line(cmd: list[str]) -> None:
    proc = subprocess.run(
        [*cmd, "train", "--env", PITCH, "--steps", "5", "--set", "not_a_setting=1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    assert "not_a_setting" in lines[0]
    assert proc.stdout == ""


# --------------------------------------------------------------------------- train


def test_train_writes_the_run_directory(run_dir: Path) -> None:
    for name in ("model.zip", "config.json", "versions.json", "progress.csv", "train_stats.json"):
        assert (run_dir / name).is_file(), name
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["command"] == "train"
    assert cfg["env_id"] == PITCH
    assert cfg["reward"] == "spt"
    assert cfg["env_kwargs"] == {}
    assert cfg["seed"] == 1
    assert cfg["steps"] == 300
    assert cfg["overrides"] == {}
    assert cfg["eval_seed_default"] == EVAL_SEED_OFFSET + 1
    learner = cfg["learner"]["config"]
    for key in ("gamma", "epsilon", "sigma_tol", "lipschitz", "budget", "length_scale"):
        assert key in learner
    assert cfg["env"]["horizon"] == 30
    assert cfg["env"]["n_actions"] == 3
    versions = json.loads((run_dir / "versions.json").read_text())
    assert versions["spt_dgpq"] == __version__
    assert versions["python"].count(".") == 2
    for dep in ("numpy", "scipy", "gymnasium", "matplotlib"):
        assert versions["dependencies"][dep], dep
    stats = json.loads((run_dir / "train_stats.json").read_text())
    assert stats["time/timesteps"] == 300
    rows = list(csv.DictReader((run_dir / "progress.csv").read_text().splitlines()))
    assert [int(r["time/timesteps"]) for r in rows] == [100, 200, 300]
    agent = SPTDGPQ.load(run_dir / "model.zip")
    assert agent.env_id == PITCH
    assert agent.num_timesteps == 300
    assert agent.seed == 1


def test_train_prints_a_summary(tmp_path: Path) -> None:
    res = ok(run("train", "--env", PITCH, "--steps", "200", "--out", str(tmp_path / "r")))
    out = res.stdout
    assert out.startswith("trained SPT-CPACE on")  # the default learner
    assert "steps/s" in out
    assert "samples" in out
    dgpq = ok(
        run(
            "train",
            "--algo",
            "spt-dgpq",
            "--env",
            PITCH,
            "--steps",
            "200",
            "--out",
            str(tmp_path / "d"),
        )
    )
    assert dgpq.stdout.startswith("trained SPT-DGPQ on") and "table size" in dgpq.stdout
    assert "episodes" in out
    assert str(tmp_path / "r") in out


def test_train_is_deterministic(tmp_path: Path) -> None:
    for name in ("a", "b"):
        ok(
            run(
                "train",
                "--algo",
                "spt-dgpq",
                "--env",
                PITCH,
                "--steps",
                "300",
                "--seed",
                "5",
                "--out",
                str(tmp_path / name),
            )
        )
    a = SPTDGPQ.load(tmp_path / "a" / "model.zip")
    b = SPTDGPQ.load(tmp_path / "b" / "model.zip")
    obs = np.random.default_rng(0).uniform(-1, 1, size=(100, a.obs_dim))
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))


def test_train_set_and_env_kwargs(tmp_path: Path) -> None:
    out = tmp_path / "r"
    res = run(
        "train",
        "--algo",
        "spt-dgpq",
        "--env",
        "spt_dgpq/DCMotor-v0",
        "--steps",
        "100",
        "--out",
        str(out),
        "--set",
        "gamma=0.9",
        "--set",
        "budget=20",
        "--set",
        "metric=l2",
        "--set",
        "length-scale=[0.2, 0.2, 0.2, 0.2]",
        "--env-kwargs",
        '{"horizon": 20}',
    )
    ok(res)
    cfg = read_run_config(out)
    assert cfg["overrides"] == {
        "gamma": 0.9,
        "budget": 20,
        "metric": "l2",
        "length_scale": [0.2, 0.2, 0.2, 0.2],
    }
    learner = cfg["learner"]["config"]
    assert learner["gamma"] == 0.9
    assert learner["budget"] == 20
    assert learner["metric"] == "l2"
    assert learner["length_scale"] == [0.2, 0.2, 0.2, 0.2]
    assert cfg["env_kwargs"]["horizon"] == 20
    # the SPT reward's Eq. 8 gamma follows the learner's
    assert cfg["env_kwargs"]["reward_kwargs"] == {"gamma": 0.9}
    assert cfg["env"]["horizon"] == 20
    agent = SPTDGPQ.load(out / "model.zip")
    inner = agent.env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    assert inner.horizon == 20
    assert agent.config.gamma == 0.9
    res = ok(run("evaluate", str(out), "--episodes", "3"))
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    assert metrics["horizon"] == 20


@pytest.mark.parametrize("reward", ["phi", "distance"])
def test_train_reward_choice(tmp_path: Path, reward: str) -> None:
    out = tmp_path / reward
    ok(run("train", "--env", PITCH, "--steps", "50", "--reward", reward, "--out", str(out)))
    assert read_run_config(out)["reward"] == reward
    assert read_run_config(out)["algo"] == "spt-dgpq"  # the default without the SPT reward
    agent = SPTDGPQ.load(out / "model.zip")
    inner = agent.env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    assert inner.reward_fn.name == reward
    ok(run("evaluate", str(out), "--episodes", "2"))


def test_train_default_out_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    ok(run("train", "--env", PITCH, "--steps", "20", "--seed", "3"))
    dirs = list((tmp_path / "runs").iterdir())
    assert len(dirs) == 1
    assert re.fullmatch(  # the default learner's name
        r"spt_dgpq_AircraftPitch-v0__spt-cpace__spt__seed3__\d{8}-\d{6}", dirs[0].name
    )
    assert (dirs[0] / "model.zip").is_file()


def test_train_with_progress_bar(tmp_path: Path) -> None:
    res = ok(
        run("train", "--env", PITCH, "--steps", "30", "--progress", "--out", str(tmp_path / "p"))
    )
    assert (tmp_path / "p" / "model.zip").is_file()
    assert "30/30" in res.stderr and "100%" in res.stderr  # tqdm's bar, on stderr
    quiet = ok(
        run("train", "--env", PITCH, "--steps", "30", "--no-progress", "--out", str(tmp_path / "q"))
    )
    assert "30/30" not in quiet.stderr


def test_train_unknown_set_key(tmp_path: Path) -> None:
    out = tmp_path / "never"
    args = ["--env", PITCH, "--steps", "10", "--set", "learning_rate=0.1"]
    res = run("train", *args, "--out", str(out))
    line = assert_user_error(res, "learning_rate", "--set")
    assert "gamma" in line  # lists the allowed keys
    assert not out.exists()  # nothing is written on a user error


@pytest.mark.parametrize(
    ("setting", "needle"),
    [
        ("gamma", "KEY=VALUE"),
        ("=3", "KEY=VALUE"),
        ("gamma=1.5", "gamma"),
        ("budget=0", "budget"),
        ("sigma_tol=2", "sigma_tol"),
        ("metric=l7", "metric"),
        ("obs_scale=abc", "obs_scale"),
    ],
)
def test_train_bad_set_value(tmp_path: Path, setting: str, needle: str) -> None:
    args = ["--algo", "spt-dgpq", "--env", PITCH, "--steps", "10", "--set", setting]
    res = run("train", *args, "--out", str(tmp_path))
    assert_user_error(res, needle)


@pytest.mark.parametrize("extra", [[], ["--steps", "10", "--set", "gamma=0.9"]])
def test_train_without_env_or_task_is_a_usage_error(tmp_path: Path, extra: list[str]) -> None:
    res = run("train", *extra, "--out", str(tmp_path / "x"))
    assert_user_error(res, "--env", "--task FILE", "no default env")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("env_id", ["spt_dgpq/Nope-v0", "NoSuchEnv-v3", "bad id !!", "CartPole-v1"])
def test_train_bad_env_id(tmp_path: Path, env_id: str) -> None:
    res = run("train", "--env", env_id, "--steps", "10", "--out", str(tmp_path / "x"))
    assert_user_error(res, "--env", env_id)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ("{bad json", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ('{"no_such_argument": 1}', "no_such_argument"),
        ('{"reward": "phi"}', "--reward"),
        ('{"horizon": 0}', "horizon"),
    ],
)
def test_train_bad_env_kwargs(tmp_path: Path, kwargs: str, needle: str) -> None:
    res = run(
        "train", "--env", PITCH, "--steps", "5", "--env-kwargs", kwargs, "--out", str(tmp_path)
    )
    assert_user_error(res, needle)


def test_train_out_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert_user_error(run("train", "--env", PITCH, "--steps", "5", "--out", str(f)))


# --------------------------------------------------------------------------- evaluate


def test_evaluate_writes_metrics_and_episodes(run_dir: Path) -> None:
    res = ok(run("evaluate", str(run_dir), "--episodes", "5"))
    metrics = json.loads((run_dir / "eval" / "metrics.json").read_text())
    assert metrics["n_episodes"] == 5
    assert metrics["seed"] == EVAL_SEED_OFFSET + 1  # default: disjoint from training
    assert metrics["env_id"] == PITCH
    assert metrics["horizon"] == 30
    for key in ("success_rate", "collision_rate", "mean_reach_time", "stable_rate"):
        assert key in metrics
    assert 0.0 <= metrics["success_rate"] <= 1.0
    assert 0.0 <= metrics["mean_reach_time"] <= 31.0
    assert metrics["stable_rate"] is None  # not measured for the aircraft by default
    rows = list(csv.DictReader((run_dir / "eval" / "episodes.csv").read_text().splitlines()))
    assert len(rows) == 5
    assert list(rows[0]) == ["episode", "start", "outcome", "reach_time", "stable", "steps"]
    out = res.stdout
    assert "success rate" in out
    assert "collision rate" in out
    assert "mean reach time" in out
    assert "stable rate" in out


def test_evaluate_deploy_override(run_dir: Path) -> None:
    ok(run("evaluate", str(run_dir), "--episodes", "5"))
    default = json.loads((run_dir / "eval" / "metrics.json").read_text())
    assert default["deploy"] == "lower"
    for deploy in ("optimistic", "lower"):
        ok(run("evaluate", str(run_dir), "--episodes", "5", "--deploy", deploy))
        m = json.loads((run_dir / f"eval-{deploy}" / "metrics.json").read_text())
        assert m["deploy"] == deploy and m["n_episodes"] == 5
    lower = json.loads((run_dir / "eval-lower" / "metrics.json").read_text())
    assert lower["success_rate"] == default["success_rate"]
    assert_user_error(run("evaluate", str(run_dir), "--deploy", "mean"))


def test_evaluate_seed_and_stability(run_dir: Path) -> None:
    ok(run("evaluate", str(run_dir), "--episodes", "4", "--seed", "7", "--stability"))
    m1 = json.loads((run_dir / "eval" / "metrics.json").read_text())
    assert m1["seed"] == 7
    assert m1["stable_rate"] is not None
    res = ok(run("evaluate", str(run_dir), "--episodes", "4", "--seed", "7", "--stability"))
    assert "stable rate" in res.stdout
    m2 = json.loads((run_dir / "eval" / "metrics.json").read_text())
    assert m1 == m2  # same seed, same metrics
    ok(run("evaluate", str(run_dir), "--episodes", "4", "--no-stability"))
    assert json.loads((run_dir / "eval" / "metrics.json").read_text())["stable_rate"] is None


def test_evaluate_dir_without_config(tmp_path: Path) -> None:
    assert_user_error(run("evaluate", str(tmp_path)), "no config.json", "spt-dgpq train")


def test_evaluate_missing_dir(tmp_path: Path) -> None:
    assert_user_error(run("evaluate", str(tmp_path / "nope")), "RUN_DIR")


def test_evaluate_corrupt_config(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text("{not json")
    assert_user_error(run("evaluate", str(tmp_path)), "config.json")
    (tmp_path / "config.json").write_text("[1, 2]")
    assert_user_error(run("evaluate", str(tmp_path)), "config.json")
    (tmp_path / "config.json").write_text("{}")
    assert_user_error(run("evaluate", str(tmp_path)), "env_id")


def test_evaluate_without_model(run_dir: Path, tmp_path: Path) -> None:
    d = tmp_path / "nomodel"
    d.mkdir()
    (d / "config.json").write_text((run_dir / "config.json").read_text())
    assert_user_error(run("evaluate", str(d)), "model.zip")


def test_evaluate_corrupt_model(run_dir: Path, tmp_path: Path) -> None:
    d = tmp_path / "corrupt"
    d.mkdir()
    (d / "config.json").write_text((run_dir / "config.json").read_text())
    raw = (run_dir / "model.zip").read_bytes()
    (d / "model.zip").write_bytes(raw[: len(raw) // 2])
    assert_user_error(run("evaluate", str(d)), "model.zip")


def test_evaluate_bad_episodes(run_dir: Path) -> None:
    assert_user_error(run("evaluate", str(run_dir), "--episodes", "0"), "--episodes")


# --------------------------------------------------------------------------- bound


def test_bound_paper_worked_example() -> None:
    res = ok(
        run(
            "bound",
            "--eps",
            "0.1",
            "--gamma",
            "0.95",
            "--horizon",
            "100",
            "--d-max",
            "10",
            "--r-max",
            "1e5",
        )
    )
    out = res.stdout
    assert "33590.8" in out  # Eq. 8
    assert "7.99" in out  # eps_rec
    assert "637834.5" in out  # Lemma 1 monotonicity bound
    assert "vacuous" not in out


def test_bound_case_study_is_vacuous() -> None:
    res = ok(
        run(
            "bound",
            "--eps",
            "0.1",
            "--gamma",
            "0.95",
            "--horizon",
            "30",
            "--d-max",
            "1.5",
            "--r-max",
            "20",
        )
    )
    out = res.stdout
    assert "vacuous" in out
    assert "111.3" in out  # Eq. 8 bound for the case study
    assert "below the Eq. 8 lower bound" in out  # the reason from eps_rec_report


def test_bound_without_r_max_prints_bounds_only() -> None:
    out = ok(run("bound", "--horizon", "100", "--d-max", "10")).stdout
    assert "33590.8" in out
    assert "637834.5" in out
    assert "--r-max" in out
    assert "vacuous" not in out


def test_bound_json() -> None:
    res = ok(run("bound", "--r-max", "1e5", "--json"))
    data = json.loads(res.stdout)
    assert data["r_max_lower_bound"] == pytest.approx(33590.76, abs=0.01)
    assert data["eps_rec"] == pytest.approx(7.9852, abs=1e-3)
    assert data["vacuous"] is False
    data = json.loads(
        ok(run("bound", "--r-max", "20", "-T", "30", "--d-max", "1.5", "--json")).stdout
    )
    assert data["vacuous"] is True
    assert data["eps_rec"] is None
    assert data["reason"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--gamma", "1.5"], "gamma"),
        (["--gamma", "0"], "gamma"),
        (["--horizon", "0"], "T"),
        (["--d-max", "-1"], "d_max"),
        (["--r-max", "0"], "r_max"),
    ],
)
def test_bound_invalid(args: list[str], needle: str) -> None:
    assert_user_error(run("bound", *args), needle)


# --------------------------------------------------------------------------- demo and envs


def test_demo_tiny(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    res = ok(run("demo", "--steps", "50", "--episodes", "3", "--seed", "2", "--out", str(out)))
    text = res.stdout
    header = "| benchmark | policy | success % | collision % | mean reach time | stable % |"
    assert header in text
    table = [line for line in text.splitlines() if line.startswith("| ")]
    assert len(table) == 1 + 2 * len(BENCHMARK_IDS)
    for env_id in BENCHMARK_IDS:
        assert env_id in text  # settings block
        assert sum(env_id.split("/")[-1] in row for row in table) == 2
    assert "T = " in text and "d_max" in text and "r_max" in text
    results = json.loads((out / "results.json").read_text())
    assert results["steps"] == 50
    assert results["episodes"] == 3
    assert results["eval_seed"] == EVAL_SEED_OFFSET + 2
    assert len(results["results"]) == 2 * len(BENCHMARK_IDS)
    policies = {r["policy"].split()[0] for r in results["results"]}
    assert policies == {"random", "spt-cpace"}  # the default learner
    assert results["algo"] == "spt-cpace" and "spt-cpace:" in text
    for r in results["results"]:
        assert r["metrics"]["n_episodes"] == 3
        assert 0.0 <= r["success_rate"] <= 1.0
    assert set(results["settings"]) == set(BENCHMARK_IDS)
    assert (out / "versions.json").is_file()
    for env_id in BENCHMARK_IDS:  # one run_experiment run directory per benchmark
        assert (out / env_id.split("/")[-1] / "metrics.json").is_file()


def test_envs_lists_benchmarks() -> None:
    out = ok(run("envs")).stdout
    for env_id in BENCHMARK_IDS:
        assert env_id in out
    data = json.loads(ok(run("envs", "--json")).stdout)
    assert set(BENCHMARK_IDS) <= set(data)
    for env_id in BENCHMARK_IDS:
        inner = gym.make(env_id).unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        s = data[env_id]
        assert s["horizon"] == inner.horizon
        assert s["n_actions"] == inner.action_space.n
        assert s["state_dim"] == inner.task.dim
        assert s["state_labels"] == list(inner.state_labels)
        assert ", ".join(inner.state_labels) in out  # the table names the states
        assert s["d_max"] == pytest.approx(inner.task.distance_bound)
        assert s["r_max"] == pytest.approx(inner.reward_fn.r_max)  # type: ignore[attr-defined]


# --------------------------------------------------------------------------- helpers


def test_parse_overrides() -> None:
    assert parse_overrides([]) == {}
    got = parse_overrides(
        ["gamma=0.9", "metric=l2", "epsilon1=null", "sigma-tol=0.4", "length_scale=[0.1,0.2]"]
    )
    assert got == {
        "gamma": 0.9,
        "metric": "l2",
        "epsilon1": None,
        "sigma_tol": 0.4,
        "length_scale": [0.1, 0.2],
    }
    assert parse_overrides(["budget=5", "budget=7"]) == {"budget": 7}
    with pytest.raises(ConfigError, match="'nope'"):
        parse_overrides(["nope=1"])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_overrides(["gamma"])


def test_parse_env_kwargs() -> None:
    assert parse_env_kwargs(None) == {}
    assert parse_env_kwargs('{"horizon": 5}') == {"horizon": 5}
    for bad in ("{", "3", '"x"', '{"reward": "spt"}'):
        with pytest.raises(ConfigError, match="--env-kwargs"):
            parse_env_kwargs(bad)


def test_make_env_passes_reward() -> None:
    env = make_env(PITCH, "distance", {"horizon": 12})
    inner = env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    assert inner.reward_fn.name == "distance"
    assert inner.horizon == 12
    assert env.spec is not None and env.spec.kwargs["reward"] == "distance"


def test_uniform_random_policy() -> None:
    p1, p2 = UniformRandomPolicy(3, seed=4), UniformRandomPolicy(3, seed=4)
    obs = np.zeros(4)
    a1 = [int(p1.predict(obs)[0]) for _ in range(50)]
    a2 = [int(p2.predict(obs)[0]) for _ in range(50)]
    assert a1 == a2
    assert set(a1) == {0, 1, 2}
    act, state = p1.predict(obs)
    assert act.shape == () and state is None
    batch, _ = p1.predict(np.zeros((6, 4)))
    assert batch.shape == (6,)
    assert batch.dtype == np.int64


# --------------------------------------------------------------------------- runs.py


def test_make_run_dir_automatic_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    a = make_run_dir(None, "spt_dgpq/DCMotor-v0", "spt-dgpq", "phi", 4)
    assert a.is_dir()
    assert a.parent == Path("runs")
    assert re.fullmatch(r"spt_dgpq_DCMotor-v0__spt-dgpq__phi__seed4__\d{8}-\d{6}", a.name)
    b = make_run_dir(None, "spt_dgpq/DCMotor-v0", "spt-dgpq", "phi", 4)
    assert b != a and b.is_dir()  # never reuses a directory


def test_make_run_dir_explicit(tmp_path: Path) -> None:
    target = tmp_path / "x" / "y"
    assert make_run_dir(target, "spt_dgpq/DCMotor-v0") == target
    assert target.is_dir()
    assert make_run_dir(str(target), "ignored") == target  # existing dir is fine
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(ConfigError, match="not a directory"):
        make_run_dir(f, "spt_dgpq/DCMotor-v0")


def test_run_metadata_roundtrip(tmp_path: Path) -> None:
    cfg = {"env_id": PITCH, "seed": 3, "nested": {"a": [1, 2]}}
    write_run_metadata(tmp_path / "r", cfg)
    assert read_run_config(tmp_path / "r") == cfg
    versions = json.loads((tmp_path / "r" / "versions.json").read_text())
    assert {"spt_dgpq", "python", "platform", "dependencies"} <= set(versions)
    assert set(versions["dependencies"]) >= {"numpy", "scipy", "gymnasium", "matplotlib"}
    assert versions["dependencies"]["numpy"] == np.__version__
    with pytest.raises(ConfigError, match="JSON"):
        write_run_metadata(tmp_path / "r", {"bad": object()})
    assert read_run_config(tmp_path / "r") == cfg  # untouched


def test_read_run_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"RUN_DIR: no config\.json in .*spt-dgpq train"):
        read_run_config(tmp_path)
    with pytest.raises(ConfigError, match="not a directory"):
        read_run_config(tmp_path / "missing")
    (tmp_path / "config.json").write_text("{oops")
    with pytest.raises(ConfigError, match="corrupt"):
        read_run_config(tmp_path)
    (tmp_path / "config.json").write_text('"a string"')
    with pytest.raises(ConfigError, match="JSON object"):
        read_run_config(tmp_path)


# --------------------------------------------------------------------------- the default learner


def test_train_defaults_to_spt_cpace_and_takes_its_settings(tmp_path: Path) -> None:
    out = tmp_path / "c"
    ok(run("train", "--env", PITCH, "--steps", "60", "--set", "shield_depth=5", "--out", str(out)))
    stored = read_run_config(out)
    assert stored["algo"] == "spt-cpace" and stored["experiment"]["algo"] == "spt-cpace"
    agent = SPTCPace.load(out / "model.zip")
    assert agent.config.shield_depth == 5 and agent.num_timesteps == 60
    res = ok(run("evaluate", str(out), "--episodes", "3", "--deploy", "optimistic"))
    assert "3 episodes" in res.stdout
    metrics = json.loads((out / "eval-optimistic" / "metrics.json").read_text())
    assert metrics["deploy"] == "optimistic" and metrics["n_episodes"] == 3


def test_a_dgpq_setting_with_the_default_learner_names_the_fix(tmp_path: Path) -> None:
    out = tmp_path / "never"
    res = run("train", "--env", PITCH, "--steps", "10", "--set", "lipschitz=0.1", "--out", str(out))
    line = assert_user_error(res, "--set: unknown SPT-CPACE (algo 'spt-cpace') settings")
    assert "['lipschitz'] is a DGPQConfig setting of SPT-DGPQ: pass --algo spt-dgpq" in line
    assert not out.exists()


def test_train_help_names_the_default_learner() -> None:
    text = " ".join(ok(run("train", "--help")).stdout.split())
    assert "[default: spt-cpace with --reward spt, spt-dgpq with --reward phi or distance]" in text
    demo = " ".join(ok(run("demo", "--help")).stdout.split())
    assert "--algo [spt-cpace|spt-dgpq]" in demo and "[default: spt-cpace]" in demo
