"""The numbers users read, recomputed from their sources: the metrics on hand-computed arrays,
`run`'s printed table against its --json and its logs, table2.md's mean ± std against the runs
it summarises (issue 15, reporting paths)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from sot2_drake.cli import main
from sot2_drake.core.metrics import rmse, tracking_metrics
from sot2_drake.experiments.paper import experiment_grid, format_tables
from sot2_drake.experiments.runner import RunRecord, mean_std, run_grid

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


def test_tracking_metrics_by_hand():
    times = np.array([0.0, 0.5, 1.0, 1.5])
    error = np.array([[3.0, -4.0, 0.0, 2.0],
                      [1.0, 1.0, -1.0, -1.0]])
    m = tracking_metrics(times, error, transient=1.0)
    np.testing.assert_allclose(m.rmse, [math.sqrt((9 + 16 + 0 + 4) / 4), 1.0])
    np.testing.assert_allclose(m.rmse_after_transient, [math.sqrt((0 + 4) / 2), 1.0])
    np.testing.assert_allclose(m.max_abs_error, [4.0, 1.0])
    np.testing.assert_allclose(rmse(np.array([[2.0, -2.0]])), [2.0])
    with pytest.raises(ValueError, match="no sample at or after"):
        tracking_metrics(times, error, transient=2.0)
    with pytest.raises(ValueError, match="3 sample times for 4 samples"):
        tracking_metrics(times[:3], error, transient=0.0)


def test_run_prints_what_its_json_and_logs_say(tmp_path, capsys):
    scenario = tmp_path / "s.yaml"
    scenario.write_text("name: s\nduration: 1.0\nmetrics: {transient: 0.4}\n"
                        "disturbances: {base_jitter: {enabled: true}}\n")
    code = main(["run", str(scenario), "--json", str(tmp_path / "r.json"), "--out",
                 str(tmp_path / "out")])
    printed = capsys.readouterr().out
    assert code == 0
    summary = json.loads((tmp_path / "r.json").read_text())
    rows = [line.split() for line in printed.splitlines() if re.match(r"^\s+\d+\s", line)]
    assert [int(row[0]) for row in rows] == [1, 2, 3]
    table = np.array([[float(v) for v in row[1:]] for row in rows])
    for column, key in enumerate(("rmse", "rmse_after_transient", "max_abs_error")):
        np.testing.assert_allclose(table[:, column], summary[key], atol=5e-7)  # 6 decimals
    logs = np.load(tmp_path / "out" / "s_smc_seed0_logs.npz")
    times, error = logs["tracking_error/times"], logs["tracking_error/data"][:3]
    after = times >= 0.4
    np.testing.assert_allclose(np.sqrt(np.mean(error[:, after] ** 2, axis=1)),
                               summary["rmse_after_transient"], rtol=1e-12)
    np.testing.assert_allclose(np.abs(error).max(axis=1), summary["max_abs_error"],
                               rtol=1e-12)


def test_table2_mean_and_std_come_from_the_runs():
    """Two seeds, so the sample std (ddof 1) path runs; every cell of the 5.2 tables equals
    the mean ± std recomputed from the records' summaries."""
    specs = [s for s in experiment_grid(DIAGRAMS, ["smc", "t2"], seeds=2, duration=3.0)
             if "5_2" in s.scenario_path]
    records = run_grid(specs, jobs=1)
    table = format_tables(records, ["smc", "t2"])
    for key, window in (("rmse", "whole run"), ("rmse_after_transient", "after the transient")):
        section = table.split(f"(Table 2): {window}")[1].split("##")[0]
        rows = [line for line in section.splitlines() if re.match(r"^\| \d \|", line)]
        assert len(rows) == 3
        for controller, column in (("smc", 3), ("t2", 5)):  # each after the paper's column
            values = np.array([r.summary[key] for r in records if r.controller == controller])
            assert values.shape == (2, 3) and np.any(values[0] != values[1])
            mean, std = values.mean(axis=0), values.std(axis=0, ddof=1)
            for joint, row in enumerate(rows):
                cell = row.split("|")[column].strip()
                assert cell == f"{mean[joint]:.6f} ± {std[joint]:.6f}", (controller, key, cell)


def test_paper_figures_draw_the_runs_they_name(tmp_path, monkeypatch):
    """fig7's curves are the logged errors of the runs they are labelled with (seed 0)."""
    from sot2_drake.experiments.paper import write_figures
    from sot2_drake.views import plots

    specs = [s for s in experiment_grid(DIAGRAMS, ["smc", "t2"], seeds=1, duration=2.5)
             if "5_1" in s.scenario_path]
    records = run_grid(specs, jobs=1)
    drawn = {}

    def capture(runs, path, **kwargs):
        drawn[Path(path).name] = runs
        return Path(path)

    monkeypatch.setattr(plots, "plot_tracking_errors", capture)
    write_figures(records, ["smc", "t2"], tmp_path)
    runs = {label: (times, error) for label, times, error in drawn["fig7.png"]}
    assert set(runs) == {"SMC", "T2-SOFNNEC"}
    for record, label in zip(records, ("SMC", "T2-SOFNNEC"), strict=True):
        times, error = record.logs["tracking_error"]
        np.testing.assert_array_equal(runs[label][0], times)
        np.testing.assert_array_equal(runs[label][1], error[:3])  # positions, not velocities


def fabricated(specs, diverging: dict[str, set[int]]) -> list[RunRecord]:
    """One record per spec, no simulation: RMSE 0.01·(joint + 1)·(seed + 1) (+ 0.001 per
    controller index), or diverged at 1.25 s for the seeds ``diverging[controller]`` names."""
    records = []
    for spec in specs:
        scenario = Path(spec.scenario_path).stem
        label = spec.label or spec.controller
        summary = {"scenario": scenario, "source": spec.scenario_path, "controller": label,
                   "seed": spec.seed, "duration": 20.0, "transient": 2.0}
        if spec.seed in diverging.get(label, set()):
            summary.update(status="diverged", diverged_at=1.25, message="divergence bound",
                           rmse=None, rmse_after_transient=None, max_abs_error=None)
        else:
            rmse = [0.01 * (j + 1) * (spec.seed + 1) + 0.001 * len(label) for j in range(3)]
            summary.update(status="ok", rmse=rmse, rmse_after_transient=rmse,
                           max_abs_error=rmse)
        records.append(RunRecord(scenario, label, spec.seed, summary))
    return records


def rows_of(table: str, title: str) -> list[list[str]]:
    section = table.split(title)[1].split("##")[0]
    return [[c.strip() for c in line.strip("|").split("|")]
            for line in section.splitlines() if re.match(r"^\| (\d|all) \|", line)]


def test_table2_says_how_many_runs_diverged_in_every_cell():
    """smc (the first controller) diverges in every seed of 5.1, t2 (a later one) in every
    seed of 5.2 and in one of three of 5.3; every run of 5.3's smc finishes."""
    specs = experiment_grid(DIAGRAMS, ["smc", "t2"], seeds=3, duration=None)
    records = fabricated(specs, {})
    for record in records:
        if ((record.scenario, record.controller) in {("paper_5_1_base_jitter", "smc"),
                                                    ("paper_5_2_jitter_interference", "t2")}
                or (record.scenario, record.controller, record.seed)
                == ("paper_5_3_outage", "t2", 1)):
            record.summary.update(status="diverged", diverged_at=1.25, rmse=None,
                                  rmse_after_transient=None)
    table = format_tables(records, ["smc", "t2"])
    assert "of 3 seed(s) (7 of 18 runs diverged" in table  # 3 + 3 + 1
    five_one = rows_of(table, "5.1 base jitter: whole run")
    assert [row[0] for row in five_one] == ["1", "2", "3"]  # not empty: t2 sets the joints
    assert all(row[1] == "diverged (3 of 3)" for row in five_one)
    t2 = [r for r in records if r.scenario == "paper_5_1_base_jitter" and r.controller == "t2"]
    mean, std = mean_std(t2, "rmse")
    expected = [f"{m:.6f} ± {s:.6f}" for m, s in zip(mean, std, strict=True)]
    assert [row[2] for row in five_one] == expected
    five_two = rows_of(table, "(Table 2): after the transient")
    assert [row[:2] for row in five_two] == [["1", "0.026075"], ["2", "0.029306"],
                                             ["3", "0.024777"]]
    assert all(row[4] == "diverged (3 of 3)" for row in five_two)  # t2 (ours), no IndexError
    five_three = rows_of(table, "5.3 base jitter + signal interference + 1 s control outage: "
                                "whole run")
    finished = [r for r in records if r.scenario == "paper_5_3_outage"
                and r.controller == "t2" and not r.diverged]
    assert len(finished) == 2
    values = np.array([r.summary["rmse"] for r in finished])
    for joint, row in enumerate(five_three):
        assert row[2] == (f"{values[:, joint].mean():.6f} ± {values[:, joint].std(ddof=1):.6f}"
                          " (1 of 3 diverged)")
        assert "diverged" not in row[1]


def test_table2_when_every_run_of_a_scenario_diverged():
    specs = [s for s in experiment_grid(DIAGRAMS, ["smc", "t2"], seeds=2, duration=None)
             if "5_1" in s.scenario_path]
    table = format_tables(fabricated(specs, {"smc": {0, 1}, "t2": {0, 1}}), ["smc", "t2"])
    assert rows_of(table, "5.1 base jitter: whole run") == [
        ["all", "diverged (2 of 2)", "diverged (2 of 2)"]]
    assert "(4 of 4 runs diverged" in table
    single = format_tables(fabricated(specs[:1], {"smc": {0}}), ["smc"])
    assert rows_of(single, "5.1 base jitter: whole run") == [["all", "diverged"]]


def test_paper_writes_every_run_before_the_tables(tmp_path, monkeypatch, capsys):
    """`sot2-drake paper` with t2 (not the first controller) diverging in every seed: the
    command finishes, results.json has every run, the cells say so; and a table that cannot
    be formatted is a one-line error (exit 1) after results.json and the logs are written."""
    from sot2_drake.experiments import paper

    def grid(specs, *args, **kwargs):
        records = fabricated(specs, {"t2": {0, 1}})
        times = np.linspace(0.0, 1.0, 5)
        records[0].logs = {"tracking_error": (times, np.ones((6, 5)))}
        records[0].summary["max_abs_error"] = np.array([0.5, 0.25, 0.125])  # NumPy in JSON
        return records

    monkeypatch.setattr(paper, "run_grid", grid)
    monkeypatch.setattr(paper, "write_figures", lambda *args: [])
    out = tmp_path / "paper"
    code = main(["paper", "--seeds", "2", "--workers", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert len(runs) == 3 * len(paper.PAPER_CONTROLLERS) * 2
    assert sum(run["status"] == "diverged" for run in runs) == 3 * 2
    assert runs[0]["max_abs_error"] == [0.5, 0.25, 0.125]
    table = (out / "table2.md").read_text()
    assert table in printed
    for row in rows_of(table, "(Table 2): whole run"):
        assert row[6] == "diverged (2 of 2)"  # joint, SMC paper/ours, T1 paper/ours, T2 paper
    first = paper.experiment_grid(DIAGRAMS, ["smc"], 1, None)[0]
    logs = np.load(out / "logs" / f"{Path(first.scenario_path).stem}_smc_seed0_logs.npz")
    np.testing.assert_array_equal(logs["tracking_error/data"], np.ones((6, 5)))

    def broken(records, controllers):
        raise IndexError("list index out of range")

    monkeypatch.setattr(paper, "format_tables", broken)
    again = tmp_path / "again"
    code = main(["paper", "--seeds", "2", "--workers", "1", "--out", str(again)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert "report failed: table2.md could not be formatted (IndexError" in err[0]
    assert str(again / "results.json") in err[0]
    assert json.loads((again / "results.json").read_text())["runs"] == runs
    assert (again / "logs").is_dir() and not (again / "table2.md").exists()
