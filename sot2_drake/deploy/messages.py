"""The LCM side of the co-simulation: channels and URL, Drake's iiwa messages adapted to an
n-joint arm (the arm's torque-command receiver that rejects and counts bad commands and its
status sender; the controller's wire format: :func:`decode_status` to the estimated state and
:func:`encode_torque_command`, which echoes the status utime exactly), the message sets the
scenario's ``driver.messages`` chooses between (:class:`MessageSet`: :data:`IIWA`, and
:data:`PANDA` of :mod:`.panda_messages`), and the helpers both sides share. Each side
decodes the messages it receives in its own LCM subscription, which counts and drops garbage
bytes: the arm sets the newest valid command on its diagram's input port, the controller the
newest status's state."""

from __future__ import annotations

import json
import math
import re
import struct
import sys
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status, lcmt_panda_command, lcmt_panda_status
from pydrake.common.containers import namedview
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    LeafSystem,
    State,
)

from sot2_drake.core.metrics import rmse, tracking_metrics
from sot2_drake.deploy.panda_messages import (
    PANDA_COMMAND_CHANNEL,
    PANDA_REJECTION_REASONS,
    PANDA_STATUS_CHANNEL,
    decode_panda_status,
    encode_panda_status,
    encode_panda_torque_command,
    largest_panda_command,
    panda_command_problem,
    panda_status_reported_torque,
    panda_status_size,
)
from sot2_drake.scenario.controller_config import DRIVER_MESSAGE_SETS
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import LoopSide

DEFAULT_LCM_URL = "udpm://239.241.129.92:20185?ttl=0"
"""UDP multicast on this host only (ttl = 0), on a group and port away from LCM's default."""
STATUS_CHANNEL = "SOT2_ARM_STATUS"
COMMAND_CHANNEL = "SOT2_ARM_COMMAND"
DEFAULT_COMMAND_TIMEOUT = 0.05
"""Seconds without a valid command after which the arm applies zero torque (50 periods)."""
_STATUS_FINGERPRINT = lcmt_iiwa_status._get_packed_fingerprint()
_COMMAND_FINGERPRINT = lcmt_iiwa_command._get_packed_fingerprint()
_STATUS_HEADER = struct.Struct(">qi")  # utime, num_joints (after the 8-byte fingerprint)
_STATUS_PREFIX = struct.Struct(">8sqi")  # fingerprint, utime, num_joints
_STATUS_ARRAYS = 7  # measured q, estimated q̇, commanded q, ipo q, measured/commanded/ext. τ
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
        "rejected_control_mode",  # (the Panda set's: a command for another control mode)
        "lost",  # 1 while no valid command for >= timeout: zero torque
        "losses",  # how many times the link was lost
        "lost_since",  # when the last loss was detected (NaN: never)
    ],
)

REJECTION_REASONS = ("joint_count", "non_finite", "time")
"""The iiwa set's reasons (:func:`command_problem`); the Panda set adds ``control_mode``."""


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


def _fingerprint(message: object) -> float:
    return float(zlib.crc32(message.encode()))


class TorqueCommandReceiver(LeafSystem):
    """The arm driver's command input: the newest valid torque command, or zero torque.

    Every ``period`` (an unrestricted update at t_k = k·period, so the discrete updates at t_k,
    e.g. the arm's status sample, see its result) it looks at the newest command of
    ``messages`` (a :class:`MessageSet`, default :data:`IIWA`: ``lcmt_iiwa_command``; the input
    port is named after the type) on its input (the arm side sets the newest it received). A
    command it has not seen before is checked by the set's ``command_problem``
    (:func:`command_problem` for the iiwa); a valid one is latched into ``generalized_force``
    (joint order) and held, an invalid one is counted by reason and never applied. Its
    ``utime`` must echo the status it answers (a status tick, ``round(utime·1e-6 / period)``).
    Zero torque is output before the first valid command, and after ``timeout`` seconds (arm
    time) without one: the link is then *lost* (``lost`` = 1) until a valid command arrives again.
    ``command_link`` is the bookkeeping vector (:data:`_Link` fields: counts, times, ``lost``).

    .. pydrake_system::

        name: TorqueCommandReceiver
        input_ports:
        - lcmt_iiwa_command
        output_ports:
        - generalized_force
        - command_link
    """

    def __init__(self, num_joints: int, period: float, timeout: float,
                 messages: MessageSet | None = None) -> None:
        super().__init__()
        if not (timeout > 0.0 and math.isfinite(timeout)):
            raise ValueError(f"command timeout must be > 0 s, got {timeout}")
        self._n, self._period, self._timeout = int(num_joints), float(period), float(timeout)
        self.messages = messages = messages or IIWA
        self._problem = messages.command_problem
        empty = messages.command_type()
        self._message = self.DeclareAbstractInputPort(
            messages.command_port, AbstractValue.Make(empty)
        )
        link = _Link(np.zeros(len(_Link._fields)))
        link.fingerprint = _fingerprint(empty)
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
            problem = self._problem(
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


def encode_status(utime: int, sample: np.ndarray) -> bytes:
    """The encoded ``lcmt_iiwa_status`` of the arm driver's sample ``sample`` = [q, q̇, τ] (n
    joints each) taken at ``utime`` (µs): num_joints = n, measured position q, estimated
    velocity q̇, commanded position = ipo position = q, measured and commanded torque = τ (the
    torque applied from the sample on), zero external torque; byte for byte what
    ``lcmt_iiwa_status.encode`` gives for that message."""
    sample = np.asarray(sample, dtype=float)
    n = sample.size // 3
    q, v, tau = sample[:n], sample[n:2 * n], sample[2 * n:]
    arrays = np.concatenate((q, v, q, q, tau, tau, np.zeros(n))).astype(">f8")
    return _STATUS_PREFIX.pack(_STATUS_FINGERPRINT, utime, n) + arrays.tobytes()


# --------------------------------------------------------------------------------------------
# The controller's wire format: status in, command out


def status_size(num_joints: int) -> int:
    """Bytes of an encoded ``lcmt_iiwa_status`` of ``num_joints`` joints."""
    return 20 + _STATUS_ARRAYS * 8 * num_joints


def command_size(num_torques: int, num_positions: int = 0) -> int:
    """Bytes of an encoded ``lcmt_iiwa_command`` with these many torques and positions."""
    return 24 + 8 * (num_torques + num_positions)


def decode_status(data: bytes) -> tuple[int, np.ndarray | None]:
    """(utime, [q, q̇]) of an encoded ``lcmt_iiwa_status``: the integer ``utime``, and its
    measured positions and estimated velocities as one float64 array (the ``estimated_state``
    that Drake's ``IiwaStatusReceiver`` outputs), or None for an empty status (num_joints = 0,
    Drake's "no status yet").

    The same bytes ``lcmt_iiwa_status.decode`` reads (fingerprint, utime, num_joints, seven
    arrays of num_joints big-endian doubles), read in place: no message object, no tuples. Bytes
    that are not exactly one such message (another type's fingerprint, truncated, trailing
    bytes, a negative count) raise ``ValueError``.
    """
    if len(data) < 20 or data[:8] != _STATUS_FINGERPRINT:
        raise ValueError("not an lcmt_iiwa_status (fingerprint or size)")
    utime, n = _STATUS_HEADER.unpack_from(data, 8)
    if n < 0 or len(data) != status_size(n):
        raise ValueError(f"not an lcmt_iiwa_status ({len(data)} bytes for {n} joints)")
    if n == 0:
        return utime, None
    return utime, np.frombuffer(data, dtype=">f8", count=2 * n, offset=20).astype(np.float64)


def status_commanded_torque(data: bytes) -> np.ndarray:
    """``joint_torque_commanded`` of an encoded ``lcmt_iiwa_status`` that
    :func:`decode_status` accepted and found not empty: the torque the arm applies from that
    status on."""
    n = _STATUS_HEADER.unpack_from(data, 8)[1]
    return np.frombuffer(data, dtype=">f8", count=n, offset=20 + 5 * 8 * n).astype(np.float64)


def encode_torque_command(utime: int, torque: np.ndarray) -> bytes:
    """The encoded torque-only ``lcmt_iiwa_command`` answering the status of ``utime``: utime
    = that integer, exactly (Drake's ``IiwaCommandSender`` takes the time in seconds and
    truncates t·1e6, which turns the status 1001000 into 1000999), num_joints = 0 (no
    positions), num_torques = n, joint_torque = ``torque``; byte for byte what
    ``lcmt_iiwa_command.encode`` gives for that message."""
    torque = np.asarray(torque, dtype=">f8")
    header = struct.pack(">8sqii", _COMMAND_FINGERPRINT, utime, 0, torque.size)
    return header + torque.tobytes()


def largest_command(num_joints: int) -> int:
    """The largest well-formed ``lcmt_iiwa_command`` of ``num_joints`` joints."""
    return command_size(num_joints, num_joints)


# --------------------------------------------------------------------------------------------
# The message sets: what ``driver.messages`` chooses


@dataclass(frozen=True)
class MessageSet:
    """One LCM message set, both sides of it: the controller's (``decode_status`` → (utime,
    [q, q̇] or None), ``reported_torque`` of a decoded status, ``encode_command(utime, τ)``)
    and the simulated arm's (``encode_status(utime, [q, q̇, τ])``, ``command_type.decode``,
    ``command_problem`` and its ``rejection_reasons``), the default channels and the sizes a
    link must carry. Chosen by the scenario's ``driver.messages`` (:func:`message_set`)."""

    name: str
    status_type: type
    command_type: type
    status_channel: str
    command_channel: str
    encode_status: Callable[[int, np.ndarray], bytes]
    decode_status: Callable[[bytes], tuple[int, np.ndarray | None]]
    reported_torque: Callable[[bytes], np.ndarray]
    encode_command: Callable[[int, np.ndarray], bytes]
    command_problem: Callable[..., str | None]
    rejection_reasons: tuple[str, ...]
    status_size: Callable[[int], int]
    largest_command: Callable[[int], int]

    @property
    def command_port(self) -> str:
        """The name of the arm's command input (the command type's)."""
        return self.command_type.__name__

    def decode_command(self, data: bytes) -> object:
        """The command message of ``data`` (raises on bytes that are not one)."""
        return self.command_type.decode(data)


IIWA = MessageSet(
    "iiwa", lcmt_iiwa_status, lcmt_iiwa_command, STATUS_CHANNEL, COMMAND_CHANNEL,
    encode_status, decode_status, status_commanded_torque, encode_torque_command,
    command_problem, REJECTION_REASONS, status_size, largest_command,
)
"""Drake's iiwa set, torque only (:func:`decode_status`, :func:`encode_torque_command`, ...),
on ``SOT2_ARM_STATUS`` / ``SOT2_ARM_COMMAND``."""

PANDA = MessageSet(
    "panda", lcmt_panda_status, lcmt_panda_command, PANDA_STATUS_CHANNEL, PANDA_COMMAND_CHANNEL,
    encode_panda_status, decode_panda_status, panda_status_reported_torque,
    encode_panda_torque_command, panda_command_problem, PANDA_REJECTION_REASONS,
    panda_status_size, largest_panda_command,
)
"""Drake's Panda set in torque mode (:mod:`.panda_messages`), on drake-franka-driver's
``PANDA_STATUS`` / ``PANDA_COMMAND``."""

MESSAGE_SETS: dict[str, MessageSet] = {"iiwa": IIWA, "panda": PANDA}
assert tuple(MESSAGE_SETS) == DRIVER_MESSAGE_SETS


def message_set(name: str) -> MessageSet:
    """The :class:`MessageSet` named ``name`` (a scenario's ``driver.messages``)."""
    try:
        return MESSAGE_SETS[name]
    except KeyError:
        raise ValueError(f"driver.messages: unknown message set {name!r}; expected one of "
                         + ", ".join(MESSAGE_SETS)) from None


# --------------------------------------------------------------------------------------------
# What both sides share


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


def longest(values: Sequence[float], times: Sequence[float], count: int = 5,
            scale: float = 1.0) -> list[list[float]]:
    """The ``count`` largest ``values`` (times ``scale``) with their ``times``, largest first:
    where the worst cycles of a run fell."""
    data = np.asarray(values, dtype=float)
    order = np.argsort(data)[::-1][:count]
    return [[float(times[i]), float(data[i] * scale)] for i in order]


def format_stats(stats: dict[str, float | int | None], spec: str, unit: str) -> str:
    """"median …, p99 …, max … unit" of a :func:`summary_stats` result."""
    if not stats["count"]:
        return "none measured"
    return ", ".join(f"{key} {stats[key]:{spec}} {unit}" for key in ("median", "p99", "max"))


def log_line(role: str, message: str) -> None:
    print(f"[{role}] {message}", file=sys.stderr, flush=True)


def write_side_files(logs_path: str | None, logs: dict[str, tuple[np.ndarray, np.ndarray]],
                     report_path: str, report: dict[str, object]) -> None:
    """One side's files at its end: its logs as ``NAME/times`` and ``NAME/data`` arrays of a
    compressed ``.npz`` (when ``logs_path`` is given) and its report as JSON."""
    if logs_path:
        arrays = {}
        for name, (times, data) in logs.items():
            arrays[f"{name}/times"], arrays[f"{name}/data"] = times, data
        np.savez_compressed(logs_path, **arrays)
    Path(report_path).write_text(json.dumps(report, indent=2) + "\n")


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
