"""One control cycle of the self-organizing network: eqs. (31)-(38), Fig. 4 of the paper.

The rule index (31)-(33), growth (34)-(35) and pruning (36), and the gradient step (37)-(38),
on top of the inference of :mod:`sot2_drake.core.fuzzy`. :func:`step` runs the NumPy
reference or dispatches to the compiled kernel (:mod:`sot2_drake.core.fuzzy_kernel`) with the
same result; :func:`step_packed` does the same on the flat vector a Drake state holds.
"""

from __future__ import annotations

import math

import numpy as np

from sot2_drake.core import fuzzy_kernel
from sot2_drake.core.fuzzy import (
    _UNRESOLVED,
    _check_shapes,
    _forward,
    _log_sensitivities,
    _resolve_kernel,
)
from sot2_drake.core.fuzzy_types import (
    INDEX_READINGS,
    FuzzyParameters,
    IndexFunction,
    PackedStepResult,
    RuleBank,
    StepResult,
)

__all__ = [
    "estimation_error",
    "experience_error",
    "rule_index",
    "step",
    "step_packed",
]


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
            (the reference) or the compiled kernel of :mod:`sot2_drake.core.fuzzy_kernel`.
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
    if kernel_step is not None:  # the compiled kernel (sot2_drake.core.fuzzy_kernel), same result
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

def step_packed(
    vector: np.ndarray, x: np.ndarray, e: np.ndarray, params: FuzzyParameters
) -> PackedStepResult:
    """One control cycle on the packed bank: ``unpack → fuzzy.step → pack`` in one call.

    What :class:`~sot2_drake.systems.compensator.FuzzyCompensator` needs per control period, without
    building a :class:`RuleBank`::

        result = step_packed(
            context.get_discrete_state(bank_index).get_value(), features, error, params
        )
        discrete_state.set_value(bank_index, result.vector)
        discrete_state.set_value(compensation_index, result.y.reshape(-1))
        discrete_state.set_value(rules_index, result.num_rules)
        discrete_state.set_value(kd_index, result.k_d)

    Args:
        vector: the bank as :meth:`RuleBank.pack` lays it out (any float array of that
            length, e.g. a Drake discrete-state value; not modified).
        x: ``(B, d)`` network inputs.
        e: ``(B, m)`` tracking errors.
        params: configuration. With ``params.kernel`` ``"auto"``/``"numba"`` and a supported
            configuration this runs the compiled kernel; otherwise (``"numpy"``, numba
            missing, unsupported options) it falls back to ``RuleBank.unpack(copy=False)``,
            :func:`sot2_drake.core.fuzzy.step` and :meth:`RuleBank.pack` — same result either way.

    Returns:
        :class:`PackedStepResult` ``(vector, y, k_d, change, num_rules)``; on the kernel path
        ``vector``, ``y``, ``k_d`` and ``num_rules`` are views of one new buffer (nothing is
        shared with the input). Bitwise equal to ``step(RuleBank.unpack(vector, ...), x, e,
        params)`` followed by ``pack()``.
    """
    result = fuzzy_kernel.packed_step(vector, x, e, params)
    if result is not None:
        return result
    b, r, d = params._cache["shape"]
    bank = RuleBank.unpack(vector, b, r, d, params.n_outputs, copy=False)
    res = step(bank, x, e, params)
    return PackedStepResult(
        res.bank.pack(), res.y, res.k_d, res.change, res.bank.num_rules.astype(float)
    )
