"""A newcomer's first runs, cold and warm: ``make demo``, ``train``, ``compare`` and the tests.

Clones the repository's committed ``HEAD`` into a fresh folder (nothing of this checkout's
virtualenv or numba cache comes along) and times, as a newcomer would run them:

* ``make demo`` in the fresh clone: *cold* (creates ``.venv``, installs the package, numba
  compiles every kernel the demo uses) and *warm* (the same command again after removing
  ``runs/quick``: installed, kernels cached);
* ``spt-dgpq train`` (SPT-CPACE on the DC motor, ``--steps``) and ``spt-dgpq compare`` (a
  task file of ``examples/tasks``, one seed) with the clone's ``.venv``, *cold* (an empty
  numba cache, ``NUMBA_CACHE_DIR``) and *warm* (the same cache again); with each run's
  ``train_s`` and ``compile_s`` from its ``metrics.json``;
* with ``--tests``, ``make test`` in the clone, cold (installs the test extras, empty numba
  cache) and warm (again).

pip's download cache is used as the machine has it (``--no-pip-cache``: without it, which
downloads every wheel again); ``PYTHONDONTWRITEBYTECODE``, ``VIRTUAL_ENV`` and ``NUMBA_*``
settings of the calling shell are dropped, as a fresh machine has none. Writes
``OUT/cold_start.md`` and ``OUT/cold_start.json``.

Usage::

    .venv/bin/python benchmarks/cold_start.py --out runs/cold-start            # ~5 min
    .venv/bin/python benchmarks/cold_start.py --out runs/cold-start --tests    # + ~20 min
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_REPO = Path(__file__).resolve().parent.parent
_COMPARE_TASK = "examples/tasks/double_integrator.toml"


def _run(cmd: list[str], cwd: Path, env: dict[str, str], log: Path) -> float:
    """Run ``cmd`` in ``cwd`` (output to ``log``); its wall seconds. Fails loudly."""
    t0 = time.perf_counter()
    with log.open("w") as out:
        proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = log.read_text().splitlines()[-20:]
        raise SystemExit(
            f"{' '.join(cmd)} failed ({proc.returncode}); log {log}:\n" + "\n".join(tail)
        )
    return seconds


def _run_info(run_dir: Path) -> dict[str, Any]:
    """``train_s`` / ``compile_s`` of a run (or the sums over a compare's runs)."""
    files = [run_dir / "metrics.json"] if (run_dir / "metrics.json").is_file() else []
    files = files or sorted(run_dir.rglob("metrics.json"))
    info = [json.loads(f.read_text())["run_info"] for f in files]
    return {
        "runs": len(info),
        "train_s": round(sum(float(i["train_s"]) for i in info), 3),
        "compile_s": round(sum(float(i.get("compile_s") or 0.0) for i in info), 3),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark (see the module docstring); returns the exit code."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=3000, help="train/compare steps per run")
    ap.add_argument("--tests", action="store_true", help="also time make test, cold and warm")
    ap.add_argument("--no-pip-cache", action="store_true", help="pip without its cache")
    ap.add_argument("--keep", action="store_true", help="keep the clone (printed)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="spt-dgpq-cold-"))
    clone = work / "clone"
    # as a fresh machine has it: no virtualenv, numba or bytecode settings of this shell
    drop = ("VIRTUAL_ENV", "NUMBA_", "PYTHONDONTWRITEBYTECODE")
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    env["PATH"] = os.pathsep.join(
        p for p in env.get("PATH", "").split(os.pathsep) if ".venv" not in p
    )
    if args.no_pip_cache:
        env["PIP_NO_CACHE_DIR"] = "1"
    rows: list[dict[str, Any]] = []
    logs = args.out / "logs"
    logs.mkdir(exist_ok=True)

    def timed(name: str, state: str, cmd: list[str], extra: dict[str, str] | None = None) -> float:
        seconds = _run(cmd, clone, {**env, **(extra or {})}, logs / f"{name}-{state}.log")
        rows.append({"command": " ".join(cmd), "what": name, "state": state, "wall_s": seconds})
        print(f"{name} ({state}): {seconds:.1f} s", file=sys.stderr)
        return seconds

    try:
        subprocess.run(["git", "clone", "-q", str(_REPO), str(clone)], check=True)
        timed("make demo", "cold", ["make", "demo"])
        shutil.rmtree(clone / "runs" / "quick")
        timed("make demo", "warm", ["make", "demo"])
        cli = str(clone / ".venv" / "bin" / "spt-dgpq")
        cache = {"NUMBA_CACHE_DIR": str(work / "numba-train")}
        compare_cache = {"NUMBA_CACHE_DIR": str(work / "numba-compare")}
        for state in ("cold", "warm"):
            out = clone / "runs" / f"train-{state}"
            train = [cli, "train", "--env", "spt_dgpq/DCMotor-v0", "--steps", str(args.steps)]
            timed("train", state, [*train, "--out", str(out)], cache)
            rows[-1].update(_run_info(out))
        for state in ("cold", "warm"):
            out = clone / "runs" / f"compare-{state}"
            compare = [cli, "compare", "--task", _COMPARE_TASK, "--steps", str(args.steps)]
            compare += ["--seeds", "1", "--starts", "50", "--no-progress"]
            timed("compare", state, [*compare, "--out", str(out)], compare_cache)
            rows[-1].update(_run_info(out))
        if args.tests:
            for state in ("cold", "warm"):
                timed("make test", state, ["make", "test"])
    finally:
        if args.keep:
            print(f"clone kept in {clone}", file=sys.stderr)
        else:
            shutil.rmtree(work, ignore_errors=True)
    lines = [
        "| what | state | wall s | train s | compile s | command |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        train = f"{r['train_s']:.1f}" if "train_s" in r else "-"
        comp = f"{r['compile_s']:.1f}" if "compile_s" in r else "-"
        lines.append(
            f"| {r['what']} | {r['state']} | {r['wall_s']:.1f} | {train} | {comp} | "
            f"`{r['command'].replace(str(clone) + '/', '')}` |"
        )
    table = "\n".join(lines) + "\n"
    (args.out / "cold_start.md").write_text(table)
    (args.out / "cold_start.json").write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
