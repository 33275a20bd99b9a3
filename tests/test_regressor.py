"""Tests for sot2_drake.systems.regressor: Y θ against Drake's own dynamics, exactly."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import (
    JointActuatorIndex,
    MultibodyForces,
    MultibodyForces_,
    RotationalInertia,
    SpatialInertia,
    SpatialInertia_,
    UnitInertia_,
)

from sot2_drake.systems.arm import (
    PaperArm,
    load_arm_plant,
    paper_arm_plant,
    serial_arm_urdf,
    serial_chain_links,
    serial_chain_plant,
)
from sot2_drake.systems.controller_model import ControllerModel
from sot2_drake.systems.regressor import (
    KIND_MASS,
    KIND_ROTOR,
    ArmRegressor,
    body_wrench_map,
)
from sot2_drake.systems.smc import ArmModel


def urdf_arm(directory: Path):
    links = serial_chain_links(
        4,
        mass=[3.0, 2.0, 1.5, 0.5],
        length=[0.5, 0.4, 0.3, 0.2],
        centroid=[0.25, 0.1, 0.3, 0.05],
        rotor_inertia=[0.6, 0.45, 0.3, 0.15],
        axes=["z", "-y", "x", "-z"],
    )
    path = directory / "chain4.urdf"
    path.write_text(serial_arm_urdf(links, robot_name="chain4"))
    return load_arm_plant(path)


@pytest.fixture(params=["paper", "chain7", "urdf4"])
def plant(request, tmp_path: Path):
    if request.param == "paper":
        return paper_arm_plant()
    if request.param == "chain7":
        return serial_chain_plant(7)
    return urdf_arm(tmp_path)


def randomize_inertias(plant, context, rng: np.random.Generator) -> None:
    """Physically valid random inertias (every one of the 10 parameters non-zero) and rotor
    inertias, in ``context``."""
    for body in ArmRegressor(plant).bodies:
        central = np.diag(rng.uniform(0.05, 0.2, 3))
        central[2, 2] = central[0, 0] + central[1, 1] - 0.01  # triangle inequality holds
        R = RotationMatrix(RollPitchYaw(rng.uniform(-math.pi, math.pi, 3))).matrix()
        inertia = RotationalInertia(*_six(R @ central @ R.T))
        M = SpatialInertia.MakeFromCentralInertia(
            rng.uniform(0.5, 4.0), rng.uniform(-0.3, 0.3, 3), inertia
        )
        plant.get_body(body).SetSpatialInertiaInBodyFrame(context, M)
    for index in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(index))
        actuator.SetRotorInertia(context, rng.uniform(0.1, 1.0))


def _six(inertia: np.ndarray) -> tuple[float, ...]:
    """[I_xx, I_yy, I_zz, I_xy, I_xz, I_yz] of a 3×3 rotational inertia."""
    i = inertia
    return i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]


def drake_torque(plant, context, q, v, v_r, a_r) -> np.ndarray:
    """H q̈_r + C(q,q̇) q̇_r + G from Drake's mass matrix, bias term and gravity."""
    H, C_v_r, G = ArmModel(plant, context=context).terms(q, v, v_r)
    return H @ a_r + C_v_r + G


def assert_close(actual, expected, tol: float = 1e-9) -> None:
    scale = max(1.0, float(np.max(np.abs(expected))))
    error = float(np.max(np.abs(actual - expected)))
    assert error <= tol * scale, f"error {error:.3g} > {tol:g} x {scale:.3g}"


def random_states(n: int, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (
            rng.uniform(-math.pi, math.pi, n),
            rng.uniform(-3.0, 3.0, n),
            rng.uniform(-3.0, 3.0, n),
            rng.uniform(-10.0, 10.0, n),
        )


def test_y_theta_is_drakes_slotine_li_torque(plant) -> None:
    n = plant.num_velocities()
    regressor = ArmRegressor(plant)
    default = plant.CreateDefaultContext()
    random = plant.CreateDefaultContext()
    randomize_inertias(plant, random, np.random.default_rng(3))
    for context in (default, random):
        theta = regressor.parameters(context)
        for q, v, v_r, a_r in random_states(n, 10, seed=n):
            Y = regressor.calc(q, v, v_r, a_r)
            assert Y.shape == (n, regressor.num_parameters)
            # Measured: max error ≤ 2e-15 of the torque scale (all three arms).
            assert_close(Y @ theta, drake_torque(plant, context, q, v, v_r, a_r))


def test_y_at_the_actual_motion_is_drakes_inverse_dynamics(plant) -> None:
    n = plant.num_velocities()
    regressor = ArmRegressor(plant)
    context = plant.CreateDefaultContext()
    randomize_inertias(plant, context, np.random.default_rng(5))
    theta = regressor.parameters(context)
    forces = MultibodyForces(plant)
    for q, v, _, a in random_states(n, 10, seed=11):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        forces.SetZero()
        plant.CalcForceElementsContribution(context, forces)  # gravity only: no other element
        expected = plant.CalcInverseDynamics(context, a, forces)
        assert_close(regressor.calc(q, v, v, a) @ theta, expected)


def test_every_column_is_drakes_parameter_derivative() -> None:
    """Y's columns are ∂τ/∂θ from Drake's AutoDiff plant, θ seeded as the derivatives."""
    plant = serial_chain_plant(3, axes=["z", "-y", "x"])
    regressor = ArmRegressor(plant)
    context = plant.CreateDefaultContext()
    randomize_inertias(plant, context, np.random.default_rng(7))
    theta, p = regressor.parameters(context), regressor.num_parameters
    ad = plant.ToAutoDiffXd()
    ad_context = ad.CreateDefaultContext()
    seeded = [AutoDiffXd(theta[i], np.eye(p)[i]) for i in range(p)]
    for k, index in enumerate(regressor.bodies):
        m, *rest = seeded[10 * k : 10 * k + 10]
        com = np.array([rest[0] / m, rest[1] / m, rest[2] / m])
        unit = UnitInertia_[AutoDiffXd](*(value / m for value in rest[3:]))
        M = SpatialInertia_[AutoDiffXd](m, com, unit, True)
        ad.get_body(index).SetSpatialInertiaInBodyFrame(ad_context, M)
    for j in range(plant.num_actuators()):
        actuator = ad.get_joint_actuator(JointActuatorIndex(j))
        actuator.SetRotorInertia(ad_context, seeded[10 * len(regressor.bodies) + j])
    forces = MultibodyForces_[AutoDiffXd](ad)
    lift = np.vectorize(AutoDiffXd, otypes=[object])
    for q, v, v_r, a_r in random_states(3, 5, seed=13):
        # Polarization on the AutoDiff plant: [ID(v + v_r, 2a_r) − ID(v − v_r, −2a_r)]/4 + G.
        ad.SetPositions(ad_context, lift(q))
        ad.SetVelocities(ad_context, lift(v + v_r))
        plus = ad.CalcInverseDynamics(ad_context, lift(2.0 * a_r), forces)
        ad.SetVelocities(ad_context, lift(v - v_r))
        minus = ad.CalcInverseDynamics(ad_context, lift(-2.0 * a_r), forces)
        gravity = ad.CalcGravityGeneralizedForces(ad_context)
        expected = ExtractGradient((plus - minus) / 4.0 - gravity)
        # Measured: max column error ≤ 4e-16 of the largest entry (≈ 4e-15 absolute).
        assert_close(regressor.calc(q, v, v_r, a_r), expected, tol=1e-12)


def test_parameters_names_and_kinds(tmp_path: Path) -> None:
    plant = paper_arm_plant()
    regressor = ArmRegressor(plant)
    names = regressor.parameter_names()
    assert regressor.num_parameters == 33 == len(names) == len(set(names))
    assert names[:4] == ["link1.mass", "link1.mpx", "link1.mpy", "link1.mpz"]
    assert names[-3:] == [f"motor{i}.reflected_inertia" for i in (1, 2, 3)]
    theta = regressor.parameters()
    np.testing.assert_array_equal(regressor.masses(theta), [34.0, 30.0, 26.0])
    np.testing.assert_array_equal(theta[regressor.kinds == KIND_ROTOR], [3.62, 2.35, 1.95])
    # Link 2: a 30 kg point mass 0.6 m along x: m p = (18, 0, 0), I_yy = I_zz = m·0.6².
    np.testing.assert_allclose(theta[10:20], [30, 18, 0, 0, 0, 10.8, 10.8, 0, 0, 0], atol=1e-12)
    # A URDF's base link is welded to the world: it has no parameters.
    urdf = ArmRegressor(urdf_arm(tmp_path))
    assert urdf.num_parameters == 44
    assert not any(name.startswith("base.") for name in urdf.parameter_names())


def test_theta_of_a_scaled_controller_model_is_the_initial_estimate() -> None:
    plant, context = ControllerModel(PaperArm(), mass_scale=0.7).plant_and_context()
    regressor = ArmRegressor(plant, context)
    exact, scaled = regressor.parameters(), regressor.parameters(context)
    body = regressor.kinds != KIND_ROTOR
    np.testing.assert_allclose(scaled[body], 0.7 * exact[body], rtol=1e-14)
    np.testing.assert_array_equal(scaled[~body], exact[~body])
    np.testing.assert_allclose(regressor.masses(scaled), [23.8, 21.0, 18.2], rtol=1e-14)
    assert np.all(regressor.kinds[::10][:3] == KIND_MASS)


def test_body_wrench_map_is_newton_euler() -> None:
    """(n, f) = Φ θ_B against Newton–Euler about the centre of mass, for one random body."""
    rng = np.random.default_rng(17)
    m, c = 2.5, rng.normal(size=3)
    central = np.diag([0.3, 0.4, 0.5])
    I_o = central + m * (c @ c * np.eye(3) - np.outer(c, c))
    omega, alpha, a = rng.normal(size=(3, 3))
    theta = np.concatenate([[m], m * c, _six(I_o)])
    a_com = a + np.cross(alpha, c) + np.cross(omega, np.cross(omega, c))
    force = m * a_com
    moment = central @ alpha + np.cross(omega, central @ omega) + np.cross(c, force)
    phi = body_wrench_map(omega[None], alpha[None], a[None])[0]
    np.testing.assert_allclose(phi @ theta, np.concatenate([moment, force]), rtol=1e-12)


def test_rejects_an_unfinalized_plant() -> None:
    from pydrake.multibody.plant import MultibodyPlant

    with pytest.raises(ValueError, match="finalized"):
        ArmRegressor(MultibodyPlant(0.0))
