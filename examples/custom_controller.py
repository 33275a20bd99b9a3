"""A controller of one's own, plugged into the scenarios without editing the library.

``ComputedTorquePD`` is a user's discrete LeafSystem: the computed-torque law

    τ = H(q) (q̈_d + K_d ė + K_p e) + C(q, q̇) q̇ + G(q) + F(q̇),   e = q_d − q,

on its own model of the arm (an :class:`ArmModel`, from the scenario's ``controller_model:``),
so that with an exact model each joint's error obeys ë + K_d ė + K_p e = 0. Its builder takes the
registry's :class:`Wiring` and returns :class:`ControllerPorts`; ``register_controller`` makes it
``controller: my_pd`` in a scenario (``custom_controller.yaml`` beside this file; register
before loading: a scenario's controller name and blocks are checked when it is loaded), and
``simulate`` runs it like the paper's controllers.

Its gains are a block of the scenario, like the built-in controllers' ``smc:`` or ``pid:``:
``MyPdConfig`` is registered with it (``config=``), so the scenario's
``controllers: {my_pd: {kp: ..., kd: ...}}`` is checked against it when loaded (an unknown key
is an error naming it), a scenario without the block gets its defaults, and the builder reads
it with ``wiring.controller_config()``.

    python examples/custom_controller.py [--duration 10] [--scenario custom_controller.yaml]
"""

import argparse
import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

import sot2_drake
from sot2_drake import ArmModel, ControllerPorts, Wiring, register_controller

NAME = "my_pd"

SCENARIO = Path(__file__).with_name("custom_controller.yaml")  # controller: my_pd



@dataclass
class MyPdConfig:
    """The ``controllers: {my_pd: {...}}`` block: the gains of ë + K_d ė + K_p e = 0. The
    defaults put both error poles at −5 rad/s (custom_controller.yaml asks for −10)."""

    kp: float = 25.0
    """K_p (1/s², > 0)."""
    kd: float = 10.0
    """K_d (1/s, > 0)."""

    def check(self) -> None:
        """Called when a scenario is validated: both gains positive."""
        if not (self.kp > 0.0 and self.kd > 0.0):
            raise ValueError(f"kp and kd must be > 0, got kp {self.kp:g}, kd {self.kd:g}")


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
        self._model, self._n, self._kp, self._kd = model, n, float(kp), float(kd)
        self._state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired = self.DeclareVectorInputPort("desired_state", 2 * n)
        self._acceleration = self.DeclareVectorInputPort("desired_acceleration", n)
        torque = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("generalized_force", torque)

    @property
    def gains(self) -> tuple[float, float]:
        """(K_p, K_d)."""
        return self._kp, self._kd

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = self._n
        x, x_d = self._state.Eval(context), self._desired.Eval(context)
        q, v = x[:n], x[n:]
        e, e_dot = x_d[:n] - q, x_d[n:] - v
        H, C_v, G = self._model.terms(q, v, v)  # C(q, q̇) q̇
        a = self._acceleration.Eval(context) + self._kd * e_dot + self._kp * e
        discrete_state.set_value(0, H @ a + C_v + G + self._model.friction(v))


def build_my_pd(wiring: Wiring) -> ControllerPorts:
    """The registry's builder: add the controller with the gains of the scenario's block, wire
    what it reads, return its torque."""
    config: MyPdConfig = wiring.controller_config()  # controllers.my_pd, or MyPdConfig()
    with wiring.section("controller_model"):
        model = wiring.controller_model.arm_model()
    controller = wiring.builder.AddNamedSystem(
        NAME, ComputedTorquePD(model, config.kp, config.kd, wiring.scenario.control_period)
    )
    wiring.builder.Connect(wiring.estimated_state, controller.GetInputPort("estimated_state"))
    wiring.builder.Connect(wiring.desired_state, controller.GetInputPort("desired_state"))
    wiring.builder.Connect(wiring.desired_acceleration,
                           controller.GetInputPort("desired_acceleration"))
    return ControllerPorts(controller.GetOutputPort("generalized_force"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time (s)")
    parser.add_argument("--scenario", type=Path, default=SCENARIO,
                        help=f"scenario YAML naming controller {NAME} ({SCENARIO.name})")
    args = parser.parse_args()

    # before the scenario naming it (and holding its block) is loaded
    register_controller(NAME, build_my_pd, config=MyPdConfig)
    try:
        scenario = sot2_drake.load_scenario(args.scenario)
    except ValueError as error:  # a bad key or value, named: exit 2 as sot2-drake does
        print(f"{Path(__file__).name}: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    scenario = dataclasses.replace(scenario, duration=args.duration)
    config = scenario.controller_config(NAME)
    print(f"{NAME}: kp {config.kp:g} 1/s², kd {config.kd:g} 1/s "
          f"(controllers.{NAME} of {args.scenario.name})")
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
