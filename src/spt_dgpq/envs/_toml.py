"""A small TOML writer for plain data (the task-file schema): no new dependency.

Writes a mapping of strings, booleans, integers, finite floats, lists and nested mappings.
Top-level scalars come first, then one ``[table]`` per top-level mapping; a mapping inside a
table becomes a ``[table.sub]`` section when it holds only scalars and lists, otherwise an
inline table. ``None`` values are left out (TOML has no null; the reader's default applies).
Floats are written with :func:`repr`, the shortest text that reads back to the same bits, so
``tomllib.loads(dumps(d)) == d`` for every such ``d`` (integers stay integers).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from spt_dgpq._errors import ConfigError

__all__ = ["dumps"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(key: str) -> str:
    if not isinstance(key, str):
        raise ConfigError(f"toml: keys must be strings (got {key!r})")
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _value(value: Any, where: str) -> str:
    """One TOML value (inline form)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be finite to be written (got {value})")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # JSON string escapes are valid TOML basic-string escapes
    if isinstance(value, Mapping):
        items = [
            f"{_key(k)} = {_value(v, f'{where}.{k}')}" for k, v in value.items() if v is not None
        ]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    if isinstance(value, Sequence):
        if any(v is None for v in value):
            raise ConfigError(f"{where}: a list cannot hold null values")
        return "[" + ", ".join(_value(v, f"{where}[{i}]") for i, v in enumerate(value)) + "]"
    raise ConfigError(f"{where}: cannot write a {type(value).__name__} to TOML")


def _is_flat(table: Mapping[str, Any]) -> bool:
    return not any(isinstance(v, Mapping) for v in table.values())


def _table(name: str, table: Mapping[str, Any], lines: list[str]) -> None:
    lines.append("")
    lines.append(f"[{name}]")
    subs = []
    for k, v in table.items():
        if v is None:
            continue
        if isinstance(v, Mapping) and v and _is_flat(v):
            subs.append((k, v))
            continue
        lines.append(f"{_key(k)} = {_value(v, f'{name}.{k}')}")
    for k, v in subs:
        _table(f"{name}.{_key(k)}", v, lines)


def dumps(data: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """``data`` as TOML text.

    Args:
        data: The mapping (see the module docstring for the value types).
        header: Comment lines written first (without the ``#``).

    Returns:
        The text, ending in a newline.

    Raises:
        ConfigError: A value TOML cannot hold (NaN/inf, ``None`` in a list, another type).
    """
    lines = [f"# {h}".rstrip() for h in header]
    tables = []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, Mapping):
            tables.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v, k)}")
    for k, v in tables:
        _table(_key(k), v, lines)
    return "\n".join(lines).lstrip("\n") + "\n"
