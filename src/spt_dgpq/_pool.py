"""The process pool every parallel entry point uses (sweeps, reproduction, the oracle).

* ``spawn`` workers (no inherited locks or threads), BLAS/OpenMP limited to one thread each
  (results never depend on the number of jobs);
* bounded retries: a task whose worker raised a non-:class:`~spt_dgpq.ConfigError` exception,
  or whose worker died (killed, crashed), is retried up to ``max_retries`` times; a
  ``ConfigError`` is final (bad input does not get better by retrying);
* a broken pool (a worker died) is replaced only after its old workers are gone, so two
  processes never run the same task at once;
* workers watch their parent: when the parent process dies (``kill -9``), each worker exits
  at once instead of finishing its queue and lingering.

:class:`Driver` holds the retry bookkeeping so that other backends (Ray, in
:mod:`spt_dgpq.studies.sweep`) share it.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from spt_dgpq._errors import ConfigError

__all__ = [
    "BLAS_VARS",
    "Driver",
    "PoolTask",
    "blas_capped",
    "call_task",
    "one_line",
    "process_pool",
    "run_tasks",
    "watch_parent",
]

#: Environment variables that cap BLAS/OpenMP threads in worker processes.
BLAS_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)
_WATCH_PERIOD_S = 0.05
#: Set in each worker to ``"<worker pid>:<parent pid>"``; :mod:`spt_dgpq._io` reads it and
#: refuses to write once the parent is gone (the base layer's modules do not import each other).
PARENT_ENV = "SPT_DGPQ_POOL_PARENT"

#: ``on_event(kind, task)`` with kind ``"ok"``, ``"retry"`` or ``"failed"``.
EventHook = Callable[[str, "PoolTask"], None]


def one_line(message: object) -> str:
    """``message`` as one line (whitespace runs collapsed)."""
    return " ".join(str(message).split()) or "unknown error"


@contextmanager
def blas_capped() -> Iterator[None]:
    """Limit BLAS/OpenMP threads (unless set) in worker processes spawned inside the block."""
    saved = {k: os.environ.get(k) for k in BLAS_VARS}
    for k in BLAS_VARS:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _watch_parent(parent: int) -> None:
    """Exit the worker as soon as its parent process is gone."""
    while True:
        if os.getppid() != parent:
            os._exit(70)  # the parent died: never finish (or write) on its behalf
        time.sleep(_WATCH_PERIOD_S)


def watch_parent(parent: int) -> None:
    """Worker initializer: exit this process as soon as process ``parent`` is gone.

    A daemon thread polls the parent pid every 50 ms and ends the worker with
    ``os._exit`` (no cleanup, no further writes) when it changed; until then the atomic writers
    of :mod:`spt_dgpq._io` check the parent before every write too. Pass it (with
    ``initargs=(os.getpid(),)``) to any ``ProcessPoolExecutor``, or use :func:`process_pool`.
    """
    os.environ[PARENT_ENV] = f"{os.getpid()}:{parent}"
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def process_pool(jobs: int) -> ProcessPoolExecutor:
    """A ``spawn`` process pool of ``jobs`` workers that exit when this process dies.

    For parallel code that manages its own futures (the oracle); :func:`run_tasks` adds
    retries and BLAS limits on top of the same pool.
    """
    ctx = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(
        max_workers=max(1, int(jobs)),
        mp_context=ctx,
        initializer=watch_parent,
        initargs=(os.getpid(),),
    )


def call_task(fn: Callable[..., Any], args: Sequence[Any]) -> dict[str, Any]:
    """Run ``fn(*args)`` and report the outcome as a plain dict (the worker entry point).

    Returns:
        ``{"status": "ok", "result": ..., "seconds": s}`` or ``{"status": "error", "retry":
        bool, "error": one-line message}`` (``retry`` is false for a ``ConfigError``).
    """
    t0 = time.perf_counter()
    try:
        result = fn(*args)
    except ConfigError as exc:
        return {"status": "error", "retry": False, "error": one_line(exc)}
    except Exception as exc:
        return {"status": "error", "retry": True, "error": f"{type(exc).__name__}: {one_line(exc)}"}
    return {"status": "ok", "result": result, "seconds": round(time.perf_counter() - t0, 4)}


@dataclass
class PoolTask:
    """One unit of work and its bookkeeping.

    Attributes:
        key: A unique name (used in messages).
        fn: A module-level function (so that ``spawn`` workers can import it by name).
        args: Its arguments (picklable).
        attempts: Attempts started so far.
        status: ``"pending"``, ``"running"``, ``"ok"`` or ``"failed"``.
        errors: One line per failed attempt.
        result: ``fn``'s return value once ``ok``.
        seconds: Wall time of the successful attempt.
    """

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    attempts: int = 0
    status: str = "pending"
    errors: list[str] = field(default_factory=list)
    result: Any = None
    seconds: float | None = None


class Driver:
    """Queue and retry bookkeeping shared by the process pool and other backends.

    Args:
        tasks: The tasks, in submission order.
        max_retries: Retries after a failed attempt (``>= 0``).
        on_event: Called after each outcome (``"ok"``, ``"retry"``, ``"failed"``).
        fail_fast: After the first final failure, drop the tasks not yet started.
    """

    def __init__(
        self,
        tasks: Sequence[PoolTask],
        max_retries: int,
        on_event: EventHook | None = None,
        fail_fast: bool = False,
    ) -> None:
        self.queue: deque[PoolTask] = deque(tasks)
        self.max_retries = max_retries
        self.on_event = on_event
        self.fail_fast = fail_fast
        self.total = len(tasks)
        self.finished = 0

    def start(self) -> PoolTask:
        """Take the next task and count an attempt."""
        task = self.queue.popleft()
        task.attempts += 1
        task.status = "running"
        return task

    def requeue(self, task: PoolTask) -> None:
        """Put back a task whose attempt never started (e.g. the pool broke on submit)."""
        task.attempts -= 1
        task.status = "pending"
        self.queue.appendleft(task)

    def handle(self, task: PoolTask, outcome: dict[str, Any]) -> None:
        """Record an attempt's outcome: done, retried (queued again) or failed."""
        if outcome.get("status") == "ok":
            task.status = "ok"
            task.result = outcome.get("result")
            task.seconds = float(outcome.get("seconds") or 0.0)
            self.finished += 1
            self._emit("ok", task)
            return
        error = str(outcome.get("error") or "unknown error")
        task.errors.append(error)
        if bool(outcome.get("retry", True)) and task.attempts <= self.max_retries:
            task.status = "pending"
            self.queue.append(task)
            self._emit("retry", task)
            return
        task.status = "failed"
        self.finished += 1
        self._emit("failed", task)
        if self.fail_fast:
            self.queue.clear()

    def _emit(self, kind: str, task: PoolTask) -> None:
        if self.on_event is not None:
            self.on_event(kind, task)


_DIED = {"status": "error", "retry": True, "error": "worker process died (killed or crashed)"}
_BROKE = {"status": "error", "retry": True, "error": "worker pool broke (another worker died)"}


def _new_pool(jobs: int) -> ProcessPoolExecutor:
    return process_pool(jobs)


def _collect(driver: Driver, inflight: dict[Future[dict[str, Any]], PoolTask]) -> bool:
    """Wait for at least one result and hand it to the driver; ``True`` if the pool broke."""
    broken = False
    done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
    for fut in done:
        task = inflight.pop(fut)
        try:
            outcome = fut.result()
        except BrokenProcessPool:
            broken = True
            outcome = dict(_DIED)
        except Exception as exc:  # e.g. a pickling error
            outcome = {"status": "error", "retry": True, "error": one_line(exc)}
        driver.handle(task, outcome)
    return broken


def run_tasks(
    tasks: Sequence[PoolTask],
    jobs: int,
    max_retries: int = 2,
    on_event: EventHook | None = None,
    fail_fast: bool = False,
) -> list[PoolTask]:
    """Run ``tasks`` on ``jobs`` spawn workers with retries; return them with their outcomes.

    Args:
        tasks: The tasks (largest first gives the best packing).
        jobs: Worker processes (``>= 1``; capped at the number of tasks).
        max_retries: Retries per task after an error or a worker death.
        on_event: Progress hook, called in this process.
        fail_fast: Stop starting new tasks after the first final failure.

    Returns:
        ``tasks``, each with ``status`` ``"ok"`` (and ``result``) or ``"failed"`` (and
        ``errors``); with ``fail_fast`` some may still be ``"pending"``.
    """
    if not tasks:
        return list(tasks)
    driver = Driver(tasks, max_retries, on_event, fail_fast)
    jobs = max(1, min(int(jobs), len(tasks)))
    with blas_capped():
        pool = _new_pool(jobs)
        inflight: dict[Future[dict[str, Any]], PoolTask] = {}
        try:
            while driver.queue or inflight:
                broken = False
                while driver.queue and len(inflight) < jobs:
                    task = driver.start()
                    try:
                        inflight[pool.submit(call_task, task.fn, task.args)] = task
                    except BrokenProcessPool:
                        driver.requeue(task)
                        broken = True
                        break
                if not broken and inflight:
                    broken = _collect(driver, inflight)
                if broken:
                    # every future of a broken pool fails; resubmit on a new pool once the
                    # old workers are gone (so two processes never run one task)
                    for task in list(inflight.values()):
                        driver.handle(task, dict(_BROKE))
                    inflight.clear()
                    pool.shutdown(wait=True, cancel_futures=True)
                    pool = _new_pool(jobs)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    return list(tasks)
