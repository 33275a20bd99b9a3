"""simulate(): the diagram's objects are frozen out of the garbage collector during the run."""

from __future__ import annotations

import gc

from sot2_drake.scenario.schema import scenario_from_text
from sot2_drake.scenario.wiring import build_diagram, simulate


def test_the_run_collects_only_what_it_allocates():
    """Every collection during the run sees the diagram's objects frozen (gc.freeze after the
    build), and they are handed back to the collector afterwards."""
    seen: list[int] = []

    def callback(phase: str, info: dict) -> None:
        if phase == "start":
            seen.append(gc.get_freeze_count())

    scenario = scenario_from_text("controller: t2\nduration: 0.2\nmetrics: {transient: 0.1}\n")
    built = build_diagram(scenario)
    before = gc.get_freeze_count()
    thresholds = gc.get_threshold()
    gc.set_threshold(2)  # a collection every few allocations, so some fall inside the run
    gc.callbacks.append(callback)
    try:
        result = simulate(scenario, built)
    finally:
        gc.callbacks.remove(callback)
        gc.set_threshold(*thresholds)
    assert result.status == "ok"
    # collections before the freeze (simulate's own full one among them), then the run's, all
    # with the diagram frozen, then those after it (the logs copied out, nothing frozen)
    during = [i for i, count in enumerate(seen) if count != before]
    assert len(during) >= 3, seen  # observed 33–58 of 47–71 with the threshold at 2
    assert during == list(range(during[0], during[-1] + 1))
    assert min(seen[i] for i in during) > before + 1000  # observed: 156568 objects frozen
    assert gc.get_freeze_count() == before
