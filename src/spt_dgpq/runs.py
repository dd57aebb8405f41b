"""Deprecated alias of :mod:`spt_dgpq.pipeline.rundir` (moved in 0.2.0); import from there."""

from spt_dgpq.pipeline.rundir import (
    CONFIG_FILE,
    DEFAULT_RUNS_ROOT,
    VERSIONS_FILE,
    make_run_dir,
    package_versions,
    read_run_config,
    write_run_metadata,
)

__all__ = [
    "CONFIG_FILE",
    "DEFAULT_RUNS_ROOT",
    "VERSIONS_FILE",
    "make_run_dir",
    "package_versions",
    "read_run_config",
    "write_run_metadata",
]
