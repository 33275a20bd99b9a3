"""The one place where a scenario becomes a Drake Diagram, and where it is simulated.

:func:`build_diagram` wires a :class:`~sot2_drake.scenario.schema.Scenario` with named
``VectorLogSink`` s; :func:`simulate` runs it and returns the logs and the metrics;
:func:`add_loop_side` builds one half of the loop for the co-simulation.

The diagram (as drawn for the paper's scenarios in ``diagrams/*.svg``)::

    reference ──► controller ──► generalized_force ──► [torque path] ──► plant.actuation
        (desired_state,   ▲                                                   │
         desired_accel.)  └──────────── plant.state (estimated_state) ◄───────┘
    plant.applied_generalized_force ◄── Adder ◄── Coulomb friction (+ disturbances)

Controllers are registered by name in :data:`CONTROLLERS`; each is a function that adds its
systems to the builder and returns its torque port and its diagnostic ports.
"""
import gc
import math
import time
from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import Adder, Gain, MatrixGain, VectorLogSink

from sot2_drake.core.checks import (
    ScenarioError,
    per_joint,
)
from sot2_drake.scenario.divergence import divergence_monitor
from sot2_drake.scenario.information import AddedController, add_controller
from sot2_drake.scenario.learned_memory import MemorySource, final_memory, warm_start
from sot2_drake.scenario.loggers import (
    add_loggers,
    add_metrics_sink,
    decimated_period,
    select_signals,
)
from sot2_drake.scenario.plant_config import UniformNoiseConfig
from sot2_drake.scenario.plant_side import (
    Action,
    add_arm_status,
    add_driver,
    add_plant_side_outputs,
    add_viscous_friction,
    run_segments,
    simulated_recipe,
)
from sot2_drake.scenario.run_metrics import (  # RunResult, run_header: this module's, as before
    RunResult,
    from_logs,
    from_sums,
    run_header,  # noqa: F401
)
from sot2_drake.scenario.schema import Scenario, first_line
from sot2_drake.systems.arm import (
    ArmRecipe,
    add_arm,
    coulomb_friction_vector,
    make_arm_plant,
)
from sot2_drake.systems.disturbances import (
    ControlOutage,
    MeasurementNoise,
    UniformTorqueNoise,
    add_command_delay,
)
from sot2_drake.systems.friction import CoulombFriction
from sot2_drake.systems.kernels import CompileWatch
from sot2_drake.systems.metrics_sink import MetricsSink
from sot2_drake.systems.reference import Reference
from sot2_drake.systems.registry import Section
from sot2_drake.systems.smc import latch_initial_samples

# --------------------------------------------------------------------------------------------
# Building


@dataclass
class BuiltDiagram:
    """A built scenario: the diagram, its plant and reference, and the loggers by name."""

    scenario: Scenario
    diagram: Diagram
    plant: MultibodyPlant
    reference: Reference
    loggers: dict[str, VectorLogSink]
    tracking_error: OutputPort | None = None
    """[e; ė] = desired − measured plant state (what the divergence monitor watches)."""
    switches: list[tuple[float, Action]] = field(default_factory=list)
    """(time, action) on the root context between AdvanceTo calls (a payload's pick-up)."""
    metrics_sink: MetricsSink | None = None
    """The running sums of the metrics (``logging.mode`` metrics, or auto past its
    threshold); None: the metrics are computed from the full logs."""
    log_period: float = 0.0
    """The loggers' sample period (s): the logging period, or the decimated one when
    :attr:`metrics_sink` keeps the metrics."""
    compile_seconds: float = 0.0
    """Seconds numba spent compiling kernels while the diagram was built."""
    controller: "AddedController | None" = None
    """The controller's systems and the ports they may read (checked when built)."""

    @property
    def num_joints(self) -> int:
        return self.plant.num_velocities()

    @property
    def streamed(self) -> bool:
        """Whether the metrics come from :attr:`metrics_sink` (the logs are decimated)."""
        return self.metrics_sink is not None

    def initial_state(self) -> np.ndarray:
        """[q(0), q̇(0)] as the scenario states it."""
        return _initial_state(self.scenario, self.reference, self.num_joints)


def build_diagram(scenario: Scenario, logs: Collection[str] | None = None) -> BuiltDiagram:
    """Wires ``scenario`` into a Diagram with named loggers (the only wiring in the project).

    ``logs`` names the signals to log (:data:`~sot2_drake.scenario.loggers.LOG_SIGNALS`;
    ``tracking_error`` always is), in place of ``logging.signals``; None: the scenario's
    ``logging.signals``, and when that is empty every signal. See
    :mod:`~sot2_drake.scenario.loggers`. When ``logging.mode`` streams (``metrics``, or
    ``auto`` past ``logging.auto_threshold``), a ``MetricsSink`` keeps the metrics and the
    loggers are decimated (:func:`~sot2_drake.scenario.loggers.decimated_period`).

    A kernel numba compiles here (a cold cache: the first run after an install) is announced
    on stderr, one line per kernel module (:class:`~sot2_drake.systems.kernels.CompileWatch`).
    """
    with CompileWatch() as watch:
        built = _build_diagram(scenario, logs)
    if watch.compiled:
        watch.announce(watch.summary())
    built.compile_seconds = watch.seconds
    return built


def _build_diagram(scenario: Scenario, logs: Collection[str] | None) -> BuiltDiagram:
    source = scenario.source or "<scenario>"
    builder = DiagramBuilder()
    recipe, plant, _ = _add_plant(builder, scenario)
    n = plant.num_velocities()
    reference = builder.AddSystem(_make_reference(scenario, n))
    arm = _add_arm_forces(builder, scenario, recipe, plant)
    disturbance_signals = arm.signals
    wiring, controller = add_controller(builder, scenario, recipe, plant, arm.estimated_state,
                                         reference)
    with Section(source, "disturbances"):
        command = _add_torque_path(builder, controller.sent, scenario, n,
                                   disturbance_signals)
    status = []  # the arm's status, where a controller reads it
    if controller.ports.reported_torque_inputs:
        status.append(add_arm_status(builder, command, scenario.disturbances.outage_until,
                                     scenario.control_period))
    for port in controller.ports.reported_torque_inputs:
        builder.Connect(status[0], port)
    actuation = _connect_actuation(builder, plant, add_driver(builder, scenario, recipe, plant,
                                                              command))
    applied = _connect_applied_forces(builder, plant, arm.applied_forces)
    plant_side = add_plant_side_outputs(builder, scenario, recipe, plant, applied)

    error = builder.AddNamedSystem("tracking_error", Adder(2, 2 * n))
    negate = builder.AddNamedSystem("negate_state", Gain(-1.0, 2 * n))
    builder.Connect(plant.get_state_output_port(), negate.get_input_port())
    builder.Connect(negate.get_output_port(), error.get_input_port(0))
    builder.Connect(wiring.desired_state, error.get_input_port(1))

    signals = {
        "state": plant.get_state_output_port(),
        "desired_state": wiring.desired_state,
        "tracking_error": error.get_output_port(),
        "controller_torque": controller.ports.generalized_force,
        "actuation": actuation,
        **controller.ports.diagnostics,
        **disturbance_signals,
        **plant_side.signals,
    }
    if logs is None:
        wanted, where = scenario.logging.signals or None, f"{source}: logging.signals"
    else:
        wanted, where = logs, f"{source}: logs"
    selected = select_signals(signals, wanted, where)
    period = scenario.logging.period or scenario.control_period
    sink, log_period = None, period
    if scenario.logging.streams(scenario.duration):
        sink = add_metrics_sink(builder, selected, n, period, scenario.metrics.transient,
                                plant.GetEffortUpperLimits())
        log_period = decimated_period(period, scenario.duration, scenario.logging.max_samples)
    loggers = add_loggers(builder, selected, log_period)
    diagram = builder.Build()
    diagram.set_name(scenario.name or "sot2_drake")
    controller.check(diagram, *status)
    return BuiltDiagram(scenario, diagram, plant, reference, loggers, error.get_output_port(),
                        plant_side.switches, sink, log_period, controller=controller)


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
    reference: Reference
    """The scenario's reference (added to the builder on the controller side only)."""
    signals: dict[str, OutputPort]
    plant: MultibodyPlant | None = None
    """The simulated plant (arm side only)."""
    scene_graph: SceneGraph | None = None
    """The plant's SceneGraph (arm side only), for visualization."""
    switches: list[tuple[float, Action]] = field(default_factory=list)
    """(time, action) on the root context between AdvanceTo calls (arm side: a payload)."""
    controller: "AddedController | None" = None
    """The controller's systems and what they may read (controller side only)."""

    def initial_state(self) -> np.ndarray:
        """[q(0), q̇(0)] as the scenario states it."""
        return _initial_state(self.scenario, self.reference, self.num_joints)


def add_loop_side(
    builder: DiagramBuilder, scenario: Scenario, side: str, port: OutputPort,
    reported_torque: OutputPort | None = None,
) -> LoopSide:
    """Adds one side of ``scenario``'s loop to ``builder``, wired as :func:`build_diagram` does.

    The loop is cut where the controller reads the arm (``estimated_state``) and where the
    torque reaches the arm. ``side = "arm"``: the plant (with its SceneGraph), its Coulomb
    friction, base jitter and measurement noise; ``port`` is the joint-order torque to apply
    (it goes to ``actuation`` through the actuator map). ``side = "controller"``: the
    reference, the controller and its torque path (signal interference, command delay) but no
    outage gate, which the caller realizes by not sending commands; ``port`` is the arm's
    ``estimated_state`` and ``reported_torque`` (optional) the torque the arm's status reports
    applied (what the compensator's ``reported_torque`` reads). The caller bridges the two
    sides (e.g. over LCM) and, once the diagram is built, checks what the controller reads
    with ``side.controller.check(diagram)``. Use
    :func:`arm_joint_count` to size ``port`` before calling.
    """
    source = scenario.source or "<scenario>"
    if side == "arm":
        recipe, plant, scene_graph = _add_plant(builder, scenario)
        n = plant.num_velocities()
        arm = _add_arm_forces(builder, scenario, recipe, plant)
        actuation = _connect_actuation(builder, plant,
                                       add_driver(builder, scenario, recipe, plant, port))
        applied = _connect_applied_forces(builder, plant, arm.applied_forces)
        plant_side = add_plant_side_outputs(builder, scenario, recipe, plant, applied)
        signals = {
            "state": plant.get_state_output_port(),
            "estimated_state": arm.estimated_state,
            "actuation": actuation,
            **arm.signals,
            **plant_side.signals,
        }
        return LoopSide(scenario, recipe, n, _make_reference(scenario, n), signals, plant,
                        scene_graph, plant_side.switches)
    if side == "controller":
        with Section(source, "arm"):
            recipe = scenario.arm.recipe(scenario.base_directory)
            model = make_arm_plant(recipe, scenario.plant_time_step)
        n = model.num_velocities()
        reference = builder.AddSystem(_make_reference(scenario, n))
        wiring, controller = add_controller(builder, scenario, recipe, model, port, reference)
        interference: dict[str, OutputPort] = {}
        with Section(source, "disturbances"):
            command = _add_torque_path(builder, controller.sent, scenario,
                                       n, interference, outage=False)
        if reported_torque is not None:
            for input_port in controller.ports.reported_torque_inputs:
                builder.Connect(reported_torque, input_port)
            controller.readable.append(reported_torque)
        signals = {
            "desired_state": wiring.desired_state,
            "controller_torque": controller.ports.generalized_force,
            "command": command,
            **controller.ports.diagnostics,
            **interference,
        }
        return LoopSide(scenario, recipe, n, reference, signals, controller=controller)
    raise ValueError(f"side must be 'arm' or 'controller', got {side!r}")


def arm_joint_count(scenario: Scenario) -> int:
    """The number of joints of ``scenario``'s arm (builds a standalone plant of it)."""
    with Section(scenario.source or "<scenario>", "arm"):
        recipe = scenario.arm.recipe(scenario.base_directory)
        return make_arm_plant(recipe, scenario.plant_time_step).num_velocities()


def _initial_state(scenario: Scenario, reference: Reference, n: int) -> np.ndarray:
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
        plant, scene_graph = add_arm(
            builder, simulated_recipe(scenario, recipe), scenario.plant_time_step
        )
    return recipe, plant, scene_graph


def _make_reference(scenario: Scenario, n: int) -> Reference:
    """The scenario's reference trajectory for ``n`` joints (not yet added to a builder)."""
    with Section(scenario.source or "<scenario>", "reference"):
        return scenario.reference.system(n)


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
    viscous = add_viscous_friction(builder, scenario, plant)
    if viscous is not None:
        applied_forces.append(viscous)
        disturbance_signals["viscous_friction"] = viscous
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
    """Controller torque → + signal interference → command delay → outage gate (Section 5;
    docs/equations.md, 'The experiments').

    The delay comes before the gate, so after the outage the plant gets exactly the delayed
    command u(t − Nh) and nothing at all before it (the §5.4 wording). ``outage=False`` leaves
    the gate out (co-simulation: the controller side sends nothing during the outage) and the
    period of ``driver.command_at_next_status`` (the link has it).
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
    # in process the arm side also has the period a driver takes to apply a command
    delay = config.command_delay_periods + int(outage and scenario.driver.command_at_next_status)
    torque = add_command_delay(builder, torque, delay, period, name="command_delay")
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
) -> OutputPort:
    """Sums every joint-space force (friction, disturbances) into applied_generalized_force;
    returns the port that feeds it."""
    if len(forces) == 1:
        builder.Connect(forces[0], plant.get_applied_generalized_force_input_port())
        return forces[0]
    total = builder.AddNamedSystem(
        "applied_forces", Adder(len(forces), plant.num_velocities())
    )
    for index, port in enumerate(forces):
        builder.Connect(port, total.get_input_port(index))
    builder.Connect(total.get_output_port(), plant.get_applied_generalized_force_input_port())
    return total.get_output_port()


# --------------------------------------------------------------------------------------------
# Simulating


class SimulationError(RuntimeError):
    """The simulation failed (diverged, non-finite state); the message says when."""


def simulate(
    scenario: Scenario, built: BuiltDiagram | None = None, logs: Collection[str] | None = None,
    *, initial_memory: MemorySource = None,
) -> RunResult:
    """Builds (unless given) and simulates ``scenario``; returns its logs and metrics.

    A run whose position error leaves ±``metrics.divergence_bound`` or becomes non-finite is
    stopped there and returned with ``status == "diverged"``, the time and the reason, and no
    metrics: a diverged run is a result, not a number; so is one whose torque became NaN
    between two checks (Drake's "Detected NaN" at the plant's input). Any other failure inside
    Drake raises :class:`SimulationError`. ``logs``: the signals to log, as
    :func:`build_diagram` takes them (only when it builds; ``built`` has its loggers already).

    The wall time (and so the real-time factor) is that of the simulation alone: it starts
    after the diagram is built, the simulator initialized and every discrete update evaluated
    once on a copy of the context (what a compiled kernel still compiles on its first call
    compiles then), and any time numba still spends compiling inside the run is taken out
    (:attr:`RunResult.compile_time_s` has it all).

    ``initial_memory`` (a file, or a ``LearnedMemory``) warm-starts the compensator, refused
    when made for another arm or configuration; ``RunResult.memory`` is the memory the run
    ended with (:mod:`sot2_drake.scenario.learned_memory`).
    """
    if built is not None and logs is not None:
        raise ValueError("simulate: pass logs to build_diagram when passing built")
    built = built or build_diagram(scenario, logs)
    diagram, plant = built.diagram, built.plant
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
    plant.SetPositionsAndVelocities(
        plant.GetMyMutableContextFromRoot(context), built.initial_state()
    )
    latch_initial_samples(diagram, context)  # a Drake-systems SMC's holds start at τ(x(0))
    arm = warm_start(scenario, diagram, plant, context, initial_memory)
    diverged: list[tuple[float, str]] = []
    bound = scenario.metrics.divergence_bound
    if built.tracking_error is not None and bound != math.inf:
        simulator.set_monitor(divergence_monitor(context, diagram, plant, built.tracking_error,
                                                 bound, diverged))
    source = scenario.source or "<scenario>"
    # The diagram's objects, made once, leave the collector's generations for the run: a
    # collection during a controller update then walks only what the run itself allocates.
    gc.collect()
    gc.freeze()
    watch = CompileWatch()
    start, compiled_before = time.perf_counter(), 0.0
    try:
        with watch:
            simulator.Initialize()
            _first_updates(diagram, context)
            start = time.perf_counter()
            compiled_before = watch.seconds
            for until, action in run_segments(built.switches, scenario.duration):
                simulator.AdvanceTo(until)  # cut at a payload's pick-up (a parameter change)
                if diverged or action is None:
                    break
                action(context)
            wall = time.perf_counter() - start - (watch.seconds - compiled_before)
    except RuntimeError as error:
        if "Detected NaN" not in str(error):  # Drake's check of the plant's inputs
            raise SimulationError(
                f"{source}: simulation failed at t = {context.get_time():.4f} s: "
                f"{first_line(error)}"
            ) from None
        # a controller blew up between two monitor calls: diverged, as the monitor would say
        diverged.append((context.get_time(), f"a NaN reached the plant ({first_line(error)})"))
        wall = time.perf_counter() - start - (watch.seconds - compiled_before)
    finally:
        gc.unfreeze()
    if watch.compiled:
        watch.announce(watch.summary())
    timing = {"log_period": built.log_period or scenario.logging.period
              or scenario.control_period, "streamed": built.streamed,
              "compile_time_s": built.compile_seconds + watch.seconds}
    logs = {}
    for name, logger in built.loggers.items():
        log = logger.FindLog(context)
        logs[name] = (log.sample_times().copy(), log.data().copy())
    transient, ended = scenario.metrics.transient, bool(diverged)
    outcome = (from_sums(plant, built.metrics_sink, context, transient, ended)
               if built.metrics_sink is not None else from_logs(plant, logs, transient, ended))
    extra = {**timing, "rules": outcome.rules,
             "memory": final_memory(scenario, diagram, context, arm),
             "rate_limited_periods": _rate_limited_periods(diagram, context)}
    if diverged:
        when, reason = diverged[0]
        return RunResult(scenario, logs, None, wall, "diverged", when, reason,
                         outcome.saturated, **extra)
    if outcome.not_finite_at is not None:
        return RunResult(scenario, logs, None, wall, "diverged", outcome.not_finite_at,
                         "the logged error is not finite", outcome.saturated, **extra)
    return RunResult(scenario, logs, outcome.metrics, wall, saturated_fraction=outcome.saturated,
                     **extra)


def _rate_limited_periods(diagram: Diagram, context: Context) -> int | None:
    """The controller's rate limiter's count of clipped periods at the run's end, or None."""
    if not diagram.HasSubsystemNamed("torque_rate_limiter"):
        return None
    limiter = diagram.GetSubsystemByName("torque_rate_limiter")
    local = limiter.GetMyContextFromRoot(context)
    return int(limiter.GetOutputPort("limited_periods").Eval(local)[0])


def _first_updates(diagram: Diagram, context: Context) -> None:
    """Evaluates the diagram's periodic discrete update once on a copy of ``context`` (the
    run is not changed), so that a kernel compiled on its first call with the types Drake
    passes it compiles here, before the run's clock starts. A diagram whose periodic discrete
    updates do not share one period is left alone (its kernels compile in the run, and the
    compile time is taken out of the wall time all the same)."""
    try:
        diagram.EvalUniquePeriodicDiscreteUpdate(context.Clone())
    except RuntimeError:
        pass
