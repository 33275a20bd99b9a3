"""The damping of the loop the compensator's weights close with the SMC, on one joint along
one regressor direction (docs/fuzzy.md, "The loop's damping").

Per period the SMC leaves s_{k+1} = a s_k + (h/h_ii)(r_k − u_k), a = 1 − c, c = ω h (the SMC's
bandwidth times the period: 0.05 for the defaults at every period), and the weights add
u_{k+1} = (1 − ℓ) u_k + μ P_i σ_k (ℓ the leakage per period, μ ``fuzzy.learning_fraction``),
with the teaching signal σ_k = s_k, or with a lead σ_k = s_k + κ (s_k − s_{k−1}). The
residual r reaches s through S(z) times what it does under the SMC alone:

    S(z) = z (z − a)(z − 1 + ℓ) / (z (z − a)(z − 1 + ℓ) + μ c ((1 + κ) z − κ))

    python examples/learning_loop_damping.py [c] [leakage]

prints, per μ (κ = 0), the slowest root's damping ratio ζ (of its equivalent continuous pole),
its frequency ω_n h (rad per period) and the peak of |S| over the frequencies; then, at
μ = 0.7, the peak per lead κ and |S| at 0.01 rad per period (the suppression of a slow
residual).
"""

from __future__ import annotations

import sys

import numpy as np

FREQUENCIES = np.linspace(1e-4, np.pi, 20000)
"""θ (rad per period) at which |S(e^{iθ})| is evaluated."""


def characteristic(c: float, leakage: float, mu: float, lead: float = 0.0) -> np.ndarray:
    """The coefficients of z (z − a)(z − 1 + ℓ) + μ c ((1 + κ) z − κ), highest first."""
    loop = np.polymul([1.0, 0.0], np.polymul([1.0, -(1.0 - c)], [1.0, -(1.0 - leakage)]))
    return loop + np.array([0.0, 0.0, mu * c * (1.0 + lead), -mu * c * lead])


def sensitivity(c: float, leakage: float, mu: float, lead: float = 0.0,
                theta: np.ndarray = FREQUENCIES) -> np.ndarray:
    """|S(e^{iθ})|: the residual's effect on s with the weights over that under smc alone."""
    w = np.exp(1j * theta)
    loop = w * (w - (1.0 - c)) * (w - (1.0 - leakage))
    return np.abs(loop / (loop + mu * c * ((1.0 + lead) * w - lead)))


def slowest_pole(c: float, leakage: float, mu: float, lead: float = 0.0) -> tuple[float, float]:
    """(ζ, ω_n h) of the root of largest modulus (of the complex pair, when there is one)."""
    roots = np.roots(characteristic(c, leakage, mu, lead))
    z = roots[np.argmax(np.abs(roots) + 1e-12 * (roots.imag > 0))]
    s = np.log(z)
    return float(-s.real / abs(s)), float(abs(s))


def main(argv: list[str]) -> None:
    c = float(argv[0]) if argv else 0.05
    leakage = float(argv[1]) if len(argv) > 1 else 0.003
    print(f"c = ω h = {c:g}, leakage {leakage:g} per period")
    print("| μ | ζ of the pole | ω_n h (rad per period) | peak of \\|S\\| |")
    print("|---|---|---|---|")
    for mu in (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9):
        zeta, wn = slowest_pole(c, leakage, mu)
        print(f"| {mu:g} | {zeta:.3f} | {wn:.3f} | {sensitivity(c, leakage, mu).max():.2f} |")
    print()
    print("| κ at μ = 0.7 | peak of \\|S\\| | \\|S\\| at 0.01 rad per period | largest \\|z\\| |")
    print("|---|---|---|---|")
    for lead in (0.0, 2.0, 5.0, 10.0):
        peak = sensitivity(c, leakage, 0.7, lead).max()
        slow = sensitivity(c, leakage, 0.7, lead, np.array([0.01]))[0]
        largest = np.abs(np.roots(characteristic(c, leakage, 0.7, lead))).max()
        print(f"| {lead:g} | {peak:.2f} | {slow:.3f} | {largest:.4f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
