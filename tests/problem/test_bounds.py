"""Tests for :mod:`spt_dgpq.bounds` (Eq. 8 and Lemma 2 / Eq. 12 of the paper)."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError
from spt_dgpq.bounds import (
    BoundReport,
    discounted_horizon_sum,
    eps_rec,
    eps_rec_report,
    r_max_for_eps_rec,
    r_max_lower_bound,
    r_max_monotonicity_bound,
)


def value(reach_time: int, rewards: np.ndarray, gamma: float, r_max: float) -> float:
    """Return ``gamma^t_rec * r_max + sum_{t < t_rec} gamma^t r_t`` (Lemma 1 and Eq. 13)."""
    assert rewards.shape == (reach_time,)
    return gamma**reach_time * r_max + float(np.sum(gamma ** np.arange(reach_time) * rewards))


# --------------------------------------------------------------------------- paper numbers


def test_discounted_horizon_sum_matches_loop() -> None:
    for gamma, horizon in [(0.95, 100), (0.5, 1), (0.999, 3000), (0.1, 7)]:
        expected = math.fsum(gamma**t for t in range(horizon + 1))
        assert discounted_horizon_sum(gamma, horizon) == pytest.approx(expected, rel=1e-13)
    assert discounted_horizon_sum(0.5, 1) == 1.5


def test_paper_worked_example() -> None:
    """§V-A: eps=0.1, gamma=0.95, T=100, d_max=10 -> r_max >= 33590.8; r_max=1e5 -> 7.99."""
    bound = r_max_lower_bound(10.0, 0.95, 100)
    assert round(bound, 1) == 33590.8
    assert bound == pytest.approx(33590.763941355, rel=1e-12)
    assert round(eps_rec(0.1, 0.95, 100, 10.0, 1e5), 2) == 7.99
    report = eps_rec_report(0.1, 0.95, 100, 10.0, 1e5)
    assert report == BoundReport(bound, eps_rec(0.1, 0.95, 100, 10.0, 1e5), False, "")


@pytest.mark.parametrize("eps", [0.05, 0.1])
def test_paper_case_study_is_vacuous(eps: float) -> None:
    """§VI-F claims eps_rec ~= 1.2 for r_max=20, d_max=1.5, T=30, gamma=0.95: it is vacuous."""
    assert eps_rec(eps, 0.95, 30, 1.5, 20.0) == math.inf
    report = eps_rec_report(eps, 0.95, 30, 1.5, 20.0)
    assert report.vacuous and report.eps_rec == math.inf
    assert round(report.r_max_lower_bound, 2) == 111.27
    assert "r_max=20 is below the Eq. 8 lower bound 111.27" in report.reason
    expected_arg = {0.05: "-4.57513", 0.1: "-4.58678"}[eps]
    assert f"= {expected_arg} <= 0" in report.reason
    # What it would take (documented in the module docstring).
    need_12 = {0.05: 1867.8, 0.1: 1871.7}[eps]
    assert round(r_max_for_eps_rec(1.2, eps, 0.95, 30, 1.5), 1) == need_12
    need_2 = {0.05: 1143.6, 0.1: 1146.0}[eps]
    assert round(r_max_for_eps_rec(2.0, eps, 0.95, 30, 1.5), 1) == need_2


def test_eq8_bound_alone_is_not_enough_for_eq12() -> None:
    """At r_max exactly at Eq. 8's bound the log argument is -eps/(gamma^T r_max) < 0."""
    bound = r_max_lower_bound(10.0, 0.95, 100)
    report = eps_rec_report(0.1, 0.95, 100, 10.0, bound)
    assert report.vacuous and math.isinf(report.eps_rec)
    assert "meets the Eq. 8 lower bound" in report.reason
    assert "33607.7" in report.reason
    # With eps = 0, Eq. 8's bound is exactly the boundary between finite and vacuous.
    assert eps_rec(0.0, 0.95, 100, 10.0, bound * (1 + 1e-9)) < math.inf
    assert eps_rec(0.0, 0.95, 100, 10.0, bound * (1 - 1e-9)) == math.inf


def test_never_nan_and_extreme_inputs() -> None:
    assert eps_rec(0.1, 0.5, 5000, 10.0, 1e300) == math.inf  # gamma^-T overflows
    assert r_max_lower_bound(1.0, 0.5, 5000) == math.inf
    assert eps_rec(0.0, 0.9, 10, 1e-300, 1e300) == 0.0  # ratio underflows
    expected_log = math.log(1e-300 * discounted_horizon_sum(0.5, 1100)) + 1100 * math.log(2.0)
    assert r_max_lower_bound(1e-300, 0.5, 1100) == pytest.approx(math.exp(expected_log))
    rng = np.random.default_rng(0)
    for _ in range(500):
        args = (
            float(rng.uniform(0, 1)),
            float(rng.uniform(0.01, 0.999)),
            int(rng.integers(1, 400)),
            float(10 ** rng.uniform(-3, 3)),
            float(10 ** rng.uniform(-3, 12)),
        )
        out = eps_rec(*args)
        assert not math.isnan(out) and out > 0
        assert eps_rec_report(*args).vacuous == math.isinf(out)


# --------------------------------------------------------------------------- monotonicity


def test_eps_rec_decreases_with_r_max_and_tends_to_zero() -> None:
    eps, gamma, horizon, d_max = 0.1, 0.95, 100, 10.0
    start = r_max_lower_bound(d_max, gamma, horizon) * 1.001 + 100.0
    r_values = start * np.logspace(0, 12, 60)
    bounds = [eps_rec(eps, gamma, horizon, d_max, float(r)) for r in r_values]
    assert all(math.isfinite(b) for b in bounds)
    assert all(b1 > b2 for b1, b2 in itertools.pairwise(bounds))
    assert bounds[-1] < 1e-8  # -> log_gamma(1) = 0
    assert eps_rec(eps, gamma, horizon, d_max, 1e200) > 0.0
    assert eps_rec(eps, gamma, horizon, d_max, 1e200) < 1e-150
    # Also grows with eps and d_max.
    assert eps_rec(0.2, gamma, horizon, d_max, 1e5) > eps_rec(0.1, gamma, horizon, d_max, 1e5)
    assert eps_rec(0.1, gamma, horizon, 11.0, 1e5) > eps_rec(0.1, gamma, horizon, 10.0, 1e5)


def test_r_max_for_eps_rec_inverts_eq12() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        eps, gamma = float(rng.uniform(0, 2)), float(rng.uniform(0.5, 0.999))
        horizon, d_max = int(rng.integers(1, 200)), float(rng.uniform(0.1, 10))
        target = float(rng.uniform(0.01, 50))
        if gamma**target < 1e-3:  # eps_rec is ill-conditioned near the vacuous boundary
            continue
        r_max = r_max_for_eps_rec(target, eps, gamma, horizon, d_max)
        assert eps_rec(eps, gamma, horizon, d_max, r_max) == pytest.approx(target, rel=1e-9)
        assert r_max > r_max_lower_bound(d_max, gamma, horizon)


# --------------------------------------------------------------------------- Lemma 2 algebra


def test_lemma2_brute_force() -> None:
    """If the reach time is later by more than eps_rec steps, the value gap exceeds eps.

    Contrapositive of Lemma 2: v* - v^pi <= eps implies dt <= eps_rec. Rewards before
    reaching lie in [-d_max, 0]; checked on random sequences and on the worst case of Eq. 13
    (r* = -d_max everywhere, r^pi = 0 everywhere), for random parameters with r_max above the
    bound.
    """
    rng = np.random.default_rng(2024)
    checked = 0
    for _ in range(300):
        gamma = float(rng.uniform(0.8, 0.999))
        horizon = int(rng.integers(5, 80))
        d_max = float(rng.uniform(0.05, 5.0))
        eps = float(rng.uniform(0.0, 1.0))
        lower = r_max_lower_bound(d_max, gamma, horizon)
        r_max = float(lower * 10 ** rng.uniform(0.05, 4.0) + eps / gamma**horizon)
        bound = eps_rec(eps, gamma, horizon, d_max, r_max)
        assert math.isfinite(bound)
        first_late = math.floor(bound) + 1  # smallest integer dt > eps_rec
        for _ in range(5):
            t_star = int(rng.integers(0, horizon + 1))
            dt = first_late + int(rng.integers(0, 5))
            opt_worst = np.full(t_star, -d_max)
            pi_worst = np.zeros(t_star + dt)
            gap = value(t_star, opt_worst, gamma, r_max) - value(
                t_star + dt, pi_worst, gamma, r_max
            )
            assert gap > eps
            for _ in range(3):
                opt = rng.uniform(-d_max, 0.0, size=t_star)
                pi = rng.uniform(-d_max, 0.0, size=t_star + dt)
                gap = value(t_star, opt, gamma, r_max) - value(t_star + dt, pi, gamma, r_max)
                assert gap > eps
            checked += 1
    assert checked == 1500


def test_lemma2_chain_is_tight_at_eps_rec() -> None:
    """The last bound of Eq. 13 (t* = T) equals eps exactly at dt = eps_rec."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        gamma = float(rng.uniform(0.5, 0.999))
        horizon = int(rng.integers(1, 200))
        d_max, eps = float(rng.uniform(0.1, 5.0)), float(rng.uniform(0.0, 2.0))
        r_max = r_max_lower_bound(d_max, gamma, horizon) * float(rng.uniform(1.5, 100.0))
        bound = eps_rec(eps, gamma, horizon, d_max, r_max)
        s_t = discounted_horizon_sum(gamma, horizon)

        def chain(
            dt: float, g: float = gamma, n: int = horizon, r: float = r_max, ds: float = d_max * s_t
        ) -> float:
            return float(g**n * (1 - g**dt) * r - ds)

        assert chain(bound) == pytest.approx(eps, abs=1e-9 * r_max)
        assert chain(bound * 1.01 + 1e-6) > eps
        assert chain(bound * 0.99) < eps


def test_eq8_does_not_give_lemma1() -> None:
    """Eq. 11's ``gamma^t1 - gamma^t2 >= gamma^T`` is false: Eq. 8 does not give Lemma 1.

    Paper's own example (gamma=0.95, T=100, d_max=10, r_max=1e5 >= 33590.8): reaching at 99
    with rewards -d_max is worth less than reaching at 100 with rewards 0.
    """
    gamma, horizon, d_max, r_max = 0.95, 100, 10.0, 1e5
    assert r_max > r_max_lower_bound(d_max, gamma, horizon)
    early = value(99, np.full(99, -d_max), gamma, r_max)
    late = value(100, np.zeros(100), gamma, r_max)
    assert round(early, 2) == 424.46 and round(late, 2) == 592.05
    assert early < late
    assert round(r_max_monotonicity_bound(d_max, gamma, horizon), 1) == 637834.5
    assert round(r_max_monotonicity_bound(1.5, 0.95, 30), 1) == 2055.6
    assert r_max_monotonicity_bound(1.0, 0.9, 1) == 0.0
    assert r_max_monotonicity_bound(1.0, 0.1, 2000) == math.inf


def test_lemma1_monotonicity_bound_is_exact() -> None:
    """Earlier reaching is never worse iff r_max >= r_max_monotonicity_bound (tight)."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        gamma, horizon = float(rng.uniform(0.8, 0.999)), int(rng.integers(2, 60))
        d_max = float(rng.uniform(0.1, 3.0))
        bound = r_max_monotonicity_bound(d_max, gamma, horizon)
        assert bound > r_max_lower_bound(d_max, gamma, horizon)
        # Above the bound: every pair t1 < t2 and worst/random rewards keep monotonicity.
        r_max = bound * (1 + 1e-9)
        for _ in range(5):
            t1 = int(rng.integers(0, horizon))
            t2 = int(rng.integers(t1 + 1, horizon + 1))
            early = value(t1, np.full(t1, -d_max), gamma, r_max)
            assert early >= value(t2, np.zeros(t2), gamma, r_max)
            early = value(t1, rng.uniform(-d_max, 0, t1), gamma, r_max)
            assert early >= value(t2, rng.uniform(-d_max, 0, t2), gamma, r_max)
        # Below it the worst case t1 = T-1, t2 = T breaks it.
        r_max = bound * (1 - 1e-6)
        early = value(horizon - 1, np.full(horizon - 1, -d_max), gamma, r_max)
        assert early < value(horizon, np.zeros(horizon), gamma, r_max)


# --------------------------------------------------------------------------- validation

GOOD: dict[str, Any] = {"eps": 0.1, "gamma": 0.95, "T": 100, "d_max": 10.0, "r_max": 1e5}


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("gamma", 0.0),
        ("gamma", 1.0),
        ("gamma", -0.5),
        ("gamma", 1.5),
        ("gamma", math.nan),
        ("gamma", "0.9"),
        ("T", 0),
        ("T", -3),
        ("T", 10.0),
        ("T", 10.5),
        ("T", True),
        ("d_max", 0.0),
        ("d_max", -1.0),
        ("d_max", math.inf),
        ("r_max", 0.0),
        ("r_max", -20.0),
        ("r_max", math.inf),
        ("r_max", math.nan),
        ("eps", -0.1),
        ("eps", math.inf),
        ("eps", None),
    ],
)
def test_validation(field: str, bad: Any) -> None:
    kwargs = {**GOOD, field: bad}
    with pytest.raises(ConfigError, match=rf"^{field}:"):
        eps_rec(**kwargs)
    with pytest.raises(ConfigError, match=rf"^{field}:"):
        eps_rec_report(**kwargs)
    if field in ("gamma", "T"):
        with pytest.raises(ConfigError, match=rf"^{field}:"):
            discounted_horizon_sum(kwargs["gamma"], kwargs["T"])
    if field in ("gamma", "T", "d_max"):
        with pytest.raises(ConfigError, match=rf"^{field}:"):
            r_max_lower_bound(kwargs["d_max"], kwargs["gamma"], kwargs["T"])
    if field != "r_max":
        with pytest.raises(ConfigError, match=rf"^{field}:"):
            r_max_for_eps_rec(2.0, kwargs["eps"], kwargs["gamma"], kwargs["T"], kwargs["d_max"])


def test_validation_target_and_numpy_scalars() -> None:
    for bad in (0.0, -1.0, math.inf):
        with pytest.raises(ConfigError, match=r"^target:"):
            r_max_for_eps_rec(bad, 0.1, 0.95, 100, 10.0)
    # numpy scalars are accepted.
    horizon: Any = np.int64(100)
    out = eps_rec(np.float64(0.1), np.float64(0.95), horizon, float(np.float32(10.0)), 1e5)
    assert round(out, 2) == 7.99
