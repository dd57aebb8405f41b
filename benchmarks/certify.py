"""Certificates of the default learner (SPT-CPACE): three benchmarks and two user tasks.

For each task: train SPT-CPACE with library defaults (``--steps``, seed ``--seed``) through
:func:`~spt_dgpq.pipeline.experiment.run_experiment`, then certify the saved controller on
``--n`` starts drawn i.i.d. from the task's initial distribution (the certificate's own
stream) with :func:`~spt_dgpq.studies.certify.certify_run`: per slack, the one-sided
Clopper-Pearson lower bound at 95 % on the probability of reaching the target safely within
that slack of the exact optimum, and the upper bound on the collision probability.

Usage::

    .venv/bin/python benchmarks/certify.py --out runs/certify-bench            # N = 2000
    .venv/bin/python benchmarks/certify.py --quick --out /tmp/cb              # N = 50, 3000 steps

Writes ``OUT/<task>/`` (the run directory, with ``certificate/``) and ``OUT/certify.md``,
``OUT/certify.json``. Re-running reuses finished runs and cached oracle answers.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from spt_dgpq.envs import TASK_ENV_ID, load_task
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.experiment import run_experiment
from spt_dgpq.studies.certify import CertifyConfig, certify_run
from spt_dgpq.studies.compare.certified import certificate_row, certificate_table

_HERE = Path(__file__).resolve().parent
_EXAMPLES = _HERE.parent / "examples" / "tasks"

#: (name, env id or task file)
TASKS: tuple[tuple[str, str], ...] = (
    ("dc_motor", "spt_dgpq/DCMotor-v0"),
    ("aircraft_pitch", "spt_dgpq/AircraftPitch-v0"),
    ("inverted_pendulum", "spt_dgpq/InvertedPendulum-v0"),
    ("double_integrator", str(_EXAMPLES / "double_integrator.toml")),
    ("two_masses", str(_EXAMPLES / "two_masses.toml")),
)


def _experiment(source: str, steps: int, seed: int) -> ExperimentConfig:
    if source.endswith(".toml"):
        kwargs = load_task(source).env_kwargs()
        return ExperimentConfig(env_id=TASK_ENV_ID, env_kwargs=kwargs, steps=steps, seed=seed)
    return ExperimentConfig(env_id=source, steps=steps, seed=seed)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark (see the module docstring); returns the exit code."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=40_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tasks", default=",".join(t for t, _ in TASKS))
    ap.add_argument("--quick", action="store_true", help="N = 50, 3000 steps")
    a = ap.parse_args(argv)
    n, steps = (50, 3000) if a.quick else (a.n, a.steps)
    ccfg = CertifyConfig(n=n, jobs=a.jobs)
    rows: list[dict[str, Any]] = []
    chosen = set(a.tasks.split(","))
    for name, source in TASKS:
        if name not in chosen:
            continue
        d = a.out / name
        t0 = time.perf_counter()
        metrics = run_experiment(_experiment(source, steps, a.seed), d)
        t1 = time.perf_counter()
        rep = certify_run(d, ccfg)
        t2 = time.perf_counter()
        row = {
            **certificate_row("spt-cpace", name, a.seed, rep),
            "held_out_success": metrics["eval"]["success_rate"],
            "train_s": round(t1 - t0, 1),
            "certify_s": round(t2 - t1, 1),
            "oracle_reused": rep.oracle_reused,
        }
        rows.append(row)
        print(f"{name}: train {row['train_s']} s, certify {row['certify_s']} s", flush=True)
        print(rep.certificate.rows[-1], flush=True)
    table = certificate_table(rows, ccfg).replace("| method |", "| task |")
    (a.out / "certify.md").write_text(
        f"# SPT-CPACE certificates ({steps} steps, seed {a.seed})\n\n{table}", encoding="utf-8"
    )
    (a.out / "certify.json").write_text(
        json.dumps({"config": ccfg.to_dict(), "steps": steps, "rows": rows}, indent=2),
        encoding="utf-8",
    )
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
