"""The self-evolving cycle, eqs. (31)-(38) and beyond: the one cycle of every compensator.

It keeps the paper's inference (27)-(30) (:func:`~sot2_drake.core.fuzzy.inference.forward_pass`)
and generalises the rest, each part an option of
:class:`~sot2_drake.core.fuzzy.options.EvolvingParameters` (the paper's choice first;
``docs/fuzzy.md`` tabulates them with their sources):

* **teaching signal** σ: e as in (38), or s = Λe + ė (adaptive fuzzy SMC: Wang 1994);
* **consequents**: constant (ω_j) or TSK, c_j = W_j ξ̃, ξ̃ = [1, ξ], stored ``(B, R, P·m)``
  (P-major) in the same :class:`~sot2_drake.core.fuzzy.network.RuleBank`;
* **the weight step** ΔW_j = η φ_j ξ̃ σᵀ (``weight_rate="firing"``), times 1/Σ_k φ_k²
  (``"normalized"``) or 1/(‖ξ̃‖² Σ_j φ_j²) (``"regressor_normalized"``: one step moves the
  output at the current input by η σ, the bound of docs/fuzzy.md); with ``weight_sharing`` β,
  η (β + (1 − β) φ_j) ξ̃ σᵀ on every active rule;
* **growth** ``"index"`` (k_d < α1, (34)) or ``"novelty"`` (max_j f̄_j(x) <
  ``novelty_threshold``): centre x, widths θ_M or, with ``width_overlap`` κ > 0,
  θ_M · min(1, κ·‖(x − c_j)/θ_M‖) for the nearest centre (never below the floor);
* **pruning** ``"index"`` (k_d > α2: the least active rule, (36)), ``"activity"`` (the average
  ā_j ← ā_j + (φ_j − ā_j)/W below ``prune_threshold``; a new rule starts at 1/K) or
  ``"none"``; never below one rule;
* **a new rule's consequent**: ``"error"`` (W_new = [σ, 0, …], (35)), ``"output_plus_error"``
  or ``"output"`` (the local consequent Σ_j φ_j W_j at x, plus σ or not);
* **bounded learning**: leakage (σ- or e-modification), the projection
  |W_{j,p,υ}| ≤ L_υ / ξ_scale,p (TSK: the output clipped to ±L too), a dead zone on max|σ|,
  and ``frozen`` (no adaptation, no structural change);
* **the composite fit** (:mod:`~sot2_drake.core.fuzzy.composite`), first, on the bank as it came.

With the paper's options one cycle is the paper's (31)-(38) exactly (against a NumPy
transcription, ``tests/paper_cycle_oracle.py``); the centre and width step is the paper form of
(38) with c_j in place of ω_j.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import numpy as np

from sot2_drake.core.fuzzy.composite import (
    CompositeSample,
    composite_update,
    fit_order,
    new_covariance,
)
from sot2_drake.core.fuzzy.cycle_kernel import AVAILABLE, evolving_kernel_into
from sot2_drake.core.fuzzy.inference import forward_pass
from sot2_drake.core.fuzzy.network import (
    INDEX_READINGS,
    IndexFunction,
    PackedEvolvingResult,
    RuleBank,
    kernel_unsupported_reason,
)
from sot2_drake.core.fuzzy.options import OPTIONS, EvolvingParameters, cycle_options
from sot2_drake.core.jit import numba
from sot2_drake.core.jit import types as _types

__all__ = ["AVAILABLE", "EvolvingResult", "PackedEvolvingResult", "compiled_layout",
           "estimation_error", "evolving_step", "evolving_step_packed", "experience_error",
           "rule_index", "warm_up"]


def _guard_cycles(cycles: float) -> float:
    return float(cycles) if cycles > 2 else 2.0


def estimation_error(num_rules: np.ndarray | int, cycles: float) -> np.ndarray:
    """Eq. (31): ``ρ1 = (K ln²T_g - ln K) / T_g`` with ``T_g`` guarded to ``>= 2``.

    NaN where ``K = 0``.
    """
    k = np.asarray(num_rules, dtype=float)
    tg = _guard_cycles(cycles)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_k = np.where(k > 0, np.log(np.where(k > 0, k, 1.0)), np.nan)
    return (k * math.log(tg) ** 2 - log_k) / tg


def experience_error(e: np.ndarray) -> np.ndarray:
    """Eq. (32): ``ρ2 = ½ eᵀe`` over the last axis (each network's own outputs)."""
    e = np.asarray(e, dtype=float)
    return 0.5 * np.vecdot(e, e)


def rule_index(num_rules: np.ndarray | int, cycles: float, rho2: np.ndarray | float,
               index: str | IndexFunction = "ratio", epsilon: float = 1e-12) -> np.ndarray:
    """Eq. (33), the rule increase/decrease index ``k_d`` (NaN where ``K = 0``).

    ``"ratio"`` (default reading): ``k_d = ρ1 / (ρ1 + ρ2 + ε) ∈ [0, 1)``;
    ``"literal"``: ``k_d = (K-1)² ln²T_g / (2 K T_g)``; a callable gets
    ``(num_rules, T_g, ρ2)`` with ``T_g`` guarded to ``>= 2``. ``T_g`` is the number of control
    cycles completed before the current one (``bank.cycle``).
    """
    k = np.asarray(num_rules, dtype=float)
    tg = _guard_cycles(cycles)
    rho2 = np.asarray(rho2, dtype=float)
    if callable(index):
        kd = np.asarray(index(np.asarray(num_rules), tg, rho2), dtype=float)
        shape = np.broadcast_shapes(k.shape, rho2.shape)
        return np.where(k > 0, np.broadcast_to(kd, shape), np.nan)
    if index == "ratio":
        rho1 = estimation_error(k, tg)
        return rho1 / (rho1 + rho2 + epsilon)
    if index == "literal":
        with np.errstate(divide="ignore", invalid="ignore"):
            kd = (k - 1.0) ** 2 * math.log(tg) ** 2 / (2.0 * k * tg)
        return np.where(k > 0, kd, np.nan)
    raise ValueError(f"index must be one of {INDEX_READINGS} or a callable, got {index!r}")


class EvolvingResult(NamedTuple):
    """:func:`evolving_step`'s result: the new bank and activity, the output, k_d, the change."""

    bank: RuleBank
    activity: np.ndarray
    y: np.ndarray
    k_d: np.ndarray
    change: np.ndarray
    covariance: np.ndarray | None = None
    """``(B, R+G, P, P)`` with ``residual_learning`` (the composite sample's, updated)."""
    fit: np.ndarray | None = None
    """``(B, R+G, P·m)`` the fitted consequents (the global one in slot R), likewise."""


def _shaped(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a C-contiguous float array of ``shape`` (``reshape`` semantics), or
    ValueError naming it."""
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.size != math.prod(shape):
        raise ValueError(f"{name} must have shape {shape} ({math.prod(shape)} entries), got "
                         f"shape {arr.shape}")
    return arr.reshape(shape)


def _consequents(w: np.ndarray, xi_full: np.ndarray, p: int, m: int) -> np.ndarray:
    """c_j = W_j ξ̃ per network and rule: ``(B, R, m)`` from W ``(B, R, P·m)``, ξ̃ ``(B, P)``."""
    if p == 1:
        return w
    b, r, _ = w.shape
    return np.einsum("brpm,bp->brm", w.reshape(b, r, p, m), xi_full)


def _activations(psi: np.ndarray) -> np.ndarray:
    """φ_j per rule ``(B, R)`` (Karnik–Mendel: averaged over outputs, as pruning uses)."""
    return psi if psi.ndim == 2 else psi.mean(axis=-1)


def _delete(arrays: list[np.ndarray], row: int, victim: int, theta: np.ndarray,
            *extra: np.ndarray | None) -> None:
    """In place: drop rule ``victim`` of network ``row``, shifting later rules down (in the
    bank's arrays and in any ``extra`` per-rule array)."""
    c, s, w, act, activity = arrays
    for a in (c, s, w, act, activity) + tuple(e for e in extra if e is not None):
        a[row, victim:-1] = a[row, victim + 1:].copy()
    c[row, -1], s[row, -1], w[row, -1] = 0.0, theta, 0.0
    act[row, -1], activity[row, -1] = False, 0.0


def evolving_step(bank: RuleBank, activity: np.ndarray, x: np.ndarray, sigma: np.ndarray,
                  xi: np.ndarray, params: EvolvingParameters, frozen: bool = False,
                  composite: CompositeSample | None = None) -> EvolvingResult:
    """One control cycle: [residual fit], structure, output (post-structure, pre-learning),
    learning, on ``bank`` (weights ``(B, R, P·m)``) and ``activity`` ``(B, R)`` (neither is
    modified), the antecedent inputs ``x`` ``(B, d)``, the teaching signal ``sigma`` ``(B, m)``
    and the regressors ``xi`` ``(B, P-1)`` (ignored when P = 1). ``frozen``: no adaptation and
    no structural change (the first rule is still created). ``composite``: with
    ``residual_learning``, the covariances, fits and sample
    (:class:`~sot2_drake.core.fuzzy.composite.CompositeSample`; fitted first, unless frozen)."""
    base = params.base
    cache = base._cache
    b, r, d = cache["shape"]
    m, p = base.n_outputs, params.n_regressors
    if bank.centers.shape != (b, r, d) or bank.weights.shape != (b, r, p * m):
        raise ValueError(f"bank shape {bank.centers.shape} (weights {bank.weights.shape}) does "
                         f"not match the parameters: {(b, r, d)} (weights {(b, r, p * m)})")
    x, sigma = _shaped("x", x, (b, d)), _shaped("sigma", sigma, (b, m))
    xi_full = np.ones((b, p))
    if p > 1:
        xi_full[:, 1:] = _shaped("xi", xi, (b, p - 1))
    theta = cache["theta"]
    c, s, w = bank.centers.copy(), bank.widths.copy(), bank.weights.copy()
    act = bank.active.copy()
    act_avg = np.asarray(activity, dtype=float).copy()
    s[~act] = theta
    k = act.sum(axis=1)
    cov = fit = cov_all = fit_all = None
    if params.residual_learning != "none":
        if composite is None:
            raise ValueError("residual_learning needs the composite sample (covariances)")
        slots = r + params.global_slots
        cov_all = np.array(composite.covariance, dtype=float).reshape(b, slots, p, p)
        fit_all = np.array(composite.fit, dtype=float).reshape(b, slots, p * m)
        cov, fit = cov_all[:, :r], fit_all[:, :r]  # the rules' (views)
        if composite.target is not None and not frozen and k.any():
            xs = np.asarray(composite.x, dtype=float).reshape(b, d)
            zs = np.ones((b, p))
            if p > 1:
                zs[:, 1:] = np.asarray(composite.xi, dtype=float).reshape(b, p - 1)
            scale_full = params._cache["scale_full"]
            at_sample = forward_pass(c, s, _consequents(w, zs, p, m), act, bank.q, xs, base)
            composite_update(fit_all, cov_all, act, _activations(at_sample.psi), zs / scale_full,
                             np.asarray(composite.target, dtype=float).reshape(b, m),
                             scale_full, params.forgetting, params.initial_covariance * p,
                             params.global_forgetting if params.global_slots else None,
                             fit_order(params.residual_learning))
    tg = float(bank.cycle) if bank.cycle > 2 else 2.0
    ee = np.einsum("bm,bm->b", sigma, sigma) / base.experience_scale ** 2
    with np.errstate(invalid="ignore"):
        kd = rule_index(k, tg, 0.5 * ee, base.index, base.epsilon)
    change = np.zeros(b, dtype=np.int8)

    fw = forward_pass(c, s, _consequents(w, xi_full, p, m), act, bank.q, x, base)  # the firing
    best = np.where(act, fw.logf[:, 0], -np.inf).max(axis=1)  # ln max_j f̄_j(x)
    psi_before = _activations(fw.psi)
    for row in range(b):
        kk = int(k[row])
        if kk == 0:
            grow, prune = True, False
        elif frozen:
            continue
        elif params.growth == "index":
            grow = kd[row] < base.alpha_grow
        else:
            grow = best[row] < math.log(params.novelty_threshold)
        if kk > 0:
            if grow:
                prune = False
            elif params.pruning == "index":
                prune = kd[row] > base.alpha_prune and kk > 1
            elif params.pruning == "activity":
                prune = kk > 1 and act_avg[row, :kk].min() < params.prune_threshold
            else:
                prune = False
        if grow and kk >= r:
            if base.at_capacity == "skip":
                continue
            prune = True  # replace the least active rule
        if prune:
            usage = act_avg[row] if params.pruning == "activity" else psi_before[row]
            victim = int(np.argmin(np.where(act[row], usage, np.inf)))
            _delete([c, s, w, act, act_avg], row, victim, theta, cov, fit)
            kk -= 1
            change[row] = -1
        if grow:
            slot = kk
            width = theta
            if base.new_rule_width == "newest" and kk > 0:
                width = s[row, kk - 1].copy()
            elif params.width_overlap > 0.0 and kk > 0:  # from the nearest neighbour
                near = (((x[row] - c[row, :kk]) / theta) ** 2).sum(axis=1).min()
                width = np.maximum(theta * min(1.0, params.width_overlap * math.sqrt(near)),
                                   cache["floor"][row, slot])
            new_weight = np.zeros(params.weight_width)
            local = None
            if kk > 0 and (params.new_rule_weight != "error" or fit is not None):
                # the network's local consequent at x, from the bank as it is after a removal
                local = forward_pass(c, s, _consequents(w, xi_full, p, m), act, bank.q, x, base)
            if params.new_rule_weight != "error" and local is not None:
                new_weight += (local.y[row] if p == 1
                               else _activations(local.psi)[row] @ w[row])
            if fit is not None:  # the fitted part starts from the local fit (zero at K = 0)
                fit[row, slot] = 0.0 if local is None else _activations(local.psi)[row] @ fit[row]
            if params.new_rule_weight != "output":
                new_weight[:m] += sigma[row]
            c[row, slot], s[row, slot], w[row, slot] = x[row], width, new_weight
            act[row, slot] = True
            act_avg[row, slot] = 1.0 / (kk + 1)
            if cov is not None:
                cov[row, slot] = new_covariance(p, params.initial_covariance)
            change[row] = 1

    if fit is None:
        values = _consequents(w, xi_full, p, m)
    else:  # (W_j + F_j [+ F_0]) ξ̃
        values = _consequents(w + fit + fit_all[:, r:].sum(axis=1, keepdims=True), xi_full, p,
                              m)
    fw = forward_pass(c, s, values, act, bank.q, x, base)
    y = fw.y.copy()
    limit = params._cache["limit"]
    if params._cache["bounded"] and p > 1:  # constant consequents: y is a mean of bounded ω
        np.clip(y, -limit, limit, out=y)
    psi = fw.psi
    phi = _activations(psi)
    window = params.activity_window
    act_avg = np.where(act, act_avg + (phi - act_avg) / window, 0.0)

    learn = not frozen and float(np.abs(sigma).max()) >= params.dead_zone
    if learn:
        # (37)-(38), paper form, with the consequents c_j in place of ω_j.
        h = psi - psi * psi
        if psi.ndim == 2:
            g = np.einsum("brm,bm->br", values, sigma) * h
        else:
            g = np.einsum("brm,brm,bm->br", values, h, sigma)
        r_ = fw.diff / s
        gu = (r_ / s) * g[:, :, None]
        c = c + base.eta_center * gu
        s = s + (base.eta_width * gu) * r_
        np.maximum(s, cache["floor"], out=s)
        # ΔW_{j,p,υ} = η φ_j ξ̃_p σ_υ (KM: φ_{jυ}); with weight_sharing β on every active
        # rule η (β + (1 − β) φ_j) ξ̃_p σ_υ
        share = psi
        if params.weight_sharing:
            beta = params.weight_sharing
            on = act.reshape(act.shape + (1,) * (psi.ndim - 2))
            share = np.where(on, beta + (1.0 - beta) * psi, 0.0)
        if psi.ndim == 2:
            delta = np.einsum("br,bp,bm->brpm", share, xi_full, sigma)
        else:
            delta = np.einsum("brm,bp,bm->brpm", share, xi_full, sigma)
        rate = base.eta_weight
        if params.weight_rate == "normalized":
            # η / Σ_j φ_j²: along the current regressor the bank adapts as fast as one rule
            sq = psi * psi
            rate = base.eta_weight / sq.sum(axis=1).reshape(b, 1, 1 if psi.ndim == 2 else m)
            rate = np.repeat(rate, p, axis=1).reshape(b, 1, p * m) if psi.ndim == 3 else rate
        elif params.weight_rate == "regressor_normalized":
            # η / (|ξ̃|² Σ_j φ_j share_j), ξ̃ = [1, ξ]: one step moves the output at the
            # current input by exactly η σ (Karnik-Mendel: by at most η σ, η / |ξ̃|²)
            sq = np.einsum("bp,bp->b", xi_full, xi_full)
            if psi.ndim == 2:
                fire = np.einsum("br,br->b", psi, share)
                sq = np.where(fire > 0.0, sq * fire, sq)
            rate = base.eta_weight / sq.reshape(b, 1, 1)
        w = w + rate * delta.reshape(b, r, p * m)
        if params.leakage:
            leak = params.leakage
            # the e-modifications' factor is at most 1: W never changes sign by leaking
            if params.leakage_modification == "e":  # ∝ |σ| per network (Narendra 1987)
                leak = np.minimum(
                    leak * np.sqrt(np.einsum("bm,bm->b", sigma, sigma)), 1.0)[:, None, None]
            elif params.leakage_modification == "e_per_output":  # ∝ |σ_υ| on output υ's W
                leak = np.minimum(leak * np.tile(np.abs(sigma), (1, p)), 1.0)[:, None, :]
            w = w - leak * np.where(act[:, :, None], w, 0.0)
        if params._cache["bounded"]:
            bound = params._cache["bound"]
            np.clip(w, -bound, bound, out=w)
    return EvolvingResult(RuleBank(c, s, w, act, bank.q.copy(), bank.cycle + 1), act_avg, y,
                          kd, change, cov_all, fit_all)


def evolving_step_packed(vector: np.ndarray, activity: np.ndarray, x: np.ndarray,
                         sigma: np.ndarray, xi: np.ndarray, params: EvolvingParameters,
                         frozen: bool = False, composite: CompositeSample | None = None
                         ) -> PackedEvolvingResult:
    """:func:`evolving_step` on the flat vectors a Drake discrete state holds (the bank as
    :meth:`RuleBank.pack` lays it out, the activity ``(B·R,)``); neither is modified. Where
    ``params.base.kernel`` allows it runs the compiled cycle
    (:mod:`sot2_drake.core.fuzzy.cycle_kernel`: the same decisions, the same numbers to
    round-off; the result's arrays are then views of one new buffer)."""
    result = _packed_step(vector, activity, x, sigma, xi, params, frozen, composite)
    if result is not None:
        return result
    base = params.base
    b, r, d = base._cache["shape"]
    bank = RuleBank.unpack(vector, b, r, d, params.weight_width, copy=False)
    result = evolving_step(bank, np.asarray(activity, dtype=float).reshape(b, r), x, sigma, xi,
                           params, frozen, composite)
    return PackedEvolvingResult(result.bank.pack(), result.activity.reshape(-1), result.y,
                                result.k_d, result.change,
                                result.bank.num_rules.astype(float),
                                None if result.covariance is None
                                else result.covariance.reshape(-1),
                                None if result.fit is None else result.fit.reshape(-1))



_compiled: dict[str, float] = {}


def _ensure_compiled() -> None:
    """Compiles the kernel for read-only C arrays (which also accept writable ones)."""
    if "evolving" in _compiled:
        return
    if not AVAILABLE:
        raise RuntimeError("cycle: numba is not installed")

    def ro(ndim: int) -> Any:
        return _types.Array(_types.float64, ndim, "C", readonly=True)

    t0 = time.perf_counter()
    out = _types.Array(_types.float64, 1, "C")
    options = _types.Array(numba.from_dtype(OPTIONS), 1, "C", readonly=True)
    evolving_kernel_into.compile((out, _types.boolean, ro(1), ro(1), ro(2), ro(2), ro(2),
                                  _types.boolean, options, ro(1), ro(1), ro(1), ro(2), ro(2),
                                  ro(2), _types.boolean))
    evolving_kernel_into.disable_compile()
    _compiled["evolving"] = time.perf_counter() - t0


def warm_up(params: Any = None) -> dict[str, float]:
    """Compiles (or loads from the on-disk cache) the kernel now instead of on first use.

    With ``params`` (:class:`~sot2_drake.core.fuzzy.options.EvolvingParameters`), only if the
    kernel will run them (``{}`` otherwise: ``kernel="numpy"``, numba missing, an unsupported
    option). Returns the seconds it took under ``"evolving"`` (0.0 if it was ready already).
    """
    if params is not None and (params.base.kernel == "numpy"
                               or kernel_unsupported_reason(params.base)):
        return {}
    if not AVAILABLE:
        return {}
    ready = "evolving" in _compiled
    _ensure_compiled()
    return {"evolving": 0.0 if ready else _compiled["evolving"]}


def _layout(params: Any) -> tuple[Any, ...] | None:
    """The kernel's options, its output's cuts and size and the empty arrays of the call,
    computed once per ``params`` (cached on it, ``False`` for the NumPy path); None when the
    kernel does not apply (``kernel="numpy"``, numba missing, an unsupported option: a
    ``kernel="numba"`` that cannot run is refused by the parameters)."""
    layout = params._cache.get("kernel_packed")
    if layout is None:
        base = params.base
        layout = False
        if base.kernel != "numpy" and kernel_unsupported_reason(base) is None:
            _ensure_compiled()
            b, r, d = base._cache["shape"]
            m, p = base.n_outputs, params.n_regressors
            slots = r + params.global_slots
            cuts = np.cumsum([RuleBank.state_size(b, r, d, params.weight_width), b * r, b * m,
                              b, b, b * slots * p * p, b * slots * p * m])
            fitted = params.residual_learning != "none"
            empty, *none = (np.zeros((b, 0)), np.zeros(0), np.zeros(0), np.zeros((0, 0)),
                            np.zeros((0, 0)), np.zeros((0, 0)))
            for array in (empty, *none):
                array.flags.writeable = False
            layout = (*cycle_options(params), cuts, int(cuts[6 if fitted else 4]), (b, m),
                      empty if p == 1 else None, tuple(none), fitted)
        params._cache["kernel_packed"] = layout
    return layout or None


def compiled_layout(params: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(options, vectors, cuts)``: the kernel's options (:func:`~.options.cycle_options`) and
    its output's cuts (bank, activity, y, k_d, num_rules, covariances, fits; int64), or None
    when the kernel does not apply to ``params`` (the NumPy path). For callers that run the
    kernel inside their own compiled call (:mod:`sot2_drake.core.fuzzy.period_kernel`)."""
    layout = _layout(params)
    return None if layout is None else layout[:3]


def _packed_step(vector: np.ndarray, activity: np.ndarray, x: np.ndarray, sigma: np.ndarray,
                 xi: np.ndarray, params: Any, frozen: bool = False, composite: Any = None
                 ) -> PackedEvolvingResult | None:
    """:func:`evolving_step_packed` on the compiled cycle, or ``None`` when the kernel does not
    apply to ``params``. The result's arrays are views of one new buffer."""
    layout = _layout(params)
    if layout is None:
        return None
    options, vectors, cuts, size, shape_y, empty, none, fitted = layout
    if empty is not None:  # P = 1: no regressors (xi is ignored, as in the reference)
        xi = empty
    extra = none
    if fitted:
        if composite is None:
            raise ValueError("residual_learning needs the composite sample (covariances)")
        b, m = shape_y
        xs, xis, target = none[2:]
        if composite.target is not None:
            xs = np.ascontiguousarray(composite.x, dtype=float).reshape(b, -1)
            xis = (empty if empty is not None
                   else np.ascontiguousarray(composite.xi, dtype=float).reshape(b, -1))
            target = np.ascontiguousarray(composite.target, dtype=float).reshape(b, m)
        extra = (np.ascontiguousarray(composite.covariance, dtype=float).reshape(-1),
                 np.ascontiguousarray(composite.fit, dtype=float).reshape(-1), xs, xis, target)
    has_target = bool(fitted and composite.target is not None)
    out = np.empty(size)
    try:
        change = evolving_kernel_into(out, False, vector, activity, x, sigma, xi, frozen,
                                      options, vectors, *extra, has_target)
    except TypeError:  # not float64 C arrays of the right dimensions: convert once and retry
        b, r, d = params.base._cache["shape"]
        args = [np.ascontiguousarray(vector, dtype=float).reshape(-1),
                _shaped("activity", activity, (b * r,)), _shaped("x", x, (b, d)),
                _shaped("sigma", sigma, shape_y),
                empty if empty is not None else _shaped("xi", xi, (b, params.n_regressors - 1))]
        change = evolving_kernel_into(out, False, *args, bool(frozen), options, vectors, *extra,
                                      has_target)
    n, n_act, n_y, n_kd, n_rules, n_cov = cuts[:6].tolist()
    covariance, fit = (out[n_rules:n_cov], out[n_cov:]) if fitted else (None, None)
    return PackedEvolvingResult(out[:n], out[n:n_act], out[n_act:n_y].reshape(shape_y),
                                out[n_y:n_kd], change, out[n_kd:n_rules], covariance, fit)
