"""The task-file schema: validation of each section into canonical plain data.

Used by :mod:`spt_dgpq.envs.taskfile`. Every check raises a one-line
:class:`~spt_dgpq.ConfigError` ``"<file>: <key>: <what is wrong>"``; every section comes back
in its canonical form (defaults filled in, numbers as floats, matrices as nested lists), so
that two files describing the same task give equal dicts.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._checks import as_real_array, check_json, finite_real, integer, plain_json
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs import _taskcode
from spt_dgpq.envs.dynamics import Dynamics, LinearSystem, PendulumDynamics, as_control
from spt_dgpq.rewards import make_reward
from spt_dgpq.sets import _REGISTRY as _SET_TYPES  # the set-type registry (factories by name)
from spt_dgpq.sets import StateSet, registered_set_types, set_from_dict

__all__ = [
    "BUILTIN_DYNAMICS",
    "HINTS",
    "REQUIRED",
    "TOP_KEYS",
    "actions",
    "as_table",
    "check_kwargs",
    "dynamics_dict",
    "err",
    "only",
    "rekey",
    "reward_dict",
    "scalars",
    "set_dict",
]


FloatArray = NDArray[np.float64]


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
def set_dict(value: Any, where: str, key: str) -> tuple[StateSet, dict[str, Any]]:
    table = as_table(value, where, key)
    kind = table.get("type")
    known = registered_set_types()
    if kind is None:
        raise err(where, f"{key}.type", f"missing; use one of {', '.join(known)}")
    if kind == "union":
        only(table, ("type", "members"), where, key)
        members = table.get("members")
        if not isinstance(members, list) or not members:
            raise err(where, f"{key}.members", "must be a non-empty list of sets")
        built = [set_dict(m, where, f"{key}.members[{i}]")[0] for i, m in enumerate(members)]
        spec = {"type": "union", "members": [m.to_dict() for m in built]}
    else:
        if kind not in known:
            raise err(
                where, f"{key}.type", f"unknown set type {kind!r}; use one of {', '.join(known)}"
            )
        fields = {k: v for k, v in table.items() if k != "type"}
        check_kwargs(_SET_TYPES[kind], fields, where, key, f"a {kind!r} set")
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


def actions(value: Any, control_dim: int, where: str) -> list[Any]:
    try:
        arr = as_control(as_real_array(value, "actions"), control_dim)
    except ConfigError as exc:
        raise rekey(where, "", exc) from None
    out: list[Any] = arr[:, 0].tolist() if control_dim == 1 else arr.tolist()
    return out
