"""The paper's figures 8–11 drawn from the data they name (issue 15, reporting paths): the
curves on each figure's axes, read back from the matplotlib figure, against the logs of the
runs they are labelled with and against an independent simulation of the same scenario.
(fig7 is checked in tests/test_reporting.py.)"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sot2_drake.experiments.paper import LABELS, SECTION_TITLES, experiment_grid, write_figures
from sot2_drake.experiments.runner import FIGURE_SAMPLE_STRIDE, run_grid
from sot2_drake.scenario.schema import load_scenario, with_overrides
from sot2_drake.scenario.wiring import simulate

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
CONTROLLERS = ["smc", "t1", "t2", "t2_default"]
DURATION = 2.5  # s: past the 1 s outage of 5.3
TRANSIENT = 1.5  # s: the scenarios' own (2 s, 3 s) do not fit in 2.5 s runs
OUTAGE = 1.0  # s: diagrams/paper_5_3_outage.yaml, outage_until


@pytest.fixture(scope="module")
def figures(tmp_path_factory, dask_scheduler):
    """The records of 5.2 and 5.3 (seed 0, every figure's controller) and the figures
    write_figures draws from them, kept open as matplotlib Figures by name."""
    import matplotlib.pyplot as plt

    from sot2_drake.views import plots

    specs = [dataclasses.replace(s, transient=TRANSIENT)
             for s in experiment_grid(DIAGRAMS, CONTROLLERS, 1, DURATION)
             if "5_1" not in s.scenario_path]
    records = run_grid(specs, scheduler=dask_scheduler)
    drawn: dict[str, plt.Figure] = {}

    def keep(figure, path):
        figure.tight_layout()
        drawn[Path(path).name] = figure
        return path

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(plots, "_save", keep)
        written = write_figures(records, CONTROLLERS, tmp_path_factory.mktemp("figures"))
    assert sorted(p.name for p in written) == ["fig10.png", "fig11.png", "fig8.png", "fig9.png"]
    by_run = {(r.scenario, r.controller): r for r in records}
    yield drawn, by_run
    for figure in drawn.values():
        plt.close(figure)


def direct_logs(scenario: str, controller: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The same run simulated here (not through the runner), its logs thinned as the figures'."""
    loaded = load_scenario(DIAGRAMS / f"{scenario}.yaml")
    result = simulate(with_overrides(loaded, controller=controller, seed=0, duration=DURATION,
                                     transient=TRANSIENT))
    return {name: (times[::FIGURE_SAMPLE_STRIDE], data[:, ::FIGURE_SAMPLE_STRIDE])
            for name, (times, data) in result.logs.items()}


def curves(axis) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {line.get_label(): (np.asarray(line.get_xdata()), np.asarray(line.get_ydata()))
            for line in axis.get_lines()}


def error_curves_equal_the_logs(figure, by_run, scenario):
    axes = figure.axes
    assert len(axes) == 3  # one panel per joint of the paper's arm
    for joint, axis in enumerate(axes):
        drawn = curves(axis)
        assert set(drawn) == {LABELS[c] for c in CONTROLLERS}
        for controller in CONTROLLERS:
            times, error = by_run[(scenario, controller)].logs["tracking_error"]
            np.testing.assert_array_equal(drawn[LABELS[controller]][0], times)
            np.testing.assert_array_equal(drawn[LABELS[controller]][1], error[joint])
    return {label: np.array([curves(axis)[label][1] for axis in axes]) for label in
            (LABELS[c] for c in CONTROLLERS)}


def test_fig8_draws_the_logged_5_2_errors_of_the_runs_it_names(figures):
    drawn, by_run = figures
    scenario = "paper_5_2_jitter_interference"
    figure = drawn["fig8.png"]
    assert "Figure 8" in figure.axes[0].get_title()
    assert SECTION_TITLES[scenario] in figure.axes[0].get_title()
    errors = error_curves_equal_the_logs(figure, by_run, scenario)
    times = curves(figure.axes[0])["T2-SOFNNEC"][0]
    # the whole run, at the figures' stride of the 1 ms log
    assert times[0] == 0.0 and times[-1] == pytest.approx(DURATION)
    np.testing.assert_allclose(np.diff(times), 1e-3 * FIGURE_SAMPLE_STRIDE, rtol=1e-9)
    # an independent simulation of (5.2, t2, seed 0): the same numbers
    reference_times, reference = direct_logs(scenario, "t2")["tracking_error"]
    np.testing.assert_array_equal(times, reference_times)
    np.testing.assert_array_equal(errors["T2-SOFNNEC"], reference[:3])  # e, not ė
    # the drawn curves are the errors the summary reports (thinned: within 2 %)
    for controller in CONTROLLERS:
        summary = by_run[(scenario, controller)].summary
        np.testing.assert_allclose(np.abs(errors[LABELS[controller]]).max(axis=1),
                                   summary["max_abs_error"], rtol=0.02)


def test_fig11_draws_the_5_3_errors_and_the_outage_window(figures):
    """During the outage the plant gets zero torque whichever controller runs, so every curve
    of fig11 is the same fall under gravity for t ≤ 1 s and the curves part after it; and
    5.3's curves are not 5.2's (fig8), which is controlled from t = 0."""
    drawn, by_run = figures
    scenario = "paper_5_3_outage"
    figure = drawn["fig11.png"]
    assert "Figure 11" in figure.axes[0].get_title()
    assert SECTION_TITLES[scenario] in figure.axes[0].get_title()
    errors = error_curves_equal_the_logs(figure, by_run, scenario)
    times = curves(figure.axes[0])["SMC"][0]
    assert times[0] == 0.0 and times[-1] == pytest.approx(DURATION)
    outage = times <= OUTAGE + 1e-9
    first = errors["SMC"]
    for label, error in errors.items():
        np.testing.assert_array_equal(error[:, outage], first[:, outage], err_msg=label)
    # after the outage the controllers differ from the first figure sample on (1.005 s)
    after = times[~outage]
    assert after[0] == pytest.approx(OUTAGE + 1e-3 * FIGURE_SAMPLE_STRIDE)
    assert np.all(errors["SMC"][:, ~outage][:, 0] != errors["T2-SOFNNEC"][:, ~outage][:, 0])
    # the arm falls during the outage: max |e| over t < 1 s is 3.21, 2.26, 1.95 rad (measured),
    # against under 0.1 rad for the controlled 5.2 run over the same window
    fall = np.abs(first[:, outage]).max(axis=1)
    np.testing.assert_array_less([1.5, 1.0, 1.0], fall)
    controlled = curves(drawn["fig8.png"].axes[0])["SMC"][1][outage]
    assert np.abs(controlled).max() < 0.1 and not np.array_equal(controlled, first[0, outage])
    # an independent simulation of (5.3, smc, seed 0)
    np.testing.assert_array_equal(first, direct_logs(scenario, "smc")["tracking_error"][1][:3])


def test_fig9_draws_the_logged_rule_counts(figures):
    """Two panels (5.2, 5.3), one step curve per self-organizing network: the logged
    num_rules summed over networks; its last value is the summary's final_rules."""
    drawn, by_run = figures
    figure = drawn["fig9.png"]
    assert any("Figure 9" in text.get_text() for text in figure.texts)  # the suptitle
    scenarios = ("paper_5_2_jitter_interference", "paper_5_3_outage")
    assert [axis.get_title() for axis in figure.axes] == [SECTION_TITLES[s] for s in scenarios]
    for axis, scenario in zip(figure.axes, scenarios, strict=True):
        lines = {line.get_label(): line for line in axis.get_lines()}
        assert set(lines) == {LABELS[c] for c in ("t1", "t2", "t2_default")}
        for controller in ("t1", "t2", "t2_default"):
            line = lines[LABELS[controller]]
            assert line.get_drawstyle() == "steps-post"
            record = by_run[(scenario, controller)]
            times, rules = record.logs["num_rules"]
            np.testing.assert_array_equal(line.get_xdata(), times)
            np.testing.assert_array_equal(line.get_ydata(), rules.sum(axis=0))
            assert line.get_ydata()[-1] == record.summary["final_rules"]
            assert max(line.get_ydata()) == record.summary["max_rules_seen"]
    # measured: 5.2 grows to 1 (t2) and 2 (t2_default) rules, 5.3 to 20 and 6 in 2.5 s; the
    # curves are not constant
    t2_5_3 = {line.get_label(): line for line in figure.axes[1].get_lines()}["T2-SOFNNEC"]
    assert len(set(t2_5_3.get_ydata())) > 5
    reference_times, reference = direct_logs("paper_5_3_outage", "t2")["num_rules"]
    np.testing.assert_array_equal(t2_5_3.get_xdata(), reference_times)
    np.testing.assert_array_equal(t2_5_3.get_ydata(), reference.sum(axis=0))


def test_fig10_draws_the_logged_index_and_the_scenarios_thresholds(figures):
    drawn, by_run = figures
    figure = drawn["fig10.png"]
    (axis,) = figure.axes
    assert "Figure 10" in axis.get_title()
    drawn_curves = curves(axis)
    times, index = by_run[("paper_5_2_jitter_interference", "t2")].logs["index"]
    assert index.shape[0] == 1  # one network: one k_d curve
    np.testing.assert_array_equal(drawn_curves["k_d"][0], times)
    np.testing.assert_array_equal(drawn_curves["k_d"][1], index[0])
    assert np.all((index >= 0) & (index <= 1)) and index.max() > 0.9  # 0.99999993 measured
    reference_times, reference = direct_logs("paper_5_2_jitter_interference", "t2")["index"]
    np.testing.assert_array_equal(drawn_curves["k_d"][1], reference[0])
    # the paper's thresholds (preset: paper, α1 = 0.25 grow, α2 = 0.75 prune), horizontal
    thresholds = {label.split(",")[0]: ys for label, (_, ys) in drawn_curves.items()
                  if label != "k_d"}
    assert set(thresholds) == {"α1 = 0.25", "α2 = 0.75"}
    np.testing.assert_array_equal(thresholds["α1 = 0.25"], [0.25, 0.25])
    np.testing.assert_array_equal(thresholds["α2 = 0.75"], [0.75, 0.75])
