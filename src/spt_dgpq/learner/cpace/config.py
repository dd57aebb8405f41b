"""Configuration of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace` and its derived settings.

:class:`CPaceConfig` holds task-independent constants only (validated at construction,
one-line :class:`~spt_dgpq.ConfigError` messages naming the field); everything that depends
on the task is derived by :func:`derive_settings` from the task's sets and from the
transitions seen in the warm-up (random actions for about ``2 T`` steps): the feature unit
of each state coordinate (the largest per-step change seen, so "one step moves at most about
one unit"), the Lipschitz constants ``L = lipschitz_factor * (-ln gamma)`` and ``L_lo =
lower_factor * L`` per feature unit (an SPT value ``~ gamma^t`` drops by ``-ln gamma`` per
step of reach time), the neighbour radius ``R`` and the target's boxes in features.
The defaults are the prototype's best configuration ("C1" of the issue-11 study), measured on
seven tasks nobody tuned it for (``docs/learner.md``). :func:`check_size` states the limits
up front: a state of more than :data:`MAX_DIM` dimensions is refused, and a task whose
training step :func:`step_cost` estimates as slow or large is warned about.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np

from spt_dgpq._checks import FloatArray, finite_real, integer, is_real
from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.common.limits import (
    LARGE_BYTES,
    REFERENCE_STEPS,
    SLOW_STEP_SECONDS,
    format_bytes,
    format_seconds,
    warn_cost,
)
from spt_dgpq.sets import Ball, Box, StateSet
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "MAX_DIM",
    "CPaceConfig",
    "DerivedSettings",
    "check_size",
    "derive_settings",
    "step_cost",
    "target_boxes",
    "unsafe_arrays",
]

#: Largest state dimension: a neighbour search scans the ``3^d`` grid cells around a state,
#: and a training step took 0.41-0.45 s at 12-D (531,441 cells, 2 and 4 actions) and 0.86 s
#: at 13-D, about three times more per dimension (the cell offsets alone are ``3^d d``
#: int64 words, 0.5 GB at 14-D; past 39-D ``3^d`` leaves int64).
MAX_DIM = 12

#: Real fields: (name, lower bound, lower bound strict, upper bound inclusive or None).
_REAL_FIELDS: tuple[tuple[str, float | None, bool, float | None], ...] = (
    ("warmup_switch", 0.0, True, 1.0),
    ("lipschitz_factor", 0.0, True, None),
    ("lower_factor", 0.0, True, None),
    ("tol", 0.0, False, None),
    ("collision_value", None, False, None),
    ("lower_floor", None, False, None),
    ("cap_slack", 1.0, False, None),
    ("nbr_radius_steps", 0.0, True, None),
    ("safety_radius", 0.0, False, None),
    ("collision_cone", 0.0, False, None),
    ("shield_inflation", 0.0, False, None),
    ("target_inflation", 0.0, False, None),
    ("merge_radius", 0.0, False, None),
    ("merge_cover", 0.0, False, 1.0),
)
#: Integer fields and their minimum.
_INT_FIELDS: tuple[tuple[str, int], ...] = (
    ("max_backups_per_step", 0),
    ("episode_backups", 0),
    ("shield_depth", 0),
    ("shield_nodes", 1),
    ("reach_depth", 0),
    ("reach_nodes", 1),
    ("hold_steps", 0),
    ("merge_after", 0),
    ("decision_interval", 1),
    ("escalate_after", 0),
    ("max_decision_interval", 1),
)
#: String fields and their allowed values.
_CHOICES: dict[str, tuple[str, ...]] = {
    "unit_stat": ("mean", "median", "p75", "p90", "max"),
    "deploy": ("lower", "optimistic", "sample"),
    "safety_rule": ("radius", "relative"),
}


@dataclass(frozen=True)
class CPaceConfig:
    """Settings of the SPT-CPACE learner (none is per task; validated at construction).

    Attributes:
        warmup_steps: Steps of random actions (at least; the warm-up ends at the first
            episode end after them) whose transitions set the feature units. ``None``: ``2 T``.
        warmup_switch: Probability per warm-up step of drawing a new random action (1: a
            fresh action every step).
        unit_stat: Statistic of ``|s'_k - s_k|`` per coordinate over the warm-up that is one
            feature unit (``"max"``: no step moves more than about one unit).
        lipschitz_factor: ``L = lipschitz_factor * (-ln gamma)`` (normalised value per L1
            feature unit) of the optimistic bound.
        lower_factor: ``L_lo = lower_factor * L`` of the pessimistic (deploy) values.
        tol: A backup re-queues the samples that bootstrap from a value only when it moves
            by more than ``tol`` (normalised value; 1 = reaching on this step).
        max_backups_per_step: Backups per environment step at most (the rest stays queued).
        episode_backups: Backups run at each episode end (0: none).
        collision_value: Pessimistic value of a transition that ended in a collision
            (normalised; deploy only, the training reward is Eq. 9 unchanged).
        lower_floor: Deploy on the pessimistic values where their best exceeds this floor
            (a continuation of known value nearby), else on the optimistic ones.
        cap_slack: The optimistic cap assumes per-step changes up to ``cap_slack`` times the
            largest seen so far (updated at episode ends when a larger one is seen).
        deploy: ``"lower"`` (pessimistic where known, default), ``"optimistic"`` (the
            optimistic values, as in training), ``"sample"`` (the sample values without
            the optimism bonus, minus ``L_lo`` times the distance).
        nbr_radius_steps: Neighbour radius ``R`` in mean per-step L1 displacements of the
            warm-up: a stored sample farther than ``R`` is no neighbour (only the caps bound
            the value there), which keeps each search to the ``3^d`` grid cells around a point.
        shield_depth: Deploy only actions after which some action sequence of
            ``shield_depth`` steps in all avoids the task's unsafe set under the learned
            one-step model (0: no shield). Needs an unsafe set of balls and boxes (or unions
            of them).
        shield_nodes: Expansion budget of the shield's search per action.
        shield_inflation: The shield counts a predicted state as unsafe within ``margin +
            shield_inflation * kappa * sqrt(sum dist^2)`` of the unsafe set: ``kappa`` the
            90th percentile of the model's leave-one-out error rates on the stored samples
            (raw L2 error per L1 feature unit), ``dist`` the distances to the samples the
            predictions of the path came from (0: the margin only). Where no action passes,
            the margin-only rule decides.
        target_inflation: The deploy look-aheads (reach, hold, claim check) count a
            predicted state as in the target only where it lies inside it by at least
            ``target_inflation * kappa * sqrt(sum dist^2)`` (the same ``kappa`` and
            ``dist``; 0: anywhere inside), so that a reach they promise survives the model's
            error instead of missing the target's edge.
        reach_depth: Deploy: where the learned one-step model says a sequence of at most
            ``reach_depth`` actions starting with ``b`` reaches the target in ``k`` steps
            (every predicted state before outside the unsafe set inflated as by the shield),
            the pessimistic value of ``b`` is at least ``gamma^(k - 1)``, the value of
            reaching on step ``k`` (0: off). Needs a target and an unsafe set of balls and
            boxes (or unions of them); off otherwise.
        reach_nodes: States the reach look-ahead keeps per step of its search at most.
        hold_steps: Deploy: the learned model holds each action ``b`` for up to
            ``hold_steps`` steps, and ``b``'s pessimistic value is raised to the best value
            of handing over to the pessimistic values after ``m`` of them,
            ``gamma^m max_b' ql(x_m, b')`` (``gamma^(m - 1)`` where ``x_m`` is in the
            target), the path outside the unsafe set inflated as by the shield (0: off).
            Applied only where it is worth at least one step of reach time more than the
            best pessimistic value. Needs the sets the reach look-ahead needs.
        check_claims: Deploy: a pessimistic value above ``gamma`` (reaching on this step)
            is capped at ``gamma max_b' ql(x_1, b')`` where the learned model's step ``x_1``
            of that action misses the target (here and at the hold's hand-over states).
        check_values: Deploy: every pessimistic value, not only the claims, is capped at
            ``gamma max_b' ql(x_1, b')`` (the value can be no better than that of the state
            the learned model predicts it leads to) where ``x_1`` misses the target; at
            the current state only (the hold's hand-over states keep the claim check).
        safety_radius: With ``> 0``, deploy avoids actions with a stored collision of that
            action near the state (see ``safety_rule``), unless every action has one.
        model_cap: Cap the optimistic ``Q(s, b)`` by ``gamma^h(s + delta_b)``, ``delta_b``
            the displacement of the nearest stored sample of ``b`` (directed optimism).
        collision_cone: With ``> 0``, every stored collision of action ``b`` caps the
            optimistic ``Q(s, b) <= collision_cone * L * d(s, collision)``.
        safety_rule: ``"relative"``: an action is avoided when its nearest collision is
            within ``safety_radius`` of its nearest sample's distance; ``"radius"``: within
            ``safety_radius`` of the state.
        merge_radius: A transition is not stored when a stored sample of the same action lies
            within ``merge_radius`` (L1, feature units) of its state, ended the same way, and
            moved by a displacement within ``merge_radius`` of its own: it would move no
            bound by more than ``L * merge_radius`` (the sweep budget of its step is spent as
            usual). Trajectories that revisit the same path then stop growing the sample set;
            0 stores every transition (saves of earlier versions load with 0).
        merge_after: Stored samples from which on the merge rule of ``merge_radius``
            applies with a radius of at least ``merge_cover * R``: a budget, as DGPQ's
            budgeted GP bounds its basis. Below it nothing changes (a run is bit for bit the
            run without it); past it the samples cover the visited states at that radius
            instead of accumulating, so a step's cost and the memory follow the covered
            region, not the step count.
        merge_cover: The covering radius past ``merge_after`` as a fraction of the
            neighbour radius ``R`` (0.05: half a mean warm-up step at ``nbr_radius_steps``
            10; L1, feature units): a merged transition would move no bound by more than
            ``L * merge_cover * R``. 0 stores every transition past ``merge_after`` too
            (saves of earlier versions load with 0).
        decision_interval: Environment steps per decision (``k``, an action repeat): the
            learner holds each action for ``k`` steps (fewer where the episode ends) and
            learns on the ``k``-step transitions with the reward's discount per step
            (a decision discounts by ``gamma^k``; its reward is the discounted sum of its
            steps). The learner's counts (``hold_steps``, ``reach_depth``, ``shield_depth``,
            the caps' steps) are then in decisions; the warm-up, the episode, its reach
            time and its safety stay in environment steps, and ``SPTCPace.predict``
            decides afresh at every step. Plants sampled finely for their dynamics (the
            fastest way to the target takes more than about 50 steps) explore and learn
            far better with the decision every few steps (Gymnasium's mountain car: 4).
            A transition cut short by the horizon or the training budget is not stored.
            1: a decision every step (saves of earlier versions load with 1). The
            starting interval: see ``escalate_after``.
        escalate_after: Environment steps at the current decision interval (its warm-up
            included) with no training episode having reached the target, after which (at
            the next episode end) the interval is multiplied by 4 (at most
            ``max_decision_interval``; never beyond) and learning starts afresh (a new
            warm-up; the shorter interval's samples are dropped, the step and episode
            counts go on): exploration that never finds the target one step at a time,
            because one step changes the state less than the values resolve (a car that
            must swing up a hill), is retried with held actions. Once an episode at an
            interval has reached the target (warm-up included) the interval stays. 0: never
            (saves of earlier versions load with 0).
        max_decision_interval: The largest interval ``escalate_after`` raises to.
    """

    warmup_steps: int | None = None
    warmup_switch: float = 1.0
    unit_stat: Literal["mean", "median", "p75", "p90", "max"] = "max"
    lipschitz_factor: float = 0.25
    lower_factor: float = 3.0
    tol: float = 0.01
    max_backups_per_step: int = 50
    episode_backups: int = 0
    collision_value: float = -1.0
    lower_floor: float = 0.0
    cap_slack: float = 1.5
    deploy: Literal["lower", "optimistic", "sample"] = "lower"
    nbr_radius_steps: float = 10.0
    shield_depth: int = 20
    shield_nodes: int = 500
    shield_inflation: float = 1.0
    target_inflation: float = 1.0
    reach_depth: int = 3
    reach_nodes: int = 1000
    hold_steps: int = 20
    check_claims: bool = True
    check_values: bool = True
    safety_radius: float = 0.0
    model_cap: bool = True
    collision_cone: float = 0.0
    safety_rule: Literal["radius", "relative"] = "relative"
    merge_radius: float = 0.0
    merge_after: int = 100_000
    merge_cover: float = 0.05
    decision_interval: int = 1
    escalate_after: int = 10_000
    max_decision_interval: int = 16

    def __post_init__(self) -> None:
        if self.warmup_steps is not None:
            object.__setattr__(self, "warmup_steps", integer(self.warmup_steps, "warmup_steps", 1))
        for name, lo, strict, hi in _REAL_FIELDS:
            self._check_real(name, lo, strict, hi)
        for name, minimum in _INT_FIELDS:
            object.__setattr__(self, name, integer(getattr(self, name), name, minimum))
        for name, choices in _CHOICES.items():
            value = getattr(self, name)
            if not isinstance(value, str) or value not in choices:
                allowed = ", ".join(repr(c) for c in choices[:-1]) + f" or {choices[-1]!r}"
                raise ConfigError(f"{name}: must be {allowed} (got {value!r})")
        for flag in ("model_cap", "check_claims", "check_values"):
            value = getattr(self, flag)
            if not isinstance(value, (bool, np.bool_)):
                raise ConfigError(f"{flag}: must be true or false (got {value!r})")
            object.__setattr__(self, flag, bool(value))

    def _check_real(self, name: str, lo: float | None, strict: bool, hi: float | None) -> None:
        """A finite real field within its bounds, stored as ``float``."""
        v = getattr(self, name)
        if not is_real(v):
            raise ConfigError(f"{name}: must be a finite real number (got {v!r})")
        x = finite_real(v, name)
        if lo is not None and (x <= lo if strict else x < lo):
            raise ConfigError(f"{name}: must be {'>' if strict else '>='} {lo} (got {v})")
        if hi is not None and x > hi:
            raise ConfigError(f"{name}: must be <= {hi} (got {v})")
        object.__setattr__(self, name, x)

    @classmethod
    def from_dict(cls, spec: dict[str, Any]) -> CPaceConfig:
        """Build from a mapping, rejecting unknown keys (one line naming them)."""
        if not isinstance(spec, dict):
            raise ConfigError(f"config: must be a mapping of settings (got {type(spec).__name__})")
        known = {f.name for f in fields(cls)}
        unknown = set(spec) - known
        if unknown:
            raise ConfigError(
                f"config: unknown keys {sorted(unknown)} for SPT-CPACE; allowed: {sorted(known)}"
            )
        return cls(**spec)


@dataclass(frozen=True)
class DerivedSettings:
    """Settings derived from the task and the warm-up (feature units unless stated).

    Attributes:
        offset: ``(d,)`` raw state -> features: ``(s - offset) * inv_unit`` (state units).
        inv_unit: ``(d,)`` features per state unit.
        unit: ``(d,)`` state units per feature unit (``1 / inv_unit``).
        tlo: ``(M, d)`` lower corners of the target's boxes (a Union's members separately).
        thi: ``(M, d)`` upper corners.
        L: Lipschitz constant of the optimistic values (normalised value per L1 unit).
        L_lo: Lipschitz constant of the pessimistic values.
        R: Neighbour radius (L1 feature units).
        warmup_samples: Transitions of the warm-up.
    """

    offset: FloatArray
    inv_unit: FloatArray
    unit: FloatArray
    tlo: FloatArray
    thi: FloatArray
    L: float
    L_lo: float
    R: float
    warmup_samples: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly record (floats round-trip exactly through JSON)."""
        return {
            "offset": self.offset.tolist(),
            "inv_unit": self.inv_unit.tolist(),
            "unit": self.unit.tolist(),
            "tlo": self.tlo.tolist(),
            "thi": self.thi.tolist(),
            "L": self.L,
            "L_lo": self.L_lo,
            "R": self.R,
            "warmup_samples": self.warmup_samples,
        }

    @classmethod
    def from_dict(cls, rec: dict[str, Any], d: int) -> DerivedSettings:
        """Inverse of :meth:`to_dict` for state dimension ``d``, checked.

        Raises:
            ConfigError: A missing, non-finite or ill-shaped entry (named).
        """
        arr: dict[str, FloatArray] = {}
        for name in ("offset", "inv_unit", "unit", "tlo", "thi"):
            a = np.asarray(rec[name], dtype=np.float64)
            two_d = name in ("tlo", "thi")
            ok = a.ndim == 2 and a.shape[1] == d and a.shape[0] >= 1 if two_d else a.shape == (d,)
            if not ok or not np.all(np.isfinite(a)):
                raise ConfigError(f"derived.{name}: must be a finite array with {d} columns")
            arr[name] = a
        if arr["tlo"].shape != arr["thi"].shape:
            raise ConfigError("derived.thi: must have the shape of derived.tlo")
        if not np.all(arr["inv_unit"] > 0):
            raise ConfigError("derived.inv_unit: must be > 0")
        scalars = {k: finite_real(rec[k], f"derived.{k}") for k in ("L", "L_lo", "R")}
        if min(scalars.values()) <= 0:
            raise ConfigError("derived.R: L, L_lo and R must be > 0")
        n = integer(rec["warmup_samples"], "derived.warmup_samples", 1)
        return cls(
            offset=arr["offset"],
            inv_unit=arr["inv_unit"],
            unit=arr["unit"],
            tlo=arr["tlo"],
            thi=arr["thi"],
            L=scalars["L"],
            L_lo=scalars["L_lo"],
            R=scalars["R"],
            warmup_samples=n,
        )


def target_boxes(target: StateSet) -> tuple[FloatArray, FloatArray]:
    """Bounding boxes ``(M, d)`` of the target's members (a Union's members separately)."""
    members = getattr(target, "members", None)
    if members:
        los, his = zip(*(target_boxes(m) for m in members), strict=True)
        return np.concatenate(los), np.concatenate(his)
    lo, hi = target.bounding_box()
    return np.asarray(lo, float)[None, :], np.asarray(hi, float)[None, :]


def unsafe_arrays(unsafe: StateSet, d: int) -> tuple[FloatArray, FloatArray] | None:
    """The unsafe set as balls ``(nb, d + 1)`` and boxes ``(nx, 2 d)`` (raw units).

    Returns ``None`` when it contains a set other than :class:`~spt_dgpq.sets.Ball`,
    :class:`~spt_dgpq.sets.Box` or a ``Union`` of them (the shield cannot use it).
    """
    balls: list[FloatArray] = []
    boxes: list[FloatArray] = []
    todo = [unsafe]
    while todo:
        s = todo.pop()
        members = getattr(s, "members", None)
        if members:
            todo.extend(reversed(members))
        elif isinstance(s, Ball):
            balls.append(np.concatenate([np.asarray(s.center, float), [float(s.radius)]]))
        elif isinstance(s, Box):
            boxes.append(np.concatenate([np.asarray(s.low, float), np.asarray(s.high, float)]))
        else:
            return None
    return np.array(balls).reshape(-1, d + 1), np.array(boxes).reshape(-1, 2 * d)


def _unit_stat(step: FloatArray, stat: str) -> FloatArray:
    """Per-coordinate statistic of the warm-up step sizes ``(n, d)``."""
    if stat == "mean":
        out: FloatArray = step.mean(axis=0)
    elif stat == "max":
        out = step.max(axis=0)
    elif stat == "p90":
        out = np.percentile(step, 90, axis=0)
    elif stat == "median":
        out = np.median(step, axis=0)
    else:
        out = np.percentile(step, 75, axis=0)
    return out


def derive_settings(
    task: ReachAvoidTask, S: FloatArray, S2: FloatArray, gamma: float, cfg: CPaceConfig
) -> DerivedSettings:
    """The task-dependent settings from the warm-up transitions.

    Args:
        task: The reach-avoid task (its initial set, target and horizon are used).
        S: Warm-up states ``(n, d)`` (state units).
        S2: Their successors ``(n, d)`` (non-finite rows are ignored).
        gamma: Discount of the SPT reward.
        cfg: The learner's settings.

    Returns:
        The derived settings. A coordinate that never moved gets one unit = its width over
        the characteristic box (initial set and target hull) divided by the horizon.
    """
    lo_i, hi_i = task.initial_set.bounding_box()
    lo_t, hi_t = task.target.bounding_box()
    lo = np.minimum(lo_i, lo_t)
    hi = np.maximum(hi_i, hi_t)
    width = np.maximum(hi - lo, 1e-9)
    ok = np.all(np.isfinite(S2), axis=1)
    if not np.any(ok):
        ok = np.ones(S.shape[0], bool)
        S2 = S
    step = np.abs(S2[ok] - S[ok])
    u = _unit_stat(step, cfg.unit_stat)
    floor = width / max(task.horizon, 1)
    u = np.where(u > 1e-6 * width, u, floor)
    inv = 1.0 / u
    tb_lo, tb_hi = target_boxes(task.target)
    L = cfg.lipschitz_factor * (-np.log(gamma))
    step_l1 = float(np.mean(np.sum(step * inv, axis=1)))
    if not step_l1 > 0.0:  # nothing moved in the warm-up: one unit per step
        step_l1 = 1.0
    return DerivedSettings(
        offset=np.asarray(lo, np.float64).copy(),
        inv_unit=inv,
        unit=u,
        tlo=(tb_lo - lo) * inv,
        thi=(tb_hi - lo) * inv,
        L=float(L),
        L_lo=float(cfg.lower_factor * L),
        R=float(cfg.nbr_radius_steps * step_l1),
        warmup_samples=int(S.shape[0]),
    )


def step_cost(d: int, n_actions: int) -> tuple[float, float]:
    """``(seconds, bytes)`` one training step costs early in training, about.

    Fitted within about 2x to steps measured on linear tasks (2-13-D, 2-10,000 actions, one
    core): the neighbour searches scan ``3^d`` cells of ``d`` coordinates, per action and
    for the reverse searches; every stored step keeps per-action arrays (56 bytes an action)
    and up to one hash key per action. Both grow slowly as the samples accumulate.
    """
    seconds = 8e-9 * 3.0**d * d * (n_actions + 4) + 3e-6 * n_actions + 5e-5
    nbytes = n_actions * (80.0 + 10.0 * d) + 48.0 * d + 200.0
    return seconds, nbytes


def check_size(d: int, n_actions: int) -> None:
    """Refuse a state of more than :data:`MAX_DIM` dimensions; warn where training is costly.

    The warning (a :class:`~spt_dgpq.learner.common.limits.CostWarning`) states the
    :func:`step_cost` estimate when a step would take more than ``SLOW_STEP_SECONDS`` or
    ``learn(REFERENCE_STEPS)`` more than ``LARGE_BYTES``.

    Raises:
        ConfigError: ``d > MAX_DIM``.
    """
    if d > MAX_DIM:
        raise ConfigError(
            f"env: SPT-CPACE supports states of at most {MAX_DIM} dimensions (got {d}): its "
            f"neighbour search scans the 3^d grid cells around a state, {3.0**d:.3g} at {d}-D "
            f"(0.5 s per training step at {MAX_DIM}-D, 3x more per dimension); use SPT-DGPQ"
        )
    seconds, nbytes = step_cost(d, n_actions)
    if seconds > SLOW_STEP_SECONDS or nbytes * REFERENCE_STEPS > LARGE_BYTES:
        warn_cost(
            f"SPT-CPACE: a {d}-D state with {n_actions} actions costs about "
            f"{format_seconds(seconds)} and {format_bytes(nbytes)} per training step "
            f"(learn({REFERENCE_STEPS:_}): about {format_seconds(seconds * REFERENCE_STEPS)} "
            f"and {format_bytes(nbytes * REFERENCE_STEPS)}); fewer state dimensions or actions "
            "cost less",
            stacklevel=3,
        )
