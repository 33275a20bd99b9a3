"""The controller side of the co-simulation: the scenario's controller as a Diagram of the
arm's estimated state, stepped once per status received from the arm, whose torque goes back
as a command echoing the status's utime (``lcmt_iiwa_command``, or ``lcmt_panda_command`` with
``driver: {messages: panda}``)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, PassThrough

from sot2_drake.deploy.messages import (
    log_line,
    longest,
    message_set,
    summary_stats,
)
from sot2_drake.deploy.transport import LcmLink, as_link
from sot2_drake.scenario.learned_memory import (
    LearnedMemory,
    final_memory,
    learning_systems,
    load_memory,
    recipe_arm,
)
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import (
    SimulationError,
    add_loop_side,
    arm_joint_count,
)


class ControllerSide:
    """The controller's diagram (``estimated_state`` and ``reported_torque`` in,
    ``torque_command`` out), its simulator and its LCM link (``lcm``: a ``DrakeLcm`` or an
    :class:`~.transport.LcmLink`).

    The diagram is :func:`~sot2_drake.scenario.wiring.add_loop_side`'s controller side behind
    ``PassThrough`` s of the exported inputs: no Python system besides the scenario's own (no
    LCM system: the Python message types would cost ~30 µs a cycle there); what its controller
    reads is checked when built (:mod:`sot2_drake.scenario.information`). It speaks the
    scenario's ``driver.messages`` (:func:`~.messages.message_set`; the channels default to the
    set's). Its own subscription decodes each status (the set's ``decode_status``,
    :func:`~.messages.decode_status` for the iiwa: the integer utime and [q, q̇]; and the
    commanded torque it reports, the iiwa's ``joint_torque_commanded`` or the Panda's
    ``joint_torque_desired``, which the next update reads as ``reported_torque``: one status
    late, the torque applied over the period before the status it answers). Bytes that do not
    decode as the set's status (a foreign publisher, a corrupted datagram) are counted
    (``statuses_undecodable``) and ignored, never replacing the newest valid status; a status
    of another joint count than the arm's stops :meth:`step` with a ``ValueError`` naming both.

    Driven by the status, like Drake's ``LcmDrivenLoop``: :meth:`step` takes the newest status
    (after the caller delivered LCM messages) of tick k, k = round(t/h) with t = (utime −
    origin)·1e-6 (origin = ``time_origin`` in µs; ``time_origin=None`` takes the first
    status's utime, for a real driver whose clock does not start at 0), sets its state on the
    input and advances the simulator to t_{k+1} = (k+1)·h: one step, in which the periodic
    updates at t_k compute τ_k from x(t_k) (the events at t_{k+1} stay pending for the next
    status). It then publishes τ_k, read from ``torque_command``, with the status's integer
    utime (the set's ``encode_command``: :func:`~.messages.encode_torque_command`,
    :func:`~.panda_messages.encode_panda_torque_command`). Nothing is published for the
    statuses before ``outage_until − h`` (scenario 5.3/5.4): the first command answers tick
    ``first_tick`` = ⌈outage_until/h⌉ − 1, so the arm applies it from ``outage_until`` on.

    ``initial_memory`` (a memory file or a :class:`LearnedMemory`) warm-starts the
    compensator before the first status (refused, naming what differs, when made for another
    arm, joint count, period or configuration; :mod:`sot2_drake.scenario.learned_memory`);
    :meth:`memory` is the learned memory the controller holds now (e.g. to save at the end).
    """

    def __init__(
        self,
        scenario: Scenario,
        lcm: DrakeLcm | LcmLink,
        time_origin: float | None = 0.0,
        log: Callable[[str], None] = lambda message: log_line("controller", message),
        status_channel: str | None = None,
        command_channel: str | None = None,
        initial_memory: str | Path | LearnedMemory | None = None,
    ) -> None:
        self.scenario, self.link, self.log_line = scenario, as_link(lcm), log
        self.messages = messages = message_set(scenario.driver.messages)
        self._decode_status = messages.decode_status
        self._status_torque = messages.reported_torque
        self._encode_command = messages.encode_command
        self.status_channel = status_channel or messages.status_channel
        self.command_channel = command_channel or messages.command_channel
        self.period = h = scenario.control_period
        self.num_joints = n = arm_joint_count(scenario)
        builder = DiagramBuilder()
        state = builder.AddNamedSystem("status_state", PassThrough(2 * n))
        builder.ExportInput(state.get_input_port(), "estimated_state")
        reported = builder.AddNamedSystem("status_torque", PassThrough(n))
        builder.ExportInput(reported.get_input_port(), "reported_torque")
        self.side = add_loop_side(builder, scenario, "controller", state.get_output_port(),
                                  reported_torque=reported.get_output_port())
        builder.ExportOutput(self.side.signals["command"], "torque_command")
        period = scenario.logging.period or h
        self._loggers = {}
        for name in ("num_rules", "index"):
            if name in self.side.signals:
                logger = LogVectorOutput(self.side.signals[name], builder, period)
                logger.set_name(f"log_{name}")
                self._loggers[name] = logger
        self.diagram = builder.Build()
        self.diagram.set_name(f"{scenario.name or 'sot2_drake'}_controller")
        self.side.controller.check(self.diagram)
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self._state_input = self.diagram.GetInputPort("estimated_state").FixValue(
            self.context, np.zeros(2 * n))
        self._state_vector = self._state_input.GetMutableData().get_mutable_value()
        # One status late: each update reads the torque the previous status reported.
        self._torque_input = self.diagram.GetInputPort("reported_torque").FixValue(
            self.context, np.zeros(n))
        self._torque_vector = self._torque_input.GetMutableData().get_mutable_value()
        self._reported_torque = np.zeros(n)
        self._command = self.diagram.get_output_port()
        # A seed of its own: the signal interference must not replay the arm's base jitter.
        self.diagram.SetRandomContext(self.context, RandomGenerator(scenario.seed + 1_000_003))
        self._arm = None
        if initial_memory is not None or learning_systems(self.diagram):
            self._arm = recipe_arm(self.side.recipe)
        if initial_memory is not None:
            memory = (initial_memory if isinstance(initial_memory, LearnedMemory)
                      else load_memory(initial_memory))
            memory.apply(self.diagram, self.context, self._arm)
        # Room for every sample of the run: a log grows by doubling from 1000 (as the arm's).
        samples = math.ceil(scenario.duration / period) + 2
        for logger in self._loggers.values():
            logger.FindMutableLog(self.context).Reserve(samples)
        self.simulator.Initialize()
        # One update and one command on a copy: lazy imports and compiled kernels load now.
        warm = self.context.Clone()
        self.diagram.EvalUniquePeriodicDiscreteUpdate(warm)
        self._encode_command(0, self._command.Eval(warm))
        self.first_tick = max(math.ceil(scenario.disturbances.outage_until / h - 1e-9) - 1, 0)
        self.time_origin = time_origin
        self._origin_utime = None if time_origin is None else round(time_origin * 1e6)
        self._latest: tuple[int, np.ndarray, np.ndarray] | None = None  # the newest status
        self._answered_utime: int | None = None
        self.statuses_received = 0
        self.statuses_undecodable = 0
        self.commands_sent = 0
        self.cycles: list[float] = []
        self.cycles_cpu: list[float] = []
        self.cycle_ticks: list[int] = []  # the status tick each cycle answered
        self.last_status_wall: float | None = None
        self.link.subscribe(self.status_channel, self.on_status)

    @property
    def time(self) -> float:
        return self.context.get_time()

    def memory(self) -> LearnedMemory | None:
        """The learned memory the controller holds now (None: its controller learns
        nothing), with the scenario and the time as its provenance."""
        return final_memory(self.scenario, self.diagram, self.context, self._arm)

    def on_status(self, data: bytes) -> None:
        """Takes one datagram of the status channel (the link's handler)."""
        try:
            utime, state = self._decode_status(data)
        except ValueError:  # garbage bytes: counted, and the newest valid status is kept
            self.statuses_undecodable += 1
            return
        if state is None:
            return  # the arm has not sampled yet
        self.statuses_received += 1
        self.last_status_wall = time.perf_counter()
        self._latest = (utime, state, self._status_torque(data))

    @property
    def status_time(self) -> float | None:
        """The controller-clock time of the newest status received, or None."""
        if self._latest is None or self._origin_utime is None:
            return None
        return (self._latest[0] - self._origin_utime) * 1e-6

    def step(self) -> bool:
        """Answers the newest status if it is new; returns whether it did."""
        latest = self._latest
        if latest is None or latest[0] == self._answered_utime:
            return False
        utime, state, torque = latest
        if state.size != 2 * self.num_joints:
            raise ValueError(
                f"the arm's status ({self.messages.status_type.__name__}) has "
                f"{state.size // 2} joints; the scenario's arm has {self.num_joints}"
            )
        if not np.isfinite(state).all():
            origin = self._origin_utime if self._origin_utime is not None else utime
            raise SimulationError(
                f"controller: the arm's status of t = {(utime - origin) * 1e-6:.4f} s is not "
                f"finite (q, q̇ = {np.array2string(state, precision=3)})")
        if self._origin_utime is None:
            self._origin_utime = utime
            self.time_origin = utime * 1e-6
        self._answered_utime = utime
        tick = round((utime - self._origin_utime) * 1e-6 / self.period)
        end = (tick + 1) * self.period  # bit for bit the periodic events' time (k+1)·h
        if end <= self.time:
            return False  # not after the last status answered: stale, repeated or same tick
        start, start_cpu = time.perf_counter(), time.thread_time()
        self._state_input.GetMutableData()  # marks the input changed (its dependents stale)
        self._state_vector.SetFromVector(state)
        self._torque_input.GetMutableData()
        self._torque_vector.SetFromVector(self._reported_torque)
        self._reported_torque = torque
        try:
            self.simulator.AdvanceTo(end)
        except RuntimeError as error:
            raise SimulationError(
                f"controller: failed at t = {self.time:.4f} s: {str(error).splitlines()[0]}"
            ) from None
        if tick >= self.first_tick:
            command = self._encode_command(utime, self._command.Eval(self.context))
            self.link.publish(self.command_channel, command)
            self.commands_sent += 1
        self.cycles_cpu.append(time.thread_time() - start_cpu)
        self.cycles.append(time.perf_counter() - start)
        self.cycle_ticks.append(tick)
        return True

    def _cycle_times(self) -> list[float]:
        return [tick * self.period for tick in self.cycle_ticks]

    def report(self) -> dict[str, object]:
        """Cycle times (wall, CPU; the five longest with the status time they answered),
        status and command counts, rule counts."""
        rules: dict[str, int] = {}
        if "num_rules" in self._loggers:
            data = self._loggers["num_rules"].FindLog(self.context).data().sum(axis=0)
            if data.size:
                rules = {"final_rules": int(data[-1]), "max_rules_seen": int(data.max())}
        return {
            "controller_cycle_us": summary_stats(self.cycles, 1e6),
            "controller_cycle_cpu_us": summary_stats(self.cycles_cpu, 1e6),
            "longest_cycles_us": longest(self.cycles, self._cycle_times(), scale=1e6),
            "longest_cycles_cpu_us": longest(self.cycles_cpu, self._cycle_times(), scale=1e6),
            "statuses_received": self.statuses_received,
            "statuses_undecodable": self.statuses_undecodable,
            "commands_sent": self.commands_sent,
            "first_answered_status_at": self.first_tick * self.period,
            **rules,
        }
