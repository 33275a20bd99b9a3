"""Controllers by name: each builder adds its systems to a scenario's diagram.

:data:`CONTROLLERS` maps the names that ``--controller`` takes to builders. A builder gets a
:class:`Wiring` (the builder, the scenario, the arm and the signals it may read) and returns
:class:`ControllerPorts` (its joint-order torque and the diagnostics to log). Adding a
controller is adding a builder here.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import Adder

from sot2_drake.arm import ArmRecipe, coulomb_friction_vector, make_arm_plant
from sot2_drake.checks import ScenarioError
from sot2_drake.compensator import FuzzyCompensator
from sot2_drake.smc import ArmModel, SlidingModeController


@dataclass
class Wiring:
    """What a controller builder gets: the builder, the arm and the signals it may read."""

    builder: DiagramBuilder
    scenario: Any
    """The :class:`sot2_drake.scenario.Scenario` being built."""
    recipe: ArmRecipe
    plant: MultibodyPlant
    estimated_state: OutputPort
    desired_state: OutputPort
    desired_acceleration: OutputPort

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


def add_sliding_mode_controller(wiring: Wiring) -> SlidingModeController:
    """Adds the scenario's SMC, with its own model plant, wired to the reference and state."""
    config = wiring.scenario.smc
    builder = wiring.builder
    with wiring.section("smc"):
        model_plant = make_arm_plant(wiring.recipe)
        friction = (
            config.model_friction
            if config.model_friction
            else coulomb_friction_vector(wiring.recipe, wiring.num_joints)
        )
        model = ArmModel(
            model_plant,
            coulomb_friction=friction,
            friction_smoothing=config.friction_smoothing,
            mass_scale=config.model_mass_scale,
        )
        smc = SlidingModeController(
            model,
            surface_gain=config.surface_gain,
            feedback_gain=config.feedback_gain,
            period=wiring.scenario.control_period,
        )
    builder.AddNamedSystem("smc", smc)
    builder.Connect(wiring.estimated_state, smc.GetInputPort("estimated_state"))
    builder.Connect(wiring.desired_state, smc.GetInputPort("desired_state"))
    builder.Connect(wiring.desired_acceleration, smc.GetInputPort("desired_acceleration"))
    return smc


def _build_smc(wiring: Wiring) -> ControllerPorts:
    smc = add_sliding_mode_controller(wiring)
    return ControllerPorts(
        smc.GetOutputPort("generalized_force"),
        {"sliding_surface": smc.GetOutputPort("sliding_surface")},
    )


def _fuzzy_controller(type2: bool) -> ControllerBuilder:
    """SMC + self-organizing fuzzy compensation: τ = τ_smc + u_c (SPEC §2–§3)."""

    def build(wiring: Wiring) -> ControllerPorts:
        builder, n = wiring.builder, wiring.num_joints
        smc = add_sliding_mode_controller(wiring)
        with wiring.section("fuzzy"):
            params, structure = wiring.scenario.fuzzy.parameters(n, type2)
            compensator = FuzzyCompensator(
                n, params, wiring.scenario.control_period, structure
            )
        builder.AddNamedSystem("t2_compensator" if type2 else "t1_compensator", compensator)
        builder.Connect(wiring.estimated_state, compensator.GetInputPort("estimated_state"))
        builder.Connect(wiring.desired_state, compensator.GetInputPort("desired_state"))
        total = builder.AddNamedSystem("smc_plus_compensation", Adder(2, n))
        builder.Connect(smc.GetOutputPort("generalized_force"), total.get_input_port(0))
        builder.Connect(compensator.GetOutputPort("compensation"), total.get_input_port(1))
        return ControllerPorts(
            total.get_output_port(),
            {
                "sliding_surface": smc.GetOutputPort("sliding_surface"),
                "smc_torque": smc.GetOutputPort("generalized_force"),
                "compensation": compensator.GetOutputPort("compensation"),
                "num_rules": compensator.GetOutputPort("num_rules"),
                "index": compensator.GetOutputPort("index"),
            },
        )

    return build


CONTROLLERS: dict[str, ControllerBuilder] = {
    "smc": _build_smc,
    "t1": _fuzzy_controller(type2=False),
    "t2": _fuzzy_controller(type2=True),
}
"""Controller name → builder. Other modules register theirs here."""
