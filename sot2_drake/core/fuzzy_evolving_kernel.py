"""Compiled (numba) kernel of the self-evolving cycle on the packed bank.

:func:`sot2_drake.core.fuzzy_evolving.evolving_step_packed` is what the Drake compensator calls
every control period; its NumPy reference (:func:`~sot2_drake.core.fuzzy_evolving.evolving_step`
on an unpacked bank) costs ~100 NumPy calls per cycle. This module runs the same cycle as one
compiled loop nest (``numba.njit(cache=True)``, in :mod:`sot2_drake.core.fuzzy_evolving_loops`),
and ``evolving_step_packed`` dispatches to it when ``params.base.kernel`` is ``"auto"`` (numba
importable and the configuration supported) or ``"numba"``. The NumPy code stays the reference:
``tests/test_fuzzy_evolving_kernel.py`` checks that both take the same structural decisions
and give the same numbers to round-off (``<= 1e-12``) over long random runs of every option.

Supported: the type reducers ``"q_factor"``, ``"nie_tan"`` and the exact ``"karnik_mendel"``
(:mod:`sot2_drake.core.type_reduction_kernel`; not with the composite fit, which the
parameters refuse for it), the indices ``"ratio"`` and ``"literal"`` (not a callable), every
``growth``, ``pruning``, ``new_rule_weight``, ``at_capacity`` and ``new_rule_width`` option,
any P (TSK consequents),
leakage (σ- and e-modification), weight limits, dead zone, frozen cycles, the normalised weight
rate, the composite fit (``residual_learning``, local and global + local, in
:mod:`sot2_drake.core.fuzzy_evolving_fit`), widths from the neighbours (``width_overlap``),
any batch ``B``, type-1 (``Δσ = 0``) and
type-2 — i.e. whatever :func:`sot2_drake.core.fuzzy_types.kernel_unsupported_reason` accepts
for ``params.base``.

Floating point: no fast-math, the NumPy formulas operation by operation and in the same order
of decisions: the inference is the compiled forward pass of :mod:`.fuzzy_kernel_loops` (the
batch-wide switch to the shifted normalisation included) fed the rule consequents
``c_j = W_j ξ̃`` (a sequential sum over p, as ``einsum`` does); ``σᵀσ`` and ``c_jᵀσ`` are
summed in two lanes like NumPy's ``einsum`` on contiguous operands; ``ln² T_g`` is libm
``pow`` like Python's ``math.log(T_g) ** 2``; the local consequent of a new TSK rule
(``φ @ W``, BLAS in NumPy) is a sequential sum, so it can differ in the last bits.

Compilation: on first use (a few seconds) or from the on-disk cache next to the loops module;
:func:`warm_up` does it ahead of time (call it in a parent process before starting workers).
The cache is keyed on every source file of the core (:mod:`sot2_drake.core.jit`), so an edit
to a file the loops call into recompiles them too.

This module does not import :mod:`sot2_drake.core.fuzzy_evolving` (which imports it): it reads
the :class:`~sot2_drake.core.fuzzy_evolving.EvolvingParameters` it is given by attribute.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from sot2_drake.core.fuzzy_composite import fit_order
from sot2_drake.core.fuzzy_evolving_loops import (
    NEW_WEIGHT_CODES,
    OPTIONS,
    PRUNE_CODES,
    evolving_kernel,
    evolving_kernel_into,
)
from sot2_drake.core.fuzzy_kernel_loops import REDUCER_CODES
from sot2_drake.core.fuzzy_types import PackedEvolvingResult, RuleBank, kernel_unsupported_reason
from sot2_drake.core.jit import numba
from sot2_drake.core.jit import types as _types

__all__ = ["AVAILABLE", "compiled_layout", "cycle_options", "packed_step", "unsupported_reason",
           "warm_up"]

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (the kernel can run at all)."""

_compiled: dict[str, float] = {}


def unsupported_reason(params: Any) -> str | None:
    """``None`` if the kernel can run the self-evolving ``params``, else why not (numba
    missing, or an inference option of ``params.base`` it does not implement)."""
    return kernel_unsupported_reason(params.base)


def _ensure_compiled() -> None:
    """Compiles the kernel for read-only C arrays (which also accept writable ones)."""
    if "evolving" in _compiled:
        return
    if not AVAILABLE:
        raise RuntimeError("fuzzy_evolving_kernel: numba is not installed")

    def ro(ndim: int) -> Any:
        return _types.Array(_types.float64, ndim, "C", readonly=True)

    t0 = time.perf_counter()
    out = _types.Array(_types.float64, 1, "C")
    options = _types.Array(numba.from_dtype(OPTIONS), 1, "C", readonly=True)
    evolving_kernel_into.compile((out, _types.boolean, ro(1), ro(1), ro(2), ro(2), ro(2),
                                  _types.boolean, options, ro(1), ro(1), ro(1), ro(2), ro(2),
                                  ro(2), _types.boolean))
    evolving_kernel_into.disable_compile()
    evolving_kernel.compile((ro(1), ro(1), ro(2), ro(2), ro(2), _types.boolean, options,
                             ro(1), ro(1), ro(1), ro(2), ro(2), ro(2), _types.boolean))
    evolving_kernel.disable_compile()
    _compiled["evolving"] = time.perf_counter() - t0


def warm_up(params: Any = None) -> dict[str, float]:
    """Compiles (or loads from the on-disk cache) the kernel now instead of on first use.

    With ``params`` (:class:`~sot2_drake.core.fuzzy_evolving.EvolvingParameters`), only if the
    kernel will run them (``{}`` otherwise: ``kernel="numpy"``, numba missing, an unsupported
    option). Returns the seconds it took under ``"evolving"`` (0.0 if it was ready already).
    """
    if params is not None and (params.base.kernel == "numpy" or unsupported_reason(params)):
        return {}
    if not AVAILABLE:
        return {}
    ready = "evolving" in _compiled
    _ensure_compiled()
    return {"evolving": 0.0 if ready else _compiled["evolving"]}


def cycle_options(params: Any) -> tuple[np.ndarray, np.ndarray]:
    """The compiled cycle's options for ``params``: the named record
    (:data:`~sot2_drake.core.fuzzy_evolving_loops.OPTIONS`, one element) and the vectors beside
    it (:func:`~sot2_drake.core.fuzzy_evolving_loops.option_vectors`' order), both read-only;
    the one place that writes them."""
    base = params.base
    cache = base._cache
    b, r, d = cache["shape"]
    options = np.zeros(1, dtype=OPTIONS)
    record = options[0]
    for name, value in (
        ("reducer", int(REDUCER_CODES[base.type_reducer])),
        ("literal", base.index == "literal"), ("novelty", params.growth == "novelty"),
        ("prune", PRUNE_CODES[params.pruning]),
        ("new_weight", NEW_WEIGHT_CODES[params.new_rule_weight]),
        ("replace", base.at_capacity == "replace_least_active"),
        ("newest", base.new_rule_width == "newest"),
        ("alpha_grow", base.alpha_grow), ("alpha_prune", base.alpha_prune),
        ("eta_center", base.eta_center), ("eta_width", base.eta_width),
        ("eta_weight", base.eta_weight), ("epsilon", base.epsilon),
        ("experience_scale2", base.experience_scale ** 2),  # Python's pow, as the reference
        ("log_novelty", math.log(params.novelty_threshold)),
        ("window", params.activity_window), ("prune_threshold", params.prune_threshold),
        ("leakage", params.leakage), ("dead_zone", params.dead_zone),
        ("bounded", bool(params._cache["bounded"])), ("batch", b), ("rules", r),
        ("inputs", d), ("outputs", base.n_outputs), ("regressors", params.n_regressors),
        ("two", 2.0),
        ("leakage_modification", {"sigma": 0, "e": 1, "e_per_output": 2}[
            params.leakage_modification]),
        ("composite", params.residual_learning != "none"), ("forgetting", params.forgetting),
        ("initial_covariance", params.initial_covariance),
        ("normalized", params.weight_rate == "normalized"),
        ("fit_order", fit_order(params.residual_learning)),
        ("global_forgetting", params.global_forgetting),
        ("width_overlap", params.width_overlap), ("weight_sharing", params.weight_sharing),
    ):
        record[name] = value
    # ln K with NumPy's log, as `estimation_error` takes it (NaN at K = 0)
    log_k = np.concatenate(([math.nan], np.log(np.arange(1, r + 1, dtype=float))))
    vectors = np.concatenate((cache["theta"], cache["footprint"], cache["floor"][0, 0], log_k,
                              params._cache["limit"], params._cache["bound"],
                              params._cache["scale_full"]))
    options.flags.writeable = False
    vectors.flags.writeable = False
    return options, vectors


def _cached_layout(params: Any) -> tuple[Any, ...] | None:
    """:func:`_layout`, computed once per ``params`` (cached on it); None for the NumPy path."""
    layout = params._cache.get("kernel_packed")
    if layout is None:
        layout = _layout(params)
    return None if layout is False else layout


def _layout(params: Any) -> tuple[Any, ...] | bool:
    """``False`` (the NumPy path) or the kernel's config and output slicing, cached on
    ``params``. ``kernel="numba"`` with an unsupported configuration raises ``ValueError``."""
    base = params.base
    layout: tuple[Any, ...] | bool = False
    if base.kernel != "numpy":
        reason = unsupported_reason(params)
        if reason is None:
            _ensure_compiled()
            b, r, d = base._cache["shape"]
            m = base.n_outputs
            n = RuleBank.state_size(b, r, d, params.weight_width)
            p = params.n_regressors
            slots = r + params.global_slots
            cuts = np.cumsum([n, b * r, b * m, b, b, b * slots * p * p]).tolist()
            empty = np.zeros((b, 0))
            empty.flags.writeable = False
            none = (np.zeros(0), np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0)),
                    np.zeros((0, 0)))
            for array in none:
                array.flags.writeable = False
            layout = (cycle_options(params), cuts, (b, m), empty if p == 1 else None, none,
                      params.residual_learning != "none")
        elif base.kernel == "numba":
            raise ValueError(f"kernel='numba' cannot run the self-evolving cycle: {reason}")
    params._cache["kernel_packed"] = layout
    return layout


def compiled_layout(params: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(options, vectors, cuts)``: the kernel's options (:func:`cycle_options`) and its
    output's cuts (bank, activity, y, k_d, num_rules, covariances; int64), or None when the
    kernel does not apply to ``params`` (the NumPy path). For callers that run the kernel
    inside their own compiled call (:mod:`sot2_drake.core.compensator_period`)."""
    layout = _cached_layout(params)
    if layout is None:
        return None
    return (*layout[0], np.asarray(layout[1], dtype=np.int64))


def _converted(params: Any, vector: Any, activity: Any, x: Any, sigma: Any, xi: Any):
    """The arguments as float64 C arrays of the kernel's dimensions (``reshape`` semantics,
    as the NumPy reference), or ``ValueError`` naming the one that does not fit."""
    base = params.base
    b, r, d = base._cache["shape"]
    m, p = base.n_outputs, params.n_regressors
    out = []
    wanted = [("vector", vector, (-1,)), ("activity", activity, (b * r,)), ("x", x, (b, d)),
              ("sigma", sigma, (b, m))]
    if p > 1:
        wanted.append(("xi", xi, (b, p - 1)))
    for name, value, shape in wanted:
        arr = np.ascontiguousarray(value, dtype=float)
        try:
            out.append(arr.reshape(shape))
        except ValueError:
            raise ValueError(f"{name} must have {math.prod(shape)} entries (shape {shape}), "
                             f"got shape {arr.shape}") from None
    return out


def packed_step(
    vector: np.ndarray,
    activity: np.ndarray,
    x: np.ndarray,
    sigma: np.ndarray,
    xi: np.ndarray,
    params: Any,
    frozen: bool = False,
    composite: Any = None,
) -> PackedEvolvingResult | None:
    """The compiled self-evolving cycle, or ``None`` when the kernel does not apply to
    ``params`` (``kernel="numpy"``, numba missing, an unsupported option): the dispatching
    entry point is :func:`sot2_drake.core.fuzzy_evolving.evolving_step_packed`, whose
    arguments and result these are. ``vector``, ``activity``, ``y``, ``k_d`` and ``num_rules``
    of the result are views of one new buffer (nothing is shared with the inputs); with
    ``residual_learning`` so are its ``covariance`` and ``fit``, from ``composite`` (a
    :class:`~sot2_drake.core.fuzzy_composite.CompositeSample`)."""
    layout = _cached_layout(params)
    if layout is None:
        return None
    (options, vectors), (n, n_act, n_y, n_kd, n_rules, n_cov), shape_y, empty, none, fitted = (
        layout)
    if empty is not None:  # P = 1: no regressors (xi is ignored, as in the reference)
        xi = empty
    extra = none
    if fitted:
        if composite is None:
            raise ValueError("residual_learning needs the composite sample (covariances)")
        b, m = shape_y
        xs, xis, target = none[2:]
        if composite.target is not None:
            xs = np.ascontiguousarray(composite.x, dtype=float).reshape(b, -1)
            xis = (empty if empty is not None
                   else np.ascontiguousarray(composite.xi, dtype=float).reshape(b, -1))
            target = np.ascontiguousarray(composite.target, dtype=float).reshape(b, m)
        extra = (np.ascontiguousarray(composite.covariance, dtype=float).reshape(-1),
                 np.ascontiguousarray(composite.fit, dtype=float).reshape(-1), xs, xis, target)
    has_target = bool(fitted and composite.target is not None)
    try:
        out, change = evolving_kernel(vector, activity, x, sigma, xi, frozen, options, vectors,
                                      *extra, has_target)
    except TypeError:  # not float64 C arrays of the right dimensions: convert once and retry
        args = _converted(params, vector, activity, x, sigma, xi)
        if empty is not None:
            args.append(empty)
        out, change = evolving_kernel(*args, bool(frozen), options, vectors, *extra, has_target)
    if not fitted:
        return PackedEvolvingResult(out[:n], out[n:n_act], out[n_act:n_y].reshape(shape_y),
                                    out[n_y:n_kd], change, out[n_kd:])
    return PackedEvolvingResult(out[:n], out[n:n_act], out[n_act:n_y].reshape(shape_y),
                                out[n_y:n_kd], change, out[n_kd:n_rules],
                                out[n_rules:n_cov], out[n_cov:])
