"""What only the simulated arm has (tip payload, viscous friction) and the logged residual of
the controllers' model, checked against plants built independently and closed forms."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

from sot2_drake.core.checks import ScenarioError
from sot2_drake.core.paper_model import PaperArmParameters
from sot2_drake.scenario.plant_side import run_segments
from sot2_drake.scenario.schema import scenario_from_text
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.arm import (
    PaperArm,
    make_arm_plant,
    paper_arm_plant,
    serial_arm_urdf,
    serial_chain_links,
    serial_chain_plant,
)
from sot2_drake.systems.plant_uncertainty import PAYLOAD_BODY, payload_body

PAYLOAD = 5.0
STATES = np.random.default_rng(7).normal(scale=1.5, size=(5, 6))


def terms(plant, context, x):
    """M(q), C(q,q̇)q̇ and τ_g(q) of ``plant`` with the parameters of ``context`` at ``x``."""
    copy = plant.CreateDefaultContext()
    copy.SetTimeStateAndParametersFrom(context)
    context = copy
    plant.SetPositionsAndVelocities(context, x)
    return (plant.CalcMassMatrix(context), plant.CalcBiasTerm(context),
            plant.CalcGravityGeneralizedForces(context))


def assert_same_dynamics(plant_a, context_a, plant_b, context_b, states=STATES, atol=1e-9):
    for x in states:
        for a, b in zip(terms(plant_a, context_a, x), terms(plant_b, context_b, x), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=atol)


def paper_arm_with_tip_mass(mass: float):
    """The paper arm with ``mass`` at the end of link 3, built without a payload body: link 3's
    spatial inertia is replaced by that of its two point masses (m3 at c3, mass at L3)."""
    plant = paper_arm_plant()
    context = plant.CreateDefaultContext()
    p = PaperArmParameters()
    m3, c3, length = p.link_masses[2], p.centroid_distances[2], p.link_lengths[2]
    total = m3 + mass
    about_origin = m3 * c3**2 + mass * length**2  # about y and z; 0 about x (points on x)
    plant.GetBodyByName("link3").SetSpatialInertiaInBodyFrame(context, SpatialInertia(
        total, [(m3 * c3 + mass * length) / total, 0.0, 0.0],
        UnitInertia(0.0, about_origin / total, about_origin / total)))
    return plant, context


def inverse_dynamics(plant, context, x, a):
    """M q̈ + C q̇ − τ_g at (x, a), from the mass matrix and bias term (not Drake's ID)."""
    M, Cv, tau_g = terms(plant, context, x)
    return M @ a + Cv - tau_g


def rows(plant, context, states, accelerations):
    return np.array([inverse_dynamics(plant, context, x, a)
                     for x, a in zip(states.T, accelerations.T, strict=True)]).T


# --------------------------------------------------------------------------------------------
# The payload


def start(built):
    simulator = Simulator(built.diagram)
    ApplySimulatorConfig(built.scenario.simulator, simulator)
    context = simulator.get_mutable_context()
    built.plant.SetPositionsAndVelocities(
        built.plant.GetMyMutableContextFromRoot(context), built.initial_state())
    simulator.Initialize()
    return simulator, context


def test_payload_switches_on_at_t_on_in_the_simulated_plant_only():
    built = build_diagram(scenario_from_text(
        f"duration: 1.0\nmetrics: {{transient: 0.5}}\n"
        f"plant_uncertainty: {{payload: {{mass: {PAYLOAD}, t_on: 0.5}}}}\n"))
    plant = built.plant
    segments = run_segments(built.switches, 1.0)
    assert [until for until, _ in segments] == [0.5, 1.0] and segments[-1][1] is None
    simulator, context = start(built)
    bare = paper_arm_plant()
    loaded, loaded_context = paper_arm_with_tip_mass(PAYLOAD)

    simulator.AdvanceTo(0.25)
    plant_context = plant.GetMyContextFromRoot(context)
    assert payload_body(plant).get_mass(plant_context) == 0.0
    assert_same_dynamics(plant, plant_context, bare, bare.CreateDefaultContext())  # observed 0
    simulator.AdvanceTo(segments[0][0])
    segments[0][1](context)
    simulator.AdvanceTo(0.75)
    assert payload_body(plant).get_mass(plant_context) == PAYLOAD
    assert_same_dynamics(plant, plant_context, loaded, loaded_context)  # observed 5.7e-14

    # The controller's model plant is the bare arm: no payload body, the same dynamics.
    model = built.diagram.GetSubsystemByName("smc")._model
    assert payload_body(model.plant) is None
    assert_same_dynamics(model.plant, model.context, bare, bare.CreateDefaultContext())


def test_payload_from_the_start_equals_a_chain_whose_last_link_carries_the_mass():
    # A massless last link plus a 4 kg tip payload is the chain whose last link has 4 kg at
    # centroid = length; the default place of the payload is the last link's end.
    chain = ("arm: !SerialChainConfig {num_links: 3, mass: [2.0, 1.5, 0.0], length: [0.4, 0.3, "
             "0.25], centroid: [0.2], coulomb_friction: [0.0]}\n")
    built = build_diagram(scenario_from_text(
        chain + "plant_uncertainty: {payload: {mass: 4.0}}\nduration: 1.0\n"
        "metrics: {transient: 0.5}\n"))
    assert built.switches == []
    reference = serial_chain_plant(3, mass=[2.0, 1.5, 4.0], length=[0.4, 0.3, 0.25],
                                   centroid=[0.2, 0.2, 0.25])
    assert_same_dynamics(built.plant, built.plant.CreateDefaultContext(),
                         reference, reference.CreateDefaultContext())  # observed 8.9e-16


def test_arm_file_payload_sits_at_the_given_offset_in_the_last_body(tmp_path):
    links = serial_chain_links(3, mass=[2.0, 1.5, 1.0], length=0.3)
    path = tmp_path / "arm.urdf"
    path.write_text(serial_arm_urdf(links))
    scenario = scenario_from_text(
        f"arm: !ArmFileConfig {{path: {path}}}\nduration: 1.0\nmetrics: {{transient: 0.5}}\n"
        "plant_uncertainty: {payload: {mass: 2.5, offset: [0.3, 0.0, 0.0]}}\n")
    built = build_diagram(scenario)
    assert built.plant.GetBodyByName(PAYLOAD_BODY) is not None
    chain = scenario_from_text(
        "arm: !SerialChainConfig {num_links: 3, mass: [2.0, 1.5, 1.0], length: [0.3], "
        "coulomb_friction: [0.0]}\nduration: 1.0\nmetrics: {transient: 0.5}\n"
        "plant_uncertainty: {payload: {mass: 2.5}}\n")
    other = build_diagram(chain).plant
    assert_same_dynamics(built.plant, built.plant.CreateDefaultContext(),
                         other, other.CreateDefaultContext())  # observed 0


def test_nothing_is_added_unless_asked():
    built = build_diagram(scenario_from_text("duration: 1.0\nmetrics: {transient: 0.5}\n"))
    names = {system.get_name() for system in built.diagram.GetSystems()}
    assert not names & {"viscous_friction", "model_residual"}
    assert payload_body(built.plant) is None and built.switches == []
    assert built.plant.num_bodies() == make_arm_plant(PaperArm()).num_bodies()


# --------------------------------------------------------------------------------------------
# Viscous friction


def test_viscous_friction_decelerates_a_coasting_joint_exponentially():
    # One vertical-axis link, no Coulomb friction, no torque (an outage for the whole run):
    # I q̈ = −b q̇ with I = m c² + rotor = 0.68, b = 0.34, so q̇ = e^{−t/2}, q = 2(1 − e^{−t/2}).
    result = simulate(scenario_from_text(
        "arm: !SerialChainConfig {num_links: 1, axes: [z], mass: [2.0], centroid: [0.3], "
        "rotor_inertia: [0.5], coulomb_friction: [0.0]}\n"
        "initial_state: {on_reference: false, positions: [0.0], velocities: [1.0]}\n"
        "plant_uncertainty: {viscous_friction: [0.34]}\n"
        "disturbances: {outage_until: 10.0}\nduration: 2.0\nmetrics: {transient: 1.0}\n"))
    times, state = result.logs["state"]
    np.testing.assert_allclose(state[1], np.exp(-times / 2), rtol=0, atol=1e-9)  # obs. 1.9e-12
    np.testing.assert_allclose(state[0], 2 * (1 - np.exp(-times / 2)), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(result.logs["viscous_friction"][1], -0.34 * state[1:])


def test_viscous_friction_adds_minus_b_qdot_to_the_plant_dynamics():
    b = np.array([1.0, 2.0, 3.0])
    text = "duration: 1.0\nmetrics: {transient: 0.5}\n"
    with_b = build_diagram(scenario_from_text(
        text + "plant_uncertainty: {viscous_friction: [1.0, 2.0, 3.0]}\n"))
    without = build_diagram(scenario_from_text(text))
    for x in STATES:
        accelerations = []
        for built in (with_b, without):
            context = built.diagram.CreateDefaultContext()
            plant_context = built.plant.GetMyMutableContextFromRoot(context)
            built.plant.SetPositionsAndVelocities(plant_context, x)
            accelerations.append(
                built.plant.get_generalized_acceleration_output_port().Eval(plant_context))
        M = terms(paper_arm_plant(), paper_arm_plant().CreateDefaultContext(), x)[0]
        np.testing.assert_allclose(M @ (accelerations[0] - accelerations[1]), -b * x[3:],
                                   rtol=0, atol=1e-9)  # observed 7.8e-14


# --------------------------------------------------------------------------------------------
# The logged model residual

LOGGED = "duration: 1.0\nmetrics: {transient: 0.5}\nlogging: {model_residual: true}\n"


def logged(result):
    _, x = result.logs["state"]
    _, a = result.logs["acceleration"]
    times, r = result.logs["model_residual"]
    return times, x, a, r


def test_exact_model_without_disturbances_has_zero_residual():
    times, x, a, r = logged(simulate(scenario_from_text(LOGGED)))
    assert np.max(np.abs(r)) < 1e-9  # observed 2.3e-13 N·m (torques ~ 600 N·m)
    assert np.max(np.abs(a)) > 0.5  # the arm does accelerate


def test_mass_scale_residual_is_the_two_plants_difference():
    times, x, a, r = logged(simulate(scenario_from_text(
        LOGGED + "controller_model: {mass_scale: 0.7}\n")))
    true = paper_arm_plant()
    params = PaperArmParameters()
    model = paper_arm_plant(params=dataclasses.replace(
        params, link_masses=[0.7 * m for m in params.link_masses]))
    expected = rows(true, true.CreateDefaultContext(), x, a) - rows(
        model, model.CreateDefaultContext(), x, a)
    np.testing.assert_allclose(r, expected, rtol=0, atol=1e-9)  # observed 2.3e-13
    assert np.max(np.abs(r)) > 70.0  # observed 146 N·m


def test_residual_includes_the_payload_from_t_on():
    times, x, a, r = logged(simulate(scenario_from_text(
        LOGGED + f"plant_uncertainty: {{payload: {{mass: {PAYLOAD}, t_on: 0.5}}}}\n")))
    before = times <= 0.5  # the sample at t_on is logged before the pick-up
    assert np.max(np.abs(r[:, before])) < 1e-9  # observed 2.3e-13
    bare = paper_arm_plant()
    loaded, loaded_context = paper_arm_with_tip_mass(PAYLOAD)
    after = ~before
    expected = rows(loaded, loaded_context, x[:, after], a[:, after]) - rows(
        bare, bare.CreateDefaultContext(), x[:, after], a[:, after])
    np.testing.assert_allclose(r[:, after], expected, rtol=0, atol=1e-9)  # observed 1.7e-13
    assert np.max(np.abs(r[1:, after])) > 20.0  # the 5 kg at the tip loads joints 2 and 3


def test_residual_is_the_actuation_minus_the_model_terms():
    # Everything at once: a lighter model, a payload picked up at 0.5 s, viscous friction and
    # base jitter. By the plant's dynamics, ID(q, q̇, q̈) − τ_app = B u, so the residual is the
    # torque that reaches the actuation minus the model's H q̈ + C q̇ + G + λ sgn q̇.
    result = simulate(scenario_from_text(
        LOGGED + "controller_model: {mass_scale: 0.7}\n"
        f"plant_uncertainty: {{payload: {{mass: {PAYLOAD}, t_on: 0.5}}, "
        "viscous_friction: [1.0, 2.0, 3.0]}\n"
        "disturbances: {base_jitter: {enabled: true}}\n"))
    times, x, a, r = logged(result)
    _, actuation = result.logs["actuation"]  # the paper arm: actuator order = joint order
    params = PaperArmParameters()
    model = paper_arm_plant(params=dataclasses.replace(
        params, link_masses=[0.7 * m for m in params.link_masses]))
    model_terms = rows(model, model.CreateDefaultContext(), x, a) + 5.0 * np.sign(x[3:])
    np.testing.assert_allclose(r, actuation - model_terms, rtol=0, atol=1e-9)  # obs. 2.3e-13
    assert np.max(np.abs(r)) > 80.0  # observed 196 N·m


# --------------------------------------------------------------------------------------------
# Co-simulation and scenario errors


def test_cosim_picks_the_payload_up_like_the_single_diagram(tmp_path):
    from sot2_drake.deploy.cosim import run_in_process

    # As tests/test_cosim.py's lockstep test: the co-simulated loop is build_diagram's loop
    # with one more period of command delay; here the payload comes on between two periods.
    text = """
arm: !PaperArmConfig {coulomb_friction: [0.0, 0.0, 0.0]}
initial_state: {on_reference: false, positions: [0.3, -0.2, 0.4]}
duration: 1.0
metrics: {transient: 0.8}
disturbances: {outage_until: 0.2, command_delay_periods: %d}
plant_uncertainty: {payload: {mass: 20.0, t_on: 0.6005}}
"""
    source = str(tmp_path / "payload.yaml")
    single = simulate(scenario_from_text(text % 1, source))
    cosim = run_in_process(scenario_from_text(text % 0, source))
    times, state = cosim.logs["state"]
    np.testing.assert_array_equal(times, single.logs["state"][0])
    np.testing.assert_allclose(state, single.logs["state"][1], rtol=0, atol=1e-8)  # obs. 1.2e-11
    without = simulate(scenario_from_text((text % 1).replace("mass: 20.0", "mass: 0.0"), source))
    assert np.max(np.abs(without.logs["state"][1] - state)) > 1e-3


@pytest.mark.parametrize(
    "block, message",
    [
        ("{payload: {mass: -1.0}}", "plant_uncertainty: payload.mass must be finite and >= 0"),
        ("{payload: {mass: 1.0, t_on: -0.5}}", "plant_uncertainty: payload.t_on must be"),
        ("{payload: {mass: 1.0, offset: [0.1, 0.2]}}", "payload.offset must be [x, y, z]"),
        ("{viscous_friction: [-1.0]}", "plant_uncertainty: viscous_friction must be"),
        ("{payload: {weight: 1.0}}", "plant_uncertainty.payload.weight: unknown key"),
    ],
)
def test_bad_plant_uncertainty_is_a_scenario_error_naming_the_field(block, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[")):
        scenario_from_text(f"plant_uncertainty: {block}\n", "bad.yaml")


def test_viscous_friction_of_the_wrong_size_names_the_block():
    scenario = scenario_from_text("plant_uncertainty: {viscous_friction: [1.0, 2.0]}\n")
    with pytest.raises(ScenarioError, match="plant_uncertainty: viscous_friction has 2 entries"):
        build_diagram(scenario)
