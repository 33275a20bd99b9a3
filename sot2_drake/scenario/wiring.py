"""Scenarios: dataclass schemas loaded from YAML, the one place where diagrams are wired.

A scenario file is read by :func:`load_scenario` with Drake's ``yaml_load_typed``; every key is
checked against the schema first, so a misspelt key is an error that names its path. A
scenario is then turned into a Drake Diagram by :func:`build_diagram` and simulated by
:func:`simulate`, which returns the logs (from named ``VectorLogSink`` s) and the metrics.

The diagram (see ``DESIGN.md``)::

    reference ──► controller ──► generalized_force ──► [torque path] ──► plant.actuation
        (desired_state,   ▲                                                   │
         desired_accel.)  └──────────── plant.state (estimated_state) ◄───────┘
    plant.applied_generalized_force ◄── Adder ◄── Coulomb friction (+ disturbances)

Controllers are registered by name in :data:`CONTROLLERS`; each is a function that adds its
systems to the builder and returns its torque port and its diagnostic ports.
"""

import dataclasses
import math
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.common.yaml import yaml_load_data, yaml_load_typed
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import Adder, Gain, LogVectorOutput, MatrixGain, VectorLogSink

from sot2_drake.core.checks import (
    ScenarioError,
    integer_at_least,
    nonnegative_scalar,
    per_joint,
    positive_scalar,
)
from sot2_drake.core.fuzzy_types import FuzzyParameters
from sot2_drake.core.metrics import TrackingMetrics, tracking_metrics
from sot2_drake.core.paper_model import PaperArmParameters
from sot2_drake.systems.arm import (
    ArmError,
    ArmFile,
    ArmRecipe,
    CoulombFriction,
    PaperArm,
    SerialChain,
    add_arm,
    coulomb_friction_vector,
    make_arm_plant,
    serial_chain_links,
)
from sot2_drake.systems.compensator import INPUT_KINDS, network_shape
from sot2_drake.systems.controllers import CONTROLLERS, ControllerPorts, Section, Wiring
from sot2_drake.systems.disturbances import (
    ControlOutage,
    MeasurementNoise,
    UniformTorqueNoise,
    add_command_delay,
    check_range,
)
from sot2_drake.systems.reference import SinusoidReference

# --------------------------------------------------------------------------------------------
# Schema


@dataclass
class PaperArmConfig:
    """The paper's arm, Table 1 (SPEC §1). Each field overrides one column of the table."""

    link_masses: list[float] = field(default_factory=lambda: [34.0, 30.0, 26.0])
    link_lengths: list[float] = field(default_factory=lambda: [0.0, 1.0, 1.0])
    centroid_distances: list[float] = field(default_factory=lambda: [0.0, 0.6, 0.5])
    rotor_inertias: list[float] = field(default_factory=lambda: [3.62, 2.35, 1.95])
    coulomb_friction: list[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])
    gravity: float = 9.8
    effort_limits: list[float] = field(default_factory=lambda: [2000.0, 2000.0, 2000.0])

    def recipe(self, base: Path) -> ArmRecipe:
        return PaperArm(PaperArmParameters(**dataclasses.asdict(self)))


@dataclass
class SerialChainConfig:
    """A generated n-link serial revolute chain; each list is one value or one per link."""

    num_links: int = 7
    mass: list[float] = field(default_factory=lambda: [5.0])
    length: list[float] = field(default_factory=lambda: [0.4])
    centroid: list[float] = field(default_factory=lambda: [0.2])
    rotor_inertia: list[float] = field(default_factory=lambda: [0.5])
    axes: list[str] = field(default_factory=list)
    coulomb_friction: list[float] = field(default_factory=lambda: [1.0])
    effort_limit: list[float] = field(default_factory=lambda: [1000.0])
    gravity: float = 9.81

    def recipe(self, base: Path) -> ArmRecipe:
        links = serial_chain_links(
            self.num_links,
            mass=self.mass,
            length=self.length,
            centroid=self.centroid,
            rotor_inertia=self.rotor_inertia,
            axes=self.axes or None,
            coulomb_friction=self.coulomb_friction,
            effort_limit=self.effort_limit,
        )
        return SerialChain(tuple(links), gravity=self.gravity)


@dataclass
class ArmFileConfig:
    """A fully actuated serial arm from a URDF/SDFormat file (path relative to the scenario)."""

    path: str = ""
    coulomb_friction: list[float] = field(default_factory=list)
    gravity: float = 9.81

    def recipe(self, base: Path) -> ArmRecipe:
        if not self.path:
            raise ArmError("path is empty; give the URDF or SDFormat file of the arm")
        path = Path(self.path)
        if not path.is_absolute():
            path = base / path
        return ArmFile(str(path), tuple(self.coulomb_friction), self.gravity)


ArmConfig = PaperArmConfig | SerialChainConfig | ArmFileConfig


@dataclass
class ReferenceConfig:
    """Per-joint sinusoids q_d = amplitude sin(angular_frequency t + phase) + offset (rad, s)."""

    amplitude: list[float] = field(default_factory=lambda: [1.0])
    angular_frequency: list[float] = field(default_factory=lambda: [1.0])
    phase: list[float] = field(default_factory=lambda: [0.0])
    offset: list[float] = field(default_factory=lambda: [0.0])


@dataclass
class InitialStateConfig:
    """The arm's state at t = 0: on the reference, or the given positions and velocities."""

    on_reference: bool = True
    positions: list[float] = field(default_factory=list)
    velocities: list[float] = field(default_factory=list)


@dataclass
class SmcConfig:
    """Gains and model of the sliding-mode controller (SPEC §2)."""

    surface_gain: list[float] = field(default_factory=lambda: [5.0])
    """Λ in s = Λe + ė, per joint (1/s)."""
    feedback_gain: list[float] = field(default_factory=lambda: [50.0])
    """P in τ = … + P s, per joint (N·m·s/rad)."""
    model_mass_scale: float = 1.0
    """The controller's model has every body's mass scaled by this (1 = exact model)."""
    model_friction: list[float] = field(default_factory=list)
    """λ of F(q̇) in the model; empty means the arm's own Coulomb friction."""
    friction_smoothing: float = 0.0
    """ε of the model's F = λ tanh(q̇/ε); 0 means the exact sign."""


@dataclass
class IdcConfig:
    """Drake's InverseDynamicsController with integral action (the ``idc`` baseline).

    It commands q̈ = q̈_d + kp e + kd ė + ki ∫e through its own model plant (τ = H q̈ + C q̇ + G),
    so each joint's error obeys e⃛ + kd ë + kp ė + ki e = 0. Empty lists mean the defaults
    matched to the SMC (``smc.surface_gain`` Λ, ``smc.feedback_gain`` P): the SMC with an exact
    model has H ṡ + (C + P)s = 0, s = Λe + ė, i.e. poles −Λ and −p with p = P/h_ii (h_ii the
    model's mass-matrix diagonal at q = 0); the default places the poles at −Λ, −p and a
    slower integral pole −c, c = ½ min(Λ, p): kd = Λ + p + c, kp = Λp + (Λ + p)c, ki = Λpc
    (ki → 0 gives kd = Λ + P/h_ii, kp = ΛP/h_ii exactly). A list of one value broadcasts; a
    gain given alone keeps the others at their matched defaults. The torque is sampled by a
    zero-order hold at ``control_period``, like every other controller.
    """

    kp: list[float] = field(default_factory=list)
    """Position gain per joint (1/s², > 0); empty = matched to the SMC."""
    ki: list[float] = field(default_factory=list)
    """Integral gain per joint (1/s³, >= 0); empty = matched to the SMC."""
    kd: list[float] = field(default_factory=list)
    """Velocity gain per joint (1/s, > 0); empty = matched to the SMC."""
    friction_feedforward: bool = True
    """Add the arm's Coulomb friction λ sgn(q̇) (which the SMC's model has and Drake's IDC
    does not) to the torque; false = Drake's IDC as it comes."""


@dataclass
class PidConfig:
    """Drake's PidController on the state error plus gravity compensation (the ``pid`` baseline).

    τ = Kp e + Kd ė + Ki ∫e + G(q) (+ λ sgn(q̇)), with G(q) from a private model plant; no
    inertia or Coriolis model. Empty lists mean the defaults matched to the SMC: the IDC gains
    of :class:`IdcConfig` times the nominal inertia h_ii (mass-matrix diagonal at q = 0), so
    near q = 0 the decoupled loop h_ii ë + Kd ė + Kp e + Ki ∫e = 0 has the same poles −Λ, −p,
    −c (p = P/h_ii, c = ½ min(Λ, p)): Kd = h_ii(Λ + p + c), Kp = h_ii(Λp + (Λ + p)c),
    Ki = h_ii Λpc (Ki → 0 gives Kd = h_ii Λ + P, Kp = ΛP exactly). A list of one value
    broadcasts; a gain given alone keeps the others at their matched defaults. The torque is
    sampled by a zero-order hold at ``control_period``, like every other controller.
    """

    kp: list[float] = field(default_factory=list)
    """Position gain per joint (N·m/rad, > 0); empty = matched to the SMC."""
    ki: list[float] = field(default_factory=list)
    """Integral gain per joint (N·m/(rad·s), >= 0); empty = matched to the SMC."""
    kd: list[float] = field(default_factory=list)
    """Velocity gain per joint (N·m·s/rad, > 0); empty = matched to the SMC."""
    friction_feedforward: bool = True
    """Add the arm's Coulomb friction λ sgn(q̇) to the torque, as the SMC's model does."""


@dataclass
class FuzzyConfig:
    """The self-organizing fuzzy compensator of SPEC §3, shared by ``t1`` and ``t2``.

    ``t2`` (T2-SOFNNEC) uses Δσ = footprint_ratio · θ_M; ``t1`` (T1-SOFNNEC) the same pipeline
    with Δσ = 0. None of these values is printed in the paper: see README "Fuzzy defaults".
    """

    structure: str = "whole_arm"
    """"whole_arm": one network, x = [e, ė, q, q̇] ∈ R^{4n}; "per_joint": n networks."""
    max_rules: int = 20
    """Capacity R of the rule bank."""
    initial_width: list[float] = field(default_factory=lambda: [0.05, 0.5, 1.0, 1.0])
    """θ_M of (35) per input kind [e, ė, q, q̇] (rad, rad/s), or one per input (4n)."""
    footprint_ratio: float = 0.2
    """Δσ / θ_M of (27) for t2 (0 ≤ ratio < 1)."""
    q: float = 0.5
    """q of (30), in [0, 1]."""
    type_reducer: str = "q_factor"
    """"q_factor" (29)–(30), "nie_tan" or "karnik_mendel"."""
    index: str = "ratio"
    """Reading of (33): "ratio" k_d = ρ1/(ρ1 + ρ2 + ε) or "literal"."""
    alpha_grow: float = 0.25
    """α1: grow a rule when k_d < α1 (34)."""
    alpha_prune: float = 0.75
    """α2: prune the least active rule when k_d > α2 (36)."""
    eta_center: float = 1e-3
    """η_c of (37)–(38), per control cycle."""
    eta_width: float = 1e-3
    """η_θ of (37)–(38), per control cycle."""
    eta_weight: float = 0.5
    """η_ω of (38), per control cycle: an integral gain. Works in [0.2, 1] (README sweep)."""
    gradient: str = "paper"
    """"paper" (38) or "exact" (the exact gradient of the output)."""
    new_rule_width: str = "preset"
    """θ of a new rule (35): "preset" θ_M or "newest" (the newest rule's widths)."""
    at_capacity: str = "skip"
    """Growth at max_rules: "skip" or "replace_least_active"."""
    min_width_margin: float = 1e-3
    """σ ≥ Δσ + margin · θ_M after every update."""
    new_rule_weight: str = "error"
    """ω of a new rule (35): "error" ω = e(t) (the paper) or "output_plus_error" ω = y + e."""
    experience_scale: float = 0.1
    """e_s (rad): the index (33) sees ρ2 = ½ Σ (e/e_s)²; 1 is the paper's literal ρ2."""
    weight_limit: float = 30.0
    """|ω| ≤ weight_limit (N·m) after every update: anti-windup projection; .inf = none."""
    kernel: str = "auto"
    """"auto": the compiled (numba) step where it applies, else NumPy; "numpy"; "numba"."""
    adapt_q: bool = False
    eta_q: float = 0.0

    def parameters(self, num_joints: int, type2: bool) -> tuple[FuzzyParameters, str]:
        """The core's parameters for an arm of ``num_joints`` joints, and the structure."""
        batch, inputs, outputs = network_shape(num_joints, self.structure)
        widths = np.asarray(self.initial_width, dtype=float)
        if widths.size == len(INPUT_KINDS):
            widths = np.repeat(widths, inputs // len(INPUT_KINDS))
        elif widths.size != inputs:
            raise ValueError(
                f"initial_width has {widths.size} entries; expected 4 (one per input kind "
                f"e, ė, q, q̇) or {inputs} (one per input)"
            )
        if not 0.0 <= self.footprint_ratio < 1.0:
            raise ValueError(f"footprint_ratio must be in [0, 1), got {self.footprint_ratio}")
        footprint = self.footprint_ratio * widths if type2 else np.zeros_like(widths)
        params = FuzzyParameters(
            n_inputs=inputs,
            n_outputs=outputs,
            batch=batch,
            initial_width=widths,
            footprint=footprint,
            max_rules=self.max_rules,
            min_width_margin=self.min_width_margin,
            q=self.q,
            type_reducer=self.type_reducer,
            index=self.index,
            alpha_grow=self.alpha_grow,
            alpha_prune=self.alpha_prune,
            eta_center=self.eta_center,
            eta_width=self.eta_width,
            eta_weight=self.eta_weight,
            gradient=self.gradient,
            new_rule_width=self.new_rule_width,
            at_capacity=self.at_capacity,
            adapt_q=self.adapt_q,
            eta_q=self.eta_q,
            new_rule_weight=self.new_rule_weight,
            experience_scale=self.experience_scale,
            weight_limit=self.weight_limit,
            kernel=self.kernel,
        )
        return params, self.structure


@dataclass
class UniformNoiseConfig:
    """A joint-torque disturbance U[low, high] per joint, resampled every control period.

    ``sign`` is how the sample enters the joint torque: -1 subtracts it (the paper's λ sits on
    the left of (15), opposing τ), +1 adds it.
    """

    enabled: bool = False
    low: list[float] = field(default_factory=lambda: [0.0])
    high: list[float] = field(default_factory=lambda: [10.0])
    sign: float = -1.0


@dataclass
class MeasurementNoiseConfig:
    """Gaussian noise on the state the controllers see (std per joint; 0 = none)."""

    position_std: list[float] = field(default_factory=lambda: [0.0])
    velocity_std: list[float] = field(default_factory=lambda: [0.0])


@dataclass
class DisturbancesConfig:
    """The experiments' disturbances (SPEC §4); everything off by default.

    By default base jitter and signal interference both subtract from the torque ("push the
    same way", SPEC §4), so their means add up to 10 N·m instead of cancelling.
    """

    base_jitter: UniformNoiseConfig = field(default_factory=UniformNoiseConfig)
    """5.1: λ(t) into the plant's applied_generalized_force, with friction."""
    signal_interference: UniformNoiseConfig = field(default_factory=UniformNoiseConfig)
    """5.2: d_s(t) added to the controller's output torque."""
    outage_until: float = 0.0
    """5.3: no control signal at the plant for t < outage_until (s); 0 = none."""
    command_delay_periods: int = 0
    """Transport delay of the command, in control periods (before the outage gate)."""
    measurement_noise: MeasurementNoiseConfig = field(default_factory=MeasurementNoiseConfig)


@dataclass
class MetricsConfig:
    """How the logged error is summarised."""

    transient: float = 2.0
    """RMSE 'after transient' uses t >= transient (s)."""


@dataclass
class LoggingConfig:
    """How often the VectorLogSinks sample; 0 means once per control period."""

    period: float = 0.0


def _default_simulator_config() -> SimulatorConfig:
    """Third-order Runge–Kutta with a fixed 1 ms step (the control period of the paper's runs).

    A fixed step that divides the control period never straddles a zero-order-hold switch; with
    error control (accuracy 1e-6) the RMSE of ``diagrams/smc_sine.yaml`` changes by < 2e-6 rad
    and the run is ~20 % slower.
    """
    return SimulatorConfig(
        integration_scheme="runge_kutta3", max_step_size=0.001, use_error_control=False
    )


@dataclass
class Scenario:
    """One experiment: the arm, the reference, the controller, the run."""

    name: str = ""
    description: str = ""
    arm: ArmConfig = field(default_factory=PaperArmConfig)
    plant_time_step: float = 0.0
    """0 for a continuous plant (integrated by ``simulator``), > 0 for Drake's discrete plant."""
    friction_smoothing: float = 0.0
    """ε of the simulated friction λ tanh(q̇/ε); 0 means the exact sign (SPEC (18))."""
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    initial_state: InitialStateConfig = field(default_factory=InitialStateConfig)
    controller: str = "smc"
    control_period: float = 0.001
    smc: SmcConfig = field(default_factory=SmcConfig)
    idc: IdcConfig = field(default_factory=IdcConfig)
    pid: PidConfig = field(default_factory=PidConfig)
    fuzzy: FuzzyConfig = field(default_factory=FuzzyConfig)
    disturbances: DisturbancesConfig = field(default_factory=DisturbancesConfig)
    duration: float = 20.0
    seed: int = 0
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    simulator: SimulatorConfig = field(default_factory=_default_simulator_config)

    source: str = field(default="", metadata={"yaml": False})
    """The file the scenario came from (not a YAML key); paths resolve relative to it."""

    @property
    def base_directory(self) -> Path:
        return Path(self.source).parent if self.source else Path.cwd()


# --------------------------------------------------------------------------------------------
# Loading


def load_scenario(path: str | Path) -> Scenario:
    """Reads and checks a scenario YAML file; raises :class:`ScenarioError` naming the problem."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario file not found")
    return scenario_from_text(path.read_text(), source=str(path))


def scenario_from_text(text: str, source: str = "") -> Scenario:
    """Parses and checks scenario YAML text; ``source`` names it in errors and anchors paths."""
    label = source or "<scenario>"
    try:
        raw = yaml_load_data(text)
    except Exception as error:
        raise ScenarioError(f"{label}: not valid YAML: {_first_line(error)}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{label}: expected a mapping of scenario keys at the top level")
    check_keys(raw, Scenario, "", label)
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text) if raw else Scenario()
    except Exception as error:
        raise ScenarioError(f"{label}: {_first_line(error)}") from None
    scenario.source = source
    validate_scenario(scenario)
    return scenario


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def _yaml_fields(schema: type) -> dict[str, typing.Any]:
    hints = typing.get_type_hints(schema)
    return {
        f.name: hints[f.name]
        for f in dataclasses.fields(schema)
        if f.metadata.get("yaml", True)
    }


def check_keys(raw: typing.Any, schema: typing.Any, where: str, source: str) -> None:
    """Checks a raw YAML tree against a schema: unknown keys, wrong tags, lists vs scalars."""
    label = where or "the top level"
    origin = typing.get_origin(schema)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        options = typing.get_args(schema)
        tag = raw.get("_tag") if isinstance(raw, dict) else None
        names = [option.__name__ for option in options]
        if tag is None:
            chosen = options[0]
        else:
            matches = [option for option in options if f"!{option.__name__}" == tag]
            if not matches:
                raise ScenarioError(
                    f"{source}: {label}: unknown type {tag}; expected one of "
                    + ", ".join(f"!{name}" for name in names)
                )
            chosen = matches[0]
        check_keys(raw, chosen, where, source)
        return
    if origin is list:
        if not isinstance(raw, list):
            raise ScenarioError(
                f"{source}: {label}: expected a list (e.g. [{raw!r}]), got {raw!r}"
            )
        (item_type,) = typing.get_args(schema) or (typing.Any,)
        for index, item in enumerate(raw):
            check_keys(item, item_type, f"{where}[{index}]", source)
        return
    if dataclasses.is_dataclass(schema):
        if not isinstance(raw, dict):
            raise ScenarioError(f"{source}: {label}: expected a mapping, got {raw!r}")
        fields = _yaml_fields(schema)
        for key, value in raw.items():
            if key == "_tag":
                continue
            if key not in fields:
                raise ScenarioError(
                    f"{source}: {_join(where, key)}: unknown key; expected one of "
                    + ", ".join(sorted(fields))
                )
            check_keys(value, fields[key], _join(where, key), source)
        return
    if schema in (float, int) and (isinstance(raw, bool) or not _is_number(raw)):
        raise ScenarioError(f"{source}: {label}: expected a number, got {raw!r}")
    if schema is str and not isinstance(raw, str):
        raise ScenarioError(f"{source}: {label}: expected a string, got {raw!r}")
    if schema is bool and not isinstance(raw, bool):
        raise ScenarioError(f"{source}: {label}: expected true or false, got {raw!r}")


def _is_number(raw: typing.Any) -> bool:
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; Drake's loader converts it, so do we."""
    if isinstance(raw, int | float):
        return True
    try:
        float(raw)
    except (TypeError, ValueError):
        return False
    return True


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def validate_scenario(scenario: Scenario) -> None:
    """Checks what can be checked without building the arm (sizes come from the plant later)."""
    source = scenario.source or "<scenario>"
    positive = {
        "control_period": scenario.control_period,
        "duration": scenario.duration,
        "smc.model_mass_scale": scenario.smc.model_mass_scale,
    }
    nonnegative = {
        "plant_time_step": scenario.plant_time_step,
        "friction_smoothing": scenario.friction_smoothing,
        "metrics.transient": scenario.metrics.transient,
        "logging.period": scenario.logging.period,
        "smc.friction_smoothing": scenario.smc.friction_smoothing,
    }
    try:
        for name, value in positive.items():
            positive_scalar(name, value)
        for name, value in nonnegative.items():
            nonnegative_scalar(name, value)
    except ValueError as error:
        raise ScenarioError(f"{source}: {error}") from None
    disturbances = scenario.disturbances
    field_name = "disturbances"
    try:
        integer_at_least(
            "command_delay_periods (num_periods)", disturbances.command_delay_periods, 0
        )
        nonnegative_scalar("outage_until", disturbances.outage_until)
        for name in ("base_jitter", "signal_interference"):
            field_name = f"disturbances.{name}"
            noise = getattr(disturbances, name)
            sizes = {len(noise.low), len(noise.high)}
            if len(sizes) == 1 or 1 in sizes:  # other mismatches: per_joint, when built
                check_range(*np.broadcast_arrays(noise.low, noise.high))
    except ValueError as error:
        raise ScenarioError(f"{source}: {field_name}: {error}") from None
    if scenario.seed < 0:
        raise ScenarioError(f"{source}: seed must be >= 0, got {scenario.seed}")
    if scenario.controller not in CONTROLLERS:
        raise ScenarioError(
            f"{source}: controller: unknown controller {scenario.controller!r}; expected one of "
            + ", ".join(CONTROLLERS)
        )
    if scenario.metrics.transient >= scenario.duration:
        raise ScenarioError(
            f"{source}: metrics.transient ({scenario.metrics.transient} s) must be shorter than "
            f"duration ({scenario.duration} s)"
        )


def with_overrides(
    scenario: Scenario,
    *,
    controller: str | None = None,
    seed: int | None = None,
    duration: float | None = None,
) -> Scenario:
    """A copy of ``scenario`` with command-line overrides applied and checked."""
    changes: dict[str, object] = {}
    if controller is not None:
        changes["controller"] = controller
    if seed is not None:
        changes["seed"] = seed
    if duration is not None:
        changes["duration"] = duration
    updated = dataclasses.replace(scenario, **changes)
    validate_scenario(updated)
    return updated


# --------------------------------------------------------------------------------------------
# Building


@dataclass
class BuiltDiagram:
    """A built scenario: the diagram, its plant and reference, and the loggers by name."""

    scenario: Scenario
    diagram: Diagram
    plant: MultibodyPlant
    reference: SinusoidReference
    loggers: dict[str, VectorLogSink]

    @property
    def num_joints(self) -> int:
        return self.plant.num_velocities()

    def initial_state(self) -> np.ndarray:
        """[q(0), q̇(0)] as the scenario states it."""
        return _initial_state(self.scenario, self.reference, self.num_joints)


def build_diagram(scenario: Scenario) -> BuiltDiagram:
    """Wires ``scenario`` into a Diagram with named loggers (the only wiring in the project)."""
    source = scenario.source or "<scenario>"
    builder = DiagramBuilder()
    recipe, plant, _ = _add_plant(builder, scenario)
    n = plant.num_velocities()
    reference = builder.AddSystem(_make_reference(scenario, n))
    arm = _add_arm_forces(builder, scenario, recipe, plant)
    disturbance_signals = arm.signals
    wiring, controller = _add_controller(builder, scenario, recipe, plant, arm.estimated_state,
                                         reference)
    with Section(source, "disturbances"):
        command = _add_torque_path(builder, controller.generalized_force, scenario, n,
                                   disturbance_signals)
    actuation = _connect_actuation(builder, plant, command)
    _connect_applied_forces(builder, plant, arm.applied_forces)

    error = builder.AddNamedSystem("tracking_error", Adder(2, 2 * n))
    negate = builder.AddNamedSystem("negate_state", Gain(-1.0, 2 * n))
    builder.Connect(plant.get_state_output_port(), negate.get_input_port())
    builder.Connect(negate.get_output_port(), error.get_input_port(0))
    builder.Connect(wiring.desired_state, error.get_input_port(1))

    period = scenario.logging.period or scenario.control_period
    signals = {
        "state": plant.get_state_output_port(),
        "desired_state": wiring.desired_state,
        "tracking_error": error.get_output_port(),
        "controller_torque": controller.generalized_force,
        "actuation": actuation,
        **controller.diagnostics,
        **disturbance_signals,
    }
    loggers = {}
    for name, port in signals.items():
        logger = LogVectorOutput(port, builder, period)
        logger.set_name(f"log_{name}")
        loggers[name] = logger
    diagram = builder.Build()
    diagram.set_name(scenario.name or "sot2_drake")
    return BuiltDiagram(scenario, diagram, plant, reference, loggers)


@dataclass
class LoopSide:
    """One side of a scenario's control loop, added by :func:`add_loop_side` (co-simulation).

    ``signals`` are the side's named ports worth logging. The arm side has ``state`` (the
    plant's), ``estimated_state`` (what a controller may read: the state, or the state with
    measurement noise), ``actuation`` and its disturbances; the controller side has
    ``desired_state``, ``controller_torque``, ``command`` (the torque after the signal
    interference and the command delay, joint order), the controller's diagnostics and
    ``signal_interference``.
    """

    scenario: Scenario
    recipe: ArmRecipe
    num_joints: int
    reference: SinusoidReference
    """The scenario's reference (added to the builder on the controller side only)."""
    signals: dict[str, OutputPort]
    plant: MultibodyPlant | None = None
    """The simulated plant (arm side only)."""
    scene_graph: SceneGraph | None = None
    """The plant's SceneGraph (arm side only), for visualization."""

    def initial_state(self) -> np.ndarray:
        """[q(0), q̇(0)] as the scenario states it."""
        return _initial_state(self.scenario, self.reference, self.num_joints)


def add_loop_side(
    builder: DiagramBuilder, scenario: Scenario, side: str, port: OutputPort
) -> LoopSide:
    """Adds one side of ``scenario``'s loop to ``builder``, wired as :func:`build_diagram` does.

    The loop is cut where the controller reads the arm (``estimated_state``) and where the
    torque reaches the arm. ``side = "arm"``: the plant (with its SceneGraph), its Coulomb
    friction, base jitter and measurement noise; ``port`` is the joint-order torque to apply
    (it goes to ``actuation`` through the actuator map). ``side = "controller"``: the
    reference, the controller and its torque path (signal interference, command delay) but no
    outage gate, which the caller realizes by not sending commands; ``port`` is the arm's
    ``estimated_state``. The caller bridges the two sides (e.g. over LCM). Use
    :func:`arm_joint_count` to size ``port`` before calling.
    """
    source = scenario.source or "<scenario>"
    if side == "arm":
        recipe, plant, scene_graph = _add_plant(builder, scenario)
        n = plant.num_velocities()
        arm = _add_arm_forces(builder, scenario, recipe, plant)
        actuation = _connect_actuation(builder, plant, port)
        _connect_applied_forces(builder, plant, arm.applied_forces)
        signals = {
            "state": plant.get_state_output_port(),
            "estimated_state": arm.estimated_state,
            "actuation": actuation,
            **arm.signals,
        }
        return LoopSide(scenario, recipe, n, _make_reference(scenario, n), signals, plant,
                        scene_graph)
    if side == "controller":
        with Section(source, "arm"):
            recipe = scenario.arm.recipe(scenario.base_directory)
            model = make_arm_plant(recipe, scenario.plant_time_step)
        n = model.num_velocities()
        reference = builder.AddSystem(_make_reference(scenario, n))
        wiring, controller = _add_controller(builder, scenario, recipe, model, port, reference)
        interference: dict[str, OutputPort] = {}
        with Section(source, "disturbances"):
            command = _add_torque_path(builder, controller.generalized_force, scenario, n,
                                       interference, outage=False)
        signals = {
            "desired_state": wiring.desired_state,
            "controller_torque": controller.generalized_force,
            "command": command,
            **controller.diagnostics,
            **interference,
        }
        return LoopSide(scenario, recipe, n, reference, signals)
    raise ValueError(f"side must be 'arm' or 'controller', got {side!r}")


def arm_joint_count(scenario: Scenario) -> int:
    """The number of joints of ``scenario``'s arm (builds a standalone plant of it)."""
    with Section(scenario.source or "<scenario>", "arm"):
        recipe = scenario.arm.recipe(scenario.base_directory)
        return make_arm_plant(recipe, scenario.plant_time_step).num_velocities()


def _initial_state(scenario: Scenario, reference: SinusoidReference, n: int) -> np.ndarray:
    config = scenario.initial_state
    source = scenario.source or "<scenario>"
    if config.on_reference:
        q0, v0 = reference.state_at(0.0)
        return np.concatenate([q0, v0])
    try:
        q0 = per_joint("initial_state.positions", config.positions or [0.0], n)
        v0 = per_joint("initial_state.velocities", config.velocities or [0.0], n)
    except ValueError as error:
        raise ScenarioError(f"{source}: {error}") from None
    return np.concatenate([q0, v0])


def _add_plant(
    builder: DiagramBuilder, scenario: Scenario
) -> tuple[ArmRecipe, MultibodyPlant, SceneGraph]:
    """The scenario's arm as a plant with a SceneGraph (and visual geometry)."""
    with Section(scenario.source or "<scenario>", "arm"):
        recipe = scenario.arm.recipe(scenario.base_directory)
        plant, scene_graph = add_arm(builder, recipe, scenario.plant_time_step)
    return recipe, plant, scene_graph


def _make_reference(scenario: Scenario, n: int) -> SinusoidReference:
    """The scenario's reference trajectory for ``n`` joints (not yet added to a builder)."""
    with Section(scenario.source or "<scenario>", "reference"):
        return SinusoidReference(
            n,
            amplitude=scenario.reference.amplitude,
            angular_frequency=scenario.reference.angular_frequency,
            phase=scenario.reference.phase,
            offset=scenario.reference.offset,
        )


@dataclass
class _ArmForces:
    """What the arm side adds around the plant: joint forces, logged signals, the sensor."""

    applied_forces: list[OutputPort]
    signals: dict[str, OutputPort]
    estimated_state: OutputPort


def _add_arm_forces(
    builder: DiagramBuilder, scenario: Scenario, recipe: ArmRecipe, plant: MultibodyPlant
) -> _ArmForces:
    """Coulomb friction, base jitter (5.1) and measurement noise around ``plant``."""
    source = scenario.source or "<scenario>"
    n = plant.num_velocities()
    with Section(source, "arm"):
        friction = builder.AddNamedSystem(
            "coulomb_friction",
            CoulombFriction(coulomb_friction_vector(recipe, n), scenario.friction_smoothing),
        )
    builder.Connect(plant.get_state_output_port(), friction.GetInputPort("state"))
    applied_forces = [friction.GetOutputPort("generalized_force")]
    disturbance_signals: dict[str, OutputPort] = {}
    config = scenario.disturbances
    period = scenario.control_period
    with Section(source, "disturbances.base_jitter"):
        jitter = _add_uniform_noise(builder, "base_jitter", config.base_jitter, n, period)
    if jitter is not None:
        applied_forces.append(jitter)
        disturbance_signals["base_jitter"] = jitter

    estimated_state = plant.get_state_output_port()
    noise = config.measurement_noise
    if any(noise.position_std) or any(noise.velocity_std):
        with Section(source, "disturbances.measurement_noise"):
            sensor = builder.AddNamedSystem(
                "measurement_noise",
                MeasurementNoise(n, noise.position_std, noise.velocity_std, period),
            )
        builder.Connect(plant.get_state_output_port(), sensor.GetInputPort("state"))
        estimated_state = sensor.GetOutputPort("estimated_state")
        disturbance_signals["estimated_state"] = estimated_state
    return _ArmForces(applied_forces, disturbance_signals, estimated_state)


def _add_controller(
    builder: DiagramBuilder,
    scenario: Scenario,
    recipe: ArmRecipe,
    plant: MultibodyPlant,
    estimated_state: OutputPort,
    reference: SinusoidReference,
) -> tuple[Wiring, ControllerPorts]:
    """The scenario's controller (from :data:`CONTROLLERS`), reading the reference and state."""
    wiring = Wiring(
        builder=builder,
        scenario=scenario,
        recipe=recipe,
        plant=plant,
        estimated_state=estimated_state,
        desired_state=reference.GetOutputPort("desired_state"),
        desired_acceleration=reference.GetOutputPort("desired_acceleration"),
    )
    return wiring, CONTROLLERS[scenario.controller](wiring)


def _add_uniform_noise(
    builder: DiagramBuilder, name: str, config: UniformNoiseConfig, n: int, period: float
) -> OutputPort | None:
    """Adds a U[low, high] torque source (or nothing when disabled); returns its output."""
    if not config.enabled:
        return None
    noise = builder.AddNamedSystem(
        name, UniformTorqueNoise(n, config.low, config.high, config.sign, period)
    )
    return noise.GetOutputPort("generalized_force")


def _add_torque_path(
    builder: DiagramBuilder,
    torque: OutputPort,
    scenario: Scenario,
    n: int,
    signals: dict[str, OutputPort],
    outage: bool = True,
) -> OutputPort:
    """Controller torque → + signal interference → command delay → outage gate (SPEC §4).

    The delay comes before the gate, so after the outage the plant gets exactly the delayed
    command u(t − Nh) and nothing at all before it (the §5.4 wording). ``outage=False`` leaves
    the gate out (co-simulation: the controller side sends nothing during the outage).
    """
    config = scenario.disturbances
    period = scenario.control_period
    with Section(scenario.source or "<scenario>", "disturbances.signal_interference"):
        interference = _add_uniform_noise(
            builder, "signal_interference", config.signal_interference, n, period
        )
    if interference is not None:
        signals["signal_interference"] = interference
        total = builder.AddNamedSystem("add_interference", Adder(2, n))
        builder.Connect(torque, total.get_input_port(0))
        builder.Connect(interference, total.get_input_port(1))
        torque = total.get_output_port()
    torque = add_command_delay(
        builder, torque, config.command_delay_periods, period, name="command_delay"
    )
    if outage and config.outage_until > 0.0:
        gate = builder.AddNamedSystem("control_outage", ControlOutage(n, config.outage_until))
        builder.Connect(torque, gate.GetInputPort("generalized_force"))
        torque = gate.GetOutputPort("generalized_force")
    return torque


def _connect_actuation(
    builder: DiagramBuilder, plant: MultibodyPlant, generalized_force: OutputPort
) -> OutputPort:
    """Feeds a joint-order torque to the plant's actuation port (actuator order)."""
    B = plant.MakeActuationMatrix()
    port = generalized_force
    if not np.array_equal(B, np.eye(B.shape[0])):
        to_actuators = builder.AddNamedSystem("joint_to_actuator_order", MatrixGain(B.T))
        builder.Connect(port, to_actuators.get_input_port())
        port = to_actuators.get_output_port()
    builder.Connect(port, plant.get_actuation_input_port())
    return port


def _connect_applied_forces(
    builder: DiagramBuilder, plant: MultibodyPlant, forces: list[OutputPort]
) -> None:
    """Sums every joint-space force (friction, disturbances) into applied_generalized_force."""
    if len(forces) == 1:
        builder.Connect(forces[0], plant.get_applied_generalized_force_input_port())
        return
    total = builder.AddNamedSystem(
        "applied_forces", Adder(len(forces), plant.num_velocities())
    )
    for index, port in enumerate(forces):
        builder.Connect(port, total.get_input_port(index))
    builder.Connect(total.get_output_port(), plant.get_applied_generalized_force_input_port())


# --------------------------------------------------------------------------------------------
# Simulating


class SimulationError(RuntimeError):
    """The simulation failed (diverged, non-finite state); the message says when."""


def run_header(scenario: Scenario) -> dict[str, object]:
    """What every JSON summary of a run starts with: which scenario, controller, seed, window."""
    return {
        "scenario": scenario.name or Path(scenario.source).stem,
        "source": scenario.source,
        "controller": scenario.controller,
        "seed": scenario.seed,
        "duration": scenario.duration,
        "transient": scenario.metrics.transient,
    }


@dataclass
class RunResult:
    """What one simulated run produced: logs by name, metrics, timing."""

    scenario: Scenario
    logs: dict[str, tuple[np.ndarray, np.ndarray]]
    metrics: TrackingMetrics
    wall_time_s: float

    @property
    def realtime_factor(self) -> float:
        return self.scenario.duration / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def summary(self) -> dict[str, object]:
        """The JSON summary of the run (the ``--json`` output)."""
        return {
            **run_header(self.scenario),
            "rmse": self.metrics.rmse.tolist(),
            "rmse_after_transient": self.metrics.rmse_after_transient.tolist(),
            "max_abs_error": self.metrics.max_abs_error.tolist(),
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.realtime_factor,
            **self.rule_counts(),
        }

    def rule_counts(self) -> dict[str, int]:
        """``final_rules`` and ``max_rules_seen`` (summed over networks), for fuzzy controllers."""
        if "num_rules" not in self.logs:
            return {}
        rules = self.logs["num_rules"][1].sum(axis=0)
        return {"final_rules": int(rules[-1]), "max_rules_seen": int(rules.max())}


def simulate(scenario: Scenario, built: BuiltDiagram | None = None) -> RunResult:
    """Builds (unless given) and simulates ``scenario``; returns its logs and metrics."""
    built = built or build_diagram(scenario)
    diagram, plant = built.diagram, built.plant
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
    plant.SetPositionsAndVelocities(
        plant.GetMyMutableContextFromRoot(context), built.initial_state()
    )
    start = time.perf_counter()
    try:
        simulator.Initialize()
        simulator.AdvanceTo(scenario.duration)
    except RuntimeError as error:
        raise SimulationError(
            f"{scenario.source or '<scenario>'}: simulation failed at t = "
            f"{context.get_time():.4f} s: {_first_line(error)}"
        ) from None
    wall = time.perf_counter() - start
    logs = {}
    for name, logger in built.loggers.items():
        log = logger.FindLog(context)
        logs[name] = (log.sample_times().copy(), log.data().copy())
    times, error = logs["tracking_error"]
    if not np.all(np.isfinite(error)):
        raise SimulationError(f"{scenario.source or '<scenario>'}: the logged error is not finite")
    n = built.num_joints
    metrics = tracking_metrics(times, error[:n], scenario.metrics.transient)
    return RunResult(scenario, logs, metrics, wall)
