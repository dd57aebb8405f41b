"""SPT-CPACE's deploy-time reach look-ahead (:mod:`spt_dgpq.learner._cpace_reach`).

Pins the search against a brute-force enumeration of every action sequence under the same
learned model, how the deployed values use it (raised to ``gamma^(k - 1)``, ties to the
deepest predicted state in the target, off with ``reach_depth=0`` and for the optimistic
deploy), and that files saved before it existed deploy as they did.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from itertools import product
from pathlib import Path

import numpy as np
import pytest

from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.learner import _cpace_deploy, _cpace_reach
from spt_dgpq.learner.cpace import SPTCPace
from spt_dgpq.learner.cpace_state import compact_state
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask


def corridor_env() -> ReachAvoidEnv:
    """A 2-D damped point, a ball between start and a Union target (no exact revisits)."""
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -0.3], [-0.8, 0.3]),
        target=Union([Box([0.8, -0.3], [1.0, 0.3]), Ball([0.9, 0.6], 0.15)]),
        unsafe=Ball([0.0, 0.0], 0.25),
        horizon=30,
    )
    system = LinearSystem(np.array([[-0.4, 0.3], [0.0, -0.2]]), np.eye(2), 0.1)
    return ReachAvoidEnv(system, task, [[1, 0], [0, 1], [-1, 0], [0, -1]])


@pytest.fixture(scope="module")
def agent() -> SPTCPace:
    return SPTCPace(corridor_env(), seed=4).learn(3000)


def obs_of(agent: SPTCPace, states: np.ndarray) -> np.ndarray:
    extra = agent.obs_dim - states.shape[1]
    return np.hstack([states, np.zeros((states.shape[0], extra))])


def signed(task_set: object, xr: np.ndarray) -> float:
    return float(task_set.distance(xr[None])[0])  # type: ignore[attr-defined]


def brute_force(agent: SPTCPace, x: np.ndarray, depth: int, kappa: float) -> np.ndarray:
    """Fewest steps into the target per first action, every sequence enumerated (no merging)."""
    s = compact_state(agent.buffers, agent.n)
    X, Y, act = s["X"], s["Y"], s["act"]
    st = agent.settings
    assert st is not None
    task = agent.inner.task
    best = np.zeros(agent.n_actions, np.int64)
    for k in range(1, depth + 1):
        for seq in product(range(agent.n_actions), repeat=k):
            if 0 < best[seq[0]] <= k:
                continue
            p, slack, ok = x.copy(), 0.0, True
            for i, b in enumerate(seq):
                dist = np.abs(X - p).sum(axis=1)
                dist[(act != b) | (dist > st.R)] = np.inf
                j = int(np.argmin(dist))
                if not np.isfinite(dist[j]) or s["done"][j] >= 2:
                    ok = False
                    break
                p = p + Y[j] - X[j]
                slack += (kappa * dist[j]) ** 2
                xr = p * st.unit + st.offset
                if signed(task.unsafe, xr) <= task.safety_margin + np.sqrt(slack):
                    ok = False
                    break
                if signed(task.target, xr) <= 0 and i < k - 1:
                    ok = False  # reached earlier: counted at that depth
                    break
            if ok and signed(task.target, p * st.unit + st.offset) <= 0:
                best[seq[0]] = k
    return best


def test_reach_depths_equal_brute_force(agent: SPTCPace) -> None:
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.uniform(0.2, 1.0, 60), rng.uniform(-0.6, 0.8, 60)])
    assert agent.settings is not None
    found = 0
    for kappa in (0.0, agent.model_error_rate()):
        for x in agent.features(obs_of(agent, states)):
            steps = np.zeros(agent.n_actions, np.int64)
            inside = np.empty(agent.n_actions)
            _cpace_reach.reach_depths(
                *agent._fb,
                agent.par,
                x,
                3,
                *agent._reach_sets,  # type: ignore[misc]
                agent.inner.task.safety_margin,
                kappa,
                agent.settings.offset,
                agent.settings.unit,
                10_000,
                steps,
                inside,
            )
            np.testing.assert_array_equal(steps, brute_force(agent, x, 3, kappa))
            assert np.all((inside <= 0) == (steps > 0))
            found += int((steps > 0).sum())
    assert found > 50


def test_deployed_values_are_raised_to_the_value_of_reaching(agent: SPTCPace) -> None:
    rng = np.random.default_rng(2)
    obs = obs_of(agent, np.column_stack([rng.uniform(0.4, 1.0, 80), rng.uniform(-0.5, 0.7, 80)]))
    off = dataclasses.replace(agent.config, reach_depth=0)
    raised = 0
    for o in obs:
        x = agent.features(o)
        _, ol = agent.values(o)
        up = _cpace_deploy.reach_lower(agent, x, ol)
        steps = brute_force(agent, x, 3, agent.model_error_rate())
        assert np.all(up >= ol)
        reach = steps > 0
        np.testing.assert_array_equal(up[~reach], ol[~reach])
        want = np.maximum(ol, agent.gamma ** (steps - 1.0))
        np.testing.assert_allclose(up[reach], want[reach], rtol=0, atol=1e-9)
        raised += int((up > ol).sum())
        old, agent.config = agent.config, off
        try:
            np.testing.assert_array_equal(_cpace_deploy.reach_lower(agent, x, ol), ol)
        finally:
            agent.config = old
    assert raised > 10


def test_ties_go_to_the_deepest_predicted_state(agent: SPTCPace) -> None:
    rng = np.random.default_rng(3)
    obs = obs_of(agent, np.column_stack([rng.uniform(0.5, 1.0, 200), rng.uniform(-0.5, 0.7, 200)]))
    assert agent.settings is not None
    ties = 0
    for o in obs:
        x = agent.features(o)
        _, ol = agent.values(o)
        steps = np.zeros(agent.n_actions, np.int64)
        inside = np.empty(agent.n_actions)
        _cpace_reach.reach_depths(
            *agent._fb,
            agent.par,
            x,
            3,
            *agent._reach_sets,  # type: ignore[misc]
            agent.inner.task.safety_margin,
            _cpace_deploy._kappas(agent)[0],
            agent.settings.offset,
            agent.settings.unit,
            agent.config.reach_nodes,
            steps,
            inside,
        )
        up = _cpace_deploy.reach_lower(agent, x, ol)
        k = steps[steps > 0].min() if steps.any() else 0
        tied = np.flatnonzero((steps == k) & (ol < agent.gamma ** (k - 1.0))) if k else []
        if len(tied) > 1:
            ties += 1
            assert int(np.argmax(up[tied])) == int(np.argmin(inside[tied]))
    assert ties > 0


def test_predict_takes_a_one_step_reach_and_stays_the_greedy_choice(agent: SPTCPace) -> None:
    rng = np.random.default_rng(4)
    obs = obs_of(agent, np.column_stack([rng.uniform(0.5, 0.8, 40), rng.uniform(-0.3, 0.3, 40)]))
    for o in obs:
        v = agent.policy_values(o)
        assert int(agent.predict(o)[0]) == int(np.flatnonzero(v >= v.max())[0])


def test_optimistic_deploy_ignores_the_look_ahead(agent: SPTCPace) -> None:
    opt = dataclasses.replace(agent.config, deploy="optimistic")
    old, agent.config = agent.config, opt
    try:
        o = obs_of(agent, np.array([[0.7, 0.0]]))[0]
        _, ol = agent.values(o)
        np.testing.assert_array_equal(_cpace_deploy.reach_lower(agent, agent.features(o), ol), ol)
    finally:
        agent.config = old


def test_a_save_without_reach_depth_deploys_as_before(agent: SPTCPace, tmp_path: Path) -> None:
    path = agent.save(tmp_path / "m.zip")
    assert SPTCPace.load(path, env=agent.env).config.reach_depth == agent.config.reach_depth == 3
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read("metadata.json"))
        arrays = zf.read("arrays.npz")
    meta["config"].pop("reach_depth")
    old = tmp_path / "old.zip"
    with zipfile.ZipFile(old, "w") as zf:
        zf.writestr("metadata.json", json.dumps(meta))
        zf.writestr("arrays.npz", arrays)
    loaded = SPTCPace.load(old, env=agent.env)
    assert loaded.config.reach_depth == 0
    o = obs_of(agent, np.array([[0.7, 0.1]]))[0]
    _, ol = loaded.values(o)
    np.testing.assert_array_equal(_cpace_deploy.reach_lower(loaded, loaded.features(o), ol), ol)


def test_no_look_ahead_without_ball_box_sets() -> None:
    class Odd:
        """A target of a kind the look-ahead does not know (a Box behind a wrapper)."""

        def __init__(self, box: Box) -> None:
            self._box = box

        def __getattr__(self, name: str) -> object:
            return getattr(self._box, name)

    env = corridor_env()
    task = env.task
    odd = ReachAvoidTask(
        Box([-1.0, -0.3], [-0.8, 0.3]), Odd(Box([0.8, -0.3], [1.0, 0.3])), task.unsafe, horizon=30
    )
    a = SPTCPace(ReachAvoidEnv(env.dynamics, odd, env.actions), seed=0)
    assert a._reach_sets is None


def test_a_step_the_data_says_collides_is_never_taken(agent: SPTCPace) -> None:
    """At a stored collision's own state, its action is not raised, whatever the model says."""
    s = compact_state(agent.buffers, agent.n)
    hits = np.flatnonzero(s["done"] == 2)
    assert hits.size > 0
    assert agent.settings is not None
    for j in hits[:40]:
        steps = np.zeros(agent.n_actions, np.int64)
        inside = np.empty(agent.n_actions)
        _cpace_reach.reach_depths(
            *agent._fb,
            agent.par,
            s["X"][j].copy(),
            3,
            *agent._reach_sets,  # type: ignore[misc]
            agent.inner.task.safety_margin,
            0.0,
            agent.settings.offset,
            agent.settings.unit,
            1000,
            steps,
            inside,
        )
        assert steps[s["act"][j]] == 0
