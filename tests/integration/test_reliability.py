"""Regression tests of issue 13: nothing lost, nothing mixed up, nothing run that wasn't asked for.

One section per case of the issue (run-directory ownership, writer locks, run identity,
save-file trust, models that cannot load, orphan workers, read-only installs, env inputs,
files and paths). The concurrent-writer and orphan-worker cases run real processes.
``docs/reliability.md`` maps every guarantee to its test here.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner, Result

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq import _io, _pool
from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.cli import main
from spt_dgpq.envs import ReachAvoidEnv
from spt_dgpq.envs.dynamics import LinearSystem
from spt_dgpq.learner import SPTDGPQ
from spt_dgpq.learner.common import savefile
from spt_dgpq.learner.dgpq import persist
from spt_dgpq.oracle import api as oracle_api
from spt_dgpq.pipeline import ExperimentConfig, run_experiment
from spt_dgpq.pipeline.experiment import config_from_record, resume_experiment
from spt_dgpq.pipeline.lock import LOCK_FILE
from spt_dgpq.pipeline.rundir import MARKER_FILE, clean_stale_tmp, read_run_config
from spt_dgpq.sets import Ball, Box
from spt_dgpq.studies.sweep import parse_spec, run_sweep
from spt_dgpq.tasks import ReachAvoidTask
from tests.integration.savefiles import rewrite_meta

PITCH = "spt_dgpq/AircraftPitch-v0"
MOTOR = "spt_dgpq/DCMotor-v0"
LINUX = sys.platform.startswith("linux")
SRC = Path(__file__).resolve().parents[2] / "src"


def cli(*args: str) -> Result:
    return CliRunner().invoke(main, list(args))


def ok(res: Result) -> Result:
    assert res.exit_code == 0, res.output
    return res


def spt_cmd(*args: str) -> list[str]:
    """The ``spt-dgpq`` command line run by this interpreter."""
    return [sys.executable, "-c", "from spt_dgpq.cli import main; main()", *args]


def one_line_error(res: Result, needle: str) -> str:
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert needle in lines[0], lines[0]
    return lines[0]


def train_run(out: Path, *extra: str, steps: int = 300, seed: int = 0) -> Path:
    ok(
        cli(
            "train",
            "--algo",
            "spt-dgpq",  # these tests read SPT-DGPQ models and checkpoints
            "--env",
            PITCH,
            "--steps",
            str(steps),
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--log-interval",
            "100",
            *extra,
        )
    )
    return out


def wait_for(
    cond: Any, proc: subprocess.Popen[bytes] | None, what: str, limit: float = 120
) -> None:
    deadline = time.monotonic() + limit
    while not cond():
        if proc is not None and proc.poll() is not None:
            out = proc.stdout.read().decode() if proc.stdout else ""
            raise AssertionError(f"process ended before {what}: {out}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


# --------------------------------------------------------------------------- processes (Linux)


def _stat(pid: int) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()


def children(pid: int) -> set[int]:
    """Live child processes of ``pid``."""
    out = set()
    for name in os.listdir("/proc"):
        if name.isdigit():
            fields = _stat(int(name))
            if fields is not None and int(fields[1]) == pid and fields[0] != "Z":
                out.add(int(name))
    return out


def alive(pid: int) -> bool:
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"  # a zombie has exited


def newest_mtime(root: Path) -> float:
    return max((p.stat().st_mtime for p in root.rglob("*") if p.is_file()), default=0.0)


def kill_and_check_workers(proc: subprocess.Popen[bytes], workers: set[int], root: Path) -> None:
    """SIGKILL ``proc``; its workers must be gone within 5 s and write nothing afterwards."""
    before = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    proc.send_signal(signal.SIGKILL)
    t_kill = time.time()
    proc.wait()
    deadline = time.monotonic() + 5.0
    while any(alive(w) for w in workers):
        assert time.monotonic() < deadline, f"workers {workers} outlived their parent by 5 s"
        time.sleep(0.05)
    time.sleep(2.0)  # what a lingering worker would have written by now
    late = [
        str(p)
        for p in root.rglob("*")
        if p.is_file() and p.stat().st_mtime > t_kill + 0.5 and p not in before
    ]
    late += [
        str(p)
        for p, ns in before.items()
        if p.exists() and p.stat().st_mtime_ns != ns and p.stat().st_mtime > t_kill + 0.5
    ]
    assert not late, f"written after the parent died: {late}"


@pytest.fixture
def reaped() -> Iterator[list[subprocess.Popen[bytes]]]:
    procs: list[subprocess.Popen[bytes]] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()


# =========================================================================== 1. --out ownership


def test_out_refuses_a_users_folder_and_leaves_it_untouched(tmp_path: Path) -> None:
    d = tmp_path / "d"
    d.mkdir()
    (d / "model.zip").write_text("mine")
    (d / "train_stats.json").write_text("mine too")
    one_line_error(
        cli("train", "--env", PITCH, "--steps", "10", "--out", str(d)), "was not made by spt-dgpq"
    )
    assert sorted(p.name for p in d.iterdir()) == ["model.zip", "train_stats.json"]
    assert (d / "model.zip").read_text() == "mine"


def test_a_claim_killed_before_its_marker_is_claimed_again(tmp_path: Path) -> None:
    # a kill during the marker write leaves only its temporary file (found by the sweep kill test)
    d = tmp_path / "r"
    d.mkdir()
    (d / f".{MARKER_FILE}.k9x2ab.tmp").write_text("spt-dgpq 0.2")
    train_run(d, steps=200)
    assert (d / MARKER_FILE).is_file()
    assert not list(d.glob(f".{MARKER_FILE}.*.tmp"))  # cleaned under the lock
    other = tmp_path / "u"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    (other / f".{MARKER_FILE}.k9x2ab.tmp").write_text("x")
    one_line_error(
        cli("train", "--env", PITCH, "--steps", "10", "--out", str(other)), "was not made by"
    )  # a user's file beside such a leftover still makes the directory someone else's


def test_out_empty_string_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    one_line_error(cli("train", "--env", PITCH, "--steps", "10", "--out", ""), "--out: must not")
    assert list(tmp_path.iterdir()) == []


def test_overwrite_is_needed_and_removes_only_our_run_files(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r")
    (run / "notes.txt").write_text("a user's file")
    one_line_error(cli("train", "--env", PITCH, "--steps", "200", "--out", str(run)), "--overwrite")
    train_run(run, "--overwrite", steps=200)
    assert (run / "notes.txt").read_text() == "a user's file"
    assert read_run_config(run)["steps"] == 200
    assert (run / MARKER_FILE).is_file()


# =========================================================================== 2. one writer


def test_two_train_processes_into_one_out(tmp_path: Path, reaped: list[Any]) -> None:
    """The second `spt-dgpq train` into a directory being written is refused (exit 2, one
    line naming the first's pid) and writes nothing; the first finishes alone."""
    out = tmp_path / "c"
    common = ["--env", MOTOR, "--out", str(out), "--log-interval", "500", "--no-progress"]
    common += ["--algo", "spt-dgpq"]
    first = subprocess.Popen(
        spt_cmd("train", "--steps", "30000", "--seed", "0", *common),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    reaped.append(first)
    wait_for(lambda: (out / LOCK_FILE).exists(), first, "the first train to take the lock")
    second = subprocess.run(
        spt_cmd("train", "--steps", "300", "--seed", "7", *common),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert second.returncode == 2, second.stdout + second.stderr
    message = (second.stdout + second.stderr).strip()
    assert message.count("\n") == 0, message
    assert f"another `spt-dgpq train` (pid {first.pid})" in message
    assert first.wait(timeout=600) == 0, first.stdout.read().decode() if first.stdout else ""
    assert read_run_config(out)["seed"] == 0
    assert SPTDGPQ.load(out / "model.zip").seed == 0
    rows = (out / "progress.csv").read_text().splitlines()
    assert sum(r.startswith("time/") for r in rows) == 1  # one header: one writer
    steps = [int(r.split(",")[0]) for r in rows[1:]]
    assert steps == sorted(steps) and steps[-1] == 30000
    assert not (out / LOCK_FILE).exists()


def test_sweep_and_reproduce_into_one_out(tmp_path: Path, reaped: list[Any]) -> None:
    """One lock for every writer: a sweep into a directory that `reproduce` is writing is
    refused, and so is a `reproduce` into a directory a sweep is writing."""
    out = tmp_path / "shared"
    repro = subprocess.Popen(
        spt_cmd(
            "reproduce",
            "--out",
            str(out),
            "--jobs",
            "1",
            "--seeds",
            "1",
            "--steps",
            "40000",
            "--episodes",
            "2",
            "--benchmarks",
            "pitch",
            "--methods",
            "spt-dgpq",
            "--no-progress",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    reaped.append(repro)
    wait_for(lambda: (out / LOCK_FILE).exists(), repro, "reproduce to take the lock")
    spec = {"name": "s", "seeds": [0], "steps": 50, "eval_episodes": 2, "fixed": {"env": PITCH}}
    with pytest.raises(
        ConfigError, match=rf"^--out: another `spt-dgpq reproduce` \(pid {repro.pid}\)"
    ):
        run_sweep(spec, out, jobs=1)
    assert not (out / "sweep.json").exists()
    repro.kill()
    repro.wait()

    out2 = tmp_path / "shared2"
    (tmp_path / "s.json").write_text(json.dumps({**spec, "steps": 40000}))
    sweep = subprocess.Popen(
        spt_cmd("sweep", str(tmp_path / "s.json"), "--out", str(out2), "-j", "1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    reaped.append(sweep)
    wait_for(lambda: (out2 / LOCK_FILE).exists(), sweep, "the sweep to take the lock")
    res = cli(
        "reproduce",
        "--out",
        str(out2),
        "--seeds",
        "1",
        "--steps",
        "50",
        "--episodes",
        "2",
        "--benchmarks",
        "pitch",
        "--methods",
        "spt-dgpq",
        "--no-progress",
    )
    assert res.exit_code == 2, res.output
    line = res.output.strip().splitlines()[-1]  # (after reproduce's header line)
    assert line.startswith("error: --out: "), res.output
    # (the sweep's folder is not a run directory either, so ownership may refuse it first)
    assert f"another `spt-dgpq sweep` (pid {sweep.pid})" in line or "not made by" in line, line
    assert not (out2 / "table2.md").exists()


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path: Path) -> None:
    out = tmp_path / "r"
    out.mkdir()
    (out / MARKER_FILE).write_text("spt-dgpq\n")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_FILE).write_text(json.dumps({"pid": dead.pid, "command": "spt-dgpq train"}))
    train_run(out, steps=100)
    assert not (out / LOCK_FILE).exists()


# =========================================================================== 3. run identity


def _swap_checkpoint(tmp_path: Path) -> tuple[Path, Path]:
    """Two finished runs with checkpoints (seeds 0 and 7); run a made unfinished."""
    a = train_run(tmp_path / "a", "--checkpoint-every", "100", steps=300, seed=0)
    b = train_run(tmp_path / "b", "--checkpoint-every", "100", steps=300, seed=7)
    (a / "model.zip").unlink()
    (a / "metrics.json").unlink()
    return a, b


def test_resume_refuses_a_checkpoint_from_another_run(tmp_path: Path) -> None:
    a, b = _swap_checkpoint(tmp_path)
    shutil.copy(b / "checkpoint.zip", a / "checkpoint.zip")
    one_line_error(
        cli("train", "--resume", str(a)), "belongs to another run (seed 7 there, 0 here)"
    )
    assert not (a / "model.zip").exists()
    # the run path used by sweeps refuses it too (no silent restart, no mixed run)
    cfg = config_from_record(read_run_config(a))
    with pytest.raises(ConfigError, match="belongs to another run"):
        run_experiment(cfg, a, evaluate_policy=False)


def test_resume_refuses_an_old_format_checkpoint_of_another_seed(tmp_path: Path) -> None:
    """A version-2 checkpoint (no identity) is still checked: its seed and learner config."""
    a, b = _swap_checkpoint(tmp_path)
    shutil.copy(b / "checkpoint.zip", a / "checkpoint.zip")

    def downgrade(meta: dict[str, Any]) -> None:
        meta["format_version"] = 2
        del meta["identity"]

    rewrite_meta(a / "checkpoint.zip", downgrade)
    one_line_error(cli("train", "--resume", str(a)), "seed 7 there, 0 here")


def test_resume_refuses_a_checkpoint_with_another_run_id(tmp_path: Path) -> None:
    a, _ = _swap_checkpoint(tmp_path)
    rewrite_meta(a / "checkpoint.zip", lambda m: m["identity"].update(run_id="f" * 64))
    one_line_error(cli("train", "--resume", str(a)), "run id ffffffffffff there")


def test_own_checkpoint_still_resumes_to_the_same_model(tmp_path: Path) -> None:
    a, _ = _swap_checkpoint(tmp_path)
    ok(cli("train", "--resume", str(a)))
    ref = train_run(tmp_path / "ref", "--checkpoint-every", "100", steps=300, seed=0)
    got, want = SPTDGPQ.load(a / "model.zip"), SPTDGPQ.load(ref / "model.zip")
    for k, v in want.table.state_dict().items():
        assert np.array_equal(np.asarray(got.table.state_dict()[k]), np.asarray(v)), k
    assert got.run_id == want.run_id == read_run_config(a)["run_id"]


@pytest.fixture(scope="module")
def motor_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("motor") / "motor.zip"
    SPTDGPQ(gym.make(MOTOR), seed=0).learn(200).save(path)
    return path


def test_load_refuses_a_model_of_another_env_id(motor_model: Path) -> None:
    """A DC-motor model (6 actions, obs dim 4) on an aircraft env with 6 actions."""
    six = gym.make(PITCH, actions=[-10.0, -5.0, -2.0, 2.0, 5.0, 10.0])
    with pytest.raises(
        SaveFileError,
        match=r"^env: the model was saved for 'spt_dgpq/DCMotor-v0', not "
        r"'spt_dgpq/AircraftPitch-v0'.*allow_other_env=True",
    ):
        SPTDGPQ.load(motor_model, env=six)
    agent = SPTDGPQ.load(motor_model, env=six, allow_other_env=True)  # explicit opt-out
    assert agent.n_actions == 6


def _plain_env(center: float) -> ReachAvoidEnv:
    task = ReachAvoidTask(
        Box([-1.0, -1.0], [1.0, 1.0]), Ball([center, 0.0], 0.3), Ball([0.0, 1.5], 0.1), horizon=20
    )
    system = LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1)
    return ReachAvoidEnv(system, task, [-1.0, 1.0], reward="phi")


def test_load_without_env_ids_compares_the_problem(tmp_path: Path) -> None:
    SPTDGPQ(_plain_env(1.5), seed=0).learn(50).save(tmp_path / "m.zip")
    assert SPTDGPQ.load(tmp_path / "m.zip", env=_plain_env(1.5)).n_actions == 2
    with pytest.raises(SaveFileError, match=r"^env: its task or actions differ"):
        SPTDGPQ.load(tmp_path / "m.zip", env=_plain_env(-1.5))
    SPTDGPQ.load(tmp_path / "m.zip", env=_plain_env(-1.5), allow_other_env=True)


def test_save_format_3_carries_identity_and_versions_1_2_still_load(
    motor_model: Path, tmp_path: Path
) -> None:
    meta = json.loads(zipfile.ZipFile(motor_model).read("metadata.json"))
    assert meta["format_version"] == persist.SAVE_VERSION == 3
    ident = meta["identity"]
    assert ident["env_id"] == MOTOR and ident["seed"] == 0 and ident["config"] == meta["config"]
    assert {"run_id", "env", "resolved", "experiment", "env_kwargs"} <= set(ident)
    for version in (1, 2):
        old = tmp_path / f"v{version}.zip"
        shutil.copy(motor_model, old)

        def downgrade(m: dict[str, Any], v: int = version) -> None:
            m["format_version"] = v
            del m["identity"]

        rewrite_meta(old, downgrade)
        agent = SPTDGPQ.load(old)
        assert agent.run_id is None and agent.num_timesteps == 200
        if version == 1:
            assert agent.lower.size == 0


def test_evaluate_refuses_a_model_copied_from_another_run(tmp_path: Path) -> None:
    a = train_run(tmp_path / "a", seed=0)
    b = train_run(tmp_path / "b", seed=7)
    shutil.copy(b / "model.zip", a / "model.zip")
    one_line_error(cli("evaluate", str(a), "--episodes", "2"), "belongs to another run")
    assert not (a / "eval").exists()


# =========================================================================== 4. no code from files


EVIL = """
from pathlib import Path
Path({marker!r}).write_text("imported")
import gymnasium as gym
class Env(gym.Env):
    pass
"""


@pytest.fixture
def planted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A module next to the files that would write ``MARKER`` if it were ever imported."""
    (tmp_path / "evil_mod.py").write_text(EVIL.format(marker=str(tmp_path / "MARKER")))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop("evil_mod", None)


def test_load_without_env_never_imports_a_module_named_by_the_file(
    planted: Path, motor_model: Path
) -> None:
    for env_id in ("evil_mod:Env", "evil_mod:spt_dgpq/DCMotor-v0", "nope/Unregistered-v0"):
        path = planted / "model.zip"
        shutil.copy(motor_model, path)
        rewrite_meta(path, lambda m, e=env_id: m.update(env_id=e))
        with pytest.raises(SaveFileError, match=r"^env: the file names .*not a registered env id"):
            SPTDGPQ.load(path)
        with pytest.raises(SaveFileError):
            SPTDGPQ.load_checkpoint(path)
    assert not (planted / "MARKER").exists()
    assert "evil_mod" not in sys.modules


def test_load_in_a_fresh_process_next_to_a_planted_module(
    tmp_path: Path, motor_model: Path
) -> None:
    """As in the issue: ``python -c`` in the model's folder (which is then on sys.path)."""
    (tmp_path / "evil_mod.py").write_text(EVIL.format(marker=str(tmp_path / "MARKER")))
    shutil.copy(motor_model, tmp_path / "model.zip")
    rewrite_meta(tmp_path / "model.zip", lambda m: m.update(env_id="evil_mod:Env"))
    code = (
        "import sys\n"
        "from spt_dgpq import SaveFileError\n"
        "from spt_dgpq.learner import SPTDGPQ\n"
        "try:\n"
        "    SPTDGPQ.load('model.zip')\n"
        "except SaveFileError as exc:\n"
        "    print(exc)\n"
        "print('evil_mod' in sys.modules)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr
    assert "not a registered env id" in res.stdout and res.stdout.strip().endswith("False")
    assert not (tmp_path / "MARKER").exists()


def test_run_dir_env_id_never_imports_a_module(planted: Path) -> None:
    run = train_run(planted / "run")
    record = read_run_config(run)
    record["env_id"] = record["experiment"]["env_id"] = "evil_mod:Env"
    (run / "config.json").write_text(json.dumps(record))
    one_line_error(cli("evaluate", str(run), "--episodes", "2"), "not a registered env id")
    one_line_error(cli("train", "--resume", str(run)), "not a registered env id")
    assert not (planted / "MARKER").exists()
    assert "evil_mod" not in sys.modules


# =========================================================================== 5. loadable saves


def test_float32_overflow_ends_the_episode_like_a_non_finite_state() -> None:
    env = gym.make(PITCH, actions=[1e300, -1e300]).unwrapped
    obs0, _ = env.reset(seed=0)
    obs, _, terminated, truncated, info = env.step(0)
    assert terminated and not truncated
    assert info["termination_reason"] == "non_finite" and info["non_finite"] == "observation"
    assert np.all(np.isfinite(obs)) and np.array_equal(obs, obs0)  # the last finite state


def test_training_on_overflowing_actions_saves_a_model_that_loads(tmp_path: Path) -> None:
    env = gym.make(PITCH, actions=[1e300, -1e300])
    agent = SPTDGPQ(env, seed=0).learn(300)
    assert agent.stats.non_finite > 0
    agent.save(tmp_path / "m.zip")
    again = SPTDGPQ.load(tmp_path / "m.zip", env=gym.make(PITCH, actions=[1e300, -1e300]))
    assert again.num_timesteps == 300


@pytest.mark.parametrize("method", ["save", "save_checkpoint"])
def test_save_refuses_what_load_would_reject(tmp_path: Path, method: str) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(100)
    path = tmp_path / "m.zip"
    path.write_bytes(b"the previous file")
    agent.obs_scale = agent.obs_scale.copy()
    agent.obs_scale[0] = math.inf  # a state load() refuses
    with pytest.raises(SaveFileError, match="not saved \\(nothing written\\)"):
        getattr(agent, method)(path)
    assert path.read_bytes() == b"the previous file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"]


# =========================================================================== 6. orphan workers


@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_kill_9_of_reproduce_leaves_no_worker_and_no_late_write(
    tmp_path: Path, reaped: list[Any]
) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        spt_cmd(
            "reproduce",
            "--out",
            str(out),
            "--jobs",
            "2",
            "--seeds",
            "4",
            "--steps",
            "40000",
            "--episodes",
            "2",
            "--benchmarks",
            "pitch",
            "--methods",
            "spt-dgpq",
            "--no-progress",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    reaped.append(proc)
    wait_for(lambda: len(list(out.rglob("progress.csv"))) >= 2, proc, "two runs training")
    workers = children(proc.pid)
    assert len(workers) >= 2, workers
    kill_and_check_workers(proc, workers, out)
    assert not list(out.rglob("metrics.json"))  # no run finished on a dead parent's behalf


@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_kill_9_of_sweep_leaves_no_worker_and_no_late_write(
    tmp_path: Path, reaped: list[Any]
) -> None:
    spec = {
        "name": "k",
        "seeds": [0, 1, 2],
        "steps": 40000,
        "eval_episodes": 2,
        "fixed": {"env": PITCH},
    }
    (tmp_path / "s.json").write_text(json.dumps(spec))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        spt_cmd("sweep", str(tmp_path / "s.json"), "--out", str(out), "-j", "2"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    reaped.append(proc)
    wait_for(lambda: len(list(out.rglob("progress.csv"))) >= 2, proc, "two runs training")
    workers = children(proc.pid)
    assert len(workers) >= 2, workers
    kill_and_check_workers(proc, workers, out)
    assert not list(out.rglob("metrics.json"))


POOL_SCRIPT = """
import os, sys, time
from spt_dgpq._pool import PARENT_ENV, process_pool
pool = process_pool(2)
seen = set()
while len(seen) < 2:  # until both workers run (their initializer started the watch)
    seen |= {f.result() for f in [pool.submit(os.getenv, PARENT_ENV) for _ in range(4)]}
print(" ".join(sorted(seen)), flush=True)
futs = [pool.submit(time.sleep, 120) for _ in range(2)]
time.sleep(120)
"""


@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_process_pool_workers_watch_their_parent(reaped: list[Any]) -> None:
    """The pool the oracle uses (and run_tasks): workers exit when the parent is killed."""
    proc = subprocess.Popen([sys.executable, "-c", POOL_SCRIPT], stdout=subprocess.PIPE)
    reaped.append(proc)
    assert proc.stdout is not None
    pairs = [item.split(":") for item in proc.stdout.readline().decode().split()]
    workers = {int(w) for w, _ in pairs}
    assert len(workers) == 2 and {int(p) for _, p in pairs} == {proc.pid}
    assert workers <= children(proc.pid)
    t0 = time.monotonic()
    proc.kill()
    proc.wait()
    while any(alive(w) for w in workers):
        assert time.monotonic() - t0 < 2.0, "pool workers outlived their parent"
        time.sleep(0.05)


def test_the_oracle_pool_is_the_watched_pool(monkeypatch: pytest.MonkeyPatch) -> None:
    made: list[int] = []

    def spy(jobs: int) -> Any:
        made.append(jobs)
        return _pool.process_pool(jobs)

    monkeypatch.setattr(oracle_api, "process_pool", spy)
    env = gym.make(PITCH)
    starts = env.unwrapped.task.sample_initial(np.random.default_rng(0), 4)  # type: ignore[attr-defined]
    res = oracle_api.min_reach_times(env, starts, jobs=2)
    assert len(res) == 4 and made == [2]


def test_a_write_after_the_parent_died_ends_the_worker(tmp_path: Path) -> None:
    """The last line of defence: every atomic write checks the parent first."""
    code = textwrap.dedent(f"""
        import os
        from spt_dgpq._io import PARENT_ENV, atomic_write_text
        os.environ[PARENT_ENV] = f"{{os.getpid()}}:1"  # 'my parent was pid 1': not true here
        atomic_write_text({str(tmp_path / "x.txt")!r}, "late")
    """)
    res = subprocess.run([sys.executable, "-c", code], timeout=120)
    assert res.returncode == 70
    assert not (tmp_path / "x.txt").exists()
    assert _io.PARENT_ENV == _pool.PARENT_ENV


# =========================================================================== 7. read-only installs


def test_import_and_cli_without_any_writable_cache(tmp_path: Path) -> None:
    """HOME and NUMBA_CACHE_DIR unusable and the package's __pycache__ impossible (a copy of
    src/ whose __pycache__ names are files, read-only): import, --version and training work,
    with one warning."""
    src = tmp_path / "src"
    shutil.copytree(SRC, src, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for d in [src, *(p for p in src.rglob("*") if p.is_dir())]:
        (d / "__pycache__").write_text("not a directory")  # even root cannot cache here
    blocked = tmp_path / "blocked"
    blocked.write_text("a file, so nothing can be created below it")
    for p in src.rglob("*"):
        p.chmod(0o555 if p.is_dir() else 0o444)
    env = {
        **os.environ,
        "HOME": str(blocked),
        "NUMBA_CACHE_DIR": str(blocked / "numba"),
        "PYTHONPATH": str(src),
        "XDG_CACHE_HOME": str(blocked / "xdg"),
    }
    env.pop("SPT_DGPQ_NUMBA", None)
    code = (
        "import gymnasium as gym\n"
        "import spt_dgpq\n"
        "from spt_dgpq import _numba\n"
        "from spt_dgpq.learner import SPTDGPQ\n"
        f"assert spt_dgpq.__file__.startswith({str(src)!r}), spt_dgpq.__file__\n"
        "assert _numba.NUMBA_ENABLED\n"
        "SPTDGPQ(gym.make('spt_dgpq/AircraftPitch-v0'), seed=0).learn(100)\n"
        "print('trained')\n"
    )
    try:
        res = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp_path,
        )
        assert res.returncode == 0, res.stderr
        assert "trained" in res.stdout
        assert res.stderr.count("numba cannot cache compiled kernels") == 1, res.stderr
        assert "Traceback" not in res.stderr
        version = subprocess.run(
            spt_cmd("--version"), env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path
        )
        assert version.returncode == 0, version.stderr
        assert version.stdout.startswith("spt-dgpq ")
    finally:
        for p in [src, *src.rglob("*")]:
            p.chmod(0o755 if p.is_dir() else 0o644)


# =========================================================================== 8. env inputs


def test_reset_refuses_starts_in_the_unsafe_set_or_the_target(config_error: Any) -> None:
    env = gym.make(PITCH, safety_margin=0.05).unwrapped  # unsafe ball r=0.1 at [0.7, 0, 0]
    with config_error("initial_state: .* inside the unsafe set"):
        env.reset(options={"initial_state": [0.7, 0.0, 0.0]})
    with config_error("initial_state: .* within the safety margin"):
        env.reset(options={"initial_state": [0.84, 0.0, 0.0]})  # 0.04 from it, margin 0.05
    with config_error("initial_state: .* inside the target"):
        env.reset(options={"initial_state": [0.0, 0.0, 0.0]})
    obs, info = env.reset(options={"initial_state": [0.9, 0.0, 0.0]})  # 0.1 away: fine
    assert info["reach_time"] is None and obs.shape == (4,)
    assert "**rejected**" in (ReachAvoidEnv.__doc__ or "")  # documented in the env docstring


class _WrongShape:
    """A user system whose step returns a wrong shape (or not an array)."""

    state_dim, control_dim, dt = 2, 1, 0.1

    def __init__(self, out: Any) -> None:
        self.out = out

    def step(self, x: Any, u: Any) -> Any:
        return self.out

    def step_batch(self, xs: Any, u: Any) -> Any:
        return xs


@pytest.mark.parametrize(
    "out",
    [np.zeros(1), np.zeros(3), np.zeros((2, 1)), [0.0, 0.0], "xy", None, np.array([1j, 2j])],
)
def test_dynamics_returning_a_wrong_shape_is_a_one_line_error(out: Any, config_error: Any) -> None:
    task = ReachAvoidTask(
        Box([-1.0, -1.0], [1.0, 1.0]), Ball([1.5, 0.0], 0.3), Ball([0.0, 1.5], 0.1), horizon=20
    )
    env = ReachAvoidEnv(_WrongShape(out), task, [-1.0, 1.0])
    env.reset(seed=0)
    with config_error("dynamics: _WrongShape.step returned") as info:
        env.step(0)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "action", [1.7, 1.0, np.float64(1.0), "1", None, [1], np.array([1]), np.bool_(True)]
)
def test_non_integer_actions_are_rejected(action: Any, config_error: Any) -> None:
    env = gym.make(PITCH).unwrapped
    env.reset(seed=0)
    assert not env.action_space.contains(action)  # what Gymnasium says
    with config_error("action: must be an integer"):
        env.step(action)


@pytest.mark.parametrize("action", [1, np.int64(1), np.array(1), np.int32(2), True])
def test_integer_actions_are_accepted(action: Any) -> None:
    env = gym.make(PITCH).unwrapped
    env.reset(seed=0)
    assert env.action_space.contains(action)
    env.step(action)


def test_gym_make_with_bad_arguments_is_a_config_error(config_error: Any) -> None:
    with config_error("bad_kwarg: not an argument of DCMotorEnv; allowed: dt, horizon"):
        gym.make(MOTOR, bad_kwarg=1)
    with config_error("reward_kwargs: must be a dict"):
        gym.make(MOTOR, reward_kwargs=[1])
    with config_error("reward_kwargs: must be a dict"):
        ReachAvoidEnv(
            LinearSystem([[0.0]], [1.0], 0.1),
            ReachAvoidTask(Box([-1.0], [1.0]), Ball([3.0], 0.5), Ball([-3.0], 0.5), 5),
            [-1.0, 1.0],
            reward_kwargs=[1],
        )  # type: ignore[arg-type]


# =========================================================================== 9. files and paths


def test_progress_csv_symlink_is_never_followed(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    run = tmp_path / "r"
    run.mkdir()
    (run / "progress.csv").symlink_to(victim)
    with pytest.raises(ConfigError, match=r"progress.csv: is a symbolic link"):
        SPTDGPQ(gym.make(PITCH), seed=0).learn(10, log_dir=run)
    res = cli("train", "--env", PITCH, "--steps", "10", "--out", str(run))
    assert res.exit_code == 2
    assert victim.read_text() == "precious"


def test_resume_through_a_planted_progress_link_is_refused(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", "--checkpoint-every", "100")
    (run / "model.zip").unlink()
    victim = tmp_path / "victim.csv"
    victim.write_text("precious")
    (run / "progress.csv").unlink()
    (run / "progress.csv").symlink_to(victim)
    one_line_error(cli("train", "--resume", str(run)), "is a symbolic link")
    assert victim.read_text() == "precious"


def test_eval_dir_symlink_is_never_followed(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "metrics.json").write_text("precious")
    (run / "eval").symlink_to(elsewhere, target_is_directory=True)
    one_line_error(cli("evaluate", str(run), "--episodes", "2"), "is a symbolic link")
    assert (elsewhere / "metrics.json").read_text() == "precious"
    assert sorted(p.name for p in elsewhere.iterdir()) == ["metrics.json"]


@pytest.mark.parametrize("name", ["model.zip", "checkpoint.zip", "config.json"])
def test_run_files_that_are_symlinks_are_never_followed(tmp_path: Path, name: str) -> None:
    run = train_run(tmp_path / "r", "--checkpoint-every", "100")
    victim = tmp_path / "victim"
    victim.write_bytes((run / name).read_bytes())
    (run / name).unlink()
    (run / name).symlink_to(victim)
    before = victim.read_bytes()
    if name == "config.json":
        one_line_error(cli("evaluate", str(run), "--episodes", "2"), "is a symbolic link")
    elif name == "model.zip":
        one_line_error(cli("evaluate", str(run), "--episodes", "2"), "is a symbolic link")
    else:
        (run / "model.zip").unlink()  # unfinished: --resume reads the checkpoint
        one_line_error(cli("train", "--resume", str(run)), "is a symbolic link")
    with pytest.raises(ConfigError, match="is a symbolic link"):
        _io.atomic_write_bytes(run / name, b"x")  # a write never replaces (or follows) it
    assert (run / name).is_symlink() and victim.read_bytes() == before


def test_sweep_name_cannot_leave_runs(config_error: Any) -> None:
    for name in ("../../x", "a/b", "..", ".hidden", "a\\b"):
        with config_error("spec: name: must be letters"):
            parse_spec({"name": name, "fixed": {"env": PITCH}})
    assert parse_spec({"name": "ok-1.2_x", "fixed": {"env": PITCH}}).name == "ok-1.2_x"


def _bomb(path: Path, member: str, size: int) -> None:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open(member, "w", force_zip64=True) as fh:
            chunk = b" " * 2**20
            for _ in range(size // len(chunk)):
                fh.write(chunk)
        zf.writestr("arrays.npz" if member == "metadata.json" else "metadata.json", b"{}")


def test_zip_members_are_limited_before_decompression(tmp_path: Path) -> None:
    path = tmp_path / "bomb.zip"
    _bomb(path, "metadata.json", persist.MAX_METADATA_BYTES + 2**20)
    assert path.stat().st_size < 2**20  # a small file ...
    t0 = time.perf_counter()
    with pytest.raises(
        SaveFileError, match=r"metadata.json: decompresses to .* more than the limit"
    ):
        SPTDGPQ.load(path)  # ... refused from its header, without inflating it
    assert time.perf_counter() - t0 < 5.0


def test_arrays_member_limit(
    tmp_path: Path, motor_model: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(savefile, "MAX_ARRAYS_BYTES", 1000)  # the container reader's limit
    with pytest.raises(SaveFileError, match=r"arrays.npz: decompresses to .* more than the limit"):
        SPTDGPQ.load(motor_model)


def test_a_lying_zip_header_is_still_bounded() -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("m", b"x" * 5000)
    with zipfile.ZipFile(buf) as zf:
        zf.getinfo("m").file_size = 10  # the header claims 10 bytes
        with pytest.raises((ConfigError, zipfile.BadZipFile)):
            _io.read_zip_member(zf, "m", 100)


def test_stale_tmp_files_of_ours_are_cleaned_when_a_run_starts(tmp_path: Path) -> None:
    run = tmp_path / "r"
    run.mkdir()
    (run / MARKER_FILE).write_text("spt-dgpq\n")
    ours = [
        run / ".model.zip.k3j_x9ab.tmp",
        run / ".progress.csv.abcdefgh.tmp",
        run / ".checkpoint.zip.zz12zz34.tmp",
    ]
    for p in ours:
        p.write_bytes(b"left by a kill -9")
    (run / ".notes.abcdefgh.tmp").write_text("a user's")
    (run / "eval").mkdir()
    (run / "eval" / ".metrics.json.abcdefgh.tmp").write_text("{")
    assert len(clean_stale_tmp(run)) == 4  # (the function; the run path calls it under lock)
    for p in ours:
        p.write_bytes(b"left by a kill -9")
    run_experiment(ExperimentConfig(env_id=PITCH, steps=50, eval_episodes=2), run)
    assert not any(p.exists() for p in ours)
    assert (run / ".notes.abcdefgh.tmp").read_text() == "a user's"


def test_stale_tmp_files_are_cleaned_when_a_run_resumes(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", "--checkpoint-every", "100")
    (run / "model.zip").unlink()
    stale = run / ".config.json.q1w2e3r4.tmp"
    stale.write_text("{")
    ok(cli("train", "--resume", str(run)))
    assert not stale.exists()


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_writes_honour_the_umask(tmp_path: Path, mask: int) -> None:
    old = os.umask(mask)
    try:
        p = _io.atomic_write_text(tmp_path / "f.txt", "x")
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
    finally:
        os.umask(old)
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask == plain.stat().st_mode & 0o777


def test_save_to_an_existing_directory_is_an_error(tmp_path: Path, config_error: Any) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(20)
    (tmp_path / "dir").mkdir()
    with config_error("path: .*dir is a directory"):
        agent.save(tmp_path / "dir")
    assert not (tmp_path / "dir.zip").exists()
    (tmp_path / "d2.zip").mkdir()
    with config_error("path: .*d2.zip is a directory"):
        agent.save(tmp_path / "d2")


def test_an_unwritable_save_path_is_a_one_line_config_error(tmp_path: Path) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(20)
    (tmp_path / "file").write_text("a file, not a folder")
    with pytest.raises(ConfigError, match="cannot write") as info:
        agent.save(tmp_path / "file" / "sub" / "m.zip")
    assert "\n" not in str(info.value) and not isinstance(info.value, SaveFileError)


def test_resume_with_a_corrupt_model_and_a_good_checkpoint_resumes(tmp_path: Path) -> None:
    run = train_run(tmp_path / "r", "--checkpoint-every", "100", steps=300)
    good = SPTDGPQ.load(run / "model.zip")
    (run / "model.zip").write_bytes(b"PK\x03\x04 not a model any more")
    res = ok(cli("train", "--resume", str(run)))
    assert "resuming" in res.output
    again = SPTDGPQ.load(run / "model.zip")
    assert again.num_timesteps == 300
    for k, v in good.table.state_dict().items():
        assert np.array_equal(np.asarray(again.table.state_dict()[k]), np.asarray(v)), k


def test_train_out_into_a_finished_sweep_run_is_never_reused(tmp_path: Path) -> None:
    spec = {
        "name": "s",
        "seeds": [0],
        "steps": 200,
        "eval_episodes": 3,
        "log_interval": 100,
        "fixed": {"env": PITCH},
    }
    out = tmp_path / "sw"
    assert run_sweep(spec, out, jobs=1).ok
    (run,) = list((out / "runs").iterdir())
    stale = {n: (run / n).read_bytes() for n in ("metrics.json", "episodes.csv")}
    one_line_error(
        cli("train", "--env", PITCH, "--steps", "150", "--seed", "3", "--out", str(run)),
        "--overwrite",
    )
    train_run(run, "--overwrite", steps=150, seed=3)
    for name, raw in stale.items():  # even the sweep's files, left behind, are not trusted
        (run / name).write_bytes(raw)
    again = run_sweep(spec, out, jobs=1, max_retries=0)
    assert again.n_skipped == 0 and not again.ok
    assert "holds a different experiment" in again.failed[0]["errors"][0]
    assert read_run_config(run)["seed"] == 3  # the user's train run is left alone


@pytest.mark.parametrize("seed", ["abc", math.nan, -1, 1.5, True])
def test_a_bad_seed_in_config_json_is_an_error(tmp_path: Path, seed: Any) -> None:
    run = train_run(tmp_path / "r")
    good = read_run_config(run)
    for record in (
        {**good, "experiment": {**good["experiment"], "seed": seed}},
        {k: v for k, v in {**good, "seed": seed}.items() if k != "experiment"},
    ):
        (run / "config.json").write_text(json.dumps(record))
        one_line_error(cli("evaluate", str(run), "--episodes", "2"), "seed")
        one_line_error(cli("train", "--resume", str(run)), "seed")
        with pytest.raises(ConfigError, match="seed"):
            resume_experiment(run)


def test_bound_with_a_long_horizon_prints_the_right_value() -> None:
    res = ok(cli("bound", "--horizon", "100000"))
    assert "inf" not in res.output.replace("(inf)", "")
    # 10 * S_T / gamma^T with S_T = 20 (to 1e-2000): 200 * 0.95^-100000 = 8.71969e+2229
    assert "r_max >= 8.71969e+2229 (beyond the float range" in res.output
    data = json.loads(ok(cli("bound", "--horizon", "100000", "--json")).output)
    expected = math.log10(200.0) - 100000 * math.log10(0.95)
    assert data["r_max_lower_bound_log10"] == pytest.approx(expected, rel=1e-12)
    vac = ok(cli("bound", "--horizon", "100000", "--r-max", "1e300"))
    assert "vacuous" in vac.output and "/0 " not in vac.output and "= -inf" not in vac.output
    small = ok(cli("bound"))  # the paper's example is unchanged
    assert "r_max >= 33590.8" in small.output


@pytest.mark.parametrize("value", ["6", 6.0, True, -6, None])
def test_a_saved_n_actions_of_the_wrong_type_gives_a_correct_message(
    motor_model: Path, tmp_path: Path, value: Any
) -> None:
    path = tmp_path / "m.zip"
    shutil.copy(motor_model, path)
    rewrite_meta(path, lambda m: m.update(n_actions=value))
    with pytest.raises(SaveFileError, match=r"n_actions must be an integer >= 1 \(got") as info:
        SPTDGPQ.load(path)
    assert "expects 6" not in str(info.value)
