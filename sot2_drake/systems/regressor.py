"""The dynamic regressor of a MultibodyPlant arm: Y(q, q̇, q̇_r, q̈_r) θ = H q̈_r + C q̇_r + G.

The inverse dynamics of a rigid-body tree is linear in each body's 10 inertial parameters,
expressed in the body frame B about its origin Bo (Khalil & Dombre, "Modeling, Identification
and Control of Robots", 2002, ch. 9; the "standard parameters"),

    θ_B = [m, m·p_x, m·p_y, m·p_z, I_xx, I_yy, I_zz, I_xy, I_xz, I_yz]

(m the mass, p = p_BoBcm_B the centre of mass, I = I_BBo_B the rotational inertia about Bo),
and in the reflected inertia ρ_j = I_rotor,j · gear_ratio_j² of each actuated 1-DOF joint,
which adds ρ_j to H_jj only. :class:`ArmRegressor` stacks them as θ = [θ_B1, …, θ_Bk, ρ_1, …]
for every body that can move (the world and bodies welded to it do not enter).

**How Y is computed.** Newton–Euler about Bo, in B, with ω, α the angular velocity and
acceleration of B and a the (classical) acceleration of Bo minus gravity g, gives the wrench
on B that the joints must supply,

    f = m a + (S(α) + S(ω)²) h,      n = I α + S(ω) I ω − S(a) h,     h = m p,

linear in θ_B: (n, f) = Φ(ω, α, a) θ_B with a 6×10 matrix Φ. The joint torque is
Σ_B J_Bᵀ Φ_B θ_B + diag(q̈) ρ, J_B the body's spatial-velocity Jacobian (expressed in B).
That is the inverse dynamics ID(q, u, u̇) = H u̇ + C(q,u)u + G. The Slotine–Li term with
two velocities comes from it by polarization (C(q,·)· is symmetric in the Christoffel form):

    H q̈_r + C(q,q̇)q̇_r + G = [ID(q, q̇ + q̇_r, 2q̈_r; 4g) − ID(q, q̇ − q̇_r, −2q̈_r; 0)] / 4,

where the ``; 4g`` / ``; 0`` is the gravity put into the first evaluation only. Drake gives the
kinematics (J_B, the body poses, the spatial accelerations J_B u̇ + J̇_B u of both evaluations
through ``CalcSpatialAccelerationsFromVdot``) and NumPy assembles Φ for all bodies at once,
so Y is exact (round-off only) for any plant whose inertias Drake models (rigid bodies and
rotor inertias; no joint damping, force elements or external forces).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable, JointActuatorIndex
from pydrake.systems.framework import Context

BODY_PARAMETERS: tuple[str, ...] = (
    "mass", "mpx", "mpy", "mpz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"
)
"""The 10 inertial parameters of a body, in the order of θ_B."""

KIND_MASS, KIND_FIRST_MOMENT, KIND_INERTIA, KIND_PRODUCT, KIND_ROTOR = 0, 1, 2, 3, 4
"""Parameter kinds (:attr:`ArmRegressor.kinds`): mass (kg), first moment (kg·m), moment and
product of inertia about the body origin (kg·m²), reflected rotor inertia (kg·m²)."""
_BODY_KINDS = (KIND_MASS,) + (KIND_FIRST_MOMENT,) * 3 + (KIND_INERTIA,) * 3 + (KIND_PRODUCT,) * 3


def _skew(x: np.ndarray) -> np.ndarray:
    """S(x) with S(x) y = x × y, for a stack x of shape (k, 3): shape (k, 3, 3)."""
    out = np.zeros(x.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -x[..., 2], x[..., 1]
    out[..., 1, 0], out[..., 1, 2] = x[..., 2], -x[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -x[..., 1], x[..., 0]
    return out


def _inertia_map(x: np.ndarray) -> np.ndarray:
    """L(x) with I x = L(x) [I_xx, I_yy, I_zz, I_xy, I_xz, I_yz], for stacks (k, 3) → (k, 3, 6)."""
    out = np.zeros(x.shape[:-1] + (3, 6))
    x1, x2, x3 = x[..., 0], x[..., 1], x[..., 2]
    out[..., 0, 0], out[..., 0, 3], out[..., 0, 4] = x1, x2, x3
    out[..., 1, 1], out[..., 1, 3], out[..., 1, 5] = x2, x1, x3
    out[..., 2, 2], out[..., 2, 4], out[..., 2, 5] = x3, x1, x2
    return out


def body_wrench_map(omega: np.ndarray, alpha: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Φ of (n, f) = Φ θ_B for stacks (k, 3) of ω, α and a (gravity already subtracted), all
    expressed in each body's frame: shape (k, 6, 10), rows [n; f] (moment about Bo; force)."""
    k = omega.shape[0]
    phi = np.zeros((k, 6, 10))
    S_w = _skew(omega)
    phi[:, 3:, 0] = accel
    phi[:, 3:, 1:4] = _skew(alpha) + S_w @ S_w
    phi[:, :3, 1:4] = -_skew(accel)
    phi[:, :3, 4:] = _inertia_map(alpha) + S_w @ _inertia_map(omega)
    return phi


class ArmRegressor:
    """Y(q, q̇, q̇_r, q̈_r) of a finalized MultibodyPlant, with θ as in the module docstring.

    It owns a private context (a clone of ``context``, or a default one) for the kinematics,
    which do not depend on θ. ``parameters(context)`` reads θ of any context of the plant, so
    the θ of a controller model's scaled context is that controller's initial estimate.
    """

    def __init__(self, plant: MultibodyPlant, context: Context | None = None) -> None:
        if not plant.is_finalized():
            raise ValueError("the regressor's plant must be finalized")
        self.plant = plant
        self._context = plant.CreateDefaultContext() if context is None else context.Clone()
        welded = {int(body.index()) for body in plant.GetBodiesWeldedTo(plant.world_body())}
        self.bodies = [
            BodyIndex(i) for i in range(1, plant.num_bodies()) if i not in welded
        ]
        self._body_objects = [plant.get_body(index) for index in self.bodies]
        self._frames = [body.body_frame() for body in self._body_objects]
        self._rows = np.array([int(index) for index in self.bodies], dtype=int)
        self.actuators = [JointActuatorIndex(i) for i in range(plant.num_actuators())]
        self._rotor_velocity = np.array(
            [plant.get_joint_actuator(index).joint().velocity_start() for index in self.actuators],
            dtype=int,
        )
        for index in self.actuators:
            joint = plant.get_joint_actuator(index).joint()
            if joint.num_velocities() != 1:
                raise ValueError(
                    f"actuator of joint {joint.name()!r}: rotor inertia needs a 1-DOF joint"
                )
        self.num_velocities = plant.num_velocities()
        self._num_body_parameters = 10 * len(self.bodies)
        self.num_parameters = self._num_body_parameters + len(self.actuators)
        self.kinds = np.array(
            list(_BODY_KINDS) * len(self.bodies) + [KIND_ROTOR] * len(self.actuators), dtype=int
        )
        """The kind of each parameter (KIND_MASS, …, KIND_ROTOR)."""
        gravity = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
        self._gravity = np.array(
            [
                gravity if plant.gravity_field().is_enabled(body.model_instance())
                else np.zeros(3)
                for body in self._body_objects
            ]
        ).reshape(-1, 3)
        self._zero3 = np.zeros(3)
        self._feature_map = polarized_feature_map()

    # ---------------------------------------------------------------------------------------
    # Parameters

    def parameter_names(self) -> list[str]:
        """"link2.mass", "link2.mpx", …, "motor1.reflected_inertia": one name per entry of θ."""
        names = []
        for body in self._body_objects:
            names += [f"{body.name()}.{name}" for name in BODY_PARAMETERS]
        for index in self.actuators:
            names.append(f"{self.plant.get_joint_actuator(index).name()}.reflected_inertia")
        return names

    def parameters(self, context: Context | None = None) -> np.ndarray:
        """θ of ``context`` (a context of the plant; default: the plant's default values)."""
        plant = self.plant
        context = plant.CreateDefaultContext() if context is None else context
        theta = np.empty(self.num_parameters)
        for k, body in enumerate(self._body_objects):
            M = body.CalcSpatialInertiaInBodyFrame(context)
            mass = M.get_mass()
            inertia = M.CalcRotationalInertia().CopyToFullMatrix3()
            theta[10 * k] = mass
            if mass != 0.0:  # a massless body's centre of mass is undefined
                theta[10 * k + 1 : 10 * k + 4] = mass * np.asarray(M.get_com())
            else:
                theta[10 * k + 1 : 10 * k + 4] = 0.0
            theta[10 * k + 4 : 10 * k + 10] = (
                inertia[0, 0], inertia[1, 1], inertia[2, 2],
                inertia[0, 1], inertia[0, 2], inertia[1, 2],
            )
        for j, index in enumerate(self.actuators):
            actuator = plant.get_joint_actuator(index)
            theta[self._num_body_parameters + j] = actuator.calc_reflected_inertia(context)
        return theta

    def masses(self, theta: np.ndarray) -> np.ndarray:
        """The body masses within θ."""
        return np.asarray(theta)[: self._num_body_parameters : 10]

    # ---------------------------------------------------------------------------------------
    # Regressor

    def _accelerations(self, v: np.ndarray, vdot: np.ndarray) -> np.ndarray:
        """[α; a] of every body (world frame, about Bo) at velocity ``v``, acceleration
        ``vdot``, shape (k, 6)."""
        self.plant.SetVelocities(self._context, v)
        accelerations = self.plant.CalcSpatialAccelerationsFromVdot(self._context, vdot)
        return np.array([accelerations[i].get_coeffs() for i in self._rows])

    def calc(
        self, q: np.ndarray, v: np.ndarray, v_r: np.ndarray, a_r: np.ndarray
    ) -> np.ndarray:
        """Y (n × p) with Y θ = H(q) q̈_r + C(q, q̇) q̇_r + G(q), C in the Christoffel form."""
        plant, context, k = self.plant, self._context, len(self._frames)
        v, v_r, a_r = (np.asarray(x, dtype=float) for x in (v, v_r, a_r))
        plant.SetPositions(context, q)
        world = plant.world_frame()
        J = np.empty((k, 6, self.num_velocities))
        R_BW = np.empty((k, 3, 3))
        for b, frame in enumerate(self._frames):
            R_BW[b] = plant.CalcRelativeRotationMatrix(context, frame, world).matrix()
            J[b] = plant.CalcJacobianSpatialVelocity(
                context, JacobianWrtVariable.kV, frame, self._zero3, world, frame
            )
        # The two evaluations of the polarization: Δ[α; a] (with 4g in the first), in B.
        delta = self._accelerations(v + v_r, 2.0 * a_r) - self._accelerations(v - v_r, -2.0 * a_r)
        delta[:, 3:] -= 4.0 * self._gravity
        features = np.empty((k, 15))
        features[:, :6] = (R_BW @ delta.reshape(k, 2, 3).transpose(0, 2, 1)).transpose(
            0, 2, 1
        ).reshape(k, 6)
        omega = J[:, :3, :] @ np.stack([v, v_r], axis=1)  # (k, 3, 2): ω and ω_r in B
        features[:, 6:] = (omega[:, :, 0, None] * omega[:, None, :, 1]).reshape(k, 9)
        phi = (features @ self._feature_map).reshape(k, 6, 10)
        Y = np.zeros((self.num_velocities, self.num_parameters))
        # Y_B = J_Bᵀ Φ_B / 4 for each body, side by side.
        Y[:, : self._num_body_parameters] = (
            (J.transpose(0, 2, 1) @ phi).transpose(1, 0, 2).reshape(self.num_velocities, -1)
        )
        Y[self._rotor_velocity, self._num_body_parameters + np.arange(len(self.actuators))] = (
            a_r[self._rotor_velocity]
        )
        return Y


def polarized_feature_map() -> np.ndarray:
    """E (15 × 60) with vec Φ = z E / 4 for the polarized difference of the module docstring:
    z = [Δα, Δa, vec(ω ω_rᵀ)], Δα, Δa the differences of the two evaluations' α and a
    (gravity included), ω and ω_r = J_B q̇_r the angular velocities.

    Φ is linear in (α, a) and quadratic in ω; for a quadratic q, q(ω + ω_r) − q(ω − ω_r) =
    Σ_ij ω_i ω_r,j [q(e_i + e_j) − q(e_i − e_j)], so every row is an evaluation of
    :func:`body_wrench_map` at unit vectors. The ¼ is folded into E.
    """
    eye, zero = np.eye(3), np.zeros((3, 3))
    rows = [body_wrench_map(zero, eye, zero), body_wrench_map(zero, zero, eye)]
    plus = np.array([eye[i] + eye[j] for i in range(3) for j in range(3)])
    minus = np.array([eye[i] - eye[j] for i in range(3) for j in range(3)])
    zero9 = np.zeros((9, 3))
    rows.append(
        body_wrench_map(plus, zero9, zero9) - body_wrench_map(minus, zero9, zero9)
    )
    return 0.25 * np.concatenate(rows).reshape(15, 60)
