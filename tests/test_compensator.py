"""The FuzzyCompensator LeafSystem and the t1/t2 controllers on logged closed-loop runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sot2_drake.core.checks import ScenarioError
from sot2_drake.core.fuzzy.cycle import evolving_step
from sot2_drake.core.fuzzy.inputs import network_shape
from sot2_drake.core.fuzzy.network import RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.scenario.fuzzy_config import FuzzyConfig
from sot2_drake.scenario.schema import load_scenario, scenario_from_text, with_overrides
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.compensator import FuzzyCompensator

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


def compensator(structure: str = "whole_arm", n: int = 3) -> FuzzyCompensator:
    config = FuzzyConfig(preset="paper", structure=structure, max_rules=5)
    params, _ = config.parameters(n, type2=True)
    return FuzzyCompensator(n, params, 0.001, structure)


@pytest.mark.parametrize("structure, shape", [("whole_arm", (1, 12, 3)), ("per_joint", (3, 4, 1))])
def test_network_shapes_and_inputs(structure, shape):
    assert network_shape(3, structure) == shape
    system = compensator(structure)
    x = np.array([0.1, 0.2, 0.3, 1.0, 2.0, 3.0])
    x_d = np.array([0.15, 0.1, 0.3, 1.5, 2.0, 2.0])
    features, error = system.network_input(x, x_d)
    e, e_dot = x_d[:3] - x[:3], x_d[3:] - x[3:]
    if structure == "whole_arm":
        np.testing.assert_allclose(features, [np.concatenate([e, e_dot, x[:3], x[3:]])])
        np.testing.assert_allclose(error, [e])
    else:
        np.testing.assert_allclose(features, np.stack([e, e_dot, x[:3], x[3:]], axis=1))
        np.testing.assert_allclose(error, e[:, None])


def test_mismatched_parameters_are_rejected():
    params, _ = FuzzyConfig(preset="paper").parameters(3, type2=True)
    with pytest.raises(ValueError, match="needs"):
        FuzzyCompensator(4, params, 0.001)


def test_the_update_is_the_core_step_and_the_state_round_trips():
    system = compensator()
    context = system.CreateDefaultContext()
    x = np.array([0.1, -0.2, 0.3, 0.5, 0.0, -0.4])
    x_d = np.array([0.12, -0.25, 0.31, 0.4, 0.1, -0.5])
    system.GetInputPort("estimated_state").FixValue(context, x)
    system.GetInputPort("desired_state").FixValue(context, x_d)
    bank = system.params.new_bank()
    activity = np.zeros((1, 5))
    for _ in range(3):
        values = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(values)
        features, error = system.network_input(x, x_d)
        expected = evolving_step(bank, activity, features, error, None, system.params)
        bank, activity = expected.bank, expected.activity
        np.testing.assert_array_equal(system.GetOutputPort("compensation").Eval(context),
                                      expected.y.ravel())
        np.testing.assert_array_equal(system.rule_bank(context).pack(), bank.pack())
    # pack/unpack through the accessor is lossless, and writing it back changes nothing
    stored = system.rule_bank(context)
    system.set_rule_bank(context, stored)
    np.testing.assert_array_equal(system.rule_bank(context).centers, stored.centers)
    unpacked = RuleBank.unpack(stored.pack(), 1, 5, 12, 3)
    for name in ("centers", "widths", "weights", "active", "q"):
        np.testing.assert_array_equal(getattr(unpacked, name), getattr(stored, name))
    assert unpacked.cycle == stored.cycle == 3


def test_non_finite_state_fails_loudly():
    system = compensator()
    context = system.CreateDefaultContext()
    system.GetInputPort("estimated_state").FixValue(context, [np.nan] + [0.0] * 5)
    system.GetInputPort("desired_state").FixValue(context, np.zeros(6))
    with pytest.raises(RuntimeError, match="non-finite estimated_state"):
        system.EvalUniquePeriodicDiscreteUpdate(context)


def test_t2_with_zero_footprint_is_t1_in_closed_loop():
    text = ("duration: 1.5\nmetrics: {transient: 0.5}\n"
            "disturbances: {base_jitter: {enabled: true}}\ncontroller: %s\n%s")
    t1 = simulate(scenario_from_text(text % ("t1", "")))
    t2 = simulate(scenario_from_text(text % ("t2", "fuzzy: {footprint_ratio: 0.0}")))
    for name in ("tracking_error", "compensation", "num_rules"):
        np.testing.assert_array_equal(t1.logs[name][1], t2.logs[name][1])


def test_same_seed_gives_identical_logs():
    text = ("duration: 1.0\nmetrics: {transient: 0.5}\ncontroller: t2\nseed: 4\n"
            "disturbances: {base_jitter: {enabled: true}}\n")
    first, second = simulate(scenario_from_text(text)), simulate(scenario_from_text(text))
    for name in first.logs:
        np.testing.assert_array_equal(first.logs[name][1], second.logs[name][1])


@pytest.fixture(scope="module")
def jitter_runs():
    """smc and t2 under U[0, 10] N·m joint-torque jitter, three seeds, 8 s each."""
    scenario = load_scenario(DIAGRAMS / "paper_5_1_base_jitter.yaml")
    runs = {}
    for controller in ("smc", "t2"):
        for seed in range(3):
            runs[controller, seed] = simulate(
                with_overrides(scenario, controller=controller, seed=seed, duration=8.0)
            )
    return runs


def test_t2_beats_smc_on_every_joint_under_jitter(jitter_runs):
    for seed in range(3):
        smc = jitter_runs["smc", seed].metrics.rmse_after_transient
        t2 = jitter_runs["t2", seed].metrics.rmse_after_transient
        print(f"seed {seed}: smc {smc}, t2 {t2}")
        assert np.all(t2 < 0.4 * smc), (smc, t2)  # observed ratio <= 0.19 (joint 2)


def test_compensation_is_added_to_the_smc_torque(jitter_runs):
    logs = jitter_runs["t2", 0].logs
    np.testing.assert_allclose(
        logs["controller_torque"][1], logs["smc_torque"][1] + logs["compensation"][1], atol=1e-9
    )
    # It learns the disturbance's mean: the jitter pushes −5 N·m on average (sign −1), so the
    # compensation settles near +5 N·m on every joint.
    times, compensation = logs["compensation"]
    late = compensation[:, times > 4.0].mean(axis=1)
    np.testing.assert_allclose(late, 5.0, atol=1.5)


def test_rules_grow_when_the_error_is_large_and_stay_bounded():
    """During the 5.3 outage the error is large: the net grows, within max_rules, then prunes."""
    scenario = with_overrides(load_scenario(DIAGRAMS / "paper_5_3_outage.yaml"),
                              controller="t2", duration=12.0)
    result = simulate(scenario)
    times, rules = result.logs["num_rules"]
    count = rules.sum(axis=0)
    assert count[0] == 0 and np.all(count[1:] >= 1)
    assert np.all(count <= scenario.fuzzy.resolved()["max_rules"])
    assert np.all(np.abs(np.diff(count)) <= 1)  # at most one structural change per cycle
    assert count[times < 1.5].max() > 3  # grows during and right after the outage
    assert count[-1] < count.max()  # and prunes back once the arm tracks again
    summary = result.summary()
    assert summary["final_rules"] == count[-1] and summary["max_rules_seen"] == count.max()


@pytest.mark.parametrize(
    "fuzzy, message",
    [
        ("{footprint_ratio: 1.0}", "footprint_ratio must be in [0, 1)"),
        ("{preset: paper, alpha_grow: 0.8, alpha_prune: 0.5}",
         "alpha_grow (α1) must be < alpha_prune (α2)"),
        ("{eta_weight: -0.1}", "eta_weight"),
        ("{max_rules: 0}", "max_rules"),
        ("{q: 1.5}", "q must be in [0, 1]"),
        ("{initial_width: [0.1, 0.2]}", "initial_width has 2 entries"),
        ("{structure: by_link}", "structure must be one of"),
        ("{type_reducer: mean}", "type_reducer"),
        ("{weight_limit: -1.0}", "weight_limit"),
    ],
)
def test_bad_fuzzy_configuration_names_the_field(fuzzy, message):
    with pytest.raises(ScenarioError) as error:
        build_diagram(scenario_from_text(f"controller: t2\nfuzzy: {fuzzy}\n"))
    assert "fuzzy" in str(error.value) and message in str(error.value), str(error.value)


def test_per_joint_structure_runs_and_compensates():
    text = ("duration: 6.0\nmetrics: {transient: 2.0}\ncontroller: %s\n"
            "fuzzy: {structure: per_joint}\ndisturbances: {base_jitter: {enabled: true}}\n")
    smc = simulate(scenario_from_text(text % "smc"))
    t2 = simulate(scenario_from_text(text % "t2"))
    assert t2.logs["num_rules"][1].shape[0] == 3
    assert np.all(t2.metrics.rmse_after_transient < smc.metrics.rmse_after_transient)


def test_fuzzy_parameters_from_the_config():
    params, structure = FuzzyConfig(preset="paper").parameters(3, type2=True)
    assert isinstance(params, EvolvingParameters) and structure == "whole_arm"
    base = params.base
    np.testing.assert_allclose(base.initial_width_vector,
                               np.repeat([0.05, 0.5, 1.0, 1.0], 3))
    np.testing.assert_allclose(base.footprint_vector, 0.2 * base.initial_width_vector)
    type1, _ = FuzzyConfig(preset="paper").parameters(3, type2=False)
    assert np.all(type1.base.footprint_vector == 0.0)


