"""Tests for :mod:`spt_dgpq.stl`: hand values, online == offline, rtamt and stlpy oracles."""

from __future__ import annotations

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError
from spt_dgpq.sets import Ball
from spt_dgpq.stl import (
    ReachAvoidMonitor,
    WindowedReachAvoidMonitor,
    always_robustness,
    eventually_robustness,
    reach_avoid_robustness,
    task_robustness,
    windowed_reach_avoid_robustness,
)
from spt_dgpq.tasks import ReachAvoidTask

D_T = np.array([3.0, 1.0, 2.0, -0.5, 4.0, 5.0])
D_U = np.array([2.0, 1.5, 3.0, 0.2, 1.0, -1.0])
MARGIN = 0.1


def random_traces(seed, count, min_len=2, max_len=60):
    """Random (d_target, d_unsafe, margin) traces; some samples are exactly 0 (boundary)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(min_len, max_len + 1))
        dt = rng.normal(0.5, 1.0, n) * rng.choice([0.1, 1.0, 10.0])
        du = rng.normal(0.5, 1.0, n) * rng.choice([0.1, 1.0, 10.0])
        dt[rng.random(n) < 0.05] = 0.0
        margin = float(rng.choice([0.0, 0.25, 0.5]))
        du[rng.random(n) < 0.05] = margin
        yield dt, du, margin


# --------------------------------------------------------------------------- hand values


def test_eventually_hand_values():
    np.testing.assert_array_equal(eventually_robustness(D_T), [-3, -1, -1, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(eventually_robustness([2.0]), [-2.0])


def test_always_hand_values():
    np.testing.assert_allclose(
        always_robustness(D_U, MARGIN), [1.9, 1.4, 1.4, 0.1, 0.1, -1.1], rtol=0, atol=1e-15
    )
    np.testing.assert_array_equal(always_robustness(D_U), [2.0, 1.5, 1.5, 0.2, 0.2, -1.0])


def test_reach_avoid_hand_values():
    np.testing.assert_allclose(
        reach_avoid_robustness(D_T, D_U, MARGIN),
        [-3, -1, -1, 0.1, 0.1, -1.1],
        rtol=0,
        atol=1e-15,
    )


def test_windowed_hand_values():
    # window 2: reach = max(-d_T) over the last two samples, avoid = min(d_U - m) likewise
    np.testing.assert_allclose(
        windowed_reach_avoid_robustness(D_T, D_U, 2, MARGIN),
        [-3, -1, -1, 0.1, 0.1, -4],
        rtol=0,
        atol=1e-15,
    )
    # window 1: the current sample only
    np.testing.assert_allclose(
        windowed_reach_avoid_robustness(D_T, D_U, 1, MARGIN),
        np.minimum(-D_T, D_U - MARGIN),
        rtol=0,
        atol=0,
    )
    # a window covering the whole trace is the prefix robustness
    np.testing.assert_array_equal(
        windowed_reach_avoid_robustness(D_T, D_U, 6, MARGIN),
        reach_avoid_robustness(D_T, D_U, MARGIN),
    )
    np.testing.assert_array_equal(
        windowed_reach_avoid_robustness(D_T, D_U, 100, MARGIN),
        reach_avoid_robustness(D_T, D_U, MARGIN),
    )


def test_task_robustness_on_trajectory():
    task = ReachAvoidTask(
        initial_set=Ball([3.0, 0.0], 0.5),
        target=Ball([0.0, 0.0], 0.5),
        unsafe=Ball([1.5, 1.0], 0.3),
        horizon=10,
        safety_margin=0.05,
    )
    states = np.array([[3.0, 0.0], [2.0, 0.5], [1.0, 0.2], [0.2, 0.1], [-1.0, 0.0]])
    out = task_robustness(task, states)
    d_t = np.linalg.norm(states, axis=1) - 0.5
    d_u = np.linalg.norm(states - [1.5, 1.0], axis=1) - 0.3
    np.testing.assert_allclose(out["reach"], np.maximum.accumulate(-d_t), atol=1e-15)
    np.testing.assert_allclose(out["avoid"], np.minimum.accumulate(d_u - 0.05), atol=1e-15)
    np.testing.assert_allclose(
        out["reach_avoid"], np.minimum(out["reach"], out["avoid"]), atol=1e-15
    )
    assert out["reach"][-1] >= 0 > out["reach"][2]
    # a single state
    one = task_robustness(task, states[0])
    assert one["reach_avoid"].shape == (1,)


@pytest.mark.parametrize(
    "call",
    [
        lambda: eventually_robustness([]),
        lambda: eventually_robustness(np.zeros((2, 2))),
        lambda: always_robustness([]),
        lambda: reach_avoid_robustness([1.0, 2.0], [1.0]),
        lambda: windowed_reach_avoid_robustness([1.0, 2.0], [1.0], 2),
        lambda: windowed_reach_avoid_robustness([1.0], [1.0], 0),
        lambda: WindowedReachAvoidMonitor(0),
    ],
)
def test_bad_inputs_are_config_errors(call):
    with pytest.raises(ConfigError):
        call()


def test_error_fields():
    with pytest.raises(ConfigError, match=r"^d_target"):
        eventually_robustness([])
    with pytest.raises(ConfigError, match=r"^d_unsafe"):
        reach_avoid_robustness([1.0, 2.0], [1.0])
    with pytest.raises(ConfigError, match=r"^window"):
        windowed_reach_avoid_robustness([1.0], [1.0], 0)


# --------------------------------------------------------------------------- online == offline


def test_monitor_docstring_example():
    m = ReachAvoidMonitor(safety_margin=0.0)
    assert m.reset(d_target=1.0, d_unsafe=2.0) == -1.0
    assert m.update(d_target=-0.1, d_unsafe=1.5) == 0.1
    assert m.value == 0.1


def test_online_monitors_equal_offline_functions():
    for dt, du, margin in random_traces(seed=0, count=100, min_len=1):
        offline = reach_avoid_robustness(dt, du, margin)
        m = ReachAvoidMonitor(margin)
        online = [m.reset(dt[0], du[0])] + [
            m.update(a, b) for a, b in zip(dt[1:], du[1:], strict=True)
        ]
        np.testing.assert_array_equal(online, offline)
        assert m.value == offline[-1]
        for window in (1, 2, 3, 7, len(dt), len(dt) + 5):
            w_off = windowed_reach_avoid_robustness(dt, du, window, margin)
            wm = WindowedReachAvoidMonitor(window, margin)
            w_on = [wm.reset(dt[0], du[0])] + [
                wm.update(a, b) for a, b in zip(dt[1:], du[1:], strict=True)
            ]
            np.testing.assert_array_equal(w_on, w_off)


def test_monitors_reset_forgets_previous_trace():
    m = ReachAvoidMonitor(0.0)
    m.reset(-5.0, -5.0)
    assert m.reset(1.0, 2.0) == -1.0
    wm = WindowedReachAvoidMonitor(3)
    wm.reset(-5.0, 9.0)
    wm.update(-6.0, 9.0)
    assert wm.reset(1.0, 2.0) == -1.0
    assert wm.update(2.0, 3.0) == -1.0


def test_windowed_matches_brute_force_definition():
    for dt, du, margin in random_traces(seed=1, count=50, min_len=1, max_len=30):
        for window in (1, 4, 10):
            expected = [
                reach_avoid_robustness(
                    dt[max(0, t - window + 1) : t + 1], du[max(0, t - window + 1) : t + 1], margin
                )[-1]
                for t in range(len(dt))
            ]
            np.testing.assert_array_equal(
                windowed_reach_avoid_robustness(dt, du, window, margin), expected
            )


# --------------------------------------------------------------------------- rtamt oracle


@pytest.fixture(scope="module")
def rtamt_specs():
    rtamt = pytest.importorskip("rtamt")
    cache = {}

    def get(formula):
        if formula not in cache:
            spec = rtamt.StlDiscreteTimeSpecification()
            spec.declare_var("dt", "float")
            spec.declare_var("du", "float")
            spec.spec = formula
            spec.parse()
            cache[formula] = spec
        return cache[formula]

    return get


def _rtamt_eval(spec, dt, du):
    out = spec.evaluate({"time": list(range(len(dt))), "dt": list(dt), "du": list(du)})
    times = [row[0] for row in out]
    assert times == list(range(len(dt)))
    return np.array([row[1] for row in out])


def test_rtamt_future_time_prefix_robustness(rtamt_specs):
    """F[0,t], G[0,t] and their conjunction evaluated at time 0 on every prefix s_0..s_t.

    rtamt raises on a 1-sample trace, so prefixes start at length 2 (length 1 is covered by the
    past-time test below).
    """
    checked = 0
    for dt, du, margin in random_traces(seed=2, count=200):
        ev = eventually_robustness(dt)
        al = always_robustness(du, margin)
        ra = reach_avoid_robustness(dt, du, margin)
        for t in range(1, len(dt)):
            pre_t, pre_u = dt[: t + 1], du[: t + 1]
            f = _rtamt_eval(rtamt_specs(f"eventually[0,{t}](dt <= 0)"), pre_t, pre_u)[0]
            g = _rtamt_eval(rtamt_specs(f"always[0,{t}](du > {margin})"), pre_t, pre_u)[0]
            fg = _rtamt_eval(
                rtamt_specs(f"eventually[0,{t}](dt <= 0) and always[0,{t}](du > {margin})"),
                pre_t,
                pre_u,
            )[0]
            assert abs(f - ev[t]) <= 1e-9
            assert abs(g - al[t]) <= 1e-9
            assert abs(fg - ra[t]) <= 1e-9
            checked += 1
    assert checked > 3000


def test_rtamt_past_time_every_prefix(rtamt_specs):
    """``once``/``historically`` at time t are the prefix robustness of s_0..s_t (incl. t = 0)."""
    for dt, du, margin in random_traces(seed=3, count=200):
        once = _rtamt_eval(rtamt_specs("once(dt <= 0)"), dt, du)
        hist = _rtamt_eval(rtamt_specs(f"historically(du > {margin})"), dt, du)
        conj = _rtamt_eval(rtamt_specs(f"once(dt <= 0) and historically(du > {margin})"), dt, du)
        np.testing.assert_allclose(once, eventually_robustness(dt), rtol=0, atol=1e-9)
        np.testing.assert_allclose(hist, always_robustness(du, margin), rtol=0, atol=1e-9)
        np.testing.assert_allclose(conj, reach_avoid_robustness(dt, du, margin), rtol=0, atol=1e-9)


def test_rtamt_bounded_past_time_is_windowed_robustness(rtamt_specs):
    """``once[0,w-1]`` and ``historically[0,w-1]`` (truncated at the trace start) = the window."""
    rng = np.random.default_rng(4)
    for dt, du, margin in random_traces(seed=5, count=200):
        w = int(rng.integers(1, 12))
        formula = f"once[0,{w - 1}](dt <= 0) and historically[0,{w - 1}](du > {margin})"
        got = _rtamt_eval(rtamt_specs(formula), dt, du)
        np.testing.assert_allclose(
            got, windowed_reach_avoid_robustness(dt, du, w, margin), rtol=0, atol=1e-9
        )


# --------------------------------------------------------------------------- stlpy oracle


def test_stlpy_cross_check():
    stl = pytest.importorskip("stlpy.STL")
    for dt, du, margin in random_traces(seed=6, count=20, max_len=40):
        n = len(dt)
        y = np.stack([dt, du])  # (signal dimension, time)
        reach = stl.NonlinearPredicate(lambda s: -s[0], 2)
        avoid = stl.NonlinearPredicate(lambda s, m=margin: s[1] - m, 2)
        for t in (0, n // 2, n - 1):
            phi = reach.eventually(0, t) & avoid.always(0, t)
            rho = float(np.asarray(phi.robustness(y[:, : t + 1], 0)).ravel()[0])
            assert abs(rho - reach_avoid_robustness(dt, du, margin)[t]) <= 1e-9
            rho_f = float(np.asarray(reach.eventually(0, t).robustness(y, 0)).ravel()[0])
            assert abs(rho_f - eventually_robustness(dt)[t]) <= 1e-9
