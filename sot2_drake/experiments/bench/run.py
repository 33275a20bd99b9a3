"""``sot2-drake bench``: runs the five parts and gathers one JSON-ready result."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import os
import platform
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from sot2_drake.experiments.bench.closed_loop import bench_closed_loop
from sot2_drake.experiments.bench.common import BenchSettings, scenario_path
from sot2_drake.experiments.bench.evolving import bench_evolving
from sot2_drake.experiments.bench.floor import bench_floor
from sot2_drake.experiments.bench.inference import bench_pyit2fls
from sot2_drake.experiments.bench.report import evaluate_targets, update_ratios
from sot2_drake.experiments.bench.scaling import bench_scaling
from sot2_drake.experiments.bench.updates import bench_updates, robot_scenarios
from sot2_drake.scenario.schema import (
    load_scenario,
)


def _load_average() -> list[float] | None:
    try:
        return [float(v) for v in os.getloadavg()]
    except OSError:
        return None


def run_bench(
    quick: bool = False,
    diagrams: str | Path = "diagrams",
    log: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """Runs the five parts; returns everything as a JSON-ready dict (see the module doc)."""
    settings = BenchSettings.make(quick)
    path = scenario_path(diagrams)
    scenario = load_scenario(path)
    started = time.perf_counter()
    meta = {
        "quick": quick,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "drake": importlib.metadata.version("drake"),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_start": _load_average(),
        "settings": dataclasses.asdict(settings),
        "simulator_path": (
            "Diagram.EvalUniquePeriodicDiscreteUpdate after Context.SetTime (Drake's event "
            "dispatch into the Python callback; the update is computed, not applied)"
        ),
        "structure": "alpha_grow = k_d/2, alpha_prune = (1 + k_d)/2 around the bank's index; "
                     "checked: change == 0 and num_rules == K after timing",
    }
    log("bench: 1/5 controller updates")
    robots, skipped = robot_scenarios(diagrams)
    meta["robot_arms"] = list(robots)
    if skipped:
        meta["robot_arms_skipped"] = skipped
        log(f"bench: real arms skipped: {skipped}")
    updates, breakdown = bench_updates(scenario, settings, robots)
    updates += bench_evolving(scenario, settings)
    log("bench: 2/5 closed loop of scenario 5.2")
    closed = bench_closed_loop(path, settings, log)
    log("bench: 3/5 IT2 inference against pyit2fls")
    it2 = bench_pyit2fls(scenario, settings)
    if not it2["available"]:
        log(f"bench: {it2['message']}")
    log("bench: 4/5 scaling")
    scaling = bench_scaling(scenario, settings)
    log("bench: 5/5 the closed loop's floor")
    floor = bench_floor(path, settings, log)
    meta["load_average_end"] = _load_average()
    meta["elapsed_s"] = time.perf_counter() - started
    results = {
        "meta": meta,
        "updates": updates,
        "update_ratios": update_ratios(updates),
        "breakdown": breakdown,
        "closed_loop": closed,
        "pyit2fls": it2,
        "scaling": scaling,
        "floor": floor,
    }
    results["targets"] = evaluate_targets(results)
    return results
