"""Contract tests for :mod:`spt_dgpq.learner.dgpq.agent` (config, determinism, persistence, Alg. 1).

The learner's default hyperparameters are being tuned, so nothing here asserts learning
quality; the gate tests pin every hyperparameter they depend on explicitly.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import spt_dgpq.envs  # noqa: F401  (registers the benchmark ids)
from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.envs import DCMotorEnv, LinearSystem, ReachAvoidEnv
from spt_dgpq.learner.dgpq.agent import SPTDGPQ, DGPQConfig
from spt_dgpq.learner.dgpq.gp import RBFKernel, SparseOnlineGP
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask

MOTOR = "spt_dgpq/DCMotor-v0"
PITCH = "spt_dgpq/AircraftPitch-v0"

STATS_KEYS = {
    "time/timesteps",
    "time/episodes",
    "time/wall_s",
    "time/compile_s",
    "time/steps_per_s",
    "rollout/success_rate_100",
    "train/table_size",
    "train/lower_table_size",
    "train/gp_basis_total",
    "train/gp_updates",
    "train/attempted_updates",
    "train/successful_updates",
    "train/resets",
    "safety/collisions",
    "safety/non_finite",
    "safety/out_of_bounds",
    "rollout/successes",
}


def random_obs(agent: SPTDGPQ, n: int, seed: int = 0) -> np.ndarray:
    """Observations around the task: states in the initial box, ``r_prev`` in [-d_max, 0]."""
    rng = np.random.default_rng(seed)
    env = agent.env.unwrapped
    assert isinstance(env, ReachAvoidEnv)
    lo, hi = env.task.initial_set.bounding_box()
    states = rng.uniform(lo - 0.5, hi + 0.5, size=(n, lo.shape[0]))
    extra = agent.obs_dim - lo.shape[0]
    r_prev = rng.uniform(-env.task.distance_bound, 0.0, size=(n, extra))
    return np.concatenate([states, r_prev], axis=1).astype(np.float32)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[SPTDGPQ, Path]:
    agent = SPTDGPQ(gym.make(MOTOR), seed=3).learn(400)
    path = agent.save(tmp_path_factory.mktemp("model") / "agent.zip")
    return agent, path


# --------------------------------------------------------------------------- DGPQConfig


def test_config_defaults_are_valid() -> None:
    cfg = DGPQConfig()
    assert 0.0 < cfg.gamma < 1.0
    assert cfg.sigma_tol**2 < cfg.amplitude
    assert cfg.eps1 == pytest.approx(cfg.epsilon * (1.0 - cfg.gamma) / 3.0)
    assert DGPQConfig(epsilon1=0.25).eps1 == 0.25


@pytest.mark.parametrize("gamma", [0.0, 1.0, -0.1, 1.5, math.nan, math.inf, True, "0.9"])
def test_config_gamma_outside_unit_interval(gamma: Any) -> None:
    with pytest.raises(ConfigError, match=r"^gamma"):
        DGPQConfig(gamma=gamma)


@pytest.mark.parametrize("lipschitz", [-1.0, 0.0, math.nan])
def test_config_bad_lipschitz(lipschitz: float) -> None:
    with pytest.raises(ConfigError, match=r"^lipschitz"):
        DGPQConfig(lipschitz=lipschitz)


@pytest.mark.parametrize(
    ("sigma_tol", "amplitude"), [(1.0, 1.0), (0.5, 0.25), (0.5, 0.1), (2.0, 1.0)]
)
def test_config_sigma_tol_squared_must_be_below_amplitude(
    sigma_tol: float, amplitude: float
) -> None:
    with pytest.raises(ConfigError, match=r"^sigma_tol"):
        DGPQConfig(sigma_tol=sigma_tol, amplitude=amplitude)
    DGPQConfig(sigma_tol=sigma_tol, amplitude=sigma_tol**2 * 1.01)  # just above: fine


@pytest.mark.parametrize("budget", [0, -3, 2.5, True, "10", None])
def test_config_bad_budget(budget: Any) -> None:
    with pytest.raises(ConfigError, match=r"^budget"):
        DGPQConfig(budget=budget)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("epsilon", -0.1),
        ("epsilon1", -0.01),
        ("sigma_tol", 0.0),
        ("amplitude", -1.0),
        ("noise_var", 0.0),
        ("novelty_tol", -1e-3),
        ("metric", "l3"),
        ("length_scale", 0.0),
        ("length_scale", (0.1, -1.0)),
        ("obs_scale", (1.0, -1.0)),
        ("obs_scale", (0.0, 0.0)),
        ("obs_offset", (0.0, math.nan)),
        ("reward_scale", 0.0),
        ("v_max", math.inf),
    ],
)
def test_config_other_fields_named(field: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=rf"^{field}"):
        DGPQConfig(**{field: value})


def test_config_non_numeric_obs_scale() -> None:
    with pytest.raises(ConfigError, match=r"^obs_scale"):
        DGPQConfig(obs_scale="abc")  # type: ignore[arg-type]


def test_config_lists_become_tuples() -> None:
    cfg = DGPQConfig(length_scale=[0.1, 0.2], obs_scale=[1, 2], obs_offset=[0, 1])  # type: ignore[arg-type]
    assert cfg.length_scale == (0.1, 0.2)
    assert cfg.obs_scale == (1.0, 2.0)
    assert cfg.obs_offset == (0.0, 1.0)


def test_from_dict_rejects_unknown_keys() -> None:
    with pytest.raises(ConfigError, match=r"unknown keys.*'not_a_field'"):
        DGPQConfig.from_dict({"gamma": 0.9, "not_a_field": 1})
    assert DGPQConfig.from_dict({"gamma": 0.9}).gamma == 0.9


def test_from_dict_validates_values() -> None:
    with pytest.raises(ConfigError, match=r"^gamma"):
        DGPQConfig.from_dict({"gamma": 2.0})


def test_agent_rejects_unknown_kwarg() -> None:
    with pytest.raises(ConfigError, match="bogus_setting"):
        SPTDGPQ(gym.make(PITCH), bogus_setting=1)


def pitch_with_gamma(gamma: float) -> Any:
    """The SPT reward derives r_max with the learner's gamma (a mismatch is an error)."""
    return gym.make(PITCH, reward_kwargs={"gamma": gamma})


def test_agent_kwargs_reach_config() -> None:
    agent = SPTDGPQ(pitch_with_gamma(0.9), gamma=0.9, budget=7, noise_var=0.2, metric="l2")
    assert agent.config.gamma == 0.9
    assert agent.config.budget == 7
    assert agent.config.noise_var == 0.2
    assert agent.config.metric == "l2"
    cfg = DGPQConfig(gamma=0.8)
    assert SPTDGPQ(pitch_with_gamma(0.8), config=cfg).config.gamma == 0.8
    assert SPTDGPQ(pitch_with_gamma(0.7), config=cfg, gamma=0.7).config.gamma == 0.7


def test_agent_accepts_env_id_string() -> None:
    agent = SPTDGPQ(PITCH, seed=0)
    assert agent.env_id == PITCH
    agent.learn(5)


def test_agent_rejects_continuous_actions() -> None:
    with pytest.raises(ConfigError, match="Discrete"):
        SPTDGPQ(gym.make("Pendulum-v1"))


def test_agent_obs_scale_dimension_checked() -> None:
    with pytest.raises(ConfigError, match="obs_scale"):
        SPTDGPQ(gym.make(PITCH), obs_scale=(1.0, 1.0))


# --------------------------------------------------------------------------- determinism


def _table_arrays(agent: SPTDGPQ, lower: bool = True) -> dict[str, Any]:
    out = dict(agent.table.state_dict())
    if lower:
        out.update({f"lower/{k}": v for k, v in agent.lower.state_dict().items()})
    return out


def _assert_same_table(a: SPTDGPQ, b: SPTDGPQ, lower: bool = True) -> None:
    sa, sb = _table_arrays(a, lower), _table_arrays(b, lower)
    assert sa.keys() == sb.keys()
    for key, va in sa.items():
        vb = sb[key]
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=key)
        else:
            assert va == vb, key


def test_same_seed_is_deterministic() -> None:
    a = SPTDGPQ(gym.make(PITCH), seed=11).learn(2000)
    b = SPTDGPQ(gym.make(PITCH), seed=11).learn(2000)
    _assert_same_table(a, b)
    obs = random_obs(a, 200, seed=5)
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))
    sa, sb = a.get_stats(), b.get_stats()
    for key in STATS_KEYS - {"time/wall_s", "time/compile_s", "time/steps_per_s"}:
        assert sa[key] == sb[key], key


def test_different_seeds_differ() -> None:
    a = SPTDGPQ(gym.make(PITCH), seed=11).learn(2000)
    c = SPTDGPQ(gym.make(PITCH), seed=12).learn(2000)
    ta, tc = _table_arrays(a), _table_arrays(c)
    same = (
        ta["points"].shape == tc["points"].shape
        and np.array_equal(ta["points"], tc["points"])
        and np.array_equal(ta["mu"], tc["mu"])
    )
    assert not same


def test_learn_continues_from_previous_call() -> None:
    """Two learn() calls of 1000 steps equal one call of 2000 (same seed)."""
    a = SPTDGPQ(gym.make(PITCH), seed=4).learn(2000)
    b = SPTDGPQ(gym.make(PITCH), seed=4).learn(1000).learn(1000, reset_num_timesteps=False)
    _assert_same_table(a, b)
    assert b.num_timesteps == 2000


# --------------------------------------------------------------------------- save / load


def test_save_load_roundtrip(trained: tuple[SPTDGPQ, Path]) -> None:
    agent, path = trained
    loaded = SPTDGPQ.load(path, env=gym.make(MOTOR))
    obs = random_obs(agent, 100, seed=9)
    np.testing.assert_array_equal(agent.predict(obs)[0], loaded.predict(obs)[0])
    np.testing.assert_array_equal(agent.q_values(obs), loaded.q_values(obs))
    for o in obs[:20]:
        a1, _ = agent.predict(o)
        a2, _ = loaded.predict(o)
        assert a1 == a2
        assert a2.shape == ()
    assert loaded.get_stats() == agent.get_stats()
    assert loaded.config == agent.config
    assert loaded.num_timesteps == agent.num_timesteps
    np.testing.assert_array_equal(loaded.obs_scale, agent.obs_scale)
    np.testing.assert_array_equal(loaded.obs_offset, agent.obs_offset)
    assert loaded.reward_scale == agent.reward_scale
    assert loaded.v_max == agent.v_max
    _assert_same_table(agent, loaded)
    for g1, g2 in zip(agent.gps, loaded.gps, strict=True):
        assert g1.n_basis == g2.n_basis
        assert g1.n_updates == g2.n_updates


def test_load_without_env_remakes_it_from_the_id(tmp_path: Path) -> None:
    env = gym.make(MOTOR, horizon=37)
    agent = SPTDGPQ(env, seed=0).learn(50)
    path = agent.save(tmp_path / "m.zip")
    loaded = SPTDGPQ.load(path)
    assert loaded.env_id == MOTOR
    assert loaded.env.spec is not None and loaded.env.spec.id == MOTOR
    inner = loaded.env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    assert inner.horizon == 37
    assert loaded.env_kwargs.get("horizon") == 37
    obs = random_obs(agent, 30)
    np.testing.assert_array_equal(agent.predict(obs)[0], loaded.predict(obs)[0])


def test_saved_zip_has_no_pickle(trained: tuple[SPTDGPQ, Path]) -> None:
    _, path = trained
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        assert names == {"metadata.json", "arrays.npz"}
        meta = json.loads(zf.read("metadata.json").decode("utf-8"))
        raw = zf.read("arrays.npz")
    assert meta["format"] == "spt-dgpq-agent"
    assert isinstance(meta["format_version"], int)
    assert meta["env_id"] == MOTOR
    with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
        assert npz.files
        for key in npz.files:
            arr = npz[key]  # would raise for object arrays
            assert arr.dtype != object, key
    assert b"pickle" not in raw.lower()


def test_save_appends_zip_suffix(tmp_path: Path) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(10)
    assert agent.save(tmp_path / "noext") == tmp_path / "noext.zip"
    assert (tmp_path / "noext.zip").is_file()
    assert SPTDGPQ.load(tmp_path / "noext").num_timesteps == 10  # .zip found


def _rezip(src: Path, dst: Path, edit: Any = None, drop: str | None = None) -> Path:
    with zipfile.ZipFile(src) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    if edit is not None:
        meta = json.loads(members["metadata.json"])
        edit(meta)
        members["metadata.json"] = json.dumps(meta).encode()
    if drop is not None:
        members.pop(drop)
    with zipfile.ZipFile(dst, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return dst


def test_load_truncated_file(trained: tuple[SPTDGPQ, Path], tmp_path: Path) -> None:
    _, path = trained
    raw = path.read_bytes()
    for frac in (0.1, 0.5, 0.95):
        bad = tmp_path / f"trunc{frac}.zip"
        bad.write_bytes(raw[: int(len(raw) * frac)])
        with pytest.raises(SaveFileError, match=r"truncated|corrupt|not a zip"):
            SPTDGPQ.load(bad)


def test_load_random_bytes(tmp_path: Path) -> None:
    bad = tmp_path / "random.zip"
    bad.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(SaveFileError, match="not a zip"):
        SPTDGPQ.load(bad)
    empty = tmp_path / "empty.zip"
    empty.write_bytes(b"")
    with pytest.raises(SaveFileError):
        SPTDGPQ.load(empty)


def test_load_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SaveFileError, match="no saved agent"):
        SPTDGPQ.load(tmp_path / "nothing.zip")
    with pytest.raises(SaveFileError, match="no saved agent"):
        SPTDGPQ.load(tmp_path)  # a directory


def test_load_zip_without_metadata(trained: tuple[SPTDGPQ, Path], tmp_path: Path) -> None:
    _, path = trained
    bad = _rezip(path, tmp_path / "nometa.zip", drop="metadata.json")
    with pytest.raises(SaveFileError, match=r"metadata\.json"):
        SPTDGPQ.load(bad)
    bad = _rezip(path, tmp_path / "noarrays.zip", drop="arrays.npz")
    with pytest.raises(SaveFileError, match=r"arrays\.npz"):
        SPTDGPQ.load(bad)


def test_load_newer_format_version(trained: tuple[SPTDGPQ, Path], tmp_path: Path) -> None:
    _, path = trained
    bad = _rezip(path, tmp_path / "v999.zip", edit=lambda m: m.update(format_version=999))
    with pytest.raises(SaveFileError, match=r"format version 999.*upgrade"):
        SPTDGPQ.load(bad)


def test_load_foreign_zip(tmp_path: Path) -> None:
    bad = tmp_path / "foreign.zip"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("hello.txt", "not an agent")
    with pytest.raises(SaveFileError, match="not an spt-dgpq agent file"):
        SPTDGPQ.load(bad)
    # right member names, wrong format tag
    other = tmp_path / "other.zip"
    npz = io.BytesIO()
    np.savez(npz, x=np.zeros(2))
    with zipfile.ZipFile(other, "w") as zf:
        zf.writestr("metadata.json", json.dumps({"format": "something-else"}))
        zf.writestr("arrays.npz", npz.getvalue())
    with pytest.raises(SaveFileError, match="not an spt-dgpq agent file"):
        SPTDGPQ.load(other)
    # metadata.json that is not JSON
    broken = tmp_path / "broken.zip"
    with zipfile.ZipFile(broken, "w") as zf:
        zf.writestr("metadata.json", "{not json")
        zf.writestr("arrays.npz", npz.getvalue())
    with pytest.raises(SaveFileError, match=r"metadata\.json is corrupt"):
        SPTDGPQ.load(broken)


def test_load_corrupt_arrays(trained: tuple[SPTDGPQ, Path], tmp_path: Path) -> None:
    _, path = trained
    with zipfile.ZipFile(path) as zf:
        meta = zf.read("metadata.json")
    bad = tmp_path / "badarrays.zip"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("metadata.json", meta)
        zf.writestr("arrays.npz", b"garbage")
    with pytest.raises(SaveFileError, match=r"arrays\.npz"):
        SPTDGPQ.load(bad)


def test_load_with_mismatched_env(trained: tuple[SPTDGPQ, Path]) -> None:
    _, path = trained
    with pytest.raises(SaveFileError, match="actions"):
        SPTDGPQ.load(path, env=gym.make(PITCH))  # 3 actions, the file has 6


def _corrupt_member_data(path: Path, dst: Path, member: str) -> Path:
    """Overwrite the start of a deflated member's data with 0xFF (an invalid deflate block)."""
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    assert info.compress_type == zipfile.ZIP_DEFLATED
    off = info.header_offset
    name_len = int.from_bytes(raw[off + 26 : off + 28], "little")
    extra_len = int.from_bytes(raw[off + 28 : off + 30], "little")
    start = off + 30 + name_len + extra_len
    raw[start : start + 16] = b"\xff" * 16
    dst.write_bytes(bytes(raw))
    return dst


def test_load_corrupt_compressed_member(trained: tuple[SPTDGPQ, Path], tmp_path: Path) -> None:
    _, path = trained
    bad = _corrupt_member_data(path, tmp_path / "flipped.zip", "metadata.json")
    with pytest.raises(SaveFileError):
        SPTDGPQ.load(bad)


def test_load_metadata_missing_keys(trained: tuple[SPTDGPQ, Path], tmp_path: Path) -> None:
    _, path = trained
    bad = _rezip(path, tmp_path / "noconfig.zip", edit=lambda m: m.pop("config"))
    with pytest.raises(SaveFileError):
        SPTDGPQ.load(bad)


def test_save_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(100)
    path = agent.save(tmp_path / "m.zip")
    before = path.read_bytes()
    agent.learn(100, reset_num_timesteps=False)

    def boom(*args: Any, **kwargs: Any) -> None:
        raise OSError("simulated crash during save")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="simulated crash"):
        agent.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"]
    assert SPTDGPQ.load(path).num_timesteps == 100


# --------------------------------------------------------------------------- predict


def test_predict_shapes(trained: tuple[SPTDGPQ, Path]) -> None:
    agent, _ = trained
    obs = random_obs(agent, 7)
    a, state = agent.predict(obs[0])
    assert state is None
    assert isinstance(a, np.ndarray)
    assert a.shape == ()
    assert a.dtype == np.int64
    assert 0 <= int(a) < agent.n_actions
    batch, state = agent.predict(obs)
    assert state is None
    assert batch.shape == (7,)
    assert batch.dtype == np.int64
    assert [int(agent.predict(o)[0]) for o in obs] == batch.tolist()
    assert agent.predict(obs.tolist())[0].shape == (7,)  # lists work
    stoch, _ = agent.predict(obs, deterministic=False)
    assert stoch.shape == (7,)
    assert np.all((stoch >= 0) & (stoch < agent.n_actions))


def test_predict_picks_the_greedy_action(trained: tuple[SPTDGPQ, Path]) -> None:
    agent, _ = trained
    obs = random_obs(agent, 50)
    q = agent.policy_values(obs)
    acts, _ = agent.predict(obs)
    np.testing.assert_array_equal(acts, np.argmax(q, axis=1))  # ties -> lowest index
    for k in (0, 7):
        assert int(agent.predict(obs[k])[0]) == int(np.argmax(q[k]))


def test_policy_values_lower_where_known_else_optimistic(trained: tuple[SPTDGPQ, Path]) -> None:
    agent, _ = trained
    obs = random_obs(agent, 200, seed=4)
    lo, q, pol = agent.lower_values(obs), agent.q_values(obs), agent.policy_values(obs)
    assert agent.lower_floor == -1.0  # the SPT reward's default
    known = lo.max(axis=1) > agent.lower_floor
    assert agent.lower.size > 0 and known.any()
    np.testing.assert_array_equal(pol[known], lo[known])
    np.testing.assert_array_equal(pol[~known], q[~known])


def test_lower_floor_limits_the_envelope_to_demonstrated_neighbourhoods(
    trained: tuple[SPTDGPQ, Path],
) -> None:
    agent, _ = trained
    obs = random_obs(agent, 100, seed=6)
    everywhere = SPTDGPQ(agent.env, config=replace(agent.config, lower_floor=-1e9))
    nowhere = SPTDGPQ(agent.env, config=replace(agent.config, lower_floor=2.0))
    for other in (everywhere, nowhere):
        other.table.load_state_dict(agent.table.state_dict())
        other.lower.load_state_dict(agent.lower.state_dict())
    np.testing.assert_array_equal(everywhere.policy_values(obs), agent.lower_values(obs))
    np.testing.assert_array_equal(nowhere.policy_values(obs), agent.q_values(obs))


def test_deploy_optimistic_is_greedy_on_the_dgpq_table(trained: tuple[SPTDGPQ, Path]) -> None:
    agent, _ = trained
    opt = SPTDGPQ(agent.env, config=replace(agent.config, deploy="optimistic"))
    opt.table.load_state_dict(agent.table.state_dict())
    opt.lower.load_state_dict(agent.lower.state_dict())
    obs = random_obs(agent, 50)
    np.testing.assert_array_equal(opt.predict(obs)[0], np.argmax(agent.q_values(obs), axis=1))


def test_lower_table_holds_the_realised_returns() -> None:
    """Reach in one step: the lower table stores G = r (normalised) for the taken action."""
    agent = SPTDGPQ(reach_env(), seed=0, epsilon1=0.01, **GATE_CFG).learn(1)
    a = taken_action(agent)
    obs0, reward, terminated, _ = first_transition(reach_env(), 0, a)
    assert terminated
    lo = agent.lower_values(obs0)
    assert lo[a] == pytest.approx(reward / R_MAX, rel=1e-12)
    assert np.isneginf(np.delete(lo, a)).all()
    assert agent.get_stats()["train/lower_table_size"] == 1


def test_truncated_episodes_add_no_lower_bound() -> None:
    agent = SPTDGPQ(truncation_env(), seed=0, **GATE_CFG).learn(5)
    assert agent.lower.size == 0


def test_lower_returns_are_discounted_sums_along_the_episode() -> None:
    """Two-step reach: the first step's stored return is r_0 + gamma r_1."""
    env = integrator(0.25, 0.06, horizon=5, actions=(1.0,))  # target [0.19, 0.31]: 2 steps
    agent = SPTDGPQ(env, seed=0, epsilon1=0.01, **GATE_CFG).learn(2)
    e = integrator(0.25, 0.06, horizon=5, actions=(1.0,))
    obs0, _ = e.reset(seed=0)
    obs1, r0, t0, _, _ = e.step(0)
    _, r1, t1, _, _ = e.step(0)
    assert not t0 and t1
    g = GATE_CFG["gamma"]
    lo0 = agent.lower_values(obs0)[0]
    assert lo0 == pytest.approx(r0 / R_MAX + g * r1 / R_MAX, rel=1e-12)
    assert agent.lower_values(obs1)[0] == pytest.approx(r1 / R_MAX, rel=1e-12)


def test_version_1_files_load_with_an_empty_lower_table(
    trained: tuple[SPTDGPQ, Path], tmp_path: Path
) -> None:
    agent, path = trained
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read("metadata.json"))
        with np.load(io.BytesIO(zf.read("arrays.npz"))) as npz:
            arrays = {k: npz[k] for k in npz.files if not k.startswith("lower/")}
    meta["format_version"] = 1
    meta["scalars"] = {k: v for k, v in meta["scalars"].items() if not k.startswith("lower/")}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    old = tmp_path / "v1.zip"
    with zipfile.ZipFile(old, "w") as zf:
        zf.writestr("metadata.json", json.dumps(meta))
        zf.writestr("arrays.npz", buf.getvalue())
    loaded = SPTDGPQ.load(old)
    assert loaded.lower.size == 0
    _assert_same_table(loaded, agent, lower=False)


@pytest.mark.parametrize(
    "bad",
    [np.zeros(3), np.zeros(5), np.zeros((2, 3)), np.zeros((2, 2, 4)), np.full(4, np.nan)],
    ids=["short", "long", "batch-short", "3d", "nan"],
)
def test_predict_bad_observation(trained: tuple[SPTDGPQ, Path], bad: np.ndarray) -> None:
    agent, _ = trained
    with pytest.raises(ConfigError, match="observation"):
        agent.predict(bad)


def test_predict_inf_in_batch(trained: tuple[SPTDGPQ, Path]) -> None:
    agent, _ = trained
    obs = random_obs(agent, 3)
    obs[1, 0] = np.inf
    with pytest.raises(ConfigError, match="observation"):
        agent.predict(obs)


def test_predict_scalar_observation(trained: tuple[SPTDGPQ, Path]) -> None:
    agent, _ = trained
    with pytest.raises(ConfigError, match="observation"):
        agent.predict(np.float64(1.0))


# --------------------------------------------------------------------------- env kinds


def test_plain_reach_avoid_env_instance(tmp_path: Path) -> None:
    env = DCMotorEnv(horizon=20)
    agent = SPTDGPQ(env, seed=0).learn(300)
    assert agent.env_id is None
    assert agent.get_stats()["time/timesteps"] == 300
    obs = random_obs(agent, 10)
    assert agent.predict(obs)[0].shape == (10,)
    path = agent.save(tmp_path / "plain.zip")
    with pytest.raises(SaveFileError, match="env="):
        SPTDGPQ.load(path)  # no id to re-make the env from
    loaded = SPTDGPQ.load(path, env=DCMotorEnv(horizon=20))
    np.testing.assert_array_equal(agent.predict(obs)[0], loaded.predict(obs)[0])


def test_gym_make_env_matches_plain_instance() -> None:
    """gym.make's passive wrappers are bypassed: same trajectory as the bare env."""
    a = SPTDGPQ(gym.make(MOTOR, horizon=20), seed=2).learn(500)
    b = SPTDGPQ(DCMotorEnv(horizon=20), seed=2).learn(500)
    _assert_same_table(a, b)


# --------------------------------------------------------------------------- Algorithm 1 gates

#: Hyperparameters every gate test pins (independent of the tuned defaults).
GATE_CFG: dict[str, Any] = {
    "gamma": 0.95,
    "sigma_tol": 0.5,
    "amplitude": 1.0,
    "noise_var": 0.1,
    "lipschitz": 1.0,
    "length_scale": 0.1,
    "budget": 100,
    "novelty_tol": 1e-3,
    "v_max": 2.0,
}
R_MAX = 10.0


def integrator(
    target: float, radius: float, horizon: int, actions: tuple[float, ...]
) -> ReachAvoidEnv:
    """1-D integrator ``x' = x + 0.1 u`` starting at exactly 0."""
    task = ReachAvoidTask(
        initial_set=Box([0.0], [0.0]),
        target=Ball([target], radius),
        unsafe=Ball([-1.0], 0.1),
        horizon=horizon,
    )
    return ReachAvoidEnv(
        LinearSystem([[0.0]], [[1.0]], dt=0.1),
        task,
        list(actions),
        reward="spt",
        reward_kwargs={"r_max": R_MAX},
    )


def reach_env(actions: tuple[float, ...] = (1.0, 2.0)) -> ReachAvoidEnv:
    # both actions land in the target [0.09, 0.21] after one step: terminated
    return integrator(0.15, 0.06, horizon=5, actions=actions)


def truncation_env() -> ReachAvoidEnv:
    # the target [4.5, 5.5] is far away and T = 1: truncated after one step
    return integrator(5.0, 0.5, horizon=1, actions=(1.0, 2.0))


def posterior_mean_one_sample(prior: float, target: float) -> float:
    """GP posterior mean at the sample itself: prior + amp / (amp + noise) * (target - prior)."""
    amp, noise = GATE_CFG["amplitude"], GATE_CFG["noise_var"]
    return prior + amp / (amp + noise) * (target - prior)


def check_against_sparse_gp(f0: np.ndarray, resid: float) -> None:
    gp = SparseOnlineGP(
        f0.shape[0],
        RBFKernel(GATE_CFG["length_scale"], GATE_CFG["amplitude"]),
        noise_var=GATE_CFG["noise_var"],
        budget=GATE_CFG["budget"],
        novelty_tol=GATE_CFG["novelty_tol"],
    )
    assert gp.variance(f0) > GATE_CFG["sigma_tol"] ** 2  # gate 1: variance above tolerance
    gp.update(f0, resid)
    mean, var = gp.predict_point(f0)
    assert mean == pytest.approx(posterior_mean_one_sample(0.0, resid), rel=1e-12)
    amp, noise = GATE_CFG["amplitude"], GATE_CFG["noise_var"]
    assert var == pytest.approx(amp - amp**2 / (amp + noise), rel=1e-9)
    assert var <= GATE_CFG["sigma_tol"] ** 2  # crossing: an attempted update


def first_transition(
    env: ReachAvoidEnv, seed: int, action: int
) -> tuple[np.ndarray, float, bool, bool]:
    obs0, _ = env.reset(seed=seed)
    _, reward, terminated, truncated, _ = env.step(action)
    return np.asarray(obs0, dtype=np.float64), float(reward), terminated, truncated


def taken_action(agent: SPTDGPQ) -> int:
    sizes = agent.table.sizes()
    if int(sizes.sum()) == 1:
        return int(np.flatnonzero(sizes)[0])
    updated = [i for i, g in enumerate(agent.gps) if g.n_updates == 1]
    assert len(updated) == 1
    return updated[0]


@pytest.mark.parametrize("make_env", [reach_env, truncation_env], ids=["terminal", "truncated"])
@pytest.mark.parametrize("eps1", [0.01, 0.2, 0.5])
def test_single_step_gates(make_env: Any, eps1: float) -> None:
    env = make_env()
    agent = SPTDGPQ(env, seed=0, epsilon1=eps1, **GATE_CFG)
    assert agent.eps1 == eps1
    assert agent.reward_scale == R_MAX
    assert agent.v_max == GATE_CFG["v_max"]
    agent.learn(1)
    a = taken_action(agent)
    obs0, reward, terminated, truncated = first_transition(make_env(), 0, a)
    f0 = agent.features(obs0)
    q_hat = GATE_CFG["v_max"]  # empty table
    r = reward / R_MAX
    if make_env is reach_env:
        assert terminated and not truncated
        assert r == 1.0
        target = r  # terminal: no bootstrap
    else:
        assert truncated and not terminated
        target = r + GATE_CFG["gamma"] * GATE_CFG["v_max"]  # truncation bootstraps
    mean = posterior_mean_one_sample(q_hat, target)
    check_against_sparse_gp(f0, target - q_hat)

    stats = agent.stats
    assert stats.timesteps == 1
    assert stats.gp_updates == 1
    assert stats.attempted_updates == 1  # one sample brings the variance below sigma_tol^2
    should_insert = q_hat - mean > 2 * eps1
    assert stats.successful_updates == int(should_insert)
    assert stats.resets == int(should_insert)
    if should_insert:
        assert int(agent.table.sizes().sum()) == 1
        assert agent.table.sizes()[a] == 1
        assert agent.q_values(obs0)[a] == pytest.approx(mean + eps1, rel=1e-12)
        for g in agent.gps:  # every GP is reset
            assert g.n_basis == 0
            assert g.n_updates == 0
    else:
        assert agent.table.size == 0
        assert agent.gps[a].n_updates == 1
        assert agent.gps[a].n_basis == 1
        # the GP regresses the residual target - Q_hat; mean = Q_hat + residual mean
        assert q_hat + agent.gps[a].mean(f0) == pytest.approx(mean, rel=1e-12)
        for i, g in enumerate(agent.gps):
            if i != a:
                assert g.n_updates == 0


def test_terminal_target_is_not_bootstrapped() -> None:
    """Reach in one step: the inserted value uses q = r (a bootstrap would insert nothing)."""
    agent = SPTDGPQ(reach_env(), seed=0, epsilon1=0.01, **GATE_CFG).learn(1)
    a = taken_action(agent)
    obs0, _, _, _ = first_transition(reach_env(), 0, a)
    value = float(agent.q_values(obs0)[a])
    q_hat = GATE_CFG["v_max"]
    assert value == pytest.approx(posterior_mean_one_sample(q_hat, 1.0) + 0.01)
    bootstrapped = 1.0 + GATE_CFG["gamma"] * q_hat
    assert posterior_mean_one_sample(q_hat, bootstrapped) > q_hat  # would not be inserted


def test_truncated_target_is_bootstrapped() -> None:
    agent = SPTDGPQ(truncation_env(), seed=0, epsilon1=0.01, **GATE_CFG).learn(1)
    a = taken_action(agent)
    obs0, reward, _, truncated = first_transition(truncation_env(), 0, a)
    assert truncated
    r = reward / R_MAX
    q_hat = GATE_CFG["v_max"]
    value = float(agent.q_values(obs0)[a])
    with_bootstrap = posterior_mean_one_sample(q_hat, r + GATE_CFG["gamma"] * q_hat) + 0.01
    without = posterior_mean_one_sample(q_hat, r) + 0.01
    assert value == pytest.approx(with_bootstrap, rel=1e-12)
    assert value != pytest.approx(without, rel=1e-3)


def test_low_variance_blocks_further_gp_updates() -> None:
    """Once GP_a's variance at s is <= sigma_tol^2 (and no reset happened), s is not re-used."""
    env = reach_env(actions=(1.0,))
    agent = SPTDGPQ(env, seed=0, epsilon1=0.5, **GATE_CFG).learn(3)  # 3 one-step episodes
    assert agent.stats.timesteps == 3
    assert agent.stats.episodes == 3
    assert agent.stats.successes == 3
    assert agent.stats.gp_updates == 1
    assert agent.stats.attempted_updates == 1
    assert agent.stats.successful_updates == 0
    assert agent.gps[0].n_updates == 1


def test_horizon_one_env_with_lemma1_r_max_rule_is_usable() -> None:
    try:
        task = ReachAvoidTask(Box([0.0], [0.0]), Ball([5.0], 0.5), Ball([-1.0], 0.1), horizon=1)
        env = ReachAvoidEnv(
            LinearSystem([[0.0]], [[1.0]], dt=0.1),
            task,
            [1.0, 2.0],
            reward_kwargs={"r_max_rule": "lemma1"},
        )
    except ConfigError:
        return  # rejecting T = 1 up front would be a fix too
    assert getattr(env.reward_fn, "r_max", 1.0) > 0
    SPTDGPQ(env, seed=0).learn(3)


# --------------------------------------------------------------------------- learn() contract


def test_callback_false_stops_early() -> None:
    calls: list[int] = []

    def cb(agent: SPTDGPQ) -> bool:
        calls.append(agent.num_timesteps)
        return agent.num_timesteps < 10

    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(1000, callback=cb)
    assert agent.num_timesteps == 10
    assert agent.stats.timesteps == 10
    assert calls == list(range(1, 11))


def test_callback_none_continues() -> None:
    n = 0

    def cb(agent: SPTDGPQ) -> None:
        nonlocal n
        n += 1

    SPTDGPQ(gym.make(PITCH), seed=0).learn(50, callback=cb)
    assert n == 50


def test_learn_zero_is_a_noop(tmp_path: Path) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0)
    before = agent.get_stats()
    out = agent.learn(0, log_dir=tmp_path)
    assert out is agent
    assert agent.num_timesteps == 0
    assert agent.table.size == 0
    assert all(g.n_updates == 0 for g in agent.gps)
    after = agent.get_stats()
    for key in STATS_KEYS - {"time/wall_s", "time/compile_s", "time/steps_per_s"}:
        assert after[key] == before[key], key
    # learn(0) + learn(n) == learn(n)
    agent.learn(300)
    ref = SPTDGPQ(gym.make(PITCH), seed=0).learn(300)
    _assert_same_table(agent, ref)


@pytest.mark.parametrize("steps", [-1, 2.5, True, "10"])
def test_learn_bad_total_timesteps(steps: Any) -> None:
    with pytest.raises(ConfigError, match="total_timesteps"):
        SPTDGPQ(gym.make(PITCH), seed=0).learn(steps)


def test_learn_bad_log_interval() -> None:
    with pytest.raises(ConfigError, match="log_interval"):
        SPTDGPQ(gym.make(PITCH), seed=0).learn(10, log_interval=0)


def test_progress_csv(tmp_path: Path) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(500, log_dir=tmp_path, log_interval=100)
    path = tmp_path / "progress.csv"
    assert path.is_file()
    rows = list(csv.DictReader(path.read_text().splitlines()))
    assert len(rows) == 5
    assert set(rows[0]) == STATS_KEYS
    assert [int(r["time/timesteps"]) for r in rows] == [100, 200, 300, 400, 500]
    assert int(rows[-1]["train/table_size"]) == agent.table.size


def test_progress_csv_final_row_when_not_a_multiple(tmp_path: Path) -> None:
    SPTDGPQ(gym.make(PITCH), seed=0).learn(250, log_dir=tmp_path, log_interval=100)
    rows = list(csv.DictReader((tmp_path / "progress.csv").read_text().splitlines()))
    assert [int(r["time/timesteps"]) for r in rows] == [100, 200, 250]


def test_progress_bar_runs(capsys: pytest.CaptureFixture[str]) -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0).learn(20, progress_bar=True)
    assert agent.num_timesteps == 20


def test_get_stats_keys() -> None:
    agent = SPTDGPQ(gym.make(PITCH), seed=0)
    assert set(agent.get_stats()) == STATS_KEYS
    agent.learn(200)
    stats = agent.get_stats()
    assert set(stats) == STATS_KEYS
    assert stats["time/timesteps"] == 200
    assert stats["train/table_size"] == agent.table.size
    assert stats["train/successful_updates"] <= stats["train/attempted_updates"]
    assert stats["train/attempted_updates"] <= stats["train/gp_updates"] <= 200
    assert stats["rollout/successes"] <= stats["time/episodes"]
    assert 0.0 <= stats["rollout/success_rate_100"] <= 1.0
    json.dumps(stats)


@pytest.mark.parametrize("bootstrap", ["max", "same"])
def test_bootstrap_max_or_same_action(bootstrap: str) -> None:
    """DGPQ bootstraps from max_a Q(s'); the paper's Algorithm 1 (line 14) from Q(s', a_t)."""
    agent = SPTDGPQ(truncation_env(), seed=0, epsilon1=0.01, bootstrap=bootstrap, **GATE_CFG)
    env = truncation_env()
    obs0, _ = env.reset(seed=0)
    obs1, reward, _, truncated, _ = env.step(0)
    assert truncated
    f0, f1 = agent.features(obs0), agent.features(obs1)
    agent.table.update(f0, 1, 0.3)
    agent.table.update(f1, 0, 0.3)
    q0, q1 = agent.q_values(obs0), agent.q_values(obs1)
    assert q0[0] > q0[1]  # action 0 is greedy at s0 ...
    assert q1[1] > q1[0]  # ... but action 1 is better at s1
    seen: list[float] = []
    update = agent.gps[0]._update

    def spy(x: np.ndarray, y: float) -> bool:
        seen.append(y)
        return update(x, y)

    agent.gps[0]._update = spy  # type: ignore[method-assign]
    agent.learn(1)
    boot = q1.max() if bootstrap == "max" else q1[0]
    expected = reward / R_MAX + GATE_CFG["gamma"] * boot - q0[0]  # residual vs the prior
    assert seen == [pytest.approx(expected, rel=1e-12)]


def test_bootstrap_config_checked() -> None:
    with pytest.raises(ConfigError, match="bootstrap"):
        DGPQConfig(bootstrap="mean")  # type: ignore[arg-type]


def test_numpy_fallback_trains_identically(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled table kernels and the numpy ones give the same run, bit for bit."""
    from spt_dgpq.learner.dgpq import kernels

    a = SPTDGPQ(gym.make(MOTOR), seed=3).learn(3000)
    for name, fn in {
        "values_one": kernels._values_one_py,
        "values_many": kernels._values_many_py,
        "insert_point": kernels._insert_py,
        "rebuild_buckets": kernels._rebuild_py,
    }.items():
        monkeypatch.setattr(kernels, name, fn)
    b = SPTDGPQ(gym.make(MOTOR), seed=3).learn(3000)
    _assert_same_table(a, b)
    obs = random_obs(a, 100, seed=2)
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))


@pytest.mark.parametrize("field", ["obs_scale", "obs_offset", "state_scale"])
def test_config_complex_vectors_rejected(field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        DGPQConfig(**{field: [1.0 + 2.0j, 1.0]})


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("deploy", "best"),
        ("lipschitz_lower", 0.0),
        ("lipschitz_lower", -1.0),
        ("lower_floor", math.nan),
    ],
)
def test_config_deploy_fields_checked(field: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=field):
        DGPQConfig(**{field: value})


def test_lipschitz_lower_defaults_to_ten_times_lipschitz() -> None:
    assert DGPQConfig(lipschitz=0.3).lipschitz_lower_resolved == pytest.approx(3.0)
    assert DGPQConfig(lipschitz=0.3, lipschitz_lower=2.0).lipschitz_lower_resolved == 2.0
