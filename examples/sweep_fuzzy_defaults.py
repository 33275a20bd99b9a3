"""The sweep behind the fuzzy compensator's general defaults (docs/fuzzy.md).

Every scenario of the robustness suite (diagrams/suite/*.yaml) × seeds, with t2 in variants
around the default preset (each a YAML layered on every scenario, the suite's --variant), next
to smc, smc_i and t2 held at one rule; every variant runs on the defaults as they were then
(:data:`EARLIER_DEFAULTS` in front of its own keys: no residual fit, no weight sharing). Prints
per variant: the geometric mean over every (scenario, joint) pair of the RMSE after the
transient relative to smc, the worst such ratio, the worst on the model-error and payload
scenarios, the worst relative to the one-rule net there, the worst on paper 5.2
(control_paper_5_2), and the most rules any run held. About 15 minutes per round on 2 cores
with 3 seeds:

    python examples/sweep_fuzzy_defaults.py [--seeds N] [--jobs J] [--round 1|2]
"""

import argparse
import math
from pathlib import Path

import numpy as np

from sot2_drake.experiments.runner import group, mean_std
from sot2_drake.experiments.suite import run_suite

EARLIER_DEFAULTS = "residual_learning: none, weight_sharing: 0.0, weight_rate: firing"
"""The keys the defaults have gained since these rounds ran (docs/fuzzy.md), pinned in front of
every variant so that it runs what it ran then (each variant sets its own eta_weight, the raw
rate, and leakage; the residual fit's own options need no pinning: without the fit they do not
apply)."""

ROUNDS = {
    1: {  # around the first guess (η_ω 5, θ_M(q) 0.5, TSK [1, q̈_r, q̇_r], s-driven)
        "eta5": "eta_weight: 5.0, leakage: 0.0",
        "eta2": "eta_weight: 2.0, leakage: 0.0",
        "eta10": "eta_weight: 10.0, leakage: 0.0",
        "width1": "eta_weight: 5.0, leakage: 0.0, initial_width: [1.0]",
        "width03": "eta_weight: 5.0, leakage: 0.0, initial_width: [0.3]",
        "constant": "eta_weight: 5.0, leakage: 0.0, consequent_inputs: []",
        "constant_1rule": "eta_weight: 5.0, leakage: 0.0, consequent_inputs: [], "
                          "max_rules: 1",
        "q_qdot": "eta_weight: 5.0, leakage: 0.0, inputs: [q, q_dot], "
                  "initial_width: [0.5, 1.0]",
        "signal_e": "eta_weight: 5.0, leakage: 0.0, learning_signal: error",
        "leak": "eta_weight: 5.0, leakage: 0.0001",
        "eta5_1rule": "eta_weight: 5.0, leakage: 0.0, max_rules: 1",
    },
    2: {  # around the best of round 1
        "w1_eta10": "initial_width: [1.0], eta_weight: 10.0, leakage: 0.0",
        "w07_eta10": "initial_width: [0.7], eta_weight: 10.0, leakage: 0.0",
        "w05_eta10_leak": "eta_weight: 10.0, leakage: 0.0001",
        "w05_eta20": "eta_weight: 20.0, leakage: 0.0",
        "w1_eta10_1rule": "initial_width: [1.0], eta_weight: 10.0, leakage: 0.0, "
                          "max_rules: 1",
    },
}
MODEL_ERROR = ("mass_under_30", "mass_over_30", "payload_5kg", "minjerk_mass_under_30")


def summary(records, labels: list[str], one_rule: str) -> list[str]:
    groups = group(records)
    scenarios = sorted({r.scenario for r in records})
    lines = ["| variant | geo. mean ×smc | worst ×smc | worst ×smc, model error | worst "
             f"×{one_rule}, model error | worst ×smc, 5.2 | max rules |",
             "|---|--:|--:|--:|--:|--:|--:|"]
    for label in labels:
        ratio, model, one, paper, rules = [], [], [], [], [0]
        for scenario in scenarios:
            mine = mean_std(groups[(scenario, label)], "rmse_after_transient")[0]
            ratio += list(mine / mean_std(groups[(scenario, "smc")], "rmse_after_transient")[0])
            if scenario in MODEL_ERROR:
                model += ratio[-len(mine):]
                base = mean_std(groups[(scenario, one_rule)], "rmse_after_transient")[0]
                one += list(mine / base)
            if scenario == "control_paper_5_2":
                paper += ratio[-len(mine):]
            rules += [r.summary.get("max_rules_seen", 0) for r in groups[(scenario, label)]]
        finite = [v for v in ratio if math.isfinite(v)]
        lines.append(
            f"| {label} | {math.exp(np.mean(np.log(finite))):.4f} | {max(ratio):.3f} | "
            f"{max(model):.4f} | {max(one):.2f} | {max(paper):.4f} | {max(rules)} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--round", type=int, choices=sorted(ROUNDS), default=1)
    parser.add_argument("--out", default="out/sweep_fuzzy_defaults")
    args = parser.parse_args()
    variants = [f"{label}=t2:{{fuzzy: {{{EARLIER_DEFAULTS}, {keys}}}}}"
                for label, keys in ROUNDS[args.round].items()]
    one_rule = [label for label in ROUNDS[args.round] if label.endswith("1rule")][-1]
    records, _ = run_suite(Path(args.out) / f"round{args.round}", controllers=["smc", "smc_i"],
                           seeds=args.seeds, jobs=args.jobs, variants=variants)
    print("\n".join(summary(records, ["smc_i", *ROUNDS[args.round]], one_rule)))


if __name__ == "__main__":
    main()
