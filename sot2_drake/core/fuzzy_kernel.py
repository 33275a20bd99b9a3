"""Fused numba kernel of one control cycle of the self-organizing IT2 fuzzy network.

:func:`sot2_drake.core.fuzzy_learning.step` is written with NumPy on tiny arrays, so its cost
is almost all per-call overhead (~70 NumPy calls per cycle). This module implements the same
cycle as one compiled loop nest (``numba.njit(cache=True)``) and is what that ``step``
dispatches to when ``FuzzyParameters.kernel`` is ``"auto"`` (numba importable and the
configuration supported) or ``"numba"``. The NumPy implementation stays the reference: the
tests (``tests/test_fuzzy_kernel.py``) check that both give the same structural decisions and
the same numbers to round-off (``<= 1e-12``).

Supported configurations (everything else runs on the NumPy path under ``kernel="auto"``):

* ``type_reducer``: ``"q_factor"``, ``"nie_tan"`` and the exact ``"karnik_mendel"`` (the
  compiled reducer of :mod:`sot2_drake.core.type_reduction_kernel`, which reproduces the
  oracle's switch-point enumeration operation by operation);
* ``gradient``: ``"paper"`` and ``"exact"``;
* ``index``: ``"ratio"`` and ``"literal"`` (not a callable), any ``experience_scale``;
* ``new_rule_width`` ``"preset"``/``"newest"``, ``new_rule_weight`` ``"error"``/
  ``"output_plus_error"``, ``at_capacity`` ``"skip"``/``"replace_least_active"``, any
  ``weight_limit``, any batch ``B``, type-1 (``Δσ = 0``) and type-2;
* ``adapt_q=False`` only.

Floating point: the kernel follows the NumPy formulas operation by operation (no fast-math),
including the order of the structural decisions, the batch-wide switch to the shifted
normalisation and the first-minimum choice of the rule to prune. The quantities that decide
the structure are computed as the NumPy path does: ``ln² T_g`` with libm ``pow`` like Python's
``math.log(T_g) ** 2`` (which is not always the correctly rounded ``x·x``), and ``eᵀe`` (like the
log firing sums) as a fused multiply-add chain, which is what NumPy's ``vecdot`` (OpenBLAS
``ddot``) computes for fewer than 16 terms. Other sums are sequential loops and ``exp`` is
libm's, so results can differ from NumPy in the last bits (amplified only where the problem
itself is ill-conditioned, e.g. the learning step for inputs thousands of widths away). With
Karnik-Mendel the interval's switch points are chosen as NumPy chooses them, ties (several
switch points within ``fuzzy_types.KM_TIE`` of the optimum: equal consequents) to the first,
so that those last bits do not change the activations; the mean over outputs that pruning
reads is NumPy's pairwise sum.

Two entry points:

* :func:`step` — same signature and result as :func:`sot2_drake.core.fuzzy_learning.step`;
* :func:`packed_step` — on the flat :meth:`RuleBank.pack` vector the compensator stores as
  its discrete state, with no unpack/pack round trip (``None`` when the kernel does not apply;
  :func:`sot2_drake.core.fuzzy_learning.step_packed` dispatches and falls back to NumPy).

The compiled loops themselves are in :mod:`sot2_drake.core.fuzzy_kernel_loops`.

Neither mutates its inputs, and no returned array shares memory with them.

Compilation: each entry point is compiled on its first call (a few seconds) and cached on disk
next to this file (``__pycache__``; numba falls back to a user cache directory when that is not
writable), so later processes, e.g. the worker processes of ``sot2-drake paper``, load it in a
fraction of a second. :func:`warm_up` triggers it ahead of time.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sot2_drake.core.fuzzy_kernel_loops import (
    _C_A1,
    _C_A2,
    _C_B,
    _C_D,
    _C_EPS,
    _C_ES,
    _C_ETA_C,
    _C_ETA_S,
    _C_ETA_W,
    _C_EXACT,
    _C_HEAD,
    _C_LIMIT,
    _C_LITERAL,
    _C_M,
    _C_NEWEST,
    _C_OPE,
    _C_R,
    _C_REDUCER,
    _C_REPLACE,
    _C_TWO,
    REDUCER_CODES,
    _bank_kernel,
    _output_kernel,
    _packed_kernel,
    _types,
    numba,
)
from sot2_drake.core.fuzzy_types import (
    SUPPORTED_GRADIENTS,
    SUPPORTED_INDICES,
    SUPPORTED_TYPE_REDUCERS,
    FuzzyParameters,
    PackedStepResult,
    RuleBank,
    StepResult,
)
from sot2_drake.core.fuzzy_types import kernel_unsupported_reason as unsupported_reason

__all__ = [
    "AVAILABLE",
    "SUPPORTED_GRADIENTS",
    "SUPPORTED_INDICES",
    "SUPPORTED_TYPE_REDUCERS",
    "PackedStepResult",
    "compiled_layout",
    "packed_step",
    "step",
    "unsupported_reason",
    "warm_up",
]

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (the kernel can run at all)."""

# --------------------------------------------------------------------------------------------
# Compilation (explicit signatures: read-only C arrays accept writable ones too, so one
# specialisation serves Drake's read-only state vectors and ordinary arrays alike)
# --------------------------------------------------------------------------------------------

_compiled: dict[str, float] = {}


def _signatures() -> dict[str, tuple[Any, ...]]:
    def ro(ndim: int, dtype: Any = _types.float64) -> Any:
        return _types.Array(dtype, ndim, "C", readonly=True)

    tail = (ro(2), ro(2), ro(1))  # x, e, cfg
    bank = (ro(3), ro(3), ro(3), ro(2, _types.boolean), ro(1))
    return {
        "bank": bank + (_types.int64,) + tail,
        "packed": (ro(1),) + tail,
        "output": bank + (ro(2), ro(1)),  # x, cfg
    }


def _ensure_compiled(name: str) -> None:
    if name in _compiled:
        return
    if not AVAILABLE:
        raise RuntimeError("fuzzy_kernel: numba is not installed")
    dispatcher = {"bank": _bank_kernel, "packed": _packed_kernel, "output": _output_kernel}[name]
    t0 = time.perf_counter()
    dispatcher.compile(_signatures()[name])
    dispatcher.disable_compile()
    _compiled[name] = time.perf_counter() - t0


def warm_up(
    params: FuzzyParameters | None = None,
    packed: bool = True,
    bank: bool = True,
    output: bool = False,
) -> dict[str, float]:
    """Compiles (or loads from the on-disk cache) the kernels now, instead of on first use.

    With ``params``, only if the kernel will run them (``{}`` otherwise: ``kernel="numpy"``,
    numba missing or an unsupported configuration). Call it in a parent process before
    starting worker processes, so that a cold cache is filled once instead of compiled by
    every worker. Returns the seconds each entry point took (0.0 if it was ready already).
    """
    times: dict[str, float] = {}
    if params is not None and (params.kernel == "numpy" or unsupported_reason(params)):
        return times
    for name, wanted in (("packed", packed), ("bank", bank), ("output", output)):
        if wanted:
            ready = name in _compiled
            _ensure_compiled(name)
            times[name] = 0.0 if ready else _compiled[name]
    return times


# --------------------------------------------------------------------------------------------
# Python entry points
# --------------------------------------------------------------------------------------------


def _config(params: FuzzyParameters) -> np.ndarray:
    """The read-only configuration vector of ``params`` (cached on the params)."""
    cache = params._cache
    cfg = cache.get("kernel_config")
    if cfg is not None:
        return cfg
    reason = unsupported_reason(params)
    if reason is not None:
        raise ValueError(f"kernel: {reason}")
    values = np.zeros(_C_HEAD)
    values[_C_REDUCER] = REDUCER_CODES[params.type_reducer]
    values[_C_EXACT] = params.gradient == "exact"
    values[_C_LITERAL] = params.index == "literal"
    values[_C_NEWEST] = params.new_rule_width == "newest"
    values[_C_OPE] = params.new_rule_weight == "output_plus_error"
    values[_C_REPLACE] = params.at_capacity == "replace_least_active"
    values[_C_A1] = params.alpha_grow
    values[_C_A2] = params.alpha_prune
    values[_C_ETA_C] = params.eta_center
    values[_C_ETA_S] = params.eta_width
    values[_C_ETA_W] = params.eta_weight
    values[_C_EPS] = params.epsilon
    values[_C_ES] = params.experience_scale
    values[_C_LIMIT] = params.weight_limit
    values[_C_B] = params.batch
    values[_C_R] = params.max_rules
    values[_C_D] = params.n_inputs
    values[_C_M] = params.n_outputs
    values[_C_TWO] = 2.0
    cfg = np.concatenate(
        (
            values,
            cache["theta"],
            cache["footprint"],
            cache["floor"][0, 0],
            np.array(cache["log_k_list"], dtype=float),
        )
    )
    cfg.flags.writeable = False
    cache["kernel_config"] = cfg
    return cfg


def _contiguous(args: tuple[Any, ...]) -> tuple[Any, ...]:
    out = []
    for a in args:
        if isinstance(a, np.ndarray):
            a = np.ascontiguousarray(a, dtype=bool if a.dtype == bool else float)
        out.append(a)
    return tuple(out)


def _step_checked(bank: RuleBank, x: np.ndarray, e: np.ndarray, params: FuzzyParameters):
    """:func:`step` for float ``x``/``e`` of the right shapes (what ``fuzzy.step`` calls)."""
    cfg = _config(params)
    if "bank" not in _compiled:
        _ensure_compiled("bank")
    cycle = int(bank.cycle)
    args = (bank.centers, bank.widths, bank.weights, bank.active, bank.q, cycle, x, e, cfg)
    try:
        c, s, w, act, q, y, kd, change = _bank_kernel(*args)
    except TypeError:  # non-contiguous or non-float64 arrays: convert once and retry
        c, s, w, act, q, y, kd, change = _bank_kernel(*_contiguous(args))
    return StepResult(RuleBank(c, s, w, act, q, cycle + 1), y, kd, change)


def _output_checked(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """:func:`sot2_drake.core.fuzzy.network_output` on the kernel (what that function calls)."""
    if "output" not in _compiled:
        _ensure_compiled("output")
    args = (bank.centers, bank.widths, bank.weights, bank.active, bank.q, x, _config(params))
    try:
        return _output_kernel(*args)
    except TypeError:  # non-contiguous or non-float64 arrays: convert once and retry
        return _output_kernel(*_contiguous(args))


def step(bank: RuleBank, x: np.ndarray, e: np.ndarray, params: FuzzyParameters) -> StepResult:
    """The kernel implementation of :func:`sot2_drake.core.fuzzy_learning.step` (same
    arguments, same result, the input bank untouched). Raises ``ValueError`` if the kernel
    cannot run ``params`` (see :func:`unsupported_reason`); ``fuzzy_learning.step`` picks the
    implementation by itself, so call this only to force the kernel."""
    x = np.asarray(x, dtype=float)
    e = np.asarray(e, dtype=float)
    b, r, d = params._cache["shape"]
    if bank.centers.shape != (b, r, d) or x.shape != (b, d):
        raise ValueError(
            f"bank shape {bank.centers.shape} and x shape {x.shape} must be {(b, r, d)} and "
            f"{(b, d)}"
        )
    if e.shape != (b, params.n_outputs):
        raise ValueError(f"e must have shape {(b, params.n_outputs)}, got {e.shape}")
    return _step_checked(bank, x, e, params)



def packed_step(
    vector: np.ndarray, x: np.ndarray, e: np.ndarray, params: FuzzyParameters
) -> PackedStepResult | None:
    """The compiled cycle on the packed bank, or ``None`` when the kernel does not apply to
    ``params`` (``kernel="numpy"``, numba missing, an unsupported option): the dispatching
    entry point is :func:`sot2_drake.core.fuzzy_learning.step_packed`."""
    layout = _cached_layout(params)
    if layout is None:
        return None
    cfg, n, n_y, shape_y, n_kd = layout
    try:
        out, change = _packed_kernel(vector, x, e, cfg)
    except TypeError:  # not float64 C arrays (or wrong dimensions): convert once and retry
        b, _, d = params._cache["shape"]
        xx = np.ascontiguousarray(x, dtype=float)
        ee = np.ascontiguousarray(e, dtype=float)
        if xx.shape != (b, d) or ee.shape != (b, params.n_outputs):
            raise ValueError(
                f"x and e must have shapes {(b, d)} and {(b, params.n_outputs)}, got "
                f"{xx.shape} and {ee.shape}"
            ) from None
        vec = np.ascontiguousarray(vector, dtype=float).ravel()
        out, change = _packed_kernel(vec, xx, ee, cfg)
    return PackedStepResult(out[:n], out[n:n_y].reshape(shape_y), out[n_y:n_kd], change, out[n_kd:])


def compiled_layout(params: FuzzyParameters) -> tuple[np.ndarray, int, int, int] | None:
    """``(cfg, bank, y_end, k_d_end)``: the packed kernel's configuration and its output's
    cuts (the bank's length, then where y and k_d end; num_rules follow), or None when the
    kernel does not apply to ``params``. For callers that run the kernel inside their own
    compiled call (:mod:`sot2_drake.core.compensator_period`)."""
    layout = _cached_layout(params)
    if layout is None:
        return None
    cfg, n, n_y, _, n_kd = layout
    return cfg, n, n_y, n_kd


def _cached_layout(params: Any) -> tuple[Any, ...] | None:
    """:func:`_packed_layout`, computed once per ``params`` (cached on it); None: NumPy."""
    layout = params._cache.get("kernel_packed")
    if layout is None:
        layout = _packed_layout(params)
    return None if layout is False else layout


def _packed_layout(params: FuzzyParameters) -> tuple[Any, ...] | bool:
    """``False`` (NumPy fallback) or the kernel's config and output slicing, cached."""
    layout: tuple[Any, ...] | bool = False
    if params.kernel != "numpy" and unsupported_reason(params) is None:
        cfg = _config(params)
        _ensure_compiled("packed")
        b, r, d = params._cache["shape"]
        m = params.n_outputs
        n = RuleBank.state_size(b, r, d, m)
        layout = (cfg, n, n + b * m, (b, m), n + b * m + b)
    params._cache["kernel_packed"] = layout
    return layout
