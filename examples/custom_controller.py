"""A controller of one's own, plugged into the scenarios without editing the library.

``ComputedTorquePD`` is a user's discrete LeafSystem: the computed-torque law

    τ = H(q) (q̈_d + K_d ė + K_p e) + C(q, q̇) q̇ + G(q) + F(q̇),   e = q_d − q,

on its own model of the arm (an :class:`ArmModel`, from the scenario's ``controller_model:``),
so that with an exact model each joint's error obeys ë + K_d ė + K_p e = 0. Its builder takes the
registry's :class:`Wiring` and returns :class:`ControllerPorts`; ``register_controller`` makes it
``controller: my_pd`` in a scenario (``custom_controller.yaml`` beside this file; register
before loading: a scenario's controller name is checked when it is loaded), and ``simulate``
runs it like the paper's controllers.

    python examples/custom_controller.py [--duration 10]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

import sot2_drake
from sot2_drake import ArmModel, ControllerPorts, Wiring, register_controller

NAME = "my_pd"

SCENARIO = Path(__file__).with_name("custom_controller.yaml")  # controller: my_pd

KP, KD = 100.0, 20.0
"""Error poles both at −10 rad/s: ë + 20 ė + 100 e = 0."""


class ComputedTorquePD(LeafSystem):
    """τ = H(q)(q̈_d + K_d ė + K_p e) + C(q,q̇)q̇ + G(q) + F(q̇), held between control periods.

    .. pydrake_system::

        name: ComputedTorquePD
        input_ports:
        - estimated_state
        - desired_state
        - desired_acceleration
        output_ports:
        - generalized_force
    """

    def __init__(self, model: ArmModel, kp: float, kd: float, period: float) -> None:
        super().__init__()
        n = model.num_joints
        self._model, self._n, self._kp, self._kd = model, n, kp, kd
        self._state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._acceleration = self.DeclareVectorInputPort("desired_acceleration", n)
        torque = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("generalized_force", torque)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = self._n
        x, x_d = self._state.Eval(context), self._desired.Eval(context)
        q, v = x[:n], x[n:]
        e, e_dot = x_d[:n] - q, x_d[n:] - v
        H, C_v, G = self._model.terms(q, v, v)  # C(q, q̇) q̇
        a = self._acceleration.Eval(context) + self._kd * e_dot + self._kp * e
        discrete_state.set_value(0, H @ a + C_v + G + self._model.friction(v))


def build_my_pd(wiring: Wiring) -> ControllerPorts:
    """The registry's builder: add the controller, wire what it reads, return its torque."""
    with wiring.section("controller_model"):
        model = wiring.controller_model.arm_model()
    controller = wiring.builder.AddNamedSystem(
        NAME, ComputedTorquePD(model, KP, KD, wiring.scenario.control_period)
    )
    wiring.builder.Connect(wiring.estimated_state, controller.GetInputPort("estimated_state"))
    wiring.builder.Connect(wiring.desired_state, controller.GetInputPort("desired_state"))
    wiring.builder.Connect(wiring.desired_acceleration,
                           controller.GetInputPort("desired_acceleration"))
    return ControllerPorts(controller.GetOutputPort("generalized_force"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time (s)")
    args = parser.parse_args()

    register_controller(NAME, build_my_pd)  # before the scenario naming it is loaded
    scenario = dataclasses.replace(sot2_drake.load_scenario(SCENARIO), duration=args.duration)
    result = sot2_drake.simulate(scenario)
    if result.metrics is None:  # a run that left the divergence bound has no metrics
        raise SystemExit(f"the run diverged: {result.message}")
    for joint, (whole, late) in enumerate(
        zip(result.metrics.rmse, result.metrics.rmse_after_transient, strict=True), start=1
    ):
        print(f"joint {joint}: RMSE {whole:.12e} rad, after 2 s {late:.12e} rad")
    print(f"max |e| {np.max(result.metrics.max_abs_error):.3e} rad")


if __name__ == "__main__":
    main()
