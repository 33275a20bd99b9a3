"""The residual sampler's period, compiled: the twin of
:meth:`sot2_drake.core.fuzzy.sample.ResidualSampler.step` (~20 small NumPy operations, ~14 µs
per period at 3 DOF), element by element in one call; the model's inverse dynamics stay with
the caller.
"""

from __future__ import annotations

import numpy as np

from sot2_drake.core.jit import AVAILABLE, numba

__all__ = ["AVAILABLE", "sample_step", "warm_up"]



def sample_step(memory: np.ndarray, x: np.ndarray, inputs2: np.ndarray, xi2: np.ndarray,
                applied: np.ndarray, has_applied: bool, n: int, period: float, alpha: float,
                filtered: bool, realized: np.ndarray, new: np.ndarray, stack: np.ndarray
                ) -> bool:
    """Writes the sampler's new memory into ``new`` and, when there is a sample, its stack
    ``[q, q̇_mid, Δq̇/h, τ_applied, inputs, ξ]`` (filtered when ``filtered``) into ``stack``;
    returns whether there is one (``inputs2``/``xi2``: the networks' (B, ·) arrays). With
    ``realized`` (rows, 5n) non-empty, the stack's ξ is ``realized`` @ [q, q̇_mid, q, q̇_mid,
    Δq̇/h] of the stack's (filtered) motion (a sequential sum, as ``form_inputs``)."""
    inputs, xi = inputs2.ravel(), xi2.ravel()
    width, regressors = inputs.size, xi.size
    velocity, position = 1 + n, 1 + 2 * n
    antecedents, end = position + width, position + width + regressors
    k = 4 * n + width + regressors
    new[0] = 1.0
    for i in range(n):
        new[1 + i] = x[n + i]
        new[velocity + i] = x[i]
    for i in range(width):
        new[position + i] = inputs[i]
    for i in range(regressors):
        new[antecedents + i] = xi[i]
    if memory[0] == 0.0 or not has_applied:
        for i in range(end, new.size):
            new[i] = memory[i]
        if memory[0] == 2.0:
            new[0] = 2.0
        return False
    for i in range(n):
        v, v_before = x[n + i], memory[1 + i]
        stack[i] = memory[velocity + i]
        stack[n + i] = 0.5 * (v + v_before)
        stack[2 * n + i] = (v - v_before) / period
        stack[3 * n + i] = applied[i]
    for i in range(width + regressors):
        stack[4 * n + i] = memory[position + i]
    if filtered:
        started = memory[0] == 2.0
        for i in range(k):
            u = stack[i]
            if started:
                first = memory[end + i] + alpha * (u - memory[end + i])
                second = memory[end + k + i] + alpha * (first - memory[end + k + i])
            else:  # the filter starts at its first input
                first, second = u, u
            new[end + i], new[end + k + i] = first, second
            stack[i] = second
        new[0] = 2.0
    if realized.shape[0] > 0:
        z = np.empty(5 * n)
        for i in range(n):
            z[i], z[n + i] = stack[i], stack[n + i]
            z[2 * n + i], z[3 * n + i] = stack[i], stack[n + i]
            z[4 * n + i] = stack[2 * n + i]
        for r in range(realized.shape[0]):
            total = 0.0
            for j in range(5 * n):
                total += realized[r, j] * z[j]
            stack[4 * n + width + r] = total
    return True


if AVAILABLE:
    sample_step = numba.njit(cache=True)(sample_step)


def warm_up() -> None:
    """Compiles (or loads from the on-disk cache) :func:`sample_step`."""
    if not AVAILABLE:
        return
    n, width, regressors = 1, 1, 1
    k = 4 * n + width + regressors
    memory = np.zeros(1 + 2 * n + width + regressors + 2 * k)
    sample_step(memory, np.zeros(2 * n), np.zeros((1, width)), np.zeros((1, regressors)),
                np.zeros(n), True, n, 1e-3, 0.5, True, np.zeros((regressors, 5 * n)),
                np.empty_like(memory), np.empty(k))
