"""The case study (:mod:`spt_dgpq.studies.casestudy`, paper VI-F) and ``spt-dgpq case-study``.

Budgets are tiny (a few hundred training steps, a handful of starts): these pin the protocol
(held-out starts, statuses, gaps, counts, the Clopper-Pearson interval, files, determinism),
not learning quality.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from dataclasses import FrozenInstanceError, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner, Result
from matplotlib.figure import Figure
from scipy.stats import binomtest

import spt_dgpq.studies.casestudy as casestudy
from spt_dgpq import SPTDGPQ, ConfigError, ReachAvoidEnv, evaluate
from spt_dgpq.cli import main
from spt_dgpq.oracle import OracleResult, min_reach_times
from spt_dgpq.studies.casestudy import (
    SETTINGS,
    CaseStudyConfig,
    clopper_pearson,
    run_case_study,
    summary_markdown,
)

NAME = "case-study"
STATUSES = {"compared", "learner_failed", "optimal_infeasible", "optimal_undecided"}
COLUMNS = [
    "start",
    "x0",
    "optimal",
    "optimal_proved",
    "learned",
    "learner_outcome",
    "status",
    "gap",
]
#: The case study's own files; the rest of the folder is the run directory of
#: :func:`spt_dgpq.pipeline.experiment.run_experiment` (RUN_FILES).
RUN_FILES = {
    ".spt-dgpq-run",
    "config.json",
    "versions.json",
    "progress.csv",
    "train_stats.json",
    "episodes.csv",
    "metrics.json",
}
SETTING_FILES = RUN_FILES | {
    "gaps.csv",
    "summary.json",
    "model.zip",
    "fig3_gaps.png",
    "fig3_gaps.svg",
    "fig2_trajectories.png",
    "fig2_trajectories.svg",
}
TIME_KEYS = {"train_s", "oracle_s"}
STEPS, STARTS = 500, 20
#: eps = 0 makes eps_rec ~1.08 steps, below the 2-step mark, so the two fractions differ.
EPSILON = 0.0


def tiny(**kw: Any) -> CaseStudyConfig:
    """A fast config on the ``case-study`` setting."""
    base: dict[str, Any] = {"settings": (NAME,), "steps": 300, "starts": 5, "jobs": 1}
    base.update(kw)
    return CaseStudyConfig(**base)


def read_rows(setting_dir: Path) -> list[dict[str, str]]:
    """The rows of ``gaps.csv``, as strings."""
    with (setting_dir / "gaps.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def read_json(path: Path) -> Any:
    """Parse a JSON file."""
    return json.loads(path.read_text())


def compared_gaps(rows: list[dict[str, str]]) -> list[int]:
    """The gaps of the compared rows."""
    return [int(r["gap"]) for r in rows if r["status"] == "compared"]


def without_times(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary without its timing fields."""
    return {k: v for k, v in summary.items() if k not in TIME_KEYS}


def make_eval_env(cfg: CaseStudyConfig, name: str = NAME) -> gym.Env[Any, Any]:
    """The env the case study evaluates on."""
    env_id, kwargs = SETTINGS[name]
    return gym.make(env_id, **dict(kwargs, reward_kwargs={"r_max_rule": cfg.r_max_rule}))


def sampled_starts(cfg: CaseStudyConfig, name: str = NAME) -> np.ndarray:
    """The held-out starts the case study should use (``seed + 1_000_000``)."""
    inner = make_eval_env(cfg, name).unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    return inner.task.sample_initial(np.random.default_rng(cfg.seed + 1_000_000), cfg.starts)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[CaseStudyConfig, Path, dict[str, Any]]:
    """One tiny run shared by the read-only tests: ``(config, out_dir, returned payload)``."""
    cfg = tiny(steps=STEPS, starts=STARTS, epsilon=EPSILON)
    out = tmp_path_factory.mktemp("study")
    return cfg, out, run_case_study(cfg, out)


@pytest.fixture
def fast_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """Skip figure rendering (most of a tiny run's time): savefig writes a stub file."""

    def savefig(self: Figure, fname: Any, *args: Any, **kwargs: Any) -> None:
        fname.write(b"stub")  # save_figure renders into memory, then writes atomically

    monkeypatch.setattr(Figure, "savefig", savefig)


# ----------------------------------------------------------------------------- Clopper-Pearson


def test_clopper_pearson_n_zero() -> None:
    """No trials: the whole unit interval."""
    assert clopper_pearson(0, 0) == (0.0, 1.0)
    assert clopper_pearson(0, -3, confidence=0.5) == (0.0, 1.0)


def test_clopper_pearson_k_zero_and_k_n_closed_form() -> None:
    """``k = 0`` and ``k = n`` have the closed forms ``1 - (a/2)^(1/n)`` and ``(a/2)^(1/n)``."""
    n = 10
    lo, hi = clopper_pearson(0, n)
    assert lo == 0.0
    assert hi == pytest.approx(1.0 - 0.025 ** (1 / n), rel=1e-12)
    assert hi == pytest.approx(0.30849710781876083, rel=1e-9)
    lo, hi = clopper_pearson(n, n)
    assert hi == 1.0
    assert lo == pytest.approx(0.025 ** (1 / n), rel=1e-12)
    assert clopper_pearson(5, 5)[0] == pytest.approx(0.025**0.2, rel=1e-12)
    assert clopper_pearson(1, 1, confidence=0.9) == pytest.approx((0.05, 1.0), rel=1e-12)


def test_clopper_pearson_textbook_value() -> None:
    """3 successes in 10 trials: the textbook exact interval (0.0667, 0.6525)."""
    lo, hi = clopper_pearson(3, 10)
    assert lo == pytest.approx(0.06673951117773447, abs=1e-9)
    assert hi == pytest.approx(0.6524528500599973, abs=1e-9)


@pytest.mark.parametrize(
    ("k", "n", "confidence"),
    [(3, 10, 0.95), (1, 7, 0.95), (6, 7, 0.95), (17, 40, 0.95), (250, 500, 0.9), (2, 9, 0.99)],
)
def test_clopper_pearson_matches_scipy(k: int, n: int, confidence: float) -> None:
    """Agrees with ``scipy.stats.binomtest(k, n).proportion_ci(method='exact')``."""
    ref = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    lo, hi = clopper_pearson(k, n, confidence)
    assert isinstance(lo, float) and isinstance(hi, float)
    assert lo == pytest.approx(ref.low, rel=1e-9, abs=1e-12)
    assert hi == pytest.approx(ref.high, rel=1e-9, abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_clopper_pearson_wider_at_higher_confidence() -> None:
    """A higher confidence level gives a wider interval."""
    lo90, hi90 = clopper_pearson(4, 12, 0.90)
    lo99, hi99 = clopper_pearson(4, 12, 0.99)
    assert lo99 < lo90 < 4 / 12 < hi90 < hi99


# ----------------------------------------------------------------------------- config


def test_config_defaults_and_settings_table() -> None:
    """The defaults and the three settings (the case-study motor has 4 actions and T = 30)."""
    cfg = CaseStudyConfig()
    assert cfg.settings == ("case-study", "dc-motor", "aircraft-pitch")
    assert (cfg.steps, cfg.starts, cfg.seed, cfg.jobs) == (40_000, 500, 0, 1)
    assert (cfg.epsilon, cfg.delta, cfg.r_max_rule) == (0.05, 0.05, "lemma1")
    assert list(SETTINGS) == ["case-study", "dc-motor", "aircraft-pitch"]
    assert SETTINGS["case-study"] == (
        "spt_dgpq/DCMotor-v0",
        {"actions": (-2.0, -1.0, 1.0, 2.0), "horizon": 30},
    )
    assert SETTINGS["dc-motor"] == ("spt_dgpq/DCMotor-v0", {})
    assert SETTINGS["aircraft-pitch"] == ("spt_dgpq/AircraftPitch-v0", {})
    assert set(casestudy.__all__) == {
        "SETTINGS",
        "CaseStudyConfig",
        "clopper_pearson",
        "run_case_study",
        "summary_markdown",
    }


def test_config_is_frozen() -> None:
    """The config cannot be changed after validation."""
    cfg = tiny()
    with pytest.raises(FrozenInstanceError):
        cfg.steps = 5  # type: ignore[misc]


@pytest.mark.parametrize(
    "kw",
    [
        {"steps": 0},
        {"epsilon": 0.0},
        {"r_max_rule": "eq8"},
        {"delta": 0.999},
        {"settings": ("aircraft-pitch", "case-study")},
        {"jobs": 3, "starts": 1},
    ],
)
def test_config_accepts(kw: dict[str, Any]) -> None:
    """Boundary values that are valid (``steps = 0`` is allowed: an untrained policy)."""
    cfg = tiny(**kw)
    for k, v in kw.items():
        assert getattr(cfg, k) == v


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"settings": ("moon",)}, "settings"),
        ({"settings": ("case-study", "moon")}, "settings"),
        ({"settings": ()}, "settings"),
        ({"steps": -1}, "steps"),
        ({"steps": 1.5}, "steps"),
        ({"steps": True}, "steps"),
        ({"starts": 0}, "starts"),
        ({"starts": False}, "starts"),
        ({"starts": "5"}, "starts"),
        ({"jobs": 0}, "jobs"),
        ({"jobs": 2.0}, "jobs"),
        ({"epsilon": -0.01}, "epsilon"),
        ({"epsilon": math.nan}, "epsilon"),
        ({"epsilon": math.inf}, "epsilon"),
        ({"delta": 0.0}, "delta"),
        ({"delta": 1.0}, "delta"),
        ({"delta": math.nan}, "delta"),
        ({"r_max_rule": "paper"}, "r_max_rule"),
    ],
)
def test_config_rejects(kw: dict[str, Any], field: str) -> None:
    """Bad values raise :class:`ConfigError` naming the field first."""
    with pytest.raises(ConfigError) as info:
        tiny(**kw)
    msg = str(info.value)
    assert msg.startswith(f"{field}: "), msg
    assert "\n" not in msg


def test_config_unknown_setting_lists_choices() -> None:
    """The unknown name and the valid names are in the message."""
    with pytest.raises(ConfigError, match=r"unknown setting 'moon'.*case-study.*aircraft-pitch"):
        tiny(settings=("moon",))


@pytest.mark.parametrize("kw", [{"epsilon": "0.1"}, {"delta": "x"}])
def test_config_rejects_non_numeric_floats(kw: dict[str, Any]) -> None:
    """Non-numeric epsilon / delta should be a ConfigError naming the field."""
    with pytest.raises(ConfigError, match=f"^{next(iter(kw))}: "):
        tiny(**kw)


def test_config_rejects_negative_seed() -> None:
    """A negative seed should be rejected up front."""
    with pytest.raises(ConfigError, match=r"^seed: "):
        tiny(seed=-1)


# ----------------------------------------------------------------------------- one run


def test_run_writes_files(study: tuple[CaseStudyConfig, Path, dict[str, Any]]) -> None:
    """Top-level results.json / summary.md plus one folder per setting with all its files."""
    _cfg, out, _payload = study
    assert {p.name for p in out.iterdir()} == {".spt-dgpq-run", "results.json", "summary.md", NAME}
    d = out / NAME
    assert {p.name for p in d.iterdir()} == SETTING_FILES  # no temporary files left over
    for stem in ("fig3_gaps", "fig2_trajectories"):
        assert (d / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "<svg" in (d / f"{stem}.svg").read_text()
    assert (d / "model.zip").read_bytes()[:2] == b"PK"


def test_run_payload_and_results_json(study: tuple[CaseStudyConfig, Path, dict[str, Any]]) -> None:
    """The return value is results.json; summary.json and summary.md agree with it."""
    cfg, out, payload = study
    assert set(payload) == {"config", "settings"}
    assert payload["config"] == {
        "settings": [NAME],
        "steps": STEPS,
        "starts": STARTS,
        "seed": 0,
        "epsilon": EPSILON,
        "delta": 0.05,
        "r_max_rule": "lemma1",
        "jobs": 1,
    }
    assert cfg.settings == (NAME,)  # the config itself is untouched
    assert read_json(out / "results.json") == json.loads(json.dumps(payload))
    assert list(payload["settings"]) == [NAME]
    summary = payload["settings"][NAME]
    assert read_json(out / NAME / "summary.json") == json.loads(json.dumps(summary))
    assert (out / "summary.md").read_text() == summary_markdown(payload["settings"])


def test_summary_static_fields(study: tuple[CaseStudyConfig, Path, dict[str, Any]]) -> None:
    """Setting, env, horizon, reward scale and the eps_rec bound are reported."""
    _cfg, _out, payload = study
    s = payload["settings"][NAME]
    assert s["setting"] == NAME and s["env_id"] == "spt_dgpq/DCMotor-v0"
    assert s["env_kwargs"] == {"actions": [-2.0, -1.0, 1.0, 2.0], "horizon": 30}
    assert s["horizon"] == 30 and s["starts"] == STARTS
    assert s["r_max_rule"] == "lemma1" and s["epsilon"] == EPSILON
    assert s["r_max"] > 0 and s["d_max"] > 0 and 0 < s["gamma"] < 1
    # with the Lemma 1 r_max the bound is finite (not vacuous)
    assert s["eps_rec_vacuous"] is False and s["eps_rec_reason"] == ""
    assert isinstance(s["eps_rec"], float) and math.isfinite(s["eps_rec"]) and s["eps_rec"] > 0
    assert s["one_minus_delta"] == pytest.approx(0.95)
    assert s["train_s"] >= 0 and s["oracle_s"] >= 0


def test_gaps_csv_rows(study: tuple[CaseStudyConfig, Path, dict[str, Any]]) -> None:
    """Columns, one row per start, statuses and gap == learned - optimal for compared rows."""
    _cfg, out, _payload = study
    text = (out / NAME / "gaps.csv").read_text()
    assert text.splitlines()[0] == ",".join(COLUMNS) and text.endswith("\n")
    rows = read_rows(out / NAME)
    assert len(rows) == STARTS
    assert [int(r["start"]) for r in rows] == list(range(STARTS))
    for r in rows:
        assert list(r) == COLUMNS
        status = r["status"]
        assert status in STATUSES
        assert r["optimal_proved"] in ("True", "False")
        assert r["learner_outcome"] in (
            "success",
            "collision",
            "timeout",
            "non_finite",
            "out_of_bounds",
        )
        # learned is the reach time of a successful rollout, else empty
        assert (r["learned"] != "") == (r["learner_outcome"] == "success")
        if status == "compared":
            assert r["optimal"] != "" and r["learned"] != ""
            assert int(r["gap"]) == int(r["learned"]) - int(r["optimal"])
            assert 1 <= int(r["learned"]) <= 30
            if r["optimal_proved"] == "True":  # nothing beats a proven optimum
                assert int(r["gap"]) >= 0
        else:
            assert r["gap"] == ""
        if status == "learner_failed":
            assert r["optimal"] != "" and r["learner_outcome"] != "success"
        if status == "optimal_infeasible":
            assert r["optimal"] == "" and r["optimal_proved"] == "True"
            # the policy cannot reach where no admissible sequence does
            assert r["learner_outcome"] != "success"
        if status == "optimal_undecided":
            assert r["optimal"] == "" and r["optimal_proved"] == "False"
        if r["optimal"] != "":
            assert 0 <= int(r["optimal"]) <= 30


def test_summary_counts_agree_with_csv(
    study: tuple[CaseStudyConfig, Path, dict[str, Any]],
) -> None:
    """The four status counts add up to ``starts`` and match gaps.csv."""
    _cfg, out, payload = study
    s = payload["settings"][NAME]
    rows = read_rows(out / NAME)
    counts = {k: sum(r["status"] == k for r in rows) for k in STATUSES}
    for k in STATUSES:
        assert s[k] == counts[k], k
    assert sum(s[k] for k in STATUSES) == s["starts"] == STARTS
    assert s["optimal_unproved"] == sum(r["optimal_proved"] == "False" for r in rows)
    # the paper's T = 30 motor has many starts from which the target is unreachable: they are
    # counted apart from the learner's failures, and this budget gives some of each kind
    assert s["optimal_infeasible"] > 0
    assert s["compared"] > 0
    assert s["optimal_infeasible"] + s["learner_failed"] + s["compared"] == STARTS


def test_summary_gap_statistics(study: tuple[CaseStudyConfig, Path, dict[str, Any]]) -> None:
    """Gap mean / min / max / histogram, eps_rec fraction and its CI agree with gaps.csv."""
    cfg, out, payload = study
    s = payload["settings"][NAME]
    rows = read_rows(out / NAME)
    gaps = compared_gaps(rows)
    n = len(gaps)
    assert n == s["compared"] > 0
    # the budget gives a gap above eps_rec but within 2 steps (else the checks below are weak)
    assert any(s["eps_rec"] < g <= 2 for g in gaps), (gaps, s["eps_rec"])
    assert s["gap_mean"] == pytest.approx(sum(gaps) / n)
    assert s["gap_min"] == min(gaps) and s["gap_max"] == max(gaps)
    assert s["gap_histogram"] == {str(g): gaps.count(g) for g in sorted(set(gaps))}
    within = sum(g <= s["eps_rec"] for g in gaps)
    assert s["fraction_within_eps_rec"] == pytest.approx(within / n)
    assert s["fraction_within_2_steps"] == pytest.approx(sum(g <= 2 for g in gaps) / n)
    lo, hi = s["fraction_within_eps_rec_ci95"]
    assert (lo, hi) == pytest.approx(clopper_pearson(within, n))
    assert 0.0 <= lo <= s["fraction_within_eps_rec"] <= hi <= 1.0
    assert s["consistent_with_1_minus_delta"] is (hi >= 1.0 - cfg.delta)
    optimal = [int(r["optimal"]) for r in rows if r["optimal"] != ""]
    assert s["optimal_mean"] == pytest.approx(sum(optimal) / len(optimal))


def test_run_uses_held_out_starts_and_exact_oracle(
    study: tuple[CaseStudyConfig, Path, dict[str, Any]],
) -> None:
    """x0 are the ``seed + 1_000_000`` starts; optimal is the oracle's answer for each."""
    cfg, out, _payload = study
    rows = read_rows(out / NAME)
    starts = sampled_starts(cfg)
    x0 = np.array([[float(v) for v in r["x0"].split(" ")] for r in rows])
    np.testing.assert_array_equal(x0, starts)  # repr round-trips exactly
    inner = make_eval_env(cfg).unwrapped
    opt = min_reach_times(inner, starts[:6])
    for r, o in zip(rows[:6], opt, strict=True):
        assert r["optimal"] == ("" if o.steps is None else str(o.steps))
        assert r["optimal_proved"] == str(o.proved)


def test_saved_model_reproduces_learned_times(
    study: tuple[CaseStudyConfig, Path, dict[str, Any]],
) -> None:
    """model.zip is the evaluated policy: its greedy rollouts give the learned column."""
    cfg, out, _payload = study
    rows = read_rows(out / NAME)
    env = make_eval_env(cfg)
    agent = SPTDGPQ.load(out / NAME / "model.zip", env=make_eval_env(cfg))
    ev = evaluate(agent, env, starts=sampled_starts(cfg), stability=False)
    for r, rec in zip(rows, ev.records, strict=True):
        assert r["learner_outcome"] == rec.outcome
        assert r["learned"] == ("" if rec.reach_time is None else str(rec.reach_time))


def test_run_is_deterministic(
    study: tuple[CaseStudyConfig, Path, dict[str, Any]], fast_figures: None, tmp_path: Path
) -> None:
    """The same config gives the same gaps.csv, summaries and summary.md (timings aside)."""
    cfg, out, payload = study
    again = run_case_study(cfg, tmp_path)
    assert (tmp_path / NAME / "gaps.csv").read_bytes() == (out / NAME / "gaps.csv").read_bytes()
    assert without_times(read_json(tmp_path / NAME / "summary.json")) == without_times(
        read_json(out / NAME / "summary.json")
    )
    assert without_times(again["settings"][NAME]) == without_times(payload["settings"][NAME])
    assert again["config"] == payload["config"]
    assert (tmp_path / "summary.md").read_text() == (out / "summary.md").read_text()


# ----------------------------------------------------------------------------- constructed cases


def _fake_oracle(
    pattern: Callable[[int, np.ndarray], tuple[int | None, bool]],
) -> Callable[..., list[OracleResult]]:
    """An oracle replacement whose ``(steps, proved)`` per start comes from ``pattern``."""

    def fake(env: Any, starts: Any, horizon: int | None = None, jobs: int = 1) -> list[Any]:
        arr = np.asarray(starts, dtype=np.float64)
        out = []
        for i, x0 in enumerate(arr):
            steps, proved = pattern(i, x0)
            out.append(
                OracleResult(
                    steps=steps,
                    actions=(0,) * (steps or 0),
                    states=np.repeat(x0[None], (steps or 0) + 1, axis=0),
                    proved=proved,
                    nodes_expanded=1,
                    method="fake",
                    lower_bound=31 if steps is None else steps,
                )
            )
        return out

    return fake


def test_status_precedence_with_constructed_oracle(
    monkeypatch: pytest.MonkeyPatch, fast_figures: None, tmp_path: Path
) -> None:
    """Undecided and infeasible optima are counted apart from learner failures / compared."""
    # 0: budget hit, nothing found; 1: proved infeasible; 2: t* = 1 proved; 3: t* = 1 unproved
    kinds: list[tuple[int | None, bool]] = [(None, False), (None, True), (1, True), (1, False)]
    monkeypatch.setattr(casestudy, "min_reach_times", _fake_oracle(lambda i, _x: kinds[i % 4]))
    n = 12
    res = run_case_study(tiny(starts=n), tmp_path)
    s = res["settings"][NAME]
    rows = read_rows(tmp_path / NAME)
    assert len(rows) == n
    for i, r in enumerate(rows):
        k = i % 4
        if k == 0:
            assert r["status"] == "optimal_undecided" and r["optimal"] == ""
        elif k == 1:
            assert r["status"] == "optimal_infeasible" and r["optimal"] == ""
        else:
            assert r["optimal"] == "1"
            assert r["optimal_proved"] == str(k == 2)
            expected = "compared" if r["learner_outcome"] == "success" else "learner_failed"
            assert r["status"] == expected
        if r["status"] != "compared":
            assert r["gap"] == ""
        else:
            assert int(r["gap"]) == int(r["learned"]) - 1
        if k in (0, 1) and r["learner_outcome"] == "success":
            assert r["learned"] != ""  # learned time kept, but not compared
    assert s["optimal_undecided"] == 3
    assert s["optimal_infeasible"] == 3
    assert s["optimal_unproved"] == 6  # undecided + feasible-but-unproved
    assert s["learner_failed"] + s["compared"] == 6
    assert sum(s[k] for k in STATUSES) == n
    assert s["optimal_mean"] == 1.0
    assert s["compared"] == len(compared_gaps(rows))


def test_no_compared_starts(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """All optima infeasible: empty gap statistics, the (0, 1) interval, figures still drawn."""
    monkeypatch.setattr(casestudy, "min_reach_times", _fake_oracle(lambda _i, _x: (None, True)))
    res = run_case_study(tiny(starts=4), tmp_path)
    s = res["settings"][NAME]
    assert s["optimal_infeasible"] == 4
    assert s["compared"] == s["learner_failed"] == s["optimal_undecided"] == 0
    assert s["optimal_unproved"] == 0
    for key in (
        "gap_mean",
        "gap_min",
        "gap_max",
        "fraction_within_eps_rec",
        "fraction_within_2_steps",
        "consistent_with_1_minus_delta",
        "optimal_mean",
    ):
        assert s[key] is None, key
    assert s["gap_histogram"] == {}
    assert s["fraction_within_eps_rec_ci95"] == [0.0, 1.0]
    assert {p.name for p in (tmp_path / NAME).iterdir()} == SETTING_FILES
    assert all(r["gap"] == "" for r in read_rows(tmp_path / NAME))
    row = summary_markdown(res["settings"]).splitlines()[2]
    assert row.startswith(f"| {NAME} | 30 | 4 | 4 | 0 | 0 | - | - | -..- |")
    assert "| - (0.000, 1.000) | - | 0.95 |" in row


def test_eq8_rule_gives_vacuous_bound(fast_figures: None, tmp_path: Path) -> None:
    """With Eq. 8's r_max, eps_rec is infinite ("inf" in JSON) and explained."""
    res = run_case_study(tiny(r_max_rule="eq8", starts=8), tmp_path)
    s = res["settings"][NAME]
    assert s["r_max_rule"] == "eq8"
    assert s["eps_rec"] == "inf" and s["eps_rec_vacuous"] is True
    assert "Eq. 12" in s["eps_rec_reason"] and "\n" not in s["eps_rec_reason"]
    assert read_json(tmp_path / NAME / "summary.json")["eps_rec"] == "inf"
    # every gap is within an infinite bound
    if s["compared"]:
        assert s["fraction_within_eps_rec"] == 1.0
        assert s["consistent_with_1_minus_delta"] is True
    assert "| inf |" in (tmp_path / "summary.md").read_text()


# ----------------------------------------------------------------------------- markdown


def _summary(**kw: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "horizon": 30,
        "starts": 40,
        "optimal_infeasible": 7,
        "optimal_undecided": 0,
        "learner_failed": 3,
        "compared": 30,
        "optimal_mean": 8.25,
        "gap_mean": 1.5,
        "gap_min": 0.0,
        "gap_max": 4.0,
        "eps_rec": 6.5970526,
        "fraction_within_eps_rec": 0.9,
        "fraction_within_eps_rec_ci95": [0.73471, 0.97888],
        "fraction_within_2_steps": 0.8,
        "one_minus_delta": 0.95,
    }
    base.update(kw)
    return base


def test_summary_markdown_table() -> None:
    """A header, a separator and one row per setting with the key numbers."""
    md = summary_markdown(
        {
            "case-study": _summary(),
            "dc-motor": _summary(
                horizon=100,
                starts=5,
                optimal_infeasible=0,
                learner_failed=5,
                compared=0,
                gap_mean=None,
                gap_min=None,
                gap_max=None,
                eps_rec="inf",
                fraction_within_eps_rec=None,
                fraction_within_eps_rec_ci95=[0.0, 1.0],
                fraction_within_2_steps=None,
                one_minus_delta=0.9,
            ),
        }
    )
    assert md.endswith("\n")
    lines = md.splitlines()
    assert len(lines) == 4
    assert lines[0].startswith("| setting | T | starts | infeasible (opt) | learner failed |")
    assert lines[0].count("|") == lines[1].count("|") == lines[2].count("|") == 14
    assert lines[1] == "|" + "---|" * 13
    assert lines[2] == (
        "| case-study | 30 | 40 | 7 | 3 | 30 | 8.25 | 1.50 | 0..4 | 6.597 | "
        "0.900 (0.735, 0.979) | 0.800 | 0.95 |"
    )
    assert lines[3] == (
        "| dc-motor | 100 | 5 | 0 | 5 | 0 | 8.25 | - | -..- | inf | - (0.000, 1.000) | - | 0.90 |"
    )


def test_summary_markdown_of_run(study: tuple[CaseStudyConfig, Path, dict[str, Any]]) -> None:
    """The real run's row carries its counts and eps_rec."""
    _cfg, _out, payload = study
    s = payload["settings"][NAME]
    lines = summary_markdown(payload["settings"]).splitlines()
    assert len(lines) == 3
    assert lines[2].startswith(
        f"| {NAME} | 30 | {STARTS} | {s['optimal_infeasible']} | {s['learner_failed']} | "
        f"{s['compared']} | {s['optimal_mean']:.2f} | {s['gap_mean']:.2f} | "
        f"{s['gap_min']:.0f}..{s['gap_max']:.0f} | {s['eps_rec']:.3f} |"
    )


def test_summary_markdown_empty() -> None:
    """No settings: just the header."""
    assert len(summary_markdown({}).splitlines()) == 2


# ----------------------------------------------------------------------------- CLI


def _cli(*args: str) -> Result:
    return CliRunner().invoke(main, ["case-study", *args])


def test_cli_smoke(tmp_path: Path) -> None:
    """A tiny run exits 0, prints the table, writes the files and passes its options on."""
    out = tmp_path / "cs"
    result = _cli(
        "--out",
        str(out),
        "--settings",
        f" {NAME} ,",
        "--steps",
        "300",
        "--starts",
        "5",
        "--seed",
        "3",
        "--epsilon",
        "0.1",
        "--delta",
        "0.2",
    )
    assert result.exit_code == 0, (result.output, result.exception)
    lines = result.stdout.splitlines()
    assert lines[0].startswith("| setting | T | starts |")
    assert lines[2].startswith(f"| {NAME} | 30 | 5 | ")
    assert lines[-1] == f"wrote {out}"
    assert {p.name for p in out.iterdir()} == {".spt-dgpq-run", "results.json", "summary.md", NAME}
    assert {p.name for p in (out / NAME).iterdir()} == SETTING_FILES
    assert len(read_rows(out / NAME)) == 5
    cfg = read_json(out / "results.json")["config"]
    assert cfg == {
        "settings": [NAME],
        "steps": 300,
        "starts": 5,
        "seed": 3,
        "epsilon": 0.1,
        "delta": 0.2,
        "r_max_rule": "lemma1",
        "jobs": 1,
    }
    x0 = [[float(v) for v in r["x0"].split(" ")] for r in read_rows(out / NAME)]
    np.testing.assert_array_equal(x0, sampled_starts(tiny(seed=3)))
    assert (out / "summary.md").read_text() == "\n".join(lines[:-1]) + "\n"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--settings", "moon"], "settings: unknown setting 'moon'"),
        (["--settings", "case-study,moon"], "settings: unknown setting 'moon'"),
        (["--settings", ","], "settings: give at least one setting"),
        (["--starts", "0"], "starts: must be an integer >= 1"),
        (["--jobs", "0"], "jobs: must be an integer >= 1"),
        (["--steps", "-1"], "steps:"),
        (["--delta", "1.5"], "delta: must be in (0, 1)"),
        (["--epsilon", "-1"], "epsilon: must be >= 0"),
        (["--r-max-rule", "paper"], "--r-max-rule"),
    ],
)
def test_cli_user_errors(tmp_path: Path, args: list[str], needle: str) -> None:
    """User errors: exit code 2, one ``error:`` line, no traceback, nothing written."""
    out = tmp_path / "x"
    result = _cli("--out", str(out), "--steps", "300", "--starts", "5", *args)
    assert result.exit_code == 2, (result.output, result.exception)
    err = result.stderr.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("error: ") and needle in err[0]
    assert "Traceback" not in result.output
    assert not out.exists()


def test_cli_negative_seed_is_a_user_error(tmp_path: Path) -> None:
    """A negative seed should be a one-line user error."""
    result = _cli(
        "--out", str(tmp_path / "x"), "--settings", NAME, "--steps", "300", "--seed", "-1"
    )
    assert result.exit_code == 2, (result.output, result.exception)
    assert result.stderr.startswith("error: ") and "seed" in result.stderr


def test_replace_revalidates() -> None:
    """``dataclasses.replace`` goes through validation again."""
    with pytest.raises(ConfigError, match=r"^starts: "):
        replace(tiny(), starts=0)
