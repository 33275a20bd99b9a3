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
from pathlib import Path

import pytest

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


def test_kernel_comparisons_pass_on_the_generic_target(tmp_path):
    env = {**os.environ, "NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("NUMBA_CPU_FEATURES", None)
    check = subprocess.run(
        [sys.executable, "-c", "import numba; print(numba.config.CPU_NAME)"], env=env,
        capture_output=True, text=True, timeout=120, check=False)
    assert check.stdout.strip() == "generic", check.stderr
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *GENERIC_TESTS],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200, check=False)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert f"{len(GENERIC_TESTS)} passed" in run.stdout, run.stdout[-2000:]
    assert any((tmp_path / "cache").rglob("*.nbi")), "nothing was compiled into the new cache"
