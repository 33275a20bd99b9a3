"""The arm side of the co-simulation: the simulated hardware (plant, friction, the
scenario's disturbances) publishing its status and applying the commands it receives."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.common import RandomGenerator
from pydrake.geometry import Meshcat
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import (
    DiagramBuilder,
)
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.primitives import LogVectorOutput

from sot2_drake.deploy.messages import (
    COMMAND_CHANNEL,
    DEFAULT_COMMAND_TIMEOUT,
    REJECTION_REASONS,
    STATUS_CHANNEL,
    ArmStatusSender,
    TorqueCommandReceiver,
    log_line,
    summary_stats,
    tracking_summary,
)
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import (
    LoopSide,
    SimulationError,
    add_loop_side,
    arm_joint_count,
)


class ArmSide:
    """The arm's diagram (plant, friction, disturbances, driver, LCM) and its simulator.

    :meth:`step` advances one control period (latch, sample, integrate, publish the status);
    the caller paces the steps and delivers LCM messages in between (:meth:`poll`). The
    command channel has one subscriber, this side's own: it decodes each command, records its
    arrival (wall clock) against the status it echoes, for the round-trip latency, and keeps
    the newest one that decodes, which :meth:`step` sets on the diagram's
    ``lcmt_iiwa_command`` input. Bytes that do not decode are counted (``undecodable``) and
    never replace it. (No ``LcmSubscriberSystem``: for a Python message type it deep-copies
    the message four times a period, ~75 µs.)
    """

    def __init__(
        self,
        scenario: Scenario,
        lcm: DrakeLcm,
        command_timeout: float = DEFAULT_COMMAND_TIMEOUT,
        meshcat: Meshcat | None = None,
        log: Callable[[str], None] = lambda message: log_line("arm", message),
        status_channel: str = STATUS_CHANNEL,
        command_channel: str = COMMAND_CHANNEL,
    ) -> None:
        self.scenario, self._lcm, self.log_line = scenario, lcm, log
        self.period = h = scenario.control_period
        self.sent: dict[int, float] = {}
        n = arm_joint_count(scenario)
        builder = DiagramBuilder()
        self.receiver = builder.AddNamedSystem(
            "command_receiver", TorqueCommandReceiver(n, h, command_timeout)
        )
        builder.ExportInput(self.receiver.get_input_port(), "lcmt_iiwa_command")
        torque = self.receiver.GetOutputPort("generalized_force")
        self.side: LoopSide = add_loop_side(builder, scenario, "arm", torque)
        sender = builder.AddNamedSystem(
            "status_sender", ArmStatusSender(n, h, on_pack=self._on_status_packed)
        )
        builder.Connect(
            self.side.signals["estimated_state"], sender.GetInputPort("estimated_state")
        )
        builder.Connect(torque, sender.GetInputPort("torque"))
        publisher = builder.AddNamedSystem(
            "status_publisher",
            LcmPublisherSystem.Make(status_channel, lcmt_iiwa_status, lcm, publish_period=h),
        )
        builder.Connect(sender.get_output_port(), publisher.get_input_port())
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
        self._command_input = self.diagram.GetInputPort("lcmt_iiwa_command").FixValue(
            self.context, lcmt_iiwa_command()
        )
        self._newest: lcmt_iiwa_command | None = None  # the newest command that decoded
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
        self.losses: list[dict[str, float]] = []
        self._lost = False
        self._probe = lcm.Subscribe(command_channel, self._on_command)
        if self.visualizer is not None:
            self.visualizer.StartRecording(set_transforms_while_recording=True)
        self.simulator.Initialize()

    @property
    def time(self) -> float:
        return self.context.get_time()

    def _on_status_packed(self, utime: int) -> None:
        self.sent.setdefault(round(utime * 1e-6 / self.period), time.perf_counter())

    def _on_command(self, data: bytes) -> None:
        now = time.perf_counter()
        self.commands_received += 1
        try:
            message = lcmt_iiwa_command.decode(data)
        except Exception:  # garbage bytes: counted; the newest command that decoded is kept
            self.undecodable += 1
            return
        self._newest = message
        tick = self.receiver.tick(message.utime)
        if tick in self.sent and tick not in self.arrived:
            self.arrived[tick] = now

    def poll(self, until: float | None = None) -> None:
        """Delivers LCM messages: those waiting now, or all that arrive until wall ``until``.

        Between polls it sleeps 10 µs (about 15 µs with the fine timer slack that the arm
        process sets, :func:`fine_timer_slack`; ~65 µs without): the resolution of the
        measured arrival times.
        """
        while self._lcm.HandleSubscriptions(0) > 0:
            pass
        while until is not None and (remaining := until - time.perf_counter()) > 0.0:
            if remaining > 1.2e-3:
                self._lcm.HandleSubscriptions(1)  # returns as soon as a message arrives
            elif self._lcm.HandleSubscriptions(0) == 0:
                time.sleep(min(remaining, 1e-5))

    def step(self) -> None:
        """One control period: latch the newest command, sample, integrate, publish."""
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
        lost = 0
        if answered:
            window = range(answered[0], answered[-1] + 1)
            lost = sum(1 for k in window if k not in self.arrived)
        times, torque = logs["actuation"]
        after_loss = None  # max |τ| while the link was lost (from detection to recovery)
        if self.losses:
            mask = np.zeros(times.shape, dtype=bool)
            for loss in self.losses:
                mask |= (times > loss["detected_at"] + 0.5 * self.period) & (
                    times < loss.get("recovered_at", math.inf) - 0.5 * self.period)
            after_loss = float(np.max(np.abs(torque[:, mask]))) if np.any(mask) else 0.0
        rejected = {reason: int(getattr(link, f"rejected_{reason}")) for reason in
                    REJECTION_REASONS}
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
        }
