"""Shared input validators and array aliases.

Part of the base layer: imports nothing of the package except :mod:`spt_dgpq._errors`.
Every validator raises :class:`~spt_dgpq.ConfigError` with a one-line message that starts
with the offending field's name (``"gamma: must lie in (0, 1) (got 1.5)"``), optionally
followed by a hint on how to fix it. Booleans are never accepted as numbers.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from numbers import Real
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import NDArray

from spt_dgpq._errors import ConfigError

__all__ = [
    "BoolArray",
    "FloatArray",
    "IntArray",
    "as_real_array",
    "check_json",
    "finite_real",
    "finite_vector",
    "integer",
    "is_real",
    "optional_integer",
    "plain_json",
    "positive_real",
]

#: float64 array of any shape.
FloatArray: TypeAlias = NDArray[np.float64]
#: int64 array of any shape.
IntArray: TypeAlias = NDArray[np.int64]
#: bool array of any shape.
BoolArray: TypeAlias = NDArray[np.bool_]


def _hint(hint: str | None) -> str:
    return f"; {hint}" if hint else ""


def is_real(value: object) -> bool:
    """Whether ``value`` is a real scalar (Python or numpy), excluding booleans."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (Real, np.floating))


def finite_real(value: object, field: str, hint: str | None = None) -> float:
    """A finite real scalar as ``float``.

    Args:
        value: The value to check; ``bool``, ``str``, ``bytes`` and complex are rejected.
        field: Name used at the start of the error message.
        hint: Optional fix appended to the message.

    Returns:
        ``float(value)``.

    Raises:
        ConfigError: Not a real number, or NaN/inf.
    """
    if isinstance(value, (bool, np.bool_, str, bytes, complex, np.complexfloating)):
        raise ConfigError(f"{field}: must be a finite real number (got {value!r}){_hint(hint)}")
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(
            f"{field}: must be a finite real number (got {value!r}){_hint(hint)}"
        ) from None
    if not math.isfinite(out):
        raise ConfigError(f"{field}: must be finite (got {out}){_hint(hint or 'pass a number')}")
    return out


def positive_real(value: object, field: str, hint: str | None = None) -> float:
    """A finite real scalar ``> 0``.

    Raises:
        ConfigError: As :func:`finite_real`, or ``value <= 0``.
    """
    out = finite_real(value, field, hint)
    if out <= 0.0:
        raise ConfigError(f"{field}: must be > 0 (got {out}){_hint(hint)}")
    return out


def integer(value: object, field: str, minimum: int | None = None, hint: str | None = None) -> int:
    """An integer (Python or numpy, not ``bool``), optionally ``>= minimum``.

    Raises:
        ConfigError: Not an integer, or below ``minimum``.
    """
    bound = "" if minimum is None else f" >= {minimum}"
    if isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{field}: must be an integer{bound} (got {value!r}){_hint(hint)}")
    try:
        out = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ConfigError(
            f"{field}: must be an integer{bound} (got {value!r}){_hint(hint)}"
        ) from None
    if minimum is not None and out < minimum:
        raise ConfigError(f"{field}: must be an integer{bound} (got {out}){_hint(hint)}")
    return int(out)


def optional_integer(
    value: object, field: str, minimum: int | None = None, hint: str | None = None
) -> int | None:
    """``None``, or :func:`integer`."""
    return None if value is None else integer(value, field, minimum, hint)


def as_real_array(value: Any, field: str) -> FloatArray:
    """``np.asarray(value, float64)`` that rejects non-numeric, ragged and complex input.

    Text (``"0.5"``) and booleans are refused, never converted.

    Args:
        value: Array-like input.
        field: Name used in the error message.

    Returns:
        A float64 array (not copied when ``value`` already is one).

    Raises:
        ConfigError: Naming ``field``.
    """
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raw = None
    if raw is not None and raw.dtype.kind in "USb":  # text and booleans are never converted
        what = "booleans" if raw.dtype.kind == "b" else "text"
        raise ConfigError(f"{field}: must be numbers, not {what} (got {value!r})")
    try:
        if raw is None:
            raise ValueError(field)
        if raw.dtype.kind == "c":
            raise ConfigError(f"{field}: must be real-valued (got a complex array)")
        arr = np.asarray(raw, dtype=np.float64)
    except ConfigError:
        raise
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(
            f"{field}: must be an array of numbers (got {type(value).__name__})"
        ) from None
    return arr


def finite_vector(value: Any, field: str, dim: int | None = None) -> FloatArray:
    """A non-empty finite 1-D float64 vector, optionally of length ``dim``.

    Raises:
        ConfigError: Not numeric, wrong shape, or NaN/inf (naming ``field``).
    """
    arr = as_real_array(value, field)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(
            f"{field}: must be a non-empty 1-D vector (got shape {arr.shape}); pass e.g. [0.0, 0.0]"
        )
    if dim is not None and arr.shape != (dim,):
        raise ConfigError(f"{field}: must have {dim} components (got {arr.size})")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{field}: contains NaN or inf ({arr.tolist()}); pass finite numbers")
    return arr


def check_json(value: Any, field: str) -> None:
    """Reject values that are not plain JSON (or are NaN/inf), naming the path.

    Args:
        value: ``None``, ``bool``, ``str``, ``int``, finite ``float``, lists/tuples and
            string-keyed mappings of those.
        field: Path of ``value`` used in the message (``"learner.gamma"``).

    Raises:
        ConfigError: The first offending element, with its path.
    """
    if value is None or isinstance(value, (bool, str, int)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{field}: must be finite (got {value})")
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            check_json(v, f"{field}[{i}]")
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ConfigError(f"{field}: keys must be strings (got {k!r})")
            check_json(v, f"{field}.{k}")
        return
    raise ConfigError(
        f"{field}: must be a number, string, boolean, list or table (got {type(value).__name__})"
    )


def plain_json(value: Any) -> Any:
    """Tuples to lists and mappings to dicts, recursively (the canonical JSON form)."""
    if isinstance(value, Mapping):
        return {str(k): plain_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_json(v) for v in value]
    return value
