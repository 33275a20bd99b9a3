"""The wiring of ``plant_uncertainty:``, ``driver:`` (the arm's side of it) and
``logging.model_residual`` (called from :mod:`sot2_drake.scenario.wiring`): what only the
simulated arm has, and the logged torque the controllers' model misses.

Nothing is added unless the scenario asks: without a payload, viscous friction, a driver that
adds gravity or checks the torque's rate, or ``logging.model_residual`` a scenario's diagram is
exactly what it was.

A payload picked up during the run (``t_on`` > 0) is a change of a parameter of the plant's
context, which Drake's events cannot make: :func:`run_segments` cuts the run at the switch
times, and the caller applies each switch's action between ``Simulator.AdvanceTo`` calls.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, DiagramBuilder, OutputPort
from pydrake.systems.primitives import PassThrough

from sot2_drake.scenario.schema import Scenario
from sot2_drake.systems.arm import ArmRecipe, make_arm_plant
from sot2_drake.systems.controller_model import ControllerModel
from sot2_drake.systems.disturbances import ControlOutage
from sot2_drake.systems.driver import TorqueRateCheck, add_driver_gravity
from sot2_drake.systems.model_residual import ModelResidual
from sot2_drake.systems.plant_uncertainty import (
    WithPayload,
    set_payload_mass,
    viscous_friction_gain,
)
from sot2_drake.systems.registry import Section

Action = Callable[[Context], None]
"""Something done to the root context between two ``AdvanceTo`` calls."""


def simulated_recipe(scenario: Scenario, recipe: ArmRecipe) -> ArmRecipe:
    """The simulated plant's recipe: ``recipe`` with the scenario's payload, if any (the
    controllers keep ``recipe``)."""
    payload = scenario.plant_uncertainty.payload_model()
    return recipe if payload is None else WithPayload(recipe, payload)


def add_viscous_friction(
    builder: DiagramBuilder, scenario: Scenario, plant: MultibodyPlant
) -> OutputPort | None:
    """The plant's viscous joint friction −b q̇ (a ``MatrixGain`` on its state, named
    ``viscous_friction``), or None when the scenario has none."""
    config = scenario.plant_uncertainty
    if not config.has_viscous_friction:
        return None
    n = plant.num_velocities()
    with Section(scenario.source or "<scenario>", "plant_uncertainty"):
        gain = builder.AddNamedSystem(
            "viscous_friction", viscous_friction_gain(config.viscous_friction, n)
        )
    builder.Connect(plant.get_state_output_port(), gain.get_input_port())
    return gain.get_output_port()


@dataclass
class PlantSideOutputs:
    """What :func:`add_plant_side_outputs` added: signals to log, switches to apply."""

    signals: dict[str, OutputPort] = field(default_factory=dict)
    """``model_residual`` and ``acceleration`` when ``logging.model_residual`` is set."""
    switches: list[tuple[float, Action]] = field(default_factory=list)
    """(time, action) to apply once the run reaches ``time`` (the payload's pick-up)."""


def add_driver(builder: DiagramBuilder, scenario: Scenario, recipe: ArmRecipe,
                plant: MultibodyPlant, command: OutputPort) -> OutputPort:
    """The arm's driver between the command it receives and the joints (``driver:``): its
    check of the torque's rate, and the gravity compensation it adds from its own model."""
    driver = scenario.driver
    with Section(scenario.source or "<scenario>", "driver"):
        if driver.torque_rate_limit:
            check = builder.AddNamedSystem("driver_rate_check", TorqueRateCheck(
                command.size(), driver.torque_rate_limit, scenario.control_period))
            builder.Connect(command, check.GetInputPort("generalized_force"))
        if driver.compensates_gravity:
            own = ControllerModel(recipe, mass_scale=driver.gravity_mass_scale)
            command = add_driver_gravity(builder, command, plant.get_state_output_port(),
                                         *own.plant_and_context())
    return command


def add_arm_status(builder: DiagramBuilder, torque: OutputPort, outage_until: float,
                   period: float) -> OutputPort:
    """The joint torque the arm's status reports applied: ``torque`` (what reaches the arm,
    after the interference, the delay and the outage). The arm latches each command at a status
    and reports it in that status; a controller updating at t_k reads the status of t_{k−1}
    (one status late): the torque applied over the period that ends at t_k, zero while no
    command reaches the arm. After an outage that ends at t_e the first period applied in full
    ends one period later, so the report stays zero until then (the outage gate itself opens
    at t_e, before the updates of that instant)."""
    n = torque.size()
    if outage_until > 0.0:
        first = (math.ceil(outage_until / period - 1e-9) + 1) * period  # as Drake's event times
        status = builder.AddNamedSystem("arm_status", ControlOutage(n, first))
        builder.Connect(torque, status.GetInputPort("generalized_force"))
        return status.GetOutputPort("generalized_force")
    status = builder.AddNamedSystem("arm_status", PassThrough(n))
    builder.Connect(torque, status.get_input_port())
    return status.get_output_port()


def add_plant_side_outputs(
    builder: DiagramBuilder,
    scenario: Scenario,
    recipe: ArmRecipe,
    plant: MultibodyPlant,
    applied_force: OutputPort,
) -> PlantSideOutputs:
    """Adds the ``model_residual`` system (when asked) and makes the payload's switch.

    ``recipe`` is the arm's bare recipe (the controllers'), ``plant`` the simulated plant and
    ``applied_force`` the sum that reaches its ``applied_generalized_force``.
    """
    outputs = PlantSideOutputs()
    residual = None
    if scenario.logging.model_residual:
        with Section(scenario.source or "<scenario>", "logging.model_residual"):
            true_plant = make_arm_plant(simulated_recipe(scenario, recipe))
            model = scenario.controller_model.model(recipe).arm_model()
            residual = builder.AddNamedSystem("model_residual", ModelResidual(true_plant, model))
        acceleration = plant.get_generalized_acceleration_output_port()
        builder.Connect(plant.get_state_output_port(), residual.GetInputPort("state"))
        builder.Connect(acceleration, residual.GetInputPort("acceleration"))
        builder.Connect(applied_force, residual.GetInputPort("applied_generalized_force"))
        outputs.signals["model_residual"] = residual.GetOutputPort("residual")
        outputs.signals["acceleration"] = acceleration
    payload = scenario.plant_uncertainty.payload_model()
    if payload is not None and payload.t_on > 0.0:
        outputs.switches.append((payload.t_on, _payload_switch(plant, residual, payload.mass)))
    return outputs


def _payload_switch(plant: MultibodyPlant, residual: ModelResidual | None, mass: float) -> Action:
    def pick_up(root: Context) -> None:
        set_payload_mass(plant, plant.GetMyMutableContextFromRoot(root), mass)
        if residual is not None:
            residual.set_payload_mass(residual.GetMyMutableContextFromRoot(root), mass)

    return pick_up


def run_segments(
    switches: list[tuple[float, Action]], duration: float
) -> list[tuple[float, Action | None]]:
    """The run cut at the switch times: (until, action) pairs, in time order; advance the
    simulator to ``until``, then apply ``action`` (None for the last segment, which ends at
    ``duration``). Switches at or after ``duration`` never happen."""
    inside = sorted(
        ((time, action) for time, action in switches if time < duration), key=lambda s: s[0]
    )
    return [*inside, (duration, None)]
