"""The paper's Section 5 experiments: every scenario × controller × seed, tables and figures.

``sot2-drake paper`` runs the checked-in ``diagrams/paper_5_*.yaml`` scenarios with each
controller over several seeds, on the engine of :mod:`~sot2_drake.experiments.engine` (a Dask
LocalCluster of worker processes, or any Dask scheduler; each run builds its own diagram:
Drake's MonteCarloSimulation runs Python systems serially), and writes ``table2.md``,
``results.json`` and the figures ``fig7.png`` … ``fig11.png`` in the paper's numbering.
"""

from __future__ import annotations

import math
import os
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
    resolve_controllers,
    run_grid,
    save_runs,
    terminal_progress,
)
from sot2_drake.scenario.overrides import ScenarioOverrides
from sot2_drake.scenario.schema import with_text
from sot2_drake.systems.controllers import CONTROLLERS

SCENARIOS: tuple[str, ...] = (
    "paper_5_1_base_jitter",
    "paper_5_2_jitter_interference",
    "paper_5_3_outage",
)
SECTION_TITLES = {
    "paper_5_1_base_jitter": "5.1 base jitter",
    "paper_5_2_jitter_interference": "5.2 base jitter + signal interference (Table 2)",
    "paper_5_3_outage": "5.3 base jitter + signal interference + 1 s control outage",
}
PAPER_CONTROLLERS: tuple[str, ...] = ("smc", "t1", "t2", "t1_default", "t2_default", "idc",
                                      "pid")
"""The comparison, in table order (names not registered are skipped). The paper's YAMLs use
``fuzzy: {preset: paper}``; ``t1_default``/``t2_default`` are the same networks with the
general defaults (runner.VARIANTS), reported beside them because the two differ."""

TABLE2: dict[str, tuple[float, float, float]] = {
    "smc": (0.026075, 0.029306, 0.024777),
    "t1": (0.021213, 0.024071, 0.020316),
    "t2": (0.004734, 0.004022, 0.003727),
}
"""The paper's Table 2: RMSE per joint in scenario 5.2 (units not printed; rad assumed)."""

LABELS = {"smc": "SMC", "t1": "T1-SOFNNEC", "t2": "T2-SOFNNEC", "t1_default": "T1 (defaults)",
          "t2_default": "T2 (defaults)", "idc": "Drake IDC", "pid": "PID"}
PAPER_LOGS: tuple[str, ...] = ("tracking_error", "num_rules", "index")
"""The logs seed 0 sends back for the figures."""


def experiment_grid(
    diagrams: Path,
    controllers: Sequence[str],
    seeds: int,
    duration: float | None,
    overrides: ScenarioOverrides | None = None,
) -> list[RunSpec]:
    """Every scenario × controller × seed; the logs of seed 0 are kept for the figures;
    ``overrides`` (``--scenario-text``, ``--set``) layered on every scenario."""
    specs = []
    for name in SCENARIOS:
        path = diagrams / f"{name}.yaml"
        if not path.is_file():
            raise ScenarioError(
                f"{path}: scenario file not found (run from the project's folder, or pass "
                "--diagrams DIR)"
            )
        scenario, layers = load_layered(path, overrides)  # fail early, in the parent
        for label, controller, variant in resolve_controllers(controllers, list(CONTROLLERS)):
            with_text(scenario, variant, label)
            for seed in range(seeds):
                specs.append(RunSpec(str(path), controller, seed, duration,
                                     PAPER_LOGS if seed == 0 else (), overrides=variant,
                                     label=label, layers=layers))
    return specs


def format_tables(records: Sequence[RunRecord], controllers: Sequence[str]) -> str:
    """``table2.md``: per scenario and window, mean ± std over the finished runs of each
    controller, ``(k of n diverged)`` in a cell when some of its runs diverged and
    ``diverged`` when all did (see :func:`~sot2_drake.experiments.runner.cell`); the paper's
    numbers beside 5.2."""
    groups = group(records)
    seeds = max((len(v) for v in groups.values()), default=0)
    diverged = sum(record.diverged for record in records)
    duration = records[0].summary["duration"] if records else math.nan
    lines = [
        "# RMSE per joint (rad): the paper's Table 2 and ours",
        "",
        f"Ours: mean ± std over the finished runs of {seeds} seed(s) ({diverged} of "
        f"{len(records)} runs diverged; a cell says how many of its own did), {duration:g} s "
        "runs, q_d = sin t, starting on the reference; the paper's numbers are Table 2 "
        "(scenario 5.2 only, window not stated). Produced by `sot2-drake paper`.",
    ]
    for scenario in SCENARIOS:
        present = [c for c in controllers if (scenario, c) in groups]
        if not present:
            continue
        transient = groups[(scenario, present[0])][0].summary["transient"]
        joints = num_joints(groups, scenario)
        for key, window in (
            ("rmse", "whole run"),
            ("rmse_after_transient", f"after the transient, t ≥ {transient:g} s"),
        ):
            lines += ["", f"## {SECTION_TITLES[scenario]}: {window}", ""]
            header = ["joint"]
            for controller in present:
                if scenario == "paper_5_2_jitter_interference" and controller in TABLE2:
                    header.append(f"{LABELS[controller]} (paper)")
                header.append(f"{LABELS[controller]} (ours)")
            lines.append("| " + " | ".join(header) + " |")
            lines.append("|" + "---|" * len(header))
            stats = {c: mean_std(groups[(scenario, c)], key) for c in present}
            for joint in range(max(joints, 1)):
                row = [str(joint + 1) if joints else "all"]
                for controller in present:
                    if scenario == "paper_5_2_jitter_interference" and controller in TABLE2:
                        paper = TABLE2[controller]
                        row.append(f"{paper[joint]:.6f}" if joints else "–")
                    row.append(cell(groups[(scenario, controller)], *stats[controller], joint))
                lines.append("| " + " | ".join(row) + " |")
        rules = []
        for controller in present:
            finished = [r for r in ok_records(groups[(scenario, controller)])
                        if "final_rules" in r.summary]
            if finished:
                rules.append(f"{LABELS[controller]}: final "
                             f"{np.mean([r.summary['final_rules'] for r in finished]):.1f}, "
                             f"max {max(r.summary['max_rules_seen'] for r in finished)}")
        if rules:
            lines += ["", "Rule counts (mean final, max over the finished seeds): "
                      + "; ".join(rules)]
    return "\n".join(lines) + "\n"


SUMMARY_COLUMNS: tuple[tuple[str, str], ...] = (("smc", "SMC"), ("t1", "T1"), ("t2", "T2"),
                                                ("idc", "IDC"), ("pid", "PID"))
"""The controllers of the short Table 2 (README.md, docs/paper.md), with their labels."""


def format_table2_summary(records: Sequence[RunRecord]) -> str:
    """``table2_5_2.md``: the short Table 2 of README.md and docs/paper.md, scenario 5.2 over
    the whole run, the paper's number beside ours for SMC, T1 and T2, ours as mean ± std over
    the seeds to 4 decimals (see :func:`~sot2_drake.experiments.runner.cell`). Empty when the
    records hold no run of 5.2."""
    scenario = "paper_5_2_jitter_interference"
    groups = group(records)
    present = [(c, label) for c, label in SUMMARY_COLUMNS if (scenario, c) in groups]
    if not present:
        return ""
    header = ["joint"]
    for controller, label in present:
        if controller in TABLE2:
            header.append(f"{label} paper")
        header.append(f"{label} ours")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    stats = {c: mean_std(groups[(scenario, c)], "rmse") for c, _ in present}
    for joint in range(max(num_joints(groups, scenario), 1)):
        row = [str(joint + 1)]
        for controller, _ in present:
            if controller in TABLE2:
                row.append(f"{TABLE2[controller][joint]:.6f}")
            row.append(cell(groups[(scenario, controller)], *stats[controller], joint,
                            (".4f", ".4f")))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def write_figures(
    records: Sequence[RunRecord], controllers: Sequence[str], out: Path,
    overrides: ScenarioOverrides | None = None,
) -> list[Path]:
    """fig7 (5.1 errors), fig8 (5.2 errors), fig9 (rules), fig10 (k_d, with the thresholds of
    the scenario as run: ``overrides`` layered), fig11 (5.3 errors)."""
    from sot2_drake.views.plots import plot_index, plot_rule_counts, plot_tracking_errors

    groups = group(records)
    written = []

    def seed0(scenario: str, controller: str) -> RunRecord | None:
        runs = groups.get((scenario, controller))
        return runs[0] if runs and runs[0].logs else None

    for number, scenario in (
        (7, "paper_5_1_base_jitter"),
        (8, "paper_5_2_jitter_interference"),
        (11, "paper_5_3_outage"),
    ):
        runs = []
        for controller in controllers:
            record = seed0(scenario, controller)
            if record:
                times, error = record.logs["tracking_error"]
                runs.append((LABELS[controller], times, error[: error.shape[0] // 2]))
        if runs:
            title = f"Figure {number}: tracking error, {SECTION_TITLES[scenario]}"
            written.append(plot_tracking_errors(runs, out / f"fig{number}.png", title=title))
    panels = []
    for scenario in ("paper_5_2_jitter_interference", "paper_5_3_outage"):
        runs = [
            (LABELS[c], *record.logs["num_rules"])
            for c in ("t1", "t2", "t2_default")
            if (record := seed0(scenario, c)) and "num_rules" in record.logs
        ]
        if runs:
            panels.append((SECTION_TITLES[scenario], runs))
    if panels:
        written.append(
            plot_rule_counts(panels, out / "fig9.png",
                             title="Figure 9: rule number of the two self-organizing networks")
        )
    scenario = "paper_5_2_jitter_interference"
    record = seed0(scenario, "t2")
    if record and "index" in record.logs:
        source = Path(groups[(scenario, "t2")][0].summary["source"])
        scenario_config, _ = load_layered(source, overrides)
        fuzzy = scenario_config.fuzzy.resolved()
        written.append(
            plot_index(
                *record.logs["index"],
                fuzzy["alpha_grow"],
                fuzzy["alpha_prune"],
                out / "fig10.png",
                title="Figure 10: index function k_d of T2-SOFNNEC",
            )
        )
    return written


def run_paper(
    diagrams: Path,
    out: Path,
    seeds: int = 5,
    jobs: int | None = None,
    quick: bool = False,
    progress: Callable[[int, int, RunSpec, float], None] | None = terminal_progress,
    scheduler: str | None = None,
    dashboard: bool = False,
    timeout: float = DEFAULT_TIMEOUT,
    overrides: ScenarioOverrides | None = None,
) -> tuple[list[RunRecord], str]:
    """Runs the grid and writes ``results.json`` and the logs (first, :func:`save_runs`), then
    ``table2.md``, ``table2_5_2.md`` (the short table of README.md and docs/paper.md) and the
    figures into ``out``: on the Dask scheduler at ``scheduler``, else on
    a LocalCluster of ``jobs`` worker processes (default one per core; 1: in this process).
    ``overrides`` (``--scenario-text``, ``--set``) are layered on every scenario (``quick``'s
    duration wins over theirs). A failure in formatting the table is a ReportError; the runs are
    saved by then."""
    if seeds < 1:
        raise ScenarioError(f"--seeds must be >= 1, got {seeds}")
    jobs = jobs or os.cpu_count() or 1
    if jobs < 1:
        raise ScenarioError(f"--jobs must be >= 1, got {jobs}")
    duration = 4.0 if quick else None
    if quick:
        seeds = min(seeds, 1)
    known = set(CONTROLLERS) | {k for k, (c, _) in VARIANTS.items() if c in CONTROLLERS}
    controllers = [c for c in PAPER_CONTROLLERS if c in known]
    specs = experiment_grid(diagrams, controllers, seeds, duration, overrides)
    start = time.perf_counter()
    records = run_grid(specs, jobs, progress, scheduler=scheduler, dashboard=dashboard,
                       timeout=timeout)
    wall = time.perf_counter() - start
    results = save_runs(out, {
        "seeds": seeds,
        "jobs": jobs,
        **({"scheduler": scheduler} if scheduler else {}),
        "quick": quick,
        **({"overrides": overrides.record()} if overrides else {}),
        "wall_time_s": wall,
        "paper_table2": TABLE2,
    }, records)
    table = format_saved(format_tables, out / "table2.md", results, records, controllers)
    (out / "table2_5_2.md").write_text(format_table2_summary(records))
    write_figures(records, controllers, out, overrides)
    return records, table
