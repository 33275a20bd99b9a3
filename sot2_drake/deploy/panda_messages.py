"""Drake's Panda message set in torque mode, for an n-joint arm: ``lcmt_panda_status`` and
``lcmt_panda_command`` as drake-franka-driver speaks them with ``--control_mode=torque``
(channels ``PANDA_STATUS`` / ``PANDA_COMMAND``, its defaults), by hand like the iiwa set of
:mod:`.messages` (no message object on the controller's path; the bytes are exactly what the
LCM types' ``encode`` gives, tested both ways).

- The **status** (the arm's): ``joint_position`` = q, ``joint_velocity`` = q̇ (measured),
  ``joint_torque`` (measured, τ_J) = ``joint_torque_desired`` (τ_J_d) = τ, the torque the arm
  applies from the status on: the controller reads ``joint_torque_desired`` as its
  ``reported_torque``, one status late, as it reads the iiwa's ``joint_torque_commanded``.
  What Drake's ``PandaStatusSender`` sets from ``position_commanded`` = q,
  ``position_measured`` = q, ``velocity_measured`` = q̇ and ``torque_commanded`` = τ (the
  desired velocity and acceleration and the external torque zero), plus what the sender
  leaves at zero and a driver knows: ``robot_mode`` = ``kMove`` (under control),
  ``robot_utime`` = ``utime``, ``control_mode`` = ``CONTROL_MODE_TORQUE``;
  ``control_command_success_rate`` is not measured (0).
- The **command** (the controller's): torque mode, ``control_mode_expected`` =
  ``CONTROL_MODE_TORQUE``, no positions nor velocities (drake-franka-driver throws on a
  torque-mode command that carries either), ``num_joint_torque`` = n, and ``utime`` = the
  answered status's utime, exactly (drake-franka-driver stamps its status with the wall clock
  and expires a command whose utime is more than ``--expire_sec`` from its own clock: the echo
  is within the round trip).
"""

from __future__ import annotations

import struct

import numpy as np
from drake import lcmt_panda_command, lcmt_panda_status

PANDA_STATUS_CHANNEL = "PANDA_STATUS"
PANDA_COMMAND_CHANNEL = "PANDA_COMMAND"
CONTROL_MODE_TORQUE = lcmt_panda_status.CONTROL_MODE_TORQUE
ROBOT_MODE_MOVE = lcmt_panda_status.kMove
_STATUS_FINGERPRINT = lcmt_panda_status._get_packed_fingerprint()
_COMMAND_FINGERPRINT = lcmt_panda_command._get_packed_fingerprint()
_STATUS_HEADER = struct.Struct(">qi")  # utime, num_joints (after the 8-byte fingerprint)
_STATUS_PREFIX = struct.Struct(">8sqi")  # fingerprint, utime, num_joints
_STATUS_TAIL = struct.Struct(">dbqb")  # success rate, robot_mode, robot_utime, control_mode
# q, q_d, q̇, q̇_d, q̈_d, τ_J (measured), τ_J_d (desired), τ_ext: num_joints doubles each.
_STATUS_ARRAYS = 8
_VELOCITY, _TORQUE_DESIRED = 2, 6  # the arrays the controller reads besides q (0)
PANDA_REJECTION_REASONS = ("joint_count", "non_finite", "time", "control_mode")


def panda_status_size(num_joints: int) -> int:
    """Bytes of an encoded ``lcmt_panda_status`` of ``num_joints`` joints."""
    return 20 + _STATUS_ARRAYS * 8 * num_joints + _STATUS_TAIL.size


def panda_command_size(num_torques: int, num_positions: int = 0, num_velocities: int = 0) -> int:
    """Bytes of an encoded ``lcmt_panda_command`` with these many values of each kind."""
    return 29 + 8 * (num_torques + num_positions + num_velocities)


def largest_panda_command(num_joints: int) -> int:
    """The largest well-formed command of ``num_joints`` joints (positions, velocities and
    torques): what a link must carry to count, not drop, any command."""
    return panda_command_size(num_joints, num_joints, num_joints)


def encode_panda_status(utime: int, sample: np.ndarray) -> bytes:
    """The encoded ``lcmt_panda_status`` of the arm driver's sample ``sample`` = [q, q̇, τ]
    (n joints each) taken at ``utime`` (µs), the fields as the module says; byte for byte what
    ``lcmt_panda_status.encode`` gives for that message."""
    sample = np.asarray(sample, dtype=float)
    n = sample.size // 3
    q, v, tau = sample[:n], sample[n:2 * n], sample[2 * n:]
    zeros = np.zeros(n)
    arrays = np.concatenate((q, q, v, zeros, zeros, tau, tau, zeros)).astype(">f8")
    return (_STATUS_PREFIX.pack(_STATUS_FINGERPRINT, utime, n) + arrays.tobytes()
            + _STATUS_TAIL.pack(0.0, ROBOT_MODE_MOVE, utime, CONTROL_MODE_TORQUE))


def decode_panda_status(data: bytes) -> tuple[int, np.ndarray | None]:
    """(utime, [q, q̇]) of an encoded ``lcmt_panda_status``: the integer ``utime``, and its
    ``joint_position`` and ``joint_velocity`` as one float64 array, or None for an empty
    status (num_joints = 0). Read in place; bytes that are not exactly one such message
    (another type's fingerprint, truncated, trailing bytes, a negative count) raise
    ``ValueError``."""
    if len(data) < 20 or data[:8] != _STATUS_FINGERPRINT:
        raise ValueError("not an lcmt_panda_status (fingerprint or size)")
    utime, n = _STATUS_HEADER.unpack_from(data, 8)
    if n < 0 or len(data) != panda_status_size(n):
        raise ValueError(f"not an lcmt_panda_status ({len(data)} bytes for {n} joints)")
    if n == 0:
        return utime, None
    # joint_position, joint_position_desired, joint_velocity: rows 0 and 2 (one copy)
    arrays = np.frombuffer(data, dtype=">f8", count=(_VELOCITY + 1) * n, offset=20)
    return utime, arrays.reshape(_VELOCITY + 1, n)[::_VELOCITY].astype(np.float64).ravel()


def panda_status_reported_torque(data: bytes) -> np.ndarray:
    """``joint_torque_desired`` (libfranka's τ_J_d: the commanded torque, without the gravity
    the driver adds) of an encoded ``lcmt_panda_status`` that :func:`decode_panda_status`
    accepted and found not empty: the torque the arm applies from that status on. Zero when
    the arm is not under torque control (``robot_mode`` other than ``kMove``, e.g. idle, a
    reflex or the user stop, or ``control_mode`` other than torque): no command is applied
    then, so a compensator reading it stops learning as in an outage."""
    n = _STATUS_HEADER.unpack_from(data, 8)[1]
    _, robot_mode, _, control_mode = _STATUS_TAIL.unpack_from(data, len(data) - _STATUS_TAIL.size)
    if robot_mode != ROBOT_MODE_MOVE or control_mode != CONTROL_MODE_TORQUE:
        return np.zeros(n)
    return np.frombuffer(data, dtype=">f8", count=n,
                         offset=20 + _TORQUE_DESIRED * 8 * n).astype(np.float64)


def encode_panda_torque_command(utime: int, torque: np.ndarray) -> bytes:
    """The encoded torque-mode ``lcmt_panda_command`` answering the status of ``utime``: utime
    = that integer, exactly, no positions nor velocities, num_joint_torque = n, joint_torque =
    ``torque``, control_mode_expected = ``CONTROL_MODE_TORQUE``; byte for byte what
    ``lcmt_panda_command.encode`` gives for that message."""
    torque = np.asarray(torque, dtype=">f8")
    header = struct.pack(">8sqiii", _COMMAND_FINGERPRINT, utime, 0, 0, torque.size)
    return header + torque.tobytes() + struct.pack(">b", CONTROL_MODE_TORQUE)


def panda_command_problem(message: lcmt_panda_command, num_joints: int, tick: int,
                          now_tick: int, last_tick: int) -> str | None:
    """Why a Panda command must not be applied by a torque-mode driver (one of
    :data:`PANDA_REJECTION_REASONS`), or None.

    ``control_mode``: ``control_mode_expected`` is not ``CONTROL_MODE_TORQUE``, or the command
    carries positions or velocities (drake-franka-driver throws on either in torque mode; Drake's
    ``PandaCommandReceiver`` aborts the process on the first); ``joint_count``:
    ``num_joint_torque`` ≠ n or an array of the wrong length; ``non_finite``: a NaN or infinite
    torque; ``time``: the command answers a status ``tick`` that the arm has not sent yet
    (> ``now_tick``) or an older one than the last accepted command's.
    """
    if (message.control_mode_expected != CONTROL_MODE_TORQUE
            or message.num_joint_position != 0 or len(message.joint_position) != 0
            or message.num_joint_velocity != 0 or len(message.joint_velocity) != 0):
        return "control_mode"
    if message.num_joint_torque != num_joints or len(message.joint_torque) != num_joints:
        return "joint_count"
    if not np.all(np.isfinite(message.joint_torque)):
        return "non_finite"
    if tick > now_tick or tick < last_tick:
        return "time"
    return None
