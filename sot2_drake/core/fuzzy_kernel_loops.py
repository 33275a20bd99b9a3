"""The compiled loops of the fuzzy cycle (``numba.njit(cache=True)``), one loop nest per
entry point of :mod:`sot2_drake.core.fuzzy_kernel`, which documents what they compute and how
their floating point follows the NumPy reference. Without numba the functions are plain Python
(never called on the hot path: the kernel then reports itself unavailable).
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core.fuzzy_types import TINY_SUM as _TINY_SUM
from sot2_drake.core.type_reduction_kernel import km_network, km_size, km_views, mean_last

try:
    import numba
    from llvmlite import ir as _ir
    from numba import types as _types
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic
except ImportError:  # pragma: no cover - exercised in a subprocess by the tests
    numba = None
    _types = None

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (the kernel can run at all)."""

# --------------------------------------------------------------------------------------------
# numba plumbing
# --------------------------------------------------------------------------------------------

if AVAILABLE:
    _jit = numba.njit(cache=True, error_model="numpy", nogil=True)

    @_intrinsic
    def _fma(typingctx, a, b, c):
        """Fused ``a·b + c`` (one rounding), the ``llvm.fma.f64`` intrinsic."""
        if not all(t == _types.float64 for t in (a, b, c)):
            return None
        sig = _types.float64(_types.float64, _types.float64, _types.float64)

        def codegen(context, builder, signature, args):
            dbl = _ir.DoubleType()
            fnty = _ir.FunctionType(dbl, [dbl, dbl, dbl])
            fn = _cgutils.get_or_insert_function(builder.module, fnty, "llvm.fma.f64")
            return builder.call(fn, args)

        return sig, codegen

else:  # pragma: no cover - plain Python stand-ins so that the module imports without numba

    def _jit(func):
        return func

    def _fma(a, b, c):
        return a * b + c


# Configuration vector (float64, read-only, one argument to keep the call cheap): 19 scalars
# (codes, thresholds, rates, shape, the exponent 2.0), then θ_M (d), Δσ (d), the width floor
# (d) and ln K for K = 0..R (R+1, NaN at 0).
_C_REDUCER, _C_EXACT, _C_LITERAL, _C_NEWEST, _C_OPE, _C_REPLACE = range(6)
_C_A1, _C_A2, _C_ETA_C, _C_ETA_S, _C_ETA_W, _C_EPS, _C_ES, _C_LIMIT = range(6, 14)
_C_B, _C_R, _C_D, _C_M, _C_TWO = range(14, 19)
_C_HEAD = 19

_NAN = math.nan
_INF = math.inf

REDUCER_CODES = {"q_factor": 0.0, "nie_tan": 1.0, "karnik_mendel": 2.0}
"""The type reducer's code in the configuration vectors (paper and self-evolving kernels)."""
_KM = 2


# --------------------------------------------------------------------------------------------
# Kernel
# --------------------------------------------------------------------------------------------


@_jit
def _forward_upto(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb, used):
    """Eqs. (27)-(30) into the scratch arrays (the NumPy ``_forward``, scalar loops).

    ``mode``: the reducer's code (:data:`REDUCER_CODES`). ``logf``/``f``: ``(B, 2, R)``
    (0 = upper, 1 = lower; ``f`` possibly shifted); ``coef``: ``(B, 2)`` q-factor
    ``((1-q)/S̄, q/S)`` or Nie-Tan ``(1/S, 1/S)``; ``psi``: ``(B, R)`` (Karnik-Mendel: the
    mean over outputs of its per-output activations); ``y``: ``(B, m)``; ``kmb``: the
    Karnik-Mendel scratch (``type_reduction_kernel.km_views``; empty for the other reducers).
    ``used``: no rule from this slot on is active, so their firing is zero without computing
    it (the sums skip only exact zeros: the same bits); Karnik-Mendel always sees every slot.
    """
    nb, nr, nd = c.shape
    nm = w.shape[2]
    if mode == _KM or used > nr:
        used = nr
    for b in range(nb):
        for j in range(used, nr):
            logf[b, 0, j] = -_INF
            logf[b, 1, j] = -_INF
            f[b, 0, j] = 0.0
            f[b, 1, j] = 0.0
            psi[b, j] = 0.0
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
        psik, up, qs, kmv, order, suf = km_views(kmb, nb, nr, nm)
        for b in range(nb):
            km_network(f[b, 1], f[b, 0], w[b], y[b], psik[b], up[b], qs[b], kmv[b], order, suf)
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
def _forward(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb):
    """:func:`_forward_upto` over every slot."""
    _forward_upto(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb, c.shape[1])


@_jit
def _core(c, s, w, act, q, cycle, x, e, cfg):
    """One cycle in place on fresh copies ``c, s, w, act`` of the bank; returns ``y, kd,
    change``."""
    nb, nr, nd = c.shape
    nm = w.shape[2]
    mode = int(cfg[_C_REDUCER])
    km = mode == _KM
    exact = cfg[_C_EXACT] != 0.0
    literal = cfg[_C_LITERAL] != 0.0
    newest = cfg[_C_NEWEST] != 0.0
    plus_output = cfg[_C_OPE] != 0.0
    replace = cfg[_C_REPLACE] != 0.0
    a1 = cfg[_C_A1]
    a2 = cfg[_C_A2]
    eta_c = cfg[_C_ETA_C]
    eta_s = cfg[_C_ETA_S]
    eta_w = cfg[_C_ETA_W]
    eps = cfg[_C_EPS]
    es = cfg[_C_ES]
    limit = cfg[_C_LIMIT]
    theta = cfg[_C_HEAD : _C_HEAD + nd]
    dsig = cfg[_C_HEAD + nd : _C_HEAD + 2 * nd]
    floor = cfg[_C_HEAD + 2 * nd : _C_HEAD + 3 * nd]
    log_k = cfg[_C_HEAD + 3 * nd :]

    logf = np.empty((nb, 2, nr))
    f = np.empty((nb, 2, nr))
    coef = np.empty((nb, 2))
    psi = np.empty((nb, nr))
    y = np.empty((nb, nm))
    kd = np.empty(nb)
    change = np.zeros(nb, dtype=np.int8)
    kcount = np.empty(nb, dtype=np.int64)
    kmb = np.empty(km_size(nb, nr, nm)) if km else kd[:0]  # Karnik-Mendel's scratch
    if km:
        psik, up, qs, kmv, _, _ = km_views(kmb, nb, nr, nm)

    # (31)-(33): the index and the structural decision (the Python-scalar code of fuzzy.step).
    tg = float(cycle) if cycle > 2 else 2.0
    # ln²T_g as Python's `math.log(tg) ** 2` computes it: libm pow, which is not always the
    # correctly rounded x·x. The exponent is read from cfg so that LLVM cannot fold
    # pow(x, 2.0) into x·x.
    lt2 = math.pow(math.log(tg), cfg[_C_TWO])
    r_grow = nr + 1 if replace else nr
    restructure = False
    for b in range(nb):
        kk = 0
        for j in range(nr):
            if act[b, j]:
                kk += 1
        kcount[b] = kk
        if kk == 0:
            kd[b] = _NAN
        elif literal:
            kd[b] = (kk - 1) ** 2 * (lt2 / (2.0 * tg)) / kk
        else:
            ee = 0.0
            for v in range(nm):
                ee = _fma(e[b, v], e[b, v], ee)
            if es != 1.0:
                ee = ee / (es * es)
            a = kk * lt2 - log_k[kk]
            kd[b] = a / (a + (0.5 * tg) * ee + tg * eps)
        kv = kd[b]
        if kk == 0 or (kv < a1 and kk < r_grow) or (kv > a2 and kk > 1):
            restructure = True

    # (34)-(36): at most one structural change per network (NumPy `_restructure`).
    if restructure:
        for b in range(nb):
            for j in range(nr):
                if not act[b, j]:
                    for i in range(nd):
                        s[b, j, i] = theta[i]
        grow = np.zeros(nb, dtype=np.bool_)
        remove = np.zeros(nb, dtype=np.bool_)
        any_grow = False
        any_remove = False
        for b in range(nb):
            kk = kcount[b]
            kv = kd[b]
            g = kk == 0 or kv < a1
            p = (not g) and kv > a2 and kk > 1
            rep = False
            if g and kk >= nr:
                if replace:
                    rep = True
                else:
                    g = False
            grow[b] = g
            remove[b] = p or rep
            change[b] = (1 if g else 0) - (1 if p else 0)
            any_grow = any_grow or g
            any_remove = any_remove or p or rep
        if any_remove:
            _forward(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb)
            for b in range(nb):
                if not remove[b]:
                    continue
                victim = 0
                best = _INF
                for j in range(nr):
                    if act[b, j] and psi[b, j] < best:
                        best = psi[b, j]
                        victim = j
                for j in range(victim, nr - 1):
                    for i in range(nd):
                        c[b, j, i] = c[b, j + 1, i]
                        s[b, j, i] = s[b, j + 1, i]
                    for v in range(nm):
                        w[b, j, v] = w[b, j + 1, v]
                    act[b, j] = act[b, j + 1]
                for i in range(nd):
                    c[b, nr - 1, i] = 0.0
                    s[b, nr - 1, i] = theta[i]
                for v in range(nm):
                    w[b, nr - 1, v] = 0.0
                act[b, nr - 1] = False
        if any_grow:
            if plus_output:
                _forward(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb)
            for b in range(nb):
                if not grow[b]:
                    continue
                slot = -1
                last = -1
                for j in range(nr):
                    if act[b, j]:
                        last = j
                    elif slot < 0:
                        slot = j
                if slot < 0:  # cannot happen (growth at capacity is skipped or replaces)
                    slot = 0
                for i in range(nd):
                    c[b, slot, i] = x[b, i]
                    if newest and last >= 0:
                        s[b, slot, i] = s[b, last, i]
                    else:
                        s[b, slot, i] = theta[i]
                for v in range(nm):
                    extra = y[b, v] if (plus_output and last >= 0) else 0.0
                    w[b, slot, v] = e[b, v] + extra
                act[b, slot] = True

    # (27)-(30) with the post-structure parameters: the output of this cycle.
    _forward(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb)

    # (37)-(38): one gradient step (the pre-update w is needed by both forms).
    if not exact:
        for b in range(nb):
            for j in range(nr):
                ph = psi[b, j]
                we = 0.0
                if km:  # Σ_υ (ω_jυ ψ_jυ(1-ψ_jυ)) e_υ
                    for v in range(nm):
                        pk = psik[b, j, v]
                        we = _fma(w[b, j, v] * (pk - pk * pk), e[b, v], we)
                    g = we
                else:
                    for v in range(nm):
                        we = _fma(w[b, j, v], e[b, v], we)
                    g = we * (ph - ph * ph)
                for i in range(nd):
                    sv = s[b, j, i]
                    r_ = (x[b, i] - c[b, j, i]) / sv
                    gu = (r_ / sv) * g
                    c[b, j, i] = c[b, j, i] + eta_c * gu
                    s[b, j, i] = sv + (eta_s * gu) * r_
    else:
        ge = np.empty((2, nr))
        yb = np.empty((2, nm))
        for b in range(nb):
            if km:  # fuzzy._log_sensitivities at the active switch points
                for j in range(nr):
                    gu = 0.0
                    gl = 0.0
                    for v in range(nm):
                        a_l = qs[b, 0, j, v] * (w[b, j, v] - kmv[b, v, 0])
                        a_r = qs[b, 1, j, v] * (w[b, j, v] - kmv[b, v, 1])
                        ul = up[b, 0, j, v] != 0.0
                        ur = up[b, 1, j, v] != 0.0
                        gu = _fma(0.5 * ((a_l if ul else 0.0) + (a_r if ur else 0.0)), e[b, v],
                                  gu)
                        gl = _fma(0.5 * ((0.0 if ul else a_l) + (0.0 if ur else a_r)), e[b, v],
                                  gl)
                    ge[0, j] = gu
                    ge[1, j] = gl
            elif mode == 0:  # y of each branch, with φ = f / Σf
                for k in range(2):
                    tot = 0.0
                    for j in range(nr):
                        tot += f[b, k, j]
                    for v in range(nm):
                        acc = 0.0
                        for j in range(nr):
                            acc = _fma(f[b, k, j] / tot, w[b, j, v], acc)
                        yb[k, v] = acc
            else:
                for k in range(2):
                    for v in range(nm):
                        yb[k, v] = y[b, v]
            for k in range(2 if not km else 0):
                ck = coef[b, k]
                for j in range(nr):
                    wphi = ck * f[b, k, j]
                    acc = 0.0
                    for v in range(nm):
                        acc = _fma(wphi * (w[b, j, v] - yb[k, v]), e[b, v], acc)
                    ge[k, j] = acc
            for j in range(nr):
                if not act[b, j]:
                    continue
                gu = ge[0, j]
                gl = ge[1, j]
                for i in range(nd):
                    sv = s[b, j, i]
                    su = sv + dsig[i]
                    sl = sv - dsig[i]
                    iu = gu / (su * su)
                    il = gl / (sl * sl)
                    df = x[b, i] - c[b, j, i]
                    c[b, j, i] = c[b, j, i] + (eta_c * (iu + il)) * df
                    s[b, j, i] = sv + (eta_s * (iu / su + il / sl)) * (df * df)
    # Width floor, weight step and limit.
    for b in range(nb):
        for j in range(nr):
            for i in range(nd):
                if s[b, j, i] < floor[i]:
                    s[b, j, i] = floor[i]
            ph = psi[b, j]
            for v in range(nm):
                if km:
                    ph = psik[b, j, v]
                wv = w[b, j, v] + ph * (eta_w * e[b, v])
                if limit != _INF:
                    if wv < -limit:
                        wv = -limit
                    elif wv > limit:
                        wv = limit
                w[b, j, v] = wv
    return y, kd, change


@_jit
def _check(c, s, w, act, q, x, e, cfg):
    nb, nr, nd = c.shape
    nm = w.shape[2]
    if s.shape != c.shape or w.shape[0] != nb or w.shape[1] != nr or act.shape != (nb, nr):
        raise ValueError("fuzzy_kernel: inconsistent rule bank shapes")
    if q.shape[0] != nb or x.shape != (nb, nd) or e.shape != (nb, nm):
        raise ValueError("fuzzy_kernel: q, x or e does not match the rule bank")
    if (
        cfg.shape[0] != _C_HEAD + 3 * nd + nr + 1
        or int(cfg[_C_B]) != nb
        or int(cfg[_C_R]) != nr
        or int(cfg[_C_D]) != nd
        or int(cfg[_C_M]) != nm
    ):
        raise ValueError("fuzzy_kernel: the configuration does not match the rule bank")


@_jit
def _bank_kernel(c, s, w, act, q, cycle, x, e, cfg):
    _check(c, s, w, act, q, x, e, cfg)
    nb, nr, nd = c.shape
    nm = w.shape[2]
    oc = np.empty((nb, nr, nd))
    os_ = np.empty((nb, nr, nd))
    ow = np.empty((nb, nr, nm))
    oact = np.empty((nb, nr), dtype=np.bool_)
    oq = np.empty(nb)
    for b in range(nb):
        oq[b] = q[b]
        for j in range(nr):
            oact[b, j] = act[b, j]
            for i in range(nd):
                oc[b, j, i] = c[b, j, i]
                os_[b, j, i] = s[b, j, i]
            for v in range(nm):
                ow[b, j, v] = w[b, j, v]
    y, kd, change = _core(oc, os_, ow, oact, oq, cycle, x, e, cfg)
    return oc, os_, ow, oact, oq, y, kd, change


@_jit
def _packed_kernel(vector, x, e, cfg):
    """Returns ``(out, change)``, ``out = [new vector | y (B·m) | k_d (B) | num_rules (B)]``."""
    nb = int(cfg[_C_B])
    nr = int(cfg[_C_R])
    nd = int(cfg[_C_D])
    nm = int(cfg[_C_M])
    brd = nb * nr * nd
    tail = 2 * brd + nb * nr * nm
    br = nb * nr
    n = tail + br + nb + 1
    if vector.shape[0] != n:
        raise ValueError("fuzzy_kernel: the packed vector does not match the configuration")
    out = np.empty(n + nb * nm + 2 * nb)
    for i in range(tail):
        out[i] = vector[i]
    oc = out[:brd].reshape((nb, nr, nd))
    os_ = out[brd : 2 * brd].reshape((nb, nr, nd))
    ow = out[2 * brd : tail].reshape((nb, nr, nm))
    oact = np.empty((nb, nr), dtype=np.bool_)
    for b in range(nb):
        for j in range(nr):
            oact[b, j] = vector[tail + b * nr + j] > 0.5
    oq = out[tail + br : tail + br + nb]
    for b in range(nb):
        oq[b] = vector[tail + br + b]
    cycle = int(np.rint(vector[n - 1]))  # RuleBank.unpack: int(round(v[-1]))
    _check(oc, os_, ow, oact, oq, x, e, cfg)
    y, kd, change = _core(oc, os_, ow, oact, oq, cycle, x, e, cfg)
    for b in range(nb):
        rules = 0.0
        for j in range(nr):
            if oact[b, j]:
                out[tail + b * nr + j] = 1.0
                rules += 1.0
            else:
                out[tail + b * nr + j] = 0.0
        for v in range(nm):
            out[n + b * nm + v] = y[b, v]
        out[n + nb * nm + b] = kd[b]
        out[n + nb * nm + nb + b] = rules
    out[n - 1] = float(cycle + 1)
    return out, change


@_jit
def _output_kernel(c, s, w, act, q, x, cfg):
    """Eqs. (27)-(30) alone: the network output ``y`` ``(B, m)`` for the bank as it is."""
    nb, nr, nd = c.shape
    nm = w.shape[2]
    if int(cfg[_C_B]) != nb or int(cfg[_C_R]) != nr or int(cfg[_C_D]) != nd or (
        int(cfg[_C_M]) != nm or x.shape[0] != nb or x.shape[1] != nd
    ):
        raise ValueError("fuzzy_kernel: the configuration does not match the rule bank")
    dsig = cfg[_C_HEAD + nd : _C_HEAD + 2 * nd]
    logf = np.empty((nb, 2, nr))
    f = np.empty((nb, 2, nr))
    coef = np.empty((nb, 2))
    psi = np.empty((nb, nr))
    y = np.empty((nb, nm))
    mode = int(cfg[_C_REDUCER])
    kmb = np.empty(km_size(nb, nr, nm)) if mode == _KM else coef[0, :0]
    _forward(c, s, w, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb)
    return y


# --------------------------------------------------------------------------------------------
