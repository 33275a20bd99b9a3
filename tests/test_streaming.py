"""Flat memory and a first run that says what it does.

``logging.mode``: a long run keeps its metrics as running sums (``MetricsSink``) and decimated
logs, and gives the metrics the full logs give (to summation round-off); compilation is said
on stderr and never counted in a run's wall time; ``sot2-drake warm-up`` lists the kernels.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from numba.core import event
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from sot2_drake.cli import main
from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.runner import FIGURE_SAMPLE_STRIDE, RunSpec, run_one
from sot2_drake.scenario import wiring
from sot2_drake.scenario.loggers import decimated_period
from sot2_drake.scenario.schema import load_scenario, scenario_from_text, with_overrides, with_text
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.kernels import WARM_UP_MODULES, CompileWatch, kernel_label
from sot2_drake.systems.metrics_sink import MetricsSink

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
PAYLOAD = DIAGRAMS / "suite" / "payload_5kg.yaml"
EPS = np.finfo(float).eps
HARD = ("arm: !PaperArmConfig {effort_limits: [60.0, 60.0, 25.0]}\n"
        "plant_uncertainty: {payload: {mass: 5.0, t_on: 0.6}}\n")
"""The payload scenario with its pick-up inside a short run (a cut of the run, a parameter
change) and effort limits the controller reaches (the saturated fraction is not zero)."""


def short(path: Path, controller: str, duration: float, text: str = ""):
    scenario = with_overrides(load_scenario(path), controller=controller, duration=duration,
                              transient=duration / 2)
    return with_text(scenario, text) if text else scenario


def test_the_streamed_metrics_are_the_full_logs_metrics_to_summation_round_off():
    scenario = short(PAYLOAD, "t2", 1.5, HARD)
    full = simulate(with_text(scenario, "logging: {mode: full}"))
    streamed = simulate(with_text(scenario, "logging: {mode: metrics, max_samples: 200}"))
    assert not full.streamed and full.log_period == 0.001
    assert streamed.streamed and streamed.log_period == 0.008  # 2^3 periods: 188 samples
    times, error = full.logs["tracking_error"]
    samples = times.size
    assert samples == 1501 and times[-1] == 1.5  # the sample at the end is the run's too
    # Σe² summed in sequence against NumPy's pairwise sum: each within (N - 1)·u of the exact
    # sum (u = eps/2), then one division and a square root: |Δ rmse| <= N·eps·rmse
    for key, count in (("rmse", samples), ("rmse_after_transient", int(np.sum(times >= 0.75)))):
        want, got = getattr(full.metrics, key), getattr(streamed.metrics, key)
        assert np.all(np.abs(got - want) <= count * EPS * want), key
    np.testing.assert_array_equal(streamed.metrics.max_abs_error, full.metrics.max_abs_error)
    assert np.any(full.saturated_fraction > 0.0)
    np.testing.assert_array_equal(streamed.saturated_fraction, full.saturated_fraction)
    assert streamed.rule_counts() == full.rule_counts() and full.rule_counts()["final_rules"]
    # the loggers only read: the decimated logs are every 8th sample of the full ones, exactly
    assert set(streamed.logs) == set(full.logs)
    for name, (times_k, data_k) in streamed.logs.items():
        np.testing.assert_array_equal(times_k, full.logs[name][0][::8], err_msg=name)
        np.testing.assert_array_equal(data_k, full.logs[name][1][:, ::8], err_msg=name)
    # the grids' records in metrics mode: the same summary, the figures' samples as sparse
    record = run_one(RunSpec(str(PAYLOAD), "t2", 0, 1.5, ("tracking_error",), transient=0.75,
                             overrides="logging: {mode: metrics, max_samples: 200}",
                             layers=(("hard", HARD),)))
    assert record.summary["rmse"] == streamed.summary()["rmse"]
    assert record.summary["final_rules"] == full.summary()["final_rules"]
    np.testing.assert_array_equal(record.logs["tracking_error"][0], times[::8])
    assert FIGURE_SAMPLE_STRIDE < 8  # (a log sparser than the figures' stride is kept whole)


@pytest.mark.parametrize("bad", [False, True])
def test_the_sink_counts_every_sample_time_and_its_windows(bad):
    builder = DiagramBuilder()
    error = [0.5, math.nan if bad else -2.0, 0.0, 0.0]
    sink = builder.AddSystem(MetricsSink(2, 0.1, 0.45, effort_limits=np.array([5.0, 10.0]),
                                         num_networks=2))
    for name, value in (("tracking_error", error), ("actuation", [-5.0, 7.0]),
                        ("num_rules", [2.0, 3.0])):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), sink.GetInputPort(name))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(1.0)
    totals = sink.totals(simulator.get_context())  # 0, 0.1, …, 1.0: the last one added here
    assert (totals.count, totals.count_after, totals.last_time) == (11, 6, 1.0)
    np.testing.assert_array_equal(totals.at_limit, [11.0, 0.0])
    assert (totals.final_rules, totals.max_rules_seen) == (5, 5)
    assert totals.sum_squares[0] == pytest.approx(11 * 0.25, rel=11 * EPS)
    assert totals.non_finite == (11 if bad else 0)
    if bad:
        assert totals.max_abs_error[0] == 0.5 and math.isnan(totals.max_abs_error[1])
    else:
        np.testing.assert_array_equal(totals.max_abs_error, [0.5, 2.0])
        np.testing.assert_allclose(totals.rmse(), [0.5, 2.0], rtol=11 * EPS)
    again = sink.totals(simulator.get_context())  # reading them changes nothing
    assert again.count == 11
    np.testing.assert_array_equal(again.sum_squares, totals.sum_squares)


def test_mode_auto_streams_past_its_threshold_and_the_keys_are_checked():
    scenario = short(DIAGRAMS / "smc_sine.yaml", "smc", 60.0)
    assert scenario.logging.mode == "auto" and scenario.logging.auto_threshold == 60.0
    at = build_diagram(scenario)
    assert at.metrics_sink is None and at.log_period == 0.001
    past = build_diagram(with_overrides(scenario, duration=60.5))
    assert past.metrics_sink is not None and past.log_period == 0.004  # 15126 samples
    assert build_diagram(with_text(with_overrides(scenario, duration=60.5),
                                   "logging: {mode: full}")).metrics_sink is None
    assert build_diagram(with_text(short(DIAGRAMS / "smc_sine.yaml", "smc", 1.0),
                                   "logging: {mode: metrics}")).metrics_sink is not None
    for text, message in (("logging: {mode: stream}", "logging: mode must be one of"),
                          ("logging: {max_samples: 1}", "max_samples must be an integer >= 2"),
                          ("logging: {auto_threshold: -1.0}", "auto_threshold must be >= 0")):
        with pytest.raises(ScenarioError, match=message):
            scenario_from_text(text)
    scenario_from_text("logging: {auto_threshold: .inf}")  # auto: always full


@pytest.mark.parametrize(("period", "duration", "limit"),
                         [(0.001, 300.0, 20000), (0.001, 20.0, 20000), (0.003, 28800.0, 20000),
                          (0.001, 1.0, 101), (0.001, 0.1, 2)])
def test_the_decimated_period_is_the_least_power_of_two_that_keeps_the_log_short(
    period, duration, limit
):
    decimated = decimated_period(period, duration, limit)
    factor = round(decimated / period)
    assert factor & (factor - 1) == 0 and decimated == factor * period
    assert math.floor(duration / decimated + 1e-9) + 1 <= limit
    if factor > 1:
        assert math.floor(duration / (decimated / 2) + 1e-9) + 1 > limit


def test_run_in_metrics_mode_writes_decimated_logs_and_says_so(tmp_path, capsys):
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\nduration: 1.0\nmetrics: {transient: 0.5}\n"
                        "logging: {mode: metrics, max_samples: 101}\n")
    code = main(["run", str(scenario), "--out", str(tmp_path / "out"), "--json",
                 str(tmp_path / "r.json")])
    out = capsys.readouterr().out
    assert code == 0
    assert "the logs keep one sample every 0.016 s (logging.mode metrics" in out
    logs = np.load(tmp_path / "out" / "short_smc_seed0_logs.npz")
    times = logs["tracking_error/times"]
    assert times.size == 63 and np.allclose(np.diff(times), 0.016)
    summary = json.loads((tmp_path / "r.json").read_text())
    full = simulate(with_text(load_scenario(scenario), "logging: {mode: full}"))
    assert np.all(np.abs(np.array(summary["rmse"]) - full.metrics.rmse)
                  <= 1001 * EPS * full.metrics.rmse)


class _FakeDispatcher:
    py_func = SimpleNamespace(__module__="sot2_drake.core.fuzzy.cycle_kernel")


def _compile_for(seconds: float) -> None:
    """What numba sends while it compiles a kernel (its own event), for ``seconds``."""
    with event.trigger_event("numba:compile", data={"dispatcher": _FakeDispatcher()}):
        time.sleep(seconds)


def test_compiling_is_announced_once_per_module_and_timed():
    said = []
    with CompileWatch(announce=said.append) as watch:
        _compile_for(0.05)
        _compile_for(0.05)
    assert watch.compiled == watch.kernels == 2 and watch.seconds >= 0.1
    assert len(said) == 1 and said[0].startswith("compiling the fuzzy cycle (")
    assert watch.by_module["sot2_drake.core.fuzzy.cycle_kernel"][0] == 2
    _compile_for(0.0)  # after the block nothing listens
    assert watch.compiled == 2


def test_the_wall_time_and_real_time_factor_leave_compilation_out(monkeypatch, capsys):
    scenario = short(DIAGRAMS / "smc_sine.yaml", "smc", 0.3)
    # a kernel compiling before the first period (as the compensator's period did on its
    # first update) and one compiling inside the run: neither is the run's time
    monkeypatch.setattr(wiring, "_first_updates", lambda diagram, context: _compile_for(1.0))
    segments = wiring.run_segments

    def compiling_segments(switches, duration):
        _compile_for(1.0)
        yield from segments(switches, duration)

    monkeypatch.setattr(wiring, "run_segments", compiling_segments)
    start = time.perf_counter()
    result = simulate(scenario)
    elapsed = time.perf_counter() - start
    assert result.compile_time_s >= 2.0
    assert result.wall_time_s <= elapsed - 2.0 and result.wall_time_s < 1.0
    assert result.realtime_factor == scenario.duration / result.wall_time_s
    err = capsys.readouterr().err
    assert err.count("compiling the fuzzy cycle") == 1
    assert "compiled 2 kernels (and 0 of numba's helpers)" in err


def test_warm_up_lists_every_kernel_with_its_time(capsys):
    assert main(["warm-up"]) == 0
    out = capsys.readouterr().out
    for module in WARM_UP_MODULES:
        assert f"{kernel_label(module)} ({module}) … " in out
    lines = [line for line in out.splitlines() if line.startswith("  ")]
    assert len(lines) == len(WARM_UP_MODULES) + 2
    assert all(" in " in line and line.endswith(" s") for line in lines)
    assert out.splitlines()[-1].startswith("ready in ")
