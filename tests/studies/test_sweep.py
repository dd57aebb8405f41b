"""Sweeps: spec parsing and validation, the local backend, resume, retries, worker kills, CLI.

The Ray backend is exercised in ``test_reproducibility.py`` (one local Ray per module).
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq._errors import ConfigError
from spt_dgpq.cli import main
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.pipeline.config import ExperimentConfig, config_hash, run_name
from spt_dgpq.pipeline.lock import LOCK_FILE
from spt_dgpq.pipeline.rundir import MARKER_FILE
from spt_dgpq.studies.sweep import MAX_RUNS, aggregate, load_spec, parse_spec, run_sweep

PITCH = "spt_dgpq/AircraftPitch-v0"
MOTOR = "spt_dgpq/DCMotor-v0"

TINY: dict[str, Any] = {  # SPT-DGPQ settings: the spec names its learner
    "name": "tiny",
    "algo": "spt-dgpq",
    "seeds": [0, 1],
    "steps": 200,
    "eval_episodes": 5,
    "log_interval": 100,
    "grid": {"env": [PITCH, MOTOR], "learner": {"lipschitz": [0.5, 1.0]}},
}

TOML = """
name = "tiny"
algo = "spt-dgpq"
seeds = 2
steps = 200
eval_episodes = 5

[grid]
env = ["spt_dgpq/AircraftPitch-v0"]
reward = ["spt", "phi"]

[fixed.learner]
budget = 20
"""


def with_(base: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A deep copy of ``base`` with ``a.b.c`` set (``value=...`` deletes it)."""
    out = json.loads(json.dumps(base))
    keys = path.split(".")
    node = out
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    if value is ...:
        node.pop(keys[-1], None)
    else:
        node[keys[-1]] = value
    return out


# --------------------------------------------------------------------------- parsing


def test_parse_grid_order_and_columns() -> None:
    spec = parse_spec(TINY)
    assert spec.name == "tiny"
    assert spec.n_runs == 8 and len(spec.points) == 4
    assert spec.columns == ("env", "reward", "algo", "learner.lipschitz")
    assert [(p.params["env"], p.params["learner.lipschitz"]) for p in spec.points] == [
        (PITCH, 0.5),
        (PITCH, 1.0),
        (MOTOR, 0.5),
        (MOTOR, 1.0),
    ]
    for p in spec.points:
        assert [c.seed for c in p.configs] == [0, 1]
        assert all(c.steps == 200 and c.eval_episodes == 5 for c in p.configs)
        assert all(c.learner == {"lipschitz": p.params["learner.lipschitz"]} for c in p.configs)


def test_parse_fixed_env_kwargs_and_seed_count() -> None:
    spec = parse_spec(
        {
            "seeds": 3,  # the phi reward: the default learner is SPT-DGPQ
            "fixed": {"env": PITCH, "reward": "phi", "learner": {"budget": 10}},
            "grid": {"env_kwargs": {"horizon": [20, 30]}},
        }
    )
    assert spec.seeds == (0, 1, 2)
    assert spec.columns == ("env", "reward", "algo", "env_kwargs.horizon")
    assert all(p.params["algo"] == "spt-dgpq" for p in spec.points)
    cfg = spec.points[1].configs[2]
    assert (cfg.env_id, cfg.reward, cfg.seed) == (PITCH, "phi", 2)
    assert cfg.env_kwargs == {"horizon": 30} and cfg.learner == {"budget": 10}


def test_random_samples_are_seeded_and_in_range() -> None:
    raw = {
        "algo": "spt-dgpq",
        "fixed": {"env": PITCH},
        "random": {
            "samples": 6,
            "seed": 7,
            "learner": {
                "length_scale": {"low": 0.05, "high": 0.5, "log": True},
                "lipschitz": {"low": 0.5, "high": 2.0},
                "budget": {"low": 10, "high": 20, "integer": True},
                "metric": {"choice": ["l1", "l2"]},
            },
        },
    }
    a, b = parse_spec(raw), parse_spec(raw)
    assert [p.params for p in a.points] == [p.params for p in b.points]
    assert len(a.points) == 6
    for p in a.points:
        assert 0.05 <= p.params["learner.length_scale"] <= 0.5
        assert 0.5 <= p.params["learner.lipschitz"] <= 2.0
        assert isinstance(p.params["learner.budget"], int)
        assert 10 <= p.params["learner.budget"] <= 20
        assert p.params["learner.metric"] in ("l1", "l2")
    c = parse_spec(with_(raw, "random.seed", 8))
    assert [p.params for p in c.points] != [p.params for p in a.points]


def test_random_crossed_with_grid() -> None:
    spec = parse_spec(
        {
            "algo": "spt-dgpq",
            "grid": {"env": [PITCH, MOTOR]},
            "random": {"samples": 3, "learner": {"lipschitz": {"low": 0.5, "high": 2.0}}},
        }
    )
    assert len(spec.points) == 6
    lips = [p.params["learner.lipschitz"] for p in spec.points]
    assert lips[:3] == lips[3:]


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        ("stepz", 3, r"top level: unknown keys \['stepz'\]"),
        ("steps", -1, "steps: must be >= 0"),
        ("steps", "200", "steps: must be an integer"),
        ("steps", 2.5, "steps: must be an integer"),
        ("eval_episodes", 0, "eval_episodes: must be >= 1"),
        ("checkpoint_every", 0, "checkpoint_every: must be >= 1"),
        ("log_interval", True, "log_interval: must be an integer"),
        ("name", "", "name: must be a non-empty string"),
        ("seeds", [], "seeds: must not be empty"),
        ("seeds", 0, "seeds: must be >= 1"),
        ("seeds", [0, 0], "seeds: lists 0 twice"),
        ("seeds", [1, -1], r"seeds\[1\]: must be >= 0"),
        ("seeds", "0,1", "seeds: must be a count or a list"),
        ("seeds", MAX_RUNS + 1, "seeds: at most"),
        ("grid", [1], "grid: must be a table"),
        ("grid.envs", [PITCH], r"grid: unknown keys \['envs'\]"),
        ("grid.env", [], "grid.env: must not be empty"),
        ("grid.env", PITCH, "grid.env: must be a list"),
        ("grid.env", [3], r"grid.env\[0\]: must be a string"),
        ("grid.env", ["spt_dgpq/Nope-v0"], "point 0 .*--env: unknown environment"),
        ("grid.reward", ["nope"], "point 0 .*reward: must be one of"),
        ("grid.learner.lipschitz", [0.5, 0.5], "grid.learner.lipschitz: lists 0.5 twice"),
        ("grid.learner.lipschitz", [-1.0], "point 0 .*learner.lipschitz: must be > 0"),
        ("grid.learner.lipschitz", [math.nan], "point 0 .*learner.lipschitz: must be finite"),
        ("grid.learner.gamma", [1.5], "point 0 .*learner.gamma"),
        ("grid.learner.budget", [0], "point 0 .*learner.budget"),
        ("grid.learner.bogus", [1], r"grid.learner: unknown settings \['bogus'\]"),
        ("grid.env_kwargs.horizon", [0], "point 0 .*horizon"),
        ("grid.env_kwargs.warp", [1], "point 0 .*--env-kwargs"),
        ("grid.env_kwargs.reward", ["phi"], "point 0 .*env_kwargs: 'reward'"),
        ("fixed.reward", ["spt"], "fixed.reward: must be a string"),
        ("fixed.learner.budget", 0, "point 0 .*learner.budget"),
        ("fixed.learner.lipschitz", 1.0, "grid.learner.lipschitz: also set in fixed"),
        ("fixed.env_kwargs", 3, "fixed.env_kwargs: must be a table"),
        ("random.samples", 0, "random.samples: must be >= 1"),
        ("random.samples", 10**9, "random.samples: at most"),
        ("random.samples", 2, "random: samples given but no random.learner"),
        ("random.seed", 2, "random.seed: given without"),
        ("random.learner.lipschitz", {"low": 1.0}, "random.learner.lipschitz: also set"),
        ("random.learner.sigma_tol", {"low": 1.0}, "random.learner.sigma_tol: needs low"),
        ("random.learner.sigma_tol", {"low": 0.3, "high": 0.1}, "low must be <= high"),
        ("random.learner.sigma_tol", {"low": 0, "high": 1, "log": True}, "must be > 0 with log"),
        ("random.learner.sigma_tol", {"low": 0.1, "high": 0.2, "log": 1}, "log: must be true"),
        ("random.learner.sigma_tol", {"low": "a", "high": 1}, "low: must be a number"),
        ("random.learner.sigma_tol", {"low": 0.1, "high": math.inf}, "high: must be finite"),
        ("random.learner.sigma_tol", {"choice": []}, "choice: must not be empty"),
        ("random.learner.sigma_tol", {"choice": [0.3], "low": 1}, "'choice' cannot be combined"),
        ("random.learner.sigma_tol", {"mean": 0.3}, r"unknown keys \['mean'\]"),
        ("random.learner.budget", {"low": 1.5, "high": 3, "integer": True}, "must be an integer"),
        ("random.learner.sigma_tol", {"low": 2.0, "high": 3.0}, r"point 0 .*learner.sigma_tol"),
        ("random.learner.nope", {"low": 1, "high": 2}, r"random.learner: unknown settings"),
        ("random.env_kwargs.horizon", 30, "random.env_kwargs.horizon: must be a table"),
    ],
)
def test_spec_validation_names_the_field(path: str, value: Any, needle: str) -> None:
    with pytest.raises(ConfigError, match=rf"^spec: .*{needle}") as info:
        parse_spec(with_(TINY, path, value))
    assert "\n" not in str(info.value)


def test_spec_too_many_runs() -> None:
    big = {"algo": "spt-dgpq", "seeds": 100, "grid": {"learner": {"budget": list(range(1, 102))}}}
    with pytest.raises(ConfigError, match=f"more than {MAX_RUNS} runs"):
        parse_spec(big)


def test_spec_must_be_a_table() -> None:
    with pytest.raises(ConfigError, match=r"^spec: top level: must be a table"):
        parse_spec([1, 2])  # type: ignore[arg-type]


def test_load_spec_formats(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(TOML)
    a = load_spec(tmp_path / "s.toml")
    assert a.n_runs == 4 and a.columns == ("env", "reward", "algo")
    (tmp_path / "s.json").write_text(json.dumps(TINY))
    assert load_spec(tmp_path / "s.json").n_runs == 8
    pytest.importorskip("yaml")
    (tmp_path / "s.yaml").write_text(
        "seeds: [0]\nsteps: 10\ngrid:\n  env: [spt_dgpq/AircraftPitch-v0]\n"
    )
    assert load_spec(tmp_path / "s.yaml").n_runs == 1


def test_load_spec_name_defaults_to_file_stem(tmp_path: Path) -> None:
    (tmp_path / "my-sweep.toml").write_text("steps = 10\n")
    spec = load_spec(tmp_path / "my-sweep.toml")
    assert spec.name == "my-sweep" and spec.n_runs == 1


@pytest.mark.parametrize(
    ("name", "text", "needle"),
    [
        ("bad.toml", "steps = = 3", r"^bad.toml: invalid TOML"),
        ("bad.json", "{", r"^bad.json: invalid JSON"),
        ("bad.yaml", "a: [1, 2", r"^bad.yaml: invalid YAML"),
        ("bad.txt", "steps = 3", r"^SPEC: .* must end in"),
        ("bad.toml", "steps = nan", r"^bad.toml: steps: must be an integer"),
        (
            "bad.toml",
            'algo = "spt-dgpq"\n[grid.learner]\ngamma = [nan]',
            r"^bad.toml: point 0 .*learner.gamma",
        ),
        ("bad.json", "[1]", r"^bad.json: top level: must be a table"),
    ],
)
def test_load_spec_errors(tmp_path: Path, name: str, text: str, needle: str) -> None:
    if name.endswith(".yaml"):
        pytest.importorskip("yaml")
    (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError, match=needle):
        load_spec(tmp_path / name)


def test_load_spec_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^SPEC: no file"):
        load_spec(tmp_path / "none.toml")


def test_aggregate_mean_and_sample_std() -> None:
    rows = [
        {"point": 0, "env": "e", "status": "ok", "success_rate": 0.2, "table_size": 10},
        {"point": 0, "env": "e", "status": "ok", "success_rate": 0.4, "table_size": 20},
        {"point": 0, "env": "e", "status": "failed", "success_rate": None},
        {"point": 1, "env": "f", "status": "ok", "success_rate": 0.5, "stable_rate": None},
    ]
    out = aggregate(rows, ["env"])
    assert out[0]["n_seeds"] == 3 and out[0]["n_ok"] == 2 and out[0]["n_failed"] == 1
    assert out[0]["success_rate_mean"] == pytest.approx(0.3)
    assert out[0]["success_rate_std"] == pytest.approx(np.std([0.2, 0.4], ddof=1))
    assert out[0]["table_size_mean"] == 15
    assert out[1]["success_rate_std"] is None and out[1]["stable_rate_mean"] is None


# --------------------------------------------------------------------------- running


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines()))


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref")
    res = run_sweep(TINY, out, jobs=2)
    assert res.ok, res.failed
    return out


def test_sweep_writes_runs_and_tables(reference: Path) -> None:
    for name in ("results.csv", "summary.csv", "summary.md", "sweep.json", "sweep_report.json"):
        assert (reference / name).is_file(), name
    spec = parse_spec(TINY)
    rows = read_csv(reference / "results.csv")
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    for p in spec.points:
        for cfg in p.configs:
            d = reference / "runs" / run_name(cfg)
            for f in ("config.json", "versions.json", "model.zip", "metrics.json", "episodes.csv"):
                assert (d / f).is_file(), (d, f)
            m = json.loads((d / "metrics.json").read_text())
            assert m["config_hash"] == config_hash(cfg)
            row = next(r for r in rows if r["run"] == d.name)
            assert float(row["success_rate"]) == m["eval"]["success_rate"]
            assert int(row["seed"]) == cfg.seed
    summary = read_csv(reference / "summary.csv")
    assert len(summary) == 4
    for s in summary:
        mine = [float(r["mean_reach_time"]) for r in rows if r["point"] == s["point"]]
        assert float(s["mean_reach_time_mean"]) == pytest.approx(np.mean(mine))
        assert s["n_seeds"] == "2" and s["n_ok"] == "2"
    md = (reference / "summary.md").read_text()
    assert "| point | env | reward | algo | learner.lipschitz | seeds ok | success %" in md
    assert md.count("\n| ") == 5
    report = json.loads((reference / "sweep_report.json").read_text())
    assert report["n_runs"] == 8 and report["failed"] == [] and report["backend"] == "local"


def test_rerun_skips_finished_runs(reference: Path, tmp_path: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in (reference / "runs").rglob("*") if p.is_file()}
    tables = {n: (reference / n).read_bytes() for n in ("results.csv", "summary.csv")}
    t0 = time.perf_counter()
    res = run_sweep(TINY, reference, jobs=2)
    assert time.perf_counter() - t0 < 5.0  # no worker was even started
    assert (res.n_skipped, res.n_ran) == (8, 0)
    after = {p: p.stat().st_mtime_ns for p in (reference / "runs").rglob("*") if p.is_file()}
    assert after == before
    assert {n: (reference / n).read_bytes() for n in tables} == tables


def test_missing_metrics_reruns_only_that_run(reference: Path, tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(reference, out)
    victim = sorted((out / "runs").iterdir())[3]
    (victim / "metrics.json").unlink()
    res = run_sweep(TINY, out, jobs=1)
    assert (res.n_skipped, res.n_ran) == (7, 1)
    for name in ("results.csv", "summary.csv", "summary.md"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name


def test_failing_runs_are_retried_then_reported(tmp_path: Path) -> None:
    spec = parse_spec({**TINY, "seeds": [0], "grid": {"env": [PITCH]}})
    cfg = spec.points[0].configs[0]
    # a directory where metrics.json must go: every attempt fails with an OSError
    run_dir = tmp_path / "runs" / run_name(cfg)
    (run_dir / "metrics.json").mkdir(parents=True)
    (run_dir / MARKER_FILE).touch()  # our run directory (else it is refused, not retried)
    (tmp_path / MARKER_FILE).touch()  # and our sweep directory
    lines: list[str] = []
    res = run_sweep(spec, tmp_path, jobs=1, max_retries=2, echo=lines.append)
    assert not res.ok
    assert res.failed[0]["attempts"] == 3
    assert "IsADirectoryError" in res.failed[0]["errors"][0]
    assert sum(line.startswith("retry") for line in lines) == 2
    assert read_csv(tmp_path / "results.csv")[0]["status"] == "failed"
    assert read_csv(tmp_path / "summary.csv")[0]["n_failed"] == "1"


def test_config_errors_in_a_worker_are_not_retried(tmp_path: Path) -> None:
    raw = {**TINY, "seeds": [0], "grid": {"env": [PITCH], "learner": {"obs_scale": [[1.0]]}}}
    spec = parse_spec(raw, validate=False)
    res = run_sweep(spec, tmp_path, jobs=1, max_retries=2)
    assert res.failed[0]["attempts"] == 1
    assert "obs_scale" in res.failed[0]["errors"][0]


def test_killed_worker_still_gives_the_complete_table(tmp_path: Path) -> None:
    """SIGKILL a pool worker while a run is in progress: the pool is recreated, the runs
    retried, and the tables equal the undisturbed sweep's byte for byte."""
    spec = with_(TINY, "steps", 4000)  # long enough runs to catch one in progress
    spec["grid"]["env"] = [PITCH]
    spec["checkpoint_every"] = 1000
    ref_out = tmp_path / "ref"
    out = tmp_path / "killed"
    result: dict[str, Any] = {}

    def target() -> None:
        result["res"] = run_sweep(spec, out, jobs=2, max_retries=2)

    thread = threading.Thread(target=target)
    thread.start()
    killed = None
    deadline = time.monotonic() + 120
    while thread.is_alive() and killed is None and time.monotonic() < deadline:
        busy = [
            d
            for d in (out / "runs").glob("*")
            if (d / "config.json").exists() and not (d / "metrics.json").exists()
        ]
        workers = multiprocessing.active_children()
        if busy and workers:
            killed = workers[0].pid
            assert killed is not None
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.02)
    thread.join(timeout=300)
    assert killed is not None, "no run was caught in progress"
    res = result["res"]
    assert res.ok, res.failed
    assert res.retried, "the killed worker's run was not retried"
    assert all("died" in e or "broke" in e for r in res.retried for e in r["errors"])
    ref = run_sweep(spec, ref_out, jobs=2)
    assert ref.ok and not ref.retried
    for name in ("results.csv", "summary.csv", "summary.md"):
        assert (out / name).read_bytes() == (ref_out / name).read_bytes(), name
    for d in sorted((ref_out / "runs").iterdir()):
        a = SPTDGPQ.load(d / "model.zip").table.state_dict()
        b = SPTDGPQ.load(out / "runs" / d.name / "model.zip").table.state_dict()
        np.testing.assert_array_equal(a["points"], b["points"])
        np.testing.assert_array_equal(a["mu"], b["mu"])


def test_run_sweep_argument_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^--backend"):
        run_sweep(TINY, tmp_path, backend="dask")
    with pytest.raises(ConfigError, match=r"^--jobs"):
        run_sweep(TINY, tmp_path, jobs=0)
    with pytest.raises(ConfigError, match=r"^--max-retries"):
        run_sweep(TINY, tmp_path, max_retries=-1)
    with pytest.raises(ConfigError, match=r"^--address"):
        run_sweep(TINY, tmp_path, address="127.0.0.1:6379")
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match=r"^--out"):
        run_sweep(TINY, tmp_path / "f")


def test_ray_backend_without_ray_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail
    with pytest.raises(ConfigError, match=r"pip install 'spt-dgpq\[ray\]'"):
        run_sweep({**TINY, "seeds": [0], "grid": {"env": [PITCH]}}, tmp_path, backend="ray")


def test_default_out_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    res = run_sweep({"name": "dflt", "steps": 20, "eval_episodes": 2, "fixed": {"env": PITCH}})
    assert res.out_dir == (tmp_path / "runs" / "sweep__dflt").resolve()
    assert res.ok


def test_second_sweep_into_the_same_out_is_refused(tmp_path: Path) -> None:
    """Two processes sweeping into one --out: the second stops with a one-line error (exit 2
    from the CLI) while the first holds the lock, and writes nothing; the first finishes."""
    spec = {**TINY, "name": "lock", "seeds": [0], "steps": 20_000, "grid": {"env": [PITCH]}}
    spec_file = tmp_path / "s.json"
    spec_file.write_text(json.dumps(spec))
    out = tmp_path / "out"
    code = (
        "import sys\n"
        "from spt_dgpq.studies.sweep import run_sweep\n"
        "sys.exit(0 if run_sweep(sys.argv[1], sys.argv[2], jobs=1).ok else 1)\n"
    )
    first = subprocess.Popen(
        [sys.executable, "-c", code, str(spec_file), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / LOCK_FILE).exists():
            assert first.poll() is None, first.communicate()[0].decode()
            assert time.monotonic() < deadline, "the first sweep never took the lock"
            time.sleep(0.02)
        report = out / "sweep_report.json"
        with pytest.raises(ConfigError) as info:
            run_sweep(spec, out, jobs=1)
        message = str(info.value)
        assert message.startswith(f"--out: another `spt-dgpq sweep` (pid {first.pid})"), message
        assert "\n" not in message
        assert not report.exists()  # the refused sweep wrote no tables
        res = CliRunner().invoke(main, ["sweep", str(spec_file), "--out", str(out)])
        assert res.exit_code == 2, res.output
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and "another `spt-dgpq sweep`" in lines[0], res.output
        assert first.poll() is None, "the first sweep ended before the second was tried"
        output = first.communicate(timeout=300)[0].decode()
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, output
    assert not (out / LOCK_FILE).exists()
    assert json.loads(report.read_text())["n_ran"] == 1
    again = run_sweep(spec, out, jobs=1)  # the lock is free again
    assert (again.n_skipped, again.n_ran) == (1, 0)


# --------------------------------------------------------------------------- CLI


def test_cli_sweep(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(TOML)
    out = tmp_path / "out"
    res = CliRunner().invoke(
        main, ["sweep", str(tmp_path / "s.toml"), "-j", "2", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert "| point | env | reward | algo | seeds ok |" in res.output
    assert "4 runs (0 already finished, 4 run now)" in res.output
    assert "[4/4] ok" in res.output
    again = CliRunner().invoke(main, ["sweep", str(tmp_path / "s.toml"), "--out", str(out)])
    assert again.exit_code == 0 and "4 already finished" in again.output


def test_cli_sweep_reports_failures_with_exit_1(tmp_path: Path) -> None:
    spec = {**TINY, "seeds": [0], "grid": {"env": [PITCH]}}
    (tmp_path / "s.json").write_text(json.dumps(spec))
    cfg = ExperimentConfig(
        env_id=PITCH, steps=200, eval_episodes=5, log_interval=100, algo="spt-dgpq"
    )
    out = tmp_path / "out"
    (out / "runs" / run_name(cfg) / "metrics.json").mkdir(parents=True)
    (out / "runs" / run_name(cfg) / MARKER_FILE).touch()
    (out / MARKER_FILE).touch()  # our sweep directory
    res = CliRunner().invoke(
        main, ["sweep", str(tmp_path / "s.json"), "--out", str(out), "--max-retries", "0"]
    )
    assert res.exit_code == 1
    assert "error: 1 of 1 runs failed after 0 retries" in res.output
    assert "sweep_report.json" in res.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--address", "127.0.0.1:1"], "--address: only used with --backend ray"),
        (["--backend", "dask"], "Invalid value for '--backend'"),
        (["--jobs", "0"], "Invalid value for '--jobs'"),
        (["--max-retries", "-1"], "Invalid value for '--max-retries'"),
    ],
)
def test_cli_sweep_bad_options(tmp_path: Path, args: list[str], needle: str) -> None:
    (tmp_path / "s.toml").write_text(TOML)
    res = CliRunner().invoke(main, ["sweep", str(tmp_path / "s.toml"), *args])
    assert res.exit_code == 2
    assert needle in res.output


def test_cli_sweep_bad_spec_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text('algo = "spt-dgpq"\n[grid.learner]\ngamma = [1.5]\n')
    res = CliRunner().invoke(main, ["sweep", str(tmp_path / "s.toml")])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: s.toml: point 0")
    assert "learner.gamma" in lines[0]


# --------------------------------------------------------------------------- the default learner


def test_a_spec_without_algo_trains_the_default_learner_per_reward() -> None:
    spec = parse_spec({"grid": {"env": [PITCH], "reward": ["spt", "phi"]}, "seeds": 1})
    assert [p.params["algo"] for p in spec.points] == ["spt-cpace", "spt-dgpq"]
    assert [p.configs[0].algo for p in spec.points] == ["spt-cpace", "spt-dgpq"]
    named = parse_spec({"algo": "spt-dgpq", "fixed": {"env": PITCH}})
    assert named.points[0].configs[0].algo == "spt-dgpq"
    cpace = parse_spec({"fixed": {"env": PITCH, "learner": {"shield_depth": 5}}})
    assert cpace.points[0].configs[0].learner == {"shield_depth": 5}


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        (
            {"grid": {"learner": {"lipschitz": [1.0]}}},
            r"^spec: grid.learner: unknown settings \['lipschitz'\] \(algo 'spt-cpace', the "
            r"default with reward 'spt'\); \['lipschitz'\] belong to spt-dgpq: add "
            r'algo = "spt-dgpq" to the spec',
        ),
        (
            {"algo": "spt-dgpq", "fixed": {"learner": {"shield_depth": 3}}},
            r"fixed.learner: unknown settings \['shield_depth'\] \(algo 'spt-dgpq'\); "
            r'\[\'shield_depth\'\] belong to spt-cpace: add algo = "spt-cpace"',
        ),
        ({"algo": "sac"}, r"^spec: algo: must be one of \['spt-dgpq', 'dqn', 'spt-cpace'\]"),
        ({"algo": "spt-cpace", "fixed": {"reward": "phi"}}, "point 0 .*needs the SPT reward"),
    ],
)
def test_learner_settings_are_checked_against_the_learner_trained(
    raw: dict[str, Any], needle: str
) -> None:
    with pytest.raises(ConfigError, match=needle) as err:
        parse_spec(raw)
    assert "\n" not in str(err.value)


def test_example_sweep_names_its_learner() -> None:
    spec = load_spec(Path(__file__).resolve().parents[2] / "examples" / "sweep_tiny.toml")
    assert {c.algo for p in spec.points for c in p.configs} == {"spt-dgpq"}
    assert spec.n_runs == 12


def _old_sweep_json(out: Path) -> None:
    """Rewrite ``out/sweep.json`` as a version before SPT-CPACE became the default wrote it."""
    record = json.loads((out / "sweep.json").read_text())
    record["columns"] = [c for c in record["columns"] if c != "algo"]
    for r in record["runs"]:
        r.pop("algo")
        r["params"].pop("algo")
    (out / "sweep.json").write_text(json.dumps(record))


def test_resuming_an_old_default_sweep_is_refused_without_algo(tmp_path: Path) -> None:
    old = {"name": "old", "seeds": [0], "steps": 20, "eval_episodes": 2, "fixed": {"env": PITCH}}
    out = tmp_path / "out"
    first = run_sweep({**old, "algo": "spt-dgpq"}, out, jobs=1)  # what the old default ran
    assert first.ok and first.n_ran == 1
    _old_sweep_json(out)
    runs_before = sorted(p.name for p in (out / "runs").iterdir())
    with pytest.raises(ConfigError) as err:
        run_sweep(old, out, jobs=1)  # the same spec file: no algo, now the default SPT-CPACE
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"--out: {out.resolve()} holds")
    assert "algo 'spt-dgpq'" in msg and "'spt-cpace'" in msg
    assert 'add algo = "spt-dgpq" to the spec' in msg
    assert sorted(p.name for p in (out / "runs").iterdir()) == runs_before  # nothing run
    again = run_sweep({**old, "algo": "spt-dgpq"}, out, jobs=1)  # the named fix resumes it
    assert again.ok and again.n_skipped == 1 and again.n_ran == 0
    stored = json.loads((out / "sweep.json").read_text())
    assert [r["algo"] for r in stored["runs"]] == ["spt-dgpq"]  # recorded from now on


def test_resuming_a_default_sweep_keeps_its_learner(tmp_path: Path) -> None:
    spec = {"name": "new", "seeds": [0], "steps": 20, "eval_episodes": 2, "fixed": {"env": PITCH}}
    out = tmp_path / "out"
    first = run_sweep(spec, out, jobs=1)
    assert first.ok and first.rows[0]["algo"] == "spt-cpace"
    again = run_sweep(spec, out, jobs=1)
    assert again.n_skipped == 1 and again.n_ran == 0
    other = run_sweep({**spec, "algo": "spt-dgpq"}, out, jobs=1)  # named: the user's choice
    assert other.ok and other.n_ran == 1 and other.rows[0]["algo"] == "spt-dgpq"


def test_a_sweep_never_writes_into_a_users_folder(tmp_path: Path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "results.csv").write_text("my own results\n")
    (out / "summary.md").write_text("# my notes\n")
    spec = parse_spec({**TINY, "seeds": [0], "grid": {"env": [PITCH]}})
    with pytest.raises(ConfigError, match=r"^--out: .* is not empty and was not made by spt-dgpq"):
        run_sweep(spec, out, jobs=1)
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "summary.md"]
    assert (out / "results.csv").read_text() == "my own results\n"


def test_a_sweep_directory_of_an_earlier_version_is_adopted(tmp_path: Path) -> None:
    spec = parse_spec({**TINY, "seeds": [0], "grid": {"env": [PITCH]}})
    first = run_sweep(spec, tmp_path / "s", jobs=1)
    (tmp_path / "s" / MARKER_FILE).unlink()  # as written before sweeps were claimed
    again = run_sweep(spec, tmp_path / "s", jobs=1)
    assert again.n_skipped == first.n_runs and (tmp_path / "s" / MARKER_FILE).is_file()
