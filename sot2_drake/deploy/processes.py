"""The two child processes of a co-simulation, ``python -m sot2_drake.deploy.cosim
arm|controller`` (:func:`run_arm`, :func:`run_controller`; :mod:`.cosim` parses their
arguments): each makes its LCM link, builds its side, runs it paced by the wall clock (the arm)
or by the statuses (the controller), and writes its report.

When a run ends early, each side says why in one line and leaves what it has:

- the arm stops on SIGTERM, on a fault of its own simulation (a non-finite state, a failed
  step) and when no command has come by ``--first-command-timeout`` s after the outage's end
  (a controller that is alive but silent); in each case it writes its logs up to then and its
  report (with ``stopped``) before it exits (143 on SIGTERM, 1 otherwise). It does not write
  logs while it runs (a file write inside the 1 ms cycle would make it late), so an arm killed
  with SIGKILL leaves none;
- the controller stops when no status has come for ``--idle-timeout`` s once the arm was
  talking (``--startup-timeout`` s before that), naming the arm's last status time, and on a
  status whose state is not finite; it writes its report and exits 1 (0 when the silence
  comes at the run's end: the arm is done).

Every loop is bounded in wall time as well as by its own end."""

from __future__ import annotations

import argparse
import json
import math
import signal
import time
from pathlib import Path

from sot2_drake.deploy.arm_side import ArmSide
from sot2_drake.deploy.controller_side import ControllerSide
from sot2_drake.deploy.messages import (
    MessageSet,
    format_stats,
    log_line,
    message_set,
    write_side_files,
)
from sot2_drake.deploy.realtime import (
    IdleCollector,
    apply_scheduling,
    fine_timer_slack,
    page_faults,
)
from sot2_drake.deploy.transport import LcmLink, make_link
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import SimulationError, arm_joint_count

CATCH_UP_SPACING = 0.5
"""The least time between two statuses of an arm catching up (a fraction of the period), while
the first is unanswered."""


def channels(scenario: Scenario, args: argparse.Namespace) -> tuple[MessageSet, str, str]:
    """The scenario's message set (``driver.messages``) and the status and command channels:
    ``--status-channel`` / ``--command-channel``, else the set's (``SOT2_ARM_STATUS`` /
    ``SOT2_ARM_COMMAND`` for the iiwa, ``PANDA_STATUS`` / ``PANDA_COMMAND`` for the Panda)."""
    messages = message_set(scenario.driver.messages)
    return (messages, args.status_channel or messages.status_channel,
            args.command_channel or messages.command_channel)


def _link(scenario: Scenario, args: argparse.Namespace) -> LcmLink:
    """This process's LCM link: a :class:`~.transport.UdpmLink` when every message of the run
    fits one datagram (an iiwa status of n joints is 20 + 56·n bytes, a Panda status
    38 + 64·n), else a ``DrakeLcm``."""
    n = arm_joint_count(scenario)
    messages, status_channel, command_channel = channels(scenario, args)
    largest = max(messages.status_size(n) + len(status_channel),
                  messages.largest_command(n) + len(command_channel))
    return make_link(args.lcm, largest, timestamps=args.role == "arm")  # round-trip ends


def prepare_process(role: str, args: argparse.Namespace) -> dict[str, object]:
    """Fine timer slack, then the CPU and the real-time priority asked for: each request the
    system refuses is said in one line (the process runs on without it). Returns the
    scheduling in force (:func:`~.realtime.apply_scheduling`), for the report."""
    fine_timer_slack()
    state, refused = apply_scheduling(args.cpu, args.rt_priority)
    for line in refused:
        log_line(role, line)
    return {**state, "refused": refused}


class Terminated(Exception):
    """SIGTERM arrived (raised in the main thread by the handler :func:`_on_sigterm`)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated


def _arm_report(arm: ArmSide) -> dict[str, object]:
    """The arm's report; the counts only after a fault that made its state non-finite or
    before its metrics' windows began."""
    try:
        return arm.report()
    except (SimulationError, ValueError):  # a non-finite state; no sample in a window
        return {**arm.counts(), "tracking": None, "round_trip_ms": None, "messages_lost": None}


def run_arm(scenario: Scenario, args: argparse.Namespace) -> int:
    """The arm process: steps at every tick of the wall clock (catching up after a stall
    without outrunning the controller, :data:`CATCH_UP_SPACING`), then writes its report and
    logs. It stops early, still writing both, on SIGTERM (exit 143), on a fault of its
    simulation and when no command has come ``args.first_command_timeout`` s after the
    outage's end (exit 1). Returns the exit code."""
    scheduling = prepare_process("arm", args)
    if getattr(args, "arm_side", "lockstep") == "drake-iiwa":
        from sot2_drake.deploy.drake_iiwa_arm import run_drake_iiwa_arm

        return run_drake_iiwa_arm(scenario, args)
    link = _link(scenario, args)
    meshcat = None
    if args.meshcat:
        from sot2_drake.views.replay import start_meshcat

        meshcat = start_meshcat()
        log_line("arm", f"meshcat: {meshcat.web_url()}")
    arm = ArmSide(scenario, link, args.command_timeout, meshcat,
                  status_channel=args.status_channel, command_channel=args.command_channel)
    steps = round(scenario.duration / scenario.control_period)
    first_command_by = scenario.disturbances.outage_until + args.first_command_timeout
    log_line("arm", f"running {scenario.duration:g} s in real time, {arm.messages.name} "
                f"messages, status on {arm.status_channel}, commands on {arm.command_channel}, "
                f"{args.lcm}")
    collector = IdleCollector()
    faults = page_faults()
    start = time.perf_counter()
    h = scenario.control_period
    stopped: tuple[str, int] | None = None
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        for k in range(steps):
            target = start + k * h
            arm.poll(until=target)
            if k > 0 and k - 1 not in arm.arrived:
                # Behind the wall clock (a stall of this process or of the machine): catch
                # up, but never publish a status less than h/2 after the last one while that
                # one is unanswered (a burst of statuses the controller could only skip). On
                # time this never waits (the last status left > h/2 ago); catching up costs
                # ≤ h/2 a step.
                arm.poll(until=arm.sent[k - 1] + CATCH_UP_SPACING * h, answered=k - 1)
            if not arm.arrived and k * h >= first_command_by:
                raise SimulationError(
                    f"arm: no command from the controller by t = {k * h:.3f} s "
                    f"({args.first_command_timeout:g} s after the outage's end): the "
                    "controller is not answering")
            began = time.perf_counter()
            arm.late.append(max(began - target, 0.0))
            arm.step()
            collector.collect_if_due()  # after the status left
        arm.poll(until=time.perf_counter() + 0.02)  # the answer to the last status
    except Terminated:
        stopped = (f"terminated by SIGTERM at t = {arm.time:.3f} s", 128 + signal.SIGTERM)
    except SimulationError as error:
        stopped = (str(error).removeprefix("arm: "), 1)
    finally:
        signal.signal(signal.SIGTERM, previous)
    wall = time.perf_counter() - start
    collector.stop()
    faults = [now - before for now, before in zip(page_faults(), faults, strict=True)]
    arm.finish()
    report = {**_arm_report(arm), "wall_time_s": wall,
              "garbage_collections": collector.report(),
              "page_faults": {"major": faults[0], "minor": faults[1]},
              "realtime_factor": arm.time / wall if wall > 0 else math.inf,
              "scheduling": scheduling}
    if stopped is not None:
        report["stopped"] = {"reason": stopped[0], "at": arm.time}
    write_side_files(args.logs, arm.logs(), args.report, report)
    link.close()
    if stopped is not None:
        kept = f"; its logs up to then in {args.logs}" if args.logs else ""
        log_line("arm", f"error: {stopped[0]}: stopping{kept}")
        return stopped[1]
    log_line("arm", f"done: {len(arm.sent)} statuses sent, {report['commands_accepted']} commands "
                f"applied, {report['commands_rejected']} rejected")
    return 0


def run_controller(scenario: Scenario, args: argparse.Namespace) -> int:
    """The controller process: answers the newest status each time statuses arrive, until
    the last period, ``--idle-timeout`` s without a status once the arm was talking
    (``--startup-timeout`` s before), or a status it cannot use (a non-finite state), then
    writes its report. Returns the exit code (1: stopped before the run's end)."""
    scheduling = prepare_process("controller", args)
    link = _link(scenario, args)
    origin = None if args.time_origin == "first" else 0.0
    controller = ControllerSide(scenario, link, time_origin=origin,
                                status_channel=args.status_channel,
                                command_channel=args.command_channel,
                                initial_memory=getattr(args, "load_memory", None))
    link.handle(0.0)  # joins the multicast group before the arm starts
    collector = IdleCollector()
    faults = page_faults()
    print("ready", flush=True)
    started = time.perf_counter()
    # A bound on the loop in wall time, whatever the statuses do: the arm runs in real time.
    give_up = started + args.startup_timeout + 3.0 * scenario.duration + args.idle_timeout
    end = scenario.duration - 1.5 * scenario.control_period
    code, reason = 0, None
    # When the last wait delivered a valid status (not when a slow step ended: statuses that
    # queued meanwhile are delivered by the next wait).
    heard, received = started, 0
    while True:
        link.handle(0.01)  # every datagram waiting (the newest valid status is answered)
        now = time.perf_counter()
        if controller.statuses_received != received:
            heard, received = now, controller.statuses_received
        try:
            if controller.step():
                collector.collect_if_due()  # after the command left: the idle part
        except SimulationError as error:
            code, reason = 1, str(error).removeprefix("controller: ")
            break
        status_time = controller.status_time
        if status_time is not None and status_time >= end:
            break
        idle = now - heard
        started_talking = controller.last_status_wall is not None
        if idle > (args.idle_timeout if started_talking else args.startup_timeout):
            # Silent within idle_timeout of the arm's end: the arm is done (real time) and
            # its last statuses did not arrive (dropped datagrams): not a failure.
            if status_time is not None and status_time >= scenario.duration - args.idle_timeout:
                log_line("controller", f"no status for {idle:.1f} s after t = "
                         f"{status_time:.4f} s, the run's end: stopping")
            elif started_talking:
                code = 1
                reason = (f"no status from the arm for {idle:.1f} s "
                          f"({round(idle / scenario.control_period)} periods) after its "
                          f"status of t = {status_time:.4f} s: the arm stopped or died")
            else:
                code = 1
                reason = f"no status from the arm within {idle:.1f} s of starting"
            break
        if now > give_up:
            code, reason = 1, f"still running after {now - started:.0f} s: giving up"
            break
    collector.stop()
    faults = [now - before for now, before in zip(page_faults(), faults, strict=True)]
    report = {**controller.report(), "garbage_collections": collector.report(),
              "page_faults": {"major": faults[0], "minor": faults[1]},
              "scheduling": scheduling}
    if reason is not None:
        report["stopped"] = {"reason": reason, "at": controller.status_time}
    Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
    link.close()
    if reason is None and getattr(args, "save_memory", None):
        memory = controller.memory()
        if memory is not None:
            log_line("controller", f"wrote {memory.save(args.save_memory)}")
    if reason is not None:
        log_line("controller", f"error: {reason}: stopping")
        return code
    log_line("controller", f"done: {controller.statuses_received} statuses, cycle "
                       f"{format_stats(report['controller_cycle_us'], '.0f', 'µs')}")
    return code
