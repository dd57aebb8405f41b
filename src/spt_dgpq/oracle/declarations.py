"""Reading, validating and spot-checking a system's optional step-bound declarations.

The declarations are described in :class:`~spt_dgpq.envs.Dynamics`; every malformed or
violated one raises a one-line :class:`~spt_dgpq.ConfigError` that starts with its name
(``max_step``, ``max_step_norms[i]`` or ``step_box``). The spot checks step a few dozen
sample states around the initial set with every action and compare with the declaration:
they catch wrong formulas, not every corner case.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, as_real_array, finite_real, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.dynamics import Dynamics, call_user, is_user_dynamics, user_step_batch
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "Group",
    "check_max_step",
    "check_max_step_norms",
    "check_step_box",
    "max_step_norms_of",
    "max_step_of",
    "probe_states",
]

#: One ``max_step_norms`` entry: the coordinates and the bound on the norm of their change.
Group = tuple[tuple[int, ...], float]

_PROBES = 32  # sample states of the spot check
_TOL = 1e-12  # relative slack of the spot check (the rounding of step itself)


def max_step_of(dyn: Dynamics) -> FloatArray | None:
    """The validated ``max_step`` declaration of ``dyn``, or ``None`` without one.

    Raises:
        ConfigError: Not ``(d,)`` numbers, NaN, or negative (naming ``max_step``).
    """
    raw = getattr(dyn, "max_step", None)
    if raw is None:
        return None
    d = dyn.state_dim
    arr = as_real_array(raw, "max_step")
    if arr.shape != (d,):
        raise ConfigError(
            f"max_step: must have shape ({d},), one bound per state coordinate "
            f"(got shape {arr.shape})"
        )
    if np.any(np.isnan(arr)):
        raise ConfigError(f"max_step: contains NaN ({arr.tolist()}); use inf for 'no bound'")
    if np.any(arr < 0):
        raise ConfigError(f"max_step: must be >= 0 in every coordinate (got {arr.tolist()})")
    out: FloatArray = arr.copy()
    return out


def _group(entry: Any, d: int, field: str) -> Group:
    if not isinstance(entry, Sequence) or isinstance(entry, str) or len(entry) != 2:
        raise ConfigError(f"{field}: must be a pair (coordinates, bound), e.g. ((0, 1), 0.1)")
    coords, bound = entry
    if not isinstance(coords, Sequence) or isinstance(coords, str) or len(coords) == 0:
        raise ConfigError(f"{field}: coordinates must be a non-empty sequence of indices")
    idx = tuple(integer(c, f"{field}: coordinate", 0) for c in coords)
    if max(idx) >= d or len(set(idx)) != len(idx):
        raise ConfigError(
            f"{field}: coordinates must be distinct indices in [0, {d}) (got {list(idx)})"
        )
    value = finite_real(bound, f"{field}: bound")
    if value < 0:
        raise ConfigError(f"{field}: bound must be >= 0 (got {value})")
    return idx, value


def max_step_norms_of(dyn: Dynamics) -> list[Group]:
    """The validated ``max_step_norms`` declaration (``[]`` without one).

    Raises:
        ConfigError: A malformed entry (naming ``max_step_norms[i]``).
    """
    raw = getattr(dyn, "max_step_norms", None)
    if raw is None:
        return []
    if not isinstance(raw, Sequence) or isinstance(raw, str):
        raise ConfigError(
            "max_step_norms: must be a sequence of (coordinates, bound) pairs, e.g. [((0, 1), 0.1)]"
        )
    return [_group(e, dyn.state_dim, f"max_step_norms[{i}]") for i, e in enumerate(raw)]


def probe_states(task: ReachAvoidTask, d: int) -> FloatArray:
    """Deterministic sample states around the initial set (for the spot checks)."""
    lo, hi = task.initial_set.bounding_box()
    lo = np.where(np.isfinite(lo), lo, -1.0)
    hi = np.where(np.isfinite(hi), hi, 1.0)
    rng = np.random.default_rng(20261215)
    span = np.maximum(hi - lo, 1e-3)
    out: FloatArray = lo - 0.5 * span + rng.random((_PROBES, d)) * 2.0 * span
    return out


def _steps(dyn: Dynamics, xs: FloatArray, us: FloatArray) -> FloatArray:
    """``step_batch(xs, us)`` (``us``: one control ``(m,)`` for all rows, or ``(n, m)``).

    User code gets copies (the spot checks compare with ``xs`` afterwards), and its errors
    and non-finite output are one-line ConfigErrors.
    """
    if us.ndim == 1:
        us = np.tile(us, (xs.shape[0], 1))
    if is_user_dynamics(dyn):
        return user_step_batch(dyn, xs, us)
    out: FloatArray = np.asarray(dyn.step_batch(xs, us), dtype=np.float64)
    return out


def check_max_step(dyn: Dynamics, ctrl: FloatArray, delta: FloatArray, xs: FloatArray) -> None:
    """Spot-check ``|step(x, u) - x| <= max_step`` on the sample states ``xs``.

    Raises:
        ConfigError: A violation, with the state and the control.
    """
    for u in ctrl:
        ys = _steps(dyn, xs, u)
        bad = (np.abs(ys - xs) > delta * (1.0 + _TOL) + _TOL * np.abs(xs)) & np.isfinite(ys)
        if np.any(bad):
            r = int(np.flatnonzero(np.any(bad, axis=1))[0])
            raise ConfigError(
                f"max_step: |step(x, u) - x| = {np.abs(ys[r] - xs[r]).tolist()} exceeds "
                f"{delta.tolist()} at x = {xs[r].tolist()}, u = {u.tolist()}"
            )


def check_max_step_norms(
    dyn: Dynamics, ctrl: FloatArray, groups: list[Group], xs: FloatArray
) -> None:
    """Spot-check every ``max_step_norms`` entry on the sample states ``xs``.

    Raises:
        ConfigError: A violation, naming the entry, the state and the control.
    """
    for u in ctrl:
        ys = _steps(dyn, xs, u)
        for i, (idx, bound) in enumerate(groups):
            diff = (ys - xs)[:, list(idx)]
            norm = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            bad = (norm > bound * (1.0 + _TOL) + _TOL * np.abs(xs[:, list(idx)]).sum(axis=1)) & (
                np.isfinite(norm)
            )
            if np.any(bad):
                r = int(np.flatnonzero(bad)[0])
                raise ConfigError(
                    f"max_step_norms[{i}]: the change of coordinates {list(idx)} has norm "
                    f"{norm[r]} > {bound} at x = {xs[r].tolist()}, u = {u.tolist()}"
                )


def _call_step_box(
    dyn: Any, lo: FloatArray, hi: FloatArray, us: FloatArray
) -> tuple[FloatArray, FloatArray]:
    n, d = lo.shape
    out = call_user(dyn, "step_box", f"on a batch of {n} boxes", lo.copy(), hi.copy(), us.copy())
    try:
        b_lo, b_hi = (np.asarray(v, dtype=np.float64) for v in out)
    except (TypeError, ValueError):
        raise ConfigError(
            "step_box: must return two (n, d) arrays (low2, high2) for (n, d) boxes"
        ) from None
    if b_lo.shape != (n, d) or b_hi.shape != (n, d):
        raise ConfigError(
            f"step_box: must return two arrays of shape ({n}, {d}) for {n} boxes "
            f"(got {b_lo.shape} and {b_hi.shape})"
        )
    if np.any(np.isnan(b_lo)) or np.any(np.isnan(b_hi)) or np.any(b_lo > b_hi):
        raise ConfigError("step_box: returned NaN or low2 > high2; return a valid box")
    return b_lo, b_hi


def check_step_box(dyn: Any, ctrl: FloatArray, xs: FloatArray) -> None:
    """Spot-check that ``step_box`` returns boxes enclosing ``step`` (corners, inner points).

    Raises:
        ConfigError: Not a method, malformed output, or a violation (with the state).
    """
    if not callable(getattr(dyn, "step_box", None)):
        raise ConfigError("step_box: must be a method step_box(low, high, u) -> (low2, high2)")
    n, d = xs.shape
    rng = np.random.default_rng(7)
    half = np.abs(rng.standard_normal((n, d))) * 0.05 * (1.0 + np.abs(xs))
    half[: n // 2] = 0.0  # point boxes and small boxes
    lo, hi = xs - half, xs + half
    inner = lo + rng.random((n, d)) * (hi - lo)
    for u in ctrl:
        us = np.tile(u, (n, 1))
        b_lo, b_hi = _call_step_box(dyn, lo, hi, us)
        for probe in (lo, hi, inner):
            ys = _steps(dyn, probe, us)
            out_of = (ys < b_lo) | (ys > b_hi)
            if np.any(out_of):
                r = int(np.flatnonzero(np.any(out_of, axis=1))[0])
                raise ConfigError(
                    f"step_box: does not enclose step(x, u) = {ys[r].tolist()} for x = "
                    f"{probe[r].tolist()} in [{lo[r].tolist()}, {hi[r].tolist()}], "
                    f"u = {u.tolist()}"
                )
