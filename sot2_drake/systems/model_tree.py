"""A MultibodyPlant's kinematic tree as the arrays of the compiled inverse dynamics.

:func:`tree_arrays` reads, from a finalized plant and one of its contexts (the controller's
model: its parameters, e.g. scaled masses, are the context's), what
:mod:`sot2_drake.core.inverse_dynamics_kernel` needs; :func:`unsupported` says why a plant
cannot be read that way (then the caller keeps Drake's ``CalcInverseDynamics``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JointIndex, ModelInstanceIndex
from pydrake.systems.framework import Context

from sot2_drake.core.inverse_dynamics_kernel import PRISMATIC, REVOLUTE, WELD, TreeArrays

__all__ = ["tree_arrays", "unsupported"]

_KINDS = {"weld": WELD, "revolute": REVOLUTE, "prismatic": PRISMATIC}


def _joints(plant: MultibodyPlant) -> list:
    return [plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())]


def unsupported(plant: MultibodyPlant) -> str | None:
    """Why :func:`tree_arrays` cannot read ``plant`` (None when it can): a joint other than
    weld, revolute or prismatic, a body without exactly one inboard joint, a force element
    besides gravity, or gravity disabled on a model instance."""
    if plant.num_force_elements() != 1:
        return f"{plant.num_force_elements() - 1} force elements besides gravity"
    inboard = {}
    for joint in _joints(plant):
        if joint.type_name() not in _KINDS:
            return f"joint {joint.name()!r} is a {joint.type_name()} joint"
        child = int(joint.child_body().index())
        if child in inboard:
            return f"body {joint.child_body().name()!r} has two inboard joints"
        inboard[child] = joint
    if len(inboard) != plant.num_bodies() - 1:
        return "a body is not attached to the tree by a joint"
    for index in range(plant.num_model_instances()):
        if not plant.gravity_field().is_enabled(ModelInstanceIndex(index)):
            return "gravity is disabled on a model instance"
    return None


def tree_arrays(plant: MultibodyPlant, context: Context, coulomb: Sequence[float],
                viscous: Sequence[float], smoothing: float) -> TreeArrays:
    """The :class:`~sot2_drake.core.inverse_dynamics_kernel.TreeArrays` of ``plant`` in
    ``context`` with the friction F(q̇) = λ sgn(q̇) (tanh(q̇/ε) when ``smoothing`` ε > 0) + b q̇.
    Raises ``ValueError`` with :func:`unsupported`'s reason."""
    reason = unsupported(plant)
    if reason is not None:
        raise ValueError(f"the compiled inverse dynamics cannot model this plant: {reason}")
    inboard = {int(j.child_body().index()): j for j in _joints(plant)}
    order: list[int] = []
    placed = {0}
    while len(order) < len(inboard):  # parents before children
        for child, joint in inboard.items():
            if child not in placed and int(joint.parent_body().index()) in placed:
                order.append(child)
                placed.add(child)
    row = {body: i for i, body in enumerate(order)}
    count, n = len(order), plant.num_velocities()
    tree = {name: np.zeros(shape) for name, shape in (
        ("axis", (count, 3)), ("R_PF", (count, 3, 3)), ("p_PF", (count, 3)),
        ("R_MB", (count, 3, 3)), ("p_MB", (count, 3)), ("mass", (count,)),
        ("com", (count, 3)), ("inertia", (count, 3, 3)))}
    parent = np.full(count, -1, dtype=np.int64)
    kind = np.zeros(count, dtype=np.int64)
    velocity = np.full(count, -1, dtype=np.int64)
    damping = np.zeros(n)
    for i, body_index in enumerate(order):
        joint = inboard[body_index]
        parent[i] = row.get(int(joint.parent_body().index()), -1)
        kind[i] = _KINDS[joint.type_name()]
        X_PF = joint.frame_on_parent().CalcPoseInBodyFrame(context)
        if kind[i] == WELD:
            X_PF = X_PF.multiply(joint.X_FM())
        elif kind[i] == REVOLUTE:
            tree["axis"][i] = joint.revolute_axis()
        else:
            tree["axis"][i] = joint.translation_axis()
        if kind[i] != WELD:
            velocity[i] = joint.velocity_start()
            damping[velocity[i]] = joint.GetDampingVector(context)[0]
        X_MB = joint.frame_on_child().CalcPoseInBodyFrame(context).inverse()
        tree["R_PF"][i], tree["p_PF"][i] = X_PF.rotation().matrix(), X_PF.translation()
        tree["R_MB"][i], tree["p_MB"][i] = X_MB.rotation().matrix(), X_MB.translation()
        M = plant.get_body(BodyIndex(body_index)).CalcSpatialInertiaInBodyFrame(context)
        tree["mass"][i], tree["com"][i] = M.get_mass(), M.get_com()
        tree["inertia"][i] = M.CalcRotationalInertia().CopyToFullMatrix3()
    reflected = np.zeros(n)
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        joint = actuator.joint()
        if joint.num_velocities() == 1:
            reflected[joint.velocity_start()] = actuator.calc_reflected_inertia(context)
    return TreeArrays(parent, kind, velocity, tree["axis"], tree["R_PF"], tree["p_PF"],
                      tree["R_MB"], tree["p_MB"], tree["mass"], tree["com"], tree["inertia"],
                      np.asarray(plant.gravity_field().gravity_vector(), dtype=float), damping,
                      reflected, np.asarray(coulomb, dtype=float),
                      np.asarray(viscous, dtype=float), float(smoothing))
