"""``run_experiment``: one config -> a run directory and metrics; plus dynamics faults.

Faults: dynamics that return NaN/inf or leave the task's declared ``state_bounds`` end the
episode with the reason ``"non_finite"`` / ``"out_of_bounds"``; training goes on, and the
run records how often it happened (``TrainingStats`` and ``metrics.json``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner
from numpy.typing import NDArray

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq._errors import ConfigError
from spt_dgpq._version import __version__
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.cli import main
from spt_dgpq.envs import ReachAvoidEnv
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.pipeline import ExperimentConfig, config_hash, is_finished, run_experiment, run_name
from spt_dgpq.pipeline.config import hash_fields
from spt_dgpq.pipeline.experiment import config_from_record, resume_experiment
from spt_dgpq.pipeline.identity import settings_difference
from spt_dgpq.pipeline.rundir import EPISODES_FILE, METRICS_FILE, read_metrics
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask

PITCH = "spt_dgpq/AircraftPitch-v0"
# the SPT-DGPQ run path (the default learner, SPT-CPACE, is named where a test means it)
TINY = {"env_id": PITCH, "steps": 300, "eval_episodes": 10, "log_interval": 100, "algo": "spt-dgpq"}
DGPQ = {"algo": "spt-dgpq"}


def model_arrays(path: Path) -> dict[str, NDArray[Any]]:
    agent = SPTDGPQ.load(path)
    out = {f"table/{k}": np.asarray(v) for k, v in agent.table.state_dict().items()}
    for i, g in enumerate(agent.gps):
        out.update({f"gp{i}/{k}": np.asarray(v) for k, v in g.state_dict().items()})
    return out


def deterministic(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in metrics.items() if k != "run_info"}


# --------------------------------------------------------------------------- config


def test_config_defaults_and_roundtrip() -> None:
    cfg = ExperimentConfig()
    assert cfg.env_id == "spt_dgpq/DCMotor-v0"
    assert cfg.algo == "spt-cpace"
    assert cfg.resolved_eval_seed == 1_000_000
    again = ExperimentConfig.from_dict(cfg.to_dict())
    assert again == cfg
    assert config_hash(again) == config_hash(cfg)
    json.dumps(cfg.to_dict())


def test_config_lists_and_tuples_hash_alike() -> None:
    a = ExperimentConfig(**DGPQ, learner={"length_scale": (0.1, 0.2, 0.3, 0.4)})
    b = ExperimentConfig(**DGPQ, learner={"length_scale": [0.1, 0.2, 0.3, 0.4]})
    assert config_hash(a) == config_hash(b)


def test_config_hash_changes_with_every_field() -> None:
    base = ExperimentConfig(**TINY)
    variants = [
        {"seed": 1},
        {"steps": 301},
        {"eval_episodes": 11},
        {"eval_seed": 5},
        {"reward": "phi"},
        {"learner": {"gamma": 0.9}},
        {"env_kwargs": {"horizon": 31}},
        {"checkpoint_every": 100},
        {"log_interval": 50},
        {"algo": "spt-cpace"},
    ]
    hashes = {config_hash(base)}
    for v in variants:
        hashes.add(config_hash(ExperimentConfig(**{**TINY, **v})))
    assert len(hashes) == len(variants) + 1


def test_run_name() -> None:
    cfg = ExperimentConfig(**TINY, seed=4)
    assert run_name(cfg) == f"AircraftPitch-v0__spt__seed4__{config_hash(cfg)[:12]}"


def test_spt_gamma_reaches_the_reward() -> None:
    cfg = ExperimentConfig(**DGPQ, learner={"gamma": 0.9})
    assert cfg.resolved_env_kwargs == {"reward_kwargs": {"gamma": 0.9}}
    assert ExperimentConfig(reward="phi", learner={"gamma": 0.9}).resolved_env_kwargs == {}
    explicit = ExperimentConfig(
        **DGPQ, learner={"gamma": 0.9}, env_kwargs={"reward_kwargs": {"gamma": 0.8}}
    )
    assert explicit.resolved_env_kwargs["reward_kwargs"]["gamma"] == 0.8


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"env_id": ""}, "env_id"),
        ({"env_id": 3}, "env_id"),
        ({"reward": "nope"}, "reward"),
        ({"env_kwargs": []}, "env_kwargs"),
        ({"env_kwargs": {"reward": "spt"}}, "env_kwargs"),
        ({"env_kwargs": {"horizon": math.nan}}, "env_kwargs.horizon"),
        ({"env_kwargs": {"x": {"y": [1, math.inf]}}}, r"env_kwargs.x.y\[1\]"),
        ({"env_kwargs": {"x": object()}}, "env_kwargs.x"),
        ({"env_kwargs": {1: 2}}, "env_kwargs"),
        ({"learner": {"not_a_field": 1}}, "learner"),
        ({"learner": {"gamma": math.inf}, **DGPQ}, "learner.gamma"),
        ({"learner": {"gamma": 0.9}}, "learner"),  # a DGPQ key, the default SPT-CPACE
        ({"algo": "sac"}, "algo"),
        ({"algo": "spt-cpace", "reward": "phi"}, "reward"),
        ({"learner": "gamma=0.9"}, "learner"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"seed": True}, "seed"),
        ({"steps": -3}, "steps"),
        ({"steps": "300"}, "steps"),
        ({"eval_episodes": 0}, "eval_episodes"),
        ({"eval_seed": -2}, "eval_seed"),
        ({"checkpoint_every": 0}, "checkpoint_every"),
        ({"log_interval": 0}, "log_interval"),
    ],
)
def test_config_validation_names_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError, match=rf"^{field}"):
        ExperimentConfig(**kwargs)


def test_from_dict_rejects_unknown_keys_and_non_mappings() -> None:
    with pytest.raises(ConfigError, match=r"^config: unknown keys \['stepz'\]"):
        ExperimentConfig.from_dict({"stepz": 3})
    with pytest.raises(ConfigError, match=r"^config: must be"):
        ExperimentConfig.from_dict([1, 2])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"learner": {"gamma": 1.5}, **DGPQ}, "learner.gamma"),
        ({"learner": {"obs_scale": [1.0, 2.0]}, **DGPQ}, "learner.obs_scale"),
        ({"learner": {"budget": 0}, **DGPQ}, "learner.budget"),
        ({"env_id": "spt_dgpq/Nope-v0"}, "--env: unknown environment"),
        ({"env_kwargs": {"horizon": 0}}, "horizon"),
        ({"env_kwargs": {"not_an_arg": 1}}, "--env-kwargs"),
    ],
)
def test_validate_builds_env_and_learner(kwargs: dict[str, Any], needle: str) -> None:
    cfg = ExperimentConfig(**kwargs)
    with pytest.raises(ConfigError, match=needle):
        cfg.validate()


# --------------------------------------------------------------------------- runs


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[ExperimentConfig, Path, dict]:  # type: ignore[type-arg]
    cfg = ExperimentConfig(**TINY, seed=1, checkpoint_every=100)
    d = tmp_path_factory.mktemp("exp") / run_name(cfg)
    return cfg, d, run_experiment(cfg, d)


def test_run_directory_contents(finished: tuple[ExperimentConfig, Path, dict]) -> None:  # type: ignore[type-arg]
    cfg, d, metrics = finished
    for name in (
        "config.json",
        "versions.json",
        "model.zip",
        "progress.csv",
        "train_stats.json",
        "checkpoint.zip",
        EPISODES_FILE,
        METRICS_FILE,
    ):
        assert (d / name).is_file(), name
    assert not [p for p in d.iterdir() if p.name.endswith(".tmp")]
    stored = json.loads((d / "config.json").read_text())
    assert stored["config_hash"] == config_hash(cfg)
    assert stored["experiment"] == cfg.to_dict()
    assert stored["seed"] == 1
    assert stored["spt_dgpq_version"] == __version__
    assert stored["learner"]["config"]["gamma"] == pytest.approx(0.95)
    versions = json.loads((d / "versions.json").read_text())
    assert versions["spt_dgpq"] == __version__
    for dep in ("numpy", "scipy", "gymnasium"):
        assert versions["dependencies"][dep]
    assert metrics == read_metrics(d)
    assert metrics["config_hash"] == config_hash(cfg)
    assert metrics["eval"]["n_episodes"] == 10
    assert sum(metrics["outcomes"].values()) == 10
    assert metrics["train"]["timesteps"] == 300
    assert {"non_finite", "out_of_bounds", "collisions"} <= set(metrics["train"])
    assert metrics["eval_seed"] == 1_000_001
    assert metrics["run_info"]["resumed_from"] is None
    assert is_finished(d, cfg)
    assert not is_finished(d, ExperimentConfig(**TINY, seed=2))


def test_finished_run_is_never_redone(
    finished: tuple[ExperimentConfig, Path, dict],  # type: ignore[type-arg]
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    cfg, d, metrics = finished

    def no(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("a finished run was redone")

    monkeypatch.setattr(SPTDGPQ, "learn", no)
    before = {p.name: p.stat().st_mtime_ns for p in d.iterdir()}
    assert run_experiment(cfg.to_dict(), d) == metrics
    assert {p.name: p.stat().st_mtime_ns for p in d.iterdir()} == before


def test_other_experiment_in_the_same_dir_is_refused(
    finished: tuple[ExperimentConfig, Path, dict],  # type: ignore[type-arg]
) -> None:
    _, d, _ = finished
    with pytest.raises(ConfigError, match=r"^run_dir: .* holds a different experiment"):
        run_experiment(ExperimentConfig(**TINY, seed=9), d)


def test_evaluate_cli_works_on_an_experiment_dir(
    finished: tuple[ExperimentConfig, Path, dict],  # type: ignore[type-arg]
) -> None:
    _, d, metrics = finished
    res = CliRunner().invoke(main, ["evaluate", str(d), "--episodes", "10"])
    assert res.exit_code == 0, res.output
    # the CLI's default evaluation seed is the experiment's: same records
    assert (d / "eval" / "episodes.csv").read_bytes() == (d / EPISODES_FILE).read_bytes()
    cli = json.loads((d / "eval" / "metrics.json").read_text())
    assert cli["success_rate"] == metrics["eval"]["success_rate"]


def test_crashed_run_continues_from_its_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = ExperimentConfig(**{**TINY, "steps": 600}, seed=3, checkpoint_every=150)
    crashed, fresh = tmp_path / "crashed", tmp_path / "fresh"
    original = SPTDGPQ.save

    def crash(self: SPTDGPQ, path: Any) -> Path:
        raise RuntimeError("simulated crash after training")

    monkeypatch.setattr(SPTDGPQ, "save", crash)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run_experiment(cfg, crashed)
    monkeypatch.setattr(SPTDGPQ, "save", original)
    assert (crashed / "checkpoint.zip").is_file()
    assert not (crashed / METRICS_FILE).exists()
    resumed = run_experiment(cfg, crashed)
    assert resumed["run_info"]["resumed_from"] is not None
    assert 150 <= resumed["run_info"]["resumed_from"] <= 600
    ref = run_experiment(cfg, fresh)
    assert deterministic(resumed) == deterministic(ref)
    assert (crashed / EPISODES_FILE).read_bytes() == (fresh / EPISODES_FILE).read_bytes()
    a, b = model_arrays(crashed / "model.zip"), model_arrays(fresh / "model.zip")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    rows = (crashed / "progress.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["100", "200", "300", "400", "500", "600"]


def test_run_without_checkpoints_is_redone_after_a_crash(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = ExperimentConfig(**TINY)
    original = SPTDGPQ.save
    monkeypatch.setattr(SPTDGPQ, "save", lambda self, path: (_ for _ in ()).throw(OSError("x")))
    with pytest.raises(OSError):
        run_experiment(cfg, tmp_path / "r")
    monkeypatch.setattr(SPTDGPQ, "save", original)
    again = run_experiment(cfg, tmp_path / "r")
    assert again["run_info"]["resumed_from"] is None
    assert deterministic(again) == deterministic(run_experiment(cfg, tmp_path / "s"))


def test_run_dir_defaults_under_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    metrics = run_experiment({**TINY, "steps": 50, "eval_episodes": 2})
    dirs = list((tmp_path / "runs").iterdir())
    assert len(dirs) == 1 and (dirs[0] / METRICS_FILE).is_file()
    assert metrics["config"]["steps"] == 50


def test_run_experiment_rejects_bad_configs(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^config: unknown keys"):
        run_experiment({"nope": 1}, tmp_path / "a")
    with pytest.raises(ConfigError, match=r"^learner.gamma"):
        run_experiment({**TINY, "learner": {"gamma": 2.0}}, tmp_path / "b")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match=r"^run_dir"):  # names the argument
        run_experiment(TINY, tmp_path / "file")


# --------------------------------------------------------------------------- dynamics faults


class BlowUp:
    """1-D ``x' = x + u``; returns NaN past ``x > 1.5`` (a simulated numerical blow-up)."""

    state_dim = 1
    control_dim = 1
    dt = 0.1
    non_finite_ends_episode = True  # its blow-up is a failure of the plant, not an error

    def step(self, x: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        nxt = x + u
        return np.where(nxt > 1.5, np.nan, nxt) if nxt[0] <= 2.5 else np.full(1, np.inf)

    def step_batch(self, x: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([self.step(a, b) for a, b in zip(x, u, strict=True)])


def faulty_env(reward: str = "spt", **kwargs: Any) -> ReachAvoidEnv:
    task = ReachAvoidTask(
        initial_set=Box([-0.3], [0.3]),
        target=Ball([8.0], 0.2),  # unreachable: every episode ends in a fault or at T
        unsafe=Ball([-8.0], 0.1),
        horizon=40,
        state_bounds=Box([-1.5], [20.0]),
    )
    return ReachAvoidEnv(BlowUp(), task, actions=[-0.4, 0.4, 1.2], reward=reward, **kwargs)


if "spt_dgpq_test/Faulty-v0" not in gym.registry:
    gym.register(id="spt_dgpq_test/Faulty-v0", entry_point=faulty_env)


def test_env_reports_both_fault_reasons() -> None:
    env = faulty_env()
    env.reset(seed=0, options={"initial_state": [1.0]})
    obs, _, terminated, truncated, info = env.step(2)
    assert terminated and not truncated
    assert info["termination_reason"] == "non_finite"
    assert np.all(np.isfinite(obs))
    env.reset(options={"initial_state": [-1.3]})
    _, _, terminated, _, info = env.step(0)
    assert terminated and info["termination_reason"] == "out_of_bounds"


def test_training_continues_through_faults_and_counts_them() -> None:
    agent = SPTDGPQ(faulty_env(), seed=0).learn(1500)
    st = agent.stats
    assert st.timesteps == 1500
    assert st.non_finite > 0 and st.out_of_bounds > 0
    assert st.non_finite + st.out_of_bounds + st.collisions <= st.episodes
    pts = agent.table.state_dict()
    assert np.all(np.isfinite(pts["points"])) and np.all(np.isfinite(pts["mu"]))
    res = evaluate(agent, faulty_env(), n_episodes=30, seed=1)
    assert {r.outcome for r in res.records} <= {"non_finite", "out_of_bounds", "timeout"}


def test_fault_counts_survive_save_and_checkpoint(tmp_path: Path) -> None:
    agent = SPTDGPQ(faulty_env(), seed=0).learn(
        600, checkpoint_every=100, checkpoint_path=tmp_path / "ck.zip"
    )
    loaded = SPTDGPQ.load(agent.save(tmp_path / "m.zip"), env=faulty_env())
    assert loaded.stats.out_of_bounds == agent.stats.out_of_bounds
    assert loaded.stats.non_finite == agent.stats.non_finite
    ck = SPTDGPQ.load_checkpoint(tmp_path / "ck.zip", env=faulty_env())
    assert ck.stats.out_of_bounds <= agent.stats.out_of_bounds


def test_experiment_records_fault_counts(tmp_path: Path) -> None:
    cfg = ExperimentConfig(env_id="spt_dgpq_test/Faulty-v0", steps=800, eval_episodes=20)
    metrics = run_experiment(cfg, tmp_path / "r")
    assert metrics["train"]["timesteps"] == 800
    assert metrics["train"]["non_finite"] > 0
    assert metrics["train"]["out_of_bounds"] > 0
    assert set(metrics["outcomes"]) <= {"non_finite", "out_of_bounds", "timeout"}
    assert (tmp_path / "r" / EPISODES_FILE).read_text().startswith("episode,start,outcome")


# --------------------------------------------------------------------------- the default learner


def test_the_default_learner_follows_the_reward() -> None:
    assert ExperimentConfig().algo == "spt-cpace"
    assert ExperimentConfig(algo=None).algo == "spt-cpace"
    assert ExperimentConfig(reward="phi").algo == "spt-dgpq"
    assert ExperimentConfig(reward="distance").algo == "spt-dgpq"
    assert ExperimentConfig().to_dict()["algo"] == "spt-cpace"  # written resolved
    assert ExperimentConfig.from_dict({}) == ExperimentConfig(algo="spt-cpace")
    # the default enters the hash (it is not the 0.1.0 learner), SPT-DGPQ still does not
    assert config_hash(ExperimentConfig()) != config_hash(ExperimentConfig(algo="spt-dgpq"))
    assert "algo" not in hash_fields(ExperimentConfig(algo="spt-dgpq"))


def test_learner_keys_of_the_other_learner_name_the_algo() -> None:
    with pytest.raises(ConfigError) as err:
        ExperimentConfig(learner={"lipschitz": 0.1})
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("learner: unknown SPT-CPACE (algo 'spt-cpace')")
    assert "['lipschitz'] is a DGPQConfig setting of SPT-DGPQ: pass algo='spt-dgpq'" in msg
    assert "(--algo spt-dgpq)" in msg
    with pytest.raises(ConfigError, match=r"\['shield_depth'\] is a CPaceConfig setting"):
        ExperimentConfig(algo="spt-dgpq", learner={"shield_depth": 3})
    with pytest.raises(ConfigError) as err:
        ExperimentConfig(learner={"bogus": 1})
    assert "pass algo" not in str(err.value)  # a key of neither learner: no false hint


#: The hash of TINY's SPT-DGPQ run as 0.2.x (before SPT-CPACE became the default) wrote it.
OLD_DEFAULT_HASH = "eb86979dab8533b45336223e08bd5aad51af706eeca88e06fe827e5ad8f79d77"


def test_a_stored_experiment_without_algo_is_spt_dgpq_with_its_old_hash() -> None:
    record = ExperimentConfig(**TINY).to_dict()
    assert config_hash(record) == OLD_DEFAULT_HASH
    record.pop("algo")
    cfg = config_from_record({"experiment": record})
    assert cfg.algo == "spt-dgpq" and config_hash(cfg) == OLD_DEFAULT_HASH
    assert run_name(cfg) == f"AircraftPitch-v0__spt__seed0__{OLD_DEFAULT_HASH[:12]}"
    assert ExperimentConfig.from_record(record) == cfg
    # a user's mapping without algo means today's default
    assert ExperimentConfig.from_dict(record).algo == "spt-cpace"
    legacy = {"env_id": PITCH, "steps": 300, "overrides": {"lipschitz": 1.0}}  # 0.1.0 train
    old = config_from_record(legacy)
    assert old.algo == "spt-dgpq" and old.learner == {"lipschitz": 1.0}


def test_a_checkpoint_experiment_without_algo_is_the_same_run() -> None:
    cfg = ExperimentConfig(**TINY)
    env = gym.make(PITCH)
    saved, reference = SPTDGPQ(env, seed=0), SPTDGPQ(env, seed=0)
    reference.experiment = cfg.to_dict()
    saved.experiment = {k: v for k, v in cfg.to_dict().items() if k != "algo"}
    assert settings_difference(saved, reference) is None
    saved.experiment = {**cfg.to_dict(), "algo": "spt-cpace"}
    assert "algo='spt-cpace' there" in str(settings_difference(saved, reference))


def _as_written_before_the_switch(d: Path) -> None:
    """Drop ``algo`` from ``d/config.json`` (and metrics.json), as 0.1.x / early 0.2.x wrote."""
    stored = json.loads((d / "config.json").read_text())
    stored.pop("algo")
    stored["experiment"].pop("algo")
    (d / "config.json").write_text(json.dumps(stored))
    metrics = json.loads((d / METRICS_FILE).read_text())
    metrics["config"].pop("algo")
    (d / METRICS_FILE).write_text(json.dumps(metrics))


def test_a_run_dir_without_algo_resumes_and_evaluates_as_spt_dgpq(tmp_path: Path) -> None:
    cfg = ExperimentConfig(**{**TINY, "steps": 200}, checkpoint_every=100)
    d = tmp_path / "old"
    run_experiment(cfg, d, evaluate_policy=False, command="train")
    _as_written_before_the_switch(d)
    assert is_finished(d, cfg, evaluated=False)  # the same run: same hash
    assert config_from_record(json.loads((d / "config.json").read_text())) == cfg
    metrics, message = resume_experiment(d, steps=300)
    assert metrics is not None and "resuming" in message
    assert metrics["learner"]["name"] == "SPTDGPQ" and metrics["config"]["algo"] == "spt-dgpq"
    assert metrics["train"]["timesteps"] == 300
    res = CliRunner().invoke(main, ["evaluate", str(d), "--episodes", "3"])
    assert res.exit_code == 0, res.output
    assert json.loads((d / "eval" / METRICS_FILE).read_text())["n_episodes"] == 3
    again = CliRunner().invoke(main, ["train", "--resume", str(d)])
    assert again.exit_code == 0 and "nothing to do" in again.output
