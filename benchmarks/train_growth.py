"""How SPT-CPACE's per-step cost and memory grow with the stored samples (40k to 1M steps).

One ``learn(steps)`` with library defaults; at each mark (40k, 100k, 200k, 400k, ..., up to
``--steps``) prints a JSON row: the CPU and wall microseconds per step over the 10,000 steps
before the mark, the stored samples, the MiB of the sample buffers and the peak RSS. Run:

    .venv/bin/python benchmarks/train_growth.py --env spt_dgpq/DCMotor-v0 --steps 1000000
    .venv/bin/python benchmarks/train_growth.py --env benchmarks/tasks/two_masses.toml \
        --steps 400000 --set merge_radius=0.1

(``--env`` takes a registered id or a task file; ``--set KEY=JSON`` overrides a CPaceConfig
field.) A full 1M-step run takes several minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from typing import Any

import gymnasium as gym

import spt_dgpq.envs  # noqa: F401  (registers the environments)
from spt_dgpq.learner.cpace.agent import SPTCPace

MARKS = (40_000, 100_000, 200_000, 400_000, 600_000, 800_000, 1_000_000)
WINDOW = 10_000


def _make(env_id: str) -> Any:
    if env_id.endswith(".toml"):
        return gym.make("spt_dgpq/Task-v0", task=env_id)
    return gym.make(env_id)


def run(env_id: str, steps: int, seed: int, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """Train once; returns (and prints) one row per mark reached."""
    agent = SPTCPace(_make(env_id), seed=seed, **settings)
    marks = [m for m in MARKS if m <= steps]
    rows: list[dict[str, Any]] = []
    start = {"cpu": 0.0, "wall": 0.0}

    def cb(a: SPTCPace) -> bool:
        n = a.num_timesteps
        if n + WINDOW in marks:
            start["cpu"], start["wall"] = time.process_time(), time.perf_counter()
        elif n in marks:
            cpu, wall = time.process_time() - start["cpu"], time.perf_counter() - start["wall"]
            mib = sum(a.buffers[k].nbytes for k in ("fb", "ib", "bb")) / 2**20
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
            row = {
                "env": env_id,
                "steps": n,
                "cpu_us_per_step": round(cpu / WINDOW * 1e6, 1),
                "wall_us_per_step": round(wall / WINDOW * 1e6, 1),
                "samples": a.n,
                "buffer_mib": round(mib, 1),
                "peak_rss_mib": round(rss, 1),
                "settings": settings,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
        return True

    t0 = time.perf_counter()
    agent.learn(steps, callback=cb)
    print(json.dumps({"env": env_id, "total_wall_s": round(time.perf_counter() - t0, 1)}))
    return rows


def main() -> None:
    """Command line: ``--env``, ``--steps``, ``--seed``, ``--set KEY=JSON``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="spt_dgpq/DCMotor-v0", help="Env id or task file.")
    p.add_argument("--steps", type=int, default=1_000_000, help="Training steps (>= 40000).")
    p.add_argument("--seed", type=int, default=0, help="Training seed.")
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON", help="Setting.")
    args = p.parse_args()
    if args.steps < MARKS[0]:
        p.error(f"--steps: must be >= {MARKS[0]} (the first mark)")
    settings: dict[str, Any] = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            p.error(f"--set: expected KEY=VALUE (got {item!r})")
        try:
            settings[key] = json.loads(value)
        except json.JSONDecodeError:
            settings[key] = value
    run(args.env, args.steps, args.seed, settings)


if __name__ == "__main__":
    main()
