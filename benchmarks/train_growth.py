"""How SPT-CPACE's per-step cost and memory grow with the training steps (40k to 1M steps).

One ``learn(steps)`` with library defaults; at each mark (40k, 100k, 200k, 400k, ..., up to
``--steps``) prints a JSON row: the CPU and wall microseconds per step over the 10,000 steps
before the mark and their ratio to the 40k mark's, the stored samples, the MiB of the sample
buffers and the peak RSS of the process so far. A last row checks the targets of bounded
growth at the last mark: CPU per step at most :data:`MAX_RATIO` times the 40k mark's and a
peak RSS of at most :data:`MAX_RSS_MIB` MiB (``--check``: exit status 1 where one is missed).
Run:

    .venv/bin/python benchmarks/train_growth.py --env spt_dgpq/DCMotor-v0 --steps 1000000
    .venv/bin/python benchmarks/train_growth.py --env benchmarks/tasks/two_masses.toml --check
    .venv/bin/python benchmarks/train_growth.py --steps 400000 --set merge_cover=0

(``--env`` takes a registered id or a task file; ``--set KEY=JSON`` overrides a CPaceConfig
field, ``merge_cover=0`` stores every transition.) A full 1M-step run takes a few minutes.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from typing import Any

import gymnasium as gym

import spt_dgpq.envs  # noqa: F401  (registers the environments)
from spt_dgpq.learner.cpace.agent import SPTCPace

MARKS = (40_000, 100_000, 200_000, 400_000, 600_000, 800_000, 1_000_000)
WINDOW = 10_000
#: Target: CPU per step at the last mark at most this times the first mark's.
MAX_RATIO = 2.0
#: Target: peak resident memory of the training process (MiB).
MAX_RSS_MIB = 512.0


def _make(env_id: str) -> Any:
    if env_id.endswith(".toml"):
        return gym.make("spt_dgpq/Task-v0", task=env_id)
    return gym.make(env_id)


def _peak_rss_mib() -> float:
    """Peak resident memory of this process so far (MiB; ``ru_maxrss`` is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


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
            us = round(cpu / WINDOW * 1e6, 1)  # the ratio is that of the printed figures
            first = rows[0]["cpu_us_per_step"] if rows else us
            row = {
                "env": env_id,
                "steps": n,
                "cpu_us_per_step": us,
                "wall_us_per_step": round(wall / WINDOW * 1e6, 1),
                "cpu_ratio": round(us / first, 2) if first > 0 else None,
                "samples": a.n,
                "buffer_mib": round(mib, 1),
                "peak_rss_mib": round(_peak_rss_mib(), 1),
                "settings": settings,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
        return True

    t0, c0 = time.perf_counter(), time.process_time()
    agent.learn(steps, callback=cb)
    total = {"total_wall_s": round(time.perf_counter() - t0, 1)}
    total["total_cpu_s"] = round(time.process_time() - c0, 1)
    print(json.dumps({"env": env_id, **total}), flush=True)
    return rows


def targets(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The targets at the last row: CPU ratio to the first row's, and the peak RSS."""
    last = rows[-1]
    ratio = last["cpu_us_per_step"] / rows[0]["cpu_us_per_step"]
    return {
        "steps": last["steps"],
        "cpu_ratio": round(ratio, 2),
        "cpu_ratio_ok": ratio <= MAX_RATIO,
        "peak_rss_mib": last["peak_rss_mib"],
        "peak_rss_ok": last["peak_rss_mib"] <= MAX_RSS_MIB,
        "samples": last["samples"],
    }


def main() -> None:
    """Command line: ``--env``, ``--steps``, ``--seed``, ``--set KEY=JSON``, ``--check``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="spt_dgpq/DCMotor-v0", help="Env id or task file.")
    p.add_argument("--steps", type=int, default=1_000_000, help="Training steps (>= 40000).")
    p.add_argument("--seed", type=int, default=0, help="Training seed.")
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON", help="Setting.")
    p.add_argument("--check", action="store_true", help="Exit 1 where a target is missed.")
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
    rows = run(args.env, args.steps, args.seed, settings)
    result = targets(rows)
    print(json.dumps({"env": args.env, "targets": result}), flush=True)
    if args.check and not (result["cpu_ratio_ok"] and result["peak_rss_ok"]):
        sys.exit(1)


if __name__ == "__main__":
    main()
