"""One-step model error of SPT-CPACE's stored samples: nearest-sample displacement vs a linear fit.

SPT-CPACE's shield and look-aheads predict a step of action ``b`` at features ``x`` by the
displacement of the nearest stored sample ``k`` of that action, ``x + (y_k - x_k)``
(``docs/learner.md``). This trains SPT-CPACE once per task (library defaults), holds out
``--holdout`` of the non-terminal samples of every action, and measures the raw-unit L2 error
of predicting each held-out successor

* by that rule (its nearest L1 neighbour among the other samples of the action),
* by a per-action least-squares fit of the displacement, affine in the features, and
* by the nearest displacement plus the fit's slope times the distance vector, ``(y_k - x_k) +
  J_b (x - x_k)``: the deploy model where the library keeps its slope term (it does so only
  where that cuts the leave-one-out error tenfold, ``docs/learner.md``),

with the median neighbour distance in feature units. Linear plants are predicted exactly by the
fit, where the nearest sample errs in proportion to its distance; on nonlinear ones the global
fit is far worse (``docs/results.md``, "Where the DC motor's time goes").

Run (2 cores; DEV training seed, not a reported one):

    .venv/bin/python benchmarks/model_error.py --seed 100 --steps 40000
        --task benchmarks/tasks/integrator.toml --task benchmarks/tasks/two_masses.toml
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

import spt_dgpq.envs  # noqa: F401  (registers the environments)
from spt_dgpq.envs import BENCHMARK_IDS
from spt_dgpq.learner.cpace.agent import SPTCPace
from spt_dgpq.learner.cpace.state import compact_state


def _make(env_id: str) -> Any:
    if env_id.endswith(".toml"):
        return gym.make("spt_dgpq/Task-v0", task=env_id)
    return gym.make(env_id)


def measure(
    env_id: str, steps: int, seed: int, holdout: float, per_action: int
) -> dict[str, float]:
    """Train once; the held-out one-step errors of both predictors (raw state units)."""
    agent = SPTCPace(_make(env_id), seed=seed).learn(steps)
    st = agent.settings
    assert st is not None
    s = compact_state(agent.buffers, agent.n)
    X, Y, act, done = s["X"], s["Y"], s["act"], s["done"]
    rng = np.random.default_rng(seed)
    test = rng.random(X.shape[0]) < holdout
    near, lin, sloped, dist = [], [], [], []
    for b in range(agent.n_actions):
        train = (done == 0) & ~test & (act == b)
        idx = np.flatnonzero((done == 0) & test & (act == b))[:per_action]
        if train.sum() <= X.shape[1] + 1 or idx.size == 0:
            continue
        Xb, Db = X[train], Y[train] - X[train]
        W, *_ = np.linalg.lstsq(np.hstack([Xb, np.ones((Xb.shape[0], 1))]), Db, rcond=None)
        for j in idx:
            true = (Y[j] - X[j]) * st.unit
            d1 = np.abs(Xb - X[j]).sum(axis=1)
            k = int(np.argmin(d1))
            near.append(float(np.linalg.norm(Db[k] * st.unit - true)))
            lin.append(float(np.linalg.norm((np.append(X[j], 1.0) @ W) * st.unit - true)))
            sloped.append(float(np.linalg.norm((Db[k] + (X[j] - Xb[k]) @ W[:-1]) * st.unit - true)))
            dist.append(float(d1[k]))
    e0, e1, e2 = np.array(near), np.array(lin), np.array(sloped)
    return {
        "n": float(e0.size),
        "near_med": float(np.median(e0)),
        "near_p90": float(np.quantile(e0, 0.9)),
        "lin_med": float(np.median(e1)),
        "lin_p90": float(np.quantile(e1, 0.9)),
        "slope_med": float(np.median(e2)),
        "slope_p90": float(np.quantile(e2, 0.9)),
        "dist_med": float(np.median(dist)),
    }


def main() -> None:
    """Print the table for the three benchmarks and every ``--task``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40_000)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--holdout", type=float, default=0.1, help="Share of samples held out.")
    p.add_argument("--per-action", type=int, default=300, help="Held-out samples per action.")
    p.add_argument("--task", action="append", default=[], help="Also a task file's env.")
    args = p.parse_args()
    print(
        "| env | held out | nearest sample: median / p90 error | linear fit: median / p90 "
        "error | nearest + slope: median / p90 error | median neighbour distance (features) |"
    )
    print("|---|---|---|---|---|---|")
    for env_id in [*BENCHMARK_IDS, *args.task]:
        r = measure(env_id, args.steps, args.seed, args.holdout, args.per_action)
        print(
            f"| {env_id} | {int(r['n'])} | {r['near_med']:.4f} / {r['near_p90']:.4f} | "
            f"{r['lin_med']:.4f} / {r['lin_p90']:.4f} | "
            f"{r['slope_med']:.4f} / {r['slope_p90']:.4f} | {r['dist_med']:.2f} |"
        )


if __name__ == "__main__":
    main()
