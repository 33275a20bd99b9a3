"""The sliding-mode controller of Section 3.1 (docs/equations.md, 'The sliding-mode
controller'): its torque law on arrays (:func:`sliding_mode_law`), compiled in one LeafSystem
(:class:`SlidingModeController`, the one the scenarios wire when the compiled inverse dynamics
can model the arm), as a discrete Diagram of Drake's own systems
(:class:`SlidingModeControllerDiagram`, for the arms it cannot) and as a Python LeafSystem
(:class:`SlidingModeControllerReference`, the reference both are tested against).
:func:`make_sliding_mode_controller` picks the first that fits the model."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JointIndex, MultibodyForces, SpatialInertia
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, DiscreteValues, LeafSystem
from pydrake.systems.primitives import (
    Demultiplexer,
    Gain,
    MatrixGain,
    Multiplexer,
    Saturation,
    ZeroOrderHold,
)

from sot2_drake.core import inverse_dynamics_kernel, sliding_mode_kernel
from sot2_drake.core.checks import nonnegative_scalar, per_joint, positive_scalar
from sot2_drake.core.inverse_dynamics_kernel import TreeArrays, tree_inverse_dynamics
from sot2_drake.core.tracking_signals import signal_matrix
from sot2_drake.systems.friction import CoulombFriction
from sot2_drake.systems.model_tree import tree_arrays, unsupported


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
        self.refresh_tree()

    @property
    def tree(self) -> TreeArrays | None:
        """The model as the compiled inverse dynamics' arrays (read from ``context`` when the
        model is made, or by :meth:`refresh_tree`), or None (numba missing, or a plant
        :func:`~sot2_drake.systems.model_tree.unsupported` names): then
        :meth:`inverse_dynamics` calls Drake. Setting it (None: Drake's) sets what
        :meth:`inverse_dynamics` evaluates."""
        return self._tree

    @tree.setter
    def tree(self, tree: TreeArrays | None) -> None:
        self._tree = tree
        self._packed_tree = None if tree is None else tree.packed()  # what the kernel takes

    def refresh_tree(self) -> None:
        """Reads :attr:`tree` anew from the plant and :attr:`context`: call it after changing
        the context's parameters (masses, damping, rotor inertia) or the friction attributes,
        which the compiled path otherwise does not see. Systems made from this model before
        keep the tree they read (the compensator packs it when it is built)."""
        tree = None
        if inverse_dynamics_kernel.AVAILABLE and unsupported(self.plant) is None:
            inverse_dynamics_kernel.warm_up()
            tree = tree_arrays(self.plant, self.context, self.coulomb_friction,
                               self.viscous_friction, self.friction_smoothing)
        self.tree = tree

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
        the Christoffel form because it is symmetric in its two velocity arguments
        (docs/equations.md, 'The sliding-mode controller').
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
        H(q) q̈ + C(q,q̇) q̇ + G(q) + F(q̇), (15) with the model's friction (and its joints'
        damping and reflected inertia). Compiled when :attr:`tree` is set (the plant's
        parameters as the context held them when the model was made), else Drake's."""
        if self._packed_tree is not None:
            return tree_inverse_dynamics(self._packed_tree, q, v, vdot)
        return self.drake_inverse_dynamics(q, v, vdot)

    def drake_inverse_dynamics(self, q: np.ndarray, v: np.ndarray,
                               vdot: np.ndarray) -> np.ndarray:
        """:meth:`inverse_dynamics` by Drake's ``CalcInverseDynamics`` on the model's context
        (the reference of the compiled path)."""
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


def sliding_mode_law(
    model: ArmModel,
    surface_gain: np.ndarray,
    feedback_gain: np.ndarray,
    x: np.ndarray,
    x_d: np.ndarray,
    a_d: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """τ and s of the sliding-mode law (Section 3.1; docs/equations.md, 'The sliding-mode
    controller') for state ``x`` = [q, q̇], desired [q_d, q̇_d] and q̈_d (Λ = ``surface_gain``,
    P = ``feedback_gain``, per joint), from ``model``'s terms:

        e = q_d − q,   s = Λe + ė,   q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,
        τ = H(q) q̈_r + C(q,q̇) q̇_r + G(q) + F(q̇) + P s.
    """
    n = model.num_joints
    q, v = x[:n], x[n:]
    e, e_dot = x_d[:n] - q, x_d[n:] - v
    s = surface_gain * e + e_dot
    v_r = x_d[n:] + surface_gain * e
    a_r = a_d + surface_gain * e_dot
    H, C_v_r, G = model.terms(q, v, v_r)
    torque = H @ a_r + C_v_r + G + model.friction(v) + feedback_gain * s
    return torque, s


class _SlidingModeLaw:
    """What both sliding-mode controllers share: the model, the gains (validated, per joint),
    the period and the law on arrays."""

    def _set_law(self, model: ArmModel, surface_gain: Sequence[float] | float,
                 feedback_gain: Sequence[float] | float, period: float) -> int:
        n = model.num_joints
        self._model = model  # Drake's InverseDynamics keeps a pointer to the model's plant
        self._n = n
        self.surface_gain = per_joint("surface_gain (Λ)", surface_gain, n, bound="positive")
        self.feedback_gain = per_joint("feedback_gain (P)", feedback_gain, n, bound="positive")
        self.period = positive_scalar("control_period", period)
        return n

    @property
    def num_joints(self) -> int:
        return self._n

    @property
    def model(self) -> ArmModel:
        """The controller's model of the arm."""
        return self._model

    def _declare_sampled_law(self, n: int) -> None:
        """A LeafSystem's ports, state and events: the three inputs, τ and s as discrete
        groups 0 and 1 (state output ports), ``self._update`` periodic and at initialization."""
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_state = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._desired_acceleration = self.DeclareVectorInputPort("desired_acceleration", n)
        self._torque_index = self.DeclareDiscreteState(n)
        self._surface_index = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("generalized_force", self._torque_index)
        self.DeclareStateOutputPort("sliding_surface", self._surface_index)

    def compute(
        self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """τ and s of the sliding-mode law (Section 3.1) for state ``x`` = [q, q̇], desired
        [q_d, q̇_d] and q̈_d (:func:`sliding_mode_law` with this controller's model and gains):
        one update."""
        return sliding_mode_law(self._model, self.surface_gain, self.feedback_gain, x, x_d, a_d)


class SlidingModeControllerReference(_SlidingModeLaw, LeafSystem):
    """The sliding-mode controller of Section 3.1 as a Python LeafSystem: the
    reference :class:`SlidingModeController` and :class:`SlidingModeControllerDiagram` are
    tested against (the scenarios wire those). Each period it computes, from the arm's state
    (q, q̇) and the reference (q_d, q̇_d, q̈_d),

        e = q_d − q,   s = Λe + ė,   q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,
        τ = H(q) q̈_r + C(q,q̇) q̇_r + G(q) + F(q̇) + P s,

    the Slotine–Li form of the paper's τ_smc = H q̈_d + HΛė + Cq̇ + G + F + Cs + Ps, with the
    true Christoffel term C(q,q̇)q̇_r from its own model plant (:class:`ArmModel`). τ and s are
    discrete state, held between updates (zero-order hold); both output ports are state output
    ports, so the system has no direct feedthrough. An initialization event computes τ from the
    initial state, so the output is valid from t = 0.

    ``generalized_force`` is in the plant's velocity (joint) order.

    .. pydrake_system::

        name: SlidingModeControllerReference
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
        LeafSystem.__init__(self)
        self._declare_sampled_law(self._set_law(model, surface_gain, feedback_gain, period))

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


_SIGN_GAINS = (2.0**1000, 2.0**100)
"""As in :class:`~sot2_drake.systems.friction.CoulombFriction`: two gains whose product takes
every non-zero finite q̇ beyond ±1; clamped to [−1, 1] they are exactly sgn(q̇)."""


def _inverse_dynamics_context(model: ArmModel) -> Context:
    """A copy of the model's context for Drake's ``InverseDynamics``: its joint damping set to
    zero, since :meth:`ArmModel.terms` (the law's H, C, G) sees gravity only."""
    plant = model.plant
    if plant.num_force_elements() != 1:
        raise ValueError(
            "SlidingModeControllerDiagram: the model plant has force elements besides gravity "
            f"({plant.num_force_elements() - 1}); the compiled law assumes gravity only "
            "(use SlidingModeControllerReference)"
        )
    context = model.context.Clone()
    for index in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(index))
        if joint.num_velocities() > 0:
            joint.SetDampingVector(context, np.zeros(joint.num_velocities()))
    return context


class SlidingModeControllerDiagram(_SlidingModeLaw, Diagram):
    """The sliding-mode controller of Section 3.1, sampled at a control period, as a
    Diagram of compiled Drake systems: no Python runs in its update.

    Each period it samples, from the arm's state (q, q̇) and the reference (q_d, q̇_d, q̈_d),

        e = q_d − q,   s = Λe + ė,   q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,
        τ = H(q) q̈_r + C(q,q̇) q̇_r + G(q) + F(q̇) + P s,

    the Slotine–Li form of the paper's τ_smc = H q̈_d + HΛė + Cq̇ + G + F + Cs + Ps, with the
    true Christoffel term C(q,q̇)q̇_r of its own model (:class:`ArmModel`). How, with Drake's
    ``InverseDynamics`` (ID(q, w, α) = H(q)α + C(q,w)w + G(q)) on the model's context, twice:
    C(q,·)· is a symmetric bilinear form, so with w₁ = (q̇ + q̇_r)/(2√2), w₂ = (q̇ − q̇_r)/2,

        2·ID(q, w₁, q̈_r) − ID(q, w₂, q̈_r) = H q̈_r + C(q,q̇) q̇_r + G   (exactly, in exact
        arithmetic; to rounding in floating point);

    the linear parts (e, s, q̇_r, q̈_r, w₁, w₂, P s, the viscous b q̇) are one ``MatrixGain`` of
    the stacked inputs, the Coulomb λ sgn(q̇) the saturated-gain sign of
    :class:`~sot2_drake.systems.friction.CoulombFriction` (or its λ tanh(q̇/ε) when the model
    smooths it). τ and s go through ``ZeroOrderHold`` s at the period (offset 0): the outputs
    are their state, held between samples, no direct feedthrough. As with any Drake
    ``ZeroOrderHold``, the outputs are zero until the first sample at t = 0 (only what reads
    them *before* that instant's updates sees it: a logger's sample at t = 0); the torque over
    [0, h) is the sample at t = 0. Equal to :class:`SlidingModeControllerReference` to
    rounding (tests/test_smc.py). A non-finite state gives a non-finite τ (the Simulator's
    divergence monitor of :func:`~sot2_drake.scenario.wiring.simulate` stops such a run).
    :func:`make_sliding_mode_controller` wires it for the models the compiled
    :class:`SlidingModeController` cannot take (any plant Drake's ``InverseDynamics`` takes;
    its eleven systems cost every integration step of the diagram they are in:
    docs/performance.md has the figures).

    ``generalized_force`` is in the plant's velocity (joint) order.

    .. pydrake_system::

        name: SlidingModeControllerDiagram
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
        Diagram.__init__(self)
        n = self._set_law(model, surface_gain, feedback_gain, period)
        context = _inverse_dynamics_context(model)
        smoothed = model.friction_smoothing > 0.0
        one = np.eye(n)
        # Rows of the stacked input z = [q, q̇, q_d, q̇_d, q̈_d].
        q, v, v_r, a_r, s = (signal_matrix(kind, self.surface_gain)
                             for kind in ("q", "q_dot", "q_dot_r", "q_ddot_r", "s"))
        linear = np.diag(self.feedback_gain) @ s + np.diag(model.viscous_friction) @ v
        blocks = [q, (v + v_r) / (2.0 * math.sqrt(2.0)), a_r, q, 0.5 * (v - v_r), linear, s]
        sizes = [2 * n, n, 2 * n, n, n]
        if not smoothed:
            blocks.append(_SIGN_GAINS[0] * v)
            sizes.append(n)
        builder = DiagramBuilder()
        stack = builder.AddNamedSystem("stack_inputs", Multiplexer([2 * n, 2 * n, n]))
        rows = builder.AddNamedSystem("linear_terms", MatrixGain(np.vstack(blocks)))
        split = builder.AddNamedSystem("split", Demultiplexer(sizes))
        builder.Connect(stack.get_output_port(), rows.get_input_port())
        builder.Connect(rows.get_output_port(), split.get_input_port())
        law = builder.AddNamedSystem("torque_law", MatrixGain(np.hstack(
            [2.0 * one, -one, -one if smoothed else np.diag(model.coulomb_friction), one])))
        terms = builder.AddNamedSystem("stack_terms", Multiplexer([n, n, n, n]))
        for sign, (state_out, name) in enumerate(((0, "plus"), (2, "minus"))):
            dynamics = builder.AddNamedSystem(f"inverse_dynamics_{name}", InverseDynamics(
                model.plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics, context))
            builder.Connect(split.get_output_port(state_out),
                            dynamics.get_input_port_estimated_state())
            builder.Connect(split.get_output_port(1),
                            dynamics.get_input_port_desired_acceleration())
            builder.Connect(dynamics.get_output_port_generalized_force(),
                            terms.get_input_port(sign))
        if smoothed:
            friction = builder.AddNamedSystem("model_friction", CoulombFriction(
                model.coulomb_friction, model.friction_smoothing))
        else:
            more = builder.AddNamedSystem("velocity_scaled_more", Gain(_SIGN_GAINS[1], n))
            friction = builder.AddNamedSystem("sign", Saturation(-np.ones(n), np.ones(n)))
            builder.Connect(split.get_output_port(5), more.get_input_port())
            builder.Connect(more.get_output_port(), friction.get_input_port())
        builder.Connect(friction.get_output_port(), terms.get_input_port(2))
        builder.Connect(split.get_output_port(3), terms.get_input_port(3))
        builder.Connect(terms.get_output_port(), law.get_input_port())
        torque_hold = builder.AddNamedSystem("torque_hold", ZeroOrderHold(self.period, n))
        surface_hold = builder.AddNamedSystem("surface_hold", ZeroOrderHold(self.period, n))
        self._holds = (torque_hold, surface_hold)
        builder.Connect(law.get_output_port(), torque_hold.get_input_port())
        builder.Connect(split.get_output_port(4), surface_hold.get_input_port())
        builder.ExportInput(stack.get_input_port(0), "estimated_state")
        if smoothed:
            builder.ConnectInput("estimated_state", friction.get_input_port())
        builder.ExportInput(stack.get_input_port(1), "desired_state")
        builder.ExportInput(stack.get_input_port(2), "desired_acceleration")
        builder.ExportOutput(torque_hold.get_output_port(), "generalized_force")
        builder.ExportOutput(surface_hold.get_output_port(), "sliding_surface")
        builder.BuildInto(self)

    def latch_initial_sample(self, root_context: Context) -> None:
        """Sets the held τ and s in ``root_context`` (a context of the diagram this controller
        is in) to what a sample of its current inputs gives: call it once the initial state is
        set, before the simulator's ``Initialize``."""
        for hold in self._holds:
            context = hold.GetMyMutableContextFromRoot(root_context)
            context.SetDiscreteState(0, hold.get_input_port().Eval(context))



def latch_initial_samples(diagram: Diagram, root_context: Context) -> None:
    """:meth:`SlidingModeControllerDiagram.latch_initial_sample` for every such SMC directly
    in ``diagram`` (the compiled :class:`SlidingModeController` samples at initialization)."""
    for system in diagram.GetSystems():
        if isinstance(system, SlidingModeControllerDiagram):
            system.latch_initial_sample(root_context)


class SlidingModeController(_SlidingModeLaw, LeafSystem):
    """The sliding-mode controller of Section 3.1, sampled at a control period, in
    one compiled call per update (:func:`~sot2_drake.core.sliding_mode_kernel.
    sliding_mode_period`, on the compiled inverse dynamics of the model's kinematic tree).

    Each period it computes, from the arm's state (q, q̇) and the reference (q_d, q̇_d, q̈_d),

        e = q_d − q,   s = Λe + ė,   q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,
        τ = H(q) q̈_r + C(q,q̇) q̇_r + G(q) + F(q̇) + P s,

    the Slotine–Li form of the paper's τ_smc = H q̈_d + HΛė + Cq̇ + G + F + Cs + Ps, with the
    true Christoffel term C(q,q̇)q̇_r of its own model (:class:`ArmModel`: its tree as the
    model's context held it when the model was made or last refreshed). τ and s are discrete
    state, held between updates (zero-order hold); both output ports are state output ports
    (no direct feedthrough); an initialization event samples τ from the initial state, so the
    output is valid from t = 0. A non-finite ``estimated_state`` raises at the update. Equal
    to :class:`SlidingModeControllerReference` and :class:`SlidingModeControllerDiagram` to
    rounding (tests/test_smc.py). A model the compiled dynamics cannot read (``model.tree`` is
    None: numba missing, or a plant :func:`~sot2_drake.systems.model_tree.unsupported` names) is
    refused by name: :func:`make_sliding_mode_controller` then wires the Diagram.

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
        LeafSystem.__init__(self)
        n = self._set_law(model, surface_gain, feedback_gain, period)
        if model.tree is None:  # ArmModel leaves it None without numba or for such a plant
            reason = unsupported(model.plant) or (
                "model.tree is None" if sliding_mode_kernel.AVAILABLE else "numba is not installed")
            raise ValueError(
                f"SlidingModeController: the compiled law cannot model this arm ({reason}); "
                "use SlidingModeControllerDiagram (make_sliding_mode_controller picks it)"
            )
        sliding_mode_kernel.warm_up()
        self._constants = sliding_mode_kernel.law_constants(
            model.tree, self.surface_gain, self.feedback_gain)
        self._declare_sampled_law(n)

    def latch_initial_sample(self, root_context: Context) -> None:
        """Sets the held τ and s in ``root_context`` (a context of the diagram this controller
        is in) to what a sample of its current inputs gives, as the initialization event does
        at ``Initialize`` (the same call as :meth:`SlidingModeControllerDiagram.
        latch_initial_sample`, for diagrams that step without ``Initialize``)."""
        context = self.GetMyMutableContextFromRoot(root_context)
        values = self.AllocateDiscreteVariables()
        self._update(context, values)
        context.SetDiscreteState(values)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        if not sliding_mode_kernel.sliding_mode_period(
            *self._constants, self._estimated_state.Eval(context),
            self._desired_state.Eval(context), self._desired_acceleration.Eval(context),
            discrete_state.get_mutable_value(self._torque_index),
            discrete_state.get_mutable_value(self._surface_index),
        ):
            raise RuntimeError(
                f"SlidingModeController: non-finite estimated_state at t = {context.get_time()}"
            )


def make_sliding_mode_controller(
    model: ArmModel,
    surface_gain: Sequence[float] | float,
    feedback_gain: Sequence[float] | float,
    period: float,
) -> SlidingModeController | SlidingModeControllerDiagram:
    """The compiled :class:`SlidingModeController` when ``model.tree`` is set, else the
    :class:`SlidingModeControllerDiagram` of Drake's systems (the same law, to rounding)."""
    if model.tree is not None:
        return SlidingModeController(model, surface_gain, feedback_gain, period)
    return SlidingModeControllerDiagram(model, surface_gain, feedback_gain, period)
