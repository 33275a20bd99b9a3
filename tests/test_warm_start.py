"""The learned memory as a file (sot2_drake.scenario.learned_memory): saved at the end of a run,
loaded at the start of the next (a warm start), refused when made for another arm, joint count,
control period or compensator configuration; the same through `sot2-drake run`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

from sot2_drake.cli import main
from sot2_drake.deploy.controller_side import ControllerSide
from sot2_drake.deploy.supervisor import CosimOptions, _child_command
from sot2_drake.scenario.learned_memory import (
    FRESH_PARTS,
    MemoryFileError,
    capture_memory,
    learning_systems,
    load_memory,
    scenario_arm,
    warm_start,
)
from sot2_drake.scenario.schema import load_scenario, with_text
from sot2_drake.scenario.wiring import build_diagram, simulate

ROOT = Path(__file__).resolve().parents[1]
MASS_UNDER_30 = ROOT / "diagrams" / "suite" / "mass_under_30.yaml"
# The suite's model-error scenario (controller masses -30 %, t2 with the defaults) for 4 s, the
# weights without leakage: with the default leakage (0.003 per period) what the rules learned
# decays within ~0.3 s, so the memory of a 4 s run hardly outlives its end (docs/python.md).
FOUR_SECONDS = "{duration: 4.0, metrics: {transient: 1.0}, fuzzy: {leakage: 0.0}}"


def scenario(text: str = ""):
    base = with_text(load_scenario(MASS_UNDER_30), FOUR_SECONDS)
    return with_text(base, text) if text else base


@pytest.fixture(scope="module")
def cold():
    """4 s from an empty bank: the run whose memory the others load."""
    return simulate(scenario())


@pytest.fixture(scope="module")
def saved(cold, tmp_path_factory) -> Path:
    return cold.memory.save(tmp_path_factory.mktemp("memory") / "mass_under_30.npz")


def test_the_file_round_trip_is_exact(cold, saved):
    memory = cold.memory
    loaded = load_memory(saved)
    assert list(loaded.memories) == ["t2_compensator"]
    for name, values in memory.memories.items():
        assert loaded.memories[name].dtype == np.float64
        assert np.array_equal(loaded.memories[name], values, equal_nan=True)
    assert loaded.header() == json.loads(json.dumps(memory.header()))
    assert loaded.arm == memory.arm and loaded.control_period == memory.control_period
    assert loaded.mismatch(memory) is None
    assert loaded.provenance["time"] == 4.0 and loaded.provenance["controller"] == "t2"
    # the archive holds no pickle: it opens with allow_pickle=False, arrays only
    with np.load(saved, allow_pickle=False) as archive:
        assert sorted(archive.files) == ["header", "memory/t2_compensator"]


def test_loading_writes_every_learned_part_and_starts_the_last_period_fresh(cold, saved):
    built = build_diagram(scenario())
    context = built.diagram.CreateDefaultContext()
    empty = capture_memory(built.diagram, context, scenario_arm(built.scenario, built.plant))
    warm_start(built.scenario, built.diagram, built.plant, context, saved)
    here = capture_memory(built.diagram, context, scenario_arm(built.scenario, built.plant))
    compensator = learning_systems(built.diagram)["t2_compensator"]
    own = compensator.GetMyContextFromRoot(context)
    for part in compensator.learning_parts:
        where = compensator.learning_slice(part)
        expected = (empty if part in FRESH_PARTS else cold.memory).memories["t2_compensator"]
        assert np.array_equal(here.memories["t2_compensator"][where], expected[where]), part
    rules = cold.memory.memories["t2_compensator"][compensator.learning_slice("num_rules")]
    assert rules[0] >= 1  # it learned rules, and the num_rules output says so from t = 0
    assert np.array_equal(compensator.GetOutputPort("num_rules").Eval(own), rules)
    assert np.array_equal(compensator.rule_bank(own).num_rules, rules)


def test_a_warm_start_beats_the_cold_start_over_its_first_4_s(cold, saved):
    warm = simulate(scenario(), initial_memory=saved)
    assert warm.status == cold.status == "ok"
    # Measured: warm / cold RMSE over 0-4 s per joint 0.625, 0.253, 0.328 (cold 1.06e-4,
    # 6.21e-4, 1.74e-4 rad); the run is deterministic, the claim is the strict inequality.
    assert np.all(warm.metrics.rmse < cold.metrics.rmse), (warm.metrics.rmse,
                                                            cold.metrics.rmse)


def test_with_the_defaults_a_warm_start_beats_the_cold_start_on_unmodelled_friction(tmp_path):
    """The defaults (leakage 0.003 per period, forgetting 0.999) learn the residual within a
    fraction of a second, so a warm start has little to win. Where the cold start's
    transient is large against the tracking floor, unmodelled viscous friction, it still wins
    on every joint. Measured over 0-4 s, warm / cold: 0.31, 0.44, 0.39. (On the mass errors
    a warm start wins 2 of 3 joints and loses the third, 0.85-1.34; docs/python.md.)"""
    friction = with_text(load_scenario(ROOT / "diagrams" / "suite" / "viscous_friction.yaml"),
                         "{duration: 4.0, metrics: {transient: 1.0}}")
    first = simulate(friction)
    warm = simulate(friction, initial_memory=first.memory.save(tmp_path / "friction.npz"))
    assert warm.status == first.status == "ok"
    assert np.all(warm.metrics.rmse < first.metrics.rmse), (warm.metrics.rmse,
                                                             first.metrics.rmse)


@pytest.mark.parametrize(("text", "message"), [
    ("{arm: !SerialChainConfig {num_links: 7}, smc: {surface_gain: [5.0], "
     "feedback_gain: [50.0]}, reference: {amplitude: [0.5], angular_frequency: [1.0], "
     "phase: [0.0], offset: [0.0]}}",
     "made for 3 joints, this scenario's arm has 7"),
    ("{arm: !SerialChainConfig {num_links: 3}}",
     "made for the arm paper arm .* this scenario's arm is serial chain"),
    ("{controller: t1}", "holds the memory of t2_compensator \\(type-2\\), this scenario "
     "learns in t1_compensator \\(type-1\\)"),
    ("{fuzzy: {max_rules: 10}}",
     "t2_compensator was configured otherwise: max_rules 40 in the file, 10 here"),
    ("{fuzzy: {leakage: 0.001}}",
     "t2_compensator was configured otherwise: leakage 0 in the file, 0.001 here"),
    ("{fuzzy: {learning_lead: 5.0}}",
     "t2_compensator was configured otherwise: learning_lead .+ in the file, 5(\\.0)? here"),
    ("{control_period: 0.002}",
     "made at a control period of 0.001 s, this scenario's is 0.002 s"),
    ("{controller: smc}", "this scenario's controller has no learned memory"),
])
def test_a_memory_made_for_another_arm_or_configuration_is_refused_by_name(saved, text,
                                                                           message):
    with pytest.raises(MemoryFileError, match=f"^memory file {saved}: {message}") as error:
        simulate(scenario(text), initial_memory=saved)  # refused before the run starts
    assert "\n" not in str(error.value)


def test_a_file_that_is_not_a_memory_is_refused(saved, tmp_path):
    def refused(path: Path, message: str) -> None:
        with pytest.raises(MemoryFileError, match=f"^memory file {path}: {message}"):
            load_memory(path)

    refused(tmp_path / "missing.npz", "not found")
    refused(tmp_path, "not a file")
    (tmp_path / "text.npz").write_text("rules: 5\n")
    refused(tmp_path / "text.npz", "not a sot2-drake memory file")
    np.save(tmp_path / "one.npy", np.zeros(3))
    refused(tmp_path / "one.npy", "not a sot2-drake memory file \\(one NumPy array")
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))
    refused(tmp_path / "other.npz", "not a sot2-drake memory file \\(an .npz archive without")
    np.savez(tmp_path / "pickle.npz", header=np.array([{"format": 1}], dtype=object))
    refused(tmp_path / "pickle.npz", "not a sot2-drake memory file")
    with np.load(saved, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    header = json.loads(str(arrays["header"]))
    np.savez(tmp_path / "future.npz", **{**arrays, "header": np.array(json.dumps(
        {**header, "version": 99}))})
    refused(tmp_path / "future.npz", "format version 99, this sot2-drake reads up to 1")
    del header["arm"]
    np.savez(tmp_path / "no_arm.npz", **{**arrays, "header": np.array(json.dumps(header))})
    refused(tmp_path / "no_arm.npz", "malformed header")


def test_the_cosim_controller_side_loads_a_memory_the_run_saved(cold, saved):
    controller = ControllerSide(scenario(), DrakeLcm("memq://"), log=lambda line: None,
                                initial_memory=saved)
    memory = controller.memory()
    assert memory.mismatch(cold.memory) is None  # the same arm, period and configuration
    compensator = learning_systems(controller.diagram)["t2_compensator"]
    for part in set(compensator.learning_parts) - set(FRESH_PARTS):
        where = compensator.learning_slice(part)
        assert np.array_equal(memory.memories["t2_compensator"][where],
                              cold.memory.memories["t2_compensator"][where]), part


def run_cli(capsys, *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_run_saves_and_loads_the_memory(tmp_path, capsys):
    short = ["--set", "duration=1.0", "--set", "metrics.transient=0.5", "--set",
             "fuzzy.leakage=0.0"]
    path = tmp_path / "learned.npz"
    code, out, err = run_cli(capsys, "run", MASS_UNDER_30, *short, "--save-memory", path,
                             "--json", tmp_path / "cold.json")
    assert code == 0, err
    assert f"wrote {path} (the learned memory of t2_compensator at t = 1 s)" in out
    assert load_memory(path).provenance["time"] == 1.0
    code, out, err = run_cli(capsys, "run", MASS_UNDER_30, *short, "--load-memory", path,
                             "--save-memory", tmp_path / "again.npz", "--json",
                             tmp_path / "warm.json")
    assert code == 0, err
    cold_rmse, warm_rmse = (np.array(json.loads((tmp_path / f"{name}.json").read_text())["rmse"])
                            for name in ("cold", "warm"))
    assert not np.array_equal(cold_rmse, warm_rmse)  # the memory was loaded
    # a bad file, a mismatch and a controller that learns nothing: exit 2, one line each
    for extra, message in (
        (["--load-memory", tmp_path / "missing.npz"], f"memory file {tmp_path}/missing.npz: "
                                                      "not found"),
        (["--load-memory", path, "--controller", "t1"], "this scenario learns in "
                                                        "t1_compensator"),
        (["--save-memory", tmp_path / "smc.npz", "--controller", "smc"],
         "--save-memory: controller smc has no learned memory"),
    ):
        code, out, err = run_cli(capsys, "run", MASS_UNDER_30, *short, *extra)
        assert code == 2 and out == "" and err.count("\n") == 1, (code, out, err)
        assert err.startswith("sot2-drake: error: ") and message in err, err
    assert not (tmp_path / "smc.npz").exists()


def test_cosim_saves_and_loads_the_memory_in_process(saved, tmp_path, capsys):
    short = ["--lcm", "memq://", "--set", "duration=0.5", "--set", "metrics.transient=0.25",
             "--set", "fuzzy.leakage=0.0"]
    path = tmp_path / "cosim.npz"
    code, out, err = run_cli(capsys, "cosim", MASS_UNDER_30, *short, "--load-memory", saved,
                             "--save-memory", path)
    assert code == 0, err
    assert f"wrote {path}" in out
    memory = load_memory(path)
    assert memory.mismatch(load_memory(saved)) is None  # the run's and the cosim's agree
    assert memory.provenance["time"] == pytest.approx(0.5)
    code, out, err = run_cli(capsys, "cosim", MASS_UNDER_30, *short, "--controller", "t1",
                             "--load-memory", path)  # refused before the processes start
    assert code == 2 and "this scenario learns in t1_compensator" in err and out == ""
    # the two-process run hands both files to the controller process
    options = CosimOptions(load_memory=str(saved), save_memory=str(path))
    command = _child_command("controller", scenario(), options, tmp_path / "report.json")
    assert command[-4:] == ["--load-memory", str(saved), "--save-memory", str(path)]
    assert "--load-memory" not in _child_command("arm", scenario(), options, tmp_path / "a")
