"""The paper's PAC reach-time bounds: the ``r_max`` condition (Eq. 8) and ``eps_rec`` (Eq. 12).

Notation (paper §V-A): ``gamma`` in (0, 1) is the discount factor, ``T`` the maximum tolerable
reaching time in control steps, ``d_max`` the largest distance from a state to the target
(``-d_max <= r_t <= 0`` before reaching, Eq. 9) and ``r_max`` the terminal reward paid when
the target is reached. With ``S_T = sum_{t=0}^{T} gamma^t``:

* Eq. 8 (repeated in Eq. 9) requires ``r_max >= d_max * S_T / gamma^T``. The paper uses it to
  prove Lemma 1 (Eqs. 10-11: a policy that reaches earlier has a value at least as high), but
  it is not sufficient for that (see the last paragraph).
* Lemma 2, Eq. 12: if ``v*(s0) - v^pi(s0) <= eps`` then the extra reaching time is at most
  ``eps_rec = log_gamma(1 - (eps + d_max * S_T) / (gamma^T * r_max))``. Eq. 13 derives it from
  ``gamma^{t*} (1 - gamma^Dt) r_max <= eps + d_max * S_T`` with ``t* <= T``.

The log's argument is positive only if ``r_max > (eps + d_max * S_T) / gamma^T``. That is
stricter than Eq. 8 by ``eps / gamma^T``. If the argument is ``<= 0``, the inequality
``gamma^Dt >= 1 - ...`` holds for every ``Dt``, so Lemma 2 gives no finite bound. In that case
:func:`eps_rec` returns ``math.inf`` (never NaN) and :func:`eps_rec_report` says why.

Checked against the paper (all computed by this module):

* Worked example (§V-A): ``eps = 0.1``, ``gamma = 0.95``, ``T = 100``, ``d_max = 10`` give
  ``S_T = 19.88751`` and ``gamma^T = 0.00592053``, so the Eq. 8 bound is ``r_max >= 33590.76``.
  The paper prints 33590.8, which is reproduced with the reading used here (the sum runs from
  ``t = 0`` to ``T`` inclusive, divided by ``gamma^T``). With ``r_max = 1e5``,
  ``eps_rec = 7.9852``; the paper prints 7.99. Both match.
* Case study (§VI-F): ``r_max = 20``, ``d_max = 1.5``, ``T = 30``, ``gamma = 0.95``
  (``eps`` = 0.05 from §VI-C, or 0.1). The paper claims ``eps_rec ~= 1.2``. This is not what
  Eq. 12 gives. ``S_30 = 15.92186``, ``gamma^30 = 0.214639`` and ``d_max * S_30 = 23.8828``,
  so the Eq. 8 lower bound is ``r_max >= 111.2697``, and ``r_max = 20`` is 5.6 times too
  small. The log argument is ``1 - (0.05 + 23.8828) / (0.214639 * 20) = 1 - 23.9328 / 4.29278
  = -4.5751`` (``-4.5868`` for ``eps = 0.1``). It is ``<= 0``, so the bound is **vacuous**:
  :func:`eps_rec` returns ``inf``. Lemma 1 is not guaranteed at ``r_max = 20`` either.
  For ``eps_rec <= 1.2`` one needs ``r_max >= 1867.8`` (``eps = 0.05``; 1871.7 for
  ``eps = 0.1``); for ``eps_rec <= 2`` one needs ``r_max >= 1143.6`` (1146.0), see
  :func:`r_max_for_eps_rec`. A few misreadings were tried (``eps = 0.05``) and none gives 1.2.
  Dropping ``gamma^T`` still gives a negative argument (-0.197). Dropping the sum (``d_max``
  instead of ``d_max * S_T``) gives 8.73. Dropping both gives 1.57. Dropping ``d_max * S_T``
  entirely gives 0.23.

A bound ``eps_rec >= T`` is finite but says nothing, since reach times lie in ``{0..T}``.

**Eq. 8 does not imply Lemma 1.** Eq. 11 bounds ``gamma^{t1} - gamma^{t2}`` from below by
``gamma^T`` for ``t1 < t2 <= T``. The true minimum is ``gamma^{T-1} (1 - gamma)``, reached at
``t1 = T-1``, ``t2 = T``. Take rewards in ``[-d_max, 0]``, with the early policy at ``-d_max``
throughout and the late one near 0. Then earlier reaching is guaranteed to give a value at least
as high iff ``r_max >= d_max (gamma^{1-T} - 1) / (1 - gamma)^2`` (strict ``>`` for the converse
direction of Eq. 10), see :func:`r_max_monotonicity_bound`. Example: for ``gamma = 0.95``,
``T = 100``, ``d_max = 10`` this is 637834.5, 19 times Eq. 8's 33590.8, and the paper's choice
``r_max = 1e5`` falls short. Reaching at ``t = 99`` with rewards ``-10`` is worth
``0.95^99 * 1e5 - 10 * S_98 = 424.46``, while reaching at ``t = 100`` with rewards ~0 is worth
``0.95^100 * 1e5 = 592.05``. For the case study (``T = 30``, ``d_max = 1.5``) the condition is
``r_max >= 2055.6``. Lemma 2's algebra (Eq. 13) does not use Lemma 1. So :func:`eps_rec` still
bounds the delay relative to the *value*-optimal policy ``pi*``. Without Lemma 1, however,
``pi*`` need not be time-optimal. Applied with ``eps = 0`` to (time-optimal, ``pi*``), Eq. 13
bounds that extra gap by ``eps_rec(0, ...)``.
"""

from __future__ import annotations

import math
import operator
import sys
from dataclasses import dataclass

from spt_dgpq._errors import ConfigError

__all__ = [
    "BoundReport",
    "discounted_horizon_sum",
    "eps_rec",
    "eps_rec_report",
    "format_log10",
    "log10_r_max_lower_bound",
    "log10_r_max_monotonicity_bound",
    "r_max_for_eps_rec",
    "r_max_lower_bound",
    "r_max_monotonicity_bound",
]

_EXP_MAX = 709.0  # math.exp overflows above ~709.78


# --------------------------------------------------------------------------- validation


def _real(value: object, field: str) -> float:
    if isinstance(value, (bool, str, bytes)):
        raise ConfigError(f"{field}: must be a finite real number (got {value!r})")
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"{field}: must be a finite real number (got {value!r})") from None
    if not math.isfinite(out):
        raise ConfigError(f"{field}: must be finite (got {out}); pass a finite real number")
    return out


def _gamma(gamma: object) -> float:
    g = _real(gamma, "gamma")
    if not 0.0 < g < 1.0:
        raise ConfigError(f"gamma: must lie in (0, 1) (got {g}); pass a discount factor < 1")
    return g


def _horizon(T: object) -> int:
    if isinstance(T, bool):
        raise ConfigError(f"T: must be an integer >= 1 (got {T!r})")
    try:
        t = operator.index(T)  # type: ignore[arg-type]
    except TypeError:
        raise ConfigError(
            f"T: must be an integer >= 1 (got {T!r}); pass the horizon in control steps"
        ) from None
    if t < 1:
        raise ConfigError(f"T: must be an integer >= 1 (got {t}); pass the horizon in steps")
    return int(t)


def _positive(value: object, field: str, hint: str) -> float:
    x = _real(value, field)
    if x <= 0.0:
        raise ConfigError(f"{field}: must be > 0 (got {x}); {hint}")
    return x


def _eps(eps: object) -> float:
    x = _real(eps, "eps")
    if x < 0.0:
        raise ConfigError(f"eps: must be >= 0 (got {x}); pass the PAC value error")
    return x


def _over_gamma_pow(x: float, gamma: float, T: int, divisor: float = 1.0) -> float:
    """``x / divisor / gamma^T`` for ``x, divisor > 0``; ``inf`` beyond the float range.

    Computed directly when ``gamma^-T`` is representable and ``x / divisor`` is a normal float
    (so the paper's numbers are reproduced to the last digit), else in log space (no
    OverflowError, no ``0 * inf = NaN``).
    """
    exponent = -T * math.log(gamma)
    q = x / divisor
    if exponent <= _EXP_MAX and sys.float_info.min <= q < math.inf:
        return q * math.exp(exponent)
    log_out = math.log(x) - math.log(divisor) + exponent
    return math.inf if log_out > _EXP_MAX else math.exp(log_out)


# --------------------------------------------------------------------------- bounds


def discounted_horizon_sum(gamma: float, T: int) -> float:
    """The discounted horizon sum ``S_T = sum_{t=0}^{T} gamma^t`` of Eqs. 8, 11-13.

    Computed in closed form, ``(1 - gamma^{T+1}) / (1 - gamma)``, via ``expm1`` so it stays
    accurate for ``gamma`` close to 1.

    Args:
        gamma: Discount factor in (0, 1).
        T: Horizon (maximum tolerable reaching time) in steps, integer ``>= 1``.

    Returns:
        ``S_T`` (dimensionless), in ``[1, 1/(1-gamma))``.

    Raises:
        ConfigError: If ``gamma`` or ``T`` is invalid.
    """
    g, t = _gamma(gamma), _horizon(T)
    return -math.expm1((t + 1) * math.log(g)) / (1.0 - g)


def r_max_lower_bound(d_max: float, gamma: float, T: int) -> float:
    """The smallest terminal reward allowed by Eq. 8: ``d_max * S_T / gamma^T``.

    Args:
        d_max: Largest distance from a state to the target (reward units per step), ``> 0``.
        gamma: Discount factor in (0, 1).
        T: Horizon in steps, integer ``>= 1``.

    Returns:
        The lower bound on ``r_max`` (reward units); ``inf`` if ``gamma^-T`` overflows.

    Raises:
        ConfigError: If an argument is invalid.
    """
    d = _positive(d_max, "d_max", "pass the largest distance to the target")
    s = discounted_horizon_sum(gamma, T)
    return _over_gamma_pow(d * s, _gamma(gamma), _horizon(T))


def log10_r_max_lower_bound(d_max: float, gamma: float, T: int) -> float:
    """``log10`` of :func:`r_max_lower_bound`, finite where the bound itself overflows.

    For long horizons ``gamma^-T`` exceeds the float range (``T = 100000``, ``gamma = 0.95``:
    the bound is about ``2e2230``); its logarithm is exact to rounding.

    Raises:
        ConfigError: If an argument is invalid.
    """
    d = _positive(d_max, "d_max", "pass the largest distance to the target")
    g, t = _gamma(gamma), _horizon(T)
    s = discounted_horizon_sum(g, t)
    return (math.log(d) + math.log(s) - t * math.log(g)) / math.log(10.0)


def log10_r_max_monotonicity_bound(d_max: float, gamma: float, T: int) -> float:
    """``log10`` of :func:`r_max_monotonicity_bound` (``-inf`` for ``T = 1``, where it is 0).

    Raises:
        ConfigError: If an argument is invalid.
    """
    d = _positive(d_max, "d_max", "pass the largest distance to the target")
    g, t = _gamma(gamma), _horizon(T)
    exponent = (t - 1) * -math.log(g)
    if exponent == 0.0:
        return -math.inf
    # log(expm1(e)) = e + log1p(-exp(-e)), without overflow for large e
    log_gap = (
        math.log(math.expm1(exponent))
        if exponent < 1.0
        else exponent + math.log1p(-math.exp(-exponent))
    )
    return (math.log(d) + log_gap - 2.0 * math.log1p(-g)) / math.log(10.0)


def format_log10(value: float) -> str:
    """``10**value`` in scientific notation (``"2.00417e+2230"``), for values beyond floats."""
    if not math.isfinite(value):
        return "0" if value == -math.inf else "inf"
    exponent = math.floor(value)
    mantissa = 10.0 ** (value - exponent)
    if round(mantissa, 5) >= 10.0:
        mantissa, exponent = mantissa / 10.0, exponent + 1
    return f"{mantissa:.6g}e{exponent:+d}"


def r_max_monotonicity_bound(d_max: float, gamma: float, T: int) -> float:
    """The smallest ``r_max`` for which Lemma 1 (Eq. 10) really holds.

    The bound is ``d_max * (gamma^{1-T} - 1) / (1 - gamma)^2``.

    For reach times ``0 <= t1 < t2 <= T`` and rewards in ``[-d_max, 0]``, the value gap is at
    least ``gamma^{t1} (1 - gamma) r_max - d_max (1 - gamma^{t1}) / (1 - gamma)``. Its worst
    case is ``t1 = T - 1``, which gives this bound; it is attained, so the bound is tight. It
    exceeds Eq. 8's :func:`r_max_lower_bound` by a factor of about ``1 / (1 - gamma)``. See the
    module docstring.

    Args:
        d_max: Largest distance to the target (reward units per step), ``> 0``.
        gamma: Discount factor in (0, 1).
        T: Horizon in steps, integer ``>= 1``.

    Returns:
        The bound (reward units): ``v`` is non-increasing in the reach time iff
        ``r_max >= bound``, and strictly decreasing if ``r_max > bound``. Returns ``inf`` if it
        overflows and ``0.0`` for ``T = 1``.

    Raises:
        ConfigError: If an argument is invalid.
    """
    d = _positive(d_max, "d_max", "pass the largest distance to the target")
    g, t = _gamma(gamma), _horizon(T)
    # gamma^{1-T} - 1 = expm1((T-1) * -log(gamma)), accurate for small (T-1)(1-gamma).
    exponent = (t - 1) * -math.log(g)
    if exponent > _EXP_MAX:
        return _over_gamma_pow(d, g, t - 1, divisor=(1.0 - g) ** 2)
    return d * math.expm1(exponent) / (1.0 - g) ** 2


def _ratio(eps: float, gamma: float, T: int, d_max: float, r_max: float) -> float:
    """Eq. 12's ``(eps + d_max S_T) / (gamma^T r_max)``; the log argument is ``1 - ratio``."""
    numer = eps + d_max * discounted_horizon_sum(gamma, T)
    return _over_gamma_pow(numer, gamma, T, divisor=r_max)


def eps_rec(eps: float, gamma: float, T: int, d_max: float, r_max: float) -> float:
    """PAC reach-time gap of Lemma 2 (Eq. 12).

    ``eps_rec = log_gamma(1 - (eps + d_max * S_T) / (gamma^T * r_max))``. If
    ``v* - v^pi <= eps``, the policy reaches the target at most ``eps_rec`` steps later than the
    value-optimal policy ``pi*`` (Eq. 13). ``pi*`` is also time-optimal only if Lemma 1 holds,
    i.e. ``r_max >= r_max_monotonicity_bound(d_max, gamma, T)``; Eq. 8 is not enough.

    Args:
        eps: Value error of the PAC-MDP guarantee (value units), ``>= 0``.
        gamma: Discount factor in (0, 1).
        T: Horizon in steps, integer ``>= 1``.
        d_max: Largest distance to the target (reward units per step), ``> 0``.
        r_max: Terminal reward upon reaching (reward units), ``> 0``.

    Returns:
        ``eps_rec`` in steps, a float ``>= 0`` (``0.0`` only if the ratio underflows). It is
        ``math.inf`` when the log's argument is ``<= 0``, i.e.
        ``r_max <= (eps + d_max * S_T) / gamma^T``; Lemma 2 is then vacuous. Never NaN.

    Raises:
        ConfigError: If an argument is invalid.
    """
    e = _eps(eps)
    g, t = _gamma(gamma), _horizon(T)
    d = _positive(d_max, "d_max", "pass the largest distance to the target")
    r = _positive(r_max, "r_max", "pass the terminal reward for reaching the target")
    ratio = _ratio(e, g, t, d, r)
    if not ratio < 1.0:  # log argument 1 - ratio <= 0
        return math.inf
    return math.log1p(-ratio) / math.log(g)


def r_max_for_eps_rec(target: float, eps: float, gamma: float, T: int, d_max: float) -> float:
    """The smallest ``r_max`` with ``eps_rec(eps, gamma, T, d_max, r_max) <= target`` (Eq. 12).

    Solving Eq. 12 for ``r_max`` gives ``(eps + d_max * S_T) / (gamma^T * (1 - gamma^target))``.

    Args:
        target: Wanted reach-time gap in steps, ``> 0``.
        eps: Value error, ``>= 0``.
        gamma: Discount factor in (0, 1).
        T: Horizon in steps, integer ``>= 1``.
        d_max: Largest distance to the target, ``> 0``.

    Returns:
        The required terminal reward (reward units); ``inf`` if ``gamma^-T`` overflows.

    Raises:
        ConfigError: If an argument is invalid.
    """
    k = _positive(target, "target", "pass the wanted reach-time gap in steps")
    e = _eps(eps)
    g, t = _gamma(gamma), _horizon(T)
    d = _positive(d_max, "d_max", "pass the largest distance to the target")
    numer = e + d * discounted_horizon_sum(g, t)
    return _over_gamma_pow(numer, g, t, divisor=-math.expm1(k * math.log(g)))


@dataclass(frozen=True)
class BoundReport:
    """Outcome of Lemma 2 for one parameter set (see :func:`eps_rec_report`).

    Attributes:
        r_max_lower_bound: Eq. 8's ``d_max * S_T / gamma^T`` (reward units).
        eps_rec: Eq. 12's bound in steps, ``math.inf`` when vacuous.
        vacuous: ``True`` iff Lemma 2 gives no finite bound (the log argument is ``<= 0``).
        reason: One sentence with the numbers explaining why it is vacuous; ``""`` otherwise.
    """

    r_max_lower_bound: float
    eps_rec: float
    vacuous: bool
    reason: str


def eps_rec_report(eps: float, gamma: float, T: int, d_max: float, r_max: float) -> BoundReport:
    """Evaluate Eq. 8 and Eq. 12 together, explaining a vacuous bound.

    Args:
        eps: Value error, ``>= 0``.
        gamma: Discount factor in (0, 1).
        T: Horizon in steps, integer ``>= 1``.
        d_max: Largest distance to the target, ``> 0``.
        r_max: Terminal reward upon reaching, ``> 0``.

    Returns:
        A :class:`BoundReport`.

    Raises:
        ConfigError: If an argument is invalid.
    """
    bound = eps_rec(eps, gamma, T, d_max, r_max)  # validates everything
    e, g, t, d, r = float(eps), float(gamma), int(T), float(d_max), float(r_max)
    lower = r_max_lower_bound(d, g, t)
    if math.isfinite(bound):
        return BoundReport(lower, bound, False, "")
    s = discounted_horizon_sum(g, t)
    numer = e + d * s
    ln10 = math.log(10.0)
    g_t_r = format_log10((math.log(r) + t * math.log(g)) / ln10)  # may underflow as a float
    ratio = _ratio(e, g, t, d, r)
    arg = (
        f"{1.0 - ratio:.6g}"
        if math.isfinite(ratio)
        else "-" + format_log10((math.log(numer) - math.log(r) - t * math.log(g)) / ln10)
    )
    detail = (
        f"the log argument 1 - (eps + d_max*sum)/(gamma^T*r_max) = 1 - {numer:.6g}/{g_t_r} "
        f"= {arg} <= 0, so Lemma 2 (Eq. 12) gives no finite bound"
    )
    shown = (
        f"{lower:.6g}" if math.isfinite(lower) else format_log10(log10_r_max_lower_bound(d, g, t))
    )
    if r < lower:
        reason = f"r_max={r:g} is below the Eq. 8 lower bound {shown}; {detail}"
    else:
        needed = _over_gamma_pow(numer, g, t)
        reason = (
            f"r_max={r:g} meets the Eq. 8 lower bound {lower:.6g} but Eq. 12 needs "
            f"r_max > (eps + d_max*sum)/gamma^T = {needed:.6g}; {detail}"
        )
    return BoundReport(lower, math.inf, True, reason)
