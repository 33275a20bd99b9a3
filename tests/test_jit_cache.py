"""numba's on-disk cache of the core's kernels notices an edit in a file a kernel calls into
(sot2_drake/core/jit.py), so a stale compiled kernel is never loaded."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sot2_drake.core import jit

CORE = Path(jit.__file__).resolve().parent

CALLEE = "from sot2_drake.core.jit import jit\n\n\n@jit\ndef value():\n    return {}\n"
CALLER = ("from sot2_drake.core.jit import jit\nfrom sot2_drake.core.probe_callee import value"
          "\n\n\n@jit\ndef call():\n    return value()\n")
RUN = ("from sot2_drake.core.probe_caller import call\n"
       "print(call(), call.stats.cache_hits.__len__() > 0 and sum(call.stats.cache_hits.values()))")


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed")
def test_an_edit_in_a_callee_recompiles_the_caller(tmp_path):
    package = tmp_path / "sot2_drake"
    (package / "core").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    for source in CORE.glob("*.py"):
        shutil.copy(source, package / "core" / source.name)
    (package / "core" / "probe_caller.py").write_text(CALLER)
    callee = package / "core" / "probe_callee.py"
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    env["PYTHONPATH"] = str(tmp_path)

    def run() -> tuple[str, str]:
        out = subprocess.run([sys.executable, "-c", RUN], env=env, cwd=tmp_path, text=True,
                             capture_output=True, timeout=300, check=True).stdout.split()
        return out[0], out[1]

    callee.write_text(CALLEE.format("1.0"))
    assert run() == ("1.0", "False")  # compiled, written to the cache
    assert run()[0] == "1.0" and run()[1] not in ("False", "0")  # loaded from the cache
    # the callee's file changes (same size: numba's own mtime-and-size stamp of the caller's
    # file would not see it at all); the caller must not come back stale from its cache
    callee.write_text(CALLEE.format("2.0"))
    assert run() == ("2.0", "False")
