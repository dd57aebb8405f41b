"""Behaviour fingerprint: what a refactor must leave bit for bit unchanged.

Trains every learner of the package (SPT-CPACE, SPT-DGPQ, the paper's DGPQ output policy and
Algorithm 1 as printed) for a few thousand steps on the three benchmarks and three of the
generality suite's user tasks, saves each model, and records, per run: the SHA-256 of the
saved arrays, the greedy action of the reloaded model at 300 fixed first observations, and the
held-out evaluation summary; plus the exact oracle's answers on 12 held-out starts per task.
Everything recorded is a deterministic function of the code (no timings).

Usage::

    .venv/bin/python benchmarks/fingerprint.py --out /tmp/fp-before     # before a change
    .venv/bin/python benchmarks/fingerprint.py --out /tmp/fp-after      # after it
    .venv/bin/python benchmarks/fingerprint.py --compare /tmp/fp-before /tmp/fp-after
    .venv/bin/python benchmarks/fingerprint.py --models /tmp/fp-before --out /tmp/fp-old
        # load the *old* model files with the new code: the same predictions

``--compare`` prints every differing entry and exits 1 if there is one.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import spt_dgpq
from spt_dgpq import SPTDGPQ, SPTCPace, evaluate
from spt_dgpq.envs import TASK_ENV_ID, load_task

try:  # the oracle's package path moved in 0.2.0
    from spt_dgpq.oracle import min_reach_times
except ImportError:  # pragma: no cover - before the move
    from spt_dgpq.oracle import min_reach_times
_HERE = Path(__file__).resolve().parent

#: (name, env id or task file, oracle node budget)
TASKS: tuple[tuple[str, str, int], ...] = (
    ("dc_motor", "spt_dgpq/DCMotor-v0", 200_000),
    ("aircraft", "spt_dgpq/AircraftPitch-v0", 200_000),
    ("pendulum", "spt_dgpq/InvertedPendulum-v0", 200_000),
    ("integrator", "tasks/integrator.toml", 50_000),
    ("dubins", "tasks/dubins.toml", 20_000),
    ("two_masses", "tasks/two_masses.toml", 200_000),
)

#: (name, class, constructor kwargs, training steps)
LEARNERS: tuple[tuple[str, type[Any], dict[str, Any], int], ...] = (
    ("spt-cpace", SPTCPace, {}, 4000),
    ("spt-dgpq", SPTDGPQ, {}, 2500),
    ("dgpq-paper", SPTDGPQ, {"deploy": "optimistic"}, 2500),
    ("dgpq-printed", SPTDGPQ, {"algorithm": "printed"}, 1500),
)


def _make(target: str) -> gym.Env[Any, Any]:
    if target.endswith(".toml"):
        return gym.make(TASK_ENV_ID, **load_task(_HERE / target).env_kwargs())
    return gym.make(target)


def _array_digest(path: Path) -> str:
    with zipfile.ZipFile(path) as zf:
        raw = zf.read("arrays.npz")
    with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
        h = hashlib.sha256()
        for key in sorted(npz.files):
            arr = npz[key]
            h.update(key.encode())
            h.update(str(arr.dtype).encode())
            h.update(str(arr.shape).encode())
            h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _observations(env: gym.Env[Any, Any], n: int = 300) -> np.ndarray:
    """``n`` first observations of episodes reset with the fixed seeds ``424242 + i``."""
    return np.asarray([env.reset(seed=424242 + i)[0] for i in range(n)], dtype=np.float64)


def _learner_rows(models_from: Path | None, out: Path) -> dict[str, Any]:
    rows: dict[str, Any] = {}
    for task, target, _ in TASKS:
        for name, cls, kwargs, steps in LEARNERS:
            key = f"{task}/{name}"
            env = _make(target)
            path = out / "models" / f"{task}__{name}.zip"
            path.parent.mkdir(parents=True, exist_ok=True)
            if models_from is None:
                agent = cls(env, seed=3, **kwargs).learn(steps)
                agent.save(path)
            else:
                path = models_from / "models" / f"{task}__{name}.zip"
            loaded = cls.load(path, env=_make(target))
            obs = _observations(env)
            acts = [int(loaded.predict(o)[0]) for o in obs]
            res = evaluate(loaded, _make(target), n_episodes=40, seed=777)
            rows[key] = {
                "arrays_sha256": _array_digest(path),
                "num_timesteps": int(loaded.num_timesteps),
                "actions": acts,
                "eval": res.summary(),
            }
            print(key, rows[key]["arrays_sha256"][:12], res.success_rate, flush=True)
    return rows


def _oracle_rows() -> dict[str, Any]:
    rows: dict[str, Any] = {}
    for task, target, nodes in TASKS:
        env = _make(target)
        inner: Any = env.unwrapped
        starts = inner.task.sample_initial(np.random.default_rng(99), 12)
        res = min_reach_times(env, starts, max_nodes=nodes)
        rows[task] = [
            [r.steps, bool(r.proved), r.lower_bound, [int(a) for a in r.actions]] for r in res
        ]
        print(task, [r.steps for r in res], flush=True)
    return rows


def _compare(a: Path, b: Path) -> int:
    fa = json.loads((a / "fingerprint.json").read_text())
    fb = json.loads((b / "fingerprint.json").read_text())
    bad = 0
    for section in sorted(set(fa) | set(fb)):
        if section == "version":
            continue
        sa, sb = fa.get(section, {}), fb.get(section, {})
        for key in sorted(set(sa) | set(sb)):
            if sa.get(key) != sb.get(key):
                bad += 1
                print(f"DIFFERS {section}/{key}")
    print(f"{bad} differing entries" if bad else "identical")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path)
    p.add_argument("--models", type=Path, help="load the model files of this fingerprint")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    p.add_argument("--no-oracle", action="store_true")
    args = p.parse_args(argv)
    if args.compare:
        return _compare(*args.compare)
    if args.out is None:
        p.error("--out is required")
    args.out.mkdir(parents=True, exist_ok=True)
    record = {
        "version": spt_dgpq.__version__,
        "learners": _learner_rows(args.models, args.out),
        "oracle": {} if args.no_oracle else _oracle_rows(),
    }
    (args.out / "fingerprint.json").write_text(json.dumps(record, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
