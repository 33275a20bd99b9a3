"""The one parallel engine under ``paper``, ``suite`` and ``sweep``: tasks on Dask distributed.

A task is one run (a picklable description in, a picklable record out); each builds its own
diagram in a worker *process*, because Drake's MonteCarloSimulation runs Python systems serially
from Python (its threads are disabled under the GIL, RobotLocomotion/drake#17363). By default
the tasks run on a new Dask ``LocalCluster`` of single-threaded worker processes (one per core,
dashboard off unless asked); with ``scheduler`` they are submitted unchanged to any running Dask
scheduler (``dask scheduler`` + ``dask worker``, dask-jobqueue on SLURM/PBS, Kubernetes). One
worker without a scheduler runs the tasks in this process, in order, with no cluster at all.

Each worker process compiles (or loads from numba's cache) every kernel a run may use once
(:func:`warm_worker`); a local cluster's cache is filled here first, so that the workers load
it rather than each compile it (on a cold cache, the first run after an install, saying on
stderr what it compiles). A worker killed mid-task has its task rerun elsewhere by Dask.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.schema import first_line
from sot2_drake.scenario.warmup import warm_up_kernels

DEFAULT_TIMEOUT = 10.0
"""Seconds to wait for a ``--scheduler`` before giving up."""

_WARM = False


def warm_worker() -> bool:
    """Compiles (or loads from numba's cache) every kernel a run may use, once per process
    (:func:`~sot2_drake.scenario.warmup.warm_up_kernels`, the same as ``sot2-drake
    warm-up``); what it compiles on a cold cache it says on stderr, one line per module."""
    global _WARM
    if not _WARM:
        warm_up_kernels(announce=True)
        _WARM = True
    return True


def default_workers() -> int:
    """One worker per core."""
    return os.cpu_count() or 1


def in_process(scheduler: str | None, workers: int | None) -> bool:
    """Whether tasks run here, in order, without a cluster: one worker and no scheduler."""
    return scheduler is None and (workers or default_workers()) == 1


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                dashboard: bool = False, timeout: float = DEFAULT_TIMEOUT) -> Iterator[Any]:
    """A Dask client: on the scheduler at ``scheduler``, or on a new LocalCluster of
    ``workers`` single-threaded processes (default one per core), dashboard off unless asked
    (then its address is printed on stderr). An unreachable scheduler is a ScenarioError
    within ``timeout`` seconds."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as error:
            raise ScenarioError(
                f"--scheduler: cannot reach scheduler at {scheduler} within {timeout:g} s "
                f"({first_line(error)})"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    if dashboard:
        try:
            import bokeh  # noqa: F401  (Dask's dashboard draws with it)
        except ImportError:
            raise ScenarioError("--dashboard: needs bokeh (pip install 'bokeh>=3.1')") from None
    warm_worker()  # fills a cold numba cache once, before the workers load it
    cluster = LocalCluster(
        n_workers=workers or default_workers(), threads_per_worker=1, processes=True,
        silence_logs=logging.ERROR,
        # The scheduler's HTTP server (health, metrics; the dashboard if asked) on a free port
        # of this machine, not on 8787: another cluster may hold that.
        scheduler_kwargs={"dashboard": dashboard, "dashboard_address": "127.0.0.1:0"},
    )
    client = Client(cluster)
    if dashboard:
        print(f"sot2-drake: dashboard at {client.dashboard_link}", file=sys.stderr)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def completed(
    function: Callable[[Any], Any],
    items: Sequence[Any],
    client: Any | None,
    keys: Sequence[str] | None = None,
) -> Iterator[tuple[int, Any, BaseException | None]]:
    """Runs ``function`` on every item and yields ``(index, result, None)`` as each finishes
    (``(index, None, error)`` for a task that raised, or that Dask gave up on after its workers
    died too often). With ``client`` None, in this process and in order; otherwise on the
    client's workers (each warmed once), in the order they finish. ``keys`` name the Dask tasks
    (unique per client; default: random)."""
    if client is None:
        warm_worker()
        for index, item in enumerate(items):
            try:
                result = function(item)
            except Exception as error:
                yield index, None, error
            else:
                yield index, result, None
        return
    from dask.distributed import as_completed

    if not items:
        return
    client.run(warm_worker)
    futures = {}
    for index, item in enumerate(items):
        options = {"key": keys[index]} if keys else {}
        futures[client.submit(function, item, pure=False, **options)] = index
    for future in as_completed(list(futures)):
        index = futures.pop(future)
        try:
            result, error = future.result(), None
        except Exception as raised:
            result, error = None, raised
        future.release()
        yield index, result, error


@contextmanager
def engine(scheduler: str | None = None, workers: int | None = None, dashboard: bool = False,
           timeout: float = DEFAULT_TIMEOUT) -> Iterator[Any | None]:
    """The client :func:`completed` runs on: None (this process) for one worker and no
    scheduler, else :func:`dask_client`."""
    if in_process(scheduler, workers):
        yield None
        return
    with dask_client(scheduler, workers, dashboard, timeout) as client:
        yield client


def progress_line(done: int, total: int, text: str, elapsed: float) -> None:
    """``[####....] done/total  ETA …  text`` on stderr (rewritten in place on a terminal)."""
    eta = elapsed / done * (total - done) if done else math.nan
    width = 24
    filled = int(width * done / total) if total else width
    line = f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total}  ETA {_duration(eta)}  {text}"
    if sys.stderr.isatty():
        sys.stderr.write("\r" + line.ljust(100) + ("\n" if done == total else ""))
    else:
        sys.stderr.write(line + "\n")
    sys.stderr.flush()


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"
