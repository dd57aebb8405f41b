r"""Gymnasium's own classic-control plants: SPT-CPACE vs SB3 DQN (library and RL Zoo settings).

The plants are Gymnasium's ``MountainCar-v0``, ``Pendulum-v1`` (swing-up) and ``Acrobot-v1``
physics, wrapped as user ``Dynamics`` in ``examples/tasks/gymnasium_plants.py`` and posed as
the task files ``examples/tasks/gym_mountain_car.toml``, ``gym_pendulum.toml`` and
``gym_acrobot.toml`` (nobody here wrote their equations). For each plant, on the same held-out
starts (training seed ``k`` is evaluated on ``held_out_starts(task, 1_000_000 + k, starts)``):

* **SPT-CPACE** with library defaults and **SB3 DQN with the library's peer settings**
  (``spt_dgpq.learner.dqn.peer.DQN_HYPERPARAMS``) at the same budget: exactly
  ``spt-dgpq compare --task FILE --methods spt-cpace,dqn --steps N --seeds S --starts M
  --max-nodes X --no-figures --out OUT/<plant>`` (the library's ``run_compare``), which also
  runs the oracle on the starts: these plants declare no step bounds, so the exact search
  proves nothing and the grid solver answers (``approximate``: its witness is a true upper
  bound on the optimum, the *best known reach time*);
* **SB3 DQN with the RL Zoo's published hyperparameters and budget** where the Zoo has an
  entry (:data:`ZOO_DQN`, from ``DLR-RM/rl-baselines3-zoo`` ``hyperparams/dqn.yml``):
  ``MountainCar-v0`` (120,000 steps) and ``Acrobot-v1`` (100,000 steps); ``Pendulum-v1`` has
  no DQN entry (continuous actions) and is skipped with a note. Trained by
  ``spt_dgpq.learner.dqn.peer.train_dqn(env, steps, seed, hyperparams=...)`` on the task's env
  (the SPT reward and observation features of the library's peer, not Gymnasium's ``-1`` per
  step) and evaluated by ``spt_dgpq.evaluate`` on the same starts, tabulated by the compare
  table's ``run_row`` against the same oracle rows.

Usage::

    .venv/bin/python benchmarks/gym_plants.py --steps 40000 --seeds 2 --starts 200 \
        --out runs/gym_plants
    .venv/bin/python benchmarks/gym_plants.py --plants mountain_car,acrobot --no-zoo
    .venv/bin/python benchmarks/gym_plants.py --quick     # mountain car, 1 seed, < 60 s
    .venv/bin/python benchmarks/gym_plants.py --intervals 4   # + SPT-CPACE deciding every 4 steps

Writes ``OUT/gym_plants.md`` (one table per plant: method, budget, success % per seed,
collision %, mean steps of successful episodes, steps / best known reach time, and the best
known reach times themselves) and ``OUT/gym_plants.json``; ``OUT/<plant>/`` is the compare
directory (resumable: re-running reuses finished runs), ``OUT/<plant>/zoo_dqn/seed<k>/`` the
Zoo DQN runs (reused when their settings match).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:  # spawn workers import this module by name
    sys.path.insert(0, str(_HERE))

from spt_dgpq import evaluate  # noqa: E402
from spt_dgpq._io import atomic_write_json, atomic_write_text  # noqa: E402
from spt_dgpq.analysis.evaluation import read_records  # noqa: E402
from spt_dgpq.envs import TASK_ENV_ID, ReachAvoidEnv, TaskSpec, load_task, make_env  # noqa: E402
from spt_dgpq.learner.dqn.peer import peers_available, train_dqn  # noqa: E402
from spt_dgpq.pipeline.rundir import (  # noqa: E402
    EPISODES_FILE,
    claim_dir,
    eval_seed,
    held_out_starts,
)
from spt_dgpq.studies.compare.oracle import cached_oracle  # noqa: E402
from spt_dgpq.studies.compare.runner import CompareConfig, run_compare  # noqa: E402
from spt_dgpq.studies.compare.table import OPTIMUM, run_row  # noqa: E402

__all__ = [
    "PLANTS",
    "ZOO_DQN",
    "ZOO_SOURCE",
    "Plant",
    "format_table",
    "main",
    "parse_args",
    "run_plants",
    "summarize_method",
    "zoo_dqn_run",
    "zoo_hyperparams",
]

EXAMPLES = _HERE.parent / "examples" / "tasks"


@dataclass(frozen=True)
class Plant:
    """One Gymnasium plant: its task file and its Gymnasium id."""

    key: str
    task_file: str
    gym_id: str

    @property
    def path(self) -> Path:
        """The task file in ``examples/tasks``."""
        return EXAMPLES / self.task_file


PLANTS = {
    p.key: p
    for p in (
        Plant("mountain_car", "gym_mountain_car.toml", "MountainCar-v0"),
        Plant("pendulum", "gym_pendulum.toml", "Pendulum-v1"),
        Plant("acrobot", "gym_acrobot.toml", "Acrobot-v1"),
    )
}

#: Where :data:`ZOO_DQN` comes from (the newest stored snapshot of the Zoo).
ZOO_SOURCE = (
    "DLR-RM/rl-baselines3-zoo hyperparams/dqn.yml at commit 22e3ff2450fd (2026-04-23; the "
    "file last changed in eec15dc22e1e)"
)
#: The RL Zoo's DQN entries, ``(n_timesteps, hyperparameters)``: ``policy_kwargs`` ``net_arch``
#: as ``net_arch``; the rest as in SB3 (``gradient_steps = -1``: as many as environment steps
#: per rollout). Pendulum-v1 has none (continuous actions).
ZOO_DQN: dict[str, tuple[int, dict[str, Any]]] = {
    "mountain_car": (
        120_000,
        {
            "learning_rate": 4e-3,
            "batch_size": 128,
            "buffer_size": 10_000,
            "learning_starts": 1_000,
            "gamma": 0.98,
            "target_update_interval": 600,
            "train_freq": 16,
            "gradient_steps": 8,
            "exploration_fraction": 0.2,
            "exploration_final_eps": 0.07,
            "net_arch": [256, 256],
        },
    ),
    "acrobot": (
        100_000,
        {
            "learning_rate": 6.3e-4,
            "batch_size": 128,
            "buffer_size": 50_000,
            "learning_starts": 0,
            "gamma": 0.99,
            "target_update_interval": 250,
            "train_freq": 4,
            "gradient_steps": -1,
            "exploration_fraction": 0.12,
            "exploration_final_eps": 0.1,
            "net_arch": [256, 256],
        },
    ),
}

#: Labels of the compared methods in the tables.
LABELS = {
    "spt-cpace": "SPT-CPACE (library defaults)",
    "dqn": "SB3 DQN (library peer settings)",
    "dqn-zoo": "SB3 DQN (RL Zoo hyperparameters)",
}
#: ``--quick``: the mountain car, one seed, tiny budgets.
QUICK: dict[str, Any] = {
    "plants": ["mountain_car"],
    "steps": 600,
    "seeds": 1,
    "starts": 5,
    "max_nodes": 50,
    "zoo_steps": 600,
}


@dataclass(frozen=True)
class _Method:
    """A method of the tables (``run_row``'s ``MethodLike``)."""

    key: str
    label: str


# ---------------------------------------------------------------------- the RL Zoo's DQN
def zoo_hyperparams(plant: str, steps: int) -> dict[str, Any]:
    """The Zoo's DQN hyperparameters of ``plant`` for a budget of ``steps``.

    At the Zoo's own budget (or above) they are the Zoo's exactly; below it (``--quick``)
    ``learning_starts`` is capped at ``steps // 4`` and ``buffer_size`` at ``steps``, the caps
    the library's peer applies (:func:`~spt_dgpq.learner.dqn.peer.resolve_dqn_hyperparams`).

    Raises:
        KeyError: A plant without a Zoo entry.
    """
    budget, hp = ZOO_DQN[plant]
    out: dict[str, Any] = {k: list(v) if isinstance(v, list) else v for k, v in hp.items()}
    if steps < budget:
        out["learning_starts"] = min(int(out["learning_starts"]), max(steps // 4, 1))
        out["buffer_size"] = max(min(int(out["buffer_size"]), steps), 1)
    return out


def _zoo_settings(plant: str, spec: TaskSpec, steps: int, seed: int, starts: int) -> dict[str, Any]:
    return {
        "plant": plant,
        "task_sha256": (spec.source or {}).get("sha256"),
        "steps": steps,
        "seed": seed,
        "starts": starts,
        "hyperparams": zoo_hyperparams(plant, steps),
    }


def zoo_dqn_run(plant: str, steps: int, seed: int, starts: int, run_dir: str) -> dict[str, Any]:
    """Train SB3 DQN with the Zoo's settings on ``plant``'s task and evaluate it (a worker).

    Loads the task file (so a spawn worker trusts it too), trains with
    :func:`~spt_dgpq.learner.dqn.peer.train_dqn`, evaluates greedily on the held-out starts
    of ``seed`` (as ``spt-dgpq compare`` does) and writes ``run_dir/episodes.csv`` and
    ``metrics.json``.

    Returns:
        The metrics: ``eval`` (the evaluation summary), ``run_info`` (``train_s``,
        ``train_cpu_s``), ``settings`` and the hyperparameters used.
    """
    spec = load_task(PLANTS[plant].path)
    settings = _zoo_settings(plant, spec, steps, seed, starts)
    d = Path(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    env = make_env(TASK_ENV_ID, "spt", spec.env_kwargs())
    try:
        peer = train_dqn(env, steps, seed, hyperparams=settings["hyperparams"])
    finally:
        env.close()
    eval_env = make_env(TASK_ENV_ID, "spt", spec.env_kwargs())
    try:
        inner = eval_env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        x0 = held_out_starts(inner.task, eval_seed(seed), starts)
        res = evaluate(peer.policy, eval_env, seed=eval_seed(seed), stability=False, starts=x0)
    finally:
        eval_env.close()
    res.save_records(d / EPISODES_FILE)
    metrics = {
        "eval": res.summary(),
        "run_info": {"train_s": peer.train_time_s, "train_cpu_s": peer.train_cpu_s},
        "settings": settings,
        "hyperparams_used": peer.hyperparams,
    }
    atomic_write_json(d / "metrics.json", metrics)
    return metrics


def _zoo_done(run_dir: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    try:
        metrics: dict[str, Any] = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    if metrics.get("settings") != settings or not (run_dir / EPISODES_FILE).is_file():
        return None
    return metrics


def _run_zoo(
    todo: list[tuple[str, int, int, int, str]], jobs: int, say: Callable[[str], None]
) -> list[dict[str, Any]]:
    """Run the Zoo DQN jobs, on ``jobs`` spawn workers when there are several."""
    if jobs <= 1 or len(todo) <= 1:
        out = []
        for job in todo:
            out.append(zoo_dqn_run(*job))
            say(f"zoo dqn {job[0]}/seed{job[2]} done")
        return out
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx) as pool:
        futures = [pool.submit(zoo_dqn_run, *job) for job in todo]
        results = []
        for job, fut in zip(todo, futures, strict=True):
            results.append(fut.result())
            say(f"zoo dqn {job[0]}/seed{job[2]} done")
    return results


# ---------------------------------------------------------------------- the table
def _mean(values: Sequence[float]) -> float | None:
    return sum(values) / len(values) if values else None


def summarize_method(
    label: str, budget: int | None, rows: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """One table line from a method's per-seed compare rows (``run_row`` output).

    Returns:
        ``label``, ``budget``, ``seeds``, ``success_pct`` (per seed), ``collision_pct`` (mean
        over seeds), ``mean_steps`` (over all successful episodes), ``over_best`` (mean of
        ``t / t_best`` over the successful episodes whose start has a best known reach time,
        proved or an upper bound) and ``successes``.
    """
    rows = sorted(rows, key=lambda r: r["seed"])
    succ = sum(int(r["successes"]) for r in rows)
    steps = sum(float(r["mean_reach_time"]) * int(r["successes"]) for r in rows if r["successes"])
    ratio_n = sum(int(r["ratio_episodes"]) + int(r["bound_episodes"]) for r in rows)
    ratio_sum = sum(
        float(r["time_over_optimum"] or 0.0) * int(r["ratio_episodes"])
        + float(r["time_over_bound"] or 0.0) * int(r["bound_episodes"])
        for r in rows
    )
    return {
        "label": label,
        "budget": budget,
        "seeds": [r["seed"] for r in rows],
        "success_pct": [float(r["success_pct"]) for r in rows],
        "collision_pct": _mean([float(r["collision_pct"]) for r in rows]),
        "mean_steps": steps / succ if succ else None,
        "over_best": ratio_sum / ratio_n if ratio_n else None,
        "successes": succ,
    }


def best_known(oracle: dict[int, list[dict[str, Any]]]) -> dict[str, Any]:
    """The best known reach times of the starts (the oracle's ``optimal``: proved or bound)."""
    per_seed, times = [], []
    counts = {"proved": 0, "approximate": 0, "unproved": 0, "infeasible": 0}
    for seed in sorted(oracle):
        rows = oracle[seed]
        known = [int(r["optimal"]) for r in rows if r.get("optimal") not in (None, "")]
        per_seed.append(100.0 * len(known) / len(rows) if rows else 0.0)
        times += known
        for r in rows:
            counts[str(r["status"])] = counts.get(str(r["status"]), 0) + 1
    return {"known_pct": per_seed, "mean_steps": _mean(times), "counts": counts}


def _num(v: float | None, nd: int) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def format_table(
    title: str,
    methods: Sequence[dict[str, Any]],
    oracle: dict[int, list[dict[str, Any]]],
    notes: Sequence[str] = (),
) -> str:
    """The markdown table of one plant: one line per method, then the best known times.

    Args:
        title: The heading (the plant and its Gymnasium id).
        methods: :func:`summarize_method` lines, in table order.
        oracle: The oracle rows of every seed (``cached_oracle(...)["rows"]``).
        notes: Bullet points under the table.
    """
    lines = [
        f"## {title}",
        "",
        "| method | budget (steps) | success % per seed | collision % | mean steps "
        "(successes) | steps / best known |",
        "|---|---|---|---|---|---|",
    ]
    for m in methods:
        budget = "-" if m["budget"] is None else f"{int(m['budget']):,}"
        per_seed = " / ".join(f"{v:.1f}" for v in m["success_pct"]) or "-"
        lines.append(
            f"| {m['label']} | {budget} | {per_seed} | {_num(m['collision_pct'], 1)} | "
            f"{_num(m['mean_steps'], 1)} | {_num(m['over_best'], 3)} |"
        )
    best = best_known(oracle)
    known = " / ".join(f"{v:.1f}" for v in best["known_pct"]) or "-"
    c = best["counts"]
    lines.append(
        f"| best known reach time (oracle: {c['proved']} proved, {c['approximate']} "
        f"approximate, {c['unproved']} unproved, {c['infeasible']} infeasible) | - | "
        f"{known} (starts with one) | - | {_num(best['mean_steps'], 1)} | 1.000 |"
    )
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + "\n".join(f"* {n}" for n in notes) + "\n"
    return text


# ---------------------------------------------------------------------- running
def _compare_config(plant: Plant, spec: TaskSpec, args: argparse.Namespace) -> CompareConfig:
    methods = ("spt-cpace", "dqn") if peers_available() else ("spt-cpace",)
    return CompareConfig(
        env_id=TASK_ENV_ID,
        env_kwargs=spec.env_kwargs(),
        label=spec.label,
        steps=args.steps,
        seeds=args.seeds,
        seed=0,
        starts=args.starts,
        jobs=args.jobs,
        max_nodes=args.max_nodes,
        methods=methods,
        figures=False,
    )


def _plant_notes(plant: Plant, cfg: CompareConfig, zoo: str) -> list[str]:
    notes = [
        f"{plant.gym_id} physics (examples/tasks/{plant.task_file}); {cfg.seeds} seed(s), "
        f"{cfg.starts} held-out starts per seed (generator seed 1_000_000 + seed), the same "
        "for every method and the oracle",
        "best known reach time: the oracle's answer per start (no step bounds are declared, so "
        "the exact search proves nothing; 'approximate' starts carry the shorter of the grid "
        "solver's and the search's witnesses, a true upper bound on the optimum); steps / best "
        "known: mean of t / t_best over successful episodes whose start has one",
        zoo,
    ]
    if not peers_available():
        notes.append("SB3 DQN skipped: stable-baselines3 / torch are not installed")
    return notes


def _zoo_note(plant: Plant, zoo_steps: int | None, enabled: bool) -> str:
    if plant.key not in ZOO_DQN:
        return (
            f"RL Zoo DQN: skipped, the Zoo has no DQN entry for {plant.gym_id} (continuous "
            "actions; its entries there are for SAC / TD3 / PPO ...)"
        )
    if not enabled:
        return "RL Zoo DQN: not run (--no-zoo, or stable-baselines3 missing)"
    budget, _ = ZOO_DQN[plant.key]
    steps = budget if not zoo_steps else zoo_steps
    return (
        f"RL Zoo DQN: {ZOO_SOURCE}; {steps:,} steps (the Zoo's budget: {budget:,}), trained on "
        "this task's env (the SPT reward scaled and the observation features of the library's "
        "peer, not Gymnasium's -1 per step), the Zoo's gamma as published"
    )


def _compare_rows(res: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in res["rows"]:
        if r["seed"] != "mean" and r["method"] != OPTIMUM:
            out.setdefault(str(r["method"]), []).append(r)
    return out


def run_plants(
    args: argparse.Namespace, echo: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Compare, train the Zoo DQNs, tabulate; returns ``tables`` (markdown) and ``plants``."""
    say = echo or (lambda m: print(m, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    out = claim_dir(args.out, "--out")
    zoo_on = bool(args.zoo) and peers_available()
    plan: dict[str, dict[str, Any]] = {}
    for key in args.plants:
        plant = PLANTS[key]
        spec = load_task(plant.path)
        cfg = _compare_config(plant, spec, args)
        say(f"gym_plants: compare {key} ({', '.join(cfg.methods or ())})")
        res = run_compare(cfg, out / key, progress=False, echo=say)
        oracle = {}
        for k in range(cfg.seed, cfg.seed + cfg.seeds):
            hit = cached_oracle(cfg, k, out / key)
            assert hit is not None, f"{key}: the oracle of seed {k} is missing"
            oracle[k] = hit["rows"]
        held = {}
        for k in args.intervals:
            kcfg = dataclasses.replace(
                cfg, methods=("spt-cpace",), learner={"decision_interval": k}
            )
            say(f"gym_plants: compare {key} (spt-cpace, decision_interval={k})")
            held[k] = run_compare(kcfg, out / key / f"interval{k}", progress=False, echo=say)
        plan[key] = {
            "plant": plant,
            "spec": spec,
            "cfg": cfg,
            "res": res,
            "oracle": oracle,
            "held": held,
        }
    todo, done = [], {}
    for key, p in plan.items():
        if not zoo_on or key not in ZOO_DQN:
            continue
        steps = args.zoo_steps or ZOO_DQN[key][0]
        for k in range(args.seeds):
            d = out / key / "zoo_dqn" / f"seed{k}"
            hit = _zoo_done(d, _zoo_settings(key, p["spec"], steps, k, args.starts))
            if hit is None:
                todo.append((key, steps, k, args.starts, str(d)))
            else:
                done[(key, k)] = hit
    for job, metrics in zip(todo, _run_zoo(todo, args.jobs, say), strict=True):
        done[(job[0], job[2])] = metrics
    tables, summary = [], {}
    for key, p in plan.items():
        rows = _compare_rows(p["res"])
        lines = [summarize_method(LABELS.get(m, m), args.steps, rs) for m, rs in rows.items()]
        for k, kres in p["held"].items():
            for rs in _compare_rows(kres).values():
                label = f"SPT-CPACE, decision_interval={k}"
                lines.insert(1, summarize_method(label, args.steps, rs))
        zoo_rows = []
        for k in range(args.seeds):
            if (key, k) in done:
                d = out / key / "zoo_dqn" / f"seed{k}"
                records = read_records(d / EPISODES_FILE)
                method = _Method("dqn-zoo", LABELS["dqn-zoo"])
                zoo_rows.append(run_row(method, k, done[(key, k)], records, p["oracle"][k]))
        if zoo_rows:
            budget = int(done[(key, 0)]["settings"]["steps"])
            lines.append(summarize_method(LABELS["dqn-zoo"], budget, zoo_rows))
        title = f"{p['spec'].label} ({p['plant'].gym_id})"
        notes = _plant_notes(p["plant"], p["cfg"], _zoo_note(p["plant"], args.zoo_steps, zoo_on))
        tables.append(format_table(title, lines, p["oracle"], notes))
        summary[key] = {"methods": lines, "best_known": best_known(p["oracle"]), "notes": notes}
    wall = time.perf_counter() - t0
    md = (
        f"# Gymnasium plants\n\nsteps {args.steps}, seeds {args.seeds}, starts {args.starts}, "
        f"oracle node budget {args.max_nodes}; wall {wall:.0f} s\n\n" + "\n".join(tables)
    )
    atomic_write_text(out / "gym_plants.md", md)
    settings = {k: v for k, v in vars(args).items() if k != "out"}
    atomic_write_json(
        out / "gym_plants.json", {"settings": settings, "plants": summary, "wall_s": wall}
    )
    return {"out": out, "table_md": md, "plants": summary, "wall_s": wall}


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(
        description=(__doc__ or "").split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--plants", default=",".join(PLANTS), help="Comma-separated plants.")
    p.add_argument("--steps", type=int, default=40_000, help="Training steps (compare).")
    p.add_argument("--seeds", type=int, default=2, help="Training seeds 0 .. N-1.")
    p.add_argument("--starts", type=int, default=200, help="Held-out starts per seed.")
    p.add_argument("--jobs", type=int, default=2, help="Worker processes.")
    p.add_argument("--max-nodes", type=int, default=200, help="Exact search nodes per start.")
    p.add_argument("--zoo-steps", type=int, default=0, help="Zoo DQN budget [the Zoo's].")
    p.add_argument("--no-zoo", dest="zoo", action="store_false", help="Skip the Zoo DQN.")
    p.add_argument(
        "--intervals",
        default="",
        help="Also SPT-CPACE with these decision intervals (comma-separated, e.g. 4).",
    )
    p.add_argument("--out", default=None, help="Output directory (resumes).")
    p.add_argument("--quick", action="store_true", help="Mountain car, 1 seed, tiny budgets.")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    args.plants = [s.strip() for s in args.plants.split(",") if s.strip()]
    try:
        args.intervals = [int(s) for s in args.intervals.split(",") if s.strip()]
    except ValueError:
        raise SystemExit(f"--intervals: integers >= 1 (got {args.intervals!r})") from None
    if any(k < 1 for k in args.intervals):
        raise SystemExit(f"--intervals: integers >= 1 (got {args.intervals})")
    bad = [k for k in args.plants if k not in PLANTS]
    if bad:
        raise SystemExit(f"--plants: unknown {bad}; choose from {', '.join(PLANTS)}")
    if args.quick:
        for key, value in QUICK.items():
            setattr(args, key, list(value) if isinstance(value, list) else value)
    if args.out is None:
        args.out = "runs/gym_plants_quick" if args.quick else "runs/gym_plants"
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison and print the tables."""
    args = parse_args(argv)
    res = run_plants(args)
    print(res["table_md"])
    print(f"wrote {Path(res['out']) / 'gym_plants.md'} in {res['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
