"""Values of a sweep spec: the checks of its fields, its seeds and its random draws.

Every check raises a :class:`~spt_dgpq.ConfigError` ``"<path>: <what is wrong>"`` naming the
field; :func:`draw_samples` makes the draws of the spec's ``random`` section.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from spt_dgpq._checks import integer, is_real
from spt_dgpq._errors import ConfigError

__all__ = [
    "MAX_RUNS",
    "PARTS",
    "Sample",
    "Settings",
    "as_table",
    "dedupe",
    "draw_samples",
    "fail",
    "int_value",
    "nonempty_list",
    "only_keys",
    "parse_seeds",
]

#: Upper bound on the number of runs of one spec (guards against an accidental explosion).
MAX_RUNS = 10_000

#: The sections' setting tables.
PARTS = ("learner", "env_kwargs")
_DIST_KEYS = ("low", "high", "log", "integer", "choice")

#: part ("learner" / "env_kwargs") -> where ("grid" / "fixed" / "random") -> key -> value
Settings = dict[str, dict[str, dict[str, Any]]]
#: One random draw: part -> key -> value.
Sample = dict[str, dict[str, Any]]


def fail(path: str, message: str) -> ConfigError:
    """The error ``"<path>: <message>"`` (to raise)."""
    return ConfigError(f"{path}: {message}")


def as_table(value: Any, path: str) -> dict[str, Any]:
    """``value`` as a dict, checked to be a table with string keys."""
    if not isinstance(value, Mapping):
        raise fail(path, f"must be a table (got {type(value).__name__})")
    for k in value:
        if not isinstance(k, str):
            raise fail(path, f"keys must be strings (got {k!r})")
    return dict(value)


def only_keys(table: Mapping[str, Any], allowed: Sequence[str], path: str) -> None:
    """Refuse keys of ``table`` outside ``allowed``."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise fail(path, f"unknown keys {unknown}; allowed: {', '.join(allowed)}")


def int_value(value: Any, path: str, lo: int) -> int:
    """An integer ``>= lo`` (``"<path>: must be an integer"`` / ``"must be >= lo"``)."""
    out = integer(value, path)
    if out < lo:
        raise fail(path, f"must be >= {lo} (got {value})")
    return out


def _dist_int(value: Any, path: str) -> int:
    try:
        return integer(value, path)
    except ConfigError:
        raise fail(path, f"must be an integer with integer = true (got {value!r})") from None


def _number(value: Any, path: str) -> float:
    if not is_real(value):
        raise fail(path, f"must be a number (got {value!r})")
    if not math.isfinite(value):
        raise fail(path, f"must be finite (got {value})")
    return float(value)


def nonempty_list(value: Any, path: str) -> list[Any]:
    """``value`` as a list, checked to be a non-empty list or tuple."""
    if not isinstance(value, (list, tuple)):
        raise fail(path, f"must be a list of values (got {type(value).__name__})")
    if not value:
        raise fail(path, "must not be empty")
    return list(value)


def dedupe(values: list[Any], path: str) -> list[Any]:
    """``values``, checked to list no value twice."""
    seen: set[str] = set()
    for v in values:
        key = json.dumps(v, sort_keys=True, default=repr)
        if key in seen:
            raise fail(path, f"lists {v!r} twice")
        seen.add(key)
    return values


def parse_seeds(value: Any) -> tuple[int, ...]:
    """The ``seeds`` entry: a count ``n`` (seeds ``0 .. n-1``) or a list of distinct seeds."""
    if isinstance(value, int) and not isinstance(value, bool):
        n = int_value(value, "seeds", 1)
        if n > MAX_RUNS:
            raise fail("seeds", f"at most {MAX_RUNS} (got {n})")
        return tuple(range(n))
    if not isinstance(value, (list, tuple)):
        raise fail("seeds", f"must be a count or a list of integers (got {value!r})")
    if not value:
        raise fail("seeds", "must not be empty")
    seeds = [int_value(v, f"seeds[{i}]", 0) for i, v in enumerate(value)]
    dedupe(list(seeds), "seeds")
    return tuple(seeds)


class _Dist:
    """A random-search distribution: uniform (optionally log or integer) or a choice."""

    def __init__(self, spec: Any, path: str) -> None:
        table = as_table(spec, path)
        only_keys(table, _DIST_KEYS, path)
        self.path = path
        self.choice: list[Any] | None = None
        self.log = self.integer = False
        self.low = self.high = 0.0
        if "choice" in table:
            extra = sorted(set(table) - {"choice"})
            if extra:
                raise fail(path, f"'choice' cannot be combined with {extra}")
            self.choice = nonempty_list(table["choice"], f"{path}.choice")
            return
        self._uniform(table, path)

    def _uniform(self, table: dict[str, Any], path: str) -> None:
        if "low" not in table or "high" not in table:
            raise fail(path, "needs low and high (or choice = [...])")
        for flag in ("log", "integer"):
            if not isinstance(table.get(flag, False), bool):
                raise fail(f"{path}.{flag}", f"must be true or false (got {table[flag]!r})")
        self.log = bool(table.get("log", False))
        self.integer = bool(table.get("integer", False))
        if self.integer:
            self.low = float(_dist_int(table["low"], f"{path}.low"))
            self.high = float(_dist_int(table["high"], f"{path}.high"))
        else:
            self.low = _number(table["low"], f"{path}.low")
            self.high = _number(table["high"], f"{path}.high")
        if self.low > self.high:
            raise fail(path, f"low must be <= high (got {self.low} > {self.high})")
        if self.log and self.low <= 0:
            raise fail(f"{path}.low", f"must be > 0 with log = true (got {self.low})")
        if self.log and self.integer:
            raise fail(path, "log and integer cannot both be true")

    def draw(self, rng: np.random.Generator) -> Any:
        if self.choice is not None:
            return self.choice[int(rng.integers(len(self.choice)))]
        if self.integer:
            return int(rng.integers(int(self.low), int(self.high) + 1))
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return float(rng.uniform(self.low, self.high))


def draw_samples(rand: Mapping[str, Any], settings: Settings) -> list[Sample]:
    """The random draws (one empty draw without a ``random`` section)."""
    has_random = any(settings[p]["random"] for p in settings)
    if "samples" not in rand and not has_random:
        if "seed" in rand:
            raise fail("random.seed", "given without random.learner / random.env_kwargs")
        return [{"learner": {}, "env_kwargs": {}}]
    n = int_value(rand.get("samples", 1), "random.samples", 1)
    if n > MAX_RUNS:
        raise fail("random.samples", f"at most {MAX_RUNS} (got {n})")
    rseed = int_value(rand.get("seed", 0), "random.seed", 0)
    if not has_random:
        raise fail("random", "samples given but no random.learner / random.env_kwargs")
    dists = {
        (part, k): _Dist(v, f"random.{part}.{k}")
        for part in PARTS
        for k, v in sorted(settings[part]["random"].items())
    }
    rng = np.random.default_rng(rseed)
    samples = []
    for _ in range(n):
        s: Sample = {"learner": {}, "env_kwargs": {}}
        for (part, k), dist in dists.items():
            s[part][k] = dist.draw(rng)
        samples.append(s)
    return samples
