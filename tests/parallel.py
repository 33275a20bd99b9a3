"""The suite on several worker processes (pytest-xdist), the default where the machine has two
cores or more (tests/conftest.py): what the controller does once for its workers.

Each worker is a fresh interpreter. Left alone, each would compile numba's kernels into a
cold cache itself (the same minute and a half twice, and a "compiling …" line on the stderr
of whichever test got there first), start its own session Dask cluster and its own
generic-target run (tests/test_portable_numerics.py). So the controller, before its workers
run a test:

* compiles every kernel once (``warm_up_kernels``, what ``sot2-drake warm-up`` does), in
  processes of its own, two modules at a time on the two cores; the workers wait for it
  before their first test (:func:`wait_for_warm_up`), so the cache they load is warm;
* starts the generic-target run (it compiles into a cache of its own) once the first half of
  the warm-up is done, and the session's Dask cluster once all of it is;
* tells its workers where all that is through one folder, :data:`SHARED` in the environment
  they inherit.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sot2_drake.systems.kernels import WARM_UP_MODULES

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

SHARED = "SOT2_TESTS_SHARED"
"""The environment variable that names the controller's folder for its workers."""

WARM = "warm-up.done"
SLOWEST = "sot2_drake.core.fuzzy.cycle_kernel"
PERIOD = "sot2_drake.core.fuzzy.period_kernel"  # its warm_up() warms the cycle too
CLUSTER = "cluster.address"


def shared_folder() -> Path | None:
    """The controller's folder, in one of its workers (None outside pytest-xdist)."""
    folder = os.environ.get(SHARED)
    return Path(folder) if folder else None


def put_tree_on_path() -> None:
    """Every process the tests start (the CLI, the co-simulation's sides, the workers, the
    helpers here) imports the tree under test, as the tests do, and so loads the kernels its
    numba cache holds, not those of an installed copy (``pip install .``), whose cache is
    cold: ``PYTHONPATH`` starts with the tree."""
    paths = [path for path in os.environ.get("PYTHONPATH", "").split(os.pathsep) if path]
    if str(ROOT) not in paths:
        os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *paths])


def wait_for(path: Path, timeout: float, what: str) -> str:
    """The text of ``path`` once it exists (files here are written whole, then renamed)."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what}: {path} did not appear within {timeout:.0f} s")
        time.sleep(0.2)
    return path.read_text()


def write_whole(path: Path, text: str) -> None:
    """``text`` into ``path`` so that a reader never sees half of it."""
    part = path.with_name(path.name + ".part")
    part.write_text(text)
    part.replace(path)


def wait_for_warm_up(timeout: float = 1800.0) -> None:
    """In a worker: returns once the controller's warm-up has ended (whatever its outcome: a
    kernel that fails to compile fails the tests that use it)."""
    folder = shared_folder()
    if folder is not None:
        wait_for(folder / WARM, timeout, "the controller's numba warm-up")


class Controller:
    """The controller's share of the session: the warm-up, the session cluster and the
    background runs, started by :meth:`start`, ended by :meth:`stop`."""

    def __init__(self, folder: Path, starters: list[Callable[[], Any]]) -> None:
        self.folder = folder
        self.starters = starters  # each starts a background run, returns it (with its stop())
        self.background: list = []
        self.processes: list[subprocess.Popen] = []
        self.cluster: subprocess.Popen | None = None
        self.thread = threading.Thread(target=self._warm_then_cluster, daemon=True)

    def start(self) -> None:
        os.environ[SHARED] = str(self.folder)  # the workers, started next, inherit it
        self.thread.start()

    def _run(self, args: list[str], log: str, **kwargs) -> subprocess.Popen:
        with open(self.folder / log, "w") as errors:
            process = subprocess.Popen([sys.executable, *args], cwd=ROOT,
                                       stderr=errors, text=True, **kwargs)
        self.processes.append(process)
        return process

    def _warm_then_cluster(self) -> None:
        # The fuzzy cycle (half of the compilation) and the other modules on a core each,
        # then the rest (the compensator's period, ``warm_up_kernels``) once they are cached.
        split = [[SLOWEST], [name for name in WARM_UP_MODULES if name not in (SLOWEST, PERIOD)]]
        parts = [self._run(["-c", "from sot2_drake.systems.kernels import warm_up_modules\n"
                                  f"warm_up_modules(only={names!r})"],
                           f"warm-up-{index}.log", stdout=subprocess.DEVNULL)
                 for index, names in enumerate(split)]
        codes = [part.wait() for part in parts]
        self.background = [start() for start in self.starters]
        warm = self._run(["-c", "from sot2_drake.scenario.warmup import warm_up_kernels\n"
                                "warm_up_kernels()"], "warm-up.log", stdout=subprocess.DEVNULL)
        write_whole(self.folder / WARM, str([*codes, warm.wait()]))
        self.cluster = self._run([str(HERE / "session_cluster.py")], "session_cluster.log",
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        write_whole(self.folder / CLUSTER, self.cluster.stdout.readline().strip())

    def stop(self) -> None:
        import shutil

        for item in self.background:
            item.stop()
        for process in self.processes:
            if process is self.cluster:
                process.stdin.close()  # the cluster closes, then its process ends
            elif process.poll() is None:
                process.kill()  # a warm-up still compiling when the session was stopped
        for process in self.processes:
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        shutil.rmtree(self.folder, ignore_errors=True)
