"""Run directories: where ``spt-dgpq train`` puts a model, its logs and its provenance.

A run directory holds

* ``config.json``: the fully resolved configuration (env id and kwargs, reward, learner
  config, seed, steps), enough to rebuild the environment for ``spt-dgpq evaluate``;
* ``versions.json``: package, Python, platform and dependency versions;
* ``model.zip`` (:meth:`spt_dgpq.agent.SPTDGPQ.save`), ``progress.csv``, ``train_stats.json``
  and, after evaluation, ``eval/metrics.json`` and ``eval/episodes.csv``.

Both JSON files are written atomically (:mod:`spt_dgpq._io`).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json
from spt_dgpq._version import __version__

__all__ = [
    "CONFIG_FILE",
    "DEFAULT_RUNS_ROOT",
    "VERSIONS_FILE",
    "make_run_dir",
    "package_versions",
    "read_run_config",
    "write_run_metadata",
]

#: Name of the resolved-configuration file inside a run directory.
CONFIG_FILE = "config.json"
#: Name of the version-provenance file inside a run directory.
VERSIONS_FILE = "versions.json"
#: Parent of automatically named run directories (relative to the working directory).
DEFAULT_RUNS_ROOT = Path("runs")

_DEPENDENCIES = ("numpy", "scipy", "gymnasium", "matplotlib", "click", "tqdm", "ray")


def _env_name(env_id: str) -> str:
    """File-system friendly form of an env id (``"/"`` and other separators become ``"_"``)."""
    name = env_id.replace("/", "_").replace("\\", "_").replace(os.sep, "_")
    return name.strip(". ") or "env"


def make_run_dir(
    base: str | os.PathLike[str] | None,
    env_id: str,
    algo: str = "spt-dgpq",
    reward: str = "spt",
    seed: int = 0,
) -> Path:
    """Create (if needed) and return a run directory.

    Args:
        base: The directory to use as is; ``None`` names one automatically as
            ``runs/<env-name>__<algo>__<reward>__seed<k>__<YYYYmmdd-HHMMSS>`` where the env
            name is ``env_id`` with ``"/"`` replaced by ``"_"``. If that name is taken (two runs
            in the same second), ``-1``, ``-2``, ... is appended.
        env_id: Gymnasium id of the environment (used for the automatic name only).
        algo: Algorithm tag (automatic name only).
        reward: Reward name (automatic name only).
        seed: Training seed (automatic name only).

    Returns:
        The directory, which exists on return.

    Raises:
        ConfigError: If ``base`` exists and is not a directory, or cannot be created.
    """
    if base is not None:
        path = Path(base)
        if path.exists() and not path.is_dir():
            raise ConfigError(f"--out: {path} exists and is not a directory; pass a directory")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out: cannot create {path} ({exc.strerror or exc})") from None
        return path
    stamp = time.strftime("%Y%m%d-%H%M%S")
    stem = f"{_env_name(env_id)}__{algo}__{reward}__seed{seed}__{stamp}"
    DEFAULT_RUNS_ROOT.mkdir(parents=True, exist_ok=True)
    candidate = DEFAULT_RUNS_ROOT / stem
    k = 0
    while True:
        try:
            candidate.mkdir(parents=False, exist_ok=False)
            return candidate
        except FileExistsError:
            k += 1
            candidate = DEFAULT_RUNS_ROOT / f"{stem}-{k}"
        except OSError as exc:
            raise ConfigError(f"--out: cannot create {candidate} ({exc.strerror or exc})") from None


def _dist_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def package_versions() -> dict[str, Any]:
    """Versions of this package, Python, the platform and the main dependencies.

    Returns:
        A JSON-serialisable dict; a dependency that is not installed maps to ``None``.
    """
    return {
        "spt_dgpq": __version__,
        "spt_dgpq_distribution": _dist_version("spt-dgpq"),
        "python": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "python_executable": sys.executable,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "dependencies": {name: _dist_version(name) for name in _DEPENDENCIES},
    }


def write_run_metadata(run_dir: str | os.PathLike[str], config: dict[str, Any]) -> None:
    """Write ``config.json`` and ``versions.json`` into ``run_dir`` atomically.

    Args:
        run_dir: The run directory (created if missing).
        config: The fully resolved configuration; must be JSON-serialisable.

    Raises:
        ConfigError: If ``config`` is not a dict or not JSON-serialisable.
    """
    if not isinstance(config, dict):
        raise ConfigError(f"config: must be a dict (got {type(config).__name__})")
    try:
        json.dumps(config)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"config: not JSON-serialisable ({exc})") from None
    d = Path(run_dir)
    atomic_write_json(d / CONFIG_FILE, config)
    atomic_write_json(d / VERSIONS_FILE, package_versions())


def read_run_config(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Read the ``config.json`` of a run directory.

    Args:
        run_dir: A directory written by ``spt-dgpq train``.

    Returns:
        The configuration dict.

    Raises:
        ConfigError: If the directory or its ``config.json`` is missing, unreadable or corrupt.
    """
    d = Path(run_dir)
    hint = "pass a directory written by `spt-dgpq train`"
    if not d.is_dir():
        raise ConfigError(f"RUN_DIR: {d} is not a directory; {hint}")
    path = d / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"RUN_DIR: no {CONFIG_FILE} in {d}; {hint}")
    try:
        cfg = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"RUN_DIR: {path} is unreadable or corrupt ({exc}); {hint}") from None
    if not isinstance(cfg, dict):
        raise ConfigError(f"RUN_DIR: {path} does not hold a JSON object; {hint}")
    return cfg
