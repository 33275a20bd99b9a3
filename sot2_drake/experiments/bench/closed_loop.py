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

from sot2_drake.experiments.bench.common import (
    CLOSED_LOOP_CONTROLLERS,
    PAPER_UPDATE_BUDGET_US,
    BenchSettings,
    closed_loop_scenario,
)
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.smc import SlidingModeController


@contextmanager
def timed_updates() -> Iterator[dict[str, list[tuple[float, int, int, int]]]]:
    """Patches the compensator's and the SMC's update callbacks (for systems built inside the
    ``with``: a LeafSystem binds its callback when constructed) to record (simulated time,
    duration ns, start ns, thread CPU ns) of every call; restores the classes after. A wall
    time well above the CPU time is time the thread was not running (preempted)."""
    records: dict[str, list[tuple[float, int, int, int]]] = {"compensator": [], "smc": []}
    originals = {FuzzyCompensator: FuzzyCompensator._update,
                 SlidingModeController: SlidingModeController._update}
    clock, cpu = time.perf_counter_ns, time.thread_time_ns

    def wrap(original: Callable, log: list) -> Callable:
        def timed(self, context, discrete_state):
            c0 = cpu()
            t0 = clock()
            original(self, context, discrete_state)
            elapsed = clock() - t0
            used = cpu() - c0
            log.append((context.get_time(), elapsed, t0, used))

        return timed

    FuzzyCompensator._update = wrap(originals[FuzzyCompensator], records["compensator"])
    SlidingModeController._update = wrap(originals[SlidingModeController], records["smc"])
    try:
        yield records
    finally:
        for cls, original in originals.items():
            cls._update = original


@contextmanager
def idle_controllers() -> Iterator[None]:
    """Replaces the compensator's and the SMC's update callbacks by no-ops (for systems built
    inside the ``with``): their state, and so the torque, is held at its initial value. The
    diagram's cost without the controllers' work: the floor of the closed loop's wall time."""
    originals = {FuzzyCompensator: FuzzyCompensator._update,
                 SlidingModeController: SlidingModeController._update}

    def idle(self, context, discrete_state) -> None:
        return None

    for cls in originals:
        cls._update = idle
    try:
        yield
    finally:
        for cls, original in originals.items():
            cls._update = original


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


def _gc_stats(pauses: list[tuple[int, int, int]]) -> dict[str, Any]:
    """Collections per generation, their total and their longest pause."""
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
    for t, elapsed, start, used in sorted(log, key=lambda r: r[1], reverse=True)[:count]:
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


def _per_period(records: dict[str, list[tuple]], period: float) -> list[tuple]:
    """SMC + compensator time in each control period (the controller's work per tick)."""
    total: dict[int, list[int]] = {}
    for log in records.values():
        for t, ns, _, used in log:
            entry = total.setdefault(int(round(t / period)), [0, 0])
            entry[0] += ns
            entry[1] += used
    return sorted((key * period, ns, 0, used) for key, (ns, used) in total.items())


def bench_closed_loop(
    path: Path, settings: BenchSettings, log: Callable[[str], None]
) -> dict[str, Any]:
    """Part 2: real-time factors, t2/idc, and the longest single update of a t2 run."""
    controllers = [c for c in CLOSED_LOOP_CONTROLLERS if c in CONTROLLERS]
    skipped = [c for c in CLOSED_LOOP_CONTROLLERS if c not in CONTROLLERS]
    walls: dict[str, list[float]] = {c: [] for c in controllers}
    rules: dict[str, Any] = {}
    duration = settings.duration
    for round_index in range(settings.rounds):
        shift = round_index % len(controllers)
        for controller in controllers[shift:] + controllers[:shift]:
            scenario = closed_loop_scenario(path, controller, duration)
            result = simulate(scenario, build_diagram(scenario))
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
    periods = duration / closed_loop_scenario(path, controllers[0], duration).control_period
    for controller, values in walls.items():
        median = float(np.median(values))
        out["controllers"][controller] = {
            "wall_s": values,
            "median_wall_s": median,
            "realtime_factor": duration / median,
            "wall_per_period_us": median / periods * 1e6,
            **rules.get(controller, {}),
        }
    if "t2" in walls and "idc" in walls:
        ratios = [a / b for a, b in zip(walls["t2"], walls["idc"], strict=True)]
        out["t2_over_idc"] = {"per_round": ratios, "median": float(np.median(ratios))}
    if "smc" in walls and "t2" in walls:
        ratios = [a / b for a, b in zip(walls["t2"], walls["smc"], strict=True)]
        out["t2_over_smc"] = {"per_round": ratios, "median": float(np.median(ratios))}
    if "t2" in CONTROLLERS:
        scenario = closed_loop_scenario(path, "t2", duration)
        with timed_updates() as records:
            built = build_diagram(scenario)
        with gc_pauses() as pauses:
            result = simulate(scenario, built)
        period = scenario.control_period
        combined = _per_period(records, period)
        longest = {name: _update_stats(log_, period) for name, log_ in records.items()}
        longest["smc_plus_compensator"] = _update_stats(combined, period)
        for stats in longest.values():
            stats["share_of_wall"] = stats["total_s"] / result.wall_time_s
        out["longest_update"] = {
            "wall_s": result.wall_time_s,
            "realtime_factor": result.realtime_factor,
            "paper_budget_us": PAPER_UPDATE_BUDGET_US,
            **longest,
            "gc": _gc_stats(pauses),
            "longest_updates": {name: _longest(log_, pauses) for name, log_ in records.items()},
        }
        log(f"bench: instrumented t2 run: longest update "
            f"{longest['smc_plus_compensator']['max_us']:.0f} µs")
        with idle_controllers():
            built = build_diagram(scenario)
        idle = simulate(scenario, built)
        out["t2_diagram_with_idle_controllers"] = {
            "wall_s": idle.wall_time_s,
            "realtime_factor": idle.realtime_factor,
            "wall_per_period_us": idle.wall_time_s / periods * 1e6,
        }
    return out


# --------------------------------------------------------------------------------------------
# Part 3: pyit2fls
