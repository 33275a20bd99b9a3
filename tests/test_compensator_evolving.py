"""The compensator with the general defaults (preset: default): what it sees, what it learns
from, its adapter ≡ the core cycle, freezing during an outage, presets and the FOU."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sot2_drake.core.checks import ScenarioError
from sot2_drake.core.fuzzy.cycle import evolving_step
from sot2_drake.core.fuzzy.network import RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.fuzzy.period import lead_signal
from sot2_drake.scenario.family import FamilyConfig, family_members
from sot2_drake.scenario.fuzzy_config import OPTIONAL_IN_PRESETS, PRESETS, FuzzyConfig
from sot2_drake.scenario.schema import load_scenario, scenario_from_text, with_text
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.compensator import FuzzyCompensator

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
LAMBDA = np.array([5.0, 4.0, 3.0])


def default_compensator(structure: str = "whole_arm", **config) -> FuzzyCompensator:
    """The default preset's compensator without the residual fit (its s-driven adapter; the
    residual fit's adapter is tested in test_fuzzy_composite.py)."""
    config.setdefault("residual_learning", "none")
    fuzzy = FuzzyConfig(structure=structure, **config)
    params, _ = fuzzy.parameters(3, type2=True, effort_limits=np.full(3, 2000.0))
    v = fuzzy.resolved()
    return FuzzyCompensator(3, params, 0.001, structure, inputs=v["inputs"],
                            regressors=v["consequent_inputs"],
                            learning_signal=v["learning_signal"], surface_gain=LAMBDA,
                            learning_lead=v["learning_lead"])


def test_every_preset_is_the_self_evolving_cycle():
    params, _ = FuzzyConfig().parameters(3, True, np.full(3, 2000.0))
    assert isinstance(params, EvolvingParameters)
    assert params.growth == "novelty" and params.n_regressors == 1 + 2 * 3
    assert params.residual_learning == "local_global_rls" and params.weight_sharing == 0.4
    np.testing.assert_allclose(params._cache["limit"], 1000.0)  # 0.5 × the effort limits
    paper, _ = FuzzyConfig(preset="paper").parameters(3, True)
    assert isinstance(paper, EvolvingParameters) and paper.n_regressors == 1
    assert (paper.growth, paper.pruning, paper.new_rule_weight) == ("index", "index", "error")
    np.testing.assert_array_equal(paper._cache["limit"], 30.0)
    assert paper.leakage == 0.0 and paper.residual_learning == "none"
    for name, preset in PRESETS.items():  # typed and complete: every field written
        assert isinstance(preset, FuzzyConfig) and preset.preset == name
        unset = [f.name for f in dataclasses.fields(preset) if getattr(preset, f.name) is None]
        assert set(unset) <= set(OPTIONAL_IN_PRESETS), (name, unset)
        assert preset.weight_limit is None or preset.weight_limit_of_effort is None
        FuzzyConfig(preset=name).check()
    resolved = FuzzyConfig(preset="paper").resolved()  # a copy: the preset is not changed
    resolved["inputs"].append("s")
    assert PRESETS["paper"].inputs == ["e", "e_dot", "q", "q_dot"]


@pytest.mark.parametrize("structure", ["whole_arm", "per_joint"])
def test_inputs_regressors_and_the_teaching_signal(structure):
    system = default_compensator(structure, inputs=["q", "s"], initial_width=[0.5, 0.5])
    x = np.array([0.1, 0.2, 0.3, 1.0, 2.0, 3.0])
    x_d = np.array([0.15, 0.1, 0.3, 1.5, 2.0, 2.0])
    a_d = np.array([0.5, -1.0, 2.0])
    e, e_dot = x_d[:3] - x[:3], x_d[3:] - x[3:]
    s = LAMBDA * e + e_dot
    features, signal = system.network_input(x, x_d, a_d)
    xi = system.regressor_input(x, x_d, a_d)
    q_ddot_r, q_dot_r = a_d + LAMBDA * e_dot, x_d[3:] + LAMBDA * e
    if structure == "whole_arm":
        np.testing.assert_allclose(features, [np.concatenate([x[:3], s])])
        np.testing.assert_allclose(signal, [s])
        np.testing.assert_allclose(xi, [np.concatenate([q_ddot_r, q_dot_r])])
    else:
        np.testing.assert_allclose(features, np.stack([x[:3], s], axis=1))
        np.testing.assert_allclose(signal, s[:, None])
        np.testing.assert_allclose(xi, np.stack([q_ddot_r, q_dot_r], axis=1))


def test_ports_exist_only_when_needed():
    paper = FuzzyCompensator(3, FuzzyConfig(preset="paper").parameters(3, True)[0], 0.001)
    assert not paper.HasInputPort("desired_acceleration")
    assert not paper.HasInputPort("commanded_torque")
    default = default_compensator()
    assert default.HasInputPort("desired_acceleration")
    no_acceleration = default_compensator(consequent_inputs=["q_dot_r"])
    assert not no_acceleration.HasInputPort("desired_acceleration")


def test_the_adapter_is_the_core_cycle():
    system = default_compensator(max_rules=6)
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(1)
    params = system.params
    bank, activity = params.new_bank(), np.zeros((1, 6))
    for _ in range(40):
        x, x_d, a_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
        for name, value in (("estimated_state", x), ("desired_state", x_d),
                            ("desired_acceleration", a_d)):
            system.GetInputPort(name).FixValue(context, value)
        values = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(values)
        features, signal = system.network_input(x, x_d, a_d)
        expected = evolving_step(bank, activity, features, signal,
                                 system.regressor_input(x, x_d, a_d), params)
        bank, activity = expected.bank, expected.activity
        got = system.rule_bank(context)
        np.testing.assert_array_equal(got.active, bank.active)
        np.testing.assert_allclose(got.weights, bank.weights, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            system.GetOutputPort("compensation").Eval(context), expected.y[0], rtol=1e-12,
            atol=1e-12)
    assert bank.num_rules[0] > 1  # random inputs are novel: the bank grew
    assert isinstance(system.rule_bank(context), RuleBank)


def test_bad_inputs_name_the_field():
    with pytest.raises(ScenarioError, match=r"fuzzy: inputs: unknown input kind\(s\) \['torque'\]"):
        scenario_from_text("controller: t2\nfuzzy: {inputs: [q, torque]}\n")
    with pytest.raises(ScenarioError, match="initial_width has 2 entries"):
        build_diagram(scenario_from_text("controller: t2\nfuzzy: {initial_width: [1, 2]}\n"))
    with pytest.raises(ScenarioError, match="preset must be one of"):
        scenario_from_text("controller: t2\nfuzzy: {preset: fast}\n")
    with pytest.raises(ScenarioError, match="learning_signal must be one of"):
        scenario_from_text("fuzzy: {learning_signal: torque}\n")


def test_no_windup_during_the_outage():
    """5.3 with the defaults: adaptation is frozen while no torque reaches the arm, so the
    compensation stays near zero through the 1 s outage (observed max 4.0 N·m); without the
    freeze it integrates the falling arm's error (observed 248× that)."""
    base = with_text(load_scenario(DIAGRAMS / "paper_5_3_outage.yaml"),
                     "fuzzy: {preset: default}\nduration: 1.5\nmetrics: {transient: 1.2}")
    frozen = simulate(base)
    free = simulate(with_text(base, "fuzzy: {freeze_when_saturated: false}"))

    def during_outage(result):
        times, u = result.logs["compensation"]
        return np.abs(u[:, times < 1.0]).max()

    assert during_outage(frozen) < 10.0
    assert during_outage(free) > 100 * during_outage(frozen)


def test_t1_and_t2_differ_once_several_rules_fire():
    """With several rules active the footprint changes the firing intervals and the q-factor
    output, so T1 ≠ T2 (with one rule they are the same network)."""
    text = ("reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0]}\n"
            "controller_model: {mass_scale: 0.7}\nduration: 3.0\nmetrics: {transient: 1.0}\n")
    t1 = simulate(scenario_from_text(text + "controller: t1\n"))
    t2 = simulate(scenario_from_text(text + "controller: t2\n"))
    assert t2.logs["num_rules"][1].max() > 2
    difference = np.abs(t1.logs["compensation"][1] - t2.logs["compensation"][1]).max()
    scale = np.abs(t2.logs["compensation"][1]).max()
    # far above round-off (1e-12 of the scale): the footprint changes the output
    assert difference > 1e-3 * scale, (difference, scale)


def test_the_defaults_learn_the_model_error():
    """Masses −30 %: t2 with the defaults is far below SMC and below the one-rule integral
    smc_i (observed after 2 s of 6 s, joint 2: smc 0.50, smc_i 0.11, t2 0.004 rad)."""
    text = ("reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0], "
            "offset: [0.0, 0.3, -0.3]}\ncontroller_model: {mass_scale: 0.7}\n"
            "duration: 6.0\nmetrics: {transient: 2.0}\n")
    rmse = {c: simulate(scenario_from_text(text + f"controller: {c}\n")).metrics
            .rmse_after_transient for c in ("smc", "smc_i", "t2")}
    # observed ratios: t2/smc <= 0.004, t2/smc_i <= 0.028
    assert np.all(rmse["t2"] < 0.01 * rmse["smc"])
    assert np.all(rmse["t2"] < 0.07 * rmse["smc_i"])


def test_the_factory_builds_each_preset_and_names_what_it_lacks():
    """FuzzyConfig.make_compensator, the one factory of the wiring and the public face."""
    from sot2_drake.systems.arm import paper_arm_plant
    from sot2_drake.systems.smc import ArmModel

    paper = FuzzyConfig(preset="paper").make_compensator(3, 0.001)
    assert paper.inputs == ("e", "e_dot", "q", "q_dot") and not paper.HasInputPort(
        "commanded_torque")
    assert paper.params.base.footprint_vector.any()
    assert not FuzzyConfig(preset="paper").make_compensator(
        3, 0.001, type2=False).params.base.footprint_vector.any()
    with pytest.raises(ValueError, match="effort limits"):
        FuzzyConfig().make_compensator(3, 0.001, surface_gain=LAMBDA)
    with pytest.raises(ValueError, match="surface_gain"):
        FuzzyConfig(residual_learning="none").make_compensator(
            3, 0.001, effort_limits=np.full(3, 2000.0), feedback_gain=50.0)
    with pytest.raises(ValueError, match="residual_model"):
        FuzzyConfig().make_compensator(3, 0.001, effort_limits=np.full(3, 2000.0),
                                       surface_gain=LAMBDA, feedback_gain=50.0)
    arm_units = FuzzyConfig(learning_fraction=0.5, weight_rate="regressor_normalized")
    with pytest.raises(ValueError, match="feedback_gain"):  # learning_fraction's P_i
        arm_units.make_compensator(3, 0.001, effort_limits=np.full(3, 2000.0),
                                   surface_gain=LAMBDA, model=ArmModel(paper_arm_plant()))
    scaled = arm_units.make_compensator(
        3, 0.001, effort_limits=np.full(3, 2000.0), surface_gain=LAMBDA,
        feedback_gain=[50.0, 40.0, 30.0], model=ArmModel(paper_arm_plant()))
    np.testing.assert_allclose(scaled.input_map.signal_gain, 0.5 * np.array([50.0, 40.0, 30.0]))
    assert scaled.params.base.eta_weight == 1.0
    default = FuzzyConfig().make_compensator(
        3, 0.001, effort_limits=np.full(3, 2000.0), surface_gain=LAMBDA,
        feedback_gain=[50.0, 40.0, 30.0], model=ArmModel(paper_arm_plant()))
    np.testing.assert_allclose(default.input_map.signal_gain, 0.7 * np.array([50.0, 40.0, 30.0]))
    raw = FuzzyConfig(eta_weight=10.0, weight_rate="firing").make_compensator(
        3, 0.001, effort_limits=np.full(3, 2000.0), surface_gain=LAMBDA,
        model=ArmModel(paper_arm_plant()))  # the raw rate needs no P
    np.testing.assert_array_equal(raw.input_map.signal_gain, 1.0)
    assert raw.params.base.eta_weight == 10.0
    assert default.HasInputPort("commanded_torque") and "covariance" in default.learning_parts


@pytest.mark.parametrize(("options", "message"), [
    (dict(learning_fraction=0.5, weight_rate="firing"), "needs weight_rate: regressor_normalized"),
    (dict(preset="paper", learning_fraction=0.5), "needs weight_rate: regressor_normalized"),
    (dict(learning_fraction=1.5, weight_rate="regressor_normalized"), r"in \(0, 1\)"),
    (dict(learning_fraction=0.5, eta_weight=2.0, weight_rate="regressor_normalized"),
     "both set"),
])
def test_the_rate_in_the_arms_units_is_checked(options, message):
    with pytest.raises(ValueError, match=message):
        FuzzyConfig(**options).check()


@pytest.mark.parametrize(("options", "name"), [
    (dict(alpha_grow=0.3), "alpha_grow"),  # the default grows by novelty
    (dict(preset="paper", novelty_threshold=0.2), "novelty_threshold"),
    (dict(preset="paper", prune_threshold=0.01), "prune_threshold"),
    (dict(preset="paper", leakage_modification="e"), "leakage_modification"),
    (dict(residual_learning="none", forgetting=0.99), "forgetting"),
    (dict(residual_learning="local_rls", global_forgetting=0.99), "global_forgetting"),
    (dict(weight_limit=10.0, weight_limit_of_effort=0.2), "weight_limit_of_effort"),
    (dict(type_reducer="nie_tan", q=0.3), "q"),
])
def test_an_option_the_configuration_ignores_is_an_error_naming_it(options, name):
    with pytest.raises(ValueError, match=f"^{name} is set but this configuration ignores it"):
        FuzzyConfig(**options).check()
    applies = {"alpha_grow": dict(growth="index"), "novelty_threshold": dict(growth="novelty"),
               "prune_threshold": dict(pruning="activity"), "leakage_modification":
               dict(leakage=1e-3), "forgetting": dict(residual_learning="local_rls"),
               "global_forgetting": dict(residual_learning="global_local_rls"),
               "weight_limit_of_effort": dict(weight_limit=None), "q": dict(
                   type_reducer="q_factor")}[name]
    FuzzyConfig(**{**options, **applies}).check()  # where it applies, it is accepted


LIGHT_CHAIN = """
arm: !SerialChainConfig
  num_links: 4
  mass: [4.0, 3.0, 1.5, 0.3]
  length: [0.35, 0.4, 0.3, 0.1]
  centroid: [0.15, 0.2, 0.15, 0.05]
  rotor_inertia: [0.0]
  axes: [z, y, z, -y]
  coulomb_friction: [0.0]
  effort_limit: [300, 300, 150, 40]
reference: {amplitude: [0.5], angular_frequency: [1.0, 1.3, 1.6, 1.9], phase: [0.0],
            offset: [0.0]}
smc: {surface_gain: [5.0], feedback_bandwidth: 10.0}
fuzzy: {learning_fraction: 0.5, weight_rate: regressor_normalized}
duration: 3.0
metrics: {transient: 1.0}
"""


@pytest.mark.parametrize(("extra", "bound"), [
    ("control_period: 0.001\n", 1.0),  # exact model: do no harm
    ("control_period: 0.005\ncontroller_model: {mass_scale: 0.7}\n", 0.1),
])
def test_the_rate_in_the_arms_units_helps_a_light_arm_at_any_period(extra, bound):
    """learning_fraction on a 4-joint chain of 4 → 0.3 kg without rotor inertia (where the raw
    η_ω = 10 of the paper arm's scale is far past the bound η|ψ|² < P of docs/fuzzy.md): with an
    exact model at 1 ms t2 is no worse than smc on any joint, with the masses 30 % low at 5 ms it
    stays stable and removes at least 90 % of smc's error on every joint."""
    rmse = {c: simulate(scenario_from_text(LIGHT_CHAIN + extra + f"controller: {c}\n"))
            for c in ("smc", "t2")}
    assert all(r.status == "ok" for r in rmse.values())
    smc, t2 = (rmse[c].metrics.rmse_after_transient for c in ("smc", "t2"))
    assert np.all(t2 <= bound * smc), (t2 / smc)


def test_the_lead_teaches_sigma_plus_kappa_times_its_change():
    """fuzzy.learning_lead κ: the weights learn from σ_k + κ (σ_k − σ_{k−1}) (none in the first
    period), compiled and in NumPy alike, and the adapter is the core cycle fed that signal."""
    previous = np.zeros(4)
    first = lead_signal(np.array([[1.0, 2.0, 3.0]]), 5.0, previous)
    np.testing.assert_array_equal(first, [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(previous, [1.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(lead_signal(np.array([[2.0, 2.0, 1.0]]), 5.0, previous),
                                  [[7.0, 2.0, -9.0]])
    systems = [default_compensator(max_rules=6, kernel=kernel, learning_lead=5.0)
               for kernel in ("auto", "numpy")]
    contexts = [system.CreateDefaultContext() for system in systems]
    params = systems[0].params
    bank, activity, last = params.new_bank(), np.zeros((1, 6)), None
    rng = np.random.default_rng(2)
    for _ in range(40):
        x, x_d, a_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
        for system, context in zip(systems, contexts, strict=True):
            for name, value in (("estimated_state", x), ("desired_state", x_d),
                                ("desired_acceleration", a_d)):
                system.GetInputPort(name).FixValue(context, value)
            context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
        features, signal = systems[0].network_input(x, x_d, a_d)
        led = signal if last is None else signal + 5.0 * (signal - last)
        last = signal
        expected = evolving_step(bank, activity, features, led,
                                 systems[0].regressor_input(x, x_d, a_d), params)
        bank, activity = expected.bank, expected.activity
        for system, context in zip(systems, contexts, strict=True):
            np.testing.assert_allclose(system.rule_bank(context).weights, bank.weights,
                                       rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(system.GetOutputPort("compensation").Eval(context),
                                       expected.y[0], rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="learning_lead must be a finite number >= 0"):
        FuzzyConfig(learning_lead=-1.0).check()


def test_the_lead_keeps_the_weights_from_harming_an_exact_model():
    """The family's worst exact-model member (seed 2, arm 5: 6 joints, 5 ms, minimum-jerk
    moves): the weights' loop rings at μ = 0.7 (docs/fuzzy.md, "The loop's damping") and t2 ends
    above smc on joints 5 and 6 (observed 1.74×, 1.82×); with the lead κ = 5 it is below smc on
    every joint (observed 0.08-0.55×)."""
    member = next(m for m in family_members(FamilyConfig(arms=8, seed=2))
                  if m.name == "f2_arm05_6dof_5ms_mj_exact")
    runs = {text: simulate(with_text(member, text)) for text in (
        "controller: smc", "controller: t2", "{controller: t2, fuzzy: {learning_lead: 5.0}}")}
    smc, t2, led = (run.metrics.rmse_after_transient for run in runs.values())
    assert np.any(t2 > smc)  # the harm the lead removes
    assert np.all(led < smc), led / smc
