"""The paper's case study (section VI-F) done exactly: learned vs exact optimal reach times.

For each of many random starts, the learned greedy policy's reach time ``t_pi`` (a rollout)
is compared with the exact minimum reach time ``t*`` (:mod:`spt_dgpq.oracle`, proven
optimal); the gap ``t_pi - t*`` is checked against Lemma 2's ``eps_rec``
(:mod:`spt_dgpq.bounds`). Starts whose optimum is infeasible within ``T`` (no admissible
sequence exists) are counted separately from learner failures (feasible, but the policy did
not reach the target).

Each setting is one :func:`~spt_dgpq.pipeline.experiment.run_experiment` run (training seed
``seed``, held-out starts of seed ``1_000_000 + seed``) in ``OUT/<setting>/``, followed by
the oracle on the same starts. The learner is the paper's SPT-DGPQ (``algo="spt-dgpq"``,
whose PAC guarantee the section studies), not the library's default SPT-CPACE.

Settings: ``"case-study"`` is the paper's adapted DC motor (actions ``{-2, -1, 1, 2}``,
``T = 30``); ``"dc-motor"`` and ``"aircraft-pitch"`` are the full benchmarks. Any task file
is a setting too (``CaseStudyConfig.tasks``: name -> its ``spt_dgpq/Task-v0`` env kwargs;
``spt-dgpq case-study --task FILE``).
By default the SPT reward uses ``r_max_rule="lemma1"`` here, the ``r_max`` for which Lemma 1
holds: with the paper's Eq. 8 value the log argument of Eq. 12 is ``-eps / (d_max S_T) < 0``,
so ``eps_rec`` is always vacuous (infinite); the paper's own ``r_max = 20`` is vacuous too
(``docs/deviations.md``).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spt_dgpq._checks import finite_real, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq.analysis.evaluation import read_records
from spt_dgpq.analysis.plots import save_figure
from spt_dgpq.bounds import eps_rec_report
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.envs.registration import TASK_ENV_ID
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.oracle import OracleResult, min_reach_times
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.experiment import run_experiment
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import EPISODES_FILE, MODEL_FILE, claim_dir, held_out_starts
from spt_dgpq.rewards import SPTReward

__all__ = [
    "SETTINGS",
    "CaseStudyConfig",
    "clopper_pearson",
    "run_case_study",
    "summary_markdown",
]

SETTINGS: dict[str, tuple[str, dict[str, Any]]] = {
    "case-study": ("spt_dgpq/DCMotor-v0", {"actions": (-2.0, -1.0, 1.0, 2.0), "horizon": 30}),
    "dc-motor": ("spt_dgpq/DCMotor-v0", {}),
    "aircraft-pitch": ("spt_dgpq/AircraftPitch-v0", {}),
}


@dataclass(frozen=True)
class CaseStudyConfig:
    """Case-study settings (validated).

    Attributes:
        settings: Names from :data:`SETTINGS`.
        steps: Training steps per setting.
        starts: Random starts compared per setting (paper: 40).
        seed: Training seed; evaluation starts use ``seed + 1_000_000``.
        epsilon: Value accuracy ``eps`` used in ``eps_rec`` (normalised by ``r_max``, as the
            learner's; the bound is computed in raw reward units ``eps * r_max``).
        delta: Failure probability compared with the empirical fraction.
        r_max_rule: ``"lemma1"`` (default here) or ``"eq8"``.
        jobs: Processes for the oracle.
        tasks: Further settings from task files: name -> ``{"task": ...}`` (the env kwargs of
            ``spt_dgpq/Task-v0``, :meth:`~spt_dgpq.envs.taskfile.TaskSpec.env_kwargs`).
    """

    settings: tuple[str, ...] = ("case-study", "dc-motor", "aircraft-pitch")
    steps: int = 40_000
    starts: int = 500
    seed: int = 0
    epsilon: float = 0.05
    delta: float = 0.05
    r_max_rule: str = "lemma1"
    jobs: int = 1
    tasks: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for s in self.settings:
            if s not in SETTINGS and s not in self.tasks:
                known = [*SETTINGS, *self.tasks]
                raise ConfigError(f"settings: unknown setting {s!r}; use one of {known}")
        if not self.settings:
            raise ConfigError("settings: give at least one setting")
        integer(self.steps, "steps", 0)
        integer(self.starts, "starts", 1)
        integer(self.jobs, "jobs", 1)
        integer(self.seed, "seed", 0)
        if not finite_real(self.epsilon, "epsilon") >= 0.0:
            raise ConfigError(f"epsilon: must be >= 0 (got {self.epsilon!r})")
        if not 0.0 < finite_real(self.delta, "delta") < 1.0:
            raise ConfigError(f"delta: must be in (0, 1) (got {self.delta!r})")
        if self.r_max_rule not in ("lemma1", "eq8"):
            raise ConfigError(f"r_max_rule: must be 'lemma1' or 'eq8' (got {self.r_max_rule!r})")


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) confidence interval for a binomial proportion ``k / n``."""
    from scipy.stats import beta  # lazily: scipy.stats adds about a second to every CLI start

    if n <= 0:
        return (0.0, 1.0)
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def _status(learned: int | None, o: OracleResult) -> str:
    if o.steps is None and not o.proved:
        return "optimal_undecided"  # node budget hit: neither optimum nor infeasibility
    if o.steps is None:
        return "optimal_infeasible"
    return "learner_failed" if learned is None else "compared"


def _gap_rows(
    records: list[Any], opt: list[OracleResult], starts: np.ndarray
) -> list[dict[str, Any]]:
    rows = []
    for i, (rec, o) in enumerate(zip(records, opt, strict=True)):
        learned = rec.reach_time if rec.outcome == "success" else None
        status = _status(learned, o)
        gap = None if status != "compared" else int(learned) - int(o.steps)  # type: ignore[arg-type]
        rows.append(
            {
                "start": i,
                "x0": " ".join(repr(float(v)) for v in starts[i]),
                "optimal": o.steps,
                "optimal_proved": o.proved,
                "learned": learned,
                "learner_outcome": rec.outcome,
                "status": status,
                "gap": gap,
            }
        )
    return rows


def _gap_stats(
    rows: list[dict[str, Any]], opt: list[OracleResult], eps_rec: float, delta: float
) -> dict[str, Any]:
    gaps = np.array([r["gap"] for r in rows if r["gap"] is not None], dtype=float)
    n_cmp = int(gaps.size)
    within = int(np.sum(gaps <= eps_rec)) if n_cmp else 0
    within2 = int(np.sum(gaps <= 2)) if n_cmp else 0
    lo, hi = clopper_pearson(within, n_cmp)
    feasible = [o.steps for o in opt if o.steps is not None]
    return {
        "optimal_infeasible": sum(r["status"] == "optimal_infeasible" for r in rows),
        "optimal_undecided": sum(r["status"] == "optimal_undecided" for r in rows),
        "optimal_unproved": sum(not r["optimal_proved"] for r in rows),
        "learner_failed": sum(r["status"] == "learner_failed" for r in rows),
        "compared": n_cmp,
        "gap_mean": float(gaps.mean()) if n_cmp else None,
        "gap_min": float(gaps.min()) if n_cmp else None,
        "gap_max": float(gaps.max()) if n_cmp else None,
        "gap_histogram": {str(int(g)): int(np.sum(gaps == g)) for g in np.unique(gaps)},
        "fraction_within_eps_rec": within / n_cmp if n_cmp else None,
        "fraction_within_eps_rec_ci95": [lo, hi],
        "fraction_within_2_steps": within2 / n_cmp if n_cmp else None,
        "one_minus_delta": 1.0 - delta,
        "consistent_with_1_minus_delta": bool(hi >= 1.0 - delta) if n_cmp else None,
        "optimal_mean": float(np.mean(feasible)) if feasible else None,
    }


def _gaps_csv(rows: list[dict[str, Any]]) -> str:
    header = list(rows[0]) if rows else []
    lines = [",".join(header)] + [
        ",".join("" if r[k] is None else str(r[k]) for k in header) for r in rows
    ]
    return "\n".join(lines) + "\n"


def _one_setting(name: str, cfg: CaseStudyConfig, out: Path) -> dict[str, Any]:
    env_id, kwargs = SETTINGS[name] if name in SETTINGS else (TASK_ENV_ID, cfg.tasks[name])
    make_kwargs = dict(kwargs, reward_kwargs={"r_max_rule": cfg.r_max_rule})
    exp = ExperimentConfig(
        env_id=env_id,
        algo="spt-dgpq",  # the paper's learner (not the library's default SPT-CPACE)
        env_kwargs=make_kwargs,
        seed=cfg.seed,
        steps=cfg.steps,
        eval_episodes=cfg.starts,
        stability=False,
    )
    d = out / name
    metrics = run_experiment(exp, d, command="case-study")
    env = make_env(env_id, "spt", exp.resolved_env_kwargs)
    inner = env.unwrapped
    assert isinstance(inner, ReachAvoidEnv)
    starts = held_out_starts(inner.task, exp.resolved_eval_seed, cfg.starts)
    records = read_records(d / EPISODES_FILE)
    t1 = time.perf_counter()
    opt = min_reach_times(inner, starts, jobs=cfg.jobs)
    oracle_s = time.perf_counter() - t1
    reward = inner.reward_fn
    assert isinstance(reward, SPTReward)
    T = inner.horizon
    gamma = float(metrics["learner"]["config"]["gamma"])
    report = eps_rec_report(
        cfg.epsilon * reward.r_max, gamma, T, inner.task.distance_bound, reward.r_max
    )
    rows = _gap_rows(records, opt, starts)
    summary: dict[str, Any] = {
        "setting": name,
        "env_id": env_id,
        "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()},
        "horizon": T,
        "r_max": reward.r_max,
        "r_max_rule": cfg.r_max_rule,
        "d_max": inner.task.distance_bound,
        "gamma": gamma,
        "epsilon": cfg.epsilon,
        "eps_rec": report.eps_rec if math.isfinite(report.eps_rec) else "inf",
        "eps_rec_vacuous": report.vacuous,
        "eps_rec_reason": report.reason,
        "starts": cfg.starts,
        **_gap_stats(rows, opt, report.eps_rec, cfg.delta),
        "train_s": float(metrics["run_info"]["train_s"]),
        "oracle_s": oracle_s,
    }
    atomic_write_text(d / "gaps.csv", _gaps_csv(rows))
    atomic_write_json(d / "summary.json", summary)
    agent = SPTDGPQ.load(d / MODEL_FILE, env=env)
    gaps = np.array([r["gap"] for r in rows if r["gap"] is not None], dtype=float)
    _figures(d, gaps, inner, agent, starts, rows)
    env.close()
    return summary


def _figures(
    d: Path,
    gaps: np.ndarray,
    env: ReachAvoidEnv,
    agent: SPTDGPQ,
    starts: np.ndarray,
    rows: list[dict[str, Any]],
) -> None:
    from matplotlib.figure import Figure  # lazily: matplotlib is slow to import

    fig = Figure(figsize=(10, 4))
    ax1, ax2 = fig.subplots(1, 2)
    if gaps.size:
        vals, counts = np.unique(gaps.astype(int), return_counts=True)
        ax1.bar(vals, counts, color="tab:blue")
        ax2.pie(counts, labels=[f"gap {v}" for v in vals], autopct="%1.0f%%")
    ax1.set_xlabel("time gap t_pi - t* (steps)")
    ax1.set_ylabel("starts")
    ax1.set_title("Gap histogram (Fig. 3, left)")
    ax2.set_title("Gap shares (Fig. 3, right)")
    save_figure(fig, d / "fig3_gaps")
    # Fig. 2: up to 40 successful trajectories of the learned policy
    idx = [i for i, r in enumerate(rows) if r["learned"] is not None][:40]
    fig = Figure(figsize=(14, 4))
    axes = fig.subplots(1, 3)
    for i in idx:
        obs, _ = env.reset(options={"initial_state": starts[i]})
        xs = [env.state]
        state, begin = None, True
        while True:
            a, state = agent.predict(obs, state=state, episode_start=begin)
            begin = False
            obs, _r, term, trunc, _info = env.step(int(a))
            xs.append(env.state)
            if term or trunc:
                break
        arr = np.array(xs)
        t = np.arange(arr.shape[0])
        axes[0].plot(t, np.asarray(env.task.target_distance(arr)) + 0.0, lw=0.8)
        axes[1].plot(t, arr[:, 0], lw=0.8)
        axes[2].plot(t, arr[:, 1], lw=0.8)
    for ax, title in zip(
        axes, ("distance to target", "state 0 (angle)", "state 1 (rate)"), strict=True
    ):
        ax.set_xlabel("time step")
        ax.set_title(title)
    save_figure(fig, d / "fig2_trajectories")


def run_case_study(cfg: CaseStudyConfig, out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Run every setting of ``cfg``; write per-setting folders and ``summary.md``.

    Returns:
        ``{"config": ..., "settings": {name: summary}}`` (also written as ``results.json``).
    """
    out = claim_dir(out_dir, "--out")
    with writer_lock(out, "spt-dgpq case-study", "--out"):
        results = {name: _one_setting(name, cfg, out) for name in cfg.settings}
        settings = {k: v for k, v in cfg.__dict__.items() if k != "tasks" or v}  # tasks if any
        payload = {"config": settings | {"settings": list(cfg.settings)}, "settings": results}
        atomic_write_json(out / "results.json", payload)
        atomic_write_text(out / "summary.md", summary_markdown(results))
    return payload


def summary_markdown(results: dict[str, dict[str, Any]]) -> str:
    """A Markdown table of the per-setting summaries."""
    lines = [
        "| setting | T | starts | infeasible (opt) | learner failed | compared | mean t* | "
        "gap mean | gap min..max | eps_rec | within eps_rec (95% CI) | within 2 | 1-delta |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in results.items():
        f = s["fraction_within_eps_rec"]
        ci = s["fraction_within_eps_rec_ci95"]
        eps = s["eps_rec"]
        lines.append(
            f"| {name} | {s['horizon']} | {s['starts']} | {s['optimal_infeasible']} | "
            f"{s['learner_failed']} | {s['compared']} | "
            f"{_fmt(s['optimal_mean'])} | {_fmt(s['gap_mean'])} | "
            f"{_fmt(s['gap_min'], 0)}..{_fmt(s['gap_max'], 0)} | "
            f"{eps if isinstance(eps, str) else f'{eps:.3f}'} | "
            f"{_fmt(f, 3)} ({ci[0]:.3f}, {ci[1]:.3f}) | {_fmt(s['fraction_within_2_steps'], 3)} | "
            f"{s['one_minus_delta']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def _fmt(v: float | None, nd: int = 2) -> str:
    return "-" if v is None else f"{v:.{nd}f}"
