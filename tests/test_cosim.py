"""Co-simulation over LCM (`sot2-drake cosim`): timing, 5.4, two processes, faults."""

from __future__ import annotations

import dataclasses
import json
import random
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from drake import lcmt_iiwa_command
from pydrake.lcm import DrakeLcm

from sot2_drake.cli import main
from sot2_drake.deploy.cosim import CosimOptions, collect, run_in_process, start_processes
from sot2_drake.deploy.messages import COMMAND_CHANNEL, command_problem
from sot2_drake.scenario.schema import load_scenario, scenario_from_text
from sot2_drake.scenario.wiring import simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER_5_4 = ROOT / "diagrams" / "paper_5_4_cosim.yaml"
SUMMARY_KEYS = ("rmse_after_outage", "controller_cycle_us", "round_trip_ms", "messages_lost",
                "commands_rejected")


def short_5_4(tmp_path: Path, outage: float, duration: float, transient: float,
              control_period: float = 0.001) -> Path:
    """diagrams/paper_5_4_cosim.yaml with a shorter outage, run and transient window (and,
    where only the protocol is under test, a longer control period)."""
    text = PAPER_5_4.read_text()
    for pattern, value in ((r"outage_until: 2\.0", f"outage_until: {outage}"),
                           (r"^duration: 10\.0", f"duration: {duration}"),
                           (r"transient: 6\.0", f"transient: {transient}"),
                           (r"^control_period: 0\.001", f"control_period: {control_period}")):
        text, count = re.subn(pattern, value, text, flags=re.MULTILINE)
        assert count == 1, pattern
    path = tmp_path / "short_5_4.yaml"
    path.write_text(text)
    return path


def udp_ports_bound() -> set[int]:
    """Local UDP ports with a socket bound on this host (from /proc/net/udp, udp6)."""
    ports = set()
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        ports.update(int(line.split()[1].rsplit(":", 1)[1], 16) for line in lines)
    return ports


def random_udpm_url() -> str:
    bound = udp_ports_bound()
    port = random.choice([p for p in range(30000, 60000) if p not in bound])
    return f"udpm://239.241.129.92:{port}?ttl=0"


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
    # The recovery after the outage dominates: within 1 %. Steady tracking after 4 s differs
    # by the extra period of transport and different random draws: within 25 %.
    np.testing.assert_allclose(cosim["rmse"], single.metrics.rmse, rtol=0.01)
    np.testing.assert_allclose(cosim["rmse_after_transient"],
                               single.metrics.rmse_after_transient, rtol=0.25)
    assert max(cosim["rmse_after_transient"]) < 0.2
    assert cosim["messages_lost"] == 0 and cosim["commands_rejected"] == 0
    assert 0 < cosim["controller_cycle_us"]["median"] < 2000  # the paper's 2 ms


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


def test_two_processes_over_udp_loopback_from_the_command_line(tmp_path):
    """Two processes over UDP, paced by the wall clock. What is tested is the protocol (the
    first command answers the status of the outage's end, nothing is rejected, the sockets are
    released), so the period is 4 ms: at 1 ms a controller process starved of CPU by other jobs
    falls behind the real-time arm and the run ends as a real-time failure (seen once with two
    test runs sharing both cores)."""
    period = 0.004
    path = short_5_4(tmp_path, outage=0.3, duration=1.5, transient=1.0, control_period=period)
    url = random_udpm_url()
    port = int(url.split(":")[2].split("?")[0])
    out = tmp_path / "cosim.json"
    completed = subprocess.run(
        [sys.executable, "-m", "sot2_drake.cli", "cosim", str(path), "--lcm", url,
         "--json", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert completed.returncode == 0, completed.stderr[-2000:]
    assert "round trip" in completed.stdout and "controller cycle" in completed.stdout
    summary = json.loads(out.read_text())
    for key in SUMMARY_KEYS:
        assert key in summary
    assert summary["processes"] == 2 and summary["exit_codes"] == {"arm": 0, "controller": 0}
    # Real time on a shared machine: a late first answer is applied a period or two later.
    assert 0.3 - 1e-9 <= summary["arm"]["first_command_applied_at"] <= 0.3 + 2.5 * period
    assert summary["round_trip_ms"]["count"] > 0.5 * (1.5 - 0.3) / period
    assert summary["commands_rejected"] == 0
    assert len(summary["rmse_after_outage"]) == 3 and max(summary["rmse_after_transient"]) < 2
    time.sleep(0.2)
    assert port not in udp_ports_bound(), "an LCM socket is still bound after the run"


def test_killing_the_controller_process_makes_the_arm_apply_zero_torque(tmp_path):
    scenario = load_scenario(short_5_4(tmp_path, outage=0.2, duration=2.0, transient=1.0))
    options = CosimOptions(lcm_url=random_udpm_url(), command_timeout=0.05)
    processes = start_processes(scenario, options, tmp_path)
    deadline = time.monotonic() + 60
    while not any("running" in line for line in processes.arm_log):
        assert time.monotonic() < deadline and processes.arm.poll() is None
        time.sleep(0.01)
    time.sleep(0.8)
    processes.controller.kill()
    codes = processes.wait(timeout=60)
    assert codes["arm"] == 0 and codes["controller"] == -9
    arm = collect(scenario, processes, codes, options.lcm_url).summary["arm"]
    (loss,) = arm["command_losses"]
    assert loss["detected_at"] - loss["last_command_at"] <= 0.05 + 0.002
    assert arm["max_abs_torque_after_loss"] == 0.0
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
