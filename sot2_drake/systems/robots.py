"""Real arms from the ``example-robot-data`` package (the optional extra ``robots``).

``example-robot-data`` (PyPI, installed with ``pip install 'sot2-drake[robots]'``) ships the
URDFs and meshes of real robots under ``cmeel.prefix/share/example-robot-data/robots``; its
URDFs name their meshes ``package://example-robot-data/...``. :class:`Robot` is the arm recipe
(the interface of :class:`~sot2_drake.systems.arm.ArmRecipe`) of one of :data:`ROBOTS`: the
simulated plant and each controller's model plant are made from it, as from any recipe.

What the loader does to a URDF before Drake's ``Parser`` reads it (a rewritten copy of the
XML, parsed with the package map; the files are never changed):

- **Base.** An arm whose URDF has no ``world`` link (panda, kinova) would get a floating base
  from Drake: a fixed joint from ``world`` to its root link is added, so every arm is welded to
  the world at its root link's origin.
- **Gripper and fingers.** The joints of :attr:`RobotSpec.locked` (panda's two finger slides,
  z1's gripper) become ``fixed`` joints at their zero position (inside their limits: fingers
  closed, z1's jaw shut), and their transmissions are dropped; the finger bodies stay, welded,
  so their mass is carried by the last link. Kinova's fingers are already ``fixed`` in its
  URDF (Drake skips their transmissions).
- **Actuators.** A moving joint with no ``<transmission>`` (every joint of panda) gets one
  (``SimpleTransmission`` to an actuator ``<joint>_motor``), so every arm is fully actuated.
- **Limits.** The effort limit of each actuator is the joint's ``<limit effort>`` (Drake reads
  it; a continuous plant clamps the actuation input at it, so commanded torques saturate
  there). Position and velocity limits are Drake's joint limits, read from the same ``<limit>``:
  they are reported (:class:`RobotInfo`) and the scenarios' references keep inside them, but a
  continuous plant does not enforce them.
- **Rotor inertia.** ``drake:rotor_inertia`` would be read if a URDF had it; none of these five
  does, so every rotor inertia is 0 (missing, not guessed). ``<mechanicalReduction>`` (xarm7:
  100, kinova: 160) is dropped: Drake ignores it anyway (gear ratio 1) and, with no rotor
  inertia, a gear ratio changes nothing (the reflected inertia is ρ² I_m = 0); the effort
  limits are joint-side torques.
- **Friction and damping.** ``<dynamics friction>`` (xarm7 and z1: 1-2 N·m) becomes the arm's
  Coulomb friction λ (the plant's ``coulomb_friction`` system, and what the controllers' model
  assumes, as for every recipe), unless ``friction`` overrides it. ``<dynamics damping>`` is
  removed from the plant (Drake's joint damping is seen by none of the controllers' models,
  which take viscous friction from ``controller_model.viscous_friction``): it is reported in
  :attr:`RobotInfo.damping`, for a scenario to put in ``plant_uncertainty.viscous_friction``.
  Panda's ``<safety_controller>`` and its ``mu_*`` / ``K`` / ``D`` attributes are dropped.
- **Collision geometry** is dropped (the arms do not touch anything; Drake filters contact
  between adjacent links only, and the .stl collision meshes would be convex hulls): the plant
  has visual geometry only, the URDF's .dae/.stl meshes.

The joints are the arm's moving joints in Drake's velocity order, which for a serial chain is
the order from the base to the tip (:attr:`RobotInfo.joint_names`).
"""

from __future__ import annotations

import functools
import importlib.metadata
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from sot2_drake.core.checks import per_joint
from sot2_drake.systems.arm import STANDARD_GRAVITY, ArmError, make_arm_plant, set_gravity

PACKAGE = "example-robot-data"
"""The PyPI distribution, and the ``package://`` name its URDFs use."""
INSTALL_HINT = "pip install 'sot2-drake[robots]'"
SHARE = "cmeel.prefix/share/example-robot-data"
"""Where the distribution puts its data, relative to its install location."""
MOVING = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class RobotSpec:
    """One arm of :data:`ROBOTS`: its URDF (relative to the package's share folder) and the
    joints the loader locks (gripper, fingers)."""

    urdf: str
    description: str
    locked: tuple[str, ...] = ()


ROBOTS: dict[str, RobotSpec] = {
    "ur5": RobotSpec("robots/ur_description/urdf/ur5_robot.urdf", "Universal Robots UR5"),
    "panda": RobotSpec(
        "robots/panda_description/urdf/panda.urdf", "Franka Emika Panda (hand, fingers locked)",
        ("panda_finger_joint1", "panda_finger_joint2"),
    ),
    "xarm7": RobotSpec("robots/xarm_description/urdf/xarm7.urdf", "UFactory xArm7"),
    "kinova": RobotSpec(
        "robots/kinova_description/robots/kinova.urdf", "Kinova Jaco2 j2s6s200 (fingers fixed)"
    ),
    "z1": RobotSpec(
        "robots/z1_description/urdf/z1.urdf", "Unitree Z1 (gripper locked)", ("jointGripper",)
    ),
}
"""The real arms by name (``arm: !RobotConfig {name: ...}``)."""


def data_root() -> Path:
    """The installed ``example-robot-data`` share folder; :class:`ArmError` saying how to install
    it when it is missing."""
    try:
        distribution = importlib.metadata.distribution(PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        distribution = None
    root = None if distribution is None else Path(str(distribution.locate_file(SHARE)))
    if root is None or not (root / "robots").is_dir():
        raise ArmError(
            f"the real arms need the {PACKAGE} package, which is not installed: {INSTALL_HINT}"
        )
    return root


def robot_spec(name: str) -> RobotSpec:
    """The :class:`RobotSpec` of ``name``; :class:`ArmError` naming the known ones."""
    if name not in ROBOTS:
        raise ArmError(f"unknown robot {name!r}; expected one of " + ", ".join(ROBOTS))
    return ROBOTS[name]


@dataclass(frozen=True)
class UrdfJoint:
    """What the loader reads of one URDF joint (0 where the URDF says nothing)."""

    name: str
    kind: str
    effort: float
    lower: float
    upper: float
    velocity: float
    damping: float
    friction: float


def _float(element: ElementTree.Element | None, key: str) -> float:
    return float(element.get(key, 0.0)) if element is not None else 0.0


@functools.lru_cache(maxsize=16)
def _rewritten(path: str, locked: tuple[str, ...]) -> tuple[str, tuple[UrdfJoint, ...]]:
    """The URDF text as the loader gives it to Drake, and the URDF's own joint data."""
    tree = ElementTree.parse(path)
    robot = tree.getroot()
    joints = []
    for joint in robot.findall("joint"):
        limit, dynamics = joint.find("limit"), joint.find("dynamics")
        joints.append(UrdfJoint(
            joint.get("name", ""), joint.get("type", ""), _float(limit, "effort"),
            _float(limit, "lower"), _float(limit, "upper"), _float(limit, "velocity"),
            _float(dynamics, "damping"), _float(dynamics, "friction"),
        ))
        if joint.get("name") in locked:
            joint.set("type", "fixed")
        for child in list(joint):
            if child.tag in ("dynamics", "safety_controller") or (
                child.tag in ("limit", "mimic") and joint.get("type") == "fixed"
            ):
                joint.remove(child)
    seen: set[str] = set()
    for link in robot.findall("link"):
        for collision in link.findall("collision"):
            link.remove(collision)
        for material in link.iter("material"):  # kinova defines its colours in every visual
            name = material.get("name", "")
            if name in seen and material.find("color") is not None:
                material.set("name", f"{name}_{len(seen)}")
            seen.add(material.get("name", ""))
    moving = {j.name for j in joints if j.kind in MOVING and j.name not in locked}
    transmitted = set()
    for transmission in robot.findall("transmission"):
        names = {j.get("name") for j in transmission.findall("joint")}
        if names & set(locked) or not names & moving:
            robot.remove(transmission)
            continue
        transmitted |= names
        for parent in list(transmission.iter()):
            for reduction in parent.findall("mechanicalReduction"):
                parent.remove(reduction)
    for joint in (j for j in joints if j.name in moving and j.name not in transmitted):
        robot.append(ElementTree.fromstring(
            f'<transmission name="{joint.name}_transmission">'
            "<type>transmission_interface/SimpleTransmission</type>"
            f'<joint name="{joint.name}"><hardwareInterface>EffortJointInterface'
            "</hardwareInterface></joint>"
            f'<actuator name="{joint.name}_motor"/></transmission>'
        ))
    links = {link.get("name") for link in robot.findall("link")}
    if "world" not in links:
        children = {j.find("child").get("link") for j in robot.findall("joint")}
        roots = [link.get("name") for link in robot.findall("link")
                 if link.get("name") not in children]
        if len(roots) != 1:
            raise ArmError(f"{path}: expected one root link, found {roots}")
        robot.insert(0, ElementTree.fromstring('<link name="world"/>'))
        robot.append(ElementTree.fromstring(
            f'<joint name="world_weld" type="fixed"><parent link="world"/>'
            f'<child link="{roots[0]}"/></joint>'
        ))
    return ElementTree.tostring(robot, encoding="unicode"), tuple(joints)


def urdf_path(name: str) -> Path:
    """The URDF file of robot ``name`` in the installed package."""
    return data_root() / robot_spec(name).urdf


def urdf_joints(name: str) -> dict[str, UrdfJoint]:
    """The URDF's joints of robot ``name`` by name (as written, before any lock)."""
    spec = robot_spec(name)
    _, joints = _rewritten(str(urdf_path(name)), spec.locked)
    return {joint.name: joint for joint in joints}


@dataclass(frozen=True)
class Robot:
    """Recipe for a real arm of :data:`ROBOTS` (see the module's docstring for what is done
    to its URDF).

    Attributes:
        name: a key of :data:`ROBOTS`.
        friction: λ per joint (N·m, one value or one per joint); empty: the URDF's
            ``<dynamics friction>`` of each arm joint (0 where absent).
        gravity: m/s² along the world's -z.
        rotor_inertia: the reflected rotor inertia (armature) per joint, kg·m² (one value or
            one per joint), set on each actuator (gear ratio 1); empty: the URDF's (none of
            the five gives one, so 0). Without it a wrist link of 1e-4 kg·m² makes the loop
            stiff at a 1 ms step (xarm7, kinova, z1 diverge under the matched gains).
    """

    name: str
    friction: tuple[float, ...] = ()
    gravity: float = STANDARD_GRAVITY
    rotor_inertia: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        robot_spec(self.name)

    def populate(self, plant: MultibodyPlant) -> None:
        root = data_root()
        spec = robot_spec(self.name)
        text, _ = _rewritten(str(root / spec.urdf), spec.locked)
        parser = Parser(plant)
        parser.package_map().Add(PACKAGE, str(root))
        try:
            parser.AddModelsFromString(text, "urdf")
        except Exception as error:  # Drake's parser reports with its own exception types.
            lines = str(error).strip().splitlines()
            raise ArmError(
                f"{self.describe()}: cannot parse: {lines[0] if lines else error}"
            ) from None
        set_gravity(plant, self.gravity)
        if self.rotor_inertia:
            actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices()]
            values = per_joint("rotor_inertia", list(self.rotor_inertia), len(actuators),
                               bound="nonnegative")
            for actuator, value in zip(actuators, values, strict=True):
                actuator.set_default_rotor_inertia(float(value))

    def coulomb_friction(self) -> np.ndarray:
        if self.friction:
            return np.array(self.friction, dtype=float)
        joints = urdf_joints(self.name)
        return np.array([joints[name].friction for name in robot_info(self.name).joint_names])

    def describe(self) -> str:
        return f"robot {self.name} ({ROBOTS[self.name].description})"


@dataclass(frozen=True)
class RobotInfo:
    """What the loaded arm is, joint by joint (velocity order, base to tip)."""

    name: str
    joint_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    effort_limits: np.ndarray
    """N·m (from the URDF's ``<limit effort>``)."""
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_limits: np.ndarray
    rotor_inertias: np.ndarray
    """kg·m² (0: none of the URDFs gives one)."""
    damping: np.ndarray
    """The URDF's ``<dynamics damping>`` (N·m·s/rad), not on the plant (see the module)."""
    friction: np.ndarray
    """The URDF's ``<dynamics friction>`` (N·m): the default Coulomb friction λ."""
    total_mass: float
    """kg, every body of the arm (fingers and hand included)."""


@functools.lru_cache(maxsize=16)
def robot_info(name: str) -> RobotInfo:
    """The joints, limits and mass of robot ``name`` (from a plant made by its recipe)."""
    plant = make_arm_plant(Robot(name, friction=(0.0,)))
    joints = [plant.get_joint(index) for index in plant.GetJointIndices()]
    moving = sorted((j for j in joints if j.num_velocities() == 1),
                    key=lambda j: j.velocity_start())
    actuators = {plant.get_joint_actuator(i).joint().index(): plant.get_joint_actuator(i)
                 for i in plant.GetJointActuatorIndices()}
    urdf = urdf_joints(name)
    mass = plant.CalcTotalMass(plant.CreateDefaultContext())
    return RobotInfo(
        name=name,
        joint_names=tuple(j.name() for j in moving),
        actuator_names=tuple(actuators[j.index()].name() for j in moving),
        effort_limits=np.array([actuators[j.index()].effort_limit() for j in moving]),
        position_lower=np.array([j.position_lower_limits()[0] for j in moving]),
        position_upper=np.array([j.position_upper_limits()[0] for j in moving]),
        velocity_limits=np.array([j.velocity_upper_limits()[0] for j in moving]),
        rotor_inertias=np.array([actuators[j.index()].default_rotor_inertia() for j in moving]),
        damping=np.array([urdf[j.name()].damping for j in moving]),
        friction=np.array([urdf[j.name()].friction for j in moving]),
        total_mass=float(mass),
    )

