"""Random reach-avoid tasks drawn from families, so that no learner default fits a fixed set.

Each *family* is a function ``family(rng) -> (ReachAvoidEnv, meta)`` that builds a task only
through the public API (``spt_dgpq.sets`` ``Box`` / ``Ball`` / ``Union``,
``spt_dgpq.tasks.ReachAvoidTask`` with ``state_bounds``, ``state_names`` and ``state_units``,
``spt_dgpq.envs.LinearSystem`` or a user ``Dynamics`` of ``benchmarks/random_plants.py``,
``spt_dgpq.envs.ReachAvoidEnv(dynamics, task, actions)``), with random units and scales:

* ``linear``: dimension 2-8, block-diagonal random modes (damped, lightly damped oscillatory,
  marginally stable, unstable), mixed by a random similarity, random ``B`` (1 input, or 2 for
  ``d >= 3``), controllability of ``(A, B)`` checked numerically (PBH test), 3-9 actions
  (levels of one input, or grids over 2 inputs), sampled at a random ``dt`` (exact ZOH); the
  state and input axes get random units (scales ``10^U(-1, 1)``). The target is the end region
  of a random bang-bang trajectory from the initial set's centre, so the task is reachable by
  construction; obstacles (``Ball`` / ``Box``, sometimes a ``Union`` of two) sit *on* the
  straight segment between the initial and target centres while that trajectory avoids them.
* ``pendulum``: swing-up of a point-mass pendulum whose torque limit is ``0.3 .. 0.7 m g l``
  (it cannot lift directly: it must pump energy); an over-speed band is unsafe.
* ``mountain_car``: a car in a sinusoidal valley with an inelastic left wall, thrust below the
  steepest slope's pull (it must first back up the other side); an over-speed band is unsafe.
* ``unicycle``: planar unicycle (fixed speed and 3-7 turn rates, or a speed x turn-rate grid of
  6 or 9 actions), ``Box`` obstacles (sometimes a ``Union``) across the straight path.
* ``cartpole``: a cart with a hanging pole (a gantry crane) and 3 or 5 forces: move the cart
  to a target region with the pole settled, never swinging past a random limit.

Every drawn task is checked feasible by an oracle on :data:`PROBES` starts of its initial set:
the exact oracle (``spt_dgpq.oracle.min_reach_times``, a node budget and no wall-clock budget,
so the result is machine-independent) for plants it has a bound for (linear, the unicycle's
declared step bounds), else the approximate grid solver (``grid_min_reach_times``; 2-D and
4-D black-box plants). A draw where fewer than :data:`MIN_FEASIBLE` of the probed starts have
a witness within ``T`` is redrawn (another attempt from the same seed). The record says which
oracle decided and whether the probed optima are proved or approximate.

Seeds (the rule of this benchmark)
----------------------------------
**Develop and tune only on DEV seeds** (:data:`DEV_SEEDS`, ``0 .. 999``). **Report only on the
REPORT seeds** (:data:`REPORT_SEEDS`, ``10_000 .. 10_039``: :data:`REPORT_SIZE` tasks, a fixed
function of that range), **drawn once**: never redraw, drop or reorder report tasks after
seeing results, and never look at them while choosing defaults. Task ``k`` of a split uses
seed ``base + k``; its family is ``FAMILY_CYCLE[seed % 8]`` (half linear, a quarter each of
the rest in every block of 8); attempt ``a`` of seed ``s`` draws from
``numpy.random.default_rng([s, a])``.

Usage::

    .venv/bin/python benchmarks/random_tasks.py --list dev --count 16
    .venv/bin/python benchmarks/random_tasks.py --list report
    .venv/bin/python benchmarks/random_tasks.py --describe 3 [--split report]
    .venv/bin/python benchmarks/random_tasks.py --run report --out runs/random
        [--seeds 3 --starts 300 --steps 40000 --methods spt-cpace,dqn --tasks 0,5]
    .venv/bin/python benchmarks/random_tasks.py --quick          # 2 dev tasks, < 2 min

The runner writes each drawn task as a task file (``OUT/tasks/<name>.toml``, user dynamics
as ``code = "random_plants.py:Class"`` with a copy of ``random_plants.py`` next to it, loaded
through ``load_task`` and so trusted by content hash), runs ``compare`` on each exactly as
``benchmarks/generality.py`` does (one shared process pool, resumable, the exact oracle with
the grid fallback for black-box plants) and writes ``OUT/random_tasks.md`` / ``.csv`` /
``.json``: the per-task x per-seed table against the optimum and SB3 DQN, the same per-seed
targets as the generality suite (success >= 99 % of feasible starts, collisions <= 0.5 %,
time / optimum <= 1.15, success >= DQN's), and which optima are approximate.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from spt_dgpq.envs import TASK_ENV_ID, LinearSystem, ReachAvoidEnv, load_task
from spt_dgpq.oracle import grid_min_reach_times, min_reach_times
from spt_dgpq.oracle.grid import MAX_GRID_DIM, is_black_box
from spt_dgpq.sets import Ball, Box, Union
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "DEV_SEEDS",
    "FAMILIES",
    "FAMILY_CYCLE",
    "REPORT_SEEDS",
    "REPORT_SIZE",
    "DrawnTask",
    "draw",
    "draw_split",
    "is_controllable",
    "main",
    "task_file_dict",
    "write_task_file",
]

FloatArray = NDArray[np.float64]
_HERE = Path(__file__).resolve().parent


def _sibling(name: str) -> ModuleType:
    """Import ``benchmarks/<name>.py`` once (registered under ``name``)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, _HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


plants = _sibling("random_plants")

#: Development seeds: tune and debug only on these.
DEV_SEEDS = range(0, 1000)
#: Number of report tasks.
REPORT_SIZE = 40
#: Report seeds: run once, report only these (disjoint from :data:`DEV_SEEDS`).
REPORT_SEEDS = range(10_000, 10_000 + REPORT_SIZE)
#: Starts of the initial set probed by the feasibility check.
PROBES = 5
#: Least share of probed starts with a witness within ``T`` (else the draw is redrawn).
MIN_FEASIBLE = 0.8
#: Attempts per seed before giving up.
MAX_ATTEMPTS = 25
#: Exact-oracle node budget per probed start in the feasibility check.
PROBE_NODES = 20_000
#: Family of a seed: ``FAMILY_CYCLE[seed % len(FAMILY_CYCLE)]``.
FAMILY_CYCLE = (
    "linear",
    "pendulum",
    "linear",
    "mountain_car",
    "linear",
    "unicycle",
    "linear",
    "cartpole",
)
_PLANTS_FILE = "random_plants.py"

_UNITS = ("m", "mm", "rad", "deg", "V", "A", "K", "m/s", "rad/s", "N", "bar", "")


# ---------------------------------------------------------------------- helpers
def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A uniform draw in ``[lo, hi)``, as a plain float."""
    return float(rng.uniform(lo, hi))


def _log_u(rng: np.random.Generator, lo: float, hi: float) -> float:
    """``10 ** U(lo, hi)``: a random scale over decades."""
    return float(10.0 ** rng.uniform(lo, hi))


def _plain(x: Any) -> Any:
    """Numpy arrays and scalars as plain lists / floats / ints (for task files and JSON)."""
    if isinstance(x, np.ndarray):
        return [_plain(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x)
    if isinstance(x, (np.integer, int)) and not isinstance(x, bool):
        return int(x)
    return x


def is_controllable(a: FloatArray, b: FloatArray, tol: float = 1e-7) -> bool:
    """PBH test: ``rank [A - lambda I, B] = d`` for every eigenvalue ``lambda`` of ``A``.

    Scale-robust compared with the rank of ``[B, AB, ...]``: each block is normalised by its
    largest singular value, and the rank is taken relative to ``tol``.

    Args:
        a: ``(d, d)`` state matrix (1/s).
        b: ``(d, m)`` input matrix.
        tol: Relative singular-value threshold.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64).reshape(a.shape[0], -1)
    d = a.shape[0]
    scale = np.linalg.norm(a, 2) + 1e-300
    bn = b / (np.linalg.norm(b, 2) + 1e-300)
    for lam in np.linalg.eigvals(a):
        m = np.hstack([(a - lam * np.eye(d)) / scale, bn.astype(complex)])
        s = np.linalg.svd(m, compute_uv=False)
        if s[d - 1] < tol * s[0]:
            return False
    return True


def _zoh(a: FloatArray, b: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretisation ``(Ad, Bd)`` at ``dt`` (s)."""
    d, m = b.shape
    big = np.zeros((d + m, d + m))
    big[:d, :d], big[:d, d:] = a * dt, b * dt
    e = expm(big)
    return e[:d, :d], e[:d, d:]


def _bang_bang(rng: np.random.Generator, n_actions: int, steps: int, zero: int | None) -> list[int]:
    """A random piecewise-constant action sequence (segments of 3 .. steps/2 steps)."""
    choices = [i for i in range(n_actions) if i != zero] or list(range(n_actions))
    seq: list[int] = []
    while len(seq) < steps:
        seg = int(rng.integers(3, max(4, steps // 2 + 1)))
        seq += [int(rng.choice(choices))] * seg
    return seq[:steps]


def _box_distance(p: FloatArray, low: FloatArray, high: FloatArray) -> float:
    """Euclidean distance from the point ``p`` to the box ``[low, high]``."""
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(low - p, p - high))))


def _names(prefix: str, d: int) -> tuple[str, ...]:
    return tuple(f"{prefix}{i + 1}" for i in range(d))


# ---------------------------------------------------------------------- linear family
def _linear_modes(
    rng: np.random.Generator, d: int, unstable_cap: float
) -> tuple[FloatArray, list[str]]:
    """Block-diagonal ``A`` (1/time unit) of random modes and the list of mode kinds."""
    blocks: list[FloatArray] = []
    kinds: list[str] = []
    size = 0
    while size < d:
        room = d - size
        kind = str(rng.choice(["damped", "light", "marginal", "unstable"]))
        wn = _u(rng, 0.3, 3.0)
        two = room >= 2 and (kind in ("damped", "light") or rng.random() < 0.6)
        if kind == "damped":
            z = _u(rng, 0.3, 0.9)
            blk = np.array([[0.0, 1.0], [-(wn**2), -2 * z * wn]]) if two else np.array([[-wn * z]])
        elif kind == "light":
            z = _u(rng, 0.005, 0.08)
            blk = np.array([[0.0, 1.0], [-(wn**2), -2 * z * wn]]) if two else np.array([[-wn * z]])
        elif kind == "marginal":
            if two:
                blk = (
                    np.array([[0.0, 1.0], [0.0, 0.0]])
                    if rng.random() < 0.5
                    else (np.array([[0.0, wn], [-wn, 0.0]]))
                )
            else:
                blk = np.array([[0.0]])
        else:
            rate = min(wn * _u(rng, 0.1, 0.5), unstable_cap)
            blk = np.array([[0.0, 1.0], [rate**2, 0.0]]) if two else np.array([[rate]])
        blocks.append(blk)
        kinds.append(f"{kind}{'(2)' if blk.shape[0] == 2 else '(1)'}")
        size += blk.shape[0]
    a = np.zeros((d, d))
    i = 0
    for blk in blocks:
        k = blk.shape[0]
        a[i : i + k, i : i + k] = blk
        i += k
    return a, kinds


def _linear_actions(rng: np.random.Generator, m: int) -> FloatArray:
    """3-9 discrete controls in normalised units (|u| <= 1): levels, or a 2-input grid."""
    if m == 1:
        k = int(rng.integers(3, 10))
        return np.linspace(-1.0, 1.0, k)[:, None]
    shape = [(2, 2), (2, 3), (3, 2), (3, 3), (2, 4), (4, 2)][int(rng.integers(0, 6))]
    g0, g1 = np.linspace(-1.0, 1.0, shape[0]), np.linspace(-1.0, 1.0, shape[1])
    return np.array([[x, y] for x in g0 for y in g1])


def _obstacles_on_segment(
    rng: np.random.Generator,
    z0: FloatArray,
    z1: FloatArray,
    traj: FloatArray,
    avoid: Sequence[tuple[FloatArray, FloatArray]],
    count: int,
) -> list[tuple[str, FloatArray, float, FloatArray]] | None:
    """``count`` obstacles centred on the segment ``z0 -> z1`` that ``traj`` avoids.

    Returns ``(kind, centre, radius, half_widths)`` per obstacle (a box lies inside the ball
    of that radius), or ``None`` when the trajectory passes too close to every placement.
    """
    seg = float(np.linalg.norm(z1 - z0))
    fracs = [_u(rng, 0.35, 0.65)] if count == 1 else [_u(rng, 0.25, 0.45), _u(rng, 0.55, 0.75)]
    out = []
    for f in fracs:
        c = z0 + f * (z1 - z0)
        clear = float(np.min(np.linalg.norm(traj - c, axis=1)))
        room = min([clear / 1.15] + [0.8 * _box_distance(c, lo, hi) for lo, hi in avoid])
        r = min(_u(rng, 0.12, 0.3) * seg / count, room)
        if r < 0.04 * seg:
            return None
        w = rng.uniform(0.5, 1.5, z0.shape[0])
        half = r * w / np.linalg.norm(w)
        out.append(("ball" if rng.random() < 0.5 else "box", c, r, half))
    return out


def linear_family(rng: np.random.Generator) -> tuple[ReachAvoidEnv, dict[str, Any]]:
    """A random controllable linear plant (``d`` 2-8) with a reach task and obstacles.

    Parameter ranges: ``d`` 2-8; modes ``damped`` (zeta 0.3-0.9), ``light`` (zeta
    0.005-0.08), ``marginal`` (double integrator, undamped oscillator or integrator),
    ``unstable`` (rate <= 1.2 / (L dt)); natural frequencies 0.3-3 per time unit, the time unit
    ``10^U(-1, 0.7)`` s, ``dt`` 0.05-0.2 time units; 1 input (or 2 for ``d >= 3`` with
    probability 0.4), 3-9 actions; state / input scales ``10^U(-1, 1)``; bang-bang
    reference trajectory of L = 15-100 steps; ``T = clip(L * U(1.4, 2.2), 30, 300)``;
    obstacles on the segment with probability 0.8 (a union of two with 0.3), else one ball
    off the path.

    Raises:
        RuntimeError: No admissible draw in this attempt (the caller redraws).
    """
    d = int(rng.integers(2, 9))
    m = 2 if d >= 3 and rng.random() < 0.4 else 1
    tau = _log_u(rng, -1.0, 0.7)  # time unit (s)
    dt_rel = _u(rng, 0.05, 0.2)
    steps = int(rng.integers(15, 101 if d <= 5 else 61))
    a_z, kinds = _linear_modes(rng, d, unstable_cap=1.2 / (steps * dt_rel))
    p = np.eye(d) + 0.35 * rng.standard_normal((d, d)) / math.sqrt(d)
    if np.linalg.cond(p) > 20:
        raise RuntimeError("ill-conditioned mixing")
    a_z = p @ a_z @ np.linalg.inv(p)
    b_z = rng.standard_normal((d, m))
    if not is_controllable(a_z, b_z):
        raise RuntimeError("uncontrollable draw")
    levels = _linear_actions(rng, m)
    ad, bd = _zoh(a_z, b_z, dt_rel)
    zero = next((i for i, u in enumerate(levels) if np.allclose(u, 0.0)), None)
    z0 = rng.uniform(-1.0, 1.0, d)
    seq = _bang_bang(rng, len(levels), steps, zero)
    free = [z0]
    forced = [np.zeros(d)]
    for k in seq:
        free.append(ad @ free[-1])
        forced.append(ad @ forced[-1] + bd @ levels[k])
    push = float(np.linalg.norm(forced[-1]))
    if push < 1e-9:
        raise RuntimeError("no control authority")
    beta = _u(rng, 1.0, 2.5) * math.sqrt(d) / push
    traj = np.array(free) + beta * np.array(forced)
    b_z = b_z * beta
    z1 = traj[-1]
    hw0 = rng.uniform(0.03, 0.12, d)
    phi = np.linalg.matrix_power(ad, steps)
    dev = np.abs(phi) @ hw0
    seg = float(np.linalg.norm(z1 - z0))
    hw1 = dev * _u(rng, 0.8, 1.5) + _u(rng, 0.08, 0.2) * max(1.0, seg / math.sqrt(d))
    init_box = (z0 - hw0, z0 + hw0)
    target_box = (z1 - hw1, z1 + hw1)
    on_segment = bool(rng.random() < 0.8)
    count = 2 if on_segment and rng.random() < 0.3 else 1
    if on_segment:
        obs = _obstacles_on_segment(rng, z0, z1, traj, [init_box, target_box], count)
        if obs is None:
            raise RuntimeError("reference trajectory crosses the obstacles")
    else:  # one ball off the path, perpendicular to the segment
        normal = rng.standard_normal(d)
        normal -= normal @ (z1 - z0) / max(seg**2, 1e-12) * (z1 - z0)
        normal /= np.linalg.norm(normal) + 1e-12
        c = 0.5 * (z0 + z1) + normal * _u(rng, 0.8, 1.5) * max(seg, 1.0)
        clear = float(np.min(np.linalg.norm(traj - c, axis=1)))
        r = min(0.3 * max(seg, 1.0), clear / 1.15)
        obs = [("ball", c, r, r * np.ones(d) / math.sqrt(d))]

    # random units: x = S z, u = q v
    s = np.array([_log_u(rng, -1.0, 1.0) for _ in range(d)])
    q = np.array([_log_u(rng, -1.0, 1.0) for _ in range(m)])
    a = (s[:, None] * a_z / s[None, :]) / tau
    b = (s[:, None] * b_z / q[None, :]) / tau
    dt = dt_rel * tau
    actions = levels * q[None, :]
    members: list[Any] = []
    for kind, c, r, half in obs:
        if kind == "ball":
            members.append(Ball(s * c, r * float(s.min())))
        else:
            members.append(Box(s * (c - half), s * (c + half)))
    unsafe = members[0] if len(members) == 1 else Union(members)
    pts = np.vstack([traj, *init_box, *target_box]) * s
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    units = tuple(str(rng.choice(_UNITS)) for _ in range(d))
    task = ReachAvoidTask(
        initial_set=Box(s * init_box[0], s * init_box[1]),
        target=Box(s * target_box[0], s * target_box[1]),
        unsafe=unsafe,
        horizon=int(np.clip(round(steps * _u(rng, 1.4, 2.2)), 30, 300)),
        state_bounds=Box(lo - 2.0 * span, hi + 2.0 * span),
        state_names=_names("state q", d),
        state_units=units,
    )
    env = ReachAvoidEnv(LinearSystem(a, b, dt), task, actions[:, 0] if m == 1 else actions)
    if np.any(task.is_unsafe(traj * s)):
        raise RuntimeError("reference trajectory is unsafe after scaling")
    meta = {
        "family": "linear",
        "modes": kinds,
        "inputs": m,
        "time_unit_s": tau,
        "reference_steps": steps,
        "controllable": is_controllable(a, b),
        "obstacle_on_segment": on_segment,
        "segment": [_plain(s * z0), _plain(s * z1)],
        "dynamics": {"type": "linear", "A": _plain(a), "B": _plain(b), "dt": dt},
        "actions": _plain(actions[:, 0] if m == 1 else actions),
        "description": f"random {d}-D linear plant ({', '.join(kinds)}), {m} input(s)",
    }
    return env, meta


# ---------------------------------------------------------------------- nonlinear families
def _user_env(
    cls_name: str, kwargs: dict[str, Any], task: ReachAvoidTask, actions: FloatArray
) -> ReachAvoidEnv:
    plant = getattr(plants, cls_name)(**kwargs)
    return ReachAvoidEnv(plant, task, actions)


def _band_union(
    d: int, axis: int, lim: float, bound: float, lo: FloatArray, hi: FloatArray
) -> Union:
    """Two boxes ``|x[axis]| in [lim, bound]`` spanning ``[lo, hi]`` in the other axes."""
    a_lo, a_hi = lo.copy(), hi.copy()
    a_lo[axis], a_hi[axis] = lim, bound
    b_lo, b_hi = lo.copy(), hi.copy()
    b_lo[axis], b_hi[axis] = -bound, -lim
    return Union([Box(a_lo, a_hi), Box(b_lo, b_hi)])


def pendulum_family(rng: np.random.Generator) -> tuple[ReachAvoidEnv, dict[str, Any]]:
    """Swing-up: torque limit 0.3-0.7 ``m g l``, so the pendulum must pump energy.

    Ranges: mass 0.2-3 kg, length 0.3-2 m, damping 0-0.05 ``m l^2 sqrt(g/l)``, 3/5/7 torque
    levels, ``dt`` 0.02-0.04 of the small-swing period, ``T`` 120-300; target within
    0.2-0.4 rad of upright at speed <= 0.5-1.5 ``sqrt(g/l)``; over-speed beyond 2.6-3.5
    ``sqrt(g/l)`` unsafe. No obstacle on the straight path (``obstacle_on_segment`` false).
    """
    mass, length, g = _u(rng, 0.2, 3.0), _u(rng, 0.3, 2.0), 9.81
    w0 = math.sqrt(g / length)
    damping = _u(rng, 0.0, 0.05) * mass * length**2 * w0
    umax = _u(rng, 0.3, 0.7) * mass * g * length
    k = int(rng.choice([3, 5, 7]))
    dt = _u(rng, 0.02, 0.04) * 2 * math.pi / w0
    tol, om_tol = _u(rng, 0.2, 0.4), _u(rng, 0.5, 1.5) * w0
    lim = _u(rng, 2.6, 3.5) * w0
    bound = 1.25 * lim
    lo, hi = np.array([-math.pi, -bound]), np.array([math.pi, bound])
    target = Union(
        [
            Box([math.pi - tol, -om_tol], [math.pi, om_tol]),
            Box([-math.pi, -om_tol], [-math.pi + tol, om_tol]),
        ]
    )
    task = ReachAvoidTask(
        initial_set=Box([-0.2, -0.2 * w0], [0.2, 0.2 * w0]),
        target=target,
        unsafe=_band_union(2, 1, lim, bound, lo, hi),
        horizon=int(rng.integers(120, 301)),
        state_bounds=Box(lo, hi),
        state_names=("angle from hanging", "angular velocity"),
        state_units=("rad", "rad/s"),
    )
    kwargs = {"mass": mass, "length": length, "gravity": g, "damping": damping, "dt": dt}
    actions = np.linspace(-umax, umax, k)
    env = _user_env("SwingPendulum", kwargs, task, actions)
    meta = {
        "family": "pendulum",
        "torque_over_mgl": umax / (mass * g * length),
        "obstacle_on_segment": False,
        "dynamics": {"code": f"{_PLANTS_FILE}:SwingPendulum", "kwargs": kwargs},
        "actions": _plain(actions),
        "description": f"pendulum swing-up, |u| <= {umax / (mass * g * length):.2f} m g l",
    }
    return env, meta


def mountain_car_family(rng: np.random.Generator) -> tuple[ReachAvoidEnv, dict[str, Any]]:
    """Mountain car: thrust 0.3-0.7 of the steepest pull, so the car must back up first.

    Ranges: length unit ``10^U(-1, 1.5)`` m, hill amplitude 0.1-0.4 units, wavenumber 1.5-3
    per unit, friction 0-0.05 ``w0``, 3/5 thrust levels, ``dt`` 0.02-0.05 of the valley's
    period, ``T`` 100-300; target past the right crest (within 0-0.15 half-wavelengths);
    over-speed beyond 1.5-2.5 times the free-fall speed of the full height unsafe.
    """
    unit = _log_u(rng, -1.0, 1.5)
    height, kw, g = _u(rng, 0.1, 0.4) * unit, _u(rng, 1.5, 3.0) / unit, 9.81
    half = math.pi / kw  # half wavelength (m)
    w0 = math.sqrt(g * height * kw**2)
    pull = g * height * kw
    umax = _u(rng, 0.3, 0.7) * pull
    valley, crest = -0.5 * half, 0.5 * half
    wall = -1.5 * half + _u(rng, 0.1, 0.3) * half
    goal = crest - _u(rng, 0.0, 0.15) * half
    right = crest + 0.5 * half
    vlim = _u(rng, 1.5, 2.5) * math.sqrt(2 * g * 2 * height)
    bound = 1.25 * vlim
    lo, hi = np.array([wall - 0.05 * half, -bound]), np.array([right, bound])
    task = ReachAvoidTask(
        initial_set=Box([valley - 0.1 * half, -0.02 * vlim], [valley + 0.1 * half, 0.02 * vlim]),
        target=Box([goal, -bound], [right, bound]),
        unsafe=_band_union(2, 1, vlim, bound, lo, hi),
        horizon=int(rng.integers(100, 301)),
        state_bounds=Box(lo, hi),
        state_names=("position", "velocity"),
        state_units=("m", "m/s"),
    )
    kwargs = {
        "height": height,
        "wavenumber": kw,
        "wall": wall,
        "gravity": g,
        "friction": _u(rng, 0.0, 0.05) * w0,
        "dt": _u(rng, 0.02, 0.05) * 2 * math.pi / w0,
    }
    actions = np.linspace(-umax, umax, int(rng.choice([3, 5])))
    env = _user_env("HillCar", kwargs, task, actions)
    meta = {
        "family": "mountain_car",
        "thrust_over_pull": umax / pull,
        "obstacle_on_segment": False,
        "dynamics": {"code": f"{_PLANTS_FILE}:HillCar", "kwargs": kwargs},
        "actions": _plain(actions),
        "description": f"mountain car, thrust {umax / pull:.2f} of the steepest pull",
    }
    return env, meta


def unicycle_family(rng: np.random.Generator) -> tuple[ReachAvoidEnv, dict[str, Any]]:
    """Unicycle to a box target across box obstacles (sometimes a union of two).

    Ranges: speed ``10^U(-0.5, 1)`` m/s, ``dt`` 0.05-0.2 s, straight distance 25-90 steps of
    ``v dt`` in a random direction, turn radius 0.05-0.25 of it; one input (3/5/7 turn rates)
    or two (speeds {v/2, v} or {v/3, 2v/3, v} x 3 turn rates); start heading within +-1 rad of
    the target direction; ``T = clip(N * U(1.6, 2.5), 30, 300)``; obstacles centred on the
    straight segment (half-sides 0.08-0.2 of the distance, any heading).

    Raises:
        RuntimeError: An obstacle would cover the initial or target set (redraw).
    """
    v, dt = _log_u(rng, -0.5, 1.0), _u(rng, 0.05, 0.2)
    ell = v * dt
    n = int(rng.integers(25, 91))
    dist = n * ell
    psi = _u(rng, -math.pi, math.pi)
    c0 = rng.uniform(-1.0, 1.0, 2) * dist
    c1 = c0 + dist * np.array([math.cos(psi), math.sin(psi)])
    w = v / (_u(rng, 0.05, 0.25) * dist)
    two = bool(rng.random() < 0.4)
    if two:
        speeds = [v / 2, v] if rng.random() < 0.5 else [v / 3, 2 * v / 3, v]
        actions = np.array([[sp, ww] for sp in speeds for ww in (-w, 0.0, w)])
    else:
        actions = np.linspace(-w, w, int(rng.choice([3, 5, 7])))
    h0 = psi + _u(rng, -1.0, 1.0)
    h0 = (h0 + math.pi) % (2 * math.pi) - math.pi
    hh = _u(rng, 0.1, 0.4)
    p0 = _u(rng, 0.5, 2.0) * ell
    init = Box(
        [c0[0] - p0, c0[1] - p0, max(-math.pi, h0 - hh)],
        [c0[0] + p0, c0[1] + p0, min(math.pi, h0 + hh)],
    )
    t_half = max(_u(rng, 0.05, 0.12) * dist, 2 * ell)
    target = Box([c1[0] - t_half, c1[1] - t_half, -4.0], [c1[0] + t_half, c1[1] + t_half, 4.0])
    count = 2 if rng.random() < 0.3 else 1
    fracs = [_u(rng, 0.4, 0.6)] if count == 1 else [_u(rng, 0.3, 0.4), _u(rng, 0.6, 0.7)]
    members = []
    for f in fracs:
        c = c0 + f * (c1 - c0)
        half = rng.uniform(0.08, 0.2, 2) * dist / count
        room = min(_box_distance(c, c0 - p0, c0 + p0), _box_distance(c, c1 - t_half, c1 + t_half))
        if float(np.linalg.norm(half)) > 0.8 * room:
            raise RuntimeError("obstacle covers the initial or target set")
        members.append(
            Box([c[0] - half[0], c[1] - half[1], -4.0], [c[0] + half[0], c[1] + half[1], 4.0])
        )
    unsafe = members[0] if count == 1 else Union(members)
    lo = np.minimum(c0, c1) - 0.6 * dist
    hi = np.maximum(c0, c1) + 0.6 * dist
    task = ReachAvoidTask(
        initial_set=init,
        target=target,
        unsafe=unsafe,
        horizon=int(np.clip(round(n * _u(rng, 1.6, 2.5)), 30, 300)),
        state_bounds=Box([lo[0], lo[1], -4.0], [hi[0], hi[1], 4.0]),
        state_names=("position x", "position y", "heading"),
        state_units=("m", "m", "rad"),
    )
    kwargs = {"speed": v, "two_inputs": two, "dt": dt}
    env = _user_env("Unicycle", kwargs, task, actions)
    meta = {
        "family": "unicycle",
        "obstacle_on_segment": True,
        "segment": [[*_plain(c0), h0], [*_plain(c1), 0.0]],
        "dynamics": {"code": f"{_PLANTS_FILE}:Unicycle", "kwargs": kwargs},
        "actions": _plain(actions),
        "description": f"unicycle, {len(actions)} actions, {count} obstacle(s) on the path",
    }
    return env, meta


def cartpole_family(rng: np.random.Generator) -> tuple[ReachAvoidEnv, dict[str, Any]]:
    """Cart with a hanging pole (gantry crane), 3 or 5 forces: move it, pole settled.

    Ranges: cart 0.5-5 kg, pole 0.05-0.5 of it, length 0.3-1.5 m, force limit 0.15-0.4
    ``(M + m) g``, distance 1-3 pole lengths, ``dt`` 0.03-0.06 of the swing period,
    ``T = clip(U(2.5, 4) * 2 sqrt(D / a) / dt, 30, 300)``; target: the cart within 0.1-0.2 D
    of D, speed <= 0.3-0.6 ``sqrt(a D)``, the pole within 0.2-0.35 rad; swing beyond 0.5-0.9
    rad unsafe.
    """
    big_m = _u(rng, 0.5, 5.0)
    m = _u(rng, 0.05, 0.5) * big_m
    ell, g = _u(rng, 0.3, 1.5), 9.81
    acc = _u(rng, 0.15, 0.4) * g
    fmax = acc * (big_m + m)
    dist = _u(rng, 1.0, 3.0) * ell
    w0 = math.sqrt(g * (big_m + m) / (big_m * ell))
    dt = _u(rng, 0.03, 0.06) * 2 * math.pi / w0
    t_move = 2 * math.sqrt(dist / acc)
    vs = math.sqrt(acc * dist)
    phi_max = _u(rng, 0.5, 0.9)
    phi_b = phi_max + 0.3
    lo = np.array([-0.5 * dist - ell, -2.5 * vs, -phi_b, -4.0 * w0])
    hi = np.array([1.5 * dist + ell, 2.5 * vs, phi_b, 4.0 * w0])
    pt, vt, ft = _u(rng, 0.1, 0.2) * dist, _u(rng, 0.3, 0.6) * vs, _u(rng, 0.2, 0.35)
    task = ReachAvoidTask(
        initial_set=Box(
            [-0.05 * dist, -0.02 * vs, -0.05, -0.05 * w0], [0.05 * dist, 0.02 * vs, 0.05, 0.05 * w0]
        ),
        target=Box([dist - pt, -vt, -ft, lo[3]], [dist + pt, vt, ft, hi[3]]),
        unsafe=_band_union(4, 2, phi_max, phi_b, lo, hi),
        horizon=int(np.clip(round(_u(rng, 2.5, 4.0) * t_move / dt), 30, 300)),
        state_bounds=Box(lo, hi),
        state_names=("cart position", "cart velocity", "pole angle", "pole rate"),
        state_units=("m", "m/s", "rad", "rad/s"),
    )
    kwargs = {
        "cart_mass": big_m,
        "pole_mass": m,
        "length": ell,
        "gravity": g,
        "inverted": False,
        "dt": dt,
    }
    actions = np.linspace(-fmax, fmax, int(rng.choice([3, 5])))
    env = _user_env("CartPole", kwargs, task, actions)
    meta = {
        "family": "cartpole",
        "obstacle_on_segment": False,
        "dynamics": {"code": f"{_PLANTS_FILE}:CartPole", "kwargs": kwargs},
        "actions": _plain(actions),
        "description": f"cart with a hanging pole, |F| <= {fmax:.3g} N, swing <= {phi_max:.2f} rad",
    }
    return env, meta


#: The families by name.
FAMILIES: dict[str, Callable[[np.random.Generator], tuple[ReachAvoidEnv, dict[str, Any]]]] = {
    "linear": linear_family,
    "pendulum": pendulum_family,
    "mountain_car": mountain_car_family,
    "unicycle": unicycle_family,
    "cartpole": cartpole_family,
}


# ---------------------------------------------------------------------- feasibility
def check_feasible(env: ReachAvoidEnv, seed: int, probes: int = PROBES) -> dict[str, Any]:
    """Probe ``probes`` starts of the initial set with an oracle.

    The exact oracle (node budget :data:`PROBE_NODES`, no wall-clock budget: deterministic)
    when it has a bound for the plant; the grid solver for a black-box plant of at most
    :data:`~spt_dgpq.oracle.grid.MAX_GRID_DIM` dimensions.

    Returns:
        ``oracle`` (``"exact"`` / ``"grid"``), ``optimum`` (``"proved"`` when every
        feasible probe's optimum is proved, else ``"approximate"``), ``feasible`` (share of
        probes with a witness within ``T``), ``steps`` (the witnesses' lengths, ``None``
        for none) and ``proved`` per probe.
    """
    task = env.task
    starts = task.sample_initial(np.random.default_rng([seed, 7_777]), probes)
    black = is_black_box(env)
    if black and task.dim <= MAX_GRID_DIM:
        kind = "grid"
        grid = grid_min_reach_times(env, starts)
        steps = [g.steps for g in grid]
        proved = [bool(g.proved) for g in grid]
    else:
        kind = "exact"
        res = min_reach_times(env, starts, max_nodes=PROBE_NODES)
        steps = [r.steps for r in res]
        proved = [bool(r.proved) for r in res]
    ok = [s is not None and s <= task.horizon for s in steps]
    feasible_proved = [p for p, o in zip(proved, ok, strict=True) if o]
    return {
        "oracle": kind,
        "optimum": "proved" if feasible_proved and all(feasible_proved) else "approximate",
        "feasible": sum(ok) / len(ok),
        "steps": steps,
        "proved": proved,
    }


# ---------------------------------------------------------------------- drawing
@dataclass
class DrawnTask:
    """One drawn (and feasibility-checked) task.

    Attributes:
        seed: Its seed (a dev or report seed).
        attempt: The attempt that passed the check.
        family: The family's name.
        env: The environment.
        meta: The family's record (dynamics table, actions, parameters, segment).
        feasibility: :func:`check_feasible`'s record.
    """

    seed: int
    attempt: int
    family: str
    env: ReachAvoidEnv
    meta: dict[str, Any]
    feasibility: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """``<family>_s<seed>`` (file and folder name)."""
        return f"{self.family}_s{self.seed}"

    def row(self) -> dict[str, Any]:
        """One summary row: family, dim, actions, horizon, dt, oracle kind, optimum."""
        t = self.env.task
        return {
            "name": self.name,
            "seed": self.seed,
            "family": self.family,
            "dim": t.dim,
            "actions": int(self.env.controls.shape[0]),
            "horizon": t.horizon,
            "dt_s": float(self.env.dynamics.dt),
            "oracle": self.feasibility.get("oracle"),
            "optimum": self.feasibility.get("optimum"),
            "feasible": self.feasibility.get("feasible"),
            "probe_steps": self.feasibility.get("steps"),
            "attempt": self.attempt,
            "obstacle_on_segment": self.meta.get("obstacle_on_segment"),
        }


def family_of(seed: int) -> str:
    """The family of a seed: ``FAMILY_CYCLE[seed % 8]``."""
    return FAMILY_CYCLE[seed % len(FAMILY_CYCLE)]


def draw_unchecked(seed: int, attempt: int = 0) -> tuple[ReachAvoidEnv, dict[str, Any]]:
    """The family's draw of ``(seed, attempt)``, without the oracle check.

    Raises:
        RuntimeError: The family rejected this attempt (e.g. an uncontrollable draw).
    """
    return FAMILIES[family_of(seed)](np.random.default_rng([seed, attempt]))


def draw(seed: int, check: bool = True) -> DrawnTask:
    """The task of ``seed``: the first attempt that builds and passes :func:`check_feasible`.

    Args:
        seed: A dev or report seed.
        check: Run the oracle check (``False``: the first attempt that builds).

    Raises:
        RuntimeError: No attempt of :data:`MAX_ATTEMPTS` passed.
    """
    from spt_dgpq._errors import ConfigError

    for attempt in range(MAX_ATTEMPTS):
        try:
            env, meta = draw_unchecked(seed, attempt)
        except (RuntimeError, ConfigError):
            continue
        if not check:
            return DrawnTask(seed, attempt, meta["family"], env, meta)
        feas = check_feasible(env, seed * 1000 + attempt)
        if feas["feasible"] >= MIN_FEASIBLE:
            return DrawnTask(seed, attempt, meta["family"], env, meta, feas)
    raise RuntimeError(f"seed {seed}: no feasible draw in {MAX_ATTEMPTS} attempts")


def split_seeds(split: str, count: int | None = None) -> list[int]:
    """The seeds of ``"dev"`` (the first ``count``, default 16) or ``"report"`` (all 40)."""
    if split == "report":
        return list(REPORT_SEEDS)[: count or REPORT_SIZE]
    if split == "dev":
        return list(DEV_SEEDS)[: count or 16]
    raise ValueError(f"split: 'dev' or 'report' (got {split!r})")


def draw_split(split: str, count: int | None = None, check: bool = True) -> list[DrawnTask]:
    """Draw the tasks of a split (see :func:`split_seeds`)."""
    return [draw(s, check) for s in split_seeds(split, count)]


# ---------------------------------------------------------------------- task files
def task_file_dict(t: DrawnTask) -> dict[str, Any]:
    """The task-file table of a drawn task (the TOML schema of ``docs/tasks.md``)."""
    task = t.env.task
    td = task.to_dict()
    out: dict[str, Any] = {
        "name": t.name,
        "description": t.meta["description"],
        "horizon": task.horizon,
        "actions": t.meta["actions"],
        "safety_margin": task.safety_margin,
        "state_names": list(task.state_names or ()),
        "state_units": list(task.state_units or ()),
        "dynamics": t.meta["dynamics"],
        "initial_set": td["initial_set"],
        "target": td["target"],
        "unsafe": td["unsafe"],
    }
    if td.get("state_bounds") is not None:
        out["state_bounds"] = td["state_bounds"]
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise ValueError(f"non-finite number {f} in a task file")
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(table: dict[str, Any], header: str = "") -> str:
    """A task-file table as TOML text (tables for the sets, inline tables for members)."""
    lines = [f"# {line}" for line in header.splitlines()]
    tables = {k: v for k, v in table.items() if isinstance(v, dict)}
    for k, v in table.items():
        if k not in tables:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in tables.items():
        lines.append(f"\n[{k}]")
        sub = {kk: vv for kk, vv in v.items() if isinstance(vv, dict)}
        for kk, vv in v.items():
            if kk not in sub:
                lines.append(f"{kk} = {_toml_value(vv)}")
        for kk, vv in sub.items():
            lines.append(f"\n[{k}.{kk}]")
            lines += [f"{a} = {_toml_value(b)}" for a, b in vv.items()]
    return "\n".join(lines) + "\n"


def write_task_file(t: DrawnTask, folder: Path) -> Path:
    """Write ``folder/<name>.toml`` (and, for user dynamics, ``random_plants.py`` next to it)."""
    folder.mkdir(parents=True, exist_ok=True)
    if "code" in t.meta["dynamics"]:
        dst = folder / _PLANTS_FILE
        src = _HERE / _PLANTS_FILE
        if not dst.exists() or dst.read_bytes() != src.read_bytes():
            shutil.copyfile(src, dst)
    header = (
        f"Drawn by benchmarks/random_tasks.py: seed {t.seed}, attempt {t.attempt}, family "
        f"{t.family}.\nFeasibility: {t.feasibility.get('oracle')} oracle, optimum "
        f"{t.feasibility.get('optimum')}, probe steps {t.feasibility.get('steps')}."
    )
    path = folder / f"{t.name}.toml"
    text = to_toml(task_file_dict(t), header)
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------- listing
def table(tasks: Sequence[DrawnTask]) -> str:
    """A Markdown table of drawn tasks (family, dim, actions, horizon, oracle kind)."""
    lines = [
        "| # | name | family | dim | actions | horizon | dt (s) | oracle | optimum | "
        "feasible probes | probe steps | obstacle on path |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, t in enumerate(tasks):
        r = t.row()
        lines.append(
            f"| {i} | {r['name']} | {r['family']} | {r['dim']} | {r['actions']} | "
            f"{r['horizon']} | {r['dt_s']:.3g} | {r['oracle']} | {r['optimum']} | "
            f"{r['feasible']:.0%} | {r['probe_steps']} | {r['obstacle_on_segment']} |"
        )
    return "\n".join(lines) + "\n"


def describe(t: DrawnTask) -> str:
    """Everything about one drawn task: its row, its family's record and its task file."""
    head = json.dumps(
        {**t.row(), **{k: v for k, v in t.meta.items() if k not in ("dynamics", "actions")}},
        indent=2,
        default=str,
    )
    return head + "\n\n" + to_toml(task_file_dict(t))


# ---------------------------------------------------------------------- runner
#: ``--quick``: two dev tasks, one seed, few starts, a few hundred steps.
QUICK: dict[str, Any] = {"steps": 300, "starts": 6, "seeds": 1, "tasks": [10, 1], "split": "dev"}
#: Oracle node budget per start in the runs: black-box plants go to the grid fallback.
RUN_NODES = {"exact": 200_000, "grid": 2_000}


def _configs(args: argparse.Namespace, drawn: Sequence[DrawnTask], folder: Path) -> dict[str, Any]:
    from spt_dgpq.studies.compare.runner import CompareConfig

    out = {}
    for t in drawn:
        spec = load_task(write_task_file(t, folder))
        nodes = RUN_NODES[t.feasibility.get("oracle", "exact")]
        out[t.name] = CompareConfig(
            env_id=TASK_ENV_ID,
            env_kwargs=spec.env_kwargs(),
            label=t.name,
            steps=args.steps,
            seeds=args.seeds,
            seed=0,
            starts=args.starts,
            jobs=args.jobs,
            max_nodes=min(nodes, args.max_nodes) if args.max_nodes else nodes,
            methods=tuple(args.methods),
            figures=False,
            learner=dict(args.learner),
        )
    return out


def run_tasks(
    args: argparse.Namespace, echo: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Draw the chosen tasks of the split, write their files and run ``compare`` on each."""
    from spt_dgpq._io import atomic_write_json, atomic_write_text
    from spt_dgpq.pipeline.lock import writer_lock
    from spt_dgpq.pipeline.rundir import claim_dir
    from spt_dgpq.studies.compare.runner import compare_session, execute_tasks, finish_compare

    gen = _sibling("generality")
    say = echo or (lambda m: print(m, file=sys.stderr, flush=True))
    wanted = max(args.tasks) + 1 if args.tasks and args.run == "dev" else None
    seeds = split_seeds(args.run, max(16, wanted) if wanted else None)
    bad = [i for i in args.tasks or () if not 0 <= i < len(seeds)]
    if bad:
        raise SystemExit(f"--tasks: {bad} out of range: the {args.run} split has {len(seeds)}")
    chosen = [seeds[i] for i in args.tasks] if args.tasks else seeds
    t0 = time.perf_counter()
    drawn = [draw(s) for s in chosen]
    say(f"random_tasks: drew {len(drawn)} task(s) in {time.perf_counter() - t0:.1f} s")
    out = claim_dir(args.out, "--out")
    configs = _configs(args, drawn, out / "tasks")
    by_name = {t.name: t for t in drawn}
    settings = {
        "split": args.run,
        "seeds": args.seeds,
        "steps": args.steps,
        "starts": args.starts,
        "jobs": args.jobs,
        "methods": list(args.methods),
        "learner": dict(args.learner),
        "tasks": [t.name for t in drawn],
        "quick": bool(args.quick),
    }

    def write(plans: dict[str, Any], failed: Sequence[str] = ()) -> dict[str, Any]:
        rows: list[dict[str, Any]] = []
        for name, plan in plans.items():
            rows += [{"task": name, **r} for r in plan.seed_rows()]
        summary = gen.summarize(rows, args.seeds)
        tasks_md = table(drawn)
        approx = [
            n for n, t in by_name.items() if t.feasibility.get("optimum") != "proved"
        ] + sorted({r["task"] for r in rows if r.get("approximate_optima")})
        md = (
            f"# Random tasks ({args.run} split)\n\nsteps {args.steps}, seeds {args.seeds}, "
            f"starts {args.starts}; wall {time.perf_counter() - t0:.0f} s\n\n## Tasks\n\n"
            + tasks_md
            + "\n## Per seed\n\n"
            + gen.rows_table(rows)
            + "\n## Targets (every seed)\n\n"
            + gen.targets_table(summary)
            + "\nApproximate optima (grid solver or unproved; time / optimum there is against "
            + f"an upper bound or a grid value): {', '.join(dict.fromkeys(approx)) or 'none'}\n"
        )
        if failed:
            md += "\n" + "\n".join(f"* failed: {f}" for f in failed) + "\n"
        atomic_write_text(out / "random_tasks.md", md)
        atomic_write_text(out / "random_tasks.csv", gen._csv(rows))
        atomic_write_json(
            out / "random_tasks.json",
            {
                "settings": settings,
                "tasks": [t.row() for t in drawn],
                "rows": rows,
                "summary": summary,
                "approximate": list(dict.fromkeys(approx)),
                "failed": list(failed),
                "machine": gen.machine(),
                "wall_s": time.perf_counter() - t0,
            },
        )
        return {"rows": rows, "summary": summary, "table_md": md}

    with ExitStack() as stack:
        stack.enter_context(writer_lock(out, "benchmarks/random_tasks.py", "--out"))
        plans = {
            name: stack.enter_context(compare_session(cfg, out / name, say))
            for name, cfg in configs.items()
        }
        pool = gen._ordered(plans)
        total, count = len(pool), 0
        write(plans)

        def on_done(task: Any) -> None:
            nonlocal count
            count += 1
            name, key = task.key.split(":", 1)
            plans[name].record(key, task.result)
            say(f"[{count}/{total}] {task.key} done ({task.seconds or 0.0:.1f} s)")
            if plans[name].done:
                finish_compare(plans[name], say)
            write(plans)

        failed = execute_tasks(pool, args.jobs, on_done, fail_fast=False)
        for plan in plans.values():
            if plan.done and not plan.tasks:
                finish_compare(plan, say)
        errors = [f"{t.key}: {t.errors[-1] if t.errors else 'not run'}" for t in failed]
        result = write(plans, errors)
    result.update({"failed": errors, "out": out, "wall_s": time.perf_counter() - t0})
    return result


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    from spt_dgpq.learner.dqn.peer import peers_available
    from spt_dgpq.studies.compare.runner import compare_methods

    p = argparse.ArgumentParser(
        description=(__doc__ or "").split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--list", choices=("dev", "report"), help="Print the drawn tasks.")
    p.add_argument("--count", type=int, default=None, help="Tasks of --list dev [16].")
    p.add_argument("--describe", type=int, default=None, help="Print task K of --split.")
    p.add_argument("--split", choices=("dev", "report"), default="dev", help="For --describe.")
    p.add_argument("--run", choices=("dev", "report"), help="Run compare on the split's tasks.")
    p.add_argument("--out", default=None, help="Output directory of --run (resumes).")
    p.add_argument("--seeds", type=int, default=3, help="Training seeds 0 .. N-1.")
    p.add_argument("--starts", type=int, default=300, help="Held-out starts per seed.")
    p.add_argument("--steps", type=int, default=40_000, help="Training steps per run.")
    p.add_argument("--jobs", type=int, default=2, help="Worker processes.")
    p.add_argument("--methods", default=None, help="Comma-separated compare methods.")
    p.add_argument("--tasks", default=None, help="Comma-separated task indices of the split.")
    p.add_argument("--max-nodes", type=int, default=0, help="Cap on the oracle node budget.")
    p.add_argument("--quick", action="store_true", help="2 dev tasks, 1 seed, tiny budgets.")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="A learner setting for every run (as spt-dgpq compare --set; VALUE is JSON).",
    )
    argv = list(sys.argv[1:] if argv is None else argv)
    args = p.parse_args(argv)
    keys = [m.key for m in compare_methods()]
    if args.methods:
        args.methods = [s.strip() for s in args.methods.split(",") if s.strip()]
        bad = [m for m in args.methods if m not in keys]
        if bad:
            raise SystemExit(f"--methods: unknown {bad}; choose from {', '.join(keys)}")
    else:
        args.methods = [
            m.key
            for m in compare_methods()
            if m.default and (not m.needs_peers or peers_available())
        ]
    args.tasks = [int(s) for s in args.tasks.split(",")] if args.tasks else None
    args.learner = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SystemExit(f"--set: expected KEY=VALUE (got {item!r})")
        try:
            args.learner[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            args.learner[key.strip()] = value
    if args.quick:
        args.run = QUICK["split"]
        args.steps, args.starts, args.seeds = QUICK["steps"], QUICK["starts"], QUICK["seeds"]
        args.tasks = list(QUICK["tasks"])
        args.max_nodes = args.max_nodes or 3_000
    if args.run and args.out is None:
        args.out = "runs/random_tasks_quick" if args.quick else f"runs/random_tasks_{args.run}"
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """List, describe or run the drawn tasks; exit status 1 if a run failed."""
    args = parse_args(argv)
    if args.list:
        print(table(draw_split(args.list, args.count)))
        return 0
    if args.describe is not None:
        count = None if args.split == "report" else max(16, args.describe + 1)
        print(describe(draw(split_seeds(args.split, count)[args.describe])))
        return 0
    if args.run:
        res = run_tasks(args)
        print(res["table_md"])
        print(f"wrote {Path(res['out']) / 'random_tasks.md'} in {res['wall_s']:.0f} s")
        return 1 if res["failed"] else 0
    print("nothing to do: pass --list, --describe, --run or --quick", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
