"""``sot2-drake sweep``: study validation, the Dask engine against serial runs, the store."""

from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path

import pandas as pd
import pytest

from sot2_drake.cli import main
from sot2_drake.experiments.study import load_study, parameter_points
from sot2_drake.experiments.sweep import run_sweep, study_tasks, task_key
from sot2_drake.experiments.sweep_store import RECORDS, ResultStore
from sot2_drake.scenario.schema import load_scenario, with_overrides, with_text
from sot2_drake.scenario.wiring import simulate

ROOT = Path(__file__).resolve().parents[1]
SINE = ROOT / "diagrams" / "smc_sine.yaml"
GAINS = (30.0, 50.0)
SEEDS = (0, 1)


def write_study(tmp_path: Path, body: str, name: str = "study.yaml") -> Path:
    path = tmp_path / name
    path.write_text(f"scenarios: [{SINE}]\n" + body)
    return path


SMALL = """\
controllers: [t2]
seeds: [0, 1]
duration: 0.5
transient: 0.1
grid:
  smc.feedback_gain: [30.0, 50.0, '[1.0, 2.0]']
"""
"""2 gains × 2 seeds that run, and a per-joint vector of the wrong size (2 for 3 joints) that
passes the checks before the run but raises when the diagram is built."""


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("controllers: [smc]\nbogus: 1\n", "bogus: unknown key"),
        ("grid: {fuzzy.eta_wieght: [1.0]}\n", "grid.fuzzy.eta_wieght: fuzzy.eta_wieght: "
                                              "unknown key"),
        ("grid: {smc.feedback_gain: [fast]}\n", "grid.smc.feedback_gain: "),
        ("grid: {fuzzy.eta_weight: []}\n", "grid.fuzzy.eta_weight: empty list of values"),
        ("grid: {smc.feedback_gain: [{a: 1}]}\n", "grid.smc.feedback_gain[0]: expected a number"),
        ("random: {samples: 3, parameters: {fuzzy.leakage: {log_uniform: [0.0, 1.0]}}}\n",
         "random.parameters.fuzzy.leakage.log_uniform: expected [low, high] with low < high "
         "and low > 0"),
        ("random: {samples: 3, parameters: {fuzzy.leakage: {uniform: [0, 1], choice: [1]}}}\n",
         "random.parameters.fuzzy.leakage: give exactly one of"),
        ("random: {samples: 2, parameters: {fuzzy.learning_signal: {uniform: [0, 1]}}}\n",
         "random.parameters.fuzzy.learning_signal: uniform and log_uniform draw numbers"),
        ("random: {samples: 2, parameters: {fuzzy.leakage: {unifrom: [0, 1]}}}\n",
         "random.parameters.fuzzy.leakage.unifrom: unknown key"),
        ("random: {samples: 0, parameters: {fuzzy.leakage: {uniform: [0, 1]}}}\n",
         "random.samples: must be >= 1"),
        ("controllers: [t3]\n", "controllers: unknown controller(s) t3"),
        ("seeds: []\n", "seeds: empty"),
        ("seeds: [0.5]\n", "seeds[0]: expected an integer"),
        ("duration: 1.0\n", "metrics.transient (2.0 s) must be shorter than duration (1.0 s)"),
    ],
)
def test_a_bad_study_exits_2_with_one_line_naming_the_key(tmp_path, capsys, body, expected):
    path = write_study(tmp_path, body)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert expected in err, err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_a_glob_that_matches_nothing_is_named(tmp_path, capsys):
    path = tmp_path / "study.yaml"
    path.write_text("scenarios: [nowhere/*.yaml]\n")
    assert main(["sweep", str(path)]) == 2
    assert "scenarios[0]: no file matches 'nowhere/*.yaml'" in capsys.readouterr().err


def test_an_unreachable_scheduler_exits_2(tmp_path, capsys):
    path = write_study(tmp_path, "controllers: [smc]\nduration: 2.5\n")
    code = main(["sweep", str(path), "--scheduler", "tcp://127.0.0.1:9", "--timeout", "1",
                 "--out", str(tmp_path / "out")])
    assert code == 2
    assert "cannot reach scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err


def test_the_grid_is_the_full_product_and_random_draws_are_seeded(tmp_path):
    path = write_study(tmp_path, (
        "grid: {smc.feedback_gain: [30.0, 50.0], fuzzy.eta_weight: [1, 2, 3]}\n"
        "random: {samples: 2, seed: 7, parameters: {fuzzy.leakage: {log_uniform: [1e-5, 1e-3]},"
        " fuzzy.learning_signal: {choice: [error, sliding_surface]}}}\n"
    ))
    study = load_study(path)
    points = parameter_points(study)
    assert len(points) == 2 * 3 * 2
    assert points == parameter_points(load_study(path))  # seeded: the same draws
    leakages = {dict(p)["fuzzy.leakage"] for p in points}
    assert len(leakages) == 2 and all(1e-5 <= v < 1e-3 for v in leakages)
    assert len(study_tasks(study)) == 12  # 1 scenario × 12 points × t2 × seed 0


def test_the_key_changes_with_the_run_and_not_otherwise():
    base = task_key("text", [("p", "{a: 1}")], "t2", "t2", 0, 0.5, None)
    assert base == task_key("text", [("other label", "{a: 1}")], "t2", "t2", 0, 0.5, None)
    assert base != task_key("text", [("p", "{a: 2}")], "t2", "t2", 0, 0.5, None)
    assert base != task_key("text", [("p", "{a: 1}")], "t2", "t2", 1, 0.5, None)
    assert base != task_key("text", [("p", "{a: 1}")], "smc", "smc", 0, 0.5, None)


def serial_rmse(gain: float, seed: int) -> list[float]:
    """The same run in this process, as `sot2-drake run` builds it."""
    scenario = with_text(load_scenario(SINE), f"{{smc: {{feedback_gain: [{gain}]}}}}")
    scenario = with_overrides(scenario, controller="t2", seed=seed, duration=0.5, transient=0.1)
    return simulate(scenario).summary()["rmse"]


def test_a_sweep_on_two_workers_matches_serial_runs_and_resumes(tmp_path):
    path = write_study(tmp_path, SMALL)
    out = tmp_path / "out"
    first = run_sweep(path, out, workers=2, progress=None)
    assert (first.executed, first.skipped) == (6, 0)
    records = {(r["params"]["smc.feedback_gain"], r["seed"]): r
               for r in first.store.records.values()}
    for gain in GAINS:
        for seed in SEEDS:
            record = records[(gain, seed)]
            assert record["status"] == "ok", record
            assert record["rmse"] == serial_rmse(gain, seed)  # exactly: same seeds
    for seed in SEEDS:
        failed = records[("[1.0, 2.0]", seed)]
        assert failed["status"] == "failed"
        assert "2 entries; expected 1 or 3" in failed["message"]
        assert "rmse" not in failed  # no metrics: a result, not a number
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 6 and set(table["status"]) == {"ok", "failed"}
    assert "smc.feedback_gain" in table.columns
    assert "| t2 | 50 |" in (out / "sweep.md").read_text()

    # An interrupted sweep: two records missing, and the last line cut mid-write.
    lines = (out / RECORDS).read_text().splitlines(keepends=True)
    kept, lost = lines[:3], lines[3:]
    (out / RECORDS).write_text("".join(kept) + lost[0][:40])
    assert len(ResultStore(out)) == 3  # the cut line is not a record (and is dropped)
    with pytest.raises(ValueError, match="pass --resume"):
        run_sweep(path, out, workers=1, progress=None)
    second = run_sweep(path, out, workers=1, resume=True, progress=None)
    assert (second.executed, second.skipped) == (3, 3)
    stored = [json.loads(line) for line in (out / RECORDS).read_text().splitlines()]
    assert sorted(r["key"] for r in stored) == sorted(first.store.records)  # each key once
    for record in stored:  # 1 worker and 2 workers: the same records
        before = first.store.records[record["key"]]
        assert (record["status"], record.get("rmse")) == (before["status"], before.get("rmse"))
    assert run_sweep(path, out, resume=True, progress=None).executed == 0  # no cluster needed


def test_a_worker_killed_mid_sweep_loses_no_run_and_stores_each_key_once(tmp_path):
    path = write_study(tmp_path, SMALL.replace("duration: 0.5", "duration: 1.5"))
    killed: list[int] = []

    def kill_a_worker(done, total, record, elapsed):  # the worker that just finished one
        if not killed:
            killed.append(int(record["worker"].rsplit(":", 1)[1]))
            os.kill(killed[0], signal.SIGKILL)

    outcome = run_sweep(path, tmp_path / "out", workers=2, progress=kill_a_worker)
    assert killed
    stored = [json.loads(line) for line in (tmp_path / "out" / RECORDS).read_text().splitlines()]
    assert sorted(r["key"] for r in stored) == sorted(t.key for t in outcome.tasks)
    assert [r["status"] for r in stored].count("ok") == 4


@pytest.mark.parametrize("name, runs", [("paper_preset", 21), ("stability_smc_t2", 50),
                                        ("fuzzy_defaults", 8 * 12 * 3)])
def test_the_example_studies_load_and_expand(name, runs):
    study = load_study(ROOT / "examples" / "studies" / f"{name}.yaml")
    tasks = study_tasks(study)  # every run built and checked, none run
    assert len(tasks) == runs and len({t.key for t in tasks}) == runs


def test_a_random_search_plots_each_configuration_against_each_parameter(tmp_path,
                                                                         monkeypatch):
    """write_marginals: one panel per sampled parameter; every finished configuration at its
    objective, the one with a diverged run as × at the top of the panel (1.5 × the worst)."""
    from matplotlib.axes import Axes

    from sot2_drake.experiments.sweep_report import write_marginals

    study = load_study(write_study(tmp_path, (
        "random: {samples: 3, parameters: {fuzzy.leakage: {log_uniform: [1e-5, 1e-3]},"
        " fuzzy.learning_signal: {choice: [error, sliding_surface]}}}\n")))
    rows = [
        {"scenario": "s", "controller": "t2", "objective": objective, "diverged": diverged,
         "failed": 0, "params": {"fuzzy.leakage": leakage, "fuzzy.learning_signal": signal}}
        for leakage, signal, objective, diverged in (
            (1e-5, "error", 0.01, 0), (1e-4, "sliding_surface", 0.04, 0),
            (1e-3, "error", math.nan, 1))
    ]
    drawn = []
    original = Axes.scatter

    def record(self, xs, ys, **kwargs):
        drawn.append((list(xs), list(ys), kwargs["marker"]))
        return original(self, xs, ys, **kwargs)

    monkeypatch.setattr(Axes, "scatter", record)
    written = write_marginals(study, rows, tmp_path)
    assert [p.name for p in written] == ["s_marginals.png"]
    assert written[0].stat().st_size > 10_000
    assert drawn == [  # panels in sorted key order (leakage, learning_signal); choices by index
        ([1e-5, 1e-4], [0.01, 0.04], "o"), ([1e-3], [0.04 * 1.5], "x"),
        ([0, 1], [0.01, 0.04], "o"), ([0], [0.04 * 1.5], "x"),
    ]
