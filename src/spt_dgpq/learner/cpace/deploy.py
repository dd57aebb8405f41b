"""Deploy-time shield of :class:`~spt_dgpq.learner.cpace.agent.SPTCPace`: its rule and error rate.

The compiled search is :mod:`~spt_dgpq.learner.cpace.kernels.shield`; this module decides how it
is run: first with the unsafe set inflated by the model's measured error (``kappa``, see
:func:`model_error_rate`, times ``shield_inflation``), then, where that allows no action,
with the safety margin only (and where that allows none either, not at all).
:func:`greedy_shielded` gives :meth:`~spt_dgpq.learner.cpace.agent.SPTCPace.predict`'s
deterministic action while usually searching for one action only.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from spt_dgpq._checks import FloatArray, IntArray
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.cpace.config import CPaceConfig, DerivedSettings
from spt_dgpq.learner.cpace.kernels import reach as _cpace_reach
from spt_dgpq.learner.cpace.kernels import shield as _cpace_shield
from spt_dgpq.learner.cpace.kernels import sweep as _ck
from spt_dgpq.learner.cpace.kernels.grid import P_R

__all__ = [
    "ERROR_QUANTILE",
    "ERROR_SAMPLES",
    "REACH_TIE",
    "SLOPE_GAIN",
    "DeployState",
    "greedy_shielded",
    "model_error_rate",
    "policy_values",
    "reach_lower",
    "shield_mask",
]

#: Quantile of the leave-one-out error rates that is ``kappa``.
ERROR_QUANTILE = 0.9
#: The reach look-ahead's values of actions that reach in equally many steps differ by this.
REACH_TIE = 1e-12
#: About this many evenly spaced stored samples are measured.
ERROR_SAMPLES = 4000
#: The model's slope term is kept where it cuts both the median and the :data:`ERROR_QUANTILE`
#: quantile of the leave-one-out error rates to at most this fraction of the displacement's
#: alone: an order of magnitude over most of the samples, dynamics close to affine per
#: action. (DEV training seeds, 40,000 steps, median / quantile ratio: the DC motor, the double
#: integrator and the two masses <= 0.0007 / 0.0022; the aircraft 0.04-0.05 / 0.23-0.33; the
#: pendulum 0.45-0.54 / 0.41-0.46; the Dubins car 0.47-0.63 / 0.58-0.75; the union point 1,
#: its displacement being constant.)
SLOPE_GAIN = 0.1


class DeployState(Protocol):
    """What the deploy rules read from an SPT-CPACE agent (:class:`~.agent.SPTCPace`)."""

    config: CPaceConfig
    settings: DerivedSettings | None
    inner: ReachAvoidEnv
    par: FloatArray
    n: int
    n_actions: int
    dim: int
    gamma: float
    buffers: dict[str, np.ndarray]
    _unsafe: tuple[FloatArray, FloatArray] | None
    _reach_sets: Any
    _kappa: tuple[int, float, np.ndarray] | None
    _last_d: FloatArray
    _last_dc: FloatArray

    @property
    def _fb(self) -> tuple[FloatArray, IntArray, np.ndarray, IntArray]:
        """The kernels' float, int, bool and meta buffers."""

    def features(self, obs: ArrayLike) -> FloatArray:
        """Learner features of observations."""

    def values(self, obs: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Optimistic and pessimistic values."""


def _run(agent: DeployState, x: FloatArray, kappa: float, only: int, ok: IntArray) -> None:
    """One run of the compiled search at features ``x`` into ``ok`` (``only``: one action)."""
    st = agent.settings
    unsafe = agent._unsafe
    assert st is not None and unsafe is not None
    cfg = agent.config
    _cpace_shield.shield(
        *agent._fb,
        agent.par,
        x,
        int(cfg.shield_depth),
        unsafe[0],
        unsafe[1],
        float(agent.inner.task.safety_margin),
        st.offset,
        st.unit,
        ok,
        int(cfg.shield_nodes),
        float(kappa),
        int(only),
    )


def _kappas(agent: DeployState) -> tuple[float, ...]:
    """The inflations tried in turn: the measured one (if any), then the margin only."""
    kappa = agent.config.shield_inflation * model_error_rate(agent)
    return (kappa, 0.0) if kappa > 0 else (0.0,)


def _clearest(agent: DeployState, x: FloatArray, ok: IntArray, kappa: float) -> IntArray:
    """The one-hot choice, of the actions ``ok`` allows, that clears the unsafe set most.

    Cleared by the most error bounds: ``(sdist(x_1) - margin) / (kappa dist)``, ``x_1`` the
    model's next state (the nearest sample's displacement, ``dist`` away); an action never
    tried near ``x`` counts as clearest (nothing known against it). The fallback where the
    inflated rule allows no action: the value-greedy choice there took the step that
    grazed the unsafe set closest (a DEV collision).
    """
    st = agent.settings
    unsafe = agent._unsafe
    assert st is not None and unsafe is not None
    G, H = _ck.views(*agent._fb)
    X = G.X
    margin = float(agent.inner.task.safety_margin)
    best, score = -1, -np.inf
    for b in np.flatnonzero(ok):
        k, dist = _ck.nearest(X, H, x, int(b), float(agent.par[P_R]), -1)
        if k < 0:
            z = np.inf  # never tried near here: nothing known against it
        else:
            xr = np.empty(x.shape[0])
            _cpace_shield._model_step(G, x, k, st.offset, st.unit, xr)  # the rules' model step
            clear = float(_cpace_shield._sdist(xr, unsafe[0], unsafe[1])) - margin
            z = clear / (kappa * dist) if kappa * dist > 0 else np.inf
        if z > score:
            best, score = int(b), z
    out = np.zeros_like(ok)
    if best >= 0:
        out[best] = 1
    return out


def reach_lower(agent: DeployState, x: FloatArray, ol: FloatArray) -> FloatArray:
    """The pessimistic values ``ol`` ``(A,)`` checked by the model and raised by its look-aheads.

    Claims (``check_claims``): a value above ``gamma`` claims reaching the target on this
    step; where the model's step of that action misses the target it is capped at
    ``gamma max_b' ql(x_1, b')`` (:func:`~spt_dgpq.learner.cpace.kernels.reach.next_lower`);
    with ``check_values`` every value is capped so. "In the target" means, in all three
    rules, inside it by the predicted path's error bound times ``target_inflation``
    (``kappa_t sqrt(sum dist^2)``), so that a promised reach survives the model's error
    (a near miss at the target's edge costs the episode where the dynamics carry the state
    away from it: the DEV pendulum's time-outs). Reach: where the learned model reaches the
    target in ``k <= reach_depth`` steps starting with action ``b``
    (:func:`~spt_dgpq.learner.cpace.kernels.reach.reach_depths`, with
    the path's predicted states outside the unsafe set inflated by the shield's measured
    ``kappa``; a step modelled by a stored collision only where its prediction clears that
    set by the step's own length), ``b``'s value is at least
    ``gamma^(k - 1)``. Hold: ``b``'s value is raised to that of holding it for
    ``m <= hold_steps`` model steps and handing over to the (claim-checked) pessimistic
    values there (:func:`~spt_dgpq.learner.cpace.kernels.reach.hold_values`, same path rules),
    where that is worth at least one step of reach time more than the best value so far
    (``held * gamma > max(out)``). ``ol`` itself where all four are off, for
    ``deploy="optimistic"``, sets they cannot represent and before the warm-up has ended.
    """
    cfg = agent.config
    sets = agent._reach_sets
    st = agent.settings
    off = (
        cfg.reach_depth == 0
        and cfg.hold_steps == 0
        and not cfg.check_claims
        and not cfg.check_values
    )
    if off or cfg.deploy == "optimistic" or sets is None or st is None or agent.n == 0:
        return ol
    kappa = _kappas(agent)[0]
    kappa_t = cfg.target_inflation * model_error_rate(agent)
    out: FloatArray = ol.copy()
    if cfg.check_values or (cfg.check_claims and (out > agent.gamma).any()):
        cap = np.empty(agent.n_actions)
        _cpace_reach.next_lower(*agent._fb, agent.par, x, kappa_t, sets[0], st.offset, st.unit, cap)
        if cfg.check_values:
            out = np.minimum(out, cap)
        else:
            out = np.where(out > agent.gamma, np.minimum(out, cap), out)
    if cfg.reach_depth > 0:
        out = _raise_by_reach(agent, x, out, kappa, kappa_t)
    if cfg.hold_steps > 0:
        out = _raise_by_hold(agent, x, out, kappa, kappa_t)
    return out


def _raise_by_reach(
    agent: DeployState, x: FloatArray, out: FloatArray, kappa: float, kappa_t: float
) -> FloatArray:
    """:func:`reach_lower`'s reach rule: ``out`` raised in place where the model reaches."""
    cfg = agent.config
    sets = agent._reach_sets
    st = agent.settings
    assert st is not None
    margin = float(agent.inner.task.safety_margin)
    steps = np.zeros(agent.n_actions, np.int64)
    inside = np.empty(agent.n_actions)
    _cpace_reach.reach_depths(
        *agent._fb,
        agent.par,
        x,
        int(cfg.reach_depth),
        sets[0],
        sets[1],
        margin,
        kappa,
        kappa_t,
        st.offset,
        st.unit,
        int(cfg.reach_nodes),
        steps,
        inside,
    )
    # Ties between raised actions go to the one whose predicted state lies deepest in the
    # target (the most robust to model error): each later one in that order is one
    # REACH_TIE lower.
    order = np.lexsort((inside, steps))
    rank = 0
    for b in order:
        if steps[b] == 0:
            continue
        v = agent.gamma ** (steps[b] - 1.0) - REACH_TIE * rank
        if v > out[b]:
            out[b] = v
            rank += 1
    return out


def _raise_by_hold(
    agent: DeployState, x: FloatArray, out: FloatArray, kappa: float, kappa_t: float
) -> FloatArray:
    """:func:`reach_lower`'s hold rule: ``out`` raised where holding an action gains a step."""
    cfg = agent.config
    sets = agent._reach_sets
    st = agent.settings
    assert st is not None
    margin = float(agent.inner.task.safety_margin)
    held = np.empty(agent.n_actions)
    # only a hold above max(out) / gamma changes out (below); a hair lower, as that rule rounds
    need = float(out.max()) / agent.gamma
    need -= 1e-9 * abs(need)
    vtop = float(agent.buffers["q" if cfg.deploy == "sample" else "ql"][: agent.n].max())
    _cpace_reach.hold_values(
        *agent._fb,
        agent.par,
        x,
        int(cfg.hold_steps),
        int(cfg.reach_depth),
        sets[0],
        sets[1],
        margin,
        kappa,
        kappa_t,
        float(cfg.lower_floor),
        st.offset,
        st.unit,
        need,
        vtop,
        held,
    )
    # A hold overrides the demonstrated values only where it promises to reach at least
    # one step sooner than the best of them: smaller gains are within the model's noise
    # (on the DEV pendulum, taking every gain cost 1 % success in near misses).
    out = np.where(held * agent.gamma > out.max(), np.maximum(out, held), out)
    return out


def shield_mask(agent: DeployState, x: FloatArray) -> IntArray:
    """``(A,)`` 1 where the shield allows an action at features ``x``, else 0.

    The inflated rule decides; where it allows no action, the margin-only rule does (all
    zeros: neither allows any).
    """
    ok = np.zeros(agent.n_actions, np.int64)
    kappas = _kappas(agent)
    for kappa in kappas:
        _run(agent, x, kappa, -1, ok)
        if ok.any():
            if kappa == 0.0 and kappas[0] > 0.0:
                return _clearest(agent, x, ok, kappas[0])
            break
    return ok


def greedy_shielded(agent: DeployState, observation: FloatArray) -> int:
    """The deterministic greedy action on ``policy_values``, testing one action at a time.

    The same action as ``argmax`` (ties to the lower index) of
    :meth:`~spt_dgpq.learner.cpace.agent.SPTCPace.policy_values` without ``safety_radius``:
    candidates are tried in the order that choice ranks them (those with a pessimistic value
    above ``lower_floor`` by it, then the rest by the optimistic value), so the first one the
    shield allows is the answer and usually only one action is searched.
    """
    oq, ol = agent.values(observation)
    cfg = agent.config
    x = agent.features(observation)
    ol = reach_lower(agent, x, ol)
    known: list[int] = []
    if cfg.deploy in ("lower", "sample"):
        known = [int(b) for b in np.argsort(-ol, kind="stable") if ol[b] > cfg.lower_floor]
    rest = [int(b) for b in np.argsort(-oq, kind="stable") if int(b) not in known]
    ok = np.zeros(agent.n_actions, np.int64)
    kappas = _kappas(agent)
    for kappa in kappas:
        if kappa == 0.0 and kappas[0] > 0.0:  # the inflated rule allows none
            _run(agent, x, 0.0, -1, ok)
            if ok.any():
                return int(np.flatnonzero(_clearest(agent, x, ok, kappas[0]))[0])
            break
        for b in known + rest:
            _run(agent, x, kappa, b, ok)
            if ok[b]:
                return b
    v = ol if known else oq  # no action allowed: the unshielded greedy choice
    return int(np.flatnonzero(v >= v.max())[0])


def _fit_slopes(agent: DeployState) -> FloatArray:
    """``J`` ``(A, d, d)``: per action, the least-squares slope of ``y - x`` in the features.

    Over the stored samples of the action that did not end abnormally (an action with fewer
    than ``2 (d + 1)`` of them gets 0); ``J[b, t, u]`` is the change of the ``t``-th
    displacement per unit of feature ``u``.
    """
    d, A = agent.dim, agent.n_actions
    sums = np.empty((A, d + 1, 2 * d + 1))
    _cpace_shield.gram_sums(*agent._fb, agent.n, sums)
    J = np.zeros((A, d, d))
    for b in range(A):
        o = sums[b]
        cnt = o[d, 2 * d]
        if cnt < 2 * (d + 1):
            continue
        W, *_ = np.linalg.lstsq(o[:d, :d], o[:d, d : 2 * d], rcond=None)
        J[b] = W.T
    return J


def _rates(agent: DeployState, n: int) -> FloatArray:
    st = agent.settings
    assert st is not None
    stride = max(1, -(-n // ERROR_SAMPLES))
    rates = np.empty(-(-n // stride))
    _cpace_shield.error_rates(*agent._fb, agent.par, n, stride, st.unit, rates)
    out: FloatArray = rates[np.isfinite(rates)]
    return out


def model_error_rate(agent: DeployState) -> float:
    """``kappa``: the 90th percentile of the one-step model's leave-one-out error rates.

    Measured on (about :data:`ERROR_SAMPLES` evenly spaced) stored samples: the raw L2 error
    of predicting a sample's successor by the displacement of the nearest other sample of
    its action, per L1 feature unit of their distance (raw state units per feature unit).
    First the model itself is chosen: the per-action slopes (:func:`_fit_slopes`) are
    written into the buffers and switched on where they cut the median and the
    :data:`ERROR_QUANTILE` quantile of those rates to at most :data:`SLOPE_GAIN` of the
    displacement's alone, else left off (the model is then the displacement alone, bit for
    bit as without them). Cached on the agent until a sample is added or the
    buffers are reallocated. 0 before the warm-up has ended or without any measurable pair.
    """
    st = agent.settings
    n = agent.n
    if st is None or n < 2:
        return 0.0
    fb = agent.buffers["fb"]
    cached = agent._kappa
    if cached is not None and cached[0] == n and cached[2] is fb:
        return cached[1]
    G, _ = _ck.views_py(*agent._fb)
    slope, on = G.slope, G.slope_on
    on[0] = 0.0
    slope[:] = 0.0
    plain = _rates(agent, n)
    slope[:] = _fit_slopes(agent)
    on[0] = 1.0
    sloped = _rates(agent, n)
    gain = bool(plain.size and sloped.size)
    for q in (0.5, ERROR_QUANTILE):
        gain = gain and float(np.quantile(sloped, q)) <= SLOPE_GAIN * float(np.quantile(plain, q))
    if not gain:
        on[0] = 0.0
        slope[:] = 0.0
        sloped = plain
    kappa = float(np.quantile(sloped, ERROR_QUANTILE)) if sloped.size else 0.0
    agent._kappa = (n, kappa, fb)
    return kappa


def policy_values(agent: DeployState, obs: FloatArray) -> FloatArray:
    """:meth:`~spt_dgpq.learner.cpace.agent.SPTCPace.policy_values` at one observation."""
    oq, ol = agent.values(obs)
    cfg = agent.config
    if agent.n:
        ol = reach_lower(agent, agent.features(obs), ol)
    if cfg.shield_depth > 0 and agent.n:
        ok = shield_mask(agent, agent.features(obs))
        if ok.any():
            ol = np.where(ok, ol, _ck.NEG)
            oq = np.where(ok, oq, _ck.NEG)
    if cfg.safety_radius > 0 and agent.n:
        near, near_c = agent._last_d, agent._last_dc
        if cfg.safety_rule == "relative":
            bad = near_c <= near + cfg.safety_radius
        else:
            bad = near_c <= cfg.safety_radius
        if bad.all():
            bad = near_c < near_c.max()  # keep the farthest from collisions
        ol = np.where(bad, _ck.NEG, ol)
        oq = np.where(bad, _ck.NEG, oq)
    if cfg.deploy in ("lower", "sample") and ol.max() > cfg.lower_floor:
        return ol
    return oq
