"""The co-simulation's failure paths: the arm dying, the controller failing to start or
hanging, a non-finite state on either side, and the scheduling options (`--rt-priority`,
`--pin-cpus`) applied where the system permits them and refused in one line where it does not.

Every run here is two real processes on a multicast group with ttl = 0 (nothing leaves the
host), 4 ms periods (only the protocol and the fault handling are under test, not the timing),
and each wait is bounded; the test asserts the bound it relies on."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cosim_helpers import Listener, random_udpm_url, short_5_4
from pydrake.lcm import DrakeLcm

from sot2_drake.cli import main
from sot2_drake.deploy.cosim import (
    CosimError,
    CosimOptions,
    finish,
    run_in_process,
    run_two_processes,
    start_processes,
)
from sot2_drake.deploy.messages import STATUS_CHANNEL, encode_status
from sot2_drake.deploy.processes import prepare_process
from sot2_drake.deploy.realtime import apply_scheduling, cosim_cpus, scheduling
from sot2_drake.scenario.schema import load_scenario
from sot2_drake.scenario.wiring import SimulationError

PERIOD = 0.004


def scenario_file(tmp_path: Path, duration: float = 3.0, outage: float = 0.2) -> Path:
    return short_5_4(tmp_path, outage=outage, duration=duration, transient=outage + 0.1,
                     control_period=PERIOD)


def wait_for_commands(listener: Listener, processes, count: int, seconds: float = 60) -> None:
    """Until the listener saw ``count`` commands (the controller answers the arm)."""
    deadline = time.monotonic() + seconds
    while len(listener.command_utimes) < count:
        assert time.monotonic() < deadline, processes.controller_log[-3:]
        assert processes.arm.poll() is None, processes.arm_log[-3:]
        time.sleep(0.01)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_a_dead_arm_stops_the_controller_and_cosim_keeps_its_logs(tmp_path, sig):
    """The arm is killed mid-run: the controller notices the silence within its status
    timeout and exits 1 naming it; `finish` raises within that timeout plus a few seconds,
    in one line naming both; on SIGTERM the arm first writes its logs up to then (kept, and
    named in the message), on SIGKILL it cannot, and the message says there are none."""
    scenario = load_scenario(scenario_file(tmp_path, duration=6.0))
    options = CosimOptions(lcm_url=random_udpm_url(), status_timeout=0.5, stop_grace=2.0)
    listener = Listener(options.lcm_url)
    try:
        processes = start_processes(scenario, options, tmp_path)
        wait_for_commands(listener, processes, 100)  # t ≈ 0.6 s
        processes.arm.send_signal(sig)
        killed = time.monotonic()
        with pytest.raises(CosimError) as info:
            finish(scenario, processes, options)
        elapsed = time.monotonic() - killed
    finally:
        listener.stop()
    error = info.value
    # The controller ended by itself, 0.5 s after the last status (plus its 10 ms waits).
    assert error.codes["controller"] == 1 and not processes.stopped
    assert elapsed < options.status_timeout + options.stop_grace + 1.0
    message = str(error)
    assert "\n" not in message
    assert "the controller process exited 1 (no status from the arm for 0.5 s" in message
    assert "the arm stopped or died" in message
    controller = json.loads((tmp_path / "controller.json").read_text())
    assert "no status from the arm" in controller["stopped"]["reason"]
    last_command = listener.command_utimes[-1] * 1e-6
    if sig == signal.SIGKILL:
        assert error.codes["arm"] == -9 and "was killed by SIGKILL" in message
        assert error.logs is None and error.directory is None
        assert "the arm left no logs" in message
        return
    assert error.codes["arm"] == 143
    assert "the arm process exited 143 (terminated by SIGTERM at t = " in message
    assert f"are in {tmp_path / 'arm.npz'}" in message and error.directory == tmp_path
    arm = json.loads((tmp_path / "arm.json").read_text())
    stopped_at = arm["stopped"]["at"]
    assert arm["stopped"]["reason"].startswith("terminated by SIGTERM")
    # The logs run from 0 to where the arm stopped, every period, finite, and the torque
    # applied after the outage is the controller's (not zero).
    times, state = error.logs["state"]
    assert times[0] == 0.0 and abs(times[-1] - stopped_at) <= PERIOD + 1e-9
    assert last_command - PERIOD <= stopped_at < scenario.duration
    np.testing.assert_allclose(np.diff(times), PERIOD, atol=1e-9)
    assert np.all(np.isfinite(state))
    times, torque = error.logs["actuation"]
    assert np.any(torque[:, times > 0.3] != 0.0)
    assert arm["statuses_sent"] == round(stopped_at / PERIOD)


def test_a_controller_that_cannot_import_makes_cosim_exit_1_with_the_reason(
        tmp_path, monkeypatch, capsys):
    """An import error in the controller process (a broken `pydrake` ahead on its
    PYTHONPATH, read only by the children): `sot2-drake cosim` exits 1 within seconds, in
    one line carrying the child's own error, and starts no arm."""
    broken = tmp_path / "broken"
    (broken / "pydrake").mkdir(parents=True)
    (broken / "pydrake" / "__init__.py").write_text(
        "raise ImportError('simulated: this pydrake is broken')\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(broken), *filter(None, [os.environ.get("PYTHONPATH")])]))
    path = scenario_file(tmp_path)
    start = time.monotonic()
    code = main(["cosim", str(path), "--lcm", random_udpm_url()])
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err
    assert code == 1 and elapsed < 30
    last = err.strip().splitlines()[-1]
    assert last.startswith("sot2-drake: simulation failed: the controller process failed to "
                           "start (exited 1): ImportError: simulated: this pydrake is broken")


def test_a_controller_that_never_gets_ready_is_stopped_after_the_startup_timeout(
        tmp_path, monkeypatch):
    """A controller process that hangs before it is ready (a `sitecustomize` that sleeps,
    read only by the children): the start-up times out after `startup_timeout`, the process
    is killed (its pid is gone), the error says so, and no run directory is left."""
    hang = tmp_path / "hang"
    hang.mkdir()
    pid_file = tmp_path / "pid"
    (hang / "sitecustomize.py").write_text(
        f"import os, time\nopen({str(pid_file)!r}, 'w').write(str(os.getpid()))\n"
        "time.sleep(120)\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(hang), *filter(None, [os.environ.get("PYTHONPATH")])]))
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    scenario = load_scenario(scenario_file(tmp_path))
    options = CosimOptions(lcm_url=random_udpm_url(), startup_timeout=3.0)
    start = time.monotonic()
    with pytest.raises(SimulationError, match=r"did not start within 3 s \(no output\): "
                                              r"stopped it"):
        run_two_processes(scenario, options)
    assert time.monotonic() - start < 3.0 + 5.0
    pid = int(pid_file.read_text())
    assert not Path(f"/proc/{pid}").exists()  # killed and reaped
    assert not list(tmp_path.glob("sot2_cosim_*"))


def test_a_hung_controller_makes_the_arm_stop_for_want_of_a_first_command(tmp_path):
    """The controller is ready, then freezes (SIGSTOP) before its first command: the arm
    stops `first_command_timeout` after the outage's end, motors off all along, and writes
    its logs; the frozen controller is stopped by cosim (SIGTERM cannot reach a stopped
    process: SIGKILL); the error names both."""
    scenario = load_scenario(scenario_file(tmp_path, duration=6.0, outage=0.2))
    options = CosimOptions(lcm_url=random_udpm_url(), first_command_timeout=0.5,
                           status_timeout=0.5, stop_grace=1.0)
    processes = start_processes(scenario, options, tmp_path)
    os.kill(processes.controller.pid, signal.SIGSTOP)
    start = time.monotonic()
    with pytest.raises(CosimError) as info:
        finish(scenario, processes, options)
    # The arm's real time to 0.7 s plus its start-up (a few s), then 1.5 s grace, 2 s kill.
    assert time.monotonic() - start < 30
    error = info.value
    assert error.codes == {"arm": 1, "controller": -9}
    message = str(error)
    assert "the arm process exited 1 (no command from the controller by t = 0.700 s (0.5 s " \
           "after the outage's end): the controller is not answering)" in message
    assert "controller stopped by cosim: still running 1.5 s after the arm ended" in message
    times, torque = error.logs["actuation"]
    assert abs(times[-1] - 0.7) <= PERIOD + 1e-9 and np.all(torque == 0.0)


def test_a_non_finite_arm_state_stops_the_arm_which_says_so(tmp_path):
    """An absurd initial velocity (1e150 rad/s: its square overflows) makes the arm's
    dynamics non-finite in its first step: the arm stops and says why, writes what it has,
    cosim stops the controller (which never got a status) and raises, naming the arm's
    reason."""
    path = scenario_file(tmp_path)
    path.write_text(path.read_text().replace("velocities: [0.0]", "velocities: [1.0e+150]"))
    scenario = load_scenario(path)
    options = CosimOptions(lcm_url=random_udpm_url(), status_timeout=0.5, stop_grace=1.0)
    processes = start_processes(scenario, options, tmp_path)
    start = time.monotonic()
    with pytest.raises(CosimError) as info:
        finish(scenario, processes, options)
    assert time.monotonic() - start < 30
    error = info.value
    assert error.codes["arm"] == 1 and error.codes["controller"] == -15
    message = str(error)
    assert "the arm process exited 1 (simulation failed at t = 0.0" in message
    assert "NaN" in message
    arm = json.loads((tmp_path / "arm.json").read_text())
    assert arm["statuses_sent"] == 0 and "NaN" in arm["stopped"]["reason"]


def test_a_non_finite_status_stops_the_controller_which_says_so(tmp_path):
    """A status whose state is not finite (from a third participant on the bus, after the
    controller started answering): the controller stops at once, naming the status; the
    arm, motors off from then on, runs to its end; cosim raises with the controller's
    reason. In one process the same status stops the lockstep run."""
    scenario = load_scenario(scenario_file(tmp_path, duration=2.0))
    options = CosimOptions(lcm_url=random_udpm_url(), command_timeout=0.05)
    listener = Listener(options.lcm_url, nan_status_from=50)
    try:
        processes = start_processes(scenario, options, tmp_path)
        with pytest.raises(CosimError) as info:
            finish(scenario, processes, options)
    finally:
        listener.stop()
    error = info.value
    assert error.codes == {"arm": 0, "controller": 1}
    assert listener.nan_sent >= 1
    assert "the controller process exited 1 (the arm's status of t = " in str(error)
    assert "is not finite (q, q̇ = [nan" in str(error)
    arm = json.loads((tmp_path / "arm.json").read_text())
    assert arm["command_losses"] and arm["max_abs_torque_after_loss"] == 0.0
    times, torque = error.logs["actuation"]
    assert times[-1] == pytest.approx(scenario.duration)

    lcm = DrakeLcm("memq://")

    def inject(arm, controller):
        if arm.k == 100:
            sample = np.zeros(9)
            sample[4] = np.inf
            lcm.Publish(STATUS_CHANNEL, encode_status(round(arm.k * PERIOD * 1e6), sample))
            arm.poll()

    with pytest.raises(SimulationError, match=r"controller: the arm's status of t = 0\.4000 s "
                                              r"is not finite \(q, q̇ = \[ 0\.  0\.  0\.  0\. inf"):
        run_in_process(scenario, lcm=lcm, before_controller_step=inject)


def _fifo_permitted(priority: int) -> bool:
    """Whether a child of this process may take SCHED_FIFO (asked of a throwaway child)."""
    probe = subprocess.run(
        [sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                               f"os.sched_param({priority}))"], capture_output=True)
    return probe.returncode == 0


@pytest.mark.skipif(cosim_cpus() is None, reason="pinning needs two CPUs")
def test_rt_priority_and_pin_cpus_are_applied_where_permitted(tmp_path, capsys):
    """`sot2-drake cosim --rt-priority 10 --pin-cpus`: each child reports the scheduling the
    kernel gives it: on its own CPU, and SCHED_FIFO 10 where the system permits it, else
    normal with the refusal in one line on stderr. The run completes either way."""
    path = scenario_file(tmp_path, duration=1.0)
    out = tmp_path / "c.json"
    code = main(["cosim", str(path), "--lcm", random_udpm_url(), "--rt-priority", "10",
                 "--pin-cpus", "--json", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err[-2000:]
    summary = json.loads(out.read_text())
    arm_cpu, controller_cpu = cosim_cpus()
    permitted = _fifo_permitted(10)
    for role, cpu in (("arm", arm_cpu), ("controller_side", controller_cpu)):
        state = summary[role]["scheduling"]
        assert state["cpus"] == [cpu], role
        if permitted:
            assert (state["policy"], state["priority"], state["refused"]) == ("SCHED_FIFO", 10, [])
        else:
            assert state["policy"] != "SCHED_FIFO" and len(state["refused"]) == 1
            assert "SCHED_FIFO priority 10 not permitted" in captured.err
    assert "scheduling: arm " in captured.out


def test_refused_scheduling_is_said_in_one_line_and_the_process_runs_on(monkeypatch, capsys):
    """Where the kernel refuses SCHED_FIFO (no CAP_SYS_NICE, e.g. in a container) or the
    CPU, the process says so, in one line each, and goes on at normal scheduling."""
    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    before = scheduling()
    args = argparse.Namespace(cpu=10_000, rt_priority=50)
    state = prepare_process("arm", args)
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"[arm] cannot pin to CPU 10000 (allowed: {before['cpus']}): running on any",
        "[arm] SCHED_FIFO priority 50 not permitted (Operation not permitted: it needs "
        "CAP_SYS_NICE or an rtprio limit, `ulimit -r`, of at least 50): running at normal "
        "priority",
    ]
    assert state["policy"] == before["policy"] and state["cpus"] == before["cpus"]
    assert len(state["refused"]) == 2
    assert apply_scheduling(None, 150)[1] == [
        "SCHED_FIFO priority 150 is outside 1-99: running at normal priority"]
    assert apply_scheduling(None, 0) == (before, [])


def test_no_run_directory_is_left_behind_by_a_run_that_failed_to_start(tmp_path, monkeypatch):
    """A controller that exits at once (its scenario file changed under it after cosim
    loaded it): the error carries the child's own message; no directory is left."""
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    path = scenario_file(tmp_path)
    scenario = load_scenario(path)
    path.write_text("name: [not, a, scenario\n")
    with pytest.raises(SimulationError, match=r"the controller process failed to start "
                                              r"\(exited 2\): .*short_5_4\.yaml"):
        run_two_processes(scenario, CosimOptions(lcm_url=random_udpm_url()))
    assert not list((tmp_path / "tmp").iterdir())
    shutil.rmtree(tmp_path / "tmp")
