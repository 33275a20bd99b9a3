"""Studies at scale (``sot2-drake sweep``): every run of a study on a Dask cluster.

Each task is one run: (the base scenario's text and the YAML layered on it, controller, seed)
→ a result record (:func:`run_task`). Tasks run on a Dask ``LocalCluster`` of single-threaded
worker processes (one per core) by default, or on any running Dask scheduler by address
(dask-scheduler/dask-worker, dask-jobqueue, Kubernetes): runs are processes, each building its
own diagram, because Drake's MonteCarloSimulation runs Python systems serially
(RobotLocomotion/drake#17363). Each worker process compiles (or loads) the fuzzy kernels once.
The engine is :mod:`~sot2_drake.experiments.engine`, the one under ``paper`` and ``suite`` too.

Every run's record is stored as soon as it finishes (:mod:`~sot2_drake.experiments.sweep_store`),
so ``--resume`` after an interrupt runs only the keys not stored. A key holds the code too
(:func:`code_fingerprint`: a hash of the package's source files and the versions of Drake and
NumPy), so ``--resume`` after a code change runs everything again; ``keep_stale`` keeps the
records another code stored instead (counted and reported as such). A run that raises is stored
with ``status: failed`` and the message (``retry_failed`` runs it again), a run that diverges
with ``status: diverged``; a worker killed mid-run has its task rerun elsewhere by Dask, and the
store keeps each key once. Writes ``DIR/records.jsonl``, ``DIR/results.parquet`` and
``DIR/sweep.md``.
"""

import functools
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


PACKAGE_ROOT = Path(__file__).resolve().parents[1]
"""The ``sot2_drake`` folder this process imports (installed or editable)."""
SKIPPED_SUFFIXES = (".pyc", ".pyo", ".nbi", ".nbc")
"""Caches, not sources: Python's bytecode and numba's compiled kernels."""


@functools.lru_cache(maxsize=8)
def source_hash(root: Path | None = None) -> str:
    """A sha256 over every file of the package at ``root`` (default: the ``sot2_drake``
    folder this process imports, installed or editable): the ``*.py`` and any package data, in
    sorted order, each with its relative path; ``__pycache__``, hidden files and compiled
    caches are left out. Computed once per process and root."""
    if root is None:
        root = PACKAGE_ROOT
    digest = hashlib.sha256()
    files = sorted(
        path for path in Path(root).rglob("*")
        if path.is_file() and "__pycache__" not in path.parts
        and not path.name.startswith(".") and path.suffix not in SKIPPED_SUFFIXES
    )
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def code_fingerprint() -> str:
    """What a record's numbers depend on besides its scenario: the package's
    :func:`source_hash` and the versions of Drake and NumPy (16 hex digits)."""
    parts = [source_hash(), package_version()]
    for distribution in ("drake", "numpy"):
        try:
            parts.append(f"{distribution} {metadata.version(distribution)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{distribution} unknown")
    return hashlib.sha256(json.dumps(parts).encode()).hexdigest()[:16]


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
    run: str = ""
    """The run's identity without the code (:func:`run_identity`): what a stale record of the
    same run, stored by other code, shares with this one."""
    code: str = ""
    """The :func:`code_fingerprint` of the sweep that made the task (part of ``key``)."""


def run_identity(scenario_text: str, layers: Sequence[tuple[str, str]], controller: str,
                 label: str, seed: int, duration: float | None, transient: float | None) -> str:
    """A run without the code: a hash of its scenario text after overrides, controller, seed."""
    text = json.dumps([scenario_text, [t for _, t in layers], controller, label, seed, duration,
                       transient])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def task_key(scenario_text: str, layers: Sequence[tuple[str, str]], controller: str, label: str,
             seed: int, duration: float | None, transient: float | None,
             code: str | None = None) -> str:
    """The store's key of a run: its :func:`run_identity` and the code that runs it (``code``,
    default this process's :func:`code_fingerprint`), so a code change gives new keys."""
    identity = run_identity(scenario_text, layers, controller, label, seed, duration, transient)
    text = json.dumps([identity, code_fingerprint() if code is None else code])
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
    code = code_fingerprint()
    tasks = []
    for path, scenario in base_scenarios(study):
        text = path.read_text()
        for point in points_for(study, scenario):
            for label, controller, variant in controllers:
                layers = tuple((name, yaml) for name, yaml in (
                    (f"{study.source}: overrides", study.overrides), (label, variant),
                    ("parameters", point.overrides)) if yaml)
                for seed in study.seeds:
                    run = (text, layers, controller, label, seed, study.duration,
                           study.transient)
                    task = Task(task_key(*run, code=code), str(path), text, layers, controller,
                                label, seed, study.duration, study.transient, study.objective,
                                point.params, study.name or Path(study.source).stem,
                                run_identity(*run), code)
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
    if task.code and task.code != code_fingerprint():
        record.update(status="failed", message=(
            f"this worker runs other code (fingerprint {code_fingerprint()}, the sweep's "
            f"{task.code}): install the same sources on every worker"))
        return record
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
        "version": package_version(), "run": task.run, "code": task.code,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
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
    records: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Each task's record by the task's key: stored by this code, or kept stale."""
    stale: int = 0
    """How many of ``records`` other code stored (kept with ``keep_stale``)."""
    retried: int = 0
    """How many failed records ran again (``retry_failed``)."""


def plan(tasks: Sequence[Task], store: ResultStore, keep_stale: bool = False,
         retry_failed: bool = False) -> tuple[list[Task], int]:
    """The tasks to run: those with no record of this code, unless ``keep_stale`` finds one
    of the same run that other code stored, and (``retry_failed``) those whose record failed;
    and how many of them are failed ones run again."""
    todo, retried = [], 0
    for task in tasks:
        record = task_result(task, store, keep_stale)
        if record is None:
            todo.append(task)
        elif retry_failed and record["status"] == "failed":
            todo.append(task)
            retried += 1
    return todo, retried


def task_result(task: Task, store: ResultStore, keep_stale: bool = False) -> dict[str, Any] | None:
    """The stored record of ``task``: by its key, else (``keep_stale``) the newest record of
    the same run by other code; None if neither."""
    record = store.records.get(task.key)
    if record is None and keep_stale and task.run:
        record = store.newest_of_run(task.run)
    return record


def task_results(tasks: Sequence[Task], store: ResultStore,
                 keep_stale: bool = False) -> dict[str, dict[str, Any]]:
    """Every task's :func:`task_result` that exists, by the task's key, in task order; a stale
    record is marked ``stale: true``."""
    results = {}
    for task in tasks:
        record = task_result(task, store, keep_stale)
        if record is not None:
            results[task.key] = {**record, "stale": record.get("code") != task.code}
    return results


def run_tasks(
    tasks: Sequence[Task],
    client: Any | None,
    store: ResultStore,
    progress: Callable[[int, int, dict[str, Any], float], None] | None = None,
    replace: bool = False,
) -> int:
    """Runs ``tasks`` on ``client`` (None: in this process), storing each record as it
    completes; returns how many records were stored. A task Dask gives up on (a worker killed
    too often) is stored failed. ``replace``: a new record replaces a stored failed one of
    its key (a retried run)."""
    start, stored = time.perf_counter(), 0
    keys = [f"sot2-run-{task.key}" for task in tasks]
    for index, record, error in completed(run_task, tasks, client, keys):
        if error is not None:
            record = task_record(tasks[index], "failed",
                                 f"{type(error).__name__}: {first_line(error)}")
        stored += store.add(record, replace=replace)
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
    keep_stale: bool = False,
    retry_failed: bool = False,
) -> SweepOutcome:
    """Loads and checks the study, runs every task not stored yet by this code, writes the
    outputs. ``resume``: ``out`` may hold records already (else it is an error);
    ``keep_stale``: a run stored by other code counts as stored (its record kept, marked
    stale); ``retry_failed``: a run whose record failed runs again. Both imply ``resume``."""
    study = load_study(study_path)
    out = Path(out) if out else Path("out") / "sweeps" / Path(study_path).stem
    tasks = study_tasks(study)
    store = ResultStore(out)
    if len(store) and not (resume or keep_stale or retry_failed):
        raise ScenarioError(
            f"--out {out}: holds {len(store)} stored run(s); pass --resume to run only the "
            "missing ones, or another --out"
        )
    todo, retried = plan(tasks, store, keep_stale, retry_failed)
    start = time.perf_counter()
    executed = 0
    try:
        if todo:
            with engine(scheduler, workers, dashboard, timeout) as client:
                executed = run_tasks(todo, client, store, progress, replace=retry_failed)
    finally:
        records = task_results(tasks, store, keep_stale)
        written = [p for p in (store.write_parquet(records.values()),) if p]
    from sot2_drake.experiments.sweep_report import write_report

    stale = sum(record["stale"] for record in records.values())
    written.append(write_report(study, tasks, records, out, stale))
    return SweepOutcome(store, tasks, executed, len(tasks) - len(todo),
                        time.perf_counter() - start, written, records, stale, retried)


def study_records(outcome: SweepOutcome) -> list[dict[str, Any]]:
    """The records of this study's tasks (stale ones kept included), in task order."""
    return [outcome.records[t.key] for t in outcome.tasks if t.key in outcome.records]


__all__ = ["Task", "mean_objective", "run_sweep", "run_task", "study_tasks"]
