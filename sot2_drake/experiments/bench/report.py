"""The bench's targets, ratios, Markdown table and output files."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sot2_drake.experiments.bench.common import ACTIVE_RULES, ARMS, LONGEST_UPDATE_TARGET_US
from sot2_drake.experiments.bench.scaling import plot_scaling


def _find(records: list[dict], **match: Any) -> dict | None:
    for record in records:
        if all(record.get(k) == v for k, v in match.items()):
            return record
    return None


def _target(name: str, value: float | None, threshold: float, unit: str, higher_is_better: bool,
            note: str = "") -> dict[str, Any]:
    if value is None or not math.isfinite(value):
        met = None
    else:
        met = value >= threshold if higher_is_better else value <= threshold
    return {"target": name, "measured": value, "threshold": threshold, "unit": unit,
            "higher_is_better": higher_is_better, "met": met, "note": note}


def evaluate_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    updates = results["updates"]
    targets = []
    for path in ("simulator", "core"):
        worst = max(
            _find(updates, controller="t2", dof=3, active_rules=k, path=path)["median_us"]
            for k in ACTIVE_RULES if k <= 10
        )
        targets.append(_target(f"T2 update median, 3 DOF, <= 10 rules ({path})", worst, 25.0,
                               "µs", False, "worst of 1 and 10 rules"))
    for path in ("simulator", "core"):
        value = _find(updates, controller="t2", dof=7, active_rules=50, path=path)["median_us"]
        targets.append(_target(f"T2 update median, 7 DOF, 50 rules ({path})", value, 100.0,
                               "µs", False))
    for path in ("simulator", "core"):
        rows = [_find(updates, controller="t2_default", dof=3, active_rules=k, path=path)
                for k in (1, 10)]
        worst = max((r["median_us"] for r in rows if r), default=None)
        targets.append(_target(f"T2 (defaults) update median, 3 DOF, <= 10 rules ({path})",
                               worst, 25.0, "µs", False, "worst of 1 and 10 rules"))
        row = _find(updates, controller="t2_default", dof=7, active_rules=50, path=path)
        targets.append(_target(f"T2 (defaults) update median, 7 DOF, 50 rules ({path})",
                               row["median_us"] if row else None, 100.0, "µs", False))
    smc = _find(updates, controller="smc", dof=3, path="simulator")
    targets.append(_target("SMC update median, 3 DOF (simulator)",
                           smc["median_us"] if smc else None, 15.0, "µs", False))
    t2_10 = _find(updates, controller="t2", dof=3, active_rules=10, path="simulator")
    targets.append(_target("T2 update median, 3 DOF, 10 rules (simulator)",
                           t2_10["median_us"] if t2_10 else None, 12.0, "µs", False))
    loop = results["closed_loop"]
    for controller, factor in (("t2", 20.0), ("smc", 30.0)):
        row = loop["controllers"].get(controller)
        targets.append(_target(f"scenario 5.2 with {controller}, real-time factor",
                               row["realtime_factor"] if row else None, factor, "x", True))
    ratio = loop.get("t2_over_idc", {}).get("median")
    targets.append(_target("t2 wall time / idc wall time", ratio, 2.5, "x", False,
                           "median of per-round ratios; idc: no Python system"))
    it2 = results["pyit2fls"]
    if it2.get("available"):
        km = min(r["karnik_mendel_speedup"] for r in it2["cases"])
        qf = min(r["q_factor_speedup"] for r in it2["cases"])
        targets.append(_target("IT2 inference speed-up over pyit2fls (same output: KM vs EIASC)",
                               km, 20.0, "x", True, "worst over the rule bases"))
        targets.append(_target("IT2 inference speed-up over pyit2fls (our q_factor vs EIASC)",
                               qf, 20.0, "x", True, "worst over the rule bases"))
    else:
        targets.append(_target("IT2 inference speed-up over pyit2fls", None, 20.0, "x", True,
                               it2["message"]))
    longest = loop.get("longest_update", {})
    both = longest.get("smc_plus_compensator", {})
    note = "the two updates of each 1 ms period, summed"
    targets.append(_target("SMC + compensator update p99.9 in the t2 run, wall",
                           both.get("p999_us"), 150.0, "µs", False, note))
    targets.append(_target("SMC + compensator update max in the t2 run, wall",
                           both.get("max_us"), 400.0, "µs", False, note))
    targets.append(_target("SMC + compensator update max in the t2 run, thread CPU time",
                           both.get("max_cpu_us"), 400.0, "µs", False,
                           "without the time the thread was preempted"))
    compensator = longest.get("compensator", {})
    targets.append(_target("longest compensator update in the t2 run, thread CPU time",
                           compensator.get("max_cpu_us"), LONGEST_UPDATE_TARGET_US, "µs", False,
                           "≪ 2 ms read as <= 0.2 ms; without the time the thread was preempted"))
    gen2 = longest.get("gc", {}).get("collections", {}).get("2")
    targets.append(_target("generation-2 collections during the t2 run",
                           None if gen2 is None else float(gen2), 0.0, "", False))
    return targets


def update_ratios(updates: list[dict]) -> list[dict[str, Any]]:
    """T2 over T1 and simulator path over core step, per arm and rule count."""
    rows = []
    for arm in ARMS:
        for k in ACTIVE_RULES:
            row: dict[str, Any] = {"arm": arm, "active_rules": k}
            for path in ("simulator", "core"):
                t2 = _find(updates, controller="t2", arm=arm, active_rules=k, path=path)
                t1 = _find(updates, controller="t1", arm=arm, active_rules=k, path=path)
                row[f"t2_over_t1_{path}"] = t2["median_us"] / t1["median_us"]
            for controller in ("t2", "t1"):
                sim = _find(updates, controller=controller, arm=arm, active_rules=k,
                            path="simulator")
                core = _find(updates, controller=controller, arm=arm, active_rules=k,
                             path="core")
                row[f"{controller}_simulator_over_core"] = sim["median_us"] / core["median_us"]
            rows.append(row)
    return rows


def _f(value: Any, digits: int = 1) -> str:
    if value is None:
        return "–"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}"


def format_table(results: dict[str, Any]) -> str:
    """The whole benchmark as Markdown (printed by ``sot2-drake bench``, written as bench.md)."""
    meta = results["meta"]
    lines = [
        "# sot2-drake bench" + (" (--quick: indicative only)" if meta["quick"] else ""),
        "",
        f"{meta['date']}, Python {meta['python']}, NumPy {meta['numpy']}, drake "
        f"{meta['drake']}, {meta['cpus']} CPUs, load average {meta['load_average_start']} → "
        f"{meta['load_average_end']}, {meta['elapsed_s']:.0f} s.",
        "",
        "## 1. One controller update (µs)",
        "",
        "simulator: Drake-dispatched periodic update (EvalUniquePeriodicDiscreteUpdate in a "
        "diagram with constant inputs); core: the cycle on arrays, `evolving_step_packed` "
        "(t1/t2: the paper preset, i.e. the self-evolving cycle with the paper's options) / the "
        "SMC's law on arrays (smc: the "
        "compiled `sliding_mode_period`; smc_diagram, smc_reference: `sliding_mode_law`). smc: the "
        "compiled SMC (one LeafSystem, one compiled call per update: what the scenarios wire); "
        "smc_diagram: the Diagram of Drake systems it replaced (and the fallback for arms the "
        "compiled dynamics cannot model); smc_reference: the Python LeafSystem before that, "
        "side by side. "
        "R = capacity, K = active rules; thresholds around k_d, no structural change (checked). "
        "t1/t2: the compiled kernel; t2_numpy: the same T2 on the NumPy path (before/after); "
        "compiled period: `FuzzyCompensator.period_call`, the compensator's one compiled call "
        "of the period alone (simulator − it: Drake's dispatch and the adapter). "
        "panda_7dof: the real Panda's SMC (diagrams/robots/panda.yaml: its model, its P from "
        "smc.feedback_bandwidth) beside the 7-link chain; its T2 (the defaults, as its "
        "scenario runs it) is in the t2_default table.",
        "",
        "| controller | arm | K | R | simulator median | simulator p99 | core median | core p99 "
        "| compiled period median |",
        "|---|---|--:|--:|--:|--:|--:|--:|--:|",
    ]
    updates = results["updates"]
    arms = list(ARMS) + [a for a in results["meta"].get("robot_arms", []) if a not in ARMS]
    for controller in ("smc", "smc_diagram", "smc_reference", "t2", "t1", "t2_numpy"):
        for arm in arms:
            for k in ((None,) if controller.startswith("smc") else ACTIVE_RULES):
                sim = _find(updates, controller=controller, arm=arm, active_rules=k,
                            path="simulator")
                core = _find(updates, controller=controller, arm=arm, active_rules=k,
                             path="core")
                if sim is None or core is None:  # a real arm has smc and t2 rows only
                    continue
                period = _find(updates, controller=controller, arm=arm, active_rules=k,
                               path="period")
                lines.append(
                    f"| {controller} | {arm} | {_f(k, 0) if k else '–'} | "
                    f"{_f(sim['max_rules'], 0) if k else '–'} | {_f(sim['median_us'])} | "
                    f"{_f(sim['p99_us'])} | {_f(core['median_us'])} | {_f(core['p99_us'])} | "
                    f"{_f(period['median_us']) if period else '–'} |"
                )
    defaults = [r for r in updates if r["controller"] == "t2_default"]
    if defaults:
        lines += ["", "T2 with the general defaults (`fuzzy: {preset: default}`: antecedents over "
                  "q, TSK consequents in [1, q̈_r, q̇_r], s-driven; core: `evolving_step_packed`; "
                  "compiled period: the compensator's one compiled call of the period alone "
                  "(the inputs, the residual's sample and the model's inverse dynamics, the "
                  "cycle); adapter: simulator − compiled period, Drake's dispatch, the port "
                  "reads and the state writes; its floor: a LeafSystem with the same ports and "
                  "state whose update only does those reads and writes):",
                  "", "| arm | K | R | simulator median | simulator p99 | core median | "
                  "core p99 | compiled period median | adapter | adapter floor |",
                  "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
        for sim in (r for r in defaults if r["path"] == "simulator"):
            core = _find(defaults, arm=sim["arm"], active_rules=sim["active_rules"], path="core")
            period = _find(defaults, arm=sim["arm"], active_rules=sim["active_rules"],
                           path="period")
            floor = _find(defaults, arm=sim["arm"], active_rules=sim["active_rules"],
                          path="adapter_floor")
            fused = (f"{_f(period['median_us'])} | "
                     f"{_f(sim['median_us'] - period['median_us'])} | "
                     f"{_f(floor['median_us'])}" if period and floor else "– | – | –")
            lines.append(f"| {sim['arm']} | {sim['active_rules']} | {sim['max_rules']} | "
                         f"{_f(sim['median_us'])} | {_f(sim['p99_us'])} | "
                         f"{_f(core['median_us'])} | {_f(core['p99_us'])} | {fused} |")
    lines += ["", "| arm | K | T2/T1 simulator | T2/T1 core | T2 simulator/core |",
              "|---|--:|--:|--:|--:|"]
    for row in results["update_ratios"]:
        lines.append(f"| {row['arm']} | {row['active_rules']} | "
                     f"{_f(row['t2_over_t1_simulator'], 2)} | {_f(row['t2_over_t1_core'], 2)} | "
                     f"{_f(row['t2_simulator_over_core'], 2)} |")
    bd = results["breakdown"]
    lines += ["", f"### Where one update goes (T2: {bd['t2']['dof']} DOF, "
              f"K = {bd['t2']['active_rules']}, R = {bd['t2']['max_rules']}, the paper preset: "
              f"public calls timed interleaved with the whole update; SMC: {bd['smc']['dof']} "
              f"DOF, the Python reference's statements timed in sequence)", "",
              "| update | part | median µs | share |", "|---|---|--:|--:|"]
    for name in ("t2", "smc"):
        whole = bd[name]["whole_median_us"]
        lines.append(f"| {name} | **whole update (simulator path)** | {_f(whole)} | 100% |")
        if "direct_call_median_us" in bd[name]:
            direct = bd[name]["direct_call_median_us"]
            lines.append(f"| {name} | direct call of the callback | {_f(direct)} | "
                         f"{100 * direct / whole:.0f}% |")
        for part in bd[name]["parts"]:
            lines.append(f"| {name} | {part['part']} | {_f(part['median_us'])} | "
                         f"{100 * part['share']:.0f}% |")
    lines.append(f"\nThe smc rows are the Python reference's statements; interleaved with "
                 f"them, the compiled SMC's whole update "
                 f"{_f(bd['smc'].get('compiled_whole_median_us'))} µs and the Drake-systems "
                 f"SMC's {_f(bd['smc'].get('drake_systems_whole_median_us'))} µs. The T2 rows "
                 f"overlap: the port reads are part of the adapter. For reference, the T2 "
                 f"forward pass alone (`network_output`, warm loop): "
                 f"{_f(bd['t2']['forward_pass_alone_us'])} µs.")

    loop = results["closed_loop"]
    lines += ["", f"## 2. Closed loop: {loop['scenario']}, {loop['duration_s']:g} s simulated, "
              f"{loop['rounds']} interleaved rounds", "",
              "| controller | wall per round (s) | median wall (s) | µs per 1 ms period | "
              "real-time factor | wall / idc | rules |",
              "|---|---|--:|--:|--:|--:|--:|"]
    for controller, row in loop["controllers"].items():
        walls = ", ".join(f"{w:.2f}" for w in row["wall_s"])
        rules = (f"{row['final_rules']} final, {row['max_rules_seen']} max"
                 if "final_rules" in row else "–")
        over = _f(row["over_idc"]["median"], 2) if "over_idc" in row else "–"
        lines.append(f"| {controller} | {walls} | {row['median_wall_s']:.2f} | "
                     f"{row['wall_per_period_us']:.0f} | {row['realtime_factor']:.1f} | {over} | "
                     f"{rules} |")
    lines.append("\nidc: Drake's InverseDynamicsController with the compiled friction, no Python "
                 "system in the diagram (the floor); '(Drake-systems SMC)': the same scenario with "
                 "the SMC as the Diagram of Drake systems it was before it was one compiled "
                 "LeafSystem; every row logs what the paper's and the suite's "
                 "runs log (tracking error, actuation, rule counts) but '(every logger)', "
                 "`sot2-drake run`'s default; wall / idc: median of per-round ratios.")
    if loop["skipped"]:
        lines.append(f"\nnot registered, skipped: {', '.join(loop['skipped'])}")
    for key, label in (("t2_over_idc", "t2 / idc"), ("t2_over_smc", "t2 / smc")):
        if key in loop:
            per = ", ".join(f"{r:.2f}" for r in loop[key]["per_round"])
            lines.append(f"\n{label} wall time: median {loop[key]['median']:.2f} (rounds: {per})")
    if "longest_update" in loop:
        lu = loop["longest_update"]
        lines += ["", "One more t2 run, stepped one control period at a time (public calls "
                  "only): every whole period (`Simulator.AdvanceTo` over it: the plant's "
                  "integration, the loggers, the updates) and, before each, the compensator's "
                  "and the compiled SMC's update evaluated once more at the state the period's "
                  "own update then sees (`EvalUniquePeriodicDiscreteUpdate` on the live "
                  "context), their sum per period "
                  f"({lu['realtime_factor']:.1f}x real time with the extra evaluations; µs, wall "
                  f"clock unless CPU; 'its CPU time' is the thread CPU time of the longest "
                  f"update); paper: {lu['paper_budget_us'] / 1000:g} ms.", "",
                  "| system | updates | median | p99 | p99.9 | max | max at t (s) | "
                  "max after t=0 | its CPU time | max CPU time | share of wall |",
                  "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
        for name in ("compensator", "smc", "smc_plus_compensator", "whole_period"):
            if name not in lu:
                continue
            s = lu[name]
            lines.append(f"| {name} | {s['updates']} | {_f(s['median_us'])} | {_f(s['p99_us'])} "
                         f"| {_f(s['p999_us'])} | {_f(s['max_us'])} | {s['max_at_s']:.3f} | "
                         f"{_f(s['max_after_first_period_us'])} | {_f(s['cpu_of_longest_us'])} | "
                         f"{_f(s['max_cpu_us'])} | {100 * s['share_of_wall']:.0f}% |")
        g, w = lu["gc"], lu.get("gc_whole_run", lu["gc"])
        lines.append(
            f"\nGarbage collections during the loop, first to last period (gen 0/1/2): "
            f"{g['collections']['0']}/{g['collections']['1']}/{g['collections']['2']}, "
            f"{g['total_ms']:.1f} ms in all, longest {g['longest_pause_us']:.0f} µs (the whole "
            f"run, its setup included: "
            f"{w['collections']['0']}/{w['collections']['1']}/{w['collections']['2']}, "
            f"longest {w['longest_pause_us']:.0f} µs). The longest updates (t s: wall/CPU/GC µs):"
        )
        for name, rows in lu["longest_updates"].items():
            items = "; ".join(f"{r['t_s']:.3f}: {r['wall_us']:.0f}/{r['cpu_us']:.0f}/"
                              f"{r['gc_us']:.0f}" for r in rows)
            lines.append(f"- {name}: {items}")

    it2 = results["pyit2fls"]
    lines += ["", "## 3. IT2 inference against pyit2fls", ""]
    if not it2["available"]:
        lines.append(it2["message"])
    else:
        lines += [f"{it2['message']} (C type reduction extension: "
                  f"{'yes' if it2['typereduction_c_extension'] else 'no'}); {it2['note']}.", "",
                  "| arm | inputs | K | R | pyit2fls µs | ours q_factor µs | nie_tan µs | KM µs "
                  "| speed-up q_factor | nie_tan | KM |",
                  "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
        for r in it2["cases"]:
            lines.append(
                f"| {r['arm']} | {r['inputs']} | {r['rules']} | {r['max_rules']} | "
                f"{_f(r['pyit2fls_median_us'])} | {_f(r['q_factor_median_us'])} | "
                f"{_f(r['nie_tan_median_us'])} | {_f(r['karnik_mendel_median_us'])} | "
                f"{_f(r['q_factor_speedup'])} | {_f(r['nie_tan_speedup'])} | "
                f"{_f(r['karnik_mendel_speedup'])} |")
        ag = it2["agreement_max_abs_diff"]
        lines += ["", f"Agreement over {it2['agreement_inputs']} inputs (max |Δy|): "
                  f"karnik_mendel vs pyit2fls EIASC {ag['karnik_mendel_vs_eiasc']:.2e}; "
                  f"nie_tan vs pyit2fls NT {ag['nie_tan_vs_nt']:.2e}; (q_factor vs EIASC, not "
                  f"the same type reduction: {ag['q_factor_vs_eiasc_not_same_reduction']:.2e})."]
        compiled = it2.get("compiled")
        if compiled:
            lines += ["", "Our path per reducer: " + "; ".join(
                f"{r} {'compiled kernel' if on else 'NumPy'}" for r, on in compiled.items())
                + "."]

    sc = results["scaling"]
    lines += ["", "## 4. Scaling of the T2 update (R = K)", "",
              "| sweep | DOF | rules | core median µs | core p99 | simulator median µs | "
              "simulator p99 |", "|---|--:|--:|--:|--:|--:|--:|"]
    for key in ("dof", "rules"):
        for r in sc[key]["rows"]:
            lines.append(f"| {key} | {r['dof']} | {r['rules']} | {_f(r['core_median_us'])} | "
                         f"{_f(r['core_p99_us'])} | {_f(r['simulator_median_us'])} | "
                         f"{_f(r['simulator_p99_us'])} |")
    for key, unit in (("dof", "DOF"), ("rules", "rule")):
        fc, fs = sc[key]["fit_core"], sc[key]["fit_simulator"]
        lines.append(f"\nvs {key}: cost ∝ {key}^{fc['exponent']:.2f} (core), "
                     f"^{fs['exponent']:.2f} (simulator); linear: "
                     f"{fc['linear_slope_us']:.2f} µs/{unit} (core), "
                     f"{fs['linear_slope_us']:.2f} µs/{unit} (simulator)")

    floor = results.get("floor")
    if floor:
        lines += ["", f"## 5. The closed loop's floor: one 1 ms period, piece by piece "
                  f"({floor['duration_s']:g} s simulated, {floor['rounds']} interleaved rounds)",
                  "", "| configuration | µs per period | real-time factor |", "|---|--:|--:|"]
        for name, row in floor["configurations"].items():
            lines.append(f"| {name} | {row['us_per_period']:.1f} | "
                         f"{row['realtime_factor']:.1f} |")
        implied = floor["implied"]
        lines.append(
            f"\nImplied: a leaf system that only exists costs "
            f"{_f(implied['per_unconnected_leaf_us'], 2)} µs per period (40 − 10 unconnected "
            f"Gains, over 30), a nested Diagram {_f(implied['per_sub_diagram_us'], 2)} µs "
            f"(20 chained Gains in 10 sub-diagrams − flat, over 10): Drake's cache invalidation "
            f"walks every system downstream of the time and the state at each of RK3's stages. "
            + "; ".join(
                f"{c}: the two disturbances {_f(implied[f'{c}_disturbances_us'])} µs, the "
                f"divergence monitor {_f(implied[f'{c}_divergence_monitor_us'])} µs"
                for c in ("idc", "smc", "t2") if f"{c}_disturbances_us" in implied) + ".")

    lines += ["", "## Targets", "", "| target | measured | threshold | met |", "|---|--:|--:|---|"]
    for t in results["targets"]:
        op = "≥" if t["higher_is_better"] else "≤"
        met = {True: "met", False: "**missed**", None: "n/a"}[t["met"]]
        note = f" ({t['note']})" if t["note"] else ""
        lines.append(f"| {t['target']}{note} | {_f(t['measured'])} {t['unit']} | "
                     f"{op} {t['threshold']:g} {t['unit']} | {met} |")
    return "\n".join(lines)


def write_outputs(results: dict[str, Any], out: str | Path) -> list[Path]:
    """``bench.md`` (the table) and ``bench_scaling.png`` in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "bench.md"
    table.write_text(format_table(results) + "\n")
    return [table, plot_scaling(results["scaling"], out / "bench_scaling.png")]
