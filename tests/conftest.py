"""Fixtures shared across the suite's modules."""

from __future__ import annotations

import logging

import pytest

_BACKGROUND: list = []  # the modules whose start_in_background() was called


def pytest_collection_finish(session):
    """A module that defines ``start_in_background()`` (a slow subprocess its test waits for,
    tests/test_portable_numerics.py) has it started now, when one of its tests is selected, so
    that it runs beside the rest of the suite; ``stop_in_background()`` at the session's end."""
    for item in session.items:
        module = getattr(item, "module", None)
        start = getattr(module, "start_in_background", None)
        if start is not None and module not in _BACKGROUND:
            _BACKGROUND.append(module)
            start()


def pytest_sessionfinish(session):
    while _BACKGROUND:
        stop = getattr(_BACKGROUND.pop(), "stop_in_background", None)
        if stop is not None:
            stop()


@pytest.fixture(scope="session")
def dask_scheduler():
    """The address of one Dask LocalCluster of two single-threaded worker processes, started
    once for the session (as the engine starts its own: processes, no dashboard) and shared by
    the tests that only need *a* cluster to run their grid on (``--scheduler``): each start of
    a cluster is its workers' interpreters, Drake and numba's cached kernels loaded again, a
    few seconds each. A test that kills a worker or checks the engine's own LocalCluster
    starts its own."""
    from dask.distributed import LocalCluster

    from sot2_drake.experiments.engine import warm_worker

    warm_worker()  # as the engine does: a cold numba cache filled here, the workers load it
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        yield cluster.scheduler_address
