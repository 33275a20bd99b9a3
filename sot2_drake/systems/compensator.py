"""The self-organizing fuzzy compensator (SPEC §3) as a discrete Drake LeafSystem.

A thin adapter over :mod:`sot2_drake.core.fuzzy`: each control period it forms the network input
from the arm's state and the reference and runs one cycle of :func:`sot2_drake.core.fuzzy.step`
(structure change (33)–(36), output (27)–(30), one gradient step (37)–(38)) on the rule bank
held in its discrete state, through :func:`sot2_drake.core.fuzzy_kernel.step_packed` (the compiled
kernel where it applies, the NumPy reference otherwise; bitwise the same result). With
``footprint`` Δσ = 0 it is the type-1 network (T1-SOFNNEC); with Δσ > 0 the interval type-2
network (T2-SOFNNEC).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from sot2_drake.core.checks import positive_scalar
from sot2_drake.core.fuzzy_kernel import warm_up
from sot2_drake.core.fuzzy_learning import step_packed
from sot2_drake.core.fuzzy_types import FuzzyParameters, RuleBank

Structure = Literal["whole_arm", "per_joint"]
STRUCTURES: tuple[str, ...] = ("whole_arm", "per_joint")
INPUT_KINDS: tuple[str, ...] = ("e", "e_dot", "q", "q_dot")
"""The four input kinds of the network, in the order of x = [e, ė, q, q̇] (SPEC §3)."""


def network_shape(num_joints: int, structure: str) -> tuple[int, int, int]:
    """(batch, inputs, outputs) of the networks for an arm of ``num_joints`` joints.

    ``whole_arm``: one network, x = [eᵀ, ėᵀ, qᵀ, q̇ᵀ]ᵀ ∈ R^{4n}, y ∈ R^n (the default reading).
    ``per_joint``: n networks, x_i = [e_i, ė_i, q_i, q̇_i], y_i ∈ R.
    """
    if structure == "whole_arm":
        return 1, 4 * num_joints, num_joints
    if structure == "per_joint":
        return num_joints, 4, 1
    raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")


class FuzzyCompensator(LeafSystem):
    """Self-organizing IT2 (or type-1) fuzzy neural network compensation u_c = y(t), SPEC §3.

    Discrete state (updated by a periodic event at the control period, held in between):

    - group 0, the rule bank, :meth:`RuleBank.pack` layout: centres, widths, weights, the
      active mask, q and the cycle count. Use :meth:`rule_bank` / :meth:`set_rule_bank` to read
      and write it as named matrices;
    - group 1, ``compensation`` y(t) ∈ R^n, added to the SMC torque;
    - group 2, ``num_rules`` K per network; group 3, ``index`` k_d of (33) per network (NaN in
      the cycle that creates a network's first rule: k_d is undefined at K = 0).

    Every output is a state output port: no direct feedthrough. The bank starts empty, so the
    first update creates the first rule from the first data (c = x, σ = θ_M, ω = e).

    .. pydrake_system::

        name: FuzzyCompensator
        input_ports:
        - estimated_state
        - desired_state
        output_ports:
        - compensation
        - num_rules
        - index
    """

    def __init__(
        self,
        num_joints: int,
        params: FuzzyParameters,
        period: float,
        structure: Structure = "whole_arm",
    ) -> None:
        super().__init__()
        n = int(num_joints)
        batch, inputs, outputs = network_shape(n, structure)
        if (params.batch, params.n_inputs, params.n_outputs) != (batch, inputs, outputs):
            raise ValueError(
                f"fuzzy parameters are shaped (batch {params.batch}, inputs {params.n_inputs}, "
                f"outputs {params.n_outputs}); a {structure} network of a {n}-joint arm needs "
                f"({batch}, {inputs}, {outputs})"
            )
        self.params = params
        self.structure = structure
        self.period = positive_scalar("control_period", period)
        self._n = n
        self._shape = (batch, params.max_rules, inputs, outputs)
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_state = self.DeclareVectorInputPort("desired_state", 2 * n)
        empty = params.new_bank().pack()
        self._bank_index = self.DeclareDiscreteState(empty)
        self._compensation_index = self.DeclareDiscreteState(n)
        self._rules_index = self.DeclareDiscreteState(batch)
        self._kd_index = self.DeclareDiscreteState(batch)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareStateOutputPort("compensation", self._compensation_index)
        self.DeclareStateOutputPort("num_rules", self._rules_index)
        self.DeclareStateOutputPort("index", self._kd_index)
        warm_up(params, bank=False)  # compile (or load) the kernel now, not in the first period

    @property
    def num_joints(self) -> int:
        return self._n

    def network_input(self, x: np.ndarray, x_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, e) of every network, shaped (B, d) and (B, m), from the state and reference."""
        n = self._n
        error = x_d - x  # [e, ė]
        if self.structure == "whole_arm":
            return np.concatenate([error, x])[None, :], error[None, :n]
        features = np.stack([error[:n], error[n:], x[:n], x[n:]], axis=1)
        return features, error[:n, None]

    def rule_bank(self, context: Context) -> RuleBank:
        """The rule bank held in ``context``, as named matrices (a copy)."""
        vector = context.get_discrete_state(self._bank_index).get_value()
        return RuleBank.unpack(np.array(vector), *self._shape)

    def set_rule_bank(self, context: Context, bank: RuleBank) -> None:
        """Writes ``bank`` into ``context``'s discrete state (e.g. to warm-start a run)."""
        context.SetDiscreteState(self._bank_index, bank.pack())

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self._estimated_state.Eval(context)
        if not math.isfinite(x.sum()):
            raise RuntimeError(
                f"FuzzyCompensator: non-finite estimated_state at t = {context.get_time()}"
            )
        features, error = self.network_input(x, self._desired_state.Eval(context))
        result = step_packed(
            context.get_discrete_state(self._bank_index).get_value(), features, error,
            self.params,
        )
        discrete_state.set_value(self._bank_index, result.vector)
        discrete_state.set_value(self._compensation_index, result.y.reshape(-1))
        discrete_state.set_value(self._rules_index, result.num_rules)
        discrete_state.set_value(self._kd_index, result.k_d)
