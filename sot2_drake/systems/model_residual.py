"""The true model uncertainty: the joint torque the controllers' model misses, at every instant
(the ``model_residual`` logger of a scenario)."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from sot2_drake.systems.plant_uncertainty import payload_body
from sot2_drake.systems.smc import ArmModel


class ModelResidual(LeafSystem):
    """The torque the controllers' model misses, at the simulated arm's realized motion:

        r = ID(q, q̇, q̈) − τ_app − [H_m(q) q̈ + C_m(q,q̇) q̇ + G_m(q) + F_m(q̇)],

    ID the true arm's inverse dynamics M q̈ + C q̇ + G (and any joint damping of its file),
    from a private copy of the simulated plant (with its payload, if any); τ_app the plant-side
    joint forces that reach the plant's ``applied_generalized_force`` (−λ sgn q̇ − b q̇ − λ(t):
    Coulomb and viscous friction, base jitter), so −τ_app is the friction and disturbance the
    arm really has; H_m, C_m, G_m, F_m the controllers' :class:`~sot2_drake.systems.smc.ArmModel`.
    In the paper's form H q̈ + C q̇ + G + F + λ = τ, r is the whole lumped uncertainty the
    fuzzy compensator is meant to learn. Since the plant obeys ID(q, q̇, q̈) = B u + τ_app, r
    also equals the joint torque that reaches the actuation minus the model's terms (for a
    continuous plant; a discrete plant's q̈ is its step's (v_next − v)/h).

    Inputs (joint order): ``state`` [q, q̇] and ``acceleration`` q̈ of the simulated plant
    (its ``generalized_acceleration``), ``applied_generalized_force`` τ_app. Output
    ``residual`` r (N·m), direct feedthrough, for a logger. When the true plant has a payload
    body its mass is the numeric parameter ``payload_mass`` (kg, default the body's default
    mass), to be changed with :meth:`set_payload_mass` when the simulated plant's is.

    .. pydrake_system::

        name: ModelResidual
        input_ports:
        - state
        - acceleration
        - applied_generalized_force
        output_ports:
        - residual
    """

    def __init__(self, true_plant: MultibodyPlant, model: ArmModel) -> None:
        super().__init__()
        if not true_plant.is_finalized():
            raise ValueError("the true plant of ModelResidual must be finalized")
        n = true_plant.num_velocities()
        if model.num_joints != n:
            raise ValueError(f"the model has {model.num_joints} joints, the plant has {n}")
        self._n = n
        self._plant, self._model = true_plant, model
        self._context = true_plant.CreateDefaultContext()
        self._forces = MultibodyForces(true_plant)
        self._model_forces = MultibodyForces(model.plant)
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._acceleration = self.DeclareVectorInputPort("acceleration", n)
        self._applied = self.DeclareVectorInputPort("applied_generalized_force", n)
        self._payload = payload_body(true_plant)
        self._payload_index = None
        if self._payload is not None:
            self._mass = self._payload.get_mass(self._context)
            self._payload_index = self.DeclareNumericParameter(BasicVector([self._mass]))
        self.DeclareVectorOutputPort(
            "residual", n, self._calc_residual,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.all_parameters_ticket()},
        )

    def set_payload_mass(self, context: Context, mass: float) -> None:
        """Sets ``payload_mass`` (kg) in this system's ``context``."""
        if self._payload_index is None:
            raise ValueError("ModelResidual: the true plant has no payload")
        context.get_mutable_numeric_parameter(self._payload_index).SetAtIndex(0, float(mass))

    def residual(self, x: np.ndarray, a: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """r at state ``x``, acceleration ``a`` and plant-side force ``applied`` (with the
        payload mass last set)."""
        plant, context = self._plant, self._context
        plant.SetPositionsAndVelocities(context, x)
        plant.CalcForceElementsContribution(context, self._forces)  # gravity, joint damping
        true_terms = plant.CalcInverseDynamics(context, a, self._forces)
        model = self._model
        model.plant.SetPositionsAndVelocities(model.context, x)
        model_terms = (
            model.plant.CalcInverseDynamics(model.context, a, self._model_forces)
            - model.plant.CalcGravityGeneralizedForces(model.context)
            + model.friction(x[self._n :])
        )
        return true_terms - applied - model_terms

    def _calc_residual(self, context: Context, output: BasicVector) -> None:
        if self._payload_index is not None:
            mass = context.get_numeric_parameter(self._payload_index).GetAtIndex(0)
            if mass != self._mass:
                self._payload.SetMass(self._context, mass)
                self._mass = mass
        output.SetFromVector(
            self.residual(
                self._state.Eval(context), self._acceleration.Eval(context),
                self._applied.Eval(context),
            )
        )
