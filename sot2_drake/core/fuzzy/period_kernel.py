"""The compensator's whole period in one compiled call: the twin of
:func:`sot2_drake.core.fuzzy.period.evolving_period` (whose module lays out the learning memory).

The inputs, with the residual fit the last period's sample and its residual
r̂ = τ_applied − model(q, q̇_mid, q̈) (``packed_inverse_dynamics``), then the cycle
(``evolving_kernel_into``): the compiled functions the separate steps run, so the same results
to the last bit, in one call instead of five (docs/performance.md). The next memory is written
in Drake's discrete-update buffer, which Drake fills with the current state before every
discrete update (``LeafSystem``'s ``DispatchDiscreteVariableUpdateHandler``): no allocation,
no copy of the covariances.
"""

from __future__ import annotations

import numpy as np

from sot2_drake.core import inverse_dynamics_kernel
from sot2_drake.core.fuzzy import cycle, inputs_kernel, sample_kernel
from sot2_drake.core.fuzzy.cycle_kernel import evolving_kernel_into
from sot2_drake.core.fuzzy.inputs_kernel import form_inputs
from sot2_drake.core.fuzzy.sample_kernel import sample_step
from sot2_drake.core.inverse_dynamics_kernel import packed_inverse_dynamics
from sot2_drake.core.jit import AVAILABLE, numba

__all__ = ["AVAILABLE", "evolving_period", "plain_period", "warm_up"]



def _lead(signal, lead, previous):
    """The teaching signal with a lead, σ_k + κ (σ_k − σ_{k−1}), in place; ``previous`` =
    [1 once σ_{k−1} is there, σ_{k−1} (flat)] becomes [1, σ_k] (the twin of
    :func:`sot2_drake.core.fuzzy.period.lead_signal`)."""
    flat = signal.reshape(-1)
    started = previous[0] == 1.0
    for i in range(flat.size):
        value = flat[i]
        if started:
            flat[i] = value + lead * (value - previous[1 + i])
        previous[1 + i] = value
    previous[0] = 1.0


def _inputs(x, x_d, a_d, matrix, k_in, whole_arm, applied, limits, check_applied, hold, lead,
            previous, memory, cuts):
    """``form_inputs``, the teaching signal's lead (``lead`` κ ≠ 0, with ``previous``: see
    :func:`_lead`) and whether the learning freezes: held by the caller (``hold``: the command
    was rate-limited), saturated, or cut off while the last output (``memory``'s y) was not
    zero; ξ a fresh ``(B, 0)`` array without regressors."""
    features, signal, xi, status = form_inputs(x, x_d, a_d, matrix, k_in, whole_arm, applied,
                                               limits, check_applied)
    if lead != 0.0 and status != inputs_kernel.NON_FINITE:
        _lead(signal, lead, previous)
    frozen = hold or status == inputs_kernel.SATURATED
    if status == inputs_kernel.CUT_OFF:
        for value in memory[cuts[1]:cuts[2]]:
            if value != 0.0:
                frozen = True
    if xi.shape[1] == 0:
        xi = np.zeros((features.shape[0], 0))
    return features, signal, xi, status, frozen


def evolving_period(x, x_d, a_d, applied, has_applied, check_applied, hold, lead, previous,
                    learning, new_learning,
                    matrix, k_in, whole_arm, limits, options, vectors, cuts, size, period, alpha,
                    filtered, rows, tree_ints, tree_floats):
    """One period with the residual fit (:func:`plain_period` is the one without); returns
    ``(status, change)`` and writes the next learning memory into ``new_learning``, which must
    hold the current one, ``learning``, on entry and may be that array itself (nothing is
    written when ``status`` is ``NON_FINITE``).

    x, x_d, a_d, matrix, k_in, whole_arm, applied, limits, check_applied: as
    :func:`~sot2_drake.core.fuzzy.inputs_kernel.form_inputs` (``applied`` zeros when
    ``has_applied`` is false); ``hold``: no adaptation this period (the last command was
    rate-limited); ``lead``, ``previous``: the teaching signal's lead (:func:`_lead`). The
    rest are the compensator's constants: options, vectors, cuts: the cycle's
    (``cycle.compiled_layout``), which the memory's first ``size`` entries follow (the
    sampler's memory after them); period, alpha, filtered, rows: the sampler's
    (``ResidualSampler``); tree_ints, tree_floats: the model's ``TreeArrays.packed()``.
    """
    o = options[0]
    b, d, m, p = o.batch, o.inputs, o.outputs, o.regressors
    n = a_d.size
    features, signal, xi, status, frozen = _inputs(x, x_d, a_d, matrix, k_in, whole_arm,
                                                   applied, limits, check_applied, hold,
                                                   lead, previous, learning, cuts)
    if status == inputs_kernel.NON_FINITE:
        return status, np.zeros(0, dtype=np.int8)
    bank = learning[:cuts[0]]
    activity = learning[cuts[0]:cuts[1]]
    covariance = learning[cuts[4]:cuts[5]]
    fit = learning[cuts[5]:size]
    xs, xis, target = np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0))
    width, regressors = b * d, b * (p - 1)
    stack = np.empty(4 * n + width + regressors)
    # the sampler reads its memory after writing the next one: a copy, so that ``learning``
    # may be ``new_learning`` itself
    has_target = sample_step(learning[size:].copy(), x, features, xi, applied, has_applied, n,
                             period, alpha, filtered, rows, new_learning[size:], stack)
    if has_target:
        tau = np.empty(n)
        packed_inverse_dynamics(tree_ints, tree_floats, stack[:n], stack[n:2 * n],
                                stack[2 * n:3 * n], tau)
        for i in range(n):
            tau[i] = stack[3 * n + i] - tau[i]  # r̂ = τ_applied − model
        target = tau.reshape(b, m)
        xs = stack[4 * n:4 * n + width].reshape(b, d)  # views of the stack
        xis = stack[4 * n + width:].reshape(b, p - 1)
    change = evolving_kernel_into(new_learning[:size], True, bank, activity, features, signal,
                                  xi, frozen, options, vectors, covariance, fit, xs, xis, target,
                                  has_target)
    return status, change


def plain_period(x, x_d, a_d, applied, check_applied, hold, lead, previous, memory, matrix,
                 k_in, whole_arm, limits, options, vectors, cuts):
    """:func:`evolving_period` without the residual fit (the paper preset's case: fewer
    arguments, for the call's cost), in place: ``memory`` becomes the next one (the cycle reads
    the bank's mask, q and cycle count before it writes any of them, and nothing else)."""
    features, signal, xi, status, frozen = _inputs(x, x_d, a_d, matrix, k_in, whole_arm,
                                                   applied, limits, check_applied, hold, lead,
                                                   previous, memory, cuts)
    if status == inputs_kernel.NON_FINITE:
        return status, np.zeros(0, dtype=np.int8)
    none = np.zeros(0)
    empty = np.zeros((0, 0))
    change = evolving_kernel_into(memory[:cuts[4]], True, memory[:cuts[0]],
                                  memory[cuts[0]:cuts[1]], features, signal, xi, frozen, options,
                                  vectors, none, none, empty, empty, empty, False)
    return status, change


if AVAILABLE:
    _lead = numba.njit(cache=True)(_lead)
    _inputs = numba.njit(cache=True, inline="always")(_inputs)
    evolving_period = numba.njit(cache=True)(evolving_period)
    plain_period = numba.njit(cache=True)(plain_period)


def warm_up() -> None:
    """Compiles (or loads) the steps :func:`evolving_period` calls; itself it compiles on its
    first call (its argument types are the compensator's)."""
    if not AVAILABLE:
        return
    inputs_kernel.warm_up()
    sample_kernel.warm_up()
    inverse_dynamics_kernel.warm_up()
    cycle.warm_up()
