"""Co-simulation over LCM: the arm and the controller as two Drake diagrams (scenario 5.4).

The loop of :func:`sot2_drake.scenario.wiring.build_diagram` is cut where the controller reads
the arm and where the torque reaches it (:func:`sot2_drake.scenario.wiring.add_loop_side`); each
side is its own Diagram (:mod:`.arm_side`, :mod:`.controller_side`, messages in
:mod:`.messages`), and the two talk through LCM with Drake's iiwa messages, for any n joints:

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
:func:`~.messages.encode_torque_command` does not send); the scenario's arm must model the real one
(e.g. ``!ArmFileConfig`` with its URDF), with its reference starting where the arm is, and its
disturbances off.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.lcm import DrakeLcm

from sot2_drake.deploy.arm_side import ArmSide
from sot2_drake.deploy.controller_side import ControllerSide
from sot2_drake.deploy.messages import (
    COMMAND_CHANNEL,
    DEFAULT_COMMAND_TIMEOUT,
    DEFAULT_LCM_URL,
    STATUS_CHANNEL,
    check_lcm_url,
    format_stats,
    log_line,
    summary_stats,
)
from sot2_drake.deploy.processes import run_arm, run_controller
from sot2_drake.deploy.realtime import IdleCollector, cosim_cpus
from sot2_drake.scenario.overrides import ScenarioOverrides
from sot2_drake.scenario.schema import Scenario, load_scenario, with_overrides
from sot2_drake.scenario.wiring import (
    SimulationError,
    run_header,
)

# --------------------------------------------------------------------------------------------
# Runs and their summary


@dataclass
class CosimOptions:
    """How to co-simulate: the LCM URL, the arm's command timeout, the 3-D view, the
    processes' scheduling."""

    lcm_url: str = DEFAULT_LCM_URL
    command_timeout: float = DEFAULT_COMMAND_TIMEOUT
    meshcat: bool = False
    startup_timeout: float = 60.0
    """Seconds to wait for the controller process to be ready (and, in the controller, for
    the arm's first status)."""
    status_timeout: float = 1.0
    """Seconds without a status after which the controller stops (the arm died)."""
    first_command_timeout: float = 2.0
    """Seconds after the outage's end by which the arm must have had a command, else it stops
    (a controller alive but not answering)."""
    stop_grace: float = 2.0
    """Seconds a child gets to end on its own (after the controller's ``status_timeout``, once
    the arm ended; after SIGTERM) before it is stopped (SIGTERM, then SIGKILL)."""
    rt_priority: int = 0
    """SCHED_FIFO priority of both processes (1–99; 0: normal scheduling), see
    :func:`~.realtime.realtime_priority`."""
    pin_cpus: bool = False
    """The arm and the controller each on a CPU of its own (:func:`~.realtime.cosim_cpus`)."""
    overrides: ScenarioOverrides = field(default_factory=ScenarioOverrides)
    """The ``--scenario-text``/``--set`` the scenario was loaded with: the two processes
    reload its file, and layer these again, so they run the same scenario."""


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
    before each arm step, e.g. to inject commands on :data:`COMMAND_CHANNEL` of ``lcm`` (by
    default a new ``DrakeLcm("memq://")``); ``before_controller_step(arm, controller)`` after
    the arm's status was delivered, before the controller answers it (e.g. garbage on
    :data:`STATUS_CHANNEL`).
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

    controller = ControllerSide(scenario, lcm, log=controller_log.append)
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
        "--report", str(report), *options.overrides.arguments(),
    ]
    if role == "controller":
        command += ["--startup-timeout", repr(options.startup_timeout),
                    "--idle-timeout", repr(options.status_timeout)]
    if options.rt_priority:
        command += ["--rt-priority", str(options.rt_priority)]
    cpus = cosim_cpus() if options.pin_cpus else None
    if cpus is not None:
        command += ["--cpu", str(cpus[0] if role == "arm" else cpus[1])]
    if role == "arm":
        command += ["--command-timeout", repr(options.command_timeout),
                    "--first-command-timeout", repr(options.first_command_timeout)]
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
    stopped: list[str] = field(default_factory=list)
    """The children this side had to stop (SIGTERM, then SIGKILL), with why."""

    def kill(self) -> None:
        """Kills both processes (those still running) and reaps them."""
        for process in (self.arm, self.controller):
            if process.poll() is None:
                process.kill()
            process.wait()

    def _stop(self, name: str, why: str, grace: float) -> None:
        process = getattr(self, name)
        if process.poll() is not None:
            return
        process.terminate()  # the arm writes its logs on SIGTERM
        try:
            process.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        self.stopped.append(f"{name} stopped by cosim: {why}")

    def wait(self, timeout: float, grace: float = 3.0) -> dict[str, int | None]:
        """Waits for both to end, at most ``timeout`` s; once the arm has ended, the controller
        gets ``grace`` s more to end on its own (it stops ``status_timeout`` after the last
        status). What still runs then is stopped: SIGTERM, and SIGKILL 2 s later. (A failed
        controller does not end the arm: it applies zero torque to the run's end, bounded
        by the scenario's duration.) Returns the exit codes (negative: the signal)."""
        now = time.monotonic()
        deadline, controller_by = now + timeout, math.inf
        while self.arm.poll() is None or self.controller.poll() is None:
            now = time.monotonic()
            if self.arm.poll() is not None and controller_by == math.inf:
                controller_by = now + grace
            if now >= deadline:
                for name in ("arm", "controller"):
                    self._stop(name, f"still running after {timeout:.0f} s", 2.0)
                break
            if now >= controller_by:
                self._stop("controller", f"still running {grace:g} s after the arm ended",
                           2.0)
                break
            time.sleep(0.02)
        for thread in self.threads:
            thread.join(timeout=5.0)
        return {"arm": self.arm.wait(), "controller": self.controller.wait()}


class CosimError(SimulationError):
    """A two-process co-simulation that failed: one line saying which process ended how and
    why; ``directory`` holds what the arm left (``arm.npz``, its logs up to its end, and
    ``arm.json``), or is None when it left no logs; ``logs`` are those logs, loaded."""

    def __init__(self, message: str, directory: Path | None,
                 logs: dict[str, tuple[np.ndarray, np.ndarray]] | None,
                 codes: dict[str, int | None]) -> None:
        super().__init__(message)
        self.directory, self.logs, self.codes = directory, logs, codes


def _reason(role: str, lines: list[str]) -> str | None:
    """The child's own last word on why it stopped (its last ``error:`` line), if any."""
    prefix = f"[{role}] "
    for line in reversed(lines):
        if line.startswith(prefix + "error: "):
            return line.removeprefix(prefix + "error: ")
    for line in reversed(lines):
        if line.startswith("Traceback") or not line.strip():
            continue
        return line.strip() if not line.startswith("[") else None
    return None


def _how(code: int | None) -> str:
    if code is None:
        return "did not end"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited {code}"


def _load_logs(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    with np.load(path) as data:
        names = sorted({key.split("/")[0] for key in data.files})
        return {name: (data[f"{name}/times"], data[f"{name}/data"]) for name in names}


def failure(processes: CosimProcesses, codes: dict[str, int | None]) -> CosimError:
    """The error of a run where a child failed: each failed child, how it ended and its own
    reason; whether the arm's logs were kept, and where."""
    logs = {"arm": processes.arm_log, "controller": processes.controller_log}
    parts = []
    for role in ("arm", "controller"):
        if codes.get(role) == 0:
            continue
        reason = _reason(role, logs[role])
        parts.append(f"the {role} process {_how(codes.get(role))}"
                     + (f" ({reason})" if reason else ""))
    parts.extend(processes.stopped)
    npz = processes.directory / "arm.npz"
    kept = None
    if npz.is_file():
        kept = _load_logs(npz)
        last = max((float(times[-1]) for times, _ in kept.values() if times.size), default=0.0)
        parts.append(f"the arm's logs up to t = {last:.3f} s are in {npz}")
    else:
        parts.append("the arm left no logs (it writes them at its end, on SIGTERM and when it "
                     "stops on a fault)")
    return CosimError("co-simulation failed: " + "; ".join(parts),
                      processes.directory if kept is not None else None, kept, codes)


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
        code = controller.poll()
        controller.kill()
        controller.wait()
        threads[0].join(timeout=5.0)
        detail = _reason("controller", controller_log) or "no output"
        if code is None:
            raise SimulationError(f"the controller process did not start within "
                                  f"{options.startup_timeout:g} s ({detail}): stopped it")
        raise SimulationError(f"the controller process failed to start ({_how(code)}): "
                              f"{detail}")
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
    logs = _load_logs(directory / "arm.npz")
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
    """Runs in one process for ``memq://``, else as two processes."""
    check_lcm_url(options.lcm_url)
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
        f"process{'es' if summary['processes'] != 1 else ''})",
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
    parser.add_argument("--time-origin", choices=("zero", "first"), default="zero",
                        help="controller clock: status utime as is (zero), or from the first "
                             "status (first: a real driver)")
    parser.add_argument("--status-channel", default=STATUS_CHANNEL)
    parser.add_argument("--command-channel", default=COMMAND_CHANNEL)
    parser.add_argument("--startup-timeout", type=float, default=60.0,
                        help="controller: stop when no status came this many seconds after "
                             "starting")
    parser.add_argument("--idle-timeout", type=float, default=1.0,
                        help="controller: stop when no status came for this many seconds "
                             "once the arm was talking")
    parser.add_argument("--cpu", type=int, help="run on this CPU only")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="run under SCHED_FIFO at this priority (1-99; 0: normal)")
    args = parser.parse_args(argv)
    try:
        check_lcm_url(args.lcm)
        overrides = ScenarioOverrides(args.scenario_text, tuple(args.sets))
        scenario = with_overrides(overrides.apply(load_scenario(args.scenario)),
                                  controller=args.controller, seed=args.seed,
                                  duration=args.duration)
        run = run_arm if args.role == "arm" else run_controller
        return run(scenario, args)
    except (ValueError, SimulationError) as error:
        log_line(args.role, f"error: {error}")
        return 2 if isinstance(error, ValueError) else 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
