"""The sliding-mode controller: its torque law against the closed form, and closed-loop runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sot2_drake.systems.controllers as controllers
from sot2_drake.core import paper_model as pm
from sot2_drake.scenario.schema import load_scenario, scenario_from_text
from sot2_drake.scenario.wiring import simulate
from sot2_drake.systems.arm import (
    SerialChain,
    make_arm_plant,
    paper_arm_plant,
    serial_arm_urdf,
    serial_chain_links,
)
from sot2_drake.systems.smc import (
    ArmModel,
    SlidingModeController,
    SlidingModeControllerDiagram,
    SlidingModeControllerReference,
    make_sliding_mode_controller,
)

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


def make_smc(mass_scale: float = 1.0) -> SlidingModeController:
    model = ArmModel(paper_arm_plant(), coulomb_friction=5.0, mass_scale=mass_scale)
    return SlidingModeController(model, surface_gain=[4.0, 5.0, 6.0], feedback_gain=[40, 50, 60],
                                 period=0.001)


def closed_form_torque(x, x_d, a_d, lam, P, params=pm.DEFAULT_PARAMETERS):
    q, v = x[:3], x[3:]
    e, e_dot = x_d[:3] - q, x_d[3:] - v
    s = lam * e + e_dot
    v_r = x_d[3:] + lam * e
    a_r = a_d + lam * e_dot
    H = pm.mass_matrix(q, params)
    C = pm.coriolis_matrix(q, v, params)
    return H @ a_r + C @ v_r + pm.gravity_vector(q, params) + pm.friction_torque(v, params) + P * s


def law_bound(model: ArmModel, x, x_d, a_d, lam, P) -> tuple[np.ndarray, np.ndarray]:
    """Round-off bounds (tests/roundoff.py) of τ = H q̈_r + C q̇_r + G + F + P s and of s
    evaluated two ways: τ's n = 32 per body of the chain (recursive Newton-Euler, as in
    tests/test_inverse_dynamics_kernel.py) + 32 (a closed form's or the law's own sums), on
    the scale of the terms summed, |H|·|q̈_r| + max|H|·‖q̇‖·‖q̇_r‖ + |G| + |F| + P|s|; s on
    Λ(|q_d| + |q|) + |q̇_d| + |q̇|: as a row of products Λq_d − Λq + q̇_d − q̇ at most 7
    roundings, as Λe + ė 4, 11 units u = eps/2 in all, within 8 eps."""
    from roundoff import EPS

    n = model.num_joints
    q, v, q_d, v_d = x[:n], x[n:], x_d[:n], x_d[n:]
    e, e_dot = q_d - q, v_d - v
    s_scale = lam * (np.abs(q_d) + np.abs(q)) + np.abs(v_d) + np.abs(v)
    context = model.context.Clone()
    model.plant.SetPositions(context, q)
    inertia = np.abs(model.plant.CalcMassMatrix(context))
    terms = (inertia @ (np.abs(a_d) + lam * (np.abs(v_d) + np.abs(v)))
             + inertia.max() * np.linalg.norm(v) * np.linalg.norm(v_d + lam * e)
             + np.abs(model.plant.CalcGravityGeneralizedForces(context))
             + np.abs(model.coulomb_friction) + np.abs(model.viscous_friction * v)
             + P * np.abs(lam * e + e_dot))
    return (32 * model.plant.num_bodies() + 32) * EPS * terms, 8 * EPS * s_scale


def test_torque_law_matches_the_closed_form_with_the_christoffel_term():
    smc = make_smc()
    rng = np.random.default_rng(7)
    lam, P = np.array([4.0, 5.0, 6.0]), np.array([40.0, 50.0, 60.0])
    for _ in range(100):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3)])
        x_d = np.concatenate([rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3)])
        a_d = rng.uniform(-3, 3, 3)
        expected = closed_form_torque(x, x_d, a_d, lam, P)
        # the law on arrays (Drake's terms) and the compiled controller's update
        from roundoff import within

        bound, s_bound = law_bound(smc.model, x, x_d, a_d, lam, P)
        for torque, s in (smc.compute(x, x_d, a_d), sampled(smc, x, x_d, a_d)):
            within(torque, expected, bound, "torque")
            within(s, lam * (x_d[:3] - x[:3]) + x_d[3:] - x[3:], s_bound, "s")


def test_the_models_inverse_dynamics_is_the_closed_form():
    """ArmModel.inverse_dynamics (the composite learning's model torque) equals the paper's
    H(q) q̈ + C(q,q̇) q̇ + G(q) + F(q̇) of the closed form, with the model's mass scale too."""
    rng = np.random.default_rng(9)
    for scale in (1.0, 0.7):
        model = ArmModel(paper_arm_plant(), coulomb_friction=5.0, mass_scale=scale)
        for _ in range(50):
            q, v, a = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3), rng.uniform(-5, 5, 3)
            H, Cv, G = model.terms(q, v, v)
            expected = H @ a + Cv + G + model.friction(v)
            from roundoff import within  # q̈_r = a, q̇_r = q̇: the law's terms with P s = 0

            bound, _ = law_bound(model, np.concatenate([q, v]), np.concatenate([q, v]), a, 0.0,
                                 0.0)
            within(model.inverse_dynamics(q, v, a), expected, bound, "terms")
            if scale == 1.0:
                closed = (pm.mass_matrix(q) @ a + pm.coriolis_matrix(q, v) @ v
                          + pm.gravity_vector(q) + pm.friction_torque(v))
                within(model.inverse_dynamics(q, v, a), closed, bound, "closed form")


def test_the_christoffel_term_is_not_the_plain_coriolis_product():
    """C(q,q̇)q̇_r differs from C(q,q̇)q̇ when q̇_r ≠ q̇: the test above would catch the swap."""
    q, v, v_r = np.array([0.1, 0.4, -0.3]), np.array([1.0, -2.0, 0.5]), np.array([0.2, 1.0, -1.0])
    C = pm.coriolis_matrix(q, v)
    assert np.linalg.norm(C @ v_r - C @ v) > 1.0


def test_model_mass_scale_scales_the_model():
    heavy = make_smc(mass_scale=1.1)
    params = pm.DEFAULT_PARAMETERS.scaled(1.1)
    x = np.array([0.3, 0.2, -0.4, 0.5, -0.2, 0.1])
    x_d = np.array([0.35, 0.1, -0.3, 0.4, 0.0, 0.2])
    a_d = np.array([0.2, -0.1, 0.3])
    torque, _ = heavy.compute(x, x_d, a_d)
    lam, P = np.array([4.0, 5, 6]), np.array([40.0, 50, 60])
    expected = closed_form_torque(x, x_d, a_d, lam, P, params)
    from roundoff import within

    within(torque, expected, law_bound(heavy.model, x, x_d, a_d, lam, P)[0], "torque")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"surface_gain": [5.0, 5.0]}, "surface_gain (Λ) has 2 entries; expected 1 or 3"),
        ({"surface_gain": [-1.0]}, "surface_gain (Λ) must be > 0"),
        ({"feedback_gain": [float("nan")]}, "feedback_gain (P) must be finite"),
        ({"period": 0.0}, "control_period must be finite and > 0"),
        ({"period": -1e-3}, "control_period must be finite and > 0"),
    ],
)
def test_bad_gains_are_rejected_with_their_name(kwargs, message):
    arguments = {"surface_gain": 5.0, "feedback_gain": 50.0, "period": 1e-3, **kwargs}
    with pytest.raises(ValueError) as error:
        SlidingModeController(ArmModel(paper_arm_plant()), **arguments)
    assert message in str(error.value)


def sampled(system, x, x_d, a_d) -> tuple[np.ndarray, np.ndarray]:
    """τ and s one periodic update of ``system`` (alone, its inputs fixed) computes."""
    context = system.CreateDefaultContext()
    for name, value in (("estimated_state", x), ("desired_state", x_d),
                        ("desired_acceleration", a_d)):
        system.GetInputPort(name).FixValue(context, value)
    values = system.EvalUniquePeriodicDiscreteUpdate(context)
    return values.get_vector(0).value().copy(), values.get_vector(1).value().copy()


def damped_urdf_plant(tmp_path: Path):
    """A 4-link URDF arm whose joints carry Drake joint damping (the law ignores it)."""
    text = serial_arm_urdf(serial_chain_links(4, mass=[4.0, 3.0, 2.0, 1.0]))
    text = text.replace('<limit effort="1000"/>', '<limit effort="1000"/><dynamics damping="0.7"/>')
    path = tmp_path / "damped.urdf"
    path.write_text(text)
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.Finalize()
    damping = [plant.get_joint(j).default_damping() for j in plant.GetJointIndices()
               if plant.get_joint(j).num_velocities()]
    assert np.count_nonzero(damping) == 4  # the case is what it claims
    return plant


@pytest.mark.parametrize("kind", [SlidingModeController, SlidingModeControllerDiagram])
@pytest.mark.parametrize("arm", ["paper_sign", "paper_smoothed_viscous", "paper_lighter",
                                 "chain7", "urdf_damped"])
def test_the_compiled_controller_samples_the_reference_law(arm, kind, tmp_path):
    """One sample of the compiled LeafSystem and of the Diagram of Drake systems equals the
    Python reference's update, to rounding, at random states (joints at rest included:
    sgn(0) = 0), for every kind of model."""
    models = {
        "paper_sign": lambda: ArmModel(paper_arm_plant(), coulomb_friction=[5.0, 2.0, 0.0]),
        "paper_smoothed_viscous": lambda: ArmModel(
            paper_arm_plant(), coulomb_friction=[1.0, 2.0, 3.0], friction_smoothing=1e-2,
            viscous_friction=[0.5, 0.1, 0.2]),
        "paper_lighter": lambda: ArmModel(paper_arm_plant(), coulomb_friction=2.0,
                                          mass_scale=0.7),
        "chain7": lambda: ArmModel(make_arm_plant(SerialChain(tuple(serial_chain_links(7)))),
                                   coulomb_friction=1.0),
        "urdf_damped": lambda: ArmModel(damped_urdf_plant(tmp_path), coulomb_friction=1.0),
    }
    model = models[arm]()
    n = model.num_joints
    gains = dict(surface_gain=np.linspace(4.0, 6.0, n), feedback_gain=np.linspace(40, 60, n),
                 period=0.001)
    compiled, reference = kind(model, **gains), SlidingModeControllerReference(model, **gains)
    rng = np.random.default_rng(11)
    for trial in range(40):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)])
        if trial % 4 == 0:
            x[n + rng.integers(n)] = 0.0
        x_d = np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)])
        a_d = rng.uniform(-3, 3, n)
        torque, s = sampled(compiled, x, x_d, a_d)
        expected_torque, expected_s = sampled(reference, x, x_d, a_d)
        # observed ≤ 1.4e-14 relative (the paper arm, torques up to ~700 N·m)
        from roundoff import within

        bound, s_bound = law_bound(model, x, x_d, a_d, gains["surface_gain"],
                                   gains["feedback_gain"])
        within(torque, expected_torque, bound, "torque")
        within(s, expected_s, s_bound, "s")


def leaf_systems(diagram) -> list:
    """Every leaf system inside ``diagram``, through nested diagrams."""
    from pydrake.systems.framework import Diagram

    leaves = []
    for system in diagram.GetSystems():
        leaves += leaf_systems(system) if isinstance(system, Diagram) else [system]
    return leaves


def test_the_drake_systems_controller_has_no_python_system():
    model = ArmModel(paper_arm_plant(), coulomb_friction=5.0)
    for smoothing in (0.0, 1e-3):
        model.friction_smoothing = smoothing
        smc = SlidingModeControllerDiagram(model, 5.0, 50.0, 0.001)
        leaves = leaf_systems(smc)
        assert len(leaves) >= 10
        for system in leaves:
            assert type(system).__module__.startswith("pydrake."), type(system)


def test_a_model_with_other_force_elements_is_refused():
    """The compiled law assumes gravity is the model's only force element (a spring would
    enter Drake's inverse dynamics at the fictitious velocities w₁, w₂)."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RevoluteSpring

    from sot2_drake.systems.arm import PaperArm

    plant = MultibodyPlant(0.0)
    PaperArm().populate(plant)
    plant.AddForceElement(RevoluteSpring(plant.GetJointByName("joint1"), 0.0, 10.0))
    plant.Finalize()
    for kind in (SlidingModeController, SlidingModeControllerDiagram,
                 make_sliding_mode_controller):
        with pytest.raises(ValueError, match="force elements besides gravity"):
            kind(ArmModel(plant), 5.0, 50.0, 0.001)


def test_without_the_compiled_tree_the_drake_systems_controller_is_wired():
    """``make_sliding_mode_controller`` takes the compiled LeafSystem when the model has its
    tree and the Diagram of Drake systems when not; the LeafSystem refuses such a model by
    name; both compute the same law."""
    model = ArmModel(paper_arm_plant(), coulomb_friction=5.0)
    compiled = make_sliding_mode_controller(model, 5.0, 50.0, 0.001)
    assert type(compiled) is SlidingModeController
    x, x_d, a_d = np.array([0.3, -0.2, 0.1, 1.0, -0.5, 0.0]), np.zeros(6), np.ones(3)
    expected = sampled(compiled, x, x_d, a_d)
    model.tree = None
    fallback = make_sliding_mode_controller(model, 5.0, 50.0, 0.001)
    assert type(fallback) is SlidingModeControllerDiagram
    from roundoff import within

    bounds = law_bound(model, x, x_d, a_d, 5.0, 50.0)
    for got, want, bound in zip(sampled(fallback, x, x_d, a_d), expected, bounds, strict=True):
        within(got, want, bound)
    with pytest.raises(ValueError, match="compiled law cannot model this arm.*Diagram"):
        SlidingModeController(model, 5.0, 50.0, 0.001)


def test_a_non_finite_state_is_named_at_the_update():
    with pytest.raises(RuntimeError, match="non-finite estimated_state"):
        sampled(make_smc(), np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]), np.zeros(6),
                np.zeros(3))


def test_closed_loop_with_the_compiled_controller_is_the_reference_loop(monkeypatch):
    """Scenario 5.2 (t2 over the SMC, jitter and interference), 3 s: the same trajectory."""
    from sot2_drake.scenario.schema import with_text  # a key twice is refused

    scenario = with_text(load_scenario(DIAGRAMS / "paper_5_2_jitter_interference.yaml"),
                         "{duration: 3.0, metrics: {transient: 1.0}}")
    compiled = simulate(scenario)
    assert type(compiled_smc(scenario)) is SlidingModeController
    monkeypatch.setattr(controllers, "make_sliding_mode_controller",
                        SlidingModeControllerReference)
    reference = simulate(scenario)
    # observed max |Δ| 1e-15 rad, rad/s; 8e-13 N·m of torques up to ~560 N·m
    assert_same_loop(compiled.logs, reference.logs, ("state", "tracking_error", "compensation",
                                                     "smc_torque", "sliding_surface"),
                     scenario.control_period)
    # the logged sample at t = 0 (before the first update) is τ(x(0)) too: the initialization
    assert np.abs(compiled.logs["smc_torque"][1][:, 0]).max() > 1.0


def assert_same_loop(got, want, names, period: float) -> float:
    """The logs of two closed loops whose controllers agree to round-off (law_bound): each
    loop feeds its own state back, its error dynamics are stable (no growth beyond the sum of
    the periods' gaps), so after k control periods every log is within k times one period's
    bound, 32·4 + 32 operations times eps times the log's largest magnitude (tests/roundoff.py);
    returns the largest fraction of the bound used."""
    from roundoff import EPS, within

    used = 0.0
    for name in names:
        times, values = want[name]
        periods = np.round(times / period) + 1
        scale = np.abs(values).max(axis=1, keepdims=True)
        used = max(used, within(got[name][1], values, 160 * EPS * periods * scale, name))
    return used


def compiled_smc(scenario):
    from sot2_drake.scenario.wiring import build_diagram

    return build_diagram(scenario).diagram.GetSubsystemByName("smc")


@pytest.mark.parametrize("plant_time_step", [0.0, 0.001])
def test_closed_loop_with_the_drake_systems_controller_is_the_compiled_loop(
    monkeypatch, plant_time_step
):
    """Scenario 5.2, 2 s (and the discrete plant, whose first step reads the holds' latched
    initial value): the Diagram of Drake systems gives the compiled LeafSystem's trajectory."""
    from sot2_drake.scenario.schema import with_text  # a key twice is refused

    scenario = with_text(load_scenario(DIAGRAMS / "paper_5_2_jitter_interference.yaml"),
                         f"{{duration: 2.0, plant_time_step: {plant_time_step}, "
                         "metrics: {transient: 1.0}}")
    compiled = simulate(scenario)
    monkeypatch.setattr(controllers, "make_sliding_mode_controller",
                        SlidingModeControllerDiagram)
    assert type(compiled_smc(scenario)) is SlidingModeControllerDiagram
    diagram = simulate(scenario)
    assert_same_loop(compiled.logs, diagram.logs,
                     ("state", "tracking_error", "compensation", "smc_torque"),
                     scenario.control_period)


def test_a_discrete_plant_gets_the_first_command_in_its_first_step(monkeypatch):
    """A discrete plant reads its actuation before the updates of an instant: over [0, h) it
    applies the compiled controller's initialization sample τ(x(0)), as the reference's
    initialization event does (without it: zero torque, the arm drops)."""
    scenario = scenario_from_text("controller: smc\nplant_time_step: 0.001\nduration: 0.05\n"
                                  "metrics: {transient: 0.01}\n")
    compiled = simulate(scenario)
    monkeypatch.setattr(controllers, "make_sliding_mode_controller",
                        SlidingModeControllerReference)
    reference = simulate(scenario)
    assert_same_loop(compiled.logs, reference.logs, ("state",),
                     scenario.control_period)  # observed 0 to 1e-16


@pytest.fixture(scope="module")
def on_reference_run():
    return simulate(load_scenario(DIAGRAMS / "smc_sine.yaml"))


def test_exact_model_on_the_reference_tracks_within_a_milliradian(on_reference_run):
    result = on_reference_run
    times, error = result.logs["tracking_error"]
    assert times[-1] == pytest.approx(20.0)
    rmse = np.sqrt(np.mean(error[:3] ** 2, axis=1))
    assert np.all(rmse < 5e-4), rmse  # observed 8.7e-5 / 1.75e-4 / 1.38e-4 rad: ~3× the worst
    np.testing.assert_allclose(result.metrics.rmse, rmse)
    # The logged state really is the arm following sin t, not a trivially zero error.
    _, state = result.logs["state"]
    assert np.max(state[0]) > 0.99 and np.min(state[0]) < -0.99


def test_the_plant_receives_the_controller_torque(on_reference_run):
    _, controller = on_reference_run.logs["controller_torque"]
    _, actuation = on_reference_run.logs["actuation"]
    np.testing.assert_array_equal(controller, actuation)
    _, s = on_reference_run.logs["sliding_surface"]
    _, error = on_reference_run.logs["tracking_error"]
    # s = Λe + ė computed at update k is logged one sample later (loggers publish before the
    # discrete updates of an instant): equal to the sample before, to rounding (the compiled
    # controller forms s in a MatrixGain: observed 1.3e-15; |s| ≲ 2e-3 here, so a tolerance
    # like 5e-2 would pass an all-zero log).
    surface = 5.0 * error[:3] + error[3:]
    from roundoff import EPS, within  # s's round-off: law_bound's, on Λ(|q_d| + |q|) + …

    x, x_d = on_reference_run.logs["state"][1], on_reference_run.logs["desired_state"][1]
    scale = 5.0 * (np.abs(x[:3]) + np.abs(x_d[:3])) + np.abs(x[3:]) + np.abs(x_d[3:])
    within(s[:, 1:], surface[:, :-1], 8 * EPS * scale[:, :-1], "s")
    assert np.all(s[:, 0] == 0.0) and np.abs(s).max() > 1e-4


def test_from_rest_the_error_converges():
    """From rest s obeys H ṡ + (C + P) s = 0: it decays at about P/h22 ≈ 0.7 /s on joint 2."""
    result = simulate(scenario_from_text("initial_state: {on_reference: false}\nduration: 8.0"))
    times, error = result.logs["tracking_error"]
    assert np.max(np.abs(error[3:, 0])) == pytest.approx(1.0)  # ė(0) = q̇_d(0) = 1 rad/s
    window_max = [
        np.abs(error[:3, (times >= start) & (times < start + 1.0)]).max(axis=1)
        for start in range(0, 8, 2)
    ]
    for earlier, later in zip(window_max, window_max[1:], strict=False):
        assert np.all(later < earlier), window_max
    assert np.all(window_max[-1] < 0.02 * window_max[0]), window_max
    assert np.all(np.abs(error[:3, -1]) < 7.5e-4)  # observed 2.9e-5 / 3.1e-4 / 3.9e-5 rad


def test_ten_percent_model_error_stays_bounded():
    exact = simulate(scenario_from_text("duration: 10.0"))
    wrong = simulate(scenario_from_text("duration: 10.0\ncontroller_model: {mass_scale: 1.1}"))
    print("RMSE with a 10 % mass error:", wrong.metrics.rmse, "exact model:", exact.metrics.rmse)
    # No integral action: a 10 % gravity error ΔG leaves s ≈ ΔG/P, so |e| ≈ ΔG/(PΛ); on joint 2
    # ΔG ≤ 0.1 (b1 + b2) ≈ 56 N·m gives |e2| ≲ 0.23 rad.
    bound = 0.1 * (431.2 + 127.4) / (50.0 * 5.0)
    # observed max |e| 0.049 / 0.176 / 0.036 rad: joint 2 under the closed form, the others
    # (less gravity) within ~2× of what they show
    assert np.all(wrong.metrics.max_abs_error < [0.1, 1.2 * bound, 0.075]), \
        wrong.metrics.max_abs_error
    assert np.all(wrong.metrics.rmse > exact.metrics.rmse)  # the model error is felt
    _, error = wrong.logs["tracking_error"]
    times = wrong.logs["tracking_error"][0]
    # Bounded: the last seconds are no worse than the middle of the run (observed ratio
    # 0.80 / 0.78 / 0.54).
    assert np.all(np.abs(error[:3, times > 8]).max(axis=1)
                  <= np.abs(error[:3, (times > 2) & (times < 8)]).max(axis=1))


def test_same_seed_gives_identical_logs():
    text = "duration: 1.0\nmetrics: {transient: 0.5}\ninitial_state: {on_reference: false}"
    first, second = simulate(scenario_from_text(text)), simulate(scenario_from_text(text))
    for name in first.logs:
        np.testing.assert_array_equal(first.logs[name][1], second.logs[name][1])


def test_seven_link_chain_under_smc_has_bounded_error():
    text = """
arm: !SerialChainConfig {num_links: 7}
reference: {amplitude: [0.5]}
duration: 4.0
"""
    result = simulate(scenario_from_text(text))
    assert result.metrics.rmse.shape == (7,)
    # observed max |e| 2.5e-4 rad over the 7 joints; the bound is 3× that
    assert np.all(result.metrics.max_abs_error < 7.5e-4), result.metrics.max_abs_error


def test_urdf_arm_under_smc_has_bounded_error(tmp_path):
    urdf = tmp_path / "arm4.urdf"
    urdf.write_text(serial_arm_urdf(serial_chain_links(4, mass=[4.0, 3.0, 2.0, 1.0])))
    (tmp_path / "scenario.yaml").write_text(
        "arm: !ArmFileConfig {path: arm4.urdf, coulomb_friction: [1.0]}\n"
        "reference: {amplitude: [0.5]}\nduration: 4.0\n"
    )
    result = simulate(load_scenario(tmp_path / "scenario.yaml"))
    assert result.metrics.rmse.shape == (4,)
    # observed max |e| 4.4e-5 / 1.1e-5 / 2.9e-4 / 3.4e-4 rad
    assert np.all(result.metrics.max_abs_error < 7.5e-4), result.metrics.max_abs_error


@pytest.mark.parametrize("kind", [SlidingModeController, SlidingModeControllerDiagram])
def test_latch_initial_sample_holds_one_sample_of_the_inputs(kind):
    """Both compiled controllers' ``latch_initial_sample``: the outputs become one update's
    τ and s of the inputs as they are (for a diagram stepped without ``Initialize``)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    smc = kind(ArmModel(paper_arm_plant(), coulomb_friction=5.0), 5.0, 50.0, 0.001)
    x, x_d, a_d = np.array([0.1, 0.2, 0.3, 1.0, -2.0, 0.0]), np.full(6, 0.5), np.ones(3)
    builder = DiagramBuilder()
    builder.AddSystem(smc)
    for name, value in (("estimated_state", x), ("desired_state", x_d),
                        ("desired_acceleration", a_d)):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), smc.GetInputPort(name))
    root = builder.Build().CreateDefaultContext()
    context = smc.GetMyContextFromRoot(root)
    assert not smc.GetOutputPort("generalized_force").Eval(context).any()  # zeros before
    smc.latch_initial_sample(root)
    torque, s = sampled(smc, x, x_d, a_d)
    np.testing.assert_array_equal(smc.GetOutputPort("generalized_force").Eval(context), torque)
    np.testing.assert_array_equal(smc.GetOutputPort("sliding_surface").Eval(context), s)
    assert np.abs(torque).max() > 1.0
