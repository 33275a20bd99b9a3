"""The sliding-mode controller of Section 3.1 (SPEC §2) as a discrete Drake LeafSystem."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, MultibodyForces, SpatialInertia
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from sot2_drake.core.checks import nonnegative_scalar, per_joint, positive_scalar


class ArmModel:
    """A controller's private model of the arm: its own plant and plant context.

    It evaluates the terms of (15) at a state, H(q), C(q,q̇)w for any w, G(q) and the friction
    F(q̇) it assumes, from a finalized MultibodyPlant that the controller owns (the pattern of
    Drake's JointStiffnessController), so a controller never reads the simulated plant's
    context. ``context`` (a context of ``plant``, e.g. with scaled body inertias from
    :class:`~sot2_drake.systems.controller_model.ControllerModel`) is used as given; without
    one a default context is made, and ``mass_scale`` ≠ 1 scales every body's spatial inertia
    in it: the model error of a controller that believes the links are heavier or lighter.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        coulomb_friction: Sequence[float] | float = 0.0,
        friction_smoothing: float = 0.0,
        mass_scale: float = 1.0,
        viscous_friction: Sequence[float] | float = 0.0,
        context: Context | None = None,
    ) -> None:
        if not plant.is_finalized():
            raise ValueError("the controller's model plant must be finalized")
        self.plant = plant
        self.num_joints = plant.num_velocities()
        self.context = plant.CreateDefaultContext() if context is None else context
        self.coulomb_friction = per_joint(
            "model_friction", coulomb_friction, self.num_joints, bound="nonnegative"
        )
        self.viscous_friction = per_joint(
            "viscous_friction", viscous_friction, self.num_joints, bound="nonnegative"
        )
        self.friction_smoothing = nonnegative_scalar("friction_smoothing", friction_smoothing)
        if positive_scalar("model_mass_scale", mass_scale) != 1.0:
            scale_body_inertias(plant, self.context, mass_scale)
        self._has_viscous = bool(np.any(self.viscous_friction))
        self._forces = MultibodyForces(plant)

    def friction(self, v: np.ndarray) -> np.ndarray:
        """F(q̇) = λ sgn(q̇) of (18) (or λ tanh(q̇/ε) when smoothed), + b q̇ if assumed."""
        if self.friction_smoothing > 0.0:
            force = self.coulomb_friction * np.tanh(v / self.friction_smoothing)
        else:
            force = self.coulomb_friction * np.sign(v)
        if self._has_viscous:
            force = force + self.viscous_friction * v
        return force

    def terms(
        self, q: np.ndarray, v: np.ndarray, w: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H(q), C(q,q̇)w and G(q) at (q, q̇ = v).

        C(q,v)w = [c(q,v+w) − c(q,v−w)]/4 with c(q,v) = C(q,v)v Drake's bias term, exact for
        the Christoffel form because it is symmetric in its two velocity arguments (SPEC §2).
        """
        plant, context = self.plant, self.context
        plant.SetPositions(context, q)
        H = plant.CalcMassMatrix(context)
        G = -plant.CalcGravityGeneralizedForces(context)
        plant.SetVelocities(context, v + w)
        bias_plus = plant.CalcBiasTerm(context)
        plant.SetVelocities(context, v - w)
        bias_minus = plant.CalcBiasTerm(context)
        return H, 0.25 * (bias_plus - bias_minus), G


    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, vdot: np.ndarray) -> np.ndarray:
        """The joint torque the model says produces ``vdot`` at (q, q̇ = v):
        H(q) q̈ + C(q,q̇) q̇ + G(q) + F(q̇), (15) with the model's friction."""
        plant, context = self.plant, self.context
        plant.SetPositionsAndVelocities(context, np.concatenate((q, v)))
        forces = self._forces
        plant.CalcForceElementsContribution(context, forces)
        return plant.CalcInverseDynamics(context, vdot, forces) + self.friction(v)


def arm_bodies(plant: MultibodyPlant) -> list[BodyIndex]:
    """The bodies a model's mass scale acts on: every body but the world, in index order."""
    return [BodyIndex(index) for index in range(1, plant.num_bodies())]


def scale_body_inertias(
    plant: MultibodyPlant, context: Context, scales: Sequence[float] | float
) -> None:
    """Multiplies the mass (and so the rotational inertia about the body origin) of each body
    of :func:`arm_bodies` by its scale, in ``context`` (the plant's defaults are untouched)."""
    bodies = arm_bodies(plant)
    factors = np.broadcast_to(np.asarray(scales, dtype=float), (len(bodies),))
    for index, factor in zip(bodies, factors, strict=True):
        body = plant.get_body(index)
        M = body.CalcSpatialInertiaInBodyFrame(context)
        body.SetSpatialInertiaInBodyFrame(
            context, SpatialInertia(M.get_mass() * factor, M.get_com(), M.get_unit_inertia())
        )


class SlidingModeController(LeafSystem):
    """The sliding-mode controller of Section 3.1 (SPEC §2), sampled at a control period.

    Each period it computes, from the arm's state (q, q̇) and the reference (q_d, q̇_d, q̈_d),

        e = q_d − q,   s = Λe + ė,   q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,
        τ = H(q) q̈_r + C(q,q̇) q̇_r + G(q) + F(q̇) + P s,

    the Slotine–Li form of the paper's τ_smc = H q̈_d + HΛė + Cq̇ + G + F + Cs + Ps, with the
    true Christoffel term C(q,q̇)q̇_r from its own model plant (:class:`ArmModel`). τ and s are
    discrete state, held between updates (zero-order hold); both output ports are state output
    ports, so the system has no direct feedthrough. An initialization event computes τ from the
    initial state, so the output is valid from t = 0.

    ``generalized_force`` is in the plant's velocity (joint) order.

    .. pydrake_system::

        name: SlidingModeController
        input_ports:
        - estimated_state
        - desired_state
        - desired_acceleration
        output_ports:
        - generalized_force
        - sliding_surface
    """

    def __init__(
        self,
        model: ArmModel,
        surface_gain: Sequence[float] | float,
        feedback_gain: Sequence[float] | float,
        period: float,
    ) -> None:
        super().__init__()
        n = model.num_joints
        self._model = model
        self._n = n
        self.surface_gain = per_joint("surface_gain (Λ)", surface_gain, n, bound="positive")
        self.feedback_gain = per_joint("feedback_gain (P)", feedback_gain, n, bound="positive")
        self.period = positive_scalar("control_period", period)
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_state = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._desired_acceleration = self.DeclareVectorInputPort("desired_acceleration", n)
        torque_index = self.DeclareDiscreteState(n)
        surface_index = self.DeclareDiscreteState(n)
        self._torque_index, self._surface_index = torque_index, surface_index
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("generalized_force", torque_index)
        self.DeclareStateOutputPort("sliding_surface", surface_index)

    @property
    def num_joints(self) -> int:
        return self._n

    def compute(
        self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """τ and s of SPEC §2 for state ``x`` = [q, q̇], desired [q_d, q̇_d] and q̈_d."""
        n = self._n
        q, v = x[:n], x[n:]
        e, e_dot = x_d[:n] - q, x_d[n:] - v
        s = self.surface_gain * e + e_dot
        v_r = x_d[n:] + self.surface_gain * e
        a_r = a_d + self.surface_gain * e_dot
        H, C_v_r, G = self._model.terms(q, v, v_r)
        torque = H @ a_r + C_v_r + G + self._model.friction(v) + self.feedback_gain * s
        return torque, s

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self._estimated_state.Eval(context)
        if not math.isfinite(x.sum()):
            raise RuntimeError(
                f"SlidingModeController: non-finite estimated_state at t = {context.get_time()}"
            )
        torque, s = self.compute(
            x, self._desired_state.Eval(context), self._desired_acceleration.Eval(context)
        )
        discrete_state.set_value(self._torque_index, torque)
        discrete_state.set_value(self._surface_index, s)
