"""SPT-CPACE (:mod:`spt_dgpq.learner.cpace.agent`): determinism, save/load, checkpoints, exactness.

The exactness tests recompute the learner's fixed point by brute force in plain numpy on the
same stored samples (all-pairs nearest neighbours, Jacobi value iteration to convergence)
and compare it with the learner's incrementally maintained table; the compiled kernels are
compared bit for bit with their uncompiled Python versions.
"""

from __future__ import annotations

import io
import itertools
import json
import shutil
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq._errors import SaveFileError
from spt_dgpq._numba import quiet as quiet_fn
from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.learner.cpace import agent as cpace_module
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.config import CPaceConfig
from spt_dgpq.learner.cpace.kernels import cells as _cpace_cells
from spt_dgpq.learner.cpace.kernels import grid as _cpace_grid
from spt_dgpq.learner.cpace.kernels import reach as _cpace_reach
from spt_dgpq.learner.cpace.kernels import reverse as _cpace_reverse
from spt_dgpq.learner.cpace.kernels import shield as _cpace_shield
from spt_dgpq.learner.cpace.kernels import sweep as K
from spt_dgpq.learner.cpace.kernels import values as _cpace_values
from spt_dgpq.learner.cpace.kernels.grid import P_R
from spt_dgpq.learner.cpace.state import MAX_LEVELS, compact_state, grid_levels
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

MOTOR = "spt_dgpq/DCMotor-v0"


def point_env(horizon: int = 30) -> ReachAvoidEnv:
    """A 2-D damped point (4 accelerations), a Union obstacle between start and target.

    The damping keeps a state from being revisited exactly (so nearest neighbours have no
    exact distance ties, which the brute-force check would break differently).
    """
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -0.5], [-0.8, 0.5]),
        target=Box([0.8, -0.3], [1.0, 0.3]),
        unsafe=Union([Ball([0.0, 0.35], 0.2), Box([-0.1, -0.6], [0.1, -0.2])]),
        horizon=horizon,
    )
    system = LinearSystem(np.diag([-0.3, -0.2]), np.eye(2), 0.1)
    return ReachAvoidEnv(system, task, [[1, 0], [0, 1], [-1, 0], [0, -1]])


def state_of(agent: SPTCPace) -> dict[str, Any]:
    """Every piece of learner state, comparable with ``==`` / array equality."""
    out: dict[str, Any] = {
        "n": agent.n,
        "num_timesteps": agent.num_timesteps,
        "rng": agent.rng.bit_generator.state,
        "stats": {
            k: v for k, v in vars(agent.stats).items() if k not in ("wall_time", "compile_time")
        },
        "umax_seen": agent.umax_seen.tolist(),
        "settings": None if agent.settings is None else agent.settings.to_dict(),
        "interval": agent.interval,
        "level_mark": agent._level_mark,
    }
    if agent.settings is not None:
        out.update({f"s/{k}": v for k, v in compact_state(agent.buffers, agent.n).items()})
    else:
        out.update({f"w/{i}": v for i, v in enumerate(agent.warmup.arrays())})
    return out


def assert_same(a: SPTCPace, b: SPTCPace) -> None:
    sa, sb = state_of(a), state_of(b)
    assert set(sa) == set(sb)
    for key, va in sa.items():
        if isinstance(va, np.ndarray):
            assert va.dtype == sb[key].dtype, key
            np.testing.assert_array_equal(va, sb[key], err_msg=key)
        else:
            assert va == sb[key], key


def probe_obs(agent: SPTCPace, n: int = 40, seed: int = 0) -> np.ndarray:
    task = agent.inner.task
    lo, hi = task.initial_set.bounding_box()
    lo_t, hi_t = task.target.bounding_box()
    lo, hi = np.minimum(lo, lo_t), np.maximum(hi, hi_t)
    s = np.random.default_rng(seed).uniform(lo, hi, size=(n, task.dim))
    extra = agent.obs_dim - task.dim
    return np.hstack([s, np.zeros((n, extra))]).astype(np.float32)


@pytest.fixture(scope="module")
def motor_agent() -> SPTCPace:
    return SPTCPace(gym.make(MOTOR), seed=3).learn(2500)


# --------------------------------------------------------------------------- config


def test_defaults_are_the_c1_configuration() -> None:
    cfg = CPaceConfig()
    assert (cfg.unit_stat, cfg.lipschitz_factor, cfg.lower_factor, cfg.tol) == (
        "max",
        0.25,
        3,
        0.01,
    )
    assert (cfg.max_backups_per_step, cfg.episode_backups, cfg.nbr_radius_steps) == (50, 0, 10)
    assert (cfg.shield_depth, cfg.shield_nodes, cfg.deploy, cfg.model_cap) == (
        20,
        500,
        "lower",
        True,
    )
    assert (cfg.cap_slack, cfg.safety_rule, cfg.safety_radius, cfg.collision_cone) == (
        1.5, "relative", 0.0, 0.0,
    )  # fmt: skip
    assert cfg.merge_radius == 0.0  # every transition is stored by default


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"lipschitz_factor": 0}, "lipschitz_factor"),
        ({"lipschitz_factor": float("nan")}, "lipschitz_factor"),
        ({"lower_factor": "3"}, "lower_factor"),
        ({"tol": -1e-3}, "tol"),
        ({"cap_slack": 0.5}, "cap_slack"),
        ({"warmup_switch": 1.5}, "warmup_switch"),
        ({"warmup_steps": 0}, "warmup_steps"),
        ({"max_backups_per_step": 2.5}, "max_backups_per_step"),
        ({"shield_depth": -1}, "shield_depth"),
        ({"shield_nodes": True}, "shield_nodes"),
        ({"unit_stat": "min"}, "unit_stat"),
        ({"deploy": "greedy"}, "deploy"),
        ({"safety_rule": 1}, "safety_rule"),
        ({"model_cap": "yes"}, "model_cap"),
        ({"nbr_radius_steps": 0}, "nbr_radius_steps"),
        ({"merge_radius": -0.1}, "merge_radius"),
        ({"no_such_setting": 1}, "config"),
    ],
)
def test_config_errors_are_one_line_naming_the_field(
    kwargs: dict[str, Any], field: str, config_error: Any
) -> None:
    with config_error(field) as info:
        CPaceConfig.from_dict(kwargs)
    assert "\n" not in str(info.value)
    with config_error(field):
        SPTCPace(point_env(), seed=0, **kwargs)


def test_env_requirements(config_error: Any) -> None:
    with config_error("env"):
        SPTCPace(gym.make(MOTOR, reward="distance"))
    with config_error("env"):
        SPTCPace(gym.make("CartPole-v1"))


# --------------------------------------------------------------------------- determinism


def test_same_seed_same_run_different_seed_other_run() -> None:
    a = SPTCPace(point_env(), seed=7).learn(700)
    b = SPTCPace(point_env(), seed=7).learn(700)
    c = SPTCPace(point_env(), seed=8).learn(700)
    assert a.settings is not None and a.n > 100
    assert_same(a, b)
    obs = probe_obs(a)
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])
    assert state_of(a)["rng"] != state_of(c)["rng"]
    assert not np.array_equal(state_of(a)["s/q"][:100], state_of(c)["s/q"][:100])


def test_learn_in_pieces_equals_one_call() -> None:
    a = SPTCPace(point_env(), seed=1).learn(650)
    b = SPTCPace(point_env(), seed=1)
    for n in (37, 200, 13, 400):  # splits inside the warm-up and mid-episode
        b.learn(n, reset_num_timesteps=False)
    assert_same(a, b)


def test_predict_shapes_and_batch(motor_agent: SPTCPace, config_error: Any) -> None:
    obs = probe_obs(motor_agent, 25)
    acts, state = motor_agent.predict(obs)
    assert state is None and acts.shape == (25,) and acts.dtype == np.int64
    one, _ = motor_agent.predict(obs[3])
    assert one.shape == () and int(one) == acts[3]
    assert all(0 <= a < motor_agent.n_actions for a in acts)
    with config_error("observation"):
        motor_agent.predict(np.zeros(motor_agent.obs_dim + 1))
    with config_error("observation"):
        motor_agent.predict(np.full(motor_agent.obs_dim, np.nan))


def test_warm_up_agent_predicts_and_saves(tmp_path: Path) -> None:
    agent = SPTCPace(point_env(), seed=2).learn(10)
    assert agent.settings is None and agent.warmup.size == 10
    assert agent.predict(probe_obs(agent, 3))[0].shape == (3,)
    back = SPTCPace.load(agent.save(tmp_path / "w.zip"), env=point_env())
    assert_same(agent, back)


# --------------------------------------------------------------------------- save / load


def test_save_load_round_trip_keeps_every_piece_of_state(
    motor_agent: SPTCPace, tmp_path: Path
) -> None:
    path = motor_agent.save(tmp_path / "m")
    assert path.name == "m.zip"
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read("metadata.json"))
    assert meta["format"] == "spt-cpace-agent" and meta["class"] == "SPTCPace"
    assert meta["identity"]["env_id"] == MOTOR
    back = SPTCPace.load(path)  # re-made from the registered id
    assert_same(motor_agent, back)
    obs = probe_obs(motor_agent)
    np.testing.assert_array_equal(back.predict(obs)[0], motor_agent.predict(obs)[0])
    for o in obs[:5]:
        for va, vb in zip(back.values(o), motor_agent.values(o), strict=True):
            np.testing.assert_array_equal(va, vb)
    again = SPTCPace.load(back.save(tmp_path / "again.zip"))
    assert_same(again, back)
    # continuing two loaded copies gives the same learner
    c1 = SPTCPace.load(path).learn(300, reset_num_timesteps=False)
    c2 = SPTCPace.load(path).learn(300, reset_num_timesteps=False)
    assert_same(c1, c2)
    assert c1.num_timesteps == motor_agent.num_timesteps + 300


def test_checkpoint_resume_equals_uninterrupted(tmp_path: Path) -> None:
    ref = SPTCPace(gym.make(MOTOR), seed=4).learn(1800)
    ck = tmp_path / "ck.zip"
    copies: list[Path] = []
    seen: set[int] = set()

    def keep(agent: SPTCPace) -> None:
        if ck.exists() and ck.stat().st_mtime_ns not in seen:
            seen.add(ck.stat().st_mtime_ns)
            copies.append(Path(shutil.copy(ck, tmp_path / f"copy{len(copies)}.zip")))

    full = SPTCPace(gym.make(MOTOR), seed=4).learn(
        1800, callback=keep, checkpoint_every=300, checkpoint_path=ck
    )
    assert_same(full, ref)  # checkpointing does not perturb the run
    assert len(copies) >= 3
    steps = [SPTCPace.load_checkpoint(c).num_timesteps for c in copies]
    assert steps[0] < 400 < steps[-1]  # one during the warm-up (~200 steps), others later
    for c in copies:
        agent = SPTCPace.load_checkpoint(c)
        assert agent.target_timesteps == 1800
        agent.learn(agent.target_timesteps - agent.num_timesteps, reset_num_timesteps=False)
        assert_same(agent, ref)
        obs = probe_obs(ref, 20)
        np.testing.assert_array_equal(agent.predict(obs)[0], ref.predict(obs)[0])


def test_load_refusals(motor_agent: SPTCPace, tmp_path: Path) -> None:
    path = motor_agent.save(tmp_path / "m.zip")
    with pytest.raises(SaveFileError, match=r"^env: the model was saved for") as info:
        SPTCPace.load(path, env=gym.make("spt_dgpq/AircraftPitch-v0"))
    assert "\n" not in str(info.value)
    with pytest.raises(SaveFileError, match="a model file, not a checkpoint"):
        SPTCPace.load_checkpoint(path)
    # a file of the other class, both ways
    dgpq = SPTDGPQ(gym.make(MOTOR), seed=0).learn(50).save(tmp_path / "dgpq.zip")
    with pytest.raises(SaveFileError, match="an SPT-DGPQ agent file") as info:
        SPTCPace.load(dgpq)
    assert "\n" not in str(info.value)
    with pytest.raises(SaveFileError, match="not an spt-dgpq agent file"):
        SPTDGPQ.load(path)
    with pytest.raises(SaveFileError, match="no saved agent"):
        SPTCPace.load(tmp_path / "missing.zip")


def _rewrite(path: Path, out: Path, meta_edit: Any = None, array_edit: Any = None) -> Path:
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read("metadata.json"))
        with np.load(io.BytesIO(zf.read("arrays.npz")), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    if meta_edit is not None:
        meta_edit(meta)
    if array_edit is not None:
        array_edit(arrays)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    with zipfile.ZipFile(out, "w") as zf:
        zf.writestr("metadata.json", json.dumps(meta))
        zf.writestr("arrays.npz", buf.getvalue())
    return out


def _set(key: str, value: Any) -> Any:
    def edit(d: dict[str, Any]) -> None:
        d[key] = value

    return edit


@pytest.mark.parametrize(
    ("meta_edit", "array_edit", "needle"),
    [
        (_set("format_version", 99), None, "newer than"),
        (_set("format", "something"), None, "not an spt-dgpq agent file .format .something"),
        (_set("n", 10**6), None, "corrupt learner state"),
        (_set("config", {"tol": -1}), None, "invalid config"),
        (_set("rng_state", {"bit_generator": "PCG64"}), None, "corrupt"),
        (None, lambda a: a.__setitem__("s/nn", a["s/nn"] + 10**6), "nn out of range"),
        (None, lambda a: a.__setitem__("s/q", a["s/q"] * np.nan), "q is not finite"),
        (None, lambda a: a.__setitem__("s/queue_items", np.array([0, 0])), "repeats"),
        (None, lambda a: a.__setitem__("s/enext", np.roll(a["s/enext"], 1)), "corrupt learner"),
        (None, lambda a: a.pop("s/head"), "head missing"),
    ],
)
def test_tampered_files_are_refused_in_one_line(
    motor_agent: SPTCPace, tmp_path: Path, meta_edit: Any, array_edit: Any, needle: str
) -> None:
    path = motor_agent.save(tmp_path / "m.zip")
    bad = _rewrite(path, tmp_path / "bad.zip", meta_edit, array_edit)
    with pytest.raises(SaveFileError, match=needle) as info:
        SPTCPace.load(bad)
    assert "\n" not in str(info.value)


def test_never_saves_what_load_would_refuse(motor_agent: SPTCPace, tmp_path: Path) -> None:
    agent = SPTCPace.load(motor_agent.save(tmp_path / "m.zip"))
    agent.buffers["q"][5] = np.nan
    target = tmp_path / "nan.zip"
    with pytest.raises(SaveFileError, match="not saved"):
        agent.save(target)
    assert not target.exists()


# --------------------------------------------------------------------------- exactness


def _h_steps(y: np.ndarray, tlo: np.ndarray, thi: np.ndarray, umax: np.ndarray) -> np.ndarray:
    """Fewest steps to a target box, ``(n,)`` for points ``(n, d)`` (brute force)."""
    gap = np.maximum(np.maximum(tlo[None] - y[:, None], y[:, None] - thi[None]), 0.0)
    return (gap / umax).max(axis=2).min(axis=1)


def brute_force_fixed_point(agent: SPTCPace) -> tuple[np.ndarray, np.ndarray]:
    """The learner's Bellman fixed point recomputed from its stored samples alone."""
    st = agent.settings
    assert st is not None
    s = compact_state(agent.buffers, agent.n)
    X, Y, act, rew, done = s["X"], s["Y"], s["act"], s["rew"], s["done"]
    umax = s["umax"]
    g, L, L_lo, R = agent.gamma, st.L, st.L_lo, st.R
    n, A = X.shape[0], agent.n_actions
    dist = np.abs(Y[:, None, :] - X[None, :, :]).sum(axis=2)  # (n successors, n samples)
    nn = np.full((n, A), -1)
    dd = np.full((n, A), np.inf)
    for b in range(A):
        cols = np.flatnonzero(act == b)
        db = np.where(dist[:, cols] <= R, dist[:, cols], np.inf)
        k = np.argmin(db, axis=1)
        has = np.isfinite(db[np.arange(n), k])
        nn[has, b] = cols[k[has]]
        dd[has, b] = db[np.arange(n), k][has]
    h = _h_steps(Y, st.tlo, st.thi, umax)
    cap = np.where(h <= 1.0, 1.0, g ** (h - 1.0))
    mcap = np.ones((n, A))
    for b in range(A):
        has = nn[:, b] >= 0
        k = nn[has, b]
        hm = _h_steps(Y[has] + Y[k] - X[k], st.tlo, st.thi, umax)
        mcap[has, b] = np.where(hm <= 0.0, 1.0, np.where(hm <= 1.0, g, g**hm))
    boot = done == 0
    q = np.ones(n)
    ql = np.zeros(n)
    for _ in range(5000):
        qk = np.where(nn >= 0, q[np.maximum(nn, 0)] + L * np.where(nn >= 0, dd, 0.0), np.inf)
        qb = np.minimum(np.minimum(cap[:, None], mcap), qk)
        qb = np.where(nn >= 0, qb, cap[:, None])
        lk = np.where(nn >= 0, ql[np.maximum(nn, 0)] - L_lo * np.where(nn >= 0, dd, 0.0), 0.0)
        q_new = np.where(boot, rew + g * qb.max(axis=1), rew)
        ql_new = np.where(boot, rew + g * np.maximum(lk.max(axis=1), 0.0), rew)
        ql_new = np.where(done == 2, agent.config.collision_value, ql_new)
        delta = max(np.abs(q_new - q).max(), np.abs(ql_new - ql).max())
        q, ql = q_new, ql_new
        if delta < 1e-14:
            break
    return q, ql


@pytest.mark.parametrize(("make", "steps"), [(point_env, 900), (lambda: gym.make(MOTOR), 1500)])
def test_solved_values_equal_brute_force_value_iteration(make: Any, steps: int) -> None:
    """The incrementally kept neighbour graph and backups give the exact fixed point."""
    agent = SPTCPace(make(), seed=11).learn(steps)
    assert agent.n > 400 and agent.stats.successes + agent.stats.collisions > 0
    q, ql = brute_force_fixed_point(agent)
    before = compact_state(agent.buffers, agent.n)
    assert np.median(np.abs(before["q"] - q)) < 0.05  # the budgeted sweeps of training
    assert agent.solve(tol=1e-12) > 0
    s = compact_state(agent.buffers, agent.n)
    assert s["queue_items"].shape[0] == 0
    # residual <= tol per backup, so |q - q*| <= tol / (1 - gamma)
    np.testing.assert_allclose(s["q"], q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s["ql"], ql, rtol=0, atol=1e-9)
    assert np.ptp(q) > 0.1 and np.ptp(ql) > 0.01  # non-trivial tables


def test_fully_swept_training_equals_brute_force() -> None:
    """With an unlimited backup budget and a tight tol, training itself keeps the fixed point."""
    agent = SPTCPace(point_env(horizon=15), seed=2, tol=1e-11, max_backups_per_step=10**9)
    agent.learn(150)
    assert agent.n > 100
    q, ql = brute_force_fixed_point(agent)
    s = compact_state(agent.buffers, agent.n)
    np.testing.assert_allclose(s["q"], q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s["ql"], ql, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- kernels


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_python_kernels_equal_compiled(monkeypatch: pytest.MonkeyPatch) -> None:
    """The uncompiled Python functions give the same run bit for bit (numba-free installs).

    With the entry points wrapped as the numba-free install wraps them, no uint64 overflow
    warning escapes.
    """
    compiled = SPTCPace(point_env(horizon=15), seed=5, shield_depth=6, shield_nodes=40).learn(90)
    modules = (
        _cpace_grid,
        _cpace_cells,
        _cpace_reverse,
        _cpace_values,
        K,
        _cpace_shield,
        _cpace_reach,
    )
    for mod in modules:
        for name, fn in mod.PYTHON.items():
            quiet = name in K._ENTRY or name in (
                "nearest",
                "shield",
                "error_rates",
                "reach_depths",
                "hold_values",
                "next_lower",
            )
            for target in modules:  # also where it was imported by name
                if hasattr(target, name):
                    monkeypatch.setattr(target, name, quiet_fn(fn) if quiet else fn)
    python = SPTCPace(point_env(horizon=15), seed=5, shield_depth=6, shield_nodes=40).learn(90)
    assert_same(python, compiled)
    obs = probe_obs(compiled, 6)
    np.testing.assert_array_equal(python.predict(obs)[0], compiled.predict(obs)[0])


def single_level_nearest(
    X: np.ndarray, act: np.ndarray, n: int, p: np.ndarray, b: int, R: float, skip: int
) -> tuple[int, float]:
    """Brute force of the rule of a single grid of side ``R`` scanned cell by cell.

    The nearest sample of action ``b`` within ``R`` (L1, summed in coordinate order as the
    kernels do), not ``skip``; of equal distances the one whose coarse cell comes first in
    ``offs`` order (offsets in {-1, 0, 1}, the last coordinate fastest), then the higher index.
    """
    idx = np.flatnonzero(act[:n] == b)
    idx = idx[idx != skip]
    dist = np.zeros(idx.shape[0])
    for k in range(X.shape[1]):
        dist += np.abs(X[idx, k] - p[k])
    keep = dist <= R
    idx, dist = idx[keep], dist[keep]
    if idx.shape[0] == 0:
        return -1, K.BIG
    inv = 1.0 / R
    m = np.zeros(idx.shape[0], np.int64)
    for k in range(X.shape[1]):
        m = m * 3 + (np.floor(X[idx, k] * inv) - np.floor(p[k] * inv)).astype(np.int64) + 1
    w = np.lexsort((-idx, m, dist))[0]
    return int(idx[w]), float(dist[w])


def test_multi_level_nearest_equals_the_single_level_scan() -> None:
    """The level search finds what one scan of a coarse grid finds, ties included."""
    agent = SPTCPace(point_env(), seed=4).learn(700)
    G, H = K.views_py(*agent._fb)
    X, act, R, n = G.X, G.act, float(agent.par[P_R]), agent.n
    rng = np.random.default_rng(0)
    lo, hi = X[:n].min(axis=0) - R, X[:n].max(axis=0) + R
    queries = [rng.uniform(lo, hi) for _ in range(150)]
    queries += [X[j] + rng.normal(0.0, 1e-3, X.shape[1]) for j in rng.integers(0, n, 150)]
    queries += [X[j].copy() for j in rng.integers(0, n, 50)]  # distance 0 to a sample
    queries += [np.floor(X[j] / R) * R for j in rng.integers(0, n, 50)]  # on cell corners
    for p in queries:
        for b in range(agent.n_actions):
            for skip in (-1, int(rng.integers(n))):
                got = K.nearest(X, H, p, b, R, skip)
                ref = single_level_nearest(X, act, n, p, b, R, skip)
                assert (int(got[0]), float(got[1])) == ref
    # stored neighbours are the all-pairs nearest samples of each action within R
    s = compact_state(agent.buffers, n)
    boot = np.flatnonzero(s["done"] == 0)
    dist = np.abs(s["Y"][boot, None, :] - s["X"][None, :, :]).sum(axis=2)
    for b in range(agent.n_actions):
        db = np.where((s["act"] == b)[None, :] & (dist <= R), dist, np.inf)
        best = np.where(np.isinf(db.min(1)), K.BIG, db.min(1))
        np.testing.assert_array_equal(s["dd"][boot, b], best)


@pytest.mark.parametrize("schedule", ["fixed-1", "fixed-8", "growing"])
def test_the_grid_level_count_changes_speed_only(
    schedule: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Any level count (fixed, or re-chosen mid-run with a grid rebuild) learns the same."""
    ref = SPTCPace(point_env(), seed=6).learn(2600)
    calls: list[int] = []

    def levels(X: np.ndarray, R: float) -> int:
        calls.append(X.shape[0])
        if schedule == "growing":
            return min(3 + len(calls), MAX_LEVELS)
        return int(schedule.split("-")[1])

    monkeypatch.setattr(cpace_module, "grid_levels", levels)
    ck = tmp_path / "ck.zip"
    copies: list[Path] = []

    def keep(agent: SPTCPace) -> None:
        if ck.exists() and not copies:
            copies.append(Path(shutil.copy(ck, tmp_path / "copy.zip")))

    agent = SPTCPace(point_env(), seed=6)
    agent.learn(2600, callback=keep, checkpoint_every=1300, checkpoint_path=ck)
    assert calls and calls[0] == 1024
    if schedule == "growing":
        assert agent.levels == min(3 + len(calls), MAX_LEVELS) and agent.levels > 4
    assert_same(ref, agent)
    resumed = SPTCPace.load_checkpoint(copies[0], env=point_env())  # re-chooses its levels
    assert resumed.num_timesteps >= 1300
    resumed.learn(resumed.target_timesteps - resumed.num_timesteps, reset_num_timesteps=False)
    assert_same(ref, resumed)


def test_cell_bound_never_exceeds_the_distance_to_a_point_of_the_cell() -> None:
    """The pruning bound of a block cell is a lower bound of every member's L1 distance."""
    rng = np.random.default_rng(1)
    for d in (1, 2, 3, 4):
        offs = np.array(list(itertools.product((-1, 0, 1), repeat=d)), np.int64)
        key = np.zeros(d + 1, np.int64)
        for _ in range(200):
            r = float(rng.choice([1e-3, 0.37, 5.0]))
            p = rng.uniform(-50.0, 50.0, d) * r
            if rng.random() < 0.2:
                p = np.floor(p / r) * r  # on a cell corner
            q = p + rng.uniform(-2.0 * r, 2.0 * r, (400, d))
            cq = np.floor(q * (1.0 / r)).astype(np.int64)
            tol = _cpace_cells._margin(p, d, r)
            c0, glo, ghi = np.empty(d, np.int64), np.empty(d), np.empty(d)
            _cpace_cells._block_prep(p, d, r, 1.0 / r, c0, glo, ghi)
            for m in range(offs.shape[0]):
                bound = _cpace_cells._block_cell(offs, m, d, c0, glo, ghi, key)
                inside = np.all(cq == key[:d], axis=1)
                if inside.any():
                    assert bound <= np.abs(q[inside] - p).sum(axis=1).min() + tol


def test_grid_levels_refine_only_where_samples_crowd() -> None:
    rng = np.random.default_rng(0)
    spread = rng.uniform(0.0, 100.0, size=(20_000, 3))
    assert grid_levels(spread, 10.0) == 4
    segment = np.column_stack([rng.uniform(0.0, 10.0, 20_000), np.zeros((20_000, 2))])
    assert 4 < grid_levels(segment, 10.0) <= MAX_LEVELS
    assert grid_levels(np.zeros((20_000, 3)), 10.0) == MAX_LEVELS  # one point: capped
    assert grid_levels(np.empty((0, 3)), 10.0) == 4


def test_ties_between_duplicate_samples_go_to_the_newest() -> None:
    """Exact duplicates (every episode starts at one state): the single-level scan's rule."""
    env = point_env()
    fixed = ReachAvoidTask(
        initial_set=Box([-1.0, 0.0], [-1.0, 0.0]),
        target=env.task.target,
        unsafe=env.task.unsafe,
        horizon=30,
    )
    env = ReachAvoidEnv(env.dynamics, fixed, [[1, 0], [0, 1], [-1, 0], [0, -1]])
    agent = SPTCPace(env, seed=1).learn(1500)
    G, H = K.views_py(*agent._fb)
    X, act, R, n = G.X, G.act, float(agent.par[P_R]), agent.n
    _, counts = np.unique(X[:n], axis=0, return_counts=True)
    assert counts.max() > 3  # the test needs exact duplicates
    for j in range(0, n, 7):
        b = int(act[j])
        for skip in (-1, j):
            ref = single_level_nearest(X, act, n, X[j], b, R, skip)
            got = K.nearest(X, H, X[j], b, R, skip)
            assert (int(got[0]), float(got[1])) == ref


def test_merge_radius_skips_redundant_transitions_and_keeps_the_fixed_point() -> None:
    """With merge_radius, no stored sample is redundant for its earlier nearest neighbour."""
    r = 0.3
    agent = SPTCPace(point_env(), seed=6, merge_radius=r).learn(1500)
    full = SPTCPace(point_env(), seed=6).learn(1500)
    assert full.n == 1500 and agent.n < full.n
    s = compact_state(agent.buffers, agent.n)
    X, Y, act, done, R = s["X"], s["Y"], s["act"], s["done"], float(agent.par[P_R])
    for j in range(agent.n):
        same = np.flatnonzero(act[:j] == act[j])
        if same.shape[0] == 0:
            continue
        dist = np.abs(X[same] - X[j]).sum(axis=1)
        k = same[int(np.argmin(dist))]
        if dist.min() > R:
            continue
        moved = np.abs((Y[j] - X[j]) - (Y[k] - X[k])).sum()
        assert not (dist.min() <= r and done[k] == done[j] and moved <= r), j
    assert agent.solve(tol=1e-12) > 0
    q, ql = brute_force_fixed_point(agent)
    s = compact_state(agent.buffers, agent.n)
    np.testing.assert_allclose(s["q"], q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s["ql"], ql, rtol=0, atol=1e-9)


def test_a_save_without_merge_radius_loads_storing_everything(
    motor_agent: SPTCPace, tmp_path: Path
) -> None:
    """Files written before merge_radius existed continue exactly as they were trained."""

    def drop(meta: dict[str, Any]) -> None:
        meta["config"].pop("merge_radius")

    path = motor_agent.save(tmp_path / "m.zip")
    old = SPTCPace.load(_rewrite(path, tmp_path / "old.zip", drop, None))
    assert old.config.merge_radius == 0.0
    assert_same(old, motor_agent)


def test_a_task_that_does_not_move_in_the_warm_up_still_learns(tmp_path: Path) -> None:
    """Degenerate warm-up (no state change at all): finite settings, a loadable model."""
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -1.0], [-0.5, 1.0]),
        target=Box([0.5, -1.0], [1.0, 1.0]),
        unsafe=Ball([0.0, 3.0], 0.2),
        horizon=10,
    )
    frozen = ReachAvoidEnv(
        LinearSystem(np.zeros((2, 2)), np.zeros((2, 1)), 0.1), task, [[0.0], [1.0]]
    )
    agent = SPTCPace(frozen, seed=0).learn(60)
    assert agent.settings is not None and agent.settings.R > 0
    env2 = ReachAvoidEnv(
        LinearSystem(np.zeros((2, 2)), np.zeros((2, 1)), 0.1), task, [[0.0], [1.0]]
    )
    assert_same(SPTCPace.load(agent.save(tmp_path / "f.zip"), env=env2), agent)
