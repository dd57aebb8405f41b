"""SPT-CPACE's ``decision_interval``: decisions that hold their action for ``k`` steps.

Pinned: each stored transition spans ``k`` environment steps of one action with the
discounted sum of their rewards; training counts environment steps; ``predict`` holds a
decision through its ``state`` (SB3's recurrent contract) and decides afresh without one;
one seed gives one run; save / load keeps the interval; and on a valley car that must back
up the other slope first (the mountain car's shape), deciding every 4 steps finds the
target within a fixed budget and deploys it on held-out starts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.envs import ReachAvoidEnv
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.config import CPaceConfig
from spt_dgpq.learner.cpace.kernels import sweep as K
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask
from tests.learner.cpace.test_agent import assert_same, point_env, probe_obs


class ValleyCar:
    """A car in the valley ``height = sin(3 x) / 3`` whose thrust cannot climb the right slope.

    State ``(x, v)``; control ``u`` in ``{-1, 0, 1}`` (thrust ``0.001 u``); gravity pulls with
    ``0.0025 cos(3 x)``; the speed is clipped to ``|v| <= 0.07`` and the position to
    ``[-1.2, 0.6]`` (an inelastic wall on the left). It must swing back first.
    """

    state_dim = 2
    control_dim = 1
    dt = 1.0

    def step_batch(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        pos, vel = x[:, 0], x[:, 1]
        vel = np.clip(vel + 0.001 * u[:, 0] - 0.0025 * np.cos(3.0 * pos), -0.07, 0.07)
        pos = np.clip(pos + vel, -1.2, 0.6)
        vel = np.where((pos <= -1.2) & (vel < 0.0), 0.0, vel)
        return np.stack([pos, vel], axis=1)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        out: np.ndarray = self.step_batch(np.asarray(x, float)[None], np.asarray(u, float)[None])[0]
        return out


def valley_env() -> ReachAvoidEnv:
    task = ReachAvoidTask(
        initial_set=Box([-0.6, 0.0], [-0.4, 0.0]),
        target=Box([0.5, 0.0], [0.6, 0.07]),
        unsafe=Ball([-1.0, 0.5], 0.01),  # outside |v| <= 0.07: nothing is unsafe
        horizon=200,
        state_bounds=Box([-1.2, -0.07], [0.6, 0.07]),
    )
    return ReachAvoidEnv(ValleyCar(), task, [-1.0, 0.0, 1.0])


def integrator_env(horizon: int = 12, target_at: float = 9.0) -> ReachAvoidEnv:
    """``x' = x + u`` on a line: a decision's displacement is exactly ``k u``."""
    from spt_dgpq.envs import LinearSystem

    task = ReachAvoidTask(
        initial_set=Box([0.0], [0.5]),
        target=Box([target_at], [target_at + 1.0]),
        unsafe=Ball([-50.0], 0.5),
        horizon=horizon,
    )
    return ReachAvoidEnv(LinearSystem(np.zeros((1, 1)), np.ones((1, 1)), 1.0), task, [-1.0, 1.0])


# --------------------------------------------------------------------------- config


def test_the_interval_is_validated_and_defaults_to_every_step() -> None:
    assert CPaceConfig().decision_interval == 1
    for bad in (0, -2, 1.5, "4"):
        with pytest.raises(ConfigError, match="decision_interval"):
            CPaceConfig(decision_interval=bad)  # type: ignore[arg-type]


def test_the_learner_discounts_a_decision_by_gamma_to_the_k() -> None:
    agent = SPTCPace(integrator_env(), seed=0, decision_interval=3)
    assert agent.step_gamma == pytest.approx(0.95)
    assert agent.gamma == pytest.approx(0.95**3)
    assert agent.decision_interval == 3


# --------------------------------------------------------------------------- training


def test_a_stored_decision_spans_k_steps_of_one_action() -> None:
    env = integrator_env(target_at=90.0)
    agent = SPTCPace(env, seed=1, decision_interval=3).learn(600)
    assert agent.num_timesteps == agent.stats.timesteps == 600
    G, _ = K.views_py(*agent._fb)
    st = agent.settings
    assert st is not None and agent.n > 0
    x = np.asarray(G.X[: agent.n, 0]) * st.unit[0] + st.offset[0]
    y = np.asarray(G.Y[: agent.n, 0]) * st.unit[0] + st.offset[0]
    a = np.asarray(G.act[: agent.n])
    done = np.asarray(G.done[: agent.n])
    full = done == 0  # a decision that ended the episode holds fewer steps
    u = np.where(a == 0, -1.0, 1.0)
    np.testing.assert_allclose((y - x)[full], 3.0 * u[full], atol=1e-5)  # float32 obs
    # 600 steps in episodes of 12 steps: 4 decisions each, none cut short by the horizon
    assert agent.n == 600 // 3


def test_a_decision_cut_short_by_the_horizon_is_not_stored() -> None:
    env = integrator_env(horizon=10, target_at=90.0)  # never reached: no escalation here
    agent = SPTCPace(env, seed=1, decision_interval=3, escalate_after=0).learn(600)
    # 60 episodes of 10 steps: 3 full decisions and one of a single step each
    assert agent.n == 60 * 3


def test_a_decision_that_reaches_the_target_is_stored_with_the_discounted_rewards() -> None:
    env = integrator_env(horizon=40)
    agent = SPTCPace(env, seed=2, decision_interval=4).learn(3000)
    G, _ = K.views_py(*agent._fb)
    done = np.asarray(G.done[: agent.n])
    assert (done == 1).any()
    rew = np.asarray(G.rew[: agent.n])
    # a reaching decision is worth the reach reward at its step, discounted within it
    assert np.all(rew[done == 1] > 0.95**3 - 1e-9)


def test_a_callback_may_stop_training_inside_a_decision() -> None:
    env = integrator_env(target_at=90.0)
    agent = SPTCPace(env, seed=1, decision_interval=3).learn(300)
    n = agent.n
    agent.learn(2, callback=lambda a: False, reset_num_timesteps=False)  # stops after step 1
    assert agent.num_timesteps == 301 and agent.n == n  # the cut decision is not stored
    agent.learn(299, reset_num_timesteps=False)
    assert agent.num_timesteps == 600 and agent.n > n


def test_one_seed_one_run() -> None:
    a = SPTCPace(point_env(), seed=4, decision_interval=2).learn(1500)
    b = SPTCPace(point_env(), seed=4, decision_interval=2).learn(1500)
    assert_same(a, b)


def test_save_load_keeps_the_interval_and_the_policy(tmp_path: Path) -> None:
    agent = SPTCPace(point_env(), seed=5, decision_interval=3).learn(1500)
    path = agent.save(tmp_path / "model.zip")
    back = SPTCPace.load(path, env=point_env())
    assert back.config.decision_interval == 3
    obs = probe_obs(agent, 10)
    np.testing.assert_array_equal(agent.predict(obs)[0], back.predict(obs)[0])


# --------------------------------------------------------------------------- predict


def test_predict_holds_a_decision_through_its_state() -> None:
    agent = SPTCPace(point_env(), seed=6, decision_interval=3).learn(1500)
    obs = probe_obs(agent, 7)
    fresh, _ = agent.predict(obs)
    acts, state = agent.predict(obs[0])
    assert int(acts) == int(fresh[0]) and state is not None and state.tolist() == [int(acts), 2]
    # the same decision for the next two steps whatever is observed, then a fresh one
    for left in (1, 0):
        a2, state = agent.predict(obs[3], state=state, episode_start=False)
        assert int(a2) == int(acts) and int(state[1]) == left
    a3, state = agent.predict(obs[3], state=state)
    assert int(a3) == int(fresh[3]) and int(state[1]) == 2
    # an episode start decides now; a batch keeps one state per row
    a4, _ = agent.predict(obs[5], state=np.array([int(acts), 2]), episode_start=True)
    assert int(a4) == int(fresh[5])
    batch, bstate = agent.predict(obs)
    assert bstate is not None and bstate.shape == (7, 2)
    np.testing.assert_array_equal(batch, fresh)


def test_a_decision_every_step_returns_no_state() -> None:
    agent = SPTCPace(point_env(), seed=6).learn(800)
    assert agent.predict(probe_obs(agent, 3))[1] is None


@pytest.mark.parametrize(
    "state",
    [np.zeros(3, dtype=np.int64), np.array([0.0, 1.0]), np.array([9, 1]), np.array([0, -1]), "x"],
)
def test_a_malformed_state_is_one_clear_error(state: object) -> None:
    agent = SPTCPace(point_env(), seed=6, decision_interval=2).learn(800)
    with pytest.raises(ConfigError, match=r"^state: "):
        agent.predict(probe_obs(agent, 1)[0], state=state)


# --------------------------------------------------------------------------- exploration


def test_deciding_every_4_steps_finds_a_target_that_lies_behind_a_back_swing() -> None:
    env = valley_env()
    agent = SPTCPace(env, seed=0, decision_interval=4).learn(20_000)
    assert agent.stats.successes >= 10
    res = evaluate(agent, valley_env(), n_episodes=20, seed=123)
    assert res.success_rate >= 0.9 and res.collision_rate == 0.0
    assert res.mean_reach_time < 140  # the fastest way takes about 100 steps


# --------------------------------------------------------------------------- safety


@pytest.mark.parametrize("compiled", [False, True])
def test_a_held_decision_is_checked_between_its_ends(compiled: bool) -> None:
    """The shield and the look-aheads test the chord of a ``k``-step decision, not its end only."""
    from spt_dgpq.learner.cpace.kernels import shield as S

    move = S._unsafe_move if compiled else S.PYTHON["_unsafe_move"]
    balls = np.array([[2.0, 0.0, 0.5]])  # a ball of radius 0.5 at (2, 0)
    boxes = np.zeros((0, 4))
    scale = (np.zeros(2), np.ones(2))
    x = np.array([0.0, 0.0])

    def unsafe(end: list[float], sub: int, margin: float = 0.1) -> bool:
        x1 = np.array(end)  # the features are the raw states here
        return bool(move(x, x1, x1.copy(), sub, scale, balls, boxes, margin))

    assert not unsafe([4.0, 0.0], 1)  # one step: its end only
    assert unsafe([4.0, 0.0], 4)  # four steps pass (2, 0) on the way
    assert not unsafe([4.0, 3.0], 4)  # the chord stays 1 away from the ball
    assert unsafe([2.0, 0.4], 1, 0.0)  # an end inside
