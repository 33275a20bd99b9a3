"""The compiled inference (27)-(30): the twin of :mod:`sot2_drake.core.fuzzy.inference`, the
forward pass the compiled cycle runs and the network output alone (:func:`output_kernel`, what
``inference.network_output`` calls). Floating point: no fast-math, the NumPy reference's
formulas operation by operation, with one fused multiply-add per membership term.
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core.fuzzy.network import TINY_SUM as _TINY_SUM
from sot2_drake.core.fuzzy.type_reduction_kernel import km_network, km_size, km_views, mean_last
from sot2_drake.core.jit import AVAILABLE  # noqa: F401 (whether the kernels can run)
from sot2_drake.core.jit import fma as _fma
from sot2_drake.core.jit import jit as _jit

_INF = math.inf

REDUCER_CODES = {"q_factor": 0, "nie_tan": 1, "karnik_mendel": 2}
"""The type reducer's code the kernels take (``mode``; the cycle's in its options record)."""
KARNIK_MENDEL = _KM = REDUCER_CODES["karnik_mendel"]


@_jit
def forward_upto(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb, used):
    """Eqs. (27)-(30) into the scratch arrays (``inference.forward_pass``, scalar loops).

    ``mode``: the reducer's code (:data:`REDUCER_CODES`). ``logf``/``f``: ``(B, 2, R)``
    (0 = upper, 1 = lower; ``f`` possibly shifted); ``coef``: ``(B, 2)`` q-factor
    ``((1-q)/S̄, q/S)`` or Nie-Tan ``(1/S, 1/S)``; ``psi``: ``(B, R)`` (Karnik-Mendel: the mean
    over outputs); ``y``: ``(B, m)``; ``kmb``: the Karnik-Mendel scratch (``km_views``; empty
    for the others). No rule from slot ``used`` on is active: their zero firing is not
    computed (the sums skip only exact zeros: the same bits); Karnik-Mendel sees every slot."""
    nb, nr, nd = c.shape
    nm = w.shape[2]
    if mode == _KM or used > nr:
        used = nr
    logf[:, :, used:] = -_INF
    f[:, :, used:] = 0.0
    psi[:, used:] = 0.0
    # Type-1 (Δσ = 0): the lower branch is the upper one, bit for bit (the same operations on
    # the same numbers), so it is copied instead of computed a second time.
    type1 = True
    for i in range(nd):
        if dsig[i] != 0.0:
            type1 = False
    for b in range(nb):
        for j in range(used):
            if act[b, j]:
                lu = 0.0
                ll = 0.0
                if type1:
                    for i in range(nd):
                        df = x[b, i] - c[b, j, i]
                        su = s[b, j, i] + dsig[i]
                        lu = _fma(-0.5 / (su * su), df * df, lu)
                    ll = lu
                else:
                    for i in range(nd):
                        df = x[b, i] - c[b, j, i]
                        d2 = df * df
                        su = s[b, j, i] + dsig[i]
                        sl = s[b, j, i] - dsig[i]
                        lu = _fma(-0.5 / (su * su), d2, lu)
                        ll = _fma(-0.5 / (sl * sl), d2, ll)
                logf[b, 0, j] = lu
                logf[b, 1, j] = ll
            else:
                logf[b, 0, j] = -_INF
                logf[b, 1, j] = -_INF
    tiny = False
    if mode == 0:
        # q-factor: each branch normalised (and, if needed, shifted) on its own.
        for b in range(nb):
            for k in range(2):
                if k == 1 and type1:
                    for j in range(used):
                        f[b, 1, j] = f[b, 0, j]
                    coef[b, 1] = coef[b, 0]
                    continue
                tot = 0.0
                for j in range(used):
                    v = math.exp(logf[b, k, j])
                    f[b, k, j] = v
                    tot += v
                coef[b, k] = tot
                if tot < _TINY_SUM:
                    tiny = True
        for b in range(nb):
            q_up = abs(q[b] - 1.0)
            q_lo = abs(q[b])
            if not tiny:
                coef[b, 0] = q_up / coef[b, 0]
                coef[b, 1] = q_lo / coef[b, 1]
            else:
                for k in range(2):
                    mx = -_INF
                    for j in range(used):
                        if logf[b, k, j] > mx:
                            mx = logf[b, k, j]
                    if not math.isfinite(mx):
                        mx = 0.0
                    tot = 0.0
                    for j in range(used):
                        v = math.exp(logf[b, k, j] - mx)
                        f[b, k, j] = v
                        tot += v
                    inv = 1.0 / tot if tot > 0.0 else 0.0
                    coef[b, k] = (q_up if k == 0 else q_lo) * inv
            for j in range(used):
                psi[b, j] = _fma(coef[b, 1], f[b, 1, j], coef[b, 0] * f[b, 0, j])
    else:
        # Nie-Tan and Karnik-Mendel: one common shift (the upper maximum) for both branches.
        for b in range(nb):
            tot = 0.0
            for j in range(used):
                v = math.exp(logf[b, 0, j])
                f[b, 0, j] = v
                f[b, 1, j] = v if type1 else math.exp(logf[b, 1, j])
                tot += v
            if tot < _TINY_SUM:
                tiny = True
        for b in range(nb):
            if tiny:
                mx = -_INF
                for j in range(used):
                    if logf[b, 0, j] > mx:
                        mx = logf[b, 0, j]
                if not math.isfinite(mx):
                    mx = 0.0
                for k in range(2):
                    for j in range(used):
                        f[b, k, j] = math.exp(logf[b, k, j] - mx)
            if mode == _KM:
                continue
            tot = 0.0
            for j in range(used):
                tot += f[b, 0, j] + f[b, 1, j]
            inv = 1.0 / tot if tot > 0.0 else 0.0
            coef[b, 0] = inv
            coef[b, 1] = inv
            for j in range(used):
                psi[b, j] = (f[b, 0, j] + f[b, 1, j]) * inv
    if mode == _KM:  # the exact interval's midpoint; ψ for pruning: the mean over outputs
        psik, kmv, order, suf = km_views(kmb, nb, nr, nm)
        for b in range(nb):
            km_network(f[b, 1], f[b, 0], w[b], y[b], psik[b], kmv[b], order, suf)
            for j in range(used):
                psi[b, j] = mean_last(psik[b, j], nm)
        return
    for b in range(nb):
        for v in range(nm):
            acc = 0.0
            for j in range(used):
                acc = _fma(psi[b, j], w[b, j, v], acc)
            y[b, v] = acc


@_jit
def output_kernel(c, s, w, act, q, x, dsig, mode):
    """Eqs. (27)-(30) alone: the network output ``y`` ``(B, m)`` for the bank as it is
    (``mode``: the reducer's code, :data:`REDUCER_CODES`)."""
    nb, nr, nd = c.shape
    nm = w.shape[2]
    if x.shape[0] != nb or x.shape[1] != nd or dsig.shape[0] != nd:
        raise ValueError("output_kernel: x or the footprint does not match the rule bank")
    logf = np.empty((nb, 2, nr))
    f = np.empty((nb, 2, nr))
    coef = np.empty((nb, 2))
    psi = np.empty((nb, nr))
    y = np.empty((nb, nm))
    kmb = np.empty(km_size(nb, nr, nm)) if mode == _KM else coef[0, :0]
    forward_upto(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb, nr)
    return y
