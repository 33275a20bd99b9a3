"""The robustness suite's yardstick: one controller model for every controller, smc_i as the
one-rule network, diverged runs as results, and `sot2-drake suite` end to end."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from images import assert_png_drawn

from sot2_drake.cli import main
from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.runner import RunRecord, mean_std
from sot2_drake.experiments.suite import (
    QUICK_DURATION,
    format_suite,
    geometric_mean,
    ratios_to_reference,
)
from sot2_drake.scenario.schema import load_scenario, scenario_from_text
from sot2_drake.scenario.wiring import simulate

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
REFERENCE = ("reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0], "
             "offset: [0.0, 0.3, -0.3]}\n")


def run(controller: str, mass_scale: float, duration: float = 8.0) -> np.ndarray:
    text = (REFERENCE + f"controller: {controller}\nduration: {duration}\n"
            f"metrics: {{transient: 4.0}}\ncontroller_model: {{mass_scale: {mass_scale}}}\n")
    return simulate(scenario_from_text(text)).metrics.rmse_after_transient


@pytest.mark.parametrize(
    ("controller", "exact_bound", "wrong_floor"),
    # Observed after 4 s of 8 s (rad), exact model / masses x0.7:
    # smc 1.6e-4 / 0.51 (joint 2), idc 3.0e-4 / 0.11, pid 0.075 / 0.15.
    [("smc", 5e-4, 0.2), ("idc", 1e-3, 0.05), ("pid", 0.2, 0.1)],
)
def test_the_shared_model_reaches_every_controller(controller, exact_bound, wrong_floor):
    exact, wrong = run(controller, 1.0), run(controller, 0.7)
    assert exact[1] < exact_bound
    assert wrong[1] > wrong_floor and wrong[1] > 1.5 * exact[1]


def test_the_old_model_keys_name_their_new_home():
    for old, new in (("model_mass_scale: 0.7", "controller_model.mass_scale"),
                     ("model_friction: [1.0]", "controller_model.coulomb_friction"),
                     ("friction_smoothing: 0.1", "controller_model.friction_smoothing")):
        with pytest.raises(ScenarioError, match=rf"smc\.\w+: this key moved to {new}"):
            scenario_from_text(f"smc: {{{old}}}")


def test_per_body_mass_scales_must_match_the_bodies():
    text = "controller_model: {body_mass_scales: [1.0, 2.0]}\nduration: 0.1\n"
    with pytest.raises(ScenarioError, match="body_mass_scales has 2 entries; the arm has 3"):
        simulate(scenario_from_text(text + "metrics: {transient: 0.05}\n"))


def test_smc_i_is_the_one_rule_network():
    """φ ≡ 1 with one rule, so t2 at max_rules 1 is ω += η e: the same logged run."""
    base = dataclasses.replace(
        load_scenario(DIAGRAMS / "paper_5_2_jitter_interference.yaml"), duration=3.0
    )
    integral = simulate(dataclasses.replace(base, controller="smc_i"))
    one_rule = simulate(dataclasses.replace(
        base, controller="t2", fuzzy=dataclasses.replace(base.fuzzy, max_rules=1)
    ))
    assert np.all(one_rule.logs["num_rules"][1][:, 1:] == 1)  # logged one sample late
    for name, tolerance in (("tracking_error", 1e-12), ("compensation", 1e-12)):
        a, b = integral.logs[name][1], one_rule.logs[name][1]
        scale = max(1.0, float(np.abs(b).max()))
        # observed: 2.2e-16 rad on the error, 1.2e-14 N·m on a ~30 N·m compensation
        assert np.abs(a - b).max() <= tolerance * scale, name
    assert np.abs(integral.logs["compensation"][1]).max() > 1.0  # it did learn something


def test_smc_i_follows_its_own_settings():
    text = ("controller: smc_i\nduration: 2.0\nmetrics: {transient: 1.0}\n"
            "disturbances: {base_jitter: {enabled: true}}\nsmc_i: {gain: [0.1], limit: 2.0}\n")
    compensation = simulate(scenario_from_text(text)).logs["compensation"][1]
    assert np.abs(compensation).max() == pytest.approx(2.0)  # held at the limit
    with pytest.raises(ScenarioError, match="smc_i: signal must be one of"):
        simulate(scenario_from_text(text.replace("limit: 2.0", "limit: 2.0, signal: speed")))


def test_a_diverged_run_is_a_result_not_a_number(tmp_path, capsys):
    path = tmp_path / "unstable.yaml"
    path.write_text("name: unstable\ncontrol_period: 0.5\nduration: 20.0\n")
    result = simulate(load_scenario(path))
    assert result.status == "diverged" and result.metrics is None
    assert 0.0 < result.diverged_at < 20.0 and "divergence bound" in result.message
    summary = result.summary()
    assert summary["rmse"] is None and summary["status"] == "diverged"
    code = main(["run", str(path), "--json", str(tmp_path / "r.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "diverged at t = " in err[0]
    assert json.loads((tmp_path / "r.json").read_text())["status"] == "diverged"


def test_the_divergence_bound_is_configurable():
    text = ("controller: smc\nduration: 4.0\ncontroller_model: {mass_scale: 0.7}\n"
            "metrics: {transient: 1.0, divergence_bound: 0.05}\n")
    result = simulate(scenario_from_text(REFERENCE + text))
    assert result.diverged and result.diverged_at < 4.0  # SMC leaves ~0.5 rad here


def record(scenario: str, controller: str, seed: int, rmse: list[float] | None,
           status: str = "ok") -> RunRecord:
    summary = {"scenario": scenario, "controller": controller, "seed": seed, "status": status,
               "transient": 2.0, "duration": 20.0, "rmse": rmse, "rmse_after_transient": rmse}
    if status == "diverged":
        summary["diverged_at"] = 3.5
    return RunRecord(scenario, controller, seed, summary)


def test_suite_table_numbers_come_from_the_runs():
    records = [
        record("a", "smc", 0, [0.2, 0.4]), record("a", "smc", 1, [0.4, 0.4]),
        record("a", "t2", 0, [0.1, 0.8]), record("a", "t2", 1, [0.1, 0.4]),
        record("b", "smc", 0, [1.0, 1.0]), record("b", "t2", 0, None, "diverged"),
        record("b", "t2", 1, [0.5, 0.25]),
    ]
    mean, std = mean_std(records[:2], "rmse_after_transient")
    np.testing.assert_allclose(mean, [0.3, 0.4])
    np.testing.assert_allclose(std, [math.sqrt(0.02), 0.0])
    ratios = ratios_to_reference(records, ["smc", "t2"])
    np.testing.assert_allclose(ratios["t2"]["a"], [0.1 / 0.3, 0.6 / 0.4])
    np.testing.assert_allclose(ratios["t2"]["b"], [0.5, 0.25])  # over the finished run
    table = format_suite(records, ["smc", "t2"])
    expected = geometric_mean([0.1 / 0.3, 1.5, 0.5, 0.25])
    assert f"| t2 | {expected:.3g} | 1 of 4 | 1 of 4 |" in table
    assert "| 1 | 0.3 ± 0.14 | 0.1 ± 0 (×0.33) |" in table
    assert "t2 diverged in 1 of 2 runs (at 3.50 s)" in table


def test_suite_cells_say_how_many_runs_diverged():
    """smc (the reference) diverges in every seed of a, t2 (a later controller) in every seed
    of b and in one of two of c: "diverged" cells, no ratio to a reference that has none, and
    "k of n diverged" beside a mean over the finished runs."""
    records = [
        record("a", "smc", 0, None, "diverged"), record("a", "smc", 1, None, "diverged"),
        record("a", "t2", 0, [0.1, 0.2]), record("a", "t2", 1, [0.3, 0.2]),
        record("b", "smc", 0, [1.0, 2.0]), record("b", "smc", 1, [1.0, 2.0]),
        record("b", "t2", 0, None, "diverged"), record("b", "t2", 1, None, "diverged"),
        record("c", "smc", 0, [1.0, 1.0]), record("c", "smc", 1, [1.0, 1.0]),
        record("c", "t2", 0, [0.5, 0.25]), record("c", "t2", 1, None, "diverged"),
        record("d", "smc", 0, None, "diverged"), record("d", "t2", 0, None, "diverged"),
    ]
    ratios = ratios_to_reference(records, ["smc", "t2"])
    assert np.isnan(ratios["t2"]["a"]).all() and ratios["t2"]["a"].shape == (2,)
    assert np.isnan(ratios["t2"]["b"]).all() and ratios["t2"]["b"].shape == (2,)
    table = format_suite(records, ["smc", "t2"])
    assert "(7 of 14 runs diverged" in table
    assert "| 1 | diverged (2 of 2) | 0.2 ± 0.14 |" in table  # a: no ratio to smc
    assert "| 2 | diverged (2 of 2) | 0.2 ± 0 |" in table
    assert "| 1 | 1 ± 0 | diverged (2 of 2) |" in table  # b
    assert "| 1 | 1 ± 0 | 0.5 ± 0 (1 of 2 diverged) (×0.50) |" in table  # c
    assert "| all | diverged | diverged |" in table  # d: every run of every controller
    assert "| t2 | 0.354 | 4 of 6 | 4 of 7 |" in table  # gm of c's 0.5, 0.25; NaN is worse


def test_suite_writes_every_run_before_the_table(tmp_path, monkeypatch, capsys):
    """A table that cannot be formatted: exit 1, one line, results.json already written."""
    from sot2_drake.experiments import suite

    def grid(specs, *args, **kwargs):
        return [record(Path(s.scenario_path).stem, s.label, s.seed, None, "diverged")
                for s in specs]

    def broken(records, controllers):
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(suite, "run_grid", grid)
    monkeypatch.setattr(suite, "format_suite", broken)
    out = tmp_path / "suite"
    code = main(["suite", "--seeds", "2", "--workers", "1", "--out", str(out), "--controllers",
                 "smc,t2", "--scenarios", str(DIAGRAMS / "suite" / "mass_*.yaml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert "report failed: suite.md could not be formatted (ValueError" in err[0], err
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert len(runs) == 2 * 2 * 2 and all(run["status"] == "diverged" for run in runs)
    assert not (out / "suite.md").exists()


def test_suite_quick_end_to_end(tmp_path, capsys, dask_scheduler):
    """On a running 2-worker Dask cluster by its address (``--scheduler``). That a cluster's
    numbers are those of the same runs in this process is checked once, for the engine every
    command shares, in tests/test_paper.py (paper's grid on two workers against serial
    runs)."""
    out = tmp_path / "suite"
    code = main(["suite", "--quick", "--scheduler", dask_scheduler,
                 "--out", str(out), "--controllers", "smc,smc_i,t2",
                 "--scenarios", str(DIAGRAMS / "suite" / "mass_*.yaml")])
    printed = capsys.readouterr().out
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    assert len(results["runs"]) == 2 * 3 and results["seeds"] == 1
    assert results["scheduler"] == dask_scheduler
    assert {(r["scenario"], r["controller"]) for r in results["runs"]} == {
        (name, c) for name in ("mass_over_30", "mass_under_30") for c in ("smc", "smc_i", "t2")}
    assert all(r["status"] == "ok" and r["duration"] == QUICK_DURATION for r in results["runs"])
    assert (out / "suite.md").read_text() in printed
    for name in ("mass_over_30", "mass_under_30"):
        assert_png_drawn(out / f"{name}_errors.png")
        assert_png_drawn(out / f"{name}_compensation.png")
    runs = {(r["scenario"], r["controller"]): r for r in results["runs"]}
    smc = runs[("mass_under_30", "smc")]["rmse_after_transient"]
    t2 = runs[("mass_under_30", "t2")]["rmse_after_transient"]
    assert f"(×{t2[0] / smc[0]:.2f})" in printed


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controllers", "smc,nope"], "unknown controller(s) nope"),
        (["--scenarios", "/nonexistent/*.yaml"], "no scenario file matches"),
        (["--controllers", ","], "--controllers: empty list"),
        (["--controllers", "smc", "--scheduler", "tcp://127.0.0.1:9", "--timeout", "1"],
         "cannot reach scheduler at tcp://127.0.0.1:9"),
    ],
)
def test_bad_suite_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    code = main(["suite", "--quick", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists()  # no partial output


def test_the_defaults_sweep_summarises_its_variants():
    """examples/sweep_fuzzy_defaults.py: its summary row recomputed by hand."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "sweep_fuzzy_defaults", ROOT / "examples" / "sweep_fuzzy_defaults.py")
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    records = [
        record("mass_under_30", "smc", 0, [1.0, 2.0]),
        record("mass_under_30", "one_1rule", 0, [0.1, 0.1]),
        record("mass_under_30", "fast", 0, [0.05, 0.4]),
        record("control_paper_5_2", "smc", 0, [1.0, 1.0]),
        record("control_paper_5_2", "one_1rule", 0, [0.5, 0.5]),
        record("control_paper_5_2", "fast", 0, [0.2, 0.1]),
    ]
    records[2].summary["max_rules_seen"] = 7
    lines = sweep.summary(records, ["fast"], "one_1rule")
    gm = math.exp(np.mean(np.log([0.2, 0.1, 0.05, 0.2])))
    assert lines[-1] == f"| fast | {gm:.4f} | 0.200 | 0.2000 | 4.00 | 0.2000 | 7 |"
    assert set(sweep.ROUNDS) == {1, 2}
