"""``spt-dgpq demo``: a uniformly random policy against a short run of a learner per benchmark.

The learner is the library's default, SPT-CPACE (:class:`~spt_dgpq.learner.cpace.agent.SPTCPace`),
or the paper's SPT-DGPQ (:class:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ`) with ``algo="spt-dgpq"``.
Each benchmark's learner is one :func:`~spt_dgpq.pipeline.experiment.run_experiment` in
``OUT/<benchmark>/`` (a finished run there is reused); the random policy is evaluated on the
same held-out starts (:func:`~spt_dgpq.pipeline.rundir.held_out_starts`), so the two rows are
comparable.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json
from spt_dgpq._version import __version__
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.analysis.rollouts import UniformRandomPolicy
from spt_dgpq.envs.factory import DEFAULT_ENV, env_settings, make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.envs.registration import BENCHMARK_IDS
from spt_dgpq.learner.registry import learners
from spt_dgpq.pipeline.config import DEFAULT_ALGO, ExperimentConfig
from spt_dgpq.pipeline.experiment import run_experiment
from spt_dgpq.pipeline.rundir import eval_seed, held_out_starts, make_run_dir, write_run_metadata

__all__ = ["demo_algos", "run_demo"]


def demo_algos() -> tuple[str, ...]:
    """The learners the demo can train (the package's, by ``algo`` name): the default first."""
    names = [s.algo for s in learners() if s.cls is not None]
    return (DEFAULT_ALGO, *(n for n in names if n != DEFAULT_ALGO))


def _row(benchmark: str, policy: str, summary: dict[str, Any], seconds: float) -> dict[str, Any]:
    """One row of ``results.json`` from an evaluation summary."""
    return {
        "benchmark": benchmark,
        "policy": policy,
        "success_rate": summary["success_rate"],
        "collision_rate": summary["collision_rate"],
        "mean_reach_time": summary["mean_reach_time"],
        "stable_rate": summary["stable_rate"],
        "seconds": round(seconds, 3),
        "metrics": summary,
    }


def _random_row(exp: ExperimentConfig, name: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(env settings, row)`` of the random policy on the run's held-out starts.

    The env, the starts and the evaluation seed are those the run's own evaluation uses
    (:func:`~spt_dgpq.pipeline.experiment.run_experiment`); the policy's generator is seeded
    with the training seed.
    """
    t0 = time.perf_counter()
    env = make_env(exp.env_id, exp.reward, exp.resolved_env_kwargs)
    try:
        settings = env_settings(env)
        inner = env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        seed = exp.resolved_eval_seed
        starts = held_out_starts(inner.task, seed, exp.eval_episodes)
        rnd = UniformRandomPolicy(settings["n_actions"], exp.seed)
        res = evaluate(rnd, env, seed=seed, stability=exp.stability, starts=starts)
    finally:
        env.close()
    return settings, _row(name, "random", res.summary(), time.perf_counter() - t0)


def _learner_row(exp: ExperimentConfig, name: str, run_dir: Path) -> dict[str, Any]:
    """Train and evaluate the learner in ``run_dir`` (one run); its row."""
    t0 = time.perf_counter()
    metrics = run_experiment(exp, run_dir, command="demo", dir_field="--out")
    label = f"{exp.algo} ({exp.steps} steps)"
    row = _row(name, label, metrics["eval"], time.perf_counter() - t0)
    row["train_stats"] = metrics["run_info"]["learner_stats"]
    return row


def run_demo(
    steps: int,
    episodes: int,
    seed: int,
    out: str | os.PathLike[str],
    on_benchmark: Callable[[str, dict[str, Any], list[dict[str, Any]]], None] | None = None,
    algo: str = DEFAULT_ALGO,
) -> dict[str, Any]:
    """Evaluate a random policy and a learner trained for ``steps`` on each benchmark.

    Args:
        steps: Training steps per benchmark.
        episodes: Evaluation episodes per policy: the run's held-out starts (seed
            ``1_000_000 + seed``), the same for both policies.
        seed: Training seed (and the random policy's seed).
        out: Output directory; gets ``config.json``, ``versions.json``, ``results.json`` and
            one run directory per benchmark (``OUT/<benchmark>/``, reused when finished).
        on_benchmark: Called as ``on_benchmark(env_id, settings, rows)`` after each benchmark.
        algo: The learner: ``"spt-cpace"`` (the default, SPT-CPACE), ``"spt-dgpq"`` or
            another of :func:`demo_algos`; its rows are labelled ``"<algo> (<steps> steps)"``.

    Returns:
        The ``results.json`` payload plus ``out_dir``.

    Raises:
        ConfigError: Unknown ``algo``, or a benchmark's run directory holds a run made with
            other settings.
    """
    if algo not in demo_algos():
        raise ConfigError(f"algo: must be one of {list(demo_algos())} (got {algo!r})")
    ev_seed = eval_seed(seed)
    out_dir = make_run_dir(out, DEFAULT_ENV)
    rows: list[dict[str, Any]] = []
    all_settings: dict[str, Any] = {}
    t_start = time.perf_counter()
    for env_id in BENCHMARK_IDS:
        name = env_id.split("/")[-1]
        exp = ExperimentConfig(
            env_id=env_id,
            algo=algo,
            seed=seed,
            steps=steps,
            eval_episodes=episodes,
            eval_seed=ev_seed,
        )
        settings, random_row = _random_row(exp, name)
        all_settings[env_id] = settings
        rows += [random_row, _learner_row(exp, name, out_dir / name)]
        if on_benchmark is not None:
            on_benchmark(env_id, settings, rows[-2:])
    config = {
        "command": "demo",
        "steps": steps,
        "episodes": episodes,
        "seed": seed,
        "algo": algo,
        "eval_seed": ev_seed,
        "benchmarks": list(BENCHMARK_IDS),
        "spt_dgpq_version": __version__,
    }
    write_run_metadata(out_dir, config)
    elapsed = time.perf_counter() - t_start
    results = {**config, "settings": all_settings, "results": rows, "seconds": round(elapsed, 3)}
    atomic_write_json(out_dir / "results.json", results)
    return {**results, "out_dir": out_dir}
