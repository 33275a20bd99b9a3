"""What a controller builder gets and returns: the plug-in interface of the controller registry.

A builder is a function ``Wiring -> ControllerPorts``: it adds its systems to the scenario's
builder, reads the signals :class:`Wiring` offers and returns its joint-order torque and the
diagnostic ports to log by name. :data:`sot2_drake.systems.controllers.CONTROLLERS` maps
names to builders; :func:`sot2_drake.systems.controllers.register_controller` adds one.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import (
    DiagramBuilder,
    InputPort,
    OutputPort,
)

from sot2_drake.core.checks import ScenarioError
from sot2_drake.systems.arm import ArmRecipe
from sot2_drake.systems.controller_model import ControllerModel


@dataclass
class Wiring:
    """What a controller builder gets: the builder, the arm and the signals it may read."""

    builder: DiagramBuilder
    scenario: Any
    """The :class:`sot2_drake.scenario.wiring.Scenario` being built."""
    recipe: ArmRecipe
    plant: MultibodyPlant
    estimated_state: OutputPort
    desired_state: OutputPort
    desired_acceleration: OutputPort
    controller_model: ControllerModel
    """What the controllers believe about the arm (``controller_model:`` of the scenario)."""

    @property
    def num_joints(self) -> int:
        return self.plant.num_velocities()

    def section(self, name: str) -> "Section":
        return Section(self.scenario.source or "<scenario>", name)


@dataclass
class ControllerPorts:
    """A controller's torque output (joint order) and its diagnostics, to be logged by name."""

    generalized_force: OutputPort
    diagnostics: dict[str, OutputPort] = field(default_factory=dict)
    applied_torque_inputs: list[InputPort] = field(default_factory=list)
    """Input ports that want the joint torque that reaches the arm (after interference, delay
    and outage): the wiring connects them once the torque path is built."""


ControllerBuilder = Callable[[Wiring], ControllerPorts]


class Section:
    """Turns a ``ValueError``/``ArmError`` raised while building into a ScenarioError."""

    def __init__(self, source: str, name: str) -> None:
        self.source, self.name = source, name

    def __enter__(self) -> "Section":
        return self

    def __exit__(self, kind, error, traceback) -> bool:
        if error is not None and isinstance(error, ValueError) and not isinstance(
            error, ScenarioError
        ):
            raise ScenarioError(f"{self.source}: {self.name}: {error}") from None
        return False
