"""Tests for :mod:`spt_dgpq.studies.certify`: the bounds, the plan, what counts, every run.

The bounds are pinned to ``scipy.stats.beta`` quantiles and the textbook zero-failure case;
coverage is checked exactly (binomial sums) and by simulation of a controller whose success
rate is known by construction; the counting rules (infeasible excluded, unproved never
certified relative to ``t*``) on hand-made rows; and every learner's run directory certifies
end to end (library and CLI) with tiny budgets.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import beta, binom

from spt_dgpq import ConfigError
from spt_dgpq.analysis.evaluation import EpisodeRecord
from spt_dgpq.cli import main
from spt_dgpq.learner.dqn.peer import peers_available
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.experiment import run_experiment
from spt_dgpq.studies.certify import (
    CertifyConfig,
    certify_run,
    compute_certificate,
    cp_lower,
    cp_upper,
    plan_certificate,
    zero_failure_n,
)
from spt_dgpq.studies.certify.certificate import certificate_starts, parse_slack

MOTOR = "spt_dgpq/DCMotor-v0"


@pytest.mark.parametrize(("k", "n"), [(0, 1), (1, 1), (3, 10), (97, 100), (1999, 2000), (5, 7)])
@pytest.mark.parametrize("delta", [0.01, 0.05, 0.2])
def test_bounds_are_the_beta_quantiles(k: int, n: int, delta: float) -> None:
    lo = 0.0 if k == 0 else beta.ppf(delta, k, n - k + 1)
    hi = 1.0 if k == n else beta.ppf(1 - delta, k + 1, n - k)
    assert cp_lower(k, n, delta) == pytest.approx(lo, abs=1e-15)
    assert cp_upper(k, n, delta) == pytest.approx(hi, abs=1e-15)


@pytest.mark.parametrize("n", [1, 10, 299, 2000])
def test_zero_failure_bounds_are_the_textbook_ones(n: int) -> None:
    assert cp_lower(n, n, 0.05) == pytest.approx(0.05 ** (1 / n), rel=1e-12)
    assert cp_upper(0, n, 0.05) == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-9)
    assert zero_failure_n(0.99, 0.05) == 299  # ln 0.05 / ln 0.99 = 298.07
    assert 0.05 ** (1 / 298) < 0.99 <= 0.05 ** (1 / 299)


@pytest.mark.parametrize("p", [0.5, 0.8, 0.93, 0.99])
@pytest.mark.parametrize("n", [20, 150])
def test_exact_coverage_is_at_least_one_minus_delta(p: float, n: int) -> None:
    """Summed over every outcome k of Bin(n, p): P(L(k) <= p) >= 1 - delta, and U likewise."""
    ks = np.arange(n + 1)
    pmf = binom.pmf(ks, n, p)
    cover_lo = sum(pmf[k] for k in ks if cp_lower(int(k), n, 0.05) <= p)
    cover_hi = sum(pmf[k] for k in ks if cp_upper(int(k), n, 0.05) >= p)
    assert cover_lo >= 0.95 - 1e-12
    assert cover_hi >= 0.95 - 1e-12


def _records(outcomes: list[str], times: list[int | None]) -> list[EpisodeRecord]:
    return [
        EpisodeRecord(i, (float(i), 0.0), o, t if o == "success" else None, None, 5)
        for i, (o, t) in enumerate(zip(outcomes, times, strict=True))
    ]


def _oracle(statuses: list[str], optima: list[int | None]) -> list[dict[str, Any]]:
    return [{"status": s, "optimal": o} for s, o in zip(statuses, optima, strict=True)]


def test_simulated_controller_of_known_rate_is_covered() -> None:
    """A controller that reaches optimally with probability 0.9 (by construction), else
    times out: over 1,000 certificates of 60 starts the bound lies below 0.9 at least 95 %
    of the time (the exact coverage at n = 60, p = 0.9 is 0.957...)."""
    rng = np.random.default_rng(7)
    cfg = CertifyConfig(n=60, slacks=("+0",))
    covered = 0
    for _ in range(1000):
        win = rng.random(60) < 0.9
        recs = _records(["success" if w else "timeout" for w in win], [3] * 60)
        cert = compute_certificate(_oracle(["proved"] * 60, [3] * 60), recs, cfg)
        covered += cert.rows[0]["lower"] <= 0.9
    exact = sum(binom.pmf(k, 60, 0.9) for k in range(61) if cp_lower(k, 60) <= 0.9)
    assert exact >= 0.95
    assert covered / 1000 >= 0.95 - 3 * math.sqrt(0.05 * 0.95 / 1000)


def test_what_counts_infeasible_excluded_unproved_never_certified_relative_to_t_star() -> None:
    statuses = ["proved", "proved", "proved", "unproved", "infeasible", "proved", "unproved"]
    optima = [10, 10, 10, None, None, 4, None]
    outcomes = ["success", "success", "success", "success", "timeout", "collision", "timeout"]
    times = [10, 11, 13, 12, None, None, None]
    cfg = CertifyConfig(n=7, slacks=("+0", "+1", "x1.25", "T"))
    cert = compute_certificate(_oracle(statuses, optima), _records(outcomes, times), cfg)
    assert (cert.n_starts, cert.n_infeasible, cert.n_unproved, cert.n_feasible) == (7, 1, 2, 6)
    got = {r["slack"]: r["certified"] for r in cert.rows}
    # +0: only the first; +1: the second too; x1.25 (12.5): the third is 13 > 12.5;
    # T: the unproved success counts (no t* needed), the collision does not
    assert got == {"+0": 1, "+1": 2, "x1.25": 2, "T": 4}
    assert all(r["n"] == 6 for r in cert.rows)
    assert cert.rows[0]["lower"] == pytest.approx(cp_lower(1, 6, 0.05))
    assert cert.collision["count"] == 1 and cert.collision["n"] == 7
    assert cert.collision["upper"] == pytest.approx(cp_upper(1, 7, 0.05))


def test_simultaneous_rows_use_bonferroni() -> None:
    cfg = CertifyConfig(n=3, slacks=("+0", "T"), simultaneous=True)
    cert = compute_certificate(
        _oracle(["proved"] * 3, [2] * 3), _records(["success"] * 3, [2] * 3), cfg
    )
    assert cert.rows[0]["delta"] == pytest.approx(0.05 / 3)
    assert cert.rows[0]["lower"] == pytest.approx(cp_lower(3, 3, 0.05 / 3))


def test_plan_is_the_smallest_n_with_the_power() -> None:
    plan = plan_certificate(0.9, 0.97, delta=0.05, power=0.8)
    for n in range(plan.zero_failure_n, plan.n + 1):
        ks = [k for k in range(n + 1) if cp_lower(k, n) >= 0.9]
        power = binom.sf(ks[0] - 1, n, 0.97) if ks else 0.0
        if n < plan.n:
            assert power < 0.8, n
        else:
            assert power >= 0.8 and n - ks[0] == plan.failures_allowed
            assert power == pytest.approx(plan.power)


def test_plan_of_the_issue_example() -> None:
    plan = plan_certificate(0.99, 0.999, 0.05, 0.5)
    assert plan.zero_failure_n == 299
    assert plan.n == 299 and plan.failures_allowed == 0
    assert plan.power == pytest.approx(0.999**299)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"target": 0.99, "rate": 0.98}, "rate: must lie in (target, 1]"),
        ({"target": 1.0, "rate": 1.0}, "target: must lie in (0, 1)"),
        ({"target": 0.9, "rate": 0.95, "delta": 0.0}, "delta: must lie in (0, 1)"),
        ({"target": 0.9, "rate": 0.95, "power": 1.0}, "power: must lie in (0, 1)"),
    ],
)
def test_plan_refuses_what_cannot_be_planned(kwargs: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        plan_certificate(**kwargs)


@pytest.mark.parametrize(
    ("spec", "label"),
    [("+0", "t <= t*"), ("+2", "t <= t* + 2"), ("x1.05", "t <= 1.05 t*"), ("T", "t <= T")],
)
def test_slacks_parse(spec: str, label: str) -> None:
    assert parse_slack(spec).label == label


@pytest.mark.parametrize("spec", ["0.5", "x0.9", "+-1", "x", "+1.5", "t"])
def test_a_bad_slack_is_one_line(spec: str) -> None:
    with pytest.raises(ConfigError, match=r"^slacks: .* is not a slack; use \+k"):
        parse_slack(spec)


def test_certificate_starts_are_their_own_stream() -> None:
    """Not the training, evaluation or curve starts of any seed, and one seed, one draw."""
    from spt_dgpq.envs.factory import make_env
    from spt_dgpq.pipeline.rundir import curve_seed, eval_seed, held_out_starts

    task = make_env(MOTOR, "spt", {}).unwrapped.task
    a = certificate_starts(task, 0, 50)
    assert np.array_equal(a, certificate_starts(task, 0, 50))
    for s in (0, 1):
        for seed in (s, eval_seed(s), curve_seed(s)):
            assert not np.any(np.all(np.isclose(held_out_starts(task, seed, 50), a[0]), axis=1))


def _run(tmp_path: Path, algo: str, learner: dict[str, Any] | None = None) -> Path:
    d = tmp_path / f"{algo}-{len(learner or {})}"
    cfg = ExperimentConfig(
        env_id=MOTOR, algo=algo, steps=1200, eval_episodes=5, learner=learner or {}
    )
    run_experiment(cfg, d)
    return d


ALGOS = [
    ("spt-cpace", None, "SPT-CPACE"),
    ("spt-dgpq", None, "SPT-DGPQ"),
    ("spt-dgpq", {"deploy": "optimistic"}, "DGPQ (paper)"),
]


@pytest.mark.parametrize(("algo", "learner", "label"), ALGOS)
def test_every_learners_run_certifies(tmp_path: Path, algo: str, learner: Any, label: str) -> None:
    d = _run(tmp_path, algo, learner)
    rep = certify_run(d, CertifyConfig(n=12, jobs=1))
    assert rep.out_dir == d / "certificate"
    assert rep.label == label
    saved = json.loads((rep.out_dir / "certificate.json").read_text())
    assert saved["n_starts"] == 12 and len(saved["rows"]) == 9
    assert (rep.out_dir / "certificate.png").is_file()
    assert len((rep.out_dir / "starts.csv").read_text().splitlines()) == 13
    again = certify_run(d, CertifyConfig(n=12, jobs=1))
    assert again.oracle_reused and again.certificate.rows == rep.certificate.rows


@pytest.mark.skipif(not peers_available(), reason="needs the [peers] extra")
def test_a_dqn_run_certifies_from_its_arrays(tmp_path: Path) -> None:
    d = _run(tmp_path, "dqn")
    (d / "model.zip").unlink()  # SB3's pickled model is never read
    rep = certify_run(d, CertifyConfig(n=10, jobs=1))
    assert rep.label == "SB3 DQN"
    assert rep.certificate.n_starts == 10


def test_the_oracle_cache_of_another_task_is_never_used(tmp_path: Path) -> None:
    d = _run(tmp_path, "spt-cpace")
    certify_run(d, CertifyConfig(n=8, jobs=1))
    meta = json.loads((d / "certificate" / "oracle.json").read_text())
    meta["key"]["n"] = 9  # as if made for other starts
    (d / "certificate" / "oracle.json").write_text(json.dumps(meta))
    assert not certify_run(d, CertifyConfig(n=8, jobs=1)).oracle_reused


def test_cli_certify_and_plan(tmp_path: Path) -> None:
    d = _run(tmp_path, "spt-cpace")
    runner = CliRunner()
    res = runner.invoke(main, ["certify", str(d), "--n", "10", "--jobs", "1", "--slacks", "+0,T"])
    assert res.exit_code == 0, res.output
    assert "| t <= t* |" in res.output and "| t <= T |" in res.output
    assert "Collision: " in res.output
    res = runner.invoke(main, ["certify", "--plan", "--target", "0.99", "--rate", "0.999"])
    assert res.exit_code == 0, res.output
    assert "| 0.5 | 299 | 0 |" in res.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ([], "RUN_DIR: give at least one run directory"),
        (["--plan"], "--plan: needs --target P and --rate R"),
        (["a", "b", "--out", "c"], "--out: only with one RUN_DIR"),
        (["{d}", "--slacks", "+0,y"], "slacks: 'y' is not a slack"),
        (["{d}", "--delta", "1.5"], "delta: must lie in (0, 1)"),
    ],
)
def test_cli_certify_errors_are_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    args = [a.replace("{d}", str(tmp_path)) for a in args]
    res = CliRunner().invoke(main, ["certify", *args])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr


def test_compare_certify_certifies_every_run_on_one_oracle(tmp_path: Path) -> None:
    from spt_dgpq.studies.compare.config import CompareConfig
    from spt_dgpq.studies.compare.runner import run_compare

    cfg = CompareConfig(
        env_id=MOTOR,
        steps=600,
        seeds=1,
        starts=5,
        jobs=1,
        figures=False,
        methods=("spt-cpace", "dgpq-paper"),
        certify=8,
    )
    res = run_compare(cfg, tmp_path / "cmp", progress=False, echo=lambda _m: None)
    rows = res["certificate_rows"]
    assert [r["label"] for r in rows] == ["SPT-CPACE", "DGPQ (paper)"]
    assert all(r["starts"] == 8 for r in rows)
    assert "| SPT-CPACE | 0 |" in (tmp_path / "cmp" / "certificate.md").read_text()
    second = tmp_path / "cmp" / "runs" / "dgpq-paper" / "seed0" / "certificate"
    assert not (second / "oracle.csv").exists()  # the first run's oracle answers were reused
    assert (second / "certificate.json").is_file()


@pytest.mark.parametrize("where", ["missing", "nested/missing", "empty"])
def test_certify_touches_nothing_that_is_not_a_run(tmp_path: Path, where: str) -> None:
    (tmp_path / "empty").mkdir()
    target = tmp_path / where
    before = sorted(p.name for p in tmp_path.rglob("*"))
    res = CliRunner().invoke(main, ["certify", str(target), "--n", "3", "--jobs", "1"])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1, res.output
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_certify_refuses_too_many_starts_before_writing(tmp_path: Path) -> None:
    d = _run(tmp_path, "spt-cpace")
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=r"^n: 99999999999 starts would need"):
        certify_run(d, CertifyConfig(n=99_999_999_999, jobs=1), out=out)
    assert not out.exists() and not (d / "certificate").exists()


def test_a_plan_beyond_the_largest_n_is_refused_at_once() -> None:
    import time

    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="too close to target"):
        plan_certificate(0.5, 0.5000000001)
    assert time.perf_counter() - t0 < 20.0  # it scanned 10**7 N (90 s) before


@pytest.mark.parametrize(
    ("column", "value"),
    [("status", "proved-ish"), ("status", "infeasible"), ("x0", "not numbers"), ("x0", "nan 1")],
)
def test_a_cached_oracle_row_no_solve_writes_is_solved_again(
    tmp_path: Path, column: str, value: str
) -> None:
    import csv

    d = _run(tmp_path, "spt-cpace")
    first = certify_run(d, CertifyConfig(n=6, jobs=1))
    path = d / "certificate" / "oracle.csv"
    rows = list(csv.DictReader(path.read_text().splitlines()))
    rows[2][column] = value
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    again = certify_run(d, CertifyConfig(n=6, jobs=1))
    assert not again.oracle_reused
    assert again.certificate.rows == first.certificate.rows


def test_a_cached_oracle_summary_is_recounted_from_its_rows(tmp_path: Path) -> None:
    from spt_dgpq.studies.oracle_cache import cached_rows

    d = _run(tmp_path, "spt-cpace")
    certify_run(d, CertifyConfig(n=6, jobs=1))
    meta_path = d / "certificate" / "oracle.json"
    meta = json.loads(meta_path.read_text())
    true = dict(meta["summary"])
    meta["summary"].update(proved="x", mean_optimal={}, wall_s=-3)
    meta_path.write_text(json.dumps(meta))
    hit = cached_rows(d / "certificate" / "oracle", meta["key"], 6)
    assert hit is not None
    assert hit["summary"]["proved"] == true["proved"]
    assert hit["summary"]["mean_optimal"] == true["mean_optimal"]
    assert hit["summary"]["wall_s"] == 0.0


def test_a_5000_digit_integer_in_config_json_is_one_line(tmp_path: Path) -> None:
    d = _run(tmp_path, "spt-cpace")
    text = (d / "config.json").read_text()
    (d / "config.json").write_text(text.replace('"seed": 0', '"seed": ' + "1" * 5000, 1))
    res = CliRunner().invoke(main, ["certify", str(d), "--n", "3", "--jobs", "1"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "config.json: cannot be read" in lines[0], res.stderr
