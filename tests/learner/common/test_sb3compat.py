"""Stable-Baselines3 habits of the learners: SB3 callbacks in ``learn``, ``get_env``, loggers.

SB3 is optional: the tests that build its objects skip without it; the refusal without it is
simulated by hiding its modules.
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq
from spt_dgpq import SPTDGPQ, ConfigError, SPTCPace
from spt_dgpq.learner import RecordLogger
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.learner.common.sb3compat import (
    FunctionHooks,
    SB3Hooks,
    callback_hooks,
)

MOTOR = "spt_dgpq/DCMotor-v0"
PEERS = r"pip install 'spt-dgpq\[peers\]'"

#: The learners of the package: SPT-CPACE, SPT-DGPQ and the paper's DGPQ (its output policy).
MAKERS: dict[str, Callable[[], BaseLearner]] = {
    "spt-cpace": lambda: SPTCPace(gym.make(MOTOR), seed=0),
    "spt-dgpq": lambda: SPTDGPQ(gym.make(MOTOR), seed=0),
    "dgpq-paper": lambda: SPTDGPQ(gym.make(MOTOR), seed=0, deploy="optimistic"),
}


@pytest.fixture
def sb3() -> Any:
    """``stable_baselines3.common`` (the test is skipped without the [peers] extra)."""
    pytest.importorskip("stable_baselines3")
    import stable_baselines3.common.callbacks
    import stable_baselines3.common.logger
    import stable_baselines3.common.vec_env

    return stable_baselines3.common


@pytest.fixture
def no_sb3(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Make every ``import stable_baselines3...`` fail, as if the extra were not installed."""
    for name in list(sys.modules):
        if name == "stable_baselines3" or name.startswith("stable_baselines3."):
            monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    yield


def probe_obs(agent: BaseLearner) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1.0, 1.0, size=(50, agent.obs_dim))


def csv_rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines()))


# --------------------------------------------------------------------------- callbacks


@pytest.mark.parametrize("name", list(MAKERS))
def test_checkpoint_callback_writes_loadable_checkpoints(
    sb3: Any, tmp_path: Path, name: str
) -> None:
    agent = MAKERS[name]()
    cb = sb3.callbacks.CheckpointCallback(save_freq=100, save_path=str(tmp_path / "ck"))
    agent.learn(300, callback=cb)
    files = sorted(p.name for p in (tmp_path / "ck").iterdir())
    assert files == [f"rl_model_{n}_steps.zip" for n in (100, 200, 300)]
    for n in (100, 200, 300):
        path = tmp_path / "ck" / f"rl_model_{n}_steps.zip"
        back = type(agent).load(path)
        assert back.num_timesteps == n
        assert back.config == agent.config
        assert type(spt_dgpq.load(path)) is type(agent)
    last = spt_dgpq.load(tmp_path / "ck" / "rl_model_300_steps.zip")
    obs = probe_obs(agent)
    np.testing.assert_array_equal(last.predict(obs)[0], agent.predict(obs)[0])


@pytest.mark.parametrize("name", ["spt-cpace", "spt-dgpq"])
def test_eval_callback_writes_best_model_and_evaluations(
    sb3: Any, tmp_path: Path, name: str
) -> None:
    agent = MAKERS[name]()
    ev = sb3.callbacks.EvalCallback(
        gym.make(MOTOR),
        n_eval_episodes=2,
        eval_freq=100,
        best_model_save_path=str(tmp_path / "best"),
        log_path=str(tmp_path / "eval"),
        warn=False,
        verbose=0,
    )
    agent.learn(300, callback=ev)
    assert type(spt_dgpq.load(tmp_path / "best" / "best_model.zip")) is type(agent)
    with np.load(tmp_path / "eval" / "evaluations.npz") as z:
        assert z["timesteps"].tolist() == [100, 200, 300]
        assert z["results"].shape == (3, 2) and z["ep_lengths"].shape == (3, 2)
        assert z["successes"].shape == (3, 2)  # the env's info["is_success"]
    assert np.isfinite(ev.best_mean_reward)
    # without set_logger its records went to the default logger
    assert isinstance(agent.logger, RecordLogger)
    assert agent.logger.last_step == 300
    assert {"eval/mean_reward", "eval/mean_ep_length"} <= set(agent.logger.last_dump)


def test_observing_callbacks_do_not_change_training(sb3: Any, tmp_path: Path) -> None:
    for name in ("spt-cpace", "spt-dgpq"):
        plain, watched = MAKERS[name](), MAKERS[name]()
        plain.learn(400)
        cbs = [
            sb3.callbacks.CheckpointCallback(150, str(tmp_path / name)),
            sb3.callbacks.EvalCallback(
                gym.make(MOTOR), n_eval_episodes=2, eval_freq=120, warn=False, verbose=0
            ),
        ]
        watched.learn(400, callback=cbs)
        obs = probe_obs(plain)
        np.testing.assert_array_equal(plain.predict(obs)[0], watched.predict(obs)[0])
        assert plain.stats.episodes == watched.stats.episodes


def test_callback_list_and_a_list_mixing_functions(sb3: Any, tmp_path: Path) -> None:
    calls: list[int] = []
    ck = sb3.callbacks.CheckpointCallback(100, str(tmp_path / "a"))
    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    agent.learn(200, callback=sb3.callbacks.CallbackList([ck]))
    assert len(list((tmp_path / "a").iterdir())) == 2
    ck2 = sb3.callbacks.CheckpointCallback(100, str(tmp_path / "b"))
    agent.learn(200, callback=[lambda a: calls.append(a.num_timesteps), ck2])
    assert calls == list(range(1, 201))
    assert len(list((tmp_path / "b").iterdir())) == 2
    hooks = callback_hooks([lambda a: None, ck2])
    assert isinstance(hooks, SB3Hooks)
    assert isinstance(hooks.callback, sb3.callbacks.CallbackList)


def test_a_plain_function_in_a_list_returning_false_stops(sb3: Any, tmp_path: Path) -> None:
    counter = sb3.callbacks.CheckpointCallback(10_000, str(tmp_path / "never-written"))
    agent = SPTCPace(gym.make(MOTOR), seed=0)
    agent.learn(500, callback=[counter, lambda a: a.num_timesteps < 30])
    assert agent.num_timesteps == 30


def test_stop_training_on_max_episodes(sb3: Any) -> None:
    for name in ("spt-cpace", "spt-dgpq"):
        agent = MAKERS[name]()
        agent.learn(5000, callback=sb3.callbacks.StopTrainingOnMaxEpisodes(2))
        assert agent.stats.episodes == 2
        assert agent.num_timesteps < 5000


class Recorder:
    """Builds an SB3 ``BaseCallback`` that records its lifecycle (SB3 imported lazily)."""

    @staticmethod
    def make(sb3: Any, stop_at: int | None = None) -> Any:
        class Rec(sb3.callbacks.BaseCallback):  # type: ignore[misc]
            def __init__(self) -> None:
                super().__init__()
                self.events: list[str] = []
                self.dones = 0
                self.starts: list[int] = []
                self.last_done = False

            def _init_callback(self) -> None:
                self.events.append("init")
                assert self.training_env.num_envs == 1

            def _on_training_start(self) -> None:
                self.events.append("training_start")
                self.starts.append(int(self.locals["total_timesteps"]))

            def _on_rollout_start(self) -> None:
                self.events.append("rollout_start")

            def _on_step(self) -> bool:
                self.events.append("step")
                self.dones += int(np.sum(self.locals["dones"]))
                self.last_done = bool(self.locals["dones"][0])
                assert self.locals["new_obs"].shape == (1, self.model.obs_dim)
                assert self.num_timesteps == self.model.num_timesteps
                return stop_at is None or self.n_calls < stop_at

            def _on_rollout_end(self) -> None:
                self.events.append("rollout_end")

            def _on_training_end(self) -> None:
                self.events.append("training_end")

        return Rec()


def test_sb3_lifecycle_one_rollout_per_episode(sb3: Any) -> None:
    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    rec = Recorder.make(sb3)
    agent.learn(300, callback=rec)
    ev = rec.events
    assert ev[:3] == ["init", "training_start", "rollout_start"]
    assert ev[-1] == "training_end"
    assert ev.count("step") == rec.n_calls == 300
    assert rec.dones == agent.stats.episodes
    assert ev.count("rollout_start") == ev.count("rollout_end")
    # one rollout per episode, and the one open when learn ends
    assert ev.count("rollout_end") == agent.stats.episodes + (0 if rec.last_done else 1)
    for i, e in enumerate(ev):  # a rollout ends right after the step that ends an episode
        if e == "rollout_end":
            assert ev[i - 1] == "step"
    assert rec.starts == [300]
    assert rec.training_env.envs[0] is agent.env
    agent.learn(100, callback=rec, reset_num_timesteps=False)  # SB3: the step target
    assert rec.starts == [300, 400]


def test_custom_callback_returning_false_stops_training(sb3: Any) -> None:
    for name in ("spt-cpace", "spt-dgpq"):
        agent = MAKERS[name]()
        rec = Recorder.make(sb3, stop_at=50)
        agent.learn(1000, callback=rec)
        assert agent.num_timesteps == 50
        assert rec.events[-2:] == ["step", "training_end"]  # no rollout end once stopped


def test_a_plain_function_still_works() -> None:
    seen: list[int] = []

    def cb(agent: Any) -> bool | None:
        seen.append(agent.num_timesteps)
        return None if agent.num_timesteps < 40 else False

    agent = SPTCPace(gym.make(MOTOR), seed=0).learn(200, callback=cb)
    assert agent.num_timesteps == 40
    assert seen == list(range(1, 41))
    assert isinstance(callback_hooks(cb), FunctionHooks)
    both: list[int] = []
    SPTDGPQ(gym.make(MOTOR), seed=0).learn(
        20, callback=[lambda a: both.append(1), lambda a: both.append(2)]
    )
    assert both == [1, 2] * 20
    assert callback_hooks([]) is None


class DuckCallback:
    """Looks like an SB3 callback (``init_callback``, ``on_step``) but is none."""

    def init_callback(self, model: Any) -> None:
        pass

    def on_step(self) -> bool:
        return True


def test_without_sb3_an_sb3_callback_is_refused_in_one_line(
    sb3: Any, tmp_path: Path, no_sb3: None
) -> None:
    cb = sb3.callbacks.CheckpointCallback(100, str(tmp_path / "x"))  # made before hiding SB3
    agent = SPTCPace(gym.make(MOTOR), seed=0)
    with pytest.raises(ConfigError, match=rf"^callback: CheckpointCallback .*; {PEERS}$") as e:
        agent.learn(50, callback=cb)
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=rf"^callback: .*{PEERS}$"):
        agent.learn(50, callback=[lambda a: None, cb])
    assert agent.num_timesteps == 0 and not (tmp_path / "x").exists()
    with pytest.raises(ConfigError, match=rf"^get_env: .*{PEERS}$"):
        agent.get_env()
    agent.learn(30, callback=lambda a: None)  # plain functions need no SB3
    assert agent.num_timesteps == 30


def test_without_sb3_an_sb3_like_object_is_refused(no_sb3: None) -> None:
    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    with pytest.raises(ConfigError, match=rf"^callback: DuckCallback .*{PEERS}$"):
        agent.learn(10, callback=DuckCallback())


def test_an_sb3_like_object_that_is_no_basecallback_is_refused(sb3: Any) -> None:
    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    with pytest.raises(ConfigError, match=r"^callback: DuckCallback has on_step but is no"):
        agent.learn(10, callback=DuckCallback())


@pytest.mark.parametrize("bad", [5, "cb", [lambda a: None, 3]])
def test_a_callback_of_the_wrong_type_is_one_line(bad: Any) -> None:
    agent = SPTCPace(gym.make(MOTOR), seed=0)
    with pytest.raises(ConfigError, match=r"^callback: must be a function callback\(agent\)"):
        agent.learn(10, callback=bad)


# --------------------------------------------------------------------------- model API


def test_get_env_and_evaluate_policy(sb3: Any) -> None:
    from stable_baselines3.common.evaluation import evaluate_policy

    agent = SPTCPace(gym.make(MOTOR), seed=0).learn(300)
    vec = agent.get_env()
    assert isinstance(vec, sb3.vec_env.DummyVecEnv)
    assert vec.envs[0] is agent.env and agent.get_env() is vec
    assert agent.get_vec_normalize_env() is None
    rewards, lengths = evaluate_policy(
        agent,
        sb3.vec_env.DummyVecEnv([lambda: gym.make(MOTOR) for _ in range(2)]),
        n_eval_episodes=4,
        return_episode_rewards=True,
        warn=False,
    )
    assert len(rewards) == len(lengths) == 4


def test_predict_takes_sb3_keywords_and_batches() -> None:
    agent = SPTDGPQ(gym.make(MOTOR), seed=0).learn(200)
    obs = probe_obs(agent)[:3].astype(np.float32)
    actions, state = agent.predict(
        obs, state=None, episode_start=np.ones(3, dtype=bool), deterministic=True
    )
    assert actions.shape == (3,) and state is None
    one, _ = agent.predict(obs[0], state=None, episode_start=np.ones(1, dtype=bool))
    assert int(one) == int(actions[0])


# --------------------------------------------------------------------------- loggers


def test_an_sb3_logger_gets_the_training_rows(sb3: Any, tmp_path: Path) -> None:
    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    logger = sb3.logger.configure(str(tmp_path / "sb3"), ["csv"])
    agent.set_logger(logger)
    assert agent.logger is logger
    agent.learn(300, log_interval=100, log_dir=tmp_path / "ours")
    logger.close()
    ours = csv_rows(tmp_path / "ours" / "progress.csv")
    theirs = csv_rows(tmp_path / "sb3" / "progress.csv")
    assert [int(r["time/timesteps"]) for r in ours] == [100, 200, 300]
    assert [int(float(r["time/timesteps"])) for r in theirs] == [100, 200, 300]
    assert set(theirs[0]) == set(ours[0])
    for a, b in zip(ours, theirs, strict=True):  # the same values (SB3 writes its own floats)
        assert {k: float(v) for k, v in a.items()} == {k: float(v) for k, v in b.items()}


def test_an_sb3_logger_gets_the_eval_callback_records(sb3: Any, tmp_path: Path) -> None:
    agent = SPTCPace(gym.make(MOTOR), seed=0)
    agent.set_logger(sb3.logger.configure(str(tmp_path), ["csv"]))
    ev = sb3.callbacks.EvalCallback(
        gym.make(MOTOR), n_eval_episodes=2, eval_freq=150, warn=False, verbose=0
    )
    log_every = sb3.callbacks.LogEveryNTimesteps(n_steps=100)  # calls model.dump_logs()
    agent.learn(300, callback=[ev, log_every], log_interval=1000)
    agent.logger.close()
    rows = csv_rows(tmp_path / "progress.csv")
    evals = [r for r in rows if r.get("eval/mean_reward")]
    assert [int(float(r["time/total_timesteps"])) for r in evals] == [150, 300]
    stats = [int(float(r["time/timesteps"])) for r in rows if r.get("time/timesteps")]
    assert stats == [100, 200, 300, 300]  # dump_logs at 100, 200, 300 and the final row


def test_the_default_logger(capsys: pytest.CaptureFixture[str]) -> None:
    agent = SPTCPace(gym.make(MOTOR), seed=0, verbose=1)
    lg = agent.logger
    assert isinstance(lg, RecordLogger) and agent.logger is lg
    lg.record("x", 1.0)
    lg.record_mean("m", 1.0)
    lg.record_mean("m", 3.0)
    assert lg.name_to_value == {"x": 1.0, "m": 2.0}
    lg.dump(7)  # outside learn: kept as last_dump, nothing written
    assert lg.last_dump == {"x": 1.0, "m": 2.0} and lg.last_step == 7 and not lg.name_to_value
    assert capsys.readouterr().out == ""

    def record(a: Any) -> None:
        if a.num_timesteps == 5:
            a.logger.record("custom/value", 42)
            a.logger.record("custom/hidden", 1, exclude="stdout")
            a.logger.dump(a.num_timesteps)

    agent.learn(10, callback=record, log_interval=1000)
    out = capsys.readouterr().out
    assert "custom/value=42" in out and "hidden" not in out
    assert lg.last_dump == {"custom/value": 42, "custom/hidden": 1}
    assert lg.get_dir() is None


def test_the_default_logger_never_touches_progress_csv(tmp_path: Path) -> None:
    def record(a: Any) -> None:
        a.logger.record("custom/value", a.num_timesteps)
        a.logger.dump(a.num_timesteps)

    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    agent.learn(200, callback=record, log_interval=100, log_dir=tmp_path)
    rows = csv_rows(tmp_path / "progress.csv")
    assert [int(r["time/timesteps"]) for r in rows] == [100, 200]
    assert "custom/value" not in rows[0]


def test_set_logger_checks_and_none_restores_the_default() -> None:
    agent = SPTDGPQ(gym.make(MOTOR), seed=0)
    with pytest.raises(ConfigError, match=r"^logger: must have record\(key, value\)"):
        agent.set_logger(object())
    rows: list[tuple[str, Any]] = []

    class Mini:
        def record(self, key: str, value: Any) -> None:
            rows.append((key, value))

        def dump(self, step: int = 0) -> None:
            rows.append(("dump", step))

    agent.set_logger(Mini())
    agent.learn(20, log_interval=10)
    assert [r for r in rows if r[0] == "dump"] == [("dump", 10), ("dump", 20)]
    assert ("time/timesteps", 20) in rows
    agent.set_logger(None)
    assert isinstance(agent.logger, RecordLogger)
