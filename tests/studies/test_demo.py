"""``spt-dgpq demo`` (:mod:`spt_dgpq.studies.demo`): the learner trains through run_experiment.

Each benchmark's learner is one :func:`~spt_dgpq.pipeline.experiment.run_experiment` in
``OUT/<benchmark>/``; the random policy is evaluated on the same held-out starts. Budgets are
tiny: these pin the protocol, not learning quality.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import evaluate, read_records
from spt_dgpq.analysis.rollouts import UniformRandomPolicy
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.envs.registration import BENCHMARK_IDS
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.rundir import (
    EPISODES_FILE,
    EVAL_SEED_OFFSET,
    held_out_starts,
    read_metrics,
    read_run_config,
)
from spt_dgpq.studies.demo import demo_algos, run_demo

STEPS, EPISODES, SEED = 50, 3, 2


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One tiny demo (the default learner)."""
    out = tmp_path_factory.mktemp("demo") / "out"
    return run_demo(STEPS, EPISODES, SEED, out)


def _rows(res: dict[str, Any], name: str) -> tuple[dict[str, Any], dict[str, Any]]:
    random, learner = (r for r in res["results"] if r["benchmark"] == name)
    return random, learner


def test_each_learner_is_one_run_experiment(demo: dict[str, Any]) -> None:
    out: Path = demo["out_dir"]
    ev = EVAL_SEED_OFFSET + SEED
    assert demo["eval_seed"] == ev
    for env_id in BENCHMARK_IDS:
        name = env_id.split("/")[-1]
        run_dir = out / name
        metrics = read_metrics(run_dir)
        assert metrics is not None
        stored = read_run_config(run_dir)
        assert stored["command"] == "demo"
        want = ExperimentConfig(
            env_id=env_id,
            algo="spt-cpace",
            seed=SEED,
            steps=STEPS,
            eval_episodes=EPISODES,
            eval_seed=ev,
        )
        assert stored["experiment"] == want.to_dict()
        _, learner = _rows(demo, name)
        assert learner["policy"] == f"spt-cpace ({STEPS} steps)"
        assert learner["metrics"] == metrics["eval"]
        assert learner["train_stats"] == metrics["run_info"]["learner_stats"]
        for key in ("success_rate", "collision_rate", "mean_reach_time", "stable_rate"):
            assert learner[key] == metrics["eval"][key]


def test_random_policy_sees_the_runs_held_out_starts(demo: dict[str, Any]) -> None:
    out: Path = demo["out_dir"]
    ev = EVAL_SEED_OFFSET + SEED
    for env_id in BENCHMARK_IDS:
        name = env_id.split("/")[-1]
        env = make_env(env_id)
        try:
            inner = env.unwrapped
            assert isinstance(inner, ReachAvoidEnv)
            starts = held_out_starts(inner.task, ev, EPISODES)
            learned = read_records(out / name / EPISODES_FILE)
            np.testing.assert_array_equal(np.array([r.start for r in learned]), starts)
            rnd = UniformRandomPolicy(int(inner.action_space.n), SEED)
            want = evaluate(rnd, env, seed=ev, starts=starts).summary()
        finally:
            env.close()
        random, _ = _rows(demo, name)
        assert random["policy"] == "random"
        assert random["metrics"] == want
        assert random["metrics"]["n_episodes"] == EPISODES


def test_output_files_keep_their_shape(demo: dict[str, Any]) -> None:
    out: Path = demo["out_dir"]
    results = json.loads((out / "results.json").read_text())
    assert set(results) == {
        "command",
        "steps",
        "episodes",
        "seed",
        "algo",
        "eval_seed",
        "benchmarks",
        "spt_dgpq_version",
        "settings",
        "results",
        "seconds",
    }
    assert results["command"] == "demo" and results["benchmarks"] == list(BENCHMARK_IDS)
    assert len(results["results"]) == 2 * len(BENCHMARK_IDS)
    for r in results["results"]:
        assert {"benchmark", "policy", "success_rate", "metrics", "seconds"} <= set(r)
    assert sum("train_stats" in r for r in results["results"]) == len(BENCHMARK_IDS)
    assert json.loads((out / "config.json").read_text())["command"] == "demo"
    assert (out / "versions.json").is_file()


def test_rerun_reuses_the_finished_runs(demo: dict[str, Any]) -> None:
    out: Path = demo["out_dir"]
    before = {n: (out / n / "metrics.json").read_bytes() for n in _names()}
    again = run_demo(STEPS, EPISODES, SEED, out)
    assert [r["metrics"] for r in again["results"]] == [r["metrics"] for r in demo["results"]]
    assert {n: (out / n / "metrics.json").read_bytes() for n in _names()} == before


def test_other_settings_into_the_same_out_is_an_error(demo: dict[str, Any]) -> None:
    with pytest.raises(ConfigError, match=r"--out: .* holds a different experiment \(steps"):
        run_demo(STEPS + 1, EPISODES, SEED, demo["out_dir"])


def test_unknown_algo(tmp_path: Path) -> None:
    assert demo_algos()[0] == "spt-cpace"
    with pytest.raises(ConfigError, match="algo: must be one of"):
        run_demo(STEPS, EPISODES, SEED, tmp_path / "out", algo="nope")
    assert not (tmp_path / "out").exists()


def _names() -> list[str]:
    return [env_id.split("/")[-1] for env_id in BENCHMARK_IDS]
