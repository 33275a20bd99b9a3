"""Disturbances wired into scenario diagrams, checked on the logged trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.schema import scenario_from_text
from sot2_drake.scenario.wiring import simulate


def run(text: str):
    return simulate(scenario_from_text(text))


def test_base_jitter_reaches_the_plant_in_range_with_the_expected_mean():
    result = run("duration: 2.0\nmetrics: {transient: 1.0}\n"
                 "disturbances: {base_jitter: {enabled: true, low: [0.0], high: [10.0]}}\n")
    _, jitter = result.logs["base_jitter"]
    assert jitter.shape[0] == 3
    assert np.all(jitter <= 0.0) and np.all(jitter >= -10.0)  # sign -1: opposes τ, as in (15)
    samples = jitter[:, 1:].ravel()
    standard_error = 10.0 / np.sqrt(12.0) / np.sqrt(samples.size)
    assert abs(samples.mean() + 5.0) < 4.0 * standard_error


def test_interference_is_added_to_the_command_at_the_plant():
    result = run("duration: 1.0\nmetrics: {transient: 0.5}\n"
                 "disturbances: {signal_interference: {enabled: true, low: [2.0], high: [3.0], "
                 "sign: 1.0}}\n")
    _, controller = result.logs["controller_torque"]
    _, actuation = result.logs["actuation"]
    difference = actuation - controller
    # Drake updates RandomSource before the controllers at the same instant, and the loggers
    # see both after; at every sample the plant gets τ + d_s exactly.
    _, interference = result.logs["signal_interference"]
    np.testing.assert_allclose(difference, interference, atol=1e-9)
    assert np.all(difference[:, 1:] >= 2.0) and np.all(difference[:, 1:] <= 3.0)


def test_outage_gives_zero_torque_then_the_controller_and_the_error_recovers():
    result = run("duration: 8.0\nmetrics: {transient: 6.0}\n"
                 "disturbances: {outage_until: 1.0}\n")
    times, actuation = result.logs["actuation"]
    _, controller = result.logs["controller_torque"]
    before, after = times < 1.0, times > 1.0
    assert np.all(actuation[:, before] == 0.0)
    np.testing.assert_array_equal(actuation[:, after], controller[:, after])
    _, error = result.logs["tracking_error"]
    e = np.abs(error[:3])
    # the arm falls during the outage (observed |e(0.95 s)| 2.70 / 2.08 / 1.80 rad) ...
    assert np.all(e[:, np.searchsorted(times, 0.95)] > 0.9)
    # ... and is recovered afterwards (observed max |e| for t > 7 s 1.3e-3 / 4.4e-3 / 6e-4)
    assert np.all(e[:, times > 7.0].max(axis=1) < [3e-3, 0.01, 1.5e-3])


def test_command_delay_shifts_the_command_by_whole_periods():
    delayed = run("duration: 0.5\nmetrics: {transient: 0.1}\n"
                  "disturbances: {command_delay_periods: 3}\n")
    times, actuation = delayed.logs["actuation"]
    _, controller = delayed.logs["controller_torque"]
    # A logger at t_k records what was held on [t_{k-1}, t_k) (Drake publishes before the
    # discrete updates of t_k); sample 0 is the initialization value. So the plant's interval
    # [t_{k-1}, t_k) carries the controller's interval [t_{k-4}, t_{k-3}): a shift of 3.
    np.testing.assert_array_equal(actuation[:, :4], 0.0)
    np.testing.assert_array_equal(actuation[:, 4:], controller[:, 1:-3])


def test_same_seed_same_noise_different_seed_different_noise():
    text = ("duration: 0.5\nmetrics: {transient: 0.1}\nseed: %d\n"
            "disturbances: {base_jitter: {enabled: true}, measurement_noise: "
            "{position_std: [1e-4]}}\n")
    a, b, c = run(text % 1), run(text % 1), run(text % 2)
    np.testing.assert_array_equal(a.logs["base_jitter"][1], b.logs["base_jitter"][1])
    np.testing.assert_array_equal(a.logs["state"][1], b.logs["state"][1])
    assert not np.array_equal(a.logs["base_jitter"][1], c.logs["base_jitter"][1])


@pytest.mark.parametrize(
    "text, message",
    [
        ("disturbances: {base_jitter: {enabled: true, low: [5.0], high: [1.0]}}",
         "disturbances.base_jitter"),
        ("disturbances: {command_delay_periods: -1}", "num_periods"),
        ("disturbances: {signal_interference: {enabled: true, sign: 0.5}}", "sign"),
    ],
)
def test_bad_disturbances_name_the_field(text, message):
    with pytest.raises(ScenarioError) as error:
        run(text + "\nduration: 0.1\nmetrics: {transient: 0.0}\n")
    assert message in str(error.value)
