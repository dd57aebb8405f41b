"""Why SPT-DGPQ falls short of the paper's floor: its learned values against the exact optimum.

For each benchmark, trains SPT-DGPQ with the registered defaults, draws ``--starts`` held-out
initial states, and compares the table's greedy value ``max_a Q_hat(s_0, a)`` with the exact
optimal value ``V*(s_0)``: the discounted, ``r_max``-normalised return of the oracle's witness
(a shortest admissible action sequence, replayed through the environment and its reward).
DGPQ's table is meant to be an upper bound of ``Q*`` (optimism); the report counts

The greedy policy here is the optimistic table's (``deploy="optimistic"``, the paper's output),
not the library's default lower-envelope policy.

* *optimistic* starts, ``Q_hat - V* > 0.1``: exploration has not yet lowered the optimistic
  values there (a greedy policy on them still explores);
* *pessimistic* starts, ``Q_hat < V* - 0.01``: the Lipschitz cones of lower points were pulled
  below the truth (``L_Q`` smaller than the local variation of ``Q*``); DGPQ never raises a
  value again, so the optimal action there is lost for good;

split by whether the greedy policy reaches the target. ``--steps`` can be raised to check that
more data does not remove the gap (the paper's budget is 40,000).

A second part runs the same learner on a 2-D "grid world" (``x' = x + 0.1 u`` with the four
compass moves, start box ``[-1, 1]^2``, target ball radius 0.1 at the origin, ``T = 40``), with
and without a state region that ends episodes leaving ``[-1.05, 1.05]^2``: the unbounded version
shows how optimism drives exploration away from the target when the state space is unbounded.

Run (2 cores):

    .venv/bin/python benchmarks/learner_diagnostics.py --starts 100 --steps 40000
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import spt_dgpq.envs  # noqa: F401  (registers the environments)
from spt_dgpq.analysis.evaluation import evaluate
from spt_dgpq.envs import BENCHMARK_IDS, ReachAvoidEnv
from spt_dgpq.envs.dynamics import LinearSystem
from spt_dgpq.learner.dgpq.agent import SPTDGPQ
from spt_dgpq.oracle import min_reach_times
from spt_dgpq.sets import Ball, Box
from spt_dgpq.tasks import ReachAvoidTask


def witness_value(env: ReachAvoidEnv, x0: np.ndarray, actions: list[int], agent: SPTDGPQ) -> float:
    """Normalised discounted return of an action sequence from ``x0``."""
    env.reset(options={"initial_state": x0})
    ret, disc = 0.0, 1.0
    for a in actions:
        _, r, terminated, truncated, _ = env.step(a)
        ret += disc * float(r) / agent.reward_scale
        disc *= agent.config.gamma
        if terminated or truncated:
            break
    return ret


def greedy_reaches(env: ReachAvoidEnv, x0: np.ndarray, agent: SPTDGPQ) -> bool:
    """Does the greedy policy reach the target from ``x0`` within ``T``?"""
    obs, _ = env.reset(options={"initial_state": x0})
    while True:
        obs, _, terminated, truncated, info = env.step(int(agent.predict(obs)[0]))
        if terminated or truncated:
            return bool(info["is_success"])


def diagnose(env_id: str, steps: int, n_starts: int, seed: int) -> dict[str, float]:
    """Train once and compare the learned start values with the exact optimum."""
    # the optimistic table's own greedy policy (the paper's output), not the lower envelope
    agent = SPTDGPQ(gym.make(env_id), seed=seed, deploy="optimistic").learn(steps)
    env = gym.make(env_id).unwrapped
    assert isinstance(env, ReachAvoidEnv)
    starts = []
    for k in range(n_starts):
        env.reset(seed=2_000_000 + k)
        starts.append(env.state.copy())
    results = min_reach_times(env, np.array(starts))
    rows = []
    for x0, res in zip(starts, results, strict=True):
        if res.steps is None:
            continue
        v_star = witness_value(env, x0, list(res.actions), agent)
        obs, _ = env.reset(options={"initial_state": x0})
        q_hat = float(agent.q_values(np.asarray(obs, dtype=np.float64)).max())
        rows.append((q_hat - v_star, greedy_reaches(env, x0, agent)))
    gap = np.array([r[0] for r in rows])
    ok = np.array([r[1] for r in rows])
    opt, pes = gap > 0.1, gap < -0.01
    return {
        "starts": float(len(rows)),
        "success": float(ok.mean()),
        "mean_gap": float(gap.mean()),
        "optimistic": float(opt.mean()),
        "pessimistic": float(pes.mean()),
        "fail_optimistic": float((opt & ~ok).sum() / max(1, (~ok).sum())),
        "fail_pessimistic": float((pes & ~ok).sum() / max(1, (~ok).sum())),
    }


def grid_world(bounded: bool) -> ReachAvoidEnv:
    """The 2-D grid world of the module docstring."""
    task = ReachAvoidTask(
        Box([-1.0, -1.0], [1.0, 1.0]),
        Ball([0.0, 0.0], 0.1),
        Ball([5.0, 5.0], 0.1),
        horizon=40,
        state_bounds=Box([-1.05, -1.05], [1.05, 1.05]) if bounded else None,
    )
    return ReachAvoidEnv(
        LinearSystem(np.zeros((2, 2)), np.eye(2), dt=0.1),
        task,
        [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]],
    )


def main() -> None:
    """Print both reports as Markdown tables."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=40_000)
    p.add_argument("--starts", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(f"Learned start values vs the exact optimum ({args.steps} training steps)\n")
    print(
        "| benchmark | starts | greedy success | mean Q_hat - V* | optimistic (> 0.1) | "
        "pessimistic (< -0.01) | failures optimistic | failures pessimistic | s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for env_id in BENCHMARK_IDS:
        t0 = time.perf_counter()
        d = diagnose(env_id, args.steps, args.starts, args.seed)
        print(
            f"| {env_id} | {d['starts']:.0f} | {d['success']:.2f} | {d['mean_gap']:+.3f} | "
            f"{d['optimistic']:.2f} | {d['pessimistic']:.2f} | {d['fail_optimistic']:.2f} | "
            f"{d['fail_pessimistic']:.2f} | {time.perf_counter() - t0:.0f} |",
            flush=True,
        )
    print("\n2-D grid world, success of the greedy policy (200 held-out starts)\n")
    print("| state region | 2,000 steps | 10,000 steps | 40,000 steps |")
    print("|---|---|---|---|")
    for bounded in (False, True):
        cells = []
        for steps in (2_000, 10_000, 40_000):
            agent = SPTDGPQ(
                grid_world(bounded),
                seed=args.seed,
                state_scale=(10.0, 10.0),
                extra_scale=0.0,
                lipschitz=0.05,
                length_scale=1.0,
                deploy="optimistic",
            ).learn(steps)
            ev = evaluate(agent, grid_world(bounded), n_episodes=200, seed=99)
            cells.append(f"{100 * ev.success_rate:.1f} %")
        name = "[-1.05, 1.05]^2" if bounded else "none (unbounded)"
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
