"""Composite learning: each rule's TSK consequent fitted to the measured model residual.

The weight law of the self-evolving cycle, ΔW_j = η φ_j ξ̃ σ, learns only whatever cancels the
sliding variable now; with several rules the normalised firing shares that step between them, so
no rule converges to the residual of its own region and the bank tracks a moving optimum as a
single global rule would. Composite adaptive control (Slotine & Li 1989; Pan & Yu 2015, composite
learning) adds a second, supervised law driven by a *prediction error*: the residual torque the
controller's model misses is measured,

    r̂ = τ_applied − [Ĥ(q) q̈ + Ĉ(q, q̇) q̇ + Ĝ(q) + F̂(q̇)],

(q̈ from the measured velocities). Each rule's consequent becomes the sum of two parts,
c_j = (W_j + F_j) ξ̃: W_j learns from σ as before (the part that cancels what is left now), and
the fitted part F_j is fitted to r̂ where the rule is valid, by a recursive least-squares step
per rule weighted by its normalised firing a_j = φ_j(x), the local learning of local model
networks (Nelles 2001, LOLIMOT; Schaal & Atkeson 1998, receptive-field weighted regression):

    g = a P z / (λ_j + a zᵀ P z),   F_z ← F_z + g (r̂ − F_zᵀ z)ᵀ,   P ← (P − g (P z)ᵀ) / λ_j,

with z = ξ̃ / scale (the regressors normalised by their preset scale, so P is dimensionless),
the forgetting λ_j = 1 − (1 − λ) a_j applied only where the rule fires (a rule that is not
visited keeps its fit and its covariance), and tr P capped at its initial value (forgetting
never inflates P beyond where a new rule starts; along a direction the data never excites, P
grows until the cap and forgetting then pauses: no wind-up, but also no forgetting until the
excited directions' P has shrunk again). A new rule starts at P = p0 I and F = the
network's local fit at its centre. The weight bound and leakage act on W only. Because each rule
fits its own region, a rule added later does not disturb what the others learnt,
and the bank converges to the local least-squares fit of the residual instead of chasing it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RESIDUAL_LEARNING", "CompositeSample", "local_rls_update", "new_covariance"]

RESIDUAL_LEARNING = ("none", "local_rls")
"""``"none"``: the s- (or e-) driven law alone; ``"local_rls"``: plus the per-rule fit."""

MIN_ACTIVATION = 1e-6
"""A rule whose firing at the sample is below this is not updated (nor forgotten)."""


class CompositeSample:
    """One measured sample of the residual and what the network saw then.

    Attributes:
        covariance: ``(B, R, P, P)`` each rule's covariance; fit: ``(B, R, P·m)`` each rule's
            fitted consequent W_fit (the cycle updates copies, never the caller's arrays).
        x: ``(B, d)`` antecedent inputs at the sample; xi: ``(B, P-1)`` its regressors.
        target: ``(B, m)`` the measured residual r̂ (N·m), or None for no sample this cycle
            (the covariance still follows the structure).
    """

    __slots__ = ("covariance", "fit", "x", "xi", "target")

    def __init__(self, covariance: np.ndarray, fit: np.ndarray, x: np.ndarray | None = None,
                 xi: np.ndarray | None = None, target: np.ndarray | None = None) -> None:
        self.covariance = covariance
        self.fit = fit
        self.x = x
        self.xi = xi
        self.target = target


def new_covariance(p: int, initial: float) -> np.ndarray:
    """P of a new rule: ``initial`` × the identity (P × P)."""
    return initial * np.eye(p)


def local_rls_update(
    weights: np.ndarray,
    covariance: np.ndarray,
    active: np.ndarray,
    phi: np.ndarray,
    z: np.ndarray,
    target: np.ndarray,
    scale: np.ndarray,
    forgetting: float,
    trace_cap: float,
) -> None:
    """In place: one firing-weighted RLS step of every active rule towards ``target``.

    Args:
        weights: ``(B, R, P·m)`` the fitted consequents F (natural units, P-major).
        covariance: ``(B, R, P, P)``.
        active: ``(B, R)``; phi: ``(B, R)`` normalised firing at the sample.
        z: ``(B, P)`` the normalised regressors ξ̃ / scale at the sample.
        target: ``(B, m)`` the measured residual.
        scale: ``(P,)`` the regressor scales (1 for the constant).
        forgetting: λ in (0, 1]; trace_cap: the largest tr P forgetting may reach.
    """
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
