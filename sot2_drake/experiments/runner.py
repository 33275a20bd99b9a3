"""Scenario × controller × seed grids (``paper``, ``suite``) on the one engine.

Each run is a task of :mod:`~sot2_drake.experiments.engine` (a Dask LocalCluster of worker
processes by default, any Dask scheduler by address, or this process for one worker), each
building its own diagram. A run that diverges is a record with ``status: diverged`` and no
metrics, and the grid goes on; :func:`ok_records` and :func:`mean_std` summarise only the runs
that finished, and :func:`cell` says in every table cell how many did not. :func:`save_runs`
writes every run (``results.json``, the logs) before a table is formatted, and
:func:`format_saved` turns a failure in formatting into a :class:`ReportError` that says where
the runs are.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sot2_drake.core.checks import ReportError
from sot2_drake.experiments.engine import (
    DEFAULT_TIMEOUT,
    completed,
    engine,
    progress_line,
    warm_worker,
)
from sot2_drake.scenario.loggers import SUMMARY_LOGS
from sot2_drake.scenario.overrides import ScenarioOverrides
from sot2_drake.scenario.schema import Scenario, load_scenario, with_overrides, with_text
from sot2_drake.scenario.wiring import simulate

FIGURE_SAMPLE_STRIDE = 5
"""Figures keep one sample every 5 control periods (5 ms), every logged one if the log is
sparser (``logging.period``): enough for the curves, small to pickle."""


VARIANTS: dict[str, tuple[str, str]] = {
    "t1_one_rule": ("t1", "fuzzy: {max_rules: 1}"),
    "t2_one_rule": ("t2", "fuzzy: {max_rules: 1}"),
    "t2_integral": ("t2", "fuzzy: {max_rules: 1, residual_learning: none, leakage: 0.0001, "
                          "leakage_modification: sigma}"),
    "t1_paper": ("t1", "fuzzy: {preset: paper}"),
    "t2_paper": ("t2", "fuzzy: {preset: paper}"),
    "t1_default": ("t1", "fuzzy: {preset: default}"),
    "t2_default": ("t2", "fuzzy: {preset: default}"),
}
"""Named variants of a registered controller: (controller, YAML layered on the scenario).
``*_one_rule``: the same network held at one rule (everything else equal); ``t2_integral``:
the plain integral the structure must beat, t2 at one rule without the residual fit (a single
TSK consequent adapted from s, the σ-modification 1e-4 of the earlier defaults); ``*_paper`` /
``*_default``: the network with the paper's pipeline / the general defaults."""


def parse_variant(text: str) -> tuple[str, tuple[str, str]]:
    """``LABEL=CONTROLLER:YAML`` (e.g. ``fast=t2:{fuzzy: {eta_weight: 10.0}}``) →
    (label, (controller, yaml)); ValueError naming the problem."""
    label, sep, rest = text.partition("=")
    controller, sep2, overrides = rest.partition(":")
    if not (sep and sep2 and label.strip() and controller.strip()):
        raise ValueError(f"--variant {text!r}: expected LABEL=CONTROLLER:YAML")
    return label.strip(), (controller.strip(), overrides.strip())


def resolve_controllers(
    names: Sequence[str], registered: Sequence[str], extra: dict[str, tuple[str, str]] | None = None
) -> list[tuple[str, str, str]]:
    """(label, controller, overrides) of each name: a registered controller, a variant of
    :data:`VARIANTS` or of ``extra``; ValueError naming the unknown ones."""
    variants = {**VARIANTS, **(extra or {})}
    resolved, unknown = [], []
    for name in names:
        if name in variants:
            controller, overrides = variants[name]
            if controller not in registered:
                unknown.append(f"{name} (of {controller})")
            resolved.append((name, controller, overrides))
        elif name in registered:
            resolved.append((name, name, ""))
        else:
            unknown.append(name)
    if unknown:
        raise ValueError(
            f"unknown controller(s) {', '.join(unknown)}; expected some of "
            + ", ".join(list(registered) + list(variants))
        )
    return resolved


@dataclass(frozen=True)
class RunSpec:
    """One run of a grid: the scenario file, the overrides, and the logs to send back."""

    scenario_path: str
    controller: str
    seed: int
    duration: float | None
    keep_logs: tuple[str, ...] = ()
    """Names of the logs to send back (thinned by :data:`FIGURE_SAMPLE_STRIDE`), if present;
    the run logs only these and what the summary reads (:data:`SUMMARY_LOGS`)."""
    transient: float | None = None
    """Overrides ``metrics.transient`` (the start of the second RMSE window)."""
    overrides: str = ""
    """YAML layered on the scenario (:func:`~sot2_drake.scenario.schema.with_text`)."""
    label: str = ""
    """The name the record goes by (default: the controller's): a variant's name."""
    layers: tuple[tuple[str, str], ...] = ()
    """(label, YAML) layered on the file before ``overrides``: the command line's
    ``--scenario-text`` and ``--set``
    (:class:`~sot2_drake.scenario.overrides.ScenarioOverrides`)."""


@dataclass
class RunRecord:
    """What a worker sends back: the summary, and thinned logs for the figures if asked."""

    scenario: str
    controller: str
    seed: int
    summary: dict[str, object]
    logs: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def diverged(self) -> bool:
        return self.summary.get("status") == "diverged"


def load_layered(
    path: str | Path, overrides: ScenarioOverrides | None = None
) -> tuple[Scenario, tuple[tuple[str, str], ...]]:
    """The scenario file with ``overrides`` layered (checked here, in the parent, before any
    run: a ScenarioError names the file and the key), and the layers a :class:`RunSpec` carries
    to its worker."""
    scenario = load_scenario(path)
    if not overrides:
        return scenario, ()
    layers = tuple(overrides.layers(scenario))
    for label, text in layers:
        scenario = with_text(scenario, text, label)
    return scenario, layers


def run_one(spec: RunSpec) -> RunRecord:
    """Simulates one (scenario, controller, seed): the engine's task of a grid."""
    warm_worker()
    scenario = load_scenario(spec.scenario_path)
    for label, text in spec.layers:
        scenario = with_text(scenario, text, label)
    scenario = with_overrides(
        with_text(scenario, spec.overrides, spec.label or "overrides"),
        controller=spec.controller,
        seed=spec.seed,
        duration=spec.duration,
        transient=spec.transient,
    )
    result = simulate(scenario, logs=(*SUMMARY_LOGS, *spec.keep_logs))
    summary = result.summary()
    summary["controller"] = spec.label or spec.controller
    record = RunRecord(
        scenario=str(summary["scenario"]),
        controller=spec.label or spec.controller,
        seed=spec.seed,
        summary=summary,
    )
    logged = result.log_period  # decimated when the run kept its metrics as running sums
    stride = max(1, round(FIGURE_SAMPLE_STRIDE * scenario.control_period / logged))
    for name in spec.keep_logs:
        if name in result.logs:
            times, data = result.logs[name]
            record.logs[name] = (times[::stride].copy(), data[:, ::stride].copy())
    return record


def run_grid(
    specs: Sequence[RunSpec],
    jobs: int | None = None,
    progress: Callable[[int, int, RunSpec, float], None] | None = None,
    *,
    scheduler: str | None = None,
    client: Any | None = None,
    dashboard: bool = False,
    timeout: float = DEFAULT_TIMEOUT,
) -> list[RunRecord]:
    """Runs every spec on the engine and returns the records in spec order: on ``client`` if
    given, else on the scheduler at ``scheduler``, else on a LocalCluster of ``jobs`` worker
    processes (default one per core; ``jobs=1``: in this process, no cluster; ``dashboard``:
    the LocalCluster's, its address printed). ``progress`` is called as each run finishes. A
    run that raises stops the grid with its error (paper and suite check every scenario and
    variant before the grid starts)."""
    start = time.perf_counter()
    records: list[RunRecord | None] = [None] * len(specs)

    def run_on(target: Any | None) -> None:
        for done, (index, record, error) in enumerate(completed(run_one, specs, target), 1):
            if error is not None:
                raise error
            records[index] = record
            if progress:
                progress(done, len(specs), specs[index], time.perf_counter() - start)

    if client is not None:
        run_on(client)
    elif specs:
        with engine(scheduler, jobs, dashboard, timeout) as target:
            run_on(target)
    return [record for record in records if record is not None]


def terminal_progress(done: int, total: int, spec: RunSpec, elapsed: float) -> None:
    """The engine's progress line (done/total, ETA) naming the run that just finished."""
    progress_line(done, total, f"{Path(spec.scenario_path).stem} {spec.label or spec.controller}"
                  f" seed {spec.seed}", elapsed)


def group(records: Sequence[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    """Records by (scenario, controller), each list in seed order."""
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for record in records:
        groups.setdefault((record.scenario, record.controller), []).append(record)
    return groups


def ok_records(records: Sequence[RunRecord]) -> list[RunRecord]:
    """The records of runs that finished (not diverged)."""
    return [record for record in records if not record.diverged]


def mean_std(records: Sequence[RunRecord], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint mean and sample std (ddof 1; 0 for one run) of ``summary[key]`` over the
    finished runs; NaN when none finished."""
    values = np.array([r.summary[key] for r in ok_records(records)], dtype=float)
    if values.size == 0:
        width = next((len(r.summary.get("rmse") or []) for r in records), 0)
        return np.full(width, np.nan), np.full(width, np.nan)
    std = values.std(axis=0, ddof=1) if len(values) > 1 else np.zeros(values.shape[1])
    return values.mean(axis=0), std


def cell(records: Sequence[RunRecord], mean: np.ndarray, std: np.ndarray, joint: int,
         digits: tuple[str, str] = (".6f", ".6f")) -> str:
    """One table cell of a (scenario, controller) group at ``joint``: ``mean ± std`` over the
    finished runs (:func:`mean_std`, formatted with ``digits``), then ``(k of n diverged)``
    when k > 0 of its n runs diverged; ``diverged`` (``diverged (n of n)`` for n > 1) when
    every run did, so no statistic of no run is printed."""
    total, diverged = len(records), sum(record.diverged for record in records)
    if diverged == total:
        return "diverged" if total == 1 else f"diverged ({total} of {total})"
    text = f"{mean[joint]:{digits[0]}} ± {std[joint]:{digits[1]}}"
    return text + (f" ({diverged} of {total} diverged)" if diverged else "")


def num_joints(groups: dict[tuple[str, str], list[RunRecord]], scenario: str) -> int:
    """The number of joints of ``scenario`` from any finished run's RMSE (0 if every run of
    every controller diverged: then the tables have one row, ``all``)."""
    return max((len(r.summary["rmse"]) for (name, _), runs in groups.items() if name == scenario
                for r in ok_records(runs)), default=0)


def save_runs(out: Path, header: dict[str, object], records: Sequence[RunRecord]) -> Path:
    """Writes ``out/results.json`` (``header`` and every run's summary, diverged ones included)
    and, for every record with logs, ``out/logs/SCENARIO_CONTROLLER_seedN_logs.npz`` (keys
    ``LOG/times``, ``LOG/data``, as ``run --out``): called before any table is formatted, so
    a failure there loses no run. Returns the path of ``results.json``."""
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.json"
    runs = [{**r.summary, "final_rules": r.summary.get("final_rules"),
             "max_rules_seen": r.summary.get("max_rules_seen")} for r in records]
    results.write_text(json.dumps({**header, "runs": runs}, indent=2, default=_plain) + "\n")
    logged = [r for r in records if r.logs]
    if logged:
        (out / "logs").mkdir(exist_ok=True)
    for record in logged:
        arrays = {}
        for name, (times, data) in record.logs.items():
            arrays[f"{name}/times"], arrays[f"{name}/data"] = times, data
        np.savez_compressed(
            out / "logs" / f"{record.scenario}_{record.controller}_seed{record.seed}_logs.npz",
            **arrays)
    return results


def _plain(value: object) -> object:
    """JSON for what a summary may hold besides plain types: NumPy scalars and arrays as
    numbers and lists, anything else as its text (results.json is never lost to a type)."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def format_saved(format_table: Callable[..., str], path: Path, results: Path,
                 *args: object) -> str:
    """``format_table(*args)`` written to ``path``; any exception in it becomes a
    :class:`ReportError` naming the table and ``results`` (where the runs already are)."""
    try:
        table = format_table(*args)
    except Exception as error:
        raise ReportError(f"{path.name} could not be formatted ({type(error).__name__}: "
                          f"{error}); every run is saved in {results}") from error
    path.write_text(table)
    return table
