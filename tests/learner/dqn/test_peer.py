"""The DQN peer (:mod:`spt_dgpq.learner.dqn.peer`); the training tests need the ``[peers]``
extra."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq.envs  # noqa: F401  (registers the benchmarks)
from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.envs import BENCHMARK_IDS
from spt_dgpq.learner.dqn import peer as peers

MOTOR, PITCH, PENDULUM = BENCHMARK_IDS


def test_importing_the_learner_does_not_import_the_extra() -> None:
    """torch and SB3 stay out of ``import spt_dgpq.learner`` and of the peer module itself."""
    code = (
        "import sys, spt_dgpq.learner, spt_dgpq.learner.dqn.peer; "
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_missing_extra_is_a_one_line_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(peers.importlib.util, "find_spec", lambda name: None)
    assert not peers.peers_available()
    with pytest.raises(ConfigError) as info:
        peers.check_peers()
    assert str(info.value) == (
        "dqn: needs stable-baselines3 and torch; pip install 'spt-dgpq[peers]'"
    )
    with pytest.raises(ConfigError, match=r"^dqn: needs"):
        peers.train_dqn(gym.make(PITCH), 10, seed=0)


def test_hyperparameters_are_capped_by_the_budget() -> None:
    hp = peers.resolve_dqn_hyperparams(40_000)
    assert hp["learning_starts"] == 1000 and hp["buffer_size"] == 40_000
    assert hp["gamma"] == 0.95 and hp["net_arch"] == [64, 64]
    small = peers.resolve_dqn_hyperparams(200)
    assert small["learning_starts"] == 50 and small["buffer_size"] == 200
    assert peers.resolve_dqn_hyperparams(200, {"batch_size": 8})["batch_size"] == 8
    with pytest.raises(ConfigError, match=r"^dqn: unknown hyperparameters"):
        peers.resolve_dqn_hyperparams(200, {"lr": 1.0})


def _train(steps: int, seed: int, **kw: Any) -> peers.DQNPeer:
    return peers.train_dqn(gym.make(PITCH), steps, seed=seed, **kw)


def test_dqn_smoke_train_evaluate_save(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torch")
    from stable_baselines3 import DQN

    seen: list[int] = []
    peer = _train(
        240,
        seed=0,
        log_dir=tmp_path,
        on_checkpoint=lambda step, policy: seen.append(step),
        checkpoint_every=80,
    )
    assert seen == [0, 80, 160, 240]
    assert peer.train_time_s > 0
    assert (tmp_path / "progress.csv").is_file()
    env = gym.make(PITCH)
    res = evaluate(peer.policy, env, n_episodes=5, seed=1_000_000)
    assert res.n_episodes == 5 and 0.0 <= res.success_rate <= 1.0
    # the policy sees the learner's features, on raw observations and batches
    obs, _ = env.reset(seed=3)
    a, _ = peer.policy.predict(obs)
    assert 0 <= int(a) < 3
    batch, _ = peer.policy.predict(np.stack([obs, obs]))
    assert np.asarray(batch).shape == (2,)
    path = peer.save(tmp_path / "model.zip")
    assert path.is_file() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    loaded = DQN.load(path, device="cpu")
    f = peer.policy.features(obs)
    assert int(loaded.predict(f, deterministic=True)[0]) == int(a)
    # the SPT reward is divided by r_max for training
    r_max = gym.make(PITCH).unwrapped.reward_fn.r_max  # type: ignore[attr-defined]
    assert peer.reward_scale == pytest.approx(r_max)


def test_dqn_is_deterministic_for_a_seed_and_writes_no_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torch")
    import tempfile

    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # SB3's default logger folder
    starts = np.array([[-0.9, 0.0, 0.0], [0.9, 0.0, 0.0], [-0.6, 0.0, 0.0]])
    outcomes = []
    for _ in range(2):
        peer = _train(200, seed=5)
        res = evaluate(peer.policy, gym.make(PITCH), starts=starts, seed=1)
        outcomes.append([(r.outcome, r.reach_time, r.steps) for r in res.records])
    assert outcomes[0] == outcomes[1]
    # without a log_dir nothing is written (SB3 alone would make an SB3-<time> folder)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")]


def test_dqn_through_the_reproduction_pipeline(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torch")
    from spt_dgpq.studies.reproduce import ReproduceConfig, make_run_specs, run_one

    cfg = ReproduceConfig(
        benchmarks=("pendulum",),
        methods=("dqn",),
        seeds=1,
        steps=150,
        eval_episodes=4,
        curve_points=3,
        curve_episodes=2,
        trajectory_starts=2,
    )
    (spec,) = make_run_specs(cfg, tmp_path, ("dqn",))
    assert spec.learner_config["learning_starts"] == 37
    metrics = run_one(spec)
    d = Path(spec.run_dir)
    assert {"model.zip", "metrics.json", "episodes.csv", "progress.csv", "curve.csv"} <= {
        p.name for p in d.iterdir()
    }
    assert metrics["method"] == "dqn" and metrics["stable_rate"] is not None
    assert [p["step"] for p in metrics["curve"]] == [0, 50, 100, 150]
    cfg_json = json.loads((d / "config.json").read_text())
    assert cfg_json["learner"]["name"] == "stable_baselines3.DQN"
    assert cfg_json["learner"]["hyperparams"]["gamma"] == 0.95
