"""The references: the minimum-jerk moves against their closed form, and the scenario's
``reference:`` (the sinusoid untagged, as before, or ``!MinimumJerkConfig``)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.plant_config import MinimumJerkConfig, ReferenceConfig
from sot2_drake.scenario.schema import load_scenario, scenario_from_text
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.reference import MinimumJerkReference, SinusoidReference
from sot2_drake.views.graphviz import stable_graphviz

ROOT = Path(__file__).resolve().parents[1]

WAYPOINTS = [[0.0], [1.0, 0.5, -0.8], [-0.3, 0.2, 0.4], [0.6]]
DURATIONS = [1.5, 0.8, 2.0]
DWELL = [0.4, 0.3, 0.0, 0.7]


@pytest.fixture(scope="module")
def reference():
    return MinimumJerkReference(3, WAYPOINTS, DURATIONS, DWELL)


def outputs(system, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q̇, q̈) from the system's output ports at time t."""
    context = system.CreateDefaultContext()
    context.SetTime(t)
    state = system.GetOutputPort("desired_state").Eval(context)
    n = state.size // 2
    return state[:n], state[n:], system.GetOutputPort("desired_acceleration").Eval(context)


def closed_form(q_a, q_b, T, tau):
    """The quintic and its derivatives: q_a + Δ(10τ³ − 15τ⁴ + 6τ⁵)."""
    delta = np.asarray(q_b, dtype=float) - np.asarray(q_a, dtype=float)
    return (
        q_a + delta * (10 * tau**3 - 15 * tau**4 + 6 * tau**5),
        delta / T * (30 * tau**2 - 60 * tau**3 + 30 * tau**4),
        delta / T**2 * (60 * tau - 180 * tau**2 + 120 * tau**3),
    )


def test_the_timeline_rests_first_then_moves_and_rests(reference):
    # dwell[0] at q_0, then move, rest, move, (no rest: dwell 0), move, rest forever.
    np.testing.assert_allclose(reference.moves, [(0.4, 1.9), (2.2, 3.0), (3.0, 5.0)])
    assert reference.final_time == pytest.approx(5.0)
    assert reference.trajectory.get_segment_times() == pytest.approx(
        [0.0, 0.4, 1.9, 2.2, 3.0, 5.0, 5.7]
    )


def test_q_qdot_qddot_are_continuous_across_every_boundary(reference):
    for boundary in reference.trajectory.get_segment_times():
        before = outputs(reference, boundary - 1e-9)
        after = outputs(reference, boundary + 1e-9)
        for left, right in zip(before, after, strict=True):
            # |q⃛| ≤ 60|Δ|/T³ ≈ 141 rad/s³ (Δ = 1.2, T = 0.8): a 2e-9 s gap moves q̈ by
            # < 3e-7 (observed 1.5e-7); q and q̇ agree to ~1e-9
            np.testing.assert_allclose(left, right, rtol=0, atol=5e-7)
        # every boundary is a waypoint: zero velocity and acceleration there
        np.testing.assert_allclose(before[1:], 0.0, atol=5e-7)


def test_rests_are_exact(reference):
    q = reference.waypoints
    rests = [(0.0, 0.4, 0), (1.9, 2.2, 1), (5.0, 5.7, 3), (5.7, 100.0, 3)]
    for start, end, k in rests:
        for t in np.linspace(start, end, 7)[1:-1]:
            position, velocity, acceleration = outputs(reference, t)
            np.testing.assert_array_equal(position, q[k])
            np.testing.assert_array_equal(velocity, 0.0)
            np.testing.assert_array_equal(acceleration, 0.0)
    # q_d(0) is q_0 exactly, also through state_at (how the arm starts on the reference)
    q0, v0 = reference.state_at(0.0)
    np.testing.assert_array_equal(q0, np.zeros(3))
    np.testing.assert_array_equal(v0, np.zeros(3))


def test_each_move_is_the_quintic(reference):
    q = reference.waypoints
    for k, (start, end) in enumerate(reference.moves, start=1):
        T = end - start
        for tau in (0.1, 0.25, 0.5, 0.8):
            expected = closed_form(q[k - 1], q[k], T, tau)
            got = outputs(reference, start + tau * T)
            for value, want in zip(got, expected, strict=True):
                np.testing.assert_allclose(value, want, rtol=1e-12, atol=1e-12)
        # the peak speed of a minimum-jerk move is 15Δ/(8T), at mid-move
        _, peak, _ = outputs(reference, start + 0.5 * T)
        np.testing.assert_allclose(peak, 15 * (q[k] - q[k - 1]) / (8 * T), rtol=1e-12)


def test_the_derivatives_are_consistent(reference):
    h = 1e-5
    for t in np.linspace(0.05, 5.5, 40):
        q_minus, v_minus, _ = outputs(reference, t - h)
        q_plus, v_plus, _ = outputs(reference, t + h)
        _, v, a = outputs(reference, t)
        # central differences (no t within h of a boundary): error h²/6 · (|q⃛| ≤ 141,
        # |q⁗| ≤ 360|Δ|/T⁴ ≈ 1055) < 3e-9 and < 2e-8
        np.testing.assert_allclose((q_plus - q_minus) / (2 * h), v, atol=1e-8)
        np.testing.assert_allclose((v_plus - v_minus) / (2 * h), a, atol=1e-7)


def test_state_at_matches_the_ports_and_takes_a_column_of_times(reference):
    times = np.array([0.2, 1.0, 2.5, 4.1, 9.0])
    q, v = reference.state_at(times[:, None])
    assert q.shape == v.shape == (5, 3)
    for row, t in enumerate(times):
        position, velocity, _ = outputs(reference, t)
        np.testing.assert_array_equal(q[row], position)
        np.testing.assert_allclose(v[row], velocity, rtol=0, atol=1e-15)


def test_one_value_broadcasts_and_a_zero_last_dwell_still_ends_on_a_rest():
    system = MinimumJerkReference(2, [0.0, 1.0], [2.0], 0.0)
    np.testing.assert_array_equal(system.waypoints, [[0.0, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(system.dwell, [0.0, 0.0])
    position, velocity, acceleration = outputs(system, 50.0)
    np.testing.assert_array_equal(position, [1.0, 1.0])
    np.testing.assert_array_equal(velocity, 0.0)
    np.testing.assert_array_equal(acceleration, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"waypoints": [[0.0]], "durations": []}, "waypoints has 1 entries"),
        ({"waypoints": [[0.0], [1.0, 2.0]], "durations": [1.0]}, r"waypoints\[1\] has 2 entries"),
        ({"waypoints": [0.0, 1.0, 2.0], "durations": [1.0]}, "durations has 1 entries; expected 2"),
        ({"waypoints": [0.0, 1.0], "durations": [-1.0]}, r"durations\[0\] must be finite and > 0"),
        ({"waypoints": [0.0, 1.0], "durations": [1.0], "dwell": [0.0, -0.1]},
         r"dwell\[1\] must be finite and >= 0"),
        ({"waypoints": [0.0, 1.0], "durations": [1.0], "dwell": [1.0, 1.0, 1.0]},
         "dwell has 3 entries; expected 1 or 2"),
    ],
)
def test_the_system_rejects_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MinimumJerkReference(3, **kwargs)


# --------------------------------------------------------------------------------------------
# Scenarios

MIN_JERK = (
    "controller: smc\nduration: 7.0\n"
    "reference: !MinimumJerkConfig\n"
    "  waypoints: [[0.0], [1.0, 0.5, -0.8], [-0.3, 0.2, 0.4], [0.6]]\n"
    "  durations: [1.5, 0.8, 2.0]\n"
    "  dwell: [0.4, 0.3, 0.0, 0.7]\n"
)


def test_a_min_jerk_scenario_starts_on_it_and_the_smc_tracks_it():
    scenario = scenario_from_text(MIN_JERK, source="min_jerk.yaml")
    assert isinstance(scenario.reference, MinimumJerkConfig)
    built = build_diagram(scenario)
    assert isinstance(built.reference, MinimumJerkReference)
    np.testing.assert_array_equal(built.initial_state(), np.zeros(6))  # [q_0, 0]
    result = simulate(scenario, built)
    times, desired = result.logs["desired_state"]
    np.testing.assert_array_equal(desired[:3, times >= 5.7], 0.6)  # the final rest, run longer
    # observed (drake 1.51.1, exact model): 2.2e-4, 1.5e-4, 4.2e-4 rad after 2 s, max|e| 1.5e-3
    assert np.all(result.metrics.rmse_after_transient < 1e-3)
    assert np.all(result.metrics.max_abs_error < 3e-3)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("{waypoints: [[0.0]], durations: []}", "reference: waypoints has 1 entries"),
        ("{waypoints: [[0.0], [1.0, 2.0]], durations: [1.0]}",
         r"reference: waypoints\[1\] has 2 entries; expected 1 or 3"),
        ("{waypoints: [[0.0], [1.0, 2.0], [1, 2, 3]], durations: [1.0, 1.0]}",
         r"reference: waypoints\[2\] has 3 entries but waypoints\[1\] has 2"),
        ("{waypoints: [[0.0], [1.0]], durations: [0.0]}", r"reference: durations\[0\] must be"),
        ("{waypoints: [[0.0], [1.0]], durations: [1.0, 2.0]}",
         "reference: durations has 2 entries; expected 1"),
        ("{waypoints: [[0.0], [1.0]], durations: [1.0], dwell: [-1.0]}",
         r"reference: dwell\[0\] must be finite and >= 0"),
        ("{waypoint: [[0.0], [1.0]]}", "reference.waypoint: unknown key"),
    ],
)
def test_bad_min_jerk_scenarios_name_the_field(body, message):
    with pytest.raises(ScenarioError, match=message) as raised:
        build_diagram(scenario_from_text(f"reference: !MinimumJerkConfig {body}\n", "bad.yaml"))
    assert str(raised.value).startswith("bad.yaml: ")


def test_an_unknown_reference_tag_lists_both():
    with pytest.raises(ScenarioError, match="!ReferenceConfig, !MinimumJerkConfig"):
        scenario_from_text("reference: !Spline {}\n")


def test_the_run_may_outlast_the_moves():
    scenario = scenario_from_text(
        "duration: 3.0\nreference: !MinimumJerkConfig {waypoints: [[0], [0.2]], durations: [1]}\n"
    )
    assert scenario.duration > 1.5


@pytest.mark.parametrize(
    "path", sorted(p.relative_to(ROOT) for p in (ROOT / "diagrams").rglob("*.yaml")
                   if p.parent.name != "family"), ids=str  # a family file generates scenarios
)
def test_the_sinusoid_yamls_load_unchanged(path):
    scenario = load_scenario(ROOT / path)
    tagged = "!MinimumJerkConfig" in (ROOT / path).read_text()
    assert type(scenario.reference) is (MinimumJerkConfig if tagged else ReferenceConfig)


def test_untagged_and_tagged_sinusoids_build_the_same_reference():
    body = "{amplitude: [0.5], angular_frequency: [2.0], phase: [0.1], offset: [0.2]}"
    untagged = build_diagram(scenario_from_text(f"reference: {body}\n"))
    tagged = build_diagram(scenario_from_text(f"reference: !ReferenceConfig {body}\n"))
    for built in (untagged, tagged):
        assert isinstance(built.reference, SinusoidReference)
        np.testing.assert_array_equal(built.reference.amplitude, 0.5)
        np.testing.assert_array_equal(built.reference.offset, 0.2)
    assert stable_graphviz(untagged.diagram) == stable_graphviz(tagged.diagram)

    def inner(reference):  # stable_graphviz leaves the ids in "clusters<id>in/out" alone
        return re.sub(r"clusters\d+", "clusters", stable_graphviz(reference))

    assert inner(untagged.reference) == inner(tagged.reference)
