"""The numbers in the docs' tables against the code that made them.

Each table of README.md, docs/paper.md, docs/suite.md and docs/robots.md is either rebuilt
here exactly by the command that writes it (the arms' table), or checked cell by cell
against the same command at a reduced size (fewer seeds, fewer controllers, fewer
scenarios, never a shorter run where the docs' numbers depend on the duration), within a
tolerance stated at each check and derived from what the reduction changes. A run that no
longer produces the docs' numbers fails here; the docs are then regenerated with the command
each section names, not edited by hand.

What is not checked, and why: the suite's summary table (the geometric mean over all 28
scenario-joint pairs needs the full suite, 400 runs, ~6 min on 2 cores) and the suite's rows
of noisy scenarios; docs/cosim.md's timing table (wall-clock measurements of one machine)."""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

from sot2_drake.experiments import real_arms
from sot2_drake.experiments.paper import TABLE2, experiment_grid, format_table2_summary
from sot2_drake.experiments.runner import group, mean_std, run_grid
from sot2_drake.experiments.suite import ratios_to_reference, run_suite
from sot2_drake.scenario.schema import load_scenario, with_overrides
from sot2_drake.scenario.wiring import simulate

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
HAVE_ROBOTS = importlib.util.find_spec("cmeel") is not None  # example-robot-data


def table_after(text: str, marker: str) -> list[list[str]]:
    """The rows (cells stripped, the header first, the |---| line dropped) of the first
    Markdown table after the first line containing ``marker``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if marker in line)
    rows, inside = [], False
    for line in lines[start + 1:]:
        if line.startswith("|"):
            inside = True
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            if not all(re.fullmatch(r":?-+:?", cell) for cell in cells):
                rows.append(cells)
        elif inside:
            break
    assert rows, f"no table after {marker!r}"
    return rows


def mean_and_sd(text: str) -> tuple[float, float | None]:
    """``0.0377 ± 0.0001`` → (0.0377, 0.0001); ``0.0421`` → (0.0421, None)."""
    mean, _, sd = text.partition("±")
    return float(mean), float(sd) if sd.strip() else None


def decimals(text: str) -> int:
    """How many decimals a printed number has (``0.0377`` → 4)."""
    return len(text.strip().partition(".")[2])


def half_unit(text: str) -> float:
    """Half a unit in the last printed place of a number (of the mean, for ``m ± s``): the
    rounding of the printed value."""
    return 0.5 * 10.0 ** -decimals(text.split("±")[0])


def half_unit_significant(value: float, digits: int = 3) -> float:
    """Half a unit in the ``digits``-th significant digit of ``value``."""
    return 0.5 * 10.0 ** (math.floor(math.log10(abs(value))) - digits + 1)


# --------------------------------------------------------------------------------------------
# The paper's Table 2 (README.md and docs/paper.md): `sot2-drake paper`, scenario 5.2


def test_the_readme_table_2_is_the_paper_pages_and_the_paper_columns_are_the_papers():
    readme = table_after((ROOT / "README.md").read_text(), "## The result, beside")
    page = table_after((ROOT / "docs" / "paper.md").read_text(), "Scenario 5.2, RMSE")
    assert readme == page
    header, *rows = page
    assert header == ["joint", "SMC paper", "SMC ours", "T1 paper", "T1 ours", "T2 paper",
                      "T2 ours", "IDC ours", "PID ours"]
    for joint, row in enumerate(rows):
        cells = dict(zip(header, row, strict=True))
        assert cells["joint"] == str(joint + 1)
        for name in ("smc", "t1", "t2"):
            assert cells[f"{name.upper()} paper"] == f"{TABLE2[name][joint]:.6f}"
        # At one rule a type-1 net is a type-2 net (docs/paper.md): the columns agree.
        assert cells["T1 ours"] == cells["T2 ours"]
    assert len(rows) == 3


def test_table_2_seed_0_of_sot2_drake_paper_agrees_with_the_docs(dask_scheduler):
    """The same 20 s runs as `sot2-drake paper` (its grid, its runner, its short-table
    formatter, `table2_5_2.md`) for seed 0 of the five the docs average: the table it makes
    has the docs' layout and paper columns, and each "ours" cell of the docs holds the seed's
    RMSE within the seed-to-seed spread the cell states. Tolerance: 3 × the stated standard
    deviation (at least half its last printed unit, for a printed ± 0.0000), plus the mean's
    rounding (half its last unit). Measured when the table was regenerated (5 seeds, drake
    1.51.1): seed 0 is within 1.7 standard deviations of the mean in every cell. T1 ≡ T2
    here (one rule), so T1 is not run."""
    header, *rows = table_after((ROOT / "docs" / "paper.md").read_text(), "Scenario 5.2, RMSE")
    columns = {"smc": "SMC ours", "t2": "T2 ours", "idc": "IDC ours", "pid": "PID ours"}
    specs = [spec for spec in experiment_grid(DIAGRAMS, list(columns), 1, None)
             if "5_2" in spec.scenario_path]
    runs = run_grid(specs, scheduler=dask_scheduler)  # the four 20 s runs, two at a time
    records = {record.controller: record for record in runs}
    assert set(records) == set(columns)
    made_header, *made_rows = table_after("\n" + format_table2_summary(runs), "")
    assert made_header == [h for h in header if not h.startswith("T1")]
    for made, row in zip(made_rows, rows, strict=True):
        assert [made[0], made[1], made[3]] == [row[0], row[1], row[5]]  # joint, paper columns
    for controller, column in columns.items():
        rmse = records[controller].summary["rmse"]
        assert records[controller].summary["duration"] == 20.0
        for joint, row in enumerate(rows):
            text = row[header.index(column)]
            mean, sd = mean_and_sd(text)
            spread = 3.0 * max(sd, half_unit(text))
            assert abs(rmse[joint] - mean) <= spread + half_unit(text) + 1e-12, (
                controller, joint + 1, rmse[joint], text)


# --------------------------------------------------------------------------------------------
# The robustness suite (docs/suite.md): `sot2-drake suite`, one noise-free scenario

SUITE_RUN = ("smc", "t1", "t2", "t2_one_rule", "t2_integral")


@pytest.fixture(scope="module")
def mass_over_30(tmp_path_factory, dask_scheduler):
    """`sot2-drake suite` on mass_over_30 alone (20 s, no noise, so every seed gives the same
    run and one seed is the docs' five), for the controllers of SUITE_RUN, on the suite's
    engine with two workers (the session's cluster; five 20 s runs: ~20 s on 2 cores)."""
    out = tmp_path_factory.mktemp("suite")
    records, _ = run_suite(out, str(DIAGRAMS / "suite" / "mass_over_30.yaml"),
                           list(SUITE_RUN), seeds=1, scheduler=dask_scheduler, progress=None)
    return records


def test_the_suite_is_noise_free_where_the_docs_say_deterministic():
    scenario = load_scenario(DIAGRAMS / "suite" / "mass_over_30.yaml")
    disturbances = scenario.disturbances
    assert not disturbances.base_jitter.enabled and not disturbances.signal_interference.enabled
    assert scenario.duration == 20.0


def test_the_suites_worst_joint_ratios_are_those_of_the_docs(mass_over_30):
    """The docs' "worst joint's ratio to smc, per scenario" row of mass_over_30: the largest
    over the joints of (mean RMSE after the transient) / smc's, as `suite` computes the
    ratios. Deterministic, so the tolerance is the printed rounding: half a unit in the
    third significant digit (plus 1e-9 of round-off across platforms)."""
    header, *rows = table_after((ROOT / "docs" / "suite.md").read_text(),
                                "The worst joint's ratio to smc")
    row = dict(zip(header, next(r for r in rows if r[0] == "mass_over_30"), strict=True))
    ratios = ratios_to_reference(mass_over_30, list(SUITE_RUN))
    for controller in SUITE_RUN[1:]:
        worst = float(np.max(ratios[controller]["mass_over_30"]))
        printed = float(row[controller])
        assert abs(worst - printed) <= half_unit_significant(printed) + 1e-9, (
            controller, worst, printed)


def test_the_suites_t2_against_integral_one_rule_and_t1_are_those_of_the_docs(mass_over_30):
    """The docs' per-joint ratios t2 / t2_integral, t2 / t2_one_rule and t2 / t1 on
    mass_over_30 (two decimals; "det." where both runs are deterministic). Tolerance: half a
    unit in the second decimal."""
    header, *rows = table_after((ROOT / "docs" / "suite.md").read_text(),
                                "t2 against the integral, the one-rule net and t1")
    row = next(r for r in rows if r[0] == "mass_over_30")
    groups = group(mass_over_30)
    means = {c: mean_std(groups[("mass_over_30", c)], "rmse_after_transient")[0]
             for c in ("t2", "t2_integral", "t2_one_rule", "t1")}
    for column, other in ((1, "t2_integral"), (2, "t2_one_rule"), (3, "t1")):
        printed = row[column].split("(")[0].split("/")
        ratios = means["t2"] / means[other]
        assert len(printed) == ratios.size == 3
        for joint, (text, ratio) in enumerate(zip(printed, ratios, strict=True)):
            assert abs(ratio - float(text)) <= half_unit(text) + 1e-9, (other, joint + 1)
    assert row[3].endswith("(det. / det. / det.)")


# --------------------------------------------------------------------------------------------
# Real arms (docs/robots.md): `python -m sot2_drake.experiments.real_arms`


@pytest.mark.skipif(not HAVE_ROBOTS, reason="example-robot-data not installed (extra robots)")
def test_the_arms_table_is_what_the_loader_says(capsys):
    """docs/robots.md's table of the arms is exactly what `real_arms --arms-table` prints
    (from the loaded plants: DOF, total mass, effort limits), and its rotor inertias are the
    ones each arm's scenario sets."""
    assert real_arms.main(["--arms-table"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    text = (ROOT / "docs" / "robots.md").read_text()
    section = text.split("## The arms")[1].split("\n## ")[0]
    docs = [line for line in section.splitlines() if line.startswith("|")]
    assert docs == printed
    from sot2_drake.systems.robots import ROBOTS

    for name, spec in ROBOTS.items():
        arm = load_scenario(DIAGRAMS / "robots" / f"{name}.yaml").arm
        inertia = np.broadcast_to(arm.rotor_inertia, (len(spec.rotor_inertia),))
        np.testing.assert_array_equal(inertia, spec.rotor_inertia, err_msg=name)


def test_real_arms_summarizes_and_formats_runs_as_it_says():
    """`summarize` and `format_table` on made-up runs: mean over joints then mean ± sample
    std over seeds, the worst joint, the largest saturated fraction, the median real-time
    factor; a group with a diverged run says so."""
    runs = [real_arms.ArmRun("a", "smc", 0, "ok", (1e-3, 3e-3), (0.0, 0.25), 2.0),
            real_arms.ArmRun("a", "smc", 1, "ok", (2e-3, 4e-3), (0.1, 0.0), 1.0),
            real_arms.ArmRun("a", "t2", 0, "diverged", (), (), 0.5)]
    rows = real_arms.summarize(runs)
    assert [(r["arm"], r["controller"], r["seeds"], r["diverged"]) for r in rows] == [
        ("a", "smc", 2, 0), ("a", "t2", 1, 1)]
    smc = rows[0]
    assert smc["rmse_mean"] == pytest.approx(2.5e-3)
    assert smc["rmse_sd"] == pytest.approx(np.std([2e-3, 3e-3], ddof=1))
    assert (smc["rmse_worst_joint"], smc["saturated_max"], smc["realtime_factor"]) == (
        4e-3, 0.25, 1.5)
    lines = real_arms.format_table(rows).splitlines()
    assert lines[2] == "| a | smc | 2.500 ± 0.707 | 4.000 | 25.0 % | 1.5x |"
    assert lines[3] == "| a | t2 | diverged in 1 of 1 seeds | | | |"


@pytest.mark.skipif(not HAVE_ROBOTS, reason="example-robot-data not installed (extra robots)")
def test_real_arms_at_its_smallest_agrees_with_simulate_and_the_docs(tmp_path, capsys):
    """`real_arms --arms kinova --controllers smc --seeds 1` (one 10 s run, as in the docs):
    the table it writes has its header and one row of finite numbers; the row is
    `simulate()` of the same scenario and seed, to the printed digits; and it is the docs'
    kinova/smc row within the seeds' spread the docs state (3 × the printed deviation plus
    the rounding; the worst joint, a maximum over 3 seeds, within 5 %)."""
    out = tmp_path / "table.md"
    assert real_arms.main(["--arms", "kinova", "--controllers", "smc", "--seeds", "1",
                           "--out", str(out)]) == 0
    lines = out.read_text().strip().splitlines()
    assert capsys.readouterr().out.strip().splitlines() == lines
    assert len(lines) == 3 and lines[0].startswith("| arm | controller | RMSE after")
    cells = [cell.strip() for cell in lines[2].strip("|").split("|")]
    assert cells[:2] == ["kinova", "smc"] and len(cells) == 6
    mean, worst = float(cells[2]), float(cells[3])
    saturated, factor = float(cells[4].rstrip(" %")), float(cells[5].rstrip("x"))
    assert all(math.isfinite(v) and v >= 0 for v in (mean, worst, saturated, factor))
    assert "±" not in cells[2]  # one seed: no deviation
    scenario = with_overrides(load_scenario(DIAGRAMS / "robots" / "kinova.yaml"),
                              controller="smc", seed=0)
    result = simulate(scenario, logs=("tracking_error", "actuation"))
    after = result.metrics.rmse_after_transient
    assert cells[2] == f"{1e3 * np.mean(after):.3f}"
    assert cells[3] == f"{1e3 * np.max(after):.3f}"
    assert cells[4] == f"{100 * np.max(result.saturated_fraction):.1f} %"
    header, *rows = table_after((ROOT / "docs" / "robots.md").read_text(),
                                "## Every controller on every arm")
    row = next(r for r in rows if r[:2] == ["kinova", "smc"])
    docs_mean, docs_sd = mean_and_sd(row[2])
    assert abs(mean - docs_mean) <= 3 * docs_sd + half_unit(row[2]) + 1e-12
    assert abs(worst - float(row[3])) <= 0.05 * float(row[3])
    assert cells[4] == row[4]
