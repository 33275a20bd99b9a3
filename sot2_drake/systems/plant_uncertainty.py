"""What the simulated arm has and no controller knows of: a tip payload and viscous joint
friction (the plant side of the model uncertainty; ``plant_uncertainty:`` of a scenario).

* :class:`Payload` / :class:`WithPayload`: a point mass welded to the arm's last link. It is a
  body of the simulated plant only (the controllers' model plants are made from the bare
  recipe), and its mass is a parameter of the plant's context: :func:`set_payload_mass`
  changes it between ``Simulator.AdvanceTo`` calls (Drake's events cannot change
  parameters), which is how a payload is picked up at ``t_on`` during a run.
* :func:`viscous_friction_gain`: the joint force −b_i q̇_i as a Drake ``MatrixGain`` on the
  plant's state, for ``applied_generalized_force``.

The last link is the child body of the arm's last moving joint (the moving joint no other
moving joint hangs from). On a generated arm (:class:`~sot2_drake.systems.arm.PaperArm`,
:class:`~sot2_drake.systems.arm.SerialChain`) its end is ``length`` along its own +x axis, the
payload's default place; on an :class:`~sot2_drake.systems.arm.ArmFile` arm the default is the
origin of that body's frame, and ``offset`` gives any other point of that frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointIndex, RigidBody, SpatialInertia, UnitInertia
from pydrake.systems.framework import Context
from pydrake.systems.primitives import MatrixGain

from sot2_drake.core.checks import nonnegative_scalar, per_joint
from sot2_drake.systems.arm import ArmRecipe, PaperArm, SerialChain, paper_arm_links

PAYLOAD_BODY = "tip_payload"
"""The name of the payload's body in the simulated plant."""


@dataclass(frozen=True)
class Payload:
    """A point mass at the arm's tip, present from ``t_on`` on.

    Attributes:
        mass: kg (> 0).
        offset: its place in the last link's frame, m; ``None``: the link's end for a
            generated arm, the frame's origin for an arm file.
        t_on: s; 0 = present from the start, > 0 = picked up at ``t_on`` during the run.
    """

    mass: float
    offset: tuple[float, float, float] | None = None
    t_on: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass > 0.0):
            raise ValueError(f"payload.mass must be finite and > 0, got {self.mass}")
        nonnegative_scalar("payload.t_on", self.t_on)
        if self.offset is not None and (
            len(self.offset) != 3 or not all(math.isfinite(c) for c in self.offset)
        ):
            raise ValueError(f"payload.offset must be 3 finite numbers (m), got {self.offset}")

    @property
    def initial_mass(self) -> float:
        """The payload's mass at t = 0: ``mass`` when ``t_on`` is 0, else 0."""
        return self.mass if self.t_on == 0.0 else 0.0


def tip_offset(recipe: ArmRecipe, payload: Payload) -> np.ndarray:
    """Where ``payload`` sits in the last link's frame: its ``offset``, or the default."""
    if payload.offset is not None:
        return np.array(payload.offset, dtype=float)
    if isinstance(recipe, PaperArm):
        return np.array([paper_arm_links(recipe.params)[-1].length, 0.0, 0.0])
    if isinstance(recipe, SerialChain):
        return np.array([recipe.links[-1].length, 0.0, 0.0])
    if isinstance(recipe, WithPayload):
        return tip_offset(recipe.recipe, payload)
    return np.zeros(3)  # an ArmFile: the origin of the last body's frame


def last_link(plant: MultibodyPlant) -> RigidBody:
    """The child body of the last moving joint of a serial arm (finalized or not)."""
    moving = [
        plant.get_joint(JointIndex(i))
        for i in range(plant.num_joints())
        if plant.get_joint(JointIndex(i)).num_velocities() > 0
    ]
    if not moving:
        raise ValueError("the arm has no moving joint to carry a payload")
    parents = {int(joint.parent_body().index()) for joint in moving}
    tips = [j.child_body() for j in moving if int(j.child_body().index()) not in parents]
    if len(tips) != 1:
        raise ValueError(f"expected a serial arm with one last link, found {len(tips)}")
    return tips[0]


def add_payload(plant: MultibodyPlant, offset: Sequence[float], mass: float) -> RigidBody:
    """Welds a point-mass body :data:`PAYLOAD_BODY` of ``mass`` (kg, >= 0) to the last link at
    ``offset`` (m, in the link's frame); ``plant`` is not yet finalized.

    Its spatial inertia about its own origin is that of a point: mass ``mass``, centre of mass
    at the origin, zero unit inertia, so the welded pair carries exactly m at the offset. A
    mass of 0 leaves the dynamics those of the bare arm (a welded massless body adds nothing).
    """
    link = last_link(plant)
    body = plant.AddRigidBody(
        PAYLOAD_BODY, link.model_instance(),
        SpatialInertia(float(mass), np.zeros(3), UnitInertia(0.0, 0.0, 0.0)),
    )
    plant.WeldFrames(link.body_frame(), body.body_frame(), RigidTransform(np.asarray(offset)))
    return body


def payload_body(plant: MultibodyPlant) -> RigidBody | None:
    """The payload's body of ``plant`` (None if it has none)."""
    return plant.GetBodyByName(PAYLOAD_BODY) if plant.HasBodyNamed(PAYLOAD_BODY) else None


def set_payload_mass(plant: MultibodyPlant, plant_context: Context, mass: float) -> None:
    """Sets the payload's mass (kg) in ``plant_context`` (a parameter: the defaults stay)."""
    body = payload_body(plant)
    if body is None:
        raise ValueError("the plant has no payload body")
    body.SetMass(plant_context, float(mass))


@dataclass(frozen=True)
class WithPayload:
    """An arm recipe plus :class:`Payload` (the simulated plant's recipe; the controllers get
    ``recipe`` alone). The payload body starts with :attr:`Payload.initial_mass`."""

    recipe: ArmRecipe
    payload: Payload

    def populate(self, plant: MultibodyPlant) -> None:
        self.recipe.populate(plant)
        add_payload(plant, tip_offset(self.recipe, self.payload), self.payload.initial_mass)

    def coulomb_friction(self) -> np.ndarray:
        return self.recipe.coulomb_friction()

    def describe(self) -> str:
        return f"{self.recipe.describe()} with a {self.payload.mass:g} kg tip payload"


def viscous_friction_gain(coefficients: Sequence[float], num_joints: int) -> MatrixGain:
    """A ``MatrixGain`` [0 | −diag(b)] from the plant's state [q, q̇] to the joint force −b q̇
    (b in N·m·s/rad, >= 0, one value or one per joint)."""
    b = per_joint("viscous_friction", coefficients, num_joints, bound="nonnegative")
    return MatrixGain(np.hstack([np.zeros((num_joints, num_joints)), -np.diag(b)]))

