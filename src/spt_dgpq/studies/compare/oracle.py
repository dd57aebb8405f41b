"""The exact oracle's part of ``spt-dgpq compare``: optima of a seed's held-out starts, cached.

``OUT/oracle/seed<k>.csv|json`` hold the optima of the held-out starts of training seed ``k``
(:func:`~spt_dgpq.pipeline.rundir.held_out_starts` with ``eval_seed(k)``) under the settings
that made them (node budget, wall-clock budget, grid fallback); an interrupted seed continues
from ``seed<k>.partial.csv`` (saved every 50 starts). A seed cached by a version without the
wall-clock budget and the grid fallback is reused when every start in it is decided (proved
or infeasible): neither setting can improve such a row.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

from spt_dgpq._io import atomic_write_json
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.pipeline.rundir import eval_seed, held_out_starts
from spt_dgpq.studies.oracle_cache import cached_rows, solve_cached

__all__ = ["OracleSettings", "cached_oracle", "oracle_one"]


class OracleSettings(Protocol):
    """What the oracle of a comparison depends on (a ``CompareConfig`` satisfies it)."""

    @property
    def env_id(self) -> str:
        """The registered env id of the task."""

    @property
    def env_kwargs(self) -> Any:
        """Its keyword arguments."""

    @property
    def starts(self) -> int:
        """Held-out starts per seed."""

    @property
    def max_nodes(self) -> int:
        """The oracle's node budget per start."""

    @property
    def oracle_seconds(self) -> float | None:
        """The oracle's wall-clock budget per start (seconds; ``None``: none)."""

    @property
    def oracle_grid(self) -> bool:
        """Whether unproved starts of a black-box plant get the grid solver's answer."""


def _legacy_key(cfg: OracleSettings, seed: int) -> dict[str, Any]:
    """The key of a version without the wall-clock budget and the grid fallback."""
    return {
        "env_id": cfg.env_id,
        "env_kwargs": cfg.env_kwargs,
        "seed": seed,
        "starts": cfg.starts,
        "max_nodes": cfg.max_nodes,
    }


def _oracle_key(cfg: OracleSettings, seed: int) -> dict[str, Any]:
    return {
        **_legacy_key(cfg, seed),
        "oracle_seconds": cfg.oracle_seconds,
        "oracle_grid": cfg.oracle_grid,
    }


def cached_oracle(cfg: OracleSettings, seed: int, out: Path) -> dict[str, Any] | None:
    """The cached oracle result of ``seed`` if it was computed with these settings.

    A cache under the older key (no wall-clock budget, no grid fallback) counts when every
    start in it is decided.
    """
    stem = out / "oracle" / f"seed{seed}"
    hit = cached_rows(stem, _oracle_key(cfg, seed), cfg.starts)
    if hit is None:
        old = cached_rows(stem, _legacy_key(cfg, seed), cfg.starts)
        if old is not None and all(r["status"] in ("proved", "infeasible") for r in old["rows"]):
            hit = old
    if hit is not None:
        hit["summary"].pop("jobs", None)
        hit["summary"]["eval_seed"] = eval_seed(seed)
    return hit


def oracle_one(cfg: OracleSettings, seed: int, out: Path) -> dict[str, Any]:
    """Exact optima of the held-out starts of ``seed`` (a pool task), cached in ``OUT/oracle``.

    The starts are solved in chunks of 50; after each chunk the rows so far are saved
    (``seed<k>.partial.csv``), so a killed run continues where it stopped.
    """
    hit = cached_oracle(cfg, seed, out)
    if hit is not None:
        return hit
    env = make_env(cfg.env_id, "spt", cfg.env_kwargs)
    try:
        inner = env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        starts = held_out_starts(inner.task, eval_seed(seed), cfg.starts)
        stem = out / "oracle" / f"seed{seed}"
        res = solve_cached(
            inner,
            starts,
            _oracle_key(cfg, seed),
            stem,
            cfg.max_nodes,
            max_seconds=cfg.oracle_seconds,
            grid=cfg.oracle_grid,
        )
    finally:
        env.close()
    res["summary"].pop("jobs", None)
    res["summary"]["eval_seed"] = eval_seed(seed)
    atomic_write_json(
        out / "oracle" / f"seed{seed}.json",
        {"key": _oracle_key(cfg, seed), "summary": res["summary"]},
    )
    return res
