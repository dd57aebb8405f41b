"""The exact oracle's part of ``spt-dgpq compare``: optima of a seed's held-out starts, cached.

``OUT/oracle/seed<k>.csv|json`` hold the optima of the held-out starts of training seed ``k``
(:func:`~spt_dgpq.pipeline.rundir.held_out_starts` with ``eval_seed(k)``) under the settings
that made them; an interrupted seed continues from ``seed<k>.partial.csv`` (saved every 50
starts).
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any, Protocol

from spt_dgpq._io import atomic_write_json, atomic_write_text
from spt_dgpq.envs.factory import make_env
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.oracle import min_reach_times
from spt_dgpq.pipeline.rundir import eval_seed, held_out_starts, read_json_object
from spt_dgpq.studies.oracle_run import csv_text, oracle_rows, summarize_rows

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


def _oracle_key(cfg: OracleSettings, seed: int) -> dict[str, Any]:
    return {
        "env_id": cfg.env_id,
        "env_kwargs": cfg.env_kwargs,
        "seed": seed,
        "starts": cfg.starts,
        "max_nodes": cfg.max_nodes,
    }


def _oracle_row(k: int, r: dict[str, str]) -> dict[str, Any]:
    """One cached row, checked (``ValueError`` for anything a solve cannot have written)."""
    row: dict[str, Any] = {
        **r,
        "start": int(r["start"]),
        "optimal": None if r["optimal"] == "" else int(r["optimal"]),
        "proved": {"True": True, "False": False}[r["proved"]],
        "lower_bound": int(r["lower_bound"]),
        "nodes": int(r["nodes"]),
    }
    opt, lower = row["optimal"], row["lower_bound"]
    if row["start"] != k or row["nodes"] < 0 or lower < 0:
        raise ValueError(f"row {k}")
    if opt is not None and (opt < max(lower, 0) or (row["proved"] and opt != lower)):
        raise ValueError(f"row {k}: optimum {opt} against lower bound {lower}")
    return row


def _read_oracle_csv(path: Path) -> list[dict[str, Any]] | None:
    """The cached rows of a seed, or ``None`` (missing, or not what a solve writes: redone)."""
    try:
        rows = list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))
        return [_oracle_row(k, r) for k, r in enumerate(rows)]
    except (OSError, UnicodeDecodeError, KeyError, ValueError):
        return None


def cached_oracle(cfg: OracleSettings, seed: int, out: Path) -> dict[str, Any] | None:
    """The cached oracle result of ``seed`` if it was computed with these settings."""
    meta = read_json_object(out / "oracle" / f"seed{seed}.json")
    if meta is None or meta.get("key") != json.loads(json.dumps(_oracle_key(cfg, seed))):
        return None
    rows = _read_oracle_csv(out / "oracle" / f"seed{seed}.csv")
    if rows is None or len(rows) != cfg.starts:
        return None
    return {"rows": rows, "summary": meta["summary"]}


_ORACLE_CHUNK = 50  # starts solved between two saves of a seed's partial oracle results


def _read_partial(cfg: OracleSettings, seed: int, out: Path) -> tuple[list[dict[str, Any]], float]:
    """The saved first starts of an interrupted oracle seed (same settings) and their wall s."""
    meta = read_json_object(out / "oracle" / f"seed{seed}.partial.json")
    if meta is None or meta.get("key") != json.loads(json.dumps(_oracle_key(cfg, seed))):
        return [], 0.0
    rows = _read_oracle_csv(out / "oracle" / f"seed{seed}.partial.csv")
    if rows is None or len(rows) != meta.get("done") or len(rows) > cfg.starts:
        return [], 0.0
    return rows, float(meta.get("wall_s", 0.0))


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
        rows, wall = _read_partial(cfg, seed, out)
        done = [" ".join(repr(float(v)) for v in x) for x in starts[: len(rows)]]
        if [r["x0"] for r in rows] != done:  # other starts (cannot happen with the same key)
            rows, wall = [], 0.0
        while len(rows) < cfg.starts:
            lo, hi = len(rows), min(cfg.starts, len(rows) + _ORACLE_CHUNK)
            t0 = time.perf_counter()
            results = min_reach_times(inner, starts[lo:hi], jobs=1, max_nodes=cfg.max_nodes)
            wall += time.perf_counter() - t0
            chunk = oracle_rows(starts[lo:hi], results)
            rows += [{**r, "start": lo + i} for i, r in enumerate(chunk)]
            if len(rows) < cfg.starts:
                atomic_write_text(out / "oracle" / f"seed{seed}.partial.csv", csv_text(rows))
                atomic_write_json(
                    out / "oracle" / f"seed{seed}.partial.json",
                    {"key": _oracle_key(cfg, seed), "done": len(rows), "wall_s": wall},
                )
    finally:
        env.close()
    summary = {**summarize_rows(rows), "wall_s": round(wall, 3), "eval_seed": eval_seed(seed)}
    atomic_write_text(out / "oracle" / f"seed{seed}.csv", csv_text(rows))
    atomic_write_json(
        out / "oracle" / f"seed{seed}.json", {"key": _oracle_key(cfg, seed), "summary": summary}
    )
    for suffix in ("partial.csv", "partial.json"):
        (out / "oracle" / f"seed{seed}.{suffix}").unlink(missing_ok=True)
    return {"rows": rows, "summary": summary}
