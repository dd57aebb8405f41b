r"""Reach-avoid tasks: initial set, target set, unsafe set (+ safety margin) and horizon.

This is the problem data of Definition 2 of the paper: start in ``S_safe \\ S_target``, reach
``S_target`` within ``T`` steps, never come within ``safety_margin`` (``d_safe``) of
``S_unsafe``. All sets live in one state space of dimension ``d``, whose coordinates may be
named (``state_names``, ``state_units``: figure axes read ``"name [unit]"``, error messages
name the coordinate; :func:`axis_labels`).
"""

from __future__ import annotations

import math
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.sets import (
    Ball,
    Box,
    StateSet,
    Union,
    as_state_batch,
    point_distance_fn,
    set_from_dict,
)

__all__ = [
    "MAX_STATE_NAME_CHARS",
    "MAX_STATE_UNIT_CHARS",
    "ReachAvoidTask",
    "axis_labels",
    "coordinate_text",
]

FloatArray = NDArray[np.float64]

_VALIDATION_SAMPLES = 4096
#: The longest state name (characters): it labels a figure axis.
MAX_STATE_NAME_CHARS = 40
#: The longest state unit (characters).
MAX_STATE_UNIT_CHARS = 16


def axis_labels(
    names: Sequence[str] | None, units: Sequence[str] | None, dim: int
) -> tuple[str, ...]:
    """Axis labels of the ``dim`` state coordinates: ``"name [unit]"``, ``"name"`` (no unit).

    Without names: ``x0, x1, ...`` (with the units, if any, in brackets).
    """
    base = list(names) if names is not None else [f"x{i}" for i in range(dim)]
    units_ = list(units) if units is not None else [""] * dim
    return tuple(f"{n} [{u}]" if u else n for n, u in zip(base, units_, strict=True))


def coordinate_text(i: int, names: Sequence[str] | None) -> str:
    """State coordinate ``i`` in a message: ``"x1"``, or ``"x1 (velocity)"`` when named."""
    return f"x{i}" if names is None else f"x{i} ({names[i]})"


def _checked_labels(
    value: Any, field_name: str, dim: int, max_chars: int, allow_empty: bool
) -> tuple[str, ...]:
    """``value`` as ``dim`` strings, one per state coordinate (see :class:`ReachAvoidTask`).

    Raises:
        ConfigError: Not a list of ``dim`` strings, or an entry that is empty (unless
            ``allow_empty``), too long, not on one line or with surrounding spaces.
    """
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ConfigError(
            f"{field_name}: expected a list of {dim} strings, one per state coordinate "
            f"(got {type(value).__name__} {value!r:.60})"
        )
    if len(value) != dim:
        raise ConfigError(
            f"{field_name}: expected {dim} entries, one per state coordinate (got {len(value)}); "
            f"the state has dimension {dim}"
        )
    for i, v in enumerate(value):
        key = f"{field_name}[{i}]"
        if not isinstance(v, str):
            raise ConfigError(f"{key}: must be a string (got {type(v).__name__} {v!r:.40})")
        if not v and not allow_empty:
            raise ConfigError(f"{key}: must be a non-empty string; name the state coordinate")
        if len(v) > max_chars:
            raise ConfigError(
                f"{key}: {len(v)} characters, more than the limit of {max_chars}; shorten it"
            )
        if any(unicodedata.category(c) == "Cc" for c in v):
            raise ConfigError(f"{key}: holds a control character (a newline or tab); use one line")
        if v != v.strip():
            raise ConfigError(f"{key}: {v!r} has leading or trailing spaces; remove them")
    return tuple(value)


@dataclass(frozen=True)
class ReachAvoidTask:
    """A reach-avoid task (Definition 2), validated at construction.

    Args:
        initial_set: Where episodes start (the paper's initial set).
        target: ``S_target``; reached when ``target.distance(x) <= 0``.
        unsafe: ``S_unsafe``; a state is a safety violation when
            ``unsafe.distance(x) <= safety_margin``.
        horizon: ``T`` >= 1, the maximum tolerable reaching time (steps).
        safety_margin: ``d_safe`` >= 0 (same units as the state).
        d_max: Upper bound on ``d_target`` used by Eq. 8. ``None`` derives it as the
            maximum of the target distance over the initial set's bounding box. That bound is
            enough for Lemma 1 because the Eq. 9 running maximum includes ``s_0``, so every
            reward before reaching is ``>= -d_target(s_0) >= -d_max``.
        state_bounds: Optional box the state must stay in; leaving it ends the episode with
            the reason ``"out_of_bounds"`` (counted as a failure, not a collision).
        max_sample_tries: Bound on rejection-sampling rounds in :meth:`sample_initial`.
        state_names: Optional names of the ``d`` state coordinates (distinct non-empty
            strings of at most :data:`MAX_STATE_NAME_CHARS` characters), e.g.
            ``("position", "velocity")``; figure axes and error messages use them.
        state_units: Optional units of the named coordinates (``d`` strings of at most
            :data:`MAX_STATE_UNIT_CHARS` characters, ``""`` for none), e.g. ``("m", "m/s")``;
            needs ``state_names``. An axis then reads ``"velocity [m/s]"``.

    Raises:
        ConfigError: One-line message naming the offending field.
    """

    initial_set: StateSet
    target: StateSet
    unsafe: StateSet
    horizon: int
    safety_margin: float = 0.0
    d_max: float | None = None
    state_bounds: StateSet | None = None
    max_sample_tries: int = 1000
    state_names: tuple[str, ...] | None = None
    state_units: tuple[str, ...] | None = None
    _d_max: float = field(init=False, repr=False, compare=False)
    _start_check: Any = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        self._check_sets()
        self._check_names()
        self._check_bounds_meet()
        self._check_numbers()
        self._check_geometry()

    def _check_sets(self) -> None:
        """The sets are :class:`StateSet` instances of one dimension."""
        for name in ("initial_set", "target", "unsafe"):
            if not isinstance(getattr(self, name), StateSet):
                raise ConfigError(
                    f"{name}: expected a set (Ball, Box, Union or a StateSet implementation), "
                    f"got {type(getattr(self, name)).__name__}"
                )
        if self.state_bounds is not None and not isinstance(self.state_bounds, StateSet):
            raise ConfigError(
                f"state_bounds: expected a set (e.g. a Box) or None, "
                f"got {type(self.state_bounds).__name__}"
            )
        d = self.target.dim
        for name in ("initial_set", "unsafe", "state_bounds"):
            s = getattr(self, name)
            if s is not None and s.dim != d:
                raise ConfigError(
                    f"{name}: dimension {s.dim} differs from the target's {d}; "
                    "all sets of a task must share one state space"
                )

    def _check_bounds_meet(self) -> None:
        """Box ``state_bounds`` meet a box initial set (exact for boxes, the usual case)."""
        b, i = self.state_bounds, self.initial_set
        if isinstance(b, Box) and isinstance(i, Box):
            apart = (i.high < b.low) | (i.low > b.high)
            if np.any(apart):
                k = int(np.argmax(apart))
                raise ConfigError(
                    f"state_bounds: do not meet the initial set in "
                    f"{coordinate_text(k, self.state_names)} (every episode would end at its "
                    "first step); enlarge state_bounds or move the initial set inside them"
                )

    def _check_names(self) -> None:
        """``state_names`` and ``state_units``: one string per coordinate; names distinct."""
        d = self.target.dim
        names, units = self.state_names, self.state_units
        if names is not None:
            names = _checked_labels(names, "state_names", d, MAX_STATE_NAME_CHARS, False)
            seen: dict[str, int] = {}
            for k, n in enumerate(names):
                if n in seen:
                    raise ConfigError(
                        f"state_names: {n!r} is given twice (entries {seen[n]} and {k}); give "
                        "each state coordinate its own name"
                    )
                seen[n] = k
            object.__setattr__(self, "state_names", names)
        if units is not None:
            if names is None:
                raise ConfigError(
                    "state_units: needs state_names too (units belong to named coordinates); "
                    "add state_names or drop state_units"
                )
            units = _checked_labels(units, "state_units", d, MAX_STATE_UNIT_CHARS, True)
            object.__setattr__(self, "state_units", units)

    def _check_numbers(self) -> None:
        """Check ``horizon``, ``safety_margin`` and ``max_sample_tries``; store them normalised."""
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)):
            raise ConfigError(f"horizon: must be an integer number of steps (got {self.horizon!r})")
        if self.horizon < 1:
            raise ConfigError(f"horizon: must be >= 1 (got {self.horizon}); pass e.g. 100")
        object.__setattr__(self, "horizon", int(self.horizon))
        margin = _finite_float(self.safety_margin, "safety_margin")
        if margin < 0.0:
            raise ConfigError(f"safety_margin: must be >= 0 (got {margin}); pass e.g. 0.0")
        object.__setattr__(self, "safety_margin", margin)
        if (
            isinstance(self.max_sample_tries, bool)
            or not isinstance(self.max_sample_tries, (int, np.integer))
            or self.max_sample_tries < 1
        ):
            raise ConfigError(f"max_sample_tries: must be >= 1 (got {self.max_sample_tries})")

    def _check_geometry(self) -> None:
        """The target is reachable safely and starts exist; derive (or check) ``d_max``."""
        margin = self.safety_margin
        # fixed generator: validation must not consume the caller's randomness
        rng = np.random.default_rng(0)
        tgt = self.target.sample(rng, _VALIDATION_SAMPLES)
        if tgt.shape[0] > 0 and np.all(np.asarray(self.unsafe.distance(tgt)) <= margin):
            raise ConfigError(
                "target: lies entirely inside the unsafe set inflated by safety_margin; "
                "move the target, shrink the unsafe set or reduce safety_margin"
            )
        if self.d_max is None:
            low, high = self.initial_set.bounding_box()
            d_max = self.target.max_distance_over_box(low, high)
        else:
            d_max = _finite_float(self.d_max, "d_max")
        if self.d_max is None and not math.isfinite(d_max):
            raise ConfigError(
                f"initial_set: its largest distance to the target (d_max of Eq. 8) is not "
                f"finite ({d_max}); keep the initial set and the target within about 1e150 of "
                "the origin, or give a finite d_max"
            )
        if not d_max > 0.0:
            if self.d_max is None:
                raise ConfigError(
                    "initial_set: lies inside the target (derived d_max <= 0), so there is "
                    "nothing to reach; move the initial set or shrink the target"
                )
            raise ConfigError(f"d_max: must be > 0 (got {d_max}); pass e.g. 10.0")
        object.__setattr__(self, "_d_max", float(d_max))
        starts = self._safe_starts(self.initial_set.sample(rng, _VALIDATION_SAMPLES))
        if starts.shape[0] == 0:
            raise ConfigError(
                "initial_set: no sampled start lies outside the target and the unsafe set "
                "(inflated by safety_margin); enlarge or move the initial set"
            )

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        """State dimension ``d``."""
        return self.target.dim

    @property
    def state_labels(self) -> tuple[str, ...]:
        """Axis labels of the state coordinates (:func:`axis_labels`: ``"name [unit]"``)."""
        return axis_labels(self.state_names, self.state_units, self.dim)

    def coordinate_text(self, i: int) -> str:
        """State coordinate ``i`` in a message: ``"x1"``, or ``"x1 (velocity)"`` when named."""
        return coordinate_text(i, self.state_names)

    @property
    def distance_bound(self) -> float:
        """``d_max`` of Eq. 8 (given or derived; see the class docstring)."""
        return self._d_max

    # ------------------------------------------------------------------ predicates
    def target_distance(self, x: ArrayLike) -> Any:
        """Signed distance to the target (``<= 0`` inside); float or ``(n,)``."""
        return self.target.distance(x)

    def unsafe_distance(self, x: ArrayLike) -> Any:
        """Signed distance to the unsafe set, *not* including the margin."""
        return self.unsafe.distance(x)

    def in_target(self, x: ArrayLike) -> Any:
        """``target_distance(x) <= 0``."""
        return self.target.contains(x)

    def is_unsafe(self, x: ArrayLike) -> Any:
        """Within ``safety_margin`` of the unsafe set: ``unsafe_distance(x) <= safety_margin``."""
        xs, single = as_state_batch(x, self.dim)
        bad = np.asarray(self.unsafe.distance(xs)) <= self.safety_margin
        return bool(bad[0]) if single else bad

    def out_of_bounds(self, x: ArrayLike) -> Any:
        """Outside ``state_bounds`` (always ``False`` when no bounds are declared)."""
        xs, single = as_state_batch(x, self.dim)
        if self.state_bounds is None:
            out = np.zeros(xs.shape[0], dtype=bool)
        else:
            out = ~np.asarray(self.state_bounds.contains(xs))
        return bool(out[0]) if single else out

    def _safe_starts(self, cand: FloatArray) -> FloatArray:
        if cand.shape[0] == 0:
            return cand
        ok = (np.asarray(self.target.distance(cand)) > 0.0) & (
            np.asarray(self.unsafe.distance(cand)) > self.safety_margin
        )
        out: FloatArray = cand[ok]
        return out

    def sample_initial(self, rng: np.random.Generator, n: int | None = None) -> FloatArray:
        r"""Draw initial states uniformly from ``initial_set \\ (target ∪ inflated unsafe)``.

        Args:
            rng: The caller's generator (e.g. an env's ``np_random``).
            n: Number of states; ``None`` returns one state ``(d,)``.

        Returns:
            ``(d,)`` if ``n is None`` else ``(n, d)``.

        Raises:
            ConfigError: When ``max_sample_tries`` rounds find too few admissible states.
        """
        want = 1 if n is None else int(n)
        if want <= 0:
            return np.empty((0, self.dim))
        if n is None and self._one_start_check() is not False:
            return self._sample_one(rng)
        batch = max(16, 2 * want)
        found: list[FloatArray] = []
        total = 0
        for _ in range(self.max_sample_tries):
            good = self._safe_starts(self.initial_set.sample(rng, batch))
            if good.shape[0]:
                found.append(good)
                total += good.shape[0]
            if total >= want:
                break
        if total < want:
            raise ConfigError(
                f"initial_set: found only {total} of {want} starts outside the target and the "
                f"unsafe set in {self.max_sample_tries} rounds; enlarge the initial set"
            )
        out = np.concatenate(found)[:want]
        return out[0] if n is None else out

    def _one_start_check(self) -> Any:
        """``(d_target, d_unsafe)`` point functions for :meth:`_sample_one`, else ``False``.

        Only for the library's sets (float64 samples; distances with the batch path's bits).
        """
        if self._start_check is None:
            check: Any = False
            if type(self.initial_set) in (Box, Ball, Union):
                dt, du = point_distance_fn(self.target), point_distance_fn(self.unsafe)
                if dt is not None and du is not None:
                    check = (dt, du)
            object.__setattr__(self, "_start_check", check)
        return self._start_check

    def _sample_one(self, rng: np.random.Generator) -> FloatArray:
        """One start, as the batch rule draws it (same generator calls, same state)."""
        dt, du = self._one_start_check()
        margin = self.safety_margin
        for _ in range(self.max_sample_tries):
            for row in self.initial_set.sample(rng, 16).tolist():
                if dt(row) > 0.0 and du(row) > margin:
                    return np.array(row)
        raise ConfigError(
            f"initial_set: found only 0 of 1 starts outside the target and the "
            f"unsafe set in {self.max_sample_tries} rounds; enlarge the initial set"
        )

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (inverse of :meth:`from_dict`).

        ``state_names`` and ``state_units`` are included only when given (a task without
        them keeps the description it always had).
        """
        out: dict[str, Any] = {
            "initial_set": self.initial_set.to_dict(),
            "target": self.target.to_dict(),
            "unsafe": self.unsafe.to_dict(),
            "horizon": self.horizon,
            "safety_margin": self.safety_margin,
            "d_max": self.d_max,
            "state_bounds": None if self.state_bounds is None else self.state_bounds.to_dict(),
            "max_sample_tries": self.max_sample_tries,
        }
        for key in ("state_names", "state_units"):
            value = getattr(self, key)
            if value is not None:
                out[key] = list(value)
        return out

    @classmethod
    def from_dict(cls, spec: dict[str, Any]) -> ReachAvoidTask:
        """Rebuild a task from :meth:`to_dict` output."""
        known = {"initial_set", "target", "unsafe", "horizon", "safety_margin", "d_max"}
        known |= {"state_bounds"}
        known |= {"max_sample_tries", "state_names", "state_units"}
        unknown = set(spec) - known
        if unknown:
            raise ConfigError(f"task: unknown keys {sorted(unknown)}; allowed: {sorted(known)}")
        missing = {"initial_set", "target", "unsafe", "horizon"} - set(spec)
        if missing:
            raise ConfigError(f"task: missing keys {sorted(missing)}; pass a full task description")
        bounds = spec.get("state_bounds")
        return cls(
            initial_set=set_from_dict(spec["initial_set"]),
            target=set_from_dict(spec["target"]),
            unsafe=set_from_dict(spec["unsafe"]),
            horizon=spec["horizon"],
            safety_margin=spec.get("safety_margin", 0.0),
            d_max=spec.get("d_max"),
            state_bounds=None if bounds is None else set_from_dict(bounds),
            max_sample_tries=spec.get("max_sample_tries", 1000),
            state_names=spec.get("state_names"),
            state_units=spec.get("state_units"),
        )


def _finite_float(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: must be a number (got {value!r})") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name}: must be finite (got {value}); pass a finite number")
    return v
