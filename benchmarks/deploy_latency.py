"""How long SPT-CPACE takes to choose one action, and evaluation against training per step.

For each task: one ``learn(--steps)`` with library defaults (seed 0), then ``--episodes``
evaluation episodes from the env's own starts (generator seed ``1_000_000``, disjoint from the
training seed), each ``predict(obs, deterministic=True)`` timed alone. Prints one JSON row per
task: the median, 99th percentile and largest time of one action (ms), the evaluation's
microseconds per step (``predict`` and the env step) and the training's (``learn`` wall time
per step, compilation excluded), and checks the targets: p99 <= 1 ms and evaluation per step
no slower than training per step. Run:

    .venv/bin/python benchmarks/deploy_latency.py                       # every task below
    .venv/bin/python benchmarks/deploy_latency.py --tasks dc_motor,chain3 --episodes 20

Tasks: the generality suite's seven (``benchmarks/generality.py``) and two linear spring
chains, ``chain3`` (6-D) and ``chain4`` (8-D), in ``benchmarks/tasks/``. The first episode
of each task is a warm-up (kernels compiled, caches filled) and is not timed.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import spt_dgpq.envs  # noqa: F401  (registers the environments)
from spt_dgpq._numba import compile_seconds
from spt_dgpq.envs import TASK_ENV_ID, load_task
from spt_dgpq.learner.cpace.agent import SPTCPace

__all__ = ["TASKS", "main", "measure"]

_HERE = Path(__file__).resolve().parent

#: name -> registered env id or task file (relative to ``benchmarks/``).
TASKS: dict[str, str] = {
    "aircraft": "spt_dgpq/AircraftPitch-v0",
    "pendulum": "spt_dgpq/InvertedPendulum-v0",
    "dc_motor": "spt_dgpq/DCMotor-v0",
    "two_masses": "tasks/two_masses.toml",
    "dubins": "tasks/dubins.toml",
    "integrator": "tasks/integrator.toml",
    "union_point": "tasks/union_point.toml",
    "chain3": "tasks/chain3.toml",
    "chain4": "tasks/chain4.toml",
}
P99_MAX_MS = 1.0
EVAL_SEED = 1_000_000


def _make(target: str) -> gym.Env[Any, Any]:
    if target.endswith(".toml"):
        spec = load_task(_HERE / target)
        return gym.make(TASK_ENV_ID, **spec.env_kwargs())
    return gym.make(target)


def measure(name: str, steps: int, episodes: int, seed: int = 0) -> dict[str, Any]:
    """Train on task ``name`` and time its evaluation; returns the JSON row."""
    agent = SPTCPace(_make(TASKS[name]), seed=seed)
    c0, w0 = compile_seconds(), time.perf_counter()
    agent.learn(steps)
    train_s = time.perf_counter() - w0 - (compile_seconds() - c0)
    env = _make(TASKS[name])
    rng = np.random.default_rng(EVAL_SEED)
    times: list[float] = []
    eval_s, eval_steps, successes = 0.0, 0, 0
    for ep in range(episodes + 1):
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        done = False
        t_ep, n_ep, ep_times = time.perf_counter(), 0, []
        info: dict[str, Any] = {}
        while not done:
            t = time.perf_counter()
            act = agent.predict(obs, deterministic=True)[0]
            ep_times.append(time.perf_counter() - t)
            obs, _, term, trunc, info = env.step(int(act))
            done = bool(term or trunc)
            n_ep += 1
        if ep == 0:
            continue  # warm-up
        eval_s += time.perf_counter() - t_ep
        eval_steps += n_ep
        times.extend(ep_times)
        successes += bool(info.get("is_success", False))
    ms = np.asarray(times) * 1e3
    row = {
        "task": name,
        "dim": int(agent.dim),
        "actions": int(agent.n_actions),
        "samples": int(agent.n),
        "calls": int(ms.size),
        "p50_ms": round(float(np.percentile(ms, 50)), 3),
        "p99_ms": round(float(np.percentile(ms, 99)), 3),
        "max_ms": round(float(ms.max()), 3),
        "eval_us_per_step": round(eval_s / max(eval_steps, 1) * 1e6, 1),
        "train_us_per_step": round(train_s / steps * 1e6, 1),
        "success": f"{successes}/{episodes}",
    }
    row["p99_ok"] = row["p99_ms"] <= P99_MAX_MS
    row["eval_ok"] = row["eval_us_per_step"] <= row["train_us_per_step"]
    return row


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (see the module docstring); 1 when a target is missed."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    ap.add_argument("--steps", type=int, default=40_000, help="training steps per task")
    ap.add_argument("--episodes", type=int, default=50, help="timed evaluation episodes")
    args = ap.parse_args(argv)
    names = [t for t in args.tasks.split(",") if t]
    for t in names:
        if t not in TASKS:
            ap.error(f"--tasks: unknown task {t!r}; choose from {', '.join(TASKS)}")
    ok = True
    for t in names:
        row = measure(t, args.steps, args.episodes)
        print(json.dumps(row), flush=True)
        ok = ok and row["p99_ok"] and row["eval_ok"]
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
