"""The ``fuzzy:`` block: every parameter of the compensator, resolved from a preset.

Every field left unset (null) takes its value from the preset: ``preset: paper`` is the
paper's pipeline (x = [e, ė, q, q̇], growth and pruning on the index (31)-(36), learning from
e (38), constant consequents, ``|ω| ≤ 30`` N·m), ``preset: default`` the general defaults chosen
on the robustness suite (docs/fuzzy.md, the sweep in ``examples/sweep_fuzzy_defaults.py``).
Both are configurations of the one self-evolving cycle. A field given in the YAML overrides its
preset's value; one the configuration then ignores is an error (:data:`IGNORED_UNLESS`).
"""

import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sot2_drake.core.checks import per_joint
from sot2_drake.core.fuzzy.composite import RESIDUAL_LEARNING
from sot2_drake.core.fuzzy.inputs import (
    LEARNING_SIGNALS,
    PAPER_INPUTS,
    STRUCTURES,
    check_kinds,
    network_shape,
)
from sot2_drake.core.fuzzy.network import FuzzyParameters
from sot2_drake.core.fuzzy.options import (
    GROWTH,
    LEAKAGE_MODIFICATIONS,
    PRUNING,
    WEIGHT_RATES,
    EvolvingParameters,
)
from sot2_drake.core.fuzzy.sample import RESIDUAL_REGRESSORS
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.smc import ArmModel

INPUT_WIDTHS: dict[str, float] = {
    "e": 0.05, "e_dot": 0.5, "q": 1.0, "q_dot": 1.0, "q_d": 1.0, "q_dot_d": 1.0,
    "q_ddot_d": 2.0, "q_dot_r": 1.0, "q_ddot_r": 2.0, "s": 0.5,
}
"""The preset width θ_M of each input kind (its unit), used where ``initial_width`` is empty;
also the scale of a TSK regressor's weight bound."""

IGNORED_UNLESS: dict[str, tuple[Any, str]] = {
    "novelty_threshold": (lambda v: v["growth"] == "novelty", "growth: novelty"),
    "alpha_grow": (lambda v: v["growth"] == "index", "growth: index"),
    "alpha_prune": (lambda v: v["pruning"] == "index", "pruning: index"),
    "activity_window": (lambda v: v["pruning"] == "activity", "pruning: activity"),
    "prune_threshold": (lambda v: v["pruning"] == "activity", "pruning: activity"),
    "leakage_modification": (lambda v: v["leakage"] > 0.0, "leakage > 0"),
    "q": (lambda v: v["type_reducer"] == "q_factor", "type_reducer: q_factor"),
    "weight_limit_of_effort": (lambda v: v["weight_limit"] is None, "weight_limit unset"),
    "forgetting": (lambda v: v["residual_learning"] != "none", "a residual_learning"),
    "initial_covariance": (lambda v: v["residual_learning"] != "none", "a residual_learning"),
    "residual_regressors": (lambda v: v["residual_learning"] != "none", "a residual_learning"),
    "residual_filter": (lambda v: v["residual_learning"] != "none", "a residual_learning"),
    "global_forgetting": (
        lambda v: v["residual_learning"] in ("global_local_rls", "local_global_rls"),
        "residual_learning: global_local_rls or local_global_rls"),
    "width_overlap": (lambda v: v["new_rule_width"] == "preset", "new_rule_width: preset"),
}
"""Options a configuration may ignore, and when they apply: one set in the YAML (or given to
:class:`FuzzyConfig`) while it does not apply is an error naming it, not silently unused."""


@dataclass
class FuzzyConfig:
    """The self-organizing fuzzy compensator of eqs. (27)-(38), shared by ``t1`` and ``t2``.

    ``t2`` (T2-SOFNNEC) uses Δσ = footprint_ratio · θ_M; ``t1`` (T1-SOFNNEC) the same pipeline
    with Δσ = 0. Unset fields come from ``preset`` (see the module docstring).
    """

    preset: str = "default"
    """"default" (the suite's general defaults) or "paper" (the paper's pipeline)."""
    structure: str | None = None
    """"whole_arm": one network over every joint's inputs; "per_joint": n networks."""
    inputs: list[str] | None = None
    """Antecedent input kinds (any of e, e_dot, q, q_dot, q_d, q_dot_d, q_ddot_d, q_dot_r,
    q_ddot_r, s); the paper's are [e, e_dot, q, q_dot]."""
    consequent_inputs: list[str] | None = None
    """TSK regressors ξ of the consequents c_j = W_j [1, ξ] (empty: constant ω_j, the paper)."""
    learning_signal: str | None = None
    """What the weights learn from: "error" e as (38) prints, or "sliding_surface" s = Λe + ė
    (the Lyapunov-based adaptive fuzzy SMC law)."""
    max_rules: int | None = None
    """Capacity R of the rule bank."""
    initial_width: list[float] | None = None
    """θ_M of (35) per input kind (in the order of ``inputs``) or one per input; empty: the
    preset width of each kind (INPUT_WIDTHS)."""
    footprint_ratio: float | None = None
    """Δσ / θ_M of (27) for t2 (0 ≤ ratio < 1)."""
    q: float | None = None
    """q of (30), in [0, 1]."""
    type_reducer: str | None = None
    """"q_factor" (29)–(30), "nie_tan" or "karnik_mendel"."""
    growth: str | None = None
    """"index": grow when k_d < α1 (34); "novelty": when the best firing < novelty_threshold."""
    pruning: str | None = None
    """"index": prune when k_d > α2 (36); "activity": a rule whose average activation falls
    below prune_threshold; "none"."""
    novelty_threshold: float | None = None
    """Growth "novelty": add a rule when the best firing max_j f̄_j(x) is below this."""
    activity_window: int | None = None
    """Cycles of the activation average of "activity" pruning."""
    prune_threshold: float | None = None
    """Pruning "activity": prune a rule whose average activation falls below this."""
    index: str | None = None
    """Reading of (33): "ratio" k_d = ρ1/(ρ1 + ρ2 + ε) or "literal"."""
    alpha_grow: float | None = None
    """α1: grow a rule when k_d < α1 (34)."""
    alpha_prune: float | None = None
    """α2: prune the least active rule when k_d > α2 (36)."""
    eta_center: float | None = None
    """η_c of (37)–(38), per control cycle."""
    eta_width: float | None = None
    """η_θ of (37)–(38), per control cycle."""
    eta_weight: float | None = None
    """η_ω of (38), per control cycle (raw units: N·m per unit of the learning signal and of
    the regressor); unset with ``learning_fraction``."""
    learning_fraction: float | None = None
    """μ: the weights' rate in the arm's own units (docs/fuzzy.md, 'Gains in the arm's
    units'): joint i's learning signal times μ·P_i (P_i the SMC's feedback gain) at the rate
    ``regressor_normalized``, so one update adds at most μ·P_i·s_i to joint i's output, and
    0 < μ < 1 keeps the discrete loop stable on any arm at any period. Replaces
    ``eta_weight``."""
    new_rule_width: str | None = None
    """θ of a new rule (35): "preset" θ_M or "newest" (the newest rule's widths)."""
    at_capacity: str | None = None
    """Growth at max_rules: "skip" or "replace_least_active"."""
    min_width_margin: float | None = None
    """σ ≥ Δσ + margin · θ_M after every update."""
    new_rule_weight: str | None = None
    """Consequent of a new rule (35): "error" ω = σ (the paper), "output_plus_error" the local
    consequent + σ, "output" the local consequent (keeps what is learnt there)."""
    experience_scale: float | None = None
    """e_s (rad): the index (33) sees ρ2 = ½ Σ (σ/e_s)²; 1 is the paper's literal ρ2."""
    weight_limit: float | None = None
    """``|ω| ≤ weight_limit`` (N·m) after every update (.inf: none); unset with the default preset:
    weight_limit_of_effort × each joint's effort limit."""
    weight_limit_of_effort: float | None = None
    """The projection bound as a fraction of each joint's effort limit (used when
    weight_limit is unset)."""
    leakage: float | None = None
    """Leakage per cycle: W ← W − leakage·W (σ-modification; 0: none), or with
    ``leakage_modification: e`` W ← W − leakage·‖σ‖·W."""
    leakage_modification: str | None = None
    """"sigma" (a constant leakage, Ioannou & Kokotović 1983), "e" (leakage in proportion to
    the teaching signal's norm ‖σ‖, Narendra & Annaswamy 1987: no decay once σ → 0) or
    "e_per_output" (each output's weights leak in proportion to its own ``|σ_υ|``); either
    e-modification's factor is capped at 1 (W never changes sign by leaking)."""
    dead_zone: float | None = None
    """No adaptation while ``max|σ| < dead_zone`` (unit of the learning signal)."""
    freeze_when_saturated: bool | None = None
    """No adaptation while the torque reaching the arm saturates or is cut off (an outage)."""
    weight_rate: str | None = None
    """"firing": ΔW_j = η φ_j ξ̃ σ; "normalized": η / Σ_k φ_k², so along the current input the
    bank adapts as fast as one rule; "regressor_normalized": η / ‖ξ̃‖², ξ̃ = [1, ξ], so
    one step moves the output along the current regressor by at most η σ (what
    ``learning_fraction`` needs)."""
    weight_sharing: float | None = None
    """β in [0, 1]: ΔW_j = η (β + (1 − β) φ_j) ξ̃ σ on every active rule, a W shared by all
    rules (the one-rule net's at β = 1) plus the rules' own; 0: the rules' own alone."""
    learning_lead: float | None = None
    """κ >= 0: the weights learn from σ_k + κ (σ_k − σ_{k−1}) instead of σ_k, a lead that
    damps the loop the weights close with the SMC (docs/fuzzy.md, "The loop's damping");
    0: none."""
    residual_learning: str | None = None
    """"none", "local_rls": each rule's consequent also fitted, by firing-weighted
    recursive least squares, to the residual torque the controller's model misses, measured
    each period (composite learning, ``sot2_drake.core.fuzzy.composite``), or
    "global_local_rls": a global consequent F_0 shared by every rule fitted to that residual
    by RLS, and the rules' fits to what it leaves (a hierarchical global + local fit), or
    "local_global_rls": the rules fitted to the residual and the global F_0 to what they
    leave."""
    forgetting: float | None = None
    """λ of the residual fit, per period, applied in proportion to each rule's firing."""
    initial_covariance: float | None = None
    """p0: a new rule's covariance p0·I (regressors normalised by their preset scale)."""
    residual_regressors: str | None = None
    """What the residual fit regresses r̂ on: "reference" (the regressors ξ the network saw,
    q̈_r, q̇_r, …) or "realized" (the same kinds on the measured motion that produced r̂: q̈ = Δq̇/h,
    q̇; ``sot2_drake.core.fuzzy.sample.ResidualSampler``)."""
    residual_filter: float | None = None
    """τ (s) of the second-order low-pass applied to every quantity of the residual fit's
    samples alike (filtered regression: cuts Δq̇/h's noise); 0 = none."""
    global_forgetting: float | None = None
    """λ_0 of the global part of "global_local_rls" / "local_global_rls", per period (1: no
    forgetting)."""
    width_overlap: float | None = None
    """κ: a new rule's widths θ_M · min(1, κ·δ), δ the distance to the nearest rule's centre in
    units of θ_M (0: the preset θ_M; needs new_rule_width "preset")."""
    kernel: str | None = None
    """"auto": the compiled (numba) step where it applies, else NumPy; "numpy"; "numba"."""

    def resolved(self) -> dict[str, Any]:
        """Every field's value: the YAML's where set, else the preset's."""
        if self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {list(PRESETS)}, got {self.preset!r}")
        preset = PRESETS[self.preset]
        values = {}
        for item in dataclasses.fields(self):
            if item.name != "preset":
                value = getattr(self, item.name)
                values[item.name] = copy.deepcopy(getattr(preset, item.name) if value is None
                                                  else value)
        # the weights' rate is raw (eta_weight) or in the arm's units (learning_fraction):
        # the one given here wins over the preset's other
        if self.learning_fraction is not None and self.eta_weight is None:
            values["eta_weight"] = None
        elif self.eta_weight is not None and self.learning_fraction is None:
            values["learning_fraction"] = None
        return values

    def check(self) -> None:
        """ValueError naming the field, for what can be checked before the arm is built."""
        v = self.resolved()
        check_kinds("inputs", v["inputs"])
        check_kinds("consequent_inputs", v["consequent_inputs"])
        if not v["inputs"]:
            raise ValueError("inputs: at least one input kind")
        for name, options in (("learning_signal", LEARNING_SIGNALS), ("growth", GROWTH),
                              ("pruning", PRUNING), ("structure", STRUCTURES),
                              ("weight_rate", WEIGHT_RATES),
                              ("leakage_modification", LEAKAGE_MODIFICATIONS),
                              ("residual_learning", RESIDUAL_LEARNING),
                              ("residual_regressors", RESIDUAL_REGRESSORS)):
            if v[name] not in options:
                raise ValueError(f"{name} must be one of {options}, got {v[name]!r}")
        for name in ("global_forgetting", "width_overlap", "weight_sharing", "learning_lead"):
            value = v[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a number, got {value!r}")
        if self.eta_weight is not None and self.learning_fraction is not None:
            raise ValueError("eta_weight and learning_fraction both set: the weights' rate is "
                             "either raw (eta_weight) or in the arm's units (learning_fraction)")
        mu = v["learning_fraction"]
        if mu is not None:
            if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not 0.0 < mu < 1.0:
                raise ValueError(f"learning_fraction must be in (0, 1), got {mu!r}")
            if v["weight_rate"] != "regressor_normalized":
                raise ValueError("learning_fraction needs weight_rate: regressor_normalized "
                                 f"(got {v['weight_rate']!r}): its bound holds for that rate")
        elif v["eta_weight"] is None:
            raise ValueError("eta_weight or learning_fraction: one sets the weights' rate")
        lead = v["learning_lead"]
        if not (math.isfinite(lead) and lead >= 0.0):
            raise ValueError(f"learning_lead must be a finite number >= 0, got {lead!r}")
        tau = v["residual_filter"]
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not (
                math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"residual_filter must be a finite number >= 0 (s), got {tau!r}")
        for name, reason in IGNORED_UNLESS.items():
            if getattr(self, name) is not None and not reason[0](v):
                raise ValueError(f"{name} is set but this configuration ignores it: it applies "
                                 f"only with {reason[1]}")

    def weight_limits(self, effort_limits: np.ndarray | None = None) -> float | np.ndarray:
        """The projection bound: ``weight_limit`` if set (by the YAML or the preset), else
        ``weight_limit_of_effort`` × each joint's effort limit."""
        v = self.resolved()
        if v["weight_limit"] is not None:
            return float(v["weight_limit"])
        fraction = v["weight_limit_of_effort"]
        if fraction is None or not (0.0 < fraction <= 1.0):
            raise ValueError(f"weight_limit_of_effort must be in (0, 1], got {fraction}")
        if effort_limits is None:
            raise ValueError("weight_limit_of_effort needs the arm's effort limits")
        return fraction * np.asarray(effort_limits, dtype=float)

    def widths(self, num_joints: int) -> np.ndarray:
        """θ_M per input of the network (whole arm: kind-major, n per kind)."""
        v = self.resolved()
        kinds = list(v["inputs"])
        per_kind = v["structure"] == "whole_arm"
        given = np.asarray(v["initial_width"] or [INPUT_WIDTHS.get(k, 1.0) for k in kinds],
                           dtype=float)
        count = len(kinds) * (num_joints if per_kind else 1)
        if given.size == len(kinds):
            return np.repeat(given, num_joints) if per_kind else given
        if given.size != count:
            raise ValueError(
                f"initial_width has {given.size} entries; expected {len(kinds)} (one per input "
                f"kind {kinds}) or {count} (one per input)"
            )
        return given

    def parameters(
        self, num_joints: int, type2: bool, effort_limits: np.ndarray | None = None
    ) -> tuple[EvolvingParameters, str]:
        """The cycle's parameters for an arm of ``num_joints`` joints, and the structure.

        Every preset runs the one self-evolving cycle: ``preset: paper`` is that cycle with the
        paper's options (growth and pruning on the index (33)–(36), learning from e (38),
        constant consequents)."""
        self.check()
        v = self.resolved()
        structure = v["structure"]
        batch, inputs, outputs = network_shape(num_joints, structure, len(v["inputs"]))
        widths = self.widths(num_joints)
        if not 0.0 <= v["footprint_ratio"] < 1.0:
            raise ValueError(f"footprint_ratio must be in [0, 1), got {v['footprint_ratio']}")
        footprint = v["footprint_ratio"] * widths if type2 else np.zeros_like(widths)
        limit = self.weight_limits(effort_limits)
        if structure == "per_joint" and np.ndim(limit):
            limit = float(np.min(limit))  # one bound for the n single-output networks
        base = FuzzyParameters(
            n_inputs=inputs, n_outputs=outputs, batch=batch, initial_width=widths,
            footprint=footprint, max_rules=v["max_rules"], min_width_margin=v["min_width_margin"],
            q=v["q"], type_reducer=v["type_reducer"], index=v["index"],
            alpha_grow=v["alpha_grow"], alpha_prune=v["alpha_prune"],
            eta_center=v["eta_center"], eta_width=v["eta_width"],
            eta_weight=1.0 if v["learning_fraction"] is not None else v["eta_weight"],
            new_rule_width=v["new_rule_width"], at_capacity=v["at_capacity"],
            new_rule_weight=("error" if v["new_rule_weight"] == "output"
                             else v["new_rule_weight"]),
            experience_scale=v["experience_scale"],
            weight_limit=limit if np.ndim(limit) == 0 else math.inf, kernel=v["kernel"],
        )
        regressors = list(v["consequent_inputs"])
        per = num_joints if structure == "whole_arm" else 1
        scale = np.repeat([INPUT_WIDTHS.get(k, 1.0) for k in regressors], per)
        return EvolvingParameters(
            base=base, n_regressors=1 + len(regressors) * per,
            regressor_scale=scale if regressors else None, growth=v["growth"],
            pruning=v["pruning"], novelty_threshold=v["novelty_threshold"],
            activity_window=v["activity_window"], prune_threshold=v["prune_threshold"],
            new_rule_weight=v["new_rule_weight"], leakage=v["leakage"], weight_limit=limit,
            dead_zone=v["dead_zone"], weight_rate=v["weight_rate"],
            leakage_modification=v["leakage_modification"],
            residual_learning=v["residual_learning"], forgetting=v["forgetting"],
            initial_covariance=v["initial_covariance"],
            residual_regressors=v["residual_regressors"],
            residual_filter=float(v["residual_filter"]),
            global_forgetting=float(v["global_forgetting"]),
            width_overlap=float(v["width_overlap"]),
            weight_sharing=float(v["weight_sharing"]),
        ), structure

    def make_compensator(
        self,
        num_joints: int,
        period: float,
        *,
        type2: bool = True,
        effort_limits: np.ndarray | None = None,
        surface_gain: float | np.ndarray | None = None,
        feedback_gain: float | np.ndarray | None = None,
        model: ArmModel | None = None,
    ) -> FuzzyCompensator:
        """The compensator this block describes, for an arm of ``num_joints`` joints controlled
        every ``period`` seconds: the one factory the scenarios' wiring and a hand-wired diagram
        both call. ``type2`` False gives T1-SOFNNEC (Δσ = 0).

        What the configuration needs from the controller, and ``ValueError`` naming it when
        missing: ``effort_limits`` (N·m per joint) for ``weight_limit_of_effort`` and
        ``freeze_when_saturated``; ``surface_gain`` (the SMC's Λ) for the inputs q̇_r, q̈_r, s
        and the ``sliding_surface`` signal; ``feedback_gain`` (the SMC's P, N·m·s/rad per
        joint) for ``learning_fraction``; ``model`` (the controller's own
        :class:`~sot2_drake.systems.smc.ArmModel`, never the simulated plant) for
        ``residual_learning``."""
        params, structure = self.parameters(num_joints, type2, effort_limits)
        v = self.resolved()
        signal_gain = self.signal_gains(num_joints, params, feedback_gain)
        if v["freeze_when_saturated"] and effort_limits is None:
            raise ValueError("freeze_when_saturated needs the arm's effort_limits")
        return FuzzyCompensator(
            num_joints, params, period, structure, inputs=v["inputs"],
            regressors=v["consequent_inputs"], learning_signal=v["learning_signal"],
            surface_gain=surface_gain,
            effort_limits=effort_limits if v["freeze_when_saturated"] else None,
            residual_model=None if v["residual_learning"] == "none" else model,
            signal_gain=signal_gain, learning_lead=float(v["learning_lead"]),
        )

    def signal_gains(self, num_joints: int, params: EvolvingParameters,
                     feedback_gain: float | np.ndarray | None) -> np.ndarray:
        """The learning signal's gain per joint: 1 with a raw ``eta_weight``; with
        ``learning_fraction`` μ, κ_i = μ P_i (P_i the SMC's feedback gain), the cycle's η
        then 1 (docs/fuzzy.md)."""
        mu = self.resolved()["learning_fraction"]
        if mu is None:
            return np.ones(num_joints)
        if feedback_gain is None:
            raise ValueError("learning_fraction needs the SMC's feedback_gain (P)")
        return mu * per_joint("feedback_gain (P)", feedback_gain, num_joints, bound="positive")


PAPER = FuzzyConfig(
    preset="paper", structure="whole_arm", max_rules=20, inputs=list(PAPER_INPUTS),
    initial_width=[], footprint_ratio=0.2, q=0.5, type_reducer="q_factor", index="ratio",
    alpha_grow=0.25, alpha_prune=0.75, eta_center=1e-3, eta_width=1e-3, eta_weight=0.5,
    new_rule_width="preset", at_capacity="skip", min_width_margin=1e-3,
    new_rule_weight="error", experience_scale=0.1, weight_limit=30.0,
    weight_limit_of_effort=None, kernel="auto", learning_signal="error", consequent_inputs=[],
    growth="index", pruning="index", novelty_threshold=0.3, activity_window=2000,
    prune_threshold=1e-3, leakage=0.0, dead_zone=0.0, freeze_when_saturated=False,
    weight_rate="firing", leakage_modification="sigma", residual_learning="none",
    forgetting=0.999, initial_covariance=10.0, residual_regressors="reference",
    residual_filter=0.0, global_forgetting=0.999, width_overlap=0.0, weight_sharing=0.0,
    learning_fraction=None, learning_lead=0.0,
)
"""``preset: paper``: the paper's pipeline, every field written out (the one place)."""

DEFAULT = dataclasses.replace(
    PAPER, preset="default", max_rules=40, inputs=["q"], initial_width=[0.5], eta_center=0.0,
    eta_width=0.0, eta_weight=None, learning_fraction=0.7, weight_rate="regressor_normalized",
    leakage=3e-3, new_rule_weight="output", weight_limit=None,
    weight_limit_of_effort=0.5, learning_signal="sliding_surface",
    consequent_inputs=["q_ddot_r", "q_dot_r"], growth="novelty", pruning="activity",
    freeze_when_saturated=True, residual_learning="local_global_rls",
    residual_regressors="realized", residual_filter=0.01, global_forgetting=0.995,
    weight_sharing=0.4,
)
"""``preset: default``: the general defaults (docs/fuzzy.md for the sweeps they come from),
written as what they change of the paper's."""

PRESETS: dict[str, FuzzyConfig] = {"paper": PAPER, "default": DEFAULT}
"""The presets by name: typed (each a complete :class:`FuzzyConfig`), every default written
once; an unset (null) field of a scenario's block takes its preset's value."""

OPTIONAL_IN_PRESETS = ("weight_limit", "weight_limit_of_effort", "eta_weight",
                       "learning_fraction")
"""The only fields a preset may leave unset (one of the two that bound the weights, one of
the two that set their rate)."""
