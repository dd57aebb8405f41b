"""Checkpoint and resume: ``learn(checkpoint_every=...)``, ``load_checkpoint`` and ``--resume``.

The contract: a run interrupted at any point (here: SIGKILL of the CLI process after a random
delay) and resumed from its last checkpoint ends with exactly the same model (identical table
and GP arrays, generator state and counters) and identical evaluation records as the
uninterrupted run with the same seed. Checkpoints are taken at episode boundaries, so no
mid-episode environment state is needed; the env's ``np_random`` state is saved instead.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner, Result

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.cli import main
from spt_dgpq.learner import CHECKPOINT_FILE, SPTDGPQ

PITCH = "spt_dgpq/AircraftPitch-v0"
MOTOR = "spt_dgpq/DCMotor-v0"
PENDULUM = "spt_dgpq/InvertedPendulum-v0"
_WALL_KEYS = {"time/wall_s", "time/compile_s", "time/steps_per_s"}


def assert_same_agent(a: SPTDGPQ, b: SPTDGPQ) -> None:
    """Identical table, GPs, tie-breaking generator and counters (wall time excepted)."""
    for name, sa, sb in [("table", a.table.state_dict(), b.table.state_dict())] + [
        (f"gp{i}", ga.state_dict(), gb.state_dict())
        for i, (ga, gb) in enumerate(zip(a.gps, b.gps, strict=True))
    ]:
        assert set(sa) == set(sb), name
        for key, va in sa.items():
            vb = sb[key]
            if isinstance(va, np.ndarray):
                assert va.dtype == vb.dtype, (name, key)
                np.testing.assert_array_equal(va, vb, err_msg=f"{name}/{key}")
            else:
                assert va == vb, (name, key)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    assert a.num_timesteps == b.num_timesteps
    da = {k: v for k, v in vars(a.stats).items() if k not in ("wall_time", "compile_time")}
    db = {k: v for k, v in vars(b.stats).items() if k not in ("wall_time", "compile_time")}
    assert da == db


def resume_to_end(path: Path, env: gym.Env[Any, Any] | None = None) -> SPTDGPQ:
    agent = SPTDGPQ.load_checkpoint(path, env=env)
    assert agent.target_timesteps is not None
    agent.learn(agent.target_timesteps - agent.num_timesteps, reset_num_timesteps=False)
    return agent


# --------------------------------------------------------------------------- API


@pytest.mark.parametrize(
    ("env_id", "steps", "every"),
    [(PITCH, 900, 150), (PITCH, 900, 400), (MOTOR, 700, 333), (PENDULUM, 600, 97)],
)
def test_resume_from_checkpoint_equals_uninterrupted(
    tmp_path: Path, env_id: str, steps: int, every: int
) -> None:
    ref = SPTDGPQ(gym.make(env_id), seed=5).learn(steps)
    ck = tmp_path / "ck.zip"
    full = SPTDGPQ(gym.make(env_id), seed=5).learn(
        steps, checkpoint_every=every, checkpoint_path=ck
    )
    assert_same_agent(full, ref)  # checkpointing does not perturb the run
    resumed = resume_to_end(ck)
    assert every <= SPTDGPQ.load_checkpoint(ck).num_timesteps <= steps
    assert_same_agent(resumed, ref)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(50, ref.obs_dim))
    np.testing.assert_array_equal(resumed.predict(obs)[0], ref.predict(obs)[0])


def test_every_checkpoint_along_the_run_resumes_exactly(tmp_path: Path) -> None:
    """Keep a copy of each checkpoint (via the callback) and resume from every one."""
    ck = tmp_path / "ck.zip"
    copies: list[Path] = []
    seen: set[float] = set()

    def keep(agent: SPTDGPQ) -> None:
        if ck.exists() and ck.stat().st_mtime_ns not in seen:
            seen.add(ck.stat().st_mtime_ns)
            copies.append(Path(shutil.copy(ck, tmp_path / f"copy{len(copies)}.zip")))

    ref = SPTDGPQ(gym.make(PITCH), seed=2).learn(800)
    SPTDGPQ(gym.make(PITCH), seed=2).learn(
        800, callback=keep, checkpoint_every=100, checkpoint_path=ck
    )
    assert len(copies) >= 4
    steps = [SPTDGPQ.load_checkpoint(c).num_timesteps for c in copies]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    for c in copies:
        assert_same_agent(resume_to_end(c), ref)


def test_checkpoint_is_at_an_episode_boundary(tmp_path: Path) -> None:
    ck = tmp_path / "ck.zip"
    ends: list[int] = []

    def cb(agent: SPTDGPQ) -> None:
        if agent._needs_reset is False and agent.stats.episodes > len(ends):
            ends.append(agent.num_timesteps)

    SPTDGPQ(gym.make(PITCH), seed=1).learn(
        500, callback=cb, checkpoint_every=120, checkpoint_path=ck
    )
    loaded = SPTDGPQ.load_checkpoint(ck)
    assert loaded.num_timesteps in ends  # written when an episode ended
    assert loaded._needs_reset is True
    meta = json.loads(zipfile.ZipFile(ck).read("metadata.json"))
    assert meta["checkpoint"]["resume_at"] == "episode_boundary"
    assert meta["checkpoint"]["target_timesteps"] == 500
    assert meta["checkpoint"]["checkpoint_every"] == 120
    assert meta["checkpoint"]["env_rng_state"]["bit_generator"] == "PCG64"


def test_checkpoint_restores_the_env_generator(tmp_path: Path) -> None:
    ck = tmp_path / "ck.zip"
    agent = SPTDGPQ(gym.make(MOTOR), seed=4).learn(300, checkpoint_every=50, checkpoint_path=ck)
    loaded = SPTDGPQ.load_checkpoint(ck)
    meta = json.loads(zipfile.ZipFile(ck).read("metadata.json"))
    assert loaded.env.unwrapped.np_random.bit_generator.state == meta["checkpoint"]["env_rng_state"]
    assert agent.env.unwrapped.np_random is not loaded.env.unwrapped.np_random


def test_checkpoint_is_a_loadable_model(tmp_path: Path) -> None:
    ck = tmp_path / "ck.zip"
    SPTDGPQ(gym.make(PITCH), seed=0).learn(200, checkpoint_every=50, checkpoint_path=ck)
    plain = SPTDGPQ.load(ck)
    ckpt = SPTDGPQ.load_checkpoint(ck)
    assert_same_agent(plain, ckpt)


def test_default_checkpoint_path_is_in_log_dir(tmp_path: Path) -> None:
    SPTDGPQ(gym.make(PITCH), seed=0).learn(200, checkpoint_every=50, log_dir=tmp_path)
    assert (tmp_path / CHECKPOINT_FILE).is_file()


def test_learn_without_checkpoints_writes_none(tmp_path: Path) -> None:
    SPTDGPQ(gym.make(PITCH), seed=0).learn(200, log_dir=tmp_path)
    assert not (tmp_path / CHECKPOINT_FILE).exists()


@pytest.mark.parametrize("every", [0, -5, 2.5, True, "10"])
def test_bad_checkpoint_every(tmp_path: Path, every: Any) -> None:
    with pytest.raises(ConfigError, match=r"^checkpoint_every"):
        SPTDGPQ(gym.make(PITCH), seed=0).learn(
            10, checkpoint_every=every, checkpoint_path=tmp_path / "c.zip"
        )


def test_checkpoint_path_rules(tmp_path: Path) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0)
    with pytest.raises(ConfigError, match=r"^checkpoint_path"):
        agent.learn(10, checkpoint_every=5)
    with pytest.raises(ConfigError, match=r"^checkpoint_path"):
        agent.learn(10, checkpoint_path=tmp_path / "c.zip")


def test_load_checkpoint_rejects_a_plain_model(tmp_path: Path) -> None:
    path = SPTDGPQ(gym.make(PITCH), seed=0).learn(50).save(tmp_path / "m.zip")
    with pytest.raises(SaveFileError, match="not a checkpoint"):
        SPTDGPQ.load_checkpoint(path)


def test_load_checkpoint_rejects_another_env(tmp_path: Path) -> None:
    ck = tmp_path / "ck.zip"
    SPTDGPQ(gym.make(PITCH), seed=0).learn(200, checkpoint_every=50, checkpoint_path=ck)
    with pytest.raises(SaveFileError, match=r"^env"):
        SPTDGPQ.load_checkpoint(ck, env=gym.make(PITCH, horizon=40))


def _rewrite_meta(src: Path, dst: Path, edit: Any) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            data = zin.read(item)
            if item == "metadata.json":
                meta = json.loads(data)
                edit(meta)
                data = json.dumps(meta).encode()
            zout.writestr(item, data)


@pytest.mark.parametrize(
    "edit",
    [
        lambda m: m["checkpoint"].update(env_rng_state={"bit_generator": "Nope"}),
        lambda m: m["checkpoint"].update(env_rng_state="garbage"),
        lambda m: m["checkpoint"].pop("env_rng_state"),
        lambda m: m["checkpoint"].update(target_timesteps=-3),
        lambda m: m["checkpoint"].update(checkpoint_every="x"),
        lambda m: m["checkpoint"]["env_rng_state"].update(state={"state": "x", "inc": 1}),
        lambda m: m.update(checkpoint=[1, 2]),
    ],
)
def test_corrupt_checkpoint_state(tmp_path: Path, edit: Any) -> None:
    ck = tmp_path / "ck.zip"
    SPTDGPQ(gym.make(PITCH), seed=0).learn(200, checkpoint_every=50, checkpoint_path=ck)
    bad = tmp_path / "bad.zip"
    _rewrite_meta(ck, bad, edit)
    with pytest.raises(SaveFileError):
        SPTDGPQ.load_checkpoint(bad)


@pytest.mark.parametrize("cut", [0, 10, 200, -30])
def test_truncated_checkpoint(tmp_path: Path, cut: int) -> None:
    ck = tmp_path / "ck.zip"
    SPTDGPQ(gym.make(PITCH), seed=0).learn(200, checkpoint_every=50, checkpoint_path=ck)
    data = ck.read_bytes()
    bad = tmp_path / "bad.zip"
    bad.write_bytes(data[:cut])
    with pytest.raises(SaveFileError):
        SPTDGPQ.load_checkpoint(bad)


def test_crash_while_checkpointing_keeps_the_previous_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ck = tmp_path / "ck.zip"
    agent = SPTDGPQ(gym.make(PITCH), seed=0)
    agent.learn(200, checkpoint_every=50, checkpoint_path=ck)
    before = ck.read_bytes()

    def boom(src: Any, dst: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        agent.learn(200, reset_num_timesteps=False, checkpoint_every=50, checkpoint_path=ck)
    monkeypatch.undo()
    assert ck.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["ck.zip"]  # no temporary left behind
    SPTDGPQ.load_checkpoint(ck)


def test_progress_csv_appends_when_continuing(tmp_path: Path) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(250, log_dir=tmp_path, log_interval=100)
    agent.learn(250, log_dir=tmp_path, log_interval=100, reset_num_timesteps=False)
    rows = list(csv.DictReader((tmp_path / "progress.csv").read_text().splitlines()))
    assert [int(r["time/timesteps"]) for r in rows] == [100, 200, 250, 300, 400, 500]


# --------------------------------------------------------------------------- CLI


def run(*args: str) -> Result:
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def ok(res: Result) -> Result:
    assert res.exit_code == 0, res.output
    return res


def model_arrays(path: Path) -> dict[str, np.ndarray]:
    agent = SPTDGPQ.load(path)
    out = {f"table/{k}": v for k, v in agent.table.state_dict().items()}
    out.update({f"lower/{k}": v for k, v in agent.lower.state_dict().items()})
    for i, g in enumerate(agent.gps):
        out.update({f"gp{i}/{k}": v for k, v in g.state_dict().items()})
    return {k: np.asarray(v) for k, v in out.items()}


def assert_same_run(a: Path, b: Path, episodes: int = 20) -> None:
    ma, mb = model_arrays(a / "model.zip"), model_arrays(b / "model.zip")
    assert set(ma) == set(mb)
    for key in ma:
        assert ma[key].dtype == mb[key].dtype, key
        np.testing.assert_array_equal(ma[key], mb[key], err_msg=key)
    assert_same_agent(SPTDGPQ.load(a / "model.zip"), SPTDGPQ.load(b / "model.zip"))
    sa = json.loads((a / "train_stats.json").read_text())
    sb = json.loads((b / "train_stats.json").read_text())
    assert {k: v for k, v in sa.items() if k not in _WALL_KEYS} == {
        k: v for k, v in sb.items() if k not in _WALL_KEYS
    }
    ra = list(csv.DictReader((a / "progress.csv").read_text().splitlines()))
    rb = list(csv.DictReader((b / "progress.csv").read_text().splitlines()))
    assert [{k: v for k, v in r.items() if k not in _WALL_KEYS} for r in ra] == [
        {k: v for k, v in r.items() if k not in _WALL_KEYS} for r in rb
    ]
    for d in (a, b):
        ok(run("evaluate", str(d), "--episodes", str(episodes)))
    assert (a / "eval" / "episodes.csv").read_bytes() == (b / "eval" / "episodes.csv").read_bytes()
    ea = json.loads((a / "eval" / "metrics.json").read_text())
    eb = json.loads((b / "eval" / "metrics.json").read_text())
    ea.pop("model")
    eb.pop("model")
    assert ea == eb


def test_sigkill_at_a_random_point_then_resume_equals_uninterrupted(tmp_path: Path) -> None:
    """The issue's contract, end to end through the CLI in a real process."""
    seed = int.from_bytes(os.urandom(4), "little")
    delay = float(np.random.default_rng(seed).uniform(0.0, 0.8))
    killed = tmp_path / "killed"
    args = ["train", "--algo", "spt-dgpq", "--env", MOTOR, "--steps", "30000", "--seed", "3"]
    args += ["--log-interval", "500"]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "spt_dgpq.cli",
            *args,
            "--checkpoint-every",
            "500",
            "--out",
            str(killed),
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60
        while not (killed / CHECKPOINT_FILE).exists():
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "no checkpoint after 60 s"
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
    was_killed = proc.returncode == -signal.SIGKILL
    at = SPTDGPQ.load_checkpoint(killed / CHECKPOINT_FILE).num_timesteps
    note = f"(seed {seed}, delay {delay:.3f} s, checkpoint at step {at}, killed={was_killed})"
    assert was_killed, f"the run finished before the kill {note}"
    assert not (killed / "model.zip").exists(), note
    res = ok(run("train", "--resume", str(killed)))
    assert f"from the checkpoint at step {at} of 30000" in res.output, note
    ref = tmp_path / "ref"
    ok(run(*args, "--out", str(ref)))
    assert_same_run(killed, ref)


def test_resume_before_the_first_checkpoint_restarts(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    args = ["train", "--algo", "spt-dgpq", "--env", PITCH, "--steps", "400", "--seed", "2"]
    args += ["--log-interval", "100"]
    ok(run(*args, "--out", str(a), "--checkpoint-every", "100"))
    for name in ("model.zip", "checkpoint.zip", "train_stats.json"):
        (a / name).unlink()  # as if killed before the first checkpoint
    res = ok(run("train", "--resume", str(a)))
    assert "no checkpoint" in res.output
    ok(run(*args, "--out", str(b)))
    assert_same_run(a, b)


def test_resume_a_complete_run_does_nothing(tmp_path: Path) -> None:
    a = tmp_path / "a"
    ok(run("train", "--env", PITCH, "--steps", "300", "--out", str(a), "--checkpoint-every", "100"))
    before = (a / "model.zip").read_bytes()
    res = ok(run("train", "--resume", str(a)))
    assert "nothing to do" in res.output
    assert (a / "model.zip").read_bytes() == before


def test_resume_with_more_steps_equals_a_longer_run(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    base = ["train", "--algo", "spt-dgpq", "--env", PITCH, "--seed", "6", "--log-interval", "100"]
    ok(run(*base, "--steps", "300", "--out", str(a), "--checkpoint-every", "100"))
    ok(run("train", "--resume", str(a), "--steps", "600"))
    assert json.loads((a / "config.json").read_text())["steps"] == 600
    ok(run(*base, "--steps", "600", "--out", str(b)))
    assert_same_run(a, b)


@pytest.mark.parametrize(
    ("extra", "flag"),
    [
        (["--seed", "3"], "--seed"),
        (["--env", PITCH], "--env"),
        (["--set", "gamma=0.9"], "--set"),
        (["--reward", "phi"], "--reward"),
        (["--out", "x"], "--out"),
        (["--env-kwargs", "{}"], "--env-kwargs"),
        (["--log-interval", "5"], "--log-interval"),
    ],
)
def test_resume_rejects_settings_fixed_by_the_run(
    tmp_path: Path, extra: list[str], flag: str
) -> None:
    res = CliRunner().invoke(main, ["train", "--resume", str(tmp_path), *extra])
    assert res.exit_code == 2
    assert f"error: {flag}: cannot be combined with --resume" in res.output


def test_resume_errors(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["train", "--resume", str(tmp_path / "missing")])
    assert res.exit_code == 2 and "RUN_DIR" in res.output
    (tmp_path / "config.json").write_text(json.dumps({"env_id": 3}))
    res = CliRunner().invoke(main, ["train", "--resume", str(tmp_path)])
    assert res.exit_code == 2 and "config.json lacks" in res.output
    a = tmp_path / "a"
    ok(run("train", "--env", PITCH, "--steps", "300", "--out", str(a), "--checkpoint-every", "50"))
    (a / "model.zip").unlink()
    res = CliRunner().invoke(main, ["train", "--resume", str(a), "--steps", "60"])
    assert res.exit_code == 2 and "--steps: the checkpoint is at step" in res.output
    (a / CHECKPOINT_FILE).write_bytes(b"not a zip")
    res = CliRunner().invoke(main, ["train", "--resume", str(a)])
    assert res.exit_code == 2 and "not a zip file or truncated" in res.output


def test_fresh_train_removes_stale_checkpoint(tmp_path: Path) -> None:
    a = tmp_path / "a"
    ok(run("train", "--env", PITCH, "--steps", "300", "--out", str(a), "--checkpoint-every", "50"))
    res = run("train", "--env", PITCH, "--steps", "100", "--out", str(a))
    assert res.exit_code == 2 and "--overwrite" in res.output  # another run: not replaced
    ok(run("train", "--env", PITCH, "--steps", "100", "--out", str(a), "--overwrite"))
    assert not (a / CHECKPOINT_FILE).exists()
    assert json.loads((a / "config.json").read_text())["checkpoint_every"] is None
