"""What the networks see, from the arm's state and the reference: the NumPy reference of
:mod:`sot2_drake.core.fuzzy.inputs_kernel`.

Every input kind is linear in z = [q, q̇, q_d, q̇_d, q̈_d] (:mod:`sot2_drake.core.tracking_signals`),
so one matrix gives the antecedent inputs, the teaching signal and the TSK regressors of every
network at once (:class:`InputMap`); :func:`form_inputs` computes that product, cuts it per
network and checks the state and the torque reaching the arm, as the compiled twin does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sot2_drake.core.checks import per_joint
from sot2_drake.core.fuzzy.network import check_choices
from sot2_drake.core.tracking_signals import signal_matrix

__all__ = ["CUT_OFF", "INPUT_KINDS", "LEARNING_SIGNALS", "NEEDS_ACCELERATION",
           "NEEDS_SURFACE_GAIN", "NON_FINITE", "PAPER_INPUTS", "RUNNING", "SATURATED",
           "STRUCTURES", "InputMap", "check_kinds", "form_inputs", "network_shape"]

STRUCTURES: tuple[str, ...] = ("whole_arm", "per_joint")
PAPER_INPUTS: tuple[str, ...] = ("e", "e_dot", "q", "q_dot")
"""The paper's four input kinds, in the order of x = [e, ė, q, q̇] (Section 3.2)."""
INPUT_KINDS: dict[str, str] = {
    "e": "tracking error q_d − q (rad)",
    "e_dot": "ė = q̇_d − q̇ (rad/s)",
    "q": "joint position (rad)",
    "q_dot": "joint velocity (rad/s)",
    "q_d": "desired position (rad)",
    "q_dot_d": "desired velocity (rad/s)",
    "q_ddot_d": "desired acceleration (rad/s²)",
    "q_dot_r": "reference velocity q̇_r = q̇_d + Λe (rad/s)",
    "q_ddot_r": "reference acceleration q̈_r = q̈_d + Λė (rad/s²)",
    "s": "sliding variable s = Λe + ė (rad/s)",
}
"""What the network may see, per joint: the antecedent inputs and the TSK regressors."""
NEEDS_ACCELERATION = ("q_ddot_d", "q_ddot_r")
NEEDS_SURFACE_GAIN = ("q_dot_r", "q_ddot_r", "s")
LEARNING_SIGNALS = ("error", "sliding_surface")

RUNNING, SATURATED, CUT_OFF, NON_FINITE = 0, 1, 2, -1
"""The status :func:`form_inputs` returns: the torque is neither saturated nor cut off (or not
checked); saturated on a joint; exactly zero on every joint; the state is not finite."""


def network_shape(num_joints: int, structure: str, num_kinds: int = 4) -> tuple[int, int, int]:
    """(batch, inputs, outputs) of the networks for an arm of ``num_joints`` joints.

    ``whole_arm``: one network whose input stacks every kind for every joint (k·n inputs, the
    paper's x = [eᵀ, ėᵀ, qᵀ, q̇ᵀ]ᵀ ∈ R^{4n} with the four paper kinds), y ∈ R^n.
    ``per_joint``: n networks, input i the kinds of joint i (k inputs), y_i ∈ R.
    """
    if structure == "whole_arm":
        return 1, num_kinds * num_joints, num_joints
    if structure == "per_joint":
        return num_joints, num_kinds, 1
    raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")


def check_kinds(name: str, kinds: Sequence[str]) -> tuple[str, ...]:
    """``kinds`` as a tuple, or ValueError naming ``name`` for an unknown or repeated kind."""
    unknown = [kind for kind in kinds if kind not in INPUT_KINDS]
    if unknown:
        raise ValueError(f"{name}: unknown input kind(s) {unknown}; expected some of "
                         + ", ".join(INPUT_KINDS))
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"{name}: an input kind is listed twice: {list(kinds)}")
    return tuple(kinds)


class InputMap:
    """The one matrix over z = [x, x_d, q̈_d] whose rows are every network's antecedent inputs,
    its teaching signal (e, or s with ``learning_signal="sliding_surface"``, each joint's row
    times ``signal_gain``: the learning rate per joint, see docs/fuzzy.md) and its TSK
    regressors ξ: whole arm kind-major (the k antecedent kinds, the signal, the regressor
    kinds; n rows each); per joint joint-major (n blocks of the kinds)."""

    def __init__(self, num_joints: int, structure: str, inputs: Sequence[str],
                 regressors: Sequence[str] = (), learning_signal: str = "error",
                 surface_gain: Sequence[float] | float | None = None,
                 signal_gain: Sequence[float] | float = 1.0) -> None:
        n = int(num_joints)
        network_shape(n, structure)
        self.num_joints, self.structure = n, structure
        self.inputs = check_kinds("inputs", inputs)
        self.regressors = check_kinds("consequent_inputs", regressors)
        self.learning_signal = learning_signal
        check_choices(self, ("learning_signal", LEARNING_SIGNALS))
        signal = "s" if learning_signal == "sliding_surface" else "e"
        kinds = {*self.inputs, *self.regressors, signal}
        self.needs_acceleration = bool(kinds & set(NEEDS_ACCELERATION))
        self.surface_gain = np.zeros(n)
        if kinds & set(NEEDS_SURFACE_GAIN):
            if surface_gain is None:
                raise ValueError("inputs q_dot_r, q_ddot_r, s and the sliding_surface signal "
                                 "need the SMC's surface_gain (Λ)")
            self.surface_gain = per_joint("surface_gain (Λ)", surface_gain, n, bound="positive")
        self.signal_gain = per_joint("signal_gain", signal_gain, n, bound="positive")
        self.whole_arm = structure == "whole_arm"
        self.k_in = len(self.inputs)
        self.matrix = self._arrange((*self.inputs, signal, *self.regressors),
                                    signal_at=self.k_in)
        self.regressor_matrix = self._arrange(self.regressors)
        """ξ's rows alone, in ξ's flat order (the realized motion's regressors)."""

    def _arrange(self, kinds: Sequence[str], signal_at: int | None = None) -> np.ndarray:
        n = self.num_joints
        if not kinds:
            return np.zeros((0, 5 * n))
        rows = np.stack([signal_matrix(k, self.surface_gain) for k in kinds])  # (K, n, 5n)
        if signal_at is not None:  # the teaching signal's rows, times its gain per joint
            rows[signal_at] *= self.signal_gain[:, None]
        order = rows if self.whole_arm else rows.transpose(1, 0, 2)
        return np.ascontiguousarray(order.reshape(-1, 5 * n))

    def evaluate(self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(features, signal, ξ) of every network, shaped (B, d), (B, m), (B, P − 1), from one
        matrix product on z (q̈_d = 0 when not given): :func:`form_inputs` without its checks
        (empty arrays for a state that is not finite)."""
        zeros = np.zeros(self.num_joints)
        return form_inputs(np.asarray(x, dtype=float), x_d,
                           zeros if a_d is None else np.asarray(a_d, dtype=float),
                           self.matrix, self.k_in, self.whole_arm, zeros, zeros, False)[:3]

    def realized(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """ξ of the motion (q, q̇, q̈) as if it were the reference (e = ė = s = 0)."""
        state = np.concatenate((q, v))
        return self.evaluate(state, state, a)[2]


def form_inputs(x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray, matrix: np.ndarray, k_in: int,
                whole_arm: bool, applied: np.ndarray, limits: np.ndarray, check_applied: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(features, signal, ξ, status): what
    :func:`sot2_drake.core.fuzzy.inputs_kernel.form_inputs` computes, in NumPy (the matrix
    product by BLAS, so rows with more than two non-zero entries can differ in the last bit)."""
    if not math.isfinite(float(np.sum(x))):
        empty = np.zeros((0, 0))
        return empty, empty, empty, NON_FINITE
    n = a_d.size
    values = matrix @ np.concatenate((x, x_d, a_d))
    status = RUNNING
    if check_applied:
        if np.any(np.abs(applied) >= limits):
            status = SATURATED
        elif not np.any(applied):
            status = CUT_OFF
    if whole_arm:
        a, b = k_in * n, (k_in + 1) * n
        return values[None, :a], values[None, a:b], values[None, b:], status
    table = values.reshape(n, -1)
    return table[:, :k_in], table[:, k_in:k_in + 1], table[:, k_in + 1:], status
