"""Wall time of the exact minimum-reach-time oracle, and its speed-up over brute force.

Usage::

    python benchmarks/oracle_speed.py --starts 1000 --jobs 1

For each setting, ``--starts`` starts are drawn with ``task.sample_initial`` and
:func:`spt_dgpq.analysis.oracle.min_reach_times` computes the proven minimum reach time of each. The
settings are the paper's case study (DC motor, actions ``{-2, -1, 1, 2}``, ``T = 30``), the
full DC motor (6 actions, ``T = 100``), aircraft pitch and the inverted pendulum (defaults).
On horizons brute force can still enumerate, the oracle and
:func:`~spt_dgpq.analysis.oracle.brute_force_min_reach_time` run on the same ``--brute-starts``
starts; their answers must agree, and the ratio of their times is the speed-up.

Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spt_dgpq.analysis.oracle import OracleResult, brute_force_min_reach_time, min_reach_times
from spt_dgpq.envs import AircraftPitchEnv, DCMotorEnv, InvertedPendulumEnv, ReachAvoidEnv

__all__ = ["Row", "main"]

FloatArray = NDArray[np.float64]

SETTINGS: dict[str, tuple[str, Callable[[], ReachAvoidEnv]]] = {
    "case-study": (
        "DC motor, U={-2,-1,1,2}, T=30",
        lambda: DCMotorEnv(actions=(-2.0, -1.0, 1.0, 2.0), horizon=30),
    ),
    "dc-motor": ("DC motor, 6 actions, T=100", DCMotorEnv),
    "aircraft-pitch": ("aircraft pitch, 3 actions, T=30", AircraftPitchEnv),
    "pendulum": ("pendulum, 2 actions, T=30", InvertedPendulumEnv),
}

# (setting, horizon, where the starts come from) for the brute-force comparison
BRUTE: list[tuple[str, int, str]] = [
    ("dc-motor", 8, "initial set"),
    ("dc-motor", 8, "near target"),
    ("case-study", 10, "near target"),
    ("aircraft-pitch", 12, "initial set"),
    ("aircraft-pitch", 12, "cube"),
    ("pendulum", 20, "initial set"),
]
# where != "initial set": uniform in centre + half * [-1, 1]^d, outside target and unsafe set
REGIONS: dict[str, tuple[list[float], list[float]]] = {
    "near target": ([1.5707963267948966, 0.0, 0.0], [1.25, 4.0, 10.0]),  # DC motor
    "cube": ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]),  # aircraft pitch, +-1 in every coordinate
}


@dataclass(frozen=True)
class Row:
    """One line of the table."""

    setting: str
    starts: int
    feasible: float
    mean_steps: float
    proved: bool
    wall_s: float
    brute_s: float | None = None

    def markdown(self) -> str:
        """The row as a Markdown table line."""
        mean = f"{self.mean_steps:.2f}" if np.isfinite(self.mean_steps) else "-"
        ratio = None if self.brute_s is None else self.brute_s / max(self.wall_s, 1e-9)
        speed = "-" if ratio is None else (f"{ratio:.0f}x" if ratio >= 10 else f"{ratio:.1f}x")
        brute = "-" if self.brute_s is None else f"{self.brute_s:.3f}"
        return (
            f"| {self.setting} | {self.starts} | {100 * self.feasible:.1f} | {mean} | "
            f"{'yes' if self.proved else 'NO'} | {self.wall_s:.2f} | "
            f"{self.wall_s / self.starts * 1e3:.1f} | {brute} | {speed} |"
        )


def _summary(results: list[OracleResult]) -> tuple[float, float, bool]:
    steps = [r.steps for r in results if r.steps is not None]
    mean = float(np.mean(steps)) if steps else float("nan")
    return len(steps) / len(results), mean, all(r.proved for r in results)


def _starts(env: ReachAvoidEnv, n: int, seed: int, where: str) -> FloatArray:
    rng = np.random.default_rng(seed)
    if where == "initial set":
        out: FloatArray = env.task.sample_initial(rng, n)
        return out
    centre, half = (np.array(v) for v in REGIONS[where])
    found: list[FloatArray] = []
    while sum(len(f) for f in found) < n:
        cand = centre + rng.uniform(-1.0, 1.0, (4 * n, centre.size)) * half
        ok = ~np.asarray(env.task.in_target(cand)) & ~np.asarray(env.task.is_unsafe(cand))
        found.append(cand[ok])
    return np.concatenate(found)[:n]


def run_setting(key: str, n: int, jobs: int, seed: int) -> Row:
    """Exact minimum reach times of ``n`` starts of one setting."""
    label, make = SETTINGS[key]
    env = make()
    starts = _starts(env, n, seed, "initial set")
    t0 = time.perf_counter()
    results = min_reach_times(env, starts, jobs=jobs)
    wall = time.perf_counter() - t0
    frac, mean, proved = _summary(results)
    return Row(label, n, frac, mean, proved, wall)


def run_brute(key: str, horizon: int, where: str, n: int, seed: int) -> Row:
    """Oracle versus brute force on ``n`` starts at a short horizon (single process)."""
    label, make = SETTINGS[key]
    env = make()
    starts = _starts(env, n, seed, where)
    t0 = time.perf_counter()
    results = min_reach_times(env, starts, horizon=horizon)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    brute = [brute_force_min_reach_time(env, x, horizon=horizon) for x in starts]
    brute_s = time.perf_counter() - t0
    for x, a, b in zip(starts, results, brute, strict=True):
        if a.steps != b.steps:
            raise SystemExit(f"MISMATCH at {x.tolist()}: oracle {a.steps}, brute force {b.steps}")
    frac, mean, proved = _summary(results)
    name = label.rsplit("T=", 1)[0] + f"T={horizon} ({where})"
    return Row(name, n, frac, mean, proved, wall, brute_s)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=1000, help="starts per setting")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start sampler")
    parser.add_argument(
        "--brute-starts", type=int, default=20, help="starts per brute-force comparison"
    )
    parser.add_argument(
        "--settings",
        nargs="*",
        default=list(SETTINGS),
        choices=list(SETTINGS),
        help="settings to time",
    )
    parser.add_argument("--no-brute", action="store_true", help="skip the brute-force rows")
    args = parser.parse_args(argv)
    if args.starts < 1 or args.jobs < 1 or args.brute_starts < 1:
        parser.error("--starts, --jobs and --brute-starts must be >= 1")
    rows = [run_setting(k, args.starts, args.jobs, args.seed) for k in args.settings]
    if not args.no_brute:
        rows += [
            run_brute(k, hz, where, args.brute_starts, args.seed)
            for k, hz, where in BRUTE
            if k in args.settings
        ]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"`python benchmarks/oracle_speed.py {' '.join(sys.argv[1:] if argv is None else argv)}`"
        f" on {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), "
        f"load average {load:.1f}\n"
    )
    print(
        "| setting | starts | feasible % | mean optimal steps | all proved | wall s | "
        "ms/start | brute force s | speed-up |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        print(row.markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
