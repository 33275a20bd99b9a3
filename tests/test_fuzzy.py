"""The NumPy inference (27)-(30) and the cycle (31)-(38) with the paper's options (the
self-evolving cycle configured as the paper's: docs/equations.md)."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from sot2_drake.core.fuzzy.cycle import (
    estimation_error,
    evolving_step,
    experience_error,
    rule_index,
)
from sot2_drake.core.fuzzy.inference import (
    activations,
    memberships,
    network_output,
    rule_firing,
)
from sot2_drake.core.fuzzy.network import FuzzyParameters, RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.fuzzy.type_reduction import karnik_mendel_interval, type_reduce

REDUCERS = ("q_factor", "nie_tan", "karnik_mendel")


def make_params(**kw) -> FuzzyParameters:
    base = dict(n_inputs=4, n_outputs=2, initial_width=1.0, footprint=0.2, max_rules=6)
    base.update(kw)
    return FuzzyParameters(**base)


def random_bank(params: FuzzyParameters, rng: np.random.Generator, k=None) -> RuleBank:
    """A bank with `k` (per network, default all) active, compacted rules."""
    b, r, d, m = params.batch, params.max_rules, params.n_inputs, params.n_outputs
    bank = params.new_bank()
    k = np.full(b, r) if k is None else np.broadcast_to(k, (b,))
    floor = params.width_floor
    for i in range(b):
        n = int(k[i])
        bank.active[i, :n] = True
        bank.centers[i, :n] = rng.normal(size=(n, d))
        bank.widths[i, :n] = floor + rng.uniform(0.3, 1.5, size=(n, d))
        bank.weights[i, :n] = rng.normal(size=(n, m))
    bank.q[:] = rng.uniform(0.0, 1.0, size=b)
    bank.cycle = 100
    return bank


def step(bank: RuleBank, x: np.ndarray, e: np.ndarray, params: FuzzyParameters):
    """One cycle of the paper's network: the self-evolving cycle with the paper's options
    (index growth and pruning, constant consequents, the paper's new-rule weight and bound)."""
    cycle = EvolvingParameters(base=params, new_rule_weight=params.new_rule_weight,
                               weight_limit=params.weight_limit)
    b = params.batch
    return evolving_step(bank, np.zeros((b, params.max_rules)), x, e, np.zeros((b, 0)), cycle)


def constant_index(value: float):
    return lambda k, tg, rho2: np.full(np.shape(k), value)


# ------------------------------------------------------------------------------------------
# (27) memberships, (28) firing
# ------------------------------------------------------------------------------------------


def test_lower_membership_never_exceeds_upper():
    rng = np.random.default_rng(1)
    for _ in range(20):
        dsig = rng.uniform(0.0, 0.5, size=5)
        widths = dsig + rng.uniform(1e-3, 2.0, size=(3, 7, 5))
        centers = rng.normal(size=(3, 7, 5))
        x = rng.normal(scale=3.0, size=(3, 5))
        lower, upper = memberships(x, centers, widths, dsig)
        assert lower.shape == upper.shape == (3, 7, 5)
        assert np.all(lower <= upper)
        assert np.all((lower >= 0) & (upper <= 1))
    lower, upper = memberships(x, centers, widths, 0.0)
    np.testing.assert_array_equal(lower, upper)


def test_firing_is_product_of_memberships_and_normalised():
    rng = np.random.default_rng(2)
    p = make_params(batch=2)
    bank = random_bank(p, rng, k=[6, 3])
    x = rng.normal(size=(2, 4))
    fr = rule_firing(bank, x, p)
    lower, upper = memberships(x, bank.centers, bank.widths, p.footprint_vector)
    prod_u = np.where(bank.active, upper.prod(axis=-1), 0.0)
    prod_l = np.where(bank.active, lower.prod(axis=-1), 0.0)
    np.testing.assert_allclose(fr.phi_upper, prod_u / prod_u.sum(1, keepdims=True), rtol=1e-12)
    np.testing.assert_allclose(fr.phi_lower, prod_l / prod_l.sum(1, keepdims=True), rtol=1e-12)
    scale = np.exp(fr.shift)[:, None]
    np.testing.assert_allclose(fr.upper * scale, prod_u, rtol=1e-12)
    assert np.all(fr.phi_upper[1, 3:] == 0) and np.all(fr.upper[1, 3:] == 0)


# ------------------------------------------------------------------------------------------
# (29)-(30) type reduction
# ------------------------------------------------------------------------------------------


def brute_force_km(fl, fu, w):
    """Min and max of Σθω/Σθ over all 2^R corners θ_j ∈ {f_j, f̄_j} (one output)."""
    vals = []
    for corner in itertools.product((0, 1), repeat=len(fl)):
        theta = np.where(np.array(corner, dtype=bool), fu, fl)
        if theta.sum() > 0:
            vals.append(float(theta @ w / theta.sum()))
    return min(vals), max(vals)


def test_karnik_mendel_equals_brute_force():
    rng = np.random.default_rng(3)
    for trial in range(60):
        r = int(rng.integers(1, 9))
        m = int(rng.integers(1, 4))
        fu = rng.uniform(0.0, 1.0, size=(2, r))
        fl = fu * rng.uniform(0.0, 1.0, size=(2, r))
        if trial % 5 == 0:
            fl[:, 0] = 0.0  # a lower firing of exactly zero
        w = rng.normal(size=(2, r, m))
        if trial % 7 == 0 and r > 1:
            w[:, 1] = w[:, 0]  # tied consequents
        y_l, y_r = karnik_mendel_interval(fl, fu, w)
        assert y_l.shape == y_r.shape == (2, m)
        for b in range(2):
            for v in range(m):
                lo, hi = brute_force_km(fl[b], fu[b], w[b, :, v])
                assert y_l[b, v] == pytest.approx(lo, rel=1e-12, abs=1e-12)
                assert y_r[b, v] == pytest.approx(hi, rel=1e-12, abs=1e-12)
    # single-output consequents
    y_l, y_r = karnik_mendel_interval(fl[0], fu[0], w[0, :, 0])
    lo, hi = brute_force_km(fl[0], fu[0], w[0, :, 0])
    assert np.shape(y_l) == () and y_l == pytest.approx(lo) and y_r == pytest.approx(hi)


def test_q_factor_and_nie_tan_lie_within_km_interval():
    rng = np.random.default_rng(4)
    for _ in range(200):
        r = int(rng.integers(1, 8))
        fu = rng.uniform(0.0, 1.0, size=(3, r)) + 1e-3
        fl = fu * rng.uniform(0.0, 1.0, size=(3, r))
        w = rng.normal(size=(3, r, 2))
        q = rng.uniform(0.0, 1.0, size=3)
        y_l, y_r = karnik_mendel_interval(fl, fu, w)
        for reducer, qq in (("q_factor", q), ("q_factor", 0.0), ("q_factor", 1.0), ("nie_tan", q)):
            y = type_reduce(fl, fu, w, qq, reducer)
            assert np.all(y >= y_l - 1e-12) and np.all(y <= y_r + 1e-12)


def test_network_q_factor_output_within_km_bounds():
    rng = np.random.default_rng(5)
    p = make_params(batch=3)
    for _ in range(50):
        bank = random_bank(p, rng, k=rng.integers(1, 7, size=3))
        x = rng.normal(size=(3, 4))
        fr = rule_firing(bank, x, p)
        y_l, y_r = karnik_mendel_interval(fr.lower, fr.upper, bank.weights)
        y = network_output(bank, x, p)
        assert np.all(y >= y_l - 1e-12) and np.all(y <= y_r + 1e-12)
        p_km = make_params(batch=3, type_reducer="karnik_mendel")
        np.testing.assert_allclose(network_output(bank, x, p_km), 0.5 * (y_l + y_r), rtol=1e-12)


def two_rule_example(reducer: str):
    p = FuzzyParameters(
        n_inputs=1,
        n_outputs=1,
        initial_width=2.0,
        footprint=0.5,
        max_rules=3,
        type_reducer=reducer,
    )
    bank = p.new_bank()
    bank.active[0, :2] = True
    bank.centers[0, :2, 0] = [0.0, 1.0]
    bank.widths[0, :2, 0] = [1.0, 1.0]
    bank.weights[0, :2, 0] = [1.0, 3.0]
    bank.q[:] = 0.25
    return p, bank


def test_q_factor_and_nie_tan_closed_forms():
    x = np.array([[0.0]])
    a = math.exp(-0.5 / 1.5**2)  # upper membership of rule 2
    b = math.exp(-0.5 / 0.5**2)  # lower membership of rule 2
    y_up = (1.0 + 3.0 * a) / (1.0 + a)
    y_lo = (1.0 + 3.0 * b) / (1.0 + b)
    p, bank = two_rule_example("q_factor")
    assert network_output(bank, x, p)[0, 0] == pytest.approx(0.75 * y_up + 0.25 * y_lo, rel=1e-14)
    p, bank = two_rule_example("nie_tan")
    expected = (2.0 + 3.0 * (a + b)) / (2.0 + a + b)
    assert network_output(bank, x, p)[0, 0] == pytest.approx(expected, rel=1e-14)
    # KM for two rules with ω1 < ω2: y_l puts the upper firing on rule 1 and lower on rule 2.
    p, bank = two_rule_example("karnik_mendel")
    y_l, y_r = (1.0 + 3.0 * b) / (1.0 + b), (1.0 + 3.0 * a) / (1.0 + a)
    assert network_output(bank, x, p)[0, 0] == pytest.approx(0.5 * (y_l + y_r), rel=1e-14)


# ------------------------------------------------------------------------------------------
# The weight gradient of (38)
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("reducer", REDUCERS)
@pytest.mark.parametrize("batch", [1, 3])
def test_the_weight_gradient_is_the_activation_by_finite_differences(reducer, batch):
    """∂y_υ/∂ω_jυ = φ_j (the activations), the exact gradient behind Δω = η φ e of (38)."""
    rng = np.random.default_rng(6 + batch)
    p = make_params(batch=batch, n_inputs=3, max_rules=4, type_reducer=reducer)
    bank = random_bank(p, rng, k=[4] if batch == 1 else [4, 2, 1])
    x = rng.normal(scale=0.7, size=(batch, 3))
    h = 1e-6
    numeric = np.zeros((batch, p.max_rules, p.n_outputs))
    for b, j, v in np.ndindex(numeric.shape):
        plus, minus = bank.copy(), bank.copy()
        plus.weights[b, j, v] += h
        minus.weights[b, j, v] -= h
        dy = network_output(plus, x, p) - network_output(minus, x, p)
        numeric[b, j, v] = dy[b, v] / (2 * h)
    if reducer == "karnik_mendel":  # per output at the active switch points: the mean
        numeric = numeric.mean(axis=-1, keepdims=True)
    # central differences of a function linear in ω: error ~ eps·|y|/h ≈ 1e-10
    np.testing.assert_allclose(numeric[..., 0], activations(bank, x, p), atol=1e-8)


def no_change_params(**kw):
    return make_params(index=constant_index(0.5), alpha_grow=0.1, alpha_prune=0.9, **kw)


def test_paper_gradient_step_matches_equation_38():
    rng = np.random.default_rng(8)
    p = no_change_params(batch=2, eta_center=0.03, eta_width=0.02, eta_weight=0.05)
    bank = random_bank(p, rng, k=[6, 3])
    x = rng.normal(size=(2, 4))
    e = rng.normal(size=(2, 2))
    res = step(bank, x, e, p)
    psi = activations(bank, x, p)
    fr = rule_firing(bank, x, p)
    q = bank.q[:, None]
    np.testing.assert_allclose(psi, (1 - q) * fr.phi_upper + q * fr.phi_lower, rtol=1e-12)
    c, s, w = bank.centers, bank.widths, bank.weights
    for b in range(2):
        for j in range(6):
            if not bank.active[b, j]:
                np.testing.assert_array_equal(res.bank.centers[b, j], 0.0)
                np.testing.assert_array_equal(res.bank.weights[b, j], 0.0)
                continue
            ph = psi[b, j]
            g = sum(w[b, j, v] * ph * (1 - ph) * e[b, v] for v in range(2))
            for i in range(4):
                dx = x[b, i] - c[b, j, i]
                assert res.bank.centers[b, j, i] == pytest.approx(
                    c[b, j, i] + 0.03 * dx / s[b, j, i] ** 2 * g, rel=1e-12, abs=1e-15
                )
                expect = max(s[b, j, i] + 0.02 * dx**2 / s[b, j, i] ** 3 * g, p.width_floor[i])
                assert res.bank.widths[b, j, i] == pytest.approx(expect, rel=1e-12)
            np.testing.assert_allclose(res.bank.weights[b, j], w[b, j] + 0.05 * ph * e[b])


# ------------------------------------------------------------------------------------------
# Type-1 equivalence (Δσ = 0)
# ------------------------------------------------------------------------------------------


def type1_reference_step(c, s, w, x, e, eta_c, eta_s, eta_w, floor):
    """A straightforward type-1 normalised Gaussian fuzzy network and its update (one net)."""
    r = len(c)
    f = np.array(
        [
            math.exp(-0.5 * sum((x[i] - c[j][i]) ** 2 / s[j][i] ** 2 for i in range(len(x))))
            for j in range(r)
        ]
    )
    phi = f / f.sum()
    y = phi @ w
    c2, s2, w2 = c.copy(), s.copy(), w.copy()
    for j in range(r):
        g = sum(w[j, v] * phi[j] * (1 - phi[j]) * e[v] for v in range(len(e)))
        for i in range(len(x)):
            dx = x[i] - c[j, i]
            c2[j, i] = c[j, i] + eta_c * dx / s[j, i] ** 2 * g
            s2[j, i] = max(s[j, i] + eta_s * dx**2 / s[j, i] ** 3 * g, floor[i])
        w2[j] = w[j] + eta_w * phi[j] * e
    return c2, s2, w2, y


@pytest.mark.parametrize("reducer", ["q_factor", "nie_tan", "karnik_mendel"])
def test_zero_footprint_equals_type1_network(reducer):
    rng = np.random.default_rng(9)
    rates = dict(eta_center=0.05, eta_width=0.05, eta_weight=0.1)
    p = no_change_params(batch=2, footprint=0.0, type_reducer=reducer, **rates)
    bank = random_bank(p, rng, k=[5, 3])
    ref = [
        (bank.centers[b, :k].copy(), bank.widths[b, :k].copy(), bank.weights[b, :k].copy())
        for b, k in enumerate([5, 3])
    ]
    from roundoff import cycle_bounds, within  # each side fed back for 40 cycles

    for cycle in range(40):
        x = rng.normal(size=(2, 4))
        e = rng.normal(scale=0.5, size=(2, 2))
        res = step(bank, x, e, p)
        banks, ys = cycle_bounds([bank, res.bank], x, e, cycles=cycle + 1)
        for b in range(2):
            c2, s2, w2, y = type1_reference_step(
                *ref[b], x[b], e[b], 0.05, 0.05, 0.1, p.width_floor)
            ref[b] = (c2, s2, w2)
            within(res.y[b], y, ys, "y")
        bank = res.bank
    for b, k in enumerate([5, 3]):
        within(bank.centers[b, :k], ref[b][0], banks, "centers")
        within(bank.widths[b, :k], ref[b][1], banks, "widths")
        within(bank.weights[b, :k], ref[b][2], banks, "weights")


# ------------------------------------------------------------------------------------------
# Structure: (34)-(36)
# ------------------------------------------------------------------------------------------


def test_first_cycle_creates_a_rule_from_the_data():
    p = make_params(batch=2, eta_weight=0.0)
    bank = p.new_bank()
    x = np.arange(8.0).reshape(2, 4)
    e = np.array([[0.1, -0.2], [0.3, 0.4]])
    res = step(bank, x, e, p)
    np.testing.assert_array_equal(res.change, [1, 1])
    assert np.all(np.isnan(res.k_d))
    np.testing.assert_array_equal(res.bank.num_rules, [1, 1])
    np.testing.assert_array_equal(res.bank.centers[:, 0], x)
    np.testing.assert_array_equal(res.bank.weights[:, 0], e)
    np.testing.assert_array_equal(res.bank.widths[:, 0], np.ones((2, 4)))
    np.testing.assert_allclose(res.y, e)  # one rule: φ ≡ 1, y = ω
    assert res.bank.cycle == 1


def test_empty_bank_with_unit_widths_and_a_wide_footprint_is_safe():
    """RuleBank.empty fills width 1.0; with Δσ >= 1 the inactive rows must still be harmless."""
    p = make_params(initial_width=3.0, footprint=1.0)
    bank = RuleBank.empty(1, 6, 4, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for t in range(5):
            res = step(bank, np.full((1, 4), float(t)), np.full((1, 2), 0.5), p)
            assert np.all(np.isfinite(res.bank.pack())) and np.all(np.isfinite(res.y))
            bank = res.bank
    np.testing.assert_array_equal(bank.widths[~bank.active], 3.0)


@pytest.mark.parametrize("new_rule_width", ["preset", "newest"])
def test_growth_puts_the_rule_at_the_data(new_rule_width):
    rng = np.random.default_rng(10)
    theta = np.array([0.5, 1.0, 2.0, 4.0])
    p = make_params(
        initial_width=theta,
        index=constant_index(0.0),
        new_rule_width=new_rule_width,
        eta_weight=0.0,
        eta_center=0.1,
        eta_width=0.1,
    )
    bank = random_bank(p, rng, k=3)
    x = rng.normal(size=(1, 4))
    e = rng.normal(size=(1, 2))
    res = step(bank, x, e, p)
    assert res.change[0] == 1 and res.bank.num_rules[0] == 4
    np.testing.assert_array_equal(res.bank.centers[0, 3], x[0])
    np.testing.assert_array_equal(res.bank.weights[0, 3], e[0])
    expected = theta if new_rule_width == "preset" else bank.widths[0, 2]
    np.testing.assert_array_equal(res.bank.widths[0, 3], expected)
    # with weight learning on, ω_new = e (1 + η_ω φ_new)
    p2 = make_params(initial_width=theta, index=constant_index(0.0), eta_weight=0.2)
    res2 = step(bank, x, e, p2)
    pre = bank.copy()
    pre.active[0, 3] = True
    pre.centers[0, 3], pre.widths[0, 3], pre.weights[0, 3] = x[0], theta, e[0]
    phi_new = activations(pre, x, p2)[0, 3]
    np.testing.assert_allclose(res2.bank.weights[0, 3], e[0] * (1 + 0.2 * phi_new), rtol=1e-12)
    np.testing.assert_allclose(res2.y, network_output(pre, x, p2), rtol=1e-12)


def test_widths_are_clamped_above_the_footprint():
    rng = np.random.default_rng(19)
    p = no_change_params(batch=2, eta_width=1e3, min_width_margin=0.01)
    floor = p.width_floor
    np.testing.assert_allclose(floor, 0.2 + 0.01 * 1.0)
    bank = random_bank(p, rng)
    res = step(bank, rng.normal(size=(2, 4)), rng.normal(size=(2, 2)), p)
    assert np.all(res.bank.widths >= floor)
    assert np.any(res.bank.widths == floor)  # some widths were driven below and clamped
    lower, upper = memberships(np.zeros((2, 4)), res.bank.centers, res.bank.widths, 0.2)
    assert np.all(np.isfinite(lower)) and np.all(lower <= upper)


def test_pruning_removes_the_least_active_rule():
    rng = np.random.default_rng(11)
    p = make_params(batch=2, index=constant_index(0.99), eta_center=0, eta_width=0, eta_weight=0)
    for _ in range(10):
        bank = random_bank(p, rng, k=[5, 1])
        x = rng.normal(size=(2, 4))
        psi = activations(bank, x, p)
        victim = int(np.argmin(psi[0, :5]))
        res = step(bank, x, rng.normal(size=(2, 2)), p)
        np.testing.assert_array_equal(res.change, [-1, 0])  # never below one rule
        np.testing.assert_array_equal(res.bank.num_rules, [4, 1])
        keep = [j for j in range(5) if j != victim]
        np.testing.assert_array_equal(res.bank.centers[0, :4], bank.centers[0, keep])
        np.testing.assert_array_equal(res.bank.widths[0, :4], bank.widths[0, keep])
        np.testing.assert_array_equal(res.bank.weights[0, :4], bank.weights[0, keep])
        assert not res.bank.active[0, 4:].any()
        np.testing.assert_array_equal(res.bank.centers[0, 4:], 0.0)
        np.testing.assert_array_equal(res.bank.weights[0, 4:], 0.0)
        np.testing.assert_array_equal(res.bank.widths[0, 4:], 1.0)
        np.testing.assert_allclose(res.y, network_output(res.bank, x, p), rtol=1e-12)


def test_long_run_rule_count_and_single_change_per_cycle():
    rng = np.random.default_rng(12)
    p = make_params(batch=3, max_rules=5, alpha_grow=0.45, alpha_prune=0.55, eta_weight=0.05)
    bank = p.new_bank()
    grew = pruned = 0
    for t in range(600):
        x = rng.normal(size=(3, 4))
        e = rng.normal(size=(3, 2)) * 10.0 ** rng.uniform(-3, 1, size=(3, 1))
        before = bank.num_rules
        res = step(bank, x, e, p)
        after = res.bank.num_rules
        assert np.all(np.abs(after - before) <= 1)
        skipped = (res.change == 0) & (after == before)
        assert np.all((after - before == res.change) | skipped)
        assert np.all((after >= 1) & (after <= 5))
        assert res.bank.cycle == t + 1
        assert np.all(np.isfinite(res.y))
        assert np.all(res.bank.widths >= p.width_floor - 1e-15)
        assert np.all(res.bank.active[:, :-1] | ~res.bank.active[:, 1:])  # compacted
        inactive = ~res.bank.active
        assert np.all(res.bank.centers[inactive] == 0) and np.all(res.bank.weights[inactive] == 0)
        grew += int((res.change == 1).sum())
        pruned += int((res.change == -1).sum())
        bank = res.bank
    assert grew > 20 and pruned > 20


def test_at_capacity_skip_and_replace():
    rng = np.random.default_rng(13)
    kw = dict(index=constant_index(0.0), max_rules=4, eta_center=0, eta_width=0, eta_weight=0)
    bank = random_bank(make_params(**kw), rng)
    x = rng.normal(size=(1, 4))
    e = rng.normal(size=(1, 2))
    p_skip = make_params(**kw)
    res = step(bank, x, e, p_skip)
    assert res.change[0] == 0 and res.bank.num_rules[0] == 4
    np.testing.assert_array_equal(res.bank.centers, bank.centers)
    p_rep = make_params(at_capacity="replace_least_active", **kw)
    victim = int(np.argmin(activations(bank, x, p_rep)[0]))
    res = step(bank, x, e, p_rep)
    assert res.change[0] == 1 and res.bank.num_rules[0] == 4
    keep = [j for j in range(4) if j != victim]
    np.testing.assert_array_equal(res.bank.centers[0, :3], bank.centers[0, keep])
    np.testing.assert_array_equal(res.bank.centers[0, 3], x[0])
    np.testing.assert_array_equal(res.bank.weights[0, 3], e[0])


# ------------------------------------------------------------------------------------------
# (31)-(33) index
# ------------------------------------------------------------------------------------------


def test_index_readings():
    rng = np.random.default_rng(14)
    k = rng.integers(1, 60, size=500)
    tg = 10.0 ** rng.uniform(0, 6, size=500)
    rho2 = 10.0 ** rng.uniform(-8, 3, size=500)
    for kk, t, r2 in zip(k, tg, rho2, strict=True):
        kd = rule_index(kk, t, r2, "ratio")
        assert 0.0 <= kd < 1.0
        rho1 = (kk * math.log(max(t, 2)) ** 2 - math.log(kk)) / max(t, 2)
        assert estimation_error(kk, t) == pytest.approx(rho1, rel=1e-12)
        assert kd == pytest.approx(rho1 / (rho1 + r2 + 1e-12), rel=1e-12)
    assert rule_index(1, 1000, 0.3, "literal") == 0.0
    assert rule_index(3, 1000, 0.3, "literal") == pytest.approx(
        4 * math.log(1000) ** 2 / (6 * 1000), rel=1e-12
    )
    assert rule_index(3, 0, 0.3, "literal") == rule_index(3, 2, 0.3, "literal")  # T_g >= 2
    assert np.isnan(rule_index(0, 100, 0.3, "ratio")) and np.isnan(rule_index(0, 100, 0.3))
    np.testing.assert_allclose(experience_error(np.array([[3.0, 4.0]])), [12.5])


@pytest.mark.parametrize("index", ["ratio", "literal", "callable"])
def test_step_reports_the_index(index):
    rng = np.random.default_rng(15)
    calls = []

    def my_index(k, tg, rho2):
        calls.append((k.copy(), tg, rho2.copy()))
        return 0.3 + 0.01 * k

    idx = my_index if index == "callable" else index
    p = make_params(batch=3, index=idx, alpha_grow=0.01, alpha_prune=0.99)
    bank = random_bank(p, rng, k=[1, 2, 6])
    bank.cycle = 777
    e = rng.normal(size=(3, 2))
    res = step(bank, rng.normal(size=(3, 4)), e, p)
    expected = rule_index(bank.num_rules, 777, experience_error(e), idx, p.epsilon)
    np.testing.assert_allclose(res.k_d, expected, rtol=1e-12)
    if index == "callable":
        np.testing.assert_allclose(res.k_d, [0.31, 0.32, 0.36])
        k, tg, rho2 = calls[-1]
        np.testing.assert_array_equal(k, [1, 2, 6])
        assert tg == 777
        np.testing.assert_allclose(rho2, 0.5 * (e**2).sum(1))


# ------------------------------------------------------------------------------------------
# State, determinism, robustness
# ------------------------------------------------------------------------------------------


def test_pack_unpack_lossless():
    rng = np.random.default_rng(16)
    p = make_params(batch=3)
    bank = random_bank(p, rng, k=[6, 2, 0])
    bank.cycle = 123456789
    vec = bank.pack()
    assert vec.shape == (RuleBank.state_size(3, 6, 4, 2),) and vec.dtype == float
    back = RuleBank.unpack(vec, 3, 6, 4, 2)
    for name in ("centers", "widths", "weights", "active", "q"):
        np.testing.assert_array_equal(getattr(back, name), getattr(bank, name))
        assert getattr(back, name).dtype == getattr(bank, name).dtype
    assert back.cycle == bank.cycle
    np.testing.assert_array_equal(back.pack(), vec)
    vec[0] += 1.0  # no shared memory
    assert back.centers[0, 0, 0] == bank.centers[0, 0, 0]
    with pytest.raises(ValueError):
        RuleBank.unpack(vec[:-1], 3, 6, 4, 2)


def test_empty_bank_and_copy():
    bank = RuleBank.empty(2, 5, 3, 1, q=0.3)
    assert bank.centers.shape == (2, 5, 3) and bank.weights.shape == (2, 5, 1)
    np.testing.assert_array_equal(bank.num_rules, [0, 0])
    np.testing.assert_array_equal(bank.q, [0.3, 0.3])
    np.testing.assert_array_equal(bank.widths, 1.0)
    dup = bank.copy()
    dup.centers[0, 0, 0] = 5.0
    assert bank.centers[0, 0, 0] == 0.0


def test_step_does_not_mutate_and_is_deterministic():
    rng = np.random.default_rng(17)
    p = make_params(batch=2, alpha_grow=0.45, alpha_prune=0.55)
    data = [
        (rng.normal(size=(2, 4)), rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(-3, 1))
        for _ in range(60)
    ]

    def run():
        bank = p.new_bank()
        outs = []
        for x, e in data:
            snapshot = bank.pack()
            x_copy, e_copy = x.copy(), e.copy()
            res = step(bank, x, e, p)
            np.testing.assert_array_equal(bank.pack(), snapshot)
            np.testing.assert_array_equal(x, x_copy)
            np.testing.assert_array_equal(e, e_copy)
            for name in ("centers", "widths", "weights", "active", "q"):
                assert not np.shares_memory(getattr(res.bank, name), getattr(bank, name))
            outs.append((res.y, res.k_d, res.change, res.bank.pack()))
            bank = res.bank
        return outs

    first, second = run(), run()
    for a, b in zip(first, second, strict=True):
        for u, v in zip(a, b, strict=True):
            np.testing.assert_array_equal(u, v)
    assert len({int(o[3][-1]) for o in first}) == len(data)  # the cycle count advanced


@pytest.mark.parametrize("reducer", REDUCERS)
def test_far_away_inputs_give_finite_output(reducer):
    rng = np.random.default_rng(18)
    p = make_params(batch=2, type_reducer=reducer, index=constant_index(0.5))
    bank = random_bank(p, rng, k=[6, 3])
    x = bank.centers[:, 0] + 1e3 * bank.widths[:, 0]
    for sign in (1.0, -1.0):
        res = step(bank, sign * x, rng.normal(size=(2, 2)), p)
        assert np.all(np.isfinite(res.y))
        assert np.all(np.isfinite(res.bank.pack()))
        fr = rule_firing(bank, sign * x, p)
        for arr in (fr.phi_lower, fr.phi_upper, fr.lower, fr.upper):
            assert np.all(np.isfinite(arr))
        np.testing.assert_allclose(fr.phi_lower.sum(1), 1.0)
        np.testing.assert_allclose(fr.phi_upper.sum(1), 1.0)
        assert np.all(np.isfinite(activations(bank, sign * x, p)))
    # far away the result equals a log-space reference (independent max shift)
    for dist in (3.0, 40.0, 1e3):
        xf = bank.centers[:, 0] + dist * bank.widths[:, 0]
        dsig = p.footprint_vector
        d2 = (xf[:, None, :] - bank.centers) ** 2
        log_u = np.where(bank.active, -0.5 * (d2 / (bank.widths + dsig) ** 2).sum(-1), -np.inf)
        log_l = np.where(bank.active, -0.5 * (d2 / (bank.widths - dsig) ** 2).sum(-1), -np.inf)
        if reducer == "q_factor":
            fu = np.exp(log_u - log_u.max(1, keepdims=True))
            fl = np.exp(log_l - log_l.max(1, keepdims=True))
        else:
            shift = log_u.max(1, keepdims=True)
            fu, fl = np.exp(log_u - shift), np.exp(log_l - shift)
        expected = type_reduce(fl, fu, bank.weights, bank.q, reducer)
        np.testing.assert_allclose(network_output(bank, xf, p), expected, rtol=1e-9)


def test_per_joint_batch_uses_own_error():
    """B = n networks (one per joint, scalar output): each gets its own ρ2 and consequent."""
    p = FuzzyParameters(
        n_inputs=4, n_outputs=1, batch=3, initial_width=1.0, footprint=0.1, eta_weight=0.0
    )
    bank = p.new_bank()
    x = np.zeros((3, 4))
    e = np.array([[0.1], [0.2], [0.3]])
    bank = step(bank, x, e, p).bank
    np.testing.assert_array_equal(bank.weights[:, 0, 0], [0.1, 0.2, 0.3])
    bank.cycle = 50
    e2 = np.array([[0.0], [5.0], [0.0]])
    res = step(bank, x + 3.0, e2, p)
    np.testing.assert_allclose(res.k_d, rule_index(1, 50, 0.5 * e2[:, 0] ** 2))
    np.testing.assert_array_equal(res.change, [0, 1, 0])


# ------------------------------------------------------------------------------------------
# Validation
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        (dict(footprint=1.0), "footprint"),
        (dict(footprint=[0.1, 0.1, 2.0, 0.1]), "footprint"),
        (dict(footprint=-0.1), "footprint"),
        (dict(initial_width=0.0, footprint=0.0), "initial_width"),
        (dict(initial_width=[1.0, 1.0]), "initial_width"),
        (dict(alpha_grow=0.6, alpha_prune=0.5), "alpha_grow"),
        (dict(alpha_grow=0.5, alpha_prune=0.5), "alpha_grow"),
        (dict(alpha_grow=0.0), "alpha_grow"),
        (dict(alpha_prune=1.0), "alpha_prune"),
        (dict(eta_center=-1e-3), "eta_center"),
        (dict(eta_width=-1e-3), "eta_width"),
        (dict(eta_weight=-1e-3), "eta_weight"),
        (dict(max_rules=0), "max_rules"),
        (dict(batch=0), "batch"),
        (dict(n_inputs=0), "n_inputs"),
        (dict(q=-0.1), "q"),
        (dict(q=1.5), "q"),
        (dict(min_width_margin=0.0), "min_width_margin"),
        (dict(min_width_margin=0.9), "min_width_margin"),
        (dict(type_reducer="centroid"), "type_reducer"),
        (dict(index="other"), "index"),
        (dict(new_rule_width="widest"), "new_rule_width"),
        (dict(at_capacity="grow"), "at_capacity"),
        (dict(epsilon=0.0), "epsilon"),
        (dict(new_rule_weight="zero"), "new_rule_weight"),
        (dict(experience_scale=0.0), "experience_scale"),
        (dict(weight_limit=0.0), "weight_limit"),
    ],
)
def test_parameter_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        make_params(**kw)


def test_step_rejects_wrong_shapes():
    p = make_params()
    bank = p.new_bank()
    with pytest.raises(ValueError, match="x must have shape"):
        step(bank, np.zeros((1, 3)), np.zeros((1, 2)), p)
    with pytest.raises(ValueError, match="sigma must have shape"):
        step(bank, np.zeros((1, 4)), np.zeros((1, 3)), p)
    with pytest.raises(ValueError, match="bank shape"):
        step(RuleBank.empty(1, 5, 4, 2), np.zeros((1, 4)), np.zeros((1, 2)), p)


def test_new_rule_weight_output_plus_error_keeps_the_learnt_output():
    rng = np.random.default_rng(21)
    p = make_params(index=constant_index(0.0), new_rule_weight="output_plus_error",
                    eta_weight=0.0, eta_center=0.0, eta_width=0.0)
    bank = random_bank(p, rng, k=3)
    x, e = rng.normal(size=(1, 4)), rng.normal(size=(1, 2))
    before = network_output(bank, x, p)
    res = step(bank, x, e, p)
    assert res.change[0] == 1
    np.testing.assert_allclose(res.bank.weights[0, 3], before[0] + e[0], rtol=1e-12)


def test_experience_scale_moves_the_ratio_index():
    rng = np.random.default_rng(22)
    x, e = rng.normal(size=(1, 4)), np.full((1, 2), 0.05)
    kd = {}
    for scale in (1.0, 0.01):
        p = make_params(experience_scale=scale, eta_weight=0.0)
        bank = random_bank(p, rng, k=2)
        kd[scale] = step(bank, x, e, p).k_d[0]
        rho1 = estimation_error(np.array([2]), 100.0)[0]
        rho2 = 0.5 * float(np.sum(e * e)) / scale**2
        assert kd[scale] == pytest.approx(rho1 / (rho1 + rho2 + 1e-12), rel=1e-12)
    assert kd[0.01] < kd[1.0]


def test_weight_limit_projects_the_weights():
    rng = np.random.default_rng(23)
    p = make_params(index=constant_index(0.5), weight_limit=0.5, eta_weight=100.0)
    bank = random_bank(p, rng, k=3)
    res = step(bank, rng.normal(size=(1, 4)), np.full((1, 2), 3.0), p)
    assert np.max(np.abs(res.bank.weights)) <= 0.5
    assert np.any(np.abs(res.bank.weights[0, :3]) == 0.5)
