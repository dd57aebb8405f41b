"""Same seed => bit-identical saved policy and evaluation records, everywhere.

Across calls in one process, across processes, and across the two sweep backends (a local
process pool and Ray). Ray is started once for this module, locally on loopback
(``ray.init(num_cpus=2, include_dashboard=False)`` via
:func:`spt_dgpq.studies.sweep.start_local_ray`);
the Ray tests are skipped when Ray is not installed (CI installs the ``[ray]`` extra).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq._version import __version__
from spt_dgpq.cli import main
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.pipeline import ExperimentConfig, run_experiment, run_name
from spt_dgpq.studies.sweep import parse_spec, run_sweep

PITCH = "spt_dgpq/AircraftPitch-v0"
MOTOR = "spt_dgpq/DCMotor-v0"
PENDULUM = "spt_dgpq/InvertedPendulum-v0"

SPEC: dict[str, Any] = {  # SPT-DGPQ runs (their saved state is compared array by array)
    "algo": "spt-dgpq",
    "name": "repro",
    "seeds": [0, 1],
    "steps": 300,
    "eval_episodes": 10,
    "log_interval": 100,
    "grid": {"env": [PITCH, MOTOR, PENDULUM], "learner": {"lipschitz": [0.5, 1.0]}},
}
TABLES = ("results.csv", "summary.csv", "summary.md")


def saved_state(model: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays of a model file and its metadata without the wall and compile times."""
    agent = SPTDGPQ.load(model)
    arrays = {f"table/{k}": np.asarray(v) for k, v in agent.table.state_dict().items()}
    for i, g in enumerate(agent.gps):
        arrays.update({f"gp{i}/{k}": np.asarray(v) for k, v in g.state_dict().items()})
    meta = json.loads(zipfile.ZipFile(model).read("metadata.json"))
    meta["stats"].pop("wall_time")
    meta["stats"].pop("compile_time")
    return arrays, meta


def assert_same_run_dir(a: Path, b: Path) -> None:
    """Bit-identical policy arrays, metadata, evaluation records and metrics."""
    arr_a, meta_a = saved_state(a / "model.zip")
    arr_b, meta_b = saved_state(b / "model.zip")
    assert set(arr_a) == set(arr_b)
    for key in arr_a:
        assert arr_a[key].dtype == arr_b[key].dtype, key
        assert arr_a[key].shape == arr_b[key].shape, key
        assert arr_a[key].tobytes() == arr_b[key].tobytes(), key
    assert meta_a == meta_b
    assert (a / "episodes.csv").read_bytes() == (b / "episodes.csv").read_bytes()
    ma = json.loads((a / "metrics.json").read_text())
    mb = json.loads((b / "metrics.json").read_text())
    ma.pop("run_info")
    mb.pop("run_info")
    assert ma == mb


def assert_same_sweep(a: Path, b: Path) -> None:
    for name in TABLES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    runs = sorted(p.name for p in (a / "runs").iterdir())
    assert runs == sorted(p.name for p in (b / "runs").iterdir())
    for name in runs:
        assert_same_run_dir(a / "runs" / name, b / "runs" / name)


CFG = ExperimentConfig(
    env_id=MOTOR, steps=400, eval_episodes=20, seed=7, log_interval=100, algo="spt-dgpq"
)


# --------------------------------------------------------------------------- processes


def test_same_seed_twice_in_one_process(tmp_path: Path) -> None:
    run_experiment(CFG, tmp_path / "a")
    run_experiment(CFG, tmp_path / "b")
    assert_same_run_dir(tmp_path / "a", tmp_path / "b")


def test_same_seed_across_processes(tmp_path: Path) -> None:
    run_experiment(CFG, tmp_path / "here")
    code = (
        "import json, sys; from spt_dgpq.pipeline import run_experiment; "
        "run_experiment(json.loads(sys.argv[1]), sys.argv[2])"
    )
    for name in ("p1", "p2"):
        subprocess.run(
            [sys.executable, "-c", code, json.dumps(CFG.to_dict()), str(tmp_path / name)],
            check=True,
            timeout=120,
        )
    pids = {
        json.loads((tmp_path / n / "metrics.json").read_text())["run_info"]["pid"]
        for n in ("here", "p1", "p2")
    }
    assert len(pids) == 3
    assert_same_run_dir(tmp_path / "here", tmp_path / "p1")
    assert_same_run_dir(tmp_path / "p1", tmp_path / "p2")


def test_cli_train_across_processes(tmp_path: Path) -> None:
    args = ["train", "--algo", "spt-dgpq", "--env", PITCH, "--steps", "400", "--seed", "4"]
    args += ["--no-progress"]
    for name in ("a", "b"):
        subprocess.run(
            [sys.executable, "-m", "spt_dgpq.cli", *args, "--out", str(tmp_path / name)],
            check=True,
            capture_output=True,
            timeout=120,
        )
        subprocess.run(
            [
                sys.executable,
                "-m",
                "spt_dgpq.cli",
                "evaluate",
                str(tmp_path / name),
                "--episodes",
                "20",
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
    arr_a, meta_a = saved_state(tmp_path / "a" / "model.zip")
    arr_b, meta_b = saved_state(tmp_path / "b" / "model.zip")
    assert meta_a == meta_b
    for key in arr_a:
        assert arr_a[key].tobytes() == arr_b[key].tobytes(), key
    ea, eb = (tmp_path / n / "eval" / "episodes.csv" for n in ("a", "b"))
    assert ea.read_bytes() == eb.read_bytes()


def test_different_seeds_differ(tmp_path: Path) -> None:
    run_experiment(CFG, tmp_path / "a")
    other = ExperimentConfig(**{**CFG.to_dict(), "seed": 8})
    run_experiment(other, tmp_path / "b")
    arr_a, _ = saved_state(tmp_path / "a" / "model.zip")
    arr_b, _ = saved_state(tmp_path / "b" / "model.zip")
    same = arr_a["table/points"].shape == arr_b["table/points"].shape and np.array_equal(
        arr_a["table/points"], arr_b["table/points"]
    )
    assert not same


def test_every_run_dir_records_its_provenance(tmp_path: Path) -> None:
    run_experiment(CFG, tmp_path / "r")
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    versions = json.loads((tmp_path / "r" / "versions.json").read_text())
    assert cfg["experiment"] == CFG.to_dict()
    assert cfg["seed"] == CFG.seed
    assert cfg["spt_dgpq_version"] == versions["spt_dgpq"] == __version__
    assert cfg["learner"]["config"]["budget"] >= 1  # the resolved learner config
    assert cfg["env"]["horizon"] == 100
    for dep in ("numpy", "scipy", "gymnasium", "click"):
        assert versions["dependencies"][dep], dep
    assert versions["python"]


def test_local_sweep_job_count_does_not_matter(tmp_path: Path) -> None:
    spec = {**SPEC, "grid": {"env": [PITCH, MOTOR]}}
    assert run_sweep(spec, tmp_path / "j1", jobs=1).ok
    assert run_sweep(spec, tmp_path / "j2", jobs=2).ok
    assert_same_sweep(tmp_path / "j1", tmp_path / "j2")


# --------------------------------------------------------------------------- Ray


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # loopback only
    ray = pytest.importorskip("ray")
    from spt_dgpq.studies.sweep import start_local_ray

    if not ray.is_initialized():
        start_local_ray(num_cpus=2)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local")
    res = run_sweep(SPEC, out, backend="local", jobs=2)
    assert res.ok, res.failed
    return out


def _pids(out: Path) -> set[int]:
    return {
        json.loads((d / "metrics.json").read_text())["run_info"]["pid"]
        for d in (out / "runs").iterdir()
    }


def test_ray_and_local_backends_are_bit_identical(
    ray_cluster: Any, local_sweep: Path, tmp_path: Path
) -> None:
    node = ray_cluster.nodes()[0]["NodeManagerAddress"]
    assert node == "127.0.0.1"  # the test's Ray listens on loopback only
    res = run_sweep(SPEC, tmp_path / "ray", backend="ray", jobs=2)
    assert res.ok, res.failed
    assert res.backend.startswith("ray")
    assert_same_sweep(local_sweep, tmp_path / "ray")
    assert not _pids(local_sweep) & _pids(tmp_path / "ray")  # really other processes
    report = json.loads((tmp_path / "ray" / "sweep_report.json").read_text())
    assert report["backend"] == "ray:local" and report["n_ran"] == 12


def test_cli_sweep_ray_address_in_another_process(
    ray_cluster: Any, local_sweep: Path, tmp_path: Path
) -> None:
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(SPEC))
    address = ray_cluster.get_runtime_context().gcs_address
    assert address.startswith("127.0.0.1:")
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "spt_dgpq.cli",
            "sweep",
            str(spec),
            "--backend",
            "ray",
            "--address",
            address,
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"on ray:{address}" in proc.stdout
    assert_same_sweep(local_sweep, out)
    # and re-running through the in-process CLI finds everything finished
    res = CliRunner().invoke(main, ["sweep", str(spec), "--backend", "ray", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "12 already finished" in res.output


def _descendants(pid: int) -> list[int]:
    """PIDs of all descendants of ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _task_workers() -> list[int]:
    """Ray workers (descendants of this test process) currently running a sweep task."""
    found = []
    for pid in _descendants(os.getpid()):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if cmd.startswith(b"ray::call_task"):  # spt_dgpq._pool.call_task, as Ray runs it
            found.append(pid)
    return found


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the Ray workers")
def test_ray_worker_killed_mid_sweep_is_retried(ray_cluster: Any, tmp_path: Path) -> None:
    spec = {**SPEC, "steps": 4000, "checkpoint_every": 1000, "grid": {"env": [PITCH]}}
    out = tmp_path / "killed"
    result: dict[str, Any] = {}
    thread = threading.Thread(
        target=lambda: result.update(res=run_sweep(spec, out, backend="ray", jobs=2))
    )
    thread.start()
    killed = None
    deadline = time.monotonic() + 120
    while thread.is_alive() and killed is None and time.monotonic() < deadline:
        busy = [
            d
            for d in (out / "runs").glob("*")
            if (d / "config.json").exists() and not (d / "metrics.json").exists()
        ]
        workers = _task_workers()
        if busy and workers:
            killed = workers[0]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.01)
    thread.join(timeout=300)
    assert killed is not None, "no Ray task was caught running"
    res = result["res"]
    assert res.ok, res.failed
    ref = run_sweep(spec, tmp_path / "ref", backend="local", jobs=2)
    assert ref.ok
    assert_same_sweep(out, tmp_path / "ref")
    assert len(parse_spec(spec).points) * 2 == len(list((out / "runs").iterdir()))
    assert killed not in _pids(out)
    _ = run_name
