"""The generated family of arms and control periods (``sot2-drake suite --family``):
reproducible draws within the documented ranges, every member a scenario the SMC runs, the
block's keys checked, and the suite's per-kind summary end to end."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sot2_drake.cli import main
from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.controller_config import smc_gains_for_period
from sot2_drake.scenario.family import (
    FamilyConfig,
    family_from_text,
    family_kinds,
    family_members,
    load_family,
    member_yaml,
)
from sot2_drake.scenario.plant_config import MinimumJerkConfig, ReferenceConfig
from sot2_drake.scenario.schema import load_scenario, scenario_from_text, with_overrides
from sot2_drake.scenario.wiring import build_diagram, simulate

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"
SMALL = FamilyConfig(arms=12, seed=1)


@pytest.fixture(scope="module")
def members():
    return family_members(SMALL)


def texts(members) -> list[str]:
    return [member_yaml(m) for m in members]


def test_the_same_seed_gives_the_same_members_and_another_seed_others(members):
    assert texts(family_members(FamilyConfig(arms=12, seed=1))) == texts(members)
    other = family_members(FamilyConfig(arms=12, seed=2))
    assert all(a != b for a, b in zip(texts(other), texts(members), strict=True))
    # arm i is drawn from (seed, i): a smaller family is the start of a larger one
    assert texts(family_members(FamilyConfig(arms=3, seed=1))) == texts(members)[:12]


def test_the_shipped_file_is_the_issue_s_family():
    family = load_family(DIAGRAMS / "family" / "family.yaml")
    assert (family.config.arms, family.config.seed) == (24, 1)
    assert family.config.periods == [0.001, 0.002, 0.005] and family.base == ""


def test_members_are_in_the_documented_ranges(members):
    kinds = family_kinds(SMALL)
    assert len(members) == 12 * 4 and list(kinds) == [m.name for m in members]
    pairs = Counter((k.period, k.reference) for k in kinds.values() if k.condition == "exact")
    assert pairs == {(p, r): 2 for p in SMALL.periods for r in SMALL.references}
    for scenario in members:
        kind, arm = kinds[scenario.name], scenario.arm
        n = arm.num_links
        assert 2 <= n <= 7 and kind.joints == n
        assert all(0.2 <= m <= 20.0 for m in arm.mass)
        assert all(0.1 <= length <= 0.8 for length in arm.length)
        assert arm.centroid == pytest.approx([0.5 * length for length in arm.length], abs=1e-4)
        assert arm.axes[0] == "z" and set(arm.axes) <= {"z", "y", "-y"}
        assert n == 1 or any(axis != "z" for axis in arm.axes)
        effort, friction = np.array(arm.effort_limit), np.array(arm.coulomb_friction)
        assert np.all(effort > 0) and np.all((friction >= 0) & (friction <= 0.05 * effort + 1e-4))
        assert (max(arm.rotor_inertia) > 0) == kind.rotors
        assert scenario.control_period == kind.period in SMALL.periods
        assert scenario.smc.surface_gain == smc_gains_for_period(kind.period).surface_gain
        assert scenario.smc.feedback_bandwidth * kind.period <= 0.05 + 1e-12
        assert scenario.smc.surface_gain[0] * kind.period <= 0.02
        assert scenario.duration == SMALL.duration
        assert scenario.metrics.transient == SMALL.transient
        assert scenario.initial_state.on_reference
        reference = scenario.reference
        assert isinstance(reference, ReferenceConfig if kind.reference == "sinusoid"
                          else MinimumJerkConfig)
        if isinstance(reference, ReferenceConfig):
            reach = np.abs(reference.offset) + np.array(reference.amplitude)
            assert all(0.3 <= a <= 0.8 for a in reference.amplitude)
            assert all(0.5 <= w <= 2.0 for w in reference.angular_frequency)
        else:
            reach = np.abs(np.array(reference.waypoints)).max(axis=0)
            assert all(1.5 <= t <= 3.0 for t in reference.durations)
            assert all(0.3 <= t <= 0.5 for t in reference.dwell)
            assert sum(reference.durations) + sum(reference.dwell) >= scenario.duration
        assert np.all(reach <= 1.3 + 1e-9)  # |offset| <= 0.5, amplitude <= 0.8
        payload = scenario.plant_uncertainty.payload
        scale = scenario.controller_model.mass_scale
        if kind.condition == "payload":
            assert 0.1 - 1e-3 <= payload.mass / sum(arm.mass) <= 0.5 + 1e-3
            assert payload.t_on == pytest.approx(0.4 * scenario.duration) and scale == 1.0
        else:
            assert payload.mass == 0.0
            assert scale == {"exact": 1.0, "mass_under_30": 0.7, "mass_over_30": 1.3}[
                kind.condition]
        assert scenario.name.startswith(f"f1_arm{kind.arm:02d}_{n}dof_")
        assert scenario.name.endswith(kind.condition) and "κ " in scenario.description


def test_a_member_file_is_the_member(members, tmp_path):
    for scenario in members[:8]:
        path = tmp_path / f"{scenario.name}.yaml"
        path.write_text(member_yaml(scenario, "a note"))
        assert member_yaml(load_scenario(path)) == member_yaml(scenario)


def test_every_member_builds_and_the_smc_runs_on_each_period(members):
    for scenario in members:
        build_diagram(scenario)
    kinds = family_kinds(SMALL)
    for period in SMALL.periods:
        chosen = [m for m in members if kinds[m.name].period == period
                  and kinds[m.name].condition in ("mass_over_30", "payload")][:2]
        for scenario in chosen:
            result = simulate(with_overrides(scenario, duration=0.5, transient=0.25))
            assert not result.diverged, (scenario.name, result.message)
            assert np.all(result.metrics.rmse < 0.5)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("family: {arms: 2, armz: 3}", "family.armz: unknown key; expected one of"),
        ("family: {arms: 0}", "family: arms must be an integer >= 1"),
        ("family: {conditions: [exact, heavy]}", "conditions must list some of exact"),
        ("family: {link_mass: [2.0, 1.0]}", "link_mass must be [low, high]"),
        ("family: {arms: 2}\narm: !PaperArmConfig {}", "arm: set by the family generator"),
        ("family: {arms: 2}\nsmc: {surface_gan: [1.0]}", "smc.surface_gan: unknown key"),
        ("family: {arms: 2}\nmetrics: {transient: 1.0}", "set by family.transient"),
        ("arms: 2", "needs a top-level family: block"),
    ],
)
def test_a_bad_family_block_names_the_key(text, message):
    with pytest.raises(ScenarioError, match="<family>") as error:
        family_from_text(text)
    assert message in str(error.value)


def test_keys_beside_the_block_apply_to_every_member():
    family = family_from_text("family: {arms: 2, seed: 4}\nsmc: {feedback_bandwidth: 5.0}\n"
                              "controller: t2")
    assert all(m.smc.feedback_bandwidth == 5.0 and m.controller == "t2"
               for m in family.members())


def test_a_family_file_is_not_a_scenario():
    with pytest.raises(ScenarioError, match="a family file .* suite --family"):
        scenario_from_text("family: {arms: 2}")


def test_suite_runs_a_tiny_family_end_to_end(tmp_path, capsys):
    path = tmp_path / "tiny.yaml"
    path.write_text("family: {arms: 2, seed: 3, duration: 1.0, transient: 0.5, joints: [2, 3],"
                    " conditions: [exact, payload]}\n")
    out = tmp_path / "out"
    code = main(["suite", "--family", str(path), "--seeds", "1", "--workers", "1",
                 "--controllers", "smc,t2", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    names = list(results["family"]["members"])
    assert len(names) == 4 and len(results["runs"]) == 4 * 2
    assert sorted(p.stem for p in (out / "members").glob("*.yaml")) == sorted(names)
    table = (out / "suite.md").read_text()
    assert table in printed
    assert "ratio to smc per member kind" in table
    for row in ("| exact (2) |", "| payload (2) |"):
        assert row in table
    assert not list(out.glob("*.png"))  # members draw no figures
    # one member, run on its own from its file
    capsys.readouterr()
    assert main(["run", str(out / "members" / f"{names[0]}.yaml"), "--duration", "0.6"]) == 0


def test_the_family_command_writes_the_members(tmp_path, capsys):
    path = tmp_path / "f.yaml"
    path.write_text("family: {arms: 1, seed: 5}\n")
    assert main(["family", str(path), "--write", str(tmp_path / "m")]) == 0
    assert len(list((tmp_path / "m").glob("f5_arm00_*.yaml"))) == 4
    assert main(["run", str(path)]) == 2
    assert "a family file" in capsys.readouterr().err


def test_the_kind_summary_reduces_the_ratios_and_names_what_smc_could_not_run():
    from sot2_drake.experiments.runner import RunRecord
    from sot2_drake.experiments.suite import format_suite

    def run(scenario, controller, rmse, status="ok"):
        summary = {"scenario": scenario, "controller": controller, "seed": 0,
                   "status": status, "transient": 2.0, "duration": 10.0, "rmse": rmse,
                   "rmse_after_transient": rmse}
        if status == "diverged":
            summary.update(diverged_at=1.25, message="|e| = 7 rad exceeds the bound")
        return RunRecord(scenario, controller, 0, summary)

    kind = {"arm": 0, "joints": 2, "period": 0.001, "reference": "sinusoid", "rotors": True}
    family = {"file": "f.yaml", "config": {"arms": 2, "seed": 1, "conditions": ["exact"],
                                           "periods": [0.001], "references": ["sinusoid"]},
              "members": {"a": {**kind, "condition": "exact"},
                          "b": {**kind, "arm": 1, "condition": "exact"}}}
    records = [run("a", "smc", [0.1, 0.2]), run("a", "t2", [0.01, 0.1]),
               run("b", "smc", None, "diverged"), run("b", "t2", [0.3, 0.3])]
    table = format_suite(records, ["smc", "t2"], family)
    assert "| kind (members) | smc (rad) | t2 |" in table
    assert "| exact (1) | 0.15 / 0.2 | 0.3 / 0.5 |" in table  # ratios 0.1, 0.5 of member a
    assert "- left out: b (smc diverged in 1 of 1 runs, at 1.25 s: |e| = 7 rad" in table
    assert "1 member(s) left out" in table
