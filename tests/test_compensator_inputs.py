"""The compiled input formation of the compensator's update against its NumPy reference: the
inputs, signal and regressors of every network (core.fuzzy.inputs.InputMap), the freeze check
(core.fuzzy.inputs.form_inputs, the NumPy reference) and the non-finite state."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sot2_drake.core.fuzzy import inputs as numpy_inputs
from sot2_drake.core.fuzzy import inputs_kernel as ci
from sot2_drake.core.fuzzy.inputs import INPUT_KINDS
from sot2_drake.scenario.fuzzy_config import FuzzyConfig
from sot2_drake.systems.compensator import FuzzyCompensator

pytestmark = pytest.mark.skipif(not ci.AVAILABLE, reason="numba is not installed")
LAMBDA = np.array([5.0, 4.0, 3.0])
EFFORT = np.array([100.0, 80.0, 60.0])


def compensator(structure: str, inputs: list[str], regressors: list[str],
                learning_signal: str = "sliding_surface") -> FuzzyCompensator:
    widths = [0.5] * len(inputs)
    fuzzy = FuzzyConfig(structure=structure, inputs=inputs, consequent_inputs=regressors,
                        initial_width=widths, learning_signal=learning_signal,
                        residual_learning="none")
    params, _ = fuzzy.parameters(3, type2=True, effort_limits=EFFORT)
    v = fuzzy.resolved()
    return FuzzyCompensator(3, params, 0.001, structure, inputs=v["inputs"],
                            regressors=v["consequent_inputs"],
                            learning_signal=v["learning_signal"], surface_gain=LAMBDA,
                            effort_limits=EFFORT)


CASES = [
    ("whole_arm", ["q"], ["q_ddot_r", "q_dot_r"]),
    ("whole_arm", ["e", "e_dot", "q", "q_dot"], []),
    ("per_joint", ["q", "s"], ["q_ddot_r"]),
    ("per_joint", ["q_d", "q_dot_d", "q_ddot_d"], ["s", "q_dot"]),
]


@pytest.mark.parametrize("structure, inputs, regressors", CASES)
def test_the_compiled_inputs_are_the_numpy_inputs(structure, inputs, regressors):
    system = compensator(structure, inputs, regressors)
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, x_d = rng.uniform(-3, 3, 6), rng.uniform(-3, 3, 6)
        a_d = rng.uniform(-5, 5, 3)
        expected = system.input_map.evaluate(x, x_d, a_d)
        *got, status = ci.form_inputs(x, x_d, a_d, system.input_map.matrix, system.input_map.k_in,
                                      structure == "whole_arm", np.zeros(3), EFFORT, False)
        assert status == ci.RUNNING
        # a sequential sum of the 5n terms M_ij z_j against BLAS's order: within
        # 5n·eps·Σ_j |M_ij z_j| (tests/roundoff.py); the same map on |M|, |z| lays the scales
        # out as the inputs are (observed ≤ 4.4e-16 relative)
        from roundoff import EPS, within

        *scales, _ = ci.form_inputs(np.abs(x), np.abs(x_d), np.abs(a_d),
                                    np.abs(system.input_map.matrix), system.input_map.k_in,
                                    structure == "whole_arm", np.zeros(3), EFFORT, False)
        for name, mine, reference, scale in zip(("features", "signal", "xi"), got, expected,
                                                scales, strict=True):
            assert mine.shape == reference.shape, name
            within(mine, reference, 5 * 3 * EPS * scale, name)


def test_the_papers_inputs_are_exact():
    system = compensator("whole_arm", ["e", "e_dot", "q", "q_dot"], [], "error")
    rng = np.random.default_rng(4)
    for _ in range(100):
        x, x_d = rng.normal(size=6) * 10.0 ** rng.integers(-8, 3), rng.normal(size=6)
        features, signal, _, _ = ci.form_inputs(x, x_d, np.zeros(3), system.input_map.matrix,
                                                system.input_map.k_in, True, np.zeros(3), EFFORT,
                                                False)
        error = x_d - x
        np.testing.assert_array_equal(features[0], np.concatenate([error, x]))
        np.testing.assert_array_equal(signal[0], error[:3])


def test_the_freeze_check_is_the_numpy_check():
    """Saturated on any joint (|τ| ≥ limit, either sign), cut off (exactly zero everywhere),
    or running: the compiled status against the NumPy reference's on every pattern."""
    system = compensator("whole_arm", ["q"], [])
    context = system.CreateDefaultContext()
    port = system.GetInputPort("commanded_torque")
    x, x_d, a_d = np.zeros(6), np.zeros(6), np.zeros(3)
    values = [0.0, 10.0, -10.0, 100.0, -100.0, 99.99, 1e-300, 250.0]
    for compensating in (False, True):
        context.SetDiscreteState(system._compensation_index,
                                 np.full(3, 1.0 if compensating else 0.0))
        for torque in itertools.product(values, repeat=3):
            torque = np.array(torque)
            port.FixValue(context, torque)
            *_, status = ci.form_inputs(x, x_d, a_d, system.input_map.matrix,
                                        system.input_map.k_in, True, torque, EFFORT, True)
            *_, expected = numpy_inputs.form_inputs(
                x, x_d, a_d, system.input_map.matrix, system.input_map.k_in, True, torque,
                EFFORT, True)
            assert status == expected, (torque, compensating, status)
            assert (status == ci.SATURATED) == bool(np.any(np.abs(torque) >= EFFORT))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_state_is_flagged_and_the_update_names_it(bad):
    system = compensator("whole_arm", ["q"], ["q_dot_r"])
    x = np.zeros(6)
    x[4] = bad
    *_, status = ci.form_inputs(x, np.zeros(6), np.zeros(3), system.input_map.matrix,
                                system.input_map.k_in, True, np.zeros(3), EFFORT, True)
    assert status == ci.NON_FINITE
    context = system.CreateDefaultContext()
    for name, value in (("estimated_state", x), ("desired_state", np.zeros(6)),
                        ("commanded_torque", np.zeros(3))):
        system.GetInputPort(name).FixValue(context, value)
    with pytest.raises(RuntimeError, match=r"non-finite estimated_state at t = 0"):
        system.EvalUniquePeriodicDiscreteUpdate(context)


def test_every_input_kind_is_covered():
    kinds = {k for _, inputs, regressors in CASES for k in inputs + regressors}
    assert kinds == set(INPUT_KINDS)


def test_the_tracking_signals_are_their_definitions():
    """core.tracking_signals (the compiled SMC's rows and the compensator's kinds) against
    their definitions (docs/equations.md, 'The sliding-mode controller') written out, at random
    z; the compensator's kinds are exactly these signals."""
    from sot2_drake.core.tracking_signals import SIGNALS, signal_matrix

    assert set(SIGNALS) == set(INPUT_KINDS)
    rng = np.random.default_rng(5)
    q, v, q_d, v_d, a_d = rng.normal(size=(5, 3))
    z = np.concatenate([q, v, q_d, v_d, a_d])
    e, e_dot = q_d - q, v_d - v
    expected = {"e": e, "e_dot": e_dot, "q": q, "q_dot": v, "q_d": q_d, "q_dot_d": v_d,
                "q_ddot_d": a_d, "q_dot_r": v_d + LAMBDA * e, "q_ddot_r": a_d + LAMBDA * e_dot,
                "s": LAMBDA * e + e_dot}
    from roundoff import EPS, within

    for kind in SIGNALS:  # 15 products summed (BLAS) against ≤ 3 roundings of the definition
        matrix = signal_matrix(kind, LAMBDA)
        within(matrix @ z, expected[kind], (15 + 3) * EPS * (np.abs(matrix) @ np.abs(z)), kind)
    with pytest.raises(ValueError, match="unknown signal 'x'"):
        signal_matrix("x", LAMBDA)


def test_the_signal_gain_scales_the_teaching_signal_alone():
    """InputMap's signal_gain (learning_fraction's μ·P_i) multiplies each joint's teaching
    signal and nothing else, even where the signal's kind is also an antecedent input (e)."""
    rng = np.random.default_rng(3)
    x, x_d, a_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=3)
    gain = np.array([2.0, 3.0, 0.5])
    for structure in ("whole_arm", "per_joint"):
        kinds = (3, structure, ("e", "q"), ("q_dot_r",), "error", [5.0, 5.0, 5.0])
        plain = numpy_inputs.InputMap(*kinds)
        scaled = numpy_inputs.InputMap(*kinds, signal_gain=gain)
        (f0, s0, xi0), (f1, s1, xi1) = plain.evaluate(x, x_d, a_d), scaled.evaluate(x, x_d, a_d)
        np.testing.assert_array_equal(f0, f1)
        np.testing.assert_array_equal(xi0, xi1)
        # (g M) z against g (M z): each a sum of 5n products, n·eps of the terms' size apart
        z = np.concatenate((x, x_d, a_d))
        rows = np.abs(plain.matrix) @ np.abs(z)
        scale = rows[plain.k_in * 3:(plain.k_in + 1) * 3] if structure == "whole_arm" else (
            rows.reshape(3, -1)[:, plain.k_in])
        bound = 2 * 15 * np.finfo(float).eps * gain * scale
        assert np.all(np.abs(s1.reshape(-1) - gain * s0.reshape(-1)) <= bound)
