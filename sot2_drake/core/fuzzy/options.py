"""The self-evolving cycle's options: :class:`EvolvingParameters` as the Python code reads them,
and the same options as the compiled cycle reads them (:data:`OPTIONS`, a named record, written
by :func:`cycle_options`, the one place that turns the parameters into it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sot2_drake.core.fuzzy.composite import RESIDUAL_LEARNING, fit_order, new_covariance
from sot2_drake.core.fuzzy.inference_kernel import REDUCER_CODES
from sot2_drake.core.fuzzy.network import (
    FuzzyParameters,
    RuleBank,
    check_choices,
    check_int,
    check_ranges,
)
from sot2_drake.core.fuzzy.sample import RESIDUAL_REGRESSORS

__all__ = ["EVOLVING_NEW_RULE_WEIGHTS", "GROWTH", "LEAKAGE_MODIFICATIONS", "NEW_WEIGHT_CODES",
           "OPTIONS", "PRUNE_CODES", "PRUNING", "WEIGHT_RATES", "EvolvingParameters",
           "cycle_options"]

GROWTH = ("index", "novelty")
WEIGHT_RATES = ("firing", "normalized", "regressor_normalized")
LEAKAGE_MODIFICATIONS = ("sigma", "e", "e_per_output")
PRUNING = ("index", "activity", "none")
EVOLVING_NEW_RULE_WEIGHTS = ("error", "output_plus_error", "output")


@dataclass(frozen=True, kw_only=True, eq=False)
class EvolvingParameters:
    """The self-evolving cycle's options on top of the inference settings in ``base``; what
    each does is the :mod:`~sot2_drake.core.fuzzy.cycle` docstring's.

    Attributes:
        base: inference and the paper's options (widths, footprint, reducer, q, capacity,
            α1/α2, rates η_c/η_θ/η_ω, ``at_capacity``, ``new_rule_width``, ``epsilon``,
            ``experience_scale`` for the index); ``base.weight_limit`` and
            ``base.new_rule_weight`` are ignored here.
        n_regressors: P, the consequent terms including the constant (1 = constant
            consequents, the paper); regressor_scale: ``(P-1,)`` typical magnitude of each
            regressor (scales its weight bound), ones by default.
        growth, pruning, new_rule_weight, weight_rate, leakage_modification: the choices;
            novelty_threshold in (0, 1), width_overlap κ >= 0 (0: θ_M), activity_window W
            (cycles), prune_threshold, weight_sharing β in [0, 1], leakage (per cycle, in
            [0, 1)), weight_limit L (per output ``(m,)`` or scalar, > 0, inf for none),
            dead_zone (on max|σ|, the unit of σ): their parameters.
        residual_learning, forgetting, initial_covariance, global_forgetting: the composite
            fit (:mod:`~sot2_drake.core.fuzzy.composite`), its λ, p0 and λ_0;
            residual_regressors, residual_filter (τ, s): how the controller forms its samples
            (:class:`~sot2_drake.core.fuzzy.sample.ResidualSampler`; not read by the cycle).
    """

    base: FuzzyParameters
    n_regressors: int = 1
    regressor_scale: Any = None
    growth: str = "index"
    pruning: str = "index"
    novelty_threshold: float = 0.3
    activity_window: int = 2000
    prune_threshold: float = 1e-3
    new_rule_weight: str = "error"
    leakage: float = 0.0
    weight_limit: Any = math.inf
    dead_zone: float = 0.0
    weight_rate: str = "firing"
    weight_sharing: float = 0.0
    leakage_modification: str = "sigma"
    residual_learning: str = "none"
    forgetting: float = 0.999
    initial_covariance: float = 10.0
    residual_regressors: str = "reference"
    residual_filter: float = 0.0
    global_forgetting: float = 0.999
    width_overlap: float = 0.0
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        base = self.base
        p = self.n_regressors
        check_int(p, "n_regressors", 1)
        check_int(self.activity_window, "activity_window", 1)
        scale = np.ones(p - 1) if self.regressor_scale is None else np.asarray(
            self.regressor_scale, dtype=float).reshape(-1)
        if scale.shape != (p - 1,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise ValueError(f"regressor_scale must be {p - 1} finite numbers > 0, got {scale}")
        check_choices(self, ("growth", GROWTH), ("pruning", PRUNING),
                      ("new_rule_weight", EVOLVING_NEW_RULE_WEIGHTS), ("weight_rate", WEIGHT_RATES),
                      ("leakage_modification", LEAKAGE_MODIFICATIONS),
                      ("residual_learning", RESIDUAL_LEARNING),
                      ("residual_regressors", RESIDUAL_REGRESSORS))
        unit = (lambda v: 0.0 < v <= 1.0, "in (0, 1]")
        half_open = (lambda v: 0.0 <= v < 1.0, "in [0, 1)")
        nonnegative = (lambda v: 0.0 <= v < math.inf, "finite and >= 0")
        check_ranges(self, ("novelty_threshold", lambda v: 0.0 < v < 1.0, "in (0, 1)"),
                     ("prune_threshold", *half_open), ("leakage", *half_open),
                     ("dead_zone", *nonnegative), ("forgetting", *unit),
                     ("global_forgetting", *unit),
                     ("weight_sharing", lambda v: 0.0 <= v <= 1.0, "in [0, 1]"),
                     ("width_overlap", *nonnegative),
                     ("initial_covariance", lambda v: 0.0 < v < math.inf, "finite and > 0"),
                     ("residual_filter", lambda v: 0.0 <= v < math.inf, "finite and >= 0 (s)"))
        if self.width_overlap > 0.0 and base.new_rule_width != "preset":
            raise ValueError("width_overlap sets a new rule's widths from its neighbours: it "
                             "needs new_rule_width 'preset', not 'newest'")
        if self.residual_learning != "none" and base.type_reducer == "karnik_mendel":
            raise ValueError("residual_learning needs one firing per rule: type_reducer "
                             "'q_factor' or 'nie_tan', not 'karnik_mendel'")
        m = base.n_outputs
        limit = np.broadcast_to(np.asarray(self.weight_limit, dtype=float), (m,)).copy()
        if np.any(np.isnan(limit)) or np.any(limit <= 0):
            raise ValueError(f"weight_limit must be > 0 (inf for none), got {self.weight_limit}")
        # bound of each stored weight (P·m,), P-major: L_υ for the constant, L_υ/scale_p else
        bound = np.concatenate([limit] + [limit / s for s in scale])
        self._cache.update(limit=limit, bound=bound, bounded=bool(np.isfinite(limit).any()),
                           scale_full=np.concatenate(([1.0], scale)))

    @property
    def weight_width(self) -> int:
        """P·m: the width of the stored consequent matrix of each rule."""
        return self.n_regressors * self.base.n_outputs

    def new_bank(self) -> RuleBank:
        """An empty bank (inactive widths θ_M, weights (B, R, P·m) zero)."""
        base = self.base
        return RuleBank.empty(base.batch, base.max_rules, base.n_inputs, self.weight_width,
                              base.q, base._cache["theta"])

    @property
    def global_slots(self) -> int:
        """G: 1 with a global fit (its slot after the R rules'), else 0."""
        return 1 if fit_order(self.residual_learning) else 0

    def new_covariance(self) -> np.ndarray:
        """The covariances of an empty bank: ``(B, R+G, P, P)``, each p0 × I."""
        base = self.base
        one = new_covariance(self.n_regressors, self.initial_covariance)
        slots = base.max_rules + self.global_slots
        return np.broadcast_to(one, (base.batch, slots) + one.shape).copy()

    def new_fit(self) -> np.ndarray:
        """The fitted consequents of an empty bank: ``(B, R+G, P·m)`` zeros."""
        base = self.base
        return np.zeros((base.batch, base.max_rules + self.global_slots, self.weight_width))


OPTIONS = np.dtype([
    ("reducer", np.int64), ("literal", np.bool_), ("novelty", np.bool_), ("prune", np.int64),
    ("new_weight", np.int64), ("replace", np.bool_), ("newest", np.bool_),
    ("alpha_grow", np.float64), ("alpha_prune", np.float64), ("eta_center", np.float64),
    ("eta_width", np.float64), ("eta_weight", np.float64), ("epsilon", np.float64),
    ("experience_scale2", np.float64), ("log_novelty", np.float64), ("window", np.float64),
    ("prune_threshold", np.float64), ("leakage", np.float64), ("dead_zone", np.float64),
    ("bounded", np.bool_), ("batch", np.int64), ("rules", np.int64), ("inputs", np.int64),
    ("outputs", np.int64), ("regressors", np.int64), ("two", np.float64),
    ("leakage_modification", np.int64), ("composite", np.bool_), ("forgetting", np.float64),
    ("initial_covariance", np.float64), ("normalized", np.bool_), ("fit_order", np.int64),
    ("regressor_normalized", np.bool_),
    ("global_forgetting", np.float64), ("width_overlap", np.float64),
    ("weight_sharing", np.float64),
], align=True)
"""The cycle's scalar options as the compiled code reads them, by name (a one-element record
array: one argument, and a field read compiles to a load); ``two`` is the exponent 2.0 of
ln²T_g, read at run time so that ``pow`` is libm's as in Python. Written by
:func:`cycle_options` alone; the per-input and per-output vectors beside it are
:func:`~sot2_drake.core.fuzzy.cycle_kernel.option_vectors`'s."""

# Codes of the string options (pruning, new_rule_weight).
PRUNE_CODES = {"index": 0, "activity": 1, "none": 2}
NEW_WEIGHT_CODES = {"error": 0, "output_plus_error": 1, "output": 2}


def cycle_options(params: Any) -> tuple[np.ndarray, np.ndarray]:
    """The compiled cycle's options for ``params``, read-only: the named record (:data:`OPTIONS`,
    one element) and the vectors beside it (``cycle_kernel.option_vectors``' order)."""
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
        ("regressor_normalized", params.weight_rate == "regressor_normalized"),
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
