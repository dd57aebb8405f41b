"""The task-file schema: validation of each section into canonical plain data.

Used by :mod:`spt_dgpq.envs.taskfile`. Every check raises a one-line
:class:`~spt_dgpq.ConfigError` ``"<file>: <key>: <what is wrong>"``; every section comes back
in its canonical form (defaults filled in, numbers as floats, matrices as nested lists), so
that two files describing the same task give equal dicts.

Numbers are TOML integers or floats, never strings or booleans (:func:`numbers`); a union
nests at most :data:`MAX_SET_DEPTH` levels; a plant with ``m > 1`` inputs takes its actions
as a list of ``m``-element lists.
"""

from __future__ import annotations

import inspect
import math
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import (
    as_real_array,
    check_json,
    finite_real,
    integer,
    is_real,
    plain_json,
)
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import _taskcode
from spt_dgpq.envs.dynamics import Dynamics, LinearSystem, PendulumDynamics, as_control
from spt_dgpq.rewards import make_reward
from spt_dgpq.sets import _REGISTRY as _SET_TYPES  # the set-type registry (factories by name)
from spt_dgpq.sets import Box, StateSet, registered_set_types, set_from_dict
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "BUILTIN_DYNAMICS",
    "HINTS",
    "MAX_SET_DEPTH",
    "MAX_TASK_BYTES",
    "REQUIRED",
    "TOP_KEYS",
    "actions",
    "as_table",
    "check_bounds",
    "check_kwargs",
    "check_time_step",
    "deepest_key",
    "dynamics_dict",
    "err",
    "numbers",
    "numeric_args",
    "only",
    "read_file",
    "rekey",
    "reward_dict",
    "scalars",
    "set_dict",
]


FloatArray = NDArray[np.float64]
_F32_MAX = float(np.finfo(np.float32).max)

#: The deepest nesting of unions in a set (``union`` of ``union`` of ... counts one per level).
MAX_SET_DEPTH = 32
#: The largest task file read, in bytes (4 MiB: a task file describes one task).
MAX_TASK_BYTES = 4 * 2**20


def _linear(A: Any, B: Any, dt: Any) -> LinearSystem:
    return LinearSystem(A, B, dt)


#: Built-in dynamics by ``type``: the factory and its keyword arguments (all numbers).
BUILTIN_DYNAMICS: dict[str, Callable[..., Dynamics]] = {
    "linear": _linear,
    "pendulum": PendulumDynamics,
}

#: Every top-level key of a task file, in the order :meth:`TaskSpec.to_toml` writes them.
TOP_KEYS = (
    "name",
    "description",
    "state_names",
    "state_units",
    "horizon",
    "safety_margin",
    "actions",
    "terminate_on_target",
    "d_max",
    "dynamics",
    "initial_set",
    "target",
    "unsafe",
    "state_bounds",
    "reward",
)
REQUIRED = ("dynamics", "initial_set", "target", "unsafe", "horizon", "actions")
HINTS = {
    "dynamics": '[dynamics] with type = "linear" (A, B, dt), type = "pendulum" or code = "f.py:C"',
    "initial_set": '[initial_set] with e.g. type = "box", low = [...], high = [...]',
    "target": '[target] with e.g. type = "ball", center = [...], radius = 0.5',
    "unsafe": '[unsafe] with e.g. type = "ball", center = [...], radius = 0.2',
    "horizon": "horizon = 100 (the largest tolerable reach time, in steps)",
    "actions": "actions = [-1.0, 0.0, 1.0] (one control value, or a list per action)",
}


def err(where: str, key: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {key}: {message}")


def rekey(where: str, prefix: str, exc: ConfigError) -> ConfigError:
    """``"field: message"`` -> ``"<where>: <prefix>.field: message"``."""
    text = " ".join(str(exc).split())
    return ConfigError(f"{where}: {prefix}.{text}" if prefix else f"{where}: {text}")


def as_table(value: Any, where: str, key: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise err(where, key, f"must be a table (got {type(value).__name__} {value!r})")
    return dict(value)


def _bad_number(value: Any, path: str) -> tuple[str, str] | None:
    """``(where, what)`` of the first entry of ``value`` that is not a number, else ``None``."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf":
            return None
        return path, f"an array of {value.dtype.name}"
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            bad = _bad_number(v, f"{path}[{i}]")
            if bad is not None:
                return bad
        return None
    if is_real(value):
        return None
    if isinstance(value, str):
        return path, f"the string {value!r}"
    if isinstance(value, (bool, np.bool_)):
        return path, f"the boolean {'true' if value else 'false'}"
    kind = "table" if isinstance(value, Mapping) else type(value).__name__
    return path, f"a {kind}"


def numbers(value: Any, where: str, key: str, array: bool = True) -> None:
    """Refuse a value that is not a number (``array``: a possibly nested list of numbers).

    Numbers are TOML integers and floats (Python and numpy ints and floats): a string such
    as ``"0.5"`` or a boolean is never read as one.

    Raises:
        ConfigError: ``"<where>: <key>: must be a number ..."`` (or ``an array of
            numbers``), naming the offending entry and the fix.
    """
    bad = _bad_number(value, key)
    if bad is None:
        return
    path, what = bad
    if what.startswith("the string"):
        fix = "write the number without quotes"
    elif what.startswith("the boolean"):
        fix = "write a number such as 1.0 or 0.0, not true or false"
    else:
        fix = "write a number such as 0.5"
    if path == key:
        noun = "an array of numbers" if array else "a number"
        raise err(where, key, f"must be {noun} (TOML integers or floats), not {what}; {fix}")
    raise err(
        where,
        key,
        f"must be an array of numbers (TOML integers or floats), but {path} is {what}; {fix}",
    )


def only(table: Mapping[str, Any], allowed: tuple[str, ...], where: str, key: str) -> None:
    for k in table:
        if k not in allowed:
            name = f"{key}.{k}" if key else str(k)
            raise err(where, name, f"unknown key; allowed: {', '.join(allowed)}")


def _parameters(factory: Callable[..., Any]) -> tuple[list[str], list[str], bool]:
    """``(all names, required names, takes **kwargs)`` of a callable's keyword parameters."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return [], [], True
    names, required, var = [], [], False
    for p in sig.parameters.values():
        if p.kind is p.VAR_KEYWORD:
            var = True
        elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
            names.append(p.name)
            if p.default is p.empty:
                required.append(p.name)
    return names, required, var


def check_kwargs(
    factory: Callable[..., Any], given: Mapping[str, Any], where: str, key: str, what: str
) -> None:
    names, required, var = _parameters(factory)
    for k in given:
        if k not in names and not var:
            raise err(
                where, f"{key}.{k}", f"unknown argument of {what}; allowed: {', '.join(names)}"
            )
    for k in required:
        if k not in given:
            raise err(where, f"{key}.{k}", f"missing (a required argument of {what})")


# ---------------------------------------------------------------------- dynamics
def _linear_dict(table: dict[str, Any], where: str) -> dict[str, Any]:
    only(table, ("type", "A", "B", "dt"), where, "dynamics")
    for k in ("A", "B", "dt"):
        if k not in table:
            raise err(where, f"dynamics.{k}", "missing (a linear system needs A, B and dt)")
    numbers(table["A"], where, "dynamics.A")
    numbers(table["B"], where, "dynamics.B")
    a = as_real_array(table["A"], f"{where}: dynamics.A")
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.size == 0:
        raise err(where, "dynamics.A", f"must be a square matrix (got shape {a.shape})")
    b = as_real_array(table["B"], f"{where}: dynamics.B")
    if b.ndim == 1:
        b = b[:, None]
    if b.ndim != 2 or b.shape[0] != a.shape[0] or b.shape[1] == 0:
        raise err(
            where, "dynamics.B", f"must have shape ({a.shape[0]}, m) to match A (got {b.shape})"
        )
    for name, arr in (("A", a), ("B", b)):
        if not np.all(np.isfinite(arr)):
            raise err(where, f"dynamics.{name}", "contains NaN or inf")
    numbers(table["dt"], where, "dynamics.dt", array=False)
    dt = finite_real(table["dt"], f"{where}: dynamics.dt")
    if dt <= 0:
        raise err(where, "dynamics.dt", f"must be > 0 seconds (got {dt})")
    return {"type": "linear", "A": a.tolist(), "B": b.tolist(), "dt": dt}


def _builtin_dict(kind: str, table: dict[str, Any], where: str) -> dict[str, Any]:
    if kind == "linear":
        return _linear_dict(table, where)
    factory = BUILTIN_DYNAMICS[kind]
    given = {k: v for k, v in table.items() if k != "type"}
    check_kwargs(factory, given, where, "dynamics", f"type = {kind!r}")
    out: dict[str, Any] = {"type": kind}
    names, _, _ = _parameters(factory)
    defaults = inspect.signature(factory).parameters
    for n in names:
        value = given.get(n, defaults[n].default)
        numbers(value, where, f"dynamics.{n}", array=False)
        out[n] = finite_real(value, f"{where}: dynamics.{n}")
    return out


def _code_dict(table: dict[str, Any], where: str) -> dict[str, Any]:
    only(table, ("code", "kwargs"), where, "dynamics")
    ref = _taskcode.parse_code_ref(table["code"], f"{where}: dynamics.code")
    kwargs = as_table(table.get("kwargs", {}), where, "dynamics.kwargs")
    try:
        check_json(kwargs, "dynamics.kwargs")
    except ConfigError as exc:
        raise rekey(where, "", exc) from None
    return {"code": ref.text, "kwargs": plain_json(kwargs)}


def dynamics_dict(value: Any, where: str) -> dict[str, Any]:
    table = as_table(value, where, "dynamics")
    if "code" in table and "type" in table:
        raise err(where, "dynamics", "give either type (a built-in model) or code, not both")
    if "code" in table:
        return _code_dict(table, where)
    kind = table.get("type")
    if kind is None:
        raise err(where, "dynamics.type", f"missing; {HINTS['dynamics']}")
    if not isinstance(kind, str) or kind not in BUILTIN_DYNAMICS:  # (a list is unhashable)
        raise err(
            where,
            "dynamics.type",
            f"unknown model {kind!r}; use one of {', '.join(sorted(BUILTIN_DYNAMICS))} or "
            'code = "file.py:Name" for your own',
        )
    return _builtin_dict(str(kind), table, where)


# ---------------------------------------------------------------------- sets
def numeric_args(
    factory: Callable[..., Any], given: Mapping[str, Any], where: str, key: str
) -> None:
    """The numeric arguments of one of the library's factories are numbers (:func:`numbers`).

    An argument is numeric unless its annotation names ``str`` or a ``Literal``; one
    annotated ``float`` or ``int`` is a scalar, any other an array. ``None`` is left to the
    factory; so are all arguments of a factory from user code (they may be anything).
    """
    if not str(getattr(factory, "__module__", "")).startswith("spt_dgpq."):
        return
    params = inspect.signature(factory).parameters
    for name, value in given.items():
        ann = str(params[name].annotation) if name in params else ""
        if value is None or "str" in ann or "Literal" in ann:
            continue
        scalar = ann.replace(" | None", "") in ("float", "int")
        numbers(value, where, f"{key}.{name}", array=not scalar)


def set_dict(value: Any, where: str, key: str, depth: int = 0) -> tuple[StateSet, dict[str, Any]]:
    """Validate one set table; ``depth`` counts the unions it is nested in.

    Raises:
        ConfigError: ``"<where>: <key>...: <what is wrong>"``; unions nested more than
            :data:`MAX_SET_DEPTH` levels deep are refused naming the top-level key.
    """
    table = as_table(value, where, key)
    kind = table.get("type")
    known = registered_set_types()
    if kind is None:
        raise err(where, f"{key}.type", f"missing; use one of {', '.join(known)}")
    if kind == "union":
        if depth >= MAX_SET_DEPTH:
            raise err(
                where,
                key.split(".")[0],
                f"unions nested more than {MAX_SET_DEPTH} levels deep; flatten them (one "
                "union can list all the members)",
            )
        only(table, ("type", "members"), where, key)
        members = table.get("members")
        if not isinstance(members, list) or not members:
            raise err(where, f"{key}.members", "must be a non-empty list of sets")
        built = [
            set_dict(m, where, f"{key}.members[{i}]", depth + 1)[0] for i, m in enumerate(members)
        ]
        spec = {"type": "union", "members": [m.to_dict() for m in built]}
    else:
        if kind not in known:
            raise err(
                where, f"{key}.type", f"unknown set type {kind!r}; use one of {', '.join(known)}"
            )
        fields = {k: v for k, v in table.items() if k != "type"}
        check_kwargs(_SET_TYPES[kind], fields, where, key, f"a {kind!r} set")
        numeric_args(_SET_TYPES[kind], fields, where, key)
        spec = {"type": kind, **fields}
    try:
        region = set_from_dict(spec)
    except ConfigError as exc:
        raise rekey(where, key, exc) from None
    return region, plain_json(region.to_dict())


# ---------------------------------------------------------------------- reward
def reward_dict(value: Any, where: str) -> dict[str, Any]:
    table = as_table(value, where, "reward")
    name = table.get("name", "spt")
    kwargs = {k: v for k, v in table.items() if k != "name"}
    try:
        probe = make_reward(name)
    except ConfigError as exc:
        raise rekey(where, "", exc) from None
    check_kwargs(type(probe), kwargs, where, "reward", f"the {name!r} reward")
    numeric_args(type(probe), kwargs, where, "reward")
    try:
        reward = make_reward(name, **kwargs)
    except ConfigError as exc:
        raise rekey(where, "reward", exc) from None
    out: dict[str, Any] = plain_json(reward.to_dict())
    return out


# ---------------------------------------------------------------------- the task
def scalars(data: Mapping[str, Any], where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("name", "description"):
        v = data.get(key)
        if v is not None and not isinstance(v, str):
            raise err(where, key, f"must be a string (got {v!r})")
        out[key] = v
    for key in ("state_names", "state_units"):  # checked with the task (the dimension known)
        v = data.get(key)
        if v is not None:
            out[key] = list(v) if isinstance(v, (list, tuple)) else v
    for key in ("safety_margin", "d_max"):
        if data.get(key) is not None:
            numbers(data[key], where, key, array=False)
    try:
        out["horizon"] = integer(data["horizon"], "horizon", 1, "the number of steps T")
        out["safety_margin"] = finite_real(data.get("safety_margin", 0.0), "safety_margin")
        d_max = data.get("d_max")
        out["d_max"] = None if d_max is None else finite_real(d_max, "d_max")
    except ConfigError as exc:
        raise rekey(where, "", exc) from None
    if out["safety_margin"] < 0:
        raise err(where, "safety_margin", f"must be >= 0 (got {out['safety_margin']})")
    if out["d_max"] is not None and out["d_max"] <= 0:
        raise err(where, "d_max", f"must be > 0 (got {out['d_max']})")
    term = data.get("terminate_on_target", True)
    if not isinstance(term, bool):
        raise err(where, "terminate_on_target", f"must be true or false (got {term!r})")
    out["terminate_on_target"] = term
    return out


def check_bounds(task: ReachAvoidTask, where: str) -> None:
    """A task file's ``state_bounds`` contain its initial set.

    Checked on 4096 points the initial set draws (a fixed generator) and, for a box, its two
    corners (exact for box bounds). A start outside the bounds would end its episode at once
    as ``"out_of_bounds"``; :class:`~spt_dgpq.tasks.ReachAvoidTask` itself allows it.

    Raises:
        ConfigError: ``"<where>: state_bounds: ..."`` naming a point outside.
    """
    bounds, initial = task.state_bounds, task.initial_set
    if bounds is None:
        return
    points = np.asarray(initial.sample(np.random.default_rng(0), 4096), dtype=np.float64)
    if isinstance(initial, Box):
        points = np.vstack([initial.low, initial.high, points])
    outside = ~np.asarray(bounds.contains(points), dtype=bool)
    if np.any(outside):
        point = points[int(np.argmax(outside))]
        x = [round(float(v), 6) for v in point]
        coord = ""
        if isinstance(bounds, Box):  # name the coordinate that leaves them
            off = (point < bounds.low) | (point > bounds.high)
            coord = f" in {task.coordinate_text(int(np.argmax(off)))}" if np.any(off) else ""
        raise err(
            where,
            "state_bounds",
            f"do not contain the initial set (its point {x} lies outside them{coord}, so "
            "episodes could start out of bounds); enlarge state_bounds or move the initial set "
            "inside",
        )


def check_time_step(
    dynamics: Dynamics, task: ReachAvoidTask, controls: Any, where: str, builtin: bool
) -> None:
    """``dt`` is sane: a finite episode length and (built-in dynamics) a step in range.

    The episode's length ``dt * T`` must be a finite number of seconds, and one step from the
    initial set must stay in the float32 range of the observations: it is tried from 64
    starts the task draws (a fixed generator) under every action. User code is not run here
    (the environment checks its steps).

    Raises:
        ConfigError: ``"<where>: dynamics.dt: ..."``.
    """
    dt, horizon = finite_real(dynamics.dt, f"{where}: dynamics.dt"), task.horizon
    if not (dt > 0 and math.isfinite(dt * horizon)):
        raise err(
            where,
            "dynamics.dt",
            f"dt = {dt} s times horizon = {horizon} steps is not a finite episode length; "
            "pass a finite dt > 0 such as 0.1",
        )
    if not builtin:
        return
    u = as_control(controls, int(dynamics.control_dim))
    starts = task.sample_initial(np.random.default_rng(0), 64)
    xs, us = np.repeat(starts, u.shape[0], axis=0), np.tile(u, (starts.shape[0], 1))
    with np.errstate(all="ignore"):
        nxt = np.asarray(dynamics.step_batch(xs, us), dtype=np.float64)
    bad = ~np.all(np.abs(nxt) <= _F32_MAX, axis=1)  # NaN included
    if np.any(bad):
        i = int(np.argmax(bad))
        k = int(np.argmax(~(np.abs(nxt[i]) <= _F32_MAX)))
        raise err(
            where,
            "dynamics.dt",
            f"one step of dt = {dt} s from the initial set leaves the float32 range of the "
            f"observations in {task.coordinate_text(k)} (from {xs[i].tolist()} under action "
            f"{us[i].tolist()} to {nxt[i].tolist()}); pass a smaller dt",
        )


def actions(value: Any, control_dim: int, where: str) -> list[Any]:
    """The canonical action list: numbers for one input, ``m``-element lists for ``m``.

    Raises:
        ConfigError: Not numbers, or a flat list for a plant with several inputs (which
            would silently be one action), or another shape error of
            :func:`~spt_dgpq.envs.dynamics.as_control`.
    """
    numbers(value, where, "actions")
    try:
        raw = as_real_array(value, "actions")
        if raw.ndim == 1 and control_dim > 1:
            example = [[1.0] + [0.0] * (control_dim - 1), [-1.0] + [0.0] * (control_dim - 1)]
            raise ConfigError(
                f"actions: the plant has {control_dim} inputs, so actions must be a list of "
                f"{control_dim}-element lists, one per action (got a flat list of {raw.size} "
                f"numbers); write e.g. actions = {example}"
            )
        arr = as_control(raw, control_dim)
    except ConfigError as exc:
        raise rekey(where, "", exc) from None
    out: list[Any] = arr[:, 0].tolist() if control_dim == 1 else arr.tolist()
    return out


# ---------------------------------------------------------------------- the file
def _skip_string(text: str, i: int) -> int:
    """The index just past the TOML string starting at ``text[i]`` (a quote)."""
    for quote in ('"""', "'''"):
        if text.startswith(quote, i):
            end = text.find(quote, i + 3)
            return len(text) if end < 0 else end + 3
    quote, i = text[i], i + 1
    while i < len(text) and text[i] not in (quote, "\n"):
        i += 2 if quote == '"' and text[i] == "\\" else 1
    return i + 1


def deepest_key(text: str) -> tuple[str | None, int]:
    """``(key, depth)``: the key whose value nests ``[ ]`` and ``{ }`` deepest in TOML text.

    A rough scan (strings and comments skipped), for naming the key of a file too deeply
    nested for the TOML reader; the key is ``table.key`` below a ``[table]`` header.
    """
    table, key, depth, i, line_start = "", None, 0, 0, True
    best: tuple[str | None, int] = (None, 0)
    while i < len(text):
        c = text[i]
        if c in "\"'":
            i = _skip_string(text, i)
            continue
        if c == "#":
            i = text.find("\n", i)
            i = len(text) if i < 0 else i
            continue
        if depth == 0 and line_start and c == "[":
            end = text.find("\n", i)
            table = text[i : len(text) if end < 0 else end].split("#")[0].strip("[] \t\r")
            i = len(text) if end < 0 else end
            continue
        if depth == 0 and c == "=":
            start = text.rfind("\n", 0, i) + 1
            name = text[start:i].strip()
            key = f"{table}.{name}" if table else name
        elif c in "[{":
            depth += 1
            if depth > best[1]:
                best = (key, depth)
        elif c in "]}":
            depth = max(depth - 1, 0)
        line_start = c == "\n" or (line_start and c in " \t")
        i += 1
    return best


def read_file(path: Path, where: str) -> tuple[dict[str, Any], bytes]:
    """The TOML table of the task file ``path`` and its bytes (at most :data:`MAX_TASK_BYTES`).

    Raises:
        ConfigError: ``"<where>: ..."``: no such file, unreadable, over the size limit, not
            UTF-8, invalid TOML, or nested too deeply to parse (naming the key).
    """
    try:
        if not path.is_file():
            raise ConfigError(f"{where}: no such task file; pass a .toml file (see docs/tasks.md)")
        with path.open("rb") as fh:
            raw_bytes = fh.read(MAX_TASK_BYTES + 1)
        if len(raw_bytes) > MAX_TASK_BYTES:
            raise ConfigError(
                f"{where}: {path.stat().st_size} bytes, more than the limit of {MAX_TASK_BYTES} "
                "bytes (4 MiB) for a task file; a task file describes one task (keep large "
                'data in the dynamics\' code, code = "file.py:Name")'
            )
        text = raw_bytes.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read the task file ({exc})") from None
    try:
        return tomllib.loads(text), raw_bytes
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML ({' '.join(str(exc).split())})") from None
    except RecursionError:
        pass  # raised below, outside the handler (the stack is unwound)
    key, depth = deepest_key(text)
    raise ConfigError(
        f"{where}: {key or 'a value'}: nested {depth} levels of [ ] and {{ }} deep, too deep to "
        f"read; flatten it (a union nests at most {MAX_SET_DEPTH} levels: one union can list "
        "all the members)"
    )
