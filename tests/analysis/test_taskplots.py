"""Figures of the task (:mod:`spt_dgpq.analysis.taskplots`): drawn geometry, gap maps, files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis import taskplots
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.analysis.rollouts import rollout_trajectories
from spt_dgpq.drawing import OUTCOME_COLORS
from spt_dgpq.envs import LinearSystem, ReachAvoidEnv
from spt_dgpq.oracle import OracleResult, min_reach_time
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask

NAN = np.nan


def small_env() -> ReachAvoidEnv:
    """A 2-D double integrator with a short horizon (fast oracle)."""
    task = ReachAvoidTask(
        initial_set=Box([-1.0, -0.2], [-0.6, 0.2]),
        target=Ball([0.0, 0.0], 0.25),
        unsafe=Box([-0.4, 0.5], [-0.2, 0.8]),
        horizon=12,
        safety_margin=0.05,
    )
    dyn = LinearSystem([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], 0.2)
    return ReachAvoidEnv(dyn, task, [-1.0, 0.0, 1.0])


class Push:
    """Accelerate while left of the target, then brake: reaches from most starts."""

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> Any:
        p, v = float(obs[0]), float(obs[1])
        return np.asarray(2 if p + 0.6 * v < -0.1 else (0 if v > 0.2 else 1)), None


class Still:
    """Never moves: times out everywhere."""

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> Any:
        return np.asarray(1), None


def _lines(ax: Any) -> list[Any]:
    return [ln for ln in ax.lines if len(ln.get_xdata()) > 1]


# ---------------------------------------------------------------------- gap map values
def test_gap_grid_classifies_a_hand_made_example() -> None:
    grid = taskplots.gap_grid(
        xs=[0.0, 1.0, 2.0],
        ys=[10.0, 11.0],
        learned=[[5.0, NAN, 7.0], [NAN, 3.0, 4.0]],
        optimal=[[4.0, 2.0, NAN], [NAN, 3.0, 1.0]],
        proved=[[True, True, True], [False, False, True]],
        admissible=[[True, True, True], [True, True, False]],
    )
    assert grid.status.tolist() == [
        ["ok", "failed", "infeasible"],
        ["unknown", "unproved", "outside"],
    ]
    np.testing.assert_array_equal(grid.gap, [[1.0, NAN, NAN], [NAN, 0.0, NAN]])
    np.testing.assert_array_equal(grid.learned, [[5.0, NAN, 7.0], [NAN, 3.0, NAN]])
    np.testing.assert_array_equal(grid.optimal, [[4.0, 2.0, NAN], [NAN, 3.0, NAN]])
    assert grid.counts() == {
        "ok": 1,
        "unproved": 1,
        "failed": 1,
        "infeasible": 1,
        "unknown": 1,
        "outside": 1,
    }


def test_gap_grid_checks_shapes(config_error: Any) -> None:
    with config_error("learned"):
        taskplots.gap_grid([0, 1], [0], [[1.0]], [[1.0, 1.0]], [[True, True]], [[True, True]])


def test_gap_map_figure_draws_the_gaps_and_marks_the_other_cells() -> None:
    env = small_env()
    grid = taskplots.gap_grid(
        xs=[-0.9, -0.7],
        ys=[-0.1, 0.1],
        learned=[[6.0, NAN], [5.0, 9.0]],
        optimal=[[4.0, 3.0], [NAN, 5.0]],
        proved=[[True, True], [True, False]],
        admissible=[[True, True], [True, True]],
    )
    fig = taskplots.figure_gap_map(grid, env)
    ax = fig.axes[0]
    (gap_mesh,) = [c for c in ax.collections if c.get_gid() == "gap"]
    values = np.ma.filled(gap_mesh.get_array(), NAN).reshape(2, 2)
    np.testing.assert_array_equal(values, [[2.0, NAN], [NAN, 4.0]])
    (status_mesh,) = [c for c in ax.collections if c.get_gid() == "status"]
    codes = np.ma.filled(status_mesh.get_array(), NAN).reshape(2, 2)
    assert np.isnan(codes[0, 0]) and np.isnan(codes[1, 1])
    assert codes[0, 1] != codes[1, 0]  # failed and infeasible look different
    dots = [ln for ln in ax.lines if ln.get_marker() == "."]
    assert (
        len(dots) == 1
        and list(dots[0].get_xdata()) == [-0.7]
        and list(dots[0].get_ydata()) == [0.1]
    )
    # the task's sets are drawn on top, to scale
    circles = [p for p in ax.patches if type(p).__name__ == "Circle"]
    assert circles[0].center == pytest.approx((0.0, 0.0)) and circles[0].radius == 0.25


def test_compute_gap_grids_match_the_oracle_and_the_evaluation() -> None:
    env = small_env()
    grids = taskplots.compute_gap_grids(env, {"push": Push(), "still": Still()}, resolution=(3, 2))
    push = grids["push"]
    assert push.xs == pytest.approx([-1.0 + 0.4 / 6, -0.8, -0.6 - 0.4 / 6])
    assert push.ys == pytest.approx([-0.1, 0.1])
    starts = np.array([[x, y] for y in push.ys for x in push.xs])
    res = evaluate(Push(), env, starts=starts, stability=False)
    for k, x0 in enumerate(starts):
        iy, ix = divmod(k, 3)
        opt = min_reach_time(env, x0)
        if opt.steps is None:
            assert np.isnan(push.optimal[iy, ix]) and push.status[iy, ix] == "infeasible"
        else:
            assert push.optimal[iy, ix] == opt.steps
        rec = res.records[k]
        if rec.outcome == "success":
            assert push.learned[iy, ix] == rec.reach_time
            assert push.gap[iy, ix] == rec.reach_time - opt.steps
        else:
            assert np.isnan(push.learned[iy, ix])
    np.testing.assert_array_equal(grids["still"].optimal, push.optimal)  # one oracle run
    assert np.all(push.status != "outside")  # the grid covers the initial box


def test_gap_map_needs_a_2d_task(config_error: Any) -> None:
    import gymnasium as gym

    with config_error("env"):
        taskplots.compute_gap_grids(gym.make("spt_dgpq/DCMotor-v0"), {"still": Still()})


# ---------------------------------------------------------------------- state space
def _records() -> list[dict[str, Any]]:
    return [
        {"states": [[-0.8, 0.0], [-0.5, 0.1], [-0.1, 0.0]], "reach_time": 2, "end": "horizon"},
        {"states": [[-0.9, 0.1], [-0.3, 0.6]], "reach_time": None, "end": "unsafe"},
        {
            "states": [[-0.7, -0.1], [-0.7, -0.1], [-0.7, -0.1]],
            "reach_time": None,
            "end": "horizon",
        },
    ]


def test_state_space_lines_are_the_trajectories_coloured_by_outcome() -> None:
    env = small_env()
    recs = _records()
    fig = taskplots.figure_state_space(env, recs)
    ax = fig.axes[0]
    lines = _lines(ax)
    assert len(lines) == 3
    for line, rec, outcome in zip(lines, recs, ("success", "collision", "timeout"), strict=True):
        states = np.asarray(rec["states"])
        cut = states.shape[0] if rec["reach_time"] is None else rec["reach_time"] + 1
        np.testing.assert_array_equal(np.column_stack(line.get_data()), states[:cut])
        assert to_rgb(line.get_color()) == pytest.approx(to_rgb(OUTCOME_COLORS[outcome]))
    starts = [ln for ln in ax.lines if ln.get_marker() == "o"]
    assert sorted(tuple(np.column_stack(s.get_data())[0]) for s in starts) == sorted(
        tuple(r["states"][0]) for r in recs
    )
    names = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"reached (1)", "collided (1)", "timed out (1)", "target", "unsafe set"} <= set(names)


def test_state_space_of_a_3d_task_on_several_projections() -> None:
    import gymnasium as gym

    env = gym.make("spt_dgpq/DCMotor-v0")
    recs = [{"states": [[0.5, 0.1, 0.2], [0.7, 0.2, 0.3]], "reach_time": None, "end": "horizon"}]
    fig = taskplots.figure_state_space(env, recs, axes=[(0, 1), (0, 2), (1, 2)])
    assert len(fig.axes) == 3
    for ax, pair in zip(fig.axes, [(0, 1), (0, 2), (1, 2)], strict=True):
        (line,) = _lines(ax)
        np.testing.assert_array_equal(
            np.column_stack(line.get_data()), np.asarray(recs[0]["states"])[:, list(pair)]
        )
        circles = [p for p in ax.patches if type(p).__name__ == "Circle"]
        assert circles[0].center == pytest.approx(np.array([np.pi / 2, 0.0, 0.0])[list(pair)])
    assert fig.axes[0].get_xlabel() == "angle θ [rad]"


def test_optimal_vs_learned_draws_the_oracle_witness_beside_the_policy() -> None:
    env = small_env()
    x0 = np.array([-0.8, 0.0])
    opt = min_reach_time(env, x0)
    assert opt.proved and opt.steps is not None
    learned = rollout_trajectories(Push(), env, x0[None, :])
    none = OracleResult(None, (), x0[None, :], True, 1, "test", 13)
    fig = taskplots.figure_optimal_vs_learned(
        env,
        [opt, none],
        {"push": learned * 2, "still": rollout_trajectories(Still(), env, np.stack([x0, x0]))},
    )
    ax = fig.axes[0]
    dashed = [ln for ln in _lines(ax) if ln.get_linestyle() == "--"]
    assert len(dashed) == 1
    np.testing.assert_allclose(np.column_stack(dashed[0].get_data()), opt.states)
    solid = [ln for ln in _lines(ax) if ln.get_linestyle() == "-" and ln.get_alpha() == 0.9]
    states = np.asarray(learned[0]["states"])
    cut = len(states) if learned[0]["reach_time"] is None else learned[0]["reach_time"] + 1
    np.testing.assert_allclose(np.column_stack(solid[0].get_data()), states[:cut])
    assert ax.get_title().startswith(f"start 1: optimum {opt.steps}\npush ")
    assert "infeasible within T = 12" in fig.axes[1].get_title()
    assert not [ln for ln in _lines(fig.axes[1]) if ln.get_linestyle() == "--"]


def test_optimal_vs_learned_needs_one_record_per_start(config_error: Any) -> None:
    env = small_env()
    opt = min_reach_time(env, [-0.8, 0.0])
    with config_error("learned"):
        taskplots.figure_optimal_vs_learned(env, [opt, opt], {"m": _records()[:1]})


# ---------------------------------------------------------------------- files
def _names(paths: list[Path]) -> set[str]:
    return {p.name for p in paths}


def test_draw_compare_figures_writes_png_and_svg(tmp_path: Path) -> None:
    env = small_env()
    starts = env.task.sample_initial(np.random.default_rng(0), 6)
    oracle = [min_reach_time(env, x) for x in starts[:2]]
    recs = rollout_trajectories(Still(), env, starts)
    paths = taskplots.draw_compare_figures(
        env,
        starts,
        {"Push policy": Push(), "still (records)": recs},
        oracle,
        tmp_path / "figs",
        gap_resolution=3,
    )
    stems = {
        "state_space_push-policy",
        "state_space_still-records",
        "optimal_vs_learned",
        "gap_map_push-policy",
    }
    assert _names(paths) == {f"{s}.{e}" for s in stems for e in ("png", "svg")}
    for p in paths:
        assert p.parent == tmp_path / "figs" and p.stat().st_size > 0
        head = p.read_bytes()[:8]
        assert (
            head.startswith(b"\x89PNG") if p.suffix == ".png" else b"<svg" in p.read_bytes()[:400]
        )


def test_draw_compare_figures_from_a_task_and_records(tmp_path: Path, config_error: Any) -> None:
    env = small_env()
    starts = np.array([[-0.8, 0.0]])
    recs = rollout_trajectories(Push(), env, starts)
    paths = taskplots.draw_compare_figures(env.task, starts, {"A": recs}, None, tmp_path)
    assert _names(paths) == {"state_space_a.png", "state_space_a.svg"}
    with config_error("methods"):
        taskplots.draw_compare_figures(env.task, starts, {"A": Push()}, None, tmp_path)
    with config_error("methods"):
        taskplots.draw_compare_figures(env, starts, {}, None, tmp_path)
    with config_error("starts"):
        taskplots.draw_compare_figures(env, [[0.0, 0.0, 0.0]], {"A": recs}, None, tmp_path)


def test_draw_evaluation_figures(tmp_path: Path) -> None:
    env = small_env()
    starts = env.task.sample_initial(np.random.default_rng(1), 5)
    paths = taskplots.draw_evaluation_figures(
        env, Push(), starts, tmp_path, label="push", n_optimal=2, gap_resolution=2
    )
    assert _names(paths) == {
        f"{s}.{e}"
        for s in ("state_space_push", "optimal_vs_learned", "gap_map_push")
        for e in ("png", "svg")
    }


def test_svg_figures_are_reproducible(tmp_path: Path) -> None:
    env = small_env()
    a = taskplots.plot_state_space(env, _records(), tmp_path / "a")
    b = taskplots.plot_state_space(env, _records(), tmp_path / "b")
    svg = [p for p in a + b if p.suffix == ".svg"]
    assert svg[0].read_bytes() == svg[1].read_bytes()


def test_slug_and_axes_pairs(config_error: Any) -> None:
    assert taskplots.slug("SB3 DQN") == "sb3-dqn" and taskplots.slug("???") == "method"
    assert taskplots.axes_pairs(3) == [(0, 1)]
    assert taskplots.axes_pairs(3, every=True) == [(0, 1), (0, 2), (1, 2)]
    assert taskplots.axes_pairs(4, every=True) == [(0, 1)]
    assert taskplots.axes_pairs(3, (2, 0)) == [(2, 0)]
    assert taskplots.axes_pairs(3, [(2, 0), (1, 2)]) == [(2, 0), (1, 2)]
    with config_error("axes"):
        taskplots.axes_pairs(2, (0, 2))


@pytest.mark.parametrize(("algo", "label"), [("spt-cpace", "SPT-CPACE"), ("spt-dgpq", "SPT-DGPQ")])
def test_cli_evaluate_plots_name_the_runs_learner(
    algo: str, label: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from click.testing import CliRunner

    from spt_dgpq.cli import main

    saved: dict[str, Any] = {}  # file stem -> the figure, read back before it is saved
    real_save = taskplots.save_figure

    def spy(fig: Any, stem: Any) -> list[Path]:
        saved[Path(stem).name] = fig
        return real_save(fig, stem)

    monkeypatch.setattr(taskplots, "save_figure", spy)
    out = tmp_path / "run"
    runner = CliRunner()
    train = ["train", "--env", "spt_dgpq/AircraftPitch-v0", "--steps", "200", "--out", str(out)]
    res = runner.invoke(main, [*train, "--algo", algo, "--no-progress"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(main, ["evaluate", str(out), "--episodes", "3", "--plots"])
    assert res.exit_code == 0, res.output
    figs = out / "eval" / "figures"
    assert sorted(p.name for p in figs.iterdir()) == [
        "optimal_vs_learned.png", "optimal_vs_learned.svg",
        f"state_space_{algo}.png", f"state_space_{algo}.svg",
    ]  # fmt: skip
    assert f"wrote 4 figures (PNG + SVG) to {figs}" in res.output
    state = saved[f"state_space_{algo}"].get_suptitle()
    assert state.startswith(f"spt_dgpq/AircraftPitch-v0 · {label}\n"), state
    other = "SPT-DGPQ" if label == "SPT-CPACE" else "SPT-CPACE"
    optimal = saved["optimal_vs_learned"]
    legend = [t.get_text() for t in optimal.legends[0].get_texts()]
    assert label in legend and other not in legend
    assert all(label in ax.get_title() for ax in optimal.axes if ax.get_visible())
    assert all(other not in ax.get_title() for ax in optimal.axes)
    assert optimal.axes[0].get_xlabel() == "angle of attack α [rad]"
    res = runner.invoke(main, ["evaluate", str(out), "--episodes", "3"])
    assert res.exit_code == 0 and "figures" not in res.output


def test_evaluation_figures_take_the_policys_label(tmp_path: Path) -> None:
    from spt_dgpq.analysis._figures import policy_label

    class Named(Push):
        label = "My Learner"

    assert policy_label(Named()) == "My Learner" and policy_label(Push()) == "Push"
    env = small_env()
    starts = env.task.sample_initial(np.random.default_rng(0), 3)
    kw: dict[str, Any] = {"n_optimal": 0, "gap_map": False}
    paths = taskplots.draw_evaluation_figures(env, Named(), starts, tmp_path / "a", **kw)
    assert {p.name for p in paths} == {"state_space_my-learner.png", "state_space_my-learner.svg"}
    paths = taskplots.draw_evaluation_figures(env, Push(), starts, tmp_path / "b", label="X", **kw)
    assert {p.name for p in paths} == {"state_space_x.png", "state_space_x.svg"}


def test_env_name_for_titles() -> None:
    import gymnasium as gym

    from spt_dgpq.analysis._figures import env_name

    path = Path(__file__).parents[2] / "examples" / "tasks" / "double_integrator.toml"
    assert env_name(gym.make("spt_dgpq/Task-v0", task=str(path))) == "double-integrator"
    assert env_name(gym.make("spt_dgpq/DCMotor-v0")) == "spt_dgpq/DCMotor-v0"
    assert env_name(small_env()) == "ReachAvoidEnv"


def test_view_shows_paths_up_to_the_first_reach_not_the_tail_after_it() -> None:
    env = small_env()
    recs = [
        {"states": [[-0.8, 0.0], [-0.1, 0.0], [50.0, 0.0]], "reach_time": 1, "end": "horizon"},
        {"states": [[-0.9, 0.1], [3.0, 0.1]], "reach_time": None, "end": "horizon"},
    ]
    ax = taskplots.figure_state_space(env, recs).axes[0]
    x0, x1 = ax.get_xlim()
    assert 3.0 < x1 < 50.0 and x0 < -1.0
    tail = [ln for ln in ax.lines if ln.get_alpha() == 0.25]
    assert len(tail) == 1 and tail[0].get_xdata()[-1] == 50.0  # drawn, clipped by the view


def test_a_task_files_state_names_label_every_figure(tmp_path: Path) -> None:
    import gymnasium as gym

    from spt_dgpq.envs import load_task

    path = Path(__file__).parents[2] / "examples" / "tasks" / "double_integrator.toml"
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("state_")]
    text = "\n".join(lines).replace(
        'name = "double-integrator"',
        'name = "double-integrator"\nstate_names = ["position x", "velocity v"]\n'
        'state_units = ["m", "m/s"]',
    )
    named = tmp_path / "named.toml"
    named.write_text(text + "\n")
    env = gym.make("spt_dgpq/Task-v0", task=str(named))
    inner = env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    starts = inner.task.sample_initial(np.random.default_rng(0), 2)
    recs = rollout_trajectories(Still(), env, starts)
    want = ("position x [m]", "velocity v [m/s]")
    figs = [
        taskplots.figure_state_space(env, recs),
        taskplots.figure_methods_state_space(env, {"A": recs, "B": recs}),
        taskplots.figure_optimal_vs_learned(env, [None, None], {"A": recs}),
    ]
    grid = taskplots.compute_gap_grids(env, {"A": Still()}, resolution=2, max_nodes=2000)["A"]
    figs.append(taskplots.figure_gap_map(grid, env))
    for fig in figs:
        for ax in (a for a in fig.axes if a.get_visible() and a.get_xlabel()):
            assert (ax.get_xlabel(), ax.get_ylabel()) == want
    # a task (records only) carries its own names
    fig = taskplots.figure_state_space(load_task(named).task, recs)
    assert fig.axes[0].get_xlabel() == "position x [m]"


def test_methods_state_space_one_row_per_method_with_its_label() -> None:
    env = small_env()
    starts = env.task.sample_initial(np.random.default_rng(1), 4)
    rows = {
        "SPT-CPACE (default)": rollout_trajectories(Push(), env, starts),
        "SPT-DGPQ": rollout_trajectories(Still(), env, starts),
    }
    fig = taskplots.figure_methods_state_space(env, rows, axes=[(0, 1), (1, 0)], title="T")
    assert len(fig.axes) == 4
    first, _, second, _ = fig.axes
    assert first.get_title().startswith("SPT-CPACE (default): ")
    assert second.get_title() == "SPT-DGPQ: 4 timed out"
    assert fig.axes[0].get_xlim() == fig.axes[2].get_xlim()  # the same region in every row
    assert fig.get_suptitle().startswith("T\n4 greedy trajectories per method")
    with pytest.raises(ConfigError, match=r"^methods: "):
        taskplots.figure_methods_state_space(env, {})


def test_each_panel_has_its_own_view_and_flat_ones_are_marked() -> None:
    from spt_dgpq.analysis._figures import TO_SCALE_RATIOS

    env = small_env()
    # a path far to the left: the first projection is flat, its transpose tall
    recs = [{"states": [[-0.8, 0.0], [-30.0, 0.1]], "reach_time": None, "end": "horizon"}]
    fig = taskplots.figure_state_space(env, recs, axes=[(0, 1), (1, 0)])
    flat, tall = fig.axes
    for ax in (flat, tall):
        notes = [t.get_text() for t in ax.texts]
        assert notes == ["axes not to scale"] and ax.get_aspect() == "auto"
    (x0, x1), (y0, y1) = flat.get_xlim(), flat.get_ylim()
    assert x0 < -30.0 and (y1 - y0) / (x1 - x0) < TO_SCALE_RATIOS[0]
    near = taskplots.figure_state_space(env, [{**recs[0], "states": [[-0.8, 0.0]]}])
    assert near.axes[0].get_aspect() == 1.0 and not near.axes[0].texts
