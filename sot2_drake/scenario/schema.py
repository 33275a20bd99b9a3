"""The scenario schema: dataclasses loaded from YAML with Drake's ``yaml_load_typed``.

A scenario file is read by :func:`load_scenario`; every key is checked against the schema first,
so a misspelt key is an error that names its path, and :func:`validate_scenario` checks values
(sizes, ranges, periods) before anything is built. The wiring is in
:mod:`sot2_drake.scenario.wiring`.
"""

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_data, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from sot2_drake.core.checks import (
    ScenarioError,
    integer_at_least,
    nonnegative_scalar,
    positive_scalar,
)
from sot2_drake.core.fuzzy_types import FuzzyParameters
from sot2_drake.core.paper_model import PaperArmParameters
from sot2_drake.systems.arm import (
    ArmError,
    ArmFile,
    ArmRecipe,
    PaperArm,
    SerialChain,
    serial_chain_links,
)
from sot2_drake.systems.compensator import INPUT_KINDS, network_shape
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.disturbances import (
    check_range,
)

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
        raise ScenarioError(f"{label}: not valid YAML: {first_line(error)}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{label}: expected a mapping of scenario keys at the top level")
    check_keys(raw, Scenario, "", label)
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text) if raw else Scenario()
    except Exception as error:
        raise ScenarioError(f"{label}: {first_line(error)}") from None
    scenario.source = source
    validate_scenario(scenario)
    return scenario


def first_line(error: BaseException) -> str:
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

