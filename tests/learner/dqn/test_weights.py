"""Tests for :mod:`spt_dgpq.learner.dqn.weights`: the DQN policy as plain arrays."""

from __future__ import annotations

import io
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from spt_dgpq import SaveFileError
from spt_dgpq.learner.dqn.peer import peers_available, train_dqn
from spt_dgpq.learner.dqn.weights import QNET_FORMAT, QNetWeights


def _tiny() -> QNetWeights:
    rng = np.random.default_rng(0)
    layers = [
        (rng.normal(size=(8, 2)).astype(np.float32), rng.normal(size=8).astype(np.float32)),
        (rng.normal(size=(3, 8)).astype(np.float32), rng.normal(size=3).astype(np.float32)),
    ]
    return QNetWeights(layers, [0.5, 2.0], [1.0, -1.0])


def test_predict_is_the_argmax_of_the_mlp() -> None:
    w = _tiny()
    x = np.array([0.3, -0.7])
    f = ((x - w.obs_offset) * w.obs_scale).astype(np.float32)
    (w0, b0), (w1, b1) = w.layers
    q = w1 @ np.maximum(w0 @ f + b0, 0) + b1
    assert w.predict(x)[0] == int(np.argmax(q))
    assert w.predict(np.stack([x, x]))[0].tolist() == [int(np.argmax(q))] * 2


def test_save_load_round_trip(tmp_path: Path) -> None:
    w = _tiny()
    back = QNetWeights.load(w.save(tmp_path / "q.npz"))
    obs = np.random.default_rng(1).normal(size=(50, 2))
    assert np.array_equal(back.predict(obs)[0], w.predict(obs)[0])


def _write(path: Path, **arrays: object) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    path.write_bytes(buf.getvalue())
    return path


@pytest.mark.parametrize(
    ("arrays", "needle"),
    [
        ({"format": np.array("other")}, "not a DQN weights file"),
        ({"format": np.array(QNET_FORMAT), "obs_scale": np.ones(2)}, "obs_offset"),
        (
            {
                "format": np.array(QNET_FORMAT),
                "obs_scale": np.ones(2),
                "obs_offset": np.zeros(2),
                "w0": np.ones((3, 5), np.float32),
                "b0": np.ones(3, np.float32),
            },
            "layer 0: inconsistent",
        ),
        (
            {"format": np.array(QNET_FORMAT), "obs_scale": np.ones(2), "obs_offset": np.zeros(2)},
            "no layers",
        ),
        ({"format": np.array([{"a": 1}], dtype=object)}, "not a DQN weights file"),
    ],
)
def test_bad_files_are_one_line_and_never_unpickled(
    tmp_path: Path, arrays: dict[str, object], needle: str
) -> None:
    with pytest.raises(SaveFileError, match=needle):
        QNetWeights.load(_write(tmp_path / "q.npz", **arrays))


def test_a_link_is_never_followed(tmp_path: Path) -> None:
    real = _tiny().save(tmp_path / "real.npz")
    (tmp_path / "link.npz").symlink_to(real)
    with pytest.raises(Exception, match=r"symbolic link"):
        QNetWeights.load(tmp_path / "link.npz")


@pytest.mark.skipif(not peers_available(), reason="needs the [peers] extra")
def test_the_arrays_act_as_the_sb3_model() -> None:
    env = gym.make("spt_dgpq/DCMotor-v0")
    peer = train_dqn(env, 1200, 0)
    p = peer.policy
    w = QNetWeights.from_model(p.model, p.obs_scale, p.obs_offset)
    obs = np.random.default_rng(0).uniform(-3, 3, size=(500, env.observation_space.shape[0]))
    sb3 = np.array([int(np.asarray(p.predict(o)[0])) for o in obs])
    assert np.array_equal(w.predict(obs)[0], sb3)
