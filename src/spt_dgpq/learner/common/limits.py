"""Resource limits stated up front: the machine's memory, cost warnings, their wording.

A learner estimates at construction what training will cost from its own cost model
(measured on linear tasks of growing size, ``SPTCPace`` in
:mod:`~spt_dgpq.learner.cpace.config`, ``SPTDGPQ`` in :mod:`~spt_dgpq.learner.dgpq.config`)
and refuses what cannot work with one-line :class:`~spt_dgpq.ConfigError` naming the
supported maximum; where training would only be slow or large it warns once with
:class:`CostWarning` (a ``UserWarning``), the expected cost in the message.
"""

from __future__ import annotations

import os
import warnings

from spt_dgpq._errors import ConfigError

__all__ = [
    "LARGE_BYTES",
    "REFERENCE_STEPS",
    "SLOW_STEP_SECONDS",
    "CostWarning",
    "check_memory",
    "format_bytes",
    "format_seconds",
    "physical_memory",
    "warn_cost",
]

#: Training steps the warnings quote the cost of (the learners' usual run, ``learn(40_000)``).
REFERENCE_STEPS = 40_000
#: Estimated seconds per training step above which a learner warns (the benchmark tasks
#: take about 0.1 ms; 10 ms makes ``learn(40_000)`` about 7 minutes).
SLOW_STEP_SECONDS = 0.01
#: Estimated memory (bytes) above which a learner warns.
LARGE_BYTES = 2 * 2**30


class CostWarning(UserWarning):
    """Training will be slow or take much memory (the estimate is in the message)."""


def physical_memory() -> int | None:
    """The machine's physical memory in bytes (``None`` where the OS does not say)."""
    try:
        pages = os.sysconf("SC_PHYS_PAGES")
        size = os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # Windows, or a name the OS lacks
        return None
    return int(pages) * int(size) if pages > 0 and size > 0 else None


def _two_digits(x: float) -> str:
    """``x`` rounded to two significant digits, without an exponent below 10^15."""
    v = float(f"{x:.2g}")
    return f"{v:.0f}" if v >= 10 else f"{v:g}"


def format_bytes(n: float) -> str:
    """``n`` bytes as ``"560 kB"``, ``"22 GB"`` (decimal units, two significant digits)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{_two_digits(n / scale)} {unit}"
    return f"{_two_digits(n)} B"


def format_seconds(s: float) -> str:
    """``s`` seconds as ``"31 ms"``, ``"4 s"``, ``"21 min"``, ``"1.6 h"`` (two digits)."""
    if s < 1.0:
        return f"{_two_digits(s * 1e3)} ms"
    for unit, scale in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= scale:
            return f"{_two_digits(s / scale)} {unit}"
    return f"{_two_digits(s)} s"


def check_memory(field: str, need: float, what: str, fix: str) -> None:
    """Refuse ``need`` bytes when they exceed the machine's physical memory.

    Args:
        field: The field the message names first.
        need: Estimated bytes.
        what: What needs them (``"SPT-DGPQ's 10 GPs of budget 100"``).
        fix: How to need less.

    Raises:
        ConfigError: ``need`` exceeds the physical memory (not checked where it is unknown).
    """
    total = physical_memory()
    if total is not None and need > total:
        raise ConfigError(
            f"{field}: {what} need about {format_bytes(need)}, more than this machine's "
            f"{format_bytes(total)} of memory; {fix}"
        )


def warn_cost(message: str, stacklevel: int) -> None:
    """Emit ``message`` as one :class:`CostWarning` pointing ``stacklevel`` frames up."""
    warnings.warn(message, CostWarning, stacklevel=stacklevel + 1)
