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
from sot2_drake.experiments.runner import run_grid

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
