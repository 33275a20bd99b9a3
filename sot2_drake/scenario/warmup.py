"""Compiling (or loading) every kernel a run may use, before any run: ``sot2-drake warm-up``.

Each kernel module's ``warm_up()`` compiles its entry points
(:data:`~sot2_drake.systems.kernels.WARM_UP_MODULES`); the compensator's whole period is then
compiled for the arrays Drake passes it by building a short run of each fuzzy configuration
and evaluating its first update (:data:`WARM_UP_RUNS`). With a warm cache all of it loads in a
few seconds; on a cold one (a fresh install) it takes about 1½ minutes, once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field

from sot2_drake.core.jit import AVAILABLE
from sot2_drake.scenario.schema import scenario_from_text
from sot2_drake.systems.kernels import (
    WARM_UP_MODULES,
    CompileWatch,
    kernel_label,
    quiet,
    warm_up_modules,
)

WARM_UP_RUNS: dict[str, str] = {
    "t1 and t2 (the general defaults, with the residual fit)": "controller: t2",
    "t1 and t2 (the paper's pipeline)": "controller: t2\nfuzzy: {preset: paper}",
}
"""The short runs whose first update compiles the compensator's period: label → scenario
YAML (the paper arm, two control periods)."""

_RUN_TEMPLATE = ("arm: !PaperArmConfig {{}}\n{text}\nduration: 0.002\n"
                 "metrics: {{transient: 0.0}}\nlogging: {{signals: [tracking_error]}}\n")


@dataclass
class WarmUpReport:
    """What :func:`warm_up_kernels` did: per item (a module's label or a run's), whether it
    ``compiled`` or ``loaded``, and the seconds."""

    items: list[tuple[str, str, float]] = field(default_factory=list)
    compiled: int = 0
    """Functions numba compiled (0: everything came from the cache)."""
    seconds: float = 0.0


def warm_up_kernels(
    starting: Callable[[str], None] | None = None,
    done: Callable[[str, str, float], None] | None = None,
    announce: bool = False,
) -> WarmUpReport:
    """Compiles (or loads from numba's cache) every kernel a run may use: each module's
    entry points, then the compensator's period for each fuzzy configuration. ``starting``
    (label) is called before each item, ``done`` (label, ``"compiled"`` | ``"loaded"``,
    seconds) after it. ``announce``: say on stderr what compiles, one line per kernel module
    (:class:`~sot2_drake.systems.kernels.CompileWatch`), silent when everything loads.
    Without numba it does nothing."""
    from sot2_drake.scenario.wiring import simulate  # wiring imports this layer's loaders

    report = WarmUpReport()
    if not AVAILABLE:
        return report
    begin = time.perf_counter()

    def item(label: str, work: Callable[[], object], module: bool) -> None:
        if starting is not None:
            starting(label)
        start = time.perf_counter()
        says = announce and module  # a run's own watches announce its compilations
        with nullcontext() if announce else quiet(), CompileWatch(
                **({} if says else {"announce": None})) as watch:
            work()
        seconds = time.perf_counter() - start
        status = "compiled" if watch.compiled else "loaded"
        report.items.append((label, status, seconds))
        report.compiled += watch.compiled
        if done is not None:
            done(label, status, seconds)

    for name in WARM_UP_MODULES:
        item(f"{kernel_label(name)} ({name})", lambda name=name: warm_up_modules(only=(name,)),
             True)
    for label, text in WARM_UP_RUNS.items():
        scenario = scenario_from_text(_RUN_TEMPLATE.format(text=text), "<warm-up>")
        item(f"the compensator's period for {label}", lambda s=scenario: simulate(s), False)
    report.seconds = time.perf_counter() - begin
    return report
