"""``spt-dgpq demo``: a uniformly random policy against a short run of a learner per benchmark.

The learner is the library's default, SPT-CPACE (:class:`~spt_dgpq.learner.cpace.SPTCPace`),
or the paper's SPT-DGPQ (:class:`~spt_dgpq.learner.agent.SPTDGPQ`) with ``algo="spt-dgpq"``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json
from spt_dgpq._version import __version__
from spt_dgpq.analysis.evaluation import EvaluationResult, evaluate
from spt_dgpq.analysis.rollouts import UniformRandomPolicy
from spt_dgpq.envs.factory import DEFAULT_ENV, env_settings, make_env
from spt_dgpq.envs.registration import BENCHMARK_IDS
from spt_dgpq.learner.agent import SPTDGPQ
from spt_dgpq.learner.cpace import SPTCPace
from spt_dgpq.pipeline.config import DEFAULT_ALGO
from spt_dgpq.pipeline.rundir import eval_seed, make_run_dir, write_run_metadata

__all__ = ["DEMO_ALGOS", "run_demo"]

#: The learners the demo trains (their ``algo`` names): the default first.
DEMO_ALGOS: dict[str, type[SPTCPace] | type[SPTDGPQ]] = {
    "spt-cpace": SPTCPace,
    "spt-dgpq": SPTDGPQ,
}


def _row(benchmark: str, policy: str, res: EvaluationResult, seconds: float) -> dict[str, Any]:
    return {
        "benchmark": benchmark,
        "policy": policy,
        "success_rate": res.success_rate,
        "collision_rate": res.collision_rate,
        "mean_reach_time": res.mean_reach_time,
        "stable_rate": res.stable_rate,
        "seconds": round(seconds, 3),
        "metrics": res.summary(),
    }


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
        episodes: Evaluation episodes per policy (seed ``1_000_000 + seed``).
        seed: Training seed (and the random policy's seed).
        out: Output directory; gets ``config.json``, ``versions.json`` and ``results.json``.
        on_benchmark: Called as ``on_benchmark(env_id, settings, rows)`` after each benchmark.
        algo: The learner: ``"spt-cpace"`` (the default, SPT-CPACE) or ``"spt-dgpq"``
            (:data:`DEMO_ALGOS`); its rows are labelled ``"<algo> (<steps> steps)"``.

    Returns:
        The ``results.json`` payload plus ``out_dir``.

    Raises:
        ConfigError: Unknown ``algo``.
    """
    if algo not in DEMO_ALGOS:
        raise ConfigError(f"algo: must be one of {list(DEMO_ALGOS)} (got {algo!r})")
    learner_cls = DEMO_ALGOS[algo]
    ev_seed = eval_seed(seed)
    out_dir = make_run_dir(out, DEFAULT_ENV)
    rows: list[dict[str, Any]] = []
    all_settings: dict[str, Any] = {}
    t_start = time.perf_counter()
    for env_id in BENCHMARK_IDS:
        name = env_id.split("/")[-1]
        env, eval_env = make_env(env_id), make_env(env_id)
        settings = env_settings(env)
        all_settings[env_id] = settings
        t0 = time.perf_counter()
        rnd = UniformRandomPolicy(settings["n_actions"], seed)
        res = evaluate(rnd, eval_env, n_episodes=episodes, seed=ev_seed)
        rows.append(_row(name, "random", res, time.perf_counter() - t0))
        t0 = time.perf_counter()
        agent = learner_cls(env, seed=seed).learn(steps)
        res = evaluate(agent, eval_env, n_episodes=episodes, seed=ev_seed)
        row = _row(name, f"{algo} ({steps} steps)", res, time.perf_counter() - t0)
        row["train_stats"] = agent.get_stats()
        rows.append(row)
        env.close()
        eval_env.close()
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
