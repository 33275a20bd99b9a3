"""The arm's driver (``driver:``): gravity compensation from the driver's own model with the
controller sending its torque minus its model's gravity, and the torque-rate limit (limited
by the controller before sending and reported, or refused by the driver, naming it)."""

import re

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from sot2_drake.cli import main
from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.schema import scenario_from_text, with_text
from sot2_drake.scenario.wiring import SimulationError, build_diagram, simulate
from sot2_drake.systems.controller_model import ControllerModel
from sot2_drake.systems.driver import TorqueRateLimiter, add_gravity_offload

BASE = """
name: driver
arm: !PaperArmConfig {}
controller: smc
duration: 3.0
metrics: {transient: 1.0}
"""


def gravity(scenario, q: np.ndarray, mass_scale: float = 1.0) -> np.ndarray:
    """G(q) of the scenario's nominal arm with its masses times ``mass_scale``, from Drake."""
    model = ControllerModel(scenario.arm.recipe(scenario.base_directory), mass_scale=mass_scale)
    plant, context = model.plant_and_context()
    plant.SetPositions(context, q)
    return -plant.CalcGravityGeneralizedForces(context)


def test_the_offload_sends_the_torque_minus_the_models_gravity_at_the_sample():
    scenario = scenario_from_text(BASE)
    model = scenario.controller_model.model(scenario.arm.recipe(scenario.base_directory))
    plant, context = model.plant_and_context()
    builder = DiagramBuilder()
    torque = builder.AddSystem(ConstantVectorSource(np.array([10.0, -20.0, 30.0])))
    q = np.array([0.3, -0.7, 1.1])
    state = builder.AddSystem(ConstantVectorSource(np.concatenate((q, np.zeros(3)))))
    sent, left = add_gravity_offload(builder, torque.get_output_port(),
                                     state.get_output_port(), plant, context, 0.001)
    builder.ExportOutput(sent, "sent")
    builder.ExportOutput(left, "left")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.0005)  # after the sample at t = 0
    expected = np.array([10.0, -20.0, 30.0]) - gravity(scenario, q)
    context = simulator.get_context()
    np.testing.assert_allclose(diagram.GetOutputPort("sent").Eval(context), expected,
                               rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    np.testing.assert_allclose(diagram.GetOutputPort("left").Eval(context), gravity(scenario, q),
                               rtol=1e-12)


def test_the_driver_compensates_gravity_and_the_loop_still_tracks():
    """With the driver adding its own G(q): the SMC's exact-model error stays at the level of
    the run without a driver (the driver's continuous G(q) even removes the sampled gravity's
    share: observed 0.04–0.09 mrad vs 0.08–0.25 after the transient); with the driver's model
    20 % heavy the SMC sees its error and t2 removes it (below smc on every joint)."""
    base = scenario_from_text(BASE)
    without = simulate(base).metrics.rmse_after_transient
    driven = simulate(with_text(base, "driver: {compensates_gravity: true}"))
    assert np.all(driven.metrics.rmse_after_transient < 2.0 * without)
    heavy = "driver: {compensates_gravity: true, gravity_mass_scale: 1.2}"
    smc = simulate(with_text(base, heavy)).metrics.rmse_after_transient
    t2 = simulate(with_text(base, heavy + "\ncontroller: t2")).metrics.rmse_after_transient
    assert np.all(smc > 10.0 * without)  # the driver's gravity error reaches the loop
    assert np.all(t2 < 0.1 * smc)


def test_the_controller_sends_its_torque_minus_gravity_and_learns_from_the_full_torque():
    scenario = with_text(scenario_from_text(BASE),
                         "controller: t2\ndriver: {compensates_gravity: true}")
    built = build_diagram(scenario)
    names = {system.get_name() for system in built.controller.systems}
    assert {"model_gravity", "gravity_left_to_driver"} <= names  # the controller's
    assert "driver_gravity" not in names  # the arm's
    run = simulate(scenario, built=built)
    times, sent = run.logs["sent_torque"]
    _, full = run.logs["controller_torque"]
    _, state = run.logs["state"]
    # At each sample k ≥ 1 (the logs see the values held over the period before): the sent
    # torque is the full torque minus G(q) at the previous sample.
    for k in (5, 500, 2500):
        np.testing.assert_allclose(full[:, k] - sent[:, k], gravity(scenario, state[:3, k - 1]),
                                   rtol=1e-9, atol=1e-9 * np.abs(full[:, k]).max())


RATE = """
initial_state: {on_reference: false, positions: [0.05, -0.05, 0.05]}
driver: {torque_rate_limit: [20000.0]}
"""


def test_the_rate_limit_holds_in_the_sent_commands_and_is_reported():
    scenario = with_text(scenario_from_text(BASE), RATE + "controller: t2")
    free = simulate(with_text(scenario_from_text(BASE), RATE.replace(
        "driver: {torque_rate_limit: [20000.0]}", "") + "controller: t2"))
    _, torque = free.logs["controller_torque"]
    assert np.abs(np.diff(torque, axis=1)).max() / 0.001 > 20000.0  # it would break the limit
    run = simulate(scenario)
    assert run.status == "ok"
    _, sent = run.logs["sent_torque"]
    rate = np.abs(np.diff(sent[:, 1:], axis=1)) / 0.001  # from the first command on
    slack = 4 * np.finfo(float).eps * np.abs(sent).max() / 0.001
    assert rate.max() <= 20000.0 + slack
    _, limited = run.logs["rate_limited_periods"]
    assert limited[0, -1] >= 1 and limited[0, -1] == limited.max()
    # reported with the run, not silently clipped: the count of the periods it clipped
    clipped = np.any(np.abs(np.diff(sent, axis=1)) >= 20000.0 * 0.001 * (1 - 1e-9), axis=0)
    assert run.rate_limited_periods == run.summary()["rate_limited_periods"] >= clipped.sum()
    assert free.rate_limited_periods is None and "rate_limited_periods" not in free.summary()


def test_the_command_line_reports_the_limited_periods(tmp_path, capsys):
    path = tmp_path / "rate.yaml"
    path.write_text(BASE + RATE)
    assert main(["run", str(path), "--controller", "t2", "--duration", "1.5",
                 "--set", "metrics.transient=0.5"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"the command's torque rate was limited in [1-9]\d* of 1500 periods "
                     r"\(driver\.torque_rate_limit\)", out)


TIGHT_RATE = """
reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0], phase: [0.0],
            offset: [0.0, 0.3, -0.3]}
initial_state: {on_reference: true}
controller_model: {mass_scale: 0.7}
driver: {torque_rate_limit: [2000.0]}
metrics: {transient: 1.5}
"""


def test_the_compensator_stops_learning_while_its_command_is_rate_limited():
    """Anti-windup: on the paper arm with masses 30 % wrong and 2000 N·m/s, the commands are
    clipped in about half the periods. Learning on through them (the weights adapt to an error
    the clipped torque leaves) diverged at 1.79 s; frozen in those periods, as while saturated,
    t2 ends 26-62× below smc (observed 0.001-0.008 rad against 0.05-0.38)."""
    scenario = with_text(scenario_from_text(BASE), TIGHT_RATE)
    smc = simulate(scenario)
    built = build_diagram(with_text(scenario, "controller: t2"))
    compensator = built.diagram.GetSubsystemByName("t2_compensator")
    limiter = built.diagram.GetSubsystemByName("torque_rate_limiter")
    feeds = built.diagram.connection_map()
    port = compensator.GetInputPort("command_limited")
    assert feeds[(compensator, port.get_index())] == (  # the controller's own limiter
        limiter, limiter.GetOutputPort("limited").get_index())
    frozen = simulate(with_text(scenario, "controller: t2"), built=built)
    free = simulate(with_text(scenario, "controller: t2\nfuzzy: {freeze_when_saturated: false}"))
    assert smc.status == frozen.status == "ok" and free.status == "diverged"
    assert frozen.rate_limited_periods > 500
    assert np.all(frozen.metrics.rmse_after_transient < 0.1 * smc.metrics.rmse_after_transient)


def test_a_command_over_the_rate_limit_is_refused_naming_the_joint_and_the_rate():
    scenario = with_text(with_text(scenario_from_text(BASE), RATE + "controller: t2"),
                         "driver: {torque_rate_limit: [20000.0], limit_rate: false}")
    with pytest.raises(SimulationError, match=(
            r"the driver rejected the command of t = \d\.\d{4} s: joint \d's torque changed at "
            r"[\d.e+]+ N·m/s, above driver\.torque_rate_limit 20000 N·m/s")):
        simulate(scenario)


def test_the_limiter_clips_each_step_to_the_rate_times_the_period():
    limiter = TorqueRateLimiter(2, [100.0, 1000.0], 0.001)
    sub = limiter.CreateDefaultContext()
    port = limiter.GetInputPort("generalized_force")
    outputs, flags = [], []
    for value in ([5.0, 5.0], [5.0, 5.0], [9.0, 9.0], [-9.0, 9.0]):
        port.FixValue(sub, np.array(value))
        outputs.append(limiter.GetOutputPort("generalized_force").Eval(sub).copy())
        flags.append(limiter.GetOutputPort("limited").Eval(sub)[0])
        state = limiter.EvalUniquePeriodicDiscreteUpdate(sub)
        sub.SetDiscreteState(state)
        sub.SetTime(sub.get_time() + 0.001)
    # the first command passes; then each step is at most 0.1 and 1.0 N·m
    np.testing.assert_allclose(outputs, [[5.0, 5.0], [5.0, 5.0], [5.1, 6.0], [5.0, 7.0]])
    assert flags == [0.0, 0.0, 1.0, 1.0]  # the command it passes now is clipped
    assert limiter.GetOutputPort("limited_periods").Eval(sub)[0] == 2.0


@pytest.mark.parametrize(("text", "message"), [
    ("driver: {torque_rate_limit: [-5.0]}", r"driver\.torque_rate_limit.*> 0"),
    ("driver: {gravity_mass_scale: 0.0}", r"driver\.gravity_mass_scale.*> 0"),
    ("driver: {compensates_gravity: yes_please}", r"driver"),
    ("driver: {torque_rate_limit: [1.0, 2.0]}", r"driver.*torque_rate_limit"),
])
def test_bad_driver_blocks_are_refused_by_name(text, message):
    with pytest.raises((ScenarioError, ValueError), match=message):
        build_diagram(with_text(scenario_from_text(BASE), text))
