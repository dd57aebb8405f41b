"""The run-directory schema: file names, provenance, the evaluation-seed rule.

One run directory holds one training run (any entry point: ``spt-dgpq train``, ``sweep``,
``reproduce``, ``case-study``, :func:`~spt_dgpq.pipeline.experiment.run_experiment`):

* ``config.json``: the resolved configuration (:data:`CONFIG_FILE`, with the experiment's
  config hash) and ``versions.json`` (:data:`VERSIONS_FILE`: package, Python, platform and
  dependency versions);
* ``model.zip`` (:data:`MODEL_FILE`), ``progress.csv`` (:data:`PROGRESS_FILE`),
  ``train_stats.json`` (:data:`STATS_FILE`) and, with checkpoints, ``checkpoint.zip``
  (:data:`CHECKPOINT_FILE`);
* ``episodes.csv`` (:data:`EPISODES_FILE`, one row per held-out evaluation episode),
  optionally ``curve.csv`` (:data:`CURVE_FILE`, learning curve) and ``trajectories.json``
  (:data:`TRAJECTORIES_FILE`);
* ``metrics.json`` (:data:`METRICS_FILE`), written last: its presence with the config's hash
  marks the run as finished;
* ``eval/`` (:data:`EVAL_DIR`): what ``spt-dgpq evaluate RUN_DIR`` writes;
* ``.spt-dgpq-run`` (:data:`MARKER_FILE`): written when the directory is created (or claimed
  while empty). A directory is ours only with it: a non-empty directory without it (a user's
  folder) is never written to, and :func:`clear_run_files` removes only the files named here.

Every file is written atomically (:mod:`spt_dgpq._io`).

Held-out evaluation (one rule for every entry point): the starts of training seed ``k`` are
``task.sample_initial(numpy.random.default_rng(EVAL_SEED_OFFSET + k), n)`` (:func:`eval_seed`,
:func:`held_out_starts`), disjoint from the training seeds ``0 .. EVAL_SEED_OFFSET - 1`` and
the same for every method; learning-curve checkpoints use ``2 * EVAL_SEED_OFFSET + k``
(:func:`curve_seed`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray
from spt_dgpq._errors import ConfigError
from spt_dgpq._io import (
    TMP_SUFFIX,
    atomic_write_json,
    atomic_write_text,
    loads_json,
    read_bytes_no_follow,
    remove_stale_tmp,
)
from spt_dgpq._version import __version__
from spt_dgpq.analysis.evaluation import check_episode_memory
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "CERTIFICATE_DIR",
    "CERTIFICATE_FILES",
    "CHECKPOINT_FILE",
    "CONFIG_FILE",
    "CURVE_FILE",
    "DEFAULT_RUNS_ROOT",
    "EPISODES_FILE",
    "EVAL_DIR",
    "EVAL_SEED_OFFSET",
    "MARKER_FILE",
    "MAX_JSON_BYTES",
    "METRICS_FILE",
    "MODEL_FILE",
    "PROGRESS_FILE",
    "QNET_FILE",
    "RUN_FILES",
    "STATS_FILE",
    "TRAJECTORIES_FILE",
    "VERSIONS_FILE",
    "claim_dir",
    "clean_stale_tmp",
    "clear_run_files",
    "curve_seed",
    "eval_seed",
    "held_out_starts",
    "make_run_dir",
    "package_versions",
    "read_json_object",
    "read_metrics",
    "read_run_config",
    "stored_config_hash",
    "trim_progress",
    "valid_counters",
    "write_run_metadata",
]

CONFIG_FILE = "config.json"
VERSIONS_FILE = "versions.json"
MODEL_FILE = "model.zip"
CHECKPOINT_FILE = "checkpoint.zip"
PROGRESS_FILE = "progress.csv"
STATS_FILE = "train_stats.json"
EPISODES_FILE = "episodes.csv"
METRICS_FILE = "metrics.json"
CURVE_FILE = "curve.csv"
TRAJECTORIES_FILE = "trajectories.json"
#: The DQN peer's Q network as plain arrays (:class:`~spt_dgpq.learner.dqn.weights.QNetWeights`).
QNET_FILE = "q_net.npz"
EVAL_DIR = "eval"
#: Where ``spt-dgpq certify RUN_DIR`` writes the run's certificate.
CERTIFICATE_DIR = "certificate"
#: The files of a certificate folder (with its oracle cache).
CERTIFICATE_FILES = (
    "certificate.md",
    "certificate.csv",
    "certificate.json",
    "starts.csv",
    "certificate.png",
    "certificate.svg",
    "oracle.csv",
    "oracle.json",
    "oracle.partial.csv",
    "oracle.partial.json",
)
MARKER_FILE = ".spt-dgpq-run"
#: Every file a run writes (what ``--overwrite`` may remove).
RUN_FILES = (
    CONFIG_FILE,
    VERSIONS_FILE,
    MODEL_FILE,
    CHECKPOINT_FILE,
    PROGRESS_FILE,
    STATS_FILE,
    EPISODES_FILE,
    METRICS_FILE,
    CURVE_FILE,
    TRAJECTORIES_FILE,
    QNET_FILE,
)
#: Largest JSON file of a run directory that is read (``config.json``, ``metrics.json``, ...).
MAX_JSON_BYTES = 64 * 2**20
#: Parent of automatically named run directories (relative to the working directory).
DEFAULT_RUNS_ROOT = Path("runs")
#: Held-out evaluation seeds are ``EVAL_SEED_OFFSET + training seed``.
EVAL_SEED_OFFSET = 1_000_000

_LOCK_NAME = ".spt-dgpq.lock"  # pipeline.lock.LOCK_FILE (a lock alone does not make a dir foreign)
_DEPENDENCIES = ("numpy", "scipy", "gymnasium", "matplotlib", "click", "tqdm", "numba", "ray")


def eval_seed(train_seed: int) -> int:
    """The held-out evaluation seed of a training seed (``EVAL_SEED_OFFSET + train_seed``)."""
    return EVAL_SEED_OFFSET + int(train_seed)


def curve_seed(train_seed: int) -> int:
    """The learning-curve seed of a training seed (``2 * EVAL_SEED_OFFSET + train_seed``)."""
    return 2 * EVAL_SEED_OFFSET + int(train_seed)


def held_out_starts(task: ReachAvoidTask, seed: int, n: int, field: str = "episodes") -> FloatArray:
    """``n`` starts from the task's initial set drawn with ``default_rng(seed)``; ``(n, d)``.

    Raises:
        ConfigError: The ``n`` episodes would not fit the evaluation's memory limit
            (:func:`~spt_dgpq.analysis.evaluation.check_episode_memory`, naming ``field``).
    """
    check_episode_memory(n, task.dim, field)  # before anything is drawn
    starts = task.sample_initial(np.random.default_rng(seed), n)
    out: FloatArray = np.asarray(starts, dtype=np.float64).reshape(n, task.dim)
    return out


def _env_name(env_id: str) -> str:
    """File-system friendly form of an env id (``"/"`` and other separators become ``"_"``)."""
    name = env_id.replace("/", "_").replace("\\", "_").replace(os.sep, "_")
    return name.strip(". ") or "env"


def _is_legacy_run_dir(path: Path) -> bool:
    """A run directory of 0.1.0 (no marker yet): our config.json and only our files."""
    cfg = read_json_object(path / CONFIG_FILE)
    if cfg is None or "spt_dgpq_version" not in cfg:
        return False
    ours = set(RUN_FILES) | {EVAL_DIR, f"{EVAL_DIR}-lower", f"{EVAL_DIR}-optimistic"}
    return all(p.name in ours or p.name.startswith(".") for p in path.iterdir())


def _claim_leftover(name: str) -> bool:
    """Whether ``name`` is what a claim leaves before the marker exists.

    The writer lock, and the temporary file of a marker write that a kill interrupted (a
    ``.spt-dgpq-run.<random>.tmp``; :func:`clean_stale_tmp` removes it under the lock): neither
    makes the directory someone else's.
    """
    if name == _LOCK_NAME:
        return True
    temps = (f".{MARKER_FILE}.", f"{_LOCK_NAME}.")  # a marker's, or a lock's being created
    return name.startswith(temps) and name.endswith(TMP_SUFFIX)


def claim_dir(path: str | os.PathLike[str], field: str = "--out") -> Path:
    """Create ``path`` (and its parents) as our directory, or check that it already is ours.

    A missing or empty directory is claimed (:data:`MARKER_FILE` is written); an existing one
    must carry the marker (or be a run directory of 0.1.0, which is then marked).

    Args:
        path: The directory.
        field: The argument that named it, for error messages.

    Returns:
        The directory.

    Raises:
        ConfigError: ``path`` is empty (``""``), a file, a symlink, a non-empty directory
            that is not ours, or cannot be created.
    """
    if str(path) == "":
        raise ConfigError(f"{field}: must not be empty; pass a directory such as runs/dc0")
    p = Path(path)
    if p.is_symlink():
        raise ConfigError(f"{field}: {p} is a symbolic link; pass a real directory")
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{field}: {p} exists and is not a directory; pass a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{field}: cannot create {p} ({exc.strerror or exc})") from None
    marker = p / MARKER_FILE
    if _is_ours(marker):
        return p
    foreign = any(not _claim_leftover(c.name) for c in p.iterdir())
    if foreign and not _is_ours(marker) and not _is_legacy_run_dir(p):  # (claimed meanwhile?)
        raise ConfigError(
            f"{field}: {p} is not empty and was not made by spt-dgpq (no {MARKER_FILE}); "
            "pass a new or empty directory"
        )
    try:
        atomic_write_text(marker, f"spt-dgpq {__version__}\n")
    except FileNotFoundError:  # a concurrent claimer, now the writer, cleaned our temporary
        if not _is_ours(marker):
            raise
    return p


def _is_ours(marker: Path) -> bool:
    return marker.is_file() and not marker.is_symlink()


def clear_run_files(run_dir: str | os.PathLike[str]) -> None:
    """Remove the files of a previous run from one of our run directories (``--overwrite``).

    Only the names in :data:`RUN_FILES`, the ``eval`` folders' files and the certificate's
    (:data:`CERTIFICATE_FILES`) are removed; anything
    else (a user's file) stays. Symbolic links are removed, never followed.
    """
    d = Path(run_dir)
    for name in RUN_FILES:
        (d / name).unlink(missing_ok=True)
    for sub in (EVAL_DIR, f"{EVAL_DIR}-lower", f"{EVAL_DIR}-optimistic"):
        e = d / sub
        if e.is_symlink():
            e.unlink()
        elif e.is_dir():
            for name in (METRICS_FILE, EPISODES_FILE):
                (e / name).unlink(missing_ok=True)
    c = d / CERTIFICATE_DIR
    if c.is_symlink():
        c.unlink()
    elif c.is_dir():
        for name in CERTIFICATE_FILES:
            (c / name).unlink(missing_ok=True)


def clean_stale_tmp(run_dir: str | os.PathLike[str]) -> list[Path]:
    """Delete the temporary files that a killed writer left in a run directory of ours.

    Only ``.<name>.<random>.tmp`` files of the names in :data:`RUN_FILES` (and of
    :data:`MARKER_FILE` and the ``eval`` folders' files) are removed; call it only while
    holding the directory's writer lock (a live writer's temporary file is never touched).

    Returns:
        The removed files.
    """
    d = Path(run_dir)
    removed = remove_stale_tmp(d, (*RUN_FILES, MARKER_FILE))
    for sub in (EVAL_DIR, f"{EVAL_DIR}-lower", f"{EVAL_DIR}-optimistic"):
        e = d / sub
        if e.is_dir() and not e.is_symlink():
            removed += remove_stale_tmp(e, (METRICS_FILE, EPISODES_FILE))
    return removed


def make_run_dir(
    base: str | os.PathLike[str] | None,
    env_id: str,
    algo: str = "spt-dgpq",
    reward: str = "spt",
    seed: int = 0,
    field: str = "--out",
) -> Path:
    """Create (if needed) and return a run directory, claimed as ours (:func:`claim_dir`).

    Args:
        base: The directory to use as is; ``None`` names one automatically as
            ``runs/<env-name>__<algo>__<reward>__seed<k>__<YYYYmmdd-HHMMSS>`` where the env
            name is ``env_id`` with ``"/"`` replaced by ``"_"``. If that name is taken (two runs
            in the same second), ``-1``, ``-2``, ... is appended.
        env_id: Gymnasium id of the environment (used for the automatic name only).
        algo: Algorithm tag (automatic name only).
        reward: Reward name (automatic name only).
        seed: Training seed (automatic name only).
        field: The argument that named ``base``, for error messages.

    Returns:
        The directory, which exists on return.

    Raises:
        ConfigError: ``base`` is not usable (see :func:`claim_dir`).
    """
    if base is not None:
        return claim_dir(base, field)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    stem = f"{_env_name(env_id)}__{algo}__{reward}__seed{seed}__{stamp}"
    DEFAULT_RUNS_ROOT.mkdir(parents=True, exist_ok=True)
    candidate = DEFAULT_RUNS_ROOT / stem
    k = 0
    while True:
        try:
            candidate.mkdir(parents=False, exist_ok=False)
            return claim_dir(candidate, field)
        except FileExistsError:
            k += 1
            candidate = DEFAULT_RUNS_ROOT / f"{stem}-{k}"
        except OSError as exc:
            raise ConfigError(
                f"{field}: cannot create {candidate} ({exc.strerror or exc})"
            ) from None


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


def read_json_object(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The JSON object in ``path``, or ``None`` if missing, unreadable or not an object.

    A symlink and a file over :data:`MAX_JSON_BYTES` count as unreadable.
    """
    try:
        data = _read_json(path)
    except (OSError, ConfigError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def stored_config_hash(run_dir: Path) -> str | None:
    """The ``config_hash`` in ``run_dir/config.json`` (``None``: no readable one)."""
    data = read_json_object(run_dir / CONFIG_FILE)
    h = data.get("config_hash") if data is not None else None
    return h if isinstance(h, str) else None


def _read_json(path: str | os.PathLike[str]) -> Any:
    """The JSON in ``path``, never via a link, size- and nesting-limited (ConfigError else)."""
    return loads_json(read_bytes_no_follow(path, MAX_JSON_BYTES).decode("utf-8"), str(path))


def read_metrics(run_dir: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The ``metrics.json`` of a run directory, or ``None`` if missing or unreadable."""
    return read_json_object(Path(run_dir) / METRICS_FILE)


#: The counters of ``metrics.json`` ``train`` that every learner's stats have: integers.
_SHARED_COUNTERS = (
    "timesteps",
    "episodes",
    "successes",
    "collisions",
    "non_finite",
    "out_of_bounds",
)
#: The size counters a learner adds to ``metrics.json`` (``size_counters()``): integers or null.
_SIZE_COUNTERS = ("table_size", "gp_basis_total", "samples")
_MAX_COUNT = 2**63  # no run counts this far (and a float of any smaller count is finite)


def _count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < _MAX_COUNT


def _amount(value: object) -> bool:
    """A count, or a finite float >= 0 (what JSON reads back: ``int`` or ``float``)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return _count(value)
    return isinstance(value, float) and math.isfinite(value) and value >= 0


def valid_counters(metrics: dict[str, Any]) -> bool:
    """Whether the training counters of a ``metrics.json`` record are ones a run writes.

    ``train`` is an object of numbers >= 0 (finite; the counters every learner has are
    integers; ``{}`` for the DQN peer) and the size counters (``table_size``,
    ``gp_basis_total``, ``samples``) are null or integers >= 0 where present; ``run_info``'s
    ``train_s`` (and ``train_cpu_s`` and ``compile_s`` where present and not null) are numbers
    >= 0. A record that is not is
    corrupt: the readers redo the run, never tabulate it.
    """
    train = metrics.get("train")
    if not isinstance(train, dict) or not all(_amount(v) for v in train.values()):
        return False
    if not all(_count(train[k]) for k in _SHARED_COUNTERS if k in train):
        return False
    if not all(metrics.get(k) is None or _count(metrics[k]) for k in _SIZE_COUNTERS):
        return False
    info = metrics.get("run_info")  # the timings the tables show
    if not isinstance(info, dict) or not _amount(info.get("train_s")):
        return False
    return all(info.get(k) is None or _amount(info[k]) for k in ("train_cpu_s", "compile_s"))


def read_run_config(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Read the ``config.json`` of a run directory.

    Args:
        run_dir: A directory written by ``spt-dgpq train`` (or any other entry point).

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
    if not path.is_file() and not path.is_symlink():
        raise ConfigError(f"RUN_DIR: no {CONFIG_FILE} in {d}; {hint}")
    try:
        cfg = _read_json(path)
    except ConfigError as exc:
        raise ConfigError(f"RUN_DIR: {exc}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        why = " ".join(str(exc).split())
        raise ConfigError(f"RUN_DIR: {path} is unreadable or corrupt ({why}); {hint}") from None
    if not isinstance(cfg, dict):
        raise ConfigError(f"RUN_DIR: {path} does not hold a JSON object; {hint}")
    return cfg


def trim_progress(path: str | os.PathLike[str], upto: int) -> None:
    """Keep the ``progress.csv`` rows up to step ``upto`` (the rest is redone on resume).

    Args:
        path: The ``progress.csv`` file (nothing happens if it is missing).
        upto: Last step to keep (the checkpoint's step).
    """
    path = Path(path)
    if not path.is_file() or path.is_symlink():
        return  # (a link is never read; the log writer refuses it with a message)
    try:
        text = read_bytes_no_follow(path, 2**40).decode("utf-8")
        rows = list(csv.reader(text.splitlines()))
    except (OSError, ConfigError, UnicodeDecodeError, csv.Error):
        rows = []
    header = rows[0] if rows else []
    if "time/timesteps" not in header:
        atomic_write_text(path, "")
        return
    col = header.index("time/timesteps")
    keep = []
    for row in rows[1:]:
        try:
            if len(row) == len(header) and int(row[col]) <= upto:
                keep.append(row)
        except ValueError:
            continue
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(header)
    w.writerows(keep)
    atomic_write_text(path, buf.getvalue())
