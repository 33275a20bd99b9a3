"""The interval type-2 fuzzy inference, eqs. (27)-(30): a Drake-free NumPy reference.

The network's forward pass (Sun, Zhao & Liu, *Entropy* 2023, 25(5), 789; the map from the
paper's equations to the code is ``docs/equations.md``) on a fixed-capacity rule bank with a
leading batch axis ``B`` of independent networks:

* ``B = 1``: one network for the whole arm, ``x ∈ R^{k·n}`` (the paper's ``[e, ė, q, q̇]``),
  ``y ∈ R^n``;
* ``B = n``: one network per joint, ``x_i`` the kinds of joint ``i``, ``y_i`` scalar.

Equation-to-code map
--------------------
=========  ===========================================================================
(27)       :func:`memberships` (and the log-space form inside :func:`rule_firing`)
(28)       :func:`rule_firing` (product t-norm in log space, max-shifted normalisation)
(29)-(30)  :func:`type_reduce`, :func:`network_output` (q-factor; Nie-Tan and exact
           Karnik-Mendel options, :func:`karnik_mendel_interval`)
(31)-(38)  the cycle: :mod:`sot2_drake.core.fuzzy_evolving`
=========  ===========================================================================

Choices this module makes (the paper leaves them open; ``docs/equations.md``)
-----------------------------------------------------------------------------
* Normalisation (28) is softmax-like. Every log-firing is ``<= 0``, so the unshifted ``exp``
  cannot overflow; the max shift (per branch for the q-factor, the upper maximum for Nie-Tan and
  KM) is applied whenever a firing sum falls below ``1e-250`` (far-away inputs), where the
  unshifted sum could underflow to 0/0. Elsewhere both give the same result to round-off, and
  skipping the shift saves two NumPy calls per cycle.
* Rules are kept compacted: active rules occupy the first ``K`` slots in creation order.
  Inactive rows hold zero centres and weights and the preset width (``RuleBank.empty`` fills
  width 1.0 unless told otherwise; use the parameters' ``new_bank``).
* The "type-reduced activation" ``φ_j`` used by pruning and by the paper-form gradient is, per
  type reducer: q-factor ``(1-q)φ̄_j + qφ_j``; Nie-Tan ``(f̄_j+f_j)/Σ_k(f̄_k+f_k)``; exact
  Karnik-Mendel, per output ``υ``, ``½(θˡ_jυ/Σθˡ + θʳ_jυ/Σθʳ)`` with ``θ`` the firing levels
  chosen by the active switch points (pruning uses its mean over outputs). With this ``φ_j``
  the weight update ``Δω = η_ω φ e`` of (38) is the exact gradient for every reducer.
* Karnik-Mendel ties: where several switch points give the optimal centroid (rules whose
  consequent equals it, e.g. weights clipped to the same ``weight_limit``; or ``f̄_j = f_j``),
  the interval is the same whichever is taken but ``θ`` (so ``φ_j``) is not. The first switch
  point whose centroid is within ``KM_TIE·max_j|ω_jυ|`` (≈ 9e-13 relative) of the optimum is
  taken — with all consequents equal ``φ_j = ½(f_j/Σf + f̄_j/Σf̄)`` — rather than the one the
  round-off favours, so that the compiled kernel and this code agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from sot2_drake.core import fuzzy_kernel_loops
from sot2_drake.core.fuzzy_types import (
    KM_TIE,
    TINY_SUM,
    TYPE_REDUCERS,
    FuzzyParameters,
    RuleBank,
    kernel_unsupported_reason,
)

__all__ = [
    "ForwardPass",
    "RuleFiring",
    "activations",
    "karnik_mendel_interval",
    "memberships",
    "forward_pass",
    "network_output",
    "rule_firing",
    "type_reduce",
]



# --------------------------------------------------------------------------------------------
# Forward pass: (27)-(30)
# --------------------------------------------------------------------------------------------


def memberships(
    x: np.ndarray, centers: np.ndarray, widths: np.ndarray, footprint: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (27): lower and upper Gaussian memberships ``(μ_ij, μ̄_ij)``, each ``(B, R, d)``.

    ``μ̄ = exp(-½(x-c)²/(σ+Δσ)²)``, ``μ = exp(-½(x-c)²/(σ-Δσ)²)``; requires ``σ > Δσ``.
    """
    x = np.asarray(x, dtype=float)
    d2 = (x[:, None, :] - centers) ** 2
    dsig = np.asarray(footprint, dtype=float)
    upper = np.exp(-0.5 * d2 / (widths + dsig) ** 2)
    lower = np.exp(-0.5 * d2 / (widths - dsig) ** 2)
    return lower, upper


@dataclass(frozen=True, eq=False)
class RuleFiring:
    """Eq. (28) firing of every rule, all arrays ``(B, R)``; inactive rules are 0.

    ``log_lower``/``log_upper`` are the unshifted ``ln f_j``/``ln f̄_j`` (``-inf`` for inactive
    rules); ``lower``/``upper`` are ``f``/``f̄`` rescaled by a common per-network factor
    ``exp(-shift)`` (``shift`` = the largest ``ln f̄``, so nothing underflows to 0/0);
    ``phi_lower``/``phi_upper`` are the normalised ``φ``/``φ̄``.
    """

    log_lower: np.ndarray
    log_upper: np.ndarray
    shift: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    phi_lower: np.ndarray
    phi_upper: np.ndarray


def _log_firing(
    x: np.ndarray, c: np.ndarray, s: np.ndarray, active: np.ndarray, pm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Log firing ``(B, 2, R)`` (branch 0 = upper, 1 = lower) plus reusable intermediates."""
    diff = x[:, None, :] - c  # (B, R, d)
    d2 = diff * diff
    sb = s[:, None] + pm  # (B, 2, R, d): σ+Δσ, σ-Δσ
    ninv = np.divide(-0.5, sb * sb)
    logf = np.where(active[:, None, :], np.vecdot(ninv, d2[:, None]), -np.inf)
    return logf, diff, d2, sb


def _check_shapes(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> None:
    b, r, d = params._cache["shape"]
    if bank.centers.shape != (b, r, d):
        raise ValueError(
            f"bank shape {bank.centers.shape} does not match params (batch, max_rules, "
            f"n_inputs) = {(b, r, d)}"
        )
    if x.shape != (b, d):
        raise ValueError(f"x must have shape {(b, d)}, got {x.shape}")


def rule_firing(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> RuleFiring:
    """Eq. (28): product t-norm firing ``f̄_j = ∏_i μ̄_ij``, ``f_j = ∏_i μ_ij`` and normalised
    ``φ̄ = f̄/Σf̄``, ``φ = f/Σf`` over active rules, computed in log space with a max shift."""
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    logf, _, _, _ = _log_firing(x, bank.centers, bank.widths, bank.active, params._cache["pm"])
    shift = logf[:, 0].max(axis=-1)
    shift = np.where(np.isfinite(shift), shift, 0.0)
    f = np.exp(logf - shift[:, None, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = logf.max(axis=-1, keepdims=True)
        fn = np.exp(logf - np.where(np.isfinite(mx), mx, 0.0))
        phi = fn / fn.sum(axis=-1, keepdims=True)
    return RuleFiring(
        log_lower=logf[:, 1],
        log_upper=logf[:, 0],
        shift=shift,
        lower=f[:, 1],
        upper=f[:, 0],
        phi_lower=phi[:, 1],
        phi_upper=phi[:, 0],
    )


def _km_core(
    fl: np.ndarray, fu: np.ndarray, w: np.ndarray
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


def karnik_mendel_interval(
    f_lower: np.ndarray, f_upper: np.ndarray, consequents: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact Karnik-Mendel centroid interval ``[y_l, y_r]`` (the type reducer option of (29)).

    ``y_l = min`` and ``y_r = max`` of ``Σ_j θ_j ω_j / Σ_j θ_j`` over ``θ_j ∈ [f_j, f̄_j]``,
    found by sorting the consequents and enumerating all ``R+1`` switch points (exact).

    Args:
        f_lower: ``(..., R)`` lower firing levels ``f_j >= 0`` (unnormalised).
        f_upper: ``(..., R)`` upper firing levels ``f̄_j >= f_j``.
        consequents: ``(..., R, m)`` rule consequents, or ``(..., R)`` for a single output.

    Returns:
        ``(y_l, y_r)``, each ``(..., m)`` (or ``(...)`` for single-output consequents); NaN
        where every firing level is zero.
    """
    fl = np.asarray(f_lower, dtype=float)
    fu = np.asarray(f_upper, dtype=float)
    w = np.asarray(consequents, dtype=float)
    single = w.ndim == fl.ndim
    if single:
        w = w[..., None]
    fl, fu = np.broadcast_arrays(fl, fu)
    y_l, y_r, _, _, _, _ = _km_core(fl, fu, w)
    if single:
        return y_l[..., 0], y_r[..., 0]
    return y_l, y_r


class ForwardPass(NamedTuple):
    """One forward pass (27)-(30): what the cycle's output, pruning and gradient step read."""

    logf: np.ndarray  # (B, 2, R)
    diff: np.ndarray  # (B, R, d)
    d2: np.ndarray  # (B, R, d)
    sb: np.ndarray  # (B, 2, R, d)
    f: np.ndarray  # (B, 2, R) shifted firing
    psi: np.ndarray  # (B, R) or (B, R, m) type-reduced activation
    y: np.ndarray  # (B, m)
    coef: np.ndarray | None  # q-factor: (B, 2) = ((1-q)/S̄, q/S); nie_tan: (B,) = 1/S
    km: tuple[np.ndarray, ...] | None  # KM internals


_ONE_ZERO = np.array([1.0, 0.0])
# Below this, a firing sum could lose precision (subnormal numbers): then apply the max shift.


def _q_weights(q: np.ndarray, cache: dict[str, Any]) -> np.ndarray:
    """``(B, 2)`` read-only ``(1-q, q)``; the last one is cached (q rarely changes)."""
    key = q.tolist()
    last = cache.get("q_weights")
    if last is not None and last[0] == key:
        return last[1]
    qw = np.abs(q[:, None] - _ONE_ZERO)
    qw.flags.writeable = False
    cache["q_weights"] = (key, qw)
    return qw


def _shifted_exp(logf: np.ndarray, common: bool) -> np.ndarray:
    """``exp(logf - max)``: per branch, or ``common`` (the upper branch's max) for both."""
    mx = logf[:, :1] if common else logf
    mx = mx.max(axis=-1, keepdims=True)
    return np.exp(logf - np.where(np.isfinite(mx), mx, 0.0))


def _safe_reciprocal(a: np.ndarray) -> np.ndarray:
    return np.divide(1.0, a, out=np.zeros_like(a), where=a > 0)


def _safe_ratio(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``a / d``, 0 where ``d`` is not > 0 (``d`` broadcast to ``a``)."""
    d = np.broadcast_to(d, a.shape)
    return np.divide(a, d, out=np.zeros_like(a), where=d > 0)


def forward_pass(
    c: np.ndarray,
    s: np.ndarray,
    w: np.ndarray,
    active: np.ndarray,
    q: np.ndarray,
    x: np.ndarray,
    params: FuzzyParameters,
) -> ForwardPass:
    """Eqs. (27)-(30) on raw arrays. Every exponent is <= 0, so the unshifted ``exp`` cannot
    overflow; the softmax-style max shift is applied whenever a firing sum is small enough to
    lose precision (far-away inputs), which gives the same result to round-off otherwise. A
    network without any active rule outputs 0."""
    cache = params._cache
    logf, diff, d2, sb = _log_firing(x, c, s, active, cache["pm"])
    reducer = params.type_reducer
    f = np.exp(logf)
    if reducer == "q_factor":
        # Each branch is normalised on its own (and, if needed, shifted on its own).
        ssum = f.sum(axis=-1)  # (B, 2)
        if min(ssum.ravel().tolist()) >= TINY_SUM:
            coef = _q_weights(q, cache) / ssum  # ((1-q)/S̄, q/S)
        else:
            f = _shifted_exp(logf, common=False)
            coef = _q_weights(q, cache) * _safe_reciprocal(f.sum(axis=-1))
        psi = np.vecmat(coef, f)  # (1-q)φ̄ + qφ
        y = np.vecmat(psi, w)
        return ForwardPass(logf, diff, d2, sb, f, psi, y, coef, None)
    # Nie-Tan and KM combine both branches: one common shift (the upper maximum).
    if min(f[:, 0].sum(axis=-1).tolist()) < TINY_SUM:
        f = _shifted_exp(logf, common=True)
    if reducer == "nie_tan":
        fs = f[:, 0] + f[:, 1]
        inv_s = _safe_reciprocal(fs.sum(axis=-1))
        psi = fs * inv_s[:, None]
        y = np.vecmat(psi, w)
        return ForwardPass(logf, diff, d2, sb, f, psi, y, inv_s, None)
    y_l, y_r, up_l, up_r, dl, dr = _km_core(f[:, 1], f[:, 0], w)
    fu, fl = f[:, 0, :, None], f[:, 1, :, None]
    # θ_j/Σθ at the active switch points (<= 1; θ·(1/Σθ) could overflow at subnormal Σθ)
    ql = _safe_ratio(np.where(up_l, fu, fl), dl[:, None, :])
    qr = _safe_ratio(np.where(up_r, fu, fl), dr[:, None, :])
    psi = 0.5 * (ql + qr)  # (B, R, m)
    y = np.where(np.isfinite(y_l), 0.5 * (y_l + y_r), 0.0)
    return ForwardPass(logf, diff, d2, sb, f, psi, y, None, (y_l, y_r, up_l, up_r, ql, qr))


def type_reduce(
    f_lower: np.ndarray,
    f_upper: np.ndarray,
    weights: np.ndarray,
    q: float | np.ndarray = 0.5,
    reducer: str = "q_factor",
) -> np.ndarray:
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


def network_output(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """Eqs. (27)-(30): the network output ``y(t)``, ``(B, m)``, for the bank as it is."""
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    if params.kernel != "numpy" and kernel_unsupported_reason(params) is None:
        # the compiled forward pass (fuzzy_kernel_loops.output_kernel), the same arithmetic
        args = [np.ascontiguousarray(a, dtype=float) for a in (
            bank.centers, bank.widths, bank.weights)]
        return fuzzy_kernel_loops.output_kernel(
            *args, np.ascontiguousarray(bank.active, dtype=bool),
            np.ascontiguousarray(bank.q, dtype=float), np.ascontiguousarray(x),
            params._cache["footprint"], int(fuzzy_kernel_loops.REDUCER_CODES[
                params.type_reducer]))
    return forward_pass(
        bank.centers, bank.widths, bank.weights, bank.active, bank.q, x, params
    ).y.copy()


def activations(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """Type-reduced activation ``φ_j(x)`` of each rule, ``(B, R)`` (0 for inactive rules).

    q-factor ``(1-q)φ̄_j + qφ_j`` (the ``φ_j`` of (36)-(38)); Nie-Tan ``(f̄_j+f_j)/Σ(f̄+f)``;
    Karnik-Mendel: the switch-point activation averaged over outputs.
    """
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    fw = forward_pass(bank.centers, bank.widths, bank.weights, bank.active, bank.q, x, params)
    psi = fw.psi if fw.psi.ndim == 2 else fw.psi.mean(axis=-1)
    return np.where(bank.active, psi, 0.0)
