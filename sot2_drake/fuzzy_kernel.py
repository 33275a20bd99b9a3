"""Fused numba kernel of one control cycle of the self-organizing IT2 fuzzy network.

:func:`sot2_drake.fuzzy.step` is written with NumPy on tiny arrays, so its cost is almost all
per-call overhead (~70 NumPy calls per cycle). This module implements the same cycle as one
compiled loop nest (``numba.njit(cache=True)``) and is what :func:`sot2_drake.fuzzy.step`
dispatches to when ``FuzzyParameters.kernel`` is ``"auto"`` (numba importable and the
configuration supported) or ``"numba"``. The NumPy implementation stays the reference: the
tests (``tests/test_fuzzy_kernel.py``) check that both give the same structural decisions and
the same numbers to round-off (``<= 1e-12``).

Supported configurations (everything else runs on the NumPy path under ``kernel="auto"``):

* ``type_reducer``: ``"q_factor"`` and ``"nie_tan"`` (not ``"karnik_mendel"``);
* ``gradient``: ``"paper"`` and ``"exact"``;
* ``index``: ``"ratio"`` and ``"literal"`` (not a callable), any ``experience_scale``;
* ``new_rule_width`` ``"preset"``/``"newest"``, ``new_rule_weight`` ``"error"``/
  ``"output_plus_error"``, ``at_capacity`` ``"skip"``/``"replace_least_active"``, any
  ``weight_limit``, any batch ``B``, type-1 (``Δσ = 0``) and type-2;
* ``adapt_q=False`` only.

Floating point: the kernel follows the NumPy formulas operation by operation (no fast-math),
including the order of the structural decisions, the batch-wide switch to the shifted
normalisation and the first-minimum choice of the rule to prune. The quantities that decide
the structure are computed as the NumPy path does: ``ln² T_g`` with libm ``pow`` like Python's
``math.log(T_g) ** 2`` (which is not always the correctly rounded ``x·x``), and ``eᵀe`` (like the
log firing sums) as a fused multiply-add chain, which is what NumPy's ``vecdot`` (OpenBLAS
``ddot``) computes for fewer than 16 terms. Other sums are sequential loops and ``exp`` is
libm's, so results can differ from NumPy in the last bits (amplified only where the problem
itself is ill-conditioned, e.g. the learning step for inputs thousands of widths away).

Two entry points:

* :func:`step` — same signature and result as :func:`sot2_drake.fuzzy.step`;
* :func:`step_packed` — on the flat :meth:`RuleBank.pack` vector the compensator stores as
  its discrete state: ``step_packed(vector, x, e, params) -> PackedStepResult(vector, y, k_d,
  change, num_rules)`` with no unpack/pack round trip (and a NumPy fallback when the kernel
  does not apply).

Neither mutates its inputs, and no returned array shares memory with them.

Compilation: each entry point is compiled on its first call (a few seconds) and cached on disk
next to this file (``__pycache__``; numba falls back to a user cache directory when that is not
writable), so later processes, e.g. the worker processes of ``sot2-drake paper``, load it in a
fraction of a second. :func:`warm_up` triggers it ahead of time.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import numpy as np

from sot2_drake.fuzzy import _TINY_SUM, FuzzyParameters, RuleBank, StepResult

try:
    import numba
    from llvmlite import ir as _ir
    from numba import types as _types
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic
except ImportError:  # pragma: no cover - exercised in a subprocess by the tests
    numba = None

__all__ = [
    "AVAILABLE",
    "SUPPORTED_GRADIENTS",
    "SUPPORTED_INDICES",
    "SUPPORTED_TYPE_REDUCERS",
    "PackedStepResult",
    "step",
    "step_packed",
    "unsupported_reason",
    "warm_up",
]

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (the kernel can run at all)."""

SUPPORTED_TYPE_REDUCERS = ("q_factor", "nie_tan")
SUPPORTED_GRADIENTS = ("paper", "exact")
SUPPORTED_INDICES = ("ratio", "literal")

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
_C_NIE_TAN, _C_EXACT, _C_LITERAL, _C_NEWEST, _C_OPE, _C_REPLACE = range(6)
_C_A1, _C_A2, _C_ETA_C, _C_ETA_S, _C_ETA_W, _C_EPS, _C_ES, _C_LIMIT = range(6, 14)
_C_B, _C_R, _C_D, _C_M, _C_TWO = range(14, 19)
_C_HEAD = 19

_NAN = math.nan
_INF = math.inf


# --------------------------------------------------------------------------------------------
# Kernel
# --------------------------------------------------------------------------------------------


@_jit
def _forward(c, s, w, act, q, x, dsig, nie_tan, logf, f, coef, psi, y):
    """Eqs. (27)-(30) into the scratch arrays (the NumPy ``_forward``, scalar loops).

    ``logf``/``f``: ``(B, 2, R)`` (0 = upper, 1 = lower; ``f`` possibly shifted); ``coef``:
    ``(B, 2)`` q-factor ``((1-q)/S̄, q/S)`` or Nie-Tan ``(1/S, 1/S)``; ``psi``: ``(B, R)``;
    ``y``: ``(B, m)``.
    """
    nb, nr, nd = c.shape
    nm = w.shape[2]
    for b in range(nb):
        for j in range(nr):
            if act[b, j]:
                lu = 0.0
                ll = 0.0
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
    if not nie_tan:
        # q-factor: each branch normalised (and, if needed, shifted) on its own.
        for b in range(nb):
            for k in range(2):
                tot = 0.0
                for j in range(nr):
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
                    for j in range(nr):
                        if logf[b, k, j] > mx:
                            mx = logf[b, k, j]
                    if not math.isfinite(mx):
                        mx = 0.0
                    tot = 0.0
                    for j in range(nr):
                        v = math.exp(logf[b, k, j] - mx)
                        f[b, k, j] = v
                        tot += v
                    inv = 1.0 / tot if tot > 0.0 else 0.0
                    coef[b, k] = (q_up if k == 0 else q_lo) * inv
            for j in range(nr):
                psi[b, j] = _fma(coef[b, 1], f[b, 1, j], coef[b, 0] * f[b, 0, j])
    else:
        # Nie-Tan: one common shift (the upper maximum) for both branches.
        for b in range(nb):
            tot = 0.0
            for j in range(nr):
                v = math.exp(logf[b, 0, j])
                f[b, 0, j] = v
                f[b, 1, j] = math.exp(logf[b, 1, j])
                tot += v
            if tot < _TINY_SUM:
                tiny = True
        for b in range(nb):
            if tiny:
                mx = -_INF
                for j in range(nr):
                    if logf[b, 0, j] > mx:
                        mx = logf[b, 0, j]
                if not math.isfinite(mx):
                    mx = 0.0
                for k in range(2):
                    for j in range(nr):
                        f[b, k, j] = math.exp(logf[b, k, j] - mx)
            tot = 0.0
            for j in range(nr):
                tot += f[b, 0, j] + f[b, 1, j]
            inv = 1.0 / tot if tot > 0.0 else 0.0
            coef[b, 0] = inv
            coef[b, 1] = inv
            for j in range(nr):
                psi[b, j] = (f[b, 0, j] + f[b, 1, j]) * inv
    for b in range(nb):
        for v in range(nm):
            acc = 0.0
            for j in range(nr):
                acc = _fma(psi[b, j], w[b, j, v], acc)
            y[b, v] = acc


@_jit
def _core(c, s, w, act, q, cycle, x, e, cfg):
    """One cycle in place on fresh copies ``c, s, w, act`` of the bank; returns ``y, kd,
    change``."""
    nb, nr, nd = c.shape
    nm = w.shape[2]
    nie_tan = cfg[_C_NIE_TAN] != 0.0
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
            _forward(c, s, w, act, q, x, dsig, nie_tan, logf, f, coef, psi, y)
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
                _forward(c, s, w, act, q, x, dsig, nie_tan, logf, f, coef, psi, y)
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
    _forward(c, s, w, act, q, x, dsig, nie_tan, logf, f, coef, psi, y)

    # (37)-(38): one gradient step (the pre-update w is needed by both forms).
    if not exact:
        for b in range(nb):
            for j in range(nr):
                ph = psi[b, j]
                we = 0.0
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
            if not nie_tan:  # y of each branch, with φ = f / Σf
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
            for k in range(2):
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
    _forward(c, s, w, act, q, x, dsig, cfg[_C_NIE_TAN] != 0.0, logf, f, coef, psi, y)
    return y


# --------------------------------------------------------------------------------------------
# Compilation (explicit signatures: read-only C arrays accept writable ones too, so one
# specialisation serves Drake's read-only state vectors and ordinary arrays alike)
# --------------------------------------------------------------------------------------------

_compiled: dict[str, float] = {}


def _signatures() -> dict[str, tuple[Any, ...]]:
    def ro(ndim: int, dtype: Any = _types.float64) -> Any:
        return _types.Array(dtype, ndim, "C", readonly=True)

    tail = (ro(2), ro(2), ro(1))  # x, e, cfg
    bank = (ro(3), ro(3), ro(3), ro(2, _types.boolean), ro(1))
    return {
        "bank": bank + (_types.int64,) + tail,
        "packed": (ro(1),) + tail,
        "output": bank + (ro(2), ro(1)),  # x, cfg
    }


def _ensure_compiled(name: str) -> None:
    if name in _compiled:
        return
    if not AVAILABLE:
        raise RuntimeError("fuzzy_kernel: numba is not installed")
    dispatcher = {"bank": _bank_kernel, "packed": _packed_kernel, "output": _output_kernel}[name]
    t0 = time.perf_counter()
    dispatcher.compile(_signatures()[name])
    dispatcher.disable_compile()
    _compiled[name] = time.perf_counter() - t0


def warm_up(
    params: FuzzyParameters | None = None,
    packed: bool = True,
    bank: bool = True,
    output: bool = False,
) -> dict[str, float]:
    """Compiles (or loads from the on-disk cache) the kernels now, instead of on first use.

    With ``params``, only if the kernel will run them (``{}`` otherwise: ``kernel="numpy"``,
    numba missing or an unsupported configuration). Call it in a parent process before
    starting worker processes, so that a cold cache is filled once instead of compiled by
    every worker. Returns the seconds each entry point took (0.0 if it was ready already).
    """
    times: dict[str, float] = {}
    if params is not None and (params.kernel == "numpy" or unsupported_reason(params)):
        return times
    for name, wanted in (("packed", packed), ("bank", bank), ("output", output)):
        if wanted:
            ready = name in _compiled
            _ensure_compiled(name)
            times[name] = 0.0 if ready else _compiled[name]
    return times


# --------------------------------------------------------------------------------------------
# Python entry points
# --------------------------------------------------------------------------------------------


def unsupported_reason(params: FuzzyParameters) -> str | None:
    """``None`` if the kernel can run ``params``, else why not (numba missing or an option)."""
    if not AVAILABLE:
        return "numba is not installed (pip install 'numba>=0.60')"
    if params.type_reducer not in SUPPORTED_TYPE_REDUCERS:
        return (
            f"type_reducer={params.type_reducer!r} is not supported by the kernel "
            f"(supported: {SUPPORTED_TYPE_REDUCERS})"
        )
    if callable(params.index) or params.index not in SUPPORTED_INDICES:
        return f"index={params.index!r} is not supported by the kernel ({SUPPORTED_INDICES})"
    if params.gradient not in SUPPORTED_GRADIENTS:
        return f"gradient={params.gradient!r} is not supported by the kernel"
    if params.adapt_q:
        return "adapt_q=True is not supported by the kernel"
    return None


def _config(params: FuzzyParameters) -> np.ndarray:
    """The read-only configuration vector of ``params`` (cached on the params)."""
    cache = params._cache
    cfg = cache.get("kernel_config")
    if cfg is not None:
        return cfg
    reason = unsupported_reason(params)
    if reason is not None:
        raise ValueError(f"kernel: {reason}")
    values = np.zeros(_C_HEAD)
    values[_C_NIE_TAN] = params.type_reducer == "nie_tan"
    values[_C_EXACT] = params.gradient == "exact"
    values[_C_LITERAL] = params.index == "literal"
    values[_C_NEWEST] = params.new_rule_width == "newest"
    values[_C_OPE] = params.new_rule_weight == "output_plus_error"
    values[_C_REPLACE] = params.at_capacity == "replace_least_active"
    values[_C_A1] = params.alpha_grow
    values[_C_A2] = params.alpha_prune
    values[_C_ETA_C] = params.eta_center
    values[_C_ETA_S] = params.eta_width
    values[_C_ETA_W] = params.eta_weight
    values[_C_EPS] = params.epsilon
    values[_C_ES] = params.experience_scale
    values[_C_LIMIT] = params.weight_limit
    values[_C_B] = params.batch
    values[_C_R] = params.max_rules
    values[_C_D] = params.n_inputs
    values[_C_M] = params.n_outputs
    values[_C_TWO] = 2.0
    cfg = np.concatenate(
        (
            values,
            cache["theta"],
            cache["footprint"],
            cache["floor"][0, 0],
            np.array(cache["log_k_list"], dtype=float),
        )
    )
    cfg.flags.writeable = False
    cache["kernel_config"] = cfg
    return cfg


def _contiguous(args: tuple[Any, ...]) -> tuple[Any, ...]:
    out = []
    for a in args:
        if isinstance(a, np.ndarray):
            a = np.ascontiguousarray(a, dtype=bool if a.dtype == bool else float)
        out.append(a)
    return tuple(out)


def _step_checked(bank: RuleBank, x: np.ndarray, e: np.ndarray, params: FuzzyParameters):
    """:func:`step` for float ``x``/``e`` of the right shapes (what ``fuzzy.step`` calls)."""
    cfg = _config(params)
    if "bank" not in _compiled:
        _ensure_compiled("bank")
    cycle = int(bank.cycle)
    args = (bank.centers, bank.widths, bank.weights, bank.active, bank.q, cycle, x, e, cfg)
    try:
        c, s, w, act, q, y, kd, change = _bank_kernel(*args)
    except TypeError:  # non-contiguous or non-float64 arrays: convert once and retry
        c, s, w, act, q, y, kd, change = _bank_kernel(*_contiguous(args))
    return StepResult(RuleBank(c, s, w, act, q, cycle + 1), y, kd, change)


def _output_checked(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """:func:`sot2_drake.fuzzy.network_output` on the kernel (what that function calls)."""
    if "output" not in _compiled:
        _ensure_compiled("output")
    args = (bank.centers, bank.widths, bank.weights, bank.active, bank.q, x, _config(params))
    try:
        return _output_kernel(*args)
    except TypeError:  # non-contiguous or non-float64 arrays: convert once and retry
        return _output_kernel(*_contiguous(args))


def step(bank: RuleBank, x: np.ndarray, e: np.ndarray, params: FuzzyParameters) -> StepResult:
    """The kernel implementation of :func:`sot2_drake.fuzzy.step` (same arguments, same
    result, the input bank untouched). Raises ``ValueError`` if the kernel cannot run
    ``params`` (see :func:`unsupported_reason`); :func:`sot2_drake.fuzzy.step` picks the
    implementation by itself, so call this only to force the kernel."""
    x = np.asarray(x, dtype=float)
    e = np.asarray(e, dtype=float)
    b, r, d = params._cache["shape"]
    if bank.centers.shape != (b, r, d) or x.shape != (b, d):
        raise ValueError(
            f"bank shape {bank.centers.shape} and x shape {x.shape} must be {(b, r, d)} and "
            f"{(b, d)}"
        )
    if e.shape != (b, params.n_outputs):
        raise ValueError(f"e must have shape {(b, params.n_outputs)}, got {e.shape}")
    return _step_checked(bank, x, e, params)


class PackedStepResult(NamedTuple):
    """Result of :func:`step_packed`.

    Attributes:
        vector: the updated bank, :meth:`RuleBank.pack` layout (new memory).
        y: ``(B, m)`` compensation output of this cycle.
        k_d: ``(B,)`` rule index (NaN where the network had no rule).
        change: ``(B,)`` int8: -1 pruned, 0 none, +1 grew.
        num_rules: ``(B,)`` float number of active rules after the cycle.
    """

    vector: np.ndarray
    y: np.ndarray
    k_d: np.ndarray
    change: np.ndarray
    num_rules: np.ndarray


def step_packed(
    vector: np.ndarray, x: np.ndarray, e: np.ndarray, params: FuzzyParameters
) -> PackedStepResult:
    """One control cycle on the packed bank: ``unpack → fuzzy.step → pack`` in one call.

    What :class:`~sot2_drake.compensator.FuzzyCompensator` needs per control period, without
    building a :class:`RuleBank`::

        result = step_packed(
            context.get_discrete_state(bank_index).get_value(), features, error, params
        )
        discrete_state.set_value(bank_index, result.vector)
        discrete_state.set_value(compensation_index, result.y.reshape(-1))
        discrete_state.set_value(rules_index, result.num_rules)
        discrete_state.set_value(kd_index, result.k_d)

    Args:
        vector: the bank as :meth:`RuleBank.pack` lays it out (any float array of that
            length, e.g. a Drake discrete-state value; not modified).
        x: ``(B, d)`` network inputs.
        e: ``(B, m)`` tracking errors.
        params: configuration. With ``params.kernel`` ``"auto"``/``"numba"`` and a supported
            configuration this runs the compiled kernel; otherwise (``"numpy"``, numba
            missing, unsupported options) it falls back to ``RuleBank.unpack(copy=False)``,
            :func:`sot2_drake.fuzzy.step` and :meth:`RuleBank.pack` — same result either way.

    Returns:
        :class:`PackedStepResult` ``(vector, y, k_d, change, num_rules)``; on the kernel path
        ``vector``, ``y``, ``k_d`` and ``num_rules`` are views of one new buffer (nothing is
        shared with the input). Bitwise equal to ``step(RuleBank.unpack(vector, ...), x, e,
        params)`` followed by ``pack()``.
    """
    layout = params._cache.get("kernel_packed")
    if layout is None:
        layout = _packed_layout(params)
    if layout is False:
        return _step_packed_numpy(vector, x, e, params)
    cfg, n, n_y, shape_y, n_kd = layout
    try:
        out, change = _packed_kernel(vector, x, e, cfg)
    except TypeError:  # not float64 C arrays (or wrong dimensions): convert once and retry
        b, _, d = params._cache["shape"]
        xx = np.ascontiguousarray(x, dtype=float)
        ee = np.ascontiguousarray(e, dtype=float)
        if xx.shape != (b, d) or ee.shape != (b, params.n_outputs):
            raise ValueError(
                f"x and e must have shapes {(b, d)} and {(b, params.n_outputs)}, got "
                f"{xx.shape} and {ee.shape}"
            ) from None
        vec = np.ascontiguousarray(vector, dtype=float).ravel()
        out, change = _packed_kernel(vec, xx, ee, cfg)
    return PackedStepResult(out[:n], out[n:n_y].reshape(shape_y), out[n_y:n_kd], change, out[n_kd:])


def _packed_layout(params: FuzzyParameters) -> tuple[Any, ...] | bool:
    """``False`` (NumPy fallback) or the kernel's config and output slicing, cached."""
    layout: tuple[Any, ...] | bool = False
    if params.kernel != "numpy" and unsupported_reason(params) is None:
        cfg = _config(params)
        _ensure_compiled("packed")
        b, r, d = params._cache["shape"]
        m = params.n_outputs
        n = RuleBank.state_size(b, r, d, m)
        layout = (cfg, n, n + b * m, (b, m), n + b * m + b)
    params._cache["kernel_packed"] = layout
    return layout


def _step_packed_numpy(
    vector: np.ndarray, x: np.ndarray, e: np.ndarray, params: FuzzyParameters
) -> PackedStepResult:
    from sot2_drake.fuzzy import step as fuzzy_step

    b, r, d = params._cache["shape"]
    bank = RuleBank.unpack(vector, b, r, d, params.n_outputs, copy=False)
    res = fuzzy_step(bank, x, e, params)
    return PackedStepResult(
        res.bank.pack(), res.y, res.k_d, res.change, res.bank.num_rules.astype(float)
    )
