"""Write ``docs/architecture.md`` from the code: the layers and one line per module.

The layer picture comes from the import-linter contracts of ``pyproject.toml`` (the same ones
the test command enforces), the module lines from each module's docstring (its first line).
The prose sections below the generated parts are kept here, so that the whole page is made
by one command and a test (``tests/test_architecture_doc.py``) fails when it is stale::

    .venv/bin/python tools/architecture.py          # rewrite docs/architecture.md
    .venv/bin/python tools/architecture.py --check  # exit 1 if it is not current
"""

from __future__ import annotations

import argparse
import ast
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "spt_dgpq"
DOC = ROOT / "docs" / "architecture.md"

INTRO = """\
# Architecture

The package reads top-down: each layer imports only from the layers below it, and no two
modules import each other, even for type hints. import-linter enforces both in the test
command (`pyproject.toml`, `[tool.importlinter]`); this page is generated from those contracts
and the modules' docstrings by `python tools/architecture.py` (a test fails when it is stale).
"""

PROSE = """\
## What lives where

* A new **learner** is a folder under `learner/` with a
  `learner.common.base.BaseLearner` subclass (its `_run`, `_predict`, save format and size
  counters; `learn`, `predict`, `save`, `load`, checkpoints and the training log come from the
  base class) and one `learner.registry.register_learner(LearnerSpec(...))` entry (name, class,
  settings class, label, the rewards it learns on, its rows in `compare`). The pipeline
  (`ExperimentConfig.algo`), `train --algo`, `evaluate`, `compare`, sweeps and the demo read
  the registry; `tests/learner/test_registry.py` adds a tiny learner that way and runs it
  through `train`, `evaluate` and `compare`.
* A new **learner setting** is a field of the learner's config class (`CPaceConfig` for the
  default SPT-CPACE, `DGPQConfig` for SPT-DGPQ; validated there); it reaches the CLI as
  `--set KEY=VALUE` and sweeps as `learner.KEY` without further code
  (`ExperimentConfig(learner={...})` checks it against the learner trained).
* A new **compiled kernel module** ends with `PYTHON = compile_kernels(globals(), ...)`
  (`_numba.py`): one rule for every compiled module, with numba or without it.
* A new **set type** is a `SetBase` subclass with `set_type = "name"` (or any class passed to
  `sets.register_set_type`); `set_from_dict` rebuilds it by that name.
* A new **plant** is a `Dynamics` (protocol in `envs/dynamics.py`) plus a `ReachAvoidTask`,
  wrapped by `ReachAvoidEnv`; nothing else needs to know about it.
* The **default learner** is one rule, `pipeline/config.default_algo`: SPT-CPACE with the SPT
  reward, SPT-DGPQ with `phi` / `distance`. A stored record without `algo` is read by
  `ExperimentConfig.from_record` as SPT-DGPQ (what it ran), so old run directories,
  checkpoints and sweeps keep their meaning and hashes.
* A new **entry point that trains** builds `ExperimentConfig`s and calls `run_experiment`
  (directly, or through `_pool.run_tasks` for many, as the studies do): it inherits resume,
  locking, the run-directory schema and the evaluation-seed rule.

## How a parameter flows from the CLI to the agent

`spt-dgpq train --env spt_dgpq/DCMotor-v0 --algo spt-dgpq --set lipschitz=0.1 --steps 40000
--out runs/dc0`:

1. `cli/_train.py`: `parse_overrides(("lipschitz=0.1",))` -> `{"lipschitz": 0.1}` (keys of no
   registered learner's settings are refused with the list of fields);
2. `pipeline/config.py`: `ExperimentConfig(env_id=..., algo="spt-dgpq", learner={"lipschitz":
   0.1}, steps=...)` looks the learner up in the registry and checks the keys against its
   settings class (without `--algo`, the default SPT-CPACE refuses `lipschitz` naming
   `--algo spt-dgpq`); `cfg.validate()` builds the env and the agent once so that bad values
   fail before any directory is made;
3. `pipeline/rundir.py`: `make_run_dir("runs/dc0")` creates or claims the directory
   (ownership marker), `pipeline/lock.py` locks it;
4. `pipeline/experiment.py`: `run_experiment(cfg, run_dir)` -> `cfg.build()` ->
   `envs/factory.make_env(env_id, reward, env_kwargs)` and the registered class,
   `SPTDGPQ(env, seed=cfg.seed, lipschitz=0.1)`;
5. `learner/dgpq/agent.py`: the keyword overrides the per-benchmark default
   (`learner/dgpq/config.BENCHMARK_DEFAULTS`), then the `DGPQConfig` default; the resolved
   config and the derived values (`resolved_settings()`) are written to `config.json`, the
   model to `model.zip`, the metrics to `metrics.json` (last: it marks the run finished).

`spt-dgpq sweep`, `reproduce`, `compare` and `case-study` enter at step 2 with their own
`ExperimentConfig`s; `train --resume RUN_DIR` rebuilds the config from `config.json`;
`evaluate RUN_DIR` is `pipeline/evaluate.evaluate_run`.

## One run path, one schema

Every training goes through `pipeline.experiment.run_experiment`. Its run directory
(`pipeline/rundir.py`) always has the same files: `config.json` (with the experiment and its
hash), `versions.json`, `model.zip`, `progress.csv`, `train_stats.json`, `episodes.csv`,
`metrics.json`, optionally `checkpoint.zip`, `curve.csv`, `trajectories.json`, `eval/`. Held-out
evaluation starts are `task.sample_initial(default_rng(1_000_000 + seed), n)` everywhere
(`rundir.eval_seed`, `rundir.held_out_starts`), so every method and every entry point sees the
same starts for the same seed.
"""


def _summary(path: Path) -> str:
    """The first line of a module's docstring (``""`` without one)."""
    doc = ast.get_docstring(ast.parse(path.read_text()))
    return doc.strip().splitlines()[0].strip() if doc else ""


def _contracts() -> list[dict[str, object]]:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    contracts: list[dict[str, object]] = data["tool"]["importlinter"]["contracts"]
    return contracts


def _items(value: object) -> list[object]:
    assert isinstance(value, list)
    return value


def _layers() -> list[str]:
    """The top-level layer lines of the main contract, top first."""
    for c in _contracts():
        if c["type"] == "layers" and "containers" not in c:
            return [str(layer) for layer in _items(c["layers"])]
    raise SystemExit("pyproject.toml: no top-level layers contract")


def _picture() -> str:
    lines = [
        "## Layers",
        "",
        "Top to bottom; a layer imports only from the layers below it (`a | b`: siblings that",
        "do not import each other):",
        "",
        "```",
    ]
    for k, layer in enumerate(_layers()):
        names = [p.strip().removeprefix("spt_dgpq.") for p in layer.split("|")]
        lines.append(f"{len(_layers()) - k:>3}  " + "  |  ".join(names))
    lines += ["```", ""]
    inner = [c for c in _contracts() if c["type"] == "layers" and "containers" in c]
    for c in inner:
        containers = ", ".join(str(x).removeprefix("spt_dgpq.") for x in _items(c["containers"]))
        order = " > ".join(str(x).strip("()") for x in _items(c["layers"]))
        lines.append(f"Inside `{containers}`: {order} ({c['name']}).")
        lines.append("")
    return "\n".join(lines)


def _package_order() -> list[str]:
    """Packages and top modules in layer order, top first (paths relative to ``SRC``)."""
    out: list[str] = []
    for layer in _layers():
        for part in layer.split("|"):
            out.append(part.strip().removeprefix("spt_dgpq.").replace(".", "/"))
    return out


def _modules_of(unit: str) -> list[Path]:
    d = SRC / unit
    if d.is_dir():
        return sorted(
            d.rglob("*.py"), key=lambda p: (p.parent.as_posix(), p.name != "__init__.py", p.name)
        )
    f = SRC / f"{unit}.py"
    return [f] if f.is_file() else []


def _module_list() -> str:
    lines = ["## Modules", "", "One line per module (its docstring's first line), by layer.", ""]
    seen: set[Path] = set()
    for unit in _package_order():
        mods = _modules_of(unit)
        if not mods:
            continue
        lines.append(f"### `{unit}" + ("/" if (SRC / unit).is_dir() else ".py") + "`")
        lines.append("")
        for m in mods:
            seen.add(m)
            rel = m.relative_to(SRC).as_posix()
            lines.append(f"* `{rel}`: {_summary(m)}")
        lines.append("")
    rest = [p for p in sorted(SRC.glob("*.py")) if p not in seen]
    if rest:
        lines.append("### The package")
        lines.append("")
        for m in rest:
            lines.append(f"* `{m.relative_to(SRC).as_posix()}`: {_summary(m)}")
        lines.append("")
    return "\n".join(lines)


def render() -> str:
    """The whole page."""
    return "\n".join([INTRO, _picture(), _module_list(), PROSE]).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the page, or with ``--check`` exit 1 if the written one differs."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="only check that the page is current")
    args = p.parse_args(argv)
    text = render()
    if args.check:
        if DOC.read_text() != text:
            print(f"{DOC} is stale: run python tools/architecture.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(text)
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
