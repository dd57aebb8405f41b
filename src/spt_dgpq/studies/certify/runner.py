"""Certify the controller of a run directory (``spt-dgpq certify RUN_DIR``): :func:`certify_run`.

Any run of ours certifies: SPT-CPACE, SPT-DGPQ, the paper's DGPQ (their ``model.zip``, checked
against the run's identity) and the DQN peer (its Q network as plain arrays,
``q_net.npz``; SB3's pickled ``model.zip`` is never loaded). The certificate is written under
the run directory's writer lock into ``RUN_DIR/certificate/`` (or a directory of ours given as
``out``); the oracle's answers are cached there (``oracle.csv|json``, keyed on the task, the
start stream and the node budget), so a second certificate of the same task and starts
reuses them, as does a run whose certificate is asked for with ``oracle_from`` pointing to
another run's folder.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spt_dgpq._checks import FloatArray
from spt_dgpq._errors import ConfigError
from spt_dgpq._io import real_dir
from spt_dgpq.analysis.evaluation import Policy, check_episode_memory
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.dqn.weights import QNetWeights
from spt_dgpq.learner.registry import learner_spec
from spt_dgpq.oracle.api import check_start_count
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.evaluate import load_run_model
from spt_dgpq.pipeline.experiment import config_from_record
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import (
    CERTIFICATE_DIR,
    MODEL_FILE,
    QNET_FILE,
    claim_dir,
    read_run_config,
)
from spt_dgpq.studies.certify.certificate import (
    CERTIFY_STREAM,
    Certificate,
    CertifyConfig,
    certify_policy,
)
from spt_dgpq.studies.certify.report import write_certificate
from spt_dgpq.studies.oracle_cache import cached_rows, solve_cached

__all__ = ["CertifyReport", "certify_run", "load_run_policy", "run_label"]


@dataclass(frozen=True)
class CertifyReport:
    """What :func:`certify_run` did.

    Attributes:
        certificate: The certificate.
        label: The learner's name (``"SPT-CPACE"``, ...).
        config: The run's experiment.
        out_dir: Where the files were written.
        files: The written files.
        oracle_reused: Whether the oracle's answers came from a cache.
    """

    certificate: Certificate
    label: str
    config: ExperimentConfig
    out_dir: Path
    files: list[Path]
    oracle_reused: bool


def _linked(path: Path) -> None:
    if path.is_symlink():
        raise ConfigError(f"RUN_DIR: {path} is a symbolic link; links are never followed")


def run_label(cfg: ExperimentConfig) -> str:
    """The name of the learner variant a run trained (``"DGPQ (paper)"``, ``"SPT-CPACE"``).

    The variant whose settings the run's learner settings contain, the most specific first;
    the learner's own label if none does.
    """
    spec = learner_spec(cfg.resolved_algo)
    fits = [v for v in spec.variants if v.settings.items() <= dict(cfg.learner).items()]
    if not fits:
        return spec.label
    best = max(fits, key=lambda v: len(v.settings))
    return best.label.replace(" (default)", "")


def load_run_policy(
    run_dir: Path, check_config: Callable[[ExperimentConfig], None] | None = None
) -> tuple[Policy, Any, ExperimentConfig, str]:
    """The trained controller of ``run_dir``, its env, its experiment and its learner's name.

    Raises:
        ConfigError: Not a finished run of ours, another run's model, or a DQN run without
            ``q_net.npz`` (one line each).
    """
    stored = read_run_config(run_dir)
    cfg = config_from_record(stored)
    if check_config is not None:
        check_config(cfg)
    spec = learner_spec(cfg.resolved_algo)
    path = run_dir / (MODEL_FILE if spec.cls is not None else QNET_FILE)
    _linked(path)
    if not path.is_file():
        raise ConfigError(
            f"RUN_DIR: no {path.name} in {run_dir}; the training did not finish"
            + ("" if spec.cls is not None else " or was made before DQN weights were kept")
            + ", re-run it"
        )
    env, reference = cfg.build()
    try:
        if spec.cls is None:
            return QNetWeights.load(path), env, cfg, run_label(cfg)
        agent = load_run_model(path, spec.cls, env, reference, cfg, stored.get("run_id"))
    except BaseException:
        env.close()
        raise
    return agent, env, cfg, run_label(cfg)


def _oracle_key(cfg: ExperimentConfig, c: CertifyConfig, starts: FloatArray) -> dict[str, Any]:
    return {
        "env_id": cfg.env_id,
        "env_kwargs": json.loads(json.dumps(cfg.env_kwargs, sort_keys=True, default=str)),
        "stream": CERTIFY_STREAM,
        "seed": c.seed,
        "n": c.n,
        "max_nodes": c.max_nodes,
        "starts_sha256": hashlib.sha256(starts.tobytes()).hexdigest(),
    }


def _solver(
    cfg: ExperimentConfig, c: CertifyConfig, stem: Path, others: Sequence[Path], used: list[bool]
) -> Callable[[ReachAvoidEnv, FloatArray], list[dict[str, Any]]]:
    def solve(inner: ReachAvoidEnv, starts: FloatArray) -> list[dict[str, Any]]:
        key = _oracle_key(cfg, c, starts)
        for other in [stem, *others]:
            hit = cached_rows(other, key, c.n)
            if hit is not None:
                used.append(True)
                rows: list[dict[str, Any]] = hit["rows"]
                return rows
        res = solve_cached(inner, starts, key, stem, c.max_nodes, c.jobs)
        return list(res["rows"])

    return solve


def certify_run(
    run_dir: str | Path,
    cfg: CertifyConfig | None = None,
    out: str | Path | None = None,
    check_config: Callable[[ExperimentConfig], None] | None = None,
    oracle_from: Sequence[str | Path] = (),
) -> CertifyReport:
    """Certify the controller of ``run_dir`` and write the certificate.

    Args:
        run_dir: A run directory of ours (``spt-dgpq train``, ``compare``, ``sweep``, ...).
        cfg: The certificate's settings (default :class:`CertifyConfig`).
        out: Output directory (``None``: ``RUN_DIR/certificate``); must be new, empty or ours.
        check_config: Called with the run's experiment before anything is built (the CLI
            checks ``--task FILE`` there).
        oracle_from: Other certificate folders whose cached oracle answers may be reused
            (used only when their key, which fixes the task and the starts, matches).

    Returns:
        A :class:`CertifyReport`.

    Raises:
        ConfigError: Bad settings, not a run of ours, or an unusable output directory.
    """
    c = cfg or CertifyConfig()
    d = Path(run_dir)
    if d.is_symlink() or not d.is_dir():
        raise ConfigError(f"RUN_DIR: {d} is not a run directory (no such directory)")
    policy, env, ecfg, label = load_run_policy(d, check_config)  # reads; writes nothing
    try:
        inner = env.unwrapped
        check_start_count(c.n, inner.task.dim, "n")  # refused before any directory is touched
        check_episode_memory(c.n, inner.task.dim, "n")
        claim_dir(d, "RUN_DIR")
        target = d / CERTIFICATE_DIR if out is None else Path(out)
        lock_dir = d if out is None else claim_dir(target, "--out")
    except BaseException:
        env.close()
        raise
    try:
        with writer_lock(lock_dir, "spt-dgpq certify", "RUN_DIR" if out is None else "--out"):
            real_dir(target)  # never through a link planted as certificate/
            target.mkdir(exist_ok=True)
            used: list[bool] = []
            stems = [Path(o) / "oracle" for o in oracle_from]
            solve = _solver(ecfg, c, target / "oracle", stems, used)
            cert = certify_policy(policy, env, c, solve)
            extra = {"run_dir": str(d), "learner": label, "algo": ecfg.resolved_algo}
            title = f"{label} on {ecfg.env_id} (seed {ecfg.seed})"
            files = write_certificate(cert, target, title, extra)
    finally:
        env.close()
    return CertifyReport(cert, label, ecfg, target, files, bool(used))
