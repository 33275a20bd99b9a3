"""Part 4 of the bench: how the T2 update scales with the number of joints and rules."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sot2_drake.experiments.bench.common import (
    SCALING_DOF,
    SCALING_DOF_RULES,
    SCALING_RULES,
    SCALING_RULES_DOF,
    BenchSettings,
    interleaved,
    timing_stats,
)
from sot2_drake.experiments.bench.updates import compensator_case
from sot2_drake.scenario.schema import (
    Scenario,
)


def _power_law(x: Sequence[float], y: Sequence[float]) -> dict[str, float]:
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    exponent, log_c = np.polyfit(lx, ly, 1)
    slope, intercept = np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)
    return {"exponent": float(exponent), "coefficient_us": float(math.exp(log_c)),
            "linear_slope_us": float(slope), "linear_intercept_us": float(intercept)}


def bench_scaling(scenario: Scenario, settings: BenchSettings) -> dict[str, Any]:
    """Part 4: the T2 update against the DOF (10 rules) and against R = K (3 DOF)."""
    configs = sorted({(n, SCALING_DOF_RULES) for n in SCALING_DOF}
                     | {(SCALING_RULES_DOF, k) for k in SCALING_RULES})
    cases: dict[str, Callable[[], object]] = {}
    built = []
    for n, k in configs:
        case = compensator_case(scenario, n, True, k, k, seed=200 + n + k)
        built.append(case)
        cases[f"{n}/{k}/simulator"] = case.simulator_update
        cases[f"{n}/{k}/core"] = case.core_update
    times = interleaved(cases, settings.scaling_samples, settings.block, seed=5)
    for case in built:
        case.check_structure()
    med = {key: timing_stats(t) for key, t in times.items()}

    def sweep(points: Sequence[tuple[int, int]], axis: str) -> dict[str, Any]:
        rows = []
        for n, k in points:
            rows.append({"dof": n, "rules": k, "max_rules": k,
                         "core_median_us": med[f"{n}/{k}/core"]["median_us"],
                         "core_p99_us": med[f"{n}/{k}/core"]["p99_us"],
                         "simulator_median_us": med[f"{n}/{k}/simulator"]["median_us"],
                         "simulator_p99_us": med[f"{n}/{k}/simulator"]["p99_us"]})
        xs = [r[axis] for r in rows]
        return {
            "axis": axis,
            "rows": rows,
            "fit_core": _power_law(xs, [r["core_median_us"] for r in rows]),
            "fit_simulator": _power_law(xs, [r["simulator_median_us"] for r in rows]),
        }

    return {
        "dof": sweep([(n, SCALING_DOF_RULES) for n in SCALING_DOF], "dof"),
        "rules": sweep([(SCALING_RULES_DOF, k) for k in SCALING_RULES], "rules"),
    }


def plot_scaling(scaling: dict[str, Any], path: str | Path) -> Path:
    """Log-log plot of the T2 update cost against DOF and against rules, with the fits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    path = Path(path)
    figure, axes = plt.subplots(1, 2, figsize=(10, 4))
    titles = {"dof": f"T2 update vs DOF ({SCALING_DOF_RULES} rules)",
              "rules": f"T2 update vs rules R = K ({SCALING_RULES_DOF} DOF)"}
    for ax, key in zip(axes, ("dof", "rules"), strict=True):
        sweep = scaling[key]
        xs = np.array([r[key] for r in sweep["rows"]], dtype=float)
        grid = np.geomspace(xs.min(), xs.max(), 50)
        for path_name, marker in (("simulator", "o"), ("core", "s")):
            ys = [r[f"{path_name}_median_us"] for r in sweep["rows"]]
            fit = sweep[f"fit_{path_name}"]
            line = ax.loglog(xs, ys, marker, label=f"{path_name} (exponent {fit['exponent']:.2f})")
            ax.loglog(grid, fit["coefficient_us"] * grid ** fit["exponent"], "-",
                      color=line[0].get_color(), alpha=0.6)
        ax.set_xticks(xs, [f"{v:g}" for v in xs])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(ScalarFormatter())
        ax.set_xlabel(key)
        ax.set_ylabel("median µs per update")
        ax.set_title(titles[key])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


# --------------------------------------------------------------------------------------------
# Targets, the whole run, the table
