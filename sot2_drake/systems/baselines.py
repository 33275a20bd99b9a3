"""Baselines from Drake's own controllers, with gains matched to the SMC: ``idc`` (Drake's
InverseDynamicsController with integral action) and ``pid`` (Drake's PidController plus gravity
compensation).

Drake's controllers are continuous (direct feedthrough of the state); each baseline's torque
goes through a ``ZeroOrderHold`` at ``control_period``, so every controller in a comparison is
sampled at the same rate (1 kHz by default) as the discrete SMC. (The hold's first sample is
taken at t = 0 before the plant moves; only its logged value at t = 0 reads zero, because the
loggers publish at initialization before the first update.)
"""

from collections.abc import Callable
from typing import Any

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamicsController, PidController
from pydrake.systems.framework import (
    BasicVector,
    Context,
    LeafSystem,
    OutputPort,
)
from pydrake.systems.primitives import Adder, Gain, MatrixGain, ZeroOrderHold

from sot2_drake.core.checks import per_joint
from sot2_drake.systems.friction import CoulombFriction
from sot2_drake.systems.registry import ControllerPorts, Wiring

INTEGRAL_POLE_RATIO = 0.5
"""The matched integral pole is −c with c = INTEGRAL_POLE_RATIO · min(Λ, P/h_ii)."""


def nominal_inertias(plant: MultibodyPlant, context: Context | None = None) -> np.ndarray:
    """h_ii: the diagonal of the model's mass matrix H(q) at q = 0 (any n-DOF arm), in
    ``context`` (the model's believed inertias; a default context if none is given)."""
    context = plant.CreateDefaultContext() if context is None else context.Clone()
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    inertias = np.diag(plant.CalcMassMatrix(context)).copy()
    if not np.all(inertias > 0.0):
        raise ValueError(f"the mass matrix at q = 0 has a diagonal entry <= 0: {inertias}")
    return inertias


def matched_acceleration_gains(
    surface_gain: np.ndarray, feedback_gain: np.ndarray, inertias: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kp, ki, kd) of q̈ = q̈_d + kp e + kd ė + ki ∫e matched to the SMC's error dynamics.

    The SMC with an exact model gives H ṡ + (C + P)s = 0 with s = Λe + ė; with H ≈ diag(h_ii)
    near q = 0 each joint's error has the poles −Λ and −p, p = P/h_ii. The returned gains place
    the poles of e⃛ + kd ë + kp ė + ki e = 0 at −Λ, −p and an integral pole −c,
    c = :data:`INTEGRAL_POLE_RATIO` · min(Λ, p), slower than both:
    (s + Λ)(s + p)(s + c) gives kd = Λ + p + c, kp = Λp + (Λ + p)c, ki = Λpc. With c → 0 they
    are kd = Λ + P/h_ii, kp = ΛP/h_ii. Multiplying by h_ii gives the matched joint-torque
    gains of a PID (:func:`matched_torque_gains`).
    """
    lam, p = surface_gain, feedback_gain / inertias
    c = INTEGRAL_POLE_RATIO * np.minimum(lam, p)
    return lam * p + (lam + p) * c, lam * p * c, lam + p + c


def matched_torque_gains(
    surface_gain: np.ndarray, feedback_gain: np.ndarray, inertias: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Kp, Ki, Kd) of τ = Kp e + Kd ė + Ki ∫e + G: h_ii times the matched IDC gains.

    With Ki → 0 they are Kd = h_ii Λ + P and Kp = ΛP, independent of h_ii.
    """
    kp, ki, kd = matched_acceleration_gains(surface_gain, feedback_gain, inertias)
    return inertias * kp, inertias * ki, inertias * kd


def baseline_gains(
    config: Any,
    smc: Any,
    inertias: np.ndarray,
    matched: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``config``'s (kp, ki, kd), each empty list replaced by its value matched to ``smc``.

    ``config`` is an ``IdcConfig`` or ``PidConfig``, ``smc`` the scenario's ``SmcConfig`` (its Λ
    and P), ``inertias`` the h_ii of :func:`nominal_inertias` and ``matched`` one of
    :func:`matched_acceleration_gains`, :func:`matched_torque_gains`. Raises ``ValueError``
    naming the field for a wrong length, a non-finite value, kp or kd <= 0, or ki < 0.
    """
    n = inertias.size
    lam = per_joint("smc.surface_gain", smc.surface_gain, n, bound="positive")
    P = per_joint("smc.feedback_gain", smc.feedback_gain, n, bound="positive")
    defaults = dict(zip(("kp", "ki", "kd"), matched(lam, P, inertias), strict=True))
    bounds = {"kp": "positive", "ki": "nonnegative", "kd": "positive"}
    gains = []
    for name in ("kp", "ki", "kd"):
        values = getattr(config, name)
        gains.append(
            per_joint(name, values, n, bound=bounds[name]) if len(values) else defaults[name]
        )
    return gains[0], gains[1], gains[2]


def idc_gains(
    scenario: Any, model_plant: MultibodyPlant, model_context: Context | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``idc`` gains (kp, ki, kd) of ``scenario`` for its arm's model (plant, context)."""
    return baseline_gains(
        scenario.idc, scenario.smc, nominal_inertias(model_plant, model_context),
        matched_acceleration_gains,
    )


def pid_gains(
    scenario: Any, model_plant: MultibodyPlant, model_context: Context | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``pid`` gains (Kp, Ki, Kd) of ``scenario`` for its arm's model (plant, context)."""
    return baseline_gains(
        scenario.pid, scenario.smc, nominal_inertias(model_plant, model_context),
        matched_torque_gains,
    )


class GravityCompensation(LeafSystem):
    """G(q) = −CalcGravityGeneralizedForces of a private model plant (joint order).

    The plant is the controller's own (the pattern of Drake's JointStiffnessController); the
    output depends on ``estimated_state`` only (direct feedthrough, so put a hold after it).

    .. pydrake_system::

        name: GravityCompensation
        input_ports:
        - estimated_state
        output_ports:
        - generalized_force
    """

    def __init__(self, plant: MultibodyPlant, plant_context: Context | None = None) -> None:
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("the gravity compensation's model plant must be finalized")
        self._plant = plant
        self._context = (
            plant.CreateDefaultContext() if plant_context is None else plant_context.Clone()
        )
        self._nq = plant.num_positions()
        state = self.DeclareVectorInputPort(
            "estimated_state", plant.num_positions() + plant.num_velocities()
        )
        self._state = state
        self.DeclareVectorOutputPort(
            "generalized_force",
            plant.num_velocities(),
            self._calc,
            prerequisites_of_calc={state.ticket()},
        )

    def _calc(self, context: Context, output: BasicVector) -> None:
        self._plant.SetPositions(self._context, self._state.Eval(context)[: self._nq])
        output.SetFromVector(-self._plant.CalcGravityGeneralizedForces(self._context))


def _add_friction_feedforward(wiring: Wiring, name: str) -> OutputPort:
    """The model's friction F(q̇) from the estimated state, as a feedforward: +λ sgn(q̇) (a
    CoulombFriction −λ sgn q̇, negated) and, when the model assumes it, + b q̇."""
    builder, n = wiring.builder, wiring.num_joints
    model = wiring.controller_model
    friction = builder.AddNamedSystem(
        f"{name}_friction_model",
        CoulombFriction(model.coulomb(n), model.friction_smoothing),
    )
    builder.Connect(wiring.estimated_state, friction.GetInputPort("state"))
    negate = builder.AddNamedSystem(f"{name}_friction_feedforward", Gain(-1.0, n))
    builder.Connect(friction.GetOutputPort("generalized_force"), negate.get_input_port())
    viscous = model.viscous(n)
    if not np.any(viscous):
        return negate.get_output_port()
    damping = builder.AddNamedSystem(
        f"{name}_viscous_feedforward",
        MatrixGain(np.hstack([np.zeros((n, n)), np.diag(viscous)])),
    )
    builder.Connect(wiring.estimated_state, damping.get_input_port())
    total = builder.AddNamedSystem(f"{name}_friction_total", Adder(2, n))
    builder.Connect(negate.get_output_port(), total.get_input_port(0))
    builder.Connect(damping.get_output_port(), total.get_input_port(1))
    return total.get_output_port()


def _sum_and_hold(wiring: Wiring, name: str, torques: list[OutputPort]) -> OutputPort:
    """Σ torques, then a ZeroOrderHold at the control period: the controller's output."""
    builder, n = wiring.builder, wiring.num_joints
    torque = torques[0]
    if len(torques) > 1:
        total = builder.AddNamedSystem(f"{name}_torque", Adder(len(torques), n))
        for index, port in enumerate(torques):
            builder.Connect(port, total.get_input_port(index))
        torque = total.get_output_port()
    hold = builder.AddNamedSystem(
        f"{name}_zero_order_hold", ZeroOrderHold(wiring.scenario.control_period, n)
    )
    builder.Connect(torque, hold.get_input_port())
    return hold.get_output_port()


def build_idc(wiring: Wiring) -> ControllerPorts:
    """Drake's InverseDynamicsController (integral action, reference acceleration) on its own
    model plant, + the friction feedforward λ sgn(q̇) (``idc.friction_feedforward``), held by
    a ZeroOrderHold at the control period. Its model has no Coulomb friction: without the
    feedforward the ±5 N·m friction of the paper's arm is an unmodelled square-wave
    disturbance that the SMC's model does not suffer, so it is on by default."""
    builder = wiring.builder
    with wiring.section("controller_model"):
        model_plant, model_context = wiring.controller_model.plant_and_context()
    with wiring.section("idc"):
        kp, ki, kd = idc_gains(wiring.scenario, model_plant, model_context)
        idc = InverseDynamicsController(
            model_plant, kp, ki, kd, True, plant_context=model_context
        )
    builder.AddNamedSystem("idc", idc)  # pydrake keeps model_plant alive with idc
    builder.Connect(wiring.estimated_state, idc.get_input_port_estimated_state())
    builder.Connect(wiring.desired_state, idc.get_input_port_desired_state())
    builder.Connect(wiring.desired_acceleration, idc.get_input_port_desired_acceleration())
    torques = [idc.GetOutputPort("generalized_force")]
    if wiring.scenario.idc.friction_feedforward:
        torques.append(_add_friction_feedforward(wiring, "idc"))
    return ControllerPorts(_sum_and_hold(wiring, "idc", torques), {})


def build_pid(wiring: Wiring) -> ControllerPorts:
    """Drake's PidController on the state error + gravity compensation G(q) from a private
    model plant (+ λ sgn(q̇) with ``pid.friction_feedforward``), held by a ZeroOrderHold at
    the control period. No inertia or Coriolis model: the model-light baseline."""
    builder = wiring.builder
    with wiring.section("controller_model"):
        model_plant, model_context = wiring.controller_model.plant_and_context()
    with wiring.section("pid"):
        kp, ki, kd = pid_gains(wiring.scenario, model_plant, model_context)
        pid = builder.AddNamedSystem("pid", PidController(kp, ki, kd))
        gravity = builder.AddNamedSystem(
            "pid_gravity_compensation", GravityCompensation(model_plant, model_context)
        )
    builder.Connect(wiring.estimated_state, pid.get_input_port_estimated_state())
    builder.Connect(wiring.desired_state, pid.get_input_port_desired_state())
    builder.Connect(wiring.estimated_state, gravity.GetInputPort("estimated_state"))
    torques = [pid.get_output_port_control(), gravity.GetOutputPort("generalized_force")]
    if wiring.scenario.pid.friction_feedforward:
        torques.append(_add_friction_feedforward(wiring, "pid"))
    return ControllerPorts(_sum_and_hold(wiring, "pid", torques), {})



