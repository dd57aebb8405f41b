"""Deprecated alias of :mod:`spt_dgpq.pipeline.reproduce` (moved in 0.2.0); import from there."""

from spt_dgpq.pipeline.reproduce import (
    BENCHMARK_TITLES,
    DEFAULT_METHODS,
    EVAL_SEED_OFFSET,
    METHODS,
    PAPER_TABLE2,
    MethodInfo,
    ReproduceConfig,
    RunSpec,
    format_table2,
    make_run_specs,
    resolve_benchmark,
    resolve_methods,
    rollout_trajectories,
    run_one,
    run_reproduction,
    summarize,
)

__all__ = [
    "BENCHMARK_TITLES",
    "DEFAULT_METHODS",
    "EVAL_SEED_OFFSET",
    "METHODS",
    "PAPER_TABLE2",
    "MethodInfo",
    "ReproduceConfig",
    "RunSpec",
    "format_table2",
    "make_run_specs",
    "resolve_benchmark",
    "resolve_methods",
    "rollout_trajectories",
    "run_one",
    "run_reproduction",
    "summarize",
]
