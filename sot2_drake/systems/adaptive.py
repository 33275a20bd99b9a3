"""The Slotine–Li adaptive controller (the ``adaptive`` baseline), a discrete Drake LeafSystem.

J.-J. E. Slotine and W. Li, "On the adaptive control of robot manipulators", The International
Journal of Robotics Research 6(3), 49–59, 1987. With the same s, q̇_r, q̈_r as the SMC
(:mod:`sot2_drake.systems.smc`), the torque uses an estimate θ̂ of the arm's inertial
parameters and adapts it along the regressor:

    e = q_d − q,   s = Λe + ė,   q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,
    τ = Y(q, q̇, q̇_r, q̈_r) θ̂ + F̂(q̇) + P s,      θ̂̇ = Γ Yᵀ s,

where Y θ = H(q) q̈_r + C(q,q̇) q̇_r + G(q) (:class:`~sot2_drake.systems.regressor.ArmRegressor`,
C in the Christoffel form, so Ḣ − 2C is skew and V = ½ sᵀHs + ½ θ̃ᵀΓ⁻¹θ̃ gives V̇ = −sᵀPs for
an exactly parametrized arm) and F̂ the friction the controller model assumes. Each control
period h the law is sampled (explicit Euler): τ_k uses θ̂_k, then θ̂_{k+1} = Π(θ̂_k + hΓYᵀs_k),
Π the optional projection onto physical bounds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from sot2_drake.core.checks import nonnegative_scalar, per_joint, positive_scalar
from sot2_drake.systems.registry import ControllerPorts, Wiring
from sot2_drake.systems.regressor import (
    KIND_INERTIA,
    KIND_MASS,
    KIND_ROTOR,
    ArmRegressor,
)
from sot2_drake.systems.smc import ArmModel


def adaptation_gains(
    theta0: np.ndarray, kinds: np.ndarray, gain: float, floor: float
) -> np.ndarray:
    """diag Γ = γ (|θ0| + floor · scale_kind): each parameter adapts at a rate proportional to
    its own magnitude, and a parameter that is 0 in θ0 at ``floor`` times the largest |θ0| of
    its kind (mass, first moment, moment or product of inertia, rotor inertia; 1 in the kind's
    SI unit if all of them are 0), so no unit is mixed with another. ``floor`` = 0: a
    parameter that is 0 in θ0 stays 0."""
    gain = nonnegative_scalar("adaptive.adaptation_gain", gain)
    floor = nonnegative_scalar("adaptive.gain_floor", floor)
    theta0 = np.abs(np.asarray(theta0, dtype=float))
    scale = np.empty_like(theta0)
    for kind in np.unique(kinds):
        members = kinds == kind
        largest = float(theta0[members].max())
        scale[members] = largest if largest > 0.0 else 1.0
    return gain * (theta0 + floor * scale)


def parameter_lower_bounds(
    theta0: np.ndarray, kinds: np.ndarray, mass_fraction: float
) -> np.ndarray:
    """The projection's lower bounds (−∞ where there is none): each mass ≥ ``mass_fraction`` of
    its initial value, the diagonal of each rotational inertia (about the body origin) ≥ 0 and
    each reflected rotor inertia ≥ 0: necessary conditions of a physical body."""
    fraction = nonnegative_scalar("adaptive.mass_fraction", mass_fraction)
    if fraction > 1.0:
        raise ValueError(f"adaptive.mass_fraction must be <= 1, got {fraction}")
    theta0 = np.asarray(theta0, dtype=float)
    lower = np.full(theta0.shape, -np.inf)
    masses = kinds == KIND_MASS
    lower[masses] = fraction * theta0[masses]
    lower[kinds == KIND_ROTOR] = 0.0
    lower[kinds == KIND_INERTIA] = 0.0
    return lower


class AdaptiveController(LeafSystem):
    """Slotine–Li adaptive control (module docstring), sampled at a control period.

    Discrete state: the torque τ, the sliding surface s and the estimate θ̂ (in the order of
    :meth:`ArmRegressor.parameter_names`), each a state output port (zero-order hold, no direct
    feedthrough). An initialization event computes τ and s from the initial state with θ̂ = θ0
    (no adaptation), so the output is valid from t = 0; every period then computes τ_k and s_k
    and adapts θ̂. A non-finite state or estimate raises ``RuntimeError`` naming the time.

    ``generalized_force`` is in the plant's velocity (joint) order.

    .. pydrake_system::

        name: AdaptiveController
        input_ports:
        - estimated_state
        - desired_state
        - desired_acceleration
        output_ports:
        - generalized_force
        - sliding_surface
        - parameter_estimate
    """

    def __init__(
        self,
        regressor: ArmRegressor,
        friction: ArmModel,
        initial_parameters: Sequence[float],
        surface_gain: Sequence[float] | float,
        feedback_gain: Sequence[float] | float,
        adaptation_gain: Sequence[float],
        period: float,
        lower_bounds: Sequence[float] | None = None,
    ) -> None:
        """``friction`` gives F̂ (its :meth:`ArmModel.friction`); ``adaptation_gain`` is diag Γ
        (one value per parameter, e.g. from :func:`adaptation_gains`); ``lower_bounds``
        (e.g. :func:`parameter_lower_bounds`) turns the projection on."""
        super().__init__()
        n, p = regressor.num_velocities, regressor.num_parameters
        self._regressor, self._friction = regressor, friction
        self._n, self._p = n, p
        self.surface_gain = per_joint("surface_gain (Λ)", surface_gain, n, bound="positive")
        self.feedback_gain = per_joint("feedback_gain (P)", feedback_gain, n, bound="positive")
        self.period = positive_scalar("control_period", period)
        self.initial_parameters = self._vector("initial_parameters", initial_parameters)
        self.adaptation_gain = self._vector("adaptation_gain (Γ)", adaptation_gain)
        if np.any(self.adaptation_gain < 0.0):
            raise ValueError("adaptation_gain (Γ) must be >= 0")
        self.lower_bounds = None
        if lower_bounds is not None:
            lower = np.asarray(lower_bounds, dtype=float).ravel()
            if lower.size != p or np.any(np.isnan(lower)) or np.any(lower == np.inf):
                raise ValueError(f"lower_bounds must be {p} values, each finite or -inf")
            if np.any(self.initial_parameters < lower):
                raise ValueError("initial_parameters must satisfy lower_bounds")
            self.lower_bounds = lower
        self._step_gain = self.period * self.adaptation_gain
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_state = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._desired_acceleration = self.DeclareVectorInputPort("desired_acceleration", n)
        self._torque_index = self.DeclareDiscreteState(n)
        self._surface_index = self.DeclareDiscreteState(n)
        self._estimate_index = self.DeclareDiscreteState(self.initial_parameters)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclareStateOutputPort("generalized_force", self._torque_index)
        self.DeclareStateOutputPort("sliding_surface", self._surface_index)
        self.DeclareStateOutputPort("parameter_estimate", self._estimate_index)

    def _vector(self, name: str, values: Sequence[float]) -> np.ndarray:
        array = np.asarray(values, dtype=float).ravel()
        if array.size != self._p or not np.all(np.isfinite(array)):
            raise ValueError(f"{name} must be {self._p} finite values (one per parameter)")
        return array

    @property
    def num_joints(self) -> int:
        return self._n

    @property
    def regressor(self) -> ArmRegressor:
        return self._regressor

    def compute(
        self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(τ, s, θ̂_next) of the module docstring for state ``x`` = [q, q̇], desired
        [q_d, q̇_d], q̈_d and the current estimate ``theta``."""
        n, lam = self._n, self.surface_gain
        q, v = x[:n], x[n:]
        e, e_dot = x_d[:n] - q, x_d[n:] - v
        s = lam * e + e_dot
        Y = self._regressor.calc(q, v, x_d[n:] + lam * e, a_d + lam * e_dot)
        torque = Y @ theta + self._friction.friction(v) + self.feedback_gain * s
        theta_next = theta + self._step_gain * (Y.T @ s)
        if self.lower_bounds is not None:
            np.maximum(theta_next, self.lower_bounds, out=theta_next)
        return torque, s, theta_next

    def _inputs(self, context: Context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = self._estimated_state.Eval(context)
        if not math.isfinite(x.sum()):
            raise RuntimeError(
                f"AdaptiveController: non-finite estimated_state at t = {context.get_time()}"
            )
        return x, self._desired_state.Eval(context), self._desired_acceleration.Eval(context)

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        theta = context.get_discrete_state(self._estimate_index).get_value()
        torque, s, _ = self.compute(*self._inputs(context), theta)
        discrete_state.set_value(self._torque_index, torque)
        discrete_state.set_value(self._surface_index, s)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        theta = context.get_discrete_state(self._estimate_index).get_value()
        torque, s, theta_next = self.compute(*self._inputs(context), theta)
        if not (math.isfinite(torque.sum()) and math.isfinite(theta_next.sum())):
            raise RuntimeError(
                "AdaptiveController: non-finite torque or parameter estimate at "
                f"t = {context.get_time()}"
            )
        discrete_state.set_value(self._torque_index, torque)
        discrete_state.set_value(self._surface_index, s)
        discrete_state.set_value(self._estimate_index, theta_next)


def build_adaptive(wiring: Wiring) -> ControllerPorts:
    """The ``adaptive`` controller: Λ and P from ``smc:`` (as the SMC, for a fair comparison),
    γ, the gain floor and the projection from ``adaptive:``, θ0 and F̂ from the controller
    model (``controller_model:``, e.g. its mass scale: what a wrong model gives it)."""
    scenario, builder = wiring.scenario, wiring.builder
    config = scenario.adaptive
    with wiring.section("controller_model"):
        model = wiring.controller_model
        plant, context = model.plant_and_context()
        n = plant.num_velocities()
        friction = ArmModel(
            plant,
            coulomb_friction=model.coulomb(n),
            friction_smoothing=model.friction_smoothing,
            viscous_friction=model.viscous(n),
            context=context,
        )
    with wiring.section("adaptive"):
        regressor = ArmRegressor(plant, context)
        theta0 = regressor.parameters(context)
        gains = adaptation_gains(
            theta0, regressor.kinds, config.adaptation_gain, config.gain_floor
        )
        lower = (
            parameter_lower_bounds(theta0, regressor.kinds, config.mass_fraction)
            if config.projection else None
        )
        controller = AdaptiveController(
            regressor,
            friction,
            theta0,
            surface_gain=scenario.smc.surface_gain,
            feedback_gain=scenario.smc.feedback_gain,
            adaptation_gain=gains,
            period=scenario.control_period,
            lower_bounds=lower,
        )
    builder.AddNamedSystem("adaptive", controller)
    builder.Connect(wiring.estimated_state, controller.GetInputPort("estimated_state"))
    builder.Connect(wiring.desired_state, controller.GetInputPort("desired_state"))
    builder.Connect(
        wiring.desired_acceleration, controller.GetInputPort("desired_acceleration")
    )
    return ControllerPorts(
        controller.GetOutputPort("generalized_force"),
        {
            "sliding_surface": controller.GetOutputPort("sliding_surface"),
            "parameter_estimate": controller.GetOutputPort("parameter_estimate"),
        },
    )
