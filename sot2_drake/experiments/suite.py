"""Beyond the paper: the robustness suite (``sot2-drake suite``).

Every scenario of ``diagrams/suite/*.yaml`` (state-dependent model error, an unknown payload,
unmodeled friction, sensor noise, a non-periodic reference, a 7-link chain, and paper 5.2 as
the control) × every controller (``smc``, ``smc_i``, ``t1``, ``t2``, ``idc``, ``pid``,
``adaptive``) × seeds, on the engine the paper and sweep commands use
(:mod:`~sot2_drake.experiments.engine`). Writes:

- ``suite.md``: per scenario and joint the RMSE after the scenario's transient, mean ± std over
  the seeds, and each controller's ratio to ``smc``; per controller a summary row: the geometric
  mean of its ratio to ``smc`` over every (scenario, joint) pair, the number of pairs where it is
  worse than ``smc``, its diverged runs, and for fuzzy controllers the rule counts;
- ``results.json``: every run's summary, and ``logs/`` the thinned logs of seed 0 (both written
  before the table);
- per scenario ``NAME_errors.png`` (seed 0, every controller) and ``NAME_compensation.png``
  (the compensators' output over the logged ``model_residual``, with the rule counts).
"""

from __future__ import annotations

import dataclasses
import glob
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.engine import DEFAULT_TIMEOUT
from sot2_drake.experiments.runner import (
    VARIANTS,
    RunRecord,
    RunSpec,
    cell,
    format_saved,
    group,
    load_layered,
    mean_std,
    num_joints,
    ok_records,
    parse_variant,
    resolve_controllers,
    run_grid,
    save_runs,
    terminal_progress,
)
from sot2_drake.scenario.family import load_family, write_members
from sot2_drake.scenario.overrides import ScenarioOverrides
from sot2_drake.scenario.schema import with_text
from sot2_drake.systems.controllers import CONTROLLERS

SUITE_CONTROLLERS: tuple[str, ...] = (
    "smc", "smc_i", "t1", "t2", "t2_one_rule", "t2_integral", "t2_paper", "idc", "pid",
    "adaptive",
)
"""The comparison, in table order; the first is the reference of every ratio. ``t2_one_rule``
is t2 held at one rule, ``t2_integral`` the one-rule net without the residual fit (a plain
s-driven integral), ``t2_paper`` t2 with the paper's pipeline (runner.VARIANTS)."""
DEFAULT_GLOB = "diagrams/suite/*.yaml"
SUITE_LOGS: tuple[str, ...] = ("tracking_error", "compensation", "model_residual", "num_rules")
QUICK_DURATION = 3.0
"""``--quick``: one seed, runs this long, the RMSE window from half of it (or the scenario's
own transient, if shorter): a smoke test of the whole pipeline, not a result."""
COMPENSATED = ("smc_i", "t1", "t2", "t2_one_rule", "t2_integral", "t2_paper")
"""Controllers whose ``compensation`` is drawn over the model residual."""


def suite_scenarios(pattern: str) -> list[Path]:
    """The scenario files matching ``pattern`` (sorted); an empty match is an error."""
    paths = sorted(Path(p) for p in glob.glob(pattern))
    paths = [p for p in paths if p.suffix == ".yaml" and p.is_file()]
    if not paths:
        raise ScenarioError(f"--scenarios {pattern!r}: no scenario file matches")
    return paths


def check_controllers(
    names: Sequence[str], variants: Sequence[str] = ()
) -> list[tuple[str, str, str]]:
    """(label, controller, overrides) per name (registered, a runner.VARIANTS name or one of
    ``variants``, ``LABEL=CONTROLLER:YAML``); a ScenarioError naming what is wrong."""
    try:
        extra = dict(parse_variant(text) for text in variants)
        names = list(names) + [label for label in extra if label not in names]
        if not names:
            raise ValueError("empty list")
        return resolve_controllers(names, list(CONTROLLERS), extra)
    except ValueError as error:
        raise ScenarioError(f"--controllers: {error}") from None


def suite_grid(
    paths: Sequence[Path], controllers: Sequence[tuple[str, str, str]], seeds: int, quick: bool,
    overrides: ScenarioOverrides | None = None, logless: Sequence[Path] = (),
) -> list[RunSpec]:
    """Every scenario × controller × seed (each scenario loaded first, ``overrides`` layered:
    a bad file or key fails here, before any run); seed 0 keeps its logs for the figures,
    except on the ``logless`` paths (a family's members: no figures)."""
    specs = []
    for path in paths:
        scenario, layers = load_layered(path, overrides)
        duration = transient = None
        if quick:
            duration = min(QUICK_DURATION, scenario.duration)
            transient = min(scenario.metrics.transient, duration / 2)
        for label, controller, variant in controllers:
            with_text(scenario, variant, label)  # a bad variant fails here, before any run
            for seed in range(seeds):
                logs = SUITE_LOGS if seed == 0 and path not in logless else ()
                specs.append(RunSpec(str(path), controller, seed, duration, logs, transient,
                                     variant, label, layers))
    return specs


def write_family_members(path: Path, directory: Path) -> tuple[list[Path], dict[str, object]]:
    """The members of the family file at ``path`` written as scenario files into
    ``directory`` (a bad file fails here, before any run), and what results.json records of
    the family: the file, its block, each member's kind."""
    family = load_family(path)
    note = (f"A member of the family {path} (sot2-drake suite --family); regenerate it with "
            f"sot2-drake family {path} --write DIR")
    written = write_members(family.members(), directory, note)
    kinds = {name: dataclasses.asdict(kind) for name, kind in family.kinds().items()}
    return written, {"file": str(path), "config": dataclasses.asdict(family.config),
                     "members": kinds}


def geometric_mean(values: Sequence[float]) -> float:
    """exp(mean(log v)) of the finite positive values (NaN if there are none)."""
    logs = [math.log(v) for v in values if v > 0 and math.isfinite(v)]
    return math.exp(sum(logs) / len(logs)) if logs else math.nan


def ratios_to_reference(
    records: Sequence[RunRecord], controllers: Sequence[str], reference: str = "smc"
) -> dict[str, dict[str, np.ndarray]]:
    """controller → scenario → per-joint ratio of mean RMSE after the transient to the
    reference controller's (NaN where either has no finished run)."""
    groups = group(records)
    scenarios = sorted({r.scenario for r in records})
    out: dict[str, dict[str, np.ndarray]] = {}
    for controller in controllers:
        out[controller] = {}
        for scenario in scenarios:
            if (scenario, controller) not in groups or (scenario, reference) not in groups:
                continue
            mine, _ = mean_std(groups[(scenario, controller)], "rmse_after_transient")
            ref, _ = mean_std(groups[(scenario, reference)], "rmse_after_transient")
            if mine.size and ref.size:
                out[controller][scenario] = mine / ref
            else:  # every run of one of them diverged: no ratio, per joint
                out[controller][scenario] = np.full(max(mine.size, ref.size), np.nan)
    return out


def pair_ratios(per_scenario: dict[str, np.ndarray],
                scenarios: Sequence[str] | None = None) -> list[float]:
    """The (scenario, joint) ratios of one controller (a value of :func:`ratios_to_reference`),
    of ``scenarios`` only if given: what every summary of the suite reduces."""
    names = per_scenario if scenarios is None else [s for s in scenarios if s in per_scenario]
    return [v for name in names for v in per_scenario[name].tolist()]


def format_suite(records: Sequence[RunRecord], controllers: Sequence[str],
                 family: dict | None = None) -> str:
    """``suite.md``: per-scenario tables and the per-controller summary (see module doc);
    with ``family`` (results.json's ``family``: its members' kinds), the per-kind summary of
    :func:`format_family` after it."""
    groups = group(records)
    scenarios = sorted({r.scenario for r in records})
    seeds = max((len(v) for v in groups.values()), default=0)
    reference = controllers[0]
    ratios = ratios_to_reference(records, controllers, reference)
    lines = [
        "# Robustness suite: RMSE per joint after each scenario's transient (rad)",
        "",
        f"Mean ± std over the finished runs of {seeds} seed(s) ({sum(r.diverged for r in records)}"
        f" of {len(records)} runs diverged; a cell says how many of its own did, `diverged` "
        f"when all did); `×{reference}` is the ratio of the means to {reference}'s. Produced by "
        "`sot2-drake suite`.",
        "",
        "## Summary",
        "",
        f"| controller | geometric mean of ratio to {reference} | (scenario, joint) pairs worse "
        f"than {reference} | diverged runs | rules (mean final / max) |",
        "|---|---|---|---|---|",
    ]
    for controller in controllers:
        values = pair_ratios(ratios[controller])
        worse = sum(1 for v in values if v > 1.0 or not math.isfinite(v))
        runs = [r for r in records if r.controller == controller]
        diverged = sum(r.diverged for r in runs)
        finished = [r for r in ok_records(runs) if "final_rules" in r.summary]
        rules = (
            f"{np.mean([r.summary['final_rules'] for r in finished]):.1f} / "
            f"{max(r.summary['max_rules_seen'] for r in finished)}"
            if finished else "–"
        )
        lines.append(
            f"| {controller} | {geometric_mean(values):.3g} | {worse} of {len(values)} | "
            f"{diverged} of {len(runs)} | {rules} |"
        )
    if family:
        lines += format_family(records, controllers, ratios, family)
    for scenario in scenarios:
        present = [c for c in controllers if (scenario, c) in groups]
        first = groups[(scenario, present[0])][0].summary
        lines += [
            "",
            f"## {scenario}: t ≥ {first['transient']:g} s of {first['duration']:g} s",
            "",
            "| joint | " + " | ".join(present) + " |",
            "|---|" + "---|" * len(present),
        ]
        stats = {c: mean_std(groups[(scenario, c)], "rmse_after_transient") for c in present}
        joints = num_joints(groups, scenario)
        for joint in range(max(joints, 1)):  # one row, "all", when every run diverged
            cells = []
            for controller in present:
                text = cell(groups[(scenario, controller)], *stats[controller], joint,
                            (".4g", ".2g"))
                ratio = ratios[controller].get(scenario)
                if (controller != reference and ratio is not None and joint < ratio.size
                        and math.isfinite(ratio[joint])):
                    text += f" (×{ratio[joint]:.2f})"
                cells.append(text)
            lines.append(f"| {joint + 1 if joints else 'all'} | " + " | ".join(cells) + " |")
        notes = []
        for controller in present:
            runs = groups[(scenario, controller)]
            if any(r.diverged for r in runs):
                when = ", ".join(f"{r.summary['diverged_at']:.2f} s" for r in runs if r.diverged)
                notes.append(f"{controller} diverged in {sum(r.diverged for r in runs)} of "
                             f"{len(runs)} runs (at {when})")
            finished = [r for r in ok_records(runs) if "final_rules" in r.summary]
            if finished:
                notes.append(
                    f"{controller} rules: final "
                    f"{np.mean([r.summary['final_rules'] for r in finished]):.1f}, max "
                    f"{max(r.summary['max_rules_seen'] for r in finished)}"
                )
        if notes:
            lines += ["", "; ".join(notes) + "."]
    return "\n".join(lines) + "\n"


def left_out_members(records: Sequence[RunRecord], reference: str,
                     members: Sequence[str]) -> dict[str, str]:
    """Member → why it is left out of the family's summary: the reference controller (smc)
    diverged in some run of it, or has no run."""
    groups = group(records)
    out = {}
    for name in members:
        runs = groups.get((name, reference), [])
        bad = [r for r in runs if r.diverged]
        if not runs:
            out[name] = f"no {reference} run"
        elif bad:
            when = ", ".join(f"{r.summary['diverged_at']:.2f} s" for r in bad)
            out[name] = (f"{reference} diverged in {len(bad)} of {len(runs)} runs, at {when}: "
                         f"{bad[0].summary.get('message', '')}".rstrip(": "))
    return out


def format_family(records: Sequence[RunRecord], controllers: Sequence[str],
                  ratios: dict[str, dict[str, np.ndarray]], family: dict) -> list[str]:
    """The family's lines of ``suite.md``: per member kind (each condition, control period,
    reference kind, with or without rotors) and controller, the median and the max over the
    kind's (member, joint) pairs of the ratio to the reference (:func:`pair_ratios`), and how
    many members the controller diverged on; the members the reference could not run are
    listed and left out of every row."""
    reference = controllers[0]
    members: dict[str, dict] = family["members"]
    left_out = left_out_members(records, reference, list(members))
    kept = [name for name in members if name not in left_out]
    groups = group(records)
    config = family.get("config", {})

    def where(key: str, value: object) -> list[str]:
        return [name for name in kept if members[name][key] == value]

    kinds: list[tuple[str, list[str]]] = [
        (c, where("condition", c)) for c in config.get("conditions", [])]
    kinds += [(f"{p * 1000:g} ms", where("period", p)) for p in config.get("periods", [])]
    kinds += [(r, where("reference", r)) for r in config.get("references", [])]
    kinds += [(label, where("rotors", flag)) for label, flag in (("rotors", True),
                                                                ("rotor-free", False))]
    others = [c for c in controllers if c != reference]
    lines = [
        "",
        f"## Family {family.get('file', '')}: ratio to {reference} per member kind",
        "",
        f"{len(members)} members ({config.get('arms', '?')} arms, seed "
        f"{config.get('seed', '?')}); the {reference} column: median / max over the kind's "
        f"(member, joint) pairs of its RMSE after the transient (rad); the others: median / max "
        f"of the RMSE over {reference}'s, then the members the controller diverged on. "
        f"{len(left_out)} member(s) left out ({reference} could not run them).",
        "",
        "| " + " | ".join(["kind (members)", f"{reference} (rad)", *others]) + " |",
        "|---|---|" + "---|" * len(others),
    ]
    for label, names in kinds:
        if not names:
            continue
        rmse = [v for name in names for r in ok_records(groups.get((name, reference), []))
                for v in r.summary["rmse_after_transient"]]
        cells = [f"{float(np.median(rmse)):.3g} / {max(rmse):.3g}" if rmse else "–"]
        for controller in others:
            values = [v for v in pair_ratios(ratios.get(controller, {}), names)
                      if math.isfinite(v)]
            diverged = sum(1 for name in names
                           if any(r.diverged for r in groups.get((name, controller), [])))
            text = (f"{float(np.median(values)):.3g} / {max(values):.3g}" if values else "–")
            cells.append(text + (f" ({diverged} div.)" if diverged else ""))
        lines.append(f"| {label} ({len(names)}) | " + " | ".join(cells) + " |")
    if left_out:
        lines += [""] + [f"- left out: {name} ({why})" for name, why in left_out.items()]
    return lines


def write_suite_figures(records: Sequence[RunRecord], out: Path) -> list[Path]:
    """Per scenario: errors of every controller (seed 0) and the compensation figure."""
    from sot2_drake.views.plots import plot_compensation_vs_residual, plot_tracking_errors

    written = []
    by_scenario: dict[str, list[RunRecord]] = {}
    for record in records:
        if record.logs and not record.diverged:
            by_scenario.setdefault(record.scenario, []).append(record)
    for scenario, runs in sorted(by_scenario.items()):
        errors = []
        for record in runs:
            times, error = record.logs["tracking_error"]
            errors.append((record.controller, times, error[: error.shape[0] // 2]))
        transient = float(runs[0].summary["transient"])
        written.append(plot_tracking_errors(errors, out / f"{scenario}_errors.png",
                                            title=f"{scenario}: tracking error",
                                            transient=transient))
        compensated = [r for r in runs if r.controller in COMPENSATED
                       and "compensation" in r.logs]
        residual = next((r.logs["model_residual"] for r in runs if "model_residual" in r.logs),
                        None)
        if compensated or residual is not None:
            written.append(plot_compensation_vs_residual(
                [(r.controller, *r.logs["compensation"]) for r in compensated],
                residual,
                [(r.controller, *r.logs["num_rules"]) for r in compensated
                 if "num_rules" in r.logs],
                out / f"{scenario}_compensation.png",
                title=f"{scenario}: compensation u_c and the model residual (seed 0)",
            ))
    return written


def run_suite(
    out: Path,
    pattern: str | None = DEFAULT_GLOB,
    controllers: Sequence[str] | None = None,
    seeds: int = 5,
    jobs: int | None = None,
    quick: bool = False,
    progress: Callable[[int, int, RunSpec, float], None] | None = terminal_progress,
    variants: Sequence[str] = (),
    scheduler: str | None = None,
    dashboard: bool = False,
    timeout: float = DEFAULT_TIMEOUT,
    overrides: ScenarioOverrides | None = None,
    family: str | Path | None = None,
) -> tuple[list[RunRecord], str]:
    """Runs the suite and writes ``results.json`` and the logs (first: runner.save_runs), then
    ``suite.md`` and the figures into ``out``: on the Dask scheduler at ``scheduler``, else on
    a LocalCluster of ``jobs`` worker processes (default one per core; 1: in this process).
    ``overrides`` (``--scenario-text``, ``--set``) are layered on every scenario (``quick``'s
    duration wins over theirs). ``family``: a family file whose members are written to
    ``out/members/`` and run as scenario files beside those of ``pattern`` (None: none), with
    no logs or figures, and the per-kind summary in ``suite.md``. A failure in formatting the
    table is a ReportError; the runs are saved by then."""
    if seeds < 1:
        raise ScenarioError(f"--seeds must be >= 1, got {seeds}")
    jobs = jobs or os.cpu_count() or 1
    if controllers is None:
        registered = set(CONTROLLERS) | set(VARIANTS)
        controllers = [c for c in SUITE_CONTROLLERS if c in registered]
    resolved = check_controllers(controllers, variants)
    labels = [label for label, _, _ in resolved]
    paths = suite_scenarios(pattern) if pattern is not None else []
    members: list[Path] = []
    header: dict[str, object] = {}
    created = not out.exists()
    if family is not None:
        members, header["family"] = write_family_members(Path(family), out / "members")
    elif not paths:
        raise ScenarioError("suite: no scenarios (give --scenarios GLOB or --family FILE)")
    if quick:
        seeds = 1
    try:
        specs = suite_grid(paths + members, resolved, seeds, quick, overrides, logless=members)
    except ScenarioError:
        if members:  # no partial output of a grid that never ran
            shutil.rmtree(out if created else out / "members", ignore_errors=True)
        raise
    start = time.perf_counter()
    records = run_grid(specs, jobs, progress, scheduler=scheduler, dashboard=dashboard,
                       timeout=timeout)
    wall = time.perf_counter() - start
    results = save_runs(out, {
        "seeds": seeds, "jobs": jobs, **({"scheduler": scheduler} if scheduler else {}),
        "quick": quick, **({"overrides": overrides.record()} if overrides else {}),
        "wall_time_s": wall,
        "controllers": labels, "variants": {name: [c, o] for name, c, o in resolved if o},
        "scenarios": [str(p) for p in paths + members], **header,
    }, records)
    family_args = (header["family"],) if "family" in header else ()
    table = format_saved(format_suite, out / "suite.md", results, records, labels,
                         *family_args)
    write_suite_figures([r for r in records if r.logs], out)
    return records, table
