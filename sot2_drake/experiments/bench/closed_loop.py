"""Part 2 of the bench: the closed loop of scenario 5.2 per controller (real-time factors,
the longest updates, garbage-collector pauses), interleaved rounds."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

import sot2_drake.systems.controllers as controllers
from sot2_drake.experiments.bench.common import (
    CLOSED_LOOP_CONTROLLERS,
    PAPER_UPDATE_BUDGET_US,
    BenchSettings,
    closed_loop_scenario,
)
from sot2_drake.scenario.loggers import SUMMARY_LOGS
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.smc import SlidingModeController, SlidingModeControllerDiagram


@contextmanager
def timed_updates() -> Iterator[dict[str, list[tuple[float, int, int, int, int]]]]:
    """Patches the compensator's and the compiled SMC's update callbacks (for systems built
    inside the ``with``: a LeafSystem binds its callback when constructed) to record
    (simulated time, duration ns, start ns, thread CPU ns, thread CPU clock at the start) of
    every call; restores the classes after. A wall time well above the CPU time is time the
    thread was not running (preempted)."""
    records: dict[str, list[tuple[float, int, int, int, int]]] = {"compensator": [], "smc": []}
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    patched = ((FuzzyCompensator, records["compensator"]),
               (SlidingModeController, records["smc"]))
    originals = [cls._update for cls, _ in patched]

    def timed(original, log):
        def update(self, context, discrete_state):
            c0 = cpu()
            t0 = clock()
            original(self, context, discrete_state)
            elapsed = clock() - t0
            used = cpu() - c0
            log.append((context.get_time(), elapsed, t0, used, c0))

        return update

    for (cls, log), original in zip(patched, originals, strict=True):
        cls._update = timed(original, log)
    try:
        yield records
    finally:
        for (cls, _), original in zip(patched, originals, strict=True):
            cls._update = original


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


def _periods(log: list[tuple]) -> list[tuple]:
    """Each control period's whole wall and thread CPU time, from one compensator update's
    start to the next (the plant's integration, the compiled SMC, the loggers and the
    compensator: everything a period costs), as (time, ns, start, CPU ns) rows for
    :func:`_update_stats`."""
    return [(t, later - start, start, cpu_later - cpu_start)
            for (t, _, start, _, cpu_start), (_, _, later, _, cpu_later)
            in zip(log, log[1:], strict=False)]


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
        with timed_updates() as records:
            built = build_diagram(scenario, SUMMARY_LOGS)
        with gc_pauses() as pauses:
            result = simulate(scenario, built)
        period = scenario.control_period
        if not records["smc"]:  # an SMC that is a Diagram of Drake systems: nothing to wrap
            del records["smc"]
        records["smc_plus_compensator"] = _per_period_sum(*records.values())
        longest = {name: _update_stats(log_, period) for name, log_ in records.items()}
        updates = records["compensator"]
        longest["whole_period"] = _update_stats(_periods(updates), period)
        loop = (updates[0][2], updates[-1][2] + updates[-1][1])  # the first and last update
        for name in records:
            longest[name]["share_of_wall"] = longest[name]["total_s"] / result.wall_time_s
        longest["whole_period"]["share_of_wall"] = (
            longest["whole_period"]["total_s"] / result.wall_time_s)
        out["longest_update"] = {
            "wall_s": result.wall_time_s,
            "realtime_factor": result.realtime_factor,
            "paper_budget_us": PAPER_UPDATE_BUDGET_US,
            **longest,
            "gc": _gc_stats(pauses, loop),
            "gc_whole_simulate": _gc_stats(pauses),
            "longest_updates": {name: _longest(log_, pauses) for name, log_ in records.items()},
        }
        log(f"bench: instrumented t2 run: longest compensator update "
            f"{longest['compensator']['max_us']:.0f} µs, longest period "
            f"{longest['whole_period']['max_us']:.0f} µs")
    return out


# --------------------------------------------------------------------------------------------
# Part 3: pyit2fls
