"""Tests for sot2_drake.systems.robots: the real arms of example-robot-data (extra ``robots``)."""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pydrake")
if importlib.util.find_spec("cmeel") is None:  # the extra `robots` (in `test`) brings it
    pytest.skip("example-robot-data is not installed", allow_module_level=True)

from pydrake.multibody.parsing import Parser  # noqa: E402
from pydrake.multibody.plant import MultibodyPlant  # noqa: E402

from sot2_drake import cli  # noqa: E402
from sot2_drake.core.checks import ScenarioError  # noqa: E402
from sot2_drake.core.metrics import saturated_fraction  # noqa: E402
from sot2_drake.scenario.schema import load_scenario, scenario_from_text, with_overrides  # noqa: E402,E501
from sot2_drake.scenario.wiring import simulate  # noqa: E402
from sot2_drake.systems import robots  # noqa: E402
from sot2_drake.systems.arm import ArmError, make_arm_plant  # noqa: E402
from sot2_drake.systems.baselines import nominal_inertias  # noqa: E402

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams" / "robots"

EXPECTED = {  # DOF and the URDF's effort limits (N·m), joint order base to tip
    "ur5": [150, 150, 150, 28, 28, 28],
    "panda": [87, 87, 87, 87, 12, 12, 12],
    "xarm7": [50, 50, 30, 30, 30, 20, 20],
    "kinova": [40, 80, 40, 20, 20, 20],
    "z1": [30, 60, 30, 30, 30, 30],
}


def _urdf_limits(name: str) -> dict[str, dict[str, float]]:
    """The <limit> of each joint, read here with ElementTree (independently of the loader)."""
    root = ElementTree.parse(robots.urdf_path(name)).getroot()
    return {j.get("name"): {k: float(v) for k, v in j.find("limit").attrib.items()}
            for j in root.iter("joint") if j.find("limit") is not None}


@pytest.mark.parametrize("name", list(EXPECTED))
def test_each_arm_loads_welded_fully_actuated_with_the_urdf_limits(name):
    plant = make_arm_plant(robots.Robot(name))  # validate_serial_arm: serial, fully actuated
    info = robots.robot_info(name)
    n = len(EXPECTED[name])
    assert plant.num_positions() == plant.num_velocities() == n  # welded: no quaternion base
    assert plant.num_actuators() == n
    np.testing.assert_array_equal(info.effort_limits, EXPECTED[name])
    limits = _urdf_limits(name)
    for i, joint in enumerate(info.joint_names):
        assert limits[joint]["effort"] == info.effort_limits[i]
        assert limits[joint]["lower"] == pytest.approx(info.position_lower[i], abs=1e-12)
        assert limits[joint]["upper"] == pytest.approx(info.position_upper[i], abs=1e-12)
        assert limits[joint]["velocity"] == pytest.approx(info.velocity_limits[i], abs=1e-12)
    np.testing.assert_array_equal(info.rotor_inertias, 0.0)  # none of the URDFs gives one
    # the joints in the order base → tip: each joint's parent is the previous joint's child
    joints = [plant.GetJointByName(j) for j in info.joint_names]
    for parent, child in zip(joints, joints[1:], strict=False):
        assert child.velocity_start() == parent.velocity_start() + 1


def _direct_plant(name: str) -> MultibodyPlant:
    """The URDF parsed as it is, its root welded to the world when it has no world link: an
    independent model (finger/gripper joints still free, damping and collisions kept)."""
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().Add(robots.PACKAGE, str(robots.data_root()))
    (instance,) = parser.AddModels(str(robots.urdf_path(name)))
    jointed = {int(plant.get_joint(i).child_body().index()) for i in plant.GetJointIndices()}
    roots = [b for b in plant.GetBodyIndices(instance) if int(b) not in jointed]
    if roots:
        plant.WeldFrames(plant.world_frame(), plant.get_body(roots[0]).body_frame())
    plant.Finalize()
    return plant


@pytest.mark.parametrize("name", list(EXPECTED))
def test_inverse_dynamics_equal_a_plant_parsed_directly_from_the_urdf(name):
    """With the gripper at rest at 0 (v = v̇ = 0) the free fingers are rigid, so the arm rows
    of the direct plant's inverse dynamics are ours; the mass matrix is symmetric positive
    definite and G = −∂V/∂q (central differences of the potential energy)."""
    ours, direct = make_arm_plant(robots.Robot(name)), _direct_plant(name)
    info = robots.robot_info(name)
    c_ours, c_direct = ours.CreateDefaultContext(), direct.CreateDefaultContext()
    index = [direct.GetJointByName(j).velocity_start() for j in info.joint_names]
    rng = np.random.default_rng(3)
    n = len(index)
    for _ in range(3):
        q, v, a = rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)
        ours.SetPositions(c_ours, q)
        ours.SetVelocities(c_ours, v)
        q_d = direct.GetPositions(c_direct) * 0.0
        q_d[index] = q  # nq = nv for the direct plant too (welded, 1-DOF joints)
        v_d, a_d = np.zeros(direct.num_velocities()), np.zeros(direct.num_velocities())
        v_d[index], a_d[index] = v, a
        direct.SetPositions(c_direct, q_d)
        direct.SetVelocities(c_direct, v_d)
        tau = ours.CalcInverseDynamics(c_ours, a, _forces(ours))
        tau_direct = direct.CalcInverseDynamics(c_direct, a_d, _forces(direct))[index]
        np.testing.assert_allclose(tau, tau_direct, rtol=0, atol=1e-9)
        H = ours.CalcMassMatrix(c_ours)
        np.testing.assert_allclose(H, H.T, atol=1e-12)
        assert np.linalg.eigvalsh(H).min() > 0.0
        G = ours.CalcGravityGeneralizedForces(c_ours)
        dV = np.zeros(n)
        for k in range(n):
            step = np.zeros(n)
            step[k] = 1e-6
            ours.SetPositions(c_ours, q + step)
            up = ours.CalcPotentialEnergy(c_ours)
            ours.SetPositions(c_ours, q - step)
            dV[k] = (up - ours.CalcPotentialEnergy(c_ours)) / 2e-6
        np.testing.assert_allclose(G, -dV, atol=1e-6)  # observed ≲ 1e-8


def _forces(plant):
    from pydrake.multibody.tree import MultibodyForces

    return MultibodyForces(plant)


def test_unknown_robot_names_the_known_ones_and_exits_2(tmp_path, capsys):
    with pytest.raises(ArmError, match="unknown robot 'ur6'; expected one of ur5, panda"):
        robots.Robot("ur6")
    path = tmp_path / "bad.yaml"
    path.write_text("arm: !RobotConfig {name: ur6}\nduration: 1.0\nmetrics: {transient: 0.5}\n")
    assert cli.main(["run", str(path)]) == 2
    assert "unknown robot 'ur6'; expected one of ur5, panda, xarm7, kinova, z1" in (
        capsys.readouterr().err)


def test_missing_package_says_how_to_install(monkeypatch):
    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(robots.importlib.metadata, "distribution", missing)
    with pytest.raises(ArmError, match=r"pip install 'sot2-drake\[robots\]'"):
        make_arm_plant(robots.Robot("ur5"))


def test_feedback_bandwidth_sets_P_from_the_model_inertia_and_is_validated():
    from sot2_drake.scenario.controller_config import resolve_feedback_gain

    scenario = load_scenario(DIAGRAMS / "panda.yaml")
    model = scenario.controller_model.model(scenario.arm.recipe(DIAGRAMS))
    resolved = resolve_feedback_gain(scenario.smc, model)
    plant, context = model.plant_and_context()
    np.testing.assert_allclose(resolved.feedback_gain, 50.0 * nominal_inertias(plant, context))
    assert resolved.feedback_bandwidth == 0.0
    with pytest.raises(ScenarioError, match="smc.feedback_bandwidth must be finite and >= 0"):
        scenario_from_text("smc: {feedback_bandwidth: -1.0}")


def test_saturated_fraction_counts_samples_at_the_limit():
    torque = np.array([[0.0, 5.0, -10.0, 12.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(saturated_fraction(torque, np.array([10.0, np.inf])),
                                  [0.5, 0.0])


def test_a_run_reports_the_time_at_the_effort_limit():
    """Panda under 3 g: holding joint 2 needs more than its 87 N·m, so it saturates."""
    scenario = load_scenario(DIAGRAMS / "panda.yaml")
    scenario = with_overrides(scenario, controller="smc", duration=0.3, transient=0.1)
    scenario.arm.gravity = 30.0
    scenario.metrics.divergence_bound = np.inf
    result = simulate(scenario)
    saturated = result.summary()["saturated_fraction"]
    assert len(saturated) == 7 and saturated[1] > 0.5  # observed 1.0 on joint 2


# RMSE after a 0.5 s transient of a 1.5 s run, seed 0: each bound ~1.5x the observed mean.
BOUNDS = {  # name: (smc, t2) bounds on the mean over joints, rad
    "ur5": (6.5e-3, 3.6e-5),  # observed smc 4.2e-3, t2 2.38e-5
    "panda": (4.6e-3, 3.4e-5),  # observed 3.07e-3, 2.23e-5 (Franka's rotor inertias)
    "xarm7": (1e-2, 4.3e-5),  # observed 6.7e-3, 2.85e-5
    "kinova": (7e-4, 9e-6),  # observed 4.6e-4, 5.97e-6 (rotor inertias 4 and 2 kg·m²)
    "z1": (1.25e-2, 4.2e-5),  # observed 8.2e-3, 2.79e-5
}


@pytest.mark.parametrize("name", list(BOUNDS))
def test_short_closed_loop_smc_and_t2_track_each_arm(name):
    scenario = load_scenario(DIAGRAMS / f"{name}.yaml")
    for controller, bound in zip(("smc", "t2"), BOUNDS[name], strict=True):
        run = with_overrides(scenario, controller=controller, duration=1.5, transient=0.5)
        result = simulate(run)
        assert not result.diverged, result.message
        rmse = result.metrics.rmse_after_transient
        assert np.all(np.isfinite(rmse)) and rmse.mean() < bound, (controller, rmse.mean())


def test_the_scenarios_set_the_documented_rotor_inertia_of_each_arm():
    """Each arm's scenarios (diagrams/robots and its suite) set RobotSpec.rotor_inertia, each
    value has its source, and the plant has it on every actuator (added to diag H exactly)."""
    for name, spec in robots.ROBOTS.items():
        assert len(spec.rotor_inertia) == len(EXPECTED[name]) and spec.rotor_inertia_source
        paths = [DIAGRAMS / f"{name}.yaml", *sorted((DIAGRAMS / "suite").glob(f"{name}_*.yaml"))]
        for path in paths:
            recipe = load_scenario(path).arm.recipe(DIAGRAMS)
            n = len(spec.rotor_inertia)
            values = np.broadcast_to(np.array(recipe.rotor_inertia, dtype=float), (n,))
            np.testing.assert_array_equal(values, spec.rotor_inertia, err_msg=str(path))
    bare, geared = (make_arm_plant(robots.Robot("panda", rotor_inertia=r))
                    for r in ((), robots.ROBOTS["panda"].rotor_inertia))
    H0, H1 = (p.CalcMassMatrix(p.CreateDefaultContext()) for p in (bare, geared))
    np.testing.assert_allclose(H1 - H0, np.diag(robots.ROBOTS["panda"].rotor_inertia),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_t2_beats_smc_after_the_transient_over_3_seeds(name):
    """Each arm's scenario (disturbances at 2 % of its effort limits), 3 s runs, transient 1 s:
    for every seed t2's RMSE is far below smc's on every joint."""
    scenario = load_scenario(DIAGRAMS / f"{name}.yaml")
    for seed in range(3):
        rmse = {}
        for controller in ("smc", "t2"):
            run = with_overrides(scenario, controller=controller, seed=seed, duration=3.0,
                                 transient=1.0)
            result = simulate(run)
            assert not result.diverged, result.message
            rmse[controller] = result.metrics.rmse_after_transient
        ratio = rmse["t2"] / rmse["smc"]
        assert np.all(ratio < 0.05), (seed, ratio)  # observed at most 0.021 (ur5), 0.018 (panda)
        assert rmse["t2"].mean() < 0.01 * rmse["smc"].mean(), seed  # observed 0.0050, 0.0051


def test_cosim_of_a_real_arm_exchanges_its_joint_count():
    """The arm side publishes the Panda's 7 joints and the controller answers 7 torques."""
    from drake import lcmt_iiwa_command, lcmt_iiwa_status
    from pydrake.lcm import DrakeLcm

    from sot2_drake.deploy.cosim import run_in_process
    from sot2_drake.deploy.messages import COMMAND_CHANNEL, STATUS_CHANNEL

    scenario = with_overrides(load_scenario(DIAGRAMS / "panda.yaml"), controller="smc",
                              duration=0.2, transient=0.1)
    lcm = DrakeLcm("memq://")
    joints, torques = [], []
    lcm.Subscribe(STATUS_CHANNEL, lambda data: joints.append(
        lcmt_iiwa_status.decode(data).num_joints))
    lcm.Subscribe(COMMAND_CHANNEL, lambda data: torques.append(
        lcmt_iiwa_command.decode(data).num_torques))
    result = run_in_process(scenario, lcm=lcm)
    # one status per 1 ms period (and one empty status before the arm's first sample)
    assert joints.count(7) >= 190 and set(joints) <= {0, 7} and joints.count(0) <= 1
    assert len(torques) >= 190 and set(torques) == {7}
    assert len(result.summary["rmse"]) == 7 and np.all(np.isfinite(result.summary["rmse"]))
