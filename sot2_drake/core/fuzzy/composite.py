"""Composite learning: each rule's TSK consequent fitted to the measured model residual.

The weight law of the self-evolving cycle, ΔW_j = η φ_j ξ̃ σ, learns only whatever cancels the
sliding variable now; with several rules the normalised firing shares that step between them, so
no rule converges to the residual of its own region. Composite adaptive control (Slotine & Li
1989; Pan & Yu 2015) adds a second, supervised law driven by a *prediction error*: the residual
torque the controller's model misses is measured,

    r̂ = τ_applied − [Ĥ(q) q̈ + Ĉ(q, q̇) q̇ + Ĝ(q) + F̂(q̇)],

(q̈ from the measured velocities; the samples: :class:`~sot2_drake.core.fuzzy.sample.
ResidualSampler`). Each rule's consequent becomes c_j = (W_j + F_j) ξ̃: W_j learns from σ as
before, and F_j is fitted to r̂ where the rule is valid, by a recursive least-squares step per
rule weighted by its normalised firing a_j = φ_j(x) (local model networks: Nelles 2001,
LOLIMOT; Schaal & Atkeson 1998, receptive-field weighted regression):

    g = a P z / (λ_j + a zᵀ P z),   F_z ← F_z + g (r̂ − F_zᵀ z)ᵀ,   P ← (P − g (P z)ᵀ) / λ_j,

with z = ξ̃ / scale (P dimensionless), the forgetting λ_j = 1 − (1 − λ) a_j only where the rule
fires (a rule not visited keeps its fit and covariance), and tr P capped at its initial value
(forgetting never inflates P beyond where a new rule starts: no wind-up along a direction the
data never excites, and no forgetting until the excited directions' P has shrunk again). A new
rule starts at P = p0 I and F = the network's local fit at its centre; the weight bound and
leakage act on W only. Each rule fits its own region, so a rule added later does not disturb
what the others learnt, and the bank converges to the local least-squares fit of the residual.

**A global part** (hierarchical local model networks, Nelles 2001 §14; why:
``docs/fuzzy.md``): one more consequent F_0, shared by every rule, fitted by plain RLS
(forgetting ``global_forgetting`` λ_0, the same trace cap) and stored as one more slot after the
R rules' (``(B, R+1, …)``; no rule ever shifts into or out of it): c_j = (W_j + F_0 + F_j) ξ̃.
``global_local_rls`` fits F_0 to r̂ and the rules' F_j to what it leaves, r̂ − F_0ᵀ z;
``local_global_rls`` the F_j to r̂ and F_0 to what the bank's prediction leaves,
r̂ − Σ_j a_j F_jᵀ z.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["GLOBAL_FIRST", "LOCAL_FIRST", "RESIDUAL_LEARNING", "CompositeSample",
           "composite_update", "fit_order", "local_rls_update", "new_covariance"]

RESIDUAL_LEARNING = ("none", "local_rls", "global_local_rls", "local_global_rls")
"""The σ-driven law alone, plus the per-rule fit, and the two cascades with a global part."""

GLOBAL_FIRST, LOCAL_FIRST = 1, 2
"""The order of the two fits (:func:`fit_order`)."""

MIN_ACTIVATION = 1e-6
"""A rule whose firing at the sample is below this is not updated (nor forgotten)."""


class CompositeSample(NamedTuple):
    """One measured sample of the residual and what the network saw then.

    Attributes:
        covariance: ``(B, R+G, P, P)`` each rule's covariance; fit: ``(B, R+G, P·m)`` each
            rule's fitted consequent, then (G = 1, a global fit) the global fit's (the cycle
            updates copies, never the caller's arrays).
        x: ``(B, d)`` antecedent inputs at the sample; xi: ``(B, P-1)`` its regressors.
        target: ``(B, m)`` the measured residual r̂ (N·m), or None for no sample this cycle
            (the covariance still follows the structure).
    """

    covariance: np.ndarray
    fit: np.ndarray
    x: np.ndarray | None = None
    xi: np.ndarray | None = None
    target: np.ndarray | None = None


def new_covariance(p: int, initial: float) -> np.ndarray:
    """P of a new rule: ``initial`` × the identity (P × P)."""
    return initial * np.eye(p)


def fit_order(residual_learning: str) -> int:
    """0 without a global fit, else :data:`GLOBAL_FIRST` or :data:`LOCAL_FIRST`."""
    return {"global_local_rls": GLOBAL_FIRST, "local_global_rls": LOCAL_FIRST}.get(
        residual_learning, 0)


def composite_update(weights: np.ndarray, covariance: np.ndarray, active: np.ndarray,
                     phi: np.ndarray, z: np.ndarray, target: np.ndarray, scale: np.ndarray,
                     forgetting: float, trace_cap: float, global_forgetting: float | None = None,
                     order: int = GLOBAL_FIRST) -> None:
    """In place: the composite fit's step. ``weights`` ``(B, R+G, P·m)``, ``covariance``
    ``(B, R+G, P, P)``, ``active``/``phi`` ``(B, R)``, the rest as :func:`local_rls_update`.
    With ``global_forgetting`` (G = 1) the global slot takes plain RLS steps (activation 1,
    λ_0), first towards ``target`` (``order`` :data:`GLOBAL_FIRST`) or after the rules, towards
    what their prediction leaves (:data:`LOCAL_FIRST`; the module docstring)."""
    b, r = active.shape
    if global_forgetting is None:
        local_rls_update(weights, covariance, active, phi, z, target, scale, forgetting,
                         trace_cap)
        return
    p = z.shape[1]
    m = weights.shape[2] // p
    one = np.ones((b, 1))
    fit0, cov0 = weights[:, r:].copy(), covariance[:, r:].copy()
    fit, cov = weights[:, :r].copy(), covariance[:, :r].copy()
    if order == LOCAL_FIRST:
        local_rls_update(fit, cov, active, phi, z, target, scale, forgetting, trace_cap)
        wj = fit.reshape(b, r, p, m) * scale[None, None, :, None]
        a = np.where(active, phi, 0.0)
        left = target - np.einsum("br,brm->bm", a, np.einsum("bp,brpm->brm", z, wj))
        local_rls_update(fit0, cov0, one > 0.0, one, z, left, scale, global_forgetting,
                         trace_cap)
    else:
        local_rls_update(fit0, cov0, one > 0.0, one, z, target, scale, global_forgetting,
                         trace_cap)
        w0 = fit0.reshape(b, p, m) * scale[None, :, None]
        left = target - np.einsum("bp,bpm->bm", z, w0)
        local_rls_update(fit, cov, active, phi, z, left, scale, forgetting, trace_cap)
    weights[:, r:], covariance[:, r:] = fit0, cov0
    weights[:, :r], covariance[:, :r] = fit, cov


def local_rls_update(weights: np.ndarray, covariance: np.ndarray, active: np.ndarray,
                     phi: np.ndarray, z: np.ndarray, target: np.ndarray, scale: np.ndarray,
                     forgetting: float, trace_cap: float) -> None:
    """In place: one firing-weighted RLS step of every active rule towards ``target``:
    ``weights`` ``(B, R, P·m)`` the fitted consequents F (natural units, P-major),
    ``covariance`` ``(B, R, P, P)``, ``active``/``phi`` ``(B, R)`` (the normalised firing at
    the sample), ``z`` ``(B, P)`` the normalised regressors ξ̃ / ``scale`` ``(P,)``, ``target``
    ``(B, m)`` the measured residual, λ = ``forgetting``, ``trace_cap`` the largest tr P."""
    if not (weights.flags.c_contiguous and covariance.flags.c_contiguous):
        raise ValueError("local_rls_update updates in place: C-contiguous arrays only")
    b, r, pm = weights.shape
    p = z.shape[1]
    m = pm // p
    on = active & (phi >= MIN_ACTIVATION)
    if not on.any():
        return
    a = np.where(on, phi, 0.0)  # (B, R)
    pz = np.einsum("brpq,bq->brp", covariance, z)  # P z per rule
    lam = 1.0 - (1.0 - forgetting) * a
    denom = lam + a * np.einsum("bp,brp->br", z, pz)
    gain = (a / denom)[:, :, None] * pz  # (B, R, P)
    w = weights.reshape(b, r, p, m)
    wz = w * scale[None, None, :, None]  # normalised coordinates
    error = target[:, None, :] - np.einsum("bp,brpm->brm", z, wz)
    wz += gain[:, :, :, None] * error[:, :, None, :]
    w[...] = np.where(on[:, :, None, None], wz / scale[None, None, :, None], w)
    updated = covariance - gain[:, :, :, None] * pz[:, :, None, :]
    # forgetting only while tr P / λ stays within the cap
    trace = np.einsum("brpp->br", updated)
    divide = np.where(trace / lam <= trace_cap, lam, 1.0)
    updated /= divide[:, :, None, None]
    updated = 0.5 * (updated + np.swapaxes(updated, 2, 3))
    covariance[...] = np.where(on[:, :, None, None], updated, covariance)
