"""The idc and pid baselines: matched default gains, wiring, tracking, disturbance, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sot2_drake.cli import main
from sot2_drake.core import paper_model as pm
from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.schema import Scenario, scenario_from_text
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.arm import paper_arm_plant
from sot2_drake.systems.baselines import (
    idc_gains,
    matched_acceleration_gains,
    nominal_inertias,
    pid_gains,
)

JITTER = "disturbances: {base_jitter: {enabled: true}}\n"

# Table 1 at q = 0 by hand: h11 = I1 + a1 + a2 + 2a3, h22 = I2 + a1 + a2 + 2a3, h33 = I3 + a2.
A1, A2, A3 = 36.8, 6.5, 13.0
H_AT_ZERO = np.array([3.62 + A1 + A2 + 2 * A3, 2.35 + A1 + A2 + 2 * A3, 1.95 + A2])


def run(text: str):
    return simulate(scenario_from_text(text))


def window(result, start: float, stop: float = np.inf) -> np.ndarray:
    """The joint-position errors logged for start <= t < stop, shape (n, samples)."""
    times, error = result.logs["tracking_error"]
    n = result.metrics.rmse.size
    return error[:n, (times >= start) & (times < stop)]


# --------------------------------------------------------------------------------------------
# Gains


def test_nominal_inertias_are_the_closed_form_diagonal_at_zero():
    np.testing.assert_allclose(H_AT_ZERO, [72.92, 71.65, 8.45])
    np.testing.assert_allclose(np.diag(pm.mass_matrix(np.zeros(3))), H_AT_ZERO)
    np.testing.assert_allclose(nominal_inertias(paper_arm_plant()), H_AT_ZERO, rtol=1e-12)


def test_default_gains_are_matched_to_the_smc_poles():
    lam, P = 5.0, 50.0
    p = P / H_AT_ZERO  # the SMC's second pole P/h_ii: 0.6857, 0.6978, 5.917 /s
    c = 0.5 * np.minimum(lam, p)  # the integral pole, half the slower SMC pole
    kp, ki, kd = idc_gains(Scenario(), paper_arm_plant())
    np.testing.assert_allclose(kd, lam + p + c, rtol=1e-12)
    np.testing.assert_allclose(kp, lam * p + (lam + p) * c, rtol=1e-12)
    np.testing.assert_allclose(ki, lam * p * c, rtol=1e-12)
    # Hand values (joint 1: p = 50/72.92, c = p/2; joint 3: p > Λ so c = Λ/2 = 2.5).
    np.testing.assert_allclose(kd, [6.028524, 6.046755, 13.417160], atol=1e-6)
    np.testing.assert_allclose(kp, [5.377703, 5.477263, 56.878698], atol=1e-6)
    np.testing.assert_allclose(ki, [1.175403, 1.217440, 73.964497], atol=1e-6)
    # The poles of s³ + kd s² + kp s + ki are exactly −Λ, −P/h_ii and −c.
    for j in range(3):
        roots = np.sort(np.roots([1.0, kd[j], kp[j], ki[j]]).real)
        np.testing.assert_allclose(roots, np.sort([-lam, -p[j], -c[j]]), rtol=1e-9)
    # Without the integral pole they are the two-pole match kd = Λ + P/h, kp = ΛP/h.
    np.testing.assert_allclose(kd - c, lam + P / H_AT_ZERO, rtol=1e-12)
    np.testing.assert_allclose(kp - (lam + p) * c, lam * P / H_AT_ZERO, rtol=1e-12)

    Kp, Ki, Kd = pid_gains(Scenario(), paper_arm_plant())
    np.testing.assert_allclose(Kd, H_AT_ZERO * kd, rtol=1e-12)
    np.testing.assert_allclose(Kp, H_AT_ZERO * kp, rtol=1e-12)
    np.testing.assert_allclose(Ki, H_AT_ZERO * ki, rtol=1e-12)
    # Kd = h Λ + P + h c (h c = P/2 where P/h < Λ); Kp = ΛP + h (Λ + p) c.
    np.testing.assert_allclose(Kd, [439.6, 433.25, 113.375], rtol=1e-12)
    np.testing.assert_allclose(Kd - H_AT_ZERO * c, H_AT_ZERO * lam + P, rtol=1e-12)
    np.testing.assert_allclose(Kp - H_AT_ZERO * (lam + p) * c, lam * P, rtol=1e-12)
    np.testing.assert_allclose(Kp, [392.142074, 392.445918, 480.625], atol=1e-6)


def test_matched_gains_follow_the_smc_gains():
    h = np.array([2.0, 10.0])
    kp, ki, kd = matched_acceleration_gains(np.array([4.0, 4.0]), np.array([40.0, 10.0]), h)
    # joint 1: p = 20 > Λ = 4, c = 2; joint 2: p = 1, c = 0.5.
    np.testing.assert_allclose(kd, [4 + 20 + 2, 4 + 1 + 0.5])
    np.testing.assert_allclose(kp, [80 + 24 * 2, 4 + 5 * 0.5])
    np.testing.assert_allclose(ki, [160.0, 2.0])
    scenario = scenario_from_text("smc: {surface_gain: [4.0], feedback_gain: [40.0]}")
    kp, _, kd = idc_gains(scenario, paper_arm_plant())
    p = 40.0 / H_AT_ZERO
    np.testing.assert_allclose(kd, 4.0 + p + 0.5 * np.minimum(4.0, p))


def test_built_diagrams_use_the_gains_own_plants_and_a_one_kilohertz_hold():
    built = build_diagram(scenario_from_text("controller: idc"))
    idc = built.diagram.GetSubsystemByName("idc")
    kp, ki, kd = idc_gains(built.scenario, paper_arm_plant())
    inner = idc.GetSubsystemByName("pid")
    np.testing.assert_allclose(inner.get_Kp_vector(), kp)
    np.testing.assert_allclose(inner.get_Ki_vector(), ki)
    np.testing.assert_allclose(inner.get_Kd_vector(), kd)
    assert idc.get_multibody_plant_for_control() is not built.plant
    hold = built.diagram.GetSubsystemByName("idc_zero_order_hold")
    assert hold.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(1e-3)

    built = build_diagram(scenario_from_text("controller: pid\ncontrol_period: 0.002"))
    pid = built.diagram.GetSubsystemByName("pid")
    Kp, Ki, Kd = pid_gains(built.scenario, paper_arm_plant())
    np.testing.assert_allclose(pid.get_Kp_vector(), Kp)
    np.testing.assert_allclose(pid.get_Ki_vector(), Ki)
    np.testing.assert_allclose(pid.get_Kd_vector(), Kd)
    hold = built.diagram.GetSubsystemByName("pid_zero_order_hold")
    assert hold.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(2e-3)
    assert built.diagram.HasSubsystemNamed("pid_gravity_compensation")
    assert built.diagram.HasSubsystemNamed("pid_friction_feedforward")
    off = build_diagram(scenario_from_text("controller: pid\npid: {friction_feedforward: false}"))
    assert not off.diagram.HasSubsystemNamed("pid_friction_feedforward")


def test_given_gains_override_and_broadcast():
    scenario = scenario_from_text("idc: {kp: [10.0], ki: [0.0, 1.0, 2.0]}")
    kp, ki, kd = idc_gains(scenario, paper_arm_plant())
    np.testing.assert_array_equal(kp, [10.0, 10.0, 10.0])
    np.testing.assert_array_equal(ki, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(kd, idc_gains(Scenario(), paper_arm_plant())[2])  # default


def test_gravity_compensation_holds_the_arm_still():
    """PID at rest on q_d = q(0): only G(q) holds the arm, so the error stays ~0."""
    text = (
        "controller: pid\nreference: {amplitude: [0.0], offset: [0.3, 0.5, -0.4]}\n"
        "duration: 1.0\nmetrics: {transient: 0.5}\n"
    )
    result = run(text)
    assert np.all(result.metrics.max_abs_error < 1e-9), result.metrics.max_abs_error
    _, torque = result.logs["controller_torque"]
    G = pm.gravity_vector([0.3, 0.5, -0.4])
    np.testing.assert_allclose(torque[:, -1], G, atol=1e-9)  # observed 5.7e-14 N·m


@pytest.mark.parametrize(
    "text, message",
    [
        ("controller: idc\nidc: {kp: [-1.0]}", "idc.kp[0] must be > 0"),
        ("controller: idc\nidc: {kd: [1.0, 2.0]}", "idc: kd has 2 entries; expected 1 or 3"),
        ("controller: idc\nidc: {ki: [-0.5]}", "idc.ki[0] must be >= 0"),
        ("controller: pid\npid: {kd: [0.0]}", "pid.kd[0] must be > 0"),
        ("controller: pid\npid: {ki: [1.0, 2.0, 3.0, 4.0]}",
         "pid: ki has 4 entries; expected 1 or 3"),
        ("controller: pid\npid: {kp: [-250.0]}", "pid.kp[0] must be > 0"),
    ],
)
def test_bad_gains_name_the_section_and_field(text, message):
    with pytest.raises(ScenarioError) as error:
        build_diagram(scenario_from_text(text))
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_unknown_gain_key_is_rejected():
    with pytest.raises(ScenarioError, match=r"idc\.kv: unknown key"):
        scenario_from_text("idc: {kv: [1.0]}")


# --------------------------------------------------------------------------------------------
# Closed loop (5 s each, q_d = sin t on every joint, starting on the reference)


@pytest.fixture(scope="module")
def clean():
    return {name: run(f"controller: {name}\nduration: 5.0") for name in ("smc", "idc", "pid")}


@pytest.fixture(scope="module")
def jitter():
    return {
        name: run(f"controller: {name}\nduration: 5.0\n{JITTER}")
        for name in ("smc", "idc", "pid")
    }


def test_idc_tracks_like_the_smc_without_disturbance(clean):
    # Exact model + friction feedforward: only the 1 ms hold is left; observed RMSE after the
    # 2 s transient <= 1.7e-4 rad (the SMC's <= 1.7e-4 rad).
    result = clean["idc"]
    # observed 1.04e-4 / 9.7e-5 / 1.65e-4 rad
    assert np.all(result.metrics.rmse_after_transient < 4e-4), result.metrics
    # observed 1.9e-4 / 1.8e-4 / 2.8e-4 rad
    assert np.all(result.metrics.max_abs_error < 7.5e-4), result.metrics.max_abs_error
    _, state = result.logs["state"]
    assert np.max(state[0]) > 0.99 and np.min(state[0]) < -0.95  # it really follows sin t
    _, controller = result.logs["controller_torque"]
    _, actuation = result.logs["actuation"]
    np.testing.assert_array_equal(controller, actuation)


def test_pid_tracks_sin_t_within_its_matched_bandwidth(clean):
    # No inertia/Coriolis model: H q̈_d (~72 N·m on joint 1) is rejected by feedback alone;
    # observed RMSE after 2 s ≈ [0.076, 0.100, 0.023] rad, max |e| ≈ [0.10, 0.16, 0.04].
    result = clean["pid"]
    # per joint, 2× what is observed
    assert np.all(result.metrics.rmse_after_transient < [0.15, 0.2, 0.05]), result.metrics
    assert np.all(result.metrics.max_abs_error < [0.2, 0.32, 0.08]), result.metrics.max_abs_error
    # ... but it is a real tracker: the error is a small fraction of the 1 rad amplitude.
    _, state = result.logs["state"]
    assert np.max(state[1]) > 0.8 and np.min(state[1]) < -0.8


def test_idc_without_friction_feedforward_pays_for_the_unmodelled_friction(clean):
    result = run("controller: idc\nduration: 5.0\nidc: {friction_feedforward: false}")
    # ±5 N·m of friction as a square wave: observed RMSE after 2 s ≈ [0.025, 0.023, 0.011].
    # observed ratio 241 / 249 / 63
    assert np.all(result.metrics.rmse_after_transient > 30 * clean["idc"].metrics.
                  rmse_after_transient)
    assert np.all(result.metrics.max_abs_error < 0.1)


def test_baselines_stay_bounded_under_base_jitter(clean, jitter):
    # Observed max |e| over 5 s: smc [0.032, 0.018, 0.023], idc [0.058, 0.025, 0.016],
    # pid [0.106, 0.161, 0.042] rad; the part due to the jitter (jitter run − clean run) is at
    # most [0.058, 0.025, 0.016] for idc and [0.010, 0.010, 0.007] for pid.
    bounds = {"smc": 0.05, "idc": 0.1, "pid": 0.25}
    due_to_jitter = {"smc": 0.05, "idc": 0.1, "pid": 0.02}
    for name, result in jitter.items():
        assert np.all(result.metrics.max_abs_error < bounds[name]), (name, result.metrics)
        difference = np.abs(window(result, 0.0) - window(clean[name], 0.0))
        assert np.all(difference.max(axis=1) < due_to_jitter[name]), (name, difference)
    for name in ("idc", "pid"):
        # Not growing: the jitter's effect in the last second is below its earlier peak.
        times = jitter[name].logs["tracking_error"][0]
        difference = np.abs(window(jitter[name], 0.0) - window(clean[name], 0.0))
        late = difference[:, times >= 4.0].max(axis=1)
        early = difference[:, times < 4.0].max(axis=1)
        assert np.all(late <= early), (name, late, early)


def test_integral_action_of_idc_removes_the_mean_error():
    """With the matched gains of a stiffer SMC (P = 500) the integral pole is at 2.5 /s.

    The jitter's mean −5 N·m leaves the SMC (no integral action) at e ≈ 5/(ΛP) = 2e-3 rad;
    the IDC's integral removes it (observed |mean e| over the last π s <= 6e-5 rad), and the
    same IDC with ki = 0 keeps a mean error of ≈ 2e-3 to 4e-3 rad. (With the paper's P = 50
    the integral pole is 0.34 /s: the mean is gone only after ~20 s.)
    """
    stiff = f"duration: 5.0\n{JITTER}smc: {{feedback_gain: [500.0]}}\n"
    smc = run("controller: smc\n" + stiff)
    idc = run("controller: idc\n" + stiff)
    no_integral = run("controller: idc\nidc: {ki: [0.0]}\n" + stiff)
    # A whole period of the π-periodic H(q(t)): the periodic part of the error averages out.
    mean = {key: window(r, 5.0 - np.pi).mean(axis=1)
            for key, r in (("smc", smc), ("idc", idc), ("ki0", no_integral))}
    # observed over seeds 0-2: smc within 1.7 % of 2e-3 rad; |idc/smc| <= 0.028 and
    # |idc/ki0| <= 0.023 (seed 0, the one run here: 1.3 %, 0.028, 0.023)
    np.testing.assert_allclose(mean["smc"], 5.0 / (5.0 * 500.0), rtol=0.05)
    assert np.all(np.abs(mean["idc"]) < 0.06 * np.abs(mean["smc"])), mean
    assert np.all(np.abs(mean["idc"]) < 0.05 * np.abs(mean["ki0"])), mean


# --------------------------------------------------------------------------------------------
# Command line


@pytest.mark.parametrize("controller", ["idc", "pid"])
def test_cli_runs_the_baselines(tmp_path: Path, capsys, controller):
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("name: baseline\nduration: 20.0\nmetrics: {transient: 0.2}\n")
    summary_path = tmp_path / "summary.json"
    code = main(["run", str(scenario), "--controller", controller, "--duration", "0.5",
                 "--json", str(summary_path)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert f"controller {controller}" in captured.out
    summary = json.loads(summary_path.read_text())
    assert summary["controller"] == controller and summary["duration"] == 0.5
    assert len(summary["rmse"]) == 3 and all(np.isfinite(summary["rmse"]))
