"""The `sot2-drake` command, scenario loading, and bad input."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pytest
from images import assert_png_drawn

from sot2_drake.cli import main
from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.study import load_study
from sot2_drake.scenario.schema import (
    load_scenario,
    scenario_floats,
    scenario_from_text,
    with_overrides,
    with_text,
)
from sot2_drake.scenario.wiring import build_diagram
from sot2_drake.views.graphviz import graph_structure, stable_graphviz

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def write(tmp_path: Path, text: str, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_run_prints_the_table_and_writes_json_logs_and_plot(tmp_path, capsys):
    scenario = write(tmp_path, "name: short\nduration: 1.0\nmetrics: {transient: 0.5}\n")
    code, out, err = run_cli(
        capsys, "run", scenario, "--seed", 3, "--out", tmp_path / "out", "--json",
        tmp_path / "r.json",
    )
    assert code == 0, err
    assert "RMSE (rad)" in out and out.count("\n") >= 5
    summary = json.loads((tmp_path / "r.json").read_text())
    for key in ("scenario", "controller", "seed", "duration", "rmse", "rmse_after_transient",
                "max_abs_error", "wall_time_s", "realtime_factor"):
        assert key in summary
    assert summary["seed"] == 3 and summary["controller"] == "smc" and len(summary["rmse"]) == 3
    logs = np.load(tmp_path / "out" / "short_smc_seed3_logs.npz")
    error = logs["tracking_error/data"]
    rmse = np.sqrt(np.mean(error[:3] ** 2, axis=1))
    np.testing.assert_allclose(rmse, summary["rmse"])
    assert_png_drawn(tmp_path / "out" / "short_smc_seed3_error.png")


def test_duration_override(tmp_path, capsys):
    scenario = write(tmp_path, "duration: 20.0\nmetrics: {transient: 0.2}\n")
    code, _, err = run_cli(capsys, "run", scenario, "--duration", 0.5, "--json",
                           tmp_path / "r.json")
    assert code == 0, err
    assert json.loads((tmp_path / "r.json").read_text())["duration"] == 0.5


def test_checked_in_graph_matches_the_yaml(tmp_path, capsys):
    """The checked-in exports show the diagram the YAML builds: the same systems (type and
    name) and the same connections between named ports. Drake's other ports (which differ
    between Drake versions) are not compared, so the files stay what the pinned version
    writes."""
    for scenario in sorted(DIAGRAMS.glob("*.yaml")):
        checked_in = scenario.with_suffix(".dot")
        assert checked_in.is_file(), f"{checked_in} missing: run sot2-drake graph {scenario}"
        exported = stable_graphviz(build_diagram(load_scenario(scenario)).diagram)
        assert graph_structure(exported) == graph_structure(checked_in.read_text()), (
            f"{checked_in} is stale: run `sot2-drake graph {scenario} --out diagrams`"
        )
        assert scenario.with_suffix(".svg").is_file()


def test_graph_structure_catches_a_rewired_port():
    text = (DIAGRAMS / "paper_5_2_jitter_interference.dot").read_text()
    structure = graph_structure(text)
    assert "coulomb_friction.generalized_force -> applied_forces.u0" in structure
    assert "system sot2_drake.systems.smc.SlidingModeController smc" in structure
    # rewire one edge: the friction into the other input of the same Adder
    lines = text.splitlines()
    edge = next(i for i, line in enumerate(lines) if "->" in line and structure and
                graph_structure("\n".join(lines[:i] + lines[i + 1:])) != structure)
    source, target = lines[edge].split(" -> ")
    node, port = target.split(":")[:2]
    other = port[0] + str(int(port[1:]) + 1)
    lines[edge] = f"{source} -> {node}:{other}:w"
    assert graph_structure("\n".join(lines)) != structure
    # a port Drake adds to its own system (as newer versions do) changes nothing of ours
    extra = text.replace('<TD PORT="y1" BORDER="1" >deformable_body_configuration</TD>',
                         '<TD PORT="y1" BORDER="1" >deformable_body_configuration</TD></TR>'
                         '<TR><TD PORT="u99" BORDER="1" >surface_speeds</TD>', 1)
    assert extra != text and graph_structure(extra) == structure


def test_graph_writes_dot_and_svg(tmp_path, capsys):
    code, out, err = run_cli(capsys, "graph", DIAGRAMS / "smc_sine.yaml", "--out", tmp_path)
    assert code == 0, err
    dot = (tmp_path / "smc_sine.dot").read_text()
    assert "SlidingModeController" in dot and "MultibodyPlant" in dot
    if shutil.which("dot"):
        svg = (tmp_path / "smc_sine.svg").read_text()
        assert svg.lstrip().startswith("<?xml")
        # the SVG draws exactly the .dot's systems and as many edges as the .dot has
        root = ElementTree.fromstring(svg)
        ns = "{http://www.w3.org/2000/svg}"
        titles = [g.findtext(f"{ns}title") for g in root.iter(f"{ns}g")
                  if g.get("class") in ("node", "edge")]
        nodes = {title for title in titles if re.fullmatch(r"s\d+", title)}
        assert nodes == set(re.findall(r"^(s\d+) \[", dot, flags=re.MULTILINE))
        edges = [title for title in titles if "->" in title]
        assert len(edges) == dot.count(" -> ") and len(nodes) > 5
    else:
        assert "apt-get install graphviz" in out


def test_graph_without_dot_says_how_to_get_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    code, out, _ = run_cli(capsys, "graph", DIAGRAMS / "smc_sine.yaml", "--out", tmp_path)
    assert code == 0
    assert "apt-get install graphviz" in out
    assert not (tmp_path / "smc_sine.svg").exists()


BAD_INPUTS = [
    ("durration: 5.0\n", "durration: unknown key"),
    ("smc: {surface_gian: [5.0]}\n", "smc.surface_gian: unknown key"),
    ("arm: !SerialChainConfig {num_links: 3, masss: [1.0]}\n", "arm.masss: unknown key"),
    ("arm: !RobotArm {}\n", "arm: unknown type !RobotArm"),
    ("control_period: 0.0\n", "control_period must be finite and > 0"),
    ("control_period: -0.001\n", "control_period must be finite and > 0"),
    ("duration: 0\n", "duration must be finite and > 0"),
    ("duration: .nan\n", "duration must be finite and > 0"),
    ("smc: {surface_gain: [.inf]}\n", "smc.surface_gain[0] must be finite, got inf"),
    ("smc: {feedback_gain: [-50.0]}\n", "smc.feedback_gain[0] must be > 0, got -50.0"),
    ("smc: {surface_gain: [0.0]}\n", "smc.surface_gain[0] must be > 0, got 0.0"),
    ("smc: {surface_gain: [5.0, 5.0]}\n", "smc: surface_gain (Λ) has 2 entries; expected 1 or 3"),
    ("smc: {surface_gain: 5.0}\n", "smc.surface_gain: expected a list"),
    ("reference: {amplitude: [1, 2, 3, 4]}\n", "reference: reference amplitude has 4 entries"),
    ("controller: pid_magic\n", "controller: unknown controller 'pid_magic'"),
    ("duration: abc\n", "duration: expected a number"),
    ("arm: !ArmFileConfig {path: nowhere.urdf}\n", "nowhere.urdf: arm file not found"),
    ("initial_state: {on_reference: false, positions: [1, 2]}\n",
     "initial_state.positions has 2 entries"),
    # the divergence bound: NaN, 0 and -1 made every run "diverged" at the first sample
    ("metrics: {transient: 0.0, divergence_bound: .nan}\n",
     "metrics.divergence_bound must be finite or .inf (disables the divergence check), got nan"),
    ("metrics: {transient: 0.0, divergence_bound: 0}\n",
     "metrics.divergence_bound must be > 0, got 0.0"),
    ("metrics: {transient: 0.0, divergence_bound: -1}\n",
     "metrics.divergence_bound must be > 0, got -1.0"),
    ("metrics: {transient: 0.0, divergence_bound: -.inf}\n",
     "metrics.divergence_bound must be finite or .inf"),
    # a key twice: YAML forbids it, the loaders kept the last one (dropping the first block)
    ("metrics: {transient: 0.0}\nmetrics: {divergence_bound: 1.0}\n",
     "line 2: duplicate key metrics (first at line 1)"),
    ("fuzzy:\n  eta_weight: 1.0\n  max_rules: 3\n  eta_weight: 2.0\n",
     "line 4: duplicate key fuzzy.eta_weight (first at line 2)"),
    # the blocks the chosen controller (smc) does not read are checked all the same
    ("pid: {kp: [1.0, .nan, 1.0]}\n", "pid.kp[1] must be finite, got nan"),
    ("idc: {kd: [0.0]}\n", "idc.kd[0] must be > 0, got 0.0"),
    ("fuzzy: {eta_weight: .nan}\n", "fuzzy.eta_weight must be finite, got nan"),
    ("fuzzy: {weight_limit: .nan}\n", "fuzzy.weight_limit must be finite or .inf"),
    ("smc_i: {limit: -.inf}\n", "smc_i.limit must be finite or .inf"),
    ("smc_i: {gain: [-1.0]}\n", "smc_i.gain[0] must be >= 0, got -1.0"),
    ("adaptive: {mass_fraction: 1.5}\n", "adaptive.mass_fraction must be in [0, 1], got 1.5"),
    ("controller_model: {viscous_friction: [.inf]}\n",
     "controller_model.viscous_friction[0] must be finite, got inf"),
    ("plant_uncertainty: {payload: {mass: .nan}}\n",
     "plant_uncertainty.payload.mass must be finite, got nan"),
    ("simulator: {max_step_size: .nan}\n", "simulator.max_step_size must be finite, got nan"),
]


@pytest.mark.parametrize("text, message", BAD_INPUTS)
def test_bad_input_gives_one_line_naming_file_and_field(tmp_path, capsys, text, message):
    suffix = "" if text.startswith("metrics:") else "metrics: {transient: 0.0}\n"
    scenario = write(tmp_path, text + suffix)
    code, out, err = run_cli(capsys, "run", scenario, "--duration", 0.01)
    assert code == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(scenario) in lines[0] or "nowhere.urdf" in lines[0]
    assert message in lines[0], lines[0]
    assert "RMSE" not in out


def test_inf_is_accepted_where_it_means_none(tmp_path):
    """.inf disables the divergence check and bounds nothing; elsewhere it is refused."""
    scenario = load_scenario(write(tmp_path, "metrics: {divergence_bound: .inf}\n"
                                   "fuzzy: {weight_limit: .inf}\nsmc_i: {limit: .inf}\n"))
    assert scenario.metrics.divergence_bound == math.inf
    assert scenario.fuzzy.weight_limit == math.inf and scenario.smc_i.limit == math.inf
    with pytest.raises(ScenarioError, match=r"pid\.ki\[0\] must be finite, got inf"):
        load_scenario(write(tmp_path, "pid: {ki: [.inf]}\n"))


def test_overrides_are_checked_like_files(tmp_path):
    """Text layered on a scenario (a variant, a sweep's point): the same checks."""
    base = load_scenario(write(tmp_path, "duration: 5.0\n"))
    with pytest.raises(ScenarioError, match=r"metrics\.divergence_bound must be > 0"):
        with_text(base, "metrics: {divergence_bound: 0.0}", "v")
    with pytest.raises(ScenarioError, match=r"\(v\): line 1: duplicate key smc\.surface_gain"):
        with_text(base, "smc: {surface_gain: [1.0], surface_gain: [2.0]}", "v")
    with pytest.raises(ScenarioError, match=r"adaptive\.gain_floor must be >= 0"):
        with_text(base, "adaptive: {gain_floor: -0.5}", "v")


def test_every_checked_in_yaml_loads():
    """The new checks (duplicates, floats, ranges) refuse none of the checked-in scenarios."""
    import importlib.util

    from sot2_drake.systems.controllers import CONTROLLERS, register_controller
    from sot2_drake.systems.registry import CONTROLLER_CONFIGS

    # examples/custom_controller.yaml carries the block of the example's own controller
    spec = importlib.util.spec_from_file_location(
        "custom_controller", ROOT / "examples" / "custom_controller.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    saved = dict(CONTROLLERS), dict(CONTROLLER_CONFIGS)
    register_controller(example.NAME, example.build_my_pd, config=example.MyPdConfig,
                        replace=True)
    try:
        paths = sorted(DIAGRAMS.rglob("*.yaml")) + sorted((ROOT / "examples").glob("*.yaml"))
        assert len(paths) >= 10
        for path in paths:
            if path.parent.name == "family":  # a family file: its members are scenarios
                from sot2_drake.scenario.family import load_family

                members = load_family(path).members()
                assert members and all(math.isfinite(m.duration) for m in members), path
                continue
            scenario = scenario_from_text(path.read_text(), str(path))
            assert dict(scenario_floats(scenario)), path
            assert math.isfinite(scenario.duration), path
    finally:
        CONTROLLERS.clear()
        CONTROLLERS.update(saved[0])
        CONTROLLER_CONFIGS.clear()
        CONTROLLER_CONFIGS.update(saved[1])
    for path in sorted((ROOT / "examples" / "studies").glob("*.yaml")):
        load_study(path)


def test_a_study_with_a_key_twice_is_refused(tmp_path):
    study = write(tmp_path, "name: a\nseeds: 1\nname: b\n", "study.yaml")
    with pytest.raises(ScenarioError, match=r"study\.yaml: line 3: duplicate key name"):
        load_study(study)


def test_missing_scenario_file(capsys, tmp_path):
    code, _, err = run_cli(capsys, "run", tmp_path / "absent.yaml")
    assert code == 2 and "absent.yaml: scenario file not found" in err


def test_urdf_that_is_not_a_serial_actuated_arm(tmp_path, capsys):
    (tmp_path / "bad.urdf").write_text(
        '<?xml version="1.0"?><robot name="r">'
        '<link name="a"><inertial><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
        '<link name="b"><inertial><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10"/></joint>'
        "</robot>"
    )
    scenario = write(tmp_path, "arm: !ArmFileConfig {path: bad.urdf}\nduration: 0.01\n"
                     "metrics: {transient: 0.0}\n")
    code, _, err = run_cli(capsys, "run", scenario)
    assert code == 2 and "Traceback" not in err
    assert "actuators for 1 degrees of freedom" in err and "bad.urdf" in err


def test_negative_seed_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", str(DIAGRAMS / "smc_sine.yaml"), "--seed", "-1"])
    assert exit_info.value.code == 2


def test_console_script_runs(tmp_path):
    scenario = write(tmp_path, "duration: 0.2\nmetrics: {transient: 0.1}\n")
    command = [sys.executable, "-m", "sot2_drake.cli", "run", str(scenario)]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert completed.returncode == 0, completed.stderr
    assert "RMSE" in completed.stdout
    bad = subprocess.run(command[:-1] + [str(tmp_path / "nope.yaml")], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


# --------------------------------------------------------------------------------------------
# --set KEY=VALUE and --scenario-text: the same overrides on every command that reads a scenario

SHORT = ("--set", "duration=2.5", "--set", "metrics.transient=0.5")
"""The override of the issue: a 20 s scenario with a 5 s transient window run for 2.5 s (each
alone would be refused: the transient must be shorter than the run)."""


def long_scenario(tmp_path: Path) -> Path:
    return write(tmp_path, "name: long\nduration: 20.0\nmetrics: {transient: 5.0}\n")


def test_run_takes_set_and_scenario_text(tmp_path, capsys):
    scenario = long_scenario(tmp_path)
    code, out, err = run_cli(capsys, "run", scenario, *SHORT, "--set", "smc.surface_gain=[4,5,6]",
                             "--scenario-text", "{controller: smc_i, seed: 4}",
                             "--json", tmp_path / "r.json")
    assert code == 0, err
    summary = json.loads((tmp_path / "r.json").read_text())
    assert (summary["duration"], summary["transient"]) == (2.5, 0.5)
    assert (summary["controller"], summary["seed"]) == ("smc_i", 4)
    assert "t>=0.5s" in out
    # the same run from a file that says it all: the same numbers
    same = write(tmp_path, "name: long\nduration: 2.5\nmetrics: {transient: 0.5}\n"
                 "controller: smc_i\nseed: 4\nsmc: {surface_gain: [4.0, 5.0, 6.0]}\n", "same.yaml")
    code, _, err = run_cli(capsys, "run", same, "--json", tmp_path / "same.json")
    assert code == 0, err
    assert json.loads((tmp_path / "same.json").read_text())["rmse"] == summary["rmse"]
    # --controller/--seed/--duration still win over both
    code, _, err = run_cli(capsys, "run", scenario, *SHORT, "--duration", 1.0, "--seed", 2,
                           "--json", tmp_path / "r2.json")
    assert code == 0, err
    summary = json.loads((tmp_path / "r2.json").read_text())
    assert (summary["duration"], summary["seed"]) == (1.0, 2)


def test_the_overrides_layer_in_order_and_the_later_set_wins():
    from sot2_drake.scenario.overrides import ScenarioOverrides

    scenario = load_scenario(DIAGRAMS / "smc_sine.yaml")
    overrides = ScenarioOverrides("{duration: 3.0, smc: {feedback_gain: [7.0]}}",
                                  ("duration=2.5", "metrics.transient=0.5", "duration=4",
                                   "metrics.divergence_bound=.inf", "name=1e-4"))
    layered = overrides.apply(scenario)
    assert layered.duration == 4.0 and layered.metrics.transient == 0.5
    assert layered.smc.feedback_gain == [7.0]  # from the text, kept under the sets
    assert layered.metrics.divergence_bound == float("inf")
    assert layered.name == "1e-4"  # a string field keeps the text as typed
    assert [label for label, _ in overrides.layers(scenario)] == ["--scenario-text", "--set"]
    assert overrides.arguments() == ["--scenario-text", overrides.text,
                                     *(x for item in overrides.sets for x in ("--set", item))]
    assert not ScenarioOverrides() and ScenarioOverrides().apply(scenario) == scenario


def test_set_reaches_into_a_tagged_block_of_its_own_type():
    """A dotted key into `arm: !SerialChainConfig` is that block's key (the layer carries the
    tag, so it merges into the scenario's own choice, the rest of the block kept) - for the
    sweep's grid as for --set."""
    from sot2_drake.scenario.overrides import ScenarioOverrides, dotted_yaml
    from sot2_drake.scenario.schema import scenario_from_text

    chain = scenario_from_text("arm: !SerialChainConfig {num_links: 4, mass: [3.0]}\n")
    expected = '{"arm": !SerialChainConfig {"num_links": 5}}'
    assert dotted_yaml([("arm.num_links", 5)], chain) == expected
    layered = ScenarioOverrides(sets=("arm.num_links=5",)).apply(chain)
    assert (layered.arm.num_links, layered.arm.mass) == (5, [3.0])
    with pytest.raises(ValueError, match=r"--set arm.link_masses: unknown key; expected one of"):
        ScenarioOverrides(sets=("arm.link_masses=[1]",)).apply(chain)


def test_graph_takes_set(tmp_path, capsys):
    code, _, err = run_cli(capsys, "graph", DIAGRAMS / "smc_sine.yaml", "--out", tmp_path,
                           *SHORT, "--set", "controller=t2")
    assert code == 0, err
    dot = (tmp_path / "smc_sine.dot").read_text()
    assert "compensator.FuzzyCompensator" in dot  # t2: the SMC plus the fuzzy compensator
    assert "FuzzyCompensator" not in (DIAGRAMS / "smc_sine.dot").read_text()


def test_cosim_takes_set_and_passes_it_to_both_processes(tmp_path, capsys, monkeypatch):
    from sot2_drake.deploy import cosim, supervisor

    paper_5_4 = DIAGRAMS / "paper_5_4_cosim.yaml"
    sets = ("--set", "duration=0.4", "--set", "metrics.transient=0.2",
            "--set", "disturbances.outage_until=0.1")
    code, out, err = run_cli(capsys, "cosim", paper_5_4, "--lcm", "memq://", "--controller",
                             "smc", *sets, "--json", tmp_path / "c.json")
    assert code == 0, err
    summary = json.loads((tmp_path / "c.json").read_text())
    assert (summary["duration"], summary["outage_until"]) == (0.4, 0.1)
    # two processes: each child reloads the file and layers the same overrides again
    overrides = cosim.ScenarioOverrides("{seed: 3}", tuple(sets[1::2]))
    parent = with_overrides(overrides.apply(load_scenario(paper_5_4)), controller="smc")
    seen = {}
    monkeypatch.setattr(cosim, "run_arm", lambda scenario, args: seen.setdefault("arm", scenario)
                        and 0)
    monkeypatch.setattr(cosim, "run_controller",
                        lambda scenario, args: seen.setdefault("controller", scenario) and 0)
    options = cosim.CosimOptions(lcm_url="udpm://239.255.76.67:7667?ttl=0", overrides=overrides)
    for role in ("arm", "controller"):
        command = supervisor._child_command(role, parent, options, tmp_path / f"{role}.json")
        assert command[:3] == [sys.executable, "-m", "sot2_drake.deploy.cosim"]
        assert cosim.main(command[3:]) == 0
        child = seen[role]
        assert dataclasses.replace(child, simulator=None) == dataclasses.replace(
            parent, simulator=None)  # (SimulatorConfig has no ==)
        assert (child.seed, child.duration, child.disturbances.outage_until) == (3, 0.4, 0.1)
    bad = ["arm", str(paper_5_4), "--report", str(tmp_path / "a.json"), "--set", "smc.gian=1"]
    assert cosim.main(bad) == 2
    assert "--set smc.gian: unknown key" in capsys.readouterr().err


def test_suite_and_paper_take_set_on_every_scenario(tmp_path, capsys, monkeypatch):
    from sot2_drake.experiments import paper

    folder = tmp_path / "suite"
    folder.mkdir()
    for name in ("a", "b"):
        long_scenario(folder).rename(folder / f"{name}.yaml")
    code, out, err = run_cli(capsys, "suite", "--scenarios", f"{folder}/*.yaml", "--controllers",
                             "smc", "--seeds", 1, "--workers", 1, "--out", tmp_path / "s",
                             *SHORT)
    assert code == 0, err
    results = json.loads((tmp_path / "s" / "results.json").read_text())
    assert [(r["duration"], r["transient"]) for r in results["runs"]] == [(2.5, 0.5)] * 2
    assert results["overrides"] == {"set": list(SHORT[1::2])}
    # paper: the three scenarios of Section 5, one controller (so the test stays short)
    monkeypatch.setattr(paper, "PAPER_CONTROLLERS", ("smc",))
    code, out, err = run_cli(capsys, "paper", "--seeds", 1, "--workers", 1, "--out",
                             tmp_path / "p", "--set", "duration=0.6", "--set",
                             "metrics.transient=0.3", "--diagrams", DIAGRAMS)
    assert code == 0, err
    runs = json.loads((tmp_path / "p" / "results.json").read_text())["runs"]
    assert len(runs) == 3 and {(r["duration"], r["transient"]) for r in runs} == {(0.6, 0.3)}


BAD_OVERRIDES = [
    (("--set", "smc.feedbak_gain=60"), "--set smc.feedbak_gain: unknown key; expected one of"),
    (("--set", "metrics.transiant=0.5"), "--set metrics.transiant: unknown key"),
    (("--set", "duration.value=1"), "--set duration: is a value, not a block"),
    (("--set", "duration"), "--set 'duration': expected KEY=VALUE"),
    (("--set", "=2"), "expected KEY=VALUE"),
    (("--set", "duration=abc"), "duration: expected a number, got 'abc'"),
    (("--set", "duration=-1"), "duration must be finite and > 0"),
    (("--set", "smc.surface_gain=[5, 5]"), "surface_gain (Λ) has 2 entries; expected 1 or 3"),
    (("--set", "duration=[1, 2"), "not a valid YAML value"),
    (("--set", "duration=2.5"), "metrics.transient (5.0 s) must be shorter than duration"),
    (("--scenario-text", "{durration: 1}"), "(--scenario-text): durration: unknown key"),
    (("--scenario-text", "[1, 2]"), "(--scenario-text): expected a mapping of scenario keys"),
]


@pytest.mark.parametrize("command", ["run", "graph", "cosim"])
@pytest.mark.parametrize("argv, message", BAD_OVERRIDES)
def test_a_bad_override_exits_2_with_one_line_naming_the_key(tmp_path, capsys, command, argv,
                                                             message):
    scenario = long_scenario(tmp_path)
    extra = {"graph": ["--out", str(tmp_path / "g")], "cosim": ["--lcm", "memq://"]}
    code, out, err = run_cli(capsys, command, scenario, *extra.get(command, []), *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert message in lines[0], lines[0]
    assert "RMSE" not in out and not (tmp_path / "g").exists()


@pytest.mark.parametrize("command", ["paper", "suite"])
def test_a_misspelt_key_on_a_grid_exits_2_before_any_run(tmp_path, capsys, command):
    where = (["--diagrams", DIAGRAMS] if command == "paper"
             else ["--scenarios", f"{DIAGRAMS}/suite/*.yaml"])
    code, _, err = run_cli(capsys, command, "--workers", 1, "--out", tmp_path / "o", *where,
                           "--set", "fuzzy.eta_wieght=3")
    assert code == 2
    assert "--set fuzzy.eta_wieght: unknown key" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
