"""State-space drawing (:mod:`spt_dgpq.drawing`) and env rendering: the drawn geometry."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from matplotlib import patches
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

import spt_dgpq  # noqa: F401  (registers the benchmark ids)
from spt_dgpq import drawing
from spt_dgpq.envs import LinearSystem, PendulumStartSet, ReachAvoidEnv
from spt_dgpq.sets import Ball, Box, SetBase, Union
from spt_dgpq.tasks import ReachAvoidTask

BENCHMARKS = ("spt_dgpq/DCMotor-v0", "spt_dgpq/AircraftPitch-v0", "spt_dgpq/InvertedPendulum-v0")


def _ax() -> Any:
    return Figure().add_subplot()


def _patches(artists: list[Any], kind: type) -> list[Any]:
    return [a for a in artists if type(a) is kind]


class Annulus(SetBase):
    """A user set type with no registered projection (drawn by sampling)."""

    def __init__(self, center: Any, inner: float, outer: float) -> None:
        self.center = np.asarray(center, dtype=np.float64)
        self.inner, self.outer = float(inner), float(outer)
        self._dim = int(self.center.shape[0])

    def _signed_distance(self, xs: np.ndarray) -> np.ndarray:
        r = np.linalg.norm(xs - self.center, axis=1)
        return np.maximum(self.inner - r, r - self.outer)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        d = rng.standard_normal((n, self._dim))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = rng.uniform(self.inner, self.outer, (n, 1))
        return self.center + d * r

    def max_distance_over_box(self, low: Any, high: Any) -> float:
        return float(
            np.linalg.norm(np.maximum(np.abs(low - self.center), np.abs(high - self.center)))
        )

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.center - self.outer, self.center + self.outer

    def to_dict(self) -> dict[str, Any]:
        return {"type": "test_annulus", "center": self.center.tolist(), "inner": self.inner}


def double_integrator(
    margin: float = 0.1, render_mode: str | None = None, **task: Any
) -> ReachAvoidEnv:
    spec = {
        "initial_set": Box([-2.0, -0.5], [-1.0, 0.5]),
        "target": Ball([1.0, 0.0], 0.3),
        "unsafe": Box([-0.2, 0.4], [0.2, 1.0]),
        "horizon": 40,
        "safety_margin": margin,
        **task,
    }
    dyn = LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.1)
    return ReachAvoidEnv(dyn, ReachAvoidTask(**spec), [-1.0, 0.0, 1.0], render_mode=render_mode)


# ---------------------------------------------------------------------- sets to scale
def test_ball_projects_to_a_disc_of_the_same_radius_and_the_margin_adds_to_it() -> None:
    ax = _ax()
    ball = Ball([1.0, 2.0, 3.0], 0.4)
    (disc,) = drawing.draw_set(ax, ball, (0, 2), "unsafe")
    assert isinstance(disc, patches.Circle)
    assert disc.center == pytest.approx((1.0, 3.0)) and disc.radius == pytest.approx(0.4)
    (inflated,) = drawing.draw_set(ax, ball, (2, 1), "inflated", margin=0.25)
    assert inflated.center == pytest.approx((3.0, 2.0)) and inflated.radius == pytest.approx(0.65)
    assert inflated.get_linestyle() == "--" and inflated.get_facecolor()[3] == 0.0
    assert disc.get_data_transform() is ax.transData  # data coordinates: to scale


def test_box_projects_to_its_rectangle_and_the_inflated_box_has_rounded_corners() -> None:
    ax = _ax()
    box = Box([0.0, -1.0, 2.0], [1.0, 3.0, 2.5])
    (rect,) = drawing.draw_set(ax, box, (1, 2), "initial")
    assert isinstance(rect, patches.Rectangle)
    assert rect.get_xy() == pytest.approx((-1.0, 2.0))
    assert (rect.get_width(), rect.get_height()) == pytest.approx((4.0, 0.5))
    (rounded,) = drawing.draw_set(ax, box, (1, 2), "inflated", margin=0.2)
    assert isinstance(rounded, patches.Polygon)
    verts = rounded.get_xy()
    ext = (verts[:, 0].min(), verts[:, 1].min(), verts[:, 0].max(), verts[:, 1].max())
    assert ext == pytest.approx((-1.2, 1.8, 3.2, 2.7), abs=1e-12)
    # the Minkowski sum of the rectangle with a disc of the margin: every vertex lies exactly
    # 0.2 away from the rectangle, and the corners are round (not the outer rectangle's corner)
    flat = Box([-1.0, 2.0], [3.0, 2.5])
    assert np.allclose(flat.distance(verts), 0.2, atol=1e-12)
    outline = rounded.get_path()
    assert not outline.contains_point((-1.19, 1.81))
    assert outline.contains_point((-1.0 - 0.2 * 0.7, 2.0 - 0.2 * 0.7))
    area = 0.5 * abs(
        np.dot(verts[:, 0], np.roll(verts[:, 1], 1)) - np.dot(verts[:, 1], np.roll(verts[:, 0], 1))
    )
    assert area == pytest.approx(4.4 * 0.9 - (4 - math.pi) * 0.04, rel=1e-4)


def test_union_projects_to_its_members() -> None:
    ax = _ax()
    union = Union([Ball([0.0, 0.0], 0.5), Box([1.0, 1.0], [2.0, 1.5])])
    artists = drawing.draw_set(ax, union, None, "target", label="target")
    assert [type(a) for a in artists] == [patches.Circle, patches.Rectangle]
    assert artists[1].get_xy() == pytest.approx((1.0, 1.0))
    assert artists[0].get_label() == "target"
    assert to_rgb(artists[0].get_facecolor()) == pytest.approx(
        to_rgb(drawing.SET_STYLES["target"]["facecolor"])
    )


def test_a_user_set_in_2d_is_drawn_from_a_grid_of_its_distance() -> None:
    ring = Annulus([0.0, 0.0], 0.5, 1.0)
    (level,) = drawing.projected_shapes(ring)
    assert isinstance(level, drawing.Level)
    gx, gy = np.meshgrid(level.xs, level.ys)
    inside = ring.contains(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(gx.shape)
    assert np.array_equal(level.values <= 0.0, inside)
    artists = drawing.draw_set(_ax(), ring, None, "unsafe")
    assert len(artists) == 2  # filled region + boundary contour
    step = float(level.xs[1] - level.xs[0])
    for path in artists[1].get_paths():  # the boundary: both circles, nothing else
        r = np.hypot(path.vertices[:, 0], path.vertices[:, 1])
        assert np.all(np.minimum(np.abs(r - 0.5), np.abs(r - 1.0)) < step)
    radii = np.hypot(*np.concatenate([p.vertices for p in artists[1].get_paths()]).T)
    assert radii.min() < 0.5 + step and radii.max() > 1.0 - step


def test_a_user_set_in_3d_is_drawn_by_its_projected_samples() -> None:
    ring = Annulus([0.0, 0.0, 5.0], 0.5, 1.0)
    (cloud,) = drawing.projected_shapes(ring, (0, 2))
    assert isinstance(cloud, drawing.Cloud) and cloud.points.shape[0] > 1000
    r = np.hypot(cloud.points[:, 0], cloud.points[:, 1] - 5.0)
    assert np.all(r <= 1.0 + 1e-9)
    (inflated,) = drawing.projected_shapes(ring, (0, 2), margin=0.3)
    r = np.hypot(inflated.points[:, 0], inflated.points[:, 1] - 5.0)
    assert r.max() > 1.1 and r.max() <= 1.3 + 1e-9  # reaches into the margin
    (scatter,) = drawing.draw_set(_ax(), ring, (0, 2), "target")
    assert np.allclose(scatter.get_offsets(), cloud.points)


def test_a_set_that_cannot_be_sampled_is_drawn_as_its_bounding_box_with_a_warning() -> None:
    class Empty(Annulus):
        def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
            raise NotImplementedError

    thin = Empty([0.0, 0.0, 0.0], 0.5, 0.5)
    with pytest.warns(UserWarning, match="bounding box"):
        (rect,) = drawing.projected_shapes(thin, (0, 1))
    assert isinstance(rect, drawing.Rect) and rect.low == (-0.5, -0.5)


def test_registered_projection_of_the_pendulum_start_set() -> None:
    start = PendulumStartSet((-math.pi / 4, math.pi / 4), (-0.5, 0.5))
    (arc,) = drawing.projected_shapes(start, (0, 1))
    assert isinstance(arc, drawing.Polyline)
    assert np.allclose(np.hypot(arc.points[:, 0], arc.points[:, 1]), 1.0)
    assert np.arctan2(arc.points[[0, -1], 1], arc.points[[0, -1], 0]) == pytest.approx(
        [-math.pi / 4, math.pi / 4]
    )
    (rect,) = drawing.projected_shapes(start, (2, 1))
    assert rect.low == pytest.approx((-0.5, -math.sin(math.pi / 4)))
    assert rect.high == pytest.approx((0.5, math.sin(math.pi / 4)))
    (point,) = drawing.projected_shapes(PendulumStartSet((0.5, 0.5), (0.0, 0.0)), (0, 1))
    assert point.points.shape == (1, 2)


def test_draw_task_draws_every_set_and_the_margin() -> None:
    env = double_integrator(state_bounds=Box([-3.0, -2.0], [3.0, 2.0]))
    ax = _ax()
    out = drawing.draw_task(ax, env.task, labels=("p", "v"))
    assert set(out) == {"bounds", "initial", "target", "unsafe", "inflated"}
    (tgt,) = out["target"]
    assert tgt.center == pytest.approx((1.0, 0.0)) and tgt.radius == pytest.approx(0.3)
    (inflated,) = out["inflated"]
    assert isinstance(inflated, patches.Polygon) and inflated.get_linestyle() == "--"
    assert ax.get_xlabel() == "p" and ax.get_ylabel() == "v"
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 < -2.0 and x1 > 1.3 and y0 < -0.5 and y1 > 1.1
    assert ax.get_aspect() == 1.0


def test_check_axes(config_error: Any) -> None:
    assert drawing.check_axes(None, 3) == (0, 1)
    assert drawing.check_axes([2, 0], 3) == (2, 0)
    for bad in ((0, 0), (0, 3), (1,), "01", (True, 1)):
        with config_error("axes"):
            drawing.check_axes(bad, 3)  # type: ignore[arg-type]
    with config_error("axes"):
        drawing.check_axes(None, 1)


def test_view_limits_are_to_scale_for_a_box_ratio() -> None:
    task = double_integrator().task
    (x0, x1), (y0, y1) = drawing.view_limits(task, box_ratio=0.5)
    assert (y1 - y0) / (x1 - x0) == pytest.approx(0.5)
    (x0, x1), (y0, y1) = drawing.view_limits(task, points=[[5.0, 0.0]])
    assert x1 > 5.0


# ---------------------------------------------------------------------- trajectories
def test_trajectory_line_data_are_the_projected_states() -> None:
    states = np.array([[0.0, 1.0, 2.0], [0.5, 1.5, 2.5], [1.0, 2.0, 3.0], [1.2, 2.1, 3.3]])
    ax = _ax()
    color = drawing.OUTCOME_COLORS["collision"]
    main, tail, start = drawing.draw_trajectory(ax, states, (2, 0), color=color, reach_time=2)
    assert np.array_equal(np.column_stack(main.get_data()), states[:3][:, [2, 0]])
    assert np.array_equal(np.column_stack(tail.get_data()), states[2:][:, [2, 0]])
    assert np.array_equal(np.column_stack(start.get_data()), states[:1][:, [2, 0]])
    assert to_rgb(main.get_color()) == pytest.approx(to_rgb(color))
    (whole, _) = drawing.draw_trajectory(ax, states)
    assert len(whole.get_xdata()) == 4


def test_outcome_of_a_record() -> None:
    assert drawing.outcome_of({"reach_time": 3, "end": "unsafe"}) == "success"
    assert drawing.outcome_of({"reach_time": None, "end": "unsafe"}) == "collision"
    assert drawing.outcome_of({"reach_time": None, "end": "horizon"}) == "timeout"
    assert drawing.outcome_of({"reach_time": None, "end": "out_of_bounds"}) == "out_of_bounds"
    assert drawing.outcome_of({"outcome": "timeout", "reach_time": 2}) == "timeout"


# ---------------------------------------------------------------------- frames
def _pixel(canvas: drawing.TaskCanvas, xy: tuple[float, float]) -> tuple[int, int]:
    x, y = canvas.ax.transData.transform(xy)
    return int(canvas.size[1] - y), int(x)


def test_canvas_frame_shows_the_target_in_its_colour_and_the_trajectory() -> None:
    task = double_integrator().task
    canvas = drawing.TaskCanvas(task, size=(320, 240))
    states = np.array([[-1.5, 0.0], [-1.4, 0.1], [-1.2, 0.2]])
    frame = canvas.frame(states, step=2)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    want = np.array(to_rgb(drawing.SET_STYLES["target"]["facecolor"])) * 255
    row, col = _pixel(canvas, (1.0, 0.0))
    assert np.abs(frame[row, col].astype(float) - want).max() <= 2
    row, col = _pixel(canvas, (1.0, 0.2))  # inside the disc of radius 0.3
    assert np.abs(frame[row, col].astype(float) - want).max() <= 2
    row, col = _pixel(canvas, (1.0, 0.36))  # outside it
    assert np.abs(frame[row, col].astype(float) - want).max() > 20
    path = canvas.picture.path
    assert np.array_equal(np.column_stack(path.get_data()), states)
    # a second frame reuses the background and still draws the new state
    again = canvas.frame(np.vstack([states, [[-1.0, 0.3]]]), step=3)
    assert again.shape == frame.shape and not np.array_equal(again, frame)
    # leaving the view widens the limits
    far = canvas.frame(np.vstack([states, [[6.0, 0.0]]]), step=4, outcome="timeout")
    assert canvas.ax.get_xlim()[1] > 6.0 and far.shape == frame.shape


def test_canvas_refuses_a_tiny_frame(config_error: Any) -> None:
    with config_error("size"):
        drawing.TaskCanvas(double_integrator().task, size=(10, 10))


# ---------------------------------------------------------------------- env rendering
@pytest.mark.parametrize("env_id", BENCHMARKS)
def test_benchmarks_render_rgb_array_frames(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    assert env.metadata["render_fps"] == 20  # dt = 0.05 s
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.shape == (480, 480, 3)
    assert frame.dtype == np.uint8
    inner = env.unwrapped
    visited = [inner.state]
    for a in (0, 1, 0):
        env.step(a)
        visited.append(inner.state)
    frame = env.render()
    assert frame.shape == (480, 480, 3)
    path = inner._renderer.picture.path
    assert np.allclose(np.column_stack(path.get_data()), np.array(visited)[:, [0, 1]])
    env.close()


def test_rendered_env_frame_has_the_target_colour_at_the_target() -> None:
    env = gym.make("spt_dgpq/DCMotor-v0", render_mode="rgb_array")
    env.reset(options={"initial_state": np.array([0.2, 0.8, 0.0])})
    frame = env.render()
    canvas = env.unwrapped._renderer
    row, col = _pixel(canvas, (math.pi / 2, 0.0))
    want = np.array(to_rgb(drawing.SET_STYLES["target"]["facecolor"])) * 255
    assert np.abs(frame[row, col].astype(float) - want).max() <= 2
    env.close()


def test_user_env_renders_on_chosen_axes_and_episode_end_colours_the_path() -> None:
    env = double_integrator(render_mode="rgb_array")
    env.render_axes = (1, 0)
    env.reset(options={"initial_state": np.array([-1.5, 0.0])})
    done = False
    while not done:
        _, _, term, trunc, info = env.step(2)
        done = term or trunc
    env.render()
    picture = env._renderer.picture  # type: ignore[union-attr]
    assert picture.axes == (1, 0)
    want = drawing.OUTCOME_COLORS[
        {"target": "success", "unsafe": "collision"}.get(info["termination_reason"], "timeout")
    ]
    assert to_rgb(picture.path.get_color()) == pytest.approx(to_rgb(want))
    assert env.metadata["render_fps"] == 10  # dt = 0.1 s


def test_no_render_mode_records_nothing_and_render_warns() -> None:
    env = gym.make("spt_dgpq/AircraftPitch-v0")
    env.reset(seed=0)
    env.step(0)
    inner = env.unwrapped
    assert inner._render_states == [] and inner._renderer is None
    with pytest.warns(UserWarning, match="render_mode"):
        assert inner.render() is None


def test_human_mode_without_a_display_warns_and_shows_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    env = gym.make("spt_dgpq/DCMotor-v0", render_mode="human")
    with pytest.warns(UserWarning, match="no display"):
        env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once only
        env.step(0)
        assert env.render() is None
    env.close()


def test_check_env_passes_with_render_modes() -> None:
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for mode in ("rgb_array", "human"):
            check_env(gym.make("spt_dgpq/AircraftPitch-v0", render_mode=mode).unwrapped)


def test_sb3_make_vec_env_builds_rendering_envs() -> None:
    env_util = pytest.importorskip("stable_baselines3.common.env_util")
    vec = env_util.make_vec_env("spt_dgpq/AircraftPitch-v0", n_envs=2, seed=0)
    vec.reset()
    vec.step(np.array([0, 2]))
    assert vec.get_attr("render_mode") == ["rgb_array", "rgb_array"]
    images = vec.get_images()
    assert [im.shape for im in images] == [(480, 480, 3)] * 2
    vec.close()


def test_record_video_records_an_episode(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        gym.make("spt_dgpq/AircraftPitch-v0", render_mode="rgb_array"),
        str(tmp_path / "videos"),
        episode_trigger=lambda k: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_rgb_array_rendering_does_not_load_pyplot() -> None:
    code = (
        "import sys, gymnasium as gym, spt_dgpq\n"
        "env = gym.make('spt_dgpq/DCMotor-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0); env.step(0); assert env.render().shape == (480, 480, 3)\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


TASK_FILES = sorted((Path(__file__).parents[2] / "examples" / "tasks").glob("*.toml"))


@pytest.mark.parametrize("path", TASK_FILES, ids=[p.stem for p in TASK_FILES])
def test_task_file_envs_render(path: Path) -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make("spt_dgpq/Task-v0", task=str(path), render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.shape == (480, 480, 3)
    inner = env.unwrapped
    assert len(inner._render_states) == 2
    assert env.metadata["render_fps"] == max(1, min(120, round(1 / inner.dynamics.dt)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(inner)
    env.close()


def test_human_mode_with_a_non_interactive_backend_warns() -> None:
    code = (
        "import warnings, gymnasium as gym, spt_dgpq\n"
        "env = gym.make('spt_dgpq/DCMotor-v0', render_mode='human')\n"
        "with warnings.catch_warnings(record=True) as seen:\n"
        "    warnings.simplefilter('always')\n"
        "    env.reset(seed=0); env.step(0); env.step(1)\n"
        "msgs = [str(w.message) for w in seen if 'render_mode' in str(w.message)]\n"
        "assert len(msgs) == 1 and 'not interactive' in msgs[0], msgs\n"
        "env.close()\n"
    )
    env = {**os.environ, "DISPLAY": ":0", "MPLBACKEND": "Agg"}
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, env=env)


def test_rgb_array_list_and_the_task_name_in_the_frame_title() -> None:
    env = gym.make("spt_dgpq/DCMotor-v0", render_mode="rgb_array_list")
    env.reset(seed=0)
    env.step(0)
    env.step(1)
    frames = env.render()
    assert len(frames) == 3 and all(f.shape == (480, 480, 3) for f in frames)
    path = Path(__file__).parents[2] / "examples" / "tasks" / "double_integrator.toml"
    env = gym.make("spt_dgpq/Task-v0", task=str(path), render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    assert env.unwrapped._renderer.picture.text.get_text() == "double-integrator · t = 0"
