"""The self-evolving cycle (sot2_drake.core.fuzzy.cycle): the paper's cycle as a special
case, novelty growth, activity pruning, TSK consequents, bounded learning."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from paper_cycle_oracle import paper_step

from sot2_drake.core.fuzzy.cycle import evolving_step
from sot2_drake.core.fuzzy.inference import network_output
from sot2_drake.core.fuzzy.network import FuzzyParameters, RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters

PAPER_OPTIONS = list(itertools.product(
    ("q_factor", "nie_tan", "karnik_mendel"), ("preset", "newest"),
    ("error", "output_plus_error"), ("skip", "replace_least_active"),
))


def base_params(rng: np.random.Generator, reducer: str, width: str, weight: str,
                capacity: str, **over) -> FuzzyParameters:
    d = int(rng.integers(1, 7))
    theta = rng.uniform(0.5, 2.0, size=d)
    kw = dict(
        n_inputs=d, n_outputs=int(rng.integers(1, 4)), initial_width=theta,
        footprint=theta * rng.uniform(0.0, 0.4, size=d), batch=int(rng.integers(1, 3)),
        max_rules=int(rng.integers(1, 6)), type_reducer=reducer, new_rule_width=width,
        new_rule_weight=weight, at_capacity=capacity, q=float(rng.uniform()),
        alpha_grow=float(rng.uniform(0.1, 0.4)), alpha_prune=float(rng.uniform(0.6, 0.9)),
        eta_center=float(10 ** rng.uniform(-4, -1.5)), eta_width=float(10 ** rng.uniform(-4, -1.5)),
        eta_weight=float(10 ** rng.uniform(-3, -0.5)), experience_scale=0.3,
        weight_limit=float(rng.choice([np.inf, rng.uniform(0.5, 2.0)])), kernel="numpy",
    )
    kw.update(over)
    return FuzzyParameters(**kw)


@pytest.mark.parametrize("options", PAPER_OPTIONS)
def test_with_the_paper_options_it_is_the_paper_cycle(options):
    """Index growth and pruning, constant consequents, no leakage: step for step the paper's
    cycle (the NumPy transcription of (31)-(38) in paper_cycle_oracle.py), over 60 cycles of
    random inputs from an empty bank."""
    rng = np.random.default_rng(abs(hash(options)) % 2**32)
    for _ in range(4):
        base = base_params(rng, *options)
        evolving = EvolvingParameters(base=base, new_rule_weight=base.new_rule_weight,
                                      weight_limit=base.weight_limit)
        bank_a = bank_b = base.new_bank()
        activity = np.zeros((base.batch, base.max_rules))
        from roundoff import cycle_bounds, within  # both NumPy: the formulas' order differs

        for cycle in range(60):
            x = rng.normal(scale=1.5, size=(base.batch, base.n_inputs))
            e = rng.normal(scale=0.3, size=(base.batch, base.n_outputs))
            paper = paper_step(bank_a, x, e, base)
            mine = evolving_step(bank_b, activity, x, e, np.zeros((base.batch, 0)), evolving)
            np.testing.assert_array_equal(mine.change, paper.change)
            np.testing.assert_array_equal(mine.bank.active, paper.bank.active)
            banks, ys = cycle_bounds([bank_a, paper.bank], x, e, cycles=cycle + 1)  # self-fed
            within(mine.y, paper.y, ys, "y")
            for name in ("centers", "widths", "weights"):
                within(getattr(mine.bank, name), getattr(paper.bank, name), banks, name)
            bank_a, bank_b, activity = paper.bank, mine.bank, mine.activity


def evolving(**over) -> EvolvingParameters:
    base = dict(n_inputs=2, n_outputs=2, initial_width=0.5, footprint=0.1, max_rules=8,
                eta_weight=0.5, eta_center=0.0, eta_width=0.0, kernel="numpy")
    base.update(over.pop("base", {}))
    kw = dict(base=FuzzyParameters(**base), growth="novelty", pruning="activity",
              new_rule_weight="output")
    kw.update(over)
    return EvolvingParameters(**kw)


def run(params: EvolvingParameters, xs, sigmas, xis=None, bank=None, activity=None):
    bank = bank or params.new_bank()
    b, r = params.base.batch, params.base.max_rules
    activity = np.zeros((b, r)) if activity is None else activity
    results = []
    for index, (x, sigma) in enumerate(zip(xs, sigmas, strict=True)):
        xi = np.zeros((b, 0)) if xis is None else xis[index]
        result = evolving_step(bank, activity, x, sigma, xi, params)
        results.append(result)
        bank, activity = result.bank, result.activity
    return results


def test_novelty_grows_where_no_rule_fires_and_only_there():
    params = evolving(novelty_threshold=0.3)
    far, near = np.array([[2.0, 0.0]]), np.array([[2.1, 0.05]])
    results = run(params, [np.zeros((1, 2)), far, near, far], [np.zeros((1, 2))] * 4)
    assert [int(r.change[0]) for r in results] == [1, 1, 0, 0]
    np.testing.assert_array_equal(results[1].bank.centers[0, 1], far[0])
    # the best firing at `near` is exp(-½((0.1/0.6)² + (0.05/0.6)²)) ≈ 0.98 > 0.3: no growth
    assert results[-1].bank.num_rules[0] == 2


def test_a_new_rule_keeps_what_is_learnt_there():
    """new_rule_weight 'output': the output at the new centre is the local consequent, so
    adding a rule where the network already outputs y leaves y there unchanged."""
    params = evolving(novelty_threshold=0.5)
    bank = params.new_bank()
    bank.active[0, 0] = True
    bank.weights[0, 0] = [3.0, -1.0]
    result = evolving_step(bank, np.full((1, 8), 0.5), np.array([[5.0, 5.0]]),
                           np.zeros((1, 2)), np.zeros((1, 0)), params)
    assert result.change[0] == 1
    np.testing.assert_allclose(result.bank.weights[0, 1], [3.0, -1.0])
    np.testing.assert_allclose(result.y[0], [3.0, -1.0])


def test_activity_prunes_a_rule_the_arm_no_longer_visits():
    params = evolving(novelty_threshold=0.3, activity_window=50, prune_threshold=0.01)
    xs = [np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]])] + [np.array([[3.0, 0.0]])] * 400
    results = run(params, xs, [np.zeros((1, 2))] * len(xs))
    changes = [int(r.change[0]) for r in results]
    assert changes[:2] == [1, 1] and changes.count(-1) == 1
    pruned_at = changes.index(-1)
    # the first rule's average, 1 while it was alone, decays like (1 - 1/50)^k once the arm
    # has left: below 0.01 after ln(100)/0.0202 ≈ 228 cycles
    assert 220 < pruned_at < 236, pruned_at
    final = results[-1].bank
    assert final.num_rules[0] == 1 and np.allclose(final.centers[0, 0], [3.0, 0.0])


def test_never_below_one_rule():
    params = evolving(activity_window=1, prune_threshold=0.99)
    results = run(params, [np.zeros((1, 2))] * 50, [np.ones((1, 2))] * 50)
    assert all(r.bank.num_rules[0] == 1 for r in results)


def test_tsk_consequents_learn_a_linear_map():
    """One rule, consequent W ξ̃ with ξ̃ = [1, ξ]: learning from σ = target − y converges to
    the target map y = a + b ξ (an LMS filter on the regressors)."""
    params = evolving(n_regressors=2, base=dict(n_outputs=1, max_rules=1, eta_weight=0.2),
                      growth="index", pruning="none")
    rng = np.random.default_rng(3)
    bank, activity = params.new_bank(), np.zeros((1, 1))
    for _ in range(3000):
        xi = rng.uniform(-1, 1, size=(1, 1))
        target = 0.7 - 2.0 * xi
        y_now = evolving_step(bank, activity, np.zeros((1, 2)), np.zeros((1, 1)), xi,
                              dataclasses.replace(params, base=dataclasses.replace(
                                  params.base, eta_weight=0.0))).y
        result = evolving_step(bank, activity, np.zeros((1, 2)), target - y_now, xi, params)
        bank, activity = result.bank, result.activity
    np.testing.assert_allclose(bank.weights[0, 0], [0.7, -2.0], atol=1e-6)


def test_bounded_learning():
    params = evolving(weight_limit=[2.0, 5.0], n_regressors=2, regressor_scale=[4.0],
                      base=dict(max_rules=1), growth="index", pruning="none")
    results = run(params, [np.zeros((1, 2))] * 200, [np.full((1, 2), 10.0)] * 200,
                  [np.ones((1, 1))] * 200)
    w = results[-1].bank.weights[0, 0]
    np.testing.assert_allclose(w, [2.0, 5.0, 0.5, 1.25])  # L, then L/scale for ξ's weights
    assert np.all(np.abs(results[-1].y) <= [2.0, 5.0])


def test_leakage_forgets_and_the_dead_zone_ignores_small_signals():
    leaky = evolving(leakage=0.1, base=dict(max_rules=1), growth="index", pruning="none")
    results = run(leaky, [np.zeros((1, 2))] * 100, [np.ones((1, 2))] * 100)
    # w ← (w + η σ)(…): the fixed point of w = w + 0.5 − 0.1 (w + 0.5) is 4.5
    np.testing.assert_allclose(results[-1].bank.weights[0, 0], [4.5, 4.5], rtol=1e-4)
    dead = evolving(dead_zone=0.2, base=dict(max_rules=1), growth="index", pruning="none")
    results = run(dead, [np.zeros((1, 2))] * 10, [np.full((1, 2), 0.1)] * 10)
    np.testing.assert_array_equal(results[-1].bank.weights[0, 0], [0.0, 0.0])  # as created


def test_e_modification_leaks_in_proportion_to_the_signal():
    """W ← W + η σ − leakage ‖σ‖ (W + η σ): with σ = (0.6, 0.8) (‖σ‖ = 1) the fixed point is
    the σ-modification's (4.5 per unit σ with η 0.5, leakage 0.1); with σ ten times smaller
    the leakage is too, so the same fixed point (η σ = leakage ‖σ‖ w) is reached per unit σ;
    and a bank driven with σ = 0 keeps its weights (σ-modification decays them)."""
    emod = evolving(leakage=0.1, leakage_modification="e", base=dict(max_rules=1),
                    growth="index", pruning="none")
    sigma = np.array([[0.6, 0.8]])
    for scale in (1.0, 0.1):
        results = run(emod, [np.zeros((1, 2))] * 2000, [scale * sigma] * 2000)
        w = results[-1].bank.weights[0, 0]
        # fixed point: w = (w + η σ)(1 − leak ‖σ‖) → w = η σ (1 − a) / a with a = leak ‖σ‖
        a = 0.1 * scale
        np.testing.assert_allclose(w, 0.5 * scale * sigma[0] * (1 - a) / a, rtol=1e-3)
    held = results[-1].bank
    quiet = run(emod, [np.zeros((1, 2))] * 50, [np.zeros((1, 2))] * 50, bank=held)
    np.testing.assert_array_equal(quiet[-1].bank.weights, held.weights)
    sigma_mod = evolving(leakage=0.1, base=dict(max_rules=1), growth="index", pruning="none")
    decayed = run(sigma_mod, [np.zeros((1, 2))] * 50, [np.zeros((1, 2))] * 50, bank=held)
    assert np.all(np.abs(decayed[-1].bank.weights[0, 0]) < 0.01 * np.abs(held.weights[0, 0]))


def test_e_modification_per_output_leaks_each_output_with_its_own_signal():
    """e_per_output: output υ's weights leak with leakage·|σ_υ|, so each reaches the fixed point
    w_υ = η σ_υ (1 − a_υ)/a_υ with a_υ = leakage |σ_υ| — different per output, where the
    per-network e-modification uses one ‖σ‖ for both; an output with σ_υ = 0 keeps its weight."""
    per_output = evolving(leakage=0.1, leakage_modification="e_per_output",
                          base=dict(max_rules=1), growth="index", pruning="none")
    sigma = np.array([[0.6, 0.2]])
    held = run(per_output, [np.zeros((1, 2))] * 3000, [sigma] * 3000)[-1].bank
    a = 0.1 * np.abs(sigma[0])
    np.testing.assert_allclose(held.weights[0, 0], 0.5 * sigma[0] * (1 - a) / a, rtol=1e-3)
    one_quiet = run(per_output, [np.zeros((1, 2))] * 50, [np.array([[0.5, 0.0]])] * 50,
                    bank=held)[-1].bank
    assert one_quiet.weights[0, 0, 1] == held.weights[0, 0, 1] > 1.0  # kept, not decayed
    assert one_quiet.weights[0, 0, 0] != held.weights[0, 0, 0]
    # a signal so large that leakage·|σ_υ| > 1: the factor is capped, W leaks to 0, not past it
    capped = run(per_output, [np.zeros((1, 2))], [np.array([[50.0, 0.0]])],
                 bank=held)[-1].bank
    assert capped.weights[0, 0, 0] == 0.0 and capped.weights[0, 0, 1] == held.weights[0, 0, 1]


def test_frozen_cycles_change_nothing_but_the_clock():
    params = evolving()
    first = run(params, [np.zeros((1, 2))], [np.ones((1, 2))])[-1]
    frozen = evolving_step(first.bank, first.activity, np.array([[9.0, 9.0]]), np.ones((1, 2)),
                           np.zeros((1, 0)), params, frozen=True)
    np.testing.assert_array_equal(frozen.bank.weights, first.bank.weights)
    assert frozen.bank.num_rules[0] == 1 and frozen.bank.cycle == first.bank.cycle + 1


def test_the_output_is_the_inference_of_the_post_structure_bank():
    params = evolving(n_regressors=1)
    rng = np.random.default_rng(0)
    bank, activity = params.new_bank(), np.zeros((1, 8))
    for _ in range(30):
        x = rng.normal(size=(1, 2))
        result = evolving_step(bank, activity, x, rng.normal(size=(1, 2)), np.zeros((1, 0)),
                               params)
        new = result.bank
        structured = RuleBank(new.centers, new.widths, bank.weights, new.active, bank.q, 0)
        if not result.change[0]:  # unchanged structure: y is the pre-learning output
            from roundoff import cycle_bounds, within

            bound = cycle_bounds([bank, new], x, np.zeros((1, 2)))[1]
            within(result.y, network_output(structured, x, params.base), bound, "y")
        bank, activity = result.bank, result.activity


@pytest.mark.parametrize(("over", "message"), [
    (dict(growth="random"), "growth must be one of"),
    (dict(novelty_threshold=1.5), "novelty_threshold must be in"),
    (dict(leakage=-0.1), "leakage must be in"),
    (dict(weight_limit=0.0), "weight_limit must be > 0"),
    (dict(n_regressors=2, regressor_scale=[0.0]), "regressor_scale must be 1 finite numbers"),
    (dict(activity_window=0), "activity_window must be an integer"),
])
def test_bad_options_name_the_field(over, message):
    with pytest.raises(ValueError, match=message):
        evolving(**over)


def test_no_nan_far_from_every_rule():
    params = evolving(novelty_threshold=0.01, base=dict(max_rules=2))
    results = run(params, [np.zeros((1, 2)), np.full((1, 2), 1e6)], [np.ones((1, 2))] * 2)
    assert all(np.all(np.isfinite(r.y)) for r in results) and math.isfinite(
        float(results[-1].bank.weights.sum()))
