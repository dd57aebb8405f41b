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
]


@pytest.mark.parametrize(("old", "new", "names"), MOVED, ids=[row[0] for row in MOVED])
def test_old_path_is_an_alias_of_the_new(old: str, new: str, names: tuple[str, ...]) -> None:
    old_mod = importlib.import_module(old)
    new_mod = importlib.import_module(new)
    for name in names:
        assert getattr(old_mod, name) is getattr(new_mod, name), f"{old}.{name}"
    assert old_mod.__all__ == new_mod.__all__
    assert (old_mod.__doc__ or "").startswith("Deprecated alias of")
