"""Fixtures shared across the suite's modules."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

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
def dask_scheduler(tmp_path_factory):
    """The address of one Dask LocalCluster of two single-threaded worker processes, started
    once for the session (as the engine starts its own: processes, no dashboard, the kernels
    warmed first) and shared by the tests that only need *a* cluster to run their grid on
    (``--scheduler``): each start of a cluster is its workers' interpreters, Drake and
    numba's cached kernels loaded again, a few seconds each. It runs in a process of its own
    (tests/session_cluster.py), so that its scheduler's thread does not allocate inside the
    tests that follow. A test that kills a worker or checks the engine's own LocalCluster
    starts its own."""
    log = tmp_path_factory.mktemp("dask") / "session_cluster.log"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    with open(log, "w") as errors:
        process = subprocess.Popen(
            [sys.executable, str(HERE / "session_cluster.py")], cwd=ROOT, env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=errors, text=True)
    try:
        address = process.stdout.readline().strip()
        assert address.startswith("tcp://"), (address, log.read_text()[-3000:])
        yield address
    finally:
        process.stdin.close()  # the cluster closes, then the process ends
        try:
            process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
