"""A discrete integral of the tracking error (or of the sliding variable): the ``smc_i`` baseline.

With one rule the normalised firing (28) is φ ≡ 1 and the fuzzy network of (27)-(30) is an
adaptive bias: its output is its weight ω, and the gradient step (38) is ω += η_ω φ e. This
system is that, written as what it is — so a comparison with it tells what the self-organized
structure adds beyond an integral term.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from sot2_drake.core.checks import per_joint, positive_scalar

INTEGRAL_SIGNALS = ("error", "sliding_surface")


class ErrorIntegral(LeafSystem):
    """u_k = ω_k, ω_{k+1} = clip(ω_k + η ⊙ σ_k, ±limit), sampled at the control period
    (``limit`` one value or one per joint).

    σ is the tracking error e = q_d − q (``signal="error"``, the teaching signal of (38)) or the
    sliding variable s = Λe + ė (``signal="sliding_surface"``). ω starts at 0. The output held on
    [t_k, t_{k+1}) is the integral *before* the sample of t_k is added, exactly as the fuzzy
    compensator outputs its post-structure, pre-gradient y: with the arm starting on the
    reference (e(0) = 0) it equals a one-rule network (``max_rules: 1``) step for step.

    .. pydrake_system::

        name: ErrorIntegral
        input_ports:
        - estimated_state
        - desired_state
        output_ports:
        - compensation
    """

    def __init__(
        self,
        num_joints: int,
        gain: Sequence[float] | float,
        period: float,
        limit: Sequence[float] | float = math.inf,
        signal: str = "error",
        surface_gain: Sequence[float] | float = 0.0,
    ) -> None:
        super().__init__()
        n = int(num_joints)
        self._n = n
        self.gain = per_joint("gain (η)", gain, n, bound="nonnegative")
        if signal not in INTEGRAL_SIGNALS:
            raise ValueError(f"signal must be one of {INTEGRAL_SIGNALS}, got {signal!r}")
        self.signal = signal
        self.surface_gain = per_joint("surface_gain (Λ)", surface_gain, n, bound="nonnegative")
        if signal == "sliding_surface" and not np.all(self.surface_gain > 0.0):
            raise ValueError("signal 'sliding_surface' needs surface_gain (Λ) > 0")
        self.limit = np.broadcast_to(np.asarray(limit, dtype=float), (n,)).copy()
        if not np.all(self.limit > 0.0):  # also rejects NaN
            raise ValueError(f"limit must be > 0 (inf for none), got {limit}")
        self.period = positive_scalar("control_period", period)
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_state = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._integral_index = self.DeclareDiscreteState(n)
        self._output_index = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareStateOutputPort("compensation", self._output_index)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = self._n
        x = self._estimated_state.Eval(context)
        x_d = self._desired_state.Eval(context)
        if not math.isfinite(x.sum()):
            raise RuntimeError(f"ErrorIntegral: non-finite estimated_state at t = "
                               f"{context.get_time()}")
        e = x_d[:n] - x[:n]
        sample = e if self.signal == "error" else self.surface_gain * e + (x_d[n:] - x[n:])
        integral = context.get_discrete_state(self._integral_index).get_value()
        updated = integral + self.gain * sample
        np.clip(updated, -self.limit, self.limit, out=updated)
        discrete_state.set_value(self._output_index, integral)
        discrete_state.set_value(self._integral_index, updated)
