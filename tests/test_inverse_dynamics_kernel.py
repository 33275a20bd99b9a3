"""The compiled inverse dynamics (core/inverse_dynamics_kernel.py) against Drake's
``CalcInverseDynamics`` on the models the controllers use, and on a tree with every joint kind,
offset and rotated joint frames, joint damping, rotor inertia and scaled masses."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytest.importorskip("pydrake")
pytest.importorskip("numba")

from pydrake.math import RigidTransform, RollPitchYaw  # noqa: E402
from pydrake.multibody.plant import MultibodyPlant  # noqa: E402
from pydrake.multibody.tree import (  # noqa: E402
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
    WeldJoint,
)

from sot2_drake.core.inverse_dynamics_kernel import tree_inverse_dynamics  # noqa: E402
from sot2_drake.experiments.bench.common import bench_model  # noqa: E402
from sot2_drake.systems.model_tree import tree_arrays, unsupported  # noqa: E402
from sot2_drake.systems.smc import ArmModel  # noqa: E402

TOLERANCE = 1.0
"""_worst_relative_gap is a fraction of the round-off bound (tests/roundoff.py): at most 1."""


def _worst_relative_gap(model: ArmModel, seed: int, samples: int = 40) -> float:
    """The largest |compiled − Drake| over random states, as a fraction of the round-off
    bound n·eps·scale: n = 32 rounded operations per body of the chain (its spatial velocity,
    acceleration and force, each a few 3-term sums of products, and the joint's projection,
    outward and back), the scale the magnitude of the terms summed into τ: |M|·|a|, the
    velocity products max|M|·‖v‖², |g| and the friction (not |τ|, which they may cancel)."""
    rng = np.random.default_rng(seed)
    n, worst = model.num_joints, 0.0
    for _ in range(samples):
        q, v, a = rng.normal(0.0, 2.0, (3, n))
        v[rng.random(n) < 0.2] = 0.0  # sgn(0) = 0 on some joints
        worst = max(worst, _relative_gap(model, q, v, a))
    return worst


def _relative_gap(model: ArmModel, q, v, a) -> float:
    """One state's |compiled − Drake| as a fraction of the bound (see _worst_relative_gap)."""
    from roundoff import EPS

    plant, context = model.plant, model.context.Clone()
    plant.SetPositions(context, q)
    inertia = np.abs(plant.CalcMassMatrix(context))
    damping = model.tree.damping if model.tree is not None else 0.0
    scale = (inertia @ np.abs(a) + inertia.max() * np.sum(v**2)
             + np.abs(plant.CalcGravityGeneralizedForces(context))
             + model.coulomb_friction + (model.viscous_friction + damping) * np.abs(v))
    gap = np.abs(model.inverse_dynamics(q, v, a) - model.drake_inverse_dynamics(q, v, a))
    return float(np.max(gap / (32 * plant.num_bodies() * EPS * scale)))


@pytest.mark.parametrize("arm", ["paper_3dof", "chain_7dof"])
def test_compiled_inverse_dynamics_equals_drake_on_the_bench_arms(arm):
    model = bench_model(arm).arm_model()
    assert model.tree is not None
    assert _worst_relative_gap(model, seed=1) < TOLERANCE


def _rigid_body(plant: MultibodyPlant, name: str, mass: float, com, moments):
    unit = UnitInertia(*(np.asarray(moments) / mass))
    inertia = SpatialInertia(mass, np.asarray(com, dtype=float), unit.ShiftFromCenterOfMass(
        -np.asarray(com, dtype=float)))
    return plant.AddRigidBody(name, inertia)


def _every_joint_kind_plant() -> MultibodyPlant:
    """World —weld (offset, rotated)→ base —revolute (tilted axis)→ a —prismatic→ b
    —revolute→ c, plus d on base by a second revolute (a branch): offset and rotated joint
    frames on both sides, damping, rotor inertia."""
    plant = MultibodyPlant(0.0)
    base = _rigid_body(plant, "base", 2.0, [0.01, 0.0, 0.05], [0.02, 0.03, 0.04])
    a = _rigid_body(plant, "a", 1.5, [0.1, 0.02, -0.03], [0.01, 0.02, 0.015])
    b = _rigid_body(plant, "b", 0.8, [0.0, 0.15, 0.0], [0.004, 0.002, 0.005])
    c = _rigid_body(plant, "c", 0.5, [0.2, 0.0, 0.01], [0.001, 0.003, 0.003])
    d = _rigid_body(plant, "d", 0.7, [0.0, -0.1, 0.2], [0.002, 0.002, 0.001])
    pose = RigidTransform(RollPitchYaw(0.3, -0.2, 0.7), [0.1, -0.2, 0.4])
    plant.AddJoint(WeldJoint("weld", plant.world_frame(), base.body_frame(), pose))
    joints = [
        RevoluteJoint("j1", plant.AddFrame(_offset("F1", base, RollPitchYaw(0.1, 0.2, 0.3),
                                                    [0.0, 0.0, 0.2])),
                      plant.AddFrame(_offset("M1", a, RollPitchYaw(-0.4, 0.0, 0.1),
                                             [-0.05, 0.01, 0.0])),
                      np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 0.2),
        PrismaticJoint("j2", plant.AddFrame(_offset("F2", a, RollPitchYaw(0.0, 0.5, 0.0),
                                                    [0.3, 0.0, 0.0])),
                       b.body_frame(), [0.0, 1.0, 0.0], damping=1.3),
        RevoluteJoint("j3", b.body_frame(), plant.AddFrame(
            _offset("M3", c, RollPitchYaw(0.2, 0.2, -0.6), [0.0, 0.1, 0.05])), [1.0, 0.0, 0.0],
            0.0),
        RevoluteJoint("j4", base.body_frame(), d.body_frame(), [0.0, 0.0, 1.0], 0.4),
    ]
    for joint in joints:
        joint = plant.AddJoint(joint)
        actuator = plant.AddJointActuator(f"motor_{joint.name()}", joint)
        actuator.set_default_rotor_inertia(0.01 * (1 + int(joint.index())))
        actuator.set_default_gear_ratio(3.0)
    plant.mutable_gravity_field().set_gravity_vector([0.5, -0.3, -9.7])
    plant.Finalize()
    return plant


def _offset(name, body, rpy, position):
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, body.body_frame(), RigidTransform(rpy, position))


@pytest.mark.parametrize("smoothing", [0.0, 0.05])
def test_compiled_inverse_dynamics_equals_drake_on_every_joint_kind(smoothing):
    plant = _every_joint_kind_plant()
    assert unsupported(plant) is None
    context = plant.CreateDefaultContext()
    plant.get_joint(plant.GetJointByName("j4").index()).SetDampingVector(context, [2.5])
    model = ArmModel(plant, coulomb_friction=[1.0, 2.0, 0.5, 0.3], mass_scale=1.3,
                     viscous_friction=[0.1, 0.0, 0.2, 0.0], friction_smoothing=smoothing,
                     context=context)
    tree = model.tree
    assert tree is not None
    assert tree.damping.tolist() == [0.2, 1.3, 0.0, 2.5]  # j4's damping from the context
    assert np.all(tree.reflected > 0.0)
    assert _worst_relative_gap(model, seed=2) < TOLERANCE


def test_a_plant_the_kernel_cannot_read_keeps_drakes_inverse_dynamics():
    plant = MultibodyPlant(0.0)
    _rigid_body(plant, "free", 1.0, [0.0, 0.0, 0.0], [0.1, 0.1, 0.1])
    plant.Finalize()  # a free body: a quaternion floating joint
    assert "quaternion_floating" in unsupported(plant)
    model = ArmModel(plant)
    assert model.tree is None
    q = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    v, a = np.zeros(6), np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(model.inverse_dynamics(q, v, a), [0, 0, 0, 0, 0, 1.0 + 9.81])
    with pytest.raises(ValueError, match="quaternion_floating"):
        tree_arrays(plant, model.context, [0.0] * 6, [0.0] * 6, 0.0)


@pytest.mark.skipif(importlib.util.find_spec("cmeel") is None,
                    reason="example-robot-data is not installed")
@pytest.mark.parametrize("name", ["ur5", "panda", "xarm7", "kinova", "z1"])
def test_compiled_inverse_dynamics_equals_drake_on_the_real_arms(name):
    from sot2_drake.systems import robots
    from sot2_drake.systems.controller_model import ControllerModel

    model = ControllerModel(robots.Robot(name), coulomb_friction=(0.5,),
                            mass_scale=0.8).arm_model()
    assert model.tree is not None
    assert _worst_relative_gap(model, seed=3, samples=20) < TOLERANCE


def test_tree_inverse_dynamics_of_one_pendulum_is_the_closed_form():
    """m l² q̈ + m g l sin q + ρ q̈ for a point mass at l from a revolute axis ⟂ gravity."""
    plant = MultibodyPlant(0.0)
    mass, length = 2.0, 0.7
    body = plant.AddRigidBody("bob", SpatialInertia(mass, [0.0, 0.0, -length],
                                                    UnitInertia(length**2, length**2, 0.0)))
    plant.AddJoint(RevoluteJoint("pin", plant.world_frame(), body.body_frame(), [0.0, 1.0, 0.0],
                                 0.0))
    plant.Finalize()
    tree = tree_arrays(plant, plant.CreateDefaultContext(), [0.0], [0.0], 0.0)
    for q, v, a in [(0.3, 1.0, -2.0), (-1.2, 0.0, 0.5), (2.5, -3.0, 0.0)]:
        tau = tree_inverse_dynamics(tree, np.array([q]), np.array([v]), np.array([a]))
        expected = mass * length**2 * a + mass * 9.81 * length * np.sin(q)
        from roundoff import EPS  # two bodies' chain on terms up to m l² |a| + m g l

        bound = 64 * EPS * (mass * length**2 * abs(a) + mass * 9.81 * length)
        assert tau[0] == pytest.approx(expected, rel=0, abs=bound)


def test_refresh_tree_follows_a_changed_context():
    """The compiled tree holds the context's parameters as read; after scaling the masses in
    the context the compiled path is stale until ``refresh_tree``, then equal to Drake again."""
    from sot2_drake.systems.smc import scale_body_inertias

    model = bench_model("paper_3dof").arm_model()
    q, v, a = np.array([0.3, -0.4, 0.5]), np.array([0.2, 0.1, -0.3]), np.array([1.0, 2.0, 3.0])
    scale_body_inertias(model.plant, model.context, 1.5)
    assert not np.allclose(model.inverse_dynamics(q, v, a),
                           model.drake_inverse_dynamics(q, v, a), rtol=1e-6)
    model.refresh_tree()
    assert _relative_gap(model, q, v, a) < TOLERANCE
