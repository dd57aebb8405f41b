"""SPT-CPACE's ``escalate_after``: the decision interval raised where training never reaches.

Pinned: the rule (:mod:`spt_dgpq.learner.cpace.escalation`); on a valley car that must back
up the other slope first, training one step at a time never reaches the flag and, escalated,
finds it and deploys it within a fixed budget; a task whose training reaches the target
learns exactly as without the rule; one seed gives one run across an escalation; save / load
and checkpoints keep the interval and the rule's mark; bad settings and corrupt files are
one-line errors; files without the fields load as before.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.learner.common.stats import LearnerStats
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.config import CPaceConfig
from spt_dgpq.learner.cpace.escalation import ESCALATION_FACTOR, escalation_due, next_interval
from tests.learner.cpace.test_agent import _rewrite, assert_same, point_env, probe_obs
from tests.learner.cpace.test_decisions import valley_env

# --------------------------------------------------------------------------- the rule


def _stats(steps: int, successes: int) -> LearnerStats:
    s = LearnerStats()
    s.timesteps, s.successes = steps, successes
    return s


def test_the_interval_grows_by_the_factor_up_to_the_largest() -> None:
    cfg = CPaceConfig()
    assert (cfg.escalate_after, cfg.max_decision_interval, ESCALATION_FACTOR) == (10_000, 16, 4)
    assert [next_interval(cfg, k) for k in (1, 4, 5, 16, 20)] == [4, 16, 16, 16, 20]
    assert next_interval(CPaceConfig(max_decision_interval=6), 4) == 6


@pytest.mark.parametrize(
    ("kw", "k", "mark", "steps", "successes", "due"),
    [
        ({}, 1, (500, 2), 10_500, 2, True),  # 10,000 steps since the interval began, no reach
        ({}, 1, (500, 2), 10_499, 2, False),  # one step short
        ({}, 1, (500, 2), 10_500, 3, False),  # one reached
        ({}, 16, (0, 0), 99_000, 0, False),  # already the largest
        ({"escalate_after": 0}, 1, (0, 0), 99_000, 0, False),  # off
        ({"escalate_after": 300}, 4, (5, 0), 305, 0, True),
    ],
)
def test_when_the_interval_is_raised(
    kw: dict[str, Any], k: int, mark: tuple[int, int], steps: int, successes: int, due: bool
) -> None:
    assert escalation_due(CPaceConfig(**kw), k, mark, _stats(steps, successes)) is due


@pytest.mark.parametrize(("field", "value"), [("escalate_after", -1), ("max_decision_interval", 0)])
def test_bad_settings_are_one_line_errors(field: str, value: int) -> None:
    with pytest.raises(ConfigError, match=rf"^{field}: ") as info:
        CPaceConfig(**{field: value})
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------- learning


def test_training_that_never_reaches_the_target_escalates_and_then_finds_it() -> None:
    plain = SPTCPace(valley_env(), seed=0, escalate_after=0).learn(12_000)
    assert plain.stats.successes == 0 and plain.interval == 1  # one step at a time: never
    agent = SPTCPace(valley_env(), seed=0, escalate_after=5_000).learn(20_000)
    assert agent.stats.escalations == 1 and agent.interval == agent.decision_interval == 4
    assert agent.config.decision_interval == 1  # the config is what was asked for
    assert agent.gamma == pytest.approx(agent.step_gamma**4)
    assert agent.num_timesteps == 20_000 and agent.stats.successes >= 10
    res = evaluate(agent, valley_env(), n_episodes=20, seed=123)
    assert res.success_rate >= 0.9 and res.collision_rate == 0.0
    assert res.mean_reach_time < 140  # the fastest way takes about 100 steps


def test_a_task_whose_training_reaches_the_target_never_escalates() -> None:
    a = SPTCPace(point_env(), seed=3).learn(3000)
    b = SPTCPace(point_env(), seed=3, escalate_after=0).learn(3000)
    assert a.stats.escalations == 0 and a.interval == 1 and a.stats.successes > 0
    assert_same(a, b)


def test_one_seed_one_run_across_an_escalation() -> None:
    a = SPTCPace(valley_env(), seed=1, escalate_after=500).learn(2500)
    b = SPTCPace(valley_env(), seed=1, escalate_after=500).learn(2500)
    assert a.stats.escalations >= 1
    assert_same(a, b)


# --------------------------------------------------------------------------- saving


@pytest.mark.parametrize("steps", [900, 2500])  # in the new warm-up, and after it
def test_save_load_keeps_the_interval_and_the_mark(tmp_path: Path, steps: int) -> None:
    agent = SPTCPace(valley_env(), seed=1, escalate_after=500).learn(steps)
    assert agent.interval > 1 and (agent.settings is None) == (steps == 900)
    back = SPTCPace.load(agent.save(tmp_path / "m.zip"), env=valley_env())
    assert_same(agent, back)
    if agent.settings is not None:
        obs = probe_obs(agent, 10)
        np.testing.assert_array_equal(agent.predict(obs)[0], back.predict(obs)[0])


def test_checkpoints_on_both_sides_of_an_escalation_resume_the_same_run(tmp_path: Path) -> None:
    ref = SPTCPace(valley_env(), seed=2, escalate_after=500).learn(2500)
    ck = tmp_path / "ck.zip"
    copies: list[Path] = []
    seen: set[int] = set()

    def keep(_agent: SPTCPace) -> None:
        if ck.exists() and ck.stat().st_mtime_ns not in seen:
            seen.add(ck.stat().st_mtime_ns)
            copies.append(Path(shutil.copy(ck, tmp_path / f"copy{len(copies)}.zip")))

    SPTCPace(valley_env(), seed=2, escalate_after=500).learn(
        2500, callback=keep, checkpoint_every=300, checkpoint_path=ck
    )
    intervals = set()
    for c in copies:
        resumed = SPTCPace.load_checkpoint(c, env=valley_env())
        intervals.add(resumed.interval)
        resumed.learn(resumed.target_timesteps - resumed.num_timesteps, reset_num_timesteps=False)
        assert_same(ref, resumed)
    assert 1 in intervals and len(intervals) >= 2


@pytest.mark.parametrize(
    ("key", "value"), [("interval", 3.5), ("interval", 64), ("interval", True), ("level_mark", [1])]
)
def test_a_corrupt_interval_is_one_line(tmp_path: Path, key: str, value: object) -> None:
    agent = SPTCPace(valley_env(), seed=1, escalate_after=500).learn(2500)
    path = agent.save(tmp_path / "m.zip")

    def edit(meta: dict[str, Any]) -> None:
        meta[key] = value

    bad = _rewrite(path, tmp_path / "bad.zip", edit)
    with pytest.raises(SaveFileError, match=rf"metadata.json {key} ") as info:
        SPTCPace.load(bad, env=valley_env())
    assert "\n" not in str(info.value)


def test_files_without_the_fields_load_as_before(tmp_path: Path) -> None:
    agent = SPTCPace(point_env(), seed=3, decision_interval=2).learn(1500)
    path = agent.save(tmp_path / "m.zip")

    def edit(meta: dict[str, Any]) -> None:
        del meta["interval"], meta["level_mark"]
        del meta["config"]["escalate_after"], meta["config"]["max_decision_interval"]

    back = SPTCPace.load(_rewrite(path, tmp_path / "old.zip", edit), env=point_env())
    assert back.interval == 2 and back.config.escalate_after == 0
    obs = probe_obs(agent, 10)
    np.testing.assert_array_equal(agent.predict(obs)[0], back.predict(obs)[0])
