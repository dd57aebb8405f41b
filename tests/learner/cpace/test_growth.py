"""Bounded growth of SPT-CPACE: the covering budget (``merge_after``, ``merge_cover``) and buffers
that grow with the stored samples (:func:`~spt_dgpq.learner.cpace.state.relayout_buffers`).

Pinned: below ``merge_after`` a run is bit for bit the run without the budget; past it the
store covers the visited states instead of accumulating; the buffers follow the stored
samples, not the steps, and grow in place where they can, with the same results as copied or
preallocated buffers; one seed gives one run; save / load, checkpoints and older files keep
the budget's state.
"""

from __future__ import annotations

import mmap
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spt_dgpq.learner.cpace import agent as cpace_module
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.config import CPaceConfig
from spt_dgpq.learner.cpace.kernels import sweep as K
from spt_dgpq.learner.cpace.kernels.grid import M_LEVELS, P_MERGE_RADIUS
from spt_dgpq.learner.cpace.state import compact_state, grow_buffers
from tests.learner.cpace.test_agent import (
    _rewrite,
    assert_same,
    brute_force_fixed_point,
    point_env,
    probe_obs,
)

#: A budget that a short run crosses (the point env's R is about 9.6 feature units).
BUDGET = {"merge_after": 600, "merge_cover": 0.1}
#: The views that are scratch, or whose layout depends on the capacity (compared apart).
_SCRATCH = ("fb", "ib", "bb", "meta", "queue", "qstate", "hits", "key", "buf", "moves")


def _mapping(agent: SPTCPace) -> Any:
    """The memory map under the agent's float buffer (``None``: an ordinary array)."""
    base = agent.buffers["fb"].base
    return base.obj if isinstance(base, memoryview) else None


# --------------------------------------------------------------------------- config


def test_the_budget_defaults_start_well_above_a_40k_run() -> None:
    cfg = CPaceConfig()
    assert (cfg.merge_after, cfg.merge_cover, cfg.merge_radius) == (100_000, 0.05, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"merge_cover": -0.1}, "merge_cover"),
        ({"merge_cover": 1.5}, "merge_cover"),
        ({"merge_cover": "0.1"}, "merge_cover"),
        ({"merge_after": -1}, "merge_after"),
        ({"merge_after": 2.5}, "merge_after"),
        ({"merge_after": True}, "merge_after"),
    ],
)
def test_budget_errors_are_one_line_naming_the_field(
    kwargs: dict[str, Any], field: str, config_error: Any
) -> None:
    with config_error(field) as info:
        CPaceConfig.from_dict(kwargs)
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------- the budget


def test_below_merge_after_a_run_is_the_run_without_the_budget() -> None:
    off = SPTCPace(point_env(), seed=6, merge_cover=0).learn(1500)
    assert_same(SPTCPace(point_env(), seed=6).learn(1500), off)  # the defaults: 100k
    early = SPTCPace(point_env(), seed=6, **BUDGET).learn(550)  # 550 samples < 600
    assert early.n == 550 and early.par[P_MERGE_RADIUS] == 0.0
    assert_same(early, SPTCPace(point_env(), seed=6, merge_cover=0).learn(550))
    # past it, the first merge_after samples are those of the run without the budget
    late = SPTCPace(point_env(), seed=6, **BUDGET).learn(1500)
    a, b = compact_state(late.buffers, late.n), compact_state(off.buffers, off.n)
    for k in ("X", "Y", "act", "rew", "done"):
        np.testing.assert_array_equal(a[k][:600], b[k][:600], err_msg=k)
    assert late.n < off.n


def test_past_merge_after_the_store_covers_instead_of_accumulating() -> None:
    agent = SPTCPace(point_env(), seed=6, **BUDGET)
    stored = []
    for _ in range(6):
        agent.learn(1500, reset_num_timesteps=False)
        stored.append(agent.n)
    assert agent.num_timesteps == 9000
    assert stored[-1] < 1.6 * BUDGET["merge_after"]  # about 900 of 9000
    assert stored[-1] - stored[2] < 0.03 * 4500  # the last 4,500 steps stored few
    st = agent.settings
    assert st is not None
    r = BUDGET["merge_cover"] * st.R
    assert agent.par[P_MERGE_RADIUS] == r
    # no sample stored past the budget is redundant for its nearest earlier one at radius r
    s = compact_state(agent.buffers, agent.n)
    X, Y, act, done = s["X"], s["Y"], s["act"], s["done"]
    for j in range(BUDGET["merge_after"], agent.n):
        same = np.flatnonzero(act[:j] == act[j])
        dist = np.abs(X[same] - X[j]).sum(axis=1)
        k = same[int(np.argmin(dist))]
        moved = np.abs((Y[j] - X[j]) - (Y[k] - X[k])).sum()
        assert not (dist.min() <= r and done[k] == done[j] and moved <= r), j
    # the kept samples still hold the exact fixed point after a solve
    agent.solve(tol=1e-12)
    q, ql = brute_force_fixed_point(agent)
    s = compact_state(agent.buffers, agent.n)
    np.testing.assert_allclose(s["q"], q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s["ql"], ql, rtol=0, atol=1e-9)


def test_one_seed_one_run_with_the_budget() -> None:
    a = SPTCPace(point_env(), seed=3, **BUDGET).learn(2500)
    b = SPTCPace(point_env(), seed=3, **BUDGET).learn(2500)
    assert a.n < 2500
    assert_same(a, b)
    obs = probe_obs(a)
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])
    pieces = SPTCPace(point_env(), seed=3, **BUDGET)
    for n in (300, 290, 20, 1890):  # across the warm-up, the budget and buffer growth
        pieces.learn(n, reset_num_timesteps=False)
    assert_same(a, pieces)


# --------------------------------------------------------------------------- buffers


def test_the_buffers_follow_the_stored_samples_not_the_steps(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(cpace_module, "FIRST_CAPACITY", 256)
    runs = [SPTCPace(point_env(), seed=6, **BUDGET).learn(steps) for steps in (1500, 9000)]
    for agent in runs:
        chain = [256]
        while chain[-1] < agent.n:
            chain.append(chain[-1] + chain[-1] // 2)
        assert agent.capacity == chain[-1]  # grown by half when full, never ahead
        used = int(agent.buffers["hcount"][0])
        assert 2 * used <= agent.hash_slots <= max(1024, 16 * used)
        nbytes = sum(agent.buffers[k].nbytes for k in ("fb", "ib", "bb"))
        assert nbytes < 1500 * agent.capacity  # a few hundred bytes per sample (2-D, 4 actions)
    short, long = runs
    assert long.n < 1.2 * short.n and long.capacity <= 1.5 * short.capacity  # 6x the steps
    ref = SPTCPace(point_env(), seed=6, **BUDGET)  # buffers for all 9000 steps at once
    monkeypatch.setattr(cpace_module, "FIRST_CAPACITY", 10**6)
    ref.learn(9000)
    assert ref.capacity > 9000
    assert_same(ref, long)


def test_growth_in_place_keeps_every_piece_of_state(monkeypatch: pytest.MonkeyPatch) -> None:
    """In place (nothing else holds a view) and copied (a view held): the same buffers."""
    monkeypatch.setattr(cpace_module, "FIRST_CAPACITY", 256)
    a = SPTCPace(point_env(), seed=4).learn(900)
    b = SPTCPace(point_env(), seed=4).learn(900)
    before = {k: v.copy() for k, v in a.buffers.items()}
    mapped = _mapping(a)
    held = b.buffers["q"]  # a view of b's float buffer: it cannot be remapped
    a.buffers, a.capacity = grow_buffers(a.buffers, a.n, 3 * a.capacity + 5, a.par)
    b.buffers, b.capacity = grow_buffers(b.buffers, b.n, 3 * b.capacity + 5, b.par)
    if mapped is not None and hasattr(mmap.mmap, "resize"):
        assert _mapping(a) is mapped  # remapped, not copied
    assert held.base is not b.buffers["fb"]  # copied into a new buffer
    n = a.n
    for k, v in a.buffers.items():
        if k in _SCRATCH:
            continue
        np.testing.assert_array_equal(v, b.buffers[k], err_msg=k)
        old = before[k]
        if k == "nextX":
            np.testing.assert_array_equal(v[:, :n], old[:, :n], err_msg=k)
            assert (v[:, n:] == -1).all()
        elif v.shape == old.shape:
            np.testing.assert_array_equal(v, old, err_msg=k)
        else:
            np.testing.assert_array_equal(v.reshape(-1)[: old.size], old.reshape(-1), err_msg=k)
    for agent in (a, b):
        np.testing.assert_array_equal(
            compact_state(agent.buffers, n)["queue_items"],
            compact_state(before, n)["queue_items"],
        )
    ref = SPTCPace(point_env(), seed=4).learn(900)
    for agent in (a, b, ref):
        agent.learn(1200, reset_num_timesteps=False)
    assert_same(a, ref)
    assert_same(b, ref)


def test_a_grid_rebuild_in_place_learns_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    """New hash slots and levels re-lay the buffers in place and rebuild the grid."""
    monkeypatch.setattr(cpace_module, "FIRST_CAPACITY", 256)
    ref = SPTCPace(point_env(), seed=5).learn(1400)
    agent = SPTCPace(point_env(), seed=5).learn(700)
    mapped = _mapping(agent)
    slots = agent.hash_slots
    agent.levels += 1
    agent._alloc(agent.capacity, 4 * slots)
    assert agent.hash_slots >= 4 * slots and int(agent.buffers["meta"][M_LEVELS]) == agent.levels
    if mapped is not None and hasattr(mmap.mmap, "resize"):
        assert _mapping(agent) is mapped
    _, H = K.views_py(*agent._fb)
    assert int(H.hcount[0]) > 0 and (H.nextX[:, : agent.n] >= 0).any()
    agent.learn(700, reset_num_timesteps=False)
    assert_same(agent, ref)


# --------------------------------------------------------------------------- save / load


def test_save_load_keeps_the_budget_state(tmp_path: Path) -> None:
    """A model file holds the budget's state (a loaded model begins a fresh episode)."""
    agent = SPTCPace(point_env(), seed=2, **BUDGET).learn(2000)
    assert agent.n > BUDGET["merge_after"] and agent.par[P_MERGE_RADIUS] > 0
    path = agent.save(tmp_path / "m.zip")
    back = SPTCPace.load(path, env=point_env())
    assert back.config.merge_after == 600 and back.config.merge_cover == 0.1
    assert_same(agent, back)
    np.testing.assert_array_equal(back.par, agent.par)
    assert_same(SPTCPace.load(back.save(tmp_path / "again.zip"), env=point_env()), back)
    copies = [SPTCPace.load(path, env=point_env()) for _ in range(2)]
    for x in copies:
        x.learn(800, reset_num_timesteps=False)
    assert_same(*copies)
    assert copies[0].n - agent.n < 0.1 * 800  # still merging
    # a file saved below the budget widens its merge radius when its samples reach it
    young = SPTCPace(point_env(), seed=2, **BUDGET).learn(500)
    again = SPTCPace.load(young.save(tmp_path / "y.zip"), env=point_env())
    assert again.par[P_MERGE_RADIUS] == 0.0
    again.learn(1500, reset_num_timesteps=False)
    assert again.par[P_MERGE_RADIUS] == agent.par[P_MERGE_RADIUS]
    assert again.n < 1.6 * BUDGET["merge_after"]


def test_a_checkpoint_before_the_budget_resumes_past_it(tmp_path: Path) -> None:
    ref = SPTCPace(point_env(), seed=9, **BUDGET).learn(2400)
    ck = tmp_path / "ck.zip"
    copies: list[Path] = []

    def keep(agent: SPTCPace) -> None:
        if ck.exists() and not copies:
            copies.append(Path(shutil.copy(ck, tmp_path / "copy.zip")))

    full = SPTCPace(point_env(), seed=9, **BUDGET)
    full.learn(2400, callback=keep, checkpoint_every=450, checkpoint_path=ck)
    assert_same(full, ref)
    resumed = SPTCPace.load_checkpoint(copies[0], env=point_env())
    assert resumed.n < BUDGET["merge_after"]
    resumed.learn(resumed.target_timesteps - resumed.num_timesteps, reset_num_timesteps=False)
    assert_same(resumed, ref)


def test_a_file_from_before_the_budget_loads_storing_everything(tmp_path: Path) -> None:
    """Files without ``merge_cover`` / ``merge_after`` continue exactly as they were trained."""

    def drop(meta: dict[str, Any]) -> None:
        meta["config"].pop("merge_cover")
        meta["config"].pop("merge_after")

    agent = SPTCPace(point_env(), seed=1, merge_cover=0, merge_after=10).learn(700)
    path = agent.save(tmp_path / "m.zip")
    old = SPTCPace.load(_rewrite(path, tmp_path / "o.zip", drop), env=point_env())
    assert old.config.merge_cover == 0.0
    assert_same(old, agent)
    new = SPTCPace.load(path, env=point_env())
    for x in (old, new):
        x.learn(500, reset_num_timesteps=False)
    assert old.n == 1200  # every transition stored
    assert_same(old, new)
