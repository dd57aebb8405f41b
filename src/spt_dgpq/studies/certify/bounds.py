"""Exact one-sided Clopper-Pearson bounds and the sample size a certificate needs.

With ``k`` successes in ``n`` i.i.d. Bernoulli draws, the one-sided Clopper-Pearson lower
bound ``L(k, n)`` at confidence ``1 - delta`` is the ``delta`` quantile of
``Beta(k, n - k + 1)`` (``0`` when ``k = 0``); ``P(p >= L) >= 1 - delta`` for every true rate
``p``. The upper bound ``U(k, n)`` is the ``1 - delta`` quantile of ``Beta(k + 1, n - k)``
(``1`` when ``k = n``). With no failure, ``L(n, n) = delta^(1/n)`` and, for a count of zero
collisions, ``U(0, n) = 1 - delta^(1/n)``.

:func:`plan_certificate` answers "how many starts do I need": the smallest ``n`` such that, if
the controller's true rate is ``rate``, the certificate ``L >= target`` is obtained with
probability at least ``power``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from spt_dgpq._checks import finite_real, integer
from spt_dgpq._errors import ConfigError

__all__ = ["CertificatePlan", "cp_lower", "cp_upper", "plan_certificate", "zero_failure_n"]

#: The largest sample size :func:`plan_certificate` searches.
MAX_PLAN_N = 10_000_000
_CHUNK = 8192


def _delta(delta: object) -> float:
    d = finite_real(delta, "delta")
    if not 0.0 < d < 1.0:
        raise ConfigError(f"delta: must lie in (0, 1) (got {delta!r}); e.g. 0.05")
    return d


def _counts(k: object, n: object) -> tuple[int, int]:
    n_ = integer(n, "n", 1)
    k_ = integer(k, "k", 0)
    if k_ > n_:
        raise ConfigError(f"k: must be <= n (got k={k_}, n={n_})")
    return k_, n_


def cp_lower(k: int, n: int, delta: float = 0.05) -> float:
    """One-sided Clopper-Pearson lower bound on a success probability.

    Args:
        k: Successes, ``0 <= k <= n``.
        n: Draws, ``>= 1``.
        delta: ``1 - confidence``, in ``(0, 1)``.

    Returns:
        ``L`` with ``P(p >= L) >= 1 - delta``: the ``delta`` quantile of ``Beta(k, n-k+1)``.

    Raises:
        ConfigError: Counts or ``delta`` out of range.
    """
    from scipy.stats import beta  # lazily: scipy.stats adds about a second to every CLI start

    k, n = _counts(k, n)
    d = _delta(delta)
    return 0.0 if k == 0 else float(beta.ppf(d, k, n - k + 1))


def cp_upper(k: int, n: int, delta: float = 0.05) -> float:
    """One-sided Clopper-Pearson upper bound on a probability (e.g. of a collision).

    Args:
        k: Events observed, ``0 <= k <= n``.
        n: Draws, ``>= 1``.
        delta: ``1 - confidence``, in ``(0, 1)``.

    Returns:
        ``U`` with ``P(p <= U) >= 1 - delta``: the ``1 - delta`` quantile of
        ``Beta(k + 1, n - k)``.

    Raises:
        ConfigError: Counts or ``delta`` out of range.
    """
    from scipy.stats import beta

    k, n = _counts(k, n)
    d = _delta(delta)
    return 1.0 if k == n else float(beta.ppf(1.0 - d, k + 1, n - k))


def zero_failure_n(target: float, delta: float = 0.05) -> int:
    """The fewest draws whose all-success bound reaches ``target``: ``delta^(1/n) >= target``."""
    t = _target(target)
    return math.ceil(math.log(_delta(delta)) / math.log(t) - 1e-12)


def _target(target: object, field: str = "target") -> float:
    t = finite_real(target, field)
    if not 0.0 < t < 1.0:
        raise ConfigError(f"{field}: must lie in (0, 1) (got {target!r}); e.g. 0.99")
    return t


@dataclass(frozen=True)
class CertificatePlan:
    """How many starts a certificate needs (:func:`plan_certificate`).

    Attributes:
        n: Starts to draw.
        failures_allowed: The most failures (of ``n``) that still certify ``target``.
        power: Probability of certifying ``target`` with ``n`` starts at the assumed rate.
        target: The lower bound wanted.
        rate: The assumed true success rate.
        delta: ``1 - confidence``.
        required_power: The power asked for.
        zero_failure_n: Starts needed if no failure at all is allowed.
    """

    n: int
    failures_allowed: int
    power: float
    target: float
    rate: float
    delta: float
    required_power: float
    zero_failure_n: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly fields."""
        return dict(self.__dict__)


def _min_successes(ns: np.ndarray, target: float, delta: float) -> np.ndarray:
    """Smallest ``k`` with ``L(k, n) >= target`` for each ``n`` (``n + 1``: none)."""
    from scipy.stats import binom

    # L(k, n) >= target  <=>  P_target(K >= k) <= delta  <=>  cdf_target(k - 1) >= 1 - delta
    return np.asarray(binom.ppf(1.0 - delta, ns, target), dtype=np.int64) + 1


def _exact_min_successes(n: int, k: int, target: float, delta: float) -> int:
    """``k`` of :func:`_min_successes` corrected against the Beta quantile (float edges)."""
    while k > 1 and cp_lower(k - 1, n, delta) >= target:
        k -= 1
    while k <= n and cp_lower(k, n, delta) < target:
        k += 1
    return k


def _reachable(target: float, rate: float, delta: float, power: float) -> None:
    """Refuse at once a plan that :data:`MAX_PLAN_N` starts cannot meet (no long scan)."""
    from scipy.stats import binom

    ns = np.arange(MAX_PLAN_N - _CHUNK + 1, MAX_PLAN_N + 1, dtype=np.int64)
    kmin = _min_successes(ns, target, delta)
    best = float(np.max(np.where(kmin <= ns, binom.sf(kmin - 1, ns, rate), 0.0)))
    if best < power - 1e-6:
        raise ConfigError(
            f"rate: {rate} is too close to target {target}: more than {MAX_PLAN_N} starts "
            f"would be needed (power {best:.3g} at {MAX_PLAN_N})"
        )


def plan_certificate(
    target: float, rate: float, delta: float = 0.05, power: float = 0.5
) -> CertificatePlan:
    """The fewest i.i.d. starts that certify ``L >= target`` with probability ``>= power``.

    Args:
        target: The lower bound on the success probability wanted, in ``(0, 1)``.
        rate: The controller's assumed true success rate, ``target < rate <= 1``.
        delta: ``1 - confidence`` of the certificate.
        power: Required probability of obtaining the certificate, in ``(0, 1)``.

    Returns:
        A :class:`CertificatePlan`.

    Raises:
        ConfigError: A value out of range, ``rate <= target``, or more than
            :data:`MAX_PLAN_N` starts needed.
    """
    from scipy.stats import binom

    t, d = _target(target), _delta(delta)
    pw = _target(power, "power")
    r = finite_real(rate, "rate")
    if not t < r <= 1.0:
        raise ConfigError(f"rate: must lie in (target, 1] = ({t}, 1] (got {rate!r})")
    n0 = zero_failure_n(t, d)
    _reachable(t, r, d, pw)
    for lo in range(n0, MAX_PLAN_N + 1, _CHUNK):
        ns = np.arange(lo, min(lo + _CHUNK, MAX_PLAN_N + 1), dtype=np.int64)
        kmin = _min_successes(ns, t, d)
        pows = np.where(kmin <= ns, binom.sf(kmin - 1, ns, r), 0.0)
        for i in np.flatnonzero(pows >= pw - 1e-9):
            n = int(ns[i])
            k = _exact_min_successes(n, int(kmin[i]), t, d)
            p = float(binom.sf(k - 1, n, r)) if k <= n else 0.0
            if p >= pw:
                return CertificatePlan(n, n - k, p, t, r, d, pw, n0)
    raise ConfigError(
        f"rate: {r} is too close to target {t}: more than {MAX_PLAN_N} starts would be needed"
    )
