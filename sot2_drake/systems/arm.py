"""The arms, as Drake MultibodyPlants (their friction systems are in :mod:`.friction`).

Three kinds of arm share one recipe interface (:class:`ArmRecipe`): the paper's 3-DOF arm of
Table 1 (:class:`PaperArm`), a generated n-link serial revolute chain (:class:`SerialChain`) and
any fully actuated serial arm read from a URDF or SDFormat file (:class:`ArmFile`). A recipe
populates a plant; the simulated plant and each controller's private model plant are made from
the same recipe, so a controller never reaches into the simulated plant's context.

Geometry of a generated serial arm: link ``i``'s frame sits on joint ``i``; the link extends
along its own +x axis by ``length`` to the next joint, its mass is a point at ``centroid`` along
that axis, and ``rotor_inertia`` is the inertia of the joint's rotor (gear ratio 1), which adds
to the diagonal of the mass matrix only. The world's +z points up and gravity pulls along -z.

For the paper's arm (docs/equations.md, 'The arm'): joint 1 turns about the vertical (+z);
joints 2 and 3 turn about -y, so that q2 and q3 are elevation angles measured from the
horizontal and positive angles raise the links, exactly the convention of the dynamics
(16)-(19). The kinematics (1)-(3) of the paper
measure q2 from the vertical: see :func:`sot2_drake.core.paper_model.dynamics_to_paper_angles`.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ElementTree
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Cylinder, SceneGraph, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JointIndex,
    ModelInstanceIndex,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
)
from pydrake.systems.framework import DiagramBuilder

from sot2_drake.core.paper_model import PaperArmParameters

AXES: dict[str, tuple[float, float, float]] = {
    "x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}


STANDARD_GRAVITY = 9.81


def set_gravity(plant: MultibodyPlant, gravity: float) -> None:
    """Gravity of ``gravity`` m/s² along the world's -z."""
    if not (math.isfinite(gravity) and gravity >= 0.0):
        raise ArmError(f"gravity must be finite and >= 0, got {gravity}")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, -gravity])


class ArmError(ValueError):
    """An arm description that cannot be built (bad parameters, not a serial actuated arm)."""


@dataclass(frozen=True)
class SerialLink:
    """One link of a generated serial arm and the revolute joint that drives it.

    Attributes:
        mass: point mass of the link, kg, at ``centroid`` along the link's x axis.
        length: distance from this joint to the next along the link's x axis, m.
        centroid: distance from this joint to the link's mass, m.
        rotor_inertia: inertia of the joint's rotor, kg·m² (the I_i of Table 1).
        axis: the joint's axis in the parent link's frame, a key of :data:`AXES`.
        coulomb_friction: λ_i of (18), N·m.
        effort_limit: the actuator's effort limit, N·m.
    """

    mass: float
    length: float
    centroid: float
    rotor_inertia: float
    axis: str
    coulomb_friction: float
    effort_limit: float

    def __post_init__(self) -> None:
        for name in ("mass", "length", "centroid", "rotor_inertia", "coulomb_friction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ArmError(f"link {name} must be finite and >= 0, got {value}")
        if not (self.effort_limit > 0.0):
            raise ArmError(f"link effort_limit must be > 0, got {self.effort_limit}")
        if self.axis not in AXES:
            raise ArmError(f"link axis must be one of {sorted(AXES)}, got {self.axis!r}")


def populate_serial_arm(
    plant: MultibodyPlant, links: Sequence[SerialLink], model_name: str = "arm"
) -> ModelInstanceIndex:
    """Adds a serial revolute arm to ``plant`` (not finalized), with visuals when it can.

    Visual geometry (a cylinder per link, a sphere per point mass) is registered only when the
    plant is registered as a SceneGraph source, so a standalone plant stays geometry-free.
    """
    instance = plant.AddModelInstance(model_name)
    with_geometry = plant.geometry_source_is_registered()
    parent_frame = plant.world_frame()
    parent_length = 0.0
    for i, link in enumerate(links, start=1):
        if link.mass > 0.0:
            inertia = SpatialInertia.MakeFromCentralInertia(
                link.mass, [link.centroid, 0.0, 0.0], RotationalInertia(0.0, 0.0, 0.0)
            )
        else:  # A massless link (only its rotor moves); MakeFromCentralInertia needs mass > 0.
            inertia = SpatialInertia.Zero()
        body = plant.AddRigidBody(f"link{i}", instance, inertia)
        X_PJ = RigidTransform([parent_length, 0.0, 0.0])
        joint_frame = parent_frame
        if parent_length != 0.0:
            joint_frame = plant.AddFrame(FixedOffsetFrame(f"joint{i}_parent", parent_frame, X_PJ))
        joint = plant.AddJoint(
            RevoluteJoint(f"joint{i}", joint_frame, body.body_frame(), np.array(AXES[link.axis]))
        )
        actuator = plant.AddJointActuator(f"motor{i}", joint, effort_limit=link.effort_limit)
        actuator.set_default_rotor_inertia(link.rotor_inertia)
        if with_geometry:
            _register_link_visuals(plant, body, link, i)
        parent_frame = body.body_frame()
        parent_length = link.length
    return instance


def _register_link_visuals(plant: MultibodyPlant, body, link: SerialLink, index: int) -> None:
    color = np.array([0.2 + 0.15 * (index % 4), 0.45, 0.85 - 0.15 * (index % 4), 1.0])
    hub = Cylinder(0.06, 0.12)
    hub_pose = RigidTransform(RotationMatrix.MakeFromOneVector(np.array(AXES[link.axis]), 2))
    plant.RegisterVisualGeometry(body, hub_pose, hub, f"link{index}_hub", color)
    if link.length > 0.0:
        rod = Cylinder(0.03, link.length)
        rod_pose = RigidTransform(
            RotationMatrix.MakeYRotation(math.pi / 2), [link.length / 2, 0.0, 0.0]
        )
        plant.RegisterVisualGeometry(body, rod_pose, rod, f"link{index}_rod", color)
    if link.mass > 0.0:
        radius = 0.03 + 0.01 * link.mass ** (1.0 / 3.0)
        plant.RegisterVisualGeometry(
            body,
            RigidTransform([link.centroid, 0.0, 0.0]),
            Sphere(radius),
            f"link{index}_mass",
            np.array([0.9, 0.5, 0.1, 1.0]),
        )


def paper_arm_links(params: PaperArmParameters | None = None) -> list[SerialLink]:
    """The paper's 3-DOF arm (Table 1; docs/equations.md, 'The arm') as serial links."""
    p = params or PaperArmParameters()
    axes = ("z", "-y", "-y")
    return [
        SerialLink(
            mass=p.link_masses[i],
            length=p.link_lengths[i],
            centroid=p.centroid_distances[i],
            rotor_inertia=p.rotor_inertias[i],
            axis=axes[i],
            coulomb_friction=p.coulomb_friction[i],
            effort_limit=p.effort_limits[i],
        )
        for i in range(3)
    ]


def _per_link(name: str, values: Sequence | float | str, n: int) -> list:
    if isinstance(values, str | float | int):
        return [values] * n
    values = list(values)
    if len(values) == 1:
        return values * n
    if len(values) != n:
        raise ArmError(f"{name} has {len(values)} entries; expected 1 or {n} (one per link)")
    return values


def serial_chain_links(
    n: int,
    *,
    mass: Sequence[float] | float = 5.0,
    length: Sequence[float] | float = 0.4,
    centroid: Sequence[float] | float = 0.2,
    rotor_inertia: Sequence[float] | float = 0.5,
    axes: Sequence[str] | None = None,
    coulomb_friction: Sequence[float] | float = 1.0,
    effort_limit: Sequence[float] | float = 1000.0,
) -> list[SerialLink]:
    """An ``n``-link serial revolute chain; each argument is one value or one per link.

    By default the joint axes alternate between the vertical (z) and the horizontal (-y), so the
    chain moves in 3-D and gravity loads every other joint.
    """
    if not (isinstance(n, int) and n >= 1):
        raise ArmError(f"n (number of links) must be an integer >= 1, got {n!r}")
    if axes is None or len(axes) == 0:
        axes = ["z" if i % 2 == 0 else "-y" for i in range(n)]
    columns = {
        "mass": _per_link("mass", mass, n),
        "length": _per_link("length", length, n),
        "centroid": _per_link("centroid", centroid, n),
        "rotor_inertia": _per_link("rotor_inertia", rotor_inertia, n),
        "axis": _per_link("axes", axes, n),
        "coulomb_friction": _per_link("coulomb_friction", coulomb_friction, n),
        "effort_limit": _per_link("effort_limit", effort_limit, n),
    }
    return [SerialLink(**{k: v[i] for k, v in columns.items()}) for i in range(n)]


def serial_arm_urdf(links: Sequence[SerialLink], robot_name: str = "serial_arm") -> str:
    """The same serial arm as a URDF document (rotor inertias as ``drake:rotor_inertia``)."""
    lines = [
        '<?xml version="1.0"?>',
        f'<robot name="{robot_name}" xmlns:drake="http://drake.mit.edu">',
        '  <link name="base"/>',
        '  <joint name="base_weld" type="fixed"><parent link="world"/><child link="base"/>'
        "</joint>",
    ]
    parent, parent_length = "base", 0.0
    for i, link in enumerate(links, start=1):
        ax = " ".join(f"{c:g}" for c in AXES[link.axis])
        lines += [
            f'  <link name="link{i}">',
            f'    <inertial><origin xyz="{link.centroid:.17g} 0 0"/>'
            f'<mass value="{link.mass:.17g}"/>'
            '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
            "  </link>",
            f'  <joint name="joint{i}" type="continuous">',
            f'    <parent link="{parent}"/><child link="link{i}"/>',
            f'    <origin xyz="{parent_length:.17g} 0 0"/><axis xyz="{ax}"/>',
            f'    <limit effort="{link.effort_limit:.17g}"/>',
            "  </joint>",
            f'  <transmission name="transmission{i}">',
            "    <type>transmission_interface/SimpleTransmission</type>",
            f'    <joint name="joint{i}"><hardwareInterface>EffortJointInterface'
            "</hardwareInterface></joint>",
            f'    <actuator name="motor{i}">'
            f'<drake:rotor_inertia value="{link.rotor_inertia:.17g}"/></actuator>',
            "  </transmission>",
        ]
        parent, parent_length = f"link{i}", link.length
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def validate_serial_arm(plant: MultibodyPlant, source: str = "arm") -> None:
    """Raises :class:`ArmError` unless ``plant`` is a fully actuated serial chain of 1-DOF joints.

    Fully actuated means one actuator per degree of freedom, each on its own joint; serial means
    every body has at most one child and no floating base.
    """
    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    if nv == 0:
        raise ArmError(f"{source}: the model has no moving joint")
    if nq != nv:
        raise ArmError(
            f"{source}: {nq} positions but {nv} velocities (a floating base or ball joint); "
            "expected a serial arm of 1-DOF joints"
        )
    if nu != nv:
        raise ArmError(
            f"{source}: {nu} actuators for {nv} degrees of freedom; expected a fully actuated arm "
            "(a URDF joint is actuated through a <transmission>; in URDF and SDFormat a joint "
            "whose effort limit is 0 gets no actuator)"
        )
    children: dict[int, int] = {}
    for index in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(index))
        if joint.num_velocities() == 0:
            continue
        if joint.num_velocities() != 1:
            raise ArmError(
                f"{source}: joint {joint.name()!r} has {joint.num_velocities()} DOF; "
                "expected 1-DOF revolute or prismatic joints"
            )
        parent = int(joint.parent_body().index())
        children[parent] = children.get(parent, 0) + 1
        if children[parent] > 1:
            raise ArmError(
                f"{source}: body {joint.parent_body().name()!r} has more than one moving child; "
                "expected a serial chain"
            )
    B = plant.MakeActuationMatrix()
    if not np.allclose(np.abs(B).sum(axis=0), 1.0) or not np.allclose(np.abs(B).sum(axis=1), 1.0):
        raise ArmError(f"{source}: each joint must have exactly one actuator of its own")


@dataclass(frozen=True)
class PaperArm:
    """Recipe for the paper's arm (Table 1)."""

    params: PaperArmParameters = dataclasses.field(default_factory=PaperArmParameters)

    def populate(self, plant: MultibodyPlant) -> None:
        populate_serial_arm(plant, paper_arm_links(self.params), "paper_arm")
        set_gravity(plant, self.params.gravity)

    def coulomb_friction(self) -> np.ndarray:
        return np.array(self.params.coulomb_friction, dtype=float)

    def describe(self) -> str:
        return "paper arm (Table 1, 3 DOF)"


@dataclass(frozen=True)
class SerialChain:
    """Recipe for a generated serial revolute chain."""

    links: tuple[SerialLink, ...]
    gravity: float = STANDARD_GRAVITY

    def populate(self, plant: MultibodyPlant) -> None:
        populate_serial_arm(plant, self.links, "serial_chain")
        set_gravity(plant, self.gravity)

    def coulomb_friction(self) -> np.ndarray:
        return np.array([link.coulomb_friction for link in self.links], dtype=float)

    def describe(self) -> str:
        return f"serial chain ({len(self.links)} DOF)"


@dataclass(frozen=True)
class ArmFile:
    """Recipe for a fully actuated serial arm in a URDF or SDFormat file.

    The file carries no Coulomb friction that Drake reads, so ``coulomb_friction`` gives it (one
    value for every joint, or one per joint; empty means none).
    """

    path: str
    friction: tuple[float, ...] = ()
    gravity: float = STANDARD_GRAVITY

    def populate(self, plant: MultibodyPlant) -> None:
        path = Path(self.path)
        if not path.is_file():
            raise ArmError(f"{self.path}: arm file not found")
        if path.suffix.lower() not in (".urdf", ".sdf", ".xml"):
            raise ArmError(f"{self.path}: expected a .urdf or .sdf file")
        floating = _floating_joints(path)
        if floating:  # Drake drops a floating joint and leaves a free body, which we would weld.
            raise ArmError(
                f"{self.path}: joint {floating[0]!r} is a floating joint (a floating base); "
                "expected an arm fixed to the world"
            )
        try:
            instances = Parser(plant).AddModels(str(path))
        except Exception as error:  # Drake's parser reports with its own exception types.
            first_line = str(error).strip().splitlines()[0] if str(error).strip() else "error"
            raise ArmError(f"{self.path}: cannot parse the arm: {first_line}") from None
        if instances:
            _weld_root_to_world(plant, instances[0])
        set_gravity(plant, self.gravity)

    def coulomb_friction(self) -> np.ndarray:
        return np.array(self.friction, dtype=float)

    def describe(self) -> str:
        return f"arm file {self.path}"


def _floating_joints(path: Path) -> list[str]:
    """Names of the joints the file declares ``type="floating"`` (a URDF floating base)."""
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError:
        return []  # Drake's parser reports the syntax error.
    return [j.get("name", "?") for j in root.iter("joint") if j.get("type") == "floating"]


def _weld_root_to_world(plant: MultibodyPlant, instance: ModelInstanceIndex) -> None:
    """Welds a model's root body to the world if nothing attaches it yet (no floating base)."""
    bodies = plant.GetBodyIndices(instance)
    if not bodies:
        return
    jointed_children = set()
    for index in plant.GetJointIndices(instance):
        jointed_children.add(int(plant.get_joint(index).child_body().index()))
    for body_index in bodies:
        if int(body_index) not in jointed_children:
            plant.WeldFrames(plant.world_frame(), plant.get_body(body_index).body_frame())
            return


ArmRecipe = PaperArm | SerialChain | ArmFile


def make_arm_plant(recipe: ArmRecipe, time_step: float = 0.0) -> MultibodyPlant:
    """A finalized, validated standalone plant (no SceneGraph) of ``recipe``."""
    _check_time_step(time_step)
    plant = MultibodyPlant(time_step)
    recipe.populate(plant)
    plant.Finalize()
    validate_serial_arm(plant, recipe.describe())
    _check_friction_size(recipe, plant)
    return plant


def add_arm(
    builder: DiagramBuilder, recipe: ArmRecipe, time_step: float = 0.0
) -> tuple[MultibodyPlant, SceneGraph]:
    """Adds ``recipe``'s arm, with a SceneGraph and visual geometry, to ``builder``; finalized."""
    _check_time_step(time_step)
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    plant.set_name("plant")
    recipe.populate(plant)
    plant.Finalize()
    validate_serial_arm(plant, recipe.describe())
    _check_friction_size(recipe, plant)
    return plant, scene_graph


def paper_arm_plant(
    time_step: float = 0.0, params: PaperArmParameters | None = None
) -> MultibodyPlant:
    """The paper's arm (Table 1; docs/equations.md, 'The arm') as a finalized standalone
    MultibodyPlant.

    Its state is [q1, q2, q3, q̇1, q̇2, q̇3] in the dynamics convention of (16)-(19).
    """
    return make_arm_plant(PaperArm(params or PaperArmParameters()), time_step)


def serial_chain_plant(n: int, time_step: float = 0.0, **link_parameters) -> MultibodyPlant:
    """A finalized standalone plant of an ``n``-link chain (see :func:`serial_chain_links`)."""
    return make_arm_plant(SerialChain(tuple(serial_chain_links(n, **link_parameters))), time_step)


def load_arm_plant(path: str | Path, time_step: float = 0.0) -> MultibodyPlant:
    """A finalized standalone plant of the fully actuated serial arm in a URDF/SDFormat file."""
    return make_arm_plant(ArmFile(str(path)), time_step)


def coulomb_friction_vector(recipe: ArmRecipe, num_joints: int) -> np.ndarray:
    """λ per joint of ``recipe``, broadcast from one value, or zeros when none is given."""
    friction = recipe.coulomb_friction()
    if friction.size == 0:
        return np.zeros(num_joints)
    if friction.size == 1:
        return np.full(num_joints, float(friction[0]))
    return friction


def _check_friction_size(recipe: ArmRecipe, plant: MultibodyPlant) -> None:
    size = recipe.coulomb_friction().size
    if size not in (0, 1, plant.num_velocities()):
        raise ArmError(
            f"{recipe.describe()}: coulomb_friction has {size} entries; expected 1 or "
            f"{plant.num_velocities()} (one per joint)"
        )


def _check_time_step(time_step: float) -> None:
    if not (math.isfinite(time_step) and time_step >= 0.0):
        raise ArmError(f"plant time_step must be finite and >= 0, got {time_step}")


def joint_effort_limits(plant: MultibodyPlant) -> np.ndarray:
    """Each joint's effort limit (N·m, joint/velocity order; inf where unlimited)."""
    limits = np.asarray(plant.GetEffortUpperLimits(), dtype=float)
    return np.abs(plant.MakeActuationMatrix()) @ limits
