"""Figures (:mod:`spt_dgpq.analysis.plots`): files, formats, atomic writes, reproducible SVGs."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spt_dgpq.analysis import plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _curve(rng: np.random.Generator, steps: list[int]) -> list[dict[str, Any]]:
    return [
        {
            "step": s,
            "success_rate": float(rng.random()),
            "collision_rate": 0.0,
            "mean_reach_time": float(rng.uniform(5, 31)),
            "stable_rate": None,
        }
        for s in steps
    ]


def _trajectory(rng: np.random.Generator, n: int, reach: int | None) -> dict[str, Any]:
    states = np.cumsum(rng.normal(size=(n + 1, 3)), axis=0)
    return {
        "states": states.tolist(),
        "d_target": np.linspace(1.0, -0.2, n + 1).tolist(),
        "reach_time": reach,
    }


def _check_files(paths: list[Path]) -> None:
    assert sorted(p.suffix for p in paths) == [".png", ".svg"]
    for p in paths:
        assert p.is_file() and p.stat().st_size > 1000
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG_MAGIC
        else:
            ET.parse(p)  # well-formed XML
    leftovers = [q for q in paths[0].parent.iterdir() if q.name.startswith(".")]
    assert leftovers == []


def test_learning_curves(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    curves = {
        "spt_dgpq/AircraftPitch-v0": {
            "spt-dgpq": [_curve(rng, [0, 10, 20]), _curve(rng, [0, 10, 20])],
            "dqn": [_curve(rng, [0, 10, 20])],
        },
        # seeds with different checkpoints: only the common steps are drawn
        "spt_dgpq/DCMotor-v0": {"phi-reward": [_curve(rng, [0, 5, 10]), _curve(rng, [0, 10])]},
    }
    paths = plots.plot_learning_curves(
        curves,
        tmp_path / "figures" / "learning_curves",
        titles={"spt_dgpq/AircraftPitch-v0": "Aircraft Pitch"},
        labels={"spt-dgpq": "SPT-DGPQ"},
        horizons={"spt_dgpq/AircraftPitch-v0": 30},
    )
    _check_files(paths)
    assert {p.name for p in paths} == {"learning_curves.png", "learning_curves.svg"}


def test_trajectories(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    trajs = [_trajectory(rng, 30, reach) for reach in (3, None, 12, 30)]
    labels = ("angle θ [rad]", "angular velocity θ̇ [rad/s]", "current i [A]")
    paths = plots.plot_trajectories(trajs, tmp_path / "traj", labels, title="t", horizon=30)
    _check_files(paths)


def test_trajectories_of_several_methods_one_row_each(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    rows = {
        "SPT-CPACE (default)": [_trajectory(rng, 20, r) for r in (3, 5)],
        "SPT-DGPQ": [_trajectory(rng, 20, r) for r in (None, 7)],
    }
    labels = ("p [m]", "v [m/s]", "i [A]")
    fig = plots.figure_trajectories(rows, labels, title="Task (seed 0)", horizon=20)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 2 * 4  # one row per method: the distance, then each coordinate
    titles = [ax.get_title() for ax in axes]
    assert titles[0] == "SPT-CPACE (default): distance to target (dots: first reach)"
    assert titles[1:4] == [f"SPT-CPACE (default): {label}" for label in labels]
    assert titles[4].startswith("SPT-DGPQ: ") and titles[5] == "SPT-DGPQ: p [m]"
    assert [ax.get_ylabel() for ax in axes[1:4]] == list(labels)
    head = fig.get_suptitle()
    assert head.startswith("Task (seed 0)\n") and "SPT-CPACE (default) 2 of 2" in head
    assert "SPT-DGPQ 1 of 2" in head
    # every row of a column has the same limits
    assert axes[1].get_ylim() == axes[5].get_ylim()
    paths = plots.plot_method_trajectories(rows, tmp_path / "both", labels)
    _check_files(paths)


def test_svg_is_reproducible(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    trajs = [_trajectory(rng, 10, 4)]
    a = plots.plot_trajectories(trajs, tmp_path / "a", ("x", "y", "z"))
    b = plots.plot_trajectories(trajs, tmp_path / "b", ("x", "y", "z"))
    svg_a = next(p for p in a if p.suffix == ".svg").read_bytes()
    svg_b = next(p for p in b if p.suffix == ".svg").read_bytes()
    assert svg_a == svg_b


def test_failed_save_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    fig = Figure()
    fig.subplots().plot([0, 1], [0, 1])
    paths = plots.save_figure(fig, tmp_path / "f")
    before = {p: p.read_bytes() for p in paths}

    def boom(*args: Any, **kwargs: Any) -> None:
        args[0].write(b"partial")  # the figure is rendered into memory first
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        plots.save_figure(fig, tmp_path / "f")
    assert {p: p.read_bytes() for p in paths} == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["f.png", "f.svg"]


def test_plots_do_not_touch_pyplot(tmp_path: Path) -> None:
    """Figures use the object-oriented API only: pyplot (and its global state) stays unloaded."""
    code = (
        "import sys\n"
        "from spt_dgpq.analysis import plots\n"
        "t = {'states': [[0, 0, 0], [1, 1, 1]], 'd_target': [1.0, -0.1], 'reach_time': 1}\n"
        f"plots.plot_trajectories([t], {str(tmp_path / 'x')!r}, ('a', 'b', 'c'))\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert (tmp_path / "x.png").is_file()
