"""Studies at scale (``sot2-drake sweep``): every run of a study on a Dask cluster.

Each task is one run: (the base scenario's text and the YAML layered on it, controller, seed)
→ a result record (:func:`run_task`). Tasks run on a Dask ``LocalCluster`` of single-threaded
worker processes (one per core) by default, or on any running Dask scheduler by address
(dask-scheduler/dask-worker, dask-jobqueue, Kubernetes): runs are processes, each building its
own diagram, because Drake's MonteCarloSimulation runs Python systems serially
(RobotLocomotion/drake#17363). Each worker process compiles (or loads) the fuzzy kernels once.
The engine is :mod:`~sot2_drake.experiments.engine`, the one under ``paper`` and ``suite`` too.

Every run's record is stored as soon as it finishes (:mod:`~sot2_drake.experiments.sweep_store`),
so ``--resume`` after an interrupt runs only the keys not stored. A run that raises is stored
with ``status: failed`` and the message, a run that diverges with ``status: diverged``; a
worker killed mid-run has its task rerun elsewhere by Dask, and the store keeps each key once.
Writes ``DIR/records.jsonl``, ``DIR/results.parquet`` and ``DIR/sweep.md``.
"""

import hashlib
import json
import os
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.engine import (
    DEFAULT_TIMEOUT,
    completed,
    engine,
    progress_line,
    warm_worker,
)
from sot2_drake.experiments.runner import resolve_controllers
from sot2_drake.experiments.study import Study, base_scenarios, load_study, points_for
from sot2_drake.experiments.sweep_store import ResultStore, mean_objective
from sot2_drake.scenario.schema import (
    Scenario,
    first_line,
    scenario_from_text,
    with_overrides,
    with_text,
)
from sot2_drake.scenario.wiring import simulate
from sot2_drake.systems.controllers import CONTROLLERS


def package_version() -> str:
    try:
        return metadata.version("sot2-drake")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class Task:
    """One run of a study, self-contained (a worker needs no file of the study)."""

    key: str
    scenario_path: str
    scenario_text: str
    """The base scenario file's text; ``layers`` are YAML layered on it in order."""
    layers: tuple[tuple[str, str], ...]
    controller: str
    label: str
    seed: int
    duration: float | None
    transient: float | None
    objective: str
    params: tuple[tuple[str, Any], ...] = field(default=())
    study: str = ""


def task_key(scenario_text: str, layers: Sequence[tuple[str, str]], controller: str, label: str,
             seed: int, duration: float | None, transient: float | None) -> str:
    """The store's key of a run: a hash of its scenario text after overrides, controller, seed
    and the package version."""
    text = json.dumps([scenario_text, [t for _, t in layers], controller, label, seed, duration,
                       transient, package_version()])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def task_scenario(task: Task) -> Scenario:
    """The scenario a task runs: the base text, its layers, then controller, seed, duration."""
    scenario = scenario_from_text(task.scenario_text, source=task.scenario_path)
    for label, text in task.layers:
        scenario = with_text(scenario, text, label)
    return with_overrides(scenario, controller=task.controller, seed=task.seed,
                          duration=task.duration, transient=task.transient)


def study_tasks(study: Study) -> list[Task]:
    """Every base scenario × parameter point × controller × seed, each scenario built and
    checked here, before the first run (a ScenarioError names the problem)."""
    controllers = resolve_controllers(study.controllers, list(CONTROLLERS))
    tasks = []
    for path, scenario in base_scenarios(study):
        text = path.read_text()
        for point in points_for(study, scenario):
            for label, controller, variant in controllers:
                layers = tuple((name, yaml) for name, yaml in (
                    (f"{study.source}: overrides", study.overrides), (label, variant),
                    ("parameters", point.overrides)) if yaml)
                for seed in study.seeds:
                    key = task_key(text, layers, controller, label, seed, study.duration,
                                   study.transient)
                    task = Task(key, str(path), text, layers, controller, label, seed,
                                study.duration, study.transient, study.objective, point.params,
                                study.name or Path(study.source).stem)
                    if seed == study.seeds[0]:  # the seed changes nothing checked
                        task_scenario(task)  # fails here, naming the file and the key
                    tasks.append(task)
    return tasks


# --------------------------------------------------------------------------------------------
# The worker side

SWEEP_LOGS: tuple[str, ...] = ("tracking_error", "num_rules")
"""What a run's record reads (the metrics and the rule counts): the only signals it logs."""


def run_task(task: Task) -> dict[str, Any]:
    """Runs one task; always returns its record (a run that raises: ``status: failed``)."""
    warm_worker()
    record = task_record(task)
    try:
        result = simulate(task_scenario(task), logs=SWEEP_LOGS)
    except Exception as error:  # the record says what happened; the sweep goes on
        record.update(status="failed", message=f"{type(error).__name__}: {first_line(error)}")
        return record
    summary = result.summary()
    record.update(
        status=result.status,
        message=result.message,
        diverged_at=result.diverged_at,
        scenario=summary["scenario"],
        rmse=summary["rmse"],
        rmse_after_transient=summary["rmse_after_transient"],
        max_abs_error=summary["max_abs_error"],
        wall_time_s=result.wall_time_s,
        realtime_factor=result.realtime_factor,
        final_rules=summary.get("final_rules"),
        max_rules_seen=summary.get("max_rules_seen"),
    )
    values = summary.get(task.objective)
    record["objective"] = float(np.mean(values)) if values else None
    return record


def task_record(task: Task, status: str = "running", message: str = "") -> dict[str, Any]:
    """The fields every record has, before (or without) a run."""
    return {
        "key": task.key, "study": task.study, "scenario": Path(task.scenario_path).stem,
        "source": task.scenario_path, "controller": task.label, "seed": task.seed,
        "params": dict(task.params), "status": status, "message": message,
        "duration": task.duration, "transient": task.transient, "objective": None,
        "version": package_version(), "worker": f"{socket.gethostname()}:{os.getpid()}",
    }


def terminal_progress(done: int, total: int, record: dict[str, Any], elapsed: float) -> None:
    """The engine's progress line (done/total, ETA) naming the run that just finished."""
    progress_line(done, total, f"{record['scenario']} {record['controller']} seed "
                  f"{record['seed']}: {record['status']}", elapsed)


@dataclass
class SweepOutcome:
    """What a sweep did: the store, the tasks, how many ran now and how many were skipped."""

    store: ResultStore
    tasks: list[Task]
    executed: int
    skipped: int
    wall_time_s: float
    written: list[Path]


def run_tasks(
    tasks: Sequence[Task],
    client: Any | None,
    store: ResultStore,
    progress: Callable[[int, int, dict[str, Any], float], None] | None = None,
) -> int:
    """Runs ``tasks`` on ``client`` (None: in this process), storing each record as it
    completes; returns how many records were stored. A task Dask gives up on (a worker killed
    too often) is stored failed."""
    start, stored = time.perf_counter(), 0
    keys = [f"sot2-run-{task.key}" for task in tasks]
    for index, record, error in completed(run_task, tasks, client, keys):
        if error is not None:
            record = task_record(tasks[index], "failed",
                                 f"{type(error).__name__}: {first_line(error)}")
        stored += store.add(record)
        if progress:
            progress(stored, len(tasks), record, time.perf_counter() - start)
    return stored


def run_sweep(
    study_path: str | Path,
    out: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    dashboard: bool = False,
    timeout: float = DEFAULT_TIMEOUT,
    progress: Callable[[int, int, dict[str, Any], float], None] | None = terminal_progress,
) -> SweepOutcome:
    """Loads and checks the study, runs every task not stored yet, writes the outputs."""
    study = load_study(study_path)
    out = Path(out) if out else Path("out") / "sweeps" / Path(study_path).stem
    tasks = study_tasks(study)
    store = ResultStore(out)
    if len(store) and not resume:
        raise ScenarioError(
            f"--out {out}: holds {len(store)} stored run(s); pass --resume to run only the "
            "missing ones, or another --out"
        )
    todo = [task for task in tasks if task.key not in store]
    start = time.perf_counter()
    executed = 0
    try:
        if todo:
            with engine(scheduler, workers, dashboard, timeout) as client:
                executed = run_tasks(todo, client, store, progress)
    finally:
        written = [p for p in (store.write_parquet(),) if p]
    from sot2_drake.experiments.sweep_report import write_report

    written.append(write_report(study, tasks, store, out))
    return SweepOutcome(store, tasks, executed, len(tasks) - len(todo),
                        time.perf_counter() - start, written)


def study_records(outcome: SweepOutcome) -> list[dict[str, Any]]:
    """The stored records of this study's tasks, in task order."""
    return [outcome.store.records[t.key] for t in outcome.tasks if t.key in outcome.store]


__all__ = ["Task", "mean_objective", "run_sweep", "run_task", "study_tasks"]
