"""The two child processes of a co-simulation, ``python -m sot2_drake.deploy.cosim
arm|controller`` (:func:`run_arm`, :func:`run_controller`; :mod:`.cosim` parses their
arguments): each makes its LCM link, builds its side, runs it paced by the wall clock (the arm)
or by the statuses (the controller), and writes its report."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from sot2_drake.deploy.arm_side import ArmSide
from sot2_drake.deploy.controller_side import ControllerSide
from sot2_drake.deploy.messages import command_size, format_stats, log_line, status_size
from sot2_drake.deploy.realtime import (
    IdleCollector,
    fine_timer_slack,
    page_faults,
    pin_to_cpu,
    realtime_priority,
)
from sot2_drake.deploy.transport import LcmLink, make_link
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import arm_joint_count

CATCH_UP_SPACING = 0.5
"""The least time between two statuses of an arm catching up (a fraction of the period), while
the first is unanswered."""


def _link(scenario: Scenario, args: argparse.Namespace) -> LcmLink:
    """This process's LCM link: a :class:`~.transport.UdpmLink` when every message of the run
    fits one datagram (a status of n joints is 20 + 56·n bytes), else a ``DrakeLcm``."""
    n = arm_joint_count(scenario)
    largest = max(status_size(n) + len(args.status_channel),
                  command_size(n, n) + len(args.command_channel))
    return make_link(args.lcm, largest, timestamps=args.role == "arm")  # round-trip ends


def _start_process(role: str, args: argparse.Namespace) -> None:
    fine_timer_slack()
    if args.cpu is not None and not pin_to_cpu(args.cpu):
        log_line(role, f"cannot pin to CPU {args.cpu}: running on any")
    if args.rt_priority and not realtime_priority(args.rt_priority):
        log_line(role, f"SCHED_FIFO {args.rt_priority} refused (no CAP_SYS_NICE or rtprio "
                       "limit): running at normal priority")


def run_arm(scenario: Scenario, args: argparse.Namespace) -> int:
    """The arm process: steps at every tick of the wall clock (catching up after a stall
    without outrunning the controller, :data:`CATCH_UP_SPACING`), then writes its report and
    logs. Returns the exit code."""
    _start_process("arm", args)
    link = _link(scenario, args)
    meshcat = None
    if args.meshcat:
        from sot2_drake.views.replay import start_meshcat

        meshcat = start_meshcat()
        log_line("arm", f"meshcat: {meshcat.web_url()}")
    arm = ArmSide(scenario, link, args.command_timeout, meshcat,
                  status_channel=args.status_channel, command_channel=args.command_channel)
    steps = round(scenario.duration / scenario.control_period)
    log_line("arm", f"running {scenario.duration:g} s in real time, status on "
                f"{args.status_channel}, commands on {args.command_channel}, {args.lcm}")
    collector = IdleCollector()
    faults = page_faults()
    start = time.perf_counter()
    h = scenario.control_period
    for k in range(steps):
        target = start + k * h
        arm.poll(until=target)
        if k > 0 and k - 1 not in arm.arrived:
            # Behind the wall clock (a stall of this process or of the machine): catch up, but
            # never publish a status less than h/2 after the last one while that one is
            # unanswered (a burst of statuses the controller could only skip). On time this
            # never waits (the last status left > h/2 ago); catching up costs ≤ h/2 a step.
            arm.poll(until=arm.sent[k - 1] + CATCH_UP_SPACING * h, answered=k - 1)
        began = time.perf_counter()
        arm.late.append(max(began - target, 0.0))
        arm.step()
        collector.collect_if_due()  # after the status left
    arm.poll(until=time.perf_counter() + 0.02)  # the answer to the last status
    wall = time.perf_counter() - start
    collector.stop()
    faults = [now - before for now, before in zip(page_faults(), faults, strict=True)]
    arm.finish()
    report = {**arm.report(), "wall_time_s": wall, "garbage_collections": collector.report(),
              "page_faults": {"major": faults[0], "minor": faults[1]},
              "realtime_factor": scenario.duration / wall if wall > 0 else math.inf}
    if args.logs:
        arrays = {}
        for name, (times, data) in arm.logs().items():
            arrays[f"{name}/times"], arrays[f"{name}/data"] = times, data
        np.savez_compressed(args.logs, **arrays)
    Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
    log_line("arm", f"done: {len(arm.sent)} statuses sent, {report['commands_accepted']} commands "
                f"applied, {report['commands_rejected']} rejected")
    link.close()
    return 0


def run_controller(scenario: Scenario, args: argparse.Namespace) -> int:
    """The controller process: answers the newest status each time statuses arrive, until
    the last period or ``--idle-timeout`` s without one, then writes its report. Returns the
    exit code (1: silent before the run's end)."""
    _start_process("controller", args)
    link = _link(scenario, args)
    origin = None if args.time_origin == "first" else 0.0
    controller = ControllerSide(scenario, link, time_origin=origin,
                                status_channel=args.status_channel,
                                command_channel=args.command_channel)
    link.handle(0.0)  # joins the multicast group before the arm starts
    collector = IdleCollector()
    faults = page_faults()
    print("ready", flush=True)
    started = time.perf_counter()
    end = scenario.duration - 1.5 * scenario.control_period
    code = 0
    # When the last wait delivered a valid status (not when a slow step ended: statuses that
    # queued meanwhile are delivered by the next wait).
    heard, received = started, 0
    while True:
        link.handle(0.01)  # every datagram waiting (the newest valid status is answered)
        now = time.perf_counter()
        if controller.statuses_received != received:
            heard, received = now, controller.statuses_received
        if controller.step():
            collector.collect_if_due()  # after the command left: the idle part of the period
        status_time = controller.status_time
        if status_time is not None and status_time >= end:
            break
        idle = now - heard
        started_talking = controller.last_status_wall is not None
        if idle > (args.idle_timeout if started_talking else args.startup_timeout):
            # Silent within idle_timeout of the arm's end: the arm is done (real time) and
            # its last statuses did not arrive (dropped datagrams): not a failure.
            near_end = status_time is not None and (
                status_time >= scenario.duration - args.idle_timeout
            )
            log_line("controller", f"no status for {idle:.1f} s after t = "
                     f"{status_time if status_time is not None else math.nan:.4f} s: stopping")
            code = 0 if near_end else 1
            break
    collector.stop()
    faults = [now - before for now, before in zip(page_faults(), faults, strict=True)]
    report = {**controller.report(), "garbage_collections": collector.report(),
              "page_faults": {"major": faults[0], "minor": faults[1]}}
    Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
    log_line("controller", f"done: {controller.statuses_received} statuses, cycle "
                       f"{format_stats(report['controller_cycle_us'], '.0f', 'µs')}")
    link.close()
    return code
