"""Sweep backends: where the runs execute.

Every run is one task calling :func:`~spt_dgpq.pipeline.experiment.run_experiment` on its
config and run directory, wrapped by :func:`~spt_dgpq._pool.call_task` (a
:class:`~spt_dgpq.ConfigError` is final, other errors are retried). Backends:

* ``"local"``: :func:`~spt_dgpq._pool.run_tasks`, a process pool of ``spawn`` workers (BLAS
  capped at one thread; a killed worker breaks the pool, which is recreated, and the
  unfinished runs are resubmitted);
* ``"ray"``: the same function as Ray tasks (with Ray's own ``max_retries`` for dead workers),
  on ``ray.init(address=...)`` or a local Ray started on loopback; needs
  ``pip install 'spt-dgpq[ray]'``. On a real cluster the sweep directory must be on a file
  system every node sees.

Both report each outcome through ``on_event(kind, task)`` (:class:`~spt_dgpq._pool.Driver`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._pool import Driver, PoolTask, call_task, one_line, run_tasks
from spt_dgpq.learner.registry import LearnerSpec, ensure_registered, plugin_learners
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.experiment import run_experiment

__all__ = ["BACKENDS", "backend_label", "run_local", "run_ray", "start_local_ray", "sweep_task"]

#: Accepted backend names.
BACKENDS = ("local", "ray")

_RAY_HINT = "pip install 'spt-dgpq[ray]'"

EventHook = Callable[[str, PoolTask], None]


def _execute(config: dict[str, Any], run_dir: str, plugins: tuple[LearnerSpec, ...] = ()) -> None:
    """Worker function (module level, so process pools and Ray can ship it by name).

    ``plugins``: the learners registered in the parent besides the package's own
    (:func:`~spt_dgpq.learner.registry.plugin_learners`), registered here first.
    """
    ensure_registered(plugins)
    run_experiment(config, run_dir)


def sweep_task(config: ExperimentConfig, run_dir: Path) -> PoolTask:
    """The task of one run (keyed by its directory name)."""
    return PoolTask(run_dir.name, _execute, (config.to_dict(), str(run_dir), plugin_learners()))


def backend_label(backend: str, address: str | None) -> str:
    """``"local"``, or ``"ray:<address>"`` / ``"ray:local"`` (as in ``sweep_report.json``)."""
    return "ray:" + (address or "local") if backend == "ray" else backend


def run_local(
    tasks: list[PoolTask], jobs: int | None, max_retries: int, on_event: EventHook | None
) -> int:
    """Run ``tasks`` on a local process pool; return the number of workers.

    Args:
        tasks: The runs.
        jobs: Workers; default the CPU count (capped at the number of tasks).
        max_retries: Retries per run after an error or a worker death.
        on_event: Progress hook.
    """
    n = max(1, min(jobs or (os.cpu_count() or 1), len(tasks)))
    run_tasks(tasks, n, max_retries=max_retries, on_event=on_event)
    return n


# --------------------------------------------------------------------------- Ray


def _ray_module() -> Any:
    try:
        import ray  # optional dependency (the [ray] extra): only the ray backend needs it
    except ImportError:
        raise ConfigError(f"--backend ray: Ray is not installed; {_RAY_HINT}") from None
    return ray


def start_local_ray(num_cpus: int = 2, object_store_mb: int = 256) -> None:
    """Start a local single-node Ray on loopback (no dashboard, no usage reporting).

    Args:
        num_cpus: CPUs Ray may schedule on.
        object_store_mb: Object store size (runs exchange only small dicts).

    Raises:
        ConfigError: Ray is not installed (``pip install 'spt-dgpq[ray]'``).
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    # a single local node: bind to 127.0.0.1 rather than the machine's address
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    ray = _ray_module()
    try:  # the variable is read when Ray is imported; set it again if Ray came in earlier
        from ray._private import ray_constants  # optional dependency, as in _ray_module

        ray_constants.ENABLE_RAY_CLUSTER = False
    except (ImportError, AttributeError):  # pragma: no cover - other Ray versions
        pass
    ray.init(
        num_cpus=int(num_cpus),
        include_dashboard=False,
        object_store_memory=int(object_store_mb) * 1024 * 1024,
        log_to_driver=False,
        logging_level=logging.WARNING,
        _node_ip_address="127.0.0.1",
    )


def _connect(ray: Any, jobs: int | None, address: str | None) -> bool:
    """Initialise Ray unless it already is; ``True`` when this call started it."""
    if ray.is_initialized():
        return False
    if address:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise ConfigError(
                f"--address: cannot connect to Ray at {address!r} ({one_line(exc)})"
            ) from None
    else:
        start_local_ray(num_cpus=jobs or 2)
    return True


def _outcome(ray: Any, ref: Any, max_retries: int) -> dict[str, Any]:
    try:
        outcome: dict[str, Any] = ray.get(ref)
    except ray.exceptions.RayError as exc:
        # Ray already retried a dead worker max_retries times
        return {
            "status": "error",
            "retry": False,
            "error": f"Ray task failed after {max_retries} retries "
            f"({type(exc).__name__}: {one_line(exc)[:300]})",
        }
    return outcome


def _ray_loop(ray: Any, driver: Driver, n: int, max_retries: int) -> None:
    remote = ray.remote(call_task).options(
        num_cpus=1, max_retries=max_retries, retry_exceptions=False
    )
    inflight: dict[Any, PoolTask] = {}
    while driver.queue or inflight:
        while driver.queue and len(inflight) < n:
            task = driver.start()
            inflight[remote.remote(task.fn, task.args)] = task
        ready, _ = ray.wait(list(inflight), num_returns=1)
        for ref in ready:
            task = inflight.pop(ref)
            driver.handle(task, _outcome(ray, ref, max_retries))


def run_ray(
    tasks: list[PoolTask],
    jobs: int | None,
    address: str | None,
    max_retries: int,
    on_event: EventHook | None,
) -> int:
    """Run ``tasks`` as Ray tasks; return the number of concurrent runs.

    Args:
        tasks: The runs.
        jobs: Concurrent runs; default the cluster's CPUs.
        address: Ray cluster address; ``None`` reuses an initialised Ray or starts a local
            one on loopback (shut down again at the end).
        max_retries: Retries per run (Ray's, for dead workers, and the driver's, for errors).
        on_event: Progress hook.

    Raises:
        ConfigError: Ray is not installed, or ``address`` cannot be reached.
    """
    ray = _ray_module()
    started = _connect(ray, jobs, address)
    try:
        n = jobs or max(1, int(ray.cluster_resources().get("CPU", 1)))
        _ray_loop(ray, Driver(tasks, max_retries, on_event), n, max_retries)
        return n
    finally:
        if started:
            ray.shutdown()
