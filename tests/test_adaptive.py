"""Tests for sot2_drake.systems.adaptive: the Slotine–Li ``adaptive`` baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.bench.common import in_diagram
from sot2_drake.scenario.schema import scenario_from_text
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.adaptive import (
    AdaptiveController,
    adaptation_gains,
    parameter_lower_bounds,
)
from sot2_drake.systems.arm import PaperArm, paper_arm_plant
from sot2_drake.systems.controller_model import ControllerModel
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.regressor import (
    KIND_INERTIA,
    KIND_MASS,
    KIND_PRODUCT,
    KIND_ROTOR,
    ArmRegressor,
)
from sot2_drake.systems.smc import ArmModel, SlidingModeController

FRICTION = [5.0, 5.0, 5.0]  # Table 1's λ
WRONG_MASSES = "controller_model: {mass_scale: 0.7}\nmetrics: {transient: 4.0}\n"


def make_controller(gain: float = 5.0, projection: bool = True, period: float = 1e-3):
    plant, context = ControllerModel(PaperArm(), mass_scale=0.7).plant_and_context()
    model = ArmModel(plant, coulomb_friction=FRICTION, context=context)
    regressor = ArmRegressor(plant, context)
    theta0 = regressor.parameters(context)
    lower = parameter_lower_bounds(theta0, regressor.kinds, 0.1) if projection else None
    controller = AdaptiveController(
        regressor, model, theta0, 5.0, 50.0,
        adaptation_gains(theta0, regressor.kinds, gain, 0.01), period, lower,
    )
    return controller, model, theta0


def random_inputs(rng: np.random.Generator, n: int = 3):
    x_d = np.concatenate([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    x = x_d + rng.normal(0.0, 0.05, 2 * n)
    return x, x_d, rng.uniform(-1, 1, n)


def run(controller: str, text: str):
    return simulate(scenario_from_text(f"controller: {controller}\n{text}"))


# --------------------------------------------------------------------------------------------
# The law, one update at a time


def test_without_adaptation_the_torque_is_the_smcs() -> None:
    """γ = 0: Y θ0 + F̂ + P s is the SMC's H q̈_r + C q̇_r + G + F + P s, and θ̂ stays."""
    controller, model, theta0 = make_controller(gain=0.0)
    smc = SlidingModeController(model, 5.0, 50.0, 1e-3)
    rng = np.random.default_rng(0)
    for _ in range(10):
        x, x_d, a_d = random_inputs(rng)
        torque, s, theta = controller.compute(x, x_d, a_d, theta0)
        smc_torque, smc_s = smc.compute(x, x_d, a_d)
        np.testing.assert_allclose(torque, smc_torque, rtol=1e-12, atol=1e-10)
        np.testing.assert_array_equal(s, smc_s)
        np.testing.assert_array_equal(theta, theta0)


def test_update_is_the_euler_step_of_the_adaptation_law() -> None:
    controller, _, theta0 = make_controller(projection=False)
    regressor, n = controller.regressor, 3
    x, x_d, a_d = random_inputs(np.random.default_rng(1))
    theta = theta0 * 1.1
    torque, s, theta_next = controller.compute(x, x_d, a_d, theta)
    e, e_dot = x_d[:n] - x[:n], x_d[n:] - x[n:]
    Y = regressor.calc(x[:n], x[n:], x_d[n:] + 5.0 * e, a_d + 5.0 * e_dot)
    gamma = adaptation_gains(theta0, regressor.kinds, 5.0, 0.01)
    np.testing.assert_allclose(theta_next, theta + 1e-3 * gamma * (Y.T @ s), rtol=1e-14)
    friction = 5.0 * np.sign(x[n:])
    np.testing.assert_allclose(torque, Y @ theta + friction + 50.0 * s, rtol=1e-13)


def test_gains_scale_with_the_parameters_and_their_kind() -> None:
    regressor = ArmRegressor(paper_arm_plant())
    theta0, kinds = regressor.parameters(), regressor.kinds
    gamma = adaptation_gains(theta0, kinds, 5.0, 0.01)
    largest = {k: np.abs(theta0[kinds == k]).max() for k in np.unique(kinds)}
    floors = np.array([largest[k] if largest[k] > 0 else 1.0 for k in kinds])
    np.testing.assert_allclose(gamma, 5.0 * (np.abs(theta0) + 0.01 * floors))
    # The paper arm's point masses have no product of inertia: that kind's floor is 1 kg·m².
    np.testing.assert_allclose(gamma[kinds == KIND_PRODUCT], 0.05)
    np.testing.assert_allclose(gamma[0], 5.0 * (34.0 + 0.34))  # link 1's mass


def test_projection_keeps_the_estimate_physical() -> None:
    """A huge γ throws the unprojected estimate far in both directions; the projection clips
    exactly the entries that cross a bound and leaves the others alone."""
    controller, _, theta0 = make_controller(gain=1e6)
    free, _, _ = make_controller(gain=1e6, projection=False)
    kinds = controller.regressor.kinds
    lower = parameter_lower_bounds(theta0, kinds, 0.1)
    np.testing.assert_allclose(lower[kinds == KIND_MASS], 0.1 * np.array([23.8, 21.0, 18.2]))
    assert np.all(lower[(kinds == KIND_ROTOR) | (kinds == KIND_INERTIA)] == 0.0)
    assert np.all(np.isneginf(lower[(kinds != KIND_MASS) & (kinds != KIND_ROTOR)
                                    & (kinds != KIND_INERTIA)]))
    rng = np.random.default_rng(2)
    crossed = np.zeros(theta0.size, dtype=bool)
    for _ in range(20):
        x, x_d, a_d = random_inputs(rng)
        _, _, projected = controller.compute(x, x_d, a_d, theta0)
        _, _, unprojected = free.compute(x, x_d, a_d, theta0)
        below = unprojected < lower
        crossed |= below
        np.testing.assert_array_equal(projected[below], lower[below])
        np.testing.assert_array_equal(projected[~below], unprojected[~below])
    assert crossed[kinds == KIND_MASS].any() and crossed[kinds == KIND_ROTOR].any()


def test_non_finite_state_raises_naming_the_time() -> None:
    controller, _, _ = make_controller()
    inputs = {
        "estimated_state": np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]),
        "desired_state": np.zeros(6),
        "desired_acceleration": np.zeros(3),
    }
    diagram, context = in_diagram(controller, inputs)
    with pytest.raises(RuntimeError, match=r"AdaptiveController: non-finite .* t = 0\.0"):
        Simulator(diagram, context).Initialize()
    context.SetTime(0.25)
    with pytest.raises(RuntimeError, match=r"t = 0\.25"):
        diagram.EvalUniquePeriodicDiscreteUpdate(context)


def test_constructor_rejects_bad_values() -> None:
    controller, model, theta0 = make_controller()
    regressor, p = controller.regressor, theta0.size
    with pytest.raises(ValueError, match="adaptation_gain"):
        AdaptiveController(regressor, model, theta0, 5.0, 50.0, -np.ones(p), 1e-3)
    with pytest.raises(ValueError, match="initial_parameters must be 33"):
        AdaptiveController(regressor, model, theta0[:-1], 5.0, 50.0, np.ones(p), 1e-3)
    with pytest.raises(ValueError, match="satisfy lower_bounds"):
        AdaptiveController(regressor, model, theta0, 5.0, 50.0, np.ones(p), 1e-3, theta0 + 1)
    with pytest.raises(ValueError, match="feedback_gain"):
        AdaptiveController(regressor, model, theta0, 5.0, -1.0, np.ones(p), 1e-3)


# --------------------------------------------------------------------------------------------
# The registry and the scenario


@pytest.mark.parametrize(
    ("block", "field"),
    [
        ("{adaptation_gain: -1.0}", r"adaptive\.adaptation_gain must be (finite and )?>= 0"),
        ("{gain_floor: -0.5}", r"adaptive\.gain_floor must be (finite and )?>= 0"),
        ("{mass_fraction: 2.0}", r"adaptive\.mass_fraction must be"),
        ("{gamma: 1.0}", "adaptive.gamma"),
    ],
)
def test_bad_config_is_a_scenario_error_naming_the_field(block: str, field: str) -> None:
    with pytest.raises(ScenarioError, match=field):
        build_diagram(scenario_from_text(f"controller: adaptive\nadaptive: {block}\n"))


def test_registered_and_built_from_the_controller_model() -> None:
    assert "adaptive" in CONTROLLERS
    built = build_diagram(scenario_from_text("controller: adaptive\n" + WRONG_MASSES))
    controller = built.diagram.GetSubsystemByName("adaptive")
    assert isinstance(controller, AdaptiveController)
    period = controller.GetUniquePeriodicDiscreteUpdateAttribute().period_sec()
    assert period == pytest.approx(1e-3)
    np.testing.assert_allclose(controller.surface_gain, 5.0)  # smc: defaults, as the SMC's
    np.testing.assert_allclose(controller.feedback_gain, 50.0)
    theta0 = controller.initial_parameters
    np.testing.assert_allclose(controller.regressor.masses(theta0), [23.8, 21.0, 18.2])
    assert controller.lower_bounds is not None
    context = controller.GetMyContextFromRoot(built.diagram.CreateDefaultContext())
    port = controller.GetOutputPort("parameter_estimate")
    np.testing.assert_array_equal(port.Eval(context), theta0)


def test_seven_link_chain() -> None:
    text = (
        "arm: !SerialChainConfig {num_links: 7}\nduration: 3.0\nmetrics: {transient: 1.0}\n"
        "controller_model: {mass_scale: 0.8}\n"
    )
    smc = run("smc", text).metrics.rmse_after_transient
    result = run("adaptive", text)
    adaptive = result.metrics.rmse_after_transient
    _, estimate = result.logs["parameter_estimate"]
    assert estimate.shape[0] == 77 and np.all(np.isfinite(estimate))
    # Measured: smc 0.005-0.099 rad, adaptive 2.1e-4-6.6e-4 rad (ratio <= 0.095).
    assert np.all(adaptive <= 0.2 * smc) and np.all(adaptive < 1e-3), (adaptive, smc)


# --------------------------------------------------------------------------------------------
# Closed loop on the paper's arm, q_d = sin t on every joint


def test_adapts_away_a_thirty_percent_mass_error() -> None:
    """Noise-free, so the seed changes nothing: one run each is the whole comparison."""
    text = "duration: 20.0\n" + WRONG_MASSES
    smc = run("smc", text).metrics.rmse_after_transient
    result = run("adaptive", text)
    adaptive = result.metrics.rmse_after_transient
    # Measured: smc 0.083 / 0.40 / 0.051 rad, adaptive 7.6e-4 / 5.0e-5 / 2.3e-4 rad.
    assert np.all(adaptive <= 0.025 * smc), (adaptive, smc)  # observed ratio <= 0.0092
    assert np.all(adaptive < 2e-3)
    _, estimate = result.logs["parameter_estimate"]
    built = build_diagram(scenario_from_text("controller: adaptive\n" + text))
    lower = built.diagram.GetSubsystemByName("adaptive").lower_bounds
    assert np.all(np.isfinite(estimate))
    assert np.all(estimate >= lower[:, None])


def test_with_base_jitter_over_three_seeds() -> None:
    """U[0, 10] N·m against the torque: its 5 N·m mean on the vertical joint 1 is a constant
    torque outside the regressor's span (no gravity there), which no θ̂ can cancel; the gain
    over the SMC is then smaller than without noise, but still large."""
    for seed in range(3):
        text = (
            f"seed: {seed}\nduration: 8.0\n" + WRONG_MASSES
            + "disturbances: {base_jitter: {enabled: true, low: [0.0], high: [10.0], "
            "sign: -1.0}}\n"
        )
        smc = run("smc", text).metrics.rmse_after_transient
        adaptive = run("adaptive", text).metrics.rmse_after_transient
        # Measured (seeds 0-2): adaptive/smc ≤ 0.27 / 0.0027 / 0.19.
        assert np.all(adaptive <= 0.35 * smc), (seed, adaptive, smc)


def test_with_the_exact_model_adaptation_does_not_hurt() -> None:
    text = "duration: 6.0\nmetrics: {transient: 2.0}\n"
    smc = run("smc", text).metrics.rmse_after_transient
    result = run("adaptive", text)
    adaptive = result.metrics.rmse_after_transient
    # Measured: smc 0.85 / 1.52 / 1.18 × 1e-4 rad (the 1 ms hold), adaptive 1.20 / 0.14 /
    # 1.13 × 1e-4 rad: the same sub-0.2 mrad level, smaller in norm.
    assert math.hypot(*adaptive) <= math.hypot(*smc)
    assert np.all(adaptive <= smc + 5e-5)
    _, estimate = result.logs["parameter_estimate"]
    # Measured: θ̂ moves by 0.067 at most (θ up to 34).
    assert np.max(np.abs(estimate - estimate[:, :1])) < 0.1
