"""The compiled Coulomb friction against its Python reference: outputs and closed loops."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import sot2_drake.scenario.wiring as wiring
from sot2_drake.scenario.schema import load_scenario, with_overrides
from sot2_drake.scenario.wiring import simulate
from sot2_drake.systems.friction import CoulombFriction, CoulombFrictionReference

ROOT = Path(__file__).resolve().parents[1]
LAMBDA = np.array([5.0, 0.0, 3.5, 1e-3])


def velocities(rng: np.random.Generator) -> np.ndarray:
    """Random velocities of every magnitude, with the edge cases: ±0, subnormals, huge."""
    v = rng.normal(size=(4000, 4)) * 10.0 ** rng.integers(-320, 300, size=(4000, 4))
    v[:10] = [[0.0, -0.0, 5e-324, -5e-324]] * 10
    v[10:20] = [[1e308, -1e308, 2.2e-308, -1e-300]] * 10
    v[::7, 1] = 0.0
    return v


def outputs(system, states: np.ndarray) -> np.ndarray:
    context = system.CreateDefaultContext()
    port = system.GetInputPort("state").FixValue(context, states[0])
    out = system.GetOutputPort("generalized_force")
    result = []
    for x in states:
        port.GetMutableData().get_mutable_value().SetFromVector(x)
        result.append(out.Eval(context).copy())
    return np.array(result)


@pytest.mark.parametrize("smoothing", [0.0, 1e-3])
def test_compiled_friction_equals_the_reference(smoothing):
    rng = np.random.default_rng(1)
    v = velocities(rng)
    states = np.hstack([rng.normal(size=v.shape), v])
    compiled = outputs(CoulombFriction(LAMBDA, smoothing), states)
    with np.errstate(over="ignore"):  # v / ε overflows to ±inf for the huge v: tanh = ±1
        reference = outputs(CoulombFrictionReference(LAMBDA, smoothing), states)
    if smoothing == 0.0:
        np.testing.assert_array_equal(compiled, reference)  # bit for bit (−0.0 == 0.0)
        np.testing.assert_array_equal(compiled, -LAMBDA * np.sign(v))
    else:
        # C++ std::tanh vs NumPy's: observed ≤ 8.9e-16 (one ulp of 5·tanh).
        np.testing.assert_allclose(compiled, reference, rtol=0, atol=2e-15)


def test_compiled_friction_has_no_python_system():
    for smoothing in (0.0, 1e-3):
        for system in CoulombFriction(LAMBDA, smoothing).GetSystems():
            assert type(system).__module__.startswith("pydrake."), type(system)


@pytest.mark.parametrize(
    "overrides, atol",
    [
        # Scenario 5.2 (t2, base jitter, interference), the exact sign: identical.
        ({}, 0.0),
        # Smoothed friction (ε = 1e-3 rad/s), smc: the tanh ulps. Observed max |Δx| 1.7e-18
        # (libm's and NumPy's tanh may differ by an ulp elsewhere: two ulps of an O(1) state;
        # the actuation, up to 560 N·m, to as many ulps of its largest entry: observed 7.1e-15,
        # the compiled SMC's own tanh friction against NumPy's).
        ({"friction_smoothing": 1e-3, "controller": "smc"}, 4.4e-16),
    ],
)
def test_closed_loop_with_the_compiled_friction_is_the_reference_loop(monkeypatch, overrides,
                                                                      atol):
    scenario = load_scenario(ROOT / "diagrams" / "paper_5_2_jitter_interference.yaml")
    scenario = dataclasses.replace(scenario, metrics=dataclasses.replace(scenario.metrics,
                                                                         transient=1.0))
    scenario = dataclasses.replace(
        with_overrides(scenario, controller=overrides.get("controller"), duration=2.0),
        friction_smoothing=overrides.get("friction_smoothing", 0.0),
    )
    compiled = simulate(scenario)
    monkeypatch.setattr(wiring, "CoulombFriction", CoulombFrictionReference)
    reference = simulate(scenario)
    for name in ("state", "actuation"):
        times, data = compiled.logs[name]
        np.testing.assert_array_equal(times, reference.logs[name][0])
        scale = max(1.0, float(np.abs(data).max()))
        np.testing.assert_allclose(data, reference.logs[name][1], rtol=0, atol=atol * scale,
                                   err_msg=name)


def test_a_coulomb_coefficient_beyond_the_exact_clamp_is_refused():
    from sot2_drake.systems.arm import ArmError

    CoulombFriction([2.0**26])  # the largest λ whose clamp is exactly λ sgn(q̇)
    with pytest.raises(ArmError, match="coulomb_friction above"):
        CoulombFriction([1.0, 2.0**27])
