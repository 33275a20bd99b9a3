"""The self-organizing fuzzy compensator (eqs. (27)-(38)) as a discrete Drake LeafSystem.

A thin adapter over the core: each control period it forms the network's inputs from the arm's
state and the reference, runs one cycle of the self-evolving network
(:class:`~sot2_drake.core.fuzzy.options.EvolvingParameters`,
:func:`sot2_drake.core.fuzzy.cycle.evolving_step_packed`) on the learning memory held in its
discrete state and holds the output u_c until the next period. The network sees any input kinds
of :data:`INPUT_KINDS` in its antecedents and optional TSK regressors in its consequents, learns
from e or s = Λe + ė, grows and prunes on the index (33)–(36) or by novelty and activity, and
freezes while the torque reaching the arm is saturated or cut off; the paper's pipeline is one
configuration of it (x = [e, ė, q, q̇], the index, learning from e, constant consequents).

With ``footprint`` Δσ = 0 it is the type-1 network (T1-SOFNNEC); with Δσ > 0 the interval
type-2 network (T2-SOFNNEC).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from sot2_drake.core import inverse_dynamics_kernel
from sot2_drake.core.checks import per_joint, positive_scalar
from sot2_drake.core.fuzzy import cycle, inputs_kernel, period_kernel
from sot2_drake.core.fuzzy.composite import CompositeSample
from sot2_drake.core.fuzzy.cycle import evolving_step_packed
from sot2_drake.core.fuzzy.network import RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.fuzzy.sample import ResidualSampler
from sot2_drake.core.tracking_signals import signal_matrix
from sot2_drake.systems.smc import ArmModel

Structure = Literal["whole_arm", "per_joint"]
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
    unknown = [kind for kind in kinds if kind not in INPUT_KINDS]
    if unknown:
        raise ValueError(f"{name}: unknown input kind(s) {unknown}; expected some of "
                         + ", ".join(INPUT_KINDS))
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"{name}: an input kind is listed twice: {list(kinds)}")
    return tuple(kinds)


class FuzzyCompensator(LeafSystem):
    """Self-organizing IT2 (or type-1) fuzzy neural network compensation u_c = y(t), eqs. (27)-(38).

    Discrete state (updated by a periodic event at the control period, held in between):

    - group 0, the learning memory: the rule bank (:meth:`RuleBank.pack` layout: centres,
      widths, weights, the active mask, q and the cycle count) and the rest of the compiled
      cycle's output (each rule's activation average, and
      copies of y, k_d and K) and, with the residual fit, the covariances, the fits and the
      residual sampler's memory (:attr:`learning_parts`). Use :meth:`rule_bank` /
      :meth:`set_rule_bank` for the bank as named matrices, :meth:`learning_part` /
      :meth:`set_learning_part` for any part (one group: each group costs its own read and
      write in every update);
    - group 1, ``compensation`` y(t) ∈ R^n, added to the SMC torque;
    - group 2, ``num_rules`` K per network; group 3, ``index`` k_d of (33) per network (NaN in
      the cycle that creates a network's first rule: k_d is undefined at K = 0).

    The period runs in one compiled call where it can
    (:mod:`sot2_drake.core.fuzzy.period_kernel`: the inputs, the residual's sample and the model's
    inverse dynamics, the cycle), else step by step (``kernel: numpy``, numba missing, a model
    plant the compiled inverse dynamics cannot read); the results are the same.

    Every output is a state output port: no direct feedthrough. The bank starts empty, so the
    first update creates the first rule from the first data. ``desired_acceleration`` exists
    only when an input kind needs it (q̈_d, q̈_r), ``applied_torque`` (the joint torque that
    reaches the arm, read to freeze adaptation) only with ``effort_limits``.

    .. pydrake_system::

        name: FuzzyCompensator
        input_ports:
        - estimated_state
        - desired_state
        - desired_acceleration (optional)
        - applied_torque (optional)
        output_ports:
        - compensation
        - num_rules
        - index
    """

    def __init__(
        self,
        num_joints: int,
        params: EvolvingParameters,
        period: float,
        structure: Structure = "whole_arm",
        *,
        inputs: Sequence[str] = PAPER_INPUTS,
        regressors: Sequence[str] = (),
        learning_signal: str = "error",
        surface_gain: Sequence[float] | float | None = None,
        effort_limits: Sequence[float] | None = None,
        residual_model: ArmModel | None = None,
    ) -> None:
        super().__init__()
        n = int(num_joints)
        self._n = n
        self.inputs = check_kinds("inputs", inputs)
        self.regressors = check_kinds("consequent_inputs", regressors)
        if not isinstance(params, EvolvingParameters):
            raise ValueError(f"params must be EvolvingParameters, got {type(params).__name__}")
        base = params.base
        batch, width, outputs = network_shape(n, structure, len(self.inputs))
        if (base.batch, base.n_inputs, base.n_outputs) != (batch, width, outputs):
            raise ValueError(
                f"fuzzy parameters are shaped (batch {base.batch}, inputs {base.n_inputs}, "
                f"outputs {base.n_outputs}); a {structure} network of a {n}-joint arm with "
                f"inputs {list(self.inputs)} needs ({batch}, {width}, {outputs})"
            )
        per_regressor = n if structure == "whole_arm" else 1
        expected = 1 + len(self.regressors) * per_regressor
        if params.n_regressors != expected:
            raise ValueError(f"n_regressors is {params.n_regressors}; consequent_inputs "
                             f"{list(self.regressors)} need {expected} (with the constant)")
        if learning_signal not in LEARNING_SIGNALS:
            raise ValueError(
                f"learning_signal must be one of {LEARNING_SIGNALS}, got {learning_signal!r}")
        self.learning_signal = learning_signal
        kinds = set(self.inputs) | set(self.regressors)
        if learning_signal == "sliding_surface":
            kinds.add("s")
        self._surface_gain = np.zeros(n)
        if kinds & set(NEEDS_SURFACE_GAIN):
            if surface_gain is None:
                raise ValueError("inputs q_dot_r, q_ddot_r, s and the sliding_surface signal "
                                 "need the SMC's surface_gain (Λ)")
            self._surface_gain = per_joint("surface_gain (Λ)", surface_gain, n, bound="positive")
        self.params = params
        self.structure = structure
        self.period = positive_scalar("control_period", period)
        # Every input kind is linear in z = [x, x_d, q̈_d]: one matrix gives the antecedent
        # inputs, the teaching signal and the regressors of every network at once.
        signal_kind = "s" if learning_signal == "sliding_surface" else "e"
        rows = [self._kind_matrix(k) for k in (*self.inputs, signal_kind, *self.regressors)]
        self._map = self._arrange(rows, len(self.inputs))
        self._shape = (batch, base.max_rules, width, params.weight_width)
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_state = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._desired_acceleration = None
        if kinds & set(NEEDS_ACCELERATION):
            self._desired_acceleration = self.DeclareVectorInputPort("desired_acceleration", n)
        self._effort = None
        self._applied = None
        self._zeros = np.zeros(n)
        self._residual_model = None
        if params.residual_learning != "none":
            if residual_model is None or residual_model.num_joints != n:
                raise ValueError(f"residual_learning={params.residual_learning!r} needs the "
                                 f"controller's {n}-joint model (residual_model)")
            self._residual_model = residual_model
        if effort_limits is not None:
            self._effort = per_joint("effort_limits", effort_limits, n, bound="positive")
            self._effort_list = self._effort.tolist()
        if effort_limits is not None or self._residual_model is not None:
            self._applied = self.DeclareVectorInputPort("applied_torque", n)
        if self._residual_model is not None:
            self._sampler = ResidualSampler(n, batch * width, batch * (params.n_regressors - 1),
                                            self.period, params.residual_regressors,
                                            params.residual_filter,
                                            realized_rows=self._regressor_rows(base))
        # group 0: the learning memory, laid out as the compiled cycle's output
        # (core/period_kernel.py) and the sampler's
        parts = {"bank": params.new_bank().pack(), "activity": np.zeros(batch * base.max_rules),
                 "output": np.zeros(n), "index": np.zeros(batch), "num_rules": np.zeros(batch)}
        if self._residual_model is not None:
            parts["covariance"] = params.new_covariance().reshape(-1)
            parts["fit"] = params.new_fit().reshape(-1)
            parts["sample"] = self._sampler.initial()
        cuts = np.cumsum([0] + [v.size for v in parts.values()]).tolist()
        self._parts = {name: slice(a, b) for name, a, b in zip(parts, cuts, cuts[1:], strict=False)}
        self._initial_learning = np.concatenate(list(parts.values()))
        # where the fused period leaves y, K and k_d
        self._result_parts = tuple(self._parts[k] for k in ("output", "num_rules", "index"))
        self._bank_index = self.DeclareDiscreteState(self._initial_learning)
        self._compensation_index = self.DeclareDiscreteState(n)
        self._rules_index = self.DeclareDiscreteState(batch)
        self._kd_index = self.DeclareDiscreteState(batch)
        self._whole_arm = structure == "whole_arm"
        self._single = batch == 1
        self._limits = self._effort if self._effort is not None else np.full(n, math.inf)
        # the inputs and the update's checks in one compiled call (NumPy with kernel: numpy)
        self._compiled_inputs = inputs_kernel.AVAILABLE and base.kernel != "numpy"
        if self._compiled_inputs:
            inputs_kernel.warm_up()
            self._form_inputs = inputs_kernel.form_inputs
            self._input_matrix, self._k_in = self._map["matrix"], self._map["k_in"]
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareStateOutputPort("compensation", self._compensation_index)
        self.DeclareStateOutputPort("num_rules", self._rules_index)
        self.DeclareStateOutputPort("index", self._kd_index)
        # compile (or load) the kernel now, not in the first period
        cycle.warm_up(params)
        self._period_arguments = None
        self._fuse_period(params)

    def _fuse_period(self, params: EvolvingParameters) -> None:
        """Sets the constant arguments of
        :func:`~sot2_drake.core.fuzzy.period_kernel.evolving_period` (the whole period in one
        compiled call) and compiles it now; leaves them None where a step stays on NumPy or
        Drake (``kernel: numpy``, numba missing, a model plant the compiled inverse dynamics
        cannot read): then :meth:`_update` calls each step itself."""
        layout = cycle.compiled_layout(params) if (
            self._compiled_inputs and period_kernel.AVAILABLE) else None
        residual = self._residual_model is not None
        if layout is None or (residual and (not self._sampler.compiled
                                            or self._residual_model.tree is None)):
            return
        period_kernel.warm_up()
        options, vectors, cuts = layout
        size = self._parts["fit" if residual else "num_rules"].stop
        ours = [self._parts[k].stop for k in ("bank", "activity", "output", "index", "num_rules")]
        if ours != cuts[:5].tolist() or (residual and self._parts["covariance"].stop != cuts[5]):
            raise AssertionError("the learning memory's layout is not the compiled cycle's")
        base = params.base
        shape = np.array([base.batch, base.n_inputs, base.n_outputs, params.n_regressors])
        if residual:
            sampler = self._sampler
            filtering = (sampler.alpha, sampler.filter_time > 0.0, sampler.realized_rows)
            tree = self._residual_model.tree
        else:  # unused, of the types the compiled call takes
            filtering = (1.0, False, np.zeros((0, 5 * self._n)))
            tree = inverse_dynamics_kernel.tiny_tree()
        self._period_arguments = (self._input_matrix, self._k_in, self._whole_arm, self._limits,
                                  options, vectors, cuts, size, shape, residual, self.period,
                                  *filtering, *tree.packed())
        n, memory = self._n, self._initial_learning.copy()  # compile now, on a scratch copy
        self._run_period(np.zeros(2 * n), np.zeros(2 * n), np.zeros(n), None, memory,
                         memory.copy())

    @property
    def num_joints(self) -> int:
        return self._n

    @property
    def learning_parts(self) -> tuple[str, ...]:
        """The parts of the learning memory (discrete-state group 0), in order: ``bank``, and
        ``activity`` (each rule's activation average), ``output``,
        ``index``, ``num_rules`` (copies of groups 1, 3, 2) and, with the residual fit,
        ``covariance``, ``fit`` and ``sample`` (the residual sampler's)."""
        return tuple(self._parts)

    def learning_part(self, context: Context, part: str) -> np.ndarray:
        """One part of the learning memory held in ``context`` (a copy), flat."""
        return np.array(context.get_discrete_state(self._bank_index).get_value()[
            self.learning_slice(part)])

    def set_learning_part(self, context: Context, part: str, values: np.ndarray) -> None:
        """Writes one part of the learning memory into ``context``."""
        where = self.learning_slice(part)
        memory = np.array(context.get_discrete_state(self._bank_index).get_value())
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != where.stop - where.start:
            raise ValueError(f"learning part {part!r} has {where.stop - where.start} entries, "
                             f"got {values.size}")
        memory[where] = values
        context.SetDiscreteState(self._bank_index, memory)

    def learning_slice(self, part: str) -> slice:
        """Where ``part`` sits in the learning memory (discrete-state group 0)."""
        if part not in self._parts:
            raise ValueError(f"unknown learning part {part!r}; this compensator has "
                             f"{list(self._parts)}")
        return self._parts[part]

    def _composite_sample(
        self, memory: np.ndarray, new_memory: np.ndarray, x: np.ndarray, features: np.ndarray,
        xi: np.ndarray, applied: np.ndarray | None,
    ) -> CompositeSample:
        """The residual measured over the last period, r̂ = τ_applied − model(q, q̇, q̈) with
        q̈ = Δq̇/h, and what the network saw then (or the realized motion's regressors, and
        filtered: :class:`~sot2_drake.core.fuzzy.sample.ResidualSampler`); writes this
        period's state and network inputs for the next one into ``new_memory`` (the learning
        memory's next value). ``memory``: the current learning memory; ``applied``: the
        applied torque this period (None when not connected)."""
        parts = self._parts
        sample_memory, sample = self._sampler.step(
            memory[parts["sample"]], x, features, xi, applied,
            self._residual_model.inverse_dynamics, self._realized_regressors)
        new_memory[parts["sample"]] = sample_memory
        covariance, fit = memory[parts["covariance"]], memory[parts["fit"]]
        if sample is None:
            return CompositeSample(covariance, fit)
        return CompositeSample(covariance, fit, *sample)

    def _regressor_rows(self, base: Any) -> np.ndarray | None:
        """ξ's rows of the input matrix in ξ's flat order (the sampler's compiled path), or
        None with ``kernel: numpy`` (its NumPy path)."""
        if base.kernel == "numpy":
            return None
        if not self.regressors:
            return np.zeros((0, 5 * self._n))
        return self._arrange([self._kind_matrix(k) for k in self.regressors], 0)["matrix"]

    def _realized_regressors(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """ξ of the motion (q, q̇, q̈) as if it were the reference (e = ė = s = 0)."""
        state = np.concatenate((q, v))
        return self._inputs(state, state, a)[2]

    def _kind_matrix(self, kind: str) -> np.ndarray:
        """The (n, 5n) matrix of ``kind`` as a function of z = [q, q̇, q_d, q̇_d, q̈_d]."""
        return signal_matrix(kind, self._surface_gain)

    def _arrange(self, rows: list[np.ndarray], k_in: int) -> dict[str, Any]:
        """Row orders of the one matrix: whole arm kind-major (1, k·n); per joint (n, k)."""
        n = self._n
        kinds = np.stack(rows)  # (K, n, 5n)
        if self.structure == "whole_arm":
            order = kinds.reshape(-1, 5 * n)  # kind-major: kind 0 joints 0..n-1, kind 1, ...
        else:
            order = kinds.transpose(1, 0, 2).reshape(-1, 5 * n)  # joint-major
        return {"matrix": np.ascontiguousarray(order), "k_in": k_in}

    def network_input(
        self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(x, σ) of every network, shaped (B, d) and (B, m): the antecedent inputs and the
        teaching signal (e, or s with ``learning_signal="sliding_surface"``)."""
        features, signal, _ = self._inputs(x, x_d, a_d)
        return features, signal

    def regressor_input(self, x: np.ndarray, x_d: np.ndarray,
                        a_d: np.ndarray | None = None) -> np.ndarray:
        """ξ of every network, (B, P − 1): the TSK consequents' regressors."""
        return self._inputs(x, x_d, a_d)[2]

    def _inputs(
        self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(features, signal, ξ): every input kind from one matrix product on
        z = [x, x_d, q̈_d] (q̈_d = 0 when not given)."""
        n, spec = self._n, self._map
        values = spec["matrix"] @ np.concatenate((x, x_d, self._zeros if a_d is None else a_d))
        k_in = spec["k_in"]
        if self.structure == "whole_arm":
            a, b = k_in * n, (k_in + 1) * n
            return values[None, :a], values[None, a:b], values[None, b:]
        table = values.reshape(n, -1)
        return table[:, :k_in], table[:, k_in:k_in + 1], table[:, k_in + 1:]

    def rule_bank(self, context: Context) -> RuleBank:
        """The rule bank held in ``context``, as named matrices (a copy)."""
        return RuleBank.unpack(self.learning_part(context, "bank"), *self._shape)

    def set_rule_bank(self, context: Context, bank: RuleBank) -> None:
        """Writes ``bank`` into ``context``'s discrete state (e.g. to warm-start a run), and
        its rule counts into ``num_rules``."""
        self.set_learning_part(context, "bank", bank.pack())
        context.SetDiscreteState(self._rules_index, bank.num_rules.astype(float))

    def _frozen(self, context: Context) -> bool:
        """The torque reaching the arm is saturated on a joint, or cut off (exactly zero on
        every joint while this compensator outputs something)."""
        if self._effort is None or not self._applied.HasValue(context):
            return False
        applied = self._applied.Eval(context).tolist()  # Python floats: cheaper for small n
        if any(abs(v) >= limit for v, limit in zip(applied, self._effort_list, strict=True)):
            return True
        if any(applied):
            return False
        return bool(context.get_discrete_state(self._compensation_index).get_value().any())

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self._estimated_state.Eval(context)
        x_d = self._desired_state.Eval(context)
        a_d = (self._zeros if self._desired_acceleration is None
               else self._desired_acceleration.Eval(context))
        applied = (self._applied.Eval(context)
                   if self._applied is not None and self._applied.HasValue(context) else None)
        state = context.get_discrete_state()
        memory = state.get_value(self._bank_index)
        if self._period_arguments is not None:  # the whole period in one compiled call
            new_memory = discrete_state.get_mutable_value(self._bank_index)  # = memory now
            status, change = self._run_period(x, x_d, a_d, applied, memory, new_memory)
            if status == inputs_kernel.NON_FINITE:
                self._non_finite(context)
            output, rules, index = self._result_parts
            discrete_state.set_value(self._compensation_index, new_memory[output])
            if (change[0] if self._single else change.any()):
                discrete_state.set_value(self._rules_index, new_memory[rules])
            discrete_state.set_value(self._kd_index, new_memory[index])
            return
        check_applied = self._effort is not None and applied is not None
        if self._compiled_inputs:
            features, signal, xi, status = self._form_inputs(
                x, x_d, a_d, self._input_matrix, self._k_in, self._whole_arm,
                applied if check_applied else self._zeros, self._limits, check_applied)
        else:
            status = inputs_kernel.NON_FINITE if not math.isfinite(x.sum()) else (
                inputs_kernel.RUNNING)
            if status == inputs_kernel.RUNNING:
                features, signal, xi = self._inputs(x, x_d, a_d)
                if check_applied and self._frozen(context):
                    status = inputs_kernel.SATURATED
        if status == inputs_kernel.NON_FINITE:
            self._non_finite(context)
        parts = self._parts
        frozen = status == inputs_kernel.SATURATED or (
            status == inputs_kernel.CUT_OFF
            and bool(state.get_value(self._compensation_index).any()))
        new_memory = np.empty(memory.size)
        sample = (None if self._residual_model is None else self._composite_sample(
            memory, new_memory, x, features, xi, applied))
        result = evolving_step_packed(memory[parts["bank"]], memory[parts["activity"]],
                                      features, signal, xi, self.params, frozen, sample)
        new_memory[parts["bank"]] = result.vector
        new_memory[parts["activity"]] = result.activity
        new_memory[parts["output"]] = result.y.reshape(-1)
        new_memory[parts["index"]] = result.k_d
        new_memory[parts["num_rules"]] = result.num_rules
        if result.covariance is not None:
            new_memory[parts["covariance"]] = np.reshape(result.covariance, -1)
            new_memory[parts["fit"]] = np.reshape(result.fit, -1)
        discrete_state.set_value(self._bank_index, new_memory)
        discrete_state.set_value(self._compensation_index, result.y.reshape(-1))
        # the count changes only with the structure (first rule: +1)
        if (result.change[0] if self._single else result.change.any()):
            discrete_state.set_value(self._rules_index, result.num_rules)
        discrete_state.set_value(self._kd_index, result.k_d)

    def period_call(self, context: Context) -> Callable[[], np.ndarray] | None:
        """The compiled period alone on the inputs and the learning memory ``context`` holds
        now, as a call without arguments that returns the next memory (for timing the
        adapter's share of an update: each call first fills one scratch array with the current
        memory, as Drake fills its buffer, and returns it), or None where the period runs step
        by step. ``context`` is not changed."""
        if self._period_arguments is None:
            return None
        n = self._n
        inputs = [self.GetInputPort(name).Eval(context) if self.HasInputPort(name) else None
                  for name in ("estimated_state", "desired_state", "desired_acceleration",
                               "applied_torque")]
        x, x_d, a_d, applied = inputs
        a_d = np.zeros(n) if a_d is None else a_d
        memory = np.array(context.get_discrete_state(self._bank_index).get_value())
        scratch = memory.copy()

        def call() -> np.ndarray:
            scratch[:] = memory
            self._run_period(x, x_d, a_d, applied, memory, scratch)
            return scratch

        return call

    def _run_period(self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray,
                    applied: np.ndarray | None, memory: np.ndarray,
                    new_memory: np.ndarray) -> tuple[int, np.ndarray]:
        """:func:`~sot2_drake.core.fuzzy.period_kernel.evolving_period` on this compensator's
        constants: ``(status, change)``, the next memory in ``new_memory`` (which holds
        ``memory`` on entry). ``applied``: None when the port has no value."""
        return period_kernel.evolving_period(
            x, x_d, a_d, self._zeros if applied is None else applied, applied is not None,
            self._effort is not None and applied is not None, memory, new_memory,
            *self._period_arguments)

    def _non_finite(self, context: Context) -> None:
        raise RuntimeError(
            f"FuzzyCompensator: non-finite estimated_state at t = {context.get_time()}"
        )
