"""The networks' inputs and the update's checks, compiled in one call: the twin of
:func:`sot2_drake.core.fuzzy.inputs.form_inputs` (~15 small calls in NumPy and Drake's Python,
~6 µs per period at 3 DOF; compiled, one, ~2 µs).

The matrix product is a sequential sum over z per row, so an input whose row has more than two
non-zero entries (q̇_r, q̈_r, s) can differ from NumPy's BLAS product in the last bit; the
paper's [e, ė, q, q̇] (rows with one or two entries ±1) are exact.
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core.fuzzy.inputs import CUT_OFF, NON_FINITE, RUNNING, SATURATED
from sot2_drake.core.jit import AVAILABLE, numba

__all__ = ["AVAILABLE", "RUNNING", "SATURATED", "CUT_OFF", "NON_FINITE", "form_inputs",
           "warm_up"]




def form_inputs(x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray, matrix: np.ndarray, k_in: int,
                whole_arm: bool, applied: np.ndarray, limits: np.ndarray, check_applied: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(features, signal, ξ, status) of every network from ``matrix`` @ [x, x_d, q̈_d].

    ``matrix``: (rows, 5n) float64, C order: whole arm, kind-major rows (k_in antecedent kinds,
    the signal, then the regressors; each n rows); per joint, joint-major (n blocks of the
    kinds). Shapes returned: whole arm (1, k_in·n), (1, n), (1, rest); per joint (n, k_in),
    (n, 1), (n, rest). ``status``: :data:`NON_FINITE` (and empty arrays) if ``x`` is not
    finite; else, when ``check_applied``, :data:`SATURATED` (|τ_i| ≥ limit_i on a joint) /
    :data:`CUT_OFF` (exactly zero on every joint) / :data:`RUNNING` for ``applied`` against
    ``limits``; :data:`RUNNING` otherwise. Every array must be float64 and contiguous (numba
    raises ``TypeError`` otherwise)."""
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

