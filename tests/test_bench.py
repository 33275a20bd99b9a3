"""`sot2-drake bench`: the shape of its output (speed is benchmarked, never asserted here)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from images import assert_png_drawn

from sot2_drake.cli import main
from sot2_drake.core.fuzzy.network import numba_available
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.experiments.bench import common, evolving, inference, report, scaling, updates
from sot2_drake.scenario.schema import load_scenario
from sot2_drake.systems.controllers import CONTROLLERS

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
HAVE_PYIT2FLS = importlib.util.find_spec("pyit2fls") is not None
HAVE_ROBOTS = importlib.util.find_spec("cmeel") is not None  # example-robot-data (extra robots)


def positive(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value > 0


SMOKE = common.BenchSettings(update_samples=40, block=10, duration=0.5, rounds=2,
                             pyit2fls_samples=4, agreement_inputs=8, scaling_samples=40)
"""Less of everything than `--quick` (300 samples, 2 s runs, 3 rounds): the tests check the
output's shape, every part and case present, not the numbers, which need no more samples
or rounds than these (two rounds: per-round lists and medians over rounds still checked; the
pyit2fls agreement on as many inputs as `--quick`)."""


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One `bench --quick` run with the SMOKE settings, shared by the tests of this module."""
    out = tmp_path_factory.mktemp("bench")
    with pytest.MonkeyPatch.context() as patch:
        made = common.BenchSettings.make
        patch.setattr(common.BenchSettings, "make",
                      classmethod(lambda cls, quick: SMOKE if quick else made(quick)))
        code = main([
            "bench", "--quick", "--json", str(out / "bench.json"), "--out",
            str(out / "report"), "--diagrams", str(DIAGRAMS),
        ])
    results = json.loads((out / "bench.json").read_text()) if code == 0 else None
    return code, out, results


def test_quick_bench_json_has_every_part(quick):
    code, _, results = quick
    assert code == 0
    for key in ("meta", "updates", "update_ratios", "breakdown", "closed_loop", "pyit2fls",
                "scaling", "floor", "targets"):
        assert key in results
    assert results["meta"]["quick"] is True
    assert results["meta"]["settings"] == dataclasses.asdict(SMOKE)


def test_quick_bench_update_costs(quick):
    _, _, results = quick
    records = results["updates"]
    seen = {(r["controller"], r["arm"], r["active_rules"], r["path"]) for r in records}
    for arm in common.ARMS:
        for path in ("simulator", "core"):
            assert ("smc", arm, None, path) in seen
            assert ("smc_diagram", arm, None, path) in seen  # the Drake-systems SMC
            assert ("smc_reference", arm, None, path) in seen  # the Python SMC, side by side
            for controller in ("t2", "t1"):
                for k in common.ACTIVE_RULES:
                    assert (controller, arm, k, path) in seen
    if HAVE_ROBOTS:  # the real Panda beside the chain: its SMC and T2
        assert results["meta"]["robot_arms"] == list(common.ROBOT_ARMS)
        for path in ("simulator", "core"):
            assert ("smc", "panda_7dof", None, path) in seen
            assert all(("t2_default", "panda_7dof", k, path) in seen for k in (10, 50))
        assert {r["dof"] for r in records if r["arm"] == "panda_7dof"} == {7}
    # the default T2's compiled period alone beside its whole update (numba is in `test`)
    for arm, rules in evolving.EVOLVING_RULES.items():
        assert all(("t2_default", arm, k, path) in seen for k in rules
                   for path in ("simulator", "core", "period"))
    for r in records:
        assert positive(r["median_us"]) and positive(r["p99_us"]) and r["samples"] > 0
        assert r["p99_us"] >= r["median_us"]
        if not r["controller"].startswith("smc"):
            assert r["max_rules"] >= r["active_rules"]
    for row in results["update_ratios"]:
        assert all(positive(v) for k, v in row.items() if k not in ("arm", "active_rules"))
    # the paper preset's compiled period alone, beside its whole update and its core cycle
    for arm in common.ARMS:
        for controller in ("t2", "t1"):
            assert all((controller, arm, k, "period") in seen for k in common.ACTIVE_RULES)
        assert not any(("t2_numpy", arm, k, "period") in seen for k in common.ACTIVE_RULES)
    t2 = results["breakdown"]["t2"]
    assert positive(t2["whole_median_us"]) and positive(t2["period_median_us"])
    assert positive(t2["forward_pass_alone_us"])
    assert [p["part"] for p in t2["parts"]] == [*updates.T2_PARTS, updates.T2_REST]
    rest = t2["parts"][-1]["median_us"]
    assert rest == pytest.approx(max(t2["whole_median_us"] - t2["period_median_us"], 0.0))
    smc = results["breakdown"]["smc"]
    assert positive(smc["whole_median_us"]) and positive(smc["direct_call_median_us"])
    for part in (t2, smc):
        assert all(p["median_us"] >= 0 and math.isfinite(p["share"]) for p in part["parts"])
    assert positive(results["breakdown"]["smc"]["compiled_whole_median_us"])
    assert positive(results["breakdown"]["smc"]["drake_systems_whole_median_us"])


def test_quick_bench_floor(quick):
    """Part 5: every configuration timed in every round, the implied costs finite, and the
    report's section draws each row."""
    _, out, results = quick
    floor = results["floor"]
    names = list(floor["configurations"])
    assert names[:5] == ["plant alone", "plant + 10 unconnected Gains",
                         "plant + 40 unconnected Gains", "plant + 20 chained Gains, flat",
                         "plant + 20 chained Gains in 10 sub-diagrams"]
    for controller in ("idc", "smc", "t2"):
        assert {f"5.2 {controller}", f"5.2 {controller}, no disturbances",
                f"5.2 {controller}, no divergence monitor"} <= set(names)
    for row in floor["configurations"].values():
        assert len(row["wall_s"]) == floor["rounds"] and positive(row["us_per_period"])
    assert all(math.isfinite(v) for v in floor["implied"].values())
    report = (out / "report" / "bench.md").read_text()
    assert all(f"| {name} |" in report for name in names)


def test_quick_bench_closed_loop(quick):
    _, _, results = quick
    loop = results["closed_loop"]
    expected = [c for c in common.CLOSED_LOOP_CONTROLLERS if c in CONTROLLERS]
    extra = [c + suffix for suffix in (" (Drake-systems SMC)", " (every logger)")
             for c in ("smc", "t2") if c in expected]
    assert list(loop["controllers"]) == expected + extra
    for row in loop["controllers"].values():
        assert len(row["wall_s"]) == loop["rounds"]
        assert positive(row["median_wall_s"]) and positive(row["realtime_factor"])
        if "idc" in expected:
            assert len(row["over_idc"]["per_round"]) == loop["rounds"]
    if "idc" in expected:
        assert positive(loop["t2_over_idc"]["median"])
        assert loop["controllers"]["idc"]["over_idc"]["median"] == 1.0
    longest = loop["longest_update"]
    for name in ("compensator", "smc", "smc_plus_compensator", "whole_period"):
        stats = longest[name]
        assert stats["updates"] >= loop["duration_s"] / 0.001 - 1
        assert positive(stats["max_us"]) and stats["max_us"] >= stats["median_us"] > 0
    # the run stepped one period at a time, each controller's update evaluated before each
    periods = round(loop["duration_s"] / 0.001)
    for name in ("compensator", "smc", "smc_plus_compensator", "whole_period"):
        assert longest[name]["updates"] == periods
    # a period's two updates together take longer than either; a whole period holds both
    # (and the plant's integration)
    assert longest["smc_plus_compensator"]["median_us"] > longest["compensator"]["median_us"]
    assert longest["whole_period"]["median_us"] > longest["smc_plus_compensator"]["median_us"]
    assert longest["gc"]["total_ms"] >= 0
    for rows in longest["longest_updates"].values():
        assert rows and all(positive(r["wall_us"]) and r["gc_us"] >= 0 for r in rows)


def test_quick_bench_scaling_and_targets(quick):
    _, _, results = quick
    scaling = results["scaling"]
    assert [r["dof"] for r in scaling["dof"]["rows"]] == list(common.SCALING_DOF)
    assert [r["rules"] for r in scaling["rules"]["rows"]] == list(common.SCALING_RULES)
    for sweep in ("dof", "rules"):
        for row in scaling[sweep]["rows"]:
            assert positive(row["core_median_us"]) and positive(row["simulator_median_us"])
        for fit in ("fit_core", "fit_simulator"):
            assert math.isfinite(scaling[sweep][fit]["exponent"])
    targets = results["targets"]
    assert len(targets) >= 8
    for target in targets:
        if target["met"] is None:
            continue
        value, threshold = target["measured"], target["threshold"]
        assert math.isfinite(value) and value >= 0.0  # a count (the gen-2 collections) may be 0
        assert target["met"] == (value >= threshold if target["higher_is_better"]
                                 else value <= threshold)


def test_quick_bench_writes_the_table_and_the_plot(quick):
    _, out, results = quick
    table = (out / "report" / "bench.md").read_text()
    # Section 1 says what results.json says: one row per (controller, arm, K) timed on both
    # paths, each median and p99 the JSON's to the printed one decimal (half a unit, plus
    # round-off).
    section = table.split("## 1.")[1].split("\n## ")[0].splitlines()
    first = next(i for i, line in enumerate(section) if line.startswith("| controller |"))
    rows = []
    for line in section[first + 2:]:  # the first table: after its header and |---| line
        if not line.startswith("| "):
            break
        rows.append([cell.strip() for cell in line.strip("| ").split(" | ")])
    updates = results["updates"]
    timed = {(r["controller"], r["arm"], r["active_rules"]) for r in updates
             if r["path"] == "simulator" and r["controller"] in (
                 "smc", "smc_diagram", "smc_reference", "t2", "t1", "t2_numpy")} & {
        (r["controller"], r["arm"], r["active_rules"]) for r in updates if r["path"] == "core"}
    assert len(rows) == len(timed) > 0
    for controller, arm, k, _, sim_median, sim_p99, core_median, core_p99, _ in rows:
        active = None if k == "–" else int(k)
        assert (controller, arm, active) in timed
        found = {r["path"]: r for r in updates if (r["controller"], r["arm"],
                                                   r["active_rules"]) == (controller, arm, active)}
        for text, value in ((sim_median, found["simulator"]["median_us"]),
                            (sim_p99, found["simulator"]["p99_us"]),
                            (core_median, found["core"]["median_us"]),
                            (core_p99, found["core"]["p99_us"])):
            assert float(text) == pytest.approx(value, abs=0.05 + 1e-9), (controller, arm, k)
    for heading in ("## 1.", "## 2.", "## 3.", "## 4.", "## Targets"):
        assert heading in table
    # the Targets rows say what results.json says: measured (1 decimal), threshold, met
    rows = [line.split(" | ") for line in table.split("## Targets")[1].splitlines()
            if line.startswith("| ") and not line.startswith("| target |")]
    assert len(rows) == len(results["targets"])
    for row, target in zip(rows, results["targets"], strict=True):
        assert row[0].removeprefix("| ").startswith(target["target"])
        measured = row[1].split()[0]
        if target["measured"] is None:
            assert measured == "–"
        elif math.isfinite(target["measured"]):
            # one decimal: within half a unit of it (plus round-off: 25.25 prints 25.2)
            assert float(measured) == pytest.approx(target["measured"], abs=0.05 + 1e-9)
        assert float(row[2].split()[1]) == pytest.approx(target["threshold"], rel=1e-5)
        assert row[3].rstrip(" |") == {True: "met", False: "**missed**", None: "n/a"}[
            target["met"]]
    assert_png_drawn(out / "report" / "bench_scaling.png")


@pytest.mark.skipif(not HAVE_PYIT2FLS, reason="pyit2fls not installed (the bench extra)")
def test_pyit2fls_agrees_where_the_type_reduction_is_the_same(quick):
    _, _, results = quick
    it2 = results["pyit2fls"]
    assert it2["available"] is True
    agreement = it2["agreement_max_abs_diff"]
    assert agreement["karnik_mendel_vs_eiasc"] <= 1e-12  # the same interval (observed 1.8e-15)
    assert agreement["nie_tan_vs_nt"] < 1e-9
    # the q-factor is another type reduction: it must not agree by accident
    assert agreement["q_factor_vs_eiasc_not_same_reduction"] > 1e-6
    assert it2["agreement_inputs"] > 0
    if numba_available():  # every reducer, the exact KM included, timed on the kernel
        assert it2["compiled"] == dict.fromkeys(("q_factor", "nie_tan", "karnik_mendel"), True)
    for row in it2["cases"]:
        for key in ("pyit2fls_median_us", "q_factor_speedup", "karnik_mendel_speedup"):
            assert positive(row[key])


def test_without_pyit2fls_the_comparison_is_skipped_with_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyit2fls", None)  # import raises ImportError
    scenario = load_scenario(DIAGRAMS / common.SCENARIO_FILE)
    result = inference.bench_pyit2fls(scenario, common.BenchSettings.make(quick=True))
    assert result["available"] is False
    assert "\n" not in result["message"] and "pip install" in result["message"]


def test_benchmark_banks_keep_their_structure():
    """The paper preset's case: the one cycle's parameters, a bank of exactly K rules set into
    the compensator, thresholds around its index, so no path changes the structure."""
    scenario = load_scenario(DIAGRAMS / common.SCENARIO_FILE)
    assert scenario.fuzzy.preset == "paper"
    for type2 in (True, False):
        case = updates.compensator_case(scenario, 3, type2, 10, 20, seed=0)
        assert isinstance(case.params, EvolvingParameters)
        assert (case.params.growth, case.params.pruning) == ("index", "index")
        assert int(case.bank.num_rules[0]) == 10 and case.params.base.max_rules == 20
        assert case.bank.weights.shape == (1, 20, case.params.weight_width)
        held = case.compensator.rule_bank(case.compensator.GetMyContextFromRoot(case.context))
        np.testing.assert_array_equal(held.pack(), case.bank.pack())
        case.check_structure()
        result = case.core_update()
        base = case.params.base
        assert base.alpha_grow < result.k_d[0] < base.alpha_prune
        assert np.all(np.isfinite(result.y)) and np.any(result.y != 0)
        if numba_available():
            # the compiled period alone gives what the Drake-dispatched update gives
            memory = case.period()
            values = case.simulator_update()
            output = memory[case.compensator.learning_slice("output")]
            np.testing.assert_allclose(output, values.get_vector(1).value(), rtol=0, atol=0)
            np.testing.assert_allclose(output, result.y.reshape(-1), rtol=1e-12, atol=1e-12)


@pytest.mark.skipif(not HAVE_ROBOTS, reason="example-robot-data is not installed")
def test_the_panda_smc_case_resolves_P_from_its_own_bandwidth():
    """P = ω h_ii on the Panda's model (smc.feedback_bandwidth), not the raw feedback_gain."""
    from sot2_drake.systems.baselines import nominal_inertias

    robots, skipped = updates.robot_scenarios(DIAGRAMS)
    assert list(robots) == ["panda_7dof"] and skipped == ""
    scenario = robots["panda_7dof"]
    case = updates.smc_case(scenario, "panda_7dof", 0, model=updates.robot_model(scenario))
    plant, context = updates.robot_model(scenario).plant_and_context()
    np.testing.assert_allclose(case.smc.feedback_gain,
                               scenario.smc.feedback_bandwidth * nominal_inertias(plant, context))
    assert case.n == 7 and case.core_update() is not None
    paper = load_scenario(DIAGRAMS / common.SCENARIO_FILE)
    case = updates.smc_case(paper, "paper_3dof", 0)  # 5.2 gives P itself (bandwidth 0)
    np.testing.assert_array_equal(case.smc.feedback_gain,
                                  np.broadcast_to(paper.smc.feedback_gain, (3,)))


def test_interleaved_times_every_case_and_power_law_fit():
    calls = {"a": 0, "b": 0}

    def bump(name):
        calls[name] += 1

    times = common.interleaved({"a": lambda: bump("a"), "b": lambda: bump("b")}, 7, 3, warmup=2)
    assert {k: v.shape for k, v in times.items()} == {"a": (7,), "b": (7,)}
    assert calls == {"a": 9, "b": 9}
    fit = scaling._power_law([2.0, 4.0, 8.0], [3.0 * 2.0**1.5, 3.0 * 4.0**1.5, 3.0 * 8.0**1.5])
    assert fit["exponent"] == pytest.approx(1.5) and fit["coefficient_us"] == pytest.approx(3.0)
    assert np.isfinite(fit["linear_slope_us"])


def test_targets_on_hand_made_results():
    """evaluate_targets reads the numbers it is given: met, missed and absent (None)."""
    def update(controller, dof, k, path, median):
        arm = "paper_3dof" if dof == 3 else "chain_7dof"
        return {"controller": controller, "arm": arm, "dof": dof, "active_rules": k,
                "path": path, "median_us": median}

    updates = []
    for path in ("simulator", "core"):
        updates += [update("t2", 3, 1, path, 10.0), update("t2", 3, 10, path, 30.0),
                    update("t2", 7, 50, path, 90.0), update("t2_default", 3, 1, path, 20.0),
                    update("t2_default", 3, 10, path, 24.0)]  # no 7 DOF default: absent
    results = {
        "updates": updates,
        "closed_loop": {"controllers": {"t2": {"realtime_factor": 25.0}},
                        "t2_over_idc": {"median": 3.5}, "longest_update": {}},
        "pyit2fls": {"available": False, "message": "pyit2fls is not installed"},
    }
    targets = {t["target"]: t for t in report.evaluate_targets(results)}
    worst = targets["T2 update median, 3 DOF, <= 10 rules (simulator)"]
    assert worst["measured"] == 30.0 and worst["met"] is False  # the worst of 1 and 10 rules
    assert targets["T2 update median, 7 DOF, 50 rules (core)"]["met"] is True
    default = targets["T2 (defaults) update median, 3 DOF, <= 10 rules (simulator)"]
    assert default["measured"] == 24.0 and default["met"] is True
    assert targets["T2 (defaults) update median, 7 DOF, 50 rules (simulator)"]["met"] is None
    assert targets["scenario 5.2 with t2, real-time factor"]["met"] is True  # higher is better
    assert targets["t2 wall time / idc wall time"]["met"] is False
    assert targets["IT2 inference speed-up over pyit2fls"]["met"] is None
    longest = [t for name, t in targets.items() if name.startswith("longest")]
    assert longest and all(t["met"] is None for t in longest)


def test_the_bench_reads_no_private_names_of_other_objects():
    """The bench times public calls only: no ``obj._name`` but on ``self`` (its own systems),
    nothing assigned over another object's attribute of that kind, no import of a removed or
    test-only module."""
    import ast

    package = ROOT / "sot2_drake" / "experiments" / "bench"
    found = []
    for path in sorted(package.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__")
                    and not (isinstance(node.value, ast.Name) and node.value.id == "self")):
                found.append(f"{path.name}:{node.lineno}: .{node.attr}")
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.endswith(("fuzzy_learning", "fuzzy_kernel",
                                                 "paper_cycle_oracle")), (path.name, node.module)
    assert found == []
