"""The numba kernel of the fuzzy cycle against the NumPy reference (sot2_drake.core.fuzzy.step)."""

from __future__ import annotations

import dataclasses
import itertools
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from sot2_drake.core import fuzzy_kernel, fuzzy_learning, fuzzy_types
from sot2_drake.core.fuzzy_learning import step
from sot2_drake.core.fuzzy_types import FuzzyParameters, RuleBank

TOL = 1e-12

needs_numba = pytest.mark.skipif(not fuzzy_kernel.AVAILABLE, reason="numba is not installed")

# Every kernel option combination: reducer, gradient, index, width, weight, at_capacity.
OPTIONS = list(
    itertools.product(
        fuzzy_kernel.SUPPORTED_TYPE_REDUCERS,
        fuzzy_kernel.SUPPORTED_GRADIENTS,
        fuzzy_kernel.SUPPORTED_INDICES,
        ("preset", "newest"),
        ("error", "output_plus_error"),
        ("skip", "replace_least_active"),
    )
)


def pair(**kw) -> tuple[FuzzyParameters, FuzzyParameters]:
    """The same configuration on the NumPy path and on the kernel."""
    ref = FuzzyParameters(kernel="numpy", **kw)
    return ref, dataclasses.replace(ref, kernel="numba")


def random_config(rng: np.random.Generator, batch: int, options, **over) -> dict:
    reducer, gradient, index, width, weight, capacity = options
    d = int(rng.integers(1, 6)) if batch > 1 else int(rng.integers(1, 13))
    theta = rng.uniform(0.5, 2.0, size=d)
    footprint = 0.0 if rng.random() < 0.25 else theta * rng.uniform(0.0, 0.4, size=d)
    kw = dict(
        n_inputs=d,
        n_outputs=int(rng.integers(1, 4)),
        initial_width=theta,
        footprint=footprint,
        batch=batch,
        max_rules=int(rng.integers(1, 7)),
        type_reducer=reducer,
        gradient=gradient,
        index=index,
        new_rule_width=width,
        new_rule_weight=weight,
        at_capacity=capacity,
        q=float(rng.uniform()),
        alpha_grow=float(rng.uniform(0.1, 0.4)),
        alpha_prune=float(rng.uniform(0.6, 0.9)),
        eta_center=float(10 ** rng.uniform(-4, -1)),
        eta_width=float(10 ** rng.uniform(-4, -1)),
        eta_weight=float(10 ** rng.uniform(-3, -0.5)),
        experience_scale=float(rng.choice([1.0, 10 ** rng.uniform(-1, 1)])),
        weight_limit=float(rng.choice([np.inf, rng.uniform(0.2, 2.0)])),
        epsilon=float(rng.choice([1e-12, 1e-3])),
    )
    kw.update(over)
    return kw


def random_bank(p: FuzzyParameters, rng: np.random.Generator, unit_widths: bool = False):
    """A compacted bank with a random number of rules per network and a random cycle."""
    b, r, d, m = p.batch, p.max_rules, p.n_inputs, p.n_outputs
    bank = RuleBank.empty(b, r, d, m, q=rng.uniform(size=b)) if unit_widths else p.new_bank()
    for i in range(b):
        k = int(rng.integers(0, r + 1))
        bank.active[i, :k] = True
        bank.centers[i, :k] = rng.normal(size=(k, d))
        bank.widths[i, :k] = p.width_floor + rng.uniform(0.2, 1.5, size=(k, d))
        bank.weights[i, :k] = rng.normal(size=(k, m))
    bank.q[:] = rng.uniform(size=b)
    bank.cycle = int(
        rng.choice([0, 1, 2, 3, int(rng.integers(4, 50)), int(rng.integers(50, 5000))])
    )
    return bank


def random_input(p: FuzzyParameters, rng: np.random.Generator, far: bool = False):
    """Random ``(x, e)``; ``far``: one network's input 200 away (> 40 widths) in every
    dimension, so that every firing underflows and the shifted normalisation is used.

    (Much farther inputs are tested on single steps: there the learning step is a cancellation
    amplified by (x-c)², so two correct implementations can differ by more than 1e-12 once a
    long run has put two rules at similar large distances.)
    """
    scale = 10 ** rng.uniform(-3, 1)
    x = rng.normal(size=(p.batch, p.n_inputs))
    if far:
        x[int(rng.integers(p.batch))] += 200.0 * rng.choice([-1.0, 1.0], size=p.n_inputs)
    e = rng.normal(scale=scale, size=(p.batch, p.n_outputs))
    return x, e


def snapshot(bank: RuleBank) -> tuple:
    return (
        bank.centers.copy(),
        bank.widths.copy(),
        bank.weights.copy(),
        bank.active.copy(),
        bank.q.copy(),
        bank.cycle,
    )


def assert_bank_unchanged(bank: RuleBank, snap: tuple) -> None:
    for got, want in zip(snapshot(bank)[:5], snap[:5], strict=True):
        np.testing.assert_array_equal(got, want)
    assert bank.cycle == snap[5]


def assert_close(got, want, name: str) -> None:
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, name
    ok = np.abs(got - want) <= TOL + TOL * np.abs(want)
    if not ok.all():  # fast path above; the detailed report only on failure
        np.testing.assert_allclose(got, want, rtol=TOL, atol=TOL, err_msg=name)


def assert_same(ref, got) -> None:
    """Same structure exactly, same numbers to TOL (relative and absolute)."""
    np.testing.assert_array_equal(got.change, ref.change)
    assert got.change.dtype == np.int8
    np.testing.assert_array_equal(np.isnan(got.k_d), np.isnan(ref.k_d))
    assert_close(np.nan_to_num(got.k_d), np.nan_to_num(ref.k_d), "k_d")
    np.testing.assert_array_equal(got.bank.active, ref.bank.active)
    assert got.bank.active.dtype == bool
    assert got.bank.cycle == ref.bank.cycle
    for name in ("centers", "widths", "weights", "q"):
        assert_close(getattr(got.bank, name), getattr(ref.bank, name), name)
    assert_close(got.y, ref.y, "y")


def assert_fresh(result, bank: RuleBank) -> None:
    """No returned array shares memory with the input bank."""
    for out in (result.bank.centers, result.bank.widths, result.bank.weights, result.bank.q):
        for arr in (bank.centers, bank.widths, bank.weights, bank.q, bank.active):
            assert not np.shares_memory(out, arr)
    assert not np.shares_memory(result.bank.active, bank.active)


# ------------------------------------------------------------------------------------------
# Equivalence with the NumPy reference
# ------------------------------------------------------------------------------------------


@needs_numba
@pytest.mark.parametrize("batch", [1, 7])
def test_long_random_runs_match_numpy(batch):
    """Every option combination, long runs with growth, pruning, capacity and far inputs."""
    rng = np.random.default_rng(100 + batch)
    events = {"grow": 0, "prune": 0, "full": 0, "first": 0, "far": 0}
    for options in OPTIONS:
        ref_p, ker_p = pair(**random_config(rng, batch, options))
        bank = random_bank(ref_p, rng, unit_widths=bool(rng.random() < 0.3))
        ref_bank, ker_bank = bank, bank.copy()
        for t in range(60):
            far = rng.random() < 0.1
            x, e = random_input(ref_p, rng, far)
            snap = snapshot(ker_bank)
            ref = step(ref_bank, x, e, ref_p)
            got = step(ker_bank, x, e, ker_p)
            assert_bank_unchanged(ker_bank, snap)
            assert_fresh(got, ker_bank)
            try:
                assert_same(ref, got)
            except AssertionError as err:
                raise AssertionError(f"options {options}, cycle {t}: {err}") from None
            # the kernel from the reference's own bank (no accumulated round-off)
            assert_same(step(ref_bank, x, e, ref_p), step(ref_bank, x, e, ker_p))
            full = ref_bank.num_rules == ref_p.max_rules
            events["grow"] += int(np.sum((ref.change > 0) & (ref_bank.num_rules > 0)))
            events["prune"] += int(np.sum(ref.change < 0))
            events["full"] += int(np.sum(full & (ref.k_d < ref_p.alpha_grow)))
            events["first"] += int(np.sum(np.isnan(ref.k_d)))
            events["far"] += int(far)
            ref_bank, ker_bank = ref.bank, got.bank
    assert min(events.values()) >= 10, events


@needs_numba
@pytest.mark.parametrize("options", OPTIONS[:: len(OPTIONS) // 8])
def test_single_steps_from_many_random_banks(options):
    rng = np.random.default_rng(7)
    for trial in range(40):
        batch = 1 if trial % 2 else 7
        ref_p, ker_p = pair(**random_config(rng, batch, options))
        bank = random_bank(ref_p, rng)
        x, e = random_input(ref_p, rng, far=trial % 5 == 0)
        if trial % 3 == 0:
            x[int(rng.integers(batch))] *= 1e3  # very far away
        assert_same(step(bank, x, e, ref_p), step(bank, x, e, ker_p))


@needs_numba
@pytest.mark.parametrize("reducer", fuzzy_kernel.SUPPORTED_TYPE_REDUCERS)
@pytest.mark.parametrize("gradient", fuzzy_kernel.SUPPORTED_GRADIENTS)
def test_paper_sized_networks_and_type1(reducer, gradient):
    """The shapes the compensator uses (whole arm d=12, m=3; per joint B=7, d=4), Δσ = 0."""
    rng = np.random.default_rng(11)
    for batch, d, m, r in ((1, 12, 3, 10), (1, 12, 3, 50), (7, 4, 1, 10)):
        for footprint in (0.0, 0.2):
            ref_p, ker_p = pair(
                n_inputs=d,
                n_outputs=m,
                initial_width=1.0,
                footprint=footprint,
                batch=batch,
                max_rules=r,
                type_reducer=reducer,
                gradient=gradient,
                eta_center=0.05,
                eta_width=0.05,
            )
            ref_bank = ker_bank = ref_p.new_bank()
            changes = []
            for _ in range(150):
                x, e = random_input(ref_p, rng, far=rng.random() < 0.05)
                ref = step(ref_bank, x, e, ref_p)
                got = step(ker_bank, x, e, ker_p)
                assert_same(ref, got)
                ref_bank, ker_bank = ref.bank, got.bank
                changes.append(ref.change)
            assert (np.array(changes[1:]) > 0).any() and (np.array(changes) < 0).any()


@needs_numba
def test_empty_bank_reports_nan_and_creates_the_first_rule():
    ref_p, ker_p = pair(n_inputs=3, n_outputs=2, initial_width=1.0, footprint=0.1, batch=3)
    bank = ref_p.new_bank()
    bank.active[1, 0] = True  # network 1 has a rule, networks 0 and 2 do not
    bank.cycle = 10
    x, e = np.ones((3, 3)), np.full((3, 2), 0.1)
    ref, got = step(bank, x, e, ref_p), step(bank, x, e, ker_p)
    assert_same(ref, got)
    assert np.isnan(got.k_d[[0, 2]]).all() and np.isfinite(got.k_d[1])
    np.testing.assert_array_equal(got.bank.centers[[0, 2], 0], x[[0, 2]])  # c = x (no step)
    np.testing.assert_array_equal(got.bank.active[:, 0], True)


@needs_numba
def test_far_away_input_in_one_network_only():
    """The shifted normalisation is switched on for the whole batch, as in NumPy."""
    for reducer in fuzzy_kernel.SUPPORTED_TYPE_REDUCERS:
        ref_p, ker_p = pair(
            n_inputs=2,
            n_outputs=1,
            initial_width=0.5,
            footprint=0.1,
            batch=3,
            type_reducer=reducer,
        )
        rng = np.random.default_rng(3)
        bank = random_bank(ref_p, rng)
        bank.active[:, :2] = True
        x = rng.normal(size=(3, 2))
        x[1] = [300.0, -250.0]
        ref, got = (
            step(bank, x, np.full((3, 1), 0.3), ref_p),
            step(bank, x, np.full((3, 1), 0.3), ker_p),
        )
        assert_same(ref, got)
        assert np.isfinite(got.y).all()


@needs_numba
def test_read_only_non_contiguous_and_non_float_inputs():
    ref_p, ker_p = pair(n_inputs=4, n_outputs=2, initial_width=1.0, footprint=0.2, batch=2)
    rng = np.random.default_rng(5)
    bank = random_bank(ref_p, rng)
    frozen = RuleBank.unpack(bank.pack(), 2, 10, 4, 2, copy=False)  # read-only views
    x_t = np.asfortranarray(rng.normal(size=(2, 4)))  # not C-contiguous
    x_t = x_t.T.copy().T
    e_int = np.array([[1, -1], [0, 2]])  # integers
    ref = step(bank, x_t, e_int, ref_p)
    for b in (bank, frozen):
        assert_same(ref, step(b, x_t, e_int, ker_p))
    strided = RuleBank(
        np.repeat(bank.centers, 2, axis=2)[:, :, ::2],
        bank.widths.astype(np.float32).astype(float),
        bank.weights,
        bank.active,
        bank.q,
        bank.cycle,
    )
    assert not strided.centers.flags.c_contiguous
    assert_same(step(strided, x_t, e_int, ref_p), step(strided, x_t, e_int, ker_p))


@needs_numba
def test_kernel_step_rejects_wrong_shapes():
    _, ker_p = pair(n_inputs=4, n_outputs=2, initial_width=1.0, footprint=0.2)
    bank = ker_p.new_bank()
    with pytest.raises(ValueError, match="x"):
        step(bank, np.zeros((1, 3)), np.zeros((1, 2)), ker_p)
    with pytest.raises(ValueError, match="e must have shape"):
        step(bank, np.zeros((1, 4)), np.zeros((1, 3)), ker_p)
    with pytest.raises(ValueError, match="e must have shape"):
        fuzzy_kernel.step(bank, np.zeros((1, 4)), np.zeros((2, 2)), ker_p)
    bad = bank.copy()
    bad.weights = np.zeros((1, 10, 3))
    with pytest.raises(ValueError, match="bank"):
        step(bad, np.zeros((1, 4)), np.zeros((1, 2)), ker_p)


# ------------------------------------------------------------------------------------------
# The packed entry point
# ------------------------------------------------------------------------------------------


@needs_numba
@pytest.mark.parametrize("batch", [1, 7])
def test_step_packed_equals_unpack_step_pack(batch):
    rng = np.random.default_rng(21 + batch)
    for options in OPTIONS[::5]:
        ref_p, ker_p = pair(**random_config(rng, batch, options))
        b, r, d, m = batch, ref_p.max_rules, ref_p.n_inputs, ref_p.n_outputs
        vec_ref = vec_ker = random_bank(ref_p, rng).pack()
        vec_np = vec_ref.copy()
        for _ in range(40):
            x, e = random_input(ref_p, rng, far=rng.random() < 0.1)
            frozen = vec_ker.copy()
            frozen.flags.writeable = False  # a Drake state vector is read-only
            got = fuzzy_learning.step_packed(frozen, x, e, ker_p)
            fallback = fuzzy_learning.step_packed(vec_np, x, e, ref_p)  # NumPy fallback
            ref = step(RuleBank.unpack(vec_ref, b, r, d, m), x, e, ref_p)
            assert isinstance(got, fuzzy_types.PackedStepResult)
            assert got.vector.shape == (RuleBank.state_size(b, r, d, m),)
            assert not np.shares_memory(got.vector, frozen)
            for res in (got, fallback):
                packed = RuleBank.unpack(res.vector, b, r, d, m)
                as_step = type(ref)(packed, res.y, res.k_d, res.change)
                assert_same(ref, as_step)
                np.testing.assert_array_equal(res.num_rules, ref.bank.num_rules.astype(float))
                assert res.num_rules.dtype == float and res.change.dtype == np.int8
            # the kernel's packed and bank entry points run the same code: bitwise equal
            same = step(RuleBank.unpack(frozen, b, r, d, m), x, e, ker_p)
            np.testing.assert_array_equal(got.vector, same.bank.pack())
            np.testing.assert_array_equal(got.y, same.y)
            vec_ref, vec_ker, vec_np = ref.bank.pack(), got.vector, fallback.vector


@needs_numba
def test_step_packed_rejects_bad_inputs_and_accepts_lists():
    _, ker_p = pair(n_inputs=4, n_outputs=2, initial_width=1.0, footprint=0.2, max_rules=3)
    vec = ker_p.new_bank().pack()
    with pytest.raises(ValueError, match="packed vector"):
        fuzzy_learning.step_packed(vec[:-1], np.zeros((1, 4)), np.zeros((1, 2)), ker_p)
    with pytest.raises(ValueError, match="does not match"):
        fuzzy_learning.step_packed(vec, np.zeros((1, 3)), np.zeros((1, 2)), ker_p)
    with pytest.raises(ValueError, match="shapes"):
        fuzzy_learning.step_packed(vec, [[0.0] * 3], [[0.0] * 2], ker_p)
    res = fuzzy_learning.step_packed(vec.tolist(), [[0.0, 1.0, 2.0, 3.0]], [[1, 2]], ker_p)
    assert res.num_rules.tolist() == [1.0] and np.isnan(res.k_d).all()
    np.testing.assert_array_equal(res.y, [[1.0, 2.0]])  # the first rule: ω = e


# ------------------------------------------------------------------------------------------
# The `kernel` parameter
# ------------------------------------------------------------------------------------------


def test_kernel_parameter_is_validated():
    with pytest.raises(ValueError, match="kernel"):
        FuzzyParameters(n_inputs=1, n_outputs=1, initial_width=1.0, footprint=0.0, kernel="c")
    for unsupported in (
        dict(index=lambda k, tg, rho2: np.full(np.shape(k), 0.5)),
        dict(adapt_q=True, eta_q=0.1),
    ):
        with pytest.raises(ValueError, match="kernel"):
            FuzzyParameters(
                n_inputs=1,
                n_outputs=1,
                initial_width=1.0,
                footprint=0.0,
                kernel="numba",
                **unsupported,
            )
        # "auto" runs such configurations on the NumPy path
        p = FuzzyParameters(
            n_inputs=1, n_outputs=1, initial_width=1.0, footprint=0.0, **unsupported
        )
        res = step(p.new_bank(), np.zeros((1, 1)), np.ones((1, 1)), p)
        assert p._cache["kernel_step"] is None and res.bank.num_rules.tolist() == [1]
        ref = step(
            p.new_bank(), np.zeros((1, 1)), np.ones((1, 1)), dataclasses.replace(p, kernel="numpy")
        )
        np.testing.assert_array_equal(res.bank.pack(), ref.bank.pack())


def test_numpy_kernel_never_uses_numba():
    p = FuzzyParameters(n_inputs=2, n_outputs=1, initial_width=1.0, footprint=0.1, kernel="numpy")
    res = step(p.new_bank(), np.zeros((1, 2)), np.ones((1, 1)), p)
    assert p._cache["kernel_step"] is None and res.bank.num_rules.tolist() == [1]
    packed = fuzzy_learning.step_packed(p.new_bank().pack(), np.zeros((1, 2)), np.ones((1, 1)), p)
    np.testing.assert_array_equal(packed.vector, res.bank.pack())
    assert p._cache["kernel_packed"] is False


@needs_numba
def test_auto_uses_the_kernel_when_supported():
    p = FuzzyParameters(n_inputs=2, n_outputs=1, initial_width=1.0, footprint=0.1)
    assert p.kernel == "auto"
    step(p.new_bank(), np.zeros((1, 2)), np.ones((1, 1)), p)
    assert p._cache["kernel_step"] is fuzzy_kernel._step_checked
    assert fuzzy_kernel.unsupported_reason(p) is None
    assert set(fuzzy_kernel.warm_up()) == {"packed", "bank"}
    assert set(fuzzy_kernel.warm_up(p, bank=False)) == {"packed"}
    assert fuzzy_kernel.warm_up(dataclasses.replace(p, kernel="numpy")) == {}
    assert fuzzy_kernel.warm_up(dataclasses.replace(p, adapt_q=True, eta_q=0.1)) == {}
    km = dataclasses.replace(p, type_reducer="karnik_mendel")  # compiled too
    assert set(fuzzy_kernel.warm_up(km)) == {"packed", "bank"}
    step(km.new_bank(), np.zeros((1, 2)), np.ones((1, 1)), km)
    assert km._cache["kernel_step"] is fuzzy_kernel._step_checked


def test_everything_works_without_numba():
    """With numba not importable: "auto" and "numpy" run NumPy, "numba" is refused."""
    code = textwrap.dedent(
        """
        import sys
        sys.modules["numba"] = None  # makes `import numba` raise ImportError
        import numpy as np
        from sot2_drake.core import fuzzy_kernel
        from sot2_drake.core import fuzzy_learning
        from sot2_drake.core.fuzzy_types import FuzzyParameters
        from sot2_drake.core.fuzzy_learning import step
        assert not fuzzy_kernel.AVAILABLE
        kw = dict(n_inputs=2, n_outputs=1, initial_width=1.0, footprint=0.1)
        for kernel in ("auto", "numpy"):
            p = FuzzyParameters(kernel=kernel, **kw)
            bank = p.new_bank()
            for _ in range(5):
                bank = step(bank, np.ones((1, 2)), np.ones((1, 1)), p).bank
            assert p._cache["kernel_step"] is None
            res = fuzzy_learning.step_packed(bank.pack(), np.ones((1, 2)), np.ones((1, 1)), p)
            assert res.vector.shape == bank.pack().shape
        try:
            FuzzyParameters(kernel="numba", **kw)
        except ValueError as err:
            assert "kernel" in str(err) and "numba" in str(err), err
        else:
            raise AssertionError("kernel='numba' accepted without numba")
        print("ok")
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


@needs_numba
@pytest.mark.parametrize("batch", [1, 7])
def test_network_output_on_the_kernel_matches_numpy(batch):
    from sot2_drake.core.fuzzy import network_output

    rng = np.random.default_rng(4242 + batch)
    for trial in range(120):
        options = OPTIONS[trial % len(OPTIONS)]
        ref, fast = pair(**random_config(rng, batch, options))
        bank = random_bank(ref, rng)
        if not bank.active.any(axis=1).all():
            bank.active[:, 0] = True
        x, _ = random_input(ref, rng, far=trial % 5 == 0)
        snap = snapshot(bank)
        want = network_output(bank, x, ref)
        got = network_output(bank, x, fast)
        assert_close(got, want, "y")
        assert_bank_unchanged(bank, snap)
