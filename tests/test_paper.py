"""`sot2-drake paper`: the experiment grid, its tables and figures, and its determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from images import assert_png_drawn

from sot2_drake.cli import main
from sot2_drake.experiments.paper import PAPER_LOGS, SCENARIOS, experiment_grid
from sot2_drake.experiments.runner import RunSpec, run_grid, run_one

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """`paper --quick --workers 2`, on the engine's own LocalCluster of 2 (the suite's one
    check of that path against in-process runs: the test below). The engine's LocalCluster
    spawns its workers: Python 3.12+ warns (DeprecationWarning) when a process with threads
    forks, and 3.14 changes the default; no such warning is raised while the grid runs (every
    one recorded: os.fork() only writes it, even with warnings as errors)."""
    import warnings

    out = tmp_path_factory.mktemp("paper")
    with warnings.catch_warnings(record=True) as caught:
        warnings.filterwarnings("always", r".*multi-threaded, use of fork\(\)",
                                DeprecationWarning)
        code = main(["paper", "--quick", "--workers", "2", "--out", str(out),
                     "--diagrams", str(DIAGRAMS)])
    forks = [str(w.message) for w in caught if "use of fork()" in str(w.message)]
    assert not forks, forks
    assert code == 0
    return out


def test_quick_paper_writes_tables_results_and_figures(quick_run):
    table = (quick_run / "table2.md").read_text()
    for scenario_title in ("5.1 base jitter", "5.2 base jitter + signal interference",
                           "5.3 base jitter"):
        assert scenario_title in table
    assert "0.026075" in table and "0.004734" in table  # the paper's Table 2 beside ours
    assert "whole run" in table and "after the transient" in table
    # The short Table 2 (README.md, docs/paper.md): the docs' layout, each "ours" cell the
    # mean over the seeds (one here) of the 5.2 runs' whole-run RMSE, to 4 decimals.
    short = (quick_run / "table2_5_2.md").read_text().splitlines()
    assert short[0] == ("| joint | SMC paper | SMC ours | T1 paper | T1 ours | T2 paper | T2 ours "
                        "| IDC ours | PID ours |") and len(short) == 5
    rmse = {run["controller"]: run["rmse"] for run in json.loads(
        (quick_run / "results.json").read_text())["runs"]
        if run["scenario"] == "paper_5_2_jitter_interference"}
    for joint, line in enumerate(short[2:]):
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        for column, controller in ((2, "smc"), (4, "t1"), (6, "t2"), (7, "idc"), (8, "pid")):
            assert cells[column] == f"{rmse[controller][joint]:.4f} ± 0.0000"
    results = json.loads((quick_run / "results.json").read_text())
    runs = results["runs"]
    controllers = {run["controller"] for run in runs}
    assert {"smc", "t1", "t2"} <= controllers
    assert {run["scenario"] for run in runs} == set(SCENARIOS)
    for run in runs:
        assert len(run["rmse"]) == 3 and all(np.isfinite(run["rmse"]))
        if run["controller"] in ("t1", "t2"):
            assert 1 <= run["final_rules"] <= run["max_rules_seen"]
    for number in (7, 8, 9, 10, 11):
        assert_png_drawn(quick_run / f"fig{number}.png")


def test_paper_on_two_workers_gives_the_numbers_of_in_process_serial_runs(quick_run):
    """`paper --quick --workers 2` (a LocalCluster of two worker processes) against the same
    runs one after another in this process (``jobs=1``, no cluster): identical numbers."""
    runs = {(r["scenario"], r["controller"]): r
            for r in json.loads((quick_run / "results.json").read_text())["runs"]}
    specs = [s for s in experiment_grid(DIAGRAMS, ["smc", "t2", "t2_default"], 1, 4.0)
             if "5_2" in s.scenario_path]
    serial = run_grid(specs, jobs=1)
    assert len(serial) == 3
    for record in serial:
        stored = runs[(record.scenario, record.controller)]
        for key in ("rmse", "rmse_after_transient", "max_abs_error", "final_rules",
                    "max_rules_seen", "status"):
            assert stored.get(key) == record.summary.get(key), (record.controller, key)


def test_missing_diagrams_folder_is_a_clear_error(tmp_path, capsys):
    code = main(["paper", "--quick", "--out", str(tmp_path / "o"), "--diagrams", str(tmp_path)])
    assert code == 2
    assert "paper_5_1_base_jitter.yaml: scenario file not found" in capsys.readouterr().err


def test_run_one_keeps_thinned_logs_for_figures():
    path = str(DIAGRAMS / "paper_5_1_base_jitter.yaml")
    record = run_one(RunSpec(path, "t2", 0, 2.5, PAPER_LOGS))
    times, error = record.logs["tracking_error"]
    assert error.shape == (6, times.size) and times[1] - times[0] == pytest.approx(0.005)
    assert "num_rules" in record.logs and "index" in record.logs


def test_t2_beats_smc_on_every_joint_in_5_2_over_five_seeds(dask_scheduler):
    path = str(DIAGRAMS / "paper_5_2_jitter_interference.yaml")
    specs = [RunSpec(path, c, seed, 8.0) for c in ("smc", "t2") for seed in range(5)]
    records = run_grid(specs, scheduler=dask_scheduler)
    assert [(r.controller, r.seed) for r in records] == [(s.controller, s.seed) for s in specs]
    smc = np.array([r.summary["rmse_after_transient"] for r in records[:5]])
    t2 = np.array([r.summary["rmse_after_transient"] for r in records[5:]])
    # different seeds, different noise (each pair of seeds, either controller)
    for runs in (smc, t2):
        assert len({tuple(rmse) for rmse in runs}) == 5, runs
    print("5.2 after transient, smc:", smc.mean(axis=0), "t2:", t2.mean(axis=0))
    assert np.all(t2 < smc), (smc, t2)
    assert np.all(t2.mean(axis=0) < 0.3 * smc.mean(axis=0))


def test_every_checked_in_scenario_loads():
    from sot2_drake.scenario.schema import load_scenario

    paths = sorted(DIAGRAMS.glob("*.yaml"))
    assert len(paths) >= 4
    for path in paths:
        scenario = load_scenario(path)
        assert scenario.duration > scenario.metrics.transient


@pytest.mark.parametrize(
    "edit, message",
    [
        (("seed: 0", "seed: 0\nsead: 1"), "sead: unknown key"),
        (("low: [0.0], high: [10.0], sign: -1.0}\n  signal",
          "low: [20.0], high: [10.0], sign: -1.0}\n  signal"), "must be <= high"),
    ],
)
def test_bad_paper_yaml_fails_with_exit_code_2(tmp_path, capsys, edit, message):
    text = (DIAGRAMS / "paper_5_2_jitter_interference.yaml").read_text()
    old, new = edit
    assert old in text
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(old, new, 1))
    code = main(["run", str(path), "--duration", "0.05"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert str(path) in err


def test_negative_delay_fails_with_exit_code_2(tmp_path, capsys):
    text = (DIAGRAMS / "paper_5_3_outage.yaml").read_text()
    path = tmp_path / "bad_delay.yaml"
    path.write_text(text.replace("command_delay_periods: 0", "command_delay_periods: -1"))
    code = main(["run", str(path), "--duration", "0.05"])
    err = capsys.readouterr().err
    assert code == 2 and "num_periods" in err and "Traceback" not in err
