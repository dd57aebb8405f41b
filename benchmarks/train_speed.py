"""Training throughput of SPT-DGPQ on the three benchmarks.

Measures steps/s over a full training run (default 40,000 steps), and the per-step cost of
the first vs the last 10 % of the run, plus the learner's memory-relevant sizes (table points,
GP basis vectors). Run:

    .venv/bin/python benchmarks/train_speed.py --steps 40000 --seed 0
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

import spt_dgpq.envs  # noqa: F401  (registers the environments)
from spt_dgpq.envs import BENCHMARK_IDS
from spt_dgpq.learner.agent import SPTDGPQ


def measure(env_id: str, steps: int, seed: int) -> dict[str, float]:
    """Train once and time it; returns the figures for one benchmark."""
    agent = SPTDGPQ(gym.make(env_id), seed=seed)
    marks: list[float] = []
    tenth = max(1, steps // 10)

    def cb(a: SPTDGPQ) -> bool:
        if a.num_timesteps % tenth == 0:
            marks.append(time.perf_counter())
        return True

    t0 = time.perf_counter()
    agent.learn(steps, callback=cb)
    total = time.perf_counter() - t0
    first = marks[0] - t0 if marks else total
    last = marks[-1] - marks[-2] if len(marks) >= 2 else total
    stats = agent.get_stats()
    return {
        "steps_per_s": steps / total,
        "wall_s": total,
        "first10_us_per_step": 1e6 * first / tenth,
        "last10_us_per_step": 1e6 * last / tenth,
        "table_size": float(stats["train/table_size"]),
        "gp_basis_total": float(stats["train/gp_basis_total"]),
        "gp_budget_per_action": float(agent.config.budget),
    }


def main() -> None:
    """Print a Markdown table of the measurements."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=40_000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(
        "| benchmark | steps/s | wall s | us/step first 10% | us/step last 10% | table | GP BVs |"
    )
    print("|---|---|---|---|---|---|---|")
    for env_id in BENCHMARK_IDS:
        r = measure(env_id, args.steps, args.seed)
        print(
            f"| {env_id} | {r['steps_per_s']:.0f} | {r['wall_s']:.2f} | "
            f"{r['first10_us_per_step']:.0f} | {r['last10_us_per_step']:.0f} | "
            f"{r['table_size']:.0f} | {r['gp_basis_total']:.0f} |"
        )


if __name__ == "__main__":
    main()
