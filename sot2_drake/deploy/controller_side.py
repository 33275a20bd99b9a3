"""The controller side of the co-simulation: the scenario's controller between the arm's
status (:class:`StatusToState`) and the torque command (:class:`TorqueCommandSender`), driven
by the arm's status messages."""

from __future__ import annotations

import time
from collections.abc import Callable

from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.common import RandomGenerator
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (
    DiagramBuilder,
)
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.primitives import LogVectorOutput

from sot2_drake.deploy.messages import (
    COMMAND_CHANNEL,
    PUBLISH_PHASE,
    STATUS_CHANNEL,
    StatusToState,
    TorqueCommandSender,
    log_line,
    summary_stats,
)
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import (
    SimulationError,
    add_loop_side,
    arm_joint_count,
)


class ControllerSide:
    """The controller's diagram (status in, controller, command out) and its simulator.

    Driven by the status, like Drake's ``LcmDrivenLoop``: :meth:`step` takes the newest status
    (after the caller delivered LCM messages), sets the controller's clock to its time
    (``(utime − origin)·1e-6``, origin = ``time_origin`` in µs; ``time_origin=None`` takes the
    first status's utime, for a real driver whose clock does not start at 0), sets it on the
    diagram's ``lcmt_iiwa_status`` input and advances to t + h/2, which runs the controller's
    update at t and publishes the command at t + h/4; the command's utime is the status's,
    the integer (:class:`TorqueCommandSender`). Nothing is published before
    ``outage_until − h`` (scenario 5.3/5.4).

    The status channel has one subscriber, this side's own: bytes that do not decode as an
    ``lcmt_iiwa_status`` (a foreign publisher, a corrupted datagram) are counted
    (``statuses_undecodable``) and ignored, as the arm does on the command channel; they
    never replace the newest valid status.
    """

    def __init__(
        self,
        scenario: Scenario,
        lcm: DrakeLcm,
        time_origin: float | None = 0.0,
        log: Callable[[str], None] = lambda message: log_line("controller", message),
        status_channel: str = STATUS_CHANNEL,
        command_channel: str = COMMAND_CHANNEL,
    ) -> None:
        self.scenario, self._lcm, self.log_line = scenario, lcm, log
        self.period = h = scenario.control_period
        self.num_joints = n = arm_joint_count(scenario)
        builder = DiagramBuilder()
        receiver = builder.AddNamedSystem("status_receiver", StatusToState(n))
        sender = builder.AddNamedSystem("command_sender", TorqueCommandSender(n))
        status = builder.ExportInput(receiver.get_input_port(), "lcmt_iiwa_status")
        builder.ConnectInput(status, sender.GetInputPort("lcmt_iiwa_status"))
        self.side = add_loop_side(builder, scenario, "controller", receiver.get_output_port())
        builder.Connect(self.side.signals["command"], sender.GetInputPort("torque"))
        self.first_publish = max(scenario.disturbances.outage_until - h, 0.0) + PUBLISH_PHASE * h
        publisher = builder.AddNamedSystem(
            "command_publisher",
            LcmPublisherSystem.Make(
                command_channel, lcmt_iiwa_command, lcm, publish_period=h,
                publish_offset=self.first_publish,
            ),
        )
        builder.Connect(sender.get_output_port(), publisher.get_input_port())
        period = scenario.logging.period or h
        self._loggers = {}
        for name in ("num_rules", "index"):
            if name in self.side.signals:
                logger = LogVectorOutput(self.side.signals[name], builder, period)
                logger.set_name(f"log_{name}")
                self._loggers[name] = logger
        self.diagram = builder.Build()
        self.diagram.set_name(f"{scenario.name or 'sot2_drake'}_controller")
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self._status_input = self.diagram.get_input_port().FixValue(
            self.context, lcmt_iiwa_status()
        )
        # A seed of its own: the signal interference must not replay the arm's base jitter.
        self.diagram.SetRandomContext(self.context, RandomGenerator(scenario.seed + 1_000_003))
        self.simulator.Initialize()
        # One update on a copy: lazy imports and compiled kernels load now, not in cycle 1.
        self.diagram.EvalUniquePeriodicDiscreteUpdate(self.context.Clone())
        self.time_origin = time_origin
        self._origin_utime = None if time_origin is None else round(time_origin * 1e6)
        self._latest: lcmt_iiwa_status | None = None  # the newest valid status
        self._answered_utime: int | None = None
        self.statuses_received = 0
        self.statuses_undecodable = 0
        self.cycles: list[float] = []
        self.last_status_wall: float | None = None
        self._probe = lcm.Subscribe(status_channel, self._on_status)

    @property
    def time(self) -> float:
        return self.context.get_time()

    def _on_status(self, data: bytes) -> None:
        try:
            message = lcmt_iiwa_status.decode(data)
        except Exception:  # garbage bytes: counted, and the newest valid status is kept
            self.statuses_undecodable += 1
            return
        if message.num_joints == 0:
            return  # the arm has not sampled yet
        self.statuses_received += 1
        self.last_status_wall = time.perf_counter()
        self._latest = message

    @property
    def status_time(self) -> float | None:
        """The controller-clock time of the newest status received, or None."""
        if self._latest is None or self._origin_utime is None:
            return None
        return (self._latest.utime - self._origin_utime) * 1e-6

    def step(self) -> bool:
        """Answers the newest status if it is new; returns whether it did."""
        message = self._latest
        if message is None or message.utime == self._answered_utime:
            return False
        if message.num_joints != self.num_joints:
            raise ValueError(
                f"the arm's status has {message.num_joints} joints; the scenario's arm has "
                f"{self.num_joints}"
            )
        if self._origin_utime is None:
            self._origin_utime = message.utime
            self.time_origin = message.utime * 1e-6
        t = (message.utime - self._origin_utime) * 1e-6
        self._answered_utime = message.utime
        if t + 0.5 * self.period <= self.time:
            return False  # older than the controller's clock: a stale or repeated status
        start = time.perf_counter()
        self._status_input.GetMutableData().set_value(message)
        try:
            self.simulator.AdvanceTo(t + 0.5 * self.period)
        except RuntimeError as error:
            raise SimulationError(
                f"controller: failed at t = {self.time:.4f} s: {str(error).splitlines()[0]}"
            ) from None
        self.cycles.append(time.perf_counter() - start)
        return True

    def report(self) -> dict[str, object]:
        rules: dict[str, int] = {}
        if "num_rules" in self._loggers:
            data = self._loggers["num_rules"].FindLog(self.context).data().sum(axis=0)
            if data.size:
                rules = {"final_rules": int(data[-1]), "max_rules_seen": int(data.max())}
        return {
            "controller_cycle_us": summary_stats(self.cycles, 1e6),
            "statuses_received": self.statuses_received,
            "statuses_undecodable": self.statuses_undecodable,
            "first_publish_at": self.first_publish,
            **rules,
        }
