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
  does, so the loader's rotor inertias are 0 (missing, not guessed). ``<mechanicalReduction>``
  (xarm7: 100, kinova: 160) is dropped: Drake ignores it anyway (gear ratio 1) and, with no
  rotor inertia, a gear ratio changes nothing (the reflected inertia is ρ² I_m = 0); the effort
  limits are joint-side torques. A scenario sets the reflected rotor inertia (armature) with
  ``rotor_inertia``; :attr:`RobotSpec.rotor_inertia` holds the documented value per arm, which
  the scenarios of ``diagrams/robots`` use, and :attr:`RobotSpec.rotor_inertia_source` says
  where it comes from:

  ======  ==================================  ===============================================
  arm     kg·m², base to tip                  source
  ======  ==================================  ===============================================
  panda   0.606, 0.606, 0.462, 0.462,         Franka's reflected inertias of the FR3 (the
          0.206, 0.206, 0.206                 Panda's successor), as Drake's own Panda model
                                              uses them (``manipulation/models/
                                              franka_description/README.md``)
  ur5     0.1 each                            MuJoCo Menagerie's UR5e (``armature="0.1"``,
                                              "not carefully tuned", its README says)
  xarm7   0.1 each                            MuJoCo Menagerie's xArm7 (``armature="0.1"``)
  kinova  4, 4, 4, 2, 2, 2                    dm_control's Jaco arm (``third_party/kinova/
                                              jaco_arm.xml``: 4 on the large joints, 2 on the
                                              small ones); I_m = 4/160² = 1.6e-4 kg·m² behind
                                              the URDF's reduction 160
  z1      0.1 each                            none found (Menagerie's Z1 has no armature): a
                                              guess, the value of the arms above
  ======  ==================================  ===============================================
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
- **Meshes for display.** Meshcat draws .obj, .gltf and .dae meshes, not .stl (xarm7's visual
  meshes are all .stl; the other four arms' are .dae). :meth:`Robot.for_display` gives the
  recipe whose .stl visual meshes are converted to .obj with ``trimesh`` (in the extra
  ``robots``; cached by content under :func:`mesh_cache`), or, without ``trimesh``, left out,
  with a one-line message saying which (no fallback: the collision meshes are .stl too).

The joints are the arm's moving joints in Drake's velocity order, which for a serial chain is
the order from the base to the tip (:attr:`RobotInfo.joint_names`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import os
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
    """One arm of :data:`ROBOTS`: its URDF (relative to the package's share folder), the
    joints the loader locks (gripper, fingers) and the documented reflected rotor inertia
    (not in the URDF; see the module's table)."""

    urdf: str
    description: str
    locked: tuple[str, ...] = ()
    rotor_inertia: tuple[float, ...] = ()
    """kg·m² per arm joint, base to tip: what the scenarios of ``diagrams/robots`` set."""
    rotor_inertia_source: str = ""


ROBOTS: dict[str, RobotSpec] = {
    "ur5": RobotSpec(
        "robots/ur_description/urdf/ur5_robot.urdf", "Universal Robots UR5",
        rotor_inertia=(0.1,) * 6,
        rotor_inertia_source="MuJoCo Menagerie universal_robots_ur5e/ur5e.xml, armature 0.1 "
        "(for the UR5e; 'not carefully tuned', its README says); no manufacturer value",
    ),
    "panda": RobotSpec(
        "robots/panda_description/urdf/panda.urdf", "Franka Emika Panda (hand, fingers locked)",
        ("panda_finger_joint1", "panda_finger_joint2"),
        rotor_inertia=(0.605721456, 0.605721456, 0.462474144, 0.462474144,
                       0.205544064, 0.205544064, 0.205544064),
        rotor_inertia_source="Franka's reflected inertias of the FR3, as used by Drake's "
        "Panda model (manipulation/models/franka_description/README.md); MuJoCo Menagerie's "
        "panda.xml uses armature 0.1",
    ),
    "xarm7": RobotSpec(
        "robots/xarm_description/urdf/xarm7.urdf", "UFactory xArm7",
        rotor_inertia=(0.1,) * 7,
        rotor_inertia_source="MuJoCo Menagerie ufactory_xarm7/xarm7.xml, armature 0.1; no "
        "manufacturer value",
    ),
    "kinova": RobotSpec(
        "robots/kinova_description/robots/kinova.urdf", "Kinova Jaco2 j2s6s200 (fingers fixed)",
        rotor_inertia=(4.0, 4.0, 4.0, 2.0, 2.0, 2.0),
        rotor_inertia_source="dm_control third_party/kinova/jaco_arm.xml (Jaco v2 6-DOF): "
        "armature 4 on the large joints 1-3, 2 on the small joints 4-6; no manufacturer value",
    ),
    "z1": RobotSpec(
        "robots/z1_description/urdf/z1.urdf", "Unitree Z1 (gripper locked)", ("jointGripper",),
        rotor_inertia=(0.1,) * 6,
        rotor_inertia_source="a guess (no value found: MuJoCo Menagerie's unitree_z1 has no "
        "armature), the 0.1 of ur5 and xarm7",
    ),
}
"""The real arms by name (``arm: !RobotConfig {name: ...}``)."""

MESHCAT_FORMATS = (".obj", ".gltf", ".dae")
"""The mesh files Drake's Meshcat draws (.stl is not drawn)."""
MESH_HINT = "pip install 'sot2-drake[robots]' (trimesh)"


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


def mesh_cache() -> Path:
    """The folder of converted meshes: ``$SOT2_DRAKE_CACHE/meshes``, else
    ``$XDG_CACHE_HOME/sot2-drake/meshes`` (``~/.cache/sot2-drake/meshes``)."""
    base = os.environ.get("SOT2_DRAKE_CACHE") or Path(
        os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sot2-drake"
    return Path(base) / "meshes"


def _as_obj(source: Path) -> Path:
    """``source`` converted to .obj by trimesh, cached by the hash of its content."""
    import io

    import trimesh

    data = source.read_bytes()
    target = mesh_cache() / f"{source.stem}-{hashlib.sha256(data).hexdigest()[:16]}.obj"
    if not target.is_file():
        mesh = trimesh.load(io.BytesIO(data), file_type=source.suffix[1:].lower(), force="mesh")
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.with_name(f"{target.name}.{os.getpid()}.part")
        partial.write_text(mesh.export(file_type="obj"))
        os.replace(partial, target)  # atomic: concurrent processes may convert the same file
    return target


@functools.lru_cache(maxsize=16)
def _display_urdf(name: str) -> tuple[str, str]:
    """The loader's URDF of robot ``name`` with each visual mesh Meshcat does not draw
    converted to .obj (or, without trimesh, left out), and the one line saying which."""
    root, spec = data_root(), robot_spec(name)
    text, _ = _rewritten(str(root / spec.urdf), spec.locked)
    robot = ElementTree.fromstring(text)
    prefix = f"package://{PACKAGE}/"
    found = []
    for link in robot.findall("link"):
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            filename = "" if mesh is None else mesh.get("filename", "")
            if mesh is not None and not filename.lower().endswith(MESHCAT_FORMATS):
                found.append((link, visual, mesh, filename))
    if not found:
        return text, ""
    kinds = "/".join(sorted({Path(f).suffix.lower() for *_, f in found}))
    try:
        import trimesh
    except ImportError:
        trimesh = None
    converted, failed = 0, []
    for link, visual, mesh, filename in found:
        source = (root / filename[len(prefix):] if filename.startswith(prefix)
                  else root / Path(spec.urdf).parent / filename)
        if trimesh is not None:
            try:
                mesh.set("filename", _as_obj(source).as_uri())
                converted += 1
                continue
            except Exception as error:  # trimesh raises many kinds; the mesh is left out
                failed.append(f"{source.name}: {error}")
        link.remove(visual)
    drawn = ", ".join(MESHCAT_FORMATS)
    if trimesh is None:
        message = (f"robot {name}: {len(found)} {kinds} visual meshes left out of the replay "
                   f"(Meshcat draws {drawn}; converting them needs trimesh: {MESH_HINT})")
    else:
        message = (f"robot {name}: {converted} {kinds} visual meshes converted to .obj with "
                   f"trimesh {trimesh.__version__} (Meshcat draws {drawn}; cached in "
                   f"{mesh_cache()})")
        if failed:
            message += f"; {len(failed)} left out ({failed[0]})"
    return ElementTree.tostring(robot, encoding="unicode"), message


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
            the five gives one, so 0; :attr:`RobotSpec.rotor_inertia` is the documented
            value). Without it a wrist link of 1e-4 kg·m² makes the loop stiff at a 1 ms
            step (xarm7, kinova, z1 diverge under the matched gains).
        display_meshes: visual meshes Meshcat does not draw (.stl) converted to .obj
            (:meth:`for_display`); the dynamics are the same either way.
    """

    name: str
    friction: tuple[float, ...] = ()
    gravity: float = STANDARD_GRAVITY
    rotor_inertia: tuple[float, ...] = ()
    display_meshes: bool = False

    def __post_init__(self) -> None:
        robot_spec(self.name)

    def populate(self, plant: MultibodyPlant) -> None:
        root = data_root()
        spec = robot_spec(self.name)
        if self.display_meshes:
            text, _ = _display_urdf(self.name)
        else:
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

    def for_display(self) -> tuple[Robot, str]:
        """This arm with :attr:`display_meshes` on, and one line saying which meshes were
        converted or left out ("" when Meshcat draws every one as it is)."""
        return dataclasses.replace(self, display_meshes=True), _display_urdf(self.name)[1]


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

