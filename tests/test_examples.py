"""The examples run and agree with the scenario path they mirror."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from sot2_drake.scenario.schema import load_scenario
from sot2_drake.scenario.wiring import simulate

ROOT = Path(__file__).resolve().parents[1]


def test_hand_composed_diagram_matches_the_scenario():
    completed = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "compose_smc_diagram.py")],
        capture_output=True, text=True, timeout=300, check=True,
    )
    printed = np.array([float(v) for v in re.findall(r"RMSE ([0-9.e+-]+) rad", completed.stdout)])
    assert printed.shape == (3,)
    scenario = simulate(load_scenario(ROOT / "diagrams" / "smc_sine.yaml"))
    # The example uses Drake's default error-controlled integrator, the scenario fixed-step RK3.
    np.testing.assert_allclose(printed, scenario.metrics.rmse, atol=1e-5)
    assert np.all(printed < 1e-3)
