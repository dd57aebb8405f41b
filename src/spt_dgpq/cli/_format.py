"""Text the commands print: env settings, evaluation metrics, training summaries, tables."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import EvaluationResult
from spt_dgpq.learner.registry import learner_names, learner_spec
from spt_dgpq.pipeline.config import STORED_DEFAULT_ALGO
from spt_dgpq.sets import describe_set, set_from_dict

__all__ = ["demo_table", "metric_lines", "pct", "settings_lines", "train_summary_lines"]


def num(x: float, digits: int = 4) -> str:
    """``x`` with ``digits`` significant digits (``inf`` for infinities)."""
    return "inf" if math.isinf(x) else f"{x:.{digits}g}"


def pct(x: float | None) -> str:
    """A rate in [0, 1] as a percentage with one decimal (``n/a`` for ``None``)."""
    return "n/a" if x is None else f"{100.0 * x:.1f}"


def _describe(spec: dict[str, Any]) -> str:
    try:
        return describe_set(set_from_dict(spec))
    except ConfigError:
        return str(spec)


def settings_lines(env_id: str, s: dict[str, Any]) -> list[str]:
    """Four lines describing :func:`~spt_dgpq.envs.factory.env_settings` output."""
    acts = ", ".join(num(a) if isinstance(a, float) else str(a) for a in s["actions"])
    r_max = "n/a" if s["r_max"] is None else f"{s['r_max']:.1f}"
    return [
        f"{env_id}  ({s['class']})",
        f"  state dim {s['state_dim']} ({', '.join(s['state_labels'])}), "
        f"obs dim {s['obs_dim']}, {s['n_actions']} actions "
        f"[{acts}], T = {s['horizon']}, dt = {num(s['dt'])} s",
        f"  d_max = {s['d_max']:.4f}, r_max = {r_max} (reward {s['reward'].get('name')}), "
        f"safety margin = {num(s['safety_margin'])}",
        f"  start {_describe(s['initial_set'])}; target {_describe(s['target'])}; "
        f"unsafe {_describe(s['unsafe'])}",
    ]


def metric_lines(res: EvaluationResult) -> list[str]:
    """The paper's four metrics of an evaluation, one per line."""
    lines = [
        f"  success rate     {pct(res.success_rate)} %",
        f"  collision rate   {pct(res.collision_rate)} %",
        f"  mean reach time  {res.mean_reach_time:.2f} steps "
        f"(failures count T + 1 = {res.horizon + 1})",
    ]
    if res.success_reach_time_mean is not None:
        lines.append(f"  reach time of successes  {res.success_reach_time_mean:.2f} steps (mean)")
    stable = "not measured" if res.stable_rate is None else f"{pct(res.stable_rate)} %"
    lines.append(f"  stable rate      {stable}")
    return lines


def train_summary_lines(metrics: dict[str, Any], run_dir: Any) -> list[str]:
    """What ``spt-dgpq train`` prints after a run (from its ``metrics.json``)."""
    cfg = metrics["config"]
    stats = metrics["run_info"]["learner_stats"]
    train = metrics["train"]
    steps = int(stats["time/timesteps"])
    wall = float(stats["time/wall_s"])
    rate = f"{steps / wall:.0f} steps/s" if wall > 0 else "n/a steps/s"
    algo = cfg.get("algo") or STORED_DEFAULT_ALGO
    name = learner_spec(algo).label if algo in learner_names() else str(algo)
    lines = [
        f"trained {name} on {cfg['env_id']} (reward {cfg['reward']}, seed {cfg['seed']})",
        f"  steps       {steps} in {wall:.2f} s ({rate})",
        f"  episodes    {stats['time/episodes']} ({stats['rollout/successes']} reached, "
        f"{stats['safety/collisions']} collisions)",
    ]
    faults = (int(train.get("non_finite", 0)), int(train.get("out_of_bounds", 0)))
    if any(faults):
        lines.append(
            f"  dynamics    {faults[0]} episodes ended on NaN/inf states, {faults[1]} left the "
            "state bounds (training continued)"
        )
    if "train/table_size" in stats:
        lines.append(
            f"  table size  {stats['train/table_size']} points "
            f"({stats['train/successful_updates']} successful updates)"
        )
    elif "train/samples" in stats:
        lines.append(f"  samples     {stats['train/samples']} ({stats['train/backups']} backups)")
    lines += [
        f"  model       {run_dir / 'model.zip'}",
        f"next: spt-dgpq evaluate {run_dir}",
    ]
    return lines


def demo_table(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The demo's Markdown table (benchmark, policy, the four metrics)."""
    lines = [
        "| benchmark | policy | success % | collision % | mean reach time | stable % |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['benchmark']} | {r['policy']} | {pct(r['success_rate'])} | "
            f"{pct(r['collision_rate'])} | {r['mean_reach_time']:.2f} | "
            f"{pct(r['stable_rate'])} |"
        )
    return lines
