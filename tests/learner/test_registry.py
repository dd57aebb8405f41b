"""The learner registry: a third learner needs only its own code and one registry entry.

:class:`TinyLearner` below is a complete learner of the package's kind, written the way a
user would write one: a :class:`~spt_dgpq.learner.common.base.BaseLearner` subclass (its
``_run``, ``_predict``, save format and counters) and one
:func:`~spt_dgpq.learner.registry.register_learner` call. Nothing else in the package is
touched, and it trains, saves, checkpoints, resumes and evaluates through ``spt-dgpq train``,
``spt-dgpq evaluate`` and ``spt-dgpq compare`` (whose runs are spawn pool workers).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner

from spt_dgpq import ConfigError, SaveFileError
from spt_dgpq.cli import main
from spt_dgpq.learner import (
    BaseLearner,
    LearnerSpec,
    LearnerStats,
    TrainLoop,
    Variant,
    learner_names,
    learner_spec,
    learners,
    plugin_learners,
    register_learner,
    unregister_learner,
)
from spt_dgpq.learner.common.persist import (
    Resumption,
    check_env_identity,
    common_metadata,
    load_file,
    restore_identity,
    save_file,
    saved_env,
)
from spt_dgpq.learner.common.savefile import read_save
from spt_dgpq.pipeline import ExperimentConfig, run_experiment
from spt_dgpq.pipeline.config import ExperimentConfig as _Cfg

_FORMAT = ("tiny-learner", 1)


@dataclass(frozen=True)
class TinyConfig:
    """The tiny learner's one setting: the share of random actions in training."""

    explore: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.explore <= 1.0:
            raise ConfigError(f"explore: must be in [0, 1] (got {self.explore})")

    @classmethod
    def from_dict(cls, spec: dict[str, Any]) -> TinyConfig:
        return cls(**spec)


class TinyLearner(BaseLearner):
    """Greedy on the mean reward per action seen in training (ignores the state)."""

    algo = "tiny"
    label = "Tiny"

    def __init__(
        self,
        env: gym.Env[Any, Any] | str,
        seed: int | None = None,
        config: TinyConfig | None = None,
        verbose: int = 0,
        tensorboard_log: str | os.PathLike[str] | None = None,
        **kwargs: Any,
    ) -> None:
        env = gym.make(env) if isinstance(env, str) else env
        spec = {**(asdict(config) if config is not None else {}), **kwargs}
        self.config = TinyConfig.from_dict(spec)
        self._init_learner(env, self.step_env_of(env), seed, verbose, tensorboard_log)
        space = env.action_space
        assert isinstance(space, gym.spaces.Discrete)
        self.n_actions = int(space.n)
        self.obs_dim = int(env.observation_space.shape[0])  # type: ignore[index]
        self.stats = LearnerStats()
        self.sums = np.zeros(self.n_actions)
        self.counts = np.zeros(self.n_actions)

    def _run(self, total: int, loop: TrainLoop) -> None:
        if self._needs_reset or self._obs is None:
            self._obs = self._reset_env()
            self._needs_reset = False
        done = 0
        while done < total:
            if self.rng.random() < self.config.explore:
                a = int(self.rng.integers(self.n_actions))
            else:
                a = int(self._predict(self._obs, True))
            obs, reward, term, trunc, info = self._step_env.step(a)
            self.sums[a] += float(reward)
            self.counts[a] += 1
            done += 1
            self.num_timesteps += 1
            self.stats.timesteps += 1
            self._obs = np.asarray(obs, dtype=np.float64)
            if term or trunc:
                self.stats.record_episode(info)
                loop.episode_end()
                self._obs = self._reset_env()
            if not loop.step_done(done):
                break
        loop.finish(done)

    def _predict(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        mean = np.where(self.counts > 0, self.sums / np.maximum(self.counts, 1), -np.inf)
        best = np.int64(np.argmax(mean))
        return np.array(best) if obs.ndim == 1 else np.full(obs.shape[0], best)

    def _write(self, path: str | os.PathLike[str], episode_started: bool | None) -> Path:
        meta = common_metadata(self, *_FORMAT)
        arrays = {"sums": self.sums.copy(), "counts": self.counts.copy()}
        return save_file(self, path, episode_started, meta, arrays, _FORMAT, type(self)._restore)

    @classmethod
    def _read(
        cls,
        path: str | os.PathLike[str],
        env: gym.Env[Any, Any] | None,
        allow_other_env: bool,
        checkpoint: bool,
    ) -> tuple[TinyLearner, Resumption | None]:
        contents = read_save(Path(path), *_FORMAT)
        return load_file(path, contents, env, allow_other_env, checkpoint, cls._restore)

    @classmethod
    def _restore(
        cls,
        meta: dict[str, Any],
        arrays: dict[str, np.ndarray],
        path: Path,
        env: gym.Env[Any, Any] | None,
        allow_other_env: bool,
    ) -> TinyLearner:
        agent = cls(env if env is not None else saved_env(meta, path), seed=meta["seed"])
        if not allow_other_env:
            check_env_identity(meta, agent, path)
        agent.config = TinyConfig.from_dict(meta["config"])
        restore_identity(agent, meta, path, legacy=False)
        agent.sums = np.asarray(arrays["sums"], dtype=np.float64)
        agent.counts = np.asarray(arrays["counts"], dtype=np.float64)
        if agent.sums.shape != (agent.n_actions,) or agent.counts.shape != agent.sums.shape:
            raise SaveFileError(f"{path}: arrays do not match the env's actions")
        agent.num_timesteps = int(meta["num_timesteps"])
        agent.stats = LearnerStats(**meta["stats"])
        agent.rng.bit_generator.state = meta["rng_state"]
        return agent

    def resolved_settings(self) -> dict[str, Any]:
        return {"n_actions": self.n_actions}

    def size_counters(self) -> dict[str, int]:
        return {"actions_seen": int((self.counts > 0).sum())}


@pytest.fixture
def tiny() -> Iterator[LearnerSpec]:
    """The tiny learner registered (one entry), removed again afterwards."""
    spec = register_learner(LearnerSpec("tiny", "Tiny", TinyLearner, TinyConfig))
    yield spec
    unregister_learner("tiny")


def test_the_registry_names_the_package_learners_in_order() -> None:
    assert learner_names() == ("spt-dgpq", "dqn", "spt-cpace")
    assert [s.resumable for s in learners()] == [True, False, True]
    assert learner_spec("spt-cpace").rewards == ("spt",)
    assert plugin_learners() == ()
    with pytest.raises(ConfigError, match=r"^algo: must be one of \['spt-dgpq', 'dqn'"):
        learner_spec("nope")


def test_a_name_is_registered_once(tiny: LearnerSpec) -> None:
    with pytest.raises(ConfigError, match=r"^algo: a learner named 'tiny'"):
        register_learner(LearnerSpec("tiny", "Tiny", TinyLearner, TinyConfig))
    with pytest.raises(ConfigError, match=r"^variants: method keys \['spt-dgpq'\]"):
        register_learner(
            LearnerSpec("other", "Other", TinyLearner, variants=(Variant("spt-dgpq", "x"),))
        )
    with pytest.raises(ConfigError, match=r"^cls: "):
        LearnerSpec("bad", "Bad", dict)  # type: ignore[arg-type]


def test_a_registered_learner_is_a_run_of_the_pipeline(tiny: LearnerSpec, tmp_path: Path) -> None:
    assert plugin_learners() == (tiny,)
    cfg = ExperimentConfig(
        env_id="spt_dgpq/DCMotor-v0", algo="tiny", steps=400, eval_episodes=5,
        checkpoint_every=100, learner={"explore": 0.5},
    )  # fmt: skip
    metrics = run_experiment(cfg, tmp_path / "run")
    assert metrics["config"]["algo"] == "tiny"
    assert metrics["learner"]["name"] == "TinyLearner"
    again = run_experiment(cfg, tmp_path / "run2")
    assert again["eval"] == metrics["eval"]  # one seed, one result
    assert metrics["actions_seen"] >= 1  # the learner's own size counter
    with pytest.raises(ConfigError, match=r"^learner: unknown Tiny \(algo 'tiny'\) settings"):
        _Cfg(env_id="spt_dgpq/DCMotor-v0", algo="tiny", learner={"lipschitz": 1.0})


def test_a_registered_learner_runs_through_train_evaluate_and_compare(
    tiny: LearnerSpec, tmp_path: Path
) -> None:
    runner = CliRunner()
    run = tmp_path / "run"
    res = runner.invoke(
        main,
        ["train", "--env", "spt_dgpq/DCMotor-v0", "--algo", "tiny", "--steps", "300",
         "--set", "explore=0.8", "--out", str(run), "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "trained Tiny on spt_dgpq/DCMotor-v0" in res.output
    model = TinyLearner.load(run / "model.zip")
    assert model.num_timesteps == 300 and model.config.explore == 0.8
    with pytest.raises(SaveFileError, match="saved for 'spt_dgpq/DCMotor-v0'"):
        TinyLearner.load(run / "model.zip", env=gym.make("spt_dgpq/AircraftPitch-v0"))
    res = runner.invoke(main, ["evaluate", str(run), "--episodes", "5"])
    assert res.exit_code == 0, res.output
    assert json.loads((run / "eval" / "metrics.json").read_text())["n_episodes"] == 5
    out = tmp_path / "cmp"
    res = runner.invoke(
        main,
        ["compare", "--env", "spt_dgpq/DCMotor-v0", "--methods", "tiny,spt-cpace",
         "--steps", "300", "--seeds", "1", "--starts", "4", "--jobs", "1",
         "--max-nodes", "2000", "--out", str(out), "--no-progress", "--no-figures"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    table = (out / "compare.csv").read_text()
    assert "Tiny" in table and "SPT-CPACE (default)" in table
    assert (out / "runs" / "tiny" / "seed0" / "model.zip").is_file()


def test_a_registered_learner_is_swept_on_the_pool(tiny: LearnerSpec, tmp_path: Path) -> None:
    from spt_dgpq.studies.sweep import run_sweep

    spec = {
        "name": "tiny",
        "algo": "tiny",
        "seeds": 2,
        "steps": 200,
        "eval_episodes": 4,
        "grid": {"env": ["spt_dgpq/DCMotor-v0"], "learner": {"explore": [0.5, 1.0]}},
    }
    res = run_sweep(spec, tmp_path / "sweep", jobs=2, max_retries=0)
    assert not res.failed and res.n_ran == 4  # spawn workers knew the plugin learner
