"""The compiled exact Karnik-Mendel type reducer (sot2_drake.core.fuzzy.type_reduction_kernel)
against the NumPy reference (sot2_drake.core.fuzzy.type_reduction.karnik_mendel_interval) and
brute force, and the KM networks on the compiled kernels against the NumPy path."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from paper_cycle_oracle import library_paper_step

from sot2_drake.core.fuzzy import inference, type_reduction_kernel
from sot2_drake.core.fuzzy.cycle import evolving_step_packed
from sot2_drake.core.fuzzy.inference import activations, network_output
from sot2_drake.core.fuzzy.network import FuzzyParameters, RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.fuzzy.type_reduction import karnik_mendel_interval

needs_numba = pytest.mark.skipif(not type_reduction_kernel.AVAILABLE,
                                 reason="numba is not installed")
compiled_interval = type_reduction_kernel.karnik_mendel_interval


def random_intervals(rng: np.random.Generator, case: int):
    """Firing levels ``(n, R)`` and consequents ``(n, R, m)``, with the degenerate cases the
    reducer must handle as the oracle does, by ``case``."""
    n, r, m = int(rng.integers(1, 4)), int(rng.choice([1, 2, 3, 7, 8, 16, 50])), int(
        rng.integers(1, 8))
    fu = rng.uniform(size=(n, r)) ** rng.uniform(0.2, 5.0)
    fl = fu * rng.uniform(size=(n, r))
    w = rng.normal(scale=10 ** rng.uniform(-3, 3), size=(n, r, m))
    kind = case % 8
    if kind == 1:  # ties: few distinct consequents, and all of them equal
        w = np.round(w / np.abs(w).max(), 1)
        w[0] = 0.7
    elif kind == 2:  # equal lower and upper firing (a type-1 rule base)
        fl = fu.copy()
    elif kind == 3:  # rules that do not fire at all, lower firing zero elsewhere
        fu[:, : r // 2] = 0.0
        fl[:, : r // 2] = 0.0
        fl[:, r // 2 :: 2] = 0.0
    elif kind == 4:  # a network with no firing at all (the oracle gives NaN)
        fu[0] = 0.0
        fl[0] = 0.0
    elif kind == 5:  # subnormal and widely spread firing levels
        fu = fu * 10.0 ** rng.uniform(-320, 0, size=(n, r))
        fl = np.minimum(fl * 10.0 ** rng.uniform(-320, 0, size=(n, r)), fu)
    elif kind == 6:  # equal consequents in one output, the rest distinct
        w[..., 0] = w[0, 0, 0]
    return fl, fu, w


@needs_numba
def test_compiled_interval_is_the_oracle_bit_for_bit():
    """Many sizes (R = 1..50, m = 1..7, several networks), ties, equal lower and upper firing,
    rules and networks without firing, subnormal firing: the same intervals, NaN where the
    oracle has NaN (observed: bitwise equal everywhere)."""
    rng = np.random.default_rng(2024)
    nan_networks = 0
    for case in range(1200):
        fl, fu, w = random_intervals(rng, case)
        want = karnik_mendel_interval(fl, fu, w)
        got = compiled_interval(fl, fu, w)
        for mine, oracle in zip(got, want, strict=True):
            assert mine.shape == oracle.shape
            np.testing.assert_array_equal(mine, oracle, err_msg=f"case {case}")
        nan_networks += int(np.isnan(want[0]).all(axis=-1).sum())
    assert nan_networks >= 100  # the all-zero case was exercised (observed 150)


@needs_numba
def test_compiled_interval_against_brute_force_and_shapes():
    """The interval is the min and max of Σθω/Σθ over the vertices θ_j ∈ {f_j, f̄_j} of the
    firing box (small R); single-output consequents and leading axes as the oracle takes them."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        r = int(rng.integers(1, 7))
        fu = rng.uniform(0.05, 1.0, size=r)
        fl = fu * rng.uniform(size=r)
        w = rng.normal(size=r)
        vertices = np.array(list(itertools.product((0, 1), repeat=r)), dtype=bool)
        theta = np.where(vertices, fu, fl)
        y = theta @ w / theta.sum(axis=1)
        y_l, y_r = compiled_interval(fl, fu, w)  # (R,) consequents: scalar outputs
        assert np.shape(y_l) == () and np.shape(y_r) == ()
        # Σθω/Σθ: two sums of R terms and a division, on consequents of size max|ω|
        from roundoff import EPS, within

        bound = (2 * r + 4) * EPS * np.abs(w).max()
        within([y_l, y_r], [y.min(), y.max()], bound, "interval")  # observed ≤ 4e-16
    fl, fu, w = rng.uniform(size=(2, 3, 5)), np.ones((2, 3, 5)), rng.normal(size=(2, 3, 5, 4))
    y_l, y_r = compiled_interval(fl, fu, w)
    assert y_l.shape == (2, 3, 4)
    np.testing.assert_array_equal(y_l, karnik_mendel_interval(fl, fu, w)[0])
    with pytest.raises(ValueError, match="consequents"):
        compiled_interval(fl, fu, w[:, :, :4])


def test_ties_take_the_first_switch_point():
    """All consequents equal: every switch point gives the same centroid; the activations are
    then ½(f/Σf + f̄/Σf̄) (the lower firing for y_l, the upper one for y_r), not whatever the
    round-off of the firing favours."""
    p = FuzzyParameters(n_inputs=2, n_outputs=2, initial_width=1.0, footprint=0.3,
                        max_rules=3, type_reducer="karnik_mendel", kernel="numpy")
    bank = p.new_bank()
    bank.active[0] = True
    bank.centers[0] = [[0.0, 0.0], [0.7, -0.4], [-0.5, 0.9]]
    bank.weights[0] = [[1.25, -0.5]] * 3
    x = np.array([[0.2, 0.1]])
    fr = inference.rule_firing(bank, x, p)
    want = 0.5 * (fr.lower / fr.lower.sum() + fr.upper / fr.upper.sum())
    np.testing.assert_allclose(activations(bank, x, p), want, rtol=1e-14, atol=0)
    np.testing.assert_allclose(network_output(bank, x, p), [[1.25, -0.5]], rtol=1e-15)
    if type_reduction_kernel.AVAILABLE:
        np.testing.assert_allclose(
            network_output(bank, x, dataclasses.replace(p, kernel="numba")), [[1.25, -0.5]],
            rtol=1e-15)


def subnormal_bank(p: FuzzyParameters) -> tuple[RuleBank, np.ndarray]:
    """Two rules 60 and ≈ 82.5 widths from x: after the shift the near rule's upper firing is 1,
    the far one's ≈ 1.6e-310 (subnormal), both lower firings 0. The far rule has the smaller
    consequent, so y_l is decided by the subnormal firing alone."""
    bank = p.new_bank()
    bank.active[0, :2] = True
    bank.centers[0, :2, 0] = [60.0, np.sqrt(2 * 1513.5 * 2.25)]
    bank.widths[0, :2] = 1.0
    bank.weights[0, :2, 0] = [0.5, -1.0]
    return bank, np.zeros((1, 1))


def test_subnormal_firing_gives_finite_activations():
    """θ_j/Σθ is formed as a ratio (≤ 1): θ·(1/Σθ) overflowed at a subnormal Σθ and put NaN
    into the activations and the learnt bank."""
    p = FuzzyParameters(n_inputs=1, n_outputs=1, initial_width=1.0, footprint=0.5, max_rules=2,
                        type_reducer="karnik_mendel", kernel="numpy",
                        alpha_grow=1e-9, alpha_prune=0.999999)
    bank, x = subnormal_bank(p)
    fr = inference.rule_firing(bank, x, p)
    assert 0 < fr.upper[0, 1] < 1e-300 and not fr.lower.any()
    y_l, y_r = karnik_mendel_interval(fr.lower, fr.upper, bank.weights)
    np.testing.assert_allclose([y_l[0, 0], y_r[0, 0]], [-1.0, 0.5])
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        np.testing.assert_allclose(activations(bank, x, p), [[0.5, 0.5]])
        res = library_paper_step(bank, x, np.full((1, 1), 0.3), p)
    assert res.change.tolist() == [0] and np.isfinite(res.bank.pack()).all()
    if type_reduction_kernel.AVAILABLE:
        got = library_paper_step(bank, x, np.full((1, 1), 0.3),
                                 dataclasses.replace(p, kernel="numba"))
        from roundoff import cycle_bounds, within

        within(got.bank.pack(), res.bank.pack(),
               cycle_bounds([bank, res.bank], x, np.full((1, 1), 0.3))[0], "bank")


@needs_numba
def test_clipped_weights_step_for_step():
    """The cycle with the paper's options and Karnik-Mendel, on the kernel and on NumPy, with a
    weight limit that the weights reach (equal consequents: ties at the optimum), step for step."""
    rng = np.random.default_rng(31)
    ref = FuzzyParameters(n_inputs=3, n_outputs=2, initial_width=1.0, footprint=0.25, batch=2,
                          max_rules=5, type_reducer="karnik_mendel",
                          eta_weight=0.5, eta_center=0.02, eta_width=0.02, weight_limit=0.3,
                          kernel="numpy")
    ker = dataclasses.replace(ref, kernel="numba")
    from roundoff import cycle_bounds, within

    bank_ref = bank_ker = ref.new_bank()
    clipped = fed = flips = 0  # fed: cycles each side fed its own bank back (tests/roundoff.py)
    for _ in range(300):
        x, e = rng.normal(size=(2, 3)), rng.normal(scale=0.5, size=(2, 2))
        a = library_paper_step(bank_ref, x, e, ref)
        b = library_paper_step(bank_ker, x, e, ker)
        if np.array_equal(b.change, a.change):
            bank, y = cycle_bounds([bank_ref, a.bank], x, e, cycles=fed + 1)
            within(b.bank.pack(), a.bank.pack(), bank, "bank")
            within(b.y, a.y, y, "y")
            fed += 1
        else:  # a decision at its threshold after accumulated round-off: resynchronise
            flips, fed = flips + 1, 0
        bank_ref, bank_ker = a.bank, (b.bank if fed else a.bank)
        clipped += int((np.abs(a.bank.weights[a.bank.active]) == 0.3).all(axis=-1).sum())
    assert clipped >= 50  # rules whose every consequent sits at the limit (observed 127)
    assert flips <= 1  # observed 0


@needs_numba
@pytest.mark.parametrize("p", [1, 3])
def test_evolving_karnik_mendel_with_the_normalised_rate(p):
    """The self-evolving cycle with Karnik-Mendel (per-output activations in the centre, width
    and weight steps, the per-output normalised rate, TSK consequents that reorder the rules
    per output) on the kernel and on NumPy, step for step."""
    rng = np.random.default_rng(40 + p)
    kw = dict(n_inputs=2, n_outputs=3, initial_width=1.0, footprint=0.2, max_rules=6,
              type_reducer="karnik_mendel", eta_center=0.02, eta_width=0.02, eta_weight=0.2)
    options = dict(n_regressors=p, growth="novelty", novelty_threshold=0.4,
                   pruning="activity", activity_window=10, prune_threshold=0.05,
                   new_rule_weight="output_plus_error", weight_rate="normalized",
                   leakage=1e-3, weight_limit=2.0, at_capacity="replace_least_active")
    kw["at_capacity"] = options.pop("at_capacity")
    ref = EvolvingParameters(base=FuzzyParameters(kernel="numpy", **kw), **options)
    ker = EvolvingParameters(base=FuzzyParameters(kernel="numba", **kw), **options)
    from roundoff import cycle_bounds, within

    vec_ref = vec_ker = ref.new_bank().pack()
    act_ref = act_ker = np.zeros(6)
    changes, fed, flips = [], 0, 0  # fed: self-fed cycles (tests/roundoff.py)
    for _ in range(200):
        x, sigma = rng.normal(scale=1.5, size=(1, 2)), rng.normal(scale=0.3, size=(1, 3))
        xi = rng.normal(size=(1, p - 1))
        a = evolving_step_packed(vec_ref, act_ref, x, sigma, xi, ref)
        b = evolving_step_packed(vec_ker, act_ker, x, sigma, xi, ker)
        if np.array_equal(b.change, a.change):
            banks = [RuleBank.unpack(v, 1, 6, 2, ref.weight_width) for v in (vec_ref, a.vector)]
            bank, y = cycle_bounds(banks, x, sigma, xi, cycles=fed + 1)
            for name, bound in (("vector", bank), ("activity", bank), ("y", y), ("k_d", bank)):
                within(getattr(b, name), getattr(a, name), bound, name)
            fed += 1
        else:  # a decision at its threshold after accumulated round-off: resynchronise
            flips, fed = flips + 1, 0
        vec_ref, act_ref = a.vector, a.activity
        vec_ker, act_ker = (b.vector, b.activity) if fed else (a.vector, a.activity)
        changes.append(int(a.change[0]))
    assert flips <= 1  # observed 0
    assert changes.count(1) >= 5 and changes.count(-1) >= 1, changes
