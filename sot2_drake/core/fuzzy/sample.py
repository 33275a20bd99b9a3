"""The composite fit's samples, formed from what a controller measures each period: the NumPy
reference of :mod:`sot2_drake.core.fuzzy.sample_kernel`.

``residual_regressors: realized`` regresses r̂ on the regressor kinds evaluated on the realized
motion, as if it were the reference (q_d = q, q̇_d = q̇_mid, q̈_d = Δq̇/h: then q̇_r = q̇,
q̈_r = q̈, e = ė = s = 0), not on the period's q̈_r, q̇_r (``reference``: an errors-in-variables
fit, biased by q̈ − q̈_r = −ṡ; why: ``docs/fuzzy.md``); the output still evaluates the fit at
the reference's regressors. **Filtered regression** (Slotine & Li 1989): with
``residual_filter`` τ > 0 every sampled quantity u (q, q̇_mid, Δq̇/h, τ_applied, the antecedent
inputs and, for ``reference``, ξ) passes the same second-order low-pass
L(z) = [α/(1 − (1 − α) z⁻¹)]², α = h/(τ + h), and the target is
r̂_f = L[τ_applied] − model(L[q], L[q̇], L[Δq̇/h]) (for a locally constant consequent the filter
commutes with the fit, L[F ξ] = F L[ξ]). τ = 0 is the unfiltered sample, exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sot2_drake.core.fuzzy import sample_kernel

__all__ = ["RESIDUAL_REGRESSORS", "ResidualSampler"]

RESIDUAL_REGRESSORS = ("reference", "realized")
"""What the fit regresses r̂ on: ``"reference"`` the regressors ξ the network saw at the period's
start (q̈_r, q̇_r, …); ``"realized"`` the same kinds evaluated on the motion that produced r̂
(:class:`ResidualSampler`)."""


class ResidualSampler:
    """Forms the composite fit's samples from what a controller measures each period.

    Each period it receives the state x = [q, q̇] at the period's end, the network's antecedent
    inputs and regressors at that time and the joint torque applied over the period, and returns
    the previous period's sample: the antecedent inputs x_s and regressors ξ_s then, and
    r̂ = τ_applied − model(q, q̇_mid, Δq̇/h) (q of the period's start, q̇_mid the mean of its two
    velocities), unfiltered or filtered as the module docstring says. Its memory is a flat
    vector (a Drake discrete state): ``[valid, q̇, q, inputs, ξ]`` of the previous period and,
    with a filter, the two filter stages of ``[q, q̇_mid, Δq̇/h, τ_applied, inputs, ξ]``
    (``valid``: 0 empty, 1 one period seen, 2 the filter started; the filter starts at its first
    input, without a start-up transient).

    Args:
        num_joints: n; width: the antecedent inputs' size (B·d); regressors: ξ's size (B·(P−1)).
        period: h (s). regressors_mode (:data:`RESIDUAL_REGRESSORS`), filter_time (τ, s; 0: no
            filter): as :class:`~sot2_drake.core.fuzzy.options.EvolvingParameters` checks them.
        realized_rows: the compiled path (numba installed): ξ as rows over
            z = [q, q̇, q_d, q̇_d, q̈_d], in ξ's flat order (the compensator's input matrix), from
            which the kernel forms the realized regressors itself; None: the NumPy path.
    """

    def __init__(self, num_joints: int, width: int, regressors: int, period: float,
                 regressors_mode: str = "reference", filter_time: float = 0.0,
                 realized_rows: np.ndarray | None = None) -> None:
        n = int(num_joints)
        self.n, self.width, self.regressors, self.period = n, int(width), int(regressors), period
        self.mode, self.filter_time = regressors_mode, float(filter_time)
        self.alpha = period / (self.filter_time + period)
        self._cuts = np.cumsum([1, n, n, self.width, self.regressors]).tolist()
        # filtered vector u = [q, q̇_mid, q̈, τ, inputs, ξ]
        self._u = 4 * n + self.width + self.regressors
        self.size = self._cuts[-1] + (2 * self._u if self.filter_time > 0.0 else 0)
        self.compiled = realized_rows is not None and sample_kernel.AVAILABLE
        if self.compiled:
            sample_kernel.warm_up()
            rows = np.ascontiguousarray(realized_rows, dtype=float).reshape(-1, 5 * n)
            if self.mode == "realized" and rows.shape[0] != self.regressors:
                raise ValueError(f"realized_rows has {rows.shape[0]} rows; ξ has "
                                 f"{self.regressors}")
            self._rows = rows if self.mode == "realized" else np.zeros((0, 5 * n))
            self._stack = np.empty(self._u)
            self._no_torque = np.zeros(n)

    @property
    def realized_rows(self) -> np.ndarray:
        """The compiled path's ξ rows over z (``(0, 5n)``: none, or the NumPy path)."""
        return self._rows if self.compiled else np.zeros((0, 5 * self.n))

    def initial(self) -> np.ndarray:
        """The empty memory."""
        return np.zeros(self.size)

    def step(self, memory: np.ndarray, x: np.ndarray, inputs: np.ndarray, xi: np.ndarray,
             applied: np.ndarray | None, inverse_dynamics: Any,
             realized: Any = None) -> tuple[np.ndarray, tuple | None]:
        """(new memory, sample): the sample is ``(x_s (width,), ξ_s (regressors,), r̂ (n,))``
        or None (no previous period, or no applied torque). ``inverse_dynamics(q, q̇, q̈)`` is
        the controller's model; ``realized(q, q̇, q̈)`` the regressors of that motion (for
        ``realized``). ``memory`` is not modified."""
        if self.compiled:
            return self._compiled_step(memory, x, inputs, xi, applied, inverse_dynamics)
        n, (one, velocity, position, antecedents, end) = self.n, self._cuts
        x = np.asarray(x, dtype=float)
        new = np.empty(self.size)
        new[0] = 1.0
        new[one:velocity], new[velocity:position] = x[n:], x[:n]
        new[position:antecedents] = np.reshape(inputs, -1)
        new[antecedents:end] = np.reshape(xi, -1)
        if memory[0] == 0.0 or applied is None:
            new[end:] = memory[end:]
            if memory[0] == 2.0:
                new[0] = 2.0
            return new, None
        v_before, q_before = memory[one:velocity], memory[velocity:position]
        v = x[n:]
        v_mid, a = 0.5 * (v + v_before), (v - v_before) / self.period
        inputs_s, xi_s = memory[position:antecedents], memory[antecedents:end]
        if self.filter_time == 0.0:
            if self.mode == "realized":
                xi_s = np.reshape(realized(q_before, v_mid, a), -1)
            return new, (inputs_s, xi_s, applied - inverse_dynamics(q_before, v_mid, a))
        u = np.concatenate((q_before, v_mid, a, applied, inputs_s, xi_s))
        k = self._u
        if memory[0] == 2.0:
            first = memory[end:end + k] + self.alpha * (u - memory[end:end + k])
            second = memory[end + k:] + self.alpha * (first - memory[end + k:])
        else:  # the filter starts at its first input
            first, second = u, u
        new[0] = 2.0
        new[end:end + k], new[end + k:] = first, second
        q_f, v_f, a_f = second[:n], second[n:2 * n], second[2 * n:3 * n]
        target = second[3 * n:4 * n] - inverse_dynamics(q_f, v_f, a_f)
        inputs_f = second[4 * n:4 * n + self.width]
        xi_f = (np.reshape(realized(q_f, v_f, a_f), -1) if self.mode == "realized"
                else second[4 * n + self.width:])
        return new, (inputs_f, xi_f, target)

    def _compiled_step(self, memory: np.ndarray, x: np.ndarray, inputs: np.ndarray,
                       xi: np.ndarray, applied: np.ndarray | None, inverse_dynamics: Any
                       ) -> tuple[np.ndarray, tuple | None]:
        """:meth:`step` in one compiled call (``sample_kernel.sample_step``)."""
        n, width, stack = self.n, self.width, self._stack
        new = np.empty(self.size)
        if not sample_kernel.sample_step(
                memory, x, inputs, xi, self._no_torque if applied is None else applied,
                applied is not None, n, self.period, self.alpha, self.filter_time > 0.0,
                self._rows, new, stack):
            return new, None
        target = stack[3 * n:4 * n] - inverse_dynamics(stack[:n], stack[n:2 * n],
                                                       stack[2 * n:3 * n])
        return new, (stack[4 * n:4 * n + width].copy(), stack[4 * n + width:].copy(), target)
