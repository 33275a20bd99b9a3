"""The compiled composite fit of the self-evolving cycle (``numba.njit(cache=True)``), called by
:mod:`sot2_drake.core.fuzzy.cycle_kernel`: :func:`sot2_drake.core.fuzzy.composite.composite_update`
operation for operation. Also holds :func:`dot2`, the two-lane dot product the loops use wherever
NumPy's ``einsum`` sums a contiguous pair.
"""

from __future__ import annotations

import numpy as np

from sot2_drake.core.jit import jit as _jit


@_jit
def dot2(a, b):
    """``Σ a_i b_i`` as NumPy's ``einsum`` computes it on a contiguous pair (baseline SSE: two
    lanes, even and odd terms, each a multiply then an add, then lane 0 + lane 1; exact for
    fewer than 8 terms, an approximation of its unrolled loop beyond)."""
    even = 0.0
    odd = 0.0
    for i in range(a.shape[0]):
        if i % 2 == 0:
            even = even + a[i] * b[i]
        else:
            odd = odd + a[i] * b[i]
    return even + odd


@_jit
def _local_rls(fit, cov, act, psi, xis, target, scale, forgetting, cap, nr):
    """In place: one firing-weighted RLS step of the first ``nr`` rules' fitted consequents
    towards ``target`` (``composite.local_rls_update``, operation for operation)."""
    nb = fit.shape[0]
    nw = fit.shape[2]
    np_ = scale.shape[0]
    nm = nw // np_
    z = np.empty(np_)
    pz = np.empty(np_)
    gain = np.empty(np_)
    wz = np.empty((np_, nm))
    upd = np.empty((np_, np_))
    for b in range(nb):
        z[0] = 1.0 / scale[0]
        for p in range(1, np_):
            z[p] = xis[b, p - 1] / scale[p]
        for j in range(nr):
            a = psi[b, j]
            if not act[b, j] or not a >= 1e-6:
                continue
            for p in range(np_):
                pz[p] = dot2(cov[b, j, p], z)
            lam = 1.0 - (1.0 - forgetting) * a
            denom = lam + a * dot2(z, pz)
            ratio = a / denom
            for p in range(np_):
                gain[p] = ratio * pz[p]
                for v in range(nm):
                    wz[p, v] = fit[b, j, p * nm + v] * scale[p]
            for v in range(nm):
                pred = 0.0
                for p in range(np_):
                    pred = pred + z[p] * wz[p, v]
                err = target[b, v] - pred
                for p in range(np_):
                    wz[p, v] = wz[p, v] + gain[p] * err
            for p in range(np_):
                for v in range(nm):
                    fit[b, j, p * nm + v] = wz[p, v] / scale[p]
            trace = 0.0
            for p in range(np_):
                for q in range(np_):
                    upd[p, q] = cov[b, j, p, q] - gain[p] * pz[q]
                trace = trace + upd[p, p]
            div = lam if trace / lam <= cap else 1.0
            for p in range(np_):
                for q in range(np_):
                    upd[p, q] = upd[p, q] / div
            for p in range(np_):
                for q in range(np_):
                    cov[b, j, p, q] = 0.5 * (upd[p, q] + upd[q, p])


@_jit
def _slot_prediction(fit, b, j, v, xis, scale, nm):
    """Slot j's fitted output υ at ξ̃ (``einsum('bp,bpm->bm', z, F_j·scale)`` of the reference,
    a sequential sum over p with z_0 = 1/scale_0)."""
    acc = (1.0 / scale[0]) * (fit[b, j, v] * scale[0])
    for p in range(1, scale.shape[0]):
        acc = acc + (xis[b, p - 1] / scale[p]) * (fit[b, j, p * nm + v] * scale[p])
    return acc


@_jit
def composite_fit(fit, cov, act, psi, xis, target, scale, forgetting, cap, nr, order,
                   global_forgetting, used):
    """In place: ``composite.composite_update`` on ``fit`` ``(B, R+G, P·m)``, ``cov``
    ``(B, R+G, P, P)``, ``order`` 0 (the rules alone), 1 (global first) or 2 (local first). No
    rule from slot ``used`` on is active (their zero firing adds exact zeros: skipped)."""
    if order == 0:
        _local_rls(fit, cov, act, psi, xis, target, scale, forgetting, cap, nr)
        return
    nb = fit.shape[0]
    nw = fit.shape[2]
    np_ = scale.shape[0]
    nm = nw // np_
    one = np.ones((nb, 1))
    on = np.ones((nb, 1), dtype=np.bool_)
    left = np.empty((nb, nm))
    if order == 2:
        _local_rls(fit, cov, act, psi, xis, target, scale, forgetting, cap, nr)
        for b in range(nb):
            for v in range(nm):
                # einsum('br,brm->bm', a, the rules' predictions)
                total = 0.0
                for j in range(used):
                    a = psi[b, j] if act[b, j] else 0.0
                    total = total + a * _slot_prediction(fit, b, j, v, xis, scale, nm)
                left[b, v] = target[b, v] - total
        _local_rls(fit[:, nr:], cov[:, nr:], on, one, xis, left, scale, global_forgetting,
                   cap, 1)
        return
    _local_rls(fit[:, nr:], cov[:, nr:], on, one, xis, target, scale, global_forgetting, cap, 1)
    for b in range(nb):
        for v in range(nm):
            left[b, v] = target[b, v] - _slot_prediction(fit, b, nr, v, xis, scale, nm)
    _local_rls(fit, cov, act, psi, xis, left, scale, forgetting, cap, nr)
