"""A controller reads only what a real controller has: its measured state, the reference, its
own commands and the arm's status (never a disturbance, the outage gate, the true delay or the
plant's other outputs). Each built-in controller's diagram is walked here, independently of
``scenario.information``; then leaks wired on purpose must fail the build, naming them."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, PassThrough

from sot2_drake.scenario import wiring as wiring_module
from sot2_drake.scenario.information import InformationLeak, check_information
from sot2_drake.scenario.schema import scenario_from_text, with_text
from sot2_drake.scenario.wiring import build_diagram
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.controllers import CONTROLLERS, register_controller
from sot2_drake.systems.registry import CONTROLLER_CONFIGS, ControllerPorts, Wiring

# Every disturbance at once: jitter, interference, a true delay of 3 periods, an outage and a
# noisy sensor, on the paper's arm with the controllers' masses wrong.
EVERYTHING = """
name: everything
arm: !PaperArmConfig {}
duration: 0.05
metrics: {transient: 0.01}
controller_model: {mass_scale: 0.8}
disturbances:
  base_jitter: {enabled: true}
  signal_interference: {enabled: true}
  command_delay_periods: 3
  outage_until: 0.01
  measurement_noise: {position_std: [1.0e-4], velocity_std: [1.0e-3]}
"""
BUILT_IN = ("smc", "t1", "t2", "smc_i", "idc", "pid", "adaptive")
MEASURED = {("measurement_noise", "estimated_state"), ("reference", "desired_state"),
            ("reference", "desired_acceleration"), ("arm_status", "y"),
            ("arm_status", "generalized_force")}
"""(system, output port) a controller may read from outside its own systems."""
FORBIDDEN = {"base_jitter", "signal_interference", "add_interference", "command_delay",
             "control_outage", "plant", "coulomb_friction", "applied_forces"}


def _sources(diagram, systems):
    """(controller input, source system name, source port name) for every controller input
    fed from outside the controller's systems: read off the diagram's connection map."""
    ours = {id(system) for system in systems}
    found = []
    for (sink, i), (source, j) in diagram.connection_map().items():
        if id(sink) in ours and id(source) not in ours:
            found.append((f"{sink.get_name()}.{sink.get_input_port(i).get_name()}",
                          source.get_name(), source.get_output_port(j).get_name()))
    return found


@pytest.mark.parametrize(("controller", "preset"), [
    *((name, "default") for name in BUILT_IN), ("t1", "paper"), ("t2", "paper")])
def test_every_controller_reads_only_the_measured_state_the_reference_and_the_status(
        controller, preset):
    scenario = with_text(scenario_from_text(EVERYTHING), f"fuzzy: {{preset: {preset}}}")
    built = build_diagram(with_text(scenario, f"controller: {controller}"))
    sources = _sources(built.diagram, built.controller.systems)
    assert sources, "a controller reads nothing"
    for port, system, output in sources:
        assert (system, output) in MEASURED, f"{port} reads {system}.{output}"
        assert system not in FORBIDDEN
    names = {system.get_name() for system in built.controller.systems}
    assert not names & FORBIDDEN  # the true delay and the gate are the arm's, not the controller's
    if controller in ("t1", "t2") and preset == "default":
        # the residual fit's torque is its own command, the outage known from the status only
        compensator = built.diagram.GetSubsystemByName(f"{controller}_compensator")
        assert isinstance(compensator, FuzzyCompensator)
        assert (f"{controller}_compensator.reported_torque", "arm_status",
                "generalized_force") in sources  # EVERYTHING has an outage
        assert not any(port.endswith("commanded_torque") for port, _, _ in sources)


def test_a_believed_delay_is_part_of_the_controller_and_the_true_one_is_not():
    scenario = with_text(scenario_from_text(EVERYTHING),
                         "controller: t2\ncontroller_model: {command_delay_periods: 2}")
    built = build_diagram(scenario)
    names = {system.get_name() for system in built.controller.systems}
    assert "believed_command_delay" in names and "command_delay" not in names
    delay = built.diagram.GetSubsystemByName("believed_command_delay")
    compensator = built.diagram.GetSubsystemByName("t2_compensator")
    feeds = built.diagram.connection_map()
    port = compensator.GetInputPort("commanded_torque").get_index()
    assert feeds[(compensator, port)][0] is delay


def test_the_old_wiring_to_the_gated_torque_is_refused():
    """Before: the compensator read the torque after the interference, the true delay and the
    outage gate. Wired so again on purpose (the scenario's own torque path, by hand), the check
    fails naming the gate and what feeds it."""
    scenario = with_text(scenario_from_text(EVERYTHING),
                         "controller: t2\nfuzzy: {preset: paper, freeze_when_saturated: true}")
    builder = DiagramBuilder()
    compensator = builder.AddNamedSystem("t2_compensator", scenario.fuzzy.make_compensator(
        3, scenario.control_period, effort_limits=np.full(3, 100.0)))
    measured = []
    for name in ("estimated_state", "desired_state"):
        source = builder.AddNamedSystem(name, ConstantVectorSource(np.zeros(6)))
        builder.Connect(source.get_output_port(), compensator.GetInputPort(name))
        measured.append(source.get_output_port())
    torque = wiring_module._add_torque_path(builder, compensator.GetOutputPort("compensation"),
                                            scenario, 3, {})
    builder.Connect(torque, compensator.GetInputPort("commanded_torque"))
    diagram = builder.Build()
    with pytest.raises(InformationLeak, match=(
            r"t2_compensator\.commanded_torque reads control_outage\.generalized_force "
            r"\(fed by command_delay.*add_interference.*signal_interference")):
        check_information(diagram, [compensator], measured)
    check_information(diagram, [compensator], [*measured, torque])  # trusted: no complaint


@pytest.fixture
def leaky_controllers():
    saved = [(table, dict(table)) for table in (CONTROLLERS, CONTROLLER_CONFIGS)]

    def reads(system_name: str, port_name: str):
        def build(wiring: Wiring) -> ControllerPorts:
            ports = CONTROLLERS["pid"](wiring)
            builder, n = wiring.builder, wiring.num_joints
            spy = builder.AddNamedSystem("spy", PassThrough(n))
            source = builder.GetSubsystemByName(system_name).GetOutputPort(port_name)
            builder.Connect(source, spy.get_input_port())
            total = builder.AddNamedSystem("pid_plus_spy", Adder(2, n))
            builder.Connect(ports.generalized_force, total.get_input_port(0))
            builder.Connect(spy.get_output_port(), total.get_input_port(1))
            return ControllerPorts(total.get_output_port(), ports.diagnostics)
        return build

    register_controller("reads_jitter", reads("base_jitter", "generalized_force"))
    register_controller("reads_acceleration", reads("plant", "generalized_acceleration"))
    yield
    for table, before in saved:
        table.clear()
        table.update(before)


@pytest.mark.parametrize(("controller", "leak"), [
    ("reads_jitter", r"spy\.u reads base_jitter\.generalized_force"),
    ("reads_acceleration", r"spy\.u reads plant\.generalized_acceleration"),
])
def test_a_controller_that_reads_a_disturbance_or_the_plant_is_refused(
        leaky_controllers, controller, leak):
    scenario = with_text(scenario_from_text(EVERYTHING), f"controller: {controller}")
    with pytest.raises(InformationLeak, match=leak):
        build_diagram(scenario)


def test_the_true_state_is_refused_where_a_sensor_measures_it(leaky_controllers):
    register_controller("reads_true_state", _reads_true_state)
    with pytest.raises(InformationLeak, match=r"reads plant\.state"):
        build_diagram(with_text(scenario_from_text(EVERYTHING), "controller: reads_true_state"))


def _reads_true_state(wiring: Wiring) -> ControllerPorts:
    ports = CONTROLLERS["smc"](wiring)
    spy = wiring.builder.AddNamedSystem("spy", PassThrough(2 * wiring.num_joints))
    wiring.builder.Connect(wiring.builder.GetSubsystemByName("plant").get_state_output_port(),
                           spy.get_input_port())
    return ports


def test_the_status_reports_zero_and_the_compensator_freezes_on_it():
    """The compensator's update with ``reported_torque`` all zero is its update with no torque
    applied (frozen, τ_applied = 0); with any non-zero report the torque it uses is its own
    command, whatever the report says."""
    scenario = with_text(scenario_from_text(EVERYTHING), "controller: t2")
    built = build_diagram(scenario)
    compensator = built.diagram.GetSubsystemByName("t2_compensator")
    rng = np.random.default_rng(4)

    def update(commanded, reported):
        context = compensator.CreateDefaultContext()
        for name, value in (("estimated_state", rng_state), ("desired_state", rng_desired),
                            ("desired_acceleration", np.zeros(3)),
                            ("commanded_torque", commanded), ("reported_torque", reported)):
            compensator.GetInputPort(name).FixValue(context, value)
        values = []
        for _ in range(3):
            state = compensator.EvalUniquePeriodicDiscreteUpdate(context)
            context.SetDiscreteState(state)
            values.append(np.array(context.get_discrete_state(0).get_value()))
        return np.concatenate(values)

    rng_state, rng_desired = rng.normal(size=6) * 0.1, rng.normal(size=6) * 0.1
    command = rng.normal(size=3) * 5.0
    with_report = update(command, rng.normal(size=3))
    np.testing.assert_array_equal(update(command, command), with_report)
    np.testing.assert_array_equal(update(command, np.zeros(3)), update(np.zeros(3), np.zeros(3)))
    assert not np.array_equal(update(command, np.zeros(3)), with_report)


def test_a_driver_that_adds_gravity_and_limits_the_rate_is_the_arms_not_the_controllers():
    scenario = with_text(scenario_from_text(EVERYTHING), "controller: t2\ndriver: "
                         "{compensates_gravity: true, torque_rate_limit: [1.0e5]}")
    built = build_diagram(scenario)
    names = {system.get_name() for system in built.controller.systems}
    assert {"model_gravity", "gravity_left_to_driver", "torque_rate_limiter"} <= names
    assert not names & {"driver_gravity", "driver_adds_gravity", "driver_rate_check"}
    for port, system, output in _sources(built.diagram, built.controller.systems):
        assert (system, output) in MEASURED, f"{port} reads {system}.{output}"
