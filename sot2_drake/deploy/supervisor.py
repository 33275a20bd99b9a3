"""The two processes of a co-simulation seen from the parent (``sot2-drake cosim``): how
to run (:class:`CosimOptions`), starting them (:func:`start_processes`: the controller first,
up to its ``ready`` line, within ``startup_timeout``, then the arm), waiting for them with
every wait bounded (:meth:`CosimProcesses.wait`: a child still running when it should have
ended is stopped, SIGTERM then SIGKILL), and, when one failed, the one-line account of which
ended how and why, with the arm's logs kept (:func:`failure`, :class:`CosimError`)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sot2_drake.deploy.messages import DEFAULT_COMMAND_TIMEOUT, DEFAULT_LCM_URL, check_lcm_url
from sot2_drake.deploy.realtime import cosim_cpus
from sot2_drake.scenario.overrides import ScenarioOverrides
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import SimulationError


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
    load_memory: str | None = None
    """A learned-memory file the controller warm-starts from
    (:mod:`sot2_drake.scenario.learned_memory`)."""
    save_memory: str | None = None
    """Where the controller writes its learned memory at the end of a run that did not
    fail."""
    arm_side: str = "lockstep"
    """``lockstep``: our arm (:class:`~.arm_side.ArmSide`); ``drake-iiwa``: Drake's simulated
    iiwa driver stack (:mod:`.drake_iiwa_arm`), free-running; the controller then talks on
    ``IIWA_STATUS`` / ``IIWA_COMMAND``."""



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
        for flag, path in (("--load-memory", options.load_memory),
                           ("--save-memory", options.save_memory)):
            if path:
                command += [flag, str(path)]
    if options.rt_priority:
        command += ["--rt-priority", str(options.rt_priority)]
    cpus = cosim_cpus() if options.pin_cpus else None
    if cpus is not None:
        command += ["--cpu", str(cpus[0] if role == "arm" else cpus[1])]
    if options.arm_side == "drake-iiwa":
        if role == "arm":
            command += ["--arm-side", "drake-iiwa"]
        else:  # Drake's channels; its clock starts at 0 as ours
            command += ["--status-channel", "IIWA_STATUS", "--command-channel", "IIWA_COMMAND"]
    if role == "arm":
        command += ["--command-timeout", repr(options.command_timeout),
                    "--first-command-timeout", repr(options.first_command_timeout)]
        if logs is not None:
            command += ["--logs", str(logs)]
        if options.meshcat:
            command.append("--meshcat")
    return command


class _Ready:
    """Set when the controller said ``ready`` (``said``), or when its output ended first."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.said = False


def _forward(stream, lines: list[str], ready: _Ready | None) -> None:
    """Copies a child's output lines (prefixed by the child) to our stderr and keeps them."""
    for raw in stream:
        line = raw.rstrip("\n")
        if ready is not None and line == "ready":
            ready.said = True
            ready.event.set()
            continue
        lines.append(line)
        print(line, file=sys.stderr, flush=True)
    if ready is not None:
        ready.event.set()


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
            return line.removeprefix(prefix + "error: ").split(": stopping")[0]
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


def load_logs(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The logs an arm process wrote (``--logs``): name → (times, data)."""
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
        kept = load_logs(npz)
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
    ready = _Ready()
    controller = subprocess.Popen(
        _child_command("controller", scenario, options, directory / "controller.json"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=environment,
    )
    threads = [threading.Thread(target=_forward, daemon=True,
                                args=(controller.stdout, controller_log, ready))]
    threads[0].start()
    ready.event.wait(options.startup_timeout)
    if not ready.said or controller.poll() is not None:
        code = controller.poll()
        if code is None and ready.event.is_set():  # its output ended: it is exiting
            try:
                code = controller.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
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
