"""Exact Karnik–Mendel type reduction, compiled: the twin of
:func:`sot2_drake.core.fuzzy.type_reduction.km_core`.

Per output υ the consequents ω_jυ are sorted (stable, NaN last, as
``np.argsort(kind="stable")``) and all ``R+1`` switch points are enumerated,

    y_l = min_k (Σ_{i<k} f̄_(i) ω_(i) + Σ_{i≥k} f_(i) ω_(i)) / (Σ_{i<k} f̄_(i) + Σ_{i≥k} f_(i)),
    y_r = max_k (Σ_{i<k} f_(i) ω_(i) + Σ_{i≥k} f̄_(i) ω_(i)) / (Σ_{i<k} f_(i) + Σ_{i≥k} f̄_(i)),

with the reference's sums and choices (prefix sums from the smallest consequent up and suffix
sums from the largest down, as ``cumsum``; the first minimum / maximum as ``np.argmin`` /
``np.argmax``, a NaN winning; a switch point whose denominator is not > 0 excluded; the ties of
:mod:`~sot2_drake.core.fuzzy.type_reduction`), so the interval equals the reference's bit for
bit on the same firing levels. Enumerating is exact (the Karnik–Mendel iterations and EIASC
converge to the same interval) and needs no iteration count; per output it costs an insertion
sort (``O(R²)`` worst case, nothing allocated) and ``2(R+1)`` divisions.

:func:`km_network` is what the compiled forward pass
(:mod:`~sot2_drake.core.fuzzy.inference_kernel`) calls, into caller-owned scratch
(:func:`km_views` of one buffer of :func:`km_size` floats); :func:`karnik_mendel_interval` is
the compiled counterpart of the reference's public function.
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core.fuzzy.network import KM_TIE as _KM_TIE
from sot2_drake.core.fuzzy.type_reduction import interval_of
from sot2_drake.core.jit import AVAILABLE
from sot2_drake.core.jit import inline as _inline
from sot2_drake.core.jit import jit as _jit

__all__ = ["AVAILABLE", "karnik_mendel_interval", "km_network", "km_size", "km_views",
           "mean_last"]

_INF = math.inf
_NAN = math.nan


@_inline
def _before(a, b):
    """NumPy's sort order: ``a < b`` with NaN after every number."""
    return a < b or (b != b and a == a)


@_jit
def km_size(nb, nr, nm):
    """Floats of the scratch buffer :func:`km_views` lays out for ``B`` networks."""
    return nb * nr * nm + 2 * nb * nm + nr + 5 * (nr + 1)


@_inline
def km_views(buf, nb, nr, nm):
    """Views of ``buf`` (:func:`km_size` floats): ``psik`` ``(B, R, m)`` the activations,
    ``kmv`` ``(B, m, 2)`` the intervals ``(y_l, y_r)``, the sort and suffix scratch."""
    a = nb * nr * nm
    b = a + 2 * nb * nm
    psik = buf[:a].reshape((nb, nr, nm))
    kmv = buf[a:b].reshape((nb, nm, 2))
    order = buf[b : b + nr]
    suf = buf[b + nr : b + nr + 5 * (nr + 1)].reshape((5, nr + 1))
    return psik, kmv, order, suf


@_inline
def km_network(fl, fu, w, y, psik, kmv, order, suf):
    """Karnik–Mendel type reduction of one network (the ``karnik_mendel`` branch of
    :func:`~sot2_drake.core.fuzzy.inference.forward_pass`), per output υ: ``kmv[υ] = (y_l, y_r)``
    (NaN where every firing is zero), ``y[υ] = (y_l + y_r)/2`` (0 there) and ``psik[j, υ] =
    ½(θˡ_j/d_l + θʳ_j/d_r)`` (each 0 unless its ``d = Σθ > 0``) at the chosen switch points.
    ``fl, fu``: ``(R,)`` lower and upper firing levels; ``w``: ``(R, m)`` consequents;
    ``order`` ``(R,)`` and ``suf`` ``(5, R+1)``: float scratch (the rules by consequent, the
    suffix sums of f, f̄, fω, f̄ω, the sorted consequents).
    """
    nr, nm = w.shape
    ws = suf[4]
    for v in range(nm):
        wmax = 0.0  # max_j |ω_jυ| (NaN if any is NaN, as NumPy's max)
        for i in range(nr):  # stable insertion sort of the rule indices by w[:, v] (keys in ws)
            key = w[i, v]
            a = abs(key)
            if wmax == wmax and (a > wmax or a != a):
                wmax = a
            k = i - 1
            while k >= 0 and _before(key, ws[k]):
                order[k + 1] = order[k]
                ws[k + 1] = ws[k]
                k -= 1
            order[k + 1] = i
            ws[k + 1] = key
        # suffix sums S[k] = Σ_{i>=k}, as NumPy's cumsum of the reversed sequence (S[R] = 0)
        for r in range(4):
            suf[r, nr] = 0.0
        for i in range(nr - 1, -1, -1):
            j = int(order[i])
            a_fl = fl[j]
            a_fu = fu[j]
            wj = ws[i]
            if i == nr - 1:
                suf[0, i] = a_fl
                suf[1, i] = a_fu
                suf[2, i] = a_fl * wj
                suf[3, i] = a_fu * wj
            else:
                suf[0, i] = suf[0, i + 1] + a_fl
                suf[1, i] = suf[1, i + 1] + a_fu
                suf[2, i] = suf[2, i + 1] + a_fl * wj
                suf[3, i] = suf[3, i + 1] + a_fu * wj
        p_fl = 0.0
        p_fu = 0.0
        p_flw = 0.0
        p_fuw = 0.0
        best_l = _INF
        best_r = -_INF
        kl = 0
        kr = 0
        for k in range(nr + 1):
            if k > 0:  # prefix sums P[k] = Σ_{i<k}, as NumPy's cumsum (P[0] = 0)
                j = int(order[k - 1])
                a_fl = fl[j]
                a_fu = fu[j]
                wj = ws[k - 1]
                if k == 1:
                    p_fl = a_fl
                    p_fu = a_fu
                    p_flw = a_fl * wj
                    p_fuw = a_fu * wj
                else:
                    p_fl = p_fl + a_fl
                    p_fu = p_fu + a_fu
                    p_flw = p_flw + a_fl * wj
                    p_fuw = p_fuw + a_fu * wj
            den_l = p_fu + suf[0, k]
            den_r = p_fl + suf[1, k]
            cand_l = (p_fuw + suf[2, k]) / den_l if den_l > 0 else _INF
            cand_r = (p_flw + suf[3, k]) / den_r if den_r > 0 else -_INF
            # the first minimum / maximum, a NaN winning (np.argmin / np.argmax)
            if k == 0 or (best_l == best_l and (cand_l < best_l or cand_l != cand_l)):
                best_l = cand_l
                kl = k
            if k == 0 or (best_r == best_r and (cand_r > best_r or cand_r != cand_r)):
                best_r = cand_r
                kr = k
            suf[0, k] = cand_l  # (read: reused for the candidates and their denominators)
            suf[1, k] = cand_r
            suf[2, k] = den_l
            suf[3, k] = den_r
        # ties: the first switch point within KM_TIE·max|ω| of the optimum (km_core)
        tol = _KM_TIE * wmax
        if best_l == best_l:
            kl = 0
            for k in range(nr + 1):
                if suf[0, k] <= best_l + tol:
                    kl = k
                    break
        if best_r == best_r:
            kr = 0
            for k in range(nr + 1):
                if suf[1, k] >= best_r - tol:
                    kr = k
                    break
        den_bl = suf[2, kl]
        den_br = suf[3, kr]
        if den_bl <= 0:  # every firing level is zero
            best_l = _NAN
            best_r = _NAN
        # θ/Σθ at the chosen switch points: the k_l smallest consequents take f̄ for y_l,
        # those from position k_r on take f̄ for y_r
        for i in range(nr):
            j = int(order[i])
            ul = i < kl
            ur = i >= kr
            ql = (fu[j] if ul else fl[j]) / den_bl if den_bl > 0 else 0.0
            qr = (fu[j] if ur else fl[j]) / den_br if den_br > 0 else 0.0
            psik[j, v] = 0.5 * (ql + qr)
        y[v] = 0.5 * (best_l + best_r) if math.isfinite(best_l) else 0.0
        kmv[v, 0] = best_l
        kmv[v, 1] = best_r


@_jit
def mean_last(a, n):
    """``a[:n].mean()`` as NumPy computes it (pairwise sum: sequential below 8 terms, eight
    lanes up to 128, then divided by n)."""
    if n < 8:
        tot = 0.0
        for i in range(n):
            tot = tot + a[i]
        return tot / n
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 = r0 + a[i]
        r1 = r1 + a[i + 1]
        r2 = r2 + a[i + 2]
        r3 = r3 + a[i + 3]
        r4 = r4 + a[i + 4]
        r5 = r5 + a[i + 5]
        r6 = r6 + a[i + 6]
        r7 = r7 + a[i + 7]
        i += 8
    tot = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        tot = tot + a[i]
        i += 1
    return tot / n


@_jit
def _intervals(fl, fu, w, y_l, y_r, buf):
    nb, nr = fl.shape
    nm = w.shape[2]
    psik, kmv, order, suf = km_views(buf, 1, nr, nm)
    y = np.empty(nm)
    for b in range(nb):
        km_network(fl[b], fu[b], w[b], y, psik[0], kmv[0], order, suf)
        for v in range(nm):
            y_l[b, v] = kmv[0, v, 0]
            y_r[b, v] = kmv[0, v, 1]


def karnik_mendel_interval(f_lower: np.ndarray, f_upper: np.ndarray, consequents: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """The compiled :func:`sot2_drake.core.fuzzy.type_reduction.karnik_mendel_interval`: the
    same arguments, the same result, the same numbers."""
    if not AVAILABLE:
        raise RuntimeError("type_reduction_kernel: numba is not installed")
    return interval_of(_compiled_interval, f_lower, f_upper, consequents)


def _compiled_interval(fl: np.ndarray, fu: np.ndarray, w: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    if w.shape[:-1] != fl.shape:
        raise ValueError(f"consequents {w.shape} do not match the firing levels {fl.shape}")
    lead, r, m = fl.shape[:-1], fl.shape[-1], w.shape[-1]
    n = math.prod(lead)
    y_l, y_r = np.empty((n, m)), np.empty((n, m))
    _intervals(np.ascontiguousarray(fl).reshape(n, r), np.ascontiguousarray(fu).reshape(n, r),
               np.ascontiguousarray(w).reshape(n, r, m), y_l, y_r, np.empty(km_size(1, r, m)))
    return y_l.reshape(lead + (m,)), y_r.reshape(lead + (m,))
