"""Scenario keys that were not tested: each changes the run as it should (issue 15, item 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sot2_drake.cli import main
from sot2_drake.experiments.paper import experiment_grid
from sot2_drake.scenario.schema import scenario_from_text
from sot2_drake.scenario.wiring import simulate

SHORT = "duration: 1.0\nmetrics: {transient: 0.5}\n"


def test_reference_frequency_phase_and_offset_against_the_closed_form():
    text = ("reference: {amplitude: [0.5, 1.0, 0.2], angular_frequency: [2.0, 0.5, 3.0], "
            "phase: [0.3, 0.0, -1.0], offset: [0.1, -0.2, 0.0]}\n" + SHORT)
    times, desired = simulate(scenario_from_text(text)).logs["desired_state"]
    a, w = np.array([0.5, 1.0, 0.2]), np.array([2.0, 0.5, 3.0])
    phase, offset = np.array([0.3, 0.0, -1.0]), np.array([0.1, -0.2, 0.0])
    t = times[None, :]
    np.testing.assert_allclose(desired[:3], offset[:, None] + a[:, None] * np.sin(
        w[:, None] * t + phase[:, None]), atol=1e-12)
    np.testing.assert_allclose(desired[3:], (a * w)[:, None] * np.cos(
        w[:, None] * t + phase[:, None]), atol=1e-12)


def test_logging_period_sets_the_log_spacing():
    times, _ = simulate(scenario_from_text(SHORT + "logging: {period: 0.01}\n")).logs["state"]
    np.testing.assert_allclose(np.diff(times), 0.01, atol=1e-12)
    assert times.size == 101


def test_measurement_noise_reaches_the_controller_and_jitter_the_plant():
    text = SHORT + ("controller: smc\ndisturbances: {base_jitter: {enabled: true}, "
                    "measurement_noise: {position_std: [0.01], velocity_std: [0.1]}}\n")
    result = simulate(scenario_from_text(text))
    _, state = result.logs["state"]
    _, measured = result.logs["estimated_state"]
    noise = measured - state
    # observed over seeds 0-2: std 0.0098-0.0102 rad and 0.099-0.101 rad/s (≤ 2.4 % off)
    np.testing.assert_allclose([noise[:3].std(), noise[3:].std()], [0.01, 0.1], rtol=0.06)
    _, jitter = result.logs["base_jitter"]
    assert np.all(jitter[:, 1:] <= 0.0) and np.all(jitter[:, 1:] >= -10.0)
    # the jitter reaches the plant: the same run without it tracks differently
    quiet = simulate(scenario_from_text(SHORT + "controller: smc\ndisturbances: "
                                        "{measurement_noise: {position_std: [0.01], "
                                        "velocity_std: [0.1]}}\n"))
    assert not np.allclose(quiet.logs["state"][1], state)


def test_friction_smoothing_plant_time_step_and_simulator_change_the_run():
    base = simulate(scenario_from_text(SHORT)).logs["state"][1]
    # a different run, the same motion: observed max |Δx| 4.7e-3, 2.0e-3, 3.4e-6
    for key, bound in (("friction_smoothing: 0.5", 0.012), ("plant_time_step: 0.001", 5e-3),
                       ("simulator: {integration_scheme: runge_kutta2, max_step_size: 0.001}",
                        1e-5)):
        other = simulate(scenario_from_text(SHORT + key + "\n")).logs["state"][1]
        difference = np.abs(other - base).max()
        assert 0.0 < difference < bound, (key, difference)


def test_a_failed_simulation_exits_1_with_one_line(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text("name: s\nduration: 2.0\nmetrics: {transient: 1.0, divergence_bound: 1e-6}\n"
                    "initial_state: {on_reference: false}\n")
    code = main(["run", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "diverged" in err[0]


def test_paper_seeds_sets_the_number_of_runs():
    specs = experiment_grid(Path(__file__).resolve().parents[1] / "diagrams", ["smc", "t2"],
                            seeds=3, duration=None)
    assert len(specs) == 3 * 2 * 3 and sorted({s.seed for s in specs}) == [0, 1, 2]
    assert all(bool(s.keep_logs) == (s.seed == 0) for s in specs)


def test_controller_model_coulomb_friction_is_the_smcs_not_the_arms():
    """controller_model.coulomb_friction sets the λ of the SMC's F(q̇) = λ sgn q̇ (18), apart
    from the arm's (the paper arm's 5 N·m): the first command, computed at the shared initial
    state (on the reference, q̇(0) = [1, −1, 1]), moves by exactly (λ_model − 5) sgn q̇(0);
    changing the arm's λ leaves it unchanged, but not the motion that follows."""
    text = ("reference: {amplitude: [1.0], phase: [0.0, 3.141592653589793, 0.0]}\n"
            "duration: 0.01\nmetrics: {transient: 0.005}\n")

    def run(extra: str) -> tuple[np.ndarray, np.ndarray]:
        logs = simulate(scenario_from_text(text + "controller: smc\n" + extra)).logs
        return logs["controller_torque"][1], logs["state"][1]

    own, state = run("")
    np.testing.assert_allclose(state[3:, 0], [1.0, -1.0, 1.0], atol=1e-12)
    model = "controller_model: {coulomb_friction: [1.0, 2.0, 3.0]}\n"
    other, _ = run(model)
    # samples 0 and 1: the command of the update at t = 0 (before the runs part)
    np.testing.assert_allclose(other[:, :2] - own[:, :2],
                               [[1.0 - 5.0] * 2, [-(2.0 - 5.0)] * 2, [3.0 - 5.0] * 2], atol=1e-9)
    other_arm, other_arm_state = run("arm: !PaperArmConfig {coulomb_friction: [0.5, 0.5, 0.5]}\n"
                                     + model)
    np.testing.assert_array_equal(other_arm[:, :2], other[:, :2])
    assert not np.allclose(other_arm[:, 2:], other[:, 2:])  # the arm's own λ moved the arm
    assert not np.allclose(other_arm_state[:, 2:], state[:, 2:])
