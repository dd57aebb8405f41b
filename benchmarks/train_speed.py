"""Training throughput of SPT-DGPQ (or SPT-CPACE) on the three benchmarks and task files.

Measures steps/s over a full training run (default 40,000 steps), and the per-step cost of
the first vs the last 10 % of the run, plus the learner's memory-relevant sizes (table points
and GP basis vectors for SPT-DGPQ; stored samples and the bytes of the sample buffers for
SPT-CPACE). Run:

    .venv/bin/python benchmarks/train_speed.py --steps 40000 --seed 0
    .venv/bin/python benchmarks/train_speed.py --learner spt-cpace \
        --task benchmarks/tasks/integrator.toml

(``--learner all`` gives both rows per env; ``--task`` adds a task file's env to the rows.)
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym

import spt_dgpq.envs  # noqa: F401  (registers the environments)
from spt_dgpq.envs import BENCHMARK_IDS
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.dgpq.agent import SPTDGPQ

LEARNERS = {"spt-dgpq": SPTDGPQ, "spt-cpace": SPTCPace}


def _make(env_id: str) -> Any:
    if env_id.endswith(".toml"):
        return gym.make("spt_dgpq/Task-v0", task=env_id)
    return gym.make(env_id)


def measure(env_id: str, steps: int, seed: int, learner: str = "spt-dgpq") -> dict[str, float]:
    """Train once and time it; returns the figures for one benchmark (or task file)."""
    agent = LEARNERS[learner](_make(env_id), seed=seed)
    marks: list[float] = []
    tenth = max(1, steps // 10)

    def cb(a: SPTDGPQ | SPTCPace) -> bool:
        if a.num_timesteps % tenth == 0:
            marks.append(time.perf_counter())
        return True

    t0 = time.perf_counter()
    agent.learn(steps, callback=cb)
    total = time.perf_counter() - t0
    first = marks[0] - t0 if marks else total
    last = marks[-1] - marks[-2] if len(marks) >= 2 else total
    stats = agent.get_stats()
    if isinstance(agent, SPTCPace):
        return {
            "steps_per_s": steps / total,
            "wall_s": total,
            "first10_us_per_step": 1e6 * first / tenth,
            "last10_us_per_step": 1e6 * last / tenth,
            "table_size": float(agent.n),
            "buffer_mib": sum(agent.buffers[k].nbytes for k in ("fb", "ib", "bb")) / 2**20,
        }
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
    p.add_argument("--learner", choices=[*LEARNERS, "all"], default="spt-dgpq")
    p.add_argument("--task", action="append", default=[], help="Also a task file's env.")
    p.add_argument("--only-tasks", action="store_true", help="Skip the three benchmarks.")
    args = p.parse_args()
    learners = list(LEARNERS) if args.learner == "all" else [args.learner]
    print(
        "| benchmark | learner | steps/s | wall s | us/step first 10% | us/step last 10% "
        "| table / samples | GP BVs / buffer MiB |"
    )
    print("|---|---|---|---|---|---|---|---|")
    envs = ([] if args.only_tasks else list(BENCHMARK_IDS)) + list(args.task)
    for env_id in envs:
        for learner in learners:
            r = measure(env_id, args.steps, args.seed, learner)
            size = r["buffer_mib"] if learner == "spt-cpace" else r["gp_basis_total"]
            print(
                f"| {env_id} | {learner} | {r['steps_per_s']:.0f} | {r['wall_s']:.2f} | "
                f"{r['first10_us_per_step']:.0f} | {r['last10_us_per_step']:.0f} | "
                f"{r['table_size']:.0f} | {size:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
