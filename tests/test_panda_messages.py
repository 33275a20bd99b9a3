"""The Panda's LCM message set (``driver: {messages: panda}``): the bytes against Drake's LCM
types and ``PandaStatusSender``, a lockstep run that equals the iiwa set's, and the bad input
(a command of another control mode, a status of another joint count, an unknown set)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from cosim_helpers import short_5_4
from drake import lcmt_iiwa_status, lcmt_panda_command, lcmt_panda_status
from pydrake.lcm import DrakeLcm
from pydrake.manipulation import PandaStatusSender
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmPublisherSystem

from sot2_drake.core.checks import ScenarioError
from sot2_drake.deploy.controller_side import ControllerSide
from sot2_drake.deploy.cosim import run_in_process
from sot2_drake.deploy.messages import (
    COMMAND_CHANNEL,
    PANDA,
    STATUS_CHANNEL,
    encode_status,
    message_set,
)
from sot2_drake.deploy.panda_messages import (
    PANDA_COMMAND_CHANNEL,
    PANDA_STATUS_CHANNEL,
    decode_panda_status,
    encode_panda_status,
    encode_panda_torque_command,
    largest_panda_command,
    panda_command_problem,
    panda_status_reported_torque,
    panda_status_size,
)
from sot2_drake.deploy.processes import channels
from sot2_drake.scenario.schema import load_scenario, with_overrides, with_text

PANDA_TEXT = "driver: {messages: panda}"


def panda_status(utime: int, q, v, tau) -> lcmt_panda_status:
    """The status the module's docstring describes, built field by field."""
    n = len(q)
    message = lcmt_panda_status()
    message.utime, message.num_joints = utime, n
    message.joint_position = message.joint_position_desired = list(q)
    message.joint_velocity = list(v)
    message.joint_velocity_desired = message.joint_acceleration_desired = [0.0] * n
    message.joint_torque = message.joint_torque_desired = list(tau)
    message.joint_torque_external = [0.0] * n
    message.robot_mode = lcmt_panda_status.kMove
    message.robot_utime = utime
    message.control_mode = lcmt_panda_status.CONTROL_MODE_TORQUE
    return message


def test_a_status_not_under_torque_control_reports_no_torque_applied():
    """A Panda idle, in a reflex or stopped by the user (robot_mode other than kMove), or in
    another control mode, applies no command: its reported torque is zero, as in an outage."""
    q, v, tau = np.full(7, 0.1), np.full(7, 0.2), np.arange(1.0, 8.0)
    message = panda_status(5, q, v, tau)
    np.testing.assert_array_equal(panda_status_reported_torque(message.encode()), tau)
    for mode in (lcmt_panda_status.kIdle, lcmt_panda_status.kReflex,
                 lcmt_panda_status.kUserStopped, lcmt_panda_status.kOther):
        message.robot_mode = mode
        np.testing.assert_array_equal(panda_status_reported_torque(message.encode()),
                                      np.zeros(7))
    message.robot_mode = lcmt_panda_status.kMove
    message.control_mode = lcmt_panda_status.CONTROL_MODE_POSITION
    np.testing.assert_array_equal(panda_status_reported_torque(message.encode()), np.zeros(7))


def test_the_panda_status_is_lcm_encode_and_what_drakes_status_sender_sends():
    rng = np.random.default_rng(3)
    for n in (1, 3, 7):
        q, v, tau = rng.normal(size=(3, n))
        utime = int(rng.integers(0, 2**62))
        data = encode_panda_status(utime, np.concatenate((q, v, tau)))
        assert data == panda_status(utime, q, v, tau).encode()
        assert len(data) == panda_status_size(n)
        decoded = lcmt_panda_status.decode(data)
        got_utime, state = decode_panda_status(data)
        assert got_utime == decoded.utime == utime and state.dtype == np.float64
        np.testing.assert_array_equal(state, [*decoded.joint_position, *decoded.joint_velocity])
        np.testing.assert_array_equal(panda_status_reported_torque(data),
                                      decoded.joint_torque_desired)
        for bad in (data[:-1], data + b"\0", data[:19], b"\0" * len(data),
                    data[:16] + b"\xff" * 4 + data[20:]):
            with pytest.raises(ValueError, match="lcmt_panda_status"):
                decode_panda_status(bad)
    assert decode_panda_status(lcmt_panda_status().encode()) == (0, None)  # the empty status
    with pytest.raises(ValueError):  # an iiwa status is not a Panda status
        decode_panda_status(encode_status(1000, np.zeros(9)))

    # Drake's PandaStatusSender (C++, published by LCM) with position_commanded = q: the same
    # arrays; the sender leaves robot_mode, robot_utime and control_mode at 0.
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    sender = builder.AddSystem(PandaStatusSender(3))
    publisher = builder.AddSystem(LcmPublisherSystem.Make(
        "S", lcmt_panda_status, lcm, use_cpp_serializer=True))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    q, v, tau = np.array([0.1, -0.2, 0.3]), np.array([1.0, 0.0, -1.0]), np.array([5.0, 6.0, 7.0])
    inputs = {"position_commanded": q, "position_measured": q, "velocity_measured": v,
              "torque_commanded": tau}
    for name in inputs:
        builder.ExportInput(sender.GetInputPort(name), name)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    context.SetTime(1.25)  # exactly 1250000 µs (at 1.001 s the sender stamps 1000999)
    for name, value in inputs.items():
        diagram.GetInputPort(name).FixValue(context, value)
    received: list[bytes] = []
    lcm.Subscribe("S", received.append)
    diagram.ForcedPublish(context)
    lcm.HandleSubscriptions(0)
    drake = lcmt_panda_status.decode(received[0])
    ours = lcmt_panda_status.decode(encode_panda_status(1_250_000, np.concatenate((q, v, tau))))
    for name in lcmt_panda_status.__slots__:
        if name not in ("robot_mode", "robot_utime", "control_mode"):
            assert getattr(ours, name) == getattr(drake, name), name


def test_the_panda_command_is_lcm_encode_in_torque_mode_echoing_the_utime():
    rng = np.random.default_rng(5)
    torque = np.array([1.0, -2.0, 3.0])
    reference = lcmt_panda_command()
    reference.num_joint_torque, reference.joint_torque = 3, torque.tolist()
    reference.control_mode_expected = lcmt_panda_status.CONTROL_MODE_TORQUE
    for utime in [0, 1_001_000, 1_700_000_000_123_000, 2**63 - 1, -1,
                  *(int(u) for u in rng.integers(0, 2**62, 200))]:
        reference.utime = utime
        encoded = encode_panda_torque_command(utime, torque)
        assert encoded == reference.encode()
        command = lcmt_panda_command.decode(encoded)
        assert command.utime == utime
        assert (command.num_joint_position, command.num_joint_velocity) == (0, 0)
    assert len(reference.encode()) == 29 + 8 * 3
    full = lcmt_panda_command()
    full.num_joint_position = full.num_joint_velocity = full.num_joint_torque = 7
    full.joint_position = full.joint_velocity = full.joint_torque = [0.0] * 7
    assert len(full.encode()) == largest_panda_command(7)


def command(torques, mode=lcmt_panda_status.CONTROL_MODE_TORQUE, positions=(), velocities=(),
            utime=5000) -> lcmt_panda_command:
    message = lcmt_panda_command()
    message.utime, message.control_mode_expected = utime, mode
    message.num_joint_torque, message.joint_torque = len(torques), list(torques)
    message.num_joint_position, message.joint_position = len(positions), list(positions)
    message.num_joint_velocity, message.joint_velocity = len(velocities), list(velocities)
    return message


def test_panda_command_problem_reasons():
    def problem(message, n=2, tick=5):
        return panda_command_problem(message, n, tick=tick, now_tick=6, last_tick=4)

    assert problem(command([1.0, 2.0])) is None
    assert problem(command([1.0, 2.0], mode=lcmt_panda_status.CONTROL_MODE_POSITION)) == (
        "control_mode")
    assert problem(command([], mode=1, positions=[0.1, 0.2])) == "control_mode"
    assert problem(command([1.0, 2.0], positions=[0.1, 0.2])) == "control_mode"
    assert problem(command([1.0, 2.0], velocities=[0.0, 0.0])) == "control_mode"
    assert problem(command([1.0, 2.0], mode=4 | 1)) == "control_mode"
    assert problem(command([1.0, 2.0]), n=3) == "joint_count"
    assert problem(command([1.0, np.nan])) == "non_finite"
    assert problem(command([1.0, 2.0]), tick=7) == "time"
    assert problem(command([1.0, 2.0]), tick=3) == "time"


def test_the_panda_set_round_trips_a_run_as_the_iiwa_set_does(tmp_path):
    """Lockstep, 5.4 shortened: with the Panda set every status goes out on PANDA_STATUS and is
    answered on PANDA_COMMAND (torque mode, its utime echoed), nothing is lost or rejected,
    and the run is the iiwa set's bit for bit (both carry the doubles as they are)."""
    scenario = load_scenario(short_5_4(tmp_path, outage=0.1, duration=0.4, transient=0.2))
    iiwa = run_in_process(scenario)
    lcm = DrakeLcm("memq://")
    statuses: list[int] = []
    commands: list[lcmt_panda_command] = []
    lcm.Subscribe(PANDA_STATUS_CHANNEL, lambda data: statuses.append(
        lcmt_panda_status.decode(data).utime))
    lcm.Subscribe(PANDA_COMMAND_CHANNEL, lambda data: commands.append(
        lcmt_panda_command.decode(data)))
    for channel in (STATUS_CHANNEL, COMMAND_CHANNEL):
        lcm.Subscribe(channel, lambda data: pytest.fail("a message on an iiwa channel"))
    panda = run_in_process(with_text(scenario, PANDA_TEXT), lcm=lcm)
    assert panda.summary["messages"] == "panda" and iiwa.summary["messages"] == "iiwa"
    arm = panda.summary["arm"]
    assert panda.summary["messages_lost"] == 0 and panda.summary["commands_rejected"] == 0
    assert arm["commands_rejected_by_reason"] == {
        "joint_count": 0, "non_finite": 0, "time": 0, "control_mode": 0}
    assert arm["statuses_answered"] == round((0.4 - 0.1) / 0.001) + 1
    assert arm["commands_accepted"] == iiwa.summary["arm"]["commands_accepted"]
    assert statuses == [1000 * k for k in range(400)]
    assert [message.utime for message in commands] == statuses[99:]
    assert {(m.control_mode_expected, m.num_joint_position, m.num_joint_velocity,
             m.num_joint_torque) for m in commands} == {(4, 0, 0, 3)}
    for name, (times, data) in iiwa.logs.items():
        np.testing.assert_array_equal(panda.logs[name][0], times)
        rows = slice(1, None) if name == "command_link" else slice(None)  # 0: a CRC of bytes
        np.testing.assert_array_equal(panda.logs[name][1][rows], data[rows], err_msg=name)
    for key in ("rmse", "rmse_after_outage", "max_abs_error"):
        assert panda.summary[key] == iiwa.summary[key]


def test_commands_of_another_control_mode_are_rejected_and_counted_by_the_arm(tmp_path):
    scenario = with_text(load_scenario(short_5_4(tmp_path, outage=0.1, duration=0.3,
                                                 transient=0.2)), PANDA_TEXT)
    injected = {"joint_count": 0, "non_finite": 0, "time": 0, "control_mode": 0}
    kinds = ("control_mode", "joint_count", "non_finite", "time")

    def inject(arm, controller):
        k = arm.k
        if k < 150 or k % 5:
            return
        utime = (k - 1) * 1000
        kind = kinds[(k // 5) % 4]
        if kind == "control_mode":  # a position command; torques in position mode
            message = (command([], mode=1, positions=[1.0, 1.0, 1.0], utime=utime) if k % 2
                       else command([1.0, 1.0, 1.0], mode=1, utime=utime))
        elif kind == "joint_count":
            message = command([1.0] * 7, utime=utime)
        elif kind == "non_finite":
            message = command([1.0, np.inf, 1.0], utime=utime)
        else:
            message = command([1.0, 1.0, 1.0], utime=(k + 5) * 1000)
        injected[kind] += 1
        lcm.Publish(arm.command_channel, message.encode())
        arm.poll()  # delivered after the controller's command: the newest the arm has

    lcm = DrakeLcm("memq://")
    result = run_in_process(scenario, lcm=lcm, before_arm_step=inject)
    arm = result.summary["arm"]
    assert arm["commands_rejected_by_reason"] == injected
    assert injected["control_mode"] >= 7
    assert result.summary["commands_rejected"] == sum(injected.values())
    _, actuation = result.logs["actuation"]
    assert np.all(np.isfinite(actuation))
    assert not np.any(np.all(actuation.T == [1.0, 1.0, 1.0], axis=1))


def test_a_panda_status_of_another_joint_count_stops_the_controller_in_one_line(tmp_path):
    scenario = with_overrides(with_text(load_scenario(
        short_5_4(tmp_path, outage=0.001, duration=0.2, transient=0.1)), PANDA_TEXT),
        controller="smc")
    lcm = DrakeLcm("memq://")
    controller = ControllerSide(scenario, lcm, log=lambda message: None)
    assert (controller.status_channel, controller.command_channel) == ("PANDA_STATUS",
                                                                       "PANDA_COMMAND")
    # Another type on the channel (an iiwa status) is not a Panda status: counted, ignored.
    iiwa_status = lcmt_iiwa_status()
    iiwa_status.num_joints = 3
    for name in ("joint_position_measured", "joint_position_commanded", "joint_position_ipo",
                 "joint_velocity_estimated", "joint_torque_measured",
                 "joint_torque_commanded", "joint_torque_external"):
        setattr(iiwa_status, name, [0.0] * 3)
    lcm.Publish("PANDA_STATUS", iiwa_status.encode())
    lcm.HandleSubscriptions(0)
    assert not controller.step() and controller.statuses_undecodable == 1
    lcm.Publish("PANDA_STATUS", encode_panda_status(0, np.zeros(21)))  # a 7-joint Panda
    lcm.HandleSubscriptions(0)
    with pytest.raises(ValueError) as error:
        controller.step()
    assert str(error.value) == ("the arm's status (lcmt_panda_status) has 7 joints; the "
                                "scenario's arm has 3")
    assert controller.commands_sent == 0  # nothing was answered


def test_driver_messages_is_checked_on_load_and_chooses_the_channels(tmp_path):
    scenario = load_scenario(short_5_4(tmp_path, outage=0.1, duration=0.3, transient=0.2))
    with pytest.raises(ScenarioError, match=r"driver: messages: unknown message set 'kuka'; "
                                            r"expected one of iiwa, panda$"):
        with_text(scenario, "driver: {messages: kuka}")
    with pytest.raises(ValueError, match="expected one of iiwa, panda"):
        message_set("kuka")
    assert message_set("panda") is PANDA
    panda = with_text(scenario, PANDA_TEXT)
    defaults = argparse.Namespace(status_channel=None, command_channel=None)
    assert channels(panda, defaults)[1:] == ("PANDA_STATUS", "PANDA_COMMAND")
    assert channels(scenario, defaults)[1:] == ("SOT2_ARM_STATUS", "SOT2_ARM_COMMAND")
    given = argparse.Namespace(status_channel="S", command_channel="C")
    assert channels(panda, given) == (PANDA, "S", "C")
