"""What a controller builder gets and returns: the plug-in interface of the controller registry.

A builder is a function ``Wiring -> ControllerPorts``: it adds its systems to the scenario's
builder, reads the signals :class:`Wiring` offers and returns its joint-order torque and the
diagnostic ports to log by name. :data:`sot2_drake.systems.controllers.CONTROLLERS` maps
names to builders; :func:`sot2_drake.systems.controllers.register_controller` adds one.
A controller registered with a config dataclass has a typed block of its own in a scenario
(``controllers: {NAME: {...}}``, :data:`CONTROLLER_CONFIGS`), which its builder reads with
:meth:`Wiring.controller_config`.
"""

import dataclasses
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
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
    """What a controller builder gets: the builder, the arm's description and the signals it
    may read: what a real controller has (its measured state, the reference, its own model),
    never the simulated plant. The torque it commands and what the arm's status reports reach
    it through the input ports it lists in :class:`ControllerPorts`."""

    builder: DiagramBuilder
    scenario: Any
    """The :class:`sot2_drake.scenario.wiring.Scenario` being built."""
    recipe: ArmRecipe
    num_joints: int
    effort_limits: np.ndarray
    """Each joint's effort limit from the arm's description (N·m, joint order; inf where
    unlimited)."""
    estimated_state: OutputPort
    desired_state: OutputPort
    desired_acceleration: OutputPort
    controller_model: ControllerModel
    """What the controllers believe about the arm (``controller_model:`` of the scenario)."""

    def controller_config(self, name: str | None = None) -> Any:
        """The typed config of controller ``name`` (default: the scenario's controller, the one
        being built): its block under the scenario's ``controllers:``, or the defaults of the
        dataclass it was registered with when the scenario has no block for it. Raises
        ``ValueError`` if ``name`` was registered without a config."""
        return self.scenario.controller_config(name or self.scenario.controller)

    def section(self, name: str) -> "Section":
        return Section(self.scenario.source or "<scenario>", name)


@dataclass
class ControllerPorts:
    """A controller's torque output (joint order) and its diagnostics, to be logged by name."""

    generalized_force: OutputPort
    diagnostics: dict[str, OutputPort] = field(default_factory=dict)
    commanded_torque_inputs: list[InputPort] = field(default_factory=list)
    """Input ports that want the torque this controller commanded for the last period: the
    wiring connects them to :attr:`generalized_force`, delayed by the delay the controller
    believes in (``controller_model.command_delay_periods``)."""
    reported_torque_inputs: list[InputPort] = field(default_factory=list)
    """Input ports that want the joint torque the arm's status reports applied, one status late
    (all zero while no command reaches the arm): the wiring connects them to the arm's
    status."""
    command_limited_inputs: list[InputPort] = field(default_factory=list)
    """Input ports that want to know whether the driver's rate limit clipped the last command
    (1 or 0): the wiring connects them to the controller's own rate limiter, where the
    scenario's ``driver:`` has one."""


ControllerBuilder = Callable[[Wiring], ControllerPorts]

CONTROLLER_CONFIGS: dict[str, type] = {}
"""Controller name → the dataclass of its ``controllers:`` block, for the controllers registered
with ``config=`` (:func:`sot2_drake.systems.controllers.register_controller`); the built-in
controllers have top-level blocks of their own (``smc:``, ``pid:``, ...) and are not here."""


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


def check_config_type(name: str, config: object) -> None:
    """Raises ``ValueError`` unless ``config`` is a dataclass type that YAML can fill: every
    field has a default, and its annotations are types (not strings: Drake's ``yaml_load_typed``
    reads ``dataclasses.fields(config)`` as written, so ``from __future__ import annotations``
    in the config's module would make it misread every field)."""
    if not (isinstance(config, type) and dataclasses.is_dataclass(config)):
        raise ValueError(
            f"config of controller {name!r} must be a dataclass type, got {config!r}"
        )
    try:
        config()
    except TypeError as error:
        raise ValueError(
            f"config {config.__name__} of controller {name!r}: every field needs a default "
            f"(a missing block is {config.__name__}()): {error}"
        ) from None
    pending, seen = [config], set()
    while pending:
        schema = pending.pop()
        if schema in seen:
            continue
        seen.add(schema)
        for item in dataclasses.fields(schema):
            if isinstance(item.type, str):
                raise ValueError(
                    f"config {config.__name__} of controller {name!r}: field "
                    f"{schema.__name__}.{item.name} is annotated with the string "
                    f"{item.type!r}; Drake's yaml_load_typed needs the type itself (drop "
                    "'from __future__ import annotations' in the module that defines it)"
                )
            nested = [item.type, *typing.get_args(item.type)]
            pending += [t for t in nested if isinstance(t, type) and dataclasses.is_dataclass(t)]
