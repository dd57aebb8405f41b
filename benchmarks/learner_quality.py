"""Quality of SPT-DGPQ with the registered defaults against the paper's Table II floor.

Trains on each benchmark for ``--steps`` (paper: 40,000) over ``--seeds`` training seeds and
evaluates the greedy policy on ``--episodes`` held-out starts (evaluation seed
``1_000_000 + seed``, disjoint from training). Prints mean and std over seeds. Run:

    .venv/bin/python benchmarks/learner_quality.py --seeds 5 --episodes 1000 --jobs 2 --deploy both

``--deploy`` picks the policy that is evaluated: ``lower`` (the default: the Lipschitz lower
envelope of the returns demonstrated in training), ``optimistic`` (greedy on the DGPQ table,
the paper's output) or ``both``.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np

import spt_dgpq.envs  # noqa: F401
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.envs import BENCHMARK_IDS
from spt_dgpq.learner.dgpq.agent import SPTDGPQ

PAPER = {
    "spt_dgpq/DCMotor-v0": (85.2, 0.9, 36.63, None),
    "spt_dgpq/AircraftPitch-v0": (74.7, 12.2, 4.30, None),
    "spt_dgpq/InvertedPendulum-v0": (97.7, 0.0, 2.89, 24.4),
}


def one(job: tuple[str, int, int, int, str]) -> tuple[str, int, str, dict[str, float | None]]:
    """Train and evaluate one (benchmark, seed) with one deployed policy."""
    env_id, seed, steps, episodes, deploy = job
    t0 = time.perf_counter()
    agent = SPTDGPQ(gym.make(env_id), seed=seed, deploy=deploy).learn(steps)
    train_s = time.perf_counter() - t0
    ev = evaluate(agent, gym.make(env_id), n_episodes=episodes, seed=1_000_000 + seed)
    return (
        env_id,
        seed,
        deploy,
        {
            "success": 100 * ev.success_rate,
            "collision": 100 * ev.collision_rate,
            "time": ev.mean_reach_time,
            "stable": None if ev.stable_rate is None else 100 * ev.stable_rate,
            "train_s": train_s,
        },
    )


def main() -> None:
    """Run the grid and print the table."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=40_000)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument(
        "--deploy",
        choices=["lower", "optimistic", "both"],
        default="lower",
        help="Deployed policy (training is the same DGPQ run either way).",
    )
    args = p.parse_args()
    deploys = ["lower", "optimistic"] if args.deploy == "both" else [args.deploy]
    jobs = [
        (e, s, args.steps, args.episodes, d)
        for d in deploys
        for e in BENCHMARK_IDS
        for s in range(args.seeds)
    ]
    with ProcessPoolExecutor(args.jobs) as ex:
        results = list(ex.map(one, jobs))
    print(
        "| benchmark | deploy | success % | collision % | mean reach time | stable % | train s |"
        " paper (succ/coll/time/stable) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for d, env_id in [(d, e) for d in deploys for e in BENCHMARK_IDS]:
        rows = [r for e, _, dd, r in results if e == env_id and dd == d]

        def ms(key: str, rows: list[dict[str, float | None]] = rows) -> str:
            vals = [r[key] for r in rows if r[key] is not None]
            if not vals:
                return "-"
            digits = 2 if key == "time" else 1
            return f"{np.mean(vals):.{digits}f} ± {np.std(vals):.{digits}f}"

        print(
            f"| {env_id} | {d} | {ms('success')} | {ms('collision')} | {ms('time')} | "
            f"{ms('stable')} | {ms('train_s')} | {PAPER[env_id]} |"
        )


if __name__ == "__main__":
    main()
