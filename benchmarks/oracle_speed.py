"""Wall time of the exact minimum-reach-time oracle, and its speed-up over brute force.

Usage::

    python benchmarks/oracle_speed.py --starts 1000 --jobs 1
    python benchmarks/oracle_speed.py --settings dubins two-mass --jobs 2 --baseline a82faab

For each setting, ``--starts`` starts are drawn with ``task.sample_initial`` and
:func:`spt_dgpq.oracle.min_reach_times` computes the minimum reach time of each.
Settings: the paper's case study (DC motor, actions ``{-2, -1, 1, 2}``, ``T = 30``), the full
DC motor (6 actions, ``T = 100``), aircraft pitch and the inverted pendulum (defaults), and two
user-style plants at ``T = 80`` with per-start node budgets (100,000 for the Dubins car, 2
million for the two masses, the budget of the measurements in issue 12):

* ``dubins``: the Dubins car of ``examples/tasks/dubins_car.py`` (a user ``Dynamics`` that
  declares its step bounds; speed 1 m/s, ``dt = 0.1`` s, turn rates ``{-2, 0, 2}`` rad/s), from
  the box ``[0, 1] x [-1, 1] x [-pi/4, pi/4]`` to the box ``[5, 6] x [-1, 1]`` (any heading)
  past the box obstacle ``[2.5, 3.5] x [-0.8, 0.8]`` (any heading), safety margin 0.05 m;
* ``two-mass``: two unit masses coupled by a spring (k = 1) and damper (b = 0.2), both damped to
  the ground (b0 = 0.1), force ``{-1, 0, 1}`` on mass 1, ``dt = 0.1`` s, state
  ``(x1, v1, x2, v2)`` from ``[-0.2, 0.2]^4`` to the box ``[0.8, 1.2] x [-0.3, 0.3]`` in both
  masses, past the ball obstacle centred ``(0.7, 0, 0.3, 0.5)`` of radius 0.25.

Per row: starts, proved (optimal, or infeasible within ``T``, with a proof), proved
infeasible, unproved (node budget), feasible %, mean optimal steps, wall seconds and CPU
seconds (this process and its pool workers: the figure that does not depend on what else
runs on a shared machine). With
``--baseline REV`` each setting also runs, on its first ``--baseline-starts`` starts, with the
oracle of git revision ``REV`` (extracted with ``git archive`` into a temporary directory and
run in a subprocess) and with the current one, for a same-run comparison.

On horizons brute force can still enumerate, the oracle and
:func:`~spt_dgpq.oracle.brute_force_min_reach_time` run on the same
``--brute-starts`` starts; their answers must agree, and the ratio of their times is the
speed-up. Prints Markdown tables.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT / "examples" / "tasks"))  # the Dubins car (spawned workers too)

from dubins_car import DubinsCar  # noqa: E402

from spt_dgpq.envs import (  # noqa: E402
    AircraftPitchEnv,
    DCMotorEnv,
    InvertedPendulumEnv,
    LinearSystem,
    ReachAvoidEnv,
)
from spt_dgpq.sets import Ball, Box  # noqa: E402
from spt_dgpq.tasks import ReachAvoidTask  # noqa: E402

try:  # the package path since 0.2.0; the module path for baselines before the move
    _oracle = importlib.import_module("spt_dgpq.oracle")
except ImportError:  # pragma: no cover - old revisions only
    _oracle = importlib.import_module("spt_dgpq.oracle")
brute_force_min_reach_time = _oracle.brute_force_min_reach_time
min_reach_times = _oracle.min_reach_times

__all__ = ["Row", "dubins_env", "main", "two_mass_env"]

FloatArray = NDArray[np.float64]
_ANY_HEADING = (-4.0, 4.0)  # covers every wrapped heading
_USER_NODES = 2_000_000  # per-start budget of the two-mass row (as measured in issue 12)
_DUBINS_NODES = 100_000  # per-start budget of the Dubins row (98 % are proved within it)


def dubins_env() -> ReachAvoidEnv:
    """The Dubins-car setting (see the module docstring)."""
    lo, hi = _ANY_HEADING
    task = ReachAvoidTask(
        initial_set=Box([0.0, -1.0, -math.pi / 4], [1.0, 1.0, math.pi / 4]),
        target=Box([5.0, -1.0, lo], [6.0, 1.0, hi]),
        unsafe=Box([2.5, -0.8, lo], [3.5, 0.8, hi]),
        horizon=80,
        safety_margin=0.05,
    )
    return ReachAvoidEnv(DubinsCar(speed=1.0, dt=0.1), task, [-2.0, 0.0, 2.0])


def two_mass_env() -> ReachAvoidEnv:
    """The 4-D two-mass setting (see the module docstring)."""
    k, b, b0 = 1.0, 0.2, 0.1
    a = [
        [0.0, 1.0, 0.0, 0.0],
        [-k, -(b + b0), k, b],
        [0.0, 0.0, 0.0, 1.0],
        [k, b, -k, -(b + b0)],
    ]
    task = ReachAvoidTask(
        initial_set=Box([-0.2] * 4, [0.2] * 4),
        target=Box([0.8, -0.3, 0.8, -0.3], [1.2, 0.3, 1.2, 0.3]),
        unsafe=Ball([0.7, 0.0, 0.3, 0.5], 0.25),
        horizon=80,
    )
    return ReachAvoidEnv(LinearSystem(a, [[0.0], [1.0], [0.0], [0.0]], 0.1), task, [-1.0, 0, 1])


# key: (label, env factory, min_reach_times options)
SETTINGS: dict[str, tuple[str, Callable[[], ReachAvoidEnv], dict[str, Any]]] = {
    "case-study": (
        "DC motor, U={-2,-1,1,2}, T=30",
        lambda: DCMotorEnv(actions=(-2.0, -1.0, 1.0, 2.0), horizon=30),
        {},
    ),
    "dc-motor": ("DC motor, 6 actions, T=100", DCMotorEnv, {}),
    "aircraft-pitch": ("aircraft pitch, 3 actions, T=30", AircraftPitchEnv, {}),
    "pendulum": ("pendulum, 2 actions, T=30", InvertedPendulumEnv, {}),
    "dubins": ("Dubins car (user Dynamics), 3 turn rates, T=80", dubins_env, {}),
    "two-mass": ("two masses (4-D linear), 3 forces, T=80", two_mass_env, {}),
}
_BUDGETS = {"dubins": _DUBINS_NODES, "two-mass": _USER_NODES}
DEFAULT_SETTINGS = ["case-study", "dc-motor", "aircraft-pitch", "pendulum", "dubins", "two-mass"]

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
    """One line of the tables."""

    setting: str
    starts: int
    proved: int
    infeasible: int
    unproved: int
    feasible: float
    mean_steps: float
    wall_s: float
    brute_s: float | None = None
    cpu_s: float = float("nan")

    def markdown(self) -> str:
        """The Markdown table row."""
        mean = f"{self.mean_steps:.2f}" if math.isfinite(self.mean_steps) else "-"
        ratio = None if self.brute_s is None else self.brute_s / max(self.wall_s, 1e-9)
        speed = "-" if ratio is None else (f"{ratio:.0f}x" if ratio >= 10 else f"{ratio:.1f}x")
        brute = "-" if self.brute_s is None else f"{self.brute_s:.3f}"
        return (
            f"| {self.setting} | {self.starts} | {self.proved} | {self.infeasible} | "
            f"{self.unproved} | {100 * self.feasible:.1f} | {mean} | {self.wall_s:.2f} | "
            f"{self.cpu_s:.2f} | {self.wall_s / self.starts * 1e3:.1f} | {brute} | {speed} |"
        )


HEADER = (
    "| setting | starts | proved | proved infeasible | unproved | feasible % | "
    "mean optimal steps | wall s | CPU s | ms/start | brute force s | speed-up |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the pool's workers)."""
    me, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _row(
    label: str, results: list[Any], wall: float, brute_s: float | None = None, cpu: float = 0.0
) -> Row:
    steps = [r.steps for r in results if r.steps is not None]
    proved = sum(bool(r.proved) for r in results)
    infeasible = sum(bool(r.proved and r.steps is None) for r in results)
    mean = float(np.mean(steps)) if steps else float("nan")
    n = len(results)
    return Row(label, n, proved, infeasible, n - proved, len(steps) / n, mean, wall, brute_s, cpu)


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


def _options(key: str) -> dict[str, Any]:
    opts = dict(SETTINGS[key][2])
    if key in _BUDGETS:
        opts["max_nodes"] = _BUDGETS[key]
    return opts


def run_setting(key: str, n: int, jobs: int, seed: int, first: int | None = None) -> Row:
    """Minimum reach times of ``n`` starts of one setting (only the ``first`` ones if given)."""
    label, make, _ = SETTINGS[key]
    env = make()
    starts = _starts(env, n, seed, "initial set")[:first]
    t0, c0 = time.perf_counter(), _cpu()
    results = min_reach_times(env, starts, jobs=jobs, **_options(key))
    return _row(label, results, time.perf_counter() - t0, cpu=_cpu() - c0)


def run_brute(key: str, horizon: int, where: str, n: int, seed: int) -> Row:
    """Oracle versus brute force on ``n`` starts at a short horizon (single process)."""
    label, make, _ = SETTINGS[key]
    env = make()
    starts = _starts(env, n, seed, where)
    t0, c0 = time.perf_counter(), _cpu()
    results = min_reach_times(env, starts, horizon=horizon)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    t0 = time.perf_counter()
    brute = [brute_force_min_reach_time(env, x, horizon=horizon) for x in starts]
    brute_s = time.perf_counter() - t0
    for x, a, b in zip(starts, results, brute, strict=True):
        if a.steps != b.steps:
            raise SystemExit(f"MISMATCH at {x.tolist()}: oracle {a.steps}, brute force {b.steps}")
    name = label.rsplit("T=", 1)[0] + f"T={horizon} ({where})"
    return _row(name, results, wall, brute_s, cpu)


def run_baseline(rev: str, key: str, n: int, first: int, jobs: int, seed: int) -> Row:
    """The row of ``key`` on its first ``first`` starts with the oracle of git revision ``rev``."""
    with tempfile.TemporaryDirectory(prefix="oracle-baseline-") as tmp:
        archive = subprocess.run(
            ["git", "-C", str(_ROOT), "archive", rev, "src"], check=True, capture_output=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        env = dict(os.environ, PYTHONPATH=str(Path(tmp) / "src"))
        args = [sys.executable, __file__, "--row-json", key, "--starts", str(n)]
        args += ["--first", str(first), "--jobs", str(jobs), "--seed", str(seed)]
        out = subprocess.run(args, env=env, check=True, capture_output=True, text=True).stdout
    row = Row(**json.loads(out.strip().splitlines()[-1]))
    return Row(f"{row.setting} [{rev}]", *list(asdict(row).values())[1:])


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--starts", type=int, default=1000, help="starts per setting")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start sampler")
    parser.add_argument(
        "--brute-starts", type=int, default=20, help="starts per brute-force comparison"
    )
    parser.add_argument(
        "--settings",
        nargs="*",
        default=DEFAULT_SETTINGS,
        choices=list(SETTINGS),
        help="settings to time",
    )
    parser.add_argument("--no-brute", action="store_true", help="skip the brute-force rows")
    parser.add_argument("--baseline", help="git revision of an oracle to compare with")
    parser.add_argument(
        "--baseline-starts", type=int, default=20, help="starts of the baseline comparison"
    )
    parser.add_argument("--row-json", help=argparse.SUPPRESS)  # one row as JSON (baselines)
    parser.add_argument("--first", type=int, help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the Markdown tables."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.starts < 1 or args.jobs < 1 or args.brute_starts < 1 or args.baseline_starts < 1:
        parser.error("--starts, --jobs, --brute-starts and --baseline-starts must be >= 1")
    if args.row_json:
        row = run_setting(args.row_json, args.starts, args.jobs, args.seed, args.first)
        print(json.dumps(asdict(row)))
        return 0
    rows = [run_setting(k, args.starts, args.jobs, args.seed) for k in args.settings]
    if not args.no_brute:
        rows += [
            run_brute(k, hz, where, args.brute_starts, args.seed)
            for k, hz, where in BRUTE
            if k in args.settings
        ]
    compare: list[Row] = []
    if args.baseline:
        first = min(args.baseline_starts, args.starts)
        for key in args.settings:
            compare.append(run_setting(key, args.starts, args.jobs, args.seed, first))
            compare.append(
                run_baseline(args.baseline, key, args.starts, first, args.jobs, args.seed)
            )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"`python benchmarks/oracle_speed.py {' '.join(sys.argv[1:] if argv is None else argv)}`"
        f" on {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), "
        f"load average {load:.1f}\n"
    )
    print(HEADER)
    for row in rows:
        print(row.markdown())
    if compare:
        print(f"\nSame starts, this oracle and `{args.baseline}`:\n")
        print(HEADER)
        for row in compare:
            print(row.markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
