"""The type reducers (29)-(30) in NumPy: the q-factor, Nie-Tan and the exact Karnik-Mendel
centroid interval, the reference of :mod:`sot2_drake.core.fuzzy.type_reduction_kernel`.

Karnik-Mendel ties: where several switch points give the optimal centroid (rules whose
consequent equals it, e.g. weights clipped to the same bound; or ``f̄_j = f_j``), the interval
is the same whichever is taken but the firing levels it picks (so the activations) are not. The
first switch point whose centroid is within ``KM_TIE·max_j|ω_jυ|`` (≈ 9e-13 relative) of the
optimum is taken, rather than the one the round-off favours, so that the compiled kernel and
this code agree.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sot2_drake.core.fuzzy.network import KM_TIE, TYPE_REDUCERS

__all__ = ["interval_of", "karnik_mendel_interval", "km_core", "type_reduce"]


def km_core(fl: np.ndarray, fu: np.ndarray, w: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact KM by enumerating the R+1 switch points of each output.

    ``fl, fu``: ``(..., R)``; ``w``: ``(..., R, m)``. Returns ``y_l, y_r`` ``(..., m)``, the
    per-rule "upper firing chosen" masks ``up_l, up_r`` ``(..., R, m)`` and the denominators
    ``den_l, den_r`` ``(..., m)`` of the active switch points.
    """
    r = w.shape[-2]
    order = np.argsort(w, axis=-2, kind="stable")
    ws = np.take_along_axis(w, order, axis=-2)
    fls = np.take_along_axis(np.broadcast_to(fl[..., None], w.shape), order, axis=-2)
    fus = np.take_along_axis(np.broadcast_to(fu[..., None], w.shape), order, axis=-2)
    zero = np.zeros(w.shape[:-2] + (1, w.shape[-1]))

    def prefix(a: np.ndarray) -> np.ndarray:  # [k] = Σ_{j<k} a_j, k = 0..R
        return np.concatenate((zero, np.cumsum(a, axis=-2)), axis=-2)

    def suffix(a: np.ndarray) -> np.ndarray:  # [k] = Σ_{j>=k} a_j, k = 0..R
        return np.concatenate((np.cumsum(a[..., ::-1, :], axis=-2)[..., ::-1, :], zero), axis=-2)

    fuw, flw = fus * ws, fls * ws
    # y_l: the k smallest consequents take the upper firing, the rest the lower one.
    num_l, den_l = prefix(fuw) + suffix(flw), prefix(fus) + suffix(fls)
    # y_r: the k smallest consequents take the lower firing, the rest the upper one.
    num_r, den_r = prefix(flw) + suffix(fuw), prefix(fls) + suffix(fus)
    ok_l, ok_r = den_l > 0, den_r > 0
    cand_l = np.where(ok_l, num_l / np.where(ok_l, den_l, 1.0), np.inf)
    cand_r = np.where(ok_r, num_r / np.where(ok_r, den_r, 1.0), -np.inf)
    kl = np.argmin(cand_l, axis=-2)[..., None, :]
    kr = np.argmax(cand_r, axis=-2)[..., None, :]
    y_l = np.take_along_axis(cand_l, kl, axis=-2)
    y_r = np.take_along_axis(cand_r, kr, axis=-2)
    # Ties (equal consequents at the optimum: the centroid is the same whichever firing they
    # take): the first switch point within KM_TIE·max|ω| of the optimum, not the one round-off
    # favours, so that the activations ψ below do not hang on the last bits of the firing.
    tol = KM_TIE * np.abs(w).max(axis=-2, keepdims=True)
    kl = np.where(np.isnan(y_l), kl, np.argmax(cand_l <= y_l + tol, axis=-2)[..., None, :])
    kr = np.where(np.isnan(y_r), kr, np.argmax(cand_r >= y_r - tol, axis=-2)[..., None, :])
    y_l, y_r = y_l[..., 0, :], y_r[..., 0, :]
    dl = np.take_along_axis(den_l, kl, axis=-2)[..., 0, :]
    dr = np.take_along_axis(den_r, kr, axis=-2)[..., 0, :]
    empty = dl <= 0
    y_l = np.where(empty, np.nan, y_l)
    y_r = np.where(empty, np.nan, y_r)
    pos = np.arange(r)[:, None]
    up_l = np.empty(w.shape, dtype=bool)
    up_r = np.empty(w.shape, dtype=bool)
    np.put_along_axis(up_l, order, pos < kl, axis=-2)
    np.put_along_axis(up_r, order, pos >= kr, axis=-2)
    return y_l, y_r, up_l, up_r, dl, dr


def interval_of(core: Callable, f_lower: np.ndarray, f_upper: np.ndarray,
                consequents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`karnik_mendel_interval`'s arguments and result around ``core(fl, fu, w) →
    (y_l, y_r)`` on ``(..., R)`` firing levels and ``(..., R, m)`` consequents (the NumPy
    :func:`km_core`, or the compiled one of :mod:`~sot2_drake.core.fuzzy.type_reduction_kernel`)."""
    fl = np.asarray(f_lower, dtype=float)
    fu = np.asarray(f_upper, dtype=float)
    w = np.asarray(consequents, dtype=float)
    single = w.ndim == fl.ndim
    if single:
        w = w[..., None]
    fl, fu = np.broadcast_arrays(fl, fu)
    y_l, y_r = core(fl, fu, w)
    return (y_l[..., 0], y_r[..., 0]) if single else (y_l, y_r)


def karnik_mendel_interval(f_lower: np.ndarray, f_upper: np.ndarray, consequents: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Exact Karnik-Mendel centroid interval ``[y_l, y_r]`` (the type reducer option of (29)):
    ``min`` and ``max`` of ``Σ_j θ_j ω_j / Σ_j θ_j`` over ``θ_j ∈ [f_j, f̄_j]`` (:func:`km_core`)
    for ``(..., R)`` unnormalised firing levels ``0 <= f_j <= f̄_j`` and ``(..., R, m)``
    consequents (or ``(..., R)``: one output). ``(y_l, y_r)`` each ``(..., m)`` (or ``(...)``),
    NaN where every firing level is zero."""
    return interval_of(lambda fl, fu, w: km_core(fl, fu, w)[:2], f_lower, f_upper, consequents)


def type_reduce(f_lower: np.ndarray, f_upper: np.ndarray, weights: np.ndarray,
                q: float | np.ndarray = 0.5, reducer: str = "q_factor") -> np.ndarray:
    """Eqs. (29)-(30): type-reduced output ``(B, m)`` from unnormalised firing ``(B, R)``.

    ``"q_factor"``: ``y = (1-q) Σ ω φ̄ + q Σ ω φ``; ``"nie_tan"``:
    ``y = Σ ω (f̄+f) / Σ (f̄+f)``; ``"karnik_mendel"``: ``(y_l + y_r)/2``.
    """
    fl = np.asarray(f_lower, dtype=float)
    fu = np.asarray(f_upper, dtype=float)
    w = np.asarray(weights, dtype=float)
    if reducer == "q_factor":
        qv = np.broadcast_to(np.asarray(q, dtype=float), fl.shape[:-1])[..., None]
        y_up = np.vecmat(fu / fu.sum(axis=-1, keepdims=True), w)
        y_lo = np.vecmat(fl / fl.sum(axis=-1, keepdims=True), w)
        return (1.0 - qv) * y_up + qv * y_lo
    if reducer == "nie_tan":
        fs = fu + fl
        return np.vecmat(fs / fs.sum(axis=-1, keepdims=True), w)
    if reducer == "karnik_mendel":
        y_l, y_r = karnik_mendel_interval(fl, fu, w)
        return 0.5 * (y_l + y_r)
    raise ValueError(f"reducer must be one of {TYPE_REDUCERS}, got {reducer!r}")
