"""Co-simulation over LCM: the arm and the controller as two Drake diagrams (scenario 5.4).

The loop of :func:`sot2_drake.scenario.wiring.build_diagram` is cut where the controller reads the
arm and where the torque reaches it (:func:`sot2_drake.scenario.wiring.add_loop_side`); each side is
its own Diagram, and the two talk through LCM with Drake's iiwa messages, for any n joints:

- **arm** (the simulated hardware): the MultibodyPlant with its Coulomb friction, base jitter
  and measurement noise, paced in real time. Every control period h it samples its state and
  publishes ``lcmt_iiwa_status`` (num_joints = n, ``utime`` = the sample time in µs), and it
  applies the newest valid ``lcmt_iiwa_command`` (torque mode: num_joints = 0,
  num_torques = n) through :class:`TorqueCommandReceiver`, which rejects and counts malformed
  commands and applies zero torque until the first command and after a command timeout.
- **controller**: the scenario's controller (SMC + fuzzy compensator, or any in
  :data:`~sot2_drake.systems.controllers.CONTROLLERS`), the reference and the signal interference and
  command delay, between Drake's own ``IiwaStatusReceiver`` and ``IiwaCommandSender``
  (whose ``time`` input echoes the status ``utime`` it answers). It runs *driven by the
  status*, like Drake's C++ ``LcmDrivenLoop``: its clock is the status time, and each status
  advances it by one period.

Timing (the contract both runners keep; h = ``control_period``): at t_k = k·h the arm latches
the newest valid command it has received, samples x(t_k), integrates to t_{k+1} and publishes
the sample; the controller computes τ_k from x(t_k) and the reference at t_k at its periodic
update t_k and publishes it at t_k + h/4; the arm applies it on [t_{k+1}, t_{k+2}). That is
the single diagram with exactly **one period of transport delay** (``command_delay_periods``
one higher): with the disturbances off the two trajectories agree to rounding
(``tests/test_cosim.py``). The outage of 5.3/5.4 is realized by the controller not
publishing: its first command answers the status of ``outage_until − h``, so the arm's first
non-zero torque comes at ``outage_until`` as behind the single diagram's outage gate.

Two runners keep that contract:

- :func:`run_in_process` (``memq://``): both sides in one process on one ``DrakeLcm``,
  stepped in lockstep (arm step, deliver, controller step, deliver), deterministic and as fast
  as the CPU allows; used by the tests.
- :func:`run_two_processes` (UDP multicast, e.g. :data:`DEFAULT_LCM_URL`): ``python -m
  sot2_drake.deploy.cosim arm|controller``, the arm paced by the wall clock, the controller waking on
  each status. The command must arrive within the period (the measured ``round_trip_ms``
  says whether it did); a late one is applied one period later.

Why not one Diagram holding both halves under one Simulator: Drake's Simulator handles the
update events at t_k before it polls LCM, so a controller updating at t_k would read the
status of t_{k−1} and its command would reach the arm a period later still (two periods and a
reference skewed by h); the lockstep runner keeps the two-process semantics exactly.

Safe action on a lost controller: **zero torque** ("motors off"), the same as before the
first command. The arm then falls under gravity, as it does during the paper's outage; a real
driver would also engage the brakes. Holding the last torque is not safe (a stale torque keeps
pushing as the state moves away), and holding a position needs a model-based controller on the
arm side, i.e. a second controller.

Measured (the ``--json`` keys): ``controller_cycle_us``, the wall time of one controller step
(take the status, run the update, pack and publish the command); ``round_trip_ms``, on the
arm, from publishing the status of t_k to receiving the command that echoes it (the arm polls
LCM every ~15 µs); ``messages_lost``, the statuses sent between the first and the last
answered one that got no answer (lost in transport, or skipped by a controller that fell
behind: a ``DrakeLcm`` subscription keeps only the newest message); ``commands_rejected``, the
commands :class:`TorqueCommandReceiver` refused.

A real arm driver instead of the simulated arm: run only ``python -m sot2_drake.deploy.cosim
controller SCENARIO --lcm URL --status-channel IIWA_STATUS --command-channel IIWA_COMMAND
--time-origin first --report FILE``. The driver must publish ``lcmt_iiwa_status`` (num_joints =
n, measured positions and velocities) every control period and apply torque-only
``lcmt_iiwa_command`` s (num_joints = 0, num_torques = n; a KUKA iiwa's FRI torque mode also
wants the positions: use ``IiwaControlMode.kPositionAndTorque``); the scenario's arm must model
the real one (e.g. ``!ArmFileConfig`` with its URDF), with its reference starting where the arm
is, and its disturbances off.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.common import RandomGenerator
from pydrake.common.containers import namedview
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.lcm import DrakeLcm
from pydrake.manipulation import IiwaCommandSender, IiwaControlMode, IiwaStatusReceiver
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import (
    Context,
    DiagramBuilder,
    DiscreteValues,
    LeafSystem,
    State,
)
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem, SerializerInterface
from pydrake.systems.primitives import LogVectorOutput, Multiplexer

from sot2_drake.core.metrics import rmse, tracking_metrics
from sot2_drake.scenario.schema import Scenario, load_scenario, with_overrides
from sot2_drake.scenario.wiring import (
    LoopSide,
    SimulationError,
    add_loop_side,
    arm_joint_count,
    run_header,
)

DEFAULT_LCM_URL = "udpm://239.241.129.92:20185?ttl=0"
"""UDP multicast on this host only (ttl = 0), on a group and port away from LCM's default."""
STATUS_CHANNEL = "SOT2_ARM_STATUS"
COMMAND_CHANNEL = "SOT2_ARM_COMMAND"
DEFAULT_COMMAND_TIMEOUT = 0.05
"""Seconds without a valid command after which the arm applies zero torque (50 periods)."""
PUBLISH_PHASE = 0.25
"""The controller publishes at t_k + PUBLISH_PHASE·h, after its update at t_k."""
_LCM_URL = re.compile(r"^(memq://|udpm://(\d{1,3}\.){3}\d{1,3}:\d{1,5}(\?ttl=\d+)?)$")


def check_lcm_url(url: str) -> str:
    """``url`` if it is ``memq://`` or ``udpm://A.B.C.D:PORT[?ttl=N]``; else ``ValueError``."""
    if not _LCM_URL.match(url):
        raise ValueError(
            f"--lcm: expected memq:// or udpm://GROUP:PORT?ttl=0 (e.g. {DEFAULT_LCM_URL}), "
            f"got {url!r}"
        )
    if url.startswith("udpm://"):
        port = int(url.split(":")[2].split("?")[0])
        if not 1 <= port <= 65535:
            raise ValueError(f"--lcm: port must be in 1..65535, got {port}")
    return url


# --------------------------------------------------------------------------------------------
# The arm's driver: command receiver and status sender


_Link = namedview(
    "CommandLink",
    [
        "fingerprint",  # CRC-32 of the last command examined (to see a new one)
        "last_tick",  # the status tick the last accepted command answered (-1: none yet)
        "last_time",  # when it was accepted (s, arm time)
        "first_time",  # when the first command was accepted (NaN: not yet)
        "accepted",
        "rejected_joint_count",
        "rejected_non_finite",
        "rejected_time",
        "lost",  # 1 while no valid command for >= timeout: zero torque
        "losses",  # how many times the link was lost
        "lost_since",  # when the last loss was detected (NaN: never)
    ],
)

REJECTION_REASONS = ("joint_count", "non_finite", "time")


def command_problem(
    message: lcmt_iiwa_command, num_joints: int, tick: int, now_tick: int, last_tick: int
) -> str | None:
    """Why a torque command must not be applied (one of :data:`REJECTION_REASONS`), or None.

    ``joint_count``: ``num_torques`` ≠ n or an array of the wrong length (``num_joints``, the
    position count, may be 0 or n: positions are ignored in torque mode); ``non_finite``: a NaN
    or infinite entry; ``time``: the command answers a status ``tick`` that the arm has not
    sent yet (> ``now_tick``) or an older one than the last accepted command's.
    """
    if (
        message.num_torques != num_joints
        or len(message.joint_torque) != num_joints
        or message.num_joints not in (0, num_joints)
        or len(message.joint_position) != message.num_joints
    ):
        return "joint_count"
    if not (
        np.all(np.isfinite(message.joint_torque)) and np.all(np.isfinite(message.joint_position))
    ):
        return "non_finite"
    if tick > now_tick or tick < last_tick:
        return "time"
    return None


def _fingerprint(message: lcmt_iiwa_command) -> float:
    return float(zlib.crc32(message.encode()))


class TorqueCommandReceiver(LeafSystem):
    """The arm driver's command input: the newest valid torque command, or zero torque.

    Every ``period`` (an unrestricted update at t_k = k·period, so the discrete updates at t_k,
    e.g. :class:`ArmStatusSender`'s sample, see its result) it looks at the newest
    ``lcmt_iiwa_command`` from an ``LcmSubscriberSystem``. A command it has not seen before is
    checked by :func:`command_problem`; a valid one is latched into ``generalized_force`` (joint
    order) and held, an invalid one is counted by reason and never applied. Its ``utime`` must
    echo the status it answers (a status tick, ``round(utime·1e-6 / period)``). Zero torque is
    output before the first valid command, and after ``timeout`` seconds (arm time) without
    one: the link is then *lost* (``lost`` = 1) until a valid command arrives again.
    ``command_link`` is the bookkeeping vector (:data:`_Link` fields: counts, times, ``lost``).

    .. pydrake_system::

        name: TorqueCommandReceiver
        input_ports:
        - lcmt_iiwa_command
        output_ports:
        - generalized_force
        - command_link
    """

    def __init__(self, num_joints: int, period: float, timeout: float) -> None:
        super().__init__()
        if not (timeout > 0.0 and math.isfinite(timeout)):
            raise ValueError(f"command timeout must be > 0 s, got {timeout}")
        self._n, self._period, self._timeout = int(num_joints), float(period), float(timeout)
        self._message = self.DeclareAbstractInputPort(
            "lcmt_iiwa_command", AbstractValue.Make(lcmt_iiwa_command())
        )
        link = _Link(np.zeros(len(_Link._fields)))
        link.fingerprint = _fingerprint(lcmt_iiwa_command())
        link.last_tick = -1.0
        link.first_time = link.lost_since = math.nan
        self._torque_index = self.DeclareDiscreteState(self._n)
        self._link_index = self.DeclareDiscreteState(link[:])
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._update)
        self.DeclareStateOutputPort("generalized_force", self._torque_index)
        self.DeclareStateOutputPort("command_link", self._link_index)

    @property
    def timeout(self) -> float:
        return self._timeout

    def tick(self, utime: float) -> int:
        """The control tick k of a time stamp in µs (t_k = k·period)."""
        return round(utime * 1e-6 / self._period)

    def link(self, context: Context) -> _Link:
        """The bookkeeping of ``context`` as a named view (a copy)."""
        return _Link(context.get_discrete_state(self._link_index).get_value().copy())

    def _update(self, context: Context, state: State) -> None:
        message = self._message.Eval(context)
        torque = context.get_discrete_state(self._torque_index).get_value().copy()
        link = self.link(context)
        now = context.get_time()
        fingerprint = _fingerprint(message)
        if fingerprint != link.fingerprint:
            link.fingerprint = fingerprint
            tick = self.tick(message.utime)
            problem = command_problem(
                message, self._n, tick, round(now / self._period), int(link.last_tick)
            )
            if problem is None:
                torque[:] = message.joint_torque
                link.accepted += 1
                link.last_tick, link.last_time, link.lost = tick, now, 0.0
                if math.isnan(link.first_time):
                    link.first_time = now
            else:
                name = f"rejected_{problem}"
                setattr(link, name, getattr(link, name) + 1)
        if link.accepted > 0 and not link.lost and now - link.last_time >= self._timeout - 1e-9:
            link.lost, link.lost_since = 1.0, now
            link.losses += 1
            torque[:] = 0.0
        state.get_mutable_discrete_state(self._torque_index).SetFromVector(torque)
        state.get_mutable_discrete_state(self._link_index).SetFromVector(link[:])


class ArmStatusSender(LeafSystem):
    """The arm driver's status output: samples the arm every ``period`` and packs the sample.

    At t_k = k·period (a discrete update, after :class:`TorqueCommandReceiver`'s latch) it
    samples ``estimated_state`` [q, q̇] and ``torque`` (the torque applied on [t_k, t_{k+1}));
    ``lcmt_iiwa_status`` is the sample: utime = round(t_k·1e6), num_joints = n, measured
    position and velocity, commanded and measured torque (both the applied torque), commanded
    position = measured, zero external torque. Before the first sample it is an empty status
    (num_joints = 0, Drake's "no status yet"). A publisher at the same period (offset 0)
    publishing at t_{k+1}, before that instant's sample, sends each sample right after the
    step that took it, never a future state. ``on_pack(utime)``, if given, is called each time
    a sample is packed, i.e. when its publisher is about to send it (for latencies).

    .. pydrake_system::

        name: ArmStatusSender
        input_ports:
        - estimated_state
        - torque
        output_ports:
        - lcmt_iiwa_status
    """

    def __init__(
        self, num_joints: int, period: float, on_pack: Callable[[int], None] | None = None
    ) -> None:
        super().__init__()
        n = self._n = int(num_joints)
        self._on_pack = on_pack
        self._state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._torque = self.DeclareVectorInputPort("torque", n)
        initial = np.zeros(1 + 3 * n)
        initial[0] = -1.0  # no sample yet: the output is an empty status (num_joints = 0)
        self._sample_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._sample)
        self.DeclareAbstractOutputPort(
            "lcmt_iiwa_status",
            lambda: AbstractValue.Make(lcmt_iiwa_status()),
            self._pack,
            prerequisites_of_calc={self.discrete_state_ticket(self._sample_index)},
        )

    def _sample(self, context: Context, discrete_state: DiscreteValues) -> None:
        sample = np.concatenate(
            [[context.get_time()], self._state.Eval(context), self._torque.Eval(context)]
        )
        discrete_state.set_value(self._sample_index, sample)

    def _pack(self, context: Context, output: AbstractValue) -> None:
        n = self._n
        sample = context.get_discrete_state(self._sample_index).get_value()
        if sample[0] < 0.0:
            output.set_value(lcmt_iiwa_status())
            return
        q, v, tau = (sample[1 + i * n : 1 + (i + 1) * n].tolist() for i in range(3))
        message = lcmt_iiwa_status()
        message.utime = round(sample[0] * 1e6)
        message.num_joints = n
        message.joint_position_measured = q
        message.joint_velocity_estimated = v
        message.joint_position_commanded = q
        message.joint_position_ipo = q
        message.joint_torque_measured = tau
        message.joint_torque_commanded = tau
        message.joint_torque_external = [0.0] * n
        output.set_value(message)
        if self._on_pack is not None:
            self._on_pack(message.utime)


# --------------------------------------------------------------------------------------------
# The two sides as diagrams with their simulators


def _refresh(subscriber: LcmSubscriberSystem, root: Context) -> None:
    """Copies the subscriber's newest received message into the context now (forced update)."""
    subscriber.ExecuteForcedEvents(subscriber.GetMyMutableContextFromRoot(root), publish=False)


class TolerantSerializer(SerializerInterface):
    """Drake's LCM serializer for a Python message type, except that bytes which do not decode
    leave the previous message in place instead of raising.

    Garbage on a channel (a foreign publisher, a corrupted datagram) is then ignored — and
    counted by the sides' raw probes — rather than a crash of the arm or controller process.
    """

    def __init__(self, lcm_type: type) -> None:
        SerializerInterface.__init__(self)
        self._type = lcm_type

    def CreateDefaultValue(self) -> AbstractValue:
        return AbstractValue.Make(self._type())

    def Deserialize(self, message_bytes: bytes, abstract_value: AbstractValue) -> None:
        try:
            message = self._type.decode(message_bytes)
        except ValueError:  # the LCM types' "Decode error": keep the last good message
            return
        abstract_value.set_value(message)

    def Serialize(self, abstract_value: AbstractValue) -> bytes:
        return abstract_value.get_value().encode()


def _subscriber(channel: str, lcm_type: type, lcm: DrakeLcm) -> LcmSubscriberSystem:
    return LcmSubscriberSystem(channel=channel, serializer=TolerantSerializer(lcm_type), lcm=lcm)


def _stats(values: Sequence[float], scale: float = 1.0) -> dict[str, float | int | None]:
    """``median``, ``p99``, ``max`` (and ``count``) of ``values`` times ``scale``."""
    data = np.asarray(values, dtype=float) * scale
    if data.size == 0:
        return {"median": None, "p99": None, "max": None, "count": 0}
    return {
        "median": float(np.median(data)),
        "p99": float(np.percentile(data, 99)),
        "max": float(np.max(data)),
        "count": int(data.size),
    }


def _log(role: str, message: str) -> None:
    print(f"[{role}] {message}", file=sys.stderr, flush=True)


class ArmSide:
    """The arm's diagram (plant, friction, disturbances, driver, LCM) and its simulator.

    :meth:`step` advances one control period (latch, sample, integrate, publish the status);
    the caller paces the steps and delivers LCM messages in between (:meth:`poll`). A raw
    subscription to the command channel records each command's arrival (wall clock) against
    the status it echoes, for the round-trip latency.
    """

    def __init__(
        self,
        scenario: Scenario,
        lcm: DrakeLcm,
        command_timeout: float = DEFAULT_COMMAND_TIMEOUT,
        meshcat: Meshcat | None = None,
        log: Callable[[str], None] = lambda message: _log("arm", message),
        status_channel: str = STATUS_CHANNEL,
        command_channel: str = COMMAND_CHANNEL,
    ) -> None:
        self.scenario, self._lcm, self._log = scenario, lcm, log
        self.period = h = scenario.control_period
        self.sent: dict[int, float] = {}
        n = arm_joint_count(scenario)
        builder = DiagramBuilder()
        self._subscriber = builder.AddNamedSystem(
            "command_subscriber", _subscriber(command_channel, lcmt_iiwa_command, lcm)
        )
        self.receiver = builder.AddNamedSystem(
            "command_receiver", TorqueCommandReceiver(n, h, command_timeout)
        )
        builder.Connect(self._subscriber.get_output_port(), self.receiver.get_input_port())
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
        self.diagram.SetRandomContext(self.context, RandomGenerator(scenario.seed))
        plant = self.side.plant
        plant.SetPositionsAndVelocities(
            plant.GetMyMutableContextFromRoot(self.context), self.side.initial_state()
        )
        self._receiver_context = self.receiver.GetMyContextFromRoot(self.context)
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
            utime = lcmt_iiwa_command.decode(data).utime
        except Exception:  # a garbled message: counted (TolerantSerializer keeps the last one)
            self.undecodable += 1
            return
        tick = self.receiver.tick(utime)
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
        _refresh(self._subscriber, self.context)
        target = (self.k + 1) * self.period
        try:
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
            self._log(
                f"t = {link.lost_since:.3f} s: no valid command for "
                f"{link.lost_since - link.last_time:.3f} s (timeout {self.receiver.timeout:g} s,"
                f" last accepted at t = {link.last_time:.3f} s): controller lost, applying zero "
                "torque (motors off)"
            )
        elif self._lost and not link.lost:
            self._log(f"t = {self.time:.3f} s: valid commands again, control resumed")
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
        after_loss = None
        if self.losses:
            mask = times > self.losses[0]["detected_at"] + 0.5 * self.period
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
            "round_trip_ms": _stats(round_trips, 1e3),
            "statuses_answered": len(answered),
            "messages_lost": lost,
            "step_late_ms": _stats(self.late, 1e3),
        }


class ControllerSide:
    """The controller's diagram (status in, controller, command out) and its simulator.

    Driven by the status, like Drake's ``LcmDrivenLoop``: :meth:`step` takes the newest status
    (after the caller delivered LCM messages), sets the controller's clock to its time
    (``utime·1e-6 − time_origin``; ``time_origin=None`` takes the first status's time, for a
    real driver whose clock does not start at 0) and advances to t + h/2, which runs the
    controller's update at t and publishes the command at t + h/4. Nothing is published
    before ``outage_until − h`` (scenario 5.3/5.4).
    """

    def __init__(
        self,
        scenario: Scenario,
        lcm: DrakeLcm,
        time_origin: float | None = 0.0,
        log: Callable[[str], None] = lambda message: _log("controller", message),
        status_channel: str = STATUS_CHANNEL,
        command_channel: str = COMMAND_CHANNEL,
    ) -> None:
        self.scenario, self._lcm, self._log = scenario, lcm, log
        self.period = h = scenario.control_period
        self.num_joints = n = arm_joint_count(scenario)
        builder = DiagramBuilder()
        self._subscriber = builder.AddNamedSystem(
            "status_subscriber",
            LcmSubscriberSystem.Make(status_channel, lcmt_iiwa_status, lcm,
                                     use_cpp_serializer=True),
        )
        receiver = builder.AddNamedSystem("status_receiver", IiwaStatusReceiver(n))
        builder.Connect(self._subscriber.get_output_port(), receiver.get_input_port())
        state = builder.AddNamedSystem("stack_estimated_state", Multiplexer([n, n]))
        builder.Connect(receiver.GetOutputPort("position_measured"), state.get_input_port(0))
        builder.Connect(receiver.GetOutputPort("velocity_estimated"), state.get_input_port(1))
        self.side = add_loop_side(builder, scenario, "controller", state.get_output_port())
        sender = builder.AddNamedSystem(
            "command_sender", IiwaCommandSender(n, IiwaControlMode.kTorqueOnly)
        )
        builder.Connect(self.side.signals["command"], sender.GetInputPort("torque"))
        builder.Connect(receiver.GetOutputPort("time_measured"), sender.GetInputPort("time"))
        self.first_publish = max(scenario.disturbances.outage_until - h, 0.0) + PUBLISH_PHASE * h
        publisher = builder.AddNamedSystem(
            "command_publisher",
            LcmPublisherSystem.Make(
                command_channel, lcmt_iiwa_command, lcm, publish_period=h,
                publish_offset=self.first_publish, use_cpp_serializer=True,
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
        # A seed of its own: the signal interference must not replay the arm's base jitter.
        self.diagram.SetRandomContext(self.context, RandomGenerator(scenario.seed + 1_000_003))
        self.simulator.Initialize()
        # One update on a copy: lazy imports and compiled kernels load now, not in cycle 1.
        self.diagram.EvalUniquePeriodicDiscreteUpdate(self.context.Clone())
        self.time_origin = time_origin
        self._latest: tuple[int, int] | None = None  # (utime, num_joints) of the newest
        self._answered_utime: int | None = None
        self.statuses_received = 0
        self.cycles: list[float] = []
        self.last_status_wall: float | None = None
        self._probe = lcm.Subscribe(status_channel, self._on_status)

    @property
    def time(self) -> float:
        return self.context.get_time()

    def _on_status(self, data: bytes) -> None:
        try:
            message = lcmt_iiwa_status.decode(data)
        except Exception:  # a garbled message: ignored here and by TolerantSerializer
            return
        if message.num_joints == 0:
            return  # the arm has not sampled yet
        self.statuses_received += 1
        self.last_status_wall = time.perf_counter()
        self._latest = (int(message.utime), int(message.num_joints))

    @property
    def status_time(self) -> float | None:
        """The controller-clock time of the newest status received, or None."""
        if self._latest is None or self.time_origin is None:
            return None
        return self._latest[0] * 1e-6 - self.time_origin

    def step(self) -> bool:
        """Answers the newest status if it is new; returns whether it did."""
        if self._latest is None or self._latest[0] == self._answered_utime:
            return False
        utime, joints = self._latest
        if joints != self.num_joints:
            raise ValueError(
                f"the arm's status has {joints} joints; the scenario's arm has {self.num_joints}"
            )
        if self.time_origin is None:
            self.time_origin = utime * 1e-6
        t = utime * 1e-6 - self.time_origin
        self._answered_utime = utime
        if t + 0.5 * self.period <= self.time:
            return False  # older than the controller's clock: a stale or repeated status
        start = time.perf_counter()
        _refresh(self._subscriber, self.context)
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
            "controller_cycle_us": _stats(self.cycles, 1e6),
            "statuses_received": self.statuses_received,
            "first_publish_at": self.first_publish,
            **rules,
        }


# --------------------------------------------------------------------------------------------
# Runs and their summary


@dataclass
class CosimOptions:
    """How to co-simulate: the LCM URL, the arm's command timeout, the 3-D view."""

    lcm_url: str = DEFAULT_LCM_URL
    command_timeout: float = DEFAULT_COMMAND_TIMEOUT
    meshcat: bool = False
    startup_timeout: float = 60.0
    """Seconds to wait for the controller process to be ready."""


@dataclass
class CosimResult:
    """A co-simulation's summary (the ``--json`` content) and the arm's logs."""

    summary: dict[str, object]
    logs: dict[str, tuple[np.ndarray, np.ndarray]]
    recipe: object
    arm_log: list[str] = field(default_factory=list)
    controller_log: list[str] = field(default_factory=list)
    exit_codes: dict[str, int | None] = field(default_factory=dict)


def tracking_summary(
    scenario: Scenario, side: LoopSide, times: np.ndarray, state: np.ndarray
) -> dict[str, list[float]]:
    """Per-joint RMSE (whole run, after the outage, after the transient) and max |e|."""
    n = side.num_joints
    q_d, _ = side.reference.state_at(times[:, None])
    error = q_d.T - state[:n]
    metrics = tracking_metrics(times, error, scenario.metrics.transient)
    after = times >= scenario.disturbances.outage_until
    return {
        "rmse": metrics.rmse.tolist(),
        "rmse_after_outage": rmse(error[:, after]).tolist(),
        "rmse_after_transient": metrics.rmse_after_transient.tolist(),
        "max_abs_error": metrics.max_abs_error.tolist(),
    }


def _summary(
    scenario: Scenario,
    arm: dict[str, object],
    controller: dict[str, object] | None,
    mode: dict[str, object],
) -> dict[str, object]:
    controller = controller or {"controller_cycle_us": _stats([])}
    return {
        **run_header(scenario),
        "outage_until": scenario.disturbances.outage_until,
        **mode,
        **arm["tracking"],
        "controller_cycle_us": controller["controller_cycle_us"],
        "round_trip_ms": arm["round_trip_ms"],
        "messages_lost": arm["messages_lost"],
        "commands_rejected": arm["commands_rejected"],
        "arm": arm,
        "controller_side": controller,
    }


def run_in_process(
    scenario: Scenario,
    options: CosimOptions | None = None,
    stop_controller_at: float | None = None,
    before_arm_step: Callable[[ArmSide, ControllerSide], None] | None = None,
    lcm: DrakeLcm | None = None,
) -> CosimResult:
    """Both sides in this process on one ``memq://`` LCM, stepped in lockstep (deterministic).

    Each period: the arm steps (and publishes its status), the messages are delivered, the
    controller answers, the messages are delivered. ``stop_controller_at`` (s) stops stepping
    the controller from then on (a dead controller); ``before_arm_step(arm, controller)`` runs
    before each arm step, e.g. to inject commands on :data:`COMMAND_CHANNEL` of ``lcm`` (by
    default a new ``DrakeLcm("memq://")``).
    """
    options = options or CosimOptions(lcm_url="memq://")
    lcm = lcm or DrakeLcm("memq://")
    meshcat = None
    if options.meshcat:
        from sot2_drake.views.replay import start_meshcat

        meshcat = start_meshcat()
        print(f"meshcat: {meshcat.web_url()}", flush=True)
    arm_log: list[str] = []
    controller_log: list[str] = []

    def log_arm(message: str) -> None:
        arm_log.append(message)
        _log("arm", message)

    controller = ControllerSide(scenario, lcm, log=controller_log.append)
    arm = ArmSide(scenario, lcm, options.command_timeout, meshcat, log=log_arm)
    steps = round(scenario.duration / scenario.control_period)
    start = time.perf_counter()
    for _ in range(steps):
        if before_arm_step is not None:
            before_arm_step(arm, controller)
        arm.step()
        arm.poll()
        if stop_controller_at is None or arm.time <= stop_controller_at + 1e-9:
            controller.step()
        arm.poll()
    wall = time.perf_counter() - start
    arm.finish()
    logs = arm.logs()
    mode = {"lcm_url": "memq://", "processes": 1, "wall_time_s": wall,
            "realtime_factor": scenario.duration / wall if wall > 0 else math.inf}
    summary = _summary(scenario, arm.report(), controller.report(), mode)
    return CosimResult(summary, logs, arm.side.recipe, arm_log, controller_log)


# ---- two processes


def _child_command(role: str, scenario: Scenario, options: CosimOptions, report: Path,
                   logs: Path | None = None) -> list[str]:
    command = [
        sys.executable, "-m", "sot2_drake.deploy.cosim", role, scenario.source,
        "--controller", scenario.controller, "--seed", str(scenario.seed),
        "--duration", repr(scenario.duration), "--lcm", options.lcm_url,
        "--report", str(report),
    ]
    if role == "arm":
        command += ["--command-timeout", repr(options.command_timeout)]
        if logs is not None:
            command += ["--logs", str(logs)]
        if options.meshcat:
            command.append("--meshcat")
    return command


def _forward(stream, lines: list[str], ready: threading.Event | None) -> None:
    """Copies a child's output lines (prefixed by the child) to our stderr and keeps them."""
    for raw in stream:
        line = raw.rstrip("\n")
        if ready is not None and line == "ready":
            ready.set()
            continue
        lines.append(line)
        print(line, file=sys.stderr, flush=True)
    if ready is not None:
        ready.set()


@dataclass
class CosimProcesses:
    """The two child processes of a co-simulation (see :func:`start_processes`)."""

    controller: subprocess.Popen
    arm: subprocess.Popen
    directory: Path
    arm_log: list[str]
    controller_log: list[str]
    threads: list[threading.Thread]

    def kill(self) -> None:
        """Kills both processes (those still running) and reaps them."""
        for process in (self.arm, self.controller):
            if process.poll() is None:
                process.kill()
            process.wait()

    def wait(self, timeout: float) -> dict[str, int | None]:
        """Waits for both (the arm first); kills what is still running after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        codes: dict[str, int | None] = {}
        for name in ("arm", "controller"):
            process = getattr(self, name)
            try:
                codes[name] = process.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
                codes[name] = None
        for thread in self.threads:
            thread.join(timeout=5.0)
        return codes


def start_processes(scenario: Scenario, options: CosimOptions, directory: Path) -> CosimProcesses:
    """Starts the controller, waits until it listens, then starts the arm (real time)."""
    check_lcm_url(options.lcm_url)
    if options.lcm_url == "memq://":
        raise ValueError("--lcm memq:// runs in one process; use run_in_process")
    environment = {**os.environ, "PYTHONUNBUFFERED": "1"}
    controller_log: list[str] = []
    arm_log: list[str] = []
    ready = threading.Event()
    controller = subprocess.Popen(
        _child_command("controller", scenario, options, directory / "controller.json"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=environment,
    )
    threads = [threading.Thread(target=_forward, daemon=True,
                                args=(controller.stdout, controller_log, ready))]
    threads[0].start()
    if not ready.wait(options.startup_timeout) or controller.poll() is not None:
        controller.kill()
        controller.wait()
        detail = controller_log[-1] if controller_log else "no output"
        raise SimulationError(f"the controller process did not start: {detail}")
    arm = subprocess.Popen(
        _child_command("arm", scenario, options, directory / "arm.json", directory / "arm.npz"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=environment,
    )
    threads.append(threading.Thread(target=_forward, daemon=True,
                                    args=(arm.stdout, arm_log, None)))
    threads[1].start()
    return CosimProcesses(controller, arm, directory, arm_log, controller_log, threads)


def collect(scenario: Scenario, processes: CosimProcesses,
            codes: dict[str, int | None], lcm_url: str) -> CosimResult:
    """The summary of a finished two-process run, from the children's reports and logs."""
    directory = processes.directory
    arm_report = directory / "arm.json"
    if not arm_report.is_file():
        detail = processes.arm_log[-1] if processes.arm_log else "no output"
        raise SimulationError(f"the arm process failed (exit {codes.get('arm')}): {detail}")
    arm = json.loads(arm_report.read_text())
    controller_report = directory / "controller.json"
    controller = (json.loads(controller_report.read_text()) if controller_report.is_file()
                  else None)
    with np.load(directory / "arm.npz") as data:
        names = sorted({key.split("/")[0] for key in data.files})
        logs = {name: (data[f"{name}/times"], data[f"{name}/data"]) for name in names}
    mode = {"lcm_url": lcm_url, "processes": 2, "wall_time_s": arm.get("wall_time_s"),
            "realtime_factor": arm.get("realtime_factor"), "exit_codes": codes}
    summary = _summary(scenario, arm, controller, mode)
    recipe = scenario.arm.recipe(scenario.base_directory)
    return CosimResult(summary, logs, recipe, processes.arm_log, processes.controller_log, codes)


def run_two_processes(scenario: Scenario, options: CosimOptions) -> CosimResult:
    """The arm and the controller as two processes over ``options.lcm_url`` (UDP multicast)."""
    with tempfile.TemporaryDirectory(prefix="sot2_cosim_") as name:
        processes = start_processes(scenario, options, Path(name))
        try:
            codes = processes.wait(timeout=scenario.duration * 3.0 + options.startup_timeout)
        except BaseException:  # e.g. Ctrl-C: leave no child behind
            processes.kill()
            raise
        result = collect(scenario, processes, codes, options.lcm_url)
    failed = {role: code for role, code in codes.items() if code != 0}
    if failed:
        raise SimulationError(
            "co-simulation process failed: "
            + ", ".join(f"{role} exit {code}" for role, code in failed.items())
        )
    return result


def run_cosim(scenario: Scenario, options: CosimOptions) -> CosimResult:
    """Runs in one process for ``memq://``, else as two processes."""
    check_lcm_url(options.lcm_url)
    if options.lcm_url == "memq://":
        return run_in_process(scenario, options)
    return run_two_processes(scenario, options)


def _triple(stats: dict[str, float | int | None], spec: str, unit: str) -> str:
    if not stats["count"]:
        return "none measured"
    return ", ".join(f"{key} {stats[key]:{spec}} {unit}" for key in ("median", "p99", "max"))


def format_summary(summary: dict[str, object]) -> str:
    """The printed summary: per-joint RMSE, controller cycle and round trip vs the paper."""
    rmse_all, after = summary["rmse"], summary["rmse_after_outage"]
    transient = summary["rmse_after_transient"]
    outage, window = summary["outage_until"], summary["transient"]
    lines = [
        f"{summary['scenario']}: controller {summary['controller']}, seed {summary['seed']}, "
        f"{summary['duration']:g} s over {summary['lcm_url']} ({summary['processes']} "
        f"process{'es' if summary['processes'] != 1 else ''})",
        f"{'joint':>5}  {'RMSE (rad)':>12}  {f'RMSE t>={outage:g}s':>14}  "
        f"{f'RMSE t>={window:g}s':>14}",
    ]
    for j, (a, b, c) in enumerate(zip(rmse_all, after, transient, strict=True)):
        lines.append(f"{j + 1:>5}  {a:>12.6f}  {b:>14.6f}  {c:>14.6f}")
    cycle, trip = summary["controller_cycle_us"], summary["round_trip_ms"]
    lines.append(
        f"controller cycle: {_triple(cycle, '.0f', 'µs')} ({cycle['count']} cycles; the "
        "paper's longest response time: 2 ms)"
    )
    lines.append(
        f"round trip status→command: {_triple(trip, '.3f', 'ms')} ({trip['count']} answered)"
    )
    arm = summary["arm"]
    lines.append(
        f"messages lost: {summary['messages_lost']}; commands accepted "
        f"{arm['commands_accepted']}, rejected {summary['commands_rejected']}; controller "
        f"losses: {len(arm['command_losses'])}"
    )
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# The child processes: python -m sot2_drake.deploy.cosim arm|controller SCENARIO ...


def fine_timer_slack() -> bool:
    """Sets this process's timer slack to 1 µs (Linux), so short sleeps last ~15 µs, not ~65."""
    try:
        import ctypes

        return ctypes.CDLL(None).prctl(29, 1000, 0, 0, 0) == 0  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False


def _run_arm(scenario: Scenario, args: argparse.Namespace) -> int:
    fine_timer_slack()
    lcm = DrakeLcm(args.lcm)
    meshcat = None
    if args.meshcat:
        from sot2_drake.views.replay import start_meshcat

        meshcat = start_meshcat()
        _log("arm", f"meshcat: {meshcat.web_url()}")
    arm = ArmSide(scenario, lcm, args.command_timeout, meshcat,
                  status_channel=args.status_channel, command_channel=args.command_channel)
    steps = round(scenario.duration / scenario.control_period)
    _log("arm", f"running {scenario.duration:g} s in real time, status on "
                f"{args.status_channel}, commands on {args.command_channel}, {args.lcm}")
    start = time.perf_counter()
    for k in range(steps):
        target = start + k * scenario.control_period
        arm.poll(until=target)
        arm.late.append(max(time.perf_counter() - target, 0.0))
        arm.step()
    arm.poll(until=time.perf_counter() + 0.02)  # the answer to the last status
    wall = time.perf_counter() - start
    arm.finish()
    report = {**arm.report(), "wall_time_s": wall,
              "realtime_factor": scenario.duration / wall if wall > 0 else math.inf}
    if args.logs:
        arrays = {}
        for name, (times, data) in arm.logs().items():
            arrays[f"{name}/times"], arrays[f"{name}/data"] = times, data
        np.savez_compressed(args.logs, **arrays)
    Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
    _log("arm", f"done: {len(arm.sent)} statuses sent, {report['commands_accepted']} commands "
                f"applied, {report['commands_rejected']} rejected")
    return 0


def _run_controller(scenario: Scenario, args: argparse.Namespace) -> int:
    lcm = DrakeLcm(args.lcm)
    origin = None if args.time_origin == "first" else 0.0
    controller = ControllerSide(scenario, lcm, time_origin=origin,
                                status_channel=args.status_channel,
                                command_channel=args.command_channel)
    lcm.HandleSubscriptions(0)  # joins the multicast group before the arm starts
    print("ready", flush=True)
    started = time.perf_counter()
    end = scenario.duration - 1.5 * scenario.control_period
    code = 0
    while True:
        lcm.HandleSubscriptions(10)
        while lcm.HandleSubscriptions(0) > 0:
            pass
        controller.step()
        status_time = controller.status_time
        if status_time is not None and status_time >= end:
            break
        last = controller.last_status_wall
        idle = time.perf_counter() - (last if last is not None else started)
        if idle > (args.idle_timeout if last is not None else args.startup_timeout):
            _log("controller", f"no status for {idle:.1f} s: stopping")
            code = 1
            break
    report = controller.report()
    Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
    _log("controller", f"done: {controller.statuses_received} statuses, cycle "
                       f"{_triple(report['controller_cycle_us'], '.0f', 'µs')}")
    return code


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sot2_drake.deploy.cosim",
        description="One side of a co-simulation (sot2-drake cosim starts both).",
    )
    parser.add_argument("role", choices=("arm", "controller"))
    parser.add_argument("scenario")
    parser.add_argument("--controller")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--duration", type=float)
    parser.add_argument("--lcm", default=DEFAULT_LCM_URL)
    parser.add_argument("--report", required=True, help="JSON file for this side's report")
    parser.add_argument("--logs", help="arm: .npz file for the logs")
    parser.add_argument("--command-timeout", type=float, default=DEFAULT_COMMAND_TIMEOUT)
    parser.add_argument("--meshcat", action="store_true")
    parser.add_argument("--time-origin", choices=("zero", "first"), default="zero",
                        help="controller clock: status utime as is (zero), or from the first "
                             "status (first: a real driver)")
    parser.add_argument("--status-channel", default=STATUS_CHANNEL)
    parser.add_argument("--command-channel", default=COMMAND_CHANNEL)
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    parser.add_argument("--idle-timeout", type=float, default=1.0)
    args = parser.parse_args(argv)
    try:
        check_lcm_url(args.lcm)
        scenario = with_overrides(load_scenario(args.scenario), controller=args.controller,
                                  seed=args.seed, duration=args.duration)
        run = _run_arm if args.role == "arm" else _run_controller
        return run(scenario, args)
    except (ValueError, SimulationError) as error:
        _log(args.role, f"error: {error}")
        return 2 if isinstance(error, ValueError) else 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
