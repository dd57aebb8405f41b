"""The one numba helper of the package: compile a module's kernels, or run them as Python.

Every compiled module (the learners' kernels, the oracle's) goes through this module, with one
rule for installs without numba (or with ``SPT_DGPQ_NUMBA=0``): a kernel runs as the plain
Python function it was written as, except where its module names a numpy *twin* for it (the
same result by array operations, for loops that would be too slow in Python); the functions
called from Python run with unsigned-integer overflow warnings silenced (the hash kernels rely
on ``uint64`` wrap-around, which numba does silently). :data:`NUMBA_ENABLED` tells which path
is active.

Compiled kernels are cached on disk (numba ``cache=True``); when no cache location is writable
(read-only install, unwritable ``HOME`` and ``NUMBA_CACHE_DIR``) they are compiled without a
cache, with one ``RuntimeWarning``, and everything else is the same.

:func:`compile_seconds` is the wall time this process has spent compiling kernels or loading
them from that cache, so that a run can report it apart from its training time.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable, Iterable, Mapping
from functools import wraps
from typing import Any, TypeVar, cast

import numpy as np

__all__ = [
    "NUMBA_ENABLED",
    "compile_cpu_seconds",
    "compile_kernels",
    "compile_seconds",
    "kernel",
    "njit_kernel",
    "quiet",
]

_F = TypeVar("_F", bound=Callable[..., Any])
_CACHE = [True]  # on-disk cache until a decoration finds no usable cache location


def _numba_available() -> bool:
    if os.environ.get("SPT_DGPQ_NUMBA", "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - depends on the install
        return False
    return True


#: Whether kernels are compiled (numba importable and not switched off by ``SPT_DGPQ_NUMBA=0``).
NUMBA_ENABLED = _numba_available()


class _CompileClock:
    """Wall seconds spent holding numba's compiler lock (compiling or loading cached kernels).

    A listener of numba's ``numba:compiler_lock`` event; nested acquisitions (a kernel compiling
    its callees) count once. The event is process-wide: a thread compiling while another one
    trains is counted too.
    """

    def __init__(self) -> None:
        self.total = 0.0
        self.total_cpu = 0.0
        self._depth = 0
        self._since = 0.0
        self._since_cpu = 0.0

    def on_start(self, event: Any) -> None:
        if self._depth == 0:
            self._since, self._since_cpu = time.perf_counter(), time.process_time()
        self._depth += 1

    def on_end(self, event: Any) -> None:
        self._depth -= 1
        if self._depth == 0:
            self.total += time.perf_counter() - self._since
            self.total_cpu += time.process_time() - self._since_cpu

    def now(self) -> tuple[float, float]:
        """Wall and CPU seconds so far, including a compilation under way."""
        if self._depth > 0:
            return (
                self.total + time.perf_counter() - self._since,
                self.total_cpu + time.process_time() - self._since_cpu,
            )
        return self.total, self.total_cpu


_CLOCK = _CompileClock()


def _install_clock() -> None:
    import numba.core.event as ev

    class _Listener(ev.Listener):
        def on_start(self, event: Any) -> None:
            _CLOCK.on_start(event)

        def on_end(self, event: Any) -> None:
            _CLOCK.on_end(event)

    ev.register("numba:compiler_lock", _Listener())  # type: ignore[no-untyped-call]


if NUMBA_ENABLED:
    _install_clock()


def compile_seconds() -> float:
    """Wall seconds this process has spent compiling kernels or loading them from the cache.

    ``0.0`` without numba. Training loops subtract its growth from their wall time
    (``time/compile_s`` apart from ``time/wall_s``).
    """
    return _CLOCK.now()[0]


def compile_cpu_seconds() -> float:
    """The CPU seconds (``time.process_time``) of :func:`compile_seconds`."""
    return _CLOCK.now()[1]


def njit_kernel(fn: _F, inline: bool = False) -> _F:
    """``numba.njit(cache=True, nogil=True)(fn)``; uncached (one warning) without a cache dir.

    ``inline=True`` adds ``inline="always"``: numba compiles ``fn`` into every compiled
    caller instead of calling it (for small helpers whose array arguments cost more to pass
    than their work; calls from Python are unchanged). Needs numba (:data:`NUMBA_ENABLED`).
    """
    import numba  # cached in sys.modules: NUMBA_ENABLED imported it

    opts: dict[str, Any] = {"inline": "always"} if inline else {}
    if _CACHE[0]:
        try:
            return cast(_F, numba.njit(cache=True, nogil=True, **opts)(fn))
        except RuntimeError as exc:  # no writable cache (HOME, __pycache__, ...)
            _CACHE[0] = False
            warnings.warn(
                f"spt_dgpq: numba cannot cache compiled kernels ({' '.join(str(exc).split())}); "
                "compiling them without a cache (set NUMBA_CACHE_DIR to a writable folder to "
                "keep them between runs)",
                RuntimeWarning,
                stacklevel=2,
            )
    return cast(_F, numba.njit(cache=False, nogil=True, **opts)(fn))


def kernel(fn: _F) -> _F:
    """Decorator: :func:`njit_kernel` when :data:`NUMBA_ENABLED`, else ``fn`` itself."""
    return njit_kernel(fn) if NUMBA_ENABLED else fn


def quiet(fn: _F) -> _F:
    """``fn`` run with numpy's overflow warnings silenced (Python runs of the hash kernels)."""

    @wraps(fn)
    def run(*args: Any) -> Any:
        with np.errstate(over="ignore"):
            return fn(*args)

    return cast(_F, run)


def compile_kernels(
    namespace: dict[str, Any],
    *,
    inline: Iterable[str] = (),
    entry: Iterable[str] = (),
    twins: Mapping[str, Callable[..., Any]] | None = None,
    exclude: Iterable[str] = (),
) -> dict[str, Callable[..., Any]]:
    """Compile the kernels of the module whose ``globals()`` is ``namespace``, in place.

    Called once at the end of a kernel module. The kernels are the functions the module
    defines itself, less ``exclude`` and the twins. With numba each is replaced in the module
    by its compiled version (compiled lazily, at the first call: globals are looked up then, so
    kernels calling kernels get the compiled callees). Without numba each name of ``entry`` is
    replaced by its twin where ``twins`` names one, else by the Python function with overflow
    warnings silenced; the other kernels stay as they are.

    Args:
        namespace: The module's ``globals()``.
        inline: Kernels compiled with ``inline="always"`` (small helpers).
        entry: Kernels called from Python.
        twins: Numpy versions of entry points, used without numba.
        exclude: Functions of the module that are not kernels (Python-only helpers).

    Returns:
        The uncompiled kernels by name (tests run them against the compiled ones).
    """
    module = namespace["__name__"]
    twins = dict(twins or {})
    skip = set(exclude) | {getattr(fn, "__name__", "") for fn in twins.values()}
    python = {
        name: fn
        for name, fn in list(namespace.items())
        if callable(fn)
        and not isinstance(fn, type)
        and getattr(fn, "__module__", None) == module
        and name not in skip
    }
    inline_set = set(inline)
    if NUMBA_ENABLED:
        for name, fn in python.items():
            namespace[name] = njit_kernel(fn, name in inline_set)
    else:
        for name in entry:
            namespace[name] = twins.get(name) or quiet(python[name])
    return python
