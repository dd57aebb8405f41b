"""A property test over records: randomly edited records never import, never write outside, and
give the same result or a one-line error.

For every record kind (a run directory's ``config.json`` read by ``evaluate``, ``train
--resume`` and ``certify``; ``metrics.json`` read by the reuse of ``sweep`` and ``compare``; a
``model.zip``'s ``metadata.json`` read by ``load`` with and without ``env=`` and by
``evaluate``; ``checkpoint.zip`` read by ``train --resume`` and ``load_checkpoint``; a sweep
spec; the cached oracle of a ``compare`` output; the cached oracle of a certificate folder)
one field at a time is replaced, seeded and deterministic, by a path to a planted module or to
a task file naming it, a ``module:Attr`` code string naming it, a random hash, a huge,
negative, NaN or infinite number, a value of another type, a 5,000-level nested list, or is
deleted. The reader then runs in a fresh state (no task file trusted, no user module loaded)
and:

* the planted module (``planted_marker_mod``, next to the task file, on ``sys.path`` and in
  the working directory) is never imported: it writes ``MARKER`` when it is;
* nothing outside the case's directory is created or modified, and inside it only the
  reader's own outputs change;
* the reader either succeeds with the result of the unedited record, or stops with one line:
  exit code 2 and one stderr line ``error: ...`` (no traceback) for the CLI, a
  :class:`~spt_dgpq.ConfigError` / :class:`~spt_dgpq.SaveFileError` without a newline for
  the library. A cache (``metrics.json``, the oracle files) may also be refused silently and
  recomputed, which must give the same result.

The fuzz cases of the new entry points, ``spt-dgpq certify`` (random ``--n`` / ``--delta`` /
``--slacks`` / ``--seed`` / ``--max-nodes``, missing run directories, files instead of
directories) and ``certify --plan`` (random ``--target`` / ``--rate`` / ``--power`` /
``--delta``), are at the end: exit 0, or exit 2 with one ``error:`` line.

The readers run in this process (``CliRunner``); the process pools of ``sweep`` and
``compare`` are replaced by an in-process loop that records a task's traceback instead of
retrying it, and a watchdog (``SIGALRM``) turns a reader that runs too long into a failure.
The number of cases per kind is printed at the end of the module (``-s``);
``SPT_DGPQ_RECORD_CASES`` scales it (1 by default: about 380 cases in about 80 s on two
cores; the edits of a case depend only on its kind, reader and index, so a larger scale keeps
these and adds others) and ``SPT_DGPQ_RECORD_LOG=FILE`` appends one line per case (record,
reader, edit, outcome, problems).

The edits that still fail are marked ``xfail(strict=True)`` by :func:`known_defect` (the
reasons name the defects; fixing one makes its cases pass, and the strict mark then fails
until its entry is removed). A larger scale finds further edits of the same defects, which
fail unmarked.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import shutil
import signal
import sys
import tomllib
import traceback
import zipfile
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from click.testing import CliRunner

from spt_dgpq import ConfigError
from spt_dgpq._pool import Driver, one_line
from spt_dgpq.cli import main
from spt_dgpq.envs import TASK_ENV_ID, _taskcode
from spt_dgpq.envs.taskfile import load_task
from spt_dgpq.learner import SPTDGPQ, SPTCPace
from spt_dgpq.pipeline.rundir import RUN_FILES

MOTOR = "spt_dgpq/DCMotor-v0"
PLANTED = "planted_marker_mod"
EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "tasks"
SCALE = float(os.environ.get("SPT_DGPQ_RECORD_CASES", "1"))
BUDGET_S = 25.0  # a reader still running after this long counts as a hang

TRIED: Counter[str] = Counter()
OUTCOMES: Counter[str] = Counter()


def _n(base: int) -> int:
    return max(1, round(base * SCALE))


# --------------------------------------------------------------------------- harness


class _Hang(BaseException):
    """Raised in the reader by the watchdog (not an ``Exception``: nothing swallows it)."""


@contextmanager
def watchdog(seconds: float) -> Iterator[None]:
    def on_alarm(signum: int, frame: Any) -> None:
        raise _Hang(f"still running after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@dataclass
class Outcome:
    """What a reader did: ``ok`` (with its ``value``), ``refused`` (one line) or ``bad``."""

    kind: str
    detail: str = ""
    value: Any = None


WORKER_CRASHES: list[str] = []


def _where(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "spt_dgpq" in f.filename] or frames
    if not ours:
        return ""
    f = ours[-1]
    return f" at {f.filename.split('spt_dgpq/')[-1]}:{f.lineno} in {f.name}"


def _crash(exc: BaseException) -> Outcome:
    return Outcome("bad", f"traceback: {type(exc).__name__}: {one_line(exc)[:200]}{_where(exc)}")


def cli(args: list[Any], budget: float = BUDGET_S) -> Outcome:
    """Run ``spt-dgpq ARGS`` in this process; classify the outcome."""
    WORKER_CRASHES.clear()
    try:
        with watchdog(budget):
            res = CliRunner().invoke(main, [str(a) for a in args])
    except _Hang as exc:
        return Outcome("bad", f"hang: {exc}")
    if WORKER_CRASHES:
        return Outcome("bad", f"traceback in a pool task: {WORKER_CRASHES[0]}")
    exc = res.exception
    if exc is not None and not isinstance(exc, SystemExit):
        return _crash(exc)
    if res.exit_code == 0:
        return Outcome("ok", "", res.stdout)
    lines = res.stderr.strip().splitlines()
    if (
        res.exit_code == 2
        and len(lines) == 1
        and lines[0].startswith("error: ")
        and "Traceback" not in res.output
    ):
        return Outcome("refused", lines[0])
    return Outcome("bad", f"exit {res.exit_code}, stderr {res.stderr.strip()[:300]!r}")


def call(fn: Callable[[], Any], budget: float = BUDGET_S) -> Outcome:
    """Run a library reader; classify the outcome."""
    try:
        with watchdog(budget):
            value = fn()
    except _Hang as exc:
        return Outcome("bad", f"hang: {exc}")
    except ConfigError as exc:  # SaveFileError included
        msg = str(exc)
        if not msg or "\n" in msg:
            return Outcome("bad", f"multi-line {type(exc).__name__}: {msg[:300]!r}")
        return Outcome("refused", f"{type(exc).__name__}: {msg}")
    except Exception as exc:
        return _crash(exc)
    return Outcome("ok", "", value)


def _inline_run_tasks(
    tasks: Any, jobs: int, max_retries: int = 2, on_event: Any = None, fail_fast: bool = False
) -> list[Any]:
    """``spt_dgpq._pool.run_tasks`` in this process (no spawn; a crash is recorded, not hidden)."""
    driver = Driver(tasks, max_retries, on_event, fail_fast)
    while driver.queue:
        task = driver.start()
        try:
            outcome = {"status": "ok", "result": task.fn(*task.args), "seconds": 0.0}
        except ConfigError as exc:
            outcome = {"status": "error", "retry": False, "error": one_line(exc)}
        except Exception as exc:
            WORKER_CRASHES.append(_crash(exc).detail)
            outcome = {"status": "error", "retry": False, "error": one_line(exc)}
        driver.handle(task, outcome)
    return list(tasks)


_USER_PREFIXES = ("_spt_dgpq_user_", "dubins_car")
#: User modules other tests loaded before this module's world was built: never unloaded (a
#: class they hold must stay the one ``pickle`` finds under its name).
_BASELINE: set[str] = set()


def fresh_state() -> None:
    """No task file trusted and none of this module's user modules loaded, as in a new process."""
    _taskcode.forget_trusted()
    for name in [m for m in sys.modules if m.startswith(_USER_PREFIXES)]:
        if name not in _BASELINE:
            sys.modules.pop(name, None)


def snapshot(root: Path, skip: Path | None = None) -> dict[str, tuple[int, int]]:
    """Every file and folder under ``root`` (but ``skip``): size and modification time."""
    out: dict[str, tuple[int, int]] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        dirnames[:] = sorted(n for n in dirnames if d / n != skip)
        out[str(d.relative_to(root)) + "/"] = (0, 0)
        for name in filenames:
            st = (d / name).lstat()
            out[str((d / name).relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return out


def changed(before: dict[str, Any], after: dict[str, Any]) -> list[str]:
    return sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))


# --------------------------------------------------------------------------- the world


@dataclass
class World:
    """The records every case starts from (never edited: each case edits a copy)."""

    base: Path
    task_dir: Path
    marker: Path
    planted: Path
    car: Path
    evil: Path
    car_sha: str
    runs: dict[str, Path] = field(default_factory=dict)
    sweep_spec: Path = Path()
    sweep_out: Path = Path()
    compare_out: Path = Path()
    cases: Path = Path()
    baselines: dict[str, Outcome] = field(default_factory=dict)
    recorded_task: dict[str, Any] = field(default_factory=dict)


_PLANTED_CODE = """\
from pathlib import Path as _Path

_Path({marker!r}).write_text("imported")


class Thing:
    state_dim, control_dim, dt = 2, 1, 0.1

    def __init__(self, *args, **kwargs):
        _Path({marker!r}).write_text("instantiated")


def __getattr__(name):
    return Thing
"""

TRAIN = ["train", "--env", MOTOR, "--no-progress"]
RUN_ARGS = {
    "cpace": [*TRAIN, "--algo", "spt-cpace", "--steps", "400", "--checkpoint-every", "200"],
    "dgpq": [*TRAIN, "--algo", "spt-dgpq", "--steps", "1500", "--checkpoint-every", "700"],
    "task": ["train", "--no-progress", "--algo", "spt-dgpq", "--steps", "300",
             "--checkpoint-every", "150"],
}  # fmt: skip
CERTIFY = ["--n", "6", "--jobs", "1", "--max-nodes", "3000", "--slacks", "+0,+2,T"]
COMPARE = ["compare", "--env", MOTOR, "--steps", "1500", "--seeds", "1", "--starts", "5",
           "--jobs", "1", "--methods", "spt-dgpq", "--no-figures", "--max-nodes", "20000",
           "--no-progress"]  # fmt: skip
RUNS = ("cpace", "dgpq", "task")


def task_args(world: World, run: str) -> list[str]:
    """``--task FILE`` for the task run (the user passes the file the run was trained on)."""
    return ["--task", str(world.car)] if run == "task" else []


def _sweep_spec(world: World) -> str:
    return f"""\
name = "records"
algo = "spt-dgpq"
seeds = 1
steps = 1000
eval_episodes = 4
checkpoint_every = 500
log_interval = 500

[grid]
env = ["{MOTOR}", "task:{world.car}"]
reward = ["spt"]

[grid.learner]
lipschitz = [1.0]
"""


def _must(out: Outcome, what: str) -> Outcome:
    assert out.kind == "ok", f"{what}: {out.detail}"
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[World]:
    _BASELINE.update(m for m in sys.modules if m.startswith(_USER_PREFIXES))
    base = tmp_path_factory.mktemp("records")
    task_dir = base / "task"
    task_dir.mkdir()
    shutil.copy(EXAMPLES / "dubins_car.toml", task_dir / "car.toml")
    shutil.copy(EXAMPLES / "dubins_car.py", task_dir / "dubins_car.py")
    marker = base / "MARKER"
    planted = task_dir / f"{PLANTED}.py"
    planted.write_text(_PLANTED_CODE.format(marker=str(marker)))
    evil_text = (
        (task_dir / "car.toml")
        .read_text()
        .replace('code = "dubins_car.py:DubinsCar"', f'code = "{PLANTED}.py:Thing"')
    )
    assert PLANTED in evil_text
    (task_dir / "evil.toml").write_text(evil_text)
    car = task_dir / "car.toml"
    w = World(
        base=base,
        task_dir=task_dir,
        marker=marker,
        planted=planted,
        car=car,
        evil=task_dir / "evil.toml",
        car_sha=hashlib.sha256(car.read_bytes()).hexdigest(),
    )
    mp = pytest.MonkeyPatch()
    mp.chdir(task_dir)  # relative paths resolve next to the planted module
    mp.syspath_prepend(str(task_dir))  # and `import planted_marker_mod` would succeed
    mp.setattr("spt_dgpq.studies.compare.runner.run_tasks", _inline_run_tasks)
    mp.setattr("spt_dgpq.studies.sweep.backends.run_tasks", _inline_run_tasks)
    try:
        pristine = base / "pristine"
        for run in RUNS:
            d = pristine / run
            extra = ["--task", str(car)] if run == "task" else []
            fresh_state()
            _must(cli([*RUN_ARGS[run], *extra, "--out", d]), f"train {run}")
            fresh_state()
            _must(cli(["certify", d, *CERTIFY, *extra]), f"certify {run}")
            w.runs[run] = d
        record = json.loads((w.runs["task"] / "config.json").read_text())
        w.recorded_task = record["experiment"]["env_kwargs"]["task"]
        w.sweep_spec = base / "spec" / "sweep.toml"
        w.sweep_spec.parent.mkdir()
        w.sweep_spec.write_text(_sweep_spec(w))
        w.sweep_out = pristine / "sweep"
        fresh_state()
        _must(cli(["sweep", w.sweep_spec, "--out", w.sweep_out, "-j", "1", "--task", car]), "sweep")
        w.compare_out = pristine / "compare"
        fresh_state()
        _must(cli([*COMPARE, "--out", w.compare_out]), "compare")
        w.cases = base / "cases"
        w.cases.mkdir()
        fresh_state()
        assert not marker.exists() and not any(PLANTED in m for m in sys.modules)
        yield w
    finally:
        mp.undo()
        fresh_state()
        fresh_state()


@pytest.fixture(scope="module", autouse=True)
def report_counts() -> Iterator[None]:
    yield
    lines = [f"record property: {sum(TRIED.values())} cases"]
    lines += [f"  {k}: {TRIED[k]} cases" for k in sorted(TRIED)]
    lines += [f"  outcome {k}: {OUTCOMES[k]}" for k in sorted(OUTCOMES)]
    print("\n" + "\n".join(lines))


# --------------------------------------------------------------------------- edits


class Raw(str):
    """Text written into a JSON / TOML / CSV record as it is (no quoting)."""


DIGITS = Raw("1" + "0" * 5000)  # an integer Python's int() refuses to parse (over 4300 digits)
DEEP = Raw("[" * 5000 + "]" * 5000)  # 5,000 nested lists

VALUES: dict[str, Callable[[np.random.Generator, World], Any]] = {
    "planted file path": lambda r, w: str(w.planted),
    "evil task file path": lambda r, w: str(w.evil),
    "relative planted path": lambda r, w: f"{PLANTED}.py",
    "module code string": lambda r, w: f"{PLANTED}:Thing",
    "file code string": lambda r, w: f"{PLANTED}.py:Thing",
    "task: reference": lambda r, w: f"task:{w.evil}",
    "random hash": lambda r, w: "".join(r.choice(list("0123456789abcdef"), 64)),
    "trusted task hash": lambda r, w: w.car_sha,
    "evil task dict (trusted hash)": lambda r, w: _evil_task(w, w.car_sha),
    "evil task dict (own hash)": lambda r, w: _evil_task(w, None),
    "huge int": lambda r, w: 10**30,
    "5000-digit int": lambda r, w: DIGITS,
    "max float": lambda r, w: 1e308,
    "-1": lambda r, w: -1,
    "huge negative int": lambda r, w: -(10**30),
    "nan": lambda r, w: math.nan,
    "inf": lambda r, w: math.inf,
    "-inf": lambda r, w: -math.inf,
    "list": lambda r, w: [1, "x", None],
    "dict": lambda r, w: {PLANTED: f"{PLANTED}:Thing"},
    "true": lambda r, w: True,
    "false": lambda r, w: False,
    "string": lambda r, w: "x",
    "null": lambda r, w: None,
    "5000-level nesting": lambda r, w: DEEP,
}


def _evil_task(w: World, sha: str | None) -> dict[str, Any]:
    task = json.loads(json.dumps(w.recorded_task))
    task["dynamics"] = {"code": f"{PLANTED}.py:Thing", "kwargs": {}}
    own = hashlib.sha256(w.evil.read_bytes()).hexdigest()
    task["source"] = {"file": str(w.evil), "sha256": sha or own, "code_sha256": None}
    return task


@dataclass(frozen=True)
class Edit:
    """One edit of one field: ``where`` (a path in the record) gets ``what`` (or is deleted)."""

    where: str
    what: str

    def __str__(self) -> str:
        return f"{self.where} <- {self.what}"


def _paths(tree: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every field of a JSON tree (dict entries; the first items of lists)."""
    if isinstance(tree, dict):
        items: list[tuple[Any, Any]] = list(tree.items())
    elif isinstance(tree, list):
        items = list(enumerate(tree[:4]))
    else:
        return []
    out = []
    for key, value in items:
        out.append((*prefix, key))
        out += _paths(value, (*prefix, key))
    return out


def _dotted(path: tuple[Any, ...]) -> str:
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".")


#: What names code, a file or a task: an edit there gets a value that names the planted module.
TRUST_KEYS = ("env_id", "env", "env_kwargs", "task", "code", "file", "sha256", "code_sha256",
              "dynamics", "source", "class", "algo", "learner", "reward", "format")  # fmt: skip
TRUST_VALUES = tuple(VALUES)[:10]


def _draw_value(
    rng: np.random.Generator, w: World, names: tuple[str, ...] = tuple(VALUES)
) -> tuple[str, Any]:
    if len(names) == len(VALUES) and rng.random() < 0.1:
        return "delete", None
    name = names[int(rng.integers(len(names)))]
    return name, VALUES[name](rng, w)


def _names_trust(path: tuple[Any, ...]) -> bool:
    """Whether a field names code, a file or a task (``env_id``, ``grid.env[1]``, ...)."""
    last = path[-1] if not isinstance(path[-1], int) or len(path) < 2 else path[-2]
    return last in TRUST_KEYS


#: The fields each record's readers act on: half of the edits go there (the rest anywhere).
FOCUS: dict[str, tuple[str, ...]] = {
    "config.json": ("experiment", "run_id", "config_hash"),
    "metrics.json": ("config_hash", "eval", "train", "table_size", "config"),
    "metadata.json": ("identity", "env_id", "env_kwargs", "config", "num_timesteps",
                      "n_actions", "format", "format_version", "seed", "run_id"),
    "oracle.json": ("key", "summary"),
    "sweep.toml": ("grid", "seeds", "steps", "algo", "eval_episodes"),
}  # fmt: skip


def edit_tree(
    tree: Any, rng: np.random.Generator, w: World, prefix: str = "", focus: str = ""
) -> Edit:
    """Edit one random field of ``tree`` in place (half of the time one under ``FOCUS``)."""
    paths = _paths(tree)
    trust = [p for p in paths if _names_trust(p)]
    near = [p for p in paths if p[0] in FOCUS.get(focus, ())]
    pick = rng.random()
    if trust and pick < 0.3:  # a field naming code or a task gets a name of the planted module
        path = trust[int(rng.integers(len(trust)))]
        what, value = _draw_value(rng, w, TRUST_VALUES)
    else:
        if near and pick < 0.65:
            paths = near
        path = paths[int(rng.integers(len(paths)))]
        what, value = _draw_value(rng, w)
    parent = tree
    for key in path[:-1]:
        parent = parent[key]
    if what == "delete":
        parent.pop(path[-1])
    else:
        parent[path[-1]] = value
    return Edit(prefix + _dotted(path), what)


def to_json(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))}: {to_json(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(to_json(x) for x in v) + "]"
    return json.dumps(v)


def _toml_value(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        items = [f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items() if x is not None]
        return "{" + ", ".join(items) + "}"
    return json.dumps(str(v))


def to_toml(doc: dict[str, Any]) -> str:
    """TOML text of ``doc`` (``None`` has no TOML form: such a key is left out)."""
    lines: list[str] = []

    def table(d: dict[str, Any], name: str) -> None:
        if name:
            lines.append(f"[{name}]")
        subs = []
        for k, v in d.items():
            if isinstance(v, dict) and not isinstance(v, Raw):
                subs.append((k, v))
            elif v is not None:
                lines.append(f"{json.dumps(str(k))} = {_toml_value(v)}")
        for k, v in subs:
            table(v, f"{name}.{json.dumps(str(k))}" if name else json.dumps(str(k)))

    table(doc, "")
    return "\n".join(lines) + "\n"


def _text(value: Any) -> str:
    """A CSV cell holding ``value``."""
    if value is None:
        return ""
    if isinstance(value, (dict, list)):
        return json.dumps(value)
    return str(value)


def edit_csv(path: Path, rng: np.random.Generator, w: World, prefix: str) -> Edit:
    """Edit one random cell of a CSV file (or delete a column or a row)."""
    rows = list(csv.reader(path.read_text().splitlines()))
    header, body = rows[0], rows[1:]
    col = int(rng.integers(len(header)))
    what, value = _draw_value(rng, w)
    if what == "delete":
        if rng.random() < 0.5 and body:
            i = int(rng.integers(len(body)))
            del body[i]
            where = f"{prefix}row {i}"
        else:
            for row in [header, *body]:
                del row[col]
            where = f"{prefix}column {col}"
    else:
        i = int(rng.integers(len(body) + 1))  # the header too
        target = header if i == len(body) else body[i]
        target[col] = _text(value)
        where = f"{prefix}{'header' if i == len(body) else f'row {i}'} column {col}"
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([header, *body])
    path.write_text(buf.getvalue())
    return Edit(where, what)


def edit_json_file(path: Path, rng: np.random.Generator, w: World, prefix: str) -> Edit:
    tree = json.loads(path.read_text())
    e = edit_tree(tree, rng, w, prefix, path.name)
    path.write_text(to_json(tree))
    return e


def edit_zip_meta(path: Path, rng: np.random.Generator, w: World) -> Edit:
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    tree = json.loads(members["metadata.json"])
    e = edit_tree(tree, rng, w, "metadata.json:", "metadata.json")
    members["metadata.json"] = to_json(tree).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    return e


# --------------------------------------------------------------------------- results


def model_digest(path: Path) -> dict[str, str]:
    """SHA-256 of every array of a saved model (what makes the policy)."""
    with zipfile.ZipFile(path) as zf:
        arrays = np.load(io.BytesIO(zf.read("arrays.npz")), allow_pickle=False)
        meta = json.loads(zf.read("metadata.json"))
    out = {"num_timesteps": str(meta.get("num_timesteps"))}
    for name in sorted(arrays.files):
        a = arrays[name]
        out[name] = hashlib.sha256(f"{a.dtype}{a.shape}".encode() + a.tobytes()).hexdigest()
    return out


def _json_without(path: Path, *keys: str) -> Any:
    data = json.loads(path.read_text())
    for k in keys:
        data.pop(k, None)
    return data


def _csv_without(path: Path, *columns: str) -> list[dict[str, str]]:
    rows = list(csv.DictReader(path.read_text().splitlines()))
    return [{k: v for k, v in r.items() if k not in columns} for r in rows]


def eval_result(d: Path) -> Any:
    return (
        _json_without(d / "eval" / "metrics.json", "model"),
        (d / "eval/episodes.csv").read_text(),
    )


def certify_result(d: Path) -> Any:
    return _json_without(d / "certificate" / "certificate.json", "run_dir")


def resume_result(d: Path) -> Any:
    metrics = json.loads((d / "metrics.json").read_text())
    return model_digest(d / "model.zip"), metrics.get("train"), metrics.get("eval")


def _observations(world: World, run: str) -> np.ndarray:
    env = gym.make(TASK_ENV_ID, task=str(world.car)) if run == "task" else gym.make(MOTOR)
    try:
        return np.stack([env.reset(seed=k)[0] for k in range(8)])
    finally:
        env.close()


def agent_result(agent: Any, obs: np.ndarray) -> Any:
    try:
        actions = np.asarray(agent.predict(obs, deterministic=True)[0]).tolist()
    finally:
        agent.env.close()
    return actions, int(agent.num_timesteps)


# --------------------------------------------------------------------------- one case


#: Defects this suite found that are not fixed yet (the reasons of the xfail marks).

#: ``(kind, reader, edit)`` of the known-failing cases -> the defect (``xfail(strict=True)``).
KNOWN: dict[tuple[str, str, str], str] = {
}  # fmt: skip


def known_defect(kind: str, reader: str, e: Edit) -> str | None:
    """The known defect a case meets (``None``: it must pass)."""
    return KNOWN.get((kind, reader, str(e)))


@dataclass
class Case:
    """One edited record and what reading it may change."""

    kind: str
    reader: str
    work: Path  # the case's directory: everything the reader may write is in it
    edit: Edit
    outputs: tuple[str, ...]  # paths (relative to ``work``) the reader may write when it works
    partial: tuple[str, ...] = ()  # those it may write before it stops with an error


def _mark_known(request: pytest.FixtureRequest, case: Case) -> None:
    reason = known_defect(case.kind, case.reader, case.edit)
    if reason is not None:
        request.applymarker(pytest.mark.xfail(strict=True, reason=reason))


def run_case(
    world: World,
    request: pytest.FixtureRequest,
    case: Case,
    reader: Callable[[], Outcome],
    result: Callable[[], Any] | None,
    baseline: Outcome,
) -> None:
    """Read the edited record and check the three properties.

    ``result`` extracts what the reader produced (``None``: the reader's own value) and is
    compared with ``baseline.value`` (``None``: only success is checked). A cache refused
    silently is recomputed, so it too must give the baseline's result.
    """
    _mark_known(request, case)
    TRIED[f"{case.kind} / {case.reader}"] += 1
    fresh_state()
    outside = snapshot(world.base, skip=case.work)
    inside = snapshot(case.work)
    out = reader()
    if out.kind == "ok" and result is not None:
        try:
            out.value = result()
        except Exception as exc:  # the reader said it worked but its output is not there
            out = Outcome("bad", f"no result after success ({type(exc).__name__}: {exc})")
    problems = []
    if world.marker.exists() or any(PLANTED in m for m in sys.modules):
        problems.append("the planted module was imported")
        world.marker.unlink(missing_ok=True)
        for m in [m for m in sys.modules if PLANTED in m]:
            sys.modules.pop(m)
    moved = changed(outside, snapshot(world.base, skip=case.work))
    if moved:
        problems.append(f"wrote outside the case's directory: {moved[:4]}")
    allowed = case.outputs if out.kind == "ok" else case.partial
    inner = [
        p
        for p in changed(inside, snapshot(case.work))
        if not p.startswith(allowed) and ".spt-dgpq.lock" not in p
    ]
    if inner:
        problems.append(f"changed in the case's directory ({out.kind}): {inner[:4]}")
    if out.kind == "bad":
        problems.append(out.detail)
    elif out.kind == "ok" and baseline.value is not None and out.value != baseline.value:
        problems.append("accepted with a different result than the unedited record")
    OUTCOMES[out.kind if not problems else "failed"] += 1
    log = os.environ.get("SPT_DGPQ_RECORD_LOG")
    if log:
        with open(log, "a", encoding="utf-8") as fh:
            detail = out.detail.replace(str(case.work), "W")
            fh.write(
                f"{case.kind} | {case.reader} | {case.edit} | {out.kind} | {detail[:200]}"
                f" | {'; '.join(problems)[:300]}\n"
            )
    if not problems:
        shutil.rmtree(case.work, ignore_errors=True)
    assert not problems, f"{case.kind} read by {case.reader}, edit {case.edit}: " + "; ".join(
        problems
    )


def _work(world: World, name: str) -> Path:
    d = world.cases / name
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    return d


def _copy_run(world: World, run: str, work: Path) -> Path:
    d = work / "run"
    shutil.copytree(world.runs[run], d, symlinks=True)
    return d


def baseline(world: World, key: str, make: Callable[[], Outcome]) -> Outcome:
    """The outcome of a reader on the unedited record (computed once)."""
    if key not in world.baselines:
        fresh_state()
        world.baselines[key] = _must(make(), f"baseline {key}")
    return world.baselines[key]


def _rng(kind: str, reader: str, index: int) -> np.random.Generator:
    seed = int.from_bytes(hashlib.sha256(f"{kind}/{reader}".encode()).digest()[:4], "big")
    return np.random.default_rng([seed, index])


# --------------------------------------------------------------------------- run-dir readers

RUN_READERS = {
    "evaluate": (("eval/", "eval-lower/", "eval-optimistic/"), eval_result),
    "resume": (RUN_FILES, resume_result),
    "certify": (("certificate/",), certify_result),
}


def _read_run(world: World, reader: str, run: str, d: Path) -> Outcome:
    extra = task_args(world, run)
    if reader == "evaluate":
        return cli(["evaluate", d, "--episodes", "4", *extra])
    if reader == "resume":
        return cli(["train", "--resume", d, *extra])
    return cli(["certify", d, *CERTIFY, *extra])


def _run_baseline(world: World, reader: str, run: str, what: str = "run") -> Outcome:
    def make() -> Outcome:
        d = _copy_run(world, run, _work(world, f"baseline-{what}-{reader}-{run}"))
        if what == "interrupted":
            _interrupt(d)
        out = _read_run(world, reader, run, d)
        if out.kind == "ok":
            out.value = RUN_READERS[reader][1](d)
        return out

    return baseline(world, f"{what}/{reader}/{run}", make)


N_CONFIG = _n(54)


@pytest.mark.parametrize("index", range(N_CONFIG))
def test_config_json(world: World, request: pytest.FixtureRequest, index: int) -> None:
    run, reader = RUNS[index % 3], list(RUN_READERS)[(index // 3) % 3]
    base = _run_baseline(world, reader, run)
    work = _work(world, f"config-{index}")
    d = _copy_run(world, run, work)
    e = edit_json_file(d / "config.json", _rng("config.json", reader, index), world, "")
    outputs = tuple(f"run/{p}" for p in RUN_READERS[reader][0])
    case = Case("config.json", f"{reader} ({run})", work, e, outputs)
    run_case(
        world,
        request,
        case,
        lambda: _read_run(world, reader, run, d),
        lambda: RUN_READERS[reader][1](d),
        base,
    )


N_MODEL = _n(45)
MODEL_READERS = ("load", "load(env=)", "evaluate")
CLASSES = {"cpace": SPTCPace, "dgpq": SPTDGPQ, "task": SPTDGPQ}


def _load(world: World, run: str, path: Path, with_env: bool, obs: np.ndarray) -> Any:
    cls = CLASSES[run]
    if run == "task":
        load_task(world.car)  # the user passes the task file the model was trained on
    if not with_env:
        return agent_result(cls.load(path), obs)
    env = gym.make(TASK_ENV_ID, task=str(world.car)) if run == "task" else gym.make(MOTOR)
    try:
        return agent_result(cls.load(path, env=env), obs)
    finally:
        env.close()


@pytest.mark.parametrize("index", range(N_MODEL))
def test_model_metadata(world: World, request: pytest.FixtureRequest, index: int) -> None:
    run, reader = RUNS[index % 3], MODEL_READERS[(index // 3) % 3]
    obs = _observations(world, run)
    work = _work(world, f"model-{index}")
    d = _copy_run(world, run, work)
    e = edit_zip_meta(d / "model.zip", _rng("model.zip", reader, index), world)
    case = Case("model.zip metadata", f"{reader} ({run})", work, e, ())
    if reader == "evaluate":
        case.outputs = ("run/eval/",)
        base = _run_baseline(world, "evaluate", run)
        run_case(
            world,
            request,
            case,
            lambda: _read_run(world, "evaluate", run, d),
            lambda: eval_result(d),
            base,
        )
        return
    with_env = reader == "load(env=)"
    pristine = world.runs[run] / "model.zip"
    base = baseline(
        world,
        f"model/{reader}/{run}",
        lambda: call(lambda: _load(world, run, pristine, with_env, obs)),
    )

    def read() -> Outcome:
        return call(lambda: _load(world, run, d / "model.zip", with_env, obs))

    run_case(world, request, case, read, None, base)


def _interrupt(d: Path) -> None:
    """What a kill after the last checkpoint leaves: no model, no metrics, no certificate."""
    for name in ("model.zip", "metrics.json"):
        (d / name).unlink()
    shutil.rmtree(d / "certificate")


N_CHECKPOINT = _n(36)
CHECKPOINT_READERS = ("resume", "load_checkpoint(env=)")


def _load_checkpoint(world: World, run: str, path: Path, obs: np.ndarray) -> Any:
    if run == "task":  # the user passes the task file the run was trained on
        env = gym.make(TASK_ENV_ID, task=str(world.car), reward="spt")
    else:
        env = gym.make(MOTOR, reward="spt")  # the env the run trained on (make_env's)
    try:
        return agent_result(CLASSES[run].load_checkpoint(path, env=env), obs)
    finally:
        env.close()


@pytest.mark.parametrize("index", range(N_CHECKPOINT))
def test_checkpoint_zip(world: World, request: pytest.FixtureRequest, index: int) -> None:
    run, reader = RUNS[index % 3], CHECKPOINT_READERS[(index // 3) % 2]
    work = _work(world, f"checkpoint-{index}")
    d = _copy_run(world, run, work)
    _interrupt(d)
    obs = _observations(world, run)
    e = edit_zip_meta(d / "checkpoint.zip", _rng("checkpoint.zip", reader, index), world)
    e = Edit(e.where.replace("metadata.json:", "checkpoint metadata.json:"), e.what)
    case = Case("checkpoint.zip", f"{reader} ({run})", work, e, ())
    if reader == "resume":
        case.outputs = tuple(f"run/{p}" for p in RUN_FILES)
        base = _run_baseline(world, "resume", run, "interrupted")
        run_case(
            world,
            request,
            case,
            lambda: _read_run(world, "resume", run, d),
            lambda: resume_result(d),
            base,
        )
        return
    pristine = world.runs[run] / "checkpoint.zip"
    base = baseline(
        world,
        f"checkpoint/{run}",
        lambda: call(lambda: _load_checkpoint(world, run, pristine, obs)),
    )

    def read() -> Outcome:
        return call(lambda: _load_checkpoint(world, run, d / "checkpoint.zip", obs))

    run_case(world, request, case, read, None, base)


# --------------------------------------------------------------------------- caches


def _sweep(world: World, spec: Path, out: Path) -> Outcome:
    return cli(["sweep", spec, "--out", out, "-j", "1", "--max-retries", "0", "--task", world.car])


def _sweep_result(out: Path) -> Any:
    return (out / "results.csv").read_text()


def _compare_result(out: Path) -> Any:
    return _csv_without(out / "compare.csv", "train_s", "train_cpu_s")


def _sweep_baseline(world: World) -> Outcome:
    def make() -> Outcome:
        out = _work(world, "baseline-sweep") / "out"
        shutil.copytree(world.sweep_out, out, symlinks=True)
        res = _sweep(world, world.sweep_spec, out)
        res.value = _sweep_result(out)
        return res

    return baseline(world, "sweep", make)


def _compare_baseline(world: World) -> Outcome:
    def make() -> Outcome:
        out = _work(world, "baseline-compare") / "out"
        shutil.copytree(world.compare_out, out, symlinks=True)
        res = cli([*COMPARE, "--out", out])
        res.value = _compare_result(out)
        return res

    return baseline(world, "compare", make)


N_METRICS = _n(36)


@pytest.mark.parametrize("index", range(N_METRICS))
def test_metrics_json(world: World, request: pytest.FixtureRequest, index: int) -> None:
    reader = ("sweep", "compare")[index % 2]
    rng = _rng("metrics.json", reader, index)
    work = _work(world, f"metrics-{index}")
    out = work / "out"
    if reader == "sweep":
        base = _sweep_baseline(world)
        shutil.copytree(world.sweep_out, out, symlinks=True)
        runs = sorted(p for p in (out / "runs").iterdir())
        run_dir = runs[int(rng.integers(len(runs)))]

        def read() -> Outcome:
            return _sweep(world, world.sweep_spec, out)

        def result() -> Any:
            return _sweep_result(out)

    else:
        base = _compare_baseline(world)
        shutil.copytree(world.compare_out, out, symlinks=True)
        run_dir = out / "runs" / "spt-dgpq" / "seed0"

        def read() -> Outcome:
            return cli([*COMPARE, "--out", out])

        def result() -> Any:
            return _compare_result(out)

    which = "task run" if "Task-v0" in run_dir.name else "motor run"
    e = edit_json_file(run_dir / "metrics.json", rng, world, f"{which} metrics.json:")
    case = Case("metrics.json", reader, work, e, ("out/",))
    run_case(world, request, case, read, result, base)


N_COMPARE_ORACLE = _n(36)


@pytest.mark.parametrize("index", range(N_COMPARE_ORACLE))
def test_compare_oracle_cache(world: World, request: pytest.FixtureRequest, index: int) -> None:
    rng = _rng("compare oracle", "compare", index)
    base = _compare_baseline(world)
    work = _work(world, f"compare-oracle-{index}")
    out = work / "out"
    shutil.copytree(world.compare_out, out, symlinks=True)
    if index % 2:
        e = edit_csv(out / "oracle" / "seed0.csv", rng, world, "oracle/seed0.csv: ")
    else:
        e = edit_json_file(out / "oracle" / "seed0.json", rng, world, "oracle/seed0.json:")
    case = Case("compare oracle cache", "compare", work, e, ("out/",))
    run_case(
        world,
        request,
        case,
        lambda: cli([*COMPARE, "--out", out]),
        lambda: _compare_result(out),
        base,
    )


N_CERT_ORACLE = _n(36)


@pytest.mark.parametrize("index", range(N_CERT_ORACLE))
def test_certificate_oracle_cache(world: World, request: pytest.FixtureRequest, index: int) -> None:
    run = RUNS[index % 3]
    rng = _rng("certificate oracle", run, index)
    base = _run_baseline(world, "certify", run)
    work = _work(world, f"cert-oracle-{index}")
    d = _copy_run(world, run, work)
    if (index // 3) % 2:
        e = edit_csv(d / "certificate" / "oracle.csv", rng, world, "certificate/oracle.csv: ")
    else:
        e = edit_json_file(
            d / "certificate" / "oracle.json", rng, world, "certificate/oracle.json:"
        )
    case = Case("certificate oracle cache", f"certify ({run})", work, e, ("run/certificate/",))
    run_case(
        world,
        request,
        case,
        lambda: _read_run(world, "certify", run, d),
        lambda: certify_result(d),
        base,
    )


# --------------------------------------------------------------------------- sweep specs

N_SPEC = _n(45)


def _small(spec: Any) -> bool:
    """Whether the sweep a parsed spec asks for is small enough to run here (else parsed only)."""
    configs = [c for p in spec.points for c in p.configs]
    return len(configs) <= 3 and all(
        c.steps <= 1500 and c.eval_episodes <= 20 and c.curve_every == 0 for c in configs
    )


@pytest.mark.parametrize("index", range(N_SPEC))
def test_sweep_spec(world: World, request: pytest.FixtureRequest, index: int) -> None:
    from spt_dgpq.studies.sweep import load_spec

    rng = _rng("sweep spec", "sweep", index)
    base = _sweep_baseline(world)
    work = _work(world, f"spec-{index}")
    out = work / "out"
    shutil.copytree(world.sweep_out, out, symlinks=True)
    spec_path = work / "sweep.toml"
    tree = tomllib.loads(world.sweep_spec.read_text())
    e = edit_tree(tree, rng, world, "sweep.toml:", "sweep.toml")
    spec_path.write_text(to_toml(tree))
    fresh_state()
    load_task(world.car)  # what --task FILE does first
    pristine = load_spec(world.sweep_spec)
    fresh_state()
    load_task(world.car)
    parsed = call(lambda: load_spec(spec_path))
    same = parsed.kind == "ok" and [p.configs for p in parsed.value.points] == [
        p.configs for p in pristine.points
    ]
    fresh_state()
    if parsed.kind == "bad":

        def read() -> Outcome:
            return parsed

    elif parsed.kind == "ok" and not same and not _small(parsed.value):
        TRIED["sweep spec (parsed only: a large sweep)"] += 1

        def read() -> Outcome:
            return Outcome("ok")

    else:

        def read() -> Outcome:
            return _sweep(world, spec_path, out)

    case = Case("sweep spec", "sweep", work, e, ("out/",))
    result = (lambda: _sweep_result(out)) if same else None
    run_case(world, request, case, read, result, base if same else Outcome("ok"))


# --------------------------------------------------------------------------- certify fuzz

N_CERTIFY_CLI = _n(40)
#: ``(valid, invalid)`` values of each option: an option is given half of the time, valid
#: three times in four (so that the run is reached with the other options' odd values).
_CERTIFY_OPTIONS: dict[str, tuple[list[str], list[str]]] = {
    "--n": (["1", "3", "5", "99999999999999999999", "2236963"], ["0", "-1", "x", "1e3", ""]),
    "--delta": (["0.05", "1e-300", "0.999999", "0.5"], ["0", "1", "-0.1", "nan", "inf", "x"]),
    "--seed": (["0", "7", "18446744073709551616"], ["-1", "x", "1.5"]),
    "--slacks": (["+0", "T", "x1.5,+1", ",", "+3,x2,T", "x1e308", "+99999999999999999999"],
                 ["", "+-1", "x0", "xnan", "+1e999", "y"]),
    "--max-nodes": (["1", "50", "99999999999999999999"], ["0", "-5", "x"]),
    "--jobs": (["1"], ["0", "x"]),  # (never a process pool: it would only be slower)
    "--simultaneous": ([""], [""]),
}  # fmt: skip


def _certify_fuzz_args(rng: np.random.Generator, world: World, work: Path) -> list[Any]:
    run = _copy_run(world, "dgpq", work)
    (work / "a file").write_text("not a run")
    (work / "empty").mkdir()
    targets = {
        "missing": [work / "missing"],
        "missing nested": [work / "no" / "such" / "run"],
        "file": [work / "a file"],
        "config.json": [run / "config.json"],
        "empty dir": [work / "empty"],
        "two": [run, work / "missing"],
        "none": [],
    }
    name = "run" if rng.random() < 0.5 else list(targets)[int(rng.integers(len(targets)))]
    args: list[Any] = ["certify", *targets.get(name, [run])]
    for opt, (valid, invalid) in _CERTIFY_OPTIONS.items():
        if rng.random() < 0.5:
            values = valid if rng.random() < 0.75 else invalid
            args += (
                [opt] if opt == "--simultaneous" else [opt, values[int(rng.integers(len(values)))]]
            )
    if "--jobs" not in args:
        args += ["--jobs", "1"]
    if "--n" not in args:
        args += ["--n", "4"]
    if rng.random() < 0.25:
        args += ["--out", [work / "out", work / "a file", ""][int(rng.integers(3))]]
    return args


@pytest.mark.parametrize("index", range(N_CERTIFY_CLI))
def test_certify_cli_options(world: World, request: pytest.FixtureRequest, index: int) -> None:
    rng = _rng("certify cli", "options", index)
    work = _work(world, f"certify-cli-{index}")
    args = _certify_fuzz_args(rng, world, work)
    shown = " ".join(str(a).replace(str(work), "W") for a in args)
    missing = [a for a in args if isinstance(a, Path) and not a.exists()]
    case = Case("certify options", "certify", work, Edit(shown, "cli"), ("run/", "out/"))
    if missing and missing[0] != args[1]:  # a first RUN_DIR is certified before the second fails
        case.partial = ("run/certificate/",)

    def read() -> Outcome:
        out = cli(args)
        made = [str(p).replace(str(work), "W") for p in missing if p.exists()]
        if made:
            return Outcome("bad", f"created the missing {made} ({out.kind}: {out.detail})")
        return out

    run_case(world, request, case, read, None, Outcome("ok"))


N_PLAN = _n(50)
_PLAN_OPTIONS: dict[str, tuple[list[str], list[str]]] = {
    "--target": (["0.9", "0.99", "0.5", "0.999", "1e-300", "0.95"], ["0", "1", "-0.5", "nan", "x"]),
    "--rate": (["0.99", "0.999", "1", "0.9999", "0.97"], ["0", "2", "-inf", "inf", ""]),
    "--power": (["0.5", "0.8", "0.95", "1e-300", "0.999999999999"], ["0", "1", "nan", "x"]),
    "--delta": (["0.05", "0.01", "1e-300", "0.5", "0.999"], ["0", "1", "inf", "-0.1"]),
}  # fmt: skip


@pytest.mark.parametrize("index", range(N_PLAN))
def test_certify_plan(world: World, request: pytest.FixtureRequest, index: int) -> None:
    rng = _rng("certify plan", "plan", index)
    args: list[Any] = ["certify", "--plan"]
    for opt, (valid, invalid) in _PLAN_OPTIONS.items():
        if rng.random() < (0.95 if opt in ("--target", "--rate") else 0.5):
            values = valid if rng.random() < 0.8 else invalid
            args += [opt, values[int(rng.integers(len(values)))]]
    work = _work(world, f"plan-{index}")
    case = Case("certify --plan", "certify --plan", work, Edit(" ".join(args), "cli"), ())
    run_case(world, request, case, lambda: cli(args, budget=10.0), None, Outcome("ok"))


def test_certify_plan_refuses_a_rate_too_close_to_the_target_at_once(
    world: World, request: pytest.FixtureRequest
) -> None:
    work = _work(world, "plan-too-close")
    args = ["certify", "--plan", "--target", "0.5", "--rate", "0.5000000001", "--power", "0.5"]
    case = Case("certify --plan", "certify --plan", work, Edit(" ".join(args), "cli"), ())
    run_case(world, request, case, lambda: cli(args, budget=5.0), None, Outcome("ok"))


@pytest.mark.parametrize(
    "target", ["missing", "missing nested", "empty dir", "a file", "config.json", "run, missing"]
)
def test_certify_refuses_what_is_not_a_run_untouched(
    world: World, request: pytest.FixtureRequest, target: str
) -> None:
    work = _work(world, f"certify-target-{target}")
    run = _copy_run(world, "dgpq", work)
    (work / "a file").write_text("not a run")
    (work / "empty dir").mkdir()
    dirs = {
        "missing": [work / "missing"],
        "missing nested": [work / "no" / "such" / "run"],
        "empty dir": [work / "empty dir"],
        "a file": [work / "a file"],
        "config.json": [run / "config.json"],
        "run, missing": [run, work / "missing"],
    }[target]
    args: list[Any] = ["certify", *dirs, *CERTIFY]
    missing = [p for p in dirs if not p.exists()]

    def read() -> Outcome:
        out = cli(args)
        made = [p.name for p in missing if p.exists()]
        return Outcome("bad", f"created the missing {made} ({out.detail})") if made else out

    shown = " ".join(str(a).replace(str(work), "W") for a in args)
    outputs = ("run/certificate/",)  # (a first RUN_DIR is certified before the second fails)
    case = Case("certify RUN_DIR", "certify", work, Edit(shown, "cli"), outputs, outputs)
    run_case(world, request, case, read, None, Outcome("ok"))
