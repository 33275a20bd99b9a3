"""The sweep behind the paper preset's rates (docs/fuzzy.md, "The paper preset").

Scenario 5.2 (base jitter + signal interference, 20 s) with T2-SOFNNEC, over the weight
learning rate η_ω (an integral gain per 1 ms cycle) and the index's experience scale e_s, one
seed; prints the RMSE after the transient (t >= 2 s) per joint and the rule counts, next to
plain SMC. Takes a few minutes on 2 cores:

    python examples/sweep_paper_preset.py [--seeds N] [--jobs J]
"""

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from sot2_drake.scenario.schema import load_scenario
from sot2_drake.scenario.wiring import SimulationError, simulate

SCENARIO = Path(__file__).resolve().parents[1] / "diagrams" / "paper_5_2_jitter_interference.yaml"
ETA_WEIGHTS = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
EXPERIENCE_SCALES = (0.03, 0.1, 1.0)


def run(job: tuple[str, float, float, int]) -> tuple:
    controller, eta, scale, seed = job
    scenario = load_scenario(SCENARIO)
    fuzzy = dataclasses.replace(scenario.fuzzy, eta_weight=eta, experience_scale=scale)
    scenario = dataclasses.replace(scenario, controller=controller, fuzzy=fuzzy, seed=seed)
    try:
        result = simulate(scenario)
    except SimulationError:
        return job, None, None
    return job, result.metrics.rmse_after_transient, result.rule_counts()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    jobs = [("smc", 0.0, 1.0, seed) for seed in range(args.seeds)]
    jobs += [("t2", eta, scale, seed) for scale in EXPERIENCE_SCALES for eta in ETA_WEIGHTS
             for seed in range(args.seeds)]
    results: dict[tuple[str, float, float], list] = {}
    with ProcessPoolExecutor(args.jobs) as pool:
        for (controller, eta, scale, _), rmse, rules in pool.map(run, jobs):
            results.setdefault((controller, eta, scale), []).append((rmse, rules))
    print("| controller | η_ω | e_s | RMSE t≥2 s, joints 1/2/3 (rad) | rules final / max |")
    print("|---|---|---|---|---|")
    for (controller, eta, scale), runs in results.items():
        if any(rmse is None for rmse, _ in runs):
            print(f"| {controller} | {eta:g} | {scale:g} | diverged | |")
            continue
        mean = np.mean([rmse for rmse, _ in runs], axis=0)
        rules = runs[0][1]
        counts = f"{rules['final_rules']} / {rules['max_rules_seen']}" if rules else ""
        label = "—" if controller == "smc" else f"{eta:g}"
        scale_label = "—" if controller == "smc" else f"{scale:g}"
        print(f"| {controller} | {label} | {scale_label} | "
              + " / ".join(f"{v:.4f}" for v in mean) + f" | {counts} |")


if __name__ == "__main__":
    main()
