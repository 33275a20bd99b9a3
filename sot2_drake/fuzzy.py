"""Self-organizing interval type-2 fuzzy neural network: a Drake-free NumPy core.

This module implements SPEC section 3 (the paper's equations (27)-(38), Sun, Zhao & Liu,
*Entropy* 2023, 25(5), 789) on a fixed-capacity rule bank with a leading batch axis ``B`` of
independent networks:

* ``B = 1``: one network for the whole arm, ``x = [e, ė, q, q̇] ∈ R^{4n}``, ``y ∈ R^n``;
* ``B = n``: one network per joint, ``x_i = [e_i, ė_i, q_i, q̇_i]``, ``y_i`` scalar.

Equation-to-code map
--------------------
=========  ===========================================================================
(27)       :func:`memberships` (and the log-space form inside :func:`rule_firing`)
(28)       :func:`rule_firing` (product t-norm in log space, max-shifted normalisation)
(29)-(30)  :func:`type_reduce`, :func:`network_output` (q-factor; Nie-Tan and exact
           Karnik-Mendel options, :func:`karnik_mendel_interval`)
(31)       :func:`estimation_error`
(32)       :func:`experience_error`
(33)       :func:`rule_index`
(34)-(35)  growth inside :func:`step`
(36)       pruning inside :func:`step` (the least active rule by :func:`activations`)
(37)-(38)  the gradient step inside :func:`step`; exact derivatives in :func:`output_gradients`
=========  ===========================================================================

Choices this module makes (the paper leaves them open; see SPEC section 3)
--------------------------------------------------------------------------
* ``T_g`` is ``bank.cycle`` (the number of control cycles completed before the current one,
  i.e. ``t / t_s`` at the sampling instant of the current cycle), guarded to ``T_g >= 2``.
* In a cycle where a network has no rule, the first rule is created and ``k_d`` is reported as
  NaN for that network (the index is undefined at ``K = 0``).
* The output ``y`` returned by :func:`step` is computed with the post-structure, pre-gradient
  parameters: it is the compensation fed forward in this cycle. The gradient step then uses the
  same forward pass, and ``σ`` is clamped afterwards.
* Normalisation (28) is softmax-like. Every log-firing is ``<= 0``, so the unshifted ``exp``
  cannot overflow; the max shift (per branch for the q-factor, the upper maximum for Nie-Tan and
  KM) is applied whenever a firing sum falls below ``1e-250`` (far-away inputs), where the
  unshifted sum could underflow to 0/0. Elsewhere both give the same result to round-off, and
  skipping the shift saves two NumPy calls per cycle.
* The width floor is ``Δσ_i + min_width_margin · θ_M,i`` (the margin is relative to the preset
  width of each input dimension, because input scales differ by ~50x).
* Rules are kept compacted: active rules occupy the first ``K`` slots in creation order (growth
  writes slot ``K``; pruning shifts the later rules down by one). "newest" therefore means the
  highest-index active rule. Inactive rows hold zero centres and weights and the preset width
  (``RuleBank.empty`` fills width 1.0 unless told otherwise; use ``FuzzyParameters.new_bank``).
* ``at_capacity="skip"`` (default): a growth request with all ``max_rules`` slots active is
  ignored (``change = 0``). ``"replace_least_active"``: the least active rule is removed and the
  new rule appended; ``change = +1`` is reported although ``num_rules`` is unchanged.
* The "type-reduced activation" ``φ_j`` used by pruning and by the paper-form gradient is, per
  type reducer: q-factor ``(1-q)φ̄_j + qφ_j``; Nie-Tan ``(f̄_j+f_j)/Σ_k(f̄_k+f_k)``; exact
  Karnik-Mendel, per output ``υ``, ``½(θˡ_jυ/Σθˡ + θʳ_jυ/Σθʳ)`` with ``θ`` the firing levels
  chosen by the active switch points (pruning uses its mean over outputs). With this ``φ_j``
  the weight update ``Δω = η_ω φ e`` of (38) is the exact gradient for every reducer.
* ``gradient="exact"`` is supported for all three reducers; for Karnik-Mendel it
  differentiates through the active switch points (exact almost everywhere: the switch points
  are piecewise constant).
* ``adapt_q`` (q-factor only): ``q += η_q (y̲ - ȳ)·e``, clipped to ``[0, 1]``.

Contract of :func:`step`: it never mutates its input bank; the returned bank shares no array
with it (``StepResult.change`` may be a shared read-only zero array). Structural decisions
(grow/prune) are per-network scalars and are taken on Python floats; all numerical work is
vectorized across batch, rules and inputs (no Python loop over rules).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "FuzzyParameters",
    "OutputGradients",
    "RuleBank",
    "RuleFiring",
    "StepResult",
    "activations",
    "estimation_error",
    "experience_error",
    "karnik_mendel_interval",
    "memberships",
    "network_output",
    "output_gradients",
    "rule_firing",
    "rule_index",
    "step",
    "type_reduce",
]

TYPE_REDUCERS = ("q_factor", "nie_tan", "karnik_mendel")
INDEX_READINGS = ("ratio", "literal")
GRADIENTS = ("paper", "exact")
NEW_RULE_WIDTHS = ("preset", "newest")
AT_CAPACITY = ("skip", "replace_least_active")
NEW_RULE_WEIGHTS = ("error", "output_plus_error")
KERNELS = ("auto", "numpy", "numba")

IndexFunction = Callable[[np.ndarray, float, np.ndarray], Any]


# --------------------------------------------------------------------------------------------
# Rule bank
# --------------------------------------------------------------------------------------------


@dataclass(eq=False, slots=True)
class RuleBank:
    """Fixed-capacity rule bank of ``B`` independent networks.

    Attributes:
        centers: ``(B, R, d)`` rule centres ``c_ij``.
        widths: ``(B, R, d)`` rule widths ``σ_ij`` (the footprint ``Δσ`` lives in the params).
        weights: ``(B, R, m)`` consequents ``ω_jυ``.
        active: ``(B, R)`` bool mask of the rules in use.
        q: ``(B,)`` q-factor type-reduction coefficient of each network, eq. (30).
        cycle: number of control cycles done so far (shared by the batch).
    """

    centers: np.ndarray
    widths: np.ndarray
    weights: np.ndarray
    active: np.ndarray
    q: np.ndarray
    cycle: int = 0

    @classmethod
    def empty(
        cls,
        batch: int,
        max_rules: int,
        n_inputs: int,
        n_outputs: int,
        q: float | np.ndarray = 0.5,
        width: float | np.ndarray = 1.0,
    ) -> RuleBank:
        """A bank with no active rule; inactive rows get zero centres/weights and ``width``."""
        widths = np.empty((batch, max_rules, n_inputs))
        widths[...] = np.asarray(width, dtype=float)
        q_arr = np.empty(batch)
        q_arr[...] = np.asarray(q, dtype=float)
        return cls(
            centers=np.zeros((batch, max_rules, n_inputs)),
            widths=widths,
            weights=np.zeros((batch, max_rules, n_outputs)),
            active=np.zeros((batch, max_rules), dtype=bool),
            q=q_arr,
            cycle=0,
        )

    @property
    def num_rules(self) -> np.ndarray:
        """``(B,)`` number of active rules ``K`` of each network."""
        return self.active.sum(axis=1)

    def copy(self) -> RuleBank:
        """A deep copy (no shared arrays)."""
        return RuleBank(
            self.centers.copy(),
            self.widths.copy(),
            self.weights.copy(),
            self.active.copy(),
            self.q.copy(),
            int(self.cycle),
        )

    @staticmethod
    def state_size(batch: int, max_rules: int, n_inputs: int, n_outputs: int) -> int:
        """Length of :meth:`pack`'s vector."""
        return batch * max_rules * (2 * n_inputs + n_outputs + 1) + batch + 1

    def pack(self) -> np.ndarray:
        """Flat float vector: centres, widths, weights, active (0/1), q, cycle (lossless)."""
        return np.concatenate(
            (
                self.centers.ravel(),
                self.widths.ravel(),
                self.weights.ravel(),
                self.active.ravel().astype(float),
                self.q.ravel(),
                (float(self.cycle),),
            )
        )

    @classmethod
    def unpack(
        cls,
        vector: np.ndarray,
        batch: int,
        max_rules: int,
        n_inputs: int,
        n_outputs: int,
        copy: bool = True,
    ) -> RuleBank:
        """Inverse of :meth:`pack`.

        With ``copy=True`` (the default) the result shares no memory with ``vector``; with
        ``copy=False`` the float matrices are read-only views into it (no copy: the fast path
        for :func:`step`, which never writes into its input bank).
        """
        v = np.asarray(vector, dtype=float).ravel()
        b, r, d, m = batch, max_rules, n_inputs, n_outputs
        brd, brm, br = b * r * d, b * r * m, b * r
        size = 2 * brd + brm + br + b + 1
        if v.size != size:
            raise ValueError(f"vector must have length {size}, got {v.size}")
        if not copy:
            v = v.view()
            v.flags.writeable = False
        c = v[:brd].reshape(b, r, d)
        s = v[brd : 2 * brd].reshape(b, r, d)
        w = v[2 * brd : 2 * brd + brm].reshape(b, r, m)
        tail = 2 * brd + brm
        q = v[tail + br : tail + br + b]
        if copy:
            c, s, w, q = c.copy(), s.copy(), w.copy(), q.copy()
        return cls(
            centers=c,
            widths=s,
            weights=w,
            active=v[tail : tail + br].reshape(b, r) > 0.5,
            q=q,
            cycle=int(round(float(v[-1]))),
        )


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def _as_vector(value: Any, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr.copy()


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_rate(value: Any, name: str) -> None:
    if not (_is_real(value) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def _check_int(value: Any, name: str, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


@dataclass(frozen=True, kw_only=True, eq=False)
class FuzzyParameters:
    """Configuration of the self-organizing IT2 fuzzy network (SPEC section 3).

    None of the numerical defaults below are printed in the paper; they are placeholders to be
    chosen by the experiment.

    Attributes:
        n_inputs: ``d``, input dimension of each network.
        n_outputs: ``m``, output dimension of each network.
        initial_width: ``θ_M``, preset width per input dimension, ``(d,)`` or scalar, ``> 0``.
        footprint: ``Δσ``, half-width of the footprint of uncertainty, eq. (27); scalar or
            ``(d,)``, ``0 <= Δσ < θ_M``. ``Δσ = 0`` is the type-1 network.
        batch: ``B``, number of independent networks.
        max_rules: ``R``, capacity of the rule bank (``>= 1``).
        min_width_margin: relative margin of the width floor: after every update
            ``σ_ij >= Δσ_i + min_width_margin·θ_M,i``. Must be ``> 0`` and keep the floor below
            ``θ_M``.
        q: initial q-factor of eq. (30), in ``[0, 1]``.
        type_reducer: ``"q_factor"`` (eq. (30)), ``"nie_tan"`` or ``"karnik_mendel"``.
        index: reading of eq. (33): ``"ratio"`` ``k_d = ρ1/(ρ1+ρ2+ε)``, ``"literal"``
            ``k_d = (K-1)² ln²T_g / (2 K T_g)``, or a callable
            ``index(num_rules (B,), T_g (float, guarded), rho2 (B,)) -> k_d (B,)``.
        alpha_grow: ``α1``; grow when ``k_d < α1``.
        alpha_prune: ``α2``; prune when ``k_d > α2``. ``0 < α1 < α2 < 1``.
        eta_center, eta_width, eta_weight: learning rates ``η_c, η_θ, η_ω`` per control cycle.
        gradient: ``"paper"`` (eq. (38), diagonal ``φ(1-φ)`` term) or ``"exact"``.
        new_rule_width: ``"preset"`` (``θ_M``) or ``"newest"`` (copy the newest rule), eq. (35).
        epsilon: ``ε > 0`` of the ratio index.
        at_capacity: ``"skip"`` or ``"replace_least_active"`` (see the module docstring).
        adapt_q: adapt q by gradient (q-factor reducer only).
        eta_q: learning rate of q.
        new_rule_weight: consequent of a new rule, eq. (35): ``"error"`` ``ω_new = e(t)`` (the
            paper) or ``"output_plus_error"`` ``ω_new = y(x(t)) + e(t)`` (the network's current
            output plus the error: a new rule, which dominates the firing at its own centre,
            then does not erase what the other rules have learnt there).
        experience_scale: ``e_s > 0``: the index sees ``ρ2 = ½ Σ (e/e_s)²``. ρ1 (31) is a pure
            number while ρ2 (32) is in rad², so the balance that (33) strikes between them
            depends on the unit of e; ``e_s = 1`` is the paper's literal ρ2. Affects only the
            index, not the learning.
        weight_limit: ``|ω| <= weight_limit`` after every update (a projection, as adaptive
            controllers use against windup: while no torque reaches the arm, e.g. during the
            outage of 5.3, (38) would integrate the error without bound). ``inf``: none, the
            paper's form.
        kernel: implementation of :func:`step`: ``"auto"`` (the compiled numba kernel of
            :mod:`sot2_drake.fuzzy_kernel` when numba is importable and the configuration is
            supported, else NumPy), ``"numpy"`` (always the NumPy reference) or ``"numba"``
            (the kernel; ``ValueError`` if numba is missing or the configuration unsupported).
            Both give the same results to round-off.
    """

    n_inputs: int
    n_outputs: int
    initial_width: Any
    footprint: Any
    batch: int = 1
    max_rules: int = 10
    min_width_margin: float = 1e-3
    q: float = 0.5
    type_reducer: str = "q_factor"
    index: str | IndexFunction = "ratio"
    alpha_grow: float = 0.25
    alpha_prune: float = 0.75
    eta_center: float = 1e-3
    eta_width: float = 1e-3
    eta_weight: float = 1e-2
    gradient: str = "paper"
    new_rule_width: str = "preset"
    epsilon: float = 1e-12
    at_capacity: str = "skip"
    new_rule_weight: str = "error"
    experience_scale: float = 1.0
    weight_limit: float = math.inf
    adapt_q: bool = False
    eta_q: float = 0.0
    kernel: str = "auto"
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        _check_int(self.n_inputs, "n_inputs", 1)
        _check_int(self.n_outputs, "n_outputs", 1)
        _check_int(self.batch, "batch", 1)
        _check_int(self.max_rules, "max_rules", 1)
        d = int(self.n_inputs)
        theta = _as_vector(self.initial_width, d, "initial_width (θ_M)")
        if np.any(theta <= 0):
            raise ValueError(f"initial_width (θ_M) must be > 0, got {theta}")
        dsig = _as_vector(self.footprint, d, "footprint (Δσ)")
        if np.any(dsig < 0):
            raise ValueError(f"footprint (Δσ) must be >= 0, got {dsig}")
        if np.any(dsig >= theta):
            raise ValueError(
                f"footprint (Δσ) must be < every initial_width, got footprint {dsig} and "
                f"initial_width {theta}"
            )
        margin = self.min_width_margin
        if not (_is_real(margin) and math.isfinite(margin) and margin > 0):
            raise ValueError(f"min_width_margin must be a finite number > 0, got {margin!r}")
        floor = dsig + margin * theta
        if np.any(floor >= theta):
            raise ValueError(
                "min_width_margin too large: the width floor Δσ + margin·θ_M must stay below "
                f"initial_width, got floor {floor} and initial_width {theta}"
            )
        if not (_is_real(self.q) and 0.0 <= self.q <= 1.0):
            raise ValueError(f"q must be in [0, 1], got {self.q!r}")
        if self.type_reducer not in TYPE_REDUCERS:
            raise ValueError(
                f"type_reducer must be one of {TYPE_REDUCERS}, got {self.type_reducer!r}"
            )
        if not (callable(self.index) or self.index in INDEX_READINGS):
            raise ValueError(
                f"index must be one of {INDEX_READINGS} or a callable, got {self.index!r}"
            )
        a1, a2 = self.alpha_grow, self.alpha_prune
        if not (_is_real(a1) and 0.0 < a1 < 1.0):
            raise ValueError(f"alpha_grow (α1) must be in (0, 1), got {a1!r}")
        if not (_is_real(a2) and 0.0 < a2 < 1.0):
            raise ValueError(f"alpha_prune (α2) must be in (0, 1), got {a2!r}")
        if not a1 < a2:
            raise ValueError(f"alpha_grow (α1) must be < alpha_prune (α2), got {a1!r} >= {a2!r}")
        for name in ("eta_center", "eta_width", "eta_weight", "eta_q"):
            _check_rate(getattr(self, name), name)
        if self.gradient not in GRADIENTS:
            raise ValueError(f"gradient must be one of {GRADIENTS}, got {self.gradient!r}")
        if self.new_rule_width not in NEW_RULE_WIDTHS:
            raise ValueError(
                f"new_rule_width must be one of {NEW_RULE_WIDTHS}, got {self.new_rule_width!r}"
            )
        eps = self.epsilon
        if not (_is_real(eps) and math.isfinite(eps) and eps > 0):
            raise ValueError(f"epsilon must be a finite number > 0, got {eps!r}")
        if self.at_capacity not in AT_CAPACITY:
            raise ValueError(f"at_capacity must be one of {AT_CAPACITY}, got {self.at_capacity!r}")
        if self.new_rule_weight not in NEW_RULE_WEIGHTS:
            raise ValueError(
                f"new_rule_weight must be one of {NEW_RULE_WEIGHTS}, got {self.new_rule_weight!r}"
            )
        limit = self.weight_limit
        if not (isinstance(limit, int | float) and limit > 0 and not math.isnan(limit)):
            raise ValueError(f"weight_limit must be > 0 (inf for none), got {limit!r}")
        scale = self.experience_scale
        if not (isinstance(scale, int | float) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"experience_scale must be a finite number > 0, got {scale!r}")
        if not isinstance(self.adapt_q, bool):
            raise ValueError(f"adapt_q must be a bool, got {self.adapt_q!r}")
        if self.adapt_q and self.type_reducer != "q_factor":
            raise ValueError("adapt_q requires type_reducer='q_factor' (q is unused otherwise)")
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {self.kernel!r}")
        if self.kernel == "numba":
            from sot2_drake import fuzzy_kernel

            reason = fuzzy_kernel.unsupported_reason(self)
            if reason is not None:
                raise ValueError(f"kernel='numba' cannot be used: {reason}")

        # Derived constants for the hot path (read-only; pre-broadcast to full shapes because
        # same-shape NumPy operations are much cheaper than broadcasting ones on tiny arrays).
        b, r = int(self.batch), int(self.max_rules)
        pm = np.stack((dsig, -dsig))[:, None, :]  # ±Δσ for the (upper, lower) branches
        constants = {
            "theta": theta,
            "footprint": dsig,
            "floor": np.ascontiguousarray(np.broadcast_to(floor, (b, r, d))),
            "pm": np.ascontiguousarray(np.broadcast_to(pm, (b, 2, r, d))),
            "no_change": np.zeros(b, dtype=np.int8),
        }
        for arr in constants.values():
            arr.flags.writeable = False
        self._cache.update(constants)
        self._cache["log_k_list"] = [math.nan] + [math.log(kk) for kk in range(1, r + 1)]
        self._cache["shape"] = (b, r, d)

    @property
    def footprint_vector(self) -> np.ndarray:
        """``Δσ`` as a ``(d,)`` array."""
        return self._cache["footprint"].copy()

    @property
    def initial_width_vector(self) -> np.ndarray:
        """``θ_M`` as a ``(d,)`` array."""
        return self._cache["theta"].copy()

    @property
    def width_floor(self) -> np.ndarray:
        """``(d,)`` lower bound ``Δσ + min_width_margin·θ_M`` applied to ``σ`` after updates."""
        return self._cache["floor"][0, 0].copy()

    def new_bank(self) -> RuleBank:
        """An empty bank of the configured shape (inactive widths = ``θ_M``, q = ``self.q``)."""
        return RuleBank.empty(
            self.batch,
            self.max_rules,
            self.n_inputs,
            self.n_outputs,
            self.q,
            self._cache["theta"],
        )


# --------------------------------------------------------------------------------------------
# Forward pass: (27)-(30)
# --------------------------------------------------------------------------------------------


def memberships(
    x: np.ndarray, centers: np.ndarray, widths: np.ndarray, footprint: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (27): lower and upper Gaussian memberships ``(μ_ij, μ̄_ij)``, each ``(B, R, d)``.

    ``μ̄ = exp(-½(x-c)²/(σ+Δσ)²)``, ``μ = exp(-½(x-c)²/(σ-Δσ)²)``; requires ``σ > Δσ``.
    """
    x = np.asarray(x, dtype=float)
    d2 = (x[:, None, :] - centers) ** 2
    dsig = np.asarray(footprint, dtype=float)
    upper = np.exp(-0.5 * d2 / (widths + dsig) ** 2)
    lower = np.exp(-0.5 * d2 / (widths - dsig) ** 2)
    return lower, upper


@dataclass(frozen=True, eq=False)
class RuleFiring:
    """Eq. (28) firing of every rule, all arrays ``(B, R)``; inactive rules are 0.

    ``log_lower``/``log_upper`` are the unshifted ``ln f_j``/``ln f̄_j`` (``-inf`` for inactive
    rules); ``lower``/``upper`` are ``f``/``f̄`` rescaled by a common per-network factor
    ``exp(-shift)`` (``shift`` = the largest ``ln f̄``, so nothing underflows to 0/0);
    ``phi_lower``/``phi_upper`` are the normalised ``φ``/``φ̄``.
    """

    log_lower: np.ndarray
    log_upper: np.ndarray
    shift: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    phi_lower: np.ndarray
    phi_upper: np.ndarray


def _log_firing(
    x: np.ndarray, c: np.ndarray, s: np.ndarray, active: np.ndarray, pm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Log firing ``(B, 2, R)`` (branch 0 = upper, 1 = lower) plus reusable intermediates."""
    diff = x[:, None, :] - c  # (B, R, d)
    d2 = diff * diff
    sb = s[:, None] + pm  # (B, 2, R, d): σ+Δσ, σ-Δσ
    ninv = np.divide(-0.5, sb * sb)
    logf = np.where(active[:, None, :], np.vecdot(ninv, d2[:, None]), -np.inf)
    return logf, diff, d2, sb


def _check_shapes(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> None:
    b, r, d = params._cache["shape"]
    if bank.centers.shape != (b, r, d):
        raise ValueError(
            f"bank shape {bank.centers.shape} does not match params (batch, max_rules, "
            f"n_inputs) = {(b, r, d)}"
        )
    if x.shape != (b, d):
        raise ValueError(f"x must have shape {(b, d)}, got {x.shape}")


def rule_firing(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> RuleFiring:
    """Eq. (28): product t-norm firing ``f̄_j = ∏_i μ̄_ij``, ``f_j = ∏_i μ_ij`` and normalised
    ``φ̄ = f̄/Σf̄``, ``φ = f/Σf`` over active rules, computed in log space with a max shift."""
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    logf, _, _, _ = _log_firing(x, bank.centers, bank.widths, bank.active, params._cache["pm"])
    shift = logf[:, 0].max(axis=-1)
    shift = np.where(np.isfinite(shift), shift, 0.0)
    f = np.exp(logf - shift[:, None, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = logf.max(axis=-1, keepdims=True)
        fn = np.exp(logf - np.where(np.isfinite(mx), mx, 0.0))
        phi = fn / fn.sum(axis=-1, keepdims=True)
    return RuleFiring(
        log_lower=logf[:, 1],
        log_upper=logf[:, 0],
        shift=shift,
        lower=f[:, 1],
        upper=f[:, 0],
        phi_lower=phi[:, 1],
        phi_upper=phi[:, 0],
    )


def _km_core(
    fl: np.ndarray, fu: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact KM by enumerating the R+1 switch points of each output.

    ``fl, fu``: ``(..., R)``; ``w``: ``(..., R, m)``. Returns ``y_l, y_r`` ``(..., m)``, the
    per-rule "upper firing chosen" masks ``up_l, up_r`` ``(..., R, m)`` and the denominators
    ``den_l, den_r`` ``(..., m)`` of the active switch points.
    """
    r = w.shape[-2]
    order = np.argsort(w, axis=-2, kind="stable")
    ws = np.take_along_axis(w, order, axis=-2)
    fls = np.take_along_axis(np.broadcast_to(fl[..., None], w.shape), order, axis=-2)
    fus = np.take_along_axis(np.broadcast_to(fu[..., None], w.shape), order, axis=-2)
    zero = np.zeros(w.shape[:-2] + (1, w.shape[-1]))

    def prefix(a: np.ndarray) -> np.ndarray:  # [k] = Σ_{j<k} a_j, k = 0..R
        return np.concatenate((zero, np.cumsum(a, axis=-2)), axis=-2)

    def suffix(a: np.ndarray) -> np.ndarray:  # [k] = Σ_{j>=k} a_j, k = 0..R
        return np.concatenate((np.cumsum(a[..., ::-1, :], axis=-2)[..., ::-1, :], zero), axis=-2)

    fuw, flw = fus * ws, fls * ws
    # y_l: the k smallest consequents take the upper firing, the rest the lower one.
    num_l, den_l = prefix(fuw) + suffix(flw), prefix(fus) + suffix(fls)
    # y_r: the k smallest consequents take the lower firing, the rest the upper one.
    num_r, den_r = prefix(flw) + suffix(fuw), prefix(fls) + suffix(fus)
    ok_l, ok_r = den_l > 0, den_r > 0
    cand_l = np.where(ok_l, num_l / np.where(ok_l, den_l, 1.0), np.inf)
    cand_r = np.where(ok_r, num_r / np.where(ok_r, den_r, 1.0), -np.inf)
    kl = np.argmin(cand_l, axis=-2)[..., None, :]
    kr = np.argmax(cand_r, axis=-2)[..., None, :]
    y_l = np.take_along_axis(cand_l, kl, axis=-2)[..., 0, :]
    y_r = np.take_along_axis(cand_r, kr, axis=-2)[..., 0, :]
    dl = np.take_along_axis(den_l, kl, axis=-2)[..., 0, :]
    dr = np.take_along_axis(den_r, kr, axis=-2)[..., 0, :]
    empty = dl <= 0
    y_l = np.where(empty, np.nan, y_l)
    y_r = np.where(empty, np.nan, y_r)
    pos = np.arange(r)[:, None]
    up_l = np.empty(w.shape, dtype=bool)
    up_r = np.empty(w.shape, dtype=bool)
    np.put_along_axis(up_l, order, pos < kl, axis=-2)
    np.put_along_axis(up_r, order, pos >= kr, axis=-2)
    return y_l, y_r, up_l, up_r, dl, dr


def karnik_mendel_interval(
    f_lower: np.ndarray, f_upper: np.ndarray, consequents: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact Karnik-Mendel centroid interval ``[y_l, y_r]`` (the type reducer option of (29)).

    ``y_l = min`` and ``y_r = max`` of ``Σ_j θ_j ω_j / Σ_j θ_j`` over ``θ_j ∈ [f_j, f̄_j]``,
    found by sorting the consequents and enumerating all ``R+1`` switch points (exact).

    Args:
        f_lower: ``(..., R)`` lower firing levels ``f_j >= 0`` (unnormalised).
        f_upper: ``(..., R)`` upper firing levels ``f̄_j >= f_j``.
        consequents: ``(..., R, m)`` rule consequents, or ``(..., R)`` for a single output.

    Returns:
        ``(y_l, y_r)``, each ``(..., m)`` (or ``(...)`` for single-output consequents); NaN
        where every firing level is zero.
    """
    fl = np.asarray(f_lower, dtype=float)
    fu = np.asarray(f_upper, dtype=float)
    w = np.asarray(consequents, dtype=float)
    single = w.ndim == fl.ndim
    if single:
        w = w[..., None]
    fl, fu = np.broadcast_arrays(fl, fu)
    y_l, y_r, _, _, _, _ = _km_core(fl, fu, w)
    if single:
        return y_l[..., 0], y_r[..., 0]
    return y_l, y_r


class _Forward(NamedTuple):
    """Everything the gradient step needs from one forward pass."""

    logf: np.ndarray  # (B, 2, R)
    diff: np.ndarray  # (B, R, d)
    d2: np.ndarray  # (B, R, d)
    sb: np.ndarray  # (B, 2, R, d)
    f: np.ndarray  # (B, 2, R) shifted firing
    psi: np.ndarray  # (B, R) or (B, R, m) type-reduced activation
    y: np.ndarray  # (B, m)
    coef: np.ndarray | None  # q-factor: (B, 2) = ((1-q)/S̄, q/S); nie_tan: (B,) = 1/S
    km: tuple[np.ndarray, ...] | None  # KM internals


_ONE_ZERO = np.array([1.0, 0.0])
# Below this, a firing sum could lose precision (subnormal numbers): then apply the max shift.
_TINY_SUM = 1e-250


def _q_weights(q: np.ndarray, cache: dict[str, Any]) -> np.ndarray:
    """``(B, 2)`` read-only ``(1-q, q)``; the last one is cached (q rarely changes)."""
    key = q.tolist()
    last = cache.get("q_weights")
    if last is not None and last[0] == key:
        return last[1]
    qw = np.abs(q[:, None] - _ONE_ZERO)
    qw.flags.writeable = False
    cache["q_weights"] = (key, qw)
    return qw


def _shifted_exp(logf: np.ndarray, common: bool) -> np.ndarray:
    """``exp(logf - max)``: per branch, or ``common`` (the upper branch's max) for both."""
    mx = logf[:, :1] if common else logf
    mx = mx.max(axis=-1, keepdims=True)
    return np.exp(logf - np.where(np.isfinite(mx), mx, 0.0))


def _safe_reciprocal(a: np.ndarray) -> np.ndarray:
    return np.divide(1.0, a, out=np.zeros_like(a), where=a > 0)


def _forward(
    c: np.ndarray,
    s: np.ndarray,
    w: np.ndarray,
    active: np.ndarray,
    q: np.ndarray,
    x: np.ndarray,
    params: FuzzyParameters,
) -> _Forward:
    """Eqs. (27)-(30) on raw arrays. Every exponent is <= 0, so the unshifted ``exp`` cannot
    overflow; the softmax-style max shift is applied whenever a firing sum is small enough to
    lose precision (far-away inputs), which gives the same result to round-off otherwise. A
    network without any active rule outputs 0."""
    cache = params._cache
    logf, diff, d2, sb = _log_firing(x, c, s, active, cache["pm"])
    reducer = params.type_reducer
    f = np.exp(logf)
    if reducer == "q_factor":
        # Each branch is normalised on its own (and, if needed, shifted on its own).
        ssum = f.sum(axis=-1)  # (B, 2)
        if min(ssum.ravel().tolist()) >= _TINY_SUM:
            coef = _q_weights(q, cache) / ssum  # ((1-q)/S̄, q/S)
        else:
            f = _shifted_exp(logf, common=False)
            coef = _q_weights(q, cache) * _safe_reciprocal(f.sum(axis=-1))
        psi = np.vecmat(coef, f)  # (1-q)φ̄ + qφ
        y = np.vecmat(psi, w)
        return _Forward(logf, diff, d2, sb, f, psi, y, coef, None)
    # Nie-Tan and KM combine both branches: one common shift (the upper maximum).
    if min(f[:, 0].sum(axis=-1).tolist()) < _TINY_SUM:
        f = _shifted_exp(logf, common=True)
    if reducer == "nie_tan":
        fs = f[:, 0] + f[:, 1]
        inv_s = _safe_reciprocal(fs.sum(axis=-1))
        psi = fs * inv_s[:, None]
        y = np.vecmat(psi, w)
        return _Forward(logf, diff, d2, sb, f, psi, y, inv_s, None)
    km = _km_core(f[:, 1], f[:, 0], w)
    y_l, y_r, up_l, up_r, dl, dr = km
    fu, fl = f[:, 0, :, None], f[:, 1, :, None]
    theta_l = np.where(up_l, fu, fl)
    theta_r = np.where(up_r, fu, fl)
    inv_l, inv_r = _safe_reciprocal(dl)[:, None, :], _safe_reciprocal(dr)[:, None, :]
    psi = 0.5 * (theta_l * inv_l + theta_r * inv_r)  # (B, R, m)
    y = np.where(np.isfinite(y_l), 0.5 * (y_l + y_r), 0.0)
    return _Forward(logf, diff, d2, sb, f, psi, y, None, km)


def type_reduce(
    f_lower: np.ndarray,
    f_upper: np.ndarray,
    weights: np.ndarray,
    q: float | np.ndarray = 0.5,
    reducer: str = "q_factor",
) -> np.ndarray:
    """Eqs. (29)-(30): type-reduced output ``(B, m)`` from unnormalised firing ``(B, R)``.

    ``"q_factor"``: ``y = (1-q) Σ ω φ̄ + q Σ ω φ``; ``"nie_tan"``:
    ``y = Σ ω (f̄+f) / Σ (f̄+f)``; ``"karnik_mendel"``: ``(y_l + y_r)/2``.
    """
    fl = np.asarray(f_lower, dtype=float)
    fu = np.asarray(f_upper, dtype=float)
    w = np.asarray(weights, dtype=float)
    if reducer == "q_factor":
        qv = np.broadcast_to(np.asarray(q, dtype=float), fl.shape[:-1])[..., None]
        y_up = np.vecmat(fu / fu.sum(axis=-1, keepdims=True), w)
        y_lo = np.vecmat(fl / fl.sum(axis=-1, keepdims=True), w)
        return (1.0 - qv) * y_up + qv * y_lo
    if reducer == "nie_tan":
        fs = fu + fl
        return np.vecmat(fs / fs.sum(axis=-1, keepdims=True), w)
    if reducer == "karnik_mendel":
        y_l, y_r = karnik_mendel_interval(fl, fu, w)
        return 0.5 * (y_l + y_r)
    raise ValueError(f"reducer must be one of {TYPE_REDUCERS}, got {reducer!r}")


def network_output(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """Eqs. (27)-(30): the network output ``y(t)``, ``(B, m)``, for the bank as it is."""
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    kernel_step = params._cache.get("kernel_step", _UNRESOLVED)
    if kernel_step is _UNRESOLVED:
        kernel_step = _resolve_kernel(params)
    if kernel_step is not None:  # the compiled forward pass, the same arithmetic
        from sot2_drake import fuzzy_kernel

        return fuzzy_kernel._output_checked(bank, x, params)
    return _forward(
        bank.centers, bank.widths, bank.weights, bank.active, bank.q, x, params
    ).y.copy()


def activations(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> np.ndarray:
    """Type-reduced activation ``φ_j(x)`` of each rule, ``(B, R)`` (0 for inactive rules).

    q-factor ``(1-q)φ̄_j + qφ_j`` (the ``φ_j`` of (36)-(38)); Nie-Tan ``(f̄_j+f_j)/Σ(f̄+f)``;
    Karnik-Mendel: the switch-point activation averaged over outputs.
    """
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    fw = _forward(bank.centers, bank.widths, bank.weights, bank.active, bank.q, x, params)
    psi = fw.psi if fw.psi.ndim == 2 else fw.psi.mean(axis=-1)
    return np.where(bank.active, psi, 0.0)


# --------------------------------------------------------------------------------------------
# Structure learning: (31)-(33)
# --------------------------------------------------------------------------------------------


def _guard_cycles(cycles: float) -> float:
    return float(cycles) if cycles > 2 else 2.0


def estimation_error(num_rules: np.ndarray | int, cycles: float) -> np.ndarray:
    """Eq. (31): ``ρ1 = (K ln²T_g - ln K) / T_g`` with ``T_g`` guarded to ``>= 2``.

    NaN where ``K = 0``.
    """
    k = np.asarray(num_rules, dtype=float)
    tg = _guard_cycles(cycles)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_k = np.where(k > 0, np.log(np.where(k > 0, k, 1.0)), np.nan)
    return (k * math.log(tg) ** 2 - log_k) / tg


def experience_error(e: np.ndarray) -> np.ndarray:
    """Eq. (32): ``ρ2 = ½ eᵀe`` over the last axis (each network's own outputs)."""
    e = np.asarray(e, dtype=float)
    return 0.5 * np.vecdot(e, e)


def rule_index(
    num_rules: np.ndarray | int,
    cycles: float,
    rho2: np.ndarray | float,
    index: str | IndexFunction = "ratio",
    epsilon: float = 1e-12,
) -> np.ndarray:
    """Eq. (33), the rule increase/decrease index ``k_d`` (NaN where ``K = 0``).

    ``"ratio"`` (default reading): ``k_d = ρ1 / (ρ1 + ρ2 + ε) ∈ [0, 1)``;
    ``"literal"``: ``k_d = (K-1)² ln²T_g / (2 K T_g)``; a callable gets
    ``(num_rules, T_g, ρ2)`` with ``T_g`` guarded to ``>= 2``.
    """
    k = np.asarray(num_rules, dtype=float)
    tg = _guard_cycles(cycles)
    rho2 = np.asarray(rho2, dtype=float)
    if callable(index):
        kd = np.asarray(index(np.asarray(num_rules), tg, rho2), dtype=float)
        shape = np.broadcast_shapes(k.shape, rho2.shape)
        return np.where(k > 0, np.broadcast_to(kd, shape), np.nan)
    if index == "ratio":
        rho1 = estimation_error(k, tg)
        return rho1 / (rho1 + rho2 + epsilon)
    if index == "literal":
        with np.errstate(divide="ignore", invalid="ignore"):
            kd = (k - 1.0) ** 2 * math.log(tg) ** 2 / (2.0 * k * tg)
        return np.where(k > 0, kd, np.nan)
    raise ValueError(f"index must be one of {INDEX_READINGS} or a callable, got {index!r}")


# --------------------------------------------------------------------------------------------
# Gradients: (37)-(38)
# --------------------------------------------------------------------------------------------


def _log_sensitivities(fw: _Forward, w: np.ndarray) -> np.ndarray:
    """``G[b, k, j, υ] = ∂y_υ / ∂ ln f^k_j`` (k = 0 upper, 1 lower), shape ``(B, 2, R, m)``."""
    f = fw.f
    if fw.km is not None:
        y_l, y_r, up_l, up_r, dl, dr = fw.km
        a_l = (w - y_l[:, None, :]) / dl[:, None, :]  # (B, R, m)
        a_r = (w - y_r[:, None, :]) / dr[:, None, :]
        fu, fl = f[:, 0, :, None], f[:, 1, :, None]
        g_up = 0.5 * fu * (np.where(up_l, a_l, 0.0) + np.where(up_r, a_r, 0.0))
        g_lo = 0.5 * fl * (np.where(up_l, 0.0, a_l) + np.where(up_r, 0.0, a_r))
        return np.stack((g_up, g_lo), axis=1)
    if fw.coef is not None and fw.coef.ndim == 2:  # q-factor
        wphi = fw.coef[:, :, None] * f  # ((1-q)φ̄, qφ)  (B, 2, R)
        phi = f / f.sum(axis=-1, keepdims=True)
        y_branch = phi @ w  # (ȳ, y̲)  (B, 2, m)
    else:  # Nie-Tan
        wphi = f * fw.coef[:, None, None]
        y_branch = np.broadcast_to(fw.y[:, None, :], (f.shape[0], 2, w.shape[-1]))
    return wphi[..., None] * (w[:, None] - y_branch[:, :, None, :])


@dataclass(frozen=True, eq=False)
class OutputGradients:
    """Exact derivatives of the network output ``y_υ`` (:func:`output_gradients`).

    Attributes:
        centers: ``(B, m, R, d)`` ``∂y_υ/∂c_ij``.
        widths: ``(B, m, R, d)`` ``∂y_υ/∂σ_ij``.
        weights: ``(B, m, R, m)`` ``∂y_υ/∂ω_jκ`` (zero unless ``κ = υ``).
        q: ``(B, m)`` ``∂y_υ/∂q`` (zero unless the reducer is the q-factor).
    """

    centers: np.ndarray
    widths: np.ndarray
    weights: np.ndarray
    q: np.ndarray


def output_gradients(bank: RuleBank, x: np.ndarray, params: FuzzyParameters) -> OutputGradients:
    """Exact ``∂y/∂c``, ``∂y/∂σ``, ``∂y/∂ω``, ``∂y/∂q`` of eqs. (27)-(30), through the
    normalisation (the full Jacobian the paper's (38) approximates by its diagonal term).

    With ``G^k_jυ = ∂y_υ/∂ln f^k_j`` (k = upper, lower): ``∂y_υ/∂c_ij = Σ_k G^k_jυ
    (x_i-c_ij)/s^k_ij²`` and ``∂y_υ/∂σ_ij = Σ_k G^k_jυ (x_i-c_ij)²/s^k_ij³`` with
    ``s^k = σ ± Δσ``; ``∂y_υ/∂ω_jκ = δ_υκ φ_jυ``. For Karnik-Mendel the derivative is taken
    at the active switch points. Inactive rules get zeros.
    """
    x = np.asarray(x, dtype=float)
    _check_shapes(bank, x, params)
    w, act = bank.weights, bank.active
    fw = _forward(bank.centers, bank.widths, w, act, bank.q, x, params)
    g = _log_sensitivities(fw, w)  # (B, 2, R, m)
    inv2 = 1.0 / (fw.sb * fw.sb)  # (B, 2, R, d)
    mask = act[:, None, :, None]
    d_c = np.einsum("bkjv,bkji->bvji", g, inv2) * fw.diff[:, None]
    d_s = np.einsum("bkjv,bkji->bvji", g, inv2 / fw.sb) * fw.d2[:, None]
    d_c = np.where(mask, d_c, 0.0)
    d_s = np.where(mask, d_s, 0.0)
    b, r, m = w.shape
    psi = fw.psi if fw.psi.ndim == 3 else np.broadcast_to(fw.psi[:, :, None], (b, r, m))
    eye = np.eye(m)
    d_w = psi.transpose(0, 2, 1)[:, :, :, None] * eye[None, :, None, :]
    d_w = np.where(act[:, None, :, None], d_w, 0.0)
    if params.type_reducer == "q_factor":
        phi = fw.f / fw.f.sum(axis=-1, keepdims=True)
        y_branch = phi @ w
        d_q = y_branch[:, 1] - y_branch[:, 0]
    else:
        d_q = np.zeros((b, m))
    return OutputGradients(centers=d_c, widths=d_s, weights=d_w, q=d_q)


# --------------------------------------------------------------------------------------------
# One control cycle
# --------------------------------------------------------------------------------------------


class StepResult(NamedTuple):
    """Result of one control cycle.

    Attributes:
        bank: the updated bank (a new object; the input bank is left untouched).
        y: ``(B, m)`` compensation output of this cycle (post-structure, pre-gradient).
        k_d: ``(B,)`` rule index of eq. (33) (NaN where the network had no rule).
        change: ``(B,)`` int8: -1 pruned, 0 none, +1 grew (also +1 for a replacement).
    """

    bank: RuleBank
    y: np.ndarray
    k_d: np.ndarray
    change: np.ndarray


def _remove_rows(
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    rows: np.ndarray,
    victims: np.ndarray,
    theta: np.ndarray,
) -> None:
    """In place: drop rule ``victims[i]`` of network ``rows[i]``, shifting later rules down."""
    c, s, w, act = arrays
    r = act.shape[1]
    idx = np.arange(r)[None, :]
    src = np.minimum(idx + (idx >= victims[:, None]), r - 1)  # (n, R)
    sel = rows[:, None]
    c[rows] = c[sel, src]
    s[rows] = s[sel, src]
    w[rows] = w[sel, src]
    act[rows] = act[sel, src]
    c[rows, r - 1] = 0.0
    s[rows, r - 1] = theta
    w[rows, r - 1] = 0.0
    act[rows, r - 1] = False


def _restructure(
    bank: RuleBank,
    x: np.ndarray,
    e: np.ndarray,
    k: np.ndarray,
    kd: np.ndarray,
    params: FuzzyParameters,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (34)-(36): at most one structural change per network (copies the arrays)."""
    c, s, w, act = bank.centers.copy(), bank.widths.copy(), bank.weights.copy(), bank.active.copy()
    r = act.shape[1]
    theta = params._cache["theta"]
    s[~act] = theta  # inactive rows hold the preset width (RuleBank.empty may have used 1.0)
    with np.errstate(invalid="ignore"):
        grow = (k == 0) | (kd < params.alpha_grow)
        prune = ~grow & (kd > params.alpha_prune) & (k > 1)
    full = grow & (k >= r)
    if params.at_capacity == "skip":
        grow &= ~full
        replace = np.zeros_like(full)
    else:
        replace = full
    change = grow.astype(np.int8) - prune.astype(np.int8)
    remove = prune | replace
    if remove.any():
        psi = _forward(c, s, w, act, bank.q, x, params).psi  # the pre-change activations
        if psi.ndim == 3:
            psi = psi.mean(axis=-1)
        victims = np.argmin(np.where(act, psi, np.inf), axis=1)
        rows = np.flatnonzero(remove)
        _remove_rows((c, s, w, act), rows, victims[rows], theta)
    if grow.any():
        rows = np.flatnonzero(grow)
        slot = np.argmin(act[rows], axis=1)  # first free slot (= K when compacted)
        if params.new_rule_width == "newest":
            has = act[rows].any(axis=1)
            newest = r - 1 - np.argmax(act[rows, ::-1], axis=1)
            width = np.where(has[:, None], s[rows, newest], theta)
        else:
            width = theta
        weight = e[rows]
        if params.new_rule_weight == "output_plus_error":
            had_rules = act[rows].any(axis=1)
            current = _forward(c, s, w, act, bank.q, x, params).y[rows]
            weight = weight + np.where(had_rules[:, None], current, 0.0)
        c[rows, slot] = x[rows]
        s[rows, slot] = width
        w[rows, slot] = weight
        act[rows, slot] = True
    return c, s, w, act, change


def _resolve_kernel(params: FuzzyParameters) -> Callable[..., StepResult] | None:
    """The compiled kernel's step for ``params`` (``None``: the NumPy path), cached."""
    impl = None
    if params.kernel != "numpy":
        from sot2_drake import fuzzy_kernel

        if fuzzy_kernel.unsupported_reason(params) is None:
            impl = fuzzy_kernel._step_checked
    params._cache["kernel_step"] = impl
    return impl


_UNRESOLVED = object()


def step(bank: RuleBank, x: np.ndarray, e: np.ndarray, params: FuzzyParameters) -> StepResult:
    """One control cycle of the self-organizing network (SPEC section 3, Fig. 4).

    1. ``ρ2`` (32) and ``k_d`` (33) from the current bank; 2. at most one structural change per
    network: create the first rule if ``K = 0``; grow if ``k_d < α1`` ((34)-(35): ``c = x(t)``,
    ``σ = θ_M`` (or the newest rule's widths), ``ω = e(t)``); prune the least active rule if
    ``k_d > α2`` ((36), never below one rule); 3. the output ``y`` (27)-(30) with the
    post-structure parameters; 4. one gradient step (37)-(38) (feedback-error learning,
    ``∂e/∂y ≈ -I``), then ``σ`` is clamped to ``>= Δσ + margin·θ_M``; 5. ``cycle += 1``.

    Args:
        bank: current rule bank (not modified).
        x: ``(B, d)`` network inputs.
        e: ``(B, m)`` tracking errors (the teaching signal and the new rules' consequents).
        params: configuration. ``params.kernel`` selects the implementation: this NumPy code
            (the reference) or the compiled kernel of :mod:`sot2_drake.fuzzy_kernel`.
    """
    x = np.asarray(x, dtype=float)
    e = np.asarray(e, dtype=float)
    cache = params._cache
    b, r, d = cache["shape"]
    if (
        bank.centers.shape != cache["shape"]
        or x.shape != (b, d)
        or e.shape != bank.q.shape + (params.n_outputs,)
    ):
        _check_shapes(bank, x, params)
        raise ValueError(f"e must have shape {(b, params.n_outputs)}, got {e.shape}")
    kernel_step = cache.get("kernel_step", _UNRESOLVED)
    if kernel_step is _UNRESOLVED:
        kernel_step = _resolve_kernel(params)
    if kernel_step is not None:  # the compiled kernel (sot2_drake.fuzzy_kernel), same result
        return kernel_step(bank, x, e, params)
    act = bank.active
    cycle = bank.cycle
    tg = float(cycle) if cycle > 2 else 2.0
    # Eqs. (31)-(33) and the structural decision, on Python scalars per network (for small B
    # this is several times faster than NumPy; `rule_index` is the vectorized equivalent).
    k_list = [row.count(True) for row in act.tolist()]
    ee = np.vecdot(e, e)
    if params.experience_scale != 1.0:
        ee = ee / (params.experience_scale * params.experience_scale)
    ee = ee.tolist()
    index = params.index
    if index == "ratio":
        l2 = math.log(tg) ** 2
        log_k = cache["log_k_list"]
        half_tg, eps_tg = 0.5 * tg, tg * params.epsilon
        kd_list = [
            (a := kk * l2 - log_k[kk]) / (a + half_tg * ee_b + eps_tg) if kk else math.nan
            for kk, ee_b in zip(k_list, ee)  # noqa: B905 (lengths equal by construction)
        ]
    elif index == "literal":
        c2 = math.log(tg) ** 2 / (2.0 * tg)
        kd_list = [(kk - 1) ** 2 * c2 / kk if kk else math.nan for kk in k_list]
    else:
        kd_list = rule_index(
            np.array(k_list), tg, 0.5 * np.array(ee), index, params.epsilon
        ).tolist()
    kd = np.array(kd_list)
    a1, a2 = params.alpha_grow, params.alpha_prune
    r_grow = r if params.at_capacity == "skip" else r + 1  # growth possible while K < r_grow
    restructure = any(
        kk == 0 or (v < a1 and kk < r_grow) or (v > a2 and kk > 1)
        for kk, v in zip(k_list, kd_list)  # noqa: B905
    )
    if restructure:
        c, s, w, act, change = _restructure(bank, x, e, np.array(k_list), kd, params)
    else:
        c, s, w, act = bank.centers, bank.widths, bank.weights, act.copy()
        change = cache["no_change"]
    q = bank.q
    fw = _forward(c, s, w, act, q, x, params)

    # (37)-(38): one gradient step, Δθ = η (∂y/∂θ)ᵀ e.
    psi, diff = fw.psi, fw.diff
    eta_c, eta_s = params.eta_center, params.eta_width
    if params.gradient == "paper":
        h = psi - psi * psi  # φ(1-φ)
        if psi.ndim == 2:
            g = np.matvec(w, e) * h  # Σ_υ ω_jυ e_υ φ_j(1-φ_j)
        else:
            g = np.vecdot(w * h, e[:, None, :])
        r_ = diff / s  # (x-c)/σ
        gu = (r_ / s) * g[:, :, None]  # g (x-c)/σ²
        c_new = c + eta_c * gu
        s_new = s + (eta_s * gu) * r_
    else:
        sens = _log_sensitivities(fw, w)
        ge = np.vecdot(sens, e[:, None, None, :])  # (B, 2, R): Σ_υ G e_υ
        inv2 = np.divide(ge[..., None], fw.sb * fw.sb)  # (B, 2, R, d)
        p_c = inv2.sum(axis=1)
        p_s = (inv2 / fw.sb).sum(axis=1)
        mask = act[:, :, None]
        c_new = c + np.where(mask, (eta_c * p_c) * diff, 0.0)
        s_new = s + np.where(mask, (eta_s * p_s) * fw.d2, 0.0)
    np.maximum(s_new, cache["floor"], out=s_new)
    eta_w = params.eta_weight
    if psi.ndim == 2:
        w_new = w + psi[:, :, None] * (eta_w * e)[:, None, :]
    else:
        w_new = w + psi * (eta_w * e)[:, None, :]
    if params.weight_limit != math.inf:
        np.clip(w_new, -params.weight_limit, params.weight_limit, out=w_new)
    if params.adapt_q:
        phi = fw.f / fw.f.sum(axis=-1, keepdims=True)
        y_branch = phi @ w
        dq = np.vecdot(y_branch[:, 1] - y_branch[:, 0], e)
        q = np.clip(q + params.eta_q * dq, 0.0, 1.0)
    else:
        q = q.copy()
    return StepResult(RuleBank(c_new, s_new, w_new, act, q, cycle + 1), fw.y, kd, change)
