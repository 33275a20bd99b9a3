"""Co-simulation over LCM (`sot2-drake cosim`): timing, 5.4, two processes, faults."""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import re
import socket
import subprocess
import sys
import time
import weakref

import numpy as np
import pytest
from cosim_helpers import PAPER_5_4, Listener, random_udpm_url, short_5_4, udp_ports_bound
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.lcm import DrakeLcm

from sot2_drake.cli import main
from sot2_drake.core.metrics import rmse
from sot2_drake.deploy.controller_side import ControllerSide
from sot2_drake.deploy.cosim import (
    CosimOptions,
    collect,
    format_summary,
    run_in_process,
    start_processes,
)
from sot2_drake.deploy.messages import (
    COMMAND_CHANNEL,
    STATUS_CHANNEL,
    command_problem,
    decode_status,
    encode_status,
    encode_torque_command,
    status_size,
)
from sot2_drake.deploy.realtime import (
    IdleCollector,
    cosim_cpus,
    realtime_priority,
    wake_up_lateness,
)
from sot2_drake.deploy.transport import (
    SHORT_MESSAGE_MAX,
    DrakeLcmLink,
    UdpmLink,
    make_link,
    parse_udpm_url,
)
from sot2_drake.scenario.schema import load_scenario, scenario_from_text, with_overrides
from sot2_drake.scenario.wiring import simulate

SUMMARY_KEYS = ("rmse_after_outage", "controller_cycle_us", "round_trip_ms", "messages_lost",
                "commands_rejected")


def test_lockstep_is_the_single_diagram_with_one_period_of_delay(tmp_path):
    # A frictionless arm without disturbances (exact Coulomb friction would amplify the
    # rounding differences): the co-simulated loop equals build_diagram's loop with one more
    # period of command delay, to rounding.
    text = """
name: lockstep
arm: !PaperArmConfig {coulomb_friction: [0.0, 0.0, 0.0]}
controller: smc
initial_state: {on_reference: false, positions: [0.3, -0.2, 0.4]}
duration: 1.2
metrics: {transient: 1.0}
disturbances: {outage_until: 0.4, command_delay_periods: %d}
"""
    source = str(tmp_path / "lockstep.yaml")
    single = simulate(scenario_from_text(text % 1, source))
    cosim = run_in_process(scenario_from_text(text % 0, source))
    times, state = cosim.logs["state"]
    np.testing.assert_array_equal(times, single.logs["state"][0])
    np.testing.assert_allclose(state, single.logs["state"][1], rtol=0, atol=1e-8)
    summary = cosim.summary
    assert summary["arm"]["first_command_applied_at"] == pytest.approx(0.4)
    assert summary["messages_lost"] == 0 and summary["commands_rejected"] == 0
    assert summary["arm"]["commands_accepted"] == round((1.2 - 0.4) / 0.001)


@pytest.mark.parametrize("controller", ["smc", "t2"])
def test_the_in_process_run_of_a_deployment_scenario_predicts_the_lockstep_loop(
        tmp_path, controller):
    """With ``driver: {command_at_next_status: true}`` the one scenario file predicts its own
    co-simulated loop: ``simulate`` adds the period the driver takes to apply a command, the
    link has it, and the controllers believe it in both (the same inputs reach the compensator:
    its command one period back, the status one status late), so the two runs are the same to
    rounding (frictionless: exact Coulomb friction would amplify the rounding differences)."""
    text = f"""
name: deployment
arm: !PaperArmConfig {{coulomb_friction: [0.0, 0.0, 0.0]}}
controller: {controller}
initial_state: {{on_reference: false, positions: [0.3, -0.2, 0.4]}}
duration: 1.2
metrics: {{transient: 1.0}}
disturbances: {{outage_until: 0.4}}
driver: {{command_at_next_status: true, compensates_gravity: true}}
"""
    scenario = scenario_from_text(text, str(tmp_path / "deployment.yaml"))
    single = simulate(scenario)
    cosim = run_in_process(scenario)
    times, state = cosim.logs["state"]
    np.testing.assert_array_equal(times, single.logs["state"][0])
    np.testing.assert_allclose(state, single.logs["state"][1], rtol=0, atol=1e-8)
    assert cosim.summary["arm"]["first_command_applied_at"] == pytest.approx(0.4)


def test_in_process_5_4_tracks_like_the_single_diagram():
    # Paper 5.4 (t2, 2 s without control, base jitter + signal interference), shortened to 5 s.
    scenario = load_scenario(PAPER_5_4)
    scenario = dataclasses.replace(scenario, duration=5.0, metrics=dataclasses.replace(
        scenario.metrics, transient=4.0))
    single = simulate(scenario)
    cosim = run_in_process(scenario).summary
    for key in SUMMARY_KEYS:
        assert key in cosim
    assert cosim["arm"]["first_command_applied_at"] == pytest.approx(2.0)
    # The co-simulated loop has one more period of transport delay (and its own draws of the
    # signal interference). Observed relative differences: whole run ≤ 2.1e-4, after the
    # outage ≤ 1.1e-3 (joint 2: 1.2814 vs 1.2800), after the transient ≤ 2.6e-2 (joint 3:
    # 0.02375 vs 0.02314); bounded at ~2.5× those.
    times, error = single.logs["tracking_error"]
    after_outage = rmse(error[:3, times >= scenario.disturbances.outage_until])
    np.testing.assert_allclose(cosim["rmse"], single.metrics.rmse, rtol=5e-4)
    np.testing.assert_allclose(cosim["rmse_after_outage"], after_outage, rtol=3e-3)
    np.testing.assert_allclose(cosim["rmse_after_transient"],
                               single.metrics.rmse_after_transient, rtol=0.06)
    assert cosim["messages_lost"] == 0 and cosim["commands_rejected"] == 0
    # Lockstep: every status answered, one cycle each (the wall time is reported, not tested).
    assert cosim["controller_cycle_us"]["count"] == round(5.0 / 0.001)
    # The statuses of t = 1.999 s (outage − h) to 4.999 s, each answered.
    assert cosim["arm"]["statuses_answered"] == round((5.0 - 2.0) / 0.001) + 1


def test_a_stopped_controller_is_detected_within_the_timeout(tmp_path):
    path = short_5_4(tmp_path, outage=0.2, duration=1.0, transient=0.5)
    options = CosimOptions(lcm_url="memq://", command_timeout=0.03)
    result = run_in_process(load_scenario(path), options, stop_controller_at=0.6)
    arm = result.summary["arm"]
    (loss,) = arm["command_losses"]
    assert loss["detected_at"] - loss["last_command_at"] == pytest.approx(0.03, abs=1.5e-3)
    assert 0.6 <= loss["last_command_at"] <= 0.602
    assert arm["max_abs_torque_after_loss"] == 0.0
    assert any("controller lost" in line for line in result.arm_log)


def test_malformed_commands_are_rejected_and_counted_never_applied(tmp_path):
    path = short_5_4(tmp_path, outage=0.1, duration=0.5, transient=0.2)
    injected = {"joint_count": 0, "non_finite": 0, "time": 0}

    def bad(utime: int, torques: list[float], positions: list[float] | None = None):
        message = lcmt_iiwa_command()
        message.utime, message.num_torques, message.joint_torque = utime, len(torques), torques
        message.num_joints = len(positions or [])
        message.joint_position = positions or []
        return message

    def inject(arm, controller):
        k = arm.k
        if k < 150 or k % 7:
            return
        utime = (k - 1) * 1000
        kind = ("joint_count", "non_finite", "time")[(k // 7) % 3]
        if kind == "joint_count":
            message = bad(utime, [1.0, 2.0, 3.0, 4.0]) if k % 2 else bad(utime, [1.0] * 3, [0.0])
        elif kind == "non_finite":
            message = bad(utime, [1.0, np.nan, 3.0]) if k % 2 else bad(utime, [np.inf, 0.0, 0.0])
        else:
            message = bad((k + 5) * 1000, [1.0, 2.0, 3.0])  # answers a status not yet sent
        injected[kind] += 1
        lcm.Publish(COMMAND_CHANNEL, message.encode())
        arm.poll()  # delivered after the controller's command: the newest the arm has

    lcm = DrakeLcm("memq://")
    result = run_in_process(load_scenario(path), lcm=lcm, before_arm_step=inject)
    arm = result.summary["arm"]
    assert arm["commands_rejected_by_reason"] == injected
    assert result.summary["commands_rejected"] == sum(injected.values()) > 10
    _, actuation = result.logs["actuation"]
    assert np.all(np.isfinite(actuation))
    for torque in ([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]):
        assert not np.any(np.all(actuation.T == torque, axis=1))


def test_garbage_bytes_on_the_command_channel_are_counted_not_a_crash(tmp_path):
    path = short_5_4(tmp_path, outage=0.1, duration=0.5, transient=0.2)
    sent = {"garbage": 0}

    def inject(arm, controller):
        if arm.k >= 150 and arm.k % 11 == 0:
            lcm.Publish(COMMAND_CHANNEL, b"not an lcmt_iiwa_command")
            sent["garbage"] += 1
            arm.poll()  # the newest bytes on the channel are now the garbage

    lcm = DrakeLcm("memq://")
    result = run_in_process(load_scenario(path), lcm=lcm, before_arm_step=inject)
    arm = result.summary["arm"]
    assert sent["garbage"] > 10
    assert arm["commands_undecodable"] == sent["garbage"]
    _, actuation = result.logs["actuation"]
    assert np.all(np.isfinite(actuation))
    assert arm["command_losses"] == []  # the last valid command keeps the link alive


def test_command_problem_reasons():
    good = lcmt_iiwa_command()
    good.utime, good.num_torques, good.joint_torque = 5000, 2, [1.0, 2.0]
    assert command_problem(good, 2, tick=5, now_tick=6, last_tick=4) is None
    assert command_problem(good, 3, tick=5, now_tick=6, last_tick=4) == "joint_count"
    assert command_problem(good, 2, tick=7, now_tick=6, last_tick=4) == "time"
    assert command_problem(good, 2, tick=3, now_tick=6, last_tick=4) == "time"
    good.joint_torque = [1.0, float("nan")]
    assert command_problem(good, 2, tick=5, now_tick=6, last_tick=4) == "non_finite"


def status_message(utime: int, n: int = 3) -> lcmt_iiwa_status:
    """A stand-in driver's status: joint j at 0.1·j rad, at rest."""
    message = lcmt_iiwa_status()
    message.utime, message.num_joints = utime, n
    q = [0.1 * j for j in range(n)]
    message.joint_position_measured = message.joint_position_commanded = q
    message.joint_position_ipo = q
    message.joint_velocity_estimated = message.joint_torque_external = [0.0] * n
    message.joint_torque_measured = message.joint_torque_commanded = [0.0] * n
    return message


def test_the_command_echoes_the_status_utime_exactly():
    # Every utime of 20 s at 1 ms, the µs around them, and random large ones up to 2^62 µs
    # (a driver stamping Unix time is at ~1.7e15 µs): the command carries the integer, and its
    # bytes are lcmt_iiwa_command.encode's. (Through seconds and back without rounding,
    # 1001000 came back as 1000999.)
    rng = np.random.default_rng(14)
    utimes = [*range(0, 20_000_001, 1000), *range(1_000_990, 1_001_011),
              *(int(u) for u in rng.integers(0, 2**62, 2000)), 2**63 - 1, -1]
    torque = np.array([1.0, -2.0, 3.0])
    reference = lcmt_iiwa_command()
    reference.num_joints, reference.num_torques, reference.joint_torque = 0, 3, torque.tolist()
    echoed = []
    for utime in utimes:
        encoded = encode_torque_command(utime, torque)
        echoed.append(lcmt_iiwa_command.decode(encoded).utime)
        if utime % 997 == 0:
            reference.utime = utime
            assert encoded == reference.encode()
    assert echoed == utimes
    command = lcmt_iiwa_command.decode(encode_torque_command(5, torque))
    assert (command.num_joints, command.num_torques, command.joint_torque) == (0, 3, (1, -2, 3))


def test_decode_status_reads_what_lcm_decodes_and_rejects_the_rest():
    rng = np.random.default_rng(7)
    for n in (1, 3, 7):
        message = status_message(int(rng.integers(0, 2**62)), n)
        message.joint_position_measured = rng.normal(size=n).tolist()
        message.joint_velocity_estimated = rng.normal(size=n).tolist()
        data = message.encode()
        utime, state = decode_status(data)
        expected = lcmt_iiwa_status.decode(data)
        assert utime == expected.utime and state.dtype == np.float64
        np.testing.assert_array_equal(state, [*expected.joint_position_measured,
                                              *expected.joint_velocity_estimated])
        for bad in (data[:-1], data + b"\0", data[:19], b"\0" * len(data),
                    status_message(5, n).encode()[:8] + data[8:12] + b"\xff" * 4 + data[20:]):
            with pytest.raises(ValueError):
                decode_status(bad)
    assert decode_status(lcmt_iiwa_status().encode()) == (0, None)  # the empty status
    with pytest.raises(ValueError):
        decode_status(lcmt_iiwa_command().encode())


@pytest.mark.parametrize("origin", [0, 1_700_000_000_123_000])
def test_the_controller_answers_every_status_of_a_lockstep_driver_with_its_utime(
        tmp_path, origin):
    """A stand-in driver with its own clock (``--time-origin first``): it publishes one status
    and takes the command that answers it before the next; every status from the outage's
    end on gets exactly one command, echoing its utime."""
    path = short_5_4(tmp_path, outage=0.1, duration=2.1, transient=1.0)
    scenario = with_overrides(load_scenario(path), controller="smc")
    lcm = DrakeLcm("memq://")
    controller = ControllerSide(scenario, lcm, time_origin=None, log=lambda message: None)
    answers: list[int] = []
    lcm.Subscribe(COMMAND_CHANNEL, lambda data: answers.append(
        lcmt_iiwa_command.decode(data).utime))
    missing = []
    for k in range(2100):
        utime = origin + 1000 * k
        before = len(answers)
        lcm.Publish(STATUS_CHANNEL, status_message(utime).encode())
        lcm.HandleSubscriptions(0)
        controller.step()
        lcm.HandleSubscriptions(0)
        if k >= 99 and answers[before:] != [utime]:  # publishing from outage − h = 0.099 s
            missing.append((utime, answers[before:]))
    assert missing == []
    assert len(answers) == 2100 - 99
    assert controller.time_origin == origin * 1e-6


def test_a_driver_that_skips_or_repeats_statuses_gets_one_command_per_new_tick(tmp_path):
    """One step per status: a status after a gap is answered once (with its utime), a repeated
    one or one on the tick already answered (a jittered clock) not at all."""
    path = short_5_4(tmp_path, outage=0.001, duration=0.2, transient=0.1)
    scenario = with_overrides(load_scenario(path), controller="smc")
    lcm = DrakeLcm("memq://")
    controller = ControllerSide(scenario, lcm, log=lambda message: None)
    answers: list[int] = []
    lcm.Subscribe(COMMAND_CHANNEL, lambda data: answers.append(
        lcmt_iiwa_command.decode(data).utime))
    for utime in (0, 1000, 2000, 5000, 5000, 5400, 6000, 4000, 9000):
        lcm.Publish(STATUS_CHANNEL, status_message(utime).encode())
        lcm.HandleSubscriptions(0)
        controller.step()
        lcm.HandleSubscriptions(0)
    assert answers == [0, 1000, 2000, 5000, 6000, 9000]
    assert controller.time == pytest.approx(0.010)  # (9 + 1)·h: the updates at 9 h are done
    report = controller.report()
    assert report["commands_sent"] == 6 and report["controller_cycle_cpu_us"]["count"] == 6


def test_the_udpm_link_speaks_lcm_and_delivers_every_datagram():
    url = random_udpm_url()
    group, port, ttl = parse_udpm_url(url)
    assert (group, ttl) == ("239.241.129.92", 0)
    drake, link = DrakeLcm(url), UdpmLink(url, timestamps=True)
    try:
        from_drake, from_link, stamps = [], [], []
        link.subscribe("TO_LINK", from_drake.append)
        link.subscribe("TO_LINK", lambda data: stamps.append(
            (link.arrival_time(), time.perf_counter())))
        published = time.perf_counter()
        drake.Subscribe("TO_DRAKE", from_link.append)
        drake.HandleSubscriptions(0)
        for i in range(5):  # all five wait in the socket: each is handled, in order
            drake.Publish("TO_LINK", bytes([i]) * 4)
        handled = 0
        while handled < 5 and link.handle(1.0):
            handled = len(from_drake)
        assert from_drake == [bytes([i]) * 4 for i in range(5)]
        # the kernel's receive times: after the publication, in order, before the handling
        arrivals = [arrival for arrival, _ in stamps]
        assert published - 1e-3 < arrivals[0] and arrivals == sorted(arrivals)
        assert all(arrival <= handled + 1e-3 for arrival, handled in stamps)
        link.publish("TO_DRAKE", b"hello")
        link.publish("OTHER", b"not ours")
        while not from_link and drake.HandleSubscriptions(1000):
            pass
        assert from_link == [b"hello"]  # (a DrakeLcm subscription keeps one message)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            raw.sendto(b"\x01\x02 not LCM", (group, port))
        drake.Publish("TO_LINK", b"after")
        while len(from_drake) < 6 and link.handle(1.0):
            pass
        assert from_drake[-1] == b"after" and link.foreign_datagrams == 1
        assert link.handle(0.0) == 0  # our own "TO_DRAKE", "OTHER" were not for us
        with pytest.raises(ValueError, match="fragments"):
            link.publish("TO_DRAKE", bytes(SHORT_MESSAGE_MAX))
    finally:
        link.close()
    assert isinstance(make_link(url, status_size(3) + len(STATUS_CHANNEL)), UdpmLink)
    assert isinstance(make_link(url, status_size(30)), DrakeLcmLink)  # 1700 bytes: fragmented
    assert isinstance(make_link("memq://", 10), DrakeLcmLink)


def _handle_lcm(lc, done, seconds: float = 5.0) -> None:
    """Runs the ``lcm.LCM`` ``lc`` until ``done()`` or ``seconds`` have passed."""
    give_up = time.perf_counter() + seconds
    while not done() and time.perf_counter() < give_up:
        lc.handle_timeout(100)


def test_the_udpm_link_and_the_lcm_package_speak_to_each_other_both_ways():
    # LCM's reference implementation (`pip install lcm`) as the other participant: its
    # publisher to our subscriber and ours to its subscriber, short messages, a large one in
    # one datagram, and a fragmented one (LC03), which the UdpmLink drops (make_link gives a
    # DrakeLcmLink for a side whose messages need fragments: checked against lcm both ways).
    import lcm

    url = random_udpm_url()
    theirs, link = lcm.LCM(url), UdpmLink(url)
    try:
        to_link, to_lcm = [], []
        link.subscribe("TO_LINK", to_link.append)
        theirs.subscribe("TO_LCM", lambda channel, data: to_lcm.append(data))
        link.handle(0.0)
        for i in range(5):  # all five wait in the socket: each is handled, in order
            theirs.publish("TO_LINK", bytes([i]) * 40)
        theirs.publish("ELSEWHERE", b"not subscribed")
        while len(to_link) < 5 and link.handle(1.0):
            pass
        assert to_link == [bytes([i]) * 40 for i in range(5)]
        # lcm sends a message of up to 65499 bytes (1435 on macOS) in one LC02 datagram,
        # which the kernel fragments: received whole
        large = bytes(range(256)) * 20
        if sys.platform.startswith("linux"):
            theirs.publish("TO_LINK", large)
            while len(to_link) < 6 and link.handle(1.0):
                pass
            assert to_link[5] == large
        # an LC03 message (over 65499 bytes: fragments on every platform): dropped, counted
        fragments_before = link.foreign_datagrams
        theirs.publish("TO_LINK", bytes(70_000))
        theirs.publish("TO_LINK", b"after the fragments")
        while to_link[-1] != b"after the fragments" and link.handle(1.0):
            pass
        assert to_link[-1] == b"after the fragments"
        assert all(len(data) < 70_000 for data in to_link)
        assert link.foreign_datagrams - fragments_before == 2
        # ours to lcm: queued messages all delivered in order, and the largest we publish
        largest = bytes(SHORT_MESSAGE_MAX - 8 - len("TO_LCM") - 1)
        for i in range(5):
            link.publish("TO_LCM", bytes([i]) * 40)
        link.publish("TO_LCM", largest)
        _handle_lcm(theirs, lambda: len(to_lcm) == 6)
        assert to_lcm == [bytes([i]) * 40 for i in range(5)] + [largest]
    finally:
        link.close()
    # fragmented messages both ways on the link make_link gives for them
    drake = make_link(url, 70_000)
    assert isinstance(drake, DrakeLcmLink)
    try:
        to_drake, to_lcm = [], []
        drake.subscribe("TO_DRAKE", to_drake.append)
        theirs.subscribe("FROM_DRAKE", lambda channel, data: to_lcm.append(data))
        drake.handle(0.0)
        huge = bytes(range(256)) * 300  # 76800 bytes: 2 fragments
        theirs.publish("TO_DRAKE", huge)
        give_up = time.perf_counter() + 5.0
        while not to_drake and time.perf_counter() < give_up:
            drake.handle(0.1)
        assert to_drake == [huge]
        drake.publish("FROM_DRAKE", huge[::-1])
        _handle_lcm(theirs, lambda: bool(to_lcm))
        assert to_lcm == [huge[::-1]]
    finally:
        drake.close()


class Node:
    itself: Node | None = None


def test_encode_status_is_lcm_encode_and_the_idle_collector_collects_between_cycles():
    sample = np.array([0.1, 0.2, 0.3, -1.0, 0.0, 1.0, 5.0, 6.0, 7.0])
    message = status_message(1_234_000)
    message.joint_position_measured = message.joint_position_commanded = [0.1, 0.2, 0.3]
    message.joint_position_ipo = [0.1, 0.2, 0.3]
    message.joint_velocity_estimated = [-1.0, 0.0, 1.0]
    message.joint_torque_measured = message.joint_torque_commanded = [5.0, 6.0, 7.0]
    assert encode_status(1_234_000, sample) == message.encode()
    assert len(message.encode()) == status_size(3)
    was_enabled = gc.isenabled()
    collector = IdleCollector()
    try:
        assert not gc.isenabled() and not collector.collect_if_due()
        garbage = []
        for _ in range(2000):  # reference cycles: only a collection frees them
            node = Node()
            node.itself = node
            garbage.append(weakref.ref(node))
        del node
        assert collector.collect_if_due() and all(ref() is None for ref in garbage)
        assert collector.report()["count"] == 1
    finally:
        collector.stop(unfreeze=True)
    assert gc.isenabled() == was_enabled
    assert realtime_priority(0) is False
    late = wake_up_lateness(0.02, period=0.002)  # the machine probe: one value per deadline
    assert len(late) == 10 and min(late) >= 0.0
    cpus = cosim_cpus()
    assert cpus is None or (cpus[0] != cpus[1] and set(cpus) <= os.sched_getaffinity(0))


def test_garbage_bytes_on_the_status_channel_are_counted_and_change_nothing(tmp_path):
    path = short_5_4(tmp_path, outage=0.1, duration=0.5, transient=0.2)
    sent = {"garbage": 0}

    def inject(arm, controller):
        if arm.k >= 50 and arm.k % 7 == 0:  # after the status: the newest bytes are garbage
            lcm.Publish(STATUS_CHANNEL, b"not an lcmt_iiwa_status")
            sent["garbage"] += 1
            arm.poll()

    lcm = DrakeLcm("memq://")
    clean = run_in_process(load_scenario(path))
    result = run_in_process(load_scenario(path), lcm=lcm, before_controller_step=inject)
    assert sent["garbage"] > 40
    assert result.summary["controller_side"]["statuses_undecodable"] == sent["garbage"]
    assert result.summary["controller_side"]["statuses_received"] == round(0.5 / 0.001)
    for name, (times, data) in clean.logs.items():
        np.testing.assert_array_equal(result.logs[name][0], times)
        np.testing.assert_array_equal(result.logs[name][1], data, err_msg=name)
    assert "undecodable bytes ignored: 0 on the command channel" in format_summary(
        result.summary)


def test_two_processes_over_udp_loopback_from_the_command_line(tmp_path):
    """Two processes over UDP, paced by the wall clock. What is tested is the protocol (the
    first command answers the status of the outage's end, every command echoes a status's
    utime exactly, nothing is rejected, the sockets are released) and that the loop is the
    lockstep loop, so the period is 4 ms: at 1 ms a controller process starved of CPU by
    other jobs falls behind the real-time arm. No wall-clock bound is asserted (the round
    trips and cycles are reported): a late command is applied a period later, which moves
    the RMSE a little (bounded below)."""
    period = 0.004
    path = short_5_4(tmp_path, outage=0.3, duration=1.5, transient=1.0, control_period=period)
    url = random_udpm_url()
    port = int(url.split(":")[2].split("?")[0])
    out = tmp_path / "cosim.json"
    listener = Listener(url)
    try:
        completed = subprocess.run(
            [sys.executable, "-m", "sot2_drake.cli", "cosim", str(path), "--lcm", url,
             "--json", str(out)],
            capture_output=True, text=True, timeout=120,
        )
    finally:
        listener.stop()
    assert completed.returncode == 0, completed.stderr[-2000:]
    assert "round trip" in completed.stdout and "controller cycle" in completed.stdout
    summary = json.loads(out.read_text())
    for key in SUMMARY_KEYS:
        assert key in summary
    assert summary["processes"] == 2 and summary["exit_codes"] == {"arm": 0, "controller": 0}
    # Orderings, not times: no torque before the outage's end; the first command answers a
    # status from outage − h on (that one unless the controller skipped it); every command
    # echoes the utime of a status, exactly, in order (a controller that skipped a status
    # answers the newest twice).
    assert summary["arm"]["first_command_applied_at"] >= 0.3 - 1e-9
    utimes = listener.command_utimes
    assert utimes and utimes[0] >= round((0.3 - period) * 1e6)
    assert all(u % round(period * 1e6) == 0 for u in utimes) and utimes == sorted(utimes)
    arm = summary["arm"]
    assert arm["commands_accepted"] > 0 and summary["commands_rejected"] == 0
    assert arm["statuses_answered"] <= arm["statuses_sent"] == round(1.5 / period)
    # Against the deterministic in-process run of the same scenario (RMSE 0.18 / 0.43 / 0.50
    # rad): equal when every command was in time. Each late command (applied a period later)
    # moves it; worst relative differences observed in 9 runs, with the machine's load at 4–8
    # (two CPU hogs, up to 98 of 300 statuses unanswered): whole run 1.4e-2, after the outage
    # 2.7e-2, after the transient 0.11 (idle: ≤ 3e-3). Bounded at ~2.2×.
    lockstep = run_in_process(load_scenario(path)).summary
    for key, rtol in (("rmse", 0.03), ("rmse_after_outage", 0.06),
                      ("rmse_after_transient", 0.25)):
        np.testing.assert_allclose(summary[key], lockstep[key], rtol=rtol, err_msg=key)
    time.sleep(0.2)
    assert port not in udp_ports_bound(), "an LCM socket is still bound after the run"


def test_garbage_on_the_status_channel_of_a_two_process_run_is_counted(tmp_path):
    """A third participant follows every 10th command with a garbage datagram on the status
    channel: the controller counts and ignores them and keeps answering, and the arm's link
    is never lost (timeout 0.2 s: a long stall of a process on a busy machine is not what
    is tested here)."""
    period = 0.004
    scenario = load_scenario(short_5_4(tmp_path, outage=0.2, duration=1.5, transient=1.0,
                                       control_period=period))
    options = CosimOptions(lcm_url=random_udpm_url(), command_timeout=0.2)
    listener = Listener(options.lcm_url, garbage_every=10)
    try:
        processes = start_processes(scenario, options, tmp_path)
        codes = processes.wait(timeout=120)
    finally:
        listener.stop()
    assert codes == {"arm": 0, "controller": 0}, processes.controller_log[-3:]
    summary = collect(scenario, processes, codes, options.lcm_url).summary
    controller, arm = summary["controller_side"], summary["arm"]
    assert listener.garbage_sent >= 10  # ≈ 325 commands / 10
    # The controller reads every datagram waiting in its socket (a UdpmLink), garbage
    # included; only one sent after it stopped (its last status) can be missed.
    assert listener.garbage_sent - 1 <= controller["statuses_undecodable"] <= listener.garbage_sent
    assert arm["command_losses"] == [] and summary["commands_rejected"] == 0
    assert arm["commands_accepted"] > 0 and listener.command_utimes[-1] > 1_000_000


def test_killing_the_controller_process_makes_the_arm_apply_zero_torque(tmp_path):
    scenario = load_scenario(short_5_4(tmp_path, outage=0.2, duration=2.0, transient=1.0))
    options = CosimOptions(lcm_url=random_udpm_url(), command_timeout=0.05)
    listener = Listener(options.lcm_url)
    try:
        processes = start_processes(scenario, options, tmp_path)
        deadline = time.monotonic() + 60
        while len(listener.command_utimes) < 100:  # the controller is answering
            assert time.monotonic() < deadline and processes.arm.poll() is None
            time.sleep(0.01)
        processes.controller.kill()
        codes = processes.wait(timeout=60)
    finally:
        listener.stop()
    assert codes["arm"] == 0 and codes["controller"] == -9
    result = collect(scenario, processes, codes, options.lcm_url)
    arm = result.summary["arm"]
    # The kill is the last loss (a stall on a busy machine may have caused an earlier one,
    # recovered): detected one timeout after the last command, in arm time, to a period.
    *_, loss = arm["command_losses"]
    assert "recovered_at" not in loss
    assert 0.05 - 1e-9 <= loss["detected_at"] - loss["last_command_at"] <= 0.05 + 0.001 + 1e-9
    assert arm["max_abs_torque_after_loss"] == 0.0
    times, torque = result.logs["actuation"]
    assert np.all(torque[:, times > loss["detected_at"]] == 0.0)
    assert np.any(torque[:, times < loss["last_command_at"]] != 0.0)
    assert any("controller lost, applying zero torque" in line for line in processes.arm_log)


def test_cosim_cli_in_process_meshcat_json_and_html(tmp_path, capsys):
    path = short_5_4(tmp_path, outage=0.1, duration=0.4, transient=0.2)
    code = main(["cosim", str(path), "--lcm", "memq://", "--json", str(tmp_path / "c.json"),
                 "--html", str(tmp_path / "c.html"), "--controller", "smc", "--meshcat"])
    out = capsys.readouterr().out
    assert code == 0 and "RMSE" in out
    assert re.search(r"meshcat: http://localhost:\d+", out)
    assert json.loads((tmp_path / "c.json").read_text())["controller"] == "smc"
    html = (tmp_path / "c.html").read_text()
    assert "<script" in html and len(html) > 100_000


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--lcm", "udp://nowhere"], "--lcm"),
        (["--controller", "nope"], "unknown controller"),
        (["--lcm", "udpm://239.241.129.92:99999?ttl=0"], "port"),
    ],
)
def test_cosim_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    code = main(["cosim", str(PAPER_5_4), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1
