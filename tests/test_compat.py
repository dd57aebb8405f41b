"""Old module paths (moved in 0.2.0) still import, and give the very objects of the new paths.

One row per moved module: the old path, the new path and the public names the old path had.
Add a row when a module moves.
"""

from __future__ import annotations

import importlib

import pytest

MOVED: list[tuple[str, str, tuple[str, ...]]] = [
    (
        "spt_dgpq.config",
        "spt_dgpq.learner.config",
        ("BENCHMARK_DEFAULTS", "DGPQConfig", "benchmark_defaults"),
    ),
    (
        "spt_dgpq.gp",
        "spt_dgpq.learner.gp",
        ("PriorMean", "RBFKernel", "SparseOnlineGP", "StateDict"),
    ),
    (
        "spt_dgpq.qtable",
        "spt_dgpq.learner.qtable",
        ("LipschitzLowerTable", "LipschitzQTable", "Metric", "StateValue"),
    ),
    (
        "spt_dgpq._kernels",
        "spt_dgpq.learner._kernels",
        (
            "BUCKET",
            "NUMBA_ENABLED",
            "dist_columns",
            "insert_point",
            "kd_order",
            "rebuild_buckets",
            "values_many",
            "values_one",
        ),
    ),
    (
        "spt_dgpq._persist",
        "spt_dgpq.learner.persist",
        (
            "SAVE_FORMAT",
            "SAVE_VERSION",
            "Logger",
            "join_state",
            "jsonable",
            "read_save",
            "split_state",
        ),
    ),
    (
        "spt_dgpq.agent",
        "spt_dgpq.learner.agent",
        (
            "BENCHMARK_DEFAULTS",
            "CHECKPOINT_FILE",
            "SPTDGPQ",
            "DGPQConfig",
            "TrainingStats",
            "default_obs_scale",
        ),
    ),
    (
        "spt_dgpq.peers",
        "spt_dgpq.learner.peers",
        (
            "DQN_HYPERPARAMS",
            "PEERS_MISSING_MESSAGE",
            "DQNPeer",
            "DQNPolicy",
            "check_peers",
            "peers_available",
            "resolve_dqn_hyperparams",
            "train_dqn",
        ),
    ),
    (
        "spt_dgpq.sweep",
        "spt_dgpq.pipeline.sweep",
        (
            "BACKENDS",
            "MAX_RUNS",
            "SweepPoint",
            "SweepResult",
            "SweepSpec",
            "aggregate",
            "load_spec",
            "parse_spec",
            "run_sweep",
            "start_local_ray",
        ),
    ),
    (
        "spt_dgpq.evaluation",
        "spt_dgpq.analysis.evaluation",
        ("EpisodeRecord", "EvaluationResult", "Policy", "evaluate"),
    ),
    (
        "spt_dgpq.plots",
        "spt_dgpq.analysis.plots",
        (
            "FIGURE_FORMATS",
            "STATE_LABELS",
            "plot_learning_curves",
            "plot_trajectories",
            "save_figure",
            "state_labels",
        ),
    ),
    (
        "spt_dgpq.experiment",
        "spt_dgpq.pipeline.experiment spt_dgpq.pipeline.config",
        (
            "EPISODES_FILE",
            "METRICS_FILE",
            "ExperimentConfig",
            "config_hash",
            "is_finished",
            "read_metrics",
            "run_experiment",
            "run_name",
            "trim_progress",
        ),
    ),
    (
        "spt_dgpq.runs",
        "spt_dgpq.pipeline.rundir",
        (
            "CONFIG_FILE",
            "DEFAULT_RUNS_ROOT",
            "VERSIONS_FILE",
            "make_run_dir",
            "package_versions",
            "read_run_config",
            "write_run_metadata",
        ),
    ),
    (
        "spt_dgpq.reproduce",
        "spt_dgpq.pipeline.reproduce",
        (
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
        ),
    ),
    (
        "spt_dgpq.casestudy",
        "spt_dgpq.pipeline.casestudy",
        ("SETTINGS", "CaseStudyConfig", "clopper_pearson", "run_case_study", "summary_markdown"),
    ),
]


@pytest.mark.parametrize(("old", "new", "names"), MOVED, ids=[row[0] for row in MOVED])
def test_old_path_is_an_alias_of_the_new(old: str, new: str, names: tuple[str, ...]) -> None:
    """``new`` lists the module(s) (space-separated) that now define the names."""
    old_mod = importlib.import_module(old)
    new_mods = [importlib.import_module(n) for n in new.split()]
    for name in names:
        owner = next((m for m in new_mods if hasattr(m, name)), None)
        assert owner is not None, f"{name} is in none of {new}"
        assert getattr(old_mod, name) is getattr(owner, name), f"{old}.{name}"
    assert set(names) <= set(old_mod.__all__)  # every 0.1.0 name is still exported
    assert (old_mod.__doc__ or "").startswith("Deprecated alias of")
