"""The SMC's tracking signals (Section 3.1) as linear maps of z = [q, q̇, q_d, q̇_d, q̈_d].

With Λ the SMC's surface gain (diagonal): e = q_d − q, ė = q̇_d − q̇, s = Λe + ė,
q̇_r = q̇_d + Λe, q̈_r = q̈_d + Λė, and the plain q, q̇, q_d, q̇_d, q̈_d. Each is an (n, 5n)
matrix of z, so a controller forms any set of them with one product: the compiled SMC
(:class:`~sot2_drake.systems.smc.SlidingModeControllerDiagram`, one ``MatrixGain``) and the fuzzy
compensator's inputs (:mod:`sot2_drake.core.fuzzy.inputs_kernel`).
"""

from __future__ import annotations

import numpy as np

SIGNALS: tuple[str, ...] = ("e", "e_dot", "q", "q_dot", "q_d", "q_dot_d", "q_ddot_d",
                            "q_dot_r", "q_ddot_r", "s")
"""The signals :func:`signal_matrix` knows (the compensator's input kinds)."""


def signal_matrix(kind: str, surface_gain: np.ndarray) -> np.ndarray:
    """The (n, 5n) matrix M with ``kind`` = M z, z = [q, q̇, q_d, q̇_d, q̈_d]; n is the size of
    ``surface_gain`` (Λ, per joint; only q̇_r, q̈_r and s depend on it)."""
    lam = np.diag(np.asarray(surface_gain, dtype=float))
    n = lam.shape[0]
    eye, zero = np.eye(n), np.zeros((n, n))
    blocks = {  # columns: q, q̇, q_d, q̇_d, q̈_d
        "e": (-eye, zero, eye, zero, zero), "e_dot": (zero, -eye, zero, eye, zero),
        "q": (eye, zero, zero, zero, zero), "q_dot": (zero, eye, zero, zero, zero),
        "q_d": (zero, zero, eye, zero, zero), "q_dot_d": (zero, zero, zero, eye, zero),
        "q_ddot_d": (zero, zero, zero, zero, eye),
        "q_dot_r": (-lam, zero, lam, eye, zero), "q_ddot_r": (zero, -lam, zero, lam, eye),
        "s": (-lam, -eye, lam, eye, zero),
    }
    if kind not in blocks:
        raise ValueError(f"unknown signal {kind!r}; expected one of {SIGNALS}")
    return np.hstack(blocks[kind])
