"""The paper's control cycle (31)-(38), Fig. 4, transcribed in NumPy: a test oracle only.

The library runs one cycle (:func:`sot2_drake.core.fuzzy.cycle.evolving_step`); with the
paper's options (growth and pruning on the index, constant consequents, learning from e, no
leakage) it must be this cycle. This file writes the paper's equations out a second time,
independently of that code and vectorized differently (structure decisions by masks over the
batch, no per-network loop), so that the equivalence test compares two implementations, not one.

One cycle (the choices where the paper is silent are those of ``docs/equations.md``):

1. ``ρ2 = ½ Σ (e/e_s)²`` (32) and ``k_d`` (33) from the current bank, ``T_g`` the completed
   cycles guarded to ``>= 2``;
2. at most one structural change per network: the first rule if ``K = 0``; growth if
   ``k_d < α1`` ((34)-(35): ``c = x``, ``σ = θ_M`` or the newest rule's widths, ``ω = e`` or
   the network's output plus e); pruning of the least active rule if ``k_d > α2`` ((36), never
   below one rule); at capacity a growth is skipped or replaces the least active rule;
3. the output ``y`` (27)-(30) with the post-structure parameters;
4. one paper-form gradient step (37)-(38), ``σ`` clamped to ``>= Δσ + margin·θ_M``, ``ω``
   clipped to ``±weight_limit``; ``cycle += 1``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sot2_drake.core.fuzzy.cycle import evolving_step_packed, rule_index
from sot2_drake.core.fuzzy.inference import forward_pass
from sot2_drake.core.fuzzy.network import FuzzyParameters, RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters


class OracleResult(NamedTuple):
    bank: RuleBank
    y: np.ndarray
    k_d: np.ndarray
    change: np.ndarray


def _remove_rows(arrays, rows: np.ndarray, victims: np.ndarray, theta: np.ndarray) -> None:
    """In place: drop rule ``victims[i]`` of network ``rows[i]``, shifting later rules down."""
    c, s, w, act = arrays
    r = act.shape[1]
    idx = np.arange(r)[None, :]
    src = np.minimum(idx + (idx >= victims[:, None]), r - 1)
    sel = rows[:, None]
    for a in (c, s, w, act):
        a[rows] = a[sel, src]
    c[rows, r - 1], s[rows, r - 1], w[rows, r - 1], act[rows, r - 1] = 0.0, theta, 0.0, False


def paper_step(bank: RuleBank, x: np.ndarray, e: np.ndarray,
               params: FuzzyParameters) -> OracleResult:
    """One cycle of the paper's network (see the module docstring); ``bank`` is not modified."""
    x, e = np.asarray(x, dtype=float), np.asarray(e, dtype=float)
    cache = params._cache
    theta = cache["theta"]
    c, s, w, act = (bank.centers.copy(), bank.widths.copy(), bank.weights.copy(),
                    bank.active.copy())
    r = act.shape[1]
    s[~act] = theta
    k = act.sum(axis=1)
    rho2 = 0.5 * np.einsum("bm,bm->b", e, e) / params.experience_scale ** 2
    with np.errstate(invalid="ignore"):
        kd = rule_index(k, float(bank.cycle), rho2, params.index, params.epsilon)
        grow = (k == 0) | (kd < params.alpha_grow)
        prune = ~grow & (kd > params.alpha_prune) & (k > 1)
    full = grow & (k >= r)
    if params.at_capacity == "skip":
        grow &= ~full
        replace = np.zeros_like(full)
    else:
        replace = full
    change = grow.astype(np.int8) - prune.astype(np.int8)
    if (prune | replace).any():
        psi = forward_pass(c, s, w, act, bank.q, x, params).psi
        psi = psi if psi.ndim == 2 else psi.mean(axis=-1)
        victims = np.argmin(np.where(act, psi, np.inf), axis=1)
        rows = np.flatnonzero(prune | replace)
        _remove_rows((c, s, w, act), rows, victims[rows], theta)
    if grow.any():
        rows = np.flatnonzero(grow)
        slot = np.argmin(act[rows], axis=1)  # the first free slot (= K: compacted)
        width = theta
        if params.new_rule_width == "newest":
            has = act[rows].any(axis=1)
            newest = r - 1 - np.argmax(act[rows, ::-1], axis=1)
            width = np.where(has[:, None], s[rows, newest], theta)
        weight = e[rows]
        if params.new_rule_weight == "output_plus_error":
            had = act[rows].any(axis=1)
            current = forward_pass(c, s, w, act, bank.q, x, params).y[rows]
            weight = weight + np.where(had[:, None], current, 0.0)
        c[rows, slot], s[rows, slot], w[rows, slot] = x[rows], width, weight
        act[rows, slot] = True
    fw = forward_pass(c, s, w, act, bank.q, x, params)
    psi = fw.psi
    h = psi - psi * psi  # φ(1 − φ), the diagonal term of (38)
    g = (np.einsum("brm,bm->br", w, e) * h if psi.ndim == 2
         else np.einsum("brm,brm,bm->br", w, h, e))
    ratio = fw.diff / s
    gu = (ratio / s) * g[:, :, None]
    c_new = c + params.eta_center * gu
    s_new = np.maximum(s + (params.eta_width * gu) * ratio, cache["floor"])
    share = psi[:, :, None] if psi.ndim == 2 else psi
    w_new = w + share * (params.eta_weight * e)[:, None, :]
    if params.weight_limit != math.inf:
        np.clip(w_new, -params.weight_limit, params.weight_limit, out=w_new)
    return OracleResult(RuleBank(c_new, s_new, w_new, act, bank.q.copy(), bank.cycle + 1),
                        fw.y.copy(), kd, change)


def library_paper_step(bank: RuleBank, x: np.ndarray, e: np.ndarray,
                       params: FuzzyParameters) -> OracleResult:
    """The library's one cycle configured as the paper's (index growth and pruning, constant
    consequents, the paper's new-rule weight and bound), through
    :func:`~sot2_drake.core.fuzzy.cycle.evolving_step_packed` so that ``params.kernel``
    picks the compiled kernel or the NumPy reference; ``bank`` is not modified."""
    cycle = EvolvingParameters(base=params, new_rule_weight=params.new_rule_weight,
                               weight_limit=params.weight_limit)
    b, r = params.batch, params.max_rules
    out = evolving_step_packed(bank.pack(), np.zeros(b * r), x, e, np.zeros((b, 0)), cycle)
    new = RuleBank.unpack(out.vector, b, r, params.n_inputs, params.n_outputs)
    return OracleResult(new, np.array(out.y), np.array(out.k_d), np.array(out.change))
