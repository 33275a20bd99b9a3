"""Scenario blocks about the arm and its world: which arm, the reference it tracks, where it
starts, the disturbances, what is measured and logged, and how it is integrated."""

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.systems.analysis import SimulatorConfig

from sot2_drake.core.paper_model import PaperArmParameters
from sot2_drake.systems.arm import (
    ArmError,
    ArmFile,
    ArmRecipe,
    PaperArm,
    SerialChain,
    serial_chain_links,
)
from sot2_drake.systems.plant_uncertainty import Payload
from sot2_drake.systems.reference import (
    MinimumJerkReference,
    SinusoidReference,
    minimum_jerk_schedule,
)
from sot2_drake.systems.robots import Robot


@dataclass
class PaperArmConfig:
    """The paper's arm, Table 1 (docs/equations.md, 'The arm'). Each field overrides one column
    of the table."""

    link_masses: list[float] = field(default_factory=lambda: [34.0, 30.0, 26.0])
    """m1, m2, m3 (kg, > 0)."""
    link_lengths: list[float] = field(default_factory=lambda: [0.0, 1.0, 1.0])
    """l1, l2, l3 (m, >= 0; l2, l3 > 0: the two arm segments)."""
    centroid_distances: list[float] = field(default_factory=lambda: [0.0, 0.6, 0.5])
    """lc1, lc2, lc3 (m, >= 0), each from the link's proximal joint."""
    rotor_inertias: list[float] = field(default_factory=lambda: [3.62, 2.35, 1.95])
    """I1, I2, I3 (kg·m², > 0) about the joint axes; they add to diag(H) of (16)."""
    coulomb_friction: list[float] = field(default_factory=lambda: [5.0, 5.0, 5.0])
    """λ_i of the friction F (18) (N·m, >= 0); not the disturbance λ of (15)."""
    gravity: float = 9.8
    """g (m/s², >= 0)."""
    effort_limits: list[float] = field(default_factory=lambda: [2000.0, 2000.0, 2000.0])
    """Actuator torque limits (N·m, > 0); Table 1 gives none."""

    def recipe(self, base: Path) -> ArmRecipe:
        return PaperArm(PaperArmParameters(**dataclasses.asdict(self)))


@dataclass
class SerialChainConfig:
    """A generated n-link serial revolute chain; each list is one value or one per link."""

    num_links: int = 7
    """n: links and revolute joints (>= 1)."""
    mass: list[float] = field(default_factory=lambda: [5.0])
    """Link mass (kg), a point at ``centroid`` along the link's x axis."""
    length: list[float] = field(default_factory=lambda: [0.4])
    """Link length (m): from its joint to the next, along its x axis."""
    centroid: list[float] = field(default_factory=lambda: [0.2])
    """Distance of the link's mass from its joint (m)."""
    rotor_inertia: list[float] = field(default_factory=lambda: [0.5])
    """Rotor inertia about the joint axis (kg·m², gear ratio 1)."""
    axes: list[str] = field(default_factory=list)
    """Joint axes in the parent's frame (x, y, z, -x, -y, -z); empty: z, -y, z, … alternating."""
    coulomb_friction: list[float] = field(default_factory=lambda: [1.0])
    """λ per joint (N·m) of the arm's Coulomb friction."""
    effort_limit: list[float] = field(default_factory=lambda: [1000.0])
    """Actuator torque limit per joint (N·m, > 0)."""
    gravity: float = 9.81
    """g (m/s²)."""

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
    """The URDF/SDFormat file (.urdf, .sdf, .xml), relative to the scenario file; required."""
    coulomb_friction: list[float] = field(default_factory=list)
    """λ per joint (N·m, one value or one per joint); empty: none."""
    gravity: float = 9.81
    """g (m/s²)."""

    def recipe(self, base: Path) -> ArmRecipe:
        if not self.path:
            raise ArmError("path is empty; give the URDF or SDFormat file of the arm")
        path = Path(self.path)
        if not path.is_absolute():
            path = base / path
        return ArmFile(str(path), tuple(self.coulomb_friction), self.gravity)


@dataclass
class RobotConfig:
    """A real arm from ``example-robot-data`` (``arm: !RobotConfig {name: ur5}``): ur5, panda,
    xarm7, kinova or z1, its base welded, gripper locked, one actuator per joint, the URDF's
    limits (see :mod:`sot2_drake.systems.robots` for what is taken, dropped or missing)."""

    name: str = ""
    """The robot: ur5, panda, xarm7, kinova or z1; required."""
    coulomb_friction: list[float] = field(default_factory=list)
    """λ per joint (N·m, one value or one per joint); empty: the URDF's joint friction."""
    gravity: float = 9.81
    """g (m/s²)."""
    rotor_inertia: list[float] = field(default_factory=list)
    """Reflected rotor inertia per joint (kg·m², one value or one per joint); empty: the
    URDF's (none of the five arms has one: 0). The documented value of each arm, with its
    source, is ``RobotSpec.rotor_inertia`` (what ``diagrams/robots/*.yaml`` set)."""

    def recipe(self, base: Path) -> ArmRecipe:
        return Robot(self.name, tuple(self.coulomb_friction), self.gravity,
                     tuple(self.rotor_inertia))


ArmConfig = PaperArmConfig | SerialChainConfig | ArmFileConfig | RobotConfig


@dataclass
class ReferenceConfig:
    """Per-joint sinusoids q_d = amplitude sin(angular_frequency t + phase) + offset (rad, s)."""

    amplitude: list[float] = field(default_factory=lambda: [1.0])
    """a_i (rad), one value (every joint) or one per joint."""
    angular_frequency: list[float] = field(default_factory=lambda: [1.0])
    """ω_i (rad/s)."""
    phase: list[float] = field(default_factory=lambda: [0.0])
    """φ_i (rad)."""
    offset: list[float] = field(default_factory=lambda: [0.0])
    """o_i (rad)."""

    def check(self) -> None:
        """Nothing to check before the arm's joint count is known (sizes: when built)."""

    def system(self, num_joints: int) -> SinusoidReference:
        return SinusoidReference(
            num_joints,
            amplitude=self.amplitude,
            angular_frequency=self.angular_frequency,
            phase=self.phase,
            offset=self.offset,
        )


@dataclass
class MinimumJerkConfig:
    """Minimum-jerk point-to-point moves (``reference: !MinimumJerkConfig {...}``).

    Rests at ``waypoints[0]`` for ``dwell[0]``, moves to ``waypoints[1]`` in ``durations[0]``
    (the quintic 10τ³ − 15τ⁴ + 6τ⁵), rests ``dwell[1]``, …, and rests at the last waypoint
    forever (the run's ``duration`` may be longer than the moves). See
    :class:`~sot2_drake.systems.reference.MinimumJerkReference`.
    """

    waypoints: list[list[float]] = field(default_factory=lambda: [[0.0], [1.0]])
    """q_0 … q_K (rad), at least 2; each one value (every joint) or one per joint."""
    durations: list[float] = field(default_factory=lambda: [2.0])
    """T_1 … T_K (s, > 0), one per move."""
    dwell: list[float] = field(default_factory=lambda: [0.5])
    """Rest at each waypoint (s, >= 0) before the next move: one value, or one per waypoint."""

    def check(self) -> None:
        """``ValueError`` naming the field (sizes against the joints: when built)."""
        minimum_jerk_schedule(self.waypoints, self.durations, self.dwell)

    def system(self, num_joints: int) -> MinimumJerkReference:
        return MinimumJerkReference(num_joints, self.waypoints, self.durations, self.dwell)


AnyReferenceConfig = ReferenceConfig | MinimumJerkConfig
"""``reference:``: an untagged mapping is the sinusoid (the first member)."""


@dataclass
class InitialStateConfig:
    """The arm's state at t = 0: on the reference, or the given positions and velocities."""

    on_reference: bool = True
    """Start on the reference, q = q_d(0), q̇ = q̇_d(0); false: ``positions``, ``velocities``."""
    positions: list[float] = field(default_factory=list)
    """q(0) (rad), one value or one per joint; empty: 0 (with on_reference false)."""
    velocities: list[float] = field(default_factory=list)
    """q̇(0) (rad/s), one value or one per joint; empty: 0 (with on_reference false)."""


@dataclass
class UniformNoiseConfig:
    """A joint-torque disturbance U[low, high] per joint, resampled every control period.

    ``sign`` is how the sample enters the joint torque: -1 subtracts it (the paper's λ sits on
    the left of (15), opposing τ), +1 adds it.
    """

    enabled: bool = False
    """Whether the disturbance is applied."""
    low: list[float] = field(default_factory=lambda: [0.0])
    """Lower bound of U[low, high] (N·m), one value or one per joint."""
    high: list[float] = field(default_factory=lambda: [10.0])
    """Upper bound of U[low, high] (N·m), one value or one per joint."""
    sign: float = -1.0
    """-1: the sample is subtracted from the joint torque; +1: added."""


@dataclass
class MeasurementNoiseConfig:
    """Gaussian noise on the state the controllers see (std per joint; 0 = none)."""

    position_std: list[float] = field(default_factory=lambda: [0.0])
    """Std of the noise on q (rad), one value or one per joint."""
    velocity_std: list[float] = field(default_factory=lambda: [0.0])
    """Std of the noise on q̇ (rad/s), one value or one per joint."""


@dataclass
class DisturbancesConfig:
    """The experiments' disturbances (Section 5; docs/equations.md, 'The experiments');
    everything off by default.

    By default base jitter and signal interference both subtract from the torque (they "push
    the same way", the reading of 5.2 on that page), so their means add up to 10 N·m instead of
    cancelling.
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
    """Noise on the state the controllers see (the plant's state is exact)."""


@dataclass
class MetricsConfig:
    """How the logged error is summarised."""

    transient: float = 2.0
    """RMSE 'after transient' uses t >= transient (s)."""
    divergence_bound: float = 2.0 * math.pi
    """A run stops as diverged when |e_i| exceeds this on a joint (rad) or e is not finite;
    .inf disables the check."""


@dataclass
class PayloadConfig:
    """A point mass at the arm's tip that only the simulated plant carries (no controller's
    model has it): a body welded to the last link (the child of the last moving joint)."""

    mass: float = 0.0
    """kg; 0 = no payload."""
    offset: list[float] = field(default_factory=list)
    """[x, y, z] in the last link's frame (m); empty: the link's end (``length`` along its +x)
    for the generated arms (paper arm, serial chain), the frame's origin for an arm file."""
    t_on: float = 0.0
    """s; 0 = carried from the start, > 0 = picked up at t_on (the sample logged at t_on still
    sees the bare arm)."""


@dataclass
class PlantUncertaintyConfig:
    """What the simulated arm has and the controllers do not know of (nothing by default)."""

    payload: PayloadConfig = field(default_factory=PayloadConfig)
    """A point mass at the tip that only the simulated arm carries."""
    viscous_friction: list[float] = field(default_factory=list)
    """b per joint (N·m·s/rad, one value or one per joint): the joint force −b q̇ on the
    plant; empty (or all 0) = none."""

    def check(self) -> None:
        """``ValueError`` naming the field (the per-joint sizes: when built)."""
        self.payload_model()
        for value in self.viscous_friction:
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"viscous_friction must be finite and >= 0, got {value}")

    def payload_model(self) -> Payload | None:
        """The :class:`~sot2_drake.systems.plant_uncertainty.Payload`, or None (mass 0)."""
        config = self.payload
        if not (math.isfinite(config.mass) and config.mass >= 0.0):
            raise ValueError(f"payload.mass must be finite and >= 0 (0 = none), got {config.mass}")
        if config.mass == 0.0:
            return None
        if config.offset and len(config.offset) != 3:
            raise ValueError(f"payload.offset must be [x, y, z] (m), got {config.offset}")
        return Payload(config.mass, tuple(config.offset) if config.offset else None, config.t_on)

    @property
    def has_viscous_friction(self) -> bool:
        return any(value != 0.0 for value in self.viscous_friction)


@dataclass
class LoggingConfig:
    """Which signals the VectorLogSinks log and how often (see
    :mod:`sot2_drake.scenario.loggers`); by default every signal, once per control period."""

    period: float = 0.0
    """Sample period of every VectorLogSink (s, >= 0): a whole number of control periods;
    0 = the control period. The metrics (RMSE, max |e|, saturated fraction, rule counts) are
    over the logged samples."""
    signals: list[str] = field(default_factory=list)
    """The signals to log, by name (``[tracking_error, num_rules]``); empty = every signal of
    the diagram. ``tracking_error`` is always logged (the metrics read it); a name this diagram
    lacks (``num_rules`` of ``smc``) is skipped, a name that is no signal at all (the project's
    are listed in ``sot2_drake.scenario.loggers.LOG_SIGNALS``) is an error naming it. Fewer
    loggers cost less: each samples and copies its signal every period."""
    model_residual: bool = False
    """Also log ``model_residual`` (the torque the controllers' model misses, N·m, see
    :class:`~sot2_drake.systems.model_residual.ModelResidual`) and ``acceleration`` (the
    plant's q̈, rad/s²). Exact for a continuous plant; with ``plant_time_step`` > 0 the q̈ is
    the step's (v_next − v)/h, and the residual only approximate."""
    mode: str = "auto"
    """``full``: the loggers keep every sample and the metrics are computed from them.
    ``metrics``: the metrics are kept as running sums per window (a ``MetricsSink``: the same
    numbers, to summation round-off) and the loggers are decimated to at most
    ``max_samples`` samples each, so a run's memory does not grow with its length.
    ``auto``: ``full`` up to ``auto_threshold`` simulated seconds, ``metrics`` beyond."""
    auto_threshold: float = 60.0
    """The longest run (simulated s) that ``mode: auto`` logs in full."""
    max_samples: int = 20000
    """With ``mode: metrics``, the most samples each logger keeps: its period is the
    smallest whole number of logging periods that keeps the run within it."""

    def check(self) -> None:
        """ValueError naming a bad ``mode``, ``auto_threshold`` or ``max_samples``."""
        if self.mode not in LOGGING_MODES:
            raise ValueError(f"mode must be one of {list(LOGGING_MODES)}, got {self.mode!r}")
        if not (self.auto_threshold >= 0.0):
            raise ValueError(f"auto_threshold must be >= 0, got {self.auto_threshold}")
        if isinstance(self.max_samples, bool) or self.max_samples < 2:
            raise ValueError(f"max_samples must be an integer >= 2, got {self.max_samples}")

    def streams(self, duration: float) -> bool:
        """Whether a run of ``duration`` s keeps its metrics as running sums (mode
        ``metrics``, or ``auto`` past ``auto_threshold``)."""
        return self.mode == "metrics" or (self.mode == "auto" and duration > self.auto_threshold)


LOGGING_MODES: tuple[str, ...] = ("auto", "full", "metrics")
"""The values of ``logging.mode``."""


def default_simulator_config() -> SimulatorConfig:
    """Third-order Runge–Kutta with a fixed 1 ms step (the control period of the paper's runs).

    A fixed step that divides the control period never straddles a zero-order-hold switch; with
    error control (accuracy 1e-6) the RMSE of ``diagrams/smc_sine.yaml`` changes by < 2e-6 rad
    and the run is ~20 % slower.
    """
    return SimulatorConfig(
        integration_scheme="runge_kutta3", max_step_size=0.001, use_error_control=False
    )
