"""Fixtures shared across the suite's modules."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from parallel import (
    CLUSTER,
    Controller,
    put_tree_on_path,
    shared_folder,
    wait_for,
    wait_for_warm_up,
)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

put_tree_on_path()

_BACKGROUND: list = []  # the modules whose start_in_background() was called
_CONTROLLER: list[Controller] = []

SLOW_FIRST = (
    "test_bench.py", "test_adaptive.py", "test_examples.py", "test_docs_tables.py",
    "test_cosim_faults.py", "test_fuzzy_evolving_kernel.py", "test_paper.py", "test_cosim.py",
    "test_sweep.py", "test_compensator.py", "test_suite.py", "test_visualize.py",
)
"""The modules that take longest, slowest first (``--durations``): on several workers each
module runs on one worker (``--dist loadfile``, so that a module's fixtures are computed
once), and these go first, so that the last module to finish is a short one."""

BACKGROUND_MODULES = ("test_portable_numerics.py",)
"""The modules with a ``start_in_background()`` that the controller of several workers starts
itself when the selection includes them (tests/parallel.py)."""


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """``python -m pytest`` on one worker per core when pytest-xdist is installed and the
    machine has two cores or more, unless told otherwise (``-n``, ``-p no:xdist``, ``--pdb``,
    ``--collect-only``, or a selection of single tests)."""
    if (not config.pluginmanager.hasplugin("xdist") or hasattr(config, "workerinput")
            or config.option.numprocesses is not None or config.option.dist != "no"
            or config.option.tx or config.getoption("usepdb") or config.option.collectonly
            or (config.args and all("::" in arg for arg in config.args))):
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if (cores or 1) >= 2:
        config.option.numprocesses = cores
        config.option.dist = "loadfile"
        config.option.loadscopereorder = False  # SLOW_FIRST's order, not by number of tests


def _selected(config, name: str) -> bool:
    """Whether the arguments of the run (files, folders, node ids) include module ``name``."""
    module = HERE / name
    for arg in config.args:
        path = (Path(config.invocation_params.dir) / arg.split("::")[0]).resolve()
        if path == module or path in module.parents:
            return True
    return False


def pytest_sessionstart(session):
    """The controller of several workers warms numba's cache, starts the background runs and
    the session cluster for them (tests/parallel.py), before its workers run a test."""
    config = session.config
    if not config.pluginmanager.has_plugin("dsession"):
        return
    import tempfile
    folder = Path(tempfile.mkdtemp(prefix="sot2_tests_"))
    starters = []
    for name in BACKGROUND_MODULES:
        if _selected(config, name):
            try:
                module = importlib.import_module(name.removesuffix(".py"))
            except pytest.skip.Exception:  # its importorskip: the module skips on the workers
                continue
            starters.append(lambda module=module: module.start_in_background(folder))
    controller = Controller(folder, starters)
    controller.start()
    _CONTROLLER.append(controller)


def pytest_collection_modifyitems(session, config, items):
    """On a worker, the modules of :data:`SLOW_FIRST` first (the same order on each worker)."""
    if shared_folder() is not None:
        rank = {name: index for index, name in enumerate(SLOW_FIRST)}
        items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.hookimpl(tryfirst=True)
def pytest_runtestloop(session):
    """A worker starts its tests once the controller's warm-up has ended."""
    wait_for_warm_up()


def pytest_collection_finish(session):
    """A module that defines ``start_in_background()`` (a slow subprocess its test waits for,
    tests/test_portable_numerics.py) has it started now, when one of its tests is selected, so
    that it runs beside the rest of the suite; ``stop_in_background()`` at the session's end.
    On a worker the controller has started it (:func:`pytest_sessionstart`)."""
    if shared_folder() is not None:
        return
    for item in session.items:
        module = getattr(item, "module", None)
        start = getattr(module, "start_in_background", None)
        if start is not None and module not in _BACKGROUND:
            _BACKGROUND.append(module)
            start()


def pytest_sessionfinish(session):
    while _CONTROLLER:
        _CONTROLLER.pop().stop()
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
    starts its own. On several workers, the controller's one cluster (tests/parallel.py)."""
    folder = shared_folder()
    if folder is not None:
        address = wait_for(folder / CLUSTER, 1800, "the controller's session cluster")
        assert address.startswith("tcp://"), (
            address, (folder / "session_cluster.log").read_text()[-3000:])
        yield address
        return
    log = tmp_path_factory.mktemp("dask") / "session_cluster.log"
    with open(log, "w") as errors:
        process = subprocess.Popen(
            [sys.executable, str(HERE / "session_cluster.py")], cwd=ROOT,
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
