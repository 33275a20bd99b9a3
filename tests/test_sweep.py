"""``sot2-drake sweep``: study validation, the Dask engine against serial runs, the store."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
from pathlib import Path

import pandas as pd
import pytest
from images import assert_png_drawn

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


def test_a_sweep_on_two_workers_matches_serial_runs_and_resumes(tmp_path, dask_scheduler):
    path = write_study(tmp_path, SMALL)
    out = tmp_path / "out"
    first = run_sweep(path, out, scheduler=dask_scheduler, progress=None)  # the session's 2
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
    assert_png_drawn(written[0])
    assert drawn == [  # panels in sorted key order (leakage, learning_signal); choices by index
        ([1e-5, 1e-4], [0.01, 0.04], "o"), ([1e-3], [0.04 * 1.5], "x"),
        ([0, 1], [0.01, 0.04], "o"), ([0], [0.04 * 1.5], "x"),
    ]


# --------------------------------------------------------------------------------------------
# The command line's --resume: reused records, a source edit, failed runs, Ctrl-C

TINY = """\
controllers: [smc]
seeds: [0, 1]
duration: 0.3
transient: 0.1
grid:
  smc.feedback_gain: [30.0, 50.0]
"""
"""4 runs of 0.3 s with the SMC: a sweep of a few seconds in this process."""


def sweep_cli(capsys, path: Path, out: Path, *flags: str) -> tuple[int, str, str]:
    code = main(["sweep", str(path), "--out", str(out), "--workers", "1", *flags])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def stored_lines(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / RECORDS).read_text().splitlines()]


def test_source_hash_changes_with_a_source_edit_and_not_with_caches(tmp_path):
    from sot2_drake.experiments.sweep import source_hash

    tree = tmp_path / "sot2_drake"
    shutil.copytree(ROOT / "sot2_drake", tree, ignore=shutil.ignore_patterns("__pycache__"))
    before = source_hash(tree)
    assert before == source_hash(tree) and len(before) == 64
    (tree / "core" / "__pycache__").mkdir(exist_ok=True)
    (tree / "core" / "__pycache__" / "metrics.cpython-311.nbi").write_bytes(b"cache")
    (tree / "core" / ".metrics.py.swp").write_bytes(b"editor")
    source_hash.cache_clear()
    assert source_hash(tree) == before  # caches and hidden files are not sources
    metrics = tree / "core" / "metrics.py"
    metrics.write_text(metrics.read_text() + "\n# an edit\n")
    assert source_hash(tree) == before  # computed once per process (and root)
    source_hash.cache_clear()
    edited = source_hash(tree)
    assert edited != before
    metrics.rename(tree / "core" / "metrics_renamed.py")  # the same bytes, another file
    source_hash.cache_clear()
    assert source_hash(tree) not in (before, edited)
    assert source_hash() == before  # the package this process imports: the same files


def test_the_key_holds_the_code_and_the_run_identity_does_not():
    from sot2_drake.experiments.sweep import run_identity

    run = ("text", [("p", "{a: 1}")], "t2", "t2", 0, 0.5, None)
    assert task_key(*run, code="a") != task_key(*run, code="b")
    assert task_key(*run, code="a") == task_key(*run, code="a")
    assert run_identity(*run) == run_identity("text", [("q", "{a: 1}")], *run[2:])


def test_resume_from_the_command_line_reuses_records_and_reruns_after_a_source_edit(
    tmp_path, capsys, monkeypatch
):
    """The stale-record bug: before, the key held only the package version (always 0.1.0), so
    a --resume after a code change reused every record. The source hash is pointed at a copy of
    the package, which the test edits."""
    from sot2_drake.experiments import sweep

    tree = tmp_path / "sot2_drake"
    shutil.copytree(ROOT / "sot2_drake", tree, ignore=shutil.ignore_patterns("__pycache__"))
    real_hash = sweep.source_hash
    monkeypatch.setattr(sweep, "source_hash", lambda root=None: real_hash(tree))
    path, out = write_study(tmp_path, TINY), tmp_path / "out"
    code, stdout, err = sweep_cli(capsys, path, out)
    assert code == 0, err
    assert "4 runs (4 run now, 0 already stored): 4 ok" in stdout
    first = stored_lines(out)
    assert len(first) == 4 and len({r["code"] for r in first}) == 1

    code, stdout, _ = sweep_cli(capsys, path, out)  # no --resume: a non-empty --out is refused
    assert code == 2
    code, stdout, err = sweep_cli(capsys, path, out, "--resume")
    assert code == 0, err
    assert "4 runs (0 run now, 4 already stored): 4 ok" in stdout and len(stored_lines(out)) == 4

    # a source edit: the same study, the same scenarios, other code
    metrics = tree / "core" / "metrics.py"
    metrics.write_text(metrics.read_text() + "\n# an edit\n")
    real_hash.cache_clear()
    code, stdout, err = sweep_cli(capsys, path, out, "--resume")
    assert code == 0, err
    assert "4 runs (4 run now, 0 already stored): 4 ok" in stdout
    second = stored_lines(out)[4:]
    assert len(second) == 4 and {r["code"] for r in second}.isdisjoint({r["code"] for r in first})
    assert sorted(r["run"] for r in second) == sorted(r["run"] for r in first)
    table = pd.read_parquet(out / "results.parquet")  # this code's records only, none stale
    assert sorted(table["key"]) == sorted(r["key"] for r in second) and not table["stale"].any()

    # one more edit, and --keep-stale: the old records are kept, and said to be stale
    metrics.write_text(metrics.read_text() + "\n# another edit\n")
    real_hash.cache_clear()
    code, stdout, err = sweep_cli(capsys, path, out, "--keep-stale")
    assert code == 0, err
    assert ("4 runs (0 run now, 4 already stored (4 of them kept stale: stored by other code))"
            in stdout)
    assert "**4 of them kept stale**" in (out / "sweep.md").read_text()
    assert len(stored_lines(out)) == 8
    table = pd.read_parquet(out / "results.parquet")
    assert table["stale"].all() and sorted(table["key"]) == sorted(r["key"] for r in second)


def test_retry_failed_reruns_a_failed_record(tmp_path, capsys, monkeypatch):
    from sot2_drake.experiments import sweep

    real_simulate = sweep.simulate

    def flaky(scenario, **kwargs):  # seed 1 fails the first time round
        if scenario.seed == 1:
            raise RuntimeError("a worker ran out of memory")
        return real_simulate(scenario, **kwargs)

    monkeypatch.setattr(sweep, "simulate", flaky)
    path, out = write_study(tmp_path, TINY), tmp_path / "out"
    code, stdout, err = sweep_cli(capsys, path, out)
    assert code == 0, err
    assert "2 ok, 0 diverged, 2 failed" in stdout
    monkeypatch.setattr(sweep, "simulate", real_simulate)
    code, stdout, err = sweep_cli(capsys, path, out, "--resume")
    assert "0 run now" in stdout and "2 failed" in stdout  # --resume alone keeps them
    code, stdout, err = sweep_cli(capsys, path, out, "--retry-failed")
    assert code == 0, err
    assert "4 runs (2 run now, 2 already stored, 2 failed run again): 4 ok" in stdout
    lines = stored_lines(out)
    assert [r["status"] for r in lines] == ["ok", "failed", "ok", "failed", "ok", "ok"]
    assert len(ResultStore(out)) == 4  # the retried record replaces the failed one
    assert {r["status"] for r in ResultStore(out).records.values()} == {"ok"}
    assert set(pd.read_parquet(out / "results.parquet")["status"]) == {"ok"}


def test_ctrl_c_mid_sweep_leaves_a_store_that_resume_completes(tmp_path, capsys, monkeypatch):
    from sot2_drake.experiments import sweep

    real_run_task = sweep.run_task
    calls = []

    def interrupted(task):  # Ctrl-C during the third run
        calls.append(task.key)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_run_task(task)

    monkeypatch.setattr(sweep, "run_task", interrupted)
    path, out = write_study(tmp_path, TINY), tmp_path / "out"
    code, _, err = sweep_cli(capsys, path, out)
    assert code == 130 and "interrupted" in err
    assert len(stored_lines(out)) == 2  # the two finished runs
    assert len(pd.read_parquet(out / "results.parquet")) == 2  # written on the way out
    monkeypatch.setattr(sweep, "run_task", real_run_task)
    code, stdout, err = sweep_cli(capsys, path, out, "--resume")
    assert code == 0, err
    assert "4 runs (2 run now, 2 already stored): 4 ok" in stdout
    assert sorted(r["key"] for r in stored_lines(out)) == sorted(set(calls[:2]) | {
        t.key for t in study_tasks(load_study(path))})
    assert len(pd.read_parquet(out / "results.parquet")) == 4
