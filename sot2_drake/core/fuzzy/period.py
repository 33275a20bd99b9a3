"""The compensator's whole period in NumPy, step by step: the reference of
:mod:`sot2_drake.core.fuzzy.period_kernel` and the path of configurations it cannot run
(``kernel: numpy``, numba missing, a controller model the compiled inverse dynamics cannot read).

The learning memory is one flat vector (one Drake discrete-state group), laid out by
:class:`MemoryLayout` as the compiled cycle's output ``[bank | activity | y | k_d | num_rules |
covariances | fits]`` (the last two with the residual fit) and then the residual sampler's
memory.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sot2_drake.core.fuzzy.composite import CompositeSample
from sot2_drake.core.fuzzy.cycle import evolving_step_packed
from sot2_drake.core.fuzzy.inputs import CUT_OFF, NON_FINITE, SATURATED, InputMap
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.fuzzy.sample import ResidualSampler

__all__ = ["MemoryLayout", "evolving_period", "lead_signal"]


class MemoryLayout:
    """Where each part of the learning memory sits, and the memory of an empty bank: ``bank``
    (the :meth:`RuleBank.pack` layout), ``activity`` (each rule's activation average),
    ``output``, ``index``, ``num_rules`` (y, k_d and K of the last period) and, with a
    ``sampler`` (the residual fit), ``covariance``, ``fit`` and ``sample``."""

    def __init__(self, params: EvolvingParameters, num_joints: int,
                 sampler: ResidualSampler | None = None) -> None:
        base = params.base
        b = base.batch
        parts = {"bank": params.new_bank().pack(), "activity": np.zeros(b * base.max_rules),
                 "output": np.zeros(num_joints), "index": np.zeros(b),
                 "num_rules": np.zeros(b)}
        if sampler is not None:
            parts.update(covariance=params.new_covariance().reshape(-1),
                         fit=params.new_fit().reshape(-1), sample=sampler.initial())
        cuts = np.cumsum([0] + [v.size for v in parts.values()]).tolist()
        self.slices: dict[str, slice] = {
            name: slice(a, z) for name, a, z in zip(parts, cuts, cuts[1:], strict=False)}
        self.initial = np.concatenate(list(parts.values()))
        """The learning memory of an empty bank."""

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(self.slices)

    def __getitem__(self, part: str) -> slice:
        if part not in self.slices:
            raise ValueError(f"unknown learning part {part!r}; this compensator has "
                             f"{list(self.slices)}")
        return self.slices[part]


def lead_signal(signal: np.ndarray, lead: float, previous: np.ndarray) -> np.ndarray:
    """The teaching signal with a lead, σ_k + κ (σ_k − σ_{k−1}) (``fuzzy.learning_lead`` κ:
    docs/fuzzy.md, "The loop's damping"); ``previous`` = [1 once σ_{k−1} is there, σ_{k−1}
    (flat)] becomes [1, σ_k] in place. The first period has no σ_{k−1} and no lead."""
    value = np.asarray(signal, dtype=float)
    flat = value.reshape(-1)
    led = flat + lead * (flat - previous[1:]) if previous[0] == 1.0 else flat.copy()
    previous[1:] = flat
    previous[0] = 1.0
    return led.reshape(value.shape)


def evolving_period(
    x: np.ndarray, x_d: np.ndarray, a_d: np.ndarray, applied: np.ndarray | None,
    memory: np.ndarray, new_memory: np.ndarray, hold: bool = False,
    previous: np.ndarray | None = None, *, layout: MemoryLayout, inputs: InputMap,
    lead: float = 0.0,
    params: EvolvingParameters, limits: np.ndarray, check_applied: bool,
    form: Callable[..., tuple], sampler: ResidualSampler | None = None,
    inverse_dynamics: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[int, np.ndarray]:
    """One period: the inputs (``form``: ``inputs.form_inputs`` or its compiled twin), the last
    period's residual sample (``sampler``, the model's ``inverse_dynamics`` (q, q̇, q̈) → τ), one
    cycle (``cycle.evolving_step_packed``); returns ``(status, change)`` and writes the next
    memory into ``new_memory`` (which may be ``memory``; nothing when ``status`` is
    ``NON_FINITE``). ``applied`` (None: no value) is checked against ``limits`` when
    ``check_applied``: saturated, or cut off while the last output was not zero, freezes the
    learning, as does ``hold`` (the last command was rate-limited). ``lead`` κ ≠ 0 leads the
    teaching signal (:func:`lead_signal`, its memory ``previous``)."""
    check = check_applied and applied is not None
    torque = applied if check else np.zeros(a_d.size)
    features, signal, xi, status = form(x, x_d, a_d, inputs.matrix, inputs.k_in,
                                        inputs.whole_arm, torque, limits, check)
    if status == NON_FINITE:
        return status, np.zeros(0, dtype=np.int8)
    if lead != 0.0:
        signal = lead_signal(signal, lead, previous)
    frozen = hold or status == SATURATED or (
        status == CUT_OFF and bool(memory[layout["output"]].any()))
    sample = None
    if sampler is not None:
        where = layout["sample"]
        sample_memory, measured = sampler.step(memory[where], x, features, xi, applied,
                                               inverse_dynamics, inputs.realized)
        covariance, fit = memory[layout["covariance"]], memory[layout["fit"]]
        sample = CompositeSample(covariance, fit, *(measured or ()))
        new_memory[where] = sample_memory
    result = evolving_step_packed(memory[layout["bank"]], memory[layout["activity"]], features,
                                  signal, xi, params, frozen, sample)
    values: dict[str, Any] = {"bank": result.vector, "activity": result.activity,
                              "output": result.y.reshape(-1), "index": result.k_d,
                              "num_rules": result.num_rules}
    if result.covariance is not None:
        values.update(covariance=result.covariance, fit=result.fit)
    for part, value in values.items():
        new_memory[layout[part]] = np.reshape(value, -1)
    return status, result.change
