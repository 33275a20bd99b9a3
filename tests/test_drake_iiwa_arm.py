"""Drake's own simulated iiwa driver stack as the arm side (``--arm-side drake-iiwa``)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from sot2_drake.cli import main
from sot2_drake.deploy.drake_iiwa_arm import (
    drake_iiwa_problem,
    run_drake_iiwa_in_process,
)
from sot2_drake.scenario.schema import scenario_from_text
from sot2_drake.scenario.wiring import simulate

if importlib.util.find_spec("cmeel") is None:  # the extra `robots` (in `test`) brings it
    pytest.skip("example-robot-data is not installed", allow_module_level=True)

DEPLOYMENT = """
name: drake_iiwa
arm: !RobotConfig {name: panda, rotor_inertia: [0.605721456, 0.605721456, 0.462474144,
                                                0.462474144, 0.205544064, 0.205544064, 0.205544064]}
reference: {amplitude: [0.5], angular_frequency: [1.0], phase: [0.0],
            offset: [0, 0, 0, -1.571, 0, 1.867, 0]}
initial_state: {on_reference: false, positions: [0.05, 0, 0, -1.5, 0, 1.9, 0.05]}
controller: smc
control_period: 0.005
smc: {surface_gain: [2.0], feedback_bandwidth: 10.0}
driver: {compensates_gravity: true}
duration: 0.6
metrics: {transient: 0.3}
"""


@pytest.mark.parametrize("controller", ["smc", "t2"])
def test_drake_driver_stack_in_lockstep_is_the_in_process_run_to_rounding(tmp_path, controller):
    """Drake's BuildIiwaControl (torque_only: τ + G(q) of the driver's model, applied from the
    simulator's first poll after the command arrived) stepped one status period at a time with
    our controller equals ``simulate`` of the same file with ``driver: {compensates_gravity:
    true}`` and no command delay: the conventions, checked exactly, for the SMC and for t2
    (whose compensator reads the status's commanded torque, one status late)."""
    text = DEPLOYMENT.replace("controller: smc", f"controller: {controller}")
    scenario = scenario_from_text(text, str(tmp_path / "drake_iiwa.yaml"))
    single = simulate(scenario)
    arm, controller = run_drake_iiwa_in_process(scenario)
    times, state = arm.logs()["state"]
    np.testing.assert_array_equal(times, single.logs["state"][0])
    # to rounding: Drake adds G(q) + τ in its own order (observed ≤ 1e-15 rad; a convention
    # off by a period or by a gravity term would differ by > 1e-4)
    np.testing.assert_allclose(state, single.logs["state"][1], rtol=0, atol=1e-10)
    assert controller.commands_sent == round(0.6 / 0.005)
    assert np.max(np.abs(arm.command_latencies())) < 1e-9  # each applied at its status time
    assert np.max(np.abs(state[0] - 0.05)) > 1e-3  # the arm moved: not a trivial agreement
    if controller == "t2":  # and t2 does better than the SMC there on every joint
        smc = simulate(scenario_from_text(DEPLOYMENT, str(tmp_path / "smc.yaml")))
        assert np.all(single.metrics.rmse_after_transient < smc.metrics.rmse_after_transient)


PAPER_ARM = """
name: three_joints
arm: !PaperArmConfig {}
control_period: 0.005
driver: {compensates_gravity: true}
duration: 0.6
metrics: {transient: 0.3}
"""


@pytest.mark.parametrize("text, needs", [
    (PAPER_ARM, "a 7-joint arm (this one has 3)"),
    (DEPLOYMENT.replace("control_period: 0.005", "control_period: 0.001"),
     "control_period: 0.005"),
    (DEPLOYMENT.replace("{compensates_gravity: true}",
                        "{compensates_gravity: true, messages: panda}"), "driver.messages: iiwa"),
])
def test_drake_driver_stack_refuses_what_it_cannot_run(tmp_path, capsys, text, needs):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    assert needs in drake_iiwa_problem(scenario_from_text(text, str(path)))
    assert main(["cosim", str(path), "--arm-side", "drake-iiwa", "--lcm", "memq://"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and needs in error[0]
