"""The design card's whole diagram, wired by hand from the public face (a Drake user's path).

Scenario 5.2 of the paper with a command delay: the paper's arm with Coulomb friction and base
jitter λ(t) ~ U[0, 10]³ N·m, tracked by T2-SOFNNEC (the sliding-mode controller plus the
self-organizing interval type-2 fuzzy compensator, through an Adder), signal interference
d_s(t) ~ U[0, 10]³ N·m added to the command, and a transport delay of 2 control periods::

    reference ──► SlidingModeController ──┐
        │                                 ├─► Adder ─► + signal interference ─► CommandDelay
        └──────► FuzzyCompensator ────────┘                                        │
    plant.state ◄──────────────────────────────────────────────────── plant.actuation ◄┘
    plant.applied_generalized_force ◄── Adder ◄── Coulomb friction + base jitter

Every value is written out; it equals ``simulate`` of ``diagrams/paper_5_2_jitter_interference
.yaml`` with ``disturbances.command_delay_periods: 2`` and the same seed, to round-off
(tests/test_examples.py). Prints the per-joint RMSE over the whole run and after 2 s.

    python examples/compose_t2_diagram.py [--duration 20] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, LogVectorOutput

from sot2_drake import (
    ArmModel,
    CommandDelay,
    CoulombFriction,
    FuzzyCompensator,
    FuzzyConfig,
    PaperArm,
    SinusoidReference,
    SlidingModeController,
    UniformTorqueNoise,
    add_arm,
    paper_arm_plant,
)

N = 3  # joints
H = 0.001  # control period (s): controllers, noise samples, delay and loggers


def t2_compensator() -> FuzzyCompensator:
    """The compensator of T2-SOFNNEC as the paper's scenarios configure it (``fuzzy: {preset:
    paper}``): one network over x = [e, ė, q, q̇] ∈ R¹², widths θ_M per input kind, footprint
    Δσ = 0.2 θ_M (type 2), growth and pruning on the index (33)–(36), learning from e (38).
    Every value comes from the preset, written once in the library; a field given here would
    override it, as in the YAML (e.g. ``FuzzyConfig(preset="paper", max_rules=10)``)."""
    return FuzzyConfig(preset="paper").make_compensator(N, H, type2=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated time (s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random sources")
    args = parser.parse_args()

    builder = DiagramBuilder()
    plant, _ = add_arm(builder, PaperArm())  # continuous plant (Table 1) with a SceneGraph
    reference = builder.AddNamedSystem("reference", SinusoidReference(N))  # q_d = sin t
    friction = builder.AddNamedSystem("coulomb_friction", CoulombFriction([5.0] * N))
    # The random sources are added in the order the scenario wiring adds them (base jitter,
    # then signal interference): SetRandomContext seeds them in that order.
    jitter = builder.AddNamedSystem(
        "base_jitter", UniformTorqueNoise(N, low=0.0, high=10.0, sign=-1.0, period=H)
    )
    # The controllers own their model of the arm (here exact): never the simulated plant's.
    model = ArmModel(paper_arm_plant(), coulomb_friction=5.0)
    smc = builder.AddNamedSystem(
        "smc", SlidingModeController(model, surface_gain=5.0, feedback_gain=50.0, period=H)
    )
    compensator = builder.AddNamedSystem(
        "t2_compensator", t2_compensator()
    )
    controller = builder.AddNamedSystem("smc_plus_compensation", Adder(2, N))
    interference = builder.AddNamedSystem(
        "signal_interference", UniformTorqueNoise(N, low=0.0, high=10.0, sign=-1.0, period=H)
    )
    command = builder.AddNamedSystem("add_interference", Adder(2, N))
    # Not Drake's DiscreteTimeDelay(H, 2, N) alone: sampling a discrete producer before its
    # simultaneous update, it shows u(t − 3H), and its first sample passes the controllers'
    # τ(0) on. CommandDelay is DiscreteTimeDelay(H, N − 1, n) behind a gate that zeroes that
    # first sample: exactly u(t − 2H), zeros before.
    delay = builder.AddNamedSystem("command_delay", CommandDelay(N, num_periods=2, period=H))
    applied = builder.AddNamedSystem("applied_forces", Adder(2, N))

    state = plant.get_state_output_port()
    desired_state = reference.GetOutputPort("desired_state")
    for system in (smc, compensator):
        builder.Connect(state, system.GetInputPort("estimated_state"))
        builder.Connect(desired_state, system.GetInputPort("desired_state"))
    builder.Connect(reference.GetOutputPort("desired_acceleration"),
                    smc.GetInputPort("desired_acceleration"))
    builder.Connect(smc.GetOutputPort("generalized_force"), controller.get_input_port(0))
    builder.Connect(compensator.GetOutputPort("compensation"), controller.get_input_port(1))
    builder.Connect(controller.get_output_port(), command.get_input_port(0))
    builder.Connect(interference.GetOutputPort("generalized_force"), command.get_input_port(1))
    builder.Connect(command.get_output_port(), delay.GetInputPort("generalized_force"))
    # The paper arm's actuation matrix is the identity: joint order is actuator order.
    builder.Connect(delay.GetOutputPort("generalized_force"), plant.get_actuation_input_port())
    builder.Connect(state, friction.GetInputPort("state"))
    builder.Connect(friction.GetOutputPort("generalized_force"), applied.get_input_port(0))
    builder.Connect(jitter.GetOutputPort("generalized_force"), applied.get_input_port(1))
    builder.Connect(applied.get_output_port(), plant.get_applied_generalized_force_input_port())

    logs = {
        name: LogVectorOutput(port, builder, H)
        for name, port in {
            "state": state,
            "desired_state": desired_state,
            "controller_torque": controller.get_output_port(),
            "compensation": compensator.GetOutputPort("compensation"),
            "num_rules": compensator.GetOutputPort("num_rules"),
            "index": compensator.GetOutputPort("index"),
        }.items()
    }
    diagram = builder.Build()

    simulator = Simulator(diagram)
    # Third-order Runge–Kutta, fixed 1 ms steps (the scenarios' default simulator config).
    ApplySimulatorConfig(
        SimulatorConfig(
            integration_scheme="runge_kutta3", max_step_size=H, use_error_control=False
        ),
        simulator,
    )
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(args.seed))
    q0, v0 = reference.state_at(0.0)  # start on the reference
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context),
                                    np.concatenate([q0, v0]))
    simulator.Initialize()
    simulator.AdvanceTo(args.duration)

    log = {name: logger.FindLog(context) for name, logger in logs.items()}
    times = log["state"].sample_times()
    error = log["desired_state"].data()[:N] - log["state"].data()[:N]  # e = q_d − q
    after = times >= 2.0
    whole = np.sqrt(np.mean(error**2, axis=1))
    late = np.sqrt(np.mean(error[:, after] ** 2, axis=1))
    for joint in range(N):
        print(f"joint {joint + 1}: RMSE {whole[joint]:.12e} rad, "
              f"after 2 s {late[joint]:.12e} rad")
    print(f"rules at the end: {int(log['num_rules'].data()[0, -1])}")


if __name__ == "__main__":
    main()
