"""Wall time and accuracy of the grid solver (:func:`spt_dgpq.oracle.grid_min_reach_times`).

Usage::

    python benchmarks/grid_oracle.py --starts 1000 --exact-starts 100
    python benchmarks/grid_oracle.py --settings mountain-car --starts 200 --json out.json

For each setting, ``--starts`` starts are drawn with ``task.sample_initial`` (seed ``--seed``)
and the grid solver computes, on one grid, each start's approximate minimum reach time, its
resolution error and a greedy witness (a true upper bound). On the first ``--exact-starts``
starts (at most 20 for the mountain car, where it proves nothing) the exact oracle
(:func:`spt_dgpq.oracle.min_reach_times`, ``--exact-nodes`` nodes and ``--exact-seconds``
seconds per start) runs too, and where it proves the optimum ``t*`` the
table counts how often ``|value - t*| <= error + 1`` and how often the witness equals ``t*``
(a witness shorter than a proved optimum would be a bug: the script stops on one).

Settings:

* ``double-integrator``: ``examples/tasks/double_integrator.toml`` (2-D linear, 3 actions,
  ``T = 60``; no state bounds, so the grid covers the padded box of the sets);
* ``mountain-car``: a black-box user ``Dynamics`` written here (no step bounds declared):
  ``v' = clip(v + (a - 1) 0.001 - 0.0025 cos(3 x), -0.07, 0.07)``, ``x' = x + v'`` clipped to
  ``[-1.2, 0.6]`` with ``v' = 0`` at the left wall, actions ``a`` in ``{0, 1, 2}``, starts
  ``x in [-0.6, -0.4]``, ``v = 0``, target ``x >= 0.5`` and ``v >= 0``, ``T = 200``, state
  bounds ``[-1.2, 0.6] x [-0.07, 0.07]`` (the grid's region);
* ``dubins``: the 3-D Dubins car of ``examples/tasks/dubins_car.py`` (the setting of
  ``benchmarks/oracle_speed.py``; its declared step bounds let the exact oracle prove most
  optima), ``T = 80``, grid region ``[-0.5, 6.5] x [-2, 2] x [-pi, pi]``;
* ``two-mass``: the 4-D two-mass linear plant of ``benchmarks/oracle_speed.py``, ``T = 80``.

Per row: grid points per axis, spacing, starts, wall and CPU seconds of the grid solver (the
grids, the start values and both rollouts), witnesses found, mean value, mean error, mean
witness length; then the comparison with the exact oracle. Prints Markdown tables; ``--json``
also writes every row.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT / "benchmarks"))

from oracle_speed import dubins_env, two_mass_env  # noqa: E402

from spt_dgpq.envs import ReachAvoidEnv  # noqa: E402
from spt_dgpq.envs.factory import make_env  # noqa: E402
from spt_dgpq.envs.taskfile import TASK_ENV_ID, load_task  # noqa: E402
from spt_dgpq.oracle import grid_min_reach_times, min_reach_times  # noqa: E402
from spt_dgpq.sets import Ball, Box  # noqa: E402
from spt_dgpq.tasks import ReachAvoidTask  # noqa: E402

__all__ = ["MountainCar", "Row", "main", "mountain_car_env"]

FloatArray = NDArray[np.float64]


class MountainCar:
    """The mountain car as a black box: ``step`` and ``step_batch``, no step bounds.

    State ``(x, v)`` (position, velocity), control ``a`` in ``{0, 1, 2}`` (push left, none,
    right); see the module docstring for the update.
    """

    state_dim = 2
    control_dim = 1
    dt = 1.0

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """``(n, 2)`` states, ``(n, 1)`` controls -> ``(n, 2)`` next states."""
        pos, vel = x[:, 0], x[:, 1]
        vel = np.clip(vel + (u[:, 0] - 1.0) * 0.001 - 0.0025 * np.cos(3.0 * pos), -0.07, 0.07)
        pos = np.clip(pos + vel, -1.2, 0.6)
        vel = np.where((pos == -1.2) & (vel < 0.0), 0.0, vel)
        out: FloatArray = np.stack([pos, vel], axis=1)
        return out

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """One step of ``(2,)`` under ``(1,)``."""
        out: FloatArray = self.step_batch(x[None, :], u[None, :])[0]
        return out


def mountain_car_env() -> ReachAvoidEnv:
    """The mountain-car setting (see the module docstring)."""
    task = ReachAvoidTask(
        initial_set=Box([-0.6, 0.0], [-0.4, 0.0]),
        target=Box([0.5, 0.0], [0.6, 0.07]),
        unsafe=Ball([-1.0, 0.5], 0.01),  # far outside |v| <= 0.07: nothing is unsafe
        horizon=200,
        state_bounds=Box([-1.2, -0.07], [0.6, 0.07]),
    )
    return ReachAvoidEnv(MountainCar(), task, [0.0, 1.0, 2.0])


def double_integrator_env() -> ReachAvoidEnv:
    """``examples/tasks/double_integrator.toml``."""
    spec = load_task(_ROOT / "examples" / "tasks" / "double_integrator.toml")
    env = make_env(TASK_ENV_ID, "spt", spec.env_kwargs()).unwrapped
    assert isinstance(env, ReachAvoidEnv)
    return env


# key: (label, env factory, grid options)
SETTINGS: dict[str, tuple[str, Callable[[], ReachAvoidEnv], dict[str, Any]]] = {
    "double-integrator": ("double integrator (2-D linear), T=60", double_integrator_env, {}),
    "mountain-car": ("mountain car (2-D black box), T=200", mountain_car_env, {}),
    "dubins": (
        "Dubins car (3-D user Dynamics), T=80",
        dubins_env,
        {"region": ([-0.5, -2.0, -math.pi], [6.5, 2.0, math.pi])},
    ),
    "two-mass": ("two masses (4-D linear), T=80", two_mass_env, {}),
}
DEFAULT_SETTINGS = ["double-integrator", "mountain-car", "dubins", "two-mass"]
#: At most this many exact-oracle starts per setting (the exact search proves nothing for the
#: mountain car: every start runs out of its budget)
EXACT_CAP = {"mountain-car": 20}


@dataclass(frozen=True)
class Row:
    """One setting's figures."""

    setting: str
    points: str
    spacing: str
    starts: int
    wall_s: float
    cpu_s: float
    witnesses: int
    mean_value: float
    mean_error: float
    mean_witness: float
    exact_starts: int
    exact_proved: int
    within_error: int
    witness_optimal: int
    mean_witness_gap: float
    mean_abs_value_gap: float
    exact_unproved_better: int
    exact_wall_s: float

    def markdown(self) -> str:
        """The two Markdown table rows (timing, comparison)."""
        return (
            f"| {self.setting} | {self.points} | {self.spacing} | {self.starts} | "
            f"{self.wall_s:.2f} | {self.cpu_s:.2f} | {self.witnesses} | {_f(self.mean_value)} | "
            f"{_f(self.mean_error)} | {_f(self.mean_witness)} |"
        )

    def markdown_exact(self) -> str:
        """The comparison row."""
        return (
            f"| {self.setting} | {self.exact_starts} | {self.exact_proved} | "
            f"{self.within_error} | {self.witness_optimal} | {_f(self.mean_abs_value_gap)} | "
            f"{_f(self.mean_witness_gap)} | {self.exact_unproved_better} | "
            f"{self.exact_wall_s:.2f} |"
        )


HEADER = (
    "| setting | points | h | starts | wall s | CPU s | witnesses | mean value | mean error | "
    "mean witness |\n|---|---|---|---|---|---|---|---|---|---|"
)
HEADER_EXACT = (
    "| setting | starts | proved by the exact oracle | \\|value - t*\\| <= error + 1 | "
    "witness = t* | mean \\|value - t*\\| | mean witness - t* | exact unproved, shorter than "
    "the witness | exact wall s |\n|---|---|---|---|---|---|---|---|---|"
)


def _f(v: float) -> str:
    return f"{v:.2f}" if math.isfinite(v) else "-"


def _mean(vals: list[float]) -> float:
    vals = [v for v in vals if math.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def _cpu() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def run_setting(key: str, args: argparse.Namespace) -> Row:
    """The grid solver on ``args.starts`` starts of one setting, the exact oracle on a few."""
    label, make, opts = SETTINGS[key]
    env = make()
    starts = env.task.sample_initial(np.random.default_rng(args.seed), args.starts)
    options = dict(opts)
    if args.resolution is not None:
        options["resolution"] = args.resolution
    t0, c0 = time.perf_counter(), _cpu()
    res = grid_min_reach_times(env, starts, **options)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    n_ex = min(args.exact_starts, args.starts, EXACT_CAP.get(key, args.starts))
    t0 = time.perf_counter()
    exact = (
        min_reach_times(
            env,
            starts[:n_ex],
            jobs=args.jobs,
            max_nodes=args.exact_nodes,
            max_seconds=args.exact_seconds,
        )
        if n_ex
        else []
    )
    exact_wall = time.perf_counter() - t0
    within = optimal = better = 0
    gaps: list[float] = []
    value_gaps: list[float] = []
    proved = 0
    for g, e in zip(res, exact, strict=False):
        if e.proved and e.steps is not None:
            proved += 1
            if g.steps is not None and g.steps < e.steps:
                raise SystemExit(f"BUG: witness {g.steps} < proved optimum {e.steps}")
            within += abs(g.value - e.steps) <= g.error + 1
            optimal += g.steps == e.steps
            if g.steps is not None:
                gaps.append(g.steps - e.steps)
            value_gaps.append(abs(g.value - e.steps))
        elif e.steps is not None and (g.steps is None or e.steps < g.steps):
            better += 1
    r0 = res[0]
    return Row(
        setting=label,
        points=" x ".join(map(str, r0.points)),
        spacing=" x ".join(f"{h:.3g}" for h in r0.spacing),
        starts=len(res),
        wall_s=wall,
        cpu_s=cpu,
        witnesses=sum(r.steps is not None for r in res),
        mean_value=_mean([r.value for r in res]),
        mean_error=_mean([r.error for r in res]),
        mean_witness=_mean([float(r.steps) for r in res if r.steps is not None]),
        exact_starts=n_ex,
        exact_proved=proved,
        within_error=within,
        witness_optimal=optimal,
        mean_witness_gap=_mean(gaps),
        mean_abs_value_gap=_mean(value_gaps),
        exact_unproved_better=better,
        exact_wall_s=exact_wall,
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--starts", type=int, default=1000, help="starts per setting")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start sampler")
    parser.add_argument("--settings", nargs="*", default=DEFAULT_SETTINGS, choices=list(SETTINGS))
    parser.add_argument(
        "--resolution", type=int, default=None, help="grid points per axis [default: by d]"
    )
    parser.add_argument(
        "--exact-starts", type=int, default=100, help="starts also solved by the exact oracle"
    )
    parser.add_argument("--exact-nodes", type=int, default=200_000, help="its node budget")
    parser.add_argument(
        "--exact-seconds", type=float, default=10.0, help="its wall-clock budget per start"
    )
    parser.add_argument("--jobs", type=int, default=1, help="exact oracle worker processes")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the Markdown tables."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.starts < 1 or args.exact_starts < 0 or args.jobs < 1:
        parser.error("--starts and --jobs must be >= 1, --exact-starts >= 0")
    rows = [run_setting(k, args) for k in args.settings]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"`python benchmarks/grid_oracle.py {' '.join(sys.argv[1:] if argv is None else argv)}`"
        f" on {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), "
        f"load average {load:.1f}\n"
    )
    print(HEADER)
    for row in rows:
        print(row.markdown())
    print()
    print(HEADER_EXACT)
    for row in rows:
        print(row.markdown_exact())
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) for r in rows], indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
