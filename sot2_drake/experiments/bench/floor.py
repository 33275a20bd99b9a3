"""Part 5 of the bench: what one 1 ms period of the closed loop costs before any controller.

The closed loop of scenario 5.2 runs Drake's RK3 at the control period: three derivative
evaluations of the plant per period, and at each stage Drake's cache invalidation walks every
system downstream of the time and the state (``DependencyTracker::NotifySubscribers``), so a
system costs the loop something at every stage even when nothing reads it then. This part
measures that floor piece by piece, each configuration simulated alone, rounds interleaved:

* the paper arm's MultibodyPlant alone (a zero torque through a ``ZeroOrderHold`` at the
  period: the events a controlled loop has), then with 10 and 40 unconnected ``Gain`` s beside
  it (the cost of a leaf system that only exists) and with 20 ``Gain`` s chained on its state,
  flat and split into 10 sub-diagrams (the cost of a nested Diagram);
* scenario 5.2 with ``idc`` (no Python system), ``smc`` and ``t2`` as the paper's runs log it,
  without its two disturbances, and without the divergence monitor (a Python callback after
  every step).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Gain, ZeroOrderHold

from sot2_drake.experiments.bench.common import BenchSettings, closed_loop_scenario
from sot2_drake.scenario.loggers import SUMMARY_LOGS
from sot2_drake.scenario.schema import Scenario, with_overrides
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.arm import paper_arm_links, populate_serial_arm
from sot2_drake.systems.controllers import CONTROLLERS

FLOOR_DURATION_S = 10.0
"""Simulated seconds per configuration (at most the bench's closed-loop duration)."""
UNCONNECTED_GAINS = (10, 40)
CHAINED_GAINS, SUB_DIAGRAMS = 20, 10


def _plant_diagram(unconnected: int = 0, chained: int = 0, groups: int = 0,
                   period: float = 0.001) -> DiagramBuilder:
    """The paper arm with a held zero torque; ``unconnected`` Gains beside it, or ``chained``
    Gains on its state, flat (``groups`` = 0) or split evenly into ``groups`` sub-diagrams."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    populate_serial_arm(plant, paper_arm_links())
    plant.Finalize()
    n = plant.num_velocities()
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
    hold = builder.AddSystem(ZeroOrderHold(period, n))
    builder.Connect(zero.get_output_port(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), plant.get_actuation_input_port())
    for _ in range(unconnected):
        builder.AddSystem(Gain(1.0, 2 * n))
    port = plant.get_state_output_port()
    if chained and not groups:
        for _ in range(chained):
            gain = builder.AddSystem(Gain(1.0, 2 * n))
            builder.Connect(port, gain.get_input_port())
            port = gain.get_output_port()
    for _ in range(groups):
        inner = DiagramBuilder()
        gains = [inner.AddSystem(Gain(1.0, 2 * n)) for _ in range(chained // groups)]
        for a, b in zip(gains, gains[1:], strict=False):
            inner.Connect(a.get_output_port(), b.get_input_port())
        inner.ExportInput(gains[0].get_input_port())
        inner.ExportOutput(gains[-1].get_output_port())
        group = builder.AddSystem(inner.Build())
        builder.Connect(port, group.get_input_port())
        port = group.get_output_port()
    return builder


def _simulated_plant(builder: DiagramBuilder, duration: float, period: float) -> float:
    """Wall seconds to simulate ``builder``'s diagram for ``duration`` with RK3 at ``period``."""
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(SimulatorConfig(integration_scheme="runge_kutta3",
                                         max_step_size=period, use_error_control=False),
                         simulator)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - start


def _scenario_variants(path: Path, duration: float) -> dict[str, Scenario]:
    base = closed_loop_scenario(path, "idc", duration)
    quiet = dataclasses.replace(base.disturbances, **{
        name: dataclasses.replace(getattr(base.disturbances, name), enabled=False)
        for name in ("base_jitter", "signal_interference")})
    unmonitored = dataclasses.replace(base.metrics, divergence_bound=math.inf)
    variants = {}
    for controller in ("idc", "smc", "t2"):
        if controller not in CONTROLLERS:
            continue
        scenario = with_overrides(base, controller=controller)
        variants[f"5.2 {controller}"] = scenario
        variants[f"5.2 {controller}, no disturbances"] = dataclasses.replace(
            scenario, disturbances=quiet)
        variants[f"5.2 {controller}, no divergence monitor"] = dataclasses.replace(
            scenario, metrics=unmonitored)
    return variants


def bench_floor(path: Path, settings: BenchSettings, log: Callable[[str], None]
                ) -> dict[str, Any]:
    """Part 5: µs per control period of each configuration (the module docstring), the
    median over interleaved rounds, and the costs they imply."""
    duration = min(FLOOR_DURATION_S, settings.duration)
    scenarios = _scenario_variants(path, duration)
    period = next(iter(scenarios.values())).control_period
    plants = {"plant alone": {}}
    plants.update({f"plant + {k} unconnected Gains": {"unconnected": k}
                   for k in UNCONNECTED_GAINS})
    plants[f"plant + {CHAINED_GAINS} chained Gains, flat"] = {"chained": CHAINED_GAINS}
    plants[f"plant + {CHAINED_GAINS} chained Gains in {SUB_DIAGRAMS} sub-diagrams"] = {
        "chained": CHAINED_GAINS, "groups": SUB_DIAGRAMS}
    runs: dict[str, Callable[[], float]] = {
        name: (lambda kw=kw: _simulated_plant(_plant_diagram(**kw, period=period), duration,
                                              period))
        for name, kw in plants.items()}
    for name, scenario in scenarios.items():
        runs[name] = lambda s=scenario: simulate(s, build_diagram(s, SUMMARY_LOGS)).wall_time_s
    walls: dict[str, list[float]] = {name: [] for name in runs}
    names = list(runs)
    for round_index in range(settings.rounds):
        shift = round_index % len(names)
        for name in names[shift:] + names[:shift]:
            walls[name].append(runs[name]())
        log(f"bench: floor round {round_index + 1}/{settings.rounds}")
    periods = duration / period
    rows = {name: {"wall_s": values,
                   "us_per_period": float(np.median(values)) / periods * 1e6,
                   "realtime_factor": duration / float(np.median(values))}
            for name, values in walls.items()}
    us = {name: row["us_per_period"] for name, row in rows.items()}
    low, high = UNCONNECTED_GAINS
    implied = {
        "per_unconnected_leaf_us": (us[f"plant + {high} unconnected Gains"]
                                    - us[f"plant + {low} unconnected Gains"]) / (high - low),
        "per_sub_diagram_us": (
            us[f"plant + {CHAINED_GAINS} chained Gains in {SUB_DIAGRAMS} sub-diagrams"]
            - us[f"plant + {CHAINED_GAINS} chained Gains, flat"]) / SUB_DIAGRAMS,
    }
    for controller in ("idc", "smc", "t2"):
        if f"5.2 {controller}" in us:
            whole = us[f"5.2 {controller}"]
            implied[f"{controller}_disturbances_us"] = whole - us[
                f"5.2 {controller}, no disturbances"]
            implied[f"{controller}_divergence_monitor_us"] = whole - us[
                f"5.2 {controller}, no divergence monitor"]
    return {"duration_s": duration, "rounds": settings.rounds, "configurations": rows,
            "implied": implied}
