"""Part 2 of the bench: the closed loop of scenario 5.2 per controller (real-time factors,
the longest updates, garbage-collector pauses), interleaved rounds."""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

import sot2_drake.systems.controllers as controllers
from sot2_drake.experiments.bench.common import (
    CLOSED_LOOP_CONTROLLERS,
    PAPER_UPDATE_BUDGET_US,
    BenchSettings,
    closed_loop_scenario,
)
from sot2_drake.scenario.divergence import divergence_monitor
from sot2_drake.scenario.loggers import SUMMARY_LOGS
from sot2_drake.scenario.plant_side import run_segments
from sot2_drake.scenario.schema import Scenario
from sot2_drake.scenario.wiring import BuiltDiagram, build_diagram, simulate
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.smc import (
    SlidingModeController,
    SlidingModeControllerDiagram,
    latch_initial_samples,
)

Record = tuple[float, int, int, int, int]
"""(simulated time, duration ns, start ns, thread CPU ns, thread CPU clock at the start)."""


def timed_run(scenario: Scenario, built: BuiltDiagram) -> tuple[dict[str, list[Record]], float]:
    """Simulates ``built`` as :func:`~sot2_drake.scenario.wiring.simulate` does (the
    simulator configuration, the seed, the initial state and samples, the divergence monitor,
    the diagram frozen out of the collector) but one control period at a time, with public
    calls only, recording:

    - ``whole_period``: each ``Simulator.AdvanceTo`` over one period (the plant's
      integration, the controllers' updates, the loggers: everything a period costs);
    - ``compensator`` and ``smc``: before each period, the controller's update evaluated once
      more, at the state the period's own update then sees (its
      ``EvalUniquePeriodicDiscreteUpdate`` on the live context: Drake's dispatch into the
      update, computed, not applied; the port values it reads stay cached for the period's
      own update). The compiled SMC only: a Diagram of Drake systems has no one update.

    Returns the records and the wall time of the loop (s). A wall time well above the CPU
    time is time the thread was not running (preempted)."""
    diagram, plant = built.diagram, built.plant
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(scenario.seed))
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context),
                                    built.initial_state())
    latch_initial_samples(diagram, context)
    diverged: list[tuple[float, str]] = []
    if built.tracking_error is not None and scenario.metrics.divergence_bound != math.inf:
        simulator.set_monitor(divergence_monitor(context, diagram, plant, built.tracking_error,
                                                 scenario.metrics.divergence_bound, diverged))
    probes = {}
    for system in diagram.GetSystems():
        if isinstance(system, FuzzyCompensator):
            probes["compensator"] = system
        elif isinstance(system, SlidingModeController):
            probes["smc"] = system
    updates = [(probe.EvalUniquePeriodicDiscreteUpdate, probe.GetMyContextFromRoot(context))
               for probe in probes.values()]
    records: dict[str, list[Record]] = {name: [] for name in probes}
    records["whole_period"] = []
    logs = [records[name] for name in probes]
    periods, clock, cpu = records["whole_period"], time.perf_counter_ns, time.thread_time_ns
    period = scenario.control_period
    gc.collect()
    gc.freeze()
    start = time.perf_counter()
    try:
        simulator.Initialize()
        steps = int(round(scenario.duration / period))
        segments = iter(run_segments(built.switches, scenario.duration))
        until, action = next(segments)
        for k in range(steps):
            now = context.get_time()
            for (evaluate, local), log in zip(updates, logs, strict=True):
                c0, t0 = cpu(), clock()
                evaluate(local)
                log.append((now, clock() - t0, t0, cpu() - c0, c0))
            c0, t0 = cpu(), clock()
            simulator.AdvanceTo(min((k + 1) * period, until))
            periods.append((now, clock() - t0, t0, cpu() - c0, c0))
            if diverged:
                break
            if context.get_time() >= until and action is not None:
                action(context)
                until, action = next(segments)
    finally:
        gc.unfreeze()
    return records, time.perf_counter() - start


def _per_period_sum(*logs: list[tuple]) -> list[tuple]:
    """The updates of each control period (the same simulated time) summed: wall and CPU ns,
    the earliest start, as rows for :func:`_update_stats` (the SMC + compensator update)."""
    periods: dict[float, list] = {}
    for log in logs:
        for t, elapsed, start, used, cpu_start in log:
            row = periods.setdefault(t, [t, 0, start, 0, cpu_start])
            row[1] += elapsed
            row[2] = min(row[2], start)
            row[3] += used
    return [tuple(row) for _, row in sorted(periods.items())]


@contextmanager
def drake_systems_smc() -> Iterator[None]:
    """Scenarios built inside the ``with`` get the
    :class:`~sot2_drake.systems.smc.SlidingModeControllerDiagram` of Drake systems instead of
    the compiled LeafSystem: the before/after of the closed loop, side by side."""
    original = controllers.make_sliding_mode_controller
    controllers.make_sliding_mode_controller = SlidingModeControllerDiagram
    try:
        yield
    finally:
        controllers.make_sliding_mode_controller = original


@contextmanager
def gc_pauses() -> Iterator[list[tuple[int, int, int]]]:
    """Records (start ns, stop ns, generation) of every garbage collection inside the ``with``."""
    pauses: list[tuple[int, int, int]] = []
    clock = time.perf_counter_ns
    started = [0]

    def callback(phase: str, info: dict) -> None:
        if phase == "start":
            started[0] = clock()
        else:
            pauses.append((started[0], clock(), int(info.get("generation", -1))))

    gc.callbacks.append(callback)
    try:
        yield pauses
    finally:
        gc.callbacks.remove(callback)


def _gc_stats(pauses: list[tuple[int, int, int]], window: tuple[int, int] | None = None
              ) -> dict[str, Any]:
    """Collections per generation, their total and their longest pause; with ``window``
    (start, stop ns), only those that began inside it."""
    if window is not None:
        pauses = [p for p in pauses if window[0] <= p[0] <= window[1]]
    us = np.array([(b - a) / 1000.0 for a, b, _ in pauses])
    return {
        "collections": {str(g): sum(1 for *_, gen in pauses if gen == g) for g in (0, 1, 2)},
        "total_ms": float(us.sum() / 1000.0) if us.size else 0.0,
        "longest_pause_us": float(us.max()) if us.size else 0.0,
    }


def _longest(log: list[tuple], pauses: list[tuple[int, int, int]], count: int = 5) -> list[dict]:
    """The ``count`` longest updates: simulated time, wall and thread-CPU µs, and how much of
    that wall time a garbage collection took."""
    rows = []
    for t, elapsed, start, used, *_ in sorted(log, key=lambda r: r[1], reverse=True)[:count]:
        stop = start + elapsed
        gc_ns = sum(min(b, stop) - max(a, start) for a, b, _ in pauses if a < stop and b > start)
        rows.append({"t_s": float(t), "wall_us": elapsed / 1000.0, "cpu_us": used / 1000.0,
                     "gc_us": gc_ns / 1000.0})
    return rows


def _update_stats(log: list[tuple], period: float) -> dict[str, Any]:
    t = np.array([r[0] for r in log])
    us = np.array([r[1] for r in log]) / 1000.0
    cpu = np.array([r[3] for r in log]) / 1000.0
    worst = int(np.argmax(us))
    later = t >= period * 0.5
    return {
        "updates": int(us.size),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "p999_us": float(np.percentile(us, 99.9)),
        "max_us": float(us[worst]),
        "max_at_s": float(t[worst]),
        "max_after_first_period_us": float(us[later].max()) if later.any() else float("nan"),
        "cpu_of_longest_us": float(cpu[worst]),
        "max_cpu_us": float(cpu.max()),
        "total_s": float(us.sum() / 1e6),
    }


REFERENCE_SUFFIX = " (Drake-systems SMC)"
"""Closed-loop rows run with :func:`drake_systems_smc`: the SMC before it was one compiled
LeafSystem."""
EVERY_LOGGER_SUFFIX = " (every logger)"
"""Closed-loop rows that log every signal (``sot2-drake run``'s default); the others log what
the paper's and the suite's runs log (:data:`~sot2_drake.scenario.loggers.SUMMARY_LOGS`)."""


def bench_closed_loop(
    path: Path, settings: BenchSettings, log: Callable[[str], None]
) -> dict[str, Any]:
    """Part 2: real-time factors, t2/idc, and the longest single update of a t2 run."""
    registered = [c for c in CLOSED_LOOP_CONTROLLERS if c in CONTROLLERS]
    skipped = [c for c in CLOSED_LOOP_CONTROLLERS if c not in CONTROLLERS]
    runs = registered + [c + suffix for suffix in (REFERENCE_SUFFIX, EVERY_LOGGER_SUFFIX)
                         for c in ("smc", "t2") if c in registered]
    walls: dict[str, list[float]] = {c: [] for c in runs}
    rules: dict[str, Any] = {}
    duration = settings.duration
    for round_index in range(settings.rounds):
        shift = round_index % len(runs)
        for controller in runs[shift:] + runs[:shift]:
            name = controller.removesuffix(REFERENCE_SUFFIX).removesuffix(EVERY_LOGGER_SUFFIX)
            scenario = closed_loop_scenario(path, name, duration)
            logs = None if controller.endswith(EVERY_LOGGER_SUFFIX) else SUMMARY_LOGS
            if controller.endswith(REFERENCE_SUFFIX):
                with drake_systems_smc():
                    built = build_diagram(scenario, logs)
            else:
                built = build_diagram(scenario, logs)
            result = simulate(scenario, built)
            walls[controller].append(result.wall_time_s)
            rules.setdefault(controller, result.rule_counts())
            log(f"bench: closed loop round {round_index + 1}/{settings.rounds} {controller}: "
                f"{result.realtime_factor:.1f}x real time")
    out: dict[str, Any] = {
        "scenario": path.stem,
        "duration_s": duration,
        "rounds": settings.rounds,
        "skipped": skipped,
        "controllers": {},
    }
    periods = duration / closed_loop_scenario(path, registered[0], duration).control_period
    for controller, values in walls.items():
        median = float(np.median(values))
        row = {
            "wall_s": values,
            "median_wall_s": median,
            "realtime_factor": duration / median,
            "wall_per_period_us": median / periods * 1e6,
            **rules.get(controller, {}),
        }
        if "idc" in walls:  # the all-compiled diagram: the floor every row is measured against
            ratios = [a / b for a, b in zip(values, walls["idc"], strict=True)]
            row["over_idc"] = {"per_round": ratios, "median": float(np.median(ratios))}
        out["controllers"][controller] = row
    if "t2" in walls and "idc" in walls:
        ratios = [a / b for a, b in zip(walls["t2"], walls["idc"], strict=True)]
        out["t2_over_idc"] = {"per_round": ratios, "median": float(np.median(ratios))}
    if "smc" in walls and "t2" in walls:
        ratios = [a / b for a, b in zip(walls["t2"], walls["smc"], strict=True)]
        out["t2_over_smc"] = {"per_round": ratios, "median": float(np.median(ratios))}
    if "t2" in CONTROLLERS:
        scenario = closed_loop_scenario(path, "t2", duration)
        built = build_diagram(scenario, SUMMARY_LOGS)
        with gc_pauses() as pauses:
            records, wall = timed_run(scenario, built)
        period = scenario.control_period
        whole = records.pop("whole_period")
        records["smc_plus_compensator"] = _per_period_sum(
            *(records[name] for name in ("compensator", "smc") if name in records))
        longest = {name: _update_stats(log_, period) for name, log_ in records.items()}
        longest["whole_period"] = _update_stats(whole, period)
        loop = (whole[0][2], whole[-1][2] + whole[-1][1])  # first start, last end
        for name in longest:
            longest[name]["share_of_wall"] = longest[name]["total_s"] / wall
        records["whole_period"] = whole
        out["longest_update"] = {
            "wall_s": wall,
            "realtime_factor": duration / wall,
            "paper_budget_us": PAPER_UPDATE_BUDGET_US,
            **longest,
            "gc": _gc_stats(pauses, loop),
            "gc_whole_run": _gc_stats(pauses),
            "longest_updates": {name: _longest(log_, pauses) for name, log_ in records.items()},
        }
        log(f"bench: instrumented t2 run: longest compensator update "
            f"{longest['compensator']['max_us']:.0f} µs, longest period "
            f"{longest['whole_period']['max_us']:.0f} µs")
    return out


# --------------------------------------------------------------------------------------------
# Part 3: pyit2fls
