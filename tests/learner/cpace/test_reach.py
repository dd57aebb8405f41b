"""SPT-CPACE's deploy-time look-aheads (:mod:`spt_dgpq.learner.cpace.kernels.reach`).

Pins the reach search against a brute-force enumeration of every action sequence under the
same learned model, how the deployed values use it (raised to ``gamma^(k - 1)``, ties to the
deepest predicted state in the target, off with ``reach_depth=0`` and for the optimistic
deploy); the claim check and the hold look-ahead against plain numpy versions of their
rules on the same samples; and that files saved before each existed deploy as they did.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from collections.abc import Callable
from itertools import product
from pathlib import Path

import numpy as np
import pytest

from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.envs.benchmarks import AircraftPitchEnv
from spt_dgpq.learner.cpace import deploy as _cpace_deploy
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.kernels import reach as _cpace_reach
from spt_dgpq.learner.cpace.kernels.grid import NEG, P_L_LO
from spt_dgpq.learner.cpace.state import compact_state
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


#: Steps modelled by a stored collision the brute force took and refused, over a test.
COLLISION_STEPS = {"taken": 0, "refused": 0}


def collision_step_ok(
    agent: SPTCPace, s: dict[str, np.ndarray], j: int, xr: np.ndarray, inflated: float
) -> bool:
    """The rule for a step modelled by stored collision ``j`` (of compact state ``s``) that
    lands at raw ``xr``."""
    st = agent.settings
    assert st is not None
    step = float(np.linalg.norm((s["Y"][j] - s["X"][j]) * st.unit))
    ok = signed(agent.inner.task.unsafe, xr) > inflated + step
    COLLISION_STEPS["taken" if ok else "refused"] += 1
    return ok


def reach(
    agent: SPTCPace, x: np.ndarray, kappa: float, nodes: int, kappa_t: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_cpace_reach.reach_depths` at depth 3: ``(steps, inside)``, each ``(A,)``."""
    st = agent.settings
    assert st is not None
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
        kappa_t,
        st.offset,
        st.unit,
        nodes,
        steps,
        inside,
    )
    return steps, inside


def hold(
    agent: SPTCPace, x: np.ndarray, kappa: float, kappa_t: float = 0.0, need: float = NEG
) -> np.ndarray:
    """:func:`_cpace_reach.hold_values` for 12 steps, skipping 2: the held values ``(A,)``."""
    st = agent.settings
    assert st is not None
    held = np.empty(agent.n_actions)
    vtop = float(agent.buffers["ql"][: agent.n].max())
    _cpace_reach.hold_values(
        *agent._fb,
        agent.par,
        x,
        12,
        2,
        *agent._reach_sets,  # type: ignore[misc]
        agent.inner.task.safety_margin,
        kappa,
        kappa_t,
        agent.config.lower_floor,
        st.offset,
        st.unit,
        need,
        vtop,
        held,
    )
    return held


def brute_force(
    agent: SPTCPace,
    x: np.ndarray,
    depth: int,
    kappa: float,
    model_step: Callable[..., np.ndarray],
    kappa_t: float = 0.0,
) -> np.ndarray:
    """Fewest steps into the target per first action, every sequence enumerated (no merging).

    A predicted state counts as in the target only ``kappa_t * sqrt(sum dist^2)`` inside it.
    """
    s = compact_state(agent.buffers, agent.n)
    X, act = s["X"], s["act"]
    st = agent.settings
    assert st is not None
    task = agent.inner.task
    best = np.zeros(agent.n_actions, np.int64)
    for k in range(1, depth + 1):
        for seq in product(range(agent.n_actions), repeat=k):
            if 0 < best[seq[0]] <= k:
                continue
            p, slack, tslack, ok = x.copy(), 0.0, 0.0, True
            for i, b in enumerate(seq):
                dist = np.abs(X - p).sum(axis=1)
                dist[(act != b) | (dist > st.R)] = np.inf
                j = int(np.argmin(dist))
                if not np.isfinite(dist[j]) or s["done"][j] == 3:
                    ok = False
                    break
                p = model_step(agent, s, p, j)
                slack += (kappa * dist[j]) ** 2
                tslack += (kappa_t * dist[j]) ** 2
                xr = p * st.unit + st.offset
                inflated = task.safety_margin + np.sqrt(slack)
                if signed(task.unsafe, xr) <= inflated:
                    ok = False
                    break
                if s["done"][j] == 2 and not collision_step_ok(agent, s, j, xr, inflated):
                    ok = False
                    break
                if signed(task.target, xr) <= -np.sqrt(tslack) and i < k - 1:
                    ok = False  # reached earlier: counted at that depth
                    break
            if ok and signed(task.target, p * st.unit + st.offset) <= -np.sqrt(tslack):
                best[seq[0]] = k
    return best


def test_reach_depths_equal_brute_force(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.uniform(0.2, 1.0, 60), rng.uniform(-0.6, 0.8, 60)])
    assert agent.settings is not None
    found = 0
    rate = agent.model_error_rate()
    later = 0  # a reach the target's inflation puts off by a step or more
    for kappa, kappa_t in ((0.0, 0.0), (rate, 0.0), (rate, rate), (0.0, 0.05), (rate, 0.2)):
        for x in agent.features(obs_of(agent, states)):
            steps, inside = reach(agent, x, kappa, 10_000, kappa_t)
            want = brute_force(agent, x, 3, kappa, model_step, kappa_t)
            np.testing.assert_array_equal(steps, want)
            assert np.all((inside <= 0) == (steps > 0))
            found += int((steps > 0).sum())
            if kappa_t > 0:
                base, _ = reach(agent, x, kappa, 10_000)
                assert np.all((steps == 0) | (steps >= base))  # never sooner
                later += int(((steps == 0) & (base > 0) | (steps > base)).sum())
    assert found > 50 and later > 0


def test_a_step_modelled_by_a_collision_is_taken_only_well_clear(
    model_step: Callable[..., np.ndarray],
) -> None:
    """The aircraft's starts next to its small unsafe ball, where an action's nearest sample
    is often a stored collision far away: the search takes such a step only where its
    prediction clears the inflated set by the step's own length (both cases occur here), as
    the brute force does; the hold look-ahead equals its plain-numpy version there."""
    agent = SPTCPace(AircraftPitchEnv(), seed=0).learn(2000)
    assert agent.settings is not None
    alpha = np.concatenate([np.linspace(0.5, 0.6, 20), np.linspace(0.8, 1.0, 20)])
    states = np.column_stack([alpha, np.zeros_like(alpha), np.zeros_like(alpha)])
    plain = Plain(agent, model_step)
    COLLISION_STEPS.update(taken=0, refused=0)
    for kappa in (0.0, agent.model_error_rate()):
        for x in agent.features(states):
            steps, _ = reach(agent, x, kappa, 10_000)
            np.testing.assert_array_equal(steps, brute_force(agent, x, 3, kappa, model_step))
            held = hold(agent, x, kappa)
            want = plain.hold(x, 12, 2, kappa)
            fin = np.isfinite(want)
            np.testing.assert_array_equal(held <= -1e17, ~fin)
            np.testing.assert_allclose(held[fin], want[fin], rtol=0, atol=1e-12)
    assert COLLISION_STEPS["taken"] > 0 and COLLISION_STEPS["refused"] > 0


def test_deployed_values_are_raised_to_the_value_of_reaching(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    rng = np.random.default_rng(2)
    obs = obs_of(agent, np.column_stack([rng.uniform(0.4, 1.0, 80), rng.uniform(-0.5, 0.7, 80)]))
    reach_only = dataclasses.replace(
        agent.config, hold_steps=0, check_claims=False, check_values=False
    )
    rate = agent.model_error_rate()
    off = dataclasses.replace(reach_only, reach_depth=0)
    raised = 0
    for o in obs:
        x = agent.features(o)
        _, ol = agent.values(o)
        old, agent.config = agent.config, reach_only
        try:
            up = _cpace_deploy.reach_lower(agent, x, ol)
        finally:
            agent.config = old
        steps = brute_force(agent, x, 3, rate, model_step, agent.config.target_inflation * rate)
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
        kappa_t = agent.config.target_inflation * agent.model_error_rate()
        steps, inside = reach(
            agent, x, _cpace_deploy._kappas(agent)[0], agent.config.reach_nodes, kappa_t
        )
        old, agent.config = (
            agent.config,
            dataclasses.replace(agent.config, hold_steps=0, check_values=False),
        )
        try:
            up = _cpace_deploy.reach_lower(agent, x, ol)
        finally:
            agent.config = old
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


def resave_without(agent: SPTCPace, tmp_path: Path, fields: tuple[str, ...]) -> SPTCPace:
    """The agent saved, its config's ``fields`` removed (a file of an earlier version), loaded."""
    path = agent.save(tmp_path / "m.zip")
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read("metadata.json"))
        arrays = zf.read("arrays.npz")
    for name in fields:
        meta["config"].pop(name)
    old = tmp_path / "old.zip"
    with zipfile.ZipFile(old, "w") as zf:
        zf.writestr("metadata.json", json.dumps(meta))
        zf.writestr("arrays.npz", arrays)
    return SPTCPace.load(old, env=agent.env)


def test_a_save_without_reach_depth_deploys_as_before(agent: SPTCPace, tmp_path: Path) -> None:
    path = agent.save(tmp_path / "m.zip")
    cfg = SPTCPace.load(path, env=agent.env).config
    assert (cfg.reach_depth, cfg.hold_steps, cfg.check_claims) == (3, 20, True)
    assert cfg == agent.config
    loaded = resave_without(agent, tmp_path, ("reach_depth", "hold_steps", "check_claims"))
    assert (loaded.config.reach_depth, loaded.config.hold_steps) == (0, 0)
    assert loaded.config.check_claims is False
    o = obs_of(agent, np.array([[0.7, 0.1]]))[0]
    _, ol = loaded.values(o)
    np.testing.assert_array_equal(_cpace_deploy.reach_lower(loaded, loaded.features(o), ol), ol)


def test_a_save_without_target_inflation_deploys_as_before(agent: SPTCPace, tmp_path: Path) -> None:
    assert agent.config.target_inflation == 1.0
    loaded = resave_without(agent, tmp_path, ("target_inflation",))
    assert loaded.config.target_inflation == 0.0


def test_a_save_without_the_hold_deploys_with_the_reach_only(
    agent: SPTCPace, tmp_path: Path
) -> None:
    loaded = resave_without(agent, tmp_path, ("hold_steps", "check_claims"))
    assert (loaded.config.reach_depth, loaded.config.hold_steps) == (3, 0)
    assert loaded.config.check_claims is False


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
        steps, _ = reach(agent, s["X"][j].copy(), 0.0, 1000)
        assert steps[s["act"][j]] == 0


# ---------------------------------------------------------------- claim check, hold look-ahead


class Plain:
    """The claim check and the hold look-ahead in plain numpy on the agent's samples."""

    def __init__(self, agent: SPTCPace, model_step: Callable[..., np.ndarray]) -> None:
        self.s = compact_state(agent.buffers, agent.n)
        self.agent = agent
        self.model_step = model_step
        assert agent.settings is not None
        self.st = agent.settings
        self.task = agent.inner.task
        self.g = agent.gamma
        self.L_lo = float(agent.par[P_L_LO])

    def nearest(self, p: np.ndarray, b: int) -> tuple[int, float]:
        dist = np.abs(self.s["X"] - p).sum(axis=1)
        dist[(self.s["act"] != b) | (dist > self.st.R)] = np.inf
        j = int(np.argmin(dist))
        return (j, float(dist[j])) if np.isfinite(dist[j]) else (-1, np.inf)

    def raw(self, p: np.ndarray) -> np.ndarray:
        out: np.ndarray = p * self.st.unit + self.st.offset
        return out

    def lower(self, p: np.ndarray) -> float:
        vals = [
            self.s["ql"][j] - self.L_lo * d
            for j, d in map(lambda b: self.nearest(p, b), range(self.agent.n_actions))
            if j >= 0
        ]
        return max(vals) if vals else -np.inf

    def cap(self, p: np.ndarray, j: int, need: float = 0.0) -> float:
        p1 = self.model_step(self.agent, self.s, p, j)
        if signed(self.task.target, self.raw(p1)) <= -need:
            return np.inf
        lv = self.lower(p1)
        return self.g * lv if np.isfinite(lv) else np.inf

    def caps(self, x: np.ndarray, kappa_t: float) -> np.ndarray:
        """``(A,)``: :meth:`cap` by each action's nearest sample at ``x`` (``inf``: none)."""
        return np.array(
            [
                self.cap(x, j, kappa_t * d) if j >= 0 else np.inf
                for j, d in (self.nearest(x, b) for b in range(self.agent.n_actions))
            ]
        )

    def checked(self, p: np.ndarray, kappa_t: float = 0.0) -> float:
        best = -np.inf
        for b in range(self.agent.n_actions):
            j, d = self.nearest(p, b)
            if j < 0:
                continue
            v = self.s["ql"][j] - self.L_lo * d
            if v > self.g:
                v = min(v, self.cap(p, j, kappa_t * d))
            best = max(best, v)
        return best

    def hold(
        self, x: np.ndarray, steps: int, skip: int, kappa: float, kappa_t: float = 0.0
    ) -> np.ndarray:
        out = np.full(self.agent.n_actions, -np.inf)
        margin = self.task.safety_margin
        for b in range(self.agent.n_actions):
            p, slack, tslack, disc = x.copy(), 0.0, 0.0, 1.0
            for m in range(1, steps + 1):
                j, d = self.nearest(p, b)
                if j < 0 or self.s["done"][j] == 3:
                    break
                p = self.model_step(self.agent, self.s, p, j)
                slack += (kappa * d) ** 2
                tslack += (kappa_t * d) ** 2
                xr = self.raw(p)
                if signed(self.task.unsafe, xr) <= margin + np.sqrt(slack):
                    break
                if self.s["done"][j] == 2 and not collision_step_ok(
                    self.agent, self.s, j, xr, margin + np.sqrt(slack)
                ):
                    break
                if signed(self.task.target, xr) <= -np.sqrt(tslack):
                    if m > skip:
                        out[b] = max(out[b], disc)
                    break
                disc *= self.g
                lv = self.checked(p, kappa_t)
                if lv > self.agent.config.lower_floor:
                    out[b] = max(out[b], disc * lv)
        return out


def probe_states(n: int, seed: int, lo: float = -0.9) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(lo, 1.0, n), rng.uniform(-0.6, 0.8, n)])


def test_claim_caps_equal_plain_numpy(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    plain = Plain(agent, model_step)
    assert agent.settings is not None
    capped = 0
    rate = agent.model_error_rate()
    for kappa_t in (0.0, rate, 0.05, 0.2):
        for x in agent.features(obs_of(agent, probe_states(150, 5))):
            cap = np.empty(agent.n_actions)
            _cpace_reach.next_lower(
                *agent._fb,
                agent.par,
                x,
                kappa_t,
                agent._reach_sets[0],  # type: ignore[index]
                agent.settings.offset,
                agent.settings.unit,
                cap,
            )
            want = plain.caps(x, kappa_t)
            fin = np.isfinite(want)
            np.testing.assert_array_equal(cap >= 1e17, ~fin)
            np.testing.assert_allclose(cap[fin], want[fin], rtol=0, atol=1e-12)
            capped += int(fin.sum())
    assert capped > 300


def test_every_value_is_capped_by_the_model_s_next_state(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    """``check_values``: each action's pessimistic value is at most ``gamma`` times the
    pessimistic value at the model's next state (unless that lies robustly in the target),
    claims or not; ``check_claims`` alone caps the claims only."""
    plain = Plain(agent, model_step)
    kappa_t = agent.config.target_inflation * agent.model_error_rate()
    values = dataclasses.replace(agent.config, reach_depth=0, hold_steps=0, check_claims=False)
    claims = dataclasses.replace(values, check_values=False, check_claims=True)
    assert values.check_values
    below = 0
    for o in obs_of(agent, probe_states(150, 7)):
        x = agent.features(o)
        _, ol = agent.values(o)
        cap = plain.caps(x, kappa_t)
        got = {}
        for name, cfg in (("values", values), ("claims", claims)):
            old, agent.config = agent.config, cfg
            try:
                got[name] = _cpace_deploy.reach_lower(agent, x, ol)
            finally:
                agent.config = old
        np.testing.assert_allclose(got["values"], np.minimum(ol, cap), rtol=0, atol=1e-12)
        want = np.where(ol > agent.gamma, np.minimum(ol, cap), ol)
        np.testing.assert_allclose(got["claims"], want, rtol=0, atol=1e-12)
        below += int(((cap < ol) & (ol <= agent.gamma)).sum())
    assert below > 0  # values that are no claims were capped too


def test_hold_values_equal_plain_numpy(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    plain = Plain(agent, model_step)
    assert agent.settings is not None
    scored = 0
    rate = agent.model_error_rate()
    for kappa, kappa_t in ((0.0, 0.0), (rate, 0.0), (rate, rate), (0.0, 0.05), (rate, 0.2)):
        for x in agent.features(obs_of(agent, probe_states(40, 6))):
            held = hold(agent, x, kappa, kappa_t)
            want = plain.hold(x, 12, 2, kappa, kappa_t)
            fin = np.isfinite(want)
            np.testing.assert_array_equal(held <= -1e17, ~fin)
            np.testing.assert_allclose(held[fin], want[fin], rtol=0, atol=1e-12)
            scored += int(fin.sum())
    assert scored > 100


def test_hold_values_above_need_are_exact_and_the_rest_stay_below_it(agent: SPTCPace) -> None:
    """``need`` prunes only what cannot score above it: the deploy rule sees the same holds."""
    pruned = 0
    for kappa, kappa_t in ((0.0, 0.0), (agent.model_error_rate(), 0.05)):
        for x in agent.features(obs_of(agent, probe_states(40, 9))):
            full = hold(agent, x, kappa, kappa_t)
            for need in np.quantile(full[full > NEG], [0.0, 0.3, 0.7]):
                got = hold(agent, x, kappa, kappa_t, float(need))
                above = full > need
                np.testing.assert_array_equal(got[above], full[above])
                assert np.all(got[~above] <= need)
                pruned += int((got != full).sum())
    assert pruned > 0  # the pruning did cut some holds short


def test_deployed_values_keep_the_claim_and_hold_rules(
    agent: SPTCPace, model_step: Callable[..., np.ndarray]
) -> None:
    """A value above gamma only where the model's step reaches; holds only gain >= 1 step."""
    plain = Plain(agent, model_step)
    no_hold = dataclasses.replace(agent.config, hold_steps=0)
    raised = capped = 0
    for o in obs_of(agent, np.vstack([probe_states(60, 7), probe_states(200, 8, lo=0.55)])):
        x = agent.features(o)
        _, ol = agent.values(o)
        up = _cpace_deploy.reach_lower(agent, x, ol)
        old, agent.config = agent.config, no_hold
        try:
            base = _cpace_deploy.reach_lower(agent, x, ol)
        finally:
            agent.config = old
        for b in np.flatnonzero(base > agent.gamma):
            j, _ = plain.nearest(x, b)
            reaches = (
                signed(plain.task.target, plain.raw(plain.model_step(agent, plain.s, x, j))) <= 0
            )
            assert reaches or (base[b] <= ol[b] and not np.isfinite(plain.cap(x, j)))
        capped += int(((base < ol) & (ol > agent.gamma)).sum())
        moved = up != base
        if moved.any():
            assert np.all(up[moved] > base[moved])
            assert np.all(up[moved] * agent.gamma > base.max())
            raised += int(moved.sum())
    assert raised > 0 and capped > 0
