"""Composite learning (sot2_drake.core.fuzzy.composite) and the normalised weight rate of the
self-evolving cycle: the per-rule fit against closed-form weighted ridge regression, the
covariances following the structure, the normalised rate against the one-rule step, and the
closed loop with the residual measured by the compensator, the residual sampler
(unfiltered, realized regressors, the filtered regression), the global + local fit and the
widths of a new rule from its neighbours, the local-first cascade and the shared rate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from lockstep import step_in_lockstep

from sot2_drake.core.fuzzy.composite import (
    LOCAL_FIRST,
    CompositeSample,
    composite_update,
    local_rls_update,
)
from sot2_drake.core.fuzzy.cycle import evolving_step
from sot2_drake.core.fuzzy.inference import forward_pass
from sot2_drake.core.fuzzy.network import FuzzyParameters
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.fuzzy.sample import ResidualSampler


def ridge(z: np.ndarray, y: np.ndarray, a: np.ndarray, w0: np.ndarray, p0: float) -> np.ndarray:
    """argmin_W Σ_k a_k |y_k − Wᵀz_k|² + |W − W0|²/p0, the batch solution RLS reaches."""
    lhs = (z * a[:, None]).T @ z + np.eye(z.shape[1]) / p0
    rhs = (z * a[:, None]).T @ y + w0 / p0
    return np.linalg.solve(lhs, rhs)


def test_each_rule_reaches_its_weighted_ridge_fit():
    """Without forgetting, R rules updated on the same stream with their own firings a_jk are R
    independent weighted ridge regressions (prior W0 = the start, 1/p0), in natural units of
    the regressors (the normalisation by the scale is undone exactly)."""
    rng = np.random.default_rng(3)
    b, r, p, m, k, p0 = 2, 3, 4, 2, 300, 5.0
    scale = np.array([1.0, 2.0, 0.5, 3.0])
    w = rng.normal(size=(b, r, p * m))
    w_start = w.copy()
    covariance = np.broadcast_to(p0 * np.eye(p), (b, r, p, p)).copy()
    active = np.ones((b, r), dtype=bool)
    active[1, 2] = False
    xi = rng.normal(size=(k, b, p)) * scale
    xi[:, :, 0] = 1.0
    true = rng.normal(size=(p, m))
    targets = np.einsum("kbp,pm->kbm", xi, true) + 0.01 * rng.normal(size=(k, b, m))
    phi = rng.uniform(0.0, 1.0, size=(k, b, r))
    phi[:50, 0, 1] = 0.0  # not firing: neither updated nor forgotten
    for step in range(k):
        local_rls_update(w, covariance, active, phi[step], xi[step] / scale, targets[step], scale,
                         forgetting=1.0, trace_cap=p * p0)
    for row in range(b):
        for j in range(r):
            got = w[row, j].reshape(p, m)
            if not active[row, j]:
                np.testing.assert_array_equal(got, w_start[row, j].reshape(p, m))
                continue
            z = xi[:, row] / scale
            w0 = w_start[row, j].reshape(p, m) * scale[:, None]
            a = np.where(phi[:, row, j] >= 1e-6, phi[:, row, j], 0.0)
            expected = ridge(z, targets[:, row], a, w0, p0) / scale[:, None]
            np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-10)
            # and the covariance is the inverse of the ridge normal matrix
            np.testing.assert_allclose(
                np.linalg.inv(covariance[row, j]),
                (z * a[:, None]).T @ z + np.eye(p) / p0, rtol=1e-8, atol=1e-8)


def test_forgetting_follows_a_change_and_never_inflates_past_the_cap():
    """With λ < 1 the fit follows a change of the target, and tr P stays at or below its cap;
    with a direction the data never excites, forgetting stops at the cap (no wind-up)."""
    rng = np.random.default_rng(4)
    p, p0 = 3, 1.0
    w = np.zeros((1, 1, p))
    covariance = p0 * np.eye(p)[None, None].copy()
    active = np.ones((1, 1), dtype=bool)
    scale = np.ones(p)
    one = np.ones((1, 1))
    for step in range(4000):
        z = np.array([[1.0, rng.normal(), rng.normal()]])
        coef = np.array([1.0, 2.0, -3.0]) if step < 2000 else np.array([-1.0, 0.5, 0.7])
        local_rls_update(w, covariance, active, one, z, (z @ coef)[:, None], scale,
                         forgetting=0.99, trace_cap=p * p0)
        assert np.trace(covariance[0, 0]) <= p * p0 * (1 + 1e-12)
    np.testing.assert_allclose(w[0, 0], [-1.0, 0.5, 0.7], atol=1e-6)
    # never excited along the third direction: P stays bounded by the cap
    for _ in range(3000):
        z = np.array([[1.0, rng.normal(), 0.0]])
        local_rls_update(w, covariance, active, one, z, np.zeros((1, 1)), scale,
                         forgetting=0.99, trace_cap=p * p0)
        assert np.trace(covariance[0, 0]) <= p * p0 * (1 + 1e-12)


def base(**over) -> FuzzyParameters:
    kw = dict(n_inputs=2, n_outputs=2, initial_width=np.array([0.6, 0.6]),
              footprint=np.array([0.1, 0.1]), max_rules=4, eta_center=0.0, eta_width=0.0,
              eta_weight=0.3, kernel="numpy")
    kw.update(over)
    return FuzzyParameters(**kw)


def test_the_covariances_follow_growth_and_pruning():
    """A pruned rule's covariance leaves with it (the later rules' covariances shift down with
    their rules); a new rule starts at p0·I in its slot."""
    params = EvolvingParameters(base=base(), n_regressors=2, growth="novelty",
                                pruning="activity", prune_threshold=0.05, novelty_threshold=0.5,
                                residual_learning="local_rls", initial_covariance=7.0)
    bank = params.new_bank()
    bank.active[0, :3] = True
    bank.centers[0, :3] = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]
    activity = np.array([[0.5, 0.01, 0.5, 0.0]])  # rule 1 fell below the threshold
    covariance = np.stack([(j + 1.0) * np.eye(2) for j in range(4)])[None]
    x = np.array([[0.1, 0.1]])  # near rule 0: no growth, so the pruning runs
    fit = np.arange(16.0).reshape(1, 4, 4)
    pruned = evolving_step(bank, activity, x, np.zeros((1, 2)), np.zeros((1, 1)), params,
                           composite=CompositeSample(covariance, fit))
    assert pruned.change[0] == -1 and pruned.bank.active[0].sum() == 2
    np.testing.assert_array_equal(pruned.covariance[0, :2], [1.0 * np.eye(2), 3.0 * np.eye(2)])
    np.testing.assert_array_equal(pruned.fit[0, :2], fit[0, [0, 2]])
    np.testing.assert_array_equal(covariance[0, 1], 2.0 * np.eye(2))  # the caller's is intact
    far = np.array([[5.0, -5.0]])  # fires no rule: a new one in slot 2
    grown = evolving_step(pruned.bank, pruned.activity, far, np.zeros((1, 2)),
                          np.zeros((1, 1)), params,
                          composite=CompositeSample(pruned.covariance, pruned.fit))
    assert grown.change[0] == 1
    np.testing.assert_array_equal(grown.covariance[0, 2], 7.0 * np.eye(2))
    np.testing.assert_array_equal(grown.covariance[0, :2], pruned.covariance[0, :2])
    # the new rule's fitted part is the network's local fit at its centre
    pb = pruned.bank
    phi = forward_pass(pb.centers, pb.widths, pb.weights[:, :, :2], pb.active, pb.q, far,
                   params.base).psi[0]
    np.testing.assert_allclose(grown.fit[0, 2], phi @ pruned.fit[0], rtol=1e-12)


def test_the_normalised_rate_moves_the_output_as_one_rule_would():
    """ΔW_j = η φ_j ξ̃ σ / Σφ²: the output at the same input then changes by η |ξ̃|² σ whatever
    the rules and their firing — exactly the step of a single rule (φ ≡ 1)."""
    rng = np.random.default_rng(6)
    fb = base(footprint=np.zeros(2))
    for rate in ("normalized", "firing"):
        params = EvolvingParameters(base=fb, n_regressors=3, growth="novelty",
                                    pruning="none", novelty_threshold=0.01, weight_rate=rate)
        bank = params.new_bank()
        bank.active[0] = True
        bank.centers[0] = [[0.0, 0.0], [0.5, 0.2], [-0.3, 0.6], [0.2, -0.5]]
        bank.weights[:] = rng.normal(size=bank.weights.shape)
        activity = np.full((1, 4), 0.25)
        x = np.array([[0.1, 0.1]])
        xi = rng.normal(size=(1, 2))
        sigma = rng.normal(size=(1, 2))
        result = evolving_step(bank, activity, x, sigma, xi, params)
        xi_full = np.concatenate(([1.0], xi[0]))

        def output(b, x=x, xi_full=xi_full):
            values = np.einsum("rpm,p->rm", b.weights[0].reshape(4, 3, 2), xi_full)[None]
            return forward_pass(b.centers, b.widths, values, b.active, b.q, x, fb).y[0]

        change = output(result.bank) - output(bank)
        one_rule = fb.eta_weight * (xi_full @ xi_full) * sigma[0]
        if rate == "normalized":
            np.testing.assert_allclose(change, one_rule, rtol=1e-12)
        else:  # the shared step is smaller by Σφ² < 1 with four rules firing
            assert np.all(np.abs(change) < 0.9 * np.abs(one_rule))


def test_the_regressor_normalised_rate_moves_the_output_by_eta_sigma():
    """weight_rate "regressor_normalized": ΔW_j = η φ_j ξ̃ σ / (|ξ̃|² Σ_k φ_k²), ξ̃ = [1, ξ]
    (with weight sharing β, φ_j → β + (1 − β) φ_j in the step and in the sum). The output at
    the same input then changes by exactly η σ whatever the rules, their firing, ξ's magnitude
    or scale: the step the arm-unit rate ``learning_fraction`` bounds (docs/fuzzy.md)."""
    rng = np.random.default_rng(8)
    fb = base(footprint=np.zeros(2))
    for rules, sharing in ((1, 0.0), (4, 0.0), (4, 0.4)):
        params = EvolvingParameters(base=fb, n_regressors=3, regressor_scale=[2.0, 0.5],
                                    growth="novelty", pruning="none", novelty_threshold=0.01,
                                    weight_rate="regressor_normalized", weight_sharing=sharing)
        bank = params.new_bank()
        bank.active[0, :rules] = True
        bank.centers[0] = [[0.0, 0.0], [0.5, 0.2], [-0.3, 0.6], [0.2, -0.5]]
        bank.weights[:] = rng.normal(size=bank.weights.shape)
        x = np.array([[0.1, 0.1]])
        xi = 3.0 * rng.normal(size=(1, 2))
        sigma = rng.normal(size=(1, 2))
        result = evolving_step(bank, np.full((1, 4), 0.25), x, sigma, xi, params)
        xi_full = np.concatenate(([1.0], xi[0]))

        def output(b, x=x, xi_full=xi_full):
            values = np.einsum("rpm,p->rm", b.weights[0].reshape(4, 3, 2), xi_full)[None]
            return forward_pass(b.centers, b.widths, values, b.active, b.q, x, fb).y[0]

        change = output(result.bank) - output(bank)
        np.testing.assert_allclose(change, fb.eta_weight * sigma[0], rtol=1e-12)


def global_stream(seed: int, r: int, p: int, m: int, k: int, p0: float) -> tuple:
    """One network (B = 1) with R rules and the global slot at their start (F = 0, P = p0 I),
    and a stream of k samples: scale, fit, covariance, ξ̃ (k, 1, P), targets (k, 1, m) linear in
    ξ̃ plus noise, firings (k, 1, R)."""
    rng = np.random.default_rng(seed)
    scale = np.array([1.0, 2.0, 0.5])
    fit = np.zeros((1, r + 1, p * m))
    covariance = np.broadcast_to(p0 * np.eye(p), (1, r + 1, p, p)).copy()
    xi = rng.normal(size=(k, 1, p)) * scale
    xi[:, :, 0] = 1.0
    targets = np.einsum("kbp,pm->kbm", xi, rng.normal(size=(p, m))) + rng.normal(size=(k, 1, m))
    return scale, fit, covariance, xi, targets, rng.uniform(0.0, 1.0, size=(k, 1, r))


def test_the_global_part_is_plain_rls_and_the_rules_fit_what_it_leaves():
    """global_local_rls without forgetting: the global slot is the (unweighted) ridge fit of
    the whole stream, and each rule the weighted ridge fit of what the global left at each
    sample (target − F_0ᵀz with F_0 after its step), both in natural units."""
    r, p, m, k, p0 = 2, 3, 2, 200, 4.0
    scale, fit, covariance, xi, targets, phi = global_stream(8, r, p, m, k, p0)
    active = np.ones((1, r), dtype=bool)
    left = np.empty((k, m))
    for step in range(k):
        composite_update(fit, covariance, active, phi[step], xi[step] / scale, targets[step],
                         scale, forgetting=1.0, trace_cap=p * p0, global_forgetting=1.0)
        left[step] = targets[step, 0] - xi[step, 0] @ fit[0, r].reshape(p, m)
    z = xi[:, 0] / scale
    glob = ridge(z, targets[:, 0], np.ones(k), np.zeros((p, m)), p0) / scale[:, None]
    np.testing.assert_allclose(fit[0, r].reshape(p, m), glob, rtol=1e-8, atol=1e-10)
    for j in range(r):
        expected = ridge(z, left, phi[:, 0, j], np.zeros((p, m)), p0) / scale[:, None]
        np.testing.assert_allclose(fit[0, j].reshape(p, m), expected, rtol=1e-8, atol=1e-10)


def test_local_first_the_rules_fit_the_residual_and_the_global_part_what_they_leave():
    """local_global_rls without forgetting: each rule is the weighted ridge fit of the stream
    itself (as with local_rls, whatever the global part does), and the global slot the plain
    ridge fit of what the rules' firing-weighted prediction left at each sample (after their
    step)."""
    r, p, m, k, p0 = 3, 3, 2, 200, 4.0
    scale, fit, covariance, xi, targets, phi = global_stream(9, r, p, m, k, p0)
    active = np.array([[True, True, False]])
    left = np.empty((k, m))
    for step in range(k):
        composite_update(fit, covariance, active, phi[step], xi[step] / scale, targets[step],
                         scale, forgetting=1.0, trace_cap=p * p0, global_forgetting=1.0,
                         order=LOCAL_FIRST)
        rules = np.einsum("p,rpm->rm", xi[step, 0], fit[0, :r].reshape(r, p, m))
        left[step] = targets[step, 0] - (phi[step, 0] * active[0]) @ rules
    z = xi[:, 0] / scale
    for j in range(2):
        expected = ridge(z, targets[:, 0], phi[:, 0, j], np.zeros((p, m)), p0) / scale[:, None]
        np.testing.assert_allclose(fit[0, j].reshape(p, m), expected, rtol=1e-8, atol=1e-10)
    np.testing.assert_array_equal(fit[0, 2], 0.0)  # an inactive rule is left alone
    glob = ridge(z, left, np.ones(k), np.zeros((p, m)), p0) / scale[:, None]
    np.testing.assert_allclose(fit[0, r].reshape(p, m), glob, rtol=1e-8, atol=1e-10)


def test_fully_shared_weights_stay_one_w_through_growth_as_one_rule_moves_it():
    """weight_sharing 1: every active rule takes the one-rule step η ξ̃ σ, and a new rule
    starts from the local consequent (new_rule_weight="output"), so the W_j stay equal to the
    W of the same network held at one rule, step for step, while the bank grows."""
    rng = np.random.default_rng(12)
    fb = base(footprint=np.zeros(2), max_rules=6)
    params = {rules: EvolvingParameters(base=dataclasses.replace(fb, max_rules=rules),
                                        n_regressors=3, growth="novelty", pruning="none",
                                        novelty_threshold=0.5, weight_sharing=1.0,
                                        new_rule_weight="output", leakage=1e-3)
              for rules in (6, 1)}
    banks = {rules: (pr.new_bank(), np.zeros((1, pr.base.max_rules)))
             for rules, pr in params.items()}
    for _ in range(80):
        x = rng.uniform(-2.0, 2.0, size=(1, 2))
        sigma, xi = rng.normal(size=(1, 2)), rng.normal(size=(1, 2))
        for rules, pr in params.items():
            step = evolving_step(*banks[rules], x, sigma, xi, pr)
            banks[rules] = (step.bank, step.activity)
    many, one = banks[6][0], banks[1][0]
    assert many.active[0].sum() >= 4
    for j in np.flatnonzero(many.active[0]):
        np.testing.assert_allclose(many.weights[0, j], one.weights[0, 0], rtol=1e-12,
                                   atol=1e-14)


def test_the_global_part_follows_a_change_where_the_arm_is_not():
    """Two far-apart rules, samples only near rule 0: with local_rls the output near rule 1
    keeps what it had (0), with global_local_rls it follows the residual at once (the global
    fit is shared by every rule), while the output near rule 0 matches it either way."""
    outputs = {}
    for learning in ("local_rls", "global_local_rls"):
        params = EvolvingParameters(base=base(n_outputs=1, footprint=np.zeros(2)),
                                    growth="novelty", pruning="none",
                                    residual_learning=learning, global_forgetting=0.99)
        bank = params.new_bank()
        bank.active[0, :2] = True
        bank.centers[0, :2] = [[-3.0, 0.0], [3.0, 0.0]]
        activity = np.full((1, 4), 0.5)
        covariance, fit = params.new_covariance(), params.new_fit()
        near, far = np.array([[-3.0, 0.0]]), np.array([[3.0, 0.0]])
        for _ in range(300):
            sample = CompositeSample(covariance, fit, near, np.zeros((1, 0)),
                                     np.array([[2.0]]))
            step = evolving_step(bank, activity, near, np.zeros((1, 1)), np.zeros((1, 0)),
                                 params, composite=sample)
            covariance, fit = step.covariance, step.fit
        assert fit.shape == (1, 4 + params.global_slots, 1)
        outputs[learning] = [evolving_step(bank, activity, x, np.zeros((1, 1)),
                                           np.zeros((1, 0)), params,
                                           composite=CompositeSample(covariance, fit)).y[0, 0]
                             for x in (near, far)]
    # local: the ridge prior 1/p0 leaves 2 − 1.9994 after 300 samples; global + local: the
    # rule still holds some of what the global had not learnt yet (2.0028, 1.9999; observed)
    np.testing.assert_allclose(outputs["local_rls"], [2.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(outputs["global_local_rls"], [2.0, 2.0], atol=5e-3)


@pytest.mark.parametrize("overlap, ratio", [(0.25, 0.25 * 2 * np.sqrt(2.0)), (1.0, 1.0)])
def test_a_new_rules_widths_come_from_its_nearest_neighbour(overlap, ratio):
    """width_overlap κ: θ = θ_M · min(1, κ δ), δ = ‖(x − c_nearest)/θ_M‖ (here 2√2)."""
    params = EvolvingParameters(base=base(), growth="novelty", pruning="none",
                                width_overlap=overlap)
    bank = params.new_bank()
    bank.active[0, :2] = True
    bank.centers[0, :2] = [[0.0, 0.0], [-5.0, 5.0]]
    x = np.array([[1.2, 1.2]])  # 2 θ_M from rule 0 along each input: upper firing 0.05
    grown = evolving_step(bank, np.full((1, 4), 0.5), x, np.zeros((1, 2)), np.zeros((1, 0)),
                          params)
    assert grown.change[0] == 1
    np.testing.assert_allclose(grown.bank.widths[0, 2], 0.6 * ratio, rtol=1e-12)


@pytest.mark.parametrize("option, value, message", [
    ("residual_learning", "rls", "residual_learning must be one of"),
    ("global_forgetting", 0.0, "global_forgetting must be in"),
    ("width_overlap", -0.5, "width_overlap must be"),
    ("weight_rate", "fast", "weight_rate must be one of"),
    ("forgetting", 0.0, "forgetting must be in"),
    ("initial_covariance", -1.0, "initial_covariance must be"),
    ("residual_regressors", "measured", "residual_regressors must be one of"),
    ("residual_filter", -0.01, "residual_filter must be"),
])
def test_bad_options_name_themselves(option, value, message):
    with pytest.raises(ValueError, match=message):
        EvolvingParameters(base=base(), **{option: value})


@pytest.mark.parametrize("option, value, message", [
    ("residual_regressors", "measured", "residual_regressors must be one of"),
    ("residual_filter", -0.01, "residual_filter must be"),
    ("residual_filter", "fast", "residual_filter must be"),
    ("global_forgetting", "slow", "global_forgetting must be a number"),
    ("width_overlap", None, None),
])
def test_bad_config_options_name_themselves(option, value, message):
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig

    if message is None:  # unset: the preset's value
        FuzzyConfig(residual_learning="local_rls", **{option: value}).check()
        return
    with pytest.raises(ValueError, match=message):
        FuzzyConfig(residual_learning="local_rls", **{option: value}).check()


def test_width_overlap_needs_the_preset_width():
    with pytest.raises(ValueError, match="width_overlap .* new_rule_width"):
        EvolvingParameters(base=base(new_rule_width="newest"), width_overlap=0.5)


def linear_model(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray):
    """An inverse dynamics linear in (q, q̇, q̈): M q̈ + D q̇ + K q."""
    return lambda q, v, a: mass @ a + damping @ v + stiffness @ q


def drive(sampler: ResidualSampler, xs: np.ndarray, applied: np.ndarray, model, realized=None):
    """The sampler's samples over a run of states ``xs`` (inputs: q, regressors: q̇)."""
    memory, samples = sampler.initial(), []
    for x, tau in zip(xs, applied, strict=True):
        memory, sample = sampler.step(memory, x, x[:3], x[3:], tau, model, realized)
        samples.append(sample)
    return samples


def test_the_unfiltered_sample_is_the_last_period():
    """τ = 0: r̂ = τ_applied − model(q, q̇_mid, Δq̇/h) with q of the period's start, and the
    inputs of the period's start; ``realized``: the regressors of the motion (q, q̇_mid, Δq̇/h)."""
    rng = np.random.default_rng(3)
    h, xs, applied = 0.001, rng.normal(size=(6, 6)), rng.normal(size=(6, 3))
    model = linear_model(*rng.normal(size=(3, 3, 3)))
    motion = []
    for mode in ("reference", "realized"):
        samples = drive(ResidualSampler(3, 3, 3, h, mode), xs, applied, model,
                        lambda q, v, a: (motion.append((q, v, a)), np.concatenate((a, v)))[1])
        assert samples[0] is None
        for k in range(1, 6):
            q, v, a = xs[k - 1, :3], 0.5 * (xs[k, 3:] + xs[k - 1, 3:]), (
                xs[k, 3:] - xs[k - 1, 3:]) / h
            inputs, xi, target = samples[k]
            np.testing.assert_array_equal(inputs, xs[k - 1, :3])
            np.testing.assert_array_equal(target, applied[k] - model(q, v, a))
            np.testing.assert_array_equal(xi, xs[k - 1, 3:] if mode == "reference"
                                          else np.concatenate((a, v)))
    assert len(motion) == 5


def test_the_filter_is_two_first_order_stages_on_every_quantity():
    """τ > 0: each of q, q̇_mid, Δq̇/h, τ_applied, the inputs and ξ passes the same two stages
    y ← y + α(u − y), α = h/(τ + h), started at the first input; r̂_f = L[τ] − model(L[q],
    L[q̇], L[q̈]). With a model and a plant both linear the filtered target is the filtered true
    residual (the filter commutes with a constant fit), to round-off."""
    rng = np.random.default_rng(4)
    h, tau = 0.001, 0.02
    alpha = h / (tau + h)
    steps = 400
    t = h * np.arange(steps)
    q = np.stack([np.sin(t), np.cos(2 * t), 0.3 * t], axis=1)
    v = np.stack([np.cos(t), -2 * np.sin(2 * t), 0.3 + 0 * t], axis=1) + rng.normal(
        scale=0.01, size=(steps, 3))  # a noisy velocity
    xs = np.hstack([q, v])
    true_m, true_d = np.diag([2.0, 1.5, 1.0]), rng.normal(size=(3, 3))
    model_m, model_d, model_k = 0.7 * true_m, 0.5 * true_d, rng.normal(size=(3, 3))
    truth = linear_model(true_m, true_d, model_k)  # the same K: the residual is ΔM q̈ + ΔD q̇
    # τ_applied over period k (between states k − 1 and k) from the true dynamics of that period
    applied = np.zeros((steps, 3))
    for k in range(1, steps):
        applied[k] = truth(q[k - 1], 0.5 * (v[k] + v[k - 1]), (v[k] - v[k - 1]) / h)
    samples = drive(ResidualSampler(3, 3, 3, h, "reference", tau), xs, applied,
                    linear_model(model_m, model_d, model_k))
    first = second = None
    for k in range(1, steps):
        u = np.concatenate((q[k - 1], 0.5 * (v[k] + v[k - 1]), (v[k] - v[k - 1]) / h, applied[k],
                            q[k - 1], v[k - 1]))
        if first is None:
            first = second = u
        else:
            first = first + alpha * (u - first)
            second = second + alpha * (first - second)
        inputs, xi, target = samples[k]
        np.testing.assert_allclose(inputs, second[12:15], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(xi, second[15:], rtol=1e-12, atol=1e-12)
        residual = (true_m - model_m) @ second[6:9] + (true_d - model_d) @ second[3:6]
        np.testing.assert_allclose(target, residual, rtol=1e-9, atol=1e-9)

    # the filtered acceleration's noise: the same sampler on the velocity noise alone
    noise = np.hstack([np.zeros((steps, 3)), v - np.stack(
        [np.cos(t), -2 * np.sin(2 * t), 0.3 + 0 * t], axis=1)])
    zero = lambda q, v, a: a  # noqa: E731  (the target is −L[Δq̇/h])
    filtered = np.array([-s[2] for s in drive(ResidualSampler(3, 3, 3, h, "reference", tau), noise,
                                              np.zeros((steps, 3)), zero)[100:]])
    raw = np.diff(noise[:, 3:], axis=0) / h
    assert np.std(filtered) < 0.02 * np.std(raw)  # measured 0.0106 (14 rad/s² → 0.15)


def test_the_compensator_regresses_on_the_realized_motion():
    """With ``residual_regressors: realized`` the compensator's sample holds ξ of the motion
    as if it were the reference: for the default regressors [q̈_r, q̇_r] that is [Δq̇/h, q̇_mid]."""
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig

    system, _ = light_model_compensator(FuzzyConfig(
        residual_learning="local_rls", residual_regressors="realized", residual_filter=0.005))
    rng = np.random.default_rng(5)
    q, qd, a = rng.normal(size=(3, 3))
    np.testing.assert_allclose(system.input_map.realized(q, qd, a)[0], np.concatenate((a, qd)),
                               rtol=1e-15, atol=1e-15)
    context = system.CreateDefaultContext()
    assert system._sampler.filter_time == 0.005
    assert system.learning_part(context, "sample").size == system._sampler.size


def test_the_compensator_fits_the_residual_it_measures():
    """The adapter measures r̂ = τ_applied − model(q, q̇_mid, Δq̇/h) over each period (q of the
    period's start, q̇_mid the mean of its two velocities) and hands it, with the inputs of the
    period's start, to the core cycle: step for step the core's result, bank and covariances."""
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig
    from sot2_drake.scenario.schema import scenario_from_text
    from sot2_drake.systems.compensator import FuzzyCompensator

    scenario = scenario_from_text("controller_model: {mass_scale: 0.7}\n")
    model = scenario.controller_model.model(scenario.arm.recipe(scenario.base_directory))
    arm = model.arm_model()
    config = FuzzyConfig(residual_learning="local_rls", residual_regressors="reference",
                         residual_filter=0.0, max_rules=5)
    params, structure = config.parameters(3, type2=True, effort_limits=np.full(3, 2000.0))
    v = config.resolved()
    h = 0.001
    system = FuzzyCompensator(3, params, h, structure, inputs=v["inputs"],
                              regressors=v["consequent_inputs"],
                              learning_signal=v["learning_signal"],
                              surface_gain=np.array([5.0, 4.0, 3.0]), residual_model=arm)
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(8)
    bank, activity, covariance = params.new_bank(), np.zeros((1, 5)), params.new_covariance()
    fit = np.zeros_like(bank.weights)
    before = None
    for cycle in range(30):
        x, x_d, a_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
        tau = rng.normal(scale=20.0, size=3)
        for name, value in (("estimated_state", x), ("desired_state", x_d),
                            ("desired_acceleration", a_d), ("commanded_torque", tau)):
            system.GetInputPort(name).FixValue(context, value)
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
        sample = CompositeSample(covariance, fit)
        if before is not None:
            xb, x_db, a_db = before
            target = tau - arm.inverse_dynamics(xb[:3], 0.5 * (xb[3:] + x[3:]),
                                                (x[3:] - xb[3:]) / h)
            features, _ = system.network_input(xb, x_db, a_db)
            sample = CompositeSample(covariance, fit, features,
                                     system.regressor_input(xb, x_db, a_db), target)
        features, signal = system.network_input(x, x_d, a_d)
        expected = evolving_step(bank, activity, features, signal,
                                 system.regressor_input(x, x_d, a_d), params, composite=sample)
        # each side fed its own state back for cycle + 1 periods (tests/roundoff.py); the
        # fitted consequents enter y beside the bank's, on their own scale
        from roundoff import cycle_bounds, within

        xi = system.regressor_input(x, x_d, a_d)
        banks, ys = cycle_bounds([bank, expected.bank], features, signal, xi, cycle + 1)
        fitted = max(1.0, float(np.abs(fit).max()), float(np.abs(expected.fit).max()))
        bank, activity = expected.bank, expected.activity
        covariance, fit = expected.covariance, expected.fit
        before = (x, x_d, a_d)
        within(system.rule_bank(context).weights, bank.weights, banks, "weights")
        within(system.GetOutputPort("compensation").Eval(context), expected.y[0],
               ys + banks * fitted * (1.0 + np.abs(xi).sum()), "y")
    assert bank.num_rules[0] > 1
    assert not np.allclose(covariance, params.new_covariance())  # the fit ran
    assert np.abs(fit).max() > 0


def test_residual_learning_needs_the_model():
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig
    from sot2_drake.systems.compensator import FuzzyCompensator

    config = FuzzyConfig(residual_learning="local_rls")
    params, structure = config.parameters(3, type2=True, effort_limits=np.full(3, 2000.0))
    v = config.resolved()
    with pytest.raises(ValueError, match="needs the controller's 3-joint model"):
        FuzzyCompensator(3, params, 0.001, structure, inputs=v["inputs"],
                         regressors=v["consequent_inputs"], learning_signal=v["learning_signal"],
                         surface_gain=np.ones(3))


@pytest.mark.parametrize("structure", ["whole_arm", "per_joint"])
@pytest.mark.parametrize("mode, tau", [("reference", 0.0), ("realized", 0.0),
                                       ("reference", 0.01), ("realized", 0.01)])
def test_the_compiled_sampler_is_the_numpy_sampler(structure, mode, tau):
    """The sampler's compiled period (sample_kernel) against its NumPy reference,
    period for period from an empty memory, with periods without an applied torque: the same
    memory and the same samples (the realized regressors a sequential sum: to round-off)."""
    from sot2_drake.core.fuzzy import sample_kernel
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig

    if not sample_kernel.AVAILABLE:
        pytest.skip("numba is not installed")
    system, arm = light_model_compensator(FuzzyConfig(
        structure=structure, inputs=["q", "q_dot"], initial_width=[0.5, 1.0],
        consequent_inputs=["q_ddot_r", "q_dot_r", "q"], residual_regressors=mode,
        residual_filter=tau))
    compiled = system._sampler
    assert compiled.compiled
    reference = ResidualSampler(3, compiled.width, compiled.regressors, 0.001, mode, tau)
    rng = np.random.default_rng(21)
    memory = {"compiled": compiled.initial(), "numpy": reference.initial()}
    samples, previous = 0, reference.initial()
    for k in range(40):
        x, x_d, a_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
        features, _ = system.network_input(x, x_d, a_d)
        xi = system.regressor_input(x, x_d, a_d)
        applied = None if k in (3, 17) else rng.normal(scale=20.0, size=3)
        out = {}
        for name, sampler in (("compiled", compiled), ("numpy", reference)):
            memory[name], out[name] = sampler.step(memory[name], x, features, xi, applied,
                                                   arm.inverse_dynamics,
                                                   system.input_map.realized)
        # the memory: copies and a first-order filter (3 roundings of the entries it blends);
        # the samples: the model's torque (recursive Newton-Euler, 32 per body + 32, as in
        # tests/test_inverse_dynamics_kernel.py) and the realized regressors' sums, each on its
        # block's scale (tests/roundoff.py)
        from roundoff import EPS, block_bound, within

        within(memory["compiled"], memory["numpy"],
               4 * EPS * (np.abs(memory["numpy"]) + np.abs(previous)), "memory")
        assert (out["compiled"] is None) == (out["numpy"] is None)
        if out["numpy"] is not None:
            samples += 1
            for mine, oracle in zip(out["compiled"], out["numpy"], strict=True):
                within(np.reshape(mine, -1), np.reshape(oracle, -1),
                       block_bound([oracle, 1.0, *(applied if applied is not None else [])],
                                   160), "sample")
        previous = memory["numpy"]
    assert samples >= 35


def light_model_compensator(config):
    """The paper arm's compensator of ``config`` (3 joints, Λ = [5, 4, 3], h = 1 ms) whose
    residual model believes every link 30 % lighter, and that model."""
    from sot2_drake.scenario.schema import scenario_from_text
    from sot2_drake.systems.compensator import FuzzyCompensator

    scenario = scenario_from_text("controller_model: {mass_scale: 0.7}\n")
    arm = scenario.controller_model.model(scenario.arm.recipe(scenario.base_directory)).arm_model()
    params, structure = config.parameters(3, type2=True, effort_limits=np.full(3, 2000.0))
    v = config.resolved()
    system = FuzzyCompensator(3, params, 0.001, structure, inputs=v["inputs"],
                              regressors=v["consequent_inputs"],
                              learning_signal=v["learning_signal"],
                              surface_gain=np.array([5.0, 4.0, 3.0]), residual_model=arm)
    return system, arm


@pytest.mark.parametrize("config", [
    {},  # the defaults: local_global_rls, realized regressors, filtered
    {"residual_learning": "global_local_rls", "residual_regressors": "reference",
     "residual_filter": 0.0},
    {"residual_learning": "local_rls", "structure": "per_joint"},
    {"residual_learning": "none", "max_rules": 4},
    {"residual_learning": "none", "structure": "per_joint", "consequent_inputs": []},
    {"consequent_inputs": []},  # P = 1 with the residual fit
    {"residual_learning": "none", "type_reducer": "karnik_mendel"},  # KM sees every slot
    {"type_reducer": "nie_tan", "learning_signal": "error", "weight_sharing": 0.0},
])
def test_the_whole_period_in_one_compiled_call_is_the_step_by_step_path(config):
    """The fused period (core/period_kernel.py) against the adapter calling each step
    itself: the same learning memory, output, rule counts and k_d, bit for bit, through growth,
    a saturated torque and a cut-off one (frozen adaptation)."""
    from sot2_drake.core.fuzzy import period_kernel
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig
    from sot2_drake.systems.compensator import FuzzyCompensator

    if not period_kernel.AVAILABLE:
        pytest.skip("numba is not installed")
    fuzzy = FuzzyConfig(max_rules=config.pop("max_rules", 8), **config)
    arm = light_model_compensator(FuzzyConfig())[1]
    params, structure = fuzzy.parameters(3, type2=True, effort_limits=np.full(3, 2000.0))
    v = fuzzy.resolved()

    def compensator() -> FuzzyCompensator:
        return FuzzyCompensator(3, params, 0.001, structure, inputs=v["inputs"],
                                regressors=v["consequent_inputs"],
                                learning_signal=v["learning_signal"],
                                surface_gain=np.array([5.0, 4.0, 3.0]),
                                effort_limits=np.full(3, 2000.0),
                                residual_model=arm if params.residual_learning != "none"
                                else None)

    fused, stepwise = compensator(), compensator()
    assert fused._compiled
    stepwise._period = stepwise._step_period()  # each step called by the adapter itself
    contexts = [system.CreateDefaultContext() for system in (fused, stepwise)]
    rng = np.random.default_rng(11)
    for period in range(60):
        x, x_d, a_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
        tau = rng.normal(scale=20.0, size=3)
        if period in (20, 21):
            tau[1] = 2500.0  # saturated: adaptation frozen
        if period in (30, 31, 32):
            tau[:] = 0.0  # cut off while compensating: frozen
        values = step_in_lockstep((fused, stepwise), contexts, {
            "estimated_state": x, "desired_state": x_d, "desired_acceleration": a_d,
            "commanded_torque": tau})
        for got, expected in zip(*values, strict=True):
            np.testing.assert_array_equal(got, expected)
    assert fused.rule_bank(contexts[0]).num_rules.max() > 1  # the structure grew


def test_a_model_the_compiled_dynamics_cannot_read_runs_step_by_step():
    """A residual model without the compiled tree (here: taken away) keeps the step-by-step
    period, with Drake's inverse dynamics: the same memory as the fused period to round-off."""
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig

    fused, arm = light_model_compensator(FuzzyConfig(max_rules=6))
    tree, arm.tree = arm.tree, None
    try:
        from sot2_drake.systems.compensator import FuzzyCompensator

        params, structure = FuzzyConfig(max_rules=6).parameters(3, type2=True,
                                                                 effort_limits=np.full(3, 2000.0))
        v = FuzzyConfig(max_rules=6).resolved()
        drake_side = FuzzyCompensator(3, params, 0.001, structure, inputs=v["inputs"],
                                      regressors=v["consequent_inputs"],
                                      learning_signal=v["learning_signal"],
                                      surface_gain=np.array([5.0, 4.0, 3.0]), residual_model=arm)
        assert not drake_side._compiled
        contexts = [system.CreateDefaultContext() for system in (fused, drake_side)]
        rng = np.random.default_rng(4)
        from roundoff import block_bound, within

        for period in range(30):
            x, x_d, a_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
            tau = rng.normal(scale=20.0, size=3)
            (memory, *_), (drake_memory, *_) = step_in_lockstep(
                (fused, drake_side), contexts, {
                    "estimated_state": x, "desired_state": x_d, "desired_acceleration": a_d,
                    "commanded_torque": tau})
            # the two models' torques (32 per body + 32 operations, tests/roundoff.py) enter
            # the fit each side feeds back: period + 1 periods of round-off on the block
            within(memory, drake_memory, block_bound(drake_memory, 160, period + 1), "memory")
    finally:
        arm.tree = tree


def test_learning_parts_are_named_and_sized():
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig

    system, _ = light_model_compensator(FuzzyConfig(max_rules=5))
    assert system.learning_parts == ("bank", "activity", "output", "index", "num_rules",
                                     "covariance", "fit", "sample")
    context = system.CreateDefaultContext()
    activity = np.linspace(0.1, 0.5, 5)
    system.set_learning_part(context, "activity", activity)
    np.testing.assert_array_equal(system.learning_part(context, "activity"), activity)
    with pytest.raises(ValueError, match="unknown learning part 'weights'"):
        system.learning_part(context, "weights")
    with pytest.raises(ValueError, match="'activity' has 5 entries, got 4"):
        system.set_learning_part(context, "activity", np.zeros(4))


def test_the_period_call_the_bench_times_is_the_update():
    """``period_call`` (the compiled period alone, for the bench) writes what the update does,
    and leaves the context alone; it is None where the period runs step by step."""
    from sot2_drake.scenario.fuzzy_config import FuzzyConfig

    system, _ = light_model_compensator(FuzzyConfig(max_rules=6))
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(9)
    for _ in range(3):  # a sampler that has seen periods: the call fits a sample
        for name, size, scale in (("estimated_state", 6, 1.0), ("desired_state", 6, 1.0),
                                  ("desired_acceleration", 3, 1.0), ("commanded_torque", 3, 20.0)):
            system.GetInputPort(name).FixValue(context, rng.normal(scale=scale, size=size))
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
    before = np.array(context.get_discrete_state(0).get_value())
    after = system.period_call(context)()
    np.testing.assert_array_equal(context.get_discrete_state(0).get_value(), before)
    np.testing.assert_array_equal(
        after, system.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).value())
    numpy_path, _ = light_model_compensator(FuzzyConfig(max_rules=6, kernel="numpy"))
    assert numpy_path.period_call(numpy_path.CreateDefaultContext()) is None
