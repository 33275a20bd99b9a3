"""What the controllers believe about the arm: one model, shared by every model-based controller.

A :class:`ControllerModel` is built from the arm's recipe (the same recipe as the simulated
plant) and the scenario's ``controller_model:`` block: a mass scale for every body (and
optionally one per body), the Coulomb and viscous friction the controllers assume. It knows
nothing of a payload or of friction they are not told of: that is the uncertainty the
controllers must cope with. Each controller gets its own finalized plant and a context whose
body inertias are scaled (:meth:`ControllerModel.plant_and_context`), so none of them reaches
into the simulated plant's context:

- ``smc`` (and so ``t1``/``t2``, ``smc_i``): :meth:`ControllerModel.arm_model`;
- ``idc``: Drake's InverseDynamicsController with ``plant_context`` = the scaled context;
- ``pid``: its gravity compensation from the scaled context;
- ``adaptive``: the initial parameter estimate read from the scaled context.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context

from sot2_drake.core.checks import nonnegative_scalar, per_joint, positive_scalar
from sot2_drake.systems.arm import ArmRecipe, coulomb_friction_vector, make_arm_plant
from sot2_drake.systems.smc import ArmModel, arm_bodies, scale_body_inertias


@dataclass(frozen=True)
class ControllerModel:
    """The arm as the controllers believe it is.

    Attributes:
        recipe: the arm's recipe (the simulated plant is made from the same one).
        mass_scale: every body's mass times this (1 = exact).
        body_mass_scales: one more factor per body of :func:`arm_bodies` (empty: all 1).
        coulomb_friction: λ per joint the controllers assume; ``None``: the arm's own.
        viscous_friction: b per joint the controllers assume (empty: none).
        friction_smoothing: ε of the model's λ tanh(q̇/ε); 0 = the exact sign.
    """

    recipe: ArmRecipe
    mass_scale: float = 1.0
    body_mass_scales: tuple[float, ...] = ()
    coulomb_friction: tuple[float, ...] | None = None
    viscous_friction: tuple[float, ...] = ()
    friction_smoothing: float = 0.0

    def __post_init__(self) -> None:
        positive_scalar("controller_model.mass_scale", self.mass_scale)
        for value in self.body_mass_scales:
            positive_scalar("controller_model.body_mass_scales", value)
        nonnegative_scalar("controller_model.friction_smoothing", self.friction_smoothing)

    def body_scales(self, plant: MultibodyPlant) -> np.ndarray:
        """The factor of each body of :func:`arm_bodies`: mass_scale × body_mass_scales."""
        count = len(arm_bodies(plant))
        scales = np.full(count, float(self.mass_scale))
        if self.body_mass_scales:
            if len(self.body_mass_scales) != count:
                raise ValueError(
                    f"controller_model.body_mass_scales has {len(self.body_mass_scales)} "
                    f"entries; the arm has {count} bodies"
                )
            scales *= np.asarray(self.body_mass_scales, dtype=float)
        return scales

    def plant_and_context(self) -> tuple[MultibodyPlant, Context]:
        """A new finalized model plant and a context of it with the scaled inertias."""
        plant = make_arm_plant(self.recipe)
        context = plant.CreateDefaultContext()
        scales = self.body_scales(plant)
        if np.any(scales != 1.0):
            scale_body_inertias(plant, context, scales)
        return plant, context

    def coulomb(self, num_joints: int) -> np.ndarray:
        """λ per joint the controllers assume."""
        if self.coulomb_friction is None:
            return coulomb_friction_vector(self.recipe, num_joints)
        return per_joint(
            "controller_model.coulomb_friction", list(self.coulomb_friction), num_joints,
            bound="nonnegative",
        )

    def viscous(self, num_joints: int) -> np.ndarray:
        """b per joint the controllers assume (zeros when none)."""
        if not self.viscous_friction:
            return np.zeros(num_joints)
        return per_joint(
            "controller_model.viscous_friction", list(self.viscous_friction), num_joints,
            bound="nonnegative",
        )

    def arm_model(self) -> ArmModel:
        """The SMC's model: its own plant and scaled context, and the assumed friction."""
        plant, context = self.plant_and_context()
        n = plant.num_velocities()
        return ArmModel(
            plant,
            coulomb_friction=self.coulomb(n),
            friction_smoothing=self.friction_smoothing,
            viscous_friction=self.viscous(n),
            context=context,
        )
