"""The self-evolving cycle compiled (numba): the twin of :mod:`sot2_drake.core.fuzzy.cycle`.

:func:`evolving_kernel_into` runs :func:`~sot2_drake.core.fuzzy.cycle.evolving_step` (~100 NumPy
calls) as one loop nest, for every configuration
:func:`~sot2_drake.core.fuzzy.network.kernel_unsupported_reason` accepts; its options come by
name (:data:`~.options.OPTIONS`). ``tests/test_fuzzy_evolving_kernel.py`` holds both twins to
the same decisions and the same numbers to round-off over long random runs of every option.
Floating point follows NumPy operation by operation (no fast-math): ``c_j = W_j ξ̃`` and the
local consequent of a new TSK rule are sequential sums (``φ @ W`` is BLAS in NumPy, so it can
differ in the last bits), ``σᵀσ`` and ``c_jᵀσ`` two-lane sums as ``einsum``'s, ``ln² T_g``
libm's ``pow``. Cached on disk (:mod:`sot2_drake.core.jit`); ``cycle.warm_up`` compiles it.
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core.fuzzy.composite_kernel import composite_fit as _composite_fit
from sot2_drake.core.fuzzy.composite_kernel import dot2 as _dot2
from sot2_drake.core.fuzzy.inference_kernel import KARNIK_MENDEL as _KM
from sot2_drake.core.fuzzy.inference_kernel import forward_upto as _forward_upto
from sot2_drake.core.fuzzy.type_reduction_kernel import km_size, km_views
from sot2_drake.core.jit import AVAILABLE  # noqa: F401 (whether the kernel can run)
from sot2_drake.core.jit import jit as _jit

_INF = math.inf


@_jit
def _consequents(w, xi, np_, nm, vals, used):
    """``c_jυ = Σ_p W_{j,p,υ} ξ̃_p`` into ``vals`` ``(B, R, m)`` for the slots before ``used``
    (``einsum('brpm,bp->brm')``: a sequential sum over p, ξ̃_0 = 1)."""
    nb = w.shape[0]
    for b in range(nb):
        for j in range(used):
            for v in range(nm):
                acc = 0.0 + w[b, j, v]
                for p in range(1, np_):
                    acc = acc + w[b, j, p * nm + v] * xi[b, p - 1]
                vals[b, j, v] = acc


@_jit
def _delete(c, s, w, act, act_avg, b, victim, theta, cov, fit, composite):
    """In place: drop rule ``victim`` of network ``b``, shifting the later rules down (and
    their covariances and fitted consequents with ``composite``; the freed last slot keeps a
    stale copy of those, as the NumPy reference does: a new rule overwrites both; the global
    slot after the rules never moves)."""
    nr = c.shape[1]
    for j in range(victim, nr - 1):
        c[b, j] = c[b, j + 1]
        s[b, j] = s[b, j + 1]
        w[b, j] = w[b, j + 1]
        act[b, j] = act[b, j + 1]
        act_avg[b, j] = act_avg[b, j + 1]
        if composite:
            fit[b, j] = fit[b, j + 1]
            cov[b, j] = cov[b, j + 1]
    c[b, nr - 1] = 0.0
    s[b, nr - 1] = theta
    w[b, nr - 1] = 0.0
    act[b, nr - 1] = False
    act_avg[b, nr - 1] = 0.0


@_jit
def _sum_fits(w, fit, ng, wt, used):
    """``wt = (W + F) + F_0`` per rule (F_0: the global slot R, with ``ng``), as the reference
    sums them, for the slots before ``used``."""
    nb, nr, nw = w.shape
    for b in range(nb):
        for j in range(used):
            for k in range(nw):
                v = w[b, j, k] + fit[b, j, k]
                wt[b, j, k] = v + fit[b, nr, k] if ng > 0 else v + 0.0


@_jit
def option_vectors(o, vectors):
    """Views of the vectors beside the options ``o``, in their order: θ_M, Δσ and the width
    floor (d each), ln K for K = 0..R (R + 1, NaN at 0), the output limit L (m), the bound of
    every stored weight (P·m) and the regressor scales with the constant's 1 (P)."""
    nd, nm, np_ = o.inputs, o.outputs, o.regressors
    k = 3 * nd + o.rules + 1  # the end of ln K
    w = k + nm + np_ * nm  # the end of the bounds
    if vectors.shape[0] != w + np_:
        raise ValueError("cycle_kernel: the option vectors do not match the options")
    return (vectors[:nd], vectors[nd:2 * nd], vectors[2 * nd:3 * nd], vectors[3 * nd:k],
            vectors[k:k + nm], vectors[k + nm:w], vectors[w:])


@_jit
def _index(act, sigma, cycle, o, log_k, kcount, kd):
    """(31)-(33) as ``rule_index`` computes them: ``k_d`` (NaN at K = 0) and K per network."""
    nb, nr = act.shape
    literal = o.literal
    eps = o.epsilon
    es2 = o.experience_scale2
    tg = float(cycle) if cycle > 2 else 2.0
    # ln²T_g as Python's `math.log(tg) ** 2` (libm pow; the exponent read, not folded).
    lt2 = math.pow(math.log(tg), o.two)
    for b in range(nb):
        kk = 0
        for j in range(nr):
            if act[b, j]:
                kk += 1
        kcount[b] = kk
        fk = float(kk)
        if literal:
            km1 = fk - 1.0
            kd[b] = (km1 * km1) * lt2 / ((2.0 * fk) * tg) if kk > 0 else math.nan
        else:
            rho2 = 0.5 * (_dot2(sigma[b], sigma[b]) / es2)
            rho1 = (fk * lt2 - log_k[kk]) / tg
            kd[b] = rho1 / (rho1 + rho2 + eps)


@_jit
def evolving_kernel_into(out, preloaded, vector, activity, x, sigma, xi, frozen, options,
                          vectors, cov_in, fit_in, xs, xis, target, has_target):
    """One self-evolving cycle on the packed bank, written into ``out`` ``[new vector |
    activity (B·R) | y (B·m) | k_d (B) | num_rules (B)]`` and, with the composite fit,
    ``| covariances (B·(R+G)·P·P) | fitted consequents (B·(R+G)·P·m)]`` (``cov_in``, ``fit_in``
    and the sample ``xs``/``xis``/``target`` are read only then); returns ``change`` (B,) int8.
    ``preloaded``: ``out`` already holds the inputs where the layouts share them (the bank, the
    activity, the covariances and fits, bit for bit: e.g. Drake's discrete-update buffer, which
    Drake fills with the current state before every discrete update), so they are not copied."""
    o = options[0]
    nb = o.batch
    nr = o.rules
    nd = o.inputs
    nm = o.outputs
    np_ = o.regressors
    nw = np_ * nm
    brd = nb * nr * nd
    tail = 2 * brd + nb * nr * nw
    br = nb * nr
    n = tail + br + nb + 1
    if vector.shape[0] != n:
        raise ValueError("cycle_kernel: the packed vector does not match the parameters")
    if activity.shape[0] != br:
        raise ValueError("cycle_kernel: activity must have B·R entries")
    if x.shape[0] != nb or x.shape[1] != nd or sigma.shape[0] != nb or sigma.shape[1] != nm:
        raise ValueError("cycle_kernel: x or sigma does not match the parameters")
    if np_ > 1 and (xi.shape[0] != nb or xi.shape[1] != np_ - 1):
        raise ValueError("cycle_kernel: xi does not match the parameters")
    theta, dsig, floor, log_k, limit, bound, scale = option_vectors(o, vectors)
    composite = o.composite
    npp = np_ * np_
    order = o.fit_order  # composite.fit_order: 0, global or local first
    ng = 1 if order > 0 else 0  # the global fit's slot after the rules'

    brg = nb * (nr + ng)
    if composite and (cov_in.shape[0] != brg * npp or fit_in.shape[0] != brg * nw):
        raise ValueError("cycle_kernel: covariances or fits do not match the bank")
    if composite and has_target and (xs.shape[0] != nb or xs.shape[1] != nd
                                     or target.shape[0] != nb or target.shape[1] != nm
                                     or (np_ > 1 and (xis.shape[0] != nb
                                                      or xis.shape[1] != np_ - 1))):
        raise ValueError("cycle_kernel: the composite sample does not match")
    mode = o.reducer
    km = mode == _KM
    novelty = o.novelty
    prune_mode = o.prune
    new_w = o.new_weight
    replace = o.replace
    newest = o.newest
    a1 = o.alpha_grow
    a2 = o.alpha_prune
    log_novelty = o.log_novelty
    window = o.window
    prune_t = o.prune_threshold
    leak = o.leakage
    emod = o.leakage_modification == 1
    emod_output = o.leakage_modification == 2  # e-modification per output: leak |σ_υ|
    bounded = o.bounded
    overlap = o.width_overlap

    head = n + br + nb * nm + 2 * nb
    if out.shape[0] != head + (brg * (npp + nw) if composite else 0):
        raise ValueError("cycle_kernel: out does not match the parameters")
    if composite:
        cov = out[head : head + brg * npp].reshape((nb, nr + ng, np_, np_))
        fit = out[head + brg * npp :].reshape((nb, nr + ng, nw))
        if not preloaded:
            out[head:head + brg * npp] = cov_in
            out[head + brg * npp:] = fit_in
    else:
        cov = np.empty((0, 0, 0, 0))
        fit = np.empty((0, 0, 0))
    if not preloaded:
        out[:tail] = vector[:tail]
    c = out[:brd].reshape((nb, nr, nd))
    s = out[brd : 2 * brd].reshape((nb, nr, nd))
    w = out[2 * brd : tail].reshape((nb, nr, nw))
    act = np.empty((nb, nr), dtype=np.bool_)
    for b in range(nb):
        for j in range(nr):
            act[b, j] = vector[tail + b * nr + j] > 0.5
            if not act[b, j]:
                s[b, j] = theta
    q = out[tail + br : tail + br + nb]
    q[:] = vector[tail + br : tail + br + nb]
    cycle = int(np.rint(vector[n - 1]))  # RuleBank.unpack: int(round(v[-1]))
    act_avg = out[n : n + br].reshape((nb, nr))
    if not preloaded:
        out[n:n + br] = activity
    y = out[n + br : n + br + nb * nm].reshape((nb, nm))
    kd = out[n + br + nb * nm : n + br + nb * nm + nb]

    kcount = np.empty(nb, dtype=np.int64)
    _index(act, sigma, cycle, o, log_k, kcount, kd)
    # no slot from `used` on is active in this cycle (the last active one, and one grown
    # after it): the loops that only compute stop there (Karnik-Mendel sees every slot)
    used = 1
    for b in range(nb):
        for j in range(nr):
            if act[b, j] and j + 2 > used:
                used = j + 2
    if used > nr or km:
        used = nr
    change = np.zeros(nb, dtype=np.int8)
    logf = np.empty((nb, 2, nr))
    f = np.empty((nb, 2, nr))
    coef = np.empty((nb, 2))
    psi = np.empty((nb, nr))  # Karnik-Mendel: the mean over outputs of psik
    kmb = np.empty(km_size(nb, nr, nm)) if km else kd[:0]  # Karnik-Mendel's scratch
    if km:
        psik, _, _, _ = km_views(kmb, nb, nr, nm)
    # the consequents the output sees: W ξ̃, or (W + F) ξ̃ with the composite fit
    wt = np.empty((nb, nr, nw)) if composite else w
    vals = wt if np_ == 1 else np.zeros((nb, nr, nm))

    # The composite fit first, on the bank as it came (cycle.evolving_step).
    if composite and has_target and not frozen:
        any_rule = False
        for b in range(nb):
            if kcount[b] > 0:
                any_rule = True
        if any_rule:
            _forward_upto(c, s, w if np_ == 1 else vals, act, q, xs, dsig, mode, logf, f,
                          coef, psi, y, kmb, used)
            _composite_fit(fit, cov, act, psi, xis, target, scale, o.forgetting,
                           o.initial_covariance * np_, nr, order, o.global_forgetting, used)
    if composite:
        _sum_fits(w, fit, ng, wt, used)

    # The forward pass of the bank as it came (novelty growth reads its upper firing, index
    # pruning its activations; reused as the cycle's output when nothing changes).
    have_before = False
    if novelty and not frozen:
        for b in range(nb):
            if kcount[b] > 0:
                have_before = True
    if have_before:
        if np_ > 1:
            _consequents(wt, xi, np_, nm, vals, used)
        _forward_upto(c, s, vals, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb, used)

    # (34)-(36) decisions, from the bank as it came (each network's own numbers).
    grow = np.zeros(nb, dtype=np.bool_)
    prune = np.zeros(nb, dtype=np.bool_)
    any_change = False
    usage_psi = False
    for b in range(nb):
        kk = kcount[b]
        g = False
        p = False
        if kk == 0:
            g = True
        elif frozen:
            continue
        else:
            if novelty:
                best = -_INF
                for j in range(nr):
                    if act[b, j]:
                        v = logf[b, 0, j]
                        if math.isnan(v):
                            best = v
                            break
                        if v > best:
                            best = v
                g = best < log_novelty
            else:
                g = kd[b] < a1
            if g:
                p = False
            elif prune_mode == 0:
                p = kd[b] > a2 and kk > 1
            elif prune_mode == 1 and kk > 1:
                low = _INF
                for j in range(kk):
                    v = act_avg[b, j]
                    if math.isnan(v):
                        low = v
                        break
                    if v < low:
                        low = v
                p = low < prune_t
        if g and kk >= nr:
            if not replace:
                continue
            p = True
        grow[b] = g
        prune[b] = p
        if g or p:
            any_change = True
        if p and prune_mode != 1:
            usage_psi = True

    if any_change:
        psi_before = psi
        if usage_psi:
            if not have_before:
                if np_ > 1:
                    _consequents(wt, xi, np_, nm, vals, used)
                _forward_upto(c, s, vals, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb, used)
            psi_before = psi.copy()
        new_weight = np.empty(nw)
        for b in range(nb):
            kk = kcount[b]
            if prune[b]:
                usage = act_avg if prune_mode == 1 else psi_before
                victim = 0
                least = _INF
                for j in range(nr):
                    if act[b, j] and usage[b, j] < least:
                        least = usage[b, j]
                        victim = j
                _delete(c, s, w, act, act_avg, b, victim, theta, cov, fit, composite)
                kk -= 1
                change[b] = -1
            if grow[b]:
                new_weight[:] = 0.0
                local = kk > 0 and (new_w != 0 or composite)
                if local:
                    # the local consequent at x, from the whole bank as it is now (the
                    # consequents only matter for P = 1, where y is the local consequent of W,
                    # and for Karnik-Mendel, whose activations depend on them)
                    if km and np_ > 1:
                        _consequents(wt, xi, np_, nm, vals, used)
                    _forward_upto(c, s, w if np_ == 1 else vals, act, q, x, dsig, mode, logf,
                                  f, coef, psi, y, kmb, used)
                if composite:  # the fitted part starts from the local fit (zero at K = 0)
                    for k in range(nw):
                        acc = 0.0
                        if local:
                            for j in range(used):
                                acc = acc + psi[b, j] * fit[b, j, k]
                        fit[b, kk, k] = acc
                    for p in range(np_):
                        for qq in range(np_):
                            cov[b, kk, p, qq] = o.initial_covariance if p == qq else 0.0
                if new_w != 0 and local:
                    if np_ == 1:
                        for v in range(nm):
                            new_weight[v] = 0.0 + y[b, v]
                    else:  # Σ_j φ_j W_j, sequential in j (j outermost: P·m chains at once)
                        for j in range(used):
                            ph = psi[b, j]
                            for k in range(nw):
                                new_weight[k] = new_weight[k] + ph * w[b, j, k]
                if new_w != 2:
                    for v in range(nm):
                        new_weight[v] = new_weight[v] + sigma[b, v]
                ratio = 1.0
                if overlap > 0.0 and kk > 0:  # widths from the nearest neighbour
                    near = _INF
                    for j in range(kk):
                        dist = 0.0
                        for i in range(nd):
                            u = (x[b, i] - c[b, j, i]) / theta[i]
                            dist = dist + u * u
                        if dist < near:
                            near = dist
                    ratio = min(1.0, overlap * math.sqrt(near))
                for i in range(nd):
                    if newest and kk > 0:
                        s[b, kk, i] = s[b, kk - 1, i]
                    elif overlap > 0.0 and kk > 0:
                        s[b, kk, i] = max(theta[i] * ratio, floor[i])
                    else:
                        s[b, kk, i] = theta[i]
                    c[b, kk, i] = x[b, i]
                w[b, kk] = new_weight
                act[b, kk] = True
                act_avg[b, kk] = 1.0 / (kk + 1)
                change[b] = 1

    # (27)-(30) with the post-structure parameters: the output of this cycle.
    if any_change or not have_before:
        if composite:
            _sum_fits(w, fit, ng, wt, used)
        if np_ > 1:
            _consequents(wt, xi, np_, nm, vals, used)
        _forward_upto(c, s, vals, act, q, x, dsig, mode, logf, f, coef, psi, y, kmb, used)
    if bounded and np_ > 1:
        for b in range(nb):
            for v in range(nm):
                if y[b, v] < -limit[v]:
                    y[b, v] = -limit[v]
                elif y[b, v] > limit[v]:
                    y[b, v] = limit[v]
    for b in range(nb):
        for j in range(nr):
            if act[b, j]:
                act_avg[b, j] = act_avg[b, j] + (psi[b, j] - act_avg[b, j]) / window
            else:
                act_avg[b, j] = 0.0

    # (37)-(38), paper form with the consequents c_j; the weight step ΔW = η φ ξ̃ σᵀ, leakage,
    # projection. Inactive rules have φ = 0: only the projection can change them.
    learn = not frozen
    if learn:
        top = 0.0
        for b in range(nb):
            for v in range(nm):
                a = abs(sigma[b, v])
                if math.isnan(a):
                    top = a
                elif a > top:
                    top = a
        learn = top >= o.dead_zone
    if learn:
        eta_c = o.eta_center
        eta_s = o.eta_width
        eta_w0 = o.eta_weight
        normalized = o.normalized
        beta = o.weight_sharing  # ΔW_j ∝ β + (1 − β) φ_j on every active rule
        rate = np.empty(nm if km else 0)
        for b in range(nb):
            eta_w = eta_w0
            if normalized and not km:  # η / Σ_j φ_j² (inactive rules have φ = 0)
                sq = 0.0
                for j in range(used):
                    sq = sq + psi[b, j] * psi[b, j]
                eta_w = eta_w0 / sq
            elif o.regressor_normalized:  # η / (|ξ̃|² Σ_j φ_j share_j), ξ̃ = [1, ξ]
                sq, fire = 1.0, 0.0
                for p in range(1, np_):
                    sq = sq + xi[b, p - 1] * xi[b, p - 1]
                for j in range(0 if km else used):  # inactive rules have φ = 0
                    ph = psi[b, j]
                    fire = fire + ph * (beta + (1.0 - beta) * ph if beta != 0.0 else ph)
                eta_w = eta_w0 / (sq * fire if fire > 0.0 else sq)
            elif normalized:  # Karnik-Mendel: η / Σ_j ψ_jυ² per output, kept in rate
                for v in range(nm):
                    sq = 0.0
                    for j in range(nr):
                        sq = sq + psik[b, j, v] * psik[b, j, v]
                    rate[v] = eta_w0 / sq
            # σ-modification: W ← W − leak W; e-modification: W ← W − leak |σ| W
            lk = min(leak * math.sqrt(_dot2(sigma[b], sigma[b])), 1.0) if emod else leak
            # the slots from `used` on hold no rule: only the projection could change them,
            # and they hold projected values (zeros, or a deleted rule's): skipped
            for j in range(used):
                if act[b, j]:
                    ph = psi[b, j]
                    if km:  # Σ_υ c_jυ ψ_jυ(1-ψ_jυ) σ_υ, as einsum sums it (sequentially)
                        g = 0.0
                        for v in range(nm):
                            pk = psik[b, j, v]
                            g = g + (vals[b, j, v] * (pk - pk * pk)) * sigma[b, v]
                    else:
                        g = _dot2(vals[b, j], sigma[b]) * (ph - ph * ph)
                    for i in range(nd):
                        sv = s[b, j, i]
                        r_ = (x[b, i] - c[b, j, i]) / sv
                        gu = (r_ / sv) * g
                        c[b, j, i] = c[b, j, i] + eta_c * gu
                        sn = sv + (eta_s * gu) * r_
                        s[b, j, i] = floor[i] if sn < floor[i] else sn
                    pw = beta + (1.0 - beta) * ph if beta != 0.0 else ph
                    for p in range(np_):
                        t = pw if p == 0 else pw * xi[b, p - 1]
                        for v in range(nm):
                            if km:  # ψ_jυ ξ̃_p σ_υ at the rate of output υ
                                pk = psik[b, j, v]
                                if beta != 0.0:
                                    pk = beta + (1.0 - beta) * pk
                                t = pk if p == 0 else pk * xi[b, p - 1]
                                if normalized:
                                    eta_w = rate[v]
                            w[b, j, p * nm + v] = w[b, j, p * nm + v] + eta_w * (t * sigma[b, v])
                    if leak != 0.0 and emod_output:
                        for k in range(nw):
                            w[b, j, k] = w[b, j, k] - min(leak * abs(sigma[b, k % nm]),
                                                          1.0) * w[b, j, k]
                    elif leak != 0.0:
                        for k in range(nw):
                            w[b, j, k] = w[b, j, k] - lk * w[b, j, k]
                if bounded:
                    for k in range(nw):
                        if w[b, j, k] < -bound[k]:
                            w[b, j, k] = -bound[k]
                        elif w[b, j, k] > bound[k]:
                            w[b, j, k] = bound[k]

    rules_at = n + br + nb * nm + nb
    for b in range(nb):
        rules = 0.0
        for j in range(nr):
            if act[b, j]:
                out[tail + b * nr + j] = 1.0
                rules += 1.0
            else:
                out[tail + b * nr + j] = 0.0
        out[rules_at + b] = rules
    out[n - 1] = float(cycle + 1)
    return change
