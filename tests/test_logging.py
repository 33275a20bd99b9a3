"""What a run logs and how often (``logging.period``, ``logging.signals``, the ``logs`` argument),
and the divergence monitor: the loggers only read, so a run with fewer or sparser loggers is
the same run, and the monitor stops a run at the step that breaks it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from sot2_drake.core.checks import ScenarioError
from sot2_drake.core.metrics import tracking_metrics
from sot2_drake.experiments.paper import PAPER_LOGS
from sot2_drake.experiments.runner import FIGURE_SAMPLE_STRIDE, RunSpec, run_one
from sot2_drake.experiments.suite import SUITE_LOGS
from sot2_drake.experiments.sweep import SWEEP_LOGS
from sot2_drake.scenario.divergence import DIVERGENCE_CHECK_STRIDE, divergence_monitor
from sot2_drake.scenario.loggers import LOG_SIGNALS, SUMMARY_LOGS
from sot2_drake.scenario.schema import load_scenario, scenario_from_text, with_overrides, with_text
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.views.graphviz import stable_graphviz

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
PAPER_5_2 = DIAGRAMS / "paper_5_2_jitter_interference.yaml"
SUITE_CONTROL = DIAGRAMS / "suite" / "control_paper_5_2.yaml"
EVERYTHING = (
    "disturbances: {measurement_noise: {position_std: [0.001], velocity_std: [0.01]}}\n"
    "plant_uncertainty: {viscous_friction: [0.5]}\nlogging: {model_residual: true}\n"
)
"""On top of 5.2 (jitter, interference): every optional signal of the wiring."""
TIMING = ("wall_time_s", "realtime_factor")


def short(path: Path, controller: str, duration: float = 2.0, text: str = ""):
    scenario = with_overrides(load_scenario(path), controller=controller, duration=duration,
                              transient=duration / 2)
    return with_text(scenario, text) if text else scenario


def untimed(summary: dict) -> dict:
    return {key: value for key, value in summary.items() if key not in TIMING}


def test_by_default_every_signal_is_logged_and_the_diagram_is_the_same():
    scenario = short(PAPER_5_2, "t2", text=EVERYTHING)
    every = build_diagram(scenario)
    assert set(every.loggers) == {
        "state", "desired_state", "tracking_error", "controller_torque", "actuation",
        "sliding_surface", "smc_torque", "compensation", "num_rules", "index", "base_jitter",
        "viscous_friction", "estimated_state", "signal_interference", "model_residual",
        "acceleration"}
    # naming every signal builds the default diagram (the .dot files of tests/test_cli.py)
    named = build_diagram(scenario, logs=list(every.loggers))
    assert stable_graphviz(named.diagram) == stable_graphviz(every.diagram)


def test_only_the_signals_asked_for_are_logged():
    scenario = short(PAPER_5_2, "t2")
    built = build_diagram(scenario, logs=("num_rules", "compensation", "model_residual"))
    # in the diagram's order; tracking_error always; model_residual: not in this diagram
    assert list(built.loggers) == ["tracking_error", "compensation", "num_rules"]
    assert list(build_diagram(scenario, logs=()).loggers) == ["tracking_error"]
    smc = build_diagram(with_text(scenario, "logging: {signals: [num_rules, state]}\n"),)
    assert list(smc.loggers) == ["state", "tracking_error", "num_rules"]
    assert list(build_diagram(with_overrides(scenario, controller="smc"),
                              logs=SUMMARY_LOGS).loggers) == ["tracking_error", "actuation"]


def test_an_unknown_signal_is_an_error_naming_it():
    scenario = short(PAPER_5_2, "smc")
    with pytest.raises(ScenarioError, match=r"logs: unknown signal\(s\) 'tracking_eror'; "
                                            r"expected some of state, desired_state"):
        build_diagram(scenario, logs=("tracking_eror", "state"))
    with pytest.raises(ScenarioError, match=r"logging.signals: unknown signal\(s\) 'torque'"):
        simulate(with_text(scenario, "logging: {signals: [state, torque]}\n"))
    with pytest.raises(ScenarioError, match="expected a list of signal names"):
        build_diagram(scenario, logs="state")
    with pytest.raises(ValueError, match="pass logs to build_diagram"):
        simulate(scenario, build_diagram(scenario), logs=("state",))


def test_every_signal_a_controller_logs_is_a_known_name():
    for controller in ("smc", "smc_i", "t1", "t2", "idc", "pid", "adaptive"):
        built = build_diagram(short(PAPER_5_2, controller, text=EVERYTHING))
        assert set(built.loggers) <= set(LOG_SIGNALS), controller


@pytest.mark.parametrize(("path", "keep"), [(PAPER_5_2, PAPER_LOGS), (SUITE_CONTROL, SUITE_LOGS)])
def test_the_paper_and_suite_runs_with_their_loggers_equal_the_fully_logged_run(path, keep):
    full = simulate(short(path, "t2"))
    record = run_one(RunSpec(str(path), "t2", 0, 2.0, keep, transient=1.0))
    assert record.summary == {**untimed(full.summary()), **{k: record.summary[k] for k in TIMING}}
    assert record.summary["saturated_fraction"] is not None and record.summary["final_rules"]
    assert set(record.logs) == set(keep) & set(full.logs)
    for name, (times, data) in record.logs.items():  # the figures' samples, exactly
        np.testing.assert_array_equal(times, full.logs[name][0][::FIGURE_SAMPLE_STRIDE])
        np.testing.assert_array_equal(data, full.logs[name][1][:, ::FIGURE_SAMPLE_STRIDE])
    swept = simulate(short(path, "t2"), logs=SWEEP_LOGS).summary()  # what a sweep record reads
    for key in ("rmse", "rmse_after_transient", "max_abs_error", "final_rules",
                "max_rules_seen"):
        assert swept[key] == full.summary()[key], key


def test_logging_period_is_honoured_by_every_logger_and_changes_nothing_else():
    scenario = short(PAPER_5_2, "t2", duration=0.5, text=EVERYTHING)
    full = simulate(scenario)
    sparse = simulate(with_text(scenario, "logging: {period: 0.005}\n"))
    assert set(sparse.logs) == set(full.logs) and len(sparse.logs) == 16
    for name, (times, data) in sparse.logs.items():
        np.testing.assert_allclose(np.diff(times), 0.005, atol=1e-12, err_msg=name)
        assert times.size == 101, name
        # the run is the same: its samples are every 5th of the per-period log, bit for bit
        np.testing.assert_array_equal(times, full.logs[name][0][::5], err_msg=name)
        np.testing.assert_array_equal(data, full.logs[name][1][:, ::5], err_msg=name)
    times, error = full.logs["tracking_error"]
    expected = tracking_metrics(times[::5], error[:3, ::5], 0.25)
    np.testing.assert_array_equal(sparse.metrics.rmse_after_transient,
                                  expected.rmse_after_transient)
    # the figures keep one sample per 5 ms whatever the log's period
    record = run_one(RunSpec(str(PAPER_5_2), "t2", 0, 0.5, ("tracking_error",),
                             transient=0.25, overrides="logging: {period: 0.005}"))
    np.testing.assert_array_equal(record.logs["tracking_error"][0], times[::5])


@pytest.mark.parametrize("period", [0.0025, 0.0005, 0.0105])
def test_logging_period_must_be_a_whole_number_of_control_periods(period):
    with pytest.raises(ScenarioError, match="logging.period must be a whole number of control "
                                            r"periods \(0.001 s\), got"):
        scenario_from_text(f"logging: {{period: {period}}}\n")
    scenario_from_text("logging: {period: 0.003}\n")  # 3 periods


@pytest.mark.parametrize("plant_time_step", [0.0, 0.001])
def test_the_monitor_stops_at_a_non_finite_state_at_once_and_checks_the_bound_each_stride(
    plant_time_step,
):
    scenario = scenario_from_text(f"controller: smc\nplant_time_step: {plant_time_step}\n")
    built = build_diagram(scenario, logs=())
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    plant_context = built.plant.GetMyMutableContextFromRoot(root)
    built.plant.SetPositionsAndVelocities(plant_context, built.initial_state())
    found: list[tuple[float, str]] = []
    monitor = divergence_monitor(root, built.diagram, built.plant, built.tracking_error, 0.1,
                                 found)
    terminate = EventStatus.Severity.kReachedTermination

    def severities(calls: int) -> list:
        return [monitor(root).severity() for _ in range(calls)]

    assert terminate not in severities(2 * DIVERGENCE_CHECK_STRIDE) and not found
    # |e| = 0.2 rad > 0.1 on joint 2 after call 20: seen at call 30, the next of the stride
    root.SetTime(0.5)
    q, v = built.reference.state_at(0.5)
    q[1] -= 0.2
    built.plant.SetPositionsAndVelocities(plant_context, np.concatenate([q, v]))
    seen = severities(DIVERGENCE_CHECK_STRIDE)
    assert seen.index(terminate) == DIVERGENCE_CHECK_STRIDE - 1
    assert found == [(0.5, "|e| = 0.2 rad exceeds the divergence bound 0.1 rad")]
    # a NaN anywhere in the state: the very next call, off the stride
    built.plant.SetPositionsAndVelocities(plant_context, built.initial_state())
    if plant_time_step:
        plant_context.get_mutable_discrete_state(0).SetAtIndex(4, math.nan)
    else:
        plant_context.get_mutable_continuous_state_vector().SetAtIndex(4, math.nan)
    root.SetTime(0.75)
    assert monitor(root).severity() == terminate
    assert found[-1] == (0.75, "the state is not finite")


def test_a_bound_violation_stops_the_run_on_a_stride_step():
    text = ("controller: smc\nduration: 4.0\ncontroller_model: {mass_scale: 0.7}\n"
            "metrics: {transient: 1.0, divergence_bound: 0.05}\n"
            "reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0], "
            "offset: [0.0, 0.3, -0.3]}\n")
    result = simulate(scenario_from_text(text), logs=())
    assert result.diverged and "divergence bound" in result.message
    # the monitor's first call is at t = 0 (Initialize), then one per 1 ms step
    calls = round(result.diverged_at / 0.001) + 1
    assert calls % DIVERGENCE_CHECK_STRIDE == 0, result.diverged_at
    # the loggers publish at the end of a step: the last sample is the step that stopped it;
    # the bound was crossed after the previous check (observed: at 0.248 s, stopped at 0.249 s)
    times, error = result.logs["tracking_error"]
    assert times[-1] == pytest.approx(result.diverged_at, abs=1e-12)
    assert np.abs(error[:3, -1]).max() > 0.05
    assert np.abs(error[:3, :-DIVERGENCE_CHECK_STRIDE]).max() <= 0.05
