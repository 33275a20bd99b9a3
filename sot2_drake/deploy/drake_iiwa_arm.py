"""The arm side as Drake's own simulated iiwa driver stack (``--arm-side drake-iiwa``).

The scenario's plant (its Coulomb friction and disturbances, :func:`add_loop_side`'s arm side)
driven by ``pydrake.manipulation.BuildIiwaControl`` with ``IiwaDriver(control_mode=
"torque_only")`` and the driver's own model as ``controller_plant`` (the arm's nominal
description, masses × ``driver.gravity_mass_scale``), on a ``DrakeLcm`` pumped by an
``LcmInterfaceSystem``, as ``examples/hardware_sim`` runs it. What that stack does (Drake's
``build_iiwa_control.cc``, ``sim_iiwa_driver.cc``, ``iiwa_command_receiver.cc``,
``iiwa_status_sender.cc``):

- ``IIWA_STATUS`` every ``kIiwaLcmStatusPeriod`` = 5 ms (a periodic publish event at t = 0,
  5 ms, …; ``utime`` = ⌊t·1e6⌋, the simulator's clock), measured positions and velocities =
  the plant's state at t_k; ``joint_torque_commanded`` = −(τ_cmd + G(q)) after the
  saturation (the sign is *negative* w.r.t. manipulation/README's conventions, as Drake's own
  comment says): never zero, so a compensator's outage check does not fire.
- ``IIWA_COMMAND``: an ``LcmSubscriberSystem`` keeps the newest message; the receiver outputs
  its torques (zero while none came, or when ``num_torques`` = 0) — no latch at the status,
  no filter, no timeout: the command is applied from the first simulator step after it arrived.
- torque only: actuation = saturate(τ_cmd + G(q), ± the driver model's effort limits), G from
  ``InverseDynamics`` in gravity-compensation mode on the driver's model, of the plant's state
  at every evaluation (continuous, as ``driver.compensates_gravity`` models it in process).
  ``ext_joint_filter_tau`` low-pass filters only the *external* (contact) torque it reports,
  never the command.

So the command answering the status of t_k is applied from t_k itself when it arrived before
the simulator's poll at t_k: the Simulator pauses for real time at the top of each step, then
polls LCM, then integrates, then publishes, so the status of t_k leaves one integrator step
(1 ms with the scenario's default ``simulator``) ahead of the wall clock and a round trip
shorter than that lead is applied with no delay; a later one from the first step after it
arrived. With no delay the loop is the single diagram of the scenario with ``driver:
{compensates_gravity: true}`` and no ``command_at_next_status``: stepped in lockstep
(:func:`run_drake_iiwa_in_process`) the two agree to rounding (tested);
:meth:`DrakeIiwaArm.command_latencies` says how late each command was applied free-running.

Two ways to run it: :meth:`DrakeIiwaArm.run_realtime` free-running under the Simulator at
``target_realtime_rate`` 1 (hardware_sim's way, the two-process co-simulation), and
:meth:`DrakeIiwaArm.advance` one status period at a time (lockstep with a
:class:`~.controller_side.ControllerSide` on one ``memq://`` ``DrakeLcm``,
:func:`run_drake_iiwa_in_process`: deterministic, the tests). In lockstep the diagram has no
``LcmInterfaceSystem`` and the loop pumps the ``DrakeLcm`` between advances: the controller's
handler is Python's, and pydrake calls such a handler from an ``LcmInterfaceSystem`` inside
``AdvanceTo`` without the GIL (a crash under Python 3.13; :class:`DrakeIiwaArm`).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from sot2_drake.deploy.messages import summary_stats, tracking_summary
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import LoopSide, SimulationError, add_loop_side, arm_joint_count
from sot2_drake.systems.controller_model import ControllerModel

DRAKE_IIWA_STATUS_PERIOD = 0.005
"""Drake's ``kIiwaLcmStatusPeriod``: ``BuildIiwaControl`` publishes ``IIWA_STATUS`` every 5 ms
(whatever ``IiwaDriver.lcm_status_period`` says)."""
DRAKE_IIWA_STATUS_CHANNEL = "IIWA_STATUS"
DRAKE_IIWA_COMMAND_CHANNEL = "IIWA_COMMAND"
ARM_SIDES = ("lockstep", "drake-iiwa")
"""The arm sides of ``sot2-drake cosim --arm-side``: ours (``ArmSide``, paced each period)
and Drake's driver stack (:class:`DrakeIiwaArm`)."""


def drake_iiwa_problem(scenario: Scenario) -> str | None:
    """Why ``scenario`` cannot run on Drake's iiwa driver stack (one line), or None."""
    n = arm_joint_count(scenario)
    needs = []
    if n != 7:
        needs.append(f"a 7-joint arm (this one has {n})")
    if scenario.driver.messages != "iiwa":
        needs.append(f"driver.messages: iiwa (not {scenario.driver.messages})")
    if not math.isclose(scenario.control_period, DRAKE_IIWA_STATUS_PERIOD):
        needs.append(f"control_period: {DRAKE_IIWA_STATUS_PERIOD:g} (its status period; not "
                     f"{scenario.control_period:g})")
    if scenario.driver.gravity_mass_scale != 1.0:
        needs.append("driver.gravity_mass_scale: 1 (Drake's driver computes gravity from its "
                     "model plant's default masses)")
    if scenario.driver.torque_rate_limit:
        needs.append("no driver.torque_rate_limit (Drake's driver has none)")
    if scenario.disturbances.outage_until > 0.0:
        needs.append("no disturbances.outage_until (Drake's driver applies the last command "
                     "forever: no outage to model)")
    if scenario.disturbances.command_delay_periods:
        needs.append("no disturbances.command_delay_periods")
    if scenario.disturbances.signal_interference.enabled:
        needs.append("no disturbances.signal_interference")
    if not needs:
        return None
    return "--arm-side drake-iiwa needs " + ", ".join(needs)


class DrakeIiwaArm:
    """The scenario's plant under Drake's ``BuildIiwaControl`` (torque only) on ``lcm``.

    ``pumps_lcm``: an ``LcmInterfaceSystem`` in the diagram polls ``lcm`` at every step
    (free-running, hardware_sim's way). It calls ``lcm``'s handlers from inside
    ``Simulator.AdvanceTo``, which pydrake runs with the GIL released, so ``lcm`` must then
    carry no subscription of Python's (``DrakeLcm.Subscribe``): pydrake's handler wrapper
    builds its ``bytes`` before taking the GIL, which crashes Python 3.13 (drake 1.58; Python
    3.11 survived it by chance; ``examples/drake_lcm_python_handler_crash.py``). Without it
    (lockstep, :func:`run_drake_iiwa_in_process`) whoever steps the arm delivers the commands
    with ``lcm.HandleSubscriptions`` between :meth:`advance` calls, holding the GIL."""

    def __init__(self, scenario: Scenario, lcm: DrakeLcm, realtime: bool = False,
                 pumps_lcm: bool = True) -> None:
        problem = drake_iiwa_problem(scenario)
        if problem is not None:
            raise ValueError(problem)
        from pydrake.manipulation import BuildIiwaControl, IiwaDriver

        self.scenario, self.lcm = scenario, lcm
        self.status_channel = DRAKE_IIWA_STATUS_CHANNEL
        self.command_channel = DRAKE_IIWA_COMMAND_CHANNEL
        n = arm_joint_count(scenario)
        builder = DiagramBuilder()
        if pumps_lcm:
            builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
        # The plant and what acts on it besides the driver (friction, base jitter): the loop
        # side without our driver model (Drake's driver adds its own gravity) and with no
        # torque of ours on the whole-plant actuation port (MultibodyPlant sums it with the
        # arm instance's, which BuildIiwaControl connects).
        arm_scenario = dataclasses.replace(
            scenario, driver=dataclasses.replace(scenario.driver, compensates_gravity=False))
        zero = builder.AddNamedSystem("no_torque_of_ours", ConstantVectorSource(np.zeros(n)))
        self.side: LoopSide = add_loop_side(builder, arm_scenario, "arm",
                                            zero.get_output_port())
        plant = self.side.plant
        instance = plant.get_joint_actuator(plant.GetJointActuatorIndices()[0]).model_instance()
        # The driver's own model: the arm's nominal description.
        self._driver_model = ControllerModel(
            self.side.recipe, mass_scale=scenario.driver.gravity_mass_scale)
        # BuildIiwaControl keeps a bare reference to its controller_plant: it must outlive the
        # diagram (build_iiwa_control.h says so)
        self._driver_plant = self._driver_model.plant_and_context()[0]
        self._driver_config = IiwaDriver(control_mode="torque_only")
        BuildIiwaControl(builder, lcm, plant, instance, self._driver_config, self._driver_plant)
        name = plant.GetModelInstanceName(instance)
        driver = builder.GetSubsystemByName(name)
        signals = {"state": plant.get_state_output_port(),
                   "actuation": driver.GetOutputPort("torque_commanded"),
                   "tracking_error": self.side.signals.get("tracking_error")}
        period = scenario.logging.period or scenario.control_period
        self._loggers = {}
        for key, port in signals.items():
            if port is None:
                continue
            logger = LogVectorOutput(port, builder, period)
            logger.set_name(f"log_{key}")
            self._loggers[key] = logger
        # Which status each applied command answers, sampled every integrator step: the
        # command's utime (Drake's receiver outputs it) at the end of each step.
        receiver = builder.GetSubsystemByName(f"{name}_iiwa_command_receiver")
        step = scenario.simulator.max_step_size
        self._command_time = LogVectorOutput(receiver.GetOutputPort("time"), builder, step)
        self._command_time.set_name("log_command_time")
        self.diagram = builder.Build()
        self.diagram.set_name(f"{scenario.name or 'sot2_drake'}_drake_iiwa_arm")
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator, self.simulator)
        self.simulator.set_target_realtime_rate(1.0 if realtime else 0.0)
        self.context = self.simulator.get_mutable_context()
        from pydrake.common import RandomGenerator

        self.diagram.SetRandomContext(self.context, RandomGenerator(scenario.seed))
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(self.context),
                                        self.side.initial_state())
        samples = math.ceil(scenario.duration / period) + 2
        for logger in self._loggers.values():
            logger.FindMutableLog(self.context).Reserve(samples)
        self.wall_time_s = math.nan
        self.realtime_rate = math.nan
        self.simulator.Initialize()

    @property
    def time(self) -> float:
        return self.context.get_time()

    def advance(self, until: float) -> None:
        """Advances the arm's simulator to ``until`` (its status of that time published at
        the end, if one falls there)."""
        try:
            self.simulator.AdvanceTo(until)
        except RuntimeError as error:
            raise SimulationError(
                f"arm: simulation failed at t = {self.time:.4f} s: {str(error).splitlines()[0]}"
            ) from None

    def run_realtime(self) -> None:
        """Free-running for the scenario's duration at ``target_realtime_rate`` 1 (the
        status of the duration's end included)."""
        start = time.perf_counter()
        self.advance(self.scenario.duration)
        self.wall_time_s = time.perf_counter() - start
        self.realtime_rate = self.simulator.get_actual_realtime_rate()

    def logs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        logs = {}
        for key, logger in self._loggers.items():
            log = logger.FindLog(self.context)
            logs[key] = (log.sample_times().copy(), log.data().copy())
        return logs

    def command_latencies(self) -> np.ndarray:
        """For each command applied, from the status time it answers to the start of the
        first simulator step it was applied in (s): 0 when the command reached the driver
        before the simulator's poll at the status time."""
        log = self._command_time.FindLog(self.context)
        times, answered = log.sample_times(), log.data()[0]
        step = self.scenario.simulator.max_step_size
        first = {}
        for t, status in zip(times, answered, strict=True):
            if status > 0.0 and status not in first:  # 0: none yet, or the t = 0 answer
                first[status] = t - step
        return np.array([start - status for status, start in first.items()])

    def report(self) -> dict[str, object]:
        """Tracking (as the in-process run's), and the run's pace."""
        times, state = self.logs()["state"]
        if not np.all(np.isfinite(state)):
            raise SimulationError(
                f"{self.scenario.source or '<scenario>'}: the arm's state is not finite")
        return {"arm_side": "drake-iiwa",
                "tracking": tracking_summary(self.scenario, self.side, times, state),
                "wall_time_s": self.wall_time_s,
                "actual_realtime_rate": self.realtime_rate,
                "command_latency_ms": summary_stats(list(self.command_latencies()), 1e3),
                "commands_applied": int(self.command_latencies().size),
                "round_trip_ms": summary_stats([]), "messages_lost": 0,
                "commands_rejected": 0, "commands_accepted": None,
                "command_losses": []}


def run_drake_iiwa_in_process(scenario: Scenario) -> tuple[DrakeIiwaArm, object]:
    """Drake's driver stack and our controller in lockstep on one ``memq://`` ``DrakeLcm``:
    each status period the arm advances to t_k (its status of t_k published at the end), the
    controller answers it, and the arm's next advance applies the command from its first step
    after t_k on, exactly as when free-running with a round trip shorter than one step."""
    from sot2_drake.deploy.controller_side import ControllerSide
    from sot2_drake.deploy.transport import as_link

    lcm = DrakeLcm("memq://")
    # The controller listens before the arm's simulator initializes: that publishes the
    # status of t = 0.
    controller = ControllerSide(scenario, as_link(lcm), log=lambda message: None,
                                status_channel=DRAKE_IIWA_STATUS_CHANNEL,
                                command_channel=DRAKE_IIWA_COMMAND_CHANNEL)
    # The controller's handler is Python's: the arm's diagram must not poll this lcm from
    # inside AdvanceTo (DrakeIiwaArm's pumps_lcm); the loop delivers both ways here instead.
    arm = DrakeIiwaArm(scenario, lcm, pumps_lcm=False)
    h = scenario.control_period
    for k in range(round(scenario.duration / h)):
        arm.advance(k * h)
        lcm.HandleSubscriptions(0)  # the status of t_k, to the controller
        controller.step()
        # its command, to the driver's LcmSubscriberSystem: it updates from t_k on, in the
        # next advance's first step (as an LcmInterfaceSystem's poll there would deliver it)
        lcm.HandleSubscriptions(0)
    arm.advance(scenario.duration)
    return arm, controller


def run_drake_iiwa_arm(scenario: Scenario, args) -> int:
    """The arm process of ``--arm-side drake-iiwa``: Drake's driver stack free-running at
    real time on ``DrakeLcm(args.lcm)`` for the scenario's duration, then its report
    (``args.report``) and logs (``args.logs``, as the lockstep arm's). No SIGTERM handling:
    a terminated run leaves no logs."""

    from sot2_drake.deploy.messages import log_line, write_side_files

    arm = DrakeIiwaArm(scenario, DrakeLcm(args.lcm), realtime=True)
    log_line("arm", f"running {scenario.duration:g} s in real time: Drake's BuildIiwaControl "
                    f"(torque_only), {arm.status_channel} every "
                    f"{DRAKE_IIWA_STATUS_PERIOD * 1e3:g} ms, {arm.command_channel}, {args.lcm}")
    try:
        arm.run_realtime()
    except SimulationError as error:
        log_line("arm", f"error: {str(error).removeprefix('arm: ')}")
        return 1
    report = {**arm.report(), "realtime_factor": arm.realtime_rate}
    write_side_files(args.logs, arm.logs(), args.report, report)
    log_line("arm", f"done: {arm.wall_time_s:.2f} s wall for {scenario.duration:g} s "
                    f"(realtime rate {arm.realtime_rate:.3f})")
    return 0
