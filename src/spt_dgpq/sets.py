"""Sets with exact signed distance: the building blocks of reach-avoid tasks.

A *set* here is any object implementing :class:`StateSet`: a dimension, a signed distance
(negative inside, zero on the boundary, positive outside, Euclidean), membership, uniform
sampling and a bound on the distance over a box (used for ``d_max`` in Eq. 8 of the paper).
:class:`Ball`, :class:`Box` and :class:`Union` are provided; users add their own by
implementing the same small protocol (see :class:`~spt_dgpq.envs.benchmarks.PendulumStartSet`
for an example).

Sets round-trip through plain dicts (``to_dict`` / :func:`set_from_dict`) by their ``type``
name, looked up in a registry: a :class:`SetBase` subclass with a class attribute
``set_type = "name"`` registers itself (its ``to_dict()`` must return
``{"type": "name", **constructor_kwargs}``); any other class or factory registers with
:func:`register_set_type`.

All methods accept a single state of shape ``(d,)`` (returning scalars) or a batch of shape
``(n, d)`` (returning arrays of shape ``(n,)``) and are vectorised.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Protocol, cast, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, as_real_array, finite_vector, is_real
from spt_dgpq._errors import ConfigError

__all__ = [
    "Ball",
    "Box",
    "SetBase",
    "StateSet",
    "Union",
    "as_real_array",
    "as_state_batch",
    "describe_set",
    "point_distance_fn",
    "register_set_type",
    "registered_set_types",
    "set_from_dict",
]

_REGISTRY: dict[str, Callable[..., StateSet]] = {}


@runtime_checkable
class StateSet(Protocol):
    """Protocol every set used by :class:`~spt_dgpq.tasks.ReachAvoidTask` implements."""

    @property
    def dim(self) -> int:
        """State dimension ``d``."""
        ...

    def distance(self, x: ArrayLike) -> Any:
        """Signed Euclidean distance: ``< 0`` inside, ``0`` on the boundary, ``> 0`` outside.

        Args:
            x: One state ``(d,)`` or a batch ``(n, d)``.

        Returns:
            A float for one state, an array ``(n,)`` for a batch.
        """
        ...

    def contains(self, x: ArrayLike) -> Any:
        """Closed-set membership (``distance(x) <= 0``); bool or bool array ``(n,)``."""
        ...

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        """Draw ``n`` points uniformly from the set; shape ``(n, d)``."""
        ...

    def max_distance_over_box(self, low: FloatArray, high: FloatArray) -> float:
        """An upper bound of ``distance`` over the axis-aligned box ``[low, high]``."""
        ...

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """Axis-aligned bounding box ``(low, high)`` of the set, each ``(d,)``."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (inverse of :func:`set_from_dict`)."""
        ...


def as_state_batch(x: ArrayLike, dim: int, field: str = "x") -> tuple[FloatArray, bool]:
    """Convert ``x`` to a float64 batch ``(n, dim)``.

    Args:
        x: One state ``(dim,)`` or a batch ``(n, dim)``.
        dim: Expected state dimension.
        field: Name used in error messages.

    Returns:
        ``(batch, single)`` where ``single`` says whether ``x`` was one state.

    Raises:
        ConfigError: On a shape that does not match ``dim``.
    """
    arr = as_real_array(x, field)
    if arr.ndim == 1:
        if arr.shape[0] != dim:
            raise ConfigError(
                f"{field}: expected a state of dimension {dim}, got shape {arr.shape}; "
                "check that the state matches the set's dimension"
            )
        return arr[None, :], True
    if arr.ndim == 2 and arr.shape[1] == dim:
        return arr, False
    raise ConfigError(
        f"{field}: expected shape ({dim},) or (n, {dim}), got {arr.shape}; "
        "check that the state matches the set's dimension"
    )


def register_set_type(
    name: str, factory: Callable[..., StateSet], *, replace: bool = False
) -> None:
    """Register a set type so that :func:`set_from_dict` can rebuild it.

    Args:
        name: The ``type`` value the set's ``to_dict()`` writes.
        factory: Called as ``factory(**fields)`` with the other keys of the dict.
        replace: Allow re-registering an existing name (e.g. on a module reload).

    Raises:
        ConfigError: Empty name, a non-callable factory, or a name already taken.
    """
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"set_type: must be a non-empty string (got {name!r})")
    if not callable(factory):
        raise ConfigError(f"set_type: the factory for {name!r} must be callable")
    if name in _REGISTRY and not replace and _REGISTRY[name] is not factory:
        raise ConfigError(f"set_type: {name!r} is already registered; choose another name")
    _REGISTRY[name] = factory


def registered_set_types() -> tuple[str, ...]:
    """The registered set type names, sorted."""
    return tuple(sorted(_REGISTRY))


class SetBase:
    """Shared helpers for concrete sets (membership from the signed distance).

    A subclass that sets the class attribute ``set_type`` is registered under that name for
    :func:`set_from_dict` (its ``to_dict`` must then return ``{"type": set_type, **kwargs}``
    with the constructor's keyword arguments).
    """

    _dim: int
    #: Registry name of the set type (``None``: not registered).
    set_type: ClassVar[str | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        name = cls.__dict__.get("set_type")
        if name is not None:
            register_set_type(name, cast("Callable[..., StateSet]", cls), replace=True)

    def describe(self) -> str:
        """A short human-readable description (defaults to the compact ``to_dict`` JSON)."""
        to_dict = getattr(self, "to_dict", None)
        if to_dict is None:
            return repr(self)
        return json.dumps(to_dict(), separators=(",", ":"))

    @property
    def dim(self) -> int:
        """State dimension ``d``."""
        return self._dim

    def _signed_distance(self, xs: FloatArray) -> FloatArray:
        raise NotImplementedError

    def distance(self, x: ArrayLike) -> Any:
        """Signed Euclidean distance (negative inside); see :class:`StateSet`."""
        xs, single = as_state_batch(x, self._dim)
        d = self._signed_distance(xs)
        return float(d[0]) if single else d

    def contains(self, x: ArrayLike) -> Any:
        """Closed-set membership, ``distance(x) <= 0``."""
        xs, single = as_state_batch(x, self._dim)
        inside = self._signed_distance(xs) <= 0.0
        return bool(inside[0]) if single else inside

    def _check_box(self, low: FloatArray, high: FloatArray) -> tuple[FloatArray, FloatArray]:
        lo = np.asarray(low, dtype=np.float64)
        hi = np.asarray(high, dtype=np.float64)
        if lo.shape != (self._dim,) or hi.shape != (self._dim,):
            raise ConfigError(
                f"box: expected bounds of shape ({self._dim},), got {lo.shape} and {hi.shape}"
            )
        return lo, hi


class Ball(SetBase):
    """Closed Euclidean ball ``{x : ||x - center|| <= radius}``.

    Args:
        center: Centre ``(d,)``.
        radius: Radius, ``> 0`` (same units as the state).
    """

    set_type = "ball"

    def __init__(self, center: ArrayLike, radius: float) -> None:
        self.center = finite_vector(center, "center")
        self._dim = int(self.center.shape[0])
        if not is_real(radius):  # text and booleans are refused, never converted
            raise ConfigError(f"radius: must be a number (got {radius!r})")
        r = float(radius)
        if not math.isfinite(r) or r <= 0.0:
            raise ConfigError(f"radius: must be > 0 and finite (got {radius}); pass e.g. 0.5")
        self.radius = r

    def _signed_distance(self, xs: FloatArray) -> FloatArray:
        diff = xs - self.center
        out: FloatArray = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - self.radius
        return out

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        """Uniform samples in the ball, ``(n, d)``."""
        direction = rng.standard_normal((n, self._dim))
        norms = np.linalg.norm(direction, axis=1, keepdims=True)
        norms[norms == 0.0] = 1.0
        radii = self.radius * rng.random((n, 1)) ** (1.0 / self._dim)
        out: FloatArray = self.center + direction / norms * radii
        return out

    def max_distance_over_box(self, low: FloatArray, high: FloatArray) -> float:
        """Exact maximum of the distance over a box (attained at the farthest corner)."""
        lo, hi = self._check_box(low, high)
        far = np.maximum(np.abs(lo - self.center), np.abs(hi - self.center))
        return float(np.linalg.norm(far) - self.radius)

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """``(center - radius, center + radius)``."""
        return self.center - self.radius, self.center + self.radius

    def volume(self) -> float:
        """Lebesgue volume of the ball."""
        d = self._dim
        return float(math.pi ** (d / 2) / math.gamma(d / 2 + 1) * self.radius**d)

    def to_dict(self) -> dict[str, Any]:
        """JSON description."""
        return {"type": "ball", "center": self.center.tolist(), "radius": self.radius}

    def describe(self) -> str:
        """``ball(center=[...], radius=r)``."""
        return f"ball(center={_vec(self.center)}, radius={_num(self.radius)})"

    def __repr__(self) -> str:
        return f"Ball(center={self.center.tolist()}, radius={self.radius})"


class Box(SetBase):
    """Closed axis-aligned box ``{x : low <= x <= high}`` (degenerate sides allowed).

    The signed distance is exact Euclidean both outside (distance to the nearest point of
    the box) and inside (minus the distance to the nearest face).

    Args:
        low: Lower corner ``(d,)``.
        high: Upper corner ``(d,)``, ``high >= low`` elementwise.
    """

    set_type = "box"

    def __init__(self, low: ArrayLike, high: ArrayLike) -> None:
        self.low = finite_vector(low, "low")
        self.high = finite_vector(high, "high")
        if self.low.shape != self.high.shape:
            raise ConfigError(
                f"high: dimension {self.high.shape[0]} differs from low's {self.low.shape[0]}; "
                "give both corners the same length"
            )
        if np.any(self.low > self.high):
            bad = int(np.argmax(self.low > self.high))
            raise ConfigError(
                f"low: low[{bad}]={self.low[bad]} > high[{bad}]={self.high[bad]}; "
                "each lower bound must be <= its upper bound"
            )
        self._dim = int(self.low.shape[0])

    def _signed_distance(self, xs: FloatArray) -> FloatArray:
        below = self.low - xs
        above = xs - self.high
        outside = np.maximum(np.maximum(below, above), 0.0)
        out_dist = np.sqrt(np.einsum("ij,ij->i", outside, outside))
        # inside: minus the distance to the nearest face (0 on a degenerate side)
        depth = np.min(np.minimum(-below, -above), axis=1)
        result: FloatArray = np.where(out_dist > 0.0, out_dist, -np.maximum(depth, 0.0))
        return result

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        """Uniform samples in the box, ``(n, d)``."""
        out: FloatArray = self.low + (self.high - self.low) * rng.random((n, self._dim))
        return out

    def max_distance_over_box(self, low: FloatArray, high: FloatArray) -> float:
        """Exact maximum of the distance over another box (at one of its corners).

        The signed distance to a convex set is convex, so its maximum over a box is attained
        at a corner; for each coordinate the farther of the two bounds is chosen.
        """
        lo, hi = self._check_box(low, high)
        # farthest corner per coordinate from the box's centre
        mid = 0.5 * (self.low + self.high)
        corner = np.where(np.abs(lo - mid) >= np.abs(hi - mid), lo, hi)
        return float(self._signed_distance(corner[None, :])[0])

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """``(low, high)``."""
        return self.low.copy(), self.high.copy()

    def volume(self) -> float:
        """Lebesgue volume (0 for a degenerate box)."""
        return float(np.prod(self.high - self.low))

    def to_dict(self) -> dict[str, Any]:
        """JSON description."""
        return {"type": "box", "low": self.low.tolist(), "high": self.high.tolist()}

    def describe(self) -> str:
        """``box([low] .. [high])``."""
        return f"box({_vec(self.low)} .. {_vec(self.high)})"

    def __repr__(self) -> str:
        return f"Box(low={self.low.tolist()}, high={self.high.tolist()})"


class Union(SetBase):
    """Union of sets of equal dimension.

    The signed distance is ``min_i distance_i``: exact outside and on the boundary; inside it
    is minus the largest member depth, which equals the union's depth when members do not
    overlap (otherwise it is a conservative, smaller-magnitude value).

    Args:
        members: One or more sets of the same dimension.
    """

    set_type = "union"

    def __init__(self, members: Sequence[StateSet]) -> None:
        if len(members) == 0:
            raise ConfigError("members: a Union needs at least one set")
        dims = {m.dim for m in members}
        if len(dims) != 1:
            raise ConfigError(
                f"members: all sets must have the same dimension (got {sorted(dims)})"
            )
        self.members = tuple(members)
        self._dim = dims.pop()

    def _signed_distance(self, xs: FloatArray) -> FloatArray:
        ds = [np.asarray(m.distance(xs), dtype=np.float64) for m in self.members]
        out: FloatArray = np.min(np.stack(ds, axis=0), axis=0)
        return out

    def sample(self, rng: np.random.Generator, n: int) -> FloatArray:
        """Uniform samples over the union (volume-weighted members, overlap-corrected).

        Members are picked in proportion to their volume (equal weights when no member has a
        ``volume()`` or all volumes are zero); a point drawn from one member is kept with
        probability ``1 / (number of members containing it)``, which makes the overall
        density uniform on overlaps.
        """
        vols = np.array([float(getattr(m, "volume", lambda: 0.0)()) for m in self.members])
        weights = vols / vols.sum() if vols.sum() > 0 else np.full(len(self.members), 1.0)
        weights = weights / weights.sum()
        out = np.empty((0, self._dim))
        for _ in range(1000):
            if out.shape[0] >= n:
                break
            picks = rng.choice(len(self.members), size=2 * n, p=weights)
            cand = np.concatenate(
                [self.members[i].sample(rng, int(np.sum(picks == i))) for i in range(len(weights))]
            )
            cand = cand[rng.permutation(cand.shape[0])]
            count = np.sum([np.asarray(m.contains(cand)) for m in self.members], axis=0)
            keep = rng.random(cand.shape[0]) < 1.0 / np.maximum(count, 1)
            out = np.concatenate([out, cand[keep]])
        return out[:n]

    def max_distance_over_box(self, low: FloatArray, high: FloatArray) -> float:
        """Upper bound ``min_j max_box distance_j`` (``max min <= min max``)."""
        return min(m.max_distance_over_box(low, high) for m in self.members)

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """Envelope of the members' bounding boxes."""
        boxes = [m.bounding_box() for m in self.members]
        return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)

    def to_dict(self) -> dict[str, Any]:
        """JSON description."""
        return {"type": "union", "members": [m.to_dict() for m in self.members]}

    def describe(self) -> str:
        """``union(member, member, ...)``."""
        return "union(" + ", ".join(describe_set(m) for m in self.members) + ")"

    def __repr__(self) -> str:
        return f"Union({list(self.members)!r})"


def _num(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.4g}"


def _vec(v: ArrayLike) -> str:
    return "[" + ", ".join(_num(float(x)) for x in np.asarray(v).ravel()) + "]"


def set_from_dict(spec: dict[str, Any]) -> StateSet:
    """Rebuild a set from :meth:`StateSet.to_dict` output.

    ``union`` members are rebuilt recursively; every other type is looked up in the registry
    (:func:`register_set_type`, or a :class:`SetBase` subclass's ``set_type``).

    Raises:
        ConfigError: On an unknown ``type`` or bad fields.
    """
    if not isinstance(spec, dict) or "type" not in spec:
        raise ConfigError(f"set: expected a mapping with a 'type' key (got {spec!r})")
    kind = spec["type"]
    fields = {k: v for k, v in spec.items() if k != "type"}
    if kind == "union":
        members = fields.get("members")
        if not isinstance(members, (list, tuple)) or set(fields) != {"members"}:
            raise ConfigError("set: bad fields for type 'union': expected only a 'members' list")
        return Union([set_from_dict(m) for m in members])
    factory = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if factory is None:
        known = ", ".join(repr(k) for k in registered_set_types())
        raise ConfigError(f"set.type: unknown set type {kind!r}; use one of {known}")
    try:
        return factory(**fields)
    except (TypeError, KeyError) as exc:
        raise ConfigError(f"set: bad fields for type {kind!r}: {exc}") from None


def describe_set(region: StateSet) -> str:
    """A short description of any set (its ``describe()``, else its ``to_dict`` JSON)."""
    describe = getattr(region, "describe", None)
    if callable(describe):
        return str(describe())
    return json.dumps(region.to_dict(), separators=(",", ":"))


#: Largest dimension of the exact point path (:func:`point_distance_fn`).
_POINT_MAX_DIM = 7


def _sum_squares(v: list[float]) -> float:
    """``sum(v_k ** 2)`` in the order of numpy's ``einsum("ij,ij->i")`` row sums (d <= 7).

    That order is two accumulators, even and odd indices, added at the end; the point path
    must give the batch path's bits, so :func:`point_distance_fn` checks it before use.
    """
    even = 0.0
    odd = 0.0
    for k in range(0, len(v), 2):
        even += v[k] * v[k]
    for k in range(1, len(v), 2):
        odd += v[k] * v[k]
    return even + odd


def _box_point(box: Box) -> Callable[[list[float]], float]:
    lo, hi = box.low.tolist(), box.high.tolist()
    pairs = list(zip(lo, hi, strict=True))

    def dist(x: list[float]) -> float:
        # numpy's maximum / minimum return the second operand on a tie (the sign of a zero)
        out: list[float] = []
        depth = math.nan
        for k, ((low, high), v) in enumerate(zip(pairs, x, strict=True)):
            below = low - v
            above = v - high
            m = below if below > above else above
            out.append(m if m > 0.0 else 0.0)
            nb, na = -below, -above
            mn = nb if nb < na else na
            depth = mn if k == 0 or not depth < mn else depth
        d = math.sqrt(_sum_squares(out))
        if d > 0.0:
            return d
        return -(depth if depth > 0.0 else 0.0)

    return dist


def _ball_point(ball: Ball) -> Callable[[list[float]], float]:
    c = ball.center.tolist()
    r = ball.radius

    def dist(x: list[float]) -> float:
        return math.sqrt(_sum_squares([v - ck for v, ck in zip(x, c, strict=True)])) - r

    return dist


def _union_point(fns: list[Callable[[list[float]], float]]) -> Callable[[list[float]], float]:
    def dist(x: list[float]) -> float:
        best = fns[0](x)
        for f in fns[1:]:
            v = f(x)
            if best == best and not best < v:  # np.min: NaN stays, a tie takes the later
                best = v
        return best

    return dist


def _point_fn(region: Any) -> Callable[[list[float]], float] | None:
    kind = type(region)
    if kind is Box:
        return _box_point(region)
    if kind is Ball:
        return _ball_point(region)
    if kind is Union:
        fns = [_point_fn(m) for m in region.members]
        if all(f is not None for f in fns):
            return _union_point(cast("list[Callable[[list[float]], float]]", fns))
    return None


def point_distance_fn(region: StateSet) -> Callable[[list[float]], float] | None:
    """A fast signed distance of one finite state given as a list of floats, or ``None``.

    For the library's :class:`Box`, :class:`Ball` and :class:`Union` of those (exact
    classes, dimension <= 7) the result has the same bits as ``region.distance(x)``; the
    function is checked against it on fixed probe points (inside, outside, on faces) and
    ``None`` is returned where they differ (another numpy build may sum in another order)
    or for any other set. The env's step calls it twice per step, where the batch path's
    numpy overhead (~5 us per call) was about a tenth of a training step.
    """
    if region.dim > _POINT_MAX_DIM:
        return None
    fn = _point_fn(region)
    if fn is None:
        return None
    lo, hi = region.bounding_box()
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre, half = (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0, 1e-3)
    probe_rng = np.random.default_rng(20261215)  # fixed probes, not the user's randomness
    u = probe_rng.uniform(-3.0, 3.0, size=(64, region.dim))
    probes = centre + u * half
    probes = np.concatenate([probes, lo[None, :], hi[None, :], centre[None, :]])
    batch = np.asarray(region.distance(probes), dtype=np.float64)
    for p, ref in zip(probes.tolist(), batch.tolist(), strict=True):
        got = fn(p)
        if got != ref or math.copysign(1.0, got) != math.copysign(1.0, ref):
            return None
    return fn
