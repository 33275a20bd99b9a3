"""The examples run and agree with the scenario path they mirror."""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from sot2_drake import (
    ArmModel,
    CoulombFriction,
    PaperArm,
    SinusoidReference,
    add_arm,
    paper_arm_plant,
    register_controller,
)
from sot2_drake.core.checks import ScenarioError
from sot2_drake.core.metrics import rmse
from sot2_drake.scenario.plant_config import default_simulator_config
from sot2_drake.scenario.schema import load_scenario
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.registry import CONTROLLER_CONFIGS

ROOT = Path(__file__).resolve().parents[1]


def test_hand_composed_diagram_matches_the_scenario():
    completed = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "compose_smc_diagram.py")],
        capture_output=True, text=True, timeout=300, check=True,
    )
    printed = np.array([float(v) for v in re.findall(r"RMSE ([0-9.e+-]+) rad", completed.stdout)])
    assert printed.shape == (3,)
    scenario = simulate(load_scenario(ROOT / "diagrams" / "smc_sine.yaml"))
    # The example uses Drake's default error-controlled integrator, the scenario fixed-step RK3.
    # observed |Δ| 3.1e-7 / 1.3e-6 / 7.8e-6 rad (printed to 6 decimals); RMSE 8.7e-5 / 1.76e-4
    # / 1.30e-4 rad
    np.testing.assert_allclose(printed, scenario.metrics.rmse, atol=1e-5)
    assert np.all(printed < 4.5e-4)


def run_example(name: str, *args: str) -> str:
    completed = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), *args],
        capture_output=True, text=True, timeout=300, check=True,
    )
    return completed.stdout


def printed_rmse(stdout: str) -> tuple[np.ndarray, np.ndarray]:
    """(whole run, after 2 s) per joint from 'joint i: RMSE x rad, after 2 s y rad' lines."""
    pairs = re.findall(r"RMSE ([0-9.e+-]+) rad, after 2 s ([0-9.e+-]+) rad", stdout)
    values = np.array(pairs, dtype=float)
    assert values.shape == (3, 2), stdout
    return values[:, 0], values[:, 1]


def example_module(name: str):
    """Imports an example script as a module (its ``main()`` does not run)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


PUBLIC_FACE_EXAMPLES = ("compose_smc_diagram.py", "compose_t2_diagram.py", "custom_controller.py")


def test_the_diagram_examples_import_only_the_public_face():
    for name in PUBLIC_FACE_EXAMPLES:
        for node in ast.walk(ast.parse((ROOT / "examples" / name).read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                modules = [node.module]
            elif isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            else:
                continue
            for module in modules:
                assert module.split(".")[0] != "sot2_drake" or module == "sot2_drake", (
                    f"{name} imports {module}"
                )


def test_the_hand_wired_t2_diagram_equals_the_scenario():
    whole, late = printed_rmse(run_example("compose_t2_diagram.py", "--duration", "3"))
    scenario = load_scenario(ROOT / "diagrams" / "paper_5_2_jitter_interference.yaml")
    scenario = dataclasses.replace(
        scenario,
        duration=3.0,
        disturbances=dataclasses.replace(scenario.disturbances, command_delay_periods=2),
    )
    metrics = simulate(scenario).metrics
    # observed (drake 1.51.1): equal in all 13 printed digits (1.5685e-2, 1.1265e-2, 9.594e-3
    # whole run; 9.970e-3, 8.433e-3, 3.728e-3 after 2 s)
    np.testing.assert_allclose(whole, metrics.rmse, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(late, metrics.rmse_after_transient, rtol=1e-11, atol=1e-12)


def printed_gains(stdout: str) -> tuple[float, float]:
    """(kp, kd) from the example's 'my_pd: kp X 1/s², kd Y 1/s' line."""
    (pair,) = re.findall(r"my_pd: kp ([0-9.e+-]+) 1/s², kd ([0-9.e+-]+) 1/s", stdout)
    return float(pair[0]), float(pair[1])


def test_a_users_controller_runs_through_the_registry_without_editing_the_library():
    stdout = run_example("custom_controller.py", "--duration", "4")
    whole, late = printed_rmse(stdout)
    # the gains it ran with are its YAML block's (controllers.my_pd), not MyPdConfig's defaults
    kp, kd = printed_gains(stdout)
    assert (kp, kd) == (100.0, 20.0)
    # the library knows nothing of it: registered by the script, in its own process
    assert "my_pd" not in CONTROLLERS
    for path in (ROOT / "sot2_drake").rglob("*.py"):
        text = path.read_text()
        assert "my_pd" not in text and "ComputedTorquePD" not in text, path

    # The same controller wired by hand (no registry, no scenario): the same numbers.
    user = example_module("custom_controller")
    builder = DiagramBuilder()
    plant, _ = add_arm(builder, PaperArm())
    friction = builder.AddSystem(CoulombFriction([5.0, 5.0, 5.0]))
    reference = builder.AddSystem(SinusoidReference(3))
    controller = builder.AddSystem(user.ComputedTorquePD(
        ArmModel(paper_arm_plant(), coulomb_friction=5.0), kp, kd, 0.001
    ))
    state = plant.get_state_output_port()
    builder.Connect(state, friction.GetInputPort("state"))
    builder.Connect(friction.GetOutputPort("generalized_force"),
                    plant.get_applied_generalized_force_input_port())
    builder.Connect(state, controller.GetInputPort("estimated_state"))
    builder.Connect(reference.GetOutputPort("desired_state"),
                    controller.GetInputPort("desired_state"))
    builder.Connect(reference.GetOutputPort("desired_acceleration"),
                    controller.GetInputPort("desired_acceleration"))
    builder.Connect(controller.GetOutputPort("generalized_force"),
                    plant.get_actuation_input_port())
    state_log = LogVectorOutput(state, builder, 0.001)
    desired_log = LogVectorOutput(reference.GetOutputPort("desired_state"), builder, 0.001)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(default_simulator_config(), simulator)
    context = simulator.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context),
                                    np.concatenate(reference.state_at(0.0)))
    simulator.AdvanceTo(4.0)
    times = state_log.FindLog(context).sample_times()
    error = desired_log.FindLog(context).data()[:3] - state_log.FindLog(context).data()[:3]
    np.testing.assert_allclose(whole, rmse(error), rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(late, rmse(error[:, times >= 2.0]), rtol=1e-11, atol=1e-15)
    # observed (drake 1.51.1, exact model): 1.7e-5, 1.1e-5, 9.0e-5 rad after 2 s
    assert np.all(late < 2e-4)


def test_the_learning_windows_example_measures_what_the_docs_say():
    """examples/learning_windows.py (the docs' composite-learning numbers): a window's RMSE is
    the logged error's over that window, and the fit of a richer basis leaves less."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("learning_windows",
                                                  ROOT / "examples" / "learning_windows.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scenario = str(ROOT / "diagrams" / "suite" / "mass_under_30.yaml")
    (line,) = module.windows(scenario, 5.0, ["t2=t2:"])
    # observed: [4, 5) 0.00045 / 0.0013 / 0.00027 (t2, masses −30 %)
    values = [float(v) for v in line.split(") ")[1].split("  ")[0].split(" / ")]
    assert line.startswith("t2: [4, 5) ") and all(0 < v < 3e-3 for v in values)
    lines = module.fit(scenario, rules=(1, 27))
    one, many = ([float(v) for v in text.split("error ")[1].split(" / ")] for text in lines[1:])
    assert all(m < 0.2 * o for m, o in zip(many, one, strict=True))  # observed ≤ 0.06×


def test_the_global_probe_reproduces_the_docs_figures():
    """examples/learning_windows.py global (docs/fuzzy.md, "the global part alone does not fix
    the payload") on the defaults of the time: the samples' r̂ and F_0 ξ̃ it prints there."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("learning_windows",
                                                  ROOT / "examples" / "learning_windows.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    lines = module.global_probe(
        str(ROOT / "diagrams" / "suite" / "payload_5kg.yaml"),
        "fuzzy: {residual_learning: global_local_rls, residual_regressors: realized, "
        "residual_filter: 0.01, global_forgetting: 0.98, leakage: 0.0001, weight_sharing: 0.0, "
        "eta_weight: 10.0, weight_rate: firing}",
        [8.03, 8.05], [8.2, 8.7])
    import re

    numbers = [[float(v) for v in re.findall(r"-?\d+\.\d", line.split(":", 1)[-1])]
               for line in lines]
    # docs: at 8.03 / 8.05 s joint 2's r̂ 69.0 / 93.7 N·m, F_0 ξ̃ 2.7 / −0.5; in-loop r − u
    # 13.6 / 110.2 / 29.3 N·m RMS over 8.2–8.7 s, the offline RLS 0.8 / 4.7 / 2.2
    np.testing.assert_allclose([numbers[0][1], numbers[0][4], numbers[1][1], numbers[1][4]],
                               [2.7, 69.0, -0.5, 93.7], atol=0.3)
    np.testing.assert_allclose(numbers[2][-3:], [13.6, 110.2, 29.3], rtol=0.03)
    np.testing.assert_allclose(numbers[3][-3:], [0.8, 4.7, 2.2], atol=0.2)


@pytest.fixture
def my_pd():
    """examples/custom_controller.py as a module, its controller registered in this process
    (with its config) for one test; the registry as it was afterwards."""
    saved = [(registry, dict(registry)) for registry in (CONTROLLERS, CONTROLLER_CONFIGS)]
    user = example_module("custom_controller")
    register_controller(user.NAME, user.build_my_pd, config=user.MyPdConfig)
    yield user
    for registry, before in saved:
        registry.clear()
        registry.update(before)


def scenario_copy(tmp_path: Path, old: str, new: str) -> Path:
    """examples/custom_controller.yaml in ``tmp_path`` with ``old`` replaced by ``new``."""
    text = (ROOT / "examples" / "custom_controller.yaml").read_text()
    assert old in text
    path = tmp_path / "custom_controller.yaml"
    path.write_text(text.replace(old, new))
    return path


YAML_GAINS = "my_pd: {kp: 100.0, kd: 20.0}"


def test_the_users_controller_takes_its_gains_from_its_yaml_block(tmp_path, my_pd):
    """Softer gains written in a copy of the example's YAML reach its system and its script,
    and the tracking follows: ë + 12 ė + 36 e = 0 (poles −6) tracks worse than −10's."""
    softer = scenario_copy(tmp_path, YAML_GAINS, "my_pd: {kp: 36.0, kd: 12.0}")
    runs = {}
    for label, path in (("yaml", ROOT / "examples" / "custom_controller.yaml"),
                        ("softer", softer)):
        scenario = dataclasses.replace(load_scenario(path), duration=3.0)
        system = build_diagram(scenario).diagram.GetSubsystemByName("my_pd")
        runs[label] = (system.gains, simulate(scenario).metrics)
    assert runs["yaml"][0] == (100.0, 20.0)
    assert runs["softer"][0] == (36.0, 12.0)
    stiff, soft = runs["yaml"][1], runs["softer"][1]
    # observed (drake 1.51.1): RMSE 1.7e-5 / 4.8e-6 / 6.9e-5 rad at −10; ~2-4x that at −6
    assert np.all(soft.rmse > 1.5 * stiff.rmse), (soft.rmse, stiff.rmse)

    # the script, run on the copy, says and uses the copy's gains
    stdout = run_example("custom_controller.py", "--duration", "3", "--scenario", str(softer))
    assert printed_gains(stdout) == (36.0, 12.0)
    whole, late = printed_rmse(stdout)
    np.testing.assert_allclose(whole, soft.rmse, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(late, soft.rmse_after_transient, rtol=1e-11, atol=1e-15)


def test_the_users_controller_without_its_block_gets_the_config_defaults(tmp_path, my_pd):
    path = scenario_copy(tmp_path, "controllers:\n  " + YAML_GAINS, "")
    scenario = load_scenario(path)
    assert scenario.controllers == {}
    assert scenario.controller_config("my_pd") == my_pd.MyPdConfig() == my_pd.MyPdConfig(25.0, 10.0)
    system = build_diagram(scenario).diagram.GetSubsystemByName("my_pd")
    assert system.gains == (25.0, 10.0)
    # a block with one key: the other keeps its default
    path = scenario_copy(tmp_path, YAML_GAINS, "my_pd: {kd: 14.0}")
    assert load_scenario(path).controller_config("my_pd") == my_pd.MyPdConfig(25.0, 14.0)


def test_a_bad_key_or_value_in_the_users_block_is_named(tmp_path, my_pd):
    path = scenario_copy(tmp_path, YAML_GAINS, "my_pd: {kp: 100.0, kq: 20.0}")
    with pytest.raises(ScenarioError, match=r"controllers\.my_pd\.kq: unknown key; expected one "
                                            r"of kd, kp"):
        load_scenario(path)
    # the script: exit 2 (as sot2-drake on bad input), the key named
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "custom_controller.py"), "--scenario", str(path)],
        capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 2, done.stderr
    assert "controllers.my_pd.kq: unknown key" in done.stderr
    assert "joint 1" not in done.stdout  # nothing ran
    # a value MyPdConfig.check() refuses, named with its block
    path = scenario_copy(tmp_path, YAML_GAINS, "my_pd: {kp: -1.0}")
    with pytest.raises(ScenarioError, match=r"controllers\.my_pd: kp and kd must be > 0"):
        load_scenario(path)


def test_the_memory_task_files_are_what_its_script_draws():
    """examples/memory_task.py (docs/fuzzy.md, "Memory"): its draw is deterministic, the
    scenario files in diagrams/memory are exactly what it writes, and they load: K fixed
    points each revisited, >= 120 s, the last third as the RMSE window."""
    task = example_module("memory_task")
    first, again = task.draw_task(3), task.draw_task(3)
    np.testing.assert_array_equal(first.points, again.points)
    assert first.order == again.order and first.durations == again.durations
    assert task.draw_task(3, seed=task.SEED + 1).order != first.order
    for name, text in task.scenarios().items():
        path = ROOT / "diagrams" / "memory" / name
        assert path.read_text() == text, f"{name}: rerun python examples/memory_task.py write"
        scenario = load_scenario(path)
        assert scenario.duration >= 120.0
        assert scenario.metrics.transient == pytest.approx(2.0 * scenario.duration / 3.0)
        points = {tuple(p) for p in scenario.reference.waypoints}
        assert len(points) == (task.MANY_POINTS if "revisit15" in name else task.NUM_POINTS)
        visits = [scenario.reference.waypoints.count(list(p)) for p in points]
        if "revisit15" in name:  # 15 points in 66 moves: revisited on average, p1 only once
            assert sum(visits) / len(visits) > 4.0, visits
        else:
            assert min(visits) >= 9, visits  # every region revisited many times
        moves = sum(scenario.reference.durations)
        assert moves + task.DWELL * len(scenario.reference.waypoints) >= scenario.duration
        assert all(1.5 <= d <= 2.5 for d in scenario.reference.durations)


def test_the_family_table_pools_family_runs(tmp_path, capsys):
    """examples/family_table.py: two family runs' results.json pooled into one per-kind table
    (the members of both, the arms summed) and the geometric-mean rows."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("family_table",
                                                  ROOT / "examples" / "family_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    paths = []
    for seed, ratio in ((1, 0.5), (2, 0.25)):
        name = f"f{seed}_arm00_2dof_1ms_sin_exact"
        kind = {"arm": 0, "joints": 2, "period": 0.001, "reference": "sinusoid",
                "condition": "exact", "rotors": True}
        config = {"arms": 1, "seed": seed, "conditions": ["exact"], "periods": [0.001],
                  "references": ["sinusoid"]}
        runs = [{"scenario": name, "controller": c, "seed": 0, "status": "ok",
                 "rmse_after_transient": [v, v]} for c, v in (("smc", 1.0), ("t2", ratio))]
        path = tmp_path / f"r{seed}.json"
        path.write_text(json.dumps({"controllers": ["smc", "t2"], "runs": runs, "family": {
            "file": f"fam{seed}.yaml", "config": config, "members": {name: kind}}}))
        paths.append(str(path))
    assert module.main(paths) == 0
    out = capsys.readouterr().out
    assert "2 members (2 arms, seed 1, 2)" in out
    assert "| exact (2) | 1 / 1 | 0.375 / 0.5 |" in out
    assert "| t2 | 0.3536 | 0 of 4 | 0 |" in out  # sqrt(0.5 * 0.25)


def test_the_learning_loops_damping_is_the_recursions_and_the_docs_tables():
    """examples/learning_loop_damping.py (docs/fuzzy.md, "The loop's damping"): its transfer
    function is the one-joint recursion's, measured by driving the recursion with a sinusoid
    (the steady-state gain of s with the weights over without), its κ = 0 roots are the
    quadratic's, μ < 1 is stable and μ > 1 not (the Jury bound), and the docs print its
    output."""
    module = example_module("learning_loop_damping")
    c, leakage = 0.05, 0.003
    for mu, lead in ((0.7, 0.0), (0.3, 0.0), (0.7, 5.0)):
        for theta in (0.05, 0.189, 0.6):
            k = np.arange(20000)
            residual = np.sin(theta * k)
            s, u, s_alone = np.zeros(k.size), 0.0, np.zeros(k.size)
            previous = 0.0
            for i in range(k.size - 1):  # gains per unit h/h_ii: P_i h / h_ii = c
                sigma = s[i] + lead * (s[i] - previous)
                previous = s[i]
                s[i + 1] = (1 - c) * s[i] + residual[i] - u
                u = (1 - leakage) * u + mu * c * sigma
                s_alone[i + 1] = (1 - c) * s_alone[i] + residual[i]
            tail = slice(k.size // 2, None)  # the transient gone (|z| ≤ 0.992: e^-80)
            measured = np.abs(s[tail]).max() / np.abs(s_alone[tail]).max()
            expected = module.sensitivity(c, leakage, mu, lead, np.array([theta]))[0]
            # the peaks of a sampled sinusoid differ from its amplitude by ≤ 1 − cos(θ/2)
            assert measured == pytest.approx(expected, rel=2 * (1 - np.cos(theta / 2)) + 1e-6)
    quadratic = np.roots([1.0, -(2.0 - c - leakage), (1 - c) * (1 - leakage) + 0.7 * c])
    cubic = np.roots(module.characteristic(c, leakage, 0.7))
    assert sorted(np.abs(cubic))[0] < 1e-12  # the lead's z factor
    np.testing.assert_allclose(np.sort_complex(cubic[np.abs(cubic) > 1e-6]),
                               np.sort_complex(quadratic), rtol=1e-12)
    for mu, stable in ((0.99, True), (1.01, False)):
        assert (np.abs(np.roots(module.characteristic(c, 0.0, mu))).max() < 1) == stable
    printed = subprocess.run([sys.executable, str(ROOT / "examples" / "learning_loop_damping.py")],
                             capture_output=True, text=True, check=True).stdout
    docs = (ROOT / "docs" / "fuzzy.md").read_text()
    for line in printed.splitlines():
        if line.startswith("| "):
            assert line in docs, f"docs/fuzzy.md lacks {line!r}: rerun the example"
