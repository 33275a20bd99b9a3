"""Round-off bounds for comparing a compiled kernel with its reference (NumPy, Drake).

The two compute the same formulas in different orders: numba compiles for the host CPU by
default (``NUMBA_CPU_NAME``/``NUMBA_CPU_FEATURES`` unset: the vector width and instructions of
the machine), NumPy picks its SIMD loops, BLAS kernels and ``exp``/``log`` at run time for the
CPU, and either may or may not fuse a multiply and an add. Neither result is exact, and how far
apart they may be is a property of the computation, not a fixed number like 1e-12:

- a sum of n terms in any order is within γ_n Σ|t_i| of the exact sum, γ_n = n·u/(1 − n·u),
  u = eps/2 (Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., §4.2), and a
  chain of k roundings adds γ_k relative; two evaluations each within that of the exact value
  are within twice that of each other: at most n·eps·scale (for n·u ≪ 1);
- the *scale* is the magnitude of the operands that combine into the compared value, not of
  the value itself: cancellation can make the value small while its error stays
  eps × the operands;
- ``exp(a)`` has condition number |a|: a firing exp(−Σ((x−c)/σ)²) carries the error of its
  exponent times (1 + the exponent), which is how a far-away input is ill-conditioned;
- a loop in which each side feeds its own output back (the learning cycle, a closed loop)
  adds each cycle's gap to what the map carries over; with small learning rates the map's
  Lipschitz constant is about 1, so after t cycles the gap is at most t times one cycle's.

So every comparison states its scale and its operation count n, and accepts
|got − want| ≤ n · cycles · eps · scale. Discrete decisions (a rule grown, pruned, which switch
point Karnik–Mendel picks) are compared exactly from the same state; only in a self-fed run
can the accumulated round-off flip one at its threshold, and there a flip is counted and both
sides resynchronised, and flips must be rare.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

EPS = float(np.finfo(float).eps)
"""Machine epsilon of float64, 2.2e-16 (twice the unit round-off u)."""


def assert_equal(got, want, err_msg: str = "") -> None:
    """``np.testing.assert_array_equal(got, want)`` (NaN equal to NaN, a scalar broadcast, its
    message on failure) with a fast path for a comparison called thousands of times a test:
    arrays of one shape equal entry by entry pass at once; anything else is NumPy's check."""
    if not (np.shape(got) == np.shape(want) and np.array_equal(got, want)):
        np.testing.assert_array_equal(got, want, err_msg=err_msg)


def within(got, want, bound, name: str = "") -> float:
    """Asserts |got − want| ≤ ``bound`` element by element (``bound`` broadcasts), NaN exactly
    where the other has NaN and equal infinities; returns the largest |got − want| / bound
    (the fraction of the bound used; 0 where both are 0) for the caller to report."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape, (name, got.shape, want.shape)
    assert_equal(np.isnan(got), np.isnan(want), err_msg=f"{name}: NaN")
    bound = np.broadcast_to(np.asarray(bound, dtype=float), want.shape)
    same = (got == want) | np.isnan(want)
    gap = np.where(same, 0.0, np.abs(got - want))
    bad = gap > bound
    if bad.any():
        index = np.unravel_index(int(np.argmax(np.where(bad, gap - bound, -np.inf))), gap.shape)
        raise AssertionError(
            f"{name}: |got − want| = {gap[index]:.3g} > round-off bound {bound[index]:.3g} at "
            f"{tuple(int(i) for i in index)} (got {got[index]!r}, want {want[index]!r}); "
            f"{int(bad.sum())} of {gap.size} entries outside")
    used = np.divide(gap, bound, out=np.zeros_like(gap), where=bound > 0)
    return float(used.max()) if used.size else 0.0


def cycle_operations(max_rules: int, n_inputs: int, weight_width: int) -> int:
    """n of one fuzzy cycle: every rule's firing sums d squared distances, its consequent P·m
    products, and the normalisation, the type reduction and the output sum over the R rules;
    the learning step's gradients are formed from the same sums. R·(d + P·m) terms in all,
    plus 16 for the fixed chain (exp, the division by Σθ, the q-blend, the update's products)."""
    return max_rules * (n_inputs + weight_width) + 16


def cycle_bounds(banks: Sequence, x, sigma, xi=None, cycles: int = 1) -> tuple[float, float]:
    """(bound of the bank's entries, the activity and the index; bound of the output y) when a
    compiled fuzzy cycle and its reference are compared, after ``cycles`` self-fed cycles
    (1: both from the same state). ``banks``: the RuleBanks involved (before and after);
    ``x``, ``sigma`` (the teaching signal), ``xi`` (the regressors, may be empty).

    The bank's scale is the largest magnitude among the inputs, the signal and the bank's
    entries (and 1: the firings, activities and the index are ≤ 1); y's is
    (1 + the largest firing exponent) × the largest |ω| × (1 + ‖ξ‖₁): the consequents'
    magnitudes through the exponent's condition number."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    sigma = np.asarray(sigma, dtype=float)
    xi = np.zeros((x.shape[0], 0)) if xi is None else np.atleast_2d(np.asarray(xi, dtype=float))
    first = banks[0]
    n = cycle_operations(first.centers.shape[1], first.centers.shape[2], first.weights.shape[2])
    magnitudes = [1.0, np.abs(x).max(initial=0.0), np.abs(sigma).max(initial=0.0),
                  np.abs(xi).max(initial=0.0)]
    exponent, weight = 0.0, 0.0
    for bank in banks:
        magnitudes += [np.abs(bank.centers).max(initial=0.0),
                       np.abs(bank.widths).max(initial=0.0),
                       np.abs(bank.weights).max(initial=0.0)]
        weight = max(weight, float(np.abs(bank.weights).max(initial=0.0)))
        if bank.active.any():
            z = (((x[:, None, :] - bank.centers) / np.where(bank.widths > 0, bank.widths, 1.0))
                 ** 2).sum(axis=-1)
            exponent = max(exponent, float(z[bank.active].max()))
    regressors = 1.0 + float(np.abs(xi).sum(axis=-1).max(initial=0.0))
    factor = n * max(cycles, 1) * EPS
    return factor * max(magnitudes), factor * (1.0 + exponent) * weight * regressors


def block_bound(values, operations: int, cycles: int = 1) -> float:
    """operations · cycles · eps · the largest magnitude in ``values`` (an array, or a list of
    arrays and numbers: the operands): the bound of a block of state compared as a whole (its
    entries combine with one another, so the block's largest magnitude is the scale of each),
    after ``cycles`` self-fed cycles."""
    parts = values if isinstance(values, list | tuple) else [values]
    scale = max((float(np.abs(np.asarray(part, dtype=float)).max(initial=0.0))
                 for part in parts), default=0.0)
    return operations * max(cycles, 1) * EPS * scale
