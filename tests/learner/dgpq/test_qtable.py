"""Tests for :mod:`spt_dgpq.learner.dgpq.qtable` (DGPQ's Lipschitz Q table, Eq. 7)."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError, SaveFileError
from spt_dgpq.learner.dgpq import kernels
from spt_dgpq.learner.dgpq.lower import LipschitzLowerTable
from spt_dgpq.learner.dgpq.qtable import LipschitzQTable, Metric

METRICS: tuple[Metric, ...] = ("l1", "l2", "linf")
SCALE = np.array([1.0, 2.5, 0.3])


def brute_distance(x: np.ndarray, y: np.ndarray, metric: str, scale: np.ndarray) -> float:
    """Reference distance on ``scale * (x - y)`` with a plain Python loop."""
    parts = [abs(float(w) * (float(a) - float(b))) for a, b, w in zip(x, y, scale, strict=True)]
    if metric == "l1":
        return sum(parts)
    if metric == "l2":
        return math.sqrt(sum(p * p for p in parts))
    return max(parts)


def brute_values(
    s: np.ndarray,
    points: list[tuple[np.ndarray, int, float]],
    n_actions: int,
    lipschitz: float,
    v_max: float,
    metric: str,
    scale: np.ndarray,
) -> np.ndarray:
    """Eq. 7 by a double loop over actions and (all ever offered) points."""
    out = np.full(n_actions, v_max)
    for a in range(n_actions):
        for p, pa, mu in points:
            if pa == a:
                out[a] = min(out[a], mu + lipschitz * brute_distance(s, p, metric, scale))
    return out


def random_table(
    rng: np.random.Generator,
    metric: Metric,
    n_updates: int = 300,
    n_actions: int = 4,
    lipschitz: float = 2.0,
    v_max: float = 5.0,
    scale: np.ndarray | None = SCALE,
) -> tuple[LipschitzQTable, list[tuple[np.ndarray, int, float]]]:
    """A table after random updates, plus the list of every point offered to it."""
    dim = 3 if scale is None else scale.shape[0]
    table = LipschitzQTable(n_actions, dim, lipschitz, v_max, metric=metric, scale=scale)
    offered: list[tuple[np.ndarray, int, float]] = []
    for _ in range(n_updates):
        s = rng.uniform(-1.0, 1.0, size=dim)
        a = int(rng.integers(n_actions))
        mu = float(rng.uniform(-3.0, 6.0))
        table.update(s, a, mu)
        offered.append((s, a, mu))
    return table, offered


# --------------------------------------------------------------------------- values


@pytest.mark.parametrize("metric", METRICS)
def test_values_match_brute_force(metric: Metric) -> None:
    rng = np.random.default_rng(11)
    table, offered = random_table(rng, metric)
    assert 0 < table.size < len(offered)  # pruning and rejection both happened
    for _ in range(60):
        s = rng.uniform(-1.5, 1.5, size=3)
        # Pruned / rejected points are never the unique minimum, so all offered points give
        # the same function.
        expected = brute_values(s, offered, 4, 2.0, 5.0, metric, SCALE)
        np.testing.assert_allclose(table.values(s), expected, rtol=1e-12, atol=1e-12)
        # The stored points alone give it too.
        stored = [(p, a, m) for a in range(4) for p, m in zip(*table.points(a), strict=True)]
        expected_stored = brute_values(s, stored, 4, 2.0, 5.0, metric, SCALE)
        np.testing.assert_allclose(table.values(s), expected_stored, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("metric", METRICS)
def test_value_and_batch_equal_values_exactly(
    metric: Metric, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(5)
    table, _ = random_table(rng, metric, n_updates=200)
    states = rng.uniform(-1.5, 1.5, size=(37, 3))
    singles = np.stack([table.values(s) for s in states])
    np.testing.assert_array_equal(table.values_batch(states), singles)
    for k in (0, 7):
        for a in range(4):
            assert table.value(states[k], a) == singles[k, a]
    # The pure-numpy kernels give the same bits as the compiled ones.
    for name in ("values_one", "values_many"):
        monkeypatch.setattr(kernels, name, getattr(kernels, f"_{name}_py"))
    np.testing.assert_array_equal(table.values_batch(states), singles)
    np.testing.assert_array_equal(np.stack([table.values(s) for s in states]), singles)
    assert table.values_batch(np.empty((0, 3))).shape == (0, 4)


def test_empty_table_is_v_max() -> None:
    table = LipschitzQTable(3, 2, lipschitz=1.0, v_max=-0.25)
    assert table.size == 0
    np.testing.assert_array_equal(table.sizes(), [0, 0, 0])
    np.testing.assert_array_equal(table.values([0.3, -7.0]), [-0.25] * 3)
    np.testing.assert_array_equal(table.values_batch(np.ones((4, 2))), np.full((4, 3), -0.25))
    assert table.value([0.0, 0.0], 2) == -0.25
    pts, mu = table.points(1)
    assert pts.shape == (0, 2) and mu.shape == (0,)
    # One action filled, the others stay at v_max.
    table.update([0.0, 0.0], 1, -1.0)
    np.testing.assert_array_equal(table.values([0.0, 0.0]), [-0.25, -1.0, -0.25])
    np.testing.assert_array_equal(table.values([0.5, 0.0]), [-0.25, -0.5, -0.25])
    np.testing.assert_array_equal(table.values([2.0, 0.0]), [-0.25, -0.25, -0.25])


def test_scale_weights_the_distance() -> None:
    table = LipschitzQTable(1, 2, lipschitz=1.0, v_max=100.0, metric="l1", scale=[1.0, 10.0])
    table.update([0.0, 0.0], 0, 0.0)
    assert table.value([1.0, 0.0], 0) == 1.0
    assert table.value([0.0, 1.0], 0) == 10.0
    np.testing.assert_array_equal(table.points(0)[0], [[0.0, 0.0]])  # unscaled coordinates
    l2 = LipschitzQTable(1, 2, lipschitz=2.0, v_max=100.0, metric="l2", scale=[3.0, 4.0])
    l2.update([0.0, 0.0], 0, 1.0)
    assert l2.value([1.0, 1.0], 0) == 1.0 + 2.0 * 5.0
    linf = LipschitzQTable(1, 2, lipschitz=2.0, v_max=100.0, metric="linf", scale=[3.0, 4.0])
    linf.update([0.0, 0.0], 0, 1.0)
    assert linf.value([1.0, 1.0], 0) == 1.0 + 2.0 * 4.0


# --------------------------------------------------------------------------- update / prune


def test_pruning_hand_made() -> None:
    table = LipschitzQTable(2, 1, lipschitz=1.0, v_max=10.0)
    assert table.update([0.0], 0, 0.0)
    assert table.update([2.0], 0, 1.0)
    assert table.update([2.0], 1, 1.0)  # other action, must be untouched
    # Cone -0.5 + |x - 1|: at 2 gives 0.5 <= 1 (removes it), at 0 gives 0.5 > 0 (keeps it).
    assert table.update([1.0], 0, -0.5)
    pts, mu = table.points(0)
    np.testing.assert_array_equal(pts, [[0.0], [1.0]])
    np.testing.assert_array_equal(mu, [0.0, -0.5])
    np.testing.assert_array_equal(table.points(1)[1], [1.0])
    np.testing.assert_array_equal(table.sizes(), [2, 1])
    assert table.size == 3 == len(table)


def test_pruning_boundary_equality_removes() -> None:
    table = LipschitzQTable(1, 1, lipschitz=1.0, v_max=10.0)
    table.update([0.0], 0, 0.0)
    table.update([2.0], 0, 1.0)
    # mu + L d = 0 + 1 == 1 = mu_j: dominated (<=), removed; (0, 0) is not (0 + 1 > 0).
    assert table.update([1.0], 0, 0.0)
    np.testing.assert_array_equal(table.points(0)[0], [[0.0], [1.0]])
    # A cone that dominates everything replaces everything.
    assert table.update([0.5], 0, -5.0)
    np.testing.assert_array_equal(table.points(0)[0], [[0.5]])


def test_dominated_new_point_is_not_inserted() -> None:
    table = LipschitzQTable(2, 1, lipschitz=1.0, v_max=10.0)
    table.update([0.0], 0, 0.0)
    before = table.state_dict()
    assert not table.update([1.0], 0, 1.0)  # 0 + |1 - 0| <= 1: boundary counts as dominated
    assert not table.update([1.0], 0, 3.0)
    assert not table.update([0.0], 0, 0.0)  # exact duplicate
    assert not table.update([5.0], 1, 10.0)  # mu >= v_max: never below the cap
    assert not table.update([5.0], 1, 11.0)
    after = table.state_dict()
    for key, value in before.items():
        np.testing.assert_array_equal(after[key], value)
    assert table.update([1.0], 0, 0.999)  # just below the cone: inserted, prunes nothing
    assert table.size == 2
    assert table.update([5.0], 1, 9.999)


@pytest.mark.parametrize("metric", METRICS)
def test_update_is_min_with_new_cone(metric: Metric) -> None:
    """After update, Q_new = min(Q_old, mu + L d(s, .), v_max) exactly at probe points."""
    rng = np.random.default_rng(23)
    table = LipschitzQTable(3, 3, lipschitz=1.5, v_max=4.0, metric=metric, scale=SCALE)
    probes = rng.uniform(-1.5, 1.5, size=(200, 3))
    inserted = 0
    for _ in range(150):
        s = rng.uniform(-1.0, 1.0, size=3)
        a = int(rng.integers(3))
        mu = float(rng.uniform(-3.0, 5.0))
        q_old = table.values_batch(probes)
        q_at_s = table.value(s, a)
        cone = LipschitzQTable(3, 3, lipschitz=1.5, v_max=4.0, metric=metric, scale=SCALE)
        cone.update(s, a, mu)
        expected = np.minimum(q_old, cone.values_batch(probes))
        was_inserted = table.update(s, a, mu)
        assert was_inserted == (mu < q_at_s)
        inserted += was_inserted
        np.testing.assert_array_equal(table.values_batch(probes), expected)
        # No stored point is dominated by another one of the same action.
        pts, mus = table.points(a)
        for j in range(len(mus)):
            d = np.array([brute_distance(pts[j], p, metric, SCALE) for p in pts])
            others = np.arange(len(mus)) != j
            assert not np.any((mus + 1.5 * d <= mus[j])[others])
    assert 0 < inserted < 150


def test_capacity_growth_keeps_blocks() -> None:
    table = LipschitzQTable(3, 2, lipschitz=1e6, v_max=0.0)  # huge L: nothing dominates
    rng = np.random.default_rng(0)
    offered: list[tuple[np.ndarray, int, float]] = []
    for i in range(500):
        s = rng.uniform(size=2)
        a = i % 3 if i < 250 else 2 - i % 3
        mu = -float(rng.uniform(1.0, 2.0))
        assert table.update(s, a, mu)
        offered.append((s, a, mu))
    expected_sizes = np.bincount([pa for _, pa, _ in offered], minlength=3)
    np.testing.assert_array_equal(table.sizes(), expected_sizes)
    assert table.size == 500
    for a in range(3):
        stored_pts, stored_mu = table.points(a)
        mine = [(p, m) for p, pa, m in offered if pa == a]
        np.testing.assert_array_equal(stored_pts, np.array([p for p, _ in mine]))
        np.testing.assert_array_equal(stored_mu, np.array([m for _, m in mine]))
    for s, a, mu in offered[::25]:
        assert table.value(s, a) == mu


def test_update_copies_the_state() -> None:
    table = LipschitzQTable(1, 2, lipschitz=1.0, v_max=1.0)
    s = np.array([0.1, 0.2])
    table.update(s, 0, 0.0)
    s[:] = 9.0
    np.testing.assert_array_equal(table.points(0)[0], [[0.1, 0.2]])
    pts, mu = table.points(0)
    pts[:] = 5.0
    mu[:] = 5.0
    assert table.value([0.1, 0.2], 0) == 0.0


# --------------------------------------------------------------------------- save / load


def assert_same_state(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        va, vb = np.asarray(a[key]), np.asarray(b[key])
        assert va.dtype == vb.dtype or key in ("format", "metric"), key
        np.testing.assert_array_equal(va, vb)


@pytest.mark.parametrize("metric", METRICS)
def test_state_dict_round_trip(metric: Metric) -> None:
    rng = np.random.default_rng(3)
    table, _ = random_table(rng, metric, n_updates=250)
    state = table.state_dict()
    assert isinstance(state["points"], np.ndarray) and state["points"].shape == (table.size, 3)
    copy = LipschitzQTable.from_state_dict(state)
    assert_same_state(copy.state_dict(), state)
    assert (copy.metric, copy.lipschitz, copy.v_max) == (metric, 2.0, 5.0)
    np.testing.assert_array_equal(copy.scale, SCALE)
    # Through np.savez / np.load (scalars come back as 0-d arrays).
    buf = io.BytesIO()
    np.savez(buf, **state)  # type: ignore[arg-type]
    buf.seek(0)
    with np.load(buf) as npz:
        loaded = LipschitzQTable.from_state_dict({k: npz[k] for k in npz.files})
    assert_same_state(loaded.state_dict(), state)
    # Instance load into a table of the same shape (other hyper-parameters are restored).
    target = LipschitzQTable(4, 3, lipschitz=99.0, v_max=0.0)
    target.update(np.zeros(3), 0, -1.0)
    target.load_state_dict(state)
    assert_same_state(target.state_dict(), state)
    # Identical behaviour afterwards, bit for bit.
    probes = rng.uniform(-1.5, 1.5, size=(50, 3))
    for other in (copy, loaded, target):
        np.testing.assert_array_equal(other.values_batch(probes), table.values_batch(probes))
    for _ in range(50):
        s, a, mu = rng.uniform(-1, 1, 3), int(rng.integers(4)), float(rng.uniform(-3, 6))
        assert table.update(s, a, mu) == copy.update(s, a, mu)
    assert_same_state(copy.state_dict(), table.state_dict())


def test_state_dict_empty_round_trip() -> None:
    table = LipschitzQTable(2, 3, lipschitz=1.0, v_max=1.0, metric="linf")
    copy = LipschitzQTable.from_state_dict(table.state_dict())
    assert copy.size == 0
    np.testing.assert_array_equal(copy.values(np.zeros(3)), [1.0, 1.0])
    copy.update(np.zeros(3), 1, 0.0)
    assert copy.value(np.zeros(3), 1) == 0.0


def test_load_state_dict_errors() -> None:
    table = LipschitzQTable(2, 3, lipschitz=1.0, v_max=1.0)
    table.update(np.zeros(3), 1, 0.0)
    state = table.state_dict()
    with pytest.raises(SaveFileError, match="n_actions"):
        LipschitzQTable(3, 3, lipschitz=1.0, v_max=1.0).load_state_dict(state)
    missing = dict(state)
    del missing["mu"]
    with pytest.raises(SaveFileError, match="'mu'"):
        LipschitzQTable.from_state_dict(missing)
    with pytest.raises(SaveFileError, match="format"):
        LipschitzQTable.from_state_dict({**state, "format": "other"})
    with pytest.raises(SaveFileError, match="version"):
        LipschitzQTable.from_state_dict({**state, "version": 99})
    with pytest.raises(SaveFileError, match="lipschitz"):
        LipschitzQTable.from_state_dict({**state, "lipschitz": -1.0})
    with pytest.raises(SaveFileError, match="shapes"):
        LipschitzQTable.from_state_dict({**state, "points": np.zeros((1, 2))})
    with pytest.raises(SaveFileError, match="actions"):
        LipschitzQTable.from_state_dict({**state, "actions": np.array([5])})
    with pytest.raises(SaveFileError, match="finite"):
        LipschitzQTable.from_state_dict({**state, "mu": np.array([np.nan])})
    with pytest.raises(ConfigError):  # SaveFileError is a ConfigError
        LipschitzQTable.from_state_dict(missing)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_actions": 0}, "n_actions"),
        ({"n_actions": 2.5}, "n_actions"),
        ({"n_actions": True}, "n_actions"),
        ({"dim": 0}, "dim"),
        ({"lipschitz": 0.0}, "lipschitz"),
        ({"lipschitz": -1.0}, "lipschitz"),
        ({"lipschitz": math.inf}, "lipschitz"),
        ({"lipschitz": math.nan}, "lipschitz"),
        ({"lipschitz": "big"}, "lipschitz"),
        ({"v_max": math.inf}, "v_max"),
        ({"v_max": math.nan}, "v_max"),
        ({"metric": "l3"}, "metric"),
        ({"scale": [1.0, 1.0]}, "scale"),
        ({"scale": [1.0, 0.0, 1.0]}, "scale"),
        ({"scale": [1.0, -2.0, 1.0]}, "scale"),
        ({"scale": [1.0, math.inf, 1.0]}, "scale"),
        ({"scale": [1.0, math.nan, 1.0]}, "scale"),
        ({"scale": "abc"}, "scale"),
    ],
)
def test_constructor_validation(kwargs: dict[str, Any], field: str) -> None:
    args: dict[str, Any] = {"n_actions": 2, "dim": 3, "lipschitz": 1.0, "v_max": 0.0}
    args.update(kwargs)
    with pytest.raises(ConfigError, match=rf"^{field}:"):
        LipschitzQTable(**args)


def test_call_validation() -> None:
    table = LipschitzQTable(2, 3, lipschitz=1.0, v_max=0.0)
    with pytest.raises(ConfigError, match=r"^s:"):
        table.values([0.0, 0.0])
    with pytest.raises(ConfigError, match=r"^s:"):
        table.values(np.zeros((1, 3)))
    with pytest.raises(ConfigError, match=r"^s:.*finite"):
        table.values([0.0, math.nan, 0.0])
    with pytest.raises(ConfigError, match=r"^s:.*finite"):
        table.value([0.0, math.inf, 0.0], 0)
    with pytest.raises(ConfigError, match=r"^s:"):
        table.update([0.0, 0.0], 0, 0.0)
    with pytest.raises(ConfigError, match=r"^s:.*finite"):
        table.update([0.0, -math.inf, 0.0], 0, -1.0)
    with pytest.raises(ConfigError, match=r"^mu:"):
        table.update([0.0, 0.0, 0.0], 0, math.nan)
    with pytest.raises(ConfigError, match=r"^mu:"):
        table.update([0.0, 0.0, 0.0], 0, -math.inf)
    for bad in (-1, 2, 1.0, True, "0"):
        with pytest.raises(ConfigError, match=r"^a:"):
            table.update([0.0, 0.0, 0.0], bad, -1.0)  # type: ignore[arg-type]
        with pytest.raises(ConfigError, match=r"^a:"):
            table.value([0.0, 0.0, 0.0], bad)  # type: ignore[arg-type]
        with pytest.raises(ConfigError, match=r"^a:"):
            table.points(bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^s:"):
        table.values("abc")
    with pytest.raises(ConfigError, match=r"^s:"):
        table.update(["a", "b", "c"], 0, -1.0)
    with pytest.raises(ConfigError, match=r"^S:"):
        table.values_batch([["a", "b", "c"]])
    with pytest.raises(ConfigError, match=r"^S:"):
        table.values_batch(np.zeros(3))
    with pytest.raises(ConfigError, match=r"^S:"):
        table.values_batch(np.zeros((2, 4)))
    with pytest.raises(ConfigError, match=r"^S:.*finite"):
        table.values_batch(np.array([[0.0, 0.0, math.nan]]))
    assert table.size == 0
    # numpy integer actions are fine.
    assert table.update(np.zeros(3), np.int64(1), -1.0)  # type: ignore[arg-type]
    # Huge but finite states are accepted.
    big = np.array([1e308, -1e308, 0.0])
    assert table.value(big, 0) == 0.0


# --------------------------------------------------------------------------- kernels


def _trajectory_ops(
    rng: np.random.Generator, n: int, dim: int, n_actions: int
) -> list[tuple[np.ndarray, int, float]]:
    """Updates along random walks with decreasing values (the learner's pattern: many prunes,
    compactions and block growth), plus random far points."""
    ops = []
    s = np.zeros(dim)
    for k in range(n):
        s = s + rng.normal(0.0, 0.05, size=dim) if k % 50 else rng.uniform(-1, 1, dim)
        ops.append((s.copy(), int(rng.integers(n_actions)), float(rng.uniform(-1, 1) - k / n)))
    return ops


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("scale", [None, SCALE])
def test_numpy_and_compiled_kernels_agree_bit_for_bit(
    metric: Metric, scale: np.ndarray | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(11)
    ops = _trajectory_ops(rng, 1500, 3, 3)
    queries = rng.uniform(-1.2, 1.2, size=(60, 3))

    def run() -> tuple[list[bool], np.ndarray, list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
        table = LipschitzQTable(3, 3, 0.7, 1.5, metric=metric, scale=scale)
        inserted, vals = [], []
        for k, (s, a, mu) in enumerate(ops):
            inserted.append(table.update(s, a, mu))
            if k % 97 == 0:
                vals.append(table.values_batch(queries))
        pts = [table.points(a) for a in range(3)]
        return inserted, np.stack(vals), pts, table.values_batch(queries)

    compiled = run()
    fallback = {
        "values_one": kernels._values_one_py,
        "values_many": kernels._values_many_py,
        "insert_point": kernels._insert_py,
        "rebuild_buckets": kernels._rebuild_py,
    }
    for name, fn in fallback.items():
        monkeypatch.setattr(kernels, name, fn)
    plain = run()
    assert compiled[0] == plain[0]
    np.testing.assert_array_equal(compiled[1], plain[1])
    for (p1, m1), (p2, m2) in zip(compiled[2], plain[2], strict=True):
        np.testing.assert_array_equal(p1, p2)
        np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(compiled[3], plain[3])
    # and both equal the brute force over the surviving points
    stored = [(p, a, m) for a in range(3) for p, m in zip(*compiled[2][a], strict=True)]
    for q, row in zip(queries, compiled[3], strict=True):
        np.testing.assert_allclose(
            row,
            brute_values(q, stored, 3, 0.7, 1.5, metric, np.ones(3) if scale is None else scale),
            rtol=1e-12,
            atol=1e-12,
        )


# --------------------------------------------------------------------------- lower table


@pytest.mark.parametrize("metric", METRICS)
def test_lower_table_is_the_max_of_lower_cones(metric: Metric) -> None:
    rng = np.random.default_rng(3)
    table = LipschitzLowerTable(3, 2, lipschitz=1.5, metric=metric)
    assert np.isneginf(table.values([0.0, 0.0])).all()
    offered: list[tuple[np.ndarray, int, float]] = []
    for _ in range(300):
        s, a, g = rng.uniform(-1, 1, 2), int(rng.integers(3)), float(rng.uniform(-1, 1))
        below = g <= table.values(s)[a]
        assert table.update(s, a, g) == (not below)  # stored iff above the envelope at s
        offered.append((s, a, g))
    norm = {"l1": 1, "l2": 2, "linf": np.inf}[metric]
    for q in rng.uniform(-1.2, 1.2, size=(40, 2)):
        want = np.full(3, -np.inf)
        for s, a, g in offered:
            want[a] = max(want[a], g - 1.5 * np.linalg.norm(q - s, ord=norm))
        np.testing.assert_allclose(table.values(q), want, rtol=1e-12, atol=1e-12)
    batch = rng.uniform(-1, 1, size=(9, 2))
    np.testing.assert_array_equal(
        table.values_batch(batch), np.stack([table.values(b) for b in batch])
    )
    copy = LipschitzLowerTable(3, 2, lipschitz=1.5, metric=metric)
    copy.load_state_dict(table.state_dict())
    for a in range(3):
        np.testing.assert_array_equal(copy.points(a)[1], table.points(a)[1])
    assert copy.size == table.size == int(table.sizes().sum())


def test_lower_table_rejects_bad_values() -> None:
    table = LipschitzLowerTable(2, 2, lipschitz=1.0)
    with pytest.raises(ConfigError, match="value"):
        table.update([0.0, 0.0], 0, float("nan"))
    with pytest.raises(ConfigError):
        table.update([0.0, 0.0], 5, 0.0)
