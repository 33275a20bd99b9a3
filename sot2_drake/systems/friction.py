"""Joint friction as Drake systems feeding the plant's ``applied_generalized_force``: the
Coulomb term of (18), compiled (:class:`CoulombFriction`), and its Python reference."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.symbolic import MakeVectorVariable, tanh
from pydrake.systems.framework import BasicVector, Context, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Gain, MatrixGain, Saturation, SymbolicVectorSystem

from sot2_drake.systems.arm import ArmError


def _checked(coefficients: Sequence[float], smoothing: float) -> tuple[np.ndarray, float]:
    """λ as a finite, non-negative vector and ε as a finite float ≥ 0; else ``ArmError``."""
    lam = np.asarray(coefficients, dtype=float).copy()
    if lam.ndim != 1 or not np.all(np.isfinite(lam)):
        raise ArmError("coulomb_friction must be a finite vector, one entry per joint")
    if np.any(lam < 0.0):
        raise ArmError(f"coulomb_friction must be >= 0, got {lam.tolist()}")
    if not (math.isfinite(smoothing) and smoothing >= 0.0):
        raise ArmError(f"friction smoothing must be finite and >= 0, got {smoothing}")
    return lam, float(smoothing)


_SIGN_GAINS = (2.0**1000, 2.0**100)
"""Two gains whose product takes every non-zero finite q̇, down to the smallest subnormal
(2^-1074), beyond ±2^26 (and large ones to ±inf): clamped to [−1, 1] they are exactly sgn(q̇),
clamped to [−λ, λ] exactly λ sgn(q̇) for λ ≤ 2^26."""
_LARGEST_EXACT_LAMBDA = 2.0**26


class CoulombFriction(Diagram):
    """Joint Coulomb friction −λ_i sgn(q̇_i) of (18), optionally smoothed to −λ_i tanh(q̇_i/ε).

    Its output goes to the plant's ``applied_generalized_force`` port (joint velocity order).
    With ε = 0 the sign is exact (sgn(0) = 0); a continuous integrator then chatters around a
    stopped joint, which ε > 0 (e.g. 1e-3 rad/s) avoids at the cost of a slight creep.

    Compiled, so the plant's derivatives (evaluated at every integrator stage) call no Python:

    - ε = 0: Drake primitives, ``MatrixGain`` [0 | −2^1000·I] (the velocities, scaled and
      negated), ``Gain`` 2^100 and ``Saturation`` to [−λ, λ]: every non-zero finite q̇ is
      scaled beyond ±2^26 (the smallest subnormal 2^-1074 to 2^26), so for any λ_i ≤ 2^26 N·m
      the clamp is exactly −λ_i sgn(q̇_i); equal, bit for bit, to
      :class:`CoulombFrictionReference` (three systems in the plant's derivative path).
    - ε > 0: a ``SymbolicVectorSystem`` evaluating −λ_i tanh(q̇_i/ε) in C++ (to an ulp of
      NumPy's tanh). Drake's SymbolicVectorSystem cannot be stateless inside a diagram with
      continuous state, so it carries one constant state z (ż = 0, z = 0) that nothing reads.

    .. pydrake_system::

        name: CoulombFriction
        input_ports:
        - state
        output_ports:
        - generalized_force
    """

    def __init__(self, coefficients: Sequence[float], smoothing: float = 0.0) -> None:
        super().__init__()
        lam, eps = _checked(coefficients, smoothing)
        n = lam.size
        builder = DiagramBuilder()
        if eps > 0.0:
            x, z = MakeVectorVariable(2 * n, "x"), MakeVectorVariable(1, "z")
            force = [-lam[i] * tanh(x[n + i] / eps) for i in range(n)]
            law = builder.AddNamedSystem("coulomb_law", SymbolicVectorSystem(
                state=z, input=x, dynamics=[0.0 * z[0]], output=force))
            first = last = law
        else:
            if np.any(lam > _LARGEST_EXACT_LAMBDA):
                raise ArmError(f"coulomb_friction above {_LARGEST_EXACT_LAMBDA:g} N·m is not "
                               f"supported, got {lam.tolist()}")
            select = np.hstack([np.zeros((n, n)), -_SIGN_GAINS[0] * np.eye(n)])
            first = builder.AddNamedSystem("velocity_scaled", MatrixGain(select))
            gain = builder.AddNamedSystem("velocity_scaled_more", Gain(_SIGN_GAINS[1], n))
            last = builder.AddNamedSystem("clamp_to_lambda", Saturation(-lam, lam))
            builder.Connect(first.get_output_port(), gain.get_input_port())
            builder.Connect(gain.get_output_port(), last.get_input_port())
        builder.ExportInput(first.get_input_port(), "state")
        builder.ExportOutput(last.get_output_port(), "generalized_force")
        builder.BuildInto(self)


class CoulombFrictionReference(LeafSystem):
    """:class:`CoulombFriction` as a Python ``LeafSystem`` (NumPy ``sign`` / ``tanh``): the
    reference the compiled system is tested against; not used in the scenarios' diagrams.

    .. pydrake_system::

        name: CoulombFrictionReference
        input_ports:
        - state
        output_ports:
        - generalized_force
    """

    def __init__(self, coefficients: Sequence[float], smoothing: float = 0.0) -> None:
        super().__init__()
        self._coefficients, self._smoothing = _checked(coefficients, smoothing)
        n = self._n = self._coefficients.size
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self.DeclareVectorOutputPort("generalized_force", n, self._calc_force)

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        v = self._state.Eval(context)[self._n :]
        if self._smoothing > 0.0:
            output.SetFromVector(-self._coefficients * np.tanh(v / self._smoothing))
        else:
            output.SetFromVector(-self._coefficients * np.sign(v))
