"""Regression tests: runs under hostile conditions never mix, lose or crash (issue 31, part).

Two threads writing one run directory (the writer lock is per thread, like per process); a run
whose ``config.json`` or task file was edited after training (evaluated or resumed only as
what the model was trained on); a resume whose model and checkpoint are both unreadable
(nothing deleted); records nested thousands of levels deep (one-line errors, never a
``RecursionError``); episode and start counts that cannot fit in memory (refused before
anything is allocated); records read back with values no run writes (a metrics.json's
training counters: the run is redone; a checkpoint's stats, saved settings that differ from
the identity's record: one-line errors, nothing changed).
"""

from __future__ import annotations

import json
import shutil
import threading
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner, Result

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq import _io
from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.analysis.evaluation import MAX_EVAL_BYTES, episode_bytes, evaluate
from spt_dgpq.cli import main
from spt_dgpq.learner import SPTDGPQ, SPTCPace
from spt_dgpq.oracle import api as oracle_api
from spt_dgpq.pipeline import ExperimentConfig, run_experiment
from spt_dgpq.pipeline import experiment as experiment_mod
from spt_dgpq.pipeline.evaluate import evaluate_run
from spt_dgpq.pipeline.experiment import is_finished
from spt_dgpq.pipeline.lock import LOCK_FILE, lock_owner, writer_lock
from spt_dgpq.pipeline.rundir import valid_counters
from spt_dgpq.studies.oracle_run import run_oracle
from spt_dgpq.studies.sweep import parse_spec, run_sweep
from tests.integration.savefiles import rewrite_meta

PITCH = "spt_dgpq/AircraftPitch-v0"
MOTOR = "spt_dgpq/DCMotor-v0"
TASKS = Path(__file__).resolve().parents[2] / "examples" / "tasks"
DEEP = 5000  # far beyond any parser's recursion limit


def cli(*args: str) -> Result:
    return CliRunner().invoke(main, list(args))


def ok(res: Result) -> Result:
    assert res.exit_code == 0, res.output
    return res


def one_line_error(res: Result, *needles: str) -> str:
    assert res.exit_code == 2, (res.output, res.exception)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def train_run(out: Path, *extra: str, steps: int = 300, env: str = PITCH) -> Path:
    ok(
        cli(
            "train",
            "--algo",
            "spt-dgpq",
            *(("--env", env) if "--task" not in extra else ()),
            "--steps",
            str(steps),
            "--out",
            str(out),
            "--log-interval",
            "100",
            *extra,
        )
    )
    return out


def snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def edit_config(run: Path, edit: Any) -> None:
    """Apply ``edit`` to the experiment in ``run/config.json`` (and its legacy top-level keys)."""
    path = run / "config.json"
    record = json.loads(path.read_text())
    edit(record["experiment"])
    edit(record)
    path.write_text(json.dumps(record))


def deep_json(depth: int = DEEP) -> str:
    return "[" * depth + "]" * depth


# =========================================================================== 1. threads


def test_a_second_thread_is_refused_like_a_second_process(tmp_path: Path) -> None:
    """The holder's own call stack re-enters the lock; another thread is refused."""
    held, release = threading.Event(), threading.Event()
    errors: list[str] = []
    kept: list[bool] = []

    def holder() -> None:
        with writer_lock(tmp_path, "spt-dgpq experiment", "run_dir"):
            with writer_lock(tmp_path, "spt-dgpq experiment", "run_dir"):  # re-entrant
                held.set()
                release.wait(30)
            kept.append((tmp_path / LOCK_FILE).exists())  # the outer hold keeps it

    t = threading.Thread(target=holder)
    t.start()
    assert held.wait(30)
    try:
        with pytest.raises(ConfigError) as info:
            with writer_lock(tmp_path, "spt-dgpq sweep", "--out"):
                errors.append("entered")  # pragma: no cover - the bug
    finally:
        release.set()
        t.join(30)
    msg = str(info.value)
    assert msg.startswith("--out: another `spt-dgpq experiment` (pid ") and "\n" not in msg
    assert "is writing to" in msg and not errors
    assert kept == [True] and not (tmp_path / LOCK_FILE).exists()
    with writer_lock(tmp_path, "spt-dgpq sweep", "--out"):  # free again, for any thread
        pass


def test_two_threads_running_experiments_into_one_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run that holds the directory finishes intact; the other is refused, not mixed."""
    d = tmp_path / "run"
    inside, release = threading.Event(), threading.Event()
    real = experiment_mod.train_learner

    def slow_train(cfg: ExperimentConfig, *args: Any, **kwargs: Any) -> Any:
        if cfg.seed == 0:  # the first run waits, holding the lock, until the second tried
            inside.set()
            release.wait(60)
        return real(cfg, *args, **kwargs)

    monkeypatch.setattr(experiment_mod, "train_learner", slow_train)
    results: dict[int, Any] = {}

    def run(seed: int) -> None:
        cfg = ExperimentConfig(env_id=PITCH, algo="spt-dgpq", seed=seed, steps=150)
        try:
            results[seed] = run_experiment(cfg, d, evaluate_policy=False)
        except Exception as exc:  # recorded, checked below
            results[seed] = exc

    first = threading.Thread(target=run, args=(0,))
    first.start()
    assert inside.wait(60)
    run(1)  # the second writer: this thread
    release.set()
    first.join(60)
    assert isinstance(results[1], ConfigError), results[1]
    assert "is writing to" in str(results[1]) and "\n" not in str(results[1])
    assert isinstance(results[0], dict) and results[0]["config"]["seed"] == 0
    assert json.loads((d / "config.json").read_text())["seed"] == 0
    assert json.loads((d / "metrics.json").read_text())["config"]["seed"] == 0


def test_threads_racing_for_a_new_directory_never_mix_runs(tmp_path: Path) -> None:
    """No KeyError, no lost marker, no "ok" for a run the directory does not hold."""
    for k in range(3):
        d = tmp_path / f"run{k}"
        start = threading.Barrier(2)
        results: dict[int, Any] = {}

        def run(
            seed: int,
            d: Path = d,
            start: threading.Barrier = start,
            results: dict[int, Any] = results,
        ) -> None:
            cfg = ExperimentConfig(env_id=PITCH, algo="spt-dgpq", seed=seed, steps=100)
            start.wait(30)
            try:
                results[seed] = run_experiment(cfg, d, evaluate_policy=False)
            except Exception as exc:  # recorded, checked below
                results[seed] = exc

        threads = [threading.Thread(target=run, args=(s,)) for s in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        done = [s for s, r in results.items() if isinstance(r, dict)]
        assert len(done) == 1, results
        other = results[1 - done[0]]
        assert isinstance(other, ConfigError) and "\n" not in str(other), other
        assert json.loads((d / "config.json").read_text())["seed"] == done[0]


# =========================================================================== 2. edited runs


def test_evaluate_refuses_a_config_json_edited_after_training(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", "--env-kwargs", '{"horizon": 40}')
    edit_config(run, lambda e: e["env_kwargs"].update(horizon=5))
    one_line_error(
        cli("evaluate", str(run), "--episodes", "3"),
        "config.json was changed since",
        "env_kwargs.horizon 40 when trained, 5 in config.json",
    )
    assert not (run / "eval").exists()
    with pytest.raises(ConfigError, match=r"config\.json was changed"):
        evaluate_run(run, episodes=3)


def test_evaluate_and_resume_refuse_an_edited_task(tmp_path: Path) -> None:
    """An edited task file is refused, and so is config.json edited to match it."""
    task = tmp_path / "t.toml"
    shutil.copy(TASKS / "double_integrator.toml", task)
    run = train_run(tmp_path / "r", "--task", str(task), "--checkpoint-every", "100")
    task.write_text(task.read_text().replace("horizon = 60 ", "horizon = 5 "))
    args = ("--task", str(task))
    one_line_error(cli("evaluate", str(run), "--episodes", "3", *args), "horizon: 60 recorded")
    edit_config(run, lambda e: e["env_kwargs"]["task"].update(horizon=5))
    why = "env_kwargs.task.horizon 60 when trained, 5 in config.json"
    one_line_error(cli("evaluate", str(run), "--episodes", "3", *args), why)
    one_line_error(cli("evaluate", str(run), "--episodes", "3"), why)
    assert not (run / "eval").exists()
    one_line_error(cli("train", "--resume", str(run), *args), why)  # a complete run
    (run / "model.zip").unlink()
    (run / "metrics.json").unlink()
    before = snapshot(run)
    one_line_error(cli("train", "--resume", str(run), *args), "checkpoint.zip", why)
    assert snapshot(run) == before


# =========================================================================== 3. unreadable files


def test_resume_with_a_corrupt_model_and_a_truncated_checkpoint_deletes_nothing(
    tmp_path: Path,
) -> None:
    run = train_run(tmp_path / "r", "--checkpoint-every", "100")
    (run / "model.zip").write_bytes(b"PK\x03\x04 not a model any more")
    ckpt = run / "checkpoint.zip"
    ckpt.write_bytes(ckpt.read_bytes()[:300])
    before = snapshot(run)
    line = one_line_error(
        cli("train", "--resume", str(run)),
        "both",
        "model.zip and checkpoint.zip are unreadable",
        "nothing was changed",
        "--overwrite",
    )
    assert "re-save the agent" not in line
    assert snapshot(run) == before  # metrics.json included
    # the advice works: the same settings with --overwrite start the run over
    train_run(run, "--checkpoint-every", "100", "--overwrite")
    assert SPTDGPQ.load(run / "model.zip").num_timesteps == 300


def test_resume_with_only_a_truncated_checkpoint_says_so(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", "--checkpoint-every", "100")
    (run / "model.zip").unlink()
    ckpt = run / "checkpoint.zip"
    ckpt.write_bytes(ckpt.read_bytes()[:300])
    before = snapshot(run)
    one_line_error(
        cli("train", "--resume", str(run)), "checkpoint.zip is unreadable", "--overwrite"
    )
    assert snapshot(run) == before


# =========================================================================== 4. deep nesting


def test_the_nesting_limit_of_json_records() -> None:
    ok_depth = "[" * _io.MAX_NESTING + "]" * _io.MAX_NESTING
    assert _io.loads_json(ok_depth, "f.json") == json.loads(ok_depth)
    for text in (f"[{ok_depth}]", deep_json(), "[" * DEEP):
        with pytest.raises(ConfigError, match=r"^f\.json: nested more than 100 levels deep"):
            _io.loads_json(text, "f.json")


def test_a_deeply_nested_config_json_is_a_one_line_error(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", steps=100)
    (run / "config.json").write_text('{"experiment": ' + deep_json() + "}")
    for args in (("evaluate", str(run), "--episodes", "2"), ("train", "--resume", str(run))):
        one_line_error(cli(*args), "config.json: nested more than 100 levels deep")
    res = cli("train", "--algo", "spt-dgpq", "--env", PITCH, "--steps", "100", "--out", str(run))
    one_line_error(res, "config.json")


def test_a_deeply_nested_metrics_json_is_redone_like_a_corrupt_one(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", steps=100)
    (run / "metrics.json").write_text('{"config_hash": ' + deep_json() + "}")
    train_run(run, steps=100)  # unreadable metrics: the run is not finished, it is redone
    assert isinstance(json.loads((run / "metrics.json").read_text())["config_hash"], str)


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("spec.json", '{"name": "s", "seeds": [0], "steps": 10, "grid": ' + deep_json() + "}"),
        ("spec.toml", 'name = "s"\nseeds = [0]\nsteps = 10\nx = ' + deep_json() + "\n"),
        ("spec.toml", 'name = "s"\nfixed.env_kwargs' + ".a" * DEEP + " = 1\n"),
        ("spec.toml", 'name = "s"\nx = ' + "{a = " * DEEP + "1" + "}" * DEEP + "\n"),
    ],
)
def test_a_deeply_nested_sweep_spec_is_a_one_line_error(
    tmp_path: Path, name: str, text: str
) -> None:
    spec = tmp_path / name
    spec.write_text(text)
    out = tmp_path / "out"
    one_line_error(cli("sweep", str(spec), "--out", str(out)), f"{name}: nested more than")
    assert not out.exists()


def test_deeply_nested_sweep_data_is_a_config_error() -> None:
    deep: Any = 1
    for _ in range(DEEP):
        deep = {"a": deep}
    data = {"name": "s", "seeds": [0], "steps": 10, "fixed": {"env_kwargs": deep}}
    with pytest.raises(ConfigError, match=r"^spec: nested more than 100 levels deep"):
        parse_spec(data, source="spec")


def test_a_deeply_nested_lock_file_is_unreadable_not_a_crash(tmp_path: Path) -> None:
    (tmp_path / LOCK_FILE).write_text(deep_json())
    assert lock_owner(tmp_path) == (0, "?")
    with writer_lock(tmp_path, "spt-dgpq train"):  # no live owner: taken over
        pass


# =========================================================================== 5. sizes


def test_evaluate_refuses_more_episodes_than_fit_in_memory(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", steps=100, env=MOTOR)
    line = one_line_error(
        cli("evaluate", str(run), "--episodes", "1000000000"),
        "--episodes: 1000000000 episodes would need about",
        "GiB of memory",
        "fit the limit of 4 GiB",
    )
    most = int(line.split("at most ")[1].split()[0])
    assert most == MAX_EVAL_BYTES // episode_bytes(3)
    assert not (run / "eval").exists()
    with pytest.raises(ConfigError, match=r"^--episodes: 1000000000 episodes"):
        evaluate_run(run, episodes=10**9)
    env = gym.make(MOTOR)
    with pytest.raises(ConfigError, match=r"^n_episodes: 1000000000 episodes"):
        evaluate(SPTDGPQ.load(run / "model.zip", env=env), env, n_episodes=10**9)


def test_a_run_with_too_many_evaluation_episodes_is_refused_before_training(
    tmp_path: Path,
) -> None:
    for field in ("eval_episodes", "curve_episodes"):
        cfg = ExperimentConfig(
            env_id=PITCH, algo="spt-dgpq", steps=100, curve_every=50, **{field: 10**9}
        )
        with pytest.raises(ConfigError, match=rf"^{field}: 1000000000 episodes"):
            run_experiment(cfg, tmp_path / field)
        assert not (tmp_path / field / "model.zip").exists()


def test_oracle_refuses_more_starts_than_fit_in_memory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "o"
    res = cli("oracle", "--env", MOTOR, "--starts", "1000000000", "--out", str(out))
    assert res.exit_code == 2, (res.output, res.exception)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr  # refused before the banner
    line = lines[0]
    assert line.startswith("error: --starts: 1000000000 starts would need about"), res.output
    assert "fit the limit of 4 GiB" in line
    assert not (out / "oracle.csv").exists()
    with pytest.raises(ConfigError, match=r"^starts: 1000000000 starts"):
        run_oracle(MOTOR, {}, 10**9, tmp_path / "o2")
    monkeypatch.setattr(oracle_api, "MAX_STARTS_BYTES", 4000)  # the library call checks too
    with pytest.raises(ConfigError, match=r"^starts: 3 starts would need"):
        oracle_api.min_reach_times(gym.make(MOTOR), np.zeros((3, 3)))


# =========================================================================== 5. records read back


def test_a_sweep_redoes_a_run_whose_training_counters_no_run_writes(tmp_path: Path) -> None:
    """metrics.json's train counters and sizes are checked at the reuse gate (is_finished):
    garbage there makes the run unfinished (redone, like garbage in eval), never a TypeError
    in the sweep's tables."""
    spec = {"name": "counters", "algo": "spt-dgpq", "seeds": [0], "steps": 100}
    spec.update(eval_episodes=3, log_interval=100, fixed={"env": MOTOR})
    out = tmp_path / "sweep"
    assert run_sweep(spec, out, jobs=1).ok
    tables = {n: (out / n).read_bytes() for n in ("results.csv", "summary.csv")}
    (run,) = (out / "runs").iterdir()
    cfg = ExperimentConfig.from_record(json.loads((run / "config.json").read_text())["experiment"])
    good = json.loads((run / "metrics.json").read_text())
    dqn_like = {"train": {}, "run_info": {"train_s": 1.0, "train_cpu_s": None}}
    assert is_finished(run, cfg) and valid_counters(good) and valid_counters(dqn_like)
    edits: list[tuple[str, Any]] = [
        ("train.non_finite", [1, "x", None]),
        ("train.episodes", True),
        ("train.episodes", 2.5),
        ("train.gp_updates", float("nan")),
        ("train.resets", -1),
        ("train", [1]),
        ("table_size", "12"),
        ("table_size", -3),
        ("gp_basis_total", 1.5),
        ("gp_basis_total", 10**30),
    ]
    for where, value in edits:
        metrics = json.loads(json.dumps(good))
        if "." in where:
            metrics["train"][where.split(".")[1]] = value
        else:
            metrics[where] = value
        (run / "metrics.json").write_text(json.dumps(metrics))
        assert not is_finished(run, cfg), where
    metrics = json.loads(json.dumps(good))
    metrics["train"]["non_finite"] = [1, "x", None]
    (run / "metrics.json").write_text(json.dumps(metrics))
    res = run_sweep(spec, out, jobs=1)  # the edited run is redone: the same tables
    assert res.ok and (res.n_skipped, res.n_ran) == (0, 1)
    assert {n: (out / n).read_bytes() for n in tables} == tables
    assert json.loads((run / "metrics.json").read_text())["train"] == good["train"]


@pytest.mark.parametrize("algo", ["spt-cpace", "spt-dgpq"])
def test_resume_refuses_checkpoint_stats_no_run_writes_and_changes_nothing(
    algo: str, tmp_path: Path
) -> None:
    """A checkpoint's stats are checked on load: one line naming the field, before
    progress.csv (or anything else in the run directory) is rewritten."""
    args = ("--algo", algo, "--env", MOTOR, "--steps", "300", "--log-interval", "100")
    run = tmp_path / "r"
    ok(cli("train", *args, "--checkpoint-every", "100", "--out", str(run)))
    (run / "model.zip").unlink()  # killed after the last checkpoint
    ckpt = run / "checkpoint.zip"
    original = ckpt.read_bytes()
    cls = SPTCPace if algo == "spt-cpace" else SPTDGPQ
    edits = [("timesteps", {"a": 1}), ("wall_time", "spt_dgpq:__version__"), ("episodes", -1)]
    for key, value in [*edits, ("recent_reach_times", [3, "x"]), ("no_such_counter", 1)]:
        ckpt.write_bytes(original)
        rewrite_meta(ckpt, lambda m, k=key, v=value: m["stats"].__setitem__(k, v))
        before = snapshot(run)
        line = one_line_error(
            cli("train", "--resume", str(run)),
            "checkpoint.zip is unreadable",
            f"stats.{key}",
            "nothing was changed",
        )
        assert "Traceback" not in line
        assert snapshot(run) == before  # progress.csv included
        with pytest.raises(SaveFileError, match=rf"metadata\.json stats\.{key}") as exc:
            cls.load_checkpoint(ckpt, env=gym.make(MOTOR))
        assert "\n" not in str(exc.value)
    ckpt.write_bytes(original)
    ok(cli("train", "--resume", str(run)))  # the unedited checkpoint resumes
    assert cls.load(run / "model.zip").num_timesteps == 300


def test_load_refuses_saved_settings_that_differ_from_the_recorded_identity(
    tmp_path: Path,
) -> None:
    """SPT-CPACE's settings (and SPT-DGPQ's scales) must be the values identity.resolved
    records; a file without that record (an older one) still loads, unchanged."""
    obs = np.stack([gym.make(MOTOR).reset(seed=k)[0] for k in range(8)])
    cases = [
        (SPTCPace, lambda m: m["settings"]["offset"].__setitem__(0, -1), "settings.offset"),
        (SPTCPace, lambda m: m["settings"].update(R=m["settings"]["R"] * 2), "settings.R"),
        (SPTDGPQ, lambda m: m["obs_offset"].__setitem__(0, -1.0), "obs_offset"),
        (SPTDGPQ, lambda m: m.update(v_max=m["v_max"] + 1), "v_max"),
    ]
    saved: dict[type, Path] = {}
    for cls in (SPTCPace, SPTDGPQ):
        agent = cls(gym.make(MOTOR), seed=0)
        agent.learn(300)
        saved[cls] = agent.save(tmp_path / f"{cls.__name__}.zip")
    for k, (cls, edit, needle) in enumerate(cases):
        path = tmp_path / f"edited{k}.zip"
        shutil.copy(saved[cls], path)
        rewrite_meta(path, edit)
        for env in (gym.make(MOTOR), None):
            with pytest.raises(SaveFileError, match=r"identity\.resolved") as exc:
                cls.load(path, env=env)
            assert needle in str(exc.value) and "\n" not in str(exc.value)
    for cls, path in saved.items():  # older files: no resolved record, not checked
        actions = cls.load(path, env=gym.make(MOTOR)).predict(obs, deterministic=True)[0]
        older = tmp_path / f"older-{cls.__name__}.zip"
        shutil.copy(path, older)
        rewrite_meta(older, lambda m: m["identity"].pop("resolved"))
        again = cls.load(older, env=gym.make(MOTOR)).predict(obs, deterministic=True)[0]
        assert np.array_equal(actions, again)
    bad = tmp_path / "bad-resolved.zip"
    shutil.copy(saved[SPTCPace], bad)
    rewrite_meta(bad, lambda m: m["identity"].update(resolved=[1, 2]))
    with pytest.raises(SaveFileError, match=r"identity\.resolved is not an object"):
        SPTCPace.load(bad, env=gym.make(MOTOR))
