"""The compiled self-evolving cycle (sot2_drake.core.fuzzy.cycle_kernel) against its NumPy
reference (evolving_step_packed with kernel="numpy")."""

from __future__ import annotations

import dataclasses
import itertools
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from roundoff import assert_equal, cycle_bounds, within

from sot2_drake.core.fuzzy import cycle, cycle_kernel
from sot2_drake.core.fuzzy.composite import RESIDUAL_LEARNING
from sot2_drake.core.fuzzy.cycle import evolving_step_packed
from sot2_drake.core.fuzzy.network import (
    FuzzyParameters,
    PackedEvolvingResult,
    RuleBank,
    kernel_unsupported_reason,
)
from sot2_drake.core.fuzzy.options import LEAKAGE_MODIFICATIONS, WEIGHT_RATES, EvolvingParameters

# Tolerances: tests/roundoff.py (round-off of the cycle's sums times its operands' scale, times
# the cycles each side fed back); the structure (changes, counts, active slots) is exact.

needs_numba = pytest.mark.skipif(not cycle_kernel.AVAILABLE,
                                 reason="numba is not installed")

# Every option combination the kernel implements: reducer, growth, pruning, new rule's
# consequent, growth at capacity.
OPTIONS = list(itertools.product(
    ("q_factor", "nie_tan", "karnik_mendel"), ("index", "novelty"), ("index", "activity", "none"),
    ("error", "output_plus_error", "output"), ("skip", "replace_least_active"),
))


def pair(evolving: dict, **base) -> tuple[EvolvingParameters, EvolvingParameters]:
    """The same configuration on the NumPy path and on the kernel."""
    ref = EvolvingParameters(base=FuzzyParameters(kernel="numpy", **base), **evolving)
    return ref, dataclasses.replace(ref, base=dataclasses.replace(ref.base, kernel="numba"))


def random_config(rng: np.random.Generator, batch: int, options, p: int):
    reducer, growth, pruning, weight, capacity = options
    d = int(rng.integers(1, 6))
    m = int(rng.integers(1, 4))
    theta = rng.uniform(0.5, 2.0, size=d)
    footprint = 0.0 if rng.random() < 0.25 else theta * rng.uniform(0.0, 0.4, size=d)
    base = dict(
        n_inputs=d, n_outputs=m, initial_width=theta, footprint=footprint, batch=batch,
        max_rules=int(rng.integers(1, 7)), type_reducer=reducer,
        index=str(rng.choice(["ratio", "literal"])),
        new_rule_width=str(rng.choice(["preset", "newest"])), at_capacity=capacity,
        q=float(rng.uniform()), alpha_grow=float(rng.uniform(0.1, 0.4)),
        alpha_prune=float(rng.uniform(0.6, 0.9)),
        eta_center=float(10 ** rng.uniform(-4, -1.5)),
        eta_width=float(10 ** rng.uniform(-4, -1.5)),
        eta_weight=float(10 ** rng.uniform(-3, -0.5)),
        experience_scale=float(rng.choice([1.0, 0.3])),
        epsilon=float(rng.choice([1e-12, 1e-3])),
    )
    limit = np.where(rng.random(m) < 0.3, np.inf, rng.uniform(0.5, 3.0, size=m))
    evolving = dict(
        n_regressors=p, regressor_scale=rng.uniform(0.5, 3.0, size=p - 1),
        growth=growth, pruning=pruning, new_rule_weight=weight,
        novelty_threshold=float(rng.uniform(0.1, 0.6)),
        activity_window=int(rng.integers(1, 30)), prune_threshold=float(rng.uniform(0.01, 0.3)),
        leakage=float(rng.choice([0.0, 10 ** rng.uniform(-4, -1)])),
        leakage_modification=str(rng.choice(LEAKAGE_MODIFICATIONS)),
        weight_limit=limit if rng.random() < 0.6 else np.inf,
        dead_zone=float(rng.choice([0.0, 0.0, 0.05])),
    )
    return pair(evolving, **base)


def random_state(params: EvolvingParameters, rng: np.random.Generator):
    """A compacted bank with a random number of rules per network, its activity, its cycle."""
    base = params.base
    b, r, d, pm = base.batch, base.max_rules, base.n_inputs, params.weight_width
    bank = params.new_bank()
    activity = np.zeros((b, r))
    for i in range(b):
        k = int(rng.integers(0, r + 1))
        bank.active[i, :k] = True
        bank.centers[i, :k] = rng.normal(size=(k, d))
        bank.widths[i, :k] = base.width_floor + rng.uniform(0.2, 1.5, size=(k, d))
        bank.weights[i, :k] = rng.normal(size=(k, pm))
        activity[i, :k] = rng.uniform(0.0, 0.5, size=k)
    bank.q[:] = rng.uniform(size=b)
    bank.cycle = int(rng.choice([0, 1, 2, 3, int(rng.integers(4, 50)),
                                 int(rng.integers(50, 5000))]))
    return bank.pack(), activity.reshape(-1)


def random_input(params: EvolvingParameters, rng: np.random.Generator, far: bool = False):
    base = params.base
    b = base.batch
    x = rng.normal(scale=1.5, size=(b, base.n_inputs))
    if far:  # > 40 widths away: every firing underflows, the shifted normalisation is used
        x[int(rng.integers(b))] += 200.0 * rng.choice([-1.0, 1.0], size=base.n_inputs)
    sigma = rng.normal(scale=10 ** rng.uniform(-2.5, 0.5), size=(b, base.n_outputs))
    xi = rng.normal(size=(b, params.n_regressors - 1))
    return x, sigma, xi


def bounds(params: EvolvingParameters, vectors, x, sigma, xi, cycles: int = 1):
    """roundoff.cycle_bounds of the banks in ``vectors`` (packed): (bank, y)."""
    base = params.base
    banks = [RuleBank.unpack(v, base.batch, base.max_rules, base.n_inputs, params.weight_width)
             for v in vectors]
    return cycle_bounds(banks, x, sigma, xi, cycles)


def assert_same(ref: PackedEvolvingResult, got: PackedEvolvingResult,
                params: EvolvingParameters, bound: tuple[float, float]) -> None:
    """Same structure exactly, same numbers to round-off: ``bound`` = (bank, activity and
    index; y) from :func:`bounds`."""
    assert isinstance(got, PackedEvolvingResult)
    base = params.base
    b, r = base.batch, base.max_rules
    assert_equal(got.change, ref.change)
    assert got.change.dtype == np.int8
    assert_equal(got.num_rules, ref.num_rules)
    assert got.num_rules.dtype == float
    active = slice(2 * b * r * base.n_inputs + b * r * params.weight_width, None)
    assert_equal(got.vector[active][: b * r], ref.vector[active][: b * r])
    assert_equal(got.vector[-1], ref.vector[-1])  # the cycle
    within(got.k_d, ref.k_d, bound[0], "k_d")
    within(got.vector, ref.vector, bound[0], "vector")
    within(got.activity, ref.activity, bound[0], "activity")
    within(got.y, ref.y, bound[1], "y")


def run_pair(ref_p, ker_p, vector, activity, x, sigma, xi, frozen, ref=None, copies=None):
    """One cycle on both paths from the same state, checking that no input is modified and
    nothing returned shares memory with them. ``ref``: the reference's result from these very
    inputs when the caller has it already (NumPy's cycle is deterministic: the same result),
    with ``copies`` of the inputs taken before it ran."""
    inputs = (vector, activity, x, sigma, xi)
    if ref is None:
        copies = [a.copy() for a in inputs]
        ref = evolving_step_packed(vector, activity, x, sigma, xi, ref_p, frozen)
    got = evolving_step_packed(vector, activity, x, sigma, xi, ker_p, frozen)
    for a, c in zip(inputs, copies, strict=True):
        assert_equal(a, c)
    for out in (got.vector, got.activity, got.y, got.k_d, got.num_rules):
        assert not any(np.shares_memory(out, a) for a in inputs)
    assert_same(ref, got, ref_p, bounds(ref_p, (vector, ref.vector), x, sigma, xi))
    return ref, got


# ------------------------------------------------------------------------------------------
# Equivalence with the NumPy reference
# ------------------------------------------------------------------------------------------


@needs_numba
@pytest.mark.parametrize("batch", [1, 3])
def test_long_random_runs_match_numpy(batch):
    """Every option combination with P = 1 and P = 3, 40 cycles each: growth, pruning, growth
    at capacity, frozen cycles, dead zone, leakage, bounded weights, far-away inputs."""
    rng = np.random.default_rng(500 + batch)
    events = dict.fromkeys(("grow", "prune", "replace", "full_skip", "first", "frozen", "far",
                            "dead", "leak", "bounded", "clipped"), 0)
    flips = cycles = 0  # self-fed cycles whose decision flipped on round-off, all cycles
    for options, p in itertools.product(OPTIONS, (1, 3)):
        ref_p, ker_p = random_config(rng, batch, options, p)
        vec_ref, act_ref = random_state(ref_p, rng)
        vec_ker, act_ker = vec_ref.copy(), act_ref.copy()
        r = ref_p.base.max_rules
        fed = 0  # cycles each side has fed its own output back since they last agreed
        for t in range(40):
            cycles += 1
            far = rng.random() < 0.05
            frozen = bool(rng.random() < 0.15)
            x, sigma, xi = random_input(ref_p, rng, far)
            rules = RuleBank.unpack(vec_ref, batch, r, ref_p.base.n_inputs,
                                    ref_p.weight_width).num_rules
            try:
                copies = [a.copy() for a in (vec_ref, act_ref, x, sigma, xi)]
                ref = evolving_step_packed(vec_ref, act_ref, x, sigma, xi, ref_p, frozen)
                got = evolving_step_packed(vec_ker, act_ker, x, sigma, xi, ker_p, frozen)
                try:  # each side from its own state: t + 1 cycles of round-off
                    assert_same(ref, got, ref_p, bounds(ref_p, (vec_ref, ref.vector), x, sigma,
                                                        xi, cycles=fed + 1))
                    fed += 1
                except AssertionError:
                    if np.array_equal(got.change, ref.change):
                        raise
                    flips, fed = flips + 1, 0  # a decision at its threshold: resynchronise
                # the kernel from the reference's own state (no accumulated round-off)
                run_pair(ref_p, ker_p, vec_ref, act_ref, x, sigma, xi, frozen, ref, copies)
            except AssertionError as err:
                raise AssertionError(f"options {options}, P {p}, cycle {t}: {err}") from None
            grew = (ref.change > 0) & (rules > 0)
            events["grow"] += int(np.sum(grew & (rules < r)))
            events["replace"] += int(np.sum(grew & (rules == r)))
            events["prune"] += int(np.sum(ref.change < 0))
            events["full_skip"] += int(np.sum((rules == r) & (ref.change == 0)) * (
                ref_p.base.at_capacity == "skip"))  # cycles at capacity with skip
            events["first"] += int(np.sum(rules == 0))
            events["frozen"] += int(frozen)
            events["far"] += int(far)
            events["dead"] += int(np.abs(sigma).max() < ref_p.dead_zone)
            events["leak"] += int(ref_p.leakage > 0)
            bound = ref_p._cache["bound"]
            if ref_p._cache["bounded"]:
                events["bounded"] += 1
                w = RuleBank.unpack(ref.vector, batch, r, ref_p.base.n_inputs,
                                    ref_p.weight_width).weights
                events["clipped"] += int(np.any(np.abs(w) == bound))
            vec_ref, act_ref = ref.vector, ref.activity
            vec_ker, act_ker = (got.vector, got.activity) if fed else (vec_ref, act_ref)
    assert min(events.values()) >= 10, events
    assert flips <= cycles // 500, (flips, cycles)  # observed 0 of 8640 (each batch)


@needs_numba
@pytest.mark.parametrize(("d", "m", "p", "r", "active"), [(3, 3, 7, 10, 10), (3, 3, 7, 40, 40),
                                                           (7, 7, 15, 50, 50), (4, 1, 1, 10, 3)])
def test_compensator_sized_networks(d, m, p, r, active):
    """The shapes of the cost targets (d=3, m=3, P=7 with 10/40 rules; d=7, m=7, P=15 with
    50 rules) and a per-joint one, type-1 and type-2, 60 cycles from a bank with rules."""
    rng = np.random.default_rng(d * 100 + r)
    for footprint, reducer in itertools.product((0.0, 0.2),
                                                ("q_factor", "nie_tan", "karnik_mendel")):
        ref_p, ker_p = pair(
            dict(n_regressors=p, growth="novelty", pruning="activity",
                 new_rule_weight="output", leakage=1e-4, weight_limit=20.0,
                 activity_window=40, prune_threshold=0.02),
            n_inputs=d, n_outputs=m, initial_width=1.0, footprint=footprint, max_rules=r,
            type_reducer=reducer, eta_center=0.02, eta_width=0.02, eta_weight=0.05,
            at_capacity="replace_least_active")
        bank = ref_p.new_bank()
        bank.active[0, :active] = True
        bank.centers[0, :active] = rng.normal(scale=1.5, size=(active, d))
        bank.widths[0, :active] = 1.0
        bank.weights[0, :active] = rng.normal(size=(active, p * m))
        vector, activity = bank.pack(), np.full(r, 1.0 / active) * bank.active[0]
        changes = []
        for _ in range(60):
            x, sigma, xi = random_input(ref_p, rng)
            ref, _ = run_pair(ref_p, ker_p, vector, activity, x, sigma, xi, False)
            vector, activity = ref.vector, ref.activity
            changes.append(int(ref.change[0]))
        assert any(changes), changes  # the structure changed at least once


@needs_numba
@pytest.mark.parametrize("capacity", ["skip", "replace_least_active"])
@pytest.mark.parametrize("pruning", ["index", "activity"])
def test_growth_at_capacity(capacity, pruning):
    """A novel input with every slot taken: skipped (no change), or the least active rule
    (by the activity average, or by φ for index pruning) replaced by one centred there."""
    ref_p, ker_p = pair(dict(growth="novelty", pruning=pruning, new_rule_weight="error"),
                        n_inputs=2, n_outputs=1, initial_width=0.5, footprint=0.1,
                        max_rules=3, at_capacity=capacity)
    bank = ref_p.new_bank()
    bank.active[0] = True
    bank.centers[0] = [[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0]]
    bank.cycle = 100
    activity = np.array([0.5, 0.4, 0.1])
    x = np.array([[-0.7, 3.0]])  # far from every rule; closest to rule 2, farthest from 1
    ref, got = run_pair(ref_p, ker_p, bank.pack(), activity, x, np.full((1, 1), 0.2),
                        np.zeros((1, 0)), False)
    new = RuleBank.unpack(got.vector, 1, 3, 2, 1)
    assert got.num_rules.tolist() == [3.0]
    if capacity == "skip":
        assert got.change.tolist() == [0]
        np.testing.assert_array_equal(new.centers, bank.centers)
    else:
        assert got.change.tolist() == [1]
        kept = [[0.0, 0.0], [1.0, 0.0]] if pruning == "activity" else [[0.0, 0.0], [-1.0, 0.0]]
        np.testing.assert_allclose(new.centers[0, :2], kept, atol=1e-3)
        np.testing.assert_array_equal(new.centers[0, 2], x[0])  # the new rule, not learnt yet


@needs_numba
def test_frozen_cycles_create_only_the_first_rule():
    ref_p, ker_p = pair(dict(n_regressors=3, growth="novelty", pruning="activity",
                             new_rule_weight="output_plus_error"),
                        n_inputs=2, n_outputs=2, initial_width=0.5, footprint=0.1, batch=2,
                        eta_center=0.1, eta_width=0.1)
    bank = ref_p.new_bank()
    bank.active[1, 0] = True  # network 1 has a rule, network 0 has none
    bank.weights[1, 0] = 1.0
    vector, activity = bank.pack(), np.zeros(20)
    x, sigma, xi = np.full((2, 2), 5.0), np.ones((2, 2)), np.ones((2, 2))
    ref, got = run_pair(ref_p, ker_p, vector, activity, x, sigma, xi, True)
    assert got.change.tolist() == [1, 0] and got.num_rules.tolist() == [1.0, 1.0]
    new = RuleBank.unpack(got.vector, 2, 10, 2, 6)
    np.testing.assert_array_equal(new.weights[1], bank.weights[1])  # no learning
    np.testing.assert_array_equal(new.weights[0, 0], [1.0, 1.0, 0, 0, 0, 0])  # W = [σ, 0, …]
    assert got.vector[-1] == 1.0


@needs_numba
def test_read_only_lists_flat_and_integer_inputs():
    """Drake's read-only state vectors, flat x and σ, lists and integers: converted like
    the reference's ``reshape``; wrong sizes name the argument."""
    ref_p, ker_p = pair(dict(n_regressors=2), n_inputs=3, n_outputs=2, initial_width=1.0,
                        footprint=0.2, max_rules=4)
    rng = np.random.default_rng(9)
    vector, activity = random_state(ref_p, rng)
    frozen_vector = vector.copy()
    frozen_vector.flags.writeable = False
    for args in ((frozen_vector, activity, rng.normal(size=3), [1, -2], [[0.5]]),
                 (vector.tolist(), activity.tolist(), np.asfortranarray(np.ones((1, 3))),
                  np.array([[1, 2]]), np.array([0.3]))):
        ref = evolving_step_packed(*args, ref_p)
        assert_same(ref, evolving_step_packed(*args, ker_p), ref_p,
                    bounds(ref_p, (args[0], ref.vector), *args[2:]))
    with pytest.raises(ValueError, match="x must have shape"):
        evolving_step_packed(vector, activity, np.zeros(4), np.zeros(2), np.zeros(1), ker_p)
    with pytest.raises(ValueError, match="packed vector"):
        evolving_step_packed(vector[:-1], activity, np.zeros((1, 3)), np.zeros((1, 2)),
                             np.zeros((1, 1)), ker_p)
    with pytest.raises(ValueError, match="activity"):
        evolving_step_packed(vector, activity[:-1], np.zeros((1, 3)), np.zeros((1, 2)),
                             np.zeros((1, 1)), ker_p)


# ------------------------------------------------------------------------------------------
# Dispatch
# ------------------------------------------------------------------------------------------


@needs_numba
def test_auto_uses_the_kernel_for_every_reducer():
    kw = dict(n_inputs=2, n_outputs=1, initial_width=1.0, footprint=0.1)
    auto = EvolvingParameters(base=FuzzyParameters(**kw), n_regressors=2)
    args = (auto.new_bank().pack(), np.zeros(10), np.zeros((1, 2)), np.ones((1, 1)),
            np.ones((1, 1)))
    res = evolving_step_packed(*args, auto)
    assert auto._cache["kernel_packed"] is not False and res.num_rules.tolist() == [1.0]
    numpy = EvolvingParameters(base=FuzzyParameters(kernel="numpy", **kw), n_regressors=2)
    np.testing.assert_array_equal(evolving_step_packed(*args, numpy).vector, res.vector)
    assert numpy._cache["kernel_packed"] is False
    km = EvolvingParameters(base=FuzzyParameters(type_reducer="karnik_mendel", **kw),
                            n_regressors=2)
    assert kernel_unsupported_reason(km.base) is None
    km_res = evolving_step_packed(*args, km)
    assert km._cache["kernel_packed"] is not False and km_res.num_rules.tolist() == [1.0]
    with pytest.raises(ValueError, match="kernel='numba' cannot be used: index"):
        FuzzyParameters(index=lambda k, tg, rho2: k * 0.0, kernel="numba", **kw)
    assert set(cycle.warm_up()) == {"evolving"}
    assert set(cycle.warm_up(auto)) == {"evolving"}
    assert set(cycle.warm_up(km)) == {"evolving"}
    assert cycle.warm_up(numpy) == {}


def test_everything_works_without_numba():
    """With numba not importable: "auto" and "numpy" run NumPy, "numba" is refused."""
    code = textwrap.dedent(
        """
        import sys
        sys.modules["numba"] = None  # makes `import numba` raise ImportError
        import numpy as np
        from sot2_drake.core.fuzzy import cycle, cycle_kernel
        from sot2_drake.core.fuzzy.cycle import evolving_step_packed
        from sot2_drake.core.fuzzy.options import EvolvingParameters
        from sot2_drake.core.fuzzy.network import FuzzyParameters
        assert not cycle_kernel.AVAILABLE
        kw = dict(n_inputs=2, n_outputs=1, initial_width=1.0, footprint=0.1)
        for kernel in ("auto", "numpy"):
            p = EvolvingParameters(base=FuzzyParameters(kernel=kernel, **kw), n_regressors=2,
                                   growth="novelty", pruning="activity")
            vector, activity = p.new_bank().pack(), np.zeros(10)
            for t in range(5):
                res = evolving_step_packed(vector, activity, np.full((1, 2), 3.0 * t),
                                           np.ones((1, 1)), np.ones((1, 1)), p)
                vector, activity = res.vector, res.activity
            assert p._cache["kernel_packed"] is False and res.num_rules.tolist() == [5.0]
            assert cycle.warm_up(p) == {}
        assert cycle.warm_up() == {}
        try:
            FuzzyParameters(kernel="numba", **kw)
        except ValueError as err:
            assert "kernel" in str(err) and "numba" in str(err), err
        else:
            raise AssertionError("kernel='numba' accepted without numba")
        print("ok")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_the_kernel_runs_the_composite_fit_and_the_normalised_rate_as_numpy_does():
    """residual_learning (the per-rule RLS fit, alone or after a global fit, its covariances and
    fitted consequents through growth and pruning), weight_rate="normalized" and the widths of
    a new rule from its neighbours on the kernel: the same decisions and the same numbers as
    the NumPy reference to round-off, over random configurations."""
    from sot2_drake.core.fuzzy.composite import CompositeSample

    rng = np.random.default_rng(11)

    used = 0.0  # the largest fraction of a round-off bound used
    for _ in range(24):
        d, m, b = (int(v) for v in rng.integers(1, [4, 3, 3]))
        p, r = int(rng.integers(1, 4)), int(rng.integers(1, 6))
        base = dict(n_inputs=d, n_outputs=m, batch=b, initial_width=rng.uniform(0.5, 1.5, d),
                    footprint=0.1 * np.ones(d), max_rules=r, eta_weight=0.3,
                    eta_center=float(rng.choice([0.0, 1e-3])),
                    eta_width=float(rng.choice([0.0, 1e-3])),
                    type_reducer=str(rng.choice(["q_factor", "nie_tan"])))
        options = dict(
            n_regressors=p, growth="novelty", novelty_threshold=0.4, activity_window=5,
            pruning=str(rng.choice(["activity", "index", "none"])), prune_threshold=0.1,
            new_rule_weight=str(rng.choice(["error", "output", "output_plus_error"])),
            residual_learning=str(rng.choice(RESIDUAL_LEARNING[1:])),
            forgetting=float(rng.choice([1.0, 0.99])),
            global_forgetting=float(rng.choice([1.0, 0.98])),
            width_overlap=float(rng.choice([0.0, 0.5])),
            initial_covariance=float(rng.choice([1.0, 10.0])),
            weight_rate=str(rng.choice(WEIGHT_RATES)),
            weight_sharing=float(rng.choice([0.0, 0.4, 1.0])),
            leakage=float(rng.choice([0.0, 1e-3, 0.9])),
            leakage_modification=str(rng.choice(LEAKAGE_MODIFICATIONS)))
        reference = EvolvingParameters(base=FuzzyParameters(**base, kernel="numpy"), **options)
        compiled = EvolvingParameters(base=FuzzyParameters(**base, kernel="numba"), **options)
        state = {"numpy": (reference.new_bank().pack(), np.zeros(b * r),
                           reference.new_covariance().reshape(-1),
                           reference.new_fit().reshape(-1))}
        state["numba"] = state["numpy"]
        before = None
        for cycle_index in range(60):
            x, sigma = rng.normal(size=(b, d)), rng.normal(size=(b, m))
            xi = rng.normal(size=(b, p - 1))
            frozen = bool(rng.random() < 0.1)
            target = rng.normal(size=(b, m))
            results, (start, _, start_covariance, start_fit) = {}, state["numpy"]
            for name, params in (("numpy", reference), ("numba", compiled)):
                vector, activity, covariance, fit = state[name]
                sample = (CompositeSample(covariance, fit) if before is None
                          else CompositeSample(covariance, fit, *before, target))
                results[name] = evolving_step_packed(vector, activity, x, sigma, xi, params,
                                                     frozen, sample)
                res = results[name]
                state[name] = (res.vector, res.activity, res.covariance, res.fit)
            np.testing.assert_array_equal(results["numba"].change, results["numpy"].change)
            # each side fed its own state back for cycle + 1 cycles; the RLS fit's P×P
            # products scale with the covariance and the fitted consequents, which also
            # enter y
            bank, y = bounds(reference, (start, results["numpy"].vector), x, sigma, xi,
                             cycles=cycle_index + 1)
            fitted = max(1.0, *(float(np.abs(a).max(initial=0.0)) for a in (
                start_covariance, start_fit, results["numpy"].covariance, results["numpy"].fit)))
            for field, bound in (("vector", bank), ("activity", bank),
                                 ("y", y + bank * fitted * p),
                                 ("covariance", bank * fitted * p), ("fit", bank * fitted * p)):
                mine, oracle = getattr(results["numba"], field), getattr(results["numpy"], field)
                used = max(used, within(mine, oracle, bound, field))
            before = (x, xi)
    assert 0.0 < used < 1.0  # they differ, within the bounds (observed: 0.0077 of a bound)
