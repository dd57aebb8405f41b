"""``spt_dgpq.load``: every file the package saves, whichever learner wrote it; nothing else."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq
from spt_dgpq import SPTDGPQ, ConfigError, SaveFileError, SPTCPace
from spt_dgpq.learner import load_learner, saved_learner
from spt_dgpq.learner.dqn.weights import QNetWeights
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.experiment import run_experiment

MOTOR = "spt_dgpq/DCMotor-v0"
ACCEPTED = "pass a learner's model.zip or checkpoint.zip, a run directory or a DQN run's q_net.npz"

#: (learner settings, class) of the package's learners: SPT-CPACE, SPT-DGPQ, the paper's DGPQ
LEARNERS: dict[str, tuple[str, dict[str, Any], type]] = {
    "spt-cpace": ("spt-cpace", {}, SPTCPace),
    "spt-dgpq": ("spt-dgpq", {}, SPTDGPQ),
    "dgpq-paper": ("spt-dgpq", {"deploy": "optimistic"}, SPTDGPQ),
}


def probe(agent: Any) -> np.ndarray:
    return np.random.default_rng(1).uniform(-1.0, 1.0, size=(40, agent.obs_dim))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A finished run directory (with a checkpoint) of each learner, 300 steps."""
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for key, (algo, settings, _) in LEARNERS.items():
        cfg = ExperimentConfig(
            env_id=MOTOR, algo=algo, learner=settings, steps=300, checkpoint_every=100
        )
        run_experiment(cfg, root / key, evaluate_policy=False, command="train")
        out[key] = root / key
    return out


@pytest.mark.parametrize("key", list(LEARNERS))
def test_a_model_file_of_every_learner(tmp_path: Path, key: str) -> None:
    _, settings, cls = LEARNERS[key]
    agent = cls(gym.make(MOTOR), seed=3, **settings).learn(200)
    path = agent.save(tmp_path / "model.zip")
    back = spt_dgpq.load(path)
    assert type(back) is cls
    assert back.config == agent.config and back.num_timesteps == 200 and back.seed == 3
    np.testing.assert_array_equal(back.predict(probe(agent))[0], agent.predict(probe(agent))[0])
    assert saved_learner(path) == (spt_dgpq.learner.learner_spec(cls.algo), False)
    env = gym.make(MOTOR)
    assert spt_dgpq.load(path, env=env).env is env


@pytest.mark.parametrize("key", list(LEARNERS))
def test_a_checkpoint_is_loaded_ready_to_continue(tmp_path: Path, key: str) -> None:
    _, settings, cls = LEARNERS[key]
    ck = tmp_path / "checkpoint.zip"
    agent = cls(gym.make(MOTOR), seed=0, **settings)
    agent.learn(400, checkpoint_every=150, checkpoint_path=ck)
    back = spt_dgpq.load(ck)
    assert type(back) is cls
    assert back.target_timesteps == 400 and back.checkpoint_every == 150
    assert 150 <= back.num_timesteps < 400
    assert saved_learner(ck)[1] is True
    back.learn(back.target_timesteps - back.num_timesteps, reset_num_timesteps=False)
    np.testing.assert_array_equal(back.predict(probe(agent))[0], agent.predict(probe(agent))[0])


@pytest.mark.parametrize("key", list(LEARNERS))
def test_a_run_directory(runs: dict[str, Path], key: str) -> None:
    _, settings, cls = LEARNERS[key]
    d = runs[key]
    agent = spt_dgpq.load(d)
    assert type(agent) is cls
    assert agent.num_timesteps == 300 and agent.run_id is not None
    assert agent.run_id == json.loads((d / "config.json").read_text())["run_id"]
    for k, v in settings.items():
        assert getattr(agent.config, k) == v
    assert type(spt_dgpq.load(d / "model.zip")) is cls
    assert type(spt_dgpq.load(d / "checkpoint.zip")) is cls
    assert type(load_learner(d / "model.zip")) is cls


def test_a_run_directory_holding_another_runs_model(runs: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(runs["spt-dgpq"], d)
    shutil.copy(runs["dgpq-paper"] / "model.zip", d / "model.zip")  # another run's model
    with pytest.raises(ConfigError):
        spt_dgpq.load(d)


def test_an_unfinished_run_directory_names_the_fix(runs: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    d = tmp_path / "killed"
    shutil.copytree(runs["spt-cpace"], d)
    (d / "model.zip").unlink()
    with pytest.raises(ConfigError, match=r"^path: no model\.zip in .*--resume .*checkpoint\.zip$"):
        spt_dgpq.load(d)


def test_a_dqn_run_and_its_q_net(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    cfg = ExperimentConfig(env_id=MOTOR, algo="dqn", steps=300)
    run_experiment(cfg, tmp_path / "dqn", evaluate_policy=False, command="train")
    weights = spt_dgpq.load(tmp_path / "dqn")
    assert isinstance(weights, QNetWeights)
    again = spt_dgpq.load(tmp_path / "dqn" / "q_net.npz")
    obs = np.random.default_rng(0).uniform(-1.0, 1.0, size=(20, weights.obs_scale.shape[0]))
    np.testing.assert_array_equal(weights.predict(obs)[0], again.predict(obs)[0])
    sb3_model = tmp_path / "dqn" / "model.zip"
    if sb3_model.exists():  # SB3's own (pickled) model is never loaded
        with pytest.raises(ConfigError, match=r"^path: .* is a Stable-Baselines3 model"):
            spt_dgpq.load(sb3_model)
    with pytest.raises(ConfigError, match=r"^env: only for a learner's model\.zip"):
        spt_dgpq.load(tmp_path / "dqn", env=gym.make(MOTOR))


def test_a_q_net_file_without_a_run(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    layers = [
        (rng.standard_normal((8, 2)).astype(np.float32), np.zeros(8, np.float32)),
        (rng.standard_normal((3, 8)).astype(np.float32), np.zeros(3, np.float32)),
    ]
    path = QNetWeights(layers, [1.0, 1.0], [0.0, 0.0]).save(tmp_path / "q_net.npz")
    back = spt_dgpq.load(path)
    assert isinstance(back, QNetWeights)
    assert back.predict(np.zeros(2))[0] == QNetWeights.load(path).predict(np.zeros(2))[0]


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def test_what_is_not_ours_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    np.save(tmp_path / "a.npy", np.zeros(3))
    buf = io.BytesIO()
    np.savez(buf, x=np.zeros(2))
    (tmp_path / "plain.npz").write_bytes(buf.getvalue())
    cases = {
        tmp_path / "missing.zip": r"nothing at",
        tmp_path / "notes.txt": r"is not a file spt_dgpq\.load reads",
        tmp_path / "a.npy": r"is not a file spt_dgpq\.load reads",
        tmp_path / "plain.npz": r"is not a file spt_dgpq\.load reads",
        _zip(tmp_path / "other.zip", {"x.txt": b"1"}): r"is not a file spt_dgpq\.load reads",
        _zip(tmp_path / "sb3.zip", {"data": b"{}", "policy.pth": b""}): r"Stable-Baselines3",
        tmp_path: r"is a directory without config\.json",
    }
    for path, needle in cases.items():
        with pytest.raises(ConfigError, match=rf"^path: .*{needle}") as e:
            spt_dgpq.load(path)
        text = str(e.value)
        assert "\n" not in text and str(path) in text
        if needle != r"Stable-Baselines3":
            assert text.endswith(ACCEPTED)
    for bad in (None, 5, ""):
        with pytest.raises(ConfigError, match=r"^path: must be a file or directory name"):
            spt_dgpq.load(bad)  # type: ignore[arg-type]


def test_a_corrupt_or_foreign_agent_file(tmp_path: Path) -> None:
    meta = {"format": "spt-cpace-agent", "format_version": 1, "class": "NoSuchLearner"}
    foreign = _zip(
        tmp_path / "foreign.zip", {"metadata.json": json.dumps(meta).encode(), "arrays.npz": b""}
    )
    with pytest.raises(SaveFileError, match=r"written by class 'NoSuchLearner', which no"):
        spt_dgpq.load(foreign)
    broken = _zip(tmp_path / "broken.zip", {"metadata.json": b"{not json", "arrays.npz": b""})
    with pytest.raises(SaveFileError, match=r"unreadable agent file"):
        spt_dgpq.load(broken)
    agent = SPTCPace(gym.make(MOTOR), seed=0).learn(100)
    good = agent.save(tmp_path / "good.zip")
    with zipfile.ZipFile(good) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    members["arrays.npz"] = b"garbage"
    with pytest.raises(SaveFileError, match=r"arrays\.npz is corrupt"):
        spt_dgpq.load(_zip(tmp_path / "bad_arrays.zip", members))


def test_load_is_exported() -> None:
    assert "load" in spt_dgpq.__all__ and callable(spt_dgpq.load)
