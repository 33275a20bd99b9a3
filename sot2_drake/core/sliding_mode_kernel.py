"""The sliding-mode law of Section 3.1, compiled: one call per control period.

From the arm's state x = [q, q̇], the desired [q_d, q̇_d] and q̈_d (Λ the surface gain, P the
feedback gain, per joint):

    e = q_d − q,   s = Λe + ė,   q̇_r = q̇_d + Λe,   q̈_r = q̈_d + Λė,
    τ = H(q) q̈_r + C(q,q̇) q̇_r + G(q) + F(q̇) + P s,

with F(q̇) = λ sgn(q̇) (λ tanh(q̇/ε) when smoothed) + b q̇ the model's friction. The model terms
come from the compiled inverse dynamics (:mod:`sot2_drake.core.inverse_dynamics_kernel`) of the
model without friction and joint damping, ID(q, w, α) = H(q)α + C(q,w)w + G(q) (with the
rotor's reflected inertia in H), twice: C(q,·)· is a symmetric bilinear form, so with
w₁ = (q̇ + q̇_r)/(2√2) and w₂ = (q̇ − q̇_r)/2,

    2·ID(q, w₁, q̈_r) − ID(q, w₂, q̈_r) = H q̈_r + C(q,q̇) q̇_r + G

(exactly in exact arithmetic), the identity the Drake-systems controller
(:class:`~sot2_drake.systems.smc.SlidingModeControllerDiagram`) evaluates with Drake's
``InverseDynamics``. :class:`~sot2_drake.systems.smc.SlidingModeController` is its adapter.
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core.inverse_dynamics_kernel import (
    TreeArrays,
    coulomb_friction,
    tiny_tree,
    unpack_tree,
    unpacked_inverse_dynamics,
)
from sot2_drake.core.jit import numba

__all__ = ["AVAILABLE", "law_constants", "sliding_mode_period", "warm_up"]

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (else the Drake-systems controller runs the law)."""


def law_constants(tree: TreeArrays, surface_gain: np.ndarray, feedback_gain: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(tree_ints, tree_floats, gains)`` for :func:`sliding_mode_period` (Λ, P per joint,
    size n): the model's tree
    (:meth:`TreeArrays.packed`) without its friction and joint damping (the law's H, C, G see
    gravity and the reflected inertia only), and ``gains`` = [Λ, P, λ, b, ε] (the friction F
    from ``tree``'s coulomb, viscous and smoothing)."""
    n = tree.damping.size
    zeros = np.zeros(n)
    bare = tree._replace(damping=zeros, coulomb=zeros, viscous=zeros, smoothing=0.0)
    ints, floats = bare.packed()
    gains = np.concatenate([surface_gain, feedback_gain, tree.coulomb, tree.viscous,
                            [tree.smoothing]]).astype(float)
    return ints, floats, gains


def sliding_mode_period(tree_ints: np.ndarray, tree_floats: np.ndarray, gains: np.ndarray,
                        x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray, torque: np.ndarray,
                        surface: np.ndarray) -> bool:
    """Writes τ and s of the module docstring into ``torque`` and ``surface`` (n,) from
    :func:`law_constants`' arrays; returns False (writing nothing) when ``x`` is not finite."""
    n = surface.size
    total = 0.0
    for i in range(2 * n):
        total += x[i]
    if not math.isfinite(total):
        return False
    lam, gain = gains[:n], gains[n:2 * n]
    coulomb, viscous, smoothing = gains[2 * n:3 * n], gains[3 * n:4 * n], gains[4 * n]
    scratch = np.empty((5, n))
    w_plus, w_minus, a_r, plus, minus = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    q, v = x[:n], x[n:2 * n]
    root8 = 2.0 * math.sqrt(2.0)
    for i in range(n):
        e, e_dot = x_d[i] - q[i], x_d[n + i] - v[i]
        surface[i] = lam[i] * e + e_dot
        v_r = x_d[n + i] + lam[i] * e
        a_r[i] = a_d[i] + lam[i] * e_dot
        w_plus[i] = (v[i] + v_r) / root8
        w_minus[i] = 0.5 * (v[i] - v_r)
    tree = unpack_tree(tree_ints, tree_floats)
    unpacked_inverse_dynamics(tree, q, w_plus, a_r, plus)
    unpacked_inverse_dynamics(tree, q, w_minus, a_r, minus)
    for i in range(n):
        torque[i] = (2.0 * plus[i] - minus[i] + coulomb_friction(coulomb[i], smoothing, v[i])
                     + (gain[i] * surface[i] + viscous[i] * v[i]))
    return True


if AVAILABLE:
    sliding_mode_period = numba.njit(cache=True)(sliding_mode_period)


def warm_up() -> None:
    """Compiles (or loads from the on-disk cache) :func:`sliding_mode_period`."""
    if not AVAILABLE:
        return
    ints, floats, gains = law_constants(tiny_tree(), np.ones(1), np.ones(1))
    sliding_mode_period(ints, floats, gains, np.zeros(2), np.zeros(2), np.zeros(1),
                        np.zeros(1), np.zeros(1))
