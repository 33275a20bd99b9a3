"""The compiled kernels on numba's generic CPU target: the same comparisons with NumPy and
Drake as on the host's target, within the same round-off bounds (tests/roundoff.py).

numba compiles for the host CPU unless told otherwise (``NUMBA_CPU_NAME`` and
``NUMBA_CPU_FEATURES`` unset: the machine's vector width and instructions), so the suite run on
one machine tests one target. Here a fresh process compiles the kernels for ``generic``
(baseline x86-64 or arm64, no host-specific instructions) into an empty cache and runs a
kernel comparison of the evolving cycle and of the inverse dynamics."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from parallel import shared_folder, wait_for, write_whole

numba = pytest.importorskip("numba")

ROOT = Path(__file__).resolve().parents[1]

GENERIC_TESTS = (
    "tests/test_fuzzy_evolving_kernel.py::test_compensator_sized_networks[3-3-7-10-10]",
    "tests/test_inverse_dynamics_kernel.py::"
    "test_compiled_inverse_dynamics_equals_drake_on_the_bench_arms[chain_7dof]",
)


def test_the_kernels_are_compiled_for_the_host_by_default():
    """What the test below adds: without the variables numba targets this machine's CPU."""
    if os.environ.get("NUMBA_CPU_NAME") or os.environ.get("NUMBA_CPU_FEATURES"):
        pytest.skip("this run sets NUMBA_CPU_NAME / NUMBA_CPU_FEATURES itself")
    assert numba.config.CPU_NAME is None and numba.config.CPU_FEATURES is None


class GenericRun:
    """The generic-target run, a fresh process that compiles the kernels into an empty cache
    (the slowest single check of the suite, a minute of compilation on one core): started in
    the background as soon as the session has collected the test (tests/conftest.py calls
    :func:`start_in_background`), so that it compiles beside the rest of the suite on the
    machine's other core, and waited for by the test. On several workers the controller starts
    it, in the folder it shares with them, and the worker whose test it is only waits for it
    (``start=False``): its output and then its exit code appear in ``folder``."""

    def __init__(self, folder: Path | None = None, start: bool = True) -> None:
        import tempfile

        self.folder = folder or Path(tempfile.mkdtemp(prefix="sot2_generic_"))
        self.owned = folder is None  # its folder removed by stop()
        self.cache = self.folder / "cache"
        self.env = {**os.environ, "NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(self.cache),
                    "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        self.env.pop("NUMBA_CPU_FEATURES", None)
        self.process = None
        if start:
            self.folder.mkdir(exist_ok=True)
            with open(self.folder / "output.txt", "w") as output:
                self.process = subprocess.Popen(
                    [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                     "-p", "no:xdist", *GENERIC_TESTS],
                    cwd=ROOT, env=self.env, stdout=output, stderr=subprocess.STDOUT, text=True)
            threading.Thread(target=self._record, daemon=True).start()

    def _record(self) -> None:
        write_whole(self.folder / "returncode", str(self.process.wait()))

    def wait(self, timeout: float) -> tuple[int, str]:
        code = wait_for(self.folder / "returncode", timeout, "the generic-target run")
        return int(code), (self.folder / "output.txt").read_text()

    def stop(self) -> None:
        import shutil

        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        if self.owned:
            shutil.rmtree(self.folder, ignore_errors=True)


_RUN: list[GenericRun] = []


def start_in_background(shared: Path | None = None) -> GenericRun:
    """Called by tests/conftest.py once the session has selected a test of this module (by
    the controller of several workers with the folder it shares with them), and by the test."""
    if shared is not None:  # the controller's: stopped by it
        return GenericRun(shared / "generic")
    if not _RUN:
        folder = shared_folder()
        started = folder is not None and (folder / "generic").exists()
        _RUN.append(GenericRun(folder / "generic", start=False) if started else GenericRun())
    return _RUN[0]


def stop_in_background() -> None:
    """Called by tests/conftest.py at the end of the session."""
    while _RUN:
        _RUN.pop().stop()


def test_kernel_comparisons_pass_on_the_generic_target():
    run = start_in_background()  # the run tests/conftest.py has started, if it has
    check = subprocess.run(
        [sys.executable, "-c", "import numba; print(numba.config.CPU_NAME)"], env=run.env,
        capture_output=True, text=True, timeout=120, check=False)
    assert check.stdout.strip() == "generic", check.stderr
    code, output = run.wait(timeout=1200)
    assert code == 0, output[-6000:]
    assert f"{len(GENERIC_TESTS)} passed" in output, output[-2000:]
    assert any(run.cache.rglob("*.nbi")), "nothing was compiled into the new cache"
