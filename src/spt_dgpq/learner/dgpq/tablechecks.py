"""Argument and saved-state checks of the Lipschitz tables (:mod:`~spt_dgpq.learner.dgpq.qtable`).

Each check raises a :class:`~spt_dgpq._errors.ConfigError` (a
:class:`~spt_dgpq._errors.SaveFileError` for a saved state) that names the offending field.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._checks import FloatArray
from spt_dgpq._errors import ConfigError, SaveFileError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "action_index",
    "check_format",
    "saved_points",
    "scale_vector",
    "state_batch",
    "state_item",
    "state_vector",
]

FORMAT = "spt_dgpq.LipschitzQTable"
"""The ``format`` entry of :meth:`LipschitzQTable.state_dict`."""
FORMAT_VERSION = 1
"""The ``version`` entry of :meth:`LipschitzQTable.state_dict` (the newest one read)."""


def scale_vector(scale: ArrayLike | None, dim: int) -> FloatArray:
    """Validate the per-dimension distance weights, shape ``(dim,)``, all positive and finite."""
    if scale is None:
        return np.ones(dim, dtype=np.float64)
    try:
        arr = np.array(scale, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(
            f"scale: must be a real vector of shape ({dim},) (got {scale!r}); pass None or "
            "positive weights"
        ) from None
    if arr.shape != (dim,):
        raise ConfigError(
            f"scale: must have shape ({dim},) (got {arr.shape}); pass one weight per dimension"
        )
    if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
        raise ConfigError(
            f"scale: every weight must be finite and > 0 (got {arr.tolist()}); pass positive "
            "weights"
        )
    return arr


def state_vector(s: ArrayLike, dim: int, field: str) -> FloatArray:
    """Validate one state: a finite float64 vector of shape ``(dim,)`` (unscaled)."""
    try:
        x = np.asarray(s, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{field}: must be a real vector of shape ({dim},) (got {s!r})") from None
    if x.shape != (dim,):
        raise ConfigError(
            f"{field}: must have shape ({dim},) (got {x.shape}); pass one state "
            "vector of the table's dimension"
        )
    if not np.isfinite(x).all():
        raise ConfigError(f"{field}: must be finite (got {x.tolist()}); remove NaN/inf")
    return x


def state_batch(states: ArrayLike, dim: int) -> FloatArray:
    """Validate a batch of states: a finite float64 array of shape ``(n, dim)`` (unscaled)."""
    try:
        x = np.asarray(states, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"S: must be a real array of shape (n, {dim}) (got {states!r})") from None
    if x.ndim != 2 or x.shape[1] != dim:
        raise ConfigError(f"S: must have shape (n, {dim}) (got {x.shape}); pass a batch of states")
    if not np.isfinite(x).all():
        raise ConfigError("S: must be finite; remove NaN/inf states")
    return x


def action_index(a: object, n_actions: int) -> int:
    """Validate an action index in ``[0, n_actions)`` (an integer, not a bool)."""
    if isinstance(a, bool):
        raise ConfigError(f"a: must be an integer action index (got {a!r})")
    try:
        idx = operator.index(a)  # type: ignore[arg-type]
    except TypeError:
        raise ConfigError(f"a: must be an integer action index (got {a!r})") from None
    if not 0 <= idx < n_actions:
        raise ConfigError(
            f"a: must be in [0, {n_actions - 1}] (got {idx}); pass a valid action index"
        )
    return int(idx)


def state_item(state: Mapping[str, object], key: str) -> object:
    """``state[key]``, 0-d arrays unwrapped to scalars; a SaveFileError if it is missing."""
    if key not in state:
        raise SaveFileError(
            f"state[{key!r}]: missing; pass a dict produced by LipschitzQTable.state_dict()"
        )
    value = state[key]
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    return value


def check_format(get: Callable[[str], object]) -> None:
    """Refuse a saved state of another format or of a newer version."""
    fmt = get("format")
    if fmt != FORMAT:
        raise SaveFileError(f"state['format']: expected {FORMAT!r} (got {fmt!r})")
    version = get("version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise SaveFileError(
            f"state['version']: unsupported {version!r} (this code reads <= "
            f"{FORMAT_VERSION}); upgrade spt_dgpq"
        )


def saved_points(
    get: Callable[[str], object], n_act: int, dim: int
) -> tuple[FloatArray, FloatArray, NDArray[Any]]:
    """The saved ``points`` ``(k, d)``, ``mu`` ``(k,)`` and ``actions`` ``(k,)``, validated."""
    points = np.asarray(get("points"), dtype=np.float64)
    mu = np.asarray(get("mu"), dtype=np.float64)
    actions = np.asarray(get("actions"))
    k = mu.shape[0] if mu.ndim == 1 else -1
    if (
        mu.ndim != 1
        or points.shape != (k, dim)
        or actions.shape != (k,)
        or not np.issubdtype(actions.dtype, np.integer)
    ):
        raise SaveFileError(
            f"state['points'/'mu'/'actions']: inconsistent shapes {points.shape}, "
            f"{mu.shape}, {actions.shape} (expected (k, {dim}), (k,), (k,) int)"
        )
    if k and (actions.min() < 0 or actions.max() >= n_act):
        raise SaveFileError(f"state['actions']: values must lie in [0, {n_act - 1}]")
    if not (np.isfinite(points).all() and np.isfinite(mu).all()):
        raise SaveFileError("state['points'/'mu']: must be finite")
    return points, mu, actions
