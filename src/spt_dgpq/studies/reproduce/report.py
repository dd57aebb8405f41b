"""Aggregation of reproduction runs: Table II in Markdown and CSV."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from spt_dgpq.studies.reproduce.config import ReproduceConfig
from spt_dgpq.studies.reproduce.paper import BENCHMARK_TITLES, METHODS, PAPER_TABLE2

__all__ = ["format_table2", "summarize", "table2_csv", "table2_notes"]

#: Table columns: (key, header, metrics key, factor, decimals, better).
_COLUMNS: tuple[tuple[str, str, str, float, int, str], ...] = (
    ("success", "Success %", "success_rate", 100.0, 1, "max"),
    ("collision", "Collision %", "collision_rate", 100.0, 1, "min"),
    ("stable", "Stable %", "stable_rate", 100.0, 1, "max"),
    ("time", "Time", "mean_reach_time", 1.0, 2, "min"),
    ("train_s", "Train s", "train_time_s", 1.0, 1, "min"),
)


def _stats(values: Sequence[float]) -> dict[str, float | int | None]:
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if arr.size == 0:
        return {"mean": None, "std": None, "n": 0}
    std = float(arr.std(ddof=1)) if arr.size > 1 else None
    return {"mean": float(arr.mean()), "std": std, "n": int(arr.size)}


def summarize(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """Mean and sample std over seeds per benchmark and method.

    Args:
        runs: Per-run rows (:func:`~spt_dgpq.studies.reproduce.runner.run_one` results).

    Returns:
        ``summary[benchmark][method][column] = {"mean", "std", "n"}`` with rates in % and
        ``std`` ``None`` for a single seed; columns are ``success``, ``collision``,
        ``stable`` (only where measured), ``time``, ``train_s`` (wall-clock) and
        ``train_cpu_s`` (CPU seconds of the training process; not in the Markdown table).
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault((r["benchmark"], r["method"]), []).append(r)
    for (bench, method), rs in groups.items():
        cell: dict[str, Any] = {}
        for key, _h, metric, factor, _d, _b in _COLUMNS:
            vals = [r.get(metric) for r in rs]
            if key == "stable" and all(v is None for v in vals):
                continue
            cell[key] = _stats([factor * float(v) for v in vals if v is not None])
        cpu = [r.get("train_cpu_s") for r in rs]
        cell["train_cpu_s"] = _stats([float(v) for v in cpu if v is not None])
        cell["n_seeds"] = len(rs)
        out.setdefault(bench, {})[method] = cell
    return out


def _columns_for(bench: str, summary: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    has_stable = bench in PAPER_TABLE2 and "stable" in next(iter(PAPER_TABLE2[bench].values()))
    has_stable = has_stable or any("stable" in c for c in summary.get(bench, {}).values())
    return [c[0] for c in _COLUMNS if c[0] != "stable" or has_stable]


def _fmt(stat: dict[str, Any] | None, decimals: int, bold: bool = False) -> str:
    if stat is None or stat.get("mean") is None:
        return "–"
    text = f"{stat['mean']:.{decimals}f}"
    if stat.get("std") is not None:
        text += f" ± {stat['std']:.{decimals}f}"
    return f"**{text}**" if bold else text


def _best(values: list[float | None], better: str) -> float | None:
    vals = [v for v in values if v is not None]
    if len(vals) < 2 or min(vals) == max(vals):
        return None
    return max(vals) if better == "max" else min(vals)


def format_table2(
    summary: dict[str, dict[str, dict[str, Any]]],
    benchmarks: Sequence[str],
    methods: Sequence[str],
    notes: Sequence[str] = (),
    paper: bool = True,
) -> str:
    """Markdown in the paper's Table II layout.

    Rows are methods (each followed by the paper's row for it, when the paper has one), column
    groups are benchmarks with Success %, Collision %, (Stable % for the pendulum), Time (mean
    reach time in steps, failures counting ``T + 1``) and Train s (training wall-clock
    seconds). Cells are ``mean ± std`` over seeds; the best of our rows in a column is bold.

    Args:
        summary: :func:`summarize` output.
        benchmarks: Column groups, in order.
        methods: Rows, in order.
        notes: Lines appended under the table.
        paper: Add the paper's reference rows.

    Returns:
        The Markdown text (ends with a newline).
    """
    spec = {c[0]: c for c in _COLUMNS}
    cols = {b: _columns_for(b, summary) for b in benchmarks}
    group = [
        "",
        *[x for b in benchmarks for x in [BENCHMARK_TITLES.get(b, b)] + [""] * (len(cols[b]) - 1)],
    ]
    lines = ["| " + " | ".join(group) + " |"]
    lines.append("|" + "|".join([":---", *["---:"] * (len(group) - 1)]) + "|")
    sub = ["**Method**", *[f"**{spec[c][1]}**" for b in benchmarks for c in cols[b]]]
    lines.append("| " + " | ".join(sub) + " |")
    best: dict[tuple[str, str], float | None] = {}
    for b in benchmarks:
        for c in cols[b]:
            vals = [summary.get(b, {}).get(m, {}).get(c, {}).get("mean") for m in methods]
            best[(b, c)] = _best(vals, spec[c][5])
    for m in methods:
        info = METHODS[m]
        row = [info.label]
        for b in benchmarks:
            cell = summary.get(b, {}).get(m, {})
            for c in cols[b]:
                stat = cell.get(c)
                top = best[(b, c)]
                is_best = stat is not None and top is not None and stat.get("mean") == top
                row.append(_fmt(stat, spec[c][4], bold=is_best))
        lines.append("| " + " | ".join(row) + " |")
        if paper and info.paper_key is not None:
            prow = [f"*{info.label} (paper)*"]
            any_value = False
            for b in benchmarks:
                ref = PAPER_TABLE2.get(b, {}).get(info.paper_key, {})
                for c in cols[b]:
                    if c in ref:
                        any_value = True
                        prow.append(f"*{ref[c]:.{spec[c][4]}f}*")
                    else:
                        prow.append("–")
            if any_value:
                lines.append("| " + " | ".join(prow) + " |")
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + "\n".join(notes) + "\n"
    return text


def table2_csv(
    summary: dict[str, dict[str, dict[str, Any]]], benchmarks: Sequence[str], methods: Sequence[str]
) -> str:
    """Table II as CSV: one row per benchmark and method, plus the paper's rows."""
    buf = io.StringIO()
    w = csv.writer(buf)
    keys = [c[0] for c in _COLUMNS] + ["train_cpu_s"]
    w.writerow(
        ["benchmark", "method", "label", "source", "n_seeds"]
        + [f"{k}_{s}" for k in keys for s in ("mean", "std")]
    )

    def num(v: Any) -> str:
        return "" if v is None else repr(float(v))

    for b in benchmarks:
        for m in methods:
            cell = summary.get(b, {}).get(m)
            if cell is None:
                continue
            row = [b, m, METHODS[m].label, "ours", cell.get("n_seeds", 0)]
            for k in keys:
                st = cell.get(k) or {}
                row += [num(st.get("mean")), num(st.get("std"))]
            w.writerow(row)
            key = METHODS[m].paper_key
            ref = PAPER_TABLE2.get(b, {}).get(key or "", {})
            if ref:
                prow: list[Any] = [b, m, METHODS[m].label, "paper", ""]
                for k in keys:
                    prow += [num(ref.get(k)), ""]
                w.writerow(prow)
    return buf.getvalue()


def table2_notes(
    config: ReproduceConfig,
    methods: Sequence[str],
    runs: Sequence[dict[str, Any]],
    skipped_methods: Sequence[str],
    precompile_s: float = 0.0,
) -> list[str]:
    """The explanatory lines printed under the table.

    ``precompile_s``: the seconds spent compiling SPT-CPACE's kernels ahead of the runs.
    """
    seeds = config.training_seeds
    horizons: dict[str, Any] = {}
    for r in runs:
        horizons.setdefault(r["benchmark"], r.get("horizon"))
    hz = ", ".join(f"{BENCHMARK_TITLES.get(b, b)} T = {horizons.get(b)}" for b in config.benchmarks)
    lines = [
        f"Mean ± sample std over {len(seeds)} training seed(s) ({seeds[0]}..{seeds[-1]}); "
        f"{config.steps:,} training steps per run; {config.eval_episodes:,} held-out "
        f"evaluation starts per run (seed {config.eval_seed_offset:_} + training seed, the same "
        "starts for every method).",
        "Success, Collision and Stable in %; Time = mean reach time in steps over all "
        "episodes, failures counting T + 1; Train s = training wall-clock seconds of one run "
        "(one process per run, learning-curve checkpoints and compilation excluded). Bold: "
        "best of our rows.",
        f"Horizons: {hz}. The pendulum uses the feasible variant (T = 30; the paper's T = 20 "
        "from theta0 = pi/4 is unreachable, see docs/benchmarks.md), so its row is not like "
        "for like with the paper's.",
        "Italic rows: the paper's Table II (no training times reported).",
    ]
    compiled = [float(r["compile_time_s"]) for r in runs if r.get("compile_time_s") is not None]
    if compiled:
        ahead = (
            f", and {precompile_s:.1f} s compiling SPT-CPACE's kernels ahead of the runs in two "
            "workers at once"
            if precompile_s > 0
            else ""
        )
        lines.append(
            f"Compilation: {sum(compiled):.1f} s over the {len(compiled)} run(s){ahead}, in no "
            "Train s (numba compiles the kernels after an install and loads them from its "
            "cache later: well under a second per run)."
        )
    if "spt-cpace" in methods:
        lines.append(
            "SPT-CPACE (default): the library's default learner (spt_dgpq.SPTCPace, SPT reward, "
            "library defaults), not a method of the paper; docs/deviations.md."
        )
    if "dqn" in methods:
        lines.append(
            "DQN (SB3): stable-baselines3 DQN on the same env with the same SPT reward "
            "(divided by r_max) and budget, CPU, one thread; hyperparameters in "
            "spt_dgpq.learner.dqn.peer.DQN_HYPERPARAMS."
        )
    for m in skipped_methods:
        lines.append(f"Not run: {m} (pip install 'spt-dgpq[peers]').")
    return lines
