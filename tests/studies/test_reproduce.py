"""The reproduction pipeline (:mod:`spt_dgpq.studies.reproduce`) and ``spt-dgpq reproduce``.

Budgets are tiny (a few hundred steps, a handful of episodes): these pin the protocol (seeds,
held-out starts, files, resume, parallel = serial), not learning quality.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from dataclasses import FrozenInstanceError, asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result

from spt_dgpq._errors import ConfigError
from spt_dgpq.cli import main
from spt_dgpq.envs import BENCHMARK_IDS
from spt_dgpq.learner.cpace.config import CPaceConfig
from spt_dgpq.pipeline.lock import LOCK_FILE
from spt_dgpq.studies.reproduce import (
    DEFAULT_METHODS,
    EVAL_SEED_OFFSET,
    METHODS,
    PAPER_TABLE2,
    ReproduceConfig,
    format_table2,
    make_run_specs,
    resolve_benchmark,
    resolve_methods,
    rollout_trajectories,
    run_one,
    run_reproduction,
    summarize,
)
from spt_dgpq.studies.reproduce.figures import draw_figures

MOTOR, PITCH, PENDULUM = BENCHMARK_IDS
DGPQ_METHODS = ("spt-dgpq", "phi-reward", "d-reward")
RUN_FILES = {
    "config.json",
    "model.zip",
    "progress.csv",
    "curve.csv",
    "metrics.json",
    "episodes.csv",
    "trajectories.json",
}
TIME_KEYS = {"train_time_s", "train_cpu_s", "eval_time_s", "compile_time_s", "learner_stats"}


def tiny(**kw: Any) -> ReproduceConfig:
    base: dict[str, Any] = {
        "benchmarks": ("pitch", "pendulum"),
        "methods": DGPQ_METHODS,
        "seeds": 2,
        "steps": 120,
        "eval_episodes": 6,
        "quick": True,
        "curve_points": 2,
        "curve_episodes": 3,
        "trajectory_starts": 3,
        "jobs": 2,
    }
    base.update(kw)
    return ReproduceConfig(**base)


def untimed(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in TIME_KEYS} for r in runs]


@pytest.fixture(scope="module")
def first(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("repro") / "out"
    return out, run_reproduction(tiny(), out, progress=False)


# ----------------------------------------------------------------------------- config


def test_config_defaults_full_and_quick() -> None:
    full = ReproduceConfig()
    assert (full.seeds, full.steps, full.eval_episodes) == (5, 40_000, 1000)
    assert full.benchmarks == BENCHMARK_IDS and full.jobs == 2 and full.methods is None
    quick = ReproduceConfig(quick=True)
    assert (quick.seeds, quick.steps, quick.eval_episodes) == (2, 3000, 100)
    # explicit values win over the quick defaults
    assert ReproduceConfig(quick=True, seeds=3, steps=500).seeds == 3
    assert ReproduceConfig(quick=True, seeds=3, steps=500).steps == 500
    assert ReproduceConfig(seed=7, seeds=3).training_seeds == (7, 8, 9)
    with pytest.raises(FrozenInstanceError):
        full.steps = 3  # type: ignore[misc]
    d = full.to_dict()
    json.dumps(d)
    assert d["training_seeds"] == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"seeds": 0}, "seeds"),
        ({"steps": 0}, "steps"),
        ({"steps": 2.5}, "steps"),
        ({"eval_episodes": 0}, "eval_episodes"),
        ({"jobs": 0}, "jobs"),
        ({"seed": -1}, "seed"),
        ({"curve_points": -1}, "curve_points"),
        ({"seeds": True}, "seeds"),
        ({"benchmarks": ("nope",)}, "benchmarks"),
        ({"benchmarks": ()}, "benchmarks"),
        ({"benchmarks": "pitch"}, "benchmarks"),
        ({"benchmarks": ("pitch", "AircraftPitch-v0")}, "benchmarks"),
        ({"methods": ("spt-dgpq", "ppo")}, "methods"),
        ({"methods": ()}, "methods"),
        ({"methods": ("dqn", "dqn")}, "methods"),
        ({"seed": 999_999, "seeds": 2}, "eval_seed_offset"),
        ({"eval_seed_offset": 3, "seeds": 5}, "eval_seed_offset"),
        ({"quick": "yes"}, "quick"),
    ],
)
def test_config_errors_name_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        ReproduceConfig(**kwargs)
    message = str(info.value)
    assert message.startswith(f"{field}:"), message
    assert "\n" not in message


def test_benchmark_aliases_and_method_order() -> None:
    for name in ("motor", "DCMotor", "dc-motor", "DCMotor-v0", MOTOR, "dc_motor"):
        assert resolve_benchmark(name) == MOTOR
    assert resolve_benchmark("Pitch") == PITCH
    assert resolve_benchmark("inverted-pendulum") == PENDULUM
    cfg = ReproduceConfig(methods=("d-reward", "spt-dgpq"))
    assert cfg.methods == ("spt-dgpq", "d-reward")  # table order


def test_dqn_is_skipped_with_a_warning_unless_requested(monkeypatch: pytest.MonkeyPatch) -> None:
    import spt_dgpq.studies.reproduce.config as peers  # where the runner looks it up

    monkeypatch.setattr(peers, "peers_available", lambda: False)
    methods, warns = resolve_methods(ReproduceConfig())
    assert methods == ("spt-cpace", *DGPQ_METHODS)
    assert len(warns) == 1 and "dqn" in warns[0] and "spt-dgpq[peers]" in warns[0]
    with pytest.raises(ConfigError, match=r"^dqn: needs stable-baselines3 and torch"):
        resolve_methods(ReproduceConfig(methods=("spt-dgpq", "dqn")))
    monkeypatch.setattr(peers, "peers_available", lambda: True)
    assert resolve_methods(ReproduceConfig())[0] == DEFAULT_METHODS
    # the default learner first, then the paper's rows and DQN: every method
    assert DEFAULT_METHODS == ("spt-cpace", "spt-dgpq", "phi-reward", "d-reward", "dqn")
    assert tuple(METHODS) == DEFAULT_METHODS
    assert METHODS["spt-cpace"].label == "SPT-CPACE (default)"
    assert METHODS["spt-dgpq"].label == "SPT-DGPQ" and METHODS["spt-dgpq"].paper_key


def test_run_specs_seeds_are_held_out_and_shared(tmp_path: Path) -> None:
    cfg = tiny(seeds=3, seed=4)
    specs = make_run_specs(cfg, tmp_path, DGPQ_METHODS)
    assert len(specs) == 2 * 3 * 3
    train = {s.seed for s in specs}
    assert train == {4, 5, 6}
    evals = {s.eval_seed for s in specs} | {s.curve_seed for s in specs}
    assert not (train & evals)
    for s in specs:
        assert s.eval_seed == EVAL_SEED_OFFSET + s.seed
        assert s.run_dir == str(
            tmp_path / s.benchmark.split("/")[-1] / s.method / f"seed{s.seed_index}"
        )
        assert s.learner_config  # resolved once, in the parent
    # every method of a benchmark and seed index is evaluated on the same starts
    by_key: dict[tuple[str, int], set[int]] = {}
    for s in specs:
        by_key.setdefault((s.benchmark, s.seed_index), set()).add(s.eval_seed)
    assert all(len(v) == 1 for v in by_key.values())
    assert specs[0].curve_every == 60


# ----------------------------------------------------------------------------- aggregation


def _run(bench: str, method: str, k: int, success: float, stable: float | None) -> dict[str, Any]:
    return {
        "benchmark": bench,
        "method": method,
        "seed_index": k,
        "success_rate": success,
        "collision_rate": 0.1,
        "stable_rate": stable,
        "mean_reach_time": 10.0 + k,
        "train_time_s": 2.0,
        "horizon": 30,
    }


def test_summarize_and_table_layout() -> None:
    runs = [
        _run(PITCH, "spt-dgpq", 0, 0.5, None),
        _run(PITCH, "spt-dgpq", 1, 0.7, None),
        _run(PITCH, "d-reward", 0, 0.2, None),
        _run(PENDULUM, "spt-dgpq", 0, 1.0, 0.25),
        _run(PENDULUM, "d-reward", 0, 0.0, 0.0),
    ]
    summary = summarize(runs)
    cell = summary[PITCH]["spt-dgpq"]
    assert cell["success"]["mean"] == pytest.approx(60.0)
    assert cell["success"]["std"] == pytest.approx(np.std([50.0, 70.0], ddof=1))
    assert cell["time"]["mean"] == pytest.approx(10.5)
    assert cell["n_seeds"] == 2
    assert "stable" not in cell
    assert summary[PITCH]["d-reward"]["success"]["std"] is None  # one seed
    assert summary[PENDULUM]["spt-dgpq"]["stable"]["mean"] == pytest.approx(25.0)

    md = format_table2(summary, [PITCH, PENDULUM], ["spt-dgpq", "d-reward"], notes=["n1"])
    lines = md.strip().splitlines()
    assert "Aircraft Pitch" in lines[0] and "Inverted Pendulum" in lines[0]
    header = lines[2]
    assert header.count("Success %") == 2 and header.count("Stable %") == 1
    assert header.count("Train s") == 2
    width = {line.count("|") for line in lines[:7]}
    assert len(width) == 1  # every row has the same number of cells
    ours = next(line for line in lines if line.startswith("| SPT-DGPQ |"))
    assert "**60.0 ± 14.1**" in ours  # best success on pitch, bold
    paper = next(line for line in lines if line.startswith("| *SPT-DGPQ (paper)*"))
    assert "*74.7*" in paper and "*24.4*" in paper and "*2.89*" in paper
    assert any(line.startswith("| *d-reward (paper)*") for line in lines)
    assert lines[-1] == "n1"


def test_paper_numbers() -> None:
    assert PAPER_TABLE2[MOTOR]["spt-dgpq"] == {"success": 85.2, "collision": 0.9, "time": 36.63}
    assert PAPER_TABLE2[PITCH]["d-reward"]["time"] == 6.97
    assert PAPER_TABLE2[PENDULUM]["phi-reward"]["stable"] == 15.5


# ----------------------------------------------------------------------------- pipeline


def test_full_size_figures_are_png_and_svg(
    first: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    out, res = first
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "figures")
    written = draw_figures(copy, res["runs"], tiny(quick=False), res["methods"])
    names = {p.name for p in written}
    for stem in (
        "learning_curves",
        "trajectories_AircraftPitch-v0",
        "state_space_AircraftPitch-v0",
    ):
        assert {f"{stem}.png", f"{stem}.svg"} <= names


def test_outputs(first: tuple[Path, dict[str, Any]]) -> None:
    out, res = first
    for name in ("table2.md", "table2.csv", "results.json", "config.json"):
        assert (out / name).is_file(), name
    figs = {p.name for p in (out / "figures").iterdir()}
    assert {"learning_curves.png", "trajectories_AircraftPitch-v0.png"} <= figs
    assert {"state_space_AircraftPitch-v0.png", "state_space_InvertedPendulum-v0.png"} <= figs
    assert not any(f.endswith(".svg") for f in figs)  # --quick: PNG only
    assert len(res["trained"]) == 12 and res["skipped"] == []
    table = (out / "table2.md").read_text()
    assert "SPT-DGPQ (paper)" in table and "Stable %" in table
    assert table.strip().endswith(res["table_md"].strip().splitlines()[-1])
    results = json.loads((out / "results.json").read_text())
    assert len(results["runs"]) == 12
    assert results["summary"][PITCH]["phi-reward"]["n_seeds"] == 2
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["steps"] == 120 and cfg["methods_run"] == list(DGPQ_METHODS)
    with (out / "table2.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["source"] for r in rows} == {"ours", "paper"}
    assert len([r for r in rows if r["source"] == "ours"]) == 6
    assert not (out / ".reproduce.lock").exists()


def test_run_directories(first: tuple[Path, dict[str, Any]]) -> None:
    out, res = first
    for r in res["runs"]:
        d = out / r["benchmark"].split("/")[-1] / r["method"] / f"seed{r['seed_index']}"
        assert RUN_FILES <= {p.name for p in d.iterdir()}, d
        metrics = json.loads((d / "metrics.json").read_text())  # the one run-directory schema
        assert {k: r[k] for k in metrics["eval"]} == metrics["eval"]
        assert r["curve"] == metrics["curve"]
        assert r["n_episodes"] == 6 and r["train_time_s"] >= 0
        assert [p["step"] for p in r["curve"]] == [0, 60, 120]
        assert (r["stable_rate"] is None) == (r["benchmark"] != PENDULUM)
        with (d / "episodes.csv").open() as fh:
            assert len(list(csv.DictReader(fh))) == 6
        exp = json.loads((d / "config.json").read_text())["experiment"]
        assert exp["eval_seed"] == EVAL_SEED_OFFSET + exp["seed"]
        trajs = json.loads((d / "trajectories.json").read_text())["trajectories"]
        assert len(trajs) == 3
    # no temporary files are left behind
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


def test_same_held_out_starts_for_every_method(first: tuple[Path, dict[str, Any]]) -> None:
    out, _ = first
    starts = set()
    for method in DGPQ_METHODS:
        with (out / "AircraftPitch-v0" / method / "seed1" / "episodes.csv").open() as fh:
            starts.add(tuple(row["start"] for row in csv.DictReader(fh)))
    assert len(starts) == 1


def test_resume_skips_finished_runs(first: tuple[Path, dict[str, Any]]) -> None:
    out, res = first
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/*/seed*/*")}
    again = run_reproduction(tiny(figures=False), out, progress=False)
    assert again["trained"] == [] and len(again["skipped"]) == 12
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/*/seed*/*")} == stamps
    assert again["runs"] == res["runs"]
    assert again["table_md"] == res["table_md"]


def test_resume_redoes_only_missing_runs(tmp_path: Path) -> None:
    import shutil

    cfg = tiny(benchmarks=("pitch",), methods=("d-reward", "phi-reward"), seeds=1, figures=False)
    run_reproduction(cfg, tmp_path, progress=False)
    keep = tmp_path / "AircraftPitch-v0" / "phi-reward" / "seed0" / "model.zip"
    stamp = keep.stat().st_mtime_ns
    shutil.rmtree(tmp_path / "AircraftPitch-v0" / "d-reward" / "seed0")
    again = run_reproduction(cfg, tmp_path, progress=False)
    assert again["trained"] == ["AircraftPitch-v0/d-reward/seed0"]
    assert again["skipped"] == ["AircraftPitch-v0/phi-reward/seed0"]
    assert keep.stat().st_mtime_ns == stamp
    # a finished run made with other settings is an error, not silently reused
    with pytest.raises(ConfigError, match=r"^out: .*steps=120.*steps=121"):
        run_reproduction(replace(cfg, steps=121), tmp_path, progress=False)


def test_jobs_do_not_change_results(first: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    _, res = first
    serial = run_reproduction(tiny(jobs=1, figures=False), tmp_path, progress=False)
    assert untimed(serial["runs"]) == untimed(res["runs"])
    a = json.loads((first[0] / "results.json").read_text())
    b = json.loads((tmp_path / "results.json").read_text())
    assert untimed(a["runs"]) == untimed(b["runs"])


def test_lock_refuses_a_live_owner_and_takes_over_a_dead_one(tmp_path: Path) -> None:
    cfg = tiny(benchmarks=("pitch",), methods=("d-reward",), seeds=1, figures=False)
    lock = tmp_path / LOCK_FILE
    owner = {"pid": os.getppid(), "command": "spt-dgpq reproduce"}  # live, and not us
    lock.write_text(json.dumps(owner))
    with pytest.raises(ConfigError, match=r"^--out: another `spt-dgpq reproduce`"):
        run_reproduction(cfg, tmp_path, progress=False)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(json.dumps({"pid": dead.pid, "command": "spt-dgpq reproduce"}))
    res = run_reproduction(cfg, tmp_path, progress=False)
    assert res["trained"] == ["AircraftPitch-v0/d-reward/seed0"]
    assert not lock.exists()


def test_run_one_in_process(tmp_path: Path) -> None:
    cfg = tiny(benchmarks=("pitch",), methods=("spt-dgpq",), seeds=1, curve_points=0)
    (spec,) = make_run_specs(cfg, tmp_path, ("spt-dgpq",))
    assert spec.curve_every == 0
    metrics = run_one(spec)
    d = Path(spec.run_dir)
    assert RUN_FILES - {"curve.csv"} <= {p.name for p in d.iterdir()}  # no curve asked for
    assert metrics["curve"] == [] and metrics["method"] == "spt-dgpq"
    from spt_dgpq.learner.dgpq.agent import SPTDGPQ

    agent = SPTDGPQ.load(d / "model.zip")
    assert agent.num_timesteps == 120


def test_spt_cpace_is_the_first_row(tmp_path: Path) -> None:
    """``spt-cpace`` trains SPTCPace with library defaults on the SPT reward, listed first."""
    cfg = tiny(benchmarks=("pitch",), methods=("spt-dgpq", "spt-cpace"), seeds=1, steps=200)
    specs = make_run_specs(cfg, tmp_path, ("spt-cpace",))
    (spec,) = specs
    exp = spec.experiment()
    assert (exp.algo, exp.reward) == ("spt-cpace", "spt")
    assert spec.learner_config == json.loads(json.dumps(asdict(CPaceConfig())))
    metrics = run_one(spec)
    assert metrics["method"] == "spt-cpace"
    from spt_dgpq.learner.cpace.agent import SPTCPace

    assert SPTCPace.load(Path(spec.run_dir) / "model.zip").num_timesteps == 200
    result = run_reproduction(cfg, tmp_path / "table", progress=False)
    table = (tmp_path / "table" / "table2.md").read_text(encoding="utf-8")
    rows = [line.split(" |")[0] for line in table.splitlines() if line.startswith("| ")]
    assert rows.index("| SPT-CPACE (default)") < rows.index("| SPT-DGPQ")
    assert "SPT-CPACE (default): the library's default learner" in table
    assert {r["method"] for r in result["runs"]} == {"spt-dgpq", "spt-cpace"}
    assert result["methods"] == ["spt-cpace", "spt-dgpq"]

    # The bold best-of-our-rows marks include the default learner's row: in every column
    # where the two rows differ, the better value is bold, whichever row it is in.
    def cells(label: str) -> list[str]:
        line = next(ln for ln in table.splitlines() if ln.startswith(f"| {label} |"))
        return [c.strip() for c in line.strip("|").split("|")[1:]]

    cpace, dgpq = cells("SPT-CPACE (default)"), cells("SPT-DGPQ")
    higher = (True, False, False, False)  # success, collision, time, train s
    for a, b, up in zip(cpace, dgpq, higher, strict=True):
        va, vb = (float(c.strip("*").split(" ")[0]) for c in (a, b))
        if va != vb:
            assert a.startswith("**") == ((va > vb) == up)
            assert b.startswith("**") == ((vb > va) == up)


def test_rollout_trajectories_run_past_the_first_reach() -> None:
    import gymnasium as gym

    from spt_dgpq.cli import UniformRandomPolicy

    env = gym.make(PITCH)
    inner = env.unwrapped
    starts = np.array([[0.55, 0.0, 0.0], [-0.9, 0.0, 0.0]])
    trajs = rollout_trajectories(UniformRandomPolicy(3, seed=0), env, starts)
    assert inner.terminate_on_target  # type: ignore[attr-defined]
    for t, x0 in zip(trajs, starts, strict=True):
        assert t["start"] == x0.tolist()
        assert len(t["states"]) == len(t["d_target"])
        if t["end"] == "horizon":
            assert len(t["states"]) == 31


# ----------------------------------------------------------------------------- CLI


def _cli(*args: str) -> Result:
    return CliRunner().invoke(main, ["reproduce", *args])


def test_cli_quick_smoke(tmp_path: Path) -> None:
    out = tmp_path / "q"
    result = _cli(
        "--quick",
        "--seeds",
        "1",
        "--steps",
        "300",
        "--episodes",
        "10",
        "--benchmarks",
        "pitch,pendulum",
        "--methods",
        "spt-dgpq,phi-reward,d-reward",
        "--out",
        str(out),
    )
    assert result.exit_code == 0, (result.output, result.exception)
    assert "| SPT-DGPQ |" in result.stdout and "Aircraft Pitch" in result.stdout
    assert "6 run(s) trained" in result.stdout
    # not a terminal: one log line per finished run instead of a bar
    assert "[6/6] " in result.stderr and "trained in" in result.stderr
    for name in ("table2.md", "table2.csv", "results.json", "config.json"):
        assert (out / name).is_file()
    figs = {p.suffix for p in (out / "figures").iterdir()}
    assert figs == {".png"}  # --quick: PNG only


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--benchmarks", "moon"], "benchmarks: unknown benchmark 'moon'"),
        (["--methods", "spt-dgpq,ppo"], "methods: unknown method 'ppo'"),
        (["--jobs", "0"], "--jobs"),
    ],
)
def test_cli_user_errors(tmp_path: Path, args: list[str], needle: str) -> None:
    result = _cli("--out", str(tmp_path / "x"), *args)
    assert result.exit_code == 2, result.output
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("error: ") and needle in line
    assert "Traceback" not in result.output


def test_cli_dqn_without_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import spt_dgpq.studies.reproduce.config as peers  # where the runner looks it up

    monkeypatch.setattr(peers, "peers_available", lambda: False)
    result = _cli("--methods", "dqn", "--out", str(tmp_path / "x"))
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines()[-1] == (
        "error: dqn: needs stable-baselines3 and torch; pip install 'spt-dgpq[peers]'"
    )


def test_trajectory_figures_show_the_default_learner_first_then_spt_dgpq(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from spt_dgpq.analysis import plots, taskplots

    saved: dict[str, Any] = {}  # file stem -> figure, read back before it is saved
    for module in (plots, taskplots):
        real = module.save_figure

        def spy(fig: Any, stem: Any, *formats: Any, real: Any = real) -> list[Path]:
            saved[Path(stem).name] = fig
            return real(fig, stem, *formats)

        monkeypatch.setattr(module, "save_figure", spy)
    # listed SPT-DGPQ first: the figures still put the default learner first
    cfg = tiny(benchmarks=("pitch",), methods=("spt-dgpq", "spt-cpace"), seeds=1, jobs=1)
    run_reproduction(cfg, tmp_path / "out", progress=False)
    state = saved["state_space_AircraftPitch-v0"]
    titles = [ax.get_title() for ax in state.axes if ax.get_title()]
    assert len(titles) == 2, titles  # one row per method, titled on its first panel
    assert titles[0].startswith("SPT-CPACE (default): ") and titles[1].startswith("SPT-DGPQ: ")
    assert state.get_suptitle().startswith("Aircraft Pitch (seed 0)\n")
    assert state.axes[0].get_xlabel() == "angle of attack α [rad]"
    assert len(state.axes) == 2 * 3  # every pair of the 3 coordinates
    traj = saved["trajectories_AircraftPitch-v0"]
    assert traj.axes[0].get_title().startswith("SPT-CPACE (default): distance to target")
    assert traj.axes[4].get_title().startswith("SPT-DGPQ: distance to target")
    assert traj.axes[1].get_ylabel() == "angle of attack α [rad]"
    head = traj.get_suptitle()
    assert head.index("SPT-CPACE (default) ") < head.index("SPT-DGPQ ")
