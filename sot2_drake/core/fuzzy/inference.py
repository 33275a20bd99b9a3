"""The interval type-2 fuzzy inference, eqs. (27)-(30): a Drake-free NumPy reference.

The network's forward pass (Sun, Zhao & Liu, *Entropy* 2023, 25(5), 789; the map from the
paper's equations to the code is ``docs/equations.md``) on a fixed-capacity rule bank with a
leading batch axis ``B`` of independent networks: ``B = 1``, one network for the whole arm,
``x ∈ R^{k·n}`` (the paper's ``[e, ė, q, q̇]``), ``y ∈ R^n``; ``B = n``, one network per joint,
``x_i`` the kinds of joint ``i``, ``y_i`` scalar. Its compiled twin is
:mod:`sot2_drake.core.fuzzy.inference_kernel`.

Choices this module makes (the paper leaves them open; ``docs/equations.md``):

* Normalisation (28) is softmax-like. Every log-firing is ``<= 0``, so the unshifted ``exp``
  cannot overflow; the max shift (per branch for the q-factor, the upper maximum for Nie-Tan and
  KM) is applied whenever a firing sum falls below ``TINY_SUM`` (far-away inputs), where the
  unshifted sum could underflow to 0/0. Elsewhere both give the same result to round-off, and
  skipping the shift saves two NumPy calls per cycle. A network without any active rule
  outputs 0.
* Rules are kept compacted: active rules occupy the first ``K`` slots in creation order.
  Inactive rows hold zero centres and weights and the preset width (``RuleBank.empty`` fills
  width 1.0 unless told otherwise; use the parameters' ``new_bank``).
* The "type-reduced activation" ``φ_j`` used by pruning and by the paper-form gradient is, per
  type reducer: q-factor ``(1-q)φ̄_j + qφ_j``; Nie-Tan ``(f̄_j+f_j)/Σ_k(f̄_k+f_k)``; exact
  Karnik-Mendel, per output ``υ``, ``½(θˡ_jυ/Σθˡ + θʳ_jυ/Σθʳ)`` with ``θ`` the firing levels
  chosen by the active switch points (pruning uses its mean over outputs; its ties:
  :mod:`~sot2_drake.core.fuzzy.type_reduction`). With this ``φ_j`` the weight update
  ``Δω = η_ω φ e`` of (38) is the exact gradient for every reducer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from sot2_drake.core.fuzzy import inference_kernel
from sot2_drake.core.fuzzy.network import (
    TINY_SUM,
    FuzzyParameters,
    RuleBank,
    kernel_unsupported_reason,
)
from sot2_drake.core.fuzzy.type_reduction import km_core

__all__ = ["ForwardPass", "RuleFiring", "activations", "memberships", "forward_pass",
           "network_output", "rule_firing"]


def memberships(x: np.ndarray, centers: np.ndarray, widths: np.ndarray,
                footprint: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _log_firing(x: np.ndarray, c: np.ndarray, s: np.ndarray, active: np.ndarray,
                pm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Log firing ``(B, 2, R)`` (branch 0 = upper, 1 = lower) and ``x - c`` ``(B, R, d)``."""
    diff = x[:, None, :] - c  # (B, R, d)
    d2 = diff * diff
    sb = s[:, None] + pm  # (B, 2, R, d): σ+Δσ, σ-Δσ
    ninv = np.divide(-0.5, sb * sb)
    return np.where(active[:, None, :], np.vecdot(ninv, d2[:, None]), -np.inf), diff


def _check_shapes(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> None:
    b, r, d = params._cache["shape"]
    if bank.centers.shape != (b, r, d):
        raise ValueError(f"bank shape {bank.centers.shape} does not match params (batch, "
                         f"max_rules, n_inputs) = {(b, r, d)}")
    if x.shape != (b, d):
        raise ValueError(f"x must have shape {(b, d)}, got {x.shape}")


def rule_firing(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> RuleFiring:
    """Eq. (28): product t-norm firing ``f̄_j = ∏_i μ̄_ij``, ``f_j = ∏_i μ_ij`` and normalised
    ``φ̄ = f̄/Σf̄``, ``φ = f/Σf`` over active rules, computed in log space with a max shift."""
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    logf, _ = _log_firing(x, bank.centers, bank.widths, bank.active, params._cache["pm"])
    shift = logf[:, 0].max(axis=-1)
    shift = np.where(np.isfinite(shift), shift, 0.0)
    f = np.exp(logf - shift[:, None, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        fn = _shifted_exp(logf, common=False)
        phi = fn / fn.sum(axis=-1, keepdims=True)
    return RuleFiring(log_lower=logf[:, 1], log_upper=logf[:, 0], shift=shift, lower=f[:, 1],
                      upper=f[:, 0], phi_lower=phi[:, 1], phi_upper=phi[:, 0])


class ForwardPass(NamedTuple):
    """One forward pass (27)-(30): what the cycle's output, pruning and gradient step read."""

    logf: np.ndarray  # (B, 2, R)
    diff: np.ndarray  # (B, R, d): x - c
    psi: np.ndarray  # (B, R) or (B, R, m) type-reduced activation
    y: np.ndarray  # (B, m)


_ONE_ZERO = np.array([1.0, 0.0])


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


def forward_pass(c: np.ndarray, s: np.ndarray, w: np.ndarray, active: np.ndarray, q: np.ndarray,
                 x: np.ndarray, params: FuzzyParameters) -> ForwardPass:
    """Eqs. (27)-(30) on raw arrays (the normalisation: the module docstring)."""
    cache = params._cache
    logf, diff = _log_firing(x, c, s, active, cache["pm"])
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
        return ForwardPass(logf, diff, psi, np.vecmat(psi, w))
    # Nie-Tan and KM combine both branches: one common shift (the upper maximum).
    if min(f[:, 0].sum(axis=-1).tolist()) < TINY_SUM:
        f = _shifted_exp(logf, common=True)
    if reducer == "nie_tan":
        fs = f[:, 0] + f[:, 1]
        inv_s = _safe_reciprocal(fs.sum(axis=-1))
        psi = fs * inv_s[:, None]
        return ForwardPass(logf, diff, psi, np.vecmat(psi, w))
    y_l, y_r, up_l, up_r, dl, dr = km_core(f[:, 1], f[:, 0], w)
    fu, fl = f[:, 0, :, None], f[:, 1, :, None]
    # θ_j/Σθ at the active switch points (<= 1; θ·(1/Σθ) could overflow at subnormal Σθ)
    ql = _safe_ratio(np.where(up_l, fu, fl), dl[:, None, :])
    qr = _safe_ratio(np.where(up_r, fu, fl), dr[:, None, :])
    psi = 0.5 * (ql + qr)  # (B, R, m)
    y = np.where(np.isfinite(y_l), 0.5 * (y_l + y_r), 0.0)
    return ForwardPass(logf, diff, psi, y)


def network_output(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """Eqs. (27)-(30): the network output ``y(t)``, ``(B, m)``, for the bank as it is."""
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    if params.kernel != "numpy" and kernel_unsupported_reason(params) is None:
        # the compiled forward pass (inference_kernel.output_kernel), the same arithmetic
        args = [np.ascontiguousarray(a, dtype=float) for a in (
            bank.centers, bank.widths, bank.weights)]
        return inference_kernel.output_kernel(
            *args, np.ascontiguousarray(bank.active, dtype=bool),
            np.ascontiguousarray(bank.q, dtype=float), np.ascontiguousarray(x),
            params._cache["footprint"], inference_kernel.REDUCER_CODES[params.type_reducer])
    return forward_pass(bank.centers, bank.widths, bank.weights, bank.active, bank.q, x,
                        params).y.copy()


def activations(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """Type-reduced activation ``φ_j(x)`` of each rule, ``(B, R)`` (0 for inactive rules; per
    reducer as the module docstring says, Karnik-Mendel's averaged over outputs)."""
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    fw = forward_pass(bank.centers, bank.widths, bank.weights, bank.active, bank.q, x, params)
    psi = fw.psi if fw.psi.ndim == 2 else fw.psi.mean(axis=-1)
    return np.where(bank.active, psi, 0.0)
