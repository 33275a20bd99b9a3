"""The self-organizing fuzzy compensator (eqs. (27)-(38)) as a discrete Drake LeafSystem.

A thin adapter over the core (:mod:`sot2_drake.core.fuzzy`): each control period it runs one
period of the network (the inputs from the arm's state and the reference, one cycle of the
self-evolving network on the learning memory held in its discrete state) and holds the output
u_c until the next period. The network sees any input kinds of
:data:`~sot2_drake.core.fuzzy.inputs.INPUT_KINDS` in its antecedents and optional TSK
regressors in its consequents, learns from e or s = Λe + ė, grows and prunes on the index
(33)–(36) or by novelty and activity, and freezes while the torque reaching the arm is saturated
or cut off; the paper's pipeline is one configuration of it (x = [e, ė, q, q̇], the index,
learning from e, constant consequents: ``FuzzyConfig(preset="paper")``).

With ``footprint`` Δσ = 0 it is the type-1 network (T1-SOFNNEC); with Δσ > 0 the interval
type-2 network (T2-SOFNNEC).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from sot2_drake.core.checks import nonnegative_scalar, per_joint, positive_scalar
from sot2_drake.core.fuzzy import cycle, inputs_kernel, period_kernel
from sot2_drake.core.fuzzy.inputs import (
    NON_FINITE,
    PAPER_INPUTS,
    InputMap,
    form_inputs,
    network_shape,
)
from sot2_drake.core.fuzzy.network import RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.fuzzy.period import MemoryLayout, evolving_period
from sot2_drake.core.fuzzy.sample import ResidualSampler
from sot2_drake.systems.smc import ArmModel

Structure = Literal["whole_arm", "per_joint"]

Period = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray,
                   np.ndarray, bool, np.ndarray], tuple[int, np.ndarray]]
"""One period: (x, x_d, q̈_d, applied or None, memory, next memory, hold, the teaching
signal's last value) → (status, change)."""


class FuzzyCompensator(LeafSystem):
    """Self-organizing IT2 (or type-1) fuzzy neural network compensation u_c = y(t), eqs. (27)-(38).

    Discrete state (updated by a periodic event at the control period, held in between):

    - group 0, the learning memory (:attr:`learning_parts`): the rule bank (:meth:`RuleBank.pack`
      layout), each rule's activation average, copies of y, k_d and K and, with the residual
      fit, the covariances, the fits and the residual sampler's memory; :meth:`rule_bank` /
      :meth:`set_rule_bank` read and write the bank as named matrices, :meth:`learning_part` /
      :meth:`set_learning_part` any part (one group: each group costs a read and a write);
    - group 1, ``compensation`` y(t) ∈ R^n, added to the SMC torque;
    - group 2, ``num_rules`` K per network; group 3, ``index`` k_d of (33) per network (NaN in
      the cycle that creates a network's first rule: k_d is undefined at K = 0).

    Each update is one call of the period: compiled where it can run
    (:mod:`sot2_drake.core.fuzzy.period_kernel`: the inputs, the residual's sample, the model's
    inverse dynamics and the cycle), else its NumPy reference step by step
    (:func:`sot2_drake.core.fuzzy.period.evolving_period`), the same to round-off.

    Every output is a state output port: no direct feedthrough. The bank starts empty, so the
    first update creates the first rule from the first data. ``desired_acceleration`` exists
    only when an input kind needs it (q̈_d, q̈_r). With ``effort_limits`` or the residual fit:
    ``commanded_torque`` (its own torque of the last period, the fit's τ_applied; saturated, it
    freezes adaptation) and ``reported_torque`` (the arm's status, one status late; all zero:
    nothing reached the arm, adaptation freezes and τ_applied is 0; unconnected: no check) and
    ``command_limited`` (1 when the driver's rate limit clipped the last command: adaptation
    freezes that period; unconnected: never).

    .. pydrake_system::

        name: FuzzyCompensator
        input_ports:
        - estimated_state
        - desired_state
        - desired_acceleration (optional)
        - commanded_torque (optional)
        - reported_torque (optional)
        - command_limited (optional)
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
        signal_gain: Sequence[float] | float = 1.0,
        learning_lead: float = 0.0,
    ) -> None:
        super().__init__()
        n = int(num_joints)
        if not isinstance(params, EvolvingParameters):
            raise ValueError(f"params must be EvolvingParameters, got {type(params).__name__}")
        self.input_map = InputMap(n, structure, inputs, regressors, learning_signal,
                                  surface_gain, signal_gain)
        self.inputs, self.regressors = self.input_map.inputs, self.input_map.regressors
        self.learning_signal = learning_signal
        base = params.base
        batch, width, outputs = network_shape(n, structure, len(self.inputs))
        if (base.batch, base.n_inputs, base.n_outputs) != (batch, width, outputs):
            raise ValueError(
                f"fuzzy parameters are shaped (batch {base.batch}, inputs {base.n_inputs}, "
                f"outputs {base.n_outputs}); a {structure} network of a {n}-joint arm with "
                f"inputs {list(self.inputs)} needs ({batch}, {width}, {outputs})"
            )
        expected = 1 + len(self.regressors) * (n if structure == "whole_arm" else 1)
        if params.n_regressors != expected:
            raise ValueError(f"n_regressors is {params.n_regressors}; consequent_inputs "
                             f"{list(self.regressors)} need {expected} (with the constant)")
        if params.residual_learning != "none" and (
                residual_model is None or residual_model.num_joints != n):
            raise ValueError(f"residual_learning={params.residual_learning!r} needs the "
                             f"controller's {n}-joint model (residual_model)")
        self._n, self.params, self.structure = n, params, structure
        self.period = positive_scalar("control_period", period)
        self._shape = (batch, base.max_rules, width, params.weight_width)
        self._effort = (None if effort_limits is None
                        else per_joint("effort_limits", effort_limits, n, bound="positive"))
        self._model = residual_model if params.residual_learning != "none" else None
        self._sampler = None if self._model is None else ResidualSampler(
            n, batch * width, batch * (params.n_regressors - 1), self.period,
            params.residual_regressors, params.residual_filter,
            realized_rows=None if base.kernel == "numpy" else self.input_map.regressor_matrix)
        self._layout = MemoryLayout(params, n, self._sampler)
        self._results = tuple(self._layout[k] for k in ("output", "num_rules", "index"))
        self._estimated_state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_state = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._desired_acceleration = (self.DeclareVectorInputPort("desired_acceleration", n)
                                      if self.input_map.needs_acceleration else None)
        self._commanded, self._reported, self._limited = (
            (self.DeclareVectorInputPort("commanded_torque", n),
             self.DeclareVectorInputPort("reported_torque", n),
             self.DeclareVectorInputPort("command_limited", 1))
            if self._effort is not None or self._model is not None else (None, None, None))
        self._memory_index = self.DeclareDiscreteState(self._layout.initial)
        self._compensation_index = self.DeclareDiscreteState(n)
        self._rules_index = self.DeclareDiscreteState(batch)
        self._kd_index = self.DeclareDiscreteState(batch)
        self.learning_lead = nonnegative_scalar("learning_lead", learning_lead)
        # [1 once there, the last teaching signal]: a state group only with a lead
        self._previous_index = (self.DeclareDiscreteState(n + 1) if self.learning_lead
                                else None)
        self._no_previous = np.zeros(n + 1)
        self._single = batch == 1
        self._zeros = np.zeros(n)
        self._limits = self._effort if self._effort is not None else np.full(n, math.inf)
        self._check = self._effort is not None  # the torque reaching the arm is checked
        self._compiled = False
        self._kernel, self._constants = None, ()
        self._period = self._make_period()
        # the period may write over the memory it reads (the compiled ones always)
        self._in_place = self._compiled or self._model is None
        # the compiled periods are called straight from the update (no Python layer between)
        update = (self._update if self._kernel is None
                  else self._update_plain if self._model is None else self._update_fused)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, update)
        self.DeclareStateOutputPort("compensation", self._compensation_index)
        self.DeclareStateOutputPort("num_rules", self._rules_index)
        self.DeclareStateOutputPort("index", self._kd_index)
        if self._compiled:  # compile (or load) the fused period now, not in the first
            # period, for the arrays Drake passes (its writable buffer as both memories)
            buffer = self._layout.initial.copy()
            self._period(self._zeros.repeat(2), self._zeros.repeat(2), self._zeros, None, buffer,
                         buffer, False, self._no_previous.copy())

    def _step_period(self) -> Period:
        """The NumPy reference of the period, step by step (each step compiled where numba is
        installed and ``kernel`` is not ``numpy``, as the compiled period runs them)."""
        numba_inputs = inputs_kernel.AVAILABLE and self.params.base.kernel != "numpy"
        if numba_inputs:
            inputs_kernel.warm_up()
        model = self._model
        return functools.partial(
            evolving_period, layout=self._layout, inputs=self.input_map, params=self.params,
            lead=self.learning_lead,
            limits=self._limits, check_applied=self._effort is not None,
            form=inputs_kernel.form_inputs if numba_inputs else form_inputs,
            sampler=self._sampler,
            inverse_dynamics=None if model is None else model.inverse_dynamics)

    def _make_period(self) -> Period:
        """The period this compensator runs: the compiled one where it applies, else
        :meth:`_step_period`."""
        params, check, limits = self.params, self._effort is not None, self._limits
        cycle.warm_up(params)
        layout = cycle.compiled_layout(params) if (
            inputs_kernel.AVAILABLE and params.base.kernel != "numpy"
            and period_kernel.AVAILABLE) else None
        model = self._model
        if layout is None or (model is not None and (not self._sampler.compiled
                                                     or model.tree is None)):
            return self._step_period()
        period_kernel.warm_up()
        self._compiled = True
        options, vectors, cuts = layout
        ours = [self._layout[k].stop for k in ("bank", "activity", "output", "index",
                                               "num_rules")]
        if ours != cuts[:5].tolist() or (model is not None
                                         and self._layout["covariance"].stop != cuts[5]):
            raise AssertionError("the learning memory's layout is not the compiled cycle's")
        m = self.input_map
        zeros, lead = self._zeros, self.learning_lead
        if model is None:
            constants = (m.matrix, m.k_in, m.whole_arm, limits, options, vectors, cuts)
            plain = self._kernel = period_kernel.plain_period
            self._constants = constants

            def run(x, x_d, a_d, applied, memory, new_memory, hold, previous):
                if applied is None:
                    return plain(x, x_d, a_d, zeros, False, hold, lead, previous, new_memory,
                                 *constants)
                return plain(x, x_d, a_d, applied, check, hold, lead, previous, new_memory,
                             *constants)

            return run
        sampler = self._sampler
        constants = (m.matrix, m.k_in, m.whole_arm, limits, options, vectors, cuts,
                     self._layout["fit"].stop, self.period, sampler.alpha,
                     sampler.filter_time > 0.0, sampler.realized_rows, *model.tree.packed())
        full = self._kernel = period_kernel.evolving_period
        self._constants = constants

        def run(x, x_d, a_d, applied, memory, new_memory, hold, previous):
            if applied is None:
                return full(x, x_d, a_d, zeros, False, False, hold, lead, previous, memory,
                            new_memory, *constants)
            return full(x, x_d, a_d, applied, True, check, hold, lead, previous, memory,
                        new_memory, *constants)

        return run

    @property
    def num_joints(self) -> int:
        return self._n

    @property
    def learning_parts(self) -> tuple[str, ...]:
        """The parts of the learning memory (discrete-state group 0), in order: ``bank``,
        ``activity`` (each rule's activation average), ``output``, ``index``, ``num_rules``
        (copies of groups 1, 3, 2) and, with the residual fit, ``covariance``, ``fit`` and
        ``sample`` (the residual sampler's)."""
        return self._layout.parts

    def learning_slice(self, part: str) -> slice:
        """Where ``part`` sits in the learning memory (discrete-state group 0)."""
        return self._layout[part]

    def learning_part(self, context: Context, part: str) -> np.ndarray:
        """One part of the learning memory held in ``context`` (a copy), flat."""
        return np.array(context.get_discrete_state(self._memory_index).get_value()[
            self._layout[part]])

    def set_learning_part(self, context: Context, part: str, values: np.ndarray) -> None:
        """Writes one part of the learning memory into ``context``."""
        where = self._layout[part]
        memory = np.array(context.get_discrete_state(self._memory_index).get_value())
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != where.stop - where.start:
            raise ValueError(f"learning part {part!r} has {where.stop - where.start} entries, "
                             f"got {values.size}")
        memory[where] = values
        context.SetDiscreteState(self._memory_index, memory)

    def rule_bank(self, context: Context) -> RuleBank:
        """The rule bank held in ``context``, as named matrices (a copy)."""
        return RuleBank.unpack(self.learning_part(context, "bank"), *self._shape)

    def set_rule_bank(self, context: Context, bank: RuleBank) -> None:
        """Writes ``bank`` into ``context``'s discrete state (e.g. to warm-start a run), and
        its rule counts into ``num_rules``."""
        self.set_learning_part(context, "bank", bank.pack())
        context.SetDiscreteState(self._rules_index, bank.num_rules.astype(float))

    def network_input(self, x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """(x, σ) of every network, shaped (B, d) and (B, m): the antecedent inputs and the
        teaching signal (e, or s with ``learning_signal="sliding_surface"``)."""
        return self.input_map.evaluate(x, x_d, a_d)[:2]

    def regressor_input(self, x: np.ndarray, x_d: np.ndarray,
                        a_d: np.ndarray | None = None) -> np.ndarray:
        """ξ of every network, (B, P − 1): the TSK consequents' regressors."""
        return self.input_map.evaluate(x, x_d, a_d)[2]

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self._estimated_state.Eval(context)
        x_d = self._desired_state.Eval(context)
        a_d = (self._zeros if self._desired_acceleration is None
               else self._desired_acceleration.Eval(context))
        applied = self._applied_torque(context)
        # Drake's buffer holds the current state on entry (LeafSystem's dispatch fills it)
        new_memory = discrete_state.get_mutable_value(self._memory_index)
        memory = new_memory if self._in_place else context.get_discrete_state(
            self._memory_index).get_value()
        status, change = self._period(x, x_d, a_d, applied, memory, new_memory,
                                      self._held(context), self._previous(discrete_state))
        self._write_results(context, discrete_state, status, change, new_memory)

    def _applied_torque(self, context: Context) -> np.ndarray | None:
        """τ_applied of the last period as this controller knows it (None: not connected)."""
        if self._commanded is None or not self._commanded.HasValue(context):
            return None
        # (the builtin any: numpy's reduction costs ~2 µs on a vector this small)
        if self._reported.HasValue(context) and not any(self._reported.Eval(context)):
            return self._zeros  # the arm reports that no command reached it
        return self._commanded.Eval(context)

    def _previous(self, discrete_state: DiscreteValues) -> np.ndarray:
        """The teaching signal's last value, written over with this one (Drake's update buffer
        holds the current state on entry); a scratch array without a lead."""
        if self._previous_index is None:
            return self._no_previous
        return discrete_state.get_mutable_value(self._previous_index)

    def _held(self, context: Context) -> bool:
        """Whether the driver's rate limit clipped the last command (no adaptation then, as
        while saturated: the compensation asked for did not reach the arm)."""
        return self._check and self._limited.HasValue(context) and (
            self._limited.Eval(context)[0] != 0.0)

    def _write_results(self, context: Context, discrete_state: DiscreteValues, status: int,
                       change: np.ndarray, new_memory: np.ndarray) -> None:
        if status == NON_FINITE:
            raise RuntimeError(
                f"FuzzyCompensator: non-finite estimated_state at t = {context.get_time()}")
        output, rules, index = self._results
        discrete_state.set_value(self._compensation_index, new_memory[output])
        if (change[0] if self._single else change.any()):  # K changes only with the structure
            discrete_state.set_value(self._rules_index, new_memory[rules])
        discrete_state.set_value(self._kd_index, new_memory[index])

    # The two compiled updates: :meth:`_update` with the period's kernel called in place of
    # :attr:`_period` (its ``run``: one Python call less per update).

    def _update_plain(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self._estimated_state.Eval(context)
        x_d = self._desired_state.Eval(context)
        a_d = (self._zeros if self._desired_acceleration is None
               else self._desired_acceleration.Eval(context))
        new_memory = discrete_state.get_mutable_value(self._memory_index)
        applied = self._applied_torque(context)
        status, change = self._kernel(x, x_d, a_d, self._zeros if applied is None else applied,
                                      applied is not None and self._check,
                                      self._held(context), self.learning_lead,
                                      self._previous(discrete_state), new_memory,
                                      *self._constants)
        if status == NON_FINITE:  # the results inline: the paper preset's update is ~20 µs
            self._write_results(context, discrete_state, status, change, new_memory)
        output, rules, index = self._results
        discrete_state.set_value(self._compensation_index, new_memory[output])
        if (change[0] if self._single else change.any()):
            discrete_state.set_value(self._rules_index, new_memory[rules])
        discrete_state.set_value(self._kd_index, new_memory[index])

    def _update_fused(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = self._estimated_state.Eval(context)
        x_d = self._desired_state.Eval(context)
        a_d = (self._zeros if self._desired_acceleration is None
               else self._desired_acceleration.Eval(context))
        new_memory = discrete_state.get_mutable_value(self._memory_index)  # the current memory
        applied = self._applied_torque(context)  # the residual fit always has the ports
        has = applied is not None
        status, change = self._kernel(x, x_d, a_d, applied if has else self._zeros, has,
                                      has and self._check, self._held(context),
                                      self.learning_lead, self._previous(discrete_state),
                                      new_memory, new_memory, *self._constants)
        self._write_results(context, discrete_state, status, change, new_memory)

    def period_call(self, context: Context) -> Callable[[], np.ndarray] | None:
        """The compiled period alone on the inputs and the learning memory ``context`` holds
        now, as a call without arguments that returns the next memory (for timing the
        adapter's share of an update: each call first fills one scratch array with the current
        memory, as Drake fills its buffer, and returns it), or None where the period runs step
        by step. ``context`` is not changed."""
        if not self._compiled:
            return None
        x, x_d, a_d = (
            self.GetInputPort(name).Eval(context) if self.HasInputPort(name) else None
            for name in ("estimated_state", "desired_state", "desired_acceleration"))
        applied = self._applied_torque(context)
        a_d = self._zeros if a_d is None else a_d
        held = self._held(context)
        memory = np.array(context.get_discrete_state(self._memory_index).get_value())
        last = (self._no_previous if self._previous_index is None
                else np.array(context.get_discrete_state(self._previous_index).get_value()))
        scratch, previous = memory.copy(), last.copy()

        def call() -> np.ndarray:
            scratch[:] = memory
            previous[:] = last  # the lead's memory too, as Drake's buffer holds it
            self._period(x, x_d, a_d, applied, scratch, scratch, held, previous)
            return scratch

        return call
