"""The `sot2-drake` command, scenario loading, and bad input."""

from __future__ import annotations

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

from sot2_drake.cli import main
from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.study import load_study
from sot2_drake.scenario.schema import load_scenario, scenario_floats, scenario_from_text, with_text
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
    assert (tmp_path / "out" / "short_smc_seed3_error.png").stat().st_size > 10_000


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
    paths = sorted(DIAGRAMS.rglob("*.yaml")) + sorted((ROOT / "examples").glob("*.yaml"))
    assert len(paths) >= 10
    for path in paths:
        text = path.read_text().replace("controller: my_pd", "controller: smc")  # an example's
        scenario = scenario_from_text(text, str(path))
        assert dict(scenario_floats(scenario)), path
        assert math.isfinite(scenario.duration), path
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
