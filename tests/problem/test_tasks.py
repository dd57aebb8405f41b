"""Tests for :class:`spt_dgpq.tasks.ReachAvoidTask`: validation, sampling, d_max, serialisation."""

from __future__ import annotations

import itertools
import json
import math
from typing import Any

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask, axis_labels


def make_task(**overrides):
    kwargs = {
        "initial_set": Box([-2.0, -2.0], [2.0, 2.0]),
        "target": Ball([0.0, 0.0], 0.5),
        "unsafe": Ball([1.0, 1.0], 0.3),
        "horizon": 20,
        "safety_margin": 0.1,
    }
    kwargs.update(overrides)
    return ReachAvoidTask(**kwargs)


# --------------------------------------------------------------------------- validation


def test_valid_task_properties():
    task = make_task(horizon=np.int64(7))
    assert task.horizon == 7 and type(task.horizon) is int
    assert task.dim == 2
    assert task.safety_margin == 0.1 and isinstance(task.safety_margin, float)
    assert task.target_distance([0.0, 0.0]) == -0.5
    assert task.unsafe_distance([1.0, 1.0]) == -0.3
    # is_unsafe includes the margin, unsafe_distance does not
    x_margin = [1.0 + 0.35, 1.0]
    assert task.unsafe_distance(x_margin) == pytest.approx(0.05)
    assert task.is_unsafe(x_margin) is True
    assert task.is_unsafe([1.0 + 0.41, 1.0]) is False
    np.testing.assert_array_equal(task.is_unsafe(np.array([x_margin, [-1.0, -1.0]])), [True, False])
    assert task.in_target([0.5, 0.0]) is True
    assert task.out_of_bounds([100.0, 100.0]) is False
    bounded = make_task(state_bounds=Box([-3.0, -3.0], [3.0, 3.0]))
    assert bounded.out_of_bounds([3.5, 0.0]) is True
    np.testing.assert_array_equal(
        bounded.out_of_bounds(np.array([[3.5, 0.0], [0.0, 0.0]])), [True, False]
    )


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"initial_set": Box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])}, "initial_set"),
        ({"unsafe": Ball([5.0, 5.0, 5.0], 0.3)}, "unsafe"),
        ({"state_bounds": Box([-3.0], [3.0])}, "state_bounds"),
        ({"initial_set": "box"}, "initial_set"),
        ({"target": [0.0, 0.0]}, "target"),
        ({"unsafe": None}, "unsafe"),
        ({"horizon": 0}, "horizon"),
        ({"horizon": -5}, "horizon"),
        ({"horizon": 2.5}, "horizon"),
        ({"horizon": 3.0}, "horizon"),
        ({"horizon": "10"}, "horizon"),
        ({"horizon": True}, "horizon"),
        ({"horizon": None}, "horizon"),
        ({"safety_margin": -0.01}, "safety_margin"),
        ({"safety_margin": math.nan}, "safety_margin"),
        ({"safety_margin": math.inf}, "safety_margin"),
        ({"safety_margin": "wide"}, "safety_margin"),
        ({"d_max": 0.0}, "d_max"),
        ({"d_max": -1.0}, "d_max"),
        ({"d_max": math.nan}, "d_max"),
        ({"d_max": "far"}, "d_max"),
        ({"max_sample_tries": 0}, "max_sample_tries"),
    ],
)
def test_validation_errors_name_the_field(config_error: Any, overrides, field):
    with config_error(field):
        make_task(**overrides)


def test_target_inside_unsafe_set(config_error: Any):
    with config_error("target"):
        make_task(target=Ball([1.0, 1.0], 0.2), unsafe=Ball([1.0, 1.0], 0.3), safety_margin=0.0)
    # the same target clears the unsafe ball but not the inflated one
    target = Ball([1.0, 1.0], 0.2)
    unsafe = Union([Ball([1.0, 1.65], 0.3), Ball([1.0, 0.35], 0.3)])
    make_task(target=target, unsafe=unsafe, safety_margin=0.0)  # ok: part of the target is free
    with config_error("target"):
        make_task(target=Ball([0.0, 0.0], 0.2), unsafe=Ball([0.0, 0.0], 0.1), safety_margin=0.15)
    make_task(target=Ball([0.0, 0.0], 0.2), unsafe=Ball([0.0, 0.0], 0.1), safety_margin=0.05)


def test_initial_set_inside_target(config_error: Any):
    # a box inside the target ball: the derived d_max is <= 0
    with pytest.raises(ConfigError, match=r"^(initial_set|d_max).*initial set"):
        make_task(initial_set=Box([-0.2, -0.2], [0.2, 0.2]), target=Ball([0.0, 0.0], 0.5))
    # a ball inside the target whose bounding box pokes out (derived d_max > 0)
    with config_error("initial_set"):
        make_task(initial_set=Ball([0.0, 0.0], 0.45), target=Ball([0.0, 0.0], 0.5))
    # explicit d_max: the start check still fires
    with config_error("initial_set"):
        make_task(
            initial_set=Box([-0.2, -0.2], [0.2, 0.2]), target=Ball([0.0, 0.0], 0.5), d_max=3.0
        )


def test_initial_set_inside_unsafe_or_margin(config_error: Any):
    with config_error("initial_set"):
        make_task(initial_set=Box([0.9, 0.9], [1.1, 1.1]), safety_margin=0.0)
    # outside the unsafe ball but entirely within the margin
    ring = Box([1.0 + 0.31, 1.0], [1.0 + 0.35, 1.0])
    make_task(initial_set=ring, safety_margin=0.0)
    with config_error("initial_set"):
        make_task(initial_set=ring, safety_margin=0.06)
    # an initial set covered by target ∪ unsafe
    with config_error("initial_set"):
        make_task(
            initial_set=Box([-0.3, 0.0], [1.3, 0.0]),
            target=Ball([0.0, 0.0], 0.5),
            unsafe=Ball([1.0, 0.0], 0.6),
            safety_margin=0.0,
        )


# --------------------------------------------------------------------------- sampling


def test_sample_initial_excludes_target_and_inflated_unsafe():
    task = make_task(unsafe=Ball([1.0, 1.0], 0.6), safety_margin=0.3)
    rng = np.random.default_rng(0)
    x = task.sample_initial(rng, 5000)
    assert x.shape == (5000, 2) and x.dtype == np.float64
    assert np.all(task.initial_set.contains(x))
    assert np.all(task.target_distance(x) > 0.0)
    assert np.all(task.unsafe_distance(x) > 0.3)
    assert not np.any(task.is_unsafe(x)) and not np.any(task.in_target(x))
    one = task.sample_initial(rng)
    assert one.shape == (2,)
    assert task.target_distance(one) > 0 and task.unsafe_distance(one) > 0.3


def test_sample_initial_uniform_on_admissible_region():
    # admissible region: box [-2, 2]^2 minus the target disc (radius 0.5), unsafe far away
    task = make_task(unsafe=Ball([10.0, 10.0], 0.3))
    n = 40_000
    x = task.sample_initial(np.random.default_rng(1), n)
    admissible = 16.0 - math.pi * 0.25
    p = 4.0 / admissible  # the sub-box [1, 2] x [-2, 2] lies entirely in the admissible region
    frac = np.mean(x[:, 0] >= 1.0)
    assert abs(frac - p) <= 5 * math.sqrt(p * (1 - p) / n)


def test_sample_initial_reproducible():
    task = make_task()
    a = task.sample_initial(np.random.default_rng(42), 300)
    b = task.sample_initial(np.random.default_rng(42), 300)
    c = task.sample_initial(np.random.default_rng(43), 300)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(
        task.sample_initial(np.random.default_rng(5)), task.sample_initial(np.random.default_rng(5))
    )


def test_construction_does_not_touch_global_numpy_random():
    np.random.seed(123)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    make_task()
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_sample_initial_raises_when_too_few_admissible_starts(config_error: Any):
    # about 1.3 % of the initial box lies outside the target: validation (4096 samples) passes
    task = make_task(
        initial_set=Box([-1.0, -1.0], [1.0, 1.0]),
        target=Ball([0.0, 0.0], 1.3),
        unsafe=Ball([5.0, 5.0], 0.1),
        max_sample_tries=1,
    )
    with config_error("initial_set"):
        task.sample_initial(np.random.default_rng(0), 1000)
    # with enough rounds the same request succeeds
    patient = make_task(
        initial_set=Box([-1.0, -1.0], [1.0, 1.0]),
        target=Ball([0.0, 0.0], 1.3),
        unsafe=Ball([5.0, 5.0], 0.1),
        max_sample_tries=200,
    )
    x = patient.sample_initial(np.random.default_rng(0), 1000)
    assert np.all(np.linalg.norm(x, axis=1) > 1.3)


def test_sample_initial_zero_states():
    # admissible fraction ~ 6e-4: the first batch of 16 candidates is empty
    task = make_task(
        initial_set=Box([-1.0, -1.0], [1.0, 1.0]),
        target=Ball([0.0, 0.0], 1.39),
        unsafe=Ball([5.0, 5.0], 0.1),
    )
    assert task.sample_initial(np.random.default_rng(0), 0).shape == (0, 2)


# --------------------------------------------------------------------------- d_max


@pytest.mark.parametrize(
    "target",
    [
        Ball([0.3, -0.2, 0.1], 0.4),
        Box([-0.5, 0.0, 0.2], [0.5, 0.5, 0.4]),
        Ball([5.0, 5.0, 5.0], 1.0),
    ],
    ids=["ball", "box", "far_ball"],
)
def test_d_max_derived_for_box_initial_set(target):
    low, high = np.array([-1.0, -2.0, 0.0]), np.array([2.0, 1.0, 0.5])
    task = ReachAvoidTask(
        initial_set=Box(low, high),
        target=target,
        unsafe=Ball([-0.9, 0.9, 0.4], 0.05),
        horizon=5,
    )
    # brute force: a grid over the box including its corners
    axes = [np.linspace(lo, hi, 21) for lo, hi in zip(low, high, strict=True)]
    grid = np.array(list(itertools.product(*axes)))
    brute = float(np.max(target.distance(grid)))
    assert task.distance_bound == pytest.approx(brute, abs=1e-12)
    # Lemma 1 needs every start to satisfy d_target(s0) <= d_max
    starts = task.sample_initial(np.random.default_rng(2), 2000)
    assert np.all(task.target_distance(starts) <= task.distance_bound)
    # an explicit d_max is used verbatim
    explicit = ReachAvoidTask(
        initial_set=Box(low, high), target=target, unsafe=task.unsafe, horizon=5, d_max=99.5
    )
    assert explicit.distance_bound == 99.5


def test_d_max_for_degenerate_initial_box_hand_value():
    # the aircraft task: a segment in alpha, target ball of radius 0.5 at the origin
    task = ReachAvoidTask(
        initial_set=Box([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        target=Ball([0.0, 0.0, 0.0], 0.5),
        unsafe=Ball([0.7, 0.0, 0.0], 0.1),
        horizon=30,
    )
    assert task.distance_bound == pytest.approx(0.5, abs=1e-15)


# --------------------------------------------------------------------------- serialisation


def test_to_dict_from_dict_round_trip():
    task = make_task(
        initial_set=Union([Box([-2.0, -2.0], [2.0, 2.0]), Ball([3.0, 0.0], 0.5)]),
        d_max=7.5,
        state_bounds=Box([-5.0, -5.0], [5.0, 5.0]),
    )
    spec = json.loads(json.dumps(task.to_dict()))
    again = ReachAvoidTask.from_dict(spec)
    assert again.to_dict() == task.to_dict()
    assert again.horizon == task.horizon and again.safety_margin == task.safety_margin
    assert again.distance_bound == task.distance_bound == 7.5
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 2)) * 3
    np.testing.assert_array_equal(again.target_distance(pts), task.target_distance(pts))
    np.testing.assert_array_equal(again.is_unsafe(pts), task.is_unsafe(pts))
    np.testing.assert_array_equal(again.out_of_bounds(pts), task.out_of_bounds(pts))
    np.testing.assert_array_equal(
        again.sample_initial(np.random.default_rng(4), 50),
        task.sample_initial(np.random.default_rng(4), 50),
    )
    # derived d_max and defaults
    plain = make_task()
    spec = plain.to_dict()
    assert spec["d_max"] is None and spec["state_bounds"] is None
    again = ReachAvoidTask.from_dict(spec)
    assert again.distance_bound == plain.distance_bound
    minimal = {k: spec[k] for k in ("initial_set", "target", "unsafe", "horizon")}
    assert ReachAvoidTask.from_dict(minimal).safety_margin == 0.0


def test_from_dict_rejects_unknown_keys():
    spec = make_task().to_dict()
    spec["horizn"] = 10
    with pytest.raises(ConfigError, match=r"^task: unknown keys \['horizn'\]"):
        ReachAvoidTask.from_dict(spec)


def test_from_dict_validates_fields(config_error: Any):
    spec = make_task().to_dict()
    spec["horizon"] = 0
    with config_error("horizon"):
        ReachAvoidTask.from_dict(spec)
    spec = make_task().to_dict()
    spec["target"] = {"type": "ball", "center": [0.0, 0.0], "radius": -1.0}
    with config_error("radius"):
        ReachAvoidTask.from_dict(spec)


def test_from_dict_missing_required_key_is_config_error(config_error: Any):
    spec = make_task().to_dict()
    del spec["horizon"]
    with config_error("task"):
        ReachAvoidTask.from_dict(spec)


def test_round_trip_keeps_max_sample_tries():
    task = make_task(max_sample_tries=7)
    assert ReachAvoidTask.from_dict(task.to_dict()).max_sample_tries == 7


def test_task_is_frozen():
    task = make_task()
    with pytest.raises(AttributeError):
        task.horizon = 5  # type: ignore[misc]


def test_one_start_is_drawn_as_the_batch_rule_draws_it() -> None:
    """``sample_initial(rng)`` (the env's reset, point distances) equals the batch path."""
    tasks = [
        ReachAvoidTask(
            initial_set=Box([-1.0, -1.0], [1.0, 1.0]),
            target=Box([0.2, 0.2], [0.9, 0.9]),  # overlaps the initial set: rejections
            unsafe=Union([Ball([-0.5, -0.5], 0.4), Box([-1.0, 0.5], [-0.5, 1.0])]),
            horizon=10,
            safety_margin=0.1,
        ),
        ReachAvoidTask(
            initial_set=Ball([0.0, 0.0, 0.0], 1.0),
            target=Ball([3.0, 0.0, 0.0], 0.5),
            unsafe=Box([0.5, -2.0, -2.0], [1.0, 2.0, 2.0]),
            horizon=10,
        ),
    ]
    for task in tasks:
        assert task._one_start_check() is not False
        for seed in range(30):
            r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
            for _ in range(5):
                one = task.sample_initial(r1)
                ref = task.sample_initial(r2, 1)[0]
                assert one.dtype == np.float64 and one.shape == (task.dim,)
                np.testing.assert_array_equal(one, ref)
            assert r1.bit_generator.state == r2.bit_generator.state


# --------------------------------------------------------------------------- state names


def test_state_names_and_units_label_the_coordinates():
    task = make_task(state_names=["position", "velocity"], state_units=("m", ""))
    assert task.state_names == ("position", "velocity") and task.state_units == ("m", "")
    assert task.state_labels == ("position [m]", "velocity")
    assert task.coordinate_text(1) == "x1 (velocity)"
    assert make_task(state_names=("p", "v")).state_labels == ("p", "v")
    plain = make_task()
    assert plain.state_names is None and plain.state_labels == ("x0", "x1")
    assert plain.coordinate_text(0) == "x0"
    assert axis_labels(None, None, 3) == ("x0", "x1", "x2")


def test_state_names_round_trip_and_stay_out_of_unnamed_descriptions():
    task = make_task(state_names=("p", "v"), state_units=("m", "m/s"))
    spec = json.loads(json.dumps(task.to_dict()))
    assert spec["state_names"] == ["p", "v"] and spec["state_units"] == ["m", "m/s"]
    again = ReachAvoidTask.from_dict(spec)
    assert again.to_dict() == task.to_dict() and again.state_labels == ("p [m]", "v [m/s]")
    assert "state_names" not in make_task().to_dict()  # unnamed tasks: the description as before
    assert "state_units" not in make_task(state_names=("p", "v")).to_dict()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"state_names": "pv"}, r"^state_names: expected a list of 2 strings, one per state"),
        ({"state_names": ["p"]}, r"^state_names: expected 2 entries, one per state coordinate "),
        ({"state_names": ["p", "v", "a"]}, r"the state has dimension 2$"),
        ({"state_names": ["p", 3]}, r"^state_names\[1\]: must be a string \(got int 3\)$"),
        ({"state_names": ["p", ""]}, r"^state_names\[1\]: must be a non-empty string"),
        ({"state_names": ["p", "x" * 41]}, r"^state_names\[1\]: 41 characters, more than the "),
        ({"state_names": ["p", "a\nb"]}, r"^state_names\[1\]: holds a control character"),
        ({"state_names": [" p", "v"]}, r"^state_names\[0\]: ' p' has leading or trailing spaces"),
        ({"state_names": ["p", "p"]}, r"^state_names: 'p' is given twice \(entries 0 and 1\)"),
        ({"state_units": ["m", "m/s"]}, r"^state_units: needs state_names too"),
        (
            {"state_names": ["p", "v"], "state_units": ["m"]},
            r"^state_units: expected 2 entries, one per state coordinate",
        ),
        (
            {"state_names": ["p", "v"], "state_units": ["m", "u" * 17]},
            r"^state_units\[1\]: 17 characters, more than the limit of 16; shorten it$",
        ),
    ],
)
def test_bad_state_names_are_one_line_errors(overrides: dict[str, Any], message: str):
    with pytest.raises(ConfigError, match=message) as info:
        make_task(**overrides)
    assert "\n" not in str(info.value)


def test_errors_that_name_a_coordinate_use_its_name():
    kw = {"initial_set": Box([-2.0, -2.0], [2.0, 2.0]), "state_bounds": Box([-3, 5], [3, 6])}
    with pytest.raises(ConfigError, match=r"^state_bounds: do not meet the initial set in x1 "):
        make_task(**kw)
    with pytest.raises(ConfigError, match=r"initial set in x1 \(velocity\) \(every episode"):
        make_task(**kw, state_names=("position", "velocity"))
