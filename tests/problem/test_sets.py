"""Tests for :mod:`spt_dgpq.sets`: exact signed distances, sampling, bounds, serialisation.

Brute-force tolerance used throughout: the boundary of a 2-D set is sampled with arc-length
spacing at most ``h``. For any query point ``x`` with nearest boundary point ``p`` there is a
sample ``q`` with ``||p - q|| <= h / 2``, so ``dist(x, samples) <= ||x - p|| + h / 2``; and
``dist(x, samples) >= ||x - p||`` because every sample lies on the boundary. Hence the exact
unsigned distance lies in ``[brute - h / 2, brute]``.
"""

from __future__ import annotations

import itertools
import json
import math
from typing import Any

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.benchmarks import PendulumStartSet
from spt_dgpq.sets import (
    Ball,
    Box,
    StateSet,
    Union,
    as_state_batch,
    point_distance_fn,
    set_from_dict,
)
from spt_dgpq.tasks import ReachAvoidTask

SLACK = 1e-12


# --------------------------------------------------------------------------- helpers


def circle_boundary(center, radius, h):
    n = math.ceil(2 * math.pi * radius / h) + 1
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.asarray(center) + radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def rect_boundary(low, high, h):
    (x0, y0), (x1, y1) = low, high
    nx = max(2, math.ceil((x1 - x0) / h) + 1)
    ny = max(2, math.ceil((y1 - y0) / h) + 1)
    xs = np.linspace(x0, x1, nx)
    ys = np.linspace(y0, y1, ny)
    edges = [
        np.stack([xs, np.full(nx, y0)], 1),
        np.stack([xs, np.full(nx, y1)], 1),
        np.stack([np.full(ny, x0), ys], 1),
        np.stack([np.full(ny, x1), ys], 1),
    ]
    return np.concatenate(edges)


def brute_unsigned(points, boundary):
    diff = points[:, None, :] - boundary[None, :, :]
    return np.sqrt(np.min(np.einsum("ijk,ijk->ij", diff, diff), axis=1))


def box_corners(low, high):
    return np.array(list(itertools.product(*zip(low, high, strict=True))), dtype=float)


def uniform_in_box(rng, low, high, n):
    low, high = np.asarray(low, float), np.asarray(high, float)
    return low + (high - low) * rng.random((n, low.shape[0]))


def lens_area(r, dist):
    """Area of the intersection of two discs of radius ``r`` whose centres are ``dist`` apart."""
    return 2 * r**2 * math.acos(dist / (2 * r)) - 0.5 * dist * math.sqrt(4 * r**2 - dist**2)


def binomial_tol(p, n, k=5.0):
    """``k`` standard deviations of a sample fraction (fixed seeds make the test deterministic)."""
    return k * math.sqrt(p * (1 - p) / n)


# --------------------------------------------------------------------------- Ball


def test_ball_hand_values():
    b = Ball([1.0, 2.0], 0.5)
    assert b.dim == 2
    assert b.distance([1.0, 2.0]) == -0.5
    assert b.distance([4.0, 6.0]) == pytest.approx(4.5, abs=1e-15)
    assert b.distance([1.5, 2.0]) == 0.0
    assert b.contains([1.5, 2.0]) is True
    assert b.contains([1.5 + 1e-9, 2.0]) is False
    assert isinstance(b.distance([0.0, 0.0]), float)
    assert b.volume() == pytest.approx(math.pi * 0.25, rel=1e-15)
    assert Ball([0.0, 0.0, 0.0], 2.0).volume() == pytest.approx(4 / 3 * math.pi * 8, rel=1e-14)
    low, high = b.bounding_box()
    np.testing.assert_array_equal(low, [0.5, 1.5])
    np.testing.assert_array_equal(high, [1.5, 2.5])


def test_ball_distance_vs_boundary_brute_force():
    rng = np.random.default_rng(1)
    center, radius, h = np.array([0.3, -0.7]), 1.3, 2e-3
    b = Ball(center, radius)
    pts = uniform_in_box(rng, center - 3, center + 3, 600)
    brute = brute_unsigned(pts, circle_boundary(center, radius, h))
    d = b.distance(pts)
    inside = np.linalg.norm(pts - center, axis=1) <= radius
    assert inside.any() and (~inside).any()
    assert np.all(np.sign(d[~inside]) > 0) and np.all(d[inside] <= 0)
    assert np.all(np.abs(d) <= brute + SLACK)
    assert np.all(np.abs(d) >= brute - h / 2 - SLACK)


def test_ball_distance_vs_projection_in_5d():
    rng = np.random.default_rng(2)
    center = rng.normal(size=5)
    b = Ball(center, 0.8)
    pts = center + rng.normal(size=(400, 5))
    diff = pts - center
    # nearest boundary point: radial projection onto the sphere
    proj = center + 0.8 * diff / np.linalg.norm(diff, axis=1, keepdims=True)
    unsigned = np.linalg.norm(pts - proj, axis=1)
    sign = np.where(np.linalg.norm(diff, axis=1) <= 0.8, -1.0, 1.0)
    np.testing.assert_allclose(b.distance(pts), sign * unsigned, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- Box


def test_box_hand_values():
    b = Box([0.0, 0.0, 0.0], [4.0, 2.0, 6.0])
    assert b.distance([1.0, 1.5, 3.0]) == -0.5  # nearest face: y = 2
    assert b.distance([2.0, 1.0, 3.0]) == -1.0
    assert b.distance([5.0, 1.0, 3.0]) == 1.0
    assert b.distance([5.0, 3.0, 3.0]) == pytest.approx(math.sqrt(2), abs=1e-15)
    assert b.distance([-1.0, -2.0, 8.0]) == pytest.approx(3.0, abs=1e-15)
    assert b.distance([4.0, 1.0, 1.0]) == 0.0
    assert b.contains([4.0, 2.0, 6.0]) is True
    assert b.contains([4.0 + 1e-12, 2.0, 6.0]) is False
    assert b.volume() == 48.0


def test_box_outside_distance_matches_lsq_projection():
    """Outside: distance to the nearest point, computed independently by bounded least squares."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        d = int(rng.integers(1, 6))
        low = rng.normal(size=d)
        high = low + rng.uniform(0.1, 2.0, size=d)
        b = Box(low, high)
        for x in uniform_in_box(rng, low - 3, high + 3, 40):
            res = lsq_linear(np.eye(d), x, bounds=(low, high), method="bvls", tol=1e-14)
            expected = float(np.linalg.norm(x - res.x))
            got = b.distance(x)
            if expected > 1e-9:
                assert got == pytest.approx(expected, abs=1e-10)
            else:
                assert got <= 0.0


def test_box_inside_distance_is_minus_nearest_face():
    """Inside: exactly minus the distance to the nearest face (2-D brute force + N-D faces)."""
    rng = np.random.default_rng(4)
    low, high, h = np.array([-1.0, 0.5]), np.array([2.0, 1.5]), 2e-3
    b = Box(low, high)
    pts = uniform_in_box(rng, low - 1, high + 1, 600)
    brute = brute_unsigned(pts, rect_boundary(low, high, h))
    d = b.distance(pts)
    inside = np.all((pts >= low) & (pts <= high), axis=1)
    assert inside.sum() > 50
    assert np.all(d[inside] <= 0) and np.all(d[~inside] > 0)
    assert np.all(np.abs(d) <= brute + SLACK)
    assert np.all(np.abs(d) >= brute - h / 2 - SLACK)
    # N-D: for an interior point the nearest point of face {x_j = low_j} is x with x_j replaced
    for dim in (3, 6):
        lo = rng.normal(size=dim)
        hi = lo + rng.uniform(0.5, 2.0, size=dim)
        bd = Box(lo, hi)
        for x in uniform_in_box(rng, lo, hi, 30):
            faces = []
            for j in range(dim):
                for bound in (lo[j], hi[j]):
                    p = x.copy()
                    p[j] = bound
                    faces.append(np.linalg.norm(x - p))
            assert bd.distance(x) == pytest.approx(-min(faces), abs=1e-14)


def test_degenerate_box_segment_and_plane():
    seg = Box([0.0, 0.0], [2.0, 0.0])
    assert seg.distance([1.0, 0.0]) == 0.0
    assert seg.contains([1.0, 0.0]) is True
    assert seg.distance([1.0, 0.5]) == 0.5
    assert seg.distance([1.0, -0.25]) == 0.25
    assert seg.distance([3.0, 1.0]) == pytest.approx(math.sqrt(2), abs=1e-15)
    assert seg.volume() == 0.0
    rng = np.random.default_rng(5)
    s = seg.sample(rng, 500)
    assert np.all(s[:, 1] == 0.0) and np.all(seg.contains(s))
    # brute force against the segment itself (its own boundary)
    pts = uniform_in_box(rng, [-1, -1], [3, 1], 300)
    h = 1e-3
    line = np.stack([np.linspace(0, 2, 2001), np.zeros(2001)], 1)
    brute = brute_unsigned(pts, line)
    dist = seg.distance(pts)
    assert np.all(dist <= brute + SLACK) and np.all(dist >= brute - h / 2 - SLACK)
    # a single point
    pt = Box([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    assert pt.distance([1.0, 1.0, 1.0]) == 0.0
    assert pt.distance([1.0, 4.0, 5.0]) == 5.0
    # degenerate in one of three dimensions: zero on the plane piece, no negative values
    plane = Box([0.0, 0.0, 0.0], [1.0, 1.0, 0.0])
    assert plane.distance([0.5, 0.5, 0.0]) == 0.0
    assert plane.distance([0.5, 0.5, 0.3]) == pytest.approx(0.3, abs=1e-15)
    assert np.all(plane.distance(rng.random((100, 3)) * [1, 1, 0]) == 0.0)


# --------------------------------------------------------------------------- Union


def _union_boundary(members_boundaries, members):
    """Union boundary samples: member-boundary samples not strictly inside another member."""
    keep = []
    for i, bnd in enumerate(members_boundaries):
        ok = np.ones(bnd.shape[0], dtype=bool)
        for j, m in enumerate(members):
            if j != i:
                ok &= np.asarray(m.distance(bnd)) >= 0.0
        keep.append(bnd[ok])
    return np.concatenate(keep)


def test_union_distance_vs_brute_force():
    rng = np.random.default_rng(6)
    h = 2e-3
    ball = Ball([0.0, 0.0], 1.0)
    box = Box([0.5, -0.4], [2.5, 0.6])  # overlaps the ball
    far = Ball([5.0, 5.0], 0.5)  # disjoint
    u = Union([ball, box, far])
    members = [ball, box, far]
    bnds = [
        circle_boundary([0, 0], 1.0, h),
        rect_boundary([0.5, -0.4], [2.5, 0.6], h),
        circle_boundary([5, 5], 0.5, h),
    ]
    union_bnd = _union_boundary(bnds, members)
    pts = uniform_in_box(rng, [-2, -2], [6.5, 6.5], 800)
    pts = np.concatenate([pts, uniform_in_box(rng, [-1, -1], [2.5, 1], 300)])
    d = u.distance(pts)
    brute = brute_unsigned(pts, union_bnd)
    inside = np.any([np.asarray(m.contains(pts)) for m in members], axis=0)
    assert inside.sum() > 100 and (~inside).sum() > 100
    np.testing.assert_array_equal(d, np.min([np.asarray(m.distance(pts)) for m in members], axis=0))
    # outside: exact distance to the union
    assert np.all(d[~inside] > 0)
    assert np.all(d[~inside] <= brute[~inside] + SLACK)
    assert np.all(d[~inside] >= brute[~inside] - h / 2 - SLACK)
    # inside: negative, and never deeper than the true depth (conservative on overlaps)
    assert np.all(d[inside] <= 0)
    assert np.all(-d[inside] <= brute[inside] + SLACK)
    # inside a member that overlaps nobody the depth is exact
    far_pts = far.sample(rng, 200)
    np.testing.assert_allclose(
        -u.distance(far_pts), brute_unsigned(far_pts, bnds[2]), atol=h / 2 + SLACK
    )
    assert np.all(u.contains(pts) == inside)


def test_union_basic_properties():
    u = Union([Ball([0.0, 0.0], 1.0), Box([2.0, -1.0], [3.0, 4.0])])
    low, high = u.bounding_box()
    np.testing.assert_array_equal(low, [-1.0, -1.0])
    np.testing.assert_array_equal(high, [3.0, 4.0])
    assert u.dim == 2
    assert u.distance([1.5, 0.0]) == 0.5
    assert isinstance(u.distance([1.5, 0.0]), float)
    assert isinstance(u.contains([0.0, 0.0]), bool)


# --------------------------------------------------------------------------- single vs batch


@pytest.mark.parametrize(
    "s",
    [
        Ball([0.1, 0.2, -0.3], 0.7),
        Box([-1.0, 0.0, 0.5], [1.0, 0.0, 2.0]),
        Union([Ball([0.0, 0.0, 0.0], 1.0), Box([0.5, 0.5, 0.5], [2.0, 2.0, 2.0])]),
        PendulumStartSet((-0.5, 0.7), (-1.0, 1.0)),
    ],
    ids=["ball", "box", "union", "pendulum_start"],
)
def test_single_vs_batch_consistency(s):
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(50, 3)) * 1.5
    pts = np.concatenate([pts, s.sample(rng, 20)])
    batch_d = s.distance(pts)
    batch_c = s.contains(pts)
    assert batch_d.shape == (70,) and batch_c.shape == (70,)
    assert batch_c.dtype == bool
    for i, x in enumerate(pts):
        di = s.distance(x)
        ci = s.contains(x)
        assert isinstance(di, float) and isinstance(ci, bool)
        assert di == batch_d[i]
        assert ci == batch_c[i]
    # a one-row batch stays a batch; lists work as input
    assert s.distance(pts[:1]).shape == (1,)
    assert s.distance(pts[0].tolist()) == batch_d[0]
    # samples are members
    assert np.all(s.contains(s.sample(rng, 200)))


@pytest.mark.parametrize(
    "s",
    [Ball([0.0, 0.0], 1.0), Box([0.0, 0.0], [1.0, 2.0]), Union([Ball([0.0, 0.0], 1.0)])],
    ids=["ball", "box", "union"],
)
def test_contains_is_closed_distance_test(s):
    rng = np.random.default_rng(8)
    pts = uniform_in_box(rng, [-2, -2], [2, 3], 500)
    np.testing.assert_array_equal(s.contains(pts), s.distance(pts) <= 0.0)


# --------------------------------------------------------------------------- sampling


def test_box_sample_uniform():
    rng = np.random.default_rng(9)
    low, high = np.array([-1.0, 2.0, 0.0]), np.array([3.0, 2.5, 10.0])
    b = Box(low, high)
    n = 40_000
    s = b.sample(rng, n)
    assert s.shape == (n, 3)
    assert np.all((s >= low) & (s <= high))
    # mean: each coordinate ~ U[low, high], std of the mean = width / sqrt(12 n)
    sigma = (high - low) / math.sqrt(12 * n)
    assert np.all(np.abs(s.mean(axis=0) - (low + high) / 2) <= 5 * sigma)
    # a sub-box with 1/8 of the volume
    sub = Box(low, low + 0.5 * (high - low))
    frac = np.mean(sub.contains(s))
    assert abs(frac - 0.125) <= binomial_tol(0.125, n)
    # an off-centre sub-box with volume ratio 0.3 * 0.6 * 0.25
    sub2 = Box(low + np.array([0.4, 0.1, 7.0]), low + np.array([1.6, 0.4, 9.5]))
    p = 0.3 * 0.6 * 0.25
    assert abs(np.mean(sub2.contains(s)) - p) <= binomial_tol(p, n)


@pytest.mark.parametrize("dim", [1, 2, 3, 5])
def test_ball_sample_uniform(dim):
    rng = np.random.default_rng(10 + dim)
    center, r = np.arange(dim, dtype=float), 2.0
    b = Ball(center, r)
    n = 40_000
    s = b.sample(rng, n)
    assert s.shape == (n, dim)
    radii = np.linalg.norm(s - center, axis=1)
    assert np.all(radii <= r * (1 + 1e-12))
    # coordinate variance of a uniform ball is r^2 / (d + 2)
    sigma = r / math.sqrt((dim + 2) * n)
    assert np.all(np.abs(s.mean(axis=0) - center) <= 5 * sigma)
    # radial law: P(|x - c| <= r/2) = 2^-d
    p = 0.5**dim
    assert abs(np.mean(radii <= r / 2) - p) <= binomial_tol(p, n)
    # half-space through the centre
    assert abs(np.mean(s[:, 0] > center[0]) - 0.5) <= binomial_tol(0.5, n)


def test_union_sample_uniform_on_symmetric_overlap():
    rng = np.random.default_rng(11)
    a, b = Ball([0.0, 0.0], 1.0), Ball([1.0, 0.0], 1.0)
    u = Union([a, b])
    n = 40_000
    s = u.sample(rng, n)
    assert s.shape == (n, 2)
    assert np.all(u.contains(s))
    overlap = lens_area(1.0, 1.0)
    p = overlap / (2 * math.pi - overlap)
    in_both = np.asarray(a.contains(s)) & np.asarray(b.contains(s))
    assert abs(np.mean(in_both) - p) <= binomial_tol(p, n)


def test_union_sample_uniform_on_asymmetric_members():
    rng = np.random.default_rng(12)
    ball = Ball([0.0, 0.0], 1.0)
    box = Box([0.0, -0.5], [2.0, 0.5])
    u = Union([ball, box])
    n = 20_000
    s = u.sample(rng, n)
    assert s.shape == (n, 2) and np.all(u.contains(s))
    # overlap = {0 <= x <= sqrt(1 - y^2), |y| <= 1/2}: integral of sqrt(1 - y^2) over [-1/2, 1/2]
    overlap = 0.5 * math.sqrt(0.75) + math.asin(0.5)
    total = math.pi + 2.0 - overlap
    in_ball = np.asarray(ball.contains(s))
    in_box = np.asarray(box.contains(s))
    for frac, area in [
        (np.mean(in_ball & in_box), overlap),
        (np.mean(in_ball & ~in_box), math.pi - overlap),
        (np.mean(in_box & ~in_ball), 2.0 - overlap),
    ]:
        assert abs(frac - area / total) <= binomial_tol(area / total, n)


def test_union_sample_disjoint_members_volume_weighted():
    rng = np.random.default_rng(13)
    u = Union([Ball([0.0, 0.0], 1.0), Box([3.0, -1.0], [5.0, 1.0])])
    n = 10_000
    s = u.sample(rng, n)
    p_box = 4.0 / (math.pi + 4.0)
    assert abs(np.mean(s[:, 0] > 2.0) - p_box) <= binomial_tol(p_box, n)


# --------------------------------------------------------------------------- max over a box


def _random_query_boxes(rng, dim, k):
    for _ in range(k):
        lo = rng.normal(size=dim) * 2
        yield lo, lo + rng.uniform(0.0, 3.0, size=dim)


@pytest.mark.parametrize(
    "s",
    [
        Ball([0.5, -0.5, 1.0], 0.8),
        Box([-1.0, 0.0, 0.5], [1.0, 2.0, 0.5]),
        Box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]),
    ],
    ids=["ball", "degenerate_box", "box"],
)
def test_max_distance_over_box_exact_for_convex_sets(s):
    rng = np.random.default_rng(14)
    boxes = list(_random_query_boxes(rng, 3, 30))
    boxes.append((np.array([-0.2, -0.2, -0.2]), np.array([0.2, 0.3, 0.2])))  # inside/around
    for lo, hi in boxes:
        bound = s.max_distance_over_box(lo, hi)
        sampled = np.max(s.distance(uniform_in_box(rng, lo, hi, 2000)))
        at_corners = np.max(s.distance(box_corners(lo, hi)))
        assert bound >= sampled - SLACK
        # the signed distance of a convex set is convex: the max is at a corner, exactly
        assert bound == pytest.approx(at_corners, abs=1e-12)


def test_max_distance_over_box_union_and_pendulum_are_upper_bounds():
    rng = np.random.default_rng(15)
    u = Union([Ball([0.0, 0.0, 0.0], 1.0), Box([1.0, 1.0, 1.0], [3.0, 2.0, 2.0])])
    p = PendulumStartSet((-0.3, 1.2), (-0.5, 0.5))
    for s in (u, p):
        for lo, hi in _random_query_boxes(rng, 3, 20):
            bound = s.max_distance_over_box(lo, hi)
            pts = np.concatenate([box_corners(lo, hi), uniform_in_box(rng, lo, hi, 1000)])
            assert bound >= np.max(s.distance(pts)) - SLACK


def test_max_distance_over_box_shape_error(config_error: Any):
    with config_error("box"):
        Ball([0.0, 0.0], 1.0).max_distance_over_box(np.zeros(3), np.ones(3))
    with config_error("box"):
        Box([0.0, 0.0], [1.0, 1.0]).max_distance_over_box(np.zeros(2), np.ones(3))


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "s",
    [Ball([0.0, 0.0], 1.0), Box([0.0, 0.0], [1.0, 1.0]), Union([Ball([0.0, 0.0], 1.0)])],
    ids=["ball", "box", "union"],
)
@pytest.mark.parametrize("bad", [[1.0, 2.0, 3.0], [1.0], np.zeros((4, 3)), np.zeros((2, 2, 2))])
def test_dimension_mismatch_is_config_error_naming_x(config_error: Any, s, bad):
    with config_error("x"):
        s.distance(bad)
    with config_error("x"):
        s.contains(bad)


def test_as_state_batch(config_error: Any):
    batch, single = as_state_batch([1.0, 2.0], 2)
    assert single and batch.shape == (1, 2) and batch.dtype == np.float64
    batch, single = as_state_batch(np.zeros((5, 2)), 2, field="state")
    assert not single and batch.shape == (5, 2)
    with config_error("state"):
        as_state_batch(np.zeros((5, 3)), 2, field="state")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"center": [0.0, 0.0], "radius": 0.0}, "radius"),
        ({"center": [0.0, 0.0], "radius": -1.0}, "radius"),
        ({"center": [0.0, 0.0], "radius": math.nan}, "radius"),
        ({"center": [0.0, 0.0], "radius": math.inf}, "radius"),
        ({"center": [0.0, 0.0], "radius": "big"}, "radius"),
        ({"center": [0.0, math.nan], "radius": 1.0}, "center"),
        ({"center": [0.0, math.inf], "radius": 1.0}, "center"),
        ({"center": [], "radius": 1.0}, "center"),
        ({"center": [[0.0, 0.0]], "radius": 1.0}, "center"),
        ({"center": ["a", "b"], "radius": 1.0}, "center"),
    ],
)
def test_ball_validation(config_error: Any, kwargs, field):
    with config_error(field):
        Ball(**kwargs)


@pytest.mark.parametrize(
    ("low", "high", "field"),
    [
        ([0.0, 1.0], [1.0, 0.5], "low"),
        ([0.0, math.nan], [1.0, 1.0], "low"),
        ([0.0, 0.0], [1.0, math.nan], "high"),
        ([0.0, 0.0], [1.0, 1.0, 1.0], "high"),
        ([], [], "low"),
    ],
)
def test_box_validation(config_error: Any, low, high, field):
    with config_error(field):
        Box(low, high)


def test_box_error_names_offending_index():
    with pytest.raises(ConfigError, match=r"low\[1\]"):
        Box([0.0, 2.0, 0.0], [1.0, 1.0, 1.0])


def test_union_validation(config_error: Any):
    with config_error("members"):
        Union([])
    with config_error("members"):
        Union([Ball([0.0, 0.0], 1.0), Ball([0.0, 0.0, 0.0], 1.0)])


# --------------------------------------------------------------------------- serialisation


@pytest.mark.parametrize(
    "s",
    [
        Ball([0.1, -2.0, 3.5], 0.25),
        Box([-1.0, 0.0], [1.0, 0.0]),
        Union([Ball([0.0, 0.0], 1.0), Union([Box([1.0, 1.0], [2.0, 3.0])])]),
        PendulumStartSet((-0.25, 0.5), (0.0, 0.0)),
    ],
    ids=["ball", "box", "nested_union", "pendulum_start"],
)
def test_set_from_dict_round_trip(s):
    spec = json.loads(json.dumps(s.to_dict()))
    rebuilt = set_from_dict(spec)
    assert type(rebuilt) is type(s)
    assert rebuilt.to_dict() == s.to_dict()
    rng = np.random.default_rng(16)
    pts = rng.normal(size=(100, s.dim))
    np.testing.assert_array_equal(rebuilt.distance(pts), s.distance(pts))


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ({"type": "sphere", "center": [0.0], "radius": 1.0}, "set.type"),
        ({"center": [0.0], "radius": 1.0}, "set"),
        ([1, 2], "set"),
        ({"type": "ball", "center": [0.0]}, "set"),
        ({"type": "ball", "center": [0.0], "radius": 1.0, "colour": "red"}, "set"),
        ({"type": "box", "low": [0.0], "high": [-1.0]}, "low"),
        ({"type": "ball", "center": [0.0], "radius": -1.0}, "radius"),
    ],
)
def test_set_from_dict_errors(config_error: Any, spec, field):
    with config_error(field):
        set_from_dict(spec)


def test_set_from_dict_union_without_members_is_config_error(config_error: Any):
    with config_error("set"):
        set_from_dict({"type": "union"})


def test_set_from_dict_pendulum_start_bad_fields_is_config_error(config_error: Any):
    with config_error("set"):
        set_from_dict({"type": "pendulum_start", "theta": [0.0, 1.0]})


# --------------------------------------------------------------------------- user-defined set


class Square:
    """An L-infinity ball written from scratch (no SetBase): exact signed Euclidean distance."""

    def __init__(self, center, half):
        self.center = np.asarray(center, dtype=float)
        self.half = float(half)

    @property
    def dim(self):
        return self.center.shape[0]

    def distance(self, x):
        xs = np.atleast_2d(np.asarray(x, dtype=float))
        q = np.abs(xs - self.center) - self.half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        d = np.where(outside > 0, outside, np.minimum(np.max(q, axis=1), 0.0))
        return float(d[0]) if np.ndim(x) == 1 else d

    def contains(self, x):
        d = self.distance(x)
        return bool(d <= 0) if np.ndim(x) == 1 else d <= 0

    def sample(self, rng, n):
        return self.center + rng.uniform(-self.half, self.half, size=(n, self.dim))

    def max_distance_over_box(self, low, high):
        corners = box_corners(low, high)
        return float(np.max(self.distance(corners)))

    def bounding_box(self):
        return self.center - self.half, self.center + self.half

    def to_dict(self):
        return {"type": "square", "center": self.center.tolist(), "half": self.half}


def test_user_defined_set_works_in_task():
    sq_target = Square([0.0, 0.0], 0.5)
    sq_init = Square([0.0, 0.0], 2.0)
    assert isinstance(sq_target, StateSet)
    task = ReachAvoidTask(
        initial_set=sq_init,
        target=sq_target,
        unsafe=Ball([1.5, 1.5], 0.3),
        horizon=10,
        safety_margin=0.1,
    )
    # d_max: farthest corner of the initial square from the target square
    assert task.distance_bound == pytest.approx(math.hypot(1.5, 1.5), abs=1e-12)
    rng = np.random.default_rng(17)
    starts = task.sample_initial(rng, 2000)
    assert starts.shape == (2000, 2)
    assert np.all(np.max(np.abs(starts), axis=1) > 0.5)  # outside the target square
    assert np.all(np.max(np.abs(starts), axis=1) <= 2.0)  # inside the initial square
    assert np.all(np.linalg.norm(starts - [1.5, 1.5], axis=1) > 0.4)
    assert task.in_target([0.2, -0.4]) is True
    assert task.in_target([0.6, 0.0]) is False
    np.testing.assert_array_equal(task.in_target(starts), np.zeros(2000, dtype=bool))
    # usable in a Union together with the built-in sets
    u = Union([sq_target, Ball([3.0, 0.0], 0.5)])
    assert u.distance([1.0, 0.0]) == pytest.approx(0.5)
    assert u.max_distance_over_box(np.array([-1.0, -1.0]), np.array([1.0, 1.0])) >= 0.5


def _same_bits(a: float, b: float) -> bool:
    return (a == b or (a != a and b != b)) and math.copysign(1.0, a) == math.copysign(1.0, b)


@pytest.mark.parametrize("d", [1, 2, 3, 4, 5, 7])
def test_point_distance_fn_has_the_batch_bits(d: int) -> None:
    """The env's fast point path equals ``distance`` bit for bit (signs of zero included)."""
    rng = np.random.default_rng(40 + d)
    regions: list[StateSet] = [
        Box(-rng.random(d), rng.random(d)),
        Box(np.zeros(d), np.r_[np.zeros(1), np.ones(d - 1)]),  # a degenerate side
        Ball(rng.standard_normal(d), 0.7),
        Union([Box(np.zeros(d), np.ones(d)), Box(np.ones(d), 2.0 * np.ones(d))]),  # touching
        Union([Box(-rng.random(d), rng.random(d)), Ball(rng.standard_normal(d), 0.5)]),
    ]
    for region in regions:
        fn = point_distance_fn(region)
        assert fn is not None, region
        pts = rng.standard_normal((3000, d)) * rng.choice([1e-3, 1.0, 10.0], (3000, 1))
        lo, hi = region.bounding_box()
        pts[:500, 0] = lo[0]  # on faces and corners: the zero's sign is decided there
        pts[500:1000, -1] = hi[-1]
        pts[1000:1100] = 1.0
        pts[1100:1200] = 0.0
        ref = region.distance(pts)
        for p, r in zip(pts.tolist(), ref.tolist(), strict=True):
            assert _same_bits(fn(p), r), (region, p)


def test_point_distance_fn_declines_what_it_cannot_match() -> None:
    class Shifted(Box):
        def _signed_distance(self, xs: np.ndarray) -> np.ndarray:
            return super()._signed_distance(xs) + 1.0

    assert point_distance_fn(Shifted([0.0], [1.0])) is None  # a subclass: its own rule
    assert point_distance_fn(Box(np.zeros(8), np.ones(8))) is None  # beyond the checked order
    assert point_distance_fn(Union([Box([0.0], [1.0]), Shifted([2.0], [3.0])])) is None
    assert point_distance_fn(PendulumStartSet((-0.5, 0.7), (-1.0, 1.0))) is None  # not a box
