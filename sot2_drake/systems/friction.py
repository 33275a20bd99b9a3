"""Joint friction as Drake systems feeding the plant's ``applied_generalized_force``: the
Coulomb term of (18)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from sot2_drake.systems.arm import ArmError


class CoulombFriction(LeafSystem):
    """Joint Coulomb friction −λ_i sgn(q̇_i) of (18), optionally smoothed to −λ_i tanh(q̇_i/ε).

    Its output goes to the plant's ``applied_generalized_force`` port (joint velocity order).
    With ε = 0 the sign is exact (sgn(0) = 0); a continuous integrator then chatters around a
    stopped joint, which ε > 0 (e.g. 1e-3 rad/s) avoids at the cost of a slight creep.

    .. pydrake_system::

        name: CoulombFriction
        input_ports:
        - state
        output_ports:
        - generalized_force
    """

    def __init__(self, coefficients: Sequence[float], smoothing: float = 0.0) -> None:
        super().__init__()
        self._coefficients = np.asarray(coefficients, dtype=float).copy()
        if self._coefficients.ndim != 1 or not np.all(np.isfinite(self._coefficients)):
            raise ArmError("coulomb_friction must be a finite vector, one entry per joint")
        if np.any(self._coefficients < 0.0):
            raise ArmError(f"coulomb_friction must be >= 0, got {self._coefficients.tolist()}")
        if not (math.isfinite(smoothing) and smoothing >= 0.0):
            raise ArmError(f"friction smoothing must be finite and >= 0, got {smoothing}")
        self._smoothing = float(smoothing)
        n = self._coefficients.size
        self._n = n
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self.DeclareVectorOutputPort("generalized_force", n, self._calc_force)

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        v = self._state.Eval(context)[self._n :]
        if self._smoothing > 0.0:
            output.SetFromVector(-self._coefficients * np.tanh(v / self._smoothing))
        else:
            output.SetFromVector(-self._coefficients * np.sign(v))
