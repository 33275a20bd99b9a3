"""The arm side of the co-simulation: the simulated hardware (plant, friction, the
scenario's disturbances) publishing its status and applying the commands it receives."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.geometry import Meshcat
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import (
    DiagramBuilder,
)
from pydrake.systems.primitives import LogVectorOutput, Multiplexer, ZeroOrderHold

from sot2_drake.deploy.messages import (
    DEFAULT_COMMAND_TIMEOUT,
    TorqueCommandReceiver,
    log_line,
    longest,
    message_set,
    summary_stats,
    tracking_summary,
)
from sot2_drake.deploy.transport import LcmLink, UdpmLink, as_link
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import (
    LoopSide,
    SimulationError,
    add_loop_side,
    arm_joint_count,
)


class ArmSide:
    """The arm's diagram (plant, friction, disturbances, driver) and its simulator, on an LCM
    link (``lcm``: a ``DrakeLcm`` or an :class:`~.transport.LcmLink`).

    It speaks the scenario's ``driver.messages`` (:func:`~.messages.message_set`: the iiwa or
    the Panda set; the channels default to the set's). :meth:`step` advances one control
    period (latch, sample, integrate, publish the status); the caller paces the steps and
    delivers LCM messages in between (:meth:`poll`). The status is the diagram's sample (a
    ``ZeroOrderHold`` of [q, q̇, τ] at t_k), encoded by the set's ``encode_status``
    (:func:`~.messages.encode_status`, :func:`~.panda_messages.encode_panda_status`) and
    published after the step. The command channel has one subscriber, this side's own: it
    decodes each command, records its arrival (wall clock) against the status it echoes, for
    the round-trip latency, and keeps the newest one that decodes, which :meth:`step` sets on
    the diagram's command input (``lcmt_iiwa_command`` or ``lcmt_panda_command``), checked
    there by :class:`~.messages.TorqueCommandReceiver`. Bytes that do not decode are counted
    (``undecodable``) and never replace it. (No LCM systems: for a Python message type
    ``LcmSubscriberSystem`` deep-copies the message four times a period, ~75 µs, and
    ``LcmPublisherSystem`` serializes through Python too. Nor Drake's ``PandaStatusSender`` /
    ``PandaCommandReceiver``: the receiver takes the C++ message type, throws on a wrong
    joint count and aborts the process on a command of another control mode, and the
    sender stamps utime = ⌊t·1e6⌋, which is 1000999 at t = 1.001 s.)
    """

    def __init__(
        self,
        scenario: Scenario,
        lcm: DrakeLcm | LcmLink,
        command_timeout: float = DEFAULT_COMMAND_TIMEOUT,
        meshcat: Meshcat | None = None,
        log: Callable[[str], None] = lambda message: log_line("arm", message),
        status_channel: str | None = None,
        command_channel: str | None = None,
    ) -> None:
        self.scenario, self.link, self.log_line = scenario, as_link(lcm), log
        self.messages = messages = message_set(scenario.driver.messages)
        self.status_channel = status_channel or messages.status_channel
        self.command_channel = command_channel or messages.command_channel
        self.period = h = scenario.control_period
        self.sent: dict[int, float] = {}
        n = arm_joint_count(scenario)
        builder = DiagramBuilder()
        self.receiver = builder.AddNamedSystem(
            "command_receiver", TorqueCommandReceiver(n, h, command_timeout, messages)
        )
        builder.ExportInput(self.receiver.get_input_port(), messages.command_port)
        torque = self.receiver.GetOutputPort("generalized_force")
        self.side: LoopSide = add_loop_side(builder, scenario, "arm", torque)
        # The status sample [q, q̇, τ] at t_k (after the receiver's latch at t_k: τ is the
        # torque applied on [t_k, t_{k+1})), held until the next: compiled, no Python.
        stack = builder.AddNamedSystem("status_stack", Multiplexer([2 * n, n]))
        builder.Connect(self.side.signals["estimated_state"], stack.get_input_port(0))
        builder.Connect(torque, stack.get_input_port(1))
        sample = builder.AddNamedSystem("status_sample", ZeroOrderHold(h, 3 * n))
        builder.Connect(stack.get_output_port(), sample.get_input_port())
        builder.ExportOutput(sample.get_output_port(), "status_sample")
        self.visualizer = None
        if meshcat is not None:
            from sot2_drake.views.replay import add_meshcat_visualizer

            self.visualizer = add_meshcat_visualizer(builder, self.side.scene_graph, meshcat)
        signals = {**self.side.signals, "command_link": self.receiver.GetOutputPort("command_link")}
        period = scenario.logging.period or h
        self._loggers = {}
        for name, port in signals.items():
            logger = LogVectorOutput(port, builder, period)
            logger.set_name(f"log_{name}")
            self._loggers[name] = logger
        self.diagram = builder.Build()
        self.diagram.set_name(f"{scenario.name or 'sot2_drake'}_arm")
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator, self.simulator)
        self.context = self.simulator.get_mutable_context()
        self._sample = self.diagram.GetOutputPort("status_sample")
        self._command_input = self.diagram.GetInputPort(messages.command_port).FixValue(
            self.context, messages.command_type()
        )
        self._decode_command = messages.decode_command
        self._encode_status = messages.encode_status
        self._newest: object | None = None  # the newest command that decoded
        self.diagram.SetRandomContext(self.context, RandomGenerator(scenario.seed))
        plant = self.side.plant
        plant.SetPositionsAndVelocities(
            plant.GetMyMutableContextFromRoot(self.context), self.side.initial_state()
        )
        self._receiver_context = self.receiver.GetMyContextFromRoot(self.context)
        self._switches = sorted(self.side.switches, key=lambda switch: switch[0])
        self.k = 0
        self.arrived: dict[int, float] = {}
        self.commands_received = 0
        self.undecodable = 0
        self.late: list[float] = []
        self.steps: list[float] = []  # wall time of each step (latch to publish)
        self.steps_cpu: list[float] = []  # and its thread CPU time
        self.losses: list[dict[str, float]] = []
        self._lost = False
        self.link.subscribe(self.command_channel, self._on_command)
        # Room for every sample of the run: a log grows by doubling from 1000, and copying
        # a dozen 8000-sample logs took 1.5 ms inside one step (at k = 7999).
        samples = math.ceil(scenario.duration / period) + 2
        for logger in self._loggers.values():
            logger.FindMutableLog(self.context).Reserve(samples)
        if self.visualizer is not None:
            self.visualizer.StartRecording(set_transforms_while_recording=True)
        self.simulator.Initialize()

    @property
    def time(self) -> float:
        return self.context.get_time()

    def _on_command(self, data: bytes) -> None:
        now = self.link.arrival_time()
        self.commands_received += 1
        try:
            message = self._decode_command(data)
        except Exception:  # garbage bytes: counted; the newest command that decoded is kept
            self.undecodable += 1
            return
        self._newest = message
        tick = self.receiver.tick(message.utime)
        if tick in self.sent and tick not in self.arrived:
            self.arrived[tick] = now

    def poll(self, until: float | None = None, answered: int | None = None) -> None:
        """Delivers LCM messages: those waiting now, or all that arrive until wall ``until``
        (or, with ``answered`` = a tick, until the command answering that status arrived).

        On a :class:`~.transport.UdpmLink` it waits in the socket until a datagram arrives or
        ``until`` (µs resolution; ~1 µs late with the fine timer slack that the arm process
        sets, :func:`~.realtime.fine_timer_slack`, plus the wake-up), and a command's arrival
        time is the kernel's receive time (the link's ``timestamps``) or the wake-up. On a
        ``DrakeLcm`` (whole-millisecond waits) it sleeps 10 µs between polls instead (about
        15 µs with the fine timer slack; ~65 µs without), and stamps a command when handled.
        """
        link = self.link
        link.handle(0.0)
        if until is None:
            return
        precise = isinstance(link, UdpmLink)
        while (remaining := until - time.perf_counter()) > 0.0:
            if answered is not None and answered in self.arrived:
                return
            if precise:
                link.handle(remaining)
            elif remaining > 1.2e-3:
                link.handle(1e-3)  # returns as soon as a message arrives
            elif link.handle(0.0) == 0:
                time.sleep(min(remaining, 1e-5))

    def step(self) -> None:
        """One control period: latch the newest command, sample x(t_k) and the applied torque,
        integrate to t_{k+1}, publish the sample (the status of t_k, ``utime`` = t_k in µs)."""
        began, began_cpu = time.perf_counter(), time.thread_time()
        if self._newest is not None:
            self._command_input.GetMutableData().set_value(self._newest)
            self._newest = None
        target = (self.k + 1) * self.period
        try:
            while self._switches and self._switches[0][0] <= target:
                until, action = self._switches.pop(0)  # a payload's pick-up: as simulate does
                self.simulator.AdvanceTo(until)
                action(self.context)
            if self.time < target:
                self.simulator.AdvanceTo(target)
        except RuntimeError as error:
            raise SimulationError(
                f"arm: simulation failed at t = {self.time:.4f} s: {str(error).splitlines()[0]}"
            ) from None
        utime = round(self.k * self.period * 1e6)  # the sample's time t_k, as Drake's event
        sample = self._sample.Eval(self.context)
        if not np.isfinite(sample).all():
            raise SimulationError(
                f"arm: the state is not finite at t = {self.k * self.period:.4f} s "
                f"(q, q̇, τ = {np.array2string(np.asarray(sample), precision=3)})")
        status = self._encode_status(utime, sample)
        self.sent.setdefault(self.k, time.perf_counter())
        self.link.publish(self.status_channel, status)
        self.steps.append(time.perf_counter() - began)
        self.steps_cpu.append(time.thread_time() - began_cpu)
        self.k += 1
        self._watch_link()

    def _watch_link(self) -> None:
        link = self.receiver.link(self._receiver_context)
        if link.lost and not self._lost:
            self.losses.append(
                {"detected_at": float(link.lost_since), "last_command_at": float(link.last_time)}
            )
            self.log_line(
                f"t = {link.lost_since:.3f} s: no valid command for "
                f"{link.lost_since - link.last_time:.3f} s (timeout {self.receiver.timeout:g} s,"
                f" last accepted at t = {link.last_time:.3f} s): controller lost, applying zero "
                "torque (motors off)"
            )
        elif self._lost and not link.lost:
            self.losses[-1]["recovered_at"] = float(link.last_time)
            self.log_line(f"t = {self.time:.3f} s: valid commands again, control resumed")
        self._lost = bool(link.lost)

    def finish(self) -> None:
        if self.visualizer is not None:
            self.visualizer.StopRecording()
            self.visualizer.PublishRecording()

    def logs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        logs = {}
        for name, logger in self._loggers.items():
            log = logger.FindLog(self.context)
            logs[name] = (log.sample_times().copy(), log.data().copy())
        return logs

    def counts(self) -> dict[str, object]:
        """How many statuses went out and commands came in, accepted and rejected (what
        :meth:`report` says of the link, without the tracking)."""
        link = self.receiver.link(self._receiver_context)
        rejected = sum(int(getattr(link, f"rejected_{reason}"))
                       for reason in self.messages.rejection_reasons)
        return {"statuses_sent": len(self.sent), "commands_received": self.commands_received,
                "commands_accepted": int(link.accepted), "commands_rejected": rejected,
                "statuses_answered": len(self.arrived)}

    def report(self) -> dict[str, object]:
        """What the arm measured: tracking, link counts, losses, round trips, lost messages."""
        link = self.receiver.link(self._receiver_context)
        logs = self.logs()
        times, state = logs["state"]
        if not np.all(np.isfinite(state)):
            raise SimulationError(
                f"{self.scenario.source or '<scenario>'}: the arm's state is not finite"
            )
        answered = sorted(self.arrived)
        round_trips = [self.arrived[k] - self.sent[k] for k in answered]
        unanswered = []
        if answered:
            window = range(answered[0], answered[-1] + 1)
            unanswered = [k for k in window if k not in self.arrived]
        lost = len(unanswered)
        ticks = [k * self.period for k in range(len(self.steps))]
        times, torque = logs["actuation"]
        after_loss = None  # max |τ| while the link was lost (from detection to recovery)
        if self.losses:
            mask = np.zeros(times.shape, dtype=bool)
            for loss in self.losses:
                mask |= (times > loss["detected_at"] + 0.5 * self.period) & (
                    times < loss.get("recovered_at", math.inf) - 0.5 * self.period)
            after_loss = float(np.max(np.abs(torque[:, mask]))) if np.any(mask) else 0.0
        rejected = {reason: int(getattr(link, f"rejected_{reason}")) for reason in
                    self.messages.rejection_reasons}
        return {
            "tracking": tracking_summary(self.scenario, self.side, *logs["state"]),
            "statuses_sent": len(self.sent),
            "commands_received": self.commands_received,
            "commands_accepted": int(link.accepted),
            "commands_rejected": sum(rejected.values()),
            "commands_rejected_by_reason": rejected,
            "commands_undecodable": self.undecodable,
            "first_command_applied_at": None if math.isnan(link.first_time)
            else float(link.first_time),
            "command_timeout": self.receiver.timeout,
            "command_losses": self.losses,
            "max_abs_torque_after_loss": after_loss,
            "round_trip_ms": summary_stats(round_trips, 1e3),
            "statuses_answered": len(answered),
            "messages_lost": lost,
            "step_late_ms": summary_stats(self.late, 1e3),
            "step_ms": summary_stats(self.steps, 1e3),
            "step_cpu_ms": summary_stats(self.steps_cpu, 1e3),
            # (a SIGTERM between a step's lateness and its end: one lateness more than steps)
            "longest_late_ms": longest(self.late, [k * self.period for k in
                                                   range(len(self.late))], scale=1e3),
            "longest_steps_ms": longest(self.steps, ticks, scale=1e3),
            "longest_round_trips_ms": longest(round_trips, [k * self.period for k in answered],
                                              scale=1e3),
            "unanswered_at": [k * self.period for k in unanswered[:20]],
        }
