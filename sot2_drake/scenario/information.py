"""The controller in a scenario's diagram, and what it may read, checked on the built diagram.

:func:`add_controller` adds the scenario's controller (from the registry), its own commanded
torque fed back to the inputs that want it through the delay it believes in (the arm's status
it may read is :func:`sot2_drake.scenario.plant_side.add_arm_status`).

A controller reads only what a real controller has: its measured state, the reference, its own
model, the commands it sent and what the arm's status reports. Never a disturbance, the outage
gate, the true command delay or the simulated plant's other outputs. :func:`build_diagram
<sot2_drake.scenario.wiring.build_diagram>` and the co-simulation's controller side call
:func:`check_information` on every diagram they build: the controller's systems are those its
builder added, and each of their input ports fed from outside them must be fed by one of the
allowed ports, or the build fails naming the input and what feeds it.
"""

from collections.abc import Collection, Iterable
from dataclasses import dataclass, replace

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort, System
from pydrake.systems.primitives import Adder

from sot2_drake.scenario.controller_config import resolve_feedback_gain
from sot2_drake.scenario.schema import Scenario
from sot2_drake.systems.arm import ArmRecipe, joint_effort_limits
from sot2_drake.systems.controller_model import ControllerModel
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.disturbances import add_command_delay
from sot2_drake.systems.driver import TorqueRateLimiter, add_gravity_offload
from sot2_drake.systems.reference import Reference
from sot2_drake.systems.registry import ControllerPorts, Section, Wiring


class InformationLeak(RuntimeError):
    """A controller's input is fed by something a real controller could not read."""


def _name(system: System, port_name: str) -> str:
    return f"{system.get_name()}.{port_name}"


def controller_sources(
    diagram: Diagram, controller_systems: Iterable[System]
) -> dict[str, tuple[System, OutputPort]]:
    """Each input port of ``controller_systems`` fed from outside them (``"system.port"``),
    with the system and output port that feeds it."""
    ours = {id(system) for system in controller_systems}
    sources = {}
    for (system, input_index), (source, output_index) in diagram.connection_map().items():
        if id(system) in ours and id(source) not in ours:
            name = _name(system, system.get_input_port(input_index).get_name())
            sources[name] = (source, source.get_output_port(output_index))
    return sources


def _upstream(diagram: Diagram, system: System) -> list[str]:
    """The systems that feed ``system``, transitively (names, nearest first)."""
    feeds: dict[int, list[System]] = {}
    for (sink, _), (source, _) in diagram.connection_map().items():
        feeds.setdefault(id(sink), []).append(source)
    seen, order, pending = {id(system)}, [], [system]
    while pending:
        for source in feeds.get(id(pending.pop(0)), []):
            if id(source) not in seen:
                seen.add(id(source))
                order.append(source.get_name())
                pending.append(source)
    return order


def check_information(
    diagram: Diagram, controller_systems: Collection[System], allowed: Iterable[OutputPort]
) -> None:
    """Raises :class:`InformationLeak` unless every input of ``controller_systems`` fed from
    outside them is fed by one of ``allowed`` (the measured state, the reference's outputs, the
    arm's status). The message names each offending input, what feeds it and what feeds that."""
    permitted = {(id(port.get_system()), int(port.get_index())) for port in allowed}
    leaks = []
    for name, (source, port) in controller_sources(diagram, controller_systems).items():
        if (id(source), int(port.get_index())) in permitted:
            continue
        behind = _upstream(diagram, source)
        leaks.append(f"{name} reads {_name(source, port.get_name())}"
                     + (f" (fed by {', '.join(behind[:6])}{', …' if len(behind) > 6 else ''})"
                        if behind else ""))
    if leaks:
        raise InformationLeak(
            "a controller may read only its measured state, the reference, its own commands "
            "and the arm's status; " + "; ".join(leaks))


@dataclass
class AddedController:
    """A controller in a diagram: its ports, the systems its builder added (the commanded
    torque's believed delay among them) and the ports it may read from outside them."""

    ports: ControllerPorts
    systems: list[System]
    readable: list[OutputPort]
    sent: OutputPort
    """The torque the controller sends to the arm's driver: ``ports.generalized_force``, minus
    its model's gravity where the driver compensates it, rate-limited where the driver's limit
    asks (``driver:``)."""

    def check(self, diagram: Diagram, *status: OutputPort) -> None:
        """Raises :class:`~sot2_drake.scenario.information.InformationLeak` unless the
        controller's systems read only :attr:`readable` and the arm's ``status``."""
        check_information(diagram, self.systems, [*self.readable, *status])


def add_controller(
    builder: DiagramBuilder,
    scenario: Scenario,
    recipe: ArmRecipe,
    plant: MultibodyPlant,
    estimated_state: OutputPort,
    reference: Reference,
) -> tuple[Wiring, AddedController]:
    """The scenario's controller (from :data:`CONTROLLERS`), reading the reference and state,
    its ``commanded_torque`` inputs fed by its own torque (delayed by the delay it believes in);
    ``smc.feedback_bandwidth`` is resolved here into P (what every controller then reads)."""
    model = scenario.controller_model.model(recipe)
    if scenario.smc.feedback_bandwidth:
        with Section(scenario.source or "<scenario>", "smc"):
            scenario = replace(scenario, smc=resolve_feedback_gain(scenario.smc, model))
    wiring = Wiring(
        builder=builder,
        scenario=scenario,
        recipe=recipe,
        num_joints=plant.num_velocities(),
        effort_limits=joint_effort_limits(plant),
        estimated_state=estimated_state,
        desired_state=reference.GetOutputPort("desired_state"),
        desired_acceleration=reference.GetOutputPort("desired_acceleration"),
        controller_model=model,
    )
    before = {id(system) for system in builder.GetSystems()}
    ports = CONTROLLERS[scenario.controller](wiring)
    with Section(scenario.source or "<scenario>", "driver"):
        sent, believed = _add_sent_torque(builder, scenario, ports, estimated_state, model)
    if ports.commanded_torque_inputs:
        with Section(scenario.source or "<scenario>", "controller_model"):
            commanded = add_command_delay(
                builder, believed, scenario.controller_model.command_delay_periods
                + int(scenario.driver.command_at_next_status),
                scenario.control_period, name="believed_command_delay")
        for port in ports.commanded_torque_inputs:
            builder.Connect(commanded, port)
    systems = [system for system in builder.GetSystems() if id(system) not in before]
    readable = [estimated_state, wiring.desired_state, wiring.desired_acceleration]
    return wiring, AddedController(ports, systems, readable, sent)


def _add_sent_torque(builder: DiagramBuilder, scenario: Scenario, ports: ControllerPorts,
                     estimated_state: OutputPort, model: ControllerModel
                     ) -> tuple[OutputPort, OutputPort]:
    """(sent, believed): what the controller sends for the driver the scenario's ``driver:``
    describes (its torque minus its model's G(q_k) where the driver adds gravity, then
    rate-limited where the driver has a limit and ``limit_rate``; the count of limited periods
    as the diagnostic ``rate_limited_periods``, and whether the last command was limited fed
    to the controller's ``command_limited_inputs``), and the joint torque it believes that gives
    (the sent torque plus the gravity it left to the driver)."""
    driver, period = scenario.driver, scenario.control_period
    sent = ports.generalized_force
    left = None
    if driver.compensates_gravity:
        plant, context = model.plant_and_context()
        sent, left = add_gravity_offload(builder, sent, estimated_state, plant, context, period)
    if not (driver.torque_rate_limit and driver.limit_rate):
        believed = ports.generalized_force
    else:
        limiter = builder.AddNamedSystem("torque_rate_limiter", TorqueRateLimiter(
            sent.size(), driver.torque_rate_limit, period))
        builder.Connect(sent, limiter.GetInputPort("generalized_force"))
        sent = believed = limiter.GetOutputPort("generalized_force")
        ports.diagnostics["rate_limited_periods"] = limiter.GetOutputPort("limited_periods")
        for port in ports.command_limited_inputs:
            builder.Connect(limiter.GetOutputPort("limited"), port)
        if left is not None:
            total = builder.AddNamedSystem("believed_joint_torque", Adder(2, sent.size()))
            builder.Connect(sent, total.get_input_port(0))
            builder.Connect(left, total.get_input_port(1))
            believed = total.get_output_port()
    if sent is not ports.generalized_force:
        ports.diagnostics["sent_torque"] = sent
    return sent, believed
