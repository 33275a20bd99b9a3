"""The LCM side of the co-simulation: channels and URL, Drake's iiwa messages adapted to an
n-joint arm (the arm's torque-command receiver that rejects and counts bad commands and its
status sender; the controller's status-to-state and command sender, which echoes the status
utime exactly), and the helpers both sides share. Each side decodes the messages it receives
in its own LCM subscription, which counts and drops garbage bytes, and sets the newest valid
message on its diagram's input port."""

from __future__ import annotations

import math
import re
import sys
import zlib
from collections.abc import Callable, Sequence

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.common.containers import namedview
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    DiscreteValues,
    LeafSystem,
    State,
)

from sot2_drake.core.metrics import rmse, tracking_metrics
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import LoopSide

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
    ``lcmt_iiwa_command`` on its input (the arm side sets the newest it received). A command
    it has not seen before is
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
# The controller's adapters: status in, command out


class StatusToState(LeafSystem):
    """The controller's status input: ``estimated_state`` [q, q̇] of an ``lcmt_iiwa_status``.

    The measured positions and the estimated velocities of the newest status the controller
    took (the controller side sets its ``lcmt_iiwa_status`` input, a Python LCM message, each
    cycle); zeros for the empty status (num_joints = 0) the port holds before the first one.
    Drake's ``IiwaStatusReceiver`` does the same on the C++ message type; this one reads the
    message the controller's own subscription already decoded (and screened: garbage bytes
    never reach it), so no second decode and no C++ deserializer that throws on garbage.

    .. pydrake_system::

        name: StatusToState
        input_ports:
        - lcmt_iiwa_status
        output_ports:
        - estimated_state
    """

    def __init__(self, num_joints: int) -> None:
        super().__init__()
        self._n = int(num_joints)
        self._status = self.DeclareAbstractInputPort(
            "lcmt_iiwa_status", AbstractValue.Make(lcmt_iiwa_status())
        )
        self.DeclareVectorOutputPort(
            "estimated_state", 2 * self._n, self._calc,
            prerequisites_of_calc={self._status.ticket()},
        )

    def _calc(self, context: Context, output) -> None:
        message = self._status.Eval(context)
        if message.num_joints == 0:
            output.SetZero()
            return
        output.SetFromVector([*message.joint_position_measured, *message.joint_velocity_estimated])


class TorqueCommandSender(LeafSystem):
    """The controller's command output: a torque-only ``lcmt_iiwa_command`` that echoes the
    ``utime`` of the status it answers, exactly.

    ``lcmt_iiwa_command`` is utime = the ``lcmt_iiwa_status`` input's utime (the integer,
    carried through: Drake's ``IiwaCommandSender`` takes the time in seconds and truncates
    t·1e6, which turns the status 1001000 into 1000999), num_joints = 0 (no positions),
    num_torques = n, joint_torque = ``torque``.

    .. pydrake_system::

        name: TorqueCommandSender
        input_ports:
        - lcmt_iiwa_status
        - torque
        output_ports:
        - lcmt_iiwa_command
    """

    def __init__(self, num_joints: int) -> None:
        super().__init__()
        self._n = int(num_joints)
        self._status = self.DeclareAbstractInputPort(
            "lcmt_iiwa_status", AbstractValue.Make(lcmt_iiwa_status())
        )
        self._torque = self.DeclareVectorInputPort("torque", self._n)
        self.DeclareAbstractOutputPort(
            "lcmt_iiwa_command", lambda: AbstractValue.Make(lcmt_iiwa_command()), self._calc,
            prerequisites_of_calc={self._status.ticket(), self._torque.ticket()},
        )

    def _calc(self, context: Context, output: AbstractValue) -> None:
        message = lcmt_iiwa_command()
        message.utime = self._status.Eval(context).utime
        message.num_joints = 0
        message.num_torques = self._n
        message.joint_torque = self._torque.Eval(context).tolist()
        output.set_value(message)


# --------------------------------------------------------------------------------------------
# The two sides as diagrams with their simulators


def summary_stats(values: Sequence[float], scale: float = 1.0) -> dict[str, float | int | None]:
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


def log_line(role: str, message: str) -> None:
    print(f"[{role}] {message}", file=sys.stderr, flush=True)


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
