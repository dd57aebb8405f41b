"""SPT-CPACE's deploy shield (:mod:`spt_dgpq.learner.cpace.kernels.shield`).

Pins the model-error rate against a brute-force leave-one-out computation, the inflated
rule's fallback to the margin-only one, and that testing the shield one action at a time
(what :meth:`~spt_dgpq.learner.cpace.agent.SPTCPace.predict` does) gives exactly the greedy
action on :meth:`~spt_dgpq.learner.cpace.agent.SPTCPace.policy_values`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.learner.cpace import deploy as _cpace_deploy
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.kernels import shield as _cpace_shield
from spt_dgpq.learner.cpace.kernels.sweep import views_py
from spt_dgpq.learner.cpace.state import compact_state
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask

TASKS = Path(__file__).resolve().parents[3] / "benchmarks" / "tasks"


def corridor_env() -> ReachAvoidEnv:
    """A 2-D damped point whose direct path passes a ball: the shield has work to do."""
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -0.3], [-0.8, 0.3]),
        target=Box([0.8, -0.3], [1.0, 0.3]),
        unsafe=Ball([0.0, 0.0], 0.25),
        horizon=30,
    )
    system = LinearSystem(np.array([[-0.4, 0.3], [0.0, -0.2]]), np.eye(2), 0.1)
    return ReachAvoidEnv(system, task, [[1, 0], [0, 1], [-1, 0], [0, -1]])


@pytest.fixture(scope="module")
def agent() -> SPTCPace:
    return SPTCPace(corridor_env(), seed=4).learn(3000)


def obs_of(agent: SPTCPace, states: np.ndarray) -> np.ndarray:
    """Observations of raw states (the extra observation components zero)."""
    extra = agent.obs_dim - states.shape[1]
    return np.hstack([states, np.zeros((states.shape[0], extra))])


def brute_force_rates(
    agent: SPTCPace, stride: int, model_step: Callable[..., np.ndarray]
) -> np.ndarray:
    """Leave-one-out error rates in plain numpy (all pairs), as ``error_rates`` defines them."""
    s = compact_state(agent.buffers, agent.n)
    X, Y, act, done = s["X"], s["Y"], s["act"], s["done"]
    assert agent.settings is not None
    unit, R = agent.settings.unit, agent.settings.R
    out = []
    for j in range(0, agent.n, stride):
        if done[j] == 3:
            out.append(np.nan)
            continue
        dist = np.abs(X - X[j]).sum(axis=1)
        dist[(act != act[j]) | (dist > R)] = np.inf
        dist[j] = np.inf
        k = int(np.argmin(dist))
        if not np.isfinite(dist[k]) or dist[k] <= 0 or done[k] == 3:
            out.append(np.nan)
            continue
        err = (Y[j] - model_step(agent, s, X[j], k)) * unit
        out.append(np.linalg.norm(err) / dist[k])
    return np.array(out)


def slopes_on(agent: SPTCPace) -> bool:
    G, _ = views_py(*agent._fb)
    return bool(G.slope_on[0] > 0)


def rates_of(agent: SPTCPace, stride: int) -> np.ndarray:
    assert agent.settings is not None
    rates = np.empty(-(-agent.n // stride))
    _cpace_shield.error_rates(*agent._fb, agent.par, agent.n, stride, agent.settings.unit, rates)
    return rates


def test_error_rates_equal_brute_force_leave_one_out(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    """With the displacement alone and with the slopes the linear corridor switches on."""
    G, _ = views_py(*agent._fb)
    agent.model_error_rate()
    assert slopes_on(agent)
    on = G.slope_on[0]
    try:
        for flag in (0.0, on):
            G.slope_on[0] = flag
            for stride in (1, 7):
                rates = rates_of(agent, stride)
                want = brute_force_rates(agent, stride, model_step)
                np.testing.assert_allclose(rates, want, rtol=1e-9, atol=1e-12)
                assert np.isfinite(rates).mean() > 0.9
    finally:
        G.slope_on[0] = on


def test_a_linear_plant_gets_its_step_map_as_slopes_and_an_exact_model(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    """For ``x' = Ad x + Bd u`` two same-action displacements differ by ``(Ad - I)(x - x')``:
    the displacement alone errs by up to ``||Ad - I||`` per unit of distance, the fitted
    slopes are ``Ad - I`` in feature units, and with them the model is exact (to the float32
    rounding of the observations it learned from)."""
    inner = agent.inner
    st = agent.settings
    assert st is not None
    Ad = inner.dynamics.Ad  # type: ignore[attr-defined]
    # raw L2 error per L1 feature unit <= ||Ad - I||_2 * max(unit)  (L2 <= L1)
    bound = np.linalg.norm(Ad - np.eye(2), 2) * float(st.unit.max())
    kappa = agent.model_error_rate()
    assert slopes_on(agent)
    G, _ = views_py(*agent._fb)
    J = np.diag(1 / st.unit) @ (Ad - np.eye(2)) @ np.diag(st.unit)
    for b in range(agent.n_actions):
        np.testing.assert_allclose(G.slope[b], J, rtol=0, atol=1e-7)
    assert 0 <= kappa <= 1e-4 * bound
    on = G.slope_on[0]
    G.slope_on[0] = 0.0
    try:
        plain = rates_of(agent, 1)
    finally:
        G.slope_on[0] = on
    assert 0 < np.nanquantile(plain, 0.9) <= bound * (1 + 1e-9)
    # the model's step from any point is the plant's, whatever the distance to the sample
    s = compact_state(agent.buffers, agent.n)
    rng = np.random.default_rng(0)
    for raw in np.column_stack([rng.uniform(-1, 1, 30), rng.uniform(-0.4, 0.4, 30)]):
        x = (raw - st.offset) / st.unit
        for b in range(agent.n_actions):
            k = int(np.flatnonzero(s["act"] == b)[0])  # any sample of b, however far
            got = model_step(agent, s, x, k) * st.unit + st.offset
            want = inner.dynamics.step(raw, inner.actions[b])
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_the_slopes_stay_off_where_they_do_not_cut_the_error_tenfold() -> None:
    """The Dubins car (a nonlinear user Dynamics): its slopes vary over the state space."""
    a = SPTCPace(gym.make("spt_dgpq/Task-v0", task=str(TASKS / "dubins.toml")), seed=0)
    a.learn(3000)
    a.model_error_rate()
    G, _ = views_py(*a._fb)
    assert not slopes_on(a) and not G.slope.any()


def test_model_error_rate_is_cached_until_a_sample_is_added_or_the_buffers_move() -> None:
    a = SPTCPace(corridor_env(), seed=1).learn(800)
    k1 = a.model_error_rate()
    assert a._kappa is not None and a._kappa[:2] == (a.n, k1) and a.model_error_rate() == k1
    assert slopes_on(a)
    a._alloc(2 * a.capacity, a.hash_slots)  # new buffers, the slopes not in them yet
    assert not slopes_on(a)
    assert a.model_error_rate() == k1 and slopes_on(a)
    a.learn(200, reset_num_timesteps=False)
    assert a._kappa is not None and a._kappa[0] != a.n
    assert a.model_error_rate() >= 0 and a._kappa[0] == a.n


def allowed(agent: SPTCPace, x: np.ndarray, kappa: float) -> np.ndarray:
    """The shield's mask ``(A,)`` at features ``x`` with inflation ``kappa`` (every action)."""
    ok = np.zeros(agent.n_actions, np.int64)
    _cpace_deploy._run(agent, x, kappa, -1, ok)
    return ok


def test_inflation_only_removes_actions_and_falls_back_to_the_margin_rule(
    agent: SPTCPace,
) -> None:
    rng = np.random.default_rng(0)
    obs = obs_of(agent, np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-0.4, 0.4, 200)]))
    removed = 0
    for o in obs:
        x = agent.features(o)
        plain = allowed(agent, x, 0.0)
        huge = allowed(agent, x, 1e9)  # every modelled step now counts as unsafe
        assert huge.sum() <= plain.sum()
        removed += int(plain.sum() - huge.sum())
        if not huge.any():  # the rule predict uses falls back to the margin-only result
            strict = dataclasses.replace(
                agent.config, shield_inflation=1e9 / agent.model_error_rate()
            )
            old, agent.config = agent.config, strict
            try:
                got = agent._shield(o)  # one of the margin rule's (the clearest), or none
                assert np.all(got <= plain) and got.sum() == min(1, int(plain.sum()))
            finally:
                agent.config = old
    assert removed > 0


@pytest.mark.parametrize("inflation", [0.0, 1.0, 5.0])
def test_one_action_at_a_time_is_the_greedy_choice_on_policy_values(
    agent: SPTCPace, inflation: float
) -> None:
    old = agent.config
    agent.config = dataclasses.replace(old, shield_inflation=inflation)
    try:
        rng = np.random.default_rng(1)
        states = np.column_stack([rng.uniform(-1.1, 1.1, 150), rng.uniform(-0.5, 0.5, 150)])
        obs = obs_of(agent, states)
        for o in obs:
            v = agent.policy_values(o)
            assert int(agent.predict(o)[0]) == int(np.flatnonzero(v >= v.max())[0])
        np.testing.assert_array_equal(
            agent.predict(obs)[0],
            [int(np.flatnonzero(v >= v.max())[0]) for v in map(agent.policy_values, obs)],
        )
    finally:
        agent.config = old


def test_the_inflated_shield_is_what_deploys_by_default(agent: SPTCPace) -> None:
    assert agent.config.shield_inflation == 1.0
    assert agent.model_error_rate() > 0


def test_where_the_inflated_rule_allows_nothing_the_clearest_step_is_taken(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    """The fallback: of the actions the margin-only rule allows, the one whose predicted next
    state clears the unsafe set by the most error bounds (plain numpy), and predict agrees.

    The corridor's exact model (its slopes) needs almost no inflation, so the shield is
    inflated here as much as the displacement alone would need (its error rate's quantile).
    """
    assert agent.settings is not None and agent._unsafe is not None
    st, (balls, _) = agent.settings, agent._unsafe
    assert balls.shape[0] == 1  # the corridor's ball
    s = compact_state(agent.buffers, agent.n)
    exact = agent.model_error_rate()
    assert slopes_on(agent) and exact > 0
    G, _ = views_py(*agent._fb)
    G.slope_on[0] = 0.0
    try:
        plain = float(np.nanquantile(rates_of(agent, 1), _cpace_deploy.ERROR_QUANTILE))
    finally:
        G.slope_on[0] = 1.0
    old = agent.config
    agent.config = dataclasses.replace(old, shield_inflation=plain / exact)
    try:
        seen = clearest_cases(agent, s, st, balls, plain, model_step)
    finally:
        agent.config = old
    assert seen > 0


def clearest_cases(
    agent: SPTCPace,
    s: dict[str, np.ndarray],
    st: Any,
    balls: np.ndarray,
    kappa: float,
    model_step: Callable[..., np.ndarray],
) -> int:
    """Checks the fallback's choice at random states; returns how many needed it."""
    rng = np.random.default_rng(3)
    obs = obs_of(agent, np.column_stack([rng.uniform(-0.6, 0.6, 400), rng.uniform(-0.5, 0.5, 400)]))
    A = agent.n_actions
    seen = 0
    for o in obs:
        x = agent.features(o)
        inflated = allowed(agent, x, kappa)
        margin_only = allowed(agent, x, 0.0)
        if inflated.any() or not margin_only.any():
            continue
        seen += 1
        z = np.full(A, -np.inf)
        for b in np.flatnonzero(margin_only):
            dist = np.abs(s["X"] - x).sum(axis=1)
            dist[s["act"] != b] = np.inf
            k = int(np.argmin(dist))  # (no exact ties among these random points)
            xr = model_step(agent, s, x, k) * st.unit + st.offset
            clear = np.linalg.norm(xr - balls[0, :2]) - balls[0, 2] - agent.inner.task.safety_margin
            z[b] = clear / (kappa * dist[k])
        want = np.zeros(A, np.int64)
        want[int(np.argmax(z))] = 1
        np.testing.assert_array_equal(agent._shield(o), want)
        assert int(agent.predict(o)[0]) == int(np.argmax(z))
    return seen
