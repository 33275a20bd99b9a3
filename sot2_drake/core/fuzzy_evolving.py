"""The self-evolving cycle, eqs. (31)-(38) and beyond: the one cycle of every compensator.

The paper's cycle (Fig. 4) grows and prunes on the index k_d of (31)-(33) and learns from the
tracking error e (38). This cycle keeps the paper's inference (27)-(30)
(:func:`sot2_drake.core.fuzzy.forward_pass`) and generalises the rest, each part an option of
:class:`EvolvingParameters` (the paper's own choice is the first of each):

* **teaching signal** σ: whatever the caller passes — e as printed in (38), or the sliding
  variable s = Λe + ė of the Lyapunov-based adaptive fuzzy SMC laws (with V = ½sᵀHs +
  ½ tr(W̃ᵀW̃)/η the weight law Ẇ = η φ sᵀ cancels the cross term; Wang 1994, Lewis et al. 1996);
* **consequents**: constant (the paper's ω_j) or linear in regressors ξ (TSK, Takagi–Sugeno):
  rule j's consequent is c_j = W_j ξ̃ with ξ̃ = [1, ξ], W_j ∈ R^{m×P}; the bank stores W as
  ``(B, R, P·m)`` (P-major), so :class:`~sot2_drake.core.fuzzy_types.RuleBank` is unchanged;
* **the weight step** ΔW_j = η φ_j ξ̃ σᵀ (``weight_rate="firing"``), or η/Σ_k φ_k² times it
  (``"normalized"``: the bank adapts along the current input as fast as one rule); with
  ``weight_sharing`` β every active rule takes η (β + (1 − β) φ_j) ξ̃ σᵀ instead: a W shared
  by all rules at βη (the one-rule net's W at β = 1) plus each rule's own at (1 − β)η;
* **growth** ``"index"`` (k_d < α1, the paper's (34)) or ``"novelty"``: a rule is added when the
  best upper firing strength max_j f̄_j(x) of the current input is below ``novelty_threshold``
  (SEIT2FNN, Juang & Tsao 2008; SOFNN, Leng et al. 2004); its centre is x, its widths the preset
  θ_M, or with ``width_overlap`` κ > 0 from its neighbours: θ = θ_M · min(1, κ·δ) with δ the
  distance from x to the nearest rule's centre in units of θ_M, ‖(x − c_j)/θ_M‖ (SEIT2FNN's
  overlap rule, bounded by the preset; never below the width floor);
* **pruning** ``"index"`` (k_d > α2, the least active rule now, (36)), ``"activity"`` (a rule
  whose activation averaged over ``activity_window`` cycles, ā_j ← ā_j + (φ_j − ā_j)/W, falls
  below ``prune_threshold``; a new rule starts at ā = 1/K) or ``"none"``; never below one rule;
* **a new rule's consequent**: ``"error"`` (W_new = [σ, 0, …], (35)), ``"output_plus_error"``
  (the network's local consequent Σ_j φ_j W_j at x plus σ) or ``"output"`` (the local
  consequent alone: the new rule does not erase what the others learnt there);
* **bounded learning**: leakage (σ-modification, W ← W − ``leakage``·W each cycle, or
  e-modification, W ← W − ``leakage``·‖σ‖·W, Narendra & Annaswamy 1987), a
  projection |W_{j,p,υ}| ≤ L_υ / ξ_scale,p with L the per-output ``weight_limit`` (with TSK
  consequents the output itself is also clipped to ±L), a dead zone (no adaptation while
  max|σ| < ``dead_zone``), and ``frozen`` (no adaptation and no structural change, e.g.
  while the actuation saturates).

With growth and pruning ``"index"``, constant consequents, no leakage or dead zone and an
infinite-or-scalar limit, one cycle is the paper's cycle (31)-(38) exactly (tested against a
NumPy transcription of the paper's equations, ``tests/paper_cycle_oracle.py``). The centre and
width step is the paper form of (38) with the rule consequents c_j in place of ω_j.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from sot2_drake.core import fuzzy_evolving_kernel
from sot2_drake.core.fuzzy import forward_pass
from sot2_drake.core.fuzzy_composite import (
    RESIDUAL_LEARNING,
    RESIDUAL_REGRESSORS,
    CompositeSample,
    composite_update,
    fit_order,
    global_slots,
    new_covariance,
)
from sot2_drake.core.fuzzy_types import (
    INDEX_READINGS,
    FuzzyParameters,
    IndexFunction,
    PackedEvolvingResult,
    RuleBank,
)

__all__ = ["GROWTH", "PRUNING", "EVOLVING_NEW_RULE_WEIGHTS", "EvolvingParameters",
           "EvolvingResult", "PackedEvolvingResult", "estimation_error", "evolving_step",
           "evolving_step_packed", "experience_error", "rule_index"]

GROWTH = ("index", "novelty")
WEIGHT_RATES = ("firing", "normalized")
LEAKAGE_MODIFICATIONS = ("sigma", "e", "e_per_output")
PRUNING = ("index", "activity", "none")
EVOLVING_NEW_RULE_WEIGHTS = ("error", "output_plus_error", "output")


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
    ``(num_rules, T_g, ρ2)`` with ``T_g`` guarded to ``>= 2``. ``T_g`` is the number of control
    cycles completed before the current one (``bank.cycle``).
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


@dataclass(frozen=True, kw_only=True, eq=False)
class EvolvingParameters:
    """The self-evolving cycle's options on top of the inference settings in ``base``.

    Attributes:
        base: inference and the paper's options (widths, footprint, reducer, q, capacity,
            α1/α2, rates η_c/η_θ/η_ω, ``at_capacity``, ``new_rule_width``, ``epsilon``,
            ``experience_scale`` for the index). ``base.weight_limit`` is ignored here.
        n_regressors: P, the consequent terms including the constant (1 = constant
            consequents, the paper).
        regressor_scale: ``(P-1,)`` typical magnitude of each regressor (scales its weight
            bound); ones by default.
        growth, pruning: see the module docstring.
        novelty_threshold: grow when the best upper firing is below this, in (0, 1).
        activity_window: W (cycles) of the activation average; ``prune_threshold``: prune below.
        new_rule_weight: see the module docstring.
        leakage: σ-modification per cycle, in [0, 1).
        weight_limit: L, per output ``(m,)`` or scalar, > 0 (inf for none).
        dead_zone: no adaptation while max|σ| < dead_zone (same unit as σ).
        residual_learning, forgetting, initial_covariance: the composite fit
            (:mod:`~sot2_drake.core.fuzzy_composite`), its λ and p0;
            ``global_forgetting``: λ_0 of its global part (``"global_local_rls"``,
            ``"local_global_rls"``).
        width_overlap: κ of a new rule's widths from its nearest neighbour (0: θ_M).
        weight_sharing: β in [0, 1]: every active rule's W takes η (β + (1 − β) φ_j) ξ̃ σ, i.e.
            a W shared by all rules learning at β η (the one-rule net's W at β = 1) plus the
            rules' own at (1 − β) η (new rules start from the local consequent, so the shared
            part stays shared with new_rule_weight "output").
        residual_regressors, residual_filter: how the controller forms the fit's samples
            (:class:`~sot2_drake.core.fuzzy_composite.ResidualSampler`: ``"reference"`` or
            ``"realized"`` regressors, the filter's τ in s); the cycle itself does not read them.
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
        if isinstance(p, bool) or not isinstance(p, int) or p < 1:
            raise ValueError(f"n_regressors must be an integer >= 1, got {p!r}")
        scale = np.ones(p - 1) if self.regressor_scale is None else np.asarray(
            self.regressor_scale, dtype=float).reshape(-1)
        if scale.shape != (p - 1,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise ValueError(f"regressor_scale must be {p - 1} finite numbers > 0, got {scale}")
        for name, options in (("growth", GROWTH), ("pruning", PRUNING),
                              ("new_rule_weight", EVOLVING_NEW_RULE_WEIGHTS),
                              ("weight_rate", WEIGHT_RATES),
                              ("leakage_modification", LEAKAGE_MODIFICATIONS),
                              ("residual_learning", RESIDUAL_LEARNING),
                              ("residual_regressors", RESIDUAL_REGRESSORS)):
            if getattr(self, name) not in options:
                raise ValueError(f"{name} must be one of {options}, got {getattr(self, name)!r}")
        if not (0.0 < self.novelty_threshold < 1.0):
            raise ValueError(f"novelty_threshold must be in (0, 1), got {self.novelty_threshold}")
        window = self.activity_window
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"activity_window must be an integer >= 1, got {window!r}")
        if not (math.isfinite(self.prune_threshold) and 0.0 <= self.prune_threshold < 1.0):
            raise ValueError(f"prune_threshold must be in [0, 1), got {self.prune_threshold}")
        if not (math.isfinite(self.leakage) and 0.0 <= self.leakage < 1.0):
            raise ValueError(f"leakage must be in [0, 1), got {self.leakage}")
        if not (math.isfinite(self.dead_zone) and self.dead_zone >= 0.0):
            raise ValueError(f"dead_zone must be finite and >= 0, got {self.dead_zone}")
        if not (math.isfinite(self.forgetting) and 0.0 < self.forgetting <= 1.0):
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting}")
        if not (math.isfinite(self.global_forgetting) and 0.0 < self.global_forgetting <= 1.0):
            raise ValueError(f"global_forgetting must be in (0, 1], got {self.global_forgetting}")
        if not (math.isfinite(self.weight_sharing) and 0.0 <= self.weight_sharing <= 1.0):
            raise ValueError(f"weight_sharing must be in [0, 1], got {self.weight_sharing}")
        if not (math.isfinite(self.width_overlap) and self.width_overlap >= 0.0):
            raise ValueError(f"width_overlap must be finite and >= 0, got {self.width_overlap}")
        if self.width_overlap > 0.0 and base.new_rule_width != "preset":
            raise ValueError("width_overlap sets a new rule's widths from its neighbours: it "
                             "needs new_rule_width 'preset', not 'newest'")
        if not (math.isfinite(self.initial_covariance) and self.initial_covariance > 0.0):
            raise ValueError(f"initial_covariance must be finite and > 0, got "
                             f"{self.initial_covariance}")
        if not (math.isfinite(self.residual_filter) and self.residual_filter >= 0.0):
            raise ValueError(f"residual_filter must be finite and >= 0 (s), got "
                             f"{self.residual_filter}")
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

    def state_size(self) -> int:
        base = self.base
        return RuleBank.state_size(base.batch, base.max_rules, base.n_inputs, self.weight_width)

    @property
    def global_slots(self) -> int:
        """G: 1 with a global fit (``global_local_rls``, ``local_global_rls``: its slot after
        the R rules' in the covariances and fits), else 0."""
        return global_slots(self.residual_learning)

    def new_covariance(self) -> np.ndarray:
        """The covariances of an empty bank for ``residual_learning``: ``(B, R+G, P, P)``,
        each ``initial_covariance`` × I."""
        base = self.base
        one = new_covariance(self.n_regressors, self.initial_covariance)
        slots = base.max_rules + self.global_slots
        return np.broadcast_to(one, (base.batch, slots) + one.shape).copy()

    def new_fit(self) -> np.ndarray:
        """The fitted consequents of an empty bank: ``(B, R+G, P·m)`` zeros."""
        base = self.base
        return np.zeros((base.batch, base.max_rules + self.global_slots, self.weight_width))


class EvolvingResult(NamedTuple):
    """One cycle's result: the new bank and activity, the output, the index and the change."""

    bank: RuleBank
    activity: np.ndarray
    y: np.ndarray
    k_d: np.ndarray
    change: np.ndarray
    covariance: np.ndarray | None = None
    """``(B, R+G, P, P)`` with ``residual_learning`` (the composite sample's, updated)."""
    fit: np.ndarray | None = None
    """``(B, R+G, P·m)`` the fitted consequents with ``residual_learning`` (updated; the
    global fit in slot R with G = 1)."""


def _shaped(name: str, value: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``value`` as a float array of ``shape`` (``reshape`` semantics), or ValueError naming it."""
    arr = np.asarray(value, dtype=float)
    if arr.size != shape[0] * shape[1]:
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}")
    return arr.reshape(shape)


def _consequents(w: np.ndarray, xi_full: np.ndarray, p: int, m: int) -> np.ndarray:
    """c_j = W_j ξ̃ per network and rule: ``(B, R, m)`` from W ``(B, R, P·m)``, ξ̃ ``(B, P)``."""
    if p == 1:
        return w
    b, r, _ = w.shape
    return np.einsum("brpm,bp->brm", w.reshape(b, r, p, m), xi_full)


def _activations(psi: np.ndarray) -> np.ndarray:
    """φ_j per rule ``(B, R)`` (Karnik–Mendel: averaged over outputs, as pruning uses)."""
    return psi if psi.ndim == 2 else psi.mean(axis=-1)


def _delete(arrays: list[np.ndarray], row: int, victim: int, theta: np.ndarray,
            *extra: np.ndarray | None) -> None:
    """In place: drop rule ``victim`` of network ``row``, shifting later rules down (in the
    bank's arrays and in any ``extra`` per-rule array)."""
    c, s, w, act, activity = arrays
    for a in (c, s, w, act, activity) + tuple(e for e in extra if e is not None):
        a[row, victim:-1] = a[row, victim + 1:].copy()
    c[row, -1], s[row, -1], w[row, -1] = 0.0, theta, 0.0
    act[row, -1], activity[row, -1] = False, 0.0


def evolving_step(
    bank: RuleBank,
    activity: np.ndarray,
    x: np.ndarray,
    sigma: np.ndarray,
    xi: np.ndarray,
    params: EvolvingParameters,
    frozen: bool = False,
    composite: CompositeSample | None = None,
) -> EvolvingResult:
    """One control cycle: [residual fit], structure, output (post-structure, pre-learning),
    learning.

    Args:
        bank: the rule bank, weights ``(B, R, P·m)`` (not modified).
        activity: ``(B, R)`` activation averages (not modified).
        x: ``(B, d)`` antecedent inputs; sigma: ``(B, m)`` teaching signal (e or s);
        xi: ``(B, P-1)`` consequent regressors (ignored when P = 1).
        frozen: no adaptation and no structural change this cycle (the first rule is still
            created).
        composite: with ``residual_learning="local_rls"``, the rules' covariances and the
            residual sample of :mod:`~sot2_drake.core.fuzzy_composite` (fitted first, on the
            bank as it is, unless frozen); the result holds the updated covariances.
    """
    base = params.base
    cache = base._cache
    b, r, d = cache["shape"]
    m, p = base.n_outputs, params.n_regressors
    if bank.centers.shape != (b, r, d) or bank.weights.shape != (b, r, p * m):
        raise ValueError(f"bank shape {bank.centers.shape} (weights {bank.weights.shape}) does "
                         f"not match the parameters: {(b, r, d)} (weights {(b, r, p * m)})")
    x, sigma = _shaped("x", x, (b, d)), _shaped("sigma", sigma, (b, m))
    xi_full = np.ones((b, p))
    if p > 1:
        xi_full[:, 1:] = _shaped("xi", xi, (b, p - 1))
    theta = cache["theta"]
    c, s, w = bank.centers.copy(), bank.widths.copy(), bank.weights.copy()
    act = bank.active.copy()
    act_avg = np.asarray(activity, dtype=float).copy()
    s[~act] = theta
    k = act.sum(axis=1)
    cov = fit = cov_all = fit_all = None
    if params.residual_learning != "none":
        if composite is None:
            raise ValueError("residual_learning needs the composite sample (covariances)")
        slots = r + params.global_slots
        cov_all = np.array(composite.covariance, dtype=float).reshape(b, slots, p, p)
        fit_all = np.array(composite.fit, dtype=float).reshape(b, slots, p * m)
        cov, fit = cov_all[:, :r], fit_all[:, :r]  # the rules' (views)
        if composite.target is not None and not frozen and k.any():
            xs = np.asarray(composite.x, dtype=float).reshape(b, d)
            zs = np.ones((b, p))
            if p > 1:
                zs[:, 1:] = np.asarray(composite.xi, dtype=float).reshape(b, p - 1)
            scale_full = params._cache["scale_full"]
            at_sample = forward_pass(c, s, _consequents(w, zs, p, m), act, bank.q, xs, base)
            composite_update(fit_all, cov_all, act, _activations(at_sample.psi), zs / scale_full,
                             np.asarray(composite.target, dtype=float).reshape(b, m),
                             scale_full, params.forgetting, params.initial_covariance * p,
                             params.global_forgetting if params.global_slots else None,
                             fit_order(params.residual_learning))
    tg = float(bank.cycle) if bank.cycle > 2 else 2.0
    ee = np.einsum("bm,bm->b", sigma, sigma) / base.experience_scale ** 2
    with np.errstate(invalid="ignore"):
        kd = rule_index(k, tg, 0.5 * ee, base.index, base.epsilon)
    change = np.zeros(b, dtype=np.int8)

    fw = forward_pass(c, s, _consequents(w, xi_full, p, m), act, bank.q, x, base)  # the firing
    best = np.where(act, fw.logf[:, 0], -np.inf).max(axis=1)  # ln max_j f̄_j(x)
    psi_before = _activations(fw.psi)
    for row in range(b):
        kk = int(k[row])
        if kk == 0:
            grow, prune = True, False
        elif frozen:
            continue
        elif params.growth == "index":
            grow = kd[row] < base.alpha_grow
        else:
            grow = best[row] < math.log(params.novelty_threshold)
        if kk > 0:
            if grow:
                prune = False
            elif params.pruning == "index":
                prune = kd[row] > base.alpha_prune and kk > 1
            elif params.pruning == "activity":
                prune = kk > 1 and act_avg[row, :kk].min() < params.prune_threshold
            else:
                prune = False
        if grow and kk >= r:
            if base.at_capacity == "skip":
                continue
            prune = True  # replace the least active rule
        if prune:
            usage = act_avg[row] if params.pruning == "activity" else psi_before[row]
            victim = int(np.argmin(np.where(act[row], usage, np.inf)))
            _delete([c, s, w, act, act_avg], row, victim, theta, cov, fit)
            kk -= 1
            change[row] = -1
        if grow:
            slot = kk
            width = theta
            if base.new_rule_width == "newest" and kk > 0:
                width = s[row, kk - 1].copy()
            elif params.width_overlap > 0.0 and kk > 0:  # from the nearest neighbour
                near = (((x[row] - c[row, :kk]) / theta) ** 2).sum(axis=1).min()
                width = np.maximum(theta * min(1.0, params.width_overlap * math.sqrt(near)),
                                   cache["floor"][row, slot])
            new_weight = np.zeros(params.weight_width)
            local = None
            if kk > 0 and (params.new_rule_weight != "error" or fit is not None):
                # the network's local consequent at x, from the bank as it is after a removal
                local = forward_pass(c, s, _consequents(w, xi_full, p, m), act, bank.q, x, base)
            if params.new_rule_weight != "error" and local is not None:
                new_weight += (local.y[row] if p == 1
                               else _activations(local.psi)[row] @ w[row])
            if fit is not None:  # the fitted part starts from the local fit (zero at K = 0)
                fit[row, slot] = 0.0 if local is None else _activations(local.psi)[row] @ fit[row]
            if params.new_rule_weight != "output":
                new_weight[:m] += sigma[row]
            c[row, slot], s[row, slot], w[row, slot] = x[row], width, new_weight
            act[row, slot] = True
            act_avg[row, slot] = 1.0 / (kk + 1)
            if cov is not None:
                cov[row, slot] = new_covariance(p, params.initial_covariance)
            change[row] = 1

    if fit is None:
        values = _consequents(w, xi_full, p, m)
    else:  # (W_j + F_j [+ F_0]) ξ̃
        values = _consequents(w + fit + fit_all[:, r:].sum(axis=1, keepdims=True), xi_full, p,
                              m)
    fw = forward_pass(c, s, values, act, bank.q, x, base)
    y = fw.y.copy()
    limit = params._cache["limit"]
    if params._cache["bounded"] and p > 1:  # constant consequents: y is a mean of bounded ω
        np.clip(y, -limit, limit, out=y)
    psi = fw.psi
    phi = _activations(psi)
    window = params.activity_window
    act_avg = np.where(act, act_avg + (phi - act_avg) / window, 0.0)

    learn = not frozen and float(np.abs(sigma).max()) >= params.dead_zone
    if learn:
        # (37)-(38), paper form, with the consequents c_j in place of ω_j.
        h = psi - psi * psi
        if psi.ndim == 2:
            g = np.einsum("brm,bm->br", values, sigma) * h
        else:
            g = np.einsum("brm,brm,bm->br", values, h, sigma)
        r_ = fw.diff / s
        gu = (r_ / s) * g[:, :, None]
        c = c + base.eta_center * gu
        s = s + (base.eta_width * gu) * r_
        np.maximum(s, cache["floor"], out=s)
        # ΔW_{j,p,υ} = η φ_j ξ̃_p σ_υ (KM: φ_{jυ}); with weight_sharing β on every active
        # rule η (β + (1 − β) φ_j) ξ̃_p σ_υ
        share = psi
        if params.weight_sharing:
            beta = params.weight_sharing
            on = act.reshape(act.shape + (1,) * (psi.ndim - 2))
            share = np.where(on, beta + (1.0 - beta) * psi, 0.0)
        if psi.ndim == 2:
            delta = np.einsum("br,bp,bm->brpm", share, xi_full, sigma)
        else:
            delta = np.einsum("brm,bp,bm->brpm", share, xi_full, sigma)
        rate = base.eta_weight
        if params.weight_rate == "normalized":
            # η / Σ_j φ_j²: along the current regressor the bank adapts as fast as one rule
            sq = psi * psi
            rate = base.eta_weight / sq.sum(axis=1).reshape(b, 1, 1 if psi.ndim == 2 else m)
            rate = np.repeat(rate, p, axis=1).reshape(b, 1, p * m) if psi.ndim == 3 else rate
        w = w + rate * delta.reshape(b, r, p * m)
        if params.leakage:
            leak = params.leakage
            # the e-modifications' factor is at most 1: W never changes sign by leaking
            if params.leakage_modification == "e":  # ∝ |σ| per network (Narendra 1987)
                leak = np.minimum(
                    leak * np.sqrt(np.einsum("bm,bm->b", sigma, sigma)), 1.0)[:, None, None]
            elif params.leakage_modification == "e_per_output":  # ∝ |σ_υ| on output υ's W
                leak = np.minimum(leak * np.tile(np.abs(sigma), (1, p)), 1.0)[:, None, :]
            w = w - leak * np.where(act[:, :, None], w, 0.0)
        if params._cache["bounded"]:
            bound = params._cache["bound"]
            np.clip(w, -bound, bound, out=w)
    return EvolvingResult(RuleBank(c, s, w, act, bank.q.copy(), bank.cycle + 1), act_avg, y,
                          kd, change, cov_all, fit_all)


def evolving_step_packed(
    vector: np.ndarray,
    activity: np.ndarray,
    x: np.ndarray,
    sigma: np.ndarray,
    xi: np.ndarray,
    params: EvolvingParameters,
    frozen: bool = False,
    composite: CompositeSample | None = None,
) -> PackedEvolvingResult:
    """:func:`evolving_step` on the flat vectors a Drake discrete state holds (the bank as
    :meth:`RuleBank.pack` lays it out, the activity ``(B·R,)``); neither is modified.

    With ``params.base.kernel`` ``"auto"`` (numba importable, a supported configuration) or
    ``"numba"`` this runs the compiled cycle of :mod:`sot2_drake.core.fuzzy_evolving_kernel`
    (the same decisions, the same numbers to round-off; ``vector``, ``activity``, ``y``,
    ``k_d`` and ``num_rules`` are then views of one new buffer); otherwise ``RuleBank.unpack``,
    :func:`evolving_step` and :meth:`RuleBank.pack`. ``kernel="numba"`` with an option the
    kernel does not implement raises ``ValueError`` naming it.
    """
    result = fuzzy_evolving_kernel.packed_step(vector, activity, x, sigma, xi, params, frozen,
                                               composite)
    if result is not None:
        return result
    base = params.base
    b, r, d = base._cache["shape"]
    bank = RuleBank.unpack(vector, b, r, d, params.weight_width, copy=False)
    result = evolving_step(bank, np.asarray(activity, dtype=float).reshape(b, r), x, sigma, xi,
                           params, frozen, composite)
    return PackedEvolvingResult(result.bank.pack(), result.activity.reshape(-1), result.y,
                                result.k_d, result.change,
                                result.bank.num_rules.astype(float),
                                None if result.covariance is None
                                else result.covariance.reshape(-1),
                                None if result.fit is None else result.fit.reshape(-1))
