"""Hostile envs at the learners' door: what they cannot learn from is refused up front.

Each case is one found by trying the library as a hostile user would:

* an observation- or reward-changing Gymnasium wrapper (``NormalizeObservation``,
  ``TransformReward``, ...) around the env was accepted, and learning silently degraded (43 %
  held-out success instead of 100 %): the learners read the task's own state and reward, so
  such a wrapper is a one-line ConfigError naming it; wrappers that only validate, limit,
  record or render still work, and a plain ``gym.Wrapper`` is checked at every reset;
* a 50-D task gave a numba ``TypingError`` in SPT-CPACE and a 14-D one made ``learn(400)``
  run for minutes without a word: SPT-CPACE now refuses states beyond 12-D up front, and
  warns (``CostWarning``, a ``UserWarning``) with the expected cost where training is slow
  or large;
* 10,000 actions made SPT-CPACE's ``learn(300)`` run for minutes: a full hash table made
  its probe loop forever; SPT-DGPQ's GPs (one per action) beyond the machine's memory, and
  an SPT-CPACE ``learn`` whose buffers cannot fit, are one-line errors before anything runs.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import wrappers as W

from spt_dgpq import SPTDGPQ, Ball, Box, ConfigError, LinearSystem, ReachAvoidEnv, SPTCPace
from spt_dgpq.learner import CostWarning
from spt_dgpq.learner.common.limits import physical_memory
from spt_dgpq.learner.dgpq.config import step_cost
from spt_dgpq.tasks import ReachAvoidTask

MOTOR = "spt_dgpq/DCMotor-v0"
LEARNERS = [SPTCPace, SPTDGPQ]
LABELS = {SPTCPace: "SPT-CPACE", SPTDGPQ: "SPT-DGPQ"}


def linear_env(d: int, n_actions: int | None = None, horizon: int = 40) -> ReachAvoidEnv:
    """A ``d``-D integrator from one corner box to the other (``2 d`` unit pushes by default)."""
    task = ReachAvoidTask(
        initial_set=Box([-1.0] * d, [-0.8] * d),
        target=Box([0.8] * d, [1.0] * d),
        unsafe=Ball([5.0] * d, 0.5),
        horizon=horizon,
    )
    if n_actions is None:
        controls = 4.0 * np.concatenate([np.eye(d), -np.eye(d)])
    else:
        angle = np.linspace(0.0, 2.0 * np.pi, n_actions, endpoint=False)
        controls = 4.0 * np.c_[np.cos(angle), np.sin(angle), np.zeros((n_actions, d - 2))]
    return ReachAvoidEnv(LinearSystem(np.zeros((d, d)), np.eye(d), 0.1), task, controls)


# ---------------------------------------------------------------------------- wrappers
class ScaledReset(gym.Wrapper[Any, Any, Any, Any]):
    """A plain wrapper that rescales the reset observation (as a hand-made normaliser would)."""

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs * 2.0, info


class Padded(gym.Wrapper[Any, Any, Any, Any]):
    """A plain wrapper that declares another observation space."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        n = env.observation_space.shape[0]  # type: ignore[index]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n + 1,), np.float32)


class StepCounter(gym.Wrapper[Any, Any, Any, Any]):
    """A plain wrapper that only watches (a monitor, a logger)."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        self.steps = 0

    def step(self, action: Any) -> Any:
        self.steps += 1
        return self.env.step(action)


def _obs_space(env: gym.Env[Any, Any]) -> gym.spaces.Box:
    space = env.observation_space
    assert isinstance(space, gym.spaces.Box)
    return space


#: (wrapper name, what it changes, factory)
CHANGING: list[tuple[str, str, Callable[[gym.Env[Any, Any]], gym.Env[Any, Any]]]] = [
    ("NormalizeObservation", "observations", W.NormalizeObservation),
    (
        "TransformObservation",
        "observations",
        lambda e: W.TransformObservation(e, lambda o: o * 2.0, _obs_space(e)),
    ),
    ("FlattenObservation", "observations", W.FlattenObservation),
    ("DtypeObservation", "observations", lambda e: W.DtypeObservation(e, np.float64)),
    ("TransformReward", "rewards", lambda e: W.TransformReward(e, lambda r: 10.0 * float(r))),
    ("ClipReward", "rewards", lambda e: W.ClipReward(e, -1.0, 1.0)),
    ("NormalizeReward", "rewards", W.NormalizeReward),
    ("FrameStackObservation", "observations", lambda e: W.FrameStackObservation(e, 2)),
]


@pytest.mark.parametrize("cls", LEARNERS)
@pytest.mark.parametrize(("name", "what", "wrap"), CHANGING, ids=[c[0] for c in CHANGING])
def test_a_wrapper_that_changes_observations_or_rewards_is_refused(
    cls: Any, name: str, what: str, wrap: Callable[[gym.Env[Any, Any]], gym.Env[Any, Any]]
) -> None:
    message = (
        f"^env: {name} changes the {what}, but {LABELS[cls]} reads the task's own state and "
        f"reward; pass the env without {name}$"
    )
    with pytest.raises(ConfigError, match=message):
        cls(wrap(gym.make(MOTOR)), seed=0)


@pytest.mark.parametrize("cls", LEARNERS)
def test_a_wrapper_under_harmless_ones_is_found(cls: Any) -> None:
    env = W.RecordEpisodeStatistics(W.TimeLimit(W.NormalizeObservation(gym.make(MOTOR)), 100))
    with pytest.raises(ConfigError, match=r"^env: NormalizeObservation changes the observations"):
        cls(env, seed=0)


@pytest.mark.parametrize("cls", LEARNERS)
def test_an_action_wrapper_is_refused(cls: Any) -> None:
    message = (
        f"^env: StickyAction changes the actions, but {LABELS[cls]} picks the task's own "
        "actions; pass the env without StickyAction$"
    )
    with pytest.raises(ConfigError, match=message):
        cls(W.StickyAction(gym.make(MOTOR), 0.25), seed=0)


@pytest.mark.parametrize("cls", LEARNERS)
def test_a_plain_wrapper_with_another_observation_space_is_refused(cls: Any) -> None:
    with pytest.raises(ConfigError, match=r"^env: Padded changes the observation or action space"):
        cls(Padded(gym.make(MOTOR)), seed=0)


@pytest.mark.parametrize("cls", LEARNERS)
def test_a_plain_wrapper_that_changes_the_reset_observation_is_refused(cls: Any) -> None:
    agent = cls(ScaledReset(gym.make(MOTOR)), seed=0)
    message = (
        f"^env: ScaledReset returned an observation at a reset that is not the task's state, "
        f"but {LABELS[cls]} reads the task's own state and reward; pass the env without "
        "ScaledReset$"
    )
    with pytest.raises(ConfigError, match=message):
        agent.learn(10)
    assert agent.num_timesteps == 0


#: Wrappers that only validate, limit the episode or watch: (id, factory).
WATCHING: list[tuple[str, Callable[[gym.Env[Any, Any]], gym.Env[Any, Any]]]] = [
    ("TimeLimit", lambda e: W.TimeLimit(e, 10_000)),
    ("OrderEnforcing", W.OrderEnforcing),
    ("PassiveEnvChecker", W.PassiveEnvChecker),
    ("RecordEpisodeStatistics", W.RecordEpisodeStatistics),
    ("stacked", lambda e: W.RecordEpisodeStatistics(W.TimeLimit(e, 10_000))),
    ("plain", StepCounter),
]


@pytest.mark.parametrize("cls", LEARNERS)
@pytest.mark.parametrize("wrap", [w for _, w in WATCHING], ids=[n for n, _ in WATCHING])
def test_wrappers_that_only_watch_train_as_the_bare_env_does(
    cls: Any, wrap: Callable[[gym.Env[Any, Any]], gym.Env[Any, Any]]
) -> None:
    bare = cls(gym.make(MOTOR), seed=3).learn(400)
    wrapped = cls(wrap(gym.make(MOTOR)), seed=3).learn(400)
    clock = ("time/wall_s", "time/compile_s", "time/steps_per_s")
    stats = [{k: v for k, v in a.get_stats().items() if k not in clock} for a in (bare, wrapped)]
    assert stats[0] == stats[1]
    probes = np.random.default_rng(1).uniform(-1.0, 1.0, (20, bare.obs_dim))
    assert np.array_equal(wrapped.predict(probes)[0], bare.predict(probes)[0])


def test_sb3_monitor_is_accepted(tmp_path: Path) -> None:
    monitor = pytest.importorskip("stable_baselines3.common.monitor")
    for cls in LEARNERS:
        env = monitor.Monitor(gym.make(MOTOR), str(tmp_path / cls.__name__))
        assert cls(env, seed=0).learn(200).num_timesteps == 200


def test_record_video_is_accepted(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    env = W.RecordVideo(
        gym.make(MOTOR, render_mode="rgb_array"), str(tmp_path), episode_trigger=lambda _: False
    )
    assert SPTCPace(env, seed=0).learn(100).num_timesteps == 100


# ---------------------------------------------------------------------------- sizes
@pytest.mark.parametrize("d", [13, 14, 50])
def test_spt_cpace_refuses_a_state_beyond_12_dimensions(d: int) -> None:
    message = (
        rf"^env: SPT-CPACE supports states of at most 12 dimensions \(got {d}\): its "
        r"neighbour search scans the 3\^d grid cells around a state, .* use SPT-DGPQ$"
    )
    with pytest.raises(ConfigError, match=message):
        SPTCPace(linear_env(d, 4), seed=0)


def test_spt_dgpq_takes_the_50_d_task() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", CostWarning)
        agent = SPTDGPQ(linear_env(50, 4), seed=0).learn(200)
    assert agent.num_timesteps == 200


@pytest.mark.parametrize(
    ("d", "n_actions", "what"),
    [(10, None, "a 10-D state with 20 actions"), (2, 10_000, "a 2-D state with 10000 actions")],
)
def test_a_costly_spt_cpace_task_is_warned_up_front(
    d: int, n_actions: int | None, what: str
) -> None:
    message = (
        rf"^SPT-CPACE: {what} costs about [\d.]+ (ms|s) and [\d.]+ [kMG]?B per training step "
        r"\(learn\(40_000\): about [\d.]+ (min|h|days) and [\d.]+ [kMGT]?B\); fewer state "
        "dimensions or actions cost less$"
    )
    with pytest.warns(CostWarning, match=message) as record:
        SPTCPace(linear_env(d, n_actions), seed=0)
    assert issubclass(CostWarning, UserWarning)
    assert record[0].filename == __file__  # points at the caller's line


def test_a_costly_spt_dgpq_task_is_warned_up_front() -> None:
    message = (
        r"^SPT-DGPQ: a 3-D observation with 10000 actions costs about [\d.]+ ms per training "
        r"step \(learn\(40_000\): about [\d.]+ min\) and its 10000 GPs \(one per action, budget "
        r"100\) take [\d.]+ GB; fewer actions or observation components, or a smaller budget, "
        "cost less$"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", CostWarning)  # stops before the 4 GB of GPs
        with pytest.raises(CostWarning, match=message):
            SPTDGPQ(linear_env(2, 10_000), seed=0)


@pytest.mark.parametrize("cls", LEARNERS)
@pytest.mark.parametrize(
    "env_id", [MOTOR, "spt_dgpq/AircraftPitch-v0", "spt_dgpq/InvertedPendulum-v0"]
)
def test_the_benchmarks_are_not_warned(cls: Any, env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", CostWarning)
        cls(gym.make(env_id), seed=0)


def test_spt_dgpq_refuses_gps_beyond_the_machine_memory() -> None:
    n_actions = 200_000
    total = physical_memory()
    if total is None or step_cost(3, n_actions, 100)[1] <= total:
        pytest.skip("needs a machine with less memory than 200,000 GPs take (~85 GB)")
    message = (
        r"^env: SPT-DGPQ's 200000 GPs \(one per action, budget 100\) and tables need about "
        r"[\d.]+ GB, more than this machine's [\d.]+ GB of memory; use fewer actions or a "
        "smaller budget$"
    )
    with pytest.raises(ConfigError, match=message):
        SPTDGPQ(linear_env(2, n_actions), seed=0)


def test_spt_dgpq_refuses_a_budget_beyond_the_machine_memory() -> None:
    total = physical_memory()
    if total is None or step_cost(7, 6, 1_000_000)[1] <= total:
        pytest.skip("needs a machine with less memory than 6 GPs of budget 10^6 take (~240 TB)")
    with pytest.raises(ConfigError, match=r"^budget: SPT-DGPQ's 6 GPs \(one per action, budget"):
        SPTDGPQ(gym.make(MOTOR), seed=0, budget=1_000_000)


def test_spt_cpace_refuses_a_learn_whose_buffers_cannot_fit() -> None:
    if physical_memory() is None:
        pytest.skip("the OS does not tell the physical memory")
    agent = SPTCPace(gym.make(MOTOR), seed=0)
    message = (
        r"^total_timesteps: SPT-CPACE's buffers for 1000000000001 samples of \d+ actions need "
        r"about [\d.]+ [GTP]?B, more than this machine's [\d.]+ [GT]B of memory; learn fewer "
        "steps or use fewer actions$"
    )
    with pytest.raises(ConfigError, match=message):
        agent.learn(10**12)
    assert agent.num_timesteps == 0  # refused before anything ran


def test_spt_cpace_with_many_actions_finishes() -> None:
    # a sample adds up to one hash key per action: with 1000 actions the table, grown once by
    # four, filled up and the open-addressing probe looped forever (a compiled loop: only a
    # separate process can be timed out)
    code = textwrap.dedent(
        """
        import warnings
        import numpy as np
        from spt_dgpq import Ball, Box, LinearSystem, ReachAvoidEnv, SPTCPace
        from spt_dgpq.tasks import ReachAvoidTask
        warnings.simplefilter("ignore")
        task = ReachAvoidTask(Box([-1.0, -1.0], [-0.8, -0.8]), Box([0.8, 0.8], [1.0, 1.0]),
                              Ball([5.0, 5.0], 0.5), 5)
        angle = np.linspace(0.0, 2.0 * np.pi, 1000, endpoint=False)
        env = ReachAvoidEnv(LinearSystem(np.zeros((2, 2)), np.eye(2), 0.1), task,
                            4.0 * np.c_[np.cos(angle), np.sin(angle)])
        agent = SPTCPace(env, seed=0).learn(15)
        assert 2 * int(agent.buffers["hcount"][0]) <= agent.hash_slots
        print(agent.n)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=180, check=True
    )
    assert int(out.stdout.split()[-1]) > 0
