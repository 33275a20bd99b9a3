"""What the compensator does every period before the network's cycle, compiled in one call.

From the arm's state x = [q, q̇], the reference x_d = [q_d, q̇_d] and q̈_d, every input kind
the networks see is linear in z = [x, x_d, q̈_d]; their rows stack into one matrix
(:class:`~sot2_drake.core.fuzzy.inputs.InputMap`; its module's ``form_inputs`` is the NumPy
reference). :func:`form_inputs` computes that product and cuts it into the antecedent inputs,
the teaching signal and the TSK regressors of every network, and, in the same compiled loop,
the update's two checks: is the state finite, and is the torque reaching the arm saturated
(|τ_i| ≥ limit_i on a joint) or cut off (exactly zero on every joint). In NumPy and Drake's
Python these are ~15 small calls (~6 µs per period at 3 DOF); compiled, one (~2 µs).

The matrix product is a sequential sum over z per row, so an input whose row has more than two
non-zero entries (q̇_r, q̈_r, s) can differ from NumPy's BLAS product in the last bit; the
paper's [e, ė, q, q̇] (rows with one or two entries ±1) are exact.
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core.fuzzy.inputs import CUT_OFF, NON_FINITE, RUNNING, SATURATED
from sot2_drake.core.jit import numba

__all__ = ["AVAILABLE", "RUNNING", "SATURATED", "CUT_OFF", "NON_FINITE", "form_inputs",
           "warm_up"]

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (else the compensator keeps its NumPy path)."""



def form_inputs(
    x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray, matrix: np.ndarray, k_in: int,
    whole_arm: bool, applied: np.ndarray, limits: np.ndarray, check_applied: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(features, signal, ξ, status) of every network from ``matrix`` @ [x, x_d, q̈_d].

    ``matrix``: (rows, 5n) float64, C order: whole arm, kind-major rows (k_in antecedent kinds,
    the signal, then the regressors; each n rows); per joint, joint-major (n blocks of the
    kinds). Shapes returned: whole arm (1, k_in·n), (1, n), (1, rest); per joint (n, k_in),
    (n, 1), (n, rest). ``status``: :data:`NON_FINITE` (and empty arrays) if ``x`` is not
    finite; else, when ``check_applied``, :data:`SATURATED` / :data:`CUT_OFF` /
    :data:`RUNNING` for ``applied`` against ``limits``; :data:`RUNNING` otherwise. Compiled
    with numba when it is installed (then every array must be float64 and contiguous: numba
    raises ``TypeError`` otherwise); interpreted, and slow, without it (the compensator then
    keeps its NumPy path)."""
    n = a_d.size
    for value in x:
        if not math.isfinite(value):
            empty = np.zeros((0, 0))
            return empty, empty, empty, -1
    z = np.empty(5 * n)
    z[: 2 * n] = x
    z[2 * n : 4 * n] = x_d
    z[4 * n :] = a_d
    rows = matrix.shape[0]
    values = np.empty(rows)
    for i in range(rows):
        total = 0.0
        for j in range(5 * n):
            total += matrix[i, j] * z[j]
        values[i] = total
    status = 0
    if check_applied:
        all_zero = True
        for i in range(n):
            if abs(applied[i]) >= limits[i]:
                status = 1
            if applied[i] != 0.0:
                all_zero = False
        if status == 0 and all_zero:
            status = 2
    if whole_arm:
        a, b = k_in * n, (k_in + 1) * n
        return (values[:a].copy().reshape(1, a), values[a:b].copy().reshape(1, n),
                values[b:].copy().reshape(1, rows - b), status)
    table = values.reshape(n, rows // n)
    return (np.ascontiguousarray(table[:, :k_in]),
            np.ascontiguousarray(table[:, k_in : k_in + 1]),
            np.ascontiguousarray(table[:, k_in + 1 :]), status)


if AVAILABLE:
    form_inputs = numba.njit(cache=True)(form_inputs)


def warm_up() -> None:
    """Compiles (or loads from the on-disk cache) :func:`form_inputs` for both structures."""
    if not AVAILABLE:
        return
    n = 1
    for whole_arm in (True, False):
        form_inputs(np.zeros(2 * n), np.zeros(2 * n), np.zeros(n), np.zeros((2, 5 * n)), 1,
                    whole_arm, np.zeros(n), np.ones(n), True)

