"""Sharp edges a user hits (issue 12, item 5): gamma vs r_max, episode limits, warm starts.

* the learner's ``gamma`` must be the one the SPT reward derived ``r_max`` with: left unset it
  follows the reward's, an explicit different value is a one-line ``ConfigError``;
* ``gymnasium.make(id, max_episode_steps=N)`` with ``N != T`` is refused (see also
  ``test_taskfile.py``);
* ``SPTDGPQ.load(path).learn(n, reset_num_timesteps=False)`` continues from the saved model
  (warm start): counters continue, the optimistic table only tightens from the saved one, the
  log is appended. A model file does not hold the environment's generator, so the continued
  run starts a fresh episode from the agent's seed and is not the uninterrupted run; a
  checkpoint loaded with ``load_checkpoint`` continues it exactly.
"""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from spt_dgpq import ConfigError
from spt_dgpq.envs import load_task
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.pipeline.config import ExperimentConfig

PITCH = "spt_dgpq/AircraftPitch-v0"
MOTOR = "spt_dgpq/DCMotor-v0"


# --------------------------------------------------------------------------- gamma


def test_explicit_gamma_that_differs_from_the_rewards_is_an_error() -> None:
    with pytest.raises(ConfigError) as info:
        SPTDGPQ(gym.make(PITCH), gamma=0.9)
    msg = str(info.value)
    assert msg.startswith("gamma: 0.9 differs from gamma = 0.95 of the env's SPT reward")
    assert "\n" not in msg and "reward_kwargs={'gamma': 0.9}" in msg


def test_unset_gamma_follows_the_reward() -> None:
    agent = SPTDGPQ(gym.make(PITCH, reward_kwargs={"gamma": 0.9}))
    assert agent.config.gamma == 0.9
    assert SPTDGPQ(gym.make(PITCH, reward_kwargs={"gamma": 0.9}), gamma=0.9).config.gamma == 0.9
    # an explicit r_max does not depend on gamma: any learner gamma
    env = gym.make(PITCH, reward_kwargs={"r_max": 50.0})
    assert SPTDGPQ(env, gamma=0.8).config.gamma == 0.8
    # other rewards have no r_max
    assert SPTDGPQ(gym.make(PITCH, reward="phi"), gamma=0.8).config.gamma == 0.8


def test_pipeline_and_task_files_tie_gamma(tmp_path: Path) -> None:
    dgpq = {"env_id": PITCH, "algo": "spt-dgpq"}  # the learner whose gamma is a setting
    env, agent = ExperimentConfig(**dgpq, learner={"gamma": 0.9}, steps=1).build()
    assert agent.config.gamma == 0.9 and env.unwrapped.reward_fn.gamma == 0.9
    mismatch = ExperimentConfig(
        **dgpq, learner={"gamma": 0.9}, env_kwargs={"reward_kwargs": {"gamma": 0.8}}
    )
    with pytest.raises(ConfigError, match=r"^learner\.gamma: 0\.9 differs"):
        mismatch.validate()
    text = (Path(__file__).parents[2] / "examples" / "tasks" / "aircraft_pitch.toml").read_text()
    task = tmp_path / "pitch.toml"
    task.write_text(text.replace("radius = 0.1\n", "radius = 0.1\n\n[reward]\ngamma = 0.9\n"))
    agent = SPTDGPQ(load_task(task).make_env())
    assert agent.config.gamma == 0.9


# --------------------------------------------------------------------------- warm start


def _q(agent: SPTDGPQ, n: int = 64) -> np.ndarray:
    inner = agent.env.unwrapped
    rng = np.random.default_rng(7)
    states = inner.task.sample_initial(rng, n)  # type: ignore[attr-defined]
    obs = np.concatenate([states, -np.asarray(inner.task.target_distance(states))[:, None]], 1)  # type: ignore[attr-defined]
    out: np.ndarray = agent.q_values(obs)
    return out


def test_load_then_learn_continues_a_saved_model(tmp_path: Path) -> None:
    first = SPTDGPQ(gym.make(PITCH), seed=3).learn(600, log_dir=tmp_path, log_interval=200)
    path = first.save(tmp_path / "model.zip")
    q_saved = _q(first)
    loaded = SPTDGPQ.load(path)  # env re-made from the registered id
    np.testing.assert_array_equal(_q(loaded), q_saved)
    assert loaded.num_timesteps == 600 and loaded.stats.episodes == first.stats.episodes
    loaded.learn(400, reset_num_timesteps=False, log_dir=tmp_path, log_interval=200)
    assert loaded.num_timesteps == 1000 and loaded.stats.timesteps == 1000
    assert loaded.stats.episodes > first.stats.episodes
    assert loaded.table.size >= first.table.size
    assert np.all(_q(loaded) <= q_saved + 1e-12)  # the optimistic table only tightens
    rows = list(csv.DictReader((tmp_path / "progress.csv").read_text().splitlines()))
    steps = [int(r["time/timesteps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == 1000 and 600 in steps  # appended
    # deterministic: the same warm start twice gives the same learner
    again = SPTDGPQ.load(path).learn(400, reset_num_timesteps=False)
    np.testing.assert_array_equal(_q(again), _q(loaded))
    # reset_num_timesteps=True (the default) restarts the counter but keeps what was learned
    fresh_count = SPTDGPQ.load(path).learn(100)
    assert fresh_count.num_timesteps == 100 and np.all(_q(fresh_count) <= q_saved + 1e-12)


def test_warm_start_from_a_checkpoint_equals_the_uninterrupted_run(tmp_path: Path) -> None:
    whole = SPTDGPQ(gym.make(MOTOR, horizon=20), seed=1).learn(800)
    part = SPTDGPQ(gym.make(MOTOR, horizon=20), seed=1)
    ckpt = tmp_path / "ckpt.zip"
    part.learn(800, checkpoint_every=300, checkpoint_path=ckpt)
    resumed = SPTDGPQ.load_checkpoint(ckpt)
    assert 300 <= resumed.num_timesteps < 800
    resumed.learn(resumed.target_timesteps - resumed.num_timesteps, reset_num_timesteps=False)  # type: ignore[operator]
    assert resumed.num_timesteps == 800
    for a, b in ((whole.table, resumed.table), (whole.lower, resumed.lower)):
        sa, sb = a.state_dict(), b.state_dict()
        for key, va in sa.items():
            if isinstance(va, np.ndarray):
                np.testing.assert_array_equal(va, sb[key], err_msg=key)
    np.testing.assert_array_equal(_q(whole), _q(resumed))
    # the same file through load() is a warm start, not the uninterrupted run (documented)
    warm = SPTDGPQ.load(ckpt)
    warm.learn(800 - warm.num_timesteps, reset_num_timesteps=False)
    assert warm.num_timesteps == 800
