"""Co-simulation over LCM: the arm and the controller as two Drake diagrams (scenario 5.4).

The loop of :func:`sot2_drake.scenario.wiring.build_diagram` is cut where the controller reads
the arm and where the torque reaches it (:func:`sot2_drake.scenario.wiring.add_loop_side`); each
side is its own Diagram (:mod:`.arm_side`, :mod:`.controller_side`, messages in
:mod:`.messages`), and the two talk through LCM with Drake's iiwa messages, for any n joints,
or with its Panda messages (``driver: {messages: panda}``: ``lcmt_panda_status`` /
``lcmt_panda_command`` in torque mode on ``PANDA_STATUS`` / ``PANDA_COMMAND``,
:mod:`.panda_messages`; the same loop bit for bit, tested; below, the iiwa's names):

- **arm** (the simulated hardware): the MultibodyPlant with its Coulomb friction, base jitter
  and measurement noise, paced in real time. Every control period h it samples its state and
  publishes ``lcmt_iiwa_status`` (num_joints = n, ``utime`` = the sample time in µs), and it
  applies the newest valid ``lcmt_iiwa_command`` (torque mode: num_joints = 0,
  num_torques = n) through :class:`TorqueCommandReceiver`, which rejects and counts malformed
  commands and applies zero torque until the first command and after a command timeout.
- **controller**: the scenario's controller (SMC + fuzzy compensator, or any in
  :data:`~sot2_drake.systems.controllers.CONTROLLERS`), the reference and the signal
  interference and command delay, as a Diagram from the status's positions and velocities
  (:func:`~.messages.decode_status`, what Drake's ``IiwaStatusReceiver`` outputs) to the torque
  command (:func:`~.messages.encode_torque_command`, which carries the answered status's
  ``utime``, the integer: Drake's ``IiwaCommandSender`` goes through seconds and truncates,
  echoing 1000999 for 1001000). Bytes on the status channel that do not decode are counted
  (``statuses_undecodable``) and ignored. It runs *driven by the status*, like Drake's C++
  ``LcmDrivenLoop``: its clock is the status time, and each status advances it by one step
  of one period.

Timing (the contract both runners keep; h = ``control_period``): at t_k = k·h the arm latches
the newest valid command it has received, samples x(t_k), integrates to t_{k+1} and publishes
the sample; the controller computes τ_k from x(t_k) and the reference at t_k at its periodic
update t_k and publishes it right after (its simulator then stands at t_{k+1}, the events
there pending until the next status); the arm applies it on [t_{k+1}, t_{k+2}). That is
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
  sot2_drake.deploy.cosim arm|controller``, the arm paced by the wall clock, the controller
  waking on each status, each on a :class:`~.transport.UdpmLink` (LCM's wire format on a
  plain socket: every datagram is read, a wait has µs resolution) and with the garbage
  collector run between cycles (:class:`~.realtime.IdleCollector`); ``rt_priority`` puts
  both under ``SCHED_FIFO``, ``pin_cpus`` each on a CPU of its own. The command must arrive
  within the period (the measured ``round_trip_ms`` says whether it did); a late one is
  applied one period later. An arm that fell behind the wall clock (a stall) catches up, but
  never publishes a status less than h/2 after an unanswered one
  (:data:`~.processes.CATCH_UP_SPACING`): a burst of statuses would only be skipped.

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
(set the status's state, run the update, pack and publish the command), and
``controller_side.controller_cycle_cpu_us``, its thread CPU time (what the cycle costs, not
what the scheduler added); ``round_trip_ms``, on the arm, from publishing the status of t_k
to receiving the command that echoes it (the kernel's receive time of the datagram: an arm
process stalled meanwhile does not lengthen it);
``messages_lost``, the statuses sent between the first and the last answered one that got no
answer (lost in transport, or skipped by a controller that fell behind: it answers the newest
status waiting, and the older ones stay unanswered); ``commands_rejected``, the commands
:class:`TorqueCommandReceiver` refused.

A real arm driver instead of the simulated arm: run only ``python -m sot2_drake.deploy.cosim
controller SCENARIO --lcm URL --status-channel IIWA_STATUS --command-channel IIWA_COMMAND
--time-origin first --report FILE``. The driver must publish ``lcmt_iiwa_status`` (num_joints =
n, measured positions and velocities) every control period and apply torque-only
``lcmt_iiwa_command`` s (num_joints = 0, num_torques = n, utime = the utime of the status
it answers, exactly; a KUKA iiwa's FRI torque mode also wants the positions, which
:func:`~.messages.encode_torque_command` does not send); with ``driver: {messages: panda}``
drake-franka-driver's ``--control_mode=torque`` (its default channels, ``lcmt_panda_status``
with ``utime`` from the wall clock, ``lcmt_panda_command`` in torque mode), see
docs/deploy.md; the scenario's arm must model the real one
(e.g. ``!ArmFileConfig`` with its URDF), with its reference starting where the arm is, and its
disturbances off.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.lcm import DrakeLcm

from sot2_drake.deploy.arm_side import ArmSide
from sot2_drake.deploy.controller_side import ControllerSide
from sot2_drake.deploy.drake_iiwa_arm import (
    ARM_SIDES,
    drake_iiwa_problem,
    run_drake_iiwa_in_process,
)
from sot2_drake.deploy.messages import (
    DEFAULT_COMMAND_TIMEOUT,
    DEFAULT_LCM_URL,
    check_lcm_url,
    format_stats,
    log_line,
    summary_stats,
)
from sot2_drake.deploy.processes import run_arm, run_controller
from sot2_drake.deploy.realtime import IdleCollector
from sot2_drake.deploy.supervisor import (
    CosimError,
    CosimOptions,
    CosimProcesses,
    failure,
    load_logs,
    start_processes,
)
from sot2_drake.scenario.overrides import ScenarioOverrides
from sot2_drake.scenario.schema import Scenario, load_scenario, with_overrides
from sot2_drake.scenario.wiring import (
    SimulationError,
    run_header,
)

# --------------------------------------------------------------------------------------------
# Runs and their summary


@dataclass
class CosimResult:
    """A co-simulation's summary (the ``--json`` content) and the arm's logs."""

    summary: dict[str, object]
    logs: dict[str, tuple[np.ndarray, np.ndarray]]
    recipe: object
    arm_log: list[str] = field(default_factory=list)
    controller_log: list[str] = field(default_factory=list)
    exit_codes: dict[str, int | None] = field(default_factory=dict)


def _summary(
    scenario: Scenario,
    arm: dict[str, object],
    controller: dict[str, object] | None,
    mode: dict[str, object],
) -> dict[str, object]:
    controller = controller or {"controller_cycle_us": summary_stats([])}
    return {
        **run_header(scenario),
        "outage_until": scenario.disturbances.outage_until,
        "messages": scenario.driver.messages,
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
    before_controller_step: Callable[[ArmSide, ControllerSide], None] | None = None,
) -> CosimResult:
    """Both sides in this process on one ``memq://`` LCM, stepped in lockstep (deterministic).

    Each period: the arm steps (and publishes its status), the messages are delivered, the
    controller answers, the messages are delivered. ``stop_controller_at`` (s) stops stepping
    the controller from then on (a dead controller); ``before_arm_step(arm, controller)`` runs
    before each arm step, e.g. to inject commands on ``arm.command_channel`` of ``lcm`` (by
    default a new ``DrakeLcm("memq://")``); ``before_controller_step(arm, controller)`` after
    the arm's status was delivered, before the controller answers it (e.g. garbage on
    ``arm.status_channel``). Both sides speak the scenario's ``driver.messages`` on its
    channels (:data:`~.messages.STATUS_CHANNEL` / :data:`~.messages.COMMAND_CHANNEL` for the
    iiwa set, ``PANDA_STATUS`` / ``PANDA_COMMAND`` for the Panda's).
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
        log_line("arm", message)

    controller = ControllerSide(scenario, lcm, log=controller_log.append,
                                initial_memory=options.load_memory)
    if options.save_memory and controller.memory() is None:
        raise ValueError(f"save_memory: controller {scenario.controller} has no learned memory")
    arm = ArmSide(scenario, lcm, options.command_timeout, meshcat, log=log_arm)
    steps = round(scenario.duration / scenario.control_period)
    collector = IdleCollector()
    start = time.perf_counter()
    try:
        for _ in range(steps):
            if before_arm_step is not None:
                before_arm_step(arm, controller)
            arm.step()
            arm.poll()
            if before_controller_step is not None:
                before_controller_step(arm, controller)
            if stop_controller_at is None or arm.time <= stop_controller_at + 1e-9:
                controller.step()
            arm.poll()
            collector.collect_if_due()
    finally:
        collector.stop(unfreeze=True)
    wall = time.perf_counter() - start
    arm.finish()
    if options.save_memory:
        controller.memory().save(options.save_memory)
    logs = arm.logs()
    mode = {"lcm_url": "memq://", "processes": 1, "wall_time_s": wall,
            "realtime_factor": scenario.duration / wall if wall > 0 else math.inf}
    summary = _summary(scenario, arm.report(), controller.report(), mode)
    return CosimResult(summary, logs, arm.side.recipe, arm_log, controller_log)


def run_drake_iiwa_lockstep(scenario: Scenario) -> CosimResult:
    """Drake's driver stack and our controller in lockstep in this process
    (:func:`~.drake_iiwa_arm.run_drake_iiwa_in_process`)."""
    start = time.perf_counter()
    arm, controller = run_drake_iiwa_in_process(scenario)
    wall = time.perf_counter() - start
    mode = {"lcm_url": "memq://", "processes": 1, "arm_side": "drake-iiwa",
            "wall_time_s": wall, "realtime_factor": scenario.duration / wall}
    summary = _summary(scenario, arm.report(), controller.report(), mode)
    return CosimResult(summary, arm.logs(), arm.side.recipe)


# ---- two processes (started and watched by :mod:`.supervisor`)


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
    logs = load_logs(directory / "arm.npz")
    mode = {"lcm_url": lcm_url, "processes": 2, "wall_time_s": arm.get("wall_time_s"),
            "realtime_factor": arm.get("realtime_factor"), "exit_codes": codes}
    summary = _summary(scenario, arm, controller, mode)
    recipe = scenario.arm.recipe(scenario.base_directory)
    return CosimResult(summary, logs, recipe, processes.arm_log, processes.controller_log, codes)


def finish(scenario: Scenario, processes: CosimProcesses, options: CosimOptions) -> CosimResult:
    """Waits for the two processes (bounded: 3× the duration plus the start-up timeout, and
    the controller at most ``status_timeout + stop_grace`` s after the arm ended) and collects
    the run; raises :class:`CosimError` when either failed, the arm's logs kept."""
    try:
        codes = processes.wait(timeout=scenario.duration * 3.0 + options.startup_timeout,
                               grace=options.status_timeout + options.stop_grace)
    except BaseException:  # e.g. Ctrl-C: leave no child behind
        processes.kill()
        raise
    if any(code != 0 for code in codes.values()):
        raise failure(processes, codes)
    return collect(scenario, processes, codes, options.lcm_url)


def run_two_processes(scenario: Scenario, options: CosimOptions) -> CosimResult:
    """The arm and the controller as two processes over ``options.lcm_url`` (UDP multicast).
    On a failure the run's directory (the arm's logs) is kept and named in the error."""
    directory = Path(tempfile.mkdtemp(prefix="sot2_cosim_"))
    try:
        processes = start_processes(scenario, options, directory)
        result = finish(scenario, processes, options)
    except CosimError as error:
        if error.directory is None:
            shutil.rmtree(directory, ignore_errors=True)
        raise
    except BaseException:
        shutil.rmtree(directory, ignore_errors=True)
        raise
    shutil.rmtree(directory, ignore_errors=True)
    return result


def run_cosim(scenario: Scenario, options: CosimOptions) -> CosimResult:
    """Runs in one process for ``memq://``, else as two processes; ``options.arm_side``
    ``drake-iiwa``: the arm is Drake's driver stack (:mod:`.drake_iiwa_arm`; in one process
    stepped in lockstep, else free-running in real time)."""
    check_lcm_url(options.lcm_url)
    if options.arm_side == "drake-iiwa":
        problem = drake_iiwa_problem(scenario)
        if problem is not None:
            raise ValueError(problem)
        if options.lcm_url == "memq://":
            return run_drake_iiwa_lockstep(scenario)
    if options.lcm_url == "memq://":
        return run_in_process(scenario, options)
    return run_two_processes(scenario, options)


def format_summary(summary: dict[str, object]) -> str:
    """The printed summary: per-joint RMSE, controller cycle and round trip vs the paper."""
    rmse_all, after = summary["rmse"], summary["rmse_after_outage"]
    transient = summary["rmse_after_transient"]
    outage, window = summary["outage_until"], summary["transient"]
    lines = [
        f"{summary['scenario']}: controller {summary['controller']}, seed {summary['seed']}, "
        f"{summary['duration']:g} s over {summary['lcm_url']} ({summary['processes']} "
        f"process{'es' if summary['processes'] != 1 else ''}, {summary['messages']} messages)",
        f"{'joint':>5}  {'RMSE (rad)':>12}  {f'RMSE t>={outage:g}s':>14}  "
        f"{f'RMSE t>={window:g}s':>14}",
    ]
    for j, (a, b, c) in enumerate(zip(rmse_all, after, transient, strict=True)):
        lines.append(f"{j + 1:>5}  {a:>12.6f}  {b:>14.6f}  {c:>14.6f}")
    cycle, trip = summary["controller_cycle_us"], summary["round_trip_ms"]
    lines.append(
        f"controller cycle: {format_stats(cycle, '.0f', 'µs')} ({cycle['count']} cycles; the "
        "paper's longest response time: 2 ms)"
    )
    lines.append(
        f"round trip status→command: {format_stats(trip, '.3f', 'ms')} ({trip['count']} answered)"
    )
    arm = summary["arm"]
    lines.append(
        f"messages lost: {summary['messages_lost']}; commands accepted "
        f"{arm['commands_accepted']}, rejected {summary['commands_rejected']}; controller "
        f"losses: {len(arm['command_losses'])}"
    )
    sides = {"arm": arm, "controller": summary["controller_side"]}
    scheduling = {role: side["scheduling"] for role, side in sides.items()
                  if "scheduling" in side}
    if scheduling:
        lines.append("scheduling: " + ", ".join(
            f"{role} {state['policy']}"
            + (f" {state['priority']}" if state["priority"] else "")
            + f" on CPU {','.join(str(cpu) for cpu in state['cpus'])}"
            + (f" ({len(state['refused'])} request refused)" if state["refused"] else "")
            for role, state in scheduling.items()))
    garbage = (arm.get("commands_undecodable", 0),
               summary["controller_side"].get("statuses_undecodable", 0))
    if any(garbage):
        lines.append(f"undecodable bytes ignored: {garbage[0]} on the command channel, "
                     f"{garbage[1]} on the status channel")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# The child processes: python -m sot2_drake.deploy.cosim arm|controller SCENARIO ...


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
    parser.add_argument("--scenario-text", default="", help="YAML layered over the file")
    parser.add_argument("--set", dest="sets", action="append", default=[],
                        help="KEY=VALUE (repeatable), after --scenario-text")
    parser.add_argument("--lcm", default=DEFAULT_LCM_URL)
    parser.add_argument("--report", required=True, help="JSON file for this side's report")
    parser.add_argument("--logs", help="arm: .npz file for the logs")
    parser.add_argument("--command-timeout", type=float, default=DEFAULT_COMMAND_TIMEOUT)
    parser.add_argument("--first-command-timeout", type=float, default=math.inf,
                        help="arm: stop when no command has come this many seconds after "
                             "the outage's end (default: never)")
    parser.add_argument("--meshcat", action="store_true")
    parser.add_argument("--arm-side", choices=ARM_SIDES, default="lockstep",
                        help="arm: ours, paced each period (lockstep), or Drake's simulated "
                             "iiwa driver stack free-running in real time (drake-iiwa: "
                             "BuildIiwaControl torque_only, IIWA_STATUS / IIWA_COMMAND, a "
                             "7-joint arm)")
    parser.add_argument("--time-origin", choices=("zero", "first"), default="zero",
                        help="controller clock: status utime as is (zero), or from the first "
                             "status (first: a real driver)")
    parser.add_argument("--status-channel",
                        help="default: the driver.messages set's (iiwa: SOT2_ARM_STATUS, "
                             "panda: PANDA_STATUS)")
    parser.add_argument("--command-channel",
                        help="default: the driver.messages set's (iiwa: SOT2_ARM_COMMAND, "
                             "panda: PANDA_COMMAND)")
    parser.add_argument("--startup-timeout", type=float, default=60.0,
                        help="controller: stop when no status came this many seconds after "
                             "starting")
    parser.add_argument("--idle-timeout", type=float, default=1.0,
                        help="controller: stop when no status came for this many seconds "
                             "once the arm was talking")
    parser.add_argument("--cpu", type=int, help="run on this CPU only")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="run under SCHED_FIFO at this priority (1-99; 0: normal)")
    parser.add_argument("--load-memory", metavar="FILE",
                        help="controller: warm-start the compensator from this memory file")
    parser.add_argument("--save-memory", metavar="FILE",
                        help="controller: write the learned memory here at the end")
    args = parser.parse_args(argv)
    try:
        check_lcm_url(args.lcm)
        overrides = ScenarioOverrides(args.scenario_text, tuple(args.sets))
        scenario = with_overrides(overrides.apply(load_scenario(args.scenario)),
                                  controller=args.controller, seed=args.seed,
                                  duration=args.duration)
        if args.role == "arm" and args.arm_side == "drake-iiwa":
            problem = drake_iiwa_problem(scenario)
            if problem is not None:
                raise ValueError(problem)
        run = run_arm if args.role == "arm" else run_controller
        return run(scenario, args)
    except (ValueError, SimulationError) as error:
        log_line(args.role, f"error: {error}")
        return 2 if isinstance(error, ValueError) else 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
